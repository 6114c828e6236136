// A block of W runs integrated side by side: one Eigen fixed-size array per state
// variable (struct-of-arrays), so arithmetic vectorises across the batch.
#pragma once
#include <Eigen/Core>

namespace jbr {

constexpr int kLanes = 8;  // runs per block (one AVX-512 / two AVX2 registers)
// narrow blocks for small batches, so that a single run does not pay for 8 lanes: 4
// lanes for 3-4 runs, 2 for 1-2 runs. Not 1: Eigen evaluates a 1-lane array with the
// scalar libm (std::exp), which rounds differently from its vectorised polynomial, and a
// run's result must be the same bits at every block width (measured: a 1-lane block
// moved v in the last bit near a velocity reversal; 2, 4, 8, 16 lanes agree).
constexpr int kSmallLanes = 4;
constexpr int kSingleLane = 2;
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

}  // namespace jbr
