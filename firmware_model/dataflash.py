"""ArduPilot DataFlash (``.bin``) log writer: the firmware's flight log in the format the
ArduPilot tools read (pymavlink's ``DFReader`` / ``mavlogdump.py``, MAVExplorer, UAV Log Viewer,
the WebTools system-identification page). docs/firmware.md, "DataFlash log".

The format's facts, from ArduPilot ``libraries/AP_Logger/LogStructure.h`` (and the messages'
``@LoggerMessage`` definitions next to the code that writes them):

* every record is ``0xA3 0x95 <type>`` followed by its fields, little-endian and packed
  (``LOG_PACKET_HEADER``, ``HEAD_BYTE1`` / ``HEAD_BYTE2``);
* type 128 is ``FMT`` (``LOG_FORMAT_MSG``, "must remain #128"): ``BBnNZ`` =
  ``Type,Length,Name,Format,Columns``; it defines every other type of the file, including
  itself, and ``Length`` counts the 3 header bytes;
* ``UNIT`` (``QbZ``: ``TimeUS,Id,Label``), ``MULT`` (``Qbd``: ``TimeUS,Id,Mult``) and ``FMTU``
  (``QBNN``: ``TimeUS,FmtType,UnitIds,MultIds``) give each field of a type a unit and a
  multiplier by one character each (``log_Units``, ``log_Multipliers``);
* the format characters (the comment at the top of LogStructure.h): ``b B h H i I f d`` the C
  types, ``n N Z`` char[4], char[16], char[64], ``c C e E`` int16/uint16/int32/uint32 × 100,
  ``L`` latitude/longitude int32 × 1e7, ``M`` flight mode uint8, ``q Q`` int64/uint64, ``a``
  int16[32];
* names are at most 4 characters, formats 16, labels 64 (``LS_NAME_SIZE`` etc. less the nul).

The record definitions below (:data:`STANDARD_FORMATS`: PARM, MSG, ATT, RATE, PIDR, PIDP,
SIDS, SIDD, ARM, MODE) carry ArduPilot's own names, formats, labels, units and multipliers, so a
tool that knows ArduCopter's messages reads ours. Any other code can define and write records
of its own (:meth:`DataFlashWriter.define`, :meth:`DataFlashWriter.write`).

:func:`encode_record` and :func:`format_struct` are pure; :class:`DataFlashWriter` is the thin
file shell (buffered writes, a temporary name renamed when closed, so a reader sees a whole file
or none; :meth:`DataFlashWriter.flush` makes what is written so far readable).
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, BinaryIO, Protocol

HEAD1 = 0xA3  #: first header byte (HEAD_BYTE1)
HEAD2 = 0x95  #: second header byte (HEAD_BYTE2)
FMT_TYPE = 128  #: LOG_FORMAT_MSG: the type of FMT itself
MAX_NAME = 4
MAX_FORMAT = 16
MAX_LABELS = 64

#: format character -> (struct code, scale applied when writing): LogStructure.h's table
FORMAT_CHARS: dict[str, tuple[str, float | None]] = {
    "a": ("32h", None),
    "b": ("b", None),
    "B": ("B", None),
    "h": ("h", None),
    "H": ("H", None),
    "i": ("i", None),
    "I": ("I", None),
    "f": ("f", None),
    "d": ("d", None),
    "n": ("4s", None),
    "N": ("16s", None),
    "Z": ("64s", None),
    "c": ("h", 100.0),
    "C": ("H", 100.0),
    "e": ("i", 100.0),
    "E": ("I", 100.0),
    "L": ("i", 1e7),
    "M": ("B", None),
    "q": ("q", None),
    "Q": ("Q", None),
}
_STRINGS = {"n": 4, "N": 16, "Z": 64}

#: unit characters used here -> label (log_Units; "all units here should be base units")
UNITS: dict[str, str] = {
    "-": "",
    "#": "instance",
    "d": "deg",
    "E": "rad/s",
    "h": "degheading",
    "k": "deg/s",
    "o": "m/s/s",
    "r": "rad",
    "s": "s",
    "z": "Hz",
}
#: multiplier characters used here -> multiplier (log_Multipliers; '-' is 0: no multiplier)
MULTIPLIERS: dict[str, float] = {"-": 0.0, "?": 1.0, "0": 1.0, "B": 1e-2, "C": 1e-3, "F": 1e-6}


class DataFlashError(ValueError):
    """A record definition or a record that the format cannot hold."""


@dataclass(frozen=True)
class LogFormat:
    """One record type: ArduPilot's ``LogStructure`` entry (without the type id, given by the writer).

    ``units`` and ``mults`` have one character per field (``UNITS``, ``MULTIPLIERS``), or are
    empty (no FMTU record is written for the type).
    """

    name: str
    fmt: str
    labels: str
    units: str = ""
    mults: str = ""

    def check(self) -> None:
        """Raise :class:`DataFlashError` unless the format fits the file format's limits."""
        n = len(self.fmt)
        if not (0 < len(self.name) <= MAX_NAME) or not self.name.isascii():
            raise DataFlashError(f"{self.name!r}: a record name has 1 to {MAX_NAME} ASCII characters")
        if n > MAX_FORMAT or any(c not in FORMAT_CHARS for c in self.fmt):
            raise DataFlashError(f"{self.name}: format {self.fmt!r}: at most {MAX_FORMAT} of {''.join(FORMAT_CHARS)}")
        if len(self.labels) > MAX_LABELS or len(self.labels.split(",")) != n:
            raise DataFlashError(f"{self.name}: {n} fields need {n} comma-separated labels of {MAX_LABELS} characters")
        for what, ids, known in (("units", self.units, UNITS), ("mults", self.mults, MULTIPLIERS)):
            if ids and (len(ids) != n or any(c not in known for c in ids)):
                raise DataFlashError(f"{self.name}: {what} {ids!r}: one of {''.join(known)} per field")


