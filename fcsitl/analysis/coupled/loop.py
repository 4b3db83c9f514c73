"""Both axes' discrete controllers (from their coefficient files) closed around the discrete coupled
plant with the firmware's signal conventions; the loop broken at the plant input; closed-loop
stability (spectral radius, poles at z = 1 set aside).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import firmware_model.coeffs as schema
from firmware_model.axes import ARRAY_ORDER, AXES

from ...errors import FcsitlError
from .discrete import DPlant
from .path import MODES


@dataclass(frozen=True)
class AxisLaw:
    """One axis's discrete controller with its input map (see :func:`load_pair`)."""

    axis: str
    method: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    dt: float
    outer_gain: float  #: attitude-mode outer loop [1/s]
    source: str = ""

    @property
    def needs_attitude(self) -> bool:
        return any(n in ("attitude", "attitude_error") for n in self.inputs)


def _law(c: schema.Coefficients) -> AxisLaw:
    return AxisLaw(
        axis=c.axis,
        method=c.method,
        A=np.asarray(c.A, float),
        B=np.asarray(c.B, float),
        C=np.asarray(c.C, float).reshape(1, -1),
        D=np.asarray(c.D, float).reshape(1, -1),
        inputs=tuple(c.input_names),
        dt=float(c.dt),
        outer_gain=float(schema.outer_loop_value(c, "attitude_gain_1_s")),
        source=c.source,
    )


def load_pair(files) -> list[AxisLaw]:
    """The two axis controllers (coefficient files or loaded ``Coefficients``) in array order.

    Raises
    ------
    FcsitlError
        Not one file per axis, or different sample rates.
    """
    laws: dict[str, AxisLaw] = {}
    for f in files:
        c = f if isinstance(f, schema.Coefficients) else schema.load(f)
        if c.axis in laws:
            raise FcsitlError(f"two controllers for the {c.axis} axis ({laws[c.axis].source} and {c.source})")
        laws[c.axis] = _law(c)
    missing = [a for a in AXES if a not in laws]
    if missing:
        raise FcsitlError(f"--pair needs one coefficient file per axis; missing: {', '.join(missing)}")
    if abs(laws["pitch"].dt - laws["roll"].dt) > 1e-12:
        raise FcsitlError(
            f"the pair runs at different rates ({1 / laws['pitch'].dt:g} and {1 / laws['roll'].dt:g} Hz); "
            "one loop rate is needed"
        )
    return [laws[a] for a in ARRAY_ORDER]


_SIGNALS = ("y", "att", "r", "ac")  # gyro reading, attitude, rate command, attitude command


def _input_map(law: AxisLaw, mode: str) -> np.ndarray:
    """``E`` with controller input ``e = E @ [y, att, r, ac]`` of this axis (rate or attitude mode)."""
    E = np.zeros((len(law.inputs), 4))
    for j, name in enumerate(law.inputs):
        row = {
            "rate_error": (-1, 0, 1, 0),
            "rate_cmd": (0, 0, 1, 0),
            "rate": (1, 0, 0, 0),
            "attitude_error": (0, -1, 0, 1),
            "attitude_cmd": (0, 0, 0, 1),
            "attitude": (0, 1, 0, 0),
        }.get(name)
        if row is None:
            raise FcsitlError(f"{law.source}: controller input {name!r} is not known to the loop analysis")
        E[j] = row
    if mode == "attitude":
        # the firmware's outer loop: r = g (ac - att); the setpoint is the attitude command
        g = law.outer_gain
        E[:, 3] += g * E[:, 2]
        E[:, 1] -= g * E[:, 2]
        E[:, 2] = 0.0
    return E


