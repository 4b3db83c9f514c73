"""Every bad input file is refused in one line (issue 14 §5).

A table of bad files (generic ones of every kind: a symlink to /dev/zero, a FIFO, a directory,
a file over the size limit, non-UTF-8, UTF-16, 200 000-deep nesting; and per kind: wrong types,
NaN, too many states, overflowing amplitudes, a singular loop rate, noise the firmware would
reject, ...) is run through every command that reads that kind of file. Each run must exit 2
with exactly one line on stderr that names the file (and the key, where there is one), print
no traceback and create no output folder. The commands are called in-process (their ``main``)
except for a few subprocess runs where the process boundary matters.
"""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from fcsitl import inputs
from fcsitl.cli.main import main as fcsitl_main
from firmware_model import coeffs, commander
from firmware_model import params as fw_params
from firmware_model.testing import pi_doc

DATA = Path(__file__).resolve().parents[1] / "fcsitl" / "data"
AIRFRAME = (DATA / "joker3.toml").read_text()
SCENARIO = """\
[scenario]
name = "bad"
duration_s = 1.0

[noise]
gyro_std_rad_s = 0.0

[[events]]
time_s = 0.1
axis = "pitch"
kind = "step"
amplitude = 0.1
"""
CAMPAIGN = """\
[campaign]
name = "bad"
flights = 4
"""

# ---------------------------------------------------------------------------------- documents


def coeff_doc(axis: str = "pitch") -> dict:
    """A valid coefficient document (unfinalized): a PI rate controller for the shipped airframe."""
    d = pi_doc(axis=axis)
    d.pop("sha256")
    d["airframe"] = "joker3"
    d["method"] = "hinf"
    d["continuous"] = {"A": [[0.0]], "B": [[1.0]], "C": [[2.0]], "D": [[0.5]]}
    d["provenance"] = {"airframe_source": "shipped:joker3"}
    return d


def coeff_text(mutate: Callable[[dict], None] | None = None, *, rehash: bool = True) -> str:
    d = coeff_doc()
    if mutate:
        mutate(d)
    if rehash:
        return json.dumps(coeffs.finalize(d))
    return json.dumps(d)


def _nan_matrix() -> str:
    d = coeffs.finalize(coeff_doc())
    d["discrete"]["A"][0][0] = math.nan  # the hash was taken before: the file is otherwise intact
    return json.dumps(d, allow_nan=True)


def _order(n: int) -> Callable[[dict], None]:
    def mutate(d: dict) -> None:
        d["discrete"].update(A=[[0] * n for _ in range(n)], B=[[0]] * n, C=[[0] * n])
        d["anti_windup"] = {"L": [[0]] * n}

    return mutate


def _set(path: str, value) -> Callable[[dict], None]:
    def mutate(d: dict) -> None:
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[keys[-1]] = value

    return mutate


