"""The Shaebani-Boberski-Wolf theory of the moduli E, G, A of a 2D packing (PRE 2012).

Three levels, each a function of the fabric:

* first order: ``P(alpha) = (1 + R cos 2alpha) / (2pi)`` with ``R = gamma / eps_v`` (Eq.
  P_first_order), giving ``E = z phi kn / (2pi)``, ``G = z phi (kn + kt) / (4pi)``,
  ``A = z phi kn R / (4pi)`` (Eq. anisotropic_case);
* the general fabric form: the stiffness tensor of Eq. (elastictensor2),
  ``C_ijkl = (2/pi) z phi int (kn n_i n_j n_k n_l + kt t_i n_j t_k n_l) P(alpha) dalpha``, from
  the moments of any ``P(alpha)``, with ``n = (cos a, sin a)``, ``t = (-sin a, cos a)``;
* beyond first order: ``P(alpha)`` and ``z`` from a measured reference gap distribution shifted
  affinely by the strain (Eqs. Delta_xi, Q-model, P_from_Q), without linearising.

``z = 2 N_c / N`` and ``phi`` is a packing fraction. The paper's integral form holds exactly for
``phi = N pi ell^2 / (4V)`` with ``ell`` the mean diameter (``paper_phi``); for a measured state
we use the packing fraction ``sum pi a^2 / V``, which differs by ``<d^2> / <d>^2`` (1 + 8e-4 for
radii uniform in [0.95, 1.05]). Moduli are in the units of ``kn`` (2D stress).

The theory assumes Hookean contacts: one normal and one tangential stiffness, kn and kt, for
every contact (``[contact] law = "hooke"``). For the Hertz-Mindlin law a contact's stiffness
grows with its overlap (laws.py); ``compare_with_state`` then still evaluates the theory with the
law's coefficients kn, kt and says so in its notes (``HOOKE_ONLY``), while the fabric sums next
to it use each contact's tangent stiffness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .conventions import moduli_from_stiffness, paper_phi
from .errors import InputError

RANGE_TEXT = ("-1 <= gamma/eps_v <= 0 (P(alpha) = (1 + R cos 2alpha)/(2pi) must be a non-negative "
              "density; gamma >= 0 and eps_v < 0)")
PER_Z_PHI_UNITS = "per z*phi, in units of kn/(2 pi)"
HOOKE_ONLY = ("the theory assumes Hookean springs (one kn and one kt for every contact); this "
              "law is {name}, whose contacts stiffen with their overlap: the theory's columns use "
              "the law's coefficients kn = {kn:g}, kt = {kt:g}, the fabric sums each contact's "
              "tangent stiffness, so the two are not the same model")
ABSOLUTE_UNITS = "units of kn (2D stress)"


# -- input checks ------------------------------------------------------------------------------

def check_ratio(R: float, name: str = "gamma/eps_v") -> None:
    """InputError unless ``-1 <= R <= 0``, the range where the first-order P(alpha) is a density."""
    if not (math.isfinite(R) and -1.0 <= R <= 0.0):
        raise InputError(f"{name} {R:g} is outside the model's range {RANGE_TEXT}")


def check_springs(kn: float, kt: float, names: tuple[str, str] = ("kn", "kt")) -> None:
    """InputError unless ``kn > 0`` and ``kt >= 0``."""
    if not (math.isfinite(kn) and kn > 0):
        raise InputError(f"{names[0]} {kn:g} must be > 0 (normal spring constant)")
    if not (math.isfinite(kt) and kt >= 0):
        raise InputError(f"{names[1]} {kt:g} must be >= 0 (tangential spring constant)")


def check_fabric(z: float, phi: float, names: tuple[str, str] = ("z", "phi")) -> None:
    """InputError unless ``0 <= z`` and ``0 < phi <= 1``."""
    if not (math.isfinite(z) and z >= 0):
        raise InputError(f"{names[0]} {z:g} must be >= 0 (coordination number)")
    if not (math.isfinite(phi) and 0 < phi <= 1):
        raise InputError(f"{names[1]} {phi:g} must be in (0, 1] (packing fraction; the model "
                         f"holds for small overlaps)")


# -- moments of P(alpha) -----------------------------------------------------------------------

@dataclass(frozen=True)
class Moments:
    """Angular moments of the contact-direction density: ``<cos 2a>``, ``<sin 2a>``,
    ``<cos^2 2a>``, ``<sin^2 2a>``, ``<sin 4a>``; ``count`` is the number of contacts measured
    (None for a model). Only functions of 2a and 4a appear, so a contact counts once whether its
    direction is taken as alpha or alpha + pi."""

    cos2: float
    sin2: float
    cos2_sq: float
    sin2_sq: float
    sin4: float
    count: int | None = None

    @classmethod
    def first_order(cls, R: float) -> "Moments":
        """Moments of ``(1 + R cos 2a)/(2pi)``: <cos 2a> = R/2, <cos^2 2a> = <sin^2 2a> = 1/2."""
        return cls(cos2=0.5 * R, sin2=0.0, cos2_sq=0.5, sin2_sq=0.5, sin4=0.0)

    @classmethod
    def from_angles(cls, alpha: np.ndarray) -> "Moments":
        """Moments of a set of contact angles ``[c]`` (each contact once)."""
        a = np.asarray(alpha, dtype=float)
        if len(a) == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, 0)
        c2, s2 = np.cos(2 * a), np.sin(2 * a)
        return cls(float(np.mean(c2)), float(np.mean(s2)), float(np.mean(c2**2)),
                   float(np.mean(s2**2)), float(np.mean(np.sin(4 * a))), len(a))

    @classmethod
    def from_density(cls, alpha: np.ndarray, density: np.ndarray) -> "Moments":
        """Moments of a density sampled at ``alpha [k]`` in [-pi, pi] (normalised here)."""
        alpha = np.asarray(alpha, dtype=float)
        norm = periodic_integral(alpha, density)

        def avg(f):
            return periodic_integral(alpha, f * density) / norm

        c2, s2 = np.cos(2 * alpha), np.sin(2 * alpha)
        return cls(avg(c2), avg(s2), avg(c2**2), avg(s2**2), avg(np.sin(4 * alpha)))

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def angle_grid(n: int) -> np.ndarray:
    """``n`` equally spaced angles on [-pi, pi) (the endpoint pi is the same direction as -pi)."""
    return -np.pi + 2.0 * np.pi * np.arange(n) / n


def periodic_integral(alpha: np.ndarray, values: np.ndarray) -> float:
    """Trapezoidal integral over one period of a function sampled at sorted ``alpha`` in
    [-pi, pi]; the gap back to ``alpha[0] + 2pi`` is closed. On ``angle_grid(n)`` this is exact
    for trigonometric polynomials of degree < n."""
    alpha = np.asarray(alpha, dtype=float)
    values = np.asarray(values, dtype=float)
    a = np.append(alpha, alpha[0] + 2.0 * np.pi)
    v = np.append(values, values[0])
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(a)))


def first_order_density(alpha: np.ndarray, R: float) -> np.ndarray:
    """``P(alpha) = (1 + R cos 2alpha) / (2pi)``, Eq. (P_first_order)."""
    return (1.0 + R * np.cos(2.0 * np.asarray(alpha))) / (2.0 * np.pi)


# -- stiffness tensor from the fabric ---------------------------------------------------------

def stiffness_elements(m: Moments, z: float, phi: float, kn: float, kt: float) -> dict[str, float]:
    """The paper's closed forms, Eqs. (Caaaa)-(Cabaa), for fabrics with ``<sin 2a> = 0``:

    C1111 = (z phi/pi) (kn (1 + <cos 2a>) - (kn - kt)/2 <sin^2 2a>)
    C2222 = (z phi/pi) (kn (1 - <cos 2a>) - (kn - kt)/2 <sin^2 2a>)
    C1122 = C2211 = (z phi/pi) (kn - kt)/2 <sin^2 2a>
    C1211 = C2111 = -C1222 = -C2122 = (z phi/(4 pi)) (kn - kt) <sin 4a>

    The last line is Eq. (Cabaa) with the prefactor that Eq. (elastictensor2) gives: the paper
    prints z phi/pi, four times too large (cos^3 a sin a = (2 sin 2a + sin 4a)/8).
    """
    f = z * phi / math.pi
    shear = 0.5 * (kn - kt) * m.sin2_sq
    c1211 = 0.25 * f * (kn - kt) * m.sin4
    return {"C1111": f * (kn * (1 + m.cos2) - shear), "C2222": f * (kn * (1 - m.cos2) - shear),
            "C1122": f * shear, "C2211": f * shear, "C1211": c1211, "C2111": c1211,
            "C1222": -c1211, "C2122": -c1211}


def _quartic_moments(m: Moments) -> np.ndarray:
    """``<cos^p a sin^(4-p) a>`` for p = 0..4, from the moments in 2a and 4a."""
    c4 = m.cos2_sq - m.sin2_sq  # <cos 4a>
    return np.array([(3 - 4 * m.cos2 + c4) / 8, (2 * m.sin2 - m.sin4) / 8, (1 - c4) / 8,
                     (2 * m.sin2 + m.sin4) / 8, (3 + 4 * m.cos2 + c4) / 8])


def stiffness_tensor(m: Moments, z: float, phi: float, kn: float, kt: float) -> np.ndarray:
    """C_ijkl ``[2, 2, 2, 2]`` of Eq. (elastictensor2) in closed form from the moments.

    The integrand is a quartic in (cos a, sin a), so the tensor depends on P(alpha) only through
    <cos 2a>, <sin 2a>, <cos 4a> = <cos^2 2a> - <sin^2 2a> and <sin 4a>. Unlike
    ``stiffness_elements`` this keeps the <sin 2a> terms (which break C1211 = C2111), so it
    equals the fabric sum of a real packing exactly.
    """
    q = _quartic_moments(m)
    C = np.empty((2, 2, 2, 2))
    for i, j, k, l in np.ndindex(2, 2, 2, 2):
        p_n = (i == 0) + (j == 0) + (k == 0) + (l == 0)  # n = (cos, sin)
        p_t = (i == 1) + (j == 0) + (k == 1) + (l == 0)  # t = (-sin, cos)
        sign_t = (-1) ** ((i == 0) + (k == 0))
        C[i, j, k, l] = kn * q[p_n] + kt * sign_t * q[p_t]
    return (2.0 / math.pi) * z * phi * C


def stiffness_tensor_numeric(alpha: np.ndarray, density: np.ndarray, z: float, phi: float,
                             kn: float, kt: float) -> np.ndarray:
    """Eq. (elastictensor2) by quadrature of a density sampled at ``alpha [k]`` (not normalised
    here; ``periodic_integral``): the independent check of ``stiffness_tensor``."""
    alpha = np.asarray(alpha, dtype=float)
    n = np.stack([np.cos(alpha), np.sin(alpha)])
    t = np.stack([-np.sin(alpha), np.cos(alpha)])
    integrand = (kn * np.einsum("ia,ja,ka,la->ijkla", n, n, n, n)
                 + kt * np.einsum("ia,ja,ka,la->ijkla", t, n, t, n))
    C = np.empty((2, 2, 2, 2))
    for idx in np.ndindex(2, 2, 2, 2):
        C[idx] = periodic_integral(alpha, integrand[idx] * density)
    return (2.0 / math.pi) * z * phi * C


def moduli(C: np.ndarray) -> dict[str, float]:
    """E, G, A, A' of a stiffness tensor (conventions.moduli_from_stiffness) with G/E and A/E."""
    out = moduli_from_stiffness(C)
    out["G_over_E"] = out["G"] / out["E"] if out["E"] else float("nan")
    out["A_over_E"] = out["A"] / out["E"] if out["E"] else float("nan")
    return out


