"""Nothing lost: a campaign interrupted by Ctrl-C and finished by --resume, and a campaign whose
Dask worker is killed mid-run, both end with every flight exactly once and results identical to
an uninterrupted in-process run. The campaigns run as child processes; every process a test
starts is stopped in its finally (the campaign's own workers die with it)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_campaign import assert_same_tables, campaign_file, hinf, table_dict  # noqa: F401 - fixture
from test_interrupt_early import default_sigint

from fcsitl.campaign.engine import Campaign
from fcsitl.campaign.spec import load_campaign

pytestmark = pytest.mark.slow


def _start(*args, env=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fcsitl", "campaign", *map(str, args), "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=None if env is None else {**os.environ, **env},
        # a Ctrl-C reaches a terminal's foreground job; a suite run as a shell's background job
        # (CI, a benchmark in the background) passes SIGINT on ignored, and the run would go on
        preexec_fn=default_sigint,
    )


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGKILL)  # the campaign and the workers it started
        except ProcessLookupError:
            pass
        p.wait(10)


def _wait_for_chunks(out: Path, n: int, p: subprocess.Popen, timeout: float = 120.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        k = len(list((out / "results" / "hinf").glob("chunk-*.parquet")))
        if k >= n:
            return k
        if p.poll() is not None:
            raise AssertionError(f"campaign exited early ({p.returncode}): {p.stderr.read()}")
        time.sleep(0.05)
    raise AssertionError("no chunk finished in time")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, hinf):  # noqa: F811
    """The uninterrupted in-process run both tests compare with (flown once for the module; its
    campaign file is only read)."""
    tmp = tmp_path_factory.mktemp("reference")
    f = campaign_file(tmp, hinf, flights=100, chunk=8)
    out = tmp / "reference"
    Campaign(load_campaign(f), out, progress=False).run()
    return f, table_dict(out)


def test_ctrl_c_then_resume_equals_an_uninterrupted_run(tmp_path, reference):
    f, ref = reference
    out = tmp_path / "interrupted"
    # the campaign waits for the signal after its 3rd chunk (engine docstring): the Ctrl-C lands
    # there whatever the machine's load, not in a race with the 12 chunks still to fly
    p = _start(f, "--out", out, env={"FCSITL_CAMPAIGN_PAUSE_AFTER_CHUNKS": "3"})
    try:
        _wait_for_chunks(out, 3, p)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        _stop(p)
    assert p.returncode == 130, err
    assert "--resume" in err
    done = len(list((out / "results" / "hinf").glob("chunk-*.parquet")))
    assert done == 3  # of the 15 chunks
    assert not (out / "summary.json").exists()
    r = _start("--resume", out)
    try:
        _, err = r.communicate(timeout=300)
    finally:
        _stop(r)
    assert r.returncode == 0, err
    got = table_dict(out)
    assert sorted(got["flight"]) == list(range(116))  # every flight exactly once
    assert_same_tables(ref, got)
    assert (out / "summary.json").exists()


def test_killed_dask_worker_loses_no_flight(tmp_path, reference):
    import psutil

    f, ref = reference
    out = tmp_path / "dask"
    p = _start(f, "--out", out, "--workers", "2")
    killed = None
    try:
        _wait_for_chunks(out, 1, p, timeout=180)
        workers = [c for c in psutil.Process(p.pid).children(recursive=True) if "spawn_main" in " ".join(c.cmdline())]
        assert len(workers) >= 2, [c.cmdline() for c in workers]
        killed = workers[0].pid
        os.kill(killed, signal.SIGKILL)
        _, err = p.communicate(timeout=300)
    finally:
        _stop(p)
    assert p.returncode == 0, err
    assert killed is not None
    got = table_dict(out)
    assert sorted(got["flight"]) == list(range(116))
    assert_same_tables(ref, got)
