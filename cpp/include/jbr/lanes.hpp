// A block of W runs integrated side by side: one Eigen fixed-size array per state
// variable (struct-of-arrays), so arithmetic vectorises across the batch.
#pragma once
#include <Eigen/Core>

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

// exp and log of a block (one place to change if the vector math ever needs care).
template <int W>
inline Vec<W> vexp(const Vec<W>& x) {
    return x.exp();
}
template <int W>
inline Vec<W> vlog(const Vec<W>& x) {
    return x.log();
}
// exp of two blocks in one 2W-lane array (two independent exps of a 1-lane block share
// one 2-lane packet; elementwise, so the same bits as two calls).
template <int W>
inline void vexp2(const Vec<W>& a, const Vec<W>& b, Vec<W>& ea, Vec<W>& eb) {
    Eigen::Array<double, 2 * W, 1> t;
    t.template head<W>() = a;
    t.template tail<W>() = b;
    const Eigen::Array<double, 2 * W, 1> e = t.exp();
    ea = e.template head<W>();
    eb = e.template tail<W>();
}
// A 1-lane array would go to the scalar libm (std::exp), which rounds differently from
// Eigen's vectorised polynomial, and a run's result must be the same bits at every
// block width (measured: the scalar exp moved v in the last bit near a velocity
// reversal). The single lane is evaluated in a 2-lane packet instead (materialised:
// indexing the expression itself would evaluate that one coefficient with std::exp).
template <>
inline Vec<1> vexp<1>(const Vec<1>& x) {
    const Vec<2> e = Vec<2>::Constant(x[0]).exp();
    return Vec<1>::Constant(e[0]);
}
template <>
inline Vec<1> vlog<1>(const Vec<1>& x) {
    const Vec<2> e = Vec<2>::Constant(x[0]).log();
    return Vec<1>::Constant(e[0]);
}

}  // namespace jbr
