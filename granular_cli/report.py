"""``granmod report``: the paper's figures and a claims table from the checkpoints of a run or of
an ensemble of runs (issue 8).

Input is either a run folder (``<k>-<type>.h5`` checkpoints of one experiment) or an ensemble
folder whose subfolders are runs of the same protocol with different seeds. Stages are recognised
by their type and their strain, never by index:

* a ``compress`` stage whose recorded path has gamma = 0 is part of *the isotropic compression*
  (the compress stages are merged into one path ordered by -eps_v);
* a ``shear`` stage at constant eps_v is *the shear branch at that eps_v* (the paper's are
  eps_v = -0.04 and -0.09);
* a ``probe`` stage's table belongs to the stage it probed: its ``source`` param, else the stage
  before it. A shear branch also gets the compression probe row at its eps_v as gamma = 0.

For an ensemble every quantity is computed per member and then averaged over the members, with
the standard error of the mean (SEM) as error bar; series of different lengths are truncated to
the shortest (and the report says so). For a single run the error bars are the method's own
uncertainty (incremental tests: |forward - backward| difference quotient; contact histograms:
Poisson) and the claims' errors the spread over the points used.

The work is done by ``Report(folder).compute()``; ``write_report`` writes the figures (PNG and
PDF), ``report.md`` and, optionally, the claims document.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import __version__
from .checkpoint import load_checkpoint
from .errors import CheckpointError, InputError

CHECKPOINT_NAME = re.compile(r"^(\d+)-([A-Za-z0-9_]+?)(\.partial)?\.h5$")

# A recorded strain within this of another is the same strain (the series store logarithmic
# strains computed from the box, exact to ~1e-15).
STRAIN_TOL = 1e-6
PAPER_EPS = (-0.04, -0.09)
PAPER_EPS_TOL = 0.005  # a shear branch this close to a paper eps_v is that branch
COMPRESSED = 0.04  # the paper's "-eps_v >= 0.04", where the moduli are compared
NEAR_JAMMING = 0.005  # the least compressed probe point of the paper's protocol
# An incremental probe whose forward and backward difference quotients differ by more than this
# fraction of the fabric bulk modulus (the natural modulus scale) has triggered a rearrangement in
# one direction: the point is not elastic and is left out of the plots, fits and averages.
PLASTIC_EVENT_FRACTION = 0.1
ELASTIC_LIMIT = 1.0  # -gamma/eps_v below which the paper speaks of an elastic response
INITIAL_RANGE = 0.25  # the initial slope of -tau(gamma) is fitted over -gamma/eps_v <= this
TAU_EXPONENT = 1.7  # the paper's scaling of the shear stress, |eps_v|^1.7
P_ALPHA_AT = (0.3, 0.6, 0.9, 1.5)  # -gamma/eps_v of the states whose P(alpha) is shown
P_ALPHA_BINS = 9  # bins of 10 degrees on [0, 90] (P(alpha) folded by its biaxial symmetry)

# Thresholds of the verdicts (holds, partly); beyond the second: does not hold.
GE_TOL = (0.03, 0.075)  # |G/E - (1 + kt/kn)/2|
SOFTENING_PAPER = 0.8  # "about 20% smaller"
SOFTENING_TOL = (0.1, 0.2)  # |M2/M1 - 0.8|
FABRIC_TOL = (0.05, 0.10)  # relative deviation of method 1 per z phi from the theory
CONSTANT_TOL = (0.10, 0.20)  # relative change over the range, from a linear fit
SIGNIFICANT = 3.0  # a change counts when it exceeds this many errors
SATURATED = 0.2  # late slope / initial slope of -tau(gamma) below this: saturated
SLOPE_FACTOR_PAPER = 7.0
SLOPE_FACTOR_TOL = (1.5, 3.0)  # theory/fit within this factor of 7
LINEAR_R2 = 0.9
MIN_FIT_POINTS = 3  # a line through two points says nothing about linearity

METHODS = ("fabric", "incremental", "hessian")
METHOD_LABEL = {"fabric": "method 1 (fabric)", "incremental": "method 2 (incremental)",
                "hessian": "method 3 (Hessian)"}
HOLDS, PARTLY, FAILS, NOT_MEASURED = "holds", "partly", "does not hold", "not measured"


# -- loading ------------------------------------------------------------------------------------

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
    """Every readable checkpoint of a run folder."""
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


def find_members(folder) -> tuple[list[Member], str]:
    """The run(s) in ``folder``: ``([member], "run")`` or ``(members, "ensemble")``."""
    folder = Path(folder)
    if not folder.exists():
        raise InputError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder (give the output folder of a run, or a folder "
                         "of runs)")
    if checkpoint_files(folder):
        return [load_member(folder, folder.name)], "run"
    subs = sorted(d for d in folder.iterdir() if d.is_dir() and checkpoint_files(d))
    if subs:
        return [load_member(d, d.name) for d in subs], "ensemble"
    raise InputError(f"{folder}: no checkpoints (<k>-<type>.h5) in it or in its subfolders")


# -- the paths of one run -----------------------------------------------------------------------

@dataclass
class Branch:
    """One quasi-static path of a run: the isotropic compression, or a shear at fixed eps_v.

    ``series`` holds the recorded steps (1D arrays, ordered along the path), ``probe`` the probed
    points (None without a probe stage), ``snapshots`` the stored states (shear), ``stages`` the
    stage indices merged into it and ``partial`` whether one of them is still running."""

    key: str
    kind: str
    eps_v: float | None
    series: dict
    probe: dict | None
    snapshots: dict
    stages: list[int]
    probe_stages: list[int]
    partial: bool


@dataclass
class RunData:
    """What a report needs of one run: its branches, contact law and reference packing."""

    member: Member
    compression: Branch | None
    shears: dict[str, Branch]
    kn: float
    kt: float
    gaps: dict | None
    jamming: dict | None
    generate_params: dict | None
    reference_radii: np.ndarray | None
    notes: list[str]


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
    compress, shears, probes = [], {}, {}
    law = next(iter(member.stages.values())).law
    for k, st in sorted(member.stages.items()):
        if "probe" in st.analysis and isinstance(st.analysis["probe"], dict):
            src = st.params.get("source")
            src = k - 1 if src is None else int(src)
            probes.setdefault(src, []).append((k, st.analysis["probe"]))
        s = st.series
        if "eps_v" not in s or "gamma" not in s or len(s["eps_v"]) == 0:
            continue
        if st.type == "compress" and _is_compression(s):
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

    gen = next((st for st in member.stages.values() if st.type == "generate"), None)
    gaps = gen.analysis.get("gap_distribution") if gen is not None else None
    jam = gen.analysis.get("jamming") if gen is not None else None
    return RunData(member, compression, branches, float(law.kn),
                   float(law.kt) if getattr(law, "frictional", True) else 0.0,
                   gaps if isinstance(gaps, dict) else None, jam if isinstance(jam, dict) else None,
                   gen.params if gen is not None else None,
                   np.asarray(gen.state.radii) if gen is not None else None, notes)


# -- statistics -----------------------------------------------------------------------------------

def mean_sem(arrays) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Elementwise mean, standard error of the mean and member count over ``arrays`` (each
    ``[k]``), NaN-aware, after truncating to the shortest; the last value says whether that
    truncation cut anything. The SEM is ``std(ddof=1) / sqrt(count)`` (NaN where count < 2)."""
    arrays = [np.asarray(a, float) for a in arrays]
    if not arrays:
        raise ValueError("mean_sem needs at least one array")
    n = min(len(a) for a in arrays)
    truncated = any(len(a) != n for a in arrays)
    m = np.stack([a[:n] for a in arrays])
    finite = np.isfinite(m)
    count = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.where(finite, m, 0.0).sum(axis=0)
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        dev = np.where(finite, m - mean, 0.0)
        var = (dev**2).sum(axis=0) / np.maximum(count - 1, 1)
        sem = np.where(count >= 2, np.sqrt(var) / np.sqrt(np.maximum(count, 1)), np.nan)
    return mean, sem, count, truncated


@dataclass
class Fit:
    """Least-squares line ``y = slope x + intercept`` (unweighted) with the slope's standard
    error and R^2."""

    slope: float
    intercept: float
    slope_se: float
    r2: float
    n: int


def fit_line(x, y, through_origin: bool = False) -> Fit | None:
    """Unweighted least-squares line through the finite points (None with fewer than 2, or
    fewer than 1 through the origin)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = len(x)
    dof = n - (1 if through_origin else 2)
    if n < (1 if through_origin else 2):
        return None
    if through_origin:
        sxx = float(np.sum(x * x))
        if sxx == 0:
            return None
        slope, intercept = float(np.sum(x * y)) / sxx, 0.0
        resid = y - slope * x
        se = math.sqrt(float(np.sum(resid**2)) / dof / sxx) if dof > 0 else float("nan")
        ss_tot = float(np.sum(y**2))
    else:
        xm, ym = float(np.mean(x)), float(np.mean(y))
        sxx = float(np.sum((x - xm) ** 2))
        if sxx == 0:
            return None
        slope = float(np.sum((x - xm) * (y - ym))) / sxx
        intercept = ym - slope * xm
        resid = y - slope * x - intercept
        se = math.sqrt(float(np.sum(resid**2)) / dof / sxx) if dof > 0 else float("nan")
        ss_tot = float(np.sum((y - ym) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else float("nan")
    return Fit(slope, intercept, se, r2, n)


@dataclass
class Measure:
    """A number measured on one run (``how``: what its error is) or over an ensemble."""

    value: float
    err: float
    how: str


def combine(measures) -> Measure | None:
    """One run's measure as it is; over members the mean and its SEM."""
    ms = [m for m in measures if m is not None and math.isfinite(m.value)]
    if not ms:
        return None
    if len(measures) == 1 or len(ms) == 1:
        m = ms[0]
        return m if len(measures) == 1 else Measure(m.value, float("nan"),
                                                    f"1 of {len(measures)} members")
    v = np.array([m.value for m in ms])
    return Measure(float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))),
                   f"SEM over {len(v)} members")


def points_measure(values, what: str) -> Measure | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return None
    return Measure(float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else float("nan"),
                   f"std over {len(v)} {what}")


def fmt(value: float | None, err: float | None = None, digits: int = 3,
        max_decimals: int = 8) -> str:
    """``value ± err`` with the error's two significant digits setting the decimals (at most
    ``max_decimals``)."""
    if value is None or not math.isfinite(value):
        return "-"
    if err is None or not math.isfinite(err) or err <= 0:
        return f"{value:.{digits}g}"
    decimals = min(max_decimals, max(0, 1 - int(math.floor(math.log10(err)))))
    if abs(value) >= 1e-3 or value == 0 or decimals <= 6:
        return f"{value:.{decimals}f} ± {err:.{decimals}f}"
    return f"{value:.3g} ± {err:.2g}"


