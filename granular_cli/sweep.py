"""Parameter sweeps: many ordinary experiments from one base file, run as Dask tasks, collected.

A sweep file names a base experiment, the seeds, and the parameter points (a ``[grid]`` of dotted
experiment keys to lists of values, and/or explicit ``[[members]]``); docs/sweeps.md has the
format. Each member (point x seed) is the base with its overrides, ``system.seed`` and
``run.output`` set, written as ``<output>/<member>/experiment.toml``: an experiment like any
other, which ``granmod run`` can rerun alone. What ``granmod sweep`` does::

    members = expand(sweep file)        validated up front; invalid ones reported and skipped
    write <output>/<member>/experiment.toml for every valid member
    client  = LocalCluster (one single-threaded worker process per core) or --scheduler
    for each member: submit run_member(toml)   (distinct keys, retries=2)
        run_member = run_experiment: hash skip of up-to-date stages, resume of in-progress ones;
                     an exception becomes {"status": "failed", "error": ...}, never a crash
    poll the futures: done / running / failed to the reporter
    collect(sweep) -> <output>/collected.h5 and collected.csv (mean, sem over seeds)

A worker that dies mid-task (killed, out of memory, node lost) is replaced by its nanny and the
scheduler reschedules its task on a live worker (up to ``distributed.scheduler.allowed-failures``
deaths); the rerun resumes from the member's checkpoints, which are written atomically.
``retries=2`` reruns a task that raised before the member's own error handling (for example a
worker that cannot import granmod).
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import math
import os
import re
import secrets
import socket
import time
import tomllib
import traceback
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from . import __version__
from .config import Experiment, error_message, parse_experiment, read_input_file
from .errors import CheckpointError, ConfigError, InputError

COLLECTED_FORMAT = "granmod-sweep-collected"
COLLECTED_VERSION = 1
# Keys the sweep sets itself in every member.
RESERVED_KEYS = {"system.seed": "set by 'seeds'", "run.output": "set by the sweep's 'output'"}
ERROR_FILE = "error.txt"  # traceback of a failed member, next to its experiment.toml


# -- the sweep file -----------------------------------------------------------------------------

class SweepFile(BaseModel):
    """The TOML of a sweep file (after nested tables are flattened into dotted keys)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    base: str = Field(description="base experiment TOML, relative to the sweep file")
    seeds: list[int] | None = Field(None, description="number of seeds (0..n-1) or a list of seeds; "
                                                       "default: the base's system.seed")
    grid: dict[str, list[Any]] = Field(default_factory=dict,
                                       description="dotted experiment key -> list of values")
    members: list[dict[str, Any]] = Field(default_factory=list,
                                          description="explicit points: dotted key -> value")
    output: str = Field("runs/sweep", description="sweep folder (relative to the working directory)")

    @field_validator("seeds", mode="before")
    @classmethod
    def _seeds(cls, value):
        if value is None:
            return None
        if isinstance(value, int) and not isinstance(value, bool):
            if value < 1:
                raise ValueError(f"the number of seeds must be at least 1, got {value}")
            return list(range(value))
        if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool)
                                                     for s in value):
            if min(value) < 0:
                raise ValueError("seeds must be >= 0")
            if len(set(value)) != len(value):
                raise ValueError("seeds must be distinct")
            return value
        raise ValueError("expected a number of seeds (>= 1) or a non-empty list of distinct "
                         "integer seeds (>= 0)")

    @field_validator("grid")
    @classmethod
    def _grid(cls, grid):
        for key, values in grid.items():
            _check_override_key(key)
            if not values:
                raise ValueError(f"{_quote(key)}: empty list of values")
        return grid

    @field_validator("members")
    @classmethod
    def _members(cls, members):
        for k, member in enumerate(members):
            for key in member:
                try:
                    _check_override_key(key)
                except ValueError as exc:
                    raise ValueError(f"members[{k}]: {exc}") from None
        return members


def _check_override_key(key: str):
    if not key or any(not part for part in key.split(".")):
        raise ValueError(f"{_quote(key)}: not a dotted key (like \"contact.mu\")")
    if key in RESERVED_KEYS:
        raise ValueError(f"{_quote(key)}: {RESERVED_KEYS[key]}, not by an override")


