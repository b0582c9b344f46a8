// Tracking controllers for one quadcopter (docs/simulator.md).
//
// Both controllers map a measured state and a reference to a wrench
// (T, tau) and rotor speeds through the vehicle's Mixer, clipped to the rotor
// limits (saturation reported). Neither allocates; both are deterministic.
//
// 1. IoflController: input-output feedback linearization with dynamic
//    extension (Mistler, Benallegue, M'Sirdi 2001). Thrust is a double
//    integrator inside the controller (T_ddot = u_T), which makes the
//    extended state 14-dimensional: r, v, eta = (phi, theta, psi), omega,
//    T, T_dot. Outputs (x, y, z, psi) have relative degrees (4, 4, 4, 2),
//    which sum to 14: no zero dynamics. With
//      r_ddot  = -g e3 + (T/m) R e3
//      r^(3)   = (1/m) [T_dot R e3 + T R (omega x e3)]
//      r^(4)   = b_r + (1/m) [T_ddot R e3 + T R (omega_dot x e3)]
//      b_r     = (1/m) [2 T_dot R (omega x e3) + T R (omega x (omega x e3))]
//      psi_ddot = b_psi + (s_phi q_dot + c_phi r_dot) / c_theta
//      b_psi   = phi_dot theta_dot / c_theta + psi_dot theta_dot tan(theta)
//    the outputs obey [r^(4); psi_ddot] = b + Delta [T_ddot; p_dot; q_dot; r_dot]
//    with the decoupling matrix
//      Delta = [ R e3/m   -(T/m) R e2   (T/m) R e1   0           ]
//              [ 0         0             s_phi/c_theta c_phi/c_theta ],
//      det Delta = T^2 cos(phi) / (m^3 cos(theta)).
//    It is singular at zero thrust and at roll or pitch of 90 degrees. Its
//    inverse in closed form (w = m R^T (s - b_r), body frame):
//      T_ddot = w_z,  q_dot = w_x / T,  p_dot = -w_y / T,
//      r_dot  = ((u_psi - b_psi) c_theta - s_phi q_dot) / c_phi.
//    The virtual inputs place the poles of every error e = y_d - y:
//      s     = r_d^(4) + k3 e^(3) + k2 e_ddot + k1 e_dot + k0 e
//      u_psi = psi_d_ddot + c1 e_psi_dot + c0 e_psi
//    (r_ddot and r^(3) from the model states, never numerical derivatives),
//    then tau = J omega_dot + omega x (J omega + I_r Omega_r e3) with Omega_r
//    from the previous step's rotor speeds. Near the singularities (thrust
//    below min_thrust_fraction m g, |roll| or |pitch| above max_tilt_rad, a
//    non-finite intermediate) the step falls back to the SE(3) law on the
//    same reference and reports kNearSingular: never a NaN.
//
// 2. Se3Controller: geometric tracking on SE(3) (Lee, Leok, McClamroch,
//    CDC 2010) from position, velocity, acceleration and yaw references:
//      e_x = r - r_d, e_v = v - v_d
//      F   = -k_x e_x - k_v e_v + m g e3 + m a_d,     T = F . R e3
//      b3d = F / |F|, b1c = (cos psi_d, sin psi_d, 0),
//      b2d = b3d x b1c / |b3d x b1c|, R_d = [b2d x b3d, b2d, b3d]
//      e_R = 1/2 (R_d^T R - R^T R_d)^vee, e_Omega = Omega   (Omega_d = 0)
//      tau = -k_R e_R - k_Omega e_Omega + Omega x (J Omega + I_r Omega_r e3)
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>

#include "dcdc/quadcopter.hpp"

