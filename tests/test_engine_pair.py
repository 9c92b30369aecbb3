"""One or two contacts, with every number worked out by hand.

The law (engine/contact.py): ``n`` from ``i`` to ``j``, ``t = (-n_y, n_x)``; the force on ``i`` is
``-f_n n + f_t t`` with ``f_n = kn d - gamma_n m_eff v_n``; the spring advances by the slip
``t . (disp_j - disp_i) - a_i dtheta_i - a_j dtheta_j`` and ``f_t = kt s + gamma_t m_eff v_t`` is
capped at ``mu |f_n|``; both disks get the torque ``a f_t``. Stress ``(1/V) sum f_a l_b``.

The masses are 2 (``m_eff = 1``). ``disp`` and ``dtheta`` are the Simulation's work arrays for the
increments the integrator made since the last force evaluation; setting them by hand feeds a
known slip to the force kernel.
"""

import numpy as np
import pytest

from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw, State

# The inputs are short decimals, not exact binary fractions: results carry ~1e-16 relative error.
TOL = 1e-14

FRICTIONLESS = ContactLaw(kn=1.0, kt=0.0, mu=0.0)
FRICTIONAL = ContactLaw(kn=1.0, kt=0.5, mu=1.0)


def make_sim(positions, radii, box, law, springs=None, v=None, w=None):
    n = len(radii)
    state = State(positions=np.array(positions, float), velocities=np.zeros((n, 2)),
                  angular_velocities=np.zeros(n), radii=np.array(radii, float),
                  masses=np.full(n, 2.0), inertia=np.full(n, 1.0), box=np.array(box, float),
                  box_ref=np.array(box, float))
    if v is not None:
        state.velocities[:] = v
    if w is not None:
        state.angular_velocities[:] = w
    if springs:
        keys = sorted(springs)
        state.contact_pairs = np.array([k[:2] for k in keys])
        state.contact_shifts = np.array([k[2:] for k in keys])
        state.tangential_spring = np.array([springs[k] for k in keys])
    return Simulation(state, law)


def check(sim, force, torque, energy, sigma):
    f, t = sim.compute_forces()
    np.testing.assert_allclose(f, force, rtol=0, atol=TOL)
    np.testing.assert_allclose(t, torque, rtol=0, atol=TOL)
    obs = sim.observables()
    assert obs["elastic_energy"] == pytest.approx(energy, rel=0, abs=TOL)
    np.testing.assert_allclose(obs["sigma"], np.array(sigma) / sim.state.volume, rtol=0, atol=TOL)
    return obs


# -- normal force only ----------------------------------------------------------------------------

def test_normal_force_of_a_3_4_5_pair():
    # l = (1.2, 1.6), |l| = 2, radii 1.1 + 1.4: overlap 0.5, n = (0.6, 0.8), f_n = kn * 0.5
    sim = make_sim([[5.0, 5.0], [6.2, 6.6]], [1.1, 1.4], [20.0, 20.0],
                   ContactLaw(kn=3.0, kt=0.0, mu=0.0))
    obs = check(sim, force=[[-0.9, -1.2], [0.9, 1.2]], torque=[0.0, 0.0],
                energy=0.5 * 3.0 * 0.25,
                sigma=[[-0.9 * 1.2, -0.9 * 1.6], [-1.2 * 1.2, -1.2 * 1.6]])
    assert obs["contacts"] == 1
    assert obs["P"] > 0  # compression: P = -(s11 + s22) / 2 > 0
    c = sim.contacts()
    assert (c.i[0], c.j[0]) == (0, 1) and c.shift.tolist() == [[0, 0]]
    assert c.overlap[0] == pytest.approx(0.5, abs=TOL)
    assert c.fn[0] == pytest.approx(1.5, abs=TOL)


