"""Comparisons between groups of runs: does changing one setting (the stiffness, the
engine, the time step) move the free surface by more than another fill of the drum does?

The realisations of one setting (seeds) give the yardstick. For two groups A and B of
profiles ỹ(x̃) (reduced units, compared on |x̃| ≤ 0.8 on a common grid):

- within = the RMS difference between two realisations of the same group, pooled over both
  groups (every within-group pair);
- cross = the RMS difference between a member of A and a member of B, averaged over pairs;
- ratio = cross / within. Two groups drawn from one distribution give ratio ≈ 1 (with 2
  seeds per group, ratios up to ~1.5 happen by chance); a systematic change gives ratio ≫ 1.

Scalars (S, each end's slope, the mean slope, the bed's rotation rate) are compared the
same way: the difference of the group means against the seed-to-seed standard deviation.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path
from dataclasses import dataclass

import numpy as np

from .config import flatten
from .fileio import get_path, number_or_none
from .measure import bed_rotation_rate_field
from .metrics import COLLAPSE_X_MAX, _common_grid, _on_grid, shape_metrics

__all__ = ["RunSummary", "run_summary", "group_difference", "REPRODUCES_RATIO", "FinishedRun",
           "load_finished_run", "config_differences", "compare_runs"]

REPRODUCES_RATIO = 1.5   # cross/within below this: the setting moves the surface no more than a fill
SCALARS = ("S", "mean_slope", "slope_foot", "slope_top", "asymmetry", "a3", "omega_bed_over_omega",
           "max_overlap_over_d")


@dataclass
class RunSummary:
    """One run reduced to what the comparisons need."""

    label: str
    x: np.ndarray
    y: np.ndarray
    scalars: dict


def run_summary(label, folder, record, profile) -> RunSummary:
    """From a run folder's record (run.json), its profile (:class:`drumdem.fit.ProfileData`)
    and, for runs without per-sample series, its flow.csv (the bed's rotation rate)."""
    shape = shape_metrics(profile.x, profile.y)
    sc = {k: shape.get(k, math.nan) for k in ("S", "mean_slope", "slope_foot", "slope_top", "asymmetry", "a3")}
    om = record.get("config", {}).get("drum", {}).get("omega")
    bed = (record.get("results") or {}).get("bed_rotation") or {}
    ratio = bed.get("over_omega")
    if ratio is None and om:
        flow = Path(folder) / "flow.csv"
        if flow.is_file():
            data = np.genfromtxt(flow, delimiter=",", names=True)
            R = record["derived"]["R"]
            ratio = bed_rotation_rate_field(data["x_over_R"], data["y_over_R"], data["vx"], data["vy"],
                                            data["count"], R) / om
    sc["omega_bed_over_omega"] = math.nan if ratio is None else float(ratio)
    sc["max_overlap_over_d"] = float((record.get("diagnostics") or {}).get("max_overlap_over_d", math.nan))
    return RunSummary(label, np.asarray(profile.x, float), np.asarray(profile.y, float), sc)


def _rms(a: RunSummary, b: RunSummary, grid):
    d = _on_grid((a.x, a.y), grid) - _on_grid((b.x, b.y), grid)
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d ** 2))) if d.size else math.nan


def _finite_mean(v):
    """Mean of the finite values, NaN (quietly) when there is none."""
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def group_difference(ref: list[RunSummary], other: list[RunSummary], *, x_max=COLLAPSE_X_MAX,
                     n_grid=161) -> dict:
    """Profile and scalar differences of group ``other`` against group ``ref`` (module doc)."""
    grid = _common_grid([(r.x, r.y) for r in ref + other], x_max, n_grid)
    within = [_rms(a, b, grid) for g in (ref, other) for a, b in itertools.combinations(g, 2)]
    cross = [_rms(a, b, grid) for a in ref for b in other]
    w = float(np.sqrt(np.mean(np.square(within)))) if within else math.nan
    c = float(np.mean(cross)) if cross else math.nan
    out = {"n_ref": len(ref), "n_other": len(other), "within_rms": w, "within_pairs": within,
           "cross_rms": c, "cross_pairs": cross, "ratio": c / w if w > 0 else math.nan,
           "reproduces": bool(w > 0 and c / w <= REPRODUCES_RATIO), "scalars": {}}
    for k in SCALARS:
        a = np.array([r.scalars.get(k, math.nan) for r in ref], float)
        b = np.array([r.scalars.get(k, math.nan) for r in other], float)
        sd = [np.std(g, ddof=1) for g in (a, b) if np.isfinite(g).sum() >= 2]
        pooled = float(np.sqrt(np.mean(np.square(sd)))) if sd else math.nan
        ma, mb = _finite_mean(a), _finite_mean(b)
        diff = mb - ma
        out["scalars"][k] = {"ref_mean": ma, "other_mean": mb,
                             "difference": diff, "seed_sd": pooled,
                             "difference_over_sd": diff / pooled if pooled > 0 else math.nan}
    return out


