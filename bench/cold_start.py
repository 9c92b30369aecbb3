"""Cold start of an experiment: wall time with an empty kernel cache, with and without FIRE's
kernel compiled in a second process (precompile.py), and warm, alternated in one command.

    python bench/cold_start.py [EXPERIMENT] [--rounds 3] [--granmod .venv/bin/granmod] [--json]

Each round runs, each in a fresh process and a fresh empty ``NUMBA_CACHE_DIR``: cold with the
helper, cold without it (``GRANMOD_PRECOMPILE=0``), then warm (the cache the first run filled),
all with ``--force -q`` into a scratch output folder. Medians over the rounds, the ratio of the
medians, and the load average before each run (the machine's other load changes the figures).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True)
    seconds = time.perf_counter() - t0
    if p.returncode != 0:
        sys.exit(f"cold_start: {' '.join(cmd)} failed ({p.returncode}): {p.stderr[-500:]}")
    return seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", nargs="?", default="examples/quickstart.toml")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--granmod", default=str(Path(sys.executable).with_name("granmod")))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    scratch = Path(tempfile.mkdtemp(prefix="granmod_cold_"))
    cmd = [args.granmod, "run", args.experiment, "--force", "-q", "-o", str(scratch / "out")]
    runs: dict[str, list[float]] = {"cold, helper": [], "cold, no helper": [], "warm": []}
    loads: list[float] = []
    try:
        for r in range(args.rounds):
            for label in ("cold, helper", "cold, no helper"):
                cache = scratch / f"cache{r}-{len(runs[label])}-{label[6:8]}"
                env = dict(os.environ, NUMBA_CACHE_DIR=str(cache),
                           GRANMOD_PRECOMPILE="0" if label.endswith("no helper") else "1")
                loads.append(os.getloadavg()[0])
                runs[label].append(_timed(cmd, env))
                if label == "cold, helper":
                    warm_env = env
            loads.append(os.getloadavg()[0])
            runs["warm"].append(_timed(cmd, warm_env))
            if not args.json:
                print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.1f} s" for k, v in runs.items()),
                      flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    med = {k: statistics.median(v) for k, v in runs.items()}
    out = {"experiment": args.experiment, "rounds": args.rounds, "seconds": runs,
           "median_seconds": med, "helper_over_no_helper": med["cold, helper"] / med["cold, no helper"],
           "load_average_1min": [min(loads), max(loads)]}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"medians: " + ", ".join(f"{k} {v:.1f} s" for k, v in med.items())
              + f"; cold with/without the helper {out['helper_over_no_helper']:.2f}; "
              f"load average {min(loads):.2f}-{max(loads):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
