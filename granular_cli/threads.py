"""Which kernels a run uses, serial or parallel, from timing the run's own steps.

The serial and parallel kernels give bitwise the same trajectory, so a run may switch between
them at any call of a kernel. On an idle machine two threads are faster from a few thousand
disks on; on a machine whose other core is busy they are 3-6x slower than one (a descheduled
thread stalls the other at every barrier). So the run itself is the measurement, and the trial
of the parallel kernels is kept short, since on a busy machine every step of it is lost:

1. a timed block of serial steps (about 1/64 of the run, 4 to 50 steps);
2. one untimed parallel step (it wakes the threads and, the first time in the process, loads
   or compiles the kernels), then PARALLEL_PROBE_STEPS timed parallel steps;
3. the rest on the faster, the parallel kernels only if faster by GAIN. Every later call is
   timed too, so a kernel that slows down is left.

The times are kept per (kernel kind, disks, threads) for the process; the kernel not in use is
tried again once its time is older than RETRY_SECONDS, since the load of a shared machine
changes. No step is spent on copies. A run shorter than MIN_TRIAL_RUN steps takes the faster
kernel known, or the serial one when none is known: a trial on a busy machine costs about
(1 + PARALLEL_PROBE_STEPS) x 5 serial steps, at most 10% of such a run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

SERIAL_BLOCK_MIN = 4      # the timed serial block: at least this many steps ...
SERIAL_BLOCK_MAX = 50     # ... at most this many ...
SERIAL_FRACTION = 1 / 64  # ... and about this fraction of the steps the run has left
PRIME_STEPS = 1           # the untimed parallel step before the timed ones
PARALLEL_PROBE_STEPS = 4  # the timed parallel steps of a trial
MIN_TRIAL_RUN = 256
GAIN = 1.05               # the parallel kernels are kept only if faster by this factor
RETRY_SECONDS = 30.0      # a kernel's time is taken again after this long
SMOOTHING = 0.5           # weight of a new call in a kernel's (fresh) time per step


@dataclass
class KernelTimes:
    """Seconds per step of each kernel ("serial", "parallel"), when each was last timed, and
    whether the last call was the untimed step that primes the parallel kernels."""
    per_step: dict = field(default_factory=dict)
    timed_at: dict = field(default_factory=dict)
    blocks: dict = field(default_factory=dict)
    warm: set = field(default_factory=set)  # kernels that ran once: compiled or loaded
    primed: bool = False

    def record(self, kernel: str, seconds: float, steps: int, now: float | None = None,
               timed: bool = True):
        """A call of ``kernel`` that took ``steps`` steps in ``seconds``; an untimed one
        (``timed`` False: a kernel's first call, or the priming step) only marks it."""
        first = kernel not in self.warm
        self.warm.add(kernel)
        self.primed = kernel == "parallel" and not timed
        if not timed or first or steps <= 0 or seconds <= 0:
            return
        now = time.monotonic() if now is None else now
        new = seconds / steps
        # a time older than RETRY_SECONDS is of another load: replaced, not averaged
        old = self.per_step.get(kernel) if self.fresh(kernel, now) else None
        self.per_step[kernel] = new if old is None else SMOOTHING * new + (1 - SMOOTHING) * old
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
    the call is timed: (kernel, cap, timed); cap == remaining outside a trial."""
    now = time.monotonic() if now is None else now
    if remaining < MIN_TRIAL_RUN:
        return times.faster() or "serial", remaining, True
    if not times.fresh("serial", now):
        if "serial" not in times.warm:
            return "serial", 1, False
        block = int(remaining * SERIAL_FRACTION)
        return "serial", min(SERIAL_BLOCK_MAX, max(SERIAL_BLOCK_MIN, block)), True
    if not times.fresh("parallel", now):
        if not times.primed:
            return "parallel", PRIME_STEPS, False
        return "parallel", PARALLEL_PROBE_STEPS, True
    return times.faster(), remaining, True


_TIMES: dict = {}  # (kind, n, threads) -> KernelTimes, for the process


def kernel_times(kind: str, n: int, threads: int) -> KernelTimes:
    return _TIMES.setdefault((kind, n, threads), KernelTimes())
