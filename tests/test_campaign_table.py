"""docs/campaign.md's results table is generated (tools/campaign_table.py) from the measured rows
in docs/data/campaign_table.json, each with its command, date and machine: the block must be
current, as the import graph's block is (issue 26 §3)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOOL = ROOT / "tools" / "campaign_table.py"


def test_the_campaign_table_block_is_current():
    r = subprocess.run([sys.executable, str(TOOL), "--check"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_every_row_says_where_it_was_measured():
    rows = json.loads((ROOT / "docs" / "data" / "campaign_table.json").read_text(encoding="utf-8"))["rows"]
    assert rows
    for r in rows:
        assert r["command"].startswith(("fcsitl campaign", "FCSITL_CACHE")), r["label"]
        assert r["date"][:4].isdigit() and "UTC" in r["date"] and r["machine"], r["label"]
        assert 0 <= r["passed"] <= r["flights"] and all(0.0 <= v <= 1.0 for v in r["requirements"].values())


def test_a_row_is_taken_from_a_campaign_summary(tmp_path):
    sys.path.insert(0, str(TOOL.parent))
    try:
        import campaign_table as ct
    finally:
        sys.path.pop(0)
    reqs = {"overshoot_pct": {"pass_fraction": 0.25}, "stability": {"pass_fraction": 1.0}}
    summary = {"controllers": {"mu": {"flights": 8, "passed": 2, "pass_ci95": [0.03, 0.65], "requirements": reqs}}}
    row = ct.row_of(summary, "mu", "µ", "fcsitl campaign --controllers mu", "2026-12-25 14:00 UTC", "2-core x")
    block = ct.render([row])
    assert "| µ | 2 / 8 = 25.0 % (3.0–65.0 %) | 25.0 % | – | – | – | – | 100 % |" in block
    assert "`fcsitl campaign --controllers mu`, 2026-12-25 14:00 UTC, 2-core x, 8 flights per pair" in block
