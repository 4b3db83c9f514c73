"""The coupled 2x2 loop: exact discretization, the loop's conventions, disk margins against a
brute-force perturbed loop, stability limits, µ, and the ``fcsitl analyze --pair`` command."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import control as ct
import numpy as np
import pytest
from scipy.linalg import expm

from fcsitl.airframe import load_airframe
from fcsitl.analysis import coupled as C
from fcsitl.models.rotor import rotor_matrices, rotor_params
from fcsitl.models.uncertain import nominal_plant
from firmware_model.axes import ARRAY_ORDER

RATE = 400.0
DT = 1.0 / RATE


@pytest.fixture(scope="module")
def af():
    return load_airframe()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from fcsitl.design.cache import default_coefficient_files

    d = tmp_path_factory.mktemp("coeffs")
    out = {}
    for m in ("hinf", "di"):
        f = default_coefficient_files(d, method=m)
        out[m] = [f["pitch"], f["roll"]]
    return out


def setup(af, files, method="hinf", **kw):
    laws = C.load_pair(files[method])
    rot = kw.pop("rotor", rotor_params(af))
    s = C.Setup(af, rot, C.path_config(af, **kw), laws)
    A = C.close_pair(C.build_plant(s), laws).A
    return replace(s, marginal=C.marginal_poles(A))


def _simulate_continuous(cont, u_seq, dt, delay_s, latency_s, n_sub=40):
    """Brute force: the continuous path driven by the delayed, held command, integrated exactly on
    a fine grid (matrix exponential per sub-step), sampled at t_k - latency."""
    A, Bu = cont.A, cont.Bu
    n = A.shape[0]
    h = dt / n_sub
    M = np.zeros((n + 2, n + 2))
    M[:n, :n], M[:n, n:] = A, Bu
    E = expm(M * h)
    Phi, G = E[:n, :n], E[:n, n:]
    steps = len(u_seq) * n_sub
    x = np.zeros(n)
    xs = [x]
    for j in range(steps):
        t = j * h + 0.5 * h  # mid-step: which command is applied
        k = int(math.floor((t - delay_s) / dt + 1e-12))
        u = u_seq[k] if k >= 0 else np.zeros(2)
        x = Phi @ x + G @ u
        xs.append(x)
    xs = np.array(xs)
    out = []
    for k in range(len(u_seq)):
        j = round((k * dt - latency_s) / h)
        out.append(cont.C["meas"] @ xs[j] if j >= 0 else np.zeros(2))
    return np.array(out)


@pytest.mark.parametrize("servo", ["first_order", "second_order", "ideal"])
@pytest.mark.parametrize("delay_s,latency_s", [(0.0, 0.0), (0.6 * DT, 1.3 * DT), (2 * DT, 0.25 * DT)])
def test_discretization_is_exact(af, servo, delay_s, latency_s):
    """The discrete plant (ZOH, delay states, fractional gyro latency, anti-alias filter) equals a
    fine-grid exact integration of the continuous path sampled at t_k - latency (to 1e-12)."""
    p = rotor_params(af, coupling_scale=1.0)
    cfg = C.path_config(af, servo=servo, latency_s=latency_s, delay_s=delay_s, antialias_hz=80.0)
    cont = C.continuous_path(rotor_matrices(p), cfg, attitude=True)
    dp = C.discrete_plant(cont, DT, cfg)
    rng = np.random.default_rng(7)
    u = rng.uniform(-0.3, 0.3, (60, 2))
    xi = np.zeros(dp.A.shape[0])
    y = []
    for k in range(len(u)):
        y.append(dp.C["meas"] @ xi + dp.D["meas"] @ u[k])
        xi = dp.A @ xi + dp.B @ u[k]
    ref = _simulate_continuous(cont, u, DT, delay_s, latency_s, n_sub=40)
    assert np.max(np.abs(np.array(y) - ref)) < 1e-12 * max(1.0, np.max(np.abs(ref)))


def test_decoupled_loop_is_the_per_axis_loops(af, files):
    """Coupling zero, ideal servo, ideal gyro: the MIMO closed-loop poles are those of each axis's
    discrete loop as the design pipeline checks it (ZOH plant, controller on the rate error)."""
    s = setup(af, files, servo="ideal")
    ev = np.linalg.eigvals(C.close_pair(C.build_plant(s), s.laws).A)
    ref = []
    for name, lw in zip(ARRAY_ORDER, s.laws, strict=True):
        Gd = ct.sample_system(nominal_plant(af.axis(name)), DT, method="zoh")
        Kd = ct.ss(lw.A, lw.B, lw.C, lw.D, DT)
        ref.extend(ct.feedback(Gd * Kd, 1).poles())
    assert np.sort_complex(ev) == pytest.approx(np.sort_complex(np.array(ref)), abs=1e-9)


def test_disk_margins_brute_force(af, files):
    """Closing the loop with the margin's complex gains puts a pole on the unit circle at
    exp(j w T); 99 % of that perturbation leaves the loop stable. Both loop-at-a-time and
    simultaneous, on the coupled loop (typical coupling)."""
    s = setup(af, files, rotor=rotor_params(af, coupling_scale=1.0))
    plant = C.build_plant(s)
    dm = C.disk_margins(plant, s.laws)
    cases = [dm["loop_at_a_time"][a] for a in ARRAY_ORDER] + [dm["simultaneous"]]
    for d in cases:
        chk = d["check"]
        assert abs(chk["pole_modulus"] - 1.0) < 1e-8
        assert chk["distance_to_exp_jwT"] < 1e-6
        assert chk["spectral_radius_99"] < 1.0
    sim = dm["simultaneous"]
    # the simultaneous margin is no larger than either loop-at-a-time one
    assert sim["alpha"] <= min(dm["loop_at_a_time"][a]["alpha"] for a in ARRAY_ORDER) * (1 + 1e-6)
    # two complex scalars: the D-scaled upper bound is exact, the power-iteration lower bound meets it
    assert sim["alpha_lower_bound_mu"] == pytest.approx(sim["alpha"], rel=1e-4)
    lo, hi, pm = C.disk_gain_phase(sim["alpha"])
    assert sim["gain_margin"] == [lo, hi] and lo * hi == pytest.approx(1.0)


def test_loop_at_a_time_matches_python_control(af, files):
    """Decoupled loop: each axis's loop-at-a-time disk margin equals python-control's
    disk_margins of that axis's discrete loop gain (an independent implementation)."""
    s = setup(af, files)
    plant = C.build_plant(s)
    dm = C.disk_margins(plant, s.laws)
    A, B, Cc, D = C.loop_at_input(plant, s.laws)
    G = ct.ss(A, B, Cc, D, DT)
    w = C.default_omega(DT, 2000)
    for i, a in enumerate(ARRAY_ORDER):
        L = -G[i, i]
        alpha, _, _ = ct.disk_margins(L, w, skew=0.0)
        assert dm["loop_at_a_time"][a]["alpha"] == pytest.approx(alpha, rel=2e-3)  # ours is peak-refined
        assert dm["loop_at_a_time"][a]["alpha"] <= alpha * (1 + 1e-9)


