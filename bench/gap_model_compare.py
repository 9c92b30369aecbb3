"""The nonlinear gap model (both variants) against a simulated run of examples/shaebani2011.toml:
contact number under compression and -<cos 2a> = -A/E (first-order form) under shear.

    python bench/gap_model_compare.py runs/shaebani2011
"""

import sys
from pathlib import Path

import numpy as np

from granular_cli.checkpoint import load_checkpoint
from granular_cli.theory import GapDistribution, GapModel

run = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/shaebani2011")
gaps = GapDistribution.from_dict(load_checkpoint(run / "0-generate.h5").analysis["gap_distribution"])
to_04, to_09 = (load_checkpoint(run / f).series for f in ("1-compress.h5", "5-compress.h5"))
shears = {-0.04: load_checkpoint(run / "3-shear.h5").series, -0.09: load_checkpoint(run / "7-shear.h5").series}
for variant in ("gaps_only", "with_contacts"):
    model = GapModel(gaps, variant=variant)
    print(variant)
    for eps in (-0.005, -0.01, -0.02, -0.04, -0.06, -0.09):
        s = to_04 if eps >= -0.04 else to_09
        k = int(np.argmin(abs(s["eps_v"] - eps)))
        print(f"  eps_v = {eps}: z model {model.evaluate(eps, 0.0).z:.3f}, simulated {s['z'][k]:.3f}")
    for eps, s in shears.items():
        for ratio in (0.25, 0.5, 0.75, 1.0):
            k = int(np.argmin(abs(s["gamma"] - ratio * -eps)))
            r = model.evaluate(eps, ratio * -eps)
            print(f"  eps_v = {eps}, -gamma/eps_v = {ratio}: -<cos 2a> model {-r.A_over_E:.4f}, "
                  f"simulated {-s['moment_cos2'][k]:.4f}, first order {ratio / 2:.3f}")
