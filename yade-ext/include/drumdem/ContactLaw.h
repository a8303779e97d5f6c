#pragma once
// The paper's contact law (docs/physics.md, contact law), written once and used by every contact: grain–grain,
// grain–cylinder and grain–end-plate. A wall is a body of infinite mass and infinite radius
// (paper: "mimics a flat surface"), so it only changes the contact point and the partner's
// velocity there, not the law.
//
// Sign conventions for a contact seen from body i:
//   n       unit normal from i towards its partner,
//   delta   overlap > 0,
//   vrel    velocity of i's material point at the contact minus the partner's,
//           rotations included (v_i + ω_i × (r_i n) − v_partner(c)),
//   vn      = vrel·n = dδ/dt (approach rate).
// Every formula is written so that the partner's view (n → −n, vrel → −vrel) gives exactly
// the negated force in IEEE arithmetic: each grain can then gather its own forces from a
// full neighbour list with no atomics, Newton's third law holds bit for bit and the result
// does not depend on the thread count.
#include <cmath>

namespace drumdem {

/// A plain 3-vector of doubles. The contact kernel is scalar code the compiler schedules
/// freely; Eigen's 2-wide packets on 3-vectors cost shuffles here (measured: slower).
struct Vec3 {
    double v[3];
    Vec3() = default;
    constexpr Vec3(double a, double b, double c) : v{a, b, c} {}
    static constexpr Vec3 Zero() { return Vec3(0.0, 0.0, 0.0); }
    double x() const { return v[0]; }
    double y() const { return v[1]; }
    double z() const { return v[2]; }
    double operator[](int k) const { return v[k]; }
    double& operator[](int k) { return v[k]; }
    void setZero() { v[0] = v[1] = v[2] = 0.0; }
    double dot(const Vec3& o) const { return v[0] * o.v[0] + v[1] * o.v[1] + v[2] * o.v[2]; }
    double squaredNorm() const { return dot(*this); }
    Vec3 cross(const Vec3& o) const {
        return Vec3(v[1] * o.v[2] - v[2] * o.v[1], v[2] * o.v[0] - v[0] * o.v[2],
                    v[0] * o.v[1] - v[1] * o.v[0]);
    }
    Vec3& operator+=(const Vec3& o) { v[0] += o.v[0]; v[1] += o.v[1]; v[2] += o.v[2]; return *this; }
    Vec3& operator-=(const Vec3& o) { v[0] -= o.v[0]; v[1] -= o.v[1]; v[2] -= o.v[2]; return *this; }
    Vec3& operator*=(double a) { v[0] *= a; v[1] *= a; v[2] *= a; return *this; }
};
inline Vec3 operator+(const Vec3& a, const Vec3& b) { return Vec3(a[0] + b[0], a[1] + b[1], a[2] + b[2]); }
inline Vec3 operator-(const Vec3& a, const Vec3& b) { return Vec3(a[0] - b[0], a[1] - b[1], a[2] - b[2]); }
inline Vec3 operator-(const Vec3& a) { return Vec3(-a[0], -a[1], -a[2]); }
inline Vec3 operator*(double s, const Vec3& a) { return Vec3(s * a[0], s * a[1], s * a[2]); }
inline Vec3 operator*(const Vec3& a, double s) { return Vec3(a[0] * s, a[1] * s, a[2] * s); }
inline Vec3 operator/(const Vec3& a, double s) { return Vec3(a[0] / s, a[1] / s, a[2] / s); }

/// Constants of one pair kind (grain–grain) or one wall (SI units).
struct ContactParams {
    double kn = 4e4;              ///< normal spring k_n [N/m]
    double gammaN = 0.5;          ///< normal dashpot γ_n [kg/s] (a force per velocity, not ×m_eff)
    double gammaT = 5.0;          ///< tangential regularization γ_t [kg/s]
    double mu = 0.3;              ///< Coulomb friction coefficient μ
    double kt = 2.0 / 7.0 * 4e4;  ///< tangential spring k_t [N/m] (spring–slider law only)
};

/// Which tangential law (docs/physics.md, contact law). The paper's is the default.
enum class TangentialLaw {
    RegularizedCoulomb = 0,  ///< history-free F_t = −min(γ_t|v_t|, μF_n) v_t/|v_t|
    SpringSlider = 1,        ///< Cundall–Strack: spring k_t with history, capped at μF_n
};

/// Normal force magnitude, positive when repulsive: F_n = k_n δ + γ_n δ̇ (docs/physics.md, contact law),
/// clipped at zero when `clip` (never attractive, as in LAMMPS, MercuryDPM and YADE).
inline double normalForce(const ContactParams& p, double delta, double vn, bool clip) {
    const double fn = p.kn * delta + p.gammaN * vn;
    return (clip && fn < 0.0) ? 0.0 : fn;
}

/// Regularized Coulomb (the paper's tangential law), history-free:
/// F_t = −min(γ_t |v_t|, μ F_n) v_t/|v_t| with v_t the tangential part of vrel.
/// The Coulomb cap uses max(F_n, 0): with clipping off an attractive normal force must not
/// turn friction into propulsion.
inline Vec3 regularizedCoulomb(const ContactParams& p, const Vec3& vt, double fn) {
    const double vt2 = vt.squaredNorm();
    const double cap = p.mu * (fn > 0.0 ? fn : 0.0);
    const double viscous = p.gammaT * p.gammaT * vt2;
    if (viscous <= cap * cap) return -p.gammaT * vt;  // below the cap: viscous regime
    return (-cap / std::sqrt(vt2)) * vt;              // sliding: exactly μF_n against v_t
}

/// Explicit stability of the viscous branch of the regularized Coulomb law (docs/physics.md, time integration).
/// Below the cap, F_t = −γ_t v_t. Over one step of length dt the slip velocity of an isolated
/// contact changes by −γ_t v_t dt (1/m_i + 1/m_j + r_i²/I_i + r_j²/I_j) restricted to the
/// tangent plane; with I = 2/5 m r² each rotation adds 5/2 of its translation, so
///     v_t ← (1 − c γ_t dt / m_eff) v_t,   c = 1 + 5/2 = 7/2,
/// for two spheres (m_eff = m_i m_j/(m_i+m_j)) and for a sphere on a wall (m_eff = m_i).
/// The branch is stable while c γ_t dt/m_eff < 2 and free of sign flips while it is < 1.
constexpr double kSlipMobility = 3.5;
/// c γ_t dt / m_eff: the factor above (≥ 2 unstable, ≥ 1 sign flips).
inline double viscousSlipFactor(double gammaT, double mEff, double dt) {
    return kSlipMobility * gammaT * dt / mEff;
}
/// The largest γ_t whose viscous force stops an isolated contact's slip within one step
/// (factor exactly 1): m_eff / (c dt).
inline double slipStopGamma(double mEff, double dt) { return mEff / (kSlipMobility * dt); }
/// γ_t used by the engine when the slip cap is on: min(γ_t, m_eff/(c dt)). Below the bound
/// the paper's γ_t is returned unchanged (bit for bit), so the paper's stiffness at its
/// automatic dt is untouched; above it the viscous branch becomes the critically damped one
/// (the slip stops in one step instead of overshooting and flipping sign).
inline double cappedGammaT(double gammaT, double mEff, double dt) {
    const double g = slipStopGamma(mEff, dt);
    return gammaT < g ? gammaT : g;
}

/// Cundall–Strack spring–slider (docs/physics.md, contact law, second law; the closest stock-YADE law).
/// `xi` is the stored tangential spring elongation of this contact, as seen from body i.
/// It is first turned into the current tangent plane (keeping its length, as LAMMPS does
/// with its shear history), then stretched by v_t dt; the force −k_t ξ is capped at μF_n,
/// and at the cap the spring is shortened to match (slip). No tangential dashpot.
inline Vec3 springSlider(const ContactParams& p, const Vec3& n, const Vec3& vt, double fn,
                         double dt, Vec3& xi) {
    const double len2 = xi.squaredNorm();
    if (len2 > 0.0) {
        Vec3 proj = xi - xi.dot(n) * n;
        const double plen2 = proj.squaredNorm();
        xi = plen2 > 0.0 ? Vec3(proj * std::sqrt(len2 / plen2)) : Vec3::Zero();
    }
    xi += vt * dt;
    Vec3 ft = -p.kt * xi;
    const double cap = p.mu * (fn > 0.0 ? fn : 0.0);
    const double f2 = ft.squaredNorm();
    if (f2 > cap * cap) {
        ft *= cap / std::sqrt(f2);
        xi = ft / (-p.kt);
    }
    return ft;
}

/// Contact damping ratio ζ = γ_n / (2 sqrt(k_n m_eff)) (docs/physics.md, contact law).
inline double dampingRatio(const ContactParams& p, double mEff) {
    return p.gammaN / (2.0 * std::sqrt(p.kn * mEff));
}
/// Analytic restitution of the unclipped linear spring–dashpot: e_n = exp(−πζ/sqrt(1−ζ²)).
inline double restitutionNoClip(const ContactParams& p, double mEff) {
    const double z = dampingRatio(p, mEff);
    return std::exp(-M_PI * z / std::sqrt(1.0 - z * z));
}
/// Contact duration t_c = π / sqrt(k_n/m_eff (1 − ζ²)) (docs/physics.md, time integration).
inline double contactTime(const ContactParams& p, double mEff) {
    const double z = dampingRatio(p, mEff);
    return M_PI / std::sqrt(p.kn / mEff * (1.0 - z * z));
}

}  // namespace drumdem
