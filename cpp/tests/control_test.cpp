#include "dcdc/control.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace dcdc {
namespace {

Measurement Measure(const QuadState& s) {
  return {s.position, s.velocity, s.attitude.toRotationMatrix(), s.angular_velocity};
}

// The paper's ellipse d(t) = (100 cos wt, 80 sin wt, 10), w = 2 pi / 60.
Reference Ellipse(double t) {
  const double w = 2 * M_PI / 60;
  const double c = std::cos(w * t), s = std::sin(w * t);
  Reference r;
  r.position = {100 * c, 80 * s, 10};
  r.velocity = {-100 * w * s, 80 * w * c, 0};
  r.acceleration = {-100 * w * w * c, -80 * w * w * s, 0};
  r.jerk = {100 * std::pow(w, 3) * s, -80 * std::pow(w, 3) * c, 0};
  r.snap = {100 * std::pow(w, 4) * c, 80 * std::pow(w, 4) * s, 0};
  return r;
}

// Closed form of e'''' + 4l e''' + 6l^2 e'' + 4l^3 e' + l^4 e = 0 from
// e(0) = e0 and zero derivatives.
double QuadruplePole(double e0, double lambda, double t) {
  const double x = lambda * t;
  return e0 * std::exp(-x) * (1 + x + x * x / 2 + x * x * x / 6);
}

TEST(IoflGains, PolePlacement) {
  const IoflGains g = IoflGains::FromPoles(1.5, 3.0);
  EXPECT_DOUBLE_EQ(g.k0, 5.0625);
  EXPECT_DOUBLE_EQ(g.k1, 13.5);
  EXPECT_DOUBLE_EQ(g.k2, 13.5);
  EXPECT_DOUBLE_EQ(g.k3, 6.0);
  EXPECT_DOUBLE_EQ(g.c0, 9.0);
  EXPECT_DOUBLE_EQ(g.c1, 6.0);
  const IoflGains d = IoflGains{};  // defaults are the same design
  EXPECT_DOUBLE_EQ(d.k0, g.k0);
  const IoflGains h = IoflGains::FromPoleList({-1, -2, -3, -4}, {-1, -2});
  EXPECT_DOUBLE_EQ(h.k3, 10);
  EXPECT_DOUBLE_EQ(h.k2, 35);
  EXPECT_DOUBLE_EQ(h.k1, 50);
  EXPECT_DOUBLE_EQ(h.k0, 24);
  EXPECT_EQ(h.IsValid(), "");
  EXPECT_NE(IoflGains::FromPoleList({1, -2, -3, -4}, {-1, -2}).IsValid(), "");
  IoflGains bad = g;
  bad.c1 = -1;
  EXPECT_NE(bad.IsValid().find("yaw gains"), std::string::npos);
}

class Closed : public ::testing::Test {
 protected:
  QuadParams params_;
  QuadModel model_{params_};
};

// Largest deviation of the closed-loop error from the designed linear
// response (four-fold pole at -lambda on x, y, z; two-fold at -3 on yaw)
// over 8 s from an offset, at control/physics step dt.
std::pair<double, double> DeviationFromDesign(const QuadParams& params, double lambda, double dt) {
  const QuadModel model(params);
  IoflOptions options;
  options.gains = IoflGains::FromPoles(lambda, 3.0);
  IoflController control(params, options);
  QuadState s = model.Hover(Eigen::Vector3d(1.0, -0.5, 10.3));
  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()));
  Reference ref;
  ref.position = {0, 0, 10};
  double worst = 0, worst_yaw = 0;
  const int steps = static_cast<int>(std::lround(8.0 / dt));
  for (int k = 0; k <= steps; ++k) {
    const double t = k * dt;
    const Eigen::Vector3d e = s.position - ref.position;
    worst = std::max(worst, std::abs(e.x() - QuadruplePole(1.0, lambda, t)));
    worst = std::max(worst, std::abs(e.y() - QuadruplePole(-0.5, lambda, t)));
    worst = std::max(worst, std::abs(e.z() - QuadruplePole(0.3, lambda, t)));
    const double yaw = EulerZYX(s.attitude.toRotationMatrix()).z();
    worst_yaw = std::max(worst_yaw, std::abs(yaw - 0.2 * std::exp(-3 * t) * (1 + 3 * t)));
    const ControlOutput out = control.Step(Measure(s), ref, s.rotor_speed, dt);
    EXPECT_EQ(out.status, ControlStatus::kOk);
    EXPECT_FALSE(out.saturated);
    model.Step(&s, out.rotor_speed, dt);
  }
  return {worst, worst_yaw};
}

