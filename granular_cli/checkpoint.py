"""HDF5 checkpoints: one file per stage holding the packing, its contact history, the contact law,
per-step series, analysis results and provenance. The layout is described in docs/checkpoint.md.

Writes are atomic (``files.atomic_path``: a temporary file in the same folder, fsynced and renamed
onto the final name), so a crash (exception or kill) never leaves a half-written file under the
final name and never replaces a good checkpoint with a bad one. Non-finite values in the
state, contacts or series are refused before anything is written.

Reading problems (missing file, not HDF5, truncated, not a granmod checkpoint, wrong version,
missing or malformed dataset) raise ``CheckpointError`` with one line naming the file and the
problem, never an h5py traceback.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from . import __version__
from .conventions import STRAIN_DEFINITION, STRESS_SIGN, UNITS
from .errors import CheckpointError, CorruptCheckpointError
from .files import hdf5_written, unreadable
from .state import ContactLaw, State

FORMAT = "granmod-checkpoint"
FORMAT_VERSION = 4
# version 1: no content hash, small arrays without checksums; versions 1 and 2: no cell tilt
# (/state/tilt, /state/tilt_ref), read as a rectangular box (tilt 0); versions 1 to 3: no slot
# order (/state/order), read as the user's order
READABLE_VERSIONS = (1, 2, 3, 4)
CELL_VERSION = 3  # the first version with the tilt
ORDER_VERSION = 4  # the first version with the slot order

# Every numeric dataset is chunked with a Fletcher-32 checksum (a number scalar as a one-element
# array marked SCALAR_ATTR), so a damaged chunk is reported rather than read as wrong numbers;
# arrays with at least this many elements are also compressed.
COMPRESS_MIN_ELEMENTS = 64
SCALAR_ATTR = "granmod_scalar"
# Chunks of at most 512 KiB: large enough for gzip to work well, small enough that reading a
# slice of an N = 1e6 state does not inflate much more than it needs (HDF5's chunk cache is 1 MiB).
CHUNK_BYTES = 512 * 1024
GZIP_LEVEL = 4

# (dataset, State field, shape, kind): "n" is bound by /state/positions, "c" by /contacts/pairs.
# Float arrays must be float64 (checkpoints round-trip bitwise); integer arrays may be any
# integer type and are read as int64; kind "s" is a float64 number of the State stored as a
# one-element array, absent from files before CELL_VERSION (read as 0); kind "o" is the slot
# order, integers absent from files before ORDER_VERSION (read as the user's order).
# Every array is stored in the user's order (State.in_user_order: disk k is the user's disk k,
# contact pairs in user ids, sorted by (i, j, shift)); /state/order holds the engine's slot
# order (State.ids: slot q held user disk order[q]), with which a resumed run takes up the
# same labels, hence the same sums.
ARRAYS = (
    ("/state/positions", "positions", ("n", 2), "f"),
    ("/state/velocities", "velocities", ("n", 2), "f"),
    ("/state/angular_velocities", "angular_velocities", ("n",), "f"),
    ("/state/radii", "radii", ("n",), "f"),
    ("/state/masses", "masses", ("n",), "f"),
    ("/state/inertia", "inertia", ("n",), "f"),
    ("/state/box", "box", (2,), "f"),
    ("/state/box_ref", "box_ref", (2,), "f"),
    ("/contacts/pairs", "contact_pairs", ("c", 2), "i"),
    ("/contacts/shifts", "contact_shifts", ("c", 2), "i"),
    ("/contacts/tangential_spring", "tangential_spring", ("c",), "f"),
    ("/state/tilt", "tilt", (1,), "s"),
    ("/state/tilt_ref", "tilt_ref", (1,), "s"),
    ("/state/order", "ids", ("n",), "o"),
)
assert {attr for _, attr, _, _ in ARRAYS} == {f.name for f in dataclasses.fields(State)}
LAW_ATTRS = ("kn", "kt", "mu", "gamma_n", "gamma_t")
# The law's name and its other parameters (laws.py), absent from older files: "hooke", None.
LAW_NAME_ATTR = "name"
LAW_OPTIONAL_ATTRS = ("max_overlap",)
REQUIRED_ATTRS = ("stage", "stage_index", "config_hash", "complete")


@dataclass
class Checkpoint:
    """A loaded checkpoint. ``attrs`` are the root attributes (str/int/bool), ``params`` the
    stage parameters (from ``params_json``), ``series`` name -> array, ``analysis`` a nested dict,
    ``progress`` the attributes of /progress (empty for a complete stage)."""

    path: Path
    state: State
    law: ContactLaw
    attrs: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)
    analysis: dict = field(default_factory=dict)
    progress: dict = field(default_factory=dict)

    def simulation(self, threads: int = 1, skin: float | None = None):
        """A Simulation of a copy of the state (springs from the contact history); the checkpoint
        itself stays as loaded."""
        from .simulation import Simulation  # numba: only when a simulation is wanted

        return Simulation(self.state.copy(), self.law, skin=skin, threads=threads)


# -- snapshots: whole states stored under /analysis/snapshots/<key> -----------------------------

STATE_FIELDS = tuple(f.name for f in dataclasses.fields(State))


def snapshot_to_dict(state: State) -> dict:
    """The state in the user's order, and its slot order as ``order`` (as /state/order)."""
    user = state.in_user_order()
    out = {name: getattr(user, name) for name in STATE_FIELDS if name != "ids"}
    out["order"] = state.ids.copy()
    return out


