"""The integrators as the simulation calls them, with the contact law's flags as constants.

``frictional`` and ``damped`` decide which terms of the pair law and which integrated variables
exist. Passed as values, every kernel below would carry the branches of all four combinations;
as the compile-time constants ``FRICTIONAL`` and ``DAMPED`` of these entry points, each
combination compiles its own kernels, and the pair law's loop (``rows._pair_pass``) runs on
vectors of entries. ``specialise.with_flags`` makes the copy of an entry point for one pair of
values (``laws.PairLaw.kernels``); the kernels it reaches are compiled for those values only
when a law with them runs. An entry point refuses flags other than its own.
"""

from ._config import JIT, njit
from .fire import _fire_cell_run, _fire_run
from .integrate import _md_run

# The flags of the law: constants that ``specialise.with_flags`` sets in each copy.
FRICTIONAL = True
DAMPED = True


@njit(inline="always", **JIT)
def _check_flags(frictional, damped, own_frictional, own_damped):
    # (the constants come from the caller: this function's globals are not the copies')
    if frictional != own_frictional or damped != own_damped:
        raise ValueError("a kernel was called with contact-law flags other than its own")


@njit(**JIT)
def md_run(nsteps, dt, background_damping, particles, vlist, box, law, frictional, damped,
           parallel, inc_start, inc_entries, pair_f, flags, band_share):
    """integrate._md_run (the same arguments) with the law's flags as constants."""
    _check_flags(frictional, damped, FRICTIONAL, DAMPED)
    return _md_run(nsteps, dt, background_damping, particles, vlist, box, law, FRICTIONAL,
                   DAMPED, parallel, inc_start, inc_entries, pair_f, flags, band_share)


@njit(**JIT)
def fire_run(max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box, law,
             frictional, damped, parallel, inc_start, inc_entries, pair_f, flags, out):
    """fire._fire_run (the same arguments) with the law's flags as constants."""
    _check_flags(frictional, damped, FRICTIONAL, DAMPED)
    return _fire_run(max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box, law,
                     FRICTIONAL, DAMPED, parallel, inc_start, inc_entries, pair_f, flags, out)


@njit(**JIT)
def fire_cell_run(max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box, law,
                  frictional, damped, parallel, inc_start, inc_entries, pair_f, flags, out,
                  dirs, targets, cell_v, cell_params, sigma):
    """fire._fire_cell_run (the same arguments) with the law's flags as constants."""
    _check_flags(frictional, damped, FRICTIONAL, DAMPED)
    return _fire_cell_run(max_iter, ftol, ftol_abs, fire, fire_params, particles, vlist, box,
                          law, FRICTIONAL, DAMPED, parallel, inc_start, inc_entries, pair_f,
                          flags, out, dirs, targets, cell_v, cell_params, sigma)
