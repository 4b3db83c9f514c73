"""Loop statistics and the run report. Pure.

* :class:`RingStats` / :class:`PeriodStats`: fixed-size sample rings with percentiles.
  Recording a sample writes one float into a preallocated array (no allocation per cycle);
  percentiles are computed only when a summary is asked for (telemetry, exit).
* :func:`next_deadline` / :func:`lockstep_due`: the deadline arithmetic of the two loops.
* :class:`LoopCounters`: the loop's counters and rings (the shell's hot path writes them).
* :func:`loop_stats` (the NAMED_VALUE_FLOAT numbers) and :func:`run_report` (the final
  statistics dict, written as ``--stats-file``; docs/firmware.md lists its keys).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .coeffs import Coefficients
    from .health import LinkMonitor
    from .link.mavio import Decoder

#: telemetry percentiles cover the most recent cycles only (bounded cost between cycles)
TELEMETRY_WINDOW = 1024

#: ``schema`` / ``schema_version`` of the run report
REPORT_SCHEMA = "firmware_model.stats"
REPORT_SCHEMA_VERSION = 1


class RingStats:
    """Last ``capacity`` samples (for percentiles) plus the all-time maximum and count.

    Parameters
    ----------
    capacity : int
        Samples kept for the p50/p99 estimate (the most recent ones).
    """

    __slots__ = ("buf", "n", "i", "max")

    def __init__(self, capacity: int = 1 << 16) -> None:
        self.buf = np.zeros(int(capacity))
        self.n = 0  # total samples recorded
        self.i = 0  # next write position
        self.max = 0.0

    def add(self, x: float) -> None:
        self.buf[self.i] = x
        self.i += 1
        if self.i == self.buf.shape[0]:
            self.i = 0
        self.n += 1
        if x > self.max:
            self.max = x

    def summary(self, last: int | None = None) -> dict[str, float]:
        """``{"p50", "p99", "max", "samples"}`` (zeros when empty).

        Parameters
        ----------
        last : int, optional
            Percentiles over only the most recent ``last`` samples (cheap enough to compute
            between control cycles: 1024 samples take ~0.05 ms, the whole 65536 ~2.5 ms). ``max``
            and ``samples`` are always all-time.
        """
        cap = self.buf.shape[0]
        k = min(self.n, cap)
        if k == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0, "samples": 0}
        if last is not None and last < k:
            start = self.i - last
            data = self.buf[start : self.i] if start >= 0 else np.concatenate((self.buf[start:], self.buf[: self.i]))
        else:
            data = self.buf[:k]
        p50, p99 = np.percentile(data, [50.0, 99.0])
        return {"p50": float(p50), "p99": float(p99), "max": float(self.max), "samples": int(self.n)}


class PeriodStats:
    """Cycle-period jitter: records ``|t_k - t_{k-1} - period|`` for successive cycle starts.

    Parameters
    ----------
    period : float
        Nominal period, in the same unit as the times passed to :meth:`tick`.
    """

    def __init__(self, period: float, capacity: int = 1 << 16) -> None:
        self.period = float(period)
        self.jitter = RingStats(capacity)
        self.last = math.nan

    def tick(self, t: float) -> None:
        if self.last == self.last:  # not NaN
            d = t - self.last - self.period
            self.jitter.add(d if d >= 0.0 else -d)
        self.last = t

    def restart(self) -> None:
        """Forget the previous start (after a pause the next period is not a jitter sample)."""
        self.last = math.nan


def next_deadline(deadline: float, now: float, period: float) -> tuple[float, int]:
    """Advance a deadline schedule past ``now``.

    Parameters
    ----------
    deadline : float
        The deadline of the cycle that just ran.
    now : float
        Time at the end of that cycle (same unit).
    period : float
        Nominal period.

    Returns
    -------
    (float, int)
        The next deadline ``deadline + k * period`` (the first one after ``now`` if cycles were
        missed, else ``deadline + period``) and the number of deadlines skipped (overruns).
    """
    nxt = deadline + period
    if now < nxt:
        return nxt, 0
    missed = int((now - nxt) // period) + 1
    return nxt + missed * period, missed


def lockstep_due(t_us: float, due_us: float, period_us: float) -> tuple[bool, float, int]:
    """Lockstep cycle gating on sensor time.

    A cycle runs when sensor time reaches the next due time (1 µs slack for integer rounding).

    Returns
    -------
    (bool, float, int)
        Whether to run a cycle, the new due time, and the number of whole periods skipped
        because sensor time jumped (counted as overruns). Sensor time going backwards by more
        than a period (a simulator restart) restarts the schedule.
    """
    if due_us != due_us or t_us < due_us - 2.0 * period_us:  # first sample, or time went back
        return True, t_us + period_us, 0
    if t_us + 1.0 < due_us:
        return False, due_us, 0
    skipped = int((t_us + 1.0 - due_us) // period_us)
    return True, due_us + (skipped + 1) * period_us, skipped


@dataclass(slots=True)
class LoopCounters:
    """What the loop counts and samples (the shell's hot path increments these fields).

    Parameters
    ----------
    period_us : float
        Nominal cycle period [µs] (for the jitter ring).
    """

    period_us: float
    cycles: int = 0  #: control cycles run
    overruns: int = 0  #: deadlines missed (real time) / periods skipped by sensor time (lockstep)
    overruns_armed: int = 0  #: real time: the deadlines missed while armed (the flight's)
    rejected_sensors: int = 0  #: HIL_SENSOR / HIL_STATE_QUATERNION samples refused
    sensors_rx: int = 0
    attitude_rx: int = 0
    actuator_tx: int = 0
    lockstep_answers: int = 0
    stale_attitude: int = 0  #: lockstep answers sent with the previous attitude
    tx_errors: int = 0  #: failed UDP sends (both links)
    hil_foreign_datagrams: int = 0  #: plant-link datagrams from an address other than the plant's (dropped)
    hil_foreign_bytes: int = 0
    handler_errors: int = 0  #: plant-link messages whose handler raised (a bug; logged)
    step_avg: float = 0.0  #: exponential average of the control-chain cost [µs] (SYS_STATUS load)
    period: PeriodStats = field(init=False)  #: cycle-start jitter [µs]
    latency: RingStats = field(default_factory=RingStats)  #: real time: start minus deadline [µs]
    step_cost: RingStats = field(default_factory=RingStats)  #: control-chain cost per cycle [µs]

    def __post_init__(self) -> None:
        self.period = PeriodStats(self.period_us)


def comm_counts(decoders: Sequence[Decoder]) -> dict[str, int]:
    """Dropped input summed over the links' decoders: ``errors`` (all of it), ``bad_data``,
    ``unknown_id``, ``foreign_target``, ``refused`` (MAVLink 1, unsigned, bad signature, replay)."""
    return {
        "errors": sum(d.errors for d in decoders),
        "bad_data": sum(d.bad_data for d in decoders),
        "unknown_id": sum(d.unknown_id for d in decoders),
        "foreign_target": sum(d.foreign_target for d in decoders),
        "refused": sum(d.refused for d in decoders),
    }


def loop_stats(counters: LoopCounters, decoders: Sequence[Decoder], failsafes: int) -> dict[str, float]:
    """The loop statistics streamed as NAMED_VALUE_FLOAT (names: ``contract.LOOP_STAT_NAMES``).

    Percentiles over the last :data:`TELEMETRY_WINDOW` cycles.
    """
    j = counters.period.jitter.summary(TELEMETRY_WINDOW)
    cc = comm_counts(decoders)
    return {
        "cycles": counters.cycles,
        "overruns": counters.overruns,
        "jit_p50us": j["p50"],
        "jit_p99us": j["p99"],
        "jit_maxus": j["max"],
        "step_p99us": counters.step_cost.summary(TELEMETRY_WINDOW)["p99"],
        "rej_sens": counters.rejected_sensors,
        "comm_err": cc["errors"],
        "bad_data": cc["bad_data"],
        "unknown_id": cc["unknown_id"],
        "foreign": cc["foreign_target"],
        "failsafes": failsafes,
    }


def controller_report(c: Coefficients | None) -> dict[str, Any] | None:
    """``{"file", "sha256", "method", "order", "inputs"}`` of an active coefficient file."""
    if c is None:
        return None
    return {"file": c.source, "sha256": c.sha256, "method": c.method, "order": c.order, "inputs": c.input_names}


def run_report(
    *,
    lockstep: bool,
    rate_hz: float,
    wall_s: float,
    sim_time_s: float,
    counters: LoopCounters,
    rejected_setpoints: int,
    hil_decoder: Decoder,
    gcs_decoder: Decoder,
    gcs_handler_errors: int,
    link: LinkMonitor,
    servo_failsafes: int,
    servo_failsafe_active: bool,
    armed: bool,
    controllers: Mapping[str, Coefficients | None],
    exit_reason: str | None,
    can: dict[str, Any] | None = None,
    setpoint_sources: Mapping[str, int] | None = None,
    params_set_armed: Mapping[str, int] | None = None,
    gcs: dict[str, Any] | None = None,
    hil_peer: tuple[str, int] | None = None,
) -> dict[str, Any]:
    """The final statistics of a run (``--stats-file``; every key is in docs/firmware.md).

    Parameters
    ----------
    lockstep : bool
        The loop mode.
    rate_hz : float
        Loop rate [Hz].
    wall_s, sim_time_s : float
        Wall-clock run time and the firmware clock at exit [s].
    counters : LoopCounters
        The loop's counters and rings.
    rejected_setpoints : int
        SET_ATTITUDE_TARGET messages refused (commander).
    hil_decoder, gcs_decoder : Decoder
        The two links' decoders (accepted and dropped input).
    gcs_handler_errors : int
        GCS messages whose handler raised (added to the plant link's).
    link : LinkMonitor
        The plant-link failsafe state machine.
    servo_failsafes, servo_failsafe_active : int, bool
        Servo-Status failsafes entered, and whether one is active (CAN bus).
    armed : bool
        Armed at exit.
    controllers : mapping
        Active coefficient file per axis (None: no file), in the order the report lists them.
    exit_reason : str or None
        Why the loop stopped (None: it did not stop cleanly, reported as ``"error"``).
    can : dict, optional
        The CAN actuator bus report (only with ``--actuator-bus can``).
    setpoint_sources : mapping, optional
        Accepted SET_ATTITUDE_TARGET per source ``"<link> <host>:<port>"`` (commander).
    params_set_armed : mapping, optional
        Parameter name -> changes accepted while armed (commander).
    gcs : dict, optional
        The GCS port's admission and budget counters (``GcsService.report``).
    hil_peer : (str, int), optional
        The plant's address the plant link is bound to (None: no plant yet).
    """
    cc = comm_counts((hil_decoder, gcs_decoder))
    d: dict[str, Any] = {
        "schema": REPORT_SCHEMA,
        "schema_version": REPORT_SCHEMA_VERSION,
        "mode": "lockstep" if lockstep else "realtime",
        "rate_hz": rate_hz,
        "wall_s": wall_s,
        "sim_time_s": sim_time_s,
        "cycles": counters.cycles,
        "overruns": counters.overruns,
        "overruns_armed": counters.overruns_armed,
        "jitter_us": counters.period.jitter.summary(),
        "latency_us": counters.latency.summary(),
        "step_us": counters.step_cost.summary(),
        "rejected_sensors": counters.rejected_sensors,
        "rejected_setpoints": rejected_setpoints,
        "setpoint_sources": dict(setpoint_sources or {}),
        "params_set_armed": dict(params_set_armed or {}),
        "comm_errors": cc["errors"] + counters.hil_foreign_datagrams,
        "comm": {
            "bad_data": cc["bad_data"],
            "unknown_id": cc["unknown_id"],
            "foreign_target": cc["foreign_target"],
            "mavlink1": hil_decoder.mavlink1 + gcs_decoder.mavlink1,
            "hil_refused": {k: getattr(hil_decoder, k) for k in ("unsigned", "bad_signature", "replay")},
            "hil_foreign_datagrams": counters.hil_foreign_datagrams,
            "hil_foreign_bytes": counters.hil_foreign_bytes,
            "hil_rx": hil_decoder.messages,
            "gcs_rx": gcs_decoder.messages,
            "tx_errors": counters.tx_errors,
            "handler_errors": counters.handler_errors + gcs_handler_errors,
        },
        "failsafes": link.failsafes,
        "failsafe_active": link.failsafe,
        "servo_failsafes": servo_failsafes,
        "servo_failsafe_active": servo_failsafe_active,
        "hil": {
            "sensors_rx": counters.sensors_rx,
            "attitude_rx": counters.attitude_rx,
            "actuator_tx": counters.actuator_tx,
            "lockstep_answers": counters.lockstep_answers,
            "stale_attitude": counters.stale_attitude,
            "peer": None if hil_peer is None else f"{hil_peer[0]}:{hil_peer[1]}",
            "signed": hil_decoder.key is not None,
        },
        "armed": armed,
        "controllers": {a: controller_report(c) for a, c in controllers.items()},
        "exit": exit_reason or "error",
    }
    if can is not None:
        d["can"] = can
    if gcs is not None:
        d["gcs"] = gcs
    return d
