"""Figures of ``granmod plot``: a stored state's force network with its contact-orientation
histogram, and the stress-strain curves of a run folder. Each figure function returns
``(Figure, caption)``; figures are drawn on an Agg canvas (``plotting.new_figure``), without
pyplot, and saved with ``plotting.save_figure``.

The drawn collections carry gids, so that callers (and tests) can find what was drawn:
``"forces"`` (one segment per force-bearing contact, from the centre of ``i`` along its branch
vector, line width proportional to ``f_n``), ``"forces-images"`` (the periodic images of the
segments that cross a face of the box, drawn from the other disk), ``"disks"``, ``"rattlers"``,
``"p-alpha"`` (the histogram bars), ``"p-alpha-fit"`` and, for a tilted cell, ``"cell"`` (the
parallelogram ``H = [[Lx, xy], [0, Ly]]``, drawn with the reduced tilt ``|xy| <= Lx/2``, the
same lattice of images; the disks are wrapped into it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .conventions import gamma_xy_of, pressure_shear, strain_from_box
from .errors import InputError
from .plotting import new_figure
from .state import ContactLaw, State

P_ALPHA_BINS = 36
# The strongest contact's line is this fraction of a mean disk diameter wide.
MAX_WIDTH_DIAMETERS = 0.4
DISK_COLOUR, RATTLER_COLOUR = "#c6dbef", "#d9d9d9"
FORCE_COLOUR, SLIDING_COLOUR = "black", "#d62728"


# -- the force network ----------------------------------------------------------------------------

def p_alpha(alpha: np.ndarray, bins: int = P_ALPHA_BINS):
    """Histogram of contact angles over [0, 2 pi), both directions of every contact (alpha and
    alpha + pi): ``(edges [bins + 1], density [bins])`` with ``sum(density * width) = 1``."""
    a = np.mod(np.concatenate([alpha, alpha + np.pi]), 2.0 * np.pi)
    edges = np.linspace(0.0, 2.0 * np.pi, bins + 1)
    counts, _ = np.histogram(a, edges)
    return edges, counts / (max(len(a), 1) * (edges[1] - edges[0]))


def _fourier(alpha: np.ndarray) -> tuple[float, float]:
    """(a_c, a_s) of the fit P(alpha) = (1 + a_c cos 2 alpha + a_s sin 2 alpha) / (2 pi)."""
    if len(alpha) == 0:
        return 0.0, 0.0
    return 2.0 * float(np.mean(np.cos(2 * alpha))), 2.0 * float(np.mean(np.sin(2 * alpha)))


def _fractional(points: np.ndarray, box, xy: float) -> np.ndarray:
    """``H^-1 x`` of points ``[k, 2]`` in the cell ``[[Lx, xy], [0, Ly]]``."""
    v = points[:, 1] / box[1]
    return np.stack([(points[:, 0] - xy * v) / box[0], v], axis=1)


def draw_force_network(ax, state: State, network, max_width: float) -> dict:
    """Disks (rattlers apart) and the force-bearing contacts of ``network`` on ``ax``, in the cell
    (``[0, Lx] x [0, Ly]``, or the parallelogram of a tilted cell with its reduced tilt; wrapped
    positions); line width ``max_width * f_n / max f_n`` points. Returns the collections by gid."""
    from matplotlib.collections import EllipseCollection, LineCollection
    from matplotlib.patches import Polygon

    from .interop.lammps import wrap_cell

    box = state.box
    w, _, xy, _ = wrap_cell(state)
    out = {}
    for gid, mask, colour in (("disks", ~network.rattler, DISK_COLOUR),
                              ("rattlers", network.rattler, RATTLER_COLOUR)):
        centres, radii = _with_images(w[mask], state.radii[mask], box, xy)
        d = 2.0 * radii
        coll = EllipseCollection(d, d, np.zeros(len(d)), units="xy", offsets=centres,
                                 offset_transform=ax.transData, facecolors=colour,
                                 edgecolors="#6b6b6b", linewidths=0.3, zorder=1)
        coll.set_gid(gid)
        ax.add_collection(coll)
        out[gid] = coll

    bearing = network.fn > 0
    i, j = network.i[bearing], network.j[bearing]
    l, fn = network.branch[bearing], network.fn[bearing]
    widths = max_width * fn / fn.max() if len(fn) else np.zeros(0)
    colours = np.where(network.sliding[bearing], SLIDING_COLOUR, FORCE_COLOUR)
    start = w[i]
    segments = np.stack([start, start + l], axis=1)
    forces = LineCollection(segments, linewidths=widths, colors=colours, capstyle="round",
                            zorder=2)
    forces.set_gid("forces")
    ax.add_collection(forces)
    out["forces"] = forces
    # a segment leaving the cell is seen again, as its image, ending at the other disk
    frac = _fractional(start + l, box, xy)
    crossing = np.any((frac < 0) | (frac >= 1), axis=1)
    images = LineCollection(np.stack([w[j][crossing] - l[crossing], w[j][crossing]], axis=1),
                            linewidths=widths[crossing], colors=colours[crossing],
                            capstyle="round", zorder=2)
    images.set_gid("forces-images")
    ax.add_collection(images)
    out["forces-images"] = images
    if xy != 0.0:
        corners = np.array([[0.0, 0.0], [box[0], 0.0], [box[0] + xy, box[1]], [xy, box[1]]])
        cell = Polygon(corners, closed=True, fill=False, edgecolor="0.3", linewidth=0.8,
                       zorder=3)
        cell.set_gid("cell")
        ax.add_patch(cell)
        out["cell"] = cell
    ax.set_xlim(min(0.0, xy), box[0] + max(0.0, xy))
    ax.set_ylim(0.0, box[1])
    ax.set_aspect("equal")
    return out


def _with_images(centres: np.ndarray, radii: np.ndarray, box: np.ndarray, xy: float = 0.0):
    """Centres and radii with the periodic copies of the disks that cross an edge of the cell
    ``[[Lx, xy], [0, Ly]]`` (the rectangle for ``xy = 0``)."""
    # a disk of radius r reaches an edge when its fractional coordinate is within r / (the
    # cell's height across that edge): Ly across the x edges, Lx Ly / |a2| across the slanted
    margin = np.stack([radii * math.hypot(box[1], xy) / (box[0] * box[1]), radii / box[1]],
                      axis=1)
    parts_c, parts_r = [centres], [radii]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == sy == 0:
                continue
            shifted = centres + np.array([sx * box[0] + sy * xy, sy * box[1]])
            frac = _fractional(shifted, box, xy)
            near = np.all((frac + margin > 0) & (frac - margin < 1), axis=1)
            parts_c.append(shifted[near])
            parts_r.append(radii[near])
    return np.concatenate(parts_c), np.concatenate(parts_r)


def _reduced(state: State) -> float:
    from .conventions import reduced_tilt

    return reduced_tilt(state.box, state.tilt)[0] if state.tilt else 0.0


def force_network_figure(state: State, law: ContactLaw, title: str = ""):
    """The packing with its force network (left) and the polar histogram P(alpha) of the
    force-bearing contacts (right): ``(Figure, caption)``."""
    from .interop import contact_network

    net = contact_network(state, law)
    fig = new_figure(figsize=(11.0, 5.4), layout="constrained")
    ax = fig.add_subplot(1, 2, 1)
    polar = fig.add_subplot(1, 2, 2, projection="polar")
    # points per length unit of the packing panel (about 4.8 in tall or 5.2 in wide)
    width = state.box[0] + abs(_reduced(state))
    scale = min(5.2 * 72 / width, 4.8 * 72 / state.box[1])
    max_width = float(np.clip(MAX_WIDTH_DIAMETERS * 2 * np.mean(state.radii) * scale, 0.3, 12))
    draw_force_network(ax, state, net, max_width)
    eps_v, gamma = strain_from_box(state.box, state.box_ref)
    bearing = net.fn > 0
    n_bearing, n_sliding = int(bearing.sum()), int((net.sliding & bearing).sum())
    n_rattlers = int(net.rattler.sum())
    P, tau = pressure_shear(net.sigma)
    fn_max = float(net.fn.max()) if net.count else 0.0
    g_xy = gamma_xy_of(state.box, state.tilt, state.box_ref, state.tilt_ref)
    shear_xy = f", gamma_xy = {g_xy:.5g}" if state.tilted else ""
    ax.set_title(title or f"eps_v = {eps_v:.4g}, gamma = {gamma:.4g}{shear_xy}", fontsize=10)
    ax.set_xlabel("x")
    ax.set_ylabel("y")

    alpha = net.angle[bearing]
    edges, density = p_alpha(alpha)
    width = edges[1] - edges[0]
    bars = polar.bar(edges[:-1], density, width=width, align="edge", color="#9ecae1",
                     edgecolor="#3182bd", linewidth=0.5)
    for bar in bars:
        bar.set_gid("p-alpha")
    ac, as_ = _fourier(alpha)
    t = np.linspace(0.0, 2.0 * np.pi, 361)
    (fit,) = polar.plot(t, (1 + ac * np.cos(2 * t) + as_ * np.sin(2 * t)) / (2 * np.pi),
                        color="#08519c", linewidth=1.2)
    fit.set_gid("p-alpha-fit")
    polar.set_title("P(alpha) of the force-bearing contacts", fontsize=10)
    a = math.hypot(ac, as_)
    theta = 0.5 * math.degrees(math.atan2(as_, ac)) if a > 0 else 0.0
    caption = (
        f"Left: the {state.n} disks (rattlers, {n_rattlers}, in grey) and the {n_bearing} "
        f"force-bearing contacts, each a line from a disk's centre along the branch vector, of "
        f"width proportional to its normal force (the largest, f_n = {fn_max:.4g}, "
        f"{max_width:.2g} pt); {n_sliding} sliding contacts (|f_t| at mu f_n) in red. Lines "
        f"leaving the periodic {'cell' if state.tilt else 'box'} appear again at the other "
        + (f"edge (the tilted cell, drawn as its parallelogram with the reduced tilt xy = "
           f"{_reduced(state):.4g}: the same lattice of images as its tilt {state.tilt:.4g}). "
           if state.tilt else "face. ")
        + f"Right: the contact-orientation "
        f"density P(alpha) ({P_ALPHA_BINS} bins, both directions of each contact, "
        f"integral 1) with the fit (1 + a cos 2(alpha - theta)) / 2 pi, a = {a:.3f}, theta = "
        f"{theta:.1f} deg. State: eps_v = {eps_v:.5g}, gamma = {gamma:.5g}{shear_xy}, "
        f"P = {P:.4g}, "
        f"tau = {tau:.4g} (units of kn).")
    return fig, caption


# -- stress-strain curves of a run folder ---------------------------------------------------------

@dataclass
class StageCurve:
    """One stage's recorded path: ``coordinate`` is "eps_v", "gamma" or "gamma_xy" (a simple
    shear of the tilted cell), the one that changes most."""

    path: Path
    stage: str
    stage_index: int
    complete: bool
    coordinate: str
    eps_v: np.ndarray
    gamma: np.ndarray
    P: np.ndarray
    tau: np.ndarray
    gamma_xy: np.ndarray | None = None


SERIES = ("eps_v", "gamma", "P", "tau")


def run_curves(folder) -> list[StageCurve]:
    """The stress-strain paths of the checkpoints of a run folder (``*.h5`` with the series
    eps_v, gamma, P and tau and at least two rows), by stage index."""
    from .checkpoint import load_checkpoint, read_attrs

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    curves = []
    for path in sorted(folder.glob("*.h5")):
        attrs = read_attrs(path)
        ck = load_checkpoint(path)
        if not all(k in ck.series for k in SERIES) or len(ck.series["P"]) < 2:
            continue
        s = {k: np.asarray(ck.series[k], float) for k in SERIES}
        if "gamma_xy" in ck.series:
            s["gamma_xy"] = np.asarray(ck.series["gamma_xy"], float)
        spans = {k: float(np.ptp(s[k])) for k in ("eps_v", "gamma", "gamma_xy") if k in s}
        coordinate = max(spans, key=lambda k: (spans[k], k == "eps_v"))  # ties: eps_v
        curves.append(StageCurve(path, str(attrs["stage"]), int(attrs["stage_index"]),
                                 bool(attrs["complete"]), coordinate, **s))
    if not curves:
        raise InputError(f"{folder}: no checkpoint with a recorded path (series eps_v, gamma, P "
                         f"and tau)")
    return sorted(curves, key=lambda c: (c.stage_index, c.path.name))


def stress_strain_figure(folder):
    """P and tau against -eps_v (compression stages), against gamma (shear stages) and against
    gamma_xy (simple shear) of a run folder: ``(Figure, caption)``."""
    curves = run_curves(folder)
    panels = [c for c in ("eps_v", "gamma", "gamma_xy") if any(k.coordinate == c for k in curves)]
    fig = new_figure(figsize=(5.2 * len(panels) + 0.6, 4.4), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    described = []
    for ax, coord in zip(axes, panels):
        for k, c in enumerate(x for x in curves if x.coordinate == coord):
            x = -c.eps_v if coord == "eps_v" else getattr(c, coord)
            colour = f"C{k % 10}"
            name = f"{c.path.stem}{'' if c.complete else ' (in progress)'}"
            ax.plot(x, c.P, "-", color=colour, label=f"P, {name}")
            ax.plot(x, c.tau, "--", color=colour, label=f"tau, {name}")
            described.append(f"{c.path.name} ({c.stage}, {len(c.P)} points, {coord} from "
                             f"{getattr(c, coord)[0]:.4g} to {getattr(c, coord)[-1]:.4g})")
        ax.set_xlabel({"eps_v": "-eps_v (compression)", "gamma": "gamma (shear)",
                       "gamma_xy": "gamma_xy (simple shear)"}[coord])
        ax.set_ylabel("stress / kn")
        ax.axhline(0.0, color="0.7", linewidth=0.6)
        ax.legend(fontsize=8)
    caption = (f"Pressure P (full lines) and shear stress tau (dashed), P = -(s11 + s22)/2, "
               f"tau = -(s11 - s22)/2, along the recorded paths of {Path(folder)}: "
               + "; ".join(described) + ".")
    return fig, caption
