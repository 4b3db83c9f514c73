"""Start-up: each command and process imports only what it uses (issue 13 §3).

Structural checks, not timings (tools/bench_startup.py measures the time): a fresh interpreter
runs the start-up path and reports which packages it loaded.
"""

import json
import subprocess
import sys

import pytest

DESIGN_STACK = ("control", "slycot", "scipy.signal", "matplotlib")


def loaded_after(code: str, *prefixes: str) -> list[str]:
    """The modules among ``prefixes`` (and their submodules) a fresh interpreter has after ``code``."""
    probe = (
        code
        + "\nimport json, sys\n"
        + f"want = {list(prefixes)!r}\n"
        + "print(json.dumps(sorted(m for m in sys.modules if any(m == p or m.startswith(p + '.') for p in want))))\n"
    )
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_fcsitl_help_imports_no_numeric_library():
    code = "import contextlib, io\nfrom fcsitl.cli.main import main\nwith contextlib.redirect_stdout(io.StringIO()):\n    assert main([]) == 2\n"
    assert loaded_after(code, "numpy", "pymavlink", "firmware_model.coeffs", *DESIGN_STACK) == []


@pytest.mark.parametrize(
    "command", ["design", "analyze", "reproduce", "reduce", "sitl", "campaign", "export", "keygen"]
)
def test_command_help_imports_no_design_stack(command):
    code = (
        "import contextlib, io\nfrom fcsitl.cli.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        f"        main([{command!r}, '--help'])\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0\n"
    )
    assert loaded_after(code, "numpy", *DESIGN_STACK) == []


def test_every_command_module_has_a_summary():
    """A command module without SUMMARY would be imported and registered in full at every start."""
    from fcsitl.cli import main as cli

    mods = dict(cli.command_modules())
    assert set(mods) == set(cli.COMMANDS)
    assert all(isinstance(getattr(m, "SUMMARY", None), str) and m.SUMMARY for m in mods.values())


def test_help_lists_every_command_with_its_summary():
    from fcsitl.cli import main as cli

    r = subprocess.run([sys.executable, "-m", "fcsitl", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for name, mod in cli.command_modules():
        assert name in r.stdout and mod.SUMMARY[:40] in " ".join(r.stdout.split())


def test_plant_process_start_imports_no_python_control_scipy_or_design_code():
    code = (
        "from fcsitl.airframe import load_airframe\n"
        "from fcsitl.scenario import load_scenario\n"
        "from fcsitl.plant import app, sim, core\n"
        "from fcsitl.plant.model import build_plant\n"
        "for name in ('default', 'perturbed', 'gusts', 'attitude'):\n"
        "    build_plant(load_airframe(), load_scenario(name))\n"
    )
    # scipy too: the plant's matrix exponential is numpy's (fcsitl.plant.matexp)
    assert loaded_after(code, "fcsitl.design", "fcsitl.analysis", "scipy", *DESIGN_STACK) == []


def test_firmware_process_start_imports_no_python_control_or_scipy():
    code = "import firmware_model.__main__, firmware_model.runtime\n"
    assert loaded_after(code, "fcsitl", "scipy", *DESIGN_STACK) == []


@pytest.mark.slow
def test_sitl_orchestrator_with_cached_defaults_imports_no_design_code(tmp_path, monkeypatch):
    """With the default controllers in the design cache, the orchestrator's preparation (airframe,
    scenario, default controllers, run-time modules) loads neither python-control nor design code."""
    from fcsitl.design.cache import default_coefficient_files

    cache = tmp_path / "cache"
    monkeypatch.setenv("FCSITL_CACHE_DIR", str(cache))
    default_coefficient_files(tmp_path / "fill")  # fills the cache (designs here, in this process)
    code = (
        "from fcsitl.airframe import load_airframe\n"
        "from fcsitl.scenario import load_scenario\n"
        "from fcsitl.sitl import run, metrics\n"
        "from fcsitl.design.cache import default_coefficient_files\n"
        "from fcsitl.plant.core import read_csv\n"
        "load_scenario('default')\n"
        f"files = default_coefficient_files({str(tmp_path / 'run')!r}, airframe=load_airframe())\n"
        "assert sorted(files) == ['pitch', 'roll']\n"
    )
    assert loaded_after(code, "fcsitl.design.pipeline", "fcsitl.models.uncertain", *DESIGN_STACK) == []
