"""``generate``: an isotropic, disordered, stress-free jammed packing (the paper's reference state).

Two methods. ``method = "soft"`` (the default; ``granular_cli/jamming.py``): the soft disks of
the experiment's law, creeping compression from ``phi_start`` until the relaxed pressure is in
``[pressure / window, pressure * window]``. ``method = "contact_dynamics"``
(``granular_cli/jamming_cd.py``, the paper's method): rigid disks compacted by contact dynamics
at constant pressure from a dilute start until jammed; its settings are the
``contact_dynamics`` table. Both jam with the friction ``mu`` (default: the experiment's).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from granular_cli.models import InputModel
from granular_cli.stages import Stage, StageParams, StageResult

# keys of the soft method alone (contact dynamics ignores them and says so)
SOFT_ONLY = ("phi_start", "protocol", "pressure", "window", "dphi", "ftol", "max_iter",
             "max_trials", "max_overshoots")


class ContactDynamicsSettings(InputModel):
    """Settings of ``method = "contact_dynamics"`` (granular_cli/contact_dynamics.py describes
    each criterion). Pressures, forces and times are those of the rigid disks at unit pressure:
    the packing does not depend on the pressure."""

    phi_start: float = Field(0.4, gt=0, lt=0.54, description="packing fraction of the dilute, "
                             "overlap-free random start")
    dt_factor: float = Field(0.05, gt=0, le=0.5, description="time step in units of "
                             "t0 = sqrt(m_mean / p)")
    box_mass: float = Field(1.0, gt=0, description="inertia of each box length, in mean disk masses")
    gs_tol: float = Field(1e-4, gt=0, lt=1, description="Gauss-Seidel: a step has converged when "
                          "a sweep changes no impulse by more than gs_tol * dt * p * d")
    gs_max_iter: int = Field(200, ge=1, description="Gauss-Seidel sweeps per compaction step, at most")
    polish_gs_tol: float = Field(1e-7, gt=0, lt=1, description="gs_tol of the polish from rest")
    polish_gs_max_iter: int = Field(200, ge=1, description="sweeps per polish step, at most")
    stall_checks: int = Field(20, ge=2, description="checks (every 10 steps) over which phi must "
                              "move by more than stall_tol, else the polish starts")
    stall_tol: float = Field(1e-5, gt=0, lt=1, description="relative change of phi that counts "
                             "as compaction")
    force_tol: float = Field(1e-3, gt=0, lt=1, description="jammed: net force and torque on every "
                             "disk below force_tol * <f_n>; lighter contacts do not count for z")
    stress_tol: float = Field(1e-4, gt=0, lt=1, description="jammed: |P_kk / p - 1| below this")
    velocity_tol: float = Field(1e-4, gt=0, lt=1, description="jammed: every speed below "
                                "velocity_tol * d / t0")
    overlap_tol: float = Field(1e-6, gt=0, lt=0.01, description="jammed: no overlap above "
                               "overlap_tol * d")
    max_steps: int = Field(100_000, ge=10, description="time steps, at most; then the stage fails")


class GenerateParams(StageParams):
    type: Literal["generate"] = "generate"
    method: Literal["soft", "contact_dynamics"] = Field(
        "soft", description="soft: compression-relaxation of the soft disks; contact_dynamics: "
        "rigid disks compacted at constant pressure (the paper's)")
    contact_dynamics: ContactDynamicsSettings = Field(default_factory=ContactDynamicsSettings,
                                                      description="method = contact_dynamics only")
    phi_start: float = Field(0.70, gt=0, lt=0.95,
                             description="compress: the unjammed start; quench: the first trial")
    protocol: Literal["compress", "quench"] = Field("compress", description="how trials are made")
    pressure: float = Field(1e-6, gt=0, lt=0.1, description="target pressure P/kn of the jammed state")
    window: float = Field(2.0, gt=1, description="accept P in [pressure/window, pressure*window]")
    mu: float | None = Field(None, ge=0, description="friction coefficient while jamming, at most "
                             "the experiment's [contact] mu (default: the experiment's mu; 0: "
                             "frictionless)")
    dphi: float = Field(0.01, gt=0, lt=0.2, description="first compression increment of phi")
    ftol: float = Field(1e-6, gt=0, lt=1, description="FIRE tolerance: max residual / mean contact force")
    max_iter: int = Field(200_000, ge=100, description="FIRE iteration bound per relaxation")
    max_trials: int = Field(200, ge=1, description="bound on compression trials")
    max_overshoots: int = Field(8, ge=1, description="compress: stop after this many jams above "
                                "the window and keep the least-pressure one")
    gap_max: float = Field(0.2, gt=0, description="gaps up to this (x mean diameter) go into Q0(xi)")

    @model_validator(mode="before")
    @classmethod
    def _friction_was_replaced(cls, data):
        if isinstance(data, dict) and "friction" in data:
            raise ValueError("friction was replaced by mu (the friction while jamming): "
                             "friction = false is mu = 0, friction = true is no mu (the "
                             "experiment's)")
        return data

    @model_validator(mode="after")
    def _window(self):
        if self.pressure * self.window >= 0.1:
            raise ValueError("pressure * window must stay below 0.1 kn (a stress-free reference)")
        return self


def check(params: GenerateParams, experiment) -> list[str]:
    """Problems of the params that need the rest of the experiment (its contact law)."""
    if params.mu is not None and params.mu > experiment.contact.mu:
        return [f"mu: {params.mu:g} is above the experiment's [contact] mu = "
                f"{experiment.contact.mu:g} (jam with at most the friction of the later stages)"]
    return []


def ignored_keys(params: GenerateParams) -> list[str]:
    """Keys set in the file that the chosen method does not use (a sweep over ``method`` keeps
    the other method's keys of its base)."""
    unused = SOFT_ONLY if params.method == "contact_dynamics" else ("contact_dynamics",)
    return [k for k in unused if k in params.model_fields_set]


def run(state, params: GenerateParams, ctx) -> StageResult:
    unused = ignored_keys(params)
    if unused:
        ctx.message(f"method = {params.method!r} does not use {', '.join(unused)}")
    if params.method == "contact_dynamics":
        from granular_cli.jamming_cd import jam_rigid

        return jam_rigid(params, ctx)
    from granular_cli.jamming import jam_soft

    return jam_soft(params, ctx)


stage = Stage("generate", "isotropic stress-free jammed packing (soft compression-relaxation or "
              "rigid contact dynamics)",
              GenerateParams, run, needs_state=False, check=check)
