// The right-hand side of the whole model (MODEL.md §3–§8) over a block of W runs.
// State per lane: z (m), v (m/s), p_L, p_U (Pa abs), p_s (Pa abs; held at the regulated
// pressure when supply droop is off, so p_in = p_s always), and m_s (kg): the mass drawn
// from the feed since t = 0, a quadrature state for the air consumption of §9.
#pragma once
#include <array>
#include <cmath>

#include "chamber.hpp"
#include "constants.hpp"
#include "effects.hpp"
#include "flow.hpp"
#include "lanes.hpp"
#include "params.hpp"
#include "piston.hpp"
#include "tube.hpp"
#include "valve.hpp"

namespace jbr {

constexpr int kNumStates = 6;
enum State : int { S_Z = 0, S_V, S_PL, S_PU, S_PS, S_M };

// §7 state-dependent switches of the RHS: where one of these changes sign, the RHS or
// its derivative jumps, and a step across it loses RK4's order (rk4.hpp cuts the step
// there). A switch that cannot change sign for a lane is held at +1.
enum Switch : int {
    kSwReL = 0,  // tube Re − 2300, lower / upper (R_t laminar → Blasius: φ jumps)
    kSwReU,      //
    kSwGL,       // net chamber inflow, lower / upper (k_in ↔ k_out, where they differ)
    kSwGU,       //
    kSwLinL,     // valve r − r_lin, lower / upper (ψ's linear tail begins)
    kSwLinU,     //
    kSwChokeL,   // valve r − b, lower / upper (choked ↔ subsonic)
    kSwChokeU,   //
    kSwRevL,     // valve p_ch − p_far, lower / upper (the flow reverses: ψ turns as
    kSwRevU,     //   √(1 − r) on both sides of the linear tail, in tens of µs)
    kSwStop,     // the stop force's clamp at 0 while in contact (leaving the stop)
    kSwVel,      // v, where friction reverses: tanh(v/v_eps) turns within |v| ~ v_eps
    kSwRevX,     // §8 leaks, where on: the cross leakage's p_L − p_U, r − r_lin, r − b
    kSwLinX,     //   (r = min/max of the chamber pressures) and the rod leakage's
    kSwChokeX,   //   p_U − p_atm, r − r_lin, r − b: the same kinks of ψ as the valve's,
    kSwRevR,     //   and the same √(1 − r) turn at a reversal
    kSwLinR,     //
    kSwChokeR,   //
    kSwDRevL,    // §8 tube_delay, where on: the delayed valve flow G_v(t − τ)'s own
    kSwDRevU,    //   p_ch − p_far, r − r_lin and r − b per chamber, from the pressures
    kSwDLinL,    //   and the valve of t − τ (rk4.hpp's delayed_lanes fills them): the
    kSwDLinU,    //   chambers see that flow's kinks and reversals τ later
    kSwDChokeL,  //
    kSwDChokeU,  //
    kNumSwitches
};

// Per-run constants, derived once from the parameter row and hoisted out of the step.
struct RunConst {
    double p_reg, p_atm, inv_sqrt_t, rt, a_l, a_u, a_r, inv_m, vd_l, vd_u, stroke;
    double k_in, k_out, k_vol, beta, alpha, alpha_is_one, fc, inv_veps, stop_k, stop_c;
    double leak_x, leak_r, rt_over_vs, sup_area, droop, delay, tau;
    TubeConst tube;
    ValveGeometry valve;
    double period, duty, dead, travel, spool_time;
    // initial state (§7 by default: at rest on the bottom stop, atmospheric chambers)
    double y0_z = 0.0, y0_v = 0.0, y0_pl = 0.0, y0_pu = 0.0;
    // the run's ψ table, as an offset into the batch's flat table store (flow.hpp)
    double tab_s_lo, tab_inv_h, tab_umax, tab_b, tab_r_lin, tab_tail_k;
    int tab_off = 0, tab_imax = 0;

