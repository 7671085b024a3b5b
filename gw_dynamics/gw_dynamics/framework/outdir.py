"""Output directories and files written so that a failure says what and where, in plain words.

- :func:`prepare_out_dir`: the checks every command does on its ``--out`` before it starts:
  the directory is created (or exists, empty), is writable (a probe file is written and
  removed) and its name fits the file system; otherwise :class:`OutDirError` (a ValueError)
  with a one-line message naming the path and the reason, for an exit status 2.
- :func:`atomic_write_text` / :func:`atomic_write_bytes`: a file written at the end of a run
  (``summary.json``, a bag's ``metadata.yaml``) goes to a temporary file beside it, is synced
  and then renamed over the target (``os.replace``): a write that fails (disk full, quota, a
  read-only file system, an interruption) leaves the previous file or none, never a
  truncated or 0-byte one, and raises :class:`OutputWriteError`.
- :class:`OutputWriteError`: an OSError (``errno`` kept) whose message names the file and
  the reason, e.g. ``cannot write /x/summary.json: no space left on device (ENOSPC)``.

Standard library only: the bag writers (:mod:`gw_dynamics.bag`) use it too.
"""
from __future__ import annotations

import errno
import os
import stat as _stat
import tempfile
from pathlib import Path

# plain words for the errors a write meets in practice (the rest: the system's strerror)
_REASONS = {
    errno.ENOSPC: 'no space left on device',
    errno.EDQUOT: 'disk quota exceeded',
    errno.EROFS: 'read-only file system',
    errno.EACCES: 'permission denied',
    errno.EPERM: 'operation not permitted',
    errno.ENAMETOOLONG: 'file name too long',
    errno.ENOTDIR: 'a part of the path is a file, not a directory',
    errno.EISDIR: 'it is a directory',
    errno.EEXIST: 'it exists already',
    errno.ENOENT: 'no such file or directory',
    errno.EIO: 'input/output error',
    errno.EFBIG: 'file too large',
}


def reason(exc: BaseException) -> str:
    """The plain-words reason of an OSError, with its errno name: 'no space left on device
    (ENOSPC)'."""
    if isinstance(exc, OutputWriteError):
        return exc.reason_text
    no = getattr(exc, 'errno', None)
    if no is None:
        return str(exc)
    words = _REASONS.get(no) or (getattr(exc, 'strerror', None) or str(exc)).lower()
    return f'{words} ({errno.errorcode.get(no, no)})'


class OutputWriteError(OSError):
    """A file (or directory) could not be written: ``str()`` names it and says why."""

    def __init__(self, path: str | Path, cause: OSError | None = None, *, what: str = 'write',
                 errno_: int | None = None, hint: str = ''):
        no = errno_ if errno_ is not None else getattr(cause, 'errno', None)
        super().__init__(no, os.strerror(no) if no else str(cause), str(path))
        self.path = Path(path)
        self.what = what
        self.hint = hint
        if isinstance(cause, OutputWriteError):
            self.reason_text = cause.reason_text
        elif cause is not None:
            self.reason_text = reason(cause)
        else:
            self.reason_text = f'{_REASONS.get(no, os.strerror(no))} ({errno.errorcode.get(no, no)})'

    def __str__(self) -> str:
        return f'cannot {self.what} {self.path}: {self.reason_text}' + \
            (f'; {self.hint}' if self.hint else '')

    def __reduce__(self):          # picklable (multiprocessing, pytest-xdist)
        return (_rebuild_write_error, (str(self.path), self.errno, self.what, self.hint,
                                       self.reason_text))


def _rebuild_write_error(path, no, what, hint, reason_text):
    e = OutputWriteError(path, None, what=what, errno_=no, hint=hint)
    e.reason_text = reason_text
    return e


def as_write_error(exc: OSError, path: str | Path, what: str = 'write') -> OutputWriteError:
    """``exc`` as an OutputWriteError naming ``path`` (unchanged if it is one already)."""
    if isinstance(exc, OutputWriteError):
        return exc
    return OutputWriteError(path, exc, what=what)


