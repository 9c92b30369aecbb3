"""Whole-system contact forces and torques from the neighbour list.

``_pair_eval`` applies the pair law to list entry ``p``; ``_forces_serial`` scatters into the
particles in pair order, ``_forces_parallel`` evaluates pairs in parallel into per-pair buffers and
gathers them per particle in the same pair order, so both give bitwise the same sums.

Tangential springs advance by the slip of the contact points since the previous evaluation,
computed from the per-particle displacements ``disp [n, 2]`` and rotation increments
``dtheta [n]`` that the integrator made (so MD, FIRE and its back-steps all advance them alike).
A pair that does not touch has its spring reset to zero.
"""

import numpy as np
import numba

from ._config import JIT, JIT_PARALLEL, njit
from .contact import normal_force, tangential_force


@njit(**JIT)
def _pair_eval(p, i, j, sx, sy, x, v, w, radii, mass, lx, ly, spring, disp, dtheta,
               kn, kt, mu, gamma_n, gamma_t, frictional, damped):
    """(touching, fx on i, fy on i, f_t, f_n) of list entry p; updates spring[p] in place."""
    dx = x[j, 0] + sx * lx - x[i, 0]
    dy = x[j, 1] + sy * ly - x[i, 1]
    rs = radii[i] + radii[j]
    r2 = dx * dx + dy * dy
    if r2 >= rs * rs:
        if frictional:
            spring[p] = 0.0
        return False, 0.0, 0.0, 0.0, 0.0
    r = np.sqrt(r2)
    nx = dx / r
    ny = dy / r
    m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
    vn = 0.0
    vt = 0.0
    if damped:
        dvx = v[j, 0] - v[i, 0]
        dvy = v[j, 1] - v[i, 1]
        vn = dvx * nx + dvy * ny
        if frictional:
            vt = -dvx * ny + dvy * nx - radii[i] * w[i] - radii[j] * w[j]
    fn = normal_force(rs - r, vn, m_eff, kn, gamma_n)
    ft = 0.0
    if frictional:
        ddx = disp[j, 0] - disp[i, 0]
        ddy = disp[j, 1] - disp[i, 1]
        slip = -ddx * ny + ddy * nx - radii[i] * dtheta[i] - radii[j] * dtheta[j]
        ft, s, sliding = tangential_force(spring[p], slip, vt, fn, m_eff, kt, mu, gamma_t)
        spring[p] = s
    return True, -fn * nx - ft * ny, -fn * ny + ft * nx, ft, fn


@njit(**JIT)
def _forces_serial(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp, dtheta,
                   kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque):
    """Forces ``[n, 2]`` and torques ``[n]`` (overwritten).

    Returns (number of touching pairs, sum of |f_n|); the sum is taken row by row, then over
    rows, in the same order as the parallel kernel.
    """
    n = x.shape[0]
    lx, ly = box[0], box[1]
    for i in range(n):
        force[i, 0] = 0.0
        force[i, 1] = 0.0
        torque[i] = 0.0
    ncontact = 0
    fn_sum = 0.0
    for i in range(n):
        row_fn = 0.0
        for p in range(row_start[i], row_start[i + 1]):
            j = nbr[p]
            touching, fx, fy, ft, fn = _pair_eval(
                p, i, j, shift[p, 0], shift[p, 1], x, v, w, radii, mass, lx, ly, spring, disp,
                dtheta, kn, kt, mu, gamma_n, gamma_t, frictional, damped)
            if not touching:
                continue
            ncontact += 1
            row_fn += abs(fn)
            force[i, 0] += fx
            force[i, 1] += fy
            force[j, 0] -= fx
            force[j, 1] -= fy
            if frictional:
                torque[i] += radii[i] * ft
                torque[j] += radii[j] * ft
        fn_sum += row_fn
    return ncontact, fn_sum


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


@njit(**JIT_PARALLEL)
def _forces_parallel(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp, dtheta,
                     kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque,
                     inc_start, inc_entries, pair_f):
    """Same result as ``_forces_serial``; ``pair_f [m, 3]`` is a work buffer (fx, fy, ft)."""
    n = x.shape[0]
    lx, ly = box[0], box[1]
    counts = np.zeros(n, np.int64)
    row_fn = np.zeros(n)
    for i in numba.prange(n):
        c = 0
        sfn = 0.0
        for p in range(row_start[i], row_start[i + 1]):
            touching, fx, fy, ft, fn = _pair_eval(
                p, i, nbr[p], shift[p, 0], shift[p, 1], x, v, w, radii, mass, lx, ly, spring,
                disp, dtheta, kn, kt, mu, gamma_n, gamma_t, frictional, damped)
            pair_f[p, 0] = fx
            pair_f[p, 1] = fy
            pair_f[p, 2] = ft
            if touching:
                c += 1
                sfn += abs(fn)
        counts[i] = c
        row_fn[i] = sfn
    for k in numba.prange(n):
        fx = 0.0
        fy = 0.0
        tq = 0.0
        for u in range(inc_start[k], inc_start[k + 1]):
            e = inc_entries[u]
            p = e >> 1
            if e & 1:
                fx -= pair_f[p, 0]
                fy -= pair_f[p, 1]
            else:
                fx += pair_f[p, 0]
                fy += pair_f[p, 1]
            tq += radii[k] * pair_f[p, 2]
        force[k, 0] = fx
        force[k, 1] = fy
        torque[k] = tq if frictional else 0.0
    ncontact = 0
    fn_sum = 0.0
    for i in range(n):
        ncontact += counts[i]
        fn_sum += row_fn[i]
    return ncontact, fn_sum


@njit(**JIT)
def _affine_slip(x, radii, box, row_start, nbr, shift, spring, d_exx, d_eyy):
    """Add to each touching pair's spring the tangential slip of an affine strain increment."""
    n = x.shape[0]
    lx, ly = box[0], box[1]
    for i in range(n):
        for p in range(row_start[i], row_start[i + 1]):
            j = nbr[p]
            dx = x[j, 0] + shift[p, 0] * lx - x[i, 0]
            dy = x[j, 1] + shift[p, 1] * ly - x[i, 1]
            rs = radii[i] + radii[j]
            r2 = dx * dx + dy * dy
            if r2 < rs * rs:
                # t . (d_eps l) with l = (dx, dy), t = (-ny, nx): dx dy (d_eyy - d_exx) / |l|
                spring[p] += dx * dy * (d_eyy - d_exx) / np.sqrt(r2)
