"""A study's summary: every number of summary.csv and summary.json, computed from the
complete runs' folders whether or not figures are drawn (docs/run_folder.md, a study
folder): per-run rows, the joint fit of Eq. 7, β with μ_i from the frictionless drum, and the
numbers behind the figures (collapse at equal Λ, stiffness z-scores, Eq. 1 pooled, group
comparisons, the model's S(Λ) curves). :mod:`drumdem.study.figures` only draws them.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .. import metrics
from ..compare import group_difference, run_summary
from ..config import G
from ..fileio import atomic_open, fmt_csv as _fmt_csv, get_path as _get, jsonable, number_or_none as _num
from ..fileio import read_csv_columns as _read_csv_columns
from ..fit import beyond_plates, fit_profile, joint_fit, joint_fit_identified, read_profile_csv
from ..measure import Eq1Fit, eq1_pairs, fit_eq1
from ..model import LambdaModel, predicted_s_index
from .expansion import RUN_JSON, Study, StudyPoint, _format_value
from .figures import DRAWERS
from .runner import point_status

__all__ = ["summarize", "summary_inputs", "current_summary", "SUMMARY_COLUMNS", "SummaryContext", "NUMBERS", "collapse_numbers",
           "stiffness_numbers", "eq1_numbers", "s_vs_lambda_numbers", "group_comparison"]


class _Run:
    """A completed run of the study as the summary sees it: its record and its files."""

    def __init__(self, point: StudyPoint, folder: Path, record: dict):
        self.point, self.folder, self.record = point, folder, record
        self.lam = float(record.get("derived", {}).get("Lambda", point.config.lam()))
        self._profile = self._layer = None

    @property
    def label(self):
        return self.point.label

    @property
    def plate_mu(self):
        return self.point.config.contact("plates")["mu"]

    @property
    def periodic(self):
        return bool(self.point.config["drum"]["periodic"])

    @property
    def profile(self):
        if self._profile is None:
            self._profile = read_profile_csv(self.folder / "profile.csv")
        return self._profile

    def shear(self):
        """The measured shear constant (:func:`drumdem.metrics.measured_shear`) from the
        flowing layer, or None without flow_layer.csv or a measured layer."""
        if not (self.folder / "flow_layer.csv").is_file():
            return None
        lay = self.layer()
        m = metrics.measured_shear(lay.x, lay.h, lay.shear_rate, d=self.point.config.d, lam=self.lam, g=G)
        return m if m.n_bins else None

    def layer(self):
        """Rows of flow_layer.csv as an object :func:`drumdem.measure.eq1_pairs` takes."""
        if self._layer is None:
            cols = _read_csv_columns(self.folder / "flow_layer.csv")
            cfg = self.point.config
            self._layer = SimpleNamespace(x=cols["x_over_R"], tan_phi=cols["tan_phi"], h=cols["h"],
                                          h_over_L=cols["h_over_L"], shear_rate=cols["shear_rate"],
                                          cell_size=cfg["measure"]["grid_d"] * cfg.d)
        return self._layer


SUMMARY_COLUMNS = ("point", "label", "status", "N", "Lambda", "Fr", "S", "S_err", "S_blocks", "S_blocks_err",
                   "slope_centre", "slope_edge",
                   "mean_slope", "mean_slope_err", "slope_foot", "slope_foot_err", "slope_top", "slope_top_err",
                   "asymmetry", "asymmetry_err", "a3", "a3_err", "omega_bed_over_omega", "omega_bed_over_omega_err",
                   "steady_from_rotations", "steady_in_window", "shear_rate", "h_over_d", "a_measured", "Lambda_a",
                   "fit_mu_i", "fit_mu_i_err", "fit_mu_w", "fit_mu_w_err", "fit_y0",
                   "fit_unphysical", "fit_beyond_plates", "mu_i_ref", "beta", "beta_err",
                   "eq1_mu_i", "eq1_mu_i_err", "eq1_mu_w", "eq1_mu_w_err", "eq1_unphysical",
                   "max_overlap_over_d", "fill_fraction", "wall_time_s", "resumed",
                   "config_hash", "folder", "error")


def _row(study: Study, p: StudyPoint, folder: Path, status: str, rec: dict | None, error: str | None,
         run: "_Run | None" = None, root=None):
    d = p.config.derived()
    res = (rec or {}).get("results") or {}
    row = {"point": p.index, "label": p.label, "status": status}
    row.update({k: v for k, v in p.values})
    row.update({"N": _get(rec, "diagnostics", "n") or d["N"], "Lambda": d["Lambda"], "Fr": d["Fr"],
                "S": _num(_get(res, "s_index", "value")), "S_err": _num(_get(res, "s_index", "error")),
                # the two slopes of the S index (docs/physics.md): the flattening of Fig. 4 shows in them
                # even where S itself is ~0 (the plates then raise the whole surface)
                "slope_centre": _num(_get(res, "s_index", "s_c")),
                "slope_edge": _num(_get(res, "s_index", "s_e")),
                # the same S index unweighted, its error from blocks of the window: what varies
                # between stretches of the run, where S_err is the instantaneous surface's spread
                "S_blocks": _num(_get(res, "shape", "S", "value")),
                "S_blocks_err": _num(_get(res, "shape", "S", "error")),
                # each end alone and the cubic term (the S index pools both ends), errors from
                # blocks of the window; the bed's own rotation rate (slip on the cylinder)
                **{f"{k}{suf}": _num(_get(res, "shape", k, part))
                   for k in ("mean_slope", "slope_foot", "slope_top", "asymmetry", "a3")
                   for suf, part in (("", "value"), ("_err", "error"))},
                "omega_bed_over_omega": _num(_get(res, "bed_rotation", "over_omega")),
                "omega_bed_over_omega_err": _num(_get(res, "bed_rotation", "over_omega_error")),
                "steady_from_rotations": _num(_get(rec, "steady_state", "steady_from_rotations")),
                "steady_in_window": _get(rec, "steady_state", "steady_in_window"),
                **_shear_columns(run.shear() if run else None, p.config.d),
                "fit_mu_i": _num(_get(res, "fit", "values", "mu_i")),
                "fit_mu_i_err": _num(_get(res, "fit", "errors", "mu_i")),
                "fit_mu_w": _num(_get(res, "fit", "values", "mu_w")),
                "fit_mu_w_err": _num(_get(res, "fit", "errors", "mu_w")),
                "fit_y0": _num(_get(res, "fit", "values", "y0")),
                # a single-profile fit with μ_i or μ_w < 0 fits nothing physical: say so
                "fit_unphysical": (None if _get(res, "fit", "values") is None else
                                   any((_num(_get(res, "fit", "values", k)) or 0.0) < 0 for k in ("mu_i", "mu_w"))),
                # ... and one whose μ_w exceeds the plates' own μ (by > 2σ) is no wall friction:
                # on frictionless plates any such μ_w is the fit's degeneracy (read β, fit.beyond_plates)
                "fit_beyond_plates": _fit_beyond_plates(res, p.config, d["Fr"]),
                "eq1_mu_i": _num(_get(res, "eq1", "mu_i")), "eq1_mu_i_err": _num(_get(res, "eq1", "mu_i_error")),
                "eq1_mu_w": _num(_get(res, "eq1", "mu_w")), "eq1_mu_w_err": _num(_get(res, "eq1", "mu_w_error")),
                # the same for the run's Eq. 1 fit (tan φ against h/L)
                "eq1_unphysical": (None if _get(res, "eq1", "mu_w") is None else
                                   any((_num(_get(res, "eq1", k)) or 0.0) < 0 for k in ("mu_i", "mu_w"))),
                "max_overlap_over_d": _num(_get(rec, "diagnostics", "max_overlap_over_d")),
                "fill_fraction": _num(_get(rec, "fill_fraction", "value")),
                "wall_time_s": _num(_get(rec, "timings", "total")),
                "resumed": _get(rec, "protocol", "resumed"),
                "config_hash": p.hash, "folder": study.folder_label(folder, root or folder.parent),
                "error": error or ""})
    if run is not None and ("shape" not in res or "bed_rotation" not in res):
        # a run made before run.json held them: from its files, read once
        for k, v in _shape_from_files(run).items():
            if row.get(k) is None:
                row[k] = v
    return row


def _fit_beyond_plates(res: dict, config, froude: float) -> bool | None:
    """Whether the run's single-profile Eq. 7 fit puts μ_w above the plates' friction
    coefficient by more than two standard errors (:func:`drumdem.fit.beyond_plates`); None
    without such a fit or without plates (the periodic drum fits no μ_w)."""
    mu_w = _num(_get(res, "fit", "values", "mu_w"))
    if mu_w is None or config["drum"]["periodic"]:
        return None
    err = _num(_get(res, "fit", "errors", "mu_w"))
    return beyond_plates({"mu_w": mu_w}, config.contact("plates")["mu"], froude, err) is not None


def _shape_from_files(run) -> dict:
    """Shape columns of a run made before run.json held them (no per-sample series, so no
    block errors): from its profile.csv and flow.csv (drumdem.compare.run_summary)."""
    sc = run_summary(run.label, run.folder, run.record, run.profile).scalars
    return {k: _num(sc.get(k)) for k in ("mean_slope", "slope_foot", "slope_top", "asymmetry", "a3",
                                         "omega_bed_over_omega")}


def _beta_columns(runs, rows, log=print):
    """β = μ_w Λ/√a of each run with end plates, fitted with μ_i held at the value of the
    frictionless-plate or periodic drum of the same R, Ω and stiffness in the study (Eq. 7 with μ_w = 0
    is the line ỹ = μ_i x̃; one profile alone ties μ_i, μ_w and ỹ0 together). Fills the
    columns mu_i_ref, beta, beta_err of ``rows`` in place; empty without such a drum."""
    def key(r):  # the same drum and contacts but for the plates (and L, which μ_w = 0 ignores)
        c = r.point.config
        return (round(c.R, 12), round(c["drum"]["omega"], 12), c["time"]["stiffness"], c["time"]["dt"],
                c["contact"]["tangential"], c["run"]["backend"])

    refs = {}
    for r in runs:
        if r.plate_mu == 0 or r.periodic:
            pr = r.profile
            try:
                fr = fit_profile(pr.x, pr.y, None, lam=0.0 if r.periodic else r.lam, mu_w=0.0, offset=True)
                refs.setdefault(key(r), []).append(fr.values["mu_i"])
            except Exception as err:  # noqa: BLE001
                log(f"warning: μ_i of {r.label} not fitted ({err})")
    by_point = {r.point.index: r for r in runs}
    for row in rows:
        row.update(mu_i_ref=None, beta=None, beta_err=None)
        r = by_point.get(row["point"])
        if r is None or key(r) not in refs:
            continue
        mu_i = float(np.mean(refs[key(r)]))
        row["mu_i_ref"] = mu_i
        if r.periodic or r.plate_mu == 0 or r.lam == 0:
            continue
        pr = r.profile
        try:
            fr = fit_profile(pr.x, pr.y, None, lam=r.lam, mu_i=mu_i, offset=True)
        except Exception as err:  # noqa: BLE001
            log(f"warning: β of {r.label} not fitted ({err})")
            continue
        lam = r.lam
        row["beta"] = fr.beta
        row["beta_err"] = fr.errors["mu_w"] * lam


def _shear_columns(m, d: float) -> dict:
    """Summary columns of a :class:`drumdem.metrics.MeasuredShear` (empty without one)."""
    if m is None:
        return {"shear_rate": None, "h_over_d": None, "a_measured": None, "Lambda_a": None}
    return {"shear_rate": m.shear_rate, "h_over_d": m.h / d, "a_measured": m.a, "Lambda_a": m.lambda_a}


# =========================================================================================
# the numbers behind the figures: each function returns (numbers, plot data); the numbers
# go into summary.json (under the figure's name) whether or not the figure is drawn, the
# plot data only to :mod:`drumdem.study.figures`. A study with nothing to compare gives
# {"skipped": reason}.

def _mu_w_group(run):
    """The run's μ_w group of the joint fit: one per plate friction; None (no wall term) for
    frictionless plates on a drum with plates."""
    return None if run.plate_mu == 0 and not run.periodic else f"mu_plate={_format_value(run.plate_mu)}"


def _group_plate_mu(runs, group):
    """The plates' μ of a joint-fit μ_w group (None if no run is in it)."""
    return next((r.plate_mu for r in runs if _mu_w_group(r) == group), None)


