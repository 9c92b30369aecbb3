"""Time one quasi-static step: d eps_v = -1e-3 from a stored state, FIRE to max force 1e-7.

    python bench/quasistatic_step.py runs/shaebani2011/1-compress.h5 [--repeats 3]

Prints FIRE iterations (= force evaluations), the median wall time and the residual force and
torque. The README compares it with LAMMPS's damped-MD relaxation of the same step.
"""

import argparse
import statistics
import time

from granular_cli.checkpoint import load_checkpoint

ap = argparse.ArgumentParser()
ap.add_argument("checkpoint")
ap.add_argument("--repeats", type=int, default=3)
ap.add_argument("--d-eps", type=float, default=1e-3)
ap.add_argument("--fmax", type=float, default=1e-7)
args = ap.parse_args()
ck = load_checkpoint(args.checkpoint)
times = []
for _ in range(args.repeats):
    sim = ck.simulation()
    sim.relax(ftol=0.0, ftol_abs=args.fmax, max_iter=10)  # compile / warm outside the timing
    eps_v, gamma = sim.strain
    sim.set_strain(eps_v - args.d_eps, gamma)
    t0 = time.perf_counter()
    res = sim.relax(ftol=0.0, ftol_abs=args.fmax, max_iter=200_000)
    times.append(time.perf_counter() - t0)
    obs = sim.observables()
    print(f"{res.status}: {res.iterations} FIRE iterations, {times[-1]:.3f} s, "
          f"max force {obs['max_force']:.3g}, max torque {obs['max_torque']:.3g}")
print(f"median {statistics.median(times):.3f} s over {args.repeats} (N = {ck.state.n})")
