"""Trajectory and contact files (granular_cli/interop/, ``granmod export | import``): every export
read back by ASE, the anchor that reads extended XYZ and LAMMPS dumps, and by hand, field by
field against the states; granmod's XYZ reader on its own, ASE's and OVITO's files; which stored
states an export takes; what a LAMMPS data file loses; one-line errors on bad input.

The states are a small frictional packing, relaxed and sheared by the engine (so that its
springs are stretched and some slide), with disks moved to other periodic images; forces,
torques and stresses are checked against the naive twin (tests/naive.py)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from naive import naive_of

from granular_cli.checkpoint import load_checkpoint, save_checkpoint, with_snapshots
from granular_cli.conventions import strain_from_box
from granular_cli.errors import InputError
from granular_cli.interop import (checkpoint_states, contact_network, frame_step, read_xyz,
                                  read_xyz_frame, read_xyz_frames, stored_states, wrap, write_xyz)
from granular_cli.packing import random_packing
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw, State

try:
    import ase
    import ase.io
except ImportError:  # ASE is in the test extra; the other tests need no ASE
    ase = None
needs_ase = pytest.mark.skipif(ase is None, reason="needs ASE (pip install ase)")

LAW = ContactLaw(kn=1.0, kt=0.5, mu=0.3)
OVITO = Path(__file__).parent / "data" / "ovito"


def one_line_error(result, start: str, code: int = 2):
    """Failed with one ``error: <start>...`` line on stderr and no traceback."""
    assert result.exit_code == code, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {start}"), result.stderr
    assert "Traceback" not in result.output


def moved(state: State, rng) -> State:
    """The same packing with disks moved by whole boxes (unwrapped far outside), its contact
    shifts adjusted so that every branch vector stays, and random velocities and spins."""
    s = state.copy()
    k = rng.integers(-2, 3, (s.n, 2))
    s.positions += k * s.box
    i, j = s.contact_pairs[:, 0], s.contact_pairs[:, 1]
    s.contact_shifts = s.contact_shifts + k[i] - k[j]
    s.velocities[:] = rng.normal(0, 0.1, (s.n, 2))
    s.angular_velocities[:] = rng.normal(0, 0.1, s.n)
    return s


def sheared_states(n: int = 60, seed: int = 2) -> list[State]:
    """Three states along a shear path at constant volume of a relaxed frictional packing."""
    rng = np.random.default_rng(seed)
    sim = Simulation(random_packing(n, 0.9, seed=seed, aspect=1.3), LAW)
    sim.relax(ftol=1e-9)
    out = []
    for gamma in (0.01, 0.02, 0.03):
        sim.set_strain(0.0, gamma)
        sim.relax(ftol=1e-9)
        sim.sync_history()
        out.append(moved(sim.state, rng))
    return out


def checkpoint_with_snapshots(path: Path, states: list[State]) -> Path:
    """A shear checkpoint: snapshots 000001..000003 (the last one the end state, as the path
    stages store it) and series of 4 rows (the start and 3 steps)."""
    snaps = {f"{k + 1:06d}": s for k, s in enumerate(states)}
    strains = np.array([[0.0, 0.0]] + [strain_from_box(s.box, s.box_ref) for s in states])
    series = {"eps_v": strains[:, 0], "gamma": strains[:, 1], "P": np.linspace(1e-3, 2e-3, 4),
              "tau": np.linspace(0.0, -1e-3, 4)}
    return save_checkpoint(path, states[-1], LAW, stage="shear", stage_index=2, config_hash="x",
                           series=series, analysis=with_snapshots({}, snaps))


@pytest.fixture(scope="module")
def states():
    return sheared_states()


@pytest.fixture(scope="module")
def checkpoint(states, tmp_path_factory):
    return checkpoint_with_snapshots(tmp_path_factory.mktemp("ck") / "2-shear.h5", states)


def test_the_states_are_what_the_checks_need(states):
    """Precondition: stretched springs, some sliding contacts, disks outside the box."""
    for s in states:
        net = contact_network(s, LAW)
        assert net.count > s.n and np.count_nonzero(s.tangential_spring) > s.n // 2
        assert np.any(np.abs(s.positions) > 2 * s.box)
    assert any(contact_network(s, LAW).sliding.any() for s in states)


# -- which stored states --------------------------------------------------------------------------

def test_checkpoint_states_follow_the_selection_rules(checkpoint, states):
    ck = load_checkpoint(checkpoint)
    # the last snapshot is the end state: it is not repeated
    assert [k for k, _ in stored_states(ck)] == ["000001", "000002", "end"]
    [(key, s)] = checkpoint_states(ck)
    assert key == "end" and np.array_equal(s.positions, states[-1].positions)
    for asked in ("2", "000002", " 02 "):
        [(key, s)] = checkpoint_states(ck, snapshot=asked)
        assert key == "000002" and np.array_equal(s.positions, states[1].positions)
    assert checkpoint_states(ck, snapshot="end")[0][0] == "end"
    gammas = [strain_from_box(s.box, s.box_ref)[1] for s in states]
    assert checkpoint_states(ck, at=(0.0, gammas[0] + 0.004))[0][0] == "000001"
    assert checkpoint_states(ck, at=(-1.0, 1.0))[0][0] == "end"  # far away: the nearest
    every = checkpoint_states(checkpoint, every=True)  # a path works as well as a Checkpoint
    assert [k for k, _ in every] == ["000001", "000002", "end"]
    assert [frame_step(ck, k) for k, _ in every] == [1, 2, 3]  # end: 4 series rows - 1
    with pytest.raises(InputError, match=r"no snapshot '7'; the stored states are 000001, "
                                         r"000002, end"):
        checkpoint_states(ck, snapshot="7")
    with pytest.raises(InputError, match="at most one"):
        checkpoint_states(ck, snapshot="1", every=True)


def test_a_checkpoint_without_snapshots_has_its_end_state_only(tmp_path, states):
    path = save_checkpoint(tmp_path / "c.h5", states[0], LAW, stage="compress", stage_index=1,
                           config_hash="x")
    ck = load_checkpoint(path)
    assert [k for k, _ in checkpoint_states(ck, every=True)] == ["end"]
    assert frame_step(ck, "end") == 0


# -- extended XYZ ---------------------------------------------------------------------------------

def assert_frame_is_state(atoms, state: State):
    """An ASE frame of granmod's XYZ holds the state, field by field."""
    w, _ = wrap(state.positions, state.box)
    n = state.n
    assert len(atoms) == n and set(atoms.get_chemical_symbols()) == {"X"}
    assert np.array_equal(atoms.cell.array, np.diag([state.box[0], state.box[1], 1.0]))
    assert tuple(atoms.pbc) == (True, True, False)
    assert np.array_equal(atoms.positions[:, :2], w) and np.all(atoms.positions[:, 2] == 0)
    assert np.array_equal(atoms.get_masses(), state.masses)  # ASE's own masses column
    # get_velocities() = momenta / masses: two roundings of m v / m
    v = atoms.get_velocities()
    assert np.allclose(v[:, :2], state.velocities, rtol=3e-16, atol=0) and np.all(v[:, 2] == 0)
    assert np.array_equal(atoms.arrays["velo"][:, :2], state.velocities)  # OVITO's, exact
    assert np.array_equal(atoms.arrays["radius"], state.radii)
    assert np.array_equal(atoms.arrays["omega"][:, 2], state.angular_velocities)
    assert np.all(atoms.arrays["omega"][:, :2] == 0)
    assert np.array_equal(atoms.arrays["id"], np.arange(1, n + 1))
    eps_v, gamma = strain_from_box(state.box, state.box_ref)
    assert atoms.info["eps_v"] == eps_v and atoms.info["gamma"] == gamma
    assert np.array_equal(atoms.info["box_ref"], state.box_ref)