def fmt_pct(m: Measure) -> str:
    """A relative measure in percent, to at most 0.1%."""
    if math.isfinite(m.err) and 100 * m.err < 0.05:
        return f"{100 * m.value:.1f}% (error < 0.05%)"
    return fmt(100 * m.value, 100 * m.err, max_decimals=1) + "%"


# -- per-run quantities ---------------------------------------------------------------------------

def plastic_mask(probe: dict, modulus: str) -> np.ndarray:
    """True where the incremental probe of ``modulus`` had a rearrangement in one direction."""
    d = np.asarray(probe.get(f"incremental_d{modulus}", np.full(len(probe["eps_v"]), np.nan)))
    scale = np.abs(np.asarray(probe.get("fabric_E", np.full(len(d), np.nan))))
    with np.errstate(invalid="ignore"):
        return d > PLASTIC_EVENT_FRACTION * scale


def method_values(probe: dict, method: str, modulus: str) -> tuple[np.ndarray, np.ndarray | None]:
    """A method's modulus at the probed points (NaN where not measured or, for incremental tests,
    where the probe was plastic) and its own uncertainty (incremental tests only)."""
    n = len(probe["eps_v"])
    v = np.array(probe.get(f"{method}_{modulus}", np.full(n, np.nan)), float)
    err = None
    if method == "incremental":
        err = np.array(probe.get(f"incremental_d{modulus}", np.full(n, np.nan)), float)
        bad = plastic_mask(probe, modulus)
        v[bad] = np.nan
        err[bad] = np.nan
    return v, err


def per_zphi(values, z, phi, kn) -> np.ndarray:
    """A modulus per z phi in units of kn / (2 pi): 2 pi M / (kn z phi)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return 2.0 * np.pi * np.asarray(values, float) / (kn * np.asarray(z) * np.asarray(phi))


def linear_change(x, y) -> Measure | None:
    """Relative change of y over the range of x from a linear fit: slope (x_max - x_min) /
    mean(y), with the fit's standard error."""
    f = fit_line(x, y)
    if f is None:
        return None
    x = np.asarray(x, float)[np.isfinite(y)]
    span = float(np.nanmax(x) - np.nanmin(x))
    mean = float(np.nanmean(y))
    return Measure(f.slope * span / mean, abs(f.slope_se * span / mean), "fit s.e.")


def shear_stress_features(branch: Branch) -> dict | None:
    """The shear-stress curve -tau(gamma) of a branch: initial slope (fit over -gamma/eps_v <=
    INITIAL_RANGE, with intercept), plateau (mean over -gamma/eps_v >= ELASTIC_LIMIT), late slope
    (fit over the same) and the crossover x_c where the initial line meets the plateau."""
    s = branch.series
    e = abs(branch.eps_v)
    x = s["gamma"] / e
    y = -s["tau"]
    first = fit_line(s["gamma"][x <= INITIAL_RANGE + 1e-9], y[x <= INITIAL_RANGE + 1e-9])
    if first is None:
        return None
    out = {"slope": first.slope, "slope_se": first.slope_se, "intercept": first.intercept,
           "x_max": float(x.max()), "eps_v": branch.eps_v}
    late = x >= ELASTIC_LIMIT - 1e-9
    if late.sum() >= 2:
        plateau = float(np.mean(y[late]))
        lf = fit_line(s["gamma"][late], y[late])
        out.update(plateau=plateau, plateau_sd=float(np.std(y[late], ddof=1)),
                   late_slope=lf.slope if lf else float("nan"),
                   late_ratio=(lf.slope / first.slope) if lf and first.slope else float("nan"),
                   x_c=(plateau - first.intercept) / (first.slope * e) if first.slope
                   else float("nan"),
                   scaled_plateau=plateau / (e**TAU_EXPONENT))
    return out


