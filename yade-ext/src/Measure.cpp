// Measurements on frames of a drum run (docs/physics.md, measurements). See Measure.h for the definitions.
#include "drumdem/Measure.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

namespace drumdem {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kNegInf = -std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

// Grains per chunk and the cap on chunks: the chunking depends on N only, so the reduction
// order (and every floating-point sum) is the same whatever the number of threads.
constexpr std::size_t kChunkGrains = 8192;
constexpr std::size_t kMaxChunks = 8;

std::size_t chunkCount(std::size_t n) {
    const std::size_t c = (n + kChunkGrains - 1) / kChunkGrains;
    return std::max<std::size_t>(1, std::min(c, kMaxChunks));
}
std::size_t chunkBegin(std::size_t chunk, std::size_t nChunks, std::size_t n) {
    return n * chunk / nChunks;
}

void requirePositive(const char* cls, const char* name, double v) {
    if (!(std::isfinite(v) && v > 0.0)) {
        std::ostringstream s;
        s << cls << ": " << name << " = " << v << " must be a finite number > 0";
        throw std::invalid_argument(s.str());
    }
}

}  // namespace

// ---------------------------------------------------------------------------------------------
UniformBins UniformBins::across(double lo, double hi, double requestedWidth) {
    UniformBins b;
    b.lo = lo;
    const double span = hi - lo;
    b.count = std::max(1, static_cast<int>(std::lround(span / requestedWidth)));
    b.width = span / b.count;
    return b;
}

std::vector<double> UniformBins::centers() const {
    std::vector<double> c(static_cast<std::size_t>(count));
    for (int i = 0; i < count; ++i) c[static_cast<std::size_t>(i)] = center(i);
    return c;
}

int UniformBins::index(double v) const {
    const double t = (v - lo) / width;
    if (!(t >= 0.0) || t > static_cast<double>(count)) return -1;  // also rejects NaN
    return std::min(count - 1, static_cast<int>(t));
}

// ---------------------------------------------------------------------------------------------
void BinnedMoments::clear() {
    std::fill(count.begin(), count.end(), 0);
    std::fill(sum.begin(), sum.end(), 0.0);
    std::fill(sumSq.begin(), sumSq.end(), 0.0);
}

void BinnedMoments::merge(const BinnedMoments& o) {
    if (o.size() != size()) throw std::invalid_argument("BinnedMoments: sizes differ");
    for (std::size_t i = 0; i < size(); ++i) {
        count[i] += o.count[i];
        sum[i] += o.sum[i];
        sumSq[i] += o.sumSq[i];
    }
}

std::vector<double> BinnedMoments::mean() const {
    std::vector<double> m(size(), kNaN);
    for (std::size_t i = 0; i < size(); ++i)
        if (count[i] > 0) m[i] = sum[i] / static_cast<double>(count[i]);
    return m;
}

std::vector<double> BinnedMoments::std() const {
    std::vector<double> s(size(), kNaN);
    for (std::size_t i = 0; i < size(); ++i) {
        const auto n = count[i];
        if (n < 2) continue;
        const double dn = static_cast<double>(n);
        const double ss = sumSq[i] - sum[i] * sum[i] / dn;  // Σ(v − v̄)²
        s[i] = std::sqrt(std::max(0.0, ss) / (dn - 1.0));
    }
    return s;
}

// ---------------------------------------------------------------------------------------------
SurfaceProfileAccumulator::SurfaceProfileAccumulator(double R, double L, double binWidth,
                                                     double sliceWidth, bool periodic)
    : R_(R), L_(L), periodic_(periodic) {
    const char* cls = "SurfaceProfileAccumulator";
    requirePositive(cls, "R", R);
    requirePositive(cls, "L", L);
    requirePositive(cls, "bin_width", binWidth);
    requirePositive(cls, "slice_width", sliceWidth);
    if (binWidth > 2.0 * R) throw std::invalid_argument(std::string(cls) + ": bin_width > 2R");
    bins_ = UniformBins::across(-R, R, binWidth);
    slices_ = UniformBins::across(0.0, L, sliceWidth);
    const std::size_t nb = static_cast<std::size_t>(bins_.count);
    const std::size_t ns = static_cast<std::size_t>(slices_.count);
    slice_ = BinnedMoments(nb);
    side_ = BinnedMoments(nb);
    xz_ = BinnedMoments(nb * ns);
    lastSlice_.assign(nb, kNaN);
    lastSide_.assign(nb, kNaN);
    lastXZ_.assign(nb * ns, kNaN);
}

