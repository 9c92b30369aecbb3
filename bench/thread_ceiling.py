"""What two threads can give on this machine at all: a kernel with no memory traffic and no
synchronisation, timed on 1 and on 2 threads, alternated.

    python bench/thread_ceiling.py [--rounds 5] [--chains 32] [--iters 20000000]
                                   [--stream-mb 20 --stream-mb 200] [--json]

Each thread runs ``chains`` independent multiply-add chains (enough to fill the floating-point
pipes, like a pair-force loop) for ``iters`` steps; the speed-up is twice the one-thread time
over the two-thread time of the same work per thread (granular_cli/bench/machine.py
``thread_ceiling``). On a machine whose two cores are real it is 2.0; where the two virtual
CPUs share a physical core with the host's other work it falls toward 1.0. The parallel MD
kernels cannot beat this ceiling, so a thread benchmark is read against a ceiling measured next
to it (bench/threads_long.py does).

With ``--stream-mb`` each round also times a kernel that only streams memory (the triad
``a = b + s c`` over arrays of that many MB in all, machine.py ``stream_ceiling``) on one thread
and split between two: the ceiling of a kernel limited by the memory system (the MD's
per-particle arrays at N = 1e6 are ~200 MB, at 1e5 ~20 MB).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics

from granular_cli.bench.machine import stream_ceiling, thread_ceiling


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--chains", type=int, default=32)
    ap.add_argument("--iters", type=int, default=20_000_000)
    ap.add_argument("--stream-mb", type=float, action="append", default=[])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rounds = []
    streams: dict[float, list[dict]] = {mb: [] for mb in args.stream_mb}
    for _ in range(args.rounds):
        rounds.append(thread_ceiling(args.iters, args.chains))
        for mb in args.stream_mb:
            streams[mb].append(stream_ceiling(mb))
        if not args.json:
            r = rounds[-1]
            print(f"1 thread {r['one_thread_s']:.3f} s, 2 threads {r['two_threads_s']:.3f} s "
                  f"(each the same work): speed-up {r['speedup']:.2f}"
                  + "".join(f"; streaming {mb:g} MB: {v[-1]['one_thread_gb_per_s']:.1f} GB/s on "
                            f"one thread, speed-up {v[-1]['speedup']:.2f}"
                            for mb, v in streams.items()), flush=True)
    speedups = [r["speedup"] for r in rounds]
    summary = {"rounds": rounds, "median_speedup": statistics.median(speedups),
               "min_speedup": min(speedups), "max_speedup": max(speedups),
               "stream": {str(mb): {"rounds": v, "median_speedup": statistics.median(
                   x["speedup"] for x in v)} for mb, v in streams.items()},
               "load_average": os.getloadavg()}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"speed-up of two threads: median {summary['median_speedup']:.2f}, range "
              f"{summary['min_speedup']:.2f}-{summary['max_speedup']:.2f}; load average "
              f"{summary['load_average'][0]:.2f}"
              + "".join(f"; streaming {mb} MB: median {v['median_speedup']:.2f}"
                        for mb, v in summary["stream"].items()))


if __name__ == "__main__":
    main()
