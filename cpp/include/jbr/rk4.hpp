// Classical fixed-step RK4 over one block of W runs (MODEL.md §7, last paragraph).
// The spool position is a closed-form function of time (valve.hpp); the valve is
// evaluated at t + dt/2 and t + dt once per step and cached while the spool rests.
// The step plan: grid steps of dt, cut where the RHS has a kink or jump at an instant
// known in advance (RunKinks: valve kinks and the tube delay's instants), where the
// piston enters a stop (split_contacts), and where a switch of the RHS changes sign
// across a step (split_switches; graded toward a flow reversal or the friction's); a
// step on an end stop (unless the piston rests on it), or where the friction turns,
// taken as equal sub-steps (fine_).
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "model.hpp"

namespace jbr {

// Where the samples of one run go: run i writes sample k of channel c at
// chan[c][offset + k]. Channels: t, z, v, a, p_L, p_U, spool x, command, p_s, m_s.
constexpr int kNumChannels = 10;

// End-stop events (MODEL.md §9): the instant the piston enters or leaves a stop, and
// its speed there. Entries are the instants the step is split at (§7), so their time
// and speed come from the integration itself, not from the sampled z.
enum StopEventKind : int { kBottomEntry = 0, kBottomExit = 1, kTopEntry = 2, kTopExit = 3 };
struct StopEvent {
    double t;      // s
    double speed;  // |v|, m/s
    int kind;      // StopEventKind
};

struct RunSink {
    long offset = 0;
    long n_samples = 0;
    int status = 0;          // 0 ok, 1 numerical failure
    double fail_time = 0.0;  // s
    std::string message;
    std::vector<StopEvent> events;
    long n_substeps = 0;        // sub-steps of steps cut at valve kinks (§7 step plan)
    long n_contact_splits = 0;  // (sub-)steps split at a stop entry
    long n_switch_splits = 0;   // steps cut where a switch of the RHS changes sign
    long n_fine_steps = 0;      // grid steps taken as equal sub-steps (contact, friction turn)
};

// Illinois iterations locating the tube's Re = 2300 switch inside a step (rk4.hpp).
constexpr int kRefineIterations = 3;

// The valve state at the last spool position asked for: valve_state is recomputed only
// when the spool has moved (it rests most of a cycle).
struct ValveCache {
    double x = 0.0;
    bool valid = false;
    ValveState state;
    const ValveState& at(double x_new, const ValveGeometry& g) {
        if (!(x_new == x) || !valid) {
            state = valve_state(x_new, g);
            x = x_new;
            valid = true;
        }
        return state;
    }
};

template <int W>
class BlockIntegrator {
 public:
    BlockIntegrator(const std::array<const RunConst*, W>& runs,
                    const std::array<RunSink*, W>& sinks, double dt, long sample_every,
                    double* const* chan, const double* tables, bool land_kinks = true)
        : runs_(runs),
          sinks_(sinks),
          dt_(dt),
          every_(sample_every),
          chan_(chan),
          land_kinks_(land_kinks) {
        c_.tab.data = tables;
        for (int l = 0; l < W; ++l) {
            c_.set(l, *runs[l]);
            const RunConst& r = *runs[l];
            spool_[l] = Spool(r.period, r.duty, r.dead, r.travel, r.spool_time);
            // the valve law at t − τ: the same spool, its command edges τ later
            dspool_[l] = Spool(r.period, r.duty, r.dead + r.tau, r.travel, r.spool_time);
        }
        c_.finalise();
        // §7 contact sub-steps: while a lane's piston is on a stop, the stop's spring and
        // damper (rate ≈ √(k/M) + c/2M, 1.3e3 rad/s on the default rig) are far stiffer
        // than the free motion, and a grid step resolves them poorly (at dt = 2e-4, 0.26
        // rad per step: 1.4 µm in z over 13 cycles of the default rig, 0.26 µm with
        // sub-steps). A step that starts on a stop or ends on one, unless the piston
        // rests on it (kRestSpeed), is taken as m equal sub-steps, m chosen so that each
        // turns the contact's oscillation by at most kContactTheta radians, and at least
        // kContactMinSubsteps: the sub-step then shrinks with dt (bounded by the angle
        // alone it would stay at θ/rate until dt fell below it, and the error would stop
        // falling with dt).
        for (int l = 0; l < W; ++l) {
            const RunConst& r = *runs[l];
            const double rate = std::sqrt(r.stop_k * r.inv_m) + 0.5 * r.stop_c * r.inv_m;
            const double m =
                std::max(kContactMinSubsteps, std::ceil(dt_ * rate / kContactTheta - 1e-9));
            contact_m_[l] = land_kinks_ ? static_cast<int>(std::clamp(m, 1.0, 64.0)) : 1;
            inv_omega_[l] = 1.0 / std::sqrt(r.stop_k * r.inv_m);
            turns_[l] = land_kinks_ && (r.fc > 0.0 || r.alpha_is_one == 0.0);
        }
        // lanes with the same command timing and valve geometry share one valve law
        one_law_ = true;
        for (int l = 0; l < W; ++l) {
            leader_[l] = l;
            for (int m = 0; m < l; ++m)
                if (same_valve(*runs[m], *runs[l])) {
                    leader_[l] = m;
                    break;
                }
            one_law_ = one_law_ && leader_[l] == 0;
            cf_[l] = runs[l]->valve.cf;
        }
        // §7: the instants the valve law has kinks, known in advance; steps land on them
        // (on the plain grid the streams stay empty: their next instant is +inf)
        for (int l = 0; l < W && land_kinks_; ++l) {
            const RunConst& r = *runs[l];
            kinks_[l] = RunKinks(spool_[l], valve_kink_positions(r.valve, r.travel),
                                 r.delay != 0.0 ? r.tau : 0.0);
            openings_[l] = RunOpenings(spool_[l], valve_open_positions(r.travel),
                                       r.delay != 0.0 ? r.tau : 0.0);
        }
    }

