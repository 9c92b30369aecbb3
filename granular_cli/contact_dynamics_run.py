"""The contact-dynamics run: its arrays in internal (cell) order, the neighbour list, the step
loop around the kernels of ``engine/contact_dynamics.py``, the jamming checks and the loop state
that resumes it bitwise. The physics and the criteria are described in ``contact_dynamics.py``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from .engine import _config as cfg
from .engine import contact_dynamics as cdk
from .engine.neighbors import _carry_springs, _cell_order, build
from .errors import SimulationError
from .state import State

if TYPE_CHECKING:
    from .contact_dynamics import CDParams

LOOP_STATE_VERSION = 1
QUENCH_MODES = {"none": 0, "always": 1, "power": 2}
PHASE_COMPACT, PHASE_POLISH = 0, 1


class _Run:
    """The run's arrays in internal (cell) order, and the neighbour list."""

    def __init__(self, state: State, params: CDParams, resume: dict | None):
        self.params = params
        n = state.n
        self.n = n
        a_mean = float(np.mean(state.radii))
        self.d = 2.0 * a_mean
        self.m_mean = float(np.mean(state.masses))
        px, py = params.pressures
        self.p = 0.5 * (px + py)
        self.t0 = math.sqrt(self.m_mean / self.p)
        self.v0 = self.d / self.t0
        self.dt = params.dt_factor * self.t0
        self.skin = params.skin * a_mean
        if resume is not None:
            _check_resume(resume, n)
            order = np.asarray(resume["order"], np.int64)
        else:
            order = _cell_order(state.positions, state.box, 2.0 * float(state.radii.max()) + self.skin)
        self.order = order
        self.radii = np.ascontiguousarray(state.radii[order])
        self.masses = state.masses[order]
        self.inv_m = 1.0 / self.masses
        self.inv_i = 1.0 / state.inertia[order]
        self.box = np.zeros(4)
        self.vel = np.zeros((n, 3))
        if resume is None:
            self.x = np.ascontiguousarray(state.positions[order])
            self.box[:2] = state.box
            self.vel[:, :2] = state.velocities[order]
            if params.frictional:
                self.vel[:, 2] = self.radii * state.angular_velocities[order]
            self.counters = np.zeros(cdk.COUNT_WIDTH, np.int64)
            self.rebuilds = 0
            self.phase = PHASE_COMPACT
            self.polish_step = -1
            self.phi_history = np.zeros(0)
            self._rebuild(self.x, self.box[:2].copy(), None)
        else:
            self.x = np.ascontiguousarray(np.asarray(resume["positions"], float)[order])
            self.box[:2] = resume["box"]
            self.box[2:] = resume["box_rate"]
            self.vel[:, :2] = np.asarray(resume["velocities"], float)[order]
            # the rim velocity itself: a (s / a) is not s in floating point
            self.vel[:, 2] = np.asarray(resume["rim_velocities"], float)[order]
            self.counters = np.asarray(resume["counters"], np.int64).copy()
            self.rebuilds = int(resume["rebuilds"])
            self.phase = int(resume["phase"])
            self.polish_step = int(resume["polish_step"])
            self.phi_history = np.asarray(resume["phi_history"], float).copy()
            x0 = np.ascontiguousarray(np.asarray(resume["list_positions"], float)[order])
            self._rebuild(x0, np.asarray(resume["list_box"], float).copy(), None,
                          skin=float(resume["list_skin"]))
            impulse = np.asarray(resume["impulse"], float)
            if impulse.shape != self.impulse.shape:
                raise ValueError("CD resume: the stored impulses do not match the neighbour list "
                                 "rebuilt from the stored reference")
            self.impulse[:] = impulse
            self.rebuilds -= 1  # that rebuild restores the list, it is not a new one
        self.vel_prev = self.vel.copy()
        self.out = np.zeros(cdk.OUT_WIDTH)
        reach = 2.0 * float(self.radii.max()) + self.list_skin
        self.par = np.zeros(cdk.PAR_WIDTH)
        self.par[cdk.P_DT] = self.dt
        self.par[cdk.P_MU] = params.mu
        self.par[cdk.P_BOX_MASS] = params.box_mass * self.m_mean
        self.par[cdk.P_PX], self.par[cdk.P_PY] = px, py
        self.par[cdk.P_TOL_ABS] = params.gs_tol * self.dt * self.p * self.d
        self.par[cdk.P_SKIN] = self.list_skin
        self.par[cdk.P_MARGIN] = params.margin
        self.par[cdk.P_REACH] = reach
        self.par[cdk.P_BETA] = params.beta
        self.ipar = np.array([params.gs_max_iter, int(params.frictional), int(params.alternate),
                              QUENCH_MODES[params.quench]], np.int64)
        if self.phase == PHASE_POLISH:
            self._polish_settings()

    def _list_skin(self, x0, box0) -> float:
        """The skin of a build at (x0, box0): ``params.skin``, or more when the coming steps'
        approach bound (the kernel's ``_stale`` margin) would take most of it."""
        p = self.params
        dt, w_box = self.dt, p.box_mass * self.m_mean
        px, py = p.pressures
        ex = abs(self.box[2] - dt * px * box0[1] / w_box) / box0[0]
        ey = abs(self.box[3] - dt * py * box0[0] / w_box) / box0[1]
        vmax = float(np.max(np.hypot(self.vel[:, 0], self.vel[:, 1])))
        base = 2.0 * float(self.radii.max()) + self.skin
        approach = dt * (2.0 * vmax + (base + self.skin) * max(ex, ey))
        return max(self.skin, 4.0 * p.margin * approach)

    def _rebuild(self, x0, box0, old, skin=None):
        skin = self._list_skin(x0, box0) if skin is None else float(skin)
        row_start, nbr, shift = build(x0, self.radii, box0, skin)
        self.list_skin = skin
        m = len(nbr)
        impulse = np.zeros((m, 2))
        if old is not None:
            o_start, o_nbr, o_shift, o_imp = old
            for k in range(2):
                impulse[:, k] = _carry_springs(o_start, o_nbr, o_shift,
                                               np.ascontiguousarray(o_imp[:, k]),
                                               row_start, nbr, shift)
        self.row_start, self.nbr, self.shift, self.impulse = row_start, nbr, shift, impulse
        self.x0, self.box0 = x0.copy(), box0.copy()
        self.cand = np.zeros(m, np.int64)
        self.cij = np.zeros((m, 2), np.int64)
        self.cgeo = np.zeros((m, cdk.GEO_WIDTH))
        self.cimp = np.zeros((m, 2))
        self.rebuilds += 1
        if hasattr(self, "par"):
            self.par[cdk.P_SKIN] = skin
            self.par[cdk.P_REACH] = 2.0 * float(self.radii.max()) + skin

    def rebuild(self):
        self._rebuild(self.x, self.box[:2].copy(),
                      (self.row_start, self.nbr, self.shift, self.impulse))

    def _polish_settings(self):
        p = self.params
        self.par[cdk.P_TOL_ABS] = p.polish_gs_tol * self.dt * self.p * self.d
        self.ipar[cdk.I_MAX_ITER] = p.polish_gs_max_iter
        self.ipar[cdk.I_QUENCH] = QUENCH_MODES["always"]

    def start_polish(self):
        """From the stalled compaction to the polish: an affine dilation by the largest
        relative overlap opens every overlap (an overlap the compaction's inexact solves left
        would otherwise be pushed out at g/dt, which excites the network again), the disks and
        the box stop, and every later step starts from rest with the tight tolerance."""
        _, _, _, branch, gap = self.pairs()
        if len(gap):
            eps = max(0.0, float(np.max(-gap / np.sqrt(np.sum(branch**2, axis=1)))))
            if eps > 0.0:
                lam = 1.0 + 2.0 * eps
                self.x *= lam
                self.box[:2] *= lam
        self.vel[:] = 0.0
        self.box[2:] = 0.0
        self.phase = PHASE_POLISH
        self.polish_step = self.step
        self._polish_settings()

    def stalled(self) -> bool:
        """The compaction has stalled: phi moved by less than ``stall_tol`` (relative) over the
        last ``stall_checks`` checks (phi is recorded at every check)."""
        p = self.params
        self.phi_history = np.append(self.phi_history, self.phi)[-p.stall_checks:]
        h = self.phi_history
        return len(h) == p.stall_checks and float(h.max() - h.min()) <= p.stall_tol * float(h[-1])

    @property
    def step(self) -> int:
        return int(self.counters[cdk.C_STEPS])

    def advance(self, nsteps: int):
        """``nsteps`` time steps, rebuilding the list when the kernel asks."""
        done = 0
        self._fresh = False
        while done < nsteps:
            status, k = cdk._cd_run(nsteps - done, self.x, self.vel, self.radii, self.inv_m,
                                    self.inv_i, self.box, self.row_start, self.nbr, self.shift,
                                    self.x0, self.box0, self.impulse, self.cand, self.cij,
                                    self.cgeo, self.cimp, self.vel_prev, self.par, self.ipar,
                                    self.counters, self.out)
            done += k
            if status == cfg.STATUS_REBUILD and k == 0 and self._fresh:
                raise SimulationError(f"contact dynamics: the neighbour list is stale right after "
                                      f"a build at step {self.step} (skin {self.list_skin:.3g})",
                                      cause="neighbour list", step=self.step)
            self._fresh = status == cfg.STATUS_REBUILD
            if status == cfg.STATUS_NONFINITE:
                raise SimulationError(f"contact dynamics blew up at step {self.step}: non-finite "
                                      "velocities or box", cause="non-finite", step=self.step)
            if status == cfg.STATUS_REBUILD:
                self.rebuild()

    def loop_state(self) -> dict:
        inv = np.empty(self.n, np.int64)
        inv[self.order] = np.arange(self.n)
        w = self.vel[:, 2] / self.radii if self.params.frictional else np.zeros(self.n)
        return {
            "version": LOOP_STATE_VERSION,
            "step": self.step,
            "counters": self.counters.copy(),
            "rebuilds": self.rebuilds,
            "box": self.box[:2].copy(),
            "box_rate": self.box[2:].copy(),
            "positions": self.x[inv].copy(),
            "velocities": self.vel[inv, :2].copy(),
            "angular_velocities": w[inv].copy(),
            "rim_velocities": self.vel[inv, 2].copy(),
            "order": self.order.copy(),
            "list_positions": self.x0[inv].copy(),
            "list_box": self.box0.copy(),
            "list_skin": self.list_skin,
            "phase": self.phase,
            "polish_step": self.polish_step,
            "phi_history": self.phi_history.copy(),
            "impulse": self.impulse.copy(),
        }

    # -- what the last step left ----------------------------------------------------------
    def pairs(self):
        """Every list entry: (i, j, shift, branch, gap) at the current positions."""
        i = np.repeat(np.arange(self.n), np.diff(self.row_start))
        j = self.nbr.astype(np.int64)
        shift = self.shift.astype(np.int64)
        branch = self.x[j] + shift * self.box[:2] - self.x[i]
        gap = np.sqrt(np.sum(branch**2, axis=1)) - self.radii[i] - self.radii[j]
        return i, j, shift, branch, gap

    def contact_forces(self):
        """Normal and tangential forces of the last step per list entry (granmod convention),
        from its impulses and the geometry it was solved on."""
        fn = self.impulse[:, 0] / self.dt
        ft = -self.impulse[:, 1] / self.dt
        return fn, ft

    def analyse_network(self):
        """Force-bearing entries, rattlers and the static residual of every disk."""
        from .simulation import rattlers

        p = self.params
        i, j, shift, branch, gap = self.pairs()
        fn, ft = self.contact_forces()
        pos = fn > 0
        mean_fn = float(np.mean(fn[pos])) if pos.any() else 0.0
        bearing = fn > p.force_tol * mean_fn if pos.any() else pos
        rattler = rattlers(self.n, SimpleNamespace(i=i, j=j, fn=np.where(bearing, fn, 0.0)),
                           2 if p.frictional else 3)
        # forces on the geometry the impulses were solved on: every entry with an impulse was
        # a candidate of the last step
        k = int(self.out[cdk.O_CANDIDATES])
        nx = np.zeros(len(fn))
        ny = np.zeros(len(fn))
        nx[self.cand[:k]] = self.cgeo[:k, cdk.G_NX]
        ny[self.cand[:k]] = self.cgeo[:k, cdk.G_NY]
        f = np.stack([-fn * nx - ft * ny, -fn * ny + ft * nx], axis=1)
        force = np.zeros((self.n, 2))
        torque = np.zeros(self.n)
        # every disk in balance under all its contacts: a disk the rattler rule removes may
        # still carry force (two collinear contacts of a frictionless chain)
        np.add.at(force, i[pos], f[pos])
        np.add.at(force, j[pos], -f[pos])
        np.add.at(torque, i[pos], self.radii[i[pos]] * ft[pos])
        np.add.at(torque, j[pos], self.radii[j[pos]] * ft[pos])
        nr = ~rattler
        res_f = float(np.max(np.hypot(force[:, 0], force[:, 1])))
        res_t = float(np.max(np.abs(torque / self.radii)))
        v_max = 0.0
        if nr.any():  # a uniform drift of the network is no motion of the packing
            u = self.vel[nr, :2] - np.average(self.vel[nr, :2], axis=0, weights=self.masses[nr])
            v_max = float(max(np.max(np.hypot(u[:, 0], u[:, 1])), np.max(np.abs(self.vel[nr, 2]))))
        e_max = float(np.max(np.abs(self.box[2:] / self.box[:2]))) * self.d
        return SimpleNamespace(i=i, j=j, shift=shift, branch=branch, gap=gap, fn=fn, ft=ft,
                               bearing=bearing, rattler=rattler, mean_fn=mean_fn,
                               residual_force=res_f, residual_torque=res_t, speed=v_max,
                               box_speed=e_max)

    def check(self):
        """(jammed, numbers) of the last step against the jamming criteria."""
        p = self.params
        px, py = p.pressures
        P = (self.out[cdk.O_PX], self.out[cdk.O_PY])
        stress_res = max(abs(P[0] - px), abs(P[1] - py)) / self.p
        # the last sweep of the last step changed no impulse by more than gs_tol (the polish
        # iterates to a tighter tolerance, but its steps may stop at their sweep bound)
        settled = self.out[cdk.O_DR] <= p.gs_tol * self.dt * self.p * self.d
        info = {"step": self.step, "phi": self.phi, "pressure_residual": stress_res,
                "sweeps": int(self.out[cdk.O_SWEEPS]), "converged": bool(settled),
                "phase": self.phase}
        if not (info["converged"] and stress_res <= p.stress_tol):
            return False, info
        net = self.analyse_network()
        force_scale = net.mean_fn if net.mean_fn > 0 else self.p * self.d
        info.update(force_residual=max(net.residual_force, net.residual_torque) / force_scale,
                    velocity=max(net.speed, net.box_speed) / self.v0,
                    max_overlap=max(0.0, -float(net.gap.min())) / self.d if len(net.gap) else 0.0)
        jammed = (info["force_residual"] <= p.force_tol and info["velocity"] <= p.velocity_tol
                  and info["max_overlap"] <= p.overlap_tol)
        return jammed, info

    @property
    def phi(self) -> float:
        return float(np.pi * np.sum(self.radii**2) / (self.box[0] * self.box[1]))


def _check_resume(resume: dict, n: int):
    need = ("version", "step", "counters", "rebuilds", "box", "box_rate", "positions",
            "velocities", "angular_velocities", "rim_velocities", "order", "list_positions", "list_box", "list_skin",
            "phase", "polish_step", "phi_history", "impulse")
    missing = [k for k in need if k not in resume]
    if missing:
        raise ValueError(f"CD resume: loop state lacks {missing}")
    if int(resume["version"]) != LOOP_STATE_VERSION:
        raise ValueError(f"CD resume: loop state version {resume['version']}, expected "
                         f"{LOOP_STATE_VERSION}")
    for key in ("positions", "velocities", "list_positions"):
        if np.shape(resume[key]) != (n, 2):
            raise ValueError(f"CD resume: {key} must have shape [{n}, 2], got "
                             f"{list(np.shape(resume[key]))}")
