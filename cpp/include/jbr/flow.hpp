// MODEL.md §4: flow through a restriction (ideal nozzle eq. 3-7, ISO 6358) and the
// precomputed flow table of §4.3.
#pragma once
#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "constants.hpp"

namespace jbr {

enum class FlowLaw : int { Nozzle = 0, Iso6358 = 1 };

// Critical ratio of a law: Ω for the nozzle, b (iso_b) for ISO 6358.
inline double critical_ratio(FlowLaw law, double iso_b) {
    return law == FlowLaw::Nozzle ? kOmega : iso_b;
}

// ψ(r) without the linear tail, for r in [0, 1]; in units of C1 (sqrt(K) s/m).
double psi_core(double r, FlowLaw law, double iso_b);

// ψ(r) with the linear tail above r_lin (§4.1): the exact law the table approximates.
double psi_exact(double r, FlowLaw law, double r_lin, double iso_b);

// §4.3: ψ tabulated against s = sqrt(1 − r) on [sqrt(1 − r_lin), sqrt(1 − b)], where it
// is smooth; exact (C1) at r ≤ b, exact linear tail above r_lin, exact 0 at r = 1.
struct FlowTable {
    FlowLaw law = FlowLaw::Nozzle;
    double r_lin = 0.999, b = 0.0, s_lo = 0.0, inv_h = 0.0, tail_k = 0.0;
    int n = 0;
    std::vector<double> y;  // ψ at s_lo + i·h, non-decreasing in s

    static FlowTable build(FlowLaw law, double r_lin, double iso_b, int n = 4097);
    // The same table from a process-wide cache of the last tables built (thread-safe):
    // 4097 nodes cost two pow each, a few per cent of a single run.
    static std::shared_ptr<const FlowTable> shared(FlowLaw law, double r_lin, double iso_b);

    double eval(double r) const {
        return table_lookup(r, s_lo, inv_h, n - 1.0, n - 2, b, r_lin, tail_k, y.data(), kC1);
    }

    // ψ(r) from a table y[0..imax+1] on s = s_lo + i/inv_h: the one formula the kernel
    // uses everywhere (a block's look-up, effects.hpp, takes the same three pieces).
    // Branch-free apart from selects, so a loop over lanes vectorises.
    static double table_lookup(double r, double s_lo, double inv_h, double umax, int imax, double b,
                               double r_lin, double tail_k, const double* y, double c1) {
        double f;
        const int i = node(r, s_lo, inv_h, umax, imax, f);
        const double yt = interpolate(y[i], y[i + 1], f);
        return in_table(r, b, r_lin) ? yt : off_table(r, b, tail_k, c1);
    }
    // The node i below r's abscissa s = sqrt(1 − r) and the fraction f of the way to i + 1.
    static int node(double r, double s_lo, double inv_h, double umax, int imax, double& f) {
        const double s = std::sqrt(std::max(1.0 - r, 0.0));
        const double u = std::min(std::max((s - s_lo) * inv_h, 0.0), umax);
        const int i = std::min(static_cast<int>(u), imax);
        f = u - static_cast<double>(i);
        return i;
    }
    // Between two node values, clamped to them: exactly monotone across nodes despite
    // rounding.
    static double interpolate(double y0, double y1, double f) {
        return std::min(std::max(y0 + f * (y1 - y0), y0), y1);
    }
    // Whether ψ(r) comes from the table's nodes (b < r ≤ r_lin), and its value where it
    // does not: C1 where choked, the linear tail above r_lin. table_lookup's own rule,
    // so a caller that finds no lane in the table skips the root and the look-ups with
    // the same bits.
    static bool in_table(double r, double b, double r_lin) { return r > b && !(r > r_lin); }
    static double off_table(double r, double b, double tail_k, double c1) {
        return r <= b ? c1 : tail_k * (1.0 - r);
    }
};

// G(p1 → p2) of eq. 3-7 with a precomputed ψ: kg/s, positive from 1 to 2.
// cf_area = cf·A (m²), inv_sqrt_t = 1/sqrt(T).
inline double mass_flow(double p1, double p2, double cf_area, double inv_sqrt_t,
                        const FlowTable& tab) {
    const double pu = std::max(p1, p2), pd = std::min(p1, p2);
    const double psi = tab.eval(pd / pu);
    const double g = cf_area * psi * pu * inv_sqrt_t;
    return p1 >= p2 ? g : -g;
}

}  // namespace jbr
