"""Kills, interrupts and locks: a real ``granmod run`` process is SIGKILLed, interrupted (SIGINT,
SIGTERM) or raced by a second run, and the rerun must give bitwise the datasets of an
uninterrupted run (every dataset under /state, /contacts, /series and /analysis of every
checkpoint).

The fast kills are deterministic: the process kills (or stops) itself at a named point through
faults.KILL_DRIVER (after the in-progress checkpoint of step k, inside the n-th dataset of a
checkpoint write, after a progress report or a CSV file), so each test hits exactly the moment it
is about. The slow ones (``-m slow``) kill at random times of every stage type, and at random
trials of generate's overshoot path.

Exit codes: 130 after SIGINT, 143 after SIGTERM, each with one line naming the stage and the
step and saying that a rerun resumes; never a traceback, also when SIGINT arrives while the
program is still importing (a process ended by SIGINT's default action before Python installed
its handler reports -2, which a shell shows as 130 too: accepted only for that case).
"""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import GENERATE, write_experiment

import faults
from faults import assert_same_run, temporaries

# A tiny experiment with every stage type, an in-progress checkpoint after every step, and
# enough points in each stage to be caught in the middle: 5 compress and 5 shear steps, shear
# snapshots at steps 2, 4 (and the end) for 3 probe points, CSV files from analyze.
KILL_STAGES = [
    dict(GENERATE),
    {"type": "compress", "eps_v": -0.01, "d_eps": 0.002},
    {"type": "shear", "gamma": 0.01, "d_gamma": 0.002, "snapshot_every": 2},
    {"type": "probe", "methods": ["fabric"]},
    {"type": "analyze", "plot": False},
]
KILL_FILES = ["0-generate.h5", "1-compress.h5", "2-shear.h5", "3-probe.h5", "4-analyze.h5"]
KILL_RUN = {"checkpoint_every_steps": 1}

# generate's overshoot path: radii uniform in [0.1, 2.0] with the default frictional creeping
# compression overshoot the pressure window again and again (at N = 20, seed 1: 8 overshoots in
# 16 trials, a third of a second), so a kill after trial 8 lands with 3 overshoots behind it.
OVERSHOOT = {"n": 20, "seed": 1,
             "system": {"radii": {"distribution": "uniform", "a_min": 0.1, "a_max": 2.0}},
             "run": {"checkpoint_every_steps": 1}}
OVERSHOOT_KILL_TRIAL = 8


