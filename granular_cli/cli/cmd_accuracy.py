"""``granmod bench accuracy``: error against run time of the settings that trade one for the other
(granular_cli/bench_accuracy.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from .app import bench_app, console, err_console, fail, handle_errors


def _g(value, digits: int = 2) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}g}"


def _say(text: str):
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def _row(p: dict, columns: list[str]) -> list[str]:
    e = p.get("errors", {})
    mark = ("front" if p.get("on_front") else "") + (" (default)" if p.get("default") else "")
    cells = [p["parameter"], f"{p['value']:g}", _g(p.get("seconds"), 3)]
    cells += [_g(e.get(c)) for c in columns]
    cells += [_g(p.get("error")), mark.strip() or p.get("status", "") if p.get("status") != "ok" or mark
              else ""]
    return cells


def render(res: dict):
    ref = res["reference"]
    r = ref["settings"]
    _say(f"accuracy against run time: N = {res['n']}, quickstart packing (seed {res['seed']}), "
         f"compress to eps_v = {res['protocol']['eps_v']:g}, shear to gamma = "
         f"{res['protocol']['gamma']:g}")
    _say(f"reference: ftol {r['ftol']:g}, step {r['step']:g}, dt_max {r['dt_max']:g}, probe delta "
         f"{r['probe_delta']:g}, probe ftol {r['probe_ftol']:g}; path {ref['path_seconds']:.2f} s, "
         f"probe {ref['probe_seconds']:.3f} s")
    _say(f"  method 2: E = {ref['M2']['E']:.5g}, G = {ref['M2']['G']:.5g}, A = {ref['M2']['A']:.5g}"
         f"   method 3: E = {ref['M3']['E']:.5g}, G = {ref['M3']['G']:.5g}, A = {ref['M3']['A']:.5g}"
         f"   end P = {ref['end']['P']:.4g}, tau = {ref['end']['tau']:.4g}")
    cols = ["E", "G", "A", "path_P", "path_tau", "E_M3", "G_M3"]
    table = Table(title="relative error against the reference (path settings: the path's time, "
                        "default probe; probe settings: the probe's time, reference end state)")
    for c in ("parameter", "value", "seconds", *cols, "error", ""):
        table.add_column(c, justify="left" if c in ("parameter", "") else "right")
    for rep in res["replicates"]:
        table.add_row(*_row(dict(rep, parameter="replicate dt_max", on_front=False), cols))
    for p in res["points"]:
        table.add_row(*_row(p, cols))
    console.print(table)
    _say(f"reproducibility floor (reference rerun with another dt_max): error {_g(res['floor'])}")
    sizes = [s for s in res["sizes"] if s.get("status") == "ok"]
    if sizes:
        table = Table(title=f"finite size: default protocol at each N, against N = "
                            f"{sizes[0].get('reference_n')} (one packing each: sample-to-sample "
                            f"scatter included)")
        size_cols = ["fabric_E_per_zphi", "fabric_G_per_zphi", "E", "G"]
        for c in ("N", "seconds", "E/(z phi) fab", "G/(z phi) fab", "E M2", "G M2", "E", "G",
                  "error"):
            table.add_column(c, justify="right")
        for s in sizes:
            e = s.get("errors", {})
            table.add_row(str(s["value"]), _g(s["seconds"], 3),
                          _g(s["end"]["fabric_E_per_zphi"], 4), _g(s["end"]["fabric_G_per_zphi"], 4),
                          _g(s["M2"]["E"], 4), _g(s["M2"]["G"], 4),
                          *[_g(e.get(c)) for c in size_cols[2:]], _g(s.get("error")))
        console.print(table)
    front = ", ".join(f"{p['parameter']} = {p['value']:g}" for p in res["pareto"] if p["group"] != "n")
    _say(f"Pareto front (per group: path, probe): {front}")
    on = ", ".join(f"{k} {'on' if v else 'OFF'}" for k, v in res["defaults_on_front"].items())
    _say(f"defaults: {on}")
    for rec in res["recommendations"]:
        _say(f"recommend {rec['parameter']} = {rec['recommended']:g} instead of {rec['default']:g}: "
             f"error {_g(rec['error'])} vs {_g(rec['default_error'])} in {rec['seconds']:.3g} s "
             f"vs {rec['default_seconds']:.3g} s" + ("" if rec["clearly"] else " (marginal)"))
    _say(f"wrote {Path(res['out']) / 'accuracy.json'} and {Path(res['out']) / 'accuracy.png'} "
         f"({res['seconds_total']:.0f} s in all)")


@bench_app.command("accuracy")
@handle_errors
def accuracy_cmd(
    n: Annotated[int, typer.Option(help="Number of disks of the fixed packing.")] = 400,
    quick: Annotated[bool, typer.Option(
        "--quick", help="A small version (N = 100, three values per setting, N in 50, 100).")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as one JSON object.")] = False,
    out: Annotated[Path, typer.Option(
        help="Directory of accuracy.json, accuracy.png and the cached packings (n<N>/).")]
        = Path("bench/accuracy-run"),
):
    """Wall time against relative error of the moduli and the stress path for the FIRE
    tolerance, strain step, dt_max, probe delta and probe tolerance, and the finite-size error
    against N; marks the Pareto front."""
    from ..bench_accuracy import run_accuracy

    if n < 20:
        fail("--n must be >= 20")
    progress = (lambda text: err_console.print(text, markup=False)) if not as_json else None
    res = run_accuracy(n=n, quick=quick, out=out, progress=progress)
    if as_json:
        typer.echo(json.dumps(res))
        return
    render(res)
