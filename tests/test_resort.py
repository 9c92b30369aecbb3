"""Re-sorting the disks along space during a run (relabel.py) changes the labels, not the physics:
the same forces, contacts and tangential springs after un-permuting (to the round-off of sums in
another order), checkpoints and exports in the user's order whatever the engine's slots, and a
bitwise resume from a checkpoint written after a re-sort."""

import h5py
import numpy as np
import pytest
from conftest import GENERATE, write_experiment

import faults
from granular_cli import simulation
from granular_cli.checkpoint import load_checkpoint, save_checkpoint
from granular_cli.interop.lammps import read_lammps_data, write_lammps_data
from granular_cli.interop.network import contact_network
from granular_cli.packing import random_packing, spatial_order
from granular_cli.relabel import RESORT_FRACTION, RESORT_MIN_PARTICLES, resort_enabled
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw

# Undamped, and kt a power of two, so that a resumed run is bitwise: a State holds full-step
# velocities while the last damped forces used half-step ones (test_engine_history.py), and a
# sliding contact's spring is stored as mu f_n / kt, from which kt s gives back mu f_n exactly
# only for such a kt (otherwise a fresh force evaluation can differ from the run's in the last
# bit, with or without re-sorting).
LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5)
DAMPED = ContactLaw(kn=1.0, kt=0.7, mu=0.5, gamma_n=0.1, gamma_t=0.05)
CHECK_EVERY = 50  # the MD steps between checks (ENERGY_CHECK_EVERY), short for the tests


def gas(n=500, phi=0.7, seed=3, v=0.03, ordered=True):
    """A dense granular gas: enough motion that disks leave their cells within ~100 steps."""
    state = random_packing(n, phi, seed=seed)
    if ordered:
        state = spatial_order(state)
    state.velocities[:] = np.random.default_rng(seed + 1).normal(0.0, v, (state.n, 2))
    return state


def user(sim):
    """The simulation's state in the user's order, its contact history synced."""
    sim.sync_history()
    return sim.state.copy().in_user_order()


def user_forces(sim):
    f, t = sim.compute_forces()
    out_f, out_t = np.empty_like(f), np.empty_like(t)
    out_f[sim.state.ids], out_t[sim.state.ids] = f, t
    return out_f, out_t


@pytest.fixture
def frequent_checks(monkeypatch):
    monkeypatch.setattr(simulation, "ENERGY_CHECK_EVERY", CHECK_EVERY)


def test_the_setting():
    assert resort_enabled(True, 10) and not resort_enabled(False, 10 ** 7)
    assert not resort_enabled("auto", 3000)
    assert resort_enabled("auto", RESORT_MIN_PARTICLES)
    with pytest.raises(ValueError, match="true, false or 'auto'"):
        resort_enabled(1, 10)
    assert Simulation(gas(50), LAW).resort is False  # off unless asked


