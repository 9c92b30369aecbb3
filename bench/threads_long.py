"""Serial against 2 threads over a long MD run, idle and with a busy loop on the other core, each
run timing its kernels afresh (as a new process would; threads.py): what the choice costs and
what it keeps, against the parallel kernels forced (``kernels="parallel"``).

    python bench/threads_long.py N STEPS [--resort off|on|auto]    e.g. 3000 20000, 100000 1000

Prints, for idle and busy, the median and every run's ns per particle-step (3 runs each of
serial, 2 threads chosen by timing, 2 threads forced parallel, alternated) and the last choice.
Each round first measures what two threads give a kernel without memory traffic at that moment
(bench/machine.py ``thread_ceiling``), so the forced-parallel speed-up can be read against it.
``--resort on`` keeps the disks in spatial order (the parallel kernels then run on bands of the
arrays in place; off: on copies in cell order)."""

from __future__ import annotations

import argparse
import statistics

from granular_cli import threads as thread_choice
from granular_cli.bench.machine import busy_core, thread_ceiling
from granular_cli.bench.md import _timed_md, large_packing, prepare_packing


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int)
    ap.add_argument("steps", type=int)
    ap.add_argument("--resort", default="off", choices=("off", "on", "auto"))
    args = ap.parse_args()
    n, steps = args.n, args.steps
    resort = {"on": True, "off": False}.get(args.resort, args.resort)
    state = prepare_packing(n, seed=0) if n <= 3000 else large_packing(n, seed=0)
    _timed_md(state, 40, 2, resort=resort, kernels="parallel")  # compile or load both kernels
    _timed_md(state, 20, 1, resort=resort)
    runs = (("serial", 1, "auto"), ("2 threads", 2, "auto"), ("forced parallel", 2, "parallel"))
    for busy in (False, True):
        with busy_core(busy):
            ns = {label: [] for label, _, _ in runs}
            ceilings = []
            chosen = None
            for _ in range(3):
                ceilings.append(thread_ceiling()["speedup"])
                for label, threads, kernels in runs:
                    thread_choice._TIMES.clear()
                    seconds, _, sim = _timed_md(state, steps, threads, resort=resort,
                                                kernels=kernels)
                    ns[label].append(1e9 * seconds / (state.n * steps))
                    if kernels == "auto" and threads == 2:
                        chosen = sim.thread_choice.get("md", {}).get("chosen", chosen)
            speedups = [a / b for a, b in zip(ns["serial"], ns["forced parallel"])]
            print(f"N = {state.n}, {steps} steps, resort {args.resort}, "
                  f"{'busy' if busy else 'idle'}: "
                  + ", ".join(f"{label} {statistics.median(v):.1f} ns {[round(x, 1) for x in v]}"
                              for label, v in ns.items())
                  + f" (the timing kept {chosen}); serial/forced per round "
                  f"{[round(x, 2) for x in speedups]}, two-thread ceiling before each round "
                  f"{[round(x, 2) for x in ceilings]}", flush=True)


if __name__ == "__main__":
    main()
