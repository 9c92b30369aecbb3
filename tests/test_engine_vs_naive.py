"""The engine against its naive twin (tests/naive.py) on random and hand-made configurations.

Compared: forces, torques, the springs after the update (including sliding pairs and pairs that
stop touching), the contact set, the stress ``observables()["sigma"]`` and the elastic energy.
``disp``/``dtheta`` (the Simulation's increments since the last evaluation) are set by hand to
feed a slip to the kernel; a short MD run checks that the integrator feeds the same slips.
"""

import numpy as np
import pytest

from granular_cli.engine._config import ENTRY_CHUNK
from granular_cli.simulation import Simulation
from granular_cli.packing import random_packing
from granular_cli.state import ContactLaw, State
from naive import engine_springs, naive_of, naive_verlet, random_springs, with_history

# Same formulas, evaluated in the same order up to a few reassociations: the two agree to
# round-off, ~1e-16 relative per pair and a few contacts per disk; 1e-12 leaves a wide margin.
RTOL = 1e-12

LAWS = {
    "frictionless": ContactLaw(kn=1.0, kt=0.0, mu=0.0),
    "frictionless_damped": ContactLaw(kn=2.0, kt=0.0, mu=0.0, gamma_n=0.3),
    "frictional": ContactLaw(kn=1.0, kt=0.5, mu=0.4),
    "frictional_damped": ContactLaw(kn=1.0, kt=0.7, mu=0.6, gamma_n=0.3, gamma_t=0.2),
}


def _close(actual, expected, what):
    expected = np.asarray(expected, float)
    scale = max(float(np.max(np.abs(expected), initial=0.0)), 1e-300)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=RTOL * scale, err_msg=what)


