"""The coefficient file: schema, hashing, writer and validating loader.

The firmware owns this format (it is the consumer); the design tools write it through
:func:`finalize` / :func:`dump`. A coefficient file is JSON::

    {
      "schema": "fcsitl.coefficients",
      "schema_version": 1,
      "airframe": "joker3", "axis": "pitch", "method": "hinf",
      "sample_rate_hz": 400.0,
      "inputs":  [{"name": "rate_error", "unit": "rad/s"}, ...],
      "outputs": [{"name": "delta_e", "unit": "normalized"}],
      "continuous": {"A": [[..]], "B": [[..]], "C": [[..]], "D": [[..]]},
      "discrete":   {"A": .., "B": .., "C": .., "D": .., "dt": 0.0025,
                     "method": "tustin", "prewarp_rad_s": null},
      "anti_windup": {"L": [[..]], "form": "observer"},     # optional
      "sos": [[b0, b1, b2, 1, a1, a2], ...] | null,          # scipy layout, SISO only
      "actuator": {"min": -1.0, "max": 1.0, "rate_limit_per_s": 20.0},
      "outer_loop": {"attitude_gain_1_s": 4.0, "rate_limit_rad_s": 1.0},   # optional
      "design": {...},            # figures: gamma, emax, peaks, ...
      "provenance": {...},        # package version, design inputs
      "sha256": "<hex of the canonical JSON of every other key>"
    }

Input names the runtime knows how to feed (see :data:`KNOWN_INPUTS`); the controller maps its
inputs to one output, the actuator command of its axis.

Limits (docs/coefficient-file.md, "Limits"): a file is read only if it is a regular file of at
most :data:`MAX_FILE_BYTES`, strict UTF-8, nested at most
:data:`firmware_model.inputfile.MAX_DEPTH` levels, every number finite; the controller has at
most :data:`MAX_ORDER` states and a sample rate in [:data:`MIN_RATE_HZ`, :data:`MAX_RATE_HZ`].
Numbers are JSON numbers (``true`` or ``"0.5"`` where a number belongs is refused), and every
message names the file and the key.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeAlias, cast

import numpy as np

from .axes import AXES
from .inputfile import InputFileError, first_non_finite, parse_json, read_text, short
from .lawspec import LawError, LawSpec, parse_law

SCHEMA = "fcsitl.coefficients"
SCHEMA_VERSION = 1

#: relative tolerance of "this file's sample rate is the loop rate" (:func:`rates_match`): the
#: discrete matrices are only valid at their own rate; 1e-9 absorbs decimal round trips only
RATE_RTOL = 1e-9

#: largest coefficient file read [bytes]: a controller of :data:`MAX_ORDER` states written by
#: :func:`dumps` (both realizations, anti-windup gain, sections) takes about 2.1 MB
MAX_FILE_BYTES = 4 * 2**20
#: most states a controller may have: one step of a 200-state controller takes ~30 us in the
#: firmware (about 1 % of the 2.5 ms period at 400 Hz); a 5000-state file (~500 MB of JSON) took
#: 19 s and 1.75 GB to start and 27 ms per step, ten loop periods
MAX_ORDER = 200
#: the loop rates a coefficient file may be discretized at, and the firmware may run [Hz]
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 10_000.0

#: The firmware's outer attitude loop for a file without ``outer_loop`` (DI files, or files
#: written without one): gain [1/s] and rate-command limit [rad/s]. The one definition: the
#: firmware's ATT_GAIN_x / RATE_LIM_x parameter defaults and the airframe loader's default for
#: ``[axes.*.outer_loop]`` come from here (this module imports no MAVLink, so host tools may).
DEFAULT_ATTITUDE_GAIN_1_S = 4.0
DEFAULT_RATE_LIMIT_RAD_S = 1.0
#: ``outer_loop`` keys and the fallback of each
OUTER_LOOP_DEFAULTS = {"attitude_gain_1_s": DEFAULT_ATTITUDE_GAIN_1_S, "rate_limit_rad_s": DEFAULT_RATE_LIMIT_RAD_S}

#: Signals the runtime can feed a controller, with their units.
KNOWN_INPUTS = {
    "rate_error": "rad/s",  # rate command minus measured rate
    "rate_cmd": "rad/s",
    "rate": "rad/s",
    "attitude_error": "rad",
    "attitude_cmd": "rad",
    "attitude": "rad",
}


#: The controller forms a coefficient file may hold, by their inputs in order (the one definition;
#: docs/coefficient-file.md, "Controller forms"). Every consumer asks :func:`form_of` and refuses
#: a form it cannot take with :func:`require_form` (one line naming the ``inputs`` key).
#:
#: * ``rate_error``: the one-input (1-DOF) rate controller, ``u = K (r − y)``;
#: * ``two_dof``: the two-input (2-DOF) rate controller, ``u = K_r r + K_y y`` with inputs
#:   ``[rate_cmd, rate]`` (reference and measurement, each with its own sign: the 1-DOF ``K``
#:   is the 2-DOF ``[K, −K]``);
#: * ``di``: dynamic inversion, inputs ``[attitude_cmd, attitude, rate]`` (its own outer loop).
FORMS: dict[str, tuple[str, ...]] = {
    "rate_error": ("rate_error",),
    "two_dof": ("rate_cmd", "rate"),
    "di": ("attitude_cmd", "attitude", "rate"),
}
#: the rate-controller forms (the firmware's outer attitude loop drives them)
RATE_FORMS = ("rate_error", "two_dof")
#: how far beyond 1 the spectral radius of a law file's linearization may be (its integrator is
#: at exactly 1; eigenvalue rounding)
LAW_RHO_TOL = 1e-9

#: a coefficient document: the parsed JSON object
Doc: TypeAlias = dict[str, Any]


class CoefficientFileError(ValueError):
    """The coefficient file is malformed, of the wrong version, unstable or tampered with."""


def canonical_bytes(doc: Doc) -> bytes:
    """Canonical JSON of ``doc`` without its ``sha256`` key (what the hash covers)."""
    body = {k: v for k, v in doc.items() if k != "sha256"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def content_hash(doc: Doc) -> str:
    return hashlib.sha256(canonical_bytes(doc)).hexdigest()


def _to_list(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, dict):
        return {k: _to_list(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_to_list(v) for v in x]
    return x


def finalize(doc: Doc) -> Doc:
    """Return a JSON-ready copy of ``doc`` with schema keys and its sha256 filled in."""
    out: Doc = _to_list(dict(doc))
    out["schema"] = SCHEMA
    out["schema_version"] = SCHEMA_VERSION
    out.pop("sha256", None)
    out["sha256"] = content_hash(out)
    return out


def dumps(doc: Doc) -> str:
    return json.dumps(finalize(doc), indent=1, allow_nan=False) + "\n"


def dump(doc: Doc, path: str | Path) -> Path:
    """Write a coefficient file atomically (temp file then rename) and return its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(dumps(doc))
    tmp.replace(path)
    return path