    void run() {
        std::array<Vec<W>, kNumStates> y, yt;
        for (int l = 0; l < W; ++l) {
            y[S_Z][l] = runs_[l]->y0_z;
            y[S_V][l] = runs_[l]->y0_v;
            y[S_PL][l] = runs_[l]->y0_pl;
            y[S_PU][l] = runs_[l]->y0_pu;
        }
        y[S_PS] = c_.p_reg;
        y[S_M].setZero();
        long n_max = 0;
        std::array<long, W> n_end{};
        std::array<bool, W> alive{};
        for (int l = 0; l < W; ++l) {
            n_end[l] = sinks_[l] ? (sinks_[l]->n_samples - 1) * every_ : 0;
            alive[l] = sinks_[l] != nullptr;
            n_max = std::max(n_max, n_end[l]);
        }
        if (c_.any_delay) {
            const double tau_max = c_.tau.maxCoeff();
            hpl_.reset(static_cast<int>(std::ceil(tau_max / dt_)) + 5);  // + the cubic's reach
            hpu_.reset(hpl_.cap);
            hps_.reset(hpl_.cap);
        }
        // the step's start and end: the valve, the RHS (the end's is the next step's first
        // stage) and its switches; swapped, not copied, from step to step
        ValveLanes<W> vbuf[2], vh;
        Deriv<W> kbuf[2];
        SwitchValues<W> swbuf[2];
        ValveLanes<W>*v0p = &vbuf[0], *vnp = &vbuf[1];
        Deriv<W>*k1p = &kbuf[0], *knp = &kbuf[1];
        SwitchValues<W>*sw0p = &swbuf[0], *sw1p = &swbuf[1];
        valve_at(0.0, *v0p);
        Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
        const Vec<W> auto_mode = Vec<W>::Zero();
        // the switches are evaluated only for the step plan that cuts at them
        delayed_lanes(Vec<W>::Zero(), gdl, gdu, false, land_kinks_ ? sw0p : nullptr);
        rhs<W>(c_, y, *v0p, gdl, gdu, auto_mode, *k1p, land_kinks_ ? sw0p : nullptr);
        for (long n = 0;; ++n) {
            const ValveLanes<W>& v0 = *v0p;
            ValveLanes<W>& vn = *vnp;
            const Deriv<W>& k1 = *k1p;
            Deriv<W>& kn = *knp;
            const SwitchValues<W>& sw0 = *sw0p;
            SwitchValues<W>& sw1 = *sw1p;
            const double t = static_cast<double>(n) * dt_;
            if (c_.any_delay) {
                for (int l = 0; l < W; ++l) {
                    dspool_[l].at(t);  // the step's queries are at t or later
                    hpl_.store(n, l, y[S_PL][l]);
                    hpu_.store(n, l, y[S_PU][l]);
                    hps_.store(n, l, y[S_PS][l]);
                }
            }
            if (n % every_ == 0) record(n / every_, t, y, k1, v0, alive);
            if (n >= n_max) break;
            const double th = t + 0.5 * dt_;
            const double tn = static_cast<double>(n + 1) * dt_;
            const std::array<Spool, W> spool_at_t = spool_;
            valve_at(th, vh);
            valve_at(tn, vn);
            stages(y, k1, Vec<W>::Constant(dt_), Vec<W>::Constant(th), Vec<W>::Constant(tn), vh, vn,
                   auto_mode, yt);
            std::array<bool, W> kinked{}, plain{};
            bool any_kink = false;
            const double eps = 1e-6 * dt_;  // a kink this close to the grid is on it
            for (int l = 0; l < W; ++l) {
                RunKinks& ks = kinks_[l];
                while (ks.peek() <= t + eps) ks.pop();
                while (openings_[l].peek() <= t + eps) openings_[l].pop();
                // in contact at the step's start, or entering a stop by its plain end, and
                // not resting on it
                const double z0 = y[S_Z][l], z1 = yt[S_Z][l], top = c_.stroke[l];
                const bool contact = z0 < 0.0 || z0 > top || z1 < 0.0 || z1 > top;
                fine_[l] =
                    contact && contact_m_[l] > 1 && !resting(l, y, yt, k1) ? contact_m_[l] : 1;
                // the friction's turn (|v| within a few v_eps, where tanh(v/v_eps) turns)
                // outlasts the step in which v crosses 0, which split_switches grades
                // toward the crossing: the steps it spans are taken as sub-steps too (at
                // dt = 2e-4 a crossing at 0.975 of its step left the rest of the turn to
                // one plain step: coulomb_friction 3.1 µm in z over 13 cycles, 0.24 µm)
                if (turns_[l] &&
                    std::min(std::abs(y[S_V][l]), std::abs(yt[S_V][l])) * c_.inv_veps[l] <
                        kTurnVeps)
                    fine_[l] = std::max(fine_[l], kTurnSubsteps);
                if (fine_[l] > 1 && alive[l] && sinks_[l]) ++sinks_[l]->n_fine_steps;
                kinked[l] = alive[l] && (ks.peek() < tn - eps || fine_[l] > 1);
                plain[l] = alive[l] && !kinked[l];
                any_kink = any_kink || kinked[l];
            }
            std::array<bool, W> entered{};
            split_contacts(y, Vec<W>::Constant(t), Vec<W>::Constant(tn), yt, spool_at_t, plain,
                           &entered);
            if (any_kink) segmented_step(t, tn, y, yt, spool_at_t, kinked, k1, sw0);
            // the RHS at the step's end is the next step's first stage; where one of its
            // switches changed sign across a plain step, the step is redone, cut there
            delayed_lanes(Vec<W>::Constant(tn), gdl, gdu, false, land_kinks_ ? &sw1 : nullptr);
            rhs<W>(c_, yt, vn, gdl, gdu, auto_mode, kn, land_kinks_ ? &sw1 : nullptr);
            std::array<bool, W> crossed{};
            if (land_kinks_ && crossings(plain, entered, sw0, sw1, crossed)) {
                split_switches(Vec<W>::Constant(t), Vec<W>::Constant(tn), y, yt, spool_at_t,
                               crossed, sw0, sw1);
                rhs<W>(c_, yt, vn, gdl, gdu, auto_mode, kn, &sw1);
            }
            record_exits(t, y, yt, alive);
            bool any_alive = false;
            // x·0 is 0 for a finite x and NaN otherwise: one vector pass for all states
            Vec<W> nonfinite = yt[0] * 0.0;
            for (int s = 1; s < kNumStates; ++s) nonfinite += yt[s] * 0.0;
            // a pressure at or below 0, or above kBlowUpRatio times the supply's (no
            // compression of the rig's chambers comes near it; a step beyond a stiff
            // mode's stability can overshoot to 1e177 Pa and stay finite and positive)
            const Vec<W> p_min = yt[S_PL].min(yt[S_PU]).min(yt[S_PS]);
            const Vec<W> p_max = yt[S_PL].max(yt[S_PU]).max(yt[S_PS]);
            const Vec<W> p_cap = kBlowUpRatio * c_.p_reg;
            bool all_alive = true;
            for (int l = 0; l < W; ++l) {
                if (alive[l] && !(nonfinite[l] == 0.0 && p_min[l] > 0.0 && p_max[l] < p_cap[l])) {
                    alive[l] = false;
                    fail(l, tn, y, yt);
                }
                all_alive = all_alive && alive[l];
                any_alive = any_alive || (alive[l] && n + 1 <= n_end[l]);
            }
            if (all_alive) {  // the common case: whole arrays, not lane by lane
                y = yt;
            } else {
                for (int l = 0; l < W; ++l)
                    if (alive[l])
                        for (int s = 0; s < kNumStates; ++s) y[s][l] = yt[s][l];
            }
            if (!any_alive) break;
            std::swap(v0p, vnp);
            std::swap(k1p, knp);
            std::swap(sw0p, sw1p);
        }
    }

