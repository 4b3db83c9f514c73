"""Real-time scheduling for a real-time loop (``--realtime``): SCHED_FIFO with a kernel-enforced
guard, so a loop keeps its deadline on a busy machine and can never starve it.

A loop under the normal scheduler (SCHED_OTHER) waits behind every runnable process when it wakes
up: on a 2-core machine at load 10 a bare 400 Hz ``select`` loop misses 15-40 deadlines in 3 s
and its p99 period jitter is 2-4 ms (docs/benchmarks.md); raising its nice value does not help.
Under SCHED_FIFO the same loop misses none, p99 30-60 µs. This is what flight stacks on Linux do
(PX4's POSIX work queues and ArduPilot's Linux HAL threads run SCHED_FIFO).

A SCHED_FIFO process that never blocks would starve a core (this machine does not throttle
real-time tasks: ``/proc/sys/kernel/sched_rt_runtime_us`` = 1000000 of 1000000). The guard is the
kernel's own ``RLIMIT_RTTIME``: after :data:`RTTIME_SOFT_US` of CPU time without a blocking system
call the kernel sends SIGXCPU, whose handler drops the process back to SCHED_OTHER (counted and
logged by the caller); after :data:`RTTIME_HARD_US` it kills it (a loop stuck that long is dead
anyway). ``SCHED_RESET_ON_FORK``: a child never inherits the priority.
"""

from __future__ import annotations

import os
import resource
import signal
from types import FrameType

#: default SCHED_FIFO priority of a real-time loop (1..99; PX4's work queues use the upper half,
#: we stay low: anything the machine itself runs at real-time priority comes first)
DEFAULT_PRIORITY = 10
#: CPU time without blocking before SIGXCPU drops the loop to SCHED_OTHER [µs]
RTTIME_SOFT_US = 200_000
#: ... and before the kernel kills it [µs]
RTTIME_HARD_US = 2_000_000


#: phase lock: the firmware's deadline falls this fraction of a period after the newest sensor
#: sample's arrival (its cycle then flies a fresh sample, and its answer reaches the plant early
#: in the plant's period, far from the plant's own deadline)
PHASE_OFFSET = 0.25
PHASE_GAIN = 0.05  #: fraction of the phase error corrected per cycle
PHASE_MAX_STEP = 0.01  #: largest correction per cycle [periods] (25 µs at 400 Hz)


def phase_step(
    deadline: float,
    sensor_rx: float,
    period: float,
    offset: float = PHASE_OFFSET,
    gain: float = PHASE_GAIN,
    max_step: float = PHASE_MAX_STEP,
) -> float:
    """How far [s] to move the next ``deadline`` toward ``offset`` periods after ``sensor_rx``
    (the newest sensor's arrival, same clock), by a bounded fraction of the wrapped phase error.

    The sample clock is the plant's; a real autopilot's fast loop runs on its IMU's samples
    (ArduPilot waits for the INS sample, PX4 schedules the rate controller on the gyro
    publication). Here the deadline scheduler keeps owning time and is only nudged onto the
    sample grid, at most ``max_step`` periods a cycle, so its period jitter stays measurable.
    """
    e = (deadline - sensor_rx) / period - offset
    e -= round(e)  # wrapped to [-0.5, 0.5] periods
    step = -gain * e
    return max(-max_step, min(max_step, step)) * period


class RealtimeScheduling:
    """The process's scheduling: :meth:`enter` SCHED_FIFO (or say why not), :meth:`leave` it.

    ``state`` is what the loop ran under: ``"off"`` (not asked), ``"fifo"`` (granted),
    ``"refused"`` (not permitted or not supported: SCHED_OTHER) or ``"dropped"`` (granted, then the
    guard fired); ``active`` whether SCHED_FIFO is in force now.
    """

    def __init__(self) -> None:
        self.state = "off"
        self.priority = 0
        self.reason = ""
        self.dropped = 0  #: times the RLIMIT_RTTIME guard dropped the priority
        self.active = False

    def enter(self, priority: int) -> bool:
        """Ask for SCHED_FIFO at ``priority`` (0: do not ask). True when granted."""
        if priority <= 0:
            return False
        policy = getattr(os, "SCHED_FIFO", None)
        if policy is None or not hasattr(os, "sched_setscheduler"):
            self.state, self.reason = "refused", "SCHED_FIFO is not available on this system"
            return False
        try:
            old = resource.getrlimit(resource.RLIMIT_RTTIME)
            hard = RTTIME_HARD_US if old[1] == resource.RLIM_INFINITY else min(old[1], RTTIME_HARD_US)
            resource.setrlimit(resource.RLIMIT_RTTIME, (min(RTTIME_SOFT_US, hard), hard))
            signal.signal(signal.SIGXCPU, self._on_xcpu)
            os.sched_setscheduler(0, policy | getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_param(priority))
        except (OSError, ValueError, AttributeError) as e:
            self.state = "refused"
            self.reason = getattr(e, "strerror", None) or str(e)
            return False
        self.state, self.priority, self.active = "fifo", priority, True
        return True

    def _on_xcpu(self, signum: int, frame: FrameType | None) -> None:
        if self.active:
            self.leave()
            self.state = "dropped"
            self.reason = f"SIGXCPU: {RTTIME_SOFT_US / 1000:g} ms of CPU without blocking"
            self.dropped += 1

    def leave(self) -> None:
        """Back to SCHED_OTHER (idempotent)."""
        if not self.active:
            return
        self.active = False
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass

    def report(self) -> dict[str, object]:
        return {"state": self.state, "priority": self.priority, "reason": self.reason, "dropped": self.dropped}


__all__ = [
    "DEFAULT_PRIORITY",
    "PHASE_GAIN",
    "PHASE_MAX_STEP",
    "PHASE_OFFSET",
    "RTTIME_HARD_US",
    "RTTIME_SOFT_US",
    "RealtimeScheduling",
    "phase_step",
]
