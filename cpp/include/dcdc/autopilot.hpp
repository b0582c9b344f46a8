// Autopilot position controllers of real flight stacks, as the vehicle
// profiles `px4` and `ardupilot` fly them (docs/simulator.md, "Vehicle
// profiles"). Each maps a measured state and a position / velocity /
// acceleration / yaw setpoint (what MAVLink SET_POSITION_TARGET_LOCAL_NED
// carries) through the stack's cascade
//
//   position P -> velocity PID (+ feed-forward) -> acceleration
//     -> thrust vector (tilt and thrust limits) -> attitude P -> body-rate P
//     -> wrench (T, tau) -> rotor speeds (Mixer, clipped)
//
// with the saturations and priorities of that stack. Neither feeds the
// vehicle's drag forward: the velocity loop's integrator carries it, as on
// the real autopilots. Everything is in ENU (z up), SI units; the stacks'
// own parameters keep their names (MPC_*, PSC_*, ...) in the comments.
//
// PX4 (PositionControl of mc_pos_control, offboard), per position update:
//   v_sp    = constrainXY(K_p (p_sp - p), v_ff, MPC_XY_VEL_MAX);
//             v_sp,z clamped to [-MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP]
//   a_sp    = a_ff + K_vp (v_sp - v) + i - K_vd v_dot      (v_dot low-passed
//             at MPC_VELD_LP)
//   body z  = normalize(a_sp,x, a_sp,y, g), tilted at most MPC_TILTMAX_AIR
//   thrust  = max(h (1 + a_sp,z / g) / cos(tilt), MPC_THR_MIN)   (h: hover
//             thrust, normalized), along body z
//   vertical first: thrust_z <= sqrt(MPC_THR_MAX^2 - min(|thrust_xy|,
//             MPC_THR_XY_MARG)^2), then |thrust_xy| <= sqrt(MPC_THR_MAX^2 -
//             thrust_z^2)
//   i      += K_vi e dt with e = v_sp - v, the tracking anti-windup
//             e_xy -= 2 / K_vp (a_sp,xy - a_produced,xy) while saturated,
//             e_z = 0 while the thrust is at a limit pushing further,
//             |i_z| <= g.
// The normalized thrust times the vehicle's maximum thrust is the collective
// thrust (SIH's rotors are linear in their command).
//
// ArduPilot (AC_PosControl in GUIDED with position, velocity and
// acceleration targets), per position update:
//   v_t     = v_ff + sqrt_controller(p_t - p, PSC_POSXY_P, WPNAV_ACCEL),
//             |v_t| <= WPNAV_SPEED (GUIDED's shaping limit: a real Copter fell
//             11.8 m behind the paper's 10.5 m/s lap at the default 10 m/s)
//   a_t     = a_ff + PID(v_t - v; PSC_VELXY_P/I/D, error and derivative
//             low-passed at 5 Hz), |a_t,xy| <= g tan(ANGLE_MAX) (integrator
//             held while limited)
//   lean    = body z along (a_t,x, a_t,y, g)
//   z       : v_t,z = v_ff,z + sqrt_controller(e_z, PSC_POSZ_P, PSC_ACCZ
//             limit) within [-WPNAV_SPEED_DN, WPNAV_SPEED_UP];
//             a_t,z = a_ff,z + PSC_VELZ_P (v_t,z - v_z);
//             throttle = hover + PSC_ACCZ_P (a_t,z - a_z) + PSC_ACCZ_I int,
//             (ArduPilot's cm/s^2 units: 0.001 throttle per cm/s^2 per unit
//             gain), thrust = throttle * max thrust / cos(tilt) (angle boost)
// Its guided-mode input shaping passes a consistent position / velocity /
// acceleration target through unchanged (its accel limit applies to the
// correction only), so it is not modelled.
//
// Both: attitude and rate loops as a reduced model of the stacks'
//   omega_sp = K_att * rotation vector of (R^T R_sp), clamped to the rate
//   limits; tau = J K_rate (omega_sp - omega) + omega x J omega.
//
// PX4's estimator error (Px4Params EST_*, off unless set): the
// position loop flies on EKF2's estimate, not on the truth,
//   p_hat = p + e_p,   v_hat = v + e_v,
// each error a first-order Gauss-Markov process per axis with standard
// deviation sigma and correlation time tau,
//   de = -e / tau dt + sigma sqrt(2 / tau) dW,
// sampled exactly at each position update h: e <- phi e + sigma sqrt(1 -
// phi^2) n, phi = exp(-h / tau), n ~ N(0, 1), started from its stationary
// law. e_v is not the derivative of e_p: an estimate whose velocity
// disagrees with its position by b makes the position loop hold the
// estimate b / MPC_*_P off its setpoint (v_sp = K_p (p_sp - p_hat) + v_ff,
// d p_hat / dt = v_hat + b), which is the error a log of the estimate shows.
// Seeded per vehicle (Autopilot::SeedEstimator): the same seed and vehicle
// give the same flight.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "dcdc/control.hpp"
#include "dcdc/quadcopter.hpp"

