// Thin pybind11 layer over drumdem::SurfaceProfileAccumulator and
// drumdem::VelocityFieldAccumulator (docs/physics.md, measurements). No physics here.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "drumdem/Measure.h"

namespace py = pybind11;

namespace drumdem {

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

template <typename T>
py::array_t<T> toArray(const std::vector<T>& v, py::ssize_t rows = -1, py::ssize_t cols = -1) {
    if (rows < 0) {
        py::array_t<T> out(static_cast<py::ssize_t>(v.size()));
        std::copy(v.begin(), v.end(), out.mutable_data());
        return out;
    }
    py::array_t<T> out({rows, cols});
    std::copy(v.begin(), v.end(), out.mutable_data());
    return out;
}

std::size_t checkFrame(const Array& positions, const Array& radii, const Array* velocities) {
    if (positions.ndim() != 2 || positions.shape(1) != 3)
        throw std::invalid_argument("positions: expected an array of shape (N, 3)");
    const auto n = positions.shape(0);
    if (radii.ndim() != 1 || radii.shape(0) != n)
        throw std::invalid_argument("radii: expected an array of shape (N,) with N = " +
                                    std::to_string(n));
    if (velocities && (velocities->ndim() != 2 || velocities->shape(0) != n ||
                       velocities->shape(1) != 3))
        throw std::invalid_argument("velocities: expected an array of shape (N, 3) with N = " +
                                    std::to_string(n));
    return static_cast<std::size_t>(n);
}

// Checkpoint state: BinnedMoments as a (count, sum, sumSq) tuple of flat arrays.
py::tuple momentsState(const BinnedMoments& m) {
    return py::make_tuple(toArray(m.count), toArray(m.sum), toArray(m.sumSq));
}
BinnedMoments momentsFrom(const py::tuple& t) {
    BinnedMoments m;
    m.count = t[0].cast<std::vector<std::int64_t>>();
    m.sum = t[1].cast<std::vector<double>>();
    m.sumSq = t[2].cast<std::vector<double>>();
    return m;
}

py::tuple momentsTuple(const BinnedMoments& m, py::ssize_t rows = -1, py::ssize_t cols = -1) {
    return py::make_tuple(toArray(m.count, rows, cols), toArray(m.sum, rows, cols),
                          toArray(m.sumSq, rows, cols));
}

}  // namespace

