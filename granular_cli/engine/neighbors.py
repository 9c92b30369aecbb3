"""Verlet neighbour list (half list, CSR) built with a cell list, with periodic image shifts.

Layout: the pairs of particle ``i`` are ``p in range(row_start[i], row_start[i+1])``, partner
``nbr[p] >= i`` and image shift ``shift[p] = (sx, sy)`` so that the branch vector is
``l = x[nbr[p]] + (sx Lx + sy xy, sy Ly) - x[i]`` in the cell ``H = [[Lx, xy], [0, Ly]]``
(``box = [Lx, Ly]``, ``tilt = xy``; conventions.py). Rows are sorted by ``(j, sx, sy)``: the list
is canonical, so force sums (which skip non-touching pairs) do not depend on when it was built.
Positions are never wrapped; the shifts absorb the images.

A tilted cell is searched in its reduced form: ``xy_r = xy - k Lx`` with ``|xy_r| <= Lx/2`` has
the same images (shift ``(sx + k sy, sy)``), and its bins, parallelograms of the reduced cell in
fractional coordinates, are at least ``2 a_max + skin`` wide across both pairs of sides; the
shifts found are turned back into the state's own cell, so any tilt works (LAMMPS flips its box
instead).

A pair enters the list when ``|l| < a_i + a_j + skin``. The list stays valid while
``2 max_i |x_i - M x0_i| + (2 a_max + skin) ||M - I|| < skin``, with ``x0`` the positions and
``M = H H0^-1`` the affine map of the cell since the build; ``||M - I||`` is bounded by
``max(|M_xx - 1|, |M_yy - 1|) + |M_xy|`` (the box stretch ``max_k |lam_k - 1|`` when untilted).
"""

import numpy as np

from ._config import JIT, njit
from .order import _sorted_slots


@njit(**JIT)
def _pair_in_range(x, radii, i, j, sx, sy, lx, ly, skin):
    dx = x[j, 0] + sx * lx - x[i, 0]
    dy = x[j, 1] + sy * ly - x[i, 1]
    rc = radii[i] + radii[j] + skin
    return dx * dx + dy * dy < rc * rc


@njit(**JIT)
def _grow(nbr, shift):
    """The list arrays with twice the capacity."""
    m = nbr.shape[0]
    nbr2 = np.empty(2 * m, np.uint32)
    shift2 = np.empty((2 * m, 2), np.int32)
    for p in range(m):
        nbr2[p] = nbr[p]
        shift2[p, 0] = shift[p, 0]
        shift2[p, 1] = shift[p, 1]
    return nbr2, shift2


@njit(inline="always", **JIT)
def _most_members(cell_start):
    """The most particles in one cell."""
    most = 0
    for c in range(cell_start.shape[0] - 1):
        most = max(most, cell_start[c + 1] - cell_start[c])
    return most