TEST_F(Closed, IoflErrorDecaysAtTheDesignedPoles) {
  for (double lambda : {1.5, 2.5}) {
    // The closed loop is exactly linear in continuous time; holding the
    // inputs over a step (zero-order hold) adds an O(dt) deviation, so the
    // response must match the design to a few 1e-4 of the 1 m offset at
    // 1 kHz and converge to it as dt halves.
    const auto [pos1, yaw1] = DeviationFromDesign(params_, lambda, 1e-3);
    const auto [pos2, yaw2] = DeviationFromDesign(params_, lambda, 5e-4);
    EXPECT_LT(pos1, 5e-4) << "lambda " << lambda;
    EXPECT_LT(yaw1, 2.5e-4) << "lambda " << lambda;
    EXPECT_LT(pos2, 0.6 * pos1) << "lambda " << lambda;
    EXPECT_LT(yaw2, 0.6 * yaw1) << "lambda " << lambda;
  }
}

TEST_F(Closed, IoflTracksTheEllipseFromAMatchedStart) {
  IoflController control(params_, IoflOptions{});
  const FlatState f = FlatStateOf(params_, Ellipse(0));
  QuadState s = f.state;
  control.Reset(f.thrust, f.thrust_rate);
  const double dt = 1e-3;
  double worst = 0, thrust_min = 1e9, thrust_max = 0;
  for (int k = 0; k < 60000; ++k) {
    const Reference ref = Ellipse(k * dt);
    worst = std::max(worst, (s.position - ref.position).cwiseAbs().maxCoeff());
    const ControlOutput out = control.Step(Measure(s), ref, s.rotor_speed, dt);
    ASSERT_EQ(out.status, ControlStatus::kOk);
    thrust_min = std::min(thrust_min, out.wrench[0]);
    thrust_max = std::max(thrust_max, out.wrench[0]);
    model_.Step(&s, out.rotor_speed, dt);
  }
  EXPECT_LT(worst, 1e-5);
  // T = m sqrt(g^2 + |a|^2), |a| between 80 w^2 and 100 w^2.
  const double w2 = std::pow(2 * M_PI / 60, 2);
  EXPECT_NEAR(thrust_min, 0.5 * std::hypot(9.81, 80 * w2), 2e-3);
  EXPECT_NEAR(thrust_max, 0.5 * std::hypot(9.81, 100 * w2), 2e-3);
}

TEST_F(Closed, FlatStateIsConsistent) {
  Reference ref = Ellipse(7.0);
  ref.yaw = 0.4;
  const FlatState f = FlatStateOf(params_, ref);
  const Eigen::Matrix3d R = f.state.attitude.toRotationMatrix();
  Eigen::Vector3d force = params_.mass_kg * ref.acceleration;
  force.z() += params_.mass_kg * params_.gravity;
  EXPECT_LT((f.thrust * R.col(2) - force).norm(), 1e-12);
  EXPECT_NEAR(EulerZYX(R).z(), 0.4, 1e-12);
  // The jerk the state implies is the reference's.
  const Eigen::Vector3d om = f.state.angular_velocity;
  const Eigen::Vector3d jerk =
      (f.thrust_rate * R.col(2) + f.thrust * R * Eigen::Vector3d(om.y(), -om.x(), 0)) / params_.mass_kg;
  EXPECT_LT((jerk - ref.jerk).norm(), 1e-12);
}

