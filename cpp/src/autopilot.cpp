// PX4 and ArduPilot position control over a reduced attitude loop
// (dcdc/autopilot.hpp; docs/simulator.md, "Vehicle profiles").
#include "dcdc/autopilot.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <Eigen/Geometry>

namespace dcdc {

namespace {

constexpr double kDegToRad = M_PI / 180.0;

// Collects "name must be ... got value" problems, "; "-separated.
class Problems {
 public:
  void Positive(const char* name, double v) {
    if (!(std::isfinite(v) && v > 0)) Add(name, "must be positive", v);
  }
  void NonNegative(const char* name, double v) {
    if (!(std::isfinite(v) && v >= 0)) Add(name, "must be >= 0", v);
  }
  void Range(const char* name, double v, double lo, double hi) {
    if (!(std::isfinite(v) && v >= lo && v <= hi)) {
      std::ostringstream what;
      what << "must be in [" << lo << ", " << hi << "]";
      Add(name, what.str().c_str(), v);
    }
  }
  void Nested(const char* name, const std::string& problem) {
    if (!problem.empty()) Sep() << name << ": " << problem;
  }
  std::string str() const { return e_.str(); }

 private:
  std::ostringstream& Sep() {
    if (e_.tellp() > 0) e_ << "; ";
    return e_;
  }
  void Add(const char* name, const char* what, double v) { Sep() << name << " " << what << ", got " << v; }
  std::ostringstream e_;
};

// One-pole low-pass coefficient for cutoff `hz` at step `dt` (1 = no filter).
double LowPassAlpha(double hz, double dt) {
  if (!(hz > 0)) return 1.0;
  const double rc = 1.0 / (2.0 * M_PI * hz);
  return dt / (dt + rc);
}

// PX4's ControlMath::constrainXY: v0 + s v1 with the largest s in [0, 1]
// whose norm stays within `max`; v0 alone (shortened) when it is too long.
Eigen::Vector2d ConstrainXY(const Eigen::Vector2d& v0, const Eigen::Vector2d& v1, double max) {
  const Eigen::Vector2d sum = v0 + v1;
  if (sum.norm() <= max) return sum;
  if (v0.norm() >= max) return v0.normalized() * max;
  const double n1 = v1.norm();
  if (n1 < 1e-9) return v0;
  const Eigen::Vector2d u1 = v1 / n1;
  const double m = u1.dot(v0);
  const double c = v0.squaredNorm() - max * max;  // < 0 here
  return v0 + u1 * (-m + std::sqrt(m * m - c));
}

// Turns the unit vector `body_z` towards +z until its tilt is at most
// `max_tilt` (rad); returns true when it had to.
bool LimitTilt(Eigen::Vector3d* body_z, double max_tilt) {
  const double c = std::clamp(body_z->z(), -1.0, 1.0);
  if (std::acos(c) <= max_tilt) return false;
  Eigen::Vector3d horizontal(body_z->x(), body_z->y(), 0.0);
  const double h = horizontal.norm();
  if (h < 1e-12) {
    *body_z = Eigen::Vector3d::UnitZ();
  } else {
    *body_z = std::sin(max_tilt) * horizontal / h + std::cos(max_tilt) * Eigen::Vector3d::UnitZ();
  }
  return true;
}

// ArduPilot's square-root controller: linear (p e) near the target,
// sqrt(2 a (|e| - a / (2 p^2))) beyond a / p^2 so that the deceleration
// never exceeds `accel_max`; never more than |e| / dt.
double SqrtController(double error, double p, double accel_max, double dt) {
  const double e = std::abs(error);
  double out;
  if (!(accel_max > 0)) {
    out = p * e;
  } else if (!(p > 0)) {
    out = std::sqrt(2.0 * accel_max * e);
  } else {
    const double linear = accel_max / (p * p);
    out = e > linear ? std::sqrt(2.0 * accel_max * (e - 0.5 * linear)) : p * e;
  }
  if (dt > 0) out = std::min(out, e / dt);
  return std::copysign(out, error);
}

Eigen::Vector2d SqrtController(const Eigen::Vector2d& error, double p, double accel_max, double dt) {
  const double n = error.norm();
  if (n < 1e-12) return Eigen::Vector2d::Zero();
  return error / n * SqrtController(n, p, accel_max, dt);
}

// Clips |v| to `max`; true when it did.
bool LimitNorm(Eigen::Vector2d* v, double max) {
  const double n = v->norm();
  if (n <= max) return false;
  *v *= max / n;
  return true;
}

// The table's checks, in its order, into `p`.
template <class Params>
void CheckFields(const Params& params, Problems* p) {
  using Check = typename ParamField<Params>::Check;
  for (const ParamField<Params>& f : Params::Fields()) {
    const double v = params.*(f.member);
    switch (f.check) {
      case Check::kPositive: p->Positive(f.name, v); break;
      case Check::kNonNegative: p->NonNegative(f.name, v); break;
      case Check::kRange: p->Range(f.name, v, f.low, f.high); break;
    }
  }
}

constexpr double kInf = std::numeric_limits<double>::infinity();

template <class Params>
ParamField<Params> Positive(const char* name, double Params::*member, const char* unit) {
  return {name, member, ParamField<Params>::Check::kPositive, 0.0, kInf, unit};
}
template <class Params>
ParamField<Params> NonNegative(const char* name, double Params::*member, const char* unit) {
  return {name, member, ParamField<Params>::Check::kNonNegative, 0.0, kInf, unit};
}
template <class Params>
ParamField<Params> InRange(const char* name, double Params::*member, double low, double high,
                           const char* unit) {
  return {name, member, ParamField<Params>::Check::kRange, low, high, unit};
}

}  // namespace

const std::vector<ParamField<AttitudeLoopParams>>& AttitudeLoopParams::Fields() {
  using A = AttitudeLoopParams;
  static const std::vector<ParamField<A>> fields = {
      Positive("roll_pitch_p", &A::roll_pitch_p, "1/s"),
      Positive("yaw_p", &A::yaw_p, "1/s"),
      Positive("rate_gain", &A::rate_gain, "1/s"),
      Positive("max_rate_roll_pitch", &A::max_rate_roll_pitch, "rad/s"),
      Positive("max_rate_yaw", &A::max_rate_yaw, "rad/s"),
  };
  return fields;
}

const std::vector<ParamField<Px4Params>>& Px4Params::Fields() {
  using P = Px4Params;
  static const std::vector<ParamField<P>> fields = {
      Positive("MPC_XY_P", &P::xy_p, "1/s"),
      Positive("MPC_XY_VEL_P_ACC", &P::xy_vel_p, "1/s"),
      NonNegative("MPC_XY_VEL_I_ACC", &P::xy_vel_i, "1/s^2"),
      NonNegative("MPC_XY_VEL_D_ACC", &P::xy_vel_d, ""),
      Positive("MPC_Z_P", &P::z_p, "1/s"),
      Positive("MPC_Z_VEL_P_ACC", &P::z_vel_p, "1/s"),
      NonNegative("MPC_Z_VEL_I_ACC", &P::z_vel_i, "1/s^2"),
      NonNegative("MPC_Z_VEL_D_ACC", &P::z_vel_d, ""),
      Positive("MPC_XY_VEL_MAX", &P::xy_vel_max, "m/s"),
      Positive("MPC_Z_VEL_MAX_UP", &P::z_vel_max_up, "m/s"),
      Positive("MPC_Z_VEL_MAX_DN", &P::z_vel_max_dn, "m/s"),
      Positive("MPC_ACC_HOR_MAX", &P::acc_hor_max, "m/s^2"),
      InRange("MPC_TILTMAX_AIR", &P::tilt_max_deg, 1.0, 89.0, "deg"),
      InRange("MPC_THR_MIN", &P::thr_min, 0.0, 1.0, ""),
      InRange("MPC_THR_MAX", &P::thr_max, 0.0, 1.0, ""),
      InRange("MPC_THR_XY_MARG", &P::thr_xy_margin, 0.0, 1.0, ""),
      InRange("MPC_THR_HOVER", &P::thr_hover, 0.0, 1.0, ""),
      NonNegative("MPC_VELD_LP", &P::vel_deriv_lp_hz, "Hz"),
      InRange("rate_hz", &P::rate_hz, 1.0, 1e5, "Hz"),
      NonNegative("EST_VEL_NOISE_XY", &P::est_vel_noise_xy, "m/s"),
      NonNegative("EST_VEL_NOISE_Z", &P::est_vel_noise_z, "m/s"),
      Positive("EST_VEL_TAU", &P::est_vel_tau, "s"),
      NonNegative("EST_POS_NOISE_XY", &P::est_pos_noise_xy, "m"),
      NonNegative("EST_POS_NOISE_Z", &P::est_pos_noise_z, "m"),
      Positive("EST_POS_TAU", &P::est_pos_tau, "s"),
      InRange("EST_SEED", &P::est_seed, 0.0, 4294967295.0, ""),
  };
  return fields;
}

const std::vector<ParamField<ArduPilotParams>>& ArduPilotParams::Fields() {
  using P = ArduPilotParams;
  static const std::vector<ParamField<P>> fields = {
      Positive("PSC_POSXY_P", &P::posxy_p, "1/s"),
      Positive("PSC_VELXY_P", &P::velxy_p, "1/s"),
      NonNegative("PSC_VELXY_I", &P::velxy_i, "1/s^2"),
      NonNegative("PSC_VELXY_D", &P::velxy_d, ""),
      NonNegative("PSC_VELXY_IMAX", &P::velxy_imax, "m/s^2"),
      NonNegative("PSC_VELXY_FLTE", &P::velxy_filter_hz, "Hz"),
      Positive("PSC_POSZ_P", &P::posz_p, "1/s"),
      Positive("PSC_VELZ_P", &P::velz_p, "1/s"),
      Positive("PSC_ACCZ_P", &P::accz_p, "throttle per 1000 cm/s^2"),
      NonNegative("PSC_ACCZ_I", &P::accz_i, "throttle per 1000 cm/s^2 s"),
      NonNegative("PSC_ACCZ_FLTE", &P::accz_filter_hz, "Hz"),
      Positive("WPNAV_SPEED", &P::wpnav_speed, "m/s"),
      Positive("WPNAV_SPEED_UP", &P::wpnav_speed_up, "m/s"),
      Positive("WPNAV_SPEED_DN", &P::wpnav_speed_dn, "m/s"),
      Positive("WPNAV_ACCEL", &P::wpnav_accel, "m/s^2"),
      Positive("WPNAV_ACCEL_Z", &P::wpnav_accel_z, "m/s^2"),
      InRange("ANGLE_MAX", &P::angle_max_deg, 1.0, 89.0, "deg"),
      InRange("MOT_THST_HOVER", &P::throttle_hover, 0.0, 1.0, ""),
      InRange("rate_hz", &P::rate_hz, 1.0, 1e5, "Hz"),
  };
  return fields;
}

std::string AttitudeLoopParams::IsValid() const {
  Problems p;
  CheckFields(*this, &p);
  return p.str();
}

std::string Px4Params::IsValid() const {
  Problems p;
  CheckFields(*this, &p);
  if (thr_min >= thr_max) p.Nested("MPC_THR_MIN", "must be below MPC_THR_MAX");
  p.Nested("attitude", attitude.IsValid());
  if (std::isfinite(est_seed) && est_seed != std::floor(est_seed)) p.Nested("EST_SEED", "must be an integer");
  return p.str();
}

std::string ArduPilotParams::IsValid() const {
  Problems p;
  CheckFields(*this, &p);
  p.Nested("attitude", attitude.IsValid());
  return p.str();
}

AutopilotKind ParseAutopilotKind(const std::string& name) {
  if (name == "px4") return AutopilotKind::kPx4;
  if (name == "ardupilot") return AutopilotKind::kArduPilot;
  throw std::invalid_argument("autopilot must be 'px4' or 'ardupilot', got '" + name + "'");
}

const char* AutopilotKindName(AutopilotKind kind) {
  return kind == AutopilotKind::kPx4 ? "px4" : "ardupilot";
}

Autopilot::Autopilot(AutopilotKind kind, const QuadParams& params, const Px4Params& px4,
                     const ArduPilotParams& ardupilot)
    : kind_(kind), params_(params), px4_(px4), ap_(ardupilot), mixer_(params), inertia_(params.Inertia()) {
  std::string problem = params.IsValid();
  if (problem.empty()) problem = kind == AutopilotKind::kPx4 ? px4.IsValid() : ardupilot.IsValid();
  if (!problem.empty())
    throw std::invalid_argument(std::string(AutopilotKindName(kind)) + " autopilot: " + problem);
  max_thrust_ = params.MaxThrust();
  const double learned = params.HoverThrust() / max_thrust_;
  const double given = kind == AutopilotKind::kPx4 ? px4.thr_hover : ardupilot.throttle_hover;
  hover_fraction_ = given > 0 ? given : learned;
  estimator_on_ = kind == AutopilotKind::kPx4 && px4.estimator_error();
  Reset(Eigen::Vector3d::Zero());
  SeedEstimator(0);
}

namespace {

// One exact step of a first-order Gauss-Markov process of std `sigma` and
// correlation time `tau` over `h` (h = infinity: a draw from its law).
double GaussMarkov(double e, double sigma, double tau, double h, std::mt19937_64& rng) {
  if (!(sigma > 0)) return 0.0;
  const double phi = std::exp(-h / tau);
  return phi * e + sigma * std::sqrt(1.0 - phi * phi) * std::normal_distribution<double>()(rng);
}

}  // namespace

void Autopilot::AdvanceEstimator(double h) {
  const Px4Params& c = px4_;
  for (int a = 0; a < 3; ++a) {
    est_p_[a] = GaussMarkov(est_p_[a], a < 2 ? c.est_pos_noise_xy : c.est_pos_noise_z, c.est_pos_tau, h, rng_);
    est_v_[a] = GaussMarkov(est_v_[a], a < 2 ? c.est_vel_noise_xy : c.est_vel_noise_z, c.est_vel_tau, h, rng_);
  }
}

void Autopilot::SeedEstimator(std::uint64_t stream) {
  if (!estimator_on_) return;
  const auto seed = static_cast<std::uint64_t>(px4_.est_seed);
  std::seed_seq sequence{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(stream),
                         static_cast<std::uint32_t>(stream >> 32)};
  rng_.seed(sequence);
  AdvanceEstimator(std::numeric_limits<double>::infinity());
}

void Autopilot::Reset(const Eigen::Vector3d& velocity) {
  since_update_ = 1e9;
  integral_.setZero();
  last_velocity_ = velocity;
  vel_dot_.setZero();
  vel_error_f_.setZero();
  vel_error_d_.setZero();
  first_ = true;
  body_z_sp_ = Eigen::Vector3d::UnitZ();
  thrust_sp_ = params_.HoverThrust();
  tilt_sp_ = 0.0;
  limited_ = false;
}

void Autopilot::PreloadIntegrator(const Eigen::Vector3d& acceleration) {
  integral_.head<2>() = acceleration.head<2>();
}

void Autopilot::Px4Position(const Measurement& x, const Reference& ref, double dt) {
  const Px4Params& c = px4_;
  const double g = params_.gravity;
  // Position P, velocity feed-forward, velocity limits (position first).
  const Eigen::Vector3d dp = ref.position - x.position;
  const Eigen::Vector2d v_pos(c.xy_p * dp.x(), c.xy_p * dp.y());
  Eigen::Vector3d v_sp;
  v_sp.head<2>() = ConstrainXY(v_pos, ref.velocity.head<2>(), c.xy_vel_max);
  v_sp.z() = std::clamp(ref.velocity.z() + c.z_p * dp.z(), -c.z_vel_max_dn, c.z_vel_max_up);
  // Velocity PID on top of the acceleration feed-forward.
  integral_.z() = std::clamp(integral_.z(), -g, g);
  Eigen::Vector3d e = v_sp - x.velocity;
  const Eigen::Vector3d kp(c.xy_vel_p, c.xy_vel_p, c.z_vel_p);
  const Eigen::Vector3d kd(c.xy_vel_d, c.xy_vel_d, c.z_vel_d);
  const Eigen::Vector3d a_sp = ref.acceleration + kp.cwiseProduct(e) + integral_ - kd.cwiseProduct(vel_dot_);
  // Acceleration to a thrust vector (decoupled: horizontal tilt from g).
  const double h = hover_fraction_;
  Eigen::Vector3d body_z = Eigen::Vector3d(a_sp.x(), a_sp.y(), g).normalized();
  bool limited = LimitTilt(&body_z, c.tilt_max_deg * kDegToRad);
  const double thrust_up = h * (1.0 + a_sp.z() / g);
  const double collective = std::max(thrust_up / body_z.z(), c.thr_min);
  Eigen::Vector3d thr = body_z * collective;
  // Vertical anti-windup at the thrust limits.
  if ((thr.z() <= c.thr_min && e.z() <= 0) || (thr.z() >= c.thr_max && e.z() >= 0)) e.z() = 0;
  // Vertical thrust first, keeping a horizontal margin.
  const double xy = thr.head<2>().norm();
  const double allocated = std::min(xy, c.thr_xy_margin);
  const double z_max = std::sqrt(std::max(0.0, c.thr_max * c.thr_max - allocated * allocated));
  if (thr.z() > z_max) {
    thr.z() = z_max;
    limited = true;
  }
  const double xy_max = std::sqrt(std::max(0.0, c.thr_max * c.thr_max - thr.z() * thr.z()));
  if (xy > xy_max) {
    thr.head<2>() *= xy_max / xy;
    limited = true;
  }
  // Tracking anti-windup horizontally while the output is saturated.
  const Eigen::Vector2d produced = thr.head<2>() * (g / h);
  if (a_sp.head<2>().squaredNorm() > produced.squaredNorm())
    e.head<2>() -= (2.0 / c.xy_vel_p) * (a_sp.head<2>() - produced);
  const Eigen::Vector3d ki(c.xy_vel_i, c.xy_vel_i, c.z_vel_i);
  integral_ += ki.cwiseProduct(e) * dt;

  const double n = thr.norm();
  body_z_sp_ = n > 1e-9 ? Eigen::Vector3d(thr / n) : Eigen::Vector3d::UnitZ();
  thrust_sp_ = n * max_thrust_;
  limited_ = limited;
}

void Autopilot::ArduPilotPosition(const Measurement& x, const Reference& ref, double dt) {
  const ArduPilotParams& c = ap_;
  const double g = params_.gravity;
  // Horizontal: sqrt-controlled position error, velocity PID.
  const Eigen::Vector3d dp = ref.position - x.position;
  // The target velocity, feed-forward and correction together, within
  // WPNAV_SPEED (GUIDED's shaping limit): a plan faster than it falls behind.
  Eigen::Vector2d v_t =
      ref.velocity.head<2>() + SqrtController(Eigen::Vector2d(dp.head<2>()), c.posxy_p, c.wpnav_accel, dt);
  const bool speed_limited = LimitNorm(&v_t, c.wpnav_speed);
  const double af = LowPassAlpha(c.velxy_filter_hz, dt);
  const Eigen::Vector2d e = v_t - x.velocity.head<2>();
  const Eigen::Vector2d e_prev = vel_error_f_.head<2>();
  vel_error_f_.head<2>() = first_ ? e : Eigen::Vector2d(e_prev + af * (e - e_prev));
  const Eigen::Vector2d de = first_ ? Eigen::Vector2d::Zero()
                                    : Eigen::Vector2d((vel_error_f_.head<2>() - e_prev) / dt);
  vel_error_d_.head<2>() += af * (de - vel_error_d_.head<2>());
  Eigen::Vector2d a_t = ref.acceleration.head<2>() + c.velxy_p * vel_error_f_.head<2>() +
                        integral_.head<2>() + c.velxy_d * vel_error_d_.head<2>();
  const bool limited = LimitNorm(&a_t, g * std::tan(c.angle_max_deg * kDegToRad));
  // The integrator holds while the output is limited in its direction.
  const Eigen::Vector2d step = c.velxy_i * vel_error_f_.head<2>() * dt;
  if (!limited || step.dot(a_t) < 0) {
    Eigen::Vector2d i = integral_.head<2>() + step;
    LimitNorm(&i, c.velxy_imax);
    integral_.head<2>() = i;
  }
  // Vertical: position sqrt controller, velocity P, acceleration PI on throttle.
  const double vz_t = std::clamp(ref.velocity.z() + SqrtController(dp.z(), c.posz_p, c.wpnav_accel_z, dt),
                                 -c.wpnav_speed_dn, c.wpnav_speed_up);
  const double az_t = ref.acceleration.z() + c.velz_p * (vz_t - x.velocity.z());
  const double az_error = az_t - vel_dot_.z();
  // ArduPilot's accel-z PID works in cm/s^2 and scales its output by 0.001.
  const double per_mss = 0.1;  // throttle per (m/s^2) per unit gain
  double throttle = hover_fraction_ + c.accz_p * per_mss * az_error + integral_.z();
  if (throttle > 0.0 && throttle < 1.0) integral_.z() += c.accz_i * per_mss * az_error * dt;
  throttle = std::clamp(throttle, 0.0, 1.0);

  body_z_sp_ = Eigen::Vector3d(a_t.x(), a_t.y(), g).normalized();
  thrust_sp_ = throttle * max_thrust_;
  limited_ = limited || speed_limited;
}

AutopilotOutput Autopilot::Step(const Measurement& x, const Reference& ref, double dt) {
  AutopilotOutput out;
  if (!ControlInputsFinite(x, ref)) {
    out.control.status = ControlStatus::kNonFinite;
    out.control.wrench << params_.HoverThrust(), 0, 0, 0;
    out.control.saturated = mixer_.Allocate(out.control.wrench, &out.control.rotor_speed);
    return out;
  }
  // Position loop at its own rate; the velocity derivative it uses is
  // taken and low-passed at that rate.
  const double period = 1.0 / (kind_ == AutopilotKind::kPx4 ? px4_.rate_hz : ap_.rate_hz);
  since_update_ += dt;
  if (since_update_ >= period - 1e-12) {
    const double h = first_ ? period : since_update_;
    // What the position loop measures: the truth, or PX4's estimate of it.
    Measurement estimate = x;
    if (estimator_on_) {
      if (!first_) AdvanceEstimator(h);
      estimate.position += est_p_;
      estimate.velocity += est_v_;
    }
    const double cutoff = kind_ == AutopilotKind::kPx4 ? px4_.vel_deriv_lp_hz : ap_.accz_filter_hz;
    if (!first_) {
      vel_dot_ += LowPassAlpha(cutoff, h) * ((estimate.velocity - last_velocity_) / h - vel_dot_);
    }
    last_velocity_ = estimate.velocity;
    if (kind_ == AutopilotKind::kPx4) {
      Px4Position(estimate, ref, h);
    } else {
      ArduPilotPosition(estimate, ref, h);
    }
    first_ = false;
    tilt_sp_ = std::acos(std::clamp(body_z_sp_.z(), -1.0, 1.0));
    since_update_ = 0.0;
  }
  // Attitude setpoint from the thrust direction and the yaw setpoint.
  const Eigen::Vector3d& b3 = body_z_sp_;
  Eigen::Vector3d b1c(std::cos(ref.yaw), std::sin(ref.yaw), 0.0);
  Eigen::Vector3d b2 = b3.cross(b1c);
  if (b2.norm() < 1e-6) b2 = b3.cross(Eigen::Vector3d(-std::sin(ref.yaw), std::cos(ref.yaw), 0.0));
  b2.normalize();
  Eigen::Matrix3d Rsp;
  Rsp.col(0) = b2.cross(b3);
  Rsp.col(1) = b2;
  Rsp.col(2) = b3;
  Eigen::Quaterniond qe(x.rotation.transpose() * Rsp);
  if (qe.w() < 0) qe.coeffs() = -qe.coeffs();
  const Eigen::Vector3d angle = 2.0 * qe.vec();
  const AttitudeLoopParams& a = kind_ == AutopilotKind::kPx4 ? px4_.attitude : ap_.attitude;
  Eigen::Vector3d rate_sp(a.roll_pitch_p * angle.x(), a.roll_pitch_p * angle.y(), a.yaw_p * angle.z());
  rate_sp.x() = std::clamp(rate_sp.x(), -a.max_rate_roll_pitch, a.max_rate_roll_pitch);
  rate_sp.y() = std::clamp(rate_sp.y(), -a.max_rate_roll_pitch, a.max_rate_roll_pitch);
  rate_sp.z() = std::clamp(rate_sp.z(), -a.max_rate_yaw, a.max_rate_yaw);
  const Eigen::Vector3d& om = x.angular_velocity;
  const Eigen::Vector3d tau =
      inertia_.cwiseProduct(a.rate_gain * (rate_sp - om)) + om.cross(inertia_.cwiseProduct(om));
  double thrust = thrust_sp_;
  if (kind_ == AutopilotKind::kArduPilot) {  // angle boost on the actual tilt
    thrust /= std::max(x.rotation(2, 2), 0.5);
  }
  out.control.wrench << std::min(thrust, max_thrust_), tau;
  out.control.saturated = mixer_.Allocate(out.control.wrench, &out.control.rotor_speed);
  out.tilt_setpoint_rad = tilt_sp_;
  out.tilt_limited = limited_;
  return out;
}

}  // namespace dcdc
