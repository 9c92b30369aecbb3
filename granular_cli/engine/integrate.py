"""Integrators: velocity Verlet (MD) and FIRE 2.0 (quasi-static relaxation).

Both kernels run until they finish or until the neighbour list goes stale; then they return
``STATUS_REBUILD`` and the caller rebuilds and calls again with the same state arrays.

Each loop iteration, written out once (``flags[0]``: a half kick is pending, ``flags[1]``:
forces are current)::

    velocity Verlet                         FIRE 2.0 (Guenole et al. 2020, semi-implicit Euler)
    if not forces current: F = F(x, disp)   if not forces current: F = F(x, disp)
    if half kick pending: v += dt/2 F/m     if converged or it == max_iter: return
    if steps == n: return                   P = F.v; adapt dt, alpha; on P <= 0: x -= dt/2 v, v = 0
    v += dt/2 F/m; disp = dt v; x += disp   v += dt F/m; mix v; disp += dt v; x += dt v
    if list stale: return REBUILD           if list stale: return REBUILD

Rotations (and the slip ``dtheta``) are integrated only when the contact law is frictional.
FIRE treats the generalised vector (v, a w) with forces (F, T/a), so both have force units.

Velocity Verlet does the closing half kick of one step, the opening half kick of the next and
the drift in one pass over the particles (``_advance``), with ``F/m`` computed once for both
kicks, and takes the largest displacement since the list build in the same pass. Within a
call, its slips are ``dt v`` read from the velocities (the forces take ``c = dt``); ``disp`` is
written only when the kernel returns with forces pending. A non-finite velocity stops the run
at the end of the pass in which it appeared.
"""

import numba
import numpy as np

from ._config import (JIT, JIT_PARALLEL, STATUS_CONVERGED, STATUS_DONE, STATUS_MAX_ITER,
                      STATUS_NONFINITE, STATUS_REBUILD, STATUS_STALLED, njit)
from .forces import _forces_parallel, _forces_serial, _pair_forces_parallel
from .neighbors import _max_nonaffine_displacement


@njit(**JIT)
def _stale(x, x0, box, box0, reach, skin):
    lam_x = box[0] / box0[0]
    lam_y = box[1] / box0[1]
    d = _max_nonaffine_displacement(x, x0, lam_x, lam_y)
    return 2.0 * d + reach * max(abs(lam_x - 1.0), abs(lam_y - 1.0)) >= skin


@njit(**JIT)
def _eval(x, v, w, radii, mass, box, row_start, nbr, shift, spring, du, dth, c, law,
          frictional, damped, force, torque, parallel, inc_start, inc_entries, pair_f):
    """Forces from the current state, the springs advancing by the slips ``c du``, ``c dth``."""
    kn, kt, mu, gamma_n, gamma_t = law[0], law[1], law[2], law[3], law[4]
    if parallel:
        return _forces_parallel(x, v, w, radii, mass, box, row_start, nbr, shift, spring, du,
                                dth, c, kn, kt, mu, gamma_n, gamma_t, frictional, damped, force,
                                torque, inc_start, inc_entries, pair_f)
    return _forces_serial(x, v, w, radii, mass, box, row_start, nbr, shift, spring, du, dth, c,
                          kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque)


@njit(**JIT)
def _eval_pending(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp, dtheta, law,
                  frictional, damped, force, torque, parallel, inc_start, inc_entries, pair_f):
    """Forces from the current state, consuming the accumulated displacements."""
    nc, fn_sum = _eval(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp, dtheta,
                       1.0, law, frictional, damped, force, torque, parallel, inc_start,
                       inc_entries, pair_f)
    disp[:, :] = 0.0
    if frictional:
        dtheta[:] = 0.0
    return nc, fn_sum


@njit(inline="always", **JIT)
def _kick(u, a, h, damping):
    """One half kick ``u += h (a - damping u)`` of a velocity component with acceleration a."""
    return u + h * (a - damping * u)


