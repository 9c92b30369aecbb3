"""Velocity Verlet (MD); FIRE 2.0 (quasi-static relaxation) is in fire.py.

The kernel runs until it finishes or until the neighbour list goes stale; then it returns
``STATUS_REBUILD`` and the caller rebuilds and calls again with the same state arrays.

Each loop iteration, written out once (``flags[FLAG_HALF_KICK]``: a half kick is pending,
``flags[FLAG_FORCES_CURRENT]``: forces are current; the named places are in _config.py)::

    if not forces current: F = F(x, disp)
    if half kick pending: v += dt/2 F/m
    if steps == n: return
    v += dt/2 F/m; disp = dt v; x += disp
    if list stale: return REBUILD

Rotations (and the slip ``dtheta``) are integrated only when the contact law is frictional.

How velocity Verlet does it, with the same arithmetic: the half list has every partner after
its row (``j >= i``), so a particle's force is complete once its own row is done and no later
row reads it. The force evaluation, the closing half kick of a step, the opening half kick of
the next and the drift are therefore one pass over the rows (``rows._rows``): each particle
is kicked and moved right after its row, and the largest displacement since the list build is
taken on the way. Within a call the slips are ``dt v``, read from the velocities (the force
kernels take ``c = dt``); ``disp`` is written only when the kernel returns with forces pending.
The reduced masses of the list entries are computed once per call. A non-finite velocity stops
the run at the end of the pass in which it appeared. The pass of a whole step (evaluate, close,
drift) is compiled apart with those as constants (``_step_rows``), and the law's flags come as
constants from engine/kernels.py.

On threads, when the disks are in spatial order (few pairs across the borders, at most
``BAND_BORDER_MAX`` of the entries; a caller's re-sorting keeps them so): the rows are cut into
one band per thread (``forces._bands``); the pairs across the bands' borders are evaluated
first, serially, and each band then runs that same pass on its rows, adding them where their
entries fall. Every sum keeps the serial order, so the trajectory is bitwise the serial one.
Otherwise the kernel copies the state and the list into cell order, evaluates the pairs in
parallel into per-pair buffers and sums them per particle in the canonical pair order (bitwise
the serial sums again), fused with the kicks and the drift; the copies go back when the kernel
returns, once per list build.
"""

import numba
import numpy as np

from ._config import (BAND_BORDER_MAX, BAND_REBALANCE_STEPS, FLAG_FORCES_CURRENT,
                      FLAG_HALF_KICK, JIT, JIT_PARALLEL,
                      LAW_GAMMA_N, LAW_GAMMA_T, LAW_KN, LAW_KT, LAW_MU, PARALLEL_CHUNKS,
                      STATUS_DONE, STATUS_NONFINITE, STATUS_REBUILD, njit)
from .clock import cycles
from .forces import _band_forces, _bands, _pair_forces_parallel, _pair_meff, _rebalance
from .rows import _advance_one, _rows
from .neighbors import _cell_order, _storage_list, affine_map


@njit(**JIT)
def _step_rows(lo, hi, x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c,
               kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque, evaluate,
               closing, drift, mass, inertia, x0, lam_x, lam_y, lam_xy, dt, damping, band_f,
               q_lo, in_k, in_q, u_lo, u_hi):
    """``rows._rows`` (the same arguments), compiled apart for the pass of nearly every step
    (``evaluate``, ``closing`` and ``drift`` all set) with those as constants."""
    if evaluate and closing and drift:
        return _rows(lo, hi, x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth,
                     c, kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque, True,
                     True, True, mass, inertia, x0, lam_x, lam_y, lam_xy, dt, damping, band_f,
                     q_lo, in_k, in_q, u_lo, u_hi)
    return _rows(lo, hi, x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c,
                 kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque, evaluate,
                 closing, drift, mass, inertia, x0, lam_x, lam_y, lam_xy, dt, damping, band_f,
                 q_lo, in_k, in_q, u_lo, u_hi)


