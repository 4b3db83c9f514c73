"""Controller order reduction by balanced truncation, with the reduced loop re-analyzed.

``reduce_controller(K, order)`` splits ``K`` into its stable part and its unstable/marginal part
(poles with ``Re λ ≥ -margin``, kept exactly: balanced truncation is only defined for stable
systems and an integrator must survive reduction), truncates the stable part to
``order - n_unstable`` states (SLICOT AB09AD square-root balanced truncation via
:func:`control.balred`) and adds the two back. python-control's ``balred`` would split at
``Re λ = 0`` itself (AB09MD), putting exact integrators in the "unstable" part too, but it gives
no control over the margin and no report of what was kept; we do the split ourselves.

With ``axis`` given the reduced loop is checked and refused with :class:`FcsitlError` when it is
unstable; :func:`reduction_report` recomputes NP / RS / RP µ and step metrics.
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np
import scipy.linalg as la

from ..airframe import resolve_axis
from ..errors import FcsitlError

__all__ = ["split_stable", "reduce_controller", "reduction_report", "lowest_order"]


def split_stable(K: ct.StateSpace, margin: float = 1e-8) -> tuple[ct.StateSpace, ct.StateSpace]:
    """``K = K_s + K_u`` with ``K_s`` holding the poles with ``Re λ < -margin·max(1, |λ|)``.

    ``K_s`` carries ``D``; ``K_u`` is strictly proper. Block diagonalization by a real Schur
    form and a Sylvester equation.
    """
    K = ct.ss(K)
    A, B, C, D = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    n = A.shape[0]
    if n == 0:
        return K, ct.ss(np.zeros((0, 0)), np.zeros((0, B.shape[1])), np.zeros((C.shape[0], 0)), np.zeros_like(D))

    def is_stable(x, y=None):
        lam = complex(x, 0.0 if y is None else y)
        return lam.real < -margin * max(1.0, abs(lam))

    T, Z, ns = la.schur(A, output="real", sort=is_stable)
    A11, A12, A22 = T[:ns, :ns], T[:ns, ns:], T[ns:, ns:]
    X = la.solve_sylvester(A11, -A22, -A12) if ns and ns < n else np.zeros((ns, n - ns))
    Tb = np.block([[np.eye(ns), X], [np.zeros((n - ns, ns)), np.eye(n - ns)]])
    Tbi = np.block([[np.eye(ns), -X], [np.zeros((n - ns, ns)), np.eye(n - ns)]])
    Bz, Cz = Tbi @ (Z.T @ B), (C @ Z) @ Tb
    Ks = ct.ss(A11, Bz[:ns], Cz[:, :ns], D)
    Ku = ct.ss(A22, Bz[ns:], Cz[:, ns:], np.zeros_like(D))
    return Ks, Ku


def _parallel(K1: ct.StateSpace, K2: ct.StateSpace) -> ct.StateSpace:
    if K2.nstates == 0:
        return ct.ss(K1.A, K1.B, K1.C, np.asarray(K1.D) + np.asarray(K2.D))
    if K1.nstates == 0:
        return ct.ss(K2.A, K2.B, K2.C, np.asarray(K1.D) + np.asarray(K2.D))
    s = ct.parallel(K1, K2)
    return ct.ss(s.A, s.B, s.C, s.D)


def reduce_controller(
    K: ct.StateSpace,
    order: int,
    *,
    axis=None,
    P: ct.StateSpace | None = None,
    margin: float = 1e-8,
    method: str = "truncate",
) -> ct.StateSpace:
    """Reduce a controller to ``order`` states by balanced truncation of its stable part.

    Parameters
    ----------
    K : control.StateSpace
        Controller (continuous time).
    order : int
        Target number of states (≥ the number of unstable/marginal poles of K).
    axis : fcsitl.airframe.Axis or str, optional
        If given, the reduced loop (generalized plant ``P`` of that axis, or the given ``P``)
        must be stable, else :class:`FcsitlError`.
    P : control.StateSpace, optional
        Generalized plant used for the stability check.
    margin : float
        Poles with ``Re λ ≥ -margin·max(1, |λ|)`` are kept exactly.
    method : {'truncate', 'matchdc'}
        Balanced truncation (the default), or balanced residualization (``control.balred``'s
        ``'matchdc'``: the removed states' steady state is kept, so the DC gain is exact and the
        reduced controller's D term changes).

    Returns
    -------
    control.StateSpace
        The reduced controller (``order`` states, or K itself if it has at most ``order``).

    Raises
    ------
    FcsitlError
        Negative order, order below the unstable part, or an unstable reduced loop.
    """
    K = ct.ss(K)
    if K.isdtime(strict=True):
        raise FcsitlError("reduce_controller works on the continuous controller; reduce before discretizing")
    order = int(order)
    if method not in ("truncate", "matchdc"):
        raise FcsitlError(f"method must be 'truncate' or 'matchdc', got {method!r}")
    if order < 0:
        raise FcsitlError(f"order must be >= 0, got {order}")
    if order >= K.nstates:
        Kr = K
    else:
        Ks, Ku = split_stable(K, margin)
        nu = Ku.nstates
        if order < nu:
            raise FcsitlError(
                f"K has {nu} unstable or marginal pole(s) that balanced truncation must keep: choose --order >= {nu}"
            )
        ns_target = order - nu
        if ns_target == 0:
            Ksr = ct.ss(np.zeros((0, 0)), np.zeros((0, Ks.ninputs)), np.zeros((Ks.noutputs, 0)), Ks.D)
        elif ns_target >= Ks.nstates:
            Ksr = Ks
        else:
            Ksr = ct.balred(Ks, ns_target, method=method)
            Ksr = ct.ss(Ksr.A, Ksr.B, Ksr.C, Ks.D if method == "truncate" else Ksr.D)
        Kr = _parallel(Ksr, Ku)
    if axis is not None or P is not None:
        _check_loop(Kr, axis, P, order)
    return Kr


def _plant(axis, P):
    from ..models.generalized import generalized_plant

    if P is None:
        P = generalized_plant(resolve_axis(axis))
    return P


def _check_loop(Kr, axis, P, order):
    from ..analysis.loops import feedback_part
    from ..models.generalized import close_loop

    P = _plant(axis, P)
    M = close_loop(P, feedback_part(Kr))
    ev = np.linalg.eigvals(np.asarray(M.A, float)) if M.nstates else np.zeros(0)
    if ev.size and np.max(ev.real) >= 0:
        raise FcsitlError(
            f"the loop with the order-{order} controller is unstable (closed-loop pole {ev[np.argmax(ev.real)]:.4g}); "
            "choose a higher --order"
        )


def _step(axis, K, duration=5.0):
    from ..analysis.metrics import step_metrics
    from ..models.uncertain import nominal_plant

    G = nominal_plant(axis)
    if ct.ss(K).ninputs == 2:  # a 2-DOF [rate_cmd, rate] controller: the reference path too
        from ..analysis.loops import rate_loop

        T = rate_loop(G, K)[0, 0]
    else:
        T = ct.feedback(ct.series(ct.ss(K), G), 1)
    t = np.linspace(0.0, duration, 2001)
    r = ct.step_response(T, t)
    return step_metrics(r.time, np.squeeze(r.outputs), 1.0)


def reduction_report(
    axis, K: ct.StateSpace, Kr: ct.StateSpace, *, P: ct.StateSpace | None = None, n_freq: int = 400
) -> dict:
    """NP / RS / RP µ and nominal rate-step metrics of the full and reduced controllers.

    Returns
    -------
    dict
        ``original`` and ``reduced``: ``order, np_peak, rs_mu, rp_mu, rp_lower, step``;
        ``hankel_singular_values`` of K's stable part; ``rp_below_1`` (bool, reduced).
    """
    from ..analysis.robust import robust_analysis

    axis = resolve_axis(axis)
    P = _plant(axis, P)
    out: dict[str, Any] = {}
    for name, C in (("original", K), ("reduced", Kr)):
        r = robust_analysis(axis, C, P, n_freq=n_freq)
        out[name] = {
            "order": int(ct.ss(C).nstates),
            "np_peak": r["np_peak"]["peak"],
            "rs_mu": r["rs"]["upper"],
            "rp_mu": r["rp"]["upper"],
            "rp_lower": r["rp"]["lower"],
            "rp_peak_frequency_rad_s": r["rp"]["peak_frequency_rad_s"],
            "step": _step(axis, C),
        }
    Ks, _ = split_stable(ct.ss(K))
    out["hankel_singular_values"] = [float(x) for x in np.real(ct.hsvd(Ks))] if Ks.nstates else []
    out["rp_below_1"] = bool(out["reduced"]["rp_mu"] < 1.0)
    return out


def lowest_order(
    axis, K: ct.StateSpace, *, rp_limit: float = 1.0, P: ct.StateSpace | None = None, n_freq: int = 400
) -> tuple[int, list[dict]]:
    """Lowest order whose reduced controller keeps a stable loop and RP µ < ``rp_limit``.

    Scans orders from K's order downward and stops at the first failure below a success.
    Returns ``(order, rows)`` with one row ``{order, stable, rp_mu, rs_mu, np_peak}`` per order.
    """
    from ..analysis.robust import robust_analysis

    axis = resolve_axis(axis)
    P = _plant(axis, P)
    K = ct.ss(K)
    rows = []
    best = K.nstates
    for n in range(K.nstates, -1, -1):
        try:
            Kr = reduce_controller(K, n, axis=axis, P=P)
        except FcsitlError as e:
            rows.append({"order": n, "stable": False, "error": str(e)})
            break
        r = robust_analysis(axis, Kr, P, n_freq=n_freq, polish=False)
        row = {
            "order": n,
            "stable": True,
            "rp_mu": r["rp"]["upper"],
            "rs_mu": r["rs"]["upper"],
            "np_peak": r["np_peak"]["peak"],
        }
        rows.append(row)
        if row["rp_mu"] < rp_limit:
            best = n
        else:
            break
    return best, rows