def test_coupling_limit_against_python_control(af, files):
    """The bisected coupling limit: at 0.999x the loop built independently with python-control
    (ZOH of rotor + servo, interconnected with both discrete controllers) is stable, at 1.001x not."""
    s = setup(af, files)
    lim = C.coupling_limit(s)
    k = lim["limit"]
    assert 0.5 < k < 10.0
    typ = af.plant.rotor.typical_coupling

    def radius(scale):
        p = rotor_params(af, coupling={"A_b": scale * typ["A_b"], "B_a": scale * typ["B_a"]})
        A, B, Cr = rotor_matrices(p)
        rot = ct.ss(A, B, Cr, 0, inputs=["d_lat", "d_lon"], outputs=["p", "q"])
        servos = [
            ct.ss(
                [[-af.axis(a).servo_bandwidth]],
                [[af.axis(a).servo_bandwidth]],
                [[1.0]],
                0,
                inputs=[f"u{i}"],
                outputs=[f"d{i}"],
            )
            for i, a in enumerate(ARRAY_ORDER)
        ]
        sv = ct.append(*servos)
        G = ct.sample_system(ct.series(sv, rot), DT, method="zoh")
        Ks = [ct.ss(lw.A, lw.B, lw.C, lw.D, DT) for lw in s.laws]
        K = ct.append(*Ks)  # inputs: rate errors (roll, pitch) -> commands (roll, pitch)
        cl = ct.feedback(G * K, np.eye(2))
        return float(np.max(np.abs(cl.poles())))

    assert radius(0.999 * k) < 1.0 < radius(1.001 * k)


