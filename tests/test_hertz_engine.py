"""The Hertz-Mindlin law (LAMMPS gran/hertz/history) in the engine: pair cases worked out by hand,
F = -grad U, a naive twin on random packings, serial == parallel, and the time-step bound.

The law (laws.py, engine/contact.py): with the Hertz factor ``p = sqrt(R_eff d)``,
``R_eff = a_i a_j / (a_i + a_j)``, ``f_n = p (kn d - gamma_n m_eff v_n)`` and
``f_t = p (kt s + gamma_t m_eff v_t)``, capped at ``mu |f_n|`` (the whole normal force); on the
cap the spring is rescaled so that ``p (kt s + damp) = +-mu |f_n|``, unless it is zero (then, as
in LAMMPS, there is no tangential force). Frame and signs as in
tests/test_engine_pair.py: the force on ``i`` is ``-f_n n + f_t t``, both disks get ``a f_t``.
"""

import math

import numpy as np
import pytest

from granular_cli.errors import SimulationError
from granular_cli.packing import random_packing
from granular_cli.simulation import PARALLEL_MIN_PARTICLES, Simulation
from granular_cli.state import ContactLaw, State
from granular_cli.timestep import stability_dt
from naive import engine_springs, random_springs, touching_pairs, with_history

# Short decimal inputs are not exact binary fractions: ~1e-16 relative error per operation.
TOL = 1e-14
# The engine and the naive twin: the same formulas up to a few reassociations, a few contacts
# per disk: ~1e-16 relative; 1e-12 leaves a wide margin.
RTOL = 1e-12


def hertz(**kw) -> ContactLaw:
    return ContactLaw(name="hertz_mindlin", **kw)


def naive_hertz(x, radii, masses, box, law, v=None, w=None, springs=None, disp=None,
                dtheta=None):
    """The law written out pair by pair (tests/naive.py's loop over all images): forces
    ``[n, 2]``, torques ``[n]``, new springs, the elastic energy ``sum (2/5) kn sqrt(R_eff)
    d^(5/2) + f_t^2 / (2 kt p)`` and the static stress."""
    x = np.asarray(x, float)
    n = len(radii)
    v = np.zeros((n, 2)) if v is None else np.asarray(v, float)
    w = np.zeros(n) if w is None else np.asarray(w, float)
    disp = np.zeros((n, 2)) if disp is None else np.asarray(disp, float)
    dtheta = np.zeros(n) if dtheta is None else np.asarray(dtheta, float)
    springs = {} if springs is None else springs
    force, torque, sigma = np.zeros((n, 2)), np.zeros(n), np.zeros((2, 2))
    energy, new_springs, sliding = 0.0, {}, []
    for key, (dx, dy) in touching_pairs(x, radii, box):
        i, j = key[0], key[1]
        r = math.hypot(dx, dy)
        nx, ny = dx / r, dy / r
        tx, ty = -ny, nx
        d = radii[i] + radii[j] - r
        r_eff = radii[i] * radii[j] / (radii[i] + radii[j])
        p = math.sqrt(r_eff * d)
        m_eff = masses[i] * masses[j] / (masses[i] + masses[j])
        dv = v[j] - v[i]
        vn = dv[0] * nx + dv[1] * ny
        fn = law.kn * math.sqrt(r_eff) * d**1.5 - p * law.gamma_n * m_eff * vn
        ft = s = 0.0
        if law.frictional:
            vt = dv[0] * tx + dv[1] * ty - radii[i] * w[i] - radii[j] * w[j]
            dd = disp[j] - disp[i]
            s = springs.get(key, 0.0) + dd[0] * tx + dd[1] * ty - radii[i] * dtheta[i] \
                - radii[j] * dtheta[j]
            ft = p * law.kt * s + p * law.gamma_t * m_eff * vt
            if abs(ft) > law.mu * abs(fn):
                # LAMMPS: a zero spring is not rescaled, and then there is no tangential force
                ft = 0.0 if s == 0.0 else math.copysign(law.mu * abs(fn), ft)
                s = s if s == 0.0 else ft / (p * law.kt) - law.gamma_t * m_eff * vt / law.kt
                sliding.append(key)
            new_springs[key] = s
        f = np.array([-fn * nx + ft * tx, -fn * ny + ft * ty])
        force[i] += f
        force[j] -= f
        torque[i] += radii[i] * ft
        torque[j] += radii[j] * ft
        fs = law.kn * math.sqrt(r_eff) * d**1.5
        fts = p * law.kt * s
        sigma += np.outer([-fs * nx + fts * tx, -fs * ny + fts * ty], [dx, dy])
        energy += 0.4 * law.kn * math.sqrt(r_eff) * d**2.5
        if law.frictional:
            energy += 0.5 * fts**2 / (law.kt * p)
    return {"force": force, "torque": torque, "springs": new_springs, "energy": energy,
            "sigma": sigma / (box[0] * box[1]), "sliding": sliding}


