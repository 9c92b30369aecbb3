"""A diffusing granular gas at large N: ns per particle-step chunk by chunk, without and with
re-sorting the disks along space during the run (granular_cli/relabel.py).

    python bench/resort_gas.py N CHUNKS STEPS      (e.g. 100000 6 1000)

The packing starts in spatial order; the disks then diffuse out of it. Prints one line per
setting: the time of each chunk, the re-sorts made, the fraction of slots out of order at the
end and the other load of the machine.
"""

import sys
import time

import numpy as np

from granular_cli.bench.machine import MachineLoad
from granular_cli.packing import random_packing, spatial_order
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5)


def main():
    n, chunks, chunk = (int(a) for a in sys.argv[1:4])
    state = spatial_order(random_packing(n, 0.6, seed=0))
    state.velocities[:] = np.random.default_rng(1).normal(0.0, 0.05, (n, 2))
    warm = Simulation(spatial_order(random_packing(300, 0.6, seed=0)), LAW, resort=True)
    warm.run_md(5)
    warm.resort_now()  # compile or load every kernel first
    dt = 0.05 * np.sqrt(float(state.masses.min()))
    for resort in (False, True):
        sim = Simulation(state.copy(), LAW, resort=resort)
        times = []
        with MachineLoad() as load:
            for _ in range(chunks):
                t0 = time.perf_counter()
                sim.run_md(chunk, dt)
                times.append(round(1e9 * (time.perf_counter() - t0) / (n * chunk), 1))
        print(f"resort {resort}: ns/particle-step {times}, re-sorts {sim.resorts}, out of order "
              f"{sim.disorder():.3f}, other load {load.fraction:.2f}", flush=True)


if __name__ == "__main__":
    main()
