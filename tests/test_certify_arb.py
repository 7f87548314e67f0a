"""The arb re-check (navsym.certify.arb) against independent references.

References: the CasADi model (interpreted backend) for values; certificates built here by a
small bisection of our own (not the certifier) and written per docs/certificate.md, then
corrupted; witnesses found by a seeded search with the model.
"""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest

from navsym import Scenario, build_model, load_scenario
from navsym.certify import arb as A
from navsym.errors import ParameterError

BUILTINS = ["triangle", "triangle_k1.2", "diamond", "triangle_complete"]
RTOL = 1e-12


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def _model(sc: Scenario, k: float):
    return build_model(sc, backend="interpreted").with_k(k)


def _inside(bounds, value, scale) -> bool:
    """value in [lo, hi] up to the model's own double rounding, 1e-12 of ``scale``."""
    tol = RTOL * max(abs(scale), abs(value), 1e-300)
    return bounds[0] - tol <= value <= bounds[1] + tol


def _ball(b) -> tuple[float, float]:
    return A._lower_float(b), A._upper_float(b)


def _terms_scale(v: A.ArbValues) -> list[float]:
    """|grad_i phi| |grad_i phi_i| per agent: the size of the terms rounded in P_i."""
    out = []
    for g, h in zip(v.grad_phi, v.grad_phi_i):
        a = np.sqrt(sum(float(x.mid()) ** 2 for x in g))
        b = np.sqrt(sum(float(x.mid()) ** 2 for x in h))
        out.append(a * b)
    return out


def _check_point(sc: Scenario, q: np.ndarray, k: float, m=None) -> None:
    """Every arb point enclosure contains the model's value (both forms of the gradients)."""
    m = m or _model(sc, k)
    for form in ("product", "ratio"):
        _check_point_form(sc, q, k, m, form)


def _check_point_form(sc: Scenario, q: np.ndarray, k: float, m, form: str) -> None:
    x = np.asarray(q, dtype=float).reshape(-1)
    v = A.evaluate(sc, "absolute", x, x, k, k, form=form)
    assert v.S is not None, v.reason
    scale = _terms_scale(v)
    assert _inside(_ball(v.gamma_d), m.gamma_d(x), 0.0)
    assert _inside(_ball(v.phi), m.phi(x), 0.0)
    assert _inside(_ball(v.beta), m.beta(x), 0.0), (_ball(v.beta), m.beta(x))
    P = m.P(x)
    for i in range(sc.n_agents):
        assert _inside(_ball(v.P[i]), P[i], scale[i]), (i, _ball(v.P[i]), P[i])
        assert _inside(_ball(v.phi_i[i]), m.phi_i(x, i), 0.0)
    assert _inside(_ball(v.S), m.S(x), sum(scale)), (_ball(v.S), m.S(x))
    # the public API agrees with evaluate and is ordered
    b = A.enclose(sc, "absolute", x, x, k, k)
    assert b[0] <= b[1] and _inside(b, m.S(x), sum(scale))
    bp = A.enclose(sc, "absolute", x, x, k, k, statement="P")
    assert bp.shape == (sc.n_agents, 2)
    assert all(_inside(bp[i], P[i], scale[i]) for i in range(sc.n_agents))


def _random_configuration(sc: Scenario, rng, radius_frac=0.9, min_sep=0.03) -> np.ndarray:
    N, n = sc.n_agents, sc.dim
    while True:
        u = rng.normal(size=(N, n))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        q = u * (radius_frac * sc.R * rng.random((N, 1)) ** (1.0 / n))
        pts = np.vstack([q, sc.obstacles])
        dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)[np.triu_indices(len(pts), 1)]
        if dist.min() > min_sep:
            return q


def _clustered_configuration(sc: Scenario, rng, spread: float) -> np.ndarray:
    """Agents within ``spread`` of one point, so that proximity terms are active."""
    N, n = sc.n_agents, sc.dim
    c = rng.uniform(-0.4, 0.4, size=n)
    while True:
        q = c + rng.uniform(-spread, spread, size=(N, n))
        dist = np.linalg.norm(q[:, None] - q[None], axis=2)[np.triu_indices(N, 1)]
        if dist.min() > 0.01:
            return q


