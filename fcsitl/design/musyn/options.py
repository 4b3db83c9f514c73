"""The vocabulary of D-K iteration: its options (:class:`DKOptions`, the command's profiles), its
frequency grid and one iterate's state. Below every step: each step module imports these, none
imports another step through them."""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

__all__ = ["DKOptions", "QUICK", "design_options", "DKGrid", "DKState", "UNIT_SCALING"]


@dataclass(frozen=True)
class DKOptions:
    """Options of :func:`dk_iteration` (every field has the documented default).

    Attributes
    ----------
    max_iter : int
        Maximum number of D-K iterations.
    tol : float
        Stop when the peak µ changes by less than ``tol`` (relative) from the previous iteration.
    mode : {'complex', 'mixed'}
        'complex': real blocks treated as complex (thesis ``dkit``); 'mixed': D scalings from the
        mixed µ upper bound (G not fitted) and the mixed µ as the peak.
    omega : array_like, optional
        Frequency grid [rad/s] for analysis and fitting (default 120 points, 1e-3 … 1e3).
    max_dorder : int
        Highest order of each fitted D scaling.
    fit_tol : float
        Accept the lowest fit order whose scaled bound peak is within ``fit_tol`` of the pointwise
        optimum.
    gamma_rel : float
        K step at ``(1 + gamma_rel)`` times the optimal γ.
    fit_power : float
        The D fits weight frequency ω by ``(µ(ω)/µ_peak)**fit_power``.
    fit_random_starts : int
        Random starts of each D fit besides the deterministic ones (log-spaced sections, SLICOT
        SB10YD's fit, and the previous iterate's fit of the same block and order). Default 0:
        the random ones took 72 % of the fits' time and changed the D-K result of neither axis
        (docs/benchmarks.md, "µ synthesis, third session").
    candidates : bool
        Automatic order choice by trial: besides the lowest per-block orders meeting ``fit_tol``,
        fit every block at each order 1 … ``max_dorder``, run the K step for each candidate and
        keep the one with the lowest peak µ (costs one K step per candidate).
    initial_controller : control.StateSpace, optional
        Start from this controller instead of the H∞ controller for D = I (iteration 1 then
        analyzes it; its "gamma" is the unscaled closed-loop norm).
    polish : bool
        After the D-K iterations, run :func:`mu_k_polish` on the best D-K controller (reduced to
        ``polish_order`` states) and return the polished controller **only if** its mixed-µ
        upper bound (real blocks real, AB13MD, peak refined) is below the D-K controller's.
        Needs real scalar blocks plus one complex performance block and a SISO controller.
    polish_order : int
        States of the polished controller.
    polish_rounds : int
        Trust-region rounds of the polish's optimization (a count, not a time, so that the
        result does not depend on the machine's load).
    polish_n_freq : int
        Frequencies of the polish's sampled RP level (``n_freq`` of :func:`mu_k_polish`); the
        judgement of the polished controller is the refined mixed-µ peak whatever this is.
    time_limit : float, optional
        Wall-clock budget [s] for the whole call: no new D-K iteration is started when the
        previous one's duration (plus 15 s reserved for ``polish``) would exceed it. Default
        none: then the result is the same on every machine; with a budget it depends on speed.
    """

    max_iter: int = 8
    tol: float = 0.001
    mode: str = "complex"
    omega: np.ndarray | None = None
    max_dorder: int = 4
    fit_tol: float = 0.01
    gamma_rel: float = 0.002
    fit_power: float = 4.0
    fit_random_starts: int = 0
    candidates: bool = True
    initial_controller: ct.StateSpace | None = None
    polish: bool = False
    polish_order: int = 6
    polish_rounds: int = 25
    polish_n_freq: int = 400
    time_limit: float | None = None


#: What ``fcsitl design --method mu`` runs on top of :class:`DKOptions`'s defaults (which are what
#: ``--thorough`` runs): three D-K iterations without the order candidates, then an 8-round
#: polish on 150 frequencies. Measured on two machines (docs/benchmarks.md, "µ synthesis:
#: the command's profile"): pitch order 6, RP µ 0.9863 / 0.9891, roll order 6, RP µ 0.9715 /
#: 0.9712, against the thorough 0.9752 / 0.9755 and 0.9680 / 0.9694 (thesis 0.975 / 0.966),
#: in a quarter to an eighth of the time.
QUICK = {"max_iter": 3, "candidates": False, "polish_rounds": 8, "polish_n_freq": 150}


def design_options(given: dict | None = None, *, thorough: bool = False) -> dict:
    """The :func:`dk_iteration` options of ``fcsitl design --method mu``.

    Parameters
    ----------
    given : dict, optional
        Options the user named (``--max-iter``, ``--mu-mode``, ``--no-polish``); they win.
    thorough : bool
        ``--thorough``: :class:`DKOptions`'s own defaults (8 D-K iterations with the order
        candidates, a 25-round polish on 400 frequencies) instead of :data:`QUICK`.

    Returns
    -------
    dict
        ``{"polish": True, **QUICK, **given}``; without :data:`QUICK` when ``thorough`` or when
        the polish is off (D-K alone needs its iterations: the three of :data:`QUICK` end at RP
        µ 1.26-1.27 on pitch, measured on two machines).
    """
    given = dict(given or {})
    base = {} if thorough or not given.get("polish", True) else QUICK
    return {"polish": True, **base, **given}


@dataclass(frozen=True)
class DKGrid:
    """The D-K frequency grid and its extension (a few points far below and above the grid, at
    which the fitted D scalings must not raise the scaled norm either)."""

    omega: np.ndarray  #: rad/s, the analysis and fitting grid
    omega_x: np.ndarray  #: rad/s, ``n_lo`` points below and ``n_hi`` points above ``omega``
    n_lo: int = 8
    n_hi: int = 8

    @classmethod
    def around(cls, omega, n_lo: int = 8, n_hi: int = 8) -> DKGrid:
        """The grid ``omega`` with ``n_lo`` / ``n_hi`` points over three decades beyond each end."""
        omega = np.asarray(omega, float)
        omega_x = np.concatenate(
            [
                np.geomspace(omega[0] * 1e-3, omega[0], n_lo, endpoint=False),
                np.geomspace(omega[-1] * 1e3, omega[-1], n_hi, endpoint=False)[::-1],
            ]
        )
        return cls(omega, omega_x, n_lo, n_hi)


@dataclass
class DKState:
    """One D-K iterate: the controller of a K step and the µ analysis of its loop."""

    K: ct.StateSpace  #: controller
    gamma: float  #: ‖F_l(P_scaled, K)‖∞ achieved by the K step
    Mf: np.ndarray  #: (nf, p, m) closed-loop response F_l(P, K) on the grid
    Mx: np.ndarray  #: the same on the extension grid
    up: np.ndarray  #: (nf,) µ upper bound (structure of the D step) on the grid
    dd: np.ndarray  #: (nf, nblocks) its D scalings
    peak: float  #: max of ``up``
    #: D fits of this iterate by (block, order): (fit, response on the grid, on the extension)
    #: or None when the fit failed; the candidate rules of one D step share them
    fits: dict = field(default_factory=dict)


#: The scaling 1 (the performance block's, and every block's before the first D step).
UNIT_SCALING = ct.ss([], [], [], [[1.0]])