def general_moduli(m: Moments, z: float, phi: float, kn: float, kt: float) -> dict[str, float]:
    """E, G, A of the general form, Eq. (Unilateral-Stiffness-6): E = z phi kn/(2pi),
    G = E (<cos^2 2a> + (kt/kn) <sin^2 2a>), A = E <cos 2a>."""
    return moduli(stiffness_tensor(m, z, phi, kn, kt))


def first_order_moduli(R: float, kn: float = 1.0, kt: float = 0.5, z: float | None = None,
                       phi: float | None = None) -> dict:
    """The first-order model at ``R = gamma/eps_v``, Eq. (anisotropic_case).

    With ``z`` and ``phi`` the moduli are absolute (units of kn); without, per z phi in units of
    kn/(2 pi), the units of the paper's figures (then E = 1). Keys: E, G, A, G_over_E, A_over_E,
    units, R, kn, kt, z, phi.
    """
    check_ratio(R)
    check_springs(kn, kt)
    if (z is None) != (phi is None):
        raise InputError("z and phi go together: give both (absolute moduli) or neither (per z phi)")
    if z is not None:
        check_fabric(z, phi)
    zphi = z * phi if z is not None else 1.0
    E = zphi * kn / (2 * math.pi)
    G = zphi * (kn + kt) / (4 * math.pi)
    A = zphi * kn * R / (4 * math.pi)
    scale = 1.0 if z is not None else kn / (2 * math.pi)
    return {"E": E / scale, "G": G / scale, "A": A / scale, "G_over_E": G / E, "A_over_E": A / E,
            "units": ABSOLUTE_UNITS if z is not None else PER_Z_PHI_UNITS,
            "R": R, "kn": kn, "kt": kt, "z": z, "phi": phi}


