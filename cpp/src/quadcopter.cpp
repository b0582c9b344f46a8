#include "dcdc/quadcopter.hpp"

#include <algorithm>
#include <cctype>
#include <sstream>
#include <stdexcept>

namespace dcdc {

RotorLayout ParseRotorLayout(const std::string& name) {
  std::string lower(name);
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (lower == "plus" || lower == "+") return RotorLayout::kPlus;
  if (lower == "x") return RotorLayout::kX;
  throw std::invalid_argument("rotor layout must be 'plus' or 'x', got '" + name + "'");
}

const char* RotorLayoutName(RotorLayout layout) {
  return layout == RotorLayout::kPlus ? "plus" : "x";
}

std::string QuadParams::IsValid() const {
  std::ostringstream e;
  auto positive = [&](const char* name, double v) {
    if (!(std::isfinite(v) && v > 0)) e << name << " must be positive and finite, got " << v << "; ";
  };
  positive("mass_kg", mass_kg);
  positive("gravity", gravity);
  positive("arm_m", arm_m);
  positive("ixx", ixx);
  positive("iyy", iyy);
  positive("izz", izz);
  positive("thrust_factor", thrust_factor);
  positive("drag_factor", drag_factor);
  if (!(std::isfinite(rotor_inertia) && rotor_inertia >= 0))
    e << "rotor_inertia must be >= 0, got " << rotor_inertia << "; ";
  if (!(std::isfinite(motor_time_constant_s) && motor_time_constant_s >= 0))
    e << "motor_time_constant_s must be >= 0, got " << motor_time_constant_s << "; ";
  if (!(std::isfinite(min_rotor_speed) && min_rotor_speed >= 0))
    e << "min_rotor_speed must be >= 0, got " << min_rotor_speed << "; ";
  if (!std::isfinite(max_rotor_speed)) e << "max_rotor_speed must be finite; ";
  if (max_rotor_speed <= 0 && !(std::isfinite(thrust_to_weight) && thrust_to_weight > 1))
    e << "thrust_to_weight must be > 1 (the vehicle must be able to hover), got "
      << thrust_to_weight << "; ";
  if (e.str().empty()) {
    if (MaxRotorSpeed() <= HoverRotorSpeed())
      e << "max_rotor_speed " << MaxRotorSpeed() << " rad/s is below the hover speed "
        << HoverRotorSpeed() << " rad/s; ";
    if (min_rotor_speed >= HoverRotorSpeed())
      e << "min_rotor_speed " << min_rotor_speed << " rad/s is not below the hover speed "
        << HoverRotorSpeed() << " rad/s; ";
  }
  if (std::isinf(ground_z)) e << "ground_z must be finite or NaN (no ground); ";
  for (int a = 0; a < 3; ++a) {
    if (!(std::isfinite(drag_linear[a]) && drag_linear[a] >= 0))
      e << "drag_linear[" << a << "] must be >= 0 N s/m, got " << drag_linear[a] << "; ";
    if (!(std::isfinite(drag_quadratic[a]) && drag_quadratic[a] >= 0))
      e << "drag_quadratic[" << a << "] must be >= 0 N s^2/m^2, got " << drag_quadratic[a] << "; ";
  }
  if (!(std::isfinite(angular_drag) && angular_drag >= 0))
    e << "angular_drag must be >= 0 N m s/rad, got " << angular_drag << "; ";
  std::string s = e.str();
  if (s.size() >= 2) s.resize(s.size() - 2);
  return s;
}

Eigen::Vector3d QuadParams::DragForce(const Eigen::Matrix3d& R, const Eigen::Vector3d& v,
                                      const Eigen::Vector3d& wind) const {
  const Eigen::Vector3d vb = R.transpose() * (v - wind);
  const Eigen::Vector3d fb =
      -(drag_linear.cwiseProduct(vb) + drag_quadratic.cwiseProduct(vb.cwiseAbs().cwiseProduct(vb)));
  return R * fb;
}

Mixer::Mixer(const QuadParams& p) {
  const double b = p.thrust_factor, k = p.drag_factor;
  if (p.layout == RotorLayout::kPlus) {
    const double lb = p.arm_m * b;
    forward_ << b, b, b, b,  //
        0, lb, 0, -lb,       //
        -lb, 0, lb, 0,       //
        -k, k, -k, k;
  } else {
    const double ab = p.arm_m / std::sqrt(2.0) * b;
    Eigen::Matrix4d h;
    h << 1, 1, 1, 1, -1, 1, 1, -1, -1, -1, 1, 1, -1, 1, -1, 1;
    forward_ = Vector4(b, ab, ab, k).asDiagonal() * h;
  }
  inverse_ = forward_.inverse();
  min_sq_ = p.min_rotor_speed * p.min_rotor_speed;
  max_sq_ = p.MaxRotorSpeed() * p.MaxRotorSpeed();
}

bool Mixer::Allocate(const Vector4& wrench, Vector4* speeds) const {
  const Vector4 s = inverse_ * wrench;
  bool saturated = false;
  for (int i = 0; i < 4; ++i) {
    double si = s[i];
    if (!(si >= min_sq_)) {  // also catches NaN
      si = min_sq_;
      saturated = true;
    } else if (si > max_sq_) {
      si = max_sq_;
      saturated = true;
    }
    (*speeds)[i] = std::sqrt(si);
  }
  return saturated;
}

Eigen::Vector3d EulerZYX(const Eigen::Matrix3d& R) {
  const double s = std::clamp(-R(2, 0), -1.0, 1.0);
  return {std::atan2(R(2, 1), R(2, 2)), std::asin(s), std::atan2(R(1, 0), R(0, 0))};
}

Eigen::Matrix3d RotationZYX(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

QuadModel::QuadModel(const QuadParams& params) : params_(params), mixer_(params) {
  const std::string problem = params.IsValid();
  if (!problem.empty()) throw std::invalid_argument("quadcopter parameters: " + problem);
  inertia_ = params.Inertia();
  inv_inertia_ = inertia_.cwiseInverse();
  has_drag_ = params.has_drag();
}

Vector4 QuadModel::WrenchOf(const Vector4& w, const Vector4& efficiency) const {
  return mixer_.Wrench(w.cwiseProduct(w).cwiseProduct(efficiency));
}

QuadState QuadModel::Hover(const Eigen::Vector3d& position, double yaw) const {
  QuadState s;
  s.position = position;
  s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  s.rotor_speed.setConstant(params_.HoverRotorSpeed());
  return s;
}

struct QuadModel::Deriv {
  Eigen::Vector3d dr, dv;
  Eigen::Vector4d dq;  // (w, x, y, z)
  Eigen::Vector3d dw;
  Vector4 drotor;
};

void QuadModel::Derivative(const QuadState& s, const Vector4& w, const Vector4& w_cmd,
                           const Eigen::Vector3d& force, const Vector4& eff, Deriv* d,
                           const Vector4* held_wrench, const Eigen::Vector3d& wind) const {
  // Without motor lag the rotor speeds, hence the wrench, are constant over the step.
  const Vector4 u = held_wrench ? *held_wrench : WrenchOf(w, eff);
  const Eigen::Quaterniond& q = s.attitude;
  // R e3, the body z axis in ENU, straight from the quaternion.
  const Eigen::Vector3d z_b(2 * (q.x() * q.z() + q.w() * q.y()), 2 * (q.y() * q.z() - q.w() * q.x()),
                            1 - 2 * (q.x() * q.x() + q.y() * q.y()));
  const double inv_m = 1.0 / params_.mass_kg;
  d->dr = s.velocity;
  d->dv = (u[0] * inv_m) * z_b + force * inv_m;
  d->dv.z() -= params_.gravity;
  const Eigen::Vector3d& om = s.angular_velocity;
  Eigen::Vector3d tau = u.tail<3>();
  if (has_drag_) {
    d->dv += inv_m * params_.DragForce(q.toRotationMatrix(), s.velocity, wind);
    tau -= params_.angular_drag * om;
  }
  d->dq = 0.5 * Eigen::Vector4d(-q.x() * om.x() - q.y() * om.y() - q.z() * om.z(),
                                q.w() * om.x() + q.y() * om.z() - q.z() * om.y(),
                                q.w() * om.y() + q.z() * om.x() - q.x() * om.z(),
                                q.w() * om.z() + q.x() * om.y() - q.y() * om.x());
  Eigen::Vector3d h = inertia_.cwiseProduct(om);
  h.z() += params_.rotor_inertia * Mixer::NetRotorSpeed(w);
  d->dw = inv_inertia_.cwiseProduct(tau - om.cross(h));
  if (params_.motor_time_constant_s > 0) {
    d->drotor = (w_cmd - w) / params_.motor_time_constant_s;
  } else {
    d->drotor.setZero();
  }
}

void QuadModel::Step(QuadState* state, const Vector4& rotor_cmd, double dt,
                     const Eigen::Vector3d& force_enu, const Vector4& rotor_efficiency,
                     const Eigen::Vector3d& wind_enu) const {
  QuadState& s = *state;
  const bool lag = params_.motor_time_constant_s > 0;
  if (!lag) s.rotor_speed = rotor_cmd;

  if (s.on_ground) {
    // Resting on the floor: lift off only when the thrust beats the weight.
    const Vector4 u = WrenchOf(lag ? s.rotor_speed : rotor_cmd, rotor_efficiency);
    const double up = u[0] * s.attitude.toRotationMatrix()(2, 2) + force_enu.z();
    if (up <= params_.mass_kg * params_.gravity * (1.0 + 1e-9)) {
      if (lag) {  // the motors still spin up or down
        const double a = std::exp(-dt / params_.motor_time_constant_s);
        s.rotor_speed = rotor_cmd + a * (s.rotor_speed - rotor_cmd);
      }
      return;
    }
    s.on_ground = false;
  }

  auto add = [](const QuadState& base, const Deriv& d, double h, QuadState* out) {
    out->position = base.position + h * d.dr;
    out->velocity = base.velocity + h * d.dv;
    out->attitude.coeffs() = base.attitude.coeffs() +
                             h * Eigen::Vector4d(d.dq[1], d.dq[2], d.dq[3], d.dq[0]);
    out->angular_velocity = base.angular_velocity + h * d.dw;
    out->rotor_speed = base.rotor_speed + h * d.drotor;
  };
  Deriv k1, k2, k3, k4;
  QuadState tmp = s;
  Vector4 held;
  const Vector4* u = nullptr;
  if (!lag) {
    held = WrenchOf(rotor_cmd, rotor_efficiency);
    u = &held;
  }
  Derivative(s, s.rotor_speed, rotor_cmd, force_enu, rotor_efficiency, &k1, u, wind_enu);
  add(s, k1, 0.5 * dt, &tmp);
  Derivative(tmp, tmp.rotor_speed, rotor_cmd, force_enu, rotor_efficiency, &k2, u, wind_enu);
  add(s, k2, 0.5 * dt, &tmp);
  Derivative(tmp, tmp.rotor_speed, rotor_cmd, force_enu, rotor_efficiency, &k3, u, wind_enu);
  add(s, k3, dt, &tmp);
  Derivative(tmp, tmp.rotor_speed, rotor_cmd, force_enu, rotor_efficiency, &k4, u, wind_enu);
  const double w6 = dt / 6.0;
  s.position += w6 * (k1.dr + 2 * k2.dr + 2 * k3.dr + k4.dr);
  s.velocity += w6 * (k1.dv + 2 * k2.dv + 2 * k3.dv + k4.dv);
  const Eigen::Vector4d dq = w6 * (k1.dq + 2 * k2.dq + 2 * k3.dq + k4.dq);
  s.attitude.coeffs() += Eigen::Vector4d(dq[1], dq[2], dq[3], dq[0]);
  s.attitude.normalize();
  s.angular_velocity += w6 * (k1.dw + 2 * k2.dw + 2 * k3.dw + k4.dw);
  if (lag) s.rotor_speed += w6 * (k1.drotor + 2 * k2.drotor + 2 * k3.drotor + k4.drotor);

  if (params_.has_ground() && s.position.z() <= params_.ground_z) {
    s.position.z() = params_.ground_z;
    s.velocity.setZero();
    s.angular_velocity.setZero();
    const double yaw = EulerZYX(s.attitude.toRotationMatrix()).z();
    s.attitude = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
    s.on_ground = true;
  }
}

}  // namespace dcdc
