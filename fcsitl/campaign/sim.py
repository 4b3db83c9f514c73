"""The batch flight: N lockstep SITL flights at once, every MAVLink crossing mirrored (pure).

Per cycle ``k``, what the two processes of ``fcsitl sitl`` do, for all flights at once:

1. plant: the cycle's output disturbance; ``HIL_SENSOR`` gyro = float32(rate + bias + noise),
   ``HIL_STATE_QUATERNION`` = float32(quaternion); the scenario setpoint rides in the same
   datagram as ``SET_ATTITUDE_TARGET`` (float32 fields);
2. firmware (:mod:`firmware_model.runtime`): a gyro sample is accepted when finite and within
   the gyro range, an attitude when the quaternion is a unit quaternion and the angles are
   plausible (otherwise the last accepted value stays); the setpoint is decoded and limited
   by the firmware's own functions (:func:`firmware_setpoints`); the control chain
   (:class:`firmware_model.control.batch.BatchControlChain`) runs - except at ``k = 0``, answered
   before arming (outputs ``SAFE_OUTPUT``) - and a flight whose gyro sample was rejected holds
   its output; ``HIL_ACTUATOR_CONTROLS`` carries float32(u);
3. plant: non-finite commands become ``SAFE_OUTPUT``; the plant steps one period
   (:class:`fcsitl.plant.batch.BatchPlant`).

The metrics (:class:`fcsitl.requirements.MetricAccumulator`) are fed in time blocks; chosen
flights are recorded in full with the columns of ``plant.csv``
(:data:`fcsitl.plant.core.COLUMNS`), so a recorded batch flight and a SITL flight compare
column by column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model import coeffs as coeffs_mod
from firmware_model.axes import ARRAY_ORDER, AXES
from firmware_model.control import setpoint as spm
from firmware_model.control.batch import BatchAxisController, BatchControlChain
from firmware_model.control.chain import MODE_ATTITUDE, MODE_RATE
from firmware_model.link import contract
from firmware_model.link.mavio import Decoder
from firmware_model.params import ParamTable, default_specs, gain_param, rate_limit_param

from ..plant import mavfast as mf
from ..plant.batch import batch_plant
from ..plant.core import COLUMNS, G, setpoint_frame, time_usec
from ..requirements import MetricAccumulator, scenario_windows
from ..stability import LoopSpec, axis_radii, linear_growth_rate
from ..sysid_sweep import injection_table
from .flights import BatchInputs

F32 = np.float32


def firmware_params(controllers: dict, mode: int) -> ParamTable:
    """The firmware's parameter table at start (outer-loop defaults from the coefficient files)."""
    gains = {a: coeffs_mod.outer_loop_value(controllers.get(a), "attitude_gain_1_s") for a in AXES}
    lims = {a: coeffs_mod.outer_loop_value(controllers.get(a), "rate_limit_rad_s") for a in AXES}
    return ParamTable(
        default_specs(gains=gains, rate_limits=lims, n_ctrl={a: int(a in controllers) for a in AXES}, mode=mode)
    )


def firmware_setpoints(sp: np.ndarray, attitude_mode: bool, params: ParamTable, rate_hz: float):
    """The setpoint the firmware flies at each cycle: ``(mode, att (n, 2), rate (n, 2))``.

    Each distinct scenario setpoint is framed as the plant frames it
    (:func:`fcsitl.plant.core.setpoint_frame`), decoded by the firmware's decoder and
    :func:`firmware_model.control.setpoint.decode_attitude_target`, and limited by
    :func:`~firmware_model.control.setpoint.limit` with the firmware's parameters.
    """
    framer = mf.Framer(contract.SIM_SYSID, contract.SIM_COMPID)
    dec = Decoder()
    cache: dict[tuple, tuple] = {}
    n = sp.shape[0]
    att = np.zeros((n, 2))
    rate = np.zeros((n, 2))
    mode = MODE_ATTITUDE if attitude_mode else MODE_RATE
    for k in range(n):
        key = (float(sp[k, 0]), float(sp[k, 1]))
        if key not in cache:
            frame = setpoint_frame(framer, attitude_mode, time_usec(k, rate_hz), key)
            (m,) = dec.decode(frame)
            out = spm.Setpoint()
            if not spm.decode_attitude_target(
                m.type_mask, m.q, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust, out
            ):
                raise ValueError(f"the firmware refuses the setpoint {key}")
            spm.limit(out, params.get("SP_ATT_MAX"), params.get("SP_RATE_MAX"))
            cache[key] = (out.mode, tuple(out.att), tuple(out.rate))
        mode, att[k], rate[k] = cache[key]
    return mode, att, rate


def _f32(x: np.ndarray) -> np.ndarray:
    return x.astype(F32).astype(np.float64)


