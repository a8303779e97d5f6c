"""``--inertial`` for ``drumdem model`` and ``drumdem fit``: the inertial model of the flowing
layer (drumdem.inertial, docs/inertial_model.md). Not a subcommand (no ``register``): model.py
and fit.py add these options to their parsers and hand over when ``--inertial`` is given.

The drum is given by its groups, in one of four ways (first match wins):
``--config RUN.toml|config.json`` (a RunConfig or a run folder's config.json),
``--omega W --R-over-d N --L-over-d M [--d D]`` (SI, d default 0.008 m),
``--lambda L --froude F --d-over-r X [--d D]``, or ``--lambda L --inertia J`` (J directly).
"""
import json
import math
import os
import sys

import numpy as np

from ..errors import InputError
from ..physics import D, G

D_DEFAULT = D  # m, the reference grain (docs/physics.md, frame)


def add_drum_options(p, *, fit=False):
    """The inertial options shared by ``model`` and ``fit`` (``--lambda`` and ``--a`` are
    the commands' own)."""
    g = p.add_argument_group("inertial model (--inertial; docs/inertial_model.md)")
    g.add_argument("--inertial", action="store_true",
                   help="use the inertial model dỹ/dx̃ = (μ_i + β√(1−r̃²) + J x̃)/(1 − J ỹ) "
                        "instead of Eq. 7")
    g.add_argument("--config", metavar="FILE",
                   help="the drum from a run config (TOML) or a run folder's config.json")
    g.add_argument("--omega", type=float, help="drum rotation Ω [rad/s] (with --R-over-d, --L-over-d)")
    g.add_argument("--R-over-d", dest="R_over_d", type=float, help="drum radius R/d [-]")
    g.add_argument("--L-over-d", dest="L_over_d", type=float, help="drum length L/d [-]")
    g.add_argument("--d", type=float, default=None,
                   help=f"grain diameter d [m] (default {D_DEFAULT}); gives the SI numbers")
    g.add_argument("--froude", type=float, help="Fr = RΩ²/g [-] (with --lambda, --d-over-r)")
    g.add_argument("--d-over-r", dest="d_over_R", type=float, help="d/R [-] (with --froude)")
    g.add_argument("--inertia", type=float,
                   help="J = γ̇ ω_bed R/g [-] directly (with --lambda; no thickness in d)")
    g.add_argument("--omega-ratio", type=float, default=1.0,
                   help="bed rotation ω_bed/Ω (measured, e.g. 0.996), default 1 [-]")
    g.add_argument("--mu-2", dest="mu_2", type=float, default=None,
                   help="basal μ(I) = μ_i + (μ_2 − μ_i)/(1 + I_0/I) with this μ_2 (default: "
                        "constant μ_i); needs the thickness in d (not with --inertia)")
    g.add_argument("--i0", type=float, default=0.279, help="I_0 of μ(I), default 0.279")
    g.add_argument("--solid-fraction", type=float, default=0.6,
                   help="solid fraction of the layer in I, default 0.6")
    if fit:
        g.add_argument("--mu-i", type=float, default=None, help="hold μ_i at this value")
        g.add_argument("--fill", type=float, default=None,
                       help="filling fraction the start height is solved for (default 1/2; "
                            "ignored with --offset)")


def _finite(key, v, positive=False, nonneg=False):
    if v is None or not math.isfinite(v) or (positive and not v > 0) or (nonneg and v < 0):
        rule = "> 0" if positive else (">= 0" if nonneg else "a finite number")
        raise InputError(key, v, f"must be {rule}")
    return v


def _load_config(path):
    from ..config import RunConfig
    if not os.path.isfile(path):
        raise InputError("--config", path, "file not found")
    if path.endswith(".json"):
        with open(path, encoding="utf-8") as f:
            try:
                raw = json.load(f)
            except json.JSONDecodeError as err:
                raise InputError("--config", path, f"not JSON ({err.msg}, line {err.lineno})") from None
        return RunConfig(raw.get("config", raw) if isinstance(raw, dict) else raw)
    return RunConfig.from_file(path)


