"""The full stiffness tensor along a simple-shear path (``fig_full_tensor``), with the paper's
no-torque check.

Data (``path_tensor``), for each simple-shear stage of a run (``load.SimplePath``): the table of
a probe stage of it with ``mode = "full"`` if there is one (every method it ran, method 2
included), else ``moduli.full.full_tensor_path`` with methods 1 (the paper's l), the paper's
general form and 3 at the stage's stored states (its start, its snapshots, its end; at most
``MAX_PATH_POINTS`` of them, evenly spread). Both are the same numbers: ``d sigma_ij = C_ijkl
G_kl`` for a displacement gradient ``G_kl = du_k/dx_l`` (conventions.py).

The checks (``tensor_checks``) the caption's sentences come from, each with its numbers:

* method 1's no-torque identity, ``C1211 - C2111 = (z phi_paper / pi) kt <sin 2a>`` (exact:
  moduli/full.py), by its largest residual over the points;
* the paper's general form (Eq. elastictensor2 from the measured moments) against the fabric sum
  of method 1 in the three components drawn (equal for Hooke, to round-off);
* each method's ``C1211 - C2111`` (the paper's no-torque condition is ``<sin 2a> = 0``): zero to
  round-off, or its largest value and its slope against ``<sin 2a>`` next to method 1's; for
  method 3 the residual of its torque identity (the moment of the tangential forces).

"To round-off" is ``rules.ROUND_OFF`` of the tensor's scale ``max |C1111|`` (method 1).
"""

from __future__ import annotations

import numpy as np

from ..conventions import TENSOR_COMPONENTS
from .definitions import label
from .figures_base import DEF_STYLE, figure_with_axes
from .load import Runs, SimplePath
from .rules import ROUND_OFF
from .stats import fit_line

MAX_PATH_POINTS = 12  # stored states of one path the report computes the tensor at
PATH_LINES = ("-", "--", ":", "-.")  # the lines of the paths, in order
LINE_NAMES = {"-": "full", "--": "dashed", ":": "dotted", "-.": "dash-dotted"}
SHOWN = ("C1211", "C1222", "C2111")  # the components drawn against gamma_xy
COMPONENT_COLOR = {"C1211": "C0", "C1222": "C3", "C2111": "C2"}
MEASURED = ("hessian", "incremental")  # the measured methods, if present
# the definitions of the report (definitions.py, figures_base.DEF_STYLE) these methods are: the
# full tensor's method 2 is the central difference
DEFINITION = {"fabric": "fabric", "hessian": "hessian", "incremental": "incremental_central"}
METHOD_TEXT = {"fabric": "method 1 (fabric, the paper's l)", "theory": "the paper's general form",
               "hessian": "method 3 (sticking)", "incremental": "method 2 (central differences)"}


def _from_probe(table: dict | None) -> dict | None:
    """The path's arrays from a probe table of mode full (None if the table is not one)."""
    if not table or "full_fabric_C1211" not in table or "gamma_xy" not in table:
        return None
    out = {"gamma_xy": np.asarray(table["gamma_xy"], float),
           "sin2": np.asarray(table["full_fabric_no_torque_sin2"], float),
           "torque_fabric": np.asarray(table["full_fabric_no_torque_C1211_minus_C2111"], float),
           "torque_predicted": np.asarray(table["full_fabric_no_torque_predicted"], float)}
    for method in ("fabric", "theory", *MEASURED):
        if f"full_{method}_C1211" not in table:
            continue
        for name in TENSOR_COMPONENTS:
            out[f"{method}_{name}"] = np.asarray(table[f"full_{method}_{name}"], float)
        if method != "fabric":
            out[f"torque_{method}"] = out[f"{method}_C1211"] - out[f"{method}_C2111"]
    if "full_hessian_torque_identity" in table:
        out["torque_identity_hessian"] = np.asarray(table["full_hessian_torque_identity"], float)
    order = np.argsort(out["gamma_xy"], kind="stable")
    return {k: v[order] for k, v in out.items()}


def _spread(states: list, count: int) -> list:
    """At most ``count`` of ``states``, evenly spread, the first and the last kept."""
    if len(states) <= count:
        return states
    picks = np.unique(np.round(np.linspace(0, len(states) - 1, count)).astype(int))
    return [states[k] for k in picks]


