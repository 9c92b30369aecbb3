"""The tilted cell in the remaining places: extended XYZ (written, read back, and read by ASE
with the same cell and positions), the trajectory of a simple-shear stage, the choice of a
stored state by gamma_xy, and the force-network plot of a tilted state."""

import math

import numpy as np
import pytest
from conftest import GENERATE, write_experiment

from granular_cli.checkpoint import load_checkpoint, save_checkpoint
from granular_cli.conventions import gamma_xy_of
from granular_cli.errors import InputError
from granular_cli.interop import checkpoint_states, read_xyz, read_xyz_frame, write_xyz
from granular_cli.interop.xyz import wrap_tilted
from granular_cli.packing import random_packing
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw

ase_io = pytest.importorskip("ase.io")

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.5)


def _sheared(gamma_xy: float, n: int = 80, seed: int = 3):
    sim = Simulation(random_packing(n, 0.88, seed=seed), LAW)
    sim.relax(ftol=1e-6)
    sim.set_strain(0.0, 0.0, gamma_xy)
    sim.relax(ftol=1e-6)
    sim.sync_history()
    return sim.state.copy()


@pytest.fixture(scope="module")
def path_states():
    """A reference and three states along a simple shear, the last one tilted beyond Lx/2."""
    sim = Simulation(random_packing(80, 0.88, seed=3), LAW)
    sim.relax(ftol=1e-6)
    out = [sim.state.copy()]
    for g in (0.05, 0.3, 0.8):
        sim.set_strain(0.0, 0.0, g)
        sim.relax(ftol=1e-6)
        sim.sync_history()
        out.append(sim.state.copy())
    return out


def _fractional(state, positions):
    H = np.array([[state.box[0], state.tilt], [0.0, state.box[1]]])
    return np.linalg.solve(H, positions.T).T


def test_wrapped_positions_lie_in_the_tilted_cell_and_are_images_of_the_disks(path_states):
    state = path_states[-1]
    assert state.tilt > state.box[0] / 2  # beyond the reduced range
    w = wrap_tilted(state.positions, state.box, state.tilt)
    s = _fractional(state, w)
    assert np.all(s >= 0) and np.all(s < 1)
    # each wrapped position is the disk moved by whole cell vectors
    shift = _fractional(state, state.positions - w)
    assert np.allclose(shift, np.round(shift), atol=1e-9)
    assert np.any(np.round(shift) != 0)


def test_a_tilted_xyz_round_trips_through_granmod_and_ase(tmp_path, path_states):
    state = path_states[2]
    path = write_xyz(tmp_path / "tilted.xyz", state)
    head = path.read_text().splitlines()[1]
    lx, ly = (float(v) for v in state.box)
    assert head.startswith(f'Lattice="{lx!r} 0 0 {state.tilt!r} {ly!r} 0 0 0 1"')
    atoms = ase_io.read(path)
    H3 = np.array([[lx, 0, 0], [state.tilt, ly, 0], [0, 0, 1.0]])
    assert np.array_equal(atoms.cell.array, H3)
    assert tuple(atoms.pbc) == (True, True, False)
    w = wrap_tilted(state.positions, state.box, state.tilt)
    assert np.array_equal(atoms.positions[:, :2], w)
    # ASE's own fractional coordinates of the cell: inside [0, 1)
    frac = atoms.get_scaled_positions(wrap=False)[:, :2]
    assert np.all(frac > -1e-12) and np.all(frac < 1 + 1e-12)
    g_xy = gamma_xy_of(state.box, state.tilt, state.box_ref, state.tilt_ref)
    assert atoms.info["gamma_xy"] == g_xy and g_xy == pytest.approx(0.3, abs=1e-12)
    back = read_xyz(path)
    assert back.tilt == state.tilt and back.tilt_ref == state.tilt_ref == 0.0
    assert np.array_equal(back.box, state.box) and np.array_equal(back.box_ref, state.box_ref)
    assert np.array_equal(back.positions, w)
    # ASE writes the file again (8 decimals) with the info it read: the same cell and reference
    ase_io.write(tmp_path / "ase.xyz", atoms, format="extxyz")
    again = read_xyz_frame(tmp_path / "ase.xyz").state
    assert again.tilt == pytest.approx(state.tilt, abs=1e-8) and again.tilt_ref == 0.0
    assert np.allclose(again.positions, w, atol=1e-8)
    # without box_ref and tilt_ref the cell is its own reference: strain zero
    del atoms.info["box_ref"], atoms.info["tilt_ref"]
    ase_io.write(tmp_path / "ase.xyz", atoms, format="extxyz")
    again = read_xyz_frame(tmp_path / "ase.xyz").state
    assert again.tilt_ref == again.tilt and np.array_equal(again.box_ref, again.box)


