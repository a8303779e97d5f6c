"""The inertial model of the free surface: Eq. 7 plus the inertia of the flowing layer.

The paper's last paragraph (Taberlet, Richard & Hinch 2006) promises "a model similar to that
of Khakhar et al. ... adding a friction term accounting for the effect of the end plates".
This is that model, kept as close to the paper's Eqs. 2–7 as possible (derivation, boundary
conditions and what it predicts: ``docs/inertial_model.md``):

- mass (Eqs. 2–3): the bed turns rigidly at ω_b = ω̂ Ω and feeds the layer; the volume flux
  per unit width at the surface point (x, y) is q = ω_b (R² − x² − y²)/2 (Khakhar, McCarthy,
  Shinbrot & Ottino 1997 use the same rigid-rotation feed);
- the paper's linear velocity profile with a constant shear rate γ̇ = a sqrt(g/d) (Eq. 4,
  GDR MiDi 2004): q = γ̇ h²/2, depth-averaged speed ū = γ̇ h/2, momentum flux
  ∫u² dη = γ̇² h³/3 = (4/3) ū² h (shape factor 4/3 of the linear profile);
- a depth-averaged momentum balance along the surface (Savage–Hutter / Khakhar-type), with
  Eq. 1 as the friction (basal μ_i plus the end plates μ_w h/L, Taberlet et al. 2003; Jop,
  Forterre & Pouliquen 2005 write the same side-wall term):

      d/ds(γ̇² h³/3) = g h sin φ − g h cos φ (μ_i + μ_w h/L),    s downslope (towards −x).

  The exchange with the bed carries no along-slope momentum (u = 0 at the base of the linear
  profile; the bed velocity Ω × r is normal to a surface through the centre).

With h² = (ω_b/γ̇) R² (1 − r̃²) the inertial term is J (x̃ + ỹ tan φ), and

    dỹ/dx̃ = (μ_i + β sqrt(1 − x̃² − ỹ²) + J x̃) / (1 − J ỹ),
    β = μ_w Λ sqrt(ω̂/a),   J = γ̇ ω_b R/g = a ω̂ sqrt(Fr R/d) = 4 ū_0²/(g R).

J = 0 is Eq. 7. μ_w = 0 integrates to a circle, (x̃ + μ_i/J)² + (ỹ − 1/J)² = const: inertia
alone bends the plane concave up (steeper top, flatter foot) and gives no S. The half-filled
drum no longer starts at the origin: the start height ỹ0 at x̃ = 0 is solved for the fill.

Optional basal μ(I) (GDR MiDi 2004; Jop et al. 2005): μ = μ_i + (μ_2 − μ_i)/(1 + I_0/I) with
I = a / sqrt(φ_s (h/d) cos φ) at the base of the layer.

The integration is in C++ (``yade-ext/src/InertialModel.cpp``, Boost.Odeint dopri5 with dense
output, as the Λ model); this module is the numpy front, the groups of a RunConfig and the fit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import _drumdem, physics
from .errors import InputError
from .fileio import finite_or_none
from .fit import (FitResult, check_free, data_and_model_s_index, initial_guess,
                  least_squares_fit, profile_arrays)
from .metrics import model_s_index, shape_metrics
from .model import SurfaceProfile

__all__ = ["InertialModel", "InertialGroups", "inertial_groups", "groups_for_config",
           "InertialFitResult", "fit_inertial_profile", "HALF", "BIN_CENTRES"]

G = physics.G
HALF = 0.5
# The DEM's surface bins (docs/physics.md, measurements: Δx = d at R = 20 d): where a model profile is sampled to
# be compared with a measured one bin for bin (metrics.shape_metrics).
BIN_CENTRES = np.arange(-0.975, 1.0, 0.05)
MU_I_I0 = 0.279  # I_0 of Jop, Forterre & Pouliquen (2005), glass beads


@dataclass(frozen=True)
class InertialGroups:
    """The dimensionless groups of a drum for the inertial model (docs/inertial_model.md).

    Independent: ``lam`` Λ = (dΩ²/g)^(1/4) R/L, ``froude`` Fr = RΩ²/g, ``d_over_R``, ``a``
    (γ̇ = a sqrt(g/d)), ``omega_ratio`` ω̂ = ω_b/Ω (Λ⁴ = Fr (d/R) (R/L)⁴ fixes R/L).
    Derived: ``beta_over_mu_w`` = Λ sqrt(ω̂/a) (β = μ_w × this, Eq. 7); ``inertia``
    J = γ̇ ω_b R/g = a ω̂ sqrt(Fr R/d); ``h0_over_R``, ``h0_over_d``, ``h0_over_L`` the layer
    thickness at the centre (r = 0, Eqs. 3–4: h_0² = ω_b R²/γ̇); ``u0_over_sqrt_gR`` the
    depth-averaged speed there, ū_0 = γ̇ h_0/2 = sqrt(J gR)/2. With SI inputs also
    ``shear_rate`` γ̇ [1/s], ``h0`` [m], ``u0`` [m/s] (None otherwise).
    """

    lam: float
    froude: float
    d_over_R: float
    a: float
    omega_ratio: float
    beta_over_mu_w: float
    inertia: float
    h0_over_R: float
    h0_over_d: float
    h0_over_L: float
    u0_over_sqrt_gR: float
    shear_rate: float | None = None
    h0: float | None = None
    u0: float | None = None

    def as_dict(self):
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def inertial_groups(*, lam, froude, d_over_R, a=1.0, omega_ratio=1.0, R=None, g=G):
    """The groups from Λ, Fr, d/R (and a, ω̂); ``R`` [m] adds the SI numbers. Raises
    InputError on a bad value. Fr = 0 is the Eq. 7 limit (J = 0, a vanishing layer)."""
    def num(key, v, positive):
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = math.nan
        if not (math.isfinite(f) and (f > 0 if positive else f >= 0)):
            raise InputError(key, v, f"must be a finite number {'> 0' if positive else '>= 0'}")
        return f
    lam, froude = num("lambda", lam, False), num("froude", froude, False)
    d_over_R, a = num("d_over_R", d_over_R, True), num("a", a, True)
    omega_ratio = num("omega_ratio", omega_ratio, True)
    R_over_d = 1.0 / d_over_R
    J = a * omega_ratio * math.sqrt(froude * R_over_d)
    # h_0² = ω_b R²/γ̇ = ω̂ R² sqrt(Fr d/R)/a, so h_0/R = (ω̂/a)^(1/2) (Fr d/R)^(1/4).
    h0_R = math.sqrt(omega_ratio / a) * (froude * d_over_R) ** 0.25
    beta_w = lam * math.sqrt(omega_ratio / a)
    # μ_w h/L = β sqrt(1 − r̃²): at the centre h_0/L = Λ sqrt(ω̂/a) (0 for a periodic drum).
    g_kw = {}
    if R is not None:
        d = R * d_over_R
        gd = a * math.sqrt(g / d)
        g_kw = {"shear_rate": gd, "h0": h0_R * R, "u0": 0.5 * gd * h0_R * R}
    return InertialGroups(lam=float(lam), froude=float(froude), d_over_R=float(d_over_R),
                          a=float(a), omega_ratio=float(omega_ratio), beta_over_mu_w=beta_w,
                          inertia=J, h0_over_R=h0_R, h0_over_d=h0_R * R_over_d,
                          h0_over_L=beta_w, u0_over_sqrt_gR=0.5 * math.sqrt(J), **g_kw)


def groups_for_config(cfg, a=1.0, omega_ratio=1.0):
    """:class:`InertialGroups` of a :class:`drumdem.config.RunConfig` (its R, L, d, Ω, g = physics.G;
    Λ = cfg.lam(), 0 for the periodic drum). a: shear-rate constant (the paper's 1, or the
    measured surface shear rate over sqrt(g/d)); omega_ratio: measured bed rotation / Ω."""
    return inertial_groups(lam=cfg.lam(), froude=cfg.froude(), d_over_R=cfg.d / cfg.R, a=a,
                           omega_ratio=omega_ratio, R=cfg.R, g=G)


class InertialModel:
    """The inertial surface model for μ_i, μ_w and the groups Λ, J, a, ω̂ (see module doc).

    mu_i, mu_w: frictions of Eq. 1 [-]; lam: Λ ≥ 0; inertia: J ≥ 0 (J = 0: Eq. 7);
    a > 0; omega_ratio: ω̂ = ω_b/Ω > 0. mu_2 (None: constant μ_i), i0, solid_fraction,
    h0_over_d: the optional μ(I) law (h0_over_d from :class:`InertialGroups`).
    Build one from a drum with :meth:`from_groups` / :meth:`from_config`.
    Raises ValueError on a bad value.
    """

    def __init__(self, mu_i, mu_w, lam, inertia, a=1.0, omega_ratio=1.0, *, mu_2=None,
                 i0=MU_I_I0, solid_fraction=0.6, h0_over_d=0.0, abs_tol=1e-13, rel_tol=1e-13):
        self._native = _drumdem.InertialModel(
            float(mu_i), float(mu_w), float(lam), float(inertia), float(a), float(omega_ratio),
            math.nan if mu_2 is None else float(mu_2), float(i0), float(solid_fraction),
            float(h0_over_d), abs_tol=float(abs_tol), rel_tol=float(rel_tol))
        self._half = None

    @classmethod
    def from_groups(cls, mu_i, mu_w, groups: InertialGroups, **kw):
        """The model of a drum with these :class:`InertialGroups` (μ(I) options in kw)."""
        kw.setdefault("h0_over_d", groups.h0_over_d)
        return cls(mu_i, mu_w, groups.lam, groups.inertia, groups.a, groups.omega_ratio, **kw)

    @classmethod
    def from_config(cls, cfg, mu_i, mu_w, a=1.0, omega_ratio=1.0, **kw):
        """The model of a :class:`drumdem.config.RunConfig`."""
        return cls.from_groups(mu_i, mu_w, groups_for_config(cfg, a, omega_ratio), **kw)

    mu_i = property(lambda self: self._native.mu_i, doc="μ_i [-]")
    mu_w = property(lambda self: self._native.mu_w, doc="μ_w [-]")
    lam = property(lambda self: self._native.lam, doc="Λ [-]")
    inertia = property(lambda self: self._native.inertia, doc="J = γ̇ ω_b R/g [-]")
    a = property(lambda self: self._native.a, doc="shear-rate constant a [-]")
    omega_ratio = property(lambda self: self._native.omega_ratio, doc="ω̂ = ω_b/Ω [-]")
    beta = property(lambda self: self._native.beta, doc="β = μ_w Λ sqrt(ω̂/a) [-]")
    mu_of_i = property(lambda self: self._native.mu_of_i, doc="whether μ(I) is on")

    def __repr__(self):
        return (f"InertialModel(mu_i={self.mu_i!r}, mu_w={self.mu_w!r}, lam={self.lam!r}, "
                f"inertia={self.inertia!r}, a={self.a!r}, omega_ratio={self.omega_ratio!r})")

    def half_fill_start(self):
        """ỹ0 at x̃ = 0 of the half-filled drum [R] (0 when J = 0 by odd symmetry)."""
        if self._half is None:
            self._half = self._native.start_for_filling(HALF, 0.0)
        return self._half

    def _y0(self, y0):
        return self.half_fill_start() if y0 is None else float(y0)

    def slope(self, x, y):
        """dỹ/dx̃ at (x̃, ỹ); broadcasts."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return np.vectorize(self._native.slope, otypes=[float])(x, y)

    def profile(self, x=None, x0=0.0, y0=None, *, follow_wall=False):
        """Accurate surface through (x0, y0) [R]; y0 None: the half-filled drum's start.

        x None: the integrator's own points; x an array: the surface there (dense output),
        beyond a wall crossing NaN or, with ``follow_wall``, the wall itself."""
        y0 = self._y0(y0)
        if x is None:
            return SurfaceProfile._from_native(self._native.solve(float(x0), y0))
        xs = np.asarray(x, dtype=float)
        p = self._native.sample(xs.ravel().tolist(), float(x0), y0, bool(follow_wall))
        sp = SurfaceProfile._from_native(p)
        return SurfaceProfile(xs.copy(), sp.y.reshape(xs.shape), sp.left, sp.right,
                              sp.filling_fraction)

    def __call__(self, x, x0=0.0, y0=None, *, follow_wall=False):
        return self.profile(x, x0, y0, follow_wall=follow_wall).y

    def filling_fraction(self, x0=0.0, y0=None):
        return self._native.filling_fraction(float(x0), self._y0(y0))

    def start_for_filling(self, f, x0=0.0):
        """ỹ0 [R] such that the surface through (x0, ỹ0) has filling fraction f ∈ (0, 1)."""
        return self._native.start_for_filling(float(f), float(x0))

    def wall_crossings(self, x0=0.0, y0=None):
        p = self._native.solve(float(x0), self._y0(y0))
        return tuple(p.left), tuple(p.right)

    def layer(self, x, y):
        """The flowing layer at surface points (x̃, ỹ): dict of arrays ``h_over_L`` (Eqs. 3–4),
        ``u_mean_over_sqrt_gR`` (ū = γ̇ h/2; the surface speed is 2ū), ``tan_phi``, ``mu``
        (basal friction), ``inertial_term`` J (x̃ + ỹ tan φ), ``plate_term`` μ_w h/L."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        d = self._native.layer(x.ravel().tolist(), y.ravel().tolist())
        out = {k: np.asarray(v).reshape(x.shape) for k, v in d.items()}
        out["plate_term"] = self.mu_w * out["h_over_L"]
        return out

    def s_index(self, x0=0.0, y0=None, **windows):
        """The model's S index (docs/physics.md, shape metrics) on the dense output, as :func:`metrics.model_s_index`."""
        return model_s_index(self, x0=x0, y0=self._y0(y0), **windows)

    def shape(self, x=BIN_CENTRES, x0=0.0, y0=None):
        """:func:`metrics.shape_metrics` of the surface sampled on the bins ``x`` (the DEM's by
        default, the wall followed beyond the crossings as a measured profile does)."""
        xs = np.asarray(x, float)
        return shape_metrics(xs, self(xs, x0, y0, follow_wall=True))


