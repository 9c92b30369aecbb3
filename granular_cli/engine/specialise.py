"""Kernels for another pair law: twins of a compiled call chain with one function swapped.

The integrators reach the pair law through jitted calls that numba resolves by global name when
it compiles them: ``integrate._md_run -> _md_loop -> rows._rows -> _pair_force`` (and
the parallel and FIRE chains alike). ``specialise(kernel, {old: new}, suffix)`` returns a twin of
``kernel`` in which every call to ``old``, direct or further down the chain, goes to ``new``:
each function of the chain that reaches ``old`` is copied (its code, with its module's globals
but the swapped names) under its name plus ``suffix`` and compiled with its own jit options, so
that numba compiles and caches it apart (cache files are named after the function, as for
``_config.twin``). Functions that do not reach ``old`` are shared.

So a contact law other than Hooke's is a separate specialisation of the whole chain: its kind is
known at compile time, the Hookean kernels are the very same functions and machine code as
without it, and neither law pays anything per pair for the other. The twins follow every change
of the sources they copy (they are made from them at run time), as long as the chain calls the
pair law through module globals, as it does.
"""

from __future__ import annotations

import types

from numba.core.dispatcher import Dispatcher

from ._config import njit


def _jitted_globals(py_func) -> dict[str, Dispatcher]:
    """The jitted functions a function names as globals (its possible callees)."""
    g = py_func.__globals__
    return {name: g[name] for name in py_func.__code__.co_names
            if isinstance(g.get(name), Dispatcher)}


def specialise(kernel: Dispatcher, swap: dict, suffix: str, _memo: dict | None = None):
    """``kernel``, or a twin of it compiled with the functions of ``swap`` (``{old: new}``
    jitted functions) replaced down its call chain; see the module docstring."""
    memo = {} if _memo is None else _memo
    for old, new in swap.items():
        if kernel is old:
            return new
    if id(kernel) in memo:
        return memo[id(kernel)]
    replaced = {}
    for name, callee in _jitted_globals(kernel.py_func).items():
        twin = specialise(callee, swap, suffix, memo)
        if twin is not callee:
            replaced[name] = twin
    if not replaced:
        memo[id(kernel)] = kernel
        return kernel
    compiled = _twin(kernel, replaced, suffix)
    memo[id(kernel)] = compiled
    return compiled


def with_flags(kernel: Dispatcher, frictional: bool, damped: bool) -> Dispatcher:
    """A copy of an entry point of engine/kernels.py (or of its twin for another law) with its
    constants ``FRICTIONAL``, ``DAMPED`` set to these values, compiled and cached apart."""
    suffix = f"_f{int(frictional)}d{int(damped)}"
    return _twin(kernel, {"FRICTIONAL": bool(frictional), "DAMPED": bool(damped)}, suffix)


def _twin(kernel: Dispatcher, names: dict, suffix: str) -> Dispatcher:
    """``kernel``'s function with the module globals ``names`` replaced, under its name plus
    ``suffix``, jitted with its options."""
    f = kernel.py_func
    scope = dict(f.__globals__)
    scope.update(names)
    copy = types.FunctionType(f.__code__, scope, f.__name__ + suffix, f.__defaults__,
                              f.__closure__)
    copy.__qualname__ = f.__qualname__ + suffix
    copy.__doc__ = f.__doc__
    copy.__module__ = f.__module__
    options = {k: v for k, v in kernel.targetoptions.items() if k != "nopython"}
    return njit(cache=True, **options)(copy)
