"""Whole-system contact forces and torques from the neighbour list.

``_pair_force`` is the law of one touching pair, a function of scalars only; the kernels loop
over the list and do all array access themselves. (A helper that takes arrays costs numba a
reference-count increment and decrement per array and call: in a pair loop, most of the time.)
``rows._forces_serial`` scatters into the particles in pair order (rows.py: the law runs over
chunks of gathered entries, as vectors where the flags of the law are constants, see
engine/kernels.py); ``_pair_forces_parallel``
evaluates pairs in parallel into per-pair buffers and ``_gather`` sums them per particle in the
same pair order, so serial and parallel give bitwise the same sums. ``box`` is the cell ``(Lx,
Ly, xy)``: entry ``p`` has the branch vector ``x_j + (sx Lx + sy xy, sy Ly) - x_i``.

Tangential springs advance by the slip of the contact points since the previous evaluation,
computed from the per-particle displacements ``du [n, 2]`` and rotation increments ``dth [n]``
times ``c``: the integrators pass either their accumulated ``disp``, ``dtheta`` with ``c = 1``
or, in velocity Verlet where the last move was ``dt v``, the velocities with ``c = dt`` (the
same products, so the same bits, without storing them). A pair that does not touch has its
spring reset to zero.
"""

import numpy as np
import numba

from ._config import JIT, JIT_PARALLEL, njit
from .contact import (hertz_factor, hertz_normal_force, hertz_tangential_force, normal_force,
                      tangential_force)


@njit(inline="always", **JIT)
def _pair_force(dx, dy, r2, rs, ai, aj, m_eff, dvx, dvy, rwi, rwj, dux, duy, rthi, rthj, spring,
                kn, kt, mu, gamma_n, gamma_t, frictional, damped):
    """(fx, fy on i, f_t, f_n, new spring) of a touching pair (``r2 = |l|^2 < rs^2``).

    ``l = (dx, dy)`` is the branch vector, ``rs = a_i + a_j`` (the radii ``ai``, ``aj`` are for
    laws that need more than their sum: unused here, so they cost nothing), ``dv = v_j - v_i``
    and ``rw = a w`` (read only when ``damped``), ``du`` the relative displacement and ``rth = a
    dtheta`` (when ``frictional``). The Hookean law; ``_pair_force_hertz_mindlin`` is the same
    geometry with the Hertz-Mindlin law, and ``engine/specialise.py`` compiles the kernels with
    it in place of this one.
    """
    r = np.sqrt(r2)
    nx = dx / r
    ny = dy / r
    vn = 0.0
    vt = 0.0
    if damped:
        vn = dvx * nx + dvy * ny
        if frictional:
            vt = -dvx * ny + dvy * nx - rwi - rwj
    fn = normal_force(rs - r, vn, m_eff, kn, gamma_n)
    ft = 0.0
    s = spring
    if frictional:
        slip = -dux * ny + duy * nx - rthi - rthj
        ft, s, sliding = tangential_force(spring, slip, vt, fn, m_eff, kt, mu, gamma_t)
    return -fn * nx - ft * ny, -fn * ny + ft * nx, ft, fn, s


@njit(inline="always", **JIT)
def _pair_force_hertz_mindlin(dx, dy, r2, rs, ai, aj, m_eff, dvx, dvy, rwi, rwj, dux, duy, rthi,
                              rthj, spring, kn, kt, mu, gamma_n, gamma_t, frictional, damped):
    """``_pair_force`` (same arguments and results) with the Hertz-Mindlin law of
    engine/contact.py: every force times ``p = sqrt(R_eff d)``."""
    r = np.sqrt(r2)
    nx = dx / r
    ny = dy / r
    vn = 0.0
    vt = 0.0
    if damped:
        vn = dvx * nx + dvy * ny
        if frictional:
            vt = -dvx * ny + dvy * nx - rwi - rwj
    overlap = rs - r
    p = hertz_factor(overlap, ai, aj, rs)
    fn = hertz_normal_force(overlap, vn, m_eff, kn, gamma_n, p)
    ft = 0.0
    s = spring
    if frictional:
        slip = -dux * ny + duy * nx - rthi - rthj
        ft, s, sliding = hertz_tangential_force(spring, slip, vt, fn, m_eff, kt, mu, gamma_t, p)
    return -fn * nx - ft * ny, -fn * ny + ft * nx, ft, fn, s