@needs_ase
def test_one_xyz_state_reads_in_ase(cli, checkpoint, states, tmp_path):
    out = tmp_path / "end.xyz"
    result = cli("export", checkpoint, out)
    assert result.exit_code == 0, result.output
    assert re.search(r"state end \(eps_v = \S+, gamma = 0.03\)", result.stdout)
    atoms = ase.io.read(out)
    assert_frame_is_state(atoms, states[-1])
    assert atoms.info["state"] == "end" and atoms.info["stage"] == "shear"


@needs_ase
def test_every_stored_state_is_one_xyz_frame_in_ase(cli, checkpoint, states, tmp_path):
    out = tmp_path / "path.extxyz"
    result = cli("export", checkpoint, out, "--all-snapshots")
    assert result.exit_code == 0, result.output
    assert "3 frames: 000001 000002 end" in result.stdout
    frames = ase.io.read(out, index=":")
    assert len(frames) == 3
    for atoms, state, step in zip(frames, states, (1, 2, 3)):
        assert_frame_is_state(atoms, state)
        assert atoms.info["step"] == step
    assert frames[-1].info["state"] == "end"


def test_read_xyz_gives_back_the_states(tmp_path, states):
    path = write_xyz(tmp_path / "s.xyz", states, [{"k": i} for i in range(3)])
    frames = read_xyz_frames(path)
    assert len(frames) == 3
    for k, state in enumerate(states):
        for back in (read_xyz(path, frame=k), read_xyz(path, frame=k - 3), frames[k].state):
            assert np.array_equal(back.positions, wrap(state.positions, state.box)[0])
            for name in ("velocities", "angular_velocities", "radii", "masses", "inertia", "box",
                         "box_ref"):
                assert np.array_equal(getattr(back, name), getattr(state, name)), name
            assert len(back.contact_pairs) == 0  # a file has no contact history
        assert frames[k].info["k"] == str(k) and np.array_equal(frames[k].ids,
                                                                np.arange(1, state.n + 1))
    assert np.array_equal(read_xyz(path).positions, frames[-1].state.positions)  # default: last
    with pytest.raises(InputError, match=r"no frame 3: the file has 3 frames \(0 to 2, or -1"):
        read_xyz(path, frame=3)


