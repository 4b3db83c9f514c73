"""The system-identification excitation: an exponential chirp with a start dwell and fades. Pure.

The waveform is ArduPilot's (``libraries/AP_Math/chirp.cpp``, ``Chirp::update``; the same law
is ``ModeSystemId::waveform`` in ``ArduCopter/mode_systemid.cpp``), evaluated here in double
precision (ArduPilot uses single precision ``sinf`` / ``expf``). With ``w_min = 2 pi f_start``,
``w_max = 2 pi f_stop``, ``B = ln(w_max / w_min)``, the dwell ``T_c`` at the start frequency
(ArduPilot: two periods, ``2 / f_start``) and the record length ``T_rec``::

    window(t) = 0                                          t <= 0
              = 1/2 - 1/2 cos(pi t / T_in)                 t <= T_in
              = 1                                          t <= T_rec - T_out
              = 1/2 - 1/2 cos(pi (t - (T_rec - T_out)) / T_out + pi)   t <= T_rec
              = 0                                          afterwards

    out(t)    = 0                                                           t <= 0
              = A window sin(w_min t - w_min T_c)                           t <= T_c
              = A window sin((w_min (T_rec - T_c) / B) (exp(B (t - T_c) / (T_rec - T_c)) - 1))   t <= T_rec
              = 0                                                           afterwards
    w(t)      = w_min up to T_c, w_min exp(B (t - T_c) / (T_rec - T_c)) during the sweep, w_max after

(with ``f_start == f_stop`` the sweep part is the constant sine ``sin(w_min t)``, as in
``chirp.cpp``). The fades overlap the record: ``T_rec`` is the whole excitation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: ArduPilot's dwell at the start frequency, in periods of f_start (``time_const_freq = 2 / f_start``)
DWELL_PERIODS = 2.0


@dataclass(frozen=True)
class Chirp:
    """One chirp's settings (SI units).

    Attributes
    ----------
    magnitude : float
        Amplitude ``A`` in the injection's unit (rad/s at the rate target, normalized at the mixer).
    f_start_hz, f_stop_hz : float
        Start and stop frequency [Hz], both > 0.
    fade_in_s, record_s, fade_out_s : float
        Fade-in time, whole record length and fade-out time [s].
    dwell_s : float
        Time at the start frequency before the sweep [s]; ArduPilot's ``2 / f_start``.
    """

    magnitude: float
    f_start_hz: float
    f_stop_hz: float
    fade_in_s: float
    record_s: float
    fade_out_s: float
    dwell_s: float

    @classmethod
    def ardupilot(
        cls, magnitude: float, f_start_hz: float, f_stop_hz: float, fade_in_s: float, record_s: float, fade_out_s: float
    ) -> Chirp:
        """A chirp with ArduPilot's dwell of two start-frequency periods."""
        return cls(magnitude, f_start_hz, f_stop_hz, fade_in_s, record_s, fade_out_s, DWELL_PERIODS / f_start_hz)

    def problem(self) -> str:
        """Why these settings cannot be flown (``""`` when they can); ArduPilot's parameter checks:
        positive frequencies and record, non-negative fades, a record longer than the dwell."""
        if not (self.f_start_hz > 0 and self.f_stop_hz > 0):
            return "start and stop frequency must be > 0"
        if self.fade_in_s < 0 or self.fade_out_s < 0:
            return "fade times must be >= 0"
        if not self.record_s > 0:
            return "record time must be > 0"
        if self.record_s <= self.dwell_s:
            return f"record time {self.record_s:g} s must exceed the start dwell {self.dwell_s:g} s (2 / f_start)"
        return ""


def window(t: float, c: Chirp) -> float:
    """The raised-cosine fade-in / fade-out envelope at chirp time ``t`` [s], 0..1."""
    if t <= 0.0:
        return 0.0
    if t <= c.fade_in_s:
        return 0.5 - 0.5 * math.cos(math.pi * t / c.fade_in_s)
    if t <= c.record_s - c.fade_out_s:
        return 1.0
    if t <= c.record_s:
        return 0.5 - 0.5 * math.cos(math.pi * (t - (c.record_s - c.fade_out_s)) / c.fade_out_s + math.pi)
    return 0.0


def sample(t: float, c: Chirp) -> tuple[float, float]:
    """The chirp at time ``t`` [s] since its start: ``(output, instantaneous frequency [rad/s])``."""
    w_min = 2.0 * math.pi * c.f_start_hz
    w_max = 2.0 * math.pi * c.f_stop_hz
    if t <= 0.0:
        return 0.0, w_min
    win = window(t, c)
    tc = c.dwell_s
    if t <= tc:
        return win * c.magnitude * math.sin(w_min * t - w_min * tc), w_min
    if t <= c.record_s:
        if w_min == w_max:
            return win * c.magnitude * math.sin(w_min * t), w_min
        b = math.log(w_max / w_min)
        span = c.record_s - tc
        e = math.exp(b * (t - tc) / span)
        return win * c.magnitude * math.sin((w_min * span / b) * (e - 1.0)), w_min * e
    return 0.0, w_max


__all__ = ["DWELL_PERIODS", "Chirp", "sample", "window"]
