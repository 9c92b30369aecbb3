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
"""

import numpy as np

from ._config import (JIT, STATUS_CONVERGED, STATUS_DONE, STATUS_MAX_ITER, STATUS_NONFINITE,
                      STATUS_REBUILD, STATUS_STALLED, njit)
from .forces import _forces_parallel, _forces_serial
from .neighbors import _max_nonaffine_displacement


@njit(**JIT)
def _stale(x, x0, box, box0, reach, skin):
    lam_x = box[0] / box0[0]
    lam_y = box[1] / box0[1]
    d = _max_nonaffine_displacement(x, x0, lam_x, lam_y)
    return 2.0 * d + reach * max(abs(lam_x - 1.0), abs(lam_y - 1.0)) >= skin


@njit(**JIT)
def _eval(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp, dtheta, law,
          frictional, damped, force, torque, parallel, inc_start, inc_entries, pair_f):
    """Forces from the current state, consuming the accumulated displacements."""
    kn, kt, mu, gamma_n, gamma_t = law[0], law[1], law[2], law[3], law[4]
    if parallel:
        nc, fn_sum = _forces_parallel(x, v, w, radii, mass, box, row_start, nbr, shift, spring,
                                      disp, dtheta, kn, kt, mu, gamma_n, gamma_t, frictional,
                                      damped, force, torque, inc_start, inc_entries, pair_f)
    else:
        nc, fn_sum = _forces_serial(x, v, w, radii, mass, box, row_start, nbr, shift, spring,
                                    disp, dtheta, kn, kt, mu, gamma_n, gamma_t, frictional,
                                    damped, force, torque)
    disp[:, :] = 0.0
    if frictional:
        dtheta[:] = 0.0
    return nc, fn_sum


@njit(**JIT)
def _md_run(nsteps, dt, background_damping, x, v, w, force, torque, mass, inertia, radii, box,
            row_start, nbr, shift, spring, disp, dtheta, x0, box0, reach, skin, law, frictional,
            damped, parallel, inc_start, inc_entries, pair_f, flags):
    """Velocity Verlet for up to ``nsteps`` steps: returns (status, steps done)."""
    n = x.shape[0]
    done = 0
    h = 0.5 * dt
    while True:
        if flags[1] == 0:
            _eval(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp, dtheta, law,
                  frictional, damped, force, torque, parallel, inc_start, inc_entries, pair_f)
            flags[1] = 1
        if flags[0] == 1:
            finite = 0.0
            for i in range(n):
                v[i, 0] += h * (force[i, 0] / mass[i] - background_damping * v[i, 0])
                v[i, 1] += h * (force[i, 1] / mass[i] - background_damping * v[i, 1])
                finite += v[i, 0] + v[i, 1]
                if frictional:
                    w[i] += h * (torque[i] / inertia[i] - background_damping * w[i])
            flags[0] = 0
            done += 1
            if not np.isfinite(finite):
                return STATUS_NONFINITE, done
        if done >= nsteps:
            return STATUS_DONE, done
        for i in range(n):
            v[i, 0] += h * (force[i, 0] / mass[i] - background_damping * v[i, 0])
            v[i, 1] += h * (force[i, 1] / mass[i] - background_damping * v[i, 1])
            disp[i, 0] = dt * v[i, 0]
            disp[i, 1] = dt * v[i, 1]
            x[i, 0] += disp[i, 0]
            x[i, 1] += disp[i, 1]
            if frictional:
                w[i] += h * (torque[i] / inertia[i] - background_damping * w[i])
                dtheta[i] = dt * w[i]
        flags[0] = 1
        flags[1] = 0
        if _stale(x, x0, box, box0, reach, skin):
            return STATUS_REBUILD, done


@njit(**JIT)
def _residual(force, torque, radii, frictional):
    """Largest |F_i| and |T_i| / a_i."""
    r2 = 0.0
    for i in range(force.shape[0]):
        f2 = force[i, 0] * force[i, 0] + force[i, 1] * force[i, 1]
        if f2 > r2:
            r2 = f2
        if frictional:
            t = abs(torque[i]) / radii[i]
            if t * t > r2:
                r2 = t * t
    return np.sqrt(r2)


@njit(**JIT)
def _fire_run(max_iter, ftol, ftol_abs, fire, params, x, v, w, force, torque, mass, inertia,
              radii, box, row_start, nbr, shift, spring, disp, dtheta, x0, box0, reach, skin,
              law, frictional, damped, parallel, inc_start, inc_entries, pair_f, flags, out):
    """FIRE 2.0 until ``residual <= max(ftol * <|f_n|>, ftol_abs)``.

    ``fire = [dt, alpha, n_pos, n_neg, iterations]`` carries the minimiser's state between calls;
    ``params = [dt_max, dt_min, f_inc, f_dec, alpha0, f_alpha, n_delay, n_neg_max]``.
    ``out = [residual, mean |f_n|, contacts]`` on return. Returns the status code.
    """
    n = x.shape[0]
    dt_max, dt_min, f_inc, f_dec = params[0], params[1], params[2], params[3]
    alpha0, f_alpha, n_delay, n_neg_max = params[4], params[5], params[6], params[7]
    while True:
        if flags[1] == 0:
            nc, fn_sum = _eval(x, v, w, radii, mass, box, row_start, nbr, shift, spring, disp,
                               dtheta, law, frictional, damped, force, torque, parallel,
                               inc_start, inc_entries, pair_f)
            flags[1] = 1
            out[1] = fn_sum / nc if nc > 0 else 0.0
            out[2] = nc
        res = _residual(force, torque, radii, frictional)
        out[0] = res
        if not np.isfinite(res):
            return STATUS_NONFINITE
        if res <= max(ftol * out[1], ftol_abs):
            return STATUS_CONVERGED
        if fire[4] >= max_iter:
            return STATUS_MAX_ITER
        dt, alpha = fire[0], fire[1]
        power = 0.0
        for i in range(n):
            power += force[i, 0] * v[i, 0] + force[i, 1] * v[i, 1]
            if frictional:
                power += torque[i] * w[i]
        if power > 0.0:
            fire[2] += 1
            fire[3] = 0
            if fire[2] > n_delay:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            fire[2] = 0
            fire[3] += 1
            if fire[3] > n_neg_max:
                return STATUS_STALLED
            if fire[4] >= n_delay:  # the initial delay of FIRE 2.0
                if dt * f_dec >= dt_min:
                    dt *= f_dec
                alpha = alpha0
            for i in range(n):
                disp[i, 0] -= 0.5 * dt * v[i, 0]
                disp[i, 1] -= 0.5 * dt * v[i, 1]
                x[i, 0] -= 0.5 * dt * v[i, 0]
                x[i, 1] -= 0.5 * dt * v[i, 1]
                v[i, 0] = 0.0
                v[i, 1] = 0.0
                if frictional:
                    dtheta[i] -= 0.5 * dt * w[i]
                    w[i] = 0.0
        # semi-implicit Euler kick, then the FIRE mixing on the generalised vectors
        vnorm2 = 0.0
        fnorm2 = 0.0
        for i in range(n):
            v[i, 0] += dt * force[i, 0] / mass[i]
            v[i, 1] += dt * force[i, 1] / mass[i]
            vnorm2 += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
            fnorm2 += force[i, 0] * force[i, 0] + force[i, 1] * force[i, 1]
            if frictional:
                w[i] += dt * torque[i] / inertia[i]
                vnorm2 += (radii[i] * w[i]) ** 2
                fnorm2 += (torque[i] / radii[i]) ** 2
        if power > 0.0 and fnorm2 > 0.0:
            scale = alpha * np.sqrt(vnorm2 / fnorm2)
            for i in range(n):
                v[i, 0] = (1.0 - alpha) * v[i, 0] + scale * force[i, 0]
                v[i, 1] = (1.0 - alpha) * v[i, 1] + scale * force[i, 1]
                if frictional:
                    w[i] = (1.0 - alpha) * w[i] + scale * torque[i] / (radii[i] * radii[i])
        for i in range(n):
            disp[i, 0] += dt * v[i, 0]
            disp[i, 1] += dt * v[i, 1]
            x[i, 0] += dt * v[i, 0]
            x[i, 1] += dt * v[i, 1]
            if frictional:
                dtheta[i] += dt * w[i]
        fire[0], fire[1] = dt, alpha
        fire[4] += 1
        flags[1] = 0
        if _stale(x, x0, box, box0, reach, skin):
            return STATUS_REBUILD
