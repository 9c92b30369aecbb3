"""FIRE 2.0 (Guenole et al., Comput. Mater. Sci. 175, 109584, 2020): the quasi-static relaxation.

One iteration, written out once (the loop order of ``_fire_run``; ``flags`` as in
integrate.py)::

    if not forces current: F = F(x, disp)          (serial or parallel force kernels)
    if max(|F|, |T|/a) <= max(ftol <|f_n|>, ftol_abs): converged; if it == max_iter: stop
    P = F . v; adapt dt, alpha; on P <= 0: x -= dt/2 v, v = 0
    v += dt F/m; mix v toward F/|F| |v|; disp += dt v; x += dt v
    if list stale: return REBUILD

FIRE treats the generalised vector (v, a w) with forces (F, T/a), so both have force units. The
per-particle passes run over ``PARALLEL_CHUNKS`` fixed chunks of the particles and every sum
(P, |v|^2, |F|^2) is the sum of the chunks' partial sums in chunk order: the arithmetic is the
same whether the chunks run on one thread (the serial twins) or several (``parallel=True``), so
a relaxation gives bitwise the same result with any number of threads. Which twin runs is chosen
by the type of ``pair_f`` (None: serial), so a serial run never compiles the parallel ones.

FIRE with the cell (``_fire_cell_run``, stress control): the cell strain along ``k`` directions
``D_a`` (upper-triangular 2x2, as components (xx, yy, xy)) joins the generalised vector as the
coordinates ``q_a = ell e_a`` (``H = (I + sum_a e_a D_a) H_start``, positions mapped with it),
with the forces ``f_a = -V (sigma : D_a - s_a) / ell`` and the mass ``m_c``: the enthalpy-like
gradient of ``U - V sum_a s_a e_a``, since an affine strain ``G`` changes the elastic energy by
``V sigma : G``. So ``f_a`` vanishes when the stress along ``D_a`` is the target ``s_a`` (granmod
signs: compression negative). An iteration is that of ``_fire_run`` with the cell coordinates in
P, |v|, |F| and the mixing; the drift of ``q`` maps the positions and the cell by ``I + G``,
``G = sum_a (dt v_a / ell) D_a``, and gives the springs its affine slip. The stress comes from
the same pair forces as the particle forces (the parallel pair kernel fills ``pair_f``, summed
row by row in fixed chunks, so the result does not depend on the thread count either). It stops
when ``max(|F|, |T|/a) <= max(ftol <|f_n|>, ftol_abs)`` and ``max_a |sigma : D_a - s_a| <=
stress_tol``.
"""

import numba
import numpy as np

from ._config import (CP_LENGTH, CP_MASS, CP_STRESS_TOL, OUT_STRESS_RESIDUAL,
                      FIRE_ALPHA, FIRE_DT, FIRE_ITERATIONS, FIRE_N_NEG, FIRE_N_POS,
                      FLAG_FORCES_CURRENT, FP_ALPHA0, FP_DT_MAX, FP_DT_MIN, FP_F_ALPHA, FP_F_DEC,
                      FP_F_INC, FP_N_DELAY, FP_N_NEG_MAX, JIT, JIT_PARALLEL, LAW_GAMMA_N,
                      LAW_GAMMA_T, LAW_KN, LAW_KT, LAW_MU, OUT_CONTACTS, OUT_MEAN_FN, OUT_RESIDUAL,
                      PARALLEL_CHUNKS, STATUS_CONVERGED, STATUS_MAX_ITER, STATUS_NONFINITE,
                      STATUS_REBUILD, STATUS_STALLED, njit, twin)
from .forces import _affine_slip, _forces_parallel, _pair_meff
from .rows import _forces_serial
from .neighbors import affine_map


