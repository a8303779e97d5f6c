#pragma once
// Measurements on frames of a drum run (docs/physics.md, measurements): the free-surface profile and the
// z-averaged velocity field in the side-view (x–y) plane.
//
// Frame (docs/physics.md, frame and units): drum axis z, gravity −y, x horizontal, radius R, length L, plates at
// z = 0 and z = L (or axially periodic with period L).
//
// Analysis objects in the freud style: configure once (geometry and bin sizes, validated,
// std::invalid_argument on a bad value), then accumulate() frame after frame. Each object
// keeps running sums (count, Σ value, Σ value²) per bin, so results over many frames are
// exact sums of the per-frame contributions, two accumulators of the same geometry can be
// merged, and reset() starts again. Every pass over the grains is linear in N; large frames
// are split into a fixed number of chunks (set by N alone, not by the thread count) that
// OpenMP threads fill in parallel, then the chunks are reduced in order: the result does not
// depend on the number of threads, bit for bit.
//
// Standard deviations are sample standard deviations over the accumulated samples
// (Bessel-corrected, ddof = 1): sqrt((Σv² − (Σv)²/n) / (n − 1)); NaN where n < 2.
// Means are NaN where n = 0.
//
// Plain C++17, no Python: the pybind11 layer is bindings/export_Measure.cpp.
#include <cstddef>
#include <cstdint>
#include <vector>

namespace drumdem {

// A uniform 1-D grid of `count` bins tiling [lo, lo + count·width).
struct UniformBins {
    double lo = 0.0;
    double width = 1.0;
    int count = 1;

    // Bins of requested width w across [lo, hi]: count = max(1, round((hi − lo)/w)), the
    // actual width (hi − lo)/count (so the bins tile the interval exactly).
    static UniformBins across(double lo, double hi, double requestedWidth);
    double center(int i) const { return lo + (i + 0.5) * width; }
    std::vector<double> centers() const;
    // Index of the bin holding v; the upper edge belongs to the last bin; −1 outside.
    int index(double v) const;
};

// Running sums of one scalar per bin: counts, Σv, Σv².
struct BinnedMoments {
    std::vector<std::int64_t> count;
    std::vector<double> sum;
    std::vector<double> sumSq;

    explicit BinnedMoments(std::size_t n = 0) : count(n, 0), sum(n, 0.0), sumSq(n, 0.0) {}
    std::size_t size() const { return count.size(); }
    void add(std::size_t i, double v) {
        ++count[i];
        sum[i] += v;
        sumSq[i] += v * v;
    }
    void clear();
    void merge(const BinnedMoments& other);
    std::vector<double> mean() const;
    std::vector<double> std() const;  // ddof = 1, NaN where count < 2
};

// Free surface y_top(x) = max(y_i + r_i) over grains whose centre x falls in the bin ("the
// top of the highest grain located at x", paper Fig. 5; docs/physics.md, measurements). Bins of width ≈ binWidth
// across [−R, R]; axial slices of width ≈ sliceWidth across [0, L]
// (nSlices = max(1, round(L/sliceWidth))).
//
// For each frame three surfaces are formed:
//   - y_surf(x, z): the maximum per (bin, slice), the axially resolved surface;
//   - the slice profile: per bin, the mean over the slices that hold a grain in that bin of
//     the per-slice maxima;
//   - the side-view profile: per bin, the maximum over all z.
// Each is then accumulated over frames (mean, standard deviation over frames, and the number
// of frames in which the bin held a grain). A bin (or bin × slice) without any grain in a
// frame contributes nothing for that frame.
//
// Grains whose centre x lies outside [−R, R] or whose data are not finite are ignored. The
// slice of a grain is floor(z / sliceWidth), clamped into [0, nSlices) for a drum with end
// plates; with periodic = true, z is first wrapped into [0, L).
class SurfaceProfileAccumulator {
public:
    SurfaceProfileAccumulator(double R, double L, double binWidth, double sliceWidth,
                              bool periodic = false);

    // positions: N × 3 row-major (x, y, z) [m]; radii: N [m].
    void accumulate(const double* positions, const double* radii, std::size_t n);
    void reset();
    // Add the sums of another accumulator of the same geometry (throws if it differs).
    void merge(const SurfaceProfileAccumulator& other);

    double R() const { return R_; }
    double L() const { return L_; }
    bool periodic() const { return periodic_; }
    const UniformBins& bins() const { return bins_; }
    const UniformBins& slices() const { return slices_; }
    std::int64_t frames() const { return frames_; }

    // Moments over frames. Slice and side profiles: nBins entries; y_surf(x, z): nBins ×
    // nSlices entries, row-major [bin][slice].
    const BinnedMoments& sliceProfile() const { return slice_; }
    const BinnedMoments& sideProfile() const { return side_; }
    const BinnedMoments& surfaceXZ() const { return xz_; }

    // The last accumulated frame alone (NaN where empty).
    const std::vector<double>& lastSliceProfile() const { return lastSlice_; }
    const std::vector<double>& lastSideProfile() const { return lastSide_; }
    const std::vector<double>& lastSurfaceXZ() const { return lastXZ_; }

    /// Restore accumulated sums (checkpoints); sizes must match this configuration.
    void restore(std::int64_t frames, const BinnedMoments& slice, const BinnedMoments& side,
                 const BinnedMoments& xz);

private:
    double R_, L_;
    bool periodic_;
    UniformBins bins_, slices_;
    std::int64_t frames_ = 0;
    BinnedMoments slice_, side_, xz_;
    std::vector<double> lastSlice_, lastSide_, lastXZ_;
};

// Velocity field in the side-view plane, averaged over z and over frames: square cells of
// size ≈ cellSize over [−R, R]² (nx = ny = max(1, round(2R/cellSize))), a grain belonging to
// the cell of its centre. Per cell: the number of grain-samples, Σvx, Σvy, Σvx², Σvy²,
// Σvx·vy and the summed grain volume (4/3 π r³). Means are averages over grain-samples
// (each grain in each frame counts once, whatever its size); the solid fraction is the summed
// volume / (cell area × L × frames).
//
// Arrays are row-major [iy][ix] (ny × nx): index iy·nx + ix.
class VelocityFieldAccumulator {
public:
    VelocityFieldAccumulator(double R, double L, double cellSize);

    // positions, velocities: N × 3 row-major [m], [m/s]; radii: N [m].
    void accumulate(const double* positions, const double* radii, const double* velocities,
                    std::size_t n);
    void reset();
    void merge(const VelocityFieldAccumulator& other);

    double R() const { return R_; }
    double L() const { return L_; }
    const UniformBins& xBins() const { return xb_; }
    const UniformBins& yBins() const { return yb_; }
    std::int64_t frames() const { return frames_; }

    const BinnedMoments& vx() const { return vx_; }
    const BinnedMoments& vy() const { return vy_; }
    const std::vector<double>& sumVxVy() const { return sumVxVy_; }
    const std::vector<double>& sumVolume() const { return sumVolume_; }
    const std::vector<std::int64_t>& count() const { return vx_.count; }
    std::vector<double> solidFraction() const;

    /// Restore accumulated sums (checkpoints); sizes must match this configuration.
    void restore(std::int64_t frames, const BinnedMoments& vx, const BinnedMoments& vy,
                 const std::vector<double>& sumVxVy, const std::vector<double>& sumVolume);

private:
    double R_, L_;
    UniformBins xb_, yb_;
    std::int64_t frames_ = 0;
    BinnedMoments vx_, vy_;
    std::vector<double> sumVxVy_, sumVolume_;
};

}  // namespace drumdem
