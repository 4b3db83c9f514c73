"""fcsitl.design.musyn.mugrid: µ on the D-K grid and the refined mixed-µ peak."""

import control as ct
import numpy as np
import slycot

from fcsitl.airframe import load_airframe
from fcsitl.analysis.mu import RP_BLOCKS, complexified, frequency_response, mu_upper, parse_blocks
from fcsitl.design.musyn.mugrid import mixed_grid_peak, mixed_peak, mu_grid
from fcsitl.models.generalized import generalized_plant

W = np.logspace(-1, 2, 12)


def _loop():
    P = generalized_plant(load_airframe().axis("pitch"))
    Pp = P[[3, 4, 5], [3, 4]]
    Ak, Bk, Ck, Dk, _ = slycot.sb10fd(Pp.nstates, 2, 3, 1, 1, 1.0, Pp.A, Pp.B, Pp.C, Pp.D)
    return P, ct.ss(Ak, Bk, Ck, Dk)


def test_mu_grid_is_ab13md_at_every_frequency_with_its_scalings():
    P, K = _loop()
    Mf = frequency_response(P.lft(K, nu=1, ny=1), W)
    blocks = complexified(parse_blocks(RP_BLOCKS))
    up, dd = mu_grid(Mf, blocks)
    assert up.shape == (len(W),) and dd.shape == (len(W), len(blocks))
    for k in (0, 5, 11):
        r = mu_upper(Mf[k], blocks)
        assert up[k] == r.value
        np.testing.assert_array_equal(dd[k], r.d)
    # the mixed bound (real blocks real) is below the complex one; its grid peak is found early
    mixed = parse_blocks(RP_BLOCKS)
    full = max(mu_upper(z, mixed).value for z in Mf)
    assert mixed_grid_peak(Mf, up, mixed) == full <= up.max()


def test_mixed_peak_of_an_unstable_loop_is_infinite():
    P, K = _loop()
    peak, w = mixed_peak(P, ct.ss(K.A, K.B, -K.C, -K.D), 1, 1, RP_BLOCKS, np.logspace(-3, 3, 120))
    assert peak == np.inf and np.isnan(w)