@njit(**JIT)
def _build_cells(x, radii, box, skin, ncx, ncy):
    """Cell-list build; requires at least 3 cells of width >= 2 a_max + skin along each axis.

    The image shift of a candidate comes from the cells, without a division: with
    ``x = xw + k L`` (``xw`` wrapped into the box, ``k`` the image index), a partner found in a
    neighbour cell that wraps by ``o`` boxes has ``shift = k_i - k_j + o``. One pass, rows sorted
    in place; the output arrays grow as needed.
    """
    n = x.shape[0]
    lx, ly = box[0], box[1]
    wx, wy = lx / ncx, ly / ncy
    cell = np.empty(n, np.int64)
    kx = np.empty(n, np.int64)
    ky = np.empty(n, np.int64)
    for i in range(n):
        fx = np.floor(x[i, 0] / lx)
        fy = np.floor(x[i, 1] / ly)
        xw = x[i, 0] - lx * fx
        yw = x[i, 1] - ly * fy
        cx = min(max(int(xw / wx), 0), ncx - 1)
        cy = min(max(int(yw / wy), 0), ncy - 1)
        cell[i] = cx * ncy + cy
        kx[i] = int(fx)
        ky[i] = int(fy)
    ncell = ncx * ncy
    cell_start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    # the particles in cell order, with what the pair loop reads of them, for contiguous access
    members = np.empty(n, np.int64)
    cx_ = np.empty(n)
    cy_ = np.empty(n)
    ca = np.empty(n)
    ckx = np.empty(n, np.int64)
    cky = np.empty(n, np.int64)
    for i in range(n):
        q = fill[cell[i]]
        members[q] = i
        cx_[q] = x[i, 0]
        cy_[q] = x[i, 1]
        ca[q] = radii[i]
        ckx[q] = kx[i]
        cky[q] = ky[i]
        fill[cell[i]] += 1

    room = 9 * _most_members(cell_start)  # a row's candidates at most
    nbr = np.empty(4 * n + 16, np.uint32)
    shift = np.empty((4 * n + 16, 2), np.int32)
    row_start = np.empty(n + 1, np.int64)
    m = 0
    for i in range(n):
        row_start[i] = m
        xi, yi, ai = x[i, 0], x[i, 1], radii[i]
        ci, cj = cell[i] // ncy, cell[i] % ncy
        # room for every candidate of the row (growing inside the pair loop made it 1.8x slower)
        while m + room > nbr.shape[0]:
            nbr, shift = _grow(nbr, shift)
        for dcx in range(-1, 2):
            gx = ci + dcx
            ox = 0
            if gx < 0:
                gx += ncx
                ox = -1
            elif gx >= ncx:
                gx -= ncx
                ox = 1
            for dcy in range(-1, 2):
                gy = cj + dcy
                oy = 0
                if gy < 0:
                    gy += ncy
                    oy = -1
                elif gy >= ncy:
                    gy -= ncy
                    oy = 1
                c = gx * ncy + gy
                for q in range(cell_start[c], cell_start[c + 1]):
                    j = members[q]
                    sx = kx[i] - ckx[q] + ox
                    sy = ky[i] - cky[q] + oy
                    dx = cx_[q] + sx * lx - xi
                    dy = cy_[q] + sy * ly - yi
                    rc = ai + ca[q] + skin
                    # one branch, not two hard-to-predict ones (half the candidates have j < i)
                    if (j > i) & (dx * dx + dy * dy < rc * rc):
                        # insertion into the sorted row: by (j, sx, sy)
                        b = m - 1
                        while b >= row_start[i] and (
                            nbr[b] > j
                            or (nbr[b] == j and (shift[b, 0] > sx
                                                 or (shift[b, 0] == sx and shift[b, 1] > sy)))
                        ):
                            nbr[b + 1] = nbr[b]
                            shift[b + 1, 0] = shift[b, 0]
                            shift[b + 1, 1] = shift[b, 1]
                            b -= 1
                        nbr[b + 1] = j
                        shift[b + 1, 0] = sx
                        shift[b + 1, 1] = sy
                        m += 1
    row_start[n] = m
    return row_start, nbr[:m].copy(), shift[:m].copy()


@njit(**JIT)
def _build_brute(x, radii, box, skin, kmax_x, kmax_y):
    """All pairs and all images within range: for boxes too small for a cell list (tiny N)."""
    n = x.shape[0]
    lx, ly = box[0], box[1]
    row_start = np.zeros(n + 1, np.int64)
    for sweep in range(2):
        if sweep == 1:
            for i in range(n):
                row_start[i + 1] += row_start[i]
            m = row_start[n]
            nbr = np.empty(m, np.uint32)
            shift = np.empty((m, 2), np.int32)
            pos = row_start[:-1].copy()
        else:
            nbr = np.empty(0, np.uint32)
            shift = np.empty((0, 2), np.int32)
            pos = np.empty(0, np.int64)
        for i in range(n):
            for j in range(i, n):
                bx = int(-np.rint((x[j, 0] - x[i, 0]) / lx))
                by = int(-np.rint((x[j, 1] - x[i, 1]) / ly))
                for sx in range(bx - kmax_x, bx + kmax_x + 1):
                    for sy in range(by - kmax_y, by + kmax_y + 1):
                        if j == i and (sx < 0 or (sx == 0 and sy <= 0)):
                            continue  # a self-image pair is listed once, with the positive shift
                        if _pair_in_range(x, radii, i, j, sx, sy, lx, ly, skin):
                            if sweep == 0:
                                row_start[i + 1] += 1
                            else:
                                nbr[pos[i]] = j
                                shift[pos[i], 0] = sx
                                shift[pos[i], 1] = sy
                                pos[i] += 1
    return row_start, nbr, shift