def _random_scenario(rng, dim: int, n_agents: int = 4, n_obstacles: int = 1, lam_frac=None) -> Scenario:
    form = rng.uniform(-0.25, 0.25, size=(n_agents, dim))
    edges = [(i, i + 1, form[i] - form[i + 1]) for i in range(n_agents - 1)] + [(0, n_agents - 1, form[0] - form[-1])]
    pos = rng.uniform(-0.5, 0.5, size=(n_agents, dim))
    obs = rng.uniform(-0.5, 0.5, size=(n_obstacles, dim)) if n_obstacles else None
    d = 0.2
    lam = None if lam_frac is None else lam_frac * (1 + d**4) / d**4
    return Scenario(positions=pos, edges=edges, R=1.0, d=d, k=2.0, obstacles=obs, lam=lam, name="random")


# ---------------------------------------------------------------------------------------------
# (1) point enclosures contain the model's values
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", BUILTINS)
def test_point_enclosures_contain_model_builtins(name, rng):
    sc = load_scenario(name)
    m = _model(sc, sc.k)
    _check_point(sc, sc.positions, sc.k, m)
    for _ in range(15):
        _check_point(sc, _random_configuration(sc, rng), sc.k, m)
    for _ in range(15):  # proximity terms active: agents within sensing range of each other
        _check_point(sc, _clustered_configuration(sc, rng, 0.12), sc.k, m)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("lam_frac", [None, 0.6])
def test_point_enclosures_random_scenarios(dim, lam_frac, rng):
    for s in range(2):
        sc = _random_scenario(rng, dim, n_obstacles=s + 1, lam_frac=lam_frac)
        for k in (0.7, 2.0, 9.0):
            m = _model(sc, k)
            for _ in range(4):
                _check_point(sc, _clustered_configuration(sc, rng, 0.15), k, m)
            # an agent in the boundary band (R - d < |q_i| < R)
            q = _random_configuration(sc, rng, radius_frac=0.5)
            q[0] = q[0] / np.linalg.norm(q[0]) * 0.9
            _check_point(sc, q, k, m)


def test_point_enclosures_near_contact(rng):
    sc = load_scenario("triangle")
    for k in (0.8, 2.0, 5.0):
        m = _model(sc, k)
        for gap in (1e-3, 1e-5, 1e-7):
            q = sc.positions.copy()
            u = rng.normal(size=2)
            q[2] = q[1] + gap * u / np.linalg.norm(u)
            _check_point(sc, q, k, m)
        for gap in (2.0**-10, 2.0**-17, 2.0**-23):
            # an agent near the boundary, r = R - ||q_0|| = gap exactly in doubles (so the
            # model's own r = R - sqrt(q.q) is exact and 1e-12 is a fair tolerance)
            q = sc.positions.copy()
            q[0] = (0.0, 1.0 - gap)
            _check_point(sc, q, k, m)


def test_point_enclosures_exactly_at_d():
    sc = load_scenario("triangle_complete")
    # agents 2 and 3 exactly d = 0.2 apart in exact arithmetic: x-coordinates -0.1 and 0.1
    q = np.array([[0.0, 0.3], [-0.1, 0.0], [0.1, 0.0]])
    assert (Fraction(q[2, 0]) - Fraction(q[1, 0])) ** 2 == Fraction(sc.d) ** 2
    _check_point(sc, q, 2.0)
    v = A.evaluate(sc, "absolute", q.reshape(-1), q.reshape(-1), 2.0, 2.0)
    # both agents 2 and 3 see only each other, at exactly r = d: their beta_i are exactly 1
    assert v.beta_i[1] == 1 and v.beta_i[2] == 1
    # the boundary at exactly r = d from agent 1: ||q_1|| = R - d = 0.8 exactly
    q2 = np.array([[0.0, 0.8], [-0.1, 0.0], [0.2, 0.0]])
    assert Fraction(sc.R) - Fraction(q2[0, 1]) == Fraction(sc.R) - Fraction(0.8)
    _check_point(sc, q2, 3.0)