    static RunConst make(const double* p, const FlowTable& table, int table_offset) {
        RunConst c{};
        const double a_l = kPi * p[P_bore] * p[P_bore] / 4.0;
        const double a_r = p[P_n_rods] * kPi * p[P_rod_d] * p[P_rod_d] / 4.0;
        const double a_t = kPi * p[P_tube_d] * p[P_tube_d] / 4.0;
        const double a_port = kPi * p[P_port_d] * p[P_port_d] / 4.0;
        const double v_tube = a_t * (p[P_tube_l] + p[P_lv]);  // virtual tube, eq. 3-1
        c.p_reg = p[P_p_atm] + p[P_p_feed];
        c.p_atm = p[P_p_atm];
        c.inv_sqrt_t = 1.0 / std::sqrt(p[P_T]);
        c.rt = kR * p[P_T];
        c.a_l = a_l;
        c.a_u = a_l - a_r;
        c.a_r = a_r;
        c.inv_m = 1.0 / (p[P_m_piston] + p[P_m_load]);
        c.vd_l = a_l * p[P_z0_lower] + v_tube;
        c.vd_u = (a_l - a_r) * (p[P_z0_upper] + p[P_stroke]) + v_tube;
        c.stroke = p[P_stroke];
        c.k_in = p[P_k_in];
        c.k_out = p[P_k_out];
        c.k_vol = p[P_k_vol];
        c.beta = p[P_fric_beta];
        c.alpha = p[P_fric_alpha];
        c.alpha_is_one = p[P_fric_alpha] == 1.0 ? 1.0 : 0.0;
        c.fc = p[P_coulomb_force];
        c.inv_veps = 1.0 / p[P_v_eps];
        c.stop_k = p[P_stop_k];
        c.stop_c = p[P_stop_c];
        c.leak_x = p[P_leak_cross_area];
        c.leak_r = p[P_leak_rod_area];
        const bool droop = p[P_supply_volume] > 0.0 && p[P_supply_area] > 0.0;
        c.rt_over_vs = droop ? kR * p[P_T] / p[P_supply_volume] : 0.0;
        c.sup_area = droop ? p[P_supply_area] : 0.0;
        c.droop = droop ? 1.0 : 0.0;
        c.delay = p[P_tube_delay] != 0.0 ? 1.0 : 0.0;
        c.tau = p[P_tube_l] / std::sqrt(kGamma * kR * p[P_T]);  // s
        c.tube = TubeConst::make(p[P_tube_d], p[P_tube_l], p[P_T]);
        c.valve = {p[P_valve_rh], a_t, port_equivalent_area(a_port, a_t, a_l),
                   port_equivalent_area(a_port, a_t, a_l - a_r), p[P_cf]};
        c.period = 1.0 / p[P_frequency];
        c.duty = p[P_duty];
        c.dead = p[P_valve_dead_time];
        c.travel = p[P_spool_travel];
        c.spool_time = p[P_spool_time];
        c.y0_pl = c.y0_pu = p[P_p_atm];
        c.tab_s_lo = table.s_lo;
        c.tab_inv_h = table.inv_h;
        c.tab_umax = table.n - 1.0;
        c.tab_b = table.b;
        c.tab_r_lin = table.r_lin;
        c.tab_tail_k = table.tail_k;
        c.tab_off = table_offset;
        c.tab_imax = table.n - 2;
        return c;
    }
};

// What fixes a run's valve law: the command and spool timing and the valve geometry,
// not cf (a lane scales its leader's A_path by its own cf: the product valve_state
// forms, so the same bits). Runs with equal keys see the same passages at every
// instant, with the same kinks: a block computes them once (rk4.hpp), and run_batch
// puts such runs side by side (a p_feed, m_load, cf or lv sweep shares one law).
inline std::array<double, 9> valve_law(const RunConst& c) {
    return {c.period,   c.duty,         c.dead,         c.travel,      c.spool_time,
            c.valve.rh, c.valve.a_tube, c.valve.a_eq_l, c.valve.a_eq_u};
}

// The same constants as lane arrays for a block.
template <int W>
struct BlockConst {
    Vec<W> p_reg, p_atm, inv_sqrt_t, rt, a_l, a_u, a_r, inv_m, vd_l, vd_u, stroke;
    Vec<W> k_in, k_out, k_vol, beta, alpha, alpha_is_one, fc, inv_veps, stop_k, stop_c;
    Vec<W> leak_x, leak_r, rt_over_vs, sup_area, droop, delay, tau;
    Vec<W> ka, lam, turb, re_k, inv_p_reg, inv_p_atm;
    TableLanes<W> tab;
    bool any_pow = false, any_leak_x = false, any_leak_r = false, any_droop = false,
         any_delay = false;
    int n_switches = kNumSwitches;  // the switches the step plan evaluates (finalise)