@pytest.mark.parametrize("law", [LAW, DAMPED], ids=["undamped", "damped"])
def test_a_relabelling_keeps_forces_contacts_and_springs(law):
    sim = Simulation(gas(), law)
    sim.run_md(300)
    f0, t0 = user_forces(sim)  # (with damping this caps springs at the full-step velocities)
    before = user(sim)
    assert len(before.tangential_spring) > 100 and np.any(before.tangential_spring != 0)
    sim.relabel(np.random.default_rng(5).permutation(sim.state.n))
    assert not sim.state.user_ordered
    f1, t1 = user_forces(sim)
    scale = np.max(np.abs(f0))
    np.testing.assert_allclose(f1, f0, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(t1, t0, rtol=0, atol=1e-12 * scale)
    after = user(sim)
    assert np.array_equal(after.contact_pairs, before.contact_pairs)
    assert np.array_equal(after.contact_shifts, before.contact_shifts)
    np.testing.assert_allclose(after.tangential_spring, before.tangential_spring, rtol=1e-12,
                               atol=1e-15)
    for name in ("positions", "velocities", "angular_velocities", "radii", "masses"):
        assert np.array_equal(getattr(after, name), getattr(before, name)), name


def test_a_resorted_run_has_the_physics_of_an_unsorted_one(frequent_checks):
    start = gas()
    plain = Simulation(start.copy(), LAW)
    sorted_ = Simulation(start.copy(), LAW, resort=True)
    assert sorted_.disorder() <= RESORT_FRACTION  # made in spatial order: no re-sort at once
    for sim in (plain, sorted_):
        sim.run_md(400)
    assert sorted_.resorts >= 2 and plain.resorts == 0  # mid-run, from the motion
    assert sorted_.disorder() < plain.disorder()  # (no check at the end of a run)
    a, b = user(plain), user(sorted_)
    # round-off of sums in another order, grown over 400 steps of a chaotic gas
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.velocities, a.velocities, rtol=0, atol=1e-9)
    assert np.array_equal(b.contact_pairs, a.contact_pairs)
    assert np.array_equal(b.contact_shifts, a.contact_shifts)
    np.testing.assert_allclose(b.tangential_spring, a.tangential_spring, rtol=0, atol=1e-8)
    fa, _ = user_forces(plain)
    fb, _ = user_forces(sorted_)
    np.testing.assert_allclose(fb, fa, rtol=0, atol=1e-7 * np.max(np.abs(fa)))


def test_random_labels_are_sorted_at_the_start_of_a_run():
    sim = Simulation(gas(ordered=False), LAW, resort=True)
    assert sim.disorder() > 0.4  # random labels: about half the slots descend
    sim.run_md(1)
    assert sim.resorts == 1 and sim.disorder() < 0.01  # (one step moved a few)
    sim.relax(ftol=1e-3, max_iter=10)  # sorted already: nothing to do
    assert sim.resorts == 1


def test_checkpoints_and_exports_are_in_the_user_order(tmp_path, frequent_checks):
    start = gas(ordered=False)
    sims = {"plain": Simulation(start.copy(), LAW), "sorted": Simulation(start.copy(), LAW,
                                                                          resort=True)}
    for name, sim in sims.items():
        sim.run_md(300)
        sim.sync_history()
        save_checkpoint(tmp_path / f"{name}.h5", sim.state, LAW, stage="md", stage_index=0,
                        config_hash="x")
        write_lammps_data(tmp_path / f"{name}.data", sim.state)
    assert sims["sorted"].resorts >= 2 and not sims["sorted"].state.user_ordered
    with h5py.File(tmp_path / "plain.h5") as fa, h5py.File(tmp_path / "sorted.h5") as fb:
        np.testing.assert_allclose(fb["/state/positions"][()], fa["/state/positions"][()],
                                   rtol=0, atol=1e-9)
        assert np.array_equal(fb["/state/radii"][()], start.radii)  # the user's disk k is k
        assert np.array_equal(fb["/contacts/pairs"][()], fa["/contacts/pairs"][()])
        assert np.array_equal(fa["/state/order"][()], np.arange(start.n))
        assert np.array_equal(fb["/state/order"][()], sims["sorted"].state.ids)
    da, db = (read_lammps_data(tmp_path / f"{k}.data").state for k in ("plain", "sorted"))
    assert np.array_equal(db.radii, start.radii)
    np.testing.assert_allclose(db.positions, da.positions, rtol=0, atol=1e-9)
    na, nb = (contact_network(sim.state, LAW) for sim in sims.values())
    assert np.array_equal(nb.i, na.i) and np.array_equal(nb.j, na.j)
    np.testing.assert_allclose(nb.force, na.force, rtol=0, atol=1e-7 * np.max(np.abs(na.force)))
    # loaded, the state takes up the engine's slots again
    loaded = load_checkpoint(tmp_path / "sorted.h5")
    assert np.array_equal(loaded.state.ids, sims["sorted"].state.ids)


