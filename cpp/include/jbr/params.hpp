// MODEL.md §2: the parameter vector of one run, in the column order Python packs it.
#pragma once
#include <array>
#include <string>

namespace jbr {

// X-macro: one line per jbr.Params field (bools and the flow law as 0/1).
// clang-format off
#define JBR_PARAM_FIELDS(X) \
    X(p_feed) \
    X(frequency) \
    X(duty) \
    X(m_load) \
    X(m_piston) \
    X(cf) \
    X(lv) \
    X(fric_beta) \
    X(fric_alpha) \
    X(bore) \
    X(stroke) \
    X(rod_d) \
    X(n_rods) \
    X(z0_lower) \
    X(z0_upper) \
    X(tube_d) \
    X(tube_l) \
    X(port_d) \
    X(valve_rh) \
    X(spool_travel) \
    X(spool_time) \
    X(k_in) \
    X(k_out) \
    X(k_vol) \
    X(r_lin) \
    X(stop_k) \
    X(stop_c) \
    X(v_eps) \
    X(flow_law) \
    X(iso_b) \
    X(T) \
    X(p_atm) \
    X(leak_cross_area) \
    X(leak_rod_area) \
    X(valve_dead_time) \
    X(coulomb_force) \
    X(supply_volume) \
    X(supply_area) \
    X(tube_delay)
// clang-format on

enum Param : int {
#define JBR_ENUM(name) P_##name,
    JBR_PARAM_FIELDS(JBR_ENUM)
#undef JBR_ENUM
        kNumParams
};

inline const std::array<std::string, kNumParams>& param_names() {
    static const std::array<std::string, kNumParams> names = {
#define JBR_NAME(name) #name,
        JBR_PARAM_FIELDS(JBR_NAME)
#undef JBR_NAME
    };
    return names;
}

}  // namespace jbr