def make_sim(positions, radii, box, law, springs=None, v=None, w=None, **kw):
    """Disks of mass 2 (m_eff = 1) and inertia 1, as in tests/test_engine_pair.py."""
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
    return Simulation(state, law, **kw)


def check(sim, force, torque, energy, sigma):
    f, t = sim.compute_forces()
    np.testing.assert_allclose(f, force, rtol=0, atol=TOL)
    np.testing.assert_allclose(t, torque, rtol=0, atol=TOL)
    obs = sim.observables()
    assert obs["elastic_energy"] == pytest.approx(energy, rel=0, abs=TOL)
    np.testing.assert_allclose(obs["sigma"], np.array(sigma) / sim.state.volume, rtol=0, atol=TOL)
    return obs


# -- one pair by hand ------------------------------------------------------------------------------
# Radii 1 at distance 1.5: d = 0.5, R_eff = 1/2, p = sqrt(1/4) = 1/2 exactly. With kn = 2:
# f_n = kn sqrt(R_eff) d^(3/2) = p kn d = 0.5, U_n = (2/5) kn sqrt(R_eff) d^(5/2) = 0.1.

PAIR = dict(positions=[[5.0, 5.0], [6.5, 5.0]], radii=[1.0, 1.0], box=[20.0, 20.0])
FRICTIONLESS = hertz(kn=2.0, kt=0.0, mu=0.0)
FRICTIONAL = hertz(kn=2.0, kt=1.0, mu=1.0)


def test_normal_force_grows_as_the_overlap_to_the_three_halves():
    sim = make_sim(**PAIR, law=FRICTIONLESS)
    obs = check(sim, force=[[-0.5, 0.0], [0.5, 0.0]], torque=[0.0, 0.0], energy=0.1,
                sigma=[[-0.5 * 1.5, 0.0], [0.0, 0.0]])
    c = sim.contacts()
    assert c.fn[0] == 0.5 and c.overlap[0] == 0.5  # exact binary fractions
    assert obs["contacts"] == 1 and obs["P"] > 0


def test_normal_force_of_a_3_4_5_pair_and_unequal_radii():
    # l = (0.9, 1.2), |l| = 1.5, n = (0.6, 0.8): the same f_n = 0.5 along n
    sim = make_sim([[5.0, 5.0], [5.9, 6.2]], [1.0, 1.0], [20.0, 20.0], FRICTIONLESS)
    check(sim, force=[[-0.3, -0.4], [0.3, 0.4]], torque=[0.0, 0.0], energy=0.1,
          sigma=[[-0.3 * 0.9, -0.3 * 1.2], [-0.4 * 0.9, -0.4 * 1.2]])
    # radii 1.5 and 3 at distance 4: d = 0.5, R_eff = 1, p = sqrt(0.5); kn = 1
    sim = make_sim([[5.0, 5.0], [9.0, 5.0]], [1.5, 3.0], [20.0, 20.0],
                   hertz(kn=1.0, kt=0.0, mu=0.0))
    fn = math.sqrt(0.5) * 0.5
    check(sim, force=[[-fn, 0.0], [fn, 0.0]], torque=[0.0, 0.0],
          energy=0.4 * math.sqrt(0.5) * 0.25, sigma=[[-fn * 4.0, 0.0], [0.0, 0.0]])


def test_normal_damping_is_multiplied_by_the_hertz_factor():
    # j approaches at v_n = -0.4: f_n = p (kn d - gamma_n m_eff v_n) = 0.5 (1 + 0.5 * 0.4) = 0.6;
    # the stress and energy are static (p kn d = 0.5)
    law = hertz(kn=2.0, kt=0.0, mu=0.0, gamma_n=0.5)
    sim = make_sim(**PAIR, law=law, v=[[0.0, 0.0], [-0.4, 0.0]])
    check(sim, force=[[-0.6, 0.0], [0.6, 0.0]], torque=[0.0, 0.0], energy=0.1,
          sigma=[[-0.5 * 1.5, 0.0], [0.0, 0.0]])


