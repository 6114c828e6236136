// MODEL.md §7: the piston, M a = p_L A_L − p_U A_U − p_atm A_r − M g − F_f + F_stop.
#pragma once
#include <algorithm>

#include "constants.hpp"
#include "lanes.hpp"

namespace jbr {

// F_f = (β|v|^α + F_c)·tanh(v/v_eps), N (Coulomb F_c is the §8 effect coulomb_friction).
// |v|^α is taken as |v| exactly where α = 1 (no pow on the common path).
template <int W>
inline Vec<W> friction(const Vec<W>& v, const Vec<W>& beta, const Vec<W>& alpha,
                       const Vec<W>& alpha_is_one, const Vec<W>& fc, const Vec<W>& inv_veps,
                       bool any_pow) {
    const Vec<W> av = v.abs();
    Vec<W> pw = av;
    if (any_pow) {
        const Vec<W> pa = vexp<W>(alpha * vlog<W>(av));
        for (int l = 0; l < W; ++l) pw[l] = alpha_is_one[l] != 0.0 ? av[l] : pa[l];
    }
    // tanh(x) = 1 − 2/(e^{2x} + 1): vectorised exp, exact ±1 limits, no NaN. Beyond
    // |2x| = 40 the formula gives exactly ±1 (2/(e^40 + 1) < 2^-54 rounds away against 1,
    // and 1 + e^-40 is 1), so where every lane is there (a moving piston: 98 % of the
    // steps of a default run) the exp is skipped with the same bits.
    const Vec<W> x2 = 2.0 * v * inv_veps;
    Vec<W> th;
    if ((x2.abs() > 40.0).all()) {
        for (int l = 0; l < W; ++l) th[l] = x2[l] > 0.0 ? 1.0 : -1.0;
    } else {
        th = 1.0 - 2.0 / (vexp<W>(x2) + 1.0);
    }
    return (beta * pw + fc) * th;
}

// End stops: F_stop = max(0, −k z − c v) below 0, min(0, −k (z − stroke) − c v) above.
// The damping term makes F_stop jump where z enters a stop; the integrator splits the
// step there and forces the branch on each side: mode 0 = by z, 1 = free, 2 = bottom
// contact, 3 = top contact (rk4.hpp).
enum ContactMode : int { kContactAuto = 0, kContactFree = 1, kContactBottom = 2, kContactTop = 3 };

template <int W>
inline Vec<W> stop_force(const Vec<W>& z, const Vec<W>& v, const Vec<W>& k, const Vec<W>& c,
                         const Vec<W>& stroke, const Vec<W>& mode) {
    Vec<W> f;
    for (int l = 0; l < W; ++l) {
        const double lo = std::max(0.0, -k[l] * z[l] - c[l] * v[l]);
        const double hi = std::min(0.0, -k[l] * (z[l] - stroke[l]) - c[l] * v[l]);
        const double by_z = z[l] < 0.0 ? lo : (z[l] > stroke[l] ? hi : 0.0);
        const double m = mode[l];
        f[l] = m == 0.0 ? by_z : (m == 1.0 ? 0.0 : (m == 2.0 ? lo : hi));
    }
    return f;
}

}  // namespace jbr
