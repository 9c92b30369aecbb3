"""Loading a report's input: the checkpoints of a run folder or of an ensemble of run folders,
sorted into the paths of each run.

Input is a run folder (``<k>-<type>.h5`` checkpoints of one experiment), an ensemble folder
whose subfolders are runs of the same protocol with different seeds, or a study: the output
folder of ``granmod sweep``, whose member folders ``<point>__seed=<s>`` (``seed=<s>`` for a
sweep without overrides) hold several parameter points, each an ensemble (``study.load_study``).
Stages are recognised by their type and their strain, never by index:

* a ``compress`` stage whose recorded path has gamma = 0 is part of *the isotropic compression*
  (the compress stages are merged into one path ordered by -eps_v);
* a ``shear`` stage at constant eps_v is *the shear branch at that eps_v* (the paper's are
  eps_v = -0.04 and -0.09);
* a ``shear`` stage in mode ``simple`` (the tilted cell, gamma_xy grows; at constant volume or
  pressure) is a *simple-shear path* (``SimplePath``): its stored states, the state it started
  from (its source stage's end state) and the table of a probe of it;
* a ``probe`` stage's table belongs to the stage it probed: its ``source`` param, else the stage
  before it. A shear branch also gets the compression probe row at its eps_v as gamma = 0.

``load_runs(folder) -> Runs`` does all of it; ``Runs`` is what claims, figures and the markdown
take. Every structure here is a plain dataclass of arrays, so tests build them by hand.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CheckpointError, InputError

CHECKPOINT_NAME = re.compile(r"^(\d+)-([A-Za-z0-9_]+?)(\.partial)?\.h5$")
# A sweep member's folder: "<point>__seed=<s>", or "seed=<s>" for the point without overrides
MEMBER_NAME = re.compile(r"^(?:(?P<point>.+)__)?seed=(?P<seed>\d+)$")
BASE_POINT = "base"

# A recorded strain within this of another is the same strain (the series store logarithmic
# strains computed from the box, exact to ~1e-15).
STRAIN_TOL = 1e-6
PAPER_EPS = (-0.04, -0.09)
PAPER_EPS_TOL = 0.005  # a shear branch this close to a paper eps_v is that branch


# -- checkpoints ----------------------------------------------------------------------------------

@dataclass
class StageData:
    """One checkpoint of a run (a final one, or the in-progress one of an unfinished stage)."""

    index: int
    type: str
    path: Path
    partial: bool
    params: dict
    series: dict
    analysis: dict
    progress: dict
    law: object
    state: object
    experiment_toml: str = ""


@dataclass
class Member:
    """The checkpoints of one run folder; ``skipped`` lists the files that could not be read."""

    name: str
    folder: Path
    stages: dict[int, StageData]
    skipped: list[str] = field(default_factory=list)

    def planned_stages(self) -> list[tuple[int, str]]:
        """``[(k, type)]`` of the experiment file stored in the member's checkpoints."""
        text = next((st.experiment_toml for st in self.stages.values() if st.experiment_toml), "")
        try:
            stages = tomllib.loads(text).get("stages", []) if text else []
        except tomllib.TOMLDecodeError:
            stages = []
        return [(k, str(s.get("type", "?"))) for k, s in enumerate(stages)]


def checkpoint_files(folder: Path) -> dict[int, tuple[str, Path, bool]]:
    """``{k: (type, path, partial)}`` of the checkpoints in a folder (a final checkpoint wins over
    a leftover in-progress one of the same stage)."""
    found: dict[int, tuple[str, Path, bool]] = {}
    for path in sorted(folder.iterdir()):
        m = CHECKPOINT_NAME.match(path.name)
        if not m or not path.is_file():
            continue
        k, kind, partial = int(m.group(1)), m.group(2), m.group(3) is not None
        if k not in found or found[k][2] and not partial:
            found[k] = (kind, path, partial)
    return found


def load_member(folder: Path, name: str) -> Member:
    """Every readable checkpoint of a run folder (InputError if there is none)."""
    from ..checkpoint import load_checkpoint  # h5py: only when a report reads checkpoints

    stages, skipped = {}, []
    for k, (kind, path, partial) in sorted(checkpoint_files(folder).items()):
        try:
            ck = load_checkpoint(path)
        except CheckpointError as exc:
            skipped.append(str(exc))
            continue
        stages[k] = StageData(k, str(ck.attrs.get("stage", kind)), path, partial, ck.params,
                              ck.series, ck.analysis, ck.progress, ck.law, ck.state,
                              str(ck.attrs.get("experiment_toml", "")))
    if not stages:
        raise InputError(skipped[0] if skipped else f"{folder}: no readable checkpoints")
    return Member(name, folder, stages, skipped)


