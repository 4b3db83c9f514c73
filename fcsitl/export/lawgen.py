"""C99 for a coefficient file's PID ``law`` (``pid-px4``, ``pid-ardupilot-heli``), with its guard rails.

The generated ``NAME_output`` / ``NAME_update`` / ``NAME_step`` run the firmware's law
(:mod:`firmware_model.control.pid`) operation for operation in the target precision; the
float64 reference is that runtime law itself. The emulation here (numpy scalars in the target
precision, the C's order of operations) decides the export; the compiled self-test then measures
the C. Pure: coefficients in, text and measurements out.
"""

from __future__ import annotations

import numpy as np

from firmware_model.control.pid import Px4RateLaw, linearization, rate_law
from firmware_model.lawspec import (
    ARDUPILOT_LEAK_RATE,
    NAMES,
    PX4,
    PX4_I_FACTOR_RATE_RAD_S,
    PX4_SATURATION_EPS,
    LawSpec,
)

from .cgen import CUnit, c_literal, c_string, comment_safe
from .check import DTYPES, SEQUENCE_SECONDS, Accuracy, TestSequence
from .options import TOL_U
from .realize import freq_grid, rel_freq_error, ss_freq

#: what the frequency-response check of the rounded gains allows (relative; as the state space's)
TOL_FREQ = {"float32": 1e-3, "float64": 1e-9}


def _constants(c) -> dict[str, float]:
    """The law's constants, as the firmware's law object derives them (float64)."""
    law = rate_law(c.law, c.dt, c.u_min, c.u_max)
    if isinstance(law, Px4RateLaw):
        return {
            "KP": law.kp,
            "KI": law.ki,
            "KD": law.kd,
            "FF": law.ff,
            "INT_LIM": law.int_lim,
            "ALPHA": law.alpha,
            "DT": law.dt,
            "I_FACTOR_RATE": PX4_I_FACTOR_RATE_RAD_S,
            "SAT_EPS": PX4_SATURATION_EPS,
        }
    return {
        "KP": law.kp,
        "KI": law.ki,
        "KD": law.kd,
        "FF": law.ff,
        "IMAX": law.imax,
        "ILMI": law.ilmi,
        "LEAK_RATE": ARDUPILOT_LEAK_RATE,
        "ALPHA_T": law.a_t,
        "ALPHA_E": law.a_e,
        "ALPHA_D": law.a_d,
        "DT": law.dt,
        "LEAKY_I": 1.0 if law.leaky else 0.0,
    }


# --------------------------------------------------------------------------- test sequence