@njit(inline="always", **JIT)
def _eval(x, v, w, radii, meff, box, row_start, nbr, shift, spring, disp, dtheta, law,
          frictional, damped, force, torque, parallel, inc_start, inc_entries, pair_f):
    """Forces from the current state, consuming the accumulated displacements.

    The parallel kernels are only reachable with a ``pair_f`` array: called with ``None`` for the
    parallel work arrays, numba prunes that branch and never compiles them.
    """
    kn, kt, mu = law[LAW_KN], law[LAW_KT], law[LAW_MU]
    gamma_n, gamma_t = law[LAW_GAMMA_N], law[LAW_GAMMA_T]
    nc, fn_sum = 0, 0.0
    if pair_f is not None:
        if parallel:
            nc, fn_sum = _forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift,
                                          spring, disp, dtheta, 1.0, kn, kt, mu, gamma_n,
                                          gamma_t, frictional, damped, force, torque, inc_start,
                                          inc_entries, pair_f)
        else:
            nc, fn_sum = _forces_serial(x, v, w, radii, meff, box, row_start, nbr, shift, spring,
                                        disp, dtheta, 1.0, kn, kt, mu, gamma_n, gamma_t,
                                        frictional, damped, force, torque)
    else:
        nc, fn_sum = _forces_serial(x, v, w, radii, meff, box, row_start, nbr, shift, spring,
                                    disp, dtheta, 1.0, kn, kt, mu, gamma_n, gamma_t, frictional,
                                    damped, force, torque)
    disp[:, :] = 0.0
    if frictional:
        dtheta[:] = 0.0
    return nc, fn_sum


# -- the per-particle passes, each as a serial and a parallel twin --------------------------------

def _residual_power_py(force, torque, v, w, radii, frictional, chunk_out):
    """Per chunk, the largest |F_i|^2 and (|T_i| / a_i)^2 into ``chunk_out[c, 0]`` and the
    power F . v (torques included) into ``chunk_out[c, 1]``: one pass for both, as every
    iteration that does not stop needs both."""
    n = force.shape[0]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        r2 = 0.0
        p = 0.0
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            f2 = force[i, 0] * force[i, 0] + force[i, 1] * force[i, 1]
            if f2 > r2:
                r2 = f2
            p += force[i, 0] * v[i, 0] + force[i, 1] * v[i, 1]
            if frictional:
                t = abs(torque[i]) / radii[i]
                if t * t > r2:
                    r2 = t * t
                p += torque[i] * w[i]
        chunk_out[c, 0] = r2
        chunk_out[c, 1] = p


def _backstep_py(x, v, w, disp, dtheta, dt, frictional, chunk_out):
    """FIRE's reaction to an uphill step: half a step back, velocities to zero."""
    n = x.shape[0]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            disp[i, 0] -= 0.5 * dt * v[i, 0]
            disp[i, 1] -= 0.5 * dt * v[i, 1]
            x[i, 0] -= 0.5 * dt * v[i, 0]
            x[i, 1] -= 0.5 * dt * v[i, 1]
            v[i, 0] = 0.0
            v[i, 1] = 0.0
            if frictional:
                dtheta[i] -= 0.5 * dt * w[i]
                w[i] = 0.0


def _kick_py(v, w, force, torque, mass, inertia, radii, dt, frictional, chunk_out):
    """The semi-implicit Euler kick; per chunk |v|^2 and |F|^2 of the generalised vectors into
    ``chunk_out[c, 0]`` and ``[c, 1]``."""
    n = v.shape[0]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        vnorm2 = 0.0
        fnorm2 = 0.0
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            v[i, 0] += dt * force[i, 0] / mass[i]
            v[i, 1] += dt * force[i, 1] / mass[i]
            vnorm2 += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
            fnorm2 += force[i, 0] * force[i, 0] + force[i, 1] * force[i, 1]
            if frictional:
                w[i] += dt * torque[i] / inertia[i]
                vnorm2 += (radii[i] * w[i]) ** 2
                fnorm2 += (torque[i] / radii[i]) ** 2
        chunk_out[c, 0] = vnorm2
        chunk_out[c, 1] = fnorm2


