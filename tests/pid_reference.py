"""Independent reference implementations of the two autopilot rate loops, for tests/test_pid_laws.py.

Written from the autopilots' sources (not from firmware_model/control/pid.py), keeping their
structure: the classes and methods are named after the C++ ones, each piece in its own object,
and the glue (allocator / motors feedback) as the calling module does it. Plain Python floats.

PX4: ``RateControl::update`` / ``updateIntegral`` (src/lib/rate_control/rate_control.cpp), gains
set by ``MulticopterRateControl::parameters_updated`` (K times P, I, D), the allocator's
saturation flags from the unallocated torque (``MulticopterRateControl::Run``), the angular
acceleration from ``VehicleAngularVelocity::FilterAngularAcceleration`` with an ``AlphaFilter``.

ArduPilot: ``AC_PID::update_all`` / ``update_i`` / ``get_ff``, ``AC_HELI_PID::update_leaky_i``,
``AC_AttitudeControl_Heli::rate_bf_to_motor_roll_pitch`` (leak, update_all with the motors' limit
flag, plus ff, constrain), ``calc_lowpass_alpha_dt``.
"""

from __future__ import annotations

import math


class AlphaFilter:
    """PX4 AlphaFilter<float> (first order)."""

    def __init__(self):
        self.alpha = 0.0
        self.state = 0.0

    def set_cutoff_freq(self, sample_freq, cutoff_freq):
        if sample_freq <= 0 or cutoff_freq <= 0 or cutoff_freq >= sample_freq / 2:
            return False
        sample_interval = 1.0 / sample_freq
        time_constant = 1.0 / (2 * math.pi * cutoff_freq)
        self.alpha = sample_interval / (time_constant + sample_interval)
        return True

    def reset(self, sample):
        self.state = sample

    def update(self, sample):
        self.state = self.state + self.alpha * (sample - self.state)
        return self.state


class AngularAcceleration:
    """The D-term input of VehicleAngularVelocity: backward difference, then the AlphaFilter."""

    def __init__(self, rate_hz, cutoff_hz):
        self.lp = AlphaFilter()
        if not (cutoff_hz > 0 and self.lp.set_cutoff_freq(rate_hz, cutoff_hz)):
            self.lp.alpha = 1.0  # setAlpha(1.f): no filtering
        self.inverse_dt = rate_hz
        self.prev = None

    def __call__(self, rate):
        if self.prev is None:  # ResetFilters: previous = current velocity, filter at 0
            self.prev = rate
            self.lp.reset(0.0)
        acc = (rate - self.prev) * self.inverse_dt
        self.prev = rate
        return self.lp.update(acc)


class RateControl:
    """PX4 RateControl, one axis."""

    def __init__(self, P, I, D, FF, K, int_lim):  # noqa: E741 (PX4's names)
        self.gain_p, self.gain_i, self.gain_d = K * P, K * I, K * D  # parameters_updated
        self.gain_ff = FF
        self.lim_int = int_lim
        self.rate_int = 0.0
        self.sat_pos = False
        self.sat_neg = False

    def set_saturation_status(self, pos, neg):
        self.sat_pos, self.sat_neg = pos, neg

    def update(self, rate, rate_sp, angular_accel, dt):
        rate_error = rate_sp - rate
        torque = self.gain_p * rate_error + self.rate_int - self.gain_d * angular_accel + self.gain_ff * rate_sp
        self.update_integral(rate_error, dt)
        return torque

    def update_integral(self, rate_error, dt):
        if self.sat_pos:
            rate_error = min(rate_error, 0.0)
        if self.sat_neg:
            rate_error = max(rate_error, 0.0)
        i_factor = rate_error / math.radians(400.0)
        i_factor = max(0.0, 1.0 - i_factor * i_factor)
        rate_i = self.rate_int + i_factor * self.gain_i * rate_error * dt
        if math.isfinite(rate_i):
            self.rate_int = min(max(rate_i, -self.lim_int), self.lim_int)


