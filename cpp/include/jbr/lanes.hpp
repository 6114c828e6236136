// A block of W runs integrated side by side: one Eigen fixed-size array per state
// variable (struct-of-arrays), so arithmetic vectorises across the batch.
#pragma once
#include <Eigen/Core>

namespace jbr {

constexpr int kLanes = 8;  // runs per block (one AVX-512 / two AVX2 registers)

template <int W>
using Vec = Eigen::Array<double, W, 1>;

}  // namespace jbr