namespace dcdc {

// Desired output of one vehicle at one time. Position derivatives up to
// snap (IOFL uses all; SE(3) uses position, velocity, acceleration).
struct Reference {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();      // ENU m
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();      // m/s
  Eigen::Vector3d acceleration = Eigen::Vector3d::Zero();  // m/s^2
  Eigen::Vector3d jerk = Eigen::Vector3d::Zero();          // m/s^3
  Eigen::Vector3d snap = Eigen::Vector3d::Zero();          // m/s^4
  double yaw = 0.0;               // psi_d, rad
  double yaw_rate = 0.0;          // rad/s
  double yaw_acceleration = 0.0;  // rad/s^2
};

enum class ControlStatus : int {
  kOk = 0,
  // IOFL only: too close to a singularity of Delta (low thrust, tilt near
  // 90 degrees); this step used the SE(3) law instead.
  kNearSingular = 1,
  // The measured state or reference was not finite: rotors at hover speed,
  // no torque.
  kNonFinite = 2,
};
const char* ControlStatusName(ControlStatus status);

// Output of one control step.
struct ControlOutput {
  Vector4 wrench = Vector4::Zero();       // commanded (T N, tau N m) before clipping
  Vector4 rotor_speed = Vector4::Zero();  // rad/s, within the limits
  bool saturated = false;                 // a rotor was clipped
  ControlStatus status = ControlStatus::kOk;
};

// Gains of the IOFL error dynamics, by pole placement.
struct IoflGains {
  // e^(4) + k3 e^(3) + k2 e'' + k1 e' + k0 e = 0 for each of x, y, z.
  double k0 = 5.0625, k1 = 13.5, k2 = 13.5, k3 = 6.0;  // poles at -1.5 (four-fold)
  // e_psi'' + c1 e_psi' + c0 e_psi = 0.
  double c0 = 9.0, c1 = 6.0;  // poles at -3 (two-fold)
  // All four position poles at -lambda (1/s): k = (l^4, 4 l^3, 6 l^2, 4 l);
  // yaw poles at -lambda_yaw: c = (l^2, 2 l).
  static IoflGains FromPoles(double lambda, double lambda_yaw);
  // Arbitrary real poles (all negative): coefficients of prod (s - p_i).
  static IoflGains FromPoleList(const std::array<double, 4>& position_poles,
                                const std::array<double, 2>& yaw_poles);
  std::string IsValid() const;  // empty when the polynomials are Hurwitz
};

struct Se3Gains {
  double kx = 4.0;                                 // N/m (m * 8 1/s^2)
  double kv = 2.5;                                 // N s/m (m * 5 1/s)
  Eigen::Vector3d kR = {7.84, 7.84, 2.64};         // N m/rad (J * (20, 20, 10)^2)
  Eigen::Vector3d kOmega = {0.627, 0.627, 0.422};  // N m s/rad (2 * 0.8 * J * w_n)
  std::string IsValid() const;
};

// Measurement handed to a controller (the simulator adds sensor noise here).
struct Measurement {
  Eigen::Vector3d position, velocity;  // ENU m, m/s
  Eigen::Matrix3d rotation;            // R, body -> ENU
  Eigen::Vector3d angular_velocity;    // body rad/s
};

// True when every field of the measurement and the reference is finite.
bool ControlInputsFinite(const Measurement& x, const Reference& ref);

class Se3Controller {
 public:
  Se3Controller(const QuadParams& params, const Se3Gains& gains);
  // One control step. `previous_rotor_speed` gives Omega_r for the
  // gyroscopic compensation.
  ControlOutput Compute(const Measurement& x, const Reference& ref,
                        const Vector4& previous_rotor_speed) const;
  // The wrench only (no allocation to rotors), used by the IOFL fallback.
  Vector4 Wrench(const Measurement& x, const Reference& ref, double net_rotor_speed) const;
  const Se3Gains& gains() const { return gains_; }

 private:
  QuadParams params_;
  Se3Gains gains_;
  Mixer mixer_;
  Eigen::Vector3d inertia_;
};

struct IoflOptions {
  IoflGains gains;
  // Fail-safe thresholds around the singularities of Delta.
  double min_thrust_fraction = 0.1;  // T >= 0.1 m g
  double max_tilt_rad = 1.3;         // |roll|, |pitch| <= 74.5 degrees
  Se3Gains fallback_gains;           // the SE(3) law used near singularities
  std::string IsValid() const;
};

// IOFL with the controller's own thrust states (T, T_dot); one instance
// per vehicle (it is the dynamic extension). Reset() before a run.
class IoflController {
 public:
  IoflController(const QuadParams& params, const IoflOptions& options);
  // Thrust states at the start: T = thrust (default m g), T_dot.
  void Reset(double thrust, double thrust_rate);
  // One control step of length dt: computes (u_T, omega_dot) at the
  // current state, the rotor speeds to hold over the step (thrust = the
  // average of T(t) over [t, t + dt] under u_T, so the discrete loop matches
  // the continuous design to second order), then advances T, T_dot by dt.
  ControlOutput Step(const Measurement& x, const Reference& ref,
                     const Vector4& previous_rotor_speed, double dt);
  double thrust() const { return thrust_; }
  double thrust_rate() const { return thrust_rate_; }

 private:
  QuadParams params_;
  IoflOptions options_;
  Mixer mixer_;
  Se3Controller fallback_;
  Eigen::Vector3d inertia_;
  double thrust_ = 0.0, thrust_rate_ = 0.0;
};

// Flat-output initial state: the attitude, body rates, thrust and thrust
// rate at which a vehicle exactly on `ref` (position to jerk, yaw, yaw rate)
// tracks it from the first instant (differential flatness of the model).
struct FlatState {
  QuadState state;
  double thrust = 0.0, thrust_rate = 0.0;
};
FlatState FlatStateOf(const QuadParams& params, const Reference& ref);

}  // namespace dcdc
