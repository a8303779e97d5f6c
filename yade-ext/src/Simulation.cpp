#include "drumdem/Simulation.h"

#include "drumdem/Kernel.h"
#include "drumdem/Walls.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <stdexcept>

namespace drumdem {

namespace {

// Pair-kind index into SimParams::grain: 0 large–large, 1 large–small, 2 small–small.
inline int pairKind(std::uint8_t a, std::uint8_t b) { return int(a) + int(b); }

// Uniform double in [0, 1) from the top 53 bits: the same sequence on every platform
// (std::uniform_real_distribution is implementation-defined).
inline double uniform01(std::mt19937_64& rng) { return double(rng() >> 11) * 0x1.0p-53; }

void checkParams(const SimParams& p) {
    auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
    if (!(p.radius > 0)) fail("drum radius must be > 0");
    if (!(p.length > 0)) fail("drum length must be > 0");
    if (p.periodic && p.plates) fail("an axially periodic drum has no end plates");
    if (!(p.coreRadius >= 0 && p.coreRadius < p.radius)) fail("core radius must be >= 0 and < the drum radius");
    // the core shares the cylinder's wall spring, which the spring–slider law keeps per contact
    if (p.coreRadius > 0 && p.tangential == TangentialLaw::SpringSlider)
        fail("a core (core radius > 0) needs the regularized Coulomb law (it has no wall spring of its own)");
    if (!(p.dt > 0)) fail("dt must be > 0");
    if (!(p.skin >= 0)) fail("skin must be >= 0");
    if (!(p.density > 0)) fail("density must be > 0");
    if (p.threads < 1) fail("threads must be >= 1");
    for (const auto* set : {p.grain, p.wall})
        for (int k = 0; k < 3; ++k) {
            const ContactParams& c = set[k];
            if (!(c.kn > 0) || c.gammaN < 0 || c.gammaT < 0 || c.mu < 0 || c.kt < 0)
                fail("contact constants must satisfy kn > 0 and gamma_n, gamma_t, mu, kt >= 0");
        }
}

}  // namespace

Simulation::Simulation(const SimParams& params) : p_(params) { checkParams(p_); }

namespace {
bool sameContact(const ContactParams& a, const ContactParams& b) {
    return a.kn == b.kn && a.gammaN == b.gammaN && a.gammaT == b.gammaT && a.mu == b.mu && a.kt == b.kt;
}
// Everything that changes a force (threads and the time step do not).
bool sameForces(const SimParams& a, const SimParams& b) {
    for (int k = 0; k < 3; ++k)
        if (!sameContact(a.grain[k], b.grain[k]) || !sameContact(a.wall[k], b.wall[k])) return false;
    return a.radius == b.radius && a.length == b.length && a.omega == b.omega &&
           a.cylinder == b.cylinder && a.plates == b.plates && a.periodic == b.periodic &&
           a.coreRadius == b.coreRadius &&
           a.gx == b.gx && a.gy == b.gy && a.gz == b.gz && a.density == b.density && a.clip == b.clip &&
           a.tangential == b.tangential && a.blockRotations == b.blockRotations &&
           a.slipCap == b.slipCap && (!a.slipCap || a.dt == b.dt);  // the cap depends on dt
}
}  // namespace

void Simulation::setParams(const SimParams& params) {
    checkParams(params);
    const bool geometry = params.radius != p_.radius || params.length != p_.length ||
                          params.periodic != p_.periodic || params.skin != p_.skin ||
                          params.tangential != p_.tangential;
    // The cached forces were computed with the old parameters: a change that moves a
    // force makes the next step recompute them (an unchanged set, e.g. the same Ω set
    // again after a checkpoint restore, keeps them, so a resumed run stays bit-identical).
    if (!sameForces(params, p_)) forcesValid_ = false;
    if (params.density != p_.density && !r_.empty()) throw std::invalid_argument("density cannot change once grains exist");
    p_ = params;
    if (geometry) rebuildPending_ = true;
}

void Simulation::updateKindMass() {
    kindMass_[0] = kindMass_[1] = 0.0;
    for (std::size_t a = 0; a < m_.size(); ++a) {
        double& km = kindMass_[kind_[a] == Small ? 1 : 0];
        km = km == 0.0 ? m_[a] : std::min(km, m_[a]);
    }
}

void Simulation::effectiveGammaT(double pair[3], double wall[3][2]) const {
    // The bound of a pair kind is set by its lightest pair (the smallest grain mass of each
    // kind): with one radius per kind, as in the paper's bidisperse mixture, it is exact.
    const double mL = kindMass_[0], mS = kindMass_[1];
    const double meffPair[3] = {0.5 * mL, (mL > 0 && mS > 0) ? mL * mS / (mL + mS) : 0.0, 0.5 * mS};
    for (int k = 0; k < 3; ++k) {
        const double g = p_.grain[k].gammaT;
        pair[k] = (p_.slipCap && meffPair[k] > 0.0) ? cappedGammaT(g, meffPair[k], p_.dt) : g;
    }
    for (int w = 0; w < kWalls; ++w)
        for (int k = 0; k < 2; ++k) {
            const double g = p_.wall[w].gammaT;
            wall[w][k] = (p_.slipCap && kindMass_[k] > 0.0) ? cappedGammaT(g, kindMass_[k], p_.dt) : g;
        }
}

double Simulation::cutoffMax() const {
    const double rmax = r_.empty() ? 0.0 : *std::max_element(r_.begin(), r_.end());
    return 2.0 * rmax + p_.skin;
}

std::int64_t Simulation::addParticles(const std::vector<double>& xyz, const std::vector<double>& radius,
                                      const std::vector<std::uint8_t>& kind,
                                      const std::vector<double>& vel) {
    const std::size_t n = radius.size();
    if (xyz.size() != 3 * n || kind.size() != n || (!vel.empty() && vel.size() != 3 * n))
        throw std::invalid_argument("addParticles: array sizes do not match");
    const std::int64_t first = nextId_;
    for (std::size_t a = 0; a < n; ++a) {
        if (!(radius[a] > 0)) throw std::invalid_argument("addParticles: radius must be > 0");
        if (kind[a] > Small) throw std::invalid_argument("addParticles: kind must be 0 or 1");
        const double m = sphereMass(p_.density, radius[a]);
        r_.push_back(radius[a]);
        m_.push_back(m);
        invM_.push_back(1.0 / m);
        invI_.push_back(1.0 / (0.4 * m * radius[a] * radius[a]));
        x_.push_back(xyz[3 * a]);
        y_.push_back(xyz[3 * a + 1]);
        z_.push_back(xyz[3 * a + 2]);
        vx_.push_back(vel.empty() ? 0.0 : vel[3 * a]);
        vy_.push_back(vel.empty() ? 0.0 : vel[3 * a + 1]);
        vz_.push_back(vel.empty() ? 0.0 : vel[3 * a + 2]);
        for (auto* v : {&wx_, &wy_, &wz_, &fx_, &fy_, &fz_, &tx_, &ty_, &tz_}) v->push_back(0.0);
        kind_.push_back(kind[a]);
        id_.push_back(nextId_++);
        for (int w = 0; w < kWalls; ++w) xiWall_.push_back(Vec3::Zero());
    }
    updateKindMass();
    rebuildPending_ = true;
    forcesValid_ = false;
    return first;
}

std::size_t Simulation::insertRandom(const std::vector<double>& radius,
                                     const std::vector<std::uint8_t>& kind, std::uint64_t seed,
                                     std::size_t maxAttempts, double gap) {
    if (kind.size() != radius.size()) throw std::invalid_argument("insertRandom: sizes differ");
    if (radius.empty()) return 0;
    const double rmax = std::max(*std::max_element(radius.begin(), radius.end()),
                                 r_.empty() ? 0.0 : *std::max_element(r_.begin(), r_.end()));
    // A hash grid of cell 2 rmax + gap over the drum's bounding box: a candidate can only
    // overlap grains in its own and the 26 neighbouring cells.
    const double R = p_.radius, L = p_.length;
    const double c = 2.0 * rmax + gap;
    const int nx = std::max(1, int(2.0 * R / c)), nz = std::max(1, int(L / c));
    const double cx = 2.0 * R / nx, cz = L / nz;
    std::vector<std::vector<std::int32_t>> grid(std::size_t(nx) * nx * nz);
    auto cellIndex = [&](double x, double y, double z, int& ix, int& iy, int& iz) {
        ix = std::clamp(int((x + R) / cx), 0, nx - 1);
        iy = std::clamp(int((y + R) / cx), 0, nx - 1);
        iz = std::clamp(int(z / cz), 0, nz - 1);
        return (std::size_t(iz) * nx + iy) * nx + ix;
    };
    int ix, iy, iz;
    for (std::size_t a = 0; a < size(); ++a) grid[cellIndex(x_[a], y_[a], z_[a], ix, iy, iz)].push_back(a);

    std::mt19937_64 rng(seed);
    std::vector<double> xyz;
    std::vector<double> placedR;
    std::vector<std::uint8_t> placedK;
    std::vector<double> px, py, pz;  // existing + placed, for the overlap test
    px = x_; py = y_; pz = z_;
    std::vector<double> pr = r_;
    const double halfL = 0.5 * L;
    std::size_t placed = 0;
    for (std::size_t a = 0; a < radius.size(); ++a) {
        const double ri = radius[a];
        const double rhoMax = R - ri - gap;
        const double zLo = p_.periodic ? 0.0 : ri + gap, zHi = p_.periodic ? L : L - ri - gap;
        if (rhoMax <= 0 || zHi <= zLo) break;
        bool ok = false;
        double x = 0, y = 0, z = 0;
        for (std::size_t attempt = 0; attempt < maxAttempts && !ok; ++attempt) {
            // uniform in the disc of radius rhoMax, uniform in z
            const double rho = rhoMax * std::sqrt(uniform01(rng));
            const double th = 2.0 * M_PI * uniform01(rng);
            x = rho * std::cos(th);
            y = rho * std::sin(th);
            z = zLo + (zHi - zLo) * uniform01(rng);
            cellIndex(x, y, z, ix, iy, iz);
            ok = true;
            for (int dz = -1; dz <= 1 && ok; ++dz) {
                int kz = iz + dz;
                if (p_.periodic) kz = (kz + nz) % nz;
                else if (kz < 0 || kz >= nz) continue;
                for (int dy = -1; dy <= 1 && ok; ++dy) {
                    const int ky = iy + dy;
                    if (ky < 0 || ky >= nx) continue;
                    for (int dx = -1; dx <= 1 && ok; ++dx) {
                        const int kx = ix + dx;
                        if (kx < 0 || kx >= nx) continue;
                        for (std::int32_t b : grid[(std::size_t(kz) * nx + ky) * nx + kx]) {
                            double ddz = pz[b] - z;
                            if (p_.periodic) ddz = wrapPeriodic(ddz, L, halfL);
                            const double ddx = px[b] - x, ddy = py[b] - y;
                            const double lim = pr[b] + ri + gap;
                            if (ddx * ddx + ddy * ddy + ddz * ddz < lim * lim) { ok = false; break; }
                        }
                    }
                }
            }
        }
        if (!ok) break;
        const std::int32_t b = std::int32_t(px.size());
        px.push_back(x); py.push_back(y); pz.push_back(z); pr.push_back(ri);
        grid[cellIndex(x, y, z, ix, iy, iz)].push_back(b);
        xyz.insert(xyz.end(), {x, y, z});
        placedR.push_back(ri);
        placedK.push_back(kind[a]);
        ++placed;
    }
    if (placed) addParticles(xyz, placedR, placedK);
    return placed;
}

// ------------------------------------------------------------------------------------
// Neighbour search: cell grid over the bounding box of the reference positions, cell edge
// ≥ the largest cutoff 2 r_max + skin, so a Verlet pair is always in adjacent cells.

void Simulation::setupGrid(const std::vector<double>& xs, const std::vector<double>& ys,
                           const std::vector<double>& zs) {
    const std::size_t n = xs.size();
    cell_ = std::max(cutoffMax(), 1e-12);
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    if (n) {
        lo[0] = hi[0] = xs[0]; lo[1] = hi[1] = ys[0]; lo[2] = hi[2] = zs[0];
        for (std::size_t i = 1; i < n; ++i) {
            lo[0] = std::min(lo[0], xs[i]); hi[0] = std::max(hi[0], xs[i]);
            lo[1] = std::min(lo[1], ys[i]); hi[1] = std::max(hi[1], ys[i]);
            lo[2] = std::min(lo[2], zs[i]); hi[2] = std::max(hi[2], zs[i]);
        }
    }
    // Escaped grains must not blow the grid up: coarsen until cells ≤ 8N + 4096.
    double c = cell_;
    auto count = [&](double cc, int k) { return std::max(1, int((hi[k] - lo[k]) / cc) + 1); };
    for (;;) {
        ncx_ = count(c, 0);
        ncy_ = count(c, 1);
        ncz_ = p_.periodic ? std::max(1, int(p_.length / c)) : count(c, 2);
        if (double(ncx_) * ncy_ * ncz_ <= 8.0 * n + 4096.0) break;
        c *= 1.5;
    }
    cell_ = c;
    gx0_ = lo[0]; gy0_ = lo[1];
    gz0_ = p_.periodic ? 0.0 : lo[2];
}

int Simulation::cellOf(double x, double y, double z) const {
    const int cx = std::clamp(int((x - gx0_) / cell_), 0, ncx_ - 1);
    const int cy = std::clamp(int((y - gy0_) / cell_), 0, ncy_ - 1);
    const double cz_len = p_.periodic ? p_.length / ncz_ : cell_;
    const int cz = std::clamp(int((z - gz0_) / cz_len), 0, ncz_ - 1);
    return (cz * ncy_ + cy) * ncx_ + cx;
}

std::int32_t Simulation::sortKey(std::int32_t c) const {
    if (grainOrder_ == 0) return c;
    const int cx = c % ncx_, cy = (c / ncx_) % ncy_, cz = c / (ncx_ * ncy_);
    return (cy * ncx_ + cx) * ncz_ + cz;
}

void Simulation::setGrainOrder(int order) {
    if (order < 0 || order >= kGrainOrders)
        throw std::invalid_argument("grain order " + std::to_string(order) + " is not 0 or 1");
    if (order != grainOrder_) { grainOrder_ = order; rebuildPending_ = true; }
}

void Simulation::permute(const std::vector<std::size_t>& order) {
    const std::size_t n = order.size();
    auto apply = [&](auto& v) {
        using V = std::decay_t<decltype(v)>;
        V out(v.size());
#pragma omp parallel for schedule(static) num_threads(p_.threads)
        for (std::size_t a = 0; a < n; ++a) out[a] = v[order[a]];
        v.swap(out);
    };
    for (auto* v : {&r_, &m_, &invM_, &invI_, &x_, &y_, &z_, &vx_, &vy_, &vz_, &wx_, &wy_, &wz_,
                    &fx_, &fy_, &fz_, &tx_, &ty_, &tz_})
        apply(*v);
    apply(kind_);
    apply(id_);
    std::vector<Vec3> xw(xiWall_.size());
    for (std::size_t a = 0; a < order.size(); ++a)
        for (int w = 0; w < kWalls; ++w) xw[kWalls * a + w] = xiWall_[kWalls * order[a] + w];
    xiWall_.swap(xw);
}

void Simulation::sortByCell() {
    const std::size_t n = size();
    setupGrid(x_, y_, z_);
    const std::size_t ncell = std::size_t(ncx_) * ncy_ * ncz_;
    std::vector<std::int32_t> cellOfP(n);
    std::vector<std::size_t> counts(ncell + 1, 0);
    for (std::size_t i = 0; i < n; ++i) {
        cellOfP[i] = sortKey(cellOf(x_[i], y_[i], z_[i]));
        ++counts[cellOfP[i] + 1];
    }
    std::partial_sum(counts.begin(), counts.end(), counts.begin());
    std::vector<std::size_t> order(n);
    for (std::size_t i = 0; i < n; ++i) order[counts[cellOfP[i]]++] = i;  // stable
    permute(order);
}

void Simulation::buildNeighbourList() {
    const std::size_t n = size();
    setupGrid(x0_, y0_, z0_);
    const std::size_t ncell = std::size_t(ncx_) * ncy_ * ncz_;
    // counting sort of particle indices by cell (identity right after sortByCell)
    std::vector<std::int32_t> cellOfP(n), members(n);
    cellStart_.assign(ncell + 1, 0);
    for (std::size_t i = 0; i < n; ++i) {
        cellOfP[i] = cellOf(x0_[i], y0_[i], z0_[i]);
        ++cellStart_[cellOfP[i] + 1];
    }
    std::partial_sum(cellStart_.begin(), cellStart_.end(), cellStart_.begin());
    {
        std::vector<std::int32_t> fill(cellStart_.begin(), cellStart_.end() - 1);
        for (std::size_t i = 0; i < n; ++i) members[fill[cellOfP[i]]++] = std::int32_t(i);
    }
    const bool periodic = p_.periodic;
    const double L = p_.length, halfL = 0.5 * L, skin = p_.skin;
    // z offsets to scan: with fewer than 3 cells along a periodic axis, visit each once.
    std::vector<int> zoff = {-1, 0, 1};
    if (periodic && ncz_ == 1) zoff = {0};
    if (periodic && ncz_ == 2) zoff = {0, 1};
    std::vector<std::int32_t> rows, counts(n, 0);
    for (;;) {
        const int stride = maxNbr_;
        rows.resize(n * std::size_t(stride));  // every used entry is written below
        int overflow = 0;
#pragma omp parallel for schedule(static) num_threads(p_.threads) reduction(max : overflow)
        for (std::size_t i = 0; i < n; ++i) {
            const int c = cellOfP[i];
            const int cx = c % ncx_, cy = (c / ncx_) % ncy_, cz = c / (ncx_ * ncy_);
            int count = 0;
            for (int dz : zoff) {
                int kz = cz + dz;
                if (periodic) kz = (kz + ncz_) % ncz_;
                else if (kz < 0 || kz >= ncz_) continue;
                for (int dy = -1; dy <= 1; ++dy) {
                    const int ky = cy + dy;
                    if (ky < 0 || ky >= ncy_) continue;
                    for (int dx = -1; dx <= 1; ++dx) {
                        const int kx = cx + dx;
                        if (kx < 0 || kx >= ncx_) continue;
                        const int k = (kz * ncy_ + ky) * ncx_ + kx;
                        for (std::int32_t s = cellStart_[k]; s < cellStart_[k + 1]; ++s) {
                            const std::int32_t j = members[s];
                            if (std::size_t(j) <= i) continue;  // half list: each pair once
                            double ddz = z0_[j] - z0_[i];
                            if (periodic) ddz = wrapPeriodic(ddz, L, halfL);
                            const double ddx = x0_[j] - x0_[i], ddy = y0_[j] - y0_[i];
                            const double lim = r_[i] + r_[j] + skin;
                            if (ddx * ddx + ddy * ddy + ddz * ddz < lim * lim) {
                                if (count < stride) rows[i * stride + count] = j;
                                ++count;
                            }
                        }
                    }
                }
            }
            // partners in index order: the pair pass then walks memory forwards
            std::sort(&rows[i * stride], &rows[i * stride] + std::min(count, stride));
            counts[i] = count;
            overflow = std::max(overflow, count);
        }
        if (overflow <= maxNbr_) break;
        maxNbr_ = overflow + 4;
    }
    // compact into CSR, then the transpose (incoming slots, in row order: deterministic)
    nbrStart_.assign(n + 1, 0);
    for (std::size_t i = 0; i < n; ++i) nbrStart_[i + 1] = nbrStart_[i] + counts[i];
    nbr_.resize(nbrStart_[n]);
    inStart_.assign(n + 1, 0);
    for (std::size_t i = 0; i < n; ++i)
        for (int k = 0; k < counts[i]; ++k) {
            nbr_[nbrStart_[i] + k] = rows[i * maxNbr_ + k];
            ++inStart_[rows[i * maxNbr_ + k] + 1];
        }
    std::partial_sum(inStart_.begin(), inStart_.end(), inStart_.begin());
    inSlot_.resize(nbr_.size());
    {
        std::vector<std::int32_t> fill(inStart_.begin(), inStart_.end() - 1);
        for (std::size_t s = 0; s < nbr_.size(); ++s) {
            // slot s belongs to the row i with nbrStart_[i] <= s < nbrStart_[i+1]
            inSlot_[fill[nbr_[s]]++] = std::int32_t(s);
        }
    }
    rowOf_.resize(nbr_.size());
    for (std::size_t i = 0; i < n; ++i)
        for (std::int32_t s = nbrStart_[i]; s < nbrStart_[i + 1]; ++s) rowOf_[s] = std::int32_t(i);
    if (p_.tangential == TangentialLaw::SpringSlider) {
        pairF_.assign(nbr_.size(), Vec3::Zero());
        pairC_.assign(nbr_.size(), Vec3::Zero());
    } else {
        pairBuf_.resize(nbr_.size());  // pass A writes every slot before pass B reads it
    }
    ++rebuilds_;
}

void Simulation::rebuild() {
    const bool history = p_.tangential == TangentialLaw::SpringSlider;
    // Spring–slider history survives the re-sort: remember it by (grain id, partner id).
    std::vector<std::int64_t> oldId, oldNbrId;
    std::vector<std::int32_t> oldStart;
    std::vector<Vec3> oldXi;
    if (history && nbrStart_.size() == size() + 1 && xi_.size() == nbr_.size()) {
        oldId = id_;
        oldStart = nbrStart_;
        oldNbrId.resize(nbr_.size());
        for (std::size_t s = 0; s < nbr_.size(); ++s) oldNbrId[s] = oldId[nbr_[s]];
        oldXi = xi_;
    }
    sortByCell();
    x0_ = x_; y0_ = y_; z0_ = z_;
    buildNeighbourList();
    if (history) {
        xi_.assign(nbr_.size(), Vec3::Zero());
        if (!oldId.empty()) {
            std::vector<std::int32_t> oldIndexOfId(nextId_, -1);
            for (std::size_t a = 0; a < oldId.size(); ++a) oldIndexOfId[oldId[a]] = std::int32_t(a);
            auto find = [&](std::int32_t row, std::int64_t partner, Vec3& out) {
                if (row < 0) return false;
                for (std::int32_t q = oldStart[row]; q < oldStart[row + 1]; ++q)
                    if (oldNbrId[q] == partner) { out = oldXi[q]; return true; }
                return false;
            };
            const std::size_t n = size();
#pragma omp parallel for schedule(static) num_threads(p_.threads)
            for (std::size_t i = 0; i < n; ++i) {
                for (std::int32_t s = nbrStart_[i]; s < nbrStart_[i + 1]; ++s) {
                    const std::int32_t j = nbr_[s];
                    Vec3 v;
                    if (find(oldIndexOfId[id_[i]], id_[j], v)) xi_[s] = v;
                    else if (find(oldIndexOfId[id_[j]], id_[i], v)) xi_[s] = -v;  // seen from j
                }
            }
        }
    } else {
        xi_.clear();
    }
    rebuildPending_ = false;
}

bool Simulation::needRebuild() {
    if (rebuildPending_ || x0_.size() != size()) return true;
    const std::size_t n = size();
    double worst = 0.0;
#pragma omp parallel for schedule(static) num_threads(p_.threads) reduction(max : worst)
    for (std::size_t i = 0; i < n; ++i) {
        const double dx = x_[i] - x0_[i], dy = y_[i] - y0_[i], dz = z_[i] - z0_[i];
        worst = std::max(worst, dx * dx + dy * dy + dz * dz);
    }
    const double half = 0.5 * p_.skin;
    return worst >= half * half;
}

// ------------------------------------------------------------------------------------
// Forces (docs/physics.md, contact law; docs/physics.md, walls). Each grain gathers its own contacts from the full list.


void Simulation::wallTable(ContactParams wallP[3][2], double pairGammaT[3]) const {
    double pair[3], wall[3][2];
    effectiveGammaT(pair, wall);
    for (int w = 0; w < kWalls; ++w)
        for (int k = 0; k < 2; ++k) {
            wallP[w][k] = p_.wall[w];
            wallP[w][k].gammaT = wall[w][k];
        }
    if (pairGammaT)
        for (int k = 0; k < 3; ++k) pairGammaT[k] = pair[k];
}

void Simulation::packState() {
    const std::size_t n = size();
    packPos_.resize(n);
    packMot_.resize(n);
#pragma omp parallel for schedule(static) num_threads(p_.threads)
    for (std::size_t i = 0; i < n; ++i) {
        packPos_[i] = PosRad{x_[i], y_[i], z_[i], r_[i]};
        packMot_[i] = Motion{vx_[i], vy_[i], vz_[i], double(kind_[i]), wx_[i], wy_[i], wz_[i], 0.0};
    }
}

void Simulation::computeForces(bool packed) {
    if (!packed) packState();
    const bool slider = p_.tangential == TangentialLaw::SpringSlider;
    if (slider) p_.periodic ? computeForcesImpl<true, true>() : computeForcesImpl<false, true>();
    else p_.periodic ? computeForcesFlat<true>() : computeForcesFlat<false>();
}

// The paper's (history-free) law, written for SIMD: the kernel (src/ForcesFlat.inc) is
// compiled once per ISA and the fastest one this CPU runs is called (Kernel.h).
template <bool Periodic>
void Simulation::computeForcesFlat() {
    kernel::FlatArgs a;
    a.n = size();
    a.nslot = nbr_.size();
    a.threads = p_.threads;
    a.periodic = Periodic;
    a.clip = p_.clip;
    a.L = p_.length;
    a.halfL = 0.5 * a.L;
    a.gx = p_.gx; a.gy = p_.gy; a.gz = p_.gz;
    ContactParams wallP[3][2];
    wallTable(wallP, a.GT);
    for (int k = 0; k < 3; ++k) {
        a.KN[k] = p_.grain[k].kn; a.GN[k] = p_.grain[k].gammaN; a.MU[k] = p_.grain[k].mu;
    }
    const walls::WallList wl = walls::wallsOf(p_);
    a.params = &p_;
    a.walls = &wl;
    a.wallP = wallP;
    a.P = packPos_.data();
    a.M = packMot_.data();
    a.ROW = rowOf_.data();
    a.NBR = nbr_.data();
    a.START = nbrStart_.data();
    a.INSTART = inStart_.data();
    a.INSLOT = inSlot_.data();
    a.MASS = m_.data();
    a.PR = pairBuf_.data();
    a.FX = fx_.data(); a.FY = fy_.data(); a.FZ = fz_.data();
    a.TX = tx_.data(); a.TY = ty_.data(); a.TZ = tz_.data();
    kernel::flatKernel()(a);
    maxOverlapSeen_ = std::max({maxOverlapSeen_, a.worstWalls, a.worstPairs});
}

// The hot loop. Everything it reads is copied to locals or read through restrict pointers
// so the compiler need not reload parameters after every force store; the two run-time
// switches that change the loop body (axial periodicity, tangential law) are template
// parameters.
template <bool Periodic, bool Slider>
void Simulation::computeForcesImpl() {
    const std::size_t n = size();
    const bool clip = p_.clip;
    const double L = p_.length, halfL = 0.5 * L, dt = p_.dt;
    const double gx = p_.gx, gy = p_.gy, gz = p_.gz;
    const ContactParams grainP[3] = {p_.grain[0], p_.grain[1], p_.grain[2]};
    ContactParams wallP[3][2];
    wallTable(wallP);
    const walls::WallList wl = walls::wallsOf(p_);
    const PosRad* __restrict P = packPos_.data();
    const Motion* __restrict M = packMot_.data();
    const double* __restrict MASS = m_.data();
    const std::int32_t* __restrict START = nbrStart_.data();
    const std::int32_t* __restrict NBR = nbr_.data();
    const std::int32_t* __restrict INSTART = inStart_.data();
    const std::int32_t* __restrict INSLOT = inSlot_.data();
    Vec3* __restrict PF = pairF_.data();
    Vec3* __restrict PC = pairC_.data();
    double* __restrict FX = fx_.data();
    double* __restrict FY = fy_.data();
    double* __restrict FZ = fz_.data();
    double* __restrict TX = tx_.data();
    double* __restrict TY = ty_.data();
    double* __restrict TZ = tz_.data();
    Vec3* __restrict XI = Slider ? xi_.data() : nullptr;
    Vec3* __restrict XIW = Slider ? xiWall_.data() : nullptr;
    double worst = 0.0;
#pragma omp parallel num_threads(p_.threads) reduction(max : worst)
    {
    // Pass 1: every pair of row i (partners j > i) once, its force stored per slot and
    // added to i; then i's walls.
#pragma omp for schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3 pi(P[i].x, P[i].y, P[i].z);
        const Vec3 vi(M[i].vx, M[i].vy, M[i].vz);
        const Vec3 wi(M[i].wx, M[i].wy, M[i].wz);
        const double ri = P[i].r, mi = MASS[i];
        const int ki = int(M[i].kind);
        Vec3 f(mi * gx, mi * gy, mi * gz);
        Vec3 t = Vec3::Zero();
        double deepest = 0.0;
        const std::int32_t end = START[i + 1];
        for (std::int32_t s = START[i]; s < end; ++s) {
            const std::int32_t j = NBR[s];
            const PosRad& pj = P[j];
            double dz = pj.z - pi.z();
            if constexpr (Periodic) dz = wrapPeriodic(dz, L, halfL);
            const double dx = pj.x - pi.x(), dy = pj.y - pi.y();
            const double d2 = dx * dx + dy * dy + dz * dz;
            const double rj = pj.r, rs = ri + rj;
            if (d2 >= rs * rs) {
                PF[s].setZero();
                PC[s].setZero();
                if constexpr (Slider) XI[s].setZero();  // contact lost: history reset
                continue;
            }
            const double dist = std::sqrt(d2);
            const double inv = 1.0 / dist;
            const Vec3 nrm(dx * inv, dy * inv, dz * inv);
            const double delta = rs - dist;
            const Motion& mj = M[j];
            const Vec3 vj(mj.vx, mj.vy, mj.vz);
            const Vec3 wj(mj.wx, mj.wy, mj.wz);
            // contact-point velocities: v_i + ω_i × (r_i n) and v_j + ω_j × (−r_j n)
            const Vec3 vrel = (vi - vj) + (ri * wi + rj * wj).cross(nrm);
            const double vn = vrel.dot(nrm);
            const ContactParams& cp = grainP[ki + int(mj.kind)];
            const double fn = normalForce(cp, delta, vn, clip);
            const Vec3 vt = vrel - vn * nrm;
            Vec3 ft;
            if constexpr (Slider) ft = springSlider(cp, nrm, vt, fn, dt, XI[s]);
            else ft = regularizedCoulomb(cp, vt, fn);
            const Vec3 fi = -fn * nrm + ft;  // on i; −fi on j
            const Vec3 c = nrm.cross(ft);     // torques: r_i c on i, r_j c on j
            PF[s] = fi;
            PC[s] = c;
            f += fi;
            t += ri * c;
            deepest = std::max(deepest, delta);
        }
        walls::wallForces<Slider>(p_, wl, wallP, ki, pi, vi, wi, ri, Slider ? &XIW[kWalls * i] : nullptr, f, t, deepest);
        FX[i] = f.x(); FY[i] = f.y(); FZ[i] = f.z();
        TX[i] = t.x(); TY[i] = t.y(); TZ[i] = t.z();
        worst = std::max(worst, deepest);
    }
    // Pass 2: each grain adds the pairs that name it as partner, in slot order.
#pragma omp for schedule(static)
    for (std::size_t j = 0; j < n; ++j) {
        const std::int32_t end = INSTART[j + 1];
        if (INSTART[j] == end) continue;
        Vec3 f = Vec3::Zero(), c = Vec3::Zero();
        for (std::int32_t q = INSTART[j]; q < end; ++q) {
            const std::int32_t s = INSLOT[q];
            f += PF[s];
            c += PC[s];
        }
        const double rj = P[j].r;
        FX[j] -= f.x(); FY[j] -= f.y(); FZ[j] -= f.z();
        TX[j] += rj * c.x(); TY[j] += rj * c.y(); TZ[j] += rj * c.z();
    }
    }
    maxOverlapSeen_ = std::max(maxOverlapSeen_, worst);
}

