// The certificates' segment kernels (dcdc/segments.hpp) against brute force.
#include "dcdc/segments.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <tuple>
#include <vector>

#include "dcdc/threads.hpp"

namespace dcdc {
namespace {

// Boxes of `agents` agents on `segments` segments, dims axes: a crowd of
// small boxes with some large ones, planar in z when `planar`.
void RandomBoxes(std::mt19937& rng, int segments, int agents, int dims, bool planar, RowMatrixXd* lo,
                 RowMatrixXd* hi) {
  std::uniform_real_distribution<double> where(-20.0, 20.0), size(0.0, 0.6), large(0.0, 6.0);
  lo->resize(static_cast<Eigen::Index>(segments) * agents, dims);
  hi->resize(lo->rows(), dims);
  for (Eigen::Index r = 0; r < lo->rows(); ++r) {
    const bool big = r % 13 == 0;
    for (int q = 0; q < dims; ++q) {
      const double x = planar && q == 2 ? 0.0 : where(rng);
      (*lo)(r, q) = x;
      (*hi)(r, q) = x + (big ? large(rng) : size(rng));
    }
  }
}

using Pair = std::tuple<int, int, int, double>;

std::vector<Pair> AllPairs(const RowMatrixXd& lo, const RowMatrixXd& hi, int agents, double threshold) {
  std::vector<Pair> out;
  const int segments = static_cast<int>(lo.rows() / agents);
  for (int k = 0; k < segments; ++k) {
    for (int i = 0; i < agents; ++i) {
      for (int j = i + 1; j < agents; ++j) {
        double gap = 0.0;
        for (Eigen::Index q = 0; q < lo.cols(); ++q) {
          gap = std::max({gap, lo(k * agents + i, q) - hi(k * agents + j, q),
                          lo(k * agents + j, q) - hi(k * agents + i, q)});
        }
        if (gap < threshold) out.emplace_back(k, i, j, gap);
      }
    }
  }
  return out;  // in (segment, i, j) order
}

std::vector<Pair> AsPairs(const SegmentPairs& p) {
  std::vector<Pair> out;
  for (size_t n = 0; n < p.segment.size(); ++n) out.emplace_back(p.segment[n], p.first[n], p.second[n], p.gap[n]);
  return out;
}

TEST(NearSegmentPairs, AreExactlyTheBruteForcePairsInOrder) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 24; ++trial) {
    const int agents = 1 + trial * 9, segments = 1 + trial % 5, dims = trial % 3 ? 3 : 2;
    RowMatrixXd lo, hi;
    RandomBoxes(rng, segments, agents, dims, trial % 4 == 1, &lo, &hi);
    for (const double threshold : {0.0, 0.3, 2.5}) {
      const std::vector<Pair> want = AllPairs(lo, hi, agents, threshold);
      EXPECT_EQ(AsPairs(NearSegmentPairs(lo, hi, agents, threshold)), want)
          << agents << " agents, " << segments << " segments, " << dims << " axes, threshold " << threshold;
    }
  }
}

// Restores the thread count and this thread's limit however the test ends.
struct ThreadsGuard {
  int before = Threads();
  ~ThreadsGuard() {
    SetThreads(before);
    LimitThisThread(0);
  }
};

TEST(NearSegmentPairs, TheSameOnAnyThreadCount) {
  std::mt19937 rng(3);
  RowMatrixXd lo, hi;
  RandomBoxes(rng, 40, 3000, 3, true, &lo, &hi);
  ThreadsGuard guard;
  SetThreads(1);
  const std::vector<Pair> one = AsPairs(NearSegmentPairs(lo, hi, 3000, 0.5));
  ASSERT_FALSE(one.empty());
  for (const int threads : {2, 8}) {
    SetThreads(threads);
    EXPECT_EQ(AsPairs(NearSegmentPairs(lo, hi, 3000, 0.5)), one) << threads << " threads";
  }
  LimitThisThread(1);  // as a map_in_order worker of 8 on 8 threads
  EXPECT_EQ(AsPairs(NearSegmentPairs(lo, hi, 3000, 0.5)), one) << "limited to 1";
  EXPECT_THROW(LimitThisThread(-1), std::invalid_argument);
}

TEST(NearSegmentPairs, BadInputIsAClearError) {
  RowMatrixXd lo = RowMatrixXd::Zero(6, 3), hi = RowMatrixXd::Zero(6, 3);
  EXPECT_THROW(NearSegmentPairs(lo, hi, 4, 1.0), std::invalid_argument);  // 6 rows, not segments of 4
  EXPECT_THROW(NearSegmentPairs(lo, RowMatrixXd::Zero(6, 2), 3, 1.0), std::invalid_argument);
  EXPECT_THROW(NearSegmentPairs(RowMatrixXd::Zero(6, 4), RowMatrixXd::Zero(6, 4), 3, 1.0), std::invalid_argument);
  EXPECT_THROW(NearSegmentPairs(lo, hi, 3, -1.0), std::invalid_argument);
  EXPECT_THROW(NearSegmentPairs(lo, hi, 3, std::nan("")), std::invalid_argument);
  lo(1, 0) = 1.0;  // above its hi
  EXPECT_THROW(NearSegmentPairs(lo, hi, 3, 1.0), std::invalid_argument);
  lo(1, 0) = 0.0;
  lo(2, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(NearSegmentPairs(lo, hi, 3, 1.0), std::invalid_argument);
  EXPECT_TRUE(NearSegmentPairs(RowMatrixXd::Zero(0, 3), RowMatrixXd::Zero(0, 3), 0, 1.0).segment.empty());
}

TEST(SegmentLowerBound, IsTheMinimumOverTheSegment) {
  std::mt19937 rng(5);
  std::normal_distribution<double> normal(0.0, 2.0);
  std::uniform_real_distribution<double> err(0.0, 0.5);
  const int rows = 400;
  RowMatrixXd a(rows, 3), b(rows, 3), e(rows, 3);
  for (int r = 0; r < rows; ++r) {
    for (int q = 0; q < 3; ++q) {
      a(r, q) = normal(rng);
      b(r, q) = r % 7 == 0 && q == 1 ? 0.0 : normal(rng);  // an axis standing still
      e(r, q) = err(rng);
    }
  }
  e(3, 2) = std::numeric_limits<double>::infinity();  // an axis that does not count
  Eigen::VectorXd value, s;
  SegmentLowerBound(a, b, e, &value, &s);
  ASSERT_EQ(value.size(), rows);
  const auto at = [&](int r, double t) {
    double v = -std::numeric_limits<double>::infinity();
    for (int q = 0; q < 3; ++q) v = std::max(v, std::abs(a(r, q) + t * b(r, q)) - e(r, q));
    return v;
  };
  for (int r = 0; r < rows; ++r) {
    ASSERT_GE(s[r], 0.0);
    ASSERT_LE(s[r], 1.0);
    EXPECT_DOUBLE_EQ(value[r], at(r, s[r])) << "row " << r;
    double sampled = std::numeric_limits<double>::infinity();
    for (int k = 0; k <= 20000; ++k) sampled = std::min(sampled, at(r, k / 20000.0));
    EXPECT_LE(value[r], sampled + 1e-12) << "row " << r;   // never above the minimum
    EXPECT_GE(value[r], sampled - 2e-3) << "row " << r;    // and the grid comes within its step of it
  }
  EXPECT_THROW(SegmentLowerBound(a, b.leftCols(2), e, &value, &s), std::invalid_argument);
}

}  // namespace
}  // namespace dcdc
