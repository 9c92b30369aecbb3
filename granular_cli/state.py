"""The packing's state as plain float64 arrays, and the contact law's parameters.

Units: lengths in the units of the radii, masses from an area density ``rho`` (disk
``m = rho pi a^2``, moment of inertia ``I = m a^2 / 2``), forces in units of ``kn * length``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class ContactLaw:
    """A contact law by name with its parameters: ``name`` is ``"hooke"`` (the default:
    Hookean normal and tangential springs, Coulomb friction, LAMMPS's gran/hooke/history) or
    ``"hertz_mindlin"`` (the same forces times ``sqrt(R_eff overlap)``: gran/hertz/history);
    laws.py has the formulas and units of each.

    ``gamma_n``, ``gamma_t`` are damping rates multiplying ``m_eff * v`` (and, for Hertz-Mindlin,
    the Hertz factor), as in LAMMPS. With ``mu == 0`` or ``kt == 0`` the law is frictionless:
    no tangential springs are kept and no rotations are integrated. ``max_overlap`` belongs to
    hertz_mindlin alone (None for Hooke; default ``laws.HERTZ_MAX_OVERLAP``): the overlap, as a
    fraction of the touching distance ``a_i + a_j``, the time-step bound is designed for.
    """

    kn: float = 1.0
    kt: float = 0.5
    mu: float = 1.0
    gamma_n: float = 0.0
    gamma_t: float = 0.0
    name: str = "hooke"
    max_overlap: float | None = None

    def __post_init__(self):
        from .laws import HERTZ_MAX_OVERLAP, get_law

        for name in ("kn", "kt", "mu", "gamma_n", "gamma_t"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"contact law: {name} must be finite and >= 0, got {value}")
        if self.kn <= 0:
            raise ValueError(f"contact law: kn must be > 0, got {self.kn}")
        try:
            model = get_law(self.name)
        except ValueError as exc:
            raise ValueError(f"contact law: {exc}") from None
        if "max_overlap" in model.parameters:
            if self.max_overlap is None:
                object.__setattr__(self, "max_overlap", HERTZ_MAX_OVERLAP)
            elif not (math.isfinite(self.max_overlap) and 0 < self.max_overlap < 1):
                raise ValueError(f"contact law: max_overlap must be in (0, 1), got "
                                 f"{self.max_overlap}")
        elif self.max_overlap is not None:
            raise ValueError(f"contact law: max_overlap is a parameter of hertz_mindlin, not of "
                             f"{self.name}")

    @property
    def model(self):
        """The law's entry of the registry (laws.py): its formulas beyond the numbers here."""
        from .laws import get_law
        return get_law(self.name)

    @property
    def frictional(self) -> bool:
        return self.mu > 0 and self.kt > 0

    @property
    def damped(self) -> bool:
        return self.gamma_n > 0 or (self.frictional and self.gamma_t > 0)

    def as_array(self) -> np.ndarray:
        return np.array([self.kn, self.kt, self.mu, self.gamma_n, self.gamma_t])


# the per-disk arrays of a State, which a relabelling permutes
PER_DISK = ("positions", "velocities", "angular_velocities", "radii", "masses", "inertia", "ids")


def relabel_pairs(slot, pairs, shifts):
    """Contact pairs ``[c, 2]`` and image shifts ``[c, 2]`` under the relabelling ``disk k ->
    slot[k]``, each pair as ``i <= j``: a pair seen from its other end has the shift negated
    (the branch vector reversed) and the same tangential spring (the slip of the contact points
    and the tangent both change sign)."""
    pairs = slot[pairs]
    shifts = shifts.copy()
    swap = pairs[:, 0] > pairs[:, 1]
    pairs[swap] = pairs[swap][:, ::-1]
    shifts[swap] = -shifts[swap]
    return pairs, shifts


@dataclass
class State:
    """A 2D packing of disks in a periodic cell.

    positions ``[n, 2]`` (never wrapped), velocities ``[n, 2]``, angular_velocities ``[n]``,
    radii, masses, inertia ``[n]``; the cell ``H = [[Lx, xy], [0, Ly]]`` as ``box = [Lx, Ly]``
    and ``tilt = xy`` (0: a rectangular box), and the reference cell ``box_ref``, ``tilt_ref``
    from which strain is measured (conventions.py). The contact history is the list of touching
    pairs ``contact_pairs [c, 2]`` with image ``contact_shifts [c, 2]`` (branch vector
    ``x_j + (sx Lx + sy xy, sy Ly) - x_i``) and their tangential springs ``tangential_spring [c]``.

    ``ids [n]`` is the user's id of the disk in each slot: the arrays are in the engine's order
    (a ``Simulation`` may relabel the disks along space during a run, relabel.py), the user's
    order is the one the packing was made or imported in (``in_user_order``). Default: the
    slots are the user's order (``ids = 0..n-1``).
    """

    positions: np.ndarray
    velocities: np.ndarray
    angular_velocities: np.ndarray
    radii: np.ndarray
    masses: np.ndarray
    inertia: np.ndarray
    box: np.ndarray
    box_ref: np.ndarray
    contact_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    contact_shifts: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    tangential_spring: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tilt: float = 0.0
    tilt_ref: float = 0.0
    ids: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.radii)
        expected = {"positions": (n, 2), "velocities": (n, 2), "angular_velocities": (n,),
                    "radii": (n,), "masses": (n,), "inertia": (n,), "box": (2,), "box_ref": (2,)}
        for name, shape in expected.items():
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"state: {name} must have shape {list(shape)}, got {list(arr.shape)}")
            setattr(self, name, arr)
        self.contact_pairs = np.ascontiguousarray(self.contact_pairs, dtype=np.int64).reshape(-1, 2)
        self.contact_shifts = np.ascontiguousarray(self.contact_shifts, dtype=np.int64).reshape(-1, 2)
        self.tangential_spring = np.ascontiguousarray(self.tangential_spring, dtype=np.float64)
        if not (len(self.contact_pairs) == len(self.contact_shifts) == len(self.tangential_spring)):
            raise ValueError("state: contact_pairs, contact_shifts and tangential_spring differ in length")
        if n < 2:
            raise ValueError(f"state: need at least 2 particles, got {n}")
        if np.any(self.radii <= 0) or np.any(self.masses <= 0):
            raise ValueError("state: radii and masses must be > 0")
        if np.any(self.box <= 0) or np.any(self.box_ref <= 0):
            raise ValueError("state: box lengths must be > 0")
        for name in ("tilt", "tilt_ref"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.size != 1 or not np.isfinite(value).all():
                raise ValueError(f"state: {name} must be one finite number, got {value!r}")
            setattr(self, name, float(value.reshape(())))
        if self.ids is None:
            self.ids = np.arange(n, dtype=np.int64)
        else:
            ids = np.ascontiguousarray(self.ids, dtype=np.int64).reshape(-1)
            if len(ids) != n or ids.min() < 0 or ids.max() >= n or np.any(
                    np.bincount(ids, minlength=n) != 1):
                raise ValueError("state: ids (the slot order) must be a permutation of 0..n-1")
            self.ids = ids

    @property
    def user_ordered(self) -> bool:
        """True when the slots are the user's order (``ids == 0..n-1``)."""
        return bool(np.all(self.ids == np.arange(self.n)))

    def permuted(self, order) -> "State":
        """The same packing with slot ``q`` holding the disk of slot ``order[q]`` (``ids``
        follow; the contact history is relabelled, each pair as ``i <= j``, and sorted by (i,
        j, shift) as the engine lists them)."""
        order = np.asarray(order, dtype=np.int64)
        slot = np.empty(self.n, np.int64)
        slot[order] = np.arange(self.n)
        pairs, shifts = relabel_pairs(slot, self.contact_pairs, self.contact_shifts)
        keep = np.lexsort((shifts[:, 1], shifts[:, 0], pairs[:, 1], pairs[:, 0]))
        per_disk = {k: getattr(self, k)[order] for k in PER_DISK}
        return replace(self, **per_disk, box=self.box.copy(), box_ref=self.box_ref.copy(),
                       contact_pairs=pairs[keep], contact_shifts=shifts[keep],
                       tangential_spring=self.tangential_spring[keep])

    def in_user_order(self) -> "State":
        """The state with its slots in the user's order (``ids = 0..n-1``): what files and
        exports hold. ``self`` (not a copy) if it is so already."""
        if self.user_ordered:
            return self
        order = np.empty(self.n, np.int64)
        order[self.ids] = np.arange(self.n)
        return self.permuted(order)

    @property
    def tilted(self) -> bool:
        """True unless the cell and the reference are rectangular (tilt = tilt_ref = 0)."""
        return self.tilt != 0.0 or self.tilt_ref != 0.0

    @property
    def cell(self) -> np.ndarray:
        """``H = [[Lx, xy], [0, Ly]]``."""
        return np.array([[self.box[0], self.tilt], [0.0, self.box[1]]])

    def equivalent(self, k: int) -> "State":
        """The same packing described by the cell with tilt ``xy - k Lx`` (and ``xy_ref - k
        Lx_ref``, so that the strain is the same): contact shifts ``(sx + k sy, sy)``."""
        s = self.copy()
        s.tilt = self.tilt - k * self.box[0]
        s.tilt_ref = self.tilt_ref - k * self.box_ref[0]
        s.contact_shifts[:, 0] += int(k) * s.contact_shifts[:, 1]
        return s

    @property
    def n(self) -> int:
        return len(self.radii)

    @property
    def volume(self) -> float:
        return float(self.box[0] * self.box[1])

    @property
    def packing_fraction(self) -> float:
        return float(np.pi * np.sum(self.radii**2) / self.volume)

    def copy(self) -> "State":
        return replace(self, **{k: np.copy(v) for k, v in self.__dict__.items()})

    @classmethod
    def from_radii(cls, positions, radii, box, density: float = 1.0, box_ref=None,
                   tilt: float = 0.0, tilt_ref: float | None = None) -> "State":
        """State at rest with disk masses ``rho pi a^2`` and inertia ``m a^2 / 2``; the
        reference cell is the cell unless given."""
        radii = np.asarray(radii, dtype=float)
        n = len(radii)
        masses = density * np.pi * radii**2
        box = np.asarray(box, dtype=float)
        return cls(
            positions=np.asarray(positions, dtype=float), velocities=np.zeros((n, 2)),
            angular_velocities=np.zeros(n), radii=radii, masses=masses,
            inertia=0.5 * masses * radii**2, box=box,
            box_ref=box.copy() if box_ref is None else np.asarray(box_ref, dtype=float),
            tilt=tilt, tilt_ref=tilt if tilt_ref is None else tilt_ref,
        )
