"""The linearized discrete closed loop of N flights and its spectral radius (pure).

A flight's stability verdict must not depend on how long the scenario is: a loop that diverges
at 0.35 1/s stays under a 2 rad/s bound for 8 s. :func:`loop_matrices` builds, for every flight
of a batch, the exact one-period map ``z_{k+1} = M z_k`` of the loop the batch simulator and the
SITL fly, linearized about rest (every limit inactive):

* the plant's rate dynamics with the flight's parameters (the :class:`~fcsitl.plant.batch.RateBlock`
  matrices the batch plant integrates), the servo (first-order lag, second-order, or ideal), the
  attitude integrals when a controller or the outer loop reads the attitude;
* the transport delay ``m dt + f``: the command of the first ``f`` seconds of a period is
  ``u_{k-m-1}``, then ``u_{k-m}`` (:func:`fcsitl.plant.model.delay_split`), as the plant applies it;
* the gyro path: its static matrix (scale factor, cross-axis), the anti-alias low-pass and the
  latency (a queue of samples; a fractional latency samples inside the period);
* the discretized controller of each axis (the coefficient file's ``A, B, C, D``) with its input
  signals (:data:`firmware_model.control.chain.SIGNALS`) and, in attitude mode, the firmware's
  proportional outer loop.

Each segment of a period is an exact zero-order-hold step of the continuous part
(:func:`fcsitl.plant.model.zoh_discretize`, stacked over flights), so ``M`` is the sampled loop
itself, not an approximation of it. Linearized means: saturation, the slew limit, the
controller's anti-windup, PWM quantization and servo backlash are inactive (the loop of small
signals), noise, bias, setpoints and disturbances are inputs (they do not change stability).

:func:`spectral_radius` is ``max |eig(M)|`` per flight (``numpy.linalg.eigvals`` on the stacked
matrices); below 1 the linearized loop is asymptotically stable. :func:`linear_growth_rate` is
``ln(rho) / dt``: the growth rate [1/s] of its slowest mode, the number a flight's measured
``growth_rate_1_s`` (:mod:`fcsitl.requirements`) is compared with.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from firmware_model.axes import ARRAY_ORDER
from firmware_model.control.chain import SIGNALS

from .plant.model import delay_split, zoh_discretize
from .requirements import RHO_TOL

#: attitude-reading inputs of a controller (then the loop carries the attitude integrals)
_ATTITUDE_INPUTS = ("attitude_error", "attitude_cmd", "attitude")


@dataclass(frozen=True)
class LoopSpec:
    """What of the firmware closes the loop (the same for every flight of a batch).

    ``controllers``: axis name -> :class:`firmware_model.coeffs.Coefficients` (an axis without
    one is flown open-loop: its command is constant); ``attitude_mode``: the outer attitude loop
    runs (rate command ``gain (0 - attitude)``); ``gains``: its gain per axis [1/s], array order.
    """

    controllers: Mapping
    attitude_mode: bool = False
    gains: Sequence[float] = (0.0, 0.0)


def _sensor_data(plant, N: int):
    """Per flight: gyro matrix (N, 2, 2), anti-alias corner [rad/s] (N,), latency [s] (N,), and
    the second-order servo's (wn, zeta) (N, 2) each or None."""
    S = np.broadcast_to(np.eye(2), (N, 2, 2)) if plant.sensor is None else np.asarray(plant.sensor, float)
    wa = np.zeros(N)
    lat = np.zeros(N)
    second = None
    if plant.scalar is not None:
        wa = np.array([p.antialias_rad_s for p in plant.scalar], float)
        lat = np.array([p.latency_s for p in plant.scalar], float)
        if plant.scalar[0].servo == "second_order":
            second = (
                np.array([p.wn_rad_s for p in plant.scalar], float),
                np.array([p.zeta for p in plant.scalar], float),
            )
    return S, wa, lat, second


def loop_groups(plant) -> list[tuple[int, ...]]:
    """Sets of axes (array indices) whose loops are independent: one per rate block, unless the
    gyro matrix couples the axes (then one loop of both)."""
    groups = [tuple(b.axes) for b in plant.blocks]
    S = plant.sensor
    if S is not None and len(groups) > 1 and np.any(np.asarray(S)[:, [0, 1], [1, 0]] != 0.0):
        return [tuple(range(len(ARRAY_ORDER)))]
    return groups


