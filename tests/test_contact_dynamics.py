"""Contact dynamics at constant pressure: exact statics of small packings, the Signorini-Coulomb
local solve against a brute-force twin, stick and slip on an incline of the box stress, and
jammed packings of rigid disks (frictionless: random close packing, isostatic; mu = 1: looser,
z near 3), reproducible bitwise and resumable from the loop state.

References: O'Hern, Silbert, Liu, Nagel, PRE 68, 011306 (2003) (phi_J = 0.8415 for 50:50
bidisperse disks of size ratio 1.4, finite-N spread ~0.01 at N ~ 250); Goodrich, Liu, Nagel,
PRL 109, 095704 (2012) (a jammed periodic packing needs N_c >= 2 (N' - 1) + 1 contacts among its
N' non-rattlers); Silbert, PRE 74, 051301 (2006) (frictional 2D jamming: z -> 3 for large mu).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granular_cli.contact_dynamics import (CDParams, dilute_start, jam_contact_dynamics,
                                           STATUS_JAMMED, STATUS_STOPPED)
from granular_cli.engine.contact_dynamics import _local_solve
from granular_cli.state import State

PHI_J_INFINITE = 0.8415


def bidisperse(n: int) -> np.ndarray:
    return np.where(np.arange(n) % 2 == 0, 0.5, 0.7)


def _force_balance(result):
    """Net force and torque on every disk from all its contacts (caller's labels)."""
    s = result.state
    b = result.fn > 0
    i, j = result.contact_pairs[b, 0], result.contact_pairs[b, 1]
    l = result.branch[b]
    n = l / np.linalg.norm(l, axis=1)[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    f = -result.fn[b, None] * n + result.ft[b, None] * t
    force = np.zeros((s.n, 2))
    torque = np.zeros(s.n)
    np.add.at(force, i, f)
    np.add.at(force, j, -f)
    np.add.at(torque, i, s.radii[i] * result.ft[b])
    np.add.at(torque, j, s.radii[j] * result.ft[b])
    return force, torque


def _stress(result):
    """(P_xx, P_yy) = -sigma_kk of the returned contact forces."""
    b = result.bearing
    l = result.branch[b]
    n = l / np.linalg.norm(l, axis=1)[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    f = -result.fn[b, None] * n + result.ft[b, None] * t
    sigma = np.einsum("ci,cj->ij", f, l) / result.state.volume
    return -sigma[0, 0], -sigma[1, 1]


# -- the local problem --------------------------------------------------------------------

def _brute_local(bn, bt, W, mu):
    """The Signorini-Coulomb solution by enumeration of its three regimes (twin of
    ``_local_solve``): no impulse, sticking, sliding to either side."""
    if bn >= 0:
        return 0.0, 0.0
    if mu == 0:
        return -bn / W[0, 0], 0.0
    r = np.linalg.solve(W, -np.array([bn, bt]))
    if r[0] > 0 and abs(r[1]) <= mu * r[0]:
        return float(r[0]), float(r[1])
    for sg in (1.0, -1.0):
        rn = -bn / (W[0, 0] + sg * mu * W[0, 1])
        vt = bt + W[1, 0] * rn + W[1, 1] * sg * mu * rn
        if rn > 0 and vt * sg <= 0:
            return rn, sg * mu * rn
    raise AssertionError("no regime fits")


def test_local_solve_is_the_signorini_coulomb_solution():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        # a disk pair's Delassus operator: diagonal, plus a small symmetric box coupling
        wn, wt = rng.uniform(0.5, 2.0), rng.uniform(1.0, 6.0)
        c = rng.uniform(-0.05, 0.05)
        W = np.array([[wn, c], [c, wt]])
        bn, bt = rng.normal(size=2)
        mu = float(rng.choice([0.0, 0.3, 1.0]))
        rn, rt = _local_solve(bn, bt, W[0, 0], W[0, 1] if mu > 0 else 0.0, W[1, 1], mu, mu > 0)
        Wm = W if mu > 0 else np.diag(np.diag(W))
        vn, vt = np.array([bn, bt]) + Wm @ np.array([rn, rt])
        # round-off of a 2x2 solve with entries O(1)
        tol = 1e-12
        assert rn >= 0 and vn >= -tol and abs(rn * vn) <= tol
        assert abs(rt) <= mu * rn * (1 + tol) + tol
        if rn > 0 and abs(rt) < mu * rn * (1 - 1e-9):
            assert abs(vt) <= tol  # sticking
        elif rn > 0 and mu > 0:
            assert rt * vt <= tol  # sliding: friction opposes the sliding velocity
        ref = _brute_local(bn, bt, Wm, mu)
        assert rn == pytest.approx(ref[0], abs=1e-12) and rt == pytest.approx(ref[1], abs=1e-12)


# -- statics of small packings ------------------------------------------------------------

STATIC = dict(max_steps=400, gs_tol=1e-12, force_tol=1e-9, stress_tol=1e-9, velocity_tol=1e-9)


def _row(radii, y_touch: bool, p):
    """Disks in a row along x, each touching the next and the last the first's image; the box
    height is the largest diameter (it touches its own y image) or, without ``y_touch``,
    ten diameters."""
    radii = np.asarray(radii, float)
    x = np.concatenate([[0.0], np.cumsum(radii[:-1] + radii[1:])]) + radii[0]
    lx = 2.0 * float(np.sum(radii))
    ly = 2.0 * float(radii.max()) if y_touch else 20.0 * float(radii.max())
    return State.from_radii(np.stack([x, np.full(len(radii), 0.5 * ly)], axis=1), radii,
                            [lx, ly])


@pytest.mark.parametrize("radii", [[1.0, 0.6], [1.0, 0.8, 0.6]])
def test_a_row_of_disks_carries_the_pressure_times_the_box_height(radii):
    """In 2D the pressure is a force per length: a row of disks along x carries p_x L_y at each
    of its contacts, and the largest disk, touching its own image across the box height,
    carries p_y L_x (a contact of a disk with its own image has no translational part)."""
    p = 0.7
    st = _row(radii, True, p)
    r = jam_contact_dynamics(st, CDParams(mu=0.0, pressure=p, **STATIC), analyse=False)
    assert r.status == STATUS_JAMMED
    lx, ly = st.box
    row = r.branch[:, 1] == 0.0
    assert row.sum() == len(radii) and (~row).sum() == 1
    # GS converged to 1e-12 of p d dt: the forces to round-off of the static solve
    np.testing.assert_allclose(r.fn[row], p * ly, rtol=1e-9)
    np.testing.assert_allclose(r.fn[~row], p * lx, rtol=1e-9)
    np.testing.assert_allclose(r.state.box, st.box, rtol=1e-9)  # rigid: the box does not move
    assert _stress(r) == pytest.approx((p, p), rel=1e-9)


@pytest.mark.parametrize("theta_deg, mu, sticks", [(30, 1.0, True), (30, 0.5, False),
                                                    (50, 1.0, False), (50, 1.5, True)])
def test_a_frictional_pair_on_an_incline_of_the_box_stress(theta_deg, mu, sticks):
    """Two disks zigzag along x at angle theta under the stress p_x alone (p_y = 0): static
    balance needs f_t / f_n = tan theta at both contacts, with f_n = p L_y cos theta and
    |f_t| = p L_y sin theta (the contact force is along x and carries p_x L_y). Coulomb: the
    pair sticks if tan theta <= mu, else it slides (at |f_t| = mu f_n) and the zigzag buckles."""
    theta = math.radians(theta_deg)
    a, p = 1.0, 1.0
    d = 2 * a
    lx, ly = 2 * d * math.cos(theta), 6.0
    x = np.array([[1.0, 1.0], [1.0 + d * math.cos(theta), 1.0 + d * math.sin(theta)]])
    st = State.from_radii(x, [a, a], [lx, ly])
    # a sticking pair is static from the first step; a sliding one is looked at after two
    # steps, well before its zigzag collapses onto the disks' own images
    steps = 20 if sticks else 2
    params = CDParams(mu=mu, pressure=(p, 0.0), **{**STATIC, "max_steps": steps})
    r = jam_contact_dynamics(st, params, analyse=False)
    assert len(r.fn) == 2
    moved = np.abs(r.state.positions - x).max()
    ratio = np.abs(r.ft) / r.fn
    if sticks:
        assert r.status == STATUS_JAMMED and r.diagnostics["steps"] <= steps
        np.testing.assert_allclose(r.fn, p * ly * math.cos(theta), rtol=1e-8)
        np.testing.assert_allclose(np.abs(r.ft), p * ly * math.sin(theta), rtol=1e-8)
        assert moved < 1e-8 * d
    else:
        assert r.status != STATUS_JAMMED
        np.testing.assert_allclose(ratio, mu, rtol=1e-12)  # on the cone
        # the zigzag steepens: disk 1 rises against disk 0 (and the box shortens in x)
        l = r.state.positions[1] - r.state.positions[0]
        assert math.atan2(l[1], l[0]) > theta + 1e-6 and r.state.box[0] < lx


# -- jammed packings ----------------------------------------------------------------------

def _isotropy_bound(count: int) -> float:
    # <cos 2a> over N_c independent random angles has sd 1/sqrt(2 N_c): 4 sd
    return 4.0 / math.sqrt(2.0 * count)


def _check_reference(r, params):
    """What every jammed CD packing must satisfy (the tolerances are the jam criteria)."""
    s = r.state
    d = 2.0 * float(np.mean(s.radii))
    dg = r.diagnostics
    assert r.status == STATUS_JAMMED
    assert np.array_equal(s.box_ref, s.box)
    assert not np.any(s.velocities) and not np.any(s.angular_velocities)
    # no overlaps anywhere (fresh list over all pairs) and every contact touching
    assert dg["max_overlap"] <= params.overlap_tol
    assert np.all(np.abs(r.gap[r.bearing]) <= params.overlap_tol * d)
    # every disk is in static balance, to the force tolerance
    force, torque = _force_balance(r)
    nr = ~r.rattler
    scale = float(np.mean(r.fn[r.fn > 0]))
    assert np.max(np.hypot(*force.T)) <= params.force_tol * scale
    assert np.max(np.abs(torque / s.radii)) <= params.force_tol * scale
    # every non-rattler has enough force-bearing contacts among non-rattlers (3 without
    # friction, 2 with): the rattler definition, applied to the returned network
    i, j = r.contact_pairs[r.bearing].T
    keep = ~(r.rattler[i] | r.rattler[j])
    counts = np.bincount(i[keep], minlength=s.n) + np.bincount(j[keep], minlength=s.n)
    assert np.all(counts[nr] >= (2 if params.frictional else 3))
    # the contacts balance the pressure
    Px, Py = _stress(r)
    assert Px == pytest.approx(params.pressures[0], rel=10 * params.stress_tol)
    assert Py == pytest.approx(params.pressures[1], rel=10 * params.stress_tol)
    # the Coulomb cone at every contact
    if params.frictional:
        assert np.all(np.abs(r.ft) <= params.mu * r.fn * (1 + 1e-9))
    else:
        assert not np.any(r.ft)
    # the soft model at the reference: overlaps within tolerance only, so P/kn ~ 0
    assert abs(dg["soft_P_over_kn"]) < 1e-6
    # isotropic
    assert dg["abs_cos2"] < _isotropy_bound(dg["contacts"])


@pytest.fixture(scope="module")
def frictionless():
    params = CDParams(mu=0.0)
    out = []
    for seed in (1, 2):
        st = dilute_start(bidisperse(128), phi=0.4, seed=seed)
        out.append(jam_contact_dynamics(st, params))
    return params, out


@pytest.fixture(scope="module")
def frictional():
    params = CDParams(mu=1.0)
    st = dilute_start(bidisperse(128), phi=0.4, seed=1)
    return params, jam_contact_dynamics(st, params)


def test_frictionless_packing_is_random_close_packed_and_isostatic(frictionless):
    params, results = frictionless
    for r in results:
        _check_reference(r, params)
        dg = r.diagnostics
        n_nr = r.state.n - dg["rattlers"]
        # finite-N spread of phi_J is ~0.015 at N = 128 (O'Hern et al.): 2 spreads
        assert abs(dg["phi_J"] - PHI_J_INFINITE) < 0.03, dg["phi_J"]
        # rigid frictionless disks: N_c = 2 (N' - 1) + 1 for the fixed box shape, one more
        # when the box shape is free; a contact within the force tolerance may be extra
        excess = dg["contacts_nonrattler"] - (2 * n_nr - 1)
        assert 0 <= excess <= 2, (dg["contacts_nonrattler"], n_nr)
        assert abs(dg["z_nonrattler"] - 4.0) <= 4.0 / n_nr
        assert dg["psi6"] < 0.3  # not crystalline


def test_frictional_packing_is_looser_with_z_near_3(frictional, frictionless):
    params, r = frictional
    _check_reference(r, params)
    dg = r.diagnostics
    phi0 = min(x.diagnostics["phi_J"] for x in frictionless[1])
    assert dg["phi_J"] < phi0 - 0.03
    # frictional isostaticity is z = 3; CD packings at mu = 1 are close to it
    assert 3.0 - 2.0 / (r.state.n - dg["rattlers"]) <= dg["z_nonrattler"] < 3.4
    assert 0.0 < dg["coulomb_ratio_max"] <= 1.0 + 1e-9


def test_same_seed_same_packing_and_resume_is_bitwise(frictional):
    params, r = frictional
    st = dilute_start(bidisperse(128), phi=0.4, seed=1)
    again = jam_contact_dynamics(st, params, analyse=False)
    assert again.state.positions.tobytes() == r.state.positions.tobytes()
    assert again.fn.tobytes() == r.fn.tobytes() and again.ft.tobytes() == r.ft.tobytes()
    saved = []
    first = jam_contact_dynamics(st, params, stop_after=137, checkpoint=saved.append,
                                 checkpoint_every=50, analyse=False)
    assert first.status == STATUS_STOPPED and first.loop_state["step"] == 137
    assert [c["step"] for c in saved] == [50, 100]
    for resume in (first.loop_state, saved[-1]):
        rest = jam_contact_dynamics(st, params, resume=resume, analyse=False)
        assert rest.status == STATUS_JAMMED
        assert rest.state.positions.tobytes() == r.state.positions.tobytes()
        assert rest.state.box.tobytes() == r.state.box.tobytes()
        assert rest.fn.tobytes() == r.fn.tobytes()
        assert rest.diagnostics["steps"] == r.diagnostics["steps"]


def test_dilute_start_has_no_overlaps_and_is_seeded():
    radii = bidisperse(200)
    a = dilute_start(radii, phi=0.45, seed=4)
    b = dilute_start(radii, phi=0.45, seed=4)
    assert a.positions.tobytes() == b.positions.tobytes()
    assert a.packing_fraction == pytest.approx(0.45)
    from naive import touching_pairs

    assert touching_pairs(a.positions, a.radii, a.box) == []
