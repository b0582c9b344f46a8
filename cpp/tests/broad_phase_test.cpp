// The grid broad phase (cpp/src/broad_phase.hpp) against all pairs.
#include "../src/broad_phase.hpp"

#include <gtest/gtest.h>

#include <random>
#include <set>
#include <utility>

namespace dcdc::internal {
namespace {

using Pairs = std::set<std::pair<int, int>>;

Pairs AllPairs(const Eigen::Matrix3Xd& lo, const Eigen::Matrix3Xd& hi, double threshold) {
  Pairs out;
  for (Eigen::Index i = 0; i < lo.cols(); ++i) {
    for (Eigen::Index j = i + 1; j < lo.cols(); ++j) {
      bool near = true;
      for (int q = 0; q < 3; ++q) {
        near = near && lo(q, j) - hi(q, i) < threshold && lo(q, i) - hi(q, j) < threshold;
      }
      if (near) out.insert({static_cast<int>(i), static_cast<int>(j)});
    }
  }
  return out;
}

Pairs Grid(GridBroadPhase& grid, const Eigen::Matrix3Xd& lo, const Eigen::Matrix3Xd& hi,
           double threshold, int* reported) {
  Pairs out;
  *reported = 0;
  grid.ForEach(lo, hi, threshold, [&](int i, int j) {
    EXPECT_LT(i, j);
    ++*reported;
    out.insert({i, j});
  });
  return out;
}

TEST(GridBroadPhase, FindsExactlyTheNearPairsOnce) {
  std::mt19937 rng(7);
  GridBroadPhase grid;  // reused: buffers from the last call must not leak
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 1 + trial * 7;
    std::uniform_real_distribution<double> where(-30.0, 30.0), size(0.0, trial % 3 ? 0.5 : 8.0);
    Eigen::Matrix3Xd lo(3, n), hi(3, n);
    for (int i = 0; i < n; ++i) {
      for (int q = 0; q < 3; ++q) {
        // trial % 4 == 0: a planar team (z = 0), as the generated grids
        lo(q, i) = q == 2 && trial % 4 == 0 ? 0.0 : where(rng);
        hi(q, i) = lo(q, i) + (q == 2 && trial % 4 == 0 ? 0.0 : size(rng));
      }
    }
    for (double threshold : {0.0, 0.7, 2.6, 25.0}) {
      int reported = 0;
      const Pairs expected = AllPairs(lo, hi, threshold);
      const Pairs found = Grid(grid, lo, hi, threshold, &reported);
      EXPECT_EQ(found, expected) << "trial " << trial << " threshold " << threshold;
      EXPECT_EQ(reported, static_cast<int>(found.size())) << "a pair reported twice";
    }
  }
}

TEST(GridBroadPhase, PairsAtTheThresholdAreDecidedByTheExactTest) {
  // Boxes exactly `threshold` apart are not near; a hair closer they are,
  // even far from the origin, where a rounded grid could split them.
  for (double offset : {0.0, 1e6}) {
    Eigen::Matrix3Xd lo(3, 3), hi(3, 3);
    lo << offset, offset + 3.0, offset + 5.9999999999, 0, 0, 0, 0, 0, 0;
    hi = lo;
    GridBroadPhase grid;
    int reported = 0;
    const Pairs found = Grid(grid, lo, hi, 3.0, &reported);
    EXPECT_EQ(found, AllPairs(lo, hi, 3.0)) << "offset " << offset;
    EXPECT_EQ(found.count({1, 2}), 1u) << "offset " << offset;
    EXPECT_EQ(found.count({0, 1}), 0u) << "offset " << offset;
  }
}

TEST(GridBroadPhase, ADenseColumnCostsLinearEntries) {
  // A 200 x 200 planar grid of points 1 m apart: each point enters at most 4
  // cells at threshold 1.5, and only neighbours are reported.
  const int side = 200, n = side * side;
  Eigen::Matrix3Xd p(3, n);
  for (int i = 0; i < n; ++i) p.col(i) << i % side, i / side, 0.0;
  GridBroadPhase grid;
  long long pairs = 0;
  grid.ForEach(p, p, 1.5, [&](int, int) { ++pairs; });
  EXPECT_LE(grid.entries(), 4 * n);
  EXPECT_LE(grid.cells(), 2 * n + 64);
  // 8-neighbourhood: 2 side (side - 1) edges plus 2 (side - 1)^2 diagonals
  EXPECT_EQ(pairs, 2LL * side * (side - 1) + 2LL * (side - 1) * (side - 1));
}

}  // namespace
}  // namespace dcdc::internal
