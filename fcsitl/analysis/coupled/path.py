"""The coupled loop's plant path, continuous: its configuration (servo model, gyro latency, transport
delay, anti-alias filter) from the airframe and the rotor-fuselage model with servos and gyro path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.axes import ARRAY_ORDER

from ...airframe import Airframe
from ...errors import FcsitlError

SERVOS = ("first_order", "second_order", "ideal")
MODES = ("rate", "attitude")


@dataclass(frozen=True)
class PathConfig:
    """Everything between the controller's command and the gyro sample (SI units, array order).

    Attributes
    ----------
    servo : ``"first_order"``, ``"second_order"`` or ``"ideal"``.
    bandwidth_rad_s : first-order servo bandwidth per axis [rad/s].
    wn_rad_s, zeta : second-order servo natural frequency [rad/s] and damping per axis.
    servo_scale : multiplies every servo frequency (1 = the airframe's).
    antialias_hz : first-order anti-alias corner [Hz] (0: none).
    latency_s : gyro latency [s] (the loop reads the sample taken this long before its instant).
    delay_s : transport delay of the command [s].
    S : static gyro matrix (scale factor, cross-axis), measured = S @ [p, q].
    """

    servo: str
    bandwidth_rad_s: tuple[float, float]
    wn_rad_s: tuple[float | None, float | None]
    zeta: tuple[float | None, float | None]
    servo_scale: float = 1.0
    antialias_hz: float = 0.0
    latency_s: float = 0.0
    delay_s: float = 0.0
    S: np.ndarray = field(default_factory=lambda: np.eye(2))

    def __post_init__(self):
        if self.servo not in SERVOS:
            raise FcsitlError(f"servo must be one of {', '.join(SERVOS)}, got {self.servo!r}")
        if self.servo == "second_order" and None in (*self.wn_rad_s, *self.zeta):
            raise FcsitlError("the second-order servo needs 'plant.servo.<axis>.natural_frequency_rad_s' and 'damping'")
        for name in ("servo_scale",):
            if not getattr(self, name) > 0:
                raise FcsitlError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("antialias_hz", "latency_s", "delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise FcsitlError(f"{name} must be >= 0, got {v!r}")


def _in_array_order(f):
    """``(f(axis0), f(axis1))`` in :data:`~firmware_model.axes.ARRAY_ORDER`."""
    first, second = (f(a) for a in ARRAY_ORDER)
    return first, second


def path_config(
    airframe: Airframe,
    *,
    servo: str | None = None,
    latency_samples: float | None = None,
    latency_s: float | None = None,
    delay_s: float = 0.0,
    antialias_hz: float | None = None,
) -> PathConfig:
    """The airframe's plant path (``[axes.*.actuator]``, ``[plant.servo]``, ``[plant.sensor]``).

    ``servo`` is the servo model (default ``first_order``, as a scenario's); ``latency_samples`` (gyro samples) or
    ``latency_s`` override ``plant.sensor.latency_samples``; ``delay_s`` is the scenario's
    transport delay of the command.
    """
    pl = airframe.plant
    sens = pl.sensor
    if latency_s is None:
        n = sens.latency_samples if latency_samples is None else latency_samples
        latency_s = float(n) / sens.sample_rate_hz
    from ...models.rotor import sensor_matrix

    return PathConfig(
        servo=servo or "first_order",
        bandwidth_rad_s=_in_array_order(lambda a: airframe.axis(a).servo_bandwidth),
        wn_rad_s=_in_array_order(lambda a: pl.servo[a].wn),
        zeta=_in_array_order(lambda a: pl.servo[a].zeta),
        antialias_hz=sens.antialias_cutoff_hz if antialias_hz is None else float(antialias_hz),
        latency_s=float(latency_s),
        delay_s=float(delay_s),
        S=sensor_matrix(airframe),
    )


@dataclass(frozen=True)
class ContPath:
    """Continuous plant path ``x' = A x + Bu u + Bw w`` with output maps (array order).

    ``C[name]`` / ``Du[name]`` / ``Dw[name]`` for ``meas`` (filtered rates ahead of the
    sampler), ``att`` (attitude integrals), ``rate`` (true rates), ``defl`` (deflections) and
    ``z`` (perturbation outputs, when built with an LFT).
    """

    A: np.ndarray
    Bu: np.ndarray
    Bw: np.ndarray
    C: dict
    Du: dict
    Dw: dict


def continuous_path(
    rotor: tuple[np.ndarray, np.ndarray, np.ndarray],
    cfg: PathConfig,
    *,
    attitude: bool = False,
    lft: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> ContPath:
    """Rotor (``(A, B, C)``, inputs deflections, outputs rates), servos, attitude integrators,
    anti-alias filters, as one continuous system driven by the command ``u`` (2).

    ``lft = (Bw, Cz, Dzw, Dzu)`` adds perturbation ports to the rotor block (``Dzu`` maps the
    deflections into ``z``). State order: rotor, servo (roll, pitch), attitude (2), filter (2).
    """
    Ar, Br, Cr = (np.asarray(X, float) for X in rotor)
    nr = Ar.shape[0]
    # servo blocks per axis
    sv = []
    for i in range(2):
        if cfg.servo == "ideal":
            sv.append((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), 1.0))
        elif cfg.servo == "first_order":
            w = cfg.bandwidth_rad_s[i] * cfg.servo_scale
            sv.append((np.array([[-w]]), np.array([[w]]), np.array([[1.0]]), 0.0))
        else:
            wn = float(cfg.wn_rad_s[i] or 0.0) * cfg.servo_scale
            z = float(cfg.zeta[i] or 0.0)
            sv.append(
                (
                    np.array([[0.0, 1.0], [-wn * wn, -2 * z * wn]]),
                    np.array([[0.0], [wn * wn]]),
                    np.array([[1.0, 0.0]]),
                    0.0,
                )
            )
    ns = sum(s[0].shape[0] for s in sv)
    na = 2 if attitude else 0
    wc = 2 * math.pi * cfg.antialias_hz
    nf = 2 if wc > 0 else 0
    n = nr + ns + na + nf
    A = np.zeros((n, n))
    Bu = np.zeros((n, 2))
    # deflection d = Cd x + Dd u
    Cd = np.zeros((2, n))
    Dd = np.zeros((2, 2))
    o = nr
    for i, (As, Bs, Cs, Ds) in enumerate(sv):
        k = As.shape[0]
        A[o : o + k, o : o + k] = As
        Bu[o : o + k, i] = Bs[:, 0]
        Cd[i, o : o + k] = Cs[0]
        Dd[i, i] = Ds
        o += k
    r = slice(0, nr)
    A[r, r] = Ar
    A[r] += Br @ Cd
    Bu[r] += Br @ Dd
    Crate = np.zeros((2, n))
    Crate[:, r] = Cr
    if na:
        A[nr + ns : nr + ns + 2] = Crate
    Catt = np.zeros((2, n))
    if na:
        Catt[:, nr + ns : nr + ns + 2] = np.eye(2)
    if nf:
        f0 = nr + ns + na
        A[f0 : f0 + 2] += wc * Crate
        A[f0 : f0 + 2, f0 : f0 + 2] -= wc * np.eye(2)
        Cmeas = np.zeros((2, n))
        Cmeas[:, f0 : f0 + 2] = np.eye(2)
    else:
        Cmeas = Crate.copy()
    nw = 0
    Bw = np.zeros((n, 0))
    C = {"meas": Cmeas, "att": Catt, "rate": Crate, "defl": Cd}
    Du = {"meas": np.zeros((2, 2)), "att": np.zeros((2, 2)), "rate": np.zeros((2, 2)), "defl": Dd}
    Dw = {}
    if lft is not None:
        Bwr, Cz, Dzw, Dzu = (np.asarray(X, float) for X in lft)
        nw = Bwr.shape[1]
        Bw = np.zeros((n, nw))
        Bw[r] = Bwr
        Czf = np.zeros((Cz.shape[0], n))
        Czf[:, r] = Cz
        Czf += Dzu @ Cd
        C["z"] = Czf
        Du["z"] = Dzu @ Dd
        Dw["z"] = Dzw
    for name in ("meas", "att", "rate", "defl"):
        Dw[name] = np.zeros((2, nw))
    return ContPath(A, Bu, Bw, C, Du, Dw)
