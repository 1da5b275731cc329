"""Atomic writes: a reader never sees a half-written output file or folder.

Everything is written to a temporary file in the destination's folder and renamed over the
target, which is atomic on POSIX file systems; on failure the temporary file is removed and
whatever was there before stays untouched. Folder outputs (:func:`atomic_dir`) are built in a
hidden sibling folder and renamed into place once complete, so a kill -9 leaves either the
previous content or nothing, plus at most a hidden sibling that the next run removes.

A full disk, a quota, a read-only file system or a denied write become
:class:`OutputWriteError`: one line naming the output, never a traceback.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .errors import LabglassError

#: errno values that always mean "this output cannot be written", whatever file raised them
_WRITE_FAILURES = frozenset(
    e for e in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EROFS, errno.EFBIG) if e
)
_DENIED = frozenset({errno.EACCES, errno.EPERM})
#: hidden siblings of a folder output: ``.<name>.partial-<pid>-<random>`` is being built,
#: ``.<name>.old-<pid>-<random>`` is the replaced content on its way out
_SIBLING = re.compile(r"\.(?P<name>.+)\.(?:partial|old)-(?P<pid>\d+)-[^/]*")


class OutputWriteError(LabglassError, OSError):
    """An output could not be written (disk full, quota, read-only, permission denied).

    A :class:`LabglassError` (the CLI prints one line) that is still an :class:`OSError` for
    callers that catch those.
    """

    def __init__(self, message: str, *, path: str | Path | None = None, code: int | None = None):
        super().__init__(message, path=path)
        self.errno = code


@contextlib.contextmanager
def atomic_open(
    path: str | Path, mode: str = "w", *, durable: bool = False, **kwargs: Any
) -> Iterator[IO[Any]]:
    """Open a temporary sibling of ``path`` for writing; rename it onto ``path`` on success.

    The rename alone guarantees that no reader (and no later resume) ever sees a partial file
    after an error or an interrupt. ``durable`` also fsyncs before the rename, which survives a
    power cut too but costs milliseconds per file: too slow for thousands of frames.
    """
    if "r" in mode or "a" in mode:
        raise ValueError("atomic_open is for writing whole files")
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        _raise_write_error(exc, target, target.parent)
        raise
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        _publish(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        _raise_write_error(exc, target, Path(tmp))
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary sibling of ``path`` for libraries that write by file name (meshes, videos).

    The temporary name ends in ``path``'s suffix, as such writers pick the format from it. It
    is renamed onto ``path`` when the block succeeds and removed when it raises.
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}", dir=target.parent
        )
    except OSError as exc:
        _raise_write_error(exc, target, target.parent)
        raise
    os.close(fd)
    try:
        yield Path(tmp)
        _publish(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        _raise_write_error(exc, target, Path(tmp))
        raise


def _publish(tmp: str, target: Path) -> None:
    # mkstemp creates 0600; give the file the permissions a plain open() would have
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, target)


def write_text(path: str | Path, text: str) -> Path:
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_gzip(path: str | Path, data: bytes) -> Path:
    """``data`` gzip-compressed, reproducibly (no timestamp in the header): the same bytes
    give the same file, so a committed board does not change when it is rewritten."""
    import gzip

    return write_bytes(path, gzip.compress(data, 9, mtime=0))


def write_json(path: str | Path, obj: Any, *, indent: int | None = 2) -> Path:
    """Write JSON atomically with sorted-free, deterministic output (insertion order kept)."""
    text = json.dumps(obj, indent=indent, ensure_ascii=False, allow_nan=False)
    return write_text(path, text + "\n")


def _raise_write_error(
    exc: BaseException, target: Path, scratch: Path, *, folder: bool = False
) -> None:
    """Raise ``exc`` as an :class:`OutputWriteError` naming ``target`` when it is a failure to
    write the output; return (the caller re-raises ``exc``) for anything else.

    Disk full, quota, read-only and too-large always concern the output; a denied access only
    when it names the output, its scratch copy or a file written inside it (a denied *read* of
    an input is the caller's to report).
    """
    if not isinstance(exc, OSError) or isinstance(exc, LabglassError):
        return
    code = exc.errno
    named = exc.filename
    ours = named is None or _is_within(Path(named), target) or _is_within(Path(named), scratch)
    if code in _WRITE_FAILURES or (code in _DENIED and ours):
        reason = exc.strerror or os.strerror(code or 0)
        raise _write_error(reason, target, code, folder) from exc


def _write_error(reason: str, target: Path, code: int | None, folder: bool) -> OutputWriteError:
    if folder:
        message = f"cannot write the output folder: {reason}; nothing was written"
    else:
        message = f"cannot write: {reason} (no partial file left)"
    err = OutputWriteError(message, path=target, code=code)
    err.strerror = reason
    return err


def _is_within(path: Path, folder: Path) -> bool:
    try:
        a, b = os.path.abspath(path), os.path.abspath(folder)
    except (OSError, ValueError):
        return False
    return a == b or a.startswith(b.rstrip(os.sep) + os.sep)


def check_folder_target(target: str | Path, *, overwrite: bool = False) -> None:
    """Refuse a folder output that cannot be (re)placed: a file at its path, or a folder that
    is not empty without ``overwrite``. Cheap (one stat, one directory entry), so commands call
    it before reading anything; :func:`atomic_dir` calls it again before publishing."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise LabglassError("the output path is a file, but a folder is needed here", path=target)
    if not overwrite and target.is_dir() and next(target.iterdir(), None) is not None:
        raise LabglassError(
            "the output folder exists and is not empty; give --overwrite to replace it whole "
            "(or choose a new folder)",
            path=target,
        )


@contextlib.contextmanager
def atomic_dir(target: str | Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Build a folder output in a hidden sibling and rename it onto ``target`` when complete.

    Yields the sibling to write into (same parent, so paths relative to ``target``'s folder
    stay valid). On success the sibling replaces ``target``: an absent or empty ``target``
    directly; a non-empty one only with ``overwrite``, and then whole (nothing of the old
    content survives), swapped in one step where Linux allows it. On an error or interrupt the
    sibling is removed and ``target`` is as it was. Siblings left by a killed run are removed
    the next time the same target is written.
    """
    # absolute, so that "." or "x/.." still have a name and a parent to build beside
    target = Path(os.path.abspath(target))
    if not target.name:
        raise LabglassError("cannot write a folder output onto the file system root", path=target)
    check_folder_target(target, overwrite=overwrite)
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        remove_stale_siblings(target)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-{os.getpid()}-", dir=parent))
    except OSError as exc:
        _raise_write_error(exc, target, parent, folder=True)
        raise
    try:
        yield tmp
        _chmod_like_mkdir(tmp)
        check_folder_target(target, overwrite=overwrite)  # something may have appeared since
        _publish_dir(tmp, target)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OutputWriteError):
            # name the folder the user asked for, not the scratch sibling
            reason = exc.strerror or (os.strerror(exc.errno) if exc.errno else exc.message)
            raise _write_error(reason, target, exc.errno, True) from exc
        _raise_write_error(exc, target, tmp, folder=True)
        raise


def _chmod_like_mkdir(folder: Path) -> None:
    # mkdtemp creates 0700; give the folder the permissions a plain mkdir() would have
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(folder, 0o777 & ~umask)


def _publish_dir(tmp: Path, target: Path) -> None:
    if not target.exists():
        os.rename(tmp, target)
        return
    if target.is_dir() and not target.is_symlink() and _exchange(tmp, target):
        shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the old content
        return
    # No atomic swap: move the old content aside first. A kill between the two renames leaves
    # no target and the old content in a hidden sibling, never a mix of old and new.
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-{os.getpid()}-", dir=target.parent))
    aside = old / "content"
    os.rename(target, aside)
    os.rename(tmp, target)
    shutil.rmtree(old, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where the
    system or the file system cannot."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    renameat2.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_uint,
    ]
    rc = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return rc == 0


def scratch_file_prefix(target: str | Path) -> str:
    """The ``mkstemp`` prefix for a scratch file of ``target`` that
    :func:`remove_stale_siblings` (``files=True``) can tell is stale: it names this process."""
    return f".{Path(target).name}.partial-{os.getpid()}-"


def remove_stale_siblings(target: str | Path, *, files: bool = False) -> list[Path]:
    """Remove the hidden siblings of ``target`` that a killed run left (its process is gone);
    those of a live process (a concurrent run) are left alone. Returns what was removed.

    Folders by default (:func:`atomic_dir`'s); ``files=True`` removes scratch files named with
    :func:`scratch_file_prefix` instead, for writers that keep one open for minutes (a Rerun
    recording) where a kill is likely. Per-file atomic writes do not look: listing the folder
    on every one of thousands of frames would cost more than the rare stray file."""
    target = Path(target)
    removed: list[Path] = []
    try:
        entries = list(target.parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _SIBLING.fullmatch(p.name)
        if m is None or m["name"] != target.name or p.is_symlink():
            continue
        if not (p.is_file() if files else p.is_dir()) or _alive(int(m["pid"])):
            continue
        if files:
            with contextlib.suppress(OSError):
                p.unlink()
        else:
            shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True  # another writer in this process (a thread): not ours to remove
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):
        return True  # someone else's process, or a number no process has: leave it
    return True
