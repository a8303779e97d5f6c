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

from .measure import bed_rotation_rate_field
from .metrics import COLLAPSE_X_MAX, _common_grid, _on_grid, shape_metrics

__all__ = ["RunSummary", "run_summary", "group_difference", "REPRODUCES_RATIO"]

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
        diff = float(np.nanmean(b) - np.nanmean(a))
        out["scalars"][k] = {"ref_mean": float(np.nanmean(a)), "other_mean": float(np.nanmean(b)),
                             "difference": diff, "seed_sd": pooled,
                             "difference_over_sd": diff / pooled if pooled > 0 else math.nan}
    return out
