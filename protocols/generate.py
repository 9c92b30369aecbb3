"""``generate``: an isotropic, disordered, stress-free jammed packing (the paper's reference state).

Phase 1 finds a jammed state: with ``protocol = "quench"`` (default) each trial puts the same
random configuration at phi_start, phi_start + dphi, ... and minimises it (O'Hern et al.'s fast
quench); with ``"compress"`` each trial compresses the last unjammed state by dphi. Phase 2
bisects phi by decompressing the least compressed jammed state found so far, so that the
bisection follows one contact network, until the relaxed pressure is in the window
``[pressure / window, pressure * window]`` (units of kn).

Default: frictionless jamming (``friction = false``) by fast quench. Slowly compressed, the
nearly monodisperse disks of the paper (radii in [0.95, 1.05]) order hexagonally near phi = 0.86;
the quench keeps them disordered (|psi6| is recorded). Frictional jamming (``friction = true``)
is history dependent: under decompression a frictional network fails at a finite pressure, so
the window may not be reached; the least-pressure jammed state is then kept and flagged.
The frictionless reference state carries no tangential history: every contact of the later
frictional stages starts with an unstretched spring.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from granular_cli.moduli.fabric import contact_moments
from granular_cli.errors import SimulationError
from granular_cli.simulation import Simulation
from granular_cli.stages import Stage, StageParams, StageResult
from granular_cli.state import ContactLaw, State
from granular_cli.theory import measure_gap_distribution


class GenerateParams(StageParams):
    type: Literal["generate"] = "generate"
    phi_start: float = Field(0.70, gt=0, lt=0.95,
                             description="compress: the unjammed start; quench: the first trial")
    protocol: Literal["compress", "quench"] = Field("compress", description="how trials are made")
    pressure: float = Field(1e-6, gt=0, lt=0.1, description="target pressure P/kn of the jammed state")
    window: float = Field(2.0, gt=1, description="accept P in [pressure/window, pressure*window]")
    friction: bool = Field(True, description="jam with the experiment's friction (false: frictionless)")
    dphi: float = Field(0.01, gt=0, lt=0.2, description="first compression increment of phi")
    ftol: float = Field(1e-6, gt=0, lt=1, description="FIRE tolerance: max residual / mean contact force")
    max_iter: int = Field(200_000, ge=100, description="FIRE iteration bound per relaxation")
    max_trials: int = Field(200, ge=1, description="bound on compression trials")
    max_overshoots: int = Field(8, ge=1, description="compress: stop after this many jams above "
                                "the window and keep the least-pressure one")
    gap_max: float = Field(0.2, gt=0, description="gaps up to this (x mean diameter) go into Q0(xi)")

    @model_validator(mode="after")
    def _window(self):
        if self.pressure * self.window >= 0.1:
            raise ValueError("pressure * window must stay below 0.1 kn (a stress-free reference)")
        return self


def initial_state(system, seed_offset: int = 0) -> tuple[State, np.random.Generator]:
    """Random positions and radii of the [system] table at packing fraction 1 (box rescaled later)."""
    rng = np.random.default_rng(system.seed + seed_offset)
    n, r = system.n, system.radii
    if r.distribution == "uniform":
        radii = rng.uniform(r.a_min, r.a_max, n)
    else:
        n_small = int(round(r.fraction_small * n))
        radii = np.full(n, r.a_small * r.size_ratio)
        radii[rng.permutation(n)[:n_small]] = r.a_small
    area = math.pi * float(np.sum(radii**2))
    lx = math.sqrt(area * system.aspect)
    box = np.array([lx, area / lx])
    positions = rng.uniform(0.0, 1.0, (n, 2)) * box
    return State.from_radii(positions, radii, box, density=system.density), rng


def hexatic_order(sim: Simulation, tolerance: float = 0.1) -> float:
    """Global |psi6| over neighbours closer than (1 + tolerance)(a_i + a_j)."""
    s, nl = sim.state, sim.nlist
    i = np.repeat(np.arange(s.n), np.diff(nl.row_start))
    j = nl.nbr.astype(np.int64)
    l = s.positions[j] + nl.shift * s.box - s.positions[i]
    near = np.sum(l**2, axis=1) < ((1 + tolerance) * (s.radii[i] + s.radii[j])) ** 2
    i, j, l = i[near], j[near], l[near]
    phase = np.exp(6j * np.arctan2(l[:, 1], l[:, 0]))
    acc = np.zeros(s.n, complex)
    np.add.at(acc, i, phase)
    np.add.at(acc, j, phase)  # exp(6i(theta + pi)) = exp(6i theta)
    count = np.bincount(i, minlength=s.n) + np.bincount(j, minlength=s.n)
    has = count > 0
    return float(abs(np.mean(acc[has] / count[has]))) if has.any() else 0.0


def _scale_to(sim: Simulation, phi: float):
    eps_v, gamma = sim.strain
    sim.set_strain(eps_v + math.log(sim.state.packing_fraction / phi), gamma)


def run(state, params: GenerateParams, ctx) -> StageResult:
    """Phase 1 compresses the last unjammed state by dphi until it jams; phase 2 bisects phi
    by decompressing the least compressed jammed state found so far (so the bisection follows
    one contact network, on which P(phi) is continuous) until P is in the window."""
    law = ctx.law if params.friction else ContactLaw(ctx.law.kn, 0.0, 0.0, ctx.law.gamma_n, 0.0)
    p_lo, p_hi = params.pressure / params.window, params.pressure * params.window
    if ctx.resume is not None:  # resume from the saved base state and bracket
        prog = ctx.resume.progress
        phi_lo, phi_hi, trial0 = float(prog["phi_lo"]), float(prog["phi_hi"]), int(prog["step"])
        phi_hi = None if phi_hi <= 0 else phi_hi
        base = ctx.resume.state
        log = {k: list(v) for k, v in ctx.resume.series.items()}
    else:
        base, _ = initial_state(ctx.system)
        phi_lo, phi_hi, trial0 = params.phi_start - params.dphi, None, 0
        if params.protocol == "compress":  # the unjammed start the compression creeps up from
            sim = Simulation(base, law, threads=ctx.threads)
            _scale_to(sim, params.phi_start)
            sim.relax(ftol=params.ftol, max_iter=params.max_iter)
            sim.sync_history()
            phi_lo = params.phi_start
        log = {"phi": [], "P": [], "relax_iterations": [], "relax_converged": [], "accepted": []}
    a_mean = float(np.mean(base.radii))
    random_start = initial_state(ctx.system)[0]
    # A trial may stop once its forces are far below those of the target pressure: that is
    # enough to tell P < p_lo; an accepted state is then relaxed on the relative criterion alone.
    ftol_abs = 1e-2 * p_lo * law.kn * a_mean
    best, best_P = None, math.inf
    overshoots = 0
    lo_checked = phi_hi is not None  # phi_lo was tried on the decompression branch
    step = float(ctx.resume.progress.get("phi_step", params.dphi)) if ctx.resume else params.dphi
    for trial in range(trial0, params.max_trials):
        if params.protocol == "compress":
            phi = phi_lo + step  # creep up from the last unjammed state, step adapted below
        elif phi_hi is None:
            phi = phi_lo + params.dphi
        elif not lo_checked:
            phi = phi_lo  # is phi_lo below jamming on this branch too?
        else:
            phi = 0.5 * (phi_lo + phi_hi)
        quench = phi_hi is None and params.protocol == "quench"
        sim = Simulation((random_start if quench else base).copy(), law, threads=ctx.threads)
        _scale_to(sim, phi)
        res = sim.relax(ftol=params.ftol, max_iter=params.max_iter, ftol_abs=ftol_abs)
        P = sim.observables()["P"]
        if p_lo <= P <= p_hi:  # a candidate: relax on the relative criterion alone
            res = sim.relax(ftol=params.ftol, max_iter=params.max_iter, ftol_abs=0.0)
            P = sim.observables()["P"]
        if res.status == "nonfinite" or not math.isfinite(P):
            raise SimulationError(f"generate: relaxation blew up in trial {trial + 1} at phi = {phi:.6g}",
                                  cause="non-finite forces", step=trial + 1)
        sim.sync_history()
        done = p_lo <= P <= p_hi and res.converged
        for key, value in (("phi", phi), ("P", P), ("relax_iterations", res.iterations),
                           ("relax_converged", int(res.converged)), ("accepted", int(done))):
            log[key].append(value)
        ctx.report(trial + 1, None, phi=phi, P=P)
        if done:
            best = sim
            break
        if params.protocol == "compress":
            if P > p_hi:  # jammed too hard: retry from the unjammed state with a smaller step
                if res.converged and P < best_P:
                    best, best_P = sim, P
                step *= 0.25
                overshoots += 1
                if overshoots >= params.max_overshoots:
                    # A frictional packing arrests at a pressure set by the relaxation dynamics
                    # (about 7e-5 kn at N = 3000), whatever the step: keep the least one.
                    ctx.message(f"jamming overshot the window {params.max_overshoots} times; "
                                f"keeping the least-pressure jammed state (P = {best_P:.3g})")
                    break
            else:
                phi_lo, base, step = phi, sim.state, min(2.0 * step, params.dphi)
            if step < 1e-12:
                break
        elif P > p_hi:
            if res.converged:
                base = sim.state  # decompress from here on
                if best is None or P < best_P:
                    best, best_P = sim, P
            if phi_hi is not None and not lo_checked:
                phi_lo -= params.dphi  # the branch is still jammed at phi_lo: widen the bracket
            phi_hi = phi
        else:
            phi_lo, lo_checked = phi, phi_hi is not None
            if phi_hi is None:
                base = sim.state
        if phi_hi is not None and phi_hi - phi_lo < 1e-10:
            break
        ctx.maybe_checkpoint(
            trial + 1, lambda: StageResult(base, {k: np.asarray(v) for k, v in log.items()}),
            {"step": trial + 1, "phi_lo": phi_lo, "phi_hi": phi_hi or 0.0, "phi_step": step})
    if best is None:
        raise SimulationError(f"generate: no jammed state up to phi = {phi_lo:.4f} in {params.max_trials} trials")
    final = best
    final.state.velocities[:] = 0.0
    final.state.angular_velocities[:] = 0.0
    final.state.box_ref[:] = final.state.box  # the reference of all later strains
    if not params.friction:  # jammed frictionless: no tangential history to hand on
        final.state.tangential_spring[:] = 0.0
    c = final.contacts()
    obs = final.observables(c)
    moments = contact_moments(c)
    summary = {
        "phi_J": obs["phi"], "P": obs["P"], "z": obs["z"], "z_nonrattler": obs["z_nonrattler"],
        "rattlers": obs["rattlers"], "abs_cos2": abs(moments["cos2"]),
        "psi6": hexatic_order(final), "jammed_with_friction": int(params.friction),
        "pressure_in_window": int(p_lo <= obs["P"] <= p_hi),
    }
    ctx.message(f"jammed at phi = {summary['phi_J']:.5f}, P = {summary['P']:.3g}, "
                f"z = {summary['z']:.3f} (non-rattlers {summary['z_nonrattler']:.3f}), "
                f"|<cos 2a>| = {summary['abs_cos2']:.3f}, |psi6| = {summary['psi6']:.3f}")
    analysis = {"jamming": summary}
    # Q0(xi) of the reference state, for the nonlinear model of `granmod theory`
    q0 = measure_gap_distribution(final.state, params.gap_max * 2 * a_mean, 200)
    analysis["gap_distribution"] = q0.to_dict()
    return StageResult(final.state, {k: np.asarray(v) for k, v in log.items()}, analysis)


stage = Stage("generate", "isotropic stress-free jammed packing by compression-relaxation bisection",
              GenerateParams, run, needs_state=False)