def _continuous(plant, axes: tuple[int, ...], need_att: bool, wa: np.ndarray, second):
    """Continuous matrices of the plant of ``axes`` for all flights.

    Returns ``Ac (N, ns, ns)``, ``Bc (N, ns, k)``, ``Cr (N, k, ns)`` (body rates), ``Cg (N, k, ns)``
    (the gyro's sensing element before the gyro matrix: filtered or raw rates) and ``Ca (k, ns)``
    (attitude integrals; zero rows without them).
    """
    N = plant.n_flights
    blocks = [b for b in plant.blocks if set(b.axes) <= set(axes)]
    k = len(axes)
    col = {a: j for j, a in enumerate(axes)}
    nx = sum(b.n for b in blocks)
    ideal = plant.ideal_servo
    nserv = 0 if ideal else (2 if second is not None else 1)
    filt = bool(np.any(wa > 0))
    ns = nx + nserv * k + (k if filt else 0) + (k if need_att else 0)
    Ac = np.zeros((N, ns, ns))
    Bc = np.zeros((N, ns, k))
    Cr = np.zeros((N, k, ns))
    o = 0
    i_serv = nx
    for b in blocks:
        n = b.n
        Ac[:, o : o + n, o : o + n] = b.A
        for jb, a in enumerate(b.axes):
            j = col[a]
            Cr[:, j, o : o + n] = b.C[:, jb, :]
            if ideal:
                Bc[:, o : o + n, j] = b.B[:, :, jb]
            else:
                Ac[:, o : o + n, i_serv + nserv * j] = b.B[:, :, jb]
        o += n
    for j, a in enumerate(axes):
        r = i_serv + nserv * j
        if ideal:
            continue
        if second is None:
            w = np.asarray(plant.servo_bandwidth_rad_s, float)[:, a]
            Ac[:, r, r] = -w
            Bc[:, r, j] = w
        else:
            wn, z = second[0][:, a], second[1][:, a]
            Ac[:, r, r + 1] = 1.0
            Ac[:, r + 1, r] = -wn * wn
            Ac[:, r + 1, r + 1] = -2.0 * z * wn
            Bc[:, r + 1, j] = wn * wn
    o = nx + nserv * k
    Cg = Cr.copy()
    if filt:
        for j in range(k):
            Ac[:, o + j, :] += wa[:, None] * Cr[:, j, :]
            Ac[:, o + j, o + j] -= wa
        Cg = np.zeros((N, k, ns))
        Cg[:, np.arange(k), o + np.arange(k)] = 1.0
        o += k
    Ca = np.zeros((k, ns))
    if need_att:
        for j in range(k):
            Ac[:, o + j, :] += Cr[:, j, :]
            Ca[j, o + j] = 1.0
    return Ac, Bc, Cr, Cg, Ca


def _needs_attitude(spec: LoopSpec) -> bool:
    return spec.attitude_mode or any(
        any(n in _ATTITUDE_INPUTS for n in c.input_names) for c in spec.controllers.values() if c is not None
    )