 private:
    // Where a lane's piston enters an end stop during its step from t0 to t1 (y0 → y1;
    // the damping term makes the stop force jump there), redo that lane's step as two
    // RK4 sub-steps split at the crossing: free up to it, in contact after it. The
    // crossing is located on a free-flight step over the whole interval (the step that
    // found the entry felt the stop force at its later stages, so its end is not the
    // smooth motion the interpolant assumes: at dt = 1e-4 that misplaced the split by
    // microseconds and the jump c·|v| turned it into 0.3 mm/s of velocity). The result
    // is then continuous in the parameters, and the integrator keeps its accuracy
    // across impacts. Other lanes keep their step.
    void split_contacts(const std::array<Vec<W>, kNumStates>& y0, const Vec<W>& t0,
                        const Vec<W>& t1, std::array<Vec<W>, kNumStates>& y1,
                        const std::array<Spool, W>& spool_at_t, const std::array<bool, W>& lanes,
                        std::array<bool, W>* entered = nullptr) {
        // no lane ends the step beyond a stop: nothing can have entered one
        if (y1[S_Z].minCoeff() >= 0.0 && (y1[S_Z] - c_.stroke).maxCoeff() <= 0.0) return;
        const Vec<W> h = t1 - t0;
        Vec<W> h1 = h, mode1 = Vec<W>::Zero(), mode2 = Vec<W>::Zero();
        bool any = false;
        std::array<bool, W> split{};
        for (int l = 0; l < W; ++l) {
            const double z0 = y0[S_Z][l], z1 = y1[S_Z][l], top = c_.stroke[l];
            const bool bottom = z0 >= 0.0 && z1 < 0.0;
            const bool upper = z0 <= top && z1 > top;
            if (!lanes[l] || !(bottom || upper) || !std::isfinite(z1)) continue;
            mode1[l] = kContactFree;
            mode2[l] = bottom ? kContactBottom : kContactTop;
            split[l] = any = true;
            if (entered) (*entered)[l] = true;
            if (sinks_[l]) ++sinks_[l]->n_contact_splits;
        }
        if (!any) return;
        std::array<Vec<W>, kNumStates> yf;
        spool_ = spool_at_t;  // the spool law is replayed from t, lane by lane
        substep(y0, t0, h, t1, mode1, yf);
        for (int l = 0; l < W; ++l) {
            if (!split[l]) continue;
            const double level = mode2[l] == kContactBottom ? 0.0 : c_.stroke[l];
            const double z0 = y0[S_Z][l], d0 = y0[S_V][l] * h[l];
            const bool free_crosses = (z0 - level) * (yf[S_Z][l] - level) <= 0.0;
            const auto& ye = free_crosses ? yf : y1;  // free flight always goes further
            h1[l] = crossing(z0, ye[S_Z][l], d0, ye[S_V][l] * h[l], level) * h[l];
        }
        if (!any) return;
        spool_ = spool_at_t;  // the spool law is replayed from t, lane by lane
        const Vec<W> tm = t0 + h1;
        std::array<Vec<W>, kNumStates> ya, yb;
        substep(y0, t0, h1, tm, mode1, ya);
        substep(ya, tm, h - h1, t1, mode2, yb);
        for (int l = 0; l < W; ++l) {
            if (!split[l]) continue;
            for (int s = 0; s < kNumStates; ++s) y1[s][l] = yb[s][l];
            if (sinks_[l])  // §9 impact: the entry speed at the split instant
                sinks_[l]->events.push_back(
                    {tm[l], std::abs(ya[S_V][l]),
                     mode2[l] == kContactBottom ? kBottomEntry : kTopEntry});
        }
    }

    // Whether lane l's piston rests on a stop over its plain step y → yt (k1: the RHS at
    // y): on the same stop at both ends, with the contact oscillation's speed amplitude
    // √(v² + (a/ω)²) at the start and |v| at the end below kRestSpeed.
    bool resting(int l, const std::array<Vec<W>, kNumStates>& y,
                 const std::array<Vec<W>, kNumStates>& yt, const Deriv<W>& k1) const {
        const double z0 = y[S_Z][l], z1 = yt[S_Z][l], top = c_.stroke[l];
        const double v0 = y[S_V][l], a0 = k1.dy[S_V][l] * inv_omega_[l];
        return ((z0 < 0.0 && z1 < 0.0) || (z0 > top && z1 > top)) &&
               v0 * v0 + a0 * a0 < kRestSpeed * kRestSpeed && std::abs(yt[S_V][l]) < kRestSpeed;
    }

    // Where the cubic Hermite interpolant of z over a step (ends z0, z1; slopes times the
    // step d0 = v0·h, d1 = v1·h) crosses level c, as a fraction of the step: a
    // safeguarded Newton iteration from the linear estimate. The interpolant is 4th-order
    // accurate, so the contact split lands where RK4's own solution crosses, to O(h⁴);
    // linear interpolation of z alone misplaces it by O(h²) and the damping force's jump
    // c·|v| turns that into an error of the same order in v.
    static double crossing(double z0, double z1, double d0, double d1, double c) {
        auto f = [&](double s, double& df) {
            const double s2 = s * s, s3 = s2 * s;
            df = (6.0 * s2 - 6.0 * s) * z0 + (3.0 * s2 - 4.0 * s + 1.0) * d0 +
                 (6.0 * s - 6.0 * s2) * z1 + (3.0 * s2 - 2.0 * s) * d1;
            return (2.0 * s3 - 3.0 * s2 + 1.0) * z0 + (s3 - 2.0 * s2 + s) * d0 +
                   (3.0 * s2 - 2.0 * s3) * z1 + (s3 - s2) * d1 - c;
        };
        double lo = 0.0, hi = 1.0;  // f(lo) and f(hi) have opposite signs (z0 - c, z1 - c)
        const bool falling = z0 - c > z1 - c;
        double s = std::clamp((z0 - c) / (z0 - z1), 0.0, 1.0);
        for (int it = 0; it < 30; ++it) {
            double df;
            const double fs = f(s, df);
            if (fs == 0.0) break;
            ((fs > 0.0) == falling ? lo : hi) = s;
            double sn = s - fs / df;
            if (!(sn > lo && sn < hi)) sn = 0.5 * (lo + hi);
            if (std::abs(sn - s) <= 1e-15) {
                s = sn;
                break;
            }
            s = sn;
        }
        return std::clamp(s, 0.0, 1.0);
    }

