#include "dcdc/path.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace dcdc {
namespace {

// Central finite difference of derivative `order - 1`.
Eigen::Vector3d FiniteDifference(const Path& path, double t, int order, double h = 1e-4) {
  Eigen::Matrix3Xd plus(3, order), minus(3, order);
  path.Evaluate(t + h, order - 1, plus);
  path.Evaluate(t - h, order - 1, minus);
  return (plus.col(order - 1) - minus.col(order - 1)) / (2 * h);
}

TEST(EllipsePath, PaperEllipseValues) {
  const EllipsePath path(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60);
  EXPECT_TRUE(path.Position(0).isApprox(Eigen::Vector3d(100, 0, 10), 1e-14));
  EXPECT_NEAR((path.Position(15) - Eigen::Vector3d(0, 80, 10)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((path.Position(30) - Eigen::Vector3d(-100, 0, 10)).norm(), 0.0, 1e-12);
  // Speed at t = 0 is b w = 80 * 2 pi / 60.
  Eigen::Matrix3Xd d(3, 5);
  path.Evaluate(0, 4, d);
  EXPECT_NEAR(d(1, 1), 80 * 2 * M_PI / 60, 1e-12);
  // Snap of x at t = 0 is a w^4.
  EXPECT_NEAR(d(0, 4), 100 * std::pow(2 * M_PI / 60, 4), 1e-15);
}

TEST(EllipsePath, DerivativesMatchFiniteDifferences) {
  const EllipsePath path(100, 80, 60, Eigen::Vector3d(3, -2, 10), 0, 60, 0.3);
  for (double t : {1.0, 17.3, 44.4}) {
    Eigen::Matrix3Xd d(3, 5);
    path.Evaluate(t, 4, d);
    for (int m = 1; m <= 4; ++m) {
      EXPECT_LT((FiniteDifference(path, t, m) - d.col(m)).norm(), 1e-6 * (1 + d.col(m).norm()))
          << "t = " << t << ", order " << m;
    }
  }
}

TEST(EllipsePath, RejectsBadInput) {
  const Eigen::Vector3d c(0, 0, 10);
  EXPECT_THROW(EllipsePath(-1, 80, 60, c, 0, 60), std::invalid_argument);
  EXPECT_THROW(EllipsePath(100, NAN, 60, c, 0, 60), std::invalid_argument);
  EXPECT_THROW(EllipsePath(100, 80, 0, c, 0, 60), std::invalid_argument);
  EXPECT_THROW(EllipsePath(100, 80, 60, c, 10, 5), std::invalid_argument);
  const EllipsePath path(100, 80, 60, c, 0, 60);
  EXPECT_THROW(path.Position(61), std::out_of_range);
}

class WaypointPathTest : public ::testing::Test {
 protected:
  WaypointPathTest()
      : times_((Eigen::VectorXd(5) << 0, 4, 9, 12, 20).finished()),
        points_((Eigen::Matrix3Xd(3, 5) << 0, 10, 30, 30, 0,   //
                 0, 5, 5, 20, 0,                                 //
                 10, 12, 15, 15, 10).finished()),
        path_(times_, points_) {}
  Eigen::VectorXd times_;
  Eigen::Matrix3Xd points_;
  WaypointPath path_;
};

TEST_F(WaypointPathTest, InterpolatesEveryWaypoint) {
  for (int k = 0; k < 5; ++k) {
    EXPECT_LT((path_.Position(times_[k]) - points_.col(k)).norm(), 1e-9) << "waypoint " << k;
  }
}

TEST_F(WaypointPathTest, StartsAndEndsAtRest) {
  Eigen::Matrix3Xd d(3, 3);
  for (double t : {0.0, 20.0}) {
    path_.Evaluate(t, 2, d);
    EXPECT_LT(d.col(1).norm(), 1e-9);
    EXPECT_LT(d.col(2).norm(), 1e-9);
  }
}

TEST_F(WaypointPathTest, ContinuousUpToSnapAcrossWaypoints) {
  Eigen::Matrix3Xd left(3, 5), right(3, 5);
  for (int k = 1; k < 4; ++k) {
    path_.Evaluate(times_[k] - 1e-9, 4, left);
    path_.Evaluate(times_[k] + 1e-9, 4, right);
    for (int m = 0; m <= 4; ++m) {
      EXPECT_LT((left.col(m) - right.col(m)).norm(), 1e-5 * (1 + left.col(m).norm()))
          << "waypoint " << k << ", order " << m;
    }
  }
}

TEST_F(WaypointPathTest, DerivativesMatchFiniteDifferences) {
  for (double t : {1.1, 6.0, 10.5, 17.0}) {
    Eigen::Matrix3Xd d(3, 5);
    path_.Evaluate(t, 4, d);
    for (int m = 1; m <= 4; ++m) {
      EXPECT_LT((FiniteDifference(path_, t, m) - d.col(m)).norm(), 1e-5 * (1 + d.col(m).norm()))
          << "t = " << t << ", order " << m;
    }
  }
}

TEST(WaypointPath, RejectsBadWaypoints) {
  Eigen::Matrix3Xd two = Eigen::Matrix3Xd::Zero(3, 2);
  EXPECT_THROW(WaypointPath(Eigen::VectorXd::Zero(1), Eigen::Matrix3Xd::Zero(3, 1)),
               std::invalid_argument);
  EXPECT_THROW(WaypointPath((Eigen::VectorXd(2) << 1, 1).finished(), two), std::invalid_argument);
  two(0, 1) = INFINITY;
  EXPECT_THROW(WaypointPath((Eigen::VectorXd(2) << 0, 1).finished(), two), std::invalid_argument);
  try {
    WaypointPath((Eigen::VectorXd(3) << 0, 5, 3).finished(), Eigen::Matrix3Xd::Zero(3, 3));
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("waypoint 3"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace dcdc

TEST(PathBounds, MaxAccelerationBoundsTheSampledAccelerationOnEverySegment) {
  Eigen::VectorXd times(4);
  times << 0.0, 10.0, 25.0, 40.0;
  Eigen::Matrix3Xd points(3, 4);
  points << 0, 50, -20, 10,  //
      0, 30, 60, -5,         //
      10, 12, 30, 10;
  const dcdc::WaypointPath waypoints(times, points);
  const dcdc::EllipsePath ellipse(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60);
  for (const dcdc::Path* path : std::vector<const dcdc::Path*>{&waypoints, &ellipse}) {
    Eigen::Matrix3Xd out(3, 3);
    double tightest = 0.0;  // the largest sampled / bound ratio: the bound is not vacuous
    for (double ta = path->t0(); ta + 0.5 <= path->tf(); ta += 0.5) {
      const Eigen::Vector3d bound = path->MaxAcceleration(ta, ta + 0.5);
      for (int k = 0; k <= 50; ++k) {
        path->Evaluate(ta + 0.01 * k, 2, out);
        for (int a = 0; a < 3; ++a) {
          EXPECT_LE(std::abs(out(a, 2)), bound[a] + 1e-9) << path->Describe() << " t=" << ta + 0.01 * k;
          if (bound[a] > 0) tightest = std::max(tightest, std::abs(out(a, 2)) / bound[a]);
        }
      }
    }
    EXPECT_GT(tightest, 0.3) << path->Describe();  // the convex hull of d''s control points
  }
}
