"""Flight logs in, sweep segments out: our run folder / hil.tlog / plant.csv, ArduPilot DataFlash, PX4 ULog.

Every reader returns :class:`Segment` records (one per sweep found): the injected signal ``r``,
the actuator command ``u`` and the measured body rate ``y`` [rad/s] of one axis on a uniform
time grid, with where they came from. Only the messages a sweep needs are decoded:

* **our tlog** (``hil.tlog``: 8-byte big-endian µs stamp + one raw MAVLink 2 packet per record,
  docs/sitl.md): HIL_SENSOR (gyro) and HIL_ACTUATOR_CONTROLS (``controls[0..1]`` the command,
  ``controls[8..10]`` the SysID channels, docs/mavlink.md) are unpacked with ``struct`` from the
  records whose message id matches (pymavlink's parser takes ~30 µs a message; a 90 s sweep
  has ~100 000); a sweep is a run of cycles with a non-zero SID axis code;
* **plant.csv** (the run's float64 columns) with the injection from the ``hil.tlog`` beside it;
* **ArduPilot DataFlash** ``.bin``: pymavlink's ``DFReader_binary`` indexes the file (its
  offsets per message type), then the SIDS / SIDD / RATE records are gathered with numpy from
  those offsets (decoding each message through DFReader is ~20x slower); a sweep is a SIDS
  followed by its run of SIDD; the command is RATE's ``ROut`` / ``POut`` interpolated to SIDD's
  times; ``Targ`` is the injected signal, ``Gx`` / ``Gy`` the rate (deg/s);
* **PX4 ULog** (pyulog): PX4 logs no injected signal; its rate setpoint
  (``vehicle_rates_setpoint``) is the loop's external input, so it plays ``r``, with
  ``vehicle_torque_setpoint`` (``actuator_controls_0`` in older logs) as ``u`` and
  ``vehicle_angular_velocity`` as ``y``; the sweep is the longest stretch where the setpoint of
  the axis oscillates (its 2 s moving RMS above 5 % of its largest).

Errors are :class:`IdentifyError`, one line naming the file and what is missing.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from firmware_model.control.sysid import AXES as SID_AXES
from firmware_model.link import contract

from ..errors import FcsitlError

Array = NDArray[np.float64]
TLOG = "hil.tlog"
PLANT_CSV = "plant.csv"
#: ArduPilot's SID_AXIS: roll / pitch codes (attitude, attitude without feed-forward, rate, mixer)
AP_AXIS = {1: "roll", 4: "roll", 7: "roll", 10: "roll", 2: "pitch", 5: "pitch", 8: "pitch", 11: "pitch"}
AP_INJECTION = {
    1: "attitude",
    2: "attitude",
    4: "attitude",
    5: "attitude",
    7: "rate",
    8: "rate",
    10: "actuator",
    11: "actuator",
}
#: a gap longer than this splits a run of samples into two segments [s]
GAP_S = 0.1
#: shortest usable sweep [s]
MIN_SWEEP_S = 5.0


class IdentifyError(FcsitlError):
    """Bad input to ``fcsitl identify`` (exit 2): the message names the file and what is wrong."""


@dataclass
class Segment:
    """One axis's sweep on a uniform grid.

    Attributes
    ----------
    axis : ``"pitch"`` or ``"roll"``.
    injection : ``"rate"``, ``"actuator"``, ``"attitude"`` or ``"setpoint"`` (PX4).
    t : sample times [s] (uniform, ``dt`` apart).
    r, u, y : injected signal, actuator command [normalized], body rate [rad/s].
    source : the file read; ``index``: the segment's number in it (0-based); ``how``: how it was found.
    """

    axis: str
    injection: str
    t: Array
    r: Array
    u: Array
    y: Array
    source: str
    index: int
    how: str
    #: the sweep's frequency band [Hz] when the log records it (the chirp's start and stop)
    f_band: tuple[float, float] | None = None

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0] + self.dt)


# ------------------------------------------------------------------------------ format
def detect(path: Path) -> str:
    """``"run"``, ``"tlog"``, ``"csv"``, ``"dataflash"`` or ``"ulog"``, from the content."""
    if path.is_dir():
        return "run"
    if not path.is_file():
        raise IdentifyError(f"{path}: no such file or folder")
    with open(path, "rb") as f:
        head = f.read(16)
    if head[:7] == b"ULog\x01\x12\x35":
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash"
    if len(head) >= 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    if head.startswith(b"k,t_s,"):
        return "csv"
    raise IdentifyError(
        f"{path}: unknown log format (not a run folder, MAVLink .tlog, plant.csv, DataFlash .bin or ULog)"
    )


def read(path: str | Path) -> list[Segment]:
    """Every sweep in ``path`` (a run folder or a log file)."""
    p = Path(path)
    kind = detect(p)
    if kind == "run":
        tl = p / TLOG
        if not tl.is_file():
            raise IdentifyError(f"{p}: no {TLOG} in this folder (is it an fcsitl sitl run?)")
        segs = read_tlog(tl)
        csv = p / PLANT_CSV
        segs = [_with_csv(s, csv) for s in segs] if csv.is_file() else segs
        return [replace(s, source=str(p)) for s in segs]
    if kind == "tlog":
        return read_tlog(p)
    if kind == "csv":
        tl = p.with_name(TLOG)
        if not tl.is_file():
            raise IdentifyError(f"{p}: plant.csv has no injected signal; its {TLOG} (beside it) is missing")
        return [_with_csv(s, p) for s in read_tlog(tl)]
    if kind == "dataflash":
        return read_dataflash(p)
    return read_ulog(p)


# ------------------------------------------------------------------------------ tlog
_HDR = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid lo16, msgid hi8
_SENSOR_ID = 107
_ACT_ID = 93
_SENSOR = struct.Struct("<QfffffffffffffIB")
_ACT = struct.Struct("<QQ16fB")


def _tlog_records(data: bytes) -> tuple[list[tuple[int, ...]], list[tuple[int, ...]]]:
    """(HIL_SENSOR (time_usec, xgyro, ygyro), HIL_ACTUATOR_CONTROLS (time_usec, c0, c1, c8, c9, c10))."""
    sens: list[tuple] = []
    act: list[tuple] = []
    i, n = 0, len(data)
    ssz, asz = _SENSOR.size, _ACT.size
    while i + 8 + 12 <= n:
        j = i + 8
        if data[j] != 0xFD:
            raise ValueError(f"byte {j}: not a MAVLink 2 packet")
        ln = data[j + 1]
        end = j + 10 + ln + 2 + (13 if data[j + 2] & 1 else 0)
        if end > n:
            raise ValueError(f"byte {i}: the last record is cut off")
        mid = data[j + 7] | data[j + 8] << 8 | data[j + 9] << 16
        if mid == _SENSOR_ID:
            pl = data[j + 10 : j + 10 + ln].ljust(ssz, b"\0")
            v = _SENSOR.unpack(pl)
            sens.append((v[0], v[4], v[5]))
        elif mid == _ACT_ID:
            pl = data[j + 10 : j + 10 + ln].ljust(asz, b"\0")
            v = _ACT.unpack(pl)
            c = v[2:18]
            act.append((v[0], c[0], c[1], c[8], c[9], c[10]))
        i = end
    return sens, act


def read_tlog(path: Path) -> list[Segment]:
    """Sweeps of our ``hil.tlog``: the runs of cycles whose SysID axis channel is non-zero."""
    data = path.read_bytes()
    try:
        sens, act = _tlog_records(data)
    except ValueError as e:
        raise IdentifyError(f"{path}: truncated or corrupt tlog ({e})") from None
    if not sens or not act:
        raise IdentifyError(f"{path}: no HIL_SENSOR / HIL_ACTUATOR_CONTROLS records (not a plant's hil.tlog)")
    s = np.array(sens, dtype=float)
    a = np.array(act, dtype=float)
    # one answer per cycle (a re-sent exchange logs a duplicate: keep the first of each time)
    _, si = np.unique(s[:, 0], return_index=True)
    _, ai = np.unique(a[:, 0], return_index=True)
    s, a = s[si], a[ai]
    common, ia, ib = np.intersect1d(s[:, 0], a[:, 0], return_indices=True)
    s, a = s[ia], a[ib]
    t = common * 1e-6
    code = a[:, 5]
    segs: list[Segment] = []
    for k0, k1 in _runs(code != 0, t):
        c = int(code[k0])
        if c not in SID_AXES:
            continue
        axis, injection = SID_AXES[c]
        col = contract.CONTROL_INDEX[axis]
        gyro = s[k0:k1, 1 if axis == "roll" else 2]
        fq = a[k0:k1, 4]
        fq = fq[fq > 0]
        band = (float(fq.min()), float(fq.max())) if len(fq) else None
        segs.append(
            Segment(
                axis,
                injection,
                t[k0:k1],
                a[k0:k1, 3],
                a[k0:k1, 1 + col],
                gyro,
                str(path),
                len(segs),
                f"SID axis {c}",
                band,
            )
        )
    if not segs:
        raise IdentifyError(f"{path}: no sweep in this log (no cycle flown in the SysID mode)")
    return segs


def _runs(mask: NDArray[np.bool_], t: Array) -> list[tuple[int, int]]:
    """[start, end) index ranges where ``mask`` holds without a time gap, at least MIN_SWEEP_S long."""
    out: list[tuple[int, int]] = []
    idx = np.flatnonzero(mask)
    if not len(idx):
        return out
    breaks = np.flatnonzero((np.diff(idx) > 1) | (np.diff(t[idx]) > GAP_S))
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks] + 1, [idx[-1] + 1]])
    for a, b in zip(starts, ends, strict=True):
        if t[b - 1] - t[a] >= MIN_SWEEP_S:
            out.append((int(a), int(b)))
    return out


def _with_csv(seg: Segment, csv: Path) -> Segment:
    """The segment's command and rate from plant.csv (float64, the plant's own values)."""
    try:
        with open(csv) as fh:
            names = fh.readline().strip().split(",")
        cols = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
        d = {n: cols[:, i] for i, n in enumerate(names)}
    except (OSError, ValueError) as e:
        raise IdentifyError(f"{csv}: unreadable ({e})") from None
    need = ("t_s", f"u_{seg.axis}", f"gyro_{seg.axis}")
    missing = [c for c in need if c not in d]
    if missing:
        raise IdentifyError(f"{csv}: missing column(s) {', '.join(missing)}")
    k = np.searchsorted(d["t_s"], seg.t - 1e-7)
    n = len(d["t_s"])
    if k.max() >= n or np.max(np.abs(d["t_s"][np.minimum(k, n - 1)] - seg.t)) > 1e-6:
        raise IdentifyError(f"{csv}: its cycles do not match {TLOG}'s (a different run?)")
    return replace(seg, u=d[f"u_{seg.axis}"][k], y=d[f"gyro_{seg.axis}"][k], source=str(csv))


# ------------------------------------------------------------------------------ DataFlash
def _gather(df, name: str, fields: tuple[str, ...]) -> dict[str, Array] | None:
    """Columns ``fields`` of every ``name`` record, from DFReader's index, with numpy."""
    from pymavlink.DFReader import FORMAT_TO_STRUCT

    tid = df.name_to_id.get(name)
    if tid is None or not df.offsets[tid]:
        return None
    fmt = df.formats[tid]
    ofs = np.asarray(df.offsets[tid], dtype=np.int64)
    size = fmt.len - 3
    buf = np.frombuffer(df.data_map, dtype=np.uint8)
    ofs = ofs[ofs + 3 + size <= len(buf)]
    rows = buf[(ofs + 3)[:, None] + np.arange(size)[None, :]]
    dt_fields, mults = [], []
    for col, ch in zip(fmt.columns, fmt.format, strict=True):
        st, mul, _ = FORMAT_TO_STRUCT[ch]
        dt_fields.append(
            (col, np.dtype(st).newbyteorder("<") if st not in ("4s", "16s", "64s") else np.dtype(f"S{st[:-1]}"))
        )
        mults.append(mul)
    rec = rows.copy().view(np.dtype(dt_fields)).reshape(-1)
    out = {}
    for f in fields:
        if f not in fmt.columns:
            return None
        m = mults[fmt.columns.index(f)]
        v = rec[f].astype(float)
        out[f] = v * m if m is not None else v
    return out