    // Lanes whose plain step (no valve kink, no stop entry) saw a switch of the RHS change
    // sign between its start (sw0) and end (sw1); true if there is any. One branch-free
    // pass over the signs of all switches (on raw pointers: through Eigen's operator[]
    // GCC compared lane by lane); the rules of changed() are read only for the lanes
    // where some switch changed sign, which are few.
    bool crossings(const std::array<bool, W>& plain, const std::array<bool, W>& entered,
                   const SwitchValues<W>& sw0, const SwitchValues<W>& sw1,
                   std::array<bool, W>& crossed) const {
        // integer masks: GCC keeps them in registers and compares four lanes at a time
        // (a double count stored back to memory per switch ran lane by lane: 6 % of a
        // large batch's CPU)
        std::int64_t flips[W] = {};
        for (int j = 0; j < c_.n_switches; ++j) {
            const double* a = sw0[j].data();
            const double* b = sw1[j].data();
            for (int l = 0; l < W; ++l)
                flips[l] |=
                    static_cast<std::int64_t>(a[l] > 0.0) ^ static_cast<std::int64_t>(b[l] > 0.0);
        }
        bool any = false;
        for (int l = 0; l < W; ++l) {
            crossed[l] = false;
            if (flips[l] == 0 || !plain[l] || entered[l]) continue;
            for (int j = 0; j < c_.n_switches && !crossed[l]; ++j)
                crossed[l] = changed(j, l, sw0, sw1);
            any = any || crossed[l];
        }
        return any;
    }

    // Whether switch j of lane l counts as changed across a step with switch values sw0,
    // sw1 at its ends: a sign change, and for the valve's switches (r − r_lin, r − b,
    // p_ch − p_far) only with the passage open at both ends (r − b < 1; a passage opens
    // or closes at an instant known in advance, landed on, not at a switch). A valve
    // flow's reversal counts only if not both ends are inside the linear tail (r >
    // r_lin): there the flow is linear in p_ch − p_far, smooth through its reversal,
    // and a pressure that settles in the tail (a chamber venting to atmosphere) would
    // cross it again and again. Where a reversal counts, the same side's r − r_lin
    // does not: the reversal's graded cut covers the tail around it. The net inflow's
    // sign (k_in ↔ k_out) counts only where it is nonzero at both ends: it is exactly 0
    // while the passage is closed and no leak flows, and a passage opens at an instant
    // landed on (the side of which that instant falls on is rounding).
    static bool valve_switch(int j) {
        return j == kSwGL || j == kSwGU || j == kSwLinL || j == kSwLinU || j == kSwChokeL ||
               j == kSwChokeU || j == kSwRevL || j == kSwRevU;
    }
    static bool leak_switch(int j) { return j >= kSwRevX && j <= kSwChokeR; }
    static bool delayed_switch(int j) { return j >= kSwDRevL && j <= kSwDChokeU; }
    static bool graded_switch(int j) {
        return j == kSwVel || j == kSwRevL || j == kSwRevU || j == kSwRevX || j == kSwRevR ||
               j == kSwDRevL || j == kSwDRevU;
    }
    // The reversal and tail rules of one flow's switches (rev: p_ch − p_far or the
    // leak's pressure difference, lin: r − r_lin), for switch j of it that changed sign.
    bool flow_rule(int j, int l, int rev, int lin, const SwitchValues<W>& sw0,
                   const SwitchValues<W>& sw1) const {
        const bool tail = c_.tab.r_lin[l] < 1.0;
        const bool in_tail = tail && sw0[lin][l] > 0.0 && sw1[lin][l] > 0.0;
        const bool reversal = (sw0[rev][l] > 0.0) != (sw1[rev][l] > 0.0) && !in_tail;
        if (j == rev) return reversal;
        if (j == lin) return !reversal;
        return true;
    }
    bool changed(int j, int l, const SwitchValues<W>& sw0, const SwitchValues<W>& sw1) const {
        const bool sign = (sw0[j][l] > 0.0) != (sw1[j][l] > 0.0);
        if (leak_switch(j) && sign) {  // a leak is open throughout: only the flow's rules
            const bool cross = j <= kSwChokeX;
            return flow_rule(j, l, cross ? kSwRevX : kSwRevR, cross ? kSwLinX : kSwLinR, sw0, sw1);
        }
        if (delayed_switch(j) && sign) {  // the delayed valve flow: the valve's rules
            const bool lower = j == kSwDRevL || j == kSwDLinL || j == kSwDChokeL;
            const int choke = lower ? kSwDChokeL : kSwDChokeU;
            if (!(sw0[choke][l] < 1.0 && sw1[choke][l] < 1.0)) return false;  // not open
            return flow_rule(j, l, lower ? kSwDRevL : kSwDRevU, lower ? kSwDLinL : kSwDLinU, sw0,
                             sw1);
        }
        if (!valve_switch(j) || !sign) return sign;
        const bool lower = j == kSwGL || j == kSwLinL || j == kSwChokeL || j == kSwRevL;
        const int choke = lower ? kSwChokeL : kSwChokeU;
        if (j == kSwGL || j == kSwGU) return sw0[j][l] != 0.0 && sw1[j][l] != 0.0;
        if (!(sw0[choke][l] < 1.0 && sw1[choke][l] < 1.0)) return false;  // not open
        return flow_rule(j, l, lower ? kSwRevL : kSwRevU, lower ? kSwLinL : kSwLinU, sw0, sw1);
    }