def resolve(args):
    """(Λ, J, InertialGroups or None, source text) from the command line."""
    from ..inertial import groups_for_config, inertial_groups
    from ..model import froude as froude_number, lambda_number

    a = _finite("--a", args.a, positive=True)
    ratio = _finite("--omega-ratio", args.omega_ratio, positive=True)
    lam = args.lam
    if lam is not None:
        _finite("--lambda", lam, nonneg=True)
    groups, source = None, None
    if args.config:
        cfg = _load_config(args.config)
        groups = groups_for_config(cfg, a, ratio)
        source = f"config {args.config}"
    elif args.omega is not None:
        _finite("--omega", args.omega, nonneg=True)
        for key, v in (("--R-over-d", args.R_over_d), ("--L-over-d", args.L_over_d)):
            if v is None:
                raise InputError(key, None, "required with --omega")
            _finite(key, v, positive=True)
        d = D_DEFAULT if args.d is None else _finite("--d", args.d, positive=True)
        R, L = args.R_over_d * d, args.L_over_d * d
        groups = inertial_groups(lam=lambda_number(d, args.omega, G, R, L),
                                 froude=froude_number(R, args.omega, G),
                                 d_over_R=1.0 / args.R_over_d, a=a, omega_ratio=ratio, R=R)
        source = f"Ω = {args.omega:g} rad/s, R = {args.R_over_d:g} d, L = {args.L_over_d:g} d, d = {d:g} m"
    elif args.froude is not None:
        if lam is None:
            raise InputError("--lambda", None, "required with --froude")
        if args.d_over_R is None:
            raise InputError("--d-over-r", None, "required with --froude (J = a ω̂ sqrt(Fr R/d))")
        _finite("--froude", args.froude, nonneg=True)
        _finite("--d-over-r", args.d_over_R, positive=True)
        R = None if args.d is None else _finite("--d", args.d, positive=True) / args.d_over_R
        groups = inertial_groups(lam=lam, froude=args.froude, d_over_R=args.d_over_R, a=a,
                                 omega_ratio=ratio, R=R)
        source = f"Λ = {lam:g}, Fr = {args.froude:g}, d/R = {args.d_over_R:g}"
    elif args.inertia is not None:
        if lam is None:
            raise InputError("--lambda", None, "required with --inertia")
        _finite("--inertia", args.inertia, nonneg=True)
        if args.mu_2 is not None:
            raise InputError("--mu-2", args.mu_2, "μ(I) needs the thickness in grain diameters: "
                                                  "give the drum (--froude/--d-over-r, --omega or --config)")
        return lam, args.inertia, None, f"Λ = {lam:g}, J = {args.inertia:g}"
    else:
        raise InputError("--inertial", True, "give the drum: --config FILE, --omega with "
                                             "--R-over-d/--L-over-d, --froude with --d-over-r, "
                                             "or --inertia J (each with --lambda unless --config/--omega)")
    # The drum's own Λ is used; a --lambda given with it (fit requires one) must agree to the
    # rounding of a printed value.
    if lam is not None and abs(lam - groups.lam) > 1e-3 * max(1.0, groups.lam):
        raise InputError("--lambda", lam, f"disagrees with Λ = {groups.lam:.6g} of the drum ({source}); "
                                          "leave --lambda out (model) or give that value (fit)")
    return groups.lam, groups.inertia, groups, source


def _mu_of_i(args, groups):
    """The μ(I) keywords of InertialModel from --mu-2, --i0, --solid-fraction (none without
    --mu-2: the constant-μ_i law)."""
    if args.mu_2 is None:
        return {}
    _finite("--mu-2", args.mu_2)
    return dict(mu_2=args.mu_2, i0=_finite("--i0", args.i0, positive=True),
                solid_fraction=_finite("--solid-fraction", args.solid_fraction, positive=True),
                h0_over_d=groups.h0_over_d)


def _model(args, mu_i, mu_w, lam, inertia, groups):
    from ..inertial import InertialModel
    kw = _mu_of_i(args, groups)
    try:
        return InertialModel(mu_i, mu_w, lam, inertia, args.a, args.omega_ratio, **kw), kw
    except ValueError as err:
        raise InputError("--inertial", f"μ_i={mu_i:g}, μ_w={mu_w:g}", str(err)) from None


