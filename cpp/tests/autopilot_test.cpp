#include "dcdc/autopilot.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <string>
#include <utility>
#include <vector>

namespace dcdc {
namespace {

constexpr double kDeg = M_PI / 180.0;

// PX4 SIH's quadcopter (parameters.json of the reference flights): 1 kg,
// 4 x 5 N, linear drag 1 N s/m, motor lag 50 ms.
QuadParams SihQuad() {
  QuadParams q;
  q.mass_kg = 1.0;
  q.ixx = q.iyy = 0.025;
  q.izz = 0.03;
  q.layout = RotorLayout::kX;
  q.arm_m = 0.2 * std::sqrt(2.0);
  q.thrust_factor = 5e-6;
  q.max_rotor_speed = 1000.0;  // 5 N per rotor
  q.drag_factor = 1e-7;
  q.drag_linear = Eigen::Vector3d::Constant(1.0);
  q.angular_drag = 0.025;
  q.motor_time_constant_s = 0.05;
  return q;
}

struct Flight {
  double max_tilt_sp = 0, final_tilt_sp = 0, final_speed = 0, final_error = 0;
  bool limited = false;
};

// Flies `kind` on `quad` for `seconds` at 1 kHz from hover at the origin
// after `ref(t)`.
template <class RefFn>
Flight Fly(AutopilotKind kind, const QuadParams& quad, double seconds, RefFn ref,
           const Px4Params& px4 = Px4Params(), const ArduPilotParams& ap = ArduPilotParams()) {
  const QuadModel model(quad);
  Autopilot pilot(kind, quad, px4, ap);
  QuadState s = model.Hover(Eigen::Vector3d(0, 0, 10));
  Vector4 cmd = s.rotor_speed;
  Flight f;
  const double dt = 1e-3;
  for (int k = 0; k * dt < seconds; ++k) {
    const Reference r = ref(k * dt);
    const Measurement x{s.position, s.velocity, s.attitude.toRotationMatrix(), s.angular_velocity};
    const AutopilotOutput out = pilot.Step(x, r, dt);
    cmd = out.control.rotor_speed;
    f.max_tilt_sp = std::max(f.max_tilt_sp, out.tilt_setpoint_rad);
    f.final_tilt_sp = out.tilt_setpoint_rad;
    f.limited = f.limited || out.tilt_limited;
    model.Step(&s, cmd, dt);
    f.final_error = (s.position - r.position).cwiseAbs().maxCoeff();
  }
  f.final_speed = s.velocity.head<2>().norm();
  return f;
}

Reference Hold(double) {
  Reference r;
  r.position = {0, 0, 10};
  return r;
}

// Straight line along x at `speed`, started from rest with a 1 s ramp of
// constant acceleration, position/velocity/acceleration consistent.
auto Line(double speed) {
  return [speed](double t) {
    Reference r;
    const double ramp = 1.0, a = speed / ramp;
    if (t < ramp) {
      r.position = {0.5 * a * t * t, 0, 10};
      r.velocity = {a * t, 0, 0};
      r.acceleration = {a, 0, 0};
    } else {
      r.position = {0.5 * a * ramp * ramp + speed * (t - ramp), 0, 10};
      r.velocity = {speed, 0, 0};
    }
    return r;
  };
}

TEST(Autopilot, Px4HoldsHover) {
  const Flight f = Fly(AutopilotKind::kPx4, SihQuad(), 5.0, Hold);
  EXPECT_LT(f.final_error, 0.01);
  EXPECT_FALSE(f.limited);
}

TEST(Autopilot, ArduPilotHoldsHover) {
  const Flight f = Fly(AutopilotKind::kArduPilot, SihQuad(), 5.0, Hold);
  EXPECT_LT(f.final_error, 0.02);
}

// At 5 m/s the drag (5 N) on 1 kg needs atan(5 / 9.81) = 27 degrees: PX4's
// integrator finds it (the feed-forward is zero at constant speed) and the
// lag decays.
TEST(Autopilot, Px4IntegratorCarriesTheDrag) {
  Px4Params px4;
  px4.thr_hover = 0;  // the true hover thrust: no vertical offset to integrate away
  const Flight f = Fly(AutopilotKind::kPx4, SihQuad(), 40.0, Line(5.0), px4);
  EXPECT_NEAR(f.final_speed, 5.0, 0.05);
  EXPECT_LT(f.final_error, 0.1);
  EXPECT_NEAR(f.final_tilt_sp / kDeg, std::atan(5.0 / 9.81) / kDeg, 0.5);
  EXPECT_FALSE(f.limited);
}

// At 12 m/s the drag needs 50.7 degrees, beyond MPC_TILTMAX_AIR = 45: the
// setpoint stays at the limit and the vehicle cannot pass 9.81 m/s.
TEST(Autopilot, Px4TiltLimitBinds) {
  const Flight f = Fly(AutopilotKind::kPx4, SihQuad(), 20.0, Line(12.0));
  EXPECT_TRUE(f.limited);
  EXPECT_NEAR(f.max_tilt_sp / kDeg, 45.0, 0.01);
  EXPECT_LT(f.final_speed, 9.9);
  EXPECT_GT(f.final_speed, 9.0);
  EXPECT_GT(f.final_error, 10.0);
}

TEST(Autopilot, ArduPilotAngleMaxBinds) {
  const Flight f = Fly(AutopilotKind::kArduPilot, SihQuad(), 20.0, Line(12.0));
  EXPECT_TRUE(f.limited);
  EXPECT_NEAR(f.max_tilt_sp / kDeg, 30.0, 0.01);
  EXPECT_LT(f.final_speed, 9.81 * std::tan(30 * kDeg) + 0.05);  // drag = m g tan(30 deg)
}

// GUIDED's velocity target stays within WPNAV_SPEED: with the lean angle no
// limit (60 degrees), a 12 m/s line is flown at 10 m/s and falls behind.
TEST(Autopilot, ArduPilotWpnavSpeedBinds) {
  ArduPilotParams ap;
  ap.angle_max_deg = 60.0;
  const Flight f = Fly(AutopilotKind::kArduPilot, SihQuad(), 20.0, Line(12.0), Px4Params(), ap);
  EXPECT_TRUE(f.limited);
  EXPECT_NEAR(f.final_speed, 10.0, 0.05);
  EXPECT_GT(f.final_error, 20.0);
  ap.wpnav_speed = 15.0;  // above the line's speed: it keeps up
  const Flight g = Fly(AutopilotKind::kArduPilot, SihQuad(), 20.0, Line(12.0), Px4Params(), ap);
  EXPECT_NEAR(g.final_speed, 12.0, 0.05);
  EXPECT_LT(g.final_error, 0.1 * f.final_error);  // the integrator still carrying the 12 N of drag
}

TEST(Autopilot, InvalidParametersNameThemselves) {
  Px4Params p;
  p.tilt_max_deg = 95;
  try {
    Autopilot a(AutopilotKind::kPx4, SihQuad(), p, ArduPilotParams());
    FAIL() << "accepted MPC_TILTMAX_AIR = 95";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("MPC_TILTMAX_AIR"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("95"), std::string::npos) << e.what();
  }
}

// The estimator error's samples at each position update of a hovering
// PX4 (the error does not depend on the flight).
std::vector<Eigen::Vector3d> EstimatorErrors(const Px4Params& px4, std::uint64_t stream, int updates,
                                             bool velocity = true) {
  const QuadParams quad = SihQuad();
  const QuadModel model(quad);
  Autopilot pilot(AutopilotKind::kPx4, quad, px4, ArduPilotParams());
  pilot.SeedEstimator(stream);
  const QuadState s = model.Hover(Eigen::Vector3d(0, 0, 10));
  const Measurement x{s.position, s.velocity, s.attitude.toRotationMatrix(), s.angular_velocity};
  const Reference r = Hold(0.0);
  std::vector<Eigen::Vector3d> out;
  for (int k = 0; k < updates; ++k) {
    pilot.Step(x, r, 1.0 / px4.rate_hz);  // one position update per step
    out.push_back(velocity ? pilot.velocity_estimate_error() : pilot.position_estimate_error());
  }
  return out;
}

TEST(Autopilot, EstimatorErrorIsOffByDefault) {
  for (const Eigen::Vector3d& e : EstimatorErrors(Px4Params(), 3, 100)) EXPECT_EQ(e.norm(), 0.0);
}

TEST(Autopilot, EstimatorErrorIsAGaussMarkovProcessOfItsStdAndCorrelationTime) {
  // 3000 s of updates at 100 Hz: about 1000 correlation times of 3 s.
  Px4Params px4;
  px4.est_vel_noise_xy = 0.2;
  px4.est_vel_noise_z = 0.1;
  px4.est_vel_tau = 3.0;
  const int updates = 300000, lag = 300;  // lag: tau at 100 Hz
  const std::vector<Eigen::Vector3d> e = EstimatorErrors(px4, 0, updates);
  for (int a = 0; a < 3; ++a) {
    double mean = 0, var = 0, cov = 0;
    for (const auto& v : e) mean += v[a] / updates;
    for (int k = 0; k < updates; ++k) var += (e[k][a] - mean) * (e[k][a] - mean) / updates;
    for (int k = 0; k + lag < updates; ++k) cov += (e[k][a] - mean) * (e[k + lag][a] - mean) / (updates - lag);
    const double sigma = a < 2 ? 0.2 : 0.1;
    EXPECT_NEAR(std::sqrt(var), sigma, 0.1 * sigma) << "axis " << a;
    EXPECT_NEAR(cov / var, std::exp(-1.0), 0.08) << "axis " << a;  // correlation e^-1 at tau
  }
  // The position part stays off unless it is set.
  for (const Eigen::Vector3d& p : EstimatorErrors(px4, 0, 100, false)) EXPECT_EQ(p.norm(), 0.0);
}

TEST(Autopilot, EstimatorErrorIsSeededPerVehicle) {
  Px4Params px4;
  px4.est_vel_noise_xy = 0.2;
  px4.est_pos_noise_z = 0.3;
  const auto a = EstimatorErrors(px4, 1, 50), b = EstimatorErrors(px4, 1, 50), c = EstimatorErrors(px4, 2, 50);
  px4.est_seed = 7;
  const auto d = EstimatorErrors(px4, 1, 50);
  for (int k = 0; k < 50; ++k) {
    EXPECT_EQ(a[k], b[k]);  // same seed, same vehicle: the same flight
    EXPECT_NE(a[k], c[k]);  // another vehicle
    EXPECT_NE(a[k], d[k]);  // another seed
  }
  const Eigen::Vector3d p = EstimatorErrors(px4, 1, 1, false)[0];
  EXPECT_NE(p.z(), 0.0);                     // EST_POS_NOISE_Z on
  EXPECT_EQ(p.head<2>().norm(), 0.0);        // EST_POS_NOISE_XY off
}

TEST(Autopilot, EstimatorErrorMovesThePositionLoop) {
  // Holding hover, a PX4 flying on an estimate whose velocity is off by
  // about 0.2 m/s wanders: the truth is no longer held at the setpoint.
  Px4Params px4;
  const Flight clean = Fly(AutopilotKind::kPx4, SihQuad(), 30.0, Hold, px4);
  px4.est_vel_noise_xy = 0.2;
  const Flight noisy = Fly(AutopilotKind::kPx4, SihQuad(), 30.0, Hold, px4);
  EXPECT_LT(clean.final_error, 0.01);
  EXPECT_GT(noisy.final_error, 0.02);
  EXPECT_LT(noisy.final_error, 1.5);
}

TEST(Autopilot, InvalidEstimatorParametersNameThemselves) {
  for (const auto& [name, set] : std::vector<std::pair<std::string, void (*)(Px4Params&)>>{
           {"EST_VEL_NOISE_XY", [](Px4Params& p) { p.est_vel_noise_xy = -0.1; }},
           {"EST_VEL_TAU", [](Px4Params& p) { p.est_vel_tau = 0.0; }},
           {"EST_SEED", [](Px4Params& p) { p.est_seed = 1.5; }}}) {
    Px4Params p;
    set(p);
    EXPECT_NE(p.IsValid().find(name), std::string::npos) << p.IsValid();
  }
}

// Every parameter of the field table (what a scenario can set, and the
// Python names) is checked by IsValid under its own name, and only a bad
// value of that parameter is reported.
template <class Params>
void ExpectEveryFieldChecked() {
  std::set<std::string> names;
  for (const ParamField<Params>& f : Params::Fields()) {
    EXPECT_TRUE(names.insert(f.name).second) << "twice: " << f.name;
    for (double bad : {std::nan(""), -1.0, f.high * 2 + 1}) {  // inf for the unbounded
      Params p;
      ASSERT_EQ(p.IsValid(), "");
      p.*(f.member) = bad;
      const std::string problem = p.IsValid();
      EXPECT_EQ(problem.rfind(std::string(f.name) + " ", 0), 0u) << f.name << " = " << bad << ": " << problem;
    }
  }
}

TEST(Autopilot, EveryFieldOfTheTableIsValidatedUnderItsName) {
  ExpectEveryFieldChecked<AttitudeLoopParams>();
  ExpectEveryFieldChecked<Px4Params>();
  ExpectEveryFieldChecked<ArduPilotParams>();
  EXPECT_EQ(Px4Params::Fields().size(), 26u);
  EXPECT_EQ(ArduPilotParams::Fields().size(), 19u);
}

TEST(QuadModel, LinearDragTerminalVelocity) {
  // A level vehicle pushed by a constant 3 N along x with 1 N s/m of drag
  // coasts at 3 m/s.
  QuadParams q = SihQuad();
  q.motor_time_constant_s = 0;
  const QuadModel model(q);
  QuadState s = model.Hover(Eigen::Vector3d::Zero());
  for (int k = 0; k < 20000; ++k) model.Step(&s, s.rotor_speed, 1e-3, Eigen::Vector3d(3, 0, 0));
  EXPECT_NEAR(s.velocity.x(), 3.0, 1e-6);
  EXPECT_NEAR(s.velocity.z(), 0.0, 1e-9);
}

}  // namespace
}  // namespace dcdc
