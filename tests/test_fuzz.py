"""Fuzzing with hypothesis (issue 14): hostile bytes and mutated scenarios through the API and the CLI.

Properties
----------
1. Any byte string, and any mutation of a valid scenario file, loads as a valid Scenario or
   raises ScenarioError with a one-line message; a Scenario that loads round-trips through
   to_toml().
2. Any Scenario that loads gives, at its start and at adversarial configurations (exact
   contact, the boundary, random points), finite model values or SingularityError /
   NumericalRangeError, and the exception tells the truth: SingularityError only where an
   independent check finds a contact (and k > 1), NumericalRangeError only where it finds
   none.  Finite beta and gamma_d agree with an mpmath evaluation of docs/maths.md.  No warning
   is emitted.
3. ``navsym show`` (and a short ``simulate``) on any mutated file exits 0 or 2, with exactly
   one line on stderr for 2, never a traceback, and never a raw escape character on stdout.

The default run is derandomized (a fixed seed) with a bounded example count; CI also runs
``--hypothesis-profile=long`` (10^4 examples per property), registered in conftest.py.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import navsym
from derivations import _mpeval
from navsym import Scenario, ScenarioError, SingularityError
from navsym.cli import main
from navsym.errors import NumericalRangeError
from navsym.scenario import _toml_str

# --- a TOML writer for arbitrary (hostile) values --------------------------------------------------------


class Deep:
    """A list nested ``n`` deep, written directly (no recursion in the writer)."""

    def __init__(self, n: int):
        self.n = n


def _key(k) -> str:
    return _toml_str(str(k))


def _value(v) -> str:
    if isinstance(v, Deep):
        return "[" * v.n + "]" * v.n
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if ("." in r or "e" in r) else r + ".0"
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict) -> str:
    return "\n".join(f"{_key(k)} = {_value(v)}" for k, v in data.items()) + "\n"


# --- strategies --------------------------------------------------------------------------------------------
BASES = [navsym.load_scenario(n).to_dict() for n in navsym.builtin_scenarios()]

NASTY_TEXT = ["[bold]", "[/]", "[red", ":smile:", "*/ int injected = 1; /*", "x\n#define X 1", "/../../x", "..",
              "\x1b[31m", "\x7f", "\x00", "'''", "\"", "\\", "\u202e", "\u2028", "\x9b", "", " ", "é", "\U0001f600",
              "x" * 3000]
NASTY_NUMBERS = [0, -0.0, 5e-324, 1e-310, 1e-82, 1e-78, 1e-31, 1e-30, 1e-20, 1e-6, 1e6, 1e20, 1e30, 1.01e30,
                 1e78, 1e147, 1e300, 1.7976931348623157e308, 10**20, 10**400, -1, -1e300, 1, 2, 3]

leaf = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from(NASTY_NUMBERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2.0, max_value=2.0),
    st.sampled_from(NASTY_TEXT),
    st.text(max_size=12),
)
hostile = st.one_of(
    leaf,
    st.lists(leaf, max_size=4),
    st.lists(st.lists(leaf, max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(["a", "from", "to", "name", "position", "offset"]), leaf, max_size=2),
    st.builds(Deep, st.sampled_from([3, 50, 1000])),
    st.just(""), st.just([]), st.just({}),
)


def _paths(obj, prefix=()):
    """Every (container path, key) in a nested dict/list."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append((*prefix, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.append((*prefix, i))
            out += _paths(v, (*prefix, i))
    return out


def _get_parent(obj, path):
    for p in path[:-1]:
        obj = obj[p]
    return obj


def _copy(obj):
    if isinstance(obj, dict):
        return {k: _copy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_copy(v) for v in obj]
    return obj


def _scale(data: dict, s: float) -> None:
    for key in ("R", "d"):
        if isinstance(data.get(key), (int, float)) and not isinstance(data.get(key), bool):
            data[key] = data[key] * s
    for a in data.get("agents", []) if isinstance(data.get("agents"), list) else []:
        if isinstance(a, dict) and isinstance(a.get("position"), list):
            a["position"] = [x * s if isinstance(x, float) else x for x in a["position"]]
    for e in data.get("edges", []) if isinstance(data.get("edges"), list) else []:
        if isinstance(e, dict) and isinstance(e.get("offset"), list):
            e["offset"] = [x * s if isinstance(x, float) else x for x in e["offset"]]
    if isinstance(data.get("obstacles"), list):
        data["obstacles"] = [[x * s if isinstance(x, float) else x for x in p] if isinstance(p, list) else p
                             for p in data["obstacles"]]