# ---------------------------------------------------------------------------------------
# Fit


@dataclass
class InertialFitResult(FitResult):
    """Outcome of :func:`fit_inertial_profile`: a :class:`drumdem.fit.FitResult` (values and
    errors of "mu_i", "mu_w", "y0"; fixed: Λ, J, a, ω̂, the fill or ỹ0) whose model is the
    fitted :class:`InertialModel`, plus correlation (the parameters' correlation matrix, order
    of ``names``) and degeneracies (sentences naming what one profile cannot separate)."""

    correlation: np.ndarray = None
    degeneracies: list = field(default_factory=list)

    def as_dict(self):
        num = finite_or_none
        d = {"model": "inertial", **super().as_dict()}
        d.update(correlation=[[num(c) for c in row] for row in self.correlation],
                 names=list(self.names), inertia=num(self.model.inertia), y0=num(self.y0),
                 degeneracies=list(self.degeneracies))
        return d


def _degeneracies(lam, inertia, a, omega_ratio, fit_mu_w, offset):
    out = [f"only β = μ_w Λ sqrt(ω̂/a) = {lam * math.sqrt(omega_ratio / a):.4g} μ_w enters the "
           "end-plate term: μ_w is reported at the fixed a and ω̂ (as Eq. 7's fit)",
           "a enters both β (∝ a^(-1/2)) and J (∝ a); a is held fixed: with μ_w also free only "
           "the fore–aft asymmetry (J) would separate them, and that is what the constant-γ̇ "
           "layer describes worst (docs/inertial_model.md)"]
    if inertia == 0:
        out.append("J = 0: the model is Eq. 7 (odd symmetric)")
    if offset:
        out.append("ỹ0 free: the fill is not imposed; ỹ0 correlates with μ_i through the "
                   "asymmetric start (see the correlation matrix)")
    if not fit_mu_w:
        out.append("μ_w held fixed")
    return out


