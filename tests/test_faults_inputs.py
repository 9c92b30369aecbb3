"""The malformed-input census: experiment files, sweep files, checkpoints, CLI options and paths.

Each malformed input must be refused cleanly (faults.assert_refused): exit code 2, at most 3
lines of output, no traceback, and an ``error:`` line on stderr naming the file and the key (or
the option, or the path). nan and inf get their own reason ("finite"), not a bound's. A refusal
never touches an existing checkpoint (bytes compared before and after) and never writes into
the working directory.

The inputs are built systematically: every float key of every model x {nan, inf, -inf, 1e300,
"1.0", true}, every int key x {"3", 1.5, 1e12, -1}, bool keys x {"yes", 1, "true", 0}, list and
string keys, unknown keys, misshapen tables; bad sweep files; broken checkpoint files x every
command that reads one; wrong option values of every command; paths that are files, folders,
devices, symbolic-link loops and FIFOs.

Everything runs in-process (typer's CliRunner) except what needs a real process: FIFOs (which
block an open() for ever: each command runs in its own subprocess, killed after 10 s), the
memory-bound refusal of n = 10**9 (under an address-space limit) and the numerics runs.

Inputs that the current code accepts are never run in-process (they could allocate 1e12 disks or
walk 1e300 steps): the ``run`` variant of the census first asks ``validate``, and the option
census replaces the heavy library calls (sweeps, benchmarks, probes) by a guard that fails the
test if the command gets that far.
"""

from __future__ import annotations

import gzip
import os
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from conftest import GENERATE, toml_value

import faults
from faults import assert_refused, folder_bytes, refusal_problems

NAN, INF = float("nan"), float("inf")


@pytest.fixture
def cli():
    """conftest's ``cli``, with the click command built once (faults.invoke)."""
    return faults.invoke
DATA = Path(__file__).parent / "data" / "lammps"

# The census experiment: every stage type, tiny and fast (N = 40, a frictionless quench, two
# strain steps, fabric moduli only, no plot), so that its keys all exist at known indices.
STAGES = [
    dict(GENERATE),                                                     # stages[0]
    {"type": "compress", "eps_v": -0.004, "d_eps": 0.002},              # stages[1]
    {"type": "shear", "gamma": 0.004, "d_gamma": 0.002},                # stages[2]
    {"type": "probe", "methods": ["fabric"]},                           # stages[3]
    {"type": "analyze", "plot": False},                                 # stages[4]
]
UNIFORM = {"distribution": "uniform", "a_min": 0.45, "a_max": 0.75}
BIDISPERSE = {"distribution": "bidisperse", "a_small": 0.5, "size_ratio": 1.4}
BIDISPERSE_KEYS = ("a_small", "size_ratio", "fraction_small")


def base_document(output, radii=None) -> dict:
    return {
        "system": {"n": 40, "seed": 1, "radii": dict(radii or BIDISPERSE)},
        "contact": {"kn": 1.0, "kt": 0.5, "mu": 1.0},
        "run": {"output": str(output)},
        "stages": [dict(s) for s in STAGES],
    }


def render(doc: dict) -> str:
    """TOML of a document: top-level values first, then tables, then arrays of tables."""
    head, body = [], []
    for key, value in doc.items():
        if isinstance(value, dict):
            body += [f"[{key}]"] + [f"{k} = {toml_value(v)}" for k, v in value.items()] + [""]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                body += [f"[[{key}]]"] + [f"{k} = {toml_value(v)}" for k, v in item.items()] + [""]
        else:
            head.append(f"{key} = {toml_value(value)}")
    return "\n".join(head + [""] + body)


def set_path(doc: dict, key: str, value):
    """Set ``system.radii.a_min`` / ``stages[1].eps_v`` / ``colour`` in the document."""
    parts = re.findall(r"\[\d+\]|[^.\[\]]+", key)
    node: Any = doc
    for part in parts[:-1]:
        node = node[int(part[1:-1])] if part.startswith("[") else node.setdefault(part, {})
    last = parts[-1]
    if last.startswith("["):
        node[int(last[1:-1])] = value
    else:
        node[last] = value


@dataclass
class Case:
    """One malformed experiment file: ``key`` set to ``value`` in the census experiment (or the
    text ``raw(output)``); the refusal must name ``names_key`` and match ``reason``."""

    id: str
    key: str
    value: Any = None
    reason: str | None = None
    expect_key: str | None = None
    raw: Callable[[Path], str] | None = None
    radii: dict | None = None

    def text(self, output) -> str:
        if self.raw is not None:
            return self.raw(output)
        leaf = self.key.rsplit(".", 1)[-1]
        radii = self.radii or (BIDISPERSE if leaf in BIDISPERSE_KEYS else
                               UNIFORM if self.key.startswith("system.radii") else None)
        doc = base_document(output, radii)
        set_path(doc, self.key, self.value)
        return render(doc)

    @property
    def named(self) -> str:
        return self.expect_key or self.key


FINITE = r"finite"

FLOAT_KEYS = [
    "system.density", "system.aspect",
    "system.radii.a_min", "system.radii.a_max",
    "system.radii.a_small", "system.radii.size_ratio", "system.radii.fraction_small",
    "contact.kn", "contact.kt", "contact.mu", "contact.gamma_n", "contact.gamma_t",
    "run.checkpoint_every_seconds",
    "stages[0].phi_start", "stages[0].pressure", "stages[0].window", "stages[0].mu",
    "stages[0].dphi", "stages[0].ftol", "stages[0].gap_max",
    "stages[1].eps_v", "stages[1].d_eps", "stages[1].ftol",
    "stages[2].gamma", "stages[2].d_gamma", "stages[2].ftol",
    "stages[3].step", "stages[3].md_damping", "stages[3].delta", "stages[3].cap_tol",
    "stages[3].ftol",
]
# 1e300 seconds between checkpoints means "never by time", which is harmless: not malformed.
HUGE_IS_FINE = {"run.checkpoint_every_seconds"}
FLOAT_VALUES = [("nan", NAN, FINITE), ("inf", INF, FINITE), ("-inf", -INF, FINITE),
                ("1e300", 1e300, None), ("str", "1.0", None), ("bool", True, None)]

INT_KEYS = [
    "system.n", "system.seed", "run.checkpoint_every_steps", "run.threads",
    "stages[0].max_iter", "stages[0].max_trials", "stages[0].max_overshoots",
    "stages[1].max_iter", "stages[1].snapshot_every", "stages[2].max_iter",
    "stages[2].snapshot_every", "stages[3].every", "stages[1].source",
]
INT_VALUES = [("str", "3"), ("fraction", 1.5), ("float1e12", 1e12), ("negative", -1)]

BOOL_KEYS = ["stages[1].record_fabric", "stages[2].record_fabric", "stages[3].include_final",
             "stages[4].csv", "stages[4].plot"]