def _randomise(state, law, rng, unwrap=True):
    """Random velocities, spins, slips and springs; positions moved by whole box periods."""
    n = state.n
    if unwrap:  # the engine never wraps positions; the image shifts must absorb this
        state.positions += rng.integers(-3, 4, (n, 2)) * state.box
    state.velocities[:] = rng.normal(0.0, 0.05, (n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, n)
    disp = rng.normal(0.0, 0.01, (n, 2))
    dtheta = rng.normal(0.0, 0.01, n)
    springs = random_springs(state, law, rng) if law.frictional else {}
    return with_history(state, springs), springs, disp, dtheta


def compare_with_naive(state, law, springs, disp, dtheta):
    ref = naive_of(state, law, springs, disp, dtheta)
    sim = Simulation(state.copy(), law)
    sim.disp[:] = disp
    sim.dtheta[:] = dtheta
    force, torque = sim.compute_forces()
    _close(force, ref["force"], "force")
    _close(torque, ref["torque"], "torque")

    c = sim.contacts()
    keys = [(int(c.i[k]), int(c.j[k]), int(c.shift[k, 0]), int(c.shift[k, 1]))
            for k in range(c.count)]
    assert sorted(keys) == ref["contacts"]
    if law.frictional:
        got = engine_springs(sim)
        assert sorted(got) == sorted(ref["springs"])
        _close([got[k] for k in sorted(got)], [ref["springs"][k] for k in sorted(got)], "springs")
        if not law.damped:  # Contacts.sliding is a static flag: |kt s| at mu kn d
            assert sorted(k for k, s in zip(keys, c.sliding) if s) == sorted(ref["sliding"])
        # list entries that do not touch keep no spring
        everything = engine_springs(sim, touching_only=False)
        assert all(everything[k] == 0.0 for k in everything if k not in got)
    obs = sim.observables(c)
    _close(obs["sigma"], ref["sigma"], "sigma")
    assert obs["elastic_energy"] == pytest.approx(ref["energy"], rel=RTOL)
    assert obs["contacts"] == len(ref["contacts"])
    return ref


@pytest.mark.parametrize("law_name", LAWS)
@pytest.mark.parametrize("seed", [0, 1])
def test_random_packing_with_overlaps(law_name, seed):
    law = LAWS[law_name]
    rng = np.random.default_rng(100 + seed)
    state = random_packing(150, 0.95, seed=seed, aspect=1.3)
    state, springs, disp, dtheta = _randomise(state, law, rng)
    ref = compare_with_naive(state, law, springs, disp, dtheta)
    assert len(ref["contacts"]) > 150  # a dense, overlapping packing
    # some contacts cross the boundary of the box
    assert any(k[2] != 0 or k[3] != 0 for k in ref["contacts"])
    if law.frictional:
        assert 10 < len(ref["sliding"]) < len(ref["contacts"]) - 10  # both kinds are tested


@pytest.mark.parametrize("law_name", ["frictionless", "frictional_damped"])
@pytest.mark.parametrize("n", [2, 3, 4])
def test_tiny_box_with_many_images(law_name, n):
    law = LAWS[law_name]
    rng = np.random.default_rng(n)
    multi = self_images = 0
    for _ in range(6):
        box = rng.uniform(1.2, 3.5, 2)  # narrower than 2 diameters: disks meet several images
        state = State.from_radii(rng.uniform(0.0, 1.0, (n, 2)) * box, rng.uniform(0.8, 1.2, n), box)
        state, springs, disp, dtheta = _randomise(state, law, rng)
        ref = compare_with_naive(state, law, springs, disp, dtheta)
        pairs = [k[:2] for k in ref["contacts"]]
        multi += sum(pairs.count(p) > 1 for p in set(pairs) if p[0] != p[1])
        self_images += sum(p[0] == p[1] for p in pairs)
    assert multi > 0 and self_images > 0  # the configurations did exercise what they are for


def test_rows_longer_than_a_chunk_of_the_pair_pass():
    # a large disk ringed by a thousand small ones that overlap its rim: its row of the list
    # holds more entries than two chunks of the pair pass, so its sums continue across chunks
    law = LAWS["frictional_damped"]
    rng = np.random.default_rng(7)
    box = np.array([60.0, 60.0])
    big = 20.0
    angle = rng.uniform(0.0, 2.0 * np.pi, 1000)
    dist = big + rng.uniform(-0.5, 0.3, 1000)
    ring = np.c_[30.0 + dist * np.cos(angle), 30.0 + dist * np.sin(angle)]
    x = np.vstack([[30.0, 30.0], ring, rng.uniform(0.0, 1.0, (100, 2)) * box])
    radii = np.concatenate([[big], rng.uniform(0.4, 0.6, 1100)])
    state, springs, disp, dtheta = _randomise(State.from_radii(x, radii, box), law, rng)
    ref = compare_with_naive(state, law, springs, disp, dtheta)
    rows = np.diff(Simulation(state.copy(), law).nlist.row_start)
    assert rows.max() > 2 * ENTRY_CHUNK
    assert sum(1 for k in ref["contacts"] if 0 in k[:2]) > 2 * ENTRY_CHUNK  # the large disk's
    assert 10 < len(ref["sliding"]) < len(ref["contacts"]) - 10


def test_hand_made_pairs_across_corners_and_edges():
    # disks near the four corners and two edges of the box, touching across the boundaries
    box = np.array([10.0, 8.0])
    positions = [[0.2, 0.3], [9.6, 0.1], [0.1, 7.5], [9.7, 7.8], [5.0, 0.2], [5.3, 7.4]]
    state = State.from_radii(positions, [0.6, 0.55, 0.5, 0.45, 0.5, 0.5], box)
    law = LAWS["frictional_damped"]
    rng = np.random.default_rng(7)
    state, springs, disp, dtheta = _randomise(state, law, rng, unwrap=False)
    ref = compare_with_naive(state, law, springs, disp, dtheta)
    # worked out by hand: every corner disk touches the other three through the boundaries
    assert ref["contacts"] == [(0, 1, -1, 0), (0, 2, 0, -1), (0, 3, -1, -1), (1, 2, 1, -1),
                               (1, 3, 0, -1), (2, 3, -1, 0), (4, 5, 0, -1)]


def _naive_verlet_frictional(state, law, springs, dt, nsteps):
    """Velocity Verlet with rotations, as engine/integrate.py's loop: kick, drift, force, kick."""
    x, v, w = state.positions.copy(), state.velocities.copy(), state.angular_velocities.copy()
    m, inertia = state.masses[:, None], state.inertia

    def evaluate(x, v, w, springs, disp, dtheta):
        s = state.copy()
        s.positions[:], s.velocities[:], s.angular_velocities[:] = x, v, w
        return naive_of(s, law, springs, disp, dtheta)

    ref = evaluate(x, v, w, springs, None, None)
    for _ in range(nsteps):
        v = v + 0.5 * dt * ref["force"] / m
        w = w + 0.5 * dt * ref["torque"] / inertia
        disp, dtheta = dt * v, dt * w
        x = x + disp
        ref = evaluate(x, v, w, ref["springs"], disp, dtheta)
        v = v + 0.5 * dt * ref["force"] / m
        w = w + 0.5 * dt * ref["torque"] / inertia
    return x, v, w, ref


def test_md_steps_feed_the_same_slips_as_the_twin():
    law = LAWS["frictional_damped"]
    rng = np.random.default_rng(11)
    state = random_packing(60, 0.9, seed=3)
    state, springs, _, _ = _randomise(state, law, rng)
    dt, nsteps = 0.05 * np.sqrt(state.masses.min()), 30
    x, v, w, ref = _naive_verlet_frictional(state, law, springs, dt, nsteps)
    sim = Simulation(state.copy(), law, skin=0.05)
    assert sim.run_md(nsteps, dt) > 2  # with list rebuilds (and springs carried) on the way
    _close(sim.state.positions - state.positions, x - state.positions, "displacement")
    _close(sim.state.velocities, v, "velocity")
    _close(sim.state.angular_velocities, w, "spin")
    _close(sim.force, ref["force"], "force")
    got = engine_springs(sim)
    assert sorted(got) == sorted(ref["springs"])
    _close([got[k] for k in sorted(got)], [ref["springs"][k] for k in sorted(got)], "springs")


def test_frictionless_md_matches_the_naive_verlet():
    law = LAWS["frictionless"]
    state = random_packing(60, 0.9, seed=5)
    state.velocities[:] = np.random.default_rng(5).normal(0.0, 0.05, (state.n, 2))
    dt, nsteps = 0.05 * np.sqrt(state.masses.min()), 30
    x, v = naive_verlet(state.positions, state.velocities, state.radii, state.masses, state.box,
                        law.kn, dt, nsteps)
    sim = Simulation(state.copy(), law, skin=0.05)
    assert sim.run_md(nsteps, dt) > 2
    _close(sim.state.positions - state.positions, x - state.positions, "displacement")
    _close(sim.state.velocities, v, "velocity")
    assert np.all(sim.state.angular_velocities == 0.0)  # no rotations without friction
