#pragma once
// The Λ model of the free surface (docs/physics.md, the Lambda model; Taberlet, Richard & Hinch 2006, Eqs. 6–7).
//
// In reduced coordinates x̃ = x/R, ỹ = y/R the surface obeys (Eq. 7)
//
//     dỹ/dx̃ = μ_i + β sqrt(max(0, 1 − x̃² − ỹ²)),   β = μ_w Λ_a,   Λ_a = Λ / sqrt(a),
//
// with Λ = (d Ω²/g)^(1/4) R/L and a the shear-rate constant (γ̇ = a sqrt(g/d); the
// paper takes a = 1). Everything here is dimensionless: lengths in units of R.
//
// The curve is a graph over x̃ (the slope is finite) and is integrated from a start point
// outward in both directions until it meets the drum wall x̃² + ỹ² = 1. Beyond that point
// the model says nothing; the root of 1 − x̃² − ỹ² is located on the integrator's dense
// output so the reported crossing lies on the unit circle to rounding.
//
// Plain C++17, no Python: the pybind11 layer lives in bindings/export_LambdaModel.cpp.
#include <vector>

namespace drumdem {

// A point where the surface meets the wall (x̃² + ỹ² = 1).
struct WallPoint {
    double x = 0.0;
    double y = 0.0;
};

// A solved surface: points ascending in x̃, the two wall crossings and the filling fraction
// (area of the bed below the surface inside the unit disc, divided by π).
struct ModelProfile {
    std::vector<double> x;
    std::vector<double> y;
    WallPoint left;
    WallPoint right;
    double fillingFraction = 0.0;
};

// Tolerances of the adaptive integrator (Dormand–Prince 5(4) with dense output) and of the
// wall-crossing root (bisection on the dense output, in x̃).
struct IntegratorOptions {
    double absTol = 1e-13;
    double relTol = 1e-13;
    double maxStep = 0.02;   // caps the step so sampling and the crossing stay well resolved
    double rootTol = 1e-15;  // bracket width in x̃ at which the crossing search stops
};

class LambdaModel {
public:
    // muI, muW: effective internal and end-plate friction (Eq. 1); lambda: Λ ≥ 0 (Eq. 7);
    // a > 0: shear-rate constant. Throws std::invalid_argument on a bad value.
    LambdaModel(double muI, double muW, double lambda, double a = 1.0,
                IntegratorOptions options = IntegratorOptions());

    double muI() const { return muI_; }
    double muW() const { return muW_; }
    double lambda() const { return lambda_; }
    double a() const { return a_; }
    // β = μ_w Λ / sqrt(a): the only combination of μ_w, Λ and a that Eq. 7 sees.
    double beta() const { return beta_; }

    // Right-hand side of Eq. 7 at (x̃, ỹ); the square root is clipped at 0 outside the disc.
    double slope(double x, double y) const;

    // Accurate solution through (x0, y0): the integrator's own points (ascending in x̃,
    // the wall crossings included as first and last point).
    ModelProfile solve(double x0 = 0.0, double y0 = 0.0) const;

    // Accurate solution through (x0, y0) evaluated on the requested abscissae (any order,
    // results in the same order). Points beyond a wall crossing get NaN, or, with
    // followWall, the wall itself: ỹ = sign(ỹ_c) sqrt(1 − x̃²), which is the top of a bed
    // that fills (ỹ_c > 0) or leaves empty (ỹ_c < 0) the circular cap beyond the crossing.
    ModelProfile sample(const std::vector<double>& xs, double x0 = 0.0, double y0 = 0.0,
                        bool followWall = false) const;

    // The paper's forward Euler scheme with step h > 0 from (x0, y0) outward (x̃_n = x0 ± n h),
    // the last segment cut at the wall. Global error O(h).
    ModelProfile euler(double h, double x0 = 0.0, double y0 = 0.0) const;

    // Filling fraction of the accurate solution through (x0, y0) (Eq. 7 does not fix the
    // fill: any start point is allowed). From the origin odd symmetry gives exactly 1/2.
    double fillingFraction(double x0 = 0.0, double y0 = 0.0) const;

    // The ỹ0 at abscissa x0 whose solution has filling fraction f (0 < f < 1); the filling
    // fraction grows monotonically with ỹ0 because solutions never cross. Not every f is
    // reachable from a given x0: the surface through the wall point (x0, ±sqrt(1 − x0²)) may
    // still cross the drum (e.g. from (0, −1) slope μ_i points inward), so the range is
    // [fill(x0, −top), fill(x0, top)]; outside it std::invalid_argument.
    double startForFilling(double f, double x0 = 0.0) const;

private:
    double muI_, muW_, lambda_, a_, beta_;
    IntegratorOptions options_;
};

// Area of the bed below a surface that runs from wall point `left` to wall point `right`,
// given ∫ỹ dx̃ between them: ∫(ỹ + sqrt(1 − x̃²)) dx̃ plus the circular cap beyond each
// crossing when the crossing lies on the upper half of the wall (ỹ_c > 0), divided by π.
double bedFillingFraction(WallPoint left, WallPoint right, double integralOfY);

}  // namespace drumdem
