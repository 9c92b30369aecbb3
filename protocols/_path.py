"""Parameters shared by the quasi-static path stages (compress, shear)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from granular_cli.quasistatic import MAX_STRAIN_STEP
from granular_cli.stages import StageParams
SUBSTEP_NOTE = (f"; a step above {MAX_STRAIN_STEP:g} is relaxed in equal sub-steps of at most "
                f"{MAX_STRAIN_STEP:g}, only the last one recorded")


# A path longer than this many steps is refused: it would run for days, and its per-step series
# and snapshots would not fit in memory.
MAX_PATH_STEPS = 1_000_000
# Logarithmic strains beyond this change the box by more than e^10 in some direction.
MAX_STRAIN = 10.0


def check_path(target: float, step: float, target_name: str, step_name: str):
    """The path's target and step are in range: ValueError naming the key otherwise."""
    if abs(target) > MAX_STRAIN:
        raise ValueError(f"{target_name}: {target:g} is beyond +-{MAX_STRAIN:g} (the box would "
                         f"change by more than e^{MAX_STRAIN:g})")
    steps = abs(target) / step
    if steps > MAX_PATH_STEPS:
        raise ValueError(f"{step_name}: {step:g} makes {steps:.3g} steps to {target_name} = "
                         f"{target:g}, more than {MAX_PATH_STEPS:.0e}")


class PathParams(StageParams):
    ftol: float = Field(1e-6, gt=0, lt=1, description="FIRE tolerance: max residual / mean contact force")
    max_iter: int = Field(200_000, ge=100, description="FIRE iteration bound per step")
    record_fabric: bool = Field(True, description="fabric moduli (method 1) at every step")
    snapshot_every: int = Field(0, ge=0, description="store the state every k steps (for probes)")
    snapshot_at: list[float] = Field(default_factory=list, description="store the states nearest these strains")
    frames_every: int = Field(0, ge=0, description="a trajectory: store the state every k steps "
                              "too and write all stored states (snapshots and the end state) as "
                              "<k>-<stage>.frames.xyz (extended XYZ: ASE, OVITO), .frames.dump "
                              "(LAMMPS dump custom) and .contacts.dump (the contact network, "
                              "OVITO bonds); 0: none")
    frames: list[Literal["xyz", "lammps-dump", "contacts"]] = Field(
        default_factory=lambda: ["xyz", "lammps-dump", "contacts"],
        description="the trajectory files written when frames_every > 0")


def run_to(state, params: PathParams, ctx, end, step: float, coordinate: int, path=None,
           targets=None):
    """Walk from the state's strain to ``end(eps_v0, gamma0)`` in steps of at most ``step``;
    or, given a ``path`` kind (quasistatic.py) and its ``targets``, along those."""
    from granular_cli.conventions import strain_from_box
    from granular_cli.quasistatic import path_targets, run_path
    from granular_cli.simulation import Simulation
    from granular_cli.stages import StageResult

    sim = Simulation(ctx.resume.state if ctx.resume else state, ctx.law, threads=ctx.threads,
                     resort=getattr(ctx, "resort", False))
    if targets is None:
        start = strain_from_box(state.box, state.box_ref)
        targets = path_targets(start, end(*start), step)
    series, snaps = run_path(sim, targets, ctx, ftol=params.ftol, max_iter=params.max_iter,
                             record_fabric=params.record_fabric,
                             snapshot_every=params.snapshot_every,
                             snapshot_at=params.snapshot_at, snapshot_coordinate=coordinate,
                             max_step=MAX_STRAIN_STEP, frames_every=params.frames_every,
                             path=path)
    analysis = {}
    if params.frames_every > 0 and params.frames:
        written = write_frames(ctx, params, snaps, sim.state, len(targets))
        analysis["frames"] = {"files": written, "count": len(snaps) + 1}
    return StageResult(sim.state, series, analysis, snaps)


SUFFIX = {"xyz": "frames.xyz", "lammps-dump": "frames.dump", "contacts": "contacts.dump"}


def write_frames(ctx, params: PathParams, snaps: dict, end, steps: int) -> list[str]:
    """The stored states of the path (snapshots by step, then the end state if it is not the
    last snapshot) as trajectory files in the run folder; returns their names."""
    import numpy as np

    from granular_cli.interop import write_xyz
    from granular_cli.interop.lammps import write_contacts_dump, write_lammps_dump

    # in the user's order: the writers' ids are the slots
    frames = [(int(key), snaps[key].in_user_order()) for key in sorted(snaps)]
    end = end.in_user_order()
    if not frames or not np.array_equal(frames[-1][1].positions, end.positions):
        frames.append((steps, end))
    stem = f"{ctx.index}-{ctx.stage_name}"
    written = []
    for fmt in params.frames:
        path = ctx.output_dir / f"{stem}.{SUFFIX[fmt]}"
        if fmt == "xyz":  # the strain (gamma_xy of a tilted cell too) is xyz_text's
            comments = [{"stage": ctx.stage_name, "step": k} for k, _ in frames]
            write_xyz(path, [s for _, s in frames], comments)
        else:
            writer = write_lammps_dump if fmt == "lammps-dump" else write_contacts_dump
            writer(path, frames, ctx.law)
        written.append(path.name)
    return written
