"""fcsitl identify: the sysid scenario event, the readers, the frequency response, the fit, the airframe file.

The quick tests identify a synthetic closed loop (exact ZOH discretization of a known rate model
with a first-order servo and a delay, a proportional rate loop, gyro noise) and a DataFlash log
written with the firmware's own DataFlash writer; the slow ones fly the sweep in the batch
simulator and in the SITL. Tolerances are issue 22's: wn and K within 3 %, zeta within +-0.03,
the delay within 2 ms.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.signal as sg

from fcsitl.airframe import load_airframe
from fcsitl.campaign.flights import check_scenario
from fcsitl.identify import airframe_out, pipeline, readers
from fcsitl.identify.fit import Servo
from fcsitl.scenario import ScenarioError, loads_scenario
from fcsitl.sitl import verdict
from fcsitl.sysid_sweep import injection_table, planned_sweep_params, sweep_params
from firmware_model.control.chirp import Chirp, sample
from firmware_model.control.sysid import START_DELAY_S, SysIdMode
from firmware_model.params import ParamTable, sysid_specs

SWEEP = """
[scenario]
name = "sweep"
duration_s = 34.0
mode = "rate"
[[events]]
kind = "sysid"
time_s = 1.0
axis = "pitch"
injection = "rate"
magnitude = 0.15
f_start_hz = 0.3
f_stop_hz = 12.0
fade_in_s = 2.0
record_s = 27.0
fade_out_s = 1.0
"""


def _sweep_text(**kw):
    text = SWEEP
    for k, v in kw.items():
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith(f"{k} ="))
        if v is not None:
            text += f"\n{k} = {json.dumps(v)}"
    return text


# ------------------------------------------------------------------ the scenario event
def test_sweep_event_parsed_and_round_tripped():
    scn = loads_scenario(SWEEP)
    assert scn.events == () and len(scn.sweeps) == 1
    sw = scn.sweeps[0]
    assert (sw.axis, sw.injection, sw.magnitude, sw.record_s) == ("pitch", "rate", 0.15, 27.0)
    assert check_scenario(scn).sweeps == scn.sweeps
    p = sweep_params(sw)
    assert p["SID_AXIS"] == 8 and p["SID_MAGNITUDE"] == pytest.approx(math.degrees(0.15))
    assert planned_sweep_params(scn) == {k: 1 for k in p}
    assert planned_sweep_params(scn, 2) == {k: 2 for k in p}  # a re-sent datagram is planned too
    assert scn.sweeps_end_s == 1.0 + START_DELAY_S + 27.0


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"axis": "both"}, "events[0].axis"),
        ({"injection": "attitude"}, "events[0].injection"),
        ({"magnitude": -1.0}, "events[0].magnitude"),
        ({"f_start_hz": 0.001}, "events[0].f_start_hz"),
        ({"f_stop_hz": 0.2}, "events[0].f_stop_hz"),
        ({"fade_in_s": 25.0}, "events[0].fade_in_s"),
        ({"record_s": 300.0}, "events[0].record_s"),
        ({"record_s": 33.5}, "after scenario.duration_s"),
        ({"fade_out_s": 6.0}, "events[0].fade_out_s"),
        ({"record_s": 5.0, "f_start_hz": 0.3}, "start dwell"),
        ({"magnitude": 2.0, "injection": "actuator"}, "actuator range"),
        ({"f_stop_hz": None}, "events[0].f_stop_hz"),
        ({"unit": "deg"}, "events[0].unit"),
        ({"colour": "red"}, "unknown key 'events[0].colour'"),
    ],
)
def test_sweep_event_keys_refused_in_one_line(change, needle):
    with pytest.raises(ScenarioError) as e:
        loads_scenario(_sweep_text(**change), "s.toml")
    msg = str(e.value)
    assert needle in msg and "\n" not in msg and msg.startswith("s.toml: ")


def test_injection_table_is_the_firmware_law():
    scn = loads_scenario(SWEEP)
    rate = 400.0
    t = np.round(np.arange(int(34 * rate)) * 1e6 / rate) * 1e-6
    inj = injection_table(scn, rate, t)
    sw = scn.sweeps[0]
    table = ParamTable(sysid_specs())
    for k, v in sweep_params(sw).items():
        table.set(k, float(np.float32(v)))
    m = SysIdMode()
    k0 = 400  # the first cycle at 1.0 s; the firmware enters at the previous sensor time
    assert m.start(table.get, t[k0 - 1]) == ""
    want = np.zeros(len(t))
    for k in range(k0, len(t)):
        if m.step(t[k], (0, 0), (0, 0)):
            break
        want[k] = m.output
    assert np.array_equal(inj[:, 0, 1], want) and not inj[:, 1].any() and not inj[:, 0, 0].any()
    assert np.abs(want).max() == pytest.approx(np.float32(math.radians(np.float32(math.degrees(0.15)))), rel=1e-6)
    # the chirp starts one start delay after entry
    assert want[: k0 + int(START_DELAY_S * rate) - 1].max() == 0.0


def test_verdict_allows_the_planned_sid_parameters_only():
    plan = verdict.RunPlan(setpoint_link="gcs", planned_params={"SID_AXIS": 1})
    found = verdict.interference(plan, {}, {"params_set_armed": {"SID_AXIS": 1}})
    assert found == []
    found = verdict.interference(plan, {}, {"params_set_armed": {"SID_AXIS": 2, "SP_ATT_MAX": 1}})
    assert found[0]["params"] == {"SID_AXIS": 1, "SP_ATT_MAX": 1}


# ------------------------------------------------------------------ a synthetic closed loop
TRUTH = {"natural_frequency_rad_s": 13.0, "damping": 0.35, "dc_gain": 1.4, "delay_s": 0.005}
SERVO_BW = 50.0


def closed_loop(*, wn=13.0, zeta=0.35, k=1.4, tau=0.005, ws=SERVO_BW, fs=400.0, t_rec=40.0, noise=0.01, seed=0):
    """r, u, y of a sweep flown with a P rate loop around the exact ZOH model (delay in samples)."""
    dt = 1 / fs
    num = [k * wn**2 * ws]
    den = np.polymul([1, 2 * zeta * wn, wn**2], [1, ws])
    a, b, c, d = sg.tf2ss(num, den)
    ad, bd, cd, _, _ = sg.cont2discrete((a, b, c, d), dt, "zoh")
    m = int(round(tau / dt))
    ch = Chirp.ardupilot(0.2, 0.3, 12.0, 2.0, t_rec, 1.0)
    n = int((t_rec + 1) * fs)
    rng = np.random.default_rng(seed)
    x = np.zeros(ad.shape[0])
    buf = [0.0] * m
    r, u, y = np.zeros(n), np.zeros(n), np.zeros(n)
    for j in range(n):
        y[j] = float(cd[0] @ x) + noise * rng.standard_normal()
        r[j] = sample(j * dt, ch)[0]
        u[j] = 0.6 * (r[j] - y[j])
        buf.append(u[j])
        x = ad @ x + bd[:, 0] * buf.pop(0)
    t = np.arange(n) * dt
    return readers.Segment("pitch", "rate", t, r, u, y, "synthetic", 0, "test", (0.3, 12.0))


def _within(values, truth):
    assert abs(values["natural_frequency_rad_s"] / truth["natural_frequency_rad_s"] - 1) <= 0.03
    assert abs(values["dc_gain"] / truth["dc_gain"] - 1) <= 0.03
    assert abs(values["damping"] - truth["damping"]) <= 0.03
    assert abs(values["delay_s"] - truth["delay_s"]) <= 0.002


def test_synthetic_closed_loop_identified_within_the_issue_tolerances():
    seg = closed_loop()
    res = pipeline.identify_segment(seg, Servo("first_order", bandwidth_rad_s=SERVO_BW))
    f = res.fit
    _within({n: f.value(n) for n in f.names}, TRUTH)
    assert f.cost < 20 and f.acceptable, f.warnings
    for n in f.names:  # the truth inside the reported 95 % interval (one sweep: a sanity check)
        lo, hi = f.ci95(n)
        assert lo <= TRUTH[n] <= hi, (n, lo, hi)
    res.check = pipeline.time_check(f, closed_loop(seed=1), held_out=True)
    assert res.check.tic < pipeline.TIC_MAX and res.check.r2 > 0.95


def test_noisy_short_sweep_refused_for_coherence():
    seg = closed_loop(noise=30.0, t_rec=12.0)
    with pytest.raises(ValueError, match="coherence"):
        pipeline.identify_segment(seg, Servo("first_order", bandwidth_rad_s=SERVO_BW))


def test_airframe_file_is_the_schema_and_carries_the_intervals(tmp_path):
    res = pipeline.identify_segment(closed_loop(), Servo("first_order", bandwidth_rad_s=SERVO_BW))
    base = load_airframe(None)
    from fcsitl.airframe import airframe_text

    text = airframe_out.airframe_text(airframe_text(None), base.source, {"pitch": res}, forced=[])
    af = airframe_out.check_airframe(text, "x.toml")
    p = af.axis("pitch")
    assert p.wn == pytest.approx(res.fit.value("natural_frequency_rad_s"), rel=1e-5)
    assert p.zeta == pytest.approx(res.fit.value("damping"), rel=1e-5) and p.dc_gain > 0
    unc = airframe_out.uncertainty(res)
    assert p.pm == pytest.approx(unc["pm"], rel=1e-5) and 0 < p.pm < 0.2
    assert af.axis("roll").wn == base.axis("roll").wn  # the axis not identified is the base's
    rep = airframe_out.report({"pitch": res})["pitch"]
    lo, hi = rep["natural_frequency_rad_s"]["ci95"]
    assert lo < rep["natural_frequency_rad_s"]["value"] < hi and "delay_s" in rep
    (tmp_path / "a.toml").write_text(text)
    assert load_airframe(tmp_path / "a.toml").axis("pitch").wn == p.wn


def test_figures_drawn_and_audited(tmp_path, monkeypatch):
    """Bode with coherence and the time-domain check: titled, labelled with units, the
    coherence guideline in the legend (fcsitl.figures.audit), whole PNGs under their names."""
    from fcsitl import figures as fs
    from fcsitl.identify import figures

    problems = []
    real = fs.save

    def audited(fig, target, **kw):
        problems.extend(fs.audit(fig))
        return real(fig, target, **kw)

    monkeypatch.setattr(fs, "save", audited)
    res = pipeline.identify_segment(closed_loop(), Servo("first_order", bandwidth_rad_s=SERVO_BW))
    res.check = pipeline.time_check(res.fit, closed_loop(seed=2), held_out=True)
    a = figures.bode(res, tmp_path / "bode_pitch.png")
    b = figures.time_check(res, tmp_path / "timecheck_pitch.png")
    assert problems == []
    for f in (a, b):
        assert open(f, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bode_pitch.png", "timecheck_pitch.png"]


def test_second_identification_keeps_the_first_axis_record():
    """identify roll with --airframe the file pitch's identification wrote: one [identification]
    table, both axes' records, each axis's numbers from its own sweep."""
    from fcsitl.airframe import airframe_text

    servo = Servo("first_order", bandwidth_rad_s=SERVO_BW)
    pitch = pipeline.identify_segment(closed_loop(), servo)
    roll_seg = closed_loop(wn=17.0, zeta=0.45, k=0.9, seed=5)
    roll_seg.axis = "roll"
    roll = pipeline.identify_segment(roll_seg, servo)
    first = airframe_out.airframe_text(airframe_text(None), "shipped:joker3", {"pitch": pitch}, forced=[])
    second = airframe_out.airframe_text(first, "heli_id.toml", {"roll": roll}, forced=[])
    af = airframe_out.check_airframe(second, "two.toml")
    assert af.axis("pitch").wn == pytest.approx(pitch.fit.value("natural_frequency_rad_s"), rel=1e-5)
    assert af.axis("roll").wn == pytest.approx(roll.fit.value("natural_frequency_rad_s"), rel=1e-5)
    lines = second.splitlines()
    assert lines.count("[identification]") == 1 and lines.count("[identification.pitch]") == 1
    assert "[identification.roll]" in second
    from fcsitl.errors import AirframeError
    from fcsitl.inputs import parse_toml

    ident = parse_toml(second, "two.toml", what="airframe", error=AirframeError)["identification"]
    assert set(ident) >= {"pitch", "roll"} and ident["pitch"]["natural_frequency_rad_s"]["ci95"][0] > 0


# ------------------------------------------------------------------ readers
def test_unknown_format_and_missing_files(tmp_path):
    bad = tmp_path / "x.log"
    bad.write_bytes(b"hello world, not a log\n")
    with pytest.raises(readers.IdentifyError, match="unknown log format"):
        readers.read(bad)
    with pytest.raises(readers.IdentifyError, match="no such file"):
        readers.read(tmp_path / "nope.bin")
    with pytest.raises(readers.IdentifyError, match="no hil.tlog"):
        readers.read(tmp_path)


def _dataflash(path, seg, *, sweep=True):
    from firmware_model import dataflash as df

    w = df.DataFlashWriter(str(path))
    for f in df.STANDARD_FORMATS:
        if not w.defined(f.name):
            w.define(f)
    t_us = np.round(seg.t * 1e6).astype(np.int64) + 1_000_000
    if sweep:
        w.write_numbers("SIDS", int(t_us[0]), 8, 10.0, 0.3, 12.0, 2.0, 2 / 0.3, 40.0, 1.0)
    for k in range(len(t_us)):
        y = math.degrees(seg.y[k])
        w.write_numbers("RATE", int(t_us[k]), 0, 0, 0, 0, y, float(seg.u[k]), 0, 0, 0, 0, 0, 0, 0)
        if sweep:
            w.write_numbers("SIDD", int(t_us[k]), seg.t[k], float(seg.r[k]), 1.0, 0.0, y, 0.0, 0.0, 0.0, 0.0)
    w.close()


def test_dataflash_sweep_identified(tmp_path):
    seg = closed_loop()
    path = tmp_path / "00000042.BIN"
    _dataflash(path, seg)
    (got,) = readers.read(path)
    assert (got.axis, got.injection, got.f_band) == ("pitch", "rate", (0.30000001192092896, 12.0))
    np.testing.assert_allclose(got.u, seg.u, atol=1e-6)
    np.testing.assert_allclose(got.y, seg.y, atol=1e-6)
    res = pipeline.identify_segment(got, Servo("first_order", bandwidth_rad_s=SERVO_BW))
    _within({n: res.fit.value(n) for n in res.fit.names}, TRUTH)
    nosweep = tmp_path / "flight.bin"
    _dataflash(nosweep, seg, sweep=False)
    with pytest.raises(readers.IdentifyError, match="no sweep"):
        readers.read(nosweep)
    cut = tmp_path / "cut.bin"
    cut.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(readers.IdentifyError):
        readers.read(cut)


def _ulog_writer():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "ulog_write", Path(__file__).resolve().parents[1] / "tools" / "ulog_write.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.write_ulog


def test_ulog_sweep_identified(tmp_path):
    """PX4 logs no injected signal: the rate setpoint is the loop's external input."""
    seg = closed_loop()
    t_us = np.round(seg.t * 1e6).astype(np.int64) + 5_000_000
    z = np.zeros_like(seg.t)
    path = tmp_path / "log.ulg"
    _ulog_writer()(
        path,
        {
            "vehicle_rates_setpoint": (t_us, {"roll": z, "pitch": seg.r, "yaw": z}),
            "vehicle_angular_velocity": (t_us, {"xyz[0]": z, "xyz[1]": seg.y, "xyz[2]": z}),
            "vehicle_torque_setpoint": (t_us, {"xyz[0]": z, "xyz[1]": seg.u, "xyz[2]": z}),
        },
    )
    assert readers.detect(path) == "ulog"
    (got,) = readers.read(path)
    assert got.axis == "pitch" and got.injection == "setpoint" and got.duration_s > 35
    res = pipeline.identify_segment(got, Servo("first_order", bandwidth_rad_s=SERVO_BW))
    _within({n: res.fit.value(n) for n in res.fit.names}, TRUTH)
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(path.read_bytes()[:3000])
    with pytest.raises(readers.IdentifyError, match="cut.ulg"):
        readers.read(cut)


