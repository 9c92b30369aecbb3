"""Against LAMMPS (29 Sep 2021 - Update 2): stress, forces and a frictionless NVE run of its own
1000-disk packing. The fixture and the accuracy to expect are in tests/data/lammps/SOURCE.md.

LAMMPS conventions: masses pi r^2 (area density 1), positive pressure in compression with
``p_ab = (1/A) sum d_a f_b``, ``d = x_i - x_j``, ``f`` on ``i``; granmod's ``sigma = -p^T``.
"""

from pathlib import Path

import numpy as np
import pytest

from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw, State
from naive import naive_forces, read_lammps_data, read_lammps_dump

DATA = Path(__file__).parent / "data" / "lammps"
DT = 0.0336766231672048  # in.traj: 0.02 sqrt(m_min / kn), m_min = pi 0.95^2
FRICTIONLESS = ContactLaw(kn=1.0, kt=0.0, mu=0.0)


def load(name, with_velocities=False):
    box, ids, radii, positions, velocities = read_lammps_data(DATA / name)
    assert np.array_equal(ids, np.arange(1, len(ids) + 1))
    state = State.from_radii(positions, radii, box, density=1.0)  # m = pi r^2
    if with_velocities:
        state.velocities[:] = velocities
    return state


@pytest.fixture(scope="module")
def dump():
    return read_lammps_dump(DATA / "traj_final.dump")


def test_stress_and_contacts_of_the_stored_packing():
    # in.stress0 reads packing.data with gran/hooke/history: the file has no tangential history,
    # so only kn * overlap acts, as with granmod's law and no springs
    state = load("packing.data")
    assert state.packing_fraction == pytest.approx(0.85, rel=1e-12)  # L = sqrt(A / 0.85)
    sim = Simulation(state, ContactLaw(kn=1.0, kt=0.5, mu=1.0))
    obs = sim.observables()
    row = [line.split() for line in open(DATA / "stress0.txt") if not line.startswith("#")][0]
    P, pxx, pyy, pxy, ncontacts, fmax = map(float, row[3:9])
    p = -obs["sigma"].T
    # stress0.txt has 13 significant digits and numpy reproduces it to ~1e-13 (README): 1e-10
    assert p[0, 0] == pytest.approx(pxx, rel=1e-10)
    assert p[1, 1] == pytest.approx(pyy, rel=1e-10)
    assert p[0, 1] == pytest.approx(pxy, abs=1e-10 * P)
    assert p[1, 0] == pytest.approx(pxy, abs=1e-10 * P)
    assert obs["P"] == pytest.approx(P, rel=1e-10)
    assert obs["contacts"] == ncontacts == 1994  # the closest pair is 3.6e-4 from touching
    force, _ = sim.compute_forces()
    # LAMMPS's fmax is the largest force component, printed with 13 digits
    assert np.max(np.abs(force)) == pytest.approx(fmax, rel=1e-10)


def test_forces_at_step_0(dump):
    state = load("traj_initial.data", with_velocities=True)
    force, torque = Simulation(state, FRICTIONLESS).compute_forces()
    ref = dump[0][:, 5:7]
    # the dump prints 16 digits; the inputs are exact doubles: agreement to ~1e-15 of max|F|
    assert np.max(np.abs(force - ref)) <= 1e-12 * np.max(np.abs(ref))
    assert np.all(torque == 0.0)


@pytest.fixture(scope="module")
def run_100():
    state = load("traj_initial.data", with_velocities=True)
    sim = Simulation(state, FRICTIONLESS)
    start = sim.observables()
    sim.run_md(100, DT)
    return sim, start


def test_velocity_verlet_trajectory_100_steps(run_100, dump):
    sim, _ = run_100
    ref = dump[100]
    box = sim.state.box
    dx = sim.state.positions - ref[:, 1:3]
    dx -= box * np.round(dx / box)  # LAMMPS wraps when it rebuilds, granmod never does
    # README: a numpy twin matches to 7e-15; rounding differences grow to ~1e-13 by step 100, while
    # a model difference (mass, dt, update order) shows at ~1e-5 after one step
    assert np.max(np.abs(dx)) <= 1e-9
    assert np.max(np.abs(sim.state.velocities - ref[:, 3:5])) <= 1e-9
    assert np.max(np.abs(sim.force - ref[:, 5:7])) <= 1e-9


def test_energy_at_steps_0_and_100(run_100):
    sim, start = run_100
    rows = {int(r[0]): r for r in np.loadtxt(DATA / "energy.txt")}
    for step, obs in ((0, start), (100, sim.observables())):
        _, ke, _, u, e, ncontacts = rows[step][:6]
        # energy.txt has 13 significant digits; the states agree to ~1e-13 (above)
        assert obs["kinetic_energy"] == pytest.approx(ke, rel=1e-10)
        assert obs["elastic_energy"] == pytest.approx(u, rel=1e-10)
        assert obs["kinetic_energy"] + obs["elastic_energy"] == pytest.approx(e, rel=1e-10)
        assert obs["contacts"] == ncontacts


def test_the_naive_twin_agrees_with_lammps_too(dump):
    # so that the twin is checked independently of the engine it checks
    state = load("traj_initial.data")
    ref = naive_forces(state.positions, state.radii, state.masses, state.box, kn=1.0)
    assert len(ref["contacts"]) == 1994
    # the same limits as for the engine above: 16 printed digits, 13 digits in stress0.txt
    assert np.max(np.abs(ref["force"] - dump[0][:, 5:7])) <= 1e-12 * np.max(np.abs(ref["force"]))
    row = [line.split() for line in open(DATA / "stress0.txt") if not line.startswith("#")][0]
    pxx, pyy = float(row[4]), float(row[5])
    assert -ref["sigma"][0, 0] == pytest.approx(pxx, rel=1e-10)
    assert -ref["sigma"][1, 1] == pytest.approx(pyy, rel=1e-10)