def _df_index(path: Path):
    """pymavlink's ``DFReader_binary`` with its offsets index only: its ``init_clock`` decodes
    every message of the log to pick a clock (~90 % of its start-up: 9 s of a 9 s read of an
    8.8 MB log, profiled); we take ``TimeUS`` from the records and never use its clock."""
    from pymavlink import DFReader

    class IndexOnly(DFReader.DFReader_binary):
        def init_clock(self) -> None:
            pass

        def _rewind(self, keep_messages: bool = False) -> None:
            self.offset = 0
            self.remaining = self.data_len
            self.type_nums = None
            self.timestamp = 0

    return IndexOnly(str(path))


def read_dataflash(path: Path) -> list[Segment]:
    """Sweeps of an ArduPilot DataFlash log: SIDS, its SIDD run, RATE's outputs."""
    try:
        df = _df_index(path)
    except Exception as e:  # DFReader raises anything on a damaged file
        raise IdentifyError(f"{path}: truncated or corrupt DataFlash log ({type(e).__name__}: {e})") from None
    try:
        sidd = _gather(df, "SIDD", ("TimeUS", "Targ", "Gx", "Gy"))
        sids = _gather(df, "SIDS", ("TimeUS", "Ax", "FSt", "FSp"))
        rate = _gather(df, "RATE", ("TimeUS", "ROut", "POut"))
    except (KeyError, ValueError) as e:
        raise IdentifyError(f"{path}: corrupt DataFlash records ({e})") from None
    if sidd is None or sids is None:
        raise IdentifyError(f"{path}: no sweep in this log (no SIDS/SIDD records: SystemID mode never flown)")
    if rate is None:
        raise IdentifyError(f"{path}: no RATE records (the actuator command); log with the attitude bits on")
    t = sidd["TimeUS"] * 1e-6
    order = np.argsort(t, kind="stable")
    t = t[order]
    segs: list[Segment] = []
    for k0, k1 in _runs(np.ones(len(t), bool), t):
        # the sweep's setup: the last SIDS at or before its first SIDD
        before = np.flatnonzero(sids["TimeUS"] * 1e-6 <= t[k0] + 1e-6)
        if not len(before):
            continue
        code = int(sids["Ax"][before[-1]])
        if code not in AP_AXIS:
            continue
        axis = AP_AXIS[code]
        tt = t[k0:k1]
        dt = float(np.median(np.diff(tt)))
        grid = tt[0] + dt * np.arange(int(round((tt[-1] - tt[0]) / dt)) + 1)
        rt = rate["TimeUS"] * 1e-6
        ro = np.argsort(rt, kind="stable")
        u = np.interp(grid, rt[ro], rate["ROut" if axis == "roll" else "POut"][ro])
        sel = order[k0:k1]
        r = np.interp(grid, tt, sidd["Targ"][sel])
        y = np.radians(np.interp(grid, tt, sidd["Gx" if axis == "roll" else "Gy"][sel]))
        band = (float(sids["FSt"][before[-1]]), float(sids["FSp"][before[-1]]))
        segs.append(Segment(axis, AP_INJECTION[code], grid, r, u, y, str(path), len(segs), f"SIDS Ax={code}", band))
    if not segs:
        raise IdentifyError(f"{path}: no roll or pitch sweep of at least {MIN_SWEEP_S:g} s in its SIDD records")
    return segs


