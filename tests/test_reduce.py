"""Balanced-truncation order reduction: unstable/marginal parts kept, error bound, refusals, CLI."""

import json

import control as ct
import numpy as np
import pytest
import slycot

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import frequency_response
from fcsitl.design.reduce import reduce_controller, reduction_report, split_stable
from fcsitl.errors import FcsitlError
from fcsitl.models.generalized import generalized_plant

AF = load_airframe()
W = np.logspace(-3, 4, 300)


def hinf_controller(axis_name, gamma=1.0):
    P = generalized_plant(AF.axis(axis_name))
    Pp = P[[3, 4, 5], [3, 4]]
    Ak, Bk, Ck, Dk, _ = slycot.sb10fd(Pp.nstates, 2, 3, 1, 1, gamma, Pp.A, Pp.B, Pp.C, Pp.D)
    return ct.ss(Ak, Bk, Ck, Dk)


def stable_part(seed=0, n=6):
    rng = np.random.default_rng(seed)
    poles = -np.geomspace(0.5, 200, n)
    A = np.diag(poles) + np.triu(rng.normal(size=(n, n)), 1) * 0.1
    return ct.ss(A, rng.normal(size=(n, 1)), rng.normal(size=(1, n)), [[0.3]])


def fr(K, w=W):
    return frequency_response(ct.ss(K), w)[:, 0, 0]