def _quote(key) -> str:
    return json.dumps(key) if isinstance(key, str) and not re.fullmatch(r"[A-Za-z0-9_-]+", key) else str(key)


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"contact": {"mu": x}}`` -> ``{"contact.mu": x}``: TOML's unquoted dotted keys and quoted
    ones mean the same override (a table sets its keys one by one)."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _sweep_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + _quote(part)
    return out or "(top level)"


def _sweep_errors(path: str, exc: ValidationError) -> list[str]:
    lines = []
    for err in exc.errors():
        msg = error_message(err, "unknown key (a sweep file has base, seeds, grid, members, output)")
        # (a grid or members key error from a field validator names its key in the message)
        lines.append(f"{path}: {_sweep_loc(err['loc'])}: {msg}")
    return lines


# -- members ------------------------------------------------------------------------------------

@dataclass
class Member:
    """One experiment of the sweep: a parameter point and a seed."""

    name: str                      # folder name, e.g. "mu=1.0__seed=2"
    point: str                     # parameter point, e.g. "mu=1.0" ("base" without overrides)
    seed: int
    overrides: dict[str, Any]      # dotted key -> value (without the seed)
    folder: Path
    text: str = ""                 # the member's experiment.toml
    experiment: Experiment | None = None
    errors: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.experiment is not None

    @property
    def toml_path(self) -> Path:
        return self.folder / "experiment.toml"


@dataclass
class Sweep:
    """A validated sweep file: its members (valid or not) grouped by parameter point."""

    path: Path
    text: str
    model: SweepFile
    base_path: Path
    output: Path                   # absolute
    members: list[Member]
    points: dict[str, dict[str, Any]]  # point name -> overrides, in file order

    @property
    def valid(self) -> list[Member]:
        return [m for m in self.members if m.ok]

    @property
    def invalid(self) -> list[Member]:
        return [m for m in self.members if not m.ok]


class _PathError(Exception):
    pass


def _step(node, part: str, where: str):
    """The child ``part`` of ``node`` (a table or a list: index, or a stage type)."""
    if isinstance(node, dict):
        return part
    if isinstance(node, list):
        if part.lstrip("-").isdigit():
            k = int(part)
            if not 0 <= k < len(node):
                raise _PathError(f"{where} has {len(node)} items, no [{k}]")
            return k
        hits = [k for k, item in enumerate(node) if isinstance(item, dict) and item.get("type") == part]
        if len(hits) == 1:
            return hits[0]
        if not hits:
            raise _PathError(f"{where} has no item of type {part!r} (use an index or a stage type)")
        raise _PathError(f"{where} has {len(hits)} items of type {part!r}; use the index")
    raise _PathError(f"{where} is a value, not a table")


def set_key(data: dict, key: str, value) -> None:
    """Set the dotted ``key`` in the experiment dict ``data``. List items are addressed by index
    (``stages.1.eps_v``) or, when unique, by stage type (``stages.compress.eps_v``); missing
    tables are created (the experiment validator then judges the keys)."""
    parts = key.split(".")
    node, where = data, ""
    for part in parts[:-1]:
        child = _step(node, part, where or "the base")
        if isinstance(node, dict) and child not in node:
            node[child] = {}
        where = f"{where}.{part}" if where else part
        node = node[child]
    child = _step(node, parts[-1], where or "the base")
    node[child] = copy.deepcopy(value)


def _labels(keys: list[str]) -> dict[str, str]:
    """Shortest dotted suffix of each key that tells it apart from the others (``contact.mu`` ->
    ``mu``; ``stages.1.eps_v`` and ``stages.2.eps_v`` -> ``1.eps_v``, ``2.eps_v``)."""
    out = {}
    for key in keys:
        parts = key.split(".")
        for n in range(1, len(parts) + 1):
            label = ".".join(parts[-n:])
            if all(other == key or not (other == label or other.endswith("." + label)) for other in keys):
                break
        out[key] = label
    return out


