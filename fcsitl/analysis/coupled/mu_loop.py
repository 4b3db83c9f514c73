"""µ of the coupled loop against both axes' real parameters and the cross coupling: the AB13MD upper
bound on the loop with sampled perturbation channels, the lower bound by bisection on the exact
perturbed loop along vertex and power-iteration directions.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from firmware_model.axes import ARRAY_ORDER

from ...errors import FcsitlError
from ...models.rotor import lft_arrays, perturbed_rotor
from ..mu import Block, bounds_entry, check_bounds, mu_lower, mu_real_rank_one, mu_upper, refine_peak
from .limits import Setup, build_plant, loop_radius
from .loop import close_pair, spectral_radius
from .margins import default_omega, dfreq


def mu_setup(s: Setup, coupling_ranges):
    A, B, C, D = lft_arrays(s.airframe, s.rotor, coupling_ranges)
    k = B.shape[1] - 2
    lft = (B[:, :k], C[:k], D[:k, :k], D[:k, k:])
    # the LFT is in design coordinates: the rotor block of the path is (A, B2, C2) there
    plant = build_plant(s, rotor_abc=(A, B[:, k:], C[k:]), lft=lft)
    return plant, k


def exact_radius(s: Setup, delta: np.ndarray, coupling_ranges) -> float:
    """Spectral radius of the exactly discretized loop with the real perturbation ``delta``
    (``[dm, dc, dk] roll, [dm, dc, dk] pitch, (dA_b, dB_a)``)."""
    d = np.asarray(delta, float)
    per: dict[str, tuple[float, float, float] | None] = {
        a: (float(d[3 * i]), float(d[3 * i + 1]), float(d[3 * i + 2])) for i, a in enumerate(ARRAY_ORDER)
    }
    r = s.rotor
    if coupling_ranges is not None:
        r = r.with_coupling(A_b=r.A_b + coupling_ranges[0] * d[6], B_a=r.B_a + coupling_ranges[1] * d[7])
    try:
        abc = perturbed_rotor(s.airframe, r, per)
    except FcsitlError:
        return math.inf  # m, c or k non-positive: outside the physical box
    return loop_radius(replace(s, rotor=r), rotor_abc=abc)


def _bisect_ray(s, q, coupling_ranges, a_stable: float, a_unstable: float, rtol: float = 1e-6) -> float:
    lo, hi = a_stable, a_unstable
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if exact_radius(s, mid * q, coupling_ranges) >= 1.0:
            hi = mid
        else:
            lo = mid
    return float(hi)


def _first_unstable_scale(s, q, coupling_ranges, a_start: float, a_end: float, n: int) -> float:
    """Smallest ``a`` found unstable among ``n`` points of ``[a_start, a_end]`` (then bisected),
    inf when every point is stable. ``a_start`` is taken stable (below the µ bound)."""
    grid = np.geomspace(a_start, a_end, n + 1)[1:]
    prev = a_start
    for a in grid:
        if exact_radius(s, a * q, coupling_ranges) >= 1.0:
            return _bisect_ray(s, q, coupling_ranges, prev, a)
        prev = a
    return math.inf


def _components(M: np.ndarray, tol: float) -> list[list[int]]:
    """Groups of scalar blocks that ``M`` couples (|M_ij| or |M_ji| above ``tol``)."""
    n = M.shape[0]
    link = (np.abs(M) > tol) | (np.abs(M.T) > tol)
    seen, groups = set(), []
    for i in range(n):
        if i in seen:
            continue
        stack, g = [i], []
        seen.add(i)
        while stack:
            j = stack.pop()
            g.append(j)
            for k in np.flatnonzero(link[j]):
                if int(k) not in seen:
                    seen.add(int(k))
                    stack.append(int(k))
        groups.append(sorted(g))
    return groups


def mu_upper_reg(M: np.ndarray, blocks) -> float:
    """Upper bound of real µ for scalar blocks, robust to degenerate ``M``.

    * ``M`` that decouples into independent groups of blocks (the axes' parameters when the
      coupling is zero): µ is the largest µ of the groups.
    * A rank-one group of real scalars: µ is exact in closed form
      (:func:`fcsitl.analysis.mu.mu_real_rank_one`).
    * Otherwise SLICOT AB13MD (:func:`fcsitl.analysis.mu.mu_upper`).

    The first two cases are not only exact: AB13MD does not return in reasonable time (observed:
    minutes, then killed) on the block-diagonal rank-two ``M`` of a decoupled pair. Regularizing
    ``M`` instead (adding a small full complex matrix) made it return but moved the real-µ bound
    by a factor two on the coupled loop (the G scalings need the rank deficiency), so it is not
    done.
    """
    nrm = float(np.linalg.norm(M, 2))
    if nrm == 0:
        return 0.0
    best = 0.0
    for g in _components(M, 1e-9 * nrm):  # rounding leaves ~1e-11 between decoupled axes
        Mg = M[np.ix_(g, g)]
        bg = tuple(blocks[i] for i in g)
        if all(b.kind == "real" for b in bg):
            ex = mu_real_rank_one(Mg, bg, check_rank=True)
            if ex is not None:
                best = max(best, ex[0])
                continue
        if len(g) == 1:
            z = Mg[0, 0]
            val = abs(z) if bg[0].kind != "real" else (abs(z.real) if abs(z.imag) <= 1e-12 * abs(z) else 0.0)
            best = max(best, float(val))
            continue
        best = max(best, mu_upper(Mg, bg).value)
    return float(best)


def mu_coupled(s: Setup, *, coupling_ranges=None, omega=None, vertex_search: bool = True) -> dict:
    """Robust-stability µ of the coupled loop (six real parameters, plus the coupling).

    Parameters
    ----------
    s : Setup
    coupling_ranges : (w_Ab, w_Ba), optional
        Coupling uncertainty ``A_b0 ± w_Ab``, ``B_a0 ± w_Ba`` (default: ± the typical coupling;
        ``(0, 0)`` or a zero typical coupling leaves the coupling out).
    omega : array_like, optional
        Frequency grid [rad/s] below Nyquist.
    vertex_search : bool
        Bisect the exact loop along every sign vertex of the box for the lower bound.

    Returns
    -------
    dict
        ``upper`` (peak of the AB13MD bound), ``peak_frequency_rad_s``, ``margin = 1/upper``,
        ``lower`` (= 1/smallest destabilizing box scaling found on the exact loop),
        ``worst_delta`` (that perturbation), ``blocks``, curves ``omega``, ``upper_curve``.
    """
    typ = s.airframe.plant.rotor.typical_coupling
    if coupling_ranges is None:
        coupling_ranges = (abs(typ["A_b"]), abs(typ["B_a"]))
    if not any(coupling_ranges):
        coupling_ranges = None
    plant, k = mu_setup(s, coupling_ranges)
    loop = close_pair(plant, s.laws, s.mode)
    rho = spectral_radius(loop.A, s.marginal)
    if rho >= 1:
        raise FcsitlError(f"the nominal coupled loop is unstable (spectral radius {rho:.6f}): no µ analysis")
    wsl, zsl = loop.inputs["w"], loop.outputs["z"]
    Bw, Cz, Dzw = loop.B[:, wsl], loop.C[zsl], loop.D[zsl, wsl]
    dt = plant.dt
    omega = default_omega(dt, 300) if omega is None else np.asarray(omega, float)
    blocks = tuple(Block("real") for _ in range(k))
    Mf = dfreq(loop.A, Bw, Cz, Dzw, dt, omega)
    up = np.array([mu_upper_reg(Mf[j], blocks) for j in range(omega.size)])

    def up_at(w):
        return mu_upper_reg(dfreq(loop.A, Bw, Cz, Dzw, dt, [w])[0], blocks)

    pk, wpk = refine_peak(up_at, omega, up)
    names = [f"{s_}_{a}" for a in ARRAY_ORDER for s_ in ("dm", "dc", "dk")] + (
        ["dA_b", "dB_a"] if coupling_ranges else []
    )
    res = {
        "upper": float(pk),
        "peak_frequency_rad_s": float(wpk),
        "margin": float(1.0 / pk) if pk > 0 else math.inf,
        "blocks": names,
        "coupling_ranges": None if coupling_ranges is None else {"A_b": coupling_ranges[0], "B_a": coupling_ranges[1]},
        "method": "AB13MD upper bound on the loop with the LFT's ports sampled (zero-order hold); lower bound by "
        "bisection on the exactly discretized perturbed loop along the box's sign vertices and the "
        "power-iteration direction",
        "omega": omega,
        "upper_curve": up,
    }
    # lower bound: destabilizing perturbations of the exact loop
    cands = []
    Zpk = dfreq(loop.A, Bw, Cz, Dzw, dt, [wpk])[0]
    _, Dl = mu_lower(Zpk, blocks, n_starts=4)
    if Dl is not None:
        q = np.real(np.diag(Dl))
        if np.max(np.abs(q)) > 0:
            cands.append(q / np.max(np.abs(q)))
    if vertex_search:
        for v in range(2**k):
            cands.append(np.array([1.0 if (v >> j) & 1 else -1.0 for j in range(k)]))
    # no perturbation smaller than 1/upper destabilizes the sampled-port loop; start a bit below
    a0 = 0.8 / max(pk, 1e-6)
    best, best_q = math.inf, None
    for q in cands:
        if math.isfinite(best):
            a = _first_unstable_scale(s, q, coupling_ranges, a0, best, 6)
        else:
            a = _first_unstable_scale(s, q, coupling_ranges, a0, 8 * a0, 24)
        if a < best:
            best, best_q = a, q
    res["lower"] = float(1.0 / best) if math.isfinite(best) else 0.0
    res["worst_delta"] = None if best_q is None else [float(x) for x in best * best_q]
    # the upper bound is of the sampled-port approximation, the lower of the exact loop: they
    # may cross; the exact loop's destabilizing scale then decides (the safe, smaller margin)
    chk = check_bounds(
        pk,
        res["lower"],
        what="coupled µ",
        upper_of="AB13MD on the loop with sampled perturbation ports",
        lower_of="the exactly discretized loop",
    )
    res["upper"] = float(chk["upper"])
    res["margin"] = float(chk["margin"])
    res["margin_bounds"] = [float(x) for x in chk["margin_bounds"]]
    res["bounds_check"] = bounds_entry(chk)
    if chk["note"] is not None:
        res["bounds_check"]["note"] += (
            f"; the exactly discretized loop has spectral radius >= 1 at {best:.6g} x the worst direction"
        )
    return res
