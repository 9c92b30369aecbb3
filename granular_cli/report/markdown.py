"""The report as markdown: report.md (claims, differences, missing results, figures, notes, wall
times) and the claims document (docs/claims.md).

Everything here only writes what it is given; the numbers and the sentences come from
``claims``, ``differences`` and ``inventory``.
"""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

from .. import __version__
from .claims import ClaimRow
from .load import Runs
from .definitions import glossary
from .measure import COMPRESSED, ELASTIC_LIMIT, PLASTIC_EVENT_FRACTION


def cell(text: str) -> str:
    """A markdown table cell: pipes escaped."""
    return text.replace("|", "\\|")


def claims_table(rows: list[ClaimRow]) -> str:
    lines = ["| # | claim (Shaebani, Boberski & Wolf) | definition | paper | measured (granmod) | "
             "error | verdict | threshold |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [r.number, r.claim, r.definition or "-", r.paper, r.measured, r.error,
                 f"**{r.verdict}**", r.threshold]
        lines.append("| " + " | ".join(cell(c) for c in cells) + " |")
    return "\n".join(lines)


def errors_note(runs: Runs) -> str:
    if runs.ensemble:
        return (f"Errors: every number is measured on each of the {len(runs.runs)} members "
                "and the table gives the mean and its standard error (SEM) over the members.")
    return ("Errors (single run): \"std over n points\" is the spread of the values over the "
            "points used (recorded steps or probed points); \"fit s.e.\" the standard error "
            "of a least-squares slope; \"own uncertainty\" the central difference's "
            "|forward - backward| (the loading test has none). Run an ensemble (a folder of "
            "runs with different seeds) for standard errors over samples.")


def context(runs: Runs) -> str:
    """One line: what the data is, N, the contact law and the sign conventions."""
    member = runs.runs[0].member
    first = next(iter(member.stages.values()))
    kind = ("single run" if not runs.ensemble else
            f"ensemble of {len(runs.runs)} runs: " + ", ".join(m.name for m in runs.members))
    law = first.law
    name = getattr(law, "name", "hooke")
    return (f"{kind}; N = {first.state.n} disks, contact law {name}, kn = {law.kn:g}, "
            f"kt = {law.kt:g}, "
            f"mu = {law.mu:g}. Signs: compression negative, P = -(s11 + s22)/2, "
            "tau = -(s11 - s22)/2, (dP, dtau) = -[[E, A'], [A, G]] (deps_v, dgamma); gamma >= 0 "
            "stretches x.")


def definitions() -> str:
    return (f"Ranges: \"-eps_v >= {COMPRESSED:g}\" uses the compression steps (method 1) or "
            f"probed points (methods 2, 3) with -eps_v >= {COMPRESSED:g}; the shear claims use "
            f"0 <= -gamma/eps_v <= {ELASTIC_LIMIT:g}, the paper's elastic range; relative changes "
            "are slope x range / mean of an unweighted linear fit on each packing (a paired "
            "change), then averaged over the packings. Each claim that depends on a definition "
            "has one row per definition; \"(paper)\" marks the paper's. " + glossary()
            + " Plastic probes: the loading test is one-sided by design and never left out; "
            "central-difference points with |forward - backward| > "
            f"{PLASTIC_EVENT_FRACTION:g} x fabric E are left out (Notes on the data).")


def wall_times(runs: Runs) -> str:
    members = runs.members
    idx = sorted({k for m in members for k in m.stages})
    lines = ["| stage | type | wall time [s] |", "|---|---|---|"]
    total = []
    for k in idx:
        sts = [m.stages[k] for m in members if k in m.stages]
        secs = [float(st.progress["wall_seconds"]) for st in sts
                if not st.partial and "wall_seconds" in st.progress]
        running = [st for st in sts if st.partial]
        if len(secs) == 1 and not runs.ensemble:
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
    lines.append(f"| all | | {sum(total):.3g}" + (" (sum of the means)" if runs.ensemble
                                                   else "") + " |")
    return "\n".join(lines)


def _bullets(items: list[str], empty: str) -> list[str]:
    return [f"- {x}" for x in items] or [f"- {empty}"]


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def report_markdown(runs: Runs, rows: list[ClaimRow], differences: list[str],
                    missing: list[str], notes: list[str], figures: dict[str, str],
                    figure_names, sections: list[tuple[str, str]] = ()) -> str:
    """report.md: ``figures`` maps the drawn figures' names to their captions, in the order of
    ``figure_names`` (all figures the report knows; those not drawn are listed); ``sections``
    are (title, markdown) put before the figures."""
    parts = [f"# granmod report: {runs.folder}", "",
             f"Written by granmod {__version__} on {_now()}. {context(runs)}", "",
             "## Claims of the paper", "", claims_table(rows), "", errors_note(runs),
             definitions(), "", "## Differences from the paper", ""]
    parts += _bullets(differences, "none found")
    parts += ["", "## Missing results", ""]
    parts += _bullets(missing, "none: every stage of the protocol has finished and every "
                               "result of the paper is present")
    for title, body in sections:
        parts += ["", f"## {title}", "", body]
    parts += ["", "## Figures", ""]
    for name in figure_names:
        if name in figures:
            parts += [f"### {name}", "", f"![{name}]({name}.png) ([PDF]({name}.pdf))", "",
                      figures[name], ""]
    absent = [n for n in figure_names if n not in figures]
    if absent:
        parts += ["Not drawn (no data): " + ", ".join(absent) + ".", ""]
    parts += ["## Notes on the data", ""]
    parts += _bullets(notes, "none")
    parts += ["", "## Stage wall times", "", wall_times(runs), ""]
    return "\n".join(parts)


def claims_document(runs: Runs, rows: list[ClaimRow], differences: list[str],
                    missing: list[str], command: str) -> str:
    """The claims document: the table, the differences and the missing results."""
    parts = ["# The paper's claims against granmod's measurements", "",
             f"Generated by `{command}` (granmod {__version__}, {_now()}); do not edit by hand, "
             "rerun the command.", "", f"Data: `{runs.folder}`, {context(runs)}", "",
             claims_table(rows), "", errors_note(runs), definitions(), "",
             "## Differences from the paper", ""]
    parts += _bullets(differences, "none found")
    parts += ["", "## Missing results", ""]
    parts += _bullets(missing, "none")
    return "\n".join(parts) + "\n"
