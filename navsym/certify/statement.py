"""What a certificate claims, read from an untrusted file and checked before anything is re-verified.

Two steps, shared by every re-check engine (the arb re-check of :mod:`navsym.certify.arb` calls both
at its start; another engine calls them the same way):

* :func:`read_certificate` opens ``certificate.npz`` as untrusted input: a regular file only (never
  a FIFO or a device, which could block or never end), bounded file size, member count and declared
  decompressed sizes, checked *before* anything is decompressed; only the members the format
  defines are read, with ``allow_pickle=False``; the header is parsed by :func:`parse_header`
  (bounded length and nesting, no NaN/Infinity, integers of at most 18 digits).
* :func:`validate_statement` turns the header into a :class:`Statement` and refuses statements that
  prove nothing or that the certifier itself would refuse (docs/certificate.md, "The statement and
  its sanity checks"): an empty or measure-zero region (navsym must exhibit an interior point,
  verified in exact rational arithmetic), epsilon or a boundary clearance that leave no room in
  the workspace, a domain that does not cover the region (checked by the engine with the
  coordinates), constants outside the documented ranges, more agents than ``navsym certify``
  accepts.

Every refusal is a :class:`StatementError` (a ``ValueError``) of one line naming the field.

Example
-------
>>> parse_header('{"a": [1, 2.5]}')
{'a': [1, 2.5]}
>>> parse_header('[' * 100 + ']' * 100)
Traceback (most recent call last):
...
navsym.certify.statement.StatementError: header: JSON nested deeper than 32 levels
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import stat
import zipfile
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..scenario import K_RANGE as _SCENARIO_K_RANGE

__all__ = ["K_RANGE", "LIMITS", "MAX_AGENTS", "Statement", "StatementError", "load_statement", "parse_header",
           "read_certificate", "validate_statement"]

FORMAT = "navsym.certificate/1"

#: More agents than this: ``navsym certify`` refuses the scenario, and a certificate claiming it is
#: refused before any work (the domain has N n coordinates; beyond ~30 agents no branch and bound
#: of this kind closes, and exact checks of the header grow as N^3).
MAX_AGENTS = 32

#: The k a statement may cover: :data:`navsym.scenario.K_RANGE`, the loader's documented range
#: (``navsym certify --k`` accepts the same).
K_RANGE = _SCENARIO_K_RANGE

#: The statements a re-check engine knows: code -> what it claims.  Other statements (e.g. safe
#: sets) register here with what they claim, so every engine validates them the same way.
STATEMENTS: dict[str, str] = {
    "S": "S(q) > 0", "P": "P_i(q) > 0 for every agent i",
    "safe_set": "every closed-loop run from the safe set reaches the formation without contact",
}

#: Limits on an untrusted certificate file (docs/certificate.md).  ``nodes``: entries of ``split``
#: (the 2.4 M-leaf certificate of the README has 4.8 M); the re-check keeps about 0.6 KB per leaf
#: and arb checks ~2500 leaves per CPU second, so the limit means ~2.5 GB and ~30 CPU min at most.
LIMITS = {
    "file_bytes": 1 << 30,
    "members": 16,
    "header_bytes": 4 << 20,
    "nodes": 1 << 23,
    "depth": 32,
    "int_digits": 18,
}
_BASE_ARRAYS = ("header", "split", "rule", "bound", "info")
#: the members read: the format's arrays, the embedded certificate of rule 4 (``interior_*``) and the
#: chain of the aggregate-bound certificate (``links``)
_ARRAYS = _BASE_ARRAYS + tuple(f"interior_{a}" for a in _BASE_ARRAYS) + ("links",)
#: bytes per entry of each array (the largest dtype the format allows), for the decompressed-size limit
_ENTRY_BYTES = {"split": 8, "rule": 8, "bound": 8, "info": 24, "links": 24,
                "interior_split": 8, "interior_rule": 8, "interior_bound": 8, "interior_info": 24}
_BYTES_PER_LEAF = 600
_LEAVES_PER_SECOND = 2500


class StatementError(ParameterError):
    """A certificate whose file or statement is refused (one line naming the field)."""


# -- reading ----------------------------------------------------------------------------------------
def read_certificate(path: str | Path) -> dict[str, Any]:
    """The arrays of a ``certificate.npz`` (only the members of the format), read as untrusted input.

    Raises
    ------
    StatementError
        Not a regular file, too large, too many members, a member whose declared size is above its
        limit, not a zip/npy archive, a truncated or corrupted member, an object array.
    """
    p = Path(path)
    shown = repr(str(p))
    try:
        st = os.stat(p)  # follows a symbolic link: what would be read
    except OSError as exc:
        raise StatementError(f"certificate {shown}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        from ..fsout import describe_kind

        raise StatementError(f"certificate {shown} is {describe_kind(st.st_mode)}, not a regular file")
    if st.st_size > LIMITS["file_bytes"]:
        raise StatementError(f"certificate {shown}: {st.st_size} bytes, above the limit of {LIMITS['file_bytes']}")
    out: dict[str, Any] = {}
    try:
        with open(p, "rb") as f, zipfile.ZipFile(f) as zf:
            infos = zf.infolist()
            if len(infos) > LIMITS["members"]:
                raise StatementError(f"certificate {shown}: {len(infos)} members, at most {LIMITS['members']}")
            by_name = {i.filename: i for i in infos}
            for key in _ARRAYS:
                info = by_name.get(f"{key}.npy")
                if info is None:
                    continue
                limit = LIMITS["header_bytes"] if key.endswith("header") else \
                    _ENTRY_BYTES[key] * LIMITS["nodes"] + 4096
                if info.file_size > limit:
                    nodes = info.file_size // _ENTRY_BYTES.get(key, 1)
                    raise StatementError(
                        f"certificate {shown}: member {key} declares {info.file_size} bytes, above the limit of "
                        f"{limit} (about {nodes:.3g} entries would need ~{nodes * _BYTES_PER_LEAF / 2**30:.3g} GiB "
                        f"and ~{nodes / _LEAVES_PER_SECOND / 60:.3g} CPU min to re-check)")
                with zf.open(info) as m:
                    arr = np.lib.format.read_array(m, allow_pickle=False)
                if arr.dtype.hasobject:
                    raise StatementError(f"certificate {shown}: member {key} is an object array")
                out[key] = arr
    except StatementError:
        raise
    except Exception as exc:  # untrusted bytes: BadZipFile, zlib.error, EOFError, ValueError, TypeError, ...
        raise StatementError(f"certificate {shown}: cannot read it as a navsym certificate (an npz archive): "
                             f"{type(exc).__name__}: {str(exc)[:200]}") from None
    if "split" in out and out["split"].size > LIMITS["nodes"]:
        n = int(out["split"].size)
        raise StatementError(f"certificate {shown}: {n} tree nodes need ~{n / 2 * _BYTES_PER_LEAF / 2**30:.3g} GiB "
                             f"to re-check; at most {LIMITS['nodes']}")
    return out


def payload_digest(header: dict[str, Any], arrays: dict[str, Any]) -> str:
    """SHA-256 of a certificate's content: its header (canonical JSON, without ``payload_sha256``)
    and every array but the header (name, dtype, shape and bytes, in name order).  The writer
    stores it in the header as ``payload_sha256``; every re-check recomputes it (docs/certificate.md):
    a file changed after it was written (a flipped bit that still decompresses, an edited array or
    header field) is reported, whatever its leaves say."""
    h = {k: v for k, v in header.items() if k != "payload_sha256"}
    m = hashlib.sha256(json.dumps(h, sort_keys=True, allow_nan=False).encode())
    for name in sorted(arrays):
        if name == "header":
            continue
        a = np.ascontiguousarray(arrays[name])
        m.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        m.update(a.tobytes())
    return m.hexdigest()


def seal(header: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
    """``header`` with its ``payload_sha256`` (computed on the header as it will be read back)."""
    h = json.loads(json.dumps(header, allow_nan=False))
    h["payload_sha256"] = payload_digest(h, arrays)
    return h


def payload_problem(arrays: dict[str, Any]) -> str | None:
    """None when the stored ``payload_sha256`` matches the content, else one line saying why not
    (a certificate without the field is reported as unsealed: its content cannot be checked)."""
    try:
        h = parse_header(arrays["header"])
    except (StatementError, KeyError):
        return None  # the header's own checks report it
    want = h.get("payload_sha256")
    if want is None:
        return "payload: no payload_sha256 in the header (an unsealed certificate: its content is not verified)"
    if not isinstance(want, str) or want != payload_digest(h, arrays):
        return ("payload: the content does not match the header's payload_sha256 (the file was changed after "
                "it was written)")
    return None


def _depth_ok(text: str, limit: int) -> bool:
    """Nesting depth of JSON text (brackets outside strings) at most ``limit``; linear, no recursion."""
    depth = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return False
        elif ch in "]}":
            depth -= 1
    return True


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > LIMITS["int_digits"]:
        raise StatementError(f"header: an integer of {len(text)} digits (at most {LIMITS['int_digits']})")
    return int(text)


def _no_constant(name: str) -> Any:
    raise StatementError(f"header: {name} is not a number a statement may hold")


def parse_header(raw: Any) -> dict[str, Any]:
    """The header JSON object, parsed with bounded length, depth and integers, without NaN/Infinity."""
    if isinstance(raw, np.ndarray):
        if raw.shape != () or raw.dtype.kind not in "US":
            raise StatementError(f"header: expected a 0-d string array, got dtype {raw.dtype} shape {raw.shape}")
        raw = raw[()]
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    if not isinstance(raw, str):
        raise StatementError(f"header: expected a JSON string, got {type(raw).__name__}")
    if len(raw) > LIMITS["header_bytes"]:
        raise StatementError(f"header: {len(raw)} characters, at most {LIMITS['header_bytes']}")
    if not _depth_ok(raw, LIMITS["depth"]):
        raise StatementError(f"header: JSON nested deeper than {LIMITS['depth']} levels")
    try:
        h = json.loads(raw, parse_int=_bounded_int, parse_constant=_no_constant)
    except StatementError:
        raise
    except (ValueError, RecursionError) as exc:
        raise StatementError(f"header: not one JSON object ({str(exc)[:120]})") from None
    if not isinstance(h, dict):
        raise StatementError("header: not a JSON object")
    return h


# -- the statement --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Statement:
    """What a certificate claims: ``kind`` on ``region`` of ``scenario`` for every k in [k_lo, k_hi].

    ``interior_point`` is a configuration strictly inside the region (every constraint strict and
    gamma_d > gamma_min, verified in exact rational arithmetic): the claim is about a set of
    positive measure, not a vacuous one.
    """

    kind: str
    scenario: Any
    scenario_hash: str
    k_lo: float
    k_hi: float | None
    k_coordinate: str | None
    coordinates: str
    region: Any
    domain_lo: tuple[float, ...]
    domain_hi: tuple[float, ...]
    gamma_min: float
    interior_point: tuple[tuple[float, ...], ...]
    #: statement "safe_set" only: {"level", "centroid", "centroid_margin", "alpha", "M"} (docs/certificate.md)
    safe_set: dict[str, Any] | None = None
    #: the aggregate-bound certificate only (kind "aggregate"): {"links", "laplacian_floor", "gamma_max"}
    aggregate: dict[str, Any] | None = None

    @property
    def scenario_name(self) -> str:
        return self.scenario.name

    def covers_k(self, k: float) -> bool:
        return self.k_lo <= k and (self.k_hi is None or k <= self.k_hi)

    def k_text(self) -> str:
        if self.k_hi is None:
            return f"every k >= {self.k_lo!r}"
        if self.k_hi == self.k_lo:
            return f"k = {self.k_lo!r}"
        return f"every k in [{self.k_lo!r}, {self.k_hi!r}]"

    def describe(self) -> str:
        """One line: the claim, k, region, coordinates, scenario name and hash."""
        from ..textsafe import one_line

        r = self.region
        b = r.boundary_margin
        box = "" if r.box is None else f", every coordinate in [{r.box[0]:g}, {r.box[1]:g}]"
        if self.aggregate is not None:
            return (f"{STATEMENTS[self.kind]} (statement {self.kind}, the aggregate bound) for {self.k_text()} "
                    f"(strictly above), where gamma_d > 0, on the region epsilon = {r.epsilon!r} (every pairwise, "
                    f"obstacle and boundary distance) of scenario {one_line(self.scenario_name)!r} "
                    f"(sha256 {self.scenario_hash})")
        if self.safe_set is not None:
            ss = self.safe_set
            return (f"{STATEMENTS[self.kind]} (statement safe_set) for {self.k_text()}: the set phi~ < "
                    f"{ss['level']!r} with the centroid within {ss['centroid_margin']!r} of "
                    f"{tuple(ss['centroid'])!r} (docs/maths.md section 10), walked with inter-agent clamp "
                    f"epsilon = {r.epsilon!r} in {self.coordinates} coordinates, of scenario "
                    f"{one_line(self.scenario_name)!r} (sha256 {self.scenario_hash})")
        return (f"{STATEMENTS.get(self.kind, self.kind)} (statement {self.kind}) for {self.k_text()}, where "
                f"gamma_d > {self.gamma_min!r}, on the region epsilon = {r.epsilon!r}, boundary clearance "
                f"{b!r}{box} ({self.coordinates} coordinates) of scenario {one_line(self.scenario_name)!r} "
                f"(sha256 {self.scenario_hash})")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "claim": STATEMENTS.get(self.kind, self.kind),
                "scenario": {"name": self.scenario_name, "hash": self.scenario_hash,
                             "n_agents": self.scenario.n_agents, "dim": self.scenario.dim},
                "k": {"lo": self.k_lo, "hi": self.k_hi}, "k_coordinate": self.k_coordinate,
                "coordinates": self.coordinates, "region": self.region.to_dict(),
                "boundary_clearance": self.region.boundary_margin, "gamma_min": self.gamma_min,
                "domain": {"lo": list(self.domain_lo), "hi": list(self.domain_hi)},
                "interior_point": [list(p) for p in self.interior_point],
                **({"safe_set": dict(self.safe_set)} if self.safe_set is not None else {}),
                **({"aggregate": dict(self.aggregate)} if self.aggregate is not None else {}),
                "text": self.describe()}


def _finite(name: str, v: Any, lo: float | None = None, hi: float | None = None, strict_lo: bool = False,
            allow_none: bool = False) -> float | None:
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise StatementError(f"header field {name!r}: a number, got {str(v)[:60]!r}")
    x = float(v)
    if not math.isfinite(x):
        raise StatementError(f"header field {name!r}: a finite number, got {x!r}")
    if lo is not None and (x < lo or (strict_lo and x == lo)):
        raise StatementError(f"header field {name!r}: must be {'>' if strict_lo else '>='} {lo:g}, got {x!r}")
    if hi is not None and x > hi:
        raise StatementError(f"header field {name!r}: must be <= {hi:g}, got {x!r}")
    return x


def validate_statement(header: dict[str, Any]) -> Statement:
    """The :class:`Statement` of a parsed header, or :class:`StatementError` (see the module docstring).

    The checks that need the scenario's exact geometry beyond this (the domain covering the
    region's image, ``gamma_min`` against min gamma_d, the Laplacian floor) stay with the engine,
    which knows its coordinates; this function refuses what is malformed or vacuous.
    """
    from ..region import Region, RegionError
    from ..scenario import Scenario

    if not isinstance(header, dict):
        raise StatementError("header: not a JSON object")
    if header.get("format") != FORMAT:
        raise StatementError(f"header field 'format': expected {FORMAT!r}, got {str(header.get('format'))[:60]!r}")
    if header.get("kind") == "aggregate":
        return _aggregate_statement(header)
    kind = header.get("statement")
    if kind not in STATEMENTS:
        raise StatementError(f"header field 'statement': one of {', '.join(sorted(STATEMENTS))}, got "
                             f"{str(kind)[:60]!r}")
    raw_sc = header.get("scenario")
    agents = raw_sc.get("agents") if isinstance(raw_sc, dict) else None
    if isinstance(agents, list) and len(agents) > MAX_AGENTS:  # before any work on the scenario
        raise StatementError(f"header field 'scenario': {len(agents)} agents; navsym certify accepts at most "
                             f"{MAX_AGENTS}")
    try:
        sc = Scenario.from_dict(raw_sc)
    except (ValueError, TypeError) as exc:
        raise StatementError(f"header field 'scenario': {str(exc)[:200]}") from None
    h_hash = header.get("scenario_hash")
    if h_hash != sc.content_hash():
        raise StatementError(f"header field 'scenario_hash': does not match the scenario ({str(h_hash)[:70]!r} != "
                             f"{sc.content_hash()!r})")
    reg = header.get("region")
    if not isinstance(reg, dict):
        raise StatementError(f"header field 'region': expected an object, got {str(reg)[:60]!r}")
    unsupported = [key for key in ("delta", "gamma_floor", "grad_floor") if reg.get(key) is not None]
    if unsupported:
        raise StatementError(f"header field 'region': {', '.join(unsupported)} not supported by certificate format 1 "
                             "(navsym certify refuses them)")
    eps = _finite("region.epsilon", reg.get("epsilon"), 0.0, strict_lo=True)
    b = _finite("region.boundary_clearance", reg.get("boundary_clearance"), 0.0, allow_none=True)
    b_eff = eps if b is None else b
    if not eps < sc.R:
        raise StatementError(f"header field 'region.epsilon': {eps!r} leaves no room in a workspace of R = {sc.R!r} "
                             "(navsym certify refuses epsilon >= R)")
    if not b_eff < sc.R:
        raise StatementError(f"header field 'region': boundary clearance {b_eff!r} >= R = {sc.R!r}: empty region")
    box = reg.get("box")
    if box is not None:
        if not (isinstance(box, list) and len(box) == 2):
            raise StatementError(f"header field 'region.box': [lo, hi] or null, got {str(box)[:60]!r}")
        _finite("region.box[0]", box[0])
        _finite("region.box[1]", box[1])
    try:
        region = Region.from_dict(reg)
    except (RegionError, ValueError, TypeError) as exc:
        raise StatementError(f"header field 'region': {str(exc)[:200]}") from None
    k = header.get("k")
    if not isinstance(k, dict) or "lo" not in k:
        raise StatementError(f"header field 'k': expected {{'lo': float, 'hi': float or null}}, got {str(k)[:60]!r}")
    k_lo = _finite("k.lo", k.get("lo"), K_RANGE[0], K_RANGE[1])
    k_hi = _finite("k.hi", k.get("hi"), k_lo, K_RANGE[1], allow_none=True)
    k_coord = header.get("k_coordinate")
    if k_coord not in (None, "t"):
        raise StatementError(f"header field 'k_coordinate': null or 't', got {str(k_coord)[:60]!r}")
    coords = header.get("coordinates")
    if coords not in ("absolute", "relative"):
        raise StatementError(f"header field 'coordinates': 'absolute' or 'relative', got {str(coords)[:60]!r}")
    gmin = _finite("gamma_min", header.get("gamma_min"), 0.0)
    dom = header.get("domain")
    if not (isinstance(dom, dict) and isinstance(dom.get("lo"), list) and isinstance(dom.get("hi"), list)):
        raise StatementError("header field 'domain': expected {'lo': [floats], 'hi': [floats]}")
    D = (sc.n_agents - (coords == "relative")) * sc.dim + (k_coord == "t")
    if len(dom["lo"]) != D or len(dom["hi"]) != D:
        raise StatementError(f"header field 'domain': expected {D} coordinates, got {len(dom['lo'])}, {len(dom['hi'])}")
    lo = tuple(_finite(f"domain.lo[{i}]", v) for i, v in enumerate(dom["lo"]))
    hi = tuple(_finite(f"domain.hi[{i}]", v) for i, v in enumerate(dom["hi"]))
    if not all(a < c for a, c in zip(lo, hi)):
        raise StatementError("header field 'domain': need lo < hi in every coordinate (a flat domain covers a "
                             "set of measure zero)")
    safe = None
    if kind == "safe_set":  # the set must be non-empty: the formation at the certified centroid lies in it
        level = _finite("level", header.get("level"), 0.0, strict_lo=True)
        alpha = _finite("alpha", header.get("alpha"), 0.0, strict_lo=True)
        M = _finite("M", header.get("M"), 0.0)
        cen = header.get("centroid")
        if not (isinstance(cen, list) and len(cen) == sc.dim):
            raise StatementError(f"header field 'centroid': expected {sc.dim} numbers, got {str(cen)[:60]!r}")
        cen = [_finite(f"centroid[{i}]", v) for i, v in enumerate(cen)]
        margin = _finite("centroid_margin", header.get("centroid_margin"), 0.0, strict_lo=True)
        if coords != "relative" or k_hi != k_lo:
            raise StatementError("statement safe_set: relative coordinates and a single k (lo = hi) expected")
        safe = {"level": level, "alpha": alpha, "M": M, "centroid": cen, "centroid_margin": margin}
    point = interior_point(sc, region, gmin)
    if point is None:
        raise StatementError(f"header field 'region': no configuration strictly inside the region was found "
                             f"({region.describe(sc)}): it is empty or of measure zero, so the statement proves "
                             "nothing; refused")
    return Statement(kind, sc, sc.content_hash(), k_lo, k_hi, k_coord, coords, region, lo, hi, gmin,
                     tuple(tuple(float(x) for x in row) for row in point), safe)


def _aggregate_statement(header: dict[str, Any]) -> Statement:
    """The statement of an aggregate-bound certificate (docs/certificate.md, ``kind: "aggregate"``):
    S > 0 for every k > K on the clearance region epsilon."""
    from ..region import Region
    from ..scenario import Scenario

    raw_sc = header.get("scenario")
    agents = raw_sc.get("agents") if isinstance(raw_sc, dict) else None
    if isinstance(agents, list) and len(agents) > MAX_AGENTS:
        raise StatementError(f"header field 'scenario': {len(agents)} agents; at most {MAX_AGENTS}")
    try:
        sc = Scenario.from_dict(raw_sc)
    except (ValueError, TypeError) as exc:
        raise StatementError(f"header field 'scenario': {str(exc)[:200]}") from None
    if header.get("scenario_hash") != sc.content_hash():
        raise StatementError("header field 'scenario_hash': does not match the scenario")
    if header.get("statement") != "S":
        raise StatementError(f"header field 'statement': 'S' for an aggregate-bound certificate, got "
                             f"{str(header.get('statement'))[:60]!r}")
    reg = header.get("region")
    eps = _finite("region.epsilon", reg.get("epsilon") if isinstance(reg, dict) else None, 0.0, strict_lo=True)
    if not eps < sc.R:
        raise StatementError(f"header field 'region.epsilon': {eps!r} >= R = {sc.R!r}: empty region")
    k = header.get("k")
    if not isinstance(k, dict):
        raise StatementError("header field 'k': expected {'lo': K, 'hi': null}")
    k_lo = _finite("k.lo", k.get("lo"), K_RANGE[0], K_RANGE[1])
    if k.get("hi") is not None:
        raise StatementError("header field 'k.hi': null (every k above K) for an aggregate-bound certificate")
    region = Region(epsilon=eps, boundary_clearance=eps)
    point = interior_point(sc, region, 0.0)
    if point is None:
        raise StatementError(f"header field 'region': no configuration strictly inside the region was found "
                             f"({region.describe(sc)}): it is empty or of measure zero; refused")
    agg = {"laplacian_floor": header.get("laplacian_floor"), "gamma_max": header.get("gamma_max")}
    return Statement("S", sc, sc.content_hash(), k_lo, None, None, "none", region, (), (), 0.0,
                     tuple(tuple(float(x) for x in row) for row in point), None, agg)


def _q(x: float) -> Fraction:
    return Fraction(float(x))


def strictly_inside(scenario: Any, region: Any, q: np.ndarray, gamma_min: float) -> bool:
    """Whether ``q`` satisfies every constraint of ``region`` strictly and gamma_d(q) > gamma_min, exactly.

    The floats of ``q`` and of the scenario are read as the rationals they are; no rounding.  A
    point with every (continuous) constraint strict has a ball around it inside the region, so the
    region has positive measure.
    """
    N, n = scenario.n_agents, scenario.dim
    Q = [[_q(q[i][m]) for m in range(n)] for i in range(N)]
    eps2 = _q(region.epsilon) ** 2
    rb = _q(scenario.R) - _q(region.boundary_margin)
    if rb <= 0:
        return False

    def d2(a, c):
        return sum((a[m] - c[m]) ** 2 for m in range(n))

    zero = [Fraction(0)] * n
    for i in range(N):
        if not d2(Q[i], zero) < rb * rb:
            return False
        if region.box is not None and not all(_q(region.box[0]) < x < _q(region.box[1]) for x in Q[i]):
            return False
        for j in range(i + 1, N):
            if not d2(Q[i], Q[j]) > eps2:
                return False
        for p in scenario.obstacles:
            if not d2(Q[i], [_q(v) for v in p]) > eps2:
                return False
    gamma = Fraction(0)
    for i, j, c in scenario.edges:
        gamma += sum((Q[i][m] - Q[j][m] - _q(c[m])) ** 2 for m in range(n))
    return gamma > _q(gamma_min)


def interior_point(scenario: Any, region: Any, gamma_min: float, samples: int = 64,
                   seed: int = 0) -> np.ndarray | None:
    """A configuration strictly inside ``region`` (exactly verified), or None if none was found.

    Candidates: the scenario's start positions, then up to ``samples`` random draws of the region's
    own sampler (uniform in the ball of radius R - b per agent, rejection of the other constraints,
    a bounded number of draws).  None does not prove the region empty; a certificate whose region
    has no point navsym can find is refused as (probably) vacuous.
    """
    from ..region import RegionError

    cands = [np.asarray(scenario.positions, dtype=float)]
    try:
        cands += list(region.sample(scenario, samples, method="random", seed=seed, max_draws=8))
    except RegionError:
        pass
    for q in cands:
        if strictly_inside(scenario, region, q, gamma_min):
            return q
    return None


def load_statement(path: str | Path) -> Statement:
    """:func:`read_certificate`, :func:`parse_header` and :func:`validate_statement` of a file."""
    arrays = read_certificate(path)
    if "header" not in arrays:
        raise StatementError(f"certificate {str(path)!r}: no header member")
    return validate_statement(parse_header(arrays["header"]))