@needs_ase
def test_read_xyz_reads_an_ase_written_disk_packing(tmp_path, states):
    state = states[0]
    n = state.n
    w, _ = wrap(state.positions, state.box)
    atoms = ase.Atoms(["X"] * n, positions=np.c_[w, np.zeros(n)],
                      cell=[state.box[0], state.box[1], 2.0], pbc=[True, True, False])
    atoms.set_masses(state.masses)
    atoms.set_velocities(np.c_[state.velocities, np.zeros(n)])
    atoms.new_array("radii", state.radii)
    path = tmp_path / "ase.xyz"
    ase.io.write(path, [atoms, atoms], format="extxyz")
    assert "radii:R:1" in path.read_text().splitlines()[1]
    frame = read_xyz_frame(path, frame=0)
    s = frame.state
    assert frame.frames == 2 and frame.notes == []
    assert np.array_equal(s.box, state.box) and np.array_equal(s.box_ref, state.box)
    # ASE writes 8 decimals (%16.8f): values to half a unit of the 8th
    assert np.allclose(s.positions, w, rtol=0, atol=5.1e-9)
    assert np.allclose(s.radii, state.radii, rtol=0, atol=5.1e-9)
    assert np.allclose(s.masses, state.masses, rtol=0, atol=5.1e-9)
    # velocities from momenta / masses: (5e-9 + |v| 5e-9) / m
    assert np.allclose(s.velocities, state.velocities, rtol=0, atol=1e-8 / state.masses.min())
    assert np.all(s.angular_velocities == 0)  # ASE has no angular velocities
    # without masses: the area density's, and a note
    del atoms.arrays["masses"]
    ase.io.write(path, atoms, format="extxyz")
    frame = read_xyz_frame(path)
    assert np.allclose(frame.state.masses, math.pi * frame.state.radii**2, rtol=1e-15)
    assert frame.notes == ["no mass column: masses pi r^2 (area density 1)"]
    # an area density replaces the file's masses, as for LAMMPS data files
    ase.io.write(path, [atoms], format="extxyz")
    s = read_xyz(path, density=2.5)
    assert np.array_equal(s.masses, 2.5 * np.pi * s.radii**2)


def test_read_xyz_reads_ovito_s_export_of_the_same_state():
    """tests/data/ovito/SOURCE.md: OVITO wrote its own XYZ from granmod's dump of this state."""
    ours = read_xyz(OVITO / "packing_granmod.xyz")
    theirs = read_xyz(OVITO / "packing_ovito.xyz")
    assert theirs.n == ours.n == 400
    # OVITO writes 12 significant digits for the cell, 10 decimals for positions
    assert np.allclose(theirs.box, ours.box, rtol=1e-11, atol=0)
    assert np.array_equal(theirs.box_ref, theirs.box)  # OVITO does not keep granmod's box_ref
    assert np.allclose(theirs.positions, ours.positions, rtol=0, atol=1e-10)
    assert np.allclose(theirs.radii, ours.radii, rtol=2.4e-7, atol=0)  # float32: 2 ulps
    assert np.allclose(theirs.masses, ours.masses, rtol=1e-10, atol=0)
    assert np.allclose(theirs.velocities, ours.velocities, rtol=1e-10, atol=1e-20)
    assert np.allclose(theirs.angular_velocities, ours.angular_velocities, rtol=1e-10, atol=1e-20)


