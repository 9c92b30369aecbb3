"""Serial against 2 threads over a long MD run, idle and with a busy loop on the other core, each
run timing its kernels afresh (as a new process would; threads.py): what the choice costs and
what it keeps, against the parallel kernels forced (``kernels="parallel"``).

    python bench/threads_long.py N STEPS        e.g. 3000 20000, 100000 1000

Prints, for idle and busy, the median and every run's ns per particle-step (3 runs each of
serial, 2 threads chosen by timing, 2 threads forced parallel, alternated) and the last choice.
"""

from __future__ import annotations

import statistics
import sys

from granular_cli import threads as thread_choice
from granular_cli.bench.machine import busy_core
from granular_cli.bench.md import _timed_md, large_packing, prepare_packing


def main():
    n, steps = int(sys.argv[1]), int(sys.argv[2])
    state = prepare_packing(n, seed=0) if n <= 3000 else large_packing(n, seed=0)
    _timed_md(state, 40, 2, kernels="parallel")  # compile or load both kernels
    _timed_md(state, 20, 1)
    runs = (("serial", 1, "auto"), ("2 threads", 2, "auto"), ("forced parallel", 2, "parallel"))
    for busy in (False, True):
        with busy_core(busy):
            ns = {label: [] for label, _, _ in runs}
            chosen = None
            for _ in range(3):
                for label, threads, kernels in runs:
                    thread_choice._TIMES.clear()
                    seconds, _, sim = _timed_md(state, steps, threads, kernels=kernels)
                    ns[label].append(1e9 * seconds / (state.n * steps))
                    if kernels == "auto" and threads == 2:
                        chosen = sim.thread_choice.get("md", {}).get("chosen", chosen)
            print(f"N = {state.n}, {steps} steps, {'busy' if busy else 'idle'}: "
                  + ", ".join(f"{label} {statistics.median(v):.1f} ns {[round(x, 1) for x in v]}"
                              for label, v in ns.items())
                  + f" (the timing kept {chosen})", flush=True)

if __name__ == "__main__":
    main()
