"""profile.csv, the free surface of a run (docs/run_folder.md): its columns, written once
here, its writer (from a measured :class:`drumdem.measure.FreeSurfaceProfile`) and its reader
(:class:`ProfileData`, what the fits and the study summary take).
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .fileio import write_rows

__all__ = ["PROFILE_CSV_COLUMNS", "PROFILE_COLUMNS", "ProfileData", "read_profile_csv", "write_profile_csv"]

# every column of profile.csv: the slice profile, then the side-view profile
PROFILE_CSV_COLUMNS = ("x_over_R", "y_over_R", "y_std_over_R", "n_samples",
                       "side_y_over_R", "side_y_std_over_R", "side_n_samples")
# the columns a fit reads (the slice profile)
PROFILE_COLUMNS = PROFILE_CSV_COLUMNS[:4]


@dataclass(frozen=True)
class ProfileData:
    """A measured surface: x/R, y/R, per-bin standard deviation of y/R, samples per bin."""

    x: np.ndarray
    y: np.ndarray
    sigma: np.ndarray
    n: np.ndarray

    def restrict(self, x_max):
        """The bins with |x̃| ≤ x_max."""
        keep = np.abs(self.x) <= x_max
        return ProfileData(self.x[keep], self.y[keep], self.sigma[keep], self.n[keep])

    def sem(self):
        """Standard error of the mean per bin, σ/sqrt(n) (samples assumed independent)."""
        return self.sigma / np.sqrt(np.maximum(self.n, 1))


def read_profile_csv(path, *, need_sigma=True):
    """Read a profile CSV (docs/run_folder.md, profile.csv) with columns ``x_over_R,y_over_R,y_std_over_R,n_samples``.

    Other columns are ignored, lines starting with '#' are comments, rows with
    n_samples == 0 or a NaN x/y are skipped. Rows come back sorted by x/R.
    need_sigma=False also takes a CSV of x_over_R,y_over_R alone (``./drumdem model --out``):
    σ is then NaN and n_samples 1 for every row.
    Raises InputError for a missing file, a missing column, a non-number or no usable row.
    """
    key = "profile"
    if not os.path.isfile(path):
        raise InputError(key, str(path), "file not found")
    with open(path, newline="", encoding="utf-8") as f:
        rows = [line for line in f if line.strip() and not line.lstrip().startswith("#")]
    reader = csv.DictReader(rows)
    header = [h.strip() for h in (reader.fieldnames or [])]
    wanted = PROFILE_COLUMNS if need_sigma else PROFILE_COLUMNS[:2]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise InputError(key, str(path), f"missing column(s) {', '.join(missing)}; "
                                         f"need {','.join(PROFILE_COLUMNS)}"
                                         + (" (a model CSV of x_over_R,y_over_R alone: --sigma none)"
                                            if need_sigma and "x_over_R" in header and "y_over_R" in header
                                            else ""))
    reader.fieldnames = header
    present = [c for c in PROFILE_COLUMNS if c in header]
    defaults = {"y_std_over_R": math.nan, "n_samples": 1.0}
    cols = {c: [] for c in PROFILE_COLUMNS}
    for lineno, row in enumerate(reader, start=2):
        try:
            vals = {c: float(row[c]) if c in present else defaults[c] for c in PROFILE_COLUMNS}
        except (TypeError, ValueError):
            raise InputError(key, str(path), f"row {lineno}: not a number in "
                                             f"{','.join(present)}") from None
        if not (vals["n_samples"] > 0) or not math.isfinite(vals["x_over_R"]) \
                or not math.isfinite(vals["y_over_R"]):
            continue
        for c in PROFILE_COLUMNS:
            cols[c].append(vals[c])
    if not cols["x_over_R"]:
        raise InputError(key, str(path), "no bin with n_samples > 0 and finite x, y")
    x = np.array(cols["x_over_R"])
    order = np.argsort(x, kind="stable")
    return ProfileData(x[order], np.array(cols["y_over_R"])[order],
                       np.array(cols["y_std_over_R"])[order], np.array(cols["n_samples"])[order])


def write_profile_csv(path, profile):
    """The free-surface profile, columns exactly PROFILE_CSV_COLUMNS (docs/run_folder.md):
    x/R (bin centre), the slice profile y/R, its std/R over samples and sample count, then
    the side-view profile the same way. ``profile``: a computed
    :class:`drumdem.measure.FreeSurfaceProfile`. NaN where a bin is empty."""
    R = profile.R
    x, y, s, n = profile.x / R, profile.y / R, profile.y_std / R, profile.n
    sy, ss, sn = profile.side_y / R, profile.side_y_std / R, profile.side_n
    write_rows(path, PROFILE_CSV_COLUMNS,
               zip(x, y, s, (int(v) for v in n), sy, ss, (int(v) for v in sn)))