namespace dcdc {

// One parameter of an autopilot profile, as a scenario's [vehicle] table and
// a ground station's parameter list name it: the one table per parameter
// struct (its static Fields()) that both IsValid and the Python bindings
// read, so a new parameter is one line there.
//   kPositive:    finite and > 0            ("must be positive")
//   kNonNegative: finite and >= 0           ("must be >= 0")
//   kRange:       finite and in [low, high] ("must be in [low, high]")
// Checks that tie two parameters together (MPC_THR_MIN below MPC_THR_MAX,
// an integer EST_SEED) stay in IsValid, after the table's.
template <class Params>
struct ParamField {
  enum class Check { kPositive, kNonNegative, kRange };
  const char* name;        // the flight stack's name (MPC_XY_P, PSC_VELXY_P, ...)
  double Params::*member;  // the field it sets
  Check check;
  double low;              // kRange only
  double high;             // kRange only
  const char* unit;        // SI, as the member's comment ("1/s", "m/s", "deg", "" when none)
};

// Attitude and body-rate loops shared by both stacks.
struct AttitudeLoopParams {
  double roll_pitch_p = 6.5;   // 1/s, rate setpoint per rad of error (PX4 MC_ROLL_P, MC_PITCH_P)
  double yaw_p = 2.8;          // 1/s (MC_YAW_P)
  double rate_gain = 15.0;     // 1/s, angular acceleration per rad/s of rate error
  double max_rate_roll_pitch = 3.84;  // rad/s (MC_ROLLRATE_MAX 220 deg/s)
  double max_rate_yaw = 3.49;         // rad/s (MC_YAWRATE_MAX 200 deg/s)
  static const std::vector<ParamField<AttitudeLoopParams>>& Fields();
  std::string IsValid() const;
};

// PX4 multicopter position control, defaults of PX4 main (2026-03), as in
// /work/shared/reference/px4-sih/parameters.json.
struct Px4Params {
  double xy_p = 0.95;          // MPC_XY_P, 1/s
  double xy_vel_p = 1.8;       // MPC_XY_VEL_P_ACC, 1/s
  double xy_vel_i = 0.4;       // MPC_XY_VEL_I_ACC, 1/s^2
  double xy_vel_d = 0.2;       // MPC_XY_VEL_D_ACC, dimensionless (s * 1/s)
  double z_p = 1.0;            // MPC_Z_P, 1/s
  double z_vel_p = 4.0;        // MPC_Z_VEL_P_ACC, 1/s
  double z_vel_i = 2.0;        // MPC_Z_VEL_I_ACC, 1/s^2
  double z_vel_d = 0.0;        // MPC_Z_VEL_D_ACC
  double xy_vel_max = 12.0;    // MPC_XY_VEL_MAX, m/s
  double z_vel_max_up = 3.0;   // MPC_Z_VEL_MAX_UP, m/s
  double z_vel_max_dn = 1.5;   // MPC_Z_VEL_MAX_DN, m/s
  double acc_hor_max = 5.0;    // MPC_ACC_HOR_MAX, m/s^2 (PX4 applies it to its own
                               // trajectories, not to offboard setpoints; feasibility uses it)
  double tilt_max_deg = 45.0;  // MPC_TILTMAX_AIR, degrees
  double thr_min = 0.12;       // MPC_THR_MIN, normalized
  double thr_max = 1.0;        // MPC_THR_MAX, normalized
  double thr_xy_margin = 0.3;  // MPC_THR_XY_MARG, normalized
  // MPC_THR_HOVER, normalized: the hover thrust the controller assumes
  // (PX4's hover-thrust estimator starts there; SIH's true value, 0.49, is
  // within its noise). <= 0: the vehicle's true hover thrust, m g / max thrust.
  double thr_hover = 0.5;
  double vel_deriv_lp_hz = 5.0;  // MPC_VELD_LP, Hz
  double rate_hz = 100.0;        // position-loop rate (EKF2 output), Hz
  AttitudeLoopParams attitude;
  // The estimate error of EKF2 as the position loop sees it (see the top of
  // this file), off by default. PX4 has no parameter for the realised error
  // (EKF2_*_NOISE are the filter's assumed measurement noises); these are
  // dcdc's, measured from the reference logs (docs/simulator.md,
  // "Estimator error").
  double est_vel_noise_xy = 0.0;  // EST_VEL_NOISE_XY, m/s: std of e_v per horizontal axis
  double est_vel_noise_z = 0.0;   // EST_VEL_NOISE_Z, m/s
  double est_vel_tau = 3.0;       // EST_VEL_TAU, s: correlation time of e_v
  double est_pos_noise_xy = 0.0;  // EST_POS_NOISE_XY, m: std of e_p per horizontal axis
  double est_pos_noise_z = 0.0;   // EST_POS_NOISE_Z, m
  double est_pos_tau = 10.0;      // EST_POS_TAU, s
  double est_seed = 0.0;          // EST_SEED: an integer; vehicle k draws from stream (seed, k)
  bool estimator_error() const {
    return est_vel_noise_xy > 0 || est_vel_noise_z > 0 || est_pos_noise_xy > 0 || est_pos_noise_z > 0;
  }
  // MPC_*, rate_hz and EST_* in the order the bindings list them.
  static const std::vector<ParamField<Px4Params>>& Fields();
  std::string IsValid() const;
};

// ArduPilot Copter position control, defaults of Copter 4.5.
struct ArduPilotParams {
  double posxy_p = 1.0;        // PSC_POSXY_P, 1/s
  double velxy_p = 2.0;        // PSC_VELXY_P, 1/s
  double velxy_i = 1.0;        // PSC_VELXY_I, 1/s^2
  double velxy_d = 0.5;        // PSC_VELXY_D, dimensionless
  double velxy_imax = 10.0;    // PSC_VELXY_IMAX, m/s^2 (1000 cm/s^2)
  double velxy_filter_hz = 5.0;  // PSC_VELXY_FLTE and _FLTD, Hz
  double posz_p = 1.0;         // PSC_POSZ_P, 1/s
  double velz_p = 5.0;         // PSC_VELZ_P, 1/s
  double accz_p = 0.5;         // PSC_ACCZ_P, throttle per 1000 cm/s^2
  double accz_i = 1.0;         // PSC_ACCZ_I, throttle per 1000 cm/s^2 s
  double accz_filter_hz = 20.0;  // PSC_ACCZ_FLTE, Hz
  double wpnav_speed = 10.0;   // WPNAV_SPEED, m/s: limit of the horizontal velocity target
  double wpnav_speed_up = 2.5; // WPNAV_SPEED_UP, m/s
  double wpnav_speed_dn = 1.5; // WPNAV_SPEED_DN, m/s
  double wpnav_accel = 2.5;    // WPNAV_ACCEL, m/s^2 (the sqrt controller's limit)
  double wpnav_accel_z = 1.0;  // WPNAV_ACCEL_Z, m/s^2
  double angle_max_deg = 30.0; // ANGLE_MAX, degrees (3000 cdeg)
  double throttle_hover = 0.0; // MOT_THST_HOVER; <= 0: the true hover fraction (learned)
  double rate_hz = 400.0;      // main-loop rate, Hz
  AttitudeLoopParams attitude{4.5, 4.5, 15.0, 3.84, 3.49};  // ATC_ANG_*_P
  // PSC_*, WPNAV_*, ANGLE_MAX, MOT_THST_HOVER and rate_hz.
  static const std::vector<ParamField<ArduPilotParams>>& Fields();
  std::string IsValid() const;
};

enum class AutopilotKind { kPx4, kArduPilot };

// What one autopilot step decided besides the rotor speeds.
struct AutopilotOutput {
  ControlOutput control;
  double tilt_setpoint_rad = 0.0;  // tilt of the attitude setpoint
  bool tilt_limited = false;       // a limit cut the setpoint (tilt, thrust; ArduPilot: speed)
};

// One vehicle's autopilot, with its state (integrators, filters, the last
// position-loop output held between its updates). Deterministic; no
// allocation.
class Autopilot {
 public:
  Autopilot(AutopilotKind kind, const QuadParams& params, const Px4Params& px4,
            const ArduPilotParams& ardupilot);  // throws std::invalid_argument
  // Clears the integrators and filters (the thrust setpoint starts at
  // hover); `velocity` seeds the velocity-derivative filter.
  void Reset(const Eigen::Vector3d& velocity);
  // Sets the horizontal velocity-loop integrators to `acceleration` (ENU
  // m/s^2, z ignored): a vehicle already in steady flight, whose integrator
  // carries its drag (-F_d / m at its velocity), as a matched start needs.
  void PreloadIntegrator(const Eigen::Vector3d& acceleration);
  // Seeds the estimator error of vehicle `stream` (PX4 with its estimator
  // error on; otherwise a no-op) and draws its start from the stationary law.
  void SeedEstimator(std::uint64_t stream);
  // The current estimate errors e_p (m) and e_v (m/s), ENU; zero when off.
  const Eigen::Vector3d& position_estimate_error() const { return est_p_; }
  const Eigen::Vector3d& velocity_estimate_error() const { return est_v_; }
  // One physics step of length dt: the position loop runs when its period
  // has elapsed, the attitude and rate loops every step.
  AutopilotOutput Step(const Measurement& x, const Reference& ref, double dt);
  AutopilotKind kind() const { return kind_; }