void export_Measure(py::module_& m) {
    using SP = SurfaceProfileAccumulator;
    py::class_<SP>(m, "SurfaceProfileAccumulator", R"doc(
Free surface y_top(x) = max(y_i + r_i) over the grains whose centre x lies in a bin
(docs/physics.md, measurements), accumulated frame after frame.

Bins: max(1, round(2R/bin_width)) of equal width across [-R, R]; axial slices:
max(1, round(L/slice_width)) across [0, L] (z wrapped into [0, L) when periodic).
Per frame: y_surf(x, z) = max per (bin, slice); the slice profile = per bin, the mean over
non-empty slices of the per-slice maxima; the side-view profile = per bin, the max over all z.
Over frames: mean, standard deviation (ddof = 1, NaN for fewer than 2 samples) and count
(frames in which the bin held a grain). Lengths in metres.)doc")
        .def(py::init<double, double, double, double, bool>(), py::arg("R"), py::arg("L"),
             py::arg("bin_width"), py::arg("slice_width"), py::arg("periodic") = false,
             "R, L [m] > 0; bin_width, slice_width [m] > 0. Raises ValueError on a bad value.")
        .def("accumulate",
             [](SP& s, const Array& positions, const Array& radii) {
                 const std::size_t n = checkFrame(positions, radii, nullptr);
                 py::gil_scoped_release release;
                 s.accumulate(positions.data(), radii.data(), n);
             },
             py::arg("positions"), py::arg("radii"),
             "add one frame: positions (N, 3) [m], radii (N,) [m]")
        .def("reset", &SP::reset, "forget every accumulated frame")
        .def("get_state", [](const SP& s) {
                 return py::make_tuple(s.frames(), momentsState(s.sliceProfile()),
                                       momentsState(s.sideProfile()), momentsState(s.surfaceXZ()));
             }, "accumulated sums, for checkpoints")
        .def("set_state", [](SP& s, const py::tuple& t) {
                 s.restore(t[0].cast<std::int64_t>(), momentsFrom(t[1]), momentsFrom(t[2]),
                           momentsFrom(t[3]));
             }, py::arg("state"))
        .def("merge", &SP::merge, py::arg("other"),
             "add the sums of another accumulator of the same geometry")
        .def_property_readonly("R", &SP::R)
        .def_property_readonly("L", &SP::L)
        .def_property_readonly("periodic", &SP::periodic)
        .def_property_readonly("frames", &SP::frames, "number of accumulated frames")
        .def_property_readonly("n_bins", [](const SP& s) { return s.bins().count; })
        .def_property_readonly("bin_width", [](const SP& s) { return s.bins().width; },
                               "actual bin width 2R/n_bins [m]")
        .def_property_readonly("bin_centers", [](const SP& s) { return toArray(s.bins().centers()); },
                               "bin centres x [m]")
        .def_property_readonly("n_slices", [](const SP& s) { return s.slices().count; })
        .def_property_readonly("slice_width", [](const SP& s) { return s.slices().width; },
                               "actual slice width L/n_slices [m]")
        .def_property_readonly("slice_centers",
                               [](const SP& s) { return toArray(s.slices().centers()); },
                               "slice centres z [m]")
        .def_property_readonly("slice_mean", [](const SP& s) { return toArray(s.sliceProfile().mean()); })
        .def_property_readonly("slice_std", [](const SP& s) { return toArray(s.sliceProfile().std()); })
        .def_property_readonly("slice_count", [](const SP& s) { return toArray(s.sliceProfile().count); })
        .def_property_readonly("side_mean", [](const SP& s) { return toArray(s.sideProfile().mean()); })
        .def_property_readonly("side_std", [](const SP& s) { return toArray(s.sideProfile().std()); })
        .def_property_readonly("side_count", [](const SP& s) { return toArray(s.sideProfile().count); })
        .def_property_readonly("xz_mean", [](const SP& s) {
            return toArray(s.surfaceXZ().mean(), s.bins().count, s.slices().count);
        }, "y_surf(x, z), shape (n_bins, n_slices)")
        .def_property_readonly("xz_std", [](const SP& s) {
            return toArray(s.surfaceXZ().std(), s.bins().count, s.slices().count);
        })
        .def_property_readonly("xz_count", [](const SP& s) {
            return toArray(s.surfaceXZ().count, s.bins().count, s.slices().count);
        })
        .def_property_readonly("last_slice", [](const SP& s) { return toArray(s.lastSliceProfile()); },
                               "slice profile of the last frame alone (NaN where empty)")
        .def_property_readonly("last_side", [](const SP& s) { return toArray(s.lastSideProfile()); })
        .def_property_readonly("last_xz", [](const SP& s) {
            return toArray(s.lastSurfaceXZ(), s.bins().count, s.slices().count);
        })
        .def("sums",
             [](const SP& s, const std::string& which) {
                 if (which == "slice") return momentsTuple(s.sliceProfile());
                 if (which == "side") return momentsTuple(s.sideProfile());
                 if (which == "xz")
                     return momentsTuple(s.surfaceXZ(), s.bins().count, s.slices().count);
                 throw std::invalid_argument("sums: which must be 'slice', 'side' or 'xz', not '" +
                                             which + "'");
             },
             py::arg("which"), "(count, sum, sum of squares) of 'slice', 'side' or 'xz'");

    using VF = VelocityFieldAccumulator;
    auto grid = [](const VF& f, const auto& v) {
        return toArray(v, f.yBins().count, f.xBins().count);
    };
    py::class_<VF>(m, "VelocityFieldAccumulator", R"doc(
Velocity field in the x-y plane averaged over z and frames (docs/physics.md, measurements): square cells of
size 2R/n with n = max(1, round(2R/cell_size)) over [-R, R]^2, a grain in the cell of its
centre. Per cell sums of count, vx, vy, vx^2, vy^2, vx*vy and grain volume; arrays have
shape (ny, nx), index [iy, ix]. Means over grain-samples; std with ddof = 1.)doc")
        .def(py::init<double, double, double>(), py::arg("R"), py::arg("L"), py::arg("cell_size"),
             "R, L, cell_size [m] > 0. Raises ValueError on a bad value.")
        .def("accumulate",
             [](VF& f, const Array& positions, const Array& radii, const Array& velocities) {
                 const std::size_t n = checkFrame(positions, radii, &velocities);
                 py::gil_scoped_release release;
                 f.accumulate(positions.data(), radii.data(), velocities.data(), n);
             },
             py::arg("positions"), py::arg("radii"), py::arg("velocities"),
             "add one frame: positions (N, 3) [m], radii (N,) [m], velocities (N, 3) [m/s]")
        .def("reset", &VF::reset)
        .def("get_state", [](const VF& f) {
                 return py::make_tuple(f.frames(), momentsState(f.vx()), momentsState(f.vy()),
                                       toArray(f.sumVxVy()), toArray(f.sumVolume()));
             }, "accumulated sums, for checkpoints")
        .def("set_state", [](VF& f, const py::tuple& t) {
                 f.restore(t[0].cast<std::int64_t>(), momentsFrom(t[1]), momentsFrom(t[2]),
                           t[3].cast<std::vector<double>>(), t[4].cast<std::vector<double>>());
             }, py::arg("state"))
        .def("merge", &VF::merge, py::arg("other"))
        .def_property_readonly("R", &VF::R)
        .def_property_readonly("L", &VF::L)
        .def_property_readonly("frames", &VF::frames)
        .def_property_readonly("nx", [](const VF& f) { return f.xBins().count; })
        .def_property_readonly("ny", [](const VF& f) { return f.yBins().count; })
        .def_property_readonly("cell_size", [](const VF& f) { return f.xBins().width; })
        .def_property_readonly("x_centers", [](const VF& f) { return toArray(f.xBins().centers()); })
        .def_property_readonly("y_centers", [](const VF& f) { return toArray(f.yBins().centers()); })
        .def_property_readonly("count", [grid](const VF& f) { return grid(f, f.count()); })
        .def_property_readonly("mean_vx", [grid](const VF& f) { return grid(f, f.vx().mean()); })
        .def_property_readonly("mean_vy", [grid](const VF& f) { return grid(f, f.vy().mean()); })
        .def_property_readonly("std_vx", [grid](const VF& f) { return grid(f, f.vx().std()); })
        .def_property_readonly("std_vy", [grid](const VF& f) { return grid(f, f.vy().std()); })
        .def_property_readonly("sum_vx", [grid](const VF& f) { return grid(f, f.vx().sum); })
        .def_property_readonly("sum_vy", [grid](const VF& f) { return grid(f, f.vy().sum); })
        .def_property_readonly("sum_vx2", [grid](const VF& f) { return grid(f, f.vx().sumSq); })
        .def_property_readonly("sum_vy2", [grid](const VF& f) { return grid(f, f.vy().sumSq); })
        .def_property_readonly("sum_vxvy", [grid](const VF& f) { return grid(f, f.sumVxVy()); })
        .def_property_readonly("sum_volume", [grid](const VF& f) { return grid(f, f.sumVolume()); })
        .def_property_readonly("solid_fraction",
                               [grid](const VF& f) { return grid(f, f.solidFraction()); },
                               "summed grain volume / (cell area * L * frames) [-]");
}

}  // namespace drumdem
