"""What a FIRE relaxation takes and gives: its parameters, its result, and the control of the
cell's stress (``Simulation.relax``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .engine import _config as cfg
from .state import ContactLaw

@dataclass
class RelaxResult:
    """Outcome of a FIRE relaxation. ``status`` is 'converged', 'max_iter', 'stalled' or
    'nonfinite'; ``residual`` the largest |F| or |T|/a, ``mean_fn`` the mean normal force."""

    status: str
    iterations: int
    residual: float
    mean_fn: float
    contacts: int
    stress_residual: float = 0.0  # with a CellControl: largest |sigma : D_a - s_a|, else 0

    @property
    def converged(self) -> bool:
        return self.status == "converged"


_STATUS = {cfg.STATUS_CONVERGED: "converged", cfg.STATUS_MAX_ITER: "max_iter",
           cfg.STATUS_STALLED: "stalled", cfg.STATUS_NONFINITE: "nonfinite"}


@dataclass
class FireParams:
    """FIRE 2.0 parameters (Guenole et al., Comput. Mater. Sci. 175, 109584, 2020, Table 1),
    time steps in units of sqrt(m_min / kn)."""

    dt_start: float = 0.1
    dt_max: float = 0.35  # above ~0.5 the semi-implicit Euler step is unstable for the stiffest modes
    dt_min: float = 0.002
    f_inc: float = 1.1
    f_dec: float = 0.5
    alpha0: float = 0.25
    f_alpha: float = 0.99
    n_delay: int = 20
    n_neg_max: int = 2000


# Stress control: the cell coordinates' length is sqrt(V) and their mass the mean disk mass, so
# that the cell mode's stiffness V (D : C : D) / ell^2 (~ the bulk modulus, ~kn/2) and frequency
# are those of a particle's contact; FIRE's steps then suit both.
CELL_MASS_OF_MEAN = 1.0
# The stress residual counts as zero below this many kn when every target is zero.
STRESS_FLOOR = 1e-8


@dataclass
class CellControl:
    """Which cell strains FIRE may change, and the stress each must reach (engine/fire.py).

    ``directions [k, 3]``: upper-triangular displacement gradients ``D_a`` as (xx, yy, xy);
    ``targets [k]``: the stress along each, ``sigma : D_a = s_a`` (granmod signs, compression
    negative). The relaxation ends when the forces are balanced and ``max_a |sigma : D_a - s_a|
    <= stress_tol * max(max_a |s_a|, STRESS_FLOOR kn)``: ``stress_tol`` is relative to the
    largest target.
    """

    directions: np.ndarray
    targets: np.ndarray
    stress_tol: float = 1e-6

    def __post_init__(self):
        self.directions = np.ascontiguousarray(self.directions, dtype=float).reshape(-1, 3)
        self.targets = np.ascontiguousarray(self.targets, dtype=float).reshape(-1)
        if len(self.targets) != len(self.directions) or not 1 <= len(self.targets) <= 3:
            raise ValueError("cell control: 1 to 3 directions, one target each")
        if not (np.all(np.isfinite(self.directions)) and np.all(np.isfinite(self.targets))):
            raise ValueError("cell control: directions and targets must be finite")
        if not (math.isfinite(self.stress_tol) and self.stress_tol > 0):
            raise ValueError(f"cell control: stress_tol must be > 0, got {self.stress_tol}")

    @classmethod
    def pressure(cls, P: float, stress_tol: float = 1e-6) -> "CellControl":
        """Hold the pressure ``P = -(s11 + s22)/2`` by an isotropic strain of the cell (the
        volume is free; gamma and gamma_xy are kept)."""
        return cls(np.array([[0.5, 0.5, 0.0]]), np.array([-float(P)]), stress_tol)

    @classmethod
    def stresses(cls, stress: dict, stress_tol: float = 1e-6) -> "CellControl":
        """Hold the given components ``{"xx": s11, "yy": s22, "xy": s12}`` (granmod signs) by
        the cell's strain in the same components (the others are kept)."""
        unit = {"xx": (1.0, 0.0, 0.0), "yy": (0.0, 1.0, 0.0), "xy": (0.0, 0.0, 1.0)}
        bad = [k for k in stress if k not in unit]
        if bad or not stress:
            raise ValueError(f"cell control: components are xx, yy, xy, got {sorted(stress)}")
        keys = [k for k in unit if k in stress]
        return cls(np.array([unit[k] for k in keys]), np.array([float(stress[k]) for k in keys]),
                   stress_tol)

    def absolute_tol(self, law: ContactLaw) -> float:
        scale = float(np.max(np.abs(self.targets)))
        return self.stress_tol * (scale if scale > 0 else STRESS_FLOOR * law.kn)
