"""The report's figures: each a function ``(runs) -> (Figure, caption)``, or None without data.

Figures are ``matplotlib.figure.Figure`` objects on an Agg canvas (no pyplot, no backend
switch), so drawing never touches global state; the caption is written from the same numbers
the figure shows and names the definitions its data uses (``definitions``): the paper's figures
show method 1 with l (the mean diameter, open symbols) and method 2 as the loading test (filled
symbols), with method 3 sticking (crosses) added; Fig. 5 shows A and A' side by side and method 1
with l and with |l|.

To add a figure, write such a function and list it in ``FIGURES``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .definitions import ANISOTROPY_TEXT, glossary, label
from .figures_base import (DEF_STYLE, branch_style, diameter_factor, errorbar, errors_text,
                           figure_with_axes, styles_text)
from .figures_contacts import fig_contact_density, fig_p_alpha
from .figures_full import fig_full_tensor
from .load import Runs, paper_branch
from .measure import (ELASTIC_LIMIT, MIN_FIT_POINTS, PLASTIC_EVENT_FRACTION, anisotropy_points,
                      anisotropy_table, branch_of, change_from_start, collect, elastic, has,
                      per_zphi, table_zphi, values)
from .rules import BETA_PAPER, SATURATED
from .stats import fit_line, fmt
from .stress import branch_plateaus, collapse, curve, exponent, member_betas, member_names

MOD_COLOR = {"E": "C0", "G": "C3"}
MOD_MARK = {"E": "o", "G": "^"}
LEVEL_PROBES = ("fabric", "incremental", "hessian")  # the probed definitions the panels show

PANEL_DEFINITIONS = (
    "Definitions shown: method 1 (fabric) with the paper's l = mean diameter (full line at every "
    "recorded step, open symbols at the probed points) and with each contact's |l| (thin dashed "
    "line); method 2 as the paper's one-sided loading test (filled symbols; E = -dP/deps_v of "
    "Eq. experiment1, G = -dtau/dgamma of Eq. experiment2); method 3 with every contact sticking "
    "(crosses). The central-difference and sliding variants are in the claims table.")


# -- Figs. 2 and 4: moduli per contact density ----------------------------------------------------

def _x(t, xname):
    return -np.asarray(t["eps_v"]) if xname == "eps_v" else np.asarray(t["gamma"])


def moduli_panel(ax, runs: Runs, key: str, xname: str, change: bool = False):
    """Moduli per z phi (or, with ``change``, their paired change from the branch's first
    point) along a branch, with z phi on a right axis for the levels."""
    from matplotlib.lines import Line2D

    def line_fn(b, r):
        out = {"x": _x(b.series, xname), "zphi": table_zphi(b.series)}
        for d in ("fabric", "fabric_exact"):
            for mod in ("E", "G"):
                got = change_from_start(b, d, mod, r.kn, xname)
                if got is not None:
                    out[f"{d}_{mod}"] = got[2] if change else got[1]
        return out

    def probe_fn(b, r):
        if not b.probe:
            return None
        out = {"x": _x(b.probe, xname)}
        for d in LEVEL_PROBES:
            for mod in ("E", "G"):
                if not has(b.probe, d, mod):
                    continue
                v, _ = values(b.probe, d, mod)
                y = per_zphi(v, table_zphi(b.probe), r.kn)
                out[f"{d}_{mod}"] = y - y[0] if change else y
        return out

    line = collect(runs, branch_of(key), line_fn)
    pts = collect(runs, branch_of(key), probe_fn)
    every = None
    if line is not None:
        every = max(1, len(line["x"][0]) // 15)
        for mod in ("E", "G"):
            for d, ls, lw in (("fabric", "-", 1.2), ("fabric_exact", "--", 0.8)):
                if f"{d}_{mod}" in line:
                    v, e = line[f"{d}_{mod}"]
                    errorbar(ax, line["x"][0], v, e, color=MOD_COLOR[mod], lw=lw, ls=ls,
                             errorevery=every)
    if pts is not None:
        x = pts["x"][0]
        for mod in ("E", "G"):
            c, mk = MOD_COLOR[mod], MOD_MARK[mod]
            for d in LEVEL_PROBES:
                if f"{d}_{mod}" not in pts:
                    continue
                v, e = pts[f"{d}_{mod}"]
                if d == "fabric":
                    ax.plot(x, v, mk, mfc="white", mec=c, ms=7, ls="none")
                elif d == "incremental":
                    errorbar(ax, x, v, e, fmt=mk, color=c, ms=6, ls="none")
                else:
                    errorbar(ax, x, v, e, fmt="x", color=c, ms=7, mew=1.4, ls="none")
    if change:
        ax.axhline(0.0, color="0.6", ls=":", lw=1)
        ax.set_ylabel(r"change of $M/(z\phi)$ from $\gamma = 0$ [$k_n/(2\pi)$]")
    else:
        ax.axhline(1.0, color="0.6", ls=":", lw=1)
        ax.axhline(runs.theory_GE, color="0.6", ls=":", lw=1)
        ax.set_ylabel(r"$M/(z\phi)$ [units of $k_n/(2\pi)$]")
    ax2 = None
    if line is not None and not change:
        ax2 = ax.twinx()
        errorbar(ax2, line["x"][0], line["zphi"][0], line["zphi"][1], color="k", lw=1.0,
                 errorevery=every)
        ax2.set_ylabel(r"$z\phi$ (black line, right axis)")
    handles = [Line2D([], [], color="C0", marker="o", ls="-", label="E (bulk)"),
               Line2D([], [], color="C3", marker="^", ls="-", label="G (shear)"),
               Line2D([], [], color="0.3", marker="o", mfc="white", ls="-",
                      label="M1 l (paper): line every step, open at probes"),
               Line2D([], [], color="0.3", ls="--", lw=0.8, label="M1 |l|"),
               Line2D([], [], color="0.3", marker="o", ls="none", label="M2 loading (paper)"),
               Line2D([], [], color="0.3", marker="x", ls="none", label="M3 sticking")]
    if not change:
        handles += [Line2D([], [], color="0.6", ls=":", label=r"theory: 1 (E), $(1+k_t/k_n)/2$ (G)"),
                    Line2D([], [], color="k", ls="-", label=r"$z\phi$ (right axis)")]
    return handles, ax2


def fig2_compression_moduli(runs: Runs):
    """Fig. 2: E and G per z phi against -eps_v under isotropic compression."""
    if not runs.branches("compression"):
        return None
    fig, axes = figure_with_axes(7.6, 5.2)
    ax = axes[0, 0]
    handles, ax2 = moduli_panel(ax, runs, "compression", "eps_v")
    ax.set_xlabel(r"$-\epsilon_v$ (isotropic compression, $\gamma = 0$)")
    ax.set_ylim(bottom=0)
    (ax2 or ax).legend(handles=handles, fontsize="small", loc="lower right", ncol=2)
    ax.set_title("Fig. 2: bulk and shear moduli per contact density under compression",
                 fontsize="medium")
    caption = (
        "Fig. 2 - bulk modulus E (circles) and shear modulus G (triangles) divided by z phi, "
        "in units of kn/(2 pi), i.e. 2 pi M/(kn z phi_paper), against -eps_v under isotropic "
        "compression. " + PANEL_DEFINITIONS + " Dotted: the first-order theory (1 for E, "
        "(1 + kt/kn)/2 for G); method 1 with l gives E/(z phi) = 1 exactly by construction. "
        "Black line, right axis: z phi_paper, with z = 2 N_c/N (rattlers included) and "
        "phi_paper = N pi ell^2/(4V) (granmod's sum pi a^2/V is <d^2>/<d>^2 = "
        f"{diameter_factor(runs):.5f} times it). " + errors_text(runs))
    return fig, caption


def fig4_shear_moduli(runs: Runs):
    """Fig. 4: E and G per z phi along each shear branch (top) and their paired change from
    gamma = 0 (bottom)."""
    keys = runs.shear_keys()
    if not keys:
        return None
    fig, axes = figure_with_axes(6.2 * len(keys), 9.4, 2, len(keys))
    for col, key in enumerate(keys):
        handles, _ = moduli_panel(axes[0, col], runs, key, "gamma")
        moduli_panel(axes[1, col], runs, key, "gamma", change=True)
        eps = runs.shear_eps(key)
        axes[1, col].set_xlabel(rf"$\gamma$ (shear at fixed $\epsilon_v = {eps:.3g}$)")
        axes[0, col].set_title(rf"$\epsilon_v = {eps:.3g}$"
                               + (" (the paper's Fig. 4)" if paper_branch(eps) == -0.09 else ""),
                               fontsize="medium")
        axes[1, col].set_title("paired change along each packing's path", fontsize="small")
    for row in range(2):
        lo = min(a.get_ylim()[0] for a in axes[row])
        hi = max(a.get_ylim()[1] for a in axes[row])
        for a in axes[row]:
            a.set_ylim(min(0, lo), hi)
    fig.legend(handles=handles, fontsize="small", loc="outside lower center", ncol=4)
    fig.suptitle("Fig. 4: moduli per contact density under shear at constant volume",
                 fontsize="medium")
    paired = ("the change of each member's M/(z phi) from its own gamma = 0 value, then the mean "
              "and SEM over the members" if runs.ensemble else "the change from gamma = 0")
    caption = (
        "Fig. 4 - as Fig. 2, against the shear strain gamma at fixed eps_v (the paper shows "
        "eps_v = -0.09; panels here: eps_v = "
        + ", ".join(f"{runs.shear_eps(k):.3g}" for k in keys) + "). Top: the levels (the gamma = "
        "0 point is the compression probe at that eps_v). Bottom: " + paired + ", so that a "
        "trend common to the packings is not hidden by the spread of their levels. "
        + PANEL_DEFINITIONS + " Central-difference probes whose |forward - backward| exceeds "
        f"{PLASTIC_EVENT_FRACTION:g} x fabric E are left out (listed under Notes). "
        + errors_text(runs))
    return fig, caption


# -- Fig. 3: shear stress -------------------------------------------------------------------------

def _stress_panel(ax, runs: Runs, keys, beta_of, title):
    from matplotlib.lines import Line2D

    handles = []
    for key in keys:
        eps = runs.shear_eps(key)
        e = abs(eps)
        ls, _, color = branch_style(eps)
        beta = beta_of(key)
        c = collect(runs, branch_of(key), lambda b, r, e=e, beta=beta: {
            "x": curve(b)[0], "y": curve(b)[1] / (r.kn * e ** beta)})
        x, (y, err) = c["x"][0], c["y"]
        errorbar(ax, x, y, err, color=color, ls=ls, lw=1.5, errorevery=max(1, len(x) // 20))
        handles.append(Line2D([], [], color=color, ls=ls, lw=1.5, label=rf"$\epsilon_v = {eps:.3g}$"))
        p = branch_plateaus(runs, key)
        if p is None:
            continue
        w = p["window"]
        pl = float(np.mean([m["plateau"] for m in p["members"]]))
        ax.hlines(pl / e**beta, w["start"], p["x_max"], color=color, lw=3.5, alpha=0.35)
        xs = np.linspace(0, min(1.0, p["x_max"]), 20)
        ax.plot(xs, (p["mean_intercept"] + p["mean_slope"] * xs * e) / e**beta, color=color,
                ls=":", lw=1.2)
    ax.axvline(ELASTIC_LIMIT, color="0.75", lw=1)
    ax.set_xlabel(r"$\gamma / (-\epsilon_v)$")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=min(0, ax.get_ylim()[0]))
    ax.set_title(title, fontsize="medium")
    return handles


def fig3_shear_stress(runs: Runs):
    """Fig. 3: -tau/|eps_v|^beta against gamma/(-eps_v), with the paper's beta = 1.7 and the
    fitted one, plateau windows and initial slopes."""
    keys = runs.shear_keys()
    if not keys:
        return None
    from matplotlib.lines import Line2D

    expo = exponent(runs, keys) if len(keys) >= 2 else None
    panels = [(BETA_PAPER, "scaled with the paper's exponent 1.7")]
    if expo is not None:
        panels.append((expo["beta"].value, f"scaled with the fitted exponent "
                                           f"{expo['beta'].value:.3g}"))
    fig, axes = figure_with_axes(6.4 * len(panels), 4.8, 1, len(panels))
    for ax, (beta, title) in zip(axes[0], panels):
        handles = _stress_panel(ax, runs, keys, lambda k, b=beta: b, title)
        ax.set_ylabel(rf"$-\tau / (k_n |\epsilon_v|^{{{beta:.3g}}})$")
    handles += [Line2D([], [], color="0.4", ls=":", lw=1.2,
                       label=r"initial linear fit ($-\gamma/\epsilon_v \leq 0.25$)"),
                Line2D([], [], color="0.4", lw=3.5, alpha=0.35, label="plateau window and level")]
    axes[0, 0].legend(handles=handles, fontsize="small", loc="lower right")
    fig.suptitle("Fig. 3: shear stress under biaxial shear at constant volume", fontsize="medium")
    windows = []
    for key in keys:
        p = branch_plateaus(runs, key)
        if p is not None:
            w = p["window"]
            windows.append(f"eps_v = {runs.shear_eps(key):.3g}: window -gamma/eps_v >= "
                           f"{w['start']:.2f}, slope/initial {fmt(w['ratio'], w['ratio_se'])}, "
                           + ("saturated" if w["saturated"] else "not saturated"))
    text = ""
    if expo is not None:
        d_paper = collapse(runs, keys)
        d_fit = collapse(runs, keys, dict(zip(member_names(expo), member_betas(expo))))
        text = (f" Fitted plateau exponent beta = {fmt(expo['beta'].value, expo['beta'].err)} "
                f"({expo['bound']}; {expo['beta'].how}) against the paper's {BETA_PAPER:g}; "
                "relative rms distance of the scaled curves D = "
                f"{fmt(d_paper.value, d_paper.err) if d_paper else '-'} with {BETA_PAPER:g} and "
                f"{fmt(d_fit.value, d_fit.err) if d_fit else '-'} with the fitted exponent.")
    caption = (
        "Fig. 3 - shear stress -tau in units of kn, scaled by |eps_v|^beta, against "
        "gamma/(-eps_v), for the shear paths at constant volume (" + styles_text(runs, "line")
        + "). Left: the paper's beta = 1.7; right (when two branches have plateaus): the fitted "
        "beta of tau_p ~ |eps_v|^beta. Stress: sigma_ij = (1/V) sum_c f_i l_j, compression "
        "negative, tau = -(s11 - s22)/2, so -tau > 0 as in the paper. Dotted: the initial "
        "linear fit; thick band: the plateau window (the widest window at the path's end, at "
        f"least 0.2 wide, whose slope is <= {SATURATED:g} x the initial slope; else the last "
        "0.2, not saturated) and the plateau level. " + "; ".join(windows) + "." + text
        + (" Error bars: SEM over the members." if runs.ensemble else ""))
    return fig, caption


# -- Fig. 5: anisotropy ---------------------------------------------------------------------------

FIG5_DEFINITIONS = ("fabric", "fabric_exact", "incremental", "hessian")


def _anisotropy_panel(ax, runs: Runs, keys, which):
    from matplotlib.lines import Line2D

    pooled = {d: ([], []) for d in FIG5_DEFINITIONS}
    shown, handles, x_max = [], [], ELASTIC_LIMIT
    for key in keys:
        eps = runs.shear_eps(key)
        ls, mk, _ = branch_style(eps)
        line = collect(runs, branch_of(key), lambda b, r: {
            "x": -b.series["gamma"] / b.series["eps_v"],
            "y": -b.series["fabric_A"] / b.series["fabric_E"]})
        ax.plot(line["x"][0], line["y"][0], color=DEF_STYLE["fabric"][2], ls=ls, lw=0.8,
                alpha=0.6)
        x_max = max(x_max, float(np.nanmax(line["x"][0])))
        for d in FIG5_DEFINITIONS:
            w = "A" if d in ("fabric", "fabric_exact") else which

            def fn(b, r, d=d, w=w):
                t = anisotropy_table(b, d) if b.probe else None
                if t is None or t is not b.probe or not has(t, d, w):
                    return None
                x, y, err = anisotropy_points(t, d, w)
                return {"x": x, "y": y, "err_y": err}

            c = collect(runs, branch_of(key), fn)
            if c is None:
                continue
            x, (y, err) = c["x"][0], c["y"]
            _, filled, color = DEF_STYLE[d]
            style = {"color": color} if filled else {"mfc": "white", "mec": color,
                                                     "ecolor": color}
            errorbar(ax, x, y, err, fmt=mk, ls="none", ms=5 if d == "hessian" else 7, **style)
            keep = elastic(x)
            shown.append(y)
            pooled[d][0].append(x[keep])
            pooled[d][1].append(y[keep])
        handles.append(Line2D([], [], color="0.3", marker=mk, ls=ls, mfc="white",
                              label=rf"$\epsilon_v = {eps:.3g}$ (line: M1 l, every step)"))
    xs = np.linspace(0, x_max, 50)
    ax.plot(xs, 0.5 * xs, "k--", lw=1.2)
    handles.append(Line2D([], [], color="k", ls="--",
                          label=r"theory: $-A/E = -\gamma/(2\epsilon_v)$, slope 1/2"))
    fits = []
    for d in FIG5_DEFINITIONS:
        if not pooled[d][0]:
            continue
        f = fit_line(np.concatenate(pooled[d][0]), np.concatenate(pooled[d][1]))
        if f is None or f.n < MIN_FIT_POINTS:
            continue
        _, filled, color = DEF_STYLE[d]
        xf = np.linspace(0, ELASTIC_LIMIT, 20)
        ax.plot(xf, f.intercept + f.slope * xf, color=color, lw=1.4, ls="-.")
        ratio = 0.5 / f.slope if f.slope > 0 else float("nan")
        handles.append(Line2D([], [], color=color, marker="o", ls="-.",
                              **({} if filled else {"mfc": "white"}),
                              label=f"{label(d)}: slope {f.slope:.3g}, theory/fit {ratio:.3g}"))
        fits.append(f"{label(d)} {f.slope:.3g} (theory/fit {ratio:.3g})")
    data = np.concatenate(shown) if shown else np.array([0.05])
    top = float(np.nanmax(data)) if np.any(np.isfinite(data)) else 0.05
    bottom = float(np.nanmin(data)) if np.any(np.isfinite(data)) else 0.0
    y_top = 1.35 * max(top, 0.05)
    ax.set_ylim(min(-0.02, bottom - 0.1 * (top - bottom)), y_top)
    ax.set_xlim(left=0)
    ax.set_xlabel(r"$-\gamma / \epsilon_v$")
    ax.legend(handles=handles, fontsize="x-small", loc="upper left")
    return fits, 2 * y_top < x_max


def fig5_anisotropy(runs: Runs):
    """Fig. 5: -A/E and -A'/E against -gamma/eps_v, method 1 with l and |l|, method 2 loading
    test, method 3 sticking, with pooled line fits."""
    keys = [k for k in runs.shear_keys() if any(b.probe for b in runs.branches(k))]
    if not keys:
        return None
    fig, axes = figure_with_axes(13.0, 5.6, 1, 2)
    texts = []
    for ax, which, name in zip(axes[0], ("A", "A_prime"), ("A", "A'")):
        fits, _ = _anisotropy_panel(ax, runs, keys, which)
        ax.set_ylabel(rf"$-{name}/E$")
        ax.set_title(f"{ANISOTROPY_TEXT[which]}", fontsize="medium")
        texts.append(f"{name}: " + "; ".join(fits))
    fig.suptitle("Fig. 5: anisotropy modulus against shear strain / volumetric strain",
                 fontsize="medium")
    caption = (
        "Fig. 5 - -A/E (left, A = -dtau/deps_v of Eq. experiment1, the paper's) and -A'/E "
        "(right, A' = -dP/dgamma of Eq. experiment2) against -gamma/eps_v for the shear branches "
        "(" + styles_text(runs, "marker") + "), E of the same definition. Method 1 with l (open, "
        "thin lines at every recorded step) and with |l| (open, another colour), the same in both "
        "panels (method 1 has A = A'); method 2 as the paper's loading test (filled); method 3 "
        "sticking (small filled). Dashed: the first-order theory -A/E = -gamma/(2 eps_v). "
        "Dash-dotted: least-squares lines with intercept over 0 <= -gamma/eps_v <= "
        f"{ELASTIC_LIMIT:g}, shear branches pooled; slopes: " + " | ".join(texts) + ". "
        + errors_text(runs) + " " + glossary())
    return fig, caption


# name -> figure function, in the report's order
FIGURES: dict[str, Callable] = {
    "fig2_compression_moduli": fig2_compression_moduli,
    "fig3_shear_stress": fig3_shear_stress,
    "fig4_shear_moduli": fig4_shear_moduli,
    "fig5_anisotropy": fig5_anisotropy,
    "fig_p_alpha": fig_p_alpha,
    "fig_contact_density": fig_contact_density,
    "fig_full_tensor": fig_full_tensor,
}
