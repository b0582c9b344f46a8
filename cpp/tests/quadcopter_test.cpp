#include "dcdc/quadcopter.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace dcdc {
namespace {

TEST(QuadParams, TableOneHoverAndLimits) {
  const QuadParams p;
  EXPECT_NEAR(p.HoverRotorSpeed(), 202.18, 0.005);
  EXPECT_DOUBLE_EQ(p.HoverThrust(), 0.5 * 9.81);
  EXPECT_NEAR(p.MaxRotorSpeed(), 285.92, 0.005);  // thrust-to-weight 2
  EXPECT_NEAR(p.MaxThrust(), 2 * p.HoverThrust(), 1e-12);
  QuadParams q;
  q.thrust_to_weight = 3.0;
  EXPECT_NEAR(q.MaxRotorSpeed(), 350.2, 0.05);
  EXPECT_EQ(p.IsValid(), "");
}

TEST(QuadParams, InvalidValuesAreNamed) {
  QuadParams p;
  p.mass_kg = -1;
  EXPECT_NE(p.IsValid().find("mass_kg"), std::string::npos);
  QuadParams q;
  q.max_rotor_speed = 150;  // below hover
  EXPECT_NE(q.IsValid().find("below the hover speed"), std::string::npos);
  EXPECT_THROW(QuadModel{q}, std::invalid_argument);
  EXPECT_THROW(ParseRotorLayout("h"), std::invalid_argument);
  EXPECT_EQ(ParseRotorLayout("X"), RotorLayout::kX);
}

TEST(Mixer, PlusMatchesTheSettledEquations) {
  const QuadParams p;
  const Mixer mixer(p);
  const Vector4 w(200, 210, 190, 205);
  const Vector4 s = w.cwiseProduct(w);
  const Vector4 u = mixer.Wrench(s);
  const double b = p.thrust_factor, k = p.drag_factor, l = p.arm_m;
  EXPECT_NEAR(u[0], b * s.sum(), 1e-12);
  EXPECT_NEAR(u[1], l * b * (s[1] - s[3]), 1e-12);
  EXPECT_NEAR(u[2], l * b * (s[2] - s[0]), 1e-12);
  EXPECT_NEAR(u[3], k * (-s[0] + s[1] - s[2] + s[3]), 1e-14);
  // Closed-form inverse from the reference notes.
  const Vector4 back = mixer.SquaredSpeeds(u);
  EXPECT_NEAR(back[0], u[0] / (4 * b) - u[2] / (2 * l * b) - u[3] / (4 * k), 1e-6);
  EXPECT_NEAR(back[1], u[0] / (4 * b) + u[1] / (2 * l * b) + u[3] / (4 * k), 1e-6);
  EXPECT_NEAR(back[2], u[0] / (4 * b) + u[2] / (2 * l * b) - u[3] / (4 * k), 1e-6);
  EXPECT_NEAR(back[3], u[0] / (4 * b) - u[1] / (2 * l * b) + u[3] / (4 * k), 1e-6);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(back[i], s[i], 1e-6 * s[i]);
}

TEST(Mixer, XLayoutIsTheHadamardForm) {
  QuadParams p;
  p.layout = RotorLayout::kX;
  const Mixer mixer(p);
  Eigen::Matrix4d h;
  h << 1, 1, 1, 1, -1, 1, 1, -1, -1, -1, 1, 1, -1, 1, -1, 1;
  const double a = p.arm_m / std::sqrt(2.0);
  const Vector4 scale(p.thrust_factor, a * p.thrust_factor, a * p.thrust_factor, p.drag_factor);
  const Vector4 u(5.0, 0.01, -0.02, 0.003);
  const Vector4 s = 0.25 * h.transpose() * u.cwiseQuotient(scale);
  EXPECT_LT((mixer.SquaredSpeeds(u) - s).norm(), 1e-8 * s.norm());
  EXPECT_LT((mixer.Wrench(s) - u).norm(), 1e-12);
  // Rotor 2 at (+a, +a) alone: positive roll torque, negative pitch torque.
  const Vector4 only2 = mixer.Wrench(Vector4(0, 1, 0, 0));
  EXPECT_GT(only2[1], 0);
  EXPECT_LT(only2[2], 0);
  EXPECT_GT(only2[3], 0);  // spins about -z_b: reaction torque about +z_b
}

TEST(Mixer, AllocateClipsAndReportsSaturation) {
  const QuadParams p;
  const Mixer mixer(p);
  Vector4 w;
  EXPECT_FALSE(mixer.Allocate(Vector4(p.HoverThrust(), 0, 0, 0), &w));
  EXPECT_NEAR(w[0], p.HoverRotorSpeed(), 1e-9);
  EXPECT_TRUE(mixer.Allocate(Vector4(3 * p.HoverThrust(), 0, 0, 0), &w));
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(w[i], p.MaxRotorSpeed(), 1e-9);
  EXPECT_TRUE(mixer.Allocate(Vector4(p.HoverThrust(), 1.0, 0, 0), &w));  // huge roll torque
  EXPECT_EQ(w[3], 0.0);
  EXPECT_TRUE(mixer.Allocate(Vector4(NAN, 0, 0, 0), &w));
  EXPECT_TRUE(w.allFinite());
}

TEST(QuadModel, HoverHoldsForSixtySeconds) {
  const QuadModel model{QuadParams{}};
  QuadState s = model.Hover(Eigen::Vector3d(1, 2, 10));
  const Vector4 w = s.rotor_speed;
  EXPECT_NEAR(model.WrenchOf(w)[0], 4.905, 1e-12);
  for (int k = 0; k < 60000; ++k) model.Step(&s, w, 1e-3);
  EXPECT_LT((s.position - Eigen::Vector3d(1, 2, 10)).norm(), 1e-9);
  EXPECT_LT(s.velocity.norm(), 1e-10);
  EXPECT_LT(s.angular_velocity.norm(), 1e-12);
}

TEST(QuadModel, FreeRigidBodyConservesEnergyAndMomentum) {
  const QuadParams p;
  const QuadModel model(p);
  QuadState s;
  s.angular_velocity = Eigen::Vector3d(1.0, -0.5, 2.0);  // tumbling, rotors off
  const Eigen::Vector3d J = p.Inertia();
  const double energy0 = 0.5 * s.angular_velocity.dot(J.cwiseProduct(s.angular_velocity));
  const Eigen::Vector3d L0 = s.attitude * J.cwiseProduct(s.angular_velocity);
  for (int k = 0; k < 10000; ++k) model.Step(&s, Vector4::Zero(), 1e-3);
  const double energy = 0.5 * s.angular_velocity.dot(J.cwiseProduct(s.angular_velocity));
  const Eigen::Vector3d L = s.attitude * J.cwiseProduct(s.angular_velocity);
  EXPECT_NEAR(energy, energy0, 1e-9 * energy0);
  EXPECT_LT((L - L0).norm(), 1e-9 * L0.norm());
  // Free fall: z = -g t^2 / 2 after 10 s.
  EXPECT_NEAR(s.position.z(), -0.5 * 9.81 * 100, 1e-6);
}

TEST(QuadModel, GyroscopicTermCouplesRollAndPitch) {
  const QuadParams p;
  const QuadModel model(p);
  QuadState s = model.Hover(Eigen::Vector3d::Zero());
  s.angular_velocity = Eigen::Vector3d(0.1, 0, 0);
  // Rotors 1 and 3 faster, 2 and 4 slower, same thrust: Omega_r != 0, and
  // the yaw torque is balanced by nothing, so compare against the
  // equations of motion at the first instant instead of integrating long.
  const double w13 = 205, w24 = std::sqrt(2 * 202.18 * 202.18 - 205 * 205);
  const Vector4 w(w13, w24, w13, w24);
  const double omega_r = Mixer::NetRotorSpeed(w);
  QuadState t = s;
  model.Step(&t, w, 1e-6);
  const double q_dot = (t.angular_velocity.y() - s.angular_velocity.y()) / 1e-6;
  // J q_dot = -(omega x (J omega + I_r Omega_r e3))_y = -(r Ix p - p (Iz r + I_r Omega_r)) with r = 0
  EXPECT_NEAR(q_dot, 0.1 * p.rotor_inertia * omega_r / p.iyy, 1e-6);
}

TEST(QuadModel, MotorLagIsFirstOrder) {
  QuadParams p;
  p.motor_time_constant_s = 0.05;
  const QuadModel model(p);
  QuadState s = model.Hover(Eigen::Vector3d(0, 0, 10));
  const Vector4 w0 = s.rotor_speed;
  const Vector4 target = w0 + Vector4::Constant(20.0);
  for (int k = 0; k < 50; ++k) model.Step(&s, target, 1e-3);  // one time constant
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(s.rotor_speed[i] - w0[i], 20.0 * (1 - std::exp(-1.0)), 1e-6);
}

TEST(QuadModel, Deterministic) {
  const QuadModel model{QuadParams{}};
  QuadState a = model.Hover(Eigen::Vector3d(0, 0, 5)), b = a;
  const Vector4 w(210, 200, 195, 204);
  for (int k = 0; k < 3000; ++k) {
    model.Step(&a, w, 1e-3, Eigen::Vector3d(0.1, 0, 0));
    model.Step(&b, w, 1e-3, Eigen::Vector3d(0.1, 0, 0));
  }
  EXPECT_EQ(a.position, b.position);
  EXPECT_EQ(a.attitude.coeffs(), b.attitude.coeffs());
}

TEST(QuadModel, GroundStopsAFallAndAllowsTakeoff) {
  QuadParams p;
  p.ground_z = 0.0;
  const QuadModel model(p);
  QuadState s = model.Hover(Eigen::Vector3d(3, 4, 2));
  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()));
  double lowest = 10;
  for (int k = 0; k < 3000; ++k) {
    model.Step(&s, Vector4::Zero(), 1e-3);
    lowest = std::min(lowest, s.position.z());
  }
  EXPECT_EQ(lowest, 0.0);
  EXPECT_TRUE(s.on_ground);
  EXPECT_EQ(s.velocity.norm(), 0.0);
  EXPECT_NEAR(s.attitude.toRotationMatrix()(2, 2), 1.0, 1e-12);  // set level
  // Hover thrust keeps it resting; more lifts it off.
  for (int k = 0; k < 100; ++k) model.Step(&s, Vector4::Constant(p.HoverRotorSpeed()), 1e-3);
  EXPECT_TRUE(s.on_ground);
  for (int k = 0; k < 1000; ++k) model.Step(&s, Vector4::Constant(230.0), 1e-3);
  EXPECT_FALSE(s.on_ground);
  EXPECT_GT(s.position.z(), 0.5);
}

TEST(Euler, RoundTrip) {
  const Eigen::Matrix3d R = RotationZYX(0.2, -0.4, 2.5);
  const Eigen::Vector3d e = EulerZYX(R);
  EXPECT_NEAR(e.x(), 0.2, 1e-12);
  EXPECT_NEAR(e.y(), -0.4, 1e-12);
  EXPECT_NEAR(e.z(), 2.5, 1e-12);
}

}  // namespace
}  // namespace dcdc