TEST_F(Closed, Se3ConvergesFromAnOffsetAndTracks) {
  const Se3Controller control(params_, Se3Gains{});
  QuadState s = model_.Hover(Eigen::Vector3d(2, -1, 9));
  Reference ref;
  ref.position = {0, 0, 10};
  ref.yaw = 0.5;
  const double dt = 1e-3;
  for (int k = 0; k < 10000; ++k) {
    const ControlOutput out = control.Compute(Measure(s), ref, s.rotor_speed);
    model_.Step(&s, out.rotor_speed, dt);
  }
  EXPECT_LT((s.position - ref.position).norm(), 1e-3);
  EXPECT_NEAR(EulerZYX(s.attitude.toRotationMatrix()).z(), 0.5, 1e-3);

  const FlatState f = FlatStateOf(params_, Ellipse(0));
  s = f.state;
  double worst = 0;
  for (int k = 0; k < 30000; ++k) {
    const Reference r = Ellipse(k * dt);
    if (k * dt >= 10) worst = std::max(worst, (s.position - r.position).cwiseAbs().maxCoeff());
    const ControlOutput out = control.Compute(Measure(s), r, s.rotor_speed);
    ASSERT_FALSE(out.saturated);
    model_.Step(&s, out.rotor_speed, dt);
  }
  EXPECT_LT(worst, 0.02);
}

TEST_F(Closed, IoflFailsSafeNearSingularities) {
  IoflController control(params_, IoflOptions{});
  Reference ref;
  ref.position = {0, 0, 10};
  QuadState s = model_.Hover(ref.position);
  control.Reset(0.01, 0.0);  // thrust near zero: Delta singular
  ControlOutput out = control.Step(Measure(s), ref, s.rotor_speed, 1e-3);
  EXPECT_EQ(out.status, ControlStatus::kNearSingular);
  EXPECT_TRUE(out.rotor_speed.allFinite());
  EXPECT_NEAR(control.thrust(), params_.HoverThrust(), 1e-9);  // resumes from the fallback's thrust

  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2 - 1e-3, Eigen::Vector3d::UnitX()));
  out = control.Step(Measure(s), ref, s.rotor_speed, 1e-3);
  EXPECT_EQ(out.status, ControlStatus::kNearSingular);
  EXPECT_TRUE(out.rotor_speed.allFinite());
  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()));
  out = control.Step(Measure(s), ref, s.rotor_speed, 1e-3);
  EXPECT_EQ(out.status, ControlStatus::kNearSingular);
  EXPECT_TRUE(out.rotor_speed.allFinite());

  Measurement bad = Measure(s);
  bad.position.x() = NAN;
  out = control.Step(bad, ref, s.rotor_speed, 1e-3);
  EXPECT_EQ(out.status, ControlStatus::kNonFinite);
  EXPECT_TRUE(out.rotor_speed.allFinite());
  EXPECT_STREQ(ControlStatusName(out.status), "non_finite");
}

TEST_F(Closed, AggressiveManoeuvreSaturates) {
  IoflController control(params_, IoflOptions{});
  QuadState s = model_.Hover(Eigen::Vector3d(0, 0, 10));
  Reference ref;
  ref.position = {0, 0, 10};
  ref.snap = {0, 0, 500};  // demands a thrust rate the rotors cannot give for long
  bool saturated = false;
  for (int k = 0; k < 500 && !saturated; ++k) {
    const ControlOutput out = control.Step(Measure(s), ref, s.rotor_speed, 1e-3);
    saturated = out.saturated;
    for (int i = 0; i < 4; ++i) ASSERT_LE(out.rotor_speed[i], params_.MaxRotorSpeed() + 1e-9);
    model_.Step(&s, out.rotor_speed, 1e-3);
  }
  EXPECT_TRUE(saturated);
  const Se3Controller se3(params_, Se3Gains{});
  ref.position = {100, 0, 10};
  ref.snap.setZero();
  EXPECT_TRUE(se3.Compute(Measure(model_.Hover(Eigen::Vector3d(0, 0, 10))), ref, s.rotor_speed).saturated);
}

}  // namespace
}  // namespace dcdc