BOOL_VALUES = [("yes", "yes"), ("one", 1), ("str-true", "true"), ("zero", 0)]

FLOAT_LIST_KEYS = ["stages[1].snapshot_at", "stages[2].snapshot_at", "stages[3].at"]
FLOAT_LIST_VALUES = [("nan", [NAN], FINITE), ("inf", [INF], FINITE), ("-inf", [-INF], FINITE),
                     ("str", ["1.0"], None), ("bool", [True], None), ("scalar", 0.01, None)]


def _cases() -> list[Case]:
    cases = []
    for key in FLOAT_KEYS:
        for label, value, reason in FLOAT_VALUES:
            if label == "1e300" and key in HUGE_IS_FINE:
                continue
            cases.append(Case(f"{key}={label}", key, value, reason))
    # the contract's named cases beyond the grid
    cases += [
        Case("stages[1].d_eps=1e-300", "stages[1].d_eps", 1e-300),
        Case("stages[2].d_gamma=1e-300", "stages[2].d_gamma", 1e-300),
        Case("stages[1].eps_v=-1e300", "stages[1].eps_v", -1e300),
        Case("system.n=10**12", "system.n", 10**12),
        Case("system.n=10**9", "system.n", 10**9, r"memory|bytes|[KMGT]i?B\b"),
        Case("stages[1].source=str0", "stages[1].source", "0"),
        Case("contact.kn=list", "contact.kn", [1.0]),
        Case("contact.kn=table", "contact.kn", {"value": 1.0}),
    ]
    for key in INT_KEYS:
        for label, value in INT_VALUES:
            cases.append(Case(f"{key}={label}", key, value))
    for key in BOOL_KEYS:
        for label, value in BOOL_VALUES:
            cases.append(Case(f"{key}={label}", key, value))
    for key in FLOAT_LIST_KEYS:
        for label, value, reason in FLOAT_LIST_VALUES:
            cases.append(Case(f"{key}={label}", key, value, reason))
    cases += [
        Case("stages[3].methods=empty", "stages[3].methods", []),
        Case("stages[3].methods=str", "stages[3].methods", "fabric"),
        Case("stages[3].methods=unknown", "stages[3].methods", ["magic"]),
        Case("stages[3].methods=int", "stages[3].methods", [1]),
        Case("stages[3].variants=empty", "stages[3].variants", []),
        Case("stages[3].variants=str", "stages[3].variants", "fabric"),
        Case("stages[3].variants=unknown", "stages[3].variants", ["magic"]),
        # strings and literals
        Case("run.output=empty", "run.output", ""),
        Case("run.output=int", "run.output", 1),
        Case("run.output=bool", "run.output", True),
        Case("run.output=list", "run.output", ["out"]),
        Case("stages[0].protocol=empty", "stages[0].protocol", ""),
        Case("stages[0].protocol=int", "stages[0].protocol", 1),
        Case("stages[0].protocol=upper", "stages[0].protocol", "COMPRESS"),
        Case("stages[3].mode=empty", "stages[3].mode", ""),
        Case("stages[3].mode=upper", "stages[3].mode", "DEPS"),
        Case("stages[3].mode=int", "stages[3].mode", 1),
        Case("stages[3].relax=int", "stages[3].relax", 1),
        Case("stages[3].relax=unknown", "stages[3].relax", "lbfgs"),
        Case("system.radii.distribution=int", "system.radii.distribution", 1,
             expect_key="system.radii", radii=UNIFORM),
        Case("system.radii.distribution=empty", "system.radii.distribution", "",
             expect_key="system.radii", radii=UNIFORM),
        Case("system.radii.distribution=upper", "system.radii.distribution", "UNIFORM",
             expect_key="system.radii", radii=UNIFORM),
        Case("stages[1].type=int", "stages[1].type", 1, expect_key="stages[1]"),
        Case("stages[1].type=empty", "stages[1].type", "", expect_key="stages[1]"),
        Case("stages[1].type=upper", "stages[1].type", "COMPRESS", expect_key="stages[1]"),
        # unknown keys, in every table and stage
        Case("unknown-top-level", "colour", "red"),
        Case("unknown-system", "system.colour", "red"),
        Case("unknown-contact", "contact.k_n", 1.0),
        Case("unknown-run", "run.ouput", "x"),
        Case("unknown-uniform-radii", "system.radii.a_mean", 1.0, radii=UNIFORM),
        Case("unknown-bidisperse-radii", "system.radii.a_large", 1.0, radii=BIDISPERSE),
        Case("unknown-generate", "stages[0].pressur", 1e-5),
        Case("unknown-compress", "stages[1].deps", 0.001),
        Case("unknown-shear", "stages[2].dgamma", 0.001),
        Case("unknown-probe", "stages[3].method", "fabric"),
        Case("unknown-analyze", "stages[4].png", True),
        # misshapen tables
        Case("system=int", "system", 1),
        Case("contact=str", "contact", "hookean"),
        Case("run=list", "run", ["out"]),
        Case("system.radii=list", "system.radii", [0.5, 0.7]),
        Case("stages=table", "stages", None, expect_key="stages",
             raw=lambda out: render({k: v for k, v in base_document(out).items()
                                     if k != "stages"}) + '[stages]\ntype = "generate"\n'),
        Case("stages=ints", "stages", [1, 2]),
        Case("stages[0]=str", "stages[0]", "generate"),
    ]
    assert len({c.id for c in cases}) == len(cases)
    return cases


EXPERIMENT_CASES = _cases()


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """The census experiment, run to the end once: the checkpoints that no refusal may touch."""
    from typer.testing import CliRunner

    from granular_cli.cli.main import app

    root = tmp_path_factory.mktemp("census")
    exp = root / "exp.toml"
    exp.write_text(render(base_document(root / "out")))
    result = CliRunner().invoke(app, ["run", str(exp), "-q"])
    assert result.exit_code == 0, result.output
    return root / "out"


def test_the_census_experiment_itself_is_valid(cli, tmp_path, finished):
    exp = tmp_path / "exp.toml"
    exp.write_text(render(base_document(tmp_path / "out")))
    result = cli("validate", exp)
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in finished.glob("*.h5")) == [
        "0-generate.h5", "1-compress.h5", "2-shear.h5", "3-probe.h5", "4-analyze.h5"]


