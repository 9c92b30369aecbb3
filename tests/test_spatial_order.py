"""Spatial order changes the labels, not the physics: a packing relabelled in cell order has the
same forces, torques, stress and contacts (after un-permuting, to round-off: the sums add the
same terms in another order), and the same MD trajectory to round-off growth."""

import numpy as np

from granular_cli.packing import random_packing, spatial_order
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw
from naive import random_springs, with_history

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5, gamma_n=0.1, gamma_t=0.05)


def relabelled(state):
    """The state in cell order and the permutation: ``sorted.x[q] == state.x[order[q]]``."""
    out = spatial_order(state)
    order = np.array([int(np.flatnonzero((state.positions == p).all(axis=1))[0])
                      for p in out.positions])
    return out, order


def test_cell_order_is_a_permutation_that_keeps_neighbours_close():
    state = random_packing(4000, 0.85, seed=5)
    ordered, order = relabelled(state)
    assert sorted(order) == list(range(state.n))
    for name in ("positions", "radii", "masses", "inertia"):
        assert np.array_equal(getattr(ordered, name), getattr(state, name)[order])
    # partners' index distance: random labels ~ N/3 on average, cell order a few rows of cells
    sim_a, sim_b = Simulation(state, LAW), Simulation(ordered, LAW)
    gaps = [np.mean(np.abs(s.contacts().j - s.contacts().i)) for s in (sim_a, sim_b)]
    assert gaps[1] < gaps[0] / 10


def test_forces_stress_and_contacts_are_the_same_after_unpermuting():
    state = random_packing(1500, 0.88, seed=6)
    with_history(state, random_springs(state, LAW, np.random.default_rng(1)))
    state.velocities[:] = np.random.default_rng(2).normal(0.0, 0.05, (state.n, 2))
    ordered, order = relabelled(state)
    ordered.contact_pairs, ordered.contact_shifts, ordered.tangential_spring = (
        _relabel_history(state, order))
    a, b = Simulation(state.copy(), LAW), Simulation(ordered.copy(), LAW)
    fa, ta = a.compute_forces()
    fb, tb = b.compute_forces()
    scale = np.max(np.abs(fa))
    np.testing.assert_allclose(fb, fa[order], rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(tb, ta[order], rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(b.observables()["sigma"], a.observables()["sigma"], rtol=1e-12)
    assert a.contacts().count == b.contacts().count
    for sim in (a, b):
        sim.run_md(200)
    np.testing.assert_allclose(b.state.positions, a.state.positions[order], rtol=0, atol=1e-9)


def _relabel_history(state, order):
    """The contact history in the new labels (pairs i <= j, as the checkpoint stores them)."""
    new_of = np.empty(state.n, np.int64)
    new_of[order] = np.arange(state.n)
    pairs = new_of[state.contact_pairs]
    shifts = state.contact_shifts.copy()
    springs = state.tangential_spring.copy()
    swap = pairs[:, 0] > pairs[:, 1]
    pairs[swap] = pairs[swap][:, ::-1]
    shifts[swap] = -shifts[swap]  # the branch from the other end: l -> -l
    springs[swap] = springs[swap]  # the same slip of the contact points seen from either disk
    return pairs, shifts, springs


def test_a_relaxed_packing_comes_in_spatial_order():
    """FIRE moves the disks of a random start across cells (38% of the slots out of order after
    relaxing a sorted start, at N = 1e5 12% slower MD): the packing is sorted once relaxed."""
    from granular_cli.packing import relaxed_packing

    state = relaxed_packing(3000, LAW, 0.85, seed=0, ftol=1e-4)
    assert Simulation(state, LAW, resort=True).disorder() == 0.0
    # the same disks where the relaxation left them, only relabelled
    relaxed = spatial_order(random_packing(3000, 0.85, seed=0))
    Simulation(relaxed, LAW).relax(ftol=1e-4)
    assert Simulation(relaxed, LAW, resort=True).disorder() > 0.2
    key = lambda s: np.lexsort((s.radii, s.positions[:, 1], s.positions[:, 0]))  # noqa: E731
    for name in ("positions", "radii", "masses"):
        assert np.array_equal(getattr(state, name)[key(state)], getattr(relaxed, name)[key(relaxed)])