class SummaryContext:
    """What the numbers and the figures of a study see: the study, its folder, the complete
    runs, the joint fit (or None, with ``jf_why`` when the runs do not identify one), the
    summary rows and the log."""

    def __init__(self, study, root, runs, jf, rows, log, jf_why=None):
        self.study, self.root, self.runs, self.jf, self.rows, self.log = study, root, runs, jf, rows, log
        self.jf_why = jf_why

    def index(self, run):
        return self.runs.index(run)

    def model_y(self, run, x):
        k = self.index(run)
        return self.jf.model(k)(x, 0.0, self.jf.y0[k], follow_wall=True)

    def _plate_mu(self, group):
        return _group_plate_mu(self.runs, group)

    def jf_title(self):
        if self.jf is None:
            return ("joint fit not made: μ_i, μ_w not identified by these runs"
                    if self.jf_why else "joint fit unavailable")
        parts = [f"μ_i={self.jf.mu_i:.3f}±{self.jf.mu_i_error:.3f}"]
        parts += [f"μ_w={v:.2f}±{self.jf.mu_w_error[g]:.2f}" + (f" ({g})" if len(self.jf.mu_w) > 1 else "")
                  + (" > plates' μ: read as β"
                     if beyond_plates({"mu_w": v}, self._plate_mu(g), 0.0, self.jf.mu_w_error[g]) else "")
                  for g, v in self.jf.mu_w.items()]
        return "model, joint fit: " + ", ".join(parts)


