"""``drumdem fit``: fit the Λ model (Eq. 7) to a measured profile CSV (docs/commands.md, fit;
the model: docs/physics.md, the Lambda model).

Given a run folder (or the profile.csv of one), Λ comes from the folder's run.json (else its
config.json) and, with the default options, the fit and the S index are the run's own
headline computation (:func:`drumdem.fit.headline_fit`, :func:`drumdem.fit.headline_s_index`):
the start height free, μ_w held at 0 when Λ = 0, S over all the bins."""
import json
import math
import os

from ..errors import InputError


def register(subparsers):
    p = subparsers.add_parser(
        "fit", help="fit μ_i, μ_w (or a) of the Λ model to a profile CSV",
        description="Least-squares fit of Eq. 7 to a profile CSV with columns "
                    "x_over_R,y_over_R,y_std_over_R,n_samples. Only β = μ_w Λ/√a is "
                    "identifiable from one profile: fit μ_w (a fixed) or a (with --mu-w).")
    p.add_argument("profile", help="profile CSV (docs/run_folder.md, profile.csv), a run folder, or a "
                                   "./drumdem model --out CSV (with --sigma none)")
    p.add_argument("--lambda", dest="lam", type=float, default=None,
                   help="Λ = (dΩ²/g)^(1/4) R/L of the run [-] (default: from the run folder's "
                        "run.json or config.json)")
    p.add_argument("--a", type=float, default=1.0,
                   help="shear-rate constant a, held fixed unless --fit-a (default 1)")
    p.add_argument("--mu-w", type=float, default=None,
                   help="hold μ_w at this value (needed by --fit-a; alone: fit μ_i only)")
    p.add_argument("--fit-a", action="store_true",
                   help="fit a instead of μ_w (needs --mu-w, e.g. from tan φ = μ_i + μ_w h/L)")
    p.add_argument("--offset", action="store_const", const=True, default=None,
                   help="also fit the start height ỹ0 at x̃ = 0 (fill not exactly 1/2); default: on "
                        "for a run folder's profile (as the run's own fit), off otherwise")
    p.add_argument("--no-offset", dest="offset", action="store_const", const=False,
                   help="hold ỹ0 = 0, also for a run folder's profile")
    p.add_argument("--x-max", type=float, default=0.9,
                   help="fit |x̃| <= X only (default 0.9: the model has no upward tail)")
    p.add_argument("--sigma", choices=("std", "sem", "none"), default="std",
                   help="per-bin σ: the y_std_over_R column (std), std/√n (sem) or unit "
                        "weights (none); default std")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    from .inertial_options import add_drum_options
    add_drum_options(p, fit=True)
    p.set_defaults(func=run)


def run_folder_of(profile):
    """(profile CSV path, run folder or None) of the ``profile`` argument: a run folder
    gives its profile.csv; a CSV is in a run folder when run.json or config.json is beside it."""
    if os.path.isdir(profile):
        return os.path.join(profile, "profile.csv"), profile
    folder = os.path.dirname(os.path.abspath(profile))
    if any(os.path.isfile(os.path.join(folder, f)) for f in ("run.json", "config.json")):
        return profile, folder
    return profile, None


def lambda_of_run(folder):
    """Λ of a run folder: run.json's derived.Lambda, else the config.json's (RunConfig.lam)."""
    from ..config import RunConfig

    rj = os.path.join(folder, "run.json")
    try:
        if os.path.isfile(rj):
            with open(rj, encoding="utf-8") as fh:
                lam = json.load(fh).get("derived", {}).get("Lambda")
            if isinstance(lam, (int, float)):
                return float(lam)
        cj = os.path.join(folder, "config.json")
        if os.path.isfile(cj):
            with open(cj, encoding="utf-8") as fh:
                return RunConfig(json.load(fh)).lam()
    except (OSError, ValueError) as err:
        raise InputError("--lambda", None, f"not given, and the run folder {folder} cannot be read ({err})") from None
    raise InputError("--lambda", None, f"not given, and {folder} has no run.json or config.json")


