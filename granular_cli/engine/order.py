"""Spatial order of the disks: the sort key of each disk, how far the slots are from that order,
and the neighbour list relabelled with the disks.

The key is a cell of a grid in the cell's fractional coordinates ``s = H^-1 x`` (wrapped into
[0, 1)), with cells ``width`` wide in the reference cell (``u = s * (Lx_ref, Ly_ref)``): rows of
cells along y, every other row reversed, as ``packing.spatial_order`` and LAMMPS sort. An affine
map of the cell (compression, shear, any tilt) moves no disk to another key; only the disks' own
(non-affine) motion does.
"""

import numpy as np

from ._config import JIT, njit


@njit(**JIT)
def _order_keys(x, cell, cell_ref, width):
    """The sort key ``[n]`` of each disk; ``cell``, ``cell_ref`` are ``(Lx, Ly, xy)``."""
    n = x.shape[0]
    lx, ly, xy = cell[0], cell[1], cell[2]
    ux, uy = cell_ref[0], cell_ref[1]
    ncx = max(int(np.ceil(ux / width)), 1)
    ncy = max(int(np.ceil(uy / width)), 1)
    key = np.empty(n, np.int64)
    for i in range(n):
        sy = x[i, 1] / ly
        sx = (x[i, 0] - xy * sy) / lx
        sx -= np.floor(sx)
        sy -= np.floor(sy)
        cx = min(max(int(sx * ux // width), 0), ncx - 1)
        cy = min(max(int(sy * uy // width), 0), ncy - 1)
        if cy % 2 == 1:
            cx = ncx - 1 - cx
        key[i] = cy * ncx + cx
    return key


@njit(**JIT)
def _descents(key):
    """Slots whose key is below the previous slot's: 0 in sorted order, about one per disk that
    left its cell since the sort, about n/2 for random labels."""
    count = 0
    for i in range(1, key.shape[0]):
        if key[i] < key[i - 1]:
            count += 1
    return count


@njit(**JIT)
def _sorted_slots(key):
    """``order [n]``: the slots by key, ties in slot order (a stable counting sort), so that
    slot q of the sorted packing holds the disk of slot ``order[q]``."""
    n = key.shape[0]
    kmax = 0
    for i in range(n):
        kmax = max(kmax, key[i])
    start = np.zeros(kmax + 2, np.int64)
    for i in range(n):
        start[key[i] + 1] += 1
    for k in range(kmax + 1):
        start[k + 1] += start[k]
    order = np.empty(n, np.int64)
    for i in range(n):
        order[start[key[i]]] = i
        start[key[i]] += 1
    return order


@njit(**JIT)
def _relabel_list(order, row_start, nbr, shift, spring):
    """The half list (neighbors.py's layout) of the same pairs after the relabelling ``order``
    (new slot q holds old slot ``order[q]``): each pair from its lower new slot, a pair seen
    from its other end with the shift negated and the same spring; rows sorted by (j, sx, sy),
    as a build would list them. ``spring`` may be empty (frictionless)."""
    n = order.shape[0]
    m = nbr.shape[0]
    carry = spring.shape[0] == m
    slot = np.empty(n, np.int64)
    for q in range(n):
        slot[order[q]] = q
    new_start = np.zeros(n + 1, np.int64)
    for i in range(n):
        a = slot[i]
        for p in range(row_start[i], row_start[i + 1]):
            new_start[min(a, slot[nbr[p]]) + 1] += 1
    for q in range(n):
        new_start[q + 1] += new_start[q]
    fill = new_start[:-1].copy()
    new_nbr = np.empty(m, np.uint32)
    new_shift = np.empty((m, 2), np.int32)
    new_spring = np.empty(m if carry else 0)
    for i in range(n):
        a = slot[i]
        for p in range(row_start[i], row_start[i + 1]):
            b = slot[nbr[p]]
            sx, sy = shift[p, 0], shift[p, 1]
            if b < a:
                a_, b_, sx, sy = b, a, -sx, -sy
            else:
                a_, b_ = a, b
            # insertion into row a_, kept sorted by (j, sx, sy)
            lo = new_start[a_]
            e = fill[a_] - 1
            while e >= lo and (new_nbr[e] > b_ or (new_nbr[e] == b_ and (
                    new_shift[e, 0] > sx or (new_shift[e, 0] == sx and new_shift[e, 1] > sy)))):
                new_nbr[e + 1] = new_nbr[e]
                new_shift[e + 1, 0] = new_shift[e, 0]
                new_shift[e + 1, 1] = new_shift[e, 1]
                if carry:
                    new_spring[e + 1] = new_spring[e]
                e -= 1
            new_nbr[e + 1] = b_
            new_shift[e + 1, 0] = sx
            new_shift[e + 1, 1] = sy
            if carry:
                new_spring[e + 1] = spring[p]
            fill[a_] += 1
    return new_start, new_nbr, new_shift, new_spring