@njit(**JIT_PARALLEL)
def _band_steps(bounds, q_start, u_start, x, v, w, radii, meff, box, row_start, nbr, shift,
                spring, du, dth, c, kn, kt, mu, gamma_n, gamma_t, frictional, damped, force,
                torque, evaluate, closing, drift, mass, inertia, x0, lam_x, lam_y, lam_xy, dt,
                damping, band_f, in_k, in_q, band_out, band_cycles):
    """``_rows`` on each band (forces._bands) in parallel, one band per thread; ``band_out
    [b, 2]`` receives each band's (finite sum, largest squared displacement), and ``band_cycles
    [b]`` adds the cycles it took (clock.py). The entries across the bands' borders must be in
    ``band_f`` already (forces._band_forces). One array-taking call per band and step: its
    reference counting costs nothing next to the band's rows."""
    for b in numba.prange(bounds.shape[0] - 1):
        start = cycles()
        _, _, finite, d2max = _step_rows(bounds[b], bounds[b + 1], x, v, w, radii, meff, box,
                                         row_start, nbr, shift, spring, du, dth, c, kn, kt, mu,
                                         gamma_n, gamma_t, frictional, damped, force, torque,
                                         evaluate, closing, drift, mass, inertia, x0, lam_x,
                                         lam_y, lam_xy, dt, damping, band_f, q_start[b], in_k,
                                         in_q, u_start[b], u_start[b + 1])
        band_out[b, 0] = finite
        band_out[b, 1] = d2max
        band_cycles[b] += cycles() - start


@njit(**JIT_PARALLEL)
def _gather_advance(x, v, w, force, torque, mass, inertia, radii, x0, lam_x, lam_y, lam_xy, dt,
                    damping, gather, closing, drift, frictional, pair_f, inc_start, inc_entries,
                    acc, alpha, chunk_out):
    """``_gather`` (if ``gather``, else the forces are current) and ``_advance_serial`` in one
    parallel pass over chunks of particles; ``chunk_out [c, 2]`` receives each chunk's
    (finite sum, largest squared displacement). No array-taking calls in the parallel body:
    their reference counting would contend between threads."""
    n = x.shape[0]
    h = 0.5 * dt
    nchunk = chunk_out.shape[0]
    f1 = force.reshape(2 * n)
    a1 = acc.reshape(2 * n)
    for c in numba.prange(nchunk):
        lo = c * n // nchunk
        hi = (c + 1) * n // nchunk
        if gather:
            for k in range(lo, hi):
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
        finite = 0.0
        d2max = 0.0
        if closing or drift:
            for k in range(lo, hi):
                m = mass[k]
                a1[2 * k] = f1[2 * k] / m
                a1[2 * k + 1] = f1[2 * k + 1] / m
            if frictional:
                for k in range(lo, hi):
                    alpha[k] = torque[k] / inertia[k]
            for k in range(lo, hi):
                vx, vy, wk, fin, x[k, 0], x[k, 1], d2 = _advance_one(
                    v[k, 0], v[k, 1], w[k] if frictional else 0.0, a1[2 * k], a1[2 * k + 1],
                    alpha[k] if frictional else 0.0, h, damping, closing, drift, frictional,
                    x[k, 0], x[k, 1], x0[k, 0], x0[k, 1], dt, lam_x, lam_y, lam_xy)
                finite += fin
                v[k, 0], v[k, 1] = vx, vy
                if frictional:
                    w[k] = wk
                if d2 > d2max:
                    d2max = d2
        chunk_out[c, 0] = finite
        chunk_out[c, 1] = d2max


