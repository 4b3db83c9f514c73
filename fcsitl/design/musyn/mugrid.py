"""µ on the D-K frequency grid (dkpy's ``structured_singular_value``): the AB13MD upper bound and
its D scalings at every frequency, the µ step of an iterate, and the mixed-µ peaks D-K reports
and the polish is judged by.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ...analysis.mu import FrequencyResponder, frequency_response, mu_upper, upper_peak
from .lft import lft_abcd
from .options import DKGrid, DKState

__all__ = ["mu_grid", "mixed_grid_peak", "analysis_step", "mixed_peak"]


def mu_grid(Mf: np.ndarray, blocks) -> tuple[np.ndarray, np.ndarray]:
    """AB13MD upper bound and its per-block D scalings at every frequency of a response.

    Parameters
    ----------
    Mf : (nf, p, m) complex array
        Frequency response of the closed loop.
    blocks : block structure
        See :mod:`fcsitl.analysis.mu`.

    Returns
    -------
    upper : (nf,) array
        µ upper bound per frequency.
    d : (nf, nblocks) array
        The D scaling of each block (the last block's is 1).
    """
    up, dd = [], []
    for k in range(Mf.shape[0]):
        r = mu_upper(Mf[k], blocks)
        up.append(r.value)
        dd.append(r.d)
    return np.array(up), np.array(dd)


def mixed_grid_peak(Mf: np.ndarray, up_complex: np.ndarray, blocks) -> float:
    """Largest mixed-µ upper bound (AB13MD, real blocks real) of ``Mf`` over the grid.

    The frequencies are visited in decreasing order of ``up_complex`` (the complex-µ bound of the
    same matrices, real blocks taken as complex) and the sweep stops at the first frequency whose
    complex bound does not exceed the largest mixed bound found: there and at every frequency
    after it the mixed bound is at most the complex one, so the maximum is already found. The
    value is the maximum of the full sweep as long as AB13MD's mixed bound of a matrix does not
    exceed its complex bound (the mixed bound's D, G scalings include the complex bound's; at
    all 2040 frequencies of the pitch D-K's analyses it was lower by 1.9e-8 or more, and
    ``tests/test_musyn.py`` compares the two on a closed loop).

    Parameters
    ----------
    Mf : (nf, p, m) complex array
        Closed-loop response on the grid.
    up_complex : (nf,) array
        Its complex-µ upper bound at each frequency.
    blocks : block structure
        The mixed structure.

    Returns
    -------
    float
    """
    run = -np.inf
    for k in np.argsort(-up_complex, kind="stable"):
        if up_complex[k] <= run:
            break
        run = max(run, mu_upper(Mf[k], blocks).value)
    return float(run)


def analysis_step(
    P: ct.StateSpace,
    K: ct.StateSpace,
    gamma: float,
    nmeas: int,
    ncon: int,
    grid: DKGrid,
    dblocks,
    beat: DKState | None = None,
    ties: bool = False,
) -> DKState | None:
    """The µ step: pointwise µ upper bound and D scalings of ``F_l(P, K)`` on the grid.

    Returns None when ``K`` does not stabilize ``P``, or, with ``beat`` given, as soon as one
    frequency's bound reaches ``beat.peak`` (then this iterate's peak cannot be lower: D-K keeps
    the candidate with the lowest peak). The frequencies are visited in decreasing order of
    ``beat``'s bound, where a worse candidate usually shows first; the bound at each frequency
    does not depend on the order, so every iterate D-K keeps is the same as with a full sweep.
    With ``ties=True`` it gives up only above ``beat.peak`` (a candidate that wins a tie).
    """
    M = P.lft(K, nu=ncon, ny=nmeas)
    if M.nstates and np.max(np.linalg.eigvals(M.A).real) >= 0:
        return None
    M = ct.ss(M.A, M.B, M.C, M.D)
    Mf = frequency_response(M, grid.omega)
    if beat is None:
        up_c, dd = mu_grid(Mf, dblocks)
    else:
        up_c = np.empty(len(grid.omega))
        dd = np.empty((len(grid.omega), len(dblocks)))
        for k in np.argsort(-beat.up, kind="stable"):
            r = mu_upper(Mf[k], dblocks)
            if not (r.value <= beat.peak if ties else r.value < beat.peak):
                return None
            up_c[k], dd[k] = r.value, r.d
    return DKState(K, gamma, Mf, frequency_response(M, grid.omega_x), up_c, dd, float(up_c.max()))


def mixed_peak(P, K, nmeas, ncon, blocks, omega) -> tuple[float, float]:
    """Refined peak of the mixed-µ upper bound (AB13MD, real blocks real) of ``F_l(P, K)``.

    Parameters
    ----------
    P, K : control.StateSpace
        Generalized plant and controller.
    nmeas, ncon : int
        Measurements and controls of ``P``.
    blocks : block structure
    omega : (nf,) array, rad/s
        The D-K grid; the peak is searched on ``omega`` widened by a decade each side (200
        points) and refined to a relative frequency accuracy of 1e-5.

    Returns
    -------
    (peak, frequency_rad_s) : (float, float)
        ``(inf, nan)`` if the loop is unstable.
    """
    M = lft_abcd(
        tuple(np.asarray(X, float) for X in (P.A, P.B, P.C, P.D)),
        tuple(np.asarray(X, float) for X in (K.A, K.B, K.C, K.D)),
        nmeas,
        ncon,
    )
    if M[0].shape[0] and np.max(np.linalg.eigvals(M[0]).real) >= 0:
        return np.inf, np.nan
    w = np.geomspace(omega[0] / 10, omega[-1] * 10, 200)
    peak, w_pk, _ = upper_peak(FrequencyResponder(M), w, blocks, rtol=1e-5)
    return peak, w_pk