def test_import_of_an_xyz_frame_makes_a_checkpoint(cli, tmp_path, states):
    path = write_xyz(tmp_path / "s.xyz", states)
    out = tmp_path / "in.h5"
    result = cli("import", path, out, "--frame", 1, "--mu", 0.3)
    assert result.exit_code == 0, result.output
    assert "frame 1 of 3, N = 60" in result.stdout and "gamma = 0.02" in result.stdout
    ck = load_checkpoint(out)
    assert ck.attrs["stage"] == "import" and ck.law == LAW and ck.analysis["import"]["frame"] == 1
    assert np.array_equal(ck.state.box_ref, states[1].box_ref)
    assert np.array_equal(ck.state.velocities, states[1].velocities)
    one_line_error(cli("import", path, tmp_path / "x.h5", "--frame", 5),
                   f"{path}: no frame 5: the file has 3 frames")
    one_line_error(cli("import", Path(__file__).parent / "data" / "lammps" / "packing.data",
                       tmp_path / "x.h5", "--frame", 0), "--frame is for extended XYZ files")
    assert not (tmp_path / "x.h5").exists()


GOOD_XYZ = """2
Lattice="10 0 0 0 8 0 0 0 1" Properties=species:S:1:pos:R:3:radius:R:1 pbc="T T F"
X 1 1 0 0.5
X 4 4 0 0.6
"""

BAD_XYZ = {
    "empty": ("", "empty file"),
    "count": (GOOD_XYZ.replace("2\n", "two\n", 1),
              "line 1: the particle count 'two' is not an integer"),
    "truncated": (GOOD_XYZ.replace("2\n", "3\n", 1),
                  "the frame at line 1 has 2 rows, its count says 3 (truncated file?)"),
    "one disk": ("1\n" + GOOD_XYZ.splitlines()[1] + "\nX 1 1 0 0.5\n",
                 "line 1: 1 particles: granmod needs at least 2"),
    "no lattice": (GOOD_XYZ.replace('Lattice="10 0 0 0 8 0 0 0 1" ', ""),
                   "line 2: no Lattice in the comment line: granmod needs the periodic box"),
    "quote": (GOOD_XYZ.replace('0 0 1"', "0 0 1"), "line 2: comment line cannot be parsed"),
    "a1 not along x": (GOOD_XYZ.replace("10 0 0 0 8", "10 1 0 0 8"),
                       "line 2: the Lattice is not a cell in the x-y plane with its first "
                       "vector along x"),
    "a2 out of the plane": (GOOD_XYZ.replace("10 0 0 0 8 0", "10 0 0 1 8 0.5"),
                            "line 2: the Lattice is not a cell in the x-y plane"),
    "lattice numbers": (GOOD_XYZ.replace("10 0 0 0 8 0 0 0 1", "10 0 0 0 8 0 0 0"),
                        "line 2: Lattice has 8 numbers, expected 9"),
    "not periodic": (GOOD_XYZ.replace('pbc="T T F"', 'pbc="T F F"'),
                     "line 2: pbc=\"T F F\": granmod's box is periodic in x and y"),
    "no radius": (GOOD_XYZ.replace(":radius:R:1", "").replace(" 0.5\n", "\n")
                  .replace(" 0.6\n", "\n"),
                  "line 2: no radius (or radii) property: granmod needs the disk radii"),
    "properties": (GOOD_XYZ.replace("radius:R:1", "radius:Q:1"),
                   "line 2: Properties entry radius:Q:1 is not name:S|I|R|L:count"),
    "columns": (GOOD_XYZ.replace("X 4 4 0 0.6", "X 4 4 0.6"),
                "line 4: row has 4 columns, the Properties give 5"),
    "not a number": (GOOD_XYZ.replace("X 4 4 0", "X 4 four 0"),
                     "line 4: pos 'four' is not a number"),
    "nan": (GOOD_XYZ.replace("X 4 4 0", "X 4 nan 0"), "line 4: pos is nan, not finite"),
    "3d": (GOOD_XYZ.replace("X 4 4 0", "X 4 4 1"),
           "line 4: z = 1 differs from the first disk's 0: not a 2D packing"),
    "radius": (GOOD_XYZ.replace("0 0.5", "0 0"), "line 3: radius 0, expected > 0"),
}


