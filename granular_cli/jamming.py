"""Soft-particle jamming: the stress-free jammed reference state by compression and bisection.

Phase 1 finds a jammed state. With ``protocol = "compress"`` (generate's default) each trial
compresses the last unjammed state by ``step`` (starting at ``dphi``; divided by 4 after a jam
above the pressure window, doubled back toward ``dphi`` after an unjammed trial); with
``"quench"`` each trial puts the same random configuration at ``phi_start + dphi``, ... and
minimises it (O'Hern et al.'s fast quench). Phase 2 bisects phi by decompressing the least
compressed jammed state found so far, so that the bisection follows one contact network, on
which P(phi) is continuous, until the relaxed pressure is in the window
``[pressure / window, pressure * window]`` (units of kn).

The disks jam with the friction ``mu`` of the generation (default: the experiment's; any value
in [0, the experiment's mu]; 0 is frictionless). Frictional jamming is history dependent: under
decompression a frictional network fails at a finite pressure (about 7e-5 kn at N = 3000 with
mu = 1), so the window may not be reached: after ``max_overshoots`` jams above it the
least-pressure jammed state is kept and flagged (``pressure_in_window = 0``). Slowly compressed
without friction, the nearly monodisperse disks of the paper (radii in [0.95, 1.05]) order
hexagonally near phi = 0.86: the local and global |psi6| of the result are recorded and the
result is flagged ``disordered = 0`` (with a message) when its local order is that of a crystal
(``structure.DISORDERED_LOCAL_PSI6``). The reference keeps its tangential springs only when it
was jammed with the experiment's own law; jammed with another friction, every contact of the
later stages starts with an unstretched spring.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import SimulationError
from .moduli.fabric import contact_moments
from .packing import system_packing
from .simulation import Simulation
from .stages import StageResult
from .state import ContactLaw, State
from .structure import (CRYSTAL_LOCAL_PSI6, DISORDERED_LOCAL_PSI6, RANDOM_LOCAL_PSI6, bond_order,
                        homogeneity)
from .theory import measure_gap_distribution


def generation_law(law: ContactLaw, mu: float | None) -> ContactLaw:
    """The experiment's law with the generation's friction (``None``: the experiment's own)."""
    if mu is None or mu == law.mu:
        return law
    return dataclasses.replace(law, mu=mu)


def scale_to(sim: Simulation, phi: float):
    """Map the box affinely (at the same gamma) to packing fraction ``phi``."""
    eps_v, gamma = sim.strain
    sim.set_strain(eps_v + math.log(sim.state.packing_fraction / phi), gamma)


@dataclass
class _Loop:
    """Everything the trial loop carries from one trial to the next: saved with every
    in-progress checkpoint (scalars in ``progress``, states as snapshots) so that a resumed
    generate makes exactly the trials of an uninterrupted one."""

    trial: int                  # trials done
    phi_lo: float               # the last unjammed phi (compression: the base's)
    phi_hi: float | None        # the least jammed phi of the bisection (None: not bracketed)
    step: float                 # compression: the next increment of phi
    lo_checked: bool            # bisection: phi_lo was tried on the decompression branch
    overshoots: int             # compression: jams above the window so far
    best_P: float               # least P/kn of a converged jam above the window (inf: none)
    base: State                 # the state the next trial starts from
    best: State | None          # the state of best_P
    log: dict[str, list]

    PROGRESS = ("trial", "phi_lo", "phi_hi", "step", "lo_checked", "overshoots", "best_P")

    def progress(self) -> dict:
        # HDF5 attributes have no None and no inf: -1 stands for either (both are >= 0 else)
        out = {"step": self.trial}
        for key in self.PROGRESS:
            value = getattr(self, key)
            out[f"loop_{key}"] = -1.0 if value is None or value == math.inf else value
        return out

    def result(self) -> StageResult:
        snaps = {"base": self.base} if self.best is None else {"base": self.base, "best": self.best}
        return StageResult(self.base, {k: np.asarray(v) for k, v in self.log.items()}, {}, snaps)

    @classmethod
    def resumed(cls, ck) -> "_Loop":
        from .checkpoint import snapshot_from_dict

        prog = ck.progress
        value = {key: prog[f"loop_{key}"] for key in cls.PROGRESS}
        snaps = ck.analysis.get("snapshots", {})
        return cls(trial=int(value["trial"]), phi_lo=float(value["phi_lo"]),
                   phi_hi=None if value["phi_hi"] < 0 else float(value["phi_hi"]),
                   step=float(value["step"]), lo_checked=bool(value["lo_checked"]),
                   overshoots=int(value["overshoots"]),
                   best_P=math.inf if value["best_P"] < 0 else float(value["best_P"]),
                   base=snapshot_from_dict(snaps["base"]),
                   best=snapshot_from_dict(snaps["best"]) if "best" in snaps else None,
                   log={k: list(v) for k, v in ck.series.items()})


def _start(params, ctx, law) -> _Loop:
    base = system_packing(ctx.system)
    phi_lo = params.phi_start - params.dphi
    if params.protocol == "compress":  # the unjammed start the compression creeps up from
        sim = Simulation(base, law, threads=ctx.threads)
        scale_to(sim, params.phi_start)
        sim.relax(ftol=params.ftol, max_iter=params.max_iter)
        sim.sync_history()
        phi_lo = params.phi_start
    log = {"phi": [], "P": [], "relax_iterations": [], "relax_converged": [], "accepted": []}
    return _Loop(0, phi_lo, None, params.dphi, False, 0, math.inf, base, None, log)


def jam_soft(params, ctx) -> StageResult:
    """The jammed reference of soft disks (see the module docstring); ``params`` are generate's."""
    law = generation_law(ctx.law, params.mu)
    # the window is in units of kn: P / kn in [p_lo, p_hi]
    p_lo, p_hi = params.pressure / params.window, params.pressure * params.window
    loop = _Loop.resumed(ctx.resume) if ctx.resume is not None else _start(params, ctx, law)
    a_mean = float(np.mean(loop.base.radii))
    random_start = system_packing(ctx.system)
    # A trial may stop once its forces are far below those of the target pressure: that is
    # enough to tell P < p_lo; an accepted state is then relaxed on the relative criterion alone.
    ftol_abs = 1e-2 * p_lo * law.kn * a_mean
    accepted = None
    while loop.trial < params.max_trials:
        if params.protocol == "compress":
            phi = loop.phi_lo + loop.step  # creep up from the last unjammed state
        elif loop.phi_hi is None:
            phi = loop.phi_lo + params.dphi
        elif not loop.lo_checked:
            phi = loop.phi_lo  # is phi_lo below jamming on this branch too?
        else:
            phi = 0.5 * (loop.phi_lo + loop.phi_hi)
        quench = loop.phi_hi is None and params.protocol == "quench"
        sim = Simulation((random_start if quench else loop.base).copy(), law, threads=ctx.threads)
        scale_to(sim, phi)
        res = sim.relax(ftol=params.ftol, max_iter=params.max_iter, ftol_abs=ftol_abs)
        P = sim.observables()["P"]
        if p_lo <= P / law.kn <= p_hi:  # a candidate: relax on the relative criterion alone
            res = sim.relax(ftol=params.ftol, max_iter=params.max_iter, ftol_abs=0.0)
            P = sim.observables()["P"]
        loop.trial += 1
        if res.status == "nonfinite" or not math.isfinite(P):
            raise SimulationError(f"generate: the relaxation blew up in trial {loop.trial} at "
                                  f"phi = {phi:.6g} (non-finite forces)", cause="non-finite",
                                  step=loop.trial)
        sim.sync_history()
        p = P / law.kn
        done = p_lo <= p <= p_hi and res.converged
        for key, value in (("phi", phi), ("P", P), ("relax_iterations", res.iterations),
                           ("relax_converged", int(res.converged)), ("accepted", int(done))):
            loop.log[key].append(value)
        ctx.report(loop.trial, _estimated_total(loop, params, p, p_lo, p_hi), phi=phi, P=P)
        if done:
            accepted = sim.state
            break
        if params.protocol == "compress":
            if p > p_hi:  # jammed too hard: retry from the unjammed state with a smaller step
                if res.converged and p < loop.best_P:
                    loop.best, loop.best_P = sim.state, p
                loop.step *= 0.25
                loop.overshoots += 1
                if loop.overshoots >= params.max_overshoots:
                    # A frictional packing arrests at a pressure set by the relaxation dynamics
                    # (about 7e-5 kn at N = 3000), whatever the step: keep the least one.
                    ctx.message(_overshoot_text(params.max_overshoots, loop.best_P))
                    break
            else:
                loop.phi_lo, loop.base = phi, sim.state
                loop.step = min(2.0 * loop.step, params.dphi)
            if loop.step < 1e-12:
                break
        elif p > p_hi:
            if res.converged:
                loop.base = sim.state  # decompress from here on
                if loop.best is None or p < loop.best_P:
                    loop.best, loop.best_P = sim.state, p
            if loop.phi_hi is not None and not loop.lo_checked:
                loop.phi_lo -= params.dphi  # the branch is still jammed at phi_lo: widen the bracket
            loop.phi_hi = phi
        else:
            loop.phi_lo, loop.lo_checked = phi, loop.phi_hi is not None
            if loop.phi_hi is None:
                loop.base = sim.state
        if loop.phi_hi is not None and loop.phi_hi - loop.phi_lo < 1e-10:
            break
        ctx.maybe_checkpoint(loop.trial, loop.result, loop.progress())
    final = accepted if accepted is not None else loop.best
    if final is None:
        raise SimulationError(
            f"generate: no jammed state in {loop.trial} trials (phi up to {loop.phi_lo:.4f}): "
            + ("every jam above the window failed to relax (FIRE hit max_iter or stalled)"
               if loop.overshoots else "no trial reached the pressure window"),
            cause="not jammed", step=loop.trial)
    sim = Simulation(final, law, threads=ctx.threads)
    return reference_result(sim, law, ctx, {k: np.asarray(v) for k, v in loop.log.items()},
                            window=(p_lo, p_hi), gap_max=params.gap_max)


def _estimated_total(loop: _Loop, params, p: float, p_lo: float, p_hi: float) -> int | None:
    """A guess of the number of trials, for the progress bar (None before there is a basis):
    bisection halves the bracket each trial until it is as narrow as the window, assuming P
    grows linearly with phi across it; the creeping compression ends after max_overshoots."""
    if params.protocol == "compress":
        if loop.overshoots == 0:
            return None
        # each overshoot costs about two trials: the jam above the window and the creep back
        return loop.trial + 2 * (params.max_overshoots - loop.overshoots)
    if loop.phi_hi is None or not loop.best_P < math.inf or not p_hi > p_lo:
        return None
    width = max(loop.phi_hi - loop.phi_lo, 1e-12)
    slope = max(loop.best_P, p) / width  # P/kn per phi across the bracket (at least)
    window = (p_hi - p_lo) / slope
    return loop.trial + max(1, math.ceil(math.log2(max(width / window, 1.0))))


def _overshoot_text(times: int, best_p: float) -> str:
    if best_p == math.inf:
        return (f"jamming overshot the window {times} times and none of those jams relaxed "
                f"(FIRE hit max_iter or stalled)")
    return (f"jamming overshot the window {times} times; keeping the least-pressure jammed "
            f"state (P/kn = {best_p:.3g})")


def rigidity_problem(n: int, obs: dict, frictional: bool) -> str | None:
    """Why a relaxed state is not a jammed packing, or None. Jammed: at least half the disks
    carry the contact network and its coordination reaches the rigidity bound of a periodic
    packing, z_nr >= z_iso - 2/N' (counting 2 constraints per contact against 3 degrees of
    freedom per disk with friction, 2 without, less the 2 global translations; z_iso = 3 or 4)."""
    n_nr = n - obs["rattlers"]
    if n_nr < n / 2:
        return (f"only {n_nr} of {n} disks carry the contact network (rule: at least half; the "
                f"others are rattlers)")
    z_iso = 3.0 if frictional else 4.0
    bound = z_iso - 2.0 / n_nr
    if obs["z_nonrattler"] < bound - 1e-9:
        return (f"its coordination without rattlers, z = {obs['z_nonrattler']:.4g}, is below the "
                f"rigidity bound {z_iso:g} - 2/N' = {bound:.4g} (N' = {n_nr})")
    return None


def reference_result(sim: Simulation, law: ContactLaw, ctx, series: dict, *, window,
                     gap_max: float, extra: dict | None = None) -> StageResult:
    """The generate stage's result from a relaxed jammed state: at rest, unstrained, with its
    summary (``analysis/jamming``) and gap distribution Q0; SimulationError if it is not jammed."""
    final = sim.state
    final.velocities[:] = 0.0
    final.angular_velocities[:] = 0.0
    final.box_ref[:] = final.box  # the reference of all later strains
    if law != ctx.law:  # springs of another friction are no history of the experiment's law
        final.tangential_spring[:] = 0.0
    c = sim.contacts()
    obs = sim.observables(c)
    problem = rigidity_problem(final.n, obs, law.frictional)
    if problem:
        raise SimulationError(f"generate: the state kept at phi = {obs['phi']:.5f} is not jammed: "
                              f"{problem}", cause="not jammed")
    order = bond_order(sim)
    moments = contact_moments(c)
    p_lo, p_hi = window
    summary = {
        "phi_J": obs["phi"], "P": obs["P"], "z": obs["z"], "z_nonrattler": obs["z_nonrattler"],
        "rattlers": obs["rattlers"], "abs_cos2": abs(moments["cos2"]),
        "psi6": order.global_psi6, "psi6_local": order.local_psi6,
        "disordered": int(order.disordered), "mu_generation": law.mu,
        "jammed_with_friction": int(law.frictional),
        "pressure_in_window": int(p_lo <= obs["P"] / law.kn <= p_hi),
        **(extra or {}),
    }
    fluctuations = homogeneity(final)
    summary["density_variance_ratio_max"] = max(
        (v["ratio"] for v in fluctuations.values()), default=float("nan"))
    ctx.message(f"jammed at phi = {summary['phi_J']:.5f}, P = {summary['P']:.3g}, "
                f"z = {summary['z']:.3f} (non-rattlers {summary['z_nonrattler']:.3f}), "
                f"|<cos 2a>| = {summary['abs_cos2']:.3f}, |psi6| global {order.global_psi6:.3f}, "
                f"local {order.local_psi6:.3f}")
    if not order.disordered:
        ctx.message(f"warning: the reference is crystalline: local |psi6| = "
                    f"{order.local_psi6:.3f} > {DISORDERED_LOCAL_PSI6} (midway between jammed "
                    f"packings that cannot crystallise, <= {RANDOM_LOCAL_PSI6}, and crystallised "
                    f"ones, >= {CRYSTAL_LOCAL_PSI6}); jam with some friction (generate mu) or "
                    f"other radii")
    analysis = {"jamming": summary, "homogeneity": fluctuations}
    # Q0(xi) of the reference state, for the nonlinear model of `granmod theory`
    a_mean = float(np.mean(final.radii))
    q0 = measure_gap_distribution(final, gap_max * 2 * a_mean, 200)
    analysis["gap_distribution"] = q0.to_dict()
    return StageResult(final, series, analysis)
