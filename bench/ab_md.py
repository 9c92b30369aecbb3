"""The MD benchmark of two source trees, interleaved in one run so that both see the same load.

    python bench/ab_md.py OLD_TREE NEW_TREE [--rounds 5] [--n 3000] [--steps 20000] [--threads 1]
                          [--kernels auto|parallel] [--resort off|on|auto]

Each round runs, in a fresh interpreter per tree, velocity Verlet on the `granmod bench md`
system (N >= 10,000: tiles of it, as `granmod bench scale` makes them; `--resort on` relabels
the disks along space first and keeps them so, `--kernels parallel` forces the threads) and
reports wall and CPU time per particle-step (CPU time is the robust one on a busy machine: it
does not count the time the process waited for a core). Prints the medians and the ratios
NEW / OLD.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

RUN = r"""
import json, sys, time
try:
    from granular_cli.bench.md import LAW, SKIN, md_dt, prepare_packing, large_packing
except ImportError:  # trees from before the bench package
    from granular_cli.benchmarks import LAW, SKIN, md_dt, prepare_packing, large_packing
from granular_cli.simulation import Simulation
n, steps, threads = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
resort = {"on": True, "off": False}.get(sys.argv[5], sys.argv[5])
opts = dict(kernels=sys.argv[4], resort=resort)
state = prepare_packing(n, seed=0) if n < 10000 else large_packing(n, seed=0)
n = state.n
warm = Simulation(state.copy(), LAW, skin=SKIN, threads=threads, **opts)
warm.run_md(20, md_dt(state))  # compile or load the kernels
sim = Simulation(state.copy(), LAW, skin=SKIN, threads=threads, **opts)
sim.run_md(1, md_dt(state))  # the first relabelling along space (resort), not timed
w0, c0 = time.perf_counter(), time.process_time()
sim.run_md(steps, md_dt(state))
w1, c1 = time.perf_counter(), time.process_time()
per = 1e9 / (n * steps)
print(json.dumps({"wall_ns": per * (w1 - w0), "cpu_ns": per * (c1 - c0)}))
"""


CHECK = r"""
import granular_cli, os
assert os.path.samefile(os.path.dirname(os.path.dirname(granular_cli.__file__)), sys.argv[6]), \
    f"imported {granular_cli.__file__}, not the tree {sys.argv[6]}"
"""


def run(tree: str, args) -> dict:
    env = dict(os.environ, PYTHONPATH=tree)
    # run in the tree: ``python -c`` puts the working directory first on sys.path, so a child
    # started elsewhere would import the checkout it was started in (both trees the same)
    out = subprocess.run([sys.executable, "-c", RUN + CHECK, str(args.n), str(args.steps),
                          str(args.threads), args.kernels, args.resort, tree],
                         env=env, capture_output=True, text=True, check=True, cwd=tree)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--kernels", default="auto", choices=("auto", "parallel"))
    ap.add_argument("--resort", default="off", choices=("off", "on", "auto"))
    args = ap.parse_args()
    results = {"old": [], "new": []}
    for k in range(args.rounds):
        for label in ("old", "new"):
            r = run(getattr(args, label), args)
            results[label].append(r)
            print(f"round {k + 1} {label}: wall {r['wall_ns']:.2f} ns, cpu {r['cpu_ns']:.2f} ns "
                  f"per particle-step", flush=True)
    for key in ("wall_ns", "cpu_ns"):
        o = statistics.median(r[key] for r in results["old"])
        n = statistics.median(r[key] for r in results["new"])
        print(f"median {key}: old {o:.2f}, new {n:.2f}, new/old = {n / o:.3f}")
    print(f"load average: {os.getloadavg()}")


if __name__ == "__main__":
    main()