def _slip(sim):
    sim.disp[1] = [0.0, 0.05]  # j moves along t = (0, 1) by 0.05
    sim.dtheta[:] = [0.01, 0.02]  # slip 0.05 - 0.01 - 0.02 = 0.02


def test_sticking_spring_force_is_p_kt_s():
    sim = make_sim(**PAIR, law=FRICTIONAL, springs={(0, 1, 0, 0): 0.1})
    _slip(sim)
    # s = 0.12, f_t = p kt s = 0.06 < mu f_n = 0.5; energy U_n + f_t^2 / (2 kt p) = 0.1 + 0.0036
    check(sim, force=[[-0.5, 0.06], [0.5, -0.06]], torque=[0.06, 0.06], energy=0.1036,
          sigma=[[-0.5 * 1.5, 0.0], [0.06 * 1.5, 0.0]])
    assert sim.spring[0] == pytest.approx(0.12, abs=TOL)
    assert not sim.contacts().sliding[0]


@pytest.mark.parametrize("s0, ft, s_after", [(1.2, 0.5, 1.0), (-1.5, -0.5, -1.0)])
def test_sliding_spring_is_rescaled_onto_the_cap(s0, ft, s_after):
    sim = make_sim(**PAIR, law=FRICTIONAL, springs={(0, 1, 0, 0): s0})
    _slip(sim)
    # trial p kt (s0 + 0.02) = +0.61 / -0.74 beyond mu f_n = 0.5: f_t = +-0.5, s = f_t / (p kt)
    check(sim, force=[[-0.5, ft], [0.5, -ft]], torque=[ft, ft],
          energy=0.1 + 0.5 * 0.5 * s_after**2,  # f_t^2 / (2 kt p) = kt p s^2 / 2
          sigma=[[-0.5 * 1.5, 0.0], [ft * 1.5, 0.0]])
    assert sim.spring[0] == pytest.approx(s_after, abs=TOL)
    assert sim.contacts().sliding[0]


def test_tangential_damping_enters_the_cap_and_the_rescaled_spring():
    # v_t = 0.1: damp = gamma_t m_eff v_t = 0.05; trial p (kt 1.22 + 0.05) = 0.635 > 0.5:
    # f_t = 0.5 and s = (f_t / p - damp) / kt = 0.95; the static stress uses p kt s = 0.475
    law = hertz(kn=2.0, kt=1.0, mu=1.0, gamma_t=0.5)
    sim = make_sim(**PAIR, law=law, springs={(0, 1, 0, 0): 1.2}, v=[[0.0, 0.0], [0.0, 0.1]])
    _slip(sim)
    check(sim, force=[[-0.5, 0.5], [0.5, -0.5]], torque=[0.5, 0.5],
          energy=0.1 + 0.5 * 0.5 * 0.95**2, sigma=[[-0.5 * 1.5, 0.0], [0.475 * 1.5, 0.0]])
    assert sim.spring[0] == pytest.approx(0.95, abs=TOL)


def test_the_cap_is_mu_times_the_whole_normal_force_with_its_damping():
    # v_j = (-0.4, 0.1): f_n = 0.6 with gamma_n = 0.5 (not the static 0.5), so the cap is 0.6;
    # trial p (kt 1.22 + gamma_t v_t) = 0.5 (1.22 + 0.05) = 0.635 > 0.6: f_t = 0.6,
    # s = (0.6 / 0.5 - 0.05) / 1 = 1.15
    law = hertz(kn=2.0, kt=1.0, mu=1.0, gamma_n=0.5, gamma_t=0.5)
    sim = make_sim(**PAIR, law=law, springs={(0, 1, 0, 0): 1.2}, v=[[0.0, 0.0], [-0.4, 0.1]])
    _slip(sim)
    f, t = sim.compute_forces()
    np.testing.assert_allclose(f, [[-0.6, 0.6], [0.6, -0.6]], rtol=0, atol=TOL)
    np.testing.assert_allclose(t, [0.6, 0.6], rtol=0, atol=TOL)
    assert sim.spring[0] == pytest.approx(1.15, abs=TOL)


