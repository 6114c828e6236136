// MODEL.md §4: flow through a restriction (ideal nozzle eq. 3-7, ISO 6358) and the
// precomputed flow table of §4.3.
#pragma once
#include <algorithm>
#include <cmath>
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

    double eval(double r) const {
        if (r <= b) return kC1;
        if (r > r_lin) return tail_k * (1.0 - r);
        const double s = std::sqrt(std::max(1.0 - r, 0.0));
        double u = (s - s_lo) * inv_h;
        u = std::max(u, 0.0);
        int i = std::min(static_cast<int>(u), n - 2);
        const double f = u - i;
        return y[i] + f * (y[i + 1] - y[i]);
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