def _no_numbers(ctx, **opts):
    return {}, None


def series_numbers(ctx, series="Lambda"):
    if not ctx.runs:
        return {"skipped": "no complete run"}, None
    return {"series": series}, None


def lambda_groups(runs, tolerance):
    """Runs sorted by Λ, grouped where consecutive Λ differ by at most ``tolerance``."""
    groups: list[list] = []
    for r in sorted(runs, key=lambda r: r.lam):
        if groups and abs(r.lam - groups[-1][0].lam) <= tolerance:
            groups[-1].append(r)
        else:
            groups.append([r])
    return groups


def collapse_numbers(ctx, tolerance=0.005):
    """The collapse of runs at equal Λ (within ``tolerance``) in numbers (docs/physics.md,
    shape metrics): the spread within the group against the separation from runs at other
    Λ, or, when the study has none, from the flat surface closest to the group (a straight
    line fitted to its bins: the S shape must stand out of the spread)."""
    groups = [g for g in lambda_groups(ctx.runs, tolerance) if len(g) >= 2]
    if not groups:
        return {"skipped": "no two complete runs at equal Λ"}, None
    results, plot = [], []
    for grp in groups:
        lam = float(np.mean([r.lam for r in grp]))
        profiles = [r.profile for r in grp]
        other_runs = [r for r in ctx.runs if r not in grp]
        others = [r.profile for r in other_runs]
        ref_text = "runs at other Λ"
        model = flat = None
        y0m = mu_w = 0.0
        if ctx.jf is not None:
            ks = [ctx.index(r) for r in grp]
            y0m = float(np.mean([ctx.jf.y0[k] for k in ks]))
            mu_w = float(np.mean([ctx.jf.mu_w_of(k) for k in ks]))
            model = LambdaModel(ctx.jf.mu_i, mu_w, lam, ctx.jf.a)
        if not others:
            # no run at another Λ: measure against the flat surface closest to the group (the
            # straight line fitted to all its bins), a lower bound on the distance to any
            # flat ground state ỹ0 + μ_i x̃
            px = np.concatenate([r.profile.x for r in grp])
            py = np.concatenate([r.profile.y for r in grp])
            sel = np.abs(px) <= metrics.COLLAPSE_X_MAX
            slope, icpt = np.polyfit(px[sel], py[sel], 1)
            fx = np.linspace(-metrics.COLLAPSE_X_MAX, metrics.COLLAPSE_X_MAX, 161)
            others = [(fx, icpt + slope * fx)]
            flat = (fx, icpt + slope * fx)
            ref_text = f"best flat surface (line fitted to the group, slope {slope:.3f})"
        c = metrics.collapse(profiles, others)
        res = {"lambda": lam, "points": [r.point.index for r in grp], "labels": [r.label for r in grp],
               "spread": c["spread"], "separation": c["separation"], "ratio": c["ratio"],
               "pairs": c["pairs"], "to_others": c["to_others"],
               "other_labels": [r.label for r in other_runs] or [ref_text],
               "separation_reference": ref_text}
        if ctx.jf is not None:
            mx = [np.sqrt(np.mean((ctx.model_y(r, r.profile.x[np.abs(r.profile.x) <= 0.8])
                                   - r.profile.y[np.abs(r.profile.x) <= 0.8]) ** 2)) for r in grp]
            res["model_rms"] = [float(v) for v in mx]
        results.append(res)
        plot.append(SimpleNamespace(runs=grp, lam=lam, model=model, y0=y0m, mu_w=mu_w, flat=flat,
                                    ref_text=ref_text, spread=c["spread"], separation=c["separation"]))
        ctx.log(f"collapse at Λ = {lam:.3f} ({len(grp)} runs): spread {c['spread']:.4f} R, separation "
                f"{c['separation']:.4f} R from {ref_text}, ratio {c['ratio']:.3f}")
    return {"collapse": results}, plot