@dataclass(frozen=True)
class Coefficients:
    """A validated coefficient file, with its discrete matrices as float64 arrays."""

    doc: Doc
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    L: np.ndarray  # anti-windup observer gain, shape (n, 1); zeros if none
    u_min: float
    u_max: float
    source: str
    #: the file's outer attitude loop {attitude_gain_1_s, rate_limit_rad_s} or None (DI carries its own)
    outer_loop: dict[str, float] | None = None
    #: the ``continuous`` section's (A, B, C, D), validated like the discrete one, or None
    continuous: tuple[np.ndarray, ...] | None = None
    #: the ``law`` section (a PID law the firmware runs instead of the state space), or None
    law: LawSpec | None = None

    @property
    def axis(self) -> str:
        return cast(str, self.doc["axis"])

    @property
    def method(self) -> str:
        return cast(str, self.doc["method"])

    @property
    def input_names(self) -> list[str]:
        return [i["name"] for i in self.doc["inputs"]]

    @property
    def form(self) -> str | None:
        """The controller form (a key of :data:`FORMS`), or None for another input layout."""
        return form_of(self.input_names)

    @property
    def sample_rate_hz(self) -> float:
        return float(self.doc["sample_rate_hz"])

    @property
    def order(self) -> int:
        n: int = self.A.shape[0]
        return n

    @property
    def sha256(self) -> str:
        return cast(str, self.doc["sha256"])


