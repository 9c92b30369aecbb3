"""``generate`` with ``method = "contact_dynamics"``: the paper's rigid, stress-free reference.

The disks of the experiment's ``[system]`` (its radii and seed) start dilute and without
overlaps (``contact_dynamics.dilute_start`` at ``phi_start``) and compact by contact dynamics at
constant isotropic pressure, with the generation's friction, until the jam criteria of
``contact_dynamics.py`` hold or ``max_steps`` is reached (then the stage fails and says how far
it got). The result is the reference of the soft stages: its disks touch, overlap by at most
``overlap_tol`` mean diameters, and carry no tangential springs. The checkpoint keeps the
contact-dynamics contact forces (``analysis/contact_dynamics``, in units of the CD pressure times
a mean diameter) and the gap distribution Q0 of this exact reference.

In-progress checkpoints hold the loop state of the run (``analysis/contact_dynamics_loop``), so a
resumed stage continues bitwise; one is written after every ``CHECKPOINT_STRIDE`` time steps
when ``[run] checkpoint_every_steps`` (counted in strides) or ``checkpoint_every_seconds`` says so.
"""

from __future__ import annotations

import numpy as np

from .contact_dynamics import (STATUS_JAMMED, CDParams, dilute_start, jam_contact_dynamics,
                               packing_diagnostics)
from .errors import SimulationError
from .jamming import generation_law, rigidity_problem
from .packing import system_packing
from .stages import StageResult
from .structure import CRYSTAL_LOCAL_PSI6, DISORDERED_LOCAL_PSI6, RANDOM_LOCAL_PSI6

CHECKPOINT_STRIDE = 100    # time steps between chances to write an in-progress checkpoint
PROGRESS_STRIDE = 200      # time steps between progress lines
LOOP_KEY = "contact_dynamics_loop"


def cd_params(settings, mu: float) -> CDParams:
    """The ``CDParams`` of generate's ``contact_dynamics`` settings and friction ``mu``."""
    keys = ("dt_factor", "box_mass", "gs_tol", "gs_max_iter", "polish_gs_tol",
            "polish_gs_max_iter", "stall_checks", "stall_tol", "force_tol", "stress_tol",
            "velocity_tol", "overlap_tol", "max_steps")
    return CDParams(mu=mu, **{k: getattr(settings, k) for k in keys})


def start_state(params, system):
    """The dilute, overlap-free start: the radii of the experiment's system, placed at random."""
    radii = system_packing(system).radii
    return dilute_start(radii, params.contact_dynamics.phi_start, seed=system.seed,
                        aspect=system.aspect, density=system.density)


def jam_rigid(params, ctx) -> StageResult:
    """The jammed rigid reference (see the module docstring); ``params`` are generate's."""
    law = generation_law(ctx.law, params.mu)
    cdp = cd_params(params.contact_dynamics, law.mu if law.frictional else 0.0)
    start = start_state(params, ctx.system)
    resume = None
    if ctx.resume is not None:
        resume = ctx.resume.analysis.get(LOOP_KEY)
        if not isinstance(resume, dict):
            raise SimulationError("generate: the in-progress checkpoint holds no contact-dynamics "
                                  "loop state", cause="resume")

    def progress(info):
        # no total: the run ends when the packing jams, max_steps is only a bound
        ctx.report(info["step"], None, phi=info["phi"],
                   pressure_residual=info["pressure_residual"], sweeps=info["mean_sweeps"])

    def checkpoint(loop_state):
        ctx.maybe_checkpoint(int(loop_state["step"]) // CHECKPOINT_STRIDE,
                             lambda: _partial(start, loop_state), {"step": int(loop_state["step"])})

    result = jam_contact_dynamics(start, cdp, resume=resume, progress=progress,
                                  progress_every=PROGRESS_STRIDE, checkpoint=checkpoint,
                                  checkpoint_every=CHECKPOINT_STRIDE, analyse=False)
    d = result.diagnostics
    if result.status != STATUS_JAMMED:
        raise SimulationError(
            f"generate: contact dynamics did not jam within contact_dynamics.max_steps = "
            f"{cdp.max_steps} time steps (phi = {d['phi_J']:.5f}, force residual "
            f"{d['force_residual']:.2g} of <f_n>, velocity {d['velocity']:.2g} d/t0; raise "
            f"max_steps or loosen force_tol/velocity_tol)", cause="not jammed", step=d["steps"])
    d.update(packing_diagnostics(result, cdp, params.gap_max, law=ctx.law))
    return _reference(result, cdp, ctx, law)


