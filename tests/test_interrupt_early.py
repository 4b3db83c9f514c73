"""^C at the instants issue 14 §4 named that tests/test_interrupt_sitl.py does not pin.

* while ``python -m fcsitl`` still imports: one line, no traceback from inside an import, exit
  130 (the issue: a KeyboardInterrupt traceback from inside an import). The SIGINT is raised
  inside the import of a named module (a ``sitecustomize`` of the test's puts an import hook in
  front that sends it when the module is looked up), not after a delay: the imports now end
  within ~0.2 s with a warm bytecode cache (~0.8 s cold), so a fixed delay hit the imports on one
  machine and the flight, or the end of the run, on another;
* just after the disarm: plant.csv complete with every row, plant_stats.json there, summary.json
  says interrupted (the issue: 6381 of 12 000 rows, no plant_stats.json, no summary.json).

SIGINT goes to the orchestrator's process group, as a terminal sends it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from test_interrupt_sitl import Watcher, check_folder, processes_using, sitl_inputs

from fcsitl.plant import protocol

pytestmark = pytest.mark.slow  # a few SITL starts


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return sitl_inputs(tmp_path_factory.mktemp("early"))


def start(coeffs, scn, out, env=None):
    argv = [sys.executable, "-m", "fcsitl", "sitl", "--coeffs", coeffs, "--scenario", str(scn)]
    argv += ["--out", str(out), "--figures", "none"]
    p = subprocess.Popen(
        argv,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    return p, Watcher(p)


def default_sigint():
    """SIGINT as a terminal's foreground job has it (a shell's background job inherits it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def no_processes_left(out):
    deadline = time.monotonic() + 30
    while processes_using(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    return processes_using(out) == []


#: a sitecustomize for the orchestrator: an import hook that sends the process SIGINT (what a
#: terminal's ^C does; before the children start the process group is the process alone) when the
#: module named in $SIGINT_AT_IMPORT is looked up, once
SIGINT_AT_IMPORT = """
import os, signal, sys

class _SigintAt:
    def find_spec(self, name, path=None, target=None):
        if name == os.environ.get("SIGINT_AT_IMPORT"):
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
        return None

sys.meta_path.insert(0, _SigintAt())
"""

#: modules the orchestrator imports, in import order (``python -X importtime -m fcsitl sitl``):
#: the CLI itself (before main() runs: caught in fcsitl/__main__.py), the sitl command's MAVLink
#: dialect, NumPy, and the SITL runner, the last of the phase
IMPORT_POINTS = ("fcsitl.cli.main", "pymavlink.dialects.v20.common", "numpy", "fcsitl.sitl.run")


@pytest.mark.parametrize("module", IMPORT_POINTS)
def test_ctrl_c_while_importing_is_one_line_without_a_traceback(tmp_path, setup, module):
    coeffs, scn = setup
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(SIGINT_AT_IMPORT)
    path = os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])])
    out = tmp_path / "run"
    p, w = start(coeffs, scn, out, env=dict(os.environ, PYTHONPATH=path, SIGINT_AT_IMPORT=module))
    code = p.wait(timeout=120)
    w.t.join(10)
    err = w.text()
    assert "Traceback" not in err, err
    assert err == "fcsitl: interrupted\n", err
    assert code == 130, (code, err)
    assert no_processes_left(out)
    assert not out.exists()  # interrupted before the run made its folder


def test_ctrl_c_just_after_the_disarm_keeps_every_row_and_the_summary(tmp_path, setup):
    coeffs, scn = setup
    out = tmp_path / "run"
    p, w = start(coeffs, scn, out)
    assert w.wait_for("disarmed", 120), w.text()
    os.killpg(p.pid, signal.SIGINT)
    code = p.wait(timeout=120)
    w.t.join(10)
    assert "Traceback" not in w.text(), w.text()
    assert no_processes_left(out)
    s = check_folder(out, "sigint_group")  # whole files; plant.csv rows == plant_stats cycles
    stats = json.loads((out / protocol.PLANT_STATS).read_text())
    assert stats["cycles"] == 1200  # the 3 s flight at 400 Hz, every cycle
    assert s is not None
    if s["state"] == "interrupted":
        assert code == 130 and not s["ok"] and s["error"] == "interrupted by SIGINT"
    else:  # the report was already written when the signal came
        assert s["state"] == "done" and code == s["exit_code"]