def _mix_drift_py(x, v, w, force, torque, radii, disp, dtheta, x0, lam_x, lam_y, lam_xy, dt,
                  alpha, scale, mix, frictional, chunk_out):
    """The FIRE mixing (if ``mix``) and the drift; per chunk the largest squared displacement
    |x - M x0|^2 since the list build (``M = [[lam_x, lam_xy], [0, lam_y]]``) into
    ``chunk_out[c, 0]``."""
    n = x.shape[0]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        d2max = 0.0
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            if mix:
                v[i, 0] = (1.0 - alpha) * v[i, 0] + scale * force[i, 0]
                v[i, 1] = (1.0 - alpha) * v[i, 1] + scale * force[i, 1]
                if frictional:
                    w[i] = (1.0 - alpha) * w[i] + scale * torque[i] / (radii[i] * radii[i])
            disp[i, 0] += dt * v[i, 0]
            disp[i, 1] += dt * v[i, 1]
            x[i, 0] += dt * v[i, 0]
            x[i, 1] += dt * v[i, 1]
            if frictional:
                dtheta[i] += dt * w[i]
            ex = x[i, 0] - (lam_x * x0[i, 0] + lam_xy * x0[i, 1])
            ey = x[i, 1] - lam_y * x0[i, 1]
            d2 = ex * ex + ey * ey
            if d2 > d2max:
                d2max = d2
        chunk_out[c, 0] = d2max


_residual_power_serial = njit(inline="always", **JIT)(twin(_residual_power_py, "_serial"))
_residual_power_parallel = njit(**JIT_PARALLEL)(twin(_residual_power_py, "_parallel"))
_backstep_serial = njit(inline="always", **JIT)(twin(_backstep_py, "_serial"))
_backstep_parallel = njit(**JIT_PARALLEL)(twin(_backstep_py, "_parallel"))
_kick_serial = njit(inline="always", **JIT)(twin(_kick_py, "_serial"))
_kick_parallel = njit(**JIT_PARALLEL)(twin(_kick_py, "_parallel"))
_mix_drift_serial = njit(inline="always", **JIT)(twin(_mix_drift_py, "_serial"))
_mix_drift_parallel = njit(**JIT_PARALLEL)(twin(_mix_drift_py, "_parallel"))


@njit(inline="always", **JIT)
def _chunk_sum(chunk_out, col):
    s = 0.0
    for c in range(chunk_out.shape[0]):
        s += chunk_out[c, col]
    return s


@njit(inline="always", **JIT)
def _chunk_max(chunk_out, col):
    m = 0.0
    for c in range(chunk_out.shape[0]):
        m = max(m, chunk_out[c, col])
    return m


