"""``granmod bench md | scale | hessian | path | paper | cd``: engine throughput, compile time
and memory; method 3 and the quasi-static path at scale; the paper protocol's stage times; the
contact-dynamics generator."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from .app import bench_app, fail


def _say(text: str):
    typer.echo(text)


def _check_kernels(kernels: str):
    if kernels not in ("auto", "parallel"):
        fail(f"--kernels must be auto or parallel, got {kernels!r}")


def _mode(res: dict) -> str:
    """Which kernels ran: serial, parallel, or what the timing chose and from what."""
    if not res["parallel"]:
        return "serial"
    md = res["thread_choice"].get("md")
    if not md or "parallel_s_per_step" not in md or "serial_s_per_step" not in md:
        return "parallel" if res["thread_choice"].get("chosen") == "parallel" else "serial"
    return (f"timed: serial {1e3 * md['serial_s_per_step']:.3g} ms/step, parallel "
            f"{1e3 * md['parallel_s_per_step']:.3g} ms/step -> {md['chosen']}")


@bench_app.command("md")
def md_cmd(
    n: Annotated[int, typer.Option(help="Number of disks.")] = 3000,
    steps: Annotated[int, typer.Option(help="Velocity-Verlet steps per repeat.")] = 20000,
    threads: Annotated[int, typer.Option(
        help="Threads; the parallel kernels run when > 1 and n >= PARALLEL_MIN_PARTICLES.")] = 1,
    repeats: Annotated[int, typer.Option(help="Timed repeats; the median is reported.")] = 3,
    seed: Annotated[int, typer.Option(help="Seed of the packing and velocities.")] = 0,
    compile_: Annotated[bool, typer.Option(
        "--compile/--no-compile",
        help="Also time the compilation in fresh processes (cold and warm numba cache).")] = True,
    sort: Annotated[bool, typer.Option(
        "--sort/--no-sort", help="Relabel the disks in spatial (cell) order first, as LAMMPS "
        "sorts its atoms; the default keeps random_packing's random order.")] = False,
    kernels: Annotated[str, typer.Option(
        help="auto: time the serial and parallel kernels on the run's first steps and keep the "
             "faster (what every run does); parallel: the parallel kernels throughout.")] = "auto",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Particle-steps per second of MD on a dense frictional packing (the LAMMPS reference system)."""
    if n < 2 or steps < 1 or repeats < 1 or threads < 1:
        fail("--n must be >= 2, --steps, --repeats and --threads >= 1")
    _check_kernels(kernels)
    from ..bench.md import bench_md

    res = bench_md(n=n, steps=steps, threads=threads, repeats=repeats, seed=seed,
                   compile=compile_, sort=sort, kernels=kernels)
    if as_json:
        typer.echo(json.dumps(res))
        return
    mode = _mode(res)
    _say(f"MD  n = {n}  steps = {steps}  threads = {threads} ({mode})  dt = {res['dt']:.6g}  "
         f"pairs/particle = {res['pairs_per_particle']:.3g}  contacts/particle = "
         f"{res['contacts_per_particle']:.3g}" + ("  (disks in spatial order)" if sort else ""))
    _say(f"  {res['particle_steps_per_s']:.4g} particle-steps/s   "
         f"{res['ns_per_particle_step']:.2f} ns/particle-step   (median of {repeats}: "
         + ", ".join(f"{x:.2f}" for x in res["all_ns_per_particle_step"]) + ")")
    _say(f"  neighbour-list rebuilds: {res['rebuilds']}   other load on the machine meanwhile: "
         f"{100 * res['background_load']:.0f}% of its CPUs")
    if res["compile_s"] is not None:
        c = res["compile"]
        for label in ("cold", "warm"):
            d = c[label]
            _say(f"  compile ({label} cache): {d['compile_s']:.2f} s   (import {d['import_s']:.2f} s, "
                 f"first call {d['first_call_s']:.2f} s, warm call {d['warm_call_s']:.3f} s, "
                 f"n = {c['probe_n']})")