def run_in_process(exp: Path, *extra) -> faults.Outcome:
    result = faults.outcome(faults.invoke("run", exp, *extra))
    assert result.code == 0 and not faults.traceback_tag(result), faults.tagged(
        f"[rerun failed: exit {result.code}]", result)
    return result


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The kill experiment, uninterrupted (in-process: the same kernels as a subprocess)."""
    root = tmp_path_factory.mktemp("kill-reference")
    exp = write_experiment(root / "exp.toml", root / "out", KILL_STAGES, run=KILL_RUN)
    run_in_process(exp, "-q")
    assert sorted(p.name for p in (root / "out").glob("*.h5")) == KILL_FILES
    return root / "out"


@pytest.fixture(scope="module")
def overshoot_reference(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("overshoot-reference")
    exp = write_experiment(root / "exp.toml", root / "out", [{"type": "generate"}], **OVERSHOOT)
    run_in_process(exp, "-q")
    return root / "out"


def kill_experiment(tmp_path: Path) -> tuple[Path, Path]:
    out = tmp_path / "out"
    return write_experiment(tmp_path / "exp.toml", out, KILL_STAGES, run=KILL_RUN), out


def resume_and_compare(exp: Path, out: Path, reference: Path, resumed_stage: str | None = None):
    """Rerun to the end (in-process); every checkpoint equals the reference bitwise, and no
    temporary file of the killed process is left."""
    result = run_in_process(exp)
    if resumed_stage is not None:
        assert re.search(rf"\[\d+-{resumed_stage}\] resuming", result.stdout), (
            "[did not resume]\n" + result.stdout)
    assert_same_run(reference, out)
    assert not temporaries(out), f"[stale temporaries left] {temporaries(out)}"
    assert not list(out.glob("*.partial.h5")), "[partial left behind]"
    return result


# -- generate's overshoot path: resume makes the same trials ------------------------------------------

def overshoots(series_P, pressure: float = 1e-6, window: float = 2.0) -> int:
    return int(sum(p > pressure * window for p in series_P))


def test_kill_generate_on_its_overshoot_path_resumes_bitwise(tmp_path, overshoot_reference):
    from granular_cli.checkpoint import load_checkpoint

    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, [{"type": "generate"}], **OVERSHOOT)
    faults.run_killed(tmp_path, {"at": "checkpoint", "stage": "generate",
                                 "step": OVERSHOOT_KILL_TRIAL}, ["run", exp, "-q"])
    partial = load_checkpoint(out / "0-generate.partial.h5")
    # the precondition: the kill is on the overshoot path, with overshoots behind it and the
    # reference still trying after it
    assert overshoots(partial.series["P"]) >= 2, partial.series["P"]
    ref = load_checkpoint(overshoot_reference / "0-generate.h5")
    assert len(ref.series["P"]) > len(partial.series["P"])
    assert overshoots(ref.series["P"]) > overshoots(partial.series["P"])
    resume_and_compare(exp, out, overshoot_reference, "generate")


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_kill_generate_overshoot_path_at_random_trials(tmp_path, overshoot_reference, seed):
    from granular_cli.checkpoint import load_checkpoint

    trials = len(load_checkpoint(overshoot_reference / "0-generate.h5").series["P"])
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, [{"type": "generate"}], **OVERSHOOT)
    rng = random.Random(seed)
    # one to three kills at increasing random trials, each resumed by the next run
    for trial in sorted(rng.sample(range(2, trials - 1), rng.randint(1, 3))):
        faults.run_killed(tmp_path, {"at": "checkpoint", "stage": "generate", "step": trial},
                          ["run", exp, "-q"])
    resume_and_compare(exp, out, overshoot_reference, "generate")


# -- kill -9 at chosen points of every stage type (fast) ------------------------------------------------

FAST_KILLS = {
    "generate-after-a-trial": ({"at": "report", "stage": "generate", "count": 1}, None),
    "compress-after-step-2": ({"at": "checkpoint", "stage": "compress", "step": 2}, "compress"),
    "shear-mid-checkpoint-write": ({"at": "write", "file": "2-shear.partial.h5", "nth_file": 3,
                                    "fraction": 0.5}, "shear"),
    "compress-mid-final-write": ({"at": "write", "file": "1-compress.h5", "nth_file": 1,
                                  "fraction": 0.3}, "compress"),
    "probe-after-the-first-point": ({"at": "report", "stage": "probe", "count": 1}, None),
    "analyze-after-two-csv-files": ({"at": "csv", "count": 2}, None),
}


@pytest.mark.parametrize("case", list(FAST_KILLS))
def test_kill_at_a_chosen_point_resumes_bitwise(tmp_path, reference, case):
    spec, resumed = FAST_KILLS[case]
    exp, out = kill_experiment(tmp_path)
    faults.run_killed(tmp_path, spec, ["run", exp, "-q"])
    if case.endswith("checkpoint-write"):
        assert temporaries(out), "the kill did not land inside a write"
    resume_and_compare(exp, out, reference, resumed)


# -- kill -9 at random times of every stage type (slow) ----------------------------------------------

SLOW_STAGES = [
    {"type": "generate"},                                                       # frictional
    {"type": "compress", "eps_v": -0.02, "d_eps": 0.0005, "snapshot_every": 10},
    {"type": "shear", "gamma": 0.02, "d_gamma": 0.0005, "snapshot_every": 10},
    {"type": "probe", "methods": ["fabric", "incremental"]},
    {"type": "analyze"},                                                        # with the plot
]
SLOW_TYPES = [s["type"] for s in SLOW_STAGES]


@pytest.fixture(scope="module")
def slow_reference(tmp_path_factory):
    """The slow kill experiment, uninterrupted, in a subprocess; with the wall time of each
    stage, to place random kills inside it."""
    root = tmp_path_factory.mktemp("slow-kill-reference")
    exp = write_experiment(root / "exp.toml", root / "out", SLOW_STAGES, n=60, seed=4,
                           run=KILL_RUN)
    o = faults.granmod("run", exp, timeout=900)
    assert o.code == 0, faults.tagged("[reference run failed]", o)
    from granular_cli.checkpoint import load_checkpoint

    seconds = [float(load_checkpoint(root / "out" / f"{k}-{t}.h5").progress["wall_seconds"])
               for k, t in enumerate(SLOW_TYPES)]
    return root / "out", seconds


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("stage", SLOW_TYPES)
def test_kill_at_random_times_of_every_stage_type(tmp_path, slow_reference, stage, seed):
    ref, seconds = slow_reference
    k = SLOW_TYPES.index(stage)
    out = tmp_path / "out"
    exp = write_experiment(tmp_path / "exp.toml", out, SLOW_STAGES, n=60, seed=4, run=KILL_RUN)
    rng = random.Random(1000 * k + seed)
    for attempt in range(3):  # up to three kills in this stage, each resumed by the next run
        proc = faults.start(["run", exp])
        reader = faults.LineReader(proc)
        try:
            faults.wait_for(lambda r=reader: r.has(f"[{k}-{stage}] running")
                            or r.has(f"[{k}-{stage}] resuming"), 900, proc,
                            f"stage {k}-{stage}")
            time.sleep(rng.uniform(0.0, max(seconds[k], 0.05)))
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
            o = reader.finish(60)
        finally:
            faults.stop(proc)
        faults.assert_no_traceback(o)
        if o.code == 0:
            break  # the stage (and the run) ended before the kill
        assert o.code == -signal.SIGKILL, faults.tagged(f"[exit {o.code} after SIGKILL]", o)
        if (out / f"{k}-{stage}.h5").exists():
            break
    resume_and_compare(exp, out, ref)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_kill_during_checkpoint_writes_at_random_datasets(tmp_path, reference, seed):
    rng = random.Random(seed)
    name = rng.choice(["1-compress.partial.h5", "2-shear.partial.h5", "1-compress.h5",
                       "2-shear.h5", "0-generate.h5"])
    nth = 1 if not name.endswith(".partial.h5") else rng.randint(1, 4)
    exp, out = kill_experiment(tmp_path)
    faults.run_killed(tmp_path, {"at": "write", "file": name, "nth_file": nth,
                                 "fraction": rng.choice([None, rng.random()])}, ["run", exp, "-q"])
    resume_and_compare(exp, out, reference)


# -- SIGINT and SIGTERM -----------------------------------------------------------------------------

INTERRUPTED = r"interrupted.*stage.*step.*(rerun|resume)"


def assert_interrupted(o: faults.Outcome, code: int):
    """Ended by an interrupt as the contract says: the exit code, at most 3 lines, no
    traceback, and a line 'interrupted in stage k at step s; rerun to resume'."""
    problems = [p for p in faults.refusal_problems(o, code=code)
                if p != "[no 'error:' line on stderr]"]  # the line need not start with error:
    if not re.search(INTERRUPTED, o.output, re.IGNORECASE):
        problems.append("[no 'interrupted in stage k at step s; rerun to resume' line]")
    assert not problems, " ".join(problems) + "\n" + faults.describe(o)


def signal_stopped(proc, signum: int, timeout: float = 120.0) -> faults.Outcome:
    """Send ``signum`` to the stopped process, let it go on (SIGCONT), and wait for its end."""
    os.kill(proc.pid, signum)
    os.kill(proc.pid, signal.SIGCONT)
    return faults.finish(proc, timeout)


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_interrupt_mid_stage_is_one_line_and_the_rerun_resumes_bitwise(tmp_path, reference,
                                                                        signum, code):
    from granular_cli.checkpoint import load_checkpoint

    exp, out = kill_experiment(tmp_path)
    proc = faults.start_stopped(tmp_path, {"at": "checkpoint", "stage": "compress", "step": 2},
                                ["run", exp, "-q"])
    o = signal_stopped(proc, signum)
    assert_interrupted(o, code)
    assert re.search(r"compress|stage 1\b", o.output), "[stage not named]\n" + faults.describe(o)
    assert load_checkpoint(out / "1-compress.partial.h5").progress["step"] >= 2
    resume_and_compare(exp, out, reference, "compress")


def test_interrupt_inside_a_checkpoint_write_keeps_the_partial_consistent(tmp_path, reference):
    from granular_cli.checkpoint import load_checkpoint

    exp, out = kill_experiment(tmp_path)
    proc = faults.start_stopped(tmp_path, {"at": "write", "file": "2-shear.partial.h5",
                                           "nth_file": 3}, ["run", exp, "-q"])
    o = signal_stopped(proc, signal.SIGINT)
    assert_interrupted(o, 130)
    assert not temporaries(out), f"[temporary left by the interrupted write] {temporaries(out)}"
    assert load_checkpoint(out / "2-shear.partial.h5").progress["step"] == 2  # the one before
    resume_and_compare(exp, out, reference, "shear")


# The interpreter's own start-up (site, the editable install's finder: the first ~0.1 s on a busy
# machine) runs before any granmod code and answers SIGINT with Python's own traceback; from the
# moment granmod's code loads an interrupt is one line (cli/entry.py).
@pytest.mark.parametrize("delay", [0.3, 0.5, 0.8])
def test_interrupt_during_imports_has_no_traceback(tmp_path, delay):
    exp, out = kill_experiment(tmp_path)
    proc = faults.start(["run", exp, "-q"])
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGINT)
    o = faults.finish(proc, 60)
    faults.assert_no_traceback(o)
    assert o.code in (130, -signal.SIGINT), faults.tagged(f"[exit {o.code}, expected 130]", o)
    assert len(o.lines) <= faults.MAX_LINES, faults.tagged(f"[{len(o.lines)} lines > 3]", o)
    assert not out.exists() or not temporaries(out), temporaries(out)


# numba's compiler calls back into Python from C (llvmlite's object cache), and Python runs
# finalisers: an exception raised in either, as the handlers raise KeyboardInterrupt, is printed
# as ignored and lost, and the run would go on to its end.
SWALLOWED = """
import ctypes, os, signal, sys
from granular_cli.cli import entry
entry._handle_signals()