@njit(**JIT)
def _pair_meff(mass, row_start, nbr, damped):
    """Reduced mass ``m_i m_j / (m_i + m_j)`` of every list entry, once per list; empty when
    the law is not ``damped`` (only the viscous terms use it)."""
    if not damped:
        return np.empty(0)
    meff = np.empty(nbr.shape[0])
    for i in range(row_start.shape[0] - 1):
        mi = mass[i]
        for p in range(np.uint64(row_start[i]), np.uint64(row_start[i + 1])):
            mj = mass[nbr[p]]
            meff[p] = mi * mj / (mi + mj)
    return meff


@njit(**JIT)
def _incidence(row_start, nbr, n):
    """For each particle, its list entries in ascending order, encoded 2 p + (0: as i, 1: as j)."""
    m = nbr.shape[0]
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        for p in range(row_start[i], row_start[i + 1]):
            start[i + 1] += 1
            start[nbr[p] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    entries = np.empty(2 * m, np.int64)
    for i in range(n):
        for p in range(row_start[i], row_start[i + 1]):
            j = nbr[p]
            entries[fill[i]] = 2 * p
            fill[i] += 1
            entries[fill[j]] = 2 * p + 1
            fill[j] += 1
    # entries of particle k as j (from rows i < k) were filled before its own row: ascending p
    # holds except for self-image pairs, which are sorted here.
    for k in range(n):
        a, b = start[k], start[k + 1]
        for u in range(a + 1, b):
            e = entries[u]
            q = u - 1
            while q >= a and entries[q] > e:
                entries[q + 1] = entries[q]
                q -= 1
            entries[q + 1] = e
    return start, entries


@njit(**JIT)
def _bands(row_start, nbr, nband, share):
    """The rows cut into ``nband`` bands, band ``b`` with about the fraction ``share [b]`` of
    the work (rows plus entries: a particle's own share of a step costs about one entry), for
    ``rows._rows`` on threads: ``bounds [nband + 1]``; the entries reaching beyond their band,
    ascending (``band_p [c]``, their rows ``band_i [c]``, each band's first ``q_start [nband +
    1]``); the same by the particle they end on, then entry (``in_k [c]``, ``in_q [c]`` indices
    into ``band_p``, each band's first ``u_start [nband + 1]``); ``band_cycles [nband]``, zeros,
    for the bands' times (_rebalance). On a spatially ordered list only the pairs across the
    bands' borders reach beyond. (Cut by entries alone, the two bands of a 3000-disk packing
    took times 9% apart; by rows plus entries 5%.)"""
    n = row_start.shape[0] - 1
    m = nbr.shape[0]
    bounds = np.full(nband + 1, n, np.int64)
    bounds[0] = 0
    t = 1
    cut = share[0] * (m + n)
    for i in range(n + 1):
        while t < nband and row_start[i] + i >= cut:
            bounds[t] = i
            cut += share[t] * (m + n)
            t += 1
    q_start = np.zeros(nband + 1, np.int64)
    band_p = np.empty(0, np.int64)
    band_i = np.empty(0, np.int64)
    for sweep in range(2):
        c = 0
        for t in range(nband):
            q_start[t] = c
            hi = bounds[t + 1]
            for i in range(bounds[t], hi):
                for p in range(row_start[i], row_start[i + 1]):
                    if nbr[p] >= hi:
                        if sweep == 1:
                            band_p[c] = p
                            band_i[c] = i
                        c += 1
        q_start[nband] = c
        if sweep == 0:
            band_p = np.empty(c, np.int64)
            band_i = np.empty(c, np.int64)
    # by the particle they end on, then entry: a counting sort (band_p ascends), which spares
    # the MD kernel numba's compile of a sort and a search (2.5 s of a cold start on threads)
    first = np.zeros(n + 1, np.int64)
    for q in range(band_p.shape[0]):
        first[nbr[band_p[q]] + 1] += 1
    for k in range(n):
        first[k + 1] += first[k]
    in_q = np.empty(band_p.shape[0], np.int64)
    in_k = np.empty(band_p.shape[0], np.int64)
    for q in range(band_p.shape[0]):
        k = np.int64(nbr[band_p[q]])
        u = first[k]
        in_q[u] = q
        in_k[u] = k
        first[k] = u + 1
    u_start = np.empty(nband + 1, np.int64)
    for t in range(nband + 1):  # the entries ending below bounds[t]: first[k] is now k's end
        u_start[t] = first[bounds[t] - 1] if bounds[t] > 0 else 0
    return bounds, band_p, band_i, q_start, in_k, in_q, u_start, np.zeros(nband)


@njit(**JIT)
def _rebalance(bounds, row_start, band_cycles, share):
    """Move ``share`` (the bands' fractions of the work, _bands) halfway to the split under
    which the bands would have taken equal times, from the work each did and the cycles it took
    (``band_cycles``, summed over the steps of a call). The bands' threads need not run equally
    fast: on this virtual machine either core was up to 12% slower than the other for seconds
    at a time. Each share stays within [1/2, 3/2] of an even split; nothing moves without
    times (a target without a cycle counter). Where the cut falls changes no result."""
    nband = share.shape[0]
    speed = np.zeros(nband)
    total = 0.0
    for b in range(nband):
        lo, hi = bounds[b], bounds[b + 1]
        if band_cycles[b] <= 0.0 or hi <= lo:
            return
        speed[b] = (row_start[hi] + hi - row_start[lo] - lo) / band_cycles[b]
        total += speed[b]
    norm = 0.0
    for b in range(nband):
        share[b] = min(max(0.5 * (share[b] + speed[b] / total), 0.5 / nband), 1.5 / nband)
        norm += share[b]
    for b in range(nband):
        share[b] /= norm


@njit(**JIT)
def _band_forces(band_p, band_i, x, v, w, radii, meff, box, nbr, shift, spring, du, dth, c, kn,
                 kt, mu, gamma_n, gamma_t, frictional, damped, band_f):
    """The entries ``band_p`` (rows ``band_i``) as ``rows._rows`` evaluates them: (fx, fy, f_t) on
    the row's particle into ``band_f`` (zeros if not touching: adding them changes no sum),
    springs advanced. Serial: they are few (the bands' borders)."""
    lx, ly, xy = box[0], box[1], box[2]
    for q in range(band_p.shape[0]):
        p, i = band_p[q], band_i[q]
        j = nbr[p]
        xi, yi, ai, aj = x[i, 0], x[i, 1], radii[i], radii[j]
        dx = x[j, 0] + shift[p, 0] * lx + shift[p, 1] * xy - xi
        dy = x[j, 1] + shift[p, 1] * ly - yi
        rs = ai + aj
        r2 = dx * dx + dy * dy
        band_f[q, 0] = 0.0
        band_f[q, 1] = 0.0
        band_f[q, 2] = 0.0
        if r2 >= rs * rs:
            if frictional:
                spring[p] = 0.0
            continue
        m_eff = dvx = dvy = rwi = rwj = 0.0
        if damped:
            m_eff = meff[p]
            dvx = v[j, 0] - v[i, 0]
            dvy = v[j, 1] - v[i, 1]
            if frictional:
                rwi = ai * w[i]
                rwj = aj * w[j]
        dux = duy = rthi = rthj = s0 = 0.0
        if frictional:
            dux = c * du[j, 0] - c * du[i, 0]
            duy = c * du[j, 1] - c * du[i, 1]
            rthi = ai * (c * dth[i])
            rthj = aj * (c * dth[j])
            s0 = spring[p]
        fx, fy, ft, fn, s = _pair_force(dx, dy, r2, rs, ai, aj, m_eff, dvx, dvy, rwi, rwj, dux,
                                        duy, rthi, rthj, s0, kn, kt, mu, gamma_n, gamma_t,
                                        frictional, damped)
        if frictional:
            spring[p] = s
        band_f[q, 0] = fx
        band_f[q, 1] = fy
        band_f[q, 2] = ft


@njit(**JIT_PARALLEL)
def _pair_forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c,
                          kn, kt, mu, gamma_n, gamma_t, frictional, damped, pair_f, counts,
                          row_fn):
    """Each list entry's (fx, fy, f_t) into ``pair_f [m, 3]`` (zeros if not touching), in
    parallel over rows; the number of touching pairs and the sum of |f_n| of each row into
    ``counts [n]`` and ``row_fn [n]`` when they have length n (skipped when empty)."""
    n = x.shape[0]
    lx, ly, xy = box[0], box[1], box[2]
    stats = counts.shape[0] == n
    for i in numba.prange(n):
        xi, yi, ai = x[i, 0], x[i, 1], radii[i]
        vxi = vyi = rwi = dxi = dyi = rthi = 0.0
        if damped:
            vxi, vyi = v[i, 0], v[i, 1]
            if frictional:
                rwi = ai * w[i]
        if frictional:
            dxi, dyi = c * du[i, 0], c * du[i, 1]
            rthi = ai * (c * dth[i])
        cnt = 0
        sfn = 0.0
        for p in range(np.uint64(row_start[i]), np.uint64(row_start[i + 1])):
            j = nbr[p]
            dx = x[j, 0] + shift[p, 0] * lx + shift[p, 1] * xy - xi
            dy = x[j, 1] + shift[p, 1] * ly - yi
            aj = radii[j]
            rs = ai + aj
            r2 = dx * dx + dy * dy
            if r2 >= rs * rs:
                if frictional:
                    spring[p] = 0.0
                pair_f[p, 0] = 0.0
                pair_f[p, 1] = 0.0
                pair_f[p, 2] = 0.0
                continue
            m_eff = dvx = dvy = rwj = 0.0
            if damped:
                m_eff = meff[p]
                dvx = v[j, 0] - vxi
                dvy = v[j, 1] - vyi
                if frictional:
                    rwj = aj * w[j]
            dux = duy = rthj = s0 = 0.0
            if frictional:
                dux = c * du[j, 0] - dxi
                duy = c * du[j, 1] - dyi
                rthj = aj * (c * dth[j])
                s0 = spring[p]
            fx, fy, ft, fn, s = _pair_force(dx, dy, r2, rs, ai, aj, m_eff, dvx, dvy, rwi, rwj,
                                            dux, duy, rthi, rthj, s0, kn, kt, mu, gamma_n,
                                            gamma_t, frictional, damped)
            if frictional:
                spring[p] = s
            pair_f[p, 0] = fx
            pair_f[p, 1] = fy
            pair_f[p, 2] = ft
            cnt += 1
            sfn += abs(fn)
        if stats:
            counts[i] = cnt
            row_fn[i] = sfn