def test_point_with_k_interval_contains_both_ends():
    sc = load_scenario("triangle")
    q = np.array([[0.0, 0.1], [0.05, -0.05], [-0.08, -0.04]])
    x = q.reshape(-1)
    both = A.enclose(sc, "absolute", x, x, 2.0, 8.0)
    for k in (2.0, 3.3, 8.0):
        assert _inside(both, _model(sc, k).S(x), 1.0)
    # t = 1/k as a last coordinate is the same interval
    tb = A.enclose(sc, "absolute", np.append(x, 1 / 8), np.append(x, 0.5), None, None)
    assert _inside(tb, _model(sc, 4.0).S(x), 1.0)
    # k up to infinity: the limit t = 0 is S with beta^0 = 1 in the exponent
    inf = A.enclose(sc, "absolute", x, x, 2.0, np.inf)
    assert _inside(inf, _model(sc, 1e9).S(x), 1.0)


def test_contact_cannot_be_enclosed():
    sc = load_scenario("triangle")
    q = sc.positions.copy()
    q[2] = q[1]
    x = q.reshape(-1)
    assert np.array_equal(A.enclose(sc, "absolute", x, x, 2.0, 2.0), [-np.inf, np.inf])


def test_bad_arguments():
    sc = load_scenario("triangle")
    x = sc.positions.reshape(-1)
    with pytest.raises(ParameterError, match="coordinates"):
        A.enclose(sc, "polar", x, x, 2.0, 2.0)
    with pytest.raises(ParameterError, match="lo, hi"):
        A.enclose(sc, "absolute", x[:3], x[:3], 2.0, 2.0)
    with pytest.raises(ParameterError, match="k_lo"):
        A.enclose(sc, "absolute", x, x, 3.0, 2.0)
    with pytest.raises(ParameterError, match="statement"):
        A.enclose(sc, "absolute", x, x, 2.0, 2.0, statement="Q")
    with pytest.raises(ParameterError, match="relative"):
        A.enclose(_random_scenario(np.random.default_rng(0), 2), "relative", np.zeros(6), np.zeros(6), 2.0, 2.0)


def test_outward_rounding_is_real():
    """The float ends are rounded outward: a ball around 1/3 gives lo < 1/3 < hi in exact terms."""
    from flint import arb, ctx

    with ctx.workprec(128):
        third = arb(1) / 3
    lo, hi = A._lower_float(third), A._upper_float(third)
    assert Fraction(lo) < Fraction(1, 3) < Fraction(hi)
    assert float(third) in (lo, hi)  # round-to-nearest would have given one of them, leaving 1/3 outside
    huge = arb(10) ** 400            # beyond the double range: the bounds stay on the safe side
    assert A._lower_float(huge) == np.finfo(float).max and A._upper_float(huge) == np.inf


# ---------------------------------------------------------------------------------------------
# (2) box enclosures contain sampled model values
# ---------------------------------------------------------------------------------------------

def _check_box(sc, centre, width, k_lo, k_hi, rng, samples=40, k_model=None):
    x = np.asarray(centre, dtype=float).reshape(-1)
    lo, hi = x - width, x + width
    b = A.enclose(sc, "absolute", lo, hi, k_lo, k_hi)
    bp = A.enclose(sc, "absolute", lo, hi, k_lo, k_hi, statement="P")
    assert np.isfinite(b).all(), "box expected to be enclosable"
    base = build_model(sc, backend="interpreted")
    for _ in range(samples):
        k = rng.uniform(k_lo, k_hi) if k_model is None else k_model
        m = base.with_k(k)
        y = rng.uniform(lo, hi)
        s = m.S(y)
        assert b[0] - 1e-12 * abs(s) <= s <= b[1] + 1e-12 * abs(s), (b, s)
        P = m.P(y)
        assert np.all(bp[:, 0] - 1e-12 * np.abs(P) <= P) and np.all(P <= bp[:, 1] + 1e-12 * np.abs(P))
    return b


