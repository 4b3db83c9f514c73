"""Bounds that bound, and no silent defaults (issue 25): every µ and margin carries its bounds in
order and a check; a crossed pair says so and the exact sampled loop decides; an airframe without
coupling data gets no coupling limit, and says why."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from test_stability import DATA, FRAGILE_PITCH, fragile_airframe

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import check_bounds
from fcsitl.defaults import airframe_defaults, coupling_missing
from fcsitl.design.cache import default_coefficient_files


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    f = default_coefficient_files(tmp_path_factory.mktemp("coeffs"), method="hinf")
    return [f["pitch"], f["roll"]]


@pytest.fixture(scope="module")
def fragile_file(tmp_path_factory):
    import tomllib

    import tomli_w

    raw = tomllib.loads((DATA / "joker3.toml").read_text())
    raw.pop("plant", None)
    raw["axes"]["pitch"]["uncertainty"] = dict(FRAGILE_PITCH)
    p = tmp_path_factory.mktemp("af") / "fragile.toml"
    p.write_text(tomli_w.dumps(raw))
    return p


def _cli(*args):
    p = subprocess.run(
        [sys.executable, "-m", "fcsitl", "analyze", *map(str, args)], capture_output=True, text=True, timeout=600
    )
    return p.returncode, p.stdout, p.stderr


def test_check_bounds_orders_and_names_a_crossing():
    ok = check_bounds(1.5, 1.4)
    assert ok["ordered"] and ok["note"] is None and ok["margin"] == pytest.approx(1 / 1.5)
    assert ok["margin_bounds"] == pytest.approx([1 / 1.5, 1 / 1.4])
    x = check_bounds(1.55669, 1.56881, what="coupled µ")  # the numbers
    assert not x["ordered"] and x["decided_by"] == "lower"
    assert x["upper"] == x["lower"] == 1.56881 and x["computed_upper"] == 1.55669
    assert x["margin"] == pytest.approx(0.63743, abs=1e-5)  # the safe side: 1/lower
    assert x["margin_bounds"][0] <= x["margin_bounds"][1]
    assert "\n" not in x["note"] and "crossed" in x["note"]
    assert check_bounds(1.0, 1.0 + 1e-12)["ordered"]  # rounding is not a crossing


@pytest.mark.slow
def test_crossed_coupled_bounds_on_an_airframe_with_rs_margin_below_1(pair):
    """RS margin 0.72 of the H-inf pitch loop (our airframe): AB13MD on the sampled-port loop gives
    an upper µ below the exact loop's lower bound (measured: 1.5155 < 1.5345, margin bounds
    [0.6599, 0.6517] before this check). The result states the crossing in one line, reports the
    bounds in order and the margin on the safe side, where the exact loop is unstable."""
    from fcsitl.analysis.coupled import analyze_pair
    from fcsitl.analysis.coupled.limits import Setup
    from fcsitl.analysis.coupled.loop import load_pair, marginal_poles
    from fcsitl.analysis.coupled.mu_loop import exact_radius
    from fcsitl.analysis.coupled.path import path_config
    from fcsitl.models.rotor import rotor_params

    af = fragile_airframe()
    res = analyze_pair(af, pair)
    m = res["mu"]
    chk = m["bounds_check"]
    assert not chk["ordered"] and chk["computed_lower"] > chk["computed_upper"]
    assert "\n" not in chk["note"] and "spectral radius >= 1" in chk["note"]
    assert m["upper"] >= m["lower"]
    lo, hi = m["margin_bounds"]
    assert lo <= hi and m["margin"] == pytest.approx(1.0 / m["lower"]) == pytest.approx(lo)
    # the exact sampled loop decides: unstable at the reported margin along the worst direction
    laws = load_pair(pair)
    s = Setup(af, rotor_params(af), path_config(af), laws, "rate")
    from fcsitl.analysis.coupled.limits import build_plant
    from fcsitl.analysis.coupled.loop import close_pair

    s = replace(s, marginal=marginal_poles(close_pair(build_plant(s), laws, "rate").A))
    d = np.asarray(m["worst_delta"], float)
    assert exact_radius(s, d * (1 + 1e-5), None) >= 1.0
    assert exact_radius(s, d * 0.99, None) < 1.0
    # no coupling data: the limit is not computed, and the result says why
    assert res["limits"]["coupling_scale"]["limit"] is None
    assert "plant.rotor.typical_coupling" in res["limits"]["coupling_scale"]["not_computed"]
    assert "plant.rotor.typical_coupling" in m["coupling_not_uncertain"]


def test_single_axis_margins_carry_their_check():
    import control as ct

    from fcsitl.analysis.robstab import robstab_M
    from fcsitl.design.cache import default_coefficient_files as _  # noqa: F401 - the same designs

    # a rank-one M11 (the thesis's structure): exact, the bounds equal
    M = ct.ss([[-1.0]], [[1.0, 0.5, 0.2]], [[1.0], [2.0], [0.5]], np.zeros((3, 3)))
    r = robstab_M(M)
    assert r["bounds_check"]["ordered"] and r["bounds_check"]["note"] is None
    assert r["margin_bounds"][0] <= r["margin_bounds"][1]


def test_defaults_standing_in_are_listed_once_per_section():
    shipped = {d["key"] for d in airframe_defaults(load_airframe())}
    assert "plant.rotor.typical_coupling" not in shipped and "plant.sensor" not in shipped  # joker3 gives them
    assert coupling_missing(load_airframe()) is None
    d = {x["key"]: x for x in airframe_defaults(fragile_airframe())}
    assert {"plant.rotor.typical_coupling", "plant.rotor", "plant.sensor"} <= set(d)
    assert any(k.startswith("plant.servo.") for k in d) and any(k.endswith(".outer_loop") for k in d)
    assert all("\n" not in x["means"] for x in d.values())
    assert len(d) == len(airframe_defaults(fragile_airframe()))  # once each
    raw = fragile_airframe().raw
    raw["airframe"].pop("transport_delay_s", None)
    from fcsitl.airframe import parse_airframe

    assert "airframe.transport_delay_s" in {x["key"] for x in airframe_defaults(parse_airframe(raw, "no-delay"))}


def test_coupling_scale_without_typical_coupling_is_refused_naming_the_key(pair, fragile_file):
    code, out, err = _cli("--pair", f"{pair[0]},{pair[1]}", "--airframe", fragile_file, "--coupling-scale", "1.0", "-q")
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert code == 2 and out == "" and len(lines) == 1 and "Traceback" not in err
    assert "plant.rotor.typical_coupling" in lines[0]


@pytest.mark.slow
def test_pair_without_coupling_data_says_so_in_text_and_json(pair, fragile_file):
    code, out, err = _cli("--pair", f"{pair[0]},{pair[1]}", "--airframe", fragile_file, "--no-robust", "--json", "-q")
    assert code == 0, err
    res = json.loads(out)
    assert res["limits"]["coupling_scale"]["limit"] is None
    assert "not computed" in res["limits"]["coupling_scale"]["not_computed"]
    assert {d["key"] for d in res["defaults"]} >= {"plant.rotor.typical_coupling", "plant.sensor"}
    code, out, err = _cli("--pair", f"{pair[0]},{pair[1]}", "--airframe", fragile_file, "--no-robust", "-q")
    assert code == 0, err
    hits = [ln for ln in out.splitlines() if "coupling limit" in ln]
    assert len(hits) == 1 and "not computed" in hits[0] and "plant.rotor.typical_coupling" in hits[0]
    assert sum("default        plant.sensor" in ln for ln in out.splitlines()) == 1
