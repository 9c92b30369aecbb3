"""The tilted cell through the pipeline: checkpoints store it (and old files read as a
rectangular box), LAMMPS files carry it, and a simple-shear run and a constant-pressure shear
run resume bit for bit after kill -9."""

import subprocess

import h5py
import numpy as np
import pytest
from conftest import GENERATE, assert_same_datasets, same_bits, write_experiment
from test_pipeline import FILES, _command, _env, _kill_when_partial_appears

from granular_cli.checkpoint import (ARRAYS, IDENTITY_ATTRS, LAW_ATTRS, _plain, content_digest,
                                     load_checkpoint, read_attrs, save_checkpoint)
from granular_cli.interop.lammps import (dump_frame_text, read_lammps_data,
                                         write_lammps_data)
from granular_cli.packing import random_packing
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw
from naive import touching_pairs

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5)


@pytest.fixture(scope="module")
def sheared():
    sim = Simulation(random_packing(120, 0.88, seed=8), LAW)
    sim.relax(ftol=1e-6)
    sim.set_strain(0.0, 0.0, 0.7)  # xy beyond Lx/2
    sim.relax(ftol=1e-6)
    sim.sync_history()
    return sim.state.copy()


def test_checkpoint_round_trip_of_a_tilted_state(tmp_path, sheared):
    path = save_checkpoint(tmp_path / "s.h5", sheared, LAW, stage="shear", stage_index=2,
                           config_hash="h", analysis={"snapshots": {"000001": {
                               name: getattr(sheared, name) for name in
                               ("positions", "velocities", "angular_velocities", "radii",
                                "masses", "inertia", "box", "box_ref", "contact_pairs",
                                "contact_shifts", "tangential_spring", "tilt", "tilt_ref")}}})
    ck = load_checkpoint(path)
    assert ck.attrs["format_version"] == 4
    assert ck.state.tilt == sheared.tilt and ck.state.tilt_ref == sheared.tilt_ref
    for name in ("positions", "contact_shifts", "tangential_spring", "box"):
        assert same_bits(getattr(ck.state, name), getattr(sheared, name))
    a, b = Simulation(sheared.copy(), LAW), ck.simulation()
    assert np.array_equal(a.observables()["sigma"], b.observables()["sigma"])
    with h5py.File(path) as f:
        assert f["state/tilt"].shape == (1,)


def test_a_version_2_checkpoint_reads_as_a_rectangular_box(tmp_path):
    """Files from before the tilt have no /state/tilt: tilt 0, and their content hash (which
    did not cover a tilt, nor a slot order) still checks."""
    state = random_packing(30, 0.8, seed=1)
    path = save_checkpoint(tmp_path / "old.h5", state, LAW, stage="generate", stage_index=0,
                           config_hash="h")
    with h5py.File(path, "r+") as f:
        del f["state/tilt"], f["state/tilt_ref"], f["state/order"]
        del f["law"].attrs["name"]
        f.attrs["format_version"] = np.int64(2)
        arrays = {name: f[name][()] for name, _, _, kind in ARRAYS if kind not in "so"}
        law = {k: float(f["law"].attrs[k]) for k in LAW_ATTRS}
        identity = {k: _plain(f.attrs[k]) for k in IDENTITY_ATTRS}
        for k, v in identity.items():
            identity[k] = v.decode() if isinstance(v, bytes) else v
        f.attrs["content_sha256"] = content_digest(arrays, law, identity)
    ck = load_checkpoint(path)
    assert ck.state.tilt == 0.0 and ck.state.tilt_ref == 0.0
    assert same_bits(ck.state.positions, state.positions)
    assert ck.state.user_ordered  # no /state/order: the slots are the user's order


def test_the_contact_law_by_name_round_trips(tmp_path):
    law = ContactLaw(kn=2.0, kt=1.0, mu=0.3, name="hertz_mindlin", max_overlap=0.02)
    state = random_packing(30, 0.8, seed=1)
    path = save_checkpoint(tmp_path / "h.h5", state, law, stage="generate", stage_index=0,
                           config_hash="h")
    assert load_checkpoint(path).law == law
    plain = save_checkpoint(tmp_path / "k.h5", state, LAW, stage="generate", stage_index=0,
                            config_hash="h")
    with h5py.File(plain, "r") as f:
        name = f["law"].attrs["name"]
        assert (name.decode() if isinstance(name, bytes) else name) == "hooke"
    assert load_checkpoint(plain).law == LAW  # (a file without the name: the version-2 test)