    void set(int l, const RunConst& c) {
        // per-run constants copied lane by lane, one field each
#define JBR_SET(f) f[l] = c.f
        JBR_SET(p_reg);
        JBR_SET(p_atm);
        JBR_SET(inv_sqrt_t);
        JBR_SET(rt);
        JBR_SET(a_l);
        JBR_SET(a_u);
        JBR_SET(a_r);
        JBR_SET(inv_m);
        JBR_SET(vd_l);
        JBR_SET(vd_u);
        JBR_SET(stroke);
        JBR_SET(k_in);
        JBR_SET(k_out);
        JBR_SET(k_vol);
        JBR_SET(beta);
        JBR_SET(alpha);
        JBR_SET(alpha_is_one);
        JBR_SET(fc);
        JBR_SET(inv_veps);
        JBR_SET(stop_k);
        JBR_SET(stop_c);
        JBR_SET(leak_x);
        JBR_SET(leak_r);
        JBR_SET(rt_over_vs);
        JBR_SET(sup_area);
        JBR_SET(droop);
        JBR_SET(delay);
        JBR_SET(tau);
#undef JBR_SET
        inv_p_reg[l] = 1.0 / c.p_reg;
        inv_p_atm[l] = 1.0 / c.p_atm;
        ka[l] = c.tube.ka;
        lam[l] = c.tube.lam;
        turb[l] = c.tube.turb;
        re_k[l] = c.tube.re_k;
        tab.s_lo[l] = c.tab_s_lo;
        tab.inv_h[l] = c.tab_inv_h;
        tab.umax[l] = c.tab_umax;
        tab.b[l] = c.tab_b;
        tab.r_lin[l] = c.tab_r_lin;
        tab.tail_k[l] = c.tab_tail_k;
        tab.off[l] = c.tab_off;
        tab.imax[l] = c.tab_imax;
    }
    // Flags that skip whole terms for a block; skipping only ever drops exact zeros,
    // so a run's result does not depend on its block-mates.
    void finalise() {
        any_pow = (alpha_is_one == 0.0).any();
        any_leak_x = (leak_x > 0.0).any();
        any_leak_r = (leak_r > 0.0).any();
        any_droop = (rt_over_vs > 0.0).any();
        any_delay = (delay > 0.0).any();
        n_switches = any_delay ? kNumSwitches : (any_leak_x || any_leak_r ? kSwDRevL : kSwRevX);
    }
};

// The valve as seen by a block at one instant: cf·A_path and supply/atmosphere side.
template <int W>
struct ValveLanes {
    Vec<W> cal, cau;  // cf·A_path, m²
    Vec<W> al, au;    // A_path, m² (shared by lanes of one valve law, whatever their cf)
    Vec<W> wl, wu;    // 1 where the passage feeds from the supply, else 0
    Vec<W> x;         // spool position, m
};

template <int W>
inline void set_valve_lane(ValveLanes<W>& vl, int l, double x, const ValveState& s) {
    vl.cal[l] = s.cal;
    vl.cau[l] = s.cau;
    vl.al[l] = s.al;
    vl.au[l] = s.au;
    vl.wl[l] = s.model > 0 ? 1.0 : 0.0;
    vl.wu[l] = s.modeu > 0 ? 1.0 : 0.0;
    vl.x[l] = x;
}

template <int W>
using SwitchValues = std::array<Vec<W>, kNumSwitches>;

template <int W>
struct Deriv {
    std::array<Vec<W>, kNumStates> dy;
    Vec<W> gvl, gvu;  // valve flows into each chamber before attenuation, kg/s
};

// The switch values of the RHS at one state (see Switch); gl/gu the flows the tube sees,
// g_l/g_u the net chamber inflows, r_l/r_u the valve pressure ratios.
template <int W>
inline void switches(const BlockConst<W>& c, const std::array<Vec<W>, kNumStates>& y,
                     const ValveLanes<W>& vs, const Vec<W>& gl, const Vec<W>& gu, const Vec<W>& g_l,
                     const Vec<W>& g_u, const Vec<W>& r_l, const Vec<W>& r_u, const Vec<W>& d_l,
                     const Vec<W>& d_u, SwitchValues<W>& sw) {
    // plain lane loops with selects: GCC vectorises them (Eigen's select does not)
    const Vec<W>& z = y[S_Z];
    const Vec<W>& v = y[S_V];
    for (int l = 0; l < W; ++l) {
        sw[kSwReL][l] = c.re_k[l] * std::abs(gl[l]) - 2300.0;
        sw[kSwReU][l] = c.re_k[l] * std::abs(gu[l]) - 2300.0;
        const bool differ = c.k_in[l] != c.k_out[l];
        sw[kSwGL][l] = differ ? g_l[l] : 1.0;
        sw[kSwGU][l] = differ ? g_u[l] : 1.0;
        // r − r_lin where the passage is open and the table has a tail (r_lin < 1)
        const bool tail = c.tab.r_lin[l] < 1.0;
        const bool open_l = vs.cal[l] > 0.0, open_u = vs.cau[l] > 0.0;
        sw[kSwLinL][l] = open_l && tail ? r_l[l] - c.tab.r_lin[l] : 1.0;
        sw[kSwLinU][l] = open_u && tail ? r_u[l] - c.tab.r_lin[l] : 1.0;
        sw[kSwChokeL][l] = open_l ? r_l[l] - c.tab.b[l] : 1.0;
        sw[kSwChokeU][l] = open_u ? r_u[l] - c.tab.b[l] : 1.0;
        sw[kSwRevL][l] = open_l ? d_l[l] : 1.0;
        sw[kSwRevU][l] = open_u ? d_u[l] : 1.0;
        // in contact the unclamped force −k z − c v (bottom) or k (z − stroke) + c v (top)
        // is positive while the stop pushes; free flight is −1, so the entry (split
        // separately) is no sign change here and only the release is
        const double bottom = -c.stop_k[l] * z[l] - c.stop_c[l] * v[l];
        const double top = c.stop_k[l] * (z[l] - c.stroke[l]) + c.stop_c[l] * v[l];
        sw[kSwStop][l] = z[l] < 0.0 ? bottom : (z[l] > c.stroke[l] ? top : -1.0);
        // the friction's reversal: with a Coulomb force or α ≠ 1 the force turns by
        // 2·F_c (or with |v|^α's infinite slope) inside |v| ~ v_eps, a few µs of the step
        const bool turns = c.fc[l] > 0.0 || c.alpha_is_one[l] == 0.0;
        sw[kSwVel][l] = turns ? v[l] : 1.0;
    }
    // the leaks' switches (the block's later ones), only where some lane has a leak
    // (BlockConst::n_switches: the step plan looks at no others)
    if (c.n_switches <= kSwRevX) return;  // no lane leaks: the step plan reads none
    for (int l = 0; l < W; ++l) {
        const bool tail = c.tab.r_lin[l] < 1.0;
        const bool lx = c.leak_x[l] > 0.0, lr = c.leak_r[l] > 0.0;
        const double pl = y[S_PL][l], pu = y[S_PU][l];
        // r = min/max of the two pressures either side of each leak
        const double r_x = pl >= pu ? pu / pl : pl / pu;
        const double r_r = pu >= c.p_atm[l] ? c.p_atm[l] / pu : pu * c.inv_p_atm[l];
        sw[kSwRevX][l] = lx ? pl - pu : 1.0;
        sw[kSwLinX][l] = lx && tail ? r_x - c.tab.r_lin[l] : 1.0;
        sw[kSwChokeX][l] = lx ? r_x - c.tab.b[l] : 1.0;
        sw[kSwRevR][l] = lr ? pu - c.p_atm[l] : 1.0;
        sw[kSwLinR][l] = lr && tail ? r_r - c.tab.r_lin[l] : 1.0;
        sw[kSwChokeR][l] = lr ? r_r - c.tab.b[l] : 1.0;
    }
}

// The pressure on the far side of each passage (the supply where it feeds from it, else
// the atmosphere) and its reciprocal, per chamber.
template <int W>
struct FarSide {
    Vec<W> l, u, inv_l, inv_u;  // Pa, 1/Pa
};
template <int W>
inline FarSide<W> far_side(const BlockConst<W>& c, const ValveLanes<W>& vs, const Vec<W>& ps,
                           const Vec<W>& inv_ps) {
    return {vs.wl * ps + (1.0 - vs.wl) * c.p_atm, vs.wu * ps + (1.0 - vs.wu) * c.p_atm,
            vs.wl * inv_ps + (1.0 - vs.wl) * c.inv_p_atm,
            vs.wu * inv_ps + (1.0 - vs.wu) * c.inv_p_atm};
}

// §5 valve flows into each chamber (kg/s) at chamber pressures pl, pu, with their
// reciprocals given: inflow G(p_in → p_ch) = −G(p_ch → p_in), outflow −G(p_ch → p_atm).
// Also the delayed flows G_v(t − τ) of the tube delay (rk4.hpp).
template <int W>
inline void valve_flows(const BlockConst<W>& c, const Vec<W>& pl, const Vec<W>& pu,
                        const Vec<W>& inv_pl, const Vec<W>& inv_pu, const FarSide<W>& far,
                        const ValveLanes<W>& vs, Vec<W>& gvl, Vec<W>& gvu) {
    gvl = -valve_flow_block<W>(pl, inv_pl, far.l, far.inv_l, vs.cal, c.inv_sqrt_t, c.tab);
    gvu = -valve_flow_block<W>(pu, inv_pu, far.u, far.inv_u, vs.cau, c.inv_sqrt_t, c.tab);
}

// RHS of the model. gdl/gdu: the delayed valve flows G_v(t − τ) (used by lanes with the
// tube_delay effect on; ignored elsewhere). contact: the end-stop branch per lane
// (ContactMode, piston.hpp; 0 = decided by z). Flattened: the flow table's look-up and
// the vector math are inlined into it (a 1-lane block called them, and its chain of
// divisions, roots and look-ups is latency-bound: 2-5 % of a small batch's time).
template <int W>
[[gnu::flatten]] inline void rhs(const BlockConst<W>& c, const std::array<Vec<W>, kNumStates>& y,
                                 const ValveLanes<W>& vs, const Vec<W>& gdl, const Vec<W>& gdu,
                                 const Vec<W>& contact, Deriv<W>& out,
                                 SwitchValues<W>* sw = nullptr) {
    const Vec<W>& z = y[S_Z];
    const Vec<W>& v = y[S_V];
    const Vec<W>& pl = y[S_PL];
    const Vec<W>& pu = y[S_PU];
    const Vec<W>& ps = y[S_PS];

    // one division for both chamber pressures, reused by the flow ratios and the
    // attenuation exponent, and one for the supply pressure only with supply droop
    const Vec<W> inv_pp = (pl * pu).inverse();
    const Vec<W> inv_pl = pu * inv_pp, inv_pu = pl * inv_pp;
    const Vec<W> inv_ps = c.any_droop ? Vec<W>(ps.inverse()) : c.inv_p_reg;

    const FarSide<W> far = far_side<W>(c, vs, ps, inv_ps);
    valve_flows<W>(c, pl, pu, inv_pl, inv_pu, far, vs, out.gvl, out.gvu);

    // §5 tube attenuation, §8 tube_delay: G_ch(t) = φ·G_v(t − τ)
    Vec<W> gl = out.gvl, gu = out.gvu;
    if (c.any_delay) {
        for (int l = 0; l < W; ++l) {
            if (c.delay[l] != 0.0) {
                gl[l] = gdl[l];
                gu[l] = gdu[l];
            }
        }
    }
    Vec<W> g_l, g_u;
    attenuate<W>(gl, gu, inv_pl, inv_pu, c.ka, c.lam, c.turb, c.re_k, g_l, g_u);

    // §8 leakage
    if (c.any_leak_x) {
        const Vec<W> gx = cross_leakage<W>(pl, pu, c.leak_x, c.inv_sqrt_t, c.tab);
        g_l -= gx;
        g_u += gx;
    }
    if (c.any_leak_r) g_u -= rod_leakage<W>(pu, c.p_atm, c.leak_r, c.inv_sqrt_t, c.tab);

    // §6 chambers
    const Vec<W> vol_l = c.vd_l + c.a_l * z, vol_u = c.vd_u - c.a_u * z;  // m³
    const Vec<W> dvol_l = c.a_l * v, dvol_u = -c.a_u * v;                 // m³/s
    const Vec<W> inv_vv = (vol_l * vol_u).inverse();  // one division for both volumes
    out.dy[S_PL] = chamber_dpdt<W>(pl, vol_u * inv_vv, dvol_l, g_l, c.rt, c.k_in, c.k_out, c.k_vol);
    out.dy[S_PU] = chamber_dpdt<W>(pu, vol_l * inv_vv, dvol_u, g_u, c.rt, c.k_in, c.k_out, c.k_vol);

    // §8 supply droop (the supply sees the flow at the valve, before the tube); §9 air
    // consumption: the feed delivers the inflow passages' G_v, or with supply droop the
    // regulator's refill of the supply volume
    const Vec<W> g_out = vs.wl * out.gvl + vs.wu * out.gvu;  // kg/s
    if (c.any_droop) {
        const Vec<W> g_reg = supply_refill<W>(ps, c.p_reg, c.sup_area, c.inv_sqrt_t, c.tab);
        out.dy[S_PS] = c.rt_over_vs * (g_reg - g_out);
        out.dy[S_M] = c.droop * g_reg + (1.0 - c.droop) * g_out;
    } else {
        out.dy[S_PS].setZero();
        out.dy[S_M] = g_out;
    }

    // §7 piston
    const Vec<W> ff = friction<W>(v, c.beta, c.alpha, c.alpha_is_one, c.fc, c.inv_veps, c.any_pow);
    const Vec<W> fs = stop_force<W>(z, v, c.stop_k, c.stop_c, c.stroke, contact);
    out.dy[S_Z] = v;
    out.dy[S_V] = (pl * c.a_l - pu * c.a_u - c.p_atm * c.a_r - ff + fs) * c.inv_m - kG;
    if (sw) {  // the valve's pressure ratios again, apart: the flow loop stays vectorised
        Vec<W> r_l, r_u;
        for (int l = 0; l < W; ++l) {
            r_l[l] = pl[l] >= far.l[l] ? far.l[l] * inv_pl[l] : pl[l] * far.inv_l[l];
            r_u[l] = pu[l] >= far.u[l] ? far.u[l] * inv_pu[l] : pu[l] * far.inv_u[l];
        }
        switches<W>(c, y, vs, gl, gu, g_l, g_u, r_l, r_u, pl - far.l, pu - far.u, *sw);
    }
}

}  // namespace jbr
