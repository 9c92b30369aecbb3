"""``granmod bench cd``: the contact-dynamics generator, timed on the paper's reference packing.

Radii uniform in [0.95, 1.05] (the paper's), a dilute random start at phi = 0.4 without overlaps,
pressure 1, the generate stage's default settings otherwise. For each mu: the wall and CPU time of
the jamming (median of the repeats, warm numba cache), time steps, Gauss-Seidel sweeps, the status
and the packing's numbers, and the other load on the machine meanwhile. The compile time: a fresh
interpreter with an empty ``NUMBA_CACHE_DIR`` runs a 32-disk packing twice (frictionless and
frictional); ``cold`` = first call - second call, and a second interpreter on the same cache gives
the ``warm`` figure.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from .machine import MachineLoad

PROBE = """
import json, time
import numpy as np
from granular_cli.contact_dynamics import CDParams, dilute_start, jam_contact_dynamics
radii = np.random.default_rng(0).uniform(0.95, 1.05, 32)
st = dilute_start(radii, 0.4, seed=0)
out = {}
for mu in (0.0, 1.0):
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        jam_contact_dynamics(st, CDParams(mu=mu, max_steps=200), analyse=False)
        times.append(time.perf_counter() - t0)
    out[str(mu)] = times
print(json.dumps(out))
"""

ROW_KEYS = ("status", "steps", "gs_sweeps", "gs_unconverged_steps", "polish_step", "list_builds",
            "phi_J", "z", "z_nonrattler", "rattlers", "abs_cos2", "psi6", "psi6_local",
            "force_residual", "velocity", "max_overlap", "max_contact_gap", "soft_P_over_kn")


def compile_time() -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                                  text=True, check=True)
            runs.append((time.perf_counter() - t0, json.loads(proc.stdout.strip().splitlines()[-1])))
    out = {}
    for label, (startup, times) in zip(("cold", "warm"), runs):
        first = sum(t[0] for t in times.values())
        second = sum(t[1] for t in times.values())
        out[label] = {"compile_s": first - second, "process_s": startup}
    return out


def one_packing(n: int, mu: float, seed: int) -> dict:
    from ..contact_dynamics import CDParams, dilute_start, jam_contact_dynamics

    radii = np.random.default_rng(seed).uniform(0.95, 1.05, n)
    start = dilute_start(radii, 0.4, seed=seed)
    with MachineLoad() as load:
        t0, c0 = time.perf_counter(), time.process_time()
        r = jam_contact_dynamics(start, CDParams(mu=mu))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    d = r.diagnostics
    row = {k: d[k] for k in ROW_KEYS}
    row.update(wall_s=wall, cpu_s=cpu, background_load=load.fraction,
               density_fluctuation_ratio={k: v["ratio"] for k, v in d["homogeneity"].items()})
    return row


def bench_cd(n: int = 3000, mus=(1.0, 0.0), repeats: int = 1, seed: int = 1,
             compile: bool = True) -> dict:
    """The benchmark's numbers (see the module docstring) as one dict."""
    from ..contact_dynamics import CDParams, dilute_start, jam_contact_dynamics

    report = {"n": n, "seed": seed, "repeats": repeats, "cpu_count": os.cpu_count(),
              "loadavg_before": os.getloadavg()[0]}
    if compile:
        report["compile"] = compile_time()
    # warm the cache outside the timing
    for mu in (0.0, 1.0):
        jam_contact_dynamics(dilute_start(np.full(16, 1.0), 0.4, seed=0),
                             CDParams(mu=mu, max_steps=20), analyse=False)
    report["runs"] = {}
    for mu in mus:
        rows = [one_packing(n, mu, seed) for _ in range(repeats)]
        best = dict(rows[0])
        for key in ("wall_s", "cpu_s", "background_load"):
            best[key] = statistics.median(r[key] for r in rows)
        best["all_wall_s"] = [r["wall_s"] for r in rows]
        report["runs"][f"{mu:g}"] = best
    report["loadavg_after"] = os.getloadavg()[0]
    return report
