"""A real C++ ground station on both clocks: MAVSDK (the ``mavsdk`` 4.x wheel, its native
``libcmavsdk``) attached to ``fcsitl sitl`` flights in lockstep and in real time.

* what a MAVSDK user sees: discovery, heartbeat and armed state, attitude and angular-velocity
  telemetry at the stream rates, status texts, the full parameter list, get/set, arm/disarm and
  their COMMAND_ACK results, a refused command, signing (the binding has no signing API: an
  unsigned MAVSDK against a signed firmware is shown refused);
* every interference kind injected mid-flight on both clocks: tests/test_mavsdk_verdicts.py
  (a module of its own, so that it runs on another worker beside this one).

Conventions where MAVSDK and the firmware disagree are documented in docs/mavlink.md ("Ground
stations: MAVSDK"). Every process a test starts is stopped in ``finally`` (a paused one is
continued first); no assertion depends on how fast this machine is: waits are for events, rates
are measured on the messages' own arrival times.
"""

from __future__ import annotations

import json
import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FlightMode, StatusTextType, Telemetry
from sitl_helpers import assert_no_orphans

from fcsitl.sitl.exitcodes import EXIT_OK
from firmware_model.link import contract

mavlink = contract.mavlink
pytestmark = pytest.mark.slow

STEPS = """
[scenario]
name = "mavsdk"
duration_s = {dur}
mode = "rate"
[[events]]
time_s = 0.5
axis = "both"
kind = "step"
amplitude = 0.2
{back}"""
#: the short flights' second step: back to zero at 2.5 s
BACK = """[[events]]
time_s = 2.5
axis = "both"
kind = "step"
amplitude = -0.2
"""
#: a long (lockstep) flight's rate square wave: +-0.2 rad/s held for 18 s of simulation, the
#: attitude within +-0.6 rad (+0.2 on 0.5-3.5 s, -0.2 on 3.5-9.5 s, +0.2 on 9.5-15.5 s, -0.2 on
#: 15.5-18.5 s, then 0)
SQUARE = "".join(
    f'[[events]]\ntime_s = {t}\naxis = "both"\nkind = "step"\namplitude = {a}\n'
    for t, a in ((3.5, -0.4), (9.5, 0.4), (15.5, -0.4), (18.5, 0.2))
)


@pytest.fixture(scope="module")
def coeffs(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    files = default_coefficient_files(tmp_path_factory.mktemp("designs"), method="hinf")
    return f"{files['pitch']},{files['roll']}"


def _scenario(tmp_path: Path, dur: float) -> Path:
    p = tmp_path / f"steps_{dur:g}.toml"
    # a long flight holds the rate for 18 s: in lockstep at up to 10x a 2 s step is 0.2 s of wall
    # time, in which a loaded machine's firmware may send no telemetry at all (it paces its streams
    # on the wall clock and the lockstep path comes first), so MAVSDK would never see the step
    p.write_text(STEPS.format(dur=dur, back=SQUARE if dur >= 20.0 else BACK))
    return p


# --------------------------------------------------------------------------- the flight
class Flight:
    """``fcsitl sitl --json`` with its progress lines watched (addresses, pids, phases)."""

    def __init__(self, tmp_path: Path, coeffs: str, *, realtime: bool, dur: float, extra=()):
        self.out = tmp_path / "run"
        argv = [sys.executable, "-m", "fcsitl", "sitl", "--json", "--figures", "none", "--coeffs", coeffs]
        argv += ["--scenario", str(_scenario(tmp_path, dur)), "--out", str(self.out), *map(str, extra)]
        if realtime:
            argv.append("--realtime")
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.gcs: tuple[str, int] | None = None
        self.pids: dict[str, int] = {}
        self.ready, self.armed, self.disarmed = threading.Event(), threading.Event(), threading.Event()
        self.stopped: set[int] = set()  #: pids this test paused (continued in close())
        self._t = threading.Thread(target=self._watch, daemon=True)
        self._t.start()

    def _watch(self) -> None:
        for line in self.p.stderr:
            self.lines.append(line)
            if m := re.search(r"started (firmware|plant simulator) \(pid (\d+)\)", line):
                self.pids["firmware" if m.group(1) == "firmware" else "plant"] = int(m.group(2))
            if m := re.search(r"gcs (127\.0\.0\.1):(\d+), heartbeat received", line):
                self.gcs = (m.group(1), int(m.group(2)))
                self.ready.set()
            if "armed; flying" in line:
                self.armed.set()
            if line.strip() == "sitl: disarmed":
                self.disarmed.set()
        self.ready.set()
        self.armed.set()
        self.disarmed.set()

    def wait(self, event: threading.Event, what: str, timeout: float = 120.0) -> None:
        assert event.wait(timeout), f"no '{what}' within {timeout} s: {''.join(self.lines)[-2000:]}"
        assert self.p.poll() is None or what == "disarmed", f"fcsitl sitl exited before '{what}'"

    def pause(self, who: str) -> None:
        pid = self.pids[who]
        self.stopped.add(pid)
        try:
            os.kill(pid, signal.SIGSTOP)
        except ProcessLookupError:  # the run has stopped it meanwhile (after its disarm)
            self.stopped.discard(pid)

    def resume(self, who: str) -> None:
        pid = self.pids[who]
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
        self.stopped.discard(pid)

    def finish(self, timeout: float = 300.0):
        """Exit code, summary.json (from stdout) and the progress lines."""
        stdout = self.p.stdout.read()
        self.p.wait(timeout=timeout)
        self._t.join(10)
        return self.p.returncode, json.loads(stdout), "".join(self.lines)

    def close(self) -> None:
        for pid in list(self.stopped):
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)  # the orchestrator stops its children in order
            try:
                self.p.wait(30)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()


