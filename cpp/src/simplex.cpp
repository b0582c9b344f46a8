#include "dcdc/simplex.hpp"

#include <algorithm>
#include <stdexcept>
#include <vector>

namespace dcdc {
namespace {

double ClippedSum(const Eigen::Ref<const Eigen::VectorXd>& y, double tau, double lo, double hi) {
  double sum = 0.0;
  for (Eigen::Index j = 0; j < y.size(); ++j) sum += std::clamp(y[j] - tau, lo, hi);
  return sum;
}

}  // namespace

Eigen::VectorXd ProjectToCappedSimplex(const Eigen::Ref<const Eigen::VectorXd>& y, double lo,
                                       double hi) {
  const int n = static_cast<int>(y.size());
  if (n < 1 || !(lo <= hi) || n * lo > 1.0 + 1e-12 || n * hi < 1.0 - 1e-12) {
    throw std::invalid_argument("ProjectToCappedSimplex: empty capped simplex");
  }
  if (!y.allFinite()) throw std::invalid_argument("ProjectToCappedSimplex: non-finite input");
  // g(tau) = sum clip(y - tau) falls from n hi to n lo, linearly between the
  // sorted breakpoints; find the bracket where it crosses 1.
  std::vector<double> breaks;
  breaks.reserve(2 * n);
  for (int j = 0; j < n; ++j) {
    breaks.push_back(y[j] - hi);
    breaks.push_back(y[j] - lo);
  }
  std::sort(breaks.begin(), breaks.end());
  double tau = breaks.front();
  if (ClippedSum(y, breaks.front(), lo, hi) <= 1.0) {
    tau = breaks.front();  // every x_j = hi: n hi = 1
  } else if (ClippedSum(y, breaks.back(), lo, hi) >= 1.0) {
    tau = breaks.back();  // every x_j = lo: n lo = 1
  } else {
    size_t k = 0;
    while (ClippedSum(y, breaks[k + 1], lo, hi) > 1.0) ++k;
    const double a = breaks[k], b = breaks[k + 1];
    const double ga = ClippedSum(y, a, lo, hi), gb = ClippedSum(y, b, lo, hi);
    tau = ga == gb ? a : a + (ga - 1.0) * (b - a) / (ga - gb);
  }
  Eigen::VectorXd x(n);
  for (int j = 0; j < n; ++j) x[j] = std::clamp(y[j] - tau, lo, hi);
  // Put the rounding error of the sum on a component with room for it.
  const double error = x.sum() - 1.0;
  for (int j = 0; j < n && error != 0.0; ++j) {
    const double v = x[j] - error;
    if (v >= lo && v <= hi) {
      x[j] = v;
      break;
    }
  }
  return x;
}

}  // namespace dcdc