def test_the_tilted_cell_s_images_are_the_same_contacts_after_a_round_trip(tmp_path, path_states):
    """The wrapped file describes the same packing: the contacts (pairs and overlaps) agree."""
    state = path_states[-1]
    back = read_xyz(write_xyz(tmp_path / "t.xyz", state))
    a = Simulation(state.copy(), ContactLaw(kn=1.0, kt=0.0, mu=0.0)).contacts()
    b = Simulation(back, ContactLaw(kn=1.0, kt=0.0, mu=0.0)).contacts()
    pairs_a = sorted(zip(a.i.tolist(), a.j.tolist(), np.round(a.overlap, 12).tolist()))
    pairs_b = sorted(zip(b.i.tolist(), b.j.tolist(), np.round(b.overlap, 12).tolist()))
    assert len(pairs_a) > state.n and pairs_a == pairs_b


def test_a_rectangular_frame_is_written_as_before(tmp_path):
    state = random_packing(30, 0.8, seed=1)
    head = write_xyz(tmp_path / "r.xyz", state).read_text().splitlines()[1]
    assert head.startswith(f'Lattice="{float(state.box[0])!r} 0 0 0 {float(state.box[1])!r} '
                           f'0 0 0 1"')
    assert "tilt_ref" not in head and "gamma_xy" not in head


def _checkpoint(tmp_path, states):
    from granular_cli.checkpoint import snapshot_to_dict

    snaps = {f"{k:06d}": snapshot_to_dict(s) for k, s in enumerate(states[:-1])}
    path = tmp_path / "ss.h5"
    save_checkpoint(path, states[-1], LAW, stage="shear", stage_index=2, config_hash="x",
                    params={"mode": "simple"}, analysis={"snapshots": snaps})
    return path


def test_a_stored_state_is_chosen_by_its_gamma_xy(tmp_path, path_states, cli):
    path = _checkpoint(tmp_path, path_states)
    ck = load_checkpoint(path)
    (key, state), = checkpoint_states(ck, at=(0.0, 0.0, 0.28))
    assert key == "000002" and state.tilt == path_states[2].tilt
    (key, _), = checkpoint_states(ck, at=(0.0, 0.0, 1.0))
    assert key == "end"
    with pytest.raises(InputError, match=r"differ in gamma_xy \(from 0 to 0\.8\): give the "
                                         r"strain as eps_v,gamma,gamma_xy"):
        checkpoint_states(ck, at=(0.0, 0.0))
    out = tmp_path / "at.xyz"
    result = cli("export", path, out, "--at=0,0,0.04")
    assert result.exit_code == 0, result.output
    assert "state 000001 (eps_v = 0, gamma = 0, gamma_xy = 0.05)" in result.stdout
    assert read_xyz(out).tilt == path_states[1].tilt
    result = cli("export", path, out, "--at=0,0")
    assert result.exit_code == 2 and "give the strain as eps_v,gamma,gamma_xy" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1


