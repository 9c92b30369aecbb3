"""The serial pass over the rows of the half list: forces, torques and springs, and velocity
Verlet's kicks and drift of each particle as soon as its force is complete (``_rows``, the
integrators' pass; ``_forces_serial``, an evaluation alone). The conventions of the arrays and
of the slips are those of forces.py, whose pair law (``_pair_force``) this pass runs on chunks
of gathered list entries.
"""

import numpy as np

from ._config import ENTRY_CHUNK, JIT, njit
from .forces import _pair_force


@njit(inline="always", **JIT)
def _law_reads_radii():
    """Whether the pair law reads the two radii, not only their sum: not Hooke's (the
    Hertz-Mindlin twins call ``_law_reads_radii_hertz_mindlin`` instead)."""
    return False


@njit(inline="always", **JIT)
def _law_reads_radii_hertz_mindlin():
    return True


@njit(inline="always", **JIT)
def _kick(u, a, h, damping):
    """One half kick ``u += h (a - damping u)`` of a velocity component with acceleration a."""
    return u + h * (a - damping * u)


@njit(inline="always", **JIT)
def _advance_one(vx, vy, wi, ax, ay, alpha, h, damping, closing, drift, frictional, xx, yy, x0x,
                 x0y, dt, lam_x, lam_y, lam_xy):
    """Velocity Verlet's kicks and drift of one particle at ``(xx, yy)`` with the position
    ``x0`` at the list build: (vx, vy, w, vx + vy after the closing kick, new x, new y, squared
    displacement ``|x - M x0|^2`` after the drift, 0 without one)."""
    fin = 0.0
    if closing:
        vx = _kick(vx, ax, h, damping)
        vy = _kick(vy, ay, h, damping)
        fin = vx + vy
        if frictional:
            wi = _kick(wi, alpha, h, damping)
    d2 = 0.0
    if drift:
        vx = _kick(vx, ax, h, damping)
        vy = _kick(vy, ay, h, damping)
        if frictional:
            wi = _kick(wi, alpha, h, damping)
        xx = xx + dt * vx
        yy = yy + dt * vy
        ex = xx - (lam_x * x0x + lam_xy * x0y)
        ey = yy - lam_y * x0y
        d2 = ex * ex + ey * ey
    return vx, vy, wi, fin, xx, yy, d2


# The entry buffer of ``_rows``: the inputs of the pair law gathered per entry (a row of the
# buffer per input, so that the law reads each as a vector), then its results.
_DX, _DY, _RS, _AI, _AJ, _DVX, _DVY, _RWI, _RWJ, _DUX, _DUY, _RTHI, _RTHJ = range(13)
_FX, _FY, _FT, _FN = range(13, 17)
_BUF_FIELDS = 17


