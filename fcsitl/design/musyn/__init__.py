"""µ-synthesis by D-K iteration (thesis chapter 5, MATLAB ``dkit``/``musyn``).

Each iteration is three named steps (as dkpy separates synthesis, D-scale fitting and µ):

1. **K step** (:func:`k_step`) — H∞ synthesis (γ bisection on SLICOT SB10FD with the achieved
   norm checked, then the central controller at ``(1 + gamma_rel)·γ_opt``) on the scaled plant
   ``diag(D(s), I) P diag(D(s)⁻¹, I)``;
2. **analysis** (:func:`analysis_step`) — µ upper bound of ``F_l(P, K)(jω)`` on the frequency
   grid with its pointwise D scalings (AB13MD); the peak is the iteration's "peak µ";
3. **D step** (:func:`d_step`) — each block's scaling ``d_i(ω)`` (normalized to the performance
   block) is fitted by a stable, minimum-phase rational ``D_i(s)``; the order of each fit is the
   lowest (≤ ``max_dorder``) whose fitted scaling keeps the scaled bound within ``fit_tol`` of
   the pointwise optimum.

The options are one :class:`DKOptions` (or its fields by name).

One job per module (as dkpy's ``controller_synthesis``, ``d_scale_fit``,
``structured_singular_value``, ``dk_iteration``); this package re-exports their public names:

* :mod:`.options` — :class:`DKOptions`, :data:`QUICK`, :func:`design_options`, :class:`DKGrid`,
  :class:`DKState` (the vocabulary every step shares);
* :mod:`.lft` — realization and interconnection on matrices (:func:`lft_abcd`,
  :func:`canonical_realization`);
* :mod:`.kstep` — the K step (:func:`hinf_kstep`, :func:`scaled_plant`, :func:`k_step`);
* :mod:`.mugrid` — µ on the grid (:func:`mu_grid`, :func:`analysis_step`, :func:`mixed_peak`);
* :mod:`.dscale` — the D step (:func:`fit_dscale`, :func:`d_step`);
* :mod:`.numdiff` — batched forward-difference Jacobians with scipy's steps;
* :mod:`.dk` — the loop (:func:`dk_iteration`);
* :mod:`.polish` — the µ-K polish (:func:`mu_k_polish`, :func:`polish_and_judge`);
* :mod:`.report` — the text (:func:`format_row`, :func:`format_iterations`).

``mode='complex'`` treats the real parameters as complex scalars (what the thesis's ``dkit`` did;
MATLAB ``musyn``'s default); ``mode='mixed'`` takes the D scalings from the mixed real/complex
upper bound (the real blocks' G scalings are computed but not fitted — the K step sees D only),
and reports the mixed µ as the peak. In both modes the info also holds the mixed-µ peak.

The thesis's block structure (real δm, δc, δk and the 1×2 full performance block) is the default.

``polish=True`` adds a **µ-K polish** after the iterations (:func:`mu_k_polish`): the best D-K
controller, reduced to a low order, has its transfer-function coefficients optimized locally on
the real-parameter RP level sampled over the δ box; the polished controller is returned only if
its refined mixed-µ upper bound is lower. On the pitch axis D-K alone stalls at 1.0101 (its complex
µ is equalized at 1.01 while the real-δ µ has slack near the resonance); the polish reaches
0.975–0.977 (docs/mu.md §6, §8).
"""

from __future__ import annotations

from .dk import dk_iteration
from .dscale import d_step, fit_dscale
from .kstep import hinf_kstep, k_step, scaled_plant
from .lft import canonical_realization, lft_abcd
from .mugrid import analysis_step, mixed_peak, mu_grid
from .options import QUICK, DKGrid, DKOptions, DKState, design_options
from .polish import mu_k_polish, polish_and_judge, rightmost_pole_gradient
from .report import format_iterations, format_row

__all__ = [
    "DKOptions",
    "DKGrid",
    "DKState",
    "hinf_kstep",
    "fit_dscale",
    "scaled_plant",
    "mu_grid",
    "k_step",
    "analysis_step",
    "d_step",
    "dk_iteration",
    "QUICK",
    "design_options",
    "mixed_peak",
    "polish_and_judge",
    "mu_k_polish",
    "rightmost_pole_gradient",
    "canonical_realization",
    "lft_abcd",
    "format_row",
    "format_iterations",
]