def loop_matrices(plant, spec: LoopSpec, dt: float, axes: tuple[int, ...] | None = None) -> np.ndarray:
    """The one-period maps ``M`` (N, nz, nz) of the linearized loops of ``axes`` (array indices;
    default both) of the flights of ``plant`` (:class:`~fcsitl.plant.batch.BatchPlantParams`).

    Every flight of a batch has the same delay split only by accident, so flights are grouped by
    their delay and latency splits; the state layout (hence ``nz``) is that of the longest
    delay, shorter ones padded with unused (zero) states, which add eigenvalues at 0.

    Raises
    ------
    ValueError
        ``axes`` split a rate block or a gyro matrix that couples them.
    """
    N = plant.n_flights
    axes = tuple(range(len(ARRAY_ORDER))) if axes is None else tuple(axes)
    if any(set(g) & set(axes) and not set(g) <= set(axes) for g in loop_groups(plant)):
        raise ValueError(f"axes {axes} split a coupled loop (groups {loop_groups(plant)})")
    S, wa, lat, second = _sensor_data(plant, N)
    need_att = _needs_attitude(spec)
    Ac, Bc, Cr, Cg, Ca = _continuous(plant, axes, need_att, wa, second)
    k = len(axes)
    ns = Ac.shape[-1]
    splits = [delay_split(float(d), dt) for d in plant.delay_s]
    lsplits = [delay_split(float(x), dt) for x in lat]
    L = max(m + (1 if f > 0 else 0) for m, f in splits)  # past commands held
    Ny = max(my + (1 if fy > 0 else 0) for my, fy in lsplits)  # gyro samples queued
    ctrl = [spec.controllers.get(ARRAY_ORDER[a]) for a in axes]
    nc = [0 if c is None else c.order for c in ctrl]
    # z = [s (ns), U (L k): u_{k-1} .. u_{k-L}, Y (Ny k): queued gyro samples, xc (sum nc)]
    iU, iY, iC = ns, ns + L * k, ns + L * k + Ny * k
    nz = iC + sum(nc)
    M = np.zeros((N, nz, nz))
    Ssel = S[:, list(axes)][:, :, list(axes)]  # (N, k, k)
    G_now = Ssel @ Cg  # gyro sample of the state now, (N, k, ns)
    groups: dict[tuple, list[int]] = {}
    for i in range(N):
        groups.setdefault((splits[i], lsplits[i]), []).append(i)
    for ((m, f), (my, fy)), idx in groups.items():
        ix = np.asarray(idx)
        n_i = ix.size
        # the gyro reading of cycle k, as a map of z (n_i, k, nz)
        g = np.zeros((n_i, k, nz))
        if my == 0 and fy == 0:
            g[:, :, :ns] = G_now[ix]
        else:
            q = my if fy == 0 else my + 1  # the oldest queued sample is read
            g[:, :, iY + (q - 1) * k : iY + q * k] = np.eye(k)
        att = np.zeros((n_i, k, nz))
        att[:, :, :ns] = Ca
        # each axis's controller: its inputs from the signals, its output u_k, its next state
        u = np.zeros((n_i, k, nz))
        xc_next = []
        o = iC
        for j, c in enumerate(ctrl):
            if c is None:
                continue
            gain = float(spec.gains[axes[j]]) if spec.attitude_mode else 0.0
            rc = -gain * att[:, j, :]  # outer loop: gain (0 - attitude); rate mode: the setpoint (0)
            sig = {
                "rate_error": rc - g[:, j, :],
                "rate_cmd": rc,
                "rate": g[:, j, :],
                "attitude_error": -att[:, j, :],
                "attitude_cmd": np.zeros((n_i, nz)),
                "attitude": att[:, j, :],
            }
            assert set(sig) == set(SIGNALS)
            e = np.stack([sig[name] for name in c.input_names], axis=1)  # (n_i, m, nz)
            Ak, Bk, Ck, Dk = (np.asarray(X, float) for X in (c.A, c.B, c.C, c.D))
            n = c.order
            u[:, j, :] = np.einsum("m,imz->iz", Dk.reshape(-1), e)
            if n:
                u[:, j, o : o + n] += Ck.reshape(1, n)
                nxt = np.einsum("nm,imz->inz", Bk.reshape(n, -1), e)
                nxt[:, :, o : o + n] += Ak
                xc_next.append((o, nxt))
            o += n
        new = u if m == 0 else _select(n_i, k, nz, iU + (m - 1) * k)  # u_{k-m}
        old = None if f == 0 else (_select(n_i, k, nz, iU + m * k))  # u_{k-m-1}
        bounds = sorted({x for x in (f, dt - fy if fy > 0 else 0.0) if 0.0 < x < dt} | {0.0, dt})
        sm = np.zeros((n_i, ns, nz))
        sm[:, :, :ns] = np.eye(ns)
        sample = None
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            Phi, Gam = zoh_discretize(Ac[ix], Bc[ix], b - a)
            cmd = old if (old is not None and b <= f + 1e-15) else new
            sm = Phi @ sm + Gam @ cmd
            if fy > 0 and abs(b - (dt - fy)) < 1e-15:
                sample = G_now[ix] @ sm
        Mi = np.zeros((n_i, nz, nz))
        Mi[:, :ns] = sm
        if L:  # the command queue shifts: u_k in front
            Mi[:, iU : iU + k] = u
            for j in range(1, L):
                Mi[:, iU + j * k : iU + (j + 1) * k] = _select(n_i, k, nz, iU + (j - 1) * k)
        if Ny:  # the gyro queue shifts: this period's sample in front
            Mi[:, iY : iY + k] = sample if sample is not None else G_now[ix] @ np.eye(ns, nz)[None]
            for j in range(1, Ny):
                Mi[:, iY + j * k : iY + (j + 1) * k] = _select(n_i, k, nz, iY + (j - 1) * k)
        for o0, nxt in xc_next:
            Mi[:, o0 : o0 + nxt.shape[1]] = nxt
        M[ix] = Mi
    return M


