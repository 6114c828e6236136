#include "pybind11.hpp"
// (pybind11 first)
#include <optional>
#include <stdexcept>
#include <string>

#include "jbr/batch.hpp"
#include "jbr/params.hpp"

namespace jbr_py {

namespace {

using Params2D = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Longs = py::array_t<long, py::array::c_style | py::array::forcecast>;

void check_params(const Params2D& params) {
    if (params.ndim() != 2 || params.shape(1) != jbr::kNumParams)
        throw std::invalid_argument("params must have shape (n_runs, " +
                                    std::to_string(jbr::kNumParams) + ")");
}

py::dict run_batch(const Params2D& params, double dt, long sample_every, const Longs& n_samples,
                   int threads, std::optional<Params2D> y0, bool land_kinks) {
    check_params(params);
    if (y0 && (y0->ndim() != 2 || y0->shape(0) != params.shape(0) || y0->shape(1) != 4))
        throw std::invalid_argument("y0 must have shape (n_runs, 4): z, v, p_lower, p_upper");
    if (n_samples.ndim() != 1 || n_samples.shape(0) != params.shape(0))
        throw std::invalid_argument("n_samples must have one entry per run");
    jbr::BatchSpec spec;
    spec.params = params.data();
    spec.n_runs = static_cast<long>(params.shape(0));
    spec.dt = dt;
    spec.sample_every = sample_every;
    spec.n_samples = n_samples.data();
    spec.threads = threads;
    spec.y0 = y0 ? y0->data() : nullptr;
    spec.land_kinks = land_kinks;
    jbr::BatchResult res = jbr::prepare_batch(spec);
    {
        py::gil_scoped_release release;  // the whole integration runs without the GIL
        jbr::run_batch(spec, res);
    }
    static const char* names[jbr::kNumChannels] = {
        "t", "z", "v", "a", "p_lower", "p_upper", "spool", "command", "p_supply", "m_supply"};
    py::dict out;
    for (int c = 0; c < jbr::kNumChannels; ++c) out[names[c]] = to_numpy(std::move(res.chan[c]));
    out["offset"] = to_numpy(std::move(res.offset));
    out["status"] = to_numpy(std::move(res.status));
    out["fail_time"] = to_numpy(std::move(res.fail_time));
    out["message"] = res.message;
    const size_t n_ev = res.events.size();
    std::vector<double> ev_t(n_ev), ev_v(n_ev);
    std::vector<int> ev_k(n_ev);
    for (size_t k = 0; k < n_ev; ++k) {
        ev_t[k] = res.events[k].t;
        ev_v[k] = res.events[k].speed;
        ev_k[k] = res.events[k].kind;
    }
    out["event_t"] = to_numpy(std::move(ev_t));
    out["event_speed"] = to_numpy(std::move(ev_v));
    out["event_kind"] = to_numpy(std::move(ev_k));
    out["event_offset"] = to_numpy(std::move(res.event_offset));
    out["n_substeps"] = to_numpy(std::move(res.n_substeps));
    out["n_contact_splits"] = to_numpy(std::move(res.n_contact_splits));
    out["n_switch_splits"] = to_numpy(std::move(res.n_switch_splits));
    out["n_fine_steps"] = to_numpy(std::move(res.n_fine_steps));
    return out;
}

py::array_t<double> rhs(const Params2D& params, const std::vector<double>& y, double x, double gdl,
                        double gdu) {
    check_params(params);
    if (params.shape(0) != 1) throw std::invalid_argument("rhs takes one parameter row");
    if (y.size() != jbr::S_M)
        throw std::invalid_argument("y must hold (z, v, p_lower, p_upper, p_supply)");
    return to_numpy(jbr::rhs_single(params.data(), y.data(), x, gdl, gdu));
}

// The RHS and switches of many states at one block width (tests of width independence).
py::array_t<double> rhs_lanes(const Params2D& params, const Params2D& y, const Params2D& x,
                              const Params2D& gd, int width) {
    check_params(params);
    if (params.shape(0) != 1) throw std::invalid_argument("rhs_lanes takes one parameter row");
    const long n = static_cast<long>(y.shape(0));
    if (y.ndim() != 2 || y.shape(1) != jbr::S_M)
        throw std::invalid_argument("y must be (n, 5): z, v, p_lower, p_upper, p_supply");
    if (x.ndim() != 1 || x.shape(0) != n) throw std::invalid_argument("x must be (n,)");
    if (gd.ndim() != 2 || gd.shape(0) != n || gd.shape(1) != 2)
        throw std::invalid_argument("gd must be (n, 2): delayed G_v lower, upper");
    std::vector<double> out =
        jbr::rhs_lanes(params.data(), y.data(), x.data(), gd.data(), n, width);
    const long cols = n > 0 ? static_cast<long>(out.size()) / n : 0;
    py::array_t<double> arr({n, cols});
    std::copy(out.begin(), out.end(), arr.mutable_data());
    return arr;
}

// The kernel's exp at one block width (tests of its accuracy and width independence).
py::array_t<double> exp_lanes(
    const py::array_t<double, py::array::c_style | py::array::forcecast>& x, int width) {
    if (x.ndim() != 1) throw std::invalid_argument("x must be 1-D");
    const long n = static_cast<long>(x.shape(0));
    return to_numpy(jbr::exp_lanes(x.data(), n, width));
}

// Seconds per RHS evaluation in a dependent chain (benchmarks: the single run's floor).
double rhs_chain_seconds(const Params2D& params, const std::vector<double>& y0, double x, long n,
                         int width) {
    check_params(params);
    if (params.shape(0) != 1) throw std::invalid_argument("rhs_chain_seconds takes one row");
    if (y0.size() != 4) throw std::invalid_argument("y0 must be (z, v, p_lower, p_upper)");
    return jbr::rhs_chain_seconds(params.data(), y0.data(), x, n, width);
}

// The valve-law kink instants in [0, t_end] that the kernel lands steps on (§7).
py::array_t<double> valve_kink_times(const Params2D& params, double t_end) {
    check_params(params);
    if (params.shape(0) != 1) throw std::invalid_argument("valve_kink_times takes one row");
    const double* p = params.data();
    const jbr::FlowTable table =
        jbr::FlowTable::build(jbr::FlowLaw::Nozzle, p[jbr::P_r_lin], p[jbr::P_iso_b]);
    const jbr::RunConst rc = jbr::RunConst::make(p, table, 0);
    const jbr::Spool sp(rc.period, rc.duty, rc.dead, rc.travel, rc.spool_time);
    return to_numpy(
        jbr::valve_kink_times(sp, jbr::valve_kink_positions(rc.valve, rc.travel), t_end));
}

}  // namespace

void bind_kernel(py::module_& m) {
    py::list names;
    for (const auto& s : jbr::param_names()) names.append(s);
    m.attr("PARAM_NAMES") = py::tuple(names);
    py::list effect_names;
    for (const auto& s : jbr::effect_field_names()) effect_names.append(s);
    m.attr("EFFECT_FIELDS") = py::tuple(effect_names);
    m.attr("N_LANES") = jbr::kLanes;
    m.attr("N_WIDE_LANES") = jbr::kWideLanes;
    m.attr("N_SMALL_LANES") = jbr::kSmallLanes;
    m.attr("N_PAIR_LANES") = jbr::kPairLanes;
    m.attr("N_SINGLE_LANE") = jbr::kSingleLane;
    m.def("run_batch", &run_batch, py::arg("params"), py::arg("dt"), py::arg("sample_every"),
          py::arg("n_samples"), py::arg("threads") = 0, py::arg("y0") = py::none(),
          py::arg("land_kinks") = true,
          "Integrate every parameter row with fixed-step RK4; flat channels + offsets. "
          "y0: optional (n_runs, 4) initial states (z, v, p_lower, p_upper). "
          "land_kinks: the MODEL.md §7 step plan (default); False: the plain grid of dt, "
          "split only at stop entries.");
    m.def("rhs", &rhs, py::arg("params"), py::arg("y"), py::arg("x"),
          py::arg("gv_lower_delayed") = 0.0, py::arg("gv_upper_delayed") = 0.0,
          "Model RHS at state y=(z, v, p_L, p_U, p_s) and spool position x (m): "
          "(dz, dv, dp_L, dp_U, dp_s, G_v lower, G_v upper, feed mass flow).");
    m.def("block_plan", &jbr::block_plan, py::arg("n"), py::arg("threads"),
          "The block widths (lanes) run_batch integrates n runs in on `threads` threads.");
    m.def("rhs_lanes", &rhs_lanes, py::arg("params"), py::arg("y"), py::arg("x"), py::arg("gd"),
          py::arg("width"),
          "RHS of n states y (n, 5) at spool positions x (n,) with delayed valve flows gd "
          "(n, 2), packed `width` to a kernel block: (n, 6 + 2 + switches) rows of dy, "
          "G_v lower/upper and the step plan's switch values.");
    m.def("exp_lanes", &exp_lanes, py::arg("x"), py::arg("width"),
          "The kernel's exp (lanes.hpp) of the 1-D array x, packed `width` to a block.");
    m.def("rhs_chain_seconds", &rhs_chain_seconds, py::arg("params"), py::arg("y0"), py::arg("x"),
          py::arg("n"), py::arg("width"),
          "Seconds per RHS evaluation of a block of `width` copies of one run in a dependent "
          "chain of n evaluations from y0 = (z, v, p_lower, p_upper) at spool position x.");
    m.def("valve_kink_times", &valve_kink_times, py::arg("params"), py::arg("t_end"),
          "Instants (s) in [0, t_end] where the valve law has a kink; steps land on them.");
}

}  // namespace jbr_py
