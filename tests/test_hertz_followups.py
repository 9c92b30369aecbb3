"""Hertz-Mindlin beyond the engine: method 2's damped-MD relaxation in units of the stiffest
contact's stiffness (timestep.reference_stiffness) and relaxing to the state FIRE finds,
`granmod import --law`, and the theory saying that it assumes Hooke."""

import math

import numpy as np
import pytest
from test_interop import DATA

from granular_cli.checkpoint import load_checkpoint
from granular_cli.moduli.incremental import relax_md, strain_step
from granular_cli.packing import random_packing
from granular_cli.simulation import Simulation, default_dt
from granular_cli.state import ContactLaw
from granular_cli.timestep import reference_stiffness

HERTZ = ContactLaw(kn=1.0, kt=0.5, mu=0.5, name="hertz_mindlin")


@pytest.fixture(scope="module")
def hertz_packing():
    sim = Simulation(random_packing(60, 0.9, seed=5), HERTZ)
    assert sim.relax(ftol=1e-10, max_iter=500_000).converged
    sim.sync_history()
    return sim


def test_damped_md_runs_in_units_of_the_stiffest_contact(hertz_packing, monkeypatch):
    sim = Simulation(hertz_packing.state.copy(), HERTZ)
    sim.deform(-1e-4, 0.0)
    factor = sim.stiffest_factor()
    k = reference_stiffness(HERTZ, factor)
    # Hertz: (3/2) kn p of the stiffest contact, well below kn = 1 at these overlaps
    assert k == pytest.approx(1.5 * HERTZ.kn * factor) and k < 0.7 * HERTZ.kn
    seen = []
    run_md = Simulation.run_md

    def spy(self, nsteps, dt=None, background_damping=0.0):
        seen.append((dt, background_damping))
        return run_md(self, nsteps, dt=dt, background_damping=background_damping)

    monkeypatch.setattr(Simulation, "run_md", spy)
    res = relax_md(sim, ftol=1e-8, damping=0.5)
    assert res.converged and seen
    m_min = float(sim.state.masses.min())
    dt, rate = seen[0]
    assert rate == pytest.approx(0.5 * math.sqrt(k / m_min), rel=1e-12)
    assert dt == default_dt(sim.state, HERTZ, factor)


def test_a_hertz_step_relaxed_by_md_reaches_fire_s_state(hertz_packing):
    fire = strain_step(hertz_packing, -1e-4, 0.0, ftol=1e-10, relax="fire")
    md = strain_step(hertz_packing, -1e-4, 0.0, ftol=1e-10, relax="md")
    assert fire.converged and md.converged
    assert fire.opened == md.opened and fire.closed == md.closed
    # the same elastic response: dP to a small part of itself (both relaxed to 1e-10 <f_n>)
    assert md.dP == pytest.approx(fire.dP, rel=1e-4) and fire.dP > 0
    assert md.dtau == pytest.approx(fire.dtau, abs=1e-4 * fire.dP)


def test_import_takes_the_contact_law(cli, tmp_path):
    out = tmp_path / "hertz.h5"
    result = cli("import", DATA / "packing.data", out, "--law", "hertz_mindlin", "--kn", "2")
    assert result.exit_code == 0, result.output
    assert "law hertz_mindlin" in result.stdout
    ck = load_checkpoint(out)
    assert ck.law.name == "hertz_mindlin" and ck.law.kn == 2.0
    assert ck.law.max_overlap == 0.05  # the law's default
    assert ck.params["law"] == "hertz_mindlin"
    result = cli("import", DATA / "packing.data", tmp_path / "h2.h5", "--law", "hertz_mindlin",
                 "--max-overlap", "0.02")
    assert result.exit_code == 0 and load_checkpoint(tmp_path / "h2.h5").law.max_overlap == 0.02
    result = cli("import", DATA / "packing.data", tmp_path / "hooke.h5")
    ck = load_checkpoint(tmp_path / "hooke.h5")
    assert ck.law.name == "hooke" and "law" not in ck.params


@pytest.mark.parametrize("args, line", [
    (("--law", "hertz"), "--law: unknown contact law 'hertz'; one of: hooke, hertz_mindlin"),
    (("--max-overlap", "0.1"),
     "--max-overlap is a parameter of the law hertz_mindlin, not of hooke"),
    (("--law", "hertz_mindlin", "--max-overlap", "2"), "--max-overlap must be in (0, 1), got 2.0"),
    (("--gamma-n", "-1"), "--gamma-n must be finite and >= 0, got -1.0"),
])
def test_a_bad_law_option_is_one_line_and_exit_2(cli, tmp_path, args, line):
    out = tmp_path / "x.h5"
    result = cli("import", DATA / "packing.data", out, *args)
    assert result.exit_code == 2, result.output
    assert result.output.strip() == f"error: {line}", result.output
    assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert not out.exists()


def test_the_theory_next_to_a_hertz_state_says_it_assumes_hooke(hertz_packing):
    from granular_cli.theory import compare_with_state

    res = compare_with_state(hertz_packing)
    assert res["state"]["law"] == "hertz_mindlin"
    [note] = [n for n in res["notes"] if "assumes Hookean springs" in n]
    assert "hertz_mindlin" in note and "kn = 1" in note
    hooke = Simulation(hertz_packing.state.copy(), ContactLaw(kn=1.0, kt=0.5, mu=0.5))
    assert not [n for n in compare_with_state(hooke)["notes"] if "Hookean" in n]


def test_the_full_tensor_of_method_1_uses_each_contact_s_hertz_stiffness(hertz_packing):
    from granular_cli.laws import contact_stiffness
    from granular_cli.moduli.fabric import fabric_moduli
    from granular_cli.moduli.full import full_tensor

    c = hertz_packing.contacts()
    out = full_tensor(hertz_packing, c, methods=("fabric", "theory"))
    # E of the tensor is fabric_moduli's (per-contact stiffness), not the law's kn
    C = out["fabric"]
    E = 0.25 * (C["C1111"] + C["C1122"] + C["C2211"] + C["C2222"])
    assert E == pytest.approx(fabric_moduli(hertz_packing, c, form="paper")["E"], rel=1e-12)
    # the no-torque identity with each contact's kt_c holds exactly
    nt = C["no_torque"]
    assert nt["C1211_minus_C2111"] == pytest.approx(nt["predicted"], abs=1e-14)
    _, kt, _ = contact_stiffness(HERTZ, c, hertz_packing.state.radii)
    assert np.ptp(kt[c.fn > 0]) > 0  # the stiffnesses do differ
    assert "Hookean springs" in out["theory"]["assumes"]
