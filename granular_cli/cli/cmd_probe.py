"""``granmod probe``: the moduli E, G, A, A' of a checkpoint's state by every method and variant
(fabric, incremental strain tests, Hessian), side by side, what the strain steps did to the
contacts, and how the affine value becomes the measured one. docs/probe.md defines every key."""

from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.table import Table

from ..conventions import MODULI, MODULUS_LABELS
from ..errors import InputError
from ..files import jsonable
from ..moduli import (ALL_VARIANTS, DEFAULT_CAP_TOL, DEFAULT_DELTA, DEFAULT_FTOL,
                      DEFAULT_MD_DAMPING, DEFAULT_STEP, DEFAULT_SUBSTEPS, METHODS, RELAX_MODES,
                      VARIANT_DEFINITIONS, VARIANT_LABELS, VARIANT_METHOD, VARIANTS)
from .app import app, console, handle_errors

Mode = Enum("Mode", {m: m for m in ("deps", "dgamma", "both", "full")}, type=str)
Method = Enum("Method", {m: m for m in (*METHODS, "all")}, type=str)
Variant = Enum("Variant", {v: v for v in ALL_VARIANTS}, type=str)
Relax = Enum("Relax", {m: m for m in RELAX_MODES}, type=str)

DELTA_MAX = 0.01  # the probe stage's bound: beyond it the "linear" response is not


def _fmt(value, digits: int = 6) -> str:
    if value is None or isinstance(value, str):
        return "-" if value is None else value
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    return "-" if not math.isfinite(value) else f"{value:.{digits}g}"


def _print(text: str):
    console.print(text, markup=False, highlight=False)


def _render_full(result: dict):
    """Mode full: the 16 components by method, the symmetry checks and the no-torque check."""
    from ..conventions import TENSOR_COMPONENTS

    full = result["full"]
    methods = [m for m in ("fabric", "fabric_exact", "theory", "incremental", "hessian")
               if m in full]
    _print(f"{result['checkpoint']}: N = {result['N']}, z = {_fmt(result['z'])}, phi_paper = "
           f"{_fmt(result['phi_paper'])}; eps_v = {_fmt(result['eps_v'])}, gamma = "
           f"{_fmt(result['gamma'])}, gamma_xy = {_fmt(result.get('gamma_xy'))}, P = "
           f"{_fmt(result['P'])}, tau = {_fmt(result['tau'])}, s12 = "
           f"{_fmt(full['sigma']['s12'])}")
    table = Table(title="stiffness tensor d sigma_ij = C_ijkl du_k/dx_l, units of kn "
                        f"(method 2: central differences of {result['delta']:g})")
    table.add_column("C_ijkl", no_wrap=True)
    for m in methods:
        table.add_column(m, justify="right")
    for name in TENSOR_COMPONENTS:
        table.add_row(name, *(_fmt(full[m][name], 5) for m in methods))
    console.print(table)
    table = Table(title="symmetries (largest violation)")
    table.add_column("check", no_wrap=True)
    for m in methods:
        table.add_column(m, justify="right")
    for check in ("torque", "objectivity", "major"):
        table.add_row(check, *(_fmt(full[m]["symmetry"][check], 3) for m in methods))
    console.print(table)
    notes = ["torque: max |C_12kl - C_21kl| (0 for a relaxed response without friction; with "
             "friction (1/V) d(sum f_t overlap)/dG, order overlap/radius); objectivity: max "
             "|C_ij12 - C_ij21 - (W sigma - sigma W)_ij|; major: max |C_ijkl - C_klij| "
             "(prestress); moduli/full.py"]
    if "fabric" in full:
        nt = full["fabric"]["no_torque"]
        notes.append(f"no-torque condition (method 1, paper's l): C1211 - C2111 = "
                     f"{_fmt(nt['C1211_minus_C2111'])}, (z phi/pi) kt <sin 2a> = "
                     f"{_fmt(nt['predicted'])} with <sin 2a> = {_fmt(nt['sin2'])}")
    if "theory" in full and "assumes" in full["theory"]:
        notes.append(f"theory: the paper's theory assumes {full['theory']['assumes']}")
    if "hessian" in full:
        notes.append(f"hessian: C_12kl - C_21kl against torque balance, residual "
                     f"{_fmt(full['hessian']['torque_identity'], 3)}")
    if "incremental" in full and not full["incremental"]["converged"]:
        notes.append("incremental: a relaxation did not converge; its values are unreliable")
    if not result["reference_converged"]:
        notes.append("the reference relaxation did not converge: every value is unreliable")
    for note in notes:
        _print(f"note: {note}")


