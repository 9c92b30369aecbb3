"""``granmod bench skip``: the work a configuration does not need is not done, with times."""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from .app import bench_app, console, handle_errors


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def skip_benchmark(n: int = 3000, steps: int = 2000, repeats: int = 3, seed: int = 0) -> dict:
    """Frictional against frictionless MD, observables per step against none, rerun of an
    unchanged experiment against its first run."""
    from ..config import parse_experiment
    from ..pipeline import Reporter, run_experiment
    from ..simulation import Simulation
    from ..state import ContactLaw, random_packing

    out: dict = {"n": n, "steps": steps, "repeats": repeats}
    # jammed for both laws (relaxed frictionless at phi 0.88), so both runs move alike
    base = random_packing(n, 0.88, seed=seed)
    Simulation(base, ContactLaw(1.0, 0.0, 0.0)).relax(ftol=1e-4, max_iter=5000)
    rng = np.random.default_rng(seed)
    base.velocities[:] = rng.normal(0.0, 1e-3, base.velocities.shape)
    for name, law in (("frictional", ContactLaw(1.0, 0.5, 1.0)), ("frictionless", ContactLaw(1.0, 0.0, 0.0))):
        sim = Simulation(base.copy(), law)
        sim.run_md(10)  # compile / warm up outside the timing
        w0 = sim.state.angular_velocities.copy()
        t = _median_time(lambda: sim.run_md(steps), repeats)
        out[name] = {"ns_per_particle_step": 1e9 * t / (n * steps),
                     "tangential_springs_kept": int(len(sim.spring)),
                     "rotations_integrated": bool(np.any(sim.state.angular_velocities != w0))}
    # observables cost only when asked for: 1 MD step + observables() per record
    sim = Simulation(base.copy(), ContactLaw(1.0, 0.5, 1.0))
    sim.run_md(10)
    k = max(steps // 20, 1)
    t_md = _median_time(lambda: sim.run_md(k), repeats)
    t_obs = _median_time(lambda: [sim.run_md(1) or sim.observables() for _ in range(k)], repeats)
    out["observables"] = {"md_ns_per_particle_step": 1e9 * t_md / (n * k),
                          "md_plus_observables_every_step_ns": 1e9 * t_obs / (n * k),
                          "ratio": t_obs / t_md}
    # hash skip: the same small experiment twice
    toml = f"""
[system]
n = 200
radii = {{ distribution = "bidisperse", a_small = 0.5, size_ratio = 1.4 }}
seed = {seed}
[contact]
kn = 1.0
kt = 0.5
mu = 1.0
[[stages]]
type = "generate"
friction = false
protocol = "quench"
phi_start = 0.8
[[stages]]
type = "compress"
eps_v = -0.01
d_eps = 0.001
"""
    exp = parse_experiment(toml, "<bench skip>")

    class Count(Reporter):
        def __init__(self):
            self.ran = self.skipped = 0

        def stage_done(self, *a):
            self.ran += 1

        def stage_skip(self, *a):
            self.skipped += 1

    with tempfile.TemporaryDirectory() as tmp:
        first, again = Count(), Count()
        t0 = time.perf_counter()
        run_experiment(exp, first, output=Path(tmp))
        t1 = time.perf_counter()
        run_experiment(exp, again, output=Path(tmp))
        t2 = time.perf_counter()
    out["hash_skip"] = {"first_run_s": t1 - t0, "stages_run": first.ran, "rerun_s": t2 - t1,
                        "rerun_stages_run": again.ran, "rerun_stages_skipped": again.skipped}
    return out


@bench_app.command("skip")
@handle_errors
def skip(
    n: Annotated[int, typer.Option(min=2, help="particles of the MD packing")] = 3000,
    steps: Annotated[int, typer.Option(min=10, help="MD steps per timing")] = 2000,
    repeats: Annotated[int, typer.Option(min=1, help="timings per case (median)")] = 3,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
):
    """Show that unneeded work is skipped: no rotations or springs without friction,
    observables only when recorded, no simulation when a rerun is up to date."""
    r = skip_benchmark(n, steps, repeats)
    if as_json:
        typer.echo(json.dumps(r))
        return
    table = Table(title=f"granmod bench skip (N = {n}, median of {repeats})")
    table.add_column("case")
    table.add_column("measured")
    for name in ("frictional", "frictionless"):
        c = r[name]
        table.add_row(f"MD, {name}", f"{c['ns_per_particle_step']:.1f} ns/particle-step, springs kept: "
                      f"{c['tangential_springs_kept']}, rotations integrated: {c['rotations_integrated']}")
    o = r["observables"]
    table.add_row("observables", f"MD alone {o['md_ns_per_particle_step']:.1f} ns/particle-step; with "
                  f"observables() every step {o['md_plus_observables_every_step_ns']:.1f} "
                  f"({o['ratio']:.1f}x): they run only when a stage records")
    h = r["hash_skip"]
    table.add_row("hash skip", f"first run {h['first_run_s']:.2f} s ({h['stages_run']} stages); "
                  f"rerun {h['rerun_s']:.3f} s, {h['rerun_stages_run']} stages run, "
                  f"{h['rerun_stages_skipped']} skipped")
    console.print(table)
