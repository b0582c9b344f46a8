// Internal: binomial coefficients C(m, l) for Leibniz' rule up to snap.
#pragma once

namespace dcdc::internal {

constexpr double kBinomial[5][5] = {
    {1, 0, 0, 0, 0}, {1, 1, 0, 0, 0}, {1, 2, 1, 0, 0}, {1, 3, 3, 1, 0}, {1, 4, 6, 4, 1}};

}  // namespace dcdc::internal