def px4_flight(params, rate_hz, refs, rates, u_min, u_max, applied=None):
    """Outputs (v, u) of PX4's loop for the sequences of setpoints and measured rates.

    The actuator is saturated to [u_min, u_max]; ``applied`` (optional) overrides what was applied
    (e.g. a rate limiter after the controller); the allocator then reports the difference.
    """
    dt = 1.0 / rate_hz
    rc = RateControl(params["P"], params["I"], params["D"], params["FF"], params["K"], params["INT_LIM"])
    acc = AngularAcceleration(rate_hz, params["DGYRO_CUTOFF"])
    vs, us = [], []
    eps = 1.1920928955078125e-07  # FLT_EPSILON
    for k, (r, y) in enumerate(zip(refs, rates, strict=True)):
        a = acc(y)
        v = rc.update(y, r, a, dt)
        u = min(max(v, u_min), u_max) if applied is None else applied[k]
        unallocated = v - u
        rc.set_saturation_status(unallocated > eps, unallocated < -eps)  # for the next cycle
        vs.append(v)
        us.append(u)
    return vs, us


def calc_lowpass_alpha_dt(dt, cutoff_freq):
    if cutoff_freq == 0:
        return 1.0
    rc = 1.0 / (2 * math.pi * cutoff_freq)
    return dt / (dt + rc)


class AC_HELI_PID:
    """ArduPilot AC_PID with the AC_HELI_PID leak."""

    def __init__(self, p, i, d, ff, imax, ilmi, fltt, flte, fltd, dt):
        self.kp, self.ki, self.kd, self.kff, self.kimax, self.leak_min = p, i, d, ff, imax, ilmi
        self.filt_T_hz, self.filt_E_hz, self.filt_D_hz = fltt, flte, fltd
        self.dt = dt
        self.reset_filter = True
        self.target = self.error = self.derivative = self.integrator = 0.0

    def update_all(self, target, measurement, limit):
        if self.reset_filter:
            self.reset_filter = False
            self.target = target
            self.error = self.target - measurement
            self.derivative = 0.0
        else:
            error_last = self.error
            self.target += calc_lowpass_alpha_dt(self.dt, self.filt_T_hz) * (target - self.target)
            self.error += calc_lowpass_alpha_dt(self.dt, self.filt_E_hz) * ((self.target - measurement) - self.error)
            derivative = (self.error - error_last) / self.dt
            self.derivative += calc_lowpass_alpha_dt(self.dt, self.filt_D_hz) * (derivative - self.derivative)
        self.update_i(limit)
        P_out = self.error * self.kp
        D_out = self.derivative * self.kd
        return P_out + self.integrator + D_out

    def update_i(self, limit):
        if self.ki != 0 and self.dt > 0:
            if not limit or (self.integrator > 0 and self.error < 0) or (self.integrator < 0 and self.error > 0):
                self.integrator += (self.error * self.ki) * self.dt
                self.integrator = min(max(self.integrator, -self.kimax), self.kimax)
        else:
            self.integrator = 0.0

    def get_ff(self):
        return self.target * self.kff

    def update_leaky_i(self, leak_rate):
        if self.ki != 0:
            if self.integrator > self.leak_min:
                self.integrator -= (self.integrator - self.leak_min) * leak_rate
            elif self.integrator < -self.leak_min:
                self.integrator -= (self.integrator + self.leak_min) * leak_rate


def ardupilot_flight(params, rate_hz, refs, rates, u_min, u_max, applied=None):
    """Outputs (v, u) of AC_AttitudeControl_Heli's roll/pitch rate loop; the motors' limit flag is
    whether the previous output was cut (the applied value differs from it)."""
    dt = 1.0 / rate_hz
    pid = AC_HELI_PID(
        params["P"], params["I"], params["D"], params["FF"], params["IMAX"], params["ILMI"],
        params["FLTT"], params["FLTE"], params["FLTD"], dt,
    )  # fmt: skip
    leaky = int(params["H_OPTIONS"]) & 1
    limit = False
    vs, us = [], []
    for k, (r, y) in enumerate(zip(refs, rates, strict=True)):
        if leaky:
            pid.update_leaky_i(0.02)  # AC_ATTITUDE_HELI_RATE_INTEGRATOR_LEAK_RATE
        out = pid.update_all(r, y, limit) + pid.get_ff()
        u = min(max(out, u_min), u_max) if applied is None else applied[k]
        limit = u != out
        vs.append(out)
        us.append(u)
    return vs, us
