"""Serial or parallel kernels, chosen by timing the run's own steps (threads.py).

The rule is checked on given timings (a busy machine is a parallel kernel slower than the
serial one); the runs check that switching kernels between blocks leaves the trajectory bitwise
the serial one's and that ``thread_choice`` reports what was timed and chosen.
"""

from __future__ import annotations

import numpy as np
import pytest

from granular_cli import simulation, threads
from granular_cli.packing import relaxed_packing
from granular_cli.simulation import PARALLEL_MIN_PARTICLES, Simulation
from granular_cli.state import ContactLaw
from granular_cli.threads import (CONFIRM_BELOW, GAIN, MIN_TRIAL_RUN, PRIME_STEPS, PROBE_LONG,
                                  PROBE_SHORT, RETRY_SECONDS, SERIAL_BLOCK_MAX, SERIAL_BLOCK_MIN,
                                  TRUST, KernelTimes, plan)

LAW = ContactLaw(kn=1.0, kt=0.5, mu=1.0, gamma_n=0.1, gamma_t=0.05)


def warm() -> KernelTimes:
    t = KernelTimes()
    t.warm.update(("serial", "parallel"))
    return t


def timed(serial: float, parallel: float, at: float = 0.0) -> KernelTimes:
    t = warm()
    t.record("serial", serial * 10, 10, now=at)
    t.record("parallel", parallel * 10, 10, now=at)
    return t


def test_a_trial_is_a_serial_block_then_a_primed_parallel_probe():
    t = KernelTimes()
    assert plan(t, 10_000, now=0.0) == ("serial", 1, False)  # loads the serial kernel
    t.record("serial", 5.0, 1, now=0.0, timed=False)
    assert "serial" not in t.per_step and "serial" in t.warm
    # a 64th of the run, within its bounds
    assert plan(t, 10_000, now=0.0) == ("serial", SERIAL_BLOCK_MAX, True)
    assert plan(t, 1280, now=0.0) == ("serial", 20, True)
    assert plan(t, 64 * SERIAL_BLOCK_MIN - 1, now=0.0) == ("serial", SERIAL_BLOCK_MIN, True)
    t.record("serial", 1.0, 10, now=0.0)
    # one untimed parallel step wakes the threads (and loads the kernels) ...
    assert plan(t, 10_000, now=0.1) == ("parallel", PRIME_STEPS, False)
    t.record("parallel", 9.0, PRIME_STEPS, now=0.1, timed=False)
    assert t.probe == 1 and "parallel" not in t.per_step
    # ... then a short and a long timed call: the time per step is their difference, free of
    # what every call costs once (0.3 s here)
    assert plan(t, 10_000, now=0.1) == ("parallel", PROBE_SHORT, True)
    t.record("parallel", 0.3 + 0.05 * PROBE_SHORT, PROBE_SHORT, now=0.2)
    assert plan(t, 10_000, now=0.2) == ("parallel", PROBE_LONG, True)
    t.record("parallel", 0.3 + 0.05 * PROBE_LONG, PROBE_LONG, now=0.3)
    assert t.probe == 0 and t.per_step["parallel"] == pytest.approx(0.05)
    # trusted for twice the steps timed: the long probe's
    assert plan(t, 10_000, now=0.4) == ("parallel", TRUST * PROBE_LONG, True)


def test_a_long_probe_cut_short_by_a_list_build_is_taken_again():
    t = timed(serial=1.0, parallel=1.0, at=0.0)
    t.per_step.pop("parallel")
    t.probe = 1
    t.record("parallel", 0.2, PROBE_SHORT, now=0.0)
    t.record("parallel", 0.2, PROBE_SHORT, now=0.0)  # the long call stopped early
    assert "parallel" not in t.per_step
    assert plan(t, 10_000, now=0.0) == ("parallel", PROBE_SHORT, True)
    # a serial call between restarts the trial from its priming step
    t.record("serial", 1.0, 1, now=0.0)
    assert plan(t, 10_000, now=0.0) == ("parallel", PRIME_STEPS, False)


def test_the_faster_kernel_runs_the_rest_and_threads_must_gain_five_percent():
    assert plan(timed(serial=1.0, parallel=0.5), 5000, now=1.0) == ("parallel", TRUST * 10, True)
    # a busy machine: the parallel kernel slower than one core
    assert plan(timed(serial=1.0, parallel=1.8), 5000, now=1.0) == ("serial", 5000, True)
    # a gain below GAIN is not worth the other core
    assert plan(timed(serial=1.0, parallel=1.0 / (0.99 * GAIN)), 5000, now=1.0)[0] == "serial"
    assert plan(timed(serial=1.0, parallel=1.0 / (1.01 * GAIN)), 5000, now=1.0)[0] == "parallel"