def s_vs_lambda_numbers(ctx, lambda_max=None):
    """The model's S index against Λ, :func:`drumdem.model.predicted_s_index` for the
    joint-fit μ_i, μ_w (one curve per μ_w group; the frictionless-plate group is flat)."""
    runs = [r for r in ctx.runs if _num(_get(r.record, "results", "s_index", "value")) is not None]
    if not runs:
        return {"skipped": "no complete run with an S index"}, None
    lam_hi = lambda_max or max(0.1, 1.15 * max(r.lam for r in runs))
    grid = np.linspace(0.0, lam_hi, 41)
    curves, plot = {}, []
    if ctx.jf is not None:
        for g in list(ctx.jf.mu_w) + ([None] if None in ctx.jf.groups else []):
            mw = ctx.jf.mu_w.get(g, 0.0) if g is not None else 0.0
            s = [predicted_s_index(ctx.jf.mu_i, mw, lam, ctx.jf.a) for lam in grid]
            curves[str(g)] = {"lambda": grid.tolist(), "S": [float(v) for v in s]}
            plot.append((g, mw, s))
    return {"model_curves": curves}, SimpleNamespace(runs=runs, grid=grid, curves=plot)


def _eq1_record(fit):
    """A run's recorded Eq. 1 fit with its unphysical flag derived from its numbers, so a
    run.json written before the flag existed is flagged in the summary too."""
    if not isinstance(fit, dict) or "unphysical" in fit:
        return fit
    keys = ("mu_i", "mu_w", "mu_i_error", "mu_w_error", "n", "rms_residual")
    if any(_num(fit.get(k)) is None for k in keys):
        return fit
    flag = Eq1Fit(**{k: fit[k] for k in keys}).unphysical
    return {**fit, "unphysical": flag} if flag else fit


