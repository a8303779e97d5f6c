#!/usr/bin/python3
"""What sets the S: the S(Λ, Fr) map of the DEM drums and two models' predictions over it.

    /usr/bin/python3 scripts/s_map.py [--out results/s_map] [STUDY_FOLDER ...]

Reads every complete run (run.json + profile.csv) under the study folders (default:
results/stiffness_s — its s >= 0.1 runs —, results/s_vs_froude, results/s_vs_lambda,
results/paper40, results/fig4b), and writes to --out:

- ``runs.csv``: one row per run: Λ, Fr, plate friction, periodic, the measured shape (S,
  mean/foot/top slopes), the measured shear constant a and bed rotation ω_b/Ω, and for each
  model (Eq. 7 and the inertial model of docs/inertial_model.md) its predicted S, slopes and
  the RMS of ỹ_model − ỹ_DEM over |x̃| ≤ 0.8;
- ``calibration.json``: the constants and the runs they came from;
- ``s_map.png``: S against Fr (one drum shape), S against Λ (one Fr), and the (Λ, Fr) plane.

Calibration, with no constant fitted to a drum it then predicts (the calibration drums are
marked ``calibration`` in runs.csv and left out of the prediction scores):
- μ_i from a drum without wall friction: the axially periodic drum, else the drum with
  frictionless plates (Eq. 7 is then the straight line ỹ = μ_i x̃, the inertial model its
  J > 0 version), at the Fr whose series holds the most drum lengths;
- μ_w from the longest frictional drum of that series (the smallest Λ), μ_i held.
The shear constant a and ω_b/Ω of each model evaluation are that run's measured values
(``a_measured`` from the flow fields, ``bed_rotation``); each model starts at x̃ = 0 from the
DEM surface's measured height there (the bed's real fill; calibration fits leave it free).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))

from drumdem.config import RunConfig  # noqa: E402
from drumdem.fit import fit_profile, read_profile_csv  # noqa: E402
from drumdem.inertial import InertialModel, fit_inertial_profile, groups_for_config  # noqa: E402
from drumdem.compare import run_summary  # noqa: E402
from drumdem.metrics import COLLAPSE_X_MAX, measured_shear, s_index, shape_metrics  # noqa: E402
from drumdem.model import LambdaModel  # noqa: E402

DEFAULT_STUDIES = ("results/stiffness_s", "results/s_vs_froude", "results/s_vs_lambda", "results/paper40",
                   "results/fig4b")
MIN_STIFFNESS = 0.1     # s = 0.01 misses s = 1 (results/stiffness_s): left out
SHAPE = ("S", "mean_slope", "slope_foot", "slope_top")


def measured_a(folder: Path, cfg: RunConfig) -> float:
    """The surface shear constant a = γ̇/sqrt(g/d) of a run (the study summary's ``a_measured``)."""
    path = folder / "flow_layer.csv"
    if not path.is_file():
        return math.nan
    data = np.genfromtxt(path, delimiter=",", names=True)
    return measured_shear(data["x_over_R"], data["h"], data["shear_rate"], d=cfg.d, lam=cfg.lam()).a


def s_of(x, y, sigma) -> float:
    """The S index as the run reports it (weights: the DEM profile's per-bin spread)."""
    ok = np.isfinite(y) & np.isfinite(x)
    return s_index(x[ok], y[ok], sigma[ok]).value


def load_runs(folders):
    runs = []
    for study in folders:
        study = Path(study)
        if not study.is_dir():
            continue
        for rj in sorted(study.glob("*/run.json")):
            folder = rj.parent
            rec = json.loads(rj.read_text())
            if not (folder / "profile.csv").is_file() or "results" not in rec:
                continue
            cfg = RunConfig(rec["config"])
            if cfg["time"]["stiffness"] < MIN_STIFFNESS:
                continue
            prof = read_profile_csv(folder / "profile.csv")
            om = run_summary(folder.name, folder, rec, prof).scalars.get("omega_bed_over_omega")
            a = measured_a(folder, cfg)
            runs.append({
                "study": study.name, "folder": folder.name, "cfg": cfg, "profile": prof,
                "Lambda": cfg.lam(), "Fr": cfg.froude(), "R_over_d": cfg["drum"]["R_over_d"],
                "L_over_d": cfg["drum"]["L_over_d"], "periodic": bool(cfg["drum"]["periodic"]),
                "omega": cfg["drum"]["omega"], "plates_mu": cfg.contact("plates")["mu"],
                "stiffness": cfg["time"]["stiffness"], "seed": cfg["run"]["seed"],
                "a": a, "omega_ratio": math.nan if om is None else float(om),
                **{f"dem_{k}": v for k, v in shape_metrics(prof.x, prof.y).items() if k in SHAPE},
                "dem_S": s_of(prof.x, prof.y, prof.sigma),
            })
    return runs


def centre_height(run) -> float:
    """ỹ of the DEM surface at x̃ = 0 (a line through the bins with |x̃| ≤ 0.2): where the
    models start, so that they are compared at the bed's measured fill (a packed bed stands
    ~0.06 R above the half-fill line of a continuum, results/s_map/README.md)."""
    p = run["profile"]
    sel = (np.abs(p.x) <= 0.2) & np.isfinite(p.y)
    return float(np.polyfit(p.x[sel], p.y[sel], 1)[1])


def eq7_profile(run, mu_i, mu_w, x):
    mu_w_run = mu_w if (run["plates_mu"] > 0 and not run["periodic"]) else 0.0
    a = run["a"] if math.isfinite(run["a"]) else 1.0
    return LambdaModel(mu_i, mu_w_run, run["Lambda"], a)(x, 0.0, centre_height(run), follow_wall=True)


def inertial_model(run, mu_i, mu_w):
    mu_w_run = mu_w if (run["plates_mu"] > 0 and not run["periodic"]) else 0.0
    a = run["a"] if math.isfinite(run["a"]) else 1.0
    om = run["omega_ratio"] if math.isfinite(run["omega_ratio"]) else 1.0
    return InertialModel.from_config(run["cfg"], mu_i, mu_w_run, a=a, omega_ratio=om)


def inertial_profile(run, mu_i, mu_w, x):
    return inertial_model(run, mu_i, mu_w)(x, 0.0, centre_height(run), follow_wall=True)


def rms(run, y_model):
    p = run["profile"]
    sel = (np.abs(p.x) <= COLLAPSE_X_MAX) & np.isfinite(y_model)
    return float(np.sqrt(np.mean((y_model[sel] - p.y[sel]) ** 2)))


def groups(run):
    a = run["a"] if math.isfinite(run["a"]) else 1.0
    om = run["omega_ratio"] if math.isfinite(run["omega_ratio"]) else 1.0
    return groups_for_config(run["cfg"], a=a, omega_ratio=om)


def calibrate(runs):
    """μ_i from a drum without wall friction (the periodic drum, else frictionless plates),
    μ_w from the smallest-Λ frictional drum of the same R and Fr, μ_i held."""
    def partners(p):
        return [r for r in runs if not r["periodic"] and r["plates_mu"] > 0
                and abs(r["Fr"] - p["Fr"]) < 1e-9 and r["R_over_d"] == p["R_over_d"]]

    def distinct_lengths(p):
        return len({r["L_over_d"] for r in partners(p)})

    no_wall = [r for r in runs if r["periodic"]] or [r for r in runs if r["plates_mu"] == 0]
    if not no_wall:
        raise SystemExit("s_map: no periodic or frictionless drum among the runs: μ_i cannot be calibrated")
    # the series with the most drum lengths at one Fr: one length calibrates μ_w, the others are predicted
    p = max(no_wall, key=lambda q: (distinct_lengths(q), q["periodic"], -q["seed"]))
    cands = partners(p)
    if not cands:
        raise SystemExit("s_map: no frictional drum at the calibration drum's Fr: μ_w cannot be calibrated")
    w = min(cands, key=lambda r: (r["Lambda"], r["seed"]))
    out = {"mu_i_from": f"{p['study']}/{p['folder']}", "mu_w_from": f"{w['study']}/{w['folder']}"}
    for model in ("eq7", "inertial"):
        prof_p, prof_w = p["profile"], w["profile"]
        if model == "eq7":
            fi = fit_profile(prof_p.x, prof_p.y, prof_p.sem(), lam=0.0, a=p["a"], mu_w=0.0, offset=True)
            mu_i = fi.values["mu_i"]
            fw = fit_profile(prof_w.x, prof_w.y, prof_w.sem(), lam=w["Lambda"], a=w["a"], mu_i=mu_i, offset=True)
        else:
            gp, gw = groups(p), groups(w)
            fi = fit_inertial_profile(prof_p.x, prof_p.y, prof_p.sem(), lam=0.0, inertia=gp.inertia,
                                      a=gp.a, omega_ratio=gp.omega_ratio, mu_w=0.0, offset=True)
            mu_i = fi.values["mu_i"]
            fw = fit_inertial_profile(prof_w.x, prof_w.y, prof_w.sem(), lam=gw.lam, inertia=gw.inertia,
                                      a=gw.a, omega_ratio=gw.omega_ratio, mu_i=mu_i, offset=True)
        out[model] = {"mu_i": mu_i, "mu_i_err": fi.errors.get("mu_i"),
                      "mu_w": fw.values["mu_w"], "mu_w_err": fw.errors.get("mu_w")}
    for r in runs:
        r["calibration"] = r is p or r is w
    return out


def predict(runs, cal):
    for r in runs:
        x = r["profile"].x
        for model, fn in (("eq7", eq7_profile), ("inertial", inertial_profile)):
            c = cal[model]
            try:
                y = np.asarray(fn(r, c["mu_i"], c["mu_w"], x), float)
            except Exception as e:  # a model that cannot reach the wall: say so in the table
                r[f"{model}_error"] = str(e)
                continue
            sh = shape_metrics(x, y)
            sh["S"] = s_of(x, y, r["profile"].sigma)
            for k in SHAPE:
                r[f"{model}_{k}"] = sh[k]
            r[f"{model}_rms"] = rms(r, y)
        r["inertia_J"] = groups(r).inertia


COLUMNS = ["study", "folder", "calibration", "R_over_d", "L_over_d", "periodic", "omega", "plates_mu",
           "stiffness", "seed", "Lambda", "Fr", "inertia_J", "a", "omega_ratio",
           *[f"dem_{k}" for k in SHAPE], *[f"eq7_{k}" for k in SHAPE], "eq7_rms",
           *[f"inertial_{k}" for k in SHAPE], "inertial_rms"]


def write_csv(runs, path):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in runs:
            w.writerow([_fmt(r.get(c, math.nan)) for c in COLUMNS])


def _fmt(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def scores(runs):
    """Per model: mean |S_model − S_DEM| and mean rms over the predicted (non-calibration) runs."""
    out = {}
    pred = [r for r in runs if not r["calibration"]]
    for model in ("eq7", "inertial"):
        ok = [r for r in pred if f"{model}_S" in r]
        out[model] = {
            "n": len(ok),
            "mean_abs_S_error": float(np.mean([abs(r[f"{model}_S"] - r["dem_S"]) for r in ok])) if ok else None,
            "mean_rms_over_R": float(np.mean([r[f"{model}_rms"] for r in ok])) if ok else None,
        }
    return out


def figure(runs, cal, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    styles = {True: dict(color="C3", label="frictional plates"), False: dict(color="C0", label="frictionless plates")}
    # (a) S against Fr on the R = 20 d, L = 5 d drum
    fr_series = [r for r in runs if not r["periodic"] and r["R_over_d"] == 20 and r["L_over_d"] == 5]
    for fric in (True, False):
        rs = sorted([r for r in fr_series if (r["plates_mu"] > 0) == fric], key=lambda r: r["Fr"])
        if not rs:
            continue
        ax[0].plot([r["Fr"] for r in rs], [r["dem_S"] for r in rs], "o", ms=6, **styles[fric])
        for model, ls in (("eq7", "--"), ("inertial", ":")):
            pts = [(r["Fr"], r.get(f"{model}_S")) for r in rs if f"{model}_S" in r]
            if pts:
                xs, ys = zip(*sorted(set(pts)))
                ax[0].plot(xs, ys, ls, color=styles[fric]["color"],
                           label=f"{'Eq. 7' if model == 'eq7' else 'inertial model'}, {styles[fric]['label']}")
    ax[0].set_xscale("log")
    ax[0].set_xlabel("Fr = RΩ²/g")
    ax[0].set_ylabel("S index")
    ax[0].set_title("R = 20 d, L = 5 d: S against Fr (Λ ∝ √Ω)")
    ax[0].legend(fontsize=7)
    # (b) S against Λ at the calibration Fr
    fr0 = next((r["Fr"] for r in runs if r["calibration"]), None)
    lam_series = sorted([r for r in runs if fr0 is not None and abs(r["Fr"] - fr0) < 1e-9 and r["R_over_d"] == 20
                         and (r["plates_mu"] > 0 or r["periodic"])], key=lambda r: r["Lambda"])
    if lam_series:
        ax[1].plot([r["Lambda"] for r in lam_series], [r["dem_S"] for r in lam_series], "o", color="C3", label="DEM")
        for model, ls in (("eq7", "--"), ("inertial", ":")):
            pts = sorted({(r["Lambda"], r[f"{model}_S"]) for r in lam_series if f"{model}_S" in r})
            if pts:
                xs, ys = zip(*pts)
                ax[1].plot(xs, ys, ls + "k", label="Eq. 7" if model == "eq7" else "inertial model")
        cal_runs = [r for r in lam_series if r["calibration"]]
        ax[1].plot([r["Lambda"] for r in cal_runs], [r["dem_S"] for r in cal_runs], "s", mfc="none", mec="k", ms=11,
                   label="calibration drums")
        ax[1].set_title(f"Fr = {fr0:.3f}, R = 20 d: S against Λ (frictional plates)")
    ax[1].set_xlabel("Λ = (dΩ²/g)^(1/4) R/L")
    ax[1].set_ylabel("S index")
    ax[1].legend(fontsize=7)
    # (c) the plane
    for fric, mk in ((True, "o"), (False, "^")):
        rs = [r for r in runs if (r["plates_mu"] > 0 and not r["periodic"]) == fric]
        if not rs:
            continue
        sc = ax[2].scatter([max(r["Lambda"], 1e-2) for r in rs], [r["Fr"] for r in rs], c=[r["dem_S"] for r in rs],
                           cmap="viridis", vmin=0, vmax=max(0.05, max(r["dem_S"] for r in runs)), marker=mk, s=70,
                           edgecolors="k", label="frictional plates" if fric else "frictionless / periodic")
    fig.colorbar(sc, ax=ax[2], label="S index (DEM)")
    ax[2].set_xscale("log")
    ax[2].set_yscale("log")
    ax[2].set_xlabel("Λ (periodic drums drawn at 0.01)")
    ax[2].set_ylabel("Fr")
    ax[2].set_title("the (Λ, Fr) plane")
    ax[2].legend(fontsize=7, loc="upper left")
    c7, ci = cal["eq7"], cal["inertial"]
    fig.suptitle(f"Calibrated: Eq. 7 μ_i = {c7['mu_i']:.3f}, μ_w = {c7['mu_w']:.3f}; "
                 f"inertial μ_i = {ci['mu_i']:.3f}, μ_w = {ci['mu_w']:.3f}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("studies", nargs="*", default=[str(ROOT / s) for s in DEFAULT_STUDIES])
    ap.add_argument("--out", default=str(ROOT / "results" / "s_map"))
    args = ap.parse_args(argv)
    runs = load_runs(args.studies)
    if not runs:
        raise SystemExit("s_map: no complete run with s >= 0.1 in " + ", ".join(args.studies))
    cal = calibrate(runs)
    predict(runs, cal)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(runs, out / "runs.csv")
    record = {"calibration": cal, "scores": scores(runs), "n_runs": len(runs),
              "studies": [Path(s).name for s in args.studies]}
    (out / "calibration.json").write_text(json.dumps(record, indent=1) + "\n")
    figure(runs, cal, out / "s_map.png")
    print(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