// Grain i's half kick (steps 1 and 5) applied to (v, ω): v += F/m h, ω += T/I h (ω held at
// 0 if blocked). One expression for the step and for a compact checkpoint, which must give
// the next step's first half kick bit for bit.
inline void Simulation::halfKick(std::size_t i, double h, bool rot, double& vx, double& vy, double& vz,
                                 double& wx, double& wy, double& wz) const {
    const double a = h * invM_[i];
    vx += a * fx_[i]; vy += a * fy_[i]; vz += a * fz_[i];
    if (rot) {
        const double b = h * invI_[i];
        wx += b * tx_[i]; wy += b * ty_[i]; wz += b * tz_[i];
    } else {
        wx = wy = wz = 0.0;
    }
}

inline void Simulation::kickGrain(std::size_t i, double h, bool rot) {
    halfKick(i, h, rot, vx_[i], vy_[i], vz_[i], wx_[i], wy_[i], wz_[i]);
}

void Simulation::kick(double h) {
    const std::size_t n = size();
    const bool rot = !p_.blockRotations;
#pragma omp parallel for schedule(static) num_threads(p_.threads)
    for (std::size_t i = 0; i < n; ++i) {
        kickGrain(i, h, rot);
    }
}

void Simulation::step(std::int64_t nsteps) {
    const double dt = p_.dt;
    bool packed = false;
    // a compact checkpoint holds the velocities after the next step's first half kick
    // (saveState): that step starts at its drift
    bool kickFirst = !halfKicked_;
    if (halfKicked_) {
        if (nsteps <= 0) return;
        halfKicked_ = false;
        forcesValid_ = true;  // the loop's first force pass gives the current forces
    } else if (!forcesValid_) {
        if (needRebuild()) rebuild();
        computeForces();
        forcesValid_ = true;
    }
    for (std::int64_t s = 0; s < nsteps; ++s) {
        const bool due = kickDrift(0.5 * dt, kickFirst);
        kickFirst = true;
        if (due) rebuild();
        else packed = true;
        computeForces(packed);
        packed = false;
        kick(0.5 * dt);
        time_ += dt;
        angle_ += p_.omega * dt;
        ++steps_;
    }
}