class Gcs:
    """A MAVSDK ground station (GROUND_STATION component: system 245, component 190)."""

    def __init__(self, addr: tuple[str, int]):
        self.m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.m.add_any_connection(f"udpout://{addr[0]}:{addr[1]}")
        self.system = None

    def discover(self, timeout: float = 10.0):
        t0 = time.monotonic()
        self.system = self.m.first_autopilot(timeout)
        return self.system, time.monotonic() - t0

    def plugins(self):
        s = self.system
        return Telemetry(s), Param(s), Action(s), MavlinkDirect(s)

    def close(self) -> None:
        self.m.destroy()


class Recorder:
    """MAVSDK telemetry subscriptions; attitude samples with their arrival time [s, Unix time, as
    gcs.tlog stamps the run's own link]."""

    def __init__(self, tel: Telemetry):
        self.att: list[tuple[float, object]] = []
        self.rates: list[tuple[float, object]] = []
        self.armed: list[bool] = []
        self.texts: list[tuple[int, str]] = []
        self.modes: list[int] = []
        self.health: list[object] = []
        tel.subscribe_attitude_euler(lambda a, ud=None: self.att.append((time.time(), a)))
        tel.subscribe_attitude_angular_velocity_body(lambda a, ud=None: self.rates.append((time.time(), a)))
        tel.subscribe_armed(lambda a, ud=None: self.armed.append(bool(a)))
        tel.subscribe_status_text(lambda t, ud=None: self.texts.append((int(t.type), t.text)))
        tel.subscribe_flight_mode(lambda m, ud=None: self.modes.append(int(m)))
        tel.subscribe_health(lambda h, ud=None: self.health.append(h))

    @staticmethod
    def rate_hz(samples, t0: float, t1: float) -> float:
        ts = [t for t, _ in samples if t0 <= t <= t1]
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 else 0.0


def _tlog_times(path: Path, mtype: str) -> list[tuple[float, None]]:
    """Arrival times [s, Unix time] of ``mtype`` in a .tlog."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (m := log.recv_match(type=mtype)) is not None:
        out.append((m._timestamp, None))
    return out


def _wait_for(cond, what: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"no {what} within {timeout} s"
        time.sleep(0.02)


def _firmware_params(coeffs: str):
    """The firmware's parameter table for these files in rate mode (the scenario's) as the run
    starts it: (spec, value) pairs, in process."""
    from firmware_model.control.chain import MODE_RATE
    from firmware_model.runtime import Config, Firmware

    p = Firmware(Config(coeff_files=coeffs.split(","), mode=MODE_RATE), log=lambda line: None).params
    return list(zip(p.specs, p.values, strict=True))


def _as_bytewise_int(value: float) -> int:
    """What MAVSDK reads from a C-cast INT32 PARAM_VALUE: the float's bits as an int32."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


