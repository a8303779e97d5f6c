// The Λ model (SPEC §8): Eq. 7 of Taberlet, Richard & Hinch (2006), integrated accurately
// with Boost.Odeint and with the paper's forward Euler scheme.
#include "drumdem/LambdaModel.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <string>
#include <utility>

#include <boost/math/tools/roots.hpp>
#include <boost/numeric/odeint.hpp>

namespace drumdem {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Gap to the wall, 1 − x̃² − ỹ²: positive inside the drum.
inline double wallGap(double x, double y) { return 1.0 - x * x - y * y; }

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

// One outward half of a solution: abscissae are offsets t ≥ 0 from x0 along `direction`
// (x̃ = x0 + direction·t), so both halves share one forward-in-time integrator.
struct LambdaModel::Branch {
    std::vector<double> t, y;   // integrator points, the start first and the crossing last
    double tWall = 0.0;         // offset of the wall crossing
    double yWall = 0.0;
    double integralOfY = 0.0;   // ∫_{x0}^{x̃_wall} ỹ dx̃, oriented (negative length on the left)
    std::vector<double> ySampled;  // at the requested offsets; NaN beyond the crossing
};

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

void LambdaModel::checkStart(double x0, double y0) const {
    requireFinite("x0", x0);
    requireFinite("y0", y0);
    if (wallGap(x0, y0) < -1e-12)
        throw std::invalid_argument("LambdaModel: start point (" + std::to_string(x0) + ", " +
                                    std::to_string(y0) + ") lies outside the drum (x̃²+ỹ² > 1)");
}

LambdaModel::Branch LambdaModel::integrateBranch(double x0, double y0, int direction,
                                                 const std::vector<double>& offsets) const {
    namespace odeint = boost::numeric::odeint;
    using State = std::array<double, 2>;  // (ỹ, ∫ỹ dx̃ from x0)
    const double sgn = direction >= 0 ? 1.0 : -1.0;

    Branch b;
    b.ySampled.assign(offsets.size(), kNaN);
    b.t.push_back(0.0);
    b.y.push_back(y0);
    std::size_t next = 0;  // first requested offset not yet evaluated (offsets ascend)

    // Starting on the wall, the branch has already left the drum if its direction
    // (sgn, sgn·slope) points outward, i.e. d(gap)/dt = −2 sgn (x0 + y0 slope) <= 0.
    // A branch pointing inward is integrated as usual (its first step ends inside).
    if (wallGap(x0, y0) <= 0.0 && sgn * (x0 + y0 * slope(x0, y0)) >= 0.0) {
        b.yWall = y0;
        for (; next < offsets.size() && offsets[next] <= 0.0; ++next) b.ySampled[next] = y0;
        return b;
    }

    // In the offset variable t, dỹ/dt = sgn·slope and d(∫ỹ dx̃)/dt = sgn·ỹ.
    auto rhs = [this, x0, sgn](const State& u, State& du, double t) {
        du[0] = sgn * slope(x0 + sgn * t, u[0]);
        du[1] = sgn * u[0];
    };
    auto stepper = odeint::make_dense_output(options_.absTol, options_.relTol, options_.maxStep,
                                             odeint::runge_kutta_dopri5<State>());
    stepper.initialize(State{y0, 0.0}, 0.0, std::min(1e-3, options_.maxStep));

    State u{};
    const std::size_t maxSteps = 10000000;
    for (std::size_t step = 0;; ++step) {
        if (step >= maxSteps)
            throw std::runtime_error("LambdaModel: the wall was not reached after 1e7 steps");
        const std::pair<double, double> span = stepper.do_step(rhs);
        const State& end = stepper.current_state();
        const bool crossed = wallGap(x0 + sgn * span.second, end[0]) <= 0.0;
        double tEnd = span.second;
        if (crossed) {
            // Bisection on the dense output of the last step: the gap is > 0 at its start and
            // <= 0 at its end, and a curve that left the disc cannot come back (the slope there
            // is μ_i, pointing outward), so this bracket holds the one crossing.
            double lo = span.first, hi = span.second;
            while (hi - lo > options_.rootTol * std::max(1.0, hi)) {
                const double mid = 0.5 * (lo + hi);
                if (mid <= lo || mid >= hi) break;
                stepper.calc_state(mid, u);
                (wallGap(x0 + sgn * mid, u[0]) > 0.0 ? lo : hi) = mid;
            }
            State uLo{}, uHi{};
            stepper.calc_state(lo, uLo);
            stepper.calc_state(hi, uHi);
            const bool takeLo = std::abs(wallGap(x0 + sgn * lo, uLo[0])) <=
                                std::abs(wallGap(x0 + sgn * hi, uHi[0]));
            tEnd = takeLo ? lo : hi;
            u = takeLo ? uLo : uHi;
        }
        for (; next < offsets.size() && offsets[next] <= tEnd; ++next) {
            State v{};
            stepper.calc_state(offsets[next], v);
            b.ySampled[next] = v[0];
        }
        if (crossed) {
            b.t.push_back(tEnd);
            b.y.push_back(u[0]);
            b.tWall = tEnd;
            b.yWall = u[0];
            b.integralOfY = u[1];
            return b;
        }
        b.t.push_back(span.second);
        b.y.push_back(end[0]);
    }
}

ModelProfile LambdaModel::solve(double x0, double y0) const {
    checkStart(x0, y0);
    const std::vector<double> none;
    const Branch left = integrateBranch(x0, y0, -1, none);
    const Branch right = integrateBranch(x0, y0, +1, none);

    ModelProfile p;
    p.x.reserve(left.t.size() + right.t.size());
    p.y.reserve(left.t.size() + right.t.size());
    for (std::size_t i = left.t.size(); i-- > 1;) {  // the start point comes with the right half
        p.x.push_back(x0 - left.t[i]);
        p.y.push_back(left.y[i]);
    }
    for (std::size_t i = 0; i < right.t.size(); ++i) {
        p.x.push_back(x0 + right.t[i]);
        p.y.push_back(right.y[i]);
    }
    p.left = {x0 - left.tWall, left.yWall};
    p.right = {x0 + right.tWall, right.yWall};
    p.fillingFraction = bedFillingFraction(p.left, p.right, right.integralOfY - left.integralOfY);
    return p;
}

ModelProfile LambdaModel::sample(const std::vector<double>& xs, double x0, double y0,
                                 bool followWall) const {
    checkStart(x0, y0);
    // Split the abscissae into the two halves, each sorted by its offset from x0.
    std::vector<std::size_t> leftIdx, rightIdx;
    for (std::size_t i = 0; i < xs.size(); ++i) {
        requireFinite("x", xs[i]);
        (xs[i] >= x0 ? rightIdx : leftIdx).push_back(i);
    }
    auto offsetOf = [&](std::size_t i) { return std::abs(xs[i] - x0); };
    auto byOffset = [&](std::size_t i, std::size_t j) { return offsetOf(i) < offsetOf(j); };
    std::sort(leftIdx.begin(), leftIdx.end(), byOffset);
    std::sort(rightIdx.begin(), rightIdx.end(), byOffset);
    std::vector<double> leftOff, rightOff;
    for (std::size_t i : leftIdx) leftOff.push_back(offsetOf(i));
    for (std::size_t i : rightIdx) rightOff.push_back(offsetOf(i));

    const Branch left = integrateBranch(x0, y0, -1, leftOff);
    const Branch right = integrateBranch(x0, y0, +1, rightOff);

    ModelProfile p;
    p.x = xs;
    p.y.assign(xs.size(), kNaN);
    auto fill = [&](const std::vector<std::size_t>& idx, const Branch& b) {
        for (std::size_t k = 0; k < idx.size(); ++k) {
            double v = b.ySampled[k];
            if (std::isnan(v) && followWall) {
                const double x = xs[idx[k]];
                const double onWall = std::sqrt(std::max(0.0, 1.0 - x * x));
                v = b.yWall > 0.0 ? onWall : (b.yWall < 0.0 ? -onWall : 0.0);
            }
            p.y[idx[k]] = v;
        }
    };
    fill(leftIdx, left);
    fill(rightIdx, right);
    p.left = {x0 - left.tWall, left.yWall};
    p.right = {x0 + right.tWall, right.yWall};
    p.fillingFraction = bedFillingFraction(p.left, p.right, right.integralOfY - left.integralOfY);
    return p;
}

ModelProfile LambdaModel::euler(double h, double x0, double y0) const {
    checkStart(x0, y0);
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
    checkStart(x0, y0);
    const std::vector<double> none;
    const Branch left = integrateBranch(x0, y0, -1, none);
    const Branch right = integrateBranch(x0, y0, +1, none);
    return bedFillingFraction({x0 - left.tWall, left.yWall}, {x0 + right.tWall, right.yWall},
                              right.integralOfY - left.integralOfY);
}

double LambdaModel::startForFilling(double f, double x0) const {
    requireFinite("f", f);
    requireFinite("x0", x0);
    if (!(f > 0.0 && f < 1.0))
        throw std::invalid_argument("LambdaModel::startForFilling: f = " + std::to_string(f) +
                                    " must lie in (0, 1)");
    if (!(std::abs(x0) < 1.0))
        throw std::invalid_argument("LambdaModel::startForFilling: x0 = " + std::to_string(x0) +
                                    " must lie in (-1, 1)");
    // The fill grows with ỹ0 because two solutions of Eq. 7 never cross.
    // Not every fill is reachable from x0: a surface through a wall point can still cross
    // the drum (from (0, −1) slope μ_i > 0 points inward). The range is [f(−top), f(top)].
    const double top = std::sqrt(1.0 - x0 * x0);
    auto residual = [&](double y0) { return fillingFraction(x0, y0) - f; };
    const double rLow = residual(-top), rHigh = residual(top);
    if (rLow == 0.0) return -top;
    if (rHigh == 0.0) return top;
    if (!(rLow < 0.0 && rHigh > 0.0))
        throw std::invalid_argument("LambdaModel::startForFilling: f = " + std::to_string(f) +
                                    " is not reachable from x0 = " + std::to_string(x0) +
                                    " (range " + std::to_string(rLow + f) + " to " +
                                    std::to_string(rHigh + f) + ")");
    boost::uintmax_t maxIter = 200;
    const auto bracket = boost::math::tools::toms748_solve(
        residual, -top, top, rLow, rHigh, boost::math::tools::eps_tolerance<double>(50), maxIter);
    return 0.5 * (bracket.first + bracket.second);
}

}  // namespace drumdem
