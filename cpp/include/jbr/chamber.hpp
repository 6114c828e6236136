// MODEL.md §6: polytropic chambers (Richer & Hurmuzlu):
// dp/dt = (R T / V)(k_in G⁺ − k_out G⁻) − k_vol (p / V) dV/dt, Pa/s.
#pragma once
#include "lanes.hpp"

namespace jbr {

// inv_v = 1/V (the caller shares one division between both chambers).
template <int W>
inline Vec<W> chamber_dpdt(const Vec<W>& p, const Vec<W>& inv_v, const Vec<W>& dvol,
                           const Vec<W>& g_net, const Vec<W>& rt, const Vec<W>& k_in,
                           const Vec<W>& k_out, const Vec<W>& k_vol) {
    const Vec<W> gp = g_net.max(0.0), gm = (-g_net).max(0.0);
    return rt * inv_v * (k_in * gp - k_out * gm) - k_vol * p * inv_v * dvol;
}

}  // namespace jbr