def test_the_good_xyz_file_reads(tmp_path):
    path = tmp_path / "good.xyz"
    path.write_text(GOOD_XYZ)
    frame = read_xyz_frame(path)
    s = frame.state
    assert np.array_equal(s.positions, [[1, 1], [4, 4]]) and np.array_equal(s.box, [10, 8])
    assert np.array_equal(s.masses, math.pi * np.array([0.5, 0.6]) ** 2)
    assert frame.ids is None and np.all(s.velocities == 0)


@pytest.mark.parametrize("case", sorted(BAD_XYZ))
def test_bad_xyz_files_fail_with_one_line(case, tmp_path, cli):
    text, problem = BAD_XYZ[case]
    path = tmp_path / "bad.xyz"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_xyz(path)
    assert str(info.value).startswith(f"{path}: {problem}"), str(info.value)
    out = tmp_path / "out.h5"
    one_line_error(cli("import", path, out), f"{path}: {problem}")
    assert not out.exists()


# -- LAMMPS dump custom ---------------------------------------------------------------------------

def read_dump(path: Path, item: str) -> list[dict]:
    """Frames of a LAMMPS dump: timestep, count, box and the named columns (as text)."""
    lines = path.read_text().splitlines()
    frames, k = [], 0
    while k < len(lines):
        assert lines[k] == "ITEM: TIMESTEP" and lines[k + 2] == f"ITEM: NUMBER OF {item}"
        count = int(lines[k + 3])
        assert lines[k + 4] == "ITEM: BOX BOUNDS pp pp pp"
        box = np.array([[float(v) for v in line.split()] for line in lines[k + 5:k + 8]])
        head = lines[k + 8].split()
        assert head[:2] == ["ITEM:", item]
        rows = [line.split() for line in lines[k + 9:k + 9 + count]]
        assert all(len(r) == len(head) - 2 for r in rows)
        columns = {name: np.array([r[c] for r in rows]) for c, name in enumerate(head[2:])}
        frames.append({"step": int(lines[k + 1]), "box": box, **columns})
        k += 9 + count
    return frames


@needs_ase
def test_dump_custom_reads_in_ase_and_holds_each_state(cli, checkpoint, states, tmp_path):
    out = tmp_path / "path.dump"
    result = cli("export", checkpoint, out, "--all-snapshots")  # the format from the suffix
    assert result.exit_code == 0, result.output
    frames = ase.io.read(out, index=":", format="lammps-dump-text", units="ASE")
    ours = read_dump(out, "ATOMS")
    assert len(frames) == len(ours) == 3 and [f["step"] for f in ours] == [1, 2, 3]
    for atoms, d, state in zip(frames, ours, states):
        n = state.n
        w, image = wrap(state.positions, state.box)
        naive = naive_of(state, LAW, springs=spring_dict(state))
        # ASE: cell, positions, velocities, forces, per-disk stress
        assert np.array_equal(np.diag(atoms.cell.array)[:2], state.box)
        assert np.array_equal(atoms.positions[:, :2], w)
        assert set(atoms.get_chemical_symbols()) == {"X"}
        assert np.allclose(atoms.get_velocities()[:, :2], state.velocities, rtol=3e-16, atol=0)
        # engine and twin sum the pair forces in other orders: round-off of the largest pair force
        assert np.allclose(atoms.get_forces()[:, :2], naive["force"], rtol=0, atol=1e-13)
        stress = naive_stress(state, naive)
        for c, (a, b) in zip((1, 2, 4), ((0, 0), (1, 1), (1, 0))):
            assert np.allclose(atoms.arrays[f"c_stress[{c}]"], stress[:, a, b], rtol=0, atol=1e-14)
        assert np.all(atoms.arrays["c_stress[3]"] == 0)
        # the columns ASE leaves out, by hand
        assert np.array_equal(d["id"].astype(int), np.arange(1, n + 1))
        assert set(d["element"]) == {"X"} and set(d["type"]) == {"1"}
        assert np.array_equal(d["radius"].astype(float), state.radii)
        assert np.array_equal(d["mass"].astype(float), state.masses)
        assert np.array_equal(d["omegaz"].astype(float), state.angular_velocities)
        assert np.allclose(d["tqz"].astype(float), naive["torque"], rtol=0, atol=1e-14)
        img = np.stack([d["ix"], d["iy"]], axis=1).astype(int)
        assert np.array_equal(img, image) and np.all(d["iz"] == "0") and np.any(img != 0)
        unwrapped = np.stack([d["x"], d["y"]], axis=1).astype(float) + img * state.box
        # wrapping and unwrapping round to half an ulp of i L or x each
        ulp = np.spacing(np.abs(state.positions) + 4 * state.box)
        assert np.all(np.abs(unwrapped - state.positions) <= 2 * ulp)
        assert np.array_equal(d["box"], [[0, state.box[0]], [0, state.box[1]], [-0.5, 0.5]])
        # the disks' shares add up to V sigma (compression negative, as stress/atom)
        total = np.array([d[f"c_stress[{c}]"].astype(float).sum() for c in (1, 2, 4)])
        sigma = naive["sigma"]
        assert np.allclose(total / state.volume, [sigma[0, 0], sigma[1, 1], sigma[1, 0]],
                           rtol=1e-12, atol=0)