def _select(n: int, k: int, nz: int, at: int) -> np.ndarray:
    """Maps (n, k, nz) reading the ``k`` entries of ``z`` from index ``at``."""
    out = np.zeros((n, k, nz))
    out[:, :, at : at + k] = np.eye(k)
    return out


def spectral_radius(M: np.ndarray) -> np.ndarray:
    """``max |eig(M)|`` of stacked square matrices ``(N, n, n)``, shape (N,); non-finite
    matrices (a diverged parameter set) give ``inf``."""
    M = np.asarray(M, float)
    N = M.shape[0]
    if M.shape[-1] == 0:
        return np.zeros(N)
    ok = np.all(np.isfinite(M), axis=(1, 2))
    rho = np.full(N, np.inf)
    if ok.any():
        rho[ok] = np.max(np.abs(np.linalg.eigvals(M[ok])), axis=-1)
    return rho


def linear_growth_rate(rho: np.ndarray, dt: float) -> np.ndarray:
    """Growth rate of the slowest mode ``ln(rho) / dt`` [1/s] (negative: it decays)."""
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(rho, float)) / float(dt)


def axis_radii(plant, spec: LoopSpec, dt: float) -> np.ndarray:
    """Spectral radius of each axis's loop per flight, shape (2, N) in array order (axes of one
    coupled loop share its radius)."""
    out = np.zeros((len(ARRAY_ORDER), plant.n_flights))
    for grp in loop_groups(plant):
        rho = spectral_radius(loop_matrices(plant, spec, dt, grp))
        for a in grp:
            out[a] = rho
    return out


def flight_plant(airframe, scenario, rate_hz: float):
    """The :class:`~fcsitl.plant.batch.BatchPlantParams` of one flight (N = 1) of ``scenario`` on
    ``airframe``: the plant the batch simulator and the SITL fly (the per-axis LFT plant, or the
    coupled plant when the scenario or the airframe's servo and gyro extras need it)."""
    from .plant.batch import coupled_plant_params, lft_plant_params
    from .plant.model import coupled_params, uses_legacy

    if not uses_legacy(airframe, scenario):
        return coupled_plant_params([coupled_params(airframe, scenario, rate_hz)], [scenario.delay_s])
    deltas, percent = {}, {}
    for a in ARRAY_ORDER:
        p = scenario.perturbation[a]
        if p.delta is None and (p.wn_pct or p.zeta_pct):
            percent[a] = (p.wn_pct, p.zeta_pct)
        else:
            deltas[a] = np.array([p.delta if p.delta is not None else (0.0, 0.0, 0.0)], float)
    axes = {a: airframe.axis(a) for a in ARRAY_ORDER}
    return lft_plant_params(axes, deltas, servo=scenario.servo, delay_s=[scenario.delay_s], percent=percent)


def flight_loop(airframe, scenario, controllers: Mapping) -> dict[str, dict[str, float]]:
    """Spectral radius and linear growth rate [1/s] of each axis's loop of one flight (the SITL
    verdict's and the as-flown analysis's): axis -> {``spectral_radius``, ``linear_growth_rate_1_s``}.

    ``controllers``: axis -> :class:`firmware_model.coeffs.Coefficients`; the outer loop's gains
    are the files' (:func:`firmware_model.coeffs.outer_loop_value`), as the firmware starts them.
    """
    from firmware_model import coeffs as coeffs_mod

    rate = float(airframe.loop_rate_hz)
    gains = tuple(coeffs_mod.outer_loop_value(controllers.get(a), "attitude_gain_1_s") for a in ARRAY_ORDER)
    spec = LoopSpec(dict(controllers), scenario.mode == "attitude", gains)
    rho = axis_radii(flight_plant(airframe, scenario, rate), spec, 1.0 / rate)
    return {
        a: {
            "spectral_radius": float(rho[i, 0]),
            "linear_growth_rate_1_s": float(linear_growth_rate(rho[i], 1.0 / rate)[0]),
        }
        for i, a in enumerate(ARRAY_ORDER)
    }


__all__ = [
    "RHO_TOL",
    "LoopSpec",
    "axis_radii",
    "flight_loop",
    "flight_plant",
    "linear_growth_rate",
    "loop_groups",
    "loop_matrices",
    "spectral_radius",
]
