"""firmware_model.rtsched: the real-time loop's phase lock (pure) and its SCHED_FIFO guard."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from firmware_model import rtsched

T = 1 / 400


@pytest.mark.parametrize(
    ("phase", "expect"),
    [
        (0.25, 0.0),  # already where it should be: no correction
        (0.26, -rtsched.PHASE_GAIN * 0.01),  # a little late: earlier by gain x error
        (0.24, rtsched.PHASE_GAIN * 0.01),
        (0.7, -rtsched.PHASE_MAX_STEP),  # nearly half a period late: the bounded step earlier
        (0.8, rtsched.PHASE_MAX_STEP),  # past half a period: wrapped, the bounded step later
        (1.25, 0.0),  # one period later is the same phase
    ],
)
def test_phase_step_moves_the_deadline_toward_the_sample_grid(phase, expect):
    rx = 100.0
    step = rtsched.phase_step(rx + phase * T, rx, T)
    assert step == pytest.approx(expect * T, abs=1e-12)


def test_phase_lock_converges_and_holds():
    """From the worst phase (the deadline on the sample's arrival) to the target offset within
    the bound per cycle; then it stays there (corrections below a microsecond)."""
    rx0, deadline = 0.0, 0.0
    steps = []
    for k in range(1, 400):
        deadline += T
        rx = rx0 + k * T  # a sample every period
        s = rtsched.phase_step(deadline, rx, T)
        assert abs(s) <= rtsched.PHASE_MAX_STEP * T + 1e-15
        deadline += s
        steps.append(s)
    phase = ((deadline - (rx0 + 399 * T)) / T) % 1.0
    assert phase == pytest.approx(rtsched.PHASE_OFFSET, abs=0.002)
    assert max(abs(s) for s in steps[-50:]) < 1e-6


GUARD = """
import os, sys, time
from firmware_model.rtsched import RealtimeScheduling
s = RealtimeScheduling()
granted = s.enter(5)
print("granted" if granted else "refused " + s.reason, flush=True)
if granted:
    t0 = time.monotonic()
    while s.active and time.monotonic() - t0 < 3.0:  # spin: never block
        pass
    print(s.report()["state"], os.sched_getscheduler(0) == os.SCHED_OTHER, s.dropped, flush=True)
"""


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no sched_setscheduler")
def test_a_spinning_fifo_loop_is_dropped_by_the_kernel_guard():
    """A SCHED_FIFO process that never blocks gets SIGXCPU after RTTIME_SOFT_US of CPU and is back
    under SCHED_OTHER (it could otherwise starve a core: this machine does not throttle RT tasks)."""
    p = subprocess.run([sys.executable, "-c", GUARD], capture_output=True, text=True, timeout=30)
    lines = p.stdout.split("\n")
    if lines[0].startswith("refused"):
        pytest.skip(f"SCHED_FIFO not permitted here: {lines[0]}")
    assert p.returncode == 0, p.stderr
    assert lines[1] == "dropped True 1"
