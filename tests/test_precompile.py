"""FIRE's kernel compiled in a second process (precompile.py): the helper must compile exactly
the specialisation a run calls, so that the run loads it from the cache instead of compiling."""

import os
import subprocess
import sys

import pytest

import granular_cli.readout as readout
from granular_cli import precompile
from granular_cli.packing import random_packing
from granular_cli.simulation import PARALLEL_MIN_PARTICLES, Simulation, usable_threads
from granular_cli.state import ContactLaw

LAWS = [ContactLaw(kn=1.0, kt=0.5, mu=1.0), ContactLaw(kn=1.0, kt=0.0, mu=0.0, gamma_n=0.1),
        ContactLaw(kn=1.0, kt=0.5, mu=0.3, name="hertz_mindlin")]


class _Called(Exception):
    pass


def _relax_arguments(law, threads, n):
    """The arguments Simulation.relax passes to its FIRE kernel (stopped at the first call)."""
    sim = Simulation(random_packing(n, 0.9, seed=4), law, threads=threads,
                     kernels="parallel")
    seen = []

    def kernel(*args):
        seen.append(args)
        raise _Called

    sim._fire_kernel = kernel
    with pytest.raises(_Called):
        sim.relax(ftol=1e-4, max_iter=10)
    return seen[0]


@pytest.mark.parametrize("law", LAWS, ids=lambda law: f"{law.name}-mu{law.mu}")
def test_the_helper_compiles_the_types_a_serial_relaxation_passes(law):
    assert (precompile._signature(_relax_arguments(law, 1, 30))
            == precompile._signature(precompile.fire_arguments(law, parallel=False)))


def test_the_helper_compiles_the_types_a_parallel_relaxation_passes():
    law = LAWS[0]
    args = _relax_arguments(law, 2, PARALLEL_MIN_PARTICLES)
    if args[11] == 0:
        pytest.skip("one usable core: the relaxation runs serially")
    assert (precompile._signature(args)
            == precompile._signature(precompile.fire_arguments(law, parallel=True)))


@pytest.mark.parametrize("law", LAWS[:2], ids=["frictional", "frictionless"])
def test_the_readout_is_compiled_for_the_types_the_contacts_pass(law, monkeypatch):
    seen = []
    real = readout._contacts

    def recorder(*args):
        seen.append(args)
        return real(*args)

    monkeypatch.setattr(readout, "_contacts", recorder)
    sim = Simulation(random_packing(30, 0.9, seed=4), law)
    sim.contacts()
    assert (precompile._signature(seen[0])
            == precompile._signature(precompile.contacts_arguments(law)))


def test_nothing_starts_when_switched_off_or_cached(monkeypatch):
    monkeypatch.setattr(precompile, "_HELPER", None)
    monkeypatch.setenv("GRANMOD_PRECOMPILE", "0")
    assert precompile.start(LAWS[0]) == []
    monkeypatch.setenv("GRANMOD_PRECOMPILE", "1")
    Simulation(random_packing(30, 0.9, seed=4), LAWS[0]).relax(ftol=1e-3, max_iter=5)
    assert precompile.cached("fire-serial", LAWS[0])  # this process compiled it
    assert precompile.start(LAWS[0]) == []
    assert precompile._HELPER is None


def test_a_failing_helper_is_waited_for_and_ignored():
    """A helper that dies (here: a task it does not know) ends the wait; nothing hangs."""
    helper = precompile._Helper(["no-such-task"], LAWS[0])
    helper.wait_for("no-such-task")
    assert helper.pending == set()
    assert helper.proc.wait(timeout=60) != 0
    helper.stop()


COLD = """
import sys
from granular_cli import precompile
from granular_cli.packing import random_packing
from granular_cli.simulation import Simulation
from granular_cli.state import ContactLaw
law = ContactLaw(kn=1.0, kt=0.5, mu=1.0)
_fire_run = law.model.kernels(law.frictional, law.damped)[1]
assert not precompile.cached("fire-serial", law), "the cache is not empty"
tasks = precompile.start(law)
sim = Simulation(random_packing(60, 0.9, seed=2), law)
result = sim.relax(ftol=1e-4)
sim.contacts()
print(tasks, result.status, precompile.cached("fire-serial", law),
      sum(_fire_run.stats.cache_hits.values()), sum(_fire_run.stats.cache_misses.values()))
"""


def test_on_an_empty_cache_the_run_loads_what_the_helper_compiled(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), GRANMOD_PRECOMPILE="1")
    p = subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True,
                       timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    if usable_threads(2) < 2:
        assert p.stdout.split() == ["[]", "converged", "True", "0", "1"]
    else:  # one load from the cache, no compile of its own
        assert p.stdout.split() == ["['fire-serial']", "converged", "True", "1", "0"]


def test_a_wait_imports_the_modules_that_later_stages_name(tmp_path, monkeypatch):
    """While this process waits for the helper it imports what the stages after it import (a
    module that fails to import is left to the stage that needs it)."""
    (tmp_path / "granmod_slow_module.py").write_text("LOADED = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    helper = precompile._Helper(["no-such-task"], LAWS[0])
    helper.imports = ["granmod_slow_module", "granmod_no_such_module"]
    monkeypatch.setattr(precompile, "_HELPER", helper)
    try:
        precompile.ready("no-such-task")
    finally:
        helper.stop()
    assert sys.modules["granmod_slow_module"].LOADED
    assert "granmod_no_such_module" not in sys.modules
    assert helper.imports == [] and helper.pending == set()


def test_the_run_hands_the_helper_the_imports_of_its_stages(tmp_path, monkeypatch):
    from conftest import GENERATE, write_experiment

    from granular_cli.config import load_experiment
    from granular_cli.pipeline import run_experiment
    from granular_cli.stages import get_stage

    seen = []
    monkeypatch.setattr(precompile, "start", lambda law, parallel=False, imports=(): (
        seen.append(list(imports)) or []))
    exp = write_experiment(tmp_path / "exp.toml", tmp_path / "out",
                           [GENERATE, {"type": "analyze", "plot": False}])
    run_experiment(load_experiment(exp))
    assert get_stage("analyze").imports == ("matplotlib.figure",
                                            "matplotlib.backends.backend_agg")
    assert seen == [list(get_stage("analyze").imports)]
