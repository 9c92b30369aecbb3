"""``Simulation``: the public wrapper that checks inputs, owns work arrays and calls the kernels.

Its neighbour list and integrators are here; the affine maps of the cell are in cell_maps.py,
the contacts and observables in readout.py, the parameters and results of FIRE in
relaxation.py. Every public name of those is importable from here too."""

from __future__ import annotations

import math
import os
import time

import numba
import numpy as np

from .cell_maps import CellMaps
from .contacts import Contacts  # noqa: F401 (part of this module's API)
from .engine import _config as cfg
from .engine.arrays import ParticleArrays, VerletArrays
from .engine.forces import _incidence
from .engine.neighbors import NeighborList, _carry_springs
from .errors import SimulationError  # noqa: F401 (defined there so the CLI need not import numba)
from .readout import Readout, rattlers  # noqa: F401 (part of this module's API)
from .relabel import SpatialOrder, resort_enabled
from .relaxation import (CELL_MASS_OF_MEAN, STRESS_FLOOR, CellControl,  # noqa: F401
                         FireParams, RelaxResult, _STATUS)
from .timestep import stability_dt, stability_formula  # noqa: F401 (part of this module's API)
from .timestep import design_factor, reference_stiffness
from . import precompile, threads
from .state import ContactLaw, State

# Below this many particles the parallel kernels cost more than they save.
PARALLEL_MIN_PARTICLES = 2000
# With threads > 1 and at least that many disks, runs time their own steps on the serial and
# the parallel kernels and keep the faster (threads.py); both give bitwise the same trajectory.
KERNEL_MODES = ("auto", "parallel")