def _euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(roll, pitch) of quaternions ``q`` (4, N) exactly as :func:`firmware_model.link.contract.euler_from_quaternion`
    computes them: the same float64 operations, then libm's ``atan2`` / ``asin`` per element
    (numpy's own may differ from libm in the last bit, and the firmware uses ``math``)."""
    w, x, y, z = q
    a = 2 * (w * x + y * z)
    b = 1 - 2 * (x * x + y * y)
    s = np.clip(2 * (w * y - z * x), -1.0, 1.0)
    n = a.shape[0]
    roll = np.fromiter(map(math.atan2, a.tolist(), b.tolist()), float, n)
    pitch = np.fromiter(map(math.asin, s.tolist()), float, n)
    return roll, pitch


def _plant_attitude(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(roll, pitch) of ``q`` (4, ...) as the plant records them (:meth:`fcsitl.plant.core.FlightCore.packets`:
    from the specific force at rest)."""
    w, x, y, z = q
    ax = 2.0 * G * (w * y - z * x)
    ay = -2.0 * G * (w * x + y * z)
    az = -G * (1.0 - 2.0 * (x * x + y * y))
    return np.arctan2(-ay, -az), np.arcsin(np.clip(ax / G, -1.0, 1.0))


@dataclass
class BatchResult:
    """Outcome of :func:`fly`: metrics per axis (metric -> (N,)) and the recorded flights."""

    metrics: dict[str, dict[str, np.ndarray]]
    records: dict[int, np.ndarray] = field(default_factory=dict)  #: flight index -> (n, len(COLUMNS))
    rejected_sensors: np.ndarray | None = None  #: per flight, samples the firmware would reject
    columns: tuple = COLUMNS


def fly(
    controllers: dict,
    inputs: BatchInputs,
    rate_hz: float,
    *,
    record=(),
    block: int = 200,
    anti_windup: bool = True,
    linear: bool = True,
) -> BatchResult:
    """Fly N flights (see the module docstring).

    Parameters
    ----------
    controllers : dict
        axis -> :class:`firmware_model.coeffs.Coefficients` (an axis without a file outputs
        ``SAFE_OUTPUT``, as the firmware does).
    inputs : :class:`~.flights.BatchInputs`.
    rate_hz : loop rate [Hz].
    record : indices of flights to record in full.
    block : cycles per metric block (memory ``O(block N)``).
    linear : also the spectral radius of each flight's linearized loop (:mod:`fcsitl.stability`:
        the metrics ``spectral_radius`` and ``linear_growth_rate_1_s``; NaN without it).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # small matrix products: BLAS threads only cost (docs/campaign.md)
        return _fly(controllers, inputs, rate_hz, record=record, block=block, anti_windup=anti_windup, linear=linear)


def _fly(
    controllers: dict, inputs: BatchInputs, rate_hz: float, *, record, block: int, anti_windup: bool, linear: bool
):
    scn = inputs.scenario
    N = inputs.n_flights
    n = inputs.sp.shape[0]
    dt = 1.0 / rate_hz
    attitude_mode = scn.mode == "attitude"
    params = firmware_params(controllers, MODE_ATTITUDE if attitude_mode else MODE_RATE)
    mode, sp_att, sp_rate = firmware_setpoints(inputs.sp, attitude_mode, params, rate_hz)
    chain = BatchControlChain(
        {a: BatchAxisController(c, N, anti_windup=anti_windup) for a, c in controllers.items()},
        dt,
        N,
        contract.SAFE_OUTPUT,
    )
    for i, a in enumerate(ARRAY_ORDER):
        chain.gain[i] = params.get(gain_param(a))
        chain.rate_limit[i] = params.get(rate_limit_param(a))
    plant = batch_plant(inputs.plant, dt, substeps=scn.substeps)  # scalar flights for what it cannot vectorize
    wins = scenario_windows(scn)
    lim = inputs.plant
    acc = {
        a: MetricAccumulator(
            wins[a],
            scn.duration_s,
            dt,
            lim.u_min[:, i],
            lim.u_max[:, i],
            N,
            None if lim.ideal_servo else lim.slew_per_s[:, i],
        )
        for i, a in enumerate(ARRAY_ORDER)
    }
    rec = [int(i) for i in record]
    rows = {i: np.zeros((n, len(COLUMNS))) for i in rec}
    rate_meas = np.zeros((2, N))
    att_meas = np.zeros((2, N))
    have_rate = np.zeros(N, bool)
    rejected = np.zeros(N, dtype=np.int64)
    safe = contract.SAFE_OUTPUT
    lim_rate = contract.MAX_RATE_RAD_S
    lim_att = contract.MAX_ATTITUDE_RAD
    shared_dist = inputs.dist.ndim == 2
    B = max(1, int(block))
    bsp = np.zeros((B, 2))
    bt = np.zeros(B)
    j = 0
    t_s = inputs.t_s
    bias = inputs.bias
    qbuf = np.zeros((B, 4, N))
    rbuf = np.zeros((B, 2, N))
    ubuf = np.zeros((B, 2, N))
    dbuf = np.zeros((B, 2, N))
    tol = contract.QUAT_NORM_TOL
    needs_att = attitude_mode or chain.needs_attitude
    # the scenario's sysid sweeps: the firmware's SysID injection per cycle (fcsitl.sysid_sweep)
    inject = injection_table(scn, rate_hz, t_s) if scn.sweeps else None

    def flush(j: int) -> None:
        att_true = np.stack(_plant_attitude(np.moveaxis(qbuf[:j], 1, 0)), axis=1)  # (j, 2, N)
        y = att_true if attitude_mode else rbuf[:j]
        for i, a in enumerate(ARRAY_ORDER):
            acc[a].update(bt[:j], bsp[:j, i], y[:, i], ubuf[:j, i], rbuf[:j, i], att_true[:, i], dbuf[:j, i])

    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            d = inputs.dist[k]
            plant.set_disturbance(d[:, None] if shared_dist else d)
            r = plant.rates()
            g = plant.gyro(r) + bias  # the gyro's scale factor / cross-axis (rotor plant), else r
            if inputs.noise is not None:
                g += inputs.noise[k]
            g32 = _f32(g)
            q = plant.q
            # the firmware's plausibility checks (health.gyro_ok, quaternion_ok, attitude_ok); NaN fails
            if np.all(np.abs(g32) <= lim_rate):
                gok = None
                rate_meas = g32
            else:
                gok = np.all(np.abs(g32) <= lim_rate, axis=0)
                rate_meas = np.where(gok[None, :], g32, rate_meas)
                rejected += ~gok
                have_rate |= gok
            if needs_att or k <= 1:  # rate-loop controllers in rate mode read it only at the start
                q32 = _f32(plant.q)
                roll_m, pitch_m = _euler(q32)
                qn = np.sqrt(q32[0] * q32[0] + q32[1] * q32[1] + q32[2] * q32[2] + q32[3] * q32[3])
                aok = (np.abs(qn - 1.0) <= tol) & (np.abs(roll_m) <= lim_att) & (np.abs(pitch_m) <= lim_att)
                if aok.all():
                    att_meas = np.stack([roll_m, pitch_m])
                else:
                    att_meas = np.where(aok[None, :], np.stack([roll_m, pitch_m]), att_meas)
                    rejected += ~aok
            if k == 0:
                chain.hold()  # the first cycle is answered before the flight is armed
                u = chain.u
                have_rate |= gok if gok is not None else True
            else:
                valid = None if gok is None and have_rate.all() else (gok if gok is not None else True) & have_rate
                if inject is not None:
                    chain.inject_rate[0], chain.inject_rate[1] = inject[k, 0]
                    chain.inject_u[0], chain.inject_u[1] = inject[k, 1]
                u = chain.step(mode, sp_att[k], sp_rate[k], rate_meas, att_meas, valid=valid)
                if gok is None:
                    have_rate[:] = True
            u32 = _f32(u)
            if not np.isfinite(u32).all():
                u32[:, ~np.all(np.isfinite(u32), axis=0)] = safe
            # the figures: true rate, attitude of the plant's own quaternion, command applied
            qbuf[j] = q
            rbuf[j] = r
            ubuf[j] = u32
            dbuf[j] = plant.deflections()
            bsp[j] = inputs.sp[k]
            bt[j] = t_s[k]
            j += 1
            if j == B or k == n - 1:
                flush(j)
                j = 0
            if rec:
                defl = plant.deflections()
                dd = plant.d
                att_true = np.stack(_plant_attitude(q[:, rec]))
                for ii, i in enumerate(rec):
                    rows[i][k] = (
                        k,
                        t_s[k],
                        inputs.sp[k, 0],
                        inputs.sp[k, 1],
                        r[0, i],
                        r[1, i],
                        g[0, i],
                        g[1, i],
                        att_true[0, ii],
                        att_true[1, ii],
                        u32[0, i],
                        u32[1, i],
                        defl[0, i],
                        defl[1, i],
                        dd[0, i],
                        dd[1, i],
                        1,
                        int(k > 0),
                    )
            plant.step(u32)
    metrics = {a: acc[a].result() for a in ARRAY_ORDER}
    if linear:
        rho = axis_radii(inputs.plant, LoopSpec(controllers, attitude_mode, tuple(chain.gain)), dt)
        for i, a in enumerate(ARRAY_ORDER):
            metrics[a]["spectral_radius"] = rho[i]
            metrics[a]["linear_growth_rate_1_s"] = linear_growth_rate(rho[i], dt)
    return BatchResult(metrics=metrics, records=rows, rejected_sensors=rejected)


__all__ = ["BatchResult", "firmware_params", "firmware_setpoints", "fly"]