def test_a_zero_spring_whose_damping_exceeds_the_cap_gets_no_tangential_force():
    # LAMMPS's rule (pair_gran_hertz_history.cpp: the shear is rescaled only if its length is
    # not zero, else fs = 0): v_t = 0.1, damping p gamma_t m_eff v_t = 0.5 * 5 * 1 * 0.1 = 0.25
    # with gamma_t = 5 is not above mu f_n = 0.5 with mu = 1, but is with mu = 0.4 (cap 0.2)
    for mu, ft in ((1.0, 0.25), (0.4, 0.0)):
        law = hertz(kn=2.0, kt=1.0, mu=mu, gamma_t=5.0)
        sim = make_sim(**PAIR, law=law, v=[[0.0, 0.0], [0.0, 0.1]])
        f, t = sim.compute_forces()
        np.testing.assert_allclose(f, [[-0.5, ft], [0.5, -ft]], rtol=0, atol=TOL)
        np.testing.assert_allclose(t, [ft, ft], rtol=0, atol=TOL)
        assert sim.spring[0] == 0.0
    # a spring that is not zero is rescaled onto the cap: s = (0.2 / p - 0.5) / kt = -0.1
    sim = make_sim(**PAIR, law=law, springs={(0, 1, 0, 0): 1e-3}, v=[[0.0, 0.0], [0.0, 0.1]])
    f, t = sim.compute_forces()
    np.testing.assert_allclose(f, [[-0.5, 0.2], [0.5, -0.2]], rtol=0, atol=TOL)
    assert sim.spring[0] == pytest.approx(-0.1, abs=TOL)


def test_rolling_enters_the_tangential_velocity_with_both_radii():
    # w_i = 0.02: v_t = -a_i w_i = -0.02, damping p gamma_t m_eff v_t = -0.005; spring 0.1:
    # f_t = 0.5 (0.1 - 0.01) = 0.045
    law = hertz(kn=2.0, kt=1.0, mu=1.0, gamma_t=0.5)
    sim = make_sim(**PAIR, law=law, springs={(0, 1, 0, 0): 0.1}, w=[0.02, 0.0])
    check(sim, force=[[-0.5, 0.045], [0.5, -0.045]], torque=[0.045, 0.045],
          energy=0.1 + 0.5 * 0.5 * 0.01, sigma=[[-0.5 * 1.5, 0.0], [0.05 * 1.5, 0.0]])


def test_disks_that_do_not_touch_feel_nothing_and_lose_their_spring():
    sim = make_sim([[5.0, 5.0], [7.0001, 5.0]], [1.0, 1.0], [20.0, 20.0], FRICTIONAL,
                   springs={(0, 1, 0, 0): 0.3})
    check(sim, force=np.zeros((2, 2)), torque=[0.0, 0.0], energy=0.0, sigma=np.zeros((2, 2)))
    assert np.all(sim.spring == 0.0)


# -- F = -grad U ----------------------------------------------------------------------------------

def test_normal_force_is_minus_the_gradient_of_the_hertz_energy():
    # (2/5) kn sqrt(R_eff) d^(5/2) summed over the pairs of a frictionless packing, differentiated
    # by central differences in each coordinate of a few disks. Error: h^2 U''' ~ kn h^2 / sqrt(d)
    # ~ 1e-11 for h = 1e-6 and d ~ 1e-2, plus round-off eps U / h ~ 1e-16 * 0.1 / 1e-6 = 1e-11
    # (U ~ 0.1): 1e-8 leaves a wide margin against forces of ~1e-2.
    law = hertz(kn=1.0, kt=0.0, mu=0.0)
    state = random_packing(60, 0.9, seed=4)
    sim = Simulation(state.copy(), law)
    force = sim.compute_forces()[0].copy()
    assert sim.contacts().count > 60

    def energy(moved):
        return Simulation(moved, law).observables()["elastic_energy"]

    h = 1e-6
    for p in range(0, 60, 7):
        for k in range(2):
            plus, minus = state.copy(), state.copy()
            plus.positions[p, k] += h
            minus.positions[p, k] -= h
            grad = (energy(plus) - energy(minus)) / (2 * h)
            assert -grad == pytest.approx(force[p, k], abs=1e-8)


# -- the engine against the naive twin -------------------------------------------------------------

LAWS = {
    "frictionless": hertz(kn=1.0, kt=0.0, mu=0.0),
    "frictionless_damped": hertz(kn=2.0, kt=0.0, mu=0.0, gamma_n=0.3),
    "frictional": hertz(kn=1.0, kt=0.5, mu=0.4),
    "frictional_damped": hertz(kn=1.0, kt=0.7, mu=0.6, gamma_n=0.3, gamma_t=0.2),
}