    // Redo the step of each crossed lane as two RK4 sub-steps cut where its first switch
    // changes sign, or graded sub-steps around a reversal (a flow's or the friction's),
    // which comes first whatever its place in the step: its √(1 − r) turn inside one
    // sub-step costs far more than a kink or the Re jump does (a cut at the Re switch
    // just before a valve flow's reversal left the reversal to one sub-step: rod_leakage
    // 8.8 Pa in p_L in that step at dt = 2.5e-4, 1.04 µm in z over 13 cycles; 0.37 µm
    // with the reversal graded). The instant is the root of the switch along the step:
    // linear interpolation between the ends for a kink of the RHS (an error of O(h²) in
    // the instant costs O(h⁴) there), refined by Illinois regula falsi on sub-steps for
    // the tube's Re switch, where the RHS itself jumps. Other lanes keep their step.
    void split_switches(const Vec<W>& t0, const Vec<W>& t1, const std::array<Vec<W>, kNumStates>& y,
                        std::array<Vec<W>, kNumStates>& yt, const std::array<Spool, W>& spool_at_t,
                        const std::array<bool, W>& lanes, const SwitchValues<W>& sw0,
                        const SwitchValues<W>& sw1) {
        Vec<W> th = Vec<W>::Ones(), lo = Vec<W>::Zero(), hi = Vec<W>::Ones();
        Vec<W> slo = Vec<W>::Ones(), shi = -Vec<W>::Ones();
        std::array<int, W> which{};
        std::array<bool, W> refine{};
        bool any_refine = false;
        for (int l = 0; l < W; ++l) {
            if (!lanes[l]) continue;
            double best = 2.0;
            bool graded = false;
            for (int j = 0; j < c_.n_switches; ++j) {
                const double a = sw0[j][l], b = sw1[j][l];
                if (!changed(j, l, sw0, sw1)) continue;
                const double f = a / (a - b);
                const bool g = graded_switch(j);
                if ((g && !graded) || (g == graded && f < best)) {
                    best = f;
                    which[l] = j;
                    graded = g;
                }
            }
            th[l] = std::clamp(best, 1e-6, 1.0 - 1e-6);
            slo[l] = sw0[which[l]][l];
            shi[l] = sw1[which[l]][l];
            refine[l] = which[l] == kSwReL || which[l] == kSwReU;
            any_refine = any_refine || refine[l];
            if (sinks_[l]) ++sinks_[l]->n_switch_splits;
        }
        const Vec<W> h = t1 - t0;
        const Vec<W> auto_mode = Vec<W>::Zero();
        std::array<Vec<W>, kNumStates> ya, yb;
        auto cut = [&]() {  // the first sub-step's length per lane (full for other lanes)
            Vec<W> h1 = h;
            for (int l = 0; l < W; ++l)
                if (lanes[l]) h1[l] = th[l] * h[l];
            return h1;
        };
        int side[W] = {};
        for (int it = 0; any_refine && it < kRefineIterations; ++it) {
            spool_ = spool_at_t;
            const Vec<W> h1 = cut(), tm = t0 + h1;
            substep(y, t0, h1, tm, auto_mode, ya);
            ValveLanes<W> vm;
            valve_at_lanes(tm, vm);
            Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
            Deriv<W> km;
            SwitchValues<W> swm;
            delayed_lanes(tm, gdl, gdu, kLeft, &swm);
            rhs<W>(c_, ya, vm, gdl, gdu, auto_mode, km, &swm);
            for (int l = 0; l < W; ++l) {
                if (!refine[l]) continue;
                const double s = swm[which[l]][l];
                if (s == 0.0) {
                    lo[l] = hi[l] = th[l];
                    continue;
                }
                if ((s > 0.0) == (slo[l] > 0.0)) {
                    lo[l] = th[l];
                    slo[l] = s;
                    if (side[l] == -1) shi[l] *= 0.5;  // Illinois: the stale end is halved
                    side[l] = -1;
                } else {
                    hi[l] = th[l];
                    shi[l] = s;
                    if (side[l] == 1) slo[l] *= 0.5;
                    side[l] = 1;
                }
                if (hi[l] > lo[l])
                    th[l] = std::clamp(lo[l] + (hi[l] - lo[l]) * slo[l] / (slo[l] - shi[l]), lo[l],
                                       hi[l]);
            }
        }
        // the sub-steps: two, cut at the instant; at the friction's reversal and at a
        // valve flow's reversal eight, graded by halves toward it from both sides
        // (kVelCuts): the turn of tanh(v/v_eps), and ψ's √(1 − r) on both sides of its
        // linear tail (|1 − r| < 1 − r_lin, tens of µs), are far shorter than a step and
        // their derivatives are large there. (A step can hold the whole tail: r − r_lin
        // then has the same sign at both ends, and only p_ch − p_far shows the reversal.
        // Cut there, iso6358-leaks at dt = 2e-4 went from 1.25 to 0.22 µm in z over 13
        // cycles, cross_leakage from 0.93 to 0.32 µm.)
        std::array<std::array<double, kVelCuts.size()>, W> cuts{};
        std::array<int, W> n_cut{};
        int n_max = 0;
        for (int l = 0; l < W; ++l) {
            if (!lanes[l]) continue;
            const double a = th[l];
            if (graded_switch(which[l])) {
                for (size_t k = 0; k < kVelCuts.size(); ++k)
                    cuts[l][k] =
                        kVelCuts[k] <= 1.0 ? a * kVelCuts[k] : a + (1.0 - a) * (kVelCuts[k] - 1.0);
                n_cut[l] = static_cast<int>(kVelCuts.size());
            } else {
                cuts[l][0] = a;
                cuts[l][1] = 1.0;
                n_cut[l] = 2;
            }
            n_max = std::max(n_max, n_cut[l]);
        }
        spool_ = spool_at_t;
        ya = y;
        for (int k = 0; k < n_max; ++k) {
            // lanes past their last sub-step (and the others) take an empty one at t1
            Vec<W> ta = t1, tb = t1;
            for (int l = 0; l < W; ++l) {
                if (k >= n_cut[l]) continue;
                ta[l] = k == 0 ? t0[l] : t0[l] + cuts[l][k - 1] * h[l];
                tb[l] = k + 1 == n_cut[l] ? t1[l] : t0[l] + cuts[l][k] * h[l];
            }
            substep(ya, ta, tb - ta, tb, auto_mode, yb);
            for (int l = 0; l < W; ++l)
                if (k < n_cut[l])
                    for (int s = 0; s < kNumStates; ++s) ya[s][l] = yb[s][l];
        }
        for (int l = 0; l < W; ++l)
            if (lanes[l])
                for (int s = 0; s < kNumStates; ++s) yt[s][l] = ya[s][l];
    }

    // the friction reversal's sub-step ends, as fractions: up to 1 of the way to the
    // instant, beyond 1 of the way from it to the step's end (1 + f)
    static constexpr std::array<double, 8> kVelCuts = {0.5,   0.75, 0.875, 1.0,
                                                       1.125, 1.25, 1.5,   2.0};