@njit(**JIT)
def _build_cells_tilted(x, radii, lx, ly, xy_r, k_red, skin, ncx, ncy):
    """Cell-list build in the reduced cell ``[[lx, xy_r], [0, ly]]`` (``|xy_r| <= lx/2``) of a
    cell with tilt ``xy_r + k_red lx``; bins in fractional coordinates, at least 3 of width >=
    2 a_max + skin across their sides along each edge. Shifts come from the cells as in
    ``_build_cells`` (in the reduced basis) and are returned in the cell's own basis: ``sx -
    k_red sy``."""
    n = x.shape[0]
    cell = np.empty(n, np.int64)
    kx = np.empty(n, np.int64)
    ky = np.empty(n, np.int64)
    for i in range(n):
        fy = x[i, 1] / ly
        fx = (x[i, 0] - xy_r * fy) / lx
        gx = np.floor(fx)
        gy = np.floor(fy)
        cx = min(max(int((fx - gx) * ncx), 0), ncx - 1)
        cy = min(max(int((fy - gy) * ncy), 0), ncy - 1)
        cell[i] = cx * ncy + cy
        kx[i] = int(gx)
        ky[i] = int(gy)
    ncell = ncx * ncy
    cell_start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1

    room = 9 * _most_members(cell_start)  # a row's candidates at most
    nbr = np.empty(4 * n + 16, np.uint32)
    shift = np.empty((4 * n + 16, 2), np.int32)
    row_start = np.empty(n + 1, np.int64)
    m = 0
    for i in range(n):
        row_start[i] = m
        xi, yi, ai = x[i, 0], x[i, 1], radii[i]
        ci, cj = cell[i] // ncy, cell[i] % ncy
        # room for every candidate of the row (growing inside the pair loop made it 1.8x slower)
        while m + room > nbr.shape[0]:
            nbr, shift = _grow(nbr, shift)
        for dcx in range(-1, 2):
            gx = ci + dcx
            ox = 0
            if gx < 0:
                gx += ncx
                ox = -1
            elif gx >= ncx:
                gx -= ncx
                ox = 1
            for dcy in range(-1, 2):
                gy = cj + dcy
                oy = 0
                if gy < 0:
                    gy += ncy
                    oy = -1
                elif gy >= ncy:
                    gy -= ncy
                    oy = 1
                c = gx * ncy + gy
                for q in range(cell_start[c], cell_start[c + 1]):
                    j = members[q]
                    if j <= i:
                        continue
                    rx = kx[i] - kx[j] + ox
                    sy = ky[i] - ky[j] + oy
                    dx = x[j, 0] + rx * lx + sy * xy_r - xi
                    dy = x[j, 1] + sy * ly - yi
                    rc = ai + radii[j] + skin
                    if dx * dx + dy * dy < rc * rc:
                        sx = rx - k_red * sy
                        b = m - 1
                        while b >= row_start[i] and (
                            nbr[b] > j
                            or (nbr[b] == j and (shift[b, 0] > sx
                                                 or (shift[b, 0] == sx and shift[b, 1] > sy)))
                        ):
                            nbr[b + 1] = nbr[b]
                            shift[b + 1, 0] = shift[b, 0]
                            shift[b + 1, 1] = shift[b, 1]
                            b -= 1
                        nbr[b + 1] = j
                        shift[b + 1, 0] = sx
                        shift[b + 1, 1] = sy
                        m += 1
    row_start[n] = m
    return row_start, nbr[:m].copy(), shift[:m].copy()


@njit(**JIT)
def _build_brute_tilted(x, radii, lx, ly, xy, skin):
    """All pairs and all images within range in the cell ``[[lx, xy], [0, ly]]`` (any tilt):
    for cells too small for a cell list. Images are enumerated in the cell's own basis, rows
    sorted by (j, sx, sy)."""
    n = x.shape[0]
    amax = 0.0
    for i in range(n):
        amax = max(amax, radii[i])
    reach = 2.0 * amax + skin
    row_start = np.zeros(n + 1, np.int64)
    for sweep in range(2):
        if sweep == 1:
            for i in range(n):
                row_start[i + 1] += row_start[i]
            m = row_start[n]
            nbr = np.empty(m, np.uint32)
            shift = np.empty((m, 2), np.int32)
            pos = row_start[:-1].copy()
        else:
            nbr = np.empty(0, np.uint32)
            shift = np.empty((0, 2), np.int32)
            pos = np.empty(0, np.int64)
        for i in range(n):
            for j in range(i, n):
                ex = x[j, 0] - x[i, 0]
                ey = x[j, 1] - x[i, 1]
                sy_lo = int(np.ceil((-reach - ey) / ly))
                sy_hi = int(np.floor((reach - ey) / ly))
                sx_lo = 1 << 30
                sx_hi = -(1 << 30)
                for sy in range(sy_lo, sy_hi + 1):
                    bx = ex + sy * xy
                    sx_lo = min(sx_lo, int(np.ceil((-reach - bx) / lx)))
                    sx_hi = max(sx_hi, int(np.floor((reach - bx) / lx)))
                for sx in range(sx_lo, sx_hi + 1):
                    for sy in range(sy_lo, sy_hi + 1):
                        if j == i and (sx < 0 or (sx == 0 and sy <= 0)):
                            continue  # a self-image pair is listed once, with the positive shift
                        dx = x[j, 0] + sx * lx + sy * xy - x[i, 0]
                        dy = x[j, 1] + sy * ly - x[i, 1]
                        rc = radii[i] + radii[j] + skin
                        if dx * dx + dy * dy < rc * rc:
                            if sweep == 0:
                                row_start[i + 1] += 1
                            else:
                                nbr[pos[i]] = j
                                shift[pos[i], 0] = sx
                                shift[pos[i], 1] = sy
                                pos[i] += 1
    return row_start, nbr, shift


