"""HDF5 checkpoints: bitwise round trips, layout, atomic writes and one-line errors on bad files."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import time
from datetime import datetime, timedelta
from pathlib import Path

import h5py
import numpy as np
import pytest

import granular_cli
from granular_cli import checkpoint as cp
from granular_cli import files
from granular_cli.checkpoint import (CHUNK_BYTES, Checkpoint, load_checkpoint, read_attrs,
                                     save_checkpoint)
from granular_cli.conventions import STRAIN_DEFINITION, STRESS_SIGN, UNITS
from granular_cli.errors import CheckpointError
from granular_cli.simulation import Simulation
from granular_cli.packing import random_packing
from granular_cli.state import ContactLaw, State

LAW = ContactLaw(1, 0.5, 1)
STATE_FIELDS = ("positions", "velocities", "angular_velocities", "radii", "masses", "inertia",
                "box", "box_ref", "contact_pairs", "contact_shifts", "tangential_spring")


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def temp_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def save(path, state, **kw):
    kw.setdefault("stage", "compress")
    kw.setdefault("stage_index", 1)
    kw.setdefault("config_hash", "cafe")
    return save_checkpoint(path, state, kw.pop("law", LAW), **kw)


@pytest.fixture(scope="module")
def relaxed() -> Simulation:
    """A relaxed frictional packing with its contact history synced into the state."""
    state = random_packing(200, 0.86)
    sim = Simulation(state, LAW)
    result = sim.relax(ftol=1e-6)
    assert result.converged, result
    sim.sync_history()
    # the round trip is only a test of the history if there is one, with springs in it
    assert len(state.contact_pairs) > 200
    assert np.count_nonzero(state.tangential_spring) > 100
    return sim


@pytest.fixture
def small_state() -> State:
    state = random_packing(20, 0.5, seed=4)
    state.contact_pairs = np.array([[0, 1], [2, 5]])
    state.contact_shifts = np.array([[0, 0], [1, -1]])
    state.tangential_spring = np.array([0.01, -0.02])
    return state


# -- round trips ----------------------------------------------------------------------------------

def test_round_trip_of_a_relaxed_frictional_packing_is_bitwise(tmp_path, relaxed):
    path = tmp_path / "1-compress.h5"
    series = {"P": np.linspace(0, 1, 7), "steps": np.arange(7),
              "sigma": np.random.default_rng(0).normal(size=(7, 2, 2))}
    params = {"target_P": 1e-3, "rate": 1e-5, "name": "ramp", "nested": {"k": [1, 2]}}
    out = save(path, relaxed.state, stage_index=3, params=params, series=series,
               experiment_toml='[compress]\ntarget_P = 1e-3\n', rng_state='{"seed": 7}',
               complete=False, progress={"step": 120, "phase": "ramp", "fraction": 0.25})
    assert out == path and path.exists()
    assert temp_files(tmp_path) == []

    ck = load_checkpoint(path)
    assert isinstance(ck, Checkpoint) and ck.path == path
    for name in STATE_FIELDS:
        assert same_bits(getattr(ck.state, name), getattr(relaxed.state, name)), name
    assert ck.law == LAW
    assert ck.params == params
    assert list(ck.series) == ["P", "steps", "sigma"]  # insertion order kept
    for name, values in series.items():
        assert same_bits(ck.series[name], values), name
    assert ck.progress == {"step": 120, "phase": "ramp", "fraction": 0.25}

    a = ck.attrs
    assert a["format"] == "granmod-checkpoint" and a["format_version"] == 4
    assert (a["stage"], a["stage_index"], a["config_hash"]) == ("compress", 3, "cafe")
    assert a["complete"] is False
    assert a["params_json"] == json.dumps(params)
    assert a["experiment_toml"] == '[compress]\ntarget_P = 1e-3\n'
    assert a["rng_state"] == '{"seed": 7}'
    assert a["granmod_version"] == granular_cli.__version__
    assert (a["units"], a["sign_convention"], a["strain_definition"]) == (
        UNITS, STRESS_SIGN, STRAIN_DEFINITION)
    created = datetime.fromisoformat(a["created"])
    assert created.utcoffset() == timedelta(0)
    assert read_attrs(path) == a

    # The reloaded simulation sees the same contacts and springs, so the same stress and forces.
    sim = ck.simulation()
    before, after = relaxed.observables(), sim.observables()
    assert same_bits(after["sigma"], before["sigma"])
    assert after["contacts"] == before["contacts"]
    for x, y in zip(sim.static_residual(), relaxed.static_residual()):
        assert same_bits(x, y)
    force, torque = sim.compute_forces()
    assert same_bits(force, relaxed.force) and same_bits(torque, relaxed.torque)
    # the simulation works on a copy: the checkpoint stays as loaded
    sim.state.positions += 1.0
    assert same_bits(ck.state.positions, relaxed.state.positions)


def test_resumed_run_follows_the_uninterrupted_one_bitwise(tmp_path):
    law = ContactLaw(1, 0.3, 0.5)
    sim = Simulation(random_packing(200, 0.86), law)
    assert sim.relax(ftol=1e-6).converged
    sim.sync_history()
    resumed = load_checkpoint(save(tmp_path / "a.h5", sim.state, law=law)).simulation()
    for s in (sim, resumed):
        for _ in range(3):
            s.deform(0.0, 2e-3)
            s.relax(ftol=1e-9)
    assert same_bits(resumed.state.positions, sim.state.positions)


def test_nested_analysis_round_trip(tmp_path, small_state):
    analysis = {
        "moduli": {"E": 1.25, "G": 0.5, "A": -0.01, "method": "fluctuation", "converged": True,
                   "iterations": 42},
        "fabric": {"histogram": np.arange(36, dtype=float), "edges": np.linspace(0, np.pi, 37),
                   "deep": {"deeper": {"tensor": np.eye(2), "labels": ["xx", "yy"]}}},
        "undefined": float("nan"),  # analysis may hold NaN (an undefined quantity); state may not
        "not_measured": None,
        "empty": {},
        "counts": np.array([3, 1, 4], dtype=np.int32),
    }
    path = save(tmp_path / "a.h5", small_state, analysis=analysis)
    got = load_checkpoint(path).analysis

    assert list(got) == list(analysis)
    assert got["moduli"] == analysis["moduli"]
    assert type(got["moduli"]["converged"]) is bool and type(got["moduli"]["iterations"]) is int
    assert same_bits(got["fabric"]["histogram"], analysis["fabric"]["histogram"])
    assert same_bits(got["fabric"]["edges"], analysis["fabric"]["edges"])
    assert same_bits(got["fabric"]["deep"]["deeper"]["tensor"], np.eye(2))
    assert got["fabric"]["deep"]["deeper"]["labels"] == ["xx", "yy"]
    assert np.isnan(got["undefined"])
    assert got["not_measured"] is None
    assert got["empty"] == {}
    assert same_bits(got["counts"], analysis["counts"])
    with h5py.File(path) as f:  # the layout a plain h5py reader sees
        assert isinstance(f["analysis/fabric/deep/deeper"], h5py.Group)
        assert f["analysis/moduli/method"].asstr()[()] == "fluctuation"


def test_analysis_with_unstorable_values_is_refused_before_writing(tmp_path, small_state):
    with pytest.raises(TypeError, match=r"/analysis/x/f: cannot store a value of type object"):
        save(tmp_path / "a.h5", small_state, analysis={"x": {"f": object()}})
    with pytest.raises(ValueError, match="without '/'"):
        save(tmp_path / "a.h5", small_state, analysis={"a/b": 1.0})
    assert list(tmp_path.iterdir()) == []


# -- layout ---------------------------------------------------------------------------------------

def test_large_datasets_are_chunked_and_compressed(tmp_path):
    n = 100_000
    state = random_packing(n, 0.86, seed=1)
    c = 2 * n
    rng = np.random.default_rng(1)
    state.contact_pairs = np.sort(rng.integers(0, n, (c, 2)), axis=1)
    state.contact_shifts = rng.integers(-1, 2, (c, 2))
    state.tangential_spring = rng.normal(size=c)
    path = save(tmp_path / "big.h5", state, series={"P": np.linspace(0, 1, 1000), "short": np.ones(3)})

    with h5py.File(path) as f:
        big = ["state/positions", "state/velocities", "state/radii", "state/masses",
               "state/inertia", "state/angular_velocities", "contacts/pairs", "contacts/shifts",
               "contacts/tangential_spring", "series/P"]
        for name in big:
            ds = f[name]
            assert ds.compression == "gzip" and ds.shuffle, name
            assert ds.chunks is not None and ds.chunks[1:] == ds.shape[1:], name
            assert np.prod(ds.chunks) * ds.dtype.itemsize <= CHUNK_BYTES, name
        assert f["state/positions"].chunks[0] < n  # really split into several chunks
        for name in ["state/box", "state/box_ref", "series/short"]:
            # small arrays are not compressed, but chunked with a checksum like the others
            assert f[name].chunks is not None and f[name].compression is None, name
        for name in big + ["state/box", "state/box_ref", "series/short"]:
            assert f[name].fletcher32, name
    # velocities are all zero: compression must have done something
    assert path.stat().st_size < 0.8 * sum(
        getattr(state, k).nbytes for k in STATE_FIELDS)
    ck = load_checkpoint(path)
    for name in STATE_FIELDS:
        assert same_bits(getattr(ck.state, name), getattr(state, name)), name


def test_chunks_of_a_million_particle_state_stay_sane():
    for shape, itemsize in [((10**6, 2), 8), ((10**6,), 8), ((4 * 10**6, 2), 8), ((50, 2, 2), 8)]:
        chunks = cp._chunk_shape(shape, itemsize)
        assert chunks[1:] == shape[1:] and 1 <= chunks[0] <= shape[0]
        assert np.prod(chunks) * itemsize <= CHUNK_BYTES
        assert np.prod(chunks) * itemsize >= min(CHUNK_BYTES // 2, np.prod(shape) * itemsize)


def test_docs_example_reads_a_checkpoint_with_plain_h5py(tmp_path, monkeypatch, small_state):
    doc = (Path(__file__).parents[1] / "docs" / "checkpoint.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", doc, re.S)
    assert blocks, "docs/checkpoint.md has no python example"
    example = blocks[0]
    assert "granular_cli" not in example  # plain h5py only
    monkeypatch.chdir(tmp_path)
    (tmp_path / "run").mkdir()
    save("run/1-compress.h5", small_state, series={"P": np.ones(4), "sigma": np.zeros((4, 2, 2))})
    namespace: dict = {}
    exec(compile(example, "docs/checkpoint.md", "exec"), namespace)
    assert same_bits(namespace["x"], small_state.positions)


# -- atomic writes --------------------------------------------------------------------------------

class Boom(Exception):
    pass


@pytest.mark.parametrize("where", ["_write_analysis", "fsync_path", "replace", "interrupt"])
def test_crash_during_write_keeps_the_previous_file_and_no_temp_file(tmp_path, monkeypatch,
                                                                      small_state, where):
    path = save(tmp_path / "1-compress.h5", small_state, stage_index=1)
    good = path.read_bytes()
    seen = []

    def fail(*args, **kwargs):
        seen.append(temp_files(tmp_path))
        raise KeyboardInterrupt if where == "interrupt" else Boom(where)

    if where == "replace":
        monkeypatch.setattr(files.os, "replace", fail)
    elif where == "fsync_path":
        monkeypatch.setattr(files, "fsync_path", fail)
    else:
        monkeypatch.setattr(cp, "_write_analysis" if where == "interrupt" else where, fail)
    changed = small_state.copy()
    changed.positions += 0.5
    with pytest.raises(KeyboardInterrupt if where == "interrupt" else Boom):
        save(path, changed, stage_index=2)

    assert len(seen) == 1
    if where == "_write_analysis" or where == "interrupt":
        assert seen[0] == []  # the file is built in memory: nothing on disk yet
    else:  # the temp file existed while writing, next to the target, hidden, with the pid
        assert len(seen[0]) == 1
        assert re.fullmatch(rf"\.1-compress\.h5\.{os.getpid()}\.[0-9a-f]+\.tmp", seen[0][0])
    assert temp_files(tmp_path) == []
    assert path.read_bytes() == good
    ck = load_checkpoint(path)
    assert ck.attrs["stage_index"] == 1 and same_bits(ck.state.positions, small_state.positions)


WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from granular_cli import checkpoint as cp
    from granular_cli.packing import random_packing
    from granular_cli.state import ContactLaw

    path, mode = sys.argv[1], sys.argv[2]
    state = random_packing(50_000, 0.86, seed=3)
    state.contact_pairs = np.stack([np.arange(49_999), np.arange(1, 50_000)], axis=1)
    state.contact_shifts = np.zeros((49_999, 2), np.int64)
    state.tangential_spring = np.full(49_999, 0.5)
    base = state.positions.copy()
    if mode == "pause":  # stop for good inside the second write: the temporary file is written,
        from granular_cli import files  # not yet renamed
        fsync, calls = files.fsync_path, []
        def paused(path, directory=False):
            calls.append(1)
            if len(calls) == 3:  # the second write's file (each write fsyncs file and folder)
                print("paused", flush=True)
                time.sleep(120)
            fsync(path, directory)
        files.fsync_path = paused
    print("ready", flush=True)
    i = 0
    while True:
        state.positions[:] = base + i
        cp.save_checkpoint(path, state, ContactLaw(), stage="compress", stage_index=i,
                           config_hash=f"h{i}", series={"P": np.full(1000, float(i))})
        i += 1
""")


