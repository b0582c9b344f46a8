// Internal to the certificates: a uniform-grid broad phase over axis-aligned
// boxes. It reports every pair (i, j), i < j, whose boxes come within
// `threshold` on every axis:
//   lo_j[q] - hi_i[q] < threshold  and  lo_i[q] - hi_j[q] < threshold,  q = x, y, z
// (exactly the test of the plan certificate), each pair once.
//
// Why a grid: sweep and prune along one axis examines, for every box, all
// boxes whose x-interval is near, which for a planar team of N agents on a
// square is a whole column of sqrt(N) of them: O(N^1.5) per call, growing with
// the square of the density along the sweep. A grid of cells of side at
// least `threshold` examines only the boxes sharing a cell: O(N + pairs) for
// boxes of bounded size and density.
//
// Rigour (the certificate must see every near pair): each box, grown by
// threshold / 2 plus a slack far above the rounding error, is entered into
// every cell it overlaps, so two boxes within the threshold share a cell;
// grid indices are floor((x - origin) / cell), monotone in x, so rounding
// never separates them. A pair is reported only from the cell holding the
// low corner of the overlap of its two cell ranges (integer arithmetic), so
// once. The exact test above then filters the shared-cell pairs.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace dcdc::internal {

class GridBroadPhase {
 public:
  // Enumerates the near pairs of boxes [lo, hi] (3 x N, lo <= hi) for a
  // finite threshold >= 0, calling pair(i, j) with i < j, in an order that
  // depends on the boxes (callers that keep a best pair break ties
  // themselves). The buffers are kept between calls.
  template <typename Pair>
  void ForEach(const Eigen::Matrix3Xd& lo, const Eigen::Matrix3Xd& hi, double threshold,
               Pair&& pair) {
    Build(lo, hi, threshold);
    const int cells = static_cast<int>(start_.size()) - 1;
    for (int c = 0; c < cells; ++c) {
      const int begin = start_[c], end = start_[c + 1];
      if (end - begin < 2) continue;
      const std::int64_t cx = c % nx_, cy = (c / nx_) % ny_, cz = c / (nx_ * ny_);
      for (int a = begin; a < end; ++a) {
        const int i = entries_[a];
        for (int b = a + 1; b < end; ++b) {
          const int j = entries_[b];
          // Reported from the low corner of the shared cells only.
          if (std::max(first_(0, i), first_(0, j)) != cx || std::max(first_(1, i), first_(1, j)) != cy ||
              std::max(first_(2, i), first_(2, j)) != cz) {
            continue;
          }
          bool near = true;
          for (int q = 0; q < 3 && near; ++q) {
            near = lo(q, j) - hi(q, i) < threshold && lo(q, i) - hi(q, j) < threshold;
          }
          if (near) pair(std::min(i, j), std::max(i, j));
        }
      }
    }
  }

  // Number of cells and of (box, cell) entries of the last call.
  int cells() const { return static_cast<int>(start_.size()) - 1; }
  int entries() const { return static_cast<int>(entries_.size()); }

 private:
  void Build(const Eigen::Matrix3Xd& lo, const Eigen::Matrix3Xd& hi, double threshold);

  std::int64_t nx_ = 1, ny_ = 1;
  Eigen::Matrix<std::int64_t, 3, Eigen::Dynamic> first_, last_;  // cell range per box
  std::vector<int> start_, entries_;                             // CSR: boxes per cell
};

}  // namespace dcdc::internal
