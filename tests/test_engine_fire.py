"""FIRE 2.0 brings a frictional packing to force and torque balance."""

import numpy as np
import pytest

from granular_cli.simulation import Simulation
from granular_cli.packing import random_packing
from granular_cli.state import ContactLaw

FTOL = 1e-6


@pytest.fixture(scope="module")
def relaxed():
    sim = Simulation(random_packing(400, 0.86), ContactLaw(kn=1.0, kt=0.5, mu=1.0))
    result = sim.relax(ftol=FTOL)
    return sim, result


def test_fire_converges_to_static_balance(relaxed):
    sim, result = relaxed
    assert result.converged, result
    # checked from the contacts alone (positions and springs), not from the kernel's own forces
    force, torque = sim.static_residual()
    c = sim.contacts()
    mean_fn = float(np.mean(c.fn))
    assert mean_fn == pytest.approx(result.mean_fn, rel=1e-12)  # one sum in two orders
    # FIRE stops at max(|F|, |T|/a) <= ftol <|f_n|>; recomputing the sums adds only round-off
    # (~1e-16 of the contact forces ~0.1)
    limit = FTOL * mean_fn + 1e-14
    assert np.max(np.hypot(*force.T)) <= limit
    assert np.max(np.abs(torque) / sim.state.radii) <= limit
    # and the kernel's last forces are the same sums in another order (FIRE ends undamped, at rest)
    np.testing.assert_allclose(sim.force, force, rtol=0, atol=1e-14)
    np.testing.assert_allclose(sim.torque, torque, rtol=0, atol=1e-14)


def test_relaxed_packing_is_jammed_and_frictional(relaxed):
    # the balance above is not trivial: a compressed, connected network that carries tangential load
    sim, _ = relaxed
    obs = sim.observables()
    c = sim.contacts()
    assert obs["P"] > 1e-3 and obs["z_nonrattler"] > 3.0
    assert np.max(np.abs(c.ft)) > 0.1 * np.max(c.fn)
    assert obs["max_force"] <= FTOL * obs["mean_fn"] + 1e-14


def test_a_relaxed_state_relaxes_in_no_iteration_and_stays_put():
    """Relaxing what is relaxed does nothing, whether its forces are current (a second relax
    right after one) or were just evaluated: the criterion needs the mean |f_n|, which the
    forces give, so they are evaluated first rather than taking a FIRE step without it."""
    sim = Simulation(random_packing(400, 0.86), ContactLaw(kn=1.0, kt=0.5, mu=1.0))
    first = sim.relax(ftol=FTOL)
    assert first.converged and first.iterations > 100
    positions, spring = sim.state.positions.copy(), sim.spring.copy()
    for again in (lambda: None, sim.compute_forces):
        again()
        result = sim.relax(ftol=FTOL)
        assert result.converged and result.iterations == 0, result
        assert result.mean_fn == pytest.approx(first.mean_fn, rel=1e-12)
        assert result.contacts == first.contacts
        assert np.array_equal(sim.state.positions, positions)
        np.testing.assert_allclose(sim.spring, spring, rtol=0, atol=1e-15)