def format_struct(fmt: str) -> struct.Struct:
    """The packed little-endian struct of a record's fields (without the 3 header bytes)."""
    return struct.Struct("<" + "".join(FORMAT_CHARS[c][0] for c in fmt))


def _field(c: str, v: object) -> object:
    if c in _STRINGS:
        b = v.encode("ascii", "replace") if isinstance(v, str) else bytes(v)  # type: ignore[call-overload]
        return b[: _STRINGS[c]]
    scale = FORMAT_CHARS[c][1]
    if scale is not None:
        return int(round(float(v) * scale))  # type: ignore[arg-type]
    if c in "fd":
        return float(v)  # type: ignore[arg-type]
    return int(v)  # type: ignore[call-overload]


def encode_record(type_id: int, fmt: str, values: Sequence[object], packer: struct.Struct | None = None) -> bytes:
    """One record: header, type and ``values`` packed by ``fmt`` (strings nul-padded; ``c C e E L``
    scaled as LogStructure.h says; ``a``: a sequence of 32 integers)."""
    if len(values) != len(fmt):
        raise DataFlashError(f"type {type_id}: {len(fmt)} fields, {len(values)} values")
    p = packer or format_struct(fmt)
    flat: list[object] = []
    for c, v in zip(fmt, values, strict=True):
        if c == "a":
            flat.extend(int(x) for x in v)  # type: ignore[attr-defined]
        else:
            flat.append(_field(c, v))
    try:
        return bytes((HEAD1, HEAD2, type_id)) + p.pack(*flat)
    except struct.error as e:
        raise DataFlashError(f"type {type_id} ({fmt}): {e}") from None


FMT = LogFormat("FMT", "BBnNZ", "Type,Length,Name,Format,Columns", "-b---", "-----")
UNIT = LogFormat("UNIT", "QbZ", "TimeUS,Id,Label", "s--", "F--")
FMTU = LogFormat("FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds", "s---", "F---")
MULT = LogFormat("MULT", "Qbd", "TimeUS,Id,Mult", "s--", "F--")
PARM = LogFormat("PARM", "QNff", "TimeUS,Name,Value,Default", "s---", "F---")
MSG = LogFormat("MSG", "QZ", "TimeUS,Message", "s-", "F-")
#: AP_AHRS/LogStructure.h: desired and achieved attitude [deg]
ATT = LogFormat("ATT", "QffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF", "sddddhh-", "F000000-")
#: AC_AttitudeControl/LogStructure.h: rate targets and gyro [deg/s], outputs (normalized)
RATE = LogFormat(
    "RATE",
    "Qfffffffffffff",
    "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew",
    "skk-kk-kk-oo--",
    "F?????????BB--",
)
_PID = ("QfffffffffB", "TimeUS,Tar,Act,Err,P,I,D,FF,Dmod,SRate,Limit", "s----------", "F----------")
PIDR = LogFormat("PIDR", *_PID)  #: roll rate loop (LogStructure.h PID_FMT / PID_LABELS), rad/s
PIDP = LogFormat("PIDP", *_PID)  #: pitch rate loop
#: ArduCopter/Log.cpp (mode_systemid): the sweep's settings, once per sweep
SIDS = LogFormat("SIDS", "QBfffffff", "TimeUS,Ax,Mag,FSt,FSp,TFin,TC,TR,TFout", "s--ssssss", "F--------")
#: ArduCopter/Log.cpp: one sample of the sweep (Gx..: deg/s, Ax..: m/s/s)
SIDD = LogFormat("SIDD", "Qfffffffff", "TimeUS,Time,Targ,F,Gx,Gy,Gz,Ax,Ay,Az", "ss-zkkkooo", "F---------")
#: LogStructure.h log_Arm_Disarm
ARM = LogFormat("ARM", "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method", "s----", "F----")
#: LogStructure.h log_Mode
MODE = LogFormat("MODE", "QMBB", "TimeUS,Mode,ModeNum,Rsn", "s---", "F---")

