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

How velocity Verlet does it, with the same arithmetic: the closing half kick of a step, the
opening half kick of the next and the drift are one pass over the particles, with ``F/m`` and
``T/I`` computed once for both kicks (in a loop of their own, which the compiler vectorises),
and the largest displacement since the list build is taken in the same pass. Within a call the
slips are ``dt v``, read from the velocities (the force kernels take ``c = dt``); ``disp`` is
written only when the kernel returns with forces pending. The reduced masses of the list
entries are computed once per call. A non-finite velocity stops the run at the end of the pass
in which it appeared.

With ``parallel``  the kernel first copies the state and the list into
cell order, so that each thread works on a band of space; the pairs are evaluated in parallel
into per-pair buffers and the per-particle gather of their forces (in the canonical pair order,
hence bitwise the serial sums) is fused with the kicks and the drift. The copies go back when
the kernel returns, once per list build.
"""

import numba
import numpy as np

from ._config import (FLAG_FORCES_CURRENT, FLAG_HALF_KICK, JIT, JIT_PARALLEL,
                      LAW_GAMMA_N, LAW_GAMMA_T, LAW_KN, LAW_KT, LAW_MU, PARALLEL_CHUNKS, STATUS_DONE,
                      STATUS_NONFINITE, STATUS_REBUILD, njit)
from .forces import _forces_serial, _pair_forces_parallel, _pair_meff
from .neighbors import _cell_order, _storage_list, affine_map


@njit(inline="always", **JIT)
def _kick(u, a, h, damping):
    """One half kick ``u += h (a - damping u)`` of a velocity component with acceleration a."""
    return u + h * (a - damping * u)


@njit(inline="always", **JIT)
def _advance_one(vx, vy, wi, ax, ay, alpha, h, damping, closing, drift, frictional):
    """The kicks of one particle: (vx, vy, w, vx + vy after the closing kick)."""
    fin = 0.0
    if closing:
        vx = _kick(vx, ax, h, damping)
        vy = _kick(vy, ay, h, damping)
        fin = vx + vy
        if frictional:
            wi = _kick(wi, alpha, h, damping)
    if drift:
        vx = _kick(vx, ax, h, damping)
        vy = _kick(vy, ay, h, damping)
        if frictional:
            wi = _kick(wi, alpha, h, damping)
    return vx, vy, wi, fin


@njit(**JIT)
def _advance_serial(x, v, w, force, torque, mass, inertia, x0, lam_x, lam_y, lam_xy, dt,
                    damping, closing, drift, frictional, acc, alpha):
    """Closing half kick (if ``closing``), then opening half kick and drift (if ``drift``).

    ``acc [n, 2]`` and ``alpha [n]`` are work arrays. Returns (sum of the closing-kicked
    velocities, for the finiteness check; largest squared displacement ``|x - M x0|^2`` with
    ``M = [[lam_x, lam_xy], [0, lam_y]]`` the cell's map since the list build).
    """
    n = x.shape[0]
    h = 0.5 * dt
    f1 = force.reshape(2 * n)
    a1 = acc.reshape(2 * n)
    for i in range(n):
        m = mass[i]
        a1[2 * i] = f1[2 * i] / m
        a1[2 * i + 1] = f1[2 * i + 1] / m
    if frictional:
        for i in range(n):
            alpha[i] = torque[i] / inertia[i]
    finite = 0.0
    d2max = 0.0
    for i in range(n):
        vx, vy, wi, fin = _advance_one(v[i, 0], v[i, 1], w[i] if frictional else 0.0, a1[2 * i],
                                       a1[2 * i + 1], alpha[i] if frictional else 0.0, h,
                                       damping, closing, drift, frictional)
        finite += fin
        v[i, 0] = vx
        v[i, 1] = vy
        if frictional:
            w[i] = wi
        if drift:
            xx = x[i, 0] + dt * vx
            yy = x[i, 1] + dt * vy
            x[i, 0] = xx
            x[i, 1] = yy
            ex = xx - (lam_x * x0[i, 0] + lam_xy * x0[i, 1])
            ey = yy - lam_y * x0[i, 1]
            d2 = ex * ex + ey * ey
            if d2 > d2max:
                d2max = d2
    return finite, d2max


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
                vx, vy, wk, fin = _advance_one(v[k, 0], v[k, 1], w[k] if frictional else 0.0,
                                               a1[2 * k], a1[2 * k + 1],
                                               alpha[k] if frictional else 0.0, h, damping,
                                               closing, drift, frictional)
                finite += fin
                v[k, 0] = vx
                v[k, 1] = vy
                if frictional:
                    w[k] = wk
                if drift:
                    xx = x[k, 0] + dt * vx
                    yy = x[k, 1] + dt * vy
                    x[k, 0] = xx
                    x[k, 1] = yy
                    ex = xx - (lam_x * x0[k, 0] + lam_xy * x0[k, 1])
                    ey = yy - lam_y * x0[k, 1]
                    d2 = ex * ex + ey * ey
                    if d2 > d2max:
                        d2max = d2
        chunk_out[c, 0] = finite
        chunk_out[c, 1] = d2max


@njit(**JIT)
def _md_loop(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia, radii, box,
             row_start, nbr, shift, spring, disp, dtheta, x0, lam_x, lam_y, lam_xy, affine, skin,
             meff, law, frictional, damped, inc_start, inc_entries, pair_f, flags):
    """The steps of ``_md_run``: serially on the state's arrays (``pair_f`` None) or in parallel
    on copies in storage order (``pair_f`` an array). Which one is decided by the type, so each
    compiled version holds only its own kernels."""
    n = x.shape[0]
    kn, kt, mu = law[LAW_KN], law[LAW_KT], law[LAW_MU]
    gamma_n, gamma_t = law[LAW_GAMMA_N], law[LAW_GAMMA_T]
    done = 0
    acc = np.empty((n, 2))
    alpha = np.empty(n if frictional else 0)
    # chunks of the parallel pass (a constant: numba.get_num_threads() would make this uncacheable)
    chunk_out = np.zeros((PARALLEL_CHUNKS, 2))
    no_counts = np.empty(0, np.int64)
    no_fn = np.empty(0)
    first = True
    while True:
        closing = flags[FLAG_HALF_KICK] == 1
        drift = (done + 1 < nsteps) if closing else (done < nsteps)
        evaluated = flags[FLAG_FORCES_CURRENT] == 0
        if evaluated:
            # the first evaluation consumes the slips pending from before this call; later ones
            # follow a drift by dt v
            du, dth, c = (disp, dtheta, 1.0) if first else (v, w, dt)
            if pair_f is not None:
                _pair_forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du,
                                      dth, c, kn, kt, mu, gamma_n, gamma_t, frictional, damped,
                                      pair_f, no_counts, no_fn)
            else:
                _forces_serial(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth,
                               c, kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque)
            if first:
                disp[:, :] = 0.0
                if frictional:
                    dtheta[:] = 0.0
            flags[FLAG_FORCES_CURRENT] = 1
        first = False
        finite = 0.0
        d2max = 0.0
        if pair_f is not None:
            if evaluated or closing or drift:
                _gather_advance(x, v, w, force, torque, mass, inertia, radii, x0, lam_x, lam_y,
                                lam_xy, dt, background_damping, evaluated, closing, drift,
                                frictional, pair_f, inc_start, inc_entries, acc, alpha, chunk_out)
                for k in range(chunk_out.shape[0]):
                    finite += chunk_out[k, 0]
                    d2max = max(d2max, chunk_out[k, 1])
        else:
            if closing or drift:
                finite, d2max = _advance_serial(x, v, w, force, torque, mass, inertia, x0, lam_x,
                                                lam_y, lam_xy, dt, background_damping, closing,
                                                drift, frictional, acc, alpha)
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
            parallel, inc_start, inc_entries, pair_f, flags):
    """Velocity Verlet for up to ``nsteps`` steps: returns (status, steps done).

    ``particles`` (arrays.ParticleArrays) and ``vlist`` (arrays.VerletArrays) are changed in
    place; ``box`` is the cell ``(Lx, Ly, xy)``; ``background_damping`` is a rate (1/time) on every velocity; ``inc_start``,
    ``inc_entries`` (forces._incidence) and ``pair_f [m, 3]`` are the parallel work arrays, None
    for a serial run (then the parallel kernels are never compiled). With them, ``parallel``
    True copies the state into cell order first (below); False runs the parallel kernels on the
    arrays as they are, for a caller that keeps the disks in spatial order.

    In parallel, the steps run on copies of the state and the list in cell order: each thread
    then works on a band of space, its particles' partners are mostly its own, so the pair pass
    rarely reads what the other thread has just written and no cache line is written by two
    threads. Pairs are evaluated from the same numbers and summed per particle in the canonical
    order, so the results are those of the serial kernel, bit for bit. The copies go back once
    per call, that is once per list build.
    """
    x, v, w, force, torque, mass, inertia, radii, disp, dtheta = particles
    row_start, nbr, shift, spring, x0, box0, reach, skin = vlist
    lam_x, lam_y, lam_xy, norm = affine_map(box, box0)
    affine = reach * norm
    meff = _pair_meff(mass, row_start, nbr, damped)
    if pair_f is not None:
        if parallel:
            # the first evaluation will use up the pending slips
            consumed = flags[FLAG_FORCES_CURRENT] == 0
            order = _cell_order(x, box, reach)
            row_s, nbr_s, shift_s, spring_s, meff_s, pmap, inc_start_s, inc_s = _storage_list(
                order, row_start, nbr, shift, spring, meff, inc_start, inc_entries)
            xs, vs, ws, fs, ts = x[order], v[order], w[order], force[order], torque[order]
            status, done = _md_loop(nsteps, dt, background_damping, xs, vs, ws, fs, ts,
                                    mass[order], inertia[order], radii[order], box, row_s, nbr_s,
                                    shift_s, spring_s, disp[order], dtheta[order], x0[order],
                                    lam_x, lam_y, lam_xy, affine, skin, meff_s, law, frictional,
                                    damped, inc_start_s, inc_s, pair_f, flags)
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
        # in place: the caller keeps the disks in spatial order itself (relabel.py)
        return _md_loop(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia,
                        radii, box, row_start, nbr, shift, spring, disp, dtheta, x0, lam_x, lam_y,
                        lam_xy, affine, skin, meff, law, frictional, damped, inc_start,
                        inc_entries, pair_f, flags)
    return _md_loop(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia, radii,
                    box, row_start, nbr, shift, spring, disp, dtheta, x0, lam_x, lam_y, lam_xy,
                    affine, skin, meff, law, frictional, damped, None, None, None, flags)
