"""Well-conditioned realizations of a discrete controller for fixed-precision targets.

Two forms are produced here, both pure functions of the discrete matrices:

* a state-space realization ``(A', B', C', D, L')`` obtained from the coefficient file's
  ``(A, B, C, D, L)`` by a similarity ``x = T z`` (balanced or modal), so that
  ``A' = T⁻¹ A T``, ``B' = T⁻¹ B``, ``C' = C T``, ``L' = T⁻¹ L``: the observer-form
  anti-windup law ``x⁺ = A x + B e + L (u − v)`` is carried over exactly;
* a second-order-section cascade in CMSIS-DSP ``arm_biquad_cascade_df2T_f32`` layout, for
  single-input controllers, together with the anti-windup gain expressed in the cascade's
  own state coordinates (the ``pState`` array ``{d1, d2}`` per stage).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as la
import scipy.signal as sig

from .errors import ExportError
from .options import SS_FORMS

#: Hankel singular values below this fraction of the largest mean the controller is not
#: minimal enough to balance. The Gramians are solved in float64 and factored by eigenvalues, so
#: an eigenvalue below ``eps·max`` is noise and a Hankel singular value (the product of two such
#: factors) is only known to about ``sqrt(eps) ≈ 1.5e-8`` of the largest: below that the
#: balancing transform (which scales by ``σ⁻½``) is built from rounding errors. The bound was
#: 1e-12, inside that noise: the same 22-state test system measured 5.9e-11 on one machine
#: and below 1e-12 on another, and was balanced on one and not on the other.
BALANCE_MIN_HSV_RATIO = 1e-8
#: A modal transform more ill-conditioned than this (near-repeated poles) is refused.
MODAL_MAX_COND = 1e8
#: Exported realization (float64) against the coefficient file: max relative frequency-response
#: error allowed for the similarity transform or the SOS factorization itself (before rounding).
#: The float64 evaluation of the response near a pole at distance d from the unit circle is
#: itself only good to about 1e-16/d, so the allowance is ``max(EXACTNESS_TOL, 1e-9/d)``.
EXACTNESS_TOL = 1e-7


def exactness_tol(A) -> float:
    """Allowed float64 frequency-response mismatch for a controller with state matrix ``A``."""
    A = np.asarray(A, float)
    if A.shape[0] == 0:
        return EXACTNESS_TOL
    delta = 1.0 - float(np.max(np.abs(np.linalg.eigvals(A))))
    return max(EXACTNESS_TOL, 1e-9 / max(delta, 1e-300))


@dataclass(frozen=True)
class StateSpaceRealization:
    """A state-space realization of the runtime law, in float64.

    Attributes
    ----------
    form : str
        ``"balanced"``, ``"modal"`` or ``"file"`` (the coefficient file's own coordinates).
    A, B, C, D, L : numpy.ndarray
        Shapes ``(n, n)``, ``(n, m)``, ``(1, n)``, ``(1, m)``, ``(n, 1)``.
    T : numpy.ndarray
        The similarity, ``x_file = T z``.
    note : str
        One line for the header: why this form, its conditioning.
    """

    form: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    L: np.ndarray
    T: np.ndarray
    note: str
    hsv: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def order(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True)
class SosRealization:
    """A single-input controller as a DF2T biquad cascade, CMSIS-DSP layout.

    Attributes
    ----------
    cmsis : numpy.ndarray
        ``(n_stages, 5)`` rows ``{b0, b1, b2, a1, a2}`` with CMSIS's sign: the feedback is
        added, ``y = b0 x + d1; d1 = b1 x + a1 y + d2; d2 = b2 x + a2 y`` (scipy's a1, a2 negated).
    L : numpy.ndarray
        ``(2 n_stages,)`` anti-windup gain in the cascade's state coordinates (pState order).
    S : numpy.ndarray
        ``(2 n_stages, n)`` map from the file's state to the cascade's state, ``d = S x``.
    D : float
        Direct feedthrough of the whole cascade (product of the stages' b0).
    source : str
        ``"file"`` when the coefficient file's ``sos`` was used, ``"derived"`` when computed here.
    note : str
    """

    cmsis: np.ndarray
    L: np.ndarray
    S: np.ndarray
    D: float
    source: str
    note: str

    @property
    def n_stages(self) -> int:
        return self.cmsis.shape[0]


# --------------------------------------------------------------------------- frequency responses


def freq_grid(n: int = 400) -> np.ndarray:
    """Normalized frequencies ``θ = ω dt`` in rad/sample: DC, then log-spaced up to Nyquist (π)."""
    return np.concatenate(([0.0], np.logspace(-6, np.log10(np.pi), n)))


def ss_freq(A, B, C, D, theta) -> np.ndarray:
    """Frequency response ``C (zI − A)⁻¹ B + D`` at ``z = exp(jθ)``; shape ``(len(theta), m)``."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    C = np.asarray(C, float).reshape(1, -1)
    D = np.asarray(D, float).reshape(1, -1)
    n = A.shape[0]
    out = np.empty((len(theta), B.shape[1]), complex)
    eye = np.eye(n)
    for i, th in enumerate(theta):
        z = np.exp(1j * th)
        out[i] = (C @ np.linalg.solve(z * eye - A, B) + D)[0] if n else D[0]
    return out


def sos_freq(sos_scipy, theta) -> np.ndarray:
    """Frequency response of a scipy-layout cascade ``[b0 b1 b2 1 a1 a2]`` at ``z = exp(jθ)``."""
    sos_scipy = np.asarray(sos_scipy, float)
    zi = np.exp(-1j * np.asarray(theta))
    h = np.ones(len(theta), complex)
    for b0, b1, b2, a0, a1, a2 in sos_scipy:
        h *= (b0 + b1 * zi + b2 * zi**2) / (a0 + a1 * zi + a2 * zi**2)
    return h


def rel_freq_error(H_ref, H, floor: float = 1e-6) -> float:
    """Max over the grid of ``|H − H_ref| / (|H_ref| + floor ‖H_ref‖∞)``, per channel.

    Relative error where the response is significant; where a channel's response is below
    ``floor`` times its own peak (near a zero, e.g. a DC zero), the error is measured against
    ``floor`` times that peak instead. Channels (columns) are normalized separately since their
    units differ.
    """
    H_ref = np.asarray(H_ref)
    H = np.asarray(H)
    if H_ref.ndim == 1:
        H_ref, H = H_ref[:, None], H[:, None]
    worst = 0.0
    for j in range(H_ref.shape[1]):
        peak = float(np.max(np.abs(H_ref[:, j]))) if H_ref.shape[0] else 0.0
        d = np.abs(H[:, j] - H_ref[:, j])
        if peak == 0.0:
            worst = max(worst, float(np.max(d)) if d.size else 0.0)
        else:
            worst = max(worst, float(np.max(d / (np.abs(H_ref[:, j]) + floor * peak))))
    return worst


def _extended_error(A, B, C, D, L, A2, B2, C2, D2, L2) -> float:
    """Frequency-response error of the map (e, u − v) → v between two realizations."""
    th = freq_grid(200)
    Z = np.zeros((1, 1))
    H1 = ss_freq(A, np.hstack([B, L]), C, np.hstack([D, Z]), th)
    H2 = ss_freq(A2, np.hstack([B2, L2]), C2, np.hstack([D2, Z]), th)
    return rel_freq_error(H1, H2)


# --------------------------------------------------------------------------- state space


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """``F`` with ``F Fᵀ = W`` for a symmetric positive semidefinite ``W`` (eigen-decomposition)."""
    W = (W + W.T) / 2
    w, V = np.linalg.eigh(W)
    return V * np.sqrt(np.clip(w, 0.0, None))


def _transform(form, A, B, C, D, L, T, Ti, note, hsv=None) -> StateSpaceRealization:
    return StateSpaceRealization(
        form,
        Ti @ A @ T,
        Ti @ B,
        C @ T,
        D.copy(),
        Ti @ L,
        T,
        note,
        np.zeros(0) if hsv is None else hsv,
    )


def balanced_discrete(A, B, C, D, L) -> StateSpaceRealization:
    """Balanced realization of a stable discrete controller (square-root method).

    The controllability and observability Gramians of ``(A, B, C)`` (the linear path
    e → v) become equal and diagonal (the Hankel singular values). The state signs are fixed
    so that every entry of ``C'`` is non-negative.

    Raises
    ------
    ExportError
        If the controller is not minimal enough to balance (a Hankel singular value below
        ``BALANCE_MIN_HSV_RATIO`` times the largest).
    """
    A, B, C, D, L = (np.asarray(M, float) for M in (A, B, C, D, L))
    n = A.shape[0]
    if n == 0:
        return StateSpaceRealization("balanced", A, B, C, D, L, np.eye(0), "no states", np.zeros(0))
    # two passes: the Gramians of a badly scaled file realization (companion form, poles near 1)
    # are themselves inaccurate; the second pass, on the nearly balanced result, corrects that.
    T1, Ti1, _ = _balancing_transform(A, B, C)
    T2, Ti2, s = _balancing_transform(Ti1 @ A @ T1, Ti1 @ B, C @ T1)
    T, Ti = T1 @ T2, Ti2 @ Ti1
    sign = np.where((C @ T)[0] < 0, -1.0, 1.0)
    T = T * sign
    Ti = sign[:, None] * Ti
    note = (
        f"balanced (square-root method, two passes): Hankel singular values {s[0]:.3g} .. {s[-1]:.3g}, "
        f"cond(T) {np.linalg.cond(T):.3g}"
    )
    return _transform("balanced", A, B, C, D, L, T, Ti, note, s)


def _balancing_transform(A, B, C):
    """One square-root balancing pass: ``(T, T⁻¹, Hankel singular values)``."""
    Wc = la.solve_discrete_lyapunov(A, B @ B.T)
    Wo = la.solve_discrete_lyapunov(A.T, C.T @ C)
    R = _psd_factor(Wc)
    Q = _psd_factor(Wo)
    U, s, Vt = la.svd(Q.T @ R)
    if s[0] == 0.0 or s[-1] <= BALANCE_MIN_HSV_RATIO * s[0]:
        ratio = 0.0 if s[0] == 0.0 else s[-1] / s[0]
        raise ExportError(
            f"cannot balance: the controller is not minimal (smallest/largest Hankel singular value "
            f"{ratio:.1e} <= {BALANCE_MIN_HSV_RATIO:.0e})"
        )
    r = s**-0.5
    return (R @ Vt.T) * r, (U * r).T @ Q.T, s


def modal_discrete(A, B, C, D, L) -> StateSpaceRealization:
    """Real modal (block-diagonal) realization, each mode scaled so that ``‖B'_i‖ = ‖C'_i‖``.

    Real poles give 1×1 blocks, complex pairs ``σ ± jω`` give ``[[σ, ω], [−ω, σ]]``; modes are
    ordered by decreasing modulus.

    Raises
    ------
    ExportError
        If the eigenvector matrix is ill-conditioned (near-repeated or defective poles).
    """
    A, B, C, D, L = (np.asarray(M, float) for M in (A, B, C, D, L))
    n = A.shape[0]
    if n == 0:
        return StateSpaceRealization("modal", A, B, C, D, L, np.eye(0), "no states")
    lam, V = la.eig(A)
    order = np.lexsort((-lam.imag, -np.abs(lam)))
    cols, blocks = [], []
    tol = 1e-10
    for i in order:
        li = lam[i]
        if abs(li.imag) <= tol * max(1.0, abs(li)):
            v = V[:, i].real
            cols.append(v / np.linalg.norm(v))
            blocks.append(1)
        elif li.imag > 0:
            v = V[:, i]
            v = v / np.linalg.norm(v)
            cols.extend([v.real, v.imag])
            blocks.append(2)
    T = np.column_stack(cols)
    if T.shape != (n, n):
        raise ExportError("modal form: eigenvalues do not come in conjugate pairs")
    cond = np.linalg.cond(T)
    if not np.isfinite(cond) or cond > MODAL_MAX_COND:
        raise ExportError(
            f"modal form is ill-conditioned (cond(T) {cond:.2g} > {MODAL_MAX_COND:.0e}: near-repeated poles); "
            "use --ss-form balanced"
        )
    Ti = la.solve(T, np.eye(n))
    Bt, Ct = Ti @ B, C @ T
    scale = np.ones(n)
    k = 0
    for size in blocks:
        sl = slice(k, k + size)
        nb, nc = np.linalg.norm(Bt[sl]), np.linalg.norm(Ct[:, sl])
        if nb > 0 and nc > 0:
            scale[sl] = np.sqrt(nc / nb)
        k += size
    # z_new = diag(scale) z  ->  T_new = T diag(1/scale)
    T = T / scale
    Ti = scale[:, None] * Ti
    note = f"modal (real block-diagonal, per-mode scaled): cond(T) {np.linalg.cond(T):.3g}"
    return _transform("modal", A, B, C, D, L, T, Ti, note)


def state_space_realization(A, B, C, D, L, form: str = "auto") -> StateSpaceRealization:
    """The exported state-space realization.

    Parameters
    ----------
    A, B, C, D, L : array_like
        The coefficient file's discrete matrices and anti-windup gain (zeros if none).
    form : {"auto", "balanced", "modal", "file"}
        ``auto`` balances when the controller is minimal and falls back to modal otherwise.

    Returns
    -------
    StateSpaceRealization

    Raises
    ------
    ExportError
        If the form cannot be built, or if the transformed realization does not reproduce
        the file's (e, u − v) → v map to :func:`exactness_tol` in float64.
    """
    A, B, C, D, L = (np.asarray(M, float) for M in (A, B, C, D, L))
    if form not in SS_FORMS:
        raise ExportError(f"unknown state-space form {form!r}; choose one of {', '.join(SS_FORMS)}")
    if form == "file":
        n = A.shape[0]
        real = StateSpaceRealization(
            "file", A, B, C, D, L, np.eye(n), "as written in the coefficient file (not re-conditioned)"
        )
    elif form == "balanced":
        real = balanced_discrete(A, B, C, D, L)
    elif form == "modal":
        real = modal_discrete(A, B, C, D, L)
    else:
        try:
            real = balanced_discrete(A, B, C, D, L)
        except ExportError as e:
            real = modal_discrete(A, B, C, D, L)
            real = StateSpaceRealization(
                real.form,
                real.A,
                real.B,
                real.C,
                real.D,
                real.L,
                real.T,
                real.note + f"; balanced refused: {e}",
                real.hsv,
            )
    if real.order:
        err = _extended_error(A, B, C, D, L, real.A, real.B, real.C, real.D, real.L)
        tol = exactness_tol(A)
        if not err <= tol:
            raise ExportError(
                f"the {real.form} realization does not reproduce the controller in float64 "
                f"(relative frequency-response error {err:.2e} > {tol:.1e})"
            )
    return real


# --------------------------------------------------------------------------- second-order sections


def transmission_zeros(A, B, C, D) -> np.ndarray:
    """Finite zeros of a SISO system from the pencil ``([[A, B], [C, D]], diag(I, 0))``."""
    n = A.shape[0]
    M = np.block([[A, B], [C, D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    alpha, beta = la.eig(M, N, right=False, homogeneous_eigvals=True)
    scale = max(1.0, float(np.max(np.abs(M))))
    finite = np.abs(beta) > 1e-10 * np.abs(alpha) / scale
    z = alpha[finite] / beta[finite]
    z = z[np.abs(z) < 1e8]
    # conjugate pairs come out of LAPACK exactly; clean tiny imaginary parts of real zeros
    z = np.where(np.abs(z.imag) <= 1e-12 * np.maximum(1.0, np.abs(z)), z.real, z)
    return z


def sos_from_ss(A, B, C, D) -> np.ndarray:
    """Scipy-layout SOS ``[b0 b1 b2 1 a1 a2]`` of a stable SISO discrete system.

    Poles from ``eig(A)``, zeros from the system pencil (never through the ill-conditioned
    polynomial form), pairing by :func:`scipy.signal.zpk2sos` (poles nearest the unit circle in
    the last stage). scipy fills missing zeros with zeros at the origin, a time advance of one
    sample each for a digital filter; those factors ``z`` are divided back out here so that the
    cascade is the system's own transfer function.
    """
    A, B, C, D = (np.asarray(M, float) for M in (A, B, C, D))
    n = A.shape[0]
    if n == 0:
        return np.array([[float(D[0, 0]), 0.0, 0.0, 1.0, 0.0, 0.0]])
    p = la.eigvals(A)
    z = transmission_zeros(A, B, C, D)
    th = np.linspace(0.05, 3.0, 41)
    H = ss_freq(A, B, C, D, th)[:, 0]
    zz = np.exp(1j * th)
    G = np.array([np.prod(w - z) / np.prod(w - p) for w in zz])
    k = float(np.real(np.vdot(G, H) / np.vdot(G, G)))
    sos = np.array(sig.zpk2sos(z, p, k, pairing="nearest"), float)
    r = len(p) - len(z)  # factors z added by scipy's padding
    while r > 0:
        for row in sos:
            if row[2] == 0.0 and np.any(row[:2] != 0.0):
                row[1:3] = row[0:2].copy()
                row[0] = 0.0
                r -= 1
                break
        else:  # pragma: no cover - scipy always pads with exact zeros
            raise ExportError("cannot remove scipy's padding zeros from the SOS form")
    return sos


def cascade_ss(cmsis) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State-space model of a DF2T cascade in CMSIS layout; state order = CMSIS ``pState``."""
    cmsis = np.asarray(cmsis, float)
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = 1.0
    for b0, b1, b2, a1, a2 in cmsis:
        Aj = np.array([[a1, 1.0], [a2, 0.0]])
        Bj = np.array([[b1 + a1 * b0], [b2 + a2 * b0]])
        Cj = np.array([[1.0, 0.0]])
        k = A.shape[0]
        A = np.block([[A, np.zeros((k, 2))], [Bj @ C, Aj]])
        B = np.vstack([B, Bj * D])
        C = np.hstack([b0 * C, Cj])
        D = b0 * D
    return A, B, C, D


def _state_map(A, B, C, As, Bs, Cs) -> tuple[np.ndarray, float]:
    """Least-squares ``S`` with ``S A = As S``, ``S B = Bs``, ``Cs S = C``; and the relative residual."""
    n, ns = A.shape[0], As.shape[0]
    In, Is = np.eye(n), np.eye(ns)
    M = np.vstack([np.kron(A.T, Is) - np.kron(In, As), np.kron(B.T, Is), np.kron(In, Cs)])
    rhs = np.concatenate([np.zeros(n * ns), Bs.ravel(order="F"), C.ravel(order="F")])
    sol, *_ = la.lstsq(M, rhs)
    S = sol.reshape((ns, n), order="F")
    scale = max(float(np.linalg.norm(rhs)), 1e-300)
    return S, float(np.linalg.norm(M @ sol - rhs) / scale)


def sos_realization(A, B, C, D, L, sos_file=None) -> SosRealization:
    """The controller as a CMSIS-layout DF2T cascade with the anti-windup gain carried over.

    Parameters
    ----------
    A, B, C, D, L : array_like
        Discrete matrices of a single-input controller and its anti-windup gain.
    sos_file : array_like or None
        The coefficient file's ``sos`` (scipy layout); used when given, after checking it
        matches the state space.

    Returns
    -------
    SosRealization

    Raises
    ------
    ExportError
        Several inputs; an ``sos`` that does not match the state space; an anti-windup gain
        that cannot be expressed in cascade coordinates (the controller is not minimal).
    """
    A, B, C, D, L = (np.asarray(M, float) for M in (A, B, C, D, L))
    if B.shape[1] != 1:
        raise ExportError(
            f"'inputs': --realization sos needs a single-input controller, this one has {B.shape[1]} inputs "
            "(only the rate_error form is a single-input cascade); use --realization ss"
        )
    th = freq_grid(300)
    H = ss_freq(A, B, C, D, th)[:, 0]
    tol = exactness_tol(A)
    if sos_file is not None:
        sos = np.asarray(sos_file, float)
        if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] == 0:
            raise ExportError(f"'sos' must be a list of [b0 b1 b2 a0 a1 a2] rows, got shape {sos.shape}")
        if np.any(sos[:, 3] == 0.0):
            raise ExportError("'sos' has a row with a0 = 0")
        sos = sos / sos[:, 3:4]
        err = rel_freq_error(H, sos_freq(sos, th))
        if not err <= tol:
            raise ExportError(
                f"the file's 'sos' does not match its discrete state space "
                f"(relative frequency-response error {err:.2e}); fix the file or drop 'sos'"
            )
        source = "file"
    else:
        sos = sos_from_ss(A, B, C, D)
        err = rel_freq_error(H, sos_freq(sos, th))
        if not err <= tol:
            raise ExportError(
                f"cannot factor the controller into second-order sections accurately "
                f"(relative frequency-response error {err:.2e} > {tol:.1e}); use --realization ss"
            )
        source = "derived"
    cmsis = np.column_stack([sos[:, 0], sos[:, 1], sos[:, 2], -sos[:, 4], -sos[:, 5]])
    As, Bs, Cs, Ds = cascade_ss(cmsis)
    n, ns = A.shape[0], As.shape[0]
    if not np.any(L):
        S = np.zeros((ns, n))
        note = f"{cmsis.shape[0]} DF2T stages ({source}); no anti-windup gain in the file"
    else:
        S, res = _state_map(A, B, C, As, Bs, Cs)
        Ls = S @ L
        err = _extended_error(A, B, C, D, L, As, Bs, Cs, np.array([[Ds]]), Ls)
        if not (res <= 1e-9 and err <= tol):
            raise ExportError(
                "cannot carry the anti-windup gain L into SOS coordinates (the controller is not "
                f"minimal: state-map residual {res:.1e}, (e, u-v) -> v error {err:.1e}); use --realization ss"
            )
        note = (
            f"{cmsis.shape[0]} DF2T stages ({source}); anti-windup gain mapped into the cascade state "
            f"(d = S x, |S| cond {np.linalg.cond(S):.3g})"
        )
    return SosRealization(cmsis, (S @ L).ravel(), S, float(Ds), source, note)