def member_point(name: str) -> tuple[str, int] | None:
    """(point, seed) of a sweep member's folder name, None for another name."""
    m = MEMBER_NAME.match(name)
    if not m:
        return None
    return m.group("point") or BASE_POINT, int(m.group("seed"))


def run_folders(folder: Path) -> list[Path]:
    """The subfolders of ``folder`` that hold checkpoints, sorted by name."""
    return sorted(d for d in folder.iterdir() if d.is_dir() and checkpoint_files(d))


def _existing_folder(folder) -> Path:
    folder = Path(folder)
    if not folder.exists():
        raise InputError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder (give the output folder of a run, or a folder "
                         "of runs)")
    return folder


def folder_kind(folder) -> str:
    """"run", "ensemble" or "study" (sweep members of more than one point); InputError when the
    folder holds no checkpoints."""
    folder = _existing_folder(folder)
    if checkpoint_files(folder):
        return "run"
    subs = run_folders(folder)
    if not subs:
        raise InputError(f"{folder}: no checkpoints (<k>-<type>.h5) in it or in its subfolders")
    points = {member_point(d.name) and member_point(d.name)[0] for d in subs}
    return "study" if len(points) > 1 and None not in points else "ensemble"


def find_members(folder) -> tuple[list[Member], str]:
    """The run(s) in ``folder``: ``([member], "run")`` or ``(members, "ensemble")`` (every run
    subfolder; ``study.load_study`` sorts a study's members into points)."""
    folder = _existing_folder(folder)
    if checkpoint_files(folder):
        return [load_member(folder, folder.name)], "run"
    subs = run_folders(folder)
    if subs:
        return [load_member(d, d.name) for d in subs], "ensemble"
    raise InputError(f"{folder}: no checkpoints (<k>-<type>.h5) in it or in its subfolders")


# -- the paths of one run -------------------------------------------------------------------------

@dataclass
class Branch:
    """One quasi-static path of a run: the isotropic compression, or a shear at fixed eps_v.

    ``series`` holds the recorded steps (1D arrays ``[k]``, ordered along the path: by -eps_v for
    the compression, by gamma for a shear), ``probe`` the probed points (same layout; None without
    a probe stage), ``snapshots`` the stored states (shear), ``stages`` the stage indices merged
    into it, ``probe_stages`` those of its probes and ``partial`` whether one is still running."""

    key: str
    kind: str
    eps_v: float | None
    series: dict
    probe: dict | None = None
    snapshots: dict = field(default_factory=dict)
    stages: list[int] = field(default_factory=list)
    probe_stages: list[int] = field(default_factory=list)
    partial: bool = False


@dataclass
class SimplePath:
    """A simple-shear stage of a run: ``states`` ``[(step, State)]`` along the path (the source
    stage's end state as step 0, the stored snapshots, the end state), ``probe`` the table of a
    probe stage of it (None without one), ``law`` its contact law."""

    stage: int
    series: dict
    states: list
    law: object
    probe: dict | None = None
    partial: bool = False


@dataclass
class RunData:
    """What a report needs of one run: its branches, contact law and reference packing.

    ``jamming`` and ``gaps`` are the generate stage's analysis (``phi_J``, ``P``, ``z``,
    ``z_nonrattler``, ``rattlers``; the gap distribution), ``generate_params`` its parameters."""

    member: Member
    compression: Branch | None
    shears: dict[str, Branch]
    kn: float
    kt: float
    gaps: dict | None = None
    jamming: dict | None = None
    generate_params: dict | None = None
    reference_radii: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)
    mu: float = float("nan")  # the contact law's friction of the strained states
    simple_shears: list[SimplePath] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.member.name

    @property
    def seed(self) -> int | None:
        """The seed of a sweep member (from its folder name), else None."""
        found = member_point(self.member.name)
        return found[1] if found else None

    @property
    def mu_generation(self) -> float | None:
        """The friction the reference was jammed with (generate's record, else its mu)."""
        recorded = (self.jamming or {}).get("mu_generation")
        if recorded is not None:
            return float(recorded)
        mu = (self.generate_params or {}).get("mu")
        return float(mu) if mu is not None else None


