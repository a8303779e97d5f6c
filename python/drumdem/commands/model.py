"""``drumdem model``: solve the Λ model (Eq. 7) and write the surface, or draw Fig. 3
(docs/commands.md, model; the model: docs/physics.md, the Lambda model)."""
import json
import math
import os
import sys

import numpy as np

from ..errors import InputError

FIG3_BETAS = (0.0, 0.5, 1.0, 2.0, 4.0)


def register(subparsers):
    p = subparsers.add_parser(
        "model", help="solve the Λ model dỹ/dx̃ = μ_i + μ_w Λ/√a sqrt(1−x̃²−ỹ²) (Eq. 7)",
        description="Solve Eq. 7 of Taberlet, Richard & Hinch (2006) from a start point to "
                    "the wall and write the surface as CSV (x_over_R,y_over_R), or draw the "
                    "paper's Fig. 3 with --figure3.")
    p.add_argument("--mu-i", type=float, help="internal friction μ_i [-]")
    p.add_argument("--mu-w", type=float, help="end-plate friction μ_w [-]")
    p.add_argument("--lambda", dest="lam", type=float, help="Λ = (dΩ²/g)^(1/4) R/L [-]")
    p.add_argument("--a", type=float, default=1.0, help="shear-rate constant a (γ̇ = a√(g/d)), "
                                                        "default 1 [-]")
    p.add_argument("--out", help="write the profile CSV here (default: print it)")
    p.add_argument("--euler", type=float, metavar="H",
                   help="use the paper's forward Euler scheme with step H [R] instead")
    p.add_argument("--fill", type=float, metavar="F",
                   help="start at (0, ỹ0) chosen to give filling fraction F (default: origin, F=1/2)")
    p.add_argument("--y0", type=float, default=None, help="start height at x̃ = 0 [R]")
    p.add_argument("--n", type=int, default=201,
                   help="points between the wall crossings (accurate solver), default 201")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--figure3", metavar="OUT.png",
                   help="draw Fig. 3 (R = 1, μ_i = 0.3 unless --mu-i, several β = μ_w Λ)")
    p.add_argument("--beta", type=float, nargs="+", default=None,
                   help=f"β values for --figure3 (default {' '.join(map(str, FIG3_BETAS))})")
    from .inertial_options import add_drum_options
    add_drum_options(p)
    p.set_defaults(func=run)


def check_start(args):
    """The start of a model surface: --fill (a filling fraction) or --y0 (ỹ at x̃ = 0), not both."""
    if args.fill is not None and args.y0 is not None:
        raise InputError("--fill", args.fill, "give either --fill or --y0, not both")
    if args.fill is not None and not (0 < args.fill < 1):
        raise InputError("--fill", args.fill, "must lie strictly between 0 and 1")
    if args.y0 is not None and not abs(args.y0) < 1:
        raise InputError("--y0", args.y0, "must lie inside the drum, |ỹ0| < 1")


def _need(value, key):
    if value is None:
        raise InputError(key, None, "required (or use --figure3)")
    if not math.isfinite(value):
        raise InputError(key, value, "must be a finite number")
    return value


def _check_common(args):
    if args.lam is not None and (not math.isfinite(args.lam) or args.lam < 0):
        raise InputError("--lambda", args.lam, "must be >= 0 (Λ = (dΩ²/g)^(1/4) R/L)")
    if not (math.isfinite(args.a) and args.a > 0):
        raise InputError("--a", args.a, "must be > 0")


