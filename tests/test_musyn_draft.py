"""``fcsitl design --method mu --draft`` (:data:`fcsitl.design.musyn.DRAFT`): a short D-K
iteration and polish that still returns a 6-state controller with robust performance.

The values are our own measurements (2026-12-15; docs/benchmarks.md "µ synthesis, draft"), not
the thesis's: the thesis's µ controllers reach RP µ 0.975 (pitch) and 0.966 (roll) after its
D-K iteration (Tables 7/8); the default design reproduces them (0.97524 / 0.96803,
tests/test_musyn*.py), the draft trades about 0.01 of µ for a quarter of the time.
"""

import pytest

from fcsitl.design.musyn import DRAFT, dk_iteration
from fcsitl.models.generalized import generalized_plant

#: refined mixed-µ RP peak of the draft's polished controller, measured; tolerance ±0.005 (the
#: same as the D-K-alone tests), and below 1 in every case (what the draft promises)
MEASURED_RP = {"pitch": 0.98625, "roll": 0.97150}


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_draft_gives_a_six_state_controller_with_robust_performance(af, axis):
    K, info = dk_iteration(generalized_plant(af.axis(axis)), polish=True, **DRAFT)
    pol = info["polish"]
    assert len(info["iterations"]) <= DRAFT["max_iter"]
    assert all(it["candidates_tried"] <= 1 for it in info["iterations"])  # the automatic orders only
    assert pol["accepted"] and K.nstates == 6 and pol["order"] == 6
    assert pol["rounds"] <= DRAFT["polish_rounds"]
    assert pol["mixed_peak_after"] < 1.0
    assert pol["mixed_peak_after"] == pytest.approx(MEASURED_RP[axis], abs=0.005)
