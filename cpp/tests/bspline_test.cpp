#include "dcdc/bspline.hpp"

#include <gtest/gtest.h>

#include <random>

namespace dcdc {
namespace {

TEST(BSplineBasis, LinearBasisIsHatFunctions) {
  // Degree 1, 3 control points on [0, 2]: knots 0 0 1 2 2.
  const BSplineBasis basis = BSplineBasis::Uniform(1, 3, 0.0, 2.0);
  const Eigen::VectorXd at_half = basis.Dense(0.5, 0);
  EXPECT_DOUBLE_EQ(at_half[0], 0.5);
  EXPECT_DOUBLE_EQ(at_half[1], 0.5);
  EXPECT_DOUBLE_EQ(at_half[2], 0.0);
  const Eigen::VectorXd slope = basis.Dense(1.5, 1);
  EXPECT_DOUBLE_EQ(slope[0], 0.0);
  EXPECT_DOUBLE_EQ(slope[1], -1.0);
  EXPECT_DOUBLE_EQ(slope[2], 1.0);
}

TEST(BSplineBasis, QuadraticBezierValues) {
  // One span, degree 2: Bernstein polynomials (1-u)^2, 2u(1-u), u^2, u = t/4.
  const BSplineBasis basis = BSplineBasis::Uniform(2, 3, 0.0, 4.0);
  const double u = 0.25;
  const Eigen::VectorXd v = basis.Dense(1.0, 0);
  EXPECT_NEAR(v[0], (1 - u) * (1 - u), 1e-15);
  EXPECT_NEAR(v[1], 2 * u * (1 - u), 1e-15);
  EXPECT_NEAR(v[2], u * u, 1e-15);
  const Eigen::VectorXd d2 = basis.Dense(1.0, 2);  // d2/dt2 = (2, -4, 2) / 16
  EXPECT_NEAR(d2[0], 2.0 / 16, 1e-15);
  EXPECT_NEAR(d2[1], -4.0 / 16, 1e-15);
  EXPECT_NEAR(d2[2], 2.0 / 16, 1e-15);
}

TEST(BSplineBasis, PartitionOfUnityAndNonNegativeOnDenseSamples) {
  const BSplineBasis basis = BSplineBasis::Uniform(5, 17, -3.0, 57.0);
  for (int k = 0; k <= 6000; ++k) {
    const double t = -3.0 + 60.0 * k / 6000.0;
    Eigen::MatrixXd local(5, 6);
    basis.Evaluate(t, 4, local);
    EXPECT_NEAR(local.row(0).sum(), 1.0, 1e-14) << "t = " << t;
    EXPECT_GE(local.row(0).minCoeff(), 0.0) << "t = " << t;
    for (int m = 1; m <= 4; ++m) EXPECT_NEAR(local.row(m).sum(), 0.0, 1e-9) << "t = " << t;
  }
}

TEST(BSplineBasis, BoundsOnControlPointsHoldAtEveryTime) {
  const BSplineBasis basis = BSplineBasis::Uniform(5, 12, 0.0, 60.0);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> in_bounds(0.35, 0.65);
  Eigen::VectorXd a(12), b(12);
  for (int c = 0; c < 12; ++c) {
    a[c] = in_bounds(rng);
    b[c] = 1.0 - a[c];  // two weights summing to one on every control point
  }
  for (int k = 0; k <= 10000; ++k) {
    const double t = 60.0 * k / 10000.0;
    const Eigen::VectorXd n = basis.Dense(t, 0);
    const double wa = n.dot(a), wb = n.dot(b);
    EXPECT_GE(wa, 0.35 - 1e-15);
    EXPECT_LE(wa, 0.65 + 1e-15);
    EXPECT_NEAR(wa + wb, 1.0, 1e-14);
  }
}

TEST(BSplineBasis, DerivativesMatchFiniteDifferences) {
  const BSplineBasis basis = BSplineBasis::Uniform(5, 10, 0.0, 10.0);
  const double h = 1e-5;
  for (double t : {0.3, 1.7, 2.2222, 4.9, 8.1, 9.6}) {
    for (int m = 1; m <= 4; ++m) {
      const Eigen::VectorXd fd =
          (basis.Dense(t + h, m - 1) - basis.Dense(t - h, m - 1)) / (2 * h);
      const Eigen::VectorXd exact = basis.Dense(t, m);
      EXPECT_LT((fd - exact).lpNorm<Eigen::Infinity>(), 1e-5 * (1 + exact.norm()))
          << "t = " << t << ", order " << m;
    }
  }
}

TEST(BSplineBasis, HigherOrdersThanDegreeAreZero) {
  const BSplineBasis basis = BSplineBasis::Uniform(2, 4, 0.0, 1.0);
  EXPECT_EQ(basis.Dense(0.4, 3).norm(), 0.0);
  EXPECT_EQ(basis.Dense(0.4, 4).norm(), 0.0);
}

TEST(BSplineBasis, EndpointsAreClamped) {
  const BSplineBasis basis = BSplineBasis::Uniform(5, 8, 0.0, 1.0);
  EXPECT_DOUBLE_EQ(basis.Dense(0.0, 0)[0], 1.0);
  EXPECT_DOUBLE_EQ(basis.Dense(1.0, 0)[7], 1.0);
}

TEST(BSplineBasis, RejectsBadInput) {
  EXPECT_THROW(BSplineBasis::Uniform(0, 4, 0.0, 1.0), std::invalid_argument);
  EXPECT_THROW(BSplineBasis::Uniform(5, 5, 0.0, 1.0), std::invalid_argument);
  EXPECT_THROW(BSplineBasis::Uniform(3, 6, 1.0, 1.0), std::invalid_argument);
  EXPECT_THROW(BSplineBasis::Uniform(3, 6, 0.0, NAN), std::invalid_argument);
  EXPECT_THROW(BSplineBasis(2, {0, 0, 1, 1, 1}), std::invalid_argument);  // not clamped at t0
  // An interior knot on tf would leave an empty last span (0/0 at tf).
  EXPECT_THROW(BSplineBasis(2, {0, 0, 0, 0.5, 1, 1, 1, 1}), std::invalid_argument);
  EXPECT_THROW(BSplineBasis::Uniform(-3, 4, 0.0, 1.0), std::invalid_argument);
  const BSplineBasis basis = BSplineBasis::Uniform(3, 6, 0.0, 1.0);
  Eigen::MatrixXd out(1, 4);
  EXPECT_THROW(basis.Evaluate(1.5, 0, out), std::out_of_range);
  EXPECT_THROW(basis.Evaluate(NAN, 0, out), std::out_of_range);
}

}  // namespace
}  // namespace dcdc
