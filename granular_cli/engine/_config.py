"""JIT flags and numerical constants of the engine, in one place."""

import numba

# cache=True: compiled kernels are stored next to the sources, so later processes skip compilation.
# fastmath stays off: reproducible IEEE arithmetic matters more to us than a few percent.
# error_model="numpy": a float division by zero gives inf or nan (caught as non-finite) instead
# of a check and a branch at every division in the pair loop.
JIT = dict(cache=True, nogil=True, boundscheck=False, error_model="numpy")
JIT_PARALLEL = dict(JIT, parallel=True)

# Number of chunks the parallel per-particle passes are cut into (many more than threads).
PARALLEL_CHUNKS = 64

# Status codes returned by the integrator kernels.
STATUS_DONE = 0
STATUS_REBUILD = 1
STATUS_CONVERGED = 2
STATUS_MAX_ITER = 3
STATUS_STALLED = 4
STATUS_NONFINITE = 5

njit = numba.njit