@pytest.mark.parametrize("case", EXPERIMENT_CASES, ids=[c.id for c in EXPERIMENT_CASES])
def test_malformed_experiment_is_refused_by_validate(cli, tmp_path, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "exp.toml"
    path.write_text(case.text(tmp_path / "out"))
    assert_refused(cli("validate", path), file=path, key=case.named, reason=case.reason)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp.toml"]


@pytest.mark.parametrize("case", EXPERIMENT_CASES, ids=[c.id for c in EXPERIMENT_CASES])
def test_malformed_experiment_is_refused_by_run_and_touches_nothing(cli, tmp_path, monkeypatch,
                                                                   finished, case):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "exp.toml"
    path.write_text(case.text(finished))
    # What validate accepts is not run in-process: it could allocate or loop without bound.
    pre = cli("validate", path)
    assert pre.exit_code != 0, "[accepted by validate: not run]\n" + faults.describe(pre)
    before = folder_bytes(finished)
    assert_refused(cli("run", path, "--force"), file=path, key=case.named, reason=case.reason)
    assert folder_bytes(finished) == before, "[checkpoint damaged]"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp.toml"], "[wrote into the cwd]"


def test_census_has_at_least_200_malformed_inputs():
    total = (len(EXPERIMENT_CASES) + len(SWEEP_CASES) + len(BAD_FILES) * len(READERS)
             + len(OPTION_CASES) + len(PATH_CASES) + len(FIFO_CASES))
    assert len(EXPERIMENT_CASES) >= 200 and total >= 400, total


# -- what must stay accepted ----------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [
    ("contact.kn", 1), ("contact.kt", 0), ("contact.mu", 1), ("system.density", 2),
    ("system.aspect", 1), ("stages[1].eps_v", -1), ("stages[2].gamma", 1),
    ("stages[1].snapshot_at", [-1, 0]), ("stages[3].include_final", False),
    ("stages[1].record_fabric", True),
], ids=lambda v: str(v))
def test_validated_toml_integers_for_float_keys_stay_accepted(cli, tmp_path, key, value):
    doc = base_document(tmp_path / "out")
    set_path(doc, key, value)
    if key == "stages[1].eps_v":
        set_path(doc, "stages[1].d_eps", 0.5)
    if key == "stages[2].gamma":
        set_path(doc, "stages[2].d_gamma", 0.5)
    path = tmp_path / "exp.toml"
    path.write_text(render(doc))
    result = cli("validate", path)
    assert result.exit_code == 0, faults.tagged("[valid input refused]", result)


def test_validated_n_of_a_real_size_stays_accepted(cli, tmp_path):
    doc = base_document(tmp_path / "out")
    set_path(doc, "system.n", 1_000_000)  # the README's scale benchmark size
    path = tmp_path / "exp.toml"
    path.write_text(render(doc))
    result = cli("validate", path)
    assert result.exit_code == 0, faults.tagged("[valid input refused]", result)


# -- n = 10**9: refused with a memory estimate before anything is allocated -------------------------

def test_malformed_huge_n_is_refused_by_run_before_any_allocation(tmp_path):
    doc = base_document(tmp_path / "out")
    set_path(doc, "system.n", 10**9)
    path = tmp_path / "exp.toml"
    path.write_text(render(doc))
    # 1 GiB of address space runs the whole census experiment (measured: the tiny run with its
    # numba kernels and matplotlib fits); 10**9 disks need more than 50 GB.
    o = faults.granmod("run", path, "-q", timeout=60, preexec_fn=faults.memory_limit(1 << 30))
    assert_refused(o, file=path, key="system.n", reason=r"memory|bytes|[KMGT]i?B\b")
    assert o.seconds < 30
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


# -- sweep files ----------------------------------------------------------------------------------

SWEEP_BASE = "base.toml"


@dataclass
class SweepCase:
    id: str
    body: str
    key: str
    setup: Callable[[Path], None] | None = None
    file: str | None = None  # the file the line must name, if not the sweep file


SWEEP_CASES = [
    SweepCase("grid-reserved-seed", f'base = "{SWEEP_BASE}"\n[grid]\n"system.seed" = [1, 2]\n',
              "system.seed"),
    SweepCase("grid-reserved-output", f'base = "{SWEEP_BASE}"\n[grid]\n"run.output" = ["a"]\n',
              "run.output"),
    SweepCase("grid-reserved-seed-nested", f'base = "{SWEEP_BASE}"\n[grid.system]\nseed = [1]\n',
              "system.seed"),
    SweepCase("grid-empty-list", f'base = "{SWEEP_BASE}"\n[grid]\n"contact.mu" = []\n',
              "contact.mu"),
    SweepCase("grid-not-a-list", f'base = "{SWEEP_BASE}"\n[grid]\n"contact.mu" = 0.5\n',
              "contact.mu"),
    SweepCase("grid-unresolved-index", f'base = "{SWEEP_BASE}"\n[grid]\n"stages.9.eps_v" = [-0.01]\n',
              "stages.9.eps_v"),
    SweepCase("grid-unresolved-type", f'base = "{SWEEP_BASE}"\n[grid]\n"stages.melt.eps_v" = [-0.01]\n',
              "stages.melt.eps_v"),
    SweepCase("grid-through-a-value", f'base = "{SWEEP_BASE}"\n[grid]\n"contact.mu.x" = [1]\n',
              "contact.mu.x"),
    SweepCase("grid-empty-key", f'base = "{SWEEP_BASE}"\n[grid]\n"" = [1]\n', "grid"),
    SweepCase("grid-same-point-twice", f'base = "{SWEEP_BASE}"\n[grid]\n"contact.mu" = [0.5, 0.5]\n',
              "mu=0.5"),
    SweepCase("members-reserved-seed", f'base = "{SWEEP_BASE}"\n[[members]]\n"system.seed" = 3\n',
              "system.seed"),
    SweepCase("members-not-a-list", f'base = "{SWEEP_BASE}"\nmembers = 1\n', "members"),
    SweepCase("seeds-zero", f'base = "{SWEEP_BASE}"\nseeds = 0\n', "seeds"),
    SweepCase("seeds-negative", f'base = "{SWEEP_BASE}"\nseeds = -1\n', "seeds"),
    SweepCase("seeds-repeated", f'base = "{SWEEP_BASE}"\nseeds = [1, 1]\n', "seeds"),
    SweepCase("seeds-string", f'base = "{SWEEP_BASE}"\nseeds = "3"\n', "seeds"),
    SweepCase("seeds-empty-list", f'base = "{SWEEP_BASE}"\nseeds = []\n', "seeds"),
    SweepCase("seeds-fraction", f'base = "{SWEEP_BASE}"\nseeds = 1.5\n', "seeds"),
    SweepCase("seeds-bool", f'base = "{SWEEP_BASE}"\nseeds = true\n', "seeds"),
    SweepCase("seeds-negative-in-list", f'base = "{SWEEP_BASE}"\nseeds = [-1, 2]\n', "seeds"),
    SweepCase("seeds-float-list", f'base = "{SWEEP_BASE}"\nseeds = [1.0, 2.0]\n', "seeds"),
    SweepCase("seeds-1e12", f'base = "{SWEEP_BASE}"\nseeds = 1e12\n', "seeds"),
    SweepCase("base-key-missing", 'seeds = 2\n', "base"),
    SweepCase("base-file-missing", 'base = "nope.toml"\n', "base"),
    SweepCase("base-is-a-folder", 'base = "folder"\n', "base",
              setup=lambda root: (root / "folder").mkdir()),
    SweepCase("base-not-a-string", 'base = 1\n', "base"),
    SweepCase("base-invalid-toml", 'base = "broken.toml"\n', "invalid TOML",
              setup=lambda root: (root / "broken.toml").write_text("[system\nn = 40\n"),
              file="broken.toml"),
    SweepCase("base-symlink-loop", 'base = "loop.toml"\n', "base",
              setup=lambda root: os.symlink("loop.toml", root / "loop.toml")),
    SweepCase("unknown-key", f'base = "{SWEEP_BASE}"\ncolour = "red"\n', "colour"),
    SweepCase("output-empty", f'base = "{SWEEP_BASE}"\noutput = ""\n', "output"),
    SweepCase("output-int", f'base = "{SWEEP_BASE}"\noutput = 1\n', "output"),
    SweepCase("invalid-toml", f'base = "{SWEEP_BASE}"\n[grid\n', "invalid TOML"),
]