@njit(**JIT_PARALLEL)
def _gather(radii, pair_f, inc_start, inc_entries, frictional, force, torque):
    """Force and torque of each particle: its entries of ``pair_f`` in ascending pair order."""
    n = force.shape[0]
    for k in numba.prange(n):
        fx = 0.0
        fy = 0.0
        tq = 0.0
        ak = radii[k]
        for u in range(np.uint64(inc_start[k]), np.uint64(inc_start[k + 1])):
            e = np.uint64(inc_entries[u])
            p = e >> np.uint64(1)
            # -1 as j: x + (-1) f is x - f exactly, and no branch to mispredict
            sg = 1.0 - 2.0 * np.float64(e & np.uint64(1))
            fx += sg * pair_f[p, 0]
            fy += sg * pair_f[p, 1]
            tq += ak * pair_f[p, 2]
        force[k, 0] = fx
        force[k, 1] = fy
        torque[k] = tq if frictional else 0.0


@njit(**JIT)
def _forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c,
                     kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque,
                     inc_start, inc_entries, pair_f):
    """Same result as ``_forces_serial``; ``pair_f [m, 3]`` is a work buffer (fx, fy, ft)."""
    n = x.shape[0]
    counts = np.empty(n, np.int64)
    row_fn = np.empty(n)
    _pair_forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c,
                          kn, kt, mu, gamma_n, gamma_t, frictional, damped, pair_f, counts,
                          row_fn)
    _gather(radii, pair_f, inc_start, inc_entries, frictional, force, torque)
    ncontact = 0
    fn_sum = 0.0
    for i in range(n):
        ncontact += counts[i]
        fn_sum += row_fn[i]
    return ncontact, fn_sum