def _close(actual, expected, what):
    expected = np.asarray(expected, float)
    scale = max(float(np.max(np.abs(expected), initial=0.0)), 1e-300)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=RTOL * scale, err_msg=what)


@pytest.mark.parametrize("name", sorted(LAWS))
def test_engine_matches_the_naive_twin_with_history_slip_and_velocities(name):
    law = LAWS[name]
    rng = np.random.default_rng(5)
    state = random_packing(150, 0.88, seed=6)
    state.positions += rng.integers(-2, 3, (state.n, 2)) * state.box  # never wrapped
    state.velocities[:] = rng.normal(0.0, 0.05, (state.n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, state.n)
    # springs up to 1.5 times the cap mu kn d / kt (the same for Hertz: p cancels): a third slide
    springs = random_springs(state, law, rng) if law.frictional else {}
    with_history(state, springs)
    disp, dtheta = rng.normal(0.0, 0.01, (state.n, 2)), rng.normal(0.0, 0.01, state.n)
    ref = naive_hertz(state.positions, state.radii, state.masses, state.box, law,
                      state.velocities, state.angular_velocities, springs, disp, dtheta)
    sim = Simulation(state.copy(), law)
    sim.disp[:], sim.dtheta[:] = disp, dtheta
    force, torque = sim.compute_forces()
    _close(force, ref["force"], "force")
    _close(torque, ref["torque"], "torque")
    if law.frictional:
        got = engine_springs(sim)
        assert sorted(got) == sorted(ref["springs"])
        _close([got[k] for k in sorted(got)], [ref["springs"][k] for k in sorted(got)], "springs")
        assert 0 < len(ref["sliding"]) < len(ref["springs"])  # both sticking and sliding pairs
    obs = sim.observables()
    _close(obs["sigma"], ref["sigma"], "stress")
    assert obs["elastic_energy"] == pytest.approx(ref["energy"], rel=RTOL)


# -- serial and parallel ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def twins():
    law = hertz(kn=1.0, kt=0.5, mu=0.5, gamma_n=0.1, gamma_t=0.05)
    state = random_packing(PARALLEL_MIN_PARTICLES, 0.88, seed=2)
    rng = np.random.default_rng(3)
    with_history(state, random_springs(state, law, rng))
    state.velocities[:] = rng.normal(0.0, 0.05, (state.n, 2))
    state.angular_velocities[:] = rng.normal(0.0, 0.05, state.n)
    serial, parallel = Simulation(state.copy(), law), Simulation(state.copy(), law, threads=2, kernels="parallel")
    assert not serial.parallel and parallel.parallel
    return serial, parallel


def _identical(a, b):
    for name in ("force", "torque", "spring"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("positions", "velocities", "angular_velocities"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name


def test_serial_and_parallel_are_bitwise_the_same(twins):
    serial, parallel = twins
    for sim in twins:
        sim.compute_forces()
    _identical(serial, parallel)
    assert np.any(serial.contacts().sliding)
    builds = [sim.run_md(40) for sim in twins]
    assert builds[0] == builds[1] > 1  # through list rebuilds
    _identical(serial, parallel)
    results = [sim.relax(ftol=1e-4, max_iter=200) for sim in twins]
    assert results[0] == results[1]
    _identical(serial, parallel)


def test_the_hookean_kernels_are_untouched_by_the_hertz_ones():
    # a law is a separate specialisation of the integrators (engine/specialise.py): Hooke's
    # entry points call the very functions they always called, Hertz-Mindlin's twins of them
    from granular_cli.engine import kernels
    from granular_cli.engine.fire import _fire_run
    from granular_cli.engine.integrate import _md_run
    md, fire, _ = ContactLaw().model.kernels(True, True)
    assert md.py_func.__code__ is kernels.md_run.py_func.__code__
    assert md.py_func.__globals__["_md_run"] is _md_run
    assert fire.py_func.__globals__["_fire_run"] is _fire_run
    hmd, hfire, _ = hertz().model.kernels(True, True)
    assert hmd.py_func.__globals__["_md_run"] is not _md_run
    assert hfire.py_func.__globals__["_fire_run"] is not _fire_run
    # the same source, another compile
    assert hmd.py_func.__globals__["_md_run"].py_func.__code__ is _md_run.py_func.__code__


def test_each_pair_of_law_flags_has_its_own_kernels_which_refuse_other_flags():
    # the flags (frictional, damped) are constants of the kernels (engine/kernels.py): each pair
    # is made once per law, and a kernel called with a law of other flags stops at once
    law = ContactLaw(kn=1.0, kt=0.5, mu=0.5)
    assert (law.frictional, law.damped) == (True, False)
    md = law.model.kernels(True, False)[0]
    assert law.model.kernels(True, False)[0] is md
    other = law.model.kernels(False, False)[0]
    assert other is not md
    assert (other.py_func.__globals__["FRICTIONAL"], other.py_func.__globals__["DAMPED"]) == (
        False, False)
    sim = Simulation(random_packing(40, 0.9, seed=3), law)
    sim.run_md(2)
    with pytest.raises(ValueError, match="flags other than its own"):
        other(1, 0.01, 0.0, *sim._kernel_args(False), sim.band_share)


# -- the stability bound ---------------------------------------------------------------------------

def test_bound_is_that_of_the_stiffest_contact_and_a_step_at_it_is_refused():
    # frictionless, undamped: omega^2 = 2 (3/2 kn p) / m_min with p the larger of the packing's
    # largest sqrt(R_eff d) and the design value a_max sqrt(max_overlap)
    law = hertz(kn=2.0, kt=0.0, mu=0.0, max_overlap=0.01)
    sim = make_sim(**PAIR, law=law)
    p = 0.5  # the pair's, above the design 1 * sqrt(0.01) = 0.1
    assert sim.stiffest_factor() == p
    bound = 2.0 / math.sqrt(2.0 * 1.5 * 2.0 * p / 2.0)
    assert stability_dt(sim.state, law, factor=sim.stiffest_factor()) == pytest.approx(bound,
                                                                                       rel=1e-15)
    with pytest.raises(SimulationError, match="stability bound") as err:
        sim.run_md(1, dt=bound * (1 + 1e-9))
    assert err.value.cause == "time step" and "p = sqrt(R_eff d) = 0.5" in str(err.value)
    sim.run_md(1, dt=bound * (1 - 1e-9))  # below it: runs
    # without contacts the design value holds: p = 0.1
    apart = make_sim([[5.0, 5.0], [8.0, 5.0]], [1.0, 1.0], [20.0, 20.0], law)
    assert apart.stiffest_factor() == pytest.approx(0.1, rel=1e-15)
    free = 2.0 / math.sqrt(2.0 * 1.5 * 2.0 * 0.1 / 2.0)
    with pytest.raises(SimulationError, match="stability bound"):
        apart.run_md(1, dt=free * (1 + 1e-9))


def test_a_run_whose_overlaps_grow_beyond_the_bound_stops_at_a_list_build():
    # Two disks collide head on: the overlap grows from 1e-4 beyond the design overlap (max_overlap
    # = 1e-4 of the touching distance 2, p = 0.01) to ~4e-3 (p ~ 0.04: the bound falls ~2x), and
    # a step 0.9 of the design bound stops at the first list build after the bound fell below it
    # (a small skin: a build every step).
    law = hertz(kn=1.0, kt=0.0, mu=0.0, max_overlap=1e-4)
    sim = make_sim([[5.0, 5.0], [6.9999, 5.0]], [1.0, 1.0], [20.0, 20.0], law,
                   v=[[3.5e-4, 0.0], [-3.5e-4, 0.0]], skin=0.002)
    dt = 0.9 * stability_dt(sim.state, law)
    assert sim.stiffest_factor() == law.model.design_factor(law, sim.state.radii)
    with pytest.raises(SimulationError, match="the overlaps grew") as err:
        sim.run_md(2000, dt=dt)
    assert err.value.cause == "time step" and err.value.step is not None  # steps completed
    assert sim.stiffest_factor() > law.model.design_factor(law, sim.state.radii)


def test_default_step_and_fire_follow_the_stiffest_contact():
    law = hertz(kn=1.0, kt=0.5, mu=1.0)
    sim = Simulation(random_packing(200, 0.9, seed=1), law)
    p = sim.stiffest_factor()
    bound = stability_dt(sim.state, law, factor=p)
    from granular_cli.simulation import DT_OF_BOUND, FIRE_DT_OF_BOUND, default_dt
    dt = default_dt(sim.state, law, p)
    assert dt <= DT_OF_BOUND * bound * (1 + 1e-12)
    assert sim._fire_unit(p) * sim.fire_params.dt_max <= FIRE_DT_OF_BOUND * bound * (1 + 1e-12)
    res = sim.relax(ftol=1e-8)
    assert res.converged
    obs = sim.observables()
    assert obs["max_force"] <= 1e-8 * obs["mean_fn"] * 1.0001
