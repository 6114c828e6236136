// MODEL.md §1: physical constants of air and the flow-law constants.
#pragma once
#include <cmath>

namespace jbr {

constexpr double kGamma = 1.4;   // heat-capacity ratio
constexpr double kR = 287.0;     // J/(kg K)
constexpr double kG = 9.81;      // m/s^2
constexpr double kMu = 1.81e-5;  // Pa s
constexpr double kPi = 3.14159265358979323846;

// eq. 3-6c, critical pressure ratio (2/(γ+1))^(γ/(γ−1)) ≈ 0.5283
inline const double kOmega = std::pow(2.0 / (kGamma + 1.0), kGamma / (kGamma - 1.0));
// eq. 3-6a, choked constant, sqrt(K s^2 / m^2)
inline const double kC1 =
    std::sqrt(kGamma / kR * std::pow(2.0 / (kGamma + 1.0), (kGamma + 1.0) / (kGamma - 1.0)));
// eq. 3-6b, subsonic constant
inline const double kC2 = std::sqrt(2.0 * kGamma / (kR * (kGamma - 1.0)));

}  // namespace jbr
