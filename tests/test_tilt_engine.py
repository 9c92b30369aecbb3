"""The engine in a tilted cell: serial and parallel kernels bitwise equal (MD, FIRE, FIRE with
the cell), energy conservation of velocity Verlet, and the affine maps of the cell."""

import numpy as np
import pytest

from granular_cli.conventions import hencky_strain, strain_of_cell
from granular_cli.packing import random_packing
from granular_cli.simulation import PARALLEL_MIN_PARTICLES, CellControl, Simulation
from granular_cli.state import ContactLaw

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5, gamma_n=0.1, gamma_t=0.05)


@pytest.fixture(scope="module")
def pair():
    state = random_packing(PARALLEL_MIN_PARTICLES, 0.88, seed=4)
    state.tilt = state.tilt_ref = 0.83 * state.box[0]  # beyond Lx/2: the list reduces it
    rng = np.random.default_rng(5)
    # springs on the engine's own contacts (the naive search is O(N^2) in Python: too slow here),
    # up to 1.5 times the Coulomb cap, so that some pairs slide
    c = Simulation(state.copy(), LAW).contacts()
    state.contact_pairs = np.stack([c.i, c.j], axis=1)
    state.contact_shifts = c.shift.copy()
    state.tangential_spring = rng.uniform(-1.5, 1.5, c.count) * LAW.mu * c.fn / LAW.kt
    state.velocities[:] = rng.normal(0.0, 0.05, (state.n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, state.n)
    serial, parallel = Simulation(state.copy(), LAW), Simulation(state.copy(), LAW, threads=2, kernels="parallel")
    assert not serial.parallel and parallel.parallel
    return serial, parallel


def assert_identical(a, b):
    for name in ("force", "torque", "spring"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("positions", "velocities", "angular_velocities", "box"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name
    assert a.state.tilt == b.state.tilt


def test_serial_and_parallel_are_bitwise_identical_in_a_tilted_cell(pair):
    serial, parallel = pair
    for sim in pair:
        sim.compute_forces()
    assert_identical(serial, parallel)
    assert np.any(serial.contacts().sliding)
    builds = [sim.run_md(40) for sim in pair]
    assert builds[0] == builds[1] > 1
    assert_identical(serial, parallel)
    for sim in pair:
        sim.set_strain(*sim.strain, sim.gamma_xy + 0.002)  # a simple-shear step
    results = [sim.relax(ftol=1e-4, max_iter=200) for sim in pair]
    assert results[0] == results[1]
    assert_identical(serial, parallel)
    # FIRE with the cell: the stress is summed in fixed chunks, so threads change nothing
    P = serial.observables()["P"]
    results = [sim.relax(ftol=1e-4, max_iter=200, cell=CellControl.pressure(0.9 * P))
               for sim in pair]
    assert results[0] == results[1]
    assert_identical(serial, parallel)


def test_velocity_verlet_conserves_energy_in_a_tilted_cell():
    law = ContactLaw(kn=1.0, kt=0.0, mu=0.0)
    state = random_packing(300, 0.86, seed=9)
    state.tilt = state.tilt_ref = -1.3 * state.box[0]
    sim = Simulation(state, law)
    sim.relax(ftol=1e-3)  # overlaps of a packing, not of random placement
    rng = np.random.default_rng(9)
    state.velocities[:] = rng.normal(0.0, 0.02, (state.n, 2))
    e0 = sim.total_energy()
    builds = sim.run_md(4000)
    assert builds > 2
    # undamped frictionless NVE at the default dt: velocity Verlet's error fluctuates by 1e-4
    # to 7e-4 of E here, tilted or not (measured); a wrong image would break a contact at once
    assert sim.total_energy() == pytest.approx(e0, rel=2e-3)


def test_affine_maps_of_the_cell():
    law = ContactLaw(kn=1.0, kt=0.5, mu=0.5)
    state = random_packing(200, 0.86, seed=1)
    sim = Simulation(state, law)
    sim.relax(ftol=1e-6)
    area = sim.state.volume
    sim.set_strain(0.0, 0.0, 0.25)  # simple shear at constant volume
    assert sim.state.volume == area
    assert sim.gamma_xy == 0.25 and sim.state.tilt == 0.25 * sim.state.box[1]
    obs = sim.observables()
    g = 0.125  # gamma_xy / 2: the Hencky strain of simple shear (conventions.py)
    assert obs["eps_xy"] == pytest.approx(np.arcsinh(g) / np.sqrt(1 + g * g), rel=1e-14)
    assert obs["eps_xx"] == pytest.approx(g * np.arcsinh(g) / np.sqrt(1 + g * g), rel=1e-14)
    assert obs["eps_v"] == 0.0 and obs["gamma"] == 0.0
    # a general gradient: positions, cell and strain move together
    x0, box0, tilt0 = sim.state.positions.copy(), sim.state.box.copy(), sim.state.tilt
    G = np.array([[0.01, -0.02], [0.0, -0.005]])
    sim.apply_gradient(G)
    np.testing.assert_allclose(sim.state.positions, x0 + x0 @ G.T, rtol=0, atol=1e-14)
    H = (np.eye(2) + G) @ np.array([[box0[0], tilt0], [0.0, box0[1]]])
    np.testing.assert_allclose(sim.state.cell, H, rtol=1e-15)
    F = H @ np.linalg.inv(sim.state.box_ref[:, None] * np.eye(2))
    s = strain_of_cell(sim.state.box, sim.state.tilt, sim.state.box_ref, sim.state.tilt_ref)
    np.testing.assert_allclose([[s["eps_xx"], s["eps_xy"]], [s["eps_xy"], s["eps_yy"]]],
                               hencky_strain(F), rtol=0, atol=1e-15)
    assert s["eps_v"] == pytest.approx(np.log(np.linalg.det(F)), abs=1e-15)
    with pytest.raises(ValueError, match="gyy"):
        sim.apply_gradient([[0.0, 0.0], [0.1, 0.0]])


def test_the_list_follows_a_long_simple_shear():
    """gamma_xy from 0 to 3 (xy up to 3 Ly, the images re-reduced many times) in MD with
    affine steps: every touching pair is always in the list (the staleness test with M_xy)."""
    from naive import touching_pairs

    law = ContactLaw(kn=1.0, kt=0.5, mu=0.5)
    state = random_packing(60, 0.85, seed=3)
    sim = Simulation(state, law, skin=0.2)
    for k in range(1, 31):
        sim.set_strain(0.0, 0.0, 0.1 * k)
        sim.run_md(20)
        c = sim.contacts()
        mine = sorted((int(c.i[q]), int(c.j[q]), int(c.shift[q, 0]), int(c.shift[q, 1]))
                      for q in range(c.count))
        ref = [key for key, _ in touching_pairs(sim.state.positions, sim.state.radii,
                                                 sim.state.box, sim.state.tilt)]
        assert mine == ref