def test_box_enclosures_contain_samples(rng):
    sc = load_scenario("triangle")
    # a box straddling r = d for agents 2 and 3
    q = np.array([[0.0, 0.3], [-0.1, -0.1], [0.1, -0.1]])
    _check_box(sc, q, 0.01, 2.0, 2.0, rng, k_model=2.0)
    # deep inside the sensing range, k an interval
    q = np.array([[0.0, 0.3], [-0.04, -0.1], [0.04, -0.1]])
    _check_box(sc, q, 0.005, 2.0, 3.0, rng)
    # agent 1 in the boundary band, straddling r = R - ||q_1|| = d
    q = np.array([[0.0, 0.8], [-0.2, -0.1], [0.2, -0.1]])
    _check_box(sc, q, 0.01, 4.0, 4.0, rng, k_model=4.0)
    # agent 1 deep in the band
    q = np.array([[0.6, 0.7], [-0.2, -0.1], [0.2, -0.1]])
    _check_box(sc, q, 0.01, 4.0, 4.0, rng, k_model=4.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_box_enclosures_random_scenarios(dim, rng):
    for _ in range(3):
        sc = _random_scenario(rng, dim, n_obstacles=1, lam_frac=0.8)
        q = _clustered_configuration(sc, rng, 0.12)
        _check_box(sc, q, 0.003, 1.5, 6.0, rng, samples=15)


def test_box_straddling_boundary_contains_zero_side():
    """A box reaching beyond the boundary (beta_i0 = 0 there) cannot be enclosed: it says so."""
    sc = load_scenario("triangle")
    q = np.array([[0.0, 1.0], [-0.2, -0.1], [0.2, -0.1]]).reshape(-1)
    b = A.enclose(sc, "absolute", q - 0.01, q + 0.01, 2.0, 2.0)
    assert np.array_equal(b, [-np.inf, np.inf])


# ---------------------------------------------------------------------------------------------
# (3) certificates: a bisection of our own, the file format, corruptions
# ---------------------------------------------------------------------------------------------

def _pair_scenario(obstacles=None) -> Scenario:
    return Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.3, 0.0))], R=1.0, d=0.2, k=2.0,
                    obstacles=obstacles, name="pair")


REGION = {"epsilon": 0.02, "delta": None, "gamma_floor": None, "box": None, "grad_floor": None,
          "boundary_clearance": 0.2}


def _agent_box(lo, hi, a, n, relative):
    """The box of q_a (relative: q_0 = 0, q_a = x_a)."""
    if relative:
        if a == 0:
            return np.zeros(n), np.zeros(n)
        return lo[(a - 1) * n:a * n], hi[(a - 1) * n:a * n]
    return lo[a * n:(a + 1) * n], hi[a * n:(a + 1) * n]


def _sq_range(dlo, dhi):
    """Range of ||v||^2 over the box dlo <= v <= dhi, in doubles with a safety margin."""
    mn = np.where((dlo <= 0) & (dhi >= 0), 0.0, np.minimum(dlo**2, dhi**2)).sum()
    mx = np.maximum(dlo**2, dhi**2).sum()
    return mn * (1 - 1e-9), mx * (1 + 1e-9)