@njit(**JIT)
def _rows(lo, hi, x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c, kn, kt,
          mu, gamma_n, gamma_t, frictional, damped, force, torque, evaluate, closing, drift,
          mass, inertia, x0, lam_x, lam_y, lam_xy, dt, damping, band_f, q_lo, in_k, in_q, u_lo,
          u_hi):
    """The rows ``lo:hi`` of the list in one pass: the forces of their particles (if
    ``evaluate``) and, as soon as a particle's force is complete, velocity Verlet's kicks and
    drift of it (``closing``, ``drift``: integrate.py). Returns (touching pairs, sum of |f_n|,
    sum of the closing-kicked velocities, largest squared displacement ``|x - M x0|^2``, ``M =
    [[lam_x, lam_xy], [0, lam_y]]``). A pass given ``mass`` None (``_forces_serial``) only
    evaluates, and only it sums the touching pairs and |f_n| (0 otherwise: the integrators do
    not use them). numba prunes a branch on ``is None`` by the argument's type, not on the value
    of a flag, so that pass compiles without the moving code and with one pair pass.

    Every partner follows its row (``j >= i``), so a particle's force is complete after its own
    row, and nothing of it is read by a later row: it can move at once. Its sums are the
    scattered pairs in ascending entry order, kept in registers along its own row.

    The entries go in chunks of ``ENTRY_CHUNK``: their inputs are gathered into a buffer
    (``_pair_inputs``), the pair law runs over the buffer in one loop without branches
    (``_pair_pass``: on every entry, touching or not, so that it runs on vectors of entries),
    and the sums and moves then follow in entry order, a row that continues into the next chunk
    carrying its sums. Each entry gets the numbers the law gives it alone, so the sums are the
    same bits as pair by pair.

    A band (``lo:hi`` a thread's share of a spatially ordered list, integrate.py) does not
    evaluate its entries to partners beyond ``hi``: those were evaluated before, into
    ``band_f [q] = (fx, fy, f_t)`` (``_band_forces``); this band's start at ``q = q_lo`` in
    entry order, and ``in_k[u], in_q[u]`` for ``u_lo <= u < u_hi`` are the ones from earlier
    bands that end on its particles (by particle, then entry). Those come first in their sums,
    as their entries do, so a band gives bitwise the serial sums. ``lo, hi = 0, n`` is the whole
    list (nothing lies beyond it).
    """
    h = 0.5 * dt
    if evaluate:
        for k in range(lo, hi):
            force[k, 0] = 0.0
            force[k, 1] = 0.0
            torque[k] = 0.0
        for u in range(u_lo, u_hi):
            k, q = in_k[u], in_q[u]
            force[k, 0] -= band_f[q, 0]
            force[k, 1] -= band_f[q, 1]
            if frictional:
                torque[k] += radii[k] * band_f[q, 2]
    buf = np.empty((_BUF_FIELDS, ENTRY_CHUNK if evaluate else 0))
    q = q_lo
    ncontact = 0
    fn_sum = 0.0
    finite = 0.0
    d2max = 0.0
    p_end = np.uint64(row_start[hi])
    p0 = np.uint64(row_start[lo])  # first entry of the chunk
    row_in = lo  # the row of entry p0
    i = lo  # the row being summed, its sums so far:
    fxi = fyi = ti = row_fn = 0.0
    fresh = True  # row i not started yet
    while i < hi:
        p1 = p_end
        if evaluate:
            p1 = min(p0 + np.uint64(ENTRY_CHUNK), p_end)
            row_in = _pair_inputs(p0, p1, row_in, hi, x, v, w, radii, box, row_start, nbr,
                                  shift, du, dth, c, frictional, damped, buf)
            if mass is None:
                ncontact += _pair_pass(p0, p1 - p0, buf, meff, spring, kn, kt, mu, gamma_n,
                                       gamma_t, frictional, damped, True)
            else:
                ncontact += _pair_pass(p0, p1 - p0, buf, meff, spring, kn, kt, mu, gamma_n,
                                       gamma_t, frictional, damped, False)
        while i < hi:
            if fresh:
                fxi, fyi, ti = force[i, 0], force[i, 1], torque[i]
                row_fn = 0.0
                fresh = False
            row_end = np.uint64(row_start[i + 1])
            if evaluate:
                ai = radii[i]
                for p in range(max(np.uint64(row_start[i]), p0), min(row_end, p1)):
                    j = nbr[p]
                    if j >= hi:  # evaluated before the bands (band_f)
                        fxi += band_f[q, 0]
                        fyi += band_f[q, 1]
                        if frictional:
                            ti += ai * band_f[q, 2]
                        q += 1
                        continue
                    e = p - p0
                    fx, fy, ft = buf[_FX, e], buf[_FY, e], buf[_FT, e]
                    # (zeros for a pair that does not touch: adding them changes no bit)
                    if mass is None:
                        row_fn += abs(buf[_FN, e])
                    fxi += fx
                    fyi += fy
                    if frictional:
                        ti += ai * ft
                    aj = radii[j]
                    if j == i:  # a disk touching its own image (tiny boxes): both ends are i
                        fxi -= fx
                        fyi -= fy
                        if frictional:
                            ti += aj * ft
                    else:
                        force[j, 0] -= fx
                        force[j, 1] -= fy
                        if frictional:
                            torque[j] += aj * ft
                if row_end > p1:  # the row goes on in the next chunk
                    break
                force[i, 0] = fxi
                force[i, 1] = fyi
                torque[i] = ti
                fn_sum += row_fn
            if mass is not None and (closing or drift):
                m = mass[i]
                vx, vy, wi, fin, x[i, 0], x[i, 1], d2 = _advance_one(
                    v[i, 0], v[i, 1], w[i] if frictional else 0.0, fxi / m, fyi / m,
                    ti / inertia[i] if frictional else 0.0, h, damping, closing, drift,
                    frictional, x[i, 0], x[i, 1], x0[i, 0], x0[i, 1], dt, lam_x, lam_y, lam_xy)
                finite += fin
                v[i, 0], v[i, 1] = vx, vy
                if frictional:
                    w[i] = wi
                if d2 > d2max:
                    d2max = d2
            i += 1
            fresh = True
        p0 = p1
    return ncontact, fn_sum, finite, d2max


