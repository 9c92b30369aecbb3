"""What the report says about its data: the results that are missing, and notes on the data
(unreadable checkpoints, truncated ensembles, plastic probe points, the state of the paths).

Every note is written from a condition checked on the data and gives its numbers.
"""

from __future__ import annotations

import numpy as np

from .load import PAPER_EPS, STRAIN_TOL, Runs, paper_branch
from .measure import ELASTIC_LIMIT, PLASTIC_EVENT_FRACTION, plastic_points

MAX_LISTED = 12  # plastic probe values listed one by one; the rest are counted


def missing_results(runs: Runs) -> list[str]:
    """The stages of the protocol that have not run or are still running, and the results of
    the paper the data cannot give."""
    missing = []
    for member in runs.members:
        for k, kind in member.planned_stages():
            st = member.stages.get(k)
            label = f"{member.name}: " if runs.ensemble else ""
            if st is None:
                missing.append(f"{label}stage {k} ({kind}) has not run yet (no checkpoint)")
            elif st.partial:
                step = st.progress.get("step")
                missing.append(f"{label}stage {k} ({kind}) is still running (in-progress "
                               f"checkpoint" + (f" at step {step}" if step is not None else "")
                               + "): its points so far are used")
    comp = runs.branches("compression")
    if not any(st.type == "generate" for m in runs.members for st in m.stages.values()):
        missing.append("the reference packing (generate checkpoint): no gap distribution, "
                       "no nonlinear gap model in the contact-density and P(alpha) figures")
    if not comp:
        missing.append("the isotropic compression: Fig. 2 and claims 1-4 are missing")
    else:
        reach = runs.reach()
        for e in PAPER_EPS:
            if reach < -e - STRAIN_TOL:
                missing.append(f"the compression to eps_v = {e:g} (it reaches -eps_v = "
                               f"{reach:.3g})")
        if not any(b.probe for b in comp):
            missing.append("probes (methods 2 and 3) of the compression: the filled symbols "
                           "of Fig. 2 and claim 2 are missing")
    have = {paper_branch(runs.shear_eps(k)): k for k in runs.shear_keys()}
    for e in PAPER_EPS:
        if e not in have:
            missing.append(f"the shear at eps_v = {e:g}: its curves in Figs. 3-5 are missing")
            continue
        bs = runs.branches(have[e])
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
    return missing


def truncation_notes(runs: Runs) -> list[str]:
    """Branches whose members have different numbers of recorded steps or probed points (the
    figures average them truncated to the shortest)."""
    notes = []
    for key in ["compression"] + runs.shear_keys():
        bs = runs.branches(key)
        for what, tables in (("series", [b.series for b in bs]),
                             ("probes", [b.probe for b in bs if b.probe])):
            lengths = sorted({len(t["eps_v"]) for t in tables})
            if len(lengths) > 1:
                notes.append(f"{key} {what}: members have {lengths[0]} to {lengths[-1]} points; "
                             f"truncated to the shortest ({lengths[0]})")
    return notes


def _path_notes(runs: Runs) -> list[str]:
    """The pressure and the start state of the first run's shear paths."""
    notes = []
    run = runs.runs[0]
    who = f"{run.name} (first member), " if runs.ensemble else ""
    for key, b in run.shears.items():
        s = b.series
        if len(s["P"]) > 2 and s["P"][-1] < s["P"][0]:
            text = (f"{who}{key}: the pressure along the shear path falls from {s['P'][0]:.4g} "
                    f"to {s['P'][-1]:.4g} kn while z goes from {s['z'][0]:.3g} to "
                    f"{s['z'][-1]:.3g}")
            A = b.probe.get("hessian_A_prime") if b.probe else None
            a_med = float(np.nanmedian(A)) if A is not None and np.any(np.isfinite(A)) else None
            if a_med is not None and a_med < 0:
                text += (f"; method 3's tangent modulus A' = -dP/dgamma (median {a_med:.3g}) < 0 "
                         "gives dP > 0 for an elastic increment, so the drop is not elastic"
                         + (" (contacts open: z falls)" if s["z"][-1] < s["z"][0] else ""))
            notes.append(text + ".")
        if abs(s["tau"][0]) > 0:
            peak = float(np.max(np.abs(s["tau"])))
            cos2 = s.get("moment_cos2", [np.nan])[0]
            notes.append(f"{who}{key}: the compressed start state carries tau = "
                         f"{s['tau'][0]:.2g} kn ({abs(s['tau'][0]) / peak:.1%} of the largest "
                         f"|tau| on the path; <cos 2a> = {cos2:.3g}); Fig. 3 shows -tau without "
                         "subtracting it.")
    return notes


def law_notes(runs: Runs) -> list[str]:
    """A contact law other than Hooke's: the theory the report prints assumes Hooke."""
    laws = {}
    for m in runs.members:
        for st in m.stages.values():
            name = getattr(st.law, "name", "hooke")
            if st.law is not None and name != "hooke":
                laws.setdefault(name, st.law)
    return [f"the contact law is {name} (kn = {law.kn:g}, kt = {law.kt:g}): the paper's theory "
            "in this report (the first-order G/E = (1 + kt/kn)/2 and -A/E = -gamma/(2 eps_v) "
            "lines and values, the general form) assumes Hookean springs, one kn and one kt for "
            "every contact, and is evaluated with the law's coefficients; methods 1 and 3 use "
            "each contact's tangent stiffness at its overlap, (3/2) kn sqrt(R_eff d) and "
            "kt sqrt(R_eff d), so theory and measurement are not the same model"
            for name, law in sorted(laws.items())]


def data_notes(runs: Runs) -> list[str]:
    """Every note on the data, in order: the contact law, unreadable files, unused stages,
    branches not of the paper, truncated ensembles, the shear paths, plastic probe points."""
    notes = law_notes(runs)
    notes += [f"unreadable checkpoint skipped: {s}" for m in runs.members for s in m.skipped]
    for r in runs.runs:
        notes += r.notes
    for k in runs.shear_keys():
        if paper_branch(runs.shear_eps(k)) is None:
            notes.append(f"the {k} branch is not one of the paper's (eps_v = -0.04, -0.09): it "
                         "is plotted with its own eps_v")
    notes += truncation_notes(runs)
    notes += _path_notes(runs)
    excluded = []
    for name, key, p in plastic_points(runs):
        who = f"{name}, " if runs.ensemble else ""
        excluded.append(f"{who}{key}, {p['where']}: central {p['modulus']} = "
                        f"{p['value']:.4g} ± {p['err']:.2g}"
                        + (f" (loading test {p['loading']:.4g})" if p["loading"] is not None
                           else ""))
    if excluded:
        shown = excluded[:MAX_LISTED]
        more = (f"; and {len(excluded) - MAX_LISTED} more by the same rule"
                if len(excluded) > MAX_LISTED else "")
        notes.append(f"{len(excluded)} central-difference probe values left out as plastic "
                     "(forward and backward difference quotients differ by more than "
                     f"{PLASTIC_EVENT_FRACTION:g} x fabric E; the loading test is one-sided by "
                     "design and never left out): " + "; ".join(shown) + more)
    return notes