void SurfaceProfileAccumulator::accumulate(const double* pos, const double* radii,
                                           std::size_t n) {
    const std::size_t nb = static_cast<std::size_t>(bins_.count);
    const std::size_t ns = static_cast<std::size_t>(slices_.count);
    const std::size_t cells = nb * ns;
    const std::size_t nChunks = chunkCount(n);
    std::vector<double> top(nChunks * cells, kNegInf);

#pragma omp parallel for schedule(static, 1) if (nChunks > 1)
    for (std::size_t c = 0; c < nChunks; ++c) {
        double* t = top.data() + c * cells;
        const std::size_t i1 = chunkBegin(c + 1, nChunks, n);
        for (std::size_t i = chunkBegin(c, nChunks, n); i < i1; ++i) {
            const double x = pos[3 * i], y = pos[3 * i + 1], r = radii[i];
            double z = pos[3 * i + 2];
            if (!(std::isfinite(y) && std::isfinite(z) && std::isfinite(r))) continue;
            const int b = bins_.index(x);
            if (b < 0) continue;
            if (periodic_) {
                z = std::fmod(z, L_);
                if (z < 0.0) z += L_;
            }
            const double sz = std::floor(z / slices_.width);
            const int s = static_cast<int>(std::clamp(sz, 0.0, static_cast<double>(ns - 1)));
            double& cell = t[static_cast<std::size_t>(b) * ns + static_cast<std::size_t>(s)];
            cell = std::max(cell, y + r);
        }
    }
    for (std::size_t c = 1; c < nChunks; ++c)
        for (std::size_t k = 0; k < cells; ++k)
            top[k] = std::max(top[k], top[c * cells + k]);

    for (std::size_t b = 0; b < nb; ++b) {
        double sum = 0.0, mx = kNegInf;
        int filled = 0;
        for (std::size_t s = 0; s < ns; ++s) {
            const std::size_t k = b * ns + s;
            const double v = top[k];
            if (v == kNegInf) {
                lastXZ_[k] = kNaN;
                continue;
            }
            lastXZ_[k] = v;
            xz_.add(k, v);
            sum += v;
            mx = std::max(mx, v);
            ++filled;
        }
        if (filled == 0) {
            lastSlice_[b] = lastSide_[b] = kNaN;
            continue;
        }
        lastSlice_[b] = sum / filled;
        lastSide_[b] = mx;
        slice_.add(b, lastSlice_[b]);
        side_.add(b, mx);
    }
    ++frames_;
}

void SurfaceProfileAccumulator::reset() {
    frames_ = 0;
    slice_.clear();
    side_.clear();
    xz_.clear();
    std::fill(lastSlice_.begin(), lastSlice_.end(), kNaN);
    std::fill(lastSide_.begin(), lastSide_.end(), kNaN);
    std::fill(lastXZ_.begin(), lastXZ_.end(), kNaN);
}

void SurfaceProfileAccumulator::merge(const SurfaceProfileAccumulator& o) {
    if (o.bins_.count != bins_.count || o.slices_.count != slices_.count || o.R_ != R_ ||
        o.L_ != L_ || o.periodic_ != periodic_)
        throw std::invalid_argument("SurfaceProfileAccumulator.merge: geometry differs");
    slice_.merge(o.slice_);
    side_.merge(o.side_);
    xz_.merge(o.xz_);
    frames_ += o.frames_;
}

// ---------------------------------------------------------------------------------------------
VelocityFieldAccumulator::VelocityFieldAccumulator(double R, double L, double cellSize)
    : R_(R), L_(L) {
    const char* cls = "VelocityFieldAccumulator";
    requirePositive(cls, "R", R);
    requirePositive(cls, "L", L);
    requirePositive(cls, "cell_size", cellSize);
    if (cellSize > 2.0 * R) throw std::invalid_argument(std::string(cls) + ": cell_size > 2R");
    xb_ = UniformBins::across(-R, R, cellSize);
    yb_ = xb_;
    const std::size_t cells = static_cast<std::size_t>(xb_.count) * yb_.count;
    vx_ = BinnedMoments(cells);
    vy_ = BinnedMoments(cells);
    sumVxVy_.assign(cells, 0.0);
    sumVolume_.assign(cells, 0.0);
}