def test_servo_and_latency_limits(af, files):
    s = setup(af, files)
    sv = C.servo_limit(s)
    lat = C.latency_limit(s)
    assert 0 < sv["scale"] < 1
    bw = sv["bandwidth_rad_s"]["pitch"]
    assert bw == pytest.approx(sv["scale"] * af.axis("pitch").servo_bandwidth)
    inv = 1.0 / sv["scale"]
    for f, want in ((0.999, True), (1.001, False)):
        r = C.loop_radius(replace(s, cfg=replace(s.cfg, servo_scale=1.0 / (inv * f))))
        assert (r < 1.0) == want
    tau = lat["latency_s"]
    assert tau > 0 and lat["gyro_samples"] == pytest.approx(tau * af.plant.sensor.sample_rate_hz)
    for f, want in ((0.999, True), (1.001, False)):
        assert (C.loop_radius(replace(s, cfg=replace(s.cfg, latency_s=tau * f))) < 1.0) == want


def test_di_marginal_poles_are_set_aside(af, files):
    """Dynamic inversion's loop has one pole per axis exactly at z = 1 (the inversion's pole at
    s = 0) that no coupling moves: they are counted, and the limits are computed without them."""
    s = setup(af, files, "di")
    assert s.marginal == 2
    for k in (0.0, 0.5, 2.0):
        r = rotor_params(af, coupling_scale=k)
        A = C.close_pair(C.build_plant(replace(s, rotor=r)), s.laws).A
        assert C.marginal_poles(A) == 2


@pytest.mark.slow
def test_mu_of_the_coupled_loop(af, files):
    """µ bounds bracket: the worst perturbation found destabilizes the exact loop at its scale and
    not at 0.999 of it; the upper bound is above the exact lower bound."""
    s = setup(af, files)
    m = C.mu_coupled(s, vertex_search=False)
    assert len(m["blocks"]) == 8 and m["upper"] >= m["lower"] > 0
    d = np.array(m["worst_delta"])
    cr = (m["coupling_ranges"]["A_b"], m["coupling_ranges"]["B_a"])
    assert C.exact_radius(s, d, cr) >= 1.0
    assert C.exact_radius(s, 0.999 * d, cr) < 1.0
    # the sampled-port LFT's nominal loop is the loop itself (closed-loop poles identical)
    plant, _ = C.mu_setup(s, cr)
    ev = np.linalg.eigvals(C.close_pair(plant, s.laws).A)
    ev0 = np.linalg.eigvals(C.close_pair(C.build_plant(s), s.laws).A)
    assert np.sort_complex(ev) == pytest.approx(np.sort_complex(ev0), abs=1e-9)


