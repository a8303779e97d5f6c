// Thin pybind11 layer over drumdem::Simulation. Arrays cross as numpy, in id (insertion)
// order; the engine's internal order is cell-sorted and changes at every list rebuild.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "drumdem/BuildInfo.h"
#include "drumdem/ContactLaw.h"
#include "drumdem/Kernel.h"
#include "drumdem/Simulation.h"

namespace py = pybind11;

namespace drumdem {
namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// internal index → id order
template <typename T>
py::array_t<T> byId(const Simulation& s, const std::vector<T>& v) {
    py::array_t<T> out(v.size());
    auto o = out.template mutable_unchecked<1>();
    for (std::size_t i = 0; i < v.size(); ++i) o(s.id_[i]) = v[i];
    return out;
}
py::array_t<double> vec3ById(const Simulation& s, const std::vector<double>& a,
                             const std::vector<double>& b, const std::vector<double>& c) {
    py::array_t<double> out({py::ssize_t(a.size()), py::ssize_t(3)});
    auto o = out.mutable_unchecked<2>();
    for (std::size_t i = 0; i < a.size(); ++i) {
        const auto k = s.id_[i];
        o(k, 0) = a[i]; o(k, 1) = b[i]; o(k, 2) = c[i];
    }
    return out;
}
void setVec3ById(Simulation& s, const Array& arr, std::vector<double>& a, std::vector<double>& b,
                 std::vector<double>& c) {
    if (arr.ndim() != 2 || arr.shape(1) != 3 || std::size_t(arr.shape(0)) != s.size())
        throw std::invalid_argument("expected an array of shape (N, 3)");
    auto v = arr.unchecked<2>();
    for (std::size_t i = 0; i < s.size(); ++i) {
        const auto k = s.id_[i];
        a[i] = v(k, 0); b[i] = v(k, 1); c[i] = v(k, 2);
    }
}
std::vector<double> flat(const Array& a) { return std::vector<double>(a.data(), a.data() + a.size()); }

}  // namespace

