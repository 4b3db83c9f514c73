"""A minimal PX4 ULog writer for test fixtures and the read benchmark (pyulog only reads).

Writes the header, the flag bits, one format per topic, the subscriptions and the data
messages of the ULog file format (PX4 docs, "ULog File Format": 16-byte header ``ULog`` 0x01
0x12 0x35, version 1, start timestamp; messages ``uint16 size, uint8 type``: ``B`` flag bits,
``F`` format, ``A`` add-logged, ``D`` data). Fields are ``uint64_t timestamp`` then floats.

    write_ulog(path, {"vehicle_angular_velocity": (t_us, {"xyz[0]": p, "xyz[1]": q, "xyz[2]": r})})
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

MAGIC = b"ULog\x01\x12\x35"


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _fields(cols: list[str]) -> str:
    """``float xyz[3];`` for ``xyz[0..2]``, ``float roll;`` for ``roll``."""
    out, seen = [], set()
    for c in cols:
        if "[" in c:
            base = c.split("[")[0]
            if base in seen:
                continue
            seen.add(base)
            n = sum(1 for k in cols if k.split("[")[0] == base)
            out.append(f"float[{n}] {base};")
        else:
            out.append(f"float {c};")
    return "".join(out)


def write_ulog(path: str | Path, topics: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]) -> None:
    """``topics``: name -> (timestamps [µs], {column: values}) with array columns as ``name[i]``."""
    parts = [MAGIC, b"\x01", struct.pack("<Q", 0)]
    parts.append(_msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
    for name, (_t, cols) in topics.items():
        parts.append(_msg(b"F", f"{name}:uint64_t timestamp;{_fields(list(cols))}".encode()))
    for i, name in enumerate(topics):
        parts.append(_msg(b"A", struct.pack("<BH", 0, i) + name.encode()))
    # data, interleaved in time order
    rows = []
    for i, (_name, (t, cols)) in enumerate(topics.items()):
        vals = np.column_stack([np.asarray(v, np.float32) for v in cols.values()])
        rec = np.zeros(
            len(t), dtype=[("h", "<u2"), ("k", "u1"), ("id", "<u2"), ("ts", "<u8"), ("v", "<f4", vals.shape[1])]
        )
        rec["h"] = 2 + 8 + 4 * vals.shape[1]
        rec["k"] = ord("D")
        rec["id"] = i
        rec["ts"] = np.asarray(t, np.uint64)
        rec["v"] = vals
        rows.append(rec)
    blobs = [(int(r["ts"][j]), r[j : j + 1].tobytes()) for r in rows for j in range(len(r))]
    blobs.sort(key=lambda x: x[0])
    parts += [b for _, b in blobs]
    Path(path).write_bytes(b"".join(parts))


__all__ = ["write_ulog"]
