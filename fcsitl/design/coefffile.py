"""Build coefficient-file documents (the schema itself is owned by :mod:`firmware_model.coeffs`)."""

from __future__ import annotations

import datetime as _dt
import hashlib
import platform

import control as ct
import numpy as np

import firmware_model.coeffs as schema

from .. import __version__
from ..airframe import Airframe, Axis
from .discretize import Discretized, anti_windup_gain, second_order_sections

RATE_INPUTS = ({"name": "rate_error", "unit": "rad/s"},)
#: the two-input (2-DOF) rate controller's inputs, :data:`firmware_model.coeffs.FORMS` ``two_dof``
TWO_DOF_INPUTS = tuple({"name": n, "unit": schema.KNOWN_INPUTS[n]} for n in schema.FORMS["two_dof"])


def _mat(M) -> list:
    return np.atleast_2d(np.asarray(M, float)).tolist() if np.size(M) else []


def build_document(
    *,
    airframe: Airframe,
    axis: Axis,
    method: str,
    disc: Discretized,
    inputs=RATE_INPUTS,
    design: dict | None = None,
    design_inputs: dict | None = None,
    airframe_text: str | None = None,
) -> dict:
    """A finalized (hashed) coefficient document for one axis's discrete controller.

    Parameters
    ----------
    disc : Discretized
        From :func:`fcsitl.design.discretize.discretize`; its continuous realization and
        discrete system are stored, with an anti-windup observer gain and SOS (SISO).
    inputs : sequence of {"name", "unit"}
        Controller inputs in order (``rate_error`` for the rate loops; DI has three).
    """
    Kc, Kd = disc.Kc, disc.Kd
    rate_hz = 1.0 / disc.dt
    L = anti_windup_gain(Kd.A, Kd.C) if Kd.nstates else np.zeros((0, 1))
    sos = second_order_sections(Kd) if len(inputs) == 1 else None
    is_di = any(i["name"] == "attitude" for i in inputs)
    doc = {
        "airframe": airframe.name,
        "axis": axis.name,
        "method": method,
        "sample_rate_hz": rate_hz,
        "inputs": [dict(i) for i in inputs],
        "outputs": [{"name": axis.input, "unit": "normalized"}],
        "continuous": {
            "A": _mat(Kc.A),
            "B": _mat(Kc.B),
            "C": _mat(Kc.C),
            "D": _mat(Kc.D),
            "realization": disc.realization,
        },
        "discrete": {
            "A": _mat(Kd.A),
            "B": _mat(Kd.B),
            "C": _mat(Kd.C),
            "D": _mat(Kd.D),
            "dt": disc.dt,
            "method": disc.method,
            "prewarp_rad_s": disc.prewarp_rad_s,
            "residualized_modes": disc.residualized,
        },
        "anti_windup": {
            "L": _mat(L) if L.size else [],
            "form": "observer: x+ = A x + B e + L (u_applied - (C x + D e))",
        },
        "sos": sos.tolist() if sos is not None else None,
        "actuator": {"min": axis.u_min, "max": axis.u_max, "rate_limit_per_s": axis.u_rate_limit},
        "outer_loop": None
        if is_di
        else {"attitude_gain_1_s": axis.attitude_gain, "rate_limit_rad_s": axis.rate_cmd_limit},
        "design": design or {},
        "provenance": {
            "fcsitl_version": __version__,
            "python_control_version": ct.__version__,
            "python": platform.python_version(),
            "created_utc": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
            "airframe_source": airframe.source,
            "airframe_sha256": hashlib.sha256(airframe_text.encode()).hexdigest() if airframe_text else None,
            "design_inputs": design_inputs or {},
            "warnings": list(disc.warnings),
        },
    }
    if not L.size:
        doc.pop("anti_windup")
    return schema.finalize(doc)


def continuous_controller(c: schema.Coefficients) -> ct.StateSpace:
    """The continuous controller of a coefficient file (its ``continuous`` section).

    Only the loops the analysis knows are accepted (:data:`firmware_model.coeffs.FORMS`): a rate
    controller, one-input (``[rate_error]``) or two-input (``[rate_cmd, rate]``), or a DI
    controller (method ``di``, inputs ``[attitude_cmd, attitude, rate]``).

    Raises
    ------
    FcsitlError
        When the inputs are none of these forms, a DI layout under another method (or the
        reverse), or the file has no ``continuous`` section.
    """
    from ..errors import FcsitlError

    try:
        form = schema.require_form(c, ("rate_error", "two_dof", "di"), "the analysis")
    except schema.CoefficientFileError as e:
        raise FcsitlError(str(e)) from None
    if (form == "di") != (c.method == "di"):
        raise FcsitlError(
            f"{c.source}: 'inputs' {c.input_names} do not fit a {c.method} controller: the analysis takes a rate "
            f"controller with inputs {list(schema.FORMS['rate_error'])} or {list(schema.FORMS['two_dof'])}, or a DI "
            f"controller (method 'di') with inputs {list(schema.FORMS['di'])}"
        )
    if c.continuous is None:
        raise FcsitlError(f"{c.source}: no 'continuous' section; this file cannot be analyzed in continuous time")
    A, B, C, D = c.continuous
    return ct.ss(A, B, C, D)


def as_two_dof(doc: dict) -> dict:
    """The two-input (``[rate_cmd, rate]``) form of a one-input rate controller's document.

    ``u = K (r − y)`` is ``u = [K, −K] [r; y]``: every ``B`` and ``D`` gets the negated column
    beside it (discrete and continuous), the anti-windup gain is unchanged (it depends on A, C
    only), ``sos`` is dropped (a cascade has one input). It flies the same flights as the
    original (to rounding) and is the reference 2-DOF controller of the tests and of a user
    checking a 2-DOF consumer.

    Raises
    ------
    FcsitlError
        When ``doc`` is not the one-input ``rate_error`` form.
    """
    from ..errors import FcsitlError

    names = [i.get("name") for i in doc.get("inputs", [])]
    if schema.form_of(names) != "rate_error":
        raise FcsitlError(f"'inputs' {names}: only a one-input rate_error controller has a [K, -K] two-input form")
    out = {k: v for k, v in doc.items() if k != "sha256"}
    out["inputs"] = [dict(i) for i in TWO_DOF_INPUTS]
    for key in ("discrete", "continuous"):
        if out.get(key) is None:
            continue
        sec = dict(out[key])
        n = len(sec["A"])
        B = np.asarray(sec["B"], float).reshape(n, 1)
        D = np.asarray(sec["D"], float).reshape(1, 1)
        sec["B"] = _mat(np.hstack([B, -B])) if n else []
        sec["D"] = _mat(np.hstack([D, -D]))
        out[key] = sec
    out["sos"] = None
    out["design"] = {**dict(out.get("design") or {}), "two_dof_of": doc.get("sha256")}
    return schema.finalize(out)