def test_cli_guidelines_refuse_unless_forced(tmp_path, capsys):
    """A fitted servo lag against the delay: the delay's Cramer-Rao bound is beyond 20 %, so
    -o writes nothing (exit 2, one line) unless --force, and then the file says forced."""
    from fcsitl.cli.main import main

    log = tmp_path / "00000001.BIN"
    _dataflash(log, closed_loop())
    out = tmp_path / "id.toml"
    code = main(["identify", str(log), "--servo", "fit", "-o", str(out), "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists() and len(err.splitlines()) == 1
    assert "outside the guidelines" in err and "delay_s: Cramer-Rao bound" in err
    code = main(["identify", str(log), "--servo", "fit", "-o", str(out), "-q", "--force", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["acceptable"] is False and rep["output"] == str(out)
    text = out.read_text()
    assert "forced = true" in text and load_airframe(out).axis("pitch").servo_bandwidth == pytest.approx(
        rep["axes"]["pitch"]["servo_bandwidth_rad_s"]["value"], rel=1e-5
    )
    code = main(["identify", str(tmp_path / "missing.ulg"), "-q"])
    assert code == 2 and "no such file" in capsys.readouterr().err


# ------------------------------------------------------------------ flown
@pytest.mark.slow
def test_sitl_sweep_identified_end_to_end(tmp_path):
    """fcsitl sitl flies the sweep (joker3, pitch: wn 11 rad/s, zeta 0.2, K 1, 60 rad/s servo,
    no delay), fcsitl identify writes an airframe that loads."""
    scn = tmp_path / "sweep.toml"
    scn.write_text(SWEEP + "\n[noise]\ngyro_std_rad_s = 0.005\n")
    run = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "fcsitl", "sitl", "--scenario", str(scn), "--out", str(run), "--figures", "none", "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    out = tmp_path / "id.toml"
    r = subprocess.run(
        [sys.executable, "-m", "fcsitl", "identify", str(run), "--axis", "pitch", "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)["axes"]["pitch"]
    _within(
        {k: rep[k]["value"] for k in TRUTH},
        {**TRUTH, "natural_frequency_rad_s": 11.0, "damping": 0.2, "dc_gain": 1.0, "delay_s": 0.0},
    )
    assert load_airframe(out).axis("pitch").wn == pytest.approx(rep["natural_frequency_rad_s"]["value"], rel=1e-5)
    # a log without a sweep: one line, exit 2, nothing written
    r = subprocess.run(
        [sys.executable, "-m", "fcsitl", "identify", str(run), "--axis", "roll", "-o", str(tmp_path / "no.toml"), "-q"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "no sweep of roll" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "no.toml").exists()


@pytest.mark.slow
def test_batch_sweeps_cover_the_truth():
    """The CI-sized coverage check of tools/identify_accuracy.py: 12 seeded sweeps of heli_a
    (pitch wn 14 rad/s, zeta 0.3, K 1.3, 45 rad/s servo, 6 ms delay, gyro noise 0.01 rad/s,
    turbulence 0.02 rad/s) flown in the batch simulator with a PI rate loop; each parameter's
    95 % interval must hold the truth in at least 10 of the 12 (fixed seeds: deterministic)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "identify_accuracy", Path(__file__).resolve().parents[1] / "tools" / "identify_accuracy.py"
    )
    ia = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ia)
    r = ia.run_case("heli_a", 12, 30.0)
    assert r["failed"] == 0
    for name, p in r["params"].items():
        assert p["coverage"] >= 10 / 12, (name, p)
        assert abs(p["median_error"]) <= ia.TOL[name][1], (name, p)
