"""The paper's stated results on the packaged reconstruction (shared/paper/README.md)."""

from __future__ import annotations

import numpy as np
import pytest

from pin_env.core.ranking import rank_pinnings
from pin_env.scenarios import load_scenario


def test_system1_at_T6_orders_nodes_as_the_paper():
    sc = load_scenario("paper-system-1")
    b = rank_pinnings(sc.system, 6.0, [5.0]).speeds[:, 0]
    assert b[0] > 0  # pinning paper-node 1 does not synchronize
    assert b[1] < b[3] < b[2] < 0  # paper: b_2 < b_4 < b_3 < 0
    assert rank_pinnings(sc.system, 6.0, [5.0]).best.nodes == (1,)


@pytest.mark.parametrize("period", [0.3, 1.0, 6.0, 9.5])
def test_system2_minus_system1_is_the_shift_of_max_re_eig_A(period):
    s1, s2 = load_scenario("paper-system-1").system, load_scenario("paper-system-2").system
    b1 = rank_pinnings(s1, period, [5.0]).speeds[:, 0]
    b2 = rank_pinnings(s2, period, [5.0]).speeds[:, 0]
    shift = np.linalg.eigvals(s2.A).real.max() - np.linalg.eigvals(s1.A).real.max()
    assert shift == pytest.approx(0.184, abs=1e-12)
    np.testing.assert_allclose(b2 - b1, 0.184, atol=1e-10, rtol=0)
    assert np.argsort(b1).tolist() == np.argsort(b2).tolist()