def signalled():
    os.kill(os.getpid(), signal.SIG{name})
    for _ in range(10000):  # the handler runs here, where its exception is swallowed
        pass

class Finalised:
    def __del__(self):
        signalled()

try:
    if "{where}" == "callback":
        ctypes.CFUNCTYPE(None)(signalled)()
    else:
        Finalised()
    for _ in range(10 ** 6):
        pass
    print("went on")
except BaseException as exc:
    print(type(exc).__name__)
"""


@pytest.mark.parametrize("where", ["callback", "finaliser"])
@pytest.mark.parametrize("name, raised", [("INT", "KeyboardInterrupt"), ("TERM", "Terminated")])
def test_a_signal_where_python_swallows_exceptions_takes_effect_right_after(where, name, raised):
    p = subprocess.run([sys.executable, "-c", SWALLOWED.format(name=name, where=where)],
                       capture_output=True, text=True, timeout=120)
    assert (p.stdout.strip(), p.stderr) == (raised, "")


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_interrupt_at_random_times_has_no_traceback_and_resumes(tmp_path, reference, seed):
    rng = random.Random(seed)
    signum, code = rng.choice([(signal.SIGINT, 130), (signal.SIGTERM, 143)])
    exp, out = kill_experiment(tmp_path)
    proc = faults.start(["run", exp, "-q"])
    time.sleep(rng.uniform(0.0, 6.0))
    if proc.poll() is None:
        os.kill(proc.pid, signum)
    o = faults.finish(proc, 120)
    faults.assert_no_traceback(o)
    assert o.code in (0, code, -signal.SIGINT if signum == signal.SIGINT else code), \
        faults.tagged(f"[exit {o.code}, expected {code}]", o)
    assert len(o.lines) <= faults.MAX_LINES, faults.tagged(f"[{len(o.lines)} lines > 3]", o)
    resume_and_compare(exp, out, reference)


# -- two runs into one folder -------------------------------------------------------------------------

def test_lock_a_second_run_into_a_busy_folder_is_refused_naming_the_holder(tmp_path, reference):
    exp, out = kill_experiment(tmp_path)
    holder = faults.start_stopped(tmp_path, {"at": "checkpoint", "stage": "compress", "step": 2},
                                  ["run", exp, "-q"])
    try:
        before = faults.folder_bytes(out)
        second = faults.granmod("run", exp, "-q", timeout=30)
        problems = faults.refusal_problems(second, names=(str(holder.pid),))
        if second.seconds >= 10:
            problems.append(f"[refused only after {second.seconds:.0f} s]")
        if faults.folder_bytes(out) != before:
            problems.append("[the second run wrote into the folder]")
        assert not problems, " ".join(problems) + "\n" + faults.describe(second)
    finally:
        faults.stop(holder)
    resume_and_compare(exp, out, reference, "compress")


def test_lock_of_a_dead_process_is_taken_over_with_a_message(tmp_path, reference):
    exp, out = kill_experiment(tmp_path)
    proc = faults.start_driven(tmp_path, {"at": "checkpoint", "stage": "compress", "step": 2},
                               ["run", exp, "-q"])
    dead = proc.pid
    o = faults.finish(proc, 300)
    assert o.code == -signal.SIGKILL, faults.tagged(f"[not killed: exit {o.code}]", o)
    result = resume_and_compare(exp, out, reference, "compress")
    said = [line for line in result.output.splitlines()
            if "lock" in line.lower() and str(dead) in line]
    assert len(said) == 1, f"[no one-line message about the stale lock of {dead}]\n{result.output}"
