"""Method 2: incremental strain tests, relaxed (contacts may open, close and slide).

The paper's test (``one_sided_moduli``): from the relaxed state, one strain step of size ``step``
in the loading or the unloading direction of each experiment (``experiments.direction``), mapped
affinely (tangential springs take the affine slip) and relaxed by FIRE or by damped molecular
dynamics (``relax = "md"``: velocity Verlet with background damping until the residual forces
and torques are below the tolerance and the kinetic energy has gone, as the paper did with
LAMMPS). The moduli are the one-sided differences, e.g. E = -(P(eps_v + d eps_v) - P) / d eps_v.
Each step reports the contacts that opened, closed, are sliding at its end (at the Coulomb cap to
``cap_tol``) and started sliding (sliding at the end, not at the cap before).

The linear variant (``incremental_moduli``): central differences of +-delta steps, with the
uncertainty ``d<name> = |forward - backward|`` of the two one-sided estimates. As delta -> 0 it
tends to the sticking linear response when no contact is exactly at the cap (method 3,
``hessian``), and to the mean of the loading and unloading tangents when some are.

Each test starts from a copy: the state probed is never changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..conventions import pressure_shear
from ..simulation import RelaxResult, Simulation, default_dt
from ..state import ContactLaw, State
from ..timestep import design_factor, reference_stiffness
from . import (DEFAULT_CAP_TOL, DEFAULT_DELTA, DEFAULT_FTOL, DEFAULT_MD_DAMPING, DEFAULT_STEP,
               DEFAULT_SUBSTEPS, MD_MAX_STEPS, RELAX_MODES)
from .cap import at_cap
from .experiments import EXPERIMENT_MODULI, direction, experiments_of, moduli_from_step

# Damped MD checks for convergence every this many steps (a check costs about 15 MD steps).
MD_CHECK_EVERY = 250


def _stress_after(state: State, law: ContactLaw, d_eps_v: float, d_gamma: float, ftol: float,
                  max_iter: int, threads: int):
    sim = Simulation(state.copy(), law, threads=threads)
    if d_eps_v or d_gamma:
        sim.deform(d_eps_v, d_gamma)  # along the lab axes, also in a tilted cell
    res = sim.relax(ftol=ftol, max_iter=max_iter)
    P, tau = pressure_shear(sim.observables()["sigma"])
    return P, tau, res


def incremental_moduli(state: State, law: ContactLaw, mode: str = "both",
                       delta: float = DEFAULT_DELTA, ftol: float = DEFAULT_FTOL,
                       max_iter: int = 500_000, threads: int = 1) -> dict[str, float]:
    """The linear variant: E, A (mode deps), G, A' (mode dgamma) by central differences of
    +-delta steps, with uncertainties ``d<name>`` and ``relax_converged`` (1.0 or 0.0)."""
    experiments = experiments_of(mode)
    P0, tau0, res0 = _stress_after(state, law, 0.0, 0.0, ftol, max_iter, threads)
    out: dict[str, float] = {"relax_converged": float(res0.converged)}
    for experiment in experiments:
        ue, ug = (1.0, 0.0) if experiment == "deps" else (0.0, 1.0)
        plus = _stress_after(state, law, ue * delta, ug * delta, ftol, max_iter, threads)
        minus = _stress_after(state, law, -ue * delta, -ug * delta, ftol, max_iter, threads)
        out["relax_converged"] = min(out["relax_converged"], float(plus[2].converged),
                                     float(minus[2].converged))
        for name, which in EXPERIMENT_MODULI[experiment].items():
            k = 0 if which == "P" else 1
            base = P0 if k == 0 else tau0
            forward = -(plus[k] - base) / delta
            backward = -(base - minus[k]) / delta
            out[name] = -(plus[k] - minus[k]) / (2 * delta)
            out[f"d{name}"] = abs(forward - backward)
    return out


# -- the one-sided test ---------------------------------------------------------------------

def relax_md(sim: Simulation, ftol: float = DEFAULT_FTOL, damping: float = DEFAULT_MD_DAMPING,
             max_steps: int = MD_MAX_STEPS, check_every: int = MD_CHECK_EVERY) -> RelaxResult:
    """Damped velocity Verlet from rest until ``max(|F|, |T|/a) <= ftol <f_n>`` and the kinetic
    energy is at most ``N (ftol <f_n>)^2 / (2 k)`` (the energy of a displacement error of
    ``ftol <f_n> / k`` per particle), or ``max_steps`` steps.

    ``k`` is the normal stiffness of the stiffest contact, ``timestep.reference_stiffness``: kn
    for Hooke, ``(3/2) kn sqrt(R_eff d)`` at the stiffest contact for Hertz-Mindlin (the larger of
    the law's design overlap and the packing's largest, ``Simulation.stiffest_factor``), the
    stiffness of the engine's time step and of FIRE's. ``damping``: the background damping rate
    in units of ``sqrt(k / m_min)`` (each velocity decays as ``exp(-damping t)`` without forces).
    The time step is the engine's default. Returns a ``RelaxResult`` whose ``iterations`` are MD
    steps (status 'converged' or 'max_iter').
    """
    s, law = sim.state, sim.law
    s.velocities[:] = 0.0
    s.angular_velocities[:] = 0.0
    factor = sim.stiffest_factor()
    k_ref = reference_stiffness(law, design_factor(s, law, factor))
    rate = damping * math.sqrt(k_ref / float(s.masses.min()))
    dt = default_dt(s, law, factor)
    steps = 0
    while True:
        c = sim.contacts()
        force, torque = sim.static_residual(c)
        residual = float(np.sqrt(np.max(np.sum(force**2, axis=1)))) if s.n else 0.0
        if law.frictional:
            residual = max(residual, float(np.max(np.abs(torque) / s.radii)))
        mean_fn = float(np.mean(c.fn)) if c.count else 0.0
        ke = 0.5 * float(np.sum(s.masses[:, None] * s.velocities**2))
        ke += 0.5 * float(np.sum(s.inertia * s.angular_velocities**2))
        target = max(ftol * mean_fn, ftol * 1e-8 * k_ref * float(np.mean(s.radii)))
        if residual <= target and ke <= 0.5 * s.n * target**2 / k_ref:
            status = "converged"
            break
        if steps >= max_steps:
            status = "max_iter"
            break
        k = min(check_every, max_steps - steps)
        sim.run_md(k, dt=dt, background_damping=rate)
        steps += k
    s.velocities[:] = 0.0
    s.angular_velocities[:] = 0.0
    return RelaxResult(status, steps, residual, mean_fn, c.count)


@dataclass
class StepResult:
    """One strain step from a reference state: the increments, the stress change and what
    happened to the contacts (counts over the touching pairs, keyed by pair and image)."""

    d_eps_v: float
    d_gamma: float
    dP: float
    dtau: float
    opened: int
    closed: int
    at_cap: int
    started_sliding: int
    converged: bool
    iterations: int

    def as_dict(self) -> dict:
        return {"d_eps_v": self.d_eps_v, "d_gamma": self.d_gamma, "dP": self.dP,
                "dtau": self.dtau, "opened": self.opened, "closed": self.closed,
                "at_cap": self.at_cap, "started_sliding": self.started_sliding,
                "converged": self.converged, "iterations": self.iterations}


def _contact_table(sim: Simulation, cap_tol: float) -> dict[tuple, bool]:
    """``{(i, j, sx, sy): at the cap}`` of the touching pairs."""
    c = sim.contacts()
    cap = at_cap(c, sim.law, cap_tol)
    return {(int(i), int(j), int(s[0]), int(s[1])): bool(a)
            for i, j, s, a in zip(c.i, c.j, c.shift, cap)}


def strain_step(reference: Simulation, d_eps_v: float, d_gamma: float,
                ftol: float = DEFAULT_FTOL, relax: str = "fire",
                cap_tol: float = DEFAULT_CAP_TOL, max_iter: int = 500_000, threads: int = 1,
                md_damping: float = DEFAULT_MD_DAMPING, substeps: int = DEFAULT_SUBSTEPS,
                reference_table: dict | None = None,
                reference_stress: tuple[float, float] | None = None) -> StepResult:
    """One strain step from ``reference`` (relaxed, its history synced into its state), applied
    in ``substeps`` equal affine parts, each relaxed by ``relax``; ``reference`` is not changed.
    ``iterations`` sums the FIRE iterations or MD steps of the parts; ``converged`` is that of
    every part."""
    if relax not in RELAX_MODES:
        raise ValueError(f"relax must be one of {', '.join(RELAX_MODES)}, got {relax!r}")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    law = reference.law
    before = reference_table if reference_table is not None else _contact_table(reference, cap_tol)
    P0, tau0 = (reference_stress if reference_stress is not None
                else pressure_shear(reference.observables()["sigma"]))
    sim = Simulation(reference.state.copy(), law, threads=threads)
    eps_v, gamma = sim.strain
    box0, tilt0 = sim.state.box.copy(), sim.state.tilt
    converged, iterations = True, 0
    for k in range(1, substeps + 1):
        # targets from k, never accumulated: the last one is the step exactly
        if not sim.state.tilted:
            sim.set_strain(eps_v + d_eps_v * k / substeps, gamma + d_gamma * k / substeps)
        else:  # the biaxial map along the lab axes of the reference cell
            fx = math.exp(0.5 * (d_eps_v + d_gamma) * k / substeps)
            fy = math.exp(0.5 * (d_eps_v - d_gamma) * k / substeps)
            sim.set_cell([box0[0] * fx, box0[1] * fy], tilt0 * fx)
        if relax == "fire":
            res = sim.relax(ftol=ftol, max_iter=max_iter)
        else:
            res = relax_md(sim, ftol=ftol, damping=md_damping)
        converged &= res.converged
        iterations += res.iterations
    P, tau = pressure_shear(sim.observables()["sigma"])
    after = _contact_table(sim, cap_tol)
    n_at_cap = sum(after.values())
    started = sum(1 for key, cap in after.items() if cap and not before.get(key, False))
    return StepResult(float(d_eps_v), float(d_gamma), float(P - P0), float(tau - tau0),
                      opened=len(before.keys() - after.keys()),
                      closed=len(after.keys() - before.keys()), at_cap=int(n_at_cap),
                      started_sliding=int(started), converged=bool(converged),
                      iterations=int(iterations))


def one_sided_moduli(reference: Simulation, mode: str = "both", branch: str = "loading",
                     step: float = DEFAULT_STEP, ftol: float = DEFAULT_FTOL, relax: str = "fire",
                     cap_tol: float = DEFAULT_CAP_TOL, max_iter: int = 500_000,
                     threads: int = 1, md_damping: float = DEFAULT_MD_DAMPING,
                     substeps: int = DEFAULT_SUBSTEPS) -> dict:
    """The paper's test on one branch: E, A from experiment I's step, G, A' from experiment
    II's (None where the mode does not run it), and per experiment ``{deps, dgamma}:
    StepResult.as_dict()``; ``at_cap`` the contacts at the cap before the steps.

    ``reference`` must be relaxed with its history synced into its state (``sync_history``).
    """
    if not 0 < step:
        raise ValueError(f"step must be > 0, got {step}")
    eps_v, gamma = reference.strain
    table = _contact_table(reference, cap_tol)
    stress = pressure_shear(reference.observables()["sigma"])
    out: dict = {"E": None, "A": None, "G": None, "A_prime": None}
    for experiment in experiments_of(mode):
        de, dg = direction(experiment, branch, eps_v, gamma)
        res = strain_step(reference, step * de, step * dg, ftol, relax, cap_tol, max_iter,
                          threads, md_damping, substeps, table, stress)
        out.update(moduli_from_step(experiment, res.d_eps_v, res.d_gamma, res.dP, res.dtau))
        out[experiment] = res.as_dict()
    out["at_cap"] = int(sum(table.values()))
    return out
