"""A campaign folder's files (shell): JSON and Parquet written atomically, the chunks' results read back.

Every file is written under a temporary name and renamed when complete, so a file in the
campaign folder is always whole (the resume relies on it). Below both :mod:`.engine` and
:mod:`.report`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


def write_parquet(cols: dict, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    pq.write_table(pa.table(cols), tmp)
    os.replace(tmp, path)


def write_json(obj, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, default=json_default) + "\n")
    os.replace(tmp, path)


def json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON: {type(o).__name__}")


def chunk_path(out: Path, name: str, cid: int) -> Path:
    return out / "results" / name / f"chunk-{cid:06d}.parquet"


def read_results(out: Path, name: str, columns: list[str] | None = None):
    """The per-flight table of one pair (a pyarrow Table sorted by flight; ``columns``: only those)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((out / "results" / name).glob("chunk-*.parquet"))
    if not files:
        return None
    cols = None if columns is None else list(dict.fromkeys(["flight", *columns]))
    t = pa.concat_tables([pq.read_table(f, columns=cols) for f in files])
    return t.sort_by("flight")