@njit(**JIT)
def _affine_slip(x, radii, box, row_start, nbr, shift, spring, d_exx, d_eyy, d_exy, d_eyx):
    """Add to each touching pair's spring the tangential slip of an affine map ``I + G`` with
    the displacement gradient ``G = [[d_exx, d_exy], [d_eyx, d_eyy]]`` (``box`` the cell (Lx,
    Ly, xy) before the map)."""
    n = x.shape[0]
    lx, ly, xy = box[0], box[1], box[2]
    for i in range(n):
        for p in range(row_start[i], row_start[i + 1]):
            j = nbr[p]
            dx = x[j, 0] + shift[p, 0] * lx + shift[p, 1] * xy - x[i, 0]
            dy = x[j, 1] + shift[p, 1] * ly - x[i, 1]
            rs = radii[i] + radii[j]
            r2 = dx * dx + dy * dy
            if r2 < rs * rs:
                # t . (G l), l = (dx, dy), t = (-ny, nx):
                # (dx dy (d_eyy - d_exx) - d_exy dy^2 + d_eyx dx^2) / |l|
                if d_exy == 0.0 and d_eyx == 0.0:
                    spring[p] += dx * dy * (d_eyy - d_exx) / np.sqrt(r2)
                else:
                    spring[p] += ((dx * dy * (d_eyy - d_exx) - d_exy * dy * dy)
                                  + d_eyx * dx * dx) / np.sqrt(r2)
