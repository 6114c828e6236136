// A block of W runs integrated side by side: one Eigen fixed-size array per state
// variable (struct-of-arrays), so arithmetic vectorises across the batch.
#pragma once
#include <Eigen/Core>

namespace jbr {

constexpr int kLanes = 8;  // runs per block (one AVX-512 / two AVX2 registers)
// runs per block in large batches: independent work hides the latency of the divisions
// and square roots of one block's serial chain (bench/RESULTS.md, engine)
constexpr int kWideLanes = 16;

template <int W>
using Vec = Eigen::Array<double, W, 1>;

}  // namespace jbr