def run_model(args):
    """``drumdem model --inertial``: the surface, h and u across the drum."""
    from .model import _need, check_start
    if args.euler is not None:
        raise InputError("--euler", args.euler, "the Euler scheme is Eq. 7's only; drop it with --inertial")
    if args.figure3:
        raise InputError("--figure3", args.figure3, "Fig. 3 is Eq. 7's; drop it with --inertial")
    mu_i, mu_w = _need(args.mu_i, "--mu-i"), _need(args.mu_w, "--mu-w")
    check_start(args)
    if args.n < 2:
        raise InputError("--n", args.n, "need at least 2 points")
    lam, inertia, groups, source = resolve(args)
    model, _ = _model(args, mu_i, mu_w, lam, inertia, groups)
    try:
        if args.y0 is not None:
            y0 = float(args.y0)
        else:
            y0 = model.start_for_filling(0.5 if args.fill is None else args.fill)
        accurate = model.profile(None, 0.0, y0)
        xs = np.linspace(accurate.left[0], accurate.right[0], args.n)
        y = model(xs, 0.0, y0)
        y[0], y[-1] = accurate.left[1], accurate.right[1]
        layer = model.layer(xs, y)
        s_model = model.s_index(0.0, y0)
        shape = model.shape(y0=y0)
    except ValueError as err:
        raise InputError("--inertial", source, str(err)) from None
    root = np.sqrt(np.maximum(0.0, 1.0 - xs**2 - y**2))
    cols = {"x_over_R": xs, "y_over_R": y, "h_over_L": layer["h_over_L"]}
    if groups is not None:
        cols["h_over_R"] = groups.h0_over_R * root
        cols["h_over_d"] = groups.h0_over_d * root
    cols["u_mean_over_sqrt_gR"] = layer["u_mean_over_sqrt_gR"]
    if groups is not None and groups.u0 is not None:
        cols["u_surface_m_s"] = 2.0 * groups.u0 * root   # u_s = γ̇ h = 2ū
    for k in ("tan_phi", "mu", "plate_term", "inertial_term"):
        cols[k] = layer[k]

    summary = {"model": "inertial", "mu_i": mu_i, "mu_w": mu_w, "lambda": lam, "inertia": inertia,
               "a": args.a, "omega_ratio": args.omega_ratio, "beta": model.beta,
               "mu_of_i": model.mu_of_i, "drum": source,
               "groups": None if groups is None else groups.as_dict(), "y0": y0,
               "filling_fraction": accurate.filling_fraction,
               "left_wall": list(accurate.left), "right_wall": list(accurate.right),
               "s_index": s_model, "shape": shape, "n_points": int(xs.size)}
    if args.mu_2 is not None:
        summary.update(mu_2=args.mu_2, i0=args.i0, solid_fraction=args.solid_fraction)
    if args.out:
        d = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(d):
            raise InputError("--out", args.out, "directory does not exist")
        _write_csv(args.out, cols)
        summary["out"] = args.out
    if args.json:
        if not args.out:
            summary["profile"] = {k: [None if not math.isfinite(v) else float(v) for v in c]
                                  for k, c in cols.items()}
        print(json.dumps(summary))
        return 0
    lines = [f"inertial model: μ_i = {mu_i:g}, μ_w = {mu_w:g}, Λ = {lam:g}, J = {inertia:.6g}, "
             f"a = {args.a:g}, ω_bed/Ω = {args.omega_ratio:g}, β = μ_w Λ √(ω̂/a) = {model.beta:.6g}"
             + (f", μ(I): μ_2 = {args.mu_2:g}, I_0 = {args.i0:g}" if args.mu_2 is not None else ""),
             f"drum: {source}"]
    if groups is not None:
        lines.append(f"groups: Fr = {groups.froude:.6g}, d/R = {groups.d_over_R:.6g}, "
                     f"h_0 = {groups.h0_over_R:.4g} R = {groups.h0_over_d:.4g} d"
                     + (f", γ̇ = {groups.shear_rate:.4g} 1/s, ū_0 = {groups.u0:.4g} m/s"
                        if groups.u0 is not None else ""))
    lines += [f"start: (0, {y0:.12g})", f"filling fraction: {accurate.filling_fraction:.12f}",
              f"wall crossings: ({accurate.left[0]:.9f}, {accurate.left[1]:.9f}) "
              f"({accurate.right[0]:.9f}, {accurate.right[1]:.9f})",
              f"S index (model): {s_model:.6g}; slopes: mean {shape['mean_slope']:.4g}, "
              f"foot (x̃ −0.8…−0.5) {shape['slope_foot']:.4g}, top (0.5…0.8) {shape['slope_top']:.4g}"]
    if args.out:
        print("\n".join(lines))
        print(f"profile written to {args.out}")
    else:
        print("\n".join("# " + s for s in lines))
        _write_csv(sys.stdout, cols)
    return 0


