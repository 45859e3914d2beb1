"""File-boundary helpers shared by every writer: atomic output and OpenImageIO errors."""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Iterator

from .errors import OutputError

__all__ = ["atomic_output", "check_distinct", "check_extension", "check_windows", "check_writable"]


def check_writable(path: str | os.PathLike) -> str:
    """Return the absolute output path, or raise :class:`OutputError` if its folder is unusable."""
    path = os.path.abspath(os.fspath(path))
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        raise OutputError(f"{path}: output folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: output folder {folder} is not writable")
    if os.path.isdir(path):
        raise OutputError(f"{path}: output path is a folder, expected a file name")
    return path


def check_extension(path: str | os.PathLike, extensions: tuple[str, ...], what: str) -> str:
    """Return ``path`` if its extension is one of ``extensions`` (lower case, with the dot), else raise.

    ``what`` names the file in the message (``"result EXR"``): an output named ``shot.png`` for an
    EXR writer would otherwise be written in whatever format the name implies, or fail later.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1]
    if ext.lower() not in extensions:
        found = f"'{ext}'" if ext else "no extension"
        raise OutputError(f"{path}: the {what} needs a {' or '.join(extensions)} file name, found {found}")
    return path


def check_windows(origin, display_window) -> tuple[tuple[int, int], tuple[int, int, int, int] | None]:
    """Validate an EXR data window origin ``(x, y)`` and display window ``(x, y, width, height)`` (or None)."""
    from numbers import Integral

    from .errors import ParameterError

    def ints(name, value, n):
        try:
            vals = tuple(value)
        except TypeError:
            vals = ()
        if len(vals) != n or not all(isinstance(v, Integral) and not isinstance(v, bool) for v in vals):
            raise ParameterError(f"{name}: expected {n} integers, found {value!r}")
        return tuple(int(v) for v in vals)

    origin = ints("origin", origin, 2)
    if display_window is not None:
        display_window = ints("display_window", display_window, 4)
        if display_window[2] < 1 or display_window[3] < 1:
            raise ParameterError(f"display_window: expected a positive width and height, found {display_window}")
    return origin, display_window


def _identities(path: str) -> list:
    """Keys under which two names of one file meet: the resolved path and, for an existing file,
    its device and inode (hard links, case-insensitive file systems)."""
    keys: list = [os.path.normcase(os.path.realpath(path))]
    try:
        st = os.stat(path)
        keys.append((st.st_dev, st.st_ino))
    except OSError:  # does not exist (yet)
        pass
    return keys


def check_distinct(outputs, inputs) -> None:
    """Raise :class:`OutputError` if an output would overwrite an input or another output.

    ``outputs`` / ``inputs`` map a role (``"result EXR"``, ``"plate"``) to a path, as a dict or
    as (role, path) pairs (a role may repeat: every plate of a sequence); ``None`` paths are
    skipped. Paths are compared after resolving links, so ``./shot.exr``,
    ``/abs/shot.exr`` and a symbolic or hard link to it are the same file. Linear in the number
    of paths (a frame range's plates and renders).
    """
    seen: dict = {}
    for role, p in (inputs.items() if hasattr(inputs, "items") else inputs):
        if p is not None:
            for k in _identities(os.fspath(p)):
                seen.setdefault(k, ("input", role, os.fspath(p)))
    for role, p in (outputs.items() if hasattr(outputs, "items") else outputs):
        if p is None:
            continue
        path = os.fspath(p)
        keys = _identities(path)
        for k in keys:
            if k in seen:
                kind, other_role, other = seen[k]
                if kind == "input":
                    raise OutputError(f"{path}: the {role} would overwrite the input {other_role} {other}; "
                                      "choose another output name")
                raise OutputError(f"{path}: given as both the {other_role} and the {role}; choose two names")
        for k in keys:
            seen[k] = ("output", role, path)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary file name in the target folder; rename it onto ``path`` on success.

    The temporary name keeps the extension of ``path`` (OpenImageIO picks the format by it).
    On any exception the temporary file is removed and no partial output is left behind.
    """
    final = check_writable(path)
    folder, base = os.path.split(final)
    stem, ext = os.path.splitext(base)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=f".tmp{ext}", dir=folder)
    except OSError as exc:
        raise OutputError(f"{final}: cannot create a file in {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual permissions
    try:
        yield tmp
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


_STDERR_LOCK = __import__("threading").Lock()


@contextlib.contextmanager
def captured_stderr() -> Iterator[list]:
    """Capture what C libraries print on file descriptor 2 (OpenEXR prints decode errors there).

    Yields a list that holds the captured text (one string) once the block ends, so the caller
    can fold it into its own one-line error instead of letting it reach the user's terminal.
    """
    import sys

    box: list = []
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError, OSError):
            pass
        try:
            saved = os.dup(2)
        except OSError:  # no fd 2 (embedded interpreters): nothing to capture
            yield box
            return
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield box
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                box.append(tmp.read().decode("utf-8", "replace"))