    // §7: a lane whose step from t to tn contains instants where the valve law has a
    // kink (kinks_) takes it as a chain of RK4 sub-steps that land on each of them, each
    // sub-step split again where the piston enters a stop, or else (with the step plan)
    // cut where a switch of the RHS changes sign across it, as a plain step is: a stop
    // release or a choke transition inside a kinked step is no rarer than inside a plain
    // one (iso6358-leaks at dt = 1e-4: the bottom stop's release in the step where the
    // spool reaches its end, 1.5 µm in z over 13 cycles uncut). k_start, sw_start: the
    // RHS and its switches at t (the grid step's first stage). The RHS at a sub-step's
    // end, evaluated for its switches, is the next sub-step's first stage (the same
    // state, instant and valve: the same bits). Other lanes keep their step.
    void segmented_step(double t, double tn, const std::array<Vec<W>, kNumStates>& y,
                        std::array<Vec<W>, kNumStates>& yt, const std::array<Spool, W>& spool_at_t,
                        const std::array<bool, W>& lanes, const Deriv<W>& k_start,
                        const SwitchValues<W>& sw_start) {
        spool_ = spool_at_t;
        std::array<Vec<W>, kNumStates> cur = y, nxt;
        std::array<bool, W> todo = lanes;
        Vec<W> t0 = Vec<W>::Constant(t);
        const double eps = 1e-6 * dt_;
        SwitchValues<W> swa = sw_start, swb;
        Deriv<W> ka = k_start, kb;
        std::array<size_t, W> next{};
        for (int l = 0; l < W; ++l)
            if (todo[l]) sub_step_ends(l, t, tn, eps);
        for (bool more = true; more;) {
            Vec<W> t1 = Vec<W>::Constant(tn);
            for (int l = 0; l < W; ++l)
                if (todo[l]) t1[l] = ends_[l][next[l]++];
            // lanes already done take a dummy full step that is thrown away
            for (int l = 0; l < W; ++l)
                if (!todo[l]) t0[l] = t;
            {
                const Vec<W> h = t1 - t0, tb = t0 + 0.5 * h;
                ValveLanes<W> vb, vc;
                valve_at_lanes(tb, vb);
                valve_at_lanes(t1, vc);
                stages(cur, ka, h, tb, t1, vb, vc, Vec<W>::Zero(), nxt);
            }
            // split_contacts replays the spool from spool_at_t (monotone in time per lane)
            std::array<bool, W> entered{};
            split_contacts(cur, t0, t1, nxt, spool_at_t, todo, &entered);
            // (only the step plan has kinks, so the switches are always wanted here)
            rhs_at(t1, nxt, kb, swb);
            std::array<bool, W> crossed{};
            if (crossings(todo, entered, swa, swb, crossed)) {
                split_switches(t0, t1, cur, nxt, spool_at_t, crossed, swa, swb);
                rhs_at(t1, nxt, kb, swb);
            }
            more = false;
            for (int l = 0; l < W; ++l) {
                if (!todo[l]) continue;
                if (sinks_[l]) ++sinks_[l]->n_substeps;
                for (int s = 0; s < kNumStates; ++s) cur[s][l] = nxt[s][l];
                for (int j = 0; j < c_.n_switches; ++j) swa[j][l] = swb[j][l];
                for (int s = 0; s < kNumStates; ++s) ka.dy[s][l] = kb.dy[s][l];
                ka.gvl[l] = kb.gvl[l];
                ka.gvu[l] = kb.gvu[l];
                if (t1[l] >= tn) {
                    todo[l] = false;
                    for (int s = 0; s < kNumStates; ++s) yt[s][l] = cur[s][l];
                } else {
                    more = true;
                }
            }
            t0 = t1;
        }
    }

    // The ends of lane l's sub-steps over the step from t to tn (ends_[l]): each instant
    // known in advance inside it (the kinks inside the step are used up here) and, with
    // equal sub-steps (fine_), the step's grid of dt / m, whichever comes first; then
    // where a passage opens (closes) at one of those instants, three more ends graded by
    // halves from it toward the next end (from the one before toward it), kOpenCuts: the
    // passage's area grows as (t − t_open)^1.5 and RK4 keeps its order only on a
    // sub-step that holds little of that (coulomb_friction at dt = 1/3000 s: 1.25 µm in z
    // over 13 cycles with the instant landed on alone, 0.75 graded).
    void sub_step_ends(int l, double t, double tn, double eps) {
        std::vector<double>& ends = ends_[l];
        ends.clear();
        std::array<std::pair<double, int>, 8> graded{};  // (end, side) where a passage turns
        int n_graded = 0;
        RunKinks& ks = kinks_[l];
        RunOpenings& op = openings_[l];
        for (double c0 = t; c0 < tn;) {
            double tf = tn;  // the next equal sub-step's end (fine_), on the grid of dt / m
            if (fine_[l] > 1) {
                const double hf = dt_ / fine_[l];
                const double k = std::floor((c0 - t) / hf + 1e-6) + 1.0;
                tf = t + k * hf;
                if (tf > tn - eps) tf = tn;
            }
            if (ks.peek() < tn - eps && ks.peek() <= tf + eps) {
                c0 = ks.peek();
                ks.pop();
                while (op.peek() < c0 - eps) op.pop();
                if (std::abs(op.peek() - c0) <= eps) {
                    if (n_graded < static_cast<int>(graded.size()))
                        graded[n_graded++] = {c0, op.side()};
                    op.pop();
                }
            } else {
                c0 = tf;
            }
            ends.push_back(c0);
        }
        if (n_graded == 0) return;
        const size_t n = ends.size();
        for (size_t q = 0; q < n; ++q) {
            int side = 0;
            for (int g = 0; g < n_graded; ++g)
                if (graded[g].first == ends[q]) side = graded[g].second;
            if (side < 0) {
                const double prev = q > 0 ? ends[q - 1] : t;
                for (auto it = kOpenCuts.rbegin(); it != kOpenCuts.rend(); ++it)
                    ends.push_back(prev + (ends[q] - prev) * (1.0 - *it));
            } else if (side > 0) {
                const double nxt = q + 1 < n ? ends[q + 1] : tn;
                for (double c : kOpenCuts) ends.push_back(ends[q] + (nxt - ends[q]) * c);
            }
        }
        std::sort(ends.begin(), ends.end());
        ends.erase(std::unique(ends.begin(), ends.end()), ends.end());
    }

    // The RHS and its switches at per-lane instants t and states y (the delayed flow
    // from the right, as at a step's start: a sub-step's first stage).
    void rhs_at(const Vec<W>& t, const std::array<Vec<W>, kNumStates>& y, Deriv<W>& d,
                SwitchValues<W>& sw) {
        ValveLanes<W> v;
        valve_at_lanes(t, v);
        Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
        delayed_lanes(t, gdl, gdu, false, &sw);
        rhs<W>(c_, y, v, gdl, gdu, Vec<W>::Zero(), d, &sw);
    }

    // Where a lane's piston leaves a stop during the step (no force jump there, so no
    // split), its instant by linear interpolation of z, for the contact intervals of §9.
    void record_exits(double t, const std::array<Vec<W>, kNumStates>& y,
                      const std::array<Vec<W>, kNumStates>& yt, const std::array<bool, W>& alive) {
        // no lane starts the step beyond a stop: nothing can leave one
        if (y[S_Z].minCoeff() >= 0.0 && (y[S_Z] - c_.stroke).maxCoeff() <= 0.0) return;
        for (int l = 0; l < W; ++l) {
            const double z0 = y[S_Z][l], z1 = yt[S_Z][l], top = c_.stroke[l];
            const bool bottom = z0 < 0.0 && z1 >= 0.0;
            const bool upper = z0 > top && z1 <= top;
            if (!sinks_[l] || !alive[l] || !(bottom || upper)) continue;
            const double theta = bottom ? -z0 / (z1 - z0) : (z0 - top) / (z0 - z1);
            const double te = t + std::clamp(theta, 0.0, 1.0) * dt_;
            const double ve = y[S_V][l] + theta * (yt[S_V][l] - y[S_V][l]);
            sinks_[l]->events.push_back({te, std::abs(ve), bottom ? kBottomExit : kTopExit});
        }
    }