def anisotropy_points(branch: Branch, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(-gamma/eps_v, -A/E, its uncertainty) at the probed points of a shear branch."""
    p = branch.probe
    x = -p["gamma"] / p["eps_v"]
    A, dA = method_values(p, method, "A")
    E, dE = method_values(p, method, "E")
    with np.errstate(invalid="ignore", divide="ignore"):
        y = -A / E
        err = (np.sqrt((dA / E) ** 2 + (A * dE / E**2) ** 2) if dA is not None
               else np.full(len(y), np.nan))
    return x, y, err


def elastic_points(runs_branch_points):
    """Pool (x, y) of several branches over 0 <= x <= ELASTIC_LIMIT."""
    xs, ys = [], []
    for x, y in runs_branch_points:
        keep = (x >= -1e-12) & (x <= ELASTIC_LIMIT + 1e-9)
        xs.append(x[keep])
        ys.append(y[keep])
    if not xs:
        return np.array([]), np.array([])
    return np.concatenate(xs), np.concatenate(ys)


def contact_angles(snapshot: dict, law) -> tuple[np.ndarray, float, float, float]:
    """Angles of the force-bearing contacts of a stored state, its z, eps_v and gamma."""
    from .conventions import strain_from_box
    from .pipeline import snapshot_from_dict
    from .simulation import Simulation  # numba: only when contact angles are wanted

    state = snapshot_from_dict(snapshot)
    sim = Simulation(state, law)
    c = sim.contacts()
    bearing = c.fn > 0
    eps_v, gamma = strain_from_box(state.box, state.box_ref)
    return c.angle[bearing], 2.0 * c.count / state.n, eps_v, gamma


def folded_density(alpha: np.ndarray, bins: int = P_ALPHA_BINS):
    """2 pi P(alpha) on [0, pi/2] from contact angles folded by the biaxial symmetry (alpha ->
    -alpha, pi - alpha), with its Poisson error: (centres, density, error)."""
    a = np.abs(np.asarray(alpha, float))
    a = np.where(a > np.pi / 2, np.pi - a, a)
    edges = np.linspace(0.0, np.pi / 2, bins + 1)
    counts, _ = np.histogram(a, edges)
    width = edges[1] - edges[0]
    norm = 2.0 * np.pi / (max(len(a), 1) * 4.0 * width)
    return 0.5 * (edges[1:] + edges[:-1]), counts * norm, np.sqrt(counts) * norm


# -- the claims table ---------------------------------------------------------------------------

@dataclass
class ClaimRow:
    number: str
    claim: str
    paper: str
    measured: str
    error: str
    verdict: str
    threshold: str
    key: str = ""
    detail: dict = field(default_factory=dict)


def _verdict_tol(deviation: float, tol: tuple[float, float]) -> str:
    if not math.isfinite(deviation):
        return NOT_MEASURED
    return HOLDS if deviation <= tol[0] else PARTLY if deviation <= tol[1] else FAILS


def _worst(verdicts) -> str:
    v = [x for x in verdicts if x != NOT_MEASURED]
    if not v:
        return NOT_MEASURED
    if all(x == HOLDS for x in v):
        return HOLDS
    if all(x == FAILS for x in v):
        return FAILS
    return PARTLY


# -- the report ---------------------------------------------------------------------------------

FIGURES = ("fig2_compression_moduli", "fig3_shear_stress", "fig4_shear_moduli",
           "fig5_anisotropy", "fig_p_alpha", "fig_contact_density")


class Report:
    """The figures and claims of a run or ensemble folder: ``Report(folder).compute()`` loads
    and measures; ``write(out)`` writes figures and report.md."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.members: list[Member] = []
        self.kind = "run"
        self.runs: list[RunData] = []
        self.notes: list[str] = []
        self.missing: list[str] = []
        self.claims: list[ClaimRow] = []
        self.differences: list[str] = []
        self.figures: dict[str, str] = {}  # name -> caption
        self.excluded: list[str] = []

    # -- loading and bookkeeping ----------------------------------------------------------------
    def compute(self) -> "Report":
        self.members, self.kind = find_members(self.folder)
        self.runs = [run_data(m) for m in self.members]
        for m in self.members:
            self.notes += [f"unreadable checkpoint skipped: {s}" for s in m.skipped]
        for r in self.runs:
            self.notes += r.notes
        self._find_missing()
        self._find_excluded()
        self.claims = self._claims()
        self.differences = self._differences()
        return self

    @property
    def ensemble(self) -> bool:
        return len(self.runs) > 1

    def _branches(self, key: str) -> list[Branch]:
        if key == "compression":
            return [r.compression for r in self.runs if r.compression is not None]
        return [r.shears[key] for r in self.runs if key in r.shears]

    def shear_keys(self) -> list[str]:
        keys = {}
        for r in self.runs:
            for k, b in r.shears.items():
                keys.setdefault(k, b.eps_v)
        return [k for k, _ in sorted(keys.items(), key=lambda kv: -kv[1])]

    def _note_truncation(self, what: str, arrays):
        lengths = sorted({len(a) for a in arrays})
        if len(lengths) > 1:
            note = (f"{what}: members have {lengths[0]} to {lengths[-1]} points; truncated to "
                    f"the shortest ({lengths[0]})")
            if note not in self.notes:
                self.notes.append(note)

    def collect(self, what: str, branches, fn) -> dict | None:
        """Per-branch arrays ``fn(branch, run) -> {name: array}`` (``err_<name>``: a single
        run's own error) averaged over the members: ``{name: (mean, err)}`` with err the SEM for
        an ensemble, the single run's error otherwise (None if it has none)."""
        outs = []
        for run in self.runs:
            b = branches(run)
            if b is None:
                continue
            o = fn(b, run)
            if o is not None:
                outs.append(o)
        if not outs:
            return None
        res = {"_members": len(outs)}
        for name in outs[0]:
            if name.startswith("err_"):
                continue
            arrays = [o[name] for o in outs]
            self._note_truncation(what, arrays)
            mean, sem, _, _ = mean_sem(arrays)
            if len(outs) == 1:
                err = outs[0].get(f"err_{name}")
                err = None if err is None else np.asarray(err, float)
            else:
                err = sem
            res[name] = (mean, err)
        return res

    def _find_missing(self):
        missing = []
        planned = self._planned_stages()
        for name, stages in planned.items():
            member = next(m for m in self.members if m.name == name)
            for k, kind in stages:
                st = member.stages.get(k)
                label = f"{name}: " if self.ensemble else ""
                if st is None:
                    missing.append(f"{label}stage {k} ({kind}) has not run yet (no checkpoint)")
                elif st.partial:
                    step = st.progress.get("step")
                    missing.append(f"{label}stage {k} ({kind}) is still running (in-progress "
                                   f"checkpoint" + (f" at step {step}" if step is not None else "")
                                   + "): its points so far are used")
        comp = self._branches("compression")
        reach = max((float(-b.series["eps_v"].min()) for b in comp), default=0.0)
        if not any(st.type == "generate" for m in self.members for st in m.stages.values()):
            missing.append("the reference packing (generate checkpoint): no gap distribution, "
                           "no nonlinear gap model in the contact-density and P(alpha) figures")
        if not comp:
            missing.append("the isotropic compression: Fig. 2 and claims 1-4 are missing")
        else:
            for e in PAPER_EPS:
                if reach < -e - STRAIN_TOL:
                    missing.append(f"the compression to eps_v = {e:g} (it reaches -eps_v = "
                                   f"{reach:.3g})")
            if not any(b.probe for b in comp):
                missing.append("probes (methods 2 and 3) of the compression: the filled symbols "
                               "of Fig. 2 and claim 2 are missing")
        keys = self.shear_keys()
        have = {paper_branch(self._branches(k)[0].eps_v): k for k in keys}
        for e in PAPER_EPS:
            if e not in have:
                missing.append(f"the shear at eps_v = {e:g}: its curves in Figs. 3-5 are missing")
                continue
            bs = self._branches(have[e])
            if not any(b.probe for b in bs):
                missing.append(f"probes of the shear at eps_v = {e:g}: methods 2 and 3 of "
                               "Figs. 4 and 5 are missing")
            x_max = max(float(b.series["gamma"].max() / abs(b.eps_v)) for b in bs)
            if x_max < ELASTIC_LIMIT - 1e-9:
                missing.append(f"the shear at eps_v = {e:g} reaches only -gamma/eps_v = "
                               f"{x_max:.2f}: the plastic plateau (> {ELASTIC_LIMIT:g}) is missing")
            if not any(b.snapshots for b in bs):
                missing.append(f"stored states of the shear at eps_v = {e:g}: no measured "
                               "P(alpha)")
        for k in keys:
            if paper_branch(self._branches(k)[0].eps_v) is None:
                self.notes.append(f"the {k} branch is not one of the paper's (eps_v = -0.04, "
                                  "-0.09): it is plotted with its own eps_v")
        self.missing = missing

    def _planned_stages(self) -> dict[str, list[tuple[int, str]]]:
        """Stages of each member's experiment file (stored in its checkpoints)."""
        import tomllib

        out = {}
        for m in self.members:
            text = next((st.experiment_toml for st in m.stages.values() if st.experiment_toml), "")
            try:
                stages = tomllib.loads(text).get("stages", []) if text else []
            except tomllib.TOMLDecodeError:
                stages = []
            out[m.name] = [(k, str(s.get("type", "?"))) for k, s in enumerate(stages)]
        return out

    def _find_excluded(self):
        for run in self.runs:
            branches = ([run.compression] if run.compression else []) + list(run.shears.values())
            for b in branches:
                if not b.probe or "incremental_E" not in b.probe:
                    continue
                p = b.probe
                for mod in ("E", "G", "A"):
                    for i in np.flatnonzero(plastic_mask(p, mod)):
                        where = (f"gamma = {p['gamma'][i]:.4g}" if b.kind == "shear"
                                 else f"eps_v = {p['eps_v'][i]:.4g}")
                        who = f"{run.member.name}, " if self.ensemble else ""
                        self.excluded.append(
                            f"{who}{b.key}, {where}: incremental {mod} = "
                            f"{p[f'incremental_{mod}'][i]:.4g} ± {p[f'incremental_d{mod}'][i]:.2g}"
                            + (f" (Hessian {p[f'hessian_{mod}'][i]:.4g})"
                               if f"hessian_{mod}" in p else ""))

    # -- claims ---------------------------------------------------------------------------------
    def _claims(self) -> list[ClaimRow]:
        rows = []
        rows += self._claim_ratio_GE()
        rows += self._claim_softening()
        rows += self._claim_constant()
        rows += self._claim_contact_density()
        rows += self._claim_shear_stress()
        rows += self._claim_anisotropy()
        return rows

    def _theory_GE(self) -> float:
        r = self.runs[0]
        return 0.5 * (1.0 + r.kt / r.kn)

    def _compressed_probe(self, run: RunData):
        c = run.compression
        if c is None or not c.probe:
            return None
        keep = -c.probe["eps_v"] >= COMPRESSED - STRAIN_TOL
        return {k: v[keep] for k, v in c.probe.items()} if keep.any() else None

    def _reach_text(self) -> str:
        reach = max((float(-b.series["eps_v"].min()) for b in self._branches("compression")),
                    default=0.0)
        return (f"not measured: the compression reaches -eps_v = {reach:.3g} < {COMPRESSED:g}"
                if self._branches("compression") else "not measured: no compression")

    def _claim_ratio_GE(self) -> list[ClaimRow]:
        theory = self._theory_GE()
        rows = []
        for method in METHODS:
            ms = []
            for run in self.runs:
                if method == "fabric":
                    c = run.compression
                    if c is None:
                        ms.append(None)
                        continue
                    keep = -c.series["eps_v"] >= COMPRESSED - STRAIN_TOL
                    ms.append(points_measure(c.series["fabric_G"][keep] / c.series["fabric_E"][keep],
                                             "recorded steps") if keep.any() else None)
                else:
                    p = self._compressed_probe(run)
                    if p is None or f"{method}_G" not in p:
                        ms.append(None)
                        continue
                    G, _ = method_values(p, method, "G")
                    E, _ = method_values(p, method, "E")
                    ms.append(points_measure(G / E, "probed points"))
            m = combine(ms)
            label = METHOD_LABEL[method]
            if m is None:
                measured, err, verdict = (self._reach_text() if method == "fabric" else
                                          "not measured (no probes at -eps_v >= 0.04)"), "", NOT_MEASURED
            else:
                measured, err = fmt(m.value, m.err), m.how
                verdict = _verdict_tol(abs(m.value - theory), GE_TOL)
            rows.append(ClaimRow("1" + "abc"[METHODS.index(method)],
                                 f"G/E close to (1 + kt/kn)/2 for -eps_v >= {COMPRESSED:g}, {label}",
                                 f"{theory:.3g} (\"very close\")", measured, err, verdict,
                                 f"|G/E - {theory:.3g}| <= {GE_TOL[0]:g}: holds, <= {GE_TOL[1]:g}: "
                                 "partly", key=f"ge_{method}",
                                 detail={"value": m.value if m else None}))
        return rows

    def _ratio_at(self, run: RunData, target: float, modulus: str, method: str = "incremental"):
        """M/M1 of ``modulus`` at the compression probe point nearest -eps_v = target (within
        half the least probe spacing), with its propagated error."""
        c = run.compression
        if c is None or not c.probe or f"{method}_{modulus}" not in c.probe:
            return None
        x = -c.probe["eps_v"]
        i = int(np.argmin(np.abs(x - target)))
        if abs(x[i] - target) > 0.0025 + STRAIN_TOL:
            return None
        v, err = method_values(c.probe, method, modulus)
        m1 = c.probe[f"fabric_{modulus}"][i]
        e = err[i] / m1 if err is not None else float("nan")
        return Measure(float(v[i] / m1), float(e), "probe uncertainty")

    def _claim_softening(self) -> list[ClaimRow]:
        rows = []
        for modulus in ("E", "G"):
            ms = []
            for run in self.runs:
                p = self._compressed_probe(run)
                if p is None or f"incremental_{modulus}" not in p:
                    ms.append(None)
                    continue
                v, _ = method_values(p, "incremental", modulus)
                ms.append(points_measure(v / p[f"fabric_{modulus}"], "probed points"))
            m = combine(ms)
            h = combine([self._hessian_ratio(run, modulus) for run in self.runs])
            if m is None:
                measured, err, verdict = ("not measured (no probes at -eps_v >= 0.04)", "",
                                          NOT_MEASURED)
            else:
                measured, err = fmt(m.value, m.err), m.how
                verdict = _verdict_tol(abs(m.value - SOFTENING_PAPER), SOFTENING_TOL)
                if h is not None:
                    measured += f" (method 3: {fmt(h.value, h.err)})"
            rows.append(ClaimRow(f"2{'ab'[('E', 'G').index(modulus)]}",
                                 f"incremental {modulus} about 20% below the fabric {modulus} for "
                                 f"-eps_v >= {COMPRESSED:g}: M2/M1",
                                 f"~{SOFTENING_PAPER:g}", measured, err, verdict,
                                 f"|M2/M1 - {SOFTENING_PAPER:g}| <= {SOFTENING_TOL[0]:g}: holds, "
                                 f"<= {SOFTENING_TOL[1]:g}: partly", key=f"soft_{modulus}",
                                 detail={"value": m.value if m else None}))
        # softening toward jamming: M2/M1 at -eps_v = 0.005 against 0.04
        parts, verdicts, errs = [], [], set()
        for modulus in ("E", "G"):
            near = combine([self._ratio_at(r, NEAR_JAMMING, modulus) for r in self.runs])
            far = combine([self._ratio_at(r, COMPRESSED, modulus) for r in self.runs])
            if near is None or far is None:
                verdicts.append(NOT_MEASURED)
                continue
            parts.append(f"{modulus}: {fmt(near.value, near.err)} at {NEAR_JAMMING:g} vs "
                         f"{fmt(far.value, far.err)} at {COMPRESSED:g}")
            errs.add(near.how)
            diff = far.value - near.value
            e = math.hypot(near.err if math.isfinite(near.err) else 0.0,
                           far.err if math.isfinite(far.err) else 0.0)
            verdicts.append(HOLDS if diff > max(SIGNIFICANT * e, 0.02) else
                            PARTLY if diff > 0 else FAILS)
        rows.append(ClaimRow("2c", "incremental moduli soften toward jamming: M2/M1 at -eps_v = "
                                   f"{NEAR_JAMMING:g} below that at {COMPRESSED:g}",
                             "softer near jamming", "; ".join(parts) or
                             "not measured (no probes at -eps_v = 0.005 and 0.04)",
                             ", ".join(sorted(errs)), _worst(verdicts),
                             f"both E and G lower near jamming by > {SIGNIFICANT:g} errors "
                             "(and > 0.02): holds; lower but within the errors: partly",
                             key="soft_jamming"))
        rows.append(self._claim_fabric_theory())
        return rows

    def _claim_fabric_theory(self) -> ClaimRow:
        """Method 1 per z phi against the first-order values 1 (E) and (1 + kt/kn)/2 (G)."""
        theory = {"E": 1.0, "G": self._theory_GE()}
        parts, verdicts, how = [], [], set()
        for mod in ("E", "G"):
            ms = []
            for run in self.runs:
                c = run.compression
                keep = (-c.series["eps_v"] >= COMPRESSED - STRAIN_TOL) if c else None
                if c is None or not keep.any():
                    ms.append(None)
                    continue
                s = c.series
                ms.append(points_measure(per_zphi(s[f"fabric_{mod}"][keep], s["z"][keep],
                                                  s["phi"][keep], run.kn), "recorded steps"))
            m = combine(ms)
            if m is None:
                continue
            parts.append(f"{mod}: {fmt(m.value, m.err)} (theory {theory[mod]:.3g})")
            how.add(m.how)
            verdicts.append(_verdict_tol(abs(m.value / theory[mod] - 1.0), FABRIC_TOL))
        return ClaimRow("2d", "the fabric moduli agree with the theory for -eps_v >= "
                              f"{COMPRESSED:g}: 2 pi M1/(kn z phi)", "E: 1, G: (1 + kt/kn)/2",
                        "; ".join(parts) or self._reach_text(), ", ".join(sorted(how)),
                        _worst(verdicts), f"within {FABRIC_TOL[0]:.0%} of the theory for E and "
                        f"G: holds, within {FABRIC_TOL[1]:.0%}: partly", key="fabric_theory")

    def _hessian_ratio(self, run, modulus):
        p = self._compressed_probe(run)
        if p is None or f"hessian_{modulus}" not in p:
            return None
        return points_measure(p[f"hessian_{modulus}"] / p[f"fabric_{modulus}"], "probed points")

    def _claim_constant(self) -> list[ClaimRow]:
        rows = []
        # under compression, for -eps_v >= 0.04
        def comp_changes(run):
            out = {}
            c = run.compression
            if c is None:
                return out
            keep = -c.series["eps_v"] >= COMPRESSED - STRAIN_TOL
            if keep.sum() >= 3:
                s = c.series
                for mod in ("E", "G"):
                    out[f"M1 {mod}"] = linear_change(-s["eps_v"][keep], per_zphi(
                        s[f"fabric_{mod}"][keep], s["z"][keep], s["phi"][keep], run.kn))
            p = self._compressed_probe(run)
            if p is not None and "incremental_E" in p and len(p["eps_v"]) >= 3:
                for mod in ("E", "G"):
                    v, _ = method_values(p, "incremental", mod)
                    out[f"M2 {mod}"] = linear_change(-p["eps_v"], per_zphi(v, p["z"], p["phi"],
                                                                           run.kn))
            return out

        rows.append(self._constant_row("3a", "E/(z phi) and G/(z phi) about constant under "
                                       f"compression for -eps_v >= {COMPRESSED:g}",
                                       [comp_changes(r) for r in self.runs], "const_compression",
                                       self._reach_text()))
        for key in self.shear_keys():
            def shear_changes(run, key=key):
                out = {}
                b = run.shears.get(key)
                if b is None:
                    return out
                s = b.series
                for mod in ("E", "G"):
                    out[f"M1 {mod}"] = linear_change(s["gamma"], per_zphi(s[f"fabric_{mod}"],
                                                                          s["z"], s["phi"], run.kn))
                p = b.probe
                if p is not None and "incremental_E" in p and len(p["eps_v"]) >= 3:
                    for mod in ("E", "G"):
                        v, _ = method_values(p, "incremental", mod)
                        out[f"M2 {mod}"] = linear_change(p["gamma"], per_zphi(v, p["z"], p["phi"],
                                                                              run.kn))
                return out

            eps = self._branches(key)[0].eps_v
            x_max = max(float(b.series["gamma"].max() / abs(b.eps_v)) for b in self._branches(key))
            rows.append(self._constant_row(
                f"3{'bcdefgh'[self.shear_keys().index(key)]}",
                f"E/(z phi) and G/(z phi) about constant under shear at eps_v = {eps:.3g} "
                f"(0 <= -gamma/eps_v <= {x_max:.2g})",
                [shear_changes(r) for r in self.runs], f"const_{key}", "not measured"))
        return rows

    def _constant_row(self, number, claim, per_run: list[dict], key, empty) -> ClaimRow:
        names = sorted({n for d in per_run for n in d})
        parts, verdicts, how = [], [], set()
        values = {}
        for n in names:
            m = combine([d.get(n) for d in per_run])
            if m is None:
                continue
            values[n] = m.value
            parts.append(f"{n}: {fmt_pct(m)}")
            how.add(m.how)
            verdicts.append(_verdict_tol(abs(m.value), CONSTANT_TOL))
        return ClaimRow(number, claim, "constant", "; ".join(parts) or empty,
                        ", ".join(sorted(how)), _worst(verdicts),
                        f"relative change over the range (linear fit) <= {CONSTANT_TOL[0]:.0%} "
                        f"for all: holds, all > {CONSTANT_TOL[1]:.0%}: does not hold, else partly",
                        key=key, detail=values)

    def _claim_contact_density(self) -> list[ClaimRow]:
        parts, verdicts, how = [], [], set()

        def comp(run):
            c = run.compression
            if c is None or len(c.series["eps_v"]) < 3:
                return None
            return linear_change(-c.series["eps_v"], c.series["z"] * c.series["phi"])

        m = combine([comp(r) for r in self.runs])
        if m is not None:
            reach = max(float(-b.series["eps_v"].min()) for b in self._branches("compression"))
            start = min(abs(float(b.series["eps_v"].max())) for b in self._branches("compression"))
            parts.append(f"compression -eps_v {start:.2g} to {reach:.2g}: "
                         f"{fmt_pct(m)}")
            how.add(m.how)
            verdicts.append(HOLDS if m.value > SIGNIFICANT * m.err else
                            PARTLY if m.value > 0 else FAILS)
        for key in self.shear_keys():
            def shear(run, key=key):
                b = run.shears.get(key)
                if b is None:
                    return None
                s = b.series
                keep = s["gamma"] / abs(b.eps_v) <= ELASTIC_LIMIT + 1e-9
                if keep.sum() < 3:
                    return None
                return linear_change(s["gamma"][keep], (s["z"] * s["phi"])[keep])

            m = combine([shear(r) for r in self.runs])
            if m is None:
                continue
            eps = self._branches(key)[0].eps_v
            parts.append(f"shear at {eps:.3g}, -gamma/eps_v <= {ELASTIC_LIMIT:g}: "
                         f"{fmt_pct(m)}")
            how.add(m.how)
            verdicts.append(HOLDS if -m.value > SIGNIFICANT * m.err else
                            PARTLY if m.value < 0 else FAILS)
        return [ClaimRow("4", "the contact density z phi grows with compression and falls with "
                              "shear at fixed volume", "grows / falls",
                         "; ".join(parts) or "not measured", ", ".join(sorted(how)),
                         _worst(verdicts),
                         f"change (linear fit) of the right sign by > {SIGNIFICANT:g} errors on "
                         "every path: holds; right sign on some: partly", key="contact_density")]

    def _claim_shear_stress(self) -> list[ClaimRow]:
        rows = []
        for i, key in enumerate(self.shear_keys()):
            feats = [shear_stress_features(b) for b in self._branches(key)]
            feats = [f for f in feats if f is not None]
            eps = self._branches(key)[0].eps_v
            number = f"5{'abcdefgh'[i]}"
            claim = (f"shear stress at eps_v = {eps:.3g} grows linearly, then saturates: elastic "
                     f"only for -gamma/eps_v < {ELASTIC_LIMIT:g}")
            threshold = (f"late slope (-gamma/eps_v >= {ELASTIC_LIMIT:g}) < {SATURATED:g} x the "
                         f"initial slope (-gamma/eps_v <= {INITIAL_RANGE:g}) and crossover x_c <= "
                         f"{ELASTIC_LIMIT:g}: holds; one of the two: partly")
            if not feats:
                rows.append(ClaimRow(number, claim, "linear, then a plateau", "not measured", "",
                                     NOT_MEASURED, threshold, key=f"tau_{key}"))
                continue

            def m(name, how="fit s.e."):
                return combine([Measure(f[name], f.get(f"{name}_se", float("nan")), how)
                                if name in f else None for f in feats])

            slope = m("slope")
            parts = [f"initial slope {fmt(slope.value, slope.err)} kn"]
            if all("plateau" in f for f in feats):
                plateau = combine([Measure(f["plateau"], f["plateau_sd"], "std over the plateau "
                                           "steps") for f in feats])
                ratio = m("late_ratio", "fit")
                xc = m("x_c", "fit")
                parts += [f"plateau {fmt(plateau.value, plateau.err)} kn "
                          f"(-tau/|eps_v|^{TAU_EXPONENT:g} = "
                          f"{plateau.value / abs(eps) ** TAU_EXPONENT:.3g})",
                          f"late/initial slope {fmt(ratio.value, ratio.err)}",
                          f"crossover x_c = {fmt(xc.value, xc.err)}"]
                sat = ratio.value < SATURATED
                early = xc.value <= ELASTIC_LIMIT
                verdict = HOLDS if sat and early else PARTLY if sat or early else FAILS
                how = plateau.how if self.ensemble else "fit s.e.; plateau: std over its steps"
                detail = {"slope": slope.value, "plateau": plateau.value, "ratio": ratio.value,
                          "x_c": xc.value}
            else:
                x_max = max(f["x_max"] for f in feats)
                parts.append(f"plateau not reached (-gamma/eps_v <= {x_max:.2g})")
                verdict, how, detail = NOT_MEASURED, slope.how, {"slope": slope.value}
            rows.append(ClaimRow(number, claim, "linear, then a plateau", "; ".join(parts), how,
                                 verdict, threshold, key=f"tau_{key}", detail=detail))
        if not rows:
            rows.append(ClaimRow("5", "shear stress grows linearly, then saturates",
                                 "linear, then a plateau", "not measured (no shear)", "",
                                 NOT_MEASURED, "", key="tau"))
        return rows

    def _anisotropy_fit(self, run: RunData, method: str, keys=None) -> Fit | None:
        pts = []
        for key, b in run.shears.items():
            if keys is not None and key not in keys:
                continue
            if b.probe and (f"{method}_A" in b.probe):
                x, y, _ = anisotropy_points(b, method)
                pts.append((x, y))
        x, y = elastic_points(pts)
        f = fit_line(x, y)
        return f if f is not None and f.n >= MIN_FIT_POINTS else None

    def _claim_anisotropy(self) -> list[ClaimRow]:
        rows = []
        theory = 0.5
        keys = self.shear_keys()
        for method in METHODS:
            fits = [self._anisotropy_fit(r, method) for r in self.runs]
            slope = combine([Measure(f.slope, f.slope_se, "fit s.e.") if f else None for f in fits])
            r2 = combine([Measure(f.r2, float("nan"), "") if f else None for f in fits])
            label = METHOD_LABEL[method]
            claim = (f"-A/E linear in -gamma/eps_v, theory slope 1/2 about 7x the measured one, "
                     f"{label}")
            threshold = (f"R^2 >= {LINEAR_R2:g} and theory/fit within a factor "
                         f"{SLOPE_FACTOR_TOL[0]:g} of 7: holds; theory/fit within a factor "
                         f"{SLOPE_FACTOR_TOL[0]:g}, or R^2 >= {LINEAR_R2:g} and within a factor "
                         f"{SLOPE_FACTOR_TOL[1]:g}: partly")
            if slope is None:
                rows.append(ClaimRow(f"6{'abc'[METHODS.index(method)]}", claim, "theory/fit ~ 7",
                                     "not measured (no probes of a shear)", "", NOT_MEASURED,
                                     threshold, key=f"aniso_{method}"))
                continue
            ratio = theory / slope.value if slope.value > 0 else float("nan")
            ratio_err = ratio * slope.err / slope.value if slope.value > 0 else float("nan")
            per_branch = []
            for key in keys:
                s = combine([(lambda f: Measure(f.slope, f.slope_se, "fit s.e.") if f else None)(
                    self._anisotropy_fit(r, method, [key])) for r in self.runs])
                if s is not None:
                    eps = self._branches(key)[0].eps_v
                    per_branch.append(f"{eps:.3g}: {fmt(s.value, s.err)}")
            measured = (f"slope {fmt(slope.value, slope.err)} (R^2 = {r2.value:.3f}); "
                        f"theory/fit = {fmt(ratio, ratio_err)}")
            if len(per_branch) > 1:
                measured += "; per branch " + ", ".join(per_branch)
            linear = r2.value >= LINEAR_R2
            if math.isfinite(ratio):
                factor = max(ratio / SLOPE_FACTOR_PAPER, SLOPE_FACTOR_PAPER / ratio)
                close, near = factor <= SLOPE_FACTOR_TOL[0], factor <= SLOPE_FACTOR_TOL[1]
            else:
                close = near = False
            verdict = HOLDS if linear and close else PARTLY if close or linear and near else FAILS
            rows.append(ClaimRow(f"6{'abc'[METHODS.index(method)]}", claim, "theory/fit ~ 7",
                                 measured, slope.how + f" (fit with intercept over 0 <= "
                                 f"-gamma/eps_v <= {ELASTIC_LIMIT:g}, all shear branches pooled)",
                                 verdict, threshold, key=f"aniso_{method}",
                                 detail={"slope": slope.value, "ratio": ratio, "r2": r2.value}))
        return rows

    # -- differences from the paper ---------------------------------------------------------------
    def _reference_text(self) -> str:
        r = next((r for r in self.runs if r.jamming), None)
        if r is None:
            return "the reference packing"
        j, g = r.jamming, r.generate_params or {}
        how = ("jammed with friction" if g.get("friction", True) else "jammed without friction")
        how += (" by quasi-static compression" if g.get("protocol") == "compress"
                else " by a fast quench" if g.get("protocol") == "quench" else "")
        return (f"our reference packing is {how} (phi_J = {j.get('phi_J', float('nan')):.4g}, "
                f"P/kn = {j.get('P', float('nan')):.2g}) and has a low coordination, z = "
                f"{j.get('z_nonrattler', float('nan')):.3g} without rattlers "
                f"({j.get('rattlers', 0):.0f} rattlers, z = {j.get('z', float('nan')):.3g} with "
                "them), close to the isostatic z = 3 of frictional disks; the paper's packing "
                "was made by contact dynamics")

    def _differences(self) -> list[str]:
        by_key = {r.key: r for r in self.claims}
        ref = self._reference_text()
        out = []

        def off(key):
            r = by_key.get(key)
            return r is not None and r.verdict in (PARTLY, FAILS)

        if off("ge_incremental") or off("ge_hessian") or off("soft_G"):
            g = by_key.get("soft_G")
            out.append("The shear modulus softens far more than the bulk modulus: M2/M1 for G is "
                       f"{g.measured.split(' (')[0] if g else '?'} where the paper has about 0.8, "
                       "so G/E of methods 2 and 3 is far below 0.75. Likely reason: " + ref +
                       ". Near isostaticity the non-affine relaxation, which the fabric method "
                       "(affine) leaves out, removes most of the shear stiffness and much less of "
                       "the bulk stiffness; method 3 (Hessian, fixed contacts) agrees with method "
                       "2, so the softening is non-affine motion, not contact changes.")
        if off("soft_E"):
            out.append("The bulk modulus softening M2/M1 differs from the paper's ~0.8; likely "
                       "reason: " + ref + ".")
        if off("const_compression"):
            out.append("E/(z phi) or G/(z phi) of method 2 still changes under compression for "
                       "-eps_v >= 0.04: the non-affine softening decreases as the packing gains "
                       "contacts, so method 2 is not yet in the paper's affine regime at these "
                       "strains (the low coordination of the reference packing, above).")
        sheared = [key for key in self.shear_keys() if off(f"const_{key}")]
        if sheared:
            out.append(f"Under shear ({', '.join(sheared)}) the moduli per z phi of method 2 "
                       "change (mostly G): the shear path opens contacts and triggers "
                       "rearrangements (see the probe points left out as plastic, under Notes), "
                       "which the fabric moduli do not see.")
        aniso = [by_key[f"aniso_{m}"] for m in METHODS if f"aniso_{m}" in by_key]
        if any(r.verdict in (PARTLY, FAILS) for r in aniso):
            out.append("-A/E against -gamma/eps_v: theory/fit = " + ", ".join(
                f"{r.detail.get('ratio', float('nan')):.3g} ({METHOD_LABEL[m]}, R^2 = "
                f"{r.detail.get('r2', float('nan')):.3f})" for m, r in zip(METHODS, aniso)
                if r.detail) + " against the paper's ~7 for methods 1 and 2. "
                + self._gap_model_text())
            slopes = {m: r.detail.get("slope") for m, r in zip(METHODS, aniso) if r.detail}
            steeper = [METHOD_LABEL[m] for m in ("incremental", "hessian")
                       if slopes.get("fabric") and slopes.get(m)
                       and slopes[m] > 1.5 * slopes["fabric"]]
            if steeper:
                out.append(f"-A/E of {' and '.join(steeper)} grows faster than that of method 1 "
                           "(fabric): the non-affine relaxation lowers E and raises |A|"
                           + self._nonaffine_text() + "."
                           + (" So the paper's finding that methods 1 and 2 agree within the "
                              "error bars is not reproduced." if len(steeper) == 2 else ""))
        if off("contact_density"):
            out.append("The contact density does not behave as the paper says on every path: see "
                       "the contact-density figure.")
        return out

    def _nonaffine_text(self) -> str:
        """The affine and non-affine parts of method 3's E and A at the end of a shear branch."""
        for b in self.runs[0].shears.values():
            p = b.probe
            if p and all(f"hessian_{m}_{part}" in p for m in "EA" for part in ("affine",
                                                                                "nonaffine")):
                return (f" (method 3 at eps_v = {b.eps_v:.3g}, gamma = {p['gamma'][-1]:.3g}: E = "
                        f"{p['hessian_E_affine'][-1]:.3g} affine {p['hessian_E_nonaffine'][-1]:+.3g}"
                        f" non-affine, A = {p['hessian_A_affine'][-1]:.3g} affine "
                        f"{p['hessian_A_nonaffine'][-1]:+.3g} non-affine)")
        return ""

    def _gap_model_text(self) -> str:
        """Why the first-order slope is too large, with the gap model's anisotropy next to the
        measured one at -gamma/eps_v ~ 1."""
        from .theory import GapDistribution, GapModel

        run = self.runs[0]
        parts = []
        z_ref = (run.jamming or {}).get("z")
        for b in run.shears.values():
            s = b.series
            if "moment_cos2" not in s:
                continue
            x = s["gamma"] / abs(b.eps_v)
            i = int(np.argmin(np.abs(x - 1.0)))
            text = (f"at eps_v = {b.eps_v:.3g}, -gamma/eps_v = {x[i]:.2f}: measured "
                    f"-<cos 2a> = {-float(s['moment_cos2'][i]):.3g}, first order {0.5 * x[i]:.3g}")
            if run.gaps is not None:
                gaps = GapDistribution.from_dict(run.gaps)
                model = []
                for variant in GapModel.VARIANTS:
                    try:
                        res = GapModel(gaps, variant).evaluate(b.eps_v, float(s["gamma"][i]),
                                                               run.kn, run.kt)
                    except ValueError:
                        continue
                    model.append(f"{variant} {-res.A_over_E:.3g}")
                text += ", gap model " + ", ".join(model)
            if z_ref:
                text += f"; z_ref/z = {z_ref / float(s['z'][0]):.2f}"
            parts.append(text)
        out = ("Likely reason: the first-order model (and the gap model's gaps_only variant) "
               "assumes a reference packing without contacts, so that every contact of the "
               "strained packing is made by the strain and inherits its anisotropy; our "
               "reference packing already has z_ref contacts per particle, most of the strained "
               "packing's, and they stay nearly isotropic (the with_contacts variant), while "
               "non-affine motion further resists the opening of contacts along the stretched "
               "axis.")
        if parts:
            out += " Contact anisotropy (-<cos 2a> = -A/E of the first-order form) " + \
                "; ".join(parts) + "."
        return out

    # -- figures ---------------------------------------------------------------------------------
    def write(self, out) -> list[Path]:
        out = Path(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
        written = []
        for name in FIGURES:
            fig = getattr(self, f"_{name}")()
            if fig is None:
                continue
            for ext in ("png", "pdf"):
                path = out / f"{name}.{ext}"
                try:
                    fig.savefig(path, dpi=150 if ext == "png" else None)
                except OSError as exc:
                    raise InputError(f"{path}: cannot write ({exc.strerror or exc})") from None
                written.append(path)
        path = out / "report.md"
        path.write_text(self.markdown(out))
        written.append(path)
        return written

    @staticmethod
    def _figure(w=7.0, h=4.6, rows=1, cols=1, **kw):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(w, h), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(rows, cols, squeeze=False, **kw)
        return fig, axes

    def _branch_style(self, eps_v):
        e = paper_branch(eps_v)
        if e == -0.04:
            return "--", "o", "C0"
        if e == -0.09:
            return "-", "^", "C3"
        return ":", "s", "C2"

    def _styles_text(self, what: str) -> str:
        """Which line style or marker stands for which shear branch."""
        names = {"--": "dashed", "-": "full", ":": "dotted", "o": "circles", "^": "triangles",
                 "s": "squares"}
        parts = []
        for key in self.shear_keys():
            eps = self._branches(key)[0].eps_v
            ls, mk, _ = self._branch_style(eps)
            parts.append(f"eps_v = {eps:.3g} {names[ls if what == 'line' else mk]}")
        return ", ".join(parts)

    @staticmethod
    def _errorbar(ax, x, y, err, fmt=None, **kw):
        """Points or a line with error bars where ``err`` is finite, a plain plot without."""
        if err is not None and np.any(np.isfinite(err)):
            kw.setdefault("capsize", 2)
            kw.setdefault("elinewidth", 0.8)
            return ax.errorbar(x, y, yerr=np.where(np.isfinite(err), err, 0.0),
                               **({"fmt": fmt} if fmt else {}), **kw)
        for key in ("errorevery", "ecolor", "capsize", "elinewidth"):
            kw.pop(key, None)
        return ax.plot(x, y, *([fmt] if fmt else []), **kw)

    def _moduli_panel(self, ax, key, xname):
        """Moduli per z phi (three methods) and z phi (right axis) along a branch."""
        from matplotlib.lines import Line2D

        def xs(t):
            return -t["eps_v"] if xname == "eps_v" else t["gamma"]

        branches = (lambda r: r.compression) if key == "compression" else (
            lambda r: r.shears.get(key))
        line = self.collect(f"{key} series", branches, lambda b, r: {
            "x": xs(b.series), "zphi": b.series["z"] * b.series["phi"],
            "E": per_zphi(b.series["fabric_E"], b.series["z"], b.series["phi"], r.kn),
            "G": per_zphi(b.series["fabric_G"], b.series["z"], b.series["phi"], r.kn)})

        def probe_fn(b, r):
            if not b.probe:
                return None
            p, out = b.probe, {"x": xs(b.probe)}
            for method in METHODS:
                for mod in ("E", "G"):
                    if f"{method}_{mod}" not in p:
                        continue
                    v, err = method_values(p, method, mod)
                    out[f"{method}_{mod}"] = per_zphi(v, p["z"], p["phi"], r.kn)
                    if err is not None:
                        out[f"err_{method}_{mod}"] = per_zphi(err, p["z"], p["phi"], r.kn)
            return out

        pts = self.collect(f"{key} probes", branches, probe_fn)
        colors = {"E": "C0", "G": "C3"}
        marks = {"E": "o", "G": "^"}
        every = None
        if line is not None:
            n = len(line["x"][0])
            every = max(1, n // 15)
            for mod in ("E", "G"):
                self._errorbar(ax, line["x"][0], line[mod][0], line[mod][1], color=colors[mod],
                               lw=1.2, errorevery=every)
        if pts is not None:
            x = pts["x"][0]
            for mod in ("E", "G"):
                c, mk = colors[mod], marks[mod]
                if f"fabric_{mod}" in pts:
                    ax.plot(x, pts[f"fabric_{mod}"][0], mk, mfc="white", mec=c, ms=7, ls="none")
                if f"incremental_{mod}" in pts:
                    v, e = pts[f"incremental_{mod}"]
                    self._errorbar(ax, x, v, e, fmt=mk, color=c, ms=6, ls="none")
                if f"hessian_{mod}" in pts:
                    ax.plot(x, pts[f"hessian_{mod}"][0], "x", color=c, ms=7, mew=1.4, ls="none")
        r0 = self.runs[0]
        ax.axhline(1.0, color="0.6", ls=":", lw=1)
        ax.axhline(0.5 * (1 + r0.kt / r0.kn), color="0.6", ls=":", lw=1)
        ax.set_ylabel(r"$M/(z\phi)$ [units of $k_n/(2\pi)$]")
        ax2 = None
        if line is not None:
            ax2 = ax.twinx()
            self._errorbar(ax2, line["x"][0], line["zphi"][0], line["zphi"][1], color="k",
                           lw=1.0, errorevery=every)
            ax2.set_ylabel(r"$z\phi$ (black line, right axis)")
        handles = [Line2D([], [], color="C0", marker="o", ls="-", label="E (bulk)"),
                   Line2D([], [], color="C3", marker="^", ls="-", label="G (shear)"),
                   Line2D([], [], color="0.3", marker="o", mfc="white", ls="-",
                          label="method 1: fabric (line: every step)"),
                   Line2D([], [], color="0.3", marker="o", ls="none",
                          label="method 2: incremental"),
                   Line2D([], [], color="0.3", marker="x", ls="none", label="method 3: Hessian"),
                   Line2D([], [], color="0.6", ls=":", label=r"theory: 1 (E), $(1+k_t/k_n)/2$ (G)"),
                   Line2D([], [], color="k", ls="-", label=r"$z\phi$ (right axis)")]
        return handles, ax2

    def _fig2_compression_moduli(self):
        if not self._branches("compression"):
            return None
        fig, axes = self._figure(7.6, 5.2)
        ax = axes[0, 0]
        handles, ax2 = self._moduli_panel(ax, "compression", "eps_v")
        ax.set_xlabel(r"$-\epsilon_v$ (isotropic compression, $\gamma = 0$)")
        ax.set_ylim(bottom=0)
        (ax2 or ax).legend(handles=handles, fontsize="small", loc="lower right", ncol=2)
        ax.set_title("Fig. 2: bulk and shear moduli per contact density under compression",
                     fontsize="medium")
        self.figures["fig2_compression_moduli"] = (
            "Fig. 2 - bulk modulus E (circles) and shear modulus G (triangles) divided by z phi, "
            "in units of kn/(2 pi), i.e. 2 pi M/(kn z phi), against -eps_v under isotropic "
            "compression. Method 1 (fabric): line at every recorded step and open symbols at the "
            "probed points; method 2 (incremental tests): filled symbols; method 3 (Hessian): "
            "crosses. Dotted: the first-order theory (1 for E, (1 + kt/kn)/2 for G). Black line, "
            "right axis: z phi, with z = 2 N_c/N (rattlers included) and phi the packing fraction "
            "sum pi a^2 / V of the recorded state (the paper's N pi ell^2/(4V) differs by "
            f"<d^2>/<d>^2 = {self._diameter_factor():.5f}). " + self._errors_text())
        return fig

    def _diameter_factor(self) -> float:
        r = next((r for r in self.runs if r.reference_radii is not None), None)
        if r is None:
            return float("nan")
        d = 2 * r.reference_radii
        return float(np.mean(d**2) / np.mean(d) ** 2)

    def _errors_text(self) -> str:
        if self.ensemble:
            return (f"Every point is the mean over the {len(self.runs)} members, error bars its "
                    "standard error (on the lines at every few steps).")
        return ("Single run: error bars of method 2 are the incremental tests' own uncertainty "
                "|forward - backward| difference quotient.")

    def _fig3_shear_stress(self):
        keys = self.shear_keys()
        if not keys:
            return None
        from matplotlib.lines import Line2D

        fig, axes = self._figure(7.0, 4.6)
        ax = axes[0, 0]
        handles = []
        for key in keys:
            eps = self._branches(key)[0].eps_v
            ls, _, color = self._branch_style(eps)
            c = self.collect(f"{key} series", lambda r, key=key: r.shears.get(key),
                             lambda b, r: {"x": b.series["gamma"] / abs(b.eps_v),
                                           "y": -b.series["tau"] / (r.kn * abs(b.eps_v)
                                                                     ** TAU_EXPONENT)})
            n = len(c["x"][0])
            self._errorbar(ax, c["x"][0], c["y"][0], c["y"][1], color=color, ls=ls, lw=1.5,
                           errorevery=max(1, n // 20))
            handles.append(Line2D([], [], color=color, ls=ls, lw=1.5,
                                  label=rf"$\epsilon_v = {eps:.3g}$"))
            feats = [f for f in (shear_stress_features(b) for b in self._branches(key)) if f]
            if feats:
                slope = float(np.mean([f["slope"] for f in feats]))
                icpt = float(np.mean([f["intercept"] for f in feats]))
                e = abs(eps)
                x_end = min(ELASTIC_LIMIT, float(c["x"][0].max()))
                if all("plateau" in f for f in feats):
                    pl = float(np.mean([f["plateau"] for f in feats]))
                    x_c = (pl - icpt) / (slope * e) if slope > 0 else x_end
                    x_end = min(max(x_c, INITIAL_RANGE), x_end)
                    ax.hlines(pl / e**TAU_EXPONENT, x_end, c["x"][0].max(), color=color,
                              ls="-.", lw=0.9)
                xs = np.linspace(0, x_end, 20)
                ax.plot(xs, (icpt + slope * xs * e) / e**TAU_EXPONENT, color=color, ls=":",
                        lw=1.2)
        ax.axvline(ELASTIC_LIMIT, color="0.75", lw=1)
        handles += [Line2D([], [], color="0.4", ls=":", lw=1.2,
                           label=rf"initial linear fit ($-\gamma/\epsilon_v \leq {INITIAL_RANGE:g}$)"
                                 " up to the crossover"),
                    Line2D([], [], color="0.4", ls="-.", lw=0.9,
                           label=rf"plateau (mean over $-\gamma/\epsilon_v \geq {ELASTIC_LIMIT:g}$)"),
                    Line2D([], [], color="0.75", lw=1, label=r"$-\gamma/\epsilon_v = 1$")]
        ax.set_xlabel(r"$\gamma / (-\epsilon_v)$")
        ax.set_ylabel(r"$-\tau / (k_n |\epsilon_v|^{1.7})$")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=min(0, ax.get_ylim()[0]))
        ax.legend(handles=handles, fontsize="small", loc="lower right")
        ax.set_title("Fig. 3: shear stress under biaxial shear at constant volume",
                     fontsize="medium")
        self.figures["fig3_shear_stress"] = (
            f"Fig. 3 - shear stress -tau in units of kn, scaled by |eps_v|^{TAU_EXPONENT:g}, "
            "against gamma/(-eps_v), for the shear paths at constant volume ("
            + self._styles_text("line") + "). Sign: granmod's tau = -(s11 - s22)/2 (the "
            "paper's Eq. stress-principal, compression negative) becomes negative under shear "
            "with gamma > 0 (x is stretched, y carries more load), consistent with G = "
            "-dtau/dgamma > 0; the plot shows -tau, positive as in the paper. Thin lines: the "
            "initial linear fit and the plateau used in claim 5, meeting at the crossover x_c."
            + (" Error bars: SEM over the members." if self.ensemble else ""))
        return fig

    def _fig4_shear_moduli(self):
        keys = self.shear_keys()
        if not keys:
            return None
        fig, axes = self._figure(6.2 * len(keys), 5.6, 1, len(keys))
        right = []
        for ax, key in zip(axes[0], keys):
            handles, ax2 = self._moduli_panel(ax, key, "gamma")
            if ax2 is not None:
                right.append(ax2)
            eps = self._branches(key)[0].eps_v
            ax.set_xlabel(rf"$\gamma$ (shear at fixed $\epsilon_v = {eps:.3g}$)")
            ax.set_title(rf"$\epsilon_v = {eps:.3g}$"
                         + (" (the paper's Fig. 4)" if paper_branch(eps) == -0.09 else ""),
                         fontsize="medium")
        lo = min(a.get_ylim()[0] for a in axes[0])
        hi = max(a.get_ylim()[1] for a in axes[0])
        for a in axes[0]:
            a.set_ylim(min(0, lo), hi)
        fig.legend(handles=handles, fontsize="small", loc="outside lower center", ncol=4)
        fig.suptitle("Fig. 4: moduli per contact density under shear at constant volume",
                     fontsize="medium")
        self.figures["fig4_shear_moduli"] = (
            "Fig. 4 - as Fig. 2, against the shear strain gamma at fixed eps_v (the paper shows "
            "eps_v = -0.09; the other shear branch is shown next to it). The gamma = 0 point is "
            "the compression probe at that eps_v. Incremental probes with a rearrangement "
            f"(|forward - backward| > {PLASTIC_EVENT_FRACTION:g} x fabric E) are not plotted; "
            "they are listed under Notes. " + self._errors_text())
        return fig

    def _fig5_anisotropy(self):
        keys = [k for k in self.shear_keys() if any(b.probe for b in self._branches(k))]
        if not keys:
            return None
        from matplotlib.lines import Line2D

        fig, axes = self._figure(7.4, 5.2)
        ax = axes[0, 0]
        colors = {"fabric": "C0", "incremental": "C1", "hessian": "C2"}
        pooled = {m: ([], []) for m in METHODS}
        shown = []
        x_max = 0.0
        handles = []
        for key in keys:
            eps = self._branches(key)[0].eps_v
            ls, mk, _ = self._branch_style(eps)
            line = self.collect(f"{key} series", lambda r, key=key: r.shears.get(key),
                                lambda b, r: {"x": -b.series["gamma"] / b.series["eps_v"],
                                              "y": -b.series["fabric_A"] / b.series["fabric_E"]})
            ax.plot(line["x"][0], line["y"][0], color=colors["fabric"], ls=ls, lw=0.8, alpha=0.6)
            x_max = max(x_max, float(np.nanmax(line["x"][0])))
            for method in METHODS:
                def fn(b, r, method=method):
                    if not b.probe or f"{method}_A" not in b.probe:
                        return None
                    x, y, err = anisotropy_points(b, method)
                    return {"x": x, "y": y, "err_y": err}

                c = self.collect(f"{key} probes", lambda r, key=key: r.shears.get(key), fn)
                if c is None:
                    continue
                x, (y, err) = c["x"][0], c["y"]
                style = dict(mfc="white", mec=colors[method]) if method == "fabric" else dict(
                    color=colors[method])
                if method == "hessian":
                    style["ms"] = 5
                self._errorbar(ax, x, y, err if method == "incremental" or self.ensemble
                               else None, fmt=mk, ls="none", ms=style.pop("ms", 7), **style,
                               **({"ecolor": colors[method]} if method == "fabric" else {}))
                keep = (x >= -1e-12) & (x <= ELASTIC_LIMIT + 1e-9)
                shown.append(y)
                pooled[method][0].append(x[keep])
                pooled[method][1].append(y[keep])
            handles.append(Line2D([], [], color="0.3", marker=mk, ls=ls, mfc="white",
                                  label=rf"$\epsilon_v = {eps:.3g}$ (line: fabric, every step)"))
        xs = np.linspace(0, max(x_max, ELASTIC_LIMIT), 50)
        ax.plot(xs, 0.5 * xs, "k--", lw=1.2)
        handles.append(Line2D([], [], color="k", ls="--",
                              label=r"theory: $-A/E = -\gamma/(2\epsilon_v)$, slope 1/2"))
        fit_text = []
        for method in METHODS:
            if not pooled[method][0]:
                continue
            f = fit_line(np.concatenate(pooled[method][0]), np.concatenate(pooled[method][1]))
            if f is None or f.n < MIN_FIT_POINTS:
                continue
            xf = np.linspace(0, ELASTIC_LIMIT, 20)
            ax.plot(xf, f.intercept + f.slope * xf, color=colors[method], lw=1.4, ls="-.")
            ratio = 0.5 / f.slope if f.slope > 0 else float("nan")
            marker = dict(mfc="white", mec=colors[method]) if method == "fabric" else {}
            handles.append(Line2D([], [], color=colors[method], marker="o", ls="-.", **marker,
                                  label=f"{METHOD_LABEL[method]}: fit slope {f.slope:.3g}, "
                                        f"theory/fit = {ratio:.3g}"))
            fit_text.append(f"{METHOD_LABEL[method]} {f.slope:.3g} (theory/fit {ratio:.3g})")
        ax.set_xlabel(r"$-\gamma / \epsilon_v$")
        ax.set_ylabel(r"$-A / E$")
        ax.set_xlim(left=0)
        data = np.concatenate(shown) if shown else np.array([0.05])
        top = float(np.nanmax(data)) if np.any(np.isfinite(data)) else 0.05
        bottom = float(np.nanmin(data)) if np.any(np.isfinite(data)) else 0.0
        # room for the legend above the points; the theory line leaves the plot upwards
        ax.set_ylim(min(-0.02, bottom - 0.1 * (top - bottom)), 1.35 * max(top, 0.05))
        ax.legend(handles=handles, fontsize="small", loc="upper left")
        ax.set_title("Fig. 5: anisotropy modulus against shear strain / volumetric strain",
                     fontsize="medium")
        self.figures["fig5_anisotropy"] = (
            "Fig. 5 - -A/E against -gamma/eps_v for the shear branches ("
            + self._styles_text("marker") + "): method 1 (fabric, open; thin lines at every "
            "recorded step), method 2 (incremental tests, Eq. experiment1: A = -dtau/deps_v, filled, with error bars), "
            "method 3 (Hessian, small filled). Dashed: the first-order theory -A/E = "
            "-gamma/(2 eps_v), which is above the plot range beyond the data. Dash-dotted: "
            "unweighted least-squares lines with intercept over 0 <= -gamma/eps_v <= "
            f"{ELASTIC_LIMIT:g}, both branches pooled, fitted to the plotted points; slopes: "
            + "; ".join(fit_text) + ". " + self._errors_text())
        return fig

    def _p_alpha_data(self):
        """Per shear branch, the snapshots nearest P_ALPHA_AT: measured 2 pi P(alpha) (mean over
        members) and the models."""
        from .theory import GapDistribution, GapModel

        out = {}
        for key in self.shear_keys():
            first = next(b for b in self._branches(key) if b is not None)
            if not first.snapshots:
                continue
            from .conventions import strain_from_box

            strains = {}
            for name, d in first.snapshots.items():
                ev, ga = strain_from_box(np.asarray(d["box"]), np.asarray(d["box_ref"]))
                strains[name] = ga / abs(ev)
            names = []
            for target in P_ALPHA_AT:
                name = min(strains, key=lambda n: abs(strains[n] - target))
                if name not in names and abs(strains[name] - target) < 0.25 * target:
                    names.append(name)
            panels = []
            for name in names:
                hists, zs, models = [], [], {v: [] for v in GapModel.VARIANTS}
                strain = None
                for run in self.runs:
                    b = run.shears.get(key)
                    if b is None or name not in b.snapshots:
                        continue
                    law = run.member.stages[b.stages[0]].law
                    alpha, z, ev, ga = contact_angles(b.snapshots[name], law)
                    centres, dens, err = folded_density(alpha)
                    hists.append((dens, err))
                    zs.append(z)
                    strain = (ev, ga)
                    if run.gaps is not None:
                        gaps = GapDistribution.from_dict(run.gaps)
                        for v in GapModel.VARIANTS:
                            try:
                                res = GapModel(gaps, v).evaluate(ev, ga, run.kn, run.kt)
                            except ValueError:
                                continue
                            keep = (res.alpha >= 0) & (res.alpha <= np.pi / 2)
                            models[v].append((res.alpha[keep], 2 * np.pi * res.P[keep]))
                if not hists:
                    continue
                mean, sem, _, _ = mean_sem([h[0] for h in hists])
                err = sem if len(hists) > 1 else hists[0][1]
                panels.append({"centres": centres, "density": mean, "err": err,
                               "eps_v": strain[0], "gamma": strain[1], "z": float(np.mean(zs)),
                               "models": {v: (m[0][0], mean_sem([x[1] for x in m])[0])
                                          for v, m in models.items() if m}})
            if panels:
                out[key] = panels
        return out

    def _fig_p_alpha(self):
        data = self._p_alpha_data()
        if not data:
            return None
        cols = max(len(p) for p in data.values())
        rows = len(data)
        fig, axes = self._figure(3.3 * cols, 3.0 * rows + 0.6, rows, cols, sharey=True)
        for ax in axes.flat:
            ax.set_visible(False)
        for r, (key, panels) in enumerate(data.items()):
            for c, p in enumerate(panels):
                ax = axes[r, c]
                ax.set_visible(True)
                deg = np.degrees(p["centres"])
                ax.errorbar(deg, p["density"], yerr=p["err"], fmt="ko", ms=4, capsize=2,
                            label="measured contacts")
                R = p["gamma"] / p["eps_v"]
                a = np.linspace(0, np.pi / 2, 91)
                if -1.0 <= R <= 0.0:
                    ax.plot(np.degrees(a), 1 + R * np.cos(2 * a), "C0--",
                            label=r"first order $1 + (\gamma/\epsilon_v)\cos 2\alpha$")
                styles = {"gaps_only": ("C1", ":"), "with_contacts": ("C2", "-.")}
                for v, (alpha, dens) in p["models"].items():
                    color, ls = styles[v]
                    ax.plot(np.degrees(alpha), dens, color=color, ls=ls, lw=1.5,
                            label=f"gap model, {v.replace('_', ' ')}")
                ax.axhline(1.0, color="0.7", lw=0.8)
                ax.set_title(rf"$\epsilon_v = {p['eps_v']:.3g}$, $-\gamma/\epsilon_v = "
                             rf"{-R:.2f}$" + ("" if -1 <= R <= 0 else " (first order n/a)"),
                             fontsize="small")
                ax.set_xticks([0, 30, 60, 90])
                if r == rows - 1 or c >= len(data[list(data)[min(r + 1, rows - 1)]]):
                    ax.set_xlabel(r"$\alpha$ [degrees from the stretched x axis]")
                if c == 0:
                    ax.set_ylabel(r"$2\pi P(\alpha)$")
        handles, labels = [], []
        for ax in axes.flat:
            if ax.get_visible():
                h, lab = ax.get_legend_handles_labels()
                for hh, ll in zip(h, lab):
                    if ll not in labels:
                        handles.append(hh)
                        labels.append(ll)
        fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize="small")
        fig.suptitle("Contact-direction density under shear at constant volume",
                     fontsize="medium")
        self.figures["fig_p_alpha"] = (
            "Contact-direction density 2 pi P(alpha) (1 for an isotropic fabric) of stored shear "
            "states, folded onto 0 <= alpha <= 90 degrees by the biaxial symmetry (alpha -> "
            "-alpha, 180 - alpha); alpha from the x axis, the direction stretched by gamma > 0. "
            "Points: the force-bearing contacts of the state (error bars "
            + ("SEM over the members" if self.ensemble else "Poisson") + "). Dashed: the "
            "first-order model (1 + (gamma/eps_v) cos 2 alpha), defined only for "
            "-gamma/eps_v <= 1. Dotted / dash-dotted: the nonlinear gap model from the reference "
            "packing's gap distribution, without the reference contacts (gaps_only, the paper's "
            "assumption) and with them (with_contacts).")
        return fig

    def _fig_contact_density(self):
        from .theory import GapDistribution, GapModel

        comp = self._branches("compression")
        keys = self.shear_keys()
        if not comp and not keys:
            return None
        fig, axes = self._figure(12.0, 4.6, 1, 2)
        ax = axes[0, 0]

        def model_z(run, eps, gam, variant):
            if run.gaps is None:
                return np.full(len(eps), np.nan)
            m = GapModel(GapDistribution.from_dict(run.gaps), variant)
            out = []
            for e, g in zip(eps, gam):
                try:
                    out.append(m.evaluate(float(e), float(g), run.kn, run.kt).z)
                except ValueError:
                    out.append(np.nan)
            return np.array(out)

        if comp:
            def fn(b, r):
                s = b.series
                return {"x": -s["eps_v"], "z": s["z"], "dz": s["z"] - s["z"][0],
                        "with": model_z(r, s["eps_v"], s["gamma"], "with_contacts"),
                        "gaps": model_z(r, s["eps_v"], s["gamma"], "gaps_only")}

            c = self.collect("compression series", lambda r: r.compression, fn)
            x = c["x"][0]
            n = max(1, len(x) // 15)
            self._errorbar(ax, x, c["z"][0], c["z"][1], color="k", lw=1.5, errorevery=n,
                           label="measured z")
            ax.plot(x, c["with"][0], "C2-.", lw=1.5, label="gap model, with contacts")
            self._errorbar(ax, x, c["dz"][0], c["dz"][1], color="0.55", lw=1.5, errorevery=n,
                           label=r"measured $z - z(\epsilon_v = 0)$")
            ax.plot(x, c["gaps"][0], "C1:", lw=1.8, label="gap model, gaps only")
            ax.set_xlabel(r"$-\epsilon_v$ (isotropic compression)")
            ax.set_ylabel(r"coordination $z = 2N_c/N$")
            ax.set_ylim(bottom=0)
            ax.legend(fontsize="small", loc="center right")
            ax.set_title("compression", fontsize="medium")
        else:
            ax.set_visible(False)
        ax = axes[0, 1]
        if keys:
            for key in keys:
                eps = self._branches(key)[0].eps_v
                ls, _, color = self._branch_style(eps)

                def fn(b, r):
                    s = b.series
                    return {"x": s["gamma"] / abs(b.eps_v), "z": s["z"],
                            "with": model_z(r, s["eps_v"], s["gamma"], "with_contacts")}

                c = self.collect(f"{key} series", lambda r, key=key: r.shears.get(key), fn)
                n = max(1, len(c["x"][0]) // 15)
                self._errorbar(ax, c["x"][0], c["z"][0], c["z"][1], color=color, ls=ls, lw=1.5,
                               errorevery=n, label=rf"measured, $\epsilon_v = {eps:.3g}$")
                ax.plot(c["x"][0], c["with"][0], color=color, ls=(0, (1, 1)), lw=1.2,
                        label=rf"gap model with contacts, $\epsilon_v = {eps:.3g}$")
            ax.set_xlabel(r"$\gamma / (-\epsilon_v)$ (shear at constant volume)")
            ax.set_ylabel(r"coordination $z = 2N_c/N$")
            ax.legend(fontsize="small", loc="lower left")
            ax.set_title("shear", fontsize="medium")
        else:
            ax.set_visible(False)
        fig.suptitle("Contact density: measured and the nonlinear gap model", fontsize="medium")
        self.figures["fig_contact_density"] = (
            "Coordination z = 2 N_c / N (rattlers included) against -eps_v under compression "
            "(left) and against gamma/(-eps_v) under shear (right), with the nonlinear gap model "
            "(GapModel.evaluate(eps_v, gamma).z, the reference gap distribution shifted affinely "
            "by the strain). The gaps-only variant counts only the contacts the strain closes "
            "(the paper's reference packing has none), so it is compared with the measured z - "
            "z(eps_v = 0). z phi, the paper's contact density up to 2/(pi ell^2), is in Figs. 2 "
            "and 4.")
        return fig

    # -- markdown -------------------------------------------------------------------------------
    def claims_table(self) -> str:
        lines = ["| # | claim (Shaebani, Boberski & Wolf) | paper | measured (granmod) | error | "
                 "verdict | threshold |", "|---|---|---|---|---|---|---|"]
        for r in self.claims:
            cells = [r.number, r.claim, r.paper, r.measured, r.error, f"**{r.verdict}**",
                     r.threshold]
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        return "\n".join(lines)

    def _errors_note(self) -> str:
        if self.ensemble:
            return (f"Errors: every number is measured on each of the {len(self.runs)} members "
                    "and the table gives the mean and its standard error (SEM) over the members.")
        return ("Errors (single run): \"std over n points\" is the spread of the values over the "
                "points used (recorded steps or probed points); \"fit s.e.\" the standard error "
                "of a least-squares slope; \"probe uncertainty\" the incremental test's own "
                "|forward - backward| difference. Run an ensemble (a folder of runs with "
                "different seeds) for standard errors over samples.")

    def _context(self) -> str:
        r = self.runs[0]
        st = next(iter(r.member.stages.values())).state
        kind = ("single run" if not self.ensemble else
                f"ensemble of {len(self.runs)} runs: " + ", ".join(m.name for m in self.members))
        law = next(iter(r.member.stages.values())).law
        return (f"{kind}; N = {st.n} disks, kn = {law.kn:g}, kt = {law.kt:g}, mu = {law.mu:g}. "
                "Signs: compression negative, P = -(s11 + s22)/2, tau = -(s11 - s22)/2, "
                "(dP, dtau) = -[[E, A], [A, G]] (deps_v, dgamma); gamma >= 0 stretches x.")

    def _definitions(self) -> str:
        return (f"Ranges: \"-eps_v >= {COMPRESSED:g}\" uses the compression steps (method 1) or "
                f"probed points (methods 2, 3) with -eps_v >= {COMPRESSED:g}; relative changes "
                "are slope x range / mean of an unweighted linear fit. Incremental probes with a "
                f"rearrangement (|forward - backward| > {PLASTIC_EVENT_FRACTION:g} x fabric E) "
                "are left out everywhere.")

    def wall_times(self) -> str:
        idx = sorted({k for m in self.members for k in m.stages})
        lines = ["| stage | type | wall time [s] |", "|---|---|---|"]
        total = []
        for k in idx:
            sts = [m.stages[k] for m in self.members if k in m.stages]
            secs = [float(st.progress["wall_seconds"]) for st in sts
                    if not st.partial and "wall_seconds" in st.progress]
            running = [st for st in sts if st.partial]
            if len(secs) == 1 and not self.ensemble:
                text = f"{secs[0]:.3g}"
            elif secs:
                text = (f"{np.mean(secs):.3g} mean over {len(secs)} members (min "
                        f"{min(secs):.3g}, max {max(secs):.3g})")
            else:
                text = "-"
            if running:
                steps = [str(st.progress.get("step", "?")) for st in running]
                text += f"; in progress ({len(running)} at step {', '.join(steps)})"
            total.append(sum(secs) / max(len(secs), 1) if secs else 0.0)
            lines.append(f"| {k} | {sts[0].type} | {text} |")
        lines.append(f"| all | | {sum(total):.3g}" + (" (sum of the means)" if self.ensemble
                                                       else "") + " |")
        return "\n".join(lines)

    def data_notes(self) -> list[str]:
        notes = list(self.notes)
        for run in self.runs[:1]:
            who = f"{run.member.name} (first member), " if self.ensemble else ""
            for key, b in run.shears.items():
                s = b.series
                if len(s["P"]) > 2 and s["P"][-1] < s["P"][0]:
                    A = b.probe.get("hessian_A_prime") if b.probe else None
                    notes.append(
                        f"{who}{key}: the pressure along the shear path falls from {s['P'][0]:.4g} to "
                        f"{s['P'][-1]:.4g} kn while z falls from {s['z'][0]:.3g} to "
                        f"{s['z'][-1]:.3g}, although the tangent modulus A' = -dP/dgamma"
                        + (f" (method 3: {np.nanmedian(A):.3g}, median)" if A is not None else "")
                        + " < 0 means dP > 0 for an elastic increment: the path's pressure drop "
                        "is plastic (contacts open), not the elastic response.")
                if abs(s["tau"][0]) > 0:
                    notes.append(f"{who}{key}: the compressed start state carries tau = "
                                 f"{s['tau'][0]:.2g} kn (a small residual anisotropy of the "
                                 f"compression, <cos 2a> = {s.get('moment_cos2', [np.nan])[0]:.3g}"
                                 "); Fig. 3 shows -tau without subtracting it.")
        if self.excluded:
            notes.append("incremental probe points left out as plastic (forward and backward "
                         "difference quotients differ by more than "
                         f"{PLASTIC_EVENT_FRACTION:g} x fabric E): " + "; ".join(self.excluded))
        return notes

    def markdown(self, out: Path) -> str:
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        parts = [f"# granmod report: {self.folder}", "",
                 f"Written by granmod {__version__} on {now}. {self._context()}", "",
                 "## Claims of the paper", "", self.claims_table(), "", self._errors_note(),
                 self._definitions(), ""]
        parts += ["## Differences from the paper", ""]
        parts += [f"- {d}" for d in self.differences] or ["- none found"]
        parts += ["", "## Missing results", ""]
        parts += [f"- {m}" for m in self.missing] or ["- none: every stage of the protocol has "
                                                      "finished and every result of the paper "
                                                      "is present"]
        parts += ["", "## Figures", ""]
        for name in FIGURES:
            if name in self.figures:
                parts += [f"### {name}", "", f"![{name}]({name}.png) ([PDF]({name}.pdf))", "",
                          self.figures[name], ""]
        absent = [n for n in FIGURES if n not in self.figures]
        if absent:
            parts += ["Not drawn (no data): " + ", ".join(absent) + ".", ""]
        parts += ["## Notes on the data", ""]
        parts += [f"- {n}" for n in self.data_notes()] or ["- none"]
        parts += ["", "## Stage wall times", "", self.wall_times(), ""]
        return "\n".join(parts)

    def claims_document(self, command: str) -> str:
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        parts = ["# The paper's claims against granmod's measurements", "",
                 f"Generated by `{command}` (granmod {__version__}, {now}); do not edit by hand, "
                 "rerun the command.", "", f"Data: `{self.folder}`, {self._context()}", "",
                 self.claims_table(), "", self._errors_note(), self._definitions(), "",
                 "## Differences from the paper", ""]
        parts += [f"- {d}" for d in self.differences] or ["- none found"]
        parts += ["", "## Missing results", ""]
        parts += [f"- {m}" for m in self.missing] or ["- none"]
        return "\n".join(parts) + "\n"


def write_report(folder, out=None, claims_doc=None, command: str | None = None) -> list[Path]:
    """Measure the run or ensemble in ``folder`` and write figures (PNG, PDF) and report.md to
    ``out`` (default ``<folder>/report``), and the claims document to ``claims_doc`` if given.
    Returns the paths written."""
    rep = Report(folder).compute()
    out = Path(out) if out is not None else Path(folder) / "report"
    written = rep.write(out)
    if claims_doc is not None:
        claims_doc = Path(claims_doc)
        text = rep.claims_document(command or f"granmod report {folder} --claims-doc {claims_doc}")
        try:
            claims_doc.parent.mkdir(parents=True, exist_ok=True)
            claims_doc.write_text(text)
        except OSError as exc:
            raise InputError(f"--claims-doc {claims_doc}: cannot write "
                             f"({exc.strerror or exc})") from None
        written.append(claims_doc)
    return written
