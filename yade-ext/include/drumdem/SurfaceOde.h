#pragma once
// A free-surface ODE dỹ/dx̃ = slope(x̃, ỹ) in the unit disc (reduced units x̃ = x/R), integrated
// from a start point outward to the wall x̃² + ỹ² = 1: the machinery of LambdaModel.cpp
// (Dormand–Prince 5(4) with dense output, crossing by bisection on the dense output) made
// generic over the slope, shared by every surface model (LambdaModel, InertialModel).
//
// Plain C++17, header-only (templates), no Python.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <boost/math/tools/roots.hpp>
#include <boost/numeric/odeint.hpp>

#include "drumdem/LambdaModel.h"  // WallPoint, ModelProfile, IntegratorOptions, bedFillingFraction

namespace drumdem {
namespace surface {

// Gap to the wall, 1 − x̃² − ỹ²: positive inside the drum.
inline double wallGap(double x, double y) { return 1.0 - x * x - y * y; }

// One outward half of a solution: abscissae are offsets t ≥ 0 from x0 along `direction`
// (x̃ = x0 + direction·t), so both halves share one forward-in-time integrator.
struct Branch {
    std::vector<double> t, y;      // integrator points, the start first and the crossing last
    double tWall = 0.0;            // offset of the wall crossing
    double yWall = 0.0;
    double integralOfY = 0.0;      // ∫_{x0}^{x̃_wall} ỹ dx̃, oriented (negative length on the left)
    std::vector<double> ySampled;  // at the requested (ascending) offsets; NaN beyond the crossing
};

inline void requireFinite(const char* who, const char* name, double value) {
    if (!std::isfinite(value))
        throw std::invalid_argument(std::string(who) + ": " + name + " = " + std::to_string(value) +
                                    " must be finite");
}

inline void checkStart(const char* who, double x0, double y0) {
    requireFinite(who, "x0", x0);
    requireFinite(who, "y0", y0);
    if (wallGap(x0, y0) < -1e-12)
        throw std::invalid_argument(std::string(who) + ": start point (" + std::to_string(x0) +
                                    ", " + std::to_string(y0) +
                                    ") lies outside the drum (x̃²+ỹ² > 1)");
}

// Integrate one branch of dỹ/dx̃ = slope(x̃, ỹ) from (x0, y0) in `direction` (±1) to the wall.
template <class Slope>
Branch integrateBranch(const Slope& slope, double x0, double y0, int direction,
                       const std::vector<double>& offsets, const IntegratorOptions& options) {
    namespace odeint = boost::numeric::odeint;
    using State = std::array<double, 2>;  // (ỹ, ∫ỹ dx̃ from x0)
    const double sgn = direction >= 0 ? 1.0 : -1.0;
    const double nan = std::numeric_limits<double>::quiet_NaN();

    Branch b;
    b.ySampled.assign(offsets.size(), nan);
    b.t.push_back(0.0);
    b.y.push_back(y0);
    std::size_t next = 0;  // first requested offset not yet evaluated (offsets ascend)

    // Starting on the wall, the branch has already left the drum if its direction
    // (sgn, sgn·slope) points outward, i.e. d(gap)/dt = −2 sgn (x0 + y0 slope) <= 0.
    if (wallGap(x0, y0) <= 0.0 && sgn * (x0 + y0 * slope(x0, y0)) >= 0.0) {
        b.yWall = y0;
        for (; next < offsets.size() && offsets[next] <= 0.0; ++next) b.ySampled[next] = y0;
        return b;
    }

    // In the offset variable t, dỹ/dt = sgn·slope and d(∫ỹ dx̃)/dt = sgn·ỹ.
    auto rhs = [&slope, x0, sgn](const State& u, State& du, double t) {
        du[0] = sgn * slope(x0 + sgn * t, u[0]);
        du[1] = sgn * u[0];
    };
    auto stepper = odeint::make_dense_output(options.absTol, options.relTol, options.maxStep,
                                             odeint::runge_kutta_dopri5<State>());
    stepper.initialize(State{y0, 0.0}, 0.0, std::min(1e-3, options.maxStep));

    State u{};
    const std::size_t maxSteps = 10000000;
    for (std::size_t step = 0;; ++step) {
        if (step >= maxSteps)
            throw std::runtime_error("surface ODE: the wall was not reached after 1e7 steps");
        const std::pair<double, double> span = stepper.do_step(rhs);
        const State& end = stepper.current_state();
        const bool crossed = wallGap(x0 + sgn * span.second, end[0]) <= 0.0;
        double tEnd = span.second;
        if (crossed) {
            // Bisection on the dense output of the last step: the gap is > 0 at its start and
            // <= 0 at its end; maxStep keeps a step short enough that it holds one crossing.
            double lo = span.first, hi = span.second;
            while (hi - lo > options.rootTol * std::max(1.0, hi)) {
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

// Both halves through (x0, y0): the integrator's points ascending in x̃, crossings first/last.
template <class Slope>
ModelProfile solve(const Slope& slope, double x0, double y0, const IntegratorOptions& options) {
    const std::vector<double> none;
    const Branch left = integrateBranch(slope, x0, y0, -1, none, options);
    const Branch right = integrateBranch(slope, x0, y0, +1, none, options);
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

// The solution through (x0, y0) on the abscissae xs (any order, results in the same order);
// beyond a crossing NaN, or with followWall the wall ỹ = sign(ỹ_c) sqrt(1 − x̃²).
template <class Slope>
ModelProfile sample(const Slope& slope, const std::vector<double>& xs, double x0, double y0,
                    bool followWall, const IntegratorOptions& options) {
    std::vector<std::size_t> leftIdx, rightIdx;
    for (std::size_t i = 0; i < xs.size(); ++i) {
        requireFinite("surface ODE", "x", xs[i]);
        (xs[i] >= x0 ? rightIdx : leftIdx).push_back(i);
    }
    auto offsetOf = [&](std::size_t i) { return std::abs(xs[i] - x0); };
    auto byOffset = [&](std::size_t i, std::size_t j) { return offsetOf(i) < offsetOf(j); };
    std::sort(leftIdx.begin(), leftIdx.end(), byOffset);
    std::sort(rightIdx.begin(), rightIdx.end(), byOffset);
    std::vector<double> leftOff, rightOff;
    for (std::size_t i : leftIdx) leftOff.push_back(offsetOf(i));
    for (std::size_t i : rightIdx) rightOff.push_back(offsetOf(i));

    const Branch left = integrateBranch(slope, x0, y0, -1, leftOff, options);
    const Branch right = integrateBranch(slope, x0, y0, +1, rightOff, options);

    ModelProfile p;
    p.x = xs;
    p.y.assign(xs.size(), std::numeric_limits<double>::quiet_NaN());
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

template <class Slope>
double fillingFraction(const Slope& slope, double x0, double y0, const IntegratorOptions& options) {
    const std::vector<double> none;
    const Branch left = integrateBranch(slope, x0, y0, -1, none, options);
    const Branch right = integrateBranch(slope, x0, y0, +1, none, options);
    return bedFillingFraction({x0 - left.tWall, left.yWall}, {x0 + right.tWall, right.yWall},
                              right.integralOfY - left.integralOfY);
}

// ỹ0 at x0 whose solution has filling fraction f. Two solutions of a first-order ODE never
// cross, so the fill grows monotonically with ỹ0; the reachable range is
// [fill(x0, −top), fill(x0, yHigh)], top = sqrt(1 − x0²), yHigh = min(top, yCap) (a model may
// be undefined above some height); outside it std::invalid_argument.
template <class Slope>
double startForFilling(const Slope& slope, double f, double x0, const IntegratorOptions& options,
                       const char* who,
                       double yCap = std::numeric_limits<double>::infinity()) {
    requireFinite(who, "f", f);
    requireFinite(who, "x0", x0);
    if (!(f > 0.0 && f < 1.0))
        throw std::invalid_argument(std::string(who) + ": f = " + std::to_string(f) +
                                    " must lie in (0, 1)");
    if (!(std::abs(x0) < 1.0))
        throw std::invalid_argument(std::string(who) + ": x0 = " + std::to_string(x0) +
                                    " must lie in (-1, 1)");
    const double top = std::sqrt(1.0 - x0 * x0);
    double high = std::min(top, yCap);
    auto residual = [&](double y0) { return fillingFraction(slope, x0, y0, options) - f; };
    const double rLow = residual(-top);
    // A slope that throws std::domain_error somewhere (a model undefined there) leaves the
    // solutions from high starts undefined: move the top of the bracket down to the highest
    // start whose solution exists, by bisection between −top (exists) and `high`. Solutions
    // never cross, so every start below an existing one exists too.
    double rHigh = rLow;
    bool capped = false;
    try {
        rHigh = residual(high);
    } catch (const std::domain_error&) {
        capped = true;
        double good = -top, bad = high;
        while (bad - good > 1e-12) {
            const double mid = 0.5 * (good + bad);
            try {
                rHigh = residual(mid);
                good = mid;
            } catch (const std::domain_error&) {
                bad = mid;
            }
        }
        high = good;
    }
    if (rLow == 0.0) return -top;
    if (rHigh == 0.0) return high;
    if (!(rLow < 0.0 && rHigh > 0.0))
        throw std::invalid_argument(std::string(who) + ": f = " + std::to_string(f) +
                                    " is not reachable from x0 = " + std::to_string(x0) +
                                    " (range " + std::to_string(rLow + f) + " to " +
                                    std::to_string(rHigh + f) + ")" +
                                    (capped ? "; higher starts make the model undefined" : ""));
    boost::uintmax_t maxIter = 200;
    const auto bracket = boost::math::tools::toms748_solve(
        residual, -top, high, rLow, rHigh, boost::math::tools::eps_tolerance<double>(50), maxIter);
    return 0.5 * (bracket.first + bracket.second);
}

}  // namespace surface
}  // namespace drumdem