def test_resume_after_a_resort_is_bitwise(tmp_path, frequent_checks):
    start = gas()
    straight = Simulation(start.copy(), LAW, resort=True)
    straight.run_md(300)
    sorts = straight.resorts
    assert sorts >= 2
    straight.sync_history()
    save_checkpoint(tmp_path / "mid.h5", straight.state, LAW, stage="md", stage_index=0,
                    config_hash="x", complete=False, progress={"step": 300})
    ck = load_checkpoint(tmp_path / "mid.h5")
    for name in ("positions", "velocities", "angular_velocities", "radii", "masses", "inertia",
                 "ids", "contact_pairs", "contact_shifts", "tangential_spring"):
        assert np.array_equal(getattr(ck.state, name), getattr(straight.state, name)), name
    resumed = Simulation(ck.state, LAW, resort=True)
    for sim in (straight, resumed):
        sim.run_md(300)
    assert straight.resorts > sorts and resumed.resorts == straight.resorts - sorts
    a, b = straight.sync_history(), resumed.sync_history()
    for name in ("positions", "velocities", "angular_velocities", "ids", "contact_pairs",
                 "contact_shifts", "tangential_spring"):
        assert np.array_equal(getattr(resumed.state, name), getattr(straight.state, name)), name
    assert np.array_equal(resumed.force, straight.force)
    assert a.count == b.count


def test_parallel_kernels_follow_a_relabelling(monkeypatch, frequent_checks):
    monkeypatch.setattr(simulation, "PARALLEL_MIN_PARTICLES", 100)
    start = gas()
    serial = Simulation(start.copy(), LAW, resort=True)
    threaded = Simulation(start.copy(), LAW, resort=True, threads=2, kernels="parallel")
    if not threaded.parallel:
        pytest.skip("one core only")
    for sim in (serial, threaded):
        sim.run_md(300)
    assert serial.resorts == threaded.resorts >= 2
    assert np.array_equal(threaded.state.positions, serial.state.positions)
    assert np.array_equal(threaded.spring, serial.spring)


# -- the pipeline: [run] resort = true, a run killed after a re-sort resumes bitwise -------------

PATH_STAGES = [dict(GENERATE),
               {"type": "compress", "eps_v": -0.01, "d_eps": 0.002},
               {"type": "shear", "gamma": 0.01, "d_gamma": 0.002, "snapshot_every": 2,
                "frames_every": 2, "frames": ["lammps-dump"]}]
PATH_RUN = {"checkpoint_every_steps": 1, "resort": True}


def _run(exp):
    result = faults.outcome(faults.invoke("run", exp, "-q"))
    assert result.code == 0, faults.tagged("[run failed]", result)


def test_a_killed_path_run_with_resort_resumes_bitwise(tmp_path):
    ref = tmp_path / "ref"
    ref.mkdir()
    _run(write_experiment(ref / "exp.toml", ref / "out", PATH_STAGES, n=60, run=PATH_RUN))
    shear = load_checkpoint(ref / "out" / "2-shear.h5")
    # the jammed packing is far from cell order: the first relaxation re-sorted it
    assert not shear.state.user_ordered
    # the file in the user's order: disk k has generate's radius k
    with h5py.File(ref / "out" / "0-generate.h5") as f0, h5py.File(ref / "out" / "2-shear.h5") as f:
        assert np.array_equal(f["/state/radii"][()], f0["/state/radii"][()])
        assert np.array_equal(f0["/state/order"][()], np.arange(60))
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, PATH_STAGES, n=60, run=PATH_RUN)
    faults.run_killed(tmp_path, {"at": "checkpoint", "stage": "shear", "step": 3},
                      ["run", exp, "-q"])
    assert not load_checkpoint(out / "2-shear.partial.h5").state.user_ordered
    _run(exp)
    faults.assert_same_run(ref / "out", out)
    assert (out / "2-shear.frames.dump").read_text() == (ref / "out" /
                                                         "2-shear.frames.dump").read_text()