def _toml(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# ---------------------------------------------------------------------------------- the table


def _nest(head: str, opening: str, closing: str, tail: str, limit: int) -> str:
    """200 000 levels of nesting, or as many as the kind's size limit allows."""
    n = min(200_000, (limit - 100) // (len(opening) + len(closing)))
    return head + opening * n + closing * n + tail


#: kind -> (file suffix, valid text, size limit [bytes], deeply nested text within the limit)
KINDS = {
    "coeffs": (".json", coeff_text(), coeffs.MAX_FILE_BYTES, _nest('{"a": ', "[", "]", "}", coeffs.MAX_FILE_BYTES)),
    "params": (
        ".json",
        '{"params": {}}',
        fw_params.MAX_FILE_BYTES,
        _nest('{"params": ', "[", "]", "}", fw_params.MAX_FILE_BYTES),
    ),
    "airframe": (".toml", AIRFRAME, inputs.MAX_TOML_BYTES, _nest("a = ", "[", "]", "\n", inputs.MAX_TOML_BYTES)),
    "scenario": (".toml", SCENARIO, inputs.MAX_TOML_BYTES, _nest("a = ", "[", "]", "\n", inputs.MAX_TOML_BYTES)),
    "campaign": (".toml", CAMPAIGN, inputs.MAX_TOML_BYTES, _nest("a = ", "{b = ", "}", "\n", inputs.MAX_TOML_BYTES)),
}

#: generic cases: name -> (how to make the file from (path, kind), what the message says)
GENERIC: dict[str, tuple[Callable[[Path, str], None], str]] = {
    "symlink_to_dev_zero": (lambda p, k: os.symlink("/dev/zero", p), "character device"),
    "fifo": (lambda p, k: os.mkfifo(p), "FIFO"),
    "directory": (lambda p, k: p.mkdir(), "directory"),
    "over_size_limit": (lambda p, k: _sparse(p, KINDS[k][2] + 1), "larger than the limit"),
    "not_utf8": (lambda p, k: p.write_bytes(b"\xe9\xe9" + KINDS[k][1].encode()), "not UTF-8"),
    "utf16_with_bom": (lambda p, k: p.write_bytes(KINDS[k][1].encode("utf-16")), "UTF-16"),
    "nesting_very_deep": (lambda p, k: p.write_text(KINDS[k][3]), "nested deeper than"),
    "nesting_33_deep": (lambda p, k: p.write_text(_deep(k, 33)), "nested deeper than 32"),
}


def _sparse(p: Path, size: int) -> None:
    with open(p, "wb") as f:
        f.truncate(size)


def _deep(kind: str, depth: int) -> str:
    if KINDS[kind][0] == ".json":
        return '{"a": ' + "[" * (depth - 1) + "]" * (depth - 1) + "}"
    return "a = " + "[" * (depth - 1) + "]" * (depth - 1) + "\n"


#: content cases per kind: name -> (file text, a key or phrase the message must contain)
SPECIFIC: dict[str, dict[str, tuple[str, str]]] = {
    "coeffs": {
        "sample_rate_hz_true": (coeff_text(_set("sample_rate_hz", True)), "sample_rate_hz"),
        "matrix_number_as_string": (coeff_text(_set("discrete.D", [["0.5"]])), "discrete.D[0][0]"),
        "matrix_boolean": (coeff_text(_set("discrete.B", [[True]])), "discrete.B[0][0]"),
        "continuous_number_as_string": (coeff_text(_set("continuous.A", [["0"]])), "continuous.A[0][0]"),
        "dt_as_string": (coeff_text(_set("discrete.dt", "0.0025")), "discrete.dt"),
        "actuator_min_as_string": (coeff_text(_set("actuator.min", "-1")), "actuator"),
        "anti_windup_5": (coeff_text(_set("anti_windup", 5)), "anti_windup"),
        "input_name_as_list": (coeff_text(_set("inputs.0.name", ["rate_error"])), "inputs[0].name"),
        "nan_in_matrix": (_nan_matrix(), "discrete.A[0][0]"),
        "order_above_maximum": (coeff_text(_order(coeffs.MAX_ORDER + 1)), f"at most {coeffs.MAX_ORDER} states"),
        "sample_rate_1e9": (
            coeff_text(lambda d: (d.update(sample_rate_hz=1e9), d["discrete"].update(dt=1e-9))),
            "sample_rate_hz",
        ),
        "integer_of_5000_digits": (coeff_text().replace('"schema_version": 1', '"schema_version": 1' + "0" * 5000), ""),
    },
    "params": {
        "value_as_string": ('{"params": {"SP_RATE_MAX": "2.0"}}', "params.SP_RATE_MAX"),
        "value_true": ('{"params": {"SP_RATE_MAX": true}}', "params.SP_RATE_MAX"),
        "value_nan": ('{"params": {"SP_RATE_MAX": NaN}}', "params.SP_RATE_MAX"),
        "not_an_object": ("[1, 2]", "params"),
    },
    "airframe": {
        "loop_rate_1e9": (_toml(AIRFRAME, "loop_rate_hz = 400.0", "loop_rate_hz = 1e9"), "airframe.loop_rate_hz"),
        "loop_rate_true": (_toml(AIRFRAME, "loop_rate_hz = 400.0", "loop_rate_hz = true"), "airframe.loop_rate_hz"),
        "number_as_string": (
            _toml(AIRFRAME, "natural_frequency_rad_s = 11.0", 'natural_frequency_rad_s = "11.0"'),
            "axes.pitch.natural_frequency_rad_s",
        ),
        "nan_in_weight": (_toml(AIRFRAME, "wp = { gain = 0.95,", "wp = { gain = nan,"), "axes.pitch.weights.wp.gain"),
        "input_name_as_list": (_toml(AIRFRAME, 'input = "delta_e"', 'input = ["delta_e"]'), "axes.pitch.input"),
        "axes_not_a_table": (_toml(AIRFRAME, "[airframe]\n", "axes = 5\n[airframe]\n").split("[axes.")[0], "axes"),
    },
    "scenario": {
        "amplitude_1e300": (_toml(SCENARIO, "amplitude = 0.1", "amplitude = 1e300"), "events[0].amplitude"),
        "disturbance_1e300": (
            _toml(SCENARIO, 'kind = "step"\namplitude = 0.1', 'kind = "disturbance_step"\namplitude = -1e300'),
            "events[0].amplitude",
        ),
        "gyro_noise_1e6": (_toml(SCENARIO, "gyro_std_rad_s = 0.0", "gyro_std_rad_s = 1e6"), "noise.gyro_std_rad_s"),
        "gyro_bias_beyond_range": (
            _toml(SCENARIO, "gyro_std_rad_s = 0.0", "gyro_bias_rad_s = 40.0"),
            "noise.gyro_bias_rad_s",
        ),
        "unit_as_list": (_toml(SCENARIO, "amplitude = 0.1", 'amplitude = 0.1\nunit = ["rad/s"]'), "events[0].unit"),
        "duration_as_string": (_toml(SCENARIO, "duration_s = 1.0", 'duration_s = "1.0"'), "scenario.duration_s"),
        "mode_as_table": (_toml(SCENARIO, "duration_s = 1.0", "duration_s = 1.0\nmode = {a = 1}"), "scenario.mode"),
        "bias_true": (_toml(SCENARIO, "gyro_std_rad_s = 0.0", "gyro_bias_rad_s = true"), "noise.gyro_bias_rad_s"),
    },
    "campaign": {
        "flights_true": (_toml(CAMPAIGN, "flights = 4", "flights = true"), "campaign.flights"),
        "flights_as_string": (_toml(CAMPAIGN, "flights = 4", 'flights = "4"'), "campaign.flights"),
        "name_as_list": (_toml(CAMPAIGN, 'name = "bad"', 'name = ["bad"]'), "campaign.name"),
        "scenario_as_number": (CAMPAIGN + "scenario = 5\n", "campaign.scenario"),
        "nan_range": (CAMPAIGN + "[parameters]\ndelay_s = [0.0, nan]\n", "parameters.delay_s"),
    },
}

CASES = [(k, name, None) for k in KINDS for name in GENERIC] + [
    (k, name, spec) for k, table in SPECIFIC.items() for name, spec in table.items()
]


# ---------------------------------------------------------------------------------- the commands


@pytest.fixture
def keep_signals():
    """The firmware's main installs SIGINT/SIGTERM handlers: give pytest its own back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> dict[str, Path]:
    """Valid files of every kind (the other inputs of a command given one bad file)."""
    d = tmp_path_factory.mktemp("good")
    out = {}
    for axis in ("pitch", "roll"):
        out[f"coeffs_{axis}"] = d / f"{axis}.json"
        out[f"coeffs_{axis}"].write_text(json.dumps(coeffs.finalize(coeff_doc(axis))))
    out["scenario"] = d / "scenario.toml"
    out["scenario"].write_text(SCENARIO)
    return out


def _fcsitl(*argv: str) -> int:
    return fcsitl_main(list(argv))


def _plant_module(*argv: str) -> int:
    from fcsitl.plant.app import main

    return main(list(argv))


def _firmware(*argv: str) -> int:
    from firmware_model.__main__ import main

    return main(list(argv))


def _campaign_file(tmp: Path, key: str, bad: Path) -> Path:
    """A campaign file whose airframe or scenario is the bad file."""
    f = tmp / "camp.toml"
    f.write_text(f'[campaign]\nname = "c"\nflights = 4\n{key} = "{bad}"\n\n[controllers]\np = "di"\n')
    return f


#: kind -> command name -> argv builder (bad file, output folder, good files, tmp) -> (runner, argv)
COMMANDS: dict[str, dict[str, Callable]] = {
    "coeffs": {
        "analyze": lambda f, o, g, t: (_fcsitl, ["analyze", str(f), "--plots", str(o), "--no-robust", "-q"]),
        "reduce": lambda f, o, g, t: (_fcsitl, ["reduce", str(f), "--order", "1", "-o", str(o / "r.json")]),
        "export": lambda f, o, g, t: (_fcsitl, ["export", str(f), "-o", str(o)]),
        "sitl": lambda f, o, g, t: (_fcsitl, ["sitl", "--coeffs", f"{f},{g['coeffs_roll']}", "--out", str(o)]),
        "campaign": lambda f, o, g, t: (
            _fcsitl,
            ["campaign", "--controllers", f"{f},{g['coeffs_roll']}", "--out", str(o), "-q", "--no-replay"],
        ),
        "firmware": lambda f, o, g, t: (_firmware, ["--coeffs", str(f), "--stats-file", str(o / "s.json")]),
    },
    "params": {
        "firmware": lambda f, o, g, t: (
            _firmware,
            ["--coeffs", str(g["coeffs_pitch"]), "--params", str(f), "--stats-file", str(o / "s.json")],
        ),
    },
    "airframe": {
        "design": lambda f, o, g, t: (
            _fcsitl,
            ["design", "--method", "di", "--axis", "pitch", "--airframe", str(f), "-o", str(o / "x.json")],
        ),
        "analyze": lambda f, o, g, t: (
            _fcsitl,
            ["analyze", str(g["coeffs_pitch"]), "--airframe", str(f), "--plots", str(o)],
        ),
        "reduce": lambda f, o, g, t: (
            _fcsitl,
            ["reduce", str(g["coeffs_pitch"]), "--order", "1", "--airframe", str(f), "-o", str(o / "r.json")],
        ),
        "sitl": lambda f, o, g, t: (_fcsitl, ["sitl", "--airframe", str(f), "--out", str(o)]),
        "plant": lambda f, o, g, t: (_fcsitl, ["plant", "--airframe", str(f), "--out", str(o)]),
        "plant_module": lambda f, o, g, t: (_plant_module, ["--airframe", str(f), "--out", str(o)]),
        "campaign": lambda f, o, g, t: (_fcsitl, ["campaign", str(_campaign_file(t, "airframe", f)), "--out", str(o)]),
    },
    "scenario": {
        "analyze": lambda f, o, g, t: (
            _fcsitl,
            ["analyze", str(g["coeffs_pitch"]), "--scenario", str(f), "--plots", str(o), "--no-robust", "-q"],
        ),
        "sitl": lambda f, o, g, t: (_fcsitl, ["sitl", "--scenario", str(f), "--out", str(o)]),
        "plant": lambda f, o, g, t: (_fcsitl, ["plant", "--scenario", str(f), "--out", str(o)]),
        "plant_module": lambda f, o, g, t: (_plant_module, ["--scenario", str(f), "--out", str(o)]),
        "campaign": lambda f, o, g, t: (_fcsitl, ["campaign", str(_campaign_file(t, "scenario", f)), "--out", str(o)]),
    },
    "campaign": {
        "campaign": lambda f, o, g, t: (_fcsitl, ["campaign", str(f), "--out", str(o), "-q"]),
    },
}

RUNS = [
    pytest.param(kind, name, spec, cmd, id=f"{kind}-{name}-{cmd}")
    for kind, name, spec in CASES
    for cmd in COMMANDS[kind]
]


def _make(kind: str, name: str, spec, tmp: Path) -> tuple[Path, str]:
    path = tmp / f"bad_{kind}{KINDS[kind][0]}"
    if spec is None:
        make, needle = GENERIC[name]
        make(path, kind)
    else:
        text, needle = spec
        path.write_text(text)
    return path, needle


def _check_refusal(code, err: str, path: Path, needle: str, out: Path) -> None:
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert str(path) in err, err
    assert needle in err, err
    assert not out.exists(), f"{out} was created"


@pytest.mark.parametrize("kind,name,spec,cmd", RUNS)
def test_bad_file_is_refused_in_one_line(kind, name, spec, cmd, tmp_path, capsys, keep_signals, good, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default output folder would appear here
    path, needle = _make(kind, name, spec, tmp_path)
    out = tmp_path / "out"
    runner, argv = COMMANDS[kind][cmd](path, out, good, tmp_path)
    capsys.readouterr()
    code = runner(*argv)
    _check_refusal(code, capsys.readouterr().err, path, needle, out)
    assert not (tmp_path / "runs").exists()


# ---------------------------------------------------------------------------------- coefficient-file cases of analyze


def _two_inputs(d: dict) -> None:
    d["discrete"].update(B=[[0.0025, -0.0025]], D=[[0.5, -0.5]])
    d["continuous"].update(B=[[1.0, -1.0]], D=[[0.5, -0.5]])


ANALYZE_ONLY = {
    # [rate_cmd, rate] is the two_dof form (issue 20), analysed; a layout of no known form is not
    "two_input_rate_controller": (
        coeff_text(lambda d: (d.update(inputs=[{"name": "rate_error"}, {"name": "rate"}]), _two_inputs(d))),
        "inputs",
    ),
    "airframe_source_dev_zero": (
        coeff_text(_set("provenance", {"airframe_source": "/dev/zero"})),
        "/dev/zero: airframe file is a character device",
    ),
    "airframe_source_fifo": (None, "is a FIFO"),
    "airframe_source_as_list": (coeff_text(_set("provenance", {"airframe_source": ["a"]})), "airframe_source"),
}


@pytest.mark.parametrize("cmd", ["analyze", "reduce"])
@pytest.mark.parametrize("name", ANALYZE_ONLY)
def test_analyze_refuses_what_it_cannot_analyze(name, cmd, tmp_path, capsys, good):
    text, needle = ANALYZE_ONLY[name]
    if text is None:  # the airframe source is a FIFO next to the file
        fifo = tmp_path / "af.toml"
        os.mkfifo(fifo)
        text = coeff_text(_set("provenance", {"airframe_source": str(fifo)}))
    path = tmp_path / "c.json"
    path.write_text(text)
    out = tmp_path / "out"
    argv = ["analyze", str(path), "--plots", str(out), "-q"]
    if cmd == "reduce":
        argv = ["reduce", str(path), "--order", "1", "-o", str(out / "r.json")]
    capsys.readouterr()
    code = fcsitl_main(argv)
    _check_refusal(code, capsys.readouterr().err, path, needle, out)


# ---------------------------------------------------------------------------------- across the process boundary


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=cwd, env=env)


@pytest.mark.parametrize(
    "kind,argv",
    [
        pytest.param("coeffs", ["-m", "fcsitl", "analyze", "{f}", "--plots", "{o}"], marks=pytest.mark.slow),
        ("coeffs", ["-m", "firmware_model", "--coeffs", "{f}", "--stats-file", "{o}/s.json"]),
        ("scenario", ["-m", "fcsitl.plant", "--scenario", "{f}", "--out", "{o}"]),
    ],
    ids=["analyze", "firmware", "plant"],
)
def test_deep_nesting_refused_by_the_process(kind, argv, tmp_path):
    """A RecursionError would print its traceback at the interpreter level: not here."""
    path, needle = _make(kind, "nesting_very_deep", None, tmp_path)
    out = tmp_path / "out"
    r = _run([sys.executable, *(a.format(f=path, o=out) for a in argv)], tmp_path)
    _check_refusal(r.returncode, r.stderr, path, needle, out)


@pytest.mark.parametrize("cmd", ["sitl", "plant_module"])
def test_sensor_noise_the_firmware_rejects_is_refused_before_arming(cmd, tmp_path, capsys, good):
    """Gyro noise of 1e6 rad/s fails every sample's validation: refused before any process or
    socket starts, saying so (it was 'arming timed out' after the start-up)."""
    path, needle = _make("scenario", "gyro_noise_1e6", SPECIFIC["scenario"]["gyro_noise_1e6"], tmp_path)
    out = tmp_path / "out"
    runner, argv = COMMANDS["scenario"][cmd](path, out, good, tmp_path)
    capsys.readouterr()
    code = runner(*argv)
    err = capsys.readouterr().err
    _check_refusal(code, err, path, needle, out)
    assert "validation limit +-35 rad/s" in err and "never arm" in err


# ---------------------------------------------------------------------------------- the step budget


class FakeClock:
    """A clock that advances by ``step`` [s] between two readings (a controller step "takes" it)."""

    def __init__(self, step: float) -> None:
        self.step = step
        self.t = 0.0
        self.calls = 0

    def __call__(self) -> float:
        self.calls += 1
        if self.calls % 2 == 0:
            self.t += self.step
        return self.t


def test_firmware_refuses_to_start_a_controller_whose_step_overruns(tmp_path, capsys, keep_signals, monkeypatch):
    """Timed at 2 ms per step, a controller overruns half the 2.5 ms period at 400 Hz: exit 2."""
    monkeypatch.setattr(commander, "STEP_CLOCK", FakeClock(2e-3))
    f = tmp_path / "c.json"
    f.write_text(json.dumps(coeffs.finalize(coeff_doc())))
    capsys.readouterr()
    code = _firmware("--coeffs", str(f), "--stats-file", str(tmp_path / "s.json"))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert str(f) in err and "2000 us" in err and "50% of the 2500 us loop period" in err
    assert not (tmp_path / "s.json").exists()


def test_firmware_refuses_to_switch_to_a_controller_whose_step_overruns(tmp_path, monkeypatch):
    clock = FakeClock(10e-6)
    monkeypatch.setattr(commander, "STEP_CLOCK", clock)
    files = []
    for i in range(2):
        f = tmp_path / f"p{i}.json"
        f.write_text(json.dumps(coeffs.finalize(coeff_doc())))
        files.append(str(f))
    from firmware_model.state import SensorState

    logged: list[tuple] = []
    cm = commander.Commander(
        files, state=SensorState(), log=lambda ev, **kv: logged.append((ev, kv)), notify=lambda sev, text: None
    )
    assert cm.step_s["pitch"] == pytest.approx(10e-6)
    clock.step = 1.3e-3  # the next file's step would take more than 1.25 ms (half of 2.5 ms)
    ok, msg = cm.set_param("CTRL_PITCH", 1)
    assert not ok and "file refused, old kept" in msg
    assert cm.active_index["pitch"] == 0 and cm.params.get("CTRL_PITCH") == 0
    refused = [kv for ev, kv in logged if ev == "reload_refused"]
    assert refused and "1300 us" in refused[0]["error"] and files[1] in refused[0]["error"]
    clock.step = 20e-6  # fast enough again: the switch goes through
    assert cm.set_param("CTRL_PITCH", 1) == (True, "")
    assert cm.active_index["pitch"] == 1 and cm.step_s["pitch"] == pytest.approx(20e-6)


# ---------------------------------------------------------------------------------- the rules themselves


def test_reader_refuses_before_reading_and_names_the_kind(tmp_path):
    from firmware_model.inputfile import InputFileError, read_text

    os.mkfifo(tmp_path / "fifo")  # opening a FIFO for reading would block until a writer comes
    for p, kind in (
        (tmp_path / "fifo", "a FIFO"),
        (Path("/dev/zero"), "a character device"),
        (tmp_path, "a directory"),
    ):
        with pytest.raises(InputFileError, match=kind):
            read_text(p, max_bytes=10)
    ok = tmp_path / "ok.txt"
    ok.write_bytes(b"\xef\xbb\xbfcaf\xc3\xa9")  # a UTF-8 byte-order mark is skipped
    assert read_text(ok, max_bytes=10) == "café"
    with pytest.raises(InputFileError, match="larger than the limit of 7 bytes"):
        read_text(ok, max_bytes=7)


def test_tree_check_names_the_first_bad_key_in_document_order():
    from firmware_model.inputfile import InputFileError, check_tree, first_non_finite

    doc = {"a": [1.0, {"b": [2.0, math.inf]}], "c": math.nan}
    assert first_non_finite(doc) == "a[1].b[1]"
    assert first_non_finite({"a": [1.0]}) is None
    with pytest.raises(InputFileError, match=r"'a\[1\].b\[1\]' is inf"):
        check_tree(doc, "f.json")
    deep: list = []
    node = deep
    for _ in range(40):
        node.append([])
        node = node[0]
    with pytest.raises(InputFileError, match="nested deeper than 32 levels"):
        check_tree({"x": deep}, "f.json")
    check_tree({"x": copy.deepcopy(deep)}, "f.json", max_depth=50)


def test_typed_checker_names_the_key_and_refuses_booleans_and_strings():
    from fcsitl.errors import FcsitlError

    tbl = {"n": True, "s": "1.5", "ok": 2, "l": ["a"]}
    for key in ("n", "s", "l"):
        with pytest.raises(FcsitlError, match=f"'t.{key}' must be a finite number"):
            inputs.number(tbl, key, f"t.{key}", error=FcsitlError)
    assert inputs.number(tbl, "ok", "t.ok", error=FcsitlError, hi=2) == 2.0
    with pytest.raises(FcsitlError, match="above its maximum"):
        inputs.number(tbl, "ok", "t.ok", error=FcsitlError, hi=1)
    with pytest.raises(FcsitlError, match="'t.l' must be one of a, b"):
        inputs.choice(tbl, "l", "t.l", ("a", "b"), error=FcsitlError)
    with pytest.raises(FcsitlError, match="missing key 't.x'"):
        inputs.string(tbl, "x", "t.x", error=FcsitlError)
    assert inputs.integer(tbl, "x", "t.x", error=FcsitlError, default=3) == 3
    with pytest.raises(FcsitlError, match="'t' must be a table"):
        inputs.boolean(5, "x", "t.x", error=FcsitlError)


def test_limits_are_documented():
    """The numbers in the docs are the code's (one source of truth: the docs quote them)."""
    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "coefficient-file.md").read_text()
    assert f"{coeffs.MAX_ORDER} states" in doc
    assert f"{coeffs.MAX_FILE_BYTES // 2**20} MiB" in doc
    assert f"{inputs.MAX_TOML_BYTES // 2**20} MiB" in doc
    assert f"{fw_params.MAX_FILE_BYTES // 2**10} KiB" in doc
    from firmware_model.inputfile import MAX_DEPTH

    assert f"{MAX_DEPTH} levels" in doc
    assert f"{coeffs.MAX_RATE_HZ:g} Hz" in doc.replace(",", "")
