#include "dcdc/simplex.hpp"

#include <gtest/gtest.h>

#include <random>

namespace dcdc {
namespace {

TEST(CappedSimplex, FeasiblePointIsUnchanged) {
  const Eigen::Vector3d y(0.3, 0.3, 0.4);
  EXPECT_LT((ProjectToCappedSimplex(y, 0.2, 0.6) - y).norm(), 1e-15);
}

TEST(CappedSimplex, HandComputedProjections) {
  // Two weights in [0.35, 0.65]: (0.9, 0.3) -> shift 0.1 -> (0.8, 0.2) -> clip (0.65, 0.35).
  const Eigen::Vector2d x = ProjectToCappedSimplex(Eigen::Vector2d(0.9, 0.3), 0.35, 0.65);
  EXPECT_DOUBLE_EQ(x[0], 0.65);
  EXPECT_DOUBLE_EQ(x[1], 0.35);
  // No caps active: subtract the mean excess. (0.5, 0.5, 0.5) -> 1/3 each.
  const Eigen::Vector3d y = ProjectToCappedSimplex(Eigen::Vector3d(0.5, 0.5, 0.5), 0.0, 1.0);
  EXPECT_NEAR(y[0], 1.0 / 3, 1e-15);
  // Upper cap active: (1, 0, 0) with hi = 0.6 -> (0.6, 0.2, 0.2).
  const Eigen::Vector3d z = ProjectToCappedSimplex(Eigen::Vector3d(1, 0, 0), 0.0, 0.6);
  EXPECT_NEAR(z[0], 0.6, 1e-15);
  EXPECT_NEAR(z[1], 0.2, 1e-15);
}

TEST(CappedSimplex, RandomProjectionsAreFeasibleAndOptimal) {
  std::mt19937 rng(3);
  std::normal_distribution<double> normal(0.3, 0.5);
  for (int trial = 0; trial < 2000; ++trial) {
    const int n = 2 + trial % 5;
    const double lo = 0.05, hi = 0.7;
    Eigen::VectorXd y(n);
    for (int j = 0; j < n; ++j) y[j] = normal(rng);
    const Eigen::VectorXd x = ProjectToCappedSimplex(y, lo, hi);
    ASSERT_NEAR(x.sum(), 1.0, 1e-15 * n);
    ASSERT_GE(x.minCoeff(), lo);
    ASSERT_LE(x.maxCoeff(), hi);
    // Optimality (KKT): free components share one shift y_j - x_j.
    double shift = NAN;
    for (int j = 0; j < n; ++j) {
      if (x[j] > lo + 1e-12 && x[j] < hi - 1e-12) {
        if (std::isnan(shift)) shift = y[j] - x[j];
        ASSERT_NEAR(y[j] - x[j], shift, 1e-12);
      }
    }
    // No feasible random point is closer.
    for (int k = 0; k < 5; ++k) {
      Eigen::VectorXd z = x + 0.01 * Eigen::VectorXd::Random(n);
      z = ProjectToCappedSimplex(z, lo, hi);
      ASSERT_GE((z - y).norm(), (x - y).norm() - 1e-12);
    }
  }
}

TEST(CappedSimplex, RejectsEmptySetAndNaN) {
  EXPECT_THROW(ProjectToCappedSimplex(Eigen::Vector3d(0, 0, 0), 0.4, 0.6), std::invalid_argument);
  EXPECT_THROW(ProjectToCappedSimplex(Eigen::Vector2d(NAN, 0), 0.0, 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace dcdc
