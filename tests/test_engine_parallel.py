"""The parallel force kernel gives bitwise the serial result (same pair order in every sum)."""

import numpy as np
import pytest

from granular_cli.simulation import PARALLEL_MIN_PARTICLES, Simulation
from granular_cli.packing import random_packing
from granular_cli.state import ContactLaw
from naive import engine_springs, random_springs, with_history

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5, gamma_n=0.1, gamma_t=0.05)


@pytest.fixture(scope="module")
def pair():
    state = random_packing(PARALLEL_MIN_PARTICLES, 0.88, seed=2)
    rng = np.random.default_rng(3)
    with_history(state, random_springs(state, LAW, rng))
    state.velocities[:] = rng.normal(0.0, 0.05, (state.n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, state.n)
    serial, parallel = Simulation(state.copy(), LAW), Simulation(state.copy(), LAW, threads=2, kernels="parallel")
    assert not serial.parallel and parallel.parallel
    disp, dtheta = rng.normal(0.0, 0.01, (state.n, 2)), rng.normal(0.0, 0.01, state.n)
    for sim in (serial, parallel):
        sim.disp[:], sim.dtheta[:] = disp, dtheta
    return serial, parallel


def assert_identical(a, b):
    assert np.array_equal(a.force, b.force)
    assert np.array_equal(a.torque, b.torque)
    assert np.array_equal(a.spring, b.spring)
    assert np.array_equal(a.state.positions, b.state.positions)
    assert np.array_equal(a.state.velocities, b.state.velocities)
    assert np.array_equal(a.state.angular_velocities, b.state.angular_velocities)


def test_forces_torques_and_springs_are_bitwise_identical(pair):
    serial, parallel = pair
    for sim in pair:
        sim.compute_forces()
    assert_identical(serial, parallel)
    assert len(engine_springs(serial)) > PARALLEL_MIN_PARTICLES  # many springs, some sliding
    assert np.any(serial.contacts().sliding)


def test_md_and_fire_stay_bitwise_identical(pair):
    serial, parallel = pair
    builds = [sim.run_md(40) for sim in pair]
    assert builds[0] == builds[1] > 1  # through list rebuilds
    assert_identical(serial, parallel)
    results = [sim.relax(ftol=1e-4, max_iter=100) for sim in pair]
    assert results[0] == results[1]
    assert_identical(serial, parallel)


def test_fire_relaxation_is_bitwise_the_same_on_one_and_two_threads():
    """FIRE's sums (power, norms) are over fixed chunks in chunk order, so its trajectory does not
    depend on the thread count: the same iterations, positions and springs, bit for bit."""
    law = ContactLaw(kn=1.0, kt=0.5, mu=1.0)
    base = random_packing(2400, 0.86, seed=3)
    serial = Simulation(base.copy(), law, threads=1)
    parallel = Simulation(base.copy(), law, threads=2, kernels="parallel")
    assert not serial.parallel and parallel.parallel
    results = [sim.relax(ftol=1e-5, max_iter=3000) for sim in (serial, parallel)]
    assert results[0] == results[1]
    assert np.array_equal(serial.state.positions, parallel.state.positions)
    assert np.array_equal(serial.state.angular_velocities, parallel.state.angular_velocities)
    assert np.array_equal(serial.contacts().ft, parallel.contacts().ft)
    # and a strain step after it, as a quasi-static path takes
    for sim in (serial, parallel):
        sim.set_strain(-0.001, 0.0)
    assert serial.relax(ftol=1e-6, max_iter=3000) == parallel.relax(ftol=1e-6, max_iter=3000)
    assert np.array_equal(serial.state.positions, parallel.state.positions)
