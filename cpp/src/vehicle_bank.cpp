// The batched vehicle bank for the MAVLink harness (dcdc/simulate.hpp).
#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "dcdc/simulate.hpp"

#include "parallel.hpp"

namespace dcdc {

std::string VehicleBankOptions::IsValid() const {
  std::ostringstream e;
  if (!(std::isfinite(rate_hz) && rate_hz >= 10 && rate_hz <= 1e6))
    e << "rate_hz must be in [10, 1e6], got " << rate_hz;
  const std::string q = quad.IsValid();
  if (!q.empty()) e << (e.tellp() > 0 ? "; " : "") << "quadcopter: " << q;
  const std::string g = gains.IsValid();
  if (!g.empty()) e << (e.tellp() > 0 ? "; " : "") << "gains: " << g;
  if (controller == ControllerKind::kIofl)
    e << (e.tellp() > 0 ? "; " : "") << "controller must be se3, px4 or ardupilot (iofl needs a plan's snap)";
  const std::string a = controller == ControllerKind::kPx4         ? px4.IsValid()
                        : controller == ControllerKind::kArduPilot ? ardupilot.IsValid()
                                                                   : std::string();
  if (!a.empty()) e << (e.tellp() > 0 ? "; " : "") << ControllerKindName(controller) << ": " << a;
  return e.str();
}

namespace {
VehicleBankOptions Checked(int n, const VehicleBankOptions& options) {
  if (n < 0) throw std::invalid_argument("vehicle bank: n must be >= 0, got " + std::to_string(n));
  const std::string problem = options.IsValid();
  if (!problem.empty()) throw std::invalid_argument("vehicle bank: " + problem);
  return options;
}
}  // namespace

VehicleBank::VehicleBank(int n, const VehicleBankOptions& options)
    : options_(Checked(n, options)),
      model_(options_.quad),
      controller_(options_.quad, options_.gains),
      dt_(1.0 / options_.rate_hz),
      state_(n),
      setpoint_(n),
      setpoint_position_raw_(n, Eigen::Vector3d::Zero()),
      setpoint_yaw_raw_(n, 0.0),
      efficiency_(n, Vector4::Ones()),
      rotor_cmd_(n, Vector4::Zero()),
      armed_(n, 0),
      saturated_(n, 0),
      tilt_setpoint_(n, 0.0) {
  if (options_.controller == ControllerKind::kPx4 || options_.controller == ControllerKind::kArduPilot) {
    const AutopilotKind kind =
        options_.controller == ControllerKind::kPx4 ? AutopilotKind::kPx4 : AutopilotKind::kArduPilot;
    autopilot_.assign(n, Autopilot(kind, options_.quad, options_.px4, options_.ardupilot));
    for (int i = 0; i < n; ++i) autopilot_[i].SeedEstimator(i);  // one stream per vehicle
  }
  for (int i = 0; i < n; ++i) SetSpawn(i, Eigen::Vector3d::Zero());
}

void VehicleBank::Check(int i) const {
  if (i < 0 || i >= size())
    throw std::out_of_range("vehicle index " + std::to_string(i) + " is not in 0.." +
                            std::to_string(size() - 1));
}

void VehicleBank::SetSpawn(int i, const Eigen::Vector3d& position_enu) {
  Check(i);
  if (!position_enu.allFinite()) throw std::invalid_argument("spawn position must be finite");
  QuadState s;
  s.position = position_enu;
  const QuadParams& p = model_.params();
  if (p.has_ground() && s.position.z() <= p.ground_z) {
    s.position.z() = p.ground_z;
    s.on_ground = true;
  }
  state_[i] = s;
  armed_[i] = 0;
  saturated_[i] = 0;
  efficiency_[i].setOnes();
  rotor_cmd_[i].setZero();
  setpoint_[i] = Reference();
  setpoint_[i].position = s.position;
  setpoint_position_raw_[i] = s.position;
  setpoint_yaw_raw_[i] = 0.0;
  if (!autopilot_.empty()) autopilot_[i].Reset(s.velocity);
}

void VehicleBank::SeedEstimator(int i, std::uint64_t stream) {
  Check(i);
  if (!autopilot_.empty()) autopilot_[i].SeedEstimator(stream);
}

Eigen::Vector3d VehicleBank::position_estimate_error(int i) const {
  Check(i);
  return autopilot_.empty() ? Eigen::Vector3d::Zero() : autopilot_[i].position_estimate_error();
}

void VehicleBank::SetArmed(int i, bool armed) {
  Check(i);
  if (armed && !armed_[i] && !autopilot_.empty()) autopilot_[i].Reset(state_[i].velocity);
  armed_[i] = armed ? 1 : 0;
  if (!armed) {
    rotor_cmd_[i].setZero();
    state_[i].rotor_speed.setZero();
    saturated_[i] = 0;
  }
}

void VehicleBank::SetSetpoint(int i, const Eigen::Vector3d& position, const Eigen::Vector3d& velocity,
                              const Eigen::Vector3d& acceleration, double yaw) {
  Check(i);
  if (position.array().isInf().any() || velocity.array().isInf().any() ||
      acceleration.array().isInf().any() || std::isinf(yaw))
    throw std::invalid_argument("setpoint of vehicle " + std::to_string(i) +
                                " is infinite (use NaN for 'not used')");
  Reference& r = setpoint_[i];
  setpoint_position_raw_[i] = position;
  setpoint_yaw_raw_[i] = yaw;
  for (int a = 0; a < 3; ++a) {
    r.velocity[a] = std::isnan(velocity[a]) ? 0.0 : velocity[a];
    r.acceleration[a] = std::isnan(acceleration[a]) ? 0.0 : acceleration[a];
  }
}

void VehicleBank::FailRotor(int i, int rotor, double efficiency) {
  Check(i);
  if (rotor < 1 || rotor > 4)
    throw std::invalid_argument("rotor must be 1..4, got " + std::to_string(rotor));
  if (!(efficiency >= 0 && efficiency <= 1))
    throw std::invalid_argument("rotor efficiency must be in [0, 1], got " + std::to_string(efficiency));
  efficiency_[i][rotor - 1] = efficiency;
}

double VehicleBank::thrust(int i) const {
  Check(i);
  return model_.WrenchOf(state_[i].rotor_speed, efficiency_[i])[0];
}

void VehicleBank::StepVehicle(int i, long long steps) {
  QuadState& s = state_[i];
  Measurement meas;
  for (long long k = 0; k < steps; ++k) {
    if (armed_[i]) {
      Reference& r = setpoint_[i];
      meas.position = s.position;
      meas.velocity = s.velocity;
      meas.rotation = s.attitude.toRotationMatrix();
      meas.angular_velocity = s.angular_velocity;
      // NaN position axes: hold where the vehicle is (no position error).
      for (int a = 0; a < 3; ++a) {
        const double p = setpoint_position_raw_[i][a];
        r.position[a] = std::isnan(p) ? s.position[a] : p;
      }
      const double yaw = setpoint_yaw_raw_[i];
      r.yaw = std::isnan(yaw) ? EulerZYX(meas.rotation).z() : yaw;
      ControlOutput out;
      if (autopilot_.empty()) {
        out = controller_.Compute(meas, r, rotor_cmd_[i]);
      } else {
        const AutopilotOutput a = autopilot_[i].Step(meas, r, dt_);
        out = a.control;
        tilt_setpoint_[i] = a.tilt_setpoint_rad;
      }
      rotor_cmd_[i] = out.rotor_speed;
      saturated_[i] = out.saturated ? 1 : 0;
    } else {
      rotor_cmd_[i].setZero();
    }
    model_.Step(&s, rotor_cmd_[i], dt_, Eigen::Vector3d::Zero(), efficiency_[i]);
  }
}

long long VehicleBank::Step(double duration_s) {
  if (!(std::isfinite(duration_s) && duration_s >= 0))
    throw std::invalid_argument("step duration must be >= 0 s, got " + std::to_string(duration_s));
  const double total = duration_s + remainder_s_;
  const long long steps = static_cast<long long>(std::floor(total / dt_ + 1e-9));
  remainder_s_ = std::max(0.0, total - static_cast<double>(steps) * dt_);
  // The vehicles are independent within one call (each holds its own
  // setpoint), so each flies all its steps on one thread: no barrier per
  // step, and the same arithmetic for any thread count.
  // A thread is worth waking for a few hundred vehicle-steps (~0.1 ms).
  constexpr long long kStepsPerThread = 256;
  if (steps > 0)
    internal::ParallelFor(size(), [&](long long v) { StepVehicle(static_cast<int>(v), steps); },
                          std::max<long long>(1, kStepsPerThread / steps));
  steps_ += steps;
  return steps;
}

std::string SetpointTicks::IsValid(int bank_size) const {
  std::ostringstream e;
  if (ticks < 0 || rows < 1) e << "ticks must be >= 0 and rows >= 1, got " << ticks << " and " << rows;
  else if (bank_size % rows != 0)
    e << "the bank's " << bank_size << " vehicles are not copies of " << rows << " setpoint rows";
  else if (position.rows() != static_cast<Eigen::Index>(ticks) * rows || velocity.rows() != position.rows() ||
           acceleration.rows() != position.rows())
    e << "position, velocity and acceleration must have " << ticks << " x " << rows << " rows, got "
      << position.rows() << ", " << velocity.rows() << " and " << acceleration.rows();
  else if (counted.size() != static_cast<std::size_t>(ticks))
    e << "counted must have one flag per tick (" << ticks << "), got " << counted.size();
  else if (!(std::isfinite(dt_s) && dt_s > 0)) e << "the tick must be > 0 s, got " << dt_s;
  else if (!position.allFinite() || !velocity.allFinite() || !acceleration.allFinite())
    e << "setpoints must be finite";
  return e.str();
}

TrackResult VehicleBank::Track(const SetpointTicks& t) {
  const std::string problem = t.IsValid(size());
  if (!problem.empty()) throw std::invalid_argument("vehicle bank track: " + problem);
  // The physics steps of each tick, as Step would take them one call at a time.
  std::vector<long long> steps(t.ticks);
  for (int k = 0; k < t.ticks; ++k) {
    const double total = t.dt_s + remainder_s_;
    steps[k] = static_cast<long long>(std::floor(total / dt_ + 1e-9));
    remainder_s_ = std::max(0.0, total - static_cast<double>(steps[k]) * dt_);
  }
  const int n = size();
  TrackResult out;
  out.max_error_m = Eigen::VectorXd::Zero(n);
  out.max_tick = Eigen::VectorXi::Constant(n, -1);
  out.tilt_max_rad = Eigen::VectorXd::Zero(n);
  out.limited_ticks = Eigen::VectorXi::Zero(n);
  for (long long s : steps) out.steps += s;
  const auto fly = [&](long long v) {
    const int i = static_cast<int>(v);
    const Eigen::Index row = i % t.rows;
    double worst = 0.0, tilt_max = 0.0;
    int worst_tick = -1, limited = 0;
    for (int k = 0; k < t.ticks; ++k) {
      const Eigen::Index r = static_cast<Eigen::Index>(k) * t.rows + row;
      if (t.counted[k]) {
        const double e = (state_[i].position - t.position.row(r).transpose()).cwiseAbs().maxCoeff();
        if (std::isnan(e)) {
          if (!std::isnan(worst)) worst = e, worst_tick = k;
        } else if (worst_tick < 0 || e > worst) {
          worst = e, worst_tick = k;
        }
        tilt_max = std::max(tilt_max, tilt_setpoint_[i]);
        if (tilt_setpoint_[i] >= t.tilt_limit_rad) ++limited;
      }
      setpoint_position_raw_[i] = t.position.row(r).transpose();
      setpoint_[i].velocity = t.velocity.row(r).transpose();
      setpoint_[i].acceleration = t.acceleration.row(r).transpose();
      StepVehicle(i, steps[k]);
    }
    out.max_error_m[i] = worst;
    out.max_tick[i] = worst_tick;
    out.tilt_max_rad[i] = tilt_max;
    out.limited_ticks[i] = limited;
  };
  // Each vehicle flies every tick; a thread is worth waking for a few
  // hundred vehicle-steps.
  constexpr long long kStepsPerThread = 256;
  internal::ParallelFor(n, fly, std::max<long long>(1, kStepsPerThread / std::max<long long>(1, out.steps)));
  steps_ += out.steps;
  return out;
}

}  // namespace dcdc