    // Stages 2-4 of classical RK4 from y with stage 1 given (k1), step h, mid-step time
    // tb and end time tc per lane, and the valve at tb and tc.
    void stages(const std::array<Vec<W>, kNumStates>& y, const Deriv<W>& k1, const Vec<W>& h,
                const Vec<W>& tb, const Vec<W>& tc, const ValveLanes<W>& vb,
                const ValveLanes<W>& vc, const Vec<W>& mode, std::array<Vec<W>, kNumStates>& out) {
        Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
        Deriv<W> k2, k3, k4;
        std::array<Vec<W>, kNumStates> ys;
        // without supply droop in the block p_s stays at the regulated pressure (its
        // derivative is an exact 0), so its updates are skipped
        const bool ps = c_.any_droop;
        auto upd = [&](const Vec<W>& f, const Deriv<W>& k) {
            for (int s = 0; s < kNumStates; ++s)
                if (s != S_PS || ps) ys[s] = y[s] + f * k.dy[s];
        };
        ys[S_PS] = y[S_PS];
        upd(0.5 * h, k1);
        delayed_lanes(tb, gdl, gdu);
        rhs<W>(c_, ys, vb, gdl, gdu, mode, k2);
        upd(0.5 * h, k2);
        rhs<W>(c_, ys, vb, gdl, gdu, mode, k3);
        upd(h, k3);
        delayed_lanes(tc, gdl, gdu, kLeft);
        rhs<W>(c_, ys, vc, gdl, gdu, mode, k4);
        const Vec<W> h6 = h / 6.0;
        for (int s = 0; s < kNumStates; ++s) {
            if (s == S_PS && !ps) {
                out[s] = y[s];
                continue;
            }
            out[s] = y[s] + h6 * (k1.dy[s] + 2.0 * k2.dy[s] + 2.0 * k3.dy[s] + k4.dy[s]);
        }
    }

    // One RK4 step per lane from t0 with step h (per lane), ending at t_end (per lane).
    void substep(const std::array<Vec<W>, kNumStates>& y, const Vec<W>& t0, const Vec<W>& h,
                 const Vec<W>& t_end, const Vec<W>& mode, std::array<Vec<W>, kNumStates>& out) {
        ValveLanes<W> va, vb, vc;
        Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
        const Vec<W> tb = t0 + 0.5 * h;
        Deriv<W> k1;
        valve_at_lanes(t0, va);
        valve_at_lanes(tb, vb);
        valve_at_lanes(t_end, vc);
        delayed_lanes(t0, gdl, gdu);
        rhs<W>(c_, y, va, gdl, gdu, mode, k1);
        stages(y, k1, h, tb, t_end, vb, vc, mode, out);
    }

    // The valve per lane at per-lane instants; a lane that shares its leader's valve law
    // (leader_) and instant copies it (the same arithmetic, the same bits).
    void valve_at_lanes(const Vec<W>& t, ValveLanes<W>& out) {
        if (one_law_) {
            bool same_t = true;
            for (int l = 1; l < W; ++l) same_t = same_t && t[l] == t[0];
            if (same_t) {
                valve_lane(0, t[0], out);
                broadcast_valve(out);
                return;
            }
        }
        for (int l = 0; l < W; ++l) {
            const int m = leader_[l];
            if (m != l && t[m] == t[l]) {
                share_valve(l, m, out);
            } else {
                valve_lane(l, t[l], out);
            }
        }
    }

    // The delayed flows at t per lane. The delayed flow jumps at t = tau (0 before, the
    // flow of t = 0 after; a step lands there): a stage at the end of a step takes the
    // value from the left (kLeft), every other stage from the right.
    static constexpr bool kLeft = true;
    // With sw, also the delayed flow's switches (kSwDRevL …, +1 where a lane has no
    // delay, before t = τ, or where its passage at t − τ is closed).
    void delayed_lanes(const Vec<W>& t, Vec<W>& gdl, Vec<W>& gdu, bool left = false,
                       SwitchValues<W>* sw = nullptr) {
        if (!c_.any_delay) return;  // the step plan reads no delayed switch (n_switches)
        if (sw)
            for (int j = kSwDRevL; j < kNumSwitches; ++j) (*sw)[j].setOnes();
        // §8 tube delay: G_v(t − τ), the valve flow of t − τ, from the pressures of t − τ
        // (StateHistory) and the valve law at t − τ (dspool_); 0 before t = τ. Lanes
        // without the delay (their value is not used) see a closed valve.
        std::array<Vec<W>, 3> p;  // p_L, p_U, p_s at t − τ
        ValveLanes<W> v;
        std::array<bool, W> on{};
        for (int l = 0; l < W; ++l) {
            const double tq = t[l] - c_.tau[l];
            on[l] = c_.delay[l] != 0.0 && tq >= 0.0 && !(left && tq == 0.0);
            if (!on[l]) {
                p[0][l] = p[1][l] = p[2][l] = c_.p_atm[l];
                set_valve_lane(v, l, 0.0, ValveState{});
                continue;
            }
            p[0][l] = hpl_.at(l, t[l], c_.tau[l], dt_);
            p[1][l] = hpu_.at(l, t[l], c_.tau[l], dt_);
            p[2][l] = hps_.at(l, t[l], c_.tau[l], dt_);
            Spool sp = dspool_[l];  // a copy: the stages of a step go back and forth
            const double x = sp.at(t[l]);
            set_valve_lane(v, l, x, dvalve_[l].at(x, runs_[l]->valve));
        }
        const FarSide<W> far = far_side<W>(c_, v, p[2], p[2].inverse());
        const Vec<W> inv_l = p[0].inverse(), inv_u = p[1].inverse();
        valve_flows<W>(c_, p[0], p[1], inv_l, inv_u, far, v, gdl, gdu);
        for (int l = 0; l < W; ++l)
            if (!on[l]) gdl[l] = gdu[l] = 0.0;
        if (!sw) return;
        for (int l = 0; l < W; ++l) {
            if (!on[l]) continue;
            const bool tail = c_.tab.r_lin[l] < 1.0;
            const double pl = p[0][l], pu = p[1][l];
            const double r_l = pl >= far.l[l] ? far.l[l] * inv_l[l] : pl * far.inv_l[l];
            const double r_u = pu >= far.u[l] ? far.u[l] * inv_u[l] : pu * far.inv_u[l];
            const bool open_l = v.cal[l] > 0.0, open_u = v.cau[l] > 0.0;
            (*sw)[kSwDRevL][l] = open_l ? pl - far.l[l] : 1.0;
            (*sw)[kSwDRevU][l] = open_u ? pu - far.u[l] : 1.0;
            (*sw)[kSwDLinL][l] = open_l && tail ? r_l - c_.tab.r_lin[l] : 1.0;
            (*sw)[kSwDLinU][l] = open_u && tail ? r_u - c_.tab.r_lin[l] : 1.0;
            (*sw)[kSwDChokeL][l] = open_l ? r_l - c_.tab.b[l] : 1.0;
            (*sw)[kSwDChokeU][l] = open_u ? r_u - c_.tab.b[l] : 1.0;
        }
    }