def path_tensor(path: SimplePath) -> tuple[dict, str] | None:
    """(arrays, where they come from) of one simple-shear path; None with fewer than 2 points."""
    data = _from_probe(path.probe)
    if data is not None and len(data["gamma_xy"]) >= 2:
        return data, f"the probe stage of stage {path.stage} (mode full)"
    points = _spread(path.states, MAX_PATH_POINTS)
    if len(points) < 2:
        return None
    from ..moduli.full import full_tensor_path

    data = full_tensor_path(points, path.law, methods=("fabric", "theory", "hessian"))
    return data, (f"{len(points)} stored states of stage {path.stage} (its start, snapshots and "
                  f"end), computed by full_tensor_path")


def tensor_checks(data: dict) -> dict:
    """The numbers of the module docstring's checks on one path's arrays."""
    scale = float(np.nanmax(np.abs(data["fabric_C1111"])))
    tol = ROUND_OFF * scale
    out = {"points": len(data["gamma_xy"]), "scale": scale, "round_off": tol,
           "gamma_xy": (float(np.min(data["gamma_xy"])), float(np.max(data["gamma_xy"]))),
           "sin2": (float(np.min(data["sin2"])), float(np.max(data["sin2"]))),
           "identity": float(np.nanmax(np.abs(data["torque_fabric"] - data["torque_predicted"]))),
           "general_form": float(max(np.nanmax(np.abs(data[f"theory_{c}"] - data[f"fabric_{c}"]))
                                     for c in SHOWN)) if "theory_C1211" in data else None}
    torques = {}
    for method in ("fabric", *MEASURED):
        if f"torque_{method}" not in data:
            continue
        y = data[f"torque_{method}"]
        fit = fit_line(data["sin2"], y)
        torques[method] = {"max": float(np.nanmax(np.abs(y))),
                           "slope": fit.slope if fit is not None else None,
                           "zero": bool(np.nanmax(np.abs(y)) <= tol)}
    out["torque"] = torques
    if "torque_identity_hessian" in data:
        out["torque_identity_hessian"] = float(np.nanmax(data["torque_identity_hessian"]))
    return out


def _sentences(checks: dict, hooke: bool) -> list[str]:
    """The caption's statements about one path, each from its check with the numbers."""
    tol = checks["round_off"]
    rule = f"round-off: at most {ROUND_OFF:g} x max |C1111| = {tol:.2g}"
    out = []
    dev = checks["identity"]
    out.append(f"Method 1's no-torque identity C1211 - C2111 = (z phi_paper/pi) kt <sin 2a> "
               + (f"holds to round-off (largest residual {dev:.2g}; {rule})" if dev <= tol else
                  f"does not hold: largest residual {dev:.3g} ({rule})"))
    if checks["general_form"] is not None:
        dev = checks["general_form"]
        if dev <= tol:
            out.append(f"the paper's general form equals method 1 in {', '.join(SHOWN)} to "
                       f"round-off (largest difference {dev:.2g})")
        else:
            out.append(f"the paper's general form differs from method 1 by up to {dev:.3g} in "
                       f"{', '.join(SHOWN)}"
                       + ("" if hooke else " (the theory assumes Hookean springs, method 1 "
                          "here sums each contact's Hertz-Mindlin stiffness)"))
    lo, hi = checks["sin2"]
    fabric = checks["torque"].get("fabric")
    out.append(f"<sin 2a> runs from {lo:.3g} to {hi:.3g}")
    for method, t in checks["torque"].items():
        name = METHOD_TEXT[method]
        if t["zero"]:
            out.append(f"{name} is torque-free, C1211 = C2111 to round-off (largest |C1211 - "
                       f"C2111| {t['max']:.2g})")
            continue
        text = f"{name} has |C1211 - C2111| up to {t['max']:.3g}"
        if t["slope"] is not None:
            text += f", slope {t['slope']:.3g} against <sin 2a>"
            if method != "fabric" and fabric and fabric["slope"]:
                text += f" ({t['slope'] / fabric['slope']:.3g} of method 1's)"
        out.append(text)
    if "torque_identity_hessian" in checks:
        dev = checks["torque_identity_hessian"]
        out.append("method 3's C_12kl - C_21kl is the moment of the tangential forces, d/dG "
                   "(1/V) sum f_t d (the lever arm of a contact's torque is the radius) "
                   + (f"to round-off (residual {dev:.2g})" if dev <= tol else
                      f"up to a residual of {dev:.3g}"))
    return out