def _partial(start, loop_state) -> StageResult:
    state = start.copy()
    state.positions = np.asarray(loop_state["positions"], float).copy()
    state.velocities = np.asarray(loop_state["velocities"], float).copy()
    state.angular_velocities = np.asarray(loop_state["angular_velocities"], float).copy()
    state.box = np.asarray(loop_state["box"], float).copy()
    return StageResult(state, {}, {LOOP_KEY: dict(loop_state)})


def _reference(result, cdp: CDParams, ctx, law) -> StageResult:
    d = result.diagnostics
    state = result.state
    obs = {"rattlers": d["rattlers"], "z_nonrattler": d["z_nonrattler"]}
    # At rest and balanced under the box pressure, the packing is jammed by construction; the
    # counting bound can still miss by the contacts below force_tol <f_n> (not counted) and the
    # force-carrying two-contact chain disks of a frictionless near-crystal (rattlers by the rule).
    problem = rigidity_problem(state.n, obs, cdp.frictional)
    if problem:
        ctx.message(f"note: counting only contacts above force_tol <f_n>, {problem}")
    ratios = [v["ratio"] for v in d["homogeneity"].values()]
    summary = {
        "phi_J": d["phi_J"], "P": d["soft_P_over_kn"] * ctx.law.kn, "z": d["z"],
        "z_nonrattler": d["z_nonrattler"], "rattlers": d["rattlers"], "abs_cos2": d["abs_cos2"],
        "psi6": d["psi6"], "psi6_local": d["psi6_local"], "disordered": d["disordered"],
        "mu_generation": law.mu, "jammed_with_friction": int(cdp.frictional),
        "rigid": 1, "max_overlap": d["max_overlap"],
        "counting_bound_met": int(problem is None),
        "density_variance_ratio_max": max(ratios) if ratios else float("nan"),
    }
    ctx.message(f"jammed by contact dynamics in {d['steps']} steps ({d['gs_sweeps']} Gauss-Seidel "
                f"sweeps): phi = {d['phi_J']:.5f}, z = {d['z']:.3f} (non-rattlers "
                f"{d['z_nonrattler']:.3f}), |<cos 2a>| = {d['abs_cos2']:.3f}, |psi6| global "
                f"{d['psi6']:.3f}, local {d['psi6_local']:.3f}, overlap <= "
                f"{d['max_overlap']:.2g} d, soft P/kn = {d['soft_P_over_kn']:.2g}")
    if not d["disordered"]:
        ctx.message(f"warning: the reference is crystalline: local |psi6| = "
                    f"{d['psi6_local']:.3f} > {DISORDERED_LOCAL_PSI6} (midway between jammed "
                    f"packings that cannot crystallise, <= {RANDOM_LOCAL_PSI6}, and crystallised "
                    f"ones, >= {CRYSTAL_LOCAL_PSI6})")
    keep = ("status", "steps", "gs_sweeps", "gs_unconverged_steps", "list_builds", "quenches",
            "polish_step", "dt", "t0", "pressure_x", "pressure_y", "force_residual", "velocity",
            "mean_fn", "max_contact_gap", "coulomb_ratio_max", "contacts", "contacts_nonrattler",
            "soft_contacts", "soft_P_over_kn")
    forces = {
        "pressure": cdp.pressures[0], "mu": cdp.mu,
        "tolerances": {k: getattr(cdp, k) for k in ("gs_tol", "force_tol", "stress_tol",
                                                    "velocity_tol", "overlap_tol")},
        **{k: d[k] for k in keep},
        "pairs": result.contact_pairs, "shifts": result.contact_shifts,
        "branch": result.branch, "gap": result.gap, "fn": result.fn, "ft": result.ft,
        "bearing": result.bearing.astype(np.int8), "rattler": result.rattler.astype(np.int8),
    }
    analysis = {"jamming": summary, "homogeneity": d["homogeneity"],
                "contact_dynamics": forces, "gap_distribution": d["gap_distribution"]}
    series = {k: np.asarray(v) for k, v in result.series.items()}
    return StageResult(state, series, analysis)
