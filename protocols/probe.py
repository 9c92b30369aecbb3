"""``probe``: elastic moduli at points of the previous stage's path (its snapshots and end state).

One table row per probed point, with the keys of ``granular_cli.moduli.probe.probe_state``:
the state's (``z``, ``phi``, ``phi_paper``, ``eps_v``, ``gamma``, ``P``, ``tau``, ``contacts``,
``rattlers``, ``at_cap``, ``reference_converged``), ``step`` (the path step of the point) and
``{variant}_{key}`` / ``{variant}_{experiment}_{key}`` for every variant run, e.g. ``fabric_E``
(method 1, the paper's l), ``incremental_G`` (the loading test), ``incremental_dgamma_opened``,
``incremental_central_dG``, ``hessian_E_nonaffine``, ``hessian_sliding_A_prime``. With ``mode
= "full"`` the row holds instead the whole stiffness tensor of every method, ``full_{method}_{Cijkl}``
(``full_fabric_C1211``, ``full_hessian_C2111``, ...), its symmetry checks
(``full_{method}_symmetry_torque``, ...) and the no-torque check of method 1
(``full_fabric_no_torque_sin2``, ``full_fabric_no_torque_C1211_minus_C2111``,
``full_fabric_no_torque_predicted``): along a simple-shear path, the data of
``moduli.full.full_tensor_path``. docs/probe.md lists every key.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from granular_cli.conventions import gamma_xy_of, strain_from_box
from granular_cli.moduli import (ALL_VARIANTS, DEFAULT_CAP_TOL, DEFAULT_DELTA, DEFAULT_FTOL,
                                 DEFAULT_MD_DAMPING, DEFAULT_STEP, DEFAULT_SUBSTEPS, METHODS,
                                 RELAX_MODES, STAGE_VARIANTS)
from granular_cli.stages import Stage, StageParams, StageResult


class ProbeParams(StageParams):
    type: Literal["probe"] = "probe"
    methods: list[Literal[tuple(METHODS)]] = Field(default_factory=lambda: ["fabric", "incremental"],
                                                   min_length=1)
    variants: list[Literal[tuple(ALL_VARIANTS)]] = Field(
        default_factory=lambda: list(STAGE_VARIANTS), min_length=1,
        description="the variants of the chosen methods to run (docs/probe.md); those of other "
                    "methods are ignored")
    mode: Literal["deps", "dgamma", "both", "full"] = Field(
        "both", description="deps: E, A; dgamma: G, A'; both; full: every component C_ijkl of "
                            "each method (moduli/full.py), method 2 by central differences of "
                            "delta")
    step: float = Field(DEFAULT_STEP, gt=0, lt=0.01,
                        description="strain step of the one-sided loading and unloading tests")
    substeps: int = Field(DEFAULT_SUBSTEPS, ge=1, description="the step is applied in this many "
                          "equal parts, each relaxed (a quasi-static step)")
    relax: Literal[tuple(RELAX_MODES)] = Field("fire", description="relaxation of the one-sided "
                                               "tests: FIRE, or damped MD")
    md_damping: float = Field(DEFAULT_MD_DAMPING, gt=0, description="background damping of relax "
                              "= 'md', in units of sqrt(k / m_min), k = kn (hooke) or "
                              "the stiffest contact's (3/2) kn sqrt(R_eff d) (hertz_mindlin)")
    delta: float = Field(DEFAULT_DELTA, gt=0, lt=0.01,
                         description="strain increment of the central differences")
    cap_tol: float = Field(DEFAULT_CAP_TOL, ge=0, lt=1, description="a contact with |f_t| >= "
                           "(1 - cap_tol) mu f_n is at the Coulomb cap (methods 2 and 3)")
    ftol: float = Field(DEFAULT_FTOL, gt=0, lt=1,
                        description="FIRE tolerance of the reference state and the tests")
    every: int = Field(1, ge=1, description="probe every k-th snapshot of the previous stage")
    at: list[float] = Field(default_factory=list,
                            description="instead, the snapshots nearest these strains (eps_v of a "
                                        "compress path, gamma of a shear path, gamma_xy of a "
                                        "simple shear)")
    include_final: bool = Field(True, description="also probe the previous stage's end state")


def run(state, params: ProbeParams, ctx) -> StageResult:
    from granular_cli.checkpoint import load_checkpoint, snapshot_from_dict
    from granular_cli.moduli.probe import probe_state

    points = []
    if ctx.source_path is not None:
        prev = load_checkpoint(ctx.source_path)
        snaps = {key: snapshot_from_dict(d) for key, d in prev.analysis.get("snapshots", {}).items()}
        keys = sorted(snaps)
        if params.at and keys:
            shear = prev.attrs.get("stage") == "shear"
            simple = shear and prev.params.get("mode") == "simple"
            coord = 1 if shear else 0
            strains = np.array([gamma_xy_of(snaps[k].box, snaps[k].tilt, snaps[k].box_ref,
                                            snaps[k].tilt_ref) if simple else
                                strain_from_box(snaps[k].box, snaps[k].box_ref)[coord]
                                for k in keys])
            keys = sorted({keys[int(np.argmin(np.abs(strains - value)))] for value in params.at})
        else:
            keys = keys[params.every - 1::params.every]
        points.extend((int(key), snaps[key]) for key in keys)
        if params.include_final and (not points or not np.array_equal(  # in the user's order
                points[-1][1].in_user_order().positions, state.in_user_order().positions)):
            points.append((len(prev.series.get("eps_v", [0])) - 1, state))
    else:
        points.append((0, state))
    rows = []
    for k, (step, snap) in enumerate(points):
        row = {"step": step}
        row.update(probe_state(snap, ctx.law, params.methods, params.mode, params.delta,
                               params.ftol, ctx.threads, step=params.step,
                               substeps=params.substeps, relax=params.relax,
                               cap_tol=params.cap_tol, md_damping=params.md_damping,
                               variants=params.variants))
        rows.append(row)
        ctx.report(k + 1, len(points), eps_v=row["eps_v"], gamma=row["gamma"])
    keys = sorted({key for row in rows for key in row})
    table = {key: np.array([row.get(key, np.nan) for row in rows], dtype=float) for key in keys}
    return StageResult(state, {}, {"probe": table})


stage = Stage("probe", "moduli E, G, A, A' by fabric / incremental tests / Hessian, in their "
              "variants, at points of the path", ProbeParams, run)