    void fail(int l, double t, const std::array<Vec<W>, kNumStates>& y_ok,
              const std::array<Vec<W>, kNumStates>& y_bad) {
        RunSink* s = sinks_[l];
        s->status = 1;
        s->fail_time = t;
        std::ostringstream m;
        m.precision(6);
        m << "numerical blow-up at t=" << t << " s: state became (z=" << y_bad[S_Z][l]
          << " m, v=" << y_bad[S_V][l] << " m/s, p_lower=" << y_bad[S_PL][l]
          << " Pa, p_upper=" << y_bad[S_PU][l] << " Pa, p_supply=" << y_bad[S_PS][l]
          << " Pa) from (z=" << y_ok[S_Z][l] << ", v=" << y_ok[S_V][l]
          << ", p_lower=" << y_ok[S_PL][l] << ", p_upper=" << y_ok[S_PU][l]
          << "); reduce dt or check the parameters";
        s->message = m.str();
    }

    // The valve of every lane at one instant: computed once per distinct valve law
    // (leader_), copied to the lanes that share it (the same arithmetic, the same bits).
    void valve_at(double t, ValveLanes<W>& out) {
        if (one_law_) {
            valve_lane(0, t, out);
            broadcast_valve(out);
            return;
        }
        for (int l = 0; l < W; ++l) {
            const int m = leader_[l];
            if (m == l) {
                valve_lane(l, t, out);
            } else {
                share_valve(l, m, out);
            }
        }
    }

    // Lane l takes the valve of lane m (its leader: the same valve law and instant),
    // its passage areas scaled by its own cf, as valve_state scales them.
    void share_valve(int l, int m, ValveLanes<W>& out) const {
        out.al[l] = out.al[m];
        out.au[l] = out.au[m];
        out.cal[l] = cf_[l] * out.al[m];
        out.cau[l] = cf_[l] * out.au[m];
        out.wl[l] = out.wl[m];
        out.wu[l] = out.wu[m];
        out.x[l] = out.x[m];
    }

    // Every lane takes lane 0's valve (a block of one valve law at one instant), as
    // share_valve does lane by lane, in whole arrays: cf_ · A_path is the product
    // valve_state forms for lane 0, so the same bits.
    void broadcast_valve(ValveLanes<W>& out) const {
        const double al = out.al[0], au = out.au[0];
        out.al.setConstant(al);
        out.au.setConstant(au);
        out.cal = cf_ * al;
        out.cau = cf_ * au;
        out.wl.setConstant(out.wl[0]);
        out.wu.setConstant(out.wu[0]);
        out.x.setConstant(out.x[0]);
    }

    static bool same_valve(const RunConst& a, const RunConst& b) {
        return valve_law(a) == valve_law(b);
    }

    void valve_lane(int l, double t, ValveLanes<W>& out) {
        const double x = spool_[l].at(t);
        set_valve_lane(out, l, x, valve_[l].at(x, runs_[l]->valve));
    }

    void record(long k, double t, const std::array<Vec<W>, kNumStates>& y, const Deriv<W>& d,
                const ValveLanes<W>& vs, const std::array<bool, W>& alive) {
        for (int l = 0; l < W; ++l) {
            RunSink* s = sinks_[l];
            if (!s || !alive[l] || k >= s->n_samples) continue;
            const long i = s->offset + k;
            const RunConst& r = *runs_[l];
            chan_[0][i] = t;
            chan_[1][i] = y[S_Z][l];
            chan_[2][i] = y[S_V][l];
            chan_[3][i] = d.dy[S_V][l];
            chan_[4][i] = y[S_PL][l];
            chan_[5][i] = y[S_PU][l];
            chan_[6][i] = vs.x[l];
            chan_[7][i] = command(t, r.period, r.duty);
            chan_[8][i] = y[S_PS][l];
            chan_[9][i] = y[S_M][l];
        }
    }

    std::array<const RunConst*, W> runs_;
    std::array<RunSink*, W> sinks_;
    double dt_;
    long every_;
    double* const* chan_;
    BlockConst<W> c_;
    std::array<Spool, W> spool_{};
    std::array<ValveCache, W> valve_{};  // per lane, the valve state at t
    // §8 tube delay: the pressures' history, the valve law at t − τ (advanced to each
    // step's start) and its last state (cached while the delayed spool rests)
    StateHistory<W> hpl_, hpu_, hps_;
    std::array<Spool, W> dspool_{};
    std::array<ValveCache, W> dvalve_{};
    std::array<RunKinks, W> kinks_{};            // instants known in advance per lane, s
    std::array<RunOpenings, W> openings_{};      // those where a passage opens or closes
    std::array<std::vector<double>, W> ends_{};  // segmented_step's sub-step ends per lane
    static constexpr std::array<double, 3> kOpenCuts = {0.125, 0.25, 0.5};
    static constexpr double kBlowUpRatio = 1e3;         // a pressure this × p_reg is a blow-up
    static constexpr double kContactTheta = 0.07;       // rad per contact sub-step, at most
    static constexpr double kContactMinSubsteps = 4.0;  // and dt/4 at most
    static constexpr double kTurnVeps = 8.0;            // |v|/v_eps below which friction turns
    static constexpr int kTurnSubsteps = 8;             // sub-steps of a step where it turns
    std::array<int, W> contact_m_{};  // sub-steps per grid step in contact, per lane
    std::array<int, W> fine_{};       // this step's: contact_m_ in contact, else 1
    std::array<bool, W> turns_{};     // the step plan takes friction turns as sub-steps
    bool land_kinks_;  // the §7 step plan; false: the plain grid (stop entries still split)
    std::array<int, W> leader_{};  // first lane with the same valve law
    bool one_law_ = false;         // every lane's leader is lane 0
    Vec<W> cf_;                    // each lane's cf (share_valve, broadcast_valve)
    // A piston resting on a stop (on it at both ends of the plain step, the contact
    // oscillation's speed amplitude √(v² + (a/ω)²) below this at the start and |v| at
    // the end) takes plain steps: its oscillation has died out, and the sub-steps were
    // most of the work at the map's low-pressure end, where the piston never lifts (5
    // psig, 8 kg, 5 Hz: all 13,000 grid steps as 4 sub-steps, 72 ms of CPU; 780 with
    // it). A piston creeping faster, as a chamber fills before lift-off, keeps them: with
    // |v| < 3 mm/s as the test, iso6358-leaks went from 0.23 to 0.72 µm in z over 13
    // cycles (its lift-off moved by 0.2 µs). |v| alone also passes the turning points of
    // an undamped contact oscillation (stop_c = 0), and the plan then flipped between
    // plain and sub-steps at instants that differ with dt (test_convergence: the error
    // fell 3.6× from 2e-4 to 1e-4); a/ω sees the oscillation there. At 1 mm/s no case of
    // test_independent moved by more than 0.015 µm, and the worst stayed at 0.45 µm
    // (bench/RESULTS.md, engine).
    static constexpr double kRestSpeed = 1e-3;  // m/s
    std::array<double, W> inv_omega_{};         // 1/√(k/M), the contact's period / 2π, s
};

}  // namespace jbr
