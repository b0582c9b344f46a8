// The geometric SE(3) controller, the shared control definitions and the
// flat-output initial state (dcdc/control.hpp).
#include <cmath>
#include <sstream>

#include "dcdc/control.hpp"

namespace dcdc {

const char* ControlStatusName(ControlStatus status) {
  switch (status) {
    case ControlStatus::kOk: return "ok";
    case ControlStatus::kNearSingular: return "near_singular";
    case ControlStatus::kNonFinite: return "non_finite";
  }
  return "unknown";
}

std::string Se3Gains::IsValid() const {
  std::ostringstream e;
  if (!(std::isfinite(kx) && kx > 0)) e << "kx must be positive, got " << kx << "; ";
  if (!(std::isfinite(kv) && kv > 0)) e << "kv must be positive, got " << kv << "; ";
  for (int i = 0; i < 3; ++i) {
    if (!(std::isfinite(kR[i]) && kR[i] > 0)) e << "kR[" << i << "] must be positive, got " << kR[i] << "; ";
    if (!(std::isfinite(kOmega[i]) && kOmega[i] > 0))
      e << "kOmega[" << i << "] must be positive, got " << kOmega[i] << "; ";
  }
  std::string s = e.str();
  if (s.size() >= 2) s.resize(s.size() - 2);
  return s;
}

Se3Controller::Se3Controller(const QuadParams& params, const Se3Gains& gains)
    : params_(params), gains_(gains), mixer_(params), inertia_(params.Inertia()) {
  const std::string problem = gains.IsValid();
  if (!problem.empty()) throw std::invalid_argument("SE(3) gains: " + problem);
}

Vector4 Se3Controller::Wrench(const Measurement& x, const Reference& ref,
                              double net_rotor_speed) const {
  const double m = params_.mass_kg;
  const Eigen::Matrix3d& R = x.rotation;
  Eigen::Vector3d F = -gains_.kx * (x.position - ref.position) -
                      gains_.kv * (x.velocity - ref.velocity) + m * ref.acceleration;
  F.z() += m * params_.gravity;
  const double thrust = std::max(0.0, F.dot(R.col(2)));
  const double norm = F.norm();
  const Eigen::Vector3d b3d = norm > 1e-9 ? Eigen::Vector3d(F / norm) : Eigen::Vector3d::UnitZ();
  Eigen::Vector3d b1c(std::cos(ref.yaw), std::sin(ref.yaw), 0.0);
  Eigen::Vector3d b2d = b3d.cross(b1c);
  if (b2d.norm() < 1e-6) {  // thrust direction along the heading: any b1 will do
    b1c = Eigen::Vector3d(-std::sin(ref.yaw), std::cos(ref.yaw), 0.0);
    b2d = b3d.cross(b1c);
  }
  b2d.normalize();
  Eigen::Matrix3d Rd;
  Rd.col(0) = b2d.cross(b3d);
  Rd.col(1) = b2d;
  Rd.col(2) = b3d;
  const Eigen::Matrix3d E = Rd.transpose() * R - R.transpose() * Rd;
  const Eigen::Vector3d eR = 0.5 * Eigen::Vector3d(E(2, 1), E(0, 2), E(1, 0));
  const Eigen::Vector3d& om = x.angular_velocity;
  Eigen::Vector3d h = inertia_.cwiseProduct(om);
  h.z() += params_.rotor_inertia * net_rotor_speed;
  const Eigen::Vector3d tau =
      -gains_.kR.cwiseProduct(eR) - gains_.kOmega.cwiseProduct(om) + om.cross(h);
  return Vector4(thrust, tau.x(), tau.y(), tau.z());
}

namespace {
bool Finite(const Measurement& x, const Reference& r) {
  return x.position.allFinite() && x.velocity.allFinite() && x.rotation.allFinite() &&
         x.angular_velocity.allFinite() && r.position.allFinite() && r.velocity.allFinite() &&
         r.acceleration.allFinite() && r.jerk.allFinite() && r.snap.allFinite() &&
         std::isfinite(r.yaw) && std::isfinite(r.yaw_rate) && std::isfinite(r.yaw_acceleration);
}
}  // namespace

bool ControlInputsFinite(const Measurement& x, const Reference& r) { return Finite(x, r); }

ControlOutput Se3Controller::Compute(const Measurement& x, const Reference& ref,
                                     const Vector4& previous_rotor_speed) const {
  ControlOutput out;
  if (!Finite(x, ref)) {
    out.status = ControlStatus::kNonFinite;
    out.wrench = Vector4(params_.HoverThrust(), 0, 0, 0);
  } else {
    out.wrench = Wrench(x, ref, Mixer::NetRotorSpeed(previous_rotor_speed));
  }
  out.saturated = mixer_.Allocate(out.wrench, &out.rotor_speed);
  return out;
}

FlatState FlatStateOf(const QuadParams& params, const Reference& ref) {
  const double m = params.mass_kg;
  Eigen::Vector3d f = m * ref.acceleration;
  f.z() += m * params.gravity;
  FlatState out;
  out.thrust = f.norm();
  const Eigen::Vector3d b3 = out.thrust > 1e-9 ? Eigen::Vector3d(f / out.thrust)
                                               : Eigen::Vector3d::UnitZ();
  // ZYX angles with R e3 = b3 and yaw psi_d: Rz(-psi) b3 = (c_phi s_theta, -s_phi, c_phi c_theta).
  const double cy = std::cos(ref.yaw), sy = std::sin(ref.yaw);
  const Eigen::Vector3d c(cy * b3.x() + sy * b3.y(), -sy * b3.x() + cy * b3.y(), b3.z());
  const double roll = std::atan2(-c.y(), std::sqrt(c.x() * c.x() + c.z() * c.z()));
  const double pitch = std::atan2(c.x(), c.z());
  const Eigen::Matrix3d R = RotationZYX(roll, pitch, ref.yaw);
  out.thrust_rate = m * b3.dot(ref.jerk);
  Eigen::Vector3d p_q(0, 0, 0);
  if (out.thrust > 1e-9) {
    const Eigen::Vector3d h = R.transpose() * ((m * ref.jerk - out.thrust_rate * b3) / out.thrust);
    p_q = Eigen::Vector3d(-h.y(), h.x(), 0.0);
  }
  const double cr = std::cos(roll), sr = std::sin(roll), cp = std::cos(pitch);
  p_q.z() = (ref.yaw_rate * cp - sr * p_q.y()) / cr;
  out.state.position = ref.position;
  out.state.velocity = ref.velocity;
  out.state.attitude = Eigen::Quaterniond(R);
  out.state.angular_velocity = p_q;
  out.state.rotor_speed.setConstant(std::sqrt(out.thrust / (4.0 * params.thrust_factor)));
  return out;
}

}  // namespace dcdc