def format_value(value) -> str:
    """A parameter value as it appears in folder names."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        text = ",".join(format_value(v) for v in value)
    elif isinstance(value, dict):
        text = ",".join(f"{k}-{format_value(v)}" for k, v in value.items())
    else:
        text = str(value)
    # no "__" (it separates parameters) and nothing a file system or HDF5 path would mind
    text = re.sub(r"[^A-Za-z0-9._+,-]+", "~", text)
    return re.sub(r"_{2,}", "_", text) or "~"


def _point_name(overrides: dict, labels: dict) -> str:
    return "__".join(f"{labels[k]}={format_value(v)}" for k, v in overrides.items()) or "base"


def parse_sweep(text: str, path: str | Path = "<string>", cwd: str | Path | None = None) -> Sweep:
    """Validate a sweep file and expand it into members (each validated as an experiment).

    Sweep-file problems raise ConfigError, one line per problem ("file: key.path: problem");
    a member that is not a valid experiment gets ``errors`` and no ``experiment``."""
    path = Path(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{path}: invalid TOML: {exc}"]) from None
    if isinstance(raw.get("grid"), dict):
        # grid leaves are lists, so any table in [grid] is nesting from unquoted dotted keys
        raw["grid"] = _flatten(raw["grid"])
    if isinstance(raw.get("members"), list):
        raw["members"] = [_flatten(m) if isinstance(m, dict) else m for m in raw["members"]]
    try:
        model = SweepFile.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(_sweep_errors(str(path), exc)) from None

    base_path = Path(model.base) if Path(model.base).is_absolute() else path.parent / model.base
    try:
        base_text = base_path.read_text()
    except FileNotFoundError:
        raise ConfigError([f"{path}: base: {base_path}: no such file"]) from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ConfigError([f"{path}: base: {base_path}: cannot read: {exc.__class__.__name__}"]) from None
    try:
        base = tomllib.loads(base_text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{base_path}: invalid TOML: {exc}"]) from None

    output = Path(os.path.abspath(Path(cwd or os.getcwd()) / model.output))
    seeds = model.seeds
    if seeds is None:
        seed = base.get("system", {}).get("seed", 0) if isinstance(base.get("system"), dict) else 0
        seeds = [seed]

    # parameter points: the grid's product, then the explicit members
    sources: list[tuple[str, dict]] = []
    keys = list(model.grid)
    if keys:
        for combo in itertools.product(*(model.grid[k] for k in keys)):
            sources.append(("grid", dict(zip(keys, combo))))
    for k, member in enumerate(model.members):
        sources.append((f"members[{k}]", dict(member)))
    if not sources:
        sources.append(("(no grid or members)", {}))
    all_keys = list(dict.fromkeys(k for _, o in sources for k in o))
    labels = _labels(all_keys)

    problems: list[str] = []
    points: dict[str, dict] = {}
    origin: dict[str, str] = {}
    for where, overrides in sources:
        name = _point_name(overrides, labels)
        if name in points:
            problems.append(f"{path}: {where}: same parameter point {name!r} as {origin[name]}")
            continue
        points[name], origin[name] = overrides, where
        probe = copy.deepcopy(base)
        for key, value in overrides.items():
            try:
                set_key(probe, key, value)
            except _PathError as exc:
                line = f"{path}: {'grid' if where == 'grid' else where}.{_quote(key)}: {exc}"
                if line not in problems:
                    problems.append(line)
    if problems:
        raise ConfigError(problems)

    members = []
    for point, overrides in points.items():
        for seed in seeds:
            name = f"{point}__seed={seed}" if overrides else f"seed={seed}"
            member = Member(name, point, seed, overrides, output / name)
            data = copy.deepcopy(base)
            for key, value in overrides.items():
                set_key(data, key, value)
            data.setdefault("system", {})
            data.setdefault("run", {})
            if isinstance(data["system"], dict):
                data["system"]["seed"] = seed
            if isinstance(data["run"], dict):
                data["run"]["output"] = str(member.folder)
            member.text = _member_header(member, path, base_path) + to_toml(data)
            try:
                member.experiment = parse_experiment(member.text, f"{path} member {name}")
            except ConfigError as exc:
                member.errors = exc.lines
            members.append(member)
    return Sweep(path, text, model, base_path, output, members, points)


def load_sweep(path: str | Path) -> Sweep:
    return parse_sweep(read_input_file(path), Path(path))


def _member_header(member: Member, sweep_path: Path, base_path: Path) -> str:
    lines = [f"# Member {member.name} of the sweep {os.path.abspath(sweep_path)}",
             f"# (base {os.path.abspath(base_path)}), written by granmod sweep.",
             "# Rerun alone: granmod run <this file>; overrides of the base:"]
    lines += [f"#   {k} = {_toml_value(v)}" for k, v in member.overrides.items()]
    lines.append(f"#   system.seed = {member.seed}")
    return "\n".join(lines) + "\n\n"


# -- a small TOML writer (tomllib only reads) ---------------------------------------------------

def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON's escapes are valid TOML escapes
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write a {type(value).__name__} to TOML")


def _is_table_array(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def to_toml(data: dict) -> str:
    """TOML text of an experiment dict: top-level tables as ``[name]``, lists of tables as
    ``[[name]]``, anything deeper inline."""
    out = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items()
           if not isinstance(v, dict) and not _is_table_array(v)]
    for key, value in data.items():
        if isinstance(value, dict):
            out += ["", f"[{_toml_key(key)}]"] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()]
    for key, value in data.items():
        if _is_table_array(value):
            for item in value:
                out += ["", f"[[{_toml_key(key)}]]"] + [f"{_toml_key(k)} = {_toml_value(v)}"
                                                       for k, v in item.items()]
    return "\n".join(out).lstrip("\n") + "\n"


def _write_text(path: Path, text: str):
    """Write ``text`` atomically, leaving an identical file untouched."""
    if path.exists() and path.read_text() == text:
        return
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    tmp.write_text(text)
    os.replace(tmp, path)


def write_members(sweep: Sweep) -> list[Path]:
    """Create the folder and experiment.toml of every valid member."""
    paths = []
    for member in sweep.valid:
        member.folder.mkdir(parents=True, exist_ok=True)
        _write_text(member.toml_path, member.text)
        paths.append(member.toml_path)
    return paths


# -- one member, on a worker --------------------------------------------------------------------

def run_member(toml_path: str) -> dict:
    """Run one member's experiment (a Dask task). Returns a small dict; a failure of the member
    is returned as ``status = "failed"`` with its error, and its traceback is left in
    ``<member>/error.txt``."""
    from .config import load_experiment
    from .pipeline import Reporter, run_experiment

    class Counts(Reporter):  # quiet, but counts what the pipeline did
        def __init__(self):
            self.ran = self.skipped = self.resumed = 0

        def stage_skip(self, index, name, path):
            self.skipped += 1

        def stage_resume(self, index, name, step):
            self.resumed += 1

        def stage_done(self, index, name, path, seconds):
            self.ran += 1

    folder = Path(toml_path).parent
    counts = Counts()
    out = {"member": folder.name, "status": "ok", "error": "", "seconds": 0.0,
           "worker": f"{socket.gethostname()}:{os.getpid()}", "numba_threads": _numba_threads()}
    t0 = time.perf_counter()
    try:
        run_experiment(load_experiment(toml_path), counts, output=folder)
        (folder / ERROR_FILE).unlink(missing_ok=True)
    except Exception as exc:
        out["status"] = "failed"
        out["error"] = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
        try:
            (folder / ERROR_FILE).write_text(traceback.format_exc())
        except OSError:
            pass
    out.update(seconds=time.perf_counter() - t0, stages_run=counts.ran,
               stages_skipped=counts.skipped, stages_resumed=counts.resumed)
    return out


def _numba_threads() -> int | None:
    try:
        import numba

        return int(numba.config.NUMBA_NUM_THREADS)
    except Exception:  # numba is a dependency; this only guards the report
        return None


# -- running the sweep --------------------------------------------------------------------------

class SweepReporter:
    """Receives the sweep's progress; the CLI picks a rich, a plain-line or a quiet one."""

    def invalid(self, member: Member): ...
    def start(self, total: int, where: str, dashboard: str | None): ...
    def update(self, done: int, running: int, failed: int): ...
    def member_done(self, result: dict): ...
    def message(self, text: str): ...
    def close(self): ...