// Steps 1–2 fused in one pass: kick, drift, wrap, refresh the packed copies and find the
// largest displacement since the last list build. Returns whether a rebuild is due.
bool Simulation::kickDrift(double h, bool kickFirst) {
    const std::size_t n = size();
    const double dt = p_.dt, L = p_.length;
    const bool periodic = p_.periodic, rot = !p_.blockRotations;
    packPos_.resize(n);
    packMot_.resize(n);
    double worst = 0.0;
#pragma omp parallel for schedule(static) num_threads(p_.threads) reduction(max : worst)
    for (std::size_t i = 0; i < n; ++i) {
        if (kickFirst) kickGrain(i, h, rot);
        x_[i] += dt * vx_[i];
        y_[i] += dt * vy_[i];
        z_[i] += dt * vz_[i];
        if (periodic && (z_[i] < 0.0 || z_[i] >= L)) z_[i] -= L * std::floor(z_[i] / L);
        packPos_[i] = PosRad{x_[i], y_[i], z_[i], r_[i]};
        packMot_[i] = Motion{vx_[i], vy_[i], vz_[i], double(kind_[i]), wx_[i], wy_[i], wz_[i], 0.0};
        const double dx = x_[i] - x0_[i], dy = y_[i] - y0_[i], dz = z_[i] - z0_[i];
        worst = std::max(worst, dx * dx + dy * dy + dz * dz);
    }
    const double half = 0.5 * p_.skin;
    return rebuildPending_ || x0_.size() != n || worst >= half * half;
}