def start_writer(tmp_path: Path, mode: str) -> subprocess.Popen:
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "ck.h5"), mode],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "ready\n"
    return proc


def kill(proc: subprocess.Popen):
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL


def assert_intact(path: Path, base: np.ndarray) -> int:
    """The file loads and its contents belong together (all from the same write)."""
    ck = load_checkpoint(path)
    i = ck.attrs["stage_index"]
    assert ck.attrs["config_hash"] == f"h{i}"
    assert same_bits(ck.state.positions, base + i)
    assert same_bits(ck.series["P"], np.full(1000, float(i)))
    return i


def test_sigkill_mid_write_never_leaves_a_corrupt_file(tmp_path):
    base = random_packing(50_000, 0.86, seed=3).positions
    path = tmp_path / "ck.h5"
    rng = random.Random(20240611)
    for _ in range(4):
        proc = start_writer(tmp_path, "loop")
        time.sleep(rng.uniform(0.0, 0.3))  # a random moment, most likely inside a write
        kill(proc)
        if path.exists():  # not if killed before its first write finished
            assert_intact(path, base)

    # And once for certain in the middle of a write: the previous file survives.
    proc = start_writer(tmp_path, "pause")
    assert proc.stdout.readline() == "paused\n"
    kill(proc)
    assert assert_intact(path, base) == 0
    leftovers = temp_files(tmp_path)
    assert any(re.fullmatch(rf"\.ck\.h5\.{proc.pid}\.[0-9a-f]+\.tmp", name) for name in leftovers)