void export_Simulation(py::module_& m) {
    py::class_<ContactParams>(m, "ContactParams",
                              "Constants of one pair kind or one wall (SI): kn [N/m], gamma_n [kg/s], "
                              "gamma_t [kg/s], mu [-], kt [N/m] (spring–slider only).")
        .def(py::init<>())
        .def(py::init([](double kn, double gn, double gt, double mu, double kt) {
                 return ContactParams{kn, gn, gt, mu, kt};
             }),
             py::arg("kn"), py::arg("gamma_n"), py::arg("gamma_t"), py::arg("mu"), py::arg("kt"))
        .def_readwrite("kn", &ContactParams::kn)
        .def_readwrite("gamma_n", &ContactParams::gammaN)
        .def_readwrite("gamma_t", &ContactParams::gammaT)
        .def_readwrite("mu", &ContactParams::mu)
        .def_readwrite("kt", &ContactParams::kt)
        .def("damping_ratio", &dampingRatio, py::arg("m_eff"),
             "ζ = γ_n / (2 sqrt(k_n m_eff))")
        .def("restitution_noclip", &restitutionNoClip, py::arg("m_eff"),
             "e_n = exp(−πζ/sqrt(1−ζ²)) of the unclipped linear spring–dashpot")
        .def("contact_time", &contactTime, py::arg("m_eff"), "t_c = π/sqrt(k_n/m_eff (1−ζ²)) [s]")
        .def("__repr__", [](const ContactParams& c) {
            return "ContactParams(kn=" + std::to_string(c.kn) + ", gamma_n=" + std::to_string(c.gammaN) +
                   ", gamma_t=" + std::to_string(c.gammaT) + ", mu=" + std::to_string(c.mu) +
                   ", kt=" + std::to_string(c.kt) + ")";
        });

    py::enum_<TangentialLaw>(m, "TangentialLaw")
        .value("regularized_coulomb", TangentialLaw::RegularizedCoulomb)
        .value("spring_slider", TangentialLaw::SpringSlider);

    py::class_<SimParams>(m, "SimParams", "Everything the engine needs (SI units).")
        .def(py::init<>())
        .def_readwrite("radius", &SimParams::radius, "drum radius R [m]")
        .def_readwrite("length", &SimParams::length, "drum length L [m] (period when periodic)")
        .def_readwrite("omega", &SimParams::omega, "rotation rate Ω [rad/s], counter-clockwise from +z")
        .def_readwrite("cylinder", &SimParams::cylinder)
        .def_readwrite("plates", &SimParams::plates)
        .def_readwrite("periodic", &SimParams::periodic)
        .def_property("gravity",
                      [](const SimParams& p) { return std::vector<double>{p.gx, p.gy, p.gz}; },
                      [](SimParams& p, const std::vector<double>& g) {
                          if (g.size() != 3) throw std::invalid_argument("gravity needs 3 components");
                          p.gx = g[0]; p.gy = g[1]; p.gz = g[2];
                      }, "gravity vector [m/s²]")
        .def_readwrite("density", &SimParams::density, "solid density ρ_s [kg/m³]")
        .def_property("grain",
                      [](const SimParams& p) { return std::vector<ContactParams>(p.grain, p.grain + 3); },
                      [](SimParams& p, const std::vector<ContactParams>& v) {
                          if (v.size() != 3) throw std::invalid_argument("grain needs 3 pair kinds (dd, ds, ss)");
                          std::copy(v.begin(), v.end(), p.grain);
                      }, "pair kinds [large–large, large–small, small–small]")
        .def_property("wall",
                      [](const SimParams& p) { return std::vector<ContactParams>(p.wall, p.wall + 3); },
                      [](SimParams& p, const std::vector<ContactParams>& v) {
                          if (v.size() != 3) throw std::invalid_argument("wall needs 3 walls (cylinder, plate z=0, plate z=L)");
                          std::copy(v.begin(), v.end(), p.wall);
                      }, "walls [cylinder, plate z=0, plate z=L]")
        .def_readwrite("core_radius", &SimParams::coreRadius,
                       "radius [m] of a coaxial inner cylinder turning with the drum (0: none)")
        .def_readwrite("clip", &SimParams::clip)
        .def_readwrite("tangential", &SimParams::tangential)
        .def_readwrite("dt", &SimParams::dt, "time step [s]")
        .def_readwrite("skin", &SimParams::skin, "Verlet skin [m]")
        .def_readwrite("block_rotations", &SimParams::blockRotations)
        .def_readwrite("slip_cap", &SimParams::slipCap,
                       "cap γ_t at the slip-stop value m_eff/(7/2 dt) (stable viscous branch, docs/physics.md, time integration)")
        .def_readwrite("threads", &SimParams::threads);

    py::class_<Simulation>(m, "Simulation",
                           "Soft-sphere DEM of a rotating drum. Arrays are in id (insertion) order.")
        .def(py::init<const SimParams&>(), py::arg("params"))
        .def("add_particles",
             [](Simulation& s, const Array& pos, const Array& radius, const py::array_t<std::uint8_t>& kind,
                py::object vel) {
                 std::vector<double> v;
                 if (!vel.is_none()) v = flat(vel.cast<Array>());
                 std::vector<std::uint8_t> k(kind.data(), kind.data() + kind.size());
                 return s.addParticles(flat(pos), flat(radius), k, v);
             },
             py::arg("positions"), py::arg("radii"), py::arg("kinds"), py::arg("velocities") = py::none())
        .def("insert_random",
             [](Simulation& s, const Array& radius, const py::array_t<std::uint8_t>& kind, std::uint64_t seed,
                std::size_t attempts, double gap) {
                 std::vector<std::uint8_t> k(kind.data(), kind.data() + kind.size());
                 return s.insertRandom(flat(radius), k, seed, attempts, gap);
             },
             py::arg("radii"), py::arg("kinds"), py::arg("seed"), py::arg("max_attempts") = 5000,
             py::arg("gap") = 0.0)
        .def_property("params", &Simulation::params, &Simulation::setParams)
        .def("step", [](Simulation& s, std::int64_t n) {
                 py::gil_scoped_release nogil;
                 s.step(n);
             }, py::arg("n") = 1)
        .def("advance", [](Simulation& s, double t) {
                 py::gil_scoped_release nogil;
                 return s.advance(t);
             }, py::arg("t"), "advance by round(t/dt) steps; returns the number of steps")
        .def_property_readonly("time", &Simulation::time)
        .def_property_readonly("angle", &Simulation::angle, "drum angle Ω t [rad]")
        .def_property_readonly("steps", &Simulation::steps)
        .def("__len__", &Simulation::size)
        .def("positions", [](const Simulation& s) { return vec3ById(s, s.x_, s.y_, s.z_); })
        .def("velocities", [](const Simulation& s) { return vec3ById(s, s.vx_, s.vy_, s.vz_); })
        .def("angular_velocities", [](const Simulation& s) { return vec3ById(s, s.wx_, s.wy_, s.wz_); })
        .def("forces", [](const Simulation& s) { return vec3ById(s, s.fx_, s.fy_, s.fz_); })
        .def("torques", [](const Simulation& s) { return vec3ById(s, s.tx_, s.ty_, s.tz_); })
        .def("radii", [](const Simulation& s) { return byId(s, s.r_); })
        .def("masses", [](const Simulation& s) { return byId(s, s.m_); })
        .def("kinds", [](const Simulation& s) { return byId(s, s.kind_); })
        .def("set_positions", [](Simulation& s, const Array& a) {
                 setVec3ById(s, a, s.x_, s.y_, s.z_);
                 s.requestRebuild();
                 s.invalidateForces();
             })
        .def("set_velocities", [](Simulation& s, const Array& a) {
                 setVec3ById(s, a, s.vx_, s.vy_, s.vz_);
                 s.invalidateForces();
             })
        .def("set_angular_velocities", [](Simulation& s, const Array& a) {
                 setVec3ById(s, a, s.wx_, s.wy_, s.wz_);
                 s.invalidateForces();
             })
        .def("diagnostics", [](Simulation& s) {
                 const Diagnostics d = s.diagnostics();
                 py::dict o;
                 o["time"] = d.time; o["steps"] = d.steps; o["n"] = d.numParticles;
                 o["kinetic_energy"] = d.kineticEnergy;
                 o["translational_energy"] = d.translationalEnergy;
                 o["rotational_energy"] = d.rotationalEnergy;
                 o["elastic_energy"] = d.elasticEnergy;
                 o["gravity_energy"] = d.gravityEnergy;
                 o["grain_contacts"] = d.grainContacts;
                 o["wall_contacts"] = d.wallContacts;
                 o["contacts"] = d.grainContacts + d.wallContacts;
                 o["max_overlap"] = d.maxOverlap;
                 o["max_overlap_seen"] = d.maxOverlapSeen;
                 o["outside"] = d.outside;
                 o["rebuilds"] = d.rebuilds;
                 o["list_entries"] = d.listEntries;
                 o["momentum"] = std::vector<double>(d.momentum, d.momentum + 3);
                 return o;
             })
        .def("reset_max_overlap_seen", &Simulation::resetMaxOverlapSeen)
        .def("health", [](const Simulation& s) {
                 const Health h = s.health();
                 py::dict o;
                 o["non_finite"] = h.nonFinite; o["first_non_finite"] = h.firstNonFinite;
                 o["outside"] = h.outside; o["first_outside"] = h.firstOutside;
                 o["max_overlap_seen"] = h.maxOverlapSeen;
                 o["steps"] = s.steps(); o["time"] = s.time();
                 return o;
             }, "read-only state check for the run guard (no rebuild, no force evaluation, the "
                "trajectory untouched): grains with NaN/inf state, centres outside the drum, the "
                "largest overlap since the last reset [m] (every step), steps, time")
        .def("contact_pairs", [](Simulation& s) {
                 const auto v = s.contactPairs();
                 py::array_t<std::int64_t> out({py::ssize_t(v.size() / 2), py::ssize_t(2)});
                 std::copy(v.begin(), v.end(), out.mutable_data());
                 return out;
             }, "grain–grain contacts from the Verlet list, as (id_i < id_j) rows")
        .def("effective_gamma_t", [](const Simulation& s) {
                 double pair[3], wall[3][2];
                 s.effectiveGammaT(pair, wall);
                 py::dict o;
                 o["dd"] = pair[0]; o["ds"] = pair[1]; o["ss"] = pair[2];
                 const char* names[3] = {"cylinder", "plate_bottom", "plate_top"};
                 for (int w = 0; w < 3; ++w) {
                     o[py::str(std::string("d_") + names[w])] = wall[w][0];
                     o[py::str(std::string("s_") + names[w])] = wall[w][1];
                 }
                 return o;
             }, "γ_t used by the force loop after the slip cap, per pair kind and wall × grain kind")
        .def("contacts", [](Simulation& s) {
                 const auto v = s.contacts();
                 const py::ssize_t cols = Simulation::kContactColumns;
                 py::array_t<double> out({py::ssize_t(v.size()) / cols, cols});
                 std::copy(v.begin(), v.end(), out.mutable_data());
                 return out;
             }, "touching contacts now: rows id_i, id_j (−1−wall for a wall: −1 cylinder, −2 plate z=0, "
                "−3 plate z=L), F_n, F_t[3] (on i), v_t[3] (slip of i), sliding (0/1)")
        .def("check_kernel_against_law", [](Simulation& s) {
                 const KernelLawCheck c = s.checkKernelAgainstLaw();
                 py::dict o;
                 auto three = [](const std::size_t* v) { return py::make_tuple(v[0], v[1], v[2]); };
                 o["kernel_isa"] = c.kernelIsa;
                 o["slots"] = c.slots;
                 o["pair_sliding"] = three(c.pairSliding);
                 o["pair_sticking"] = three(c.pairSticking);
                 o["pair_tensile"] = c.pairTensile;
                 o["wall_sliding"] = three(c.wallSliding);
                 o["wall_sticking"] = three(c.wallSticking);
                 o["mismatches"] = c.mismatches;
                 o["first_mismatch"] = c.firstMismatch;
                 return o;
             }, "test hook: the SIMD kernel's per-slot results and per-grain forces and torques against "
                "ContactLaw.h, bit for bit (counts per pair kind dd/ds/ss and per wall cylinder/z=0/z=L)")
        .def("request_rebuild", &Simulation::requestRebuild)
        .def_property("grain_order", &Simulation::grainOrder, &Simulation::setGrainOrder,
                      "the order grains are kept in memory: 0 cells z-major (checkpoints written "
                      "before the order was recorded), 1 axial index fastest (default); it changes "
                      "only the summation order, and a checkpoint carries it")
        .def("save_state", [](const Simulation& s, bool compact) {
                 py::dict o;
                 for (const auto& [k, v] : s.saveState(compact)) o[py::str(k)] = py::array_t<double>(v.size(), v.data());
                 return o;
             }, py::arg("compact") = false,
             "the whole dynamical state (internal order), enough to continue bit for bit; compact: "
             "half a kick into the next step, without forces and torques (6 fewer arrays)")
        .def("load_state", [](Simulation& s, const py::dict& d) {
                 std::map<std::string, std::vector<double>> st;
                 for (auto item : d) st[item.first.cast<std::string>()] = flat(item.second.cast<Array>());
                 s.loadState(st);
             });

    m.attr("SLIP_MOBILITY") = kSlipMobility;
    m.def("viscous_slip_factor", &viscousSlipFactor, py::arg("gamma_t"), py::arg("m_eff"), py::arg("dt"),
          "c γ_t dt / m_eff with c = 7/2: the viscous branch is stable below 2, free of sign flips below 1");
    m.def("slip_stop_gamma", &slipStopGamma, py::arg("m_eff"), py::arg("dt"),
          "m_eff / (7/2 dt): the γ_t that stops an isolated contact's slip in one step");
    m.def("capped_gamma_t", &cappedGammaT, py::arg("gamma_t"), py::arg("m_eff"), py::arg("dt"),
          "min(γ_t, m_eff/(7/2 dt)): the γ_t the engine uses with the slip cap on");
    m.def("build_compiler", &buildCompiler);
    m.def("build_isa", &kernel::buildIsa,
          "what the engine was compiled for: 'x86-64' (portable, kernel chosen at run time) or 'native'");
    m.def("kernel_isa", &kernel::kernelIsa,
          "the pair kernel's ISA path in use: 'avx512', 'avx2', 'default' (or 'native')");
    m.def("available_isas", &kernel::availableIsas, "the kernel paths this build holds that this CPU runs, best first");
    m.def("set_kernel_isa", &kernel::setKernelIsa, py::arg("name"),
          "force a kernel path (as DRUMDEM_ISA does): results are bit-identical on every path");
    m.def("openmp_max_threads", &openmpMaxThreads);
}

}  // namespace drumdem
