"""Engine benchmarks: MD throughput, compile time and memory at scale (``granmod bench md|scale``).

The system is the one of the LAMMPS reference (shared/data/lammps/in.prep): disks with radii
uniform in [0.95, 1.05] at phi = 0.85, masses pi a^2, Hookean springs with Coulomb friction
(kn = 1, kt = 0.5, mu = 1), viscous damping gamma_n = 0.5, gamma_t = 0.25 (rates multiplying
m_eff v, LAMMPS's gran/hooke/history convention), dt = 0.02 sqrt(m_min / kn), skin 0.3.

The packing is prepared (not timed) by a short FIRE relaxation of ``random_packing(n, 0.85)``
(``packing.relaxed_packing``);
the disks then get small random velocities and the MD starts without tangential history (as a
LAMMPS data file would), so that the same start can be handed to LAMMPS.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..packing import random_packing, relaxed_packing, spatial_order, tiled_packing
from ..simulation import PARALLEL_MIN_PARTICLES, Simulation
from ..state import ContactLaw, State
from .machine import MachineLoad, busy_core, status_mb

LAW = ContactLaw(kn=1.0, kt=0.5, mu=1.0, gamma_n=0.5, gamma_t=0.25)
SKIN = 0.3
PHI = 0.85
LAMMPS_DT_FRACTION = 0.02  # dt in units of sqrt(m_min / kn), as in the LAMMPS reference
RELAX_ITER = 2000  # enough to remove the random overlaps (P settles near LAMMPS's 0.032-0.04)
VELOCITY = 0.01  # standard deviation of each velocity component (about 2 kT/m with T = 1e-4)


def md_dt(state: State, law: ContactLaw = LAW) -> float:
    return LAMMPS_DT_FRACTION * math.sqrt(float(state.masses.min()) / law.kn)


def prepare_packing(n: int, seed: int = 0, relax_iter: int = RELAX_ITER) -> State:
    """The benchmark start: a FIRE-relaxed random packing with random velocities, no history."""
    return relaxed_packing(n, LAW, PHI, seed=seed, ftol=1e-4, max_iter=relax_iter, skin=SKIN,
                           velocity=VELOCITY)


def large_packing(n: int, seed: int = 0, tile: int = 2500) -> State:
    """About ``n`` disks: a prepared packing of about ``tile`` disks repeated k x k times, with
    new random velocities."""
    k = max(1, round(math.sqrt(n / tile)))
    base = prepare_packing(max(2, round(n / (k * k))), seed=seed)
    return tiled_packing(base, k, velocity=VELOCITY, seed=seed + 2)


def _timed_md(state: State, steps: int, threads: int, resort: bool | str = False,
              kernels: str = "auto"):
    sim = Simulation(state.copy(), LAW, skin=SKIN, threads=threads, resort=resort,
                     kernels=kernels)
    dt = md_dt(state)
    t0 = time.perf_counter()
    rebuilds = sim.run_md(steps, dt)
    return time.perf_counter() - t0, rebuilds, sim


def md_throughput(state: State, steps: int, threads: int = 1, repeats: int = 3,
                  kernels: str = "auto") -> dict:
    """Time ``run_md(steps)`` from the same start ``repeats`` times (after a warm-up run)."""
    # compiles or loads the kernels (both, with threads)
    _timed_md(state, min(steps, 20), threads, kernels="parallel")
    with MachineLoad() as load:
        runs = [_timed_md(state, steps, threads, kernels=kernels) for _ in range(repeats)]
    seconds = [r[0] for r in runs]
    t = statistics.median(seconds)
    n = state.n
    sim = runs[-1][2]
    return {
        "n": n, "steps": steps, "threads": threads, "parallel": sim.parallel,
        "kernels": kernels, "repeats": repeats,
        "particle_steps_per_s": n * steps / t,
        "ns_per_particle_step": 1e9 * t / (n * steps),
        "seconds": t,
        "rebuilds": runs[-1][1],
        "all_seconds": seconds,
        "all_ns_per_particle_step": [1e9 * s / (n * steps) for s in seconds],
        "all_rebuilds": [r[1] for r in runs],
        "pairs_per_particle": len(sim.nlist.nbr) / n,
        "contacts_per_particle": sim.contacts().count / n,
        "thread_choice": sim.thread_choice,
        "dt": md_dt(state),
        "background_load": load.fraction,
    }


# Run in a fresh interpreter: the first call compiles (empty cache) or loads (warm cache) every
# kernel the benchmark uses; the second, identical call is warm. Prints one JSON line.
_PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
from granular_cli.bench import md as benchmarks
t1 = time.perf_counter()
first = benchmarks._probe_call(int(sys.argv[1]), int(sys.argv[2]))
second = benchmarks._probe_call(int(sys.argv[1]), int(sys.argv[2]))
print(json.dumps({"import_s": t1 - t0, "first_call_s": first, "warm_call_s": second}))
"""