def eq1_numbers(ctx):
    """Eq. 1 on the measured flow: tan φ against h/L from every run's flow_layer.csv (the
    pairs :func:`drumdem.measure.eq1_pairs` keeps) and the pooled straight-line fit
    (:func:`drumdem.measure.fit_eq1`)."""
    pooled_t, pooled_q, per_run, pts = [], [], [], []
    for r in ctx.runs:
        if r.periodic or not (r.folder / "flow_layer.csv").is_file():
            continue
        t, q, _ = eq1_pairs(r.layer())
        if t.size == 0:
            continue
        pts.append((r, t, q))
        pooled_t.append(t)
        pooled_q.append(q)
        per_run.append({"point": r.point.index, "n": int(t.size), "fit": _eq1_record(_get(r.record, "results", "eq1"))})
    if not pooled_t:
        return {"skipped": "no run with measured (tan φ, h/L) pairs"}, None
    t, q = np.concatenate(pooled_t), np.concatenate(pooled_q)
    info = {"per_run": per_run, "n": int(t.size)}
    fe = None
    try:
        fe = fit_eq1(t, q)
        info["pooled"] = fe.as_dict()
        ctx.log(f"Eq. 1 pooled over {len(per_run)} run(s), {t.size} bins: μ_i = {fe.mu_i:.3f} ± "
                f"{fe.mu_i_error:.3f}, μ_w = {fe.mu_w:.3f} ± {fe.mu_w_error:.3f}"
                + (f" — {fe.unphysical}" if fe.unphysical else ""))
    except ValueError as err:
        info["pooled"] = {"error": str(err)}
    return {"eq1": info}, SimpleNamespace(points=pts, q_max=q.max(), fit=fe)


