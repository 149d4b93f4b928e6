"""Output that never loses data: every output is built under a hidden temporary sibling name and
moved into place only when the whole run succeeded.

* :class:`AtomicFile` -- ``with AtomicFile(path, "w") as fh:`` the file is written to
  ``.NAME.tmp-PID-XXXXXXXX`` next to ``path``, fsynced, then ``os.replace``-d over ``path``.
  If the block raises (an error, Ctrl-C, a full disk) the temporary file is removed and ``path``
  is untouched.
* :class:`AtomicDir` -- ``with AtomicDir(dir, overwrite) as tmp:`` the same for a directory (of
  frames). A non-empty ``dir`` is refused unless ``overwrite``; on success the old directory is
  swapped out and removed.
* :class:`Outputs` -- a set of outputs of one run, committed together. Nothing appears until the
  ``with Outputs() as outs:`` block ends without an exception; then every output is moved into place
  in the order it was declared (declare the file that claims completion, e.g. metrics, last). If any
  move fails, the ones already made are rolled back, so the old outputs survive. On failure every
  temporary is removed, and so are the parent directories that were created for them.

Targets are checked when they are declared, before any work is done: a path under a regular file,
a name too long for the file system, a directory given as a file (or the reverse), the current or
home directory or one of their ancestors as a directory to replace, the same path given twice, an
output inside another output directory, and an output that would overwrite an input
(:meth:`Outputs.protect`) all raise :class:`OutputError`. A target the user named through a
symbolic link is written at the link's destination; the link itself is kept. A name that pfarena
chooses inside an output directory (``confined=True``: ``runs.csv``, ``journal.jsonl``, ...) is
never followed: a symbolic link there is refused, so nothing lands outside that directory.

Temporaries are named ``.NAME.tmp-PID-XXXXXXXX``. Cleanup is best effort and never replaces the
error that caused it; a temporary left by a process that no longer exists (killed with SIGKILL,
or a power cut) is removed by the next run that writes the same output. A directory output that
someone else filled while this run worked is not replaced without ``overwrite``: the commit fails
with :class:`OutputConflict` and this run's outputs are rolled back.

Nothing here uses any string from a level: output names are chosen by the caller (and by pfarena:
``frame_00000.png``, ...).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import signal
import threading
import uuid
from pathlib import Path

from .errors import InputError

__all__ = ["OutputError", "OutputConflict", "AtomicFile", "AtomicDir", "Outputs"]


class OutputError(InputError):
    """An output path that cannot be used as asked (refused before anything is written)."""


class OutputConflict(RuntimeError):
    """Another process wrote the output while this run worked; this run's outputs were rolled back
    (exit 1)."""


def _abspath(path: str | os.PathLike) -> Path:
    """Absolute, with ``..``/``.`` removed and symbolic links resolved: an output given through a
    link is built next to, and replaces, the real file or directory; the link stays as it is."""
    return Path(os.path.realpath(os.path.abspath(os.fspath(path))))


def _refused_dirs() -> list[Path]:
    """Directories that are never swapped out: the current one, the home directory, and all of
    their ancestors (which include the file-system root)."""
    out = []
    for d in (os.getcwd(), os.path.expanduser("~")):
        p = _abspath(d)
        out += [p, *p.parents]
    return out


def _confined(path: str | os.PathLike) -> Path:
    """``DIR/NAME`` with DIR resolved but NAME not followed; a symbolic link at NAME is refused."""
    given = os.fspath(path)
    p = Path(os.path.abspath(given))
    if os.path.islink(p):
        raise OutputError(f"{given}: is a symbolic link; pfarena does not write through links inside its "
                          "output directory (remove the link)")
    return _abspath(p.parent) / p.name


def _hidden_sibling(target: Path, tag: str) -> Path:
    # Keep the temporary name short enough for NAME_MAX (255) even when the target's name is long.
    return target.parent / f".{target.name[:120]}.{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return True  # not a pid we wrote: leave it alone
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. EPERM: it exists, it is someone else's
        return True
    return True


def remove_stale(target: str | os.PathLike) -> list[Path]:
    """Remove the temporaries of ``target`` (``.NAME.tmp-PID-XXXXXXXX``) whose process no longer
    exists, and put back a previous output (``.NAME.old-PID-...``) that a killed commit had moved
    aside while ``target`` is missing (or drop it when ``target`` is in place). Best effort: an
    error is skipped. Returns what was removed or restored."""
    t = Path(target)
    pat = re.compile(re.escape(f".{t.name[:120]}.") + r"(tmp|old)-([0-9]+)-[0-9a-f]{8}\Z")
    done: list[Path] = []
    try:
        entries = list(os.scandir(t.parent))
    except OSError:
        return done
    for e in entries:
        m = pat.match(e.name)
        if not m or _pid_alive(int(m.group(2))):
            continue
        p = Path(e.path)
        try:
            if m.group(1) == "old" and not os.path.lexists(t):
                os.replace(p, t)
            else:
                _remove(p)
            done.append(p)
        except OSError:
            pass
    return done


def _check_parent(path: Path, given: str) -> None:
    """Raise OutputError if the nearest existing ancestor of ``path`` is not a directory."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{given}: cannot create it: {parent} is a file, not a directory")
            return
        if parent.is_symlink():  # a dangling symlink in the way
            raise OutputError(f"{given}: cannot create it: {parent} is a broken symbolic link")