# -- measured fabric ---------------------------------------------------------------------------

def measure_moments(sim) -> Moments:
    """Moments of the contact directions of a Simulation (each touching pair once)."""
    c = sim.contacts()
    return Moments.from_angles(c.angle[c.fn > 0])


def _ratios(values: dict) -> dict:
    out = {k: float(values[k]) for k in ("E", "G", "A") if k in values and values[k] is not None}
    E = out.get("E")
    if E:
        if "G" in out:
            out["G_over_E"] = out["G"] / E
        if "A" in out:
            out["A_over_E"] = out["A"] / E
    return out


def compare_with_state(sim, measured: dict | None = None) -> dict:
    """The theory next to a stored state: first order at the state's gamma/eps_v, the general
    form with its measured moments, the fabric sum (method 1, exact branch lengths) and the
    ``measured`` moduli (method name -> {"E", "G", "A"}), all in units of kn.

    z = 2 N_c / N (rattlers included) and phi = sum pi a^2 / V, the state's packing fraction.
    kt is the law's, or 0 for a frictionless law (no tangential springs). Returns
    {"state", "moments", "columns", "notes", "units"}; a column is None when it does not apply
    (first order outside -1 <= R <= 0), with the reason in ``notes``.
    """
    from .moduli.fabric import fabric_moduli

    s, law = sim.state, sim.law
    c = sim.contacts()
    obs = sim.observables(c)
    kn, kt = law.kn, (law.kt if law.frictional else 0.0)
    z, phi, eps_v, gamma = obs["z"], obs["phi"], obs["eps_v"], obs["gamma"]
    R = gamma / eps_v if eps_v != 0 else float("nan")
    m = Moments.from_angles(c.angle[c.fn > 0])
    notes = []
    if law.model.overlap_dependent:
        notes.append(HOOKE_ONLY.format(name=law.name, kn=law.kn, kt=kt))

    columns: dict[str, dict | None] = {"first order": None}
    if eps_v == 0:
        notes.append("first order: eps_v = 0 (the reference box), gamma/eps_v is undefined")
    elif not -1.0 <= R <= 0.0:
        notes.append(f"first order: gamma/eps_v = {R:g} is outside the model's range {RANGE_TEXT}")
    elif z > 0:
        columns["first order"] = _ratios(first_order_moduli(R, kn, kt, z, phi))
    if z > 0:
        columns["general form"] = _ratios(general_moduli(m, z, phi, kn, kt))
        columns["fabric sum (paper l)"] = _ratios(fabric_moduli(sim, c, form="paper"))
        columns["fabric sum (exact |l|)"] = _ratios(fabric_moduli(sim, c, form="exact"))
    else:
        columns["general form"] = None
        columns["fabric sum (paper l)"] = columns["fabric sum (exact |l|)"] = None
        notes.append("no contacts: the fabric moduli vanish")
    for name, values in (measured or {}).items():
        if isinstance(values, dict):
            columns[f"measured: {name}"] = _ratios(values)
    # An isotropic sample of c angles has std(<sin 2a>) = sqrt(1/(2c)): flag beyond ~4 sigma.
    if m.count and abs(m.sin2) > 3.0 / math.sqrt(m.count):
        notes.append(f"<sin 2a> = {m.sin2:.3g} is not small: the torque-free condition "
                     "Eq. (no_torque_condition) does not hold, principal axes of stress and "
                     "strain differ")
    state = {"n": s.n, "contacts": c.count, "z": z, "phi": phi, "phi_paper": paper_phi(s),
             "eps_v": eps_v, "gamma": gamma, "gamma_over_eps": R, "kn": kn, "kt": kt,
             "law": law.name}
    return {"state": state, "moments": m.as_dict(), "columns": columns, "notes": notes,
            "units": ABSOLUTE_UNITS}