@njit(**JIT)
def _advance_serial(x, v, w, force, torque, mass, inertia, x0, lam_x, lam_y, dt, damping,
                    closing, drift, frictional):
    """Closing half kick (if ``closing``), then opening half kick and drift (if ``drift``).

    Returns (sum of the closing-kicked velocities, for the finiteness check; largest squared
    displacement ``|x - lam x0|^2`` after the drift).
    """
    h = 0.5 * dt
    finite = 0.0
    d2max = 0.0
    for i in range(x.shape[0]):
        m = mass[i]
        ax = force[i, 0] / m
        ay = force[i, 1] / m
        vx = v[i, 0]
        vy = v[i, 1]
        if closing:
            vx = _kick(vx, ax, h, damping)
            vy = _kick(vy, ay, h, damping)
            finite += vx + vy
        if drift:
            vx = _kick(vx, ax, h, damping)
            vy = _kick(vy, ay, h, damping)
            xx = x[i, 0] + dt * vx
            yy = x[i, 1] + dt * vy
            x[i, 0] = xx
            x[i, 1] = yy
            ex = xx - lam_x * x0[i, 0]
            ey = yy - lam_y * x0[i, 1]
            d2 = ex * ex + ey * ey
            if d2 > d2max:
                d2max = d2
        v[i, 0] = vx
        v[i, 1] = vy
        if frictional:
            alpha = torque[i] / inertia[i]
            wi = w[i]
            if closing:
                wi = _kick(wi, alpha, h, damping)
            if drift:
                wi = _kick(wi, alpha, h, damping)
            w[i] = wi
    return finite, d2max


@njit(**JIT_PARALLEL)
def _gather_advance(x, v, w, force, torque, mass, inertia, radii, x0, lam_x, lam_y, dt, damping,
                    closing, drift, frictional, pair_f, inc_start, inc_entries, chunk_out):
    """The parallel twin of ``_gather`` followed by ``_advance_serial``, per particle in one
    pass; ``chunk_out [c, 2]`` receives each chunk's (finite sum, largest squared displacement)."""
    n = x.shape[0]
    h = 0.5 * dt
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        finite = 0.0
        d2max = 0.0
        for k in range(c * n // nchunk, (c + 1) * n // nchunk):
            fx = 0.0
            fy = 0.0
            tq = 0.0
            ak = radii[k]
            for u in range(np.uint64(inc_start[k]), np.uint64(inc_start[k + 1])):
                e = np.uint64(inc_entries[u])
                p = e >> np.uint64(1)
                if e & np.uint64(1):
                    fx -= pair_f[p, 0]
                    fy -= pair_f[p, 1]
                else:
                    fx += pair_f[p, 0]
                    fy += pair_f[p, 1]
                tq += ak * pair_f[p, 2]
            force[k, 0] = fx
            force[k, 1] = fy
            torque[k] = tq if frictional else 0.0
            m = mass[k]
            ax = fx / m
            ay = fy / m
            vx = v[k, 0]
            vy = v[k, 1]
            if closing:
                vx = _kick(vx, ax, h, damping)
                vy = _kick(vy, ay, h, damping)
                finite += vx + vy
            if drift:
                vx = _kick(vx, ax, h, damping)
                vy = _kick(vy, ay, h, damping)
                xx = x[k, 0] + dt * vx
                yy = x[k, 1] + dt * vy
                x[k, 0] = xx
                x[k, 1] = yy
                ex = xx - lam_x * x0[k, 0]
                ey = yy - lam_y * x0[k, 1]
                d2 = ex * ex + ey * ey
                if d2 > d2max:
                    d2max = d2
            v[k, 0] = vx
            v[k, 1] = vy
            if frictional:
                alpha = tq / inertia[k]
                wk = w[k]
                if closing:
                    wk = _kick(wk, alpha, h, damping)
                if drift:
                    wk = _kick(wk, alpha, h, damping)
                w[k] = wk
        chunk_out[c, 0] = finite
        chunk_out[c, 1] = d2max


@njit(**JIT)
def _md_run(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia, radii, box,
            row_start, nbr, shift, spring, disp, dtheta, x0, box0, reach, skin, law, frictional,
            damped, parallel, inc_start, inc_entries, pair_f, flags):
    """Velocity Verlet for up to ``nsteps`` steps: returns (status, steps done)."""
    n = x.shape[0]
    done = 0
    kn, kt, mu, gamma_n, gamma_t = law[0], law[1], law[2], law[3], law[4]
    lam_x = box[0] / box0[0]
    lam_y = box[1] / box0[1]
    affine = reach * max(abs(lam_x - 1.0), abs(lam_y - 1.0))
    # parallel work arrays: per-chunk reductions; per-row statistics are not needed here
    chunk_out = np.zeros((max(4 * numba.get_num_threads(), 1), 2))
    no_stats = np.empty(0, np.int64)
    no_fn = np.empty(0)
    while True:
        # the closing half kick that ends the run is done alone, without the next drift
        closing = flags[0] == 1
        drift = (done + 1 < nsteps) if closing else (done < nsteps)
        if flags[1] == 0:
            if flags[0] == 1 and False:
                pass
        if flags[1] == 0 and not pending_done(flags):
            pass
        break
    return STATUS_DONE, done