@njit(**JIT)
def _md_loop(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia, radii, box,
             row_start, nbr, shift, spring, disp, dtheta, x0, lam_x, lam_y, lam_xy, affine, skin,
             meff, law, frictional, damped, inc_start, inc_entries, pair_f, flags, bands):
    """The steps of ``_md_run``: serially (``pair_f`` None), or in parallel on the bands of the
    list as it is (``bands``, forces._bands, with at least two bands), or in parallel on copies
    in storage order. Serial or not is decided by the type, so each compiled version holds only
    its own kernels."""
    n = x.shape[0]
    kn, kt, mu = law[LAW_KN], law[LAW_KT], law[LAW_MU]
    gamma_n, gamma_t = law[LAW_GAMMA_N], law[LAW_GAMMA_T]
    done = 0
    bounds, band_p, band_i, q_start, in_k, in_q, u_start, band_cycles = bands
    banded = pair_f is not None and bounds.shape[0] > 2
    copying = pair_f is not None and not banded
    # work arrays of the copying parallel pass, which runs on fixed chunks (a constant:
    # numba.get_num_threads() would make this uncacheable)
    acc = np.empty((n if copying else 0, 2))
    alpha = np.empty(n if copying and frictional else 0)
    chunk_out = np.zeros((PARALLEL_CHUNKS, 2))
    no_counts = np.empty(0, np.int64)
    no_fn = np.empty(0)
    zero = np.int64(0)  # not the literal 0: the serial and the bands' _rows are then one compile
    band_f = np.empty((band_p.shape[0], 3))
    band_out = np.zeros((max(bounds.shape[0] - 1, 1), 2))
    first = True
    while True:
        closing = flags[FLAG_HALF_KICK] == 1
        drift = (done + 1 < nsteps) if closing else (done < nsteps)
        evaluated = flags[FLAG_FORCES_CURRENT] == 0
        # the first evaluation consumes the slips pending from before this call; later ones
        # follow a drift by dt v
        du, dth, c = (disp, dtheta, 1.0) if first else (v, w, dt)
        finite = 0.0
        d2max = 0.0
        if pair_f is None:
            if evaluated or closing or drift:
                _, _, finite, d2max = _step_rows(zero, n, x, v, w, radii, meff, box, row_start,
                                                 nbr, shift, spring, du, dth, c, kn, kt, mu,
                                                 gamma_n, gamma_t, frictional, damped, force,
                                                 torque, evaluated, closing, drift, mass,
                                                 inertia, x0, lam_x, lam_y, lam_xy, dt,
                                                 background_damping, band_f, zero, in_k, in_q,
                                                 zero, zero)
        elif banded:
            if evaluated:
                _band_forces(band_p, band_i, x, v, w, radii, meff, box, nbr, shift, spring, du,
                             dth, c, kn, kt, mu, gamma_n, gamma_t, frictional, damped, band_f)
            if evaluated or closing or drift:
                _band_steps(bounds, q_start, u_start, x, v, w, radii, meff, box, row_start, nbr,
                            shift, spring, du, dth, c, kn, kt, mu, gamma_n, gamma_t, frictional,
                            damped, force, torque, evaluated, closing, drift, mass, inertia, x0,
                            lam_x, lam_y, lam_xy, dt, background_damping, band_f, in_k, in_q,
                            band_out, band_cycles)
                for b in range(band_out.shape[0]):
                    finite += band_out[b, 0]
                    d2max = max(d2max, band_out[b, 1])
        else:
            if evaluated:
                _pair_forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du,
                                      dth, c, kn, kt, mu, gamma_n, gamma_t, frictional, damped,
                                      pair_f, no_counts, no_fn)
            if evaluated or closing or drift:
                _gather_advance(x, v, w, force, torque, mass, inertia, radii, x0, lam_x, lam_y,
                                lam_xy, dt, background_damping, evaluated, closing, drift,
                                frictional, pair_f, inc_start, inc_entries, acc, alpha, chunk_out)
                for k in range(chunk_out.shape[0]):
                    finite += chunk_out[k, 0]
                    d2max = max(d2max, chunk_out[k, 1])
        if evaluated:
            if first:
                disp[:, :] = 0.0
                if frictional:
                    dtheta[:] = 0.0
            flags[FLAG_FORCES_CURRENT] = 1
        first = False
        if closing:
            flags[FLAG_HALF_KICK] = 0
            done += 1
            if not np.isfinite(finite):
                return STATUS_NONFINITE, done
        if not drift:
            return STATUS_DONE, done
        flags[FLAG_HALF_KICK] = 1
        flags[FLAG_FORCES_CURRENT] = 0
        if 2.0 * np.sqrt(d2max) + affine >= skin:
            # the next call evaluates the forces first: leave it the slips of this drift
            for i in range(n):
                disp[i, 0] = dt * v[i, 0]
                disp[i, 1] = dt * v[i, 1]
                if frictional:
                    dtheta[i] = dt * w[i]
            return STATUS_REBUILD, done


