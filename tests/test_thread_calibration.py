"""The thread calibration of a long MD run: it times the serial and parallel kernels on copies,
so the run itself is bitwise the one thread's, whichever it keeps, and a second run of the same
size in the process reuses the choice."""

from __future__ import annotations

import numpy as np

from granular_cli import simulation
from granular_cli.packing import relaxed_packing
from granular_cli.simulation import CALIBRATION_MIN_STEPS, PARALLEL_MIN_PARTICLES, Simulation
from granular_cli.state import ContactLaw

LAW = ContactLaw(kn=1.0, kt=0.5, mu=1.0, gamma_n=0.1, gamma_t=0.05)


def test_calibration_leaves_the_run_bitwise_the_serial_one(monkeypatch):
    monkeypatch.setattr(simulation, "_CALIBRATIONS", {})
    start = relaxed_packing(PARALLEL_MIN_PARTICLES, LAW, 0.86, seed=3, max_iter=300,
                            velocity=0.01)
    serial = Simulation(start.copy(), LAW, threads=1)
    threaded = Simulation(start.copy(), LAW, threads=2)
    serial.run_md(CALIBRATION_MIN_STEPS)
    threaded.run_md(CALIBRATION_MIN_STEPS)
    choice = threaded.thread_choice
    assert choice["calibrated"] and choice["chosen"] in ("serial", "parallel")
    assert choice["serial_s"] > 0 and choice["parallel_s"] > 0
    # the kept kernels are the serial one's or give bitwise its forces: the same trajectory
    for name in ("positions", "velocities", "angular_velocities"):
        assert np.array_equal(getattr(threaded.state, name), getattr(serial.state, name)), name
    # once per size in a process: the next run takes the stored choice without timing
    again = Simulation(start.copy(), LAW, threads=2)
    again.run_md(CALIBRATION_MIN_STEPS)
    assert again.thread_choice["serial_s"] == choice["serial_s"]
    assert again.thread_choice["chosen"] == choice["chosen"]