def run(args):
    _check_common(args)
    if args.inertial:
        from .inertial_options import run_model
        return run_model(args)
    if args.figure3:
        return _figure3(args)
    from ..metrics import model_s_index
    from ..model import LambdaModel

    mu_i, mu_w, lam = _need(args.mu_i, "--mu-i"), _need(args.mu_w, "--mu-w"), \
        _need(args.lam, "--lambda")
    check_start(args)
    if args.euler is not None and not (2e-8 <= args.euler <= 0.5):
        raise InputError("--euler", args.euler, "Euler step h must lie in [2e-8, 0.5] (units of R)")
    if args.n < 2:
        raise InputError("--n", args.n, "need at least 2 points")

    model = LambdaModel(mu_i, mu_w, lam, args.a)
    y0 = 0.0
    if args.fill is not None:
        y0 = model.start_for_filling(args.fill)
    elif args.y0 is not None:
        y0 = args.y0
    accurate = model.profile(None, 0.0, y0)
    if args.euler is not None:
        prof = model.euler(args.euler, 0.0, y0)
        inside = (prof.x > accurate.left[0]) & (prof.x < accurate.right[0])
        ref = model(prof.x[inside], 0.0, y0)
        euler_err = float(np.max(np.abs(prof.y[inside] - ref))) if inside.any() else math.nan
    else:
        xs = np.linspace(accurate.left[0], accurate.right[0], args.n)
        prof = model.profile(xs, 0.0, y0)
        # The ends are the crossings themselves (dense output at the root, not re-evaluated).
        y = prof.y.copy()
        y[0], y[-1] = accurate.left[1], accurate.right[1]
        prof = type(prof)(xs, y, accurate.left, accurate.right, accurate.filling_fraction)
        euler_err = None
    try:
        s_model = model_s_index(model, 0.0, y0)
    except ValueError:
        s_model = math.nan

    summary = {"mu_i": mu_i, "mu_w": mu_w, "lambda": lam, "a": args.a, "beta": model.beta,
               "scheme": "euler" if args.euler is not None else "dopri5",
               "euler_h": args.euler, "y0": y0, "filling_fraction": prof.filling_fraction,
               "left_wall": list(prof.left), "right_wall": list(prof.right),
               "s_index": s_model, "n_points": int(prof.x.size)}
    if euler_err is not None:
        summary["euler_max_error"] = euler_err
    if args.out:
        d = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(d):
            raise InputError("--out", args.out, "directory does not exist")
        prof.to_csv(args.out)
        summary["out"] = args.out
    if args.json:
        if not args.out:
            summary["x_over_R"] = prof.x.tolist()
            summary["y_over_R"] = prof.y.tolist()
        print(json.dumps(summary))
        return 0
    lines = [f"Λ model (Eq. 7): μ_i = {mu_i:g}, μ_w = {mu_w:g}, Λ = {lam:g}, a = {args.a:g}, "
             f"β = μ_w Λ/√a = {model.beta:.6g}",
             f"scheme: {summary['scheme']}" + (f" h = {args.euler:g}, max |Euler − accurate| = "
                                               f"{euler_err:.3e}" if euler_err is not None else ""),
             f"start: (0, {y0:.12g})",
             f"filling fraction: {prof.filling_fraction:.12f}",
             f"wall crossings: ({prof.left[0]:.12f}, {prof.left[1]:.12f}) "
             f"({prof.right[0]:.12f}, {prof.right[1]:.12f})",
             f"S index (model): {s_model:.6g}"]
    if args.out:
        print("\n".join(lines))
        print(f"profile written to {args.out}")
    else:
        print("\n".join("# " + s for s in lines))
        prof.to_csv(sys.stdout)
    return 0


def _figure3(args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..model import LambdaModel

    mu_i = 0.3 if args.mu_i is None else args.mu_i
    betas = FIG3_BETAS if args.beta is None else tuple(args.beta)
    if any(not math.isfinite(b) or b < 0 for b in betas):
        raise InputError("--beta", list(betas), "β = μ_w Λ must be >= 0")
    out = args.figure3
    d = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(d):
        os.makedirs(d, exist_ok=True)

    fig, ax = plt.subplots(figsize=(5.2, 5.2))
    t = np.linspace(0, 2 * np.pi, 721)
    ax.plot(np.cos(t), np.sin(t), color="0.3", lw=1.2)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(betas)))
    for beta, c in zip(betas, colors):
        # β = μ_w Λ: any (μ_w, Λ) with that product gives the same curve (a = 1).
        p = LambdaModel(mu_i, 1.0, beta).profile()
        ax.plot(p.x, p.y, color=c, lw=1.8, label=f"β = {beta:g}")
    ax.set_aspect("equal")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("x / R")
    ax.set_ylabel("y_surf / R")
    ax.set_title(f"Λ model (Eq. 7), μ_i = {mu_i:g}, R = 1")
    ax.legend(loc="lower right", frameon=False, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    plt.close(fig)
    print(f"Fig. 3 written to {out} (μ_i = {mu_i:g}, β = {', '.join(f'{b:g}' for b in betas)})")
    return 0