def bisect_certificate(sc: Scenario, region: dict, k: float, max_depth: int = 18, coordinates="relative",
                       k_hi: float | None = None, t_coordinate: bool = False, statement: str = "S"):
    """A certificate by plain bisection (rules 0, 1, 2), written here independently of the certifier.

    k in [k, k_hi] (k_hi None: every k >= k); with ``t_coordinate`` the last coordinate is t = 1/k.
    """
    N, n = sc.n_agents, sc.dim
    relative = coordinates == "relative"
    b = region["boundary_clearance"]
    half = np.nextafter((2 if relative else 1) * (sc.R - b), np.inf)
    D = (N - relative) * n
    dlo, dhi = np.full(D, -half), np.full(D, half)
    kk_hi = k if k_hi is None and not t_coordinate else k_hi
    if t_coordinate:
        dlo = np.append(dlo, 0.0 if k_hi is None else np.nextafter(1 / k_hi, -np.inf))
        dhi = np.append(dhi, np.nextafter(1 / k, np.inf))
    scale = dhi - dlo
    split, rule, bound, info = [], [], [], []
    eps2, d2 = region["epsilon"] ** 2, sc.d**2
    Rb2, Rd2 = (sc.R - b) ** 2, (sc.R - sc.d) ** 2
    pairs = [(a, c) for a in range(N) for c in range(a + 1, N)]

    def leaf(r, bd=np.nan, inf=(0, 0, 0)):
        split.append(-1), rule.append(r), bound.append(bd), info.append(inf)

    def node(lo, hi, depth):
        boxes = [_agent_box(lo, hi, a, n, relative) for a in range(N)]
        ranges = {(a, c): _sq_range(boxes[a][0] - boxes[c][1], boxes[a][1] - boxes[c][0]) for a, c in pairs}
        norms = [_sq_range(*boxes[a]) for a in range(N)]
        obst = {(a, t): _sq_range(boxes[a][0] - p, boxes[a][1] - p)
                for a in range(N) for t, p in enumerate(sc.obstacles)}
        for p, (_mn, mx) in ranges.items():
            if mx < eps2:
                return leaf(1, inf=(0, *p))
        for p, (_mn, mx) in obst.items():
            if mx < eps2:
                return leaf(1, inf=(1, *p))
        for a in range(N):
            if relative and a and ranges[(0, a)][0] > 4 * Rb2 * (1 + 1e-9):
                return leaf(1, inf=(2, a, 0))   # q_a - q_1 longer than 2 (R - b): not placeable
            if not relative and norms[a][0] > Rb2 * (1 + 1e-9):
                return leaf(1, inf=(2, a, 0))
        far = all(mn >= d2 for mn, _ in list(ranges.values()) + list(obst.values()))
        if not relative:
            far = far and all(mx <= Rd2 for _, mx in norms)
        if far and statement == "S":
            return leaf(2)
        if t_coordinate:
            enc = A.enclose(sc, coordinates, lo, hi, None, None, statement=statement)
        else:
            enc = A.enclose(sc, coordinates, lo, hi, k, kk_hi, statement=statement)
        low = enc[0] if statement == "S" else enc[:, 0].min()
        if low > 0:
            return leaf(0, low)
        if depth >= max_depth:
            raise AssertionError(f"test bisection did not close box {lo}, {hi}")
        c = int(np.argmax((hi - lo) / scale))
        m = np.float64(0.5) * (lo[c] + hi[c])
        split.append(c)
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[c], b_lo[c] = m, m
        node(lo, a_hi, depth + 1)
        node(b_lo, hi, depth + 1)

    node(dlo, dhi, 0)
    header = {
        "format": "navsym.certificate/1", "statement": statement, "scenario": sc.to_dict(),
        "scenario_hash": sc.content_hash(), "region": region, "coordinates": coordinates,
        "k": {"lo": k, "hi": kk_hi}, "k_coordinate": "t" if t_coordinate else None,
        "domain": {"lo": dlo.tolist(), "hi": dhi.tolist()}, "gamma_min": 0.0,
        "verdict": "certified", "rules": {"0": "enclosure", "1": "outside", "2": "far"},
    }
    arrays = {"split": np.array(split, dtype=np.int16), "rule": np.array(rule, dtype=np.int8),
              "bound": np.array(bound, dtype=np.float64), "info": np.array(info, dtype=np.int32).reshape(-1, 3)}
    return header, arrays


def coarsen(arrays, levels: int = 1):
    """Merge every pair of sibling rule-0 leaves into their parent (bound: the smaller one).

    The merged box has S > 0 (both halves were proved), but its natural enclosure need not be
    positive: this imitates a certifier with a tighter enclosure than the re-check's, whose
    leaves the re-check must subdivide.
    """
    split = [int(x) for x in arrays["split"]]
    leaves = list(zip(arrays["rule"].tolist(), arrays["bound"].tolist(), arrays["info"].tolist()))
    for _ in range(levels):
        pos, lf = 0, 0

        def walk():
            nonlocal pos, lf
            c = split[pos]
            pos += 1
            if c == -1:
                lf += 1
                return ("leaf", leaves[lf - 1])
            return (c, walk(), walk())

        tree = walk()

        def merge(t):
            if t[0] == "leaf":
                return t
            a, b = merge(t[1]), merge(t[2])
            if a[0] == "leaf" and b[0] == "leaf" and a[1][0] == 0 and b[1][0] == 0 and t[1][0] == "leaf" \
                    and t[2][0] == "leaf":
                return ("leaf", (0, min(a[1][1], b[1][1]), [0, 0, 0]))
            return (t[0], a, b)

        tree = merge(tree)
        split, leaves = [], []

        def emit(t):
            if t[0] == "leaf":
                split.append(-1)
                leaves.append(t[1])
            else:
                split.append(t[0])
                emit(t[1])
                emit(t[2])

        emit(tree)
    return {"split": np.array(split, dtype=np.int16), "rule": np.array([x[0] for x in leaves], dtype=np.int8),
            "bound": np.array([x[1] for x in leaves], dtype=np.float64),
            "info": np.array([x[2] for x in leaves], dtype=np.int32).reshape(-1, 3)}


