#pragma once
// Soft-sphere DEM of a rotating drum (docs/physics.md, grains to protocol): the engine behind `./drumdem run`.
//
// One time step is this ordered list (velocity Verlet, docs/physics.md, time integration):
//   1. kick      v += F/m dt/2,  ω += T/I dt/2
//   2. drift     x += v dt       (z wrapped when the drum is axially periodic)
//   3. collide   rebuild the Verlet list if a grain moved more than skin/2 since the last
//                build (grains are then re-sorted by cell, for memory locality)
//   4. interact  gravity + grain–grain contacts + analytic walls (cylinder, end plates)
//                moving at Ω ẑ × c. Each pair of the half list is evaluated once into a
//                per-pair buffer; every grain then adds its incoming pairs in a fixed
//                order: no atomics, and the same sums whatever the thread count
//   5. kick      v += F/m dt/2,  ω += T/I dt/2
//   6. drum      t += dt, drum angle += Ω dt
// Forces in step 4 use the half-step velocities, as LAMMPS' fix nve/sphere does.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "drumdem/ContactLaw.h"

namespace drumdem {

/// Grain kinds: the bidisperse mixture of docs/physics.md, grains.
enum GrainKind : std::uint8_t { Large = 0, Small = 1 };
/// Walls, in the order of SimParams::wall (their geometry: Walls.h).
enum WallId { Cylinder = 0, PlateBottom = 1, PlateTop = 2 };
/// Wall slots: entries of SimParams::wall and wall springs per grain (checkpoint `xi_wall`).
constexpr int kWalls = 3;

/// Packed per-grain copies the pair pass reads (two cache lines per grain instead of
/// eleven arrays), and the flat path's per-slot result (one 64-byte line per pair).
struct alignas(32) PosRad { double x, y, z, r; };
struct alignas(64) Motion { double vx, vy, vz, kind, wx, wy, wz, pad; };
struct alignas(64) PairResult { double fx = 0, fy = 0, fz = 0, cx = 0, cy = 0, cz = 0; };

/// Everything the engine needs; the Python config resolves its TOML into this.
struct SimParams {
    double radius = 0.16;    ///< drum radius R [m]
    double length = 0.04;    ///< drum length L [m] (the period when axially periodic)
    double omega = 0.0;      ///< drum rotation rate Ω [rad/s], counter-clockwise seen from +z
    bool cylinder = true;    ///< the cylinder wall is present
    bool plates = true;      ///< the two end plates z = 0 and z = L are present
    bool periodic = false;   ///< axially periodic along z with period L (no plates)
    /// Radius [m] of a coaxial inner cylinder turning with the drum, the grains around it
    /// (Walls.h `CylinderOutside`); 0 (default): none, and nothing about it is evaluated. It
    /// takes the cylinder's contact constants (and so the paper's history-free law only: it
    /// has no wall spring of its own for the spring–slider law).
    double coreRadius = 0.0;
    double gx = 0.0, gy = -9.81, gz = 0.0;  ///< gravity [m/s²]
    double density = 596.83;  ///< grain solid density ρ_s [kg/m³]
    ContactParams grain[3];   ///< pair kinds: 0 large–large, 1 large–small, 2 small–small
    ContactParams wall[kWalls];  ///< per wall: cylinder, plate z=0, plate z=L
    bool clip = true;         ///< normal force never attractive
    TangentialLaw tangential = TangentialLaw::RegularizedCoulomb;
    double dt = 2e-6;         ///< time step [s]
    double skin = 0.0008;     ///< Verlet skin [m]
    bool blockRotations = false;  ///< ω held at zero (validation checks)
    /// Cap the viscous tangential constant at the slip-stop value m_eff/(7/2 dt) per pair
    /// kind and per wall–grain kind (ContactLaw.h `cappedGammaT`): the viscous branch is
    /// then stable at any stiffness and dt. Leaves γ_t untouched where it is below the cap.
    bool slipCap = true;
    int threads = 1;          ///< OpenMP threads
};

/// Diagnostics of the current state.
struct Diagnostics {
    double time = 0.0;
    std::int64_t steps = 0;
    std::size_t numParticles = 0;
    double kineticEnergy = 0.0;       ///< translational + rotational [J]
    double translationalEnergy = 0.0; ///< [J]
    double rotationalEnergy = 0.0;    ///< [J]
    double elasticEnergy = 0.0;       ///< Σ ½ k_n δ² over contacts, walls included [J]
    double gravityEnergy = 0.0;       ///< Σ −m g·x [J]
    std::size_t grainContacts = 0;    ///< grain–grain contacts (each pair once)
    std::size_t wallContacts = 0;
    double maxOverlap = 0.0;          ///< largest overlap now [m]
    double maxOverlapSeen = 0.0;      ///< largest overlap since the last reset [m]
    std::size_t outside = 0;          ///< grain centres outside the drum
    std::int64_t rebuilds = 0;        ///< Verlet list builds so far
    std::size_t listEntries = 0;      ///< entries in the (full) Verlet list
    double momentum[3] = {0, 0, 0};   ///< Σ m v [kg m/s]
};

/// A read-only check of the state for the run guard (drumdem.protocol): one pass over the
/// grains, no side effect (no list rebuild, no force evaluation: the step sequence and the
/// trajectory are untouched, unlike `diagnostics()`), cheap enough for every sample.
struct Health {
    std::size_t nonFinite = 0;        ///< grains with a NaN/inf position, velocity, ω, force or torque
    std::int64_t firstNonFinite = -1; ///< id of the first of them
    std::size_t outside = 0;          ///< grain centres outside the drum (the rule of Diagnostics::outside)
    std::int64_t firstOutside = -1;   ///< id of the first of them
    double maxOverlapSeen = 0.0;      ///< largest overlap since the last reset [m], every step
};

/// What `Simulation::checkKernelAgainstLaw()` compared (tests/test_kernel_law.py).
struct KernelLawCheck {
    std::string kernelIsa;                 ///< the kernel path that ran
    std::size_t slots = 0;                 ///< slots of the half list compared
    std::size_t pairSliding[3] = {0, 0, 0};   ///< touching pairs on the Coulomb cap, per pair kind
    std::size_t pairSticking[3] = {0, 0, 0};  ///< touching pairs below it (viscous branch)
    std::size_t pairTensile = 0;           ///< touching pairs with F_n < 0 before clipping
    std::size_t wallSliding[3] = {0, 0, 0};   ///< grain–wall contacts on the cap, per wall
    std::size_t wallSticking[3] = {0, 0, 0};
    std::size_t mismatches = 0;            ///< slots and grains whose kernel result differs in a bit
    std::string firstMismatch;
};

class Simulation {
public:
    explicit Simulation(const SimParams& params);

