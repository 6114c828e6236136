// MODEL.md §2: the parameter vector of one run, in the column order Python packs it.
#pragma once
#include <array>
#include <string>
#include <vector>

namespace jbr {

// X-macro: one line per jbr.Params field of the base model (bools and the flow law as
// 0/1), then the §8 effects' fields (JBR_EFFECT_FIELDS).
// clang-format off
#define JBR_BASE_FIELDS(X) \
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
    X(p_atm)

// The effect registry's C++ side (the Python side is python/jbr/_effects.py; the two are
// checked equal on import): the fields that switch each §8 effect on, one line per
// field. Each effect's law is in effects.hpp (leakage, supply refill), piston.hpp
// (Coulomb friction), valve.hpp (dead time) or tube.hpp (delay); model.hpp applies them.
#define JBR_EFFECT_FIELDS(X) \
    X(leak_cross_area) /* cross_leakage */ \
    X(leak_rod_area)   /* rod_leakage */ \
    X(valve_dead_time) /* valve_dead_time */ \
    X(coulomb_force)   /* coulomb_friction */ \
    X(supply_volume)   /* supply_droop */ \
    X(supply_area)     /* supply_droop */ \
    X(tube_delay)      /* tube_delay */

#define JBR_PARAM_FIELDS(X) JBR_BASE_FIELDS(X) JBR_EFFECT_FIELDS(X)
// clang-format on

enum Param : int {
#define JBR_ENUM(name) P_##name,
    JBR_PARAM_FIELDS(JBR_ENUM)
#undef JBR_ENUM
        kNumParams
};

inline const std::vector<std::string>& effect_field_names() {
    static const std::vector<std::string> names = {
#define JBR_NAME(name) #name,
        JBR_EFFECT_FIELDS(JBR_NAME)
#undef JBR_NAME
    };
    return names;
}

inline const std::array<std::string, kNumParams>& param_names() {
    static const std::array<std::string, kNumParams> names = {
#define JBR_NAME(name) #name,
        JBR_PARAM_FIELDS(JBR_NAME)
#undef JBR_NAME
    };
    return names;
}

}  // namespace jbr