@pytest.mark.parametrize("slowdown", [1.4, 2.0, 6.0, 11.0])
def test_a_trial_on_a_busy_machine_costs_at_most_a_tenth_of_the_shortest_run_tried(slowdown):
    """Measured on this machine with a busy loop on the other core: the parallel kernels 2-11x
    slower than the serial one (11x at 3000 disks, 10x at 10,000, 2x at 1e5). The shortest run
    that tries them, driven through plan/record on those timings, takes at most a tenth longer
    than serially; at 1.4x, below CONFIRM_BELOW, the probe is taken twice."""
    t = warm()
    remaining, clock = MIN_TRIAL_RUN, 0.0
    kernels = set()
    while remaining > 0:
        kernel, cap, timed = plan(t, remaining, now=clock)
        steps = min(cap, remaining)
        seconds = steps * 1e-3 * (slowdown if kernel == "parallel" else 1.0)  # 1 ms a step
        clock += seconds
        t.record(kernel, seconds, steps, now=clock, timed=timed)
        kernels.add(kernel)
        remaining -= steps
    assert kernels == {"serial", "parallel"} and t.faster() == "serial"
    assert clock <= 1.1 * MIN_TRIAL_RUN * 1e-3


def probe(t: KernelTimes, per_step: float, now: float, once: float = 0.3):
    """A short and a long timed parallel call at ``per_step``, each costing ``once`` more."""
    assert plan(t, 10_000, now=now) == ("parallel", PROBE_SHORT, True)
    t.record("parallel", once + per_step * PROBE_SHORT, PROBE_SHORT, now=now)
    assert plan(t, 10_000, now=now) == ("parallel", PROBE_LONG, True)
    t.record("parallel", once + per_step * PROBE_LONG, PROBE_LONG, now=now)


def test_a_probe_that_finds_threads_a_little_slower_is_taken_again_and_the_faster_counts():
    """Seen on this machine, idle, 3000 disks: one run in twelve timed the parallel kernels at
    162 us a step (the serial 155 us, the parallel 80-96 us in the other eleven) and ran
    serially throughout. A loss by less than CONFIRM_BELOW is taken once more at once."""
    t = warm()
    t.record("serial", 1.0 * 10, 10, now=0.0)
    assert plan(t, 10_000, now=0.0) == ("parallel", PRIME_STEPS, False)
    t.record("parallel", 9.0, PRIME_STEPS, now=0.0, timed=False)
    probe(t, 1.05, now=0.1)
    assert "parallel" not in t.per_step and t.trial
    probe(t, 0.5, now=0.2)  # the threads awake already: no priming step
    assert t.per_step["parallel"] == pytest.approx(0.5) and not t.trial
    assert plan(t, 10_000, now=0.3) == ("parallel", TRUST * PROBE_LONG, True)
    # the second probe slower than the first: the first counts
    t = timed(serial=1.0, parallel=1.0, at=0.0)
    t.per_step.pop("parallel")
    t.probe = 1
    probe(t, 1.2, now=0.0)
    probe(t, 1.4, now=0.0)
    assert t.per_step["parallel"] == pytest.approx(1.2)
    assert plan(t, 10_000, now=0.1) == ("serial", 10_000, True)
    # a loss by CONFIRM_BELOW or more (a busy machine) is not taken again
    t = timed(serial=1.0, parallel=1.0, at=0.0)
    t.per_step.pop("parallel")
    t.probe = 1
    probe(t, CONFIRM_BELOW, now=0.0)
    assert t.per_step["parallel"] == pytest.approx(CONFIRM_BELOW)
    assert plan(t, 10_000, now=0.1) == ("serial", 10_000, True)
    # a serial call between the two probes starts the trial again: the lost probe is dropped
    t = timed(serial=1.0, parallel=1.0, at=0.0)
    t.per_step.pop("parallel")
    t.probe = 1
    probe(t, 1.1, now=0.0)
    t.record("serial", 1.0, 1, now=0.0)
    assert plan(t, 10_000, now=0.0) == ("parallel", PRIME_STEPS, False)
    t.record("parallel", 9.0, PRIME_STEPS, now=0.0, timed=False)
    probe(t, 1.3, now=0.0)
    assert "parallel" not in t.per_step  # a narrow loss again, to be confirmed
    probe(t, 1.25, now=0.0)
    assert t.per_step["parallel"] == pytest.approx(1.25)


