// Thin pybind11 layer over drumdem::LambdaModel (docs/physics.md, the Lambda model). No physics here.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <vector>

#include "drumdem/LambdaModel.h"

namespace py = pybind11;

namespace drumdem {

namespace {
py::array_t<double> toArray(const std::vector<double>& v) {
    py::array_t<double> out(static_cast<py::ssize_t>(v.size()));
    std::copy(v.begin(), v.end(), out.mutable_data());
    return out;
}
py::tuple toTuple(const WallPoint& p) { return py::make_tuple(p.x, p.y); }
}  // namespace

void export_LambdaModel(py::module_& m) {
    py::class_<ModelProfile>(m, "ModelProfile",
                             "A solved free surface of Eq. 7 in reduced units (x/R, y/R).")
        .def_property_readonly("x", [](const ModelProfile& p) { return toArray(p.x); },
                               "abscissae x/R [-] (ascending, or as requested)")
        .def_property_readonly("y", [](const ModelProfile& p) { return toArray(p.y); },
                               "surface height y/R [-]; NaN beyond a wall crossing unless "
                               "follow_wall")
        .def_property_readonly("left", [](const ModelProfile& p) { return toTuple(p.left); },
                               "(x/R, y/R) where the surface meets the wall on the left")
        .def_property_readonly("right", [](const ModelProfile& p) { return toTuple(p.right); },
                               "(x/R, y/R) where the surface meets the wall on the right")
        .def_readonly("filling_fraction", &ModelProfile::fillingFraction,
                      "area of the bed below the surface inside the unit disc / pi [-]");

    py::class_<LambdaModel>(m, "LambdaModel", R"doc(
Free surface of a rotating drum, Taberlet, Richard & Hinch (2006) Eq. 7:

    dy/dx = mu_i + beta sqrt(max(0, 1 - x^2 - y^2)),  beta = mu_w Lambda / sqrt(a)

in reduced units x = x/R, y = y/R; Lambda = (d Omega^2/g)^(1/4) R/L [-], a the shear-rate
constant (gamma_dot = a sqrt(g/d)). Integrated by Dormand-Prince 5(4) (Boost.Odeint, dense
output) from a start point outward to the wall x^2 + y^2 = 1.)doc")
        .def(py::init([](double muI, double muW, double lambda, double a, double absTol,
                         double relTol, double maxStep, double rootTol) {
                 IntegratorOptions o;
                 o.absTol = absTol;
                 o.relTol = relTol;
                 o.maxStep = maxStep;
                 o.rootTol = rootTol;
                 return LambdaModel(muI, muW, lambda, a, o);
             }),
             py::arg("mu_i"), py::arg("mu_w"), py::arg("lam"), py::arg("a") = 1.0,
             py::arg("abs_tol") = IntegratorOptions().absTol,
             py::arg("rel_tol") = IntegratorOptions().relTol,
             py::arg("max_step") = IntegratorOptions().maxStep,
             py::arg("root_tol") = IntegratorOptions().rootTol,
             "mu_i, mu_w: effective friction coefficients of Eq. 1 [-]; lam: Lambda >= 0 [-]; "
             "a > 0 [-]. Raises ValueError on a bad value.")
        .def_property_readonly("mu_i", &LambdaModel::muI)
        .def_property_readonly("mu_w", &LambdaModel::muW)
        .def_property_readonly("lam", &LambdaModel::lambda)
        .def_property_readonly("a", &LambdaModel::a)
        .def_property_readonly("beta", &LambdaModel::beta, "beta = mu_w Lambda / sqrt(a) [-]")
        .def("slope", &LambdaModel::slope, py::arg("x"), py::arg("y"),
             "right-hand side of Eq. 7 at (x/R, y/R)")
        .def("solve", &LambdaModel::solve, py::arg("x0") = 0.0, py::arg("y0") = 0.0,
             "accurate solution through (x0, y0): the integrator's points, wall crossings "
             "first and last")
        .def("sample", &LambdaModel::sample, py::arg("x"), py::arg("x0") = 0.0,
             py::arg("y0") = 0.0, py::arg("follow_wall") = false,
             "accurate solution through (x0, y0) on the abscissae x (dense output); beyond a "
             "wall crossing NaN, or with follow_wall the wall sign(y_c) sqrt(1 - x^2)")
        .def("euler", &LambdaModel::euler, py::arg("h"), py::arg("x0") = 0.0,
             py::arg("y0") = 0.0, "the paper's forward Euler scheme with step h [R]")
        .def("filling_fraction", &LambdaModel::fillingFraction, py::arg("x0") = 0.0,
             py::arg("y0") = 0.0, "filling fraction of the solution through (x0, y0) [-]")
        .def("start_for_filling", &LambdaModel::startForFilling, py::arg("f"),
             py::arg("x0") = 0.0, "y0 at x0 whose solution has filling fraction f [-]");

    m.def("bed_filling_fraction",
          [](py::tuple left, py::tuple right, double integralOfY) {
              return bedFillingFraction({left[0].cast<double>(), left[1].cast<double>()},
                                        {right[0].cast<double>(), right[1].cast<double>()},
                                        integralOfY);
          },
          py::arg("left"), py::arg("right"), py::arg("integral_of_y"),
          "filling fraction of a bed whose surface runs between two wall points, given the "
          "integral of y/R dx/R between them");
}

}  // namespace drumdem
