"""Disk margins of the coupled loop at the plant input: loop-at-a-time and simultaneous, each with
its frequency and destabilizing complex gains, checked by closing the loop with them.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.axes import ARRAY_ORDER

from ..mu import Block, mu_lower, mu_upper, refine_peak
from .discrete import DPlant
from .loop import AxisLaw, loop_at_input


def dfreq(A, B, C, D, dt: float, omega) -> np.ndarray:
    """Discrete frequency response ``C (zI - A)^-1 B + D`` at ``z = exp(j w dt)``, shape ``(nf, ny, nu)``."""
    import scipy.linalg as la

    omega = np.atleast_1d(np.asarray(omega, float))
    H, Q = la.hessenberg(np.asarray(A, float), calc_q=True)
    Bh = Q.T @ B
    Ch = C @ Q
    n = A.shape[0]
    out = np.empty((omega.size, C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(n)
    for k, w in enumerate(omega):
        z = np.exp(1j * w * dt)
        out[k] = Ch @ np.linalg.solve(z * eye - H, Bh) + D
    return out


def default_omega(dt: float, n: int = 600) -> np.ndarray:
    """Log grid from 0.01 rad/s to just below the Nyquist frequency ``pi/dt``."""
    return np.logspace(-2, math.log10(0.999 * math.pi / dt), n)


def disk_gain_phase(alpha: float) -> tuple[float, float, float]:
    """Balanced (skew 0) disk of size ``alpha``: (gain low, gain high [-], phase [deg])."""
    if not math.isfinite(alpha) or alpha >= 2.0:
        return 0.0, math.inf, 90.0 if not math.isfinite(alpha) else math.degrees(2 * math.atan(alpha / 2))
    lo = (1 - alpha / 2) / (1 + alpha / 2)
    hi = (1 + alpha / 2) / (1 - alpha / 2)
    return lo, hi, math.degrees(2 * math.atan(alpha / 2))


def _gain(delta: complex) -> complex:
    """The multiplicative loop gain of a balanced-disk perturbation ``delta``."""
    return (1 + delta / 2) / (1 - delta / 2)


def disk_margins(plant: DPlant, laws: list[AxisLaw], *, mode: str = "rate", omega=None) -> dict:
    """Loop-at-a-time and simultaneous balanced disk margins at the plant input.

    Returns
    -------
    dict
        ``loop_at_a_time[axis] = {alpha, gain_margin [lo, hi], phase_margin_deg, frequency_rad_s}``,
        ``simultaneous = {alpha, alpha_lower, gain_margin, phase_margin_deg, frequency_rad_s,
        delta [complex per axis, array order], check}`` and the curves ``omega``, ``alpha_curves``.
    """
    A, B, C, D = loop_at_input(plant, laws, mode)
    dt = plant.dt
    omega = default_omega(dt) if omega is None else np.asarray(omega, float)
    I2 = np.eye(2)

    def M_at(w):
        G = dfreq(A, B, C, D, dt, [w])[0]
        S = np.linalg.inv(I2 - G)
        return S - 0.5 * I2

    def lat_M(w, i):
        """Loop-at-a-time: channel i broken, channel j closed."""
        G = dfreq(A, B, C, D, dt, [w])[0]
        j = 1 - i
        # with u_j closed: u_c_i = G_ii u_i + G_ij u_j, u_j = G_ji u_i + G_jj u_j
        gi = G[i, i] + G[i, j] * G[j, i] / (1 - G[j, j])
        return 1.0 / (1 - gi) - 0.5

    Gf = dfreq(A, B, C, D, dt, omega)
    Sf = np.linalg.inv(I2[None] - Gf) - 0.5 * I2[None]
    out: dict = {"loop_at_a_time": {}, "omega": omega, "alpha_curves": {}}
    for i, name in enumerate(ARRAY_ORDER):
        j = 1 - i
        gi = Gf[:, i, i] + Gf[:, i, j] * Gf[:, j, i] / (1 - Gf[:, j, j])
        mag = np.abs(1.0 / (1 - gi) - 0.5)

        def lat_abs(w: float, i: int = i) -> float:
            return float(abs(lat_M(w, i)))

        pk, wpk = refine_peak(lat_abs, omega, mag)
        a = 1.0 / pk
        lo, hi, pm = disk_gain_phase(a)
        d = 1.0 / lat_M(wpk, i)  # det(1 - M d) = 0, |d| = alpha
        gains: list[complex] = [1.0 + 0j, 1.0 + 0j]
        gains[i] = _gain(d)
        out["loop_at_a_time"][name] = {
            "alpha": a,
            "gain_margin": [lo, hi],
            "gain_margin_db": [20 * math.log10(lo) if lo > 0 else -math.inf, 20 * math.log10(hi)],
            "phase_margin_deg": pm,
            "frequency_rad_s": wpk,
            "delta": [float(d.real), float(d.imag)],
            "check": perturbed_input_loop(plant, laws, gains, mode=mode, frequency_rad_s=wpk),
        }
        out["alpha_curves"][name] = 1.0 / mag
    blocks = (Block("complex"), Block("complex"))
    up = np.array([mu_upper(Sf[k], blocks).value for k in range(omega.size)])
    pk, wpk = refine_peak(lambda w: mu_upper(M_at(w), blocks).value, omega, up)
    Mpk = M_at(wpk)
    lo_mu, Dl = mu_lower(Mpk, blocks, n_starts=8)
    a = 1.0 / pk
    lo, hi, pm = disk_gain_phase(a)
    sim = {
        "alpha": a,
        "alpha_lower_bound_mu": 1.0 / lo_mu if lo_mu > 0 else math.inf,
        "gain_margin": [lo, hi],
        "gain_margin_db": [20 * math.log10(lo) if lo > 0 else -math.inf, 20 * math.log10(hi)],
        "phase_margin_deg": pm,
        "frequency_rad_s": wpk,
        "method": "1/sup mu(S - I/2), two complex scalar blocks (AB13MD; exact for this structure)",
    }
    if Dl is not None:
        delta = np.diag(Dl)
        sim["delta"] = [[float(d.real), float(d.imag)] for d in delta]
        sim["check"] = perturbed_input_loop(plant, laws, [_gain(d) for d in delta], mode=mode, frequency_rad_s=wpk)
    out["simultaneous"] = sim
    out["alpha_curves"]["simultaneous"] = 1.0 / up
    return out


def perturbed_input_loop(
    plant: DPlant, laws, gains, *, mode: str = "rate", frequency_rad_s: float | None = None
) -> dict:
    """Brute-force check: close the loop with complex gains ``u_in = diag(gains) u_c``.

    Returns the pole nearest the unit circle (and, with ``frequency_rad_s``, its distance to
    ``exp(j w dt)``), the spectral radius, and the spectral radius with the perturbation
    shrunk to 99 % of its disk size (should be stable).
    """
    A, B, C, D = loop_at_input(plant, laws, mode)
    F = np.diag(np.asarray(gains, complex))

    def closed(Fm):
        # u_in = F u_c, u_c = C X + D u_in  =>  u_in = (I - F D)^-1 F C X
        K = np.linalg.solve(np.eye(2) - Fm @ D, Fm @ C)
        return A + B @ K

    ev = np.linalg.eigvals(closed(F))
    k = int(np.argmin(np.abs(np.abs(ev) - 1)))
    res = {
        "pole": [float(ev[k].real), float(ev[k].imag)],
        "pole_modulus": float(abs(ev[k])),
        "spectral_radius": float(np.max(np.abs(ev))),
    }
    if frequency_rad_s is not None:
        res["distance_to_exp_jwT"] = float(np.min(np.abs(ev - np.exp(1j * frequency_rad_s * plant.dt))))
    # shrink the disk perturbation delta (not the gain) to 99 %
    d = np.array([2 * (g - 1) / (g + 1) for g in np.asarray(gains, complex)])
    F99 = np.diag([_gain(0.99 * x) for x in d])
    res["spectral_radius_99"] = float(np.max(np.abs(np.linalg.eigvals(closed(F99)))))
    return res