def snapshot_from_dict(d: dict) -> State:
    # snapshots written before CELL_VERSION have no tilt: a rectangular box; before
    # ORDER_VERSION no order: the user's
    user = State(**{name: np.asarray(d[name] if name in d or name not in ("tilt", "tilt_ref")
                                     else 0.0) for name in STATE_FIELDS if name != "ids"})
    return _in_slot_order(user, d.get("order"))


def _in_slot_order(user: State, order) -> State:
    """A state read in the user's order, put in its stored slot order (None: as it is)."""
    if order is None:
        return user
    checked = State(**{**user.__dict__, "ids": order})  # ValueError unless a permutation
    return user if checked.user_ordered else user.permuted(checked.ids)


def with_snapshots(analysis: dict, snapshots: dict[str, State]) -> dict:
    """The analysis dict with the snapshots added under ``snapshots`` (as stored)."""
    if not snapshots:
        return analysis
    out = dict(analysis)
    out["snapshots"] = {key: snapshot_to_dict(s) for key, s in snapshots.items()}
    return out


# -- shared validation --------------------------------------------------------------------------

def _shape_text(shape) -> str:
    return "[" + ", ".join(str(d) for d in shape) + "]"


def _array_problem(name: str, shape: tuple, dtype: np.dtype, spec: tuple, kind: str,
                   dims: dict) -> str | None:
    """Why an array does not fit its spec (binding "n"/"c" in ``dims`` on first sight), or None."""
    if kind in "fs" and dtype != np.float64:
        return f"{name} has dtype {dtype}, expected float64"
    if kind in "io" and dtype.kind not in "iu":
        return f"{name} has dtype {dtype}, expected int64"
    expected = []
    for axis, want in enumerate(spec):
        if isinstance(want, str) and want not in dims and len(shape) == len(spec):
            dims[want] = shape[axis]
        expected.append(dims.get(want, want))
    if tuple(shape) != tuple(expected):
        return f"{name} has shape {_shape_text(shape)}, expected {_shape_text(expected)}"
    return None


def _nonfinite(arr: np.ndarray) -> bool:
    return arr.dtype.kind in "fc" and not bool(np.all(np.isfinite(arr)))


def _pairs_problem(pairs: np.ndarray, n: int) -> str | None:
    if len(pairs) and (pairs.min() < 0 or pairs.max() >= n):
        return f"/contacts/pairs has particle indices outside [0, {n})"
    # the engine's half list has i <= j; a pair stored the other way round would silently lose
    # its spring when the simulation resumes
    if np.any(pairs[:, 0] > pairs[:, 1]):
        return "/contacts/pairs has pairs (i, j) with i > j"
    return None


# -- writing ------------------------------------------------------------------------------------

def _plain(value):
    """An attribute value as the plain Python value it reads back as."""
    return value.item() if isinstance(value, np.generic) else value


