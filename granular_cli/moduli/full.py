"""The full 2D stiffness tensor by the three methods, its symmetries and the no-torque condition.

``d sigma_ij = C_ijkl G_kl`` for a displacement-gradient increment ``G_kl = du_k/dx_l`` (all 16
components; conventions.py names them ``C1111`` ... ``C2222``, i, j the stress and k, l the
gradient, 1-based):

* method 1 (``fabric``, ``fabric_exact``): the affine fabric sum of Eq. (stiffness-tensor-1),
  ``(1/V) sum_c l^2 (kn n_i n_j n_k n_l + kt t_i n_j t_k n_l)`` with the paper's l (the mean
  diameter) or each contact's |l| (``fabric.fabric_stiffness``). The paper's general form,
  Eq. (elastictensor2) in closed form from the moments (``theory.stiffness_tensor``), equals
  ``fabric`` to round-off for any fabric; the paper's Eqs. (Caaaa)-(Cabaa)
  (``theory.stiffness_elements``, with the C1211 prefactor as corrected there) assume
  ``<sin 2a> = 0``. The disks do not turn in an affine step, so the fabric tensor is not
  torque-free: ``C1211 - C2111 = (z phi / pi) kt <sin 2a>`` and ``C1222 - C2122 = -(z phi / pi)
  kt <sin 2a>`` exactly (paper's l and phi), the paper's no-torque condition ``<sin 2a> = 0``.
* method 2 (``incremental``): central differences of ``+-delta`` affine steps along the three
  gradients the upper-triangular cell has, ``G = E_xx, E_yy, E_xy`` (simple shear), each
  relaxed by FIRE to ``ftol``. The fourth is ``E_yx = E_xy - W`` with the rigid rotation ``W =
  E_xy - E_yx``; the affine map ``I + delta W`` is a rotation of the whole packing (exactly
  objective: the stress turns by ``delta (W sigma - sigma W)``) together with the slip
  ``t . (delta W l)`` of the springs, which the disks do not follow; so ``C_ij21 = C_ij12 - (W
  sigma - sigma W)_ij - d sigma_ij / d delta`` of that slip alone (``Simulation.slip``, the
  positions kept), relaxed, measured by the same central difference. Without friction the slip
  is nothing and this is objectivity alone (``yx_from_objectivity``).
* method 3 (``hessian``): the exact linear response of the contact network
  (``hessian.hessian_stiffness``: every contact sticking, prestress included), all 16
  components.

Symmetries (``symmetry_checks``), with their exact form in this contact model:

* torque balance (``torque``: ``max_kl |C_12kl - C_21kl|``). The torque of a contact is ``a
  f_t`` (lever arm the radius, as in LAMMPS), its stress moment ``f_t |l|``, so in equilibrium
  ``s12 - s21 = (1/V) sum_c f_t,c d_c`` (``d_c`` the overlap) and ``C_12kl - C_21kl = d/dG_kl of
  that``: zero without friction, of order overlap/radius with it. ``torque_identity`` evaluates
  the right-hand side from method 3's response; ``torque_identity`` of the result is its
  residual (round-off).
* objectivity (``objectivity``: ``max_ij |C_ij12 - C_ij21 - (W sigma - sigma W)_ij|``): a rigid
  rotation turns the prestress; exact without friction, and with friction up to the slip
  ``t . (W l) = -|l|`` per unit rotation that a uniform spin of the disks, ``-(a_i + a_j)``,
  cancels only to the overlap (order overlap/radius again).
* the major symmetry (``major``) fails with prestress: without friction ``C1122 - C2211 = s22 -
  s11`` (``C1122_minus_C2211``, ``s22_minus_s11``); with friction the tangential prestress
  term makes the network's stiffness non-symmetric as well (hessian.py).

docs/probe.md lists every key of ``full_tensor`` and ``full_tensor_path``.
"""

from __future__ import annotations

import math

import numpy as np

from ..conventions import (ROTATION, TENSOR_COMPONENTS, paper_phi, pressure_shear,
                           rotation_response, strain_of_cell, tensor_components)
from ..laws import contact_stiffness
from ..simulation import Contacts, Simulation
from ..state import ContactLaw, State
from . import DEFAULT_DELTA, DEFAULT_FTOL
from .fabric import contact_moments, fabric_stiffness

TENSOR_METHODS = ("fabric", "fabric_exact", "theory", "incremental", "hessian")
# the upper-triangular gradients method 2 applies (the cell stays upper triangular)
MEASURED_GRADIENTS = ((0, 0), (1, 1), (0, 1))


