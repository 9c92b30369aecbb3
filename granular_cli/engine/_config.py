"""JIT flags and numerical constants of the engine, in one place."""

import os

# How OpenMP's idle threads wait (read by the runtime when numba first loads it; a user's own
# setting wins). Spinning without end (GNU OpenMP's default, about 300,000 spins) steals the
# cores other jobs need: on a shared machine it made two threads 10-18x slower than one.
# Sleeping at once costs a wake-up of ~19 us per parallel region (two per MD step, more per
# FIRE iteration), which ate the gain at a few thousand disks. A short spin, 20,000 (~1 ms
# here), covers the gaps between the regions of a step and then sleeps. On a busy machine the
# runs fall back to the serial kernels anyway (threads.py).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("GOMP_SPINCOUNT", "20000")

import hashlib  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402


def kernel_cache_dir(base: str | os.PathLike) -> Path:
    """Where the compiled kernels of this engine's sources go under ``base``: a directory named
    after a hash of every source file of the engine. numba checks only the time stamp of the
    file that defines a kernel, so a kernel cached before a change to one it calls (another
    file) would load the old code; with the hash in the path, any change to the engine starts
    an empty cache."""
    h = hashlib.sha256()
    for f in sorted(Path(__file__).parent.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return Path(base) / f"kernels-{h.hexdigest()[:16]}-py{sys.version_info[0]}{sys.version_info[1]}"


def _use_kernel_cache() -> str | None:
    """The user's ``NUMBA_CACHE_DIR`` if set, else the engine's ``__pycache__``, else the user's
    cache directory: the first where the hashed directory can be made (None: numba's own)."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    in_tree = Path(__file__).parent / "__pycache__"
    bases = [Path(user)] if user else [in_tree, Path.home() / ".cache" / "granmod"]
    for base in bases:
        path = kernel_cache_dir(base)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK):
            numba.config.CACHE_DIR = str(path)
            if base == in_tree:  # this checkout's own: the kernels of other sources are stale
                for old in base.glob("kernels-*"):
                    if old != path:
                        shutil.rmtree(old, ignore_errors=True)
            return str(path)
    return None


KERNEL_CACHE = _use_kernel_cache()

# cache=True: compiled kernels are stored (in KERNEL_CACHE), so later processes skip compilation.
# fastmath stays off: reproducible IEEE arithmetic matters more to us than a few percent.
# error_model="numpy": a float division by zero gives inf or nan (caught as non-finite) instead
# of a check and a branch at every division in the pair loop.
JIT = dict(cache=True, nogil=True, boundscheck=False, error_model="numpy")
JIT_PARALLEL = dict(JIT, parallel=True)

# Number of chunks the parallel per-particle passes are cut into (many more than threads).
PARALLEL_CHUNKS = 64
# List entries per chunk of the serial pair pass (rows._rows), whose buffer holds 17 numbers
# per entry (52 kB, in L2). MD at N = 3000, ns per particle-step: 256 53.4, 320 52.7, 384 52.6,
# 400 51.8, 448 52.2. Not a multiple of 512: buffer rows 4 kB apart alias in the load-store
# unit (512: 89 ns, 1536: 112 ns).
ENTRY_CHUNK = 384
# Parallel MD runs on one band of the rows per thread, in place, when at most this fraction of
# the list's entries cross the bands' borders (those are evaluated serially first: a fraction f
# bounds the gain of 2 threads by 2 / (1 + f)); else on copies in cell order (integrate.py).
BAND_BORDER_MAX = 0.15
# A call of the banded MD of at least this many steps moves the bands' cut toward equal times
# (forces._rebalance; fewer steps time too little of the bands).
BAND_REBALANCE_STEPS = 16

# Named places in the small arrays the integrators keep between calls (module-level integers are
# compile-time constants for numba, so the names cost nothing).
# ``flags``: what the integrator state holds besides positions and velocities.
FLAG_HALF_KICK = 0        # 1: a closing half kick of velocity Verlet is pending
FLAG_FORCES_CURRENT = 1   # 1: force and torque are those of the current positions and springs
FLAGS_SIZE = 2
# ``fire``: the FIRE 2.0 minimiser's state (jax-md's FireDescentState: dt, alpha, n_pos).
FIRE_DT = 0
FIRE_ALPHA = 1
FIRE_N_POS = 2            # consecutive steps with P = F . v > 0
FIRE_N_NEG = 3            # consecutive steps with P <= 0
FIRE_ITERATIONS = 4
FIRE_STATE_SIZE = 5
# ``fire_params``: FIRE 2.0's settings (simulation.FireParams, time steps in simulation units).
FP_DT_MAX = 0
FP_DT_MIN = 1
FP_F_INC = 2
FP_F_DEC = 3
FP_ALPHA0 = 4
FP_F_ALPHA = 5
FP_N_DELAY = 6
FP_N_NEG_MAX = 7
FIRE_PARAMS_SIZE = 8
# ``fire_out``: what a FIRE call reports on return.
OUT_RESIDUAL = 0          # largest |F_i| and |T_i| / a_i
OUT_MEAN_FN = 1           # mean |f_n| of the touching pairs
OUT_CONTACTS = 2          # number of touching pairs
OUT_STRESS_RESIDUAL = 3   # largest |sigma : D_a - target_a| of the controlled cell directions
FIRE_OUT_SIZE = 4
# ``cell_params``: FIRE with the cell (fire._fire_cell_run).
CP_LENGTH = 0             # length ell of the cell coordinates q_a = ell * (strain along D_a)
CP_MASS = 1               # their mass
CP_STRESS_TOL = 2         # absolute tolerance of the stress residual
CELL_PARAMS_SIZE = 3
# ``law``: the contact law as an array (state.ContactLaw.as_array).
LAW_KN = 0
LAW_KT = 1
LAW_MU = 2
LAW_GAMMA_N = 3
LAW_GAMMA_T = 4

# Status codes returned by the integrator kernels.
STATUS_DONE = 0
STATUS_REBUILD = 1
STATUS_CONVERGED = 2
STATUS_MAX_ITER = 3
STATUS_STALLED = 4
STATUS_NONFINITE = 5

njit = numba.njit


def twin(py_func, suffix: str):
    """A copy of a Python function under another name, so that one loop can be compiled as a
    serial and as a ``parallel=True`` kernel, each with a cache entry of its own (numba names
    its cache files after the function)."""
    import types

    f = types.FunctionType(py_func.__code__, py_func.__globals__, py_func.__name__ + suffix,
                           py_func.__defaults__, py_func.__closure__)
    f.__qualname__ = py_func.__qualname__ + suffix
    f.__doc__ = py_func.__doc__
    return f
