"""Spatial order kept during a run: a ``Simulation`` relabels its disks along space again when
they have moved far enough from the order they were sorted in, so that a disk's partners stay
near it in memory (at N = 1e5-1e6 the pair loop's speed is the cache's).

When: the check runs at points fixed by the calls a program makes, never at the neighbour list's
rebuilds: at the start of every ``run_md`` (of at least one step) and ``relax``, and after every
``ENERGY_CHECK_EVERY`` steps within an MD run. A resumed run (its checkpoint holds the slot order)
then makes the same checks on the same states, hence the same re-sorts, whenever its list was
built. The criterion: the slots whose key (engine/order.py: a cell of about 2.3 a_max in the
cell's fractional coordinates) is below the previous slot's, more than ``RESORT_FRACTION`` of
the disks (0 right after a sort, about n/2 for random labels; one O(n) pass).

What: every per-disk array (the state's, with ``State.ids`` following, and the work arrays:
forces, torques, pending slips, the list's build positions) is permuted, and the neighbour
list with its tangential springs is relabelled in place of a rebuild (each pair from its lower
new slot, its shift negated when seen from the other end, the spring the same), so the
physics goes on identically, up to the order of the floating-point sums; the forces are then
evaluated again, in the new order (as a run resumed from this state would). The state's stored
contact history is relabelled too. Checkpoints and exports write the user's order
(``State.in_user_order``), and checkpoints store the slot order to come back to it.
"""

from __future__ import annotations

import numpy as np

from .state import PER_DISK, relabel_pairs

# (the kernels are imported where they are called: config.py reads this module's constants
# without loading numba)

# Re-sort when more than this fraction of the slots are out of key order.
RESORT_FRACTION = 0.1
# The grid of the key, in units of the largest radius (packing.spatial_order's, so that a
# packing made in spatial order counts as sorted).
ORDER_CELL_OF_AMAX = 2.3
# resort = "auto" re-sorts from this many disks on. Measured (bench/README.md, `bench scale
# --shuffle`): disks in random order cost 1.35x at N = 3e4, 2x at 1e5, 4.5x at 1e6, and a
# re-sort gives back the cost of order as made; at N = 1e4 the gain is within the noise.
RESORT_MIN_PARTICLES = 20_000


def resort_enabled(resort, n: int) -> bool:
    """Whether ``resort`` (True, False or "auto") re-sorts a packing of ``n`` disks."""
    if not (isinstance(resort, bool) or resort == "auto"):
        raise ValueError(f"resort must be true, false or 'auto', got {resort!r}")
    return n >= RESORT_MIN_PARTICLES if resort == "auto" else bool(resort)


class SpatialOrder:
    """Re-sorting of a ``Simulation``'s disks along space (a mixin: it permutes the state, the
    work arrays and the neighbour list of the simulation). ``resorts`` counts them."""

    def _order_keys(self) -> np.ndarray:
        from .engine.order import _order_keys

        s = self.state
        width = ORDER_CELL_OF_AMAX * float(s.radii.max())
        return _order_keys(s.positions, self._cell_array(),
                           np.array([s.box_ref[0], s.box_ref[1], s.tilt_ref]), width)

    def disorder(self) -> float:
        """The fraction of slots out of key order (module docstring)."""
        from .engine.order import _descents

        return _descents(self._order_keys()) / self.state.n

    def _maybe_resort(self) -> bool:
        """Re-sort if enabled and the disks have moved far enough (module docstring)."""
        if not self.resort or self.disorder() <= RESORT_FRACTION:
            return False
        self.resort_now()
        return True

    def resort_now(self):
        """Relabel the disks in key order now (whatever the criterion says)."""
        from .engine.order import _sorted_slots

        self.relabel(_sorted_slots(self._order_keys()))

    def relabel(self, order):
        """Slot ``q`` takes the disk of slot ``order[q]``: every per-disk array, the list and
        its springs, the stored history (module docstring)."""
        from .engine import _config as cfg
        from .engine.forces import _incidence
        from .engine.order import _relabel_list

        s, nl = self.state, self.nlist
        order = np.ascontiguousarray(order, dtype=np.int64)
        if order.shape != (s.n,) or np.any(np.bincount(order, minlength=s.n) != 1):
            raise ValueError("relabel: order must be a permutation of the slots")
        for name in PER_DISK:
            arr = getattr(s, name)
            arr[:] = arr[order]  # in place: arrays handed out stay the state's
        for arr in (self.force, self.torque, self.disp, self.dtheta):
            arr[:] = arr[order]
        slot = np.empty(s.n, np.int64)
        slot[order] = np.arange(s.n)
        s.contact_pairs, s.contact_shifts = relabel_pairs(slot, s.contact_pairs, s.contact_shifts)
        if nl.x0 is not None:
            spring = self.spring if len(self.spring) == len(nl.nbr) else np.zeros(0)
            nl.row_start, nl.nbr, nl.shift, spring = _relabel_list(order, nl.row_start, nl.nbr,
                                                                   nl.shift, spring)
            if len(self.spring):
                self.spring = spring
            nl.x0 = nl.x0[order]
            if self._pair_f is not None:
                self._inc_start, self._inc_entries = _incidence(nl.row_start, nl.nbr, s.n)
        # forces again from the relabelled list: the sums in the new order, so that the run
        # goes on as one resumed from a checkpoint of this state would
        self.flags[cfg.FLAG_FORCES_CURRENT] = 0
        self.resorts += 1
