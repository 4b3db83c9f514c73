#!/usr/bin/env python3
"""Record every coefficient file ``fcsitl design`` writes, or compare two such records.

``--record DIR`` runs ``fcsitl design`` (the checkout on ``PYTHONPATH``) for hinf, lsdp and di,
and for mu with the quick profile, ``--thorough``, ``--no-polish`` and (pitch) ``--mu-mode
mixed``, on both axes, into DIR (no design cache). ``--compare A B`` says, file by file, whether
two records are the same byte for byte once the wall-clock fields are masked
(``design.seconds``, ``provenance.created_utc`` and the document's ``sha256``, which covers
them); exit 1 if any differs. Used to show that a refactoring changed no design (issue 23).

examples:
  PYTHONPATH=/path/to/before python tools/design_snapshot.py --record /tmp/before
  PYTHONPATH=/path/to/after  python tools/design_snapshot.py --record /tmp/after
  python tools/design_snapshot.py --compare /tmp/before /tmp/after
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

RUNS = [(m, a, []) for m in ("hinf", "lsdp", "di") for a in ("pitch", "roll")] + [
    ("mu", a, extra) for a in ("pitch", "roll") for extra in ([], ["--thorough"], ["--no-polish"])
]
RUNS.append(("mu", "pitch", ["--mu-mode", "mixed"]))


def name(method: str, axis: str, extra: list[str]) -> str:
    tag = "".join("_" + e.lstrip("-").replace("-", "") for e in extra if e.startswith("--"))
    tag += "".join("_" + e for e in extra if not e.startswith("--"))
    return f"{method}{tag}_{axis}.json"


def record(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, FCSITL_CACHE_DIR="")
    for method, axis, extra in RUNS:
        path = out / name(method, axis, extra)
        t = time.perf_counter()
        argv = [sys.executable, "-m", "fcsitl", "design", "--method", method, "--axis", axis, *extra]
        r = subprocess.run([*argv, "-o", str(path), "-q", "--no-analysis"], env=env, capture_output=True, text=True)
        print(f"{path.name:32s} exit {r.returncode}  {time.perf_counter() - t:6.1f} s", flush=True)
        if r.returncode:
            print(r.stderr[-2000:], file=sys.stderr)
            return 1
    return 0


def masked(path: Path) -> str:
    doc = json.loads(path.read_text())
    doc.get("design", {}).pop("seconds", None)
    doc.get("provenance", {}).pop("created_utc", None)
    doc.pop("sha256", None)
    return json.dumps(doc)


def compare(a: Path, b: Path) -> int:
    bad = 0
    for fa in sorted(a.glob("*.json")):
        fb = b / fa.name
        same = fb.exists() and masked(fa) == masked(fb)
        bad += not same
        print(f"{fa.name:32s} {'same' if same else 'DIFFERENT'}")
    print("all the same" if not bad else f"{bad} differ")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--record", metavar="DIR", type=Path)
    g.add_argument("--compare", nargs=2, metavar=("A", "B"), type=Path)
    a = ap.parse_args(argv)
    return record(a.record) if a.record else compare(*a.compare)


if __name__ == "__main__":
    sys.exit(main())