def form_of(input_names: list[str] | tuple[str, ...]) -> str | None:
    """The form (a key of :data:`FORMS`) whose inputs are exactly ``input_names``, else None."""
    names = tuple(input_names)
    for form, inputs in FORMS.items():
        if names == inputs:
            return form
    return None


def refuse_law(c: Coefficients, consumer: str) -> None:
    """Refuse a file whose ``law`` section ``consumer`` cannot run, in one line naming ``law``."""
    if c.law is not None:
        raise CoefficientFileError(
            f"{c.source}: 'law' {c.law.type!r}: {consumer} runs state-space controllers only, not a PID law "
            "(its 'discrete' section is only the law's small-signal linearization)"
        )


def require_form(c: Coefficients, allowed: tuple[str, ...] | list[str], consumer: str) -> str:
    """The form of ``c`` when ``consumer`` takes it; else one line naming the file and ``inputs``.

    Parameters
    ----------
    c : Coefficients
        A validated file.
    allowed : sequence of str
        The forms (keys of :data:`FORMS`) the consumer takes.
    consumer : str
        What refuses, for the message (``"--realization sos"``, ``"the analysis"``).

    Raises
    ------
    CoefficientFileError
        ``"<file>: 'inputs' ['rate_cmd', 'rate'] (the two_dof form) cannot be taken by <consumer>:
        it takes the rate_error form ['rate_error']"``.
    """
    form = c.form
    if form in allowed:
        assert form is not None
        return form
    what = f"the {form} form" if form else "no known form"
    takes = " or ".join(f"the {f} form {list(FORMS[f])}" for f in allowed)
    raise CoefficientFileError(
        f"{c.source}: 'inputs' {c.input_names} ({what}) cannot be taken by {consumer}: it takes {takes}"
    )


def _is_number(v: object) -> bool:
    """A JSON number (``int`` or ``float``; ``true``/``false`` are not numbers)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _positive(doc: Doc, key: str, where: str, source: str) -> float:
    v: Any = doc.get(key)
    if not _is_number(v) or not math.isfinite(v) or v <= 0:
        raise CoefficientFileError(f"{source}: '{where}' must be a positive number, got {short(v)}")
    return float(v)


def _matrix(sec: Doc, key: str, where: str, source: str) -> np.ndarray:
    """``sec[key]`` as a float64 matrix: a list of equally long rows of finite JSON numbers.

    At most :data:`MAX_ORDER` rows and columns (checked before anything is converted).
    """
    name = f"{where}.{key}"
    if key not in sec:
        raise CoefficientFileError(f"{source}: missing '{name}'")
    v = sec[key]
    if not isinstance(v, list) or not all(isinstance(r, list) for r in v):
        raise CoefficientFileError(f"{source}: '{name}' must be a 2-D list of lists (rows), got {short(v)}")
    if not v:
        return np.zeros((0, 0))
    cols = len(v[0])
    if len(v) > MAX_ORDER or cols > MAX_ORDER:
        raise CoefficientFileError(
            f"{source}: '{name}' is {len(v)}x{cols}: a controller may have at most {MAX_ORDER} states "
            "(docs/coefficient-file.md, Limits); reduce its order (fcsitl reduce)"
        )
    for i, row in enumerate(v):
        if len(row) != cols:
            raise CoefficientFileError(
                f"{source}: '{name}' is ragged: row {i} has {len(row)} entries, row 0 has {cols}"
            )
        for j, x in enumerate(row):
            if not _is_number(x):
                raise CoefficientFileError(f"{source}: '{name}[{i}][{j}]' must be a number, got {short(x)}")
    m = np.array(v, dtype=float)
    if not np.all(np.isfinite(m)):
        raise CoefficientFileError(f"{source}: '{name}' has non-finite entries (NaN or Inf)")
    return m


def _state_space(sec: object, where: str, m: int, source: str) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of a ``discrete`` or ``continuous`` section: n states, ``m`` inputs, one output."""
    if not isinstance(sec, dict):
        raise CoefficientFileError(f"{source}: '{where}' must be an object with A, B, C, D, got {short(sec)}")
    A, B, C, D = (_matrix(sec, k, where, source) for k in "ABCD")
    n = A.shape[0]
    if A.shape != (n, n):
        raise CoefficientFileError(f"{source}: '{where}.A' must be square, got {A.shape}")
    if n == 0:
        B = B.reshape(0, m) if B.size == 0 else B
        C = C.reshape(1, 0) if C.size == 0 else C
    if B.shape != (n, m):
        raise CoefficientFileError(f"{source}: '{where}.B' must be {n}x{m} (states x inputs), got {B.shape}")
    if C.shape != (1, n):
        raise CoefficientFileError(f"{source}: '{where}.C' must be 1x{n}, got {C.shape}")
    if D.shape != (1, m):
        raise CoefficientFileError(f"{source}: '{where}.D' must be 1x{m}, got {D.shape}")
    return A, B, C, D


