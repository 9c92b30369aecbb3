"""``analyze``: the recorded series and probe results of the earlier stages as CSV and a quick-look PNG."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from granular_cli.files import write_table_csv
from granular_cli.stages import Stage, StageParams, StageResult


class AnalyzeParams(StageParams):
    type: Literal["analyze"] = "analyze"
    csv: bool = Field(True, description="write <k>-<stage>.csv per earlier stage")
    plot: bool = Field(True, description="write moduli.png: fabric and probed moduli against strain")


def run(state, params: AnalyzeParams, ctx) -> StageResult:
    from granular_cli.checkpoint import load_checkpoint

    written = []
    curves = []
    for path in ctx.previous_paths:
        ck = load_checkpoint(path)
        stem = path.name[: -len(".h5")]
        if params.csv and ck.series:
            out = write_table_csv(ctx.output_dir / f"{stem}.csv", ck.series)
            if out:
                written.append(out.name)
        probe = ck.analysis.get("probe")
        if probe:
            if params.csv:
                written.append(write_table_csv(ctx.output_dir / f"{stem}.csv", probe).name)
            curves.append((stem, "probe", probe))
        elif "fabric_E" in ck.series:
            curves.append((stem, ck.attrs.get("stage", ""), ck.series))
    if params.plot and curves:
        written.append(_plot(ctx.output_dir / "moduli.png", curves).name)
    ctx.message("analyze wrote " + ", ".join(written) if written else "analyze: nothing to write")
    return StageResult(state, {}, {"analyze": {"files": np.array(written, dtype=str)}})


def _plot(path, curves):
    from granular_cli.plotting import new_figure, save_figure

    fig = new_figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    for stem, kind, t in curves:
        if kind == "probe":
            for method in ("fabric", "incremental", "hessian"):
                if f"{method}_E" in t:
                    x = -np.asarray(t["eps_v"]) if np.ptp(t["gamma"]) == 0 else np.asarray(t["gamma"])
                    ax = axes[0] if np.ptp(t["gamma"]) == 0 else axes[1]
                    ax.plot(x, t[f"{method}_E"], "o", label=f"{stem} {method} E")
                    ax.plot(x, t[f"{method}_G"], "^", label=f"{stem} {method} G")
        else:
            shear = kind == "shear"
            x = np.asarray(t["gamma"]) if shear else -np.asarray(t["eps_v"])
            name = stem
            if shear and "gamma_xy" in t and np.ptp(t["gamma_xy"]) > np.ptp(t["gamma"]):
                x, name = np.asarray(t["gamma_xy"]), f"{stem} (against gamma_xy)"  # simple shear
            ax = axes[1] if shear else axes[0]
            ax.plot(x, t["fabric_E"], "-", label=f"{name} fabric E")
            ax.plot(x, t["fabric_G"], "--", label=f"{name} fabric G")
    axes[0].set_xlabel(r"$-\epsilon_v$")
    axes[1].set_xlabel(r"$\gamma$ (simple shear: $\gamma_{xy}$)")
    for ax in axes:
        ax.set_ylabel(r"modulus [$k_n$]")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


stage = Stage("analyze", "CSV of every recorded series and probe table, and a quick-look PNG",
              AnalyzeParams, run, relaxes=False,
              imports=("matplotlib.figure", "matplotlib.backends.backend_agg"))