    // --- set-up -------------------------------------------------------------------
    /// Appends grains (positions [m], radii [m], kinds, velocities [m/s]); returns first id.
    std::int64_t addParticles(const std::vector<double>& xyz, const std::vector<double>& radius,
                              const std::vector<std::uint8_t>& kind,
                              const std::vector<double>& vel = {});
    /// Random sequential insertion (docs/physics.md, protocol step 2) of grains with the given radii/kinds, in
    /// order, at random non-overlapping positions inside the drum (gap ≥ `gap` [m] to every
    /// grain and wall), seeded. Stops at the first grain that finds no place in
    /// `maxAttempts` tries; returns how many were inserted.
    std::size_t insertRandom(const std::vector<double>& radius, const std::vector<std::uint8_t>& kind,
                             std::uint64_t seed, std::size_t maxAttempts, double gap);

    const SimParams& params() const { return p_; }
    /// Replace the parameters (e.g. start the rotation, switch friction). Geometry changes
    /// force a neighbour-list rebuild.
    void setParams(const SimParams& params);

    // --- time stepping ----------------------------------------------------------------
    void step(std::int64_t n = 1);
    /// Advances by round(t/dt) steps.
    std::int64_t advance(double t);

    // --- state, in internal (cell-sorted) order; `ids()` maps to insertion order ----------
    std::size_t size() const { return r_.size(); }
    double time() const { return time_; }
    double angle() const { return angle_; }
    std::int64_t steps() const { return steps_; }

