"""The touching pairs of a packing with their geometry and static forces (plain arrays, no
engine: ``Simulation.contacts`` fills them; conventions.py has the frame and signs).

The forces are the contact law's (laws.py): ``fn = kn * overlap`` and ``ft = kt * spring`` for
Hooke, the same times the Hertz factor ``p = sqrt(R_eff overlap)`` for Hertz-Mindlin. So with
Hertz-Mindlin every contact has its own tangent stiffness, ``d fn / d overlap = (3/2) kn p`` and
``d ft / d spring = kt p``: ``laws.contact_stiffness(law, contacts, radii)`` gives them per contact
(methods 1 and 3 use them, moduli/fabric.py and moduli/hessian.py), and ``fn / overlap`` is not
a contact's stiffness."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Contacts:
    """Touching pairs. ``branch [c, 2]`` is l = x_j - x_i (image included), ``normal`` = l/|l|,
    ``fn`` = kn * overlap, ``ft`` = kt * spring (Hertz-Mindlin: each times sqrt(R_eff overlap),
    module docstring); the force on i is -fn n + ft t."""

    i: np.ndarray
    j: np.ndarray
    shift: np.ndarray
    branch: np.ndarray
    overlap: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    sliding: np.ndarray
    index: np.ndarray | None = None  # list entry of each contact (its spring is spring[index])

    @property
    def count(self) -> int:
        return len(self.i)

    @property
    def length(self) -> np.ndarray:
        return np.sqrt(np.sum(self.branch**2, axis=1))

    @property
    def normal(self) -> np.ndarray:
        return self.branch / self.length[:, None]

    @property
    def tangent(self) -> np.ndarray:
        n = self.normal
        return np.stack([-n[:, 1], n[:, 0]], axis=1)

    @property
    def angle(self) -> np.ndarray:
        """Contact angle alpha in (-pi, pi] from the x axis."""
        return np.arctan2(self.branch[:, 1], self.branch[:, 0])

    def force_on_i(self) -> np.ndarray:
        return -self.fn[:, None] * self.normal + self.ft[:, None] * self.tangent
