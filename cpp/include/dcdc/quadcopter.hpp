// The quadcopter: Table I parameters, rotor layout and mixing, 6-DOF rigid
// body dynamics integrated with RK4 (docs/simulator.md; paper Table I;
// /work/shared/reference/quadcopter.md).
//
// Frames. Inertial frame ENU (x east, y north, z up). Body frame: x forward
// (towards rotor 1 in the plus layout), y left, z up along the thrust.
// Attitude is the unit quaternion q = (w, x, y, z) rotating body vectors into
// ENU, R = R(q); the ZYX Euler angles (roll phi, pitch theta, yaw psi) with
// R = Rz(psi) Ry(theta) Rx(phi) are derived from it where a controller needs
// them (the quaternion itself has no singularity).
//
// Rotor numbering and spin directions (viewed from above, body frame):
//   plus: rotor 1 at (+l, 0), 2 at (0, +l), 3 at (-l, 0), 4 at (0, -l)
//   X:    rotor 1 at (+a, -a), 2 at (+a, +a), 3 at (-a, +a), 4 at (-a, -a),
//         a = l / sqrt(2)
// Rotors 1 and 3 spin about +z_b (counter-clockwise seen from above), 2 and 4
// about -z_b. A rotor spinning about +z_b drags the body about -z_b, so its
// yaw torque is -k w^2. The net rotor speed entering the gyroscopic term is
// Omega_r = w1 - w2 + w3 - w4.
//
// Mixing, plus layout (u = (T, tau_phi, tau_theta, tau_psi), s_i = w_i^2):
//   T         = b (s1 + s2 + s3 + s4)                    [N]
//   tau_phi   = l b (s2 - s4)                            [N m]
//   tau_theta = l b (s3 - s1)                            [N m]
//   tau_psi   = k (-s1 + s2 - s3 + s4)                   [N m]
// X layout: u = diag(b, a b, a b, k) H s with
//   H = [1 1 1 1; -1 1 1 -1; -1 -1 1 1; -1 1 -1 1]  (a Hadamard matrix,
//   so s = 1/4 H^T diag(b, a b, a b, k)^-1 u).
//
// Equations of motion (state r, v, q, omega, and with motor lag the rotor
// speeds w):
//   r_dot     = v
//   m v_dot   = -m g e3 + T R e3 + R F_d + F_ext              (F_ext: external force)
//   F_d       = -D1 v_b - D2 |v_b| v_b,  v_b = R^T (v - w)     (body drag, per axis;
//               w: the wind velocity; D1, D2 = 0 in Table I)
//   q_dot     = 1/2 q (x) (0, omega)
//   J w_dot   = tau - k_w omega - omega x (J omega + I_r Omega_r e3)
//               (Euler + gyroscopic + angular damping k_w, 0 in Table I)
//   w_i_dot   = (w_cmd_i - w_i) / tau_motor                 (optional lag)
// Without motor lag the rotor speeds are held constant over a step (zero-order
// hold). The rotor's own angular acceleration torque (I_r dOmega_r/dt) is
// neglected, as in the paper's model.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <limits>
#include <string>

namespace dcdc {

enum class RotorLayout { kPlus, kX };

// "plus" or "x" (case-insensitive); throws std::invalid_argument otherwise.
RotorLayout ParseRotorLayout(const std::string& name);
const char* RotorLayoutName(RotorLayout layout);

// Fixed vehicle parameters (the model; state lives in QuadState).
struct QuadParams {
  double mass_kg = 0.5;             // m
  double gravity = 9.81;            // g, m/s^2
  double arm_m = 0.25;              // l, centre to rotor axis
  double rotor_inertia = 3.357e-5;  // I_r, kg m^2
  double ixx = 0.0196;              // J = diag(Ix, Iy, Iz), kg m^2
  double iyy = 0.0196;
  double izz = 0.0264;
  double thrust_factor = 3e-5;      // b, N s^2 (thrust per rotor b w^2)
  double drag_factor = 1.1e-6;      // k, N m s^2 (yaw torque per rotor k w^2)
  RotorLayout layout = RotorLayout::kPlus;
  // Rotor speed limits, rad/s. max_rotor_speed <= 0 means "from
  // thrust_to_weight": w_max = sqrt(thrust_to_weight) * w_hover (286 rad/s
  // for 2).
  double min_rotor_speed = 0.0;
  double max_rotor_speed = 0.0;
  double thrust_to_weight = 2.0;
  // First-order motor lag time constant, s; 0 = rotors reach the commanded
  // speed instantly.
  double motor_time_constant_s = 0.0;
  // Aerodynamic drag on the body, per body axis (x, y, z): linear D1 in
  // N s/m and quadratic D2 in N s^2/m^2 of the air-relative velocity, and
  // an angular damping k_w in N m s/rad. Zero in Table I (the paper's model
  // has none); PX4's SIH has D1 = 1 N s/m on every axis, ArduPilot's SITL
  // quad a quadratic drag (docs/simulator.md, "Vehicle profiles").
  Eigen::Vector3d drag_linear = Eigen::Vector3d::Zero();
  Eigen::Vector3d drag_quadratic = Eigen::Vector3d::Zero();
  double angular_drag = 0.0;
  // Ground plane height (ENU z, m): a vehicle cannot go below it. NaN = no
  // ground. Contact is a non-bouncing, high-friction floor: a vehicle that
  // touches it stops (v = 0, omega = 0), is set level (yaw kept) and stays
  // at rest until its thrust exceeds its weight.
  double ground_z = std::numeric_limits<double>::quiet_NaN();