 private:
  void Px4Position(const Measurement& x, const Reference& ref, double dt);
  void ArduPilotPosition(const Measurement& x, const Reference& ref, double dt);
  // The estimate errors h seconds on (h = infinity: fresh draws from their law).
  void AdvanceEstimator(double h);

  AutopilotKind kind_;
  QuadParams params_;
  Px4Params px4_;
  ArduPilotParams ap_;
  Mixer mixer_;
  Eigen::Vector3d inertia_;
  double max_thrust_, hover_fraction_;
  // State.
  double since_update_ = 1e9;
  Eigen::Vector3d integral_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d last_velocity_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d vel_dot_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d vel_error_f_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d vel_error_d_ = Eigen::Vector3d::Zero();
  bool first_ = true;
  // Estimator error (PX4 only): e_p, e_v and their generator.
  bool estimator_on_ = false;
  Eigen::Vector3d est_p_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d est_v_ = Eigen::Vector3d::Zero();
  std::mt19937_64 rng_;
  // Held position-loop output: desired body z (ENU, unit) and collective
  // thrust (N), the tilt of the setpoint and whether a limit cut it.
  Eigen::Vector3d body_z_sp_ = Eigen::Vector3d::UnitZ();
  double thrust_sp_ = 0.0;
  double tilt_sp_ = 0.0;
  bool limited_ = false;
};

// Controller kinds a profile can name: "px4" | "ardupilot".
AutopilotKind ParseAutopilotKind(const std::string& name);
const char* AutopilotKindName(AutopilotKind kind);

}  // namespace dcdc
