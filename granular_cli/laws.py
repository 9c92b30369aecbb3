"""Contact laws by name: what ``[contact] law = "..."`` and ``ContactLaw.name`` choose.

Each law is one entry of ``LAWS``: its ``[contact]`` parameters, the pair force the engine
compiles it with (``engine/contact.py``, ``engine/forces.py``), and the host-side pieces the rest
of granmod asks of a contact (static forces, tangent stiffnesses, elastic energy, the constants
of the stability bound). Both laws keep the same tangential history: the spring ``s``, the
accumulated tangential slip of the contact points (engine/contact.py has the frame and signs).

* ``"hooke"`` (the default; LAMMPS ``pair_style gran/hooke/history``)::

      f_n = kn d - gamma_n m_eff v_n,   f_t = kt s + gamma_t m_eff v_t,   |f_t| <= mu |f_n|

* ``"hertz_mindlin"`` (LAMMPS ``pair_style gran/hertz/history``): the same forces times the Hertz
  factor ``p = sqrt(R_eff d)``, ``R_eff = a_i a_j / (a_i + a_j)`` (LAMMPS's ``polyhertz``)::

      f_n = p (kn d - gamma_n m_eff v_n) = kn sqrt(R_eff) d^(3/2) - p gamma_n m_eff v_n
      f_t = p (kt s + gamma_t m_eff v_t),   |f_t| <= mu |f_n|  (f_n with its damping)

  so kn and kt are in force/length^2 and gamma_n, gamma_t in 1/(time length). The normal force
  derives from ``U_n = (2/5) kn sqrt(R_eff) d^(5/2) = (2/5) kn p d^2``; the tangent stiffnesses
  are ``d f_n / d d = (3/2) kn p`` and ``d f_t / d s = kt p``, and at fixed ``s``
  ``d f_t / d d = kt s p / (2 d) = f_t / (2 d)`` (the Mindlin stiffness grows with the overlap).
  The elastic energy reported is ``U_n + f_t^2 / (2 kt p)``: with a load-dependent tangential
  stiffness the tangential work is path dependent, and that is the energy of the spring as it
  stands. ``max_overlap`` (a fraction of the touching distance ``a_i + a_j``, default 0.05) is
  the overlap the time-step bound is designed for: timestep.py takes the stiffest contact at
  ``p = a_max sqrt(max_overlap)`` or at the packing's largest ``p``, whichever is larger, and
  ``Simulation`` takes it again at every neighbour-list build (MD refuses to go on with a step
  above the new bound, FIRE shrinks its steps).

  On the cap the spring is rescaled to it, unless it is exactly zero: then, as LAMMPS does, the
  tangential force is zero (only the damping of a contact evaluated before any slip, as at a
  LAMMPS setup, can exceed the cap with a zero spring; granmod's Hookean law caps that force).

``ContactLaw`` (state.py) holds the name and the numbers; ``law.model`` is the entry here.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

DEFAULT_LAW = "hooke"
HERTZ_MAX_OVERLAP = 0.05  # the default of [contact] max_overlap (hertz_mindlin)


class PairLaw:
    """One contact law (subclasses below). Arrays are per contact ``[c]``; ``law`` is the
    ``ContactLaw`` with the numbers."""

    name: str = ""
    summary: str = ""
    lammps_style: str = ""
    # the [contact] keys of the law (ContactConfig validates that no other law's key is given)
    parameters: tuple[str, ...] = ("kn", "kt", "mu", "gamma_n", "gamma_t")
    # True if a contact's stiffness depends on its overlap (the stability bound then does too)
    overlap_dependent: bool = False

    def specialise(self, kernel):
        """``kernel`` (a jitted function that reaches the pair force) compiled with this law's
        pair force: the kernel itself for Hooke, a twin for the others (engine/specialise.py;
        one set of twins per law and process)."""
        return kernel

    def kernels(self, frictional: bool, damped: bool):
        """(md_run, fire_run, fire_cell_run) of engine/kernels.py compiled with this law's pair
        force and these flags (made once per process)."""
        key = (bool(frictional), bool(damped))
        if key not in self._flagged:
            from .engine import kernels
            from .engine.specialise import with_flags
            self._flagged[key] = tuple(
                with_flags(self.specialise(k), *key)
                for k in (kernels.md_run, kernels.fire_run, kernels.fire_cell_run))
        return self._flagged[key]

    @cached_property
    def _flagged(self) -> dict:
        return {}

    def factor(self, law, overlap, ai, aj) -> np.ndarray:
        """The factor of every force of the Hookean law (ones for Hooke)."""
        return np.ones_like(overlap)

    def static_forces(self, law, overlap, ai, aj, kt_spring):
        """(f_n, f_t) without viscous terms, from the overlaps and ``kt * spring``."""
        return law.kn * overlap, kt_spring

    def stiffness(self, law, overlap, ai, aj, ft):
        """(kn_c = d f_n / d d, kt_c = d f_t / d s, d f_t / d d at fixed s) of each contact."""
        ones = np.ones_like(overlap)
        return law.kn * ones, law.kt * ones, np.zeros_like(overlap)

    def elastic_energy(self, law, overlap, ai, aj, ft) -> float:
        """Elastic energy of the contacts: normal springs and, with friction, tangential ones."""
        energy = 0.5 * law.kn * float(np.sum(overlap**2))
        if law.frictional:
            energy += 0.5 * float(np.sum(ft**2)) / law.kt
        return energy

    def design_factor(self, law, radii) -> float:
        """The Hertz factor of the stiffest contact the stability bound is designed for (1 for
        laws whose stiffness does not depend on the overlap)."""
        return 1.0

    def max_factor(self, law, overlap, ai, aj) -> float:
        """The largest factor of the given contacts (0 if none)."""
        return 1.0

    def tangent_constants(self, law, factor: float):
        """(kn, kt, gamma_n, gamma_t) of a Hookean pair with the tangent stiffnesses and damping
        rates of a contact with Hertz factor ``factor``: the constants of the stability bound
        (timestep.py). Hooke's own numbers, whatever the factor."""
        return law.kn, law.kt, law.gamma_n, law.gamma_t

    def lammps_pair_style(self, law) -> str:
        """The LAMMPS ``pair_style`` line of the law (dampflag 1: gamma_t as given)."""
        return (f"pair_style {self.lammps_style} {law.kn!r} {law.kt!r} {law.gamma_n!r} "
                f"{law.gamma_t!r} {law.mu!r} 1")