def _probe_call(n: int, threads: int) -> float:
    """The kernels of one benchmark (list build, FIRE, MD) on a small system: wall time. With
    threads, the parallel kernels (their calls here are too short for a run to try them)."""
    state = random_packing(n, PHI, seed=0)
    t0 = time.perf_counter()
    sim = Simulation(state, LAW, skin=SKIN, threads=threads,
                     kernels="parallel" if threads > 1 else "auto")
    sim.relax(ftol=1e-4, max_iter=30)
    sim.run_md(30, md_dt(state))
    return time.perf_counter() - t0


def compile_time(threads: int = 1, cache_dir: str | None = None) -> dict:
    """Compile cost in fresh processes: ``cold`` with an empty numba cache, then ``warm`` with
    the cache the cold run left. ``compile_s`` is the first call minus a warm call; the
    start-up cost a user sees is ``import_s + first_call_s``."""
    n = PARALLEL_MIN_PARTICLES if threads > 1 else 300
    out = {"probe_n": n}
    with tempfile.TemporaryDirectory(prefix="granmod-numba-") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir or tmp)
        for label in ("cold", "warm"):
            proc = subprocess.run([sys.executable, "-c", _PROBE, str(n), str(threads)], env=env,
                                  capture_output=True, text=True, timeout=1800)
            if proc.returncode != 0:
                raise RuntimeError(f"compile probe failed ({proc.returncode}): {proc.stderr[-2000:]}")
            res = json.loads(proc.stdout.strip().splitlines()[-1])
            res["compile_s"] = res["first_call_s"] - res["warm_call_s"]
            res["startup_s"] = res["import_s"] + res["first_call_s"]
            out[label] = res
    return out


def bench_md(n: int = 3000, steps: int = 20000, threads: int = 1, repeats: int = 3,
             seed: int = 0, compile: bool = True, sort: bool = False,
             kernels: str = "auto") -> dict:
    """``granmod bench md``: throughput of velocity Verlet on the reference system (with the
    disks relabelled by ``spatial_order`` if ``sort``; ``kernels`` as Simulation's: "auto"
    times and chooses, "parallel" measures the parallel kernels themselves)."""
    state = prepare_packing(n, seed=seed)
    if sort:
        state = spatial_order(state)
    result = md_throughput(state, steps, threads=threads, repeats=repeats, kernels=kernels)
    result["sorted"] = sort
    if compile:
        ct = compile_time(threads)
        result["compile_s"] = {"cold": ct["cold"]["compile_s"], "warm": ct["warm"]["compile_s"]}
        result["compile"] = ct
    else:
        result["compile_s"] = None
    return result


def shuffled(state: State, seed: int = 0) -> State:
    """The packing with its disks in random order (a file written by another program): the
    user's ids are this order."""
    out = state.permuted(np.random.default_rng(seed).permutation(state.n))
    out.ids = np.arange(state.n)
    return out