def _check_names(path: Path, given: str) -> None:
    """Refuse now a name the file system would refuse later (after the whole run). Lexical: no
    ``stat`` call, which would itself fail on such a name."""
    try:
        limit = int(os.pathconf(os.getcwd(), "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        limit = 255
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            short = given if len(given) <= 60 else given[:60] + "..."
            raise OutputError(f"{short}: cannot create it: the name {part[:24]}... is longer than {limit} bytes")


def _missing_parents(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    for parent in path.parents:
        if parent.exists() or parent.is_symlink():
            break
        missing.append(parent)
    return missing[::-1]


def _remove(path: Path) -> None:
    """Best effort: a file system that refuses (read-only, gone) must never mask the error that
    made us clean up, nor stop the cleanup of the other outputs."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()
    except OSError:
        pass


def _remove_empty_dirs(dirs: list[Path]) -> None:
    for d in reversed(dirs):  # innermost first
        with contextlib.suppress(OSError):
            d.rmdir()


def _fsync_dir(path: Path) -> None:
    """Make a rename in ``path`` durable (best effort: not every platform can open a directory)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT/SIGTERM while outputs are moved or cleaned up, so a second Ctrl-C cannot leave
    a half-committed or half-removed output. A held signal is re-raised when the block ends (so
    Ctrl-C still ends in KeyboardInterrupt). Only the main thread can install handlers; elsewhere
    this is a no-op.

    Setting the handlers up and putting them back is done whatever signals arrive meanwhile:
    ``signal.signal`` first runs the handler of a signal already pending, and a handler can also
    run after any call; what one raises there (Terminated, KeyboardInterrupt) is kept, every
    handler is still changed (setting one twice is harmless), the block still runs, and that
    exception is raised as the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []

    def hold(signum, frame):
        held.append(signum)

    old: dict = {}
    early = None
    todo = [signal.SIGINT, signal.SIGTERM]
    while todo:  # no call outside the try: an exception raised in a handler is caught wherever it lands
        try:
            while todo:
                s = todo[0]
                if s not in old:
                    h = signal.getsignal(s)
                    if h is None:  # a handler installed outside Python: cannot be restored, leave it
                        del todo[0]
                        continue
                    old[s] = h
                signal.signal(s, hold)
                del todo[0]
        except (ValueError, OSError):  # pragma: no cover - platform without the signal
            old.pop(todo.pop(0), None)
        except BaseException as e:
            if early is None:
                early = e
    try:
        yield
    finally:
        late = None
        todo = [signal.SIGINT, signal.SIGTERM]
        while todo:
            try:
                while todo:
                    if todo[0] in old:
                        signal.signal(todo[0], old[todo[0]])
                    del todo[0]
            except BaseException as e:  # a signal arriving as its own handler is back
                if late is None:
                    late = e
        if early is not None:
            raise early
        if held:
            signal.raise_signal(held[0])
        if late is not None:
            raise late


_signals_deferred = signals_deferred  # the earlier private name


class _Staged:
    """One output built at ``tmp`` and moved to ``target`` on commit (two phases, with rollback)."""

    kind = "output"

    def _fail(self, exc: BaseException | None = None) -> None:
        """Undo after a failure: name the user's path in ``exc``, then remove the temporaries
        (with Ctrl-C held off until the cleanup is done)."""
        if exc is not None:
            self.retarget(exc)
        with signals_deferred():
            self.abort()

    def __init__(self, target: str | os.PathLike, confined: bool = False):
        self.given = os.fspath(target)
        self.target = _confined(target) if confined else _abspath(target)
        _check_names(self.target, self.given)
        _check_parent(self.target, self.given)
        remove_stale(self.target)
        self.tmp = _hidden_sibling(self.target, "tmp")
        self.overwrite = True  # AtomicDir: False refuses a directory someone filled meanwhile
        self._created: list[Path] = []  # parent directories we made
        self._old: Path | None = None  # the previous output, moved aside during commit
        self._swapped = False
        self.ready = False  # True once the content is completely written

    # -- phase 0: make room -------------------------------------------------------------------
    def _make_parents(self) -> None:
        missing = _missing_parents(self.target)
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
        finally:
            self._created = [d for d in missing if d.exists()]

    # -- phase 1: swap in (reversible) --------------------------------------------------------
    def swap_in(self) -> None:
        if not self.ready:
            raise RuntimeError(f"{self.given}: output was declared but never written")
        t = self.target
        if not self.overwrite and self.kind == "file":
            self._link_in(t)
            return
        if not self.overwrite:
            # No old output to keep: rename straight in. The kernel refuses (ENOTEMPTY/EEXIST) if a
            # directory appeared there and was filled since the check, so two runs cannot both win.
            try:
                os.replace(self.tmp, t)
            except OSError as e:
                if e.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
                    raise
                raise OutputConflict(f"{self.given}: another process wrote there while this run worked; "
                                     "this run's outputs were not kept (pass --overwrite to replace it)") from None
            self._swapped = True
            return
        if t.exists() or t.is_symlink():
            self._old = _hidden_sibling(t, "old")
            os.replace(t, self._old)
        os.replace(self.tmp, t)
        self._swapped = True

    def _link_in(self, t: Path) -> None:
        """Put a new file in place only if nothing is there: ``link`` fails with EEXIST when another
        process created the file since the check (``rename`` would silently replace it)."""
        try:
            os.link(self.tmp, t)
        except FileExistsError:
            raise OutputConflict(f"{self.given}: another process wrote it while this run worked; this run's "
                                 "outputs were not kept (pass --overwrite to replace it)") from None
        except OSError:  # no hard links here (some file systems): check, then rename
            if os.path.lexists(t):
                raise OutputConflict(f"{self.given}: another process wrote it while this run worked; this "
                                     "run's outputs were not kept (pass --overwrite to replace it)") from None
            os.replace(self.tmp, t)
        else:
            with contextlib.suppress(OSError):
                os.unlink(self.tmp)
        self._swapped = True

    def rollback(self) -> None:
        t = self.target
        if self._swapped:
            with contextlib.suppress(OSError):
                os.replace(t, self.tmp)
            self._swapped = False
        if self._old is not None:
            with contextlib.suppress(OSError):
                os.replace(self._old, t)
            self._old = None

    # -- phase 2: forget the old one ----------------------------------------------------------
    def finalize(self) -> None:
        if self._old is not None:
            _remove(self._old)
            self._old = None
        _fsync_dir(self.target.parent)

    def abort(self) -> None:
        _remove(self.tmp)
        _remove_empty_dirs(self._created)
        self._created = []

    def retarget(self, exc: BaseException, own: bool = False) -> None:
        """Name the user's path, not the hidden temporary one, in an OSError; with ``own`` (the
        error surely came from writing this output) also name it where the error names no file
        (a full disk: ``write`` and ``fsync`` do not say which file)."""
        if own and isinstance(exc, OSError) and exc.filename is None:
            exc.filename = self.given
            return
        for attr in ("filename", "filename2"):
            name = getattr(exc, attr, None)
            if isinstance(name, (str, os.PathLike)):
                s, tmp = os.fspath(name), os.fspath(self.tmp)
                if s == tmp or s.startswith(tmp + os.sep):
                    setattr(exc, attr, self.given + s[len(tmp):])


def _is_space_error(exc: OSError) -> bool:
    return exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1), errno.EFBIG)


def _commit_all(items: list[_Staged]) -> None:
    done: list[_Staged] = []
    try:
        for item in items:
            done.append(item)
            item.swap_in()
    except BaseException:
        for item in reversed(done):
            item.rollback()
        raise
    for item in items:
        item.finalize()


class AtomicFile(_Staged):
    """``with AtomicFile(path, "w") as fh:`` -- the file appears only if the block succeeds.

    ``mode`` is ``"w"`` (UTF-8 text, ``newline`` as for ``open()``) or ``"wb"``. Inside an
    :class:`Outputs` transaction (``outs.file(...)``) the block only finishes the temporary file;
    the transaction moves it into place.
    """

    kind = "file"

    def __init__(self, target: str | os.PathLike, mode: str = "w", newline: str | None = None,
                 *, confined: bool = False, _deferred: bool = False):
        if mode not in ("w", "wb"):
            raise ValueError(f"AtomicFile mode must be 'w' or 'wb', got {mode!r}")
        super().__init__(target, confined)
        if self.target.is_dir():
            raise OutputError(f"{self.given}: is a directory, expected a file name")
        self.mode = mode
        self.newline = newline
        self.fh = None
        self._deferred = _deferred

    def __enter__(self):
        if self.fh is not None or self.ready:
            raise RuntimeError(f"{self.given}: output is already being written")
        self._make_parents()
        kw = {} if "b" in self.mode else {"encoding": "utf-8", "newline": self.newline}
        try:
            # "x": O_CREAT|O_EXCL, which never follows a symbolic link planted at the temporary name
            self.fh = open(self.tmp, self.mode.replace("w", "x"), **kw)
        except BaseException as e:
            self.retarget(e)
            self.abort()
            raise
        return self.fh

    def _finish(self) -> None:
        fh = self.fh
        try:
            fh.flush()
            os.fsync(fh.fileno())
        finally:
            fh.close()
        self.ready = True

    def __exit__(self, exc_type, exc, tb) -> bool:
        fh = self.fh
        try:
            if exc_type is None:
                self._finish()
                if not self._deferred:
                    with signals_deferred():
                        _commit_all([self])
        except BaseException as e:
            self.retarget(e, own=not self.ready)
            self._fail(e)
            raise
        finally:
            if not fh.closed:
                with contextlib.suppress(OSError):
                    fh.close()
            self.fh = None
        if exc_type is not None:
            # A full disk inside a standalone block was this file's; inside an Outputs transaction
            # the block may span other writers, so Outputs names the candidates instead.
            if not self._deferred and isinstance(exc, OSError) and exc.filename is None and _is_space_error(exc):
                self.retarget(exc, own=True)
            self._fail(exc)
        return False


class AtomicDir(_Staged):
    """``with AtomicDir(target, overwrite) as tmp:`` write into ``tmp``; committed on clean exit.

    A target that exists and is not empty is refused unless ``overwrite``; the current and home
    directories and their ancestors are always refused.
    """

    kind = "directory"

    def __init__(self, target: str | os.PathLike, overwrite: bool = False, *, confined: bool = False,
                 _deferred: bool = False):
        given = os.fspath(target)
        t = _confined(target) if confined else _abspath(target)
        _check_names(t, given)
        if t in _refused_dirs():
            raise OutputError(f"{given}: refusing to replace the current or home directory or one of their parents")
        if t.exists() or t.is_symlink():
            if not t.is_dir():
                raise OutputError(f"{given}: exists and is not a directory")
            if any(t.iterdir()) and not overwrite:
                raise OutputError(f"{given}: directory is not empty (pass --overwrite to replace it)")
        super().__init__(target, confined)
        self.overwrite = overwrite
        self._deferred = _deferred
        self._open = False

    def open(self) -> Path:
        """Create the temporary directory and return it."""
        self._make_parents()
        try:
            self.tmp.mkdir()
        except BaseException as e:
            self.retarget(e)
            self.abort()
            raise
        self._open = True
        return self.tmp

    def __enter__(self) -> Path:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self._fail(exc)
            return False
        self.ready = True
        if not self._deferred:
            try:
                with signals_deferred():
                    _commit_all([self])
            except BaseException:
                self._fail()
                raise
        return False


class Outputs:
    """All the outputs of one run, committed together when the ``with`` block succeeds.

    ::

        with Outputs() as outs:
            outs.protect(level_path)                  # never overwrite an input
            frames = outs.dir("out/frames", overwrite) # -> the temporary directory (a Path)
            metrics = outs.file("out/metrics.json")    # declared (and checked) now ...
            ...
            with metrics as fh:                        # ... written later
                json.dump(m, fh)
        # here every output is in place, in declaration order; on any exception, none is.
    """

    def __init__(self, overwrite: bool = True):
        """``overwrite=False``: a file output that another process creates while the run works
        is not replaced; the commit fails with :class:`OutputConflict` (the command checked at
        the start that the file did not exist)."""
        self._items: list[_Staged] = []
        self._protected: list[Path] = []
        self.overwrite = overwrite

    def __enter__(self) -> Outputs:
        return self

    def protect(self, path: str | os.PathLike) -> None:
        """Refuse any output that is ``path`` or a directory output that contains it."""
        p = _abspath(path)
        for item in self._items:
            self._clash_protected(item, p)
        self._protected.append(p)

    @staticmethod
    def _clash_protected(item: _Staged, p: Path) -> None:
        if item.target == p:
            raise OutputError(f"{item.given}: refusing to overwrite an input file")
        if isinstance(item, AtomicDir) and item.target in p.parents:
            raise OutputError(f"{item.given}: refusing to replace a directory that holds an input file ({p.name})")

    def _check(self, new: _Staged) -> None:
        for p in self._protected:
            self._clash_protected(new, p)
        for item in self._items:
            a, b = item.target, new.target
            if a == b:
                raise OutputError(f"{new.given}: the same path is given for two outputs")
            if isinstance(item, AtomicDir) and a in b.parents:
                raise OutputError(f"{new.given}: is inside the output directory {item.given}")
            if isinstance(new, AtomicDir) and b in a.parents:
                raise OutputError(f"{item.given}: is inside the output directory {new.given}")

    def dir(self, target: str | os.PathLike, overwrite: bool = False, *, confined: bool = False) -> Path:
        """Declare an output directory and create its temporary twin now; returns the twin."""
        d = AtomicDir(target, overwrite, confined=confined, _deferred=True)
        self._check(d)
        self._items.append(d)
        return d.open()

    def file(self, target: str | os.PathLike, mode: str = "w", newline: str | None = None, *,
             confined: bool = False) -> AtomicFile:
        """Declare an output file; write it later with ``with outs.file(...) as fh`` (or keep the
        returned object and ``with`` it when the content is ready)."""
        f = AtomicFile(target, mode, newline, confined=confined, _deferred=True)
        f.overwrite = self.overwrite
        self._check(f)
        self._items.append(f)
        return f

    def _name(self, exc: BaseException) -> None:
        """Name the user's paths in an OSError (a full disk names no file: then every output of
        the run is named, as any of them may have hit it)."""
        for item in self._items:
            item.retarget(exc)
        if isinstance(exc, OSError) and exc.filename is None and _is_space_error(exc) and self._items:
            exc.filename = " or ".join(item.given for item in self._items)

    def __exit__(self, exc_type, exc, tb) -> bool:
        items = self._items
        if exc_type is None:
            try:
                for item in items:
                    if isinstance(item, AtomicDir):
                        item.ready = True
                with signals_deferred():
                    _commit_all(items)
                return False
            except BaseException as e:
                exc = e
                self._name(e)
                with signals_deferred():
                    for item in reversed(items):
                        item.abort()
                raise
        if exc is not None:
            self._name(exc)
        with signals_deferred():
            for item in reversed(items):
                item.abort()
        return False