def test_the_kernel_not_in_use_is_timed_again_once_its_time_is_old():
    t = timed(serial=1.0, parallel=2.0, at=0.0)
    t.record("serial", 1.0, 1, now=RETRY_SECONDS)  # the kernel in use stays fresh
    assert plan(t, 5000, now=RETRY_SECONDS - 1)[0] == "serial"
    assert plan(t, 5000, now=RETRY_SECONDS + 1) == ("parallel", PRIME_STEPS, False)
    t.record("parallel", 1.0, PRIME_STEPS, now=RETRY_SECONDS + 1, timed=False)
    t.record("parallel", 0.2 * PROBE_SHORT, PROBE_SHORT, now=RETRY_SECONDS + 1)
    # the machine became idle: the new time replaces the old one ...
    t.record("parallel", 0.2 * PROBE_LONG, PROBE_LONG, now=RETRY_SECONDS + 2)
    assert t.per_step["parallel"] == pytest.approx(0.2)
    assert plan(t, 5000, now=RETRY_SECONDS + 3) == ("parallel", TRUST * PROBE_LONG, True)
    # ... and later calls within RETRY_SECONDS are averaged with it, by their steps
    t.record("parallel", 0.4, 1, now=RETRY_SECONDS + 4)
    assert t.per_step["parallel"] == pytest.approx((0.5 * 0.2 * PROBE_LONG + 0.4)
                                                   / (0.5 * PROBE_LONG + 1))


def test_a_call_counts_by_its_steps_so_a_one_step_call_does_not_flip_the_choice():
    """A call's time includes what every call costs once (cutting the list into bands, waking
    the threads): spread over one step it looks slow. Seen in a run of 3000 disks: parallel
    calls of 118-276 steps at 101-104 us a step, then the run's last call of 1 step at 333 us,
    which made the serial kernel (206 us) look faster for the next run."""
    t = timed(serial=2.0, parallel=1.0)
    t.record("parallel", 1.0 * 276, 276, now=1.0)
    t.record("parallel", 3.3, 1, now=1.0)
    steps = 0.5 * (0.5 * 10 + 276)  # the earlier steps, each call halving their weight
    assert t.per_step["parallel"] == pytest.approx((steps * 1.0 + 3.3) / (steps + 1))
    assert plan(t, 5000, now=2.0)[0] == "parallel"
    # while a long call that slows down moves the time at once
    t.record("parallel", 2.5 * 300, 300, now=2.0)
    assert plan(t, 5000, now=3.0)[0] == "serial"


def test_the_parallel_calls_grow_with_the_steps_timed_so_a_busy_machine_costs_little():
    """A probe of a few steps can miss the other load; the calls after it start short and grow
    with the steps timed, so finding the parallel kernels slow costs one short call."""
    t = timed(serial=1.0, parallel=0.5, at=0.0)
    caps = []
    for call in range(6):
        kernel, cap, timed_call = plan(t, 100_000, now=1.0)
        assert kernel == "parallel" and timed_call
        caps.append(cap)
        t.record("parallel", 0.5 * cap, cap, now=1.0)
    assert caps[0] == TRUST * 10 and all(b > a for a, b in zip(caps, caps[1:]))
    assert caps[-1] > 200  # a few calls on, a call of a run's length
    # the machine turns busy: one call of that length, then serial
    t.record("parallel", 5.0 * caps[-1], caps[-1], now=1.0)
    assert plan(t, 100_000, now=1.0) == ("serial", 100_000, True)
    # a trial that picks the parallel kernels on a busy machine loses one short call
    t = timed(serial=1.0, parallel=0.5, at=0.0)
    _, cap, _ = plan(t, 100_000, now=1.0)
    t.record("parallel", 5.0 * cap, cap, now=1.0)
    assert plan(t, 100_000, now=1.0)[0] == "serial" and cap * (5.0 - 1.0) <= 0.2 * MIN_TRIAL_RUN