@njit(**JIT)
def _fire_run(max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box, law,
              frictional, damped, parallel, inc_start, inc_entries, pair_f, flags, out):
    """FIRE 2.0 until ``residual <= max(ftol * <|f_n|>, ftol_abs)``; returns the status code.

    ``fire`` (``FIRE_*`` places of _config.py) carries the minimiser's state between calls,
    ``fire_params`` (``FP_*``) its settings; ``out`` (``OUT_*``) receives the residual, the mean
    |f_n| and the number of contacts. The other arguments are those of integrate._md_run.
    """
    x, v, w, force, torque, mass, inertia, radii, disp, dtheta = particles
    row_start, nbr, shift, spring, x0, box0, reach, skin = vlist
    dt_max, dt_min = fire_params[FP_DT_MAX], fire_params[FP_DT_MIN]
    f_inc, f_dec = fire_params[FP_F_INC], fire_params[FP_F_DEC]
    alpha0, f_alpha = fire_params[FP_ALPHA0], fire_params[FP_F_ALPHA]
    n_delay, n_neg_max = fire_params[FP_N_DELAY], fire_params[FP_N_NEG_MAX]
    lam_x, lam_y, lam_xy, norm = affine_map(box, box0)
    affine = reach * norm
    meff = _pair_meff(mass, row_start, nbr, damped)
    chunks = np.zeros((PARALLEL_CHUNKS, 2))
    while True:
        if flags[FLAG_FORCES_CURRENT] == 0:
            nc, fn_sum = _eval(x, v, w, radii, meff, box, row_start, nbr, shift, spring, disp,
                               dtheta, law, frictional, damped, force, torque, parallel,
                               inc_start, inc_entries, pair_f)
            flags[FLAG_FORCES_CURRENT] = 1
            out[OUT_MEAN_FN] = fn_sum / nc if nc > 0 else 0.0
            out[OUT_CONTACTS] = nc
        if pair_f is not None:
            _residual_power_parallel(force, torque, v, w, radii, frictional, chunks)
        else:
            _residual_power_serial(force, torque, v, w, radii, frictional, chunks)
        res = np.sqrt(_chunk_max(chunks, 0))
        out[OUT_RESIDUAL] = res
        if not np.isfinite(res):
            return STATUS_NONFINITE
        if res <= max(ftol * out[OUT_MEAN_FN], ftol_abs):
            return STATUS_CONVERGED
        if fire[FIRE_ITERATIONS] >= max_iter:
            return STATUS_MAX_ITER
        dt, alpha = fire[FIRE_DT], fire[FIRE_ALPHA]
        power = _chunk_sum(chunks, 1)
        if power > 0.0:
            fire[FIRE_N_POS] += 1
            fire[FIRE_N_NEG] = 0
            if fire[FIRE_N_POS] > n_delay:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            fire[FIRE_N_POS] = 0
            fire[FIRE_N_NEG] += 1
            if fire[FIRE_N_NEG] > n_neg_max:
                return STATUS_STALLED
            if fire[FIRE_ITERATIONS] >= n_delay:  # the initial delay of FIRE 2.0
                if dt * f_dec >= dt_min:
                    dt *= f_dec
                alpha = alpha0
            if pair_f is not None:
                _backstep_parallel(x, v, w, disp, dtheta, dt, frictional, chunks)
            else:
                _backstep_serial(x, v, w, disp, dtheta, dt, frictional, chunks)
        # semi-implicit Euler kick, then the FIRE mixing on the generalised vectors and the drift
        if pair_f is not None:
            _kick_parallel(v, w, force, torque, mass, inertia, radii, dt, frictional, chunks)
        else:
            _kick_serial(v, w, force, torque, mass, inertia, radii, dt, frictional, chunks)
        vnorm2 = _chunk_sum(chunks, 0)
        fnorm2 = _chunk_sum(chunks, 1)
        mix = power > 0.0 and fnorm2 > 0.0
        scale = alpha * np.sqrt(vnorm2 / fnorm2) if mix else 0.0
        if pair_f is not None:
            _mix_drift_parallel(x, v, w, force, torque, radii, disp, dtheta, x0, lam_x, lam_y,
                                lam_xy, dt, alpha, scale, mix, frictional, chunks)
        else:
            _mix_drift_serial(x, v, w, force, torque, radii, disp, dtheta, x0, lam_x, lam_y,
                              lam_xy, dt, alpha, scale, mix, frictional, chunks)
        d2max = _chunk_max(chunks, 0)  # the displacement criterion of the list's staleness
        fire[FIRE_DT], fire[FIRE_ALPHA] = dt, alpha
        fire[FIRE_ITERATIONS] += 1
        flags[FLAG_FORCES_CURRENT] = 0
        if 2.0 * np.sqrt(d2max) + affine >= skin:
            return STATUS_REBUILD


# -- FIRE with the cell ---------------------------------------------------------------------------

