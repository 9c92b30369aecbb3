"""The quasi-static strain path shared by the compress and shear stages.

Step ``k`` (1-based) maps the box affinely to the k-th target strain, relaxes with FIRE, and
records the observables. Targets are computed from ``k`` (never accumulated), and every step
starts FIRE from rest, so resuming from the state saved after step ``k`` reproduces an
uninterrupted run bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from .moduli.fabric import MOMENT_NAMES, fabric_moduli
from .simulation import RelaxResult, Simulation, SimulationError

RELAX_CODES = {"converged": 0, "max_iter": 1, "stalled": 2, "nonfinite": 3}


class Series:
    """Per-step records as lists of scalars (or 2x2 tensors), turned into arrays on demand."""

    def __init__(self, existing: dict[str, np.ndarray] | None = None):
        self.data: dict[str, list] = {k: list(v) for k, v in (existing or {}).items()}

    def append(self, record: dict):
        for key, value in record.items():
            self.data.setdefault(key, []).append(value)

    def __len__(self):
        return len(next(iter(self.data.values()), []))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.data.items()}


def observe(sim: Simulation, relax: RelaxResult | None, fabric: bool = True) -> dict:
    """One record: strain, stress, P, tau, z, phi, energies, residuals, relaxation, fabric."""
    c = sim.contacts()
    o = sim.observables(c)
    rec = {
        "eps_v": o["eps_v"], "gamma": o["gamma"], "sigma": o["sigma"], "P": o["P"],
        "tau": o["tau"], "z": o["z"], "z_nonrattler": o["z_nonrattler"], "phi": o["phi"],
        "contacts": o["contacts"], "rattlers": o["rattlers"],
        "elastic_energy": o["elastic_energy"], "max_force": o["max_force"],
        "max_torque": o["max_torque"], "mean_fn": o["mean_fn"],
        "sliding_fraction": float(np.mean(c.sliding)) if c.count else 0.0,
        "relax_iterations": relax.iterations if relax else 0,
        "relax_status": RELAX_CODES[relax.status] if relax else 0,
    }
    if fabric:
        fm = fabric_moduli(sim, c)
        for key in ("E", "G", "A", "A_prime"):
            rec[f"fabric_{key}"] = fm[key]
        for key in MOMENT_NAMES:
            rec[f"moment_{key}"] = fm[key]
    return rec


def path_targets(start: tuple[float, float], end: tuple[float, float], step: float) -> np.ndarray:
    """Targets ``[K, 2]`` of (eps_v, gamma) from start (excluded) to end (included), K steps of
    at most ``step`` in the changing coordinate."""
    span = max(abs(end[0] - start[0]), abs(end[1] - start[1]))
    k_steps = max(1, math.ceil(span / step - 1e-9)) if span > 0 else 0
    frac = np.arange(1, k_steps + 1) / max(k_steps, 1)
    return np.stack([start[0] + (end[0] - start[0]) * frac,
                     start[1] + (end[1] - start[1]) * frac], axis=1)


def run_path(sim: Simulation, targets: np.ndarray, ctx, *, ftol: float, max_iter: int,
             record_fabric: bool, snapshot_every: int, snapshot_at: list[float],
             snapshot_coordinate: int):
    """Walk the targets; returns (series, snapshots). Resumes from ``ctx.resume`` if set."""
    from .stages import StageResult  # late import: stages imports state only

    snapshots: dict = {}
    start = 0
    if ctx.resume is not None:
        series = Series(ctx.resume.series)
        start = int(ctx.resume.progress["step"])
        from .pipeline import snapshot_from_dict

        for key, snap in ctx.resume.analysis.get("snapshots", {}).items():
            snapshots[key] = snapshot_from_dict(snap)
    else:
        series = Series()
        series.append(observe(sim, None, record_fabric))
    wanted = _snapshot_steps(targets, snapshot_every, snapshot_at, snapshot_coordinate)
    total = len(targets)
    for k in range(start, total):
        sim.set_strain(float(targets[k, 0]), float(targets[k, 1]))
        res = sim.relax(ftol=ftol, max_iter=max_iter)
        if res.status == "nonfinite":
            raise SimulationError(f"relaxation blew up at step {k + 1} of {total} "
                                  f"(eps_v = {targets[k, 0]:.6g}, gamma = {targets[k, 1]:.6g})")
        rec = observe(sim, res, record_fabric)
        series.append(rec)
        if k + 1 in wanted:
            sim.sync_history()
            snapshots[f"{k + 1:06d}"] = sim.state.copy()
        ctx.report(k + 1, total, eps_v=rec["eps_v"], gamma=rec["gamma"], P=rec["P"],
                   max_force=rec["max_force"])

        def make_result():
            sim.sync_history()
            return StageResult(sim.state, series.arrays(), {}, snapshots)

        ctx.maybe_checkpoint(k + 1, make_result, {"step": k + 1})
    sim.sync_history()
    return series.arrays(), snapshots


def _snapshot_steps(targets, every: int, at: list[float], coord: int) -> set[int]:
    steps = set()
    total = len(targets)
    if every > 0:
        steps.update(range(every, total + 1, every))
    for value in at:
        k = int(np.argmin(np.abs(targets[:, coord] - value)))
        steps.add(k + 1)
    if total and (every > 0 or at):
        steps.add(total)
    return steps