@pytest.mark.parametrize("field, where", [("positions", "/state/positions"),
                                          ("angular_velocities", "/state/angular_velocities"),
                                          ("box", "/state/box"),
                                          ("tangential_spring", "/contacts/tangential_spring"),
                                          (None, "/series/P")])
def test_non_finite_values_are_refused_and_the_existing_file_untouched(tmp_path, small_state,
                                                                        field, where):
    path = save(tmp_path / "1-compress.h5", small_state)
    good, mtime = path.read_bytes(), path.stat().st_mtime_ns
    bad = small_state.copy()
    series = {"P": np.ones(5)}
    if field is None:
        series["P"][3] = np.inf
    else:
        getattr(bad, field).flat[1] = np.nan
    with pytest.raises(ValueError) as excinfo:
        save(path, bad, series=series)
    assert str(excinfo.value) == f"refusing to write checkpoint {path}: {where} has non-finite values"
    assert path.read_bytes() == good and path.stat().st_mtime_ns == mtime
    assert temp_files(tmp_path) == []


def test_malformed_state_is_refused_before_writing(tmp_path, small_state):
    small_state.radii = small_state.radii[:-1]  # State validates at construction only
    path = tmp_path / "x.h5"
    with pytest.raises(ValueError) as excinfo:
        save(path, small_state)
    assert str(excinfo.value) == (f"refusing to write checkpoint {path}: /state/radii has shape "
                                  f"[19], expected [20]")
    assert list(tmp_path.iterdir()) == []


