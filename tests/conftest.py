"""Shared fixtures: a seeded rng, scenario factories, models on both backends.

Compiled models share one cache directory for the whole test session (also
across pytest-xdist workers: the cache is safe for concurrent builders), so
every distinct model is compiled once per run.
"""

from __future__ import annotations

import os

import matplotlib
import numpy as np
import pytest
from hypothesis import settings as _hyp_settings

matplotlib.use("Agg")

import navsym  # noqa: E402
from navsym import Scenario  # noqa: E402

# Hypothesis (tests/test_fuzz.py): derandomized (a fixed seed, no example database) with a bounded
# example count by default; `--hypothesis-profile=long` (CI) runs 10^4 examples per property.
_hyp_settings.register_profile("default", derandomize=True, database=None, max_examples=40, deadline=None,
                               print_blob=True)
_hyp_settings.register_profile("medium", derandomize=True, database=None, max_examples=500, deadline=None,
                               print_blob=True)
_hyp_settings.register_profile("long", derandomize=True, database=None, max_examples=10_000, deadline=None,
                               print_blob=True)
_hyp_settings.load_profile("default")


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> str:
    """One compile cache for the session, shared by xdist workers."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    path = root / "navsym-cache"
    path.mkdir(exist_ok=True)
    return str(path)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


@pytest.fixture(params=["interpreted", "compiled"])
def backend(request) -> str:
    return request.param


_MODELS: dict = {}


@pytest.fixture(scope="session")
def get_model(cache_dir):
    """get_model(scenario_or_name, backend="compiled") -> NavModel, memoised per session."""

    def get(sc, backend: str = "compiled"):
        if isinstance(sc, str):
            sc = navsym.load_scenario(sc)
        key = (sc.content_hash(), backend)
        if key not in _MODELS:
            _MODELS[key] = navsym.build_model(sc, backend=backend, cache=cache_dir)
        return _MODELS[key]

    return get


def random_scenario(
    rng: np.random.Generator,
    n_agents: int | None = None,
    dim: int | None = None,
    n_obstacles: int | None = None,
    d: float = 0.3,
    k: float | None = None,
) -> Scenario:
    """A random valid scenario: a random connected graph with consistent offsets.

    Offsets come from a random target formation, so they are always satisfiable.
    Agents and obstacles are placed at least 0.05 apart inside R = 1.
    """
    N = int(rng.integers(2, 9)) if n_agents is None else n_agents
    n = int(rng.choice([2, 3])) if dim is None else dim
    s = int(rng.integers(0, 5)) if n_obstacles is None else n_obstacles
    R = 1.0
    pts: list[np.ndarray] = []
    while len(pts) < N + s:
        x = rng.uniform(-0.85, 0.85, n)
        if np.linalg.norm(x) < 0.85 and all(np.linalg.norm(x - y) > 0.05 for y in pts):
            pts.append(x)
    positions, obstacles = np.array(pts[:N]), np.array(pts[N:]).reshape(s, n)
    target = rng.uniform(-0.3, 0.3, (N, n))
    order = rng.permutation(N)
    edges = []
    for a in range(1, N):  # a random spanning tree, random directions
        i, j = int(order[a]), int(order[rng.integers(0, a)])
        if rng.random() < 0.5:
            i, j = j, i
        edges.append((i, j, target[i] - target[j]))
    for _ in range(int(rng.integers(0, N))):  # a few extra edges
        i, j = (int(x) for x in rng.choice(N, 2, replace=False))
        if all({i, j} != {a, b} for a, b, _ in edges):
            edges.append((i, j, target[i] - target[j]))
    return Scenario(
        positions=positions, edges=edges, obstacles=obstacles, R=R, d=d,
        k=float(rng.uniform(0.8, 4.0)) if k is None else k, K=1.0, name="random",
    )


def random_configuration(sc: Scenario, rng, clearance: float = 0.02, near: bool = True) -> np.ndarray:
    """Random positions in the workspace at least ``clearance`` from each other and the obstacles.

    With ``near``, agents are drawn close to the obstacles and to each other so the proximity
    terms are active (r < d) for many pairs.
    """
    N, n = sc.n_agents, sc.dim
    anchors = np.vstack([sc.obstacles, sc.positions]) if near else None
    for _ in range(10000):
        if near:
            base = anchors[rng.integers(0, len(anchors), N)]
            q = base + rng.normal(scale=sc.d * 0.7, size=(N, n))
        else:
            q = rng.uniform(-sc.R, sc.R, (N, n))
        if np.any(np.linalg.norm(q, axis=1) > sc.R - clearance):
            continue
        dist = [np.linalg.norm(q[i] - q[j]) for i in range(N) for j in range(i + 1, N)]
        dist += [np.linalg.norm(q[i] - p) for i in range(N) for p in sc.obstacles]
        if min(dist, default=1.0) > clearance:
            return q
    raise RuntimeError("no configuration found")


@pytest.fixture
def make_random_scenario():
    """Factory fixture: make_random_scenario(rng, n_agents=..., dim=..., ...)."""
    return random_scenario


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")