def _check_hash(doc: Doc, source: str) -> None:
    if "sha256" not in doc:
        raise CoefficientFileError(f"{source}: missing 'sha256'")
    try:
        actual = content_hash(doc)
    except (TypeError, ValueError) as e:
        bad = first_non_finite(doc)
        if bad is not None:
            raise CoefficientFileError(f"{source}: '{bad}' is not a finite number (NaN or Inf)") from None
        raise CoefficientFileError(f"{source}: cannot hash content: {e}") from None
    if actual != doc["sha256"]:
        raise CoefficientFileError(
            f"{source}: sha256 mismatch (file says {str(doc['sha256'])[:12]}…, content is {actual[:12]}…): "
            "the file was edited or corrupted after it was written"
        )


def validate(doc: Doc, source: str = "<dict>") -> Coefficients:
    """Check a parsed coefficient document and return :class:`Coefficients`.

    Raises
    ------
    CoefficientFileError
        Naming the file and the key: schema/version, missing key, a wrong type (``true`` or a
        string where a number belongs), shapes, more than :data:`MAX_ORDER` states, a sample
        rate outside [:data:`MIN_RATE_HZ`, :data:`MAX_RATE_HZ`], non-finite or unstable
        discrete matrices, a bad hash.
    """
    if not isinstance(doc, dict):
        raise CoefficientFileError(f"{source}: top level must be a JSON object")
    if doc.get("schema") != SCHEMA:
        raise CoefficientFileError(f"{source}: 'schema' must be {SCHEMA!r}, got {short(doc.get('schema'))}")
    ver = doc.get("schema_version")
    if ver != SCHEMA_VERSION or isinstance(ver, bool):
        raise CoefficientFileError(
            f"{source}: schema_version {short(ver)} is not supported (this firmware reads version {SCHEMA_VERSION})"
        )
    _check_hash(doc, source)
    for key in ("airframe", "axis", "method", "sample_rate_hz", "inputs", "outputs", "discrete", "actuator"):
        if key not in doc:
            raise CoefficientFileError(f"{source}: missing '{key}'")
    if doc["axis"] not in AXES or not isinstance(doc["axis"], str):
        raise CoefficientFileError(f"{source}: 'axis' must be one of {AXES}, got {short(doc['axis'])}")
    for key in ("airframe", "method"):
        if not isinstance(doc[key], str) or not doc[key]:
            raise CoefficientFileError(f"{source}: '{key}' must be a non-empty string, got {short(doc[key])}")
    rate = _positive(doc, "sample_rate_hz", "sample_rate_hz", source)
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise CoefficientFileError(
            f"{source}: 'sample_rate_hz' {rate:g} is outside the loop rates [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz"
        )
    inputs = doc["inputs"]
    if not isinstance(inputs, list) or not inputs:
        raise CoefficientFileError(f"{source}: 'inputs' must be a non-empty list")
    if len(inputs) > len(KNOWN_INPUTS):
        raise CoefficientFileError(
            f"{source}: 'inputs' lists {len(inputs)} signals; the runtime knows {len(KNOWN_INPUTS)}"
        )
    for i, item in enumerate(inputs):
        name = item.get("name") if isinstance(item, dict) else None
        if not isinstance(name, str) or name not in KNOWN_INPUTS:
            raise CoefficientFileError(
                f"{source}: 'inputs[{i}].name' must be one of {sorted(KNOWN_INPUTS)}, got {short(name if isinstance(item, dict) else item)}"
            )
    outs = doc["outputs"]
    if not isinstance(outs, list) or len(outs) != 1 or not isinstance(outs[0], dict):
        raise CoefficientFileError(f"{source}: 'outputs' must list exactly one actuator output (an object)")
    m = len(inputs)
    d = doc["discrete"]
    A, B, C, D = _state_space(d, "discrete", m, source)
    n = A.shape[0]
    dt = _positive(d, "dt", "discrete.dt", source)
    if not rates_match(1.0 / dt, rate):
        raise CoefficientFileError(f"{source}: 'discrete.dt' {dt} s does not match sample_rate_hz {rate}")
    law = _law(doc, source)
    if n:
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        if law is not None:
            # the law's linearization: its integrator is a pole at exactly 1 (bounded by the law's
            # own limit, not by the state space the firmware does not run)
            if rho > 1.0 + LAW_RHO_TOL:
                raise CoefficientFileError(
                    f"{source}: 'discrete' (the law's linearization) has a pole outside the unit circle "
                    f"(spectral radius {rho:.9f})"
                )
        elif rho >= 1.0:
            raise CoefficientFileError(
                f"{source}: discrete controller is unstable (spectral radius {rho:.6f} >= 1); "
                "the firmware only runs stable controllers"
            )
    continuous = None
    if doc.get("continuous") is not None:
        continuous = _state_space(doc["continuous"], "continuous", m, source)
    L = np.zeros((n, 1))
    aw = doc.get("anti_windup")
    if aw is not None:
        if not isinstance(aw, dict):
            raise CoefficientFileError(
                f"{source}: 'anti_windup' must be an object {{\"L\": [[..]]}} or null, got {short(aw)}"
            )
        L = _matrix(aw, "L", "anti_windup", source)
        if n == 0 and L.size == 0:
            L = np.zeros((0, 1))
        if L.shape != (n, 1):
            raise CoefficientFileError(f"{source}: 'anti_windup.L' must be {n}x1, got {L.shape}")
        if n:
            rho = float(np.max(np.abs(np.linalg.eigvals(A - L @ C))))
            if rho >= 1.0:
                raise CoefficientFileError(
                    f"{source}: anti-windup observer A - L C is unstable (spectral radius {rho:.6f})"
                )
    act = doc["actuator"]
    if not isinstance(act, dict) or not all(_is_number(act.get(k)) for k in ("min", "max")):
        got = short({k: act.get(k) for k in ("min", "max")} if isinstance(act, dict) else act)
        raise CoefficientFileError(f"{source}: 'actuator' needs numeric 'min' and 'max', got {got}")
    u_min, u_max = float(act["min"]), float(act["max"])
    if not (math.isfinite(u_min) and math.isfinite(u_max) and u_min < u_max):
        raise CoefficientFileError(f"{source}: actuator limits must be finite with min < max")
    if act.get("rate_limit_per_s") is not None:
        _positive(act, "rate_limit_per_s", "actuator.rate_limit_per_s", source)
    sos = doc.get("sos")
    if sos is not None and (
        not isinstance(sos, list)
        or not all(isinstance(r, list) and len(r) == 6 and all(map(_is_number, r)) for r in sos)
    ):
        raise CoefficientFileError(f"{source}: 'sos' must be null or a list of [b0, b1, b2, 1, a1, a2] numbers")
    for key in ("design", "provenance"):
        if doc.get(key) is not None and not isinstance(doc[key], dict):
            raise CoefficientFileError(f"{source}: '{key}' must be an object, got {short(doc[key])}")
    ol = doc.get("outer_loop")
    if ol is not None:
        if not isinstance(ol, dict):
            raise CoefficientFileError(f"{source}: 'outer_loop' must be an object or null")
        ol = {key: _positive(ol, key, f"outer_loop.{key}", source) for key in OUTER_LOOP_DEFAULTS}
    return Coefficients(doc, A, B, C, D, float(dt), L, u_min, u_max, source, ol, continuous, law)


