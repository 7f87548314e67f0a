"""The fast certificate re-check: an independent evaluator in C on FLINT's arb ball arithmetic.

``navsym certify --recheck FILE`` verifies a certificate (docs/certificate.md) with this engine
by default (``--recheck-engine fast``); ``--recheck-engine arb`` runs the python-flint reference
(:mod:`navsym.certify.arb`), against which this one is tested leaf by leaf.

What is independent of what
---------------------------
* The evaluator is C generated from ``navsym/templates/recheck.c.j2`` (rendered with the
  scenario's agents, edges, offsets, obstacles, R, d and lambda) and derived from the definitions
  of docs/maths.md; it shares no code with the certifier (``navsym.certify.interval``,
  ``navsym.certify.cinterval`` and their generated C, the CasADi model).  It follows the
  python-flint reference's enclosures operation by operation with the same arb functions at the
  same precision (:data:`navsym.certify.arb.PRECISION` bits), so both decide every leaf alike:
  rules 0 (with the clamp of the squared distances to the region, the check of the claimed
  bound at the box centre and the subdivision of a leaf whose enclosure is too wide), 1 (each
  type), 2 and 3 (the laplacian-floor inequality), relative and absolute coordinates,
  statements S and P, a k interval or the t = 1/k coordinate.
* The header checks (check 1 of docs/certificate.md: scenario hash, coordinates, domain,
  gamma_min exactly in rationals, the laplacian floor by exact rational elimination) and the tree
  replay (check 2) are the reference's own Python functions, run once per certificate.
* Leaves whose rule code the C does not know (codes >= 4, added by later rules) go to the
  python-flint reference, so the verdict is always defined.  Leaves the C rejects are re-checked
  by the reference as well (at most :data:`MAX_CONFIRM` of them), which supplies the failure
  message; a leaf the reference accepts is accepted (both evaluators are rigorous) and counted
  as ``disputed``, so the verdict never depends on which engine ran.

Library: FLINT 3 (arb merged, ``<flint/arb.h>``, ``-lflint``) or FLINT 2 with the separate arb
2.x (Debian bookworm ``libflint-arb-dev``: ``<arb.h>``, ``-lflint-arb -lflint``), whichever
compiles.  Without either, :func:`recheck_certificate` falls back to the python-flint re-check
and says so in one line on stderr.  The library is compiled with gcc at first use into navsym's
compile cache, keyed by a SHA-256 of the source, the flags and the compiler's identity.

Speed.  Each leaf is decided in two stages (docs/certificate.md, "The two re-check engines"): a
pre-pass in IEEE double intervals (outward by one ulp per operation, exp and log from the basic
operations) that only ever accepts, then, where it cannot, the arb evaluation that decides as the
reference.  Measured on the ``--find-k`` certificates of triangle_complete (279 k and 2.4 M
leaves; ``benchmarks/bench_recheck.py --engines``, one core, CPU seconds, a loaded machine): the
python-flint reference 860-970 leaves/s, the C with arb only about 5 500 leaves/s (the reference's
arb operations without the interpreter), the C as it runs 45 000-70 000 leaves/s (the pre-pass
closes 97-99 % of the enclosures).  Certificates whose rule-3 leaves must be bisected (absolute
coordinates, boundary term active) gain less (about 2x over arb-only C): every bisection node the
pre-pass cannot close is evaluated in arb too, as the reference's procedure requires.

Why arb and not MPFI.  Measured in C (``bench_recheck.py --engines``, one core): a ball/interval
multiply-add costs about 210 ns in arb (with the construction of the ball) and 130 ns in MPFI, but
log + exp 460 ns in arb against 8 700 ns in MPFI; the hot path is now the double pre-pass, and what
is left to the library must decide as the reference does, which is arb: python-flint's methods are
arb's C functions, so the same calls at the same precision give the same balls.

Example
-------
>>> r = recheck_certificate("certificate.npz")     # doctest: +SKIP
>>> r.engine, r.ok                                  # doctest: +SKIP
('fast', True)
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import build as _build
from ..errors import BuildError, ParameterError
from ..scenario import Scenario
from . import arb as _ref

__all__ = ["recheck_certificate", "FastRecheckResult", "available", "library_for", "MAX_CONFIRM"]

#: At most this many leaves rejected by the C evaluator are re-checked by the reference.
MAX_CONFIRM = 200

_TEMPLATE = "recheck.c.j2"
_CFLAGS = ["-O2", "-fPIC", "-shared", "-fno-fast-math"]
#: (include line, libraries) per arb flavour, tried in this order
_FLAVOURS = (("<flint/arb.h>", ["-lflint", "-lgmp", "-lmpfr", "-lm"]),
             ("<arb.h>", ["-lflint-arb", "-lflint", "-lgmp", "-lmpfr", "-lm"]))


@dataclasses.dataclass
class FastRecheckResult(_ref.RecheckResult):
    """:class:`navsym.certify.arb.RecheckResult` with the engine that ran.

    ``engine`` is "fast" (the C evaluator decided the leaves) or "arb" (the python-flint
    reference, the fallback); ``deferred`` leaves (unknown rule codes) and ``disputed`` leaves
    (rejected by the C, accepted by the reference) were decided by the reference; ``prepass``
    counts the enclosures closed by the double-interval pre-pass (the others by arb); ``workers``
    is the number of processes that checked leaves.
    """

    engine: str = "fast"
    prepass: int = 0
    deferred: int = 0
    disputed: int = 0
    workers: int = 1
    fallback_reason: str = ""

    def summary(self) -> str:
        line = super().summary()
        if self.engine == "fast":
            line = line.replace("verified in arb", "verified by the fast C engine (double-interval pre-pass: "
                                f"{self.prepass} of {self.evaluations} enclosures; arb: the rest)")
            extra = []
            if self.deferred:
                extra.append(f"{self.deferred} leaves with rule codes unknown to the C checked by the reference")
            if self.disputed:
                extra.append(f"{self.disputed} leaves rejected by the C accepted by the reference")
            if extra:
                line += " [" + "; ".join(extra) + "]"
        return line


# ---------------------------------------------------------------------------------------------
# the generated C
# ---------------------------------------------------------------------------------------------

def _hex(v: float) -> str:
    v = float(v)
    if not math.isfinite(v):
        raise ParameterError(f"scenario value {v!r}: not finite")
    return v.hex()


@functools.lru_cache(maxsize=1)
def _environment():
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("navsym", "templates"), autoescape=False,
                              keep_trailing_newline=True, undefined=jinja2.StrictUndefined)


def generate_c(sc: Scenario, arb_header: str = "<arb.h>", prec: int = _ref.PRECISION) -> str:
    """The C source of the evaluator for scenario ``sc`` (rendered from the jinja2 template)."""
    lam_default = sc.lam_override is None or sc.lam_is_default
    return _environment().get_template(_TEMPLATE).render(
        name=re.sub(r"[^A-Za-z0-9_.-]", "_", sc.name)[:60], hash=sc.content_hash()[:16],
        arb_header=arb_header, prec=int(prec), N=sc.n_agents, n=sc.dim,
        edges=[(int(i), int(j), [_hex(x) for x in c]) for i, j, c in sc.edges],
        obstacles=[[_hex(x) for x in p] for p in sc.obstacles],
        R=_hex(sc.R), d=_hex(sc.d), lam_default=int(lam_default),
        lam_value=_hex(0.0 if lam_default else sc.lam_override),
        rule3_extra_depth=int(_ref.RULE3_EXTRA_DEPTH))


def _cc() -> str | None:
    cc = _build._compiler()
    return cc if shutil.which(cc) else None


@functools.lru_cache(maxsize=1)
def _flavour() -> tuple[str, list[str]] | str:
    """The arb flavour that compiles and links here, or a one-line reason why none does."""
    cc = _cc()
    if cc is None:
        return "no C compiler found (set NAVSYM_CC)"
    with tempfile.TemporaryDirectory(prefix="navsym-arbprobe-") as tmp:
        src = Path(tmp) / "probe.c"
        for header, libs in _FLAVOURS:
            src.write_text(f"#include {header}\nint main(void) {{ arb_t x; arb_init(x); arb_clear(x); return 0; }}\n")
            try:
                out = subprocess.run([cc, str(src), "-o", str(Path(tmp) / "probe"), *libs],
                                     capture_output=True, text=True, timeout=120)
            except (OSError, subprocess.TimeoutExpired):
                continue
            if out.returncode == 0:
                return header, libs
    return ("FLINT's arb is not installed for C (Debian: apt-get install libflint-arb-dev, or "
            "libflint-dev with FLINT >= 3)")


def available() -> str | None:
    """None if the fast engine can be built here, else the reason (one line)."""
    f = _flavour()
    return f if isinstance(f, str) else None


def _compile(source: str, libs: list[str], cache: str | os.PathLike | None = None) -> Path:
    cc = _cc()
    if cc is None:
        raise BuildError("the fast re-check needs a C compiler (set NAVSYM_CC)")
    cc_id = _build._compiler_id(cc)
    key = hashlib.sha256(json.dumps({"kind": "navsym.certify.fastcheck", "source": source, "flags": _CFLAGS,
                                     "libs": libs, "cc": cc_id}, sort_keys=True).encode()).hexdigest()
    root = _build.cache_dir(cache)
    root.mkdir(parents=True, exist_ok=True)
    entry = root / ("rc-" + key[:32])
    lib = entry / _build._LIB
    if entry.exists():
        if _build._entry_valid(entry, key, source):
            return lib
        _build._discard(entry)
    with _build.staged_entry(root) as work:
        (work / _build._SRC).write_text(source)
        cmd = [cc, *_CFLAGS, str(work / _build._SRC), "-o", str(work / _build._LIB), *libs]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode != 0:
            raise BuildError(f"compiling the fast re-check failed: {' '.join(cmd)} exited with {out.returncode}",
                             stderr=out.stderr)
        _build.install_entry(work, entry, {"key": key, "cc": cc_id, "flags": _CFLAGS, "libs": libs,
                                           "lib_sha256": _build._sha256_file(work / _build._LIB)}, source)
    return lib


class _Lib:
    """The loaded shared library of one scenario."""

    def __init__(self, path: Path):
        self.path = path
        self.dll = ctypes.CDLL(str(path))
        P, I, D = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self.dll.nsr_setup.argtypes = [I, I, I, I, D, D, D, D, I, I, I, D, I, P]
        self.dll.nsr_setup.restype = I
        self.dll.nsr_check.argtypes = [I, P, P, P, P, P, P, P]
        self.dll.nsr_check.restype = I
        self.dll.nsr_arb_version.restype = ctypes.c_char_p
        self.dll.nsr_prepass.argtypes = [I]
        self.dll.nsr_enclose_d.argtypes = [P, P, P]
        self.dll.nsr_enclose_d.restype = I
        self.dll.nsr_explog.argtypes = [D, P]

    def setup(self, cx: dict[str, Any]) -> None:
        """Pass the certificate's context to the library (its state is global to the loaded library,
        shared by every :class:`_Lib` of the same file: so it is set before every check)."""
        scale = np.ascontiguousarray(cx["scale"], dtype=np.float64)
        k_hi_inf = math.isinf(cx["k_hi"])
        lap = cx["laplacian_floor"]
        rc = self.dll.nsr_setup(int(cx["coordinates"] == "absolute"), int(cx["statement"] == "P"),
                                int(cx["t_coordinate"]), int(cx["D"]), float(cx["epsilon"]),
                                float(cx["boundary_clearance"]), float(cx["k_lo"]),
                                0.0 if k_hi_inf else float(cx["k_hi"]), int(k_hi_inf),
                                int(cx["max_subdivision"]), int(lap is not None),
                                0.0 if lap is None else float(lap), int(bool(cx["offsets_consistent"])),
                                scale.ctypes.data)
        if rc != 0:
            raise BuildError("the fast re-check library does not match the certificate's dimensions")

    def prepass(self, on: bool) -> None:
        """Switch the double-interval pre-pass on (the default) or off (arb only)."""
        self.dll.nsr_prepass(int(bool(on)))

    def enclose_double(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, float, float]:
        """The pre-pass's enclosure over box ∩ region (after :meth:`setup`): (code, lower, upper),
        code 0 proved > 0, 1 an enclosure, 2 none, 3 no point of the region."""
        lo = np.ascontiguousarray(lo, dtype=np.float64)
        hi = np.ascontiguousarray(hi, dtype=np.float64)
        out = np.zeros(2)
        rc = self.dll.nsr_enclose_d(lo.ctypes.data, hi.ctypes.data, out.ctypes.data)
        return int(rc), float(out[0]), float(out[1])

    def explog(self, x: float) -> tuple[float, float, float, float, bool]:
        """The pre-pass's enclosures of exp(x) and log(x) (after :meth:`setup`): (exp lo, exp hi,
        log lo, log hi, failed)."""
        out = np.zeros(5)
        self.dll.nsr_explog(float(x), out.ctypes.data)
        return float(out[0]), float(out[1]), float(out[2]), float(out[3]), bool(out[4])

    def check(self, LO: np.ndarray, HI: np.ndarray, rule: np.ndarray, bound: np.ndarray, info: np.ndarray):
        L = len(rule)
        LO = np.ascontiguousarray(LO, dtype=np.float64)
        HI = np.ascontiguousarray(HI, dtype=np.float64)
        rule = np.ascontiguousarray(rule, dtype=np.int32)
        bound = np.ascontiguousarray(bound, dtype=np.float64)
        info = np.ascontiguousarray(info, dtype=np.int32).reshape(L, 3)
        res = np.zeros(L, dtype=np.int32)
        stats = np.zeros(3, dtype=np.int64)
        self.dll.nsr_check(L, LO.ctypes.data, HI.ctypes.data, rule.ctypes.data, bound.ctypes.data,
                           info.ctypes.data, res.ctypes.data, stats.ctypes.data)
        return res, stats


def library_for(sc: Scenario, cache: str | os.PathLike | None = None,
                flavour: tuple[str, list[str]] | None = None) -> _Lib:
    """Compile (or find in the cache) and load the evaluator of scenario ``sc``.

    Raises
    ------
    BuildError
        FLINT's arb is not available for C, or the compilation failed.
    """
    f = _flavour() if flavour is None else flavour
    if isinstance(f, str):
        raise BuildError(f)
    header, libs = f
    return _Lib(_compile(generate_c(sc, header), libs, cache))


def _worker_lib(cx: dict[str, Any]) -> _Lib:
    from ..executor import worker_cache

    def make() -> _Lib:
        fl = cx.get("fast_flavour")
        return library_for(Scenario.from_dict(cx["scenario"]), flavour=None if fl is None else (fl[0], list(fl[1])))

    return worker_cache(("navsym.certify.fastcheck", cx["hash"]), make)


def _check_chunk(task: tuple) -> dict[str, Any]:
    """Task function (module level, for the executor): the C verdicts of a chunk of leaves."""
    cx, start, LO, HI, rules, bounds, infos = task
    lib = _worker_lib(cx)
    lib.setup(cx)
    t0 = time.process_time()
    res, stats = lib.check(LO, HI, rules, bounds, infos)
    return {"start": start, "result": res, "subdivided": int(stats[0]), "evaluations": int(stats[1]),
            "prepass": int(stats[2]), "cpu": time.process_time() - t0}


# ---------------------------------------------------------------------------------------------
# the re-check
# ---------------------------------------------------------------------------------------------

def _fields_of(r: Any) -> dict[str, Any]:
    """A dataclass's fields, shallow (its Statement holds a frozen Scenario that asdict cannot copy)."""
    return {f.name: getattr(r, f.name) for f in dataclasses.fields(r)}


