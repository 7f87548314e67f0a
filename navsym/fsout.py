"""navsym's one writer of output files and directories: staged, locked, and only over its own output.

Every command that writes goes through :func:`output_dir` (a directory of outputs) or
:func:`output_file` (one file): the outputs are written into a private staging place beside the
target (same file system) and moved into place in one step when the command succeeds, so a failure,
a full or read-only disk or an interrupt (SIGINT, SIGTERM: both raise in the main thread, see
:mod:`navsym.interrupt`) leaves nothing at the target, and staging folders of killed runs are removed
by the next run (unlocked and older than a minute).

Never destroy what is not ours: ``--out`` (with or without ``--force``) acts only on

* a directory that does not exist, is empty, or holds nothing but regular files of this command's
  expected file set (its own earlier output); and
* a single file that does not exist, or is a regular file the command recognises as its own
  output (``own``: e.g. the first line of a scenario TOML navsym writes).

Anything else is refused with one line (:class:`OutputExistsError`, exit 2): a device node, a FIFO,
a socket, a symbolic link (the target or an entry), a directory holding other files, a file
navsym did not write.  Only ``lstat`` is used to decide, and only regular files are ever opened,
so a FIFO or a device cannot block the check.
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from . import interrupt
from .errors import NavsymError
from .textsafe import one_line

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

__all__ = ["OutputExistsError", "StagedDir", "describe_kind", "output_dir", "output_file", "prepare_out_dir",
           "remove_empty_created"]


class OutputExistsError(NavsymError, ValueError):
    """An output file already exists (and --force was not given), --out cannot be created, or
    --out names something that is not navsym's own output (refused, --force or not)."""


def describe_kind(mode: int) -> str:
    """What an ``lstat`` mode is, in words (for the refusals)."""
    for test, what in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISDIR, "a directory"), (stat.S_ISREG, "a regular file")):
        if test(mode):
            return what
    return "not a regular file"  # pragma: no cover


def _lstat(p: Path) -> os.stat_result | None:
    try:
        return os.lstat(p)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise OutputExistsError(f"cannot inspect {one_line(str(p), 200)!r}: {exc.strerror or exc}") from None