void VelocityFieldAccumulator::accumulate(const double* pos, const double* radii,
                                          const double* vel, std::size_t n) {
    const std::size_t nx = static_cast<std::size_t>(xb_.count);
    const std::size_t cells = nx * static_cast<std::size_t>(yb_.count);
    const std::size_t nChunks = chunkCount(n);
    constexpr std::size_t kFields = 7;  // count, vx, vy, vx², vy², vx·vy, volume
    std::vector<double> part(nChunks * cells * kFields, 0.0);

#pragma omp parallel for schedule(static, 1) if (nChunks > 1)
    for (std::size_t c = 0; c < nChunks; ++c) {
        double* p = part.data() + c * cells * kFields;
        const std::size_t i1 = chunkBegin(c + 1, nChunks, n);
        for (std::size_t i = chunkBegin(c, nChunks, n); i < i1; ++i) {
            const double vx = vel[3 * i], vy = vel[3 * i + 1], r = radii[i];
            if (!(std::isfinite(vx) && std::isfinite(vy) && std::isfinite(r))) continue;
            const int ix = xb_.index(pos[3 * i]);
            const int iy = yb_.index(pos[3 * i + 1]);
            if (ix < 0 || iy < 0) continue;
            double* q = p + (static_cast<std::size_t>(iy) * nx + static_cast<std::size_t>(ix)) *
                                kFields;
            q[0] += 1.0;
            q[1] += vx;
            q[2] += vy;
            q[3] += vx * vx;
            q[4] += vy * vy;
            q[5] += vx * vy;
            q[6] += 4.0 / 3.0 * kPi * r * r * r;
        }
    }
    for (std::size_t c = 0; c < nChunks; ++c) {
        const double* p = part.data() + c * cells * kFields;
        for (std::size_t k = 0; k < cells; ++k) {
            const double* q = p + k * kFields;
            if (q[0] == 0.0) continue;
            vx_.count[k] += static_cast<std::int64_t>(q[0]);
            vy_.count[k] += static_cast<std::int64_t>(q[0]);
            vx_.sum[k] += q[1];
            vy_.sum[k] += q[2];
            vx_.sumSq[k] += q[3];
            vy_.sumSq[k] += q[4];
            sumVxVy_[k] += q[5];
            sumVolume_[k] += q[6];
        }
    }
    ++frames_;
}

void VelocityFieldAccumulator::reset() {
    frames_ = 0;
    vx_.clear();
    vy_.clear();
    std::fill(sumVxVy_.begin(), sumVxVy_.end(), 0.0);
    std::fill(sumVolume_.begin(), sumVolume_.end(), 0.0);
}

void VelocityFieldAccumulator::merge(const VelocityFieldAccumulator& o) {
    if (o.xb_.count != xb_.count || o.R_ != R_ || o.L_ != L_)
        throw std::invalid_argument("VelocityFieldAccumulator.merge: geometry differs");
    vx_.merge(o.vx_);
    vy_.merge(o.vy_);
    for (std::size_t k = 0; k < sumVxVy_.size(); ++k) {
        sumVxVy_[k] += o.sumVxVy_[k];
        sumVolume_[k] += o.sumVolume_[k];
    }
    frames_ += o.frames_;
}

std::vector<double> VelocityFieldAccumulator::solidFraction() const {
    std::vector<double> f(sumVolume_.size(), kNaN);
    if (frames_ == 0) return f;
    const double cellVolume = xb_.width * yb_.width * L_ * static_cast<double>(frames_);
    for (std::size_t k = 0; k < f.size(); ++k) f[k] = sumVolume_[k] / cellVolume;
    return f;
}

namespace {
void checkSize(const BinnedMoments& m, std::size_t n, const char* what) {
    if (m.size() != n || m.sum.size() != n || m.sumSq.size() != n)
        throw std::invalid_argument(std::string("restore: ") + what + " has the wrong size");
}
}  // namespace

void SurfaceProfileAccumulator::restore(std::int64_t frames, const BinnedMoments& slice,
                                        const BinnedMoments& side, const BinnedMoments& xz) {
    checkSize(slice, slice_.size(), "slice");
    checkSize(side, side_.size(), "side");
    checkSize(xz, xz_.size(), "xz");
    frames_ = frames;
    slice_ = slice;
    side_ = side;
    xz_ = xz;
}

void VelocityFieldAccumulator::restore(std::int64_t frames, const BinnedMoments& vx,
                                       const BinnedMoments& vy, const std::vector<double>& sumVxVy,
                                       const std::vector<double>& sumVolume) {
    checkSize(vx, vx_.size(), "vx");
    checkSize(vy, vy_.size(), "vy");
    if (sumVxVy.size() != sumVxVy_.size() || sumVolume.size() != sumVolume_.size())
        throw std::invalid_argument("restore: vxvy/volume have the wrong size");
    frames_ = frames;
    vx_ = vx;
    vy_ = vy;
    sumVxVy_ = sumVxVy;
    sumVolume_ = sumVolume;
}

}  // namespace drumdem
