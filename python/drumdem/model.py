"""The Λ model of the free surface (docs/physics.md, the Lambda model; Taberlet, Richard & Hinch 2006, Eqs. 6–7).

In reduced coordinates x̃ = x/R, ỹ = y/R the surface of a half-filled drum obeys (Eq. 7)

    dỹ/dx̃ = μ_i + μ_w Λ_a sqrt(1 − x̃² − ỹ²),   Λ = (d Ω²/g)^(1/4) R/L,   Λ_a = Λ/sqrt(a),

where ``a`` is the shear-rate constant of Eq. 4 (γ̇ = a sqrt(g/d); the paper takes a = 1).
Only ``β = μ_w Λ/sqrt(a)`` enters the shape. The integration (Dormand–Prince 5(4) with dense
output, wall crossing by bisection) and the paper's Euler scheme are in C++
(``yade-ext/src/LambdaModel.cpp``); this module is a thin, numpy-friendly front.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _drumdem
from .metrics import model_s_index
from .physics import froude, lambda_number  # noqa: F401 (Λ and Fr, re-exported)

__all__ = ["LambdaModel", "SurfaceProfile", "lambda_number", "froude", "flat_filling_fraction",
           "predicted_s_index"]


@dataclass(frozen=True)
class SurfaceProfile:
    """A model surface in reduced units.

    x, y: abscissae x/R and heights y/R [-] (numpy arrays); left, right: the points (x/R, y/R)
    where the surface meets the wall x̃² + ỹ² = 1; filling_fraction: area of the bed below
    the surface inside the unit disc divided by π [-].
    """

    x: np.ndarray
    y: np.ndarray
    left: tuple
    right: tuple
    filling_fraction: float

    @classmethod
    def _from_native(cls, p):
        return cls(np.asarray(p.x), np.asarray(p.y), tuple(p.left), tuple(p.right),
                   float(p.filling_fraction))

    def to_csv(self, path_or_file):
        """Write ``x_over_R,y_over_R`` rows (the output of ./drumdem model, docs/commands.md)."""
        close = False
        f = path_or_file
        if not hasattr(f, "write"):
            f, close = open(path_or_file, "w", encoding="utf-8"), True
        try:
            f.write("x_over_R,y_over_R\n")
            for xi, yi in zip(self.x, self.y):
                f.write(f"{xi:.15g},{yi:.15g}\n")
        finally:
            if close:
                f.close()


class LambdaModel:
    """Eq. 7 for given μ_i, μ_w, Λ and shear-rate constant a.

    mu_i, mu_w: effective internal and end-plate friction coefficients of Eq. 1 [-];
    lam: Λ ≥ 0 [-]; a > 0: shear-rate constant [-] (Λ_a = Λ/sqrt(a)).
    abs_tol, rel_tol: integrator tolerances (defaults 1e-13). Raises ValueError on a bad value.
    """

    def __init__(self, mu_i, mu_w, lam, a=1.0, *, abs_tol=1e-13, rel_tol=1e-13):
        self._native = _drumdem.LambdaModel(float(mu_i), float(mu_w), float(lam), float(a),
                                            abs_tol=float(abs_tol), rel_tol=float(rel_tol))

    mu_i = property(lambda self: self._native.mu_i, doc="μ_i [-]")
    mu_w = property(lambda self: self._native.mu_w, doc="μ_w [-]")
    lam = property(lambda self: self._native.lam, doc="Λ [-]")
    a = property(lambda self: self._native.a, doc="shear-rate constant a [-]")
    beta = property(lambda self: self._native.beta, doc="β = μ_w Λ/sqrt(a) [-]")

    def __repr__(self):
        return (f"LambdaModel(mu_i={self.mu_i!r}, mu_w={self.mu_w!r}, lam={self.lam!r}, "
                f"a={self.a!r})")

    def slope(self, x, y):
        """dỹ/dx̃ of Eq. 7 at (x̃, ỹ) (the root clipped at 0 outside the disc); broadcasts."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self.mu_i + self.beta * np.sqrt(np.maximum(0.0, 1.0 - x * x - y * y))

    def profile(self, x=None, x0=0.0, y0=0.0, *, follow_wall=False):
        """Accurate surface through the start point (x0, y0) [R].

        x None: the integrator's own points (ascending, wall crossings first and last).
        x an array: the surface at those abscissae (dense output), same order; beyond a wall
        crossing NaN, or with ``follow_wall`` the wall itself, ỹ = sign(ỹ_c) sqrt(1 − x̃²)
        (the top of a bed that fills or leaves empty the cap beyond the crossing).
        """
        if x is None:
            return SurfaceProfile._from_native(self._native.solve(float(x0), float(y0)))
        xs = np.asarray(x, dtype=float)
        p = self._native.sample(xs.ravel().tolist(), float(x0), float(y0), bool(follow_wall))
        sp = SurfaceProfile._from_native(p)
        return SurfaceProfile(xs.copy(), sp.y.reshape(xs.shape), sp.left, sp.right,
                              sp.filling_fraction)

    def __call__(self, x, x0=0.0, y0=0.0, *, follow_wall=False):
        """ỹ(x̃) of the surface through (x0, y0): ``profile(x, ...).y``."""
        return self.profile(x, x0, y0, follow_wall=follow_wall).y

    def euler(self, h, x0=0.0, y0=0.0):
        """The paper's forward Euler scheme, step h [R], outward from (x0, y0); error O(h)."""
        return SurfaceProfile._from_native(self._native.euler(float(h), float(x0), float(y0)))

    def filling_fraction(self, x0=0.0, y0=0.0):
        """Bed area below the surface through (x0, y0) inside the unit disc, over π [-].

        Exactly 1/2 from the origin (odd symmetry of Eq. 7)."""
        return self._native.filling_fraction(float(x0), float(y0))

    def start_for_filling(self, f, x0=0.0):
        """ỹ0 [R] such that the surface through (x0, ỹ0) has filling fraction f ∈ (0, 1)."""
        return self._native.start_for_filling(float(f), float(x0))

    def wall_crossings(self, x0=0.0, y0=0.0):
        """((x̃_L, ỹ_L), (x̃_R, ỹ_R)): where the surface through (x0, y0) meets the wall."""
        p = self._native.solve(float(x0), float(y0))
        return tuple(p.left), tuple(p.right)

    def s_index(self, x0=0.0, y0=0.0, **windows):
        """The model's S index (docs/physics.md, shape metrics), see :func:`drumdem.metrics.model_s_index`."""
        return model_s_index(self, x0=x0, y0=y0, **windows)


def flat_filling_fraction(mu_i, y0):
    """Filling fraction of the flat surface ỹ = y0 + μ_i x̃ (the μ_w = 0 solution) [-].

    The line lies at signed distance p = y0/sqrt(1 + μ_i²) above the centre; the disc below
    it has area π − (acos p − p sqrt(1 − p²)) (a circular segment removed). Analytic
    reference for tests and for a start point.
    """
    p = y0 / math.sqrt(1.0 + mu_i * mu_i)
    p = min(1.0, max(-1.0, p))
    return (math.pi - (math.acos(p) - p * math.sqrt(1.0 - p * p))) / math.pi


def predicted_s_index(mu_i, mu_w, lam, a=1.0, x0=0.0, y0=0.0, **windows):
    """Model S index for μ_i, μ_w, Λ (and a) of Eq. 7, surface through (x0, y0) [R]
    (:func:`drumdem.metrics.model_s_index` of the :class:`LambdaModel`)."""
    return model_s_index(LambdaModel(mu_i, mu_w, lam, a), x0, y0, **windows)