@st.composite
def mutated_text(draw) -> bytes:
    """A valid scenario with 1-3 structural mutations, written as TOML, sometimes corrupted byte-wise."""
    data = _copy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["set", "set", "set", "delete", "unknown", "scale", "name", "dup"]))
        paths = _paths(data)
        if op == "set" and paths:
            path = draw(st.sampled_from(paths))
            _get_parent(data, path)[path[-1]] = draw(hostile)
        elif op == "delete" and paths:
            path = draw(st.sampled_from(paths))
            parent = _get_parent(data, path)
            del parent[path[-1]]
        elif op == "unknown":
            data[draw(st.sampled_from(["lamda", "Kk", "edge", "x\ny", "[bold]"]))] = draw(leaf)
        elif op == "scale":
            _scale(data, draw(st.sampled_from([1e-40, 1e-25, 1e-20, 1e-6, 1e6, 1e20, 1e28, 1e40, 1e80])))
        elif op == "name":
            target = draw(st.sampled_from(["name", "notes", "agent"]))
            text = draw(st.one_of(st.sampled_from(NASTY_TEXT), st.text(max_size=20)))
            if target == "agent" and isinstance(data.get("agents"), list) and data["agents"]:
                i = draw(st.integers(0, len(data["agents"]) - 1))
                if isinstance(data["agents"][i], dict):
                    old = data["agents"][i].get("name")
                    data["agents"][i]["name"] = text
                    for e in data.get("edges", []) if isinstance(data.get("edges"), list) else []:
                        if isinstance(e, dict):
                            for end in ("from", "to"):
                                if e.get(end) == old:
                                    e[end] = text
            else:
                data[target] = text
        elif op == "dup":
            key = draw(st.sampled_from(["agents", "edges", "obstacles"]))
            if isinstance(data.get(key), list) and data[key]:
                data[key].append(_copy(data[key][draw(st.integers(0, len(data[key]) - 1))]))
    try:
        raw = to_toml(data).encode("utf-8")
    except UnicodeEncodeError:  # a surrogate from st.text: not a file anyone can write as UTF-8
        raw = to_toml(data).encode("utf-8", "surrogatepass")
    if draw(st.integers(0, 4)) == 0:  # byte-level corruption
        b = bytearray(raw)
        for _ in range(draw(st.integers(1, 4))):
            pos = draw(st.integers(0, max(0, len(b) - 1)))
            kind = draw(st.sampled_from(["flip", "insert", "delete"]))
            byte = draw(st.integers(0, 255))
            if kind == "flip" and b:
                b[pos] = byte
            elif kind == "insert":
                b.insert(pos, byte)
            elif b:
                del b[pos]
        raw = bytes(b)
    return raw