def _concat(tables: list[dict], order_key, dedupe_key: str | None = None) -> dict:
    """Concatenate column tables (union of the 1D columns, NaN where a table lacks one), ordered
    by ``order_key(table) -> array``; rows whose ``dedupe_key`` repeats the previous are dropped."""
    tables = [t for t in tables if t]
    if not tables:
        return {}
    keys = []
    for t in tables:
        keys += [k for k, v in t.items() if np.ndim(v) == 1 and k not in keys]
    lengths = [len(next(iter(v for v in t.values() if np.ndim(v) == 1))) for t in tables]
    out = {k: np.concatenate([np.asarray(t[k], float) if k in t else np.full(n, np.nan)
                              for t, n in zip(tables, lengths)]) for k in keys}
    order = np.argsort(order_key(out), kind="stable")
    out = {k: v[order] for k, v in out.items()}
    if dedupe_key and len(out.get(dedupe_key, [])) > 1:
        x = out[dedupe_key]
        keep = np.concatenate([[True], np.abs(np.diff(x)) > STRAIN_TOL])
        out = {k: v[keep] for k, v in out.items()}
    return out


def _is_compression(s: dict) -> bool:
    return bool(np.all(np.abs(s["gamma"]) < STRAIN_TOL) and np.ptp(s["eps_v"]) > STRAIN_TOL)


def _is_shear(s: dict) -> bool:
    return bool(np.ptp(s["eps_v"]) < STRAIN_TOL and np.ptp(s["gamma"]) > STRAIN_TOL)


def branch_key(eps_v: float) -> str:
    return f"shear {eps_v:.4g}"


def paper_branch(eps_v: float | None) -> float | None:
    """The paper's eps_v (-0.04 or -0.09) this shear branch stands for, or None."""
    if eps_v is None:
        return None
    for e in PAPER_EPS:
        if abs(eps_v - e) <= PAPER_EPS_TOL:
            return e
    return None


def run_data(member: Member) -> RunData:
    """Sort the checkpoints of a run into the compression, the shear branches and their probes."""
    notes = []
    compress, shears, probes, simple = [], {}, {}, []
    law = next(iter(member.stages.values())).law
    for k, st in sorted(member.stages.items()):
        if "probe" in st.analysis and isinstance(st.analysis["probe"], dict):
            src = st.params.get("source")
            src = k - 1 if src is None else int(src)
            probes.setdefault(src, []).append((k, st.analysis["probe"]))
        s = st.series
        if "eps_v" not in s or "gamma" not in s or len(s["eps_v"]) == 0:
            continue
        if st.type == "shear" and st.params.get("mode") == "simple":
            simple.append(st)
        elif st.type == "compress" and _is_compression(s):
            compress.append(st)
        elif st.type == "shear" and _is_shear(s):
            shears.setdefault(branch_key(float(np.mean(s["eps_v"]))), []).append(st)
        elif st.type in ("compress", "shear"):
            notes.append(f"{member.name}: stage {k} ({st.type}) is neither an isotropic "
                         "compression (gamma = 0) nor a shear at constant eps_v: not used")

    def probe_tables(stages):
        rows = [(k, t) for st in stages for k, t in probes.get(st.index, [])]
        return [t for _, t in rows], [k for k, _ in rows]

    compression = None
    if compress:
        tables, pk = probe_tables(compress)
        series = _concat([st.series for st in compress], lambda t: -t["eps_v"], "eps_v")
        probe = _concat(tables, lambda t: -t["eps_v"], "eps_v") if tables else None
        compression = Branch("compression", "compress", None, series, probe or None, {},
                             [st.index for st in compress], pk, any(st.partial for st in compress))

    branches = {}
    for key, stages in shears.items():
        eps = float(np.mean(np.concatenate([st.series["eps_v"] for st in stages])))
        tables, pk = probe_tables(stages)
        if tables and compression is not None and compression.probe:
            cp = compression.probe
            at = np.flatnonzero((np.abs(cp["eps_v"] - eps) < STRAIN_TOL)
                                & (np.abs(cp["gamma"]) < STRAIN_TOL))
            if len(at):
                tables = [{k: v[at[:1]] for k, v in cp.items()}] + tables
        series = _concat([st.series for st in stages], lambda t: t["gamma"], "gamma")
        probe = _concat(tables, lambda t: t["gamma"], "gamma") if tables else None
        snaps = {}
        for st in stages:
            snaps.update((f"{st.index}:{name}", d)
                         for name, d in (st.analysis.get("snapshots") or {}).items())
        branches[key] = Branch(key, "shear", eps, series, probe or None, snaps,
                               [st.index for st in stages], pk, any(st.partial for st in stages))
    branches = dict(sorted(branches.items(), key=lambda kv: -kv[1].eps_v))

    simple_paths = [_simple_path(member, st, probes) for st in simple]

    gen = next((st for st in member.stages.values() if st.type == "generate"), None)
    gaps = gen.analysis.get("gap_distribution") if gen is not None else None
    jam = gen.analysis.get("jamming") if gen is not None else None
    return RunData(member, compression, branches, float(law.kn),
                   float(law.kt) if getattr(law, "frictional", True) else 0.0,
                   gaps if isinstance(gaps, dict) else None, jam if isinstance(jam, dict) else None,
                   gen.params if gen is not None else None,
                   np.asarray(gen.state.radii) if gen is not None else None, notes,
                   float(getattr(law, "mu", float("nan"))), simple_paths)