def _statement_of(path: Path) -> str | None:
    """The header's statement ("aggregate" for the aggregate-bound certificate, "S+interior" for a
    certificate with rule 4's embedded certificate), or None when the header cannot be read (the
    full checks report why)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "header" not in z.files:
                return None
            h = _ref._parse_header(z["header"])
            interior = "interior_header" in z.files
    except Exception:  # noqa: BLE001 -- any damage is reported by the checks that follow
        return None
    if isinstance(h, dict) and h.get("kind") == "aggregate":
        return "aggregate"
    st = h.get("statement") if isinstance(h, dict) else None
    if interior and isinstance(st, str):
        return st + "+interior"
    return st if isinstance(st, str) else None


def _load(path: Path, max_subdivision: int):
    """Checks 1 and 2 (the reference's own header and tree functions): (cx, LO, HI, rule, bound, info)
    or a rejection line."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {key: z[key] for key in z.files}
    except (OSError, ValueError) as exc:
        raise ParameterError(f"certificate file {str(path)!r}: cannot read it as an npz archive ({exc})") from None
    missing = [key for key in ("header", "split", "rule", "bound", "info") if key not in arrays]
    if missing:
        return f"certificate: missing array(s) {', '.join(missing)}", 0
    try:
        h = _ref._parse_header(arrays["header"])
        cx = _ref._context(h)
        dom = h["domain"]
        dlo, dhi = np.asarray(dom["lo"], dtype=float), np.asarray(dom["hi"], dtype=float)
        split = arrays["split"]
        if split.dtype.kind not in "iu":
            raise _ref._Reject(f"split: expected an integer array, got dtype {split.dtype}")
        LO, HI = _ref._replay(split, dlo, dhi)
    except _ref._Reject as exc:
        return str(exc), 0
    L = len(LO)
    rule, bound, info = arrays["rule"], arrays["bound"], arrays["info"]
    if rule.shape != (L,) or bound.shape != (L,) or info.shape != (L, 3):
        return (f"rule/bound/info: shapes {rule.shape}, {bound.shape}, {info.shape} do not match "
                f"the {L} leaves of the tree (expected ({L},), ({L},), ({L}, 3))"), L
    if rule.dtype.kind not in "iu" or info.dtype.kind not in "iu" or bound.dtype.kind != "f":
        return (f"rule/bound/info: dtypes {rule.dtype}, {bound.dtype}, {info.dtype} (expected "
                "integers, float64, integers)"), L
    cx["max_subdivision"] = max_subdivision
    return cx, LO, HI, rule.astype(np.int64), bound.astype(np.float64), info.astype(np.int64)


def leaf_verdicts(path: str | Path, max_subdivision: int = _ref.DEFAULT_MAX_SUBDIVISION) -> np.ndarray:
    """The raw per-leaf codes of the C evaluator (0 verified, 1 rejected, 2 not known to the C),
    serially, without the reference's confirmation; for the tests that compare the engines."""
    loaded = _load(Path(path), max_subdivision)
    if isinstance(loaded[0], str):
        raise ParameterError(f"certificate {str(path)!r}: {loaded[0]}")
    cx, LO, HI, rule, bound, info = loaded
    lib = library_for(Scenario.from_dict(cx["scenario"]))
    lib.setup(cx)
    return lib.check(LO, HI, rule, bound, info)[0]


def recheck_certificate(path: str | Path, executor: Any = None,
                        max_subdivision: int = _ref.DEFAULT_MAX_SUBDIVISION,
                        chunk_size: int | None = None, fallback_note: bool = True) -> FastRecheckResult:
    """Re-verify a certificate with the C evaluator: the same checks, the same verdict as
    :func:`navsym.certify.arb.recheck_certificate` (which is the fallback when FLINT's arb is not
    available for C: then one line on stderr says so and ``engine`` is "arb").

    Parameters
    ----------
    path : str or Path
    executor : navsym.executor.Executor, optional
        Chunks of leaves are checked through ``executor.imap`` (serial when None).
    max_subdivision : int
        Bisection depth bound for rule-0 and rule-3 leaves.
    chunk_size : int, optional
        Leaves per task (default: about 8 tasks per worker, between 256 and 65536 leaves).

    Returns
    -------
    FastRecheckResult
    """
    if isinstance(max_subdivision, bool) or not isinstance(max_subdivision, int) or not 0 <= max_subdivision <= 30:
        raise ParameterError(f"argument max_subdivision: an integer in 0..30, got {max_subdivision!r}")
    t0 = time.perf_counter()
    p = Path(path)
    workers = 1 if executor is None else max(1, int(getattr(executor, "workers", 1)))
    statement = _statement_of(p)
    if statement not in (None, "S", "P"):  # safe_set, aggregate, rule 4's embedded proof: the reference
        r = _ref.recheck_certificate(p, executor=executor, max_subdivision=max_subdivision)
        return FastRecheckResult(**_fields_of(r), engine="arb", workers=workers,
                                 fallback_reason=f"statement {statement!r} is re-checked by the python-flint "
                                                 "reference (the fast engine covers S and P with rules 0-3)")
    reason = available()
    if reason is None:
        try:
            probe = _load(p, max_subdivision)
            if not isinstance(probe[0], str):
                library_for(Scenario.from_dict(probe[0]["scenario"]))   # compile once, in this process
        except BuildError as exc:
            reason = str(exc).splitlines()[0]
    if reason is not None:
        if fallback_note:
            print(f"navsym: note: the fast re-check is unavailable ({reason}); using the python-flint "
                  "re-check", file=sys.stderr)
        r = _ref.recheck_certificate(p, executor=executor, max_subdivision=max_subdivision)
        return FastRecheckResult(**_fields_of(r), engine="arb", workers=workers, fallback_reason=reason)

    def reject(msg: str, leaves: int = 0) -> FastRecheckResult:
        return FastRecheckResult(False, leaves, [msg], time.perf_counter() - t0, 1,
                                 max_subdivision=max_subdivision, path=str(p), workers=workers)

    if isinstance(probe[0], str):
        return reject(*probe)
    cx, LO, HI, rule, bound, info = probe
    cx = dict(cx, fast_flavour=_flavour())     # the workers need not probe the compiler again
    L = len(LO)
    if chunk_size is None:
        chunk_size = int(min(65536, max(256, math.ceil(L / (8 * workers)))))
    tasks = ((cx, s, LO[s:s + chunk_size], HI[s:s + chunk_size], rule[s:s + chunk_size],
              bound[s:s + chunk_size], info[s:s + chunk_size]) for s in range(0, L, chunk_size))
    results = map(_check_chunk, tasks) if executor is None else executor.imap(_check_chunk, tasks)
    codes = np.zeros(L, dtype=np.int32)
    subdivided = evaluations = prepass = 0
    for res in results:
        codes[res["start"]:res["start"] + len(res["result"])] = res["result"]
        subdivided += res["subdivided"]
        evaluations += res["evaluations"]
        prepass += res["prepass"]
    # the reference decides the leaves the C does not know, and confirms (and words) its rejections
    deferred = np.flatnonzero(codes == 2)
    rejected = np.flatnonzero(codes == 1)
    confirm = rejected[:MAX_CONFIRM]
    failures: list[str] = []
    n_fail = int(len(rejected) - len(confirm))
    disputed = 0
    todo = np.concatenate([deferred, confirm])
    if len(todo):
        ref_tasks = [(cx, int(r), LO[r:r + 1], HI[r:r + 1], rule[r:r + 1].astype(int),
                      bound[r:r + 1].astype(float), info[r:r + 1].astype(int)) for r in todo]
        ref = map(_ref._check_batch, ref_tasks) if executor is None else executor.imap(_ref._check_batch, ref_tasks)
        for r, out in zip(todo, ref):
            if out["failures"]:
                n_fail += 1
                if len(failures) < _ref._MAX_FAILURE_LINES:
                    failures.extend(out["failures"][:1])
            elif codes[r] == 1:
                disputed += 1
            subdivided += out["subdivided"]
            evaluations += out["evaluations"]
    if n_fail and len(failures) < _ref._MAX_FAILURE_LINES:
        for r in rejected[MAX_CONFIRM:MAX_CONFIRM + _ref._MAX_FAILURE_LINES - len(failures)]:
            failures.append(f"leaf {int(r)} (rule {int(rule[r])}): rejected by the fast evaluator "
                            f"(not re-worded by the reference: more than {MAX_CONFIRM} rejected leaves)")
    counts = {int(a): int(c) for a, c in zip(*np.unique(rule, return_counts=True))}
    res = FastRecheckResult(n_fail == 0, L, failures, time.perf_counter() - t0, n_fail, counts, subdivided,
                            evaluations, max_subdivision, str(p), engine="fast", prepass=prepass,
                            deferred=int(len(deferred)),
                            disputed=disputed, workers=workers)
    from . import statement as _statement

    return _ref._with_payload_check(res, _statement.read_certificate(p))  # the payload hash, as the reference