def run(args):
    from ..fit import fit_profile, headline_fit, headline_s_index, read_profile_csv

    args.profile, folder = run_folder_of(args.profile)
    if args.lam is None:
        if folder is None:
            raise InputError("--lambda", None, f"required: {args.profile} is not in a run folder "
                                               "(no run.json or config.json beside it)")
        args.lam = lambda_of_run(folder)
    if not math.isfinite(args.lam) or args.lam < 0:
        raise InputError("--lambda", args.lam, "must be >= 0 (Λ = (dΩ²/g)^(1/4) R/L)")
    if not (math.isfinite(args.a) and args.a > 0):
        raise InputError("--a", args.a, "must be > 0")
    headline = (folder is not None and args.offset is not False and args.mu_w is None and not args.fit_a
                and args.a == 1.0 and args.x_max == 0.9 and args.sigma == "std")
    if args.offset is None:
        args.offset = folder is not None
    if args.inertial:
        from .inertial_options import run_fit
        return run_fit(args)
    if not (math.isfinite(args.x_max) and 0 < args.x_max <= 1):
        raise InputError("--x-max", args.x_max, "must lie in (0, 1]")
    if args.fit_a and args.mu_w is None:
        raise InputError("--fit-a", True, "needs --mu-w: only β = μ_w Λ/√a enters Eq. 7, so "
                                          "μ_w and a cannot both be fitted")
    data = read_profile_csv(args.profile, need_sigma=args.sigma != "none")
    sigma = {"std": data.sigma, "sem": data.sem(), "none": None}[args.sigma]
    if headline:
        # the run's own fit of its profile (run.json results.fit)
        r = headline_fit(data.x, data.y, data.sigma, args.lam)
    else:
        r = fit_profile(data.x, data.y, sigma, lam=args.lam, a=args.a, mu_w=args.mu_w,
                        fit_a=args.fit_a, offset=args.offset, x_max=args.x_max)
    # S over all the bins, as the run's headline S (run.json results.s_index)
    try:
        s_all = headline_s_index(data.x, data.y, data.sigma)
    except ValueError:
        s_all = None
    if args.json:
        d = r.as_dict()
        d.update({"profile": args.profile, "sigma": args.sigma, "lambda": args.lam, "s_index": s_all,
                  "run_folder": folder, "as_run": headline})
        print(json.dumps(d))
        return 0
    print(f"fit of Eq. 7 to {args.profile}: {r.n_points} bins with |x/R| <= {r.x_max:g}, "
          f"Λ = {args.lam:g}" + (" (run folder)" if folder is not None else "") + f", σ = {args.sigma}"
          + (" (the run's own fit)" if headline else ""))
    for n in r.names:
        print(f"  {n:5s} = {r.values[n]:.6g} ± {r.errors[n]:.2g}")
    for n, v in r.fixed.items():
        if n != "lambda":
            print(f"  {n:5s} = {v:g} (fixed)")
    print(f"  β = μ_w Λ/√a = {r.beta:.6g}")
    from ..fit import unphysical
    note = unphysical(r.values)
    if note:
        print(f"  warning: {note}")
    print(f"  residual RMS = {r.residual_rms:.3e} R, χ²/dof = {r.chi2:.4g}/{r.dof} = "
          f"{r.reduced_chi2:.4g}" + (" (errors scaled by χ²/dof)" if r.errors_scaled else ""))
    s_txt = "n/a" if s_all is None else (f"{s_all['value']:.4g}" + (f" ± {s_all['error']:.2g}"
                                                                   if math.isfinite(s_all["error"]) else ""))
    m_txt = "n/a" if r.s_index_model is None else f"{r.s_index_model:.4g}"
    print(f"  S index: measured {s_txt}, model {m_txt}")
    if not r.success:
        print(f"  warning: least squares did not converge: {r.message}")
        return 1
    return 0