def law_sequence(c, seconds: float = SEQUENCE_SECONDS) -> TestSequence:
    """Inputs ``[rate_cmd, rate]`` (float32-representable) and the float64 runtime law's answers.

    Steps and sines of the command with a lagging, noisy measured rate, scaled up (doubled, up
    to 12 times) until at least 5 % of the steps saturate, so the integrator limit, the
    saturation-aware integration (PX4) or the limit flag (ArduPilot) act.
    """
    fs = c.sample_rate_hz
    N = max(30, int(round(seconds * fs)))
    t = np.arange(N) / fs
    rng = np.random.default_rng(20)
    r = 0.2 * np.sign(np.sin(2 * np.pi * 0.6 * t)) + 0.1 * np.sin(2 * np.pi * 2.3 * t)
    y = 0.15 * np.sin(2 * np.pi * 0.6 * t - 0.8) + 0.01 * rng.normal(size=N)
    r[:4] = y[:4] = 0.0
    scale = 1.0
    want = max(1, N // 20)
    for _ in range(12):
        inputs = (scale * np.stack([r, y], axis=1)).astype(np.float32).astype(np.float64)
        v, u = _run_law(c, inputs)
        sat = int(np.sum((v > c.u_max) | (v < c.u_min)))
        if sat >= want:
            break
        scale *= 2.0
    desc = (
        f"{N} steps at {fs:g} Hz: command steps and sines with a lagging noisy measured rate, scaled "
        f"x{scale:g} ({sat} steps with v outside [{c.u_min:g}, {c.u_max:g}])"
    )
    return TestSequence(inputs, v, u, sat, desc)


def _run_law(c, inputs):
    law = rate_law(c.law, c.dt, c.u_min, c.u_max)
    v = np.empty(len(inputs))
    u = np.empty(len(inputs))
    for k, e in enumerate(inputs):
        v[k] = law.output(e)
        u[k] = law.step(e)
    return v, u


# --------------------------------------------------------------------------- emulation


def emulate_law(c, inputs, precision: str):
    """The generated C's law in ``precision`` (numpy scalars, the C's operation order); ``(v, u)``."""
    f = DTYPES[precision]
    K = {k: f(v) for k, v in _constants(c).items()}
    lo, hi = f(c.u_min), f(c.u_max)
    zero, one = f(0.0), f(1.0)
    E = np.asarray(inputs, np.float64).astype(f)
    vs = np.empty(len(E))
    us = np.empty(len(E))
    px4 = c.law.type == PX4
    st = {"integ": zero, "acc": zero, "prev": zero, "fresh": True, "pos": False, "neg": False}
    st.update(target=zero, error=zero, deriv=zero, limit=False)

    def px4_acc(y):
        raw = zero if st["fresh"] else (y - st["prev"]) / K["DT"]
        return st["acc"] + K["ALPHA"] * (raw - st["acc"])

    def ardu_next(r, y):
        i = st["integ"]
        if K["LEAKY_I"] != zero and K["KI"] != zero:
            if i > K["ILMI"]:
                i = i - (i - K["ILMI"]) * K["LEAK_RATE"]
            elif i < -K["ILMI"]:
                i = i - (i + K["ILMI"]) * K["LEAK_RATE"]
        if st["fresh"]:
            tt, err, d = r, r - y, zero
        else:
            tt = st["target"] + K["ALPHA_T"] * (r - st["target"])
            err = st["error"] + K["ALPHA_E"] * ((tt - y) - st["error"])
            d = st["deriv"] + K["ALPHA_D"] * ((err - st["error"]) / K["DT"] - st["deriv"])
        if K["KI"] != zero:
            if not st["limit"] or (i > zero and err < zero) or (i < zero and err > zero):
                i = i + err * K["KI"] * K["DT"]
                i = K["IMAX"] if i > K["IMAX"] else (-K["IMAX"] if i < -K["IMAX"] else i)
        else:
            i = zero
        return tt, err, d, i

    for k, (r, y) in enumerate(E):
        if px4:
            v = K["KP"] * (r - y) + st["integ"] - K["KD"] * px4_acc(y) + K["FF"] * r
        else:
            tt, err, d, i = ardu_next(r, y)
            v = err * K["KP"] + i + d * K["KD"] + tt * K["FF"]
        u = hi if v > hi else (lo if v < lo else v)
        if px4:
            st["acc"] = px4_acc(y)
            st["prev"] = y
            st["fresh"] = False
            err = r - y
            if st["pos"] and err > zero:
                err = zero
            if st["neg"] and err < zero:
                err = zero
            g = err / K["I_FACTOR_RATE"]
            g = one - g * g
            if g < zero:
                g = zero
            i_new = st["integ"] + g * K["KI"] * err * K["DT"]
            if np.isfinite(i_new):
                st["integ"] = (
                    K["INT_LIM"] if i_new > K["INT_LIM"] else (-K["INT_LIM"] if i_new < -K["INT_LIM"] else i_new)
                )
            w = v - u
            st["pos"], st["neg"] = bool(w > K["SAT_EPS"]), bool(w < -K["SAT_EPS"])
        else:
            st["target"], st["error"], st["deriv"], st["integ"] = tt, err, d, i
            st["fresh"] = False
            st["limit"] = bool(u != v)
        vs[k], us[k] = v, u
    return vs, us


def assess_law(c, seq: TestSequence, precision: str, tol_u: float | None = None) -> Accuracy:
    """The guard rails for a law: the emulated C against the runtime; the rounded gains' linear response."""
    span = c.u_max - c.u_min
    tol_u = TOL_U[precision] * span if tol_u is None else float(tol_u)
    v, u = emulate_law(c, seq.inputs, precision)
    with np.errstate(invalid="ignore", over="ignore"):
        err_u = float(np.max(np.abs(u - seq.u)))
        err_v = float(np.max(np.abs(v - seq.v)))
    err_u = err_u if np.isfinite(err_u) else float("inf")
    err_v = err_v if np.isfinite(err_v) else float("inf")
    # the linearization with every gain rounded to the target precision, against float64's
    A, B, C, D = linearization(c.law, c.dt)
    rounded = LawSpec(c.law.type, {k: float(DTYPES[precision](x)) for k, x in c.law.gains.items()})
    Ar, Br, Cr, Dr = linearization(rounded, float(DTYPES[precision](c.dt)))
    th = freq_grid(300)[1:]  # the integrator's pole at z = 1: not at DC
    freq = rel_freq_error(ss_freq(A, B, C, D, th), ss_freq(Ar, Br, Cr, Dr, th), 1e-3)
    keep = [i for i in range(A.shape[0]) if i != (0 if c.law.type == PX4 else 3)]  # the filters' poles
    rho = float(np.max(np.abs(np.linalg.eigvals(Ar[np.ix_(keep, keep)]))))
    return Accuracy(
        precision, err_u, err_v, tol_u, freq, TOL_FREQ[precision], rho, 0.0, len(seq.u), seq.saturated, False
    )


# --------------------------------------------------------------------------- C text


def render_law_header(u: CUnit, c) -> str:
    """``NAME.h`` of a law: macros, the law's constants, the state type and the prototypes."""
    N, M, t, p = u.name, u.macro, u.ctype, u.precision
    law = c.law
    names = NAMES[law.type][c.axis]
    px4 = law.type == PX4
    params = ", ".join(f"{names[k]} {v:g}" for k, v in law.gains.items())
    lines = [
        "/*",
        f" * {N}.h -- {law.type} {comment_safe(u.axis)}-rate law for {comment_safe(u.airframe)}, exported by fcsitl "
        f"{comment_safe(u.fcsitl_version)}.",
        " * Generated file: do not edit; export again from the coefficient file instead.",
        " *",
        f" * Source:       {comment_safe(u.source)}",
        f" *               sha256 {u.sha256}",
        f" * Precision:    {p} ({t}); sample rate {u.sample_rate_hz:g} Hz: call {N}_step exactly at that rate.",
        " * Inputs:       in[0] = rate_cmd [rad/s], in[1] = rate [rad/s] (the measured body rate)",
        f" * Output:       {comment_safe(u.output[0])} [normalized], saturated to [{M}_U_MIN, {M}_U_MAX]",
        f" * Parameters:   {comment_safe(params)}",
        " *",
        " * The law of firmware_model/control/pid.py (docs/design.md, 'PID baselines', cites the autopilot",
        " * source by file and line), operation for operation:",
    ]
    if px4:
        lines += [
            " *   a  = a + ALPHA ((y - y_prev) / DT - a)        (0 on the first call after a reset)",
            " *   v  = KP (r - y) + I - KD a + FF r            (KP, KI, KD = MC_*RATE_K times P, I, D)",
            " *   update: I += f KI e DT clamped to +-INT_LIM, e = r - y clipped to <= 0 (>= 0) while the",
            " *   previous output was saturated high (low), f = max(0, 1 - (e / 400 deg/s)^2).",
        ]
    else:
        lines += [
            " *   I -= (I -+ ILMI) LEAK_RATE beyond +-ILMI (leaky I), then",
            " *   T = T + ALPHA_T (r - T); E = E + ALPHA_E ((T - y) - E); D = D + ALPHA_D ((E - E_prev)/DT - D)",
            " *   (the first call after a reset: T = r, E = r - y, D = 0); I += E KI DT, clamped to +-IMAX,",
            " *   unless the previous output was cut (the limit flag) and I and E have the same sign;",
            " *   v = KP E + I + KD D + FF T.",
        ]
    lines += [
        f" *   {N}_update takes the value actually applied: the saturation it reports is what the law",
        " *   integrates against next cycle.",
        " *",
        f" * Accuracy ({u.accuracy.precision} emulation against the float64 runtime law, {u.accuracy.steps} steps,",
        f" * {u.accuracy.saturated} saturated): max |u error| {u.accuracy.max_err_u:.2e} (limit {u.accuracy.tol_u:.2e});",
        f" * rounded gains move the linear response by {u.accuracy.freq_rel_err:.2e} relative.",
        f" * {N}_selftest.c measures the compiled code itself. Memory: static only, no libm.",
        " */",
        "",
    ]
    guard = f"{M}_FCSITL_H"
    out = "\n".join(lines) + f"#ifndef {guard}\n#define {guard}\n\n"

    def lit(x):
        s = c_literal(x, p)
        return f"({s})" if s.startswith("-") else s

    for key, val in (
        ("SCHEMA_VERSION", str(int(u.schema_version))),
        ("FCSITL_VERSION", c_string(u.fcsitl_version)),
        ("SOURCE_SHA256", c_string(u.sha256)),
        ("METHOD", c_string(u.method)),
        ("AXIS", c_string(u.axis)),
        ("LAW", c_string(law.type)),
        ("REALIZATION", c_string(f"law-{law.type}")),
        ("PRECISION", c_string(p)),
        ("SAMPLE_RATE_HZ", lit(u.sample_rate_hz)),
        ("DT_S", lit(u.dt)),
        ("U_MIN", lit(u.u_min)),
        ("U_MAX", lit(u.u_max)),
        ("N_INPUTS", "2"),
        ("IN_RATE_CMD", "0"),
        ("IN_RATE", "1"),
        ("EXPORT_MAX_ERR", c_literal(u.accuracy.max_err_u, "float64")),
        ("EXPORT_TOL", c_literal(u.accuracy.tol_u, "float64")),
    ):
        out += f"#define {M}_{key} {val}\n"
    out += "\n/* the law's constants, as the firmware derives them from the parameters */\n"
    for key, val in _constants(c).items():
        out += f"static const {t} {N}_{key} = {c_literal(val, p)};\n"
    if px4:
        state = f"    {t} integ;     /* I */\n    {t} acc;       /* filtered derivative of the measured rate */\n"
        state += f"    {t} rate_prev;\n    int fresh;     /* no previous rate yet */\n    int sat_pos, sat_neg; /* previous output saturated */\n"
    else:
        state = f"    {t} target, error, deriv, integ;\n    int limit;     /* previous output cut */\n    int fresh;\n"
    out += f"\ntypedef struct {{\n{state}}} {N}_state_t;\n\n"
    out += (
        f'#ifdef __cplusplus\nextern "C" {{\n#endif\n\n'
        f"void {N}_init({N}_state_t *s);\nvoid {N}_reset({N}_state_t *s);\n"
        f"/* unsaturated command from the state and in[0] = rate_cmd, in[1] = rate; the state is unchanged */\n"
        f"{t} {N}_output(const {N}_state_t *s, const {t} *in);\n"
        f"/* advance one sample; u_applied is the actuator value actually applied */\n"
        f"void {N}_update({N}_state_t *s, const {t} *in, {t} u_applied);\n"
        f"/* output, saturate to [{M}_U_MIN, {M}_U_MAX], update; returns the saturated command */\n"
        f"{t} {N}_step({N}_state_t *s, const {t} *in);\n\n"
        f"#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {guard} */\n"
    )
    return out


def render_law_source(u: CUnit, c) -> str:
    """``NAME.c`` of a law."""
    N, M, t = u.name, u.macro, u.ctype
    z = "0.0f" if u.precision == "float32" else "0.0"
    one = "1.0f" if u.precision == "float32" else "1.0"
    head = (
        f"/* {N}.c -- {c.law.type} law of {N}.h, exported by fcsitl {comment_safe(u.fcsitl_version)}. "
        "Generated file: do not edit. */\n"
        f'#include "{N}.h"\n\n'
    )
    clamp = f"static {t} {N}_clamp({t} x, {t} lim)\n{{\n    return x > lim ? lim : (x < -lim ? -lim : x);\n}}\n\n"
    if c.law.type == PX4:
        body = (
            f"void {N}_reset({N}_state_t *s)\n{{\n    s->integ = {z};\n    s->acc = {z};\n    s->rate_prev = {z};\n"
            f"    s->fresh = 1;\n    s->sat_pos = 0;\n    s->sat_neg = 0;\n}}\n\n"
            + clamp
            + f"static {t} {N}_acc(const {N}_state_t *s, {t} y)\n{{\n"
            f"    const {t} raw = s->fresh ? {z} : (y - s->rate_prev) / {N}_DT;\n"
            f"    return s->acc + {N}_ALPHA * (raw - s->acc);\n}}\n\n"
            f"{t} {N}_output(const {N}_state_t *s, const {t} *in)\n{{\n"
            f"    const {t} r = in[0], y = in[1];\n"
            f"    return {N}_KP * (r - y) + s->integ - {N}_KD * {N}_acc(s, y) + {N}_FF * r;\n}}\n\n"
            f"void {N}_update({N}_state_t *s, const {t} *in, {t} u_applied)\n{{\n"
            f"    const {t} r = in[0], y = in[1];\n"
            f"    const {t} v = {N}_output(s, in);\n"
            f"    {t} err = r - y, f, i_new, w;\n"
            f"    s->acc = {N}_acc(s, y);\n    s->rate_prev = y;\n    s->fresh = 0;\n"
            f"    if (s->sat_pos && err > {z}) {{\n        err = {z};\n    }}\n"
            f"    if (s->sat_neg && err < {z}) {{\n        err = {z};\n    }}\n"
            f"    f = err / {N}_I_FACTOR_RATE;\n    f = {one} - f * f;\n    if (f < {z}) {{\n        f = {z};\n    }}\n"
            f"    i_new = s->integ + f * {N}_KI * err * {N}_DT;\n"
            f"    if (i_new - i_new == {z}) {{ /* finite (no libm) */\n        s->integ = {N}_clamp(i_new, {N}_INT_LIM);\n    }}\n"
            f"    w = v - u_applied;\n    s->sat_pos = w > {N}_SAT_EPS;\n    s->sat_neg = w < -{N}_SAT_EPS;\n}}\n\n"
        )
    else:
        body = (
            f"void {N}_reset({N}_state_t *s)\n{{\n    s->target = {z};\n    s->error = {z};\n    s->deriv = {z};\n"
            f"    s->integ = {z};\n    s->limit = 0;\n    s->fresh = 1;\n}}\n\n"
            + clamp
            + f"static void {N}_next(const {N}_state_t *s, {t} r, {t} y, {t} *T, {t} *E, {t} *D, {t} *I)\n{{\n"
            f"    {t} i = s->integ;\n"
            f"    if ({N}_LEAKY_I != {z} && {N}_KI != {z}) {{\n"
            f"        if (i > {N}_ILMI) {{\n            i = i - (i - {N}_ILMI) * {N}_LEAK_RATE;\n"
            f"        }} else if (i < -{N}_ILMI) {{\n            i = i - (i + {N}_ILMI) * {N}_LEAK_RATE;\n        }}\n    }}\n"
            f"    {t} tt, e, d;\n"
            f"    if (s->fresh) {{\n        tt = r;\n        e = r - y;\n        d = {z};\n    }} else {{\n"
            f"        tt = s->target + {N}_ALPHA_T * (r - s->target);\n"
            f"        e = s->error + {N}_ALPHA_E * ((tt - y) - s->error);\n"
            f"        d = s->deriv + {N}_ALPHA_D * ((e - s->error) / {N}_DT - s->deriv);\n    }}\n"
            f"    if ({N}_KI != {z}) {{\n"
            f"        if (!s->limit || (i > {z} && e < {z}) || (i < {z} && e > {z})) {{\n"
            f"            i = {N}_clamp(i + e * {N}_KI * {N}_DT, {N}_IMAX);\n        }}\n"
            f"    }} else {{\n        i = {z};\n    }}\n"
            f"    *T = tt;\n    *E = e;\n    *D = d;\n    *I = i;\n}}\n\n"
            f"{t} {N}_output(const {N}_state_t *s, const {t} *in)\n{{\n"
            f"    {t} T, E, D, I;\n    {N}_next(s, in[0], in[1], &T, &E, &D, &I);\n"
            f"    return E * {N}_KP + I + D * {N}_KD + T * {N}_FF;\n}}\n\n"
            f"void {N}_update({N}_state_t *s, const {t} *in, {t} u_applied)\n{{\n"
            f"    const {t} v = {N}_output(s, in);\n"
            f"    {N}_next(s, in[0], in[1], &s->target, &s->error, &s->deriv, &s->integ);\n"
            f"    s->fresh = 0;\n    s->limit = u_applied != v;\n}}\n\n"
        )
    tail = (
        f"void {N}_init({N}_state_t *s)\n{{\n    {N}_reset(s);\n}}\n\n"
        f"{t} {N}_step({N}_state_t *s, const {t} *in)\n{{\n"
        f"    const {t} v = {N}_output(s, in);\n"
        f"    const {t} u = (v > {M}_U_MAX) ? {M}_U_MAX : ((v < {M}_U_MIN) ? {M}_U_MIN : v);\n"
        f"    {N}_update(s, in, u);\n    return u;\n}}\n"
    )
    return head + body + tail
