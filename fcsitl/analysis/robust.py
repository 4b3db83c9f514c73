"""NP / RS / RP of a rate controller in one call, and the µ plots (thesis figures 28-31).

``robust_analysis(axis, K)`` closes ``M = F_l(P, K)`` (inputs [pertin(3), d], outputs
[pertout(3), e_p, e_u]) and returns

* ``np_peak``: ``max_ω σ̄(M22(jω))`` (the weighted mixed sensitivity from d to [e_p, e_u]),
* ``rs``: robust stability against the three real parameters (:func:`robstab.robstab_M`),
* ``rp``: µ of M for ``diag(δm, δc, δk, Δp)`` with the full complex ``1 × 2`` performance block,
  upper bound AB13MD; lower bound on the grid the better of power iteration and the real-parameter
  sign vertices (:func:`mu.vertex_lower_batch`), and at the peak the worst-case-gain polish.

Each peak is refined to a relative frequency accuracy of 1e-5 in log ω (NP and RS by golden
section, RP by Brent's method on AB13MD, :func:`mu.upper_peak`).
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

from ..airframe import resolve_axis
from ..errors import FcsitlError
from .mu import (
    RP_BLOCKS,
    FrequencyResponder,
    bounds_entry,
    check_bounds,
    mu_lower,
    power_lower_batch,
    refine_peak,
    upper_peak,
    vertex_lower_batch,
)
from .robstab import check_nominal_stable, default_omega, robstab_M

__all__ = ["robust_analysis", "robust_analysis_M", "plot_mu", "strip_curves"]


def robust_analysis_M(
    M: ct.StateSpace, *, omega=None, n_freq: int = 400, rtol: float = 1e-5, polish: bool = True
) -> dict:
    """NP / RS / RP of a closed loop ``M`` (inputs [pertin(3), d], outputs [pertout(3), e_p, e_u]).

    See :func:`robust_analysis` for the returned dict.
    """
    if M.ninputs != 4 or M.noutputs != 5:
        raise FcsitlError(
            f"M must have 4 inputs [pertin(3), d] and 5 outputs [pertout(3), e_p, e_u]; got "
            f"{M.ninputs} inputs, {M.noutputs} outputs (build it with fcsitl.models.generalized.close_loop)"
        )
    check_nominal_stable(M)
    omega = default_omega(n_freq) if omega is None else np.asarray(omega, float)
    resp = FrequencyResponder(M)
    Mf = resp(omega)

    # nominal performance
    npc = np.linalg.norm(Mf[:, 3:5, 3], axis=1)
    np_pk, np_w = refine_peak(lambda w: float(np.linalg.norm(resp.at(w)[3:5, 3])), omega, npc, rtol=rtol)

    # robust stability
    rs = robstab_M(M[[0, 1, 2], [0, 1, 2]], omega, M=M, rtol=rtol)

    # robust performance: AB13MD on the grid (the reported upper curve), the peak refined
    rp_up, rp_w, up = upper_peak(resp, omega, RP_BLOCKS, rtol=rtol)
    lo = vertex_lower_batch(Mf, RP_BLOCKS)[0]
    weak = np.flatnonzero(lo < 0.999 * up)  # power iteration where the vertex bound is not tight
    if weak.size:
        lo_p, _ = power_lower_batch(Mf[weak], RP_BLOCKS, n_starts=1)
        lo[weak] = np.maximum(lo[weak], lo_p)
    Zpk = resp.at(rp_w)
    lv, Dv = vertex_lower_batch(Zpk[None], RP_BLOCKS)
    rp_lo, Dpk = float(lv[0]), (Dv[0] if lv[0] > 0 else None)
    if lv[0] < rp_up * (1 - 1e-9):  # the vertex bound is not tight at the peak: search harder
        lp, Dp = mu_lower(Zpk, RP_BLOCKS, polish=polish)
        if lp > rp_lo:
            rp_lo, Dpk = lp, Dp
    kmax = int(np.argmax(lo))
    rp_lo_w = rp_w
    if lo[kmax] > rp_lo:
        rp_lo, rp_lo_w = float(lo[kmax]), float(omega[kmax])
    det = float(abs(np.linalg.det(np.eye(5) - Zpk @ Dpk))) if Dpk is not None and rp_lo_w == rp_w else None
    rs_out = {
        k: rs[k]
        for k in (
            "upper",
            "lower",
            "peak_frequency_rad_s",
            "margin",
            "margin_bounds",
            "bounds_check",
            "worst_delta",
            "gap",
            "poles_check",
            "exact",
            "ab13md_upper_at_peak",
            "method",
        )
    }
    rp_chk = check_bounds(rp_up, rp_lo, what="RP µ", upper_of="AB13MD", lower_of="vertices and power iteration")
    rp_up = rp_chk["upper"]
    return {
        "np_peak": {"peak": float(np_pk), "peak_frequency_rad_s": float(np_w)},
        "rs": rs_out,
        "rp": {
            "upper": float(rp_up),
            "lower": float(rp_lo),
            "peak_frequency_rad_s": float(rp_w),
            "lower_frequency_rad_s": float(rp_lo_w),
            "gap": float((rp_up - rp_lo) / rp_up) if rp_up > 0 else 0.0,
            "det_check": det,
            "bounds_check": bounds_entry(rp_chk),
            "method": "AB13MD (padded 2x2 performance block) upper; lower: real-parameter vertices + power "
            "iteration on the grid, worst-case-gain polish at the peak when needed",
        },
        "curves": {
            "omega": omega,
            "np": npc,
            "rs_upper": rs["upper_curve"],
            "rs_lower": rs["lower_curve"],
            "rp_upper": up,
            "rp_lower": lo,
        },
    }


def robust_analysis(
    axis,
    K: ct.StateSpace,
    P: ct.StateSpace | None = None,
    n_freq: int = 400,
    *,
    omega=None,
    rtol: float = 1e-5,
    polish: bool = True,
) -> dict:
    """Nominal performance, robust stability and robust performance of a rate controller.

    Parameters
    ----------
    axis : fcsitl.airframe.Axis or str
        The axis ("pitch"/"roll" loads the shipped joker3 airframe).
    K : control.StateSpace
        Rate controller, positive feedback on ``y = -(rate + d)``, i.e. ``u = K·(r − rate)``.
    P : control.StateSpace, optional
        Generalized plant [pertin(3), d, u] → [pertout(3), e_p, e_u, y]
        (default :func:`fcsitl.models.generalized.generalized_plant` of ``axis``).
    n_freq : int
        Grid points (log-spaced over 1e-3 … 1e4 rad/s) before peak refinement.
    omega : array_like, optional
        Explicit grid [rad/s] (overrides ``n_freq``).
    rtol : float
        Relative frequency accuracy of each peak.
    polish : bool
        Run the worst-case-gain lower bound at the RP peak when the vertex bound there is not
        already equal to the upper bound.

    Returns
    -------
    dict
        ``np_peak {peak, peak_frequency_rad_s}``;
        ``rs {upper, lower, peak_frequency_rad_s, margin, margin_bounds, worst_delta [δm, δc, δk],
        gap, poles_check, exact, ab13md_upper_at_peak, method}``;
        ``rp {upper, lower, peak_frequency_rad_s, lower_frequency_rad_s, gap, det_check, method}``;
        ``curves {omega, np, rs_upper, rs_lower, rp_upper, rp_lower}`` (arrays over ``omega``).

    Raises
    ------
    FcsitlError
        If the nominal loop is unstable or the plant has the wrong channels.
    """
    from ..models.generalized import close_loop, generalized_plant

    axis = resolve_axis(axis)
    P = generalized_plant(axis) if P is None else P
    if P.ninputs != 5 or P.noutputs != 6:
        raise FcsitlError(f"P must be the 5-input, 6-output generalized plant; got {P.ninputs}x{P.noutputs}")
    K = ct.ss(K)
    if K.ninputs == 2 and K.noutputs == 1:  # a 2-DOF [rate_cmd, rate] controller: P has no reference input
        from .loops import feedback_part

        K = feedback_part(K)
    if K.ninputs != 1 or K.noutputs != 1:
        raise FcsitlError(
            f"robust_analysis needs a SISO rate controller (rate error -> cyclic); got {K.ninputs} inputs, "
            f"{K.noutputs} outputs (for DI reduce it to its rate-loop equivalent first)"
        )
    M = close_loop(P, K)
    res = robust_analysis_M(M, omega=omega, n_freq=n_freq, rtol=rtol, polish=polish)
    res["axis"] = axis.name
    return res


def strip_curves(res: dict) -> dict:
    """The result without its arrays (JSON-friendly)."""
    return {k: v for k, v in res.items() if k != "curves"}


def _mu_panel(a, w, upper, lower, peak: dict, prefix: str, extra: list, bound: str, title: str) -> None:
    """One µ panel: the upper bound drawn through its refined peak, the lower bound, ``extra``
    curves ``(values, style, label)``, the peak marked, the µ = 1 bound (``bound``: what it bounds)."""
    from .. import figures as fs

    a.semilogx(*_through_peak(w, upper, peak["peak_frequency_rad_s"], peak["upper"]), "b-", label=f"{prefix}µ upper")
    a.semilogx(w, np.where(lower > 0, lower, np.nan), "r--", label=f"{prefix}µ lower")
    for values, style, label in extra:
        a.semilogx(w, values, style, label=label)
    a.plot(
        [peak["peak_frequency_rad_s"]],
        [peak["upper"]],
        "ko",
        ms=4,
        label=f"{prefix}peak {peak['upper']:.4f} at {peak['peak_frequency_rad_s']:.3f} rad/s",
    )
    fs.hline(a, 1.0, "bound", f"µ = 1 ({bound} bound)")
    a.set_title(title)
    a.set_xlabel("frequency [rad/s]")
    a.set_ylabel("µ [-]")
    a.grid(True, which="both", alpha=0.3)
    fs.legend(a)


def _through_peak(w, curve, peak_w: float, peak: float):
    """The sampled curve with the refined peak inserted at its frequency, so the drawn curve
    reaches the marked peak (the peak search refines between the grid points)."""
    w, curve = np.asarray(w, float), np.asarray(curve, float)
    if not (np.isfinite(peak_w) and np.isfinite(peak)):
        return w, curve
    i = int(np.searchsorted(w, peak_w))
    return np.insert(w, i, peak_w), np.insert(curve, i, peak)


def plot_mu(res: dict, path, title: str | None = None) -> Path:
    """µ upper/lower bounds vs frequency for RS and RP (with NP) — thesis figures 28-31.

    The upper-bound curves pass through their refined peaks (the marked points). Writes a PNG
    (matplotlib Agg) to ``path`` and returns the path.
    """
    from .. import figures as fs

    plt = fs.pyplot()
    c = res["curves"]
    w = c["omega"]
    rs, rp = res["rs"], res["rp"]
    with fs.style():
        fig, axs = plt.subplots(1, 2, figsize=(11.5, 4.4))
        _mu_panel(axs[0], w, c["rs_upper"], c["rs_lower"], rs, "", [], "robust stability", "Robust stability")
        _mu_panel(
            axs[1],
            w,
            c["rp_upper"],
            c["rp_lower"],
            rp,
            "RP ",
            [(c["np"], "g-.", "NP (σ̄ of M22)")],
            "robust performance",
            "Nominal and robust performance",
        )
        if title:
            fs.suptitle(fig, title)
        path = Path(path)
        fs.save(fig, path)
    return path
