"""C generation, a content-addressed cache, compilation and loading.

The cache key is a SHA-256 of the generated C source, the compiler flags, the
CasADi version and the compiler's identity; the file name plays no part, so an
edited scenario can never load a stale binary.  A build happens in a private
temporary directory inside the cache root and is renamed into place
atomically, so two processes building the same content at once both succeed
(the loser of the rename discards its copy and uses the winner's).  Every entry
records the SHA-256 of its shared library; an entry whose library no longer
matches (truncated, corrupted) is detected on load and rebuilt.

Interrupted builds.  A build in progress holds an exclusive ``flock`` on its
``.build-*`` directory (the kernel releases it when the process dies, however it
dies).  Every build first removes the ``.build-*`` and ``.trash-*`` directories
that no live process holds and that are older than a minute: what a killed build
(SIGKILL, power loss, Ctrl-C during the compiler) leaves behind is cleaned by
the next one, and a half-built directory is never an entry (entries appear only
by an atomic rename of a complete build).

Environment
-----------
NAVSYM_CACHE_DIR : cache root (default ``$XDG_CACHE_HOME/navsym`` or ``~/.cache/navsym``).
NAVSYM_CC        : the C compiler (default ``cc``, or ``gcc`` if ``cc`` is missing).
NAVSYM_CFLAGS    : replaces the default optimisation flags (``-O1``: for CasADi's
                   straight-line code as fast as -O2 here, and 2.7x quicker to compile).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

from .errors import BuildError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

__all__ = ["BuildInfo", "cache_dir", "clean_stale", "compile_functions", "generate_source"]

log = logging.getLogger("navsym.build")

_LIB = "functions.so"
_SRC = "functions.c"
_META = "meta.json"


@dataclasses.dataclass(frozen=True)
class BuildInfo:
    """Where a compiled library lives and how it was obtained.

    Attributes
    ----------
    path : Path
        The shared library.
    key : str
        The content hash (cache key).
    reused : bool
        True if an existing cache entry was loaded instead of compiling.
    seconds : float
        Time spent generating, compiling (if not reused) and loading.
    """

    path: Path
    key: str
    reused: bool
    seconds: float

    def describe(self) -> str:
        how = "reused cached build" if self.reused else "compiled"
        return f"{how} {self.key[:12]} ({self.path}) in {self.seconds:.2f} s"


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """The cache root: ``override``, else $NAVSYM_CACHE_DIR, else the user cache dir."""
    if override is not None:
        return Path(override)
    env = os.environ.get("NAVSYM_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "navsym"


def _compiler() -> str:
    cc = os.environ.get("NAVSYM_CC")
    if cc:
        return cc
    return "cc" if shutil.which("cc") else "gcc"


@functools.lru_cache(maxsize=8)
def _compiler_id(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"C compiler {cc!r} is not usable: {exc}") from None
    if out.returncode != 0:
        raise BuildError(f"C compiler {cc!r} is not usable", stderr=out.stderr)
    return out.stdout.splitlines()[0] if out.stdout else cc


def _flags() -> list[str]:
    env = os.environ.get("NAVSYM_CFLAGS")
    opt = shlex.split(env) if env is not None else ["-O1"]
    return opt + ["-fPIC", "-shared"]


def generate_source(functions: Sequence[ca.Function], name: str = "navsym_functions") -> str:
    """C source (a string) defining every function in ``functions``."""
    cg = ca.CodeGenerator(name + ".c", {"with_header": False, "with_mem": False})
    for f in functions:
        cg.add(f)
    return cg.dump()


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


#: Largest meta.json / functions.so read back from the cache (anything larger is not an entry).
_MAX_META_BYTES = 1 << 16
_MAX_LIB_BYTES = 1 << 30


def _regular(path: Path, limit: int) -> bool:
    """``path`` is a regular file (not a symbolic link, FIFO or device) of at most ``limit`` bytes."""
    import stat

    try:
        st = os.lstat(path)
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_size <= limit


def _entry_valid(entry: Path, key: str | None = None, source: str | None = None) -> bool:
    """A cache entry read back as untrusted: a real directory holding regular files only, whose
    meta.json names this ``key``, whose functions.c is this ``source`` and whose functions.so has
    the SHA-256 meta.json records (a FIFO or a link to /dev/zero is never opened)."""
    import stat

    try:
        if not stat.S_ISDIR(os.lstat(entry).st_mode):
            return False
        if not (_regular(entry / _META, _MAX_META_BYTES) and _regular(entry / _LIB, _MAX_LIB_BYTES)):
            return False
        meta = json.loads((entry / _META).read_text())
        if not isinstance(meta, dict) or (key is not None and meta.get("key") != key):
            return False
        if source is not None:
            if not _regular(entry / _SRC, _MAX_LIB_BYTES) or (entry / _SRC).read_text() != source:
                return False
        return meta.get("lib_sha256") == _sha256_file(entry / _LIB)
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return False


def _compile(source: str, workdir: Path, cc: str, flags: list[str]) -> None:
    src = workdir / _SRC
    src.write_text(source)
    cmd = [cc, *flags, str(src), "-o", str(workdir / _LIB), "-lm"]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise BuildError(f"cannot run the C compiler {cc!r}: {exc}") from None
    if out.returncode != 0:
        kept = Path(tempfile.mkdtemp(prefix="navsym-failed-")) / _SRC
        shutil.copyfile(src, kept)
        raise BuildError(
            f"compiling generated C failed: {' '.join(cmd)} exited with {out.returncode}",
            stderr=out.stderr, source=str(kept),
        )


_STALE_SECONDS = 60.0


def _try_lock(path: Path) -> int | None:
    """fd holding an exclusive non-blocking flock on directory ``path``, or None if held elsewhere."""
    if fcntl is None:  # pragma: no cover - not POSIX
        return -1
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _release(fd: int | None) -> None:
    if fd is not None and fd >= 0:
        os.close(fd)


def clean_stale(root: str | os.PathLike, min_age: float = _STALE_SECONDS) -> list[Path]:
    """Remove temporary build folders (``.build-*``, ``.trash-*``) in ``root`` that no live build holds.

    A folder counts as stale when it is older than ``min_age`` seconds and its flock can be
    taken (the build that made it has died).  Returns the removed paths.

    Example
    -------
    >>> import tempfile
    >>> clean_stale(tempfile.mkdtemp())
    []
    """
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(root))
    except OSError:
        return removed
    for e in entries:
        if not e.name.startswith((".build-", ".trash-")):
            continue
        try:
            if not e.is_dir(follow_symlinks=False) or now - e.stat(follow_symlinks=False).st_mtime < min_age:
                continue
        except OSError:
            continue
        fd = _try_lock(Path(e.path))
        if fd is None:
            continue
        try:
            shutil.rmtree(e.path, ignore_errors=True)
        finally:
            _release(fd)
        if not os.path.exists(e.path):
            removed.append(Path(e.path))
            log.info("removed stale build folder %s", e.path)
    return removed


def _discard(path: Path) -> None:
    trash = path.with_name(f".trash-{path.name}-{os.getpid()}-{time.monotonic_ns()}")
    try:
        os.rename(path, trash)
    except OSError:
        return
    shutil.rmtree(trash, ignore_errors=True)


def compile_library(
    source: str, cache: str | os.PathLike | None = None
) -> tuple[Path, str, bool]:
    """Compile C ``source`` into the cache (or reuse it); return (library, key, reused)."""
    cc = _compiler()
    flags = _flags()
    key_material = json.dumps(
        {"source": source, "flags": flags, "casadi": ca.__version__, "cc": _compiler_id(cc)},
        sort_keys=True,
    )
    key = hashlib.sha256(key_material.encode()).hexdigest()
    root = cache_dir(cache)
    root.mkdir(parents=True, exist_ok=True)
    entry = root / key[:32]
    if os.path.lexists(entry):
        if _entry_valid(entry, key, source):
            return entry / _LIB, key, True
        log.warning("navsym: warning: model cache entry %s does not match its key or hash (corrupted or "
                    "replaced); rebuilding it", entry)
        _discard(entry)
    with staged_entry(root) as work:
        _compile(source, work, cc, flags)
        install_entry(work, entry, {"key": key, "cc": _compiler_id(cc), "flags": flags, "casadi": ca.__version__,
                                    "lib_sha256": _sha256_file(work / _LIB)}, source)
    return entry / _LIB, key, False


@contextlib.contextmanager
def staged_entry(root: Path):
    """A fresh, locked build directory in the cache ``root`` (stale ones of killed runs cleaned
    first); removed on exit unless :func:`install_entry` moved it into place."""
    clean_stale(root)
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
    held = _try_lock(work)  # live: clean_stale of other processes leaves it alone
    try:
        yield work
    finally:
        _release(held)
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)


def install_entry(work: Path, entry: Path, meta: dict, source: str | None = None) -> None:
    """Write ``meta`` (with its ``key`` and ``lib_sha256``) and move ``work`` to ``entry`` atomically;
    if another process installed the same content first, keep theirs when it is sound."""
    (work / _META).write_text(json.dumps(meta, indent=1))
    try:
        os.rename(work, entry)
    except OSError:
        if not _entry_valid(entry, meta["key"], source):
            _discard(entry)
            os.rename(work, entry)


def compile_functions(
    functions: Sequence[ca.Function],
    cache: str | os.PathLike | None = None,
    name: str = "navsym_functions",
) -> tuple[dict[str, ca.Function], BuildInfo]:
    """Generate C for ``functions``, compile (or reuse) it and load each with ``casadi.external``.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Functions with distinct names that are valid C identifiers.
    cache : path, optional
        Cache root (default :func:`cache_dir`).

    Returns
    -------
    (dict of name -> casadi.Function, BuildInfo)

    Raises
    ------
    BuildError
        If the compiler fails (the message carries its stderr and the kept source).
    """
    t0 = time.perf_counter()
    source = generate_source(functions, name)
    lib, key, reused = compile_library(source, cache)
    try:
        loaded = {f.name(): ca.external(f.name(), str(lib)) for f in functions}
    except RuntimeError as exc:
        if not reused:
            raise BuildError(f"cannot load the compiled model {lib}: {str(exc).splitlines()[0][:200]}") from None
        # a cached library that matches its recorded hash but does not load (forged meta.json): rebuild
        log.warning("navsym: warning: model cache entry %s does not load; rebuilding it", lib.parent)
        _discard(lib.parent)
        lib, key, reused = compile_library(source, cache)
        loaded = {f.name(): ca.external(f.name(), str(lib)) for f in functions}
    info = BuildInfo(path=lib, key=key, reused=reused, seconds=time.perf_counter() - t0)
    log.info(info.describe())
    return loaded, info