def test_normal_damping_acts_on_the_approach_velocity_only_in_the_dynamic_force():
    # j approaches at v_n = (v_j - v_i) . n = -0.5: f_n = 0.5 - gamma_n m_eff v_n = 0.5 + 0.2 * 0.5
    law = ContactLaw(kn=1.0, kt=0.0, mu=0.0, gamma_n=0.2)
    sim = make_sim([[5.0, 5.0], [6.2, 6.6]], [1.1, 1.4], [20.0, 20.0], law,
                   v=[[0.0, 0.0], [-0.3, -0.4]])
    # the stress and energy are static: kn * overlap only
    check(sim, force=[[-0.36, -0.48], [0.36, 0.48]], torque=[0.0, 0.0], energy=0.125,
          sigma=[[-0.3 * 1.2, -0.3 * 1.6], [-0.4 * 1.2, -0.4 * 1.6]])


def test_disks_that_do_not_touch_feel_nothing():
    sim = make_sim([[5.0, 5.0], [7.0001, 5.0]], [1.0, 1.0], [20.0, 20.0], FRICTIONAL,
                   springs={(0, 1, 0, 0): 0.3})
    check(sim, force=np.zeros((2, 2)), torque=[0.0, 0.0], energy=0.0, sigma=np.zeros((2, 2)))
    assert sim.contacts().count == 0
    assert np.all(sim.spring == 0.0)  # a pair that stops touching loses its spring


# -- tangential spring ----------------------------------------------------------------------------
# i at (5, 5), j at (6.8, 5), radii 1: overlap 0.2, n = (1, 0), t = (0, 1), f_n = 0.2, cap 0.2.

PAIR = dict(positions=[[5.0, 5.0], [6.8, 5.0]], radii=[1.0, 1.0], box=[20.0, 20.0])


def _slip(sim):
    sim.disp[1] = [0.0, 0.05]  # j moves along +t by 0.05
    sim.dtheta[:] = [0.01, 0.02]  # slip 0.05 - 1 * 0.01 - 1 * 0.02 = 0.02


def test_sticking_spring_advances_by_the_slip():
    sim = make_sim(**PAIR, law=FRICTIONAL, springs={(0, 1, 0, 0): 0.1})
    _slip(sim)
    # s = 0.1 + 0.02, f_t = 0.5 * 0.12 = 0.06 < 0.2: force on i = -0.2 n + 0.06 t
    obs = check(sim, force=[[-0.2, 0.06], [0.2, -0.06]], torque=[0.06, 0.06],
                energy=0.5 * 0.04 + 0.5 * 0.5 * 0.12**2,
                sigma=[[-0.2 * 1.8, 0.0], [0.06 * 1.8, 0.0]])
    c = sim.contacts()
    assert c.ft[0] == pytest.approx(0.06, abs=TOL)
    assert not c.sliding[0]
    assert obs["max_torque"] == pytest.approx(0.06, abs=TOL)
    # a second evaluation without motion leaves the spring where it is
    sim.compute_forces()
    assert sim.spring[0] == pytest.approx(0.12, abs=TOL)


@pytest.mark.parametrize("s0, ft, s_after", [(0.5, 0.2, 0.4), (-0.7, -0.2, -0.4)])
def test_sliding_spring_is_rescaled_onto_the_coulomb_cap(s0, ft, s_after):
    sim = make_sim(**PAIR, law=FRICTIONAL, springs={(0, 1, 0, 0): s0})
    _slip(sim)
    # trial f_t = 0.5 (s0 + 0.02) exceeds mu f_n = 0.2: f_t = +-0.2 and s = f_t / kt
    check(sim, force=[[-0.2, ft], [0.2, -ft]], torque=[ft, ft],
          energy=0.5 * 0.04 + 0.5 * 0.5 * s_after**2,
          sigma=[[-0.2 * 1.8, 0.0], [ft * 1.8, 0.0]])
    assert sim.spring[0] == pytest.approx(s_after, abs=TOL)
    assert sim.contacts().sliding[0]


def test_tangential_damping_enters_the_cap_and_the_rescaled_spring():
    law = ContactLaw(kn=1.0, kt=0.5, mu=1.0, gamma_t=0.5)
    sim = make_sim(**PAIR, law=law, springs={(0, 1, 0, 0): 0.5}, v=[[0.0, 0.0], [0.0, 0.1]])
    _slip(sim)
    # v_t = 0.1, damping 0.5 * 1 * 0.1 = 0.05; trial 0.5 * 0.52 + 0.05 = 0.31 > 0.2:
    # f_t = 0.2 and s = (0.2 - 0.05) / 0.5 = 0.3; the static stress uses kt s = 0.15
    check(sim, force=[[-0.2, 0.2], [0.2, -0.2]], torque=[0.2, 0.2],
          energy=0.5 * 0.04 + 0.5 * 0.5 * 0.3**2,
          sigma=[[-0.2 * 1.8, 0.0], [0.15 * 1.8, 0.0]])
    assert sim.spring[0] == pytest.approx(0.3, abs=TOL)