@bench_app.command("scale")
def scale_cmd(
    n: Annotated[int, typer.Option(help="Number of disks (rounded to k*k copies of a tile).")] = 100_000,
    steps: Annotated[int, typer.Option(help="Velocity-Verlet steps.")] = 100,
    threads: Annotated[int, typer.Option(help="Threads.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the packing and velocities.")] = 0,
    sort: Annotated[bool, typer.Option("--sort/--no-sort",
                                       help="Relabel the disks in spatial order first (the "
                                            "packings are made in it already).")] = False,
    reference_n: Annotated[int, typer.Option(
        help="Also run the same particle-steps at this N in the same run, for the ratio (0: "
             "none).")] = 3000,
    busy: Annotated[bool, typer.Option("--busy", help="With a busy loop on another core "
                                                      "meanwhile.")] = False,
    shuffle: Annotated[bool, typer.Option("--shuffle", help="Put the disks in random order "
                                          "first (as a file may hold them).")] = False,
    resort: Annotated[str, typer.Option(help="Re-sort the disks along space during the run: "
                                        "on, off or auto (the [run] resort setting).")] = "off",
    pairs: Annotated[int, typer.Option(
        help="Alternate this many (reference, large) runs; medians and the median ratio.")] = 1,
    kernels: Annotated[str, typer.Option(
        help="auto: time the serial and parallel kernels on the run's first steps and keep the "
             "faster (what every run does); parallel: the parallel kernels throughout.")] = "auto",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Wall time, ns per particle-step and peak memory of a short MD run of a large packing,
    against a small one in the same run."""
    if n < 2 or steps < 1 or threads < 1 or pairs < 1:
        fail("--n must be >= 2, --steps, --threads and --pairs >= 1")
    choices = {"on": True, "off": False, "auto": "auto"}
    if resort not in choices:
        fail(f"--resort must be on, off or auto, got {resort!r}")
    _check_kernels(kernels)
    from ..bench.md import bench_scale

    res = bench_scale(n=n, steps=steps, threads=threads, seed=seed, sort=sort,
                      reference_n=reference_n or None, busy=busy, shuffle=shuffle,
                      resort=choices[resort], kernels=kernels, pairs=pairs)
    if as_json:
        typer.echo(json.dumps(res))
        return
    _say(f"MD  n = {res['n']}  steps = {steps}  threads = {threads} ({_mode(res)}): "
         f"{res['seconds']:.2f} s  "
         f"{res['ns_per_particle_step']:.2f} ns/particle-step  rebuilds {res['rebuilds']}  "
         f"re-sorts {res['resorts']}")
    ref = res.get("reference")
    if ref:
        ratios = ", ".join(f"{r:.2f}" for r in res["all_ratios"])
        _say(f"  n = {ref['n']} in the same run: {ref['ns_per_particle_step']:.2f} ns/particle-step;"
             f" ratio {res['ratio_to_reference']:.2f}"
             + (f" (median of {pairs} alternated pairs: {ratios})" if pairs > 1 else ""))
    _say(f"  peak RSS {res['peak_rss_mb']:.0f} MB (after start-up and compilation "
         f"{res['rss_before_mb']:.0f} MB); preparation {res['prepare_s']:.1f} s; other load "
         f"{100 * res['background_load']:.0f}% of the CPUs" + (" (with a busy loop)" if busy else ""))


def _load(res: dict) -> str:
    return f"other load on the machine meanwhile {100 * res['background_load']:.0f}% of its CPUs"


@bench_app.command("hessian", short_help="Time and peak memory of method 3 (sticking, sliding)")
def hessian_cmd(
    n: Annotated[int, typer.Option(help="Number of disks (rounded to k*k copies of a tile).")] = 3000,
    sliding: Annotated[bool, typer.Option(
        "--sliding/--no-sliding",
        help="Also time the sliding variant (experiment II, loading; the consistency "
             "iteration included).")] = False,
    solver: Annotated[str, typer.Option(
        help="auto (direct up to DIRECT_MAX_DOFS unknowns, iterative above), direct, "
             "iterative, or both (each, with their differences).")] = "auto",
    repeats: Annotated[int, typer.Option(help="Timed calls per variant; medians reported.")] = 3,
    seed: Annotated[int, typer.Option(help="Seed of the packing.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Wall and CPU time and peak memory of method 3 (the exact linear response) on a jammed,
    slightly sheared packing of about N disks, by the direct or the iterative solver."""
    from ..bench.hessian import SOLVER_CHOICES

    if n < 20 or repeats < 1:
        fail("--n must be >= 20 and --repeats >= 1")
    if solver not in SOLVER_CHOICES:
        fail(f"--solver must be one of {', '.join(SOLVER_CHOICES)}, got {solver!r}")
    from ..bench.hessian import bench_hessian

    res = bench_hessian(n, sliding=sliding, solver=solver, repeats=repeats, seed=seed)
    if as_json:
        typer.echo(json.dumps(res))
        return
    _say(f"method 3  n = {res['n']}  contacts = {res['contacts']}  rattlers = {res['rattlers']}"
         f"  P = {res['P']:.4g}  z = {res['z']:.3f}  (packing made in "
         f"{res['prepare_wall_s']:.1f} s)")
    for r in res["runs"]:
        extra = (f", {r['solves']} solves, {r['sliding_contacts']} of {r['candidates']} "
                 f"candidates sliding" if r["variant"] == "slide" else "")
        _say(f"  {r['variant']:5s} {r['solver_requested']:9s} -> {r['solver']:17s} "
             f"{r['unknowns']} unknowns: CPU {r['cpu_s']:.2f} s, wall {r['wall_s']:.2f} s "
             f"(median of {res['repeats']}), peak RSS {r['peak_rss_mb']:.0f} MB (before "
             f"{r['rss_before_mb']:.0f} MB), Krylov iterations {r['krylov_iterations']}{extra}")
    for variant, d in res.get("differences", {}).items():
        worst = max(d["moduli"].values())
        _say(f"  {variant}: direct vs iterative, field {d['field']:.2e}, moduli {worst:.2e} "
             f"(largest relative difference), same contact states: {d['same_states']}")
    _say("  " + _load(res))


@bench_app.command("path", short_help="FIRE iterations and time per quasi-static step, by N")
def path_cmd(
    n: Annotated[list[int], typer.Option(
        help="Number of disks; repeat the option for several sizes (the cost laws are fitted "
             "over them).")] = [1000],  # noqa: B006 (typer needs a list default)
    steps: Annotated[int, typer.Option(help="Compression steps of d eps_v = 1e-3.")] = 5,
    seed: Annotated[int, typer.Option(help="Seed of the packing.")] = 0,
    threads: Annotated[int, typer.Option(help="Threads of the engine.")] = 1,
    record: Annotated[bool, typer.Option(
        "--record/--no-record", help="Also time each step's record (observables and method 1), "
        "as the path stages take it.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """FIRE iterations, wall and CPU time per d eps_v = 1e-3 step to the path stages' ftol = 1e-6
    on a jammed packing of about N disks; with several --n, the fitted laws iterations ~ N^a and
    time ~ N^b."""
    if not n or min(n) < 20 or steps < 1 or threads < 1:
        fail("--n must be >= 20, --steps and --threads >= 1")
    from ..bench.path import bench_path_sizes

    res = bench_path_sizes(sorted(n), steps=steps, seed=seed, threads=threads, record=record)
    if as_json:
        typer.echo(json.dumps(res))
        return
    for r in res["runs"]:
        rec = (f", record {r['record_cpu_s']:.3f} s CPU" if r["record_cpu_s"] is not None else "")
        _say(f"path  n = {r['n']}  P = {r['P']:.4g}  z = {r['z']:.3f}: {r['iterations']:.0f} FIRE "
             f"iterations per step, CPU {r['relax_cpu_s']:.3f} s, wall {r['relax_wall_s']:.3f} s "
             f"(medians of {r['steps']}){rec}; {r['ns_per_particle_iteration']:.0f} ns per "
             f"particle-iteration; {_load(r)}")
    for name, f in res.get("fit", {}).items():
        err = f"+- {f['error']:.2f}" if f["error"] is not None else ""
        _say(f"  {name} ~ N^{f['exponent']:.2f} {err}")


@bench_app.command("paper", short_help="The paper protocol end to end, with its stage times")
def paper_cmd(
    experiment: Annotated[str | None, typer.Option(
        help="Experiment file (default examples/shaebani2011.toml).")] = None,
    n: Annotated[int | None, typer.Option(help="Replace the system's number of disks.")] = None,
    quick: Annotated[bool, typer.Option(
        "--quick", help="Probe methods 1 and 3 only (method 2's tests are most of a probe).")
    ] = False,
    threads: Annotated[int | None, typer.Option(help="Threads (default: the experiment's).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Run the paper protocol (or another experiment) through the pipeline into a temporary
    folder and report every stage's wall time (the checkpoints' progress/wall_seconds) and CPU
    time."""
    if n is not None and n < 20:
        fail("--n must be >= 20")
    from ..bench.path import PAPER_EXPERIMENT, bench_paper

    res = bench_paper(experiment or PAPER_EXPERIMENT, n=n, quick=quick, threads=threads)
    if as_json:
        typer.echo(json.dumps(res))
        return
    _say(f"{res['experiment']}  n = {res['n']}" + ("  (quick: methods 1 and 3)" if quick else ""))
    for s in res["stages"]:
        _say(f"  {s['index']}-{s['type']:9s} wall {s['checkpoint_wall_s']:8.2f} s   CPU "
             f"{s['cpu_s']:8.2f} s")
    _say(f"  total wall {res['total_wall_s']:.1f} s, CPU {res['total_cpu_s']:.1f} s, peak RSS "
         f"{res['peak_rss_mb']:.0f} MB; {_load(res)}")


@bench_app.command("cd", short_help="The contact-dynamics generator on the paper's packing")
def cd_cmd(
    n: Annotated[int, typer.Option(help="Number of disks (radii uniform in [0.95, 1.05]).")] = 3000,
    mu: Annotated[list[float], typer.Option(help="Friction of the generation; repeatable "
                                            "(default 1 and 0).")] = None,
    repeats: Annotated[int, typer.Option(help="Packings per mu (same seed); medians reported.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the radii and the dilute start.")] = 1,
    compile_probe: Annotated[bool, typer.Option(
        "--compile/--no-compile", help="Also measure the cold and warm compile time.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Wall and CPU time, time steps and Gauss-Seidel sweeps of generate's contact-dynamics
    method from a dilute start to the jammed rigid packing, with the packing's numbers."""
    mus = mu or [1.0, 0.0]
    if n < 16 or repeats < 1:
        fail("--n must be >= 16 and --repeats >= 1")
    if any(not (m >= 0 and m < float("inf")) for m in mus):
        fail(f"--mu must be finite and >= 0, got {mus}")
    from ..bench.cd import bench_cd

    res = bench_cd(n, mus, repeats=repeats, seed=seed, compile=compile_probe)
    if as_json:
        typer.echo(json.dumps(res))
        return
    if "compile" in res:
        c = res["compile"]
        _say(f"compile: cold {c['cold']['compile_s']:.1f} s (process {c['cold']['process_s']:.1f} s), "
             f"warm {c['warm']['compile_s']:.2f} s (process {c['warm']['process_s']:.1f} s)")
    for m, r in res["runs"].items():
        _say(f"N = {n}, mu = {m}: {r['status']} in {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU "
             f"(median of {repeats}), {r['steps']} steps, {r['gs_sweeps']} Gauss-Seidel sweeps "
             f"(polish from step {r['polish_step']}), phi_J = {r['phi_J']:.4f}, z = {r['z']:.3f}, "
             f"z_nr = {r['z_nonrattler']:.3f}, rattlers {r['rattlers']}, |<cos 2a>| = "
             f"{r['abs_cos2']:.4f}, |psi6| = {r['psi6']:.3f} (local {r['psi6_local']:.3f}), "
             f"force residual {r['force_residual']:.2g}, overlap {r['max_overlap']:.2g} d, "
             f"soft P/kn {r['soft_P_over_kn']:.2g}; " + _load(r))
    _say(f"load average before {res['loadavg_before']:.2f}, after {res['loadavg_after']:.2f} "
         f"({res['cpu_count']} CPUs)")