def prepare_out_dir(path: str | Path, files: Iterable[str], force: bool = False) -> Path:
    """Create ``path`` if needed, with the refusals of :func:`output_dir` (not atomic).

    Commands use :func:`output_dir`; this stays for API callers that write into a directory they
    own, and refuses the same things (what is not navsym's own output, a clash without ``force``).
    """
    out = Path(path)
    shown = repr(one_line(str(out), 200))
    _check_target(out, list(files), force, "--out", shown)
    missing = [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        _CREATED.extend(missing)
    except OSError as exc:
        raise OutputExistsError(f"cannot create --out {shown}: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK):
        raise OutputExistsError(f"cannot write to --out {shown}: permission denied")
    return out


class StagedDir:
    """What :func:`output_dir` yields: write into ``path``; the files appear at ``final`` on success.

    Attributes
    ----------
    path : Path
        The private staging directory (a hidden sibling of ``final``) to write into.
    final : Path
        The output directory the staged files are moved to when the ``with`` block succeeds.
    """

    __slots__ = ("path", "final")

    def __init__(self, path: Path, final: Path):
        self.path = path
        self.final = final

    def __repr__(self) -> str:
        return f"StagedDir(path={str(self.path)!r}, final={str(self.final)!r})"


_STAGING_TAG = ".navsym-"
_STALE_SECONDS = 60.0


def _lock(path: Path) -> int | None:
    """An exclusive, non-blocking flock on directory ``path``: its fd, or None if another process holds it.

    flock is released by the kernel when the holder dies, so a killed run never leaves a
    lock that blocks the next one (and nothing is written to the directory for it).
    """
    if fcntl is None:  # pragma: no cover - not POSIX: no locking, rename still decides
        return -1
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _unlock(fd: int | None) -> None:
    if fd is not None and fd >= 0:
        os.close(fd)


def _stale_entries(parent: Path, name: str, is_kind) -> list[str]:
    """Paths of the staging/temporary siblings of ``name`` (``.NAME`` + the staging tag) whose lstat
    mode satisfies ``is_kind`` and that are older than a minute: candidates left by killed runs
    (each caller still takes the entry's lock before removing it, so a live run keeps its own)."""
    prefix = f".{name}{_STAGING_TAG}"
    try:
        entries = [e for e in os.scandir(parent) if e.name.startswith(prefix)]
    except OSError:
        return []
    now = time.time()
    out = []
    for e in entries:
        try:
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        if is_kind(st.st_mode) and now - st.st_mtime >= _STALE_SECONDS:
            out.append(e.path)
    return out


def _clean_stale(parent: Path, name: str) -> None:
    """Remove staging/trash siblings of ``name`` left by killed runs (unlocked and older than a minute)."""
    for path in _stale_entries(parent, name, stat.S_ISDIR):
        try:
            fd = _lock(Path(path))
        except OSError:
            continue
        if fd is None:  # a live run is using it
            continue
        try:
            shutil.rmtree(path, ignore_errors=True)
        finally:
            _unlock(fd)


def _check_target(target: Path, files: Iterable[str], force: bool, flag: str, shown: str) -> list[str]:
    """Entries of an existing output directory (after the refusals); [] if absent or empty.

    Refused, ``force`` or not: ``target`` is a symbolic link, a device, a FIFO, a socket or a
    regular file; it holds an entry that is not one of ``files`` (not this command's output), or an
    entry of ``files`` that is not a regular file.  Without ``force``: any of ``files`` there.
    """
    files = set(files)
    st = _lstat(target)
    if st is None:
        return []
    if stat.S_ISLNK(st.st_mode):
        raise OutputExistsError(f"{flag} {shown} is a symbolic link: navsym writes only into a new directory or "
                                "its own earlier output; give the real path")
    if not stat.S_ISDIR(st.st_mode):
        raise OutputExistsError(f"{flag} {shown} exists and is {describe_kind(st.st_mode)}, not a directory of "
                                "navsym output; refused (also with --force)")
    try:
        entries = sorted(os.listdir(target))
    except OSError as exc:
        raise OutputExistsError(f"cannot read {flag} {shown}: {exc.strerror or exc}") from None
    foreign = [e for e in entries if e not in files]
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise OutputExistsError(
            f"{flag} {shown} holds files that are not this command's output "
            f"({', '.join(repr(one_line(e, 60)) for e in foreign[:3])}{more}); refused (also with --force): "
            f"choose another {flag}")
    for e in entries:
        est = _lstat(target / e)
        if est is not None and not stat.S_ISREG(est.st_mode):
            raise OutputExistsError(f"{flag} {shown}: {e!r} is {describe_kind(est.st_mode)}, not a file navsym "
                                    "wrote; refused (also with --force)")
    clash = [f for f in files if f in entries]
    if clash and not force:
        raise OutputExistsError(
            f"{shown} already holds {', '.join(sorted(clash))}; choose another {flag} or pass --force"
        )
    return entries


@contextmanager
def output_dir(path: str | Path, files: Iterable[str], force: bool = False,
               flag: str = "--out", interrupt_ok: bool = False) -> Iterator[StagedDir]:
    """Write a command's output directory atomically: every command that writes a directory uses this.

    The files are written into a private staging directory (a hidden sibling of ``path``,
    so on the same file system) and moved into place only when the ``with`` block succeeds:
    a failure or an interrupt leaves nothing at ``path``, and two concurrent runs can never
    mix their files.

    * ``path`` absent (or an empty directory): the staging directory is renamed to ``path``
      in one step.  If ``path`` appeared meanwhile (another run finished first), this run's
      output is discarded and :class:`OutputExistsError` says so (the CLI exits 2): one wins.
    * ``path`` an existing non-empty directory: an exclusive lock (``flock`` on the directory,
      released by the kernel if the process dies) is taken at once; a second run fails
      immediately.  Without ``force`` any of ``files`` already there is refused.  With
      ``force`` the command's outputs are replaced as a whole: if the directory holds only
      files of ``files`` it is swapped for the staging directory; if it holds other files too,
      those stay, the staged files replace theirs, and outputs of ``files`` this run did not
      write are deleted, so every navsym output in the directory comes from this run.

    Everything that can be refused is refused on entry, before any work: a file in the way,
    a clash, a parent that cannot be created, a place that cannot be written.

    Parameters
    ----------
    path : str or Path
        The output directory.
    files : iterable of str
        Every file name the command may write there (for clashes and stale outputs).
    force : bool
        Replace existing outputs (see above).
    flag : str
        The option named in error messages.
    interrupt_ok : bool
        Install the outputs also after a SIGINT / SIGTERM was recorded (``navsym certify``, whose
        answer to an interruption is an undecided result); otherwise a recorded interruption is
        raised again (:func:`navsym.interrupt.check`) and nothing is installed.

    Yields
    ------
    StagedDir
        ``.path`` to write into, ``.final`` where the files will be.

    Raises
    ------
    OutputExistsError
        (exit 2) on any refusal above.

    Example
    -------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with output_dir(root / "out", ["a.txt"]) as out:
    ...     _ = (out.path / "a.txt").write_text("x")
    >>> sorted(p.name for p in (root / "out").iterdir())
    ['a.txt']
    """
    files = list(files)
    target = Path(path)
    shown = repr(one_line(str(target), 200))
    if not target.name or target.name in (".", ".."):
        target = Path(os.path.abspath(target))
    if not target.name:
        raise OutputExistsError(f"{flag} {shown} cannot be replaced (it is a root directory)")
    entries = _check_target(target, files, force, flag, shown)
    parent = target.parent
    missing = [p for p in (parent, *parent.parents) if not p.exists()]
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputExistsError(f"cannot create {flag} {shown}: {exc.strerror or exc}") from None
    _CREATED.extend(missing)
    lock = None
    if entries:
        lock = _lock(target)
        if lock is None:
            raise OutputExistsError(f"{flag} {shown} is being written by another navsym run; wait for it or "
                                    f"choose another {flag}")
    try:
        if entries:  # re-check under the lock: a run that finished meanwhile may have added files
            entries = _check_target(target, files, force, flag, shown)
        _clean_stale(parent, target.name)
        try:
            staging = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGING_TAG}", dir=parent))
        except OSError as exc:
            raise OutputExistsError(f"cannot write to {flag} {shown}: {exc.strerror or exc}") from None
        _umask = os.umask(0)
        os.umask(_umask)
        os.chmod(staging, 0o777 & ~_umask)  # mkdtemp's 0700 would become the output's mode
        staging_lock = _lock(staging)  # marks it live for _clean_stale of concurrent runs
        try:
            yield StagedDir(staging, target)
            if not interrupt_ok:  # an interruption a solver swallowed: no result is written
                interrupt.check()
            _install(staging, target, entries, files, force, flag, shown)
        finally:
            _unlock(staging_lock)
            if staging.exists():
                shutil.rmtree(staging, ignore_errors=True)
    finally:
        _unlock(lock)


def _install(staging: Path, target: Path, entries: list[str], files: list[str], force: bool, flag: str,
             shown: str) -> None:
    """Move the staged outputs into place (see output_dir)."""
    if not entries:
        try:
            os.rename(staging, target)  # atomic; replaces only an empty directory
        except OSError as exc:
            if exc.errno in (errno.EEXIST, errno.ENOTEMPTY, errno.EISDIR, errno.ENOTDIR):
                raise OutputExistsError(
                    f"{flag} {shown} appeared while this run was writing it (another run?); this run's "
                    "output was discarded") from None
            raise OutputExistsError(f"cannot write {flag} {shown}: {exc.strerror or exc}") from None
        return
    produced = sorted(os.listdir(staging))
    if force and set(entries) <= set(files):
        # Only outputs of this command there: swap the whole directory.
        trash = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGING_TAG}trash-", dir=target.parent))
        os.rename(target, trash / "old")
        try:
            os.rename(staging, target)
        except OSError:
            os.rename(trash / "old", target)
            shutil.rmtree(trash, ignore_errors=True)
            raise OutputExistsError(f"{flag} {shown} appeared while this run was replacing it (another "
                                    "run?); the old directory was kept and this run's output discarded") from None
        shutil.rmtree(trash, ignore_errors=True)
        return
    for name in produced:
        os.replace(staging / name, target / name)
    if force:
        for name in files:
            if name not in produced and name in entries:
                try:
                    (target / name).unlink()
                except OSError:
                    pass