def stiffness_numbers(ctx, reference=0, error="sem"):
    """Stiffness check (docs/physics.md, stiffness factor): per bin
    z = (ỹ_k − ỹ_ref)/sqrt(e_k² + e_ref²) of each run against the reference point, e the
    standard error of the mean (σ/sqrt(n), samples taken as independent, so |z| is if
    anything inflated) or σ itself; the S index difference and its z."""
    ref = next((r for r in ctx.runs if r.point.index == reference), None)
    if ref is None or len(ctx.runs) < 2:
        return {"skipped": f"needs the reference point {reference} and another complete run"}, None
    out, zs = [], []
    for r in ctx.runs:
        if r is ref:
            continue
        pr, rp = r.profile, ref.profile
        common, ia, ib = np.intersect1d(np.round(rp.x, 9), np.round(pr.x, 9), return_indices=True)
        ea, eb = stiffness_error(rp, error)[ia], stiffness_error(pr, error)[ib]
        den = np.sqrt(ea ** 2 + eb ** 2)
        ok = np.isfinite(den) & (den > 0)
        z = np.full(common.shape, np.nan)
        z[ok] = (pr.y[ib][ok] - rp.y[ia][ok]) / den[ok]
        zs.append((r, common, z))
        zf = z[np.isfinite(z)]
        sa = _num(_get(ref.record, "results", "s_index", "value"))
        sb = _num(_get(r.record, "results", "s_index", "value"))
        dS = sb - sa if sa is not None and sb is not None else None
        eS = math.hypot(_num(_get(ref.record, "results", "s_index", "error")) or 0.0,
                        _num(_get(r.record, "results", "s_index", "error")) or 0.0)
        res = {"reference": ref.point.index, "other": r.point.index, "error": error, "n_bins": int(zf.size),
               "rms_z": float(np.sqrt(np.mean(zf ** 2))) if zf.size else None,
               "max_abs_z": float(np.max(np.abs(zf))) if zf.size else None,
               "fraction_abs_z_below_2": float(np.mean(np.abs(zf) < 2)) if zf.size else None,
               "rms_dy_over_R": float(np.sqrt(np.nanmean((pr.y[ib] - rp.y[ia]) ** 2))),
               "delta_S": dS, "delta_S_z": (dS / eS if dS is not None and eS else None)}
        out.append(res)
        ctx.log(f"stiffness: {r.label} vs {ref.label}: RMS z {res['rms_z']:.2f}, max |z| {res['max_abs_z']:.2f} "
                f"over {res['n_bins']} bins, RMS Δỹ {res['rms_dy_over_R']:.4f} R")
    return {"stiffness": out}, SimpleNamespace(reference=ref, error=error, z=zs,
                                               yerr=[(r, stiffness_error(r.profile, error)) for r in ctx.runs])


def stiffness_error(pr, error):
    """The per-bin error of the stiffness check: σ/sqrt(n) ("sem") or σ ("std")."""
    return pr.sigma / np.sqrt(np.maximum(pr.n, 1)) if error == "sem" else pr.sigma


def group_comparison(ctx, by, within=None, reference=None):
    """For every value of ``by`` other than ``reference`` (default: the first),
    :func:`drumdem.compare.group_difference` against the reference group, separately for
    each value of ``within``. Realisations (seeds) make a group. Returns (table, the run
    summaries by (within value, by value))."""
    summaries = {}
    for r in ctx.runs:
        key = (r.point.value(within) if within else None, r.point.value(by))
        summaries.setdefault(key, []).append(run_summary(r.label, r.folder, r.record, r.profile))
    values = []
    for p in ctx.study.points:
        v = p.value(by)
        if v not in values:
            values.append(v)
    ref = values[0] if reference is None else reference
    out = []
    for w in sorted({k[0] for k in summaries}, key=lambda v: (v is None, v)):
        for v in values:
            if v == ref or (w, v) not in summaries or (w, ref) not in summaries:
                continue
            res = group_difference(summaries[(w, ref)], summaries[(w, v)])
            out.append({"by": by, "reference": ref, "value": v, "within": within, "within_value": w, **res})
            ctx.log(f"{by} = {v} vs {ref}" + (f" ({within} = {w})" if within else "") +
                    f": profile RMS {res['cross_rms']:.4f} R against {res['within_rms']:.4f} R between "
                    f"realisations (ratio {res['ratio']:.2f}: {'reproduces' if res['reproduces'] else 'does NOT reproduce'})")
    return out, summaries


def groups_numbers(ctx, by="time.stiffness", within=None, reference=None):
    table, summaries = group_comparison(ctx, by, within, reference)
    if not table:
        return {"skipped": "needs a reference group and another complete group"}, None
    return {"groups": table}, SimpleNamespace(by=by, within=within, table=table, summaries=summaries)


