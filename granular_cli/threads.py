"""Which kernels a run uses, serial or parallel, from timing the run's own steps.

The serial and parallel kernels give bitwise the same trajectory, so a run may switch between
them at any call of a kernel. On an idle machine two threads are faster from a few thousand
disks on; on a machine whose other core is busy they are slower than one (a descheduled thread
stalls the other at every barrier). So the run itself is the measurement: its first steps go in
short timed blocks, first on the parallel kernels, then on the serial one, and the rest on the
faster (a kernel's first block in the process, which loads or compiles it, is not timed); the
choice is remembered per (kernel kind, disks, threads) for the process, and the
kernel not in use is timed again by a short block once its time is older than RETRY_SECONDS,
since the load of a shared machine changes. No step is spent on copies.

A run shorter than MIN_TRIAL_RUN steps takes the faster kernel known, or the serial one when
none is known: a wrong guess costs at most those few steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

TRIAL_STEPS_MIN = 8       # a timed block: at least this many steps ...
TRIAL_STEPS_MAX = 50      # ... at most this many ...
TRIAL_FRACTION = 1 / 16   # ... and about this fraction of the steps the run has left
WARM_STEPS = 2            # a kernel's first block in the process, untimed (loads or compiles)
MIN_TRIAL_RUN = 4 * TRIAL_STEPS_MIN
GAIN = 1.05               # the parallel kernels are kept only if faster by this factor
RETRY_SECONDS = 30.0      # a kernel's time is taken again after this long
SMOOTHING = 0.5           # weight of a new block in a kernel's (fresh) time per step


@dataclass
class KernelTimes:
    """Seconds per step of each kernel ("serial", "parallel") and when each was last timed."""
    per_step: dict = field(default_factory=dict)
    timed_at: dict = field(default_factory=dict)
    blocks: dict = field(default_factory=dict)
    warm: set = field(default_factory=set)  # kernels that ran once: compiled or loaded

    def record(self, kernel: str, seconds: float, steps: int, now: float | None = None):
        if kernel not in self.warm:  # the first block loads or compiles: not a speed
            self.warm.add(kernel)
            return
        if steps <= 0 or seconds <= 0:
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
        """What ``--json`` shows: each kernel's time per step, blocks timed, and the choice."""
        out = {"chosen": self.faster() or "serial"}
        for k in ("serial", "parallel"):
            if k in self.per_step:
                out[f"{k}_s_per_step"] = self.per_step[k]
                out[f"{k}_blocks"] = self.blocks[k]
        return out


def plan(times: KernelTimes, remaining: int, now: float | None = None) -> tuple[str, int]:
    """The kernel for the next call and the most steps it may take before it returns to be
    timed against the other: (kernel, cap); cap == remaining when no block is being timed."""
    now = time.monotonic() if now is None else now
    if remaining < MIN_TRIAL_RUN:
        return times.faster() or "serial", remaining
    block = min(TRIAL_STEPS_MAX, max(TRIAL_STEPS_MIN, int(remaining * TRIAL_FRACTION)))
    for kernel in ("parallel", "serial"):
        if not times.fresh(kernel, now):
            return kernel, min(block if kernel in times.warm else WARM_STEPS, remaining)
    return times.faster(), remaining


_TIMES: dict = {}  # (kind, n, threads) -> KernelTimes, for the process


def kernel_times(kind: str, n: int, threads: int) -> KernelTimes:
    return _TIMES.setdefault((kind, n, threads), KernelTimes())