@contextmanager
def output_file(path: str | Path, force: bool = False, flag: str = "--out",
                own: Callable[[bytes], bool] | None = None) -> Iterator[Path]:
    """Write one output file atomically: yields a temporary path beside it, moved into place on success.

    Refused on entry (before any work): ``path`` is a symbolic link, a device, a FIFO, a socket or
    a directory (``force`` or not); it exists without ``force``; with ``force`` it is a regular file
    that ``own`` (called with its first 4 KiB) does not recognise as this command's output; its
    parent is not a directory or not writable.  Without an existing file the result is linked into
    place, never over a file that appeared meanwhile; over an existing one an exclusive lock on it
    is held while writing, so of two concurrent runs one fails at once (exit 2).

    Example
    -------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with output_file(root / "r.md") as tmp:
    ...     _ = tmp.write_text("x")
    >>> (root / "r.md").read_text()
    'x'
    """
    target = Path(path)
    shown = repr(one_line(str(target), 200))
    st = _lstat(target)
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            raise OutputExistsError(f"{flag} {shown} is {describe_kind(st.st_mode)}, not a file navsym wrote; "
                                    "refused (also with --force)")
        if not force:
            raise OutputExistsError(f"{shown} exists; choose another {flag} or pass --force")
    parent = target.resolve().parent if st is None else Path(os.path.abspath(target)).parent
    if not parent.is_dir():
        raise OutputExistsError(f"cannot write {flag} {shown}: {repr(one_line(str(target.parent), 200))} "
                                "is not a directory")
    lock = None
    if st is not None:
        try:
            lock = os.open(target, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
        except OSError as exc:
            raise OutputExistsError(f"cannot read {flag} {shown}: {exc.strerror or exc}") from None
        try:
            fst = os.fstat(lock)
            if not stat.S_ISREG(fst.st_mode) or (fst.st_dev, fst.st_ino) != (st.st_dev, st.st_ino):
                raise OutputExistsError(f"{flag} {shown} changed while navsym was checking it; refused")
            if own is not None and not own(os.pread(lock, 4096, 0)):
                raise OutputExistsError(f"{flag} {shown} is not a file this command wrote (its content is not "
                                        "navsym output); refused (also with --force): remove it yourself or "
                                        f"choose another {flag}")
            if fcntl is not None:
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    raise OutputExistsError(f"{flag} {shown} is being written by another navsym run; wait for "
                                            f"it or choose another {flag}") from None
        except BaseException:
            os.close(lock)
            raise
    try:
        _clean_stale_files(parent, target.name)
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}{_STAGING_TAG}", dir=parent)
        except OSError as exc:
            raise OutputExistsError(f"cannot write {flag} {shown}: {exc.strerror or exc}") from None
        if fcntl is not None:  # marks the temporary file live for _clean_stale_files of other runs
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        tmp = Path(tmp_name)
        try:
            yield tmp
            interrupt.check()
            if lock is None:
                try:
                    os.link(tmp, target)
                except FileExistsError:
                    raise OutputExistsError(f"{shown} appeared while this run was writing it (another run?); "
                                            "this run's output was discarded") from None
            else:
                now = _lstat(target)
                if now is None or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                    raise OutputExistsError(f"{shown} was replaced while this run was writing it (another "
                                            "run?); this run's output was discarded")
                os.replace(tmp, target)
        finally:
            if os.path.lexists(tmp):
                tmp.unlink()
            os.close(fd)
    finally:
        if lock is not None:
            os.close(lock)


def _clean_stale_files(parent: Path, name: str) -> None:
    """Remove temporary files of :func:`output_file` left by killed runs (unlocked, older than a minute)."""
    for path in _stale_entries(parent, name, stat.S_ISREG):
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
        except OSError:
            continue
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises if a live run holds it
            os.unlink(path)
        except OSError:
            pass
        finally:
            os.close(fd)


# Directories prepare_out_dir created during this command: removed again if the command fails
# before writing anything into them (see remove_empty_created), so bad input leaves no trace.
_CREATED: list[Path] = []


def remove_empty_created() -> None:
    """Remove the directories this command created and left empty (deepest first)."""
    while _CREATED:
        p = _CREATED.pop(0)
        try:
            p.rmdir()  # only succeeds when empty
        except OSError:
            pass


