// MODEL.md §5: tube attenuation (eq. 3-20 … 3-23, Richer & Hurmuzlu) and the sound-speed
// delay history used by the tube_delay effect of §8.
#pragma once
#include <algorithm>
#include <cmath>
#include <vector>

#include "constants.hpp"
#include "lanes.hpp"

namespace jbr {

// Per-run constants of the attenuation law φ = exp(−R_t·R·T·(L/c) / (2 p_ch)).
struct TubeConst {
    double ka = 0.0;    // R·T·(tube_l/c)/2, J/kg·s = m²/s
    double lam = 0.0;   // laminar R_t = 32 μ / d², Pa·s/m²
    double turb = 0.0;  // Blasius R_t / Re^(3/4) = 0.1582 μ / d²
    double re_k = 0.0;  // Re per unit |G|: 4 / (π d μ), s/kg
    static TubeConst make(double tube_d, double tube_l, double temp) {
        const double c = std::sqrt(kGamma * kR * temp);  // m/s
        return {kR * temp * (tube_l / c) / 2.0, 32.0 * kMu / (tube_d * tube_d),
                0.1582 * kMu / (tube_d * tube_d), 4.0 / (kPi * tube_d * kMu)};
    }
};

// Flows reaching the two chambers, φ·g, across a block of lanes (kg/s); inv_p = 1/p_ch.
template <int W>
inline void attenuate(const Vec<W>& g_lo, const Vec<W>& g_up, const Vec<W>& inv_p_lo,
                      const Vec<W>& inv_p_up, const Vec<W>& ka, const Vec<W>& lam,
                      const Vec<W>& turb, const Vec<W>& re_k, Vec<W>& out_lo, Vec<W>& out_up) {
    Vec<W> rt_lo, rt_up;
    for (int l = 0; l < W; ++l) {
        const double re_lo = re_k[l] * std::abs(g_lo[l]), re_up = re_k[l] * std::abs(g_up[l]);
        const double q_lo = std::sqrt(re_lo), q_up = std::sqrt(re_up);
        // Re^0.75 = √Re·√√Re
        rt_lo[l] = re_lo < 2300.0 ? lam[l] : turb[l] * q_lo * std::sqrt(q_lo);
        rt_up[l] = re_up < 2300.0 ? lam[l] : turb[l] * q_up * std::sqrt(q_up);
    }
    out_lo = vexp<W>(-(rt_lo * ka) * inv_p_lo) * g_lo;
    out_up = vexp<W>(-(rt_up * ka) * inv_p_up) * g_up;
}

// History of one smooth state (a chamber or the supply pressure) at step starts, per
// lane, in a ring buffer; read back at t − τ by the tube delay of §8, which evaluates
// the delayed valve flow G_v(t − τ) from the delayed pressures and the closed-form valve
// at t − τ (rk4.hpp). Between steps it is interpolated by the cubic through the four
// nearest stored steps (linear next to t = 0 and where the later two are not stored
// yet). The pressures are smooth, so the cubic follows them to O(dt⁴); the flow itself
// is not: near a flow reversal ψ(r) turns like √(1 − r), and a cubic through the stored
// flow could not follow it (tube_delay at dt = 2e-4: 3.3 µm in z over 13 cycles from the
// flow history, 0.24 µm from the pressure history; bench/RESULTS.md engine section).
template <int W>
struct StateHistory {
    int cap = 0;
    long last = -1;           // the latest step stored
    std::vector<double> buf;  // [lane][cap]
    void reset(int capacity) {
        cap = capacity;
        last = -1;
        buf.assign(static_cast<size_t>(cap) * W, 0.0);
    }
    void store(long n, int lane, double x) {
        buf[lane * cap + n % cap] = x;
        last = std::max(last, n);
    }
    // value at time t − tau ≥ 0, dt the step; requires tau ≥ dt (checked upstream)
    double at(int lane, double t, double tau, double dt) const {
        const double q = std::max((t - tau) / dt, 0.0);
        const long j = static_cast<long>(q);
        const double f = q - static_cast<double>(j);
        const double* b = &buf[lane * cap];
        if (f == 0.0) return b[j % cap];
        if (j == 0 || j + 2 > last || cap < 4) return b[j % cap] * (1.0 - f) + b[(j + 1) % cap] * f;
        // Lagrange weights on the steps j − 1 … j + 2 at j + f
        const double fm = f - 1.0, fp = f + 1.0, f2 = f - 2.0;
        const double w0 = -f * fm * f2 / 6.0, w1 = fp * fm * f2 / 2.0;
        const double w2 = -fp * f * f2 / 2.0, w3 = fp * f * fm / 6.0;
        return w0 * b[(j - 1) % cap] + w1 * b[j % cap] + w2 * b[(j + 1) % cap] +
               w3 * b[(j + 2) % cap];
    }
};

}  // namespace jbr
