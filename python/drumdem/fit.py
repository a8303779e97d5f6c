"""Least-squares fit of a measured free surface to the Λ model (docs/physics.md, the Lambda model).

The model is Eq. 7, ``dỹ/dx̃ = μ_i + β sqrt(1 − x̃² − ỹ²)`` with ``β = μ_w Λ/sqrt(a)``,
started at ``(0, ỹ0)`` (ỹ0 = 0 unless the offset is fitted: a measured bed is never filled
exactly to 1/2). Beyond a wall crossing the model surface is the wall itself.

Identifiability: one profile fixes μ_i and β only. At a given Λ, μ_w and a enter through
μ_w/sqrt(a) alone, so they cannot both be fitted: fit μ_w at fixed a (default a = 1, the
paper's), or fit a with μ_w fixed from elsewhere (e.g. from the Eq. 1 fit
tan φ = μ_i + μ_w h/L of the measured flow). At Λ = 0 neither can be fitted.

Residuals are ``(ỹ_model − ỹ)/σ``; the parameter covariance is ``(JᵀJ)⁻¹`` of those weighted
residuals, multiplied by χ²/dof when σ is not given (unit weights) or when χ²/dof > 1 (σ
too small for the scatter, or a model that does not fit): errors are never shrunk below the
Jacobian's. The fit uses |x̃| ≤ x_max (default 0.9): the model has no inertia and misses the
upward tail at the foot of the flow, near the wall.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .errors import InputError
from .fileio import finite_or_none
from .metrics import model_s_index, s_index
from .model import LambdaModel
from .profile_csv import PROFILE_COLUMNS, ProfileData, read_profile_csv  # noqa: F401 (re-exported)

__all__ = ["ProfileData", "FitResult", "read_profile_csv", "fit_profile", "least_squares_fit", "JointFit",
           "headline_s_index", "headline_fit",
           "joint_fit", "PROFILE_COLUMNS"]

def unphysical(values) -> str | None:
    """None when every friction coefficient (and a) is >= 0, else the sentence to print
    beside the numbers: Eq. 7 with positive frictions cannot produce that profile (a single
    profile ties μ_i, μ_w and the start height together, and inertia, which Eq. 7 leaves
    out, steepens the top of a fast drum)."""
    bad = [f"{k} = {v:.3g}" for k, v in values.items() if k in ("mu_i", "mu_w", "a") and v is not None
           and math.isfinite(v) and v < 0]
    if not bad:
        return None
    return (f"unphysical ({', '.join(bad)} < 0): Eq. 7 with positive frictions does not fit this "
            "profile; fix μ_i from a frictionless or periodic drum of the series and report β")


def beyond_plates(values, mu_plate, froude, error=None) -> str | None:
    """None unless the fitted μ_w exceeds the plates' own friction coefficient (by more than
    two standard errors when ``error`` is given), else the
    sentence to print beside it. Eq. 1's wall term is the plates' Coulomb friction spread over
    the layer, so μ_w > μ_plate means Eq. 7 ascribes to the plates a curvature they cannot
    make alone: inertia (which grows with Fr, results/s_map/) or a shear constant a ≠ 1
    (μ_w is reported at the fit's a; only β = μ_w Λ/sqrt(a) is fitted)."""
    mu_w = values.get("mu_w")
    if mu_w is None or not math.isfinite(mu_w) or mu_plate is None or mu_w <= mu_plate:
        return None
    if error is not None and math.isfinite(error) and mu_w - mu_plate <= 2.0 * error:
        return None  # consistent with the plates' μ within two standard errors
    return (f"μ_w = {mu_w:.3g} exceeds the plates' friction coefficient {mu_plate:g}: read it as "
            f"β = μ_w Λ/sqrt(a), not as a wall friction; at Fr = {froude:.2g} part of the curvature "
            "is inertia, which Eq. 7 leaves out")


@dataclass
class FitResult:
    """Outcome of :func:`fit_profile`.

    values / errors: fitted parameters and their 1σ uncertainties, keyed by name
    ("mu_i", "mu_w" or "a", "y0"); fixed: the parameters held fixed; covariance: in the
    order of ``names``; chi2, dof, reduced_chi2 = chi2/dof (with σ = 1 when none given);
    residual_rms: RMS of ỹ_model − ỹ [R]; errors_scaled: whether the covariance was scaled
    by reduced_chi2; s_index_data / s_index_model: S of the data and of the fitted model
    (docs/physics.md, shape metrics; None if the windows hold too few bins); model: the fitted LambdaModel.
    """

    names: list
    values: dict
    errors: dict
    fixed: dict
    covariance: np.ndarray
    chi2: float
    dof: int
    reduced_chi2: float
    residual_rms: float
    n_points: int
    x_max: float
    errors_scaled: bool
    success: bool
    message: str
    model: LambdaModel = field(repr=False)
    y0: float = 0.0
    s_index_data: object = None
    s_index_model: float = None

    @property
    def beta(self):
        """β = μ_w Λ/sqrt(a) of the fit [-]."""
        return self.model.beta

    def as_dict(self):
        """JSON-ready summary."""
        num = finite_or_none
        d = {
            "values": {k: num(v) for k, v in self.values.items()},
            "errors": {k: num(v) for k, v in self.errors.items()},
            "fixed": {k: num(v) for k, v in self.fixed.items()},
            "beta": num(self.beta),
            "chi2": num(self.chi2), "dof": self.dof, "reduced_chi2": num(self.reduced_chi2),
            "residual_rms": num(self.residual_rms), "n_points": self.n_points,
            "x_max": self.x_max, "errors_scaled": self.errors_scaled,
            "success": self.success, "message": self.message,
            "s_index_model": num(self.s_index_model),
            "unphysical": unphysical(self.values),
        }
        s = self.s_index_data
        d["s_index_data"] = None if s is None else {"value": num(s.value), "error": num(s.error)}
        return d


def initial_guess(x, y, inertia=0.0):
    """μ_i and β from Eq. 7 read backwards: regress the local slope s (a line fit over
    |Δx̃| ≤ 0.1 around each bin) on sqrt(1 − x̃² − ỹ²). With ``inertia`` J, the inertial
    model's (I-1) read the same way (drumdem.inertial): s (1 − J ỹ) − J x̃ = μ_i + β sqrt(1 − r̃²).
    β is kept ≥ 0.05 so that a fit starts off its boundary."""
    slopes = np.full_like(x, np.nan)
    for i, xi in enumerate(x):
        near = np.abs(x - xi) <= 0.1
        if near.sum() >= 3 and np.ptp(x[near]) > 0:
            slopes[i] = np.polyfit(x[near], y[near], 1)[0]
    lhs = slopes if inertia == 0 else slopes * (1.0 - inertia * y) - inertia * x
    root = np.sqrt(np.maximum(0.0, 1.0 - x**2 - y**2))
    ok = np.isfinite(lhs)
    if ok.sum() >= 2 and np.ptp(root[ok]) > 0:
        beta, mu_i = np.polyfit(root[ok], lhs[ok], 1)
    else:
        beta, mu_i = 0.0, float(np.polyfit(x, y, 1)[0])
    return float(mu_i), max(float(beta), 0.05)


def check_free(names, x, x_max):
    """Refuse a fit with nothing free or no more bins than free parameters (InputError)."""
    if not names:
        raise InputError("fit", "nothing free", "hold at most two of μ_i, μ_w and ỹ0 (offset)")
    if x.size <= len(names):
        raise InputError("profile", f"{x.size} bins", f"need more than {len(names)} bins "
                                                      f"with |x| <= {x_max}")


def profile_arrays(x, y, sigma, x_max):
    """The bins a profile fit uses: x/R, y/R and σ as flat float arrays of one length (σ = 1
    without one; bins with σ <= 0 or NaN get the median of the positive σ), keeping the bins
    with finite x, y and |x̃| <= x_max. Raises InputError on mismatched lengths or no usable σ."""
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.shape != y.shape:
        raise InputError("profile", f"{x.size} x, {y.size} y", "x and y differ in length")
    if sigma is None:
        sig = np.ones_like(x)
    else:
        sig = np.asarray(sigma, float).ravel().copy()
        if sig.shape != x.shape:
            raise InputError("sigma", f"{sig.size} values", f"need one per bin ({x.size})")
        good = np.isfinite(sig) & (sig > 0)
        if not good.any():
            raise InputError("sigma", "all <= 0", "no positive σ; fit without σ instead")
        sig[~good] = np.median(sig[good])
    keep = np.isfinite(x) & np.isfinite(y) & (np.abs(x) <= x_max)
    return x[keep], y[keep], sig[keep]


def data_and_model_s_index(x, y, sigma, model, y0):
    """(S index of the fitted profile, S index of the fitted model on its own grid), each None
    where it is undefined (too few points on a side, a centre or edge slope of zero)."""
    try:
        s_data = s_index(x, y, sigma)
    except ValueError:
        s_data = None
    try:
        s_model = model_s_index(model, 0.0, y0)
    except ValueError:
        s_model = None
    return s_data, s_model


def least_squares_fit(residuals, p0, lower, upper, n_points, n_params, *, unit_weights, scale_errors="auto"):
    """The least-squares core of every profile fit (:func:`fit_profile`, :func:`joint_fit`):
    trust-region reflective least squares of the weighted residuals within the bounds, χ², dof,
    χ²/dof and the parameter covariance ``(JᵀJ)⁻¹``, multiplied by χ²/dof when
    ``scale_errors`` is True, or "auto" and the weights are unit ones or χ²/dof > 1.
    Returns (scipy result, chi2, dof, reduced_chi2, covariance, scaled)."""
    res = least_squares(residuals, p0, jac="3-point", bounds=(lower, upper), method="trf",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    chi2 = float(np.sum(res.fun**2))
    dof = int(n_points - n_params)
    red = chi2 / dof
    J = res.jac
    cov = np.linalg.pinv(J.T @ J)
    if scale_errors == "auto":
        scaled = unit_weights or red > 1.0
    else:
        scaled = bool(scale_errors)
    if scaled:
        cov = cov * red
    return res, chi2, dof, red, cov, scaled


def fit_profile(x, y, sigma=None, *, lam, a=1.0, mu_w=None, fit_a=False, offset=False,
                x_max=0.9, scale_errors="auto", guess=None, mu_i=None):
    """Fit Eq. 7 to a measured surface by least squares (scipy.optimize.least_squares).

    x, y: x/R and y/R of the bins [-]; sigma: σ of y/R per bin [R] (None: unit weights;
    bins with σ ≤ 0 or NaN get the median of the positive σ).
    lam: Λ of the run [-], ≥ 0. a: shear-rate constant [-] (fixed unless fit_a).
    mu_w: None → μ_w is fitted (at fixed a); a number → μ_w is held at that value.
    mu_i: None → μ_i is fitted; a number → held (e.g. from the frictionless or periodic drum
    of the same series: one profile alone ties μ_i, μ_w and ỹ0 together).
    fit_a: fit a instead of μ_w; needs mu_w. Fitting both raises InputError, because only
    β = μ_w Λ/sqrt(a) is identifiable from a profile.
    offset: also fit ỹ0, the height of the start point at x̃ = 0 (the fill is then free).
    x_max: use |x̃| ≤ x_max only. scale_errors: "auto" (scale the covariance by χ²/dof when
    sigma is None or χ²/dof > 1), True (always), False (never).
    guess: optional dict of starting values by parameter name.
    Returns :class:`FitResult`.
    """
    lam = float(lam)
    if not math.isfinite(lam) or lam < 0:
        raise InputError("lambda", lam, "must be a finite number >= 0 (Λ = (dΩ²/g)^(1/4) R/L)")
    if not (math.isfinite(a) and a > 0):
        raise InputError("a", a, "must be > 0 (shear rate a sqrt(g/d))")
    if not (x_max > 0):
        raise InputError("x_max", x_max, "must be > 0")
    if fit_a and mu_w is None:
        raise InputError("fit_a", True, "only β = μ_w Λ/sqrt(a) enters Eq. 7, so μ_w and a "
                                        "cannot both be fitted; fix μ_w (e.g. from the Eq. 1 "
                                        "fit tan φ = μ_i + μ_w h/L) with --mu-w")
    if fit_a and mu_w == 0:
        raise InputError("mu_w", 0.0, "a is not identifiable when μ_w = 0 (β = 0 for any a)")
    fit_mu_w = mu_w is None
    if (fit_mu_w or fit_a) and lam == 0:
        raise InputError("lambda", lam, f"{'μ_w' if fit_mu_w else 'a'} is not identifiable at "
                                        "Λ = 0 (β = μ_w Λ/sqrt(a) = 0); fix μ_w")

    x, y, sig = profile_arrays(x, y, sigma, x_max)

    names = (["mu_i"] if mu_i is None else []) + (["a"] if fit_a else (["mu_w"] if fit_mu_w else [])) + \
        (["y0"] if offset else [])
    check_free(names, x, x_max)

    mu_i0, beta0 = initial_guess(x, y)
    start = {"mu_i": mu_i0, "y0": 0.0}
    if fit_mu_w:
        start["mu_w"] = beta0 * math.sqrt(a) / lam
    if fit_a:
        start["a"] = float(np.clip((mu_w * lam / beta0) ** 2, 1e-3, 1e3))
    if guess:
        start.update({k: float(v) for k, v in guess.items() if k in names})
    p0 = np.array([start[n] for n in names])
    lower = np.array([1e-8 if n == "a" else (-0.95 if n == "y0" else -np.inf) for n in names])
    upper = np.array([0.95 if n == "y0" else np.inf for n in names])
    p0 = np.clip(p0, lower + 1e-12, upper - 1e-12)

    def build(p):
        v = dict(zip(names, p))
        return (LambdaModel(v.get("mu_i", mu_i), v.get("mu_w", mu_w), lam, v.get("a", a)),
                v.get("y0", 0.0))

    def residuals(p):
        model, y0 = build(p)
        return (model(x, 0.0, y0, follow_wall=True) - y) / sig

    res, chi2, dof, red, cov, scaled = least_squares_fit(residuals, p0, lower, upper, x.size, len(names),
                                                         unit_weights=sigma is None,
                                                         scale_errors=scale_errors)
    values = dict(zip(names, map(float, res.x)))
    errors = {n: float(math.sqrt(max(cov[i, i], 0.0))) for i, n in enumerate(names)}
    model, y0 = build(res.x)
    resid = model(x, 0.0, y0, follow_wall=True) - y
    fixed = {"lambda": lam}
    if not fit_a:
        fixed["a"] = float(a)
    if not fit_mu_w:
        fixed["mu_w"] = float(mu_w)
    if not offset:
        fixed["y0"] = 0.0
    if mu_i is not None:
        fixed["mu_i"] = float(mu_i)

    s_data, s_model = data_and_model_s_index(x, y, None if sigma is None else sig, model, y0)
    return FitResult(names=names, values=values, errors=errors, fixed=fixed, covariance=cov,
                     chi2=chi2, dof=dof, reduced_chi2=red,
                     residual_rms=float(np.sqrt(np.mean(resid**2))), n_points=int(x.size),
                     x_max=float(x_max), errors_scaled=scaled, success=bool(res.success),
                     message=str(res.message), model=model, y0=float(y0),
                     s_index_data=s_data, s_index_model=s_model)


# the headline numbers of a run (run.json results.s_index, results.fit), one computation for
# ``./drumdem run`` and for ``./drumdem fit RUNFOLDER``

def headline_s_index(x, y, sd) -> dict:
    """The S index of a run's slice profile (docs/physics.md, shape metrics) over all its
    bins with a finite height, σ where it is finite: run.json ``results.s_index``."""
    x, y, sd = (np.asarray(v, float) for v in (x, y, sd))
    ok = np.isfinite(y)
    si = s_index(x[ok], y[ok], np.where(np.isfinite(sd[ok]), sd[ok], np.nan))
    return {"value": si.value, "error": si.error, "s_c": si.s_c, "s_e": si.s_e}


def headline_fit(x, y, sd, lam) -> FitResult:
    """The fit of a run's slice profile (run.json ``results.fit``): Eq. 7 with the start
    height ỹ0 free (a measured bed is never filled exactly to 1/2), σ the per-bin standard
    deviation, μ_i and μ_w fitted — μ_w held at 0 when Λ = 0 (the periodic drum)."""
    x, y, sd = (np.asarray(v, float) for v in (x, y, sd))
    ok = np.isfinite(y)
    if lam > 0:
        return fit_profile(x[ok], y[ok], sd[ok], lam=lam, offset=True)
    return fit_profile(x[ok], y[ok], sd[ok], lam=lam, mu_w=0.0, offset=True)


# the joint fit of μ_i, μ_w over runs at their own Λ (a study)

@dataclass
class JointFit:
    """Eq. 7 fitted to several profiles at once: one μ_i for all, one μ_w per group of runs
    (by default all runs share it; runs of group None have μ_w = 0, e.g. frictionless end
    plates), one start height ỹ0 per run (each bed has its own fill). Errors 1σ from the
    weighted Jacobian, scaled by χ²/dof as in :func:`drumdem.fit.fit_profile`."""

    mu_i: float
    mu_i_error: float
    mu_w: dict
    mu_w_error: dict
    y0: list
    y0_error: list
    lams: list
    groups: list
    a: float
    chi2: float
    dof: int
    reduced_chi2: float
    errors_scaled: bool
    n_points: int
    x_max: float
    success: bool
    message: str
    covariance: np.ndarray = field(repr=False)
    names: list = field(default_factory=list)

    def mu_w_of(self, k) -> float:
        return self.mu_w.get(self.groups[k], 0.0) if self.groups[k] is not None else 0.0

    def model(self, k):
        """The fitted LambdaModel of run k (its own Λ); start point (0, y0[k])."""
        return LambdaModel(self.mu_i, self.mu_w_of(k), self.lams[k], self.a)

    @property
    def single_mu_w(self):
        """μ_w (and its error) when exactly one group has a fitted μ_w, else (None, None)."""
        if len(self.mu_w) == 1:
            (g, v), = self.mu_w.items()
            return v, self.mu_w_error[g]
        return None, None

    def as_dict(self):
        num = finite_or_none
        return {"mu_i": num(self.mu_i), "mu_i_error": num(self.mu_i_error),
                "mu_w": {str(g): num(v) for g, v in self.mu_w.items()},
                "mu_w_error": {str(g): num(v) for g, v in self.mu_w_error.items()},
                "y0": [num(v) for v in self.y0], "y0_error": [num(v) for v in self.y0_error],
                "lambda": [num(v) for v in self.lams], "groups": [None if g is None else str(g) for g in self.groups],
                "a": self.a, "chi2": num(self.chi2), "dof": self.dof, "reduced_chi2": num(self.reduced_chi2),
                "errors_scaled": self.errors_scaled, "n_points": self.n_points, "x_max": self.x_max,
                "success": self.success, "message": self.message}


def joint_fit_identified(lams, groups=None) -> str | None:
    """None when runs at these Λ (and μ_w groups: None for a run without a wall term) identify
    μ_i and every fitted μ_w of Eq. 7 apart; else why not. Each run's mean slope is
    μ_i + μ_w[g] Λ × (a shape factor), so the runs must give as many independent (group, Λ)
    conditions as there are slope constants: one profile, or several at one Λ of one group,
    lets μ_i and μ_w trade along a nearly straight surface (the single-profile degeneracy)."""
    groups = [0] * len(lams) if groups is None else list(groups)
    fitted = sorted({g for g, lam in zip(groups, lams) if g is not None and lam > 0}, key=str)
    rows = {tuple([1.0] + [float(lam) if (g == h and lam > 0) else 0.0 for h in fitted])
            for g, lam in zip(groups, lams)}
    rank = int(np.linalg.matrix_rank(np.array(sorted(rows)))) if rows else 0
    unknowns = 1 + len(fitted)
    if rank >= unknowns:
        return None
    names = ", ".join(["μ_i"] + [f"μ_w[{g}]" for g in fitted])
    return (f"{rank} independent condition(s) (Λ per μ_w group, or a drum without a wall term) for "
            f"{unknowns} constants ({names}): the runs leave μ_i and μ_w degenerate; a drum of "
            "another Λ or without plates in the same series identifies them")


def joint_fit(profiles, lams, sigmas=None, *, groups=None, a=1.0, x_max=0.9, offset=True,
              scale_errors="auto") -> JointFit:
    """Fit Eq. 7 to several measured profiles, each at its own Λ, sharing μ_i and μ_w.

    profiles: list of (x, y) pairs in reduced units or objects with .x, .y (and .sigma, used
    when ``sigmas`` is None); lams: Λ of each run (≥ 0); sigmas: per-profile σ of y/R arrays
    or None (unit weights); groups: per run, the label of its μ_w (None: μ_w = 0 for that
    run); default: one shared μ_w. A group is fitted only if one of its runs has Λ > 0.
    offset: fit each run's start height ỹ0 (else 0). x_max: use |x̃| ≤ x_max.
    """
    K = len(profiles)
    if K == 0:
        raise InputError("joint fit", 0, "needs at least one profile")
    lams = [float(v) for v in lams]
    if len(lams) != K:
        raise InputError("joint fit", f"{len(lams)} Λ values", f"need one per profile ({K})")
    if any(not math.isfinite(v) or v < 0 for v in lams):
        raise InputError("joint fit", lams, "Λ must be finite and >= 0")
    groups = [0] * K if groups is None else list(groups)
    if len(groups) != K:
        raise InputError("joint fit", f"{len(groups)} groups", f"need one per profile ({K})")
    data = []
    for k, prof in enumerate(profiles):
        if hasattr(prof, "x"):
            x, y = np.asarray(prof.x, float), np.asarray(prof.y, float)
            s = sigmas[k] if sigmas is not None else getattr(prof, "sigma", None)
        else:
            x, y = (np.asarray(v, float) for v in prof)
            s = sigmas[k] if sigmas is not None else None
        s = np.ones_like(x) if s is None else np.asarray(s, float).copy()
        if not (x.shape == y.shape == s.shape):
            raise InputError("joint fit", f"profile {k}", "x, y and σ differ in length")
        good = np.isfinite(s) & (s > 0)
        s[~good] = np.median(s[good]) if good.any() else 1.0
        keep = np.isfinite(x) & np.isfinite(y) & (np.abs(x) <= x_max)
        data.append((x[keep], y[keep], s[keep]))
    fitted_groups = list(dict.fromkeys(g for g, lam in zip(groups, lams) if g is not None and lam > 0))
    names = ["mu_i"] + [f"mu_w[{g}]" for g in fitted_groups] + ([f"y0[{k}]" for k in range(K)] if offset else [])
    n_points = sum(d[0].size for d in data)
    if n_points <= len(names):
        raise InputError("joint fit", f"{n_points} bins", f"need more than {len(names)} bins with |x| <= {x_max}")

    # start: per-run fits, median over runs
    mu_i0, mu_w0, y00 = [], {g: [] for g in fitted_groups}, []
    for k, (x, y, s) in enumerate(data):
        try:
            g = groups[k]
            if lams[k] > 0 and g is not None:
                fr = fit_profile(x, y, s, lam=lams[k], a=a, offset=offset, x_max=x_max)
                mu_w0[g].append(fr.values["mu_w"])
            else:
                fr = fit_profile(x, y, s, lam=lams[k], a=a, mu_w=0.0, offset=offset, x_max=x_max)
            mu_i0.append(fr.values["mu_i"])
            y00.append(fr.y0)
        except Exception:  # noqa: BLE001 - a start value only
            y00.append(0.0)
    p0 = [float(np.median(mu_i0)) if mu_i0 else 0.5]
    p0 += [float(np.median(mu_w0[g])) if mu_w0[g] else 1.0 for g in fitted_groups]
    if offset:
        p0 += [float(np.clip(v, -0.9, 0.9)) for v in y00]
    p0 = np.array(p0)
    lower = np.array([-np.inf] * (1 + len(fitted_groups)) + [-0.95] * (K if offset else 0))
    upper = np.array([np.inf] * (1 + len(fitted_groups)) + [0.95] * (K if offset else 0))
    gidx = {g: 1 + i for i, g in enumerate(fitted_groups)}

    def unpack(p):
        mu_i = p[0]
        y0 = p[1 + len(fitted_groups):] if offset else np.zeros(K)
        mws = [p[gidx[g]] if g in gidx else 0.0 for g in groups]
        return mu_i, mws, y0

    def residuals(p):
        mu_i, mws, y0 = unpack(p)
        out = []
        for k, (x, y, s) in enumerate(data):
            m = LambdaModel(mu_i, mws[k], lams[k], a)
            out.append((m(x, 0.0, y0[k], follow_wall=True) - y) / s)
        return np.concatenate(out)

    unit = sigmas is None and all(getattr(p, "sigma", None) is None for p in profiles)
    res, chi2, dof, red, cov, scaled = least_squares_fit(residuals, p0, lower, upper, n_points, len(names),
                                                         unit_weights=unit, scale_errors=scale_errors)
    err = np.sqrt(np.maximum(np.diag(cov), 0.0))
    mu_i, _, y0 = unpack(res.x)
    return JointFit(mu_i=float(mu_i), mu_i_error=float(err[0]),
                    mu_w={g: float(res.x[gidx[g]]) for g in fitted_groups},
                    mu_w_error={g: float(err[gidx[g]]) for g in fitted_groups},
                    y0=[float(v) for v in y0],
                    y0_error=[float(v) for v in err[1 + len(fitted_groups):]] if offset else [0.0] * K,
                    lams=lams, groups=groups, a=float(a), chi2=chi2, dof=dof, reduced_chi2=red,
                    errors_scaled=scaled, n_points=int(n_points), x_max=float(x_max),
                    success=bool(res.success), message=str(res.message), covariance=cov, names=names)