# -- bad files ------------------------------------------------------------------------------------

def _good(path: Path, state: State):
    save(path, state)


def _edit(change):
    def make(path: Path, state: State):
        save(path, state)
        with h5py.File(path, "a") as f:
            change(f)
    return make


def _truncated(path: Path, state: State):
    save(path, state, analysis={"pad": np.random.default_rng(0).normal(size=4000)})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _damaged_chunk(path: Path, state: State):
    save(path, state, series={"P": np.linspace(0, 1, 4000)})
    with h5py.File(path) as f:
        offset = f["series/P"].id.get_chunk_info(0).byte_offset
    with open(path, "r+b") as fh:  # flip one byte inside the compressed data
        fh.seek(offset + 100)
        byte = fh.read(1)
        fh.seek(offset + 100)
        fh.write(bytes([byte[0] ^ 0xFF]))


def _no_format(path: Path, state: State):
    with h5py.File(path, "w") as f:
        f["state/positions"] = state.positions


def _replace(name, data):
    def change(f):
        del f[name]
        f[name] = data
    return change


def _set_attr(key, value):
    def change(f):
        f.attrs[key] = value
    return change


# (case, how to make the file, message after "PATH: ", also detected by read_attrs)
BAD_FILES = [
    ("missing file", None, "no such file", True),
    ("empty file", lambda p, s: p.write_bytes(b""),
     "not a readable HDF5 file (truncated or corrupt?)", True),
    ("text file", lambda p, s: p.write_text("[compress]\ntarget_P = 1e-3\n"),
     "not a readable HDF5 file (truncated or corrupt?)", True),
    ("truncated HDF5", _truncated, "not a readable HDF5 file (truncated or corrupt?)", True),
    ("damaged chunk", _damaged_chunk, "/series/P fails its checksum: the file is damaged", False),
    ("no format attribute", _no_format, "not a granmod checkpoint (no format attribute)", True),
    ("other format", _edit(_set_attr("format", "lammps-restart")),
     "not a granmod checkpoint (format is 'lammps-restart')", True),
    ("wrong format_version", _edit(_set_attr("format_version", 5)),
     "unsupported format_version 5 (this granmod reads versions 1, 2, 3, 4)", True),
    ("missing config_hash", _edit(lambda f: f.attrs.__delitem__("config_hash")),
     "missing root attribute config_hash", True),
    ("missing positions", _edit(lambda f: f.__delitem__("state/positions")),
     "missing dataset /state/positions", False),
    ("missing springs", _edit(lambda f: f.__delitem__("contacts/tangential_spring")),
     "missing dataset /contacts/tangential_spring", False),
    ("wrong shape of radii", _edit(_replace("state/radii", np.ones(19))),
     "/state/radii has shape [19], expected [20]", False),
    ("wrong dtype of radii", _edit(_replace("state/radii", np.ones(20, np.float32))),
     "/state/radii has dtype float32, expected float64", False),
    ("wrong shape of positions", _edit(_replace("state/positions", np.ones((20, 3)))),
     "/state/positions has shape [20, 3], expected [20, 2]", False),
    ("springs of other length", _edit(_replace("contacts/tangential_spring", np.ones(3))),
     "/contacts/tangential_spring has shape [3], expected [2]", False),
    ("pair index out of range", _edit(_replace("contacts/pairs", np.array([[0, 1], [2, 20]]))),
     "/contacts/pairs has particle indices outside [0, 20)", False),
    ("pair the wrong way round", _edit(_replace("contacts/pairs", np.array([[0, 1], [5, 2]]))),
     "/contacts/pairs has pairs (i, j) with i > j", False),
    ("NaN in a file", _edit(_replace("state/velocities", np.full((20, 2), np.nan))),
     "/state/velocities has non-finite values", False),
    ("negative radius", _edit(_replace("state/radii", -np.ones(20))),
     "state: radii and masses must be > 0", False),
    ("missing law", _edit(lambda f: f.__delitem__("law")), "missing group /law", False),
    ("missing law attribute", _edit(lambda f: f["law"].attrs.__delitem__("mu")),
     "missing attribute mu of /law", False),
]


