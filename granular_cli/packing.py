"""Packings to start from: random disks of a radii distribution, relaxed dense packings, tiles.

One factory for ``generate``'s initial state, the benchmarks, the studies and the tests, so that a
seed means the same packing everywhere. Random packings draw the radii first, then the positions,
from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math

import numpy as np

from .state import ContactLaw, State

PAPER_RADII = (0.95, 1.05)  # uniform radii of the paper's packings ("to avoid crystalline order")


def random_packing(n: int, phi: float = 1.0, a_min: float = PAPER_RADII[0],
                   a_max: float = PAPER_RADII[1], seed: int = 0, aspect: float = 1.0,
                   density: float = 1.0, radii=None) -> State:
    """Disks at uniform random positions (overlaps allowed) in a box of aspect ``Lx/Ly`` at
    packing fraction ``phi``; radii uniform in ``[a_min, a_max]`` or drawn by a ``radii`` model
    (``radii.py``)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(a_min, a_max, n) if radii is None else radii.draw(rng, n)
    area = np.pi * np.sum(a**2) / phi
    lx = math.sqrt(area * aspect)
    box = np.array([lx, area / lx])
    positions = rng.uniform(0.0, 1.0, (n, 2)) * box
    return State.from_radii(positions, a, box, density=density)


def spatial_order(state: State, cell: float | None = None) -> State:
    """The same packing with the disks relabelled in cell order: rows of cells about one
    interaction range wide (``2 a_max`` plus a skin by default), every other row reversed, as
    LAMMPS sorts its atoms. Partners then have nearby indices, so the pair loop reads memory that
    is near in cache: at N = 1e6 this is most of the engine's speed. The new order is the user's
    (``ids = 0..n-1``); a run keeps it with ``Simulation(resort=...)`` (relabel.py, same grid)."""
    from .relabel import ORDER_CELL_OF_AMAX

    if cell is None:
        cell = ORDER_CELL_OF_AMAX * float(state.radii.max())
    c = np.floor((state.positions % state.box) / cell).astype(np.int64)
    key = np.where(c[:, 1] % 2 == 0, c[:, 0], -c[:, 0])
    order = np.lexsort((key, c[:, 1]))
    return State(positions=state.positions[order], velocities=state.velocities[order],
                 angular_velocities=state.angular_velocities[order], radii=state.radii[order],
                 masses=state.masses[order], inertia=state.inertia[order], box=state.box.copy(),
                 box_ref=state.box_ref.copy())


def system_packing(system, seed_offset: int = 0) -> State:
    """The random start of an experiment's ``[system]`` at packing fraction 1 (``generate``
    rescales the box), its disks in spatial order (``spatial_order``)."""
    return spatial_order(random_packing(system.n, 1.0, seed=system.seed + seed_offset,
                                        aspect=system.aspect, density=system.density,
                                        radii=system.radii))


def relaxed_packing(n: int, law: ContactLaw, phi: float, seed: int = 0, ftol: float = 1e-6,
                    max_iter: int = 100_000, skin: float | None = None,
                    velocity: float = 0.0) -> State:
    """A random packing at ``phi`` relaxed by FIRE (at most ``max_iter`` iterations), its disks
    then in spatial order, and given Gaussian velocities of standard deviation ``velocity`` per
    component and zero total momentum (drawn from ``default_rng(seed + 1)``). Sorted before and
    after: relaxing a random start moves the disks across cells (38% of the slots out of order)."""
    from .simulation import Simulation

    state = spatial_order(random_packing(n, phi, seed=seed))
    Simulation(state, law, skin=skin).relax(ftol=ftol, max_iter=max_iter)
    state = spatial_order(state)
    state.angular_velocities[:] = 0.0
    state.velocities[:] = 0.0
    if velocity > 0:
        v = np.random.default_rng(seed + 1).normal(0.0, velocity, (n, 2))
        state.velocities[:] = v - np.sum(state.masses[:, None] * v, axis=0) / state.masses.sum()
    return state


def tiled_packing(base: State, k: int, velocity: float = 0.0, seed: int = 0,
                  density: float = 1.0) -> State:
    """``base`` repeated ``k x k`` times, in spatial order: a copy of a periodic packing is itself
    a periodic packing at the same stress, so a large system near force balance costs one small
    relaxation. Velocities (if ``velocity``) are drawn anew for every copy."""
    box = base.box * k
    shifts = np.array([(a, b) for a in range(k) for b in range(k)], float) * base.box
    positions = (base.positions[None, :, :] + shifts[:, None, :]).reshape(-1, 2)
    radii = np.tile(base.radii, k * k)
    state = State.from_radii(positions, radii, box, density=density)
    if velocity > 0:
        rng = np.random.default_rng(seed)
        state.velocities[:] = rng.normal(0.0, velocity, (state.n, 2))
    return spatial_order(state)