class Hooke(PairLaw):
    name = "hooke"
    summary = "Hookean normal and tangential springs, Coulomb friction (gran/hooke/history)"
    lammps_style = "gran/hooke/history"


class HertzMindlin(PairLaw):
    name = "hertz_mindlin"
    summary = ("Hertz normal force ~ d^(3/2), Mindlin tangential stiffness ~ sqrt(d) with "
               "history, Coulomb friction (gran/hertz/history)")
    lammps_style = "gran/hertz/history"
    parameters = PairLaw.parameters + ("max_overlap",)
    overlap_dependent = True

    def __init__(self):
        self._twins: dict = {}  # engine/specialise.py's memo: each function twinned once

    def specialise(self, kernel):
        from .engine import forces, rows
        from .engine.specialise import specialise

        swap = {forces._pair_force: forces._pair_force_hertz_mindlin,
                rows._law_reads_radii: rows._law_reads_radii_hertz_mindlin}
        return specialise(kernel, swap, "_hertz_mindlin", self._twins)

    def factor(self, law, overlap, ai, aj):
        # the engine's arithmetic (contact.hertz_factor), so that the forces agree bit for bit
        return np.sqrt(overlap * ai * aj / (ai + aj))

    def static_forces(self, law, overlap, ai, aj, kt_spring):
        p = self.factor(law, overlap, ai, aj)
        return p * (law.kn * overlap), p * kt_spring

    def stiffness(self, law, overlap, ai, aj, ft):
        p = self.factor(law, overlap, ai, aj)
        return 1.5 * law.kn * p, law.kt * p, ft / (2.0 * overlap)

    def elastic_energy(self, law, overlap, ai, aj, ft) -> float:
        p = self.factor(law, overlap, ai, aj)
        energy = 0.4 * law.kn * float(np.sum(p * overlap**2))
        if law.frictional:
            energy += 0.5 * float(np.sum(ft**2 / p)) / law.kt
        return energy

    def design_factor(self, law, radii) -> float:
        # d = max_overlap (a + a) and R_eff = a / 2 for two of the largest disks
        return float(np.max(radii)) * math.sqrt(law.max_overlap)

    def max_factor(self, law, overlap, ai, aj) -> float:
        return float(np.max(self.factor(law, overlap, ai, aj))) if len(overlap) else 0.0

    def tangent_constants(self, law, factor: float):
        return 1.5 * law.kn * factor, law.kt * factor, law.gamma_n * factor, law.gamma_t * factor


LAWS: dict[str, PairLaw] = {law.name: law for law in (Hooke(), HertzMindlin())}


def law_names() -> list[str]:
    return list(LAWS)


def get_law(name: str) -> PairLaw:
    """The law named ``name``, or a ValueError listing the known ones."""
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown law {name!r}; one of: {', '.join(LAWS)}") from None


def parameter_owners() -> dict[str, list[str]]:
    """Each law-specific [contact] key with the laws that have it."""
    owners: dict[str, list[str]] = {}
    for law in LAWS.values():
        for key in law.parameters:
            owners.setdefault(key, []).append(law.name)
    return {k: v for k, v in owners.items() if len(v) < len(LAWS)}


def contact_stiffness(law, c, radii):
    """(kn, kt, k') ``[c]`` of the contacts ``c`` (a ``Contacts``): ``d f_n / d d``, ``d f_t / d s``
    and ``d f_t / d d`` at fixed spring, each at its contact's overlap (``PairLaw.stiffness``);
    kt and k' are 0 for a frictionless law."""
    kn, kt, kd = law.model.stiffness(law, c.overlap, radii[c.i], radii[c.j], c.ft)
    if not law.frictional:
        kt, kd = np.zeros(c.count), np.zeros(c.count)
    return kn, kt, kd