def fit_inertial_profile(x, y, sigma=None, *, lam, inertia, a=1.0, omega_ratio=1.0,
                         mu_w=None, mu_i=None, fill=HALF, offset=False, x_max=0.9,
                         scale_errors="auto", guess=None, mu_2=None, i0=MU_I_I0,
                         solid_fraction=0.6, h0_over_d=0.0):
    """Fit μ_i and μ_w of the inertial model to a measured surface (a, ω̂, J, Λ fixed).

    x, y: x/R, y/R of the bins; sigma: σ of y/R per bin (None: unit weights; bins with σ ≤ 0
    or NaN get the median of the positive σ). lam: Λ ≥ 0; inertia: J ≥ 0 of the run (from
    :func:`groups_for_config` or :func:`inertial_groups`). mu_w / mu_i: None → fitted, a
    number → held. fill: the filling fraction the start height is solved for (default ½;
    the run's measured fill is better); offset: fit ỹ0 at x̃ = 0 instead (fill free).
    x_max: use |x̃| ≤ x_max. scale_errors: "auto" (scale the covariance by χ²/dof when sigma
    is None or χ²/dof > 1), True, False. The μ(I) options are passed to the model.
    Returns :class:`InertialFitResult`; raises InputError on a non-identifiable request.
    """
    lam, inertia = float(lam), float(inertia)
    if not math.isfinite(lam) or lam < 0:
        raise InputError("lambda", lam, "must be a finite number >= 0 (Λ = (dΩ²/g)^(1/4) R/L)")
    if not math.isfinite(inertia) or inertia < 0:
        raise InputError("inertia", inertia, "must be a finite number >= 0 (J = γ̇ ω_b R/g)")
    if not (math.isfinite(a) and a > 0):
        raise InputError("a", a, "must be > 0 (shear rate a sqrt(g/d))")
    if not (math.isfinite(omega_ratio) and omega_ratio > 0):
        raise InputError("omega_ratio", omega_ratio, "must be > 0 (ω_b/Ω)")
    if not (x_max > 0):
        raise InputError("x_max", x_max, "must be > 0")
    if not offset and not (0 < fill < 1):
        raise InputError("fill", fill, "must lie strictly between 0 and 1")
    fit_mu_w = mu_w is None
    if fit_mu_w and lam == 0:
        raise InputError("lambda", lam, "μ_w is not identifiable at Λ = 0 (no end plates: "
                                        "β = μ_w Λ sqrt(ω̂/a) = 0); fix μ_w")

    x, y, sig = profile_arrays(x, y, sigma, x_max)

    names = (["mu_i"] if mu_i is None else []) + (["mu_w"] if fit_mu_w else []) + \
        (["y0"] if offset else [])
    check_free(names, x, x_max)
    mu_i0, beta0 = initial_guess(x, y, inertia)
    start = {"mu_i": mu_i0, "y0": 0.0}
    if fit_mu_w:
        start["mu_w"] = beta0 / (lam * math.sqrt(omega_ratio / a))
    if guess:
        start.update({k: float(v) for k, v in guess.items() if k in names})
    p0 = np.array([start[n] for n in names])
    lower = np.array([-0.95 if n == "y0" else -np.inf for n in names])
    upper = np.array([0.95 if n == "y0" else np.inf for n in names])
    p0 = np.clip(p0, lower + 1e-12, upper - 1e-12)
    mu_kw = dict(mu_2=mu_2, i0=i0, solid_fraction=solid_fraction, h0_over_d=h0_over_d)

    def build(p):
        v = dict(zip(names, p))
        m = InertialModel(v.get("mu_i", mu_i), v.get("mu_w", mu_w), lam, inertia, a,
                          omega_ratio, **mu_kw)
        return m, (v["y0"] if offset else m.start_for_filling(fill))

    penalty = 1e3 * math.sqrt(x.size)

    def residuals(p):
        try:
            m, y0 = build(p)
            return (m(x, 0.0, y0, follow_wall=True) - y) / sig
        except ValueError:
            # A trial outside the model's domain (a vertical surface, an unreachable fill):
            # a large, flat residual steers the least squares back.
            return np.full(x.size, penalty)

    res, chi2, dof, red, cov, scaled = least_squares_fit(
        residuals, p0, lower, upper, x.size, len(names), unit_weights=sigma is None,
        scale_errors=scale_errors)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    values = dict(zip(names, map(float, res.x)))
    errors = {n: float(sd[i]) for i, n in enumerate(names)}
    notes = _degeneracies(lam, inertia, a, omega_ratio, fit_mu_w, offset)
    if "mu_i" in names and "mu_w" in names:
        rho = float(corr[names.index("mu_i"), names.index("mu_w")])
        if abs(rho) > 0.9:
            # As for Eq. 7: the mean slope fixes μ_i + β⟨sqrt(1 − r̃²)⟩; only the curvature of
            # the profile separates the two, so their errors are large and anti-correlated.
            notes.append(f"μ_i and μ_w are nearly degenerate (correlation {rho:+.3f}): the mean "
                         "slope fixes μ_i + β⟨sqrt(1 − r̃²)⟩, only the curvature separates them; "
                         "fix μ_i from a frictionless or periodic drum (--mu-i) to pin μ_w")
    model, y0 = build(res.x)
    resid = model(x, 0.0, y0, follow_wall=True) - y
    fixed = {"lambda": lam, "inertia": inertia, "a": float(a), "omega_ratio": float(omega_ratio)}
    if not fit_mu_w:
        fixed["mu_w"] = float(mu_w)
    if mu_i is not None:
        fixed["mu_i"] = float(mu_i)
    if not offset:
        fixed["fill"] = float(fill)
    s_data, s_model = data_and_model_s_index(x, y, None if sigma is None else sig, model, y0)
    return InertialFitResult(
        names=names, values=values, errors=errors, fixed=fixed, covariance=cov,
        correlation=corr, chi2=chi2, dof=dof, reduced_chi2=red,
        residual_rms=float(np.sqrt(np.mean(resid**2))), n_points=int(x.size),
        x_max=float(x_max), errors_scaled=scaled, success=bool(res.success),
        message=str(res.message),
        degeneracies=notes,
        model=model, y0=float(y0), s_index_data=s_data, s_index_model=s_model)