def test_split_stable_sums_back_and_separates_integrator_and_unstable():
    Ks = stable_part()
    Ku = ct.ss(ct.tf([2.0], [1.0, 0.0])) + ct.ss(ct.tf([1.0], [1.0, -3.0]))  # integrator + unstable pole
    K = ct.parallel(Ks, ct.ss(Ku))
    S, U = split_stable(K)
    assert S.nstates == 6 and U.nstates == 2
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(U.A).real), [0.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(fr(S) + fr(U), fr(K), rtol=1e-8)


def test_reduction_keeps_marginal_poles_and_meets_hankel_bound():
    Ks = stable_part(1)
    K = ct.parallel(Ks, ct.ss(ct.tf([5.0], [1.0, 0.0])))
    Kr = reduce_controller(K, 4)
    assert Kr.nstates == 4
    ev = np.linalg.eigvals(Kr.A)
    assert np.min(np.abs(ev)) < 1e-9  # the integrator survived
    assert np.all(np.delete(ev, np.argmin(np.abs(ev))).real < 0)
    # balanced truncation bound on the stable part: ‖Ks − Ksr‖∞ ≤ 2 Σ discarded HSV
    hsv = ct.hsvd(Ks)
    bound = 2 * np.sum(np.sort(hsv)[::-1][3:])
    err = np.max(np.abs(fr(K) - fr(Kr)))
    assert err <= bound * (1 + 1e-6)


def test_stable_controller_matches_balred():
    K = stable_part(2)
    Kr = reduce_controller(K, 3)
    Kb = ct.balred(K, 3, method="truncate")
    np.testing.assert_allclose(fr(Kr), fr(Kb), rtol=1e-6, atol=1e-10)


def test_order_at_or_above_n_is_identity():
    K = stable_part(3)
    assert reduce_controller(K, 6) is not None
    np.testing.assert_allclose(fr(reduce_controller(K, 9)), fr(K))


def test_refusals():
    K = ct.parallel(stable_part(4), ct.ss(ct.tf([1.0], [1.0, 0.0])))
    with pytest.raises(FcsitlError, match="marginal"):
        reduce_controller(K, 0)
    with pytest.raises(FcsitlError, match=">= 0"):
        reduce_controller(K, -1)
    # the thesis H∞ pitch controller (order 4): truncated to 1, 2 or 3 states the loop is unstable
    # (closed-loop poles near 2.2 + 12.5j / 0.85 + 11.4j), a static gain (order 0) still stabilizes
    Kh = hinf_controller("pitch")
    refused = []
    for n in range(0, Kh.nstates + 1):
        try:
            reduce_controller(Kh, n, axis="pitch")
        except FcsitlError as e:
            assert "unstable" in str(e) and "--order" in str(e)
            refused.append(n)
    assert refused == [1, 2, 3]


@pytest.mark.slow
def test_reduction_report_recomputes_mu_and_steps():
    Kh = hinf_controller("roll")
    Kr = reduce_controller(Kh, 3, axis="roll")
    rep = reduction_report("roll", Kh, Kr)
    assert rep["original"]["order"] == 4 and rep["reduced"]["order"] == 3
    for k in ("np_peak", "rs_mu", "rp_mu", "step"):
        assert k in rep["reduced"]
    # the report's figures are those of the reduced loop itself
    from fcsitl.analysis.robust import robust_analysis

    r = robust_analysis("roll", Kr)
    assert rep["reduced"]["rp_mu"] == pytest.approx(r["rp"]["upper"], rel=1e-9)
    assert rep["reduced"]["rs_mu"] == pytest.approx(r["rs"]["upper"], rel=1e-9)
    assert rep["original"]["rp_mu"] == pytest.approx(1.25728, abs=2e-4)  # H∞ roll, see test_mu_analysis
    assert rep["original"]["step"]["overshoot_pct"] >= 0
    assert len(rep["hankel_singular_values"]) == 4


@pytest.mark.slow
def test_cli_reduce(tmp_path, capsys):
    from fcsitl.cli.main import main
    from fcsitl.design.pipeline import design
    from firmware_model.coeffs import dump, load

    out = design("hinf", "roll", gamma=1.0)
    src = tmp_path / "hinf_roll.json"
    dump(out.document if hasattr(out, "document") else out.doc, src)
    dst = tmp_path / "hinf3_roll.json"
    # H∞ roll truncated to 3 states: nominally stable, but RS µ 0.474 -> 3.87: refused, with the numbers
    rc = main(["reduce", str(src), "--order", "3", "-o", str(dst)])
    cap = capsys.readouterr()
    assert rc == 1 and not dst.exists() and cap.out == ""
    assert cap.err.count("\n") == 1 and "not robustly stable: RS µ 3.8" in cap.err and "(order 4: 0.474" in cap.err
    assert "RP µ" in cap.err and "--allow-unstable" in cap.err and "no file written" in cap.err
    rc = main(["reduce", str(src), "--order", "3", "-o", str(dst), "--json", "--allow-unstable"])
    assert rc == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert rep["reduced"]["order"] == 3 and rep["output"] == str(dst)
    assert any("loses robust stability: RS µ" in w for w in rep["warnings"]) and "robust stability" in cap.err
    assert "UserWarning" not in cap.err and all("\n" not in w for w in rep["warnings"])
    c = load(dst)
    assert len(c.doc["continuous"]["A"]) == 3
    assert c.doc["design"]["reduction"]["from_order"] == 4
    # refused: order below the unstable part is impossible here, but an unstable reduced loop is
    rc = main(["reduce", str(src), "--order", "-2"])
    assert rc == 2


def _report(order_o, order_r, rp_o, rp_r):
    return {
        "original": {"order": order_o, "rp_mu": rp_o},
        "reduced": {"order": order_r, "rp_mu": rp_r},
        "rp_below_1": rp_r < 1.0,
    }


def test_findings_say_nothing_to_reduce_and_lost_robust_performance():
    from fcsitl.cli.reduce import findings

    notes, warns = findings("mu_pitch.json", 8, _report(8, 8, 0.975, 0.975))
    assert notes == ["mu_pitch.json has order 8: --order 8 leaves the controller unchanged (nothing to reduce)"]
    assert warns == []
    notes, warns = findings("mu_pitch.json", 4, _report(8, 4, 0.975, 1.31))
    assert notes == [] and len(warns) == 1
    assert "loses robust performance" in warns[0] and "1.3100" in warns[0] and "0.9750" in warns[0]
    # robust stability lost as well (mu 6 -> 4: RS µ 2.44): the warning names RS before RP
    rep = _report(6, 4, 0.989, 2.9)
    rep["original"]["rs_mu"], rep["reduced"]["rs_mu"] = 0.69, 2.44
    notes, warns = findings("mu_pitch.json", 4, rep)
    assert len(warns) == 2 and "loses robust stability: RS µ 2.4400 >= 1 (order 6: 0.6900)" in warns[0]
    assert "loses robust performance" in warns[1]
    # a controller that never had RP µ < 1 cannot lose it
    assert findings("hinf_roll.json", 3, _report(4, 3, 1.257, 1.30)) == ([], [])


@pytest.mark.slow
def test_cli_reduce_says_when_nothing_is_reduced_and_require_rp_refuses(tmp_path, capsys):
    from fcsitl.cli.main import main
    from fcsitl.design.pipeline import design
    from firmware_model.coeffs import dump

    src = tmp_path / "hinf_roll.json"
    dump(design("hinf", "roll", gamma=1.0).doc, src)
    rc = main(["reduce", str(src), "--order", "4", "--json"])
    cap = capsys.readouterr()
    assert rc == 0
    rep = json.loads(cap.out)
    assert rep["unchanged"] is True and rep["reduced"]["order"] == 4
    assert "nothing to reduce" in rep["notes"][0] and "nothing to reduce" in cap.err
    # H∞ roll has RP µ 1.257 (test_mu_analysis): --require-rp refuses it, writing nothing
    dst = tmp_path / "out.json"
    rc = main(["reduce", str(src), "--order", "3", "-o", str(dst), "--require-rp"])
    err = capsys.readouterr().err
    assert rc == 1 and not dst.exists()
    assert err.count("\n") == 1 and "--require-rp" in err and "RP µ" in err and "no file written" in err
