"""The contact network of a stored state and the loads on each disk, as trajectory files and
figures show them.

Computed from the state's contact history with its contact law (``Simulation.contacts``), with
the conventions of ``granular_cli/conventions.py``: the branch vector ``l = x_j + shift * box -
x_i``, ``n = l / |l|``, ``t = (-n_y, n_x)``, the force on ``i`` from ``j`` is ``-f_n n + f_t t``.
Only contact (spring) forces enter: no damping terms, which vanish at rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..contacts import Contacts
from ..state import ContactLaw, State


@dataclass(kw_only=True)
class Network(Contacts):
    """Contacts ``[c]`` (``i < j`` or ``i == j`` for a self-image) and per-disk loads ``[n]``.

    ``branch [c, 2]`` is ``l`` (image included), ``fn`` the normal force (``> 0`` repulsive),
    ``ft`` the tangential force along ``t``, ``sliding`` whether ``|f_t|`` is at the Coulomb
    cap. ``force [n, 2]`` and ``torque [n]`` are the net contact force and torque on each disk;
    ``stress [n, 2, 2]`` is each disk's share of ``V sigma``: ``s_p = 1/2 sum_{c at p} f_c (x)
    l_c`` (``f`` on ``i``, ``l`` from ``i``), so that ``sum_p s_p = V sigma`` (compression
    negative). ``rattler [n]`` marks the disks left out of the force-bearing network
    (``simulation.rattlers``: fewer than 2 contacts with friction, 3 without).
    """

    force: np.ndarray
    torque: np.ndarray
    stress: np.ndarray
    rattler: np.ndarray
    sigma: np.ndarray  # [2, 2] stress of the state, sum_p s_p / V

    def normal_only_sigma(self, volume: float) -> np.ndarray:
        """The stress ``[2, 2]`` of the normal forces alone (every tangential spring at zero)."""
        f = -self.fn[:, None] * self.normal
        return np.einsum("ci,cj->ij", f, self.branch) / volume


def contact_network(state: State, law: ContactLaw) -> Network:
    """The contact network of ``state`` (springs from its contact history) under ``law``, its
    disks and pairs in the user's order (``State.in_user_order``)."""
    from ..simulation import Simulation, rattlers  # numba: only when contacts are wanted

    state = state.in_user_order()

    sim = Simulation(state.copy(), law)
    c = sim.contacts()
    force, torque = sim.static_residual(c)
    f = c.force_on_i()
    pair = 0.5 * np.einsum("ci,cj->cij", f, c.branch)
    stress = np.zeros((state.n, 2, 2))
    np.add.at(stress, c.i, pair)
    np.add.at(stress, c.j, pair)
    sigma = np.einsum("ci,cj->ij", f, c.branch) / state.volume
    return Network(i=c.i.astype(np.int64), j=c.j.astype(np.int64),
                   shift=c.shift.astype(np.int64), branch=c.branch, overlap=c.overlap, fn=c.fn,
                   ft=c.ft, sliding=np.asarray(c.sliding, bool), index=c.index, force=force,
                   torque=torque,
                   stress=stress, rattler=rattlers(state.n, c, 2 if law.frictional else 3),
                   sigma=sigma)
