// The Λ model (docs/physics.md, the Lambda model): Eq. 7 of Taberlet, Richard & Hinch (2006), integrated accurately
// with Boost.Odeint (the shared surface-ODE machinery of SurfaceOde.h: Dormand–Prince 5(4),
// the wall crossing by bisection on the dense output) and with the paper's forward Euler scheme.
#include "drumdem/LambdaModel.h"

#include "drumdem/SurfaceOde.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <string>
#include <utility>

namespace drumdem {

namespace {

constexpr double kPi = 3.14159265358979323846;

using surface::wallGap;

// Primitive of sqrt(1 − x²): G(x) = (x sqrt(1 − x²) + asin x) / 2, so that
// ∫_{x1}^{x2} sqrt(1 − x²) dx = G(x2) − G(x1) and the full disc is 2 (G(1) − G(−1)) = π.
double circlePrimitive(double x) {
    x = std::clamp(x, -1.0, 1.0);
    return 0.5 * (x * std::sqrt(std::max(0.0, 1.0 - x * x)) + std::asin(x));
}

void requireFinite(const char* name, double value) {
    if (!std::isfinite(value))
        throw std::invalid_argument(std::string("LambdaModel: ") + name + " = " +
                                    std::to_string(value) + " must be finite");
}

// Point where the segment p → p + d leaves the unit disc, p inside (|p| < 1), p + d outside.
// The positive root of |p + λ d|² = 1 in the cancellation-free form
// λ = (1 − |p|²) / (p·d + sqrt((p·d)² + |d|² (1 − |p|²))).
WallPoint segmentExit(double px, double py, double dx, double dy) {
    const double inside = std::max(0.0, wallGap(px, py));
    const double pd = px * dx + py * dy;
    const double dd = dx * dx + dy * dy;
    const double denom = pd + std::sqrt(pd * pd + dd * inside);
    const double lam = denom > 0.0 ? inside / denom : 0.0;
    return {px + lam * dx, py + lam * dy};
}

}  // namespace

double bedFillingFraction(WallPoint left, WallPoint right, double integralOfY) {
    // The bed is bounded by the surface from `left` to `right` and by the wall. Between the
    // crossings it spans from the lower wall −sqrt(1 − x̃²) up to ỹ(x̃). Beyond a crossing on the
    // upper half of the wall the whole cap is bed; beyond one on the lower half it is empty.
    double area = integralOfY + circlePrimitive(right.x) - circlePrimitive(left.x);
    if (left.y > 0.0) area += 2.0 * circlePrimitive(left.x) + 0.5 * kPi;   // cap x̃ < x̃_L
    if (right.y > 0.0) area += 0.5 * kPi - 2.0 * circlePrimitive(right.x); // cap x̃ > x̃_R
    return area / kPi;
}

LambdaModel::LambdaModel(double muI, double muW, double lambda, double a, IntegratorOptions options)
    : muI_(muI), muW_(muW), lambda_(lambda), a_(a), beta_(0.0), options_(options) {
    requireFinite("mu_i", muI);
    requireFinite("mu_w", muW);
    requireFinite("lambda", lambda);
    requireFinite("a", a);
    if (lambda < 0.0)
        throw std::invalid_argument("LambdaModel: lambda = " + std::to_string(lambda) +
                                    " must be >= 0 (Λ = (dΩ²/g)^(1/4) R/L)");
    if (!(a > 0.0))
        throw std::invalid_argument("LambdaModel: a = " + std::to_string(a) +
                                    " must be > 0 (shear rate a sqrt(g/d))");
    if (!(options.absTol > 0.0) || !(options.relTol > 0.0) || !(options.maxStep > 0.0) ||
        !(options.rootTol > 0.0))
        throw std::invalid_argument("LambdaModel: integrator tolerances and maxStep must be > 0");
    // Λ_a = Λ / sqrt(a): a faster shear (larger a) makes a thinner layer for the same flux
    // (Eq. 4, h ∝ a^(-1/2)), hence a smaller end-plate term in Eq. 5.
    beta_ = muW * lambda / std::sqrt(a);
}

double LambdaModel::slope(double x, double y) const {
    // Eq. 7. The flowing layer thickness h ∝ sqrt(1 − x̃² − ỹ²) (Eqs. 3–4) vanishes at the
    // wall; outside the disc (reached only inside the last integrator step) it stays 0.
    return muI_ + beta_ * std::sqrt(std::max(0.0, wallGap(x, y)));
}

namespace {
constexpr const char* kWho = "LambdaModel";
}  // namespace

ModelProfile LambdaModel::solve(double x0, double y0) const {
    surface::checkStart(kWho, x0, y0);
    return surface::solve([this](double x, double y) { return slope(x, y); }, x0, y0, options_);
}

ModelProfile LambdaModel::sample(const std::vector<double>& xs, double x0, double y0,
                                 bool followWall) const {
    surface::checkStart(kWho, x0, y0);
    for (double x : xs) requireFinite("x", x);
    return surface::sample([this](double x, double y) { return slope(x, y); }, xs, x0, y0, followWall,
                           options_);
}

ModelProfile LambdaModel::euler(double h, double x0, double y0) const {
    surface::checkStart(kWho, x0, y0);
    requireFinite("h", h);
    if (!(h > 0.0) || 2.0 / h > 1e8)
        throw std::invalid_argument("LambdaModel::euler: step h = " + std::to_string(h) +
                                    " must be in [2e-8, inf)");
    struct Half {
        std::vector<double> x, y;
    };
    // The paper's scheme, outward from the start: x̃_{n+1} = x̃_n ± h,
    // ỹ_{n+1} = ỹ_n ± h (μ_i + β sqrt(1 − x̃_n² − ỹ_n²)); the last segment is cut at the wall.
    auto march = [&](double sgn) {
        Half half;
        half.x.push_back(x0);
        half.y.push_back(y0);
        if (wallGap(x0, y0) <= 0.0 && sgn * (x0 + y0 * slope(x0, y0)) >= 0.0) return half;
        for (long n = 0;; ++n) {
            const double xn = half.x.back(), yn = half.y.back();
            const double xNext = x0 + sgn * static_cast<double>(n + 1) * h;  // no drift in x̃
            const double yNext = yn + sgn * h * slope(xn, yn);
            if (wallGap(xNext, yNext) <= 0.0) {
                const WallPoint c = segmentExit(xn, yn, xNext - xn, yNext - yn);
                half.x.push_back(c.x);
                half.y.push_back(c.y);
                return half;
            }
            half.x.push_back(xNext);
            half.y.push_back(yNext);
        }
    };
    const Half left = march(-1.0), right = march(+1.0);

    ModelProfile p;
    for (std::size_t i = left.x.size(); i-- > 1;) {
        p.x.push_back(left.x[i]);
        p.y.push_back(left.y[i]);
    }
    p.x.insert(p.x.end(), right.x.begin(), right.x.end());
    p.y.insert(p.y.end(), right.y.begin(), right.y.end());
    p.left = {p.x.front(), p.y.front()};
    p.right = {p.x.back(), p.y.back()};
    // The Euler surface is a polyline: the trapezoid rule is its exact area.
    double integral = 0.0;
    for (std::size_t i = 1; i < p.x.size(); ++i)
        integral += 0.5 * (p.y[i] + p.y[i - 1]) * (p.x[i] - p.x[i - 1]);
    p.fillingFraction = bedFillingFraction(p.left, p.right, integral);
    return p;
}

double LambdaModel::fillingFraction(double x0, double y0) const {
    surface::checkStart(kWho, x0, y0);
    return surface::fillingFraction([this](double x, double y) { return slope(x, y); }, x0, y0, options_);
}

double LambdaModel::startForFilling(double f, double x0) const {
    requireFinite("f", f);
    requireFinite("x0", x0);
    // The fill grows with ỹ0 because two solutions of Eq. 7 never cross. Not every fill is
    // reachable from x0: a surface through a wall point can still cross the drum (from (0, −1)
    // slope μ_i > 0 points inward). The range is [f(−top), f(top)] (Eq. 7 is defined
    // everywhere, so no cap on the start height).
    return surface::startForFilling([this](double x, double y) { return slope(x, y); }, f, x0, options_,
                                    "LambdaModel::startForFilling");
}

}  // namespace drumdem
