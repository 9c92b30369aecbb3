"""What a timing on a shared machine needs next to it: the other load while it ran, and memory."""

from __future__ import annotations

import contextlib
import functools
import os
import resource
import statistics
import subprocess
import sys
import time


def status_mb(key: str) -> float:
    """``VmHWM`` (peak resident set) or ``VmRSS`` (current) of this process, in MB."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


class MachineLoad:
    """CPU time the rest of the machine used while a measurement ran, as a fraction of all CPUs
    (from /proc/stat minus this process): timings on a shared machine mean little without it."""

    def __enter__(self):
        self.t0, self.busy0, self.self0 = time.perf_counter(), self._busy(), self._self()
        return self

    def __exit__(self, *exc):
        wall = time.perf_counter() - self.t0
        others = (self._busy() - self.busy0) - (self._self() - self.self0)
        self.fraction = max(0.0, others) / (wall * (os.cpu_count() or 1)) if wall > 0 else 0.0

    @staticmethod
    def _busy() -> float:
        try:
            with open("/proc/stat") as f:
                v = [int(x) for x in f.readline().split()[1:]]
        except OSError:
            return 0.0
        return (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def _self() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime


def median_time(fn, repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn()``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


@contextlib.contextmanager
def busy_core(on: bool = True):
    """A process spinning on one core while the block runs (the other load of a shared node);
    nothing when ``on`` is False."""
    if not on:
        yield None
        return
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)  # let it start spinning
        yield proc
    finally:
        proc.kill()
        proc.wait()


@functools.lru_cache(maxsize=None)
def _chains_kernel(chains: int):
    """A prange over threads, each running ``chains`` independent multiply-add chains on
    scalars (generated source), so nothing touches memory and nothing synchronises; made and
    compiled once per chain count in a process."""
    import numba

    lines = ["def chains_kernel(nt, iters, out):", " for t in numba.prange(nt):"]
    lines += [f"  a{k} = 1.0 + t + {k}" for k in range(chains)]
    lines += ["  for _ in range(iters):"]
    lines += [f"   a{k} = a{k} * 0.9999999 + 1e-7" for k in range(chains)]
    lines += ["  out[t] = " + " + ".join(f"a{k}" for k in range(chains))]
    scope = {"numba": numba}
    exec("\n".join(lines), scope)  # noqa: S102 - our own generated source
    return numba.njit(parallel=True)(scope["chains_kernel"])


def thread_ceiling(iters: int = 20_000_000, chains: int = 32) -> dict:
    """What two threads give at all at this moment: the same per-thread work (``chains``
    multiply-add chains, enough to fill the floating-point pipes as a pair-force loop does) on
    one thread and on two; speed-up = 2 t1 / t2. 2.0 on two real cores; toward 1.0 where the
    two virtual CPUs share a physical core with the host's other work."""
    import numba
    import numpy as np

    kernel = _chains_kernel(chains)
    out = np.zeros(2)
    kernel(2, 10, out)  # compile
    before = numba.get_num_threads()
    t = {}
    try:
        for nt in (1, 2):
            numba.set_num_threads(min(nt, numba.config.NUMBA_NUM_THREADS))
            t0 = time.perf_counter()
            kernel(nt, iters, out)
            t[nt] = time.perf_counter() - t0
    finally:
        numba.set_num_threads(before)
    return {"one_thread_s": t[1], "two_threads_s": t[2], "speedup": 2 * t[1] / t[2]}


@functools.lru_cache(maxsize=None)
def _triad_kernel():
    """``a = b + s c`` over ``nchunk`` equal slices, one per prange iteration."""
    import numba

    @numba.njit(parallel=True)
    def triad(a, b, c, s, nchunk):
        n = a.shape[0]
        for k in numba.prange(nchunk):
            for i in range(k * n // nchunk, (k + 1) * n // nchunk):
                a[i] = b[i] + s * c[i]

    return triad


def stream_ceiling(megabytes: float = 200.0, repeats: int = 5) -> dict:
    """What two threads give a kernel that only streams memory: the triad ``a = b + s c`` over
    three arrays of ``megabytes`` in all, on one thread and split between two (the best of
    ``repeats`` each); speed-up = t1 / t2 of the same total work. Far above the caches it is
    the share of the memory bandwidth one core cannot use alone."""
    import numba
    import numpy as np

    n = max(2, int(megabytes * 1e6 / 24))
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)
    kernel = _triad_kernel()
    kernel(a, b, c, 0.5, 2)  # compile, and touch every page
    before = numba.get_num_threads()
    t = {}
    try:
        for nt in (1, 2):
            numba.set_num_threads(min(nt, numba.config.NUMBA_NUM_THREADS))
            best = float("inf")
            for _ in range(repeats):
                t0 = time.perf_counter()
                kernel(a, b, c, 0.5, nt)
                best = min(best, time.perf_counter() - t0)
            t[nt] = best
    finally:
        numba.set_num_threads(before)
    return {"megabytes": 24 * n / 1e6, "one_thread_s": t[1], "two_threads_s": t[2],
            "one_thread_gb_per_s": 24 * n / t[1] / 1e9, "speedup": t[1] / t[2]}
