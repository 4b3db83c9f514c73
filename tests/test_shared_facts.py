"""Facts of the host tools that have one owner (issue 12 §2): each is defined once and imported."""

import re
import tomllib
from pathlib import Path

import pytest

import fcsitl
from fcsitl.cli.main import build_parser
from fcsitl.design.methods import THESIS_METHODS
from fcsitl.design.pipeline import METHODS, SHIPPED_METHODS

ROOT = Path(__file__).resolve().parent.parent


def test_version_is_the_one_in_pyproject():
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert fcsitl.__version__ == version


def test_the_commands_offer_the_one_method_list():
    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "command").choices
    design_method = next(a for a in sub["design"]._actions if a.dest == "method")
    assert tuple(design_method.choices) == METHODS
    reproduce_methods = next(a for a in sub["reproduce"]._actions if a.dest == "methods")
    # reproduce: the thesis's methods (METHODS adds the PID baselines, which have no thesis numbers)
    assert reproduce_methods.default.split(",") == list(THESIS_METHODS)
    assert METHODS == (*THESIS_METHODS, "pid")
    assert set(SHIPPED_METHODS) < set(METHODS) and "mu" not in SHIPPED_METHODS


def test_sitl_refuses_can_options_by_the_shared_rules(tmp_path):
    from fcsitl.sitl.run import SitlError, SitlOptions, run_sitl

    out = tmp_path / "never"
    cases = [
        (dict(can_drop_every=3), "--can-drop-every: the --can-* options need --actuator-bus can"),
        (dict(actuator_bus="can", can_drop_status_every=2), "--can-drop-status-every must be 0 or >= 3"),
        (dict(actuator_bus="can", can_status_timeout_s=0.0), "--can-status-timeout must be > 0"),
        (dict(actuator_bus="can", can_bus="udp_multicast::99999"), "--can-bus: port in"),
        (dict(actuator_bus="serial"), "--actuator-bus must be mavlink or can"),
    ]
    for kw, msg in cases:
        with pytest.raises(SitlError, match=re.escape(msg)):
            run_sitl(SitlOptions(out=str(out), progress=False, **kw))
    assert not out.exists()  # refused before anything was made


def test_plant_refuses_can_options_by_the_shared_rules(capsys):
    from fcsitl.plant.app import main

    assert main(["--actuator-bus", "can", "--can-drop-every", "2"]) == 2
    assert "--can-drop-every must be 0 or >= 3" in capsys.readouterr().err
    assert main(["--actuator-bus", "can", "--can-bus", "udp_multicast:239.1.2.3:0"]) == 2
    assert "--can-bus: port in" in capsys.readouterr().err


def test_coefficient_file_rate_check_is_the_firmware_one(tmp_path):
    import firmware_model.coeffs as schema
    from fcsitl.design.cache import default_coefficient_files
    from fcsitl.sitl.run import SitlError, SitlOptions, run_sitl

    files = default_coefficient_files(tmp_path / "c", rate_hz=400.0, method="di")
    stamp = {a: p.stat().st_mtime_ns for a, p in files.items()}
    # the design cache reuses a file whose rate equals within the firmware's relative tolerance ...
    again = default_coefficient_files(tmp_path / "c", rate_hz=400.0 * (1 + 0.5 * schema.RATE_RTOL), method="di")
    assert {a: p.stat().st_mtime_ns for a, p in again.items()} == stamp
    # ... and the SITL refuses a file made for another rate than the airframe's loop rate (400 Hz)
    slow = default_coefficient_files(tmp_path / "s", rate_hz=200.0, method="di")
    with pytest.raises(SitlError, match="is designed for 200 Hz but the airframe's loop rate is 400 Hz"):
        run_sitl(SitlOptions(coeffs=[str(slow["pitch"])], out=str(tmp_path / "run"), progress=False))
