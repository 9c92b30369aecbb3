"""FIRE's kernel compiled in a second process while a run starts on an empty kernel cache.

numba compiles a kernel at its first call and stores it in the kernel cache (engine/_config.py).
On an empty cache the first stage of a run compiles every kernel it meets, one after the other
on one core, and FIRE's (with the pair forces it calls) is the largest of them. ``start``
launches ``python -m granular_cli.precompile``, which compiles that kernel into the cache from
its argument types alone, while this process compiles the neighbour list and the rest.
``ready`` is called before each FIRE call: the first one waits for the helper (compiling here,
meanwhile, the contact readout that follows every relaxation) and then loads the kernel from
the cache. The compiled code is the same either way; only where it is compiled changes. The
wait also imports the slow modules that later stages name (``Stage.imports``: matplotlib).
Nothing starts when the kernel is in the cache already, when this process may use one core
only, or with ``GRANMOD_PRECOMPILE=0``; a helper that fails or hangs is ignored (the kernel is
then compiled here, as without it).
"""

from __future__ import annotations

import atexit
import importlib
import os
import select
import subprocess
import sys
import time

import numba
import numpy as np

from .engine import _config as cfg
from .engine.arrays import ParticleArrays, VerletArrays
from .engine.neighbors import NeighborList
from .state import ContactLaw

# Longest wait for the helper, seconds: beyond it the kernel is compiled here after all.
WAIT_MAX = 300.0
_HELPER = None  # the running helper (a _Helper), if any


def fire_arguments(law: ContactLaw, parallel: bool) -> tuple:
    """Arguments of FIRE's kernel with the types ``Simulation.relax`` passes (two disks, an
    empty list): built without calling any kernel, so that nothing compiles but the target."""
    n = 2
    nl = NeighborList(1.0)
    x = np.zeros((n, 2))
    particles = ParticleArrays(x, np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2)), np.zeros(n),
                               np.ones(n), np.ones(n), np.ones(n), np.zeros((n, 2)), np.zeros(n))
    vlist = VerletArrays(np.zeros(n + 1, nl.row_start.dtype), nl.nbr, nl.shift, np.zeros(0),
                         x.copy(), np.zeros(3), 0.0, nl.skin)
    if parallel:
        work = (1, np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)))
    else:
        work = (0, None, None, None)
    return ((0, 1e-6, 0.0, np.zeros(cfg.FIRE_STATE_SIZE), np.zeros(cfg.FIRE_PARAMS_SIZE),
             particles, vlist, np.zeros(3), law.as_array(), law.frictional, law.damped)
            + work + (np.zeros(cfg.FLAGS_SIZE, np.int64), np.zeros(cfg.FIRE_OUT_SIZE)))


def contacts_arguments(law: ContactLaw) -> tuple:
    """Arguments of the contact readout's kernel (readout.py) with the types it passes."""
    nl = NeighborList(1.0)
    return (np.zeros((2, 2)), np.ones(2), np.zeros(3), np.zeros(3, nl.row_start.dtype), nl.nbr,
            nl.shift, np.zeros(0), float(law.kn), float(law.kt), law.frictional)


def _task(task: str, law: ContactLaw):
    """(kernel, argument types) of a task: "fire-serial", "fire-parallel" or "contacts"."""
    if task == "contacts":
        from .engine.observables import _contacts
        return _contacts, contacts_arguments(law)
    if task not in ("fire-serial", "fire-parallel"):
        raise ValueError(f"precompile: no task {task!r}")
    return (law.model.kernels(law.frictional, law.damped)[1],
            fire_arguments(law, task == "fire-parallel"))


def _signature(args: tuple) -> tuple:
    return tuple(numba.typeof(a) for a in args)


def cached(task: str, law: ContactLaw) -> bool:
    """Whether the kernel cache holds the task's kernel for these argument types (True when
    that cannot be told: then nothing is started)."""
    kernel, args = _task(task, law)
    try:
        cache = kernel._cache
        key = cache._index_key(_signature(args), kernel.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # numba's cache internals moved: never start a helper needlessly
        return True


class _Helper:
    def __init__(self, tasks: list[str], law: ContactLaw):
        self.pending = set(tasks)
        self.law = law
        self.local: list[str] = []
        self.imports: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "granular_cli.precompile", law.name, *tasks],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            env={**os.environ, "GRANMOD_PRECOMPILE": "0"})
        self.buffer = b""

    def wait_for(self, task: str):
        deadline = time.monotonic() + WAIT_MAX
        fd = self.proc.stdout.fileno()
        while task in self.pending:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                self.stop()  # hung: compile here
                return
            chunk = os.read(fd, 4096)
            if not chunk:  # the helper ended (done, or failed: then the kernel compiles here)
                self.pending.clear()
                return
            self.buffer += chunk
            *lines, self.buffer = self.buffer.split(b"\n")
            for line in lines:
                self.pending.discard(line.decode().strip())

    def stop(self):
        self.pending.clear()
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()


def start(law: ContactLaw, parallel: bool = False, imports=()) -> list[str]:
    """Start the helper for FIRE's kernels of ``law`` that the cache lacks (the serial one, the
    parallel one too if ``parallel``); returns its tasks (empty: nothing started). ``imports``:
    modules to import during the first wait."""
    from .simulation import usable_threads

    global _HELPER
    if _HELPER is not None and _HELPER.pending:
        return []  # one at a time
    stop()
    if os.environ.get("GRANMOD_PRECOMPILE", "1") == "0" or usable_threads(2) < 2:
        return []
    tasks = [t for t in ["fire-serial"] + ["fire-parallel"] * bool(parallel)
             if not cached(t, law)]
    if not tasks:
        return []
    try:
        _HELPER = _Helper(tasks, law)
    except OSError:
        return []
    # what this process compiles while it waits, rather than when it meets it: the readout,
    # which every relaxation of a stage is followed by
    _HELPER.local = [t for t in ["contacts"] if not cached(t, law)]
    _HELPER.imports = [m for m in dict.fromkeys(imports) if m not in sys.modules]
    return tasks


def ready(task: str) -> None:
    """Return once the helper has compiled ``task`` (at once if it does not have it); a wait
    first compiles here the kernels kept for this process, then imports the modules."""
    h = _HELPER
    if h is not None and task in h.pending:
        while h.local:
            kernel, args = _task(h.local.pop(0), h.law)
            kernel.compile(_signature(args))
        while h.imports:
            try:
                importlib.import_module(h.imports.pop(0))
            except Exception:  # the stage that needs it imports it again and reports the error
                pass
        h.wait_for(task)


@atexit.register
def stop() -> None:
    """End the helper (if any): the run is over, or it no longer needs it."""
    global _HELPER
    if _HELPER is not None:
        _HELPER.stop()
        _HELPER = None


def _main(argv: list[str]) -> int:
    law = ContactLaw(name=argv[0])
    for task in argv[1:]:
        kernel, args = _task(task, law)
        kernel.compile(_signature(args))
        print(task, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
