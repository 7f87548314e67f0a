"""Scenarios: a frozen, validated description of one formation problem.

A scenario holds everything `docs/maths.md` needs: the agents and their initial
positions, the dimension n, the directed formation edges with offsets c_ij,
the point obstacles, the workspace radius R, the sensing radius d, the tuning
parameter k, the gain K and lambda.  All validation happens here, once; every
problem raises :class:`~navsym.errors.ScenarioError` naming the field and the
bad value.

TOML format (agent indices in Python are 0-based; in TOML edges name agents)::

    name = "triangle"
    dim = 2
    R = 1.0
    d = 0.2
    k = 2.0
    K = 1.0
    # lam = 1250.0001            optional, default (1 + d^4) / d^4
    # allow_inconsistent_offsets = false
    obstacles = [[0.1, 0.0]]     # optional
    notes = '''free text: where the numbers come from'''

    [[agents]]
    name = "1"                   # optional, default "1", "2", ...
    position = [0.0, 0.3]

    [[edges]]
    from = "1"
    to = "2"
    offset = [0.1, 0.17]         # the label is ||q_from - q_to - offset||^2

Hostile input.  A scenario file is untrusted.  It is read as bytes (at most
:data:`MAX_FILE_BYTES`; FIFOs, devices and directories are refused without
opening them for a blocking read), decoded as UTF-8 (an error names the file and
the byte offset) and parsed as TOML (syntax errors name the file).  Every field's
type is checked before use: numbers must be TOML integers or floats (booleans and
strings are refused, never converted), finite, and inside the range below; names
and notes are strings (any characters, printed and serialised escaped, see
:mod:`navsym.textsafe`).

Dynamic range (why: phi = gamma_d exp(-beta^(1/k)) must stay representable in
double precision, whose normal range is about 1e-308 .. 1e308):

* lengths: R and d in [1e-30, 1e30] (:data:`LENGTH_RANGE`); every coordinate and
  offset component at most 1e30 in magnitude.  The proximity function forms the
  fourth powers z^2 = (r^2 - d^2)^2 and d^4 (in lambda = (1 + d^4)/d^4, eq. 5):
  d^4 overflows for d > ~1.2e77 and underflows to 0 for d < ~1.5e-81 (lambda then
  divides by zero), d^2 in w = r^2/d^2 underflows for d < ~1.5e-154.  With lengths
  within 1e+-30 these fourth powers stay within 1e+-120 (and lambda <= 1 + 1e120),
  leaving a margin of 10^188 for the products over agents and obstacles that make
  beta.  What can still fall outside (beta of many tiny factors underflowing, an
  overflowing gradient) is detected by the model and raised as
  :class:`~navsym.errors.NumericalRangeError` naming the quantity, never as a contact.
* k in [1e-6, 1e300] (:data:`K_RANGE`): 1/k and 1/k - 1 are exponents; below 1e-6,
  beta^(1/k) underflows to 0 for every beta < 1 - 7e-4 (phi stops seeing obstacles)
  and a subnormal k makes 1/k infinite; up to 1e300, 1/k stays a normal double (the
  paper's counterexamples need k ~ 1e15 and more).
* K in [1e-100, 1e100] (:data:`GAIN_RANGE`): u = -K grad_i phi_i must not overflow
  for gradients up to ~1e200, nor vanish below the smallest double.
* lam in (0, (1 + d^4)/d^4] (larger values make beta_it negative).
* sizes: at most :data:`MAX_AGENTS` agents and :data:`MAX_OBSTACLES` obstacles (above 12
  agents the model is the sparse per-agent kernel, linear in N; validation is O(N log N + E):
  exact duplicate detection by hashing, the formation from a spanning forest refined by sparse
  least squares, pair checks with a k-d tree).

Tolerances are relative to the scenario's own length scale: a formation at scale
1e-20 whose relative geometry is fine loads, exactly like the same formation at scale 1.
"""

from __future__ import annotations

import difflib
import errno
import hashlib
import json
import math
import os
import stat
import tomllib
import unicodedata
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError
from .textsafe import one_line

__all__ = [
    "Scenario", "load_scenario", "builtin_scenarios", "default_lambda",
    "MAX_FILE_BYTES", "MAX_AGENTS", "MAX_OBSTACLES", "LENGTH_RANGE", "K_RANGE", "GAIN_RANGE",
]

#: Largest scenario file read (bytes); a bigger file is refused before it is parsed.
MAX_FILE_BYTES = 64 << 20  # 64 MiB: a 10^5-agent formation is about 17 MB of TOML
#: Most agents and obstacles a scenario may have (see the module docstring).
MAX_AGENTS = 100_000
MAX_OBSTACLES = 4096
#: Allowed ranges of R and d, of k and of K (see the module docstring for why).
LENGTH_RANGE = (1e-30, 1e30)
K_RANGE = (1e-6, 1e300)
GAIN_RANGE = (1e-100, 1e100)

_TOP_REQUIRED = ("name", "dim", "R", "d", "k", "K", "agents")
_TOP_OPTIONAL = ("lam", "notes", "obstacles", "edges", "allow_inconsistent_offsets")
_AGENT_KEYS = ("name", "position")
_EDGE_KEYS = ("from", "to", "offset")

# Relative tolerance below which the least-squares minimum of gamma_d counts as zero.
_CONSISTENCY_RTOL = 1e-9


