"""Output that never loses data: directories and files are built under a temporary sibling name
and moved into place only when the whole run succeeded.

* :class:`AtomicDir` -- a frame directory. A non-empty target is refused unless ``overwrite``;
  on success the old directory (if any) is swapped out and removed; on any failure (an exception,
  Ctrl-C, a full disk) the temporary directory is removed and the target is untouched.
* :class:`AtomicFile` -- a text or binary file, written to ``NAME.tmp-PID``, fsynced, then
  ``os.replace``-d over the target.

Neither uses any string from a level: output names are chosen by the caller (and by pfarena:
``frame_00000.png``, ...).
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be used as asked (refused before anything is written)."""


def _check_parent(path: Path) -> None:
    for parent in [path.parent, *path.parent.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{path}: cannot create it: {parent} is a file, not a directory")
            break


class AtomicDir:
    """``with AtomicDir(target, overwrite) as tmp:`` write into ``tmp``; committed on clean exit."""

    def __init__(self, target: str | os.PathLike, overwrite: bool = False):
        self.target = Path(target)
        self.overwrite = overwrite
        t = self.target
        if t.exists() or t.is_symlink():
            if not t.is_dir():
                raise OutputError(f"{t}: exists and is not a directory")
            if any(t.iterdir()) and not overwrite:
                raise OutputError(f"{t}: directory is not empty (pass --overwrite to replace it)")
        _check_parent(t)
        self.tmp = t.parent / f".{t.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"

    def __enter__(self) -> Path:
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.tmp.mkdir()
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        try:
            self.commit()
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        return False

    def commit(self) -> None:
        t = self.target
        if t.exists():
            old = t.parent / f".{t.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
            os.replace(t, old)
            try:
                os.replace(self.tmp, t)
            except BaseException:
                os.replace(old, t)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.tmp, t)


class AtomicFile:
    """``with AtomicFile(path, "w") as fh:`` -- the file appears only if the block succeeds."""

    def __init__(self, target: str | os.PathLike, mode: str = "w", newline: str | None = None):
        self.target = Path(target)
        if self.target.is_dir():
            raise OutputError(f"{self.target}: is a directory")
        _check_parent(self.target)
        self.mode = mode
        self.newline = newline
        self.tmp = self.target.parent / f".{self.target.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.fh = None

    def __enter__(self):
        self.target.parent.mkdir(parents=True, exist_ok=True)
        kw = {} if "b" in self.mode else {"encoding": "utf-8", "newline": self.newline}
        self.fh = open(self.tmp, self.mode, **kw)
        return self.fh

    def __exit__(self, exc_type, exc, tb) -> bool:
        fh = self.fh
        try:
            if exc_type is None:
                fh.flush()
                os.fsync(fh.fileno())
            fh.close()
            if exc_type is None:
                os.replace(self.tmp, self.target)
        finally:
            if self.tmp.exists():
                self.tmp.unlink()
        return False
