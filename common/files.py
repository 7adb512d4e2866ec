"""Atomic file writes: every writer of the project (Verilog, headers, register pages, CSV, JSON,
plots) goes through these, so a reader never sees a half-written file and an interrupted write
leaves the previous file as it was."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["write_bytes_atomic", "write_text_atomic"]


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, flushed, then
    renamed over ``path`` (the folder must exist). On any error or interrupt the temporary file
    is removed and ``path`` is unchanged."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # name the file asked for, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o666 & ~_umask())  # mkstemp's 0600 is not a generated file's mode
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        # a Ctrl-C that lands just after os.replace finds the temporary already renamed: its
        # KeyboardInterrupt must not turn into a FileNotFoundError (an exit 2 instead of 130)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """:func:`write_bytes_atomic` of ``text`` in UTF-8, newlines as given (``\\n``)."""
    write_bytes_atomic(path, text.encode("utf-8"))
