"""``fcsitl design --method mu --draft`` (:data:`fcsitl.design.musyn.DRAFT`): a short D-K
iteration and polish that still returns a 6-state controller with robust performance.

The draft promises order 6 and RP µ below 0.99 (docs/mu.md); the thesis's µ controllers reach
0.975 (pitch) and 0.966 (roll) after its D-K iteration (Tables 7/8). The value itself is not the
same on every machine: the D-K iteration's path depends on the last bits of the linear algebra
(pitch 0.98625 / roll 0.97150 measured on one machine on 2026-12-15, 0.97796 / 0.97115 on an AMD
EPYC on 2026-12-24; docs/benchmarks.md "µ synthesis, draft"), so the test checks the promise
and does not pin one machine's number.
"""

import pytest

from fcsitl.design.musyn import DRAFT, dk_iteration
from fcsitl.models.generalized import generalized_plant

#: what the draft promises for the refined mixed-µ RP peak of its polished controller (both axes;
#: measured 0.971-0.986 on two machines)
DRAFT_RP_BOUND = 0.99


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_draft_gives_a_six_state_controller_with_robust_performance(af, axis):
    K, info = dk_iteration(generalized_plant(af.axis(axis)), polish=True, **DRAFT)
    pol = info["polish"]
    assert len(info["iterations"]) <= DRAFT["max_iter"]
    assert all(it["candidates_tried"] <= 1 for it in info["iterations"])  # the automatic orders only
    assert pol["accepted"] and K.nstates == 6 and pol["order"] == 6
    assert pol["rounds"] <= DRAFT["polish_rounds"]
    assert pol["mixed_peak_after"] < DRAFT_RP_BOUND
