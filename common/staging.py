"""Transactional output folders: a command's results appear all at once or not at all.

A command writes everything into a staging folder beside its target (``out/.step.staging-<pid>-*``
for ``out/step``; inside the target when it exists, as its parent may not be writable) and
:class:`StagedOutput` moves it into the target only when the command succeeded. The commit
replaces the command's *result set* in the target as a whole: every entry whose name matches one
of the ``owns`` patterns (and every entry the command wrote) is removed,
so no stale file of an earlier run survives beside the new ones; every other entry (another
backend's results, a user's notes) is left alone. The commit holds an exclusive lock on the
parent folder (two commands writing into one folder at once commit one after the other) and
defers SIGINT and SIGTERM while it renames, so Ctrl-C cannot stop it half-way.

A failed or interrupted command removes its staging folder, and any parent folder it created,
and leaves the target exactly as it was, saying where the previous results are: appended to a
one-line :class:`ValueError` message, else as one line on stderr. Staging folders left by a
killed process (SIGKILL, power loss) are removed by the next command writing beside them.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

__all__ = ["StagedOutput", "check_output_folder"]

_STAGING = "staging"
_REPLACED = "replaced"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _remove_stale(parent: Path, name: str) -> None:
    """Remove staging and replaced folders of ``name`` left by processes that no longer run."""
    if not parent.is_dir():
        return
    for kind in (_STAGING, _REPLACED):
        prefix = f".{name}.{kind}-"
        for entry in parent.glob(prefix + "*"):
            pid = entry.name[len(prefix) :].split("-", 1)[0]
            if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
                shutil.rmtree(entry, ignore_errors=True)


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM that arrive inside the block take effect when it ends. (Python runs
    signal handlers in the main thread whichever thread the OS picks, so the handlers are swapped
    rather than the thread's signal mask; in another thread there is nothing to defer.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[signal.Signals] = []

    def record(signum: int, frame: FrameType | None) -> None:
        pending.append(signal.Signals(signum))

    old = {sig: signal.signal(sig, record) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if pending:
            handler = old[pending[0]]
            if callable(handler):
                handler(pending[0], None)  # KeyboardInterrupt, for the default SIGINT handler
            elif handler == signal.SIG_DFL:
                signal.raise_signal(pending[0])


def _sigterm_as_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def check_output_folder(target: str | os.PathLike[str], label: str | None = None) -> None:
    """Raise a one-line :class:`OSError` naming ``label`` (default: ``target``) if ``target``
    could not be created or replaced: it, or the nearest existing folder above it, is a file or
    is not writable. Commands call this before any work, :class:`StagedOutput` again on entry."""
    label = label or str(target)
    p = Path(os.path.abspath(target))
    if p.exists() and not p.is_dir():
        raise NotADirectoryError(f"output folder is a file: {label}")
    if not p.exists():
        p = p.parent
    while not p.exists():
        p = p.parent
    if not p.is_dir():
        raise NotADirectoryError(f"output folder {label} cannot be created: {p} is a file")
    if not os.access(p, os.W_OK | os.X_OK):
        raise PermissionError(f"output folder {label} cannot be written: {p} is not writable")


class StagedOutput:
    """Context manager: ``with StagedOutput(target, owns) as stage:`` write the results into
    ``stage`` (same layout as ``target``); on a normal exit they replace the result set in
    ``target``; on an exception (or Ctrl-C) ``target`` is untouched.

    ``target`` is a folder (created if missing); ``owns`` is a list of :mod:`fnmatch` patterns of
    top-level entry names in ``target`` that belong to this command's result set (default: the
    names of the entries written). ``label`` names the target in messages (default: ``target``
    as given). Raises :class:`NotADirectoryError` at once if ``target`` is a file.
    """

    def __init__(
        self, target: str | os.PathLike[str], owns: list[str] | None = None, *, label: str | None = None
    ):
        self.label = label or str(target)
        self.target = Path(os.path.abspath(target))
        self.owns = list(owns or [])
        self.stage: Path | None = None
        self._created: list[Path] = []
        self._existed = False
        self._home = self.target.parent
        self._old_sigterm: Callable[[int, FrameType | None], Any] | int | None = None

    def __enter__(self) -> Path:
        check_output_folder(self.target, self.label)
        try:
            return self._enter()
        except BaseException as exc:
            # __exit__ does not run when __enter__ fails: a Ctrl-C here must not leave a staging
            # folder or a created parent behind
            self._undo_enter()
            if self._existed and not isinstance(exc, (OSError, ValueError)):
                print(f"deltaservo: previous results unchanged in {self.label}", file=sys.stderr)
            if isinstance(exc, OSError):  # name the folder the user gave, not a staging name
                raise OSError(
                    f"output folder {self.label} cannot be written: {exc.strerror or exc}"
                ) from None
            raise

    def _undo_enter(self) -> None:
        with _signals_deferred():
            if self.stage is not None:
                shutil.rmtree(self.stage, ignore_errors=True)
            if self._old_sigterm is not None:
                signal.signal(signal.SIGTERM, self._old_sigterm)
                self._old_sigterm = None
            for p in reversed(self._created):
                with contextlib.suppress(OSError):
                    p.rmdir()  # only if still empty

    def _enter(self) -> Path:
        t = self.target
        self._existed = t.is_dir()
        missing = []
        p = t.parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        for p in reversed(missing):
            p.mkdir()
            self._created.append(p)
        # beside the target, or inside it when it exists (its parent may not be writable: `-o .`)
        self._home = t if self._existed else t.parent
        for folder in (t.parent, t):
            _remove_stale(folder, t.name)
        with _signals_deferred():  # the folder exists only once self.stage names it
            self.stage = Path(tempfile.mkdtemp(prefix=f".{t.name}.{_STAGING}-{os.getpid()}-", dir=self._home))
            if threading.current_thread() is threading.main_thread():
                self._old_sigterm = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
        return self.stage

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        assert self.stage is not None, "StagedOutput used without entering it"
        try:
            if exc_type is None:
                try:
                    self._commit()
                except OSError as err:
                    shutil.rmtree(self.stage, ignore_errors=True)
                    raise OSError(
                        f"output folder {self.label} cannot be replaced: {err.strerror or err}"
                    ) from None
                return
            with _signals_deferred():  # a second Ctrl-C must not cut the clean-up short
                shutil.rmtree(self.stage, ignore_errors=True)
            if self._existed:
                note = f"previous results unchanged in {self.label}"
                if isinstance(exc, ValueError) and len(exc.args) == 1 and isinstance(exc.args[0], str):
                    exc.args = (f"{exc.args[0]} ({note})",)  # still one line for the CLI
                else:
                    print(f"deltaservo: {note}", file=sys.stderr)
            else:
                for p in reversed(self._created):
                    with contextlib.suppress(OSError):
                        p.rmdir()  # only if still empty
        finally:
            if self._old_sigterm is not None:
                signal.signal(signal.SIGTERM, self._old_sigterm)

    def _replaced(self, name: str, staged: set[str]) -> bool:
        ours = (f".{self.target.name}.{_STAGING}-", f".{self.target.name}.{_REPLACED}-")
        if name.startswith(ours):
            return False  # this or another command's staging area inside the target
        return name in staged or any(fnmatch.fnmatchcase(name, pat) for pat in self.owns)

    def _commit(self) -> None:
        t, stage = self.target, self.stage
        assert stage is not None
        staged = {e.name for e in stage.iterdir()}
        trash: Path | None = None
        with _locked(t.parent), _signals_deferred():
            t.mkdir(exist_ok=True)
            old = [e for e in t.iterdir() if self._replaced(e.name, staged)]
            if old:
                trash = Path(tempfile.mkdtemp(prefix=f".{t.name}.{_REPLACED}-{os.getpid()}-", dir=self._home))
                for e in old:
                    os.rename(e, trash / e.name)
            for name in sorted(staged):
                os.rename(stage / name, t / name)
            stage.rmdir()
            if trash is not None:  # here too, so that a deferred Ctrl-C leaves no trash behind
                shutil.rmtree(trash, ignore_errors=True)