def test_rolling_enters_the_tangential_velocity_with_both_radii():
    # w_i = 0.02 turns i's contact point along +t: v_t = -a_i w_i = -0.02, damping -0.01
    law = ContactLaw(kn=1.0, kt=0.5, mu=1.0, gamma_t=0.5)
    sim = make_sim(**PAIR, law=law, springs={(0, 1, 0, 0): 0.1}, w=[0.02, 0.0])
    check(sim, force=[[-0.2, 0.04], [0.2, -0.04]], torque=[0.04, 0.04],
          energy=0.5 * 0.04 + 0.5 * 0.5 * 0.1**2,
          sigma=[[-0.2 * 1.8, 0.0], [0.05 * 1.8, 0.0]])


# -- periodic images ------------------------------------------------------------------------------

@pytest.mark.parametrize("xj, shift", [(9.5, -1), (-0.5, 0), (19.5, -2), (-10.5, 1)])
def test_pair_across_the_boundary_with_unwrapped_positions(xj, shift):
    # L = 10, radii 0.5: l = x_j + shift L - x_i = -0.8 whichever image x_j is stored at
    sim = make_sim([[0.3, 5.0], [xj, 5.0]], [0.5, 0.5], [10.0, 10.0], FRICTIONAL,
                   springs={(0, 1, shift, 0): 0.1})
    # n = (-1, 0), t = (0, -1); f_n = 0.2, f_t = 0.05: force on i = (0.2, -0.05)
    check(sim, force=[[0.2, -0.05], [-0.2, 0.05]], torque=[0.025, 0.025],
          energy=0.5 * 0.04 + 0.5 * 0.5 * 0.01,
          sigma=[[0.2 * -0.8, 0.0], [-0.05 * -0.8, 0.0]])
    assert sim.contacts().shift.tolist() == [[shift, 0]]


def test_disk_touching_its_own_image():
    # box 1.8 wide, radius 1: the disk touches its image at shift (1, 0), overlap 0.2; the contact
    # is listed once. The forces cancel, the torque counts both contact points.
    sim = make_sim([[0.4, 2.0], [1.3, 7.0]], [1.0, 0.2], [1.8, 10.0], FRICTIONAL,
                   springs={(0, 0, 1, 0): 0.1})
    sim.dtheta[0] = 0.01  # slip -a dtheta - a dtheta = -0.02: s = 0.08, f_t = 0.04
    check(sim, force=np.zeros((2, 2)), torque=[2 * 0.04, 0.0],
          energy=0.5 * 0.04 + 0.5 * 0.5 * 0.08**2,
          sigma=[[-0.2 * 1.8, 0.0], [0.04 * 1.8, 0.0]])
    c = sim.contacts()
    assert [(c.i[k], c.j[k], *c.shift[k]) for k in range(c.count)] == [(0, 0, 1, 0)]


def test_pair_touching_two_images_of_each_other():
    # box 3 wide, radii 1 and 0.8: j at +1.4 (overlap 0.4) and at 1.4 - 3 = -1.6 (overlap 0.2)
    sim = make_sim([[0.0, 5.0], [1.4, 5.0]], [1.0, 0.8], [3.0, 10.0], FRICTIONLESS)
    check(sim, force=[[-0.4 + 0.2, 0.0], [0.4 - 0.2, 0.0]], torque=[0.0, 0.0],
          energy=0.5 * (0.4**2 + 0.2**2),
          sigma=[[-0.4 * 1.4 + 0.2 * -1.6, 0.0], [0.0, 0.0]])
    c = sim.contacts()
    assert sorted(c.shift[:, 0].tolist()) == [-1, 0]