# ------------------------------------------------------------------------------ ULog
_ULOG_TOPICS = ("vehicle_rates_setpoint", "vehicle_angular_velocity", "vehicle_torque_setpoint", "actuator_controls_0")


_ULOG_NP = {
    "int8_t": "i1",
    "uint8_t": "u1",
    "bool": "u1",
    "char": "S1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
    "float": "<f4",
    "double": "<f8",
}


def _ulog_topics(path: Path, names: tuple[str, ...]) -> dict[str, dict[str, Array]]:
    """The topics ``names`` (first instance) of a ULog: pyulog reads the definitions (the
    formats), then the data messages of those topics are located in one pass over the message
    headers and decoded with numpy from their offsets. (pyulog's own data pass decodes every
    message in Python: 2.6 MB/s on a 4 MB sweep log, profiled; this pass reads only headers.)"""
    from pyulog import ULog

    formats = ULog(str(path), parse_header_only=True).message_formats
    data = path.read_bytes()
    n = len(data)
    subs: dict[int, str] = {}
    offs: dict[int, list[int]] = {}
    head = struct.Struct("<HBH").unpack_from  # size, type, and a D message's msg_id
    get = offs.get
    i = 16  # the file header; definitions and data messages follow, each (uint16 size, uint8 type)
    while i + 5 <= n:
        sz, t, mid = head(data, i)
        if i + 3 + sz > n:
            break  # the last message is cut off: keep what came before (a log stops anywhere)
        if t == 0x44:  # 'D': uint16 msg_id, payload
            lst = get(mid)
            if lst is not None:
                lst.append(i + 5)
        elif t == 0x41 and data[i + 3] == 0:  # 'A': uint8 multi_id, uint16 msg_id, name
            name = data[i + 6 : i + 3 + sz].decode("ascii", "replace")
            if name in names:
                mid = data[i + 4] | data[i + 5] << 8
                subs[mid] = name
                offs[mid] = []
        i += 3 + sz
    buf = np.frombuffer(data, dtype=np.uint8)
    out: dict[str, dict[str, Array]] = {}
    for mid, name in subs.items():
        fmt = formats.get(name)
        if fmt is None or not offs[mid]:
            continue
        fields = []
        for ftype, count, fname in fmt.fields:
            if ftype not in _ULOG_NP:
                raise ValueError(f"topic {name}: nested field type {ftype} (not read)")
            fields.append((fname, _ULOG_NP[ftype], (count,)) if count else (fname, _ULOG_NP[ftype]))
        dt = np.dtype(fields)
        o = np.asarray(offs[mid], dtype=np.int64)
        o = o[o + dt.itemsize <= n]
        rec = buf[o[:, None] + np.arange(dt.itemsize)[None, :]].copy().view(dt).reshape(-1)
        cols: dict[str, Array] = {}
        for ftype, count, fname in fmt.fields:
            if fname.startswith("_padding") or ftype == "char":
                continue
            v = rec[fname].astype(float)
            if count:
                for k in range(count):
                    cols[f"{fname}[{k}]"] = v[:, k]
            else:
                cols[fname] = v
        out[name] = cols
    return out