def _virial_py(x, box, row_start, nbr, shift, pair_f, chunk_out):
    """Per chunk of rows, ``sum_p f_p l_p^T`` (components xx, xy, yx, yy) of the list entries'
    forces on i ``pair_f[p, :2]`` and branch vectors, into ``chunk_out[c, 0:4]``."""
    n = x.shape[0]
    lx, ly, xy = box[0], box[1], box[2]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        sxx = sxy = syx = syy = 0.0
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            for p in range(np.uint64(row_start[i]), np.uint64(row_start[i + 1])):
                fx, fy = pair_f[p, 0], pair_f[p, 1]
                if fx == 0.0 and fy == 0.0:
                    continue
                j = nbr[p]
                dx = x[j, 0] + shift[p, 0] * lx + shift[p, 1] * xy - x[i, 0]
                dy = x[j, 1] + shift[p, 1] * ly - x[i, 1]
                sxx += fx * dx
                sxy += fx * dy
                syx += fy * dx
                syy += fy * dy
        chunk_out[c, 0] = sxx
        chunk_out[c, 1] = sxy
        chunk_out[c, 2] = syx
        chunk_out[c, 3] = syy


def _map_py(x, gxx, gyy, gxy, chunk_out):
    """Every position mapped by ``I + G``, ``G = [[gxx, gxy], [0, gyy]]``."""
    n = x.shape[0]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            xx, yy = x[i, 0], x[i, 1]
            x[i, 0] = xx + (gxx * xx + gxy * yy)
            x[i, 1] = yy + gyy * yy


def _nonaffine_py(x, x0, lam_x, lam_y, lam_xy, chunk_out):
    """Per chunk the largest |x - M x0|^2 into ``chunk_out[c, 0]``."""
    n = x.shape[0]
    nchunk = chunk_out.shape[0]
    for c in numba.prange(nchunk):
        d2max = 0.0
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            ex = x[i, 0] - (lam_x * x0[i, 0] + lam_xy * x0[i, 1])
            ey = x[i, 1] - lam_y * x0[i, 1]
            d2 = ex * ex + ey * ey
            if d2 > d2max:
                d2max = d2
        chunk_out[c, 0] = d2max


_virial_serial = njit(**JIT)(twin(_virial_py, "_serial"))
_virial_parallel = njit(**JIT_PARALLEL)(twin(_virial_py, "_parallel"))
_map_serial = njit(**JIT)(twin(_map_py, "_serial"))
_map_parallel = njit(**JIT_PARALLEL)(twin(_map_py, "_parallel"))
_nonaffine_serial = njit(**JIT)(twin(_nonaffine_py, "_serial"))
_nonaffine_parallel = njit(**JIT_PARALLEL)(twin(_nonaffine_py, "_parallel"))


@njit(**JIT)
def _cell_map(x, box, row_start, nbr, shift, spring, radii, frictional, dirs, dq, inv_ell,
              parallel, chunks):
    """Map the positions and the cell by ``I + G``, ``G = sum_a dq_a inv_ell D_a``; the springs
    of the touching pairs take its affine slip (before the positions move)."""
    gxx = gyy = gxy = 0.0
    for a in range(dirs.shape[0]):
        e = dq[a] * inv_ell
        gxx += e * dirs[a, 0]
        gyy += e * dirs[a, 1]
        gxy += e * dirs[a, 2]
    if gxx == 0.0 and gyy == 0.0 and gxy == 0.0:
        return
    if frictional:
        _affine_slip(x, radii, box, row_start, nbr, shift, spring, gxx, gyy, gxy, 0.0)
    if parallel:
        _map_parallel(x, gxx, gyy, gxy, chunks)
    else:
        _map_serial(x, gxx, gyy, gxy, chunks)
    lx, ly, xy = box[0], box[1], box[2]
    box[0] = lx + gxx * lx
    box[2] = xy + (gxx * xy + gxy * ly)
    box[1] = ly + gyy * ly