def test_lammps_data_and_dump_carry_the_tilt(tmp_path, sheared):
    path = write_lammps_data(tmp_path / "s.data", sheared)
    text = path.read_text()
    line = next(ln for ln in text.splitlines() if ln.endswith("xy xz yz"))
    xy = float(line.split()[0])
    # the reduced tilt, the same lattice of images
    assert abs(xy) <= 0.5 * sheared.box[0]
    k = round((sheared.tilt - xy) / sheared.box[0])
    assert xy == pytest.approx(sheared.tilt - k * sheared.box[0], abs=1e-12)
    back = read_lammps_data(path).state
    assert back.tilt == xy and back.tilt_ref == xy
    keys = [key for key, _ in touching_pairs(back.positions, back.radii, back.box, back.tilt)]
    assert len(keys) == len(touching_pairs(sheared.positions, sheared.radii, sheared.box,
                                           sheared.tilt))
    frictionless = ContactLaw(kn=1.0, kt=0.0, mu=0.0)
    s0 = Simulation(sheared.copy(), frictionless).observables()["sigma"]
    s1 = Simulation(back, frictionless).observables()["sigma"]
    # positions rewritten with 17 digits and re-unwrapped: round-off of the box length
    np.testing.assert_allclose(s1, s0, rtol=0, atol=1e-12 * np.max(np.abs(s0)))
    frame = dump_frame_text(7, sheared, LAW).splitlines()
    assert frame[4] == "ITEM: BOX BOUNDS xy xz yz pp pp pp"
    lo, hi, tilt = (float(v) for v in frame[5].split())
    assert tilt == xy and lo == min(0.0, xy) and hi == pytest.approx(sheared.box[0] + max(0.0, xy))


# -- kill -9 and resume ---------------------------------------------------------------------------

KILL_CASES = {
    "simple": {"type": "shear", "mode": "simple", "gamma": 0.04, "d_gamma": 0.0005,
               "snapshot_every": 10},
    "pressure": {"type": "shear", "mode": "simple", "gamma": 0.02, "d_gamma": 0.0005,
                 "pressure": 0.002, "snapshot_every": 10},
}


@pytest.mark.parametrize("case", sorted(KILL_CASES))
def test_kill_and_resume_of_a_simple_shear_is_bitwise_identical(tmp_path, case):
    stages = [GENERATE, {"type": "compress", "eps_v": -0.004, "d_eps": 0.002}, KILL_CASES[case]]
    out, reference = tmp_path / "out", tmp_path / "reference"
    exp = write_experiment(tmp_path / "exp.toml", out, stages, n=60, seed=4, mu=1.0,
                           run={"checkpoint_every_steps": 1})
    partial, final = out / "2-shear.partial.h5", out / "2-shear.h5"
    _kill_when_partial_appears(exp, partial, final)
    assert int(load_checkpoint(partial).progress["step"]) >= 1
    assert not read_attrs(partial)["complete"]

    resumed = subprocess.run(_command(exp), capture_output=True, text=True, timeout=600, env=_env())
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "[2-shear] resuming from the in-progress checkpoint at step" in resumed.stdout
    uninterrupted = subprocess.run(_command(exp, "--output", str(reference)), capture_output=True,
                                   text=True, timeout=600, env=_env())
    assert uninterrupted.returncode == 0, uninterrupted.stdout + uninterrupted.stderr
    for name in FILES:
        assert_same_datasets(reference / name, out / name)
    assert_same_datasets(reference / final.name, final, groups=("analysis",))
    ck = load_checkpoint(final)
    steps = round(KILL_CASES[case]["gamma"] / 0.0005)
    assert len(ck.series["gamma_xy"]) == steps + 1
    assert ck.series["gamma_xy"][-1] == pytest.approx(KILL_CASES[case]["gamma"], abs=1e-14)
    assert ck.state.tilt != 0.0
    if case == "pressure":
        P = ck.series["P"][1:]
        assert np.all(np.abs(P - 0.002) <= 1e-6 * 0.002)
    else:
        assert np.all(ck.series["eps_v"] == ck.series["eps_v"][0])  # constant volume
