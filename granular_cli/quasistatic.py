"""The quasi-static strain path shared by the compress and shear stages.

Step ``k`` (1-based) maps the box affinely to the k-th target strain, relaxes with FIRE, and
records the observables. Targets are computed from ``k`` (never accumulated), and every step
starts FIRE from rest, so resuming from the state saved after step ``k`` reproduces an
uninterrupted run bit for bit.

A step longer than ``max_step`` in eps_v or gamma (``MAX_STRAIN_STEP`` for the path stages) is
walked in the fewest equal sub-steps of at most ``max_step``, each mapped and relaxed in turn;
only the state after the last sub-step is recorded. One affine jump of, say, 0.3 would put
overlaps of ~15% of a radius on every contact at once, from which FIRE finds some other
minimum; sub-steps keep the path quasi-static. Sub-step targets are computed from the two
recorded targets around them, so resuming stays exact.

A relaxation that blows up, or a record with a non-finite value, stops the path with a
SimulationError that names the step (and sub-step) and the cause; nothing of it is saved.

What a point of the path is, and how the state is taken there, is the path's kind:

* ``BoxPath`` (compress, biaxial shear): points (eps_v, gamma), ``Simulation.set_strain``.
* ``CellPath`` (simple shear, shear at constant pressure): points (eps_v, gamma, gamma_xy)
  (conventions.py), ``set_strain`` with all three; coordinates marked ``free`` are taken from
  the current state instead (the relaxation moves them), and a ``CellControl`` makes FIRE hold
  the stress along the free cell strains (``Simulation.relax(cell=...)``).
* ``GradientPath`` (general affine steps): a constant displacement gradient ``G`` per unit of
  the path's coordinate, each step (and sub-step) the map ``I + G dt`` of the current cell,
  optionally with a ``CellControl``.

Every kind records the strain tensor (conventions.strain_of_cell) with the other observables,
and a controlled path the stress residual of each relaxation.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .conventions import MODULI
from .errors import SimulationError
from .stages import StageResult
from .timestep import design_factor, reference_stiffness

if TYPE_CHECKING:  # the engine is imported by the functions that run it: the stages' parameter
    from .simulation import RelaxResult, Simulation  # models import this module for its constants

# A strain step longer than this (in eps_v or gamma) is relaxed in equal sub-steps of at most
# this length, and only the last one is recorded: a single affine jump of 0.01 leaves overlaps of
# ~0.5% of a radius for FIRE to relax, which keeps the path quasi-static.
MAX_STRAIN_STEP = 0.01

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


# the strain measures recorded at every step besides eps_v and gamma (conventions.py)
STRAIN_KEYS = ("gamma_xy", "eps_xx", "eps_yy", "eps_xy", "tilt")


def observe(sim: Simulation, relax: RelaxResult | None, fabric: bool = True,
            controlled: bool = False) -> dict:
    """One record: strain (eps_v, gamma and ``STRAIN_KEYS``), stress, P, tau, z, phi and
    phi_paper, energies, residuals, relaxation (with ``stress_residual`` on a ``controlled``
    path), and method 1 in both forms (``fabric_*``: the paper's l = mean diameter;
    ``fabric_exact_*``: l = |l|) with the contact moments."""
    c = sim.contacts()
    o = sim.observables(c)
    rec = {
        "eps_v": o["eps_v"], "gamma": o["gamma"], **{k: o[k] for k in STRAIN_KEYS},
        "sigma": o["sigma"], "P": o["P"],
        "tau": o["tau"], "z": o["z"], "z_nonrattler": o["z_nonrattler"], "phi": o["phi"],
        "contacts": o["contacts"], "rattlers": o["rattlers"],
        "elastic_energy": o["elastic_energy"], "max_force": o["max_force"],
        "max_torque": o["max_torque"], "mean_fn": o["mean_fn"],
        "sliding_fraction": float(np.mean(c.sliding)) if c.count else 0.0,
        "relax_iterations": relax.iterations if relax else 0,
        "relax_status": RELAX_CODES[relax.status] if relax else 0,
    }
    if controlled:
        rec["stress_residual"] = relax.stress_residual if relax else 0.0
    if fabric:
        from .moduli.fabric import MOMENT_NAMES, fabric_moduli

        fm = fabric_moduli(sim, c, form="paper")
        exact = fabric_moduli(sim, c, form="exact")
        for key in MODULI:
            rec[f"fabric_{key}"] = fm[key]
            rec[f"fabric_exact_{key}"] = exact[key]
        rec["phi_paper"] = fm["phi_paper"]
        for key in (*MOMENT_NAMES, "cos4"):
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


def sub_targets(previous: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """The sub-step targets ``[m, 2]`` from ``previous`` (excluded) to ``target`` (included, as
    given): the fewest equal steps of at most ``max_step`` in each coordinate."""
    span = float(np.max(np.abs(target - previous)))
    m = max(1, math.ceil(span / max_step - 1e-9)) if math.isfinite(max_step) else 1
    frac = np.arange(1, m) / m
    inner = previous[None, :] + (target - previous)[None, :] * frac[:, None]
    return np.concatenate([inner, target[None, :]])


class BoxPath:
    """Points (eps_v, gamma) of the rectangular box: ``set_strain``, then FIRE."""

    controlled = False

    def origin(self, sim: Simulation) -> np.ndarray:
        return np.array(sim.strain)

    def apply(self, sim: Simulation, point: np.ndarray, previous: np.ndarray):
        sim.set_strain(float(point[0]), float(point[1]))

    def relax(self, sim: Simulation, ftol: float, max_iter: int) -> RelaxResult:
        return sim.relax(ftol=ftol, max_iter=max_iter)


class CellPath(BoxPath):
    """Points (eps_v, gamma, gamma_xy); the ``free`` coordinates (indices) come from the state,
    and ``control`` (a simulation.CellControl) holds the stress along the free cell strains."""

    def __init__(self, free: tuple[int, ...] = (), control=None):
        self.free = tuple(free)
        self.control = control
        self.controlled = control is not None

    def origin(self, sim: Simulation) -> np.ndarray:
        return np.array([*sim.strain, sim.gamma_xy])

    def apply(self, sim: Simulation, point: np.ndarray, previous: np.ndarray):
        target = np.array(point, dtype=float)
        if self.free:
            target[list(self.free)] = self.origin(sim)[list(self.free)]
        sim.set_strain(float(target[0]), float(target[1]), float(target[2]))

    def relax(self, sim: Simulation, ftol: float, max_iter: int) -> RelaxResult:
        return sim.relax(ftol=ftol, max_iter=max_iter, cell=self.control)


class GradientPath(CellPath):
    """A displacement gradient ``G`` (``[[gxx, gxy], [0, gyy]]``) per unit of the path's one
    coordinate ``t`` (points ``[K, 1]`` from ``t = 0``): the state goes from one point to the
    next by the map ``I + G (t - t_previous)`` of its current cell."""

    def __init__(self, gradient, control=None):
        super().__init__((), control)
        self.gradient = np.asarray(gradient, dtype=float)

    def origin(self, sim: Simulation) -> np.ndarray:
        return np.zeros(1)

    def apply(self, sim: Simulation, point: np.ndarray, previous: np.ndarray):
        sim.apply_gradient(self.gradient * float(point[0] - previous[0]))


def _strain_text(sim: Simulation) -> str:
    o = sim.strain
    text = f"eps_v = {o[0]:.6g}, gamma = {o[1]:.6g}"
    return text + (f", gamma_xy = {sim.gamma_xy:.6g}" if sim.state.tilted else "")


def _relaxed(sim: Simulation, path, point: np.ndarray, previous: np.ndarray, ftol: float,
             max_iter: int, where: str, step: int) -> RelaxResult:
    path.apply(sim, point, previous)
    res = path.relax(sim, ftol, max_iter)
    if res.status == "nonfinite":
        raise SimulationError(f"relaxation blew up at {where} ({_strain_text(sim)}): non-finite "
                              f"forces or positions in FIRE after {res.iterations} iterations",
                              cause="non-finite", step=step)
    return res


def _check_finite(rec: dict, where: str, step: int):
    for key, value in rec.items():
        if not np.all(np.isfinite(value)):
            raise SimulationError(f"non-finite {key} at {where}: the relaxed state is not "
                                  f"usable (nothing of this step is saved)", cause="non-finite",
                                  step=step)


def run_path(sim: Simulation, targets: np.ndarray, ctx, *, ftol: float, max_iter: int,
             record_fabric: bool, snapshot_every: int, snapshot_at: list[float],
             snapshot_coordinate: int, max_step: float = math.inf, frames_every: int = 0,
             path=None):
    """Walk the targets; returns (series, snapshots). Resumes from ``ctx.resume`` if set.

    ``path`` is the kind of the points (module docstring; default ``BoxPath``). A step longer
    than ``max_step`` is relaxed in equal sub-steps (``sub_targets``), only the last one
    recorded.
    """
    path = BoxPath() if path is None else path
    from .checkpoint import snapshot_from_dict

    snapshots: dict = {}
    start = 0
    if ctx.resume is not None:
        series = Series(ctx.resume.series)
        start = int(ctx.resume.progress["step"])
        for key, snap in ctx.resume.analysis.get("snapshots", {}).items():
            snapshots[key] = snapshot_from_dict(snap)
    else:
        series = Series()
        series.append(observe(sim, None, record_fabric, path.controlled))
    origin = path.origin(sim)  # the start of step 1
    wanted = _snapshot_steps(targets, snapshot_every, snapshot_at, snapshot_coordinate)
    if frames_every > 0:  # a trajectory: frames every k steps, the last one included
        wanted |= _snapshot_steps(targets, frames_every, [], snapshot_coordinate)
    total = len(targets)
    # P below this counts as unjammed: 1e-9 of the stiffest contact's normal stiffness (kn for
    # Hooke; timestep.reference_stiffness), below FIRE's floor of ~1e-8 of it
    unjammed = 1e-9 * reference_stiffness(sim.law, design_factor(sim.state, sim.law))
    for k in range(start, total):
        previous = origin if k == 0 else targets[k - 1]
        points = sub_targets(previous, targets[k], max_step)
        for j, point in enumerate(points):
            where = f"step {k + 1} of {total}" + (f", sub-step {j + 1} of {len(points)}"
                                                  if len(points) > 1 else "")
            res = _relaxed(sim, path, point, points[j - 1] if j else previous, ftol, max_iter,
                           where, k + 1)
        rec = observe(sim, res, record_fabric, path.controlled)
        _check_finite(rec, f"step {k + 1} of {total}", k + 1)
        series.append(rec)
        if k + 1 in wanted:
            sim.sync_history()
            snapshots[f"{k + 1:06d}"] = sim.state.copy()
        if rec["P"] < unjammed < series.data["P"][-2]:  # tell the user: P(eps) jumps
            ctx.message(f"the packing unjammed at step {k + 1} (eps_v = {rec['eps_v']:.5g}, "
                        f"gamma = {rec['gamma']:.5g}): P ~ 0 after relaxation")
        info = {"gamma_xy": rec["gamma_xy"]} if sim.state.tilted else {}
        ctx.report(k + 1, total, eps_v=rec["eps_v"], gamma=rec["gamma"], **info, P=rec["P"],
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