def _simple_path(member: Member, st: StageData, probes: dict) -> SimplePath:
    """A simple-shear stage with its start (the source stage's end state), its snapshots by
    step and its end state, and the last probe table of it."""
    from ..checkpoint import snapshot_from_dict

    src = st.params.get("source")
    src = st.index - 1 if src is None else int(src)
    states = []
    if src in member.stages:
        states.append((0, member.stages[src].state))
    for key, d in sorted((st.analysis.get("snapshots") or {}).items()):
        states.append((int(key), snapshot_from_dict(d)))
    steps = len(st.series.get("eps_v", [])) - 1
    if not states or not np.array_equal(states[-1][1].positions, st.state.positions):
        states.append((max(steps, states[-1][0] + 1 if states else 0), st.state))
    tables = probes.get(st.index, [])
    return SimplePath(st.index, st.series, states, st.law,
                      tables[-1][1] if tables else None, st.partial)


# -- the runs of a report -------------------------------------------------------------------------

@dataclass
class Runs:
    """The runs of a report folder: one run (``kind`` "run") or the members of an ensemble.

    Claims, figures and the markdown read only this. For an ensemble every quantity is computed
    per member and then averaged over the members."""

    folder: Path
    runs: list[RunData]
    kind: str = "run"
    point: str = ""  # the sweep point these runs are the seeds of (a study's part)

    @property
    def ensemble(self) -> bool:
        return len(self.runs) > 1

    @property
    def members(self) -> list[Member]:
        return [r.member for r in self.runs]

    def branches(self, key: str) -> list[Branch]:
        """The branch ``key`` ("compression" or a shear key) of every run that has it."""
        if key == "compression":
            return [r.compression for r in self.runs if r.compression is not None]
        return [r.shears[key] for r in self.runs if key in r.shears]

    def shear_keys(self) -> list[str]:
        """Keys of the shear branches of any run, least compressed first."""
        keys = {}
        for r in self.runs:
            for k, b in r.shears.items():
                keys.setdefault(k, b.eps_v)
        return [k for k, _ in sorted(keys.items(), key=lambda kv: -kv[1])]

    def shear_eps(self, key: str) -> float:
        """eps_v of a shear branch (of its first run)."""
        return self.branches(key)[0].eps_v

    def reach(self) -> float:
        """The largest -eps_v any run's compression reaches (0 without a compression)."""
        return max((float(-b.series["eps_v"].min()) for b in self.branches("compression")),
                   default=0.0)

    @property
    def theory_GE(self) -> float:
        """The first-order G/E = (1 + kt/kn)/2 (Eq. anisotropic_case)."""
        r = self.runs[0]
        return 0.5 * (1.0 + r.kt / r.kn)


def load_runs(folder) -> Runs:
    """Load the run or ensemble in ``folder`` (InputError when there is nothing to read)."""
    members, kind = find_members(folder)
    points = {member_point(m.name) and member_point(m.name)[0] for m in members}
    point = points.pop() if len(points) == 1 and None not in points else ""
    return Runs(Path(folder), [run_data(m) for m in members], kind, point)