def test_a_trial_begun_goes_on_when_fewer_than_min_trial_run_steps_are_left():
    """A run of MIN_TRIAL_RUN + 4 steps: after the serial block fewer than MIN_TRIAL_RUN are
    left, and the parallel probe must still come (it was skipped: 1e6 disks never tried
    threads in a 520-step run)."""
    t = warm()
    kernel, cap, _ = plan(t, MIN_TRIAL_RUN + 4, now=0.0)
    assert kernel == "serial"
    t.record("serial", 1.0 * cap, cap, now=0.0)
    left = MIN_TRIAL_RUN + 4 - cap
    assert left < MIN_TRIAL_RUN
    assert plan(t, left, now=0.0) == ("parallel", PRIME_STEPS, False)
    t.record("parallel", 1.0, PRIME_STEPS, now=0.0, timed=False)
    assert plan(t, left - 1, now=0.0) == ("parallel", PROBE_SHORT, True)
    t.record("parallel", 0.6, PROBE_SHORT, now=0.0)
    assert plan(t, left - 3, now=0.0) == ("parallel", PROBE_LONG, True)
    t.record("parallel", 1.4, PROBE_LONG, now=0.0)  # (1.4 - 0.6) / 4 = 0.2 per step
    assert not t.trial
    assert plan(t, left - 9, now=0.0) == ("parallel", TRUST * PROBE_LONG, True)
    # the trial over, a short run does not start another
    assert plan(t, 100, now=2 * RETRY_SECONDS) == ("parallel", TRUST * PROBE_LONG, True)


def test_short_runs_take_the_known_faster_kernel_or_the_serial_one():
    assert plan(KernelTimes(), MIN_TRIAL_RUN - 1, now=0.0) == ("serial", MIN_TRIAL_RUN - 1, True)
    assert plan(timed(1.0, 0.4), 5, now=100 * RETRY_SECONDS) == ("parallel", 5, True)


@pytest.fixture(scope="module")
def start():
    return relaxed_packing(PARALLEL_MIN_PARTICLES, LAW, 0.86, seed=3, max_iter=300,
                           velocity=0.01)


def test_a_run_that_switches_kernels_is_bitwise_the_serial_run(start, monkeypatch):
    monkeypatch.setattr(threads, "_TIMES", {})
    serial = Simulation(start.copy(), LAW, threads=1)
    auto = Simulation(start.copy(), LAW, threads=2)
    if not auto.parallel:
        pytest.skip("one core only")
    steps = MIN_TRIAL_RUN + 100
    serial.run_md(steps)
    auto.run_md(steps)
    md = auto.thread_choice["md"]
    assert md["parallel_blocks"] >= 1 and md["serial_blocks"] >= 1
    assert md["parallel_s_per_step"] > 0 and md["serial_s_per_step"] > 0
    assert auto.thread_choice["chosen"] == md["chosen"] in ("serial", "parallel")
    for name in ("positions", "velocities", "angular_velocities"):
        assert np.array_equal(getattr(auto.state, name), getattr(serial.state, name)), name
    assert np.array_equal(auto.spring, serial.spring)
    assert auto.force_evaluations == serial.force_evaluations
    # FIRE likewise, in blocks of iterations
    results = [sim.relax(ftol=1e-6, max_iter=2000) for sim in (serial, auto)]
    assert results[0] == results[1]
    assert np.array_equal(auto.state.positions, serial.state.positions)
    assert auto.thread_choice["fire"]["parallel_blocks"] >= 1


def test_a_slow_parallel_kernel_is_left_after_its_block(start, monkeypatch):
    """What a busy machine looks like to the run: the parallel block timed slow, the rest
    serial, and a second run of the same size in the process times nothing new."""
    monkeypatch.setattr(threads, "_TIMES", {})
    auto = Simulation(start.copy(), LAW, threads=2)
    if not auto.parallel:
        pytest.skip("one core only")
    record = threads.KernelTimes.record

    def slow_parallel(self, kernel, seconds, steps, now=None, timed=True):
        record(self, kernel, seconds * (20.0 if kernel == "parallel" else 1.0), steps, now,
               timed)

    monkeypatch.setattr(threads.KernelTimes, "record", slow_parallel)
    auto.run_md(MIN_TRIAL_RUN + 50)
    md = auto.thread_choice["md"]
    assert md["chosen"] == "serial" and md["parallel_blocks"] == 1  # its probe only
    again = Simulation(start.copy(), LAW, threads=2)
    again.run_md(MIN_TRIAL_RUN + 50)
    assert again.thread_choice["md"]["parallel_blocks"] == 1  # the same process-wide times


def test_kernels_parallel_never_times_and_a_bad_mode_is_refused(start):
    sim = Simulation(start.copy(), LAW, threads=2, kernels="parallel")
    sim.run_md(50)
    assert "md" not in sim.thread_choice
    assert sim.thread_choice["chosen"] == ("parallel" if sim.parallel else "serial")
    with pytest.raises(ValueError, match=r"kernels must be one of \('auto', 'parallel'\)"):
        Simulation(start.copy(), LAW, kernels="fast")
    assert simulation.KERNEL_MODES == ("auto", "parallel")