def _law(doc: Doc, source: str) -> LawSpec | None:
    """The validated ``law`` section (None without one): a two-input file, no anti-windup gain."""
    sec = doc.get("law")
    if sec is None:
        return None
    names = [i.get("name") for i in doc["inputs"]]
    if form_of(names) != "two_dof":
        raise CoefficientFileError(
            f"{source}: 'law' needs the two_dof inputs {list(FORMS['two_dof'])} (reference and measurement), "
            f"got 'inputs' {names}"
        )
    if doc.get("anti_windup") is not None:
        raise CoefficientFileError(
            f"{source}: 'anti_windup' with a 'law': the law has its own integrator limit; remove anti_windup"
        )
    try:
        return parse_law(sec, doc["axis"])
    except LawError as e:
        raise CoefficientFileError(f"{source}: {e}") from None


def loads(text: str, source: str = "<string>") -> Coefficients:
    """Parse and validate the text of a coefficient file (``source`` names it in messages)."""
    try:
        doc = parse_json(text, source, what="coefficient file")
    except InputFileError as e:
        raise CoefficientFileError(str(e)) from None
    return validate(doc, source)


def load(path: str | Path) -> Coefficients:
    """Read and validate a coefficient file (a regular file of at most :data:`MAX_FILE_BYTES`)."""
    try:
        text = read_text(path, max_bytes=MAX_FILE_BYTES, what="coefficient file")
    except InputFileError as e:
        raise CoefficientFileError(str(e)) from None
    return loads(text, str(path))


