"""fcsitl.design.musyn.options and the option checks of the D-K loop (fcsitl.design.musyn.dk)."""

import numpy as np
import pytest

from fcsitl.design.musyn.dk import resolve_options
from fcsitl.design.musyn.options import QUICK, DKGrid, DKOptions, design_options
from fcsitl.errors import FcsitlError


def test_design_options_quick_by_default_thorough_and_no_polish_without_it():
    assert design_options() == {"polish": True, **QUICK}
    assert design_options(thorough=True) == {"polish": True}
    assert design_options({"polish": False}) == {"polish": False}  # D-K alone keeps its iterations
    assert design_options({"max_iter": 5}) == {"polish": True, **QUICK, "max_iter": 5}  # the user's win


def test_grid_extension_is_three_decades_beyond_each_end():
    w = np.logspace(-3, 3, 120)
    g = DKGrid.around(w)
    assert len(g.omega_x) == g.n_lo + g.n_hi == 16
    assert g.omega_x[0] == pytest.approx(1e-6) and g.omega_x[-1] == pytest.approx(1e6)
    assert np.all(g.omega_x[: g.n_lo] < w[0]) and np.all(g.omega_x[g.n_lo :] > w[-1])


def test_resolve_options_replaces_named_fields_and_refuses_unknown_ones():
    o = resolve_options(None, {"max_iter": 2, "polish": True})
    assert o == DKOptions(max_iter=2, polish=True)
    assert resolve_options(o, {}) is o
    with pytest.raises(FcsitlError, match="unknown option"):
        resolve_options(None, {"max_iterations": 2})
    with pytest.raises(FcsitlError, match="mode"):
        resolve_options(None, {"mode": "real"})
    with pytest.raises(FcsitlError, match="max_iter"):
        resolve_options(None, {"max_iter": 0})
