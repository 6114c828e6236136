// A block of W runs integrated side by side: one Eigen fixed-size array per state
// variable (struct-of-arrays), so arithmetic vectorises across the batch.
#pragma once
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

namespace jbr {

constexpr int kLanes = 8;  // runs per block (one AVX-512 / two AVX2 registers)
// narrow blocks for small batches, so that a single run does not pay for 8 lanes: 4
// lanes for 3-4 runs, 2 for 2 runs, 1 for a single run (per thread).
constexpr int kSmallLanes = 4;
constexpr int kPairLanes = 2;
constexpr int kSingleLane = 1;
// runs per block in large batches: independent work hides the latency of the divisions
// and square roots of one block's serial chain (bench/RESULTS.md, engine)
constexpr int kWideLanes = 16;

template <int W>
using Vec = Eigen::Array<double, W, 1>;

// exp of a block, within one ulp of libm (tests/test_batch.py), written for a
// short dependency chain: a 1-lane block's RHS is one serial chain of divisions, roots,
// look-ups and exps, and Eigen's exp (a rational approximation with a division, about 95
// cycles) lay on it. x = n·ln2 + r, n rounded by the 1.5·2^52 shifter; e^r = 1 + r +
// r²·Q(r), Q the Taylor polynomial of degree 11 (truncation below 5e-18 on |r| ≤ ln2/2)
// by Estrin's scheme; 2^n put into the exponent bits. Arguments are clamped to ±708
// (below, e^-708 ≈ 3e-308 stands for 0, as in Eigen's); NaN stays NaN. Lane by lane
// with explicit fused multiply-adds, so every lane has the same bits at every width.
template <int W>
inline Vec<W> vexp(const Vec<W>& x) {
    constexpr double kShift = 6755399441055744.0;  // 1.5·2^52
    constexpr double kLog2e = 1.4426950408889634;
    constexpr double kLn2Hi = 0.6931471805599453, kLn2Lo = 2.3190468138462996e-17;
    constexpr double c0 = 1.0 / 2, c1 = 1.0 / 6, c2 = 1.0 / 24, c3 = 1.0 / 120, c4 = 1.0 / 720,
                     c5 = 1.0 / 5040, c6 = 1.0 / 40320, c7 = 1.0 / 362880, c8 = 1.0 / 3628800,
                     c9 = 1.0 / 39916800, c10 = 1.0 / 479001600, c11 = 1.0 / 6227020800;
    std::uint64_t shift_bits;  // unsigned: the bit arithmetic below wraps, never overflows
    std::memcpy(&shift_bits, &kShift, sizeof shift_bits);
    Vec<W> out;
    for (int l = 0; l < W; ++l) {
        // the clamp on values, not std::min/max references: GCC if-converts selects of
        // values, and a select between addresses left one instance (the friction's
        // tanh) a scalar loop ("control flow in loop"); the same NaN-preserving rule
        const double xi = x[l];
        const double xlo = xi < -708.0 ? -708.0 : xi;
        const double xc = 708.0 < xlo ? 708.0 : xlo;
        const double t = std::fma(xc, kLog2e, kShift);  // n in the low bits of t
        const double n = t - kShift;
        const double r = std::fma(-n, kLn2Lo, std::fma(-n, kLn2Hi, xc));
        const double r2 = r * r, r4 = r2 * r2, r8 = r4 * r4;
        const double a0 = std::fma(c1, r, c0), a1 = std::fma(c3, r, c2);
        const double a2 = std::fma(c5, r, c4), a3 = std::fma(c7, r, c6);
        const double a4 = std::fma(c9, r, c8), a5 = std::fma(c11, r, c10);
        const double b0 = std::fma(a1, r2, a0), b1 = std::fma(a3, r2, a2);
        const double b2 = std::fma(a5, r2, a4);
        const double q = std::fma(b2, r8, std::fma(b1, r4, b0));
        std::uint64_t bits;
        std::memcpy(&bits, &t, sizeof bits);
        const std::uint64_t e = (bits - shift_bits + 1023) << 52;  // 2^n (n + 1023 in 1..2045)
        double scale;
        std::memcpy(&scale, &e, sizeof scale);
        out[l] = (1.0 + std::fma(r2, q, r)) * scale;
    }
    return out;
}
// log of a block (Eigen's; the friction's |v|^α only, off the common path).
template <int W>
inline Vec<W> vlog(const Vec<W>& x) {
    return x.log();
}
// A 1-lane array's log would go to the scalar libm (std::log), which rounds differently
// from Eigen's vectorised one, and a run's result must be the same bits at every block
// width. The single lane is evaluated in a 2-lane packet instead (materialised: indexing
// the expression itself would evaluate that one coefficient with std::log).
template <>
inline Vec<1> vlog<1>(const Vec<1>& x) {
    const Vec<2> e = Vec<2>::Constant(x[0]).log();
    return Vec<1>::Constant(e[0]);
}

}  // namespace jbr