def read_ulog(path: Path) -> list[Segment]:
    """Sweeps of a PX4 ULog: rate setpoint, torque setpoint and angular velocity, per axis."""
    try:
        topics = _ulog_topics(path, _ULOG_TOPICS)
    except Exception as e:  # pyulog raises anything on a damaged file
        raise IdentifyError(f"{path}: truncated or corrupt ULog ({type(e).__name__}: {e})") from None
    for need in ("vehicle_rates_setpoint", "vehicle_angular_velocity"):
        if need not in topics:
            raise IdentifyError(f"{path}: no {need} topic in this log")
    if "vehicle_torque_setpoint" in topics:
        tq = topics["vehicle_torque_setpoint"]
        ucols = {"roll": "xyz[0]", "pitch": "xyz[1]"}
    elif "actuator_controls_0" in topics:
        tq = topics["actuator_controls_0"]
        ucols = {"roll": "control[0]", "pitch": "control[1]"}
    else:
        raise IdentifyError(f"{path}: no vehicle_torque_setpoint or actuator_controls_0 topic (the command)")
    sp = topics["vehicle_rates_setpoint"]
    av = topics["vehicle_angular_velocity"]
    t_av = av["timestamp"] * 1e-6
    if len(t_av) < 2:
        raise IdentifyError(f"{path}: vehicle_angular_velocity has fewer than 2 samples (truncated log?)")
    dt = float(np.median(np.diff(t_av)))
    segs: list[Segment] = []
    for axis, spc, avc in (("roll", "roll", "xyz[0]"), ("pitch", "pitch", "xyz[1]")):
        if spc not in sp or avc not in av or ucols[axis] not in tq:
            continue
        r = np.interp(t_av, sp["timestamp"] * 1e-6, sp[spc])
        win = max(3, int(round(2.0 / dt)))
        if len(r) < 2 * win:
            continue  # shorter than the smallest sweep
        rms = np.sqrt(np.convolve((r - np.convolve(r, np.ones(win) / win, "same")) ** 2, np.ones(win) / win, "same"))
        if not np.any(rms > 0):
            continue
        for k0, k1 in _runs(rms > 0.05 * rms.max(), t_av):
            grid = t_av[k0] + dt * np.arange(int(round((t_av[k1 - 1] - t_av[k0]) / dt)) + 1)
            u = np.interp(grid, tq["timestamp"] * 1e-6, tq[ucols[axis]])
            segs.append(
                Segment(
                    axis,
                    "setpoint",
                    grid,
                    np.interp(grid, t_av, r),
                    u,
                    np.interp(grid, t_av, av[avc]),
                    str(path),
                    len(segs),
                    "rate setpoint oscillating",
                )
            )
    if not segs:
        raise IdentifyError(
            f"{path}: no sweep in this log (no stretch of at least {MIN_SWEEP_S:g} s with an oscillating rate setpoint)"
        )
    return segs


def file_size_mb(path: str | Path) -> float:
    p = Path(path)
    return (sum(f.stat().st_size for f in p.iterdir()) if p.is_dir() else p.stat().st_size) / 1e6


__all__ = [
    "GAP_S",
    "MIN_SWEEP_S",
    "IdentifyError",
    "Segment",
    "detect",
    "file_size_mb",
    "read",
    "read_dataflash",
    "read_tlog",
    "read_ulog",
]