@dataclass
class Collected:
    h5: Path
    csv: Path
    points: int
    members: int          # members with at least one stage collected
    notes: list[str]


@dataclass
class SweepOutcome:
    results: list[dict]   # one per member submitted, in completion order
    invalid: list[Member]
    collected: Collected | None = None

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.results if r["status"] != "ok"]


def _dask():
    try:
        import dask  # noqa: F401
        import distributed
    except ImportError:
        raise InputError("granmod sweep needs dask.distributed: pip install 'granmod[dask]'") from None
    return distributed


@contextmanager
def local_cluster(workers: int | None = None, **kwargs):
    """A LocalCluster of one single-threaded worker process per core (or ``workers``), with
    NUMBA_NUM_THREADS=1 in the workers so that W members use W cores, not W x cores.

    The variable is set in this process's environment for the cluster's lifetime (and restored
    afterwards): a spawned worker re-imports this process's main module, which may import numba
    before the nanny's own ``env`` is applied, so the worker must inherit it at spawn."""
    distributed = _dask()
    import dask

    n = workers or os.cpu_count() or 1
    saved = os.environ.get("NUMBA_NUM_THREADS")
    os.environ["NUMBA_NUM_THREADS"] = "1"
    try:
        # Members are long tasks: hand a worker its next one only when it is free (no
        # pre-assignment), so the last members never wait behind a busy worker while another idles.
        with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}), \
                distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         env={"NUMBA_NUM_THREADS": "1"}, **kwargs) as cluster:
            yield cluster
    finally:
        if saved is None:
            os.environ.pop("NUMBA_NUM_THREADS", None)
        else:
            os.environ["NUMBA_NUM_THREADS"] = saved


