"""The aggregate sound bound is never below a k that the certifier refutes (issue 10 item 1).

The certifier's refutations are proved (a configuration of the region whose S has an
outward-rounded upper bound < 0), so a refutation at k >= the bound would show the bound wrong.
The same scenarios are refuted at a small k, so the search is able to refute: the test can fail.
"""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from navsym.bounds import aggregate_k_bound


@pytest.mark.slow
def test_the_aggregate_bound_is_never_refuted(make_random_scenario):
    rng = np.random.default_rng(2026)
    refuted_small = 0
    for trial in range(6):
        sc = make_random_scenario(rng, n_agents=int(rng.integers(2, 4)), dim=2,
                                  n_obstacles=int(rng.integers(0, 2)), d=0.3)
        region = navsym.Region(epsilon=0.03)
        bound = aggregate_k_bound(sc, region).k
        assert np.isfinite(bound), sc.name
        at_bound = navsym.certify(sc, region, k=bound, time_limit=3.0, seed=trial)
        assert at_bound.verdict != "refuted", (trial, bound, at_bound.witness)
        small = navsym.certify(sc, region, k=0.6, time_limit=3.0, seed=trial)
        refuted_small += small.verdict == "refuted"
    assert refuted_small >= 3, "the certifier refutes small k on most of these scenarios (the test has power)"