  // w_hover = sqrt(m g / (4 b)) = 202.18 rad/s with Table I.
  double HoverRotorSpeed() const { return std::sqrt(mass_kg * gravity / (4.0 * thrust_factor)); }
  double MaxRotorSpeed() const {
    return max_rotor_speed > 0 ? max_rotor_speed : std::sqrt(thrust_to_weight) * HoverRotorSpeed();
  }
  double HoverThrust() const { return mass_kg * gravity; }
  double MaxThrust() const { return 4.0 * thrust_factor * MaxRotorSpeed() * MaxRotorSpeed(); }
  bool has_ground() const { return std::isfinite(ground_z); }
  bool has_drag() const {
    return drag_linear.any() || drag_quadratic.any() || angular_drag != 0.0;
  }
  // The body drag force R F_d (ENU, N) at velocity v in wind w (ENU, m/s).
  Eigen::Vector3d DragForce(const Eigen::Matrix3d& R, const Eigen::Vector3d& v,
                            const Eigen::Vector3d& wind) const;
  Eigen::Vector3d Inertia() const { return {ixx, iyy, izz}; }
  // Empty when valid, else what is wrong (names the field and value).
  std::string IsValid() const;
};

using Vector4 = Eigen::Vector4d;

// Thrust/torque mixing of one layout and its exact inverse.
class Mixer {
 public:
  explicit Mixer(const QuadParams& params);
  // (T, tau_phi, tau_theta, tau_psi) from squared rotor speeds s = w^2.
  Vector4 Wrench(const Vector4& squared_speeds) const { return forward_ * squared_speeds; }
  // Squared rotor speeds that produce the wrench exactly (may be negative or
  // above the limit; see Allocate).
  Vector4 SquaredSpeeds(const Vector4& wrench) const { return inverse_ * wrench; }
  // Rotor speeds w (rad/s) for a wrench, each w^2 clipped into
  // [w_min^2, w_max^2]; returns true when any rotor was clipped (saturated).
  bool Allocate(const Vector4& wrench, Vector4* speeds) const;
  // Omega_r = sum_i spin_i w_i (spins +1, -1, +1, -1), rad/s.
  static double NetRotorSpeed(const Vector4& w) { return w[0] - w[1] + w[2] - w[3]; }
  const Eigen::Matrix4d& forward() const { return forward_; }
  const Eigen::Matrix4d& inverse() const { return inverse_; }

 private:
  Eigen::Matrix4d forward_;
  Eigen::Matrix4d inverse_;
  double min_sq_, max_sq_;
};

// The mutable state of one vehicle.
struct QuadState {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();         // r, ENU m
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();         // v, ENU m/s
  Eigen::Quaterniond attitude = Eigen::Quaterniond::Identity();  // body -> ENU
  Eigen::Vector3d angular_velocity = Eigen::Vector3d::Zero(); // omega = (p, q, r), body rad/s
  Vector4 rotor_speed = Vector4::Zero();                      // w, rad/s (actual)
  bool on_ground = false;
};

// ZYX Euler angles (roll, pitch, yaw) of R = Rz(yaw) Ry(pitch) Rx(roll), rad.
Eigen::Vector3d EulerZYX(const Eigen::Matrix3d& R);
Eigen::Matrix3d RotationZYX(double roll, double pitch, double yaw);

// One vehicle's dynamics: the model, no state.
class QuadModel {
 public:
  explicit QuadModel(const QuadParams& params);  // throws std::invalid_argument when invalid
  const QuadParams& params() const { return params_; }
  const Mixer& mixer() const { return mixer_; }

  // Advances `state` by dt seconds with RK4 under commanded rotor speeds
  // `rotor_cmd` (rad/s, already within limits) and an external force
  // `force_enu` (N, held over the step). `rotor_efficiency` scales each
  // rotor's thrust and torque (1 = healthy, 0 = failed); `wind_enu` (m/s)
  // is the air's velocity the body drag acts against. Applies the ground
  // plane when the model has one. Deterministic; no allocation.
  void Step(QuadState* state, const Vector4& rotor_cmd, double dt,
            const Eigen::Vector3d& force_enu = Eigen::Vector3d::Zero(),
            const Vector4& rotor_efficiency = Vector4::Ones(),
            const Eigen::Vector3d& wind_enu = Eigen::Vector3d::Zero()) const;

  // The wrench (T, tau) the rotors produce at speeds w.
  Vector4 WrenchOf(const Vector4& w, const Vector4& efficiency = Vector4::Ones()) const;
  // A vehicle at rest at `position`, level with `yaw`, rotors at hover speed.
  QuadState Hover(const Eigen::Vector3d& position, double yaw = 0.0) const;

 private:
  struct Deriv;
  void Derivative(const QuadState& s, const Vector4& w, const Vector4& w_cmd,
                  const Eigen::Vector3d& force, const Vector4& eff, Deriv* d,
                  const Vector4* held_wrench, const Eigen::Vector3d& wind) const;

  QuadParams params_;
  Mixer mixer_;
  Eigen::Vector3d inertia_, inv_inertia_;
  bool has_drag_ = false;
};

}  // namespace dcdc