def _cli(*args, timeout=600):
    p = subprocess.run(
        [sys.executable, "-m", "fcsitl", "analyze", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )
    return p.returncode, p.stdout, p.stderr


@pytest.mark.slow
def test_cli_pair_json(files, tmp_path):
    pair = ",".join(map(str, files["hinf"]))
    code, out, err = _cli("--pair", pair, "--json", "--no-robust", "-q", "--plots", tmp_path)
    assert code == 0, err
    res = json.loads(out)
    assert res["stable"] is True and res["limits"]["coupling_scale"]["limit"] > 0
    assert set(res["disk_margins"]["loop_at_a_time"]) == {"pitch", "roll"}
    assert all((tmp_path / p.split("/")[-1]).exists() for p in res["plots"]) and len(res["plots"]) == 2


@pytest.mark.parametrize(
    "args,match",
    [
        pytest.param(["--pair", "only_one.json"], "--pair", marks=pytest.mark.slow),
        pytest.param(
            ["--pair", "{hinf_pitch},{hinf_pitch}"], "two controllers for the pitch axis", marks=pytest.mark.slow
        ),
        ([], "FILE or --pair"),
        (["--pair", "{hinf_pitch},{hinf_roll}", "--coupling-scale", "nan"], "--coupling-scale must be a finite"),
        (["--pair", "{hinf_pitch},{hinf_roll}", "--latency-samples", "-1"], "--latency-samples must be >= 0"),
        (["--pair", "{hinf_pitch},{hinf_roll}", "--latency-samples", "1000"], "up to 100 ms"),
        (["--pair", "{hinf_pitch},{hinf_roll}", "--delay-ms", "5000"], "--delay-ms must be in [0, 100] ms"),
    ],
)
def test_cli_pair_refusals(files, args, match):
    args = [a.format(hinf_pitch=files["hinf"][0], hinf_roll=files["hinf"][1]) for a in args]
    code, out, err = _cli(*args, "-q")
    assert code == 2 and out == ""  # a user mistake: exit 2
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in err


@pytest.mark.parametrize(
    "section,key,value,match",
    [
        ("sensor", "sample_rate_hz", 1000.0, "plant.sensor.sample_rate_hz"),
        ("servo", "model", "third_order", "plant.servo.model"),
    ],
)
def test_cli_pair_refuses_a_meaningless_plant_section(files, tmp_path, section, key, value, match):
    """A physically meaningless [plant] value of --airframe: exit 2, one line naming the key."""
    import tomli_w

    raw = json.loads(json.dumps(load_airframe().raw))
    raw["plant"][section][key] = value
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(raw))
    code, out, err = _cli("--pair", ",".join(map(str, files["hinf"])), "--airframe", bad, "-q")
    assert code == 2 and out == ""
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in err


def test_decoupled_mu_equals_per_axis_robust_stability(af, files):
    """Coupling zero and out of the uncertainty, ideal servo: the six-parameter µ of the 2x2 loop
    is the worst axis's robust-stability µ. The continuous per-axis analysis (fcsitl analyze,
    robstab: exact real µ) gives the reference; the 2x2 loop here is sampled at 400 Hz, which
    moves the peak by under 1 % (measured 0.3 % / 0.7 %; tolerance 2 %)."""
    from fcsitl.analysis.robstab import robstab
    from fcsitl.cli.analyze import controller_of
    from firmware_model import coeffs as schema

    ref = max(
        robstab(af.axis(a), controller_of(schema.load(f)))["upper"]
        for a, f in zip(("pitch", "roll"), files["hinf"], strict=True)
    )
    s = setup(af, files, servo="ideal")
    m = C.mu_coupled(s, coupling_ranges=(0.0, 0.0))
    assert len(m["blocks"]) == 6 and m["coupling_ranges"] is None
    assert m["upper"] == pytest.approx(ref, rel=0.02)
    assert m["lower"] == pytest.approx(ref, rel=0.02)


@pytest.mark.slow
def test_method_comparison_section(af, files):
    """The thesis comparison's section: one row per method with its tolerated coupling, servo
    bandwidth and latency (the numbers of analyze_pair), searches without a limit said so."""
    comp = C.method_comparison(af, {"hinf": files["hinf"], "di": files["di"]})
    md = C.comparison_markdown(comp)
    lim = comp["hinf"]["limits"]
    row = next(ln for ln in md.splitlines() if ln.startswith("| hinf pair |"))
    assert f"{lim['coupling_scale']['limit']:.4g}" in row
    assert f"{lim['gyro_latency']['latency_s'] * 1e3:.4g}" in row
    assert f"{lim['servo']['bandwidth_rad_s']['pitch']:.3g}" in row
    di = next(ln for ln in md.splitlines() if ln.startswith("| di pair |"))
    assert "2 pole(s) at z = 1 set aside" in di and "none found" in di
    assert set(comp["hinf"]["curves"]["steps"]) >= {"as flown", "typical coupling"}