@njit(**JIT)
def _fire_cell_run(max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box, law,
                   frictional, damped, parallel, inc_start, inc_entries, pair_f, flags, out,
                   dirs, targets, cell_v, cell_params, sigma):
    """FIRE 2.0 with the cell as a degree of freedom (module docstring); returns the status.

    ``box`` (the cell ``(Lx, Ly, xy)``) changes in place. ``dirs [k, 3]``: the directions ``D_a``
    as (xx, yy, xy); ``targets [k]`` the stresses ``s_a`` along them; ``cell_v [k]`` the cell
    velocities (kept between calls); ``cell_params`` (``CP_*``) the length ``ell``, the mass and
    the absolute stress tolerance; ``sigma [4]`` receives the stress (xx, xy, yx, yy) of the last
    evaluation, ``out[OUT_STRESS_RESIDUAL]`` its residual. The pair forces always go through
    the pair kernel with ``pair_f`` (the stress needs them); ``parallel`` only chooses the
    per-particle twins. Other arguments as ``_fire_run``.
    """
    x, v, w, force, torque, mass, inertia, radii, disp, dtheta = particles
    row_start, nbr, shift, spring, x0, box0, reach, skin = vlist
    dt_max, dt_min = fire_params[FP_DT_MAX], fire_params[FP_DT_MIN]
    f_inc, f_dec = fire_params[FP_F_INC], fire_params[FP_F_DEC]
    alpha0, f_alpha = fire_params[FP_ALPHA0], fire_params[FP_F_ALPHA]
    n_delay, n_neg_max = fire_params[FP_N_DELAY], fire_params[FP_N_NEG_MAX]
    ell, m_c, stress_tol = cell_params[CP_LENGTH], cell_params[CP_MASS], cell_params[CP_STRESS_TOL]
    inv_ell = 1.0 / ell
    kn, kt, mu = law[LAW_KN], law[LAW_KT], law[LAW_MU]
    gamma_n, gamma_t = law[LAW_GAMMA_N], law[LAW_GAMMA_T]
    meff = _pair_meff(mass, row_start, nbr, damped)
    chunks = np.zeros((PARALLEL_CHUNKS, 2))
    chunks4 = np.zeros((PARALLEL_CHUNKS, 4))
    k = dirs.shape[0]
    f_c = np.zeros(k)
    dq = np.zeros(k)
    while True:
        if flags[FLAG_FORCES_CURRENT] == 0:
            nc, fn_sum = _forces_parallel(x, v, w, radii, meff, box, row_start, nbr, shift,
                                          spring, disp, dtheta, 1.0, kn, kt, mu, gamma_n,
                                          gamma_t, frictional, damped, force, torque, inc_start,
                                          inc_entries, pair_f)
            disp[:, :] = 0.0
            if frictional:
                dtheta[:] = 0.0
            if parallel:
                _virial_parallel(x, box, row_start, nbr, shift, pair_f, chunks4)
            else:
                _virial_serial(x, box, row_start, nbr, shift, pair_f, chunks4)
            volume = box[0] * box[1]
            for comp in range(4):
                total = 0.0
                for c in range(PARALLEL_CHUNKS):
                    total += chunks4[c, comp]
                sigma[comp] = total / volume
            flags[FLAG_FORCES_CURRENT] = 1
            out[OUT_MEAN_FN] = fn_sum / nc if nc > 0 else 0.0
            out[OUT_CONTACTS] = nc
        volume = box[0] * box[1]
        stress_res = 0.0
        for a in range(k):
            # sigma : D_a over the upper-triangular components (xx, yy, xy)
            r = sigma[0] * dirs[a, 0] + sigma[3] * dirs[a, 1] + sigma[1] * dirs[a, 2] - targets[a]
            stress_res = max(stress_res, abs(r))
            f_c[a] = -volume * r * inv_ell
        out[OUT_STRESS_RESIDUAL] = stress_res
        if parallel:
            _residual_power_parallel(force, torque, v, w, radii, frictional, chunks)
        else:
            _residual_power_serial(force, torque, v, w, radii, frictional, chunks)
        res = np.sqrt(_chunk_max(chunks, 0))
        out[OUT_RESIDUAL] = res
        if not (np.isfinite(res) and np.isfinite(stress_res)):
            return STATUS_NONFINITE
        if res <= max(ftol * out[OUT_MEAN_FN], ftol_abs) and stress_res <= stress_tol:
            return STATUS_CONVERGED
        if fire[FIRE_ITERATIONS] >= max_iter:
            return STATUS_MAX_ITER
        dt, alpha = fire[FIRE_DT], fire[FIRE_ALPHA]
        power = _chunk_sum(chunks, 1)
        for a in range(k):
            power += f_c[a] * cell_v[a]
        if power > 0.0:
            fire[FIRE_N_POS] += 1
            fire[FIRE_N_NEG] = 0
            if fire[FIRE_N_POS] > n_delay:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            fire[FIRE_N_POS] = 0
            fire[FIRE_N_NEG] += 1
            if fire[FIRE_N_NEG] > n_neg_max:
                return STATUS_STALLED
            if fire[FIRE_ITERATIONS] >= n_delay:
                if dt * f_dec >= dt_min:
                    dt *= f_dec
                alpha = alpha0
            if parallel:
                _backstep_parallel(x, v, w, disp, dtheta, dt, frictional, chunks)
            else:
                _backstep_serial(x, v, w, disp, dtheta, dt, frictional, chunks)
            for a in range(k):
                dq[a] = -0.5 * dt * cell_v[a]
                cell_v[a] = 0.0
            _cell_map(x, box, row_start, nbr, shift, spring, radii, frictional, dirs, dq, inv_ell,
                      parallel, chunks)
        if parallel:
            _kick_parallel(v, w, force, torque, mass, inertia, radii, dt, frictional, chunks)
        else:
            _kick_serial(v, w, force, torque, mass, inertia, radii, dt, frictional, chunks)
        vnorm2 = _chunk_sum(chunks, 0)
        fnorm2 = _chunk_sum(chunks, 1)
        for a in range(k):
            cell_v[a] += dt * f_c[a] / m_c
            vnorm2 += cell_v[a] * cell_v[a]
            fnorm2 += f_c[a] * f_c[a]
        mix = power > 0.0 and fnorm2 > 0.0
        scale = alpha * np.sqrt(vnorm2 / fnorm2) if mix else 0.0
        # the particles' drift (its displacement test is redone below, after the cell's map)
        if parallel:
            _mix_drift_parallel(x, v, w, force, torque, radii, disp, dtheta, x0, 1.0, 1.0, 0.0,
                                dt, alpha, scale, mix, frictional, chunks)
        else:
            _mix_drift_serial(x, v, w, force, torque, radii, disp, dtheta, x0, 1.0, 1.0, 0.0,
                              dt, alpha, scale, mix, frictional, chunks)
        for a in range(k):
            if mix:
                cell_v[a] = (1.0 - alpha) * cell_v[a] + scale * f_c[a]
            dq[a] = dt * cell_v[a]
        _cell_map(x, box, row_start, nbr, shift, spring, radii, frictional, dirs, dq, inv_ell,
                  parallel, chunks)
        lam_x, lam_y, lam_xy, norm = affine_map(box, box0)
        if parallel:
            _nonaffine_parallel(x, x0, lam_x, lam_y, lam_xy, chunks)
        else:
            _nonaffine_serial(x, x0, lam_x, lam_y, lam_xy, chunks)
        d2max = _chunk_max(chunks, 0)
        fire[FIRE_DT], fire[FIRE_ALPHA] = dt, alpha
        fire[FIRE_ITERATIONS] += 1
        flags[FLAG_FORCES_CURRENT] = 0
        if 2.0 * np.sqrt(d2max) + reach * norm >= skin:
            return STATUS_REBUILD
