"""Jammed reference packings of rigid disks by contact dynamics at constant pressure.

The paper's reference packing comes from contact dynamics (CD) at constant external pressure
in a fully periodic box (Shaebani, Unger & Kertesz, Int. J. Mod. Phys. C 20, 847 (2009)): rigid
disks, no gravity, the two box lengths driven by the difference between the internal stress
and the pressure, so that a dilute configuration compacts homogeneously until it jams. The
result has touching contacts and no overlaps (the Q0(xi > 0) = 0 the theory assumes), and is the
reference state of the soft-particle stages.

API::

    params = CDParams(mu=1.0)                       # pressure 1, dt 0.02 t0, ...
    start = dilute_start(radii, phi=0.4, seed=1)    # random, no overlaps
    result = jam_contact_dynamics(start, params, progress=print)
    result.status        # "jammed" | "max_steps" | "stopped"
    result.state         # the jammed State: box_ref = box, at rest, its force-bearing contacts
    result.fn, result.ft, result.contact_pairs, result.contact_shifts, result.rattler
    result.diagnostics   # phi_J, z, z_nonrattler, rattlers, abs_cos2, psi6, ...
    again = jam_contact_dynamics(start, params, resume=result.loop_state)   # continue

Physics and numerics:

* Units. Lengths are those of the radii, masses those of the State (area density 1 by default),
  pressure ``p`` in force per length. Rigid disks have no stiffness, so ``p`` only sets the time
  scale ``t0 = sqrt(m_mean / p)`` (a disk of mean mass under the force ``p d`` moves a diameter
  in about ``t0``) and the force scale ``p d`` (``d`` the mean diameter): any ``p`` gives the same
  packing, with forces proportional to ``p``. The default ``p = 1``.
* Velocities. Each disk's velocity is the affine flow of the box plus its own velocity ``u``;
  positions map with the box, ``x <- (L_new / L_old) x + dt u``. The relative velocity of a contact
  (``j`` against ``i``) is ``u_j - u_i + e . l - (a_i w_i + a_j w_j) t`` with the box strain rate
  ``e_k = (dL_k/dt) / L_k`` acting on the branch vector ``l``. The fictitious forces of the scaled
  coordinates are left out: they vanish as the packing comes to rest, and without them the
  enthalpy (kinetic + box kinetic + p V) can only decrease.
* Box. Each length has the "mass" ``W = box_mass * m_mean``:
  ``W d^2 L_x/dt^2 = (P_xx - p_x) L_y`` and ``W d^2 L_y/dt^2 = (P_yy - p_y) L_x``, with the internal
  stress ``P_kk = -sigma_kk = -(1/V) sum_c f_k l_k`` of the contact forces only (no kinetic
  term, as in granmod's stress convention). For a square box this is ``W d^2 eps/dt^2 = P - p``:
  ``box_mass`` sets the time of the collapse in units of ``t0``. Isotropic: ``p_x = p_y = p``.
* Time stepping: Moreau-Jean with theta = 1, implicit in the impulses: the velocities at the
  end of the step are ``v+ = v + M^-1 H r`` (box included) with impulses ``r`` that satisfy, at
  every listed pair, Signorini on the predicted gap ``g + dt v_n+ >= 0`` (so approaching pairs
  within the list's reach are stopped before they overlap; because the distance is convex in
  the displacement, the true gap after the step is at least the predicted one) and Coulomb's
  cone. Restitution is zero.
* Local problem: for the 2x2 Delassus operator ``W = H^T M^-1 H`` of one contact (disks and box)
  and its free relative velocity ``b`` (from all other impulses): zero impulse if
  ``b_n + g/dt >= 0``; else the sticking solution ``W r = -(b_n + g/dt, b_t)`` if inside the cone;
  else sliding, ``r_t = +-mu r_n``, on the side the sticking impulse left, with ``r_n`` from the
  normal equation. ``mu = 0``: normal impulses only, no rotations.
* Gauss-Seidel: sweeps over the list entries in list order, alternating direction (so runs are
  bitwise reproducible), warm-started with the last step's impulses, the box updated after
  every contact. A step has converged when a whole sweep changes no impulse by more than
  ``gs_tol * dt * p * d`` (``gs_tol`` of the typical contact force times dt); after
  ``gs_max_iter`` sweeps the step is taken anyway and counted as unconverged.
* The disks are relabelled internally in cell order (rows of cells, every other one reversed),
  so that a sweep runs through space; results are in the caller's labels.
* Jamming is decided every ``check_every`` steps on the last step: its Gauss-Seidel converged;
  the internal stress equals the pressure, ``|P_kk / p_k - 1| <= stress_tol`` on both axes; the
  contact forces balance every disk, ``|F_i|, |T_i| / a_i <= force_tol <f_n>`` (all pairs with a
  positive force: a rattler of the rule below may carry force, as a disk between two collinear
  contacts of a frictionless chain does); the non-rattlers (rattlers: fewer than 3 force-bearing
  contacts, ``f_n > force_tol <f_n>``, without friction, 2 with, iteratively) and the box are at rest,
  ``|u_i|, |a_i w_i|, |e_k| d <= velocity_tol * d / t0``; no listed pair overlaps by more than
  ``overlap_tol * d``. ``max_steps`` bounds the run.

Resume: ``result.loop_state`` (also passed to ``checkpoint``) is a flat dict of numpy arrays and
scalars: step count and counters, box lengths and rates, positions and velocities (caller's
labels), the internal labelling, the neighbour list's build reference and the warm-start
impulses of its entries. ``jam_contact_dynamics(start, params, resume=loop_state)`` continues
bitwise as if never stopped (the list is rebuilt from its stored reference, which gives the
same list).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .contact_dynamics_run import PHASE_COMPACT, PHASE_POLISH, QUENCH_MODES, _Run
from .engine import contact_dynamics as cdk
from .state import State

STATUS_JAMMED, STATUS_MAX_STEPS, STATUS_STOPPED = "jammed", "max_steps", "stopped"
SERIES = ("step", "phi", "pressure_residual", "sweeps", "phase")  # recorded at every jam check


@dataclass(frozen=True)
class CDParams:
    """Contact dynamics parameters (dimensionless unless stated; see the module docstring).

    ``pressure`` is a number (isotropic) or ``(p_x, p_y)``; ``dt = dt_factor * t0`` with
    ``t0 = sqrt(m_mean / p_mean)``; ``box_mass`` is W in units of the mean disk mass; ``skin``
    (units of the mean radius) is the neighbour list's reach beyond contact, ``margin`` the
    factor on the step's approach bound in the list's validity and the candidates' gap cut.
    ``gs_tol``/``gs_max_iter`` bound the Gauss-Seidel sweeps of a compaction step,
    ``polish_gs_tol``/``polish_gs_max_iter`` those of the polish. ``beta`` scales the removal of
    an overlap in one step (1: the gap at the end of the step is >= 0). ``quench``: "power"
    drops all velocities after a step of negative power, "always" starts every step from rest,
    "none" keeps them (plain inertial CD).
    """

    mu: float = 0.0
    pressure: float | tuple[float, float] = 1.0
    dt_factor: float = 0.05
    box_mass: float = 1.0
    gs_tol: float = 1e-4
    gs_max_iter: int = 200
    polish: bool = True
    polish_gs_tol: float = 1e-7
    polish_gs_max_iter: int = 200
    stall_checks: int = 20
    stall_tol: float = 1e-5
    force_tol: float = 1e-3
    stress_tol: float = 1e-4
    velocity_tol: float = 1e-4
    overlap_tol: float = 1e-6
    check_every: int = 10
    max_steps: int = 100_000
    skin: float = 0.25
    margin: float = 2.0
    beta: float = 1.0
    quench: str = "power"
    alternate: bool = True

    def __post_init__(self):
        p = self.pressures
        if not (len(p) == 2 and all(math.isfinite(v) and v >= 0 for v in p) and max(p) > 0):
            raise ValueError(f"CD: pressure must be >= 0 and finite, not both 0, got {self.pressure}")
        for name in ("dt_factor", "box_mass", "gs_tol", "polish_gs_tol", "stall_tol",
                     "force_tol", "stress_tol", "velocity_tol", "overlap_tol", "skin", "margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"CD: {name} must be > 0 and finite, got {v}")
        if not (math.isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"CD: mu must be >= 0 and finite, got {self.mu}")
        if not (0 <= self.beta <= 1):
            raise ValueError(f"CD: beta must be in [0, 1], got {self.beta}")
        if self.quench not in QUENCH_MODES:
            raise ValueError(f"CD: quench must be one of {sorted(QUENCH_MODES)}, got {self.quench!r}")
        for name in ("gs_max_iter", "polish_gs_max_iter", "stall_checks", "check_every",
                     "max_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"CD: {name} must be >= 1, got {getattr(self, name)}")

    @property
    def pressures(self) -> tuple[float, float]:
        p = self.pressure
        if isinstance(p, (int, float)):
            return float(p), float(p)
        return tuple(float(v) for v in p)

    @property
    def frictional(self) -> bool:
        return self.mu > 0


@dataclass
class CDResult:
    """Outcome of ``jam_contact_dynamics``.

    ``state``: the final packing (box_ref = box, velocities zero, its force-bearing contacts as
    ``contact_pairs``/``contact_shifts`` with zero tangential springs). ``contact_pairs [c, 2]``
    (``i < j`` or a disk and its own image), ``contact_shifts [c, 2]``, ``branch [c, 2]``,
    ``gap [c]``, ``fn [c]``, ``ft [c]``: every pair with a positive normal force in the last
    step, in granmod's convention (force on ``i`` is ``-fn n + ft t``). ``bearing [c]``: above
    the force tolerance. ``rattler [n]``. ``series``: the jam checks (step, phi, pressure
    residual, sweeps). ``loop_state``: pass back as ``resume`` to continue.
    """

    status: str
    state: State
    contact_pairs: np.ndarray
    contact_shifts: np.ndarray
    branch: np.ndarray
    gap: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    bearing: np.ndarray
    rattler: np.ndarray
    diagnostics: dict
    series: dict
    loop_state: dict = field(repr=False)

    @property
    def jammed(self) -> bool:
        return self.status == STATUS_JAMMED

    def contacts(self):
        """The force-bearing contacts as a ``simulation.Contacts`` (for fabric and rattlers)."""
        from .simulation import Contacts

        b = self.bearing
        return Contacts(self.contact_pairs[b, 0], self.contact_pairs[b, 1],
                        self.contact_shifts[b], self.branch[b], -self.gap[b], self.fn[b],
                        self.ft[b], np.zeros(int(b.sum()), bool))


# -- the dilute start -------------------------------------------------------------------------

def dilute_start(radii, phi: float = 0.4, seed: int = 0, aspect: float = 1.0,
                 density: float = 1.0, max_candidates: int | None = None) -> State:
    """Disks of the given radii at random positions without overlaps (random sequential
    addition, periodic box of area ``pi sum a^2 / phi`` and aspect ``Lx/Ly``), at rest.

    Disks are placed in their given order, each at the first of the seeded uniform candidate
    positions that overlaps no disk placed before it. ``phi`` must be below the random
    sequential addition limit (0.547 for equal disks); 0.3-0.5 is quick.
    """
    radii = np.ascontiguousarray(radii, dtype=float)
    n = len(radii)
    if not (0 < phi < 0.54):
        raise ValueError(f"dilute_start: phi must be in (0, 0.54), got {phi}")
    area = math.pi * float(np.sum(radii**2)) / phi
    lx = math.sqrt(area * aspect)
    box = np.array([lx, area / lx])
    rng = np.random.default_rng(seed)
    cell = 2.0 * float(radii.max())
    ncx, ncy = max(int(box[0] // cell), 1), max(int(box[1] // cell), 1)
    head = np.full(ncx * ncy, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    x = np.zeros((n, 2))
    placed, used = 0, 0
    limit = max_candidates if max_candidates is not None else 1000 * n + 10_000
    while placed < n:
        if used >= limit:
            raise ValueError(f"dilute_start: placed {placed} of {n} disks in {used} candidates; "
                             f"phi = {phi} too dense?")
        batch = rng.uniform(0.0, 1.0, (max(4 * (n - placed), 64), 2)) * box
        placed, k = cdk._rsa_place(batch, radii, box, x, placed, ncx, ncy, head, nxt)
        used += k
    return State.from_radii(x, radii, box, density=density)


def jam_contact_dynamics(state: State, params: CDParams, *, resume: dict | None = None,
                         progress: Callable[[dict], None] | None = None,
                         progress_every: int = 1000,
                         checkpoint: Callable[[dict], None] | None = None,
                         checkpoint_every: int | None = None,
                         stop_after: int | None = None, analyse: bool = True) -> CDResult:
    """Compact ``state`` (positions, radii, masses, inertia, box; velocities are the start's)
    under the pressure of ``params`` until it jams; see the module docstring.

    ``progress(info)`` is called every ``progress_every`` steps with ``step``, ``phi``,
    ``pressure_residual`` (``max_k |P_kk - p_k| / p``), ``sweeps`` (Gauss-Seidel sweeps of the last
    step), ``mean_sweeps`` (since the last call), ``converged``. ``checkpoint(loop_state)`` is
    called every ``checkpoint_every`` steps (default: ``progress_every``). ``stop_after`` ends this
    call after that many steps (status "stopped"; resume from ``loop_state``). ``analyse``
    computes the diagnostics of the final state (a few list builds and numpy passes).
    """
    t_start = time.perf_counter()
    run = _Run(state, params, resume)
    if checkpoint_every is None:
        checkpoint_every = progress_every
    if progress_every < 1 or checkpoint_every < 1:
        raise ValueError("progress_every and checkpoint_every must be >= 1")
    start_step = run.step
    stop_at = start_step + stop_after if stop_after is not None else None
    # the jam checks so far: carried in the loop state, so a resumed run has the whole record
    series = {k: [] if resume is None else list(np.asarray(resume.get(f"series_{k}", [])))
              for k in SERIES}
    last_sweeps, last_step = int(run.counters[cdk.C_SWEEPS]), run.step
    status = None
    while status is None:
        step = run.step
        targets = [params.max_steps, (step // params.check_every + 1) * params.check_every]
        if progress is not None:
            targets.append((step // progress_every + 1) * progress_every)
        if checkpoint is not None:
            targets.append((step // checkpoint_every + 1) * checkpoint_every)
        if stop_at is not None:
            targets.append(stop_at)
        target = min(targets)
        if target > step:
            run.advance(target - step)
        step = run.step
        if step % params.check_every == 0:
            jammed, info = run.check()
            for key in series:
                series[key].append(info[key])
            if jammed:
                status = STATUS_JAMMED
            elif params.polish and run.phase == PHASE_COMPACT and run.stalled():
                run.start_polish()
        if progress is not None and (step % progress_every == 0 or status is not None):
            sweeps = int(run.counters[cdk.C_SWEEPS])
            progress({"step": step, "phi": run.phi,
                      "pressure_residual": (max(abs(run.out[cdk.O_PX] - run.par[cdk.P_PX]),
                                                abs(run.out[cdk.O_PY] - run.par[cdk.P_PY]))
                                            / run.p),
                      "sweeps": int(run.out[cdk.O_SWEEPS]),
                      "mean_sweeps": (sweeps - last_sweeps) / max(step - last_step, 1),
                      "converged": bool(run.out[cdk.O_CONVERGED]),
                      "phase": "polish" if run.phase == PHASE_POLISH else "compact"})
            last_sweeps, last_step = sweeps, step
        if checkpoint is not None and step % checkpoint_every == 0 and status is None:
            checkpoint(_loop_state(run, series))
        if status is None and step >= params.max_steps:
            status = STATUS_MAX_STEPS
        if status is None and stop_at is not None and step >= stop_at:
            status = STATUS_STOPPED
    return _result(run, state, status, series,
                   time.perf_counter() - t_start, analyse)


def _loop_state(run: _Run, series: dict) -> dict:
    return {**run.loop_state(), **{f"series_{k}": np.asarray(v) for k, v in series.items()}}


def _result(run: _Run, start: State, status: str, series: dict, wall: float,
            analyse: bool) -> CDResult:
    p = run.params
    net = run.analyse_network()
    inv = np.empty(run.n, np.int64)
    inv[run.order] = np.arange(run.n)
    pos = net.fn > 0
    # back to the caller's labels, each pair with i <= j (a swap keeps f_n and f_t)
    i, j = run.order[net.i[pos]], run.order[net.j[pos]]
    shift, branch = net.shift[pos], net.branch[pos]
    swap = (i > j) | ((i == j) & ((shift[:, 0] < 0) | ((shift[:, 0] == 0) & (shift[:, 1] < 0))))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    shift = np.where(swap[:, None], -shift, shift)
    branch = np.where(swap[:, None], -branch, branch)
    srt = np.lexsort((shift[:, 1], shift[:, 0], j, i))
    pairs = np.stack([i, j], axis=1)[srt]
    shift, branch = shift[srt], branch[srt]
    gap, fn, ft, bearing = net.gap[pos][srt], net.fn[pos][srt], net.ft[pos][srt], net.bearing[pos][srt]
    rattler = net.rattler[inv]
    final = start.copy()
    final.positions = np.ascontiguousarray(run.x[inv])
    final.velocities = np.zeros((run.n, 2))
    final.angular_velocities = np.zeros(run.n)
    final.box = run.box[:2].copy()
    final.box_ref = run.box[:2].copy()
    final.contact_pairs = pairs[bearing].copy()
    final.contact_shifts = shift[bearing].copy()
    final.tangential_spring = np.zeros(int(bearing.sum()))
    counters = run.counters
    diag = {
        "status": status, "steps": int(counters[cdk.C_STEPS]),
        "gs_sweeps": int(counters[cdk.C_SWEEPS]),
        "gs_unconverged_steps": int(counters[cdk.C_UNCONVERGED]),
        "list_builds": run.rebuilds, "wall_s": wall, "dt": run.dt, "t0": run.t0,
        "quenches": int(counters[cdk.C_QUENCHES]), "polish_step": run.polish_step,
        "phi_J": final.packing_fraction,
        "pressure_x": float(run.out[cdk.O_PX]), "pressure_y": float(run.out[cdk.O_PY]),
        "force_residual": max(net.residual_force, net.residual_torque) / (net.mean_fn or 1.0),
        "velocity": max(net.speed, net.box_speed) / run.v0,
        "mean_fn": net.mean_fn,
    }
    result = CDResult(status, final, pairs, shift, branch, gap, fn, ft, bearing, rattler, diag,
                      {k: np.asarray(v) for k, v in series.items()}, _loop_state(run, series))
    if analyse:
        diag.update(packing_diagnostics(result, p))
    return result


# -- diagnostics --------------------------------------------------------------------------

def packing_diagnostics(result: CDResult, params: CDParams, gap_max: float = 0.2,
                        law=None) -> dict:
    """The generate stage's numbers for a CD packing: phi_J, z, z without rattlers, rattlers,
    |<cos 2a>|, global and local |psi6| (``structure.bond_order``), the density fluctuations
    (``structure.homogeneity``, keyed ``"4d"``), Q0 and the stress of the soft ``law`` (default Hooke,
    kn = 1) at the reference, which only overlaps within the tolerance can make."""
    from .engine.neighbors import build
    from .moduli.fabric import contact_moments
    from .simulation import Simulation
    from .state import ContactLaw
    from .structure import bond_order, homogeneity
    from .theory import measure_gap_distribution

    law = ContactLaw() if law is None else law
    s = result.state
    n = s.n
    b = result.bearing
    rattler = result.rattler
    keep = b & ~(rattler[result.contact_pairs[:, 0]] | rattler[result.contact_pairs[:, 1]])
    n_nr = int(np.sum(~rattler))
    moments = contact_moments(result.contacts())
    d = 2.0 * float(np.mean(s.radii))
    fn, ft = result.fn[b], result.ft[b]
    # no overlaps anywhere: a fresh list over all pairs
    row_start, nbr, shift = build(s.positions, s.radii, s.box, 0.1 * d)
    ii = np.repeat(np.arange(n), np.diff(row_start))
    jj = nbr.astype(np.int64)
    l = s.positions[jj] + shift * s.box - s.positions[ii]
    gaps = np.sqrt(np.sum(l**2, axis=1)) - s.radii[ii] - s.radii[jj]
    sim = Simulation(s.copy(), law)
    order = bond_order(sim)
    soft = sim.observables()
    q0 = measure_gap_distribution(s, gap_max * d, 200)
    coulomb = float(np.max(np.abs(ft) / (params.mu * fn))) if params.frictional and len(fn) else 0.0
    return {
        "phi_J": s.packing_fraction,
        "z": 2.0 * int(b.sum()) / n,
        "z_nonrattler": 2.0 * int(keep.sum()) / n_nr if n_nr else 0.0,
        "contacts": int(b.sum()), "contacts_nonrattler": int(keep.sum()),
        "rattlers": int(rattler.sum()), "abs_cos2": abs(moments["cos2"]),
        "psi6": order.global_psi6, "psi6_local": order.local_psi6,
        "disordered": int(order.disordered),
        "homogeneity": homogeneity(s),
        "max_overlap": max(0.0, -float(gaps.min())) / d if len(gaps) else 0.0,
        "max_contact_gap": float(np.max(np.abs(result.gap[b]))) / d if b.any() else 0.0,
        "coulomb_ratio_max": coulomb,
        "soft_P_over_kn": float(soft["P"]) / law.kn, "soft_contacts": int(soft["contacts"]),
        "gap_distribution": q0.to_dict(),
    }
