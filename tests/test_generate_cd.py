"""generate with method = "contact_dynamics": the rigid reference as a pipeline stage.

Through ``granmod run`` (the user's path): the stored reference touches without overlaps, its CD
contact forces balance the pressure, its summary carries the structure numbers; it is the start
of the soft stages; a kill -9 in the middle resumes bitwise; soft-only keys are refused.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_experiment

import faults
from faults import assert_same_run

CD_GENERATE = {"type": "generate", "method": "contact_dynamics", "mu": 0.0}
STAGES = [CD_GENERATE, {"type": "compress", "eps_v": -0.004, "d_eps": 0.002},
          {"type": "probe", "methods": ["fabric", "hessian"]}]
N = 64


def run_ok(exp):
    o = faults.outcome(faults.invoke("run", exp, "-q"))
    assert o.code == 0 and not faults.traceback_tag(o), faults.describe(o)
    return o


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("cd-reference")
    exp = write_experiment(root / "exp.toml", root / "out", STAGES, n=N, seed=2,
                           run={"checkpoint_every_steps": 1})
    run_ok(exp)
    return root / "out"


def test_the_reference_is_rigid_jammed_and_balances_the_pressure(reference):
    from granular_cli.checkpoint import load_checkpoint

    ck = load_checkpoint(reference / "0-generate.h5")
    s = ck.state
    jam, cd = ck.analysis["jamming"], ck.analysis["contact_dynamics"]
    d = 2.0 * float(np.mean(s.radii))
    assert cd["status"] == "jammed" and jam["rigid"] == 1
    tol = cd["tolerances"]
    # touching contacts, no overlap beyond the tolerance, so the soft model is (nearly) unstressed
    bearing = cd["bearing"].astype(bool)
    assert np.all(np.abs(cd["gap"][bearing]) <= tol["overlap_tol"] * d)
    assert jam["max_overlap"] <= tol["overlap_tol"]
    assert abs(jam["P"]) < 1e-6 and abs(cd["soft_P_over_kn"]) < 1e-6
    # the CD forces balance the box pressure: P_kk = -(1/V) sum f_k l_k with the force on i
    # -fn n + ft t (n = l/|l|, t = n rotated by +90 degrees)
    l = cd["branch"]
    n = l / np.linalg.norm(l, axis=1)[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    f_on_j = cd["fn"][:, None] * n - cd["ft"][:, None] * t
    area = s.box[0] * s.box[1]
    P = np.sum(f_on_j * l, axis=0) / area
    assert P == pytest.approx([cd["pressure"]] * 2, rel=10 * tol["stress_tol"])
    # frictionless rigid disks without rattlers: isostatic, z = 4 up to the 2/N' of the box
    assert cd["mu"] == 0.0 and not np.any(cd["ft"])
    n_nr = N - jam["rattlers"]
    assert abs(jam["z_nonrattler"] - 4.0) <= 4.0 / n_nr + 1e-12
    assert jam["counting_bound_met"] == 1
    # more homogeneous than random positions at every window size
    ratios = [v["ratio"] for v in ck.analysis["homogeneity"].values()]
    assert ratios and max(ratios) < 0.5
    assert jam["density_variance_ratio_max"] == max(ratios)
    # inspect shows the rigid coordination beside the soft model's (which counts overlaps only)
    from granular_cli.checkpoint import checkpoint_summary

    summary = checkpoint_summary(reference / "0-generate.h5")
    assert summary["z_rigid"] == jam["z"] and summary["z"] < jam["z"]
    # Q0 of the exact reference: every CD contact sits in one of the two bins at zero gap
    q0 = ck.analysis["gap_distribution"]
    edges, density = np.asarray(q0["edges"]), np.asarray(q0["density"])
    width = edges[1] - edges[0]
    k0 = int(np.argmin(np.abs(edges)))
    assert edges[k0] == 0.0
    at_zero = (density[k0 - 1] + density[k0]) * N * width
    assert at_zero == pytest.approx(round(at_zero)) and round(at_zero) >= bearing.sum()
    assert q0["contacts_per_particle"] * N <= bearing.sum()  # only overlapping pairs count


def test_the_soft_stages_start_from_the_rigid_reference(reference):
    from granular_cli.checkpoint import load_checkpoint

    gen = load_checkpoint(reference / "0-generate.h5")
    comp = load_checkpoint(reference / "1-compress.h5")
    assert comp.state.box_ref.tobytes() == gen.state.box.tobytes()
    assert comp.series["P"][-1] > 0
    # the compressed rigid reference is a solid: a positive bulk modulus, lowered from the affine
    # (exact fabric) one by the non-affine relaxation
    probe = load_checkpoint(reference / "2-probe.h5").analysis["probe"]
    assert probe["hessian_E"][-1] > 0
    assert probe["hessian_E_nonaffine"][-1] < 0
    assert probe["hessian_E_affine"][-1] == pytest.approx(probe["fabric_exact_E"][-1], rel=1e-2)


def test_kill_in_the_middle_of_contact_dynamics_resumes_bitwise(tmp_path, reference):
    from granular_cli.checkpoint import load_checkpoint

    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, STAGES, n=N, seed=2,
                           run={"checkpoint_every_steps": 1})
    faults.run_killed(tmp_path, {"at": "checkpoint", "stage": "generate", "step": 1},
                      ["run", exp, "-q"])
    partial = load_checkpoint(out / "0-generate.partial.h5")
    assert int(partial.progress["step"]) >= 100  # killed in the middle, not at the end
    o = faults.outcome(faults.invoke("run", exp))
    assert o.code == 0, faults.describe(o)
    assert "[0-generate] resuming" in o.stdout
    assert_same_run(reference, out)


def test_keys_of_the_other_method_are_named_as_unused():
    from protocols.generate import GenerateParams, ignored_keys

    cd = GenerateParams(method="contact_dynamics", protocol="quench", window=3.0)
    soft = GenerateParams(contact_dynamics={"max_steps": 50})
    assert ignored_keys(cd) == ["protocol", "window"]
    assert ignored_keys(soft) == ["contact_dynamics"]
    assert ignored_keys(GenerateParams(method="contact_dynamics", mu=0.0)) == []


def test_contact_dynamics_settings_are_validated(tmp_path):
    exp = write_experiment(tmp_path / "exp.toml", tmp_path / "out",
                           [{**CD_GENERATE, "contact_dynamics": {"phi_start": 0.7}}], n=N)
    line = faults.assert_refused(faults.invoke("run", exp), file=exp.name, key="phi_start")
    assert "0.54" in line


def test_an_iteration_bound_ends_with_a_clear_status(tmp_path):
    exp = write_experiment(tmp_path / "exp.toml", tmp_path / "out",
                           [{**CD_GENERATE, "window": 3.0,
                             "contact_dynamics": {"max_steps": 20}}], n=N)
    o = faults.outcome(faults.invoke("run", exp))
    assert o.code == 3 and not faults.traceback_tag(o)  # a run that failed, not bad input
    assert "method = 'contact_dynamics' does not use window" in o.output
    assert "did not jam within contact_dynamics.max_steps = 20" in o.output


def test_the_papers_radii_without_friction_crystallise_and_are_flagged(tmp_path):
    """Frictionless disks of radii uniform in [0.95, 1.05] order hexagonally (why the paper's
    reference has friction); the jammed near-crystal's force-carrying chain disks leave the
    counting bound missed by a contact or two: a note, not a failure."""
    from granular_cli.checkpoint import load_checkpoint

    exp = write_experiment(tmp_path / "exp.toml", tmp_path / "out", [CD_GENERATE], n=200, seed=1,
                           system={"radii": {"distribution": "uniform", "a_min": 0.95,
                                             "a_max": 1.05}})
    o = faults.outcome(faults.invoke("run", exp))
    assert o.code == 0, faults.describe(o)
    jam = load_checkpoint(tmp_path / "out" / "0-generate.h5").analysis["jamming"]
    assert jam["disordered"] == 0 and jam["psi6_local"] > 0.8
    assert "warning: the reference is crystalline" in o.stdout
    n_nr = 200 - jam["rattlers"]
    bound = 4.0 - 2.0 / n_nr
    assert jam["counting_bound_met"] == 0 and bound - 4.0 / n_nr < jam["z_nonrattler"] < bound
    assert f"is below the rigidity bound 4 - 2/N' = {bound:.4g}" in o.stdout