def paper_panels_numbers(ctx, file, panels, captions=None, title=None):
    """The numbers of a paper-layout figure: per panel, the paper's caption and the run's
    shape (S, the slope of each end, the mean slope, the bed's rotation rate), or the text
    of a case not run."""
    out = []
    for k, entry in enumerate(panels):
        item = {"panel": chr(ord("a") + k), "caption": captions[k] if captions else None}
        if isinstance(entry, str):
            item.update(point=None, status="not run", text=entry)
        else:
            row = ctx.rows[entry]
            item.update(point=entry, label=row.get("label"), status=row.get("status"),
                        **{key: row.get(key) for key in PANEL_NUMBERS})
        out.append(item)
    return {"title": title, "panels": out}, None


PANEL_NUMBERS = ("Lambda", "Fr", "N", "S", "S_err", "S_blocks", "S_blocks_err", "slope_foot", "slope_foot_err",
                 "slope_top", "slope_top_err", "mean_slope", "mean_slope_err", "omega_bed_over_omega")


# figure name → its numbers (summary.json "figures"[name], and the top-level "collapse",
# "stiffness", "eq1", "groups")
NUMBERS = {"side_views": _no_numbers, "paper_panels": paper_panels_numbers, "fig4_series": series_numbers, "fig5_collapse": collapse_numbers,
           "s_vs_lambda": s_vs_lambda_numbers, "eq1": eq1_numbers, "stiffness": stiffness_numbers,
           "groups": groups_numbers}


def figure_key(name, opts):
    """A figure's key in summary.json "figures": its name, or name:file for a figure kind a
    study may draw more than once (paper_panels)."""
    return f"{name}:{opts['file']}" if opts.get("file") else name


def summary_inputs(study: Study, root, outcomes: dict | None = None, figures=True) -> str:
    """A digest of everything a summary is computed from: the study's points (their config
    hashes), figures and overrides, each point's state, and the bytes of every complete
    run's run.json (rewritten whenever a run is made again). Two summaries with the same
    digest written by the same code hold the same numbers."""
    root = Path(root)
    outcomes = outcomes or {}
    h = hashlib.sha256()
    h.update(json.dumps({"name": study.name, "figures": study.figures, "with_figures": bool(figures),
                         "overrides": [[k, v] for k, v in study.overrides]},
                        sort_keys=True, default=str).encode())
    for p in study.points:
        folder = study.folder(p, root)
        status = point_status(folder, p.hash)
        oc = outcomes.get(p.index, {})
        error = oc.get("error") if oc.get("status") == "failed" else None
        h.update(f"\n{p.index} {p.hash} {study.folder_label(folder, root)} {status} {error}\n".encode())
        if status == "done":
            try:
                h.update(hashlib.sha256((folder / RUN_JSON).read_bytes()).digest())
            except OSError as err:
                h.update(f"unreadable {err}".encode())
    return h.hexdigest()[:16]


def current_summary(study: Study, root, outcomes: dict | None = None, *, figures=True) -> dict | None:
    """The summary already in <root> when nothing it is computed from changed since it was
    written (``summary_inputs``) and its files are all there, else None. Writing it again
    would only move its timestamp (and, on another CPU, its fits' last digits)."""
    root = Path(root)
    try:
        with open(root / "summary.json") as fh:
            old = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(old, dict) or old.get("inputs") != summary_inputs(study, root, outcomes, figures):
        return None
    if not (root / "summary.csv").exists():
        return None
    for info in (old.get("figures") or {}).values():
        if isinstance(info, dict) and "file" in info and not (root / Path(info["file"]).name).exists():
            return None
    return old