def _write_csv(path_or_file, cols):
    close = False
    f = path_or_file
    if not hasattr(f, "write"):
        f, close = open(path_or_file, "w", encoding="utf-8"), True
    try:
        f.write(",".join(cols) + "\n")
        for row in zip(*cols.values()):
            f.write(",".join(f"{v:.15g}" for v in row) + "\n")
    finally:
        if close:
            f.close()


def run_fit(args):
    """``drumdem fit PROFILE --inertial``: μ_i and μ_w (a fixed) with uncertainties."""
    from ..fit import read_profile_csv
    from ..inertial import fit_inertial_profile

    if args.fit_a:
        raise InputError("--fit-a", True, "a is held fixed by the inertial fit: it enters both "
                                          "β and J (see the degeneracies it prints)")
    if not (math.isfinite(args.x_max) and 0 < args.x_max <= 1):
        raise InputError("--x-max", args.x_max, "must lie in (0, 1]")
    if args.fill is not None and not (0 < args.fill < 1):
        raise InputError("--fill", args.fill, "must lie strictly between 0 and 1")
    lam, inertia, groups, source = resolve(args)
    kw = _mu_of_i(args, groups)
    data = read_profile_csv(args.profile)
    sigma = {"std": data.sigma, "sem": data.sem(), "none": None}[args.sigma]
    try:
        r = fit_inertial_profile(data.x, data.y, sigma, lam=lam, inertia=inertia, a=args.a,
                                 omega_ratio=args.omega_ratio, mu_w=args.mu_w, mu_i=args.mu_i,
                                 fill=0.5 if args.fill is None else args.fill,
                                 offset=args.offset, x_max=args.x_max, **kw)
    except ValueError as err:
        raise InputError("--inertial", source, str(err)) from None
    if args.json:
        d = r.as_dict()
        d.update({"profile": args.profile, "sigma": args.sigma, "drum": source,
                  "groups": None if groups is None else groups.as_dict()})
        print(json.dumps(d))
        return 0 if r.success else 1
    print(f"fit of the inertial model to {args.profile}: {r.n_points} bins with |x/R| <= "
          f"{r.x_max:g}, Λ = {lam:g}, J = {inertia:.4g} ({source}), σ = {args.sigma}")
    for n in r.names:
        print(f"  {n:5s} = {r.values[n]:.6g} ± {r.errors[n]:.2g}")
    for n, v in r.fixed.items():
        if n not in ("lambda", "inertia"):
            print(f"  {n:5s} = {v:g} (fixed)")
    if len(r.names) > 1:
        pairs = [f"{r.names[i]}–{r.names[j]} {r.correlation[i, j]:+.3f}"
                 for i in range(len(r.names)) for j in range(i + 1, len(r.names))]
        print(f"  correlation: {', '.join(pairs)}")
    print(f"  β = μ_w Λ √(ω̂/a) = {r.beta:.6g}, start ỹ0 = {r.y0:.6g}")
    bad = [f"{k} = {v:.3g}" for k, v in r.values.items() if k in ("mu_i", "mu_w") and v < 0]
    if bad:
        print(f"  warning: unphysical ({', '.join(bad)} < 0): the model with positive "
              "frictions does not fit this profile")
    print(f"  residual RMS = {r.residual_rms:.3e} R, χ²/dof = {r.chi2:.4g}/{r.dof} = "
          f"{r.reduced_chi2:.4g}" + (" (errors scaled by χ²/dof)" if r.errors_scaled else ""))
    s = r.s_index_data
    s_txt = "n/a" if s is None else (f"{s.value:.4g}" + (f" ± {s.error:.2g}"
                                                         if math.isfinite(s.error) else ""))
    m_txt = "n/a" if r.s_index_model is None else f"{r.s_index_model:.4g}"
    print(f"  S index: measured {s_txt}, model {m_txt}")
    for note in r.degeneracies:
        print(f"  degeneracy: {note}")
    if not r.success:
        print(f"  warning: least squares did not converge: {r.message}")
        return 1
    return 0
