"""The generated per-agent C controller, compiled with the host gcc, against the model.

References: the model's compiled (or SX-interpreted) u and grad_i phi_i, built from the
same potentials but as one stacked function of the whole configuration; the C sees only
what agent i knows, packed by ``controller_inputs``.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

import navsym
from navsym.embedded import (
    controller_function,
    controller_inputs,
    generate_controller,
    load_controller,
    operation_counts,
    strict_flags,
)

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a host C compiler (cc)")

RTOL_DOUBLE = 1e-12
BUILTINS = ("triangle", "triangle_k1.2", "diamond")


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """build(gc) -> CController, compiled with the strict flags in a fresh directory."""
    def _build(gc):
        return load_controller(gc, tmp_path_factory.mktemp(gc.prefix), opt="-O1")
    return _build


def _params(sc, k=None):
    p = [sc.R, sc.d, sc.k if k is None else k, sc.K]
    return np.array(p + ([] if sc.lam_is_default else [sc.lam]))


def _rel(a, b):
    """Norm-wise relative difference (b the reference)."""
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _configs(sc, rng, count, spread=0.15):
    """Random configurations around the formation, inside the workspace, plus the start."""
    out = [np.array(sc.positions)]
    while len(out) < count:
        q = sc.formation() + rng.normal(0.0, spread, (sc.n_agents, sc.dim))
        if np.all(np.linalg.norm(q, axis=1) < sc.R - 1e-3):
            out.append(q)
    return out


def _compare_all_agents(c, model, sc, qs, params=None, fill=np.nan, **caps):
    """Max relative error of (u, grad) over configs and agents; singular configs skipped."""
    worst, calls = 0.0, 0
    for q in qs:
        try:
            U, G = model.u(q), model.call("grad_phi_i", q).reshape(q.shape)
        except navsym.SingularityError:
            continue
        for i in range(sc.n_agents):
            rc, u, g = c(controller_inputs(sc, q, i, fill=fill, **caps), params)
            assert rc == 0, f"return code {rc} at agent {i}, q = {q.tolist()}"
            worst = max(worst, _rel(u, U[i]), _rel(g, G[i]))
            calls += 1
    return worst, calls


@pytest.mark.parametrize("name", BUILTINS)
def test_generic_controller_reproduces_model_u_for_every_agent(name, get_model, build, rng):
    sc = navsym.load_scenario(name)
    model = get_model(sc)
    c = build(generate_controller(sc, prefix="nc_" + re.sub(r"\W", "_", name)))
    worst, calls = _compare_all_agents(c, model, sc, _configs(sc, rng, 400))
    assert calls >= 1000
    assert worst <= RTOL_DOUBLE, f"{name}: worst relative error {worst:.3e} over {calls} calls"


@pytest.mark.parametrize("name", BUILTINS)
def test_runtime_constants_follow_k(name, get_model, build, rng):
    sc = navsym.load_scenario(name)
    c = build(generate_controller(sc, constants="runtime", prefix="nr_" + re.sub(r"\W", "_", name)))
    model = get_model(sc)
    for k in (0.7, sc.k, 3.5):
        worst, calls = _compare_all_agents(c, model.with_k(k), sc, _configs(sc, rng, 60), _params(sc, k))
        assert worst <= RTOL_DOUBLE, f"{name}, k = {k}: worst relative error {worst:.3e}"


def _random_case(sc, rng, kind):
    """A configuration of kind 'free', 'near_agent', 'near_obstacle' or 'near_boundary'."""
    while True:
        q = rng.uniform(-0.8, 0.8, (sc.n_agents, sc.dim))
        if np.any(np.linalg.norm(q, axis=1) >= 0.9):
            continue
        i = int(rng.integers(sc.n_agents))
        gap = 10.0 ** rng.uniform(-6, -2)
        u = rng.normal(size=sc.dim)
        u /= np.linalg.norm(u)
        if kind == "near_agent":
            q[(i + 1) % sc.n_agents] = q[i] + gap * u
        elif kind == "near_obstacle" and sc.n_obstacles:
            q[i] = sc.obstacles[int(rng.integers(sc.n_obstacles))] + gap * u
        elif kind == "near_boundary":
            q[i] = (sc.R - gap) * u
        if np.all(np.linalg.norm(q, axis=1) < sc.R):
            return q


def test_random_scenarios_partial_slots_and_near_contact(make_random_scenario, get_model, build):
    """Spare capacity (slots partly filled, NaN in the rest) on random scenarios, n = 2 and 3."""
    rng = np.random.default_rng(7)
    total = 0
    for t in range(6):
        sc = make_random_scenario(rng, dim=2 + t % 2, n_obstacles=int(rng.integers(1, 4)))
        model = get_model(sc, "interpreted")
        need = max(sum(1 for a, b, _ in sc.edges if i in (a, b)) for i in range(sc.n_agents))
        caps = dict(max_neighbours=need + 2, max_sensed_agents=sc.n_agents + 1,
                    max_sensed_obstacles=sc.n_obstacles + 2)
        c = build(generate_controller(sc, prefix=f"nrand{t}", **caps))
        for kind in ("free", "near_agent", "near_obstacle", "near_boundary"):
            qs = [_random_case(sc, rng, kind) for _ in range(40)]
            worst, calls = _compare_all_agents(c, model, sc, qs, **caps)
            total += calls
            assert worst <= RTOL_DOUBLE, f"scenario {t}, {kind}: worst relative error {worst:.3e}"
    assert total >= 2000


def test_agents_and_obstacles_exactly_at_range_d(build):
    """Distances exactly d (dyadic numbers, d = 1/4) and one ulp inside: factor exactly 1 / not."""
    d = 0.25
    q0 = np.array([0.125, -0.0625])
    pos = np.array([q0, q0 + [d, 0.0], q0 + [0.0, d], [-0.5, 0.5]])
    obst = np.array([q0 - [0.0, d], [0.5, 0.5]])
    assert np.dot(pos[1] - q0, pos[1] - q0) == d * d and np.dot(obst[0] - q0, obst[0] - q0) == d * d
    edges = [(0, 3, pos[0] - pos[3] + 0.01), (1, 0, [0.2, 0.0]), (2, 3, [0.3, -0.3])]
    sc = navsym.Scenario(positions=pos, edges=edges, obstacles=obst, R=1.0, d=d, k=2.0,
                         allow_inconsistent_offsets=True, name="at_range")
    model = navsym.build_model(sc, backend="interpreted")
    c = build(generate_controller(sc, prefix="nrange"))
    inside = pos.copy()
    inside[1, 0] = np.nextafter(inside[1, 0], 0.0)  # one ulp closer to agent 0
    for q in (pos, inside):
        worst, _ = _compare_all_agents(c, model, sc, [q])
        assert worst <= RTOL_DOUBLE
        # Listing the agent at exactly d changes nothing, bit for bit.
        full = controller_inputs(sc, q, 0)
        full["sa"][: sc.n_agents - 1] = q[1:]
        full["so"][:] = sc.obstacles
        full["cnt"] = np.array([full["cnt"][0], sc.n_agents - 1, sc.n_obstacles])
        rc, u_all, _ = c(full)
        rc2, u_sensed, _ = c(controller_inputs(sc, q, 0))
        assert rc == rc2 == 0
        if q is pos:
            assert controller_inputs(sc, q, 0)["cnt"][1] == 0  # nothing strictly inside d
            np.testing.assert_array_equal(u_all, u_sensed)
        else:
            assert controller_inputs(sc, q, 0)["cnt"][1] == 1


def test_unused_slots_contribute_nothing_bit_for_bit(get_model, build, rng):
    sc = navsym.load_scenario("diamond")
    c = build(generate_controller(sc, prefix="nunused", max_neighbours=4, max_sensed_agents=5,
                                  max_sensed_obstacles=9))
    caps = dict(max_neighbours=4, max_sensed_agents=5, max_sensed_obstacles=9)
    for q in _configs(sc, rng, 50):
        for i in range(sc.n_agents):
            outs = [c(controller_inputs(sc, q, i, fill=f, **caps))[1:] for f in (0.0, np.nan, 1e300, -np.inf)]
            for u, g in outs[1:]:
                np.testing.assert_array_equal(u, outs[0][0])
                np.testing.assert_array_equal(g, outs[0][1])


def test_listing_everything_equals_listing_the_sensed(get_model, build, rng):
    """Agents and obstacles beyond d may be listed too: their factor is exactly 1."""
    sc = navsym.load_scenario("diamond")
    c = build(generate_controller(sc, prefix="nall"))
    for q in _configs(sc, rng, 50, spread=0.3):
        for i in range(sc.n_agents):
            sensed = controller_inputs(sc, q, i)
            every = dict(sensed)
            others = [j for j in range(sc.n_agents) if j != i]
            every["sa"] = q[others]
            every["so"] = np.array(sc.obstacles)
            every["cnt"] = np.array([sensed["cnt"][0], len(others), sc.n_obstacles])
            a, b = c(sensed), c(every)
            assert a[0] == b[0] == 0
            assert _rel(b[1], a[1]) <= 1e-15


# Float mode: relative error bound away from contact (every clearance >= d / 4).
FLOAT_RTOL = 1e-4


def _clearance(sc, q):
    r = [sc.R - np.linalg.norm(q, axis=1)]
    r += [np.linalg.norm(q[i] - q[j]) for i in range(sc.n_agents) for j in range(i)]
    r += [np.linalg.norm(q[i] - p) for i in range(sc.n_agents) for p in sc.obstacles]
    return min(np.min(np.atleast_1d(x)) for x in r)


@pytest.mark.parametrize("name", BUILTINS)
def test_float_controller_within_bound_away_from_contact(name, get_model, build, rng):
    sc = navsym.load_scenario(name)
    c = build(generate_controller(sc, precision="float", prefix="nf_" + re.sub(r"\W", "_", name)))
    qs = [q for q in _configs(sc, rng, 600, spread=0.25) if _clearance(sc, q) >= sc.d / 4]
    worst, calls = _compare_all_agents(c, get_model(sc), sc, qs)
    assert calls >= 500
    assert worst <= FLOAT_RTOL, f"{name}: float worst relative error {worst:.3e} over {calls} calls"
    # ... and it is really float: far from double accuracy.
    assert worst > 1e-9


def test_caller_scratch_matches_stack_scratch(build, rng):
    sc = navsym.load_scenario("diamond")
    a = build(generate_controller(sc, prefix="nstk"))
    gc = generate_controller(sc, prefix="ncall", scratch="caller")
    assert gc.work_size == gc.function.sz_w() > 0
    b = build(gc)
    for q in _configs(sc, rng, 30):
        for i in range(sc.n_agents):
            inp = controller_inputs(sc, q, i)
            ra, rb = a(inp), b(inp)
            assert ra[0] == rb[0] == 0
            np.testing.assert_array_equal(ra[1], rb[1])
            np.testing.assert_array_equal(ra[2], rb[2])
            assert b(inp, pass_work=False)[0] == -2  # work is required


def test_return_codes(build):
    sc = navsym.load_scenario("diamond")
    c = build(generate_controller(sc, prefix="nrc"))
    inp = controller_inputs(sc, sc.positions, 0)
    assert c(inp)[0] == 0
    for bad in ((3, 0, 0), (-1, 0, 0), (0, 4, 0), (0, 0, 8), (0, 0, -2)):
        assert c(inp, counts=bad)[0] == -1, bad
    # Exact contact with an obstacle (k = 2 > 1): beta_i = 0, the gradient is NaN.
    q = np.array(sc.positions)
    q[0] = sc.obstacles[1]
    assert c(controller_inputs(sc, q, 0))[0] == -3


def test_capacity_and_option_errors():
    sc = navsym.load_scenario("diamond")
    with pytest.raises(navsym.NavsymError, match="max_neighbours = 1 is too small"):
        generate_controller(sc, max_neighbours=1)
    for kw in (dict(precision="half"), dict(prefix="9lives"), dict(scratch="heap"),
               dict(constants="maybe"), dict(max_sensed_agents=-1)):
        with pytest.raises(navsym.NavsymError):
            generate_controller(sc, **kw)
    with pytest.raises(navsym.NavsymError, match="senses"):
        q = np.array(sc.positions)
        q[1] = q[0] + 0.01
        controller_inputs(sc, q, 0, max_sensed_agents=0)


def _nm(obj):
    out = subprocess.run(["nm", "-P", str(obj)], capture_output=True, text=True, check=True).stdout
    return [line.split()[:2] for line in out.splitlines() if line.strip()]


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm (binutils)")
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("constants", ["baked", "runtime"])
@pytest.mark.parametrize("scratch", ["stack", "caller"])
def test_strict_c99_libm_only_no_mutable_state(precision, constants, scratch, tmp_path):
    sc = navsym.load_scenario("diamond")
    gc = generate_controller(sc, precision=precision, constants=constants, scratch=scratch, prefix="nx")
    gc.write(tmp_path)
    obj = tmp_path / "nx.o"
    cmd = ["cc", *strict_flags(precision), "-O2", "-c", str(tmp_path / "nx.c"), "-o", str(obj)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    # The scenario tables header compiles cleanly too.
    main = tmp_path / "m.c"
    main.write_text('#include "nx_scenario.h"\nint main(void) { return (int)nx_sc_edges[0][0]; }\n')
    res = subprocess.run(["cc", *strict_flags(precision), "-I", str(tmp_path), "-c", str(main),
                          "-o", str(tmp_path / "m.o")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    syms = _nm(obj)
    defined = {name: kind for name, kind in syms if kind != "U"}
    undefined = {name for name, kind in syms if kind == "U"}
    # No writable data (d/D/b/B/C), one exported function, nothing but libm imported.
    assert not [n for n, k in defined.items() if k in "dDbBcCgGsS"], defined
    assert [n for n, k in defined.items() if k == "T"] == ["nx_u"]
    libm = {"exp", "sqrt", "pow", "log"} if precision == "double" else {"expf", "sqrtf", "powf", "logf"}
    assert undefined <= libm, undefined
    if precision == "float":
        src = gc.source
        assert "double" not in src
        assert not re.search(r"(?<![\w.])\d+\.\d*(?:[eE][+-]?\d+)?(?![\w.f])", src), "unsuffixed literal"


def test_operation_counts_add_up():
    f = controller_function(navsym.load_scenario("diamond"))
    c = operation_counts(f)
    assert c["total"] == f.n_instructions() == sum(v for k, v in c.items() if k != "total")
    assert c["other"] == 0 and c["exp"] == 1 and c["div"] > 0


HOSTILE_NAMES = (
    "*/ int injected = 1; /*",
    "line1\n#define NAVCTRL_DIM 99\nint injected2;",
    'quote " and \' and \\ backslash ??/',
    "non-ASCII: agent \u00e9\u4e2d\u2028 // end",
)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_hostile_names_never_reach_the_c_raw(precision, tmp_path):
    """Scenario and agent names are untrusted: the generated C must compile under -Wall -Wextra
    -Werror, declare nothing of theirs, and contain none of the raw text anywhere."""
    base = navsym.load_scenario("triangle")
    sc = base.replace(name=HOSTILE_NAMES[0] + HOSTILE_NAMES[1], notes=HOSTILE_NAMES[2],
                      agent_names=[HOSTILE_NAMES[1], HOSTILE_NAMES[2], HOSTILE_NAMES[3]])
    gc = generate_controller(sc, precision=precision)
    text = "\n".join(gc.files.values())
    for raw in HOSTILE_NAMES:
        for piece in (raw, "*/ int", "#define NAVCTRL_DIM 99", "injected2;", 'quote "', "\u00e9", "\u2028", "??/"):
            if piece in raw:
                assert piece not in text, piece
    assert all(ord(c) < 128 for c in text)
    gc.write(tmp_path)
    main_c = tmp_path / "main.c"
    main_c.write_text('#include "navctrl_scenario.h"\nint main(void) { return NAVCTRL_DIM == 2 ? 0 : 1; }\n')
    exe = tmp_path / "a.out"
    res = subprocess.run(["cc", *strict_flags(precision), str(main_c), str(tmp_path / "navctrl.c"), "-o",
                          str(exe), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert subprocess.run([str(exe)]).returncode == 0  # NAVCTRL_DIM was not redefined
    # after preprocessing (comments removed) no trace of the names' code remains
    pre = subprocess.run(["cc", "-E", "-P", str(tmp_path / "navctrl.c"), "-I", str(tmp_path)],
                         capture_output=True, text=True, check=True).stdout
    assert "injected" not in pre
    syms = subprocess.run(["nm", str(exe)], capture_output=True, text=True).stdout
    assert "injected" not in syms


def test_c_comment_text_sanitiser():
    from navsym.embedded import c_comment_text
    for raw in HOSTILE_NAMES:
        safe = c_comment_text(raw)
        assert "*/" not in safe and "/*" not in safe and "\n" not in safe and "#" not in safe
        assert '"' not in safe and "'" not in safe and "\\" not in safe and "?" not in safe
        assert all(ord(c) < 128 for c in safe)
    assert c_comment_text("triangle_k1.2") == "triangle_k1.2"  # ordinary names unchanged
    assert len(c_comment_text("x" * 500)) == 64
