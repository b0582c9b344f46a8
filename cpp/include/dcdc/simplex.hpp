// The capped simplex {x in R^n : sum x = 1, lo <= x_j <= hi}: the feasible
// set of one follower's weights at one control point (DESIGN.md §1).
#pragma once

#include <Eigen/Core>

namespace dcdc {

// Euclidean projection of y onto the capped simplex: x_j = clip(y_j - tau,
// lo, hi) with the shift tau solving sum x = 1 (exactly, by locating tau
// between the sorted breakpoints y_j - hi and y_j - lo). The result meets
// the bounds exactly and sums to one to rounding (|sum - 1| <= 1e-15 n).
// Requires n lo <= 1 <= n hi and lo <= hi; throws std::invalid_argument
// otherwise or for non-finite y.
Eigen::VectorXd ProjectToCappedSimplex(const Eigen::Ref<const Eigen::VectorXd>& y, double lo,
                                       double hi);

}  // namespace dcdc
