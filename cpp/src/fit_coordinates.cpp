#include "fit_coordinates.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace dcdc::internal {

bool GroupIsFixed(int m, double lo, double hi) {
  return m == 1 || std::abs(m * lo - 1.0) < 1e-15 || std::abs(m * hi - 1.0) < 1e-15;
}

double FixedGroupValue(int m, double lo, double hi) {
  if (m == 1) return 1.0;
  return std::abs(m * lo - 1.0) < 1e-15 ? lo : hi;
}

void GroupFromS(const double* s, int m, double lo, double hi, double* beta, double* jacobian) {
  const int t = m - 1;
  double remainder = 1.0;
  // d remainder / ds, forward mode.
  double dr_small[32];
  std::vector<double> dr_large;
  double* dr = dr_small;
  if (t > 32) {
    dr_large.resize(t);
    dr = dr_large.data();
  }
  std::fill(dr, dr + t, 0.0);
  for (int k = 0; k < t; ++k) {
    const int rest = t - k;
    const double l_raw = remainder - rest * hi, u_raw = remainder - rest * lo;
    const bool l_free = l_raw > lo, u_free = u_raw < hi;  // the branch that depends on R
    const double low = l_free ? l_raw : lo;
    const double high = std::max(low, u_free ? u_raw : hi);  // rounding can cross them
    const double fraction = std::clamp(s[k], 0.0, 1.0);
    beta[k] = std::clamp(low + (high - low) * fraction, low, high);
    if (jacobian != nullptr) {
      for (int j = 0; j < t; ++j) {
        const double dl = l_free ? dr[j] : 0.0, dh = u_free ? dr[j] : 0.0;
        double d = dl + (dh - dl) * fraction;
        if (j == k) d += high - low;
        jacobian[k * t + j] = d;
        dr[j] -= d;
      }
    }
    remainder -= beta[k];
  }
  beta[t] = std::clamp(remainder, lo, hi);
  if (jacobian != nullptr) {
    for (int j = 0; j < t; ++j) jacobian[t * t + j] = dr[j];
  }
}

void SFromGroup(const double* beta, int m, double lo, double hi, double* s) {
  double remainder = 1.0;
  for (int k = 0; k + 1 < m; ++k) {
    const int rest = m - 1 - k;
    const double low = std::max(lo, remainder - rest * hi);
    const double high = std::max(low, std::min(hi, remainder - rest * lo));
    s[k] = high > low ? std::clamp((beta[k] - low) / (high - low), 0.0, 1.0) : 0.5;
    remainder -= beta[k];
  }
}

}  // namespace dcdc::internal
