"""The contact law of one pair (Cundall-Strack): Hookean normal and tangential springs, Coulomb cap.

Frame: ``n`` points from particle ``i`` to its partner ``j``, ``t = (-n_y, n_x)``. The force on
``i`` is ``-f_n n + f_t t`` (and the opposite on ``j``); both particles get the torque
``a f_t``. ``vn = (v_j - v_i) . n`` (negative while approaching) and ``vt`` is the tangential
velocity of ``j``'s contact point relative to ``i``'s, ``(v_j - v_i) . t - a_i w_i - a_j w_j``.
The tangential spring ``s`` is the accumulated tangential slip of those contact points.
"""

from ._config import JIT, njit


@njit(**JIT)
def normal_force(overlap, vn, m_eff, kn, gamma_n):
    """f_n = kn d - gamma_n m_eff vn (viscous term optional; LAMMPS's gran/hooke convention)."""
    return kn * overlap - gamma_n * m_eff * vn


@njit(**JIT)
def tangential_force(spring, slip, vt, fn, m_eff, kt, mu, gamma_t):
    """(f_t, new spring, sliding) after adding the slip increment; the cap is mu |f_n|.

    When the trial force exceeds the cap the spring is rescaled so that the total tangential
    force sits on the cap (as LAMMPS's gran/hooke/history does).
    """
    s = spring + slip
    damp = gamma_t * m_eff * vt
    ft = kt * s + damp
    cap = mu * abs(fn)
    if abs(ft) > cap:
        ft = cap if ft > 0.0 else -cap
        s = (ft - damp) / kt
        return ft, s, True
    return ft, s, False