def spring_dict(state: State) -> dict:
    """The state's contact history as the naive twin's ``{(i, j, sx, sy): spring}``."""
    return {(int(i), int(j), int(sx), int(sy)): float(v) for (i, j), (sx, sy), v
            in zip(state.contact_pairs, state.contact_shifts, state.tangential_spring)}


def naive_stress(state: State, naive: dict) -> np.ndarray:
    """Each disk's share ``[n, 2, 2]`` of V sigma from the twin's contacts: 1/2 f (x) l."""
    out = np.zeros((state.n, 2, 2))
    springs = naive["springs"]
    for i, j, sx, sy in naive["contacts"]:
        l = state.positions[j] + np.array([sx, sy]) * state.box - state.positions[i]
        r = np.hypot(*l)
        nrm, t = l / r, np.array([-l[1], l[0]]) / r
        overlap = state.radii[i] + state.radii[j] - r
        f = -LAW.kn * overlap * nrm + LAW.kt * springs[(i, j, sx, sy)] * t
        out[i] += 0.5 * np.outer(f, l)
        out[j] += 0.5 * np.outer(f, l)
    return out


# -- LAMMPS dump local: the contact network -------------------------------------------------------

def test_contacts_file_holds_each_contact_network(cli, checkpoint, states, tmp_path):
    out = tmp_path / "contacts.txt"
    result = cli("export", checkpoint, out, "--format", "contacts", "--all-snapshots")
    assert result.exit_code == 0, result.output
    frames = read_dump(out, "BONDS")
    assert [f["step"] for f in frames] == [1, 2, 3]
    for d, state in zip(frames, states):
        naive = naive_of(state, LAW, springs=spring_dict(state))
        _, image = wrap(state.positions, state.box)
        i = d["ParticleIdentifiers.1"].astype(int) - 1
        j = d["ParticleIdentifiers.2"].astype(int) - 1
        pbc = np.stack([d[f"PeriodicImage.{a}"] for a in "XYZ"], axis=1).astype(int)
        assert np.all(pbc[:, 2] == 0)
        # back to granmod's unwrapped image: shift = pbc - image_j + image_i
        shift = pbc[:, :2] - image[j] + image[i]
        keys = [(int(a), int(b), int(sx), int(sy)) for a, b, (sx, sy) in zip(i, j, shift)]
        assert sorted(keys) == sorted(naive["contacts"])  # every touching pair, once
        l = np.stack([d["lx"], d["ly"]], axis=1).astype(float)
        expected = state.positions[j] + shift * state.box - state.positions[i]
        assert np.allclose(l, expected, rtol=0, atol=1e-12)
        fn, ft = d["fn"].astype(float), d["ft"].astype(float)
        overlap = d["overlap"].astype(float)
        assert np.allclose(overlap, state.radii[i] + state.radii[j] - np.hypot(*l.T), rtol=0,
                           atol=1e-14)
        assert np.array_equal(fn, LAW.kn * overlap)
        springs = naive["springs"]
        # a sliding contact's spring may sit a few ulps beyond the cap it was scaled to at the last
        # force evaluation (fn has moved since); the twin rescales it to the cap, the file has kt s
        assert np.allclose(ft, [LAW.kt * springs[k] for k in keys], rtol=0, atol=1e-12 * fn.max())
        sliding = d["sliding"].astype(int).astype(bool)
        assert np.array_equal(sliding, np.abs(ft) >= LAW.mu * fn * (1 - 1e-12))
        # the rows give the state's stress: (1/V) sum f l with f = -fn n + ft t on i
        nrm = l / np.hypot(*l.T)[:, None]
        f = -fn[:, None] * nrm + ft[:, None] * np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
        sigma = np.einsum("ci,cj->ij", f, l) / state.volume
        assert np.allclose(sigma, naive["sigma"], rtol=1e-12, atol=0)
    assert any(f["sliding"].astype(int).any() for f in frames)