@contextmanager
def _client(workers, scheduler, client):
    distributed = _dask()
    if client is not None:
        yield client, f"client {client.scheduler.address}"
        return
    if scheduler is not None:
        try:
            c = distributed.Client(scheduler, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        with c:
            yield c, f"scheduler {scheduler}"
        return
    with local_cluster(workers) as cluster, distributed.Client(cluster) as c:
        yield c, f"local cluster of {len(cluster.workers)} worker processes"


def _dashboard(client) -> str | None:
    try:
        if "dashboard" in client.scheduler_info().get("services", {}):
            return client.dashboard_link
    except Exception:  # the link is a convenience; never fail a sweep over it
        pass
    return None


def _failed(member: str, error: str) -> dict:
    return {"member": member, "status": "failed", "error": error, "seconds": float("nan"),
            "worker": "", "numba_threads": None, "stages_run": 0, "stages_skipped": 0,
            "stages_resumed": 0}


def run_sweep(sweep: Sweep, *, workers: int | None = None, scheduler: str | None = None,
              client=None, reporter: SweepReporter | None = None,
              task: Callable[[str], dict] = run_member, collect_results: bool = True,
              poll_seconds: float = 0.25) -> SweepOutcome:
    """Run every valid member as a Dask task and collect the results.

    ``client`` (a ``distributed.Client``) or ``scheduler`` (an address) submit to an existing
    cluster; otherwise a LocalCluster of ``workers`` processes is started and closed again."""
    reporter = reporter or SweepReporter()
    for member in sweep.invalid:
        reporter.invalid(member)
    members = sweep.valid
    write_members(sweep)
    results: list[dict] = []
    if members:
        with _client(workers, scheduler, client) as (c, where):
            results = _run_members(c, where, members, reporter, task, poll_seconds)
    outcome = SweepOutcome(results, sweep.invalid)
    if collect_results and any(r["status"] == "ok" for r in results):
        outcome.collected = collect(sweep)
    reporter.close()
    return outcome


def _run_members(client, where, members, reporter, task, poll_seconds) -> list[dict]:
    reporter.start(len(members), where, _dashboard(client))
    pending = {}
    for m in members:
        key = f"granmod-sweep-{m.name}-{uuid.uuid4().hex[:8]}"
        pending[client.submit(task, str(m.toml_path), key=key, pure=False, retries=2)] = m
    results: list[dict] = []
    n_failed = 0
    last_poll, running = 0.0, 0
    try:
        while pending:
            for fut in [f for f in pending if f.done()]:
                member = pending.pop(fut)
                result = _result(fut, member)
                # forget the finished task: a worker that dies later must not make the scheduler
                # recompute a result we already hold
                fut.release()
                n_failed += result["status"] != "ok"
                results.append(result)
                reporter.member_done(result)
            now = time.monotonic()
            if pending and now - last_poll >= 1.0:
                running, last_poll = _running(client, pending), now
            reporter.update(len(results), min(running, len(pending)), n_failed)
            if pending:
                time.sleep(poll_seconds)
    except BaseException:
        client.cancel(list(pending))  # interrupted: the members resume from their checkpoints
        raise
    return results


def _result(fut, member: Member) -> dict:
    try:
        if fut.status == "finished":
            result = fut.result()
            if isinstance(result, dict) and "status" in result:
                return result
            return _failed(member.name, f"task returned {result!r}")
        if fut.status == "error":
            exc = fut.exception()
            return _failed(member.name, f"{type(exc).__name__}: {exc}")
        return _failed(member.name, f"task {fut.status}")
    except Exception as exc:  # a lost scheduler, an undeserialisable result: report, go on
        return _failed(member.name, f"{type(exc).__name__}: {exc}")


def _running(client, pending) -> int:
    keys = {f.key for f in pending}
    try:
        processing = client.processing()
        threads = sum(client.nthreads().values())
    except Exception:
        return 0
    return min(sum(1 for tasks in processing.values() for k in tasks if k in keys), threads)


# -- collecting ---------------------------------------------------------------------------------

def _numeric_columns(table) -> dict[str, np.ndarray]:
    if not isinstance(table, dict):
        return {}
    out = {}
    for name, value in table.items():
        arr = np.asarray(value) if not isinstance(value, dict) else None
        if arr is not None and arr.ndim >= 1 and arr.dtype.kind in "biuf":
            out[name] = arr
    return out


def _mean_sem(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    values = raw.astype(np.float64)
    mean = values.mean(axis=0)
    n = values.shape[0]
    # the standard error of the mean over seeds; undefined (nan) for a single seed
    sem = values.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full_like(mean, np.nan)
    return mean, sem


def collect(sweep: Sweep) -> Collected:
    """Gather every valid member's series and probe tables into ``<output>/collected.h5`` and
    ``<output>/collected.csv``: per parameter point, stage and quantity, the per-seed arrays
    and their mean and standard error over seeds (layout: docs/sweeps.md).

    Only up-to-date final checkpoints count (hash of the member's stage, complete); a member
    without one for a stage is left out of that stage with a note. Series of different lengths
    across seeds are truncated to the shortest, with a note."""
    import h5py

    from .checkpoint import load_checkpoint
    from .pipeline import stage_paths
    from protocols.analyze import flat_columns

    notes: list[str] = []
    rows: list[list] = []
    param_keys = list(dict.fromkeys(k for o in sweep.points.values() for k in o))
    groups: dict[str, list[Member]] = {}
    for m in sweep.valid:
        groups.setdefault(m.point, []).append(m)
    contributing: set[str] = set()

    sweep.output.mkdir(parents=True, exist_ok=True)
    h5_path, csv_path = sweep.output / "collected.h5", sweep.output / "collected.csv"
    tmp = sweep.output / f".collected.h5.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update({"format": COLLECTED_FORMAT, "format_version": np.int64(COLLECTED_VERSION),
                            "sweep_toml": sweep.text, "sweep_path": str(os.path.abspath(sweep.path)),
                            "base_path": str(os.path.abspath(sweep.base_path)),
                            "granmod_version": __version__,
                            "created": datetime.now(timezone.utc).isoformat(timespec="seconds")})
            points_group = f.create_group("points", track_order=True)
            for point, members in groups.items():
                overrides = sweep.points[point]
                pg = points_group.create_group(point, track_order=True)
                pg.attrs["parameters_json"] = json.dumps(overrides)
                pg.attrs["members"] = [m.name for m in members]
                for key, value in overrides.items():
                    if isinstance(value, (bool, int, float, str)):
                        pg.attrs[key] = value
                hashes = {m.name: m.experiment.stage_hashes() for m in members}
                for k, params in enumerate(members[0].experiment.stages):
                    stem = f"{k}-{params.type}"
                    loaded, missing = [], []
                    for m in members:
                        final = stage_paths(m.folder, k, params.type)[0]
                        if not final.exists():
                            missing.append(m.name)
                            continue
                        try:
                            ck = load_checkpoint(final)
                        except CheckpointError as exc:
                            notes.append(f"{point} {stem}: left out {m.name}: {exc}")
                            continue
                        if ck.attrs.get("config_hash") != hashes[m.name][k] or not ck.attrs.get("complete"):
                            notes.append(f"{point} {stem}: left out {m.name}: {final} is out of date")
                            continue
                        loaded.append((m, ck))
                    if missing:
                        notes.append(f"{point} {stem}: no checkpoint yet for {', '.join(missing)}")
                    if not loaded:
                        continue
                    contributing.update(m.name for m, _ in loaded)
                    sg = pg.create_group(stem, track_order=True)
                    for table, columns in (("series", [_numeric_columns(ck.series) for _, ck in loaded]),
                                           ("probe", [_numeric_columns(ck.analysis.get("probe"))
                                                      for _, ck in loaded])):
                        if not any(columns):
                            continue
                        group = sg if table == "series" else sg.create_group("probe", track_order=True)
                        names = [n for n in columns[0] if all(n in c for c in columns)]
                        dropped = sorted({n for c in columns for n in c} - set(names))
                        if dropped:
                            notes.append(f"{point} {stem}: {table} {', '.join(dropped)} not in every "
                                         f"member; left out")
                        truncated = {}
                        for name in names:
                            arrays = [c[name] for c in columns]
                            lengths = [len(a) for a in arrays]
                            shortest = min(lengths)
                            if len(set(lengths)) > 1:
                                truncated[name] = lengths
                            raw = np.stack([a[:shortest] for a in arrays])
                            mean, sem = _mean_sem(raw)
                            g = group.create_group(name)
                            g.create_dataset("mean", data=mean)
                            g.create_dataset("sem", data=sem)
                            g.create_dataset("n", data=np.int64(len(arrays)))
                            g.create_dataset("raw", data=raw)
                            g.create_dataset("seeds", data=np.array([m.seed for m, _ in loaded], dtype=np.int64))
                            if name in truncated:
                                g.attrs["lengths"] = np.array(lengths, dtype=np.int64)
                            means, sems = flat_columns({name: mean}), flat_columns({name: sem})
                            for col in means:
                                for row in range(len(means[col])):
                                    rows.append([point] + [_csv_param(overrides, p) for p in param_keys]
                                                + [stem, table, col, row, means[col][row], sems[col][row],
                                                   len(arrays)])
                        if truncated:
                            seeds = ", ".join(f"seed={m.seed}: {n}" for (m, _), n in
                                              zip(loaded, next(iter(truncated.values()))))
                            notes.append(f"{point} {stem}: {table} lengths differ across seeds ({seeds}); "
                                         f"truncated to the shortest")
            f.attrs["notes_json"] = json.dumps(notes)
            f.flush()
        os.replace(tmp, h5_path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _write_csv(csv_path, ["point"] + param_keys + ["stage", "table", "quantity", "row", "mean",
                                                   "sem", "n"], rows)
    return Collected(h5_path, csv_path, len(groups), len(contributing), notes)


def _csv_param(overrides: dict, key: str):
    if key not in overrides:
        return ""
    value = overrides[key]
    return value if isinstance(value, (int, float, str)) and not isinstance(value, bool) else _toml_value(value)


def _csv_cell(value):
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.10g}"
    return value


def _write_csv(path: Path, header: list[str], rows: list[list]):
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        with open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            for row in rows:
                writer.writerow([_csv_cell(v) for v in row])
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
