"""Serial against 2 threads over a long MD run, idle and with a busy loop on the other core, each
run calibrating afresh (as a new process would): the cost and the choice of the thread
calibration where it takes part (runs of at least CALIBRATION_MIN_STEPS steps).

    python bench/threads_long.py N STEPS        e.g. 3000 20000, 100000 1000

Prints, for idle and busy, the median and every run's ns per particle-step (3 runs each,
alternated) and the calibration's last choice.
"""

from __future__ import annotations

import statistics
import sys

from granular_cli import simulation
from granular_cli.bench.machine import busy_core
from granular_cli.bench.md import _timed_md, large_packing, prepare_packing


def main():
    n, steps = int(sys.argv[1]), int(sys.argv[2])
    state = prepare_packing(n, seed=0) if n <= 3000 else large_packing(n, seed=0)
    _timed_md(state, 600, 2)  # compile or load both kernels
    _timed_md(state, 20, 1)
    for busy in (False, True):
        with busy_core(busy):
            ns = {1: [], 2: []}
            chosen = None
            for threads in (1, 2, 1, 2, 1, 2):
                simulation._CALIBRATIONS.clear()
                seconds, _, sim = _timed_md(state, steps, threads)
                ns[threads].append(1e9 * seconds / (state.n * steps))
                chosen = sim.thread_choice.get("chosen", chosen) if threads == 2 else chosen
            print(f"N = {state.n}, {steps} steps, {'busy' if busy else 'idle'}: serial "
                  f"{statistics.median(ns[1]):.1f} ns {[round(x, 1) for x in ns[1]]}, 2 threads "
                  f"{statistics.median(ns[2]):.1f} ns {[round(x, 1) for x in ns[2]]} (calibration "
                  f"kept {chosen})", flush=True)


if __name__ == "__main__":
    main()
