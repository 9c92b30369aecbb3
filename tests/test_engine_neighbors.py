"""The Verlet list keeps every touching pair, whatever the motion and the box deformation."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from granular_cli.engine.neighbors import _build_brute, _build_brute_tilted, build
from granular_cli.simulation import Simulation
from granular_cli.packing import random_packing
from granular_cli.state import ContactLaw
from naive import touching_pairs

LAWS = [ContactLaw(kn=1.0, kt=0.0, mu=0.0),
        ContactLaw(kn=1.0, kt=0.5, mu=0.5),
        ContactLaw(kn=1.0, kt=0.5, mu=0.5, gamma_n=0.5, gamma_t=0.25)]


def engine_touching(sim):
    c = sim.contacts()
    return sorted((int(c.i[k]), int(c.j[k]), int(c.shift[k, 0]), int(c.shift[k, 1]))
                  for k in range(c.count))


def brute_touching(state):
    return [key for key, _ in touching_pairs(state.positions, state.radii, state.box)]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(2, 90), phi=st.floats(0.4, 1.1), seed=st.integers(0, 2**16),
       skin=st.floats(0.02, 1.0), law=st.sampled_from(LAWS), aspect=st.floats(0.5, 2.0),
       moves=st.lists(st.tuples(st.integers(1, 150), st.floats(-0.25, 0.15),
                                st.floats(-0.4, 0.4)), min_size=1, max_size=5))
def test_list_finds_exactly_the_touching_pairs(n, phi, seed, skin, law, aspect, moves):
    state = random_packing(n, phi, seed=seed, aspect=aspect)
    rng = np.random.default_rng(seed)
    state.velocities[:] = rng.normal(0.0, 0.2, (n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.2, n)
    sim = Simulation(state, law, skin=skin)
    assert engine_touching(sim) == brute_touching(state)
    for nsteps, eps_v, gamma in moves:
        sim.run_md(nsteps)
        assert engine_touching(sim) == brute_touching(state)
        sim.set_strain(eps_v, gamma)  # an affine jump of the box, positions and springs
        assert engine_touching(sim) == brute_touching(state)
        sim.compute_forces()
        assert np.all(np.isfinite(sim.force))


def test_cell_list_and_brute_force_build_the_same_list():
    # the cell list (large box) and the all-images search (small box) must agree where both apply
    state = random_packing(300, 0.8, seed=3)
    cells = build(state.positions, state.radii, state.box, 0.4)
    brute = _build_brute(state.positions, state.radii, state.box, 0.4, 1, 1)
    for a, b in zip(cells, brute):
        assert np.array_equal(a, b)


def test_a_list_beyond_its_first_allocation_grows_and_is_the_brute_force_one():
    # a thick skin: more than the 4 entries a disk the build allocates at first, so the arrays
    # grow (between rows) while the rows are filled; straight and tilted cells alike
    state = random_packing(300, 0.8, seed=4)
    skin = 2.2
    cells = build(state.positions, state.radii, state.box, skin)
    assert len(cells[1]) > 4 * state.n + 16
    brute = _build_brute(state.positions, state.radii, state.box, skin, 1, 1)
    for a, b in zip(cells, brute):
        assert np.array_equal(a, b)
    tilt = 0.3 * state.box[0]
    tilted = build(state.positions, state.radii, state.box, skin, tilt)
    assert len(tilted[1]) > 4 * state.n + 16
    brute = _build_brute_tilted(state.positions, state.radii, state.box[0], state.box[1], tilt,
                                skin)
    for a, b in zip(tilted, brute):
        assert np.array_equal(a, b)


def test_results_do_not_depend_on_the_rebuild_schedule():
    # the list is canonical (rows sorted by (j, sx, sy)) and force sums skip pairs that do not
    # touch, so a thin skin (many rebuilds) and a thick one (few) give bitwise the same trajectory
    law = LAWS[2]
    state = random_packing(200, 0.9, seed=8)
    rng = np.random.default_rng(8)
    state.velocities[:] = rng.normal(0.0, 0.1, (state.n, 2))
    thin, thick = Simulation(state.copy(), law, skin=0.05), Simulation(state.copy(), law, skin=1.5)
    builds = [sim.run_md(300) for sim in (thin, thick)]
    assert builds[0] > 3 * builds[1]
    for sim in (thin, thick):
        sim.set_strain(-0.02, 0.03)
        sim.run_md(100)
    assert np.array_equal(thin.state.positions, thick.state.positions)
    assert np.array_equal(thin.state.angular_velocities, thick.state.angular_velocities)
    a, b = thin.contacts(), thick.contacts()
    assert np.array_equal(a.ft, b.ft) and np.array_equal(a.shift, b.shift)
    # FIRE too: its back-steps and list rebuilds carry the springs alike
    results = [sim.relax(ftol=1e-4, max_iter=20_000) for sim in (thin, thick)]
    assert results[0] == results[1] and results[0].converged
    assert thin.nlist.builds > thick.nlist.builds
    assert np.array_equal(thin.state.positions, thick.state.positions)
    assert np.array_equal(thin.contacts().ft, thick.contacts().ft)