def summarize(study: Study, root, outcomes: dict | None = None, *, log=print, figures=True) -> dict:
    """Write <root>/summary.csv, summary.json and (unless ``figures`` is False) the study's
    figures from whatever runs are complete; failed or missing runs are listed, never fatal.
    Every number is computed with or without the figures. Returns the summary dict."""
    from ..protocol import code_version

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    inputs = summary_inputs(study, root, outcomes, figures)
    outcomes = outcomes or {}
    rows, runs, failed, incomplete = [], [], [], []
    for p in study.points:
        folder = study.folder(p, root)
        status = point_status(folder, p.hash)
        oc = outcomes.get(p.index, {})
        error = oc.get("error") if oc.get("status") == "failed" else None
        rec = run = None
        if status == "done":
            try:
                with open(folder / RUN_JSON) as fh:
                    rec = json.load(fh)
                run = _Run(p, folder, rec)
                runs.append(run)
            except (OSError, ValueError) as err:
                status, error = "failed", f"unreadable run.json ({err})"
        if status != "done":
            status = "failed" if error else status
            (failed if status in ("failed", "conflict") else incomplete).append(
                {"point": p.index, "slug": p.slug, "folder": study.folder_label(folder, root), "status": status,
                 "error": error})
        rows.append(_row(study, p, folder, status, rec, error, run, root))

    _beta_columns(runs, rows, log)
    summary = {"study": {"name": study.name, "description": study.description,
                         "file": str(study.path) if study.path else None,
                         "base": str(study.base_path) if study.base_path else None,
                         "root": str(root), "swept": study.swept,
                         "overrides": [[k, v] for k, v in study.overrides]},
               "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "inputs": inputs, "code": code_version(),
               "total": len(study.points), "complete": len(runs),
               "failed": failed, "incomplete": incomplete,
               "runs": rows, "joint_fit": None, "figures": {}, "notes": []}

    # the joint fit, shared by the figures
    jf, jf_why = None, None
    if runs:
        groups = [_mu_w_group(r) for r in runs]
        jf_why = joint_fit_identified([r.lam for r in runs], groups)
        if jf_why:
            summary["notes"].append(f"joint fit not made: {jf_why}")
            log(f"joint fit not made over {len(runs)} run(s): {jf_why}")
    if runs and not jf_why:
        try:
            jf = joint_fit([r.profile for r in runs], [r.lam for r in runs], groups=groups)
            summary["joint_fit"] = dict(jf.as_dict(), points=[r.point.index for r in runs])
            mw, mwe = jf.single_mu_w
            mw_text = ", ".join(f"μ_w[{g}] = {v:.3f} ± {jf.mu_w_error[g]:.3f}"
                                for g, v in jf.mu_w.items()) or "μ_w not fitted"
            log(f"joint fit over {len(runs)} run(s): μ_i = {jf.mu_i:.3f} ± {jf.mu_i_error:.3f}, {mw_text}, "
                f"χ²/dof = {jf.reduced_chi2:.2f}")
            # a μ_w above the plates' own μ is not a wall friction (fit.beyond_plates): say so
            froude = max(r.point.config.derived()["Fr"] for r in runs)
            beyond = [b for g, v in jf.mu_w.items()
                      if (b := beyond_plates({"mu_w": v}, _group_plate_mu(runs, g), froude, jf.mu_w_error[g]))]
            if beyond:
                summary["joint_fit"]["beyond_plates"] = "; ".join(beyond)
                log(f"  joint fit: {summary['joint_fit']['beyond_plates']}")
            if jf.mu_i < 0 or any(v < 0 for v in jf.mu_w.values()):
                note = ("unphysical (a friction coefficient < 0): Eq. 7 with positive frictions does not "
                        "fit these profiles")
                summary["joint_fit"]["unphysical"] = note
                log(f"  joint fit: {note}")
        except Exception as err:  # noqa: BLE001
            summary["notes"].append(f"joint fit failed: {type(err).__name__}: {err}")
            log(f"warning: joint fit failed ({err})")

    # the numbers of every figure, then (with ``figures``) the figure drawn from them
    ctx = SummaryContext(study, root, runs, jf, rows, log, jf_why)
    for name, opts in study.figures:
        key = figure_key(name, opts)
        try:
            numbers, plot = NUMBERS[name](ctx, **opts)
            if figures and "skipped" not in numbers:
                numbers = {"file": DRAWERS[name](ctx, numbers, plot, **opts), **numbers}
            summary["figures"][key] = numbers
        except Exception as err:  # noqa: BLE001 - a figure never stops the summary
            summary["figures"][key] = {"error": f"{type(err).__name__}: {err}"}
            log(f"warning: figure {key} failed: {err}")
    for name, info in summary["figures"].items():
        for key in ("collapse", "stiffness", "eq1", "groups"):
            if isinstance(info, dict) and key in info:
                summary.setdefault(key, info[key])

    # summary.csv
    cols = list(SUMMARY_COLUMNS[:3]) + study.swept + list(SUMMARY_COLUMNS[3:])
    with atomic_open(root / "summary.csv") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt_csv(r.get(c)) for c in cols])
    with atomic_open(root / "summary.json") as fh:
        json.dump(summary, fh, indent=2, default=jsonable)
        fh.write("\n")
    return summary