def write_certificate(path, header, arrays) -> str:
    # sealed with its payload hash, as a forger who recomputes it would: the leaf checks must reject on their own
    from navsym.certify.statement import seal

    np.savez_compressed(path, header=np.array(json.dumps(seal(header, arrays))), **arrays)
    return str(path)


@pytest.fixture(scope="module")
def pair_certificate():
    sc = _pair_scenario()
    header, arrays = bisect_certificate(sc, REGION, k=60.0)
    return sc, header, arrays


def test_good_certificate_accepted(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, arrays))
    assert r.ok, r.failures
    assert r.leaves == int((arrays["split"] == -1).sum()) == len(arrays["rule"])
    assert set(r.rule_counts) == {0, 1, 2}      # every rule is exercised
    assert "passed" in r.summary()


def test_coarse_leaves_are_subdivided(pair_certificate, tmp_path, monkeypatch):
    sc, header, arrays = pair_certificate
    # the re-check with its looser forms only (the "square" form proves these coarse leaves whole)
    monkeypatch.setattr(A._LeafChecker, "FORMS", ("ratio", "product"))
    coarse = coarsen(arrays, levels=2)
    assert len(coarse["rule"]) < len(arrays["rule"])
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, coarse))
    assert r.ok and r.subdivided > 0, (r.failures, r.subdivided)
    # with no subdivision allowed the same certificate cannot be re-verified: a failure, not a pass
    r0 = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, coarse), max_subdivision=0)
    assert not r0.ok and "bisection levels" in r0.failures[0]


def _subtree_end(split, start):
    """Index one past the subtree of ``split`` rooted at ``start``, and its leaf count."""
    need, pos, leaves = 1, start, 0
    while need:
        need += -1 if split[pos] == -1 else 1
        leaves += split[pos] == -1
        pos += 1
    return pos, leaves


def _leaf_index(split, pos):
    return int((split[:pos] == -1).sum())


def test_raised_bound_rejected(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    a = {k: v.copy() for k, v in arrays.items()}
    leaf = int(np.flatnonzero(a["rule"] == 0)[0])
    # the true value at the centre, from the model: the claim is raised above it
    lo, hi = A._replay(a["split"], np.array(header["domain"]["lo"]), np.array(header["domain"]["hi"]))
    x = 0.5 * (lo[leaf] + hi[leaf])
    q = np.concatenate([[0.0, 0.0], x])
    true = _model(sc, 60.0).S(q)
    a["bound"][leaf] = 1.01 * true
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, a))
    assert not r.ok and r.n_failures == 1
    assert f"leaf {leaf} " in r.failures[0] and "above" in r.failures[0]


def test_removed_subtree_rejected(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    split = arrays["split"]
    inner = [p for p in range(1, len(split)) if split[p] != -1]
    start = inner[len(inner) // 2]
    end, n_leaves = _subtree_end(split, start)
    first = _leaf_index(split, start)
    a = {"split": np.delete(split, np.s_[start:end])}
    for key in ("rule", "bound", "info"):
        a[key] = np.delete(arrays[key], np.s_[first:first + n_leaves], axis=0)
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, a))
    assert not r.ok and r.leaves == 0 and "split" in r.failures[0]
    # the same subtree replaced by one leaf claiming "far": the tree parses, the claim is false
    b = {"split": np.concatenate([split[:start], [-1], split[end:]]).astype(np.int16)}
    b["rule"] = np.concatenate([arrays["rule"][:first], [2], arrays["rule"][first + n_leaves:]]).astype(np.int8)
    b["bound"] = np.concatenate([arrays["bound"][:first], [np.nan], arrays["bound"][first + n_leaves:]])
    b["info"] = np.concatenate([arrays["info"][:first], [[0, 0, 0]],
                                arrays["info"][first + n_leaves:]]).astype(np.int32)
    r = A.recheck_certificate(write_certificate(tmp_path / "d.npz", header, b))
    assert not r.ok and f"leaf {first} (rule 2)" in r.failures[0], r.failures