# --------------------------------------------------------------------------- telemetry, params
@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_mavsdk_ground_station_on_a_sitl_flight(tmp_path, coeffs, realtime):
    """Everything a MAVSDK user sees of one flight, from before arming to after the disarm; the
    flight still passes (MAVSDK's own traffic is no interference) and writes flight.bin."""
    # lockstep: 40 s of simulation, >= 4 s of wall time at <= 10x (the rate window needs 2 s)
    fl = Flight(tmp_path, coeffs, realtime=realtime, dur=6.0 if realtime else 40.0)
    gcs = None
    try:
        fl.wait(fl.ready, "firmware ready")
        gcs = Gcs(fl.gcs)
        system, discovery_s = gcs.discover()
        assert system is not None, "MAVSDK did not discover the firmware"
        assert discovery_s < 5.0 and system.get_system_id() == 1 and system.component_ids() == [1]
        assert system.autopilot_type() == Autopilot.GENERIC
        assert system.vehicle_type() == Vehicle.MULTICOPTER  # MAVSDK's class for MAV_TYPE_HELICOPTER
        tel, param, _action, _direct = gcs.plugins()
        rec = Recorder(tel)
        # the full list: every name, REAL32 values as sent; INT32 values C-cast (AUTOPILOT_VERSION
        # says PARAM_ENCODE_C_CAST), which MAVSDK reads bytewise for a non-ArduPilot autopilot
        allp = param.get_all_params()
        specs = _firmware_params(coeffs)
        floats = {p.name: p.value for p in allp.float_params}
        ints = {p.name: p.value for p in allp.int_params}
        assert set(floats) | set(ints) == {s.name for s, _ in specs} and not set(floats) & set(ints)
        for s, v in specs:
            if s.kind == mavlink.MAV_PARAM_TYPE_INT32:
                assert ints[s.name] == _as_bytewise_int(float(v)), s.name
            else:
                assert floats[s.name] == pytest.approx(v, rel=1e-6), s.name
        fl.wait(fl.armed, "armed; flying")
        # stream rate through MAV_CMD_SET_MESSAGE_INTERVAL, read back as its parameter; a set/get
        # round trip on another stream rate (stream rates are no interference)
        tel.set_rate_attitude_euler(20.0)
        assert param.get_param_float("SR_ATTITUDE") == pytest.approx(20.0)
        param.set_param_float("SR_SYS_STATUS", 2.0)
        assert param.get_param_float("SR_SYS_STATUS") == pytest.approx(2.0)
        t0 = time.time() + 0.2
        _wait_for(lambda: len([t for t, _ in rec.att if t > t0]) >= 40, "40 ATTITUDE at 20 Hz", 30.0)
        t1 = time.time()
        fl.wait(fl.disarmed, "disarmed")
        code, s, err = fl.finish()
    finally:
        if gcs is not None:
            gcs.close()
        fl.close()
    assert code == EXIT_OK, err
    assert s["ok"] and s["interference"] == []
    # armed while flying (the run arms it as soon as its own link is up, often before MAVSDK has
    # subscribed; its disarm at the end is seen as the status text: the firmware stops before its
    # next 1 Hz heartbeat)
    assert any(rec.armed)  # some heartbeat MAVSDK received said armed
    assert (int(StatusTextType.INFO), "Disarmed") in rec.texts  # MAV_SEVERITY_INFO, in MAVSDK's enum
    assert set(rec.modes) == {int(FlightMode.UNKNOWN)}  # our custom_mode is no PX4 mode (docs/mavlink.md)
    assert any(h.is_gyrometer_calibration_ok and h.is_armable for h in rec.health)  # healthy link, a controller
    # the rate the stream parameter sets, as MAVSDK received it and as the run's own link (gcs.tlog)
    # received the same stream over the same seconds: every message the firmware sent, never
    # faster than asked (the firmware paces streams on its wall clock and never bursts). In real
    # time (SCHED_FIFO) also faster than the 10 Hz default; a lockstep firmware under normal
    # scheduling on a loaded machine sends what its share of the CPU lets it (14.8 Hz measured at
    # load 16), so there the rate is only bounded above
    mine = Recorder.rate_hz(rec.att, t0, t1)
    assert Recorder.rate_hz(rec.rates, t0, t1) == pytest.approx(mine, rel=0.05)
    theirs = Recorder.rate_hz(_tlog_times(fl.out / "gcs.tlog", "ATTITUDE"), t0, t1)
    assert mine == pytest.approx(theirs, rel=0.1) and mine <= 21.0, (mine, theirs)
    if realtime:
        assert mine > 15.0, (mine, theirs)
    peak = max(abs(a.pitch_rad_s) for _, a in rec.rates)
    assert 0.1 < peak < 0.5  # the 0.2 rad/s step as MAVSDK saw it (rad/s)
    att = [a for _, a in rec.att]
    assert all(abs(a.pitch_deg) < 45 and abs(a.roll_deg) < 45 for a in att)  # degrees in MAVSDK's API
    from test_dataflash import _mavlogdump_counts

    rc, counts, derr = _mavlogdump_counts(s["files"]["dataflash"])
    assert rc == 0, derr
    assert counts["RATE"] == counts["PIDP"] == json.loads((fl.out / "firmware_stats.json").read_text())["cycles"]
    assert_no_orphans(s)