@dataclass(frozen=True)
class Loop:
    """A discrete closed loop ``X+ = A X + B v``, ``out = C X + D v``.

    Inputs ``v = [w (nw), r (2), ac (2)]``; outputs ``[z (nz), y (2), rate (2), u (2), att (2)]``
    (array order within each); ``names`` gives the slices.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    inputs: dict
    outputs: dict


def _blocks(laws):
    Ak = [lw.A for lw in laws]
    nk = [a.shape[0] for a in Ak]
    return nk, sum(nk)


def close_pair(plant: DPlant, laws: list[AxisLaw], mode: str = "rate") -> Loop:
    """Both controllers around the discrete plant (linear: no saturation)."""
    if mode not in MODES:
        raise FcsitlError(f"mode must be rate or attitude, got {mode!r}")
    for lw in laws:
        if abs(lw.dt - plant.dt) > 1e-12:
            raise FcsitlError(f"{lw.source}: controller period {lw.dt} s differs from the plant's {plant.dt} s")
    npl = plant.A.shape[0]
    nw = plant.Bw.shape[1]
    nk, nks = _blocks(laws)
    N = npl + nks
    A = np.zeros((N, N))
    B = np.zeros((N, nw + 4))
    Cy, Ca = plant.C["meas"], plant.C.get("att")
    if Ca is None or not np.any(Ca):
        if any(lw.needs_attitude for lw in laws) or mode == "attitude":
            raise FcsitlError("the loop needs the attitude: build the plant path with attitude=True")
        Ca = np.zeros((2, npl))
    # u = Ku X + Kv [r, ac]
    Ku = np.zeros((2, N))
    Kv = np.zeros((2, 4))
    off = npl
    for i, lw in enumerate(laws):
        E = _input_map(lw, mode)
        sig_x = np.vstack([Cy[i], Ca[i]])  # (2, npl): y_i, att_i
        ex = E[:, :2] @ sig_x  # controller input from the plant state
        er = np.zeros((E.shape[0], 4))
        er[:, i] = E[:, 2]  # r_i
        er[:, 2 + i] = E[:, 3]  # ac_i
        ks = slice(off, off + nk[i])
        Ku[i, :npl] = (lw.D @ ex)[0]
        Ku[i, ks] = lw.C[0]
        Kv[i] = (lw.D @ er)[0]
        A[ks, :npl] = lw.B @ ex
        A[ks, ks] = lw.A
        B[ks, nw:] = lw.B @ er
        off += nk[i]
    A[:npl, :npl] = plant.A
    A[:npl] += plant.B @ Ku
    B[:npl, :nw] = plant.Bw
    B[:npl, nw:] += plant.B @ Kv
    rows, Cs, Ds = {}, [], []
    r0 = 0
    for name in ("z", "meas", "rate", "u", "att"):
        if name == "u":
            Cn, Dn = Ku, np.hstack([np.zeros((2, nw)), Kv])
        elif name in plant.C:
            Cn = np.hstack([plant.C[name], np.zeros((plant.C[name].shape[0], nks))])
            Dn = np.hstack([plant.Dw[name], np.zeros((plant.C[name].shape[0], 4))])
            Dp = plant.D[name]
            if np.any(Dp):
                Cn = Cn + Dp @ Ku
                Dn = Dn + np.hstack([np.zeros((Dp.shape[0], nw)), Dp @ Kv])
        else:
            continue
        rows[name] = slice(r0, r0 + Cn.shape[0])
        r0 += Cn.shape[0]
        Cs.append(Cn)
        Ds.append(Dn)
    return Loop(
        A,
        B,
        np.vstack(Cs),
        np.vstack(Ds),
        plant.dt,
        {"w": slice(0, nw), "r": slice(nw, nw + 2), "ac": slice(nw + 2, nw + 4)},
        rows,
    )


def loop_at_input(plant: DPlant, laws: list[AxisLaw], mode: str = "rate") -> tuple[np.ndarray, ...]:
    """The loop broken at the plant input: ``(A, B, C, D)`` from the plant's command ``u_in`` to
    the controllers' command ``u_c`` (references zero). The loop closes with ``u_in = u_c``, so
    the negative-feedback loop gain is ``L = -G`` and the input sensitivity ``S = (I - G)^-1``."""
    npl = plant.A.shape[0]
    nk, nks = _blocks(laws)
    N = npl + nks
    A = np.zeros((N, N))
    B = np.zeros((N, 2))
    C = np.zeros((2, N))
    D = np.zeros((2, 2))
    A[:npl, :npl] = plant.A
    B[:npl] = plant.B
    Cy = plant.C["meas"]
    Ca = plant.C.get("att", np.zeros((2, npl)))
    off = npl
    for i, lw in enumerate(laws):
        E = _input_map(lw, mode)
        ex = E[:, :2] @ np.vstack([Cy[i], Ca[i]])
        ks = slice(off, off + nk[i])
        A[ks, :npl] = lw.B @ ex
        A[ks, ks] = lw.A
        C[i, :npl] = (lw.D @ ex)[0]
        C[i, ks] = lw.C[0]
        off += nk[i]
    return A, B, C, D


#: a pole this close to z = 1 counts as one of the loop's structural integrators (see ``marginal``)
MARGINAL_TOL = 1e-7


def spectral_radius(A: np.ndarray, marginal: int = 0) -> float:
    """Largest pole modulus of a discrete system matrix (< 1: stable).

    ``marginal`` poles at ``z = 1`` (within :data:`MARGINAL_TOL`) are left out: a loop's
    structural integrators that no parameter moves (dynamic inversion's pole at ``s = 0``).
    """
    if not A.size:
        return 0.0
    ev = np.linalg.eigvals(A)
    if marginal:
        d = np.abs(ev - 1.0)
        order = np.argsort(d)
        drop = [j for j in order[:marginal] if d[j] < MARGINAL_TOL]
        ev = np.delete(ev, drop)
    return float(np.max(np.abs(ev))) if ev.size else 0.0


def marginal_poles(A: np.ndarray) -> int:
    """Number of poles within :data:`MARGINAL_TOL` of ``z = 1``."""
    return int(np.sum(np.abs(np.linalg.eigvals(A) - 1.0) < MARGINAL_TOL)) if A.size else 0
