"""The campaign's progress (issue 26): a line for every phase, each ETA from that phase's own
measured rate over a recent window (a slower pair after a fast one moves the ETA at once)."""

from __future__ import annotations

import io

from fcsitl.campaign.progress import Progress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_eta_follows_the_recent_rate_of_its_phase():
    clock, s = Clock(), io.StringIO()
    pr = Progress(400, s, label="flights", clock=clock)  # the flying phase (no prefix: "flights")
    pr.RATE_WINDOW_S = 30.0
    for _ in range(10):  # 10 flights every 10 s: 1 flight/s for 100 s
        clock.t += 10.0
        pr.add(10)
    assert pr.rate() == 1.0
    for _ in range(4):  # then 5 flights/s: within the window the rate is the new one
        clock.t += 10.0
        pr.add(50)
    assert pr.rate() == 5.0
    left = pr.total - pr.done
    clock.t += 10.0
    pr.show()
    last = s.getvalue().splitlines()[-1]
    assert last.startswith("campaign: [") and f"{pr.done}/400 flights" in last
    assert f"ETA {left / 5.0:5.0f} s" in last


def test_every_phase_has_its_own_line_unit_and_eta():
    s = io.StringIO()
    for phase, label, total in (("search hinf", "generations", 16), ("SITL replays hinf", "replays", 4)):
        clock = Clock()
        pr = Progress(total, s, label=label, phase=phase, clock=clock)
        for _ in range(total):
            clock.t += 2.0
            pr.add(1)
    lines = s.getvalue().splitlines()
    assert lines[0].startswith("campaign: search hinf: [") and "1/16 generations" in lines[0]
    assert "2.0 s each" in lines[0] and "ETA    30 s" in lines[0]  # 0.5 per second: 15 left
    assert any(line.startswith("campaign: SITL replays hinf: [") and "4/4 replays" in line for line in lines)