def _stiffnesses(sim: Simulation, c: Contacts):
    """(kn, kt) of method 1: the law's numbers for Hooke, each contact's tangent stiffnesses
    ``[c]`` for a law whose stiffness grows with the overlap (Hertz-Mindlin: ``(3/2) kn p``,
    ``kt p``; fabric.py); kt is 0 without friction."""
    law = sim.law
    if law.model.overlap_dependent:
        kn, kt, _ = contact_stiffness(law, c, sim.state.radii)
        return kn, kt
    return law.kn, (law.kt if law.frictional else 0.0)


def fabric_tensor(sim: Simulation, c: Contacts, form: str = "paper") -> np.ndarray:
    """Method 1's ``C [2, 2, 2, 2]``: ``form`` 'paper' (l = the mean diameter) or 'exact'; with
    each contact's tangent stiffness for Hertz-Mindlin."""
    s = sim.state
    kn, kt = _stiffnesses(sim, c)
    ell = 2.0 * float(np.mean(s.radii))
    return fabric_stiffness(c, s.volume, kn, kt, ell if form == "paper" else None)


def theory_tensor(sim: Simulation, c: Contacts) -> tuple[np.ndarray, dict]:
    """The paper's general form (``theory.stiffness_tensor``) from the measured moments, z and
    phi_paper, and the paper's closed forms assuming ``<sin 2a> = 0`` (``stiffness_elements``).
    The theory assumes Hookean springs (one kn, one kt for every contact): for Hertz-Mindlin it
    is evaluated with the law's coefficients kn, kt and is not the fabric sum (``fabric``, with
    each contact's stiffness); ``full_tensor`` says so in ``theory.assumes``."""
    from ..theory import Moments, stiffness_elements, stiffness_tensor

    law, s = sim.law, sim.state
    kt = law.kt if law.frictional else 0.0
    bearing = c.fn > 0
    m = Moments.from_angles(c.angle[bearing])
    z, phi = 2.0 * int(np.sum(bearing)) / s.n, paper_phi(s)
    if not bearing.any():
        return np.zeros((2, 2, 2, 2)), {k: 0.0 for k in stiffness_elements(
            Moments.first_order(0.0), 0.0, phi, law.kn, kt)}
    return stiffness_tensor(m, z, phi, law.kn, kt), stiffness_elements(m, z, phi, law.kn, kt)


