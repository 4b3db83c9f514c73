"""Helpers shared by the process-level tests (imported by test files; pytest puts tests/ on the path)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import uuid


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sitl(*args, timeout=120):
    """Run ``fcsitl sitl --quiet --json ARGS``; return (exit code, summary or None, stderr).

    No figures unless ARGS ask for them (``--figures none``; a test that reads the PNGs, or flies a
    case whose drawing no other test covers, passes ``--figures wait``: rendered before it exits,
    the summary printed is the final one). A figure that fails changes neither the exit code nor
    ``ok`` (docs/sitl.md), so a test that does not look at the figures asserted nothing about them;
    drawing them cost about a second of CPU per flight."""
    if "--out" not in map(str, args):  # the default --out is runs/<time>-<scenario> under the cwd: the checkout
        raise AssertionError("sitl(): pass --out under the test's tmp_path (a test writes only there)")
    fig = () if "--figures" in map(str, args) else ("--figures", "none")
    argv = [sys.executable, "-m", "fcsitl", "sitl", "--quiet", "--json", *fig, *map(str, args)]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    summary = json.loads(p.stdout) if p.stdout.strip().startswith("{") else None
    return p.returncode, summary, p.stderr


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie not yet reaped by a dead parent still answers kill(0); check its state
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


def assert_no_orphans(summary):
    for name, info in summary.get("processes", {}).items():
        assert gone(info["pid"]), f"{name} (pid {info['pid']}) still running"


def multicast_unavailable(spec: str | None = None) -> str | None:
    """None if two loopback-pinned udp_multicast buses can talk (on ``spec``, default a free
    port), else the reason."""
    import can

    from firmware_model.link import can_bus

    spec = spec or f"udp_multicast::{free_udp_port()}"
    try:
        a = can_bus.open_bus(spec)
    except can.CanError as e:
        return f"udp_multicast cannot be opened here: {e}"
    try:
        b = can_bus.open_bus(spec)
        try:
            token = uuid.uuid4().bytes[:8]
            a.send(can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=token))
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                m = b.recv(0.2)
                if m is not None and bytes(m.data) == token:
                    return None
            return "multicast on loopback delivers nothing in this sandbox"
        finally:
            b.shutdown()
    except can.CanError as e:
        return f"udp_multicast cannot be opened here: {e}"
    finally:
        a.shutdown()


def assert_batch_flights_equal_sitl(fb, V, seeds, files, records, folder, tol):
    """Fly batch flight ``i`` (parameter values ``V[i]``, noise seed ``seeds[i]``) again as a real
    two-process ``fcsitl sitl`` run (``campaign.replay``) and assert that it ends with exit 0,
    leaves no process behind and equals the batch record ``records[i]`` to ``tol`` on the body
    rates [rad/s] and the actuator commands; returns ``[(deviation, cols, data), ...]`` (the
    replays' plant.csv) for the caller's own checks. The replays draw no figures (only their
    trajectories are compared)."""
    from fcsitl.campaign.replay import deviation, replay

    out = []
    for i in range(len(seeds)):
        code, summary, csv = replay(fb, fb.values(V[i]), int(seeds[i]), files, folder / f"flight{i}", figures="none")
        assert code == 0, summary.get("error")
        assert_no_orphans(summary)
        cols, data = csv
        dev = deviation(records[i], cols, data)
        assert dev["cycles"] == records[i].shape[0]
        assert dev["rate_rad_s"] <= tol, (i, dev)
        assert dev["command"] <= tol, (i, dev)
        out.append((dev, cols, data))
    return out
