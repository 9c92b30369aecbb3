"""Structure of a packing: bond-orientational order, the check that a reference is disordered.

``psi6_i = (1/k_i) sum_j exp(6 i theta_ij)`` over the ``k_i`` neighbours ``j`` of ``i`` closer
than ``(1 + tolerance)(a_i + a_j)``, for particles with at least ``MIN_NEIGHBOURS`` of them (with
one or two neighbours ``|psi6_i|`` is large whatever the order).

* global order ``|<psi6_i>|``: about 0 for a disordered packing (and for polycrystals), 1 for a
  single triangular crystal;
* local order ``<|psi6_i|>``: high wherever the neighbourhoods are hexagonal, even in
  differently oriented grains, so it is the one that flags crystallisation.

A reference counts as ``disordered`` when its local order is at most ``DISORDERED_LOCAL_PSI6``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEIGHBOUR_TOLERANCE = 0.1
MIN_NEIGHBOURS = 3
# Local <|psi6_i|> with this module's neighbour rule, measured at N = 1000, 3 seeds each
# (`python bench/structure_reference.py`): jammed packings that cannot crystallise (50:50
# bidisperse disks, size ratio 1.4, frictionless quench or mu = 1 compression) 0.567-0.589; the
# paper's radii (uniform in [0.95, 1.05]) jammed with mu = 1 0.622-0.655 (global 0.07); the same
# radii jammed frictionless (slow compression or quench) crystallise, 0.855-0.910 (global 0.5).
RANDOM_LOCAL_PSI6 = 0.589   # the largest value of packings that cannot crystallise
CRYSTAL_LOCAL_PSI6 = 0.855  # the smallest value of the crystallised ones
# A packing is disordered when its local order is at most midway between the two.
DISORDERED_LOCAL_PSI6 = round(0.5 * (RANDOM_LOCAL_PSI6 + CRYSTAL_LOCAL_PSI6), 2)


@dataclass(frozen=True)
class BondOrder:
    global_psi6: float
    local_psi6: float
    particles: int  # particles with at least MIN_NEIGHBOURS neighbours (those averaged over)

    @property
    def disordered(self) -> bool:
        return self.local_psi6 <= DISORDERED_LOCAL_PSI6


def bond_order(sim, tolerance: float = NEIGHBOUR_TOLERANCE,
               min_neighbours: int = MIN_NEIGHBOURS) -> BondOrder:
    """Global and local |psi6| of a Simulation's packing (its neighbour list supplies the pairs)."""
    s, nl = sim.state, sim.nlist
    sim._ensure_list()
    i = np.repeat(np.arange(s.n), np.diff(nl.row_start))
    j = nl.nbr.astype(np.int64)
    l = s.positions[j] + nl.shift * s.box - s.positions[i]
    near = np.sum(l**2, axis=1) < ((1 + tolerance) * (s.radii[i] + s.radii[j])) ** 2
    i, j, l = i[near], j[near], l[near]
    phase = np.exp(6j * np.arctan2(l[:, 1], l[:, 0]))
    acc = np.zeros(s.n, complex)
    np.add.at(acc, i, phase)
    np.add.at(acc, j, phase)  # exp(6i(theta + pi)) = exp(6i theta)
    count = np.bincount(i, minlength=s.n) + np.bincount(j, minlength=s.n)
    has = count >= min_neighbours
    if not has.any():
        return BondOrder(0.0, 0.0, 0)
    psi = acc[has] / count[has]
    return BondOrder(float(abs(np.mean(psi))), float(np.mean(np.abs(psi))), int(has.sum()))


def density_fluctuations(state: State, sizes=(2.0, 4.0, 8.0), seed: int = 0) -> dict:
    """Variance of the local packing fraction over square windows against a Poisson reference.

    Windows of side ``s`` (in mean diameters) tile the box (``floor(L / s)`` per axis, the last
    ones stretched to fit); each disk's area counts in the window of its centre. The reference
    is the same disks at uniform random positions (overlaps allowed), averaged over 8 draws.
    Returns ``{s: {"variance", "poisson", "ratio"}}`` for the sizes with at least 4 windows;
    ``ratio`` < 1 is more homogeneous than random.
    """
    s = state
    d = 2.0 * float(np.mean(s.radii))
    area = np.pi * s.radii**2
    rng = np.random.default_rng(seed)
    out = {}

    def variance(x, kx, ky):
        u = (x / s.box) % 1.0
        cx = np.minimum((u[:, 0] * kx).astype(int), kx - 1)
        cy = np.minimum((u[:, 1] * ky).astype(int), ky - 1)
        filled = np.bincount(cx * ky + cy, weights=area, minlength=kx * ky)
        return float(np.var(filled / (s.box[0] * s.box[1] / (kx * ky))))

    for size in sizes:
        kx, ky = int(s.box[0] // (size * d)), int(s.box[1] // (size * d))
        if kx * ky < 4:
            continue
        v = variance(s.positions, kx, ky)
        ref = np.mean([variance(rng.uniform(0, 1, (s.n, 2)) * s.box, kx, ky) for _ in range(8)])
        out[float(size)] = {"variance": v, "poisson": float(ref), "ratio": v / float(ref)}
    return out


def homogeneity(state) -> dict:
    """``density_fluctuations`` keyed by window side as text (``"4d"``: 4 mean diameters), as the
    generate stage stores it (``analysis/homogeneity``)."""
    return {f"{size:g}d": v for size, v in density_fluctuations(state).items()}