@pytest.mark.parametrize("make, message, in_attrs", [c[1:] for c in BAD_FILES],
                         ids=[c[0] for c in BAD_FILES])
def test_bad_files_give_one_line_checkpoint_errors(tmp_path, small_state, make, message, in_attrs):
    path = tmp_path / "run" / "1-compress.h5"
    path.parent.mkdir()
    if make is not None:
        make(path, small_state)
    readers = [load_checkpoint, read_attrs] if in_attrs else [load_checkpoint]
    for reader in readers:
        with pytest.raises(CheckpointError) as excinfo:
            reader(path)
        err = excinfo.value
        assert str(err) == f"{path}: {message}"
        # no h5py exception chained into the report
        assert err.__cause__ is None and (err.__context__ is None or err.__suppress_context__)
    if not in_attrs:
        assert read_attrs(path)["format"] == "granmod-checkpoint"


def test_read_attrs_decodes_to_plain_python(tmp_path, small_state):
    path = save(tmp_path / "a.h5", small_state, stage="shear", stage_index=4, config_hash="ab12")
    attrs = read_attrs(path)
    assert {k: type(v) for k, v in attrs.items()} == {
        "format": str, "format_version": int, "stage": str, "stage_index": int,
        "content_sha256": str,
        "config_hash": str, "params_json": str, "experiment_toml": str, "granmod_version": str,
        "created": str, "rng_state": str, "complete": bool, "units": str,
        "sign_convention": str, "strain_definition": str}
    assert (attrs["stage"], attrs["stage_index"], attrs["complete"]) == ("shear", 4, True)
