// Input-output feedback linearization with dynamic extension
// (dcdc/control.hpp has the equations).
#include <cmath>
#include <sstream>

#include "dcdc/control.hpp"

namespace dcdc {

IoflGains IoflGains::FromPoles(double lambda, double lambda_yaw) {
  return FromPoleList({-lambda, -lambda, -lambda, -lambda}, {-lambda_yaw, -lambda_yaw});
}

IoflGains IoflGains::FromPoleList(const std::array<double, 4>& p, const std::array<double, 2>& q) {
  // Coefficients of prod (s - p_i) = s^4 + k3 s^3 + k2 s^2 + k1 s + k0.
  double c[5] = {1, 0, 0, 0, 0};  // c[j] multiplies s^(n - j)
  int n = 0;
  for (double pole : p) {
    for (int j = n + 1; j >= 1; --j) c[j] -= pole * c[j - 1];
    ++n;
  }
  IoflGains g;
  g.k3 = c[1];
  g.k2 = c[2];
  g.k1 = c[3];
  g.k0 = c[4];
  g.c1 = -(q[0] + q[1]);
  g.c0 = q[0] * q[1];
  return g;
}

std::string IoflGains::IsValid() const {
  std::ostringstream e;
  const double k[6] = {k0, k1, k2, k3, c0, c1};
  for (double v : k) {
    if (!std::isfinite(v)) {
      e << "IOFL gains must be finite";
      return e.str();
    }
  }
  // Routh-Hurwitz for s^4 + k3 s^3 + k2 s^2 + k1 s + k0 and s^2 + c1 s + c0.
  const bool quartic = k3 > 0 && k2 > 0 && k1 > 0 && k0 > 0 && k3 * k2 > k1 &&
                       k3 * k2 * k1 > k1 * k1 + k3 * k3 * k0;
  if (!quartic)
    e << "position gains (k0, k1, k2, k3) = (" << k0 << ", " << k1 << ", " << k2 << ", " << k3
      << ") do not give stable error dynamics (s^4 + k3 s^3 + k2 s^2 + k1 s + k0 is not Hurwitz)";
  if (!(c0 > 0 && c1 > 0)) {
    if (!e.str().empty()) e << "; ";
    e << "yaw gains (c0, c1) = (" << c0 << ", " << c1 << ") must both be positive";
  }
  return e.str();
}

std::string IoflOptions::IsValid() const {
  std::string s = gains.IsValid();
  auto add = [&s](const std::string& m) {
    if (m.empty()) return;
    if (!s.empty()) s += "; ";
    s += m;
  };
  if (!(min_thrust_fraction > 0 && min_thrust_fraction < 1))
    add("min_thrust_fraction must be in (0, 1), got " + std::to_string(min_thrust_fraction));
  if (!(max_tilt_rad > 0 && max_tilt_rad < 1.5))
    add("max_tilt_rad must be in (0, 1.5), got " + std::to_string(max_tilt_rad));
  add(fallback_gains.IsValid());
  return s;
}

IoflController::IoflController(const QuadParams& params, const IoflOptions& options)
    : params_(params),
      options_(options),
      mixer_(params),
      fallback_(params, options.fallback_gains),
      inertia_(params.Inertia()) {
  const std::string problem = options.IsValid();
  if (!problem.empty()) throw std::invalid_argument("IOFL options: " + problem);
  Reset(params.HoverThrust(), 0.0);
}

void IoflController::Reset(double thrust, double thrust_rate) {
  thrust_ = thrust;
  thrust_rate_ = thrust_rate;
}

namespace {
double WrapAngle(double a) { return std::remainder(a, 2.0 * M_PI); }
}  // namespace

ControlOutput IoflController::Step(const Measurement& x, const Reference& ref,
                                   const Vector4& previous_rotor_speed, double dt) {
  ControlOutput out;
  const double m = params_.mass_kg;
  const double omega_r = Mixer::NetRotorSpeed(previous_rotor_speed);
  const IoflGains& k = options_.gains;
  if (!ControlInputsFinite(x, ref)) {
    out.status = ControlStatus::kNonFinite;
    out.wrench = Vector4(params_.HoverThrust(), 0, 0, 0);
    Reset(params_.HoverThrust(), 0.0);
    out.saturated = mixer_.Allocate(out.wrench, &out.rotor_speed);
    return out;
  }
  const Eigen::Matrix3d& R = x.rotation;
  // ZYX angles straight from R: R(2,0) = -s_theta, R(2,1) = s_phi c_theta,
  // R(2,2) = c_phi c_theta, with c_theta >= 0 in the ZYX convention.
  const double cth = std::sqrt(R(0, 0) * R(0, 0) + R(1, 0) * R(1, 0));
  const double sth = -R(2, 0);
  const double inv_c = cth > 1e-12 ? 1.0 / cth : 0.0;
  const double sphi = R(2, 1) * inv_c, cphi = R(2, 2) * inv_c;
  const double tth = sth * inv_c;
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  const double T = thrust_, Td = thrust_rate_;
  const double cos_max = std::cos(options_.max_tilt_rad);
  bool singular = T < options_.min_thrust_fraction * params_.HoverThrust() ||
                  std::abs(cphi) < cos_max || cth < cos_max;
  double uT = 0.0;
  if (!singular) {
    const Eigen::Vector3d& om = x.angular_velocity;
    const double p = om.x(), q = om.y(), r = om.z();
    const Eigen::Vector3d wxe3(q, -p, 0.0);                       // omega x e3
    const Eigen::Vector3d wxwxe3 = om.cross(wxe3);                // omega x (omega x e3)
    const Eigen::Vector3d z_b = R.col(2);
    Eigen::Vector3d acc = (T / m) * z_b;
    acc.z() -= params_.gravity;
    const Eigen::Vector3d Rwxe3 = R * wxe3;
    const Eigen::Vector3d jerk = (Td * z_b + T * Rwxe3) / m;
    const Eigen::Vector3d b_r = (2.0 * Td * Rwxe3 + T * (R * wxwxe3)) / m;
    const Eigen::Vector3d s = ref.snap + k.k3 * (ref.jerk - jerk) +
                              k.k2 * (ref.acceleration - acc) +
                              k.k1 * (ref.velocity - x.velocity) +
                              k.k0 * (ref.position - x.position);
    const double phid = p + sphi * tth * q + cphi * tth * r;
    const double thd = cphi * q - sphi * r;
    const double psid = (sphi * q + cphi * r) / cth;
    const double b_psi = phid * thd / cth + psid * thd * tth;
    const double u_psi = ref.yaw_acceleration + k.c1 * (ref.yaw_rate - psid) +
                         k.c0 * WrapAngle(ref.yaw - yaw);
    // Delta^-1 in closed form (body frame).
    const Eigen::Vector3d w = m * (R.transpose() * (s - b_r));
    uT = w.z();
    const double qd = w.x() / T;
    const double pd = -w.y() / T;
    const double rd = ((u_psi - b_psi) * cth - sphi * qd) / cphi;
    const Eigen::Vector3d omega_dot(pd, qd, rd);
    Eigen::Vector3d h = inertia_.cwiseProduct(om);
    h.z() += params_.rotor_inertia * omega_r;
    const Eigen::Vector3d tau = inertia_.cwiseProduct(omega_dot) + om.cross(h);
    // The thrust to hold over the step: the mean of T + T_dot t + u_T t^2 / 2.
    const double thrust_mean = T + 0.5 * Td * dt + uT * dt * dt / 6.0;
    out.wrench = Vector4(thrust_mean, tau.x(), tau.y(), tau.z());
    singular = !out.wrench.allFinite() || !std::isfinite(uT);
  }
  if (singular) {
    out.status = ControlStatus::kNearSingular;
    out.wrench = fallback_.Wrench(x, ref, omega_r);
    // Resume IOFL from the thrust the fallback commands.
    Reset(std::max(out.wrench[0], 0.0), 0.0);
  } else {
    thrust_ = T + Td * dt + 0.5 * uT * dt * dt;
    thrust_rate_ = Td + uT * dt;
    // The thrust chain cannot leave what the rotors can give (anti-windup).
    const double t_max = params_.MaxThrust();
    if (thrust_ > t_max) {
      thrust_ = t_max;
      thrust_rate_ = std::min(thrust_rate_, 0.0);
    } else if (thrust_ < 0.0) {
      thrust_ = 0.0;
      thrust_rate_ = std::max(thrust_rate_, 0.0);
    }
  }
  out.saturated = mixer_.Allocate(out.wrench, &out.rotor_speed);
  return out;
}

}  // namespace dcdc