class Ran(Exception):
    """Raised by a guard in place of a heavy library call: the command accepted its input."""


@pytest.fixture
def guarded(monkeypatch):
    """Replace every heavy library call of the CLI by a guard that raises ``Ran``."""
    import importlib

    def guard(*args, **kw):
        raise Ran("the command accepted its input and started the work")

    targets = {
        "granular_cli.sweep": ["run_sweep"],
        "granular_cli.bench.md": ["bench_md", "bench_scale"],
        "granular_cli.bench.stability": ["bench_stability"],
        "granular_cli.bench.accuracy": ["run_accuracy"],
        "granular_cli.bench.skip": ["skip_benchmark"],
        "granular_cli.moduli.probe": ["probe_checkpoint"],
    }
    # (run, export, import, theory and report are cheap on the census files and refuse some
    # inputs only inside their library call: they are not guarded)
    for module, names in targets.items():
        try:
            mod = importlib.import_module(module)
        except ImportError:
            continue
        for name in names:
            monkeypatch.setattr(mod, name, guard, raising=False)
    return guard


def assert_refused_not_ran(result, **kw):
    if isinstance(result.exception, Ran):
        raise AssertionError("[accepted: the command ran]\n" + faults.describe(result))
    return assert_refused(result, **kw)


def write_sweep_case(root: Path, case: SweepCase) -> Path:
    (root / SWEEP_BASE).write_text(render(base_document(root / "out")))
    if case.setup:
        case.setup(root)
    path = root / "sweep.toml"
    # top-level keys come before any table: the members' folder first
    path.write_text(('' if "output" in case.body else 'output = "members"\n') + case.body)
    return path


@pytest.mark.parametrize("case", SWEEP_CASES, ids=[c.id for c in SWEEP_CASES])
def test_malformed_sweep_file_is_refused(cli, tmp_path, monkeypatch, guarded, case):
    monkeypatch.chdir(tmp_path)
    path = write_sweep_case(tmp_path, case)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = cli("sweep", path, "--workers", "1")
    assert_refused_not_ran(result, file=tmp_path / case.file if case.file else path, key=case.key)
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "[wrote files]"


# -- broken checkpoint files x every command that reads one ------------------------------------------

