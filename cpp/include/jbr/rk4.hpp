// Classical fixed-step RK4 over one block of W runs (MODEL.md §7, last paragraph).
// The spool position is a closed-form function of time (valve.hpp); the valve is
// evaluated at t + dt/2 and t + dt once per step and cached while the spool rests.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <string>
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
};

template <int W>
class BlockIntegrator {
   public:
    BlockIntegrator(const std::array<const RunConst*, W>& runs,
                    const std::array<RunSink*, W>& sinks, double dt, long sample_every,
                    double* const* chan, const double* tables)
        : runs_(runs), sinks_(sinks), dt_(dt), every_(sample_every), chan_(chan) {
        c_.tab.data = tables;
        for (int l = 0; l < W; ++l) {
            c_.set(l, *runs[l]);
            const RunConst& r = *runs[l];
            spool_[l] = Spool(r.period, r.duty, r.dead, r.travel, r.spool_time);
        }
        c_.finalise();
    }

    void run() {
        std::array<Vec<W>, kNumStates> y, yt;
        y[S_Z].setZero();
        y[S_V].setZero();
        y[S_PL] = c_.p_atm;
        y[S_PU] = c_.p_atm;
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
            hl_.reset(static_cast<int>(std::ceil(tau_max / dt_)) + 3);
            hu_.reset(hl_.cap);
        }
        ValveLanes<W> v0, vh, vn;
        valve_at(0.0, v0);
        Deriv<W> k1;
        Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
        const Vec<W> auto_mode = Vec<W>::Zero();
        for (long n = 0;; ++n) {
            const double t = static_cast<double>(n) * dt_;
            delayed_lanes(Vec<W>::Constant(t), gdl, gdu);
            rhs<W>(c_, y, v0, gdl, gdu, auto_mode, k1);
            if (c_.any_delay) {
                for (int l = 0; l < W; ++l) {
                    hl_.store(n, l, k1.gvl[l]);
                    hu_.store(n, l, k1.gvu[l]);
                }
            }
            if (n % every_ == 0) record(n / every_, t, y, k1, v0, alive);
            if (n >= n_max) break;
            const double th = t + 0.5 * dt_;
            const double tn = static_cast<double>(n + 1) * dt_;
            const std::array<Spool, W> spool_at_t = spool_;
            valve_at(th, vh);
            valve_at(tn, vn);
            stages(y, k1, Vec<W>::Constant(dt_), Vec<W>::Constant(th), Vec<W>::Constant(tn),
                   vh, vn, auto_mode, yt);
            split_contacts(t, tn, y, yt, spool_at_t, alive);
            record_exits(t, y, yt, alive);
            bool any_alive = false;
            for (int l = 0; l < W; ++l) {
                if (alive[l] && !healthy(yt, l)) {
                    alive[l] = false;
                    fail(l, tn, y, yt);
                }
                if (alive[l]) {
                    for (int s = 0; s < kNumStates; ++s) y[s][l] = yt[s][l];
                    any_alive = any_alive || n + 1 <= n_end[l];
                }
            }
            if (!any_alive) break;
            v0 = vn;
        }
    }

   private:
    // Where a lane's piston enters an end stop during the step (the damping term makes
    // the stop force jump there), redo that lane's step as two RK4 sub-steps split at
    // the crossing (located by linear interpolation of z): free up to it, in contact
    // after it. The result is then continuous in the parameters, and the integrator
    // keeps its accuracy across impacts. Other lanes keep their step untouched.
    void split_contacts(double t, double tn, const std::array<Vec<W>, kNumStates>& y,
                        std::array<Vec<W>, kNumStates>& yt,
                        const std::array<Spool, W>& spool_at_t, const std::array<bool, W>& alive) {
        Vec<W> h1 = Vec<W>::Constant(dt_), mode1 = Vec<W>::Zero(), mode2 = Vec<W>::Zero();
        bool any = false;
        std::array<bool, W> split{};
        for (int l = 0; l < W; ++l) {
            const double z0 = y[S_Z][l], z1 = yt[S_Z][l], top = c_.stroke[l];
            const bool bottom = z0 >= 0.0 && z1 < 0.0;
            const bool upper = z0 <= top && z1 > top;
            if (!alive[l] || !(bottom || upper) || !std::isfinite(z1)) continue;
            const double theta = bottom ? z0 / (z0 - z1) : (top - z0) / (z1 - z0);
            h1[l] = std::clamp(theta, 0.0, 1.0) * dt_;
            mode1[l] = kContactFree;
            mode2[l] = bottom ? kContactBottom : kContactTop;
            split[l] = any = true;
        }
        if (!any) return;
        spool_ = spool_at_t;  // the spool law is replayed from t, lane by lane
        const Vec<W> t0 = Vec<W>::Constant(t);
        const Vec<W> t1 = t0 + h1;
        std::array<Vec<W>, kNumStates> ya, yb;
        substep(y, t0, h1, t1, mode1, ya);
        substep(ya, t1, Vec<W>::Constant(dt_) - h1, Vec<W>::Constant(tn), mode2, yb);
        for (int l = 0; l < W; ++l) {
            if (!split[l]) continue;
            for (int s = 0; s < kNumStates; ++s) yt[s][l] = yb[s][l];
            if (sinks_[l])  // §9 impact: the entry speed at the split instant
                sinks_[l]->events.push_back({t1[l], std::abs(ya[S_V][l]),
                                             mode2[l] == kContactBottom ? kBottomEntry
                                                                        : kTopEntry});
        }
    }

    // Where a lane's piston leaves a stop during the step (no force jump there, so no
    // split), its instant by linear interpolation of z, for the contact intervals of §9.
    void record_exits(double t, const std::array<Vec<W>, kNumStates>& y,
                      const std::array<Vec<W>, kNumStates>& yt, const std::array<bool, W>& alive) {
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
        for (int s = 0; s < kNumStates; ++s) ys[s] = y[s] + (0.5 * h) * k1.dy[s];
        delayed_lanes(tb, gdl, gdu);
        rhs<W>(c_, ys, vb, gdl, gdu, mode, k2);
        for (int s = 0; s < kNumStates; ++s) ys[s] = y[s] + (0.5 * h) * k2.dy[s];
        rhs<W>(c_, ys, vb, gdl, gdu, mode, k3);
        for (int s = 0; s < kNumStates; ++s) ys[s] = y[s] + h * k3.dy[s];
        delayed_lanes(tc, gdl, gdu);
        rhs<W>(c_, ys, vc, gdl, gdu, mode, k4);
        for (int s = 0; s < kNumStates; ++s)
            out[s] = y[s] + (h / 6.0) * (k1.dy[s] + 2.0 * k2.dy[s] + 2.0 * k3.dy[s] + k4.dy[s]);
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

    void valve_at_lanes(const Vec<W>& t, ValveLanes<W>& out) {
        for (int l = 0; l < W; ++l) valve_lane(l, t[l], out);
    }

    void delayed_lanes(const Vec<W>& t, Vec<W>& gdl, Vec<W>& gdu) const {
        if (!c_.any_delay) return;
        for (int l = 0; l < W; ++l) {
            gdl[l] = hl_.at(l, t[l], c_.tau[l], dt_);
            gdu[l] = hu_.at(l, t[l], c_.tau[l], dt_);
        }
    }

    static bool healthy(const std::array<Vec<W>, kNumStates>& y, int l) {
        for (int s = 0; s < kNumStates; ++s)
            if (!std::isfinite(y[s][l])) return false;
        return y[S_PL][l] > 0.0 && y[S_PU][l] > 0.0 && y[S_PS][l] > 0.0;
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

    void valve_at(double t, ValveLanes<W>& out) {
        for (int l = 0; l < W; ++l) valve_lane(l, t, out);
    }

    void valve_lane(int l, double t, ValveLanes<W>& out) {
        const double x = spool_[l].at(t);
        if (!(x == last_x_[l]) || !cached_[l]) {
            last_state_[l] = valve_state(x, runs_[l]->valve);
            last_x_[l] = x;
            cached_[l] = true;
        }
        set_valve_lane(out, l, x, last_state_[l]);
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
    std::array<double, W> last_x_{};
    std::array<bool, W> cached_{};
    std::array<ValveState, W> last_state_{};
    FlowHistory<W> hl_, hu_;
};

}  // namespace jbr