def test_the_plot_of_a_tilted_state_draws_its_cell(tmp_path, path_states, cli):
    from granular_cli.plots import force_network_figure

    state = path_states[-1]
    fig, caption = force_network_figure(state, LAW)
    ax = fig.axes[0]
    cell = next(p for p in ax.patches if p.get_gid() == "cell")
    corners = cell.get_xy()[:4]
    xy = state.tilt - round(state.tilt / state.box[0]) * state.box[0]
    assert abs(xy) <= state.box[0] / 2
    assert np.allclose(corners, [[0, 0], [state.box[0], 0], [state.box[0] + xy, state.box[1]],
                                 [xy, state.box[1]]])
    assert ax.get_xlim() == pytest.approx((min(0.0, xy), state.box[0] + max(0.0, xy)))
    # every disk centre drawn inside the parallelogram or an image of one that reaches into it
    disks = next(c for c in ax.collections if c.get_gid() == "disks")
    assert len(disks.get_offsets()) > state.n - 10
    assert "gamma_xy = 0.8" in caption and "parallelogram" in caption
    path = _checkpoint(tmp_path, path_states)
    result = cli("plot", path, "-o", tmp_path / "net.png", "--at=0,0,0.3")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "net.png").stat().st_size > 10_000
    # a rectangular state draws no cell outline
    fig, _ = force_network_figure(path_states[0], LAW)
    assert not [p for p in fig.axes[0].patches if p.get_gid() == "cell"]


def test_a_simple_shear_stage_writes_its_xyz_trajectory(tmp_path):
    stages = [GENERATE, {"type": "shear", "mode": "simple", "gamma": 0.02, "d_gamma": 0.01,
                         "frames_every": 1, "frames": ["xyz"]}]
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, stages, n=40, seed=2, mu=0.0)
    from typer.testing import CliRunner

    from granular_cli.cli.main import app

    result = CliRunner().invoke(app, ["run", str(exp), "--quiet"])
    assert result.exit_code == 0, result.output
    frames = ase_io.read(out / "1-shear.frames.xyz", index=":")
    ck = load_checkpoint(out / "1-shear.h5")
    assert list(ck.analysis["frames"]["files"]) == ["1-shear.frames.xyz"]
    assert [a.info["gamma_xy"] for a in frames][-1] == pytest.approx(0.02, abs=1e-14)
    last = frames[-1]
    assert last.cell.array[1, 0] == ck.state.tilt != 0.0
    assert np.array_equal(last.positions[:, :2],
                          wrap_tilted(ck.state.positions, ck.state.box, ck.state.tilt))
    assert math.isclose(last.cell.array[1, 0] / last.cell.array[1, 1], 0.02, abs_tol=1e-14)
    # the run folder's stress-strain curves: the simple shear against gamma_xy
    from granular_cli.plots import run_curves, stress_strain_figure

    [curve] = [c for c in run_curves(out) if c.stage == "shear"]
    assert curve.coordinate == "gamma_xy"
    fig, caption = stress_strain_figure(out)
    ax = next(a for a in fig.axes if a.get_xlabel() == "gamma_xy (simple shear)")
    x = ax.get_lines()[0].get_xdata()
    np.testing.assert_allclose(x, ck.series["gamma_xy"], rtol=0, atol=0)
    assert "gamma_xy from 0 to 0.02" in caption


def test_import_of_a_tilted_xyz_frame_keeps_the_cell(tmp_path, path_states, cli):
    state = path_states[2]
    path = write_xyz(tmp_path / "t.xyz", state)
    result = cli("import", path, tmp_path / "t.h5")
    assert result.exit_code == 0, result.output
    assert f"tilt {state.tilt:.6g}" in result.stdout and "gamma_xy = 0.3," in result.stdout
    ck = load_checkpoint(tmp_path / "t.h5")
    assert ck.state.tilt == state.tilt and ck.state.tilt_ref == 0.0
    assert np.array_equal(ck.state.positions, wrap_tilted(state.positions, state.box,
                                                          state.tilt))
