"""The journal and the tables: the rows a sweep keeps in its output directory.

The columns of a row (:data:`METRICS`, the id and status columns), the append-only fsynced
:class:`Journal` (``journal.jsonl``) that a resumed sweep reads, and ``runs.csv`` (and
``runs.parquet``), rebuilt atomically from it by :func:`write_tables`. The files a sweep owns are
opened never through a symbolic link, never as a FIFO or device (``_open_own``).
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from .spec import Task

JOURNAL = "journal.jsonl"
RUNS_CSV = "runs.csv"
RUNS_PARQUET = "runs.parquet"

#: Metric columns of a row, in table order. Counts are totals over the level's robots.
METRICS: tuple[str, ...] = (
    "trips",  # goal -> home round trips completed, all robots
    "goal_arrivals",
    "home_arrivals",
    "charges",  # charging sessions begun
    "depleted",  # robots whose battery ran flat
    "min_battery",  # lowest battery of any robot at any step, percent
    "contacts",  # physical contacts of all kinds (a robot-robot pair counts once)
    "contacts_robot_robot",
    "contacts_robot_obstacle",
    "contacts_robot_wall",
    "stalled_steps",  # robot-steps spent stalled
    "time_stalled",  # stalled_steps * dt, robot-seconds
    "distance",  # distance travelled, summed over robots, world units (as in `play --metrics`)
    "sim_time",  # simulated seconds
)
#: Metric columns renamed since a journal may have been written: new name -> old name.
RENAMED_FROM = {"distance": "path_length"}
#: Columns before the parameter columns.
ID_COLUMNS = ("key", "level", "level_file", "level_hash", "n_robots", "seed", "steps")
STATUS_COLUMNS = ("status", "error")


class Journal:
    """Append-only JSONL of finished rows in ``DIR/journal.jsonl``; each line fsynced.

    A line cut short by a crash is ignored on reading; for a key written twice the last line wins.
    """

    def __init__(self, out_dir: str | os.PathLike):
        self.path = Path(out_dir) / JOURNAL
        self.rows: dict[str, dict] = {}
        self.bad_lines = 0
        if os.path.lexists(self.path):
            with _open_own(self.path, os.O_RDONLY, "rb") as fh:
                for raw in fh:
                    try:
                        row = json.loads(raw)
                        self.rows[row["key"]] = row
                    except (ValueError, KeyError, TypeError):
                        self.bad_lines += 1
        self._fh = None

    def append(self, row: dict) -> None:
        from ..output import signals_deferred

        # Ctrl-C between the write and the bookkeeping would leave a row on disk that the final
        # table leaves out: the signal waits until both are done.
        with signals_deferred():
            self._append(row)

    def _append(self, row: dict) -> None:
        try:
            if self._fh is None:
                self._fh = _open_own(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, "a+b")
                # a torn last line from a crash must not swallow the next row
                end = self._fh.seek(0, os.SEEK_END)
                if end > 0:
                    self._fh.seek(end - 1)
                    if self._fh.read(1) != b"\n":
                        self._fh.write(b"\n")
            self._fh.write(json.dumps(row, sort_keys=True, allow_nan=False).encode("utf-8") + b"\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as e:
            if e.filename is None:  # a full disk: name the journal
                e.filename = str(self.path)
            raise
        self.rows[row["key"]] = row

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def table_rows(tasks: Sequence[Task], done: Mapping[str, dict]) -> list[dict]:
    """The finished rows of ``tasks``, in plan order: ident columns, parameters, status, metrics."""
    out = []
    for t in tasks:
        r = done.get(t.key)
        if r is None:
            continue
        row = t.ident()
        row["status"] = r.get("status", "error")
        row["error"] = r.get("error", "")
        for k in METRICS:
            row[k] = r.get(k, r.get(RENAMED_FROM.get(k, "")))  # journals of older versions
        out.append(row)
    return out


def columns(param_keys: Sequence[str]) -> list[str]:
    return [*ID_COLUMNS, *param_keys, *STATUS_COLUMNS, *METRICS]


def _csv_cell(v: Any) -> str:
    """Numbers as ``repr``; text (level names, file names, ids, errors) through
    :func:`pfarena.textsafe.csv_text`, so a spreadsheet never runs it as a formula."""
    from ..textsafe import csv_text

    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return csv_text(v)
    return str(v)


def write_tables(rows: Sequence[dict], param_keys: Sequence[str], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``runs.csv`` (and ``runs.parquet`` when pyarrow imports) atomically; returns the paths."""
    from ..output import AtomicFile

    out = Path(out_dir)
    cols = columns(param_keys)
    if any("controller" in r for r in rows):  # a sweep of a --controller: which one, after the ids
        cols.insert(len(ID_COLUMNS), "controller")
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    with AtomicFile(out / RUNS_CSV, "w", newline="", confined=True) as fh:
        fh.write(buf.getvalue())
    paths = [out / RUNS_CSV]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return paths
    data = {c: [r.get(c) for r in rows] for c in cols}
    for c in (*param_keys, *METRICS):  # a column of mixed ints and floats is a float column
        if any(isinstance(v, float) for v in data[c]) and all(isinstance(v, (int, float)) or v is None
                                                                for v in data[c]):
            data[c] = [None if v is None else float(v) for v in data[c]]
    table = pa.table(data)
    with AtomicFile(out / RUNS_PARQUET, "wb", confined=True) as fh:
        pq.write_table(table, fh)
    paths.append(out / RUNS_PARQUET)
    return paths


def read_csv_rows(path: str | os.PathLike) -> list[dict]:
    """runs.csv back as dicts of strings (empty string for missing values)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _open_own(path: Path, flags: int, mode: str):
    """Open a file the sweep owns in its output directory: never through a symbolic link, never a
    FIFO or device (no blocking open). Raises OutputError for either."""
    import stat

    from ..output import OutputError

    try:
        fd = os.open(path, flags | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as e:
        if e.errno == getattr(__import__("errno"), "ELOOP", -1) or os.path.islink(path):
            raise OutputError(f"{path}: is a symbolic link; a sweep writes only real files inside its --out "
                              "directory (remove the link)") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OutputError(f"{path}: is not a regular file")
    if hasattr(os, "set_blocking"):
        os.set_blocking(fd, True)
    return open(fd, mode)
