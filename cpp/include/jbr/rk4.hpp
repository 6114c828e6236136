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
// chan[c][offset + k]. Channels: t, z, v, a, p_L, p_U, spool x, command, p_s.
constexpr int kNumChannels = 9;
struct RunSink {
    long offset = 0;
    long n_samples = 0;
    int status = 0;          // 0 ok, 1 numerical failure
    double fail_time = 0.0;  // s
    std::string message;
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
        Deriv<W> k1, k2, k3, k4;
        Vec<W> gdl = Vec<W>::Zero(), gdu = Vec<W>::Zero();
        for (long n = 0;; ++n) {
            const double t = static_cast<double>(n) * dt_;
            delayed(t, gdl, gdu);
            rhs<W>(c_, y, v0, gdl, gdu, k1);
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
            valve_at(th, vh);
            valve_at(tn, vn);
            for (int s = 0; s < kNumStates; ++s) yt[s] = y[s] + (0.5 * dt_) * k1.dy[s];
            delayed(th, gdl, gdu);
            rhs<W>(c_, yt, vh, gdl, gdu, k2);
            for (int s = 0; s < kNumStates; ++s) yt[s] = y[s] + (0.5 * dt_) * k2.dy[s];
            rhs<W>(c_, yt, vh, gdl, gdu, k3);
            for (int s = 0; s < kNumStates; ++s) yt[s] = y[s] + dt_ * k3.dy[s];
            delayed(tn, gdl, gdu);
            rhs<W>(c_, yt, vn, gdl, gdu, k4);
            for (int s = 0; s < kNumStates; ++s)
                yt[s] = y[s] + (dt_ / 6.0) * (k1.dy[s] + 2.0 * k2.dy[s] + 2.0 * k3.dy[s] +
                                              k4.dy[s]);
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
        for (int l = 0; l < W; ++l) {
            const double x = spool_[l].at(t);
            if (!(x == last_x_[l]) || !cached_[l]) {
                last_state_[l] = valve_state(x, runs_[l]->valve);
                last_x_[l] = x;
                cached_[l] = true;
            }
            set_valve_lane(out, l, x, last_state_[l]);
        }
    }

    void delayed(double t, Vec<W>& gdl, Vec<W>& gdu) const {
        if (!c_.any_delay) return;
        for (int l = 0; l < W; ++l) {
            gdl[l] = hl_.at(l, t, c_.tau[l], dt_);
            gdu[l] = hu_.at(l, t, c_.tau[l], dt_);
        }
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
