"""Soundness of the corrected bound: the checker's sampled and optimised worst cases never violate it."""

from __future__ import annotations

import pytest

from navsym import bounds
from navsym.check import check_condition
from navsym.region import Region


@pytest.mark.parametrize("name, eps, g", [("triangle", 0.15, 1.0), ("diamond", 0.15, 1.0)])
def test_checker_finds_no_violation_at_corrected_k(get_model, name, eps, g):
    m = get_model(name, "compiled")
    k = bounds.corrected_k_bound(m.scenario, eps, g, floor="gradient") * 1.0001
    res = check_condition(m, Region(epsilon=eps, grad_floor=g), k=k, samples=2048, n_starts=4, agents=True, seed=1)
    assert res.holds, res.worst.to_dict()
    assert res.worst_value > 0
    assert all(c.value > 0 for c in res.worst_cases if c.objective.startswith("P_"))
