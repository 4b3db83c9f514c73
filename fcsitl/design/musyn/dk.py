"""The D-K loop (dkpy's ``dk_iteration``): K step, µ step, D step, repeated; then, as an option,
the µ-K polish of the best controller.

The loop never knows how a step is done: :func:`~.kstep.k_step` (H∞ on the scaled plant),
:func:`~.mugrid.analysis_step` (µ and D scalings on the grid), :func:`~.dscale.d_step` (the fits
under one order rule) and :func:`~.polish.polish_and_judge` live in their own modules. What
varies is passed in: the D step's structure (``dblocks``: real blocks complexified for
``mode='complex'``, the mixed structure for ``'mixed'``) and the order rules tried as candidates.

The structure is general: any number of real scalar blocks (and complex blocks, without the
polish) followed by the performance block; a bigger plant with more uncertain real parameters
is a matter of passing it with its ``blocks``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import fields, replace
from typing import Any

import control as ct
import numpy as np

from ...analysis.mu import RP_BLOCKS, complexified, parse_blocks
from ...errors import DesignError, FcsitlError
from .dscale import d_step
from .kstep import k_step
from .mugrid import analysis_step, mixed_grid_peak
from .options import UNIT_SCALING, DKGrid, DKOptions, DKState
from .polish import polish_and_judge
from .report import format_row

__all__ = ["dk_iteration", "resolve_options", "choose_in_order", "choose_lowest_gamma_first", "next_iterate"]


def resolve_options(options: DKOptions | None, overrides: dict) -> DKOptions:
    """``options`` (default ``DKOptions()``) with the fields named in ``overrides`` replaced.

    Raises
    ------
    FcsitlError
        An unknown field, an unknown ``mode`` or ``max_iter < 1``.
    """
    opts = options or DKOptions()
    if overrides:
        unknown = sorted(set(overrides) - {f.name for f in fields(DKOptions)})
        if unknown:
            raise FcsitlError(f"dk_iteration: unknown option(s) {', '.join(unknown)} (see DKOptions)")
        opts = replace(opts, **overrides)
    if opts.mode not in ("complex", "mixed"):
        raise FcsitlError(f"mode must be 'complex' or 'mixed', got {opts.mode!r}")
    if opts.max_iter < 1:
        raise FcsitlError("max_iter must be at least 1")
    return opts


def _checked_blocks(blocks, nmeas: int, ncon: int, polish: bool):
    blocks = parse_blocks(blocks)
    if blocks[-1].kind == "real":
        raise FcsitlError("the last block must be the (complex) performance block")
    if polish and (nmeas != 1 or ncon != 1 or any(b.kind != "real" for b in blocks[:-1])):
        raise FcsitlError("polish needs a SISO controller and real scalar blocks plus one performance block")
    return blocks


def dk_iteration(
    P: ct.StateSpace,
    nmeas: int = 1,
    ncon: int = 1,
    blocks=RP_BLOCKS,
    options: DKOptions | None = None,
    *,
    progress: Callable[[str], None] | None = None,
    **overrides,
):
    """µ-synthesis by D-K iteration.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs [Δ outputs..., exogenous..., u], outputs
        [Δ inputs..., errors..., y]; the uncertainty+performance channels are described by
        ``blocks`` (default: thesis RP structure, real δm, δc, δk and a 1×2 full block).
    nmeas, ncon : int
        Measurements (controller inputs) and controls (last outputs / inputs of P).
    blocks : block structure
        See :mod:`fcsitl.analysis.mu`. The last block is the performance block (its scaling is 1).
    options : DKOptions, optional
        Iteration, fitting and polish options (default ``DKOptions()``).
    progress : callable, optional
        Called with a one-line summary (str, :func:`format_row`) after each iteration; the
        iteration dicts themselves are in ``info['iterations']``.
    **overrides
        Fields of :class:`DKOptions` given by name (``dk_iteration(P, polish=True)``); they
        replace those of ``options``.

    Returns
    -------
    K : control.StateSpace
        The controller of the iteration with the smallest peak µ (or the polished one).
    info : dict
        ``iterations`` (list of ``{iteration, controller_order, dscale_order, gamma, peak_mu,
        peak_mu_mixed, peak_frequency_rad_s, fit_orders, candidates_tried}``; ``dscale_order``
        counts the states of D and D⁻¹ together, as the thesis's "Total D-Scale Order"),
        ``best_iteration``, ``mode``, ``omega``, ``stopped`` (reason), ``seconds``; with
        ``polish`` also ``polish`` and ``dk_controller``.
    """
    opts = resolve_options(options, overrides)
    blocks = _checked_blocks(blocks, nmeas, ncon, opts.polish)
    t_start = time.perf_counter()
    omega = np.logspace(-3, 3, 120) if opts.omega is None else np.asarray(opts.omega, float)
    dblocks = complexified(blocks) if opts.mode == "complex" else blocks
    rules = [None] + list(range(1, opts.max_dorder + 1)) if opts.candidates else [None]
    iters, best, stopped = _iterate(P, nmeas, ncon, blocks, dblocks, rules, opts, omega, progress, t_start)
    _, K, bi = best
    out: dict[str, Any] = {
        "iterations": iters,
        "best_iteration": bi,
        "mode": opts.mode,
        "omega": omega,
        "stopped": stopped,
    }
    if opts.polish:
        K, out["polish"] = polish_and_judge(
            P,
            K,
            nmeas,
            ncon,
            blocks,
            omega,
            opts.polish_order,
            opts.polish_rounds,
            progress,
            opts.polish_n_freq,
            before_lower=iters[bi - 1]["peak_mu_mixed"],
        )
        out["dk_controller"] = out["polish"].pop("dk_controller")
    out["seconds"] = time.perf_counter() - t_start
    return K, out


def _row(it: int, state: DKState, orders, n_candidates: int, peak_mixed: float, omega) -> dict:
    """The iteration's row of ``info['iterations']``."""
    return {
        "iteration": it,
        "controller_order": int(state.K.nstates),
        "dscale_order": int(2 * sum(orders)),
        "gamma": float(state.gamma),
        "peak_mu": state.peak,
        "peak_mu_mixed": peak_mixed,
        "peak_frequency_rad_s": float(omega[int(state.up.argmax())]),
        "fit_orders": list(orders[:-1]),
        "candidates_tried": n_candidates,
    }


def _iterate(P, nmeas, ncon, blocks, dblocks, rules, opts: DKOptions, omega, progress, t_start):
    """The D-K iterations. Returns ``(rows, (peak, K, iteration) of the best, why it stopped)``."""
    grid = DKGrid.around(omega)
    reserve = 15.0 if opts.polish else 0.0
    orders = [0] * len(blocks)
    iters: list[dict] = []
    best = None
    stopped = "max_iter"
    prev_peak = None
    K0 = None if opts.initial_controller is None else ct.ss(opts.initial_controller)
    K0, gam0 = k_step(P, [UNIT_SCALING] * len(blocks), blocks, nmeas, ncon, opts.gamma_rel, K0)
    state = analysis_step(P, K0, gam0, nmeas, ncon, grid, dblocks)
    if state is None:
        raise DesignError("D-K iteration 1: the H∞ controller does not stabilize P")
    n_candidates = 0
    t_iter = time.perf_counter()
    for it in range(1, opts.max_iter + 1):
        peak_mixed = float(state.up.max()) if opts.mode == "mixed" else mixed_grid_peak(state.Mf, state.up, blocks)
        peak = state.peak
        row = _row(it, state, orders, n_candidates, peak_mixed, omega)
        iters.append(row)
        if progress is not None:
            progress(format_row(row, opts.mode))
        if best is None or peak < best[0]:
            best = (peak, state.K, it)
        if prev_peak is not None and abs(prev_peak - peak) <= opts.tol * prev_peak:
            stopped = "tolerance"
            break
        if best[2] <= it - 2:
            stopped = "peak µ did not improve for two iterations"
            break
        prev_peak = peak
        if it == opts.max_iter:
            break
        now = time.perf_counter()
        if opts.time_limit is not None and (now - t_start) + (now - t_iter) + reserve > opts.time_limit:
            stopped = "time limit"
            break
        t_iter = now
        nxt, n_candidates = next_iterate(state, P, nmeas, ncon, blocks, dblocks, rules, opts, grid)
        if nxt is None:
            stopped = "no D fit led to a stabilizing K step"
            break
        _, orders, state = nxt
    assert best is not None
    return iters, best, stopped


def next_iterate(state: DKState, P, nmeas, ncon, blocks, dblocks, rules, opts: DKOptions, grid: DKGrid):
    """The D step and the next K and µ steps: the candidate fits of ``state`` (one per order rule
    in ``rules``: None for the automatic per-block orders, an int for that order on every block),
    each tried through the next K step; the one with the lowest peak µ is kept.

    Returns
    -------
    ((Ds, orders, state) or None, number of candidates tried)
    """
    fitted = [fs for fs in (d_step(state, grid, blocks, opts, rule) for rule in rules) if fs is not None]
    if len({tuple(fs[1]) for fs in fitted}) < len(fitted):

        def next_state(Ds, K=None, beat=None):
            K, gam = k_step(P, Ds, blocks, nmeas, ncon, opts.gamma_rel, K)
            return analysis_step(P, K, gam, nmeas, ncon, grid, dblocks, beat)

        return choose_in_order(fitted, next_state)
    return choose_lowest_gamma_first(fitted, P, blocks, nmeas, ncon, opts, grid, dblocks)


def choose_in_order(fitted, next_state):
    """The next iterate among the candidate D fits, tried in rule order: each through a K step
    and a µ step that gives up as soon as it cannot beat the best so far; a candidate whose fit
    orders equal the best's so far is not tried again. Returns ``((Ds, orders, state) or None,
    number tried)``."""
    nxt = None
    n_candidates = 0
    for Ds_c, orders_c, _ in fitted:
        if nxt is not None and orders_c == nxt[1]:
            continue
        try:
            st = next_state(Ds_c, beat=None if nxt is None else nxt[2])
        except DesignError:
            st = None
        n_candidates += 1
        if st is not None and (nxt is None or st.peak < nxt[2].peak):
            nxt = (Ds_c, orders_c, st)
    return nxt, n_candidates


def choose_lowest_gamma_first(fitted, P, blocks, nmeas, ncon, opts, grid, dblocks):
    """:func:`choose_in_order`'s choice when no two candidates have the same fit orders (then
    every candidate is tried): all K steps first, then the µ steps in increasing order of the
    K step's γ (an upper bound of the loop's complex µ on the grid, usually within 0.1 % of its
    peak), so that the likely winner gets the one full sweep and the others give up at their
    first frequency above its peak instead of each better one being swept in full. The choice
    is the same candidate: the lowest peak, the first in rule order among equal peaks (a
    candidate before the best in rule order gives up only above its peak, not at it); its
    iterate is the same (each frequency's bound does not depend on the order of the sweep)."""
    ks = []
    for idx, (Ds_c, _orders, _) in enumerate(fitted):
        try:
            K, gam = k_step(P, Ds_c, blocks, nmeas, ncon, opts.gamma_rel)
        except DesignError:
            continue
        ks.append((gam, idx, K))
    nxt = None
    for gam, idx, K in sorted(ks, key=lambda x: (x[0], x[1])):
        beat = None if nxt is None else nxt[2]
        st = analysis_step(P, K, gam, nmeas, ncon, grid, dblocks, beat, ties=beat is not None and idx < nxt[3])
        if st is not None and (nxt is None or (st.peak, idx) < (nxt[2].peak, nxt[3])):
            nxt = (fitted[idx][0], fitted[idx][1], st, idx)
    return (None if nxt is None else nxt[:3]), len(fitted)
