"""The check every reported µ and margin carries: its bounds in order (pure).

A lower bound of µ comes from a perturbation that destabilizes (it is exact for the loop it was
found on); an upper bound is a certificate (AB13MD's D-G scalings) - but only for the loop it was
computed on. When the two are computed on different loops (the coupled analysis: AB13MD on the
loop with its perturbation ports sampled, an approximation; the lower bound by bisection on the
exactly discretized loop), or by a rounding, the lower bound can exceed the upper. Then the
upper bound did not bound, and :func:`check_bounds` says so in one line, reports the bounds in
order (the upper raised to the lower: nothing smaller is possible) and the margin on the safe
side (the smaller, ``1 / lower``: the destabilizing perturbation is real).
"""

from __future__ import annotations

import math

#: a lower bound above the upper by less than this (relative) is rounding, not a crossing
CROSS_RTOL = 1e-9


def check_bounds(upper: float, lower: float, *, what: str = "µ", upper_of: str = "", lower_of: str = "") -> dict:
    """The ordered bounds and their check.

    Parameters
    ----------
    upper, lower : the bounds as computed.
    what : the quantity's name in the note.
    upper_of, lower_of : what each bound is of (for the note), e.g. "AB13MD on the sampled-port loop".

    Returns
    -------
    dict
        ``ordered`` (bool: lower <= upper within :data:`CROSS_RTOL`), ``upper``, ``lower`` (in order:
        ``upper = max``), ``computed_upper``, ``computed_lower`` (as given), ``crossed_by``
        (relative excess of the lower bound, 0 when ordered), ``margin`` = 1/upper (the safe side),
        ``margin_bounds`` [1/upper, 1/lower] (ascending), ``decided_by`` (``"upper"`` or ``"lower"``:
        the bound the margin comes from) and ``note`` (one line when the bounds crossed, else None).
    """
    up, lo = float(upper), float(lower)
    crossed = math.isfinite(up) and math.isfinite(lo) and lo > up * (1.0 + CROSS_RTOL)
    hi = max(up, lo) if crossed else up
    note = None
    if crossed:
        of_u = f" ({upper_of})" if upper_of else ""
        of_l = f" ({lower_of})" if lower_of else ""
        note = (
            f"{what} bounds crossed: lower {lo:.6g}{of_l} > upper {up:.6g}{of_u}, by {lo / up - 1.0:.2%}; "
            f"the upper bound did not bound: the margin is the safe side 1/lower = {1.0 / lo:.6g}"
        )

    def inv(x: float) -> float:
        return 1.0 / x if x > 0 else math.inf

    return {
        "ordered": not crossed,
        "upper": hi,
        "lower": lo,
        "computed_upper": up,
        "computed_lower": lo,
        "crossed_by": (lo / up - 1.0) if crossed else 0.0,
        "margin": inv(hi),
        "margin_bounds": [inv(hi), inv(lo)],
        "decided_by": "lower" if crossed else "upper",
        "note": note,
    }


def bounds_entry(chk: dict) -> dict:
    """The part of :func:`check_bounds` a result carries as its ``bounds_check``."""
    return {k: chk[k] for k in ("ordered", "computed_upper", "computed_lower", "crossed_by", "decided_by", "note")}


__all__ = ["CROSS_RTOL", "bounds_entry", "check_bounds"]
