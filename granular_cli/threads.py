"""Which kernels a run uses, serial or parallel, from timing the run's own steps.

The serial and parallel kernels give bitwise the same trajectory, so a run may switch between
them at any call of a kernel. On an idle machine two threads can be faster from a few thousand
disks on; on a machine whose other core is busy they were 1.7-7x slower than one (a descheduled
thread stalls the other at every barrier). So the run itself is the measurement, and the trial
of the parallel kernels is kept short, since on a busy machine every step of it is lost:

1. a timed block of serial steps (about 1/64 of the run, 8 to 50 steps);
2. one untimed parallel step (it wakes the threads and, the first time in the process, loads
   or compiles the kernels), then two timed calls of PROBE_SHORT and PROBE_LONG steps: the
   parallel time per step is their difference over the difference of their steps, free of
   what every call costs once (cutting the list into bands, or the copy into cell order when
   the disks are not in spatial order: once per list build in a real run, but several steps
   in a probe);
   A probe that finds the parallel kernels slower, but by less than CONFIRM_BELOW, is taken
   once more at once, and the faster of the two counts: on this machine, idle, one run in
   twelve at 3000 disks timed them at twice their time (a hiccup in a call of a few steps)
   and ran serially. A busy machine makes them slower by more, and is not probed twice;
3. the rest on the faster, the parallel kernels only if faster by GAIN. Every later call is
   timed too, so a kernel that slows down is left; a call of the parallel kernels takes at most
   TRUST times the steps they were timed over (which grow with every call), since a probe of a
   few steps can miss the other load: on this machine with a busy loop on the other core the
   probe once gave 142 us a step and the next call, 118 steps, 1065 us (the serial 206 us).

The times are averaged over calls by their steps: a call's time holds what every call costs
once, which a call of one step (a run's last) would show as a slow kernel.

The times are kept per (kernel kind, disks, threads) for the process; the kernel not in use is
tried again once its time is older than RETRY_SECONDS, since the load of a shared machine
changes. Every timed step is a step of the run (nothing is timed on copies). A run shorter
than MIN_TRIAL_RUN steps takes the faster kernel known, or the serial one when none is known,
unless a trial has begun: a trial on a machine where the parallel kernels are 11x slower (as
measured with a busy loop on the other core at 3000 and 10,000 disks) costs (PRIME_STEPS +
PROBE_SHORT + PROBE_LONG) x 10 serial steps, under a tenth of the shortest run that starts one.
(With 512 it was 9% of a 1000-step run at 10,000 disks, which then took 12.8% longer than
serially.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

SERIAL_BLOCK_MIN = 8      # the timed serial block: at least this many steps ...
SERIAL_BLOCK_MAX = 50     # ... at most this many ...
SERIAL_FRACTION = 1 / 64  # ... and about this fraction of the steps the run has left
PRIME_STEPS = 1           # the untimed parallel step before the timed ones
PROBE_SHORT = 2           # the two timed parallel calls of a trial
PROBE_LONG = 6
MIN_TRIAL_RUN = 1024
GAIN = 1.05               # the parallel kernels are kept only if faster by this factor
CONFIRM_BELOW = 1.5       # a probe slower than serial by less than this is taken again
RETRY_SECONDS = 30.0      # a kernel's time is taken again after this long
SMOOTHING = 0.5           # at each call the steps timed before keep 1 - SMOOTHING of their weight
TRUST = 2.0               # a parallel call takes at most this times the steps timed (decayed)


@dataclass
class KernelTimes:
    """Seconds per step of each kernel ("serial", "parallel"), when each was last timed, and
    where a trial of the parallel kernels stands."""
    per_step: dict = field(default_factory=dict)
    weight: dict = field(default_factory=dict)  # the steps (decayed) behind each per_step
    timed_at: dict = field(default_factory=dict)
    blocks: dict = field(default_factory=dict)
    warm: set = field(default_factory=set)  # kernels that ran once: compiled or loaded
    probe: int = 0            # the parallel trial's next call: 0 prime, 1 short, 2 long
    short: tuple = (0.0, 0)   # the short call's (seconds, steps)
    first: float = 0.0        # a lost probe's time per step, while it is taken again (0: none)
    trial: bool = False       # a trial has begun: it goes on to its end whatever is left

    def record(self, kernel: str, seconds: float, steps: int, now: float | None = None,
               timed: bool = True):
        """A call of ``kernel`` that took ``steps`` steps in ``seconds``; an untimed one
        (``timed`` False: a kernel's first call, or the priming step) only marks it."""
        first = kernel not in self.warm
        self.warm.add(kernel)
        probe, self.probe = self.probe, 0
        if kernel == "parallel" and probe == 2:
            self.trial = False  # the long probe ends the trial (or restarts the probe below)
        if kernel == "serial":
            self.first = 0.0  # a serial call between two probes: the trial starts again
        if kernel == "parallel" and not timed:
            self.probe = 1
            return
        if not timed or first or steps <= 0 or seconds <= 0:
            return
        now = time.monotonic() if now is None else now
        new = seconds / steps
        if kernel == "parallel" and probe == 1:
            self.short = (seconds, steps)
            self.probe = 2
            return
        if kernel == "parallel" and probe == 2:
            s0, k0 = self.short
            if steps <= k0:  # the long call ended early (a list build): probe again
                self.probe = 1
                self.trial = True
                return
            marginal = (seconds - s0) / (steps - k0)
            new = marginal if marginal > 0 else new
            if self.first:  # the second probe: the faster of the two
                new, self.first = min(new, self.first), 0.0
            elif self.fresh("serial", now) and (self.per_step["serial"] <= GAIN * new
                                                and new < CONFIRM_BELOW * self.per_step["serial"]):
                self.first = new  # a narrow loss: probe again (the threads are awake)
                self.probe = 1
                self.trial = True
                return
        # averaged with the earlier calls by steps (module docstring); a time older than
        # RETRY_SECONDS is of another load: replaced, not averaged
        seconds_sum, steps_sum = new * steps, float(steps)
        if self.fresh(kernel, now):
            old_steps = (1 - SMOOTHING) * self.weight[kernel]
            seconds_sum += old_steps * self.per_step[kernel]
            steps_sum += old_steps
        self.weight[kernel] = steps_sum
        self.per_step[kernel] = seconds_sum / steps_sum
        self.timed_at[kernel] = now
        self.blocks[kernel] = self.blocks.get(kernel, 0) + 1

    def fresh(self, kernel: str, now: float) -> bool:
        return kernel in self.per_step and now - self.timed_at[kernel] < RETRY_SECONDS

    def faster(self) -> str | None:
        s, p = self.per_step.get("serial"), self.per_step.get("parallel")
        if s is None or p is None:
            return None
        return "parallel" if s > GAIN * p else "serial"

    def summary(self) -> dict:
        """What ``--json`` shows: each kernel's time per step, calls timed, and the choice."""
        out = {"chosen": self.faster() or "serial"}
        for k in ("serial", "parallel"):
            if k in self.per_step:
                out[f"{k}_s_per_step"] = self.per_step[k]
                out[f"{k}_blocks"] = self.blocks[k]
        return out


def plan(times: KernelTimes, remaining: int,
         now: float | None = None) -> tuple[str, int, bool]:
    """The kernel for the next call, the most steps it may take before it returns, and whether
    the call is timed: (kernel, cap, timed); outside a trial cap == remaining for the serial
    kernel and at most TRUST times the steps timed for the parallel ones."""
    now = time.monotonic() if now is None else now
    if remaining < MIN_TRIAL_RUN and not times.trial:
        kernel = times.faster() or "serial"
        return kernel, _trusted(times, kernel, remaining), True
    if not times.fresh("serial", now) or not times.fresh("parallel", now):
        times.trial = True
    if not times.fresh("serial", now):
        if "serial" not in times.warm:
            return "serial", 1, False
        block = int(remaining * SERIAL_FRACTION)
        return "serial", min(SERIAL_BLOCK_MAX, max(SERIAL_BLOCK_MIN, block)), True
    if not times.fresh("parallel", now):
        if times.probe == 0:
            return "parallel", PRIME_STEPS, False
        return "parallel", PROBE_SHORT if times.probe == 1 else PROBE_LONG, True
    times.trial = False  # both times fresh: no trial open (also after a serial retrial)
    kernel = times.faster()
    return kernel, _trusted(times, kernel, remaining), True


def _trusted(times: KernelTimes, kernel: str, remaining: int) -> int:
    """The steps the next call of ``kernel`` may take: all that remain for the serial one, at
    most TRUST times the steps timed for the parallel ones (module docstring)."""
    if kernel != "parallel":
        return remaining
    timed_steps = times.weight.get("parallel", 0.0)
    return min(remaining, max(PROBE_LONG, int(TRUST * timed_steps)))


_TIMES: dict = {}  # (kind, n, threads) -> KernelTimes, for the process


def kernel_times(kind: str, n: int, threads: int) -> KernelTimes:
    return _TIMES.setdefault((kind, n, threads), KernelTimes())