#: defined at the start of every log written here (FMT first, then the order here)
STANDARD_FORMATS: tuple[LogFormat, ...] = (UNIT, FMTU, MULT, PARM, MSG, ATT, RATE, PIDR, PIDP, SIDS, SIDD, ARM, MODE)

_FIRST_ID = 64  #: ids handed out from here (ArduPilot keeps 0..63 for vehicle messages)


def _fmt_record(type_id: int, f: LogFormat, length: int) -> bytes:
    return encode_record(FMT_TYPE, FMT.fmt, (type_id, length, f.name, f.fmt, f.labels))


class DataFlashWriter:
    """Writes one ``.bin`` log: FMT/UNIT/MULT/FMTU of :data:`STANDARD_FORMATS` at open, then records.

    Parameters
    ----------
    path : str
        The log file; written as ``path + ".tmp"`` and renamed to ``path`` by :meth:`close`.
    formats : extra record types to define at the start (more can be defined later).
    buffer_bytes : the file's write buffer [bytes] (one ``write(2)`` per this many bytes).
    """

    def __init__(self, path: str, formats: Iterable[LogFormat] = (), buffer_bytes: int = 1 << 16) -> None:
        self.path = path
        self.tmp = path + ".tmp"
        self._f: BinaryIO | None = open(self.tmp, "wb", buffering=buffer_bytes)
        self._ids: dict[str, int] = {FMT.name: FMT_TYPE}
        self._fmts: dict[str, tuple[int, str, struct.Struct]] = {FMT.name: (FMT_TYPE, FMT.fmt, format_struct(FMT.fmt))}
        self._next_id = _FIRST_ID
        self.counts: dict[str, int] = {}  #: records written per name
        self.bytes_written = 0
        self._emit(_fmt_record(FMT_TYPE, FMT, 3 + format_struct(FMT.fmt).size), "FMT")
        for f in STANDARD_FORMATS:
            self._define_fmt(f)
        for c, label in UNITS.items():
            self.write("UNIT", 0, c.encode()[0], label)
        for c, mult in MULTIPLIERS.items():
            self.write("MULT", 0, c.encode()[0], mult)
        self._fmtu(FMT)
        for f in STANDARD_FORMATS:
            self._fmtu(f)
        for f in formats:
            self.define(f)

    # ------------------------------------------------------------------ definitions
    def _define_fmt(self, f: LogFormat) -> int:
        f.check()
        if f.name in self._ids:
            raise DataFlashError(f"{f.name}: already defined")
        while self._next_id in (FMT_TYPE, 255) or self._next_id in self._ids.values():
            self._next_id += 1
        if self._next_id > 254:
            raise DataFlashError(f"{f.name}: no record type id left (at most {254 - _FIRST_ID} types)")
        tid = self._next_id
        self._next_id += 1
        packer = format_struct(f.fmt)
        self._ids[f.name] = tid
        self._fmts[f.name] = (tid, f.fmt, packer)
        self._emit(_fmt_record(tid, f, 3 + packer.size), "FMT")
        return tid

    def _fmtu(self, f: LogFormat) -> None:
        if f.units and f.mults:
            self.write("FMTU", 0, self._ids[f.name], f.units, f.mults)

    def define(self, f: LogFormat) -> int:
        """Define a record type (its FMT and FMTU records); returns its type id."""
        tid = self._define_fmt(f)
        self._fmtu(f)
        return tid

    def defined(self, name: str) -> bool:
        return name in self._ids

    # ------------------------------------------------------------------ records
    def _emit(self, rec: bytes, name: str) -> None:
        if self._f is None:
            raise DataFlashError("the log is closed")
        self._f.write(rec)
        self.bytes_written += len(rec)
        self.counts[name] = self.counts.get(name, 0) + 1

    def write(self, name: str, *values: object) -> None:
        """One record of a defined type; ``values`` in the order of its labels (TimeUS first for
        most types: microseconds of the firmware clock)."""
        try:
            tid, fmt, packer = self._fmts[name]
        except KeyError:
            raise DataFlashError(f"{name}: not defined (define() it first)") from None
        self._emit(encode_record(tid, fmt, values, packer), name)

    def write_numbers(self, name: str, *values: float) -> None:
        """One record of a type made only of numeric fields without a scale (``b B h H i I f d M
        q Q``), values already of the field's kind: packed directly (the per-cycle records)."""
        tid, _fmt, packer = self._fmts[name]
        self._emit(bytes((HEAD1, HEAD2, tid)) + packer.pack(*values), name)

    def block_packer(self, names: Sequence[str]) -> struct.Struct:
        """One struct for a run of records of numeric types (``names`` in order), each record's
        header a 3-byte string field first: :meth:`write_block` packs them in one call."""
        parts = []
        for n in names:
            parts.append("3s" + self._fmts[n][2].format[1:])
        return struct.Struct("<" + "".join(parts))

    def header(self, name: str) -> bytes:
        """The 3 header bytes of a record of type ``name``."""
        return bytes((HEAD1, HEAD2, self._fmts[name][0]))

    def write_block(self, names: Sequence[str], packer: struct.Struct, values: Sequence[object]) -> None:
        """Records ``names`` packed by :meth:`block_packer` (``values``: for each record its
        :meth:`header`, then its fields), written at once."""
        if self._f is None:
            raise DataFlashError("the log is closed")
        rec = packer.pack(*values)
        self._f.write(rec)
        self.bytes_written += len(rec)
        c = self.counts
        for n in names:
            c[n] = c.get(n, 0) + 1

    def parameter(self, time_us: int, name: str, value: float, default: float) -> None:
        self.write("PARM", time_us, name, value, default)

    def message(self, time_us: int, text: str) -> None:
        self.write("MSG", time_us, text[:64])

    def flush(self) -> None:
        """Hand what is buffered to the kernel (a reader of ``tmp`` then sees it)."""
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        """Flush, close and rename the file to its final name (idempotent)."""
        f, self._f = self._f, None
        if f is None:
            return
        f.close()
        os.replace(self.tmp, self.path)

    def abandon(self) -> None:
        """Close without renaming (a run that failed before it flew)."""
        f, self._f = self._f, None
        if f is not None:
            f.close()