@njit(**JIT)
def _md_run(nsteps, dt, background_damping, particles, vlist, box, law, frictional, damped,
            parallel, inc_start, inc_entries, pair_f, flags, band_share):
    """Velocity Verlet for up to ``nsteps`` steps: returns (status, steps done).

    ``particles`` (arrays.ParticleArrays) and ``vlist`` (arrays.VerletArrays) are changed in
    place; ``box`` is the cell ``(Lx, Ly, xy)``; ``background_damping`` is a rate (1/time) on
    every velocity; ``inc_start``, ``inc_entries`` (forces._incidence) and ``pair_f [m, 3]`` are
    the parallel work arrays, None for a serial run (then the parallel kernels are never
    compiled); ``parallel`` is then the number of threads. ``band_share [parallel]`` is the
    fraction of the work each band gets (forces._bands; another length: even), moved after a
    banded call toward equal times of the bands (forces._rebalance).

    In parallel, the rows are cut into one band per thread. When the disks are in spatial order
    (kept so by the caller, or as a packing was made), few pairs cross the bands' borders, and
    the steps run on the bands of the arrays as they are (_md_loop). Otherwise (more than
    ``BAND_BORDER_MAX`` of the entries across) they run on copies of the state and the list in
    cell order: each thread then works on a band of space, its particles' partners are mostly
    its own, so the pair pass rarely reads what the other thread has just written and no cache
    line is written by two threads. Pairs are evaluated from the same numbers and summed per
    particle in the canonical order, so the results are those of the serial kernel, bit for bit.
    The copies go back once per call, that is once per list build.
    """
    x, v, w, force, torque, mass, inertia, radii, disp, dtheta = particles
    row_start, nbr, shift, spring, x0, box0, reach, skin = vlist
    lam_x, lam_y, lam_xy, norm = affine_map(box, box0)
    affine = reach * norm
    meff = _pair_meff(mass, row_start, nbr, damped)
    none = np.empty(0, np.int64)
    no_cycles = np.empty(0)
    if pair_f is not None:
        nband = max(parallel, 1)
        share = band_share if band_share.shape[0] == nband else np.full(nband, 1.0 / nband)
        bands = _bands(row_start, nbr, nband, share)
        if bands[0].shape[0] > 2 and bands[1].shape[0] <= BAND_BORDER_MAX * nbr.shape[0]:
            status, done = _md_loop(nsteps, dt, background_damping, x, v, w, force, torque, mass,
                                    inertia, radii, box, row_start, nbr, shift, spring, disp,
                                    dtheta, x0, lam_x, lam_y, lam_xy, affine, skin, meff, law,
                                    frictional, damped, inc_start, inc_entries, pair_f, flags,
                                    bands)
            if done >= BAND_REBALANCE_STEPS:
                _rebalance(bands[0], row_start, bands[7], share)
            return status, done
        # the first evaluation will use up the pending slips
        consumed = flags[FLAG_FORCES_CURRENT] == 0
        order = _cell_order(x, box, reach)
        row_s, nbr_s, shift_s, spring_s, meff_s, pmap, inc_start_s, inc_s = _storage_list(
            order, row_start, nbr, shift, spring, meff, inc_start, inc_entries)
        xs, vs, ws, fs, ts = x[order], v[order], w[order], force[order], torque[order]
        status, done = _md_loop(nsteps, dt, background_damping, xs, vs, ws, fs, ts, mass[order],
                                inertia[order], radii[order], box, row_s, nbr_s, shift_s,
                                spring_s, disp[order], dtheta[order], x0[order], lam_x, lam_y,
                                lam_xy, affine, skin, meff_s, law, frictional, damped,
                                inc_start_s, inc_s, pair_f, flags,
                                (none, none, none, none, none, none, none, no_cycles))
        for q in range(order.shape[0]):
            i = order[q]
            x[i, 0], x[i, 1] = xs[q, 0], xs[q, 1]
            v[i, 0], v[i, 1] = vs[q, 0], vs[q, 1]
            force[i, 0], force[i, 1] = fs[q, 0], fs[q, 1]
            w[i] = ws[q]
            torque[i] = ts[q]
        if frictional:
            for p in range(nbr.shape[0]):
                spring[p] = spring_s[pmap[p]]
        # the slips left for the next call, as _md_loop leaves them: dt v on REBUILD, else none
        if status == STATUS_REBUILD or consumed:
            rebuild = status == STATUS_REBUILD
            for i in range(x.shape[0]):
                disp[i, 0] = dt * v[i, 0] if rebuild else 0.0
                disp[i, 1] = dt * v[i, 1] if rebuild else 0.0
                if frictional:
                    dtheta[i] = dt * w[i] if rebuild else 0.0
        return status, done
    return _md_loop(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia, radii,
                    box, row_start, nbr, shift, spring, disp, dtheta, x0, lam_x, lam_y, lam_xy,
                    affine, skin, meff, law, frictional, damped, None, None, None, flags,
                    (none, none, none, none, none, none, none, no_cycles))
