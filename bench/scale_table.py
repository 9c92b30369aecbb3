"""The scale-and-threads table: `granmod bench scale` at N = 3e3, 1e4, 1e5, 1e6 x (1 thread, 2
threads as every run chooses its kernels, 2 threads on the parallel kernels forced) x idle and
with a busy loop on the other core, medians of repeats, one JSON line per cell.

    python bench/scale_table.py [--granmod .venv/bin/granmod] [--out table.jsonl]
                                [--resort auto|on|off]

Each cell is `granmod bench scale --n N --steps S --threads T --kernels K [--busy] --reference-n
3000 --pairs 2 --resort R --json` (R = auto by default, as a run's `[run] resort`: the disks
kept in spatial order from 20,000 on, where the parallel kernels run on bands in place; S =
2000, 2000, 1100, 1050 steps, all above threads.MIN_TRIAL_RUN, so that the 2-thread runs time
their kernels; 3 repeats, 2 at 1e6; the forced-parallel busy cells only up to 1e4); the line
carries the median
and every repeat's ns per particle-step (wall and CPU), the peak RSS, the kernels' timings and
choice (threads.py), the ratio to N = 3000 measured in the same run, and the other load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time

SIZES = {3000: (2000, 3), 10000: (2000, 3), 100000: (1100, 3), 1000000: (1050, 2)}  # steps, repeats
PAIRS = 2  # alternated (reference, large) runs inside each repeat, for a steadier ratio


def cell(granmod: str, n: int, threads: int, busy: bool, kernels: str = "auto",
         resort: str = "auto") -> dict | None:
    steps, repeats = SIZES[n]
    cmd = [granmod, "bench", "scale", "--n", str(n), "--steps", str(steps), "--threads",
           str(threads), "--kernels", kernels, "--reference-n", "0" if n == 3000 else "3000",
           "--pairs", str(PAIRS), "--resort", resort, "--json"]
    rows = []
    for _ in range(repeats):
        p = subprocess.run(cmd + (["--busy"] if busy else []), capture_output=True, text=True)
        if p.returncode == 0:
            rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
        else:
            print(f"failed: {' '.join(cmd)}: {p.stderr.strip().splitlines()[-1:]}", flush=True)
    if not rows:
        return None
    return {"n": n, "threads": threads, "kernels": kernels, "busy": busy, "steps": steps,
            "resort": resort,
            "median_ns": statistics.median(r["ns_per_particle_step"] for r in rows),
            "all_ns": [r["ns_per_particle_step"] for r in rows],
            "cpu_ns": [r["cpu_ns_per_particle_step"] for r in rows],
            "peak_rss_mb": max(r["peak_rss_mb"] for r in rows),
            "thread_choice": rows[0]["thread_choice"],
            "ratio_to_3000": [r["ratio_to_reference"] for r in rows if "ratio_to_reference" in r],
            "pair_ratios": [r.get("all_ratios") for r in rows if "all_ratios" in r],
            "background_load": [r["background_load"] for r in rows],
            "loadavg": os.getloadavg()[0], "time": time.strftime("%H:%M:%S")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--granmod", default="granmod")
    ap.add_argument("--out", default="scale_table.jsonl")
    ap.add_argument("--resort", default="auto", choices=("auto", "on", "off"))
    args = ap.parse_args()
    with open(args.out, "a") as out:
        for n in SIZES:
            for threads, kernels in ((1, "auto"), (2, "auto"), (2, "parallel")):
                for busy in (False, True):
                    if busy and kernels == "parallel" and n > 10000:
                        continue  # 3-6x slower: minutes, and shown at the smaller sizes
                    rec = cell(args.granmod, n, threads, busy, kernels, args.resort)
                    if rec is not None:
                        out.write(json.dumps(rec) + "\n")
                        out.flush()
                        print(json.dumps({k: rec[k] for k in ("n", "threads", "kernels", "busy",
                                                              "median_ns", "peak_rss_mb")}),
                              flush=True)


if __name__ == "__main__":
    main()
