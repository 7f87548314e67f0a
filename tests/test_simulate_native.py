"""The compiled adaptive loop (C driver) takes exactly the steps of the Python loop and records the same arrays."""

from __future__ import annotations

import numpy as np
import pytest

import navsym

ARRAYS = ("times", "positions", "phi", "phi_i", "S", "gamma_d", "beta", "speeds", "edge_errors", "pair_distances",
          "pairs", "obstacle_distances", "boundary_distances")


def _same(a, b):
    assert a.stop_reason == b.stop_reason
    assert a.contact == b.contact
    for f in ARRAYS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape, f
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14, err_msg=f)
    np.testing.assert_allclose(a.dense, b.dense, rtol=1e-12, atol=1e-14)
    for k in ("n_steps", "n_rejected", "n_u_evals"):
        assert a.info[k] == b.info[k], k


@pytest.mark.slow
@pytest.mark.parametrize("name", ["triangle", "triangle_k1.2", "diamond", "triangle_complete"])
def test_native_loop_equals_python_loop(get_model, name):
    m = get_model(name)
    _same(navsym.simulate(m), navsym.simulate(m, native_loop=False))
    _same(navsym.simulate(m, stop_when_converged=False, t_final=5.0),
          navsym.simulate(m, stop_when_converged=False, t_final=5.0, native_loop=False))


def test_native_loop_contact_and_undecided_paths(get_model):
    # Head-on contact (k < 2): the event is located by the Python code from the C loop's state.
    sc = navsym.Scenario(positions=[[-0.3, 0.0], [0.3, 0.0]], edges=[(0, 1, (0.1, 0.0))], R=1.0, d=0.2, k=1.2,
                         name="headon")
    m = get_model(sc)
    a, b = navsym.simulate(m), navsym.simulate(m, native_loop=False)
    assert a.stop_reason == "contact"
    _same(a, b)
    # A large contact tolerance makes the cheap bound undecided on many steps (chord check in C).
    m2 = get_model("diamond")
    a = navsym.simulate(m2, contact_tol=0.09)
    b = navsym.simulate(m2, contact_tol=0.09, native_loop=False)
    _same(a, b)


def test_native_loop_many_steps_grow_the_buffers(get_model):
    m = get_model("triangle")
    a = navsym.simulate(m, stop_when_converged=False, t_final=20.0, max_step=0.01)
    assert len(a.times) > 1000
    _same(a, navsym.simulate(m, stop_when_converged=False, t_final=20.0, max_step=0.01, native_loop=False))