# --------------------------------------------------------------------------- commands, signing
class Standalone:
    """``python -m firmware_model`` alone (no plant: arming is refused), on free ports."""

    def __init__(self, tmp_path: Path, coeffs: str, *extra: str):
        self.stats = tmp_path / "fw_stats.json"
        argv = [sys.executable, "-m", "firmware_model", "--coeffs", coeffs, "--hil", "127.0.0.1:0"]
        argv += ["--gcs", "127.0.0.1:0", "--stats-file", str(self.stats), "--log", str(tmp_path / "fw.log"), *extra]
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        line = self.p.stdout.readline()
        m = re.search(r"gcs=(127\.0\.0\.1):(\d+)", line)
        assert m, line
        self.gcs = (m.group(1), int(m.group(2)))

    def close(self) -> dict:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        return json.loads(self.stats.read_text()) if self.stats.exists() else {}


def _command(direct: MavlinkDirect, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    fields = {"target_system": 1, "target_component": 1, "command": cmd, "confirmation": 0}
    fields.update({f"param{i + 1}": v for i, v in enumerate(p)})
    ack = direct.send_command(MavlinkMessage("COMMAND_LONG", 245, 190, 1, 1, json.dumps(fields)))
    return json.loads(ack.fields_json)["result"]


def test_mavsdk_commands_their_acks_and_refusals(tmp_path, coeffs):
    """Without a plant link: arm refused TEMPORARILY_REJECTED (MAVSDK: COMMAND_DENIED) with its
    status text and is_armable false; an unknown command UNSUPPORTED; disarm while disarmed
    ACCEPTED; an out-of-range PARAM_SET refused (PARAM_VALUE with the old value + a status text;
    MAVSDK waits for the new value and reports TIMEOUT); MAVSDK's bytewise INT32 set refused."""
    fw = Standalone(tmp_path, coeffs, "--realtime")
    gcs = None
    try:
        gcs = Gcs(fw.gcs)
        system, _ = gcs.discover()
        assert system is not None
        tel, param, action, direct = gcs.plugins()
        rec = Recorder(tel)
        assert _command(direct, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert _command(direct, 31000) == mavlink.MAV_RESULT_UNSUPPORTED
        with pytest.raises(ActionError) as e:
            action.arm()
        assert e.value.result.name == "COMMAND_DENIED"
        action.disarm()  # ACCEPTED: disarmed already
        assert _command(direct, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
        with pytest.raises(ParamError) as e:
            param.set_param_float("SP_RATE_MAX", 999.0)
        assert e.value.result.name == "TIMEOUT" and param.get_param_float("SP_RATE_MAX") == pytest.approx(2.0)
        with pytest.raises(ParamError):
            param.set_param_int("SP_SOURCE", 1)  # sent bytewise: 1.4e-45 is no integer, refused
        assert param.get_param_int("SP_SOURCE") == 0
        _wait_for(lambda: any("out of range" in t for _, t in rec.texts), "the refusal's status text")
        _wait_for(lambda: rec.health, "a health report")
        assert not rec.health[-1].is_armable
        assert (int(StatusTextType.WARNING), "Arming refused: no healthy HIL link") in rec.texts
    finally:
        if gcs is not None:
            gcs.close()
        st = fw.close()
    assert not st["armed"] and st["comm"]["handler_errors"] == 0


def test_mavsdk_without_signing_is_refused_by_a_signed_firmware(tmp_path, coeffs):
    """The mavsdk 4 binding exposes no MAVLink 2 signing (no setup-signing call in the Python API
    or in libcmavsdk's C symbols), so it cannot talk to a firmware with --signing-key: its
    unsigned frames are refused and counted and it discovers nothing. With
    --allow-unsigned-readonly its HEARTBEAT and parameter reads pass (read-only), its arm does not."""
    import mavsdk

    lib = Path(mavsdk.__file__).parent / "lib" / "libcmavsdk.so"
    syms = subprocess.run(["nm", "-D", str(lib)], capture_output=True, text=True).stdout if lib.exists() else ""
    assert "mavsdk_" in syms or not lib.exists()
    assert not [s for s in syms.split() if "sign" in s.lower() and s.startswith("mavsdk_")]
    key = tmp_path / "fw.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    for readonly in (False, True):
        fw = Standalone(
            tmp_path, coeffs, "--signing-key", str(key), *(["--allow-unsigned-readonly"] if readonly else [])
        )
        gcs = None
        try:
            gcs = Gcs(fw.gcs)
            system, _ = gcs.discover(3.0 if not readonly else 10.0)
            if readonly:
                assert system is not None
                _tel, param, action, _ = gcs.plugins()
                assert param.get_param_float("SP_RATE_MAX") == pytest.approx(2.0)
                with pytest.raises(ActionError) as e:
                    action.arm()  # an unsigned command is refused without an answer
                assert e.value.result.name == "TIMEOUT"
            else:
                assert system is None
        finally:
            if gcs is not None:
                gcs.close()
            st = fw.close()
        assert st["gcs"]["signed"] and st["gcs"]["refused"]["unsigned"] > 0 and not st["armed"]
