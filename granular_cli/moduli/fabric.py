"""Method 1: the stiffness tensor from the fabric (affine, fixed contacts, Liao/Kruyt).

C_ijkl = (1/V) sum_c |l|^2 (kn n_i n_j n_k n_l + kt t_i n_j t_k n_l) over force-bearing contacts,
optionally with |l| replaced by the mean diameter (the paper's Eq. stiffness-tensor-1).
"""

from __future__ import annotations

import numpy as np

from ..conventions import moduli_from_stiffness
from ..simulation import Contacts, Simulation

MOMENT_NAMES = ("cos2", "sin2", "cos2_sq", "sin2_sq", "sin4")


def fabric_stiffness(c: Contacts, volume: float, kn: float, kt: float,
                     mean_diameter: float | None = None) -> np.ndarray:
    """C [2, 2, 2, 2] of the force-bearing contacts; ``mean_diameter`` replaces |l| if given."""
    bearing = c.fn > 0
    n = c.normal[bearing]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    l2 = (np.full(len(n), mean_diameter**2) if mean_diameter is not None
          else np.sum(c.branch[bearing] ** 2, axis=1))
    C = kn * np.einsum("c,ci,cj,ck,cl->ijkl", l2, n, n, n, n)
    if kt > 0:
        C += kt * np.einsum("c,ci,cj,ck,cl->ijkl", l2, t, n, t, n)
    return C / volume


def contact_moments(c: Contacts) -> dict[str, float]:
    """<cos 2a>, <sin 2a>, <cos^2 2a>, <sin^2 2a>, <sin 4a> over force-bearing contacts."""
    a = c.angle[c.fn > 0]
    if len(a) == 0:
        return {k: 0.0 for k in MOMENT_NAMES}
    return {"cos2": float(np.mean(np.cos(2 * a))), "sin2": float(np.mean(np.sin(2 * a))),
            "cos2_sq": float(np.mean(np.cos(2 * a) ** 2)),
            "sin2_sq": float(np.mean(np.sin(2 * a) ** 2)), "sin4": float(np.mean(np.sin(4 * a)))}


def fabric_moduli(sim: Simulation, contacts: Contacts | None = None,
                  mean_diameter: bool = False) -> dict[str, float]:
    """E, G, A, A' of method 1 with the contact moments, z and phi."""
    c = contacts if contacts is not None else sim.contacts()
    s, law = sim.state, sim.law
    ell = 2.0 * float(np.mean(s.radii)) if mean_diameter else None
    kt = law.kt if law.frictional else 0.0
    out = moduli_from_stiffness(fabric_stiffness(c, s.volume, law.kn, kt, ell))
    out.update(contact_moments(c))
    out["z"] = 2.0 * int(np.sum(c.fn > 0)) / s.n
    out["phi"] = s.packing_fraction
    return out