def _paths(runs: Runs) -> list[tuple[str, SimplePath]]:
    return [(r.name, p) for r in runs.runs for p in r.simple_shears]


def fig_full_tensor(runs: Runs):
    """The full tensor along the simple-shear paths: C1211, C1222, C2111 against gamma_xy by
    method 1, the general form and the measured methods (left), and the no-torque check, C1211 -
    C2111 against <sin 2a> (right). None without a simple-shear path."""
    from matplotlib.lines import Line2D

    found = []
    for name, path in _paths(runs):
        got = path_tensor(path)
        if got is not None:
            found.append((name, path, *got))
    if not found:
        return None
    fig, axes = figure_with_axes(13.0, 5.2, 1, 2)
    left, right = axes[0]
    scale = max(float(np.nanmax(np.abs(d["fabric_C1111"]))) for _, _, d, _ in found)
    left_lim = _limits([d[f"{m}_{c}"] for _, _, d, _ in found for c in SHOWN
                        for m in ("fabric", "theory", "hessian") if f"{m}_{c}" in d], scale)
    right_lim = _limits([d[k] for _, _, d, _ in found for k in
                         ("torque_fabric", "torque_predicted", "torque_hessian") if k in d], scale)
    outside = []  # method 2's values beyond the axes, named in the caption
    described = []
    for k, (name, path, data, source) in enumerate(found):
        x = data["gamma_xy"]
        ls = PATH_LINES[k % len(PATH_LINES)]
        for comp in SHOWN:
            color = COMPONENT_COLOR[comp]
            if f"theory_{comp}" in data:
                left.plot(x, data[f"theory_{comp}"], ls, color=color, lw=1.2)
            left.plot(x, data[f"fabric_{comp}"], "o", mfc="white", mec=color, ms=7, ls="none")
            for method in MEASURED:
                if f"{method}_{comp}" in data:
                    marker, _, _ = DEF_STYLE[DEFINITION[method]]
                    style = {"mew": 1.4} if marker in "x+" else {}
                    out = _plot_clipped(left, x, data[f"{method}_{comp}"], left_lim, marker,
                                        color=color, ms=7, ls="none", **style)
                    outside += [f"{comp} = {v:.3g} at gamma_xy = {g:.3g}" for g, v in out]
        s2 = data["sin2"]
        order = np.argsort(s2)
        right.plot(s2[order], data["torque_predicted"][order], ls, color="k", lw=1.2)
        right.plot(s2, data["torque_fabric"], "o", mfc="white", mec=DEF_STYLE["fabric"][2], ms=7,
                   ls="none")
        for method in MEASURED:
            if f"torque_{method}" in data:
                marker, _, color = DEF_STYLE[DEFINITION[method]]
                out = _plot_clipped(right, s2, data[f"torque_{method}"], right_lim, marker,
                                    color=color, ms=7, ls="none",
                                    **({"mew": 1.4} if marker in "x+" else {}))
                outside += [f"C1211 - C2111 = {v:.3g} at <sin 2a> = {s:.3g}" for s, v in out]
        hooke = getattr(path.law, "name", "hooke") == "hooke"
        checks = tensor_checks(data)
        who = f"{name}, " if runs.ensemble else ""
        lines = f"{LINE_NAMES[ls]} lines, " if len(found) > 1 else ""
        described.append(f"{who}stage {path.stage} ({lines}{checks['points']} points from "
                         f"{source}; gamma_xy {checks['gamma_xy'][0]:.3g} to "
                         f"{checks['gamma_xy'][1]:.3g}): "
                         + "; ".join(_sentences(checks, hooke)) + ".")
    left.set_ylim(*left_lim)
    right.set_ylim(*right_lim)
    for ax in (left, right):
        ax.axhline(0.0, color="0.6", ls=":", lw=1)
    left.set_xlabel(r"$\gamma_{xy} = F_{xy}/F_{yy}$ (simple shear of the tilted cell)")
    left.set_ylabel(r"$C_{ijkl}$ [units of $k_n$]")
    left.set_title("full tensor along the path", fontsize="medium")
    right.set_xlabel(r"$\langle \sin 2\alpha \rangle$ (force-bearing contacts)")
    right.set_ylabel(r"$C_{1211} - C_{2111}$ [units of $k_n$]")
    right.set_title("no-torque check", fontsize="medium")
    methods = [m for m in MEASURED if any(f"{m}_C1211" in d for _, _, d, _ in found)]
    has_theory = any("theory_C1211" in d for _, _, d, _ in found)
    handles = [Line2D([], [], color=COMPONENT_COLOR[c], ls="-", label=c) for c in SHOWN]
    if has_theory:
        handles.append(Line2D([], [], color="0.3", ls="-", label="general form (paper)"))
    handles.append(Line2D([], [], color="0.3", marker="o", mfc="white", ls="none",
                          label=f"{label('fabric')}"))
    for m in methods:
        marker = DEF_STYLE[DEFINITION[m]][0]
        handles.append(Line2D([], [], color="0.3", marker=marker, ls="none",
                              label=label(DEFINITION[m])))
    left.legend(handles=handles, fontsize="x-small", loc="best")
    rhandles = [Line2D([], [], color="k", ls="-",
                       label=r"$(z\phi/\pi)\,k_t \langle\sin 2\alpha\rangle$ (exact for M1)"),
                Line2D([], [], color=DEF_STYLE["fabric"][2], marker="o", mfc="white", ls="none",
                       label=label("fabric"))]
    for m in methods:
        marker, _, color = DEF_STYLE[DEFINITION[m]]
        rhandles.append(Line2D([], [], color=color, marker=marker, ls="none",
                               label=label(DEFINITION[m])))
    right.legend(handles=rhandles, fontsize="x-small", loc="best")
    fig.suptitle("The full stiffness tensor along simple shear, and the paper's no-torque "
                 "condition", fontsize="medium")
    caption = (
        "Full stiffness tensor along simple shear - d sigma_ij = C_ijkl du_k/dx_l "
        "(conventions.py; i, j the stress, k, l the displacement gradient), at points of each "
        "simple-shear path of the tilted cell, each state relaxed first. Left: C1211, C1222 and "
        "C2111 against gamma_xy = F_xy/F_yy; open circles method 1 with the paper's l (the mean "
        "diameter, Eq. stiffness-tensor-1), lines the paper's general form Eq. (elastictensor2) "
        "from the measured moments, z and phi_paper"
        + (", crosses method 3 (every contact sticking, prestress included)"
           if "hessian" in methods else "")
        + (", filled diamonds method 2 (central differences of +-delta, relaxed)"
           if "incremental" in methods else "")
        + ". Right: the no-torque check, C1211 - C2111 against <sin 2a> of the force-bearing "
        "contacts; the paper's closed forms assume <sin 2a> = 0, and the line is "
        "(z phi_paper/pi) kt <sin 2a>, which method 1's C1211 - C2111 equals exactly (the disks "
        "do not turn in an affine step). " + " ".join(described)
        + (f" The axes span the values of method 1, the general form and method 3 and as much "
           f"again on each side; {len(outside)} value(s) of method 2 lie beyond them, drawn as "
           f"triangles at the edge: " + "; ".join(outside) + "." if outside else ""))
    return fig, caption


def _limits(arrays, scale: float) -> tuple[float, float]:
    """The y range of the given values widened by their span on each side (at least 1e-6 of
    ``scale``, so that a range of zeros is an axis)."""
    values = np.concatenate([np.asarray(a, float).ravel() for a in arrays])
    values = values[np.isfinite(values)]
    lo, hi = (float(values.min()), float(values.max())) if len(values) else (0.0, 0.0)
    span = max(hi - lo, 1e-6 * scale, 1e-300)
    return lo - span, hi + span


def _plot_clipped(ax, x, y, lim, marker, **style) -> list[tuple[float, float]]:
    """``y`` against ``x`` where inside ``lim``; points beyond it as triangles on the edge.
    Returns the ``(x, y)`` beyond."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    inside = (y >= lim[0]) & (y <= lim[1])
    ax.plot(x[inside], y[inside], marker, **style)
    for edge, tri, mask in ((lim[1], "^", y > lim[1]), (lim[0], "v", y < lim[0])):
        if mask.any():
            ax.plot(x[mask], np.full(int(mask.sum()), edge), tri, clip_on=False,
                    **{k: v for k, v in style.items() if k != "mew"})
    return [(float(a), float(b)) for a, b in zip(x[~inside], y[~inside])]
