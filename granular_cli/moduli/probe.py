"""One entry point for the moduli of a state by any of the methods, as a flat dict."""

from __future__ import annotations

from ..simulation import Simulation
from ..state import ContactLaw, State
from .fabric import fabric_moduli
from .hessian import hessian_moduli
from .incremental import DEFAULT_DELTA, incremental_moduli


def _fabric(state, law, mode, delta, ftol, threads):
    return fabric_moduli(Simulation(state.copy(), law))


def _incremental(state, law, mode, delta, ftol, threads):
    return incremental_moduli(state, law, mode=mode, delta=delta, ftol=ftol, threads=threads)


def _hessian(state, law, mode, delta, ftol, threads):
    # The linear response is that of an equilibrium state: relax a copy to the same tolerance as
    # the incremental tests' reference state (a no-op for a state already relaxed to ftol).
    sim = Simulation(state.copy(), law, threads=threads)
    res = sim.relax(ftol=ftol, max_iter=500_000)
    out = hessian_moduli(sim)
    out["relax_converged"] = float(res.converged)
    return out


METHODS = {"fabric": _fabric, "incremental": _incremental, "hessian": _hessian}


def probe_state(state: State, law: ContactLaw, methods, mode: str = "both", delta: float = DEFAULT_DELTA,
                ftol: float = 1e-8, threads: int = 1) -> dict[str, float]:
    """``{method}_{E,G,A,A_prime,...}`` for each method, plus z, phi, eps_v, gamma, P, tau."""
    sim = Simulation(state.copy(), law)
    obs = sim.observables()
    out = {k: float(obs[k]) for k in ("z", "z_nonrattler", "phi", "eps_v", "gamma", "P", "tau")}
    for method in methods:
        for key, value in METHODS[method](state, law, mode, delta, ftol, threads).items():
            out[f"{method}_{key}"] = float(value)
    return out
