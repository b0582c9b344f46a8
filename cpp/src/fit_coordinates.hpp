// Internal to the fit: box-constrained coordinates for the constrained
// weights, so that Ceres sees only bounds on its parameters and every
// parameter vector inside the box maps to weights that meet their bounds
// and sums exactly.
//
//   alpha control point: the value itself, box [alpha_min, alpha_max];
//   a follower's m weights at one control point: m - 1 fractions s_k in
//   [0, 1] by stick breaking,
//     R = 1; for k = 0..m-2:
//       L_k = max(lo, R - (m-1-k) hi),  U_k = min(hi, R - (m-1-k) lo)
//       beta_k = L_k + (U_k - L_k) s_k;  R -= beta_k
//     beta_{m-1} = R.
// [L_k, U_k] ⊂ [lo, hi] is exactly the range of beta_k that leaves the rest
// a feasible remainder, so the map covers the capped simplex and the last
// weight lands in [lo, hi]. For m = 2 it is linear (beta_0 = L + (U-L) s,
// beta_1 = 1 - beta_0); for m >= 3 it is piecewise linear (the max/min).
#pragma once

#include <Eigen/Core>

namespace dcdc::internal {

// beta (m) from s (m - 1, each clamped to [0, 1]); jacobian (m x (m - 1),
// row-major) if not null.
void GroupFromS(const double* s, int m, double lo, double hi, double* beta, double* jacobian);
void SFromGroup(const double* beta, int m, double lo, double hi, double* s);

// A follower whose capped simplex is a single point (one leader, or
// m lo = 1, or m hi = 1): its weights are fixed, with these values.
bool GroupIsFixed(int m, double lo, double hi);
double FixedGroupValue(int m, double lo, double hi);

}  // namespace dcdc::internal
