"""Standalone per-agent controller C code: one generic function serving every agent.

The controller of agent i, u_i = -K grad_i phi_i, is built from the same SX
builders as the model (:mod:`navsym.potentials`), but on *symbolic* inputs: the
agent's own position, fixed-capacity slots for what it knows (graph neighbours
with their offsets, sensed agents, sensed obstacles) and counts saying how many
slots are filled.  CasADi differentiates it and its C generator writes the
straight-line kernel; navsym keeps only that kernel (no CasADi runtime, no
sparsity tables, no memory management), renames it under a prefix, turns it
into float arithmetic when asked, and wraps it in a small documented C API.

Inputs of agent i (what docs/maths.md lets it use):

* ``q``           its position, (n,);
* neighbour slots one per stored edge incident to i, with the neighbour's
                  position q_l and the offset o such that the edge label is
                  ||q_i - q_l - o||^2: o = c_il for an edge (i, l), o = -c_li for
                  an edge (l, i) (the direction only sets the sign);
* agent slots     positions of the other agents it senses (closer than d);
* obstacle slots  positions of the obstacles it senses (closer than d);
* the workspace radius R, d, k, K and lambda, baked into the code or passed at
  run time (``constants="runtime"``).

A slot at or beyond its count contributes exactly nothing: its term is selected
away (``if_else`` on the count) to exactly 0 in gamma_di and exactly 1 in
beta_i, and its inputs are selected away too, so even NaN there cannot leak into
the result.  Listing an agent or obstacle beyond d is harmless: the proximity
function is exactly 1 there, as in the model.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Literal

import casadi as ca
import numpy as np

from .errors import NavsymError
from .kernel import agent_terms
from .scenario import Scenario

__all__ = [
    "GeneratedController", "generate_controller", "controller_function", "controller_inputs",
    "operation_counts", "CController", "load_controller", "strict_flags", "Footprint",
    "arm_footprint",
]

Precision = Literal["double", "float"]
Constants = Literal["baked", "runtime"]
Scratch = Literal["stack", "caller"]

_PREFIX_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,30}$")
# math.h functions CasADi may emit, and their float versions.
_MATH_FUNCS = ("exp", "log", "sqrt", "pow", "fabs", "sin", "cos", "tan", "asin", "acos", "atan",
               "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "floor", "ceil", "fmod",
               "fmin", "fmax", "erf", "copysign", "log1p", "expm1", "hypot")
_MATH_RE = re.compile(r"\b(" + "|".join(_MATH_FUNCS) + r")\(")
# A C floating literal as CasADi prints it (1., 2.5e-01, 1.0000000000000001e-01).
_FLOAT_LIT_RE = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?)(?![\w.])")


# -- the symbolic controller ----------------------------------------------------------------
def _capacities(sc: Scenario, max_neighbours: int | None, max_sensed_agents: int | None,
                max_sensed_obstacles: int | None) -> tuple[int, int, int]:
    slots = [sum(1 for a, b, _ in sc.edges if i in (a, b)) for i in range(sc.n_agents)]
    need_nb = max(slots) if slots else 0
    caps = []
    for name, value, default, need in (
        ("max_neighbours", max_neighbours, need_nb, need_nb),
        ("max_sensed_agents", max_sensed_agents, sc.n_agents - 1, 0),
        ("max_sensed_obstacles", max_sensed_obstacles, sc.n_obstacles, 0),
    ):
        v = default if value is None else value
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise NavsymError(f"{name} must be a non-negative integer, got {v!r}")
        if v < need:
            raise NavsymError(
                f"{name} = {v} is too small for scenario {sc.name!r}: an agent has {need} "
                "incident edges (one neighbour slot per edge)"
            )
        caps.append(int(v))
    return caps[0], caps[1], caps[2]


def _param_names(sc: Scenario) -> tuple[str, ...]:
    # With the default lambda = (1 + d^4)/d^4 the model uses a cancellation-free form that
    # needs only d; lambda is then implied by d and is not an input.
    return ("R", "d", "k", "K") if sc.lam_is_default else ("R", "d", "k", "K", "lam")


def controller_function(
    scenario: Scenario,
    max_neighbours: int | None = None,
    max_sensed_agents: int | None = None,
    max_sensed_obstacles: int | None = None,
    constants: Constants = "baked",
) -> ca.Function:
    """The generic per-agent controller as an SX ``casadi.Function``.

    Parameters
    ----------
    scenario : Scenario
        Supplies n, and (``constants="baked"``) R, d, k, K, lambda.
    max_neighbours, max_sensed_agents, max_sensed_obstacles : int, optional
        Slot capacities M, A, B (defaults: the largest number of edges at one agent,
        N - 1, s).
    constants : {"baked", "runtime"}
        Bake R, d, k, K, lambda in as numbers, or take them as the input ``par``.

    Returns
    -------
    casadi.Function
        ``ctrl(q[n], nb[M*n], off[M*n], sa[A*n], so[B*n], cnt[3] [, par]) -> (u[n], g[n])``:
        slot arrays row-major (slot, coordinate); ``cnt`` = (neighbours, sensed agents,
        sensed obstacles) in use; ``par`` = (R, d, k, K[, lambda]); ``g`` = grad_i phi_i,
        ``u`` = -K g.

    Example
    -------
    >>> import navsym
    >>> f = controller_function(navsym.load_scenario("diamond"))
    >>> f.name_in()[:3]
    ['q', 'nb', 'off']
    """
    sc = scenario
    M, A, B = _capacities(sc, max_neighbours, max_sensed_agents, max_sensed_obstacles)
    n = sc.dim
    q = ca.SX.sym("q", n)
    nb, off = ca.SX.sym("nb", M * n), ca.SX.sym("off", M * n)
    sa, so = ca.SX.sym("sa", A * n), ca.SX.sym("so", B * n)
    cnt = ca.SX.sym("cnt", 3)
    ins, names = [q, nb, off, sa, so, cnt], ["q", "nb", "off", "sa", "so", "cnt"]
    if constants == "baked":
        env = SimpleNamespace(R=sc.R, d=sc.d, lam=sc.lam, lam_is_default=sc.lam_is_default)
        k, K = sc.k, sc.K
    elif constants == "runtime":
        par = ca.SX.sym("par", len(_param_names(sc)))
        ins.append(par)
        names.append("par")
        lam = par[4] if not sc.lam_is_default else None
        env = SimpleNamespace(R=par[0], d=par[1], lam=lam, lam_is_default=sc.lam_is_default)
        k, K = par[2], par[3]
    else:
        raise NavsymError(f"constants must be 'baked' or 'runtime', got {constants!r}")

    # The one definition of the per-agent terms, shared with the sparse model's kernel.
    t = agent_terms(q, nb, off, sa, so, (cnt[0], cnt[1], cnt[2]), env, k, K, M, A, B, with_own=False)
    u, g = t["u"], t["g"]
    return ca.Function("ctrl", ins, [u, g], names, ["u", "g"], {"cse": True})


def controller_inputs(
    scenario: Scenario,
    q: np.ndarray,
    i: int,
    max_neighbours: int | None = None,
    max_sensed_agents: int | None = None,
    max_sensed_obstacles: int | None = None,
    fill: float = 0.0,
) -> dict[str, np.ndarray]:
    """What agent ``i`` knows at configuration ``q``, packed into the controller's slots.

    Neighbour slots follow the order of ``scenario.edges`` (one per incident edge, offset
    signed by direction); agents and obstacles closer than d are listed in index order
    (the model's order of the factors of beta_i).  Unused slots hold ``fill``.

    Parameters
    ----------
    scenario : Scenario
    q : ndarray, shape (N, n)
        All positions (only what agent i may use is read).
    i : int
        The agent, 0-based.
    max_neighbours, max_sensed_agents, max_sensed_obstacles : int, optional
        Slot capacities, as for :func:`controller_function`.
    fill : float
        Value written into unused slots (they must not matter: tests use NaN).

    Returns
    -------
    dict
        ``q`` (n,), ``nb`` (M, n), ``off`` (M, n), ``sa`` (A, n), ``so`` (B, n) and
        ``cnt`` (3,) = (neighbours, sensed agents, sensed obstacles) as integers.

    Raises
    ------
    NavsymError
        If agent i senses more agents or obstacles than the capacities allow.
    """
    sc = scenario
    M, A, B = _capacities(sc, max_neighbours, max_sensed_agents, max_sensed_obstacles)
    Q = np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim)
    n = sc.dim
    nb, off = np.full((M, n), fill), np.full((M, n), fill)
    m = 0
    for a, b, c in sc.edges:
        if a == i:
            nb[m], off[m], m = Q[b], c, m + 1
        elif b == i:
            nb[m], off[m], m = Q[a], -np.asarray(c), m + 1
    d2 = sc.d * sc.d
    agents = [j for j in range(sc.n_agents) if j != i and _dist2(Q[i], Q[j]) < d2]
    obst = [t for t in range(sc.n_obstacles) if _dist2(Q[i], sc.obstacles[t]) < d2]
    if len(agents) > A or len(obst) > B:
        raise NavsymError(
            f"agent {sc.agent_names[i]} senses {len(agents)} agents and {len(obst)} obstacles; "
            f"the capacities are {A} and {B}"
        )
    sa, so = np.full((A, n), fill), np.full((B, n), fill)
    sa[:len(agents)] = Q[agents]
    so[:len(obst)] = sc.obstacles[obst]
    return {"q": Q[i].copy(), "nb": nb, "off": off, "sa": sa, "so": so,
            "cnt": np.array([m, len(agents), len(obst)])}


def _dist2(a: np.ndarray, b: np.ndarray) -> float:
    # The same arithmetic as the generated proximity test: sum of squared differences.
    e = a - b
    return float(np.dot(e, e))


def operation_counts(f: ca.Function) -> dict[str, int]:
    """Count the SX instructions of ``f`` by kind (CasADi's own instruction list).

    Returns
    -------
    dict
        ``total`` and one entry per operation class: ``add_sub_mul`` (add, sub, mul, neg,
        square, ...), ``div``, ``sqrt``, ``exp``, ``log``, ``pow``, ``compare_select``
        (comparisons, logic, if_else_zero), ``const``, ``input``, ``output``, ``other``.
    """
    classes = {
        "add_sub_mul": (ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_NEG, ca.OP_SQ, ca.OP_TWICE,
                        ca.OP_FABS, ca.OP_SIGN, ca.OP_FMIN, ca.OP_FMAX, ca.OP_ASSIGN),
        "div": (ca.OP_DIV, ca.OP_INV),
        "sqrt": (ca.OP_SQRT,),
        "exp": (ca.OP_EXP,),
        "log": (ca.OP_LOG,),
        "pow": (ca.OP_POW, ca.OP_CONSTPOW),
        "compare_select": (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND,
                           ca.OP_OR, ca.OP_IF_ELSE_ZERO),
        "const": (ca.OP_CONST,),
        "input": (ca.OP_INPUT,),
        "output": (ca.OP_OUTPUT,),
    }
    lookup = {op: name for name, ops in classes.items() for op in ops}
    out = {name: 0 for name in classes} | {"other": 0}
    for k in range(f.n_instructions()):
        out[lookup.get(f.instruction_id(k), "other")] += 1
    out["total"] = f.n_instructions()
    return out


# -- C generation ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class GeneratedController:
    """The generated C of one scenario's per-agent controller.

    Attributes
    ----------
    prefix : str
        C identifier prefix (files ``<prefix>.h``, ``<prefix>.c``, ``<prefix>_scenario.h``).
    precision : {"double", "float"}
    constants : {"baked", "runtime"}
    scratch : {"stack", "caller"}
    dim, max_neighbours, max_sensed_agents, max_sensed_obstacles : int
    work_size : int
        Reals of scratch memory the kernel needs (0 for ``scratch="stack"``).
    param_names : tuple of str
        Order of the ``params`` array (``constants="runtime"``), else empty.
    function : casadi.Function
        The SX function the kernel was generated from (see :func:`controller_function`).
    files : dict of str -> str
        File name -> contents.
    """

    prefix: str
    precision: Precision
    constants: Constants
    scratch: Scratch
    dim: int
    max_neighbours: int
    max_sensed_agents: int
    max_sensed_obstacles: int
    work_size: int
    param_names: tuple[str, ...]
    function: ca.Function
    files: dict[str, str]

    @property
    def header(self) -> str:
        return self.files[f"{self.prefix}.h"]

    @property
    def source(self) -> str:
        return self.files[f"{self.prefix}.c"]

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write every file into ``out_dir`` (created if needed); return the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, text in self.files.items():
            path = out / name
            path.write_text(text)
            paths.append(path)
        return paths


def generate_controller(
    scenario: Scenario,
    precision: Precision = "double",
    max_neighbours: int | None = None,
    max_sensed_agents: int | None = None,
    max_sensed_obstacles: int | None = None,
    prefix: str = "navctrl",
    constants: Constants = "baked",
    scratch: Scratch = "stack",
    scenario_arg: str | None = None,
) -> GeneratedController:
    """Generate the standalone C99 per-agent controller of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    precision : {"double", "float"}
        Arithmetic of the generated code; float uses float literals and float math
        functions throughout (clean under ``-Wdouble-promotion -Wfloat-conversion``).
    max_neighbours, max_sensed_agents, max_sensed_obstacles : int, optional
        Slot capacities (defaults: the most edges at one agent, N - 1, s).
    prefix : str
        Prefix of every C identifier and file name (a C identifier, at most 31 chars).
    constants : {"baked", "runtime"}
        R, d, k, K, lambda as compile-time numbers, or a ``params`` argument.
    scratch : {"stack", "caller"}
        Kernel temporaries as C locals (registers and stack), or in a work array of
        ``<PREFIX>_WORK_SIZE`` reals that the caller provides (e.g. a static buffer when
        the stack is small).
    scenario_arg : str, optional
        How ``navsym codegen`` was given the scenario (a built-in name or a TOML path), for the
        header's "regenerate with" command (default: the scenario's name).  The command names it,
        ``--k`` and every option, so running it reproduces the files exactly.

    Returns
    -------
    GeneratedController
        Use ``.write(dir)`` to write ``<prefix>.h``, ``<prefix>.c``, ``<prefix>_scenario.h``.

    Raises
    ------
    NavsymError
        For a bad option value or capacities too small for the scenario.

    Example
    -------
    >>> import navsym
    >>> gc = navsym.generate_controller(navsym.load_scenario("diamond"), precision="float")
    >>> sorted(gc.files)
    ['navctrl.c', 'navctrl.h', 'navctrl_scenario.h']
    """
    if not isinstance(scenario, Scenario):
        raise NavsymError(f"generate_controller needs a Scenario, got {type(scenario).__name__}")
    if precision not in ("double", "float"):
        raise NavsymError(f"precision must be 'double' or 'float', got {precision!r}")
    if scratch not in ("stack", "caller"):
        raise NavsymError(f"scratch must be 'stack' or 'caller', got {scratch!r}")
    if not isinstance(prefix, str) or not _PREFIX_RE.match(prefix):
        raise NavsymError(f"prefix must be a C identifier of at most 31 characters, got {prefix!r}")
    f = controller_function(scenario, max_neighbours, max_sensed_agents, max_sensed_obstacles,
                            constants)
    M, A, B = _capacities(scenario, max_neighbours, max_sensed_agents, max_sensed_obstacles)
    kernel, work = _kernel_source(f, prefix, precision, scratch)
    params = _param_names(scenario) if constants == "runtime" else ()
    gc = dict(prefix=prefix, precision=precision, constants=constants, scratch=scratch,
              dim=scenario.dim, max_neighbours=M, max_sensed_agents=A, max_sensed_obstacles=B,
              work_size=work, param_names=params)
    regenerate = regenerate_command(scenario_arg if scenario_arg is not None else scenario.name, scenario.k,
                                    precision=precision, prefix=prefix, max_neighbours=M, max_sensed_agents=A,
                                    max_sensed_obstacles=B, constants=constants, scratch=scratch)
    files = {
        f"{prefix}.h": _header(scenario, f, regenerate=regenerate, **gc),
        f"{prefix}.c": _source(kernel, **gc),
        f"{prefix}_scenario.h": _scenario_header(scenario, prefix, precision),
    }
    return GeneratedController(function=f, files=files, **gc)


def _kernel_source(f: ca.Function, prefix: str, precision: Precision,
                   scratch: Scratch) -> tuple[str, int]:
    """CasADi's C for ``f``, reduced to the static kernel and its helpers."""
    opts = {"with_header": False, "with_mem": False, "with_export": False, "mex": False,
            "main": False, "casadi_real": precision, "casadi_int": "int",
            "avoid_stack": scratch == "caller", "indent": 2}
    cg = ca.CodeGenerator(f"{prefix}_kernel.c", opts)
    cg.add(f)
    text = cg.dump()
    m = re.search(r"^static int casadi_f0\(.*?^}\n", text, re.S | re.M)
    if m is None:
        raise NavsymError("unexpected CasADi output: no kernel casadi_f0 found")
    body = m.group(0)
    helpers = []
    for h in sorted(set(re.findall(r"\bcasadi_(?!f0\b|real\b|int\b)(\w+)\(", body))):
        # CasADi writes some helpers on one line, others over several.
        hm = re.search(rf"^casadi_real casadi_{h}\([^\n]*\}}\n|^casadi_real casadi_{h}\(.*?^}}\n",
                       text, re.S | re.M)
        if hm is None:
            raise NavsymError(f"unexpected CasADi output: helper casadi_{h} not found")
        helpers.append("static " + hm.group(0))
    code = "\n".join(helpers + [body])
    code = code.replace("casadi_f0", f"{prefix}_kernel")
    code = re.sub(r"\bcasadi_real\b", f"{prefix}_real", code)
    code = re.sub(r"\bcasadi_int\b", "int", code)
    code = re.sub(r"\bcasadi_(\w+)\(", rf"{prefix}_\1(", code)
    if precision == "float":
        code = _MATH_RE.sub(lambda mm: mm.group(1) + "f(", code)
        code = _FLOAT_LIT_RE.sub(lambda mm: mm.group(1) + "f", code)
    # CasADi passes an unused integer work array and memory index; keep the signature
    # private and silence the unused parameters explicitly.
    code = code.replace(
        f"static int {prefix}_kernel(const {prefix}_real** arg, {prefix}_real** res, int* iw, "
        f"{prefix}_real* w, int mem) {{\n",
        f"static int {prefix}_kernel(const {prefix}_real** arg, {prefix}_real** res, int* iw, "
        f"{prefix}_real* w, int mem) {{\n  (void)iw; (void)w; (void)mem;\n",
    )
    return code, int(f.sz_w()) if scratch == "caller" else 0


# -- templates and untrusted text --------------------------------------------------------------
class _Safe(str):
    """Text cleared for C: navsym's own tokens, numbers it formatted, or sanitised user text."""


_UNSAFE_C_CHARS = re.compile(r"[^A-Za-z0-9 _.,:;+=()\[\]-]")
_MAX_NAMES_LISTED = 16


def c_comment_text(text: str, limit: int = 64) -> str:
    """A form of untrusted text (a scenario or agent name) that is safe inside a C comment.

    Every character outside ``A-Z a-z 0-9 space _ . , : ; + = ( ) [ ] -`` becomes ``_`` (so no
    ``*/``, ``/*``, newline, ``#``, quote, backslash, ``?`` (trigraphs) or non-ASCII character
    survives), and text longer than ``limit`` is cut with ``...``.

    Example
    -------
    >>> c_comment_text('*/ int injected = 1; /*')
    '__ int injected = 1; __'
    """
    t = _UNSAFE_C_CHARS.sub("_", str(text))
    if len(t) > limit:
        t = t[:limit - 3] + "..."
    return _Safe(t)


def _finalize(value):
    import jinja2

    if isinstance(value, jinja2.Undefined):
        return value  # StrictUndefined raises when printed
    # Every value a template prints must be cleared: numbers, or _Safe text.  A plain str
    # here is a bug (it could carry a scenario's name raw into the C).
    if isinstance(value, bool) or not isinstance(value, (int, float, _Safe)):
        raise NavsymError(f"internal error: uncleared value {type(value).__name__} in a C template")
    return value


@functools.lru_cache(maxsize=1)
def _environment():
    from .extras import require

    jinja2 = require("jinja2", "embedded", "navsym codegen")

    return jinja2.Environment(loader=jinja2.PackageLoader("navsym", "templates"), autoescape=False,
                              keep_trailing_newline=True, undefined=jinja2.StrictUndefined,
                              finalize=_finalize)


def _render(template: str, context: dict, **values) -> str:
    return _environment().get_template(template).render(**context, **values)


def _common_context(prefix: str, constants: str, scratch: str, param_names: tuple[str, ...]) -> dict:
    runtime = constants == "runtime"
    return {"prefix": _Safe(prefix), "P": _Safe(_macros(prefix)), "runtime": runtime,
            "scratch": _Safe(scratch), "param_list": _Safe(", ".join(param_names)),
            "n_params": len(param_names), "has_lam": "lam" in param_names, "lbrace": _Safe("{"),
            "work_arg": _Safe("work" if scratch == "caller" else "0")}


def _macros(prefix: str) -> str:
    return prefix.upper()


_COMMAND_OK = re.compile(r"[A-Za-z0-9 _.,:;+=()\[\]/'@%~-]*")


def regenerate_command(scenario_arg: str, k: float, **options: Any) -> _Safe:
    """The ``navsym codegen`` command (without ``--out``) that writes these files again, as C comment text.

    The scenario argument, ``--k`` (the shortest repr that reads back to the same double) and every
    option, shell-quoted.  A scenario path a C comment cannot hold literally (``*/``, ``/*``, ``??``,
    a newline, a backslash, non-ASCII) is replaced by ``SCENARIO`` and the header says so.
    """
    import shlex

    argv = ["navsym", "codegen", str(scenario_arg), "--k", repr(float(k))]
    for name, value in options.items():
        argv += ["--" + name.replace("_", "-"), str(value)]
    text = shlex.join(argv)
    if not _COMMAND_OK.fullmatch(text) or "*/" in text or "/*" in text or "??" in text:
        argv[2] = "SCENARIO"
        text = shlex.join(argv) + " (SCENARIO: the scenario file, whose path a C comment cannot show)"
    return _Safe(text)


def _header(sc: Scenario, f: ca.Function, *, regenerate: str, prefix: str, precision: str, constants: str,
            scratch: str, dim: int, max_neighbours: int, max_sensed_agents: int,
            max_sensed_obstacles: int, work_size: int, param_names: tuple[str, ...]) -> str:
    counts = operation_counts(f)
    consts = (f"R = {sc.R!r}, d = {sc.d!r}, k = {sc.k!r}, K = {sc.K!r}, "
              f"lambda = {sc.lam!r}{' (default (1+d^4)/d^4)' if sc.lam_is_default else ''}")
    return _render("controller.h.j2", _common_context(prefix, constants, scratch, param_names),
                   scenario_name=c_comment_text(sc.name), content_hash=_Safe(sc.content_hash()[:16]),
                   casadi_version=c_comment_text(ca.__version__), precision=_Safe(precision),
                   constants=_Safe(constants), dim=dim, max_neighbours=max_neighbours,
                   max_sensed_agents=max_sensed_agents, max_sensed_obstacles=max_sensed_obstacles,
                   work_size=work_size, counts=counts, consts=_Safe(consts), regenerate=regenerate)


def _source(kernel: str, *, prefix: str, precision: str, constants: str, scratch: str, dim: int,
            max_neighbours: int, max_sensed_agents: int, max_sensed_obstacles: int,
            work_size: int, param_names: tuple[str, ...]) -> str:
    # The kernel is CasADi's generated C (no scenario text reaches it).
    return _render("controller.c.j2", _common_context(prefix, constants, scratch, param_names),
                   kernel=_Safe(kernel))


def _c_num(x: float, precision: str) -> str:
    s = repr(float(x))
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + ("f" if precision == "float" else "")


def _scenario_header(sc: Scenario, prefix: str, precision: str) -> str:
    """The scenario's data as C tables, for firmware set-up and the example loop."""
    n = sc.dim

    def rows(a: np.ndarray) -> _Safe:
        if len(a) == 0:
            return _Safe("  {" + ", ".join(["0"] * n) + "}  /* none: one placeholder row */")
        return _Safe(",\n".join("  {" + ", ".join(_c_num(v, precision) for v in row) + "}" for row in a))

    edges = sc.edges
    pairs = ",\n".join(f"  {{{int(i)}, {int(j)}}}" for i, j, _ in edges) or "  {0, 0}  /* none */"
    offs = np.array([c for _, _, c in edges]).reshape(len(edges), n)
    names = [c_comment_text(nm, 24) for nm in sc.agent_names[:_MAX_NAMES_LISTED]]
    listed = ", ".join(names) + (f", ... ({sc.n_agents} agents)" if sc.n_agents > _MAX_NAMES_LISTED else "")
    return _render("scenario.h.j2", {"prefix": _Safe(prefix), "P": _Safe(_macros(prefix))},
                   scenario_name=c_comment_text(sc.name), agent_names=_Safe(listed),
                   n_agents=sc.n_agents, n_edges=len(edges), n_obstacles=sc.n_obstacles, n=n,
                   R=_Safe(_c_num(sc.R, precision)), d=_Safe(_c_num(sc.d, precision)),
                   k=_Safe(_c_num(sc.k, precision)), K=_Safe(_c_num(sc.K, precision)),
                   lam=_Safe(_c_num(sc.lam, precision)), positions=rows(sc.positions), pairs=_Safe(pairs),
                   offsets=rows(offs), obstacles=rows(sc.obstacles))


# -- compiling and calling the generated C from Python (tests, benchmarks) -------------------
STRICT_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")
FLOAT_FLAGS = ("-Wdouble-promotion", "-Wfloat-conversion")


def strict_flags(precision: Precision) -> list[str]:
    """The warning flags the generated code is clean under (float adds promotion checks)."""
    return list(STRICT_FLAGS) + (list(FLOAT_FLAGS) if precision == "float" else [])


class CController:
    """The generated controller compiled into a shared library and called through ctypes.

    Use :func:`load_controller`.  Calling it costs microseconds of ctypes overhead; it is
    meant for checking the C against the model, not for speed.
    """

    def __init__(self, gc: GeneratedController, library: Path):
        import ctypes

        self.gc = gc
        self.library = Path(library)
        self._lib = ctypes.CDLL(str(self.library))
        self._ct = ctypes.c_float if gc.precision == "float" else ctypes.c_double
        self._np = np.float32 if gc.precision == "float" else np.float64
        ptr = ctypes.POINTER(self._ct)
        fn = getattr(self._lib, f"{gc.prefix}_u")
        argtypes = [ptr, ctypes.c_int, ptr, ptr, ctypes.c_int, ptr, ctypes.c_int, ptr]
        if gc.constants == "runtime":
            argtypes.append(ptr)
        fn.argtypes = argtypes + [ptr, ptr, ptr]
        fn.restype = ctypes.c_int
        self._fn = fn
        self._ptr = ptr

    def _p(self, a: np.ndarray | None):
        if a is None:
            return None
        return a.ctypes.data_as(self._ptr)

    def __call__(self, inputs: dict[str, np.ndarray], params: np.ndarray | None = None,
                 counts: tuple[int, int, int] | None = None,
                 pass_work: bool = True) -> tuple[int, np.ndarray, np.ndarray]:
        """Call ``<prefix>_u`` on the slots of :func:`controller_inputs`.

        ``counts`` overrides ``inputs["cnt"]``; ``pass_work=False`` passes work = NULL.

        Returns
        -------
        (int, ndarray, ndarray)
            The return code, u (n,) and grad (n,), as float64 arrays.
        """
        conv = {k: np.ascontiguousarray(inputs[k], dtype=self._np) for k in ("q", "nb", "off", "sa", "so")}
        c = inputs["cnt"] if counts is None else counts
        u = np.zeros(self.gc.dim, dtype=self._np)
        g = np.zeros(self.gc.dim, dtype=self._np)
        args = [self._p(conv["q"]), int(c[0]), self._p(conv["nb"]), self._p(conv["off"]),
                int(c[1]), self._p(conv["sa"]), int(c[2]), self._p(conv["so"])]
        if self.gc.constants == "runtime":
            par = np.ascontiguousarray(params, dtype=self._np)
            args.append(self._p(par))
        work = None
        if self.gc.work_size and pass_work:
            work = np.zeros(self.gc.work_size, dtype=self._np)
        rc = self._fn(*args, self._p(u), self._p(g), self._p(work))
        return rc, u.astype(float), g.astype(float)


def load_controller(gc: GeneratedController, workdir: str | Path, cc: str = "cc",
                    opt: str = "-O2") -> CController:
    """Write ``gc`` into ``workdir``, compile it with the strict flags and load it.

    Raises
    ------
    BuildError
        If the compiler fails or warns (the flags include ``-Werror``).
    """
    import subprocess

    from .errors import BuildError

    work = Path(workdir)
    gc.write(work)
    lib = work / f"lib{gc.prefix}.so"
    cmd = [cc, *strict_flags(gc.precision), opt, "-fPIC", "-shared",
           str(work / f"{gc.prefix}.c"), "-o", str(lib), "-lm"]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise BuildError(f"compiling the generated controller failed: {' '.join(cmd)}",
                         stderr=out.stderr, source=str(work / f"{gc.prefix}.c"))
    return CController(gc, lib)


CORTEX_M4F_FLAGS = ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb", "-Os")


@dataclasses.dataclass(frozen=True)
class Footprint:
    """Code size and stack of the controller object built for a Cortex-M4F.

    Attributes
    ----------
    text, data, bss : int
        Section sizes in bytes (``arm-none-eabi-size``).
    stack : dict of str -> int
        Bytes of stack per function (``-fstack-usage``; each function's own frame).
    stack_worst : int
        ``<prefix>_u``'s frame plus the kernel's (the deepest call chain; libm not included).
    undefined : tuple of str
        Symbols the object needs from elsewhere (libm, and any compiler runtime routines:
        for a float build, no ``__aeabi_d*`` double routines may appear).
    """

    text: int
    data: int
    bss: int
    stack: dict[str, int]
    stack_worst: int
    undefined: tuple[str, ...]


def arm_footprint(gc: GeneratedController, workdir: str | Path,
                  cc: str = "arm-none-eabi-gcc") -> Footprint:
    """Cross-compile ``gc`` for a Cortex-M4F (``-Os``, hard float) and measure it.

    Raises
    ------
    BuildError
        If the cross-compiler fails (strict warnings are errors).
    """
    import shutil
    import subprocess

    from .errors import BuildError

    work = Path(workdir)
    gc.write(work)
    obj = work / f"{gc.prefix}.arm.o"
    cmd = [cc, *strict_flags(gc.precision), *CORTEX_M4F_FLAGS, "-fstack-usage", "-c",
           str(work / f"{gc.prefix}.c"), "-o", str(obj)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=work)
    if out.returncode != 0:
        raise BuildError(f"cross-compiling the controller failed: {' '.join(cmd)}", stderr=out.stderr)
    prefix = cc[: -len("gcc")] if cc.endswith("gcc") else "arm-none-eabi-"
    size = subprocess.run([prefix + "size", str(obj)], capture_output=True, text=True, check=True)
    text, data, bss = (int(x) for x in size.stdout.splitlines()[1].split()[:3])
    stack = {}
    su = obj.with_suffix(".su")
    for line in su.read_text().splitlines():
        # "navctrl.c:12:13:navctrl_kernel\t136\tstatic"
        where, nbytes, _kind = line.split("\t")
        stack[where.rsplit(":", 1)[-1]] = int(nbytes)
    nm = shutil.which(prefix + "nm") or "nm"
    syms = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True, check=True).stdout
    undefined = tuple(sorted(line.split()[-1] for line in syms.splitlines() if line.strip()))
    worst = stack.get(f"{gc.prefix}_u", 0) + stack.get(f"{gc.prefix}_kernel", 0)
    return Footprint(text, data, bss, stack, worst, undefined)
