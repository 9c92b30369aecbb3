"""What a ``Simulation`` reads off its state: contacts, stress, energies, residual forces."""

from __future__ import annotations

import numpy as np

from .contacts import Contacts
from .conventions import pressure_shear, strain_of_cell
from .engine.observables import _contacts


class Readout:
    """Contacts and observables of a ``Simulation`` (a mixin: it uses the state, the law, the
    list and the springs of the simulation)."""

    def contacts(self) -> Contacts:
        s, nl, law = self.state, self.nlist, self.law
        self._ensure_list()
        i, j, shift, branch, overlap, ft, index = _contacts(
            s.positions, s.radii, self._cell_array(), nl.row_start, nl.nbr, nl.shift,
            self.spring, law.kn, law.kt, law.frictional)
        if law.model.overlap_dependent:  # the law's static forces (laws.py); ft is kt * spring
            fn, ft = law.model.static_forces(law, overlap, s.radii[i], s.radii[j], ft)
        else:
            fn = law.kn * overlap
        sliding = np.abs(ft) >= law.mu * fn * (1.0 - 1e-12) if law.frictional else np.zeros(len(i), bool)
        return Contacts(i, j, shift, branch, overlap, fn, ft, sliding, index)

    def sync_history(self):
        """Write the touching pairs and their springs back into the state."""
        c = self.contacts()
        self.state.contact_pairs = np.stack([c.i, c.j], axis=1)
        self.state.contact_shifts = c.shift.copy()
        # the springs themselves: ft / kt would round them for kt not a power of two
        self.state.tangential_spring = (self.spring[c.index].copy() if self.law.frictional
                                        else np.zeros(c.count))
        return c

    def observables(self, contacts: Contacts | None = None) -> dict:
        """Stress, P, tau, the strain measures (``conventions.strain_of_cell``: eps_v, gamma,
        gamma_xy, eps_xx, eps_yy, eps_xy, gamma_principal, strain_angle) and the tilt,
        energies, coordination and residual forces of the current state."""
        s, law = self.state, self.law
        c = contacts if contacts is not None else self.contacts()
        f = c.force_on_i()
        sigma = np.einsum("ci,cj->ij", f, c.branch) / s.volume
        P, tau = pressure_shear(sigma)
        energy = self.elastic_energy(c)
        ke = 0.5 * float(np.sum(s.masses[:, None] * s.velocities**2))
        ke += 0.5 * float(np.sum(s.inertia * s.angular_velocities**2))
        rattler = rattlers(s.n, c, 2 if law.frictional else 3)
        n_nr = int(np.sum(~rattler))
        keep = ~(rattler[c.i] | rattler[c.j])
        strain = strain_of_cell(s.box, s.tilt, s.box_ref, s.tilt_ref)
        force, torque = self.static_residual(c)
        return {
            "sigma": sigma, "P": P, "tau": tau, **strain, "tilt": s.tilt,
            "phi": s.packing_fraction, "elastic_energy": energy, "kinetic_energy": ke,
            "contacts": c.count, "z": 2.0 * c.count / s.n,
            "z_nonrattler": 2.0 * float(np.sum(keep)) / n_nr if n_nr else 0.0,
            "rattlers": int(np.sum(rattler)),
            "max_force": float(np.sqrt(np.max(np.sum(force**2, axis=1)))) if s.n else 0.0,
            "max_torque": float(np.max(np.abs(torque))) if s.n else 0.0,
            "mean_fn": float(np.mean(c.fn)) if c.count else 0.0,
        }

    def static_residual(self, c: Contacts | None = None):
        """Net static contact force [n, 2] and torque [n] on each particle."""
        s = self.state
        c = c if c is not None else self.contacts()
        f = c.force_on_i()
        force = np.zeros((s.n, 2))
        np.add.at(force, c.i, f)
        np.add.at(force, c.j, -f)
        torque = np.zeros(s.n)
        np.add.at(torque, c.i, s.radii[c.i] * c.ft)
        np.add.at(torque, c.j, s.radii[c.j] * c.ft)
        return force, torque

    def elastic_energy(self, c: Contacts | None = None) -> float:
        """Elastic energy of the contacts (laws.py: the law's normal and tangential springs)."""
        c = c if c is not None else self.contacts()
        law, r = self.law, self.state.radii
        return law.model.elastic_energy(law, c.overlap, r[c.i], r[c.j], c.ft)

    def total_energy(self) -> float:
        """Kinetic (translational and rotational) plus elastic energy of the current state."""
        s = self.state
        energy = self.elastic_energy()
        energy += 0.5 * float(np.sum(s.masses[:, None] * s.velocities**2))
        return energy + 0.5 * float(np.sum(s.inertia * s.angular_velocities**2))


def rattlers(n: int, c: Contacts, min_contacts: int) -> np.ndarray:
    """Boolean mask of rattlers: particles left with fewer than ``min_contacts`` force-bearing
    contacts after iteratively removing such particles."""
    rattler = np.zeros(n, bool)
    bearing = c.fn > 0
    ci, cj = c.i[bearing], c.j[bearing]
    for _ in range(n + 1):
        keep = ~(rattler[ci] | rattler[cj])
        counts = np.bincount(ci[keep], minlength=n) + np.bincount(cj[keep], minlength=n)
        new = (counts < min_contacts) & ~rattler
        if not new.any():
            break
        rattler |= new
    return rattler