FUZZ = settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much], deadline=None)
# The properties that build a model or run the CLI cost ~0.1-1 s per example (a simulate run with
# its figures ~4 s); under the long profile they run at most NAVSYM_FUZZ_EXPENSIVE_MAX examples each
# (default 1000; the simulate property an eighth of that).  Set it to 10000 on a quiet machine for
# the full 10^4.  The loading properties always run the profile's full count.
_CAP = min(settings.default.max_examples, int(os.environ.get("NAVSYM_FUZZ_EXPENSIVE_MAX", "1000")))
_EXPENSIVE = settings(FUZZ, max_examples=_CAP)
_SIMULATE = settings(FUZZ, max_examples=max(5, _CAP // 8))


# --- property 1: loading -------------------------------------------------------------------------------------
def _load(raw: bytes, tmp_path) -> Scenario | None:
    path = tmp_path / "fuzz.toml"
    path.write_bytes(raw)
    try:
        return navsym.load_scenario(path)
    except ScenarioError as exc:
        msg = str(exc)
        assert "\n" not in msg and "\r" not in msg and len(msg) < 2200, msg
        return None


def _check_loaded(sc: Scenario) -> None:
    back = Scenario.from_toml(sc.to_toml())
    assert back == sc
    assert back.name == sc.name and back.notes == sc.notes and back.agent_names == sc.agent_names


@FUZZ
@given(raw=st.binary(max_size=3000))
def test_any_bytes_load_or_raise_scenario_error(raw, tmp_path_factory):
    sc = _load(raw, tmp_path_factory.mktemp("b"))
    if sc is not None:
        _check_loaded(sc)


@FUZZ
@given(raw=mutated_text())
def test_any_mutation_loads_or_raises_scenario_error(raw, tmp_path_factory):
    sc = _load(raw, tmp_path_factory.mktemp("m"))
    if sc is not None:
        _check_loaded(sc)


# --- property 2: the model on anything that loads -----------------------------------------------------------
def _contact(sc: Scenario, Q: np.ndarray) -> bool:
    """Independent: some agent on another, on an obstacle, or with sqrt(sum q^2) >= R."""
    N = sc.n_agents
    for i in range(N):
        if any(np.array_equal(Q[i], Q[j]) for j in range(N) if j != i):
            return True
        if any(np.array_equal(Q[i], p) for p in sc.obstacles):
            return True
        sq = 0.0
        for x in Q[i].tolist():
            sq += x * x
        if not math.isfinite(sq) or math.sqrt(sq) >= sc.R:
            return True
    return False


@st.composite
def configuration(draw, sc: Scenario) -> np.ndarray:
    Q = sc.positions.copy()
    kind = draw(st.sampled_from(["start", "boundary", "agent", "obstacle", "random", "near"]))
    i = draw(st.integers(0, sc.n_agents - 1))
    if kind == "boundary":
        v = Q[i] if np.any(Q[i]) else np.ones(sc.dim)
        Q[i] = v / np.linalg.norm(v) * sc.R
    elif kind == "agent" and sc.n_agents > 1:
        Q[i] = Q[(i + 1) % sc.n_agents]
    elif kind == "obstacle" and sc.n_obstacles:
        Q[i] = sc.obstacles[draw(st.integers(0, sc.n_obstacles - 1))]
    elif kind == "random":
        u = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=sc.dim, max_size=sc.dim)))
        Q[i] = u * sc.R * 0.999
    elif kind == "near" and sc.n_agents > 1:
        Q[i] = Q[(i + 1) % sc.n_agents] * (1 + draw(st.sampled_from([1e-16, 1e-12, 1e-8, 1e-4])))
    return Q


_FUNCS = ("phi", "gamma_d", "beta", "grad_phi", "u", "P", "S")


_MODELS: dict[str, navsym.NavModel] = {}


def _model(sc: Scenario) -> navsym.NavModel:
    """The interpreted model, its CasADi functions shared between scenarios differing only in k, K."""
    key = sc.replace(k=1.0, K=1.0).content_hash()
    if key not in _MODELS:
        if len(_MODELS) > 256:
            _MODELS.clear()
        _MODELS[key] = navsym.build_model(sc, backend="interpreted")
    base = _MODELS[key]
    return navsym.NavModel(sc, "interpreted", base.functions, base.symbolic)


def _model_property(sc: Scenario, Q: np.ndarray) -> None:
    m = _model(sc)
    contact = _contact(sc, Q)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for f in _FUNCS:
            try:
                v = np.asarray(getattr(m, f)(Q), dtype=float)
            except SingularityError as exc:
                assert contact and sc.k > 1, (f, str(exc))
                assert "contact" in str(exc) or "outside the workspace" in str(exc)
                continue
            except NumericalRangeError as exc:
                assert exc.quantity and ("flow" in str(exc)), str(exc)
                assert not (contact and sc.k > 1 and f in ("grad_phi", "u", "P", "S")), str(exc)
                continue
            assert np.isfinite(v).all(), f
        assert not caught, [str(w.message) for w in caught]
    # Finite values are right: beta and gamma_d against mpmath (default lambda, beta in the normal range).
    # (the reference divides by beta_i, and by ||q_i|| in the boundary gradient)
    if sc.lam_override is None and sc.n_agents <= 6 and not contact and all(np.any(x) for x in Q):
        ref = _mpeval.evaluate(Q, [(i, j, c) for i, j, c in sc.edges], sc.obstacles, sc.R, sc.d, sc.k, dps=50)
        b = float(ref["beta"])
        # Conditioning: the model's boundary clearance R - sqrt(q.q) carries an absolute rounding error
        # of ~2 eps R (cancellation), so a factor whose clearance r_b is tiny is known only to a
        # relative ~4 eps R / r_b (w = r_b^2/d^2 doubles it); the tolerance says so.
        eps = np.finfo(float).eps
        rel = 1e-8
        for i in range(sc.n_agents):
            rb = float(_mpeval.mp.mpf(sc.R) - _mpeval._norm(_mpeval._v(Q[i])))
            if rb < sc.d:
                rel += 8 * eps * sc.R / rb if rb > 0 else math.inf
        if b > 1e-300 and rel < 0.1:
            assert m.beta(Q) == pytest.approx(b, rel=rel, abs=1e-300)
        g = float(ref["gamma_d"])
        if math.isfinite(g):
            assert m.gamma_d(Q) == pytest.approx(g, rel=1e-10, abs=1e-300)