@njit(**JIT)
def _pair_pass(p0, ne, buf, meff, spring, kn, kt, mu, gamma_n, gamma_t, frictional, damped,
               sums):
    """The pair law on the ``ne`` entries from ``p0`` in the buffer (``_rows``): their forces,
    zeros for those that do not touch, and their new springs (an entry with ``rs < 0`` is
    evaluated elsewhere: its spring stays). Returns the number touching if ``sums``, else 0."""
    touching = 0
    for e in range(ne):  # unsigned (p0, ne): no wrap-around of negative indices
        p = p0 + e
        m_eff = meff[p] if damped else 0.0
        s0 = spring[p] if frictional else 0.0
        dx, dy, rs = buf[_DX, e], buf[_DY, e], buf[_RS, e]
        r2 = dx * dx + dy * dy
        fx, fy, ft, fn, s = _pair_force(dx, dy, r2, rs, buf[_AI, e], buf[_AJ, e], m_eff,
                                        buf[_DVX, e], buf[_DVY, e], buf[_RWI, e], buf[_RWJ, e],
                                        buf[_DUX, e], buf[_DUY, e], buf[_RTHI, e],
                                        buf[_RTHJ, e], s0, kn, kt, mu, gamma_n, gamma_t,
                                        frictional, damped)
        touch = not r2 >= rs * rs  # (a nan r2 touches: its forces stay nan)
        if sums:
            touching += touch
        buf[_FX, e] = fx if touch else 0.0
        buf[_FY, e] = fy if touch else 0.0
        buf[_FT, e] = ft if touch else 0.0
        if sums:
            buf[_FN, e] = fn if touch else 0.0
        if frictional:
            spring[p] = s if touch else (s0 if rs < 0.0 else 0.0)
    return touching


@njit(inline="always", **JIT)
def _pair_inputs(p0, p1, row, hi, x, v, w, radii, box, row_start, nbr, shift, du, dth, c,
                 frictional, damped, buf):
    """The inputs of the pair law for the entries ``p0:p1`` (``p0`` in row ``row``) into
    ``buf`` at ``p - p0``; for those to partners beyond ``hi`` (evaluated elsewhere) inputs that
    touch nothing and keep their springs. Returns the row of entry ``p1``."""
    # flat views: the index 2 k + c skips the row stride each [k, c] would load
    x_f, v_f, du_f = x.reshape(x.size), v.reshape(v.size), du.reshape(du.size)
    shift_f = shift.reshape(shift.size)
    lx, ly, xy = box[0], box[1], box[2]
    while True:
        row_end = np.uint64(row_start[row + 1])
        xi, yi, ai = x_f[2 * row], x_f[2 * row + 1], radii[row]
        vxi = vyi = rwi = dxi = dyi = rthi = 0.0
        if damped:
            vxi, vyi = v_f[2 * row], v_f[2 * row + 1]
            if frictional:
                rwi = ai * w[row]
        if frictional:
            dxi, dyi = c * du_f[2 * row], c * du_f[2 * row + 1]
            rthi = ai * (c * dth[row])
        for p in range(max(np.uint64(row_start[row]), p0), min(row_end, p1)):
            j = nbr[p]
            e = p - p0
            if j >= hi:  # no contact (r2 = inf), and rs < 0 tells _pair_pass to keep its spring
                for f in range(_BUF_FIELDS):
                    buf[f, e] = 0.0
                buf[_DX, e] = np.inf
                buf[_RS, e] = -1.0
                continue
            aj = radii[j]
            buf[_DX, e] = x_f[2 * j] + shift_f[2 * p] * lx + shift_f[2 * p + 1] * xy - xi
            buf[_DY, e] = x_f[2 * j + 1] + shift_f[2 * p + 1] * ly - yi
            buf[_RS, e] = ai + aj
            if _law_reads_radii():
                buf[_AI, e] = ai
                buf[_AJ, e] = aj
            if damped:
                buf[_DVX, e] = v_f[2 * j] - vxi
                buf[_DVY, e] = v_f[2 * j + 1] - vyi
                if frictional:
                    buf[_RWI, e] = rwi
                    buf[_RWJ, e] = aj * w[j]
            if frictional:
                buf[_DUX, e] = c * du_f[2 * j] - dxi
                buf[_DUY, e] = c * du_f[2 * j + 1] - dyi
                buf[_RTHI, e] = rthi
                buf[_RTHJ, e] = aj * (c * dth[j])
        if row_end > p1:
            return row  # the row goes on in the next chunk
        row += 1
        if row >= hi or np.uint64(row_start[row]) >= p1:
            return row


@njit(inline="always", **JIT)
def _forces_serial(x, v, w, radii, meff, box, row_start, nbr, shift, spring, du, dth, c,
                   kn, kt, mu, gamma_n, gamma_t, frictional, damped, force, torque):
    """Forces ``[n, 2]`` and torques ``[n]`` (overwritten); springs advance by ``c du``, ``c dth``.

    ``meff [m]`` holds the reduced masses of the list entries (``_pair_meff``; read only when
    ``damped``). Returns (number of touching pairs, sum of |f_n|); the sum is taken row by row,
    then over rows, in the same order as the parallel kernel. The pass is ``_rows`` over the
    whole list without moving anything.
    """
    no_band = np.empty((0, 3))
    no_index = np.empty(0, np.int64)
    ncontact, fn_sum, _, _ = _rows(0, x.shape[0], x, v, w, radii, meff, box, row_start, nbr,
                                   shift, spring, du, dth, c, kn, kt, mu, gamma_n, gamma_t,
                                   frictional, damped, force, torque, True, False, False, None,
                                   None, None, 1.0, 1.0, 0.0, 0.0, 0.0, no_band, 0, no_index,
                                   no_index, 0, 0)
    return ncontact, fn_sum