std::int64_t Simulation::advance(double t) {
    const std::int64_t n = std::llround(t / p_.dt);
    if (n > 0) step(n);
    return n;
}

// ------------------------------------------------------------------------------------
// Diagnostics. Sums are taken in fixed blocks and added in block order, so they do not
// depend on the thread count either (the settling criterion reads them).

Diagnostics Simulation::diagnostics() {
    if (needRebuild()) { rebuild(); forcesValid_ = false; }
    if (!forcesValid_) { computeForces(); forcesValid_ = true; }
    Diagnostics d;
    const std::size_t n = size();
    d.time = time_;
    d.steps = steps_;
    d.numParticles = n;
    d.rebuilds = rebuilds_;
    d.listEntries = nbr_.size();
    d.maxOverlapSeen = maxOverlapSeen_;
    const double L = p_.length, halfL = 0.5 * L;
    const walls::WallList wl = walls::wallsOf(p_);
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3 pi(x_[i], y_[i], z_[i]);
        const double v2 = vx_[i] * vx_[i] + vy_[i] * vy_[i] + vz_[i] * vz_[i];
        const double w2 = wx_[i] * wx_[i] + wy_[i] * wy_[i] + wz_[i] * wz_[i];
        d.translationalEnergy += 0.5 * m_[i] * v2;
        d.rotationalEnergy += 0.5 * w2 / invI_[i];
        d.gravityEnergy -= m_[i] * (p_.gx * x_[i] + p_.gy * y_[i] + p_.gz * z_[i]);
        d.momentum[0] += m_[i] * vx_[i];
        d.momentum[1] += m_[i] * vy_[i];
        d.momentum[2] += m_[i] * vz_[i];
        if (walls::outsideAny(wl, pi)) ++d.outside;
        for (std::int32_t s = nbrStart_[i]; s < nbrStart_[i + 1]; ++s) {
            const std::int32_t j = nbr_[s];
            double dz = z_[j] - z_[i];
            if (p_.periodic) dz = wrapPeriodic(dz, L, halfL);
            const double dx = x_[j] - x_[i], dy = y_[j] - y_[i];
            const double rs = r_[i] + r_[j];
            const double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < rs * rs) {
                const double delta = rs - std::sqrt(d2);
                d.elasticEnergy += 0.5 * p_.grain[pairKind(kind_[i], kind_[j])].kn * delta * delta;
                d.maxOverlap = std::max(d.maxOverlap, delta);
                ++d.grainContacts;
            }
        }
        for (const walls::Wall& w : wl) {
            Vec3 nrm;
            double delta;
            if (!w.touches(pi, r_[i], nrm, delta)) continue;
            d.elasticEnergy += 0.5 * p_.wall[w.index].kn * delta * delta;
            d.maxOverlap = std::max(d.maxOverlap, delta);
            ++d.wallContacts;
        }
    }
    d.kineticEnergy = d.translationalEnergy + d.rotationalEnergy;
    return d;
}

