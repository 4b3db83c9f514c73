"""tools/design_snapshot.py --compare: the same design with other wall-clock fields is the same."""

import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _tool():
    spec = importlib.util.spec_from_file_location("design_snapshot", ROOT / "tools" / "design_snapshot.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["design_snapshot"] = mod
    spec.loader.exec_module(mod)
    return mod


def _doc(seconds, gain, created):
    return {
        "design": {"seconds": seconds, "order": 6},
        "provenance": {"created_utc": created},
        "continuous": {"D": [[gain]]},
        "sha256": f"{seconds}{gain}",
    }


def test_compare_masks_only_the_wall_clock_fields(tmp_path, capsys):
    tool = _tool()
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "mu_pitch.json").write_text(json.dumps(_doc(3.1, 1.5, "2026-12-25T12:00:00+00:00")))
    (b / "mu_pitch.json").write_text(json.dumps(_doc(2.7, 1.5, "2026-12-25T13:00:00+00:00")))
    assert tool.compare(a, b) == 0
    assert "all the same" in capsys.readouterr().out
    (b / "mu_pitch.json").write_text(json.dumps(_doc(2.7, 1.5000000000000002, "2026-12-25T13:00:00+00:00")))
    assert tool.compare(a, b) == 1
    assert "DIFFERENT" in capsys.readouterr().out
    (b / "mu_pitch.json").unlink()
    assert tool.compare(a, b) == 1  # a missing file differs


def test_record_names_every_method_and_mu_profile():
    names = [_tool().name(*r) for r in _tool().RUNS]
    assert len(set(names)) == len(names) == 13
    assert {"hinf_pitch.json", "mu_thorough_roll.json", "mu_nopolish_pitch.json", "mu_mumode_mixed_pitch.json"} <= set(
        names
    )