# -- moduli stored in a checkpoint ----------------------------------------------------------------

def _row_of_end_state(table: dict, eps_v: float, gamma: float) -> tuple[int, bool]:
    """The probe table's row of the state (eps_v, gamma): the nearest in strain, and whether it
    is that state (to round-off of the stored strains)."""
    e, g = np.asarray(table["eps_v"], float), np.asarray(table["gamma"], float)
    distance = np.abs(e - eps_v) + np.abs(g - gamma)
    k = int(np.nanargmin(distance)) if np.isfinite(distance).any() else len(e) - 1
    return k, bool(distance[k] <= 1e-9 * max(1.0, abs(eps_v) + abs(gamma)))


def stored_moduli(ck, eps_v: float, gamma: float) -> dict | None:
    """The moduli a checkpoint stores for its end state, by variant (docs/probe.md): a probe
    stage's row of the end state in ``analysis/probe``, or a path stage's last step of its
    ``fabric_*`` series. Returns {"source", "where", "variants": {variant: {E, G, A, A_prime}}}
    or None when the checkpoint stores none."""
    from .conventions import MODULI
    from .moduli import ALL_VARIANTS

    def pick(columns: dict, k: int) -> dict:
        out = {}
        for variant in ALL_VARIANTS:
            values = {m: float(np.asarray(columns[f"{variant}_{m}"], float)[k]) for m in MODULI
                      if f"{variant}_{m}" in columns}
            values = {m: v for m, v in values.items() if math.isfinite(v)}
            if values:
                out[variant] = values
        return out

    probe = (ck.analysis or {}).get("probe")
    if isinstance(probe, dict) and "eps_v" in probe and "gamma" in probe and len(probe["eps_v"]):
        k, exact = _row_of_end_state(probe, eps_v, gamma)
        n = len(probe["eps_v"])
        step = probe.get("step")
        at = (f"path step {int(step[k])}, " if step is not None else "") + f"row {k + 1} of {n}"
        where = (f"analysis/probe, the end state's row ({at})" if exact else
                 f"analysis/probe, the row nearest the end state ({at}: eps_v = "
                 f"{float(probe['eps_v'][k]):.6g}, gamma = {float(probe['gamma'][k]):.6g})")
        variants = pick(probe, k)
        if variants:
            return {"source": "probe", "where": where, "variants": variants}
    series = ck.series or {}
    if "fabric_E" in series and len(series["fabric_E"]):
        n = len(series["fabric_E"])
        variants = pick(series, n - 1)
        if variants:
            return {"source": "series", "where": f"its series, the last step ({n - 1})",
                    "variants": variants}
    return None