std::vector<std::int64_t> Simulation::contactPairs() {
    if (needRebuild()) { rebuild(); forcesValid_ = false; }
    std::vector<std::int64_t> out;
    const double L = p_.length, halfL = 0.5 * L;
    for (std::size_t i = 0; i < size(); ++i)
        for (std::int32_t s = nbrStart_[i]; s < nbrStart_[i + 1]; ++s) {
            const std::int32_t j = nbr_[s];
            double dz = z_[j] - z_[i];
            if (p_.periodic) dz = wrapPeriodic(dz, L, halfL);
            const double dx = x_[j] - x_[i], dy = y_[j] - y_[i];
            const double rs = r_[i] + r_[j];
            if (dx * dx + dy * dy + dz * dz < rs * rs) {
                out.push_back(std::min(id_[i], id_[j]));
                out.push_back(std::max(id_[i], id_[j]));
            }
        }
    return out;
}

std::vector<double> Simulation::contacts() {
    if (needRebuild()) { rebuild(); forcesValid_ = false; }
    std::vector<double> out;
    const bool slider = p_.tangential == TangentialLaw::SpringSlider;
    double gtPair[3];
    ContactParams wallP[3][2];
    wallTable(wallP, gtPair);
    const double L = p_.length, halfL = 0.5 * L, W = p_.omega;
    const walls::WallList wl = walls::wallsOf(p_);
    auto emit = [&](double a, double b, double fn, const Vec3& ft, const Vec3& vt, bool sliding) {
        out.insert(out.end(), {a, b, fn, ft[0], ft[1], ft[2], vt[0], vt[1], vt[2], sliding ? 1.0 : 0.0});
    };
    auto law = [&](ContactParams cp, const Vec3& nrm, const Vec3& vrel, double delta, const Vec3* xi,
                   double& fn, Vec3& vt, Vec3& ft) {
        const double vn = vrel.dot(nrm);
        fn = normalForce(cp, delta, vn, p_.clip);
        vt = vrel - vn * nrm;
        const double cap = cp.mu * (fn > 0.0 ? fn : 0.0);
        if (slider) {
            ft = xi ? Vec3(-cp.kt * (*xi)) : Vec3::Zero();
            return ft.squaredNorm() >= cap * cap * (1.0 - 1e-12);
        }
        ft = regularizedCoulomb(cp, vt, fn);
        return cp.gammaT * cp.gammaT * vt.squaredNorm() > cap * cap;
    };
    for (std::size_t i = 0; i < size(); ++i) {
        const Vec3 pi(x_[i], y_[i], z_[i]), vi(vx_[i], vy_[i], vz_[i]), wi(wx_[i], wy_[i], wz_[i]);
        const double ri = r_[i];
        for (std::int32_t s = nbrStart_[i]; s < nbrStart_[i + 1]; ++s) {
            const std::int32_t j = nbr_[s];
            double dz = z_[j] - z_[i];
            if (p_.periodic) dz = wrapPeriodic(dz, L, halfL);
            const double dx = x_[j] - x_[i], dy = y_[j] - y_[i];
            const double rs = ri + r_[j], d2 = dx * dx + dy * dy + dz * dz;
            if (d2 >= rs * rs) continue;
            const double dist = std::sqrt(d2);
            const Vec3 nrm(dx / dist, dy / dist, dz / dist);
            const Vec3 vj(vx_[j], vy_[j], vz_[j]), wj(wx_[j], wy_[j], wz_[j]);
            const Vec3 vrel = (vi - vj) + (ri * wi + r_[j] * wj).cross(nrm);
            const int pk = pairKind(kind_[i], kind_[j]);
            ContactParams cp = p_.grain[pk];
            cp.gammaT = gtPair[pk];
            double fn;
            Vec3 vt, ft;
            const bool sl = law(cp, nrm, vrel, rs - dist, slider && s < std::int32_t(xi_.size()) ? &xi_[s] : nullptr,
                                fn, vt, ft);
            emit(double(id_[i]), double(id_[j]), fn, ft, vt, sl);
        }
        for (const walls::Wall& wall : wl) {
            Vec3 nrm;
            double delta;
            if (!wall.touches(pi, ri, nrm, delta)) continue;
            const int w = wall.index;
            const Vec3 c = pi + (ri - delta) * nrm;
            const Vec3 vrel = vi + (ri * wi).cross(nrm) - walls::Wall::velocity(c, W);
            double fn;
            Vec3 vt, ft;
            const bool sl = law(wallP[w][kind_[i] == Small ? 1 : 0], nrm, vrel, delta,
                                slider ? &xiWall_[kWalls * i + w] : nullptr, fn, vt, ft);
            emit(double(id_[i]), -1.0 - w, fn, ft, vt, sl);
        }
    }
    return out;
}

