// MODEL.md §8: candidate effects. Each is a net mass flow added to a chamber or the
// supply state; leakage paths use cf = 1 (thesis A_leak1, A_leak0). The dead time lives
// in the Spool (valve.hpp), Coulomb friction in piston.hpp, the tube delay in tube.hpp.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#if defined(__AVX2__)
#include <immintrin.h>
#endif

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

#if defined(__AVX2__)
// {a[0], a[1], b[0], b[1]}: two unaligned 16-byte loads side by side.
inline __m256d load_two_pairs(const double* a, const double* b) {
    return _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(a)), _mm_loadu_pd(b), 1);
}
#endif

// The two table values each lane interpolates between, y0 = data[k] and y1 = data[k + 1]
// (k = pos[l]), as one 16-byte load per lane: with AVX2, the pairs of lanes 0, 2 and 1,
// 3 (and 4, 6 and 5, 7 with AVX-512) side by side, and an unpack of the low and of the
// high halves puts the lanes in order. GCC's hardware gathers (two per look-up, eight
// elements each) were the largest single cost of a wide block's RHS. Loads only, so
// the same bits on every path.
template <int W>
inline void load_pairs(const double* data, const std::array<int, W>& pos, Vec<W>& y0, Vec<W>& y1) {
    const int* k = pos.data();
#if defined(__AVX512F__)
    if constexpr (W % 8 == 0) {
        for (int b = 0; b < W; b += 8, k += 8) {
            const __m512d even =  // lanes 0, 2, 4, 6: {y0, y1} each
                _mm512_insertf64x4(_mm512_castpd256_pd512(load_two_pairs(data + k[0], data + k[2])),
                                   load_two_pairs(data + k[4], data + k[6]), 1);
            const __m512d odd =
                _mm512_insertf64x4(_mm512_castpd256_pd512(load_two_pairs(data + k[1], data + k[3])),
                                   load_two_pairs(data + k[5], data + k[7]), 1);
            _mm512_storeu_pd(y0.data() + b, _mm512_unpacklo_pd(even, odd));
            _mm512_storeu_pd(y1.data() + b, _mm512_unpackhi_pd(even, odd));
        }
        return;
    }
#endif
#if defined(__AVX2__)
    if constexpr (W % 4 == 0) {
        for (int b = 0; b < W; b += 4, k += 4) {
            const __m256d even = load_two_pairs(data + k[0], data + k[2]);
            const __m256d odd = load_two_pairs(data + k[1], data + k[3]);
            _mm256_storeu_pd(y0.data() + b, _mm256_unpacklo_pd(even, odd));
            _mm256_storeu_pd(y1.data() + b, _mm256_unpackhi_pd(even, odd));
        }
        return;
    }
#endif
    for (int l = 0; l < W; ++l) {
        y0[l] = data[k[l]];
        y1[l] = data[k[l] + 1];
    }
}

// ψ(r) of each lane from its own table (MODEL.md §4.3, √K·s/m): FlowTable's pieces in
// three passes (the node and fraction, the two node values, the interpolation and the
// selects), so the same bits as table_lookup, with the node values loaded in pairs.
template <int W>
inline Vec<W> table_block(const Vec<W>& r, const TableLanes<W>& t) {
    Vec<W> f;
    std::array<int, W> pos;
    for (int l = 0; l < W; ++l)
        pos[l] =
            t.off[l] + FlowTable::node(r[l], t.s_lo[l], t.inv_h[l], t.umax[l], t.imax[l], f[l]);
    Vec<W> y0, y1;
    load_pairs<W>(t.data, pos, y0, y1);
    const double c1 = kC1;
    Vec<W> psi;
    for (int l = 0; l < W; ++l) {
        const double yt = FlowTable::interpolate(y0[l], y1[l], f[l]);
        psi[l] = FlowTable::in_table(r[l], t.b[l], t.r_lin[l])
                     ? yt
                     : FlowTable::off_table(r[l], t.b[l], t.tail_k[l], c1);
    }
    return psi;
}

// ψ(r) of each lane. Where no lane's r lies on its table's nodes (every passage choked
// or in the linear tail: a block in step through the strong flow after a valve switch,
// or settled after it), the root and the look-up are skipped: FlowTable's own rule for
// those lanes (off_table) gives the same bits.
template <int W>
inline Vec<W> psi_block(const Vec<W>& r, const TableLanes<W>& t) {
    int on = 0;
    for (int l = 0; l < W; ++l) on |= FlowTable::in_table(r[l], t.b[l], t.r_lin[l]);
    if (on != 0) return table_block<W>(r, t);
    const double c1 = kC1;
    Vec<W> psi;
    for (int l = 0; l < W; ++l) psi[l] = FlowTable::off_table(r[l], t.b[l], t.tail_k[l], c1);
    return psi;
}

// G(p1 → p2) of eq. 3-7 across a block of lanes, each lane with its own ψ table, kg/s.
template <int W>
inline Vec<W> mass_flow_block(const Vec<W>& p1, const Vec<W>& p2, const Vec<W>& cf_area,
                              const Vec<W>& inv_sqrt_t, const TableLanes<W>& t) {
    const Vec<W> pu = p1.max(p2), pd = p1.min(p2);
    const Vec<W> psi = psi_block<W>(pd / pu, t);
    Vec<W> g;
    for (int l = 0; l < W; ++l) {
        const double m = cf_area[l] * psi[l] * pu[l] * inv_sqrt_t[l];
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
    Vec<W> r;
    for (int l = 0; l < W; ++l)
        r[l] = p_ch[l] >= p_far[l] ? p_far[l] * inv_ch[l] : p_ch[l] * inv_far[l];
    const Vec<W> psi = psi_block<W>(r, t);
    Vec<W> g;
    for (int l = 0; l < W; ++l) {
        const bool out = p_ch[l] >= p_far[l];
        const double pu = out ? p_ch[l] : p_far[l];
        const double m = cf_area[l] * psi[l] * pu * inv_sqrt_t[l];
        g[l] = out ? m : -m;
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
