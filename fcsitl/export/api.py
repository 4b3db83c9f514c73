"""Coefficients in, C text out: the export's functional core.

:func:`export_c` takes validated coefficient files (:class:`firmware_model.coeffs.Coefficients`)
and returns, per controller, the files to write and what the guard rails measured. It writes
nothing and compiles nothing; the CLI (:mod:`fcsitl.cli.export`) and the tests do that.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from firmware_model.coeffs import Coefficients

from .. import __version__
from .cgen import CUnit, c_identifier_problem, render_header, render_selftest, render_source
from .check import Accuracy, TestSequence, assess, enforce, reference_sequence
from .errors import ExportError
from .options import PRECISIONS, REALIZATIONS
from .realize import SS_FORMS, SosRealization, StateSpaceRealization, sos_realization, state_space_realization


@dataclass(frozen=True)
class ExportedController:
    """One exported controller: its C files (name → text) and the guard-rail measurements."""

    name: str
    source: str
    coeffs: Coefficients
    realization: str
    ss: StateSpaceRealization | None  #: None for a PID law
    sos: SosRealization | None
    precision: str
    accuracy: Accuracy
    sequence: TestSequence
    files: dict

    def summary(self) -> dict:
        """JSON-ready description (what ``fcsitl export --json`` prints per controller)."""
        a = self.accuracy
        return {
            "name": self.name,
            "source": self.source,
            "sha256": self.coeffs.sha256,
            "method": self.coeffs.method,
            "axis": self.coeffs.axis,
            "order": self.coeffs.order,
            "inputs": self.coeffs.input_names,
            "realization": realization_tag_of(self),
            "realization_note": (
                self.sos.note
                if self.sos is not None
                else (self.ss.note if self.ss is not None else "the PID law itself (firmware_model.control.pid)")
            ),
            "precision": self.precision,
            "files": sorted(self.files),
            "max_err_u": a.max_err_u,
            "max_err_v": a.max_err_v,
            "tol_u": a.tol_u,
            "freq_rel_err": a.freq_rel_err,
            "tol_freq": a.tol_freq,
            "spectral_radius": a.spectral_radius,
            "spectral_radius_aw": a.spectral_radius_aw,
            "selftest_steps": a.steps,
            "selftest_saturated": a.saturated,
        }


def realization_tag_of(e: ExportedController) -> str:
    if e.ss is None:  # a PID law, exported as its own code
        return f"law-{e.coeffs.law.type if e.coeffs.law else '?'}"
    return "sos-df2t" if e.sos is not None else f"ss-{e.ss.form}"


def _sanitize(part: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", str(part)).strip("_").lower() or "x"


def controller_names(coeffs_list, prefix: str | None = None) -> list[str]:
    """C names for the controllers: one pair of files per controller.

    One file: ``prefix`` if given, else ``METHOD_AXIS`` from the file. Several files:
    ``PREFIX_METHOD_AXIS`` (``METHOD_AXIS`` without a prefix). Method and axis are lower-cased
    and any character that cannot appear in a C identifier becomes ``_``; the prefix is used as
    given and must already be a valid C identifier.

    Raises
    ------
    ExportError
        Invalid prefix or resulting name, or two files giving the same name.
    """
    if prefix is not None:
        prob = c_identifier_problem(prefix)
        if prob:
            raise ExportError(f"--prefix: {prob}")
    if len(coeffs_list) == 1 and prefix is not None:
        names = [prefix]
    else:
        names = []
        for c in coeffs_list:
            base = f"{_sanitize(c.method)}_{_sanitize(c.axis)}"
            names.append(f"{prefix}_{base}" if prefix else base)
    seen: dict[str, str] = {}
    for c, n in zip(coeffs_list, names, strict=True):
        prob = c_identifier_problem(n)
        if prob:
            raise ExportError(f"{c.source}: cannot name the controller: {prob}; pass --prefix")
        if n in seen:
            raise ExportError(
                f"{c.source} and {seen[n]} both export as {n!r} (same method and axis); export them "
                "in separate runs with different --prefix"
            )
        seen[n] = c.source
    return names


def export_one(
    coeffs,
    name: str,
    *,
    realization: str = "ss",
    ss_form: str = "auto",
    precision: str = "float32",
    tol_u: float | None = None,
) -> ExportedController:
    """Realize, check and render one controller.

    Parameters
    ----------
    coeffs : firmware_model.coeffs.Coefficients
    name : str
        C identifier prefix of every generated symbol (checked).
    realization : {"ss", "sos"}
    ss_form : {"auto", "balanced", "modal", "file"}
        State-space coordinates. For ``sos`` the file's own ``sos`` is used when present (after
        checking it matches the state space), else the cascade is derived from these coordinates.
    precision : {"float32", "float64"}
    tol_u : float, optional
        Absolute limit on the output error against the float64 runtime; default
        :data:`fcsitl.export.check.TOL_U` times the actuator span.

    Returns
    -------
    ExportedController

    Raises
    ------
    ExportError
        Naming the file and the check: bad name, unsupported controller, unstable rounded
        realization, response deviating beyond the tolerance.
    """
    src = coeffs.source
    prob = c_identifier_problem(name)
    if prob:
        raise ExportError(f"{src}: {prob}")
    if realization not in REALIZATIONS:
        raise ExportError(f"unknown realization {realization!r}; choose ss or sos")
    if ss_form not in SS_FORMS:
        raise ExportError(f"unknown --ss-form {ss_form!r}; choose one of {', '.join(SS_FORMS)}")
    if precision not in PRECISIONS:
        raise ExportError(f"unknown precision {precision!r}")
    if tol_u is not None and not (tol_u > 0):
        raise ExportError(f"--tol must be a positive number, got {tol_u!r}")
    if coeffs.law is not None:
        return _export_law(coeffs, name, realization, precision, tol_u)
    seq = reference_sequence(coeffs)
    try:
        ss = state_space_realization(coeffs.A, coeffs.B, coeffs.C, coeffs.D, coeffs.L, ss_form)
        sos = None
        if realization == "sos":
            sos = sos_realization(ss.A, ss.B, ss.C, ss.D, ss.L, coeffs.doc.get("sos"))
    except ExportError as e:
        raise ExportError(f"{src}: {e}") from None
    acc = assess(coeffs, seq, precision, ss=None if sos is not None else ss, sos=sos, tol_u=tol_u)
    enforce(acc, src)
    unit = _unit(coeffs, name, precision, ss, sos, acc, seq)
    try:
        files = {
            f"{name}.h": render_header(unit),
            f"{name}.c": render_source(unit),
            f"{name}_selftest.c": render_selftest(unit),
        }
    except ExportError as e:
        raise ExportError(f"{src}: {e}") from None
    return ExportedController(name, src, coeffs, realization, ss, sos, precision, acc, seq, files)


def _unit(coeffs, name: str, precision: str, ss, sos, acc: Accuracy, seq: TestSequence, runtime: str = "") -> CUnit:
    """The C unit's data from a coefficient file (``runtime``: the law the code mirrors; empty:
    the state-space controller's, :class:`~.cgen.CUnit`'s default)."""
    doc = coeffs.doc
    out = doc["outputs"][0]
    rate = doc.get("actuator", {}).get("rate_limit_per_s")
    return CUnit(
        name=name,
        precision=precision,
        source=coeffs.source,
        sha256=coeffs.sha256,
        schema_version=int(doc.get("schema_version")),
        fcsitl_version=__version__,
        method=str(doc["method"]),
        axis=str(doc["axis"]),
        airframe=str(doc.get("airframe", "")),
        sample_rate_hz=coeffs.sample_rate_hz,
        dt=coeffs.dt,
        u_min=coeffs.u_min,
        u_max=coeffs.u_max,
        rate_limit_per_s=float(rate) if isinstance(rate, (int, float)) else None,
        inputs=[(i["name"], i.get("unit", "")) for i in doc["inputs"]],
        output=(str(out.get("name", "u")), str(out.get("unit", ""))),
        ss=ss,
        sos=sos,
        accuracy=acc,
        sequence=seq,
        **({"runtime": runtime} if runtime else {}),
    )


def _export_law(coeffs, name: str, realization: str, precision: str, tol_u: float | None) -> ExportedController:
    """A file's PID ``law`` as C (:mod:`fcsitl.export.lawgen`): the law itself, not its linearization."""
    from .lawgen import assess_law, law_sequence, render_law_header, render_law_source

    src = coeffs.source
    if realization != "ss":
        raise ExportError(
            f"{src}: 'law' {coeffs.law.type!r}: --realization {realization} is for state-space controllers; "
            "a PID law is exported as its own code (leave --realization at ss)"
        )
    seq = law_sequence(coeffs)
    acc = assess_law(coeffs, seq, precision, tol_u)
    enforce(acc, src)
    unit = _unit(coeffs, name, precision, None, None, acc, seq, f"firmware_model.control.pid ({coeffs.law.type})")
    files = {
        f"{name}.h": render_law_header(unit, coeffs),
        f"{name}.c": render_law_source(unit, coeffs),
        f"{name}_selftest.c": render_selftest(unit),
    }
    return ExportedController(name, src, coeffs, "law", None, None, precision, acc, seq, files)


def export_c(
    coeffs_list,
    *,
    prefix: str | None = None,
    realization: str = "ss",
    ss_form: str = "auto",
    precision: str = "float32",
    tol_u: float | None = None,
) -> list[ExportedController]:
    """Export several controllers, one pair of files (plus a self-test) per controller.

    All-or-nothing: every controller is realized and checked before anything is returned, so
    a refusal of one leaves no partial set to write.

    Parameters
    ----------
    coeffs_list : sequence of firmware_model.coeffs.Coefficients
    prefix, realization, ss_form, precision, tol_u
        See :func:`controller_names` and :func:`export_one`.

    Returns
    -------
    list of ExportedController
    """
    if not coeffs_list:
        raise ExportError("no coefficient files given")
    names = controller_names(coeffs_list, prefix)
    return [
        export_one(c, n, realization=realization, ss_form=ss_form, precision=precision, tol_u=tol_u)
        for c, n in zip(coeffs_list, names, strict=True)
    ]