// ------------------------------------------------------------------------------------
// Checkpoints: the internal order, the reference positions of the last list build, forces
// and history are all saved, so a restored run rebuilds the identical list and continues
// bit for bit.

std::map<std::string, std::vector<double>> Simulation::saveState(bool compact) const {
    std::map<std::string, std::vector<double>> s;
    s["x"] = x_; s["y"] = y_; s["z"] = z_;
    s["vx"] = vx_; s["vy"] = vy_; s["vz"] = vz_;
    s["wx"] = wx_; s["wy"] = wy_; s["wz"] = wz_;
    const bool halfKickedOut = halfKicked_ || (compact && forcesValid_);
    if (halfKickedOut) {
        if (!halfKicked_) {  // the next step's first half kick, as that step computes it
            auto &vx = s["vx"], &vy = s["vy"], &vz = s["vz"], &wx = s["wx"], &wy = s["wy"], &wz = s["wz"];
            for (std::size_t i = 0; i < size(); ++i)
                halfKick(i, 0.5 * p_.dt, !p_.blockRotations, vx[i], vy[i], vz[i], wx[i], wy[i], wz[i]);
        }
        s["half_kicked"] = {1.0};
    } else {
        s["fx"] = fx_; s["fy"] = fy_; s["fz"] = fz_;
        s["tx"] = tx_; s["ty"] = ty_; s["tz"] = tz_;
    }
    s["r"] = r_;
    s["x0"] = x0_; s["y0"] = y0_; s["z0"] = z0_;
    s["kind"].assign(kind_.begin(), kind_.end());
    s["id"].assign(id_.begin(), id_.end());
    s["scalars"] = {time_, angle_, double(steps_), double(rebuilds_), double(nextId_), maxOverlapSeen_,
                    double(maxNbr_), forcesValid_ && !halfKickedOut ? 1.0 : 0.0, rebuildPending_ ? 1.0 : 0.0};
    auto flat = [](const std::vector<Vec3>& v) {
        std::vector<double> o(3 * v.size());
        for (std::size_t a = 0; a < v.size(); ++a)
            for (int c = 0; c < 3; ++c) o[3 * a + c] = v[a][c];
        return o;
    };
    s["xi"] = flat(xi_);
    s["xi_wall"] = flat(xiWall_);
    s["grain_order"] = {double(grainOrder_)};
    return s;
}

