"""What ``fcsitl design --method mu`` runs (:func:`fcsitl.design.musyn.design_options`, the
quick profile :data:`~fcsitl.design.musyn.QUICK`): a short D-K iteration and polish that still
returns a 6-state controller with robust performance.

The command promises order 6 and RP µ below 0.99 (docs/mu.md); the thesis's µ controllers reach
0.975 (pitch) and 0.966 (roll) after its D-K iteration (Tables 7/8). The value itself is not the
same on every machine: the D-K iteration's path depends on the last bits of the linear algebra
(pitch 0.98625 / roll 0.97150 measured on one machine on 2026-12-15, 0.98910 / 0.97115 on an AMD
EPYC on 2026-12-24; docs/benchmarks.md "µ synthesis: the command's profile"), so the test checks
the promise and does not pin one machine's number. The thorough profile (``--thorough``, the
library's :class:`~fcsitl.design.musyn.DKOptions` defaults) is tested in tests/test_musyn_pitch.py.
"""

import pytest

from fcsitl.design.musyn import QUICK, design_options, dk_iteration
from fcsitl.models.generalized import generalized_plant

#: what the command promises for the refined mixed-µ RP peak of its polished controller (both
#: axes; measured 0.971-0.986 on two machines)
RP_BOUND = 0.99


def test_design_options_profiles():
    """The command's default is the quick profile; --thorough and --no-polish drop it; what the
    user names wins."""
    assert design_options() == {"polish": True, **QUICK}
    assert design_options(thorough=True) == {"polish": True}
    assert design_options({"polish": False}) == {"polish": False}  # D-K alone needs its 8 iterations
    assert design_options({"max_iter": 5})["max_iter"] == 5
    assert design_options({"mode": "mixed"}, thorough=True) == {"polish": True, "mode": "mixed"}


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_default_gives_a_six_state_controller_with_robust_performance(af, axis, request):
    if axis == "pitch":  # the same call, computed once per run (conftest)
        K, info = request.getfixturevalue("mu_pitch_dk")
    else:
        K, info = dk_iteration(generalized_plant(af.axis(axis)), **design_options())
    pol = info["polish"]
    assert len(info["iterations"]) <= QUICK["max_iter"]
    assert all(it["candidates_tried"] <= 1 for it in info["iterations"])  # the automatic orders only
    assert pol["accepted"] and K.nstates == 6 and pol["order"] == 6
    assert pol["rounds"] <= QUICK["polish_rounds"]
    assert pol["mixed_peak_after"] < RP_BOUND
