"""The numba cache: kernels loaded from it in a new process must run (numba issue #8578).

A cached kernel (``kernels.md_run``, ``kernels.fire_run``, as a law's flags twin them) that
calls a ``parallel=True`` one, compiled in a
process where its callees came from the cache, is stored without the hook that starts numba's
threading layer on load; the next process that loads it segfaulted on the first call. Which
process compiles what is an accident of history (two sessions sharing a checkout hit it), so the
engine must not depend on it.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from numba.core.caching import _CacheLocator

import granular_cli.engine.integrate as integrate
from granular_cli.engine._config import KERNEL_CACHE, kernel_cache_dir

SCRIPT = """
import numpy as np
from granular_cli.simulation import Simulation
from granular_cli.packing import random_packing
from granular_cli.state import ContactLaw
sim = Simulation(random_packing(50, 0.9, seed=1), ContactLaw(kn=1, kt=0, mu=0))
sim.run_md(3)
sim.relax(ftol=1e-3, max_iter=50)
print("ok", bool(np.isfinite(sim.force).all()))
"""

OUTER = ("kernels.md_run_", "kernels.fire_run_")  # the entry points, twinned per law flags


def _run(env):
    return subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                          text=True, timeout=900)


def test_kernels_compiled_against_cached_callees_run_from_the_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    subpath = _CacheLocator.get_suitable_cache_subpath(integrate.__file__)
    private = kernel_cache_dir(tmp_path) / subpath
    private.mkdir(parents=True)
    # seed with this process's compiled callees (saves a cold compile), never the outer kernels
    for f in (Path(KERNEL_CACHE) / subpath).glob("*.nb[ic]"):
        if not f.name.startswith(OUTER):
            shutil.copy2(f, private / f.name)
    if not list(private.glob("rows._rows-*.nbi")):
        warm = _run(env)  # a cold checkout: compile every kernel once
        assert warm.returncode == 0, warm.stderr
        for f in private.iterdir():
            if f.name.startswith(OUTER):
                f.unlink()
    # compiles the entry points against callees loaded from the cache, and caches them
    second = _run(env)
    assert second.returncode == 0, second.stderr
    assert list(private.glob("kernels.md_run_*.nbi")), "the kernel was not cached"
    # loads those entries from the cache: this process segfaulted (return code -11)
    third = _run(env)
    assert third.returncode == 0, f"return code {third.returncode}: {third.stderr[-2000:]}"
    assert third.stdout.split() == ["ok", "True"]


CHANGED = """
import sys
from pathlib import Path
from granular_cli.engine import _config
print(_config.KERNEL_CACHE)
"""


def test_a_change_to_any_engine_source_starts_a_new_kernel_cache(tmp_path):
    """numba would load a cached kernel whose own file is unchanged even when a kernel it calls
    (in another file) changed: the cache directory carries a hash of every engine source."""
    import granular_cli.engine as engine

    copy = tmp_path / "pkg" / "granular_cli"
    shutil.copytree(Path(engine.__file__).parent.parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=str(copy.parent))

    def cache_dir():
        p = subprocess.run([sys.executable, "-c", CHANGED], env=env, capture_output=True,
                           text=True, timeout=300, cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        return p.stdout.strip()

    first = cache_dir()
    assert Path(first).parent == tmp_path / "cache" and Path(first).is_dir()
    assert cache_dir() == first  # the same sources: the same cache
    forces = copy / "engine" / "forces.py"
    forces.write_text(forces.read_text() + "\n# a change in a callee's file\n")
    assert cache_dir() != first
