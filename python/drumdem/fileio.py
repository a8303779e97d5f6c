"""Files and numbers shared by every writer and reader: atomic writes (a reader sees no
file, the previous complete file or the new complete file, never a half-written one), the
one JSON encoder of every record, JSON files, number formatting in CSVs, and the small
readers of records (a number or None, a nested key, a CSV as columns).
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import WriteError, os_cause

__all__ = ["current_umask", "atomic_open", "jsonable", "write_json", "finite_or_none", "nonfinite_to_none", "number_or_none",
           "get_path", "fmt_number", "fmt_csv", "read_csv_columns", "write_rows"]


def current_umask() -> int:
    """The process umask, read without changing it (Linux: /proc/self/status); elsewhere
    by setting and restoring it."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


@contextlib.contextmanager
def atomic_path(path):
    """Yield the name of a temporary file next to ``path`` (mode from the umask: mkstemp's
    0600 would make results unreadable to others, 0644 under umask 022 like any file the
    user makes); on a clean exit fsync it and ``os.replace`` it onto ``path`` (then fsync the
    folder: the rename itself durable, POSIX); on an exception delete it. For a writer that
    takes a file name (VTK's); :func:`atomic_open` gives a file object."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".",
                                   suffix=".tmp")
    except OSError as err:
        raise WriteError(path, err, kept=os.path.exists(path)) from err
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        os.close(fd)
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        # a failed write (a full disk: ENOSPC, also when zipfile or a codec reports it as
        # 'seek of closed file'): one error naming the path and the cause (WriteError)
        cause = os_cause(err)
        if cause is not None:
            raise WriteError(path, cause, kept=os.path.exists(path)) from err
        raise
    with contextlib.suppress(OSError):
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


@contextlib.contextmanager
def atomic_open(path, mode="w", **kwargs):
    """Open a temporary file next to ``path`` for writing (:func:`atomic_path`); on a clean
    exit it replaces ``path``, on an exception it is deleted. mode 'w' (text, UTF-8,
    newline='\\n' unless given) or 'wb'."""
    if "b" not in mode:
        kwargs.setdefault("encoding", "utf-8")
        kwargs.setdefault("newline", "\n")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as f:
            yield f


def jsonable(v):
    """The ``default`` of every ``json.dump`` of a record: numpy scalars and arrays as plain
    numbers and lists, paths as strings."""
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"not JSON serialisable: {type(v)}")


def write_json(path, obj):
    """``obj`` as indented JSON with a final newline, written atomically."""
    with atomic_open(path) as fh:
        json.dump(obj, fh, indent=2, default=jsonable)
        fh.write("\n")


def finite_or_none(v):
    """A float for JSON: None for None or a non-finite number (JSON has no NaN)."""
    return None if v is None or not math.isfinite(v) else float(v)


def nonfinite_to_none(obj):
    """JSON has no NaN/Infinity: every non-finite float of a nested dict/list/tuple as None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: nonfinite_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [nonfinite_to_none(v) for v in obj]
    return obj


def number_or_none(v):
    """A record's value as a finite float, or None (missing, not a number, non-finite)."""
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def get_path(d, *path):
    """d[path[0]][path[1]]..., None where a level is missing or not a dict."""
    for p in path:
        if not isinstance(d, dict):
            return None
        d = d.get(p)
    return d


def fmt_number(v):
    """A float in a run folder's CSVs: 10 significant digits, ``nan`` for NaN."""
    v = float(v)
    if math.isnan(v):
        return "nan"
    return format(v, ".10g")


def fmt_csv(v):
    """A cell of a summary CSV: empty for None, true/false, 10 significant digits."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return format(v, ".10g")
    return str(v)


def read_csv_columns(path) -> dict:
    """A numeric CSV with one header line as {column: float array}."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header = [h.strip() for h in rows[0]]
    data = np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float).reshape(-1, len(header))
    return {h: data[:, i] for i, h in enumerate(header)}


def write_rows(path, columns, rows):
    """A CSV of a run folder, atomically: one header line, integers as integers, floats
    with :func:`fmt_number`."""
    with atomic_open(path) as f:
        f.write(",".join(columns) + "\n")
        for row in rows:
            f.write(",".join(fmt_number(v) if not isinstance(v, (int, np.integer)) else str(int(v))
                             for v in row) + "\n")
