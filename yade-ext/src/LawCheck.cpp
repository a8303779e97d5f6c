// Simulation::checkKernelAgainstLaw (Simulation.h): the SIMD pair kernel (ForcesFlat.inc)
// writes the paper's law out by hand for vectorization; this pins it, bit for bit, to the
// one statement of the law in ContactLaw.h, over whatever state the caller built (the test
// builds random overlapping grains of both kinds against every wall, sliding and sticking,
// with and without the slip cap and clipping).
#include <cmath>
#include <cstring>
#include <sstream>

#include "drumdem/ContactLaw.h"
#include "drumdem/Kernel.h"
#include "drumdem/Simulation.h"

namespace drumdem {

namespace {
bool sameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
}  // namespace

KernelLawCheck Simulation::checkKernelAgainstLaw() {
    if (p_.tangential != TangentialLaw::RegularizedCoulomb)
        throw std::invalid_argument("checkKernelAgainstLaw: the SIMD kernel is the regularized Coulomb law's");
    KernelLawCheck out;
    out.kernelIsa = kernel::kernelIsa();
    if (needRebuild()) rebuild();
    computeForces();  // the kernel, into pairBuf_ and fx_ .. tz_
    forcesValid_ = true;

    double gtPair[3];
    ContactParams wallP[3][2];
    wallTable(wallP, gtPair);
    const double L = p_.length, halfL = 0.5 * L, R = p_.radius, W = p_.omega;
    auto mismatch = [&](const std::string& what) {
        if (out.mismatches++ == 0) out.firstMismatch = what;
    };
    auto v3 = [](const std::vector<double>& a, const std::vector<double>& b, const std::vector<double>& c,
                 std::size_t i) { return Vec3(a[i], b[i], c[i]); };

    // Per slot: the kernel's geometry (n = d · (1/|d|), as the kernel takes it), then the law.
    std::vector<Vec3> refF(nbr_.size()), refC(nbr_.size());
    for (std::size_t s = 0; s < nbr_.size(); ++s) {
        const std::size_t i = std::size_t(rowOf_[s]), j = std::size_t(nbr_[s]);
        double dz = z_[j] - z_[i];
        if (p_.periodic) dz = wrapPeriodic(dz, L, halfL);
        const double dx = x_[j] - x_[i], dy = y_[j] - y_[i];
        const double rs = r_[i] + r_[j], d2 = dx * dx + dy * dy + dz * dz;
        Vec3 fi = Vec3::Zero(), c = Vec3::Zero();
        if (d2 < rs * rs) {
            const double dist = std::sqrt(d2), inv = 1.0 / dist;
            const Vec3 nrm(dx * inv, dy * inv, dz * inv);
            const Vec3 vrel = (v3(vx_, vy_, vz_, i) - v3(vx_, vy_, vz_, j)) +
                              (r_[i] * v3(wx_, wy_, wz_, i) + r_[j] * v3(wx_, wy_, wz_, j)).cross(nrm);
            const int pk = int(kind_[i]) + int(kind_[j]);
            ContactParams cp = p_.grain[pk];
            cp.gammaT = gtPair[pk];
            const double vn = vrel.dot(nrm);
            const double fn = normalForce(cp, rs - dist, vn, p_.clip);
            const Vec3 vt = vrel - vn * nrm;
            const Vec3 ft = regularizedCoulomb(cp, vt, fn);
            fi = -fn * nrm + ft;
            c = nrm.cross(ft);
            if (normalForce(cp, rs - dist, vn, false) < 0.0) ++out.pairTensile;
            const double cap = cp.mu * (fn > 0.0 ? fn : 0.0);
            ++(cp.gammaT * cp.gammaT * vt.squaredNorm() > cap * cap ? out.pairSliding : out.pairSticking)[pk];
        }
        refF[s] = fi;
        refC[s] = c;
        const PairResult& k = pairBuf_[s];
        const double got[6] = {k.fx, k.fy, k.fz, k.cx, k.cy, k.cz};
        const double want[6] = {fi[0], fi[1], fi[2], c[0], c[1], c[2]};
        for (int q = 0; q < 6; ++q)
            if (!sameBits(got[q], want[q])) {
                std::ostringstream m;
                m.precision(17);
                m << "slot " << s << " (grains " << id_[i] << ", " << id_[j] << ") component " << q
                  << ": kernel " << got[q] << ", ContactLaw.h " << want[q];
                mismatch(m.str());
                break;
            }
    }
    out.slots = nbr_.size();

    // Per grain: gravity, the walls (stated plainly here: gap, normal, the wall's velocity at
    // the contact point), then its own slots (+) and its incoming slots (−), in the kernel's order.
    for (std::size_t i = 0; i < size(); ++i) {
        const Vec3 pi = v3(x_, y_, z_, i), vi = v3(vx_, vy_, vz_, i), wi = v3(wx_, wy_, wz_, i);
        const double ri = r_[i], mi = m_[i];
        const int kind = kind_[i] == Small ? 1 : 0;
        Vec3 f(mi * p_.gx, mi * p_.gy, mi * p_.gz), t = Vec3::Zero();
        auto wall = [&](int w, const Vec3& nrm, double delta) {
            const Vec3 c = pi + (ri - delta) * nrm;
            const Vec3 vrel = vi + (ri * wi).cross(nrm) - Vec3(-W * c.y(), W * c.x(), 0.0);
            const ContactParams& cp = wallP[w][kind];
            const double vn = vrel.dot(nrm);
            const double fn = normalForce(cp, delta, vn, p_.clip);
            const Vec3 vt = vrel - vn * nrm;
            const Vec3 ft = regularizedCoulomb(cp, vt, fn);
            f += -fn * nrm + ft;
            t += ri * nrm.cross(ft);
            const double cap = cp.mu * (fn > 0.0 ? fn : 0.0);
            ++(cp.gammaT * cp.gammaT * vt.squaredNorm() > cap * cap ? out.wallSliding : out.wallSticking)[w];
        };
        if (p_.cylinder) {
            const double rho2 = pi.x() * pi.x() + pi.y() * pi.y(), lim = R - ri;
            if (rho2 > lim * lim && rho2 > 0.0) {
                const double rho = std::sqrt(rho2);
                wall(Cylinder, Vec3(pi.x() / rho, pi.y() / rho, 0.0), rho - lim);
            }
        }
        if (p_.plates) {
            if (pi.z() < ri) wall(PlateBottom, Vec3(0, 0, -1), ri - pi.z());
            if (pi.z() > L - ri) wall(PlateTop, Vec3(0, 0, 1), pi.z() + ri - L);
        }
        if (p_.coreRadius > 0.0) {  // the core: the cylinder's constants, grains outside it
            const double rho2 = pi.x() * pi.x() + pi.y() * pi.y(), lim = p_.coreRadius + ri;
            if (rho2 < lim * lim && rho2 > 0.0) {
                const double rho = std::sqrt(rho2);
                wall(Cylinder, Vec3(-pi.x() / rho, -pi.y() / rho, 0.0), lim - rho);
            }
        }
        Vec3 c = Vec3::Zero();
        for (std::int32_t s = nbrStart_[i]; s < nbrStart_[i + 1]; ++s) {
            f += refF[s];
            c += refC[s];
        }
        for (std::int32_t q = inStart_[i]; q < inStart_[i + 1]; ++q) {
            f -= refF[inSlot_[q]];
            c += refC[inSlot_[q]];
        }
        t += ri * c;
        const double got[6] = {fx_[i], fy_[i], fz_[i], tx_[i], ty_[i], tz_[i]};
        const double want[6] = {f[0], f[1], f[2], t[0], t[1], t[2]};
        for (int q = 0; q < 6; ++q)
            if (!sameBits(got[q], want[q])) {
                std::ostringstream m;
                m.precision(17);
                m << "grain " << id_[i] << (q < 3 ? " force" : " torque") << " component " << q % 3
                  << ": kernel " << got[q] << ", ContactLaw.h " << want[q];
                mismatch(m.str());
                break;
            }
    }
    return out;
}

}  // namespace drumdem