def rates_match(a_hz: float, b_hz: float) -> bool:
    """Whether two sample rates [Hz] are the same rate (relative tolerance :data:`RATE_RTOL`).

    The one test of "a coefficient file's ``sample_rate_hz`` equals the loop rate" used by the
    firmware, the SITL runner and the design cache.
    """
    return math.isclose(float(a_hz), float(b_hz), rel_tol=RATE_RTOL, abs_tol=0.0)


def check_sample_rate(
    c: Coefficients, loop_rate_hz: float, hint: str = "re-discretize the controller at the loop rate"
) -> None:
    """Refuse a coefficient file discretized at another rate than the loop's.

    Parameters
    ----------
    c : Coefficients
        A validated file (its :attr:`Coefficients.source` names it in the message).
    loop_rate_hz : float
        The loop rate [Hz].
    hint : str
        What the user should do, appended to the message.

    Raises
    ------
    CoefficientFileError
        ``"<file>: sample_rate_hz R does not match the loop rate L Hz; <hint>"``.
    """
    if not rates_match(c.sample_rate_hz, loop_rate_hz):
        raise CoefficientFileError(
            f"{c.source}: sample_rate_hz {c.sample_rate_hz:g} does not match the loop rate {loop_rate_hz:g} Hz; {hint}"
        )


def outer_loop_value(c: Coefficients | None, key: str) -> float:
    """The file's (validated) ``outer_loop[key]``, else :data:`OUTER_LOOP_DEFAULTS` ``[key]``.

    Parameters
    ----------
    c : Coefficients or None
        The active file of an axis (None: the axis has no file).
    key : str
        ``"attitude_gain_1_s"`` [1/s] or ``"rate_limit_rad_s"`` [rad/s].
    """
    ol = c.outer_loop if c is not None else None
    return ol[key] if ol else OUTER_LOOP_DEFAULTS[key]