@njit(**JIT)
def _carry_springs(old_start, old_nbr, old_shift, old_spring, new_start, new_nbr, new_shift):
    """Tangential springs of the pairs kept by a rebuild (merge of sorted rows)."""
    n = new_start.shape[0] - 1
    spring = np.zeros(new_nbr.shape[0])
    for i in range(n):
        a, a_end = old_start[i], old_start[i + 1]
        for p in range(new_start[i], new_start[i + 1]):
            while a < a_end and (
                old_nbr[a] < new_nbr[p]
                or (
                    old_nbr[a] == new_nbr[p]
                    and (
                        old_shift[a, 0] < new_shift[p, 0]
                        or (old_shift[a, 0] == new_shift[p, 0] and old_shift[a, 1] < new_shift[p, 1])
                    )
                )
            ):
                a += 1
            if (
                a < a_end
                and old_nbr[a] == new_nbr[p]
                and old_shift[a, 0] == new_shift[p, 0]
                and old_shift[a, 1] == new_shift[p, 1]
            ):
                spring[p] = old_spring[a]
    return spring


@njit(**JIT)
def _cell_order(x, box, cell):
    """The particles in cell order (``order [n]``, slot -> particle): rows of cells at least
    ``cell`` wide, every other row reversed, so that consecutive slots are near in space."""
    n = x.shape[0]
    lx, ly = box[0], box[1]
    ncx = max(int(lx // cell), 1)
    ncy = max(int(ly // cell), 1)
    key = np.empty(n, np.int64)
    for i in range(n):
        xw = x[i, 0] - lx * np.floor(x[i, 0] / lx)
        yw = x[i, 1] - ly * np.floor(x[i, 1] / ly)
        cx = min(max(int(xw / lx * ncx), 0), ncx - 1)
        cy = min(max(int(yw / ly * ncy), 0), ncy - 1)
        if cy % 2 == 1:
            cx = ncx - 1 - cx
        key[i] = cy * ncx + cx
    return _sorted_slots(key)


@njit(**JIT)
def _storage_list(order, row_start, nbr, shift, spring, meff, inc_start, inc_entries):
    """The list in the storage order ``order`` (slot q holds particle ``order[q]``): rows by
    slot, partners as slots; ``spring``, ``meff`` follow their entries (each may be empty).
    The incidence keeps every particle's entries in the canonical order (ascending canonical
    entry), renumbered, so sums over it are the same sums. ``pmap[p]`` is the new place of
    canonical entry p."""
    n = order.shape[0]
    m = nbr.shape[0]
    pos = np.empty(n, np.int64)
    for q in range(n):
        pos[order[q]] = q
    row_s = np.empty(n + 1, np.int64)
    row_s[0] = 0
    pmap = np.empty(m, np.int64)
    nbr_s = np.empty(m, np.uint32)
    shift_s = np.empty((m, 2), np.int32)
    spring_s = np.empty(spring.shape[0])
    meff_s = np.empty(meff.shape[0])
    for q in range(n):
        i = order[q]
        ps = row_s[q]
        for p in range(row_start[i], row_start[i + 1]):
            pmap[p] = ps
            nbr_s[ps] = pos[nbr[p]]
            shift_s[ps, 0] = shift[p, 0]
            shift_s[ps, 1] = shift[p, 1]
            if spring.shape[0] == m:
                spring_s[ps] = spring[p]
            if meff.shape[0] == m:
                meff_s[ps] = meff[p]
            ps += 1
        row_s[q + 1] = ps
    inc_start_s = np.empty(n + 1, np.int64)
    inc_start_s[0] = 0
    inc_s = np.empty(inc_entries.shape[0], np.int64)
    for q in range(n):
        k = order[q]
        u_s = inc_start_s[q]
        for u in range(inc_start[k], inc_start[k + 1]):
            e = inc_entries[u]
            inc_s[u_s] = 2 * pmap[e >> 1] + (e & 1)
            u_s += 1
        inc_start_s[q + 1] = u_s
    return row_s, nbr_s, shift_s, spring_s, meff_s, pmap, inc_start_s, inc_s


@njit(**JIT)
def _max_nonaffine_displacement(x, x0, lam_x, lam_y, lam_xy):
    """Largest |x_i - M x0_i| with ``M = [[lam_x, lam_xy], [0, lam_y]]``: displacement since
    the build beyond the affine map of the cell."""
    d2max = 0.0
    for i in range(x.shape[0]):
        dx = x[i, 0] - (lam_x * x0[i, 0] + lam_xy * x0[i, 1])
        dy = x[i, 1] - lam_y * x0[i, 1]
        d2 = dx * dx + dy * dy
        if d2 > d2max:
            d2max = d2
    return np.sqrt(d2max)


@njit(**JIT)
def affine_map(cell, cell0):
    """``(M_xx, M_yy, M_xy, ||M - I|| bound)`` of ``M = H H0^-1`` for cells ``(Lx, Ly, xy)``; the
    bound is ``max(|M_xx - 1|, |M_yy - 1|) + |M_xy|`` (exactly the box stretch when M_xy = 0)."""
    lam_x = cell[0] / cell0[0]
    lam_y = cell[1] / cell0[1]
    lam_xy = (cell[2] - lam_x * cell0[2]) / cell0[1]
    return lam_x, lam_y, lam_xy, max(abs(lam_x - 1.0), abs(lam_y - 1.0)) + abs(lam_xy)


def build(positions, radii, box, skin, tilt=0.0):
    """Neighbour list ``(row_start [n+1], nbr [m] uint32, shift [m, 2] int32)`` for the state,
    in the cell ``box = [Lx, Ly]`` with tilt ``xy`` (any value; 0: the rectangular box)."""
    rc = 2.0 * float(radii.max()) + skin
    if tilt == 0.0:
        ncx, ncy = int(box[0] // rc), int(box[1] // rc)
        if ncx >= 3 and ncy >= 3:
            return _build_cells(positions, radii, box, skin, ncx, ncy)
        kx, ky = int(np.ceil(rc / box[0])) + 1, int(np.ceil(rc / box[1])) + 1
        return _build_brute(positions, radii, box, skin, kx, ky)
    lx, ly = float(box[0]), float(box[1])
    k = int(round(float(tilt) / lx))
    xy_r = float(tilt) - k * lx
    # the bins' width across the sides parallel to the edge (xy_r, ly)
    across = lx * ly / np.hypot(xy_r, ly)
    ncx, ncy = int(across // rc), int(ly // rc)
    if ncx >= 3 and ncy >= 3:
        return _build_cells_tilted(positions, radii, lx, ly, xy_r, k, skin, ncx, ncy)
    return _build_brute_tilted(positions, radii, lx, ly, float(tilt), skin)


class NeighborList:
    """Half Verlet list with skin, rebuilt only when the displacement criterion says so."""

    def __init__(self, skin: float):
        if not skin > 0:
            raise ValueError(f"neighbour skin must be > 0, got {skin}")
        self.skin = float(skin)
        self.row_start = np.zeros(1, np.int64)
        self.nbr = np.zeros(0, np.uint32)
        self.shift = np.zeros((0, 2), np.int32)
        self.x0 = None
        self.box0 = None  # the cell (Lx, Ly, xy) at the build
        self.reach = 0.0
        self.builds = 0

    def rebuild(self, positions, radii, box, spring=None, tilt=0.0):
        """Rebuild at the current positions; returns the springs carried onto the new list."""
        row_start, nbr, shift = build(positions, radii, box, self.skin, tilt)
        new_spring = None
        if spring is not None:
            new_spring = _carry_springs(
                self.row_start, self.nbr, self.shift, spring, row_start, nbr, shift
            )
        self.row_start, self.nbr, self.shift = row_start, nbr, shift
        self.x0 = positions.copy()
        self.box0 = np.array([box[0], box[1], tilt], dtype=float)
        self.reach = 2.0 * float(radii.max()) + self.skin
        self.builds += 1
        return new_spring

    def stale(self, positions, box, tilt=0.0) -> bool:
        """True when a pair outside the list could now be touching."""
        if self.x0 is None or self.x0.shape != positions.shape:
            return True
        lam_x, lam_y, lam_xy, norm = affine_map(np.array([box[0], box[1], tilt], dtype=float),
                                                self.box0)
        d = _max_nonaffine_displacement(positions, self.x0, lam_x, lam_y, lam_xy)
        return 2.0 * d + self.reach * norm >= self.skin
