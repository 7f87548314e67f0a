"""The per-agent kernel: shared with the embedded controller, exact at range d, cached builds."""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from navsym import formations
from navsym.embedded import controller_function
from navsym.kernel import KernelBuild, agent_function, chunk_for, compiled_kernel
from navsym.sparse import SparseModel

PAR = np.array([1.0, 0.25, 2.0, 1.5])  # R, d, k, K (d dyadic: r^2 = d^2 exactly below)


def _inputs(rng, M=2, A=3, B=2):
    q = np.array([0.125, 0.25])
    nb = np.tile(q, M) + rng.uniform(-0.3, 0.3, 2 * M)
    off = rng.uniform(-0.2, 0.2, 2 * M)
    sa = np.tile(q, A) + rng.uniform(-0.2, 0.2, 2 * A)
    so = np.tile(q, B) + rng.uniform(-0.2, 0.2, 2 * B)
    return q, nb, off, sa, so


def test_embedded_controller_is_the_same_kernel(rng):
    """controller_function (the embedded C's source) and agent_function give the same u and g."""
    sc = navsym.load_scenario("diamond").replace(d=0.25, R=1.0, k=2.0, K=1.5)
    ctrl = controller_function(sc, max_neighbours=2, max_sensed_agents=3, max_sensed_obstacles=2,
                               constants="runtime")
    f = agent_function(2, 2, 3, 2)
    for _ in range(5):
        q, nb, off, sa, so = _inputs(rng)
        for cnt in ([2, 3, 2], [1, 2, 0], [0, 0, 1]):
            u1, g1 = (np.array(v).ravel() for v in ctrl(q, nb, off, sa, so, cnt, PAR))
            out = f(q, nb, off, sa, so, cnt + [0], PAR)
            np.testing.assert_allclose(np.array(out[0]).ravel(), u1, rtol=1e-14, atol=1e-300)
            np.testing.assert_allclose(np.array(out[1]).ravel(), g1, rtol=1e-14, atol=1e-300)


def test_gradients_against_finite_differences(rng):
    f = agent_function(2, 2, 3, 2)
    q, nb, off, sa, so = _inputs(rng)
    cnt = [2, 3, 2, 1]

    def loc(x):
        return np.array(f(x, nb, off, sa, so, cnt, PAR)[4]).ravel()

    out = f(q, nb, off, sa, so, cnt, PAR)
    g, x, gb = (np.array(out[i]).ravel() for i in (1, 2, 3))
    h = 1e-6
    for name, col, ref in (("x", 0, x), ("gb", 1, gb), ("g", 2, g)):
        fd = np.array([(loc(q + h * e)[col] - loc(q - h * e)[col]) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(ref, fd, rtol=1e-6, atol=1e-8, err_msg=name)
    np.testing.assert_allclose(np.array(out[0]).ravel(), -PAR[3] * g, rtol=1e-15)


def test_slot_at_exactly_d_contributes_exactly_one():
    f = agent_function(2, 1, 2, 1)
    q = np.array([0.125, 0.25])
    at_d = q + np.array([0.25, 0.0])     # ||q - at_d||^2 == 0.0625 == d^2 in floating point
    inside = q + np.array([0.25 * 0.9, 0.0])
    assert np.sum((q - at_d) ** 2) == 0.25 ** 2
    base = f(q, [0.0, 0.0], [0.0, 0.0], [0.0] * 4, [0.0, 0.0], [0, 0, 0, 0], PAR)
    with_d = f(q, [0.0, 0.0], [0.0, 0.0], np.r_[at_d, 0, 0], at_d, [0, 1, 1, 1], PAR)
    with_in = f(q, [0.0, 0.0], [0.0, 0.0], np.r_[inside, 0, 0], [0.0, 0.0], [0, 1, 0, 1], PAR)
    assert float(with_d[4][1]) == float(base[4][1])  # beta_i: the pair at d is a factor exactly 1
    assert float(with_d[4][3]) == float(base[4][3])  # own_i too
    # inside d it counts: the factor is the proximity function, checked by hand here
    r2, d2 = 0.225 ** 2, 0.25 ** 2
    lam = (1 + d2 ** 2) / d2 ** 2
    b = 1 - lam * (r2 - d2) ** 2 / ((r2 - d2) ** 2 + 1)
    assert float(with_in[4][1]) == pytest.approx(float(base[4][1]) * b, rel=1e-13)
    assert float(with_in[4][3]) == pytest.approx(float(base[4][3]) * b, rel=1e-13)  # an owned pair


@pytest.mark.slow
def test_kernel_reused_across_n_and_cached_on_disk(tmp_path):
    cache = tmp_path / "c"
    a = SparseModel(formations.ring(600, seed=1), cache=cache)
    b = SparseModel(formations.ring(1100, seed=2), cache=cache)
    assert chunk_for(600) == chunk_for(1100) == 512
    assert a.capacities == b.capacities
    assert a._kernel is b._kernel  # one compiled kernel serves both N
    # a fresh build of the same capacities (as a new process would do) reuses the cache entry
    again = KernelBuild(2, *a.capacities, True, "compiled", cache, 512)
    assert again.build_info.reused
    assert again.build_info.key == a.build_info.key


def test_bad_capacities():
    with pytest.raises(navsym.NavsymError, match="dimension"):
        agent_function(4, 1, 1, 1)
    with pytest.raises(navsym.NavsymError, match="capacity"):
        agent_function(2, -1, 1, 1)
    with pytest.raises(navsym.NavsymError, match="backend"):
        compiled_kernel(2, 1, 1, 1, backend="gpu")
