// MODEL.md §8: candidate effects. Each is a net mass flow added to a chamber or the
// supply state; leakage paths use cf = 1 (thesis A_leak1, A_leak0). The dead time lives
// in the Spool (valve.hpp), Coulomb friction in piston.hpp, the tube delay in tube.hpp.
#pragma once
#include <array>

#include "flow.hpp"
#include "lanes.hpp"

namespace jbr {

// The ψ tables of a block's lanes: one flat array for the whole batch, an offset and
// the grid constants per lane (FlowTable::table_lookup).
template <int W>
struct TableLanes {
    const double* data = nullptr;
    Vec<W> s_lo, inv_h, umax, b, r_lin, tail_k;
    std::array<int, W> off{}, imax{};
};

// Whether some lane's r lies on its table's nodes. Where none does (every passage
// choked or in the linear tail: a block in step through the strong flow after a valve
// switch, or settled after it), the flows below skip the square root and the gathers of
// the look-up: FlowTable's own selects give the same bits.
template <int W>
inline bool any_on_nodes(const Vec<W>& r, const TableLanes<W>& t) {
    int on = 0;
    for (int l = 0; l < W; ++l) on |= FlowTable::in_table(r[l], t.b[l], t.r_lin[l]);
    return on != 0;
}

// G(p1 → p2) of eq. 3-7 across a block of lanes, each lane with its own ψ table, kg/s.
template <int W>
inline Vec<W> mass_flow_block(const Vec<W>& p1, const Vec<W>& p2, const Vec<W>& cf_area,
                              const Vec<W>& inv_sqrt_t, const TableLanes<W>& t) {
    const Vec<W> pu = p1.max(p2), pd = p1.min(p2);
    const Vec<W> r = pd / pu;
    const double c1 = kC1;
    const bool nodes = any_on_nodes<W>(r, t);
    Vec<W> g;
    for (int l = 0; l < W; ++l) {
        const double psi =
            nodes ? FlowTable::table_lookup(r[l], t.s_lo[l], t.inv_h[l], t.umax[l], t.imax[l],
                                            t.b[l], t.r_lin[l], t.tail_k[l], t.data + t.off[l], c1)
                  : FlowTable::off_table(r[l], t.b[l], t.tail_k[l], c1);
        const double m = cf_area[l] * psi * pu[l] * inv_sqrt_t[l];
        g[l] = p1[l] >= p2[l] ? m : -m;
    }
    return g;
}

// The valve flow G(p_ch → p_far) of one chamber, with the reciprocals of both
// pressures given (shared with the rest of the RHS, so no division here), kg/s.
template <int W>
inline Vec<W> valve_flow_block(const Vec<W>& p_ch, const Vec<W>& inv_ch, const Vec<W>& p_far,
                               const Vec<W>& inv_far, const Vec<W>& cf_area,
                               const Vec<W>& inv_sqrt_t, const TableLanes<W>& t) {
    const double c1 = kC1;
    auto ratio = [&](int l) {
        return p_ch[l] >= p_far[l] ? p_far[l] * inv_ch[l] : p_ch[l] * inv_far[l];
    };
    int on = 0;
    for (int l = 0; l < W; ++l) on |= FlowTable::in_table(ratio(l), t.b[l], t.r_lin[l]);
    Vec<W> g;
    // two loops, not one with the look-up under a select: each stays one vector pass
    if (on != 0) {
        for (int l = 0; l < W; ++l) {
            const bool out = p_ch[l] >= p_far[l];
            const double pu = out ? p_ch[l] : p_far[l];
            const double psi =
                FlowTable::table_lookup(ratio(l), t.s_lo[l], t.inv_h[l], t.umax[l], t.imax[l],
                                        t.b[l], t.r_lin[l], t.tail_k[l], t.data + t.off[l], c1);
            const double m = cf_area[l] * psi * pu * inv_sqrt_t[l];
            g[l] = out ? m : -m;
        }
    } else {
        for (int l = 0; l < W; ++l) {
            const bool out = p_ch[l] >= p_far[l];
            const double pu = out ? p_ch[l] : p_far[l];
            const double psi = FlowTable::off_table(ratio(l), t.b[l], t.tail_k[l], c1);
            const double m = cf_area[l] * psi * pu * inv_sqrt_t[l];
            g[l] = out ? m : -m;
        }
    }
    return g;
}

// cross_leakage: flow from the lower to the upper chamber past the piston seal, kg/s.
template <int W>
inline Vec<W> cross_leakage(const Vec<W>& p_l, const Vec<W>& p_u, const Vec<W>& area,
                            const Vec<W>& inv_sqrt_t, const TableLanes<W>& tab) {
    return mass_flow_block<W>(p_l, p_u, area, inv_sqrt_t, tab);
}

// rod_leakage: flow from the upper chamber to atmosphere past the rod seals, kg/s.
template <int W>
inline Vec<W> rod_leakage(const Vec<W>& p_u, const Vec<W>& p_atm, const Vec<W>& area,
                          const Vec<W>& inv_sqrt_t, const TableLanes<W>& tab) {
    return mass_flow_block<W>(p_u, p_atm, area, inv_sqrt_t, tab);
}

// supply_droop: the regulator's refill G(p_atm + p_feed → p_s) of the supply volume,
// kg/s (cf = 1); dp_s/dt = (R T / V_s)(refill − Σ G_v over inflow passages) in model.hpp.
// Zero where the effect is off (area = 0).
template <int W>
inline Vec<W> supply_refill(const Vec<W>& p_s, const Vec<W>& p_reg, const Vec<W>& area,
                            const Vec<W>& inv_sqrt_t, const TableLanes<W>& tab) {
    return mass_flow_block<W>(p_reg, p_s, area, inv_sqrt_t, tab);
}

}  // namespace jbr