    std::vector<double> r_, m_, invM_, invI_;
    std::vector<double> x_, y_, z_, vx_, vy_, vz_, wx_, wy_, wz_, fx_, fy_, fz_, tx_, ty_, tz_;
    std::vector<std::uint8_t> kind_;
    std::vector<std::int64_t> id_;

    Diagnostics diagnostics();
    void resetMaxOverlapSeen() { maxOverlapSeen_ = 0.0; }
    /// Read-only state check (src/Health.cpp): NaN/inf, centres outside, largest overlap.
    Health health() const;
    /// Number of grain–grain contacts found by the Verlet list, as (i<j) pairs of ids: for
    /// the brute-force comparison test.
    std::vector<std::int64_t> contactPairs();

    // --- checkpoint: the whole dynamical state, enough to continue bit for bit ----------
    /// compact: with the forces current (after a step), save the state half a kick into the
    /// next step instead — velocities v + (dt/2) F/m, ω + (dt/2) T/I, exactly as that step's
    /// first half kick computes them — and no forces or torques (6 of the 18 per-grain
    /// arrays): the next step() then drifts, evaluates the forces and kicks, bit for bit as
    /// the uninterrupted run. Otherwise (or with the forces not current) the end-of-step
    /// state with its forces.
    std::map<std::string, std::vector<double>> saveState(bool compact = false) const;
    void loadState(const std::map<std::string, std::vector<double>>& state);

    /// The γ_t the force loop uses, after the slip cap: per pair kind (dd, ds, ss) and per
    /// wall (cylinder, plate z=0, plate z=L) × grain kind (large, small).
    void effectiveGammaT(double pair[3], double wall[3][2]) const;

    /// Every touching contact now, recomputed from the state with the force law: for the
    /// force-network and sticking diagnostics. Rows: id_i, id_j (−1 − wall index for a
    /// wall), F_n, F_t (3, on i), v_t (3, slip of i against its partner), sliding (0/1).
    std::vector<double> contacts();
    static constexpr int kContactColumns = 10;

    /// Test hook: evaluates the forces with the run-time SIMD kernel, then again slot by slot
    /// and grain by grain with the ContactLaw.h inlines (normalForce, regularizedCoulomb) and
    /// a plain statement of the walls, in the kernel's summation order, and compares every
    /// per-slot result and every grain's force and torque bit for bit (src/LawCheck.cpp).
    /// The paper's law only (the spring–slider path calls ContactLaw.h itself). Leaves the
    /// kernel's forces in place, as a force evaluation would.
    KernelLawCheck checkKernelAgainstLaw();

    /// The order grains are kept in memory (re-sorted at every list build). It changes only
    /// the order of the force sums, so two orders agree to round-off step by step and then
    /// drift apart as any two round-offs do; a checkpoint carries its order so a resumed
    /// run continues bit for bit. 0: cells z-major (x fastest; the order of checkpoints
    /// written before the order was recorded); 1: cells with the axial index fastest (a
    /// grain's partners in the neighbouring z layer sit a few cells away in memory instead
    /// of a whole cross-section: the default, ~10 % faster on a 38 000-grain drum).
    static constexpr int kGrainOrders = 2;
    void setGrainOrder(int order);
    int grainOrder() const { return grainOrder_; }

