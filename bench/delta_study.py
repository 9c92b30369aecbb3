"""Convergence of the incremental moduli (method 2) in the probe delta, against method 3.

    python bench/delta_study.py runs/quickstart/1-compress.h5 runs/quickstart/2-shear.h5
"""

import sys

from granular_cli.checkpoint import load_checkpoint
from granular_cli.moduli.hessian import hessian_moduli
from granular_cli.moduli.incremental import incremental_moduli

KEYS = ("E", "G", "A", "A_prime")
for path in sys.argv[1:]:
    ck = load_checkpoint(path)
    sim = ck.simulation()
    sim.relax(ftol=1e-8, max_iter=500_000)  # the probes' own tolerance
    h = hessian_moduli(sim)
    print(path, "method 3:", " ".join(f"{k}={h[k]:.5f}" for k in KEYS))
    for delta in (1e-6, 1e-5, 1e-4, 1e-3):
        m = incremental_moduli(ck.state, ck.law, mode="both", delta=delta, ftol=1e-8)
        print(f"  delta={delta:g}:", " ".join(f"{k}={m[k]:.5f}+-{m['d' + k]:.1g}" for k in KEYS))