def yx_from_objectivity(C: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``C[:, :, 1, 0]`` from ``C[:, :, 0, 1]``: ``E_yx = E_xy - W``, so the response to it is
    that to simple shear less the rigid rotation's ``W sigma - sigma W``."""
    return C[:, :, 0, 1] - rotation_response(sigma)


def incremental_tensor(state: State, law: ContactLaw, delta: float = DEFAULT_DELTA,
                       ftol: float = DEFAULT_FTOL, threads: int = 1,
                       max_iter: int = 500_000) -> dict:
    """Method 2: ``C`` by central differences of ``+-delta`` steps along ``MEASURED_GRADIENTS``
    from the (relaxed) ``state``, and ``yx`` from objectivity and the rotation's slip (module
    docstring). Returns ``{"C", "sigma", "converged"}``; the state is not changed."""
    base = Simulation(state.copy(), law, threads=threads)
    res0 = base.relax(ftol=ftol, max_iter=max_iter)
    sigma0 = base.observables()["sigma"]
    C = np.zeros((2, 2, 2, 2))
    converged = res0.converged
    for k, l in MEASURED_GRADIENTS:
        stress = []
        for sign in (1.0, -1.0):
            sim = Simulation(state.copy(), law, threads=threads)
            G = np.zeros((2, 2))
            G[k, l] = sign * delta
            sim.apply_gradient(G)
            res = sim.relax(ftol=ftol, max_iter=max_iter)
            converged &= res.converged
            stress.append(sim.observables()["sigma"])
        C[:, :, k, l] = (stress[0] - stress[1]) / (2.0 * delta)
    stress = []
    for sign in (1.0, -1.0):  # the slip of a rigid rotation, the positions kept
        sim = Simulation(state.copy(), law, threads=threads)
        sim.slip(sign * delta * ROTATION)
        res = sim.relax(ftol=ftol, max_iter=max_iter)
        converged &= res.converged
        stress.append(sim.observables()["sigma"])
    C[:, :, 1, 0] = yx_from_objectivity(C, sigma0) - (stress[0] - stress[1]) / (2.0 * delta)
    return {"C": C, "sigma": sigma0, "converged": bool(converged)}


def torque_identity(sim: Simulation, c: Contacts, res) -> np.ndarray:
    """``T [2, 2]``: ``d/dG_kl [(1/V) sum_c f_t,c d_c]`` of method 3's response ``res`` (a
    ``hessian.HessianResult``), the value ``C_12kl - C_21kl`` must have in equilibrium (module
    docstring): ``sum_c (d f_t d_c + f_t d d_c) / V - (s12 - s21) delta_kl`` over the network's
    contacts, with ``d f_t = g . dl + h W`` and ``d d_c = -n . dl`` of the linearised law."""
    from ..simulation import rattlers
    from .hessian import STRAIN_COMPONENTS, _linearise

    s = sim.state
    V = s.volume
    lin = _linearise(c, sim, True)
    rattler = rattlers(s.n, c, 2 if sim.law.frictional else 3)
    keep = ~(rattler[c.i] | rattler[c.j])
    lin, overlap, ft = lin.subset(keep), c.overlap[keep], c.ft[keep]
    sigma = sim.observables(c)["sigma"]
    asym = sigma[0, 1] - sigma[1, 0]
    T = np.zeros((2, 2))
    for col, (k, m) in enumerate(STRAIN_COMPONENTS):
        u, w = res.displacements[col], res.rotations[col]
        dl = u[lin.j] - u[lin.i]
        dl[:, k] += lin.l[:, m]
        W = w[lin.i] + w[lin.j]
        dft = np.einsum("ca,ca->c", lin.g, dl) + lin.h * W
        dd = -np.einsum("ca,ca->c", lin.n, dl)
        T[k, m] = float(np.sum(dft * overlap + ft * dd)) / V - asym * (k == m)
    return T


def symmetry_checks(C: np.ndarray, sigma: np.ndarray) -> dict[str, float]:
    """The largest violation of each symmetry statement (module docstring): ``torque``
    ``max_kl |C_12kl - C_21kl|``, ``objectivity`` ``max_ij |C_ij12 - C_ij21 - (W sigma - sigma
    W)_ij|``, ``major`` ``max |C_ijkl - C_klij|``; and ``C1122_minus_C2211`` with
    ``s22_minus_s11``."""
    return {"torque": float(np.max(np.abs(C[0, 1] - C[1, 0]))),
            "objectivity": float(np.max(np.abs(C[:, :, 0, 1] - C[:, :, 1, 0]
                                               - rotation_response(sigma)))),
            "major": float(np.max(np.abs(C - np.transpose(C, (2, 3, 0, 1))))),
            "C1122_minus_C2211": float(C[0, 0, 1, 1] - C[1, 1, 0, 0]),
            "s22_minus_s11": float(sigma[1, 1] - sigma[0, 0])}


def no_torque(C_paper: np.ndarray, sim: Simulation, c: Contacts) -> dict[str, float]:
    """The paper's no-torque condition on method 1 (l = the mean diameter): ``C1211 - C2111``
    and ``C1222 - C2122`` against ``+-(z phi_paper / pi) kt <sin 2a>`` (exact), with <sin 2a>.
    With each contact's kt_c (Hertz-Mindlin) the prediction is ``(z phi_paper / pi) <kt_c sin
    2a>``, exact too."""
    s = sim.state
    _, kt = _stiffnesses(sim, c)
    bearing = c.fn > 0
    z, phi = 2.0 * int(np.sum(bearing)) / s.n, paper_phi(s)
    sin2 = contact_moments(c)["sin2"]
    if np.ndim(kt) == 0:
        predicted = z * phi * kt * sin2 / math.pi
    else:
        weighted = float(np.mean(kt[bearing] * np.sin(2.0 * c.angle[bearing]))) if bearing.any() \
            else 0.0
        predicted = z * phi * weighted / math.pi
    return {"sin2": sin2, "C1211_minus_C2111": float(C_paper[0, 1, 0, 0] - C_paper[1, 0, 0, 0]),
            "C1222_minus_C2122": float(C_paper[0, 1, 1, 1] - C_paper[1, 0, 1, 1]),
            "predicted": float(predicted)}


def full_tensor(sim: Simulation, c: Contacts | None = None, methods=TENSOR_METHODS,
                delta: float = DEFAULT_DELTA, ftol: float = DEFAULT_FTOL,
                threads: int = 1) -> dict:
    """All 16 components by each of ``methods`` (``TENSOR_METHODS``) at the relaxed state of
    ``sim`` (its history synced), with the symmetry checks of each, the stress, the paper's
    closed forms (``theory_elements``) and the no-torque check of method 1 (docs/probe.md)."""
    from .hessian import hessian_stiffness

    unknown = [m for m in methods if m not in TENSOR_METHODS]
    if unknown:
        raise ValueError(f"unknown tensor method {unknown[0]!r}; they are "
                         f"{', '.join(TENSOR_METHODS)}")
    c = c if c is not None else sim.contacts()
    sigma = sim.observables(c)["sigma"]
    out: dict = {"sigma": {"s11": float(sigma[0, 0]), "s12": float(sigma[0, 1]),
                           "s21": float(sigma[1, 0]), "s22": float(sigma[1, 1])}}
    for method in methods:
        extra: dict = {}
        if method == "fabric":
            C = fabric_tensor(sim, c, "paper")
            extra["no_torque"] = no_torque(C, sim, c)
        elif method == "fabric_exact":
            C = fabric_tensor(sim, c, "exact")
        elif method == "theory":
            C, elements = theory_tensor(sim, c)
            extra["elements"] = elements
            if sim.law.model.overlap_dependent:
                extra["assumes"] = (f"Hookean springs: evaluated with the {sim.law.name} law's "
                                    f"coefficients kn, kt, not each contact's stiffness")
        elif method == "incremental":
            m = incremental_tensor(sim.state, sim.law, delta, ftol, threads)
            C = m["C"]
            extra.update(converged=m["converged"], delta=delta)
        else:
            h = hessian_stiffness(sim, c)
            C = h.C
            T = torque_identity(sim, c, h)
            extra.update(solver=h.solver, residual=float(h.residual), affine=tensor_components(
                h.C_affine), torque_identity=float(np.max(np.abs(C[0, 1] - C[1, 0] - T))))
        out[method] = {**tensor_components(C), "symmetry": symmetry_checks(C, sigma), **extra}
    return out


def full_tensor_path(points, law: ContactLaw, methods=("fabric", "theory", "hessian"),
                     delta: float = DEFAULT_DELTA, ftol: float = DEFAULT_FTOL,
                     threads: int = 1) -> dict[str, np.ndarray]:
    """The tensor along a path: ``points`` are ``[(step, State)]`` (e.g. the snapshots of a
    simple-shear stage, ``interop.checkpoint_states``); each is relaxed to ``ftol`` first
    (``probe.reference_state``). Returns arrays ``[k]`` under the keys of docs/probe.md:
    ``step``, the strains (``eps_v``, ``gamma``, ``gamma_xy``, ``eps_xy``), ``P``, ``tau``,
    ``s12``, ``z``, ``phi_paper``, the moments ``cos2``, ``sin2``, ``sin4``, ``{method}_{Cijkl}``
    for every method and component, the no-torque check (``torque_fabric`` = fabric C1211 -
    C2111, ``torque_predicted`` = (z phi_paper / pi) kt <sin 2a>, ``torque_fabric_22`` = C1222 -
    C2122) and ``torque_{method}`` (C1211 - C2111) of the others (with hessian,
    ``torque_identity_hessian``: its residual against the moment of the tangential forces,
    ``torque_identity``), and the paper's closed form
    ``elements_C1211`` (``(z phi/(4 pi)) (kn - kt) <sin 4a>``, which assumes <sin 2a> = 0)."""
    from .probe import reference_state

    rows = []
    for step, state in points:
        ref, _ = reference_state(state, law, ftol, threads)
        c = ref.contacts()
        obs = ref.observables(c)
        s = ref.state
        strain = strain_of_cell(s.box, s.tilt, s.box_ref, s.tilt_ref)
        result = full_tensor(ref, c, tuple(dict.fromkeys(("fabric", *methods))), delta, ftol,
                             threads)
        moments = contact_moments(c)
        P, tau = pressure_shear(obs["sigma"])
        row = {"step": step, "eps_v": strain["eps_v"], "gamma": strain["gamma"],
               "gamma_xy": strain["gamma_xy"], "eps_xy": strain["eps_xy"], "P": P, "tau": tau,
               "s12": float(obs["sigma"][0, 1]), "z": 2.0 * int(np.sum(c.fn > 0)) / s.n,
               "phi_paper": paper_phi(s), "cos2": moments["cos2"], "sin2": moments["sin2"],
               "sin4": moments["sin4"]}
        for method in result:
            if method in TENSOR_METHODS:
                for name in TENSOR_COMPONENTS:
                    row[f"{method}_{name}"] = result[method][name]
                if method != "fabric":
                    row[f"torque_{method}"] = result[method]["C1211"] - result[method]["C2111"]
                if method == "hessian":
                    row["torque_identity_hessian"] = result[method]["torque_identity"]
        nt = result["fabric"]["no_torque"]
        row.update(torque_fabric=nt["C1211_minus_C2111"], torque_fabric_22=nt["C1222_minus_C2122"],
                   torque_predicted=nt["predicted"])
        if "theory" in result:
            row["elements_C1211"] = result["theory"]["elements"]["C1211"]
        rows.append(row)
    keys = list(rows[0]) if rows else []
    return {key: np.array([row[key] for row in rows], dtype=float) for key in keys}


__all__ = ["TENSOR_METHODS", "ROTATION", "fabric_tensor", "theory_tensor", "incremental_tensor",
           "symmetry_checks", "no_torque", "full_tensor", "full_tensor_path",
           "yx_from_objectivity"]
