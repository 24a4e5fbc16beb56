"""Writing files: never half written, with the user's umask, checked
before a long computation starts; companion file names; one run per name.

* :func:`atomic_path` -- write a temporary beside the target, rename on
  success, delete on failure; the file gets the mode ``open()`` would give
  (0666 less the umask, 0644 under umask 022), not ``mkstemp``'s 0600.
* :func:`check_writable` -- refuse, before any work, an output whose
  parent is a file, that names a directory, or that lies where nothing
  can be created (a read-only filesystem, under /proc).
* :func:`companion` -- the one rule naming the files written beside an
  output: ``out.txt`` -> ``out.rings.ecsv``, ``out.trace.png``.
* :func:`run_lock` -- a lock file ``.RUN.lock`` holding the pid: a second
  run on the same name is refused while the first lives; a lock left by a
  dead process is taken over; the lock is removed on exit.
* :func:`remove_stale_temporaries` -- the temporaries :func:`atomic_path`
  leaves when a process is killed (SIGKILL), removed when the run resumes.
* :func:`write_bytes_atomic` -- bytes built in memory (an HDF5 file's
  image) written by plain file I/O: a full disk is an ``OSError`` naming
  the file, never a failure inside a C library's write.
* :func:`reserve` -- allocate room at a file's end before a library that
  cannot survive a failed write (HDF5) grows it into that room.
"""

from __future__ import annotations

import errno
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from planck_bayes.errors import InputError

__all__ = ["atomic_path", "check_writable", "companion", "run_lock", "remove_stale_temporaries",
           "umask_mode", "write_bytes_atomic", "reserve"]


def _umask() -> int:
    try:  # Linux: read it without changing it (no window for other threads)
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def umask_mode(base: int = 0o666) -> int:
    """``base`` less the process's umask: the mode of a newly created file."""
    return base & ~_umask()


@contextmanager
def atomic_path(path, suffix=".tmp"):
    """Yield a temporary path beside ``path``; rename it to ``path`` when the
    block succeeds, delete it when it fails (or is interrupted). The file
    gets the umask's mode (:func:`umask_mode`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes_atomic(path, data) -> Path:
    """Write ``data`` to ``path`` by :func:`atomic_path`.

    Raises
    ------
    OSError
        The write failed (a full disk, a file size limit); its ``filename``
        is ``path`` (a failed ``write()`` names no file of its own), and
        nothing is left behind.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    return path


_NO_FALLOCATE = {getattr(errno, name) for name in ("EOPNOTSUPP", "ENOTSUP", "EINVAL", "ENOSYS")
                 if hasattr(errno, name)}


def reserve(path, nbytes: int) -> None:
    """Extend ``path`` by ``nbytes`` of allocated space (``posix_fallocate``,
    or zeros written where it is missing), so that what is written there
    next cannot fail for want of room.

    Raises
    ------
    OSError
        No room (``ENOSPC``, ``EDQUOT``) or beyond the process's file size
        limit (``EFBIG``), named by ``path``; the file is left at its size.
    """
    fd = os.open(path, os.O_RDWR)
    try:
        size = os.fstat(fd).st_size
        try:
            try:
                if not hasattr(os, "posix_fallocate"):
                    raise OSError(errno.ENOSYS, "no posix_fallocate")
                os.posix_fallocate(fd, size, nbytes)
            except OSError as exc:
                if exc.errno not in _NO_FALLOCATE:
                    raise
                os.lseek(fd, size, os.SEEK_SET)
                left = nbytes
                while left > 0:
                    left -= os.write(fd, bytes(min(left, 1 << 20)))
        except OSError as exc:
            os.ftruncate(fd, size)  # a shrink: never refused for room
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    finally:
        os.close(fd)


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def check_writable(path, field: str, *, directory: bool = False) -> None:
    """Refuse an output that cannot be written, before any work is done.

    Nothing is left behind: the nearest existing ancestor is probed with a
    temporary file, which is removed.

    Parameters
    ----------
    path : path
        The file to be written (or, with ``directory``, a directory to be
        created or written into).
    field : str
        The option that named it (e.g. ``"--json"``), for the message.

    Raises
    ------
    InputError
        The path is a directory (a file is wanted) or a file (a directory
        is wanted); an existing file is read-only for this user; an
        ancestor is a file; nothing can be created there.
    """
    if str(path) == "-":
        return
    path = Path(path)
    if path.exists():
        if directory and not path.is_dir():
            raise InputError(field, str(path), "is a file, not a directory")
        if not directory and path.is_dir():
            raise InputError(field, str(path), "is a directory; give a file name")
        if not directory and not os.access(path, os.W_OK):
            # written in place (a chain, appended records) or replaced by a
            # rename: either way the user's read-only mark is kept
            raise InputError(field, str(path), "is read-only; make it writable or choose another")
    probe = path if directory else path.parent
    probe = Path(os.path.abspath(probe))
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(field, str(path), f"cannot be created: {probe} is a file, not a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".planck_bayes_probe.", dir=probe)
    except OSError as exc:
        raise InputError(field, str(path), f"cannot write in {probe}: {_reason(exc)}") from None
    os.close(fd)
    os.unlink(tmp)


def companion(path, tag: str, suffix: str | None = None) -> Path:
    """The file written beside the output ``path``: its name less its last
    suffix, then ``.tag`` and ``suffix`` (default: the output's own).

    ``companion("out.txt", "rings", ".ecsv")`` is ``out.rings.ecsv``;
    ``companion("c.png", "trace")`` is ``c.trace.png``.
    """
    path = Path(path)
    stem = path.name[: -len(path.suffix)] if path.suffix else path.name
    return path.with_name(f"{stem}.{tag}{path.suffix if suffix is None else suffix}")


def remove_stale_temporaries(path) -> list[Path]:
    """Remove the temporaries that :func:`atomic_path` left beside ``path``
    (``.NAME.*``) when its process was killed; return those removed. Call
    it only while holding the run's lock (:func:`run_lock`)."""
    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    for p in path.parent.glob(f".{path.name}.*"):
        if p.is_file():
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


@contextmanager
def run_lock(directory, run: str, field: str = "--run", *, value=None,
             instead: str = "choose another --run name"):
    """Hold ``directory/.RUN.lock`` (the pid inside) for the block.

    Parameters
    ----------
    directory : path
        Created if missing.
    run : str
        The lock's name.
    field, value : str
        The option a refusal names, and its value (default ``run``).
    instead : str
        What a refusal advises besides waiting.

    Raises
    ------
    InputError
        Another live process holds the lock (its pid is named).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    lock = directory / f".{run}.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, umask_mode())
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if _pid_alive(pid):
                raise InputError(field, run if value is None else value,
                                 f"in use by process {pid} (lock {lock}); wait for it to "
                                 f"finish, or {instead}") from None
            lock.unlink(missing_ok=True)  # stale: its process is gone
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()}\n")
        break
    else:
        raise InputError(field, run if value is None else value, f"cannot take the lock {lock}")
    try:
        yield lock
    finally:
        lock.unlink(missing_ok=True)