def _with_stored(result: dict, stored: dict | None) -> dict:
    """The comparison with a column per stored variant (named by its source) and a note on where
    the values come from and which definition each is."""
    from .moduli import VARIANT_LABELS

    result["stored"] = stored
    if stored is None:
        result["notes"].append("no moduli stored in this checkpoint (a probe stage stores them in "
                               "analysis/probe, a compress or shear stage in its fabric_* series)")
        return result
    fresh = {}
    for variant, values in stored["variants"].items():
        E = values.get("E")
        column = {k: values[k] for k in ("E", "G", "A") if k in values}
        if E:
            if "G" in column:
                column["G_over_E"] = column["G"] / E
            if "A" in column:
                column["A_over_E"] = column["A"] / E
        fresh[f"{stored['source']}: {variant}"] = column
    result["columns"].update(fresh)
    source = stored["source"]
    result["notes"].append(f"{source}: the moduli stored in the checkpoint, from {stored['where']}")
    result["notes"] += [f"{source}: {v} = {VARIANT_LABELS.get(v, v)}" for v in stored["variants"]]
    return result


def compare_with_checkpoint(path) -> tuple[dict, object]:
    """``theory.compare_with_state`` for a checkpoint's end state, with the moduli it stores."""
    from .checkpoint import load_checkpoint

    ck = load_checkpoint(path)
    sim = ck.simulation()
    result = compare_with_state(sim)
    result["checkpoint"] = str(path)
    st = result["state"]
    return _with_stored(result, stored_moduli(ck, st["eps_v"], st["gamma"])), sim