_RAD2DEG = 180.0 / math.pi


class Pair(Protocol):
    """Roll, pitch values: a sequence or a NumPy array."""

    def __getitem__(self, i: int, /) -> Any: ...


CYCLE_RECORDS = ("ATT", "RATE", "PIDR", "PIDP")


def cycle_records(
    w: DataFlashWriter,
    time_us: int,
    att_cmd: Pair,
    att: Pair,
    yaw: float,
    rate_cmd: Pair,
    rate: Pair,
    yaw_rate: float,
    u: Pair,
    saturated: Pair,
) -> None:
    """ATT, RATE, PIDR and PIDP of one control cycle (inputs in rad, rad/s, normalized outputs;
    axis order roll, pitch), packed and written in one call. ATT and RATE are in degrees as
    ArduPilot logs them; PIDR/PIDP are in rad/s as AC_PID logs them. A state-space controller has
    no P/I/D split: its whole output is logged as ``P`` (I, D, FF 0, Dmod 1), and ``Limit`` is 1
    while the output is saturated."""
    cache = w.__dict__.get("_cycle_block")
    if cache is None:
        cache = w.__dict__["_cycle_block"] = (w.block_packer(CYCLE_RECORDS), [w.header(n) for n in CYCLE_RECORDS])
    packer, (h_att, h_rate, h_pidr, h_pidp) = cache
    d = _RAD2DEG
    yaw_deg = (yaw * d) % 360.0
    r0, r1, q0, q1, u0, u1 = rate_cmd[0], rate_cmd[1], rate[0], rate[1], u[0], u[1]
    # fmt: off
    w.write_block(CYCLE_RECORDS, packer, (
        h_att, time_us, att_cmd[0] * d, att[0] * d, att_cmd[1] * d, att[1] * d, yaw_deg, yaw_deg, 0,
        h_rate, time_us, r0 * d, q0 * d, u0, r1 * d, q1 * d, u1, 0.0, yaw_rate * d, 0.0, 0.0, 0.0, 0.0, 0.0,
        h_pidr, time_us, r0, q0, r0 - q0, u0, 0.0, 0.0, 0.0, 1.0, 0.0, 1 if saturated[0] else 0,
        h_pidp, time_us, r1, q1, r1 - q1, u1, 0.0, 0.0, 0.0, 1.0, 0.0, 1 if saturated[1] else 0,
    ))
    # fmt: on


__all__ = [
    "ARM",
    "ATT",
    "CYCLE_RECORDS",
    "FMT",
    "FMTU",
    "FMT_TYPE",
    "FORMAT_CHARS",
    "MODE",
    "MSG",
    "MULT",
    "MULTIPLIERS",
    "PARM",
    "PIDP",
    "PIDR",
    "RATE",
    "SIDD",
    "SIDS",
    "STANDARD_FORMATS",
    "UNIT",
    "UNITS",
    "DataFlashError",
    "DataFlashWriter",
    "LogFormat",
    "cycle_records",
    "encode_record",
    "format_struct",
]