void Simulation::loadState(const std::map<std::string, std::vector<double>>& s) {
    auto get = [&](const char* k) -> const std::vector<double>& {
        auto it = s.find(k);
        if (it == s.end()) throw std::invalid_argument(std::string("checkpoint lacks '") + k + "'");
        return it->second;
    };
    // Validate everything before touching the state: a checkpoint is data from disk, and a
    // short array, a bad id or a NaN must be refused, not segfault or run on silently.
    auto bad = [](const std::string& what) { throw std::invalid_argument("checkpoint: " + what); };
    const std::size_t n = get("r").size();
    // a compact checkpoint (saveState): velocities half a kick into the next step, no forces
    bool halfKicked = false;
    if (auto it = s.find("half_kicked"); it != s.end()) {
        if (it->second.size() != 1 || (it->second[0] != 0.0 && it->second[0] != 1.0))
            bad("'half_kicked' is not 0 or 1");
        halfKicked = it->second[0] == 1.0;
    }
    for (const char* k : {"x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "fx", "fy", "fz", "tx",
                          "ty", "tz", "r", "kind", "id"}) {
        const std::string key = k;
        if (halfKicked && (key == "fx" || key == "fy" || key == "fz" || key == "tx" || key == "ty" || key == "tz"))
            continue;  // forces and torques: not in a compact checkpoint (ignored if there)
        const auto& v = get(k);
        if (v.size() != n) bad(std::string("'") + k + "' has " + std::to_string(v.size()) + " entries, not " + std::to_string(n));
        for (double e : v)
            if (!std::isfinite(e)) bad(std::string("'") + k + "' holds a non-finite value");
    }
    // the reference positions of the last list build: any length (a checkpoint taken while
    // pouring precedes the build for the newest grains), but the three alike
    for (const char* k : {"x0", "y0", "z0"}) {
        const auto& v = get(k);
        if (v.size() != get("x0").size()) bad(std::string("'") + k + "' has the wrong length");
        for (double e : v)
            if (!std::isfinite(e)) bad(std::string("'") + k + "' holds a non-finite value");
    }
    for (double e : get("r"))
        if (!(e > 0)) bad("a radius is not > 0");
    for (double e : get("kind"))
        if (e != 0.0 && e != 1.0) bad("a grain kind is not 0 or 1");
    {
        std::vector<char> seen(n, 0);
        for (double e : get("id")) {
            if (!(e >= 0) || e >= double(n) || e != std::floor(e) || seen[std::size_t(e)])
                bad("the ids are not a permutation of 0 .. N-1");
            seen[std::size_t(e)] = 1;
        }
    }
    const auto& sc0 = get("scalars");
    if (sc0.size() != 9) bad("'scalars' has " + std::to_string(sc0.size()) + " entries, not 9");
    for (double e : sc0)
        if (!std::isfinite(e)) bad("'scalars' holds a non-finite value");
    if (sc0[2] < 0 || sc0[3] < 0 || sc0[4] != double(n) || sc0[6] < 1 || sc0[6] > 1e6)
        bad("'scalars' are inconsistent (steps, rebuilds, next id, row capacity)");
    if (get("xi_wall").size() != 3 * kWalls * n) bad("'xi_wall' has the wrong length");
    if (get("xi").size() % 3 != 0) bad("'xi' has the wrong length");
    // checkpoints written before the order was recorded were all z-major (order 0)
    int order = 0;
    if (auto it = s.find("grain_order"); it != s.end()) {
        if (it->second.size() != 1 || !(it->second[0] >= 0 && it->second[0] < kGrainOrders) ||
            it->second[0] != std::floor(it->second[0]))
            bad("'grain_order' is not one of 0 .. " + std::to_string(kGrainOrders - 1));
        order = int(it->second[0]);
    }

    x_ = get("x"); y_ = get("y"); z_ = get("z");
    vx_ = get("vx"); vy_ = get("vy"); vz_ = get("vz");
    wx_ = get("wx"); wy_ = get("wy"); wz_ = get("wz");
    if (halfKicked) {  // evaluated by the next step, after its drift
        for (auto* f : {&fx_, &fy_, &fz_, &tx_, &ty_, &tz_}) f->assign(n, 0.0);
    } else {
        fx_ = get("fx"); fy_ = get("fy"); fz_ = get("fz");
        tx_ = get("tx"); ty_ = get("ty"); tz_ = get("tz");
    }
    r_ = get("r");
    x0_ = get("x0"); y0_ = get("y0"); z0_ = get("z0");
    const auto& kd = get("kind");
    kind_.assign(kd.size(), 0);
    for (std::size_t a = 0; a < kd.size(); ++a) kind_[a] = std::uint8_t(kd[a]);
    const auto& idd = get("id");
    id_.assign(idd.size(), 0);
    for (std::size_t a = 0; a < idd.size(); ++a) id_[a] = std::int64_t(idd[a]);
    m_.resize(n); invM_.resize(n); invI_.resize(n);
    for (std::size_t a = 0; a < n; ++a) {
        m_[a] = sphereMass(p_.density, r_[a]);
        invM_[a] = 1.0 / m_[a];
        invI_[a] = 1.0 / (0.4 * m_[a] * r_[a] * r_[a]);
    }
    updateKindMass();
    const auto& sc = get("scalars");
    time_ = sc[0]; angle_ = sc[1]; steps_ = std::int64_t(sc[2]); rebuilds_ = std::int64_t(sc[3]);
    nextId_ = std::int64_t(sc[4]); maxOverlapSeen_ = sc[5]; maxNbr_ = int(sc[6]);
    forcesValid_ = !halfKicked && sc[7] != 0.0;
    rebuildPending_ = sc[8] != 0.0;
    halfKicked_ = halfKicked;
    grainOrder_ = order;
    auto unflat = [](const std::vector<double>& o) {
        std::vector<Vec3> v(o.size() / 3);
        for (std::size_t a = 0; a < v.size(); ++a) v[a] = Vec3(o[3 * a], o[3 * a + 1], o[3 * a + 2]);
        return v;
    };
    xiWall_ = unflat(get("xi_wall"));
    if (x0_.size() == n && n > 0) {
        const std::int64_t keep = rebuilds_;
        buildNeighbourList();  // same reference positions and order: the same list
        rebuilds_ = keep;
    }
    xi_ = unflat(get("xi"));
    if (p_.tangential == TangentialLaw::SpringSlider && xi_.size() != nbr_.size())
        xi_.assign(nbr_.size(), Vec3::Zero());
}

}  // namespace drumdem
