#include "pybind11.hpp"
// (pybind11 first)
#include "jbr/flow.hpp"
#include "jbr/valve.hpp"

namespace jbr_py {

namespace {

jbr::FlowLaw law_of(const std::string& s) {
    if (s == "nozzle") return jbr::FlowLaw::Nozzle;
    if (s == "iso6358") return jbr::FlowLaw::Iso6358;
    throw std::invalid_argument("flow_law must be 'nozzle' or 'iso6358', got '" + s + "'");
}

template <class F>
py::array_t<double> map1(const py::array_t<double, py::array::forcecast>& x, F f) {
    auto in = x.unchecked();
    py::array_t<double> out(x.request().shape);
    auto o = out.mutable_data();
    const double* d = x.data();
    for (py::ssize_t i = 0; i < x.size(); ++i) o[i] = f(d[i]);
    (void)in;
    return out;
}

}  // namespace

void bind_flow(py::module_& m) {
    m.attr("C1") = jbr::kC1;
    m.attr("C2") = jbr::kC2;
    m.attr("OMEGA") = jbr::kOmega;
    using Arr = py::array_t<double, py::array::forcecast | py::array::c_style>;
    m.def(
        "psi_exact",
        [](const Arr& r, const std::string& law, double r_lin, double iso_b) {
            const auto lw = law_of(law);
            return map1(r, [&](double v) { return jbr::psi_exact(v, lw, r_lin, iso_b); });
        },
        py::arg("r"), py::arg("flow_law"), py::arg("r_lin"), py::arg("iso_b"),
        "Exact flow function psi(r) of MODEL.md §4 (with the linear tail).");
    m.def(
        "psi_table",
        [](const Arr& r, const std::string& law, double r_lin, double iso_b) {
            const auto t = jbr::FlowTable::build(law_of(law), r_lin, iso_b);
            return map1(r, [&](double v) { return t.eval(v); });
        },
        py::arg("r"), py::arg("flow_law"), py::arg("r_lin"), py::arg("iso_b"),
        "The kernel's tabulated psi(r) (MODEL.md §4.3).");
    m.def(
        "mass_flow",
        [](const Arr& p1, const Arr& p2, double cf_area, double temp, const std::string& law,
           double r_lin, double iso_b) {
            if (p1.size() != p2.size()) throw std::invalid_argument("p1, p2 sizes differ");
            const auto t = jbr::FlowTable::build(law_of(law), r_lin, iso_b);
            py::array_t<double> out(p1.request().shape);
            const double inv = 1.0 / std::sqrt(temp);
            for (py::ssize_t i = 0; i < p1.size(); ++i)
                out.mutable_data()[i] = jbr::mass_flow(p1.data()[i], p2.data()[i], cf_area, inv, t);
            return out;
        },
        py::arg("p1"), py::arg("p2"), py::arg("cf_area"), py::arg("T"), py::arg("flow_law"),
        py::arg("r_lin"), py::arg("iso_b"), "G(p1 -> p2) of eq. 3-7 in kg/s (kernel table).");
    m.def(
        "segment_area",
        [](const Arr& h, double rh) {
            return map1(h, [&](double v) { return jbr::segment_area(v, rh); });
        },
        py::arg("h"), py::arg("rh"), "Circular-segment valve area, eq. 3-11/3-12 (m^2).");
    m.def(
        "passages",
        [](double x) {
            const auto p = jbr::passages(x);
            return py::make_tuple(p.lower.mode, p.lower.h, p.upper.mode, p.upper.h);
        },
        py::arg("x"), "Table 3-2 at spool position x (m): (mode_L, xeL, mode_U, xeU).");
    m.def(
        "valve_areas",
        [](const Arr& x, double rh, double a_tube, double a_eq_lower, double a_eq_upper,
           double cf) {
            const jbr::ValveGeometry g{rh, a_tube, a_eq_lower, a_eq_upper, cf};
            py::array_t<double> out({x.size(), py::ssize_t(4)});
            auto o = out.mutable_unchecked<2>();
            for (py::ssize_t i = 0; i < x.size(); ++i) {
                const auto s = jbr::valve_state(x.data()[i], g);
                o(i, 0) = s.model;
                o(i, 1) = s.cal;
                o(i, 2) = s.modeu;
                o(i, 3) = s.cau;
            }
            return out;
        },
        py::arg("x"), py::arg("rh"), py::arg("a_tube"), py::arg("a_eq_lower"),
        py::arg("a_eq_upper"), py::arg("cf"),
        "Per spool position: (mode_L, cf*A_path_L, mode_U, cf*A_path_U).");
    m.def("port_equivalent_area", &jbr::port_equivalent_area, py::arg("a_port"), py::arg("a_tube"),
          py::arg("a_piston"),
          "A_eq = A_port / sqrt(zeta), m^2 (a_piston: the chamber's piston area, A_L or A_U).");
    m.def(
        "spool_position",
        [](const Arr& t, double frequency, double duty, double dead, double travel,
           double spool_time) {
            jbr::Spool s(1.0 / frequency, duty, dead, travel, spool_time);
            const double* d = t.data();
            for (py::ssize_t i = 1; i < t.size(); ++i)
                if (d[i] < d[i - 1]) throw std::invalid_argument("t must be non-decreasing");
            return map1(t, [&](double v) { return s.at(v); });
        },
        py::arg("t"), py::arg("frequency"), py::arg("duty"), py::arg("dead_time"),
        py::arg("travel"), py::arg("spool_time"), "Spool position x(t) in m (eq. 3-9/3-10).");
}

}  // namespace jbr_py
