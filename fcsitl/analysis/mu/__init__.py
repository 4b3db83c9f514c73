"""Structured singular value µ: bounds at one frequency and over frequency.

Block structures
----------------
A structure is a sequence of :class:`Block`. Block ``i`` is a perturbation ``Δ_i`` of size
``rows × cols`` (MATLAB ``mussv`` convention: ``[-1 0]`` real scalar, ``[1 0]`` complex scalar,
``[r c]`` full complex ``r × c`` block). ``Δ = diag(Δ_1, ..., Δ_m)`` is ``Σrows × Σcols`` and
the matrix ``M`` it closes a loop with is ``Σcols × Σrows`` (so ``M Δ`` is square); ``µ(M)`` is
``1 / min{σ̄(Δ) : det(I - M Δ) = 0}``.

* :data:`RS_BLOCKS` — the three real parameters ``(δm, δc, δk)`` of the thesis.
* :data:`RP_BLOCKS` — those plus the full complex performance block ``1 × 2`` that maps the
  performance outputs ``[e_p, e_u]`` back to the disturbance input ``d``.

Methods
-------
Upper bound: SLICOT ``AB13MD`` (Fan, Tits & Doyle 1991, mixed real/complex D-G scaling) through
slycot. AB13MD needs square full blocks; a non-square ``r × c`` block is padded to
``s × s`` (``s = max(r, c)``) by adding ``s - c`` zero rows (or ``s - r`` zero columns) to ``M``
at that block's position. The padded ``M`` has the same µ: a padded ``Δ_i`` only acts through
its top-left ``r × c`` corner, whose norm is at most that of the padded block, and any
``r × c`` block extends to the padded size with zeros at equal norm.

Lower bound: Young & Doyle's power iteration for mixed µ (real scalars, complex scalars, full
blocks) from several starts, each candidate turned into a structured ``Δ`` with
``det(I - M Δ) = 0`` (checked), optionally polished by a worst-case-gain search over the real
parameters (:func:`mu_lower` ``polish=True``). For a rank-one ``M`` with only real scalar
blocks µ is known in closed form (:func:`mu_real_rank_one`); the thesis's ``M11`` is rank one
(the three parameters enter the plant through one channel), so its robust-stability µ is exact.

Modules
-------
* :mod:`.blocks` - the block structures and the padded layout AB13MD needs;
* :mod:`.upper` - the upper bound (AB13MD) and the bound under given scalings;
* :mod:`.lower` - the power-iteration lower bound, the real polish, the singularity check;
* :mod:`.vertex` - the vertex lower bound over a frequency grid;
* :mod:`.rank_one` - real µ of a rank-one matrix in closed form;
* :mod:`.check` - the bounds' order check every reported µ and margin carries;
* :mod:`.sweep` - both bounds at one frequency, frequency responses, sweeps and peak refinement.

This package only re-exports them (``from fcsitl.analysis.mu import mu_upper`` keeps working).
"""

from __future__ import annotations

from .blocks import RP_BLOCKS, RS_BLOCKS, Block, complexified, parse_blocks
from .check import bounds_entry, check_bounds
from .lower import det_check, mu_lower, power_lower_batch
from .rank_one import all_rank_one, mu_real_rank_one, rank_one_lp
from .sweep import FrequencyResponder, frequency_response, mu_bounds, mu_sweep, refine_peak, upper_peak
from .upper import mu_upper, scaled_upper_bound
from .vertex import vertex_lower_batch

__all__ = [
    "Block",
    "bounds_entry",
    "check_bounds",
    "RS_BLOCKS",
    "RP_BLOCKS",
    "parse_blocks",
    "mu_upper",
    "mu_lower",
    "mu_bounds",
    "mu_real_rank_one",
    "det_check",
    "frequency_response",
    "FrequencyResponder",
    "mu_sweep",
    "refine_peak",
    "upper_peak",
    "scaled_upper_bound",
    "vertex_lower_batch",
    "power_lower_batch",
    "complexified",
    "all_rank_one",
    "rank_one_lp",
]