def usable_threads(requested: int) -> int:
    """``requested`` threads, at most the cores this process may run on (its CPU affinity) and
    numba's thread pool."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(requested, cores, numba.config.NUMBA_NUM_THREADS))


DT_FRACTION = 0.05  # default MD step in units of sqrt(m_min / kn): 1/28 of the pair bound
# (kn: timestep.reference_stiffness, the stiffest contact's normal stiffness for Hertz-Mindlin)
# ... and never more than this fraction of the stability bound (a stiff kt or strong damping)
DT_OF_BOUND = 0.05
# FIRE's largest step, at most this fraction of the stability bound (its semi-implicit Euler
# step is stable below 2/omega; FIRE grows dt up to dt_max whatever the stiffness)
FIRE_DT_OF_BOUND = 0.45


# Blow-up detection in run_md: neither damping nor friction can raise the total energy (kinetic +
# elastic) of an MD run in a fixed box, and velocity Verlet's energy error is ~(omega dt)^2 of it,
# so a total energy above ENERGY_GROWTH_MAX times the start plus a floor (per particle, in units
# of kn <a>^2: overlaps of ~1e-4 a) means an unstable integration. Checked every
# ENERGY_CHECK_EVERY steps and at the end of a run (about one force evaluation each).
ENERGY_GROWTH_MAX = 10.0
ENERGY_FLOOR = 1e-8
ENERGY_CHECK_EVERY = 1000


def default_dt(state: State, law: ContactLaw, factor: float | None = None) -> float:
    """``DT_FRACTION`` sqrt(m_min / kn), or ``DT_OF_BOUND`` of the stability bound if smaller.

    For a law whose stiffness grows with the overlap (Hertz-Mindlin) kn is the normal tangent
    stiffness of the stiffest contact, at the Hertz factor ``factor`` (timestep.py; default the
    law's design value, ``Simulation`` passes the larger of it and the packing's)."""
    p = design_factor(state, law, factor)
    return min(DT_FRACTION * math.sqrt(float(state.masses.min()) / reference_stiffness(law, p)),
               DT_OF_BOUND * stability_dt(state, law, factor=p))


class Simulation(CellMaps, Readout, SpatialOrder):
    """A packing with its contact law, neighbour list and integrators.

    >>> sim = Simulation(state, ContactLaw(kn=1, kt=0.5, mu=1))
    >>> result = sim.relax(ftol=1e-6)
    >>> sim.observables()["P"]

    With ``resort`` (True, or "auto" from ``relabel.RESORT_MIN_PARTICLES`` disks on) the disks
    are re-sorted along space during ``run_md`` and ``relax`` (relabel.py): the state's arrays
    then hold them in the engine's slots, ``state.ids`` naming the user's disk in each.
    """

    def __init__(self, state: State, law: ContactLaw, skin: float | None = None,
                 threads: int = 1, fire: FireParams | None = None, resort: bool | str = False,
                 kernels: str = "auto"):
        self.state = state
        # re-sort the disks along space during runs (relabel.py): True, False or "auto" (from
        # RESORT_MIN_PARTICLES disks on). Off by default: a caller that keeps disk indices
        # across runs (contact tables, displacement fields) would see them change.
        self.resort = resort_enabled(resort, state.n)
        self.resorts = 0
        self.law = law
        self.fire_params = fire or FireParams()
        self.skin = float(skin) if skin is not None else 0.3 * float(np.mean(state.radii))
        if int(threads) < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.threads_requested = int(threads)
        self.threads = usable_threads(self.threads_requested)
        if kernels not in KERNEL_MODES:
            raise ValueError(f"kernels must be one of {KERNEL_MODES}, got {kernels!r}")
        # "auto": serial or parallel from timing the run's own steps (threads.py); "parallel":
        # the parallel kernels whenever there are threads and disks enough for them
        self.kernels = kernels
        self.thread_choice: dict = {}
        self._note_threads()
        n = state.n
        self.force = np.zeros((n, 2))
        self.torque = np.zeros(n)
        self.disp = np.zeros((n, 2))
        self.dtheta = np.zeros(n)
        self.flags = np.zeros(cfg.FLAGS_SIZE, np.int64)  # FLAG_* of engine/_config.py
        # each thread's fraction of the work in the banded MD, kept between calls (the kernel
        # moves it toward equal times; no result depends on it)
        self.band_share = np.ones(1)
        self.nlist = NeighborList(self.skin)
        self.spring = np.zeros(0)
        self._law_array = law.as_array()
        # the integrators compiled with the law's pair force and flags (laws.PairLaw.kernels)
        self._md_kernel, self._fire_kernel, self._fire_cell_kernel = law.model.kernels(
            law.frictional, law.damped)
        self.force_evaluations = 0
        self._rebuild(from_state=True)

    # -- neighbour list -------------------------------------------------------------------
    @property
    def parallel(self) -> bool:
        return self.threads > 1 and self.state.n >= PARALLEL_MIN_PARTICLES

    def _rebuild(self, from_state: bool = False):
        s = self.state
        if not self.law.frictional:  # frictionless: no tangential history at all
            self.nlist.rebuild(s.positions, s.radii, s.box, tilt=s.tilt)
            self.spring = np.zeros(0)
        elif from_state:
            self.nlist.rebuild(s.positions, s.radii, s.box, tilt=s.tilt)
            self.spring = self._springs_from_history()
        else:
            self.spring = self.nlist.rebuild(s.positions, s.radii, s.box, self.spring, s.tilt)
        if self.parallel:
            self._inc_start, self._inc_entries = _incidence(self.nlist.row_start, self.nlist.nbr, s.n)
            self._pair_f = np.zeros((len(self.nlist.nbr), 3))
        else:
            # None: the kernels then never compile their parallel branch (halves a cold compile)
            self._inc_start = self._inc_entries = self._pair_f = None

    def _springs_from_history(self) -> np.ndarray:
        """Map the state's contact history onto the list entries."""
        s = self.state
        m = len(self.nlist.nbr)
        if not self.law.frictional or len(s.contact_pairs) == 0:
            return np.zeros(m)
        pairs, shifts = s.contact_pairs, s.contact_shifts
        order = np.lexsort((shifts[:, 1], shifts[:, 0], pairs[:, 1], pairs[:, 0]))
        pairs, shifts, values = pairs[order], shifts[order], s.tangential_spring[order]
        start = np.zeros(s.n + 1, np.int64)
        np.add.at(start, pairs[:, 0] + 1, 1)
        start = np.cumsum(start)
        return _carry_springs(start, pairs[:, 1].astype(np.uint32), shifts.astype(np.int32),
                              values, self.nlist.row_start, self.nlist.nbr, self.nlist.shift)

    def _ensure_list(self):
        s = self.state
        if self.nlist.stale(s.positions, s.box, s.tilt):
            self._rebuild()

    def _kernel_args(self, parallel: bool | None = None):
        """The arguments the integrator kernels share (engine/arrays.py documents them);
        ``parallel`` False gives the serial kernels' (default: parallel when possible), with the
        kernels' ``parallel`` then 0, else the number of threads."""
        s, nl = self.state, self.nlist
        if parallel is None:
            parallel = self.parallel
        particles = ParticleArrays(s.positions, s.velocities, s.angular_velocities, self.force,
                                   self.torque, s.masses, s.inertia, s.radii, self.disp,
                                   self.dtheta)
        vlist = VerletArrays(nl.row_start, nl.nbr, nl.shift, self.spring, nl.x0, nl.box0,
                             nl.reach, nl.skin)
        if parallel and self.parallel:
            threads = min(self.threads, numba.config.NUMBA_NUM_THREADS)
            work = (threads, self._inc_start, self._inc_entries, self._pair_f)
        else:
            work = (0, None, None, None)
        return (particles, vlist, self._cell_array(), self._law_array, self.law.frictional,
                self.law.damped) + work + (self.flags,)

    def _band_share(self, threads: int) -> np.ndarray:
        """``band_share`` for this many threads (even when their number changed)."""
        if self.band_share.shape[0] != max(threads, 1):
            self.band_share = np.full(max(threads, 1), 1.0 / max(threads, 1))
        return self.band_share

    def _cell_array(self) -> np.ndarray:
        """The cell ``(Lx, Ly, xy)`` the kernels take (a new array)."""
        s = self.state
        return np.array([s.box[0], s.box[1], s.tilt])

    def _threads(self):
        # Start numba's threading layer before any kernel runs: a cached _md_run/_fire_run that
        # was compiled against cache-loaded callees does not start it on load (numba #8578) and
        # segfaults without it. numba starts it on load of a sound cache entry anyway.
        numba.get_num_threads()
        if self.parallel:
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))

    # -- serial or parallel -----------------------------------------------------------------
    def _kernel_times(self, kind: str) -> threads.KernelTimes | None:
        """The timings that choose the kernels of ``kind`` ("md", "fire"); None when there is
        nothing to choose (one thread, few disks, or ``kernels="parallel"``)."""
        if not self.parallel or self.kernels == "parallel":
            return None
        return threads.kernel_times(kind, self.state.n, self.threads)

    def _plan(self, times: threads.KernelTimes | None, remaining: int) -> tuple[bool, int, bool]:
        """(parallel?, most steps before the kernel returns, timed?)."""
        if times is None:
            return self.parallel, remaining, False
        kernel, cap, timed = threads.plan(times, remaining)
        return kernel == "parallel", max(cap, 1), timed

    @staticmethod
    def _record(times: threads.KernelTimes | None, parallel: bool, seconds: float, steps: int,
                timed: bool):
        if times is not None:
            times.record("parallel" if parallel else "serial", seconds, steps, timed=timed)

    def _note_threads(self, kind: str | None = None, times: threads.KernelTimes | None = None):
        """``thread_choice``: threads asked for and usable, the mode and, per kernel kind, what
        the timings chose (shown by the benchmarks' ``--json``)."""
        tc = self.thread_choice
        tc.update(requested=self.threads_requested, usable=self.threads, kernels=self.kernels)
        if not self.parallel:
            tc["chosen"] = "serial"
        elif times is None:
            tc.setdefault("chosen", "parallel")
            if self.kernels == "parallel":
                tc["chosen"] = "parallel"
        else:
            summary = times.summary()
            tc[kind] = summary
            tc["chosen"] = summary["chosen"]

    # -- dynamics -------------------------------------------------------------------------
    def stiffest_factor(self) -> float | None:
        """The Hertz factor ``p = sqrt(R_eff d)`` the time step must be stable for: the larger
        of the law's design value (``a_max sqrt(max_overlap)``) and the packing's largest; None
        for a law whose stiffness does not depend on the overlap (Hooke). timestep.py."""
        law = self.law
        if not law.model.overlap_dependent:
            return None
        c = self.contacts()
        r = self.state.radii
        return max(law.model.design_factor(law, r),
                   law.model.max_factor(law, c.overlap, r[c.i], r[c.j]))

    def compute_forces(self):
        """Forces and torques at the current state (advancing springs by pending slips)."""
        self.flags[cfg.FLAG_FORCES_CURRENT] = 0
        self.run_md(0, dt=default_dt(self.state, self.law, self.stiffest_factor()))
        return self.force, self.torque

    def check_dt(self, dt: float, background_damping: float = 0.0, factor: float | None = None,
                 step: int | None = None):
        """Refuse a time step at or above ``stability_dt`` (before any step is taken, and for
        Hertz-Mindlin at every list build: ``factor`` is the stiffest contact's, default
        ``stiffest_factor()``; ``step`` the MD step, for the message)."""
        if factor is None:
            factor = self.stiffest_factor()
        bound = stability_dt(self.state, self.law, background_damping, factor)
        if not (dt > 0 and math.isfinite(dt)):
            raise SimulationError(f"time step must be > 0 and finite, got {dt}", cause="time step")
        if dt >= bound:
            when = "" if step is None else f" (at step {step}: the overlaps grew)"
            raise SimulationError(
                f"time step {dt:.6g} is at or above the stability bound {bound:.6g} of velocity "
                f"Verlet for the stiffest pair{when}, "
                f"{stability_formula(self.state, self.law, background_damping, factor)}; the "
                f"default dt is {default_dt(self.state, self.law, factor):.6g} (the least of "
                f"{DT_FRACTION:g} sqrt(m_min/kn) and {DT_OF_BOUND:g} of the bound)",
                cause="time step", step=step)

    def run_md(self, nsteps: int, dt: float | None = None, background_damping: float = 0.0) -> int:
        """Velocity Verlet for ``nsteps``; returns the number of neighbour-list builds.

        Raises SimulationError before the first step if ``dt`` is not below ``stability_dt``, and
        on a blow-up: a non-finite velocity (checked every step) or a total energy above
        ``ENERGY_GROWTH_MAX`` times its start plus ``ENERGY_FLOOR`` (checked every
        ``ENERGY_CHECK_EVERY`` steps and at the end). The state is then left as it was at
        detection; save nothing from it.
        
        With ``resort`` the disks may be relabelled along space at the start and after every
        ``ENERGY_CHECK_EVERY`` steps (relabel.py): ``state.ids`` tells whose slot is whose.
        """
        if nsteps > 0:
            self._maybe_resort()
        factor = self.stiffest_factor()
        dt = default_dt(self.state, self.law, factor) if dt is None else float(dt)
        self.check_dt(dt, background_damping, factor)
        times = self._kernel_times("md") if nsteps > 0 else None
        builds0 = self.nlist.builds
        self._ensure_list()
        self._threads()
        s = self.state
        limit = 0.0
        if nsteps > 0:
            floor = (ENERGY_FLOOR * s.n * reference_stiffness(self.law, design_factor(s, self.law))
                     * float(np.mean(s.radii)) ** 2)
            e0 = self.total_energy()
            limit = ENERGY_GROWTH_MAX * e0 + floor
        done = 0
        target = min(nsteps, ENERGY_CHECK_EVERY)
        while True:
            # the run's own length decides whether threads are tried (threads.MIN_TRIAL_RUN),
            # not the energy check's block
            parallel, cap, timed = self._plan(times, nsteps - done)
            args = self._kernel_args(parallel)
            t0 = time.perf_counter()
            status, k = self._md_kernel(min(cap, target - done), dt, background_damping, *args,
                                        self._band_share(args[6]))
            self._record(times, parallel, time.perf_counter() - t0, k, timed)
            done += k
            self.force_evaluations += k
            if status == cfg.STATUS_NONFINITE:
                raise SimulationError(
                    f"MD blew up at step {done}: non-finite velocities (dt = {dt:.6g}, "
                    f"stability bound {stability_dt(s, self.law, factor=factor):.6g}): dt too "
                    f"large?",
                    cause="non-finite", step=done)
            if status != cfg.STATUS_DONE:
                self._rebuild()
                if self.law.model.overlap_dependent:  # the stiffest contact may have stiffened
                    factor = self.stiffest_factor()
                    self.check_dt(dt, background_damping, factor, step=done)
                continue
            if done < target:  # a timed block ended (threads.py)
                continue
            # a whole number of steps: full-step velocities and current forces and springs
            if done > 0:
                energy = self.total_energy()
                if not energy <= limit:
                    raise SimulationError(
                        f"MD blew up by step {done}: the total energy (kinetic + elastic) grew "
                        f"from {e0:.6g} to {energy:.6g}, above {ENERGY_GROWTH_MAX:g}x its start "
                        f"+ {floor:.3g}, which damping and friction cannot do: dt = {dt:.6g} too "
                        f"large? (stability bound of the stiffest pair "
                        f"{stability_dt(s, self.law, factor=factor):.6g})",
                        cause="energy" if math.isfinite(energy) else "non-finite", step=done)
            if done >= nsteps:
                break
            self._maybe_resort()
            target = min(nsteps, done + ENERGY_CHECK_EVERY)
        self._note_threads("md", times)
        return self.nlist.builds - builds0

    def _fire_unit(self, factor: float | None = None) -> float:
        """FIRE's time unit: sqrt(m_min / kn) (kn: timestep.reference_stiffness at ``factor``),
        smaller if ``dt_max`` of it would exceed ``FIRE_DT_OF_BOUND`` of the stability bound."""
        q = design_factor(self.state, self.law, factor)
        unit = math.sqrt(float(self.state.masses.min()) / reference_stiffness(self.law, q))
        # a stiff kt or strong damping: FIRE's steps shrink with the stability bound
        bound = stability_dt(self.state, self.law, factor=q)
        return unit * min(1.0, FIRE_DT_OF_BOUND * bound / (self.fire_params.dt_max * unit))

    def relax(self, ftol: float = 1e-6, max_iter: int = 100_000, ftol_abs: float | None = None,
              reset: bool = True, cell: CellControl | None = None) -> RelaxResult:
        """FIRE 2.0 to ``max(|F|, |T|/a) <= max(ftol * <|f_n|>, ftol_abs)``.

        With ``cell`` (a ``CellControl``) the cell strains it names are degrees of freedom too,
        and the relaxation also needs their stresses at the targets to its tolerance
        (``RelaxResult.stress_residual``); the cell in the state changes.

        The relative criterion follows the stress level; the absolute floor (default
        ``ftol * 1e-8 * kn * <a>``, i.e. pressures below ~1e-8 kn count as zero) ends the
        relaxation of a packing that unjams. Starts from rest (``reset``). Never loops past
        ``max_iter`` iterations. FIRE's steps are in units of ``_fire_unit``; with a law whose
        stiffness grows with the overlap (Hertz-Mindlin) they follow the stiffest contact at
        every list build. With ``resort`` the disks may be relabelled along space at the start
        (relabel.py).
        """
        self._maybe_resort()
        if ftol_abs is None:
            k = reference_stiffness(self.law, design_factor(self.state, self.law))
            ftol_abs = ftol * 1e-8 * k * float(np.mean(self.state.radii))
        p = self.fire_params
        unit = self._fire_unit(self.stiffest_factor())
        if reset:
            self.state.velocities[:] = 0.0
            self.state.angular_velocities[:] = 0.0
        # FIRE with the cell always runs its pair kernel with per-pair forces: not timed
        times = self._kernel_times("fire") if cell is None else None
        fire = np.zeros(cfg.FIRE_STATE_SIZE)
        fire[cfg.FIRE_DT], fire[cfg.FIRE_ALPHA] = p.dt_start * unit, p.alpha0
        fire_params = np.zeros(cfg.FIRE_PARAMS_SIZE)
        for place, value in ((cfg.FP_DT_MAX, p.dt_max * unit), (cfg.FP_DT_MIN, p.dt_min * unit),
                             (cfg.FP_F_INC, p.f_inc), (cfg.FP_F_DEC, p.f_dec),
                             (cfg.FP_ALPHA0, p.alpha0), (cfg.FP_F_ALPHA, p.f_alpha),
                             (cfg.FP_N_DELAY, p.n_delay), (cfg.FP_N_NEG_MAX, p.n_neg_max)):
            fire_params[place] = value
        out = np.zeros(cfg.FIRE_OUT_SIZE)
        self._ensure_list()
        self._threads()
        self.flags[cfg.FLAG_HALF_KICK] = 0
        # the forces are evaluated first even when current: the criterion needs their mean
        # |f_n| (a relaxed state then takes no step), the cell's stress comes with them, and
        # after a reset the damping of the old velocities must go
        self.flags[cfg.FLAG_FORCES_CURRENT] = 0
        cell_state = None
        if cell is not None:
            if self.threads == 1:  # its pair kernel runs on numba's pool: one thread, as asked
                numba.set_num_threads(1)
            params = np.zeros(cfg.CELL_PARAMS_SIZE)
            params[cfg.CP_LENGTH] = math.sqrt(self.state.volume)
            params[cfg.CP_MASS] = CELL_MASS_OF_MEAN * float(np.mean(self.state.masses))
            params[cfg.CP_STRESS_TOL] = cell.absolute_tol(self.law)
            cell_state = (np.zeros(len(cell.targets)), params, np.zeros(4))
        while True:
            it0 = fire[cfg.FIRE_ITERATIONS]
            if cell_state is None:
                parallel, cap, timed = self._plan(times, max(max_iter - int(it0), 0))
                precompile.ready("fire-parallel" if parallel else "fire-serial")
                t0 = time.perf_counter()
                status = self._fire_kernel(min(max_iter, int(it0) + cap), ftol, ftol_abs, fire,
                                           fire_params, *self._kernel_args(parallel), out)
                k = int(fire[cfg.FIRE_ITERATIONS] - it0)
                self._record(times, parallel, time.perf_counter() - t0, k, timed)
                if status == cfg.STATUS_MAX_ITER and fire[cfg.FIRE_ITERATIONS] < max_iter:
                    self.force_evaluations += k
                    continue  # a timed block ended
            else:
                status = self._fire_cell(cell, cell_state, max_iter, ftol, ftol_abs, fire,
                                         fire_params, out)
            self.force_evaluations += int(fire[cfg.FIRE_ITERATIONS] - it0)
            if status != cfg.STATUS_REBUILD:
                break
            self._rebuild()
            if self.law.model.overlap_dependent:  # the steps follow the stiffest contact
                unit = self._fire_unit(self.stiffest_factor())
                fire_params[cfg.FP_DT_MAX], fire_params[cfg.FP_DT_MIN] = (p.dt_max * unit,
                                                                          p.dt_min * unit)
                fire[cfg.FIRE_DT] = min(fire[cfg.FIRE_DT], p.dt_max * unit)
        self._note_threads("fire", times)
        return RelaxResult(_STATUS[status], int(fire[cfg.FIRE_ITERATIONS]),
                           float(out[cfg.OUT_RESIDUAL]), float(out[cfg.OUT_MEAN_FN]),
                           int(out[cfg.OUT_CONTACTS]), float(out[cfg.OUT_STRESS_RESIDUAL]))

    def _fire_cell(self, cell: CellControl, cell_state, max_iter, ftol, ftol_abs, fire,
                   fire_params, out) -> int:
        """One call of FIRE with the cell (until it converges, stops or needs a new list); the
        cell it leaves goes back into the state. Its pair kernel always fills per-pair forces
        (the stress is summed from them), so it gets the incidence arrays in any case."""
        particles, vlist, box, law, frictional, damped, parallel, inc_start, inc_entries, \
            pair_f, flags = self._kernel_args()
        if pair_f is None:
            inc_start, inc_entries = _incidence(self.nlist.row_start, self.nlist.nbr,
                                                self.state.n)
            pair_f = np.zeros((len(self.nlist.nbr), 3))
        cell_v, params, sigma = cell_state
        status = self._fire_cell_kernel(
            max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box, law, frictional,
            damped, parallel, inc_start, inc_entries, pair_f, flags, out, cell.directions,
            cell.targets, cell_v, params, sigma)
        self.state.box[0], self.state.box[1], self.state.tilt = box[0], box[1], float(box[2])
        return status