@pytest.mark.slow
@_EXPENSIVE
@given(raw=mutated_text(), data=st.data())
def test_any_loaded_scenario_gives_finite_values_or_a_true_error(raw, data, tmp_path_factory):
    sc = _load(raw, tmp_path_factory.mktemp("v"))
    assume(sc is not None)
    _model_property(sc, data.draw(configuration(sc)))


@st.composite
def extreme_scenario(draw) -> Scenario:
    """Valid scenarios at the edges of the documented ranges (scale, d/R, k, K)."""
    base = navsym.load_scenario(draw(st.sampled_from(navsym.builtin_scenarios())))
    s = draw(st.sampled_from([1e-29, 1e-20, 1e-6, 1.0, 1e6, 1e20, 1e29]))
    try:
        sc = base.replace(positions=base.positions * s, R=base.R * s, obstacles=base.obstacles * s,
                          edges=[(i, j, c * s) for i, j, c in base.edges], d=base.d * s)
        sc = sc.replace(d=min(1e30, max(1e-30, sc.d * draw(st.sampled_from([1e-10, 1e-3, 1.0, 10.0, 1e10])))),
                        k=draw(st.sampled_from([1e-6, 0.5, 1.0, 2.0, 7.0, 1e6, 1e15])),
                        K=draw(st.sampled_from([1e-100, 1e-10, 1.0, 1e10, 1e100])))
        if draw(st.booleans()):  # hostile names: they reach plots, tables, paths and error messages
            text = st.one_of(st.sampled_from([t for t in NASTY_TEXT if t] + ["$x^$", "$\\frac{$"]),
                             st.text(min_size=1, max_size=12))
            sc = sc.replace(name=draw(text), notes=draw(text),
                            agent_names=draw(st.lists(text, min_size=sc.n_agents, max_size=sc.n_agents, unique=True)))
    except ScenarioError:
        assume(False)
    return sc


@pytest.mark.slow
@_EXPENSIVE
@given(sc=extreme_scenario(), data=st.data())
def test_extreme_valid_scenarios_give_finite_values_or_a_true_error(sc, data):
    _model_property(sc, data.draw(configuration(sc)))


# --- property 3: the CLI -------------------------------------------------------------------------------------
def _cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("default")  # a warning would show on stderr: it must not happen
        code = main(args)
    return code, out.getvalue(), err.getvalue()


def _check_cli(code: int, out: str, err: str) -> None:
    assert code in (0, 2), (code, err)
    lines = err.strip().splitlines()
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("navsym: error: "), err
    else:
        assert not lines, err
    assert "Traceback" not in err and "\x1b" not in out and "\x1b" not in err


@pytest.mark.slow
@_EXPENSIVE
@given(raw=mutated_text(), toml=st.booleans())
def test_cli_show_exits_0_or_2_with_one_line(raw, toml, tmp_path_factory):
    path = tmp_path_factory.mktemp("c") / "fuzz.toml"
    path.write_bytes(raw)
    _check_cli(*_cli(["show", str(path), "--interpreted", *(["--toml"] if toml else [])]))


@pytest.mark.slow
@_SIMULATE
@given(sc=extreme_scenario())
def test_cli_simulate_on_extreme_scenarios_exits_0_or_2(sc, tmp_path_factory):
    d = tmp_path_factory.mktemp("s")
    path = d / "x.toml"
    path.write_text(sc.to_toml())
    code, out, err = _cli(["simulate", str(path), "--interpreted", "--rk4", "--dt", "0.05", "--t-final", "0.2",
                           "--out", str(d / "out")])
    _check_cli(code, out, err)
    if code == 0:
        assert (d / "out" / "summary.json").exists()
    else:
        assert not (d / "out").exists()
