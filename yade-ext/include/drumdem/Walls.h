#pragma once
// The analytic walls (SPEC §4): a grain against the cylinder and the two end plates. Used by
// the force passes of Simulation.cpp and by the per-ISA pair kernel (Kernels.cpp).
#include <algorithm>
#include <cmath>

#include "drumdem/ContactLaw.h"
#include "drumdem/Simulation.h"

namespace drumdem {
namespace walls {

// Grain i against the analytic walls (SPEC §4): bodies of infinite mass and radius moving
// rigidly at Ω ẑ × c, under the same law as a grain pair. Adds to f and t; xiw holds the
// grain's three wall springs (spring–slider only; reset when a contact opens).
// wallP[w][k]: the constants of wall w for a grain of kind k (γ_t after the slip cap).
template <bool Slider>
inline void wallForces(const SimParams& p, const ContactParams (*wallP)[2], int kind, const Vec3& pi,
                       const Vec3& vi, const Vec3& wi, double ri, Vec3* xiw, Vec3& f, Vec3& t,
                       double& deepest) {
    const double W = p.omega, R = p.radius, L = p.length, dt = p.dt;
    const bool clip = p.clip;
    auto wall = [&](int w, const Vec3& nrm, double delta) {
        const Vec3 c = pi + (ri - delta) * nrm;  // the wall's material point
        const Vec3 vw(-W * c.y(), W * c.x(), 0.0);
        const Vec3 vrel = vi + (ri * wi).cross(nrm) - vw;
        const double vn = vrel.dot(nrm);
        const ContactParams& cp = wallP[w][kind];
        const double fn = normalForce(cp, delta, vn, clip);
        const Vec3 vt = vrel - vn * nrm;
        Vec3 ft;
        if constexpr (Slider) ft = springSlider(cp, nrm, vt, fn, dt, xiw[w]);
        else ft = regularizedCoulomb(cp, vt, fn);
        f += -fn * nrm + ft;
        t += ri * nrm.cross(ft);
        deepest = std::max(deepest, delta);
    };
    if (p.cylinder) {
        const double rho2 = pi.x() * pi.x() + pi.y() * pi.y();
        const double lim = R - ri;
        if (rho2 > lim * lim && rho2 > 0.0) {
            const double rho = std::sqrt(rho2);
            wall(Cylinder, Vec3(pi.x() / rho, pi.y() / rho, 0.0), rho - lim);
        } else if constexpr (Slider) {
            xiw[Cylinder].setZero();
        }
    }
    if (p.plates) {
        if (pi.z() < ri) wall(PlateBottom, Vec3(0, 0, -1), ri - pi.z());
        else if constexpr (Slider) xiw[PlateBottom].setZero();
        if (pi.z() > L - ri) wall(PlateTop, Vec3(0, 0, 1), pi.z() + ri - L);
        else if constexpr (Slider) xiw[PlateTop].setZero();
    }
}


}  // namespace walls
}  // namespace drumdem