def bench_scale(n: int, steps: int = 100, threads: int = 1, seed: int = 0,
                sort: bool = False, reference_n: int | None = 3000, busy: bool = False,
                shuffle: bool = False, resort: bool | str = False,
                kernels: str = "auto", pairs: int = 1) -> dict:
    """``granmod bench scale``: wall and CPU time, throughput and peak RSS of a short run at large
    n, and (``reference_n``) of the same number of particle-steps at a small n in the same run,
    so that the cost of size is one ratio. ``pairs``: that many (reference, large) runs,
    alternated; times are medians and the ratio the median of the pairs' ratios, steadier on a
    machine whose speed drifts. ``busy``: with a busy loop on another core meanwhile (the
    shared node a sweep runs on). ``shuffle``: the disks in random order first (as a file may
    hold them); ``resort``, ``kernels``: the Simulation's settings (relabel.py, threads.py; the
    re-sorts and the timed blocks are counted)."""
    _, _, warm = _timed_md(prepare_packing(300, seed=seed, relax_iter=50), 5, 1)  # compile
    warm.resort_now()  # ... the re-sort's kernels too, before measuring
    if threads > 1:
        _timed_md(prepare_packing(PARALLEL_MIN_PARTICLES, seed=seed, relax_iter=50), 5, threads,
                  kernels="parallel")
    rss_base = status_mb("VmRSS")
    t0 = time.perf_counter()
    state = large_packing(n, seed=seed)
    if shuffle:
        state = shuffled(state, seed)
    if sort:
        state = spatial_order(state)
    t_prep = time.perf_counter() - t0
    small = None
    if reference_n:
        small = prepare_packing(reference_n, seed=seed)
        if shuffle:
            small = shuffled(small, seed)
        small_steps = max(1, round(steps * state.n / small.n))
    ref_runs, runs = [], []
    with busy_core(busy):
        for _ in range(pairs):
            if small is not None:
                with MachineLoad() as load_ref:
                    c0 = time.process_time()
                    sec_ref, _, sim_ref = _timed_md(small, small_steps, threads, resort, kernels)
                    cpu_ref = time.process_time() - c0
                ref_choice = sim_ref.thread_choice
                ref_runs.append((sec_ref, cpu_ref, load_ref.fraction))
                del sim_ref  # one simulation alive at a time: the peak RSS is one run's
            sim = None
            with MachineLoad() as load:
                c0 = time.process_time()
                seconds, rebuilds, sim = _timed_md(state, steps, threads, resort, kernels)
                cpu = time.process_time() - c0
            runs.append((seconds, cpu, rebuilds, load.fraction))
    reference = None
    if ref_runs:
        ns_ref = [1e9 * r[0] / (small.n * small_steps) for r in ref_runs]
        reference = {"n": small.n, "steps": small_steps,
                     "ns_per_particle_step": statistics.median(ns_ref),
                     "all_ns_per_particle_step": ns_ref,
                     "cpu_ns_per_particle_step": statistics.median(
                         1e9 * r[1] / (small.n * small_steps) for r in ref_runs),
                     "thread_choice": ref_choice,
                     "background_load": max(r[2] for r in ref_runs)}
    all_ns = [1e9 * r[0] / (state.n * steps) for r in runs]
    seconds = statistics.median(r[0] for r in runs)
    cpu = statistics.median(r[1] for r in runs)
    rebuilds = runs[-1][2]
    other_load = max(r[3] for r in runs)  # the largest of the pairs
    out = {
        "n": state.n, "steps": steps, "threads": threads, "parallel": sim.parallel,
        "kernels": kernels, "thread_choice": sim.thread_choice,
        "seconds": seconds, "prepare_s": t_prep,
        "ns_per_particle_step": 1e9 * seconds / (state.n * steps),
        "cpu_ns_per_particle_step": 1e9 * cpu / (state.n * steps),
        "particle_steps_per_s": state.n * steps / seconds,
        "rebuilds": rebuilds,
        "peak_rss_mb": status_mb("VmHWM"),
        "rss_before_mb": rss_base,
        "pairs_per_particle": len(sim.nlist.nbr) / state.n,
        "sorted": sort, "busy_loop": busy, "shuffled": shuffle, "resort": resort,
        "resorts": sim.resorts,
        "background_load": other_load,
        "reference": reference,
        "pairs": pairs, "all_ns_per_particle_step": all_ns,
    }
    if reference:
        ratios = [a / b for a, b in zip(all_ns, reference["all_ns_per_particle_step"])]
        out["all_ratios"] = ratios
        out["ratio_to_reference"] = statistics.median(ratios)
    return out