# -- beyond first order: the gap distribution ---------------------------------------------------

@dataclass
class GapDistribution:
    """Reference-state distribution of the pair overlaps ``xi = a_i + a_j - |l|`` (xi < 0: gap).

    ``density [b]`` on ``edges [b+1]`` is pairs per particle per unit xi, each pair once, over
    ``xi > -max_gap``; 0 is an edge, and the integral over xi > 0 is ``contacts_per_particle``
    (= z/2). ``mean_branch`` is the mean of a_i + a_j over the measured pairs.
    """

    edges: np.ndarray
    density: np.ndarray
    contacts_per_particle: float
    mean_branch: float
    n_particles: int
    max_gap: float

    def to_dict(self) -> dict:
        """Plain arrays and numbers, e.g. for a checkpoint's analysis group."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "GapDistribution":
        return cls(np.asarray(d["edges"], float), np.asarray(d["density"], float),
                   float(d["contacts_per_particle"]), float(d["mean_branch"]),
                   int(d["n_particles"]), float(d["max_gap"]))


def measure_gap_distribution(state, max_gap: float, bins: int = 50) -> GapDistribution:
    """Histogram of xi over all pairs with xi > -max_gap (``bins`` bins of width max_gap/bins on
    the gap side, the same width on the overlap side up to the largest overlap)."""
    from .engine.neighbors import build  # numba: only when measuring

    if not (max_gap > 0 and bins >= 1):
        raise ValueError(f"need max_gap > 0 and bins >= 1, got {max_gap} and {bins}")
    x, a, box = state.positions, state.radii, state.box
    row_start, nbr, shift = build(x, a, box, float(max_gap))
    i = np.repeat(np.arange(state.n), np.diff(row_start))
    j = nbr.astype(np.int64)
    l = x[j] + shift * box - x[i]
    reach = a[i] + a[j]
    xi = reach - np.sqrt(np.sum(l**2, axis=1))
    keep = xi > -max_gap
    xi, reach = xi[keep], reach[keep]
    width = max_gap / bins
    top = max(1, math.ceil(float(xi.max()) / width)) if len(xi) else 1
    edges = width * np.arange(-bins, top + 1)
    counts, _ = np.histogram(xi, edges)
    return GapDistribution(edges=edges, density=counts / (state.n * width),
                           contacts_per_particle=float(np.sum(xi > 0)) / state.n,
                           mean_branch=float(np.mean(reach)) if len(reach) else float("nan"),
                           n_particles=state.n, max_gap=float(max_gap))


@dataclass
class GapModelResult:
    """The nonlinear model at one strain: ``P [k]`` on ``alpha [k]``, ``contacts [k]`` (pairs per
    particle per 2pi of angle, N(alpha)), z, the moments and A/E, G/E of the general form."""

    eps_v: float
    gamma: float
    alpha: np.ndarray
    contacts: np.ndarray
    P: np.ndarray
    z: float
    moments: Moments
    A_over_E: float
    G_over_E: float


class GapModel:
    """P(alpha) and z from the reference gap distribution shifted affinely by the strain.

    Eq. (Delta_xi): a pair at angle alpha closes by ``d xi = -l (eps_v/2 + gamma/2 cos 2alpha)``
    (``l = mean_branch``); Eq. (Q-model): ``Q(xi, alpha) = Q0(xi - d xi)``. The contacts per
    particle at angle alpha are then ``N(alpha) = int_{xi>0} Q dxi = int_{u > -d xi} Q0(u) du``,
    ``z = 2 (1/2pi) int N dalpha`` and ``P = N / int N dalpha`` (Eq. P_from_Q), evaluated without
    linearising in the strain (the shift itself is linear, as in the paper). Variants:

    * ``"gaps_only"``: the paper's assumption of a reference state without overlaps. Q0 is the
      measured distribution restricted to xi < 0; the pairs touching in the reference state are
      dropped. ``N(alpha) = int_{-d xi}^0 Q0`` where d xi > 0, else 0, so at small strain
      ``P -> (1 + (gamma/eps_v) cos 2alpha)/(2pi)`` (Eq. P_first_order).
    * ``"with_contacts"``: the reference contacts are a peak of weight ``contacts_per_particle``
      at xi = 0 that stays closed where d xi >= 0 and opens where d xi < 0, plus the gap part.
      For -1 <= gamma/eps_v <= 0 nothing opens and, at small strain, <cos 2a> is the first-order
      R/2 times ``x / (c0 + x)`` with ``c0`` the reference contacts per particle and
      ``x = Q0(0) l |eps_v| / 2`` the new ones: the isotropic reference contacts dilute the
      anisotropy.

    The gap histogram is integrated exactly (piecewise-constant density); a strain whose largest
    closing exceeds ``max_gap`` needs gaps that were not measured and raises ValueError.
    """

    VARIANTS = ("gaps_only", "with_contacts")

    def __init__(self, gaps: GapDistribution, variant: str = "gaps_only", n_alpha: int = 4096):
        if variant not in self.VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; choose one of {', '.join(self.VARIANTS)}")
        self.gaps = gaps
        self.variant = variant
        self.alpha = angle_grid(n_alpha)
        edges, density = np.asarray(gaps.edges, float), np.asarray(gaps.density, float)
        # Cumulative from -max_gap, piecewise linear: the exact integral of the histogram.
        self._edges = edges
        self._cumulative = np.concatenate([[0.0], np.cumsum(density * np.diff(edges))])
        self._at_zero = float(np.interp(0.0, edges, self._cumulative))

    def closing(self, eps_v: float, gamma: float) -> np.ndarray:
        """d xi(alpha) ``[k]`` of Eq. (Delta_xi)."""
        return -self.gaps.mean_branch * (0.5 * eps_v + 0.5 * gamma * np.cos(2 * self.alpha))

    def contacts_by_angle(self, eps_v: float, gamma: float) -> np.ndarray:
        """N(alpha) ``[k]``: contacts per particle per 2pi of angle at the strain."""
        shift = self.closing(eps_v, gamma)
        if shift.max() > -self._edges[0]:
            raise ValueError(f"strain (eps_v={eps_v:g}, gamma={gamma:g}) closes gaps up to "
                             f"{shift.max():.4g}, beyond the measured max_gap {self.gaps.max_gap:g}")
        lower = np.minimum(-shift, 0.0)
        N = self._at_zero - np.interp(lower, self._edges, self._cumulative)
        if self.variant == "with_contacts":
            N = N + self.gaps.contacts_per_particle * (shift >= 0)
        return N

    def evaluate(self, eps_v: float, gamma: float, kn: float = 1.0, kt: float = 0.5) -> GapModelResult:
        """The model at (eps_v, gamma): P(alpha), z, moments, A/E = <cos 2a>, G/E."""
        N = self.contacts_by_angle(eps_v, gamma)
        total = periodic_integral(self.alpha, N)
        z = 2.0 * total / (2.0 * np.pi)
        if total > 0:
            P = N / total
            m = Moments.from_density(self.alpha, P)
            ratios = general_moduli(m, 1.0, 1.0, kn, kt)
            A_over_E, G_over_E = ratios["A_over_E"], ratios["G_over_E"]
        else:
            P = np.full_like(N, np.nan)
            m = Moments(*(5 * [float("nan")]))
            A_over_E = G_over_E = float("nan")
        return GapModelResult(eps_v, gamma, self.alpha, N, P, z, m, A_over_E, G_over_E)
