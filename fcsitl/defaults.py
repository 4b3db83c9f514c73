"""What an airframe file did not give, and what stands in for it (pure).

Every optional airframe section has a default: today's simulator (no rotor coupling, first-order
servo, ideal gyro, no transport delay, the firmware's outer loop). A default is fine when the
user means it; said nowhere, it is a silent assumption. :func:`airframe_defaults` lists, once
per section, each default that stands in for data the file does not hold, with what it means
for the analysis; :func:`coupling_missing` says why no coupling limit can be computed (the limit
is a multiple of the typical coupling: without one there is nothing to scale).

Read from the airframe's TOML data (``Airframe.raw``): a key the file gives, even with the
default's value, is the user's data and not listed.
"""

from __future__ import annotations

from firmware_model.axes import AXES

#: the typical-coupling key the coupling limit and --coupling-scale scale
TYPICAL_COUPLING_KEY = "plant.rotor.typical_coupling"


def _has(raw: dict, *path: str) -> bool:
    d = raw
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return False
        d = d[p]
    return True


def coupling_missing(airframe) -> str | None:
    """Why the coupling limit is not computed (None: it is): no typical coupling in the file, or a
    zero one."""
    typ = airframe.plant.rotor.typical_coupling
    if any(typ.values()):
        return None
    src = airframe.source or airframe.name
    if not _has(airframe.raw, "plant", "rotor", "typical_coupling"):
        return (
            f"the airframe ({src}) gives no '{TYPICAL_COUPLING_KEY}' (A_b, B_a): the coupling limit is a multiple "
            "of the typical coupling, so it is not computed, and µ leaves the coupling out"
        )
    return (
        f"'{TYPICAL_COUPLING_KEY}' of the airframe ({src}) is zero: the coupling limit is a multiple of it, so it "
        "is not computed, and µ leaves the coupling out"
    )


def airframe_defaults(airframe) -> list[dict]:
    """Each default standing in for data the file does not give: ``{key, default, means}`` (one
    entry per section; ``means`` one line)."""
    raw = airframe.raw or {}
    out: list[dict] = []

    def add(key: str, default: str, means: str) -> None:
        out.append({"key": key, "default": default, "means": means})

    why = coupling_missing(airframe)
    if why is not None:
        add(TYPICAL_COUPLING_KEY, "none", why)
    if not _has(raw, "plant", "rotor"):
        add(
            "plant.rotor",
            "M_q = L_p = 0, coupling 0, no stabilizer bar",
            "the rotor model is the design model's decoupled axes (no fuselage damping, no cross coupling)",
        )
    elif not _has(raw, "plant", "rotor", "coupling"):
        add("plant.rotor.coupling", "0", "the rotor's cross coupling terms are zero (decoupled axes)")
    no_wn = [a for a in AXES if airframe.plant.servo[a].wn is None]
    if no_wn:
        add(
            "plant.servo." + ("{" + ",".join(no_wn) + "}" if len(no_wn) > 1 else no_wn[0]),
            "first-order servo only",
            "no second-order servo data (natural_frequency_rad_s, damping): a second-order servo is refused; "
            "no backlash, no PWM quantization",
        )
    if not _has(raw, "plant", "sensor"):
        add(
            "plant.sensor",
            "ideal gyro",
            "the gyro is read at the loop rate with no anti-alias filter, latency, scale-factor or cross-axis error",
        )
    if not _has(raw, "airframe", "transport_delay_s"):
        add(
            "airframe.transport_delay_s",
            "0 s",
            "no transport delay of the actuator command unless a scenario or option gives one",
        )
    no_ol = [a for a in AXES if not _has(raw, "axes", a, "outer_loop")]
    if no_ol:
        ax = airframe.axis(no_ol[0])
        add(
            "axes." + ("{" + ",".join(no_ol) + "}" if len(no_ol) > 1 else no_ol[0]) + ".outer_loop",
            f"attitude gain {ax.attitude_gain:g} 1/s, rate limit {ax.rate_cmd_limit:g} rad/s",
            "the attitude loop around the rate controllers uses the firmware's defaults",
        )
    return out


__all__ = ["TYPICAL_COUPLING_KEY", "airframe_defaults", "coupling_missing"]
