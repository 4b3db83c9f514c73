"""The coupled plant path discretized exactly at the loop rate: zero-order hold of the command, the
transport delay as stored commands with the period split, the gyro latency as a sample taken early
plus delay stages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...plant.model import zoh_discretize  # the plant simulator's ZOH (numpy expm): one discretization
from .path import ContPath, PathConfig


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of ``x' = A x + B v`` over ``h`` seconds: ``(Phi, Gamma)``."""
    n, m = A.shape[0], B.shape[1]
    if h == 0:
        return np.eye(n), np.zeros((n, m))
    return zoh_discretize(A, B, h)


def _split(delay: float, T: float) -> tuple[int, float]:
    """``delay = m T + f`` with ``0 <= f < T`` (rounded to 1 ns, as the plant simulator does)."""
    m = int(math.floor(delay / T + 1e-9))
    f = round(delay - m * T, 9)
    if f < 1e-9 or abs(f - T) < 1e-9:
        return int(round(delay / T)), 0.0
    return m, f


@dataclass(frozen=True)
class DPlant:
    """The exactly discretized plant path: ``xi+ = A xi + B u + Bw w``; output ``name`` is
    ``C[name] xi + D[name] u + Dw[name] w`` (``meas`` is the gyro reading the loop gets)."""

    A: np.ndarray
    B: np.ndarray
    Bw: np.ndarray
    C: dict
    D: dict
    Dw: dict
    dt: float
    nx: int  #: continuous states (first block of xi)


def discrete_plant(cont: ContPath, dt: float, cfg: PathConfig) -> DPlant:
    """Exact discretization at the loop period ``dt`` with transport delay and gyro latency."""
    A, Bu, Bw = cont.A, cont.Bu, cont.Bw
    n, nw = A.shape[0], Bw.shape[1]
    Bfull = np.hstack([Bu, Bw])
    Phi, G = _zoh(A, Bfull, dt)
    Gw = G[:, 2:]
    m, f = _split(cfg.delay_s, dt)
    nd = m + (1 if f > 0 else 0)  # stored commands u_{k-1} .. u_{k-nd}

    def inputs_at(theta):
        """(Phi(theta), G_old, G_new, G_w): state at t_k + theta from x_k, u_old, u_new, w_k."""
        Pt, Gt = _zoh(A, Bfull, theta)
        if f > 0 and theta > f:
            Pf, Gf = _zoh(A, Bu, f)
            Pr, Gr = _zoh(A, Bu, theta - f)
            return Pt, Pr @ Gf, Gr, Gt[:, 2:]
        if f > 0:
            return Pt, Gt[:, :2], np.zeros((n, 2)), Gt[:, 2:]
        return Pt, np.zeros((n, 2)), Gt[:, :2], Gt[:, 2:]

    _, G_old, G_new, _ = inputs_at(dt)
    my, fy = _split(cfg.latency_s, dt)
    ns = 2 if fy > 0 else 0
    nxi = n + 2 * nd + ns + 2 * my
    Ad = np.zeros((nxi, nxi))
    Bd = np.zeros((nxi, 2))
    Bwd = np.zeros((nxi, nw))
    Ad[:n, :n] = Phi
    Bwd[:n] = Gw

    def place_u(row: slice, Mold, Mnew):
        """Add Mold u_old + Mnew u_new to the rows ``row``."""
        if m == 0:
            Bd[row] += Mnew
        else:
            c = n + 2 * (m - 1)
            Ad[row, c : c + 2] += Mnew
        if f > 0:
            c = n + 2 * m
            Ad[row, c : c + 2] += Mold

    place_u(slice(0, n), G_old, G_new)
    # command history shift register
    if nd:
        Bd[n : n + 2] = np.eye(2)
        for j in range(1, nd):
            Ad[n + 2 * j : n + 2 * j + 2, n + 2 * (j - 1) : n + 2 * j] = np.eye(2)
    Cm = cont.C["meas"]
    s0 = n + 2 * nd
    if ns:
        Pt, Go, Gn, Gwt = inputs_at(dt - fy)
        Ad[s0 : s0 + 2, :n] = Cm @ Pt
        Bwd[s0 : s0 + 2] = Cm @ Gwt
        place_u(slice(s0, s0 + 2), Cm @ Go, Cm @ Gn)
    p0 = s0 + ns
    src = np.zeros((2, nxi))  # the value entering the pipeline / read directly
    if ns:
        src[:, s0 : s0 + 2] = np.eye(2)
    else:
        src[:, :n] = Cm
    for j in range(my):
        row = slice(p0 + 2 * j, p0 + 2 * j + 2)
        if j == 0:
            Ad[row] = src
        else:
            Ad[row, p0 + 2 * (j - 1) : p0 + 2 * j] = np.eye(2)
    if my:
        Cmeas = np.zeros((2, nxi))
        Cmeas[:, p0 + 2 * (my - 1) : p0 + 2 * my] = np.eye(2)
    else:
        Cmeas = src
    Cmeas = cfg.S @ Cmeas
    C, D, Dw = {"meas": Cmeas}, {"meas": np.zeros((2, 2))}, {"meas": np.zeros((2, nw))}
    # outputs read at t_k from the continuous state (deflection and z see the command applied now)
    for k in ("att", "rate", "defl", "z"):
        if k not in cont.C:
            continue
        Ck = np.zeros((cont.C[k].shape[0], nxi))
        Ck[:, :n] = cont.C[k]
        Dk = np.zeros((cont.C[k].shape[0], 2))
        Du = cont.Du[k]
        if np.any(Du):
            if m == 0 and f == 0:
                Dk += Du
            else:
                # the command applied at t_k+ is u_{k-m} (f = 0) or u_{k-m-1} (f > 0)
                j = (m - 1) if f == 0 else m
                if j < 0:
                    Dk += Du
                else:
                    Ck[:, n + 2 * j : n + 2 * j + 2] += Du
        C[k], D[k], Dw[k] = Ck, Dk, cont.Dw[k]
    return DPlant(Ad, Bd, Bwd, C, D, Dw, float(dt), n)