def fsync_dir(path: str | Path) -> None:
    """Make a rename/creation in directory ``path`` durable (best effort)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes, mode: int = 0o644) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same directory, fsync,
    ``os.replace``. On failure the temporary file is removed, ``path`` is left as it was
    (its previous content or absent) and OutputWriteError (an OSError) names ``path``."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.', suffix='.tmp')
    except OSError as exc:
        raise as_write_error(exc, path) from exc
    try:
        try:
            view = memoryview(data)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise as_write_error(exc, path) from exc
        raise
    fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str, encoding: str = 'utf-8') -> None:
    """:func:`atomic_write_bytes` of ``text``: ``summary.json`` and the like. Raises
    OutputWriteError (an OSError whose message names the path and the reason, e.g. 'cannot
    write /x/summary.json: no space left on device (ENOSPC)')."""
    atomic_write_bytes(path, text.encode(encoding))


# ------------------------------------------------------------------------- --out
class OutDirError(ValueError):
    """An output directory that cannot be used: ``str()`` names it and says why."""

    def __init__(self, path: Path, message: str, tool: str = ''):
        super().__init__(message)
        self.path = path
        self.tool = tool


def _name_max(existing: Path) -> tuple[int, int]:
    try:
        return os.pathconf(existing, 'PC_NAME_MAX'), os.pathconf(existing, 'PC_PATH_MAX')
    except (OSError, ValueError):
        return 255, 4096


def _nearest_existing(p: Path) -> Path:
    for a in [p, *p.parents]:
        try:
            os.stat(a)
            return a
        except OSError:
            continue
    return Path('/')


def prepare_out_dir(path: str | Path, tool: str) -> Path:
    """The output directory ``path`` resolved, created (with its parents) if missing, empty
    and writable: what a command checks before it starts (``tool``, e.g. 'gw_run', names the
    probe file). Raises OutDirError (a ValueError; print ``f'{tool}: {exc}'``, exit 2) for an
    existing non-empty directory, an existing file, a parent that is a file, a place that
    cannot be written (permissions, a read-only file system, a full disk) and a name too
    long for the file system. A directory it created is removed again when it fails."""
    raw = Path(os.path.expanduser(str(path)))
    absolute = Path(os.path.abspath(raw))

    # names too long for the file system: said before any call that would fail on them
    name_max, path_max = _name_max(_nearest_existing(absolute))
    for comp in absolute.parts[1:]:
        n = len(os.fsencode(comp))
        if n > name_max:
            short = comp if len(comp) <= 40 else comp[:37] + '...'
            raise OutDirError(absolute, f'output directory {absolute}: the name {short!r} is '
                              f'{n} bytes long, more than the {name_max} the file system '
                              'allows for one name (file name too long, ENAMETOOLONG)', tool)
    if len(os.fsencode(str(absolute))) >= path_max:
        raise OutDirError(absolute, f'output directory {absolute}: the path is '
                          f'{len(os.fsencode(str(absolute)))} bytes long, more than the '
                          f'{path_max - 1} the system allows (ENAMETOOLONG)', tool)
    try:
        out = absolute.resolve()
    except OSError as exc:
        raise OutDirError(absolute, f'output directory {absolute}: cannot resolve it: '
                          f'{reason(exc)}', tool) from None

    # every existing part a directory
    missing: list[Path] = []
    for a in [out, *out.parents]:
        try:
            st = os.stat(a)
        except FileNotFoundError:
            missing.append(a)
            continue
        except NotADirectoryError:
            missing.append(a)        # a parent above is a file: found on the way up
            continue
        except OSError as exc:
            raise OutDirError(out, f'output directory {out}: cannot look at {a}: '
                              f'{reason(exc)}', tool) from None
        if not _stat.S_ISDIR(st.st_mode):
            if a == out:
                raise OutDirError(out, f'output directory {out} exists and is a file, not a '
                                  'directory', tool)
            raise OutDirError(out, f'cannot create output directory {out}: {a} is a file, '
                              'not a directory', tool)
        break

    if not missing:
        try:
            nonempty = any(os.scandir(out))
        except OSError as exc:
            raise OutDirError(out, f'output directory {out} cannot be read: {reason(exc)}',
                              tool) from None
        if nonempty:
            raise OutDirError(out, f'output directory {out} exists and is not empty', tool)

    created: list[Path] = []

    def undo():
        for d in created:                     # innermost first
            try:
                os.rmdir(d)
            except OSError:
                break

    for d in reversed(missing):               # outermost first
        try:
            os.mkdir(d)
            created.insert(0, d)
        except FileExistsError:
            continue
        except OSError as exc:
            undo()
            where = f' (in {d.parent})' if d != out else ''
            raise OutDirError(out, f'cannot create output directory {out}{where}: '
                              f'{_place_reason(exc, d.parent)}', tool) from None

    why = unwritable(out, tool)
    if why is not None:
        undo()
        raise OutDirError(out, f'output directory {out} is not writable: {why}', tool)
    return out


def unwritable(directory: str | Path, tool: str = '') -> str | None:
    """Why a file cannot be written in ``directory`` (permissions, a read-only file system, a
    full disk: a small probe file written and removed, named after ``tool``), or None."""
    d = Path(directory)
    probe = d / f'.{tool or "gw"}-write-probe-{os.getpid()}'
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
        try:
            os.write(fd, b'gw-pointing write probe\n')
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        try:
            os.unlink(probe)
        except OSError:
            pass
        return _place_reason(exc, d)
    return None


def _place_reason(exc: OSError, where: Path) -> str:
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f'permission denied (no write permission in {where})'
    return reason(exc)


__all__ = ['OutDirError', 'OutputWriteError', 'prepare_out_dir', 'unwritable', 'atomic_write_text',
           'atomic_write_bytes', 'as_write_error', 'fsync_dir', 'reason']
