"""What two threads can give on this machine at all: a kernel with no memory traffic and no
synchronisation, timed on 1 and on 2 threads, alternated.

    python bench/thread_ceiling.py [--rounds 5] [--chains 32] [--iters 20000000]

Each thread runs ``chains`` independent multiply-add chains (enough to fill the floating-point
pipes, like a pair-force loop) for ``iters`` steps; the speed-up is twice the one-thread time
over the two-thread time of the same work per thread. On a machine whose two cores are real,
it is 2.0; where the two virtual CPUs share one physical core with the host's other work, it
falls toward 1.0. The parallel MD kernels cannot beat this ceiling, so a thread benchmark is
only read against a ceiling measured next to it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numba
import numpy as np


def _kernel(chains: int):
    """A prange over threads, each running ``chains`` multiply-add chains (generated source:
    one scalar per chain, so nothing touches memory)."""
    lines = ["def chains_kernel(nt, iters, out):", " for t in numba.prange(nt):"]
    lines += [f"  a{k} = 1.0 + t + {k}" for k in range(chains)]
    lines += ["  for _ in range(iters):"]
    lines += [f"   a{k} = a{k} * 0.9999999 + 1e-7" for k in range(chains)]
    lines += ["  out[t] = " + " + ".join(f"a{k}" for k in range(chains))]
    scope = {"numba": numba}
    exec("\n".join(lines), scope)  # noqa: S102 - our own generated source
    return numba.njit(parallel=True)(scope["chains_kernel"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--chains", type=int, default=32)
    ap.add_argument("--iters", type=int, default=20_000_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    kernel = _kernel(args.chains)
    out = np.zeros(2)
    kernel(2, 10, out)
    rounds = []
    for _ in range(args.rounds):
        t = {}
        for nt in (1, 2):
            numba.set_num_threads(nt)
            t0 = time.perf_counter()
            kernel(nt, args.iters, out)
            t[nt] = time.perf_counter() - t0
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        rounds.append({"one_thread_s": t[1], "two_threads_s": t[2], "speedup": 2 * t[1] / t[2]})
        if not args.json:
            r = rounds[-1]
            print(f"1 thread {r['one_thread_s']:.3f} s, 2 threads {r['two_threads_s']:.3f} s "
                  f"(each the same work): speed-up {r['speedup']:.2f}", flush=True)
    speedups = [r["speedup"] for r in rounds]
    summary = {"rounds": rounds, "median_speedup": statistics.median(speedups),
               "min_speedup": min(speedups), "max_speedup": max(speedups),
               "load_average": os.getloadavg()}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"speed-up of two threads: median {summary['median_speedup']:.2f}, range "
              f"{summary['min_speedup']:.2f}-{summary['max_speedup']:.2f}; load average "
              f"{summary['load_average'][0]:.2f}")


if __name__ == "__main__":
    main()