# -- LAMMPS data files lose the springs -----------------------------------------------------------

def test_a_data_file_export_says_what_the_lost_springs_change(cli, checkpoint, states, tmp_path):
    result = cli("export", checkpoint, tmp_path / "end.data")
    assert result.exit_code == 0, result.output
    notes = [line for line in result.stdout.splitlines() if line.startswith("note: ")]
    assert len(notes) == 1
    note = notes[0]
    state = states[-1]
    assert f"({np.count_nonzero(state.tangential_spring)} of {len(state.tangential_spring)} " \
           f"contacts have one)" in note
    naive = naive_of(state, LAW, springs=spring_dict(state))
    normal_only = naive_of(state, ContactLaw(kn=LAW.kn, kt=0.0, mu=0.0))
    stored = -naive["sigma"].T  # LAMMPS's p_ab = (1/A) sum d_a f_b = -sigma_ba
    lammps = -normal_only["sigma"].T
    numbers = dict(re.findall(r"(normal-force stress|stored) pxx = (\S+),", note))
    assert float(numbers["normal-force stress"]) == pytest.approx(lammps[0, 0], rel=1e-5)
    assert float(numbers["stored"]) == pytest.approx(stored[0, 0], rel=1e-5)
    assert abs(lammps[0, 0] - stored[0, 0]) > 1e-3 * abs(stored[0, 0])  # a difference to note
    p = re.search(r"P = (\S+) either way", note)
    assert p and float(p.group(1)) == pytest.approx(0.5 * np.trace(stored), rel=1e-5)
    # without friction there are no springs to lose, and no note
    path = save_checkpoint(tmp_path / "f.h5", random_packing(20, 0.9, seed=1), ContactLaw(1, 0, 0),
                           stage="compress", stage_index=1, config_hash="x")
    result = cli("export", path, tmp_path / "f.data")
    assert result.exit_code == 0 and "note:" not in result.stdout


# -- bad choices ----------------------------------------------------------------------------------

def test_bad_export_choices_fail_with_one_line_and_keep_the_old_file(cli, checkpoint, tmp_path):
    old = tmp_path / "old.data"
    old.write_text("precious\n")
    one_line_error(cli("export", checkpoint, old, "--all-snapshots"),
                   f"{old}: a LAMMPS data file holds one state, not 3")
    one_line_error(cli("export", checkpoint, old, "--snapshot", "9"),
                   f"{checkpoint}: no snapshot '9'; the stored states are 000001, 000002, end")
    one_line_error(cli("export", checkpoint, old, "--at", "0.1"),
                   "--at: expected eps_v,gamma or eps_v,gamma,gamma_xy (two or three numbers, "
                   "e.g. -0.04,0.02 or -0.04,0,0.02), got '0.1'")
    one_line_error(cli("export", checkpoint, old, "--at", "nan,0"), "--at: expected eps_v,gamma")
    one_line_error(cli("export", checkpoint, old, "--snapshot", "1", "--at=0,0"),
                   "choose one of --snapshot, --at and --all-snapshots")
    assert old.read_text() == "precious\n"
    result = cli("export", checkpoint, tmp_path / "a.xyz", "--at=-0.001,0.021")  # a negative strain
    assert result.exit_code == 0 and "state 000002" in result.stdout
    one_line_error(cli("export", checkpoint, tmp_path / "a.txt"),
                   f"{tmp_path / 'a.txt'}: cannot tell the format from the suffix '.txt'")