    /// Forces the next step to rebuild (and re-sort) first.
    void requestRebuild() { rebuildPending_ = true; }
    /// State changed from outside (positions, velocities): recompute forces before stepping.
    void invalidateForces() { forcesValid_ = false; }

private:
    void rebuild();              // sort by cell, then build the list from the new positions
    void sortByCell();
    void buildNeighbourList();   // from the reference positions x0_
    void computeForces(bool packed = false);  // packed: packPos_/packMot_ are current
    bool kickDrift(double h, bool kickFirst = true);
    template <bool Periodic, bool Slider>
    void computeForcesImpl();
    template <bool Periodic>
    void computeForcesFlat();
    void kick(double h);
    void kickGrain(std::size_t i, double h, bool rot);
    void halfKick(std::size_t i, double h, bool rot, double& vx, double& vy, double& vz, double& wx,
                  double& wy, double& wz) const;
    bool needRebuild();
    void setupGrid(const std::vector<double>& xs, const std::vector<double>& ys,
                   const std::vector<double>& zs);
    int cellOf(double x, double y, double z) const;
    std::int32_t sortKey(std::int32_t cell) const;  // a grid cell's rank in grainOrder_
    double cutoffMax() const;
    void resizeHistory();
    void permute(const std::vector<std::size_t>& order);

    // wallP[w][k] = wall w's constants for grain kind k, γ_t after the slip cap; the pair
    // kinds' capped γ_t into pairGammaT when given.
    void wallTable(ContactParams wallP[3][2], double pairGammaT[3] = nullptr) const;
    void updateKindMass();  // smallest grain mass per kind, for the slip cap
    double kindMass_[2] = {0.0, 0.0};

    SimParams p_;
    double time_ = 0.0, angle_ = 0.0;
    std::int64_t steps_ = 0, rebuilds_ = 0, nextId_ = 0;
    bool rebuildPending_ = true, forcesValid_ = false;
    bool halfKicked_ = false;  // restored from a compact checkpoint: the next step starts at its drift
    double maxOverlapSeen_ = 0.0;
    int grainOrder_ = 1;

    // Half Verlet list in CSR form: row i holds the partners j > i (slots nbrStart_[i] ..
    // nbrStart_[i+1]); inStart_/inSlot_ is its transpose (the slots naming j as partner).
    std::vector<double> x0_, y0_, z0_;
    std::vector<std::int32_t> nbrStart_, nbr_, inStart_, inSlot_;
    int maxNbr_ = 16;  // row capacity while building
    // Packed copies of what the pair pass reads of a partner (two cache lines per grain
    // instead of eleven arrays), refreshed before every force evaluation (Kernel.h).
    std::vector<PosRad> packPos_;
    std::vector<Motion> packMot_;
    void packState();
    // Per-slot results of the pair pass: the force on the row grain and n × F_t.
    std::vector<Vec3> pairF_, pairC_;               // spring–slider path
    // flat (SIMD) path: one 64-byte line per slot, so pass B reads one line per pair
    std::vector<PairResult> pairBuf_;
    std::vector<std::int32_t> rowOf_;               // the row grain of each slot
    // spring–slider history: per slot (as seen from the row grain) and per grain per wall.
    std::vector<Vec3> xi_, xiWall_;
    // cell grid over the bounding box of the reference positions
    double gx0_ = 0, gy0_ = 0, gz0_ = 0, cell_ = 1;
    int ncx_ = 1, ncy_ = 1, ncz_ = 1;
    std::vector<std::int32_t> cellStart_;
};

/// The z separation of two grains in an axially periodic drum of period L: the nearest image
/// (|dz| ≤ L/2), as every pair loop takes it.
inline double wrapPeriodic(double dz, double L, double halfL) {
    return dz > halfL ? dz - L : (dz < -halfL ? dz + L : dz);
}

/// Mass of a sphere [kg].
inline double sphereMass(double density, double radius) {
    return density * 4.0 / 3.0 * M_PI * radius * radius * radius;
}

}  // namespace drumdem
