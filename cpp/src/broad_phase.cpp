#include "broad_phase.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace dcdc::internal {

void GridBroadPhase::Build(const Eigen::Matrix3Xd& lo, const Eigen::Matrix3Xd& hi, double threshold) {
  if (!(threshold >= 0) || !std::isfinite(threshold)) {
    throw std::invalid_argument("broad phase: the threshold must be finite and >= 0");
  }
  const Eigen::Index n = lo.cols();
  start_.assign(2, 0);
  entries_.clear();
  nx_ = ny_ = 1;
  first_.setZero(3, n);
  last_.setZero(3, n);
  if (n == 0) return;
  // Grown boxes; the slack covers the rounding of these sums many times over.
  const double scale = std::max(lo.cwiseAbs().maxCoeff(), hi.cwiseAbs().maxCoeff());
  const double grow = 0.5 * threshold + 1e-9 * (1.0 + threshold) + 1e-12 * scale;
  const Eigen::Vector3d origin = lo.rowwise().minCoeff().array() - grow;
  const Eigen::Vector3d extent = (hi.rowwise().maxCoeff() - origin).array() + grow;
  // Cells wider than a grown point (so a planar team takes one layer of
  // cells) plus a typical box (the mean of the largest sides), at most about
  // 2 N of them: a sparse team gets larger cells, which costs pair tests but
  // never misses one.
  double side = (2.0 * grow + ((hi - lo).colwise().maxCoeff()).mean()) * (1.0 + 1e-9);
  side = std::max(side, 1e-9 * (1.0 + scale));
  std::int64_t count[3];
  for (;;) {
    for (int q = 0; q < 3; ++q) count[q] = static_cast<std::int64_t>(std::floor(extent[q] / side)) + 1;
    if (count[0] * count[1] * count[2] <= 2 * n + 64) break;
    side *= 1.5;
  }
  nx_ = count[0];
  ny_ = count[1];
  auto cell = [&](double x, int q) {
    return std::min(count[q] - 1, std::max<std::int64_t>(0, static_cast<std::int64_t>(std::floor((x - origin[q]) / side))));
  };
  std::int64_t total = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    std::int64_t cells = 1;
    for (int q = 0; q < 3; ++q) {
      first_(q, i) = cell(lo(q, i) - grow, q);
      last_(q, i) = cell(hi(q, i) + grow, q);
      cells *= last_(q, i) - first_(q, i) + 1;
    }
    total += cells;
  }
  // The cell starts are ints, and the last of them is `total`.
  if (total > std::numeric_limits<int>::max()) throw std::length_error("broad phase: too many grid entries");
  const std::int64_t num_cells = count[0] * count[1] * count[2];
  start_.assign(num_cells + 1, 0);
  auto for_cells = [&](Eigen::Index i, auto&& f) {
    for (std::int64_t z = first_(2, i); z <= last_(2, i); ++z) {
      for (std::int64_t y = first_(1, i); y <= last_(1, i); ++y) {
        for (std::int64_t x = first_(0, i); x <= last_(0, i); ++x) f((z * ny_ + y) * nx_ + x);
      }
    }
  };
  for (Eigen::Index i = 0; i < n; ++i) for_cells(i, [&](std::int64_t c) { ++start_[c + 1]; });
  for (std::int64_t c = 0; c < num_cells; ++c) start_[c + 1] += start_[c];
  entries_.resize(total);
  std::vector<int> fill(start_.begin(), start_.end() - 1);
  for (Eigen::Index i = 0; i < n; ++i) {
    for_cells(i, [&](std::int64_t c) { entries_[fill[c]++] = static_cast<int>(i); });
  }
}

}  // namespace dcdc::internal
