"""Scenarios: a frozen, validated description of one formation problem.

A scenario holds everything `MATH.md` needs: the agents and their initial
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
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import tomllib
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError

__all__ = ["Scenario", "load_scenario", "builtin_scenarios", "default_lambda"]

_TOP_REQUIRED = ("name", "dim", "R", "d", "k", "K", "agents")
_TOP_OPTIONAL = ("lam", "notes", "obstacles", "edges", "allow_inconsistent_offsets")
_AGENT_KEYS = ("name", "position")
_EDGE_KEYS = ("from", "to", "offset")

# Relative tolerance below which the least-squares minimum of gamma_d counts as zero.
_CONSISTENCY_RTOL = 1e-9


def default_lambda(d: float) -> float:
    """lambda = (1 + d^4) / d^4, eq. (5): the value that makes beta_it vanish at r = 0."""
    return (1.0 + d**4) / d**4


def _suggest(key: str, valid: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else f"; valid keys: {', '.join(valid)}"


def _check_keys(table: dict, required: Sequence[str], optional: Sequence[str], where: str) -> None:
    valid = tuple(required) + tuple(optional)
    for key in table:
        if key not in valid:
            field = f"{where}.{key}" if where else key
            raise ScenarioError(field, f"unknown key '{key}'{_suggest(key, valid)}")
    for key in required:
        if key not in table:
            field = f"{where}.{key}" if where else key
            raise ScenarioError(field, "missing required key")


def _positive(field: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ScenarioError(field, f"expected a positive number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(field, f"must be finite, got {v!r}")
    if v <= 0.0:
        raise ScenarioError(field, f"must be > 0, got {v!r}")
    return v


def _array(field: str, value: Any, shape_desc: str, ndim: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(field, f"expected {shape_desc} of numbers, got {value!r}") from None
    if arr.ndim != ndim:
        raise ScenarioError(field, f"expected {shape_desc}, got an array of shape {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = tuple(int(x) for x in bad[0])
        raise ScenarioError(field, f"non-finite number {arr[idx]!r} at index {list(idx)}")
    return arr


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
        if not isinstance(name, str) or not name:
            raise ScenarioError("name", f"expected a non-empty string, got {name!r}")
        if not isinstance(notes, str):
            raise ScenarioError("notes", f"expected a string, got {notes!r}")
        pos = _array("positions", positions, "an (N, n) array", 2)
        n_agents, dim = pos.shape
        if n_agents < 1:
            raise ScenarioError("positions", "at least one agent is needed")
        if dim not in (2, 3):
            raise ScenarioError("dim", f"dimension must be 2 or 3, got {dim}")
        if obstacles is None or (hasattr(obstacles, "__len__") and len(obstacles) == 0):
            obs = np.zeros((0, dim))
        else:
            obs = _array("obstacles", obstacles, "an (s, n) array", 2)
            if obs.shape[1] != dim:
                raise ScenarioError(
                    "obstacles", f"each obstacle needs {dim} coordinates, got shape {obs.shape}"
                )
        Rv, dv, kv, Kv = (_positive(f, v) for f, v in (("R", R), ("d", d), ("k", k), ("K", K)))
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
            names = tuple(agent_names)
            if len(names) != n_agents:
                raise ScenarioError(
                    "agents.name", f"{len(names)} names for {n_agents} agents: {list(names)}"
                )
            for i, nm in enumerate(names):
                if not isinstance(nm, str) or not nm:
                    raise ScenarioError(f"agents[{i}].name", f"expected a non-empty string, got {nm!r}")
            dup = [nm for nm in names if names.count(nm) > 1]
            if dup:
                raise ScenarioError("agents.name", f"duplicate agent name {dup[0]!r}")
        edge_list = self._validate_edges(edges, n_agents, dim, names)
        if not isinstance(allow_inconsistent_offsets, bool):
            raise ScenarioError(
                "allow_inconsistent_offsets", f"expected true or false, got {allow_inconsistent_offsets!r}"
            )

        # Geometry: everything strictly inside the workspace, no coincident points.
        norms = np.linalg.norm(pos, axis=1)
        for i in range(n_agents):
            if norms[i] >= Rv:
                raise ScenarioError(
                    f"agents[{i}].position",
                    f"agent {names[i]} at {_fmt(pos[i])} is outside the workspace "
                    f"(|q| = {norms[i]:.6g} >= R = {Rv:.6g})",
                )
        for t, p in enumerate(obs):
            if np.linalg.norm(p) >= Rv:
                raise ScenarioError(
                    f"obstacles[{t}]",
                    f"obstacle at {_fmt(p)} is outside the workspace (|p| = "
                    f"{np.linalg.norm(p):.6g} >= R = {Rv:.6g})",
                )
        for i in range(n_agents):
            for j in range(i + 1, n_agents):
                if np.linalg.norm(pos[i] - pos[j]) == 0.0:
                    raise ScenarioError(
                        f"agents[{j}].position",
                        f"agents {names[i]} and {names[j]} start at the same point {_fmt(pos[i])}",
                    )
            for t, p in enumerate(obs):
                if np.linalg.norm(pos[i] - p) == 0.0:
                    raise ScenarioError(
                        f"agents[{i}].position",
                        f"agent {names[i]} starts on obstacle {t} at {_fmt(p)}",
                    )

        residual = _offset_residual(edge_list, n_agents, dim)
        scale = 1.0 + sum(float(np.dot(c, c)) for _, _, c in edge_list)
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
        try:
            items = list(edges)
        except TypeError:
            raise ScenarioError("edges", f"expected a sequence of (i, j, offset), got {edges!r}") from None
        out = []
        seen: dict[tuple[int, int], int] = {}
        for e, item in enumerate(items):
            try:
                i, j, offset = item
            except (TypeError, ValueError):
                raise ScenarioError(f"edges[{e}]", f"expected (i, j, offset), got {item!r}") from None
            for end, v in (("from", i), ("to", j)):
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                    raise ScenarioError(f"edges[{e}].{end}", f"expected an agent index, got {v!r}")
                if not 0 <= int(v) < n_agents:
                    raise ScenarioError(
                        f"edges[{e}].{end}",
                        f"unknown agent {v!r}: there are {n_agents} agents (indices 0..{n_agents - 1})",
                    )
            i, j = int(i), int(j)
            if i == j:
                raise ScenarioError(f"edges[{e}]", f"self-loop on agent {names[i]}")
            if (i, j) in seen:
                raise ScenarioError(
                    f"edges[{e}]",
                    f"duplicate edge {names[i]} -> {names[j]} (already edges[{seen[(i, j)]}])",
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
        A = np.zeros((len(self.edges), n))
        C = np.zeros((len(self.edges), m))
        for e, (i, j, c) in enumerate(self.edges):
            A[e, i], A[e, j], C[e] = 1.0, -1.0, c
        Q = np.linalg.lstsq(A, C, rcond=None)[0] if len(self.edges) else np.zeros((n, m))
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
            raise ScenarioError("dim", f"dimension must be 2 or 3, got {dim!r}")
        agents = data["agents"]
        if not isinstance(agents, list) or not agents:
            raise ScenarioError("agents", f"expected a non-empty list of agent tables, got {agents!r}")
        names, positions = [], []
        for i, a in enumerate(agents):
            if not isinstance(a, dict):
                raise ScenarioError(f"agents[{i}]", f"expected a table, got {a!r}")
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
            if not isinstance(nm, str) or not nm:
                raise ScenarioError(f"agents[{i}].name", f"expected a non-empty string, got {nm!r}")
            if nm in index:
                raise ScenarioError(f"agents[{i}].name", f"duplicate agent name {nm!r}")
            index[nm] = i
        edges = []
        raw_edges = data.get("edges", [])
        if not isinstance(raw_edges, list):
            raise ScenarioError("edges", f"expected a list of edge tables, got {raw_edges!r}")
        for e, item in enumerate(raw_edges):
            if not isinstance(item, dict):
                raise ScenarioError(f"edges[{e}]", f"expected a table, got {item!r}")
            _check_keys(item, _EDGE_KEYS, (), f"edges[{e}]")
            ends = []
            for end in ("from", "to"):
                v = item[end]
                if v not in index:
                    close = difflib.get_close_matches(str(v), list(index), n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else ""
                    raise ScenarioError(
                        f"edges[{e}].{end}",
                        f"unknown agent {v!r} (agents: {', '.join(map(repr, index))}){hint}",
                    )
                ends.append(index[v])
            edges.append((ends[0], ends[1], item["offset"]))
        obstacles = data.get("obstacles", [])
        if obstacles:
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
    def from_toml(cls, text: str) -> Scenario:
        """Parse TOML text (see the module docstring for the layout)."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError("toml", f"not valid TOML: {exc}") from None
        return cls.from_dict(data)

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        """Read a TOML scenario file."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError("path", f"cannot read {str(p)!r}: {exc.strerror}") from None
        return cls.from_toml(text)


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


def _check_formation_geometry(edges, n_agents: int, dim: int, R: float, names: Sequence[str]) -> None:
    """The formation must be reachable: no two agents of one connected component at the same
    point (that is a collision), and each component must fit in the workspace."""
    if not edges:
        return
    A = np.zeros((len(edges), n_agents))
    C = np.zeros((len(edges), dim))
    for e, (i, j, c) in enumerate(edges):
        A[e, i], A[e, j], C[e] = 1.0, -1.0, c
    Q = np.linalg.lstsq(A, C, rcond=None)[0]
    for comp in _components(n_agents, [(i, j) for i, j, _ in edges]):
        idx = sorted(comp)
        scale = max(1.0, float(np.abs(C).max()))
        diameter = 0.0
        for a_pos, a in enumerate(idx):
            for b in idx[a_pos + 1:]:
                dist = float(np.linalg.norm(Q[a] - Q[b]))
                if dist <= 1e-12 * scale:
                    raise ScenarioError(
                        "edges",
                        f"the offsets put agents {names[a]} and {names[b]} at the same point in the formation "
                        "(a collision: no collision-free configuration satisfies them)",
                    )
                diameter = max(diameter, dist)
        if diameter >= 2 * R:
            raise ScenarioError(
                "edges",
                f"the formation of agents {', '.join(names[a] for a in idx)} has diameter {diameter:.6g} >= 2R = "
                f"{2 * R:.6g}: it does not fit in the workspace",
            )


def _offset_residual(edges, n_agents: int, dim: int) -> float:
    """min over q of gamma_d(q) = sum ||q_i - q_j - c_ij||^2 (a linear least-squares problem)."""
    if not edges:
        return 0.0
    A = np.zeros((len(edges), n_agents))
    C = np.zeros((len(edges), dim))
    for e, (i, j, c) in enumerate(edges):
        A[e, i], A[e, j], C[e] = 1.0, -1.0, c
    Q = np.linalg.lstsq(A, C, rcond=None)[0]
    return float(np.sum((A @ Q - C) ** 2))


def _toml_float(x: float) -> str:
    r = repr(float(x))
    return r if ("." in r or "e" in r or "n" in r) else r + ".0"


def _toml_vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(_toml_float(x) for x in v) + "]"


def _toml_str(s: str) -> str:
    if "\n" in s and "'''" not in s and not s.endswith("'") and all(
        ch in "\n\t" or ord(ch) >= 32 for ch in s
    ):
        return "'''\n" + s + "'''"
    return json.dumps(s, ensure_ascii=False)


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
    text = str(name_or_path)
    p = Path(text)
    if isinstance(name_or_path, Path) or p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ScenarioError("path", f"no scenario file {text!r}")
        return Scenario.from_file(p)
    names = builtin_scenarios()
    if text not in names:
        close = difflib.get_close_matches(text, names, n=1, cutoff=0.4)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ScenarioError(
            "name", f"no built-in scenario {text!r} (built-ins: {', '.join(names)}){hint}"
        )
    res = resources.files("navsym") / "scenarios" / f"{text}.toml"
    return Scenario.from_toml(res.read_text(encoding="utf-8"))
