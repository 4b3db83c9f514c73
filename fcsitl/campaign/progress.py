"""The campaign's progress lines on stderr: one per phase (flying, search, SITL replays, µ
cross-check), each with its own measured rate and ETA (standard library and numpy only)."""

from __future__ import annotations

import sys
import time

import numpy as np


class Progress:
    """One status line on stderr per phase: done/total, the rate and the ETA.

    The ETA is the work left over the rate *measured in this phase* over its last
    :data:`RATE_WINDOW_S` seconds (a pair that flies slower than the one before changes it within
    the window, instead of dragging a whole-run average; the first point is the phase's start).
    ``phase`` prefixes the line (``search hinf``); ``label`` names the unit (flights, generations,
    replays). ``clock`` is for tests. Thread-safe (the replays report from threads).
    """

    RATE_WINDOW_S = 30.0

    def __init__(
        self, total: int, stream=None, enabled: bool = True, label: str = "flights", phase: str = "", clock=None
    ):
        import threading

        self.total = total
        self.done = 0
        self.clock = clock or time.perf_counter
        self.t0 = self.clock()
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.label = label
        self.phase = phase
        self._last = -float("inf")
        self._points: list[tuple[float, int]] = [(self.t0, 0)]
        self._lock = threading.Lock()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def add(self, n: int, already: bool = False) -> None:
        with self._lock:
            self.done += n
            now = self.clock()
            if already:  # done before this run (a resume): not part of the measured rate
                self._points = [(now, self.done)]
            else:
                self._points.append((now, self.done))
                while len(self._points) > 2 and now - self._points[1][0] > self.RATE_WINDOW_S:
                    self._points.pop(0)
            self.show()

    def rate(self) -> float:
        """Units per second over the window (0 before the first unit)."""
        (t_a, d_a), (t_b, d_b) = self._points[0], self._points[-1]
        return (d_b - d_a) / (t_b - t_a) if t_b > t_a else 0.0

    def show(self) -> None:
        if not self.enabled:
            return
        now = self.clock()
        if now - self._last < (0.5 if self.tty else 10.0) and self.done < self.total:
            return
        self._last = now
        rate = self.rate()
        left = self.total - self.done
        eta = 0.0 if left <= 0 else left / rate if rate > 0 else float("inf")
        eta_s = f"{eta:5.0f} s" if np.isfinite(eta) else "    ? s"
        width = 30
        fill = int(width * self.done / max(self.total, 1))
        bar = "#" * fill + "." * (width - fill)
        head = f"campaign: {self.phase}: " if self.phase else "campaign: "
        # a slow phase (a µ cross-check takes tens of seconds) in seconds per unit, not "0.0 axes/s"
        speed = f"{rate:7.1f} {self.label}/s" if rate >= 0.95 or rate == 0 else f"{1.0 / rate:7.1f} s each"
        line = f"{head}[{bar}] {self.done}/{self.total} {self.label}, {speed}, ETA {eta_s}"
        end = "\r" if self.tty and self.done < self.total else "\n"
        print(line, end=end, file=self.stream, flush=True)


__all__ = ["Progress"]