def test_changed_hash_rejected(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    h = dict(header, scenario_hash="0" * 64)
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", h, arrays))
    assert not r.ok and "scenario_hash" in r.failures[0]
    # a scenario changed under the same hash is caught too
    s = dict(header["scenario"], d=0.25)
    r = A.recheck_certificate(write_certificate(tmp_path / "d.npz", dict(header, scenario=s), arrays))
    assert not r.ok and "scenario_hash" in r.failures[0]


def test_rule1_not_violated_rejected(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    a = {k: v.copy() for k, v in arrays.items()}
    leaf = int(np.flatnonzero(a["rule"] == 2)[0])   # a far box: the agents are >= d apart there
    a["rule"][leaf] = 1
    a["info"][leaf] = (0, 0, 1)
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, a))
    assert not r.ok and r.n_failures == 1 and f"leaf {leaf} (rule 1)" in r.failures[0]


def test_relative_with_obstacle_rejected(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    sc2 = _pair_scenario(obstacles=[[0.0, 0.7]])
    h = dict(header, scenario=sc2.to_dict(), scenario_hash=sc2.content_hash())
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", h, arrays))
    assert not r.ok and "relative" in r.failures[0] and "obstacle" in r.failures[0]
    # relative with boundary clearance below d is refused too
    h = dict(header, region=dict(REGION, boundary_clearance=0.1))
    r = A.recheck_certificate(write_certificate(tmp_path / "d.npz", h, arrays))
    assert not r.ok and "boundary clearance" in r.failures[0]


def test_other_header_corruptions_rejected(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    cases = {
        "gamma_min": dict(header, gamma_min=-1e-3),              # would include the formation
        "domain": dict(header, domain={"lo": [-1.0, -1.0], "hi": [1.0, 1.0]}),   # misses part of the region
        "format": dict(header, format="navsym.certificate/0"),
        "k.lo": dict(header, k={"lo": -1.0, "hi": 2.0}),
    }
    for field, h in cases.items():
        r = A.recheck_certificate(write_certificate(tmp_path / f"{field}.npz", h, arrays))
        assert not r.ok and field in r.failures[0], (field, r.failures)
    # a region box shrinks the image: the same small domain is then enough
    small = {"lo": [-1.0, -1.0], "hi": [1.0, 1.0]}
    h = dict(header, domain=small, region=dict(REGION, box=[-0.4, 0.4]))
    r = A.recheck_certificate(write_certificate(tmp_path / "box.npz", h, arrays))
    assert "domain" not in " ".join(r.failures)
    # the certificate is for k = 60; claimed for a smaller k it is false somewhere
    h = dict(header, k={"lo": 3.0, "hi": 3.0})
    r = A.recheck_certificate(write_certificate(tmp_path / "k.npz", h, arrays), max_subdivision=3)
    assert not r.ok


def test_statement_p_rejects_rule_2(pair_certificate, tmp_path):
    sc, header, arrays = pair_certificate
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", dict(header, statement="P"), arrays))
    n_far = int((arrays["rule"] == 2).sum())
    # every far leaf fails (and rule-0 bounds of S are no bounds of min P_i either)
    assert not r.ok and r.n_failures >= n_far and "statement 'S' only" in r.failures[0]


@pytest.fixture(scope="module")
def t_certificate():
    """Every k >= 100 at once: t = 1/k in [0, 1/100] split like the other coordinates."""
    sc = _pair_scenario()
    header, arrays = bisect_certificate(sc, REGION, k=100.0, t_coordinate=True, max_depth=40)
    return sc, header, arrays


@pytest.mark.slow
def test_t_coordinate_certificate(t_certificate, tmp_path):
    sc, header, arrays = t_certificate
    assert header["k"] == {"lo": 100.0, "hi": None}
    r = A.recheck_certificate(write_certificate(tmp_path / "c.npz", header, arrays))
    assert r.ok, r.failures
    # the t range must reach 1/k.lo: cut it short and the header is refused
    dom = {"lo": header["domain"]["lo"], "hi": header["domain"]["hi"][:-1] + [0.009]}
    r = A.recheck_certificate(write_certificate(tmp_path / "d.npz", dict(header, domain=dom), arrays))
    assert not r.ok and "t range" in r.failures[0]
    # claimed for every k >= 20 with the same tree: the t range no longer matches the claim
    r = A.recheck_certificate(write_certificate(tmp_path / "e.npz", dict(header, k={"lo": 20.0, "hi": None}),
                                                arrays))
    assert not r.ok and "t range" in r.failures[0]


def test_min_gamma_d_exact():
    sc = load_scenario("triangle_complete")
    assert A._min_gamma_d(sc) == 0
    inc = Scenario(positions=[[0.3, 0.0], [-0.3, 0.0], [0.0, 0.3]],
                   edges=[(0, 1, (0.3, 0.0)), (1, 2, (0.0, 0.0)), (2, 0, (0.3, 0.0))],
                   R=1.0, d=0.2, k=2.0, allow_inconsistent_offsets=True)
    # by hand: the three x-differences must sum to 0, the offsets sum to 0.6 (as rationals):
    # the least-squares residual is (sum c)^2 / 3 in x, 0 in y
    s = Fraction(0.3) + Fraction(0.0) + Fraction(0.3)
    assert A._min_gamma_d(inc) == s * s / 3


# ---------------------------------------------------------------------------------------------
# (4) witnesses
# ---------------------------------------------------------------------------------------------

def _find_negative(sc, k, region, seed=3):
    """A configuration of the region with S < 0, by a seeded search with the model."""
    m = _model(sc, k)
    rng = np.random.default_rng(seed)
    eps, b = region["epsilon"], region["boundary_clearance"]
    best, best_s = None, np.inf
    for _ in range(4000):
        q = _clustered_configuration(sc, rng, 0.08)
        dist = np.linalg.norm(q[:, None] - q[None], axis=2)[np.triu_indices(sc.n_agents, 1)]
        if dist.min() < 1.5 * eps or np.linalg.norm(q, axis=1).max() > sc.R - b - 0.01:
            continue
        s = m.S(q)
        if s < best_s:
            best, best_s = q, s
        if best_s < -1e-3:
            break
    return best, best_s


def test_witness_triangle_k2():
    sc = load_scenario("triangle")
    region = {"epsilon": 0.02, "boundary_clearance": None}
    q, s = _find_negative(sc, 2.0, dict(region, boundary_clearance=0.02))
    assert s < 0, "the seeded search must find S < 0 in triangle at k = 2"
    w = A.verify_witness(sc, region, q, 2.0)
    assert w.ok and w.in_region and w.S_upper < 0 and "proved" in w.message
    assert s <= w.S_upper + 1e-12 * abs(s)          # the arb upper end is above the model's value
    wp = A.verify_witness(sc, region, q, 2.0, statement="P")
    assert wp.ok and wp.S_upper <= w.S_upper + 1e-12   # some P_i is below S / N at most ... and < 0
    # outside the region: the same configuration with a clearance larger than its smallest gap
    gap = np.linalg.norm(q[:, None] - q[None], axis=2)[np.triu_indices(3, 1)].min()
    w = A.verify_witness(sc, {"epsilon": 1.01 * gap}, q, 2.0)
    assert not w.ok and not w.in_region and "epsilon" in w.message
    # outside through the boundary clearance
    w = A.verify_witness(sc, dict(region, boundary_clearance=sc.R - 0.5 * np.linalg.norm(q, axis=1).max()), q, 2.0)
    assert not w.ok and not w.in_region
    # S > 0: the initial configuration
    assert _model(sc, 2.0).S(sc.positions) > 0
    w = A.verify_witness(sc, region, sc.positions, 2.0)
    assert not w.ok and w.in_region and w.S_upper > 0


def test_witness_accepts_region_object():
    from navsym import Region

    sc = load_scenario("triangle")
    w = A.verify_witness(sc, Region(epsilon=0.02), sc.positions, 2.0)
    assert w.in_region and not w.ok


# ---------------------------------------------------------------------------------------------
# (5) executors
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_serial_and_two_processes_agree(pair_certificate, tmp_path):
    from navsym.executor import get_executor

    sc, header, arrays = pair_certificate
    a = {k: v.copy() for k, v in arrays.items()}
    zeros = np.flatnonzero(a["rule"] == 0)
    a["bound"][zeros[-1]] *= 1e6                    # one failure, so failure lists are compared too
    path = write_certificate(tmp_path / "c.npz", header, a)
    serial = A.recheck_certificate(path, batch_size=16)
    with get_executor(workers=2) as ex:
        par = A.recheck_certificate(path, executor=ex, batch_size=16)
    for field in ("ok", "leaves", "failures", "n_failures", "rule_counts", "subdivided", "evaluations"):
        assert getattr(serial, field) == getattr(par, field), field
    assert not serial.ok and serial.n_failures == 1
