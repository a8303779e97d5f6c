#pragma once
// The analytic walls (docs/physics.md, walls) as a list of geometry objects. A wall is a body of infinite
// mass and radius that turns rigidly with the drum; all a contact needs from it is
//   - whether a grain touches it, the overlap δ and the unit normal n (grain → wall),
//   - the wall's velocity at the contact point (Ω ẑ × c for every wall of the drum),
//   - whether a grain centre lies outside it (the run guard's rule),
// and the contact law (ContactLaw.h) does the rest, exactly as for a grain pair. The force
// passes (Simulation.cpp, the per-ISA kernel), the diagnostics, the contact list and the
// run guard (Health.cpp) all walk the same list, in its order: cylinder, plate z = 0,
// plate z = L (the order of SimParams::wall, of the per-grain wall springs and of the sums).
//
// A new wall type is one more WallShape case here (its gap, normal and outside rule) and the
// entry that wallsOf() adds for it; nothing else in the engine names a wall's geometry.
#include <algorithm>
#include <cmath>

#include "drumdem/ContactLaw.h"
#include "drumdem/Simulation.h"

namespace drumdem {
namespace walls {

enum class WallShape : unsigned char {
    CylinderInside,  ///< grains inside the cylinder x² + y² = a²
    PlaneBelow,      ///< grains above the plane z = a (the bottom end plate)
    PlaneAbove,      ///< grains below the plane z = a (the top end plate)
    CylinderOutside, ///< grains outside the cylinder x² + y² = a² (a core; SimParams::coreRadius)
};

struct Wall {
    WallShape shape;
    int index;  ///< into SimParams::wall, the wall springs and the contact list's −1 − index
    double a;   ///< cylinder radius, or the plane's z

    /// Does a grain of radius r at p touch the wall? If so, the overlap δ > 0 and the unit
    /// normal n from the grain towards the wall.
    bool touches(const Vec3& p, double r, Vec3& n, double& delta) const {
        switch (shape) {
        case WallShape::CylinderInside: {
            const double rho2 = p.x() * p.x() + p.y() * p.y();
            const double lim = a - r;
            if (!(rho2 > lim * lim && rho2 > 0.0)) return false;
            const double rho = std::sqrt(rho2);
            n = Vec3(p.x() / rho, p.y() / rho, 0.0);
            delta = rho - lim;
            return true;
        }
        case WallShape::PlaneBelow:
            if (!(p.z() < a + r)) return false;
            n = Vec3(0, 0, -1);
            delta = (a + r) - p.z();
            return true;
        case WallShape::PlaneAbove:
            if (!(p.z() > a - r)) return false;
            n = Vec3(0, 0, 1);
            delta = p.z() + r - a;
            return true;
        case WallShape::CylinderOutside: {
            const double rho2 = p.x() * p.x() + p.y() * p.y();
            const double lim = a + r;
            if (!(rho2 < lim * lim && rho2 > 0.0)) return false;
            const double rho = std::sqrt(rho2);
            n = Vec3(-p.x() / rho, -p.y() / rho, 0.0);
            delta = lim - rho;
            return true;
        }
        }
        return false;
    }
    /// Is a grain centre at p on the wrong side of the wall (Diagnostics::outside, Health)?
    bool outside(const Vec3& p) const {
        switch (shape) {
        case WallShape::CylinderInside: return p.x() * p.x() + p.y() * p.y() > a * a;
        case WallShape::PlaneBelow: return p.z() < a;
        case WallShape::PlaneAbove: return p.z() > a;
        case WallShape::CylinderOutside: return p.x() * p.x() + p.y() * p.y() < a * a;
        }
        return false;
    }
    /// The wall's velocity at a point c of its surface: the drum's rigid rotation Ω ẑ × c.
    static Vec3 velocity(const Vec3& c, double omega) { return Vec3(-omega * c.y(), omega * c.x(), 0.0); }
};

/// The drum's walls, in SimParams::wall order (only those present).
struct WallList {
    static constexpr int kMax = kWalls + 1;  ///< the three of SimParams::wall, and the core
    Wall w[kMax];
    int n = 0;
    const Wall* begin() const { return w; }
    const Wall* end() const { return w + n; }
};

inline WallList wallsOf(const SimParams& p) {
    WallList l;
    if (p.cylinder) l.w[l.n++] = Wall{WallShape::CylinderInside, Cylinder, p.radius};
    if (p.plates) {
        l.w[l.n++] = Wall{WallShape::PlaneBelow, PlateBottom, 0.0};
        l.w[l.n++] = Wall{WallShape::PlaneAbove, PlateTop, p.length};
    }
    // last, so the three walls' sums come first in the same order as without it
    if (p.coreRadius > 0.0) l.w[l.n++] = Wall{WallShape::CylinderOutside, Cylinder, p.coreRadius};
    return l;
}

/// Is a grain centre at p outside the drum (any wall)?
inline bool outsideAny(const WallList& walls, const Vec3& p) {
    for (const Wall& w : walls)
        if (w.outside(p)) return true;
    return false;
}

// Grain i against the walls: under the same law as a grain pair. Adds to f and t; xiw holds
// the grain's wall springs (spring–slider only; reset when a contact opens).
// wallP[w][k]: the constants of wall w for a grain of kind k (γ_t after the slip cap).
template <bool Slider>
inline void wallForces(const SimParams& p, const WallList& walls, const ContactParams (*wallP)[2], int kind,
                       const Vec3& pi, const Vec3& vi, const Vec3& wi, double ri, Vec3* xiw, Vec3& f,
                       Vec3& t, double& deepest) {
    const double W = p.omega, dt = p.dt;
    const bool clip = p.clip;
    for (const Wall& wall : walls) {
        Vec3 nrm;
        double delta;
        if (!wall.touches(pi, ri, nrm, delta)) {
            if constexpr (Slider) xiw[wall.index].setZero();
            continue;
        }
        const Vec3 c = pi + (ri - delta) * nrm;  // the wall's material point
        const Vec3 vrel = vi + (ri * wi).cross(nrm) - Wall::velocity(c, W);
        const double vn = vrel.dot(nrm);
        const ContactParams& cp = wallP[wall.index][kind];
        const double fn = normalForce(cp, delta, vn, clip);
        const Vec3 vt = vrel - vn * nrm;
        Vec3 ft;
        if constexpr (Slider) ft = springSlider(cp, nrm, vt, fn, dt, xiw[wall.index]);
        else ft = regularizedCoulomb(cp, vt, fn);
        f += -fn * nrm + ft;
        t += ri * nrm.cross(ft);
        deepest = std::max(deepest, delta);
    }
}

}  // namespace walls
}  // namespace drumdem