def default_lambda(d: float) -> float:
    """lambda = (1 + d^4) / d^4, eq. (5): the value that makes beta_it vanish at r = 0.

    Parameters
    ----------
    d : float
        The sensing radius.

    Examples
    --------
    >>> default_lambda(1.0)
    2.0
    """
    return (1.0 + d**4) / d**4


def _suggest(key: str, valid: Iterable[str]) -> str:
    close = difflib.get_close_matches(key[:100], list(valid), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else f"; valid keys: {', '.join(valid)}"


def _check_keys(table: dict, required: Sequence[str], optional: Sequence[str], where: str) -> None:
    valid = tuple(required) + tuple(optional)
    for key in table:
        if key not in valid:
            shown = one_line(key, 40)
            field = f"{where}.{shown}" if where else shown
            raise ScenarioError(field, f"unknown key '{shown}'{_suggest(key, valid)}")
    for key in required:
        if key not in table:
            field = f"{where}.{key}" if where else key
            raise ScenarioError(field, "missing required key")


def _show(value: Any, limit: int = 60) -> str:
    """repr of an untrusted value for a message: one line, cut (a huge input is not echoed)."""
    if isinstance(value, (list, tuple, dict)) and len(value) > 8:
        r = f"<{type(value).__name__} of {len(value)} items>"
    else:
        try:
            r = repr(value)
        except (RecursionError, ValueError):  # a huge int repr, a deeply nested list
            r = f"<{type(value).__name__}>"
    # repr already escapes control and non-printable characters; only cut it.
    return r if len(r) <= limit else r[:limit] + f"...({len(r)} chars)"


def _nm(name: str) -> str:
    """An agent or scenario name inside a message."""
    return one_line(name, 40)


_REAL = (int, float, np.integer, np.floating)


def _real(field: str, value: Any, what: str = "a number") -> float:
    """A real number: int or float (not bool, not str), converted exactly-or-refused, finite."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, _REAL):
        raise ScenarioError(field, f"expected {what}, got {_show(value)} ({type(value).__name__})")
    try:
        v = float(value)
    except OverflowError:
        raise ScenarioError(field, f"the integer {_show(value)} is too large for a double (max ~1.8e308)") from None
    if not math.isfinite(v):
        raise ScenarioError(field, f"must be finite, got {v!r}")
    return v


def _positive(field: str, value: Any, lo: float | None = None, hi: float | None = None, why: str = "") -> float:
    v = _real(field, value, "a positive number")
    if v <= 0.0:
        raise ScenarioError(field, f"must be > 0, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ScenarioError(field, f"{v!r} is outside the supported range [{lo:g}, {hi:g}]{why}")
    return v


def _array(field: str, value: Any, shape_desc: str, ndim: int, bound: float = LENGTH_RANGE[1]) -> np.ndarray:
    """A strictly typed (.., n) float array of real numbers with magnitude <= ``bound``.

    Lists and tuples are walked element by element (never converted by numpy, which would
    turn booleans and numeric strings into numbers); numpy arrays must have a real dtype.
    """
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise ScenarioError(field, f"expected {shape_desc} of numbers, got an array of dtype {value.dtype}")
        if value.ndim != ndim:
            raise ScenarioError(field, f"expected {shape_desc}, got an array of shape {value.shape}")
        arr = value.astype(float)
    else:
        rows = _nested(field, value, shape_desc, ndim, [])
        try:
            arr = np.array(rows, dtype=float)
        except ValueError:
            raise ScenarioError(field, f"expected {shape_desc}: the rows have different lengths") from None
        if arr.ndim != ndim:
            raise ScenarioError(field, f"expected {shape_desc}, got an array of shape {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = tuple(int(x) for x in bad[0])
        raise ScenarioError(field, f"non-finite number {float(arr[idx])!r} at index {list(idx)}")
    big = np.argwhere(np.abs(arr) > bound)
    if big.size:
        idx = tuple(int(x) for x in big[0])
        raise ScenarioError(field, f"{float(arr[idx])!r} at index {list(idx)} exceeds the supported magnitude "
                                   f"{bound:g} (see the dynamic range in navsym.scenario)")
    return arr


def _nested(field: str, value: Any, shape_desc: str, depth: int, index: list[int]) -> list:
    """Check a list-of-lists of real numbers exactly ``depth`` deep (iteratively bounded: depth <= 2)."""
    if not isinstance(value, (list, tuple)):
        where = f" at index {index}" if index else ""
        wrong = " (wrong shape: a number where a list belongs)" if isinstance(value, _REAL) else ""
        raise ScenarioError(field, f"expected {shape_desc} of numbers, got {_show(value)}{where}{wrong}")
    out = []
    for n, item in enumerate(value):
        if depth > 1:
            out.append(_nested(field, item, shape_desc, depth - 1, [*index, n]))
        else:
            if isinstance(item, (list, tuple)):
                raise ScenarioError(field, f"expected {shape_desc}, got a nested list at index {[*index, n]} "
                                           "(wrong shape)")
            out.append(_real(f"{field}", item, f"a number at index {[*index, n]}"))
    return out


def _text(field: str, value: Any, nonempty: bool) -> str:
    if not isinstance(value, str) or (nonempty and not value):
        raise ScenarioError(field, f"expected a {'non-empty ' if nonempty else ''}string, got {_show(value)}")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:  # lone surrogates: not text that a file can hold
        raise ScenarioError(field, f"not valid Unicode text (code point U+{ord(value[exc.start]):04X} at "
                                   f"character {exc.start})") from None
    return value


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


def _fmt(x: np.ndarray | Sequence[float]) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in np.ravel(x)) + "]"


class Scenario:
    """A frozen, validated formation scenario.

    Parameters
    ----------
    positions : array_like, shape (N, n)
        Initial positions, n in {2, 3}.
    edges : sequence of (i, j, offset)
        Directed formation edges with 0-based agent indices; the label is
        ``||q_i - q_j - offset||^2``, offset of length n.
    R, d, k, K : float
        Workspace radius, sensing radius, tuning parameter, controller gain (all > 0).
    obstacles : array_like, shape (s, n), optional
        Point obstacles.
    lam : float, optional
        lambda of (4); default ``(1 + d^4) / d^4``.  Must lie in (0, (1 + d^4)/d^4]:
        larger values make beta_it negative near obstacles, where phi is undefined.
    name, notes : str
        Identifier and free-text provenance.
    agent_names : sequence of str, optional
        Display names, default "1", "2", ... (the paper's numbering).
    allow_inconsistent_offsets : bool
        Accept offsets that no configuration satisfies (min gamma_d > 0).

    Raises
    ------
    ScenarioError
        On any malformed field, naming the field and the bad value.

    Example
    -------
    >>> s = Scenario(positions=[[0.5, 0.0], [-0.5, 0.0]], edges=[(0, 1, (0.2, 0.0))],
    ...              R=1.0, d=0.2, k=2.0, K=1.0)
    >>> s.n_agents, s.dim, s.replace(k=3.0).k
    (2, 2, 3.0)
    """

    __slots__ = (
        "name", "positions", "edges", "obstacles", "R", "d", "k", "K",
        "lam_override", "notes", "agent_names", "allow_inconsistent_offsets", "_frozen",
    )

    # the attributes' types, for type checkers (set once in __init__; the instance is frozen)
    name: str
    positions: np.ndarray
    edges: tuple[tuple[int, int, np.ndarray], ...]
    obstacles: np.ndarray
    R: float
    d: float
    k: float
    K: float
    lam_override: float | None
    notes: str
    agent_names: tuple[str, ...]
    allow_inconsistent_offsets: bool

    def __init__(
        self,
        positions: Any,
        edges: Sequence[tuple[int, int, Sequence[float]]],
        R: float,
        d: float,
        k: float,
        K: float = 1.0,
        obstacles: Any = None,
        lam: float | None = None,
        name: str = "scenario",
        notes: str = "",
        agent_names: Sequence[str] | None = None,
        allow_inconsistent_offsets: bool = False,
    ):
        set_ = object.__setattr__
        name = _text("name", name, nonempty=True)
        notes = _text("notes", notes, nonempty=False)
        if isinstance(positions, (list, tuple)) and len(positions) > MAX_AGENTS:
            raise ScenarioError("agents", f"{len(positions)} agents: at most {MAX_AGENTS} are supported")
        pos = _array("positions", positions, "an (N, n) array", 2)
        n_agents, dim = pos.shape
        if n_agents < 1:
            raise ScenarioError("positions", "at least one agent is needed")
        if n_agents > MAX_AGENTS:
            raise ScenarioError("agents", f"{n_agents} agents: at most {MAX_AGENTS} are supported")
        if dim not in (2, 3):
            raise ScenarioError("dim", f"dimension must be 2 or 3, got {dim}")
        if obstacles is None or (isinstance(obstacles, (list, tuple, np.ndarray)) and len(obstacles) == 0):
            obs = np.zeros((0, dim))
        elif not isinstance(obstacles, (list, tuple, np.ndarray)):
            raise ScenarioError("obstacles", f"expected a list of points, got {_show(obstacles)}")
        else:
            if len(obstacles) > MAX_OBSTACLES:
                raise ScenarioError("obstacles", f"{len(obstacles)} obstacles: at most {MAX_OBSTACLES} are supported")
            obs = _array("obstacles", obstacles, "an (s, n) array", 2)
            if obs.shape[1] != dim:
                raise ScenarioError(
                    "obstacles", f"each obstacle needs {dim} coordinates, got shape {obs.shape}"
                )
        lo, hi = LENGTH_RANGE
        length_why = ": d^4 and lambda = (1 + d^4)/d^4 must stay far inside the double range"
        Rv = _positive("R", R, lo, hi, length_why)
        dv = _positive("d", d, lo, hi, length_why)
        kv = _positive("k", k, *K_RANGE, ": 1/k is an exponent of beta; see navsym.scenario")
        Kv = _positive("K", K, *GAIN_RANGE, ": u = -K grad_i phi_i must stay representable")
        lam_max = default_lambda(dv)
        if lam is not None:
            lv = _positive("lam", lam)
            if lv > lam_max * (1 + 1e-12):
                raise ScenarioError(
                    "lam",
                    f"{lv!r} exceeds (1 + d^4)/d^4 = {lam_max!r}: beta_it would be negative "
                    "near obstacles, where phi = gamma_d exp(-beta^(1/k)) is undefined",
                )
        if agent_names is None:
            names = tuple(str(i + 1) for i in range(n_agents))
        else:
            if isinstance(agent_names, str) or not isinstance(agent_names, (list, tuple)):
                raise ScenarioError("agents.name", f"expected a sequence of names, got {_show(agent_names)}")
            names = tuple(agent_names)
            if len(names) != n_agents:
                raise ScenarioError(
                    "agents.name", f"{len(names)} names for {n_agents} agents: {_show(list(names))}"
                )
            for i, nm in enumerate(names):
                _text(f"agents[{i}].name", nm, nonempty=True)
            if len(set(names)) != len(names):
                seen_names: set[str] = set()
                dup = next(nm for nm in names if nm in seen_names or seen_names.add(nm))
                raise ScenarioError("agents.name", f"duplicate agent name {_show(dup)}")
        edge_list = self._validate_edges(edges, n_agents, dim, names)
        if not isinstance(allow_inconsistent_offsets, bool):
            raise ScenarioError(
                "allow_inconsistent_offsets", f"expected true or false, got {_show(allow_inconsistent_offsets)}"
            )

        # Geometry: everything strictly inside the workspace, no coincident points.  ||q|| is
        # computed as the model computes it (sqrt of the sum of squares: a point the model
        # would see on the boundary is refused); the coordinates are <= 1e30, so no overflow.
        norms = np.sqrt(np.sum(pos * pos, axis=1))
        for i in range(n_agents):
            if norms[i] >= Rv:
                raise ScenarioError(
                    f"agents[{i}].position",
                    f"agent {_nm(names[i])} at {_fmt(pos[i])} is outside the workspace "
                    f"(|q| = {norms[i]:.6g} >= R = {Rv:.6g})",
                )
        for t, p in enumerate(obs):
            if math.sqrt(float(np.dot(p, p))) >= Rv:
                raise ScenarioError(
                    f"obstacles[{t}]",
                    f"obstacle at {_fmt(p)} is outside the workspace (|p| = "
                    f"{np.linalg.norm(p):.6g} >= R = {Rv:.6g})",
                )
        # Exact coincidence only (q_i - q_j is 0 only for equal floats), by hashing the rows
        # (+ 0.0 turns -0.0 into 0.0, so equal floats have equal bytes): O(N).
        first: dict[bytes, int] = {}
        for j, row in enumerate(pos + 0.0):
            i = first.setdefault(row.tobytes(), j)
            if i != j:
                raise ScenarioError(
                    f"agents[{j}].position",
                    f"agents {_nm(names[i])} and {_nm(names[j])} start at the same point {_fmt(pos[i])}",
                )
        if len(obs):
            where = {row.tobytes(): t for t, row in reversed(list(enumerate(obs + 0.0)))}
            for i, row in enumerate(pos + 0.0):
                t = where.get(row.tobytes())
                if t is not None:
                    raise ScenarioError(
                        f"agents[{i}].position",
                        f"agent {_nm(names[i])} starts on obstacle {t} at {_fmt(obs[t])}",
                    )

        residual = _offset_residual(edge_list, n_agents, dim)
        # Relative to the offsets' own size (a formation at scale 1e-20 is judged like one at 1).
        scale = sum(float(np.dot(c, c)) for _, _, c in edge_list)
        if residual > _CONSISTENCY_RTOL * scale and not allow_inconsistent_offsets:
            raise ScenarioError(
                "edges",
                "the offsets are inconsistent: no configuration satisfies all of them; the "
                f"least-squares minimum of gamma_d is {residual:.6g} > 0 "
                "(set allow_inconsistent_offsets = true if this is intended)",
            )

        _check_formation_geometry(edge_list, n_agents, dim, Rv, names)

        set_(self, "name", name)
        set_(self, "notes", notes)
        set_(self, "positions", _readonly(pos))
        set_(self, "obstacles", _readonly(obs))
        set_(self, "edges", tuple((i, j, _readonly(c)) for i, j, c in edge_list))
        set_(self, "R", Rv)
        set_(self, "d", dv)
        set_(self, "k", kv)
        set_(self, "K", Kv)
        set_(self, "lam_override", None if lam is None else float(lam))
        set_(self, "agent_names", names)
        set_(self, "allow_inconsistent_offsets", allow_inconsistent_offsets)
        set_(self, "_frozen", True)

    @staticmethod
    def _validate_edges(edges: Any, n_agents: int, dim: int, names: Sequence[str]):
        if edges is None:
            edges = ()
        if isinstance(edges, (str, bytes, dict)) or not isinstance(edges, (list, tuple)):
            raise ScenarioError("edges", f"expected a sequence of (i, j, offset), got {_show(edges)}")
        items = list(edges)
        if len(items) > n_agents * (n_agents - 1):
            raise ScenarioError("edges", f"{len(items)} edges for {n_agents} agents: more than N (N - 1), "
                                         "so some edge is a duplicate or a self-loop")
        out = []
        seen: dict[tuple[int, int], int] = {}
        for e, item in enumerate(items):
            if not isinstance(item, (list, tuple)) or len(item) != 3:
                raise ScenarioError(f"edges[{e}]", f"expected (i, j, offset), got {_show(item)}")
            i, j, offset = item
            for end, v in (("from", i), ("to", j)):
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
                    raise ScenarioError(f"edges[{e}].{end}", f"expected an agent index, got {_show(v)}")
                if not 0 <= int(v) < n_agents:
                    raise ScenarioError(
                        f"edges[{e}].{end}",
                        f"unknown agent {_show(v)}: there are {n_agents} agents (indices 0..{n_agents - 1})",
                    )
            i, j = int(i), int(j)
            if i == j:
                raise ScenarioError(f"edges[{e}]", f"self-loop on agent {_nm(names[i])}")
            if (i, j) in seen:
                raise ScenarioError(
                    f"edges[{e}]",
                    f"duplicate edge {_nm(names[i])} -> {_nm(names[j])} (already edges[{seen[(i, j)]}])",
                )
            seen[(i, j)] = e
            c = _array(f"edges[{e}].offset", offset, f"an offset of length {dim}", 1)
            if c.shape != (dim,):
                raise ScenarioError(
                    f"edges[{e}].offset", f"expected {dim} coordinates, got {len(c)}: {_fmt(c)}"
                )
            out.append((i, j, c))
        return out

    # -- immutability, equality -------------------------------------------------
    def __setattr__(self, key, value):
        raise AttributeError("Scenario is frozen; use replace(**changes)")

    def __delattr__(self, key):
        raise AttributeError("Scenario is frozen")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scenario) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return int(self.content_hash()[:15], 16)

    def __repr__(self) -> str:
        return (
            f"Scenario(name={self.name!r}, n_agents={self.n_agents}, dim={self.dim}, "
            f"edges={len(self.edges)}, obstacles={len(self.obstacles)}, R={self.R}, "
            f"d={self.d}, k={self.k}, K={self.K}, lam={self.lam})"
        )

    # -- derived quantities -----------------------------------------------------
    @property
    def n_agents(self) -> int:
        """N, the number of agents."""
        return int(self.positions.shape[0])

    @property
    def dim(self) -> int:
        """n, the dimension of the space (2 or 3)."""
        return int(self.positions.shape[1])

    @property
    def n_obstacles(self) -> int:
        """s, the number of point obstacles."""
        return int(self.obstacles.shape[0])

    @property
    def obstacle_names(self) -> tuple[str, ...]:
        """Display names of the obstacles: "p1", ..., "ps" (the paper's p_t, t = 1..s)."""
        return tuple(f"p{t + 1}" for t in range(self.n_obstacles))

    @property
    def lam(self) -> float:
        """lambda of (4): the override, or (1 + d^4)/d^4 (5)."""
        return default_lambda(self.d) if self.lam_override is None else self.lam_override

    @property
    def lam_is_default(self) -> bool:
        """Whether lambda is (1 + d^4)/d^4 (then beta_it vanishes exactly at contact)."""
        return self.lam_override is None or self.lam_override == default_lambda(self.d)

    def neighbours(self, i: int) -> tuple[int, ...]:
        """N_i: agents joined to i by an edge in either direction, sorted."""
        nb = {j for a, j, _ in self.edges if a == i} | {a for a, j, _ in self.edges if j == i}
        return tuple(sorted(nb))

    @property
    def degrees(self) -> np.ndarray:
        """n_i = |N_i| for every agent, shape (N,)."""
        return np.array([len(self.neighbours(i)) for i in range(self.n_agents)], dtype=int)

    def formation(self, anchor: int = 0) -> np.ndarray:
        """A configuration satisfying all offsets in the least-squares sense, shape (N, n).

        The free translation of each connected component is fixed by putting its
        least-squares centroid at agent ``anchor``'s initial position (for the
        component containing ``anchor``) or at the component's initial centroid.
        """
        n, m = self.n_agents, self.dim
        Q = _formation_lsq(self.edges, n, m)
        for comp in _components(n, [(i, j) for i, j, _ in self.edges]):
            idx = list(comp)
            target = self.positions[anchor] if anchor in comp else self.positions[idx].mean(axis=0)
            ref = Q[anchor] if anchor in comp else Q[idx].mean(axis=0)
            Q[idx] += target - ref
        return Q

    # -- construction and serialisation ----------------------------------------
    def _init_kwargs(self) -> dict[str, Any]:
        return dict(
            positions=self.positions, edges=self.edges, R=self.R, d=self.d, k=self.k, K=self.K,
            obstacles=self.obstacles, lam=self.lam_override, name=self.name, notes=self.notes,
            agent_names=self.agent_names, allow_inconsistent_offsets=self.allow_inconsistent_offsets,
        )

    def replace(self, **changes: Any) -> Scenario:
        """A new validated scenario with some fields changed (e.g. ``replace(k=3.0)``).

        Raises
        ------
        ScenarioError
            If a change names no field or makes the scenario invalid.
        """
        kw = self._init_kwargs()
        for key in changes:
            if key not in kw:
                raise ScenarioError(key, f"unknown field '{key}'{_suggest(key, kw)}")
        kw.update(changes)
        return Scenario(**kw)

    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON-able dict in the TOML layout (edges name agents)."""
        out: dict[str, Any] = {
            "name": self.name, "dim": self.dim, "R": self.R, "d": self.d, "k": self.k, "K": self.K,
        }
        if self.lam_override is not None:
            out["lam"] = self.lam_override
        if self.allow_inconsistent_offsets:
            out["allow_inconsistent_offsets"] = True
        out["obstacles"] = self.obstacles.tolist()
        out["notes"] = self.notes
        out["agents"] = [
            {"name": nm, "position": p.tolist()} for nm, p in zip(self.agent_names, self.positions)
        ]
        out["edges"] = [
            {"from": self.agent_names[i], "to": self.agent_names[j], "offset": c.tolist()}
            for i, j, c in self.edges
        ]
        return out

    def content_hash(self) -> str:
        """SHA-256 of the canonical JSON of the scenario."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()

    def to_toml(self) -> str:
        """TOML text that :meth:`from_toml` reads back to an equal scenario."""
        d = self.to_dict()
        lines = [f"name = {_toml_str(d['name'])}", f"dim = {d['dim']}"]
        for key in ("R", "d", "k", "K", "lam"):
            if key in d:
                lines.append(f"{key} = {_toml_float(d[key])}")
        if "allow_inconsistent_offsets" in d:
            lines.append("allow_inconsistent_offsets = true")
        lines.append("obstacles = [" + ", ".join(_toml_vec(p) for p in d["obstacles"]) + "]")
        lines.append(f"notes = {_toml_str(d['notes'])}")
        for a in d["agents"]:
            lines += ["", "[[agents]]", f"name = {_toml_str(a['name'])}",
                      f"position = {_toml_vec(a['position'])}"]
        for e in d["edges"]:
            lines += ["", "[[edges]]", f"from = {_toml_str(e['from'])}", f"to = {_toml_str(e['to'])}",
                      f"offset = {_toml_vec(e['offset'])}"]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from the TOML layout (see the module docstring).

        Raises
        ------
        ScenarioError
            On missing or unknown keys (with the closest valid key), bad values, ...
        """
        if not isinstance(data, dict):
            raise ScenarioError("scenario", f"expected a table, got {type(data).__name__}")
        _check_keys(data, _TOP_REQUIRED, _TOP_OPTIONAL, "")
        dim = data["dim"]
        if isinstance(dim, bool) or not isinstance(dim, int) or dim not in (2, 3):
            raise ScenarioError("dim", f"dimension must be 2 or 3, got {_show(dim)}")
        agents = data["agents"]
        if not isinstance(agents, list) or not agents:
            raise ScenarioError("agents", f"expected a non-empty list of agent tables, got {_show(agents)}")
        if len(agents) > MAX_AGENTS:
            raise ScenarioError("agents", f"{len(agents)} agents: at most {MAX_AGENTS} are supported")
        names, positions = [], []
        for i, a in enumerate(agents):
            if not isinstance(a, dict):
                raise ScenarioError(f"agents[{i}]", f"expected a table, got {_show(a)}")
            _check_keys(a, ("position",), ("name",), f"agents[{i}]")
            names.append(a.get("name", str(i + 1)))
            p = _array(f"agents[{i}].position", a["position"], f"a position of length {dim}", 1)
            if p.shape != (dim,):
                raise ScenarioError(
                    f"agents[{i}].position", f"expected {dim} coordinates (dim = {dim}), got {len(p)}: {_fmt(p)}"
                )
            positions.append(p)
        index = {}
        for i, nm in enumerate(names):
            _text(f"agents[{i}].name", nm, nonempty=True)
            if nm in index:
                raise ScenarioError(f"agents[{i}].name", f"duplicate agent name {_show(nm)}")
            index[nm] = i
        edges = []
        raw_edges = data.get("edges", [])
        if not isinstance(raw_edges, list):
            raise ScenarioError("edges", f"expected a list of edge tables, got {_show(raw_edges)}")
        for e, item in enumerate(raw_edges):
            if not isinstance(item, dict):
                raise ScenarioError(f"edges[{e}]", f"expected a table, got {_show(item)}")
            _check_keys(item, _EDGE_KEYS, (), f"edges[{e}]")
            ends = []
            for end in ("from", "to"):
                v = item[end]
                if not isinstance(v, str) or v not in index:
                    close = difflib.get_close_matches(v, list(index), n=1) if isinstance(v, str) else []
                    hint = f"; did you mean {_show(close[0])}?" if close else ""
                    listed = ", ".join(_show(nm, 20) for nm in list(index)[:8]) + (", ..." if len(index) > 8 else "")
                    kind = "" if isinstance(v, str) else f" (a {type(v).__name__}; agents are named by strings)"
                    raise ScenarioError(
                        f"edges[{e}].{end}",
                        f"unknown agent {_show(v)}{kind} (agents: {listed}){hint}",
                    )
                ends.append(index[v])
            edges.append((ends[0], ends[1], item["offset"]))
        obstacles = data.get("obstacles", [])
        if not isinstance(obstacles, list):
            raise ScenarioError("obstacles", f"expected a list of points (e.g. [[0.1, 0.0]]), got {_show(obstacles)}")
        if obstacles:
            if len(obstacles) > MAX_OBSTACLES:
                raise ScenarioError("obstacles", f"{len(obstacles)} obstacles: at most {MAX_OBSTACLES} are supported")
            obstacles = _array("obstacles", obstacles, "an (s, n) array", 2)
            if obstacles.shape[1] != dim:
                raise ScenarioError(
                    "obstacles", f"each obstacle needs {dim} coordinates (dim = {dim}), got shape {obstacles.shape}"
                )
        return cls(
            positions=np.array(positions), edges=edges, R=data["R"], d=data["d"], k=data["k"],
            K=data["K"], obstacles=obstacles, lam=data.get("lam"), name=data["name"],
            notes=data.get("notes", ""), agent_names=names,
            allow_inconsistent_offsets=data.get("allow_inconsistent_offsets", False),
        )

    @classmethod
    def from_toml(cls, text: str, source: str | None = None) -> Scenario:
        """Parse TOML text (see the module docstring for the layout).

        ``source`` (a file name) is named in syntax errors.
        """
        where = f"{one_line(source, 200)}: " if source else ""
        if not isinstance(text, str):
            raise ScenarioError("toml", f"{where}expected TOML text (str), got {type(text).__name__}")
        if len(text) > MAX_FILE_BYTES:
            raise ScenarioError("toml", f"{where}{len(text)} characters: larger than the limit of "
                                        f"{MAX_FILE_BYTES} bytes for a scenario")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError("toml", f"{where}not valid TOML: {exc}") from None
        except RecursionError:
            raise ScenarioError("toml", f"{where}not a scenario: arrays or tables nested too deeply") from None
        except ValueError as exc:  # e.g. an integer of more than 4300 digits
            raise ScenarioError("toml", f"{where}not valid TOML: {exc}") from None
        return cls.from_dict(data)

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """Read a TOML scenario file (a regular file of at most :data:`MAX_FILE_BYTES`, UTF-8).

        Raises
        ------
        ScenarioError
            (field ``path``) if the file is missing, unreadable, not a regular file (a FIFO, a
            device such as /dev/zero or a directory: refused without blocking), too large or
            not UTF-8 (the message names the byte offset); (field ``toml``) on a syntax error,
            naming the file; else the field at fault.
        """
        p = Path(path)
        shown = one_line(str(p), 200)
        data = _read_limited(p, shown)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError("path", f"{shown} is not valid UTF-8: byte 0x{data[exc.start]:02x} at offset "
                                        f"{exc.start} ({exc.reason})") from None
        return cls.from_toml(text, source=str(p))


def _read_limited(p: Path, shown: str) -> bytes:
    """The bytes of regular file ``p`` (at most MAX_FILE_BYTES), refusing anything else without blocking."""
    # O_NONBLOCK: opening a FIFO for reading returns at once instead of waiting for a writer;
    # fstat on the open descriptor then refuses it (no race between a check and the open).
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(p, flags)
    except OSError as exc:
        if exc.errno == errno.ENOENT:
            raise ScenarioError("path", f"no scenario file {shown}") from None
        raise ScenarioError("path", f"cannot read {shown}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise ScenarioError("path", f"{shown} is {kind}, not a regular scenario file")
        if st.st_size > MAX_FILE_BYTES:
            raise ScenarioError("path", f"{shown} has {st.st_size} bytes: larger than the limit of "
                                        f"{MAX_FILE_BYTES} bytes for a scenario")
        chunks, total = [], 0
        while True:  # read to the limit even if the size lied (a /proc file reports 0)
            try:
                chunk = os.read(fd, min(1 << 16, MAX_FILE_BYTES + 1 - total))
            except BlockingIOError:  # pragma: no cover - a regular file never blocks
                break
            except OSError as exc:
                raise ScenarioError("path", f"cannot read {shown}: {exc.strerror or exc}") from None
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > MAX_FILE_BYTES:
                raise ScenarioError("path", f"{shown} is larger than the limit of {MAX_FILE_BYTES} bytes "
                                            "for a scenario")
        return b"".join(chunks)
    finally:
        os.close(fd)


def _components(n: int, pairs: Iterable[tuple[int, int]]) -> list[set[int]]:
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in pairs:
        parent[find(i)] = find(j)
    comps: dict[int, set[int]] = {}
    for a in range(n):
        comps.setdefault(find(a), set()).add(a)
    return list(comps.values())


def _incidence(edges, n_agents: int, dim: int):
    """The sparse incidence matrix A (one row per stored edge: +1 at i, -1 at j) and the offsets C."""
    from scipy.sparse import csr_matrix

    E = len(edges)
    ij = np.array([(i, j) for i, j, _ in edges], dtype=np.int64).reshape(E, 2)
    A = csr_matrix((np.tile([1.0, -1.0], E), (np.repeat(np.arange(E), 2), ij.ravel())), shape=(E, n_agents))
    C = np.array([c for _, _, c in edges], dtype=float).reshape(E, dim)
    return A, C


def _tree_positions(edges, n_agents: int, dim: int) -> np.ndarray:
    """Positions satisfying the offsets of a spanning forest exactly (breadth first from each root)."""
    adj: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(n_agents)]
    for i, j, c in edges:  # q_i - q_j = c
        c = np.asarray(c, dtype=float)
        adj[i].append((j, -c))
        adj[j].append((i, c))
    Q = np.zeros((n_agents, dim))
    seen = np.zeros(n_agents, dtype=bool)
    for root in range(n_agents):
        if seen[root]:
            continue
        seen[root] = True
        queue = [root]
        while queue:
            a = queue.pop()
            for b, step in adj[a]:
                if not seen[b]:
                    seen[b] = True
                    Q[b] = Q[a] + step
                    queue.append(b)
    return Q


def _formation_lsq(edges, n_agents: int, dim: int) -> np.ndarray:
    """A least-squares minimiser of gamma_d, each connected component centred at 0, in O(E).

    The spanning-forest positions are exact for consistent offsets; otherwise sparse LSQR refines
    them to the least-squares solution (gamma_d is invariant to translating a component).
    """
    if not edges:
        return np.zeros((n_agents, dim))
    from scipy.sparse.linalg import lsqr

    A, C = _incidence(edges, n_agents, dim)
    Q = _tree_positions(edges, n_agents, dim)
    scale = float(np.sum(C * C)) or 1.0
    if float(np.sum((A @ Q - C) ** 2)) > 1e-24 * scale:  # inconsistent: refine to the minimiser
        for c in range(dim):
            Q[:, c] = lsqr(A, C[:, c], x0=Q[:, c], atol=1e-15, btol=1e-15, iter_lim=20 * n_agents + 100)[0]
    for comp in _components(n_agents, [(i, j) for i, j, _ in edges]):
        idx = np.fromiter(comp, dtype=np.int64)
        Q[idx] -= Q[idx].mean(axis=0)
    return Q


def _diameter(P: np.ndarray) -> float:
    """The largest distance between two points of P (exact: pairwise over the convex hull's vertices)."""
    if len(P) < 2:
        return 0.0
    V = P
    if len(P) > 64:
        from scipy.spatial import ConvexHull, QhullError

        X = P - P.mean(axis=0)
        _, sv, Vt = np.linalg.svd(X, full_matrices=False)
        rank = int(np.sum(sv > 1e-12 * sv[0])) if sv[0] > 0 else 0
        if rank == 0:
            return 0.0
        Y = X @ Vt[:rank].T  # the affine span: a full-dimensional hull there
        if rank == 1:
            return float(Y.max() - Y.min())
        try:
            V = P[ConvexHull(Y).vertices]
        except QhullError:  # pragma: no cover - degenerate beyond the rank test
            V = P
    best = 0.0
    for a in range(0, len(V), 1024):  # chunked: memory O(1024 |V|)
        D = np.sum((V[a:a + 1024, None, :] - V[None, :, :]) ** 2, axis=2)
        best = max(best, float(D.max()))
    return math.sqrt(best)


def _check_formation_geometry(edges, n_agents: int, dim: int, R: float, names: Sequence[str]) -> None:
    """The formation must be reachable: no two agents of one connected component at the same
    point (that is a collision), and each component must fit in the workspace."""
    if not edges:
        return
    from scipy.spatial import cKDTree

    Q = _formation_lsq(edges, n_agents, dim)
    # "Same point" is judged relative to the formation's own length scale (the largest offset):
    # least squares is accurate to ~1e-15 of it, so 1e-12 of it separates round-off from a
    # real collision at any scale (an absolute 1e-12 rejected every formation at scale 1e-20).
    scale = float(max(np.abs(np.asarray(c, dtype=float)).max() for _, _, c in edges))
    for comp in _components(n_agents, [(i, j) for i, j, _ in edges]):
        idx = sorted(comp)
        if len(idx) < 2:
            continue
        P = Q[idx]
        close = sorted(cKDTree(P).query_pairs(1e-12 * scale))
        if close:
            a, b = idx[close[0][0]], idx[close[0][1]]
            raise ScenarioError(
                "edges",
                f"the offsets put agents {_nm(names[a])} and {_nm(names[b])} at the same point in the formation "
                "(a collision: no collision-free configuration satisfies them)",
            )
        diameter = _diameter(P)
        if diameter >= 2 * R:
            members = ", ".join(_nm(names[a]) for a in idx[:8]) + (", ..." if len(idx) > 8 else "")
            raise ScenarioError(
                "edges",
                f"the formation of agents {members} has diameter {diameter:.6g} >= 2R = "
                f"{2 * R:.6g}: it does not fit in the workspace",
            )


def _offset_residual(edges, n_agents: int, dim: int) -> float:
    """min over q of gamma_d(q) = sum ||q_i - q_j - c_ij||^2 (a linear least-squares problem)."""
    if not edges:
        return 0.0
    A, C = _incidence(edges, n_agents, dim)
    Q = _formation_lsq(edges, n_agents, dim)
    return float(np.sum((A @ Q - C) ** 2))


def _toml_float(x: float) -> str:
    r = repr(float(x))
    return r if ("." in r or "e" in r or "n" in r) else r + ".0"


def _toml_vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(_toml_float(x) for x in v) + "]"


_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
                 "\r": "\\r"}


def _needs_escape(ch: str) -> bool:
    # TOML forbids raw U+0000..U+001F and U+007F; C1 controls, format characters (bidi
    # overrides) and line separators are legal but would act on a terminal printing the TOML.
    return unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp", "Co", "Cn")


def _toml_str(s: str) -> str:
    """A TOML string that tomllib reads back as exactly ``s`` (any str without lone surrogates).

    Multi-line text without control characters becomes a readable multi-line literal; everything
    else a basic string with every character TOML forbids raw (U+0000..U+001F, U+007F) escaped.
    """
    if "\n" in s and "'''" not in s and not s.endswith("'") and all(
        ch in "\n\t" or not _needs_escape(ch) for ch in s
    ):
        return "'''\n" + s + "'''"
    out = []
    for ch in s:
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif _needs_escape(ch):
            o = ord(ch)
            out.append(f"\\u{o:04X}" if o < 0x10000 else f"\\U{o:08X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    root = resources.files("navsym") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path
        A built-in name (``navsym.builtin_scenarios()``) or a path to a ``.toml`` file.

    Raises
    ------
    ScenarioError
        If no such built-in or file exists, or the scenario is malformed.

    Example
    -------
    >>> load_scenario("triangle").n_agents
    3
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ScenarioError("name", f"expected a built-in name or a path, got {_show(name_or_path)}")
    text = os.fspath(name_or_path)
    if not isinstance(text, str) or not text or "\0" in text:
        raise ScenarioError("name", f"not a scenario name or path: {_show(text)}")
    p = Path(text)
    names = builtin_scenarios()
    # A path: a Path object, a .toml name, anything with a separator, or an existing file
    # (a directory that happens to share a built-in's name does not hide the built-in).
    is_path = (isinstance(name_or_path, os.PathLike) or p.suffix == ".toml" or os.sep in text
               or (os.altsep is not None and os.altsep in text) or (p.exists() and not (p.is_dir() and text in names)))
    if is_path:
        return Scenario.from_file(p)
    if text not in names:
        close = difflib.get_close_matches(text[:100], names, n=1, cutoff=0.4)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ScenarioError(
            "name", f"no built-in scenario {_show(text)} (built-ins: {', '.join(names)}){hint}"
        )
    res = resources.files("navsym") / "scenarios" / f"{text}.toml"
    return Scenario.from_toml(res.read_text(encoding="utf-8"))