def _copy_with(good: Path, path: Path, edit) -> Path:
    shutil.copy(good, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def _replace(f, name, data):
    del f[name]
    f[name] = data


def _make_bad(name: str, good: Path, path: Path) -> Path:
    """Write the broken file ``name`` at ``path`` (from the good checkpoint ``good``)."""
    data = good.read_bytes()
    n = len(h5py.File(good, "r")["state/radii"])
    if name == "missing":
        return path
    if name == "folder":
        path.mkdir()
    elif name == "text":
        path.write_text("positions: 1 2 3\n")
    elif name == "zero-bytes":
        path.write_bytes(b"")
    elif name.startswith("truncated-"):
        path.write_bytes(data[: len(data) * int(name.split("-")[1]) // 100])
    elif name == "hdf5-signature-then-garbage":
        path.write_bytes(b"\x89HDF\r\n\x1a\n" + np.random.default_rng(0).bytes(4000))
    elif name == "gzipped":
        path.write_bytes(gzip.compress(data))
    elif name == "foreign-hdf5":
        with h5py.File(path, "w") as f:
            f["positions"] = np.zeros((4, 2))
            f.attrs["creator"] = "someone else"
    elif name == "other-format":
        with h5py.File(path, "w") as f:
            f.attrs["format"] = "lammps-dump"
    elif name == "format-version-99":
        _copy_with(good, path, lambda f: f.attrs.__setitem__("format_version", np.int64(99)))
    elif name == "no-stage-attribute":
        _copy_with(good, path, lambda f: f.attrs.__delitem__("stage"))
    elif name == "no-config-hash":
        _copy_with(good, path, lambda f: f.attrs.__delitem__("config_hash"))
    elif name == "params-json-invalid":
        _copy_with(good, path, lambda f: f.attrs.__setitem__("params_json", "{not json"))
    elif name == "no-box":
        _copy_with(good, path, lambda f: f.__delitem__("state/box"))
    elif name == "positions-float32":
        _copy_with(good, path, lambda f: _replace(f, "state/positions",
                                                  f["state/positions"][()].astype(np.float32)))
    elif name == "positions-wrong-shape":
        _copy_with(good, path, lambda f: _replace(f, "state/positions", np.zeros((n, 3))))
    elif name == "positions-nan":
        def edit(f):
            x = f["state/positions"][()]
            x[0, 0] = np.nan
            _replace(f, "state/positions", x)
        _copy_with(good, path, edit)
    elif name == "pairs-out-of-range":
        def edit(f):
            p = f["contacts/pairs"][()]
            p[0, 1] = n + 5
            _replace(f, "contacts/pairs", p)
        _copy_with(good, path, edit)
    elif name == "pairs-reversed":
        def edit(f):
            p = f["contacts/pairs"][()]
            k = int(np.argmax(p[:, 0] < p[:, 1]))
            p[k] = p[k, ::-1]
            _replace(f, "contacts/pairs", p)
        _copy_with(good, path, edit)
    elif name == "radii-negative":
        def edit(f):
            a = f["state/radii"][()]
            a[0] = -a[0]
            _replace(f, "state/radii", a)
        _copy_with(good, path, edit)
    elif name == "box-zero":
        _copy_with(good, path, lambda f: _replace(f, "state/box", np.zeros(2)))
    elif name == "no-law":
        _copy_with(good, path, lambda f: f.__delitem__("law"))
    elif name == "law-negative-kn":
        _copy_with(good, path, lambda f: f["law"].attrs.__setitem__("kn", -1.0))
    elif name == "law-kn-string":
        _copy_with(good, path, lambda f: f["law"].attrs.__setitem__("kn", "one"))
    elif name == "dangling-symlink":
        os.symlink(path.parent / "nowhere.h5", path)
    elif name == "symlink-loop":
        os.symlink(path.name, path)
    else:
        raise KeyError(name)
    return path


BAD_FILES = ["missing", "folder", "text", "zero-bytes", "truncated-10", "truncated-50",
             "truncated-90", "hdf5-signature-then-garbage", "gzipped", "foreign-hdf5",
             "other-format", "format-version-99", "no-stage-attribute", "no-config-hash",
             "params-json-invalid", "no-box", "positions-float32", "positions-wrong-shape",
             "positions-nan", "pairs-out-of-range", "pairs-reversed", "radii-negative",
             "box-zero", "no-law", "law-negative-kn", "law-kn-string", "dangling-symlink",
             "symlink-loop"]

READERS = {
    "inspect": lambda p, tmp: ["inspect", p],
    "inspect-json": lambda p, tmp: ["inspect", p, "--json"],
    "probe": lambda p, tmp: ["probe", "--mode", "deps", "--method", "fabric", p],
    "export": lambda p, tmp: ["export", p, tmp / "exported.xyz"],
    "theory-from": lambda p, tmp: ["theory", "--from", p],
}


@pytest.mark.parametrize("reader", list(READERS))
@pytest.mark.parametrize("bad", BAD_FILES)
def test_malformed_checkpoint_is_refused(cli, tmp_path, finished, bad, reader):
    path = _make_bad(bad, finished / "1-compress.h5", tmp_path / "bad.h5")
    before = folder_bytes(tmp_path)
    result = cli(*READERS[reader](path, tmp_path))
    assert_refused(result, file=path)
    assert folder_bytes(tmp_path) == before, "[files changed or written]"


# -- CLI options --------------------------------------------------------------------------------------

@dataclass
class OptionCase:
    id: str
    args: Callable[[dict], list]
    names: tuple = ()
    path_named: str | None = None  # a key of the context whose path the line must name


def _ctx(tmp_path: Path, finished: Path) -> dict:
    exp = tmp_path / "exp.toml"
    exp.write_text(render(base_document(tmp_path / "out")))
    regular = tmp_path / "afile"
    regular.write_text("not a folder\n")
    folder = tmp_path / "afolder"
    folder.mkdir()
    loop = tmp_path / "loop"
    os.symlink("loop", loop)
    return {"exp": exp, "ck": finished / "1-compress.h5", "file": regular, "folder": folder,
            "loop": loop, "missing": tmp_path / "missing", "data": DATA / "packing.data",
            "tmp": tmp_path, "finished": finished}


def _opt(id_, args, *names, path=None):
    return OptionCase(id_, args, tuple(names), path)


OPTION_CASES = [
    # run
    _opt("run-threads-0", lambda c: ["run", c["exp"], "--threads", "0"], "--threads"),
    _opt("run-threads-negative", lambda c: ["run", c["exp"], "--threads", "-1"], "--threads"),
    _opt("run-threads-word", lambda c: ["run", c["exp"], "--threads", "two"], "--threads"),
    _opt("run-until-unknown", lambda c: ["run", c["exp"], "--until", "melt"], "--until"),
    _opt("run-until-index", lambda c: ["run", c["exp"], "--until", "99"], "--until"),
    _opt("run-unknown-option", lambda c: ["run", c["exp"], "--bogus"], "--bogus"),
    _opt("run-no-argument", lambda c: ["run"], "experiment"),
    _opt("run-output-is-a-file", lambda c: ["run", c["exp"], "-o", c["file"]], path="file"),
    _opt("run-output-dev-null", lambda c: ["run", c["exp"], "-o", "/dev/null"], "/dev/null"),
    _opt("run-output-in-proc", lambda c: ["run", c["exp"], "-o", "/proc/self/granmod-out"],
         "/proc/self/granmod-out"),
    _opt("run-output-below-a-file", lambda c: ["run", c["exp"], "-o", c["file"] / "sub"], path="file"),
    _opt("run-output-empty", lambda c: ["run", c["exp"], "-o", ""], "output"),
    _opt("run-output-symlink-loop", lambda c: ["run", c["exp"], "-o", c["loop"]], path="loop"),
    _opt("run-experiment-is-a-folder", lambda c: ["run", c["folder"]], path="folder"),
    _opt("run-experiment-missing", lambda c: ["run", c["missing"]], path="missing"),
    _opt("run-experiment-symlink-loop", lambda c: ["run", c["loop"]], path="loop"),
    _opt("run-experiment-is-a-checkpoint", lambda c: ["run", c["ck"]], path="ck"),
    # validate
    _opt("validate-no-argument", lambda c: ["validate"], "experiment"),
    _opt("validate-folder", lambda c: ["validate", c["folder"]], path="folder"),
    _opt("validate-symlink-loop", lambda c: ["validate", c["loop"]], path="loop"),
    _opt("validate-dev-null", lambda c: ["validate", "/dev/null"], "/dev/null"),
    # inspect
    _opt("inspect-no-argument", lambda c: ["inspect"], "checkpoint"),
    _opt("inspect-unknown-option", lambda c: ["inspect", c["ck"], "--bogus"], "--bogus"),
    _opt("inspect-dev-null", lambda c: ["inspect", "/dev/null"], "/dev/null"),
    _opt("inspect-experiment-file", lambda c: ["inspect", c["exp"]], path="exp"),
    # probe
    *[_opt(f"probe-{opt[2:]}-{label}", (lambda c, o=opt, v=value: ["probe", "--mode", "deps", o, v,
                                                                    c["ck"]]), opt)
      for opt, values in (("--delta", ("-1", "0", "nan", "inf", "1", "x")),
                          ("--step", ("0", "-1", "nan", "0.5")),
                          ("--cap-tol", ("1", "-0.1", "nan")),
                          ("--ftol", ("0", "nan", "2")),
                          ("--md-damping", ("0", "nan", "inf", "-1")),
                          ("--threads", ("0",)))
      for label, value in ((v.replace("-", "minus"), v) for v in values)],
    _opt("probe-mode-unknown", lambda c: ["probe", "--mode", "bogus", c["ck"]], "--mode"),
    _opt("probe-mode-missing", lambda c: ["probe", c["ck"]], "--mode"),
    _opt("probe-method-unknown", lambda c: ["probe", "--mode", "deps", "--method", "magic", c["ck"]],
         "--method"),
    _opt("probe-variant-unknown", lambda c: ["probe", "--mode", "deps", "--variant", "magic", c["ck"]],
         "--variant"),
    _opt("probe-variant-of-another-method",
         lambda c: ["probe", "--mode", "deps", "--method", "fabric", "--variant", "hessian", c["ck"]],
         "--variant"),
    _opt("probe-relax-unknown", lambda c: ["probe", "--mode", "deps", "--relax", "bogus", c["ck"]],
         "--relax"),
    _opt("probe-checkpoint-folder", lambda c: ["probe", "--mode", "deps", c["folder"]], path="folder"),
    # export
    _opt("export-output-folder", lambda c: ["export", c["ck"], c["folder"]], path="folder"),
    _opt("export-unknown-suffix", lambda c: ["export", c["ck"], c["tmp"] / "out.txt"], "out.txt"),
    _opt("export-format-unknown",
         lambda c: ["export", c["ck"], c["tmp"] / "out.xyz", "--format", "bogus"], "--format"),
    _opt("export-output-missing-folder", lambda c: ["export", c["ck"], c["missing"] / "out.xyz"],
         path="missing"),
    _opt("export-output-below-a-file", lambda c: ["export", c["ck"], c["file"] / "out.xyz"],
         path="file"),
    _opt("export-output-in-proc", lambda c: ["export", c["ck"], "/proc/self/out.xyz"],
         "/proc/self/out.xyz"),
    _opt("export-output-dev-null", lambda c: ["export", c["ck"], "/dev/null", "--format", "xyz"],
         "/dev/null"),
    _opt("export-output-symlink-loop", lambda c: ["export", c["ck"], c["loop"], "--format", "xyz"],
         path="loop"),
    _opt("export-no-arguments", lambda c: ["export"], "checkpoint"),
    # import
    *[_opt(f"import-{opt[2:]}-{label}",
           (lambda c, o=opt, v=value: ["import", c["data"], c["tmp"] / "imported.h5", o, v]), opt)
      for opt, values in (("--kn", ("-1", "0", "nan", "inf")), ("--kt", ("-1", "nan")),
                          ("--mu", ("-1", "nan")), ("--gamma-n", ("-1", "nan")),
                          ("--gamma-t", ("inf",)), ("--density", ("0", "-1", "nan", "inf")))
      for label, value in ((v.replace("-", "minus"), v) for v in values)],
    _opt("import-data-missing", lambda c: ["import", c["missing"], c["tmp"] / "i.h5"], path="missing"),
    _opt("import-data-folder", lambda c: ["import", c["folder"], c["tmp"] / "i.h5"], path="folder"),
    _opt("import-data-is-a-checkpoint", lambda c: ["import", c["ck"], c["tmp"] / "i.h5"], path="ck"),
    _opt("import-output-folder", lambda c: ["import", c["data"], c["folder"]], path="folder"),
    # theory
    *[_opt(f"theory-ratio-{label}", (lambda c, v=value: ["theory", "--gamma-over-eps", v]),
           "--gamma-over-eps")
      for label, value in (("2", "2"), ("minus2", "-2"), ("nan", "nan"), ("inf", "inf"),
                           ("word", "x"))],
    *[_opt(f"theory-{opt[2:]}-{label}",
           (lambda c, o=opt, v=value: ["theory", "--gamma-over-eps", "-0.5", o, v]), opt)
      for opt, values in (("--kn", ("-1", "nan", "0")), ("--kt", ("-1", "nan", "inf")))
      for label, value in ((v.replace("-", "minus"), v) for v in values)],
    _opt("theory-z-without-phi", lambda c: ["theory", "--gamma-over-eps", "-0.5", "--z", "4"], "--phi"),
    _opt("theory-z-negative", lambda c: ["theory", "--gamma-over-eps", "-0.5", "--z", "-1", "--phi",
                                         "0.8"], "--z"),
    _opt("theory-z-nan", lambda c: ["theory", "--gamma-over-eps", "-0.5", "--z", "nan", "--phi",
                                    "0.8"], "--z"),
    _opt("theory-phi-above-1", lambda c: ["theory", "--gamma-over-eps", "-0.5", "--z", "4", "--phi",
                                          "2"], "--phi"),
    _opt("theory-from-with-kn", lambda c: ["theory", "--from", c["ck"], "--kn", "1"], "--kn"),
    _opt("theory-from-with-ratio", lambda c: ["theory", "--from", c["ck"], "--gamma-over-eps",
                                              "-0.5"], "--gamma-over-eps"),
    _opt("theory-nothing", lambda c: ["theory"], "--gamma-over-eps"),
    _opt("theory-plot-folder", lambda c: ["theory", "--gamma-over-eps", "-0.5", "--plot",
                                          c["folder"]], path="folder"),
    # bench
    *[_opt(f"bench-md-{opt[2:]}-{label}", (lambda c, o=opt, v=value: ["bench", "md", o, v]), opt)
      for opt, values in (("--n", ("0", "-5", "x")), ("--steps", ("0",)), ("--threads", ("0",)),
                          ("--repeats", ("0",)))
      for label, value in ((v.replace("-", "minus"), v) for v in values)],
    *[_opt(f"bench-scale-{opt[2:]}-0", (lambda c, o=opt: ["bench", "scale", o, "0"]), opt)
      for opt in ("--n", "--steps", "--threads", "--pairs")],
    _opt("bench-md-kernels-fast", lambda c: ["bench", "md", "--kernels", "fast"], "--kernels"),
    _opt("bench-scale-kernels-fast", lambda c: ["bench", "scale", "--kernels", "fast"],
         "--kernels"),
    _opt("bench-stability-n-1", lambda c: ["bench", "stability", "--n", "1"], "--n"),
    _opt("bench-stability-steps-0", lambda c: ["bench", "stability", "--steps", "0"], "--steps"),
    _opt("bench-accuracy-n-5", lambda c: ["bench", "accuracy", "--n", "5"], "--n"),
    _opt("bench-accuracy-seed-negative", lambda c: ["bench", "accuracy", "--seed", "-1"], "--seed"),
    _opt("bench-skip-n-1", lambda c: ["bench", "skip", "--n", "1"], "--n"),
    _opt("bench-skip-repeats-0", lambda c: ["bench", "skip", "--repeats", "0"], "--repeats"),
    _opt("bench-unknown", lambda c: ["bench", "nosuchbench"], "nosuchbench"),
    # sweep
    _opt("sweep-workers-0", lambda c: ["sweep", c["exp"], "--workers", "0"], "--workers"),
    _opt("sweep-workers-negative", lambda c: ["sweep", c["exp"], "--workers", "-1"], "--workers"),
    _opt("sweep-workers-and-scheduler",
         lambda c: ["sweep", c["exp"], "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
         "--workers"),
    _opt("sweep-file-missing", lambda c: ["sweep", c["missing"]], path="missing"),
    _opt("sweep-file-folder", lambda c: ["sweep", c["folder"]], path="folder"),
    _opt("sweep-file-is-an-experiment", lambda c: ["sweep", c["exp"], "--workers", "1"], path="exp"),
    # report
    _opt("report-folder-missing", lambda c: ["report", c["missing"]], path="missing"),
    _opt("report-folder-is-a-file", lambda c: ["report", c["file"]], path="file"),
    _opt("report-folder-without-runs", lambda c: ["report", c["folder"]], path="folder"),
    _opt("report-out-is-a-file", lambda c: ["report", c["finished"], "--out", c["file"]], path="file"),
    _opt("report-claims-doc-folder",
         lambda c: ["report", c["finished"], "--claims-doc", c["folder"]], path="folder"),
    # the app
    _opt("unknown-command", lambda c: ["nosuchcommand"], "nosuchcommand"),
]


@pytest.mark.parametrize("case", OPTION_CASES, ids=[c.id for c in OPTION_CASES])
def test_malformed_option_is_refused(cli, tmp_path, finished, monkeypatch, guarded, case):
    monkeypatch.chdir(tmp_path)
    ctx = _ctx(tmp_path, finished)
    before = folder_bytes(finished)
    result = cli(*case.args(ctx))
    names = tuple(n.lower() for n in case.names)
    problems = refusal_problems(result, names=()) if not isinstance(result.exception, Ran) else [
        "[accepted: the command ran]"]
    line = " ".join(faults.outcome(result).error_lines()).lower()
    problems += [f"[{n} not named]" for n in names if n not in line]
    if case.path_named is not None and str(ctx[case.path_named]).lower() not in line:
        problems.append("[path not named]")
    assert not problems, " ".join(problems) + "\n" + faults.describe(result)
    assert folder_bytes(finished) == before, "[checkpoint damaged]"


# -- paths: symbolic-link loops, devices, /proc -----------------------------------------------------

PATH_CASES = ["experiment-symlink-to-folder", "checkpoint-symlink-to-folder",
              "export-output-is-the-checkpoint", "run-output-is-the-experiment",
              "import-output-is-the-data-file"]


@pytest.mark.parametrize("case", PATH_CASES)
def test_malformed_path_is_refused_and_touches_nothing(cli, tmp_path, finished, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    ctx = _ctx(tmp_path, finished)
    work = tmp_path / "work"
    shutil.copytree(finished, work)
    link = tmp_path / "link"
    if case == "experiment-symlink-to-folder":
        os.symlink(ctx["folder"], link)
        args, named = ["validate", link], link
    elif case == "checkpoint-symlink-to-folder":
        os.symlink(ctx["folder"], link)
        args, named = ["inspect", link], link
    elif case == "export-output-is-the-checkpoint":
        args, named = ["export", work / "1-compress.h5", work / "1-compress.h5", "--format", "xyz"], \
            work / "1-compress.h5"
    elif case == "run-output-is-the-experiment":
        args, named = ["run", ctx["exp"], "-o", ctx["exp"]], ctx["exp"]
    else:
        data = tmp_path / "packing.data"
        shutil.copy(ctx["data"], data)
        args, named = ["import", data, data], data
    before = folder_bytes(tmp_path)
    result = cli(*args)
    assert_refused(result, file=named)
    assert folder_bytes(tmp_path) == before, "[files changed]"


# -- FIFOs: every command that reads or writes a named file, in a subprocess with a timeout ---------

FIFO_TIMEOUT = 10.0  # a refusal needs no reading: well under this even on a loaded 2-core machine

FIFO_CASES = {
    "validate-experiment": lambda c: (["validate", c["fifo"]], c["fifo"]),
    "run-experiment": lambda c: (["run", c["fifo"]], c["fifo"]),
    "inspect-checkpoint": lambda c: (["inspect", c["fifo"]], c["fifo"]),
    "probe-checkpoint": lambda c: (["probe", "--mode", "deps", "--method", "fabric", c["fifo"]],
                                   c["fifo"]),
    "export-checkpoint": lambda c: (["export", c["fifo"], c["tmp"] / "out.xyz"], c["fifo"]),
    "theory-from-checkpoint": lambda c: (["theory", "--from", c["fifo"]], c["fifo"]),
    "sweep-file": lambda c: (["sweep", c["fifo"], "--workers", "1"], c["fifo"]),
    "sweep-base": lambda c: (["sweep", c["sweep"], "--workers", "1"], c["fifo"]),
    "import-data": lambda c: (["import", c["fifo"], c["tmp"] / "imported.h5"], c["fifo"]),
    "run-output": lambda c: (["run", c["exp"], "-o", c["fifo"]], c["fifo"]),
    "export-output": lambda c: (["export", c["ck"], c["fifo"], "--format", "xyz"], c["fifo"]),
}


@pytest.fixture(scope="module")
def fifo_outcomes(tmp_path_factory, finished) -> dict[str, tuple]:
    """Every FIFO case at once, each in its own subprocess and folder, killed after
    FIFO_TIMEOUT s: the whole set costs one timeout even when every command hangs."""
    root = tmp_path_factory.mktemp("fifos")
    procs = {}
    for name, make in FIFO_CASES.items():
        tmp = root / name
        tmp.mkdir()
        fifo = tmp / "named.pipe"
        os.mkfifo(fifo)
        exp = tmp / "exp.toml"
        exp.write_text(render(base_document(tmp / "out")))
        sweep = tmp / "sweep.toml"
        sweep.write_text(f'base = "{fifo.name}"\noutput = "members"\n')
        ck = tmp / "1-compress.h5"
        shutil.copy(finished / "1-compress.h5", ck)
        ctx = {"fifo": fifo, "exp": exp, "sweep": sweep, "ck": ck, "tmp": tmp,
               "finished": finished}
        args, named = make(ctx)
        t0 = time.monotonic()
        procs[name] = (faults.start(args, cwd=tmp), t0, named, tmp)
    out = {}
    for name, (proc, t0, named, tmp) in procs.items():
        out[name] = (faults.finish(proc, FIFO_TIMEOUT, t0), named, tmp)
    return out


@pytest.mark.parametrize("case", list(FIFO_CASES))
def test_malformed_fifo_is_refused_quickly(fifo_outcomes, case):
    o, named, _ = fifo_outcomes[case]
    assert_refused(o, file=named)
    assert o.seconds < FIFO_TIMEOUT


# -- numerics: valid inputs whose run fails say so in one line, never "P = inf" ---------------------

def numerics_experiment(tmp_path: Path, stages, **tables) -> Path:
    doc = {"system": {"n": 20, "seed": 1, "radii": dict(BIDISPERSE), **tables.get("system", {})},
           "contact": {"kn": 1.0, "kt": 0.5, "mu": 1.0, **tables.get("contact", {})},
           "run": {"output": str(tmp_path / "out")},
           "stages": stages}
    path = tmp_path / "exp.toml"
    path.write_text(render(doc))
    return path


FRICTIONAL_PATH = [{"type": "generate"}, {"type": "compress", "eps_v": -0.004, "d_eps": 0.002}]


def _no_infinite_numbers(result):
    bad = [line for line in faults.outcome(result).lines
           if re.search(r"(?<![A-Za-z_])[-+]?inf\b|\bnan\b", line, re.IGNORECASE)]
    assert not bad, f"[non-finite number in a message] {bad}"


@pytest.mark.parametrize("contact", [{"kt": 10.0}, {"gamma_n": 100.0}],
                         ids=["kt=10kn", "gamma_n=100"])
def test_numerics_hard_contact_laws_never_print_infinite_pressures(cli, tmp_path, contact):
    exp = numerics_experiment(tmp_path, FRICTIONAL_PATH, contact=contact)
    result = cli("run", exp)
    faults.assert_no_traceback(result)
    _no_infinite_numbers(result)
    if result.exit_code != 0:
        # refused (2) or failed numerically (3): the reason in one error line
        assert result.exit_code in (2, 3), faults.tagged(f"[exit {result.exit_code}]", result)
        assert len(faults.outcome(result).error_lines()) == 1, faults.tagged(
            "[not one error line]", result)


def test_numerics_damping_above_the_time_step_bound_is_refused_by_validate(cli, tmp_path):
    """gamma_n = 1000 makes every time step of the engine unstable whatever the seed: the bound
    is set by the file alone (kn, kt, gamma_n, gamma_t, the smallest mass from the radii and the
    density), so the file is bad input (exit 2, from validate already), like a negative kn."""
    exp = numerics_experiment(tmp_path, FRICTIONAL_PATH, contact={"gamma_n": 1000.0})
    assert_refused(cli("validate", exp), file=exp, key="contact.gamma_n", reason=r"bound")
    result = cli("run", exp, "-q")
    assert_refused(result, file=exp, key="contact.gamma_n", reason=r"bound")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").glob("*.h5"))


def _rigidity_bound(frictional: bool, n_nonrattlers: int) -> float:
    """Smallest mean contact number of a rigid packing of n' non-rattlers in a periodic box: 3
    (2D, frictional) or 4 (frictionless), minus the periodic correction (4/n', a little more
    generous than d(n' - 1) + 1 contacts)."""
    return (3.0 if frictional else 4.0) - 4.0 / max(n_nonrattlers, 1)


@pytest.mark.parametrize("generate", [{"type": "generate"}, dict(GENERATE)],
                         ids=["frictional-compress", "frictionless-quench"])
def test_numerics_a_packing_that_cannot_jam_is_not_called_jammed(cli, tmp_path, generate):
    exp = numerics_experiment(tmp_path, [generate], contact={"kn": 1e6},
                              system={"density": 1e-6})
    result = cli("run", exp, "-q")
    faults.assert_no_traceback(result)
    if result.exit_code == 0:
        from granular_cli.checkpoint import load_checkpoint

        jam = load_checkpoint(tmp_path / "out" / "0-generate.h5").analysis["jamming"]
        n_nr = 20 - int(jam["rattlers"])
        frictional = bool(jam.get("jammed_with_friction", generate.get("mu", 1.0) > 0))
        bound = _rigidity_bound(frictional, n_nr)
        assert n_nr > 0 and jam["z_nonrattler"] >= bound, (
            f"[accepted as jammed below the rigidity bound] z_nonrattler = "
            f"{jam['z_nonrattler']:.3f} < {bound:.3f} ({n_nr} non-rattlers)")
    else:
        line = assert_refused(result, code=result.exit_code if result.exit_code in (2, 3) else 3)
        assert re.search(r"\bz\b|rigid|isostatic|contact", line), f"[no reason] {line}"


def test_malformed_output_empty_is_refused_and_writes_nothing_in_the_cwd(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    doc = base_document("")
    path = tmp_path / "exp.toml"
    path.write_text(render(doc))
    for command in ("validate", "run"):
        assert_refused(cli(command, path), file=path, key="run.output")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["exp.toml"]


# -- valid but hard inputs: whatever validate accepts ends cleanly (0, or 2/3 with one line) -----------

def _extreme(name, *, system=None, contact=None, stages=None, slow=False):
    marks = [pytest.mark.slow] if slow else []
    return pytest.param(name, system or {}, contact or {},
                        stages or [dict(GENERATE), {"type": "compress", "eps_v": -0.004,
                                                    "d_eps": 0.002}], marks=marks, id=name)


def _path(**compress):
    return [dict(GENERATE), {"type": "compress", "eps_v": -0.004, "d_eps": 0.002, **compress}]


VALID_EXTREMES = [
    _extreme("n=2", system={"n": 2}),
    _extreme("max_trials=1", stages=[{**GENERATE, "max_trials": 1}]),
    _extreme("frictionless-law", contact={"kt": 0.0}, stages=FRICTIONAL_PATH),
    _extreme("thin-box", system={"n": 10, "aspect": 30.0}, slow=True),
    _extreme("monodisperse", system={"radii": {**BIDISPERSE, "size_ratio": 1.0}}, slow=True),
    _extreme("no-small-disks", system={"radii": {**BIDISPERSE, "fraction_small": 0.0}},
             slow=True),
    _extreme("fire-bound-100", stages=[{**GENERATE, "max_iter": 100}], slow=True),
    _extreme("one-huge-compression-step", stages=_path(eps_v=-0.5, d_eps=0.5), slow=True),
    _extreme("expansion", stages=_path(eps_v=0.2, d_eps=0.1), slow=True),
    _extreme("large-shear", stages=[dict(GENERATE), {"type": "shear", "gamma": 1.0,
                                                     "d_gamma": 0.5}], slow=True),
    _extreme("density=1e-100", system={"density": 1e-100}, slow=True),
    _extreme("kn=1e100", contact={"kn": 1e100}, slow=True),
    _extreme("kn=1e-100", contact={"kn": 1e-100}, slow=True),
    _extreme("points-outside-the-path",
             stages=[dict(GENERATE), {"type": "compress", "eps_v": -0.004, "d_eps": 0.002,
                                      "snapshot_at": [5.0]},
                     {"type": "probe", "methods": ["fabric"], "at": [-1000.0]}], slow=True),
]


@pytest.mark.parametrize("name, system, contact, stages", VALID_EXTREMES)
def test_numerics_valid_extremes_end_cleanly(tmp_path, name, system, contact, stages):
    exp = numerics_experiment(tmp_path, stages, system=system, contact=contact)
    assert faults.invoke("validate", exp).exit_code == 0, "the input is meant to be valid"
    o = faults.granmod("run", exp, timeout=300)
    faults.assert_no_traceback(o)
    assert not o.timed_out, "[hung: killed after 300 s]\n" + faults.describe(o)
    assert o.code in (0, 2, 3), f"[exit {o.code}]\n" + faults.describe(o)
    if o.code != 0:
        assert len(o.error_lines()) == 1, "[not one error line]\n" + faults.describe(o)
    _no_infinite_numbers(o)