def _chunk_shape(shape: tuple, itemsize: int) -> tuple:
    """Chunks along the first axis of at most CHUNK_BYTES (whole rows)."""
    row = itemsize * int(np.prod(shape[1:], dtype=np.int64))
    rows = max(1, min(shape[0], CHUNK_BYTES // max(row, 1)))
    return (rows,) + tuple(shape[1:])


def _write_array(group: h5py.Group, name: str, data: np.ndarray) -> h5py.Dataset:
    data = np.asarray(data)
    if data.dtype.kind not in "biufc" or data.size == 0:  # strings (variable length) and
        return group.create_dataset(name, data=data)     # empty arrays take no filters
    scalar = data.ndim == 0
    if scalar:
        data = data.reshape(1)
    compress = data.size >= COMPRESS_MIN_ELEMENTS
    ds = group.create_dataset(
        name, data=data, chunks=_chunk_shape(data.shape, data.dtype.itemsize),
        compression="gzip" if compress else None, compression_opts=GZIP_LEVEL if compress else None,
        shuffle=compress, fletcher32=True)
    if scalar:
        ds.attrs[SCALAR_ATTR] = np.bool_(True)
    return ds


def content_digest(arrays: dict[str, np.ndarray], law: dict, identity: dict) -> str:
    """SHA-256 of the state and contact arrays (name, dtype, shape, bytes), the law and the
    identity attributes: stored as ``content_sha256`` and checked on every load."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(json.dumps({"law": law, **identity}, sort_keys=True).encode())
    return h.hexdigest()


IDENTITY_ATTRS = ("stage", "stage_index", "config_hash", "params_json", "complete")


def _check_key(key, where: str) -> str:
    if not isinstance(key, str) or not key or "/" in key or key in (".", ".."):
        raise ValueError(f"{where}: key {key!r} must be a non-empty string without '/'")
    return key


def _analysis_value(value, where: str):
    """The array to store for one analysis leaf (str -> string dataset, None -> empty dataset)."""
    if isinstance(value, str) or value is None:
        return value
    if isinstance(value, (bool, int, float, np.number, np.bool_)):
        return np.asarray(value)
    arr = np.asarray(value) if isinstance(value, (list, tuple, np.ndarray)) else None
    if arr is not None and arr.dtype.kind in "biufc":
        return arr
    if arr is not None and arr.dtype.kind == "U":
        return np.array(arr.tolist(), dtype=h5py.string_dtype())
    raise TypeError(f"{where}: cannot store a value of type {type(value).__name__}")


def _prepare_analysis(tree: dict, where: str = "/analysis") -> dict:
    """Validate the nested dict and turn its leaves into storable values, before any writing."""
    if not isinstance(tree, dict):
        raise TypeError(f"{where}: expected a dict, got {type(tree).__name__}")
    out = {}
    for key, value in tree.items():
        sub = f"{where}/{_check_key(key, where)}"
        group = isinstance(value, dict)
        out[key] = _prepare_analysis(value, sub) if group else _analysis_value(value, sub)
    return out


def _write_analysis(group: h5py.Group, tree: dict):
    for key, value in tree.items():
        if isinstance(value, dict):
            _write_analysis(group.create_group(key, track_order=True), value)
        elif isinstance(value, str):
            group.create_dataset(key, data=value, dtype=h5py.string_dtype())
        elif value is None:
            group.create_dataset(key, data=h5py.Empty("f8"))
        else:
            _write_array(group, key, value)


def _attr_value(value, where: str):
    if isinstance(value, (str, bool, int, float, np.bool_, np.integer, np.floating)):
        return np.bool_(value) if isinstance(value, bool) else value
    raise TypeError(f"{where}: cannot store a value of type {type(value).__name__} as an attribute")


def save_checkpoint(path, state: State, law: ContactLaw, *, stage: str, stage_index: int,
                    config_hash: str, experiment_toml: str = "", params: dict | None = None,
                    series: dict[str, np.ndarray] | None = None, analysis: dict | None = None,
                    rng_state: str = "", complete: bool = True,
                    progress: dict | None = None) -> Path:
    """Write a checkpoint atomically; returns the path.

    ``state`` should carry the contact history (``Simulation.sync_history()``). ``series`` holds
    per-step arrays ``[k]`` (or ``[k, 2, 2]`` stress tensors); ``analysis`` a nested dict (dict ->
    group, array or number -> dataset, str -> string dataset, None -> empty dataset);
    ``progress`` the attributes of an in-progress checkpoint (e.g. ``{"step": 120}``, with
    ``complete=False``). ``params`` must be JSON-serialisable (pydantic: ``model_dump(mode="json")``).

    Raises ValueError (and touches no file) on non-finite values in the state, contacts or series,
    or on arrays of the wrong shape; TypeError on values that cannot be stored.
    """
    path = Path(path)
    refuse = f"refusing to write checkpoint {path}"

    arrays, dims = {}, {}
    for name, attr, spec, kind in ARRAYS:
        arr = np.asarray(getattr(state, attr))
        if kind == "s":
            arr = np.asarray(arr, dtype=np.float64).reshape(1)
        problem = _array_problem(name, arr.shape, arr.dtype, spec, kind, dims)
        if problem is None and _nonfinite(arr):
            problem = f"{name} has non-finite values"
        if problem:
            raise ValueError(f"{refuse}: {problem}")
        arrays[name] = arr.astype(np.int64, copy=False) if kind in "io" else arr
    ids = arrays["/state/order"]
    if len(ids) and (ids.min() < 0 or ids.max() >= len(ids)
                     or np.any(np.bincount(ids, minlength=len(ids)) != 1)):
        raise ValueError(f"{refuse}: /state/order is not a permutation of the disks")
    user = state.in_user_order()  # the arrays as checked, in the user's order
    for name, attr, _, kind in ARRAYS:
        if kind not in "so":
            arr = np.asarray(getattr(user, attr))
            arrays[name] = arr.astype(np.int64, copy=False) if kind in "io" else arr
    problem = _pairs_problem(arrays["/contacts/pairs"], dims["n"])
    if problem:
        raise ValueError(f"{refuse}: {problem}")

    series_arrays = {}
    for name, values in (series or {}).items():
        _check_key(name, "/series")
        arr = np.asarray(values)
        if arr.dtype.kind not in "biufc" or arr.ndim < 1:
            raise ValueError(f"{refuse}: /series/{name} must be a numeric array of at least 1 "
                             f"dimension, got dtype {arr.dtype} and shape {_shape_text(arr.shape)}")
        if _nonfinite(arr):
            raise ValueError(f"{refuse}: /series/{name} has non-finite values")
        series_arrays[name] = arr

    tree = _prepare_analysis(analysis or {})
    progress_attrs = {_check_key(k, "/progress"): _attr_value(v, f"/progress/{k}")
                      for k, v in (progress or {}).items()}
    try:
        params_json = json.dumps(params or {}, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{refuse}: params are not JSON-serialisable: {exc}") from None
    root_attrs = {
        "format": FORMAT,
        "format_version": np.int64(FORMAT_VERSION),
        "stage": str(stage),
        "stage_index": np.int64(stage_index),
        "config_hash": str(config_hash),
        "params_json": params_json,
        "experiment_toml": str(experiment_toml),
        "granmod_version": __version__,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "rng_state": str(rng_state),
        "complete": np.bool_(complete),
        "units": UNITS,
        "sign_convention": STRESS_SIGN,
        "strain_definition": STRAIN_DEFINITION,
    }
    law_attrs = {name: float(getattr(law, name)) for name in LAW_ATTRS}
    law_attrs[LAW_NAME_ATTR] = str(getattr(law, LAW_NAME_ATTR, "hooke"))
    for name in LAW_OPTIONAL_ATTRS:
        if getattr(law, name, None) is not None:
            law_attrs[name] = float(getattr(law, name))
    root_attrs["content_sha256"] = content_digest(
        arrays, law_attrs, {k: _plain(root_attrs[k]) for k in IDENTITY_ATTRS})

    with hdf5_written(path, "checkpoint") as f:
        f.attrs.update(root_attrs)
        for name, arr in arrays.items():
            group_name, leaf = name.rsplit("/", 1)
            _write_array(f.require_group(group_name), leaf, arr)
        f.create_group("law").attrs.update(law_attrs)
        g = f.create_group("series", track_order=True)
        for name, arr in series_arrays.items():
            _write_array(g, name, arr)
        _write_analysis(f.create_group("analysis", track_order=True), tree)
        f.create_group("progress").attrs.update(progress_attrs)
    return path


# -- reading ------------------------------------------------------------------------------------

def _decode(value):
    """An HDF5 attribute value as a plain Python value."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        return [_decode(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _open(path: Path) -> h5py.File:
    problem = unreadable(path, "checkpoint file")
    if problem:
        raise CheckpointError(f"{path}: {problem}")
    try:
        return h5py.File(path, "r")
    except OSError:
        raise CheckpointError(f"{path}: not a readable HDF5 file (truncated or corrupt?)") from None


def _root_attrs(f: h5py.File, path: Path) -> dict:
    attrs = {key: _decode(f.attrs[key]) for key in f.attrs}
    if "format" not in attrs:
        raise CheckpointError(f"{path}: not a granmod checkpoint (no format attribute)")
    if attrs["format"] != FORMAT:
        raise CheckpointError(f"{path}: not a granmod checkpoint (format is {attrs['format']!r})")
    version = attrs.get("format_version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        raise CheckpointError(f"{path}: unsupported format_version {version!r} "
                              f"(this granmod reads versions "
                              f"{', '.join(str(v) for v in READABLE_VERSIONS)})")
    for key in REQUIRED_ATTRS:
        if key not in attrs:
            raise CheckpointError(f"{path}: missing root attribute {key}")
    return attrs


def _dataset(f: h5py.File, name: str, path: Path) -> h5py.Dataset:
    obj = f.get(name)
    if obj is None:
        raise CheckpointError(f"{path}: missing dataset {name}")
    if not isinstance(obj, h5py.Dataset):
        raise CheckpointError(f"{path}: {name} is not a dataset")
    return obj


def _read_analysis(group: h5py.Group) -> dict:
    out: dict[str, Any] = {}
    for key, obj in group.items():
        if isinstance(obj, h5py.Group):
            out[key] = _read_analysis(obj)
        elif obj.shape is None:  # HDF5 null dataspace
            out[key] = None
        elif h5py.check_string_dtype(obj.dtype) is not None:
            value = obj.asstr()[()]
            out[key] = value if isinstance(value, str) else [str(v) for v in value.tolist()]
        else:
            value = _read_data(obj)
            if obj.attrs.get(SCALAR_ATTR, False):
                value = value[0]
            out[key] = value.item() if isinstance(value, np.generic) else value
    return out


class _Damaged(Exception):
    """A dataset whose stored data fails its checksum (or cannot be decoded)."""


def _read_data(ds: h5py.Dataset):
    try:
        return ds[()]
    except (OSError, RuntimeError):
        raise _Damaged(ds.name) from None


def _read(f: h5py.File, path: Path) -> Checkpoint:
    attrs = _root_attrs(f, path)
    cell = attrs.get("format_version", 1) >= CELL_VERSION
    ordered = attrs.get("format_version", 1) >= ORDER_VERSION
    arrays, dims = {}, {}
    for name, attr, spec, kind in ARRAYS:
        if (kind == "s" and not cell) or (kind == "o" and not ordered):
            arrays[attr] = np.zeros(1) if kind == "s" else None
            continue
        ds = _dataset(f, name, path)
        problem = _array_problem(name, ds.shape, ds.dtype, spec, kind, dims)
        if problem:
            raise CheckpointError(f"{path}: {problem}")
        arr = _read_data(ds)
        if _nonfinite(arr):
            raise CheckpointError(f"{path}: {name} has non-finite values")
        arrays[attr] = arr.astype(np.int64, copy=False) if kind in "io" else arr
    problem = _pairs_problem(arrays["contact_pairs"], dims["n"])
    if problem:
        raise CheckpointError(f"{path}: {problem}")
    try:
        user = State(**{attr: arrays[attr][0] if kind == "s" else arrays[attr]
                        for _, attr, _, kind in ARRAYS if kind != "o"})
        state = _in_slot_order(user, arrays["ids"])
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None  # "state: ..." from State

    law_group = f.get("/law")
    if not isinstance(law_group, h5py.Group):
        raise CheckpointError(f"{path}: missing group /law")
    values = {}
    for name in LAW_ATTRS:
        if name not in law_group.attrs:
            raise CheckpointError(f"{path}: missing attribute {name} of /law")
        values[name] = _decode(law_group.attrs[name])
    extra = {}  # the name and a law's own parameters, where the file has them
    if LAW_NAME_ATTR in law_group.attrs:
        extra[LAW_NAME_ATTR] = str(_decode(law_group.attrs[LAW_NAME_ATTR]))
    for name in LAW_OPTIONAL_ATTRS:
        if name in law_group.attrs:
            extra[name] = _decode(law_group.attrs[name])
    try:
        law = ContactLaw(**{k: float(v) for k, v in values.items()},
                         **{k: (v if k == LAW_NAME_ATTR else float(v)) for k, v in extra.items()})
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: invalid /law: {exc}") from None

    stored = attrs.get("content_sha256")
    if stored is not None:
        arrays_by_name = {name: arrays[attr] for name, attr, _, kind in ARRAYS
                          if (kind != "s" or cell) and (kind != "o" or ordered)}
        law_values = {name: float(values[name]) for name in LAW_ATTRS}
        law_values.update({k: (v if k == LAW_NAME_ATTR else float(v)) for k, v in extra.items()})
        digest = content_digest(arrays_by_name, law_values,
                                {k: attrs.get(k) for k in IDENTITY_ATTRS})
        if digest != stored:
            raise CorruptCheckpointError(
                f"{path}: the state, contacts, law or identity differ from what was written "
                f"(content hash mismatch): the file is damaged")
    elif attrs.get("format_version", 1) >= 2:
        raise CorruptCheckpointError(f"{path}: missing root attribute content_sha256")

    try:
        params = json.loads(attrs.get("params_json") or "{}")
    except (TypeError, ValueError):
        raise CheckpointError(f"{path}: root attribute params_json is not valid JSON") from None

    series = {}
    group = f.get("/series")
    if isinstance(group, h5py.Group):
        series = {name: _read_data(ds) for name, ds in group.items() if isinstance(ds, h5py.Dataset)}
    group = f.get("/analysis")
    analysis = _read_analysis(group) if isinstance(group, h5py.Group) else {}
    group = f.get("/progress")
    progress = {}
    if isinstance(group, h5py.Group):
        progress = {key: _decode(group.attrs[key]) for key in group.attrs}
    return Checkpoint(path, state, law, attrs, params, series, analysis, progress)


def load_checkpoint(path) -> Checkpoint:
    """Read a checkpoint written by ``save_checkpoint``; CheckpointError if it is not one."""
    path = Path(path)
    f = _open(path)
    try:
        with f:
            return _read(f, path)
    except _Damaged as exc:
        raise CorruptCheckpointError(f"{path}: {exc} fails its checksum: the file is damaged") from None
    except (OSError, RuntimeError):  # a damaged object header found on reading
        raise CorruptCheckpointError(f"{path}: not a readable HDF5 file (truncated or damaged)") from None


def read_attrs(path) -> dict:
    """Only the root attributes (cheap: for hash and completeness checks)."""
    path = Path(path)
    f = _open(path)
    try:
        with f:
            return _root_attrs(f, path)
    except (OSError, RuntimeError):
        raise CheckpointError(f"{path}: not a readable HDF5 file (truncated or corrupt?)") from None


def checkpoint_summary(path) -> dict:
    """The numbers `granmod inspect` shows, as a flat dict: provenance and the observables of
    the stored state."""
    ck = load_checkpoint(path)
    sim = ck.simulation()
    obs = sim.observables()
    a = ck.attrs
    out = {
        "file": str(path), "stage": a.get("stage"), "stage_index": a.get("stage_index"),
        "complete": a.get("complete"), "N": ck.state.n, "phi": obs["phi"], "z": obs["z"],
        "z_nonrattler": obs["z_nonrattler"], "P": obs["P"], "tau": obs["tau"],
        "eps_v": obs["eps_v"], "gamma": obs["gamma"], "gamma_xy": obs["gamma_xy"],
        "tilt": ck.state.tilt, "max_force": obs["max_force"],
        "kn": ck.law.kn, "kt": ck.law.kt, "mu": ck.law.mu,
        "series": sorted(ck.series), "analysis": sorted(ck.analysis),
        "granmod_version": a.get("granmod_version"), "created": a.get("created"),
        "config_hash": a.get("config_hash"),
    }
    jam = ck.analysis.get("jamming")
    if isinstance(jam, dict) and jam.get("rigid"):
        # the soft model's z counts overlapping pairs; the rigid reference's disks only touch
        out["z_rigid"], out["z_nonrattler_rigid"] = jam["z"], jam["z_nonrattler"]
    return out