# ---------------------------------------------------------------------------------------
# Finished run folders against each other (``./drumdem compare``).

NOT_A_SETTING = ("run.name",)   # differs between any two runs; says nothing of what made them


@dataclass
class FinishedRun:
    """A finished run folder: its record (run.json), its summary and the block errors of
    its shape numbers (run.json ``results.shape[k].error``, NaN where the record has none)."""

    folder: Path
    record: dict
    summary: RunSummary
    errors: dict


def _finite(v):
    v = number_or_none(v)
    return math.nan if v is None else v


def load_finished_run(folder) -> FinishedRun:
    """Read a finished run folder (run.json and profile.csv). Raises InputError naming the
    folder for anything else (no folder, an unfinished run, a record that is not JSON)."""
    import json

    from .errors import InputError
    from .profile_csv import read_profile_csv

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("run", str(folder), "not a folder")
    rec_path = folder / "run.json"
    if not rec_path.is_file():
        why = ("an unfinished run (checkpoint.npz, no run.json): compare finished runs"
               if (folder / "checkpoint.npz").is_file() else "no run.json: not a finished run folder")
        raise InputError("run", str(folder), why)
    try:
        record = json.loads(rec_path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as err:
        raise InputError("run", str(rec_path), f"not a JSON record ({err})") from None
    if not isinstance(record, dict):
        raise InputError("run", str(rec_path), "not a JSON object")
    profile = read_profile_csv(folder / "profile.csv")
    summary = run_summary(folder.name, folder, record, profile)
    shape = get_path(record, "results", "shape") or {}
    errors = {}
    for k in SCALARS:   # the shape numbers' block errors (run.json results.shape); NaN for the others
        errors[k] = _finite(get_path(shape, k, "error"))
    errors["omega_bed_over_omega"] = _finite(get_path(record, "results", "bed_rotation", "over_omega_error"))
    return FinishedRun(folder, record, summary, errors)


def config_differences(runs: list[FinishedRun]) -> dict:
    """The resolved-config keys (dotted) whose values are not the same in every run, with
    each run's value (None where a run's config lacks the key); ``run.name`` left out."""
    flats = [dict(flatten(r.record.get("config") or {})) for r in runs]
    keys = sorted(set().union(*flats))
    return {k: [f.get(k) for f in flats] for k in keys
            if k not in NOT_A_SETTING and any(f.get(k) != flats[0].get(k) for f in flats)}


def compare_runs(ref: list[FinishedRun], other: list[FinishedRun], *, x_max=COLLAPSE_X_MAX) -> dict:
    """Group ``other`` against group ``ref``: :func:`group_difference` (profile RMS, the
    seed-to-seed yardstick when a group has two runs or more, scalar differences against the
    seed scatter), plus what differs in the configs and, for every scalar, the difference
    against the runs' own block errors (the error of each group mean: sqrt(Σ e²)/n), the
    yardstick left when each group is one run."""
    res = group_difference([r.summary for r in ref], [r.summary for r in other], x_max=x_max)
    res["x_max"] = x_max
    res["config_differences"] = config_differences(ref + other)
    res["runs"] = [{"group": g, "folder": str(r.folder), "scalars": r.summary.scalars, "errors": r.errors}
                   for g, grp in (("ref", ref), ("other", other)) for r in grp]
    for k, s in res["scalars"].items():
        def mean_error(group):
            e = np.array([r.errors.get(k, math.nan) for r in group], float)
            return float(np.sqrt(np.sum(e ** 2)) / e.size) if np.all(np.isfinite(e)) else math.nan
        be = math.hypot(mean_error(ref), mean_error(other))
        s["block_error"] = be
        s["difference_over_block_error"] = s["difference"] / be if be > 0 else math.nan
    return res