def _render(result: dict, variants: list[str]):
    _print(f"{result['checkpoint']}: N = {result['N']}, z = {_fmt(result['z'])}, "
           f"phi = {_fmt(result['phi'])} (sum pi a^2 / V), phi_paper = "
           f"{_fmt(result['phi_paper'])} (N pi ell^2 / 4V)")
    _print(f"eps_v = {_fmt(result['eps_v'])}, gamma = {_fmt(result['gamma'])}, "
           f"P = {_fmt(result['P'])}, tau = {_fmt(result['tau'])}; {result['contacts']} contacts, "
           f"{result['rattlers']} rattlers, {result['at_cap']} at the Coulomb cap "
           f"(cap_tol {result['cap_tol']:g})")
    table = Table(title=f"moduli in units of kn (mode {result['mode']}; step {result['step']:g} "
                        f"in {result['substeps']} parts by {result['relax']}; central delta "
                        f"{result['delta']:g})")
    table.add_column("variant", no_wrap=True)
    for key in MODULI:
        table.add_column(MODULUS_LABELS[key], justify="right")
    for variant in variants:
        values = result[variant]
        cells = []
        for key in MODULI:
            cell = _fmt(values.get(key), 4)
            if variant == "incremental_central" and values.get(key) is not None:
                cell += f" ± {_fmt(values.get(f'd{key}'), 1)}"
            cells.append(cell)
        table.add_row(variant, *cells)
    console.print(table)

    steps = [v for v in variants if v in ("incremental", "incremental_unloading")]
    slides = [v for v in variants if v in ("hessian_sliding", "hessian_sliding_unloading")]
    if steps or slides:
        table = Table(title="contacts in the steps (M2) and the tangents (M3)")
        for name in ("variant", "exp.", "open", "close", "slide", "new", "ok"):
            table.add_column(name, no_wrap=True,
                             justify="left" if name in ("variant", "exp.") else "right")
        for variant in steps + slides:
            for experiment in ("deps", "dgamma"):
                row = result[variant].get(experiment)
                if row is None:
                    continue
                name = "I" if experiment == "deps" else "II"
                value = row["d_eps_v"] if experiment == "deps" else row["d_gamma"]
                if variant in steps:
                    cells = [f"{name} {value:+.0e}", row["opened"], row["closed"],
                             row["at_cap"], row["started_sliding"], row["converged"]]
                else:
                    cells = [f"{name} {'+' if value > 0 else '-'}", None, None,
                             row["sliding_contacts"], None, row["consistent"]]
                table.add_row(variant, *(_fmt(x) for x in cells))
        console.print(table)

    parts = result.get("decomposition")
    if parts:
        table = Table(title="from affine to measured")
        table.add_column("contribution", no_wrap=True)
        for key in MODULI:
            table.add_column(MODULUS_LABELS[key], justify="right")
        rows = (("fabric_exact (M1 |l|)", "fabric_exact"),
                ("+ prestress", "prestress"), ("+ non-affine", "nonaffine"),
                ("= hessian", "hessian"), ("+ sliding", "sliding"),
                ("= hessian_sliding", "hessian_sliding"),
                ("+ contact changes", "contact_changes"), ("= incremental", "incremental"))
        for label, row in rows:
            table.add_row(label, *(_fmt(parts[key][row], 4) for key in MODULI))
        console.print(table)

    notes = []
    if "hessian" in result:
        h = result["hessian"]
        notes.append(f"hessian: exact linear response, contacts kept; prestress term "
                     f"{_fmt(h.get('prestress_fraction'), 3)} of kn, {h.get('zero_modes')} zero "
                     f"modes removed ({result['rattlers']} rattlers), solver {h.get('solver')}")
    for variant in slides:
        for experiment, row in result[variant].items():
            if isinstance(row, dict) and not row["consistent"]:
                notes.append(f"{variant}: the contact states of experiment {experiment} did not "
                             f"become consistent in {row['iterations']} solves")
    for variant in steps:
        for experiment, row in result[variant].items():
            if isinstance(row, dict) and not row["converged"]:
                notes.append(f"{variant}: the relaxation of experiment {experiment} did not "
                             "converge; its values are unreliable")
    if result.get("incremental_central", {}).get("converged") is False:
        notes.append("incremental_central: a relaxation did not converge")
    if not result["reference_converged"]:
        notes.append("the reference relaxation did not converge: every value is unreliable")
    for variant in variants:
        notes.append(f"{variant}: {VARIANT_LABELS[variant]}; {VARIANT_DEFINITIONS[variant]}")
    if steps or slides:
        notes.append("exp.: experiment I (d eps_v) or II (d gamma) with the step (M2) or the "
                     "direction (M3); open, close: touching pairs lost and gained in the step "
                     "(JSON opened, closed); slide: at the Coulomb cap after the step (M2, at_cap) "
                     "or sliding in the tangent (M3, sliding_contacts); new: sliding after the "
                     "step, not at the cap before (started_sliding); ok: relaxation converged "
                     "(M2), contact states consistent (M3)")
    notes.append("E, A = -dP/d eps_v, -dtau/d eps_v (experiment I); G, A' = -dtau/d gamma, "
                 "-dP/d gamma (experiment II); A - A' = tau with prestress (conventions.py); "
                 "loading: d eps_v < 0, d gamma along gamma; docs/probe.md defines every variant")
    for note in notes:
        _print(f"note: {note}")


@app.command("probe")
@handle_errors
def probe_cmd(
    checkpoint: Annotated[Path, typer.Argument(help="granmod checkpoint (.h5)", dir_okay=False)],
    mode: Annotated[Mode, typer.Option(
        "--mode", help="deps: E, A from d eps_v; dgamma: G, A' from d gamma; both; full: every "
                       "component C_ijkl by each method (docs/probe.md)")],
    method: Annotated[Method, typer.Option(help="method, or all")] = Method("all"),
    variant: Annotated[Optional[list[Variant]], typer.Option(
        metavar="<variant>", help="run only these variants (repeat the option); default: every variant of the "
             "methods")] = None,
    step: Annotated[float, typer.Option(
        help="strain step of the one-sided loading and unloading tests, 0 < step < 0.01")
    ] = DEFAULT_STEP,
    substeps: Annotated[int, typer.Option(
        min=1, help="the step is applied in this many equal parts, each relaxed (quasi-static)")
    ] = DEFAULT_SUBSTEPS,
    relax: Annotated[Relax, typer.Option(
        help="relaxation of the one-sided tests: FIRE, or damped MD")] = Relax("fire"),
    md_damping: Annotated[float, typer.Option(
        help="background damping of --relax md, in units of sqrt(k/m_min) (k: kn, or the "
             "stiffest Hertz-Mindlin contact's (3/2) kn sqrt(R_eff d))")] = DEFAULT_MD_DAMPING,
    delta: Annotated[float, typer.Option(
        help="strain increment of the central differences (incremental_central), "
             "0 < delta < 0.01")] = DEFAULT_DELTA,
    cap_tol: Annotated[float, typer.Option(
        help="a contact with |f_t| >= (1 - cap_tol) mu f_n is at the Coulomb cap, "
             "0 <= cap_tol < 1")] = DEFAULT_CAP_TOL,
    ftol: Annotated[float, typer.Option(
        help="FIRE tolerance of the reference state and the tests")] = DEFAULT_FTOL,
    snapshot: Annotated[Optional[str], typer.Option(
        help="probe the stored state of this key (e.g. 000010, or end; `granmod inspect` lists "
             "them) instead of the end state")] = None,
    at: Annotated[Optional[str], typer.Option(
        help="probe the stored state nearest these strains, 'eps_v,gamma' (e.g. "
             "--at=-0.04,0.02)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    threads: Annotated[int, typer.Option("--threads", min=1, help="threads of the relaxations")] = 1,
):
    """Elastic moduli of a checkpoint's state: fabric (paper's and exact l), incremental strain
    tests (loading, unloading, central), Hessian (sticking, sliding loading and unloading)."""
    if not (0 < delta < DELTA_MAX):
        raise InputError(f"--delta must be in (0, {DELTA_MAX:g}), got {delta:g}")
    if not (0 < step < DELTA_MAX):
        raise InputError(f"--step must be in (0, {DELTA_MAX:g}), got {step:g}")
    if not (0 <= cap_tol < 1):
        raise InputError(f"--cap-tol must be in [0, 1), got {cap_tol:g}")
    if not (0 < ftol < 1):
        raise InputError(f"--ftol must be in (0, 1), got {ftol:g}")
    if not (0 < md_damping and math.isfinite(md_damping)):
        raise InputError(f"--md-damping must be > 0, got {md_damping:g}")
    methods = list(METHODS) if method.value == "all" else [method.value]
    chosen = None
    if variant:
        chosen = [v.value for v in variant]
        stray = [v for v in chosen if VARIANT_METHOD[v] not in methods]
        if stray:
            raise InputError(f"--variant {stray[0]} is not a variant of --method {method.value} "
                             f"({', '.join(v for m in methods for v in VARIANTS[m])})")
    if snapshot is not None and at is not None:
        raise InputError("choose one of --snapshot and --at")
    from ..moduli.probe import probe_checkpoint, variants_of
    from .cmd_io import parse_strain

    result = probe_checkpoint(checkpoint, mode.value, methods, delta, ftol, threads, step=step,
                              substeps=substeps, relax=relax.value, cap_tol=cap_tol,
                              md_damping=md_damping, variants=chosen, snapshot=snapshot,
                              at=parse_strain(at) if at is not None else None)
    if as_json:
        typer.echo(json.dumps(jsonable(result)))
    elif mode.value == "full":
        _render_full(result)
    else:
        _render(result, variants_of(methods, chosen))
