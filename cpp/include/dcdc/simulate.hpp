// Closed-loop simulation of a whole team flying a plan, and a batched bank
// of independently commanded vehicles for the MAVLink harness
// (docs/simulator.md).
//
// Team simulation (Simulate). Every agent of the deformation is one
// quadcopter (quadcopter.hpp) under one controller (control.hpp). Time runs
// t_k = t0 + k dt, k = 0..K, dt = 1 / rate_hz, K = round(duration * rate_hz).
// At each t_k: the deformation's reference (position to snap) is evaluated
// once for all agents; each vehicle is measured (plus optional sensor
// noise), its controller computes rotor speeds held over [t_k, t_k+1], the
// metrics and the record are taken, then RK4 advances every vehicle by dt.
// vehicle_steps = K N. The vehicles run on dcdc::Threads() threads, a few
// thousand vehicle-steps at a time (threads.hpp); the metrics are taken in
// step and vehicle order, so the result is the same for any thread count.
//
// Metrics (what the certificate assumed, DESIGN.md §2):
//   max tracking error  max over t >= t0 + settle_s, vehicles, axes of
//                       |r_i - p_i| (per axis, m), against delta;
//   min actual distance min over all t and pairs of max_axis |r_i - r_j|
//                       (Chebyshev, m), against 2 epsilon; a sort-and-sweep
//                       broad phase on x keeps it O(N log N) per check.
// Lost vehicles drop out of both metrics from their loss time.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "dcdc/autopilot.hpp"
#include "dcdc/control.hpp"
#include "dcdc/deformation.hpp"
#include "dcdc/quadcopter.hpp"

namespace dcdc {

// The paper's controllers (control.hpp) and the autopilots of the vehicle
// profiles px4 and ardupilot (autopilot.hpp: position, velocity and
// acceleration references only, like a MAVLink setpoint).
enum class ControllerKind { kIofl, kSe3, kPx4, kArduPilot };
ControllerKind ParseControllerKind(const std::string& name);  // "iofl" | "se3" | "px4" | "ardupilot"
const char* ControllerKindName(ControllerKind kind);

enum class StartMode {
  // On the plan at t0: position, velocity, attitude, body rates, thrust and
  // thrust rate from the reference by differential flatness (FlatStateOf);
  // an autopilot's velocity integrators already carry the body's drag.
  kMatched,
  // At rest, level, at the formation's start positions, thrust m g.
  kRest,
};
StartMode ParseStartMode(const std::string& name);  // "matched" | "rest"

// Wind: force F = drag (w(t) - v) on each vehicle (and the body drag of
// QuadParams, if any, acts on v - w(t)), with
// w(t) = mean + gust (sin(2 pi t / period + phi_x), sin(... + phi_y),
//                     0.25 sin(... + phi_z)), phases random per vehicle
// (from the noise seed). gust_mps = 0 and mean = 0: no wind. A body with
// its own drag needs no extra term: drag_n_s_per_m = 0 lets the wind act
// through the body drag alone (the drag is not counted twice). On a
// drag-free body (Table I) the wind acts through drag_n_s_per_m only, and
// that term also drags the vehicle's own motion through the air (w = 0 and
// gust = 0 switch it off entirely).
struct WindOptions {
  Eigen::Vector3d mean_mps = Eigen::Vector3d::Zero();  // ENU m/s
  double gust_mps = 0.0;                               // gust amplitude, m/s
  double gust_period_s = 4.0;
  double drag_n_s_per_m = 0.1;                         // linear drag, N s/m
};

// The setpoint link: how the plan reaches the vehicles. rate_hz = 0 (the
// default) puts the plan on board: every physics step uses the reference
// at that instant, as the paper's controllers do. rate_hz > 0 streams it
// as a ground station does: at t0 + j / rate_hz each vehicle is sent the
// reference sample of that instant (position to snap) and receives it with
// probability 1 - loss_probability (independently per vehicle and update,
// the first sample always); between received samples it holds the last one
// (zero-order hold, like an autopilot holding its last setpoint). The
// tracking error is always measured against the plan itself.
struct SetpointLinkOptions {
  double rate_hz = 0.0;           // setpoint updates per second; 0: plan on board
  double loss_probability = 0.0;  // in [0, 1); > 0 needs rate_hz > 0
};

// Zero-mean Gaussian noise on what the controllers measure (truth is
// integrated without noise). Deterministic for a given seed.
struct NoiseOptions {
  double position_std_m = 0.0;
  double velocity_std_mps = 0.0;
  double attitude_std_rad = 0.0;  // a random small rotation, each axis
  double rate_std_radps = 0.0;
  std::uint64_t seed = 0;
};

// Rotor `rotor` (1..4, quadcopter.hpp numbering) of agent index `vehicle`
// produces `efficiency` times its thrust and torque from time_s on.
struct RotorFailure {
  int vehicle = 0;
  int rotor = 1;
  double time_s = 0.0;
  double efficiency = 0.0;
};

// Agent index `vehicle` is lost at time_s: its rotors stop, it falls, and
// it leaves the metrics.
struct LostVehicle {
  int vehicle = 0;
  double time_s = 0.0;
};

struct SimulationOptions {
  ControllerKind controller = ControllerKind::kIofl;
  double rate_hz = 1000.0;        // physics and control rate
  double record_rate_hz = 50.0;   // recorded samples per second; <= 0: none
  double duration_s = 0.0;        // <= 0: the whole plan (tf - t0)
  StartMode start = StartMode::kMatched;
  double settle_s = 5.0;          // tracking error counts from t0 + settle_s
  double delta_m = 0.5;           // tracking assumption, per axis
  double epsilon_m = 0.3;         // vehicle box half-side
  double yaw_rad = 0.0;           // constant desired yaw of every vehicle
  // The certified stop (docs/mission.md, "The stop"): from stop_after_s (s
  // after t0; NaN: never) the reference is the plan on the stop's clock,
  //   tau(t) = t_s + T (x - (2.5 x^4 - 3 x^5 + x^6)),  x = (t - t_s) / T in [0, 1],
  // whose rate is 1 - (10 x^3 - 15 x^4 + 6 x^5): the same paths, slowing to
  // rest T / 2 of plan time later, then standing there. Its velocity to snap
  // are the plan's by the chain rule (Faa di Bruno) in tau's derivatives.
  double stop_after_s = std::numeric_limits<double>::quiet_NaN();
  double stop_duration_s = 0.0;   // T, s; the stop must come to rest within the plan
  int distance_check_every = 1;   // minimum-distance check every n steps
  double progress_interval_s = 1.0;  // simulated seconds between callbacks
  QuadParams quad;
  IoflOptions iofl;
  Se3Gains se3;
  Px4Params px4;              // controller kPx4
  ArduPilotParams ardupilot;  // controller kArduPilot
  WindOptions wind;
  NoiseOptions noise;
  SetpointLinkOptions link;  // lost setpoints are drawn from the noise seed
  std::vector<RotorFailure> rotor_failures;
  std::vector<LostVehicle> lost_vehicles;
  // Empty when valid; `num_agents` checks the failure/loss indices and
  // `plan_duration_s` the duration.
  std::string IsValid(int num_agents, double plan_duration_s) const;
};

// What one run produced. Recorded arrays are row-major (T, N, k) with
// T = times.size(), N agents in index (= id - 1) order.
struct SimulationResult {
  std::vector<double> times;             // (T,) s
  std::vector<double> position;          // (T, N, 3) ENU m, actual
  std::vector<double> desired_position;  // (T, N, 3) ENU m
  std::vector<double> velocity;          // (T, N, 3) ENU m/s
  std::vector<double> desired_velocity;  // (T, N, 3) ENU m/s
  std::vector<double> quaternion;        // (T, N, 4) w x y z, body -> ENU
  std::vector<double> euler;             // (T, N, 3) roll, pitch, yaw rad (ZYX)
  std::vector<double> angular_velocity;  // (T, N, 3) body rad/s
  std::vector<double> thrust;            // (T, N) N, produced by the rotors
  std::vector<double> rotor_speed;       // (T, N, 4) rad/s
  std::vector<std::uint8_t> saturated;   // (T, N) 1 when a rotor was clipped
  std::vector<std::uint8_t> status;      // (T, N) ControlStatus
  std::vector<double> min_distance;      // (T,) m, Chebyshev, at that instant

  int num_agents = 0;
  long long steps = 0;          // K
  long long vehicle_steps = 0;  // K N
  double seconds = 0.0;         // wall-clock time of the loop
  bool completed = true;        // false when the progress callback stopped it
  double end_time_s = 0.0;

  double max_tracking_error_m = 0.0;  // after settle_s, per axis
  int max_tracking_error_agent = -1;  // index
  double max_tracking_error_time_s = 0.0;
  std::vector<double> agent_max_tracking_error_m;  // (N,)
  double min_actual_distance_m = std::numeric_limits<double>::infinity();
  int min_distance_pair[2] = {-1, -1};  // indices
  double min_distance_time_s = 0.0;
  long long saturated_steps = 0;     // vehicle-steps with a clipped rotor
  int saturated_vehicles = 0;        // vehicles that saturated at least once
  long long near_singular_steps = 0; // IOFL fallback vehicle-steps
  long long non_finite_steps = 0;
  double max_tilt_rad = 0.0;         // after settle_s
  // Autopilot controllers only: vehicle-steps whose tilt or thrust setpoint
  // was cut by the autopilot's limits (after settle_s), and the largest
  // tilt setpoint (rad).
  long long tilt_limited_steps = 0;
  double max_tilt_setpoint_rad = 0.0;
  double max_rotor_speed = 0.0;      // rad/s, over the run
  bool tracking_within_delta = false;     // max_tracking_error_m <= delta
  bool distance_above_2epsilon = false;   // min_actual_distance_m > 2 epsilon
  // When each assumption first broke (what failed first): the first time
  // after settle_s a vehicle was more than delta off on an axis, and the
  // first checked time two vehicles were within 2 epsilon (Chebyshev). NaN
  // and -1 when it never broke.
  double first_delta_exceeded_time_s = std::numeric_limits<double>::quiet_NaN();
  int first_delta_exceeded_agent = -1;  // index
  double first_separation_broken_time_s = std::numeric_limits<double>::quiet_NaN();
  int first_separation_broken_pair[2] = {-1, -1};  // indices
  // Setpoint link (link.rate_hz > 0): updates sent (vehicles x instants,
  // the first excluded) and of those lost.
  long long setpoint_updates = 0;
  long long setpoint_updates_lost = 0;
};

// Called about every progress_interval_s of simulated time with (t, t_end);
// return false to stop the run early (result.completed = false).
using SimulationProgress = std::function<bool(double, double)>;

// Flies `params` of `deformation` in closed loop. Throws
// std::invalid_argument for invalid options (message from IsValid).
SimulationResult Simulate(const Deformation& deformation, const Eigen::VectorXd& params,
                          const SimulationOptions& options,
                          const SimulationProgress& progress = nullptr);

// Minimum Chebyshev distance between the columns of `points` (3 x N)
// whose `active` flag is set, by sort-and-sweep on x. `order` is a
// persistent index permutation (insertion-sorted in place, so nearly sorted
// inputs cost O(N)); resized when needed. Returns +inf for fewer than two
// points and the pair in *i, *j.
double MinChebyshevDistance(const Eigen::Matrix3Xd& points, const std::vector<std::uint8_t>& active,
                            std::vector<int>* order, int* i, int* j);

// ---------------------------------------------------------------------------
// VehicleBank: N independent vehicles under the SE(3) controller or an
// autopilot (controller kPx4 / kArduPilot), commanded
// by position / velocity / acceleration / yaw setpoints (what MAVLink
// SET_POSITION_TARGET_LOCAL_NED carries), for the SITL harness. Vehicles
// start at rest, disarmed, on the ground (z = ground_z). Disarmed vehicles
// have their rotors stopped: they fall and rest on the ground. All arrays
// ENU, SI units; vehicle index 0..N-1.
struct VehicleBankOptions {
  double rate_hz = 500.0;  // physics and control rate
  QuadParams quad = [] {
    QuadParams p;
    p.ground_z = 0.0;
    return p;
  }();
  Se3Gains gains;
  ControllerKind controller = ControllerKind::kSe3;  // se3 | px4 | ardupilot
  Px4Params px4;
  ArduPilotParams ardupilot;
  std::string IsValid() const;
};

// What VehicleBank::Track measured, per vehicle of the bank: the largest
// tracking error over the counted ticks (Chebyshev, m: the largest per-axis
// distance between position and the tick's setpoint position, as the
// bridge measures it, docs/mavlink.md) and the first tick it was reached
// (-1: no tick counted; a NaN error, a diverged vehicle, is kept from the
// first tick it appears), the largest tilt of the autopilot's attitude
// setpoint (rad) and the counted ticks with that tilt at or above the
// limit given.
struct TrackResult {
  Eigen::VectorXd max_error_m;
  Eigen::VectorXi max_tick;
  Eigen::VectorXd tilt_max_rad;
  Eigen::VectorXi limited_ticks;
  long long steps = 0;  // physics steps taken (per vehicle)
};

// Setpoint ticks for VehicleBank::Track: `ticks` ticks of `rows` setpoints,
// tick k's row r at row k * rows + r of each (ticks * rows, 3) matrix, ENU.
// Vehicle i of the bank follows row i % rows (a bank of many copies of one
// team). `counted` (ticks) marks the ticks whose error is measured.
struct SetpointTicks {
  using Rows = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
  int ticks = 0;
  int rows = 0;
  Rows position, velocity, acceleration;
  std::vector<std::uint8_t> counted;
  double dt_s = 0.02;          // one tick, s (50 Hz: the bridge's rate)
  double tilt_limit_rad = 0.0;  // ticks at or above this tilt setpoint are counted as limited
  std::string IsValid(int bank_size) const;
};

class VehicleBank {
 public:
  VehicleBank(int n, const VehicleBankOptions& options);  // throws std::invalid_argument
  int size() const { return static_cast<int>(state_.size()); }
  double time_s() const { return static_cast<double>(steps_) * dt_; }
  double dt() const { return dt_; }
  const QuadModel& model() const { return model_; }

  // Puts vehicle i at rest at `position_enu` (z below the ground is raised
  // to it; above the ground the vehicle starts at rest in the air),
  // disarmed, level, yaw 0, rotors stopped, healthy rotors; the setpoint
  // becomes that position.
  void SetSpawn(int i, const Eigen::Vector3d& position_enu);
  // Arming starts the controller; disarming stops the rotors at once.
  void SetArmed(int i, bool armed);
  // Vehicle i's estimator error draws from stream `stream` of the profile's
  // EST_SEED (by default stream i; px4 with EST_* noise only, else a no-op).
  void SeedEstimator(int i, std::uint64_t stream);
  // Setpoint of vehicle i. NaN components: position -> hold (no position
  // error on that axis); velocity, acceleration -> 0 feed-forward;
  // yaw -> keep the current yaw.
  void SetSetpoint(int i, const Eigen::Vector3d& position, const Eigen::Vector3d& velocity,
                   const Eigen::Vector3d& acceleration, double yaw);
  // Rotor 1..4 of vehicle i keeps `efficiency` of its thrust (0 = failed).
  void FailRotor(int i, int rotor, double efficiency = 0.0);
  // Advances every vehicle by whole physics steps: floor((duration_s +
  // carried remainder) / dt); the fraction left over is carried to the next
  // call so time never drifts. Returns the number of steps taken. The
  // vehicles step in parallel on dcdc::Threads() threads (threads.hpp),
  // each on one thread, so the result does not depend on the count.
  long long Step(double duration_s);
  // Flies the setpoint ticks as the bridge sends them: at each tick k, the
  // error of every vehicle against its row of tick k (if counted), then
  // tick k's setpoint (yaw kept as last set), then Step(dt_s). The same
  // flight, bit for bit, as SetSetpoint and Step tick by tick from Python,
  // without a round trip per tick; the vehicles fly in parallel, each on
  // one thread. Throws std::invalid_argument for ticks that do not fit.
  TrackResult Track(const SetpointTicks& ticks);

  const QuadState& state(int i) const { return state_.at(i); }
  bool armed(int i) const { return armed_.at(i) != 0; }
  bool saturated(int i) const { return saturated_.at(i) != 0; }
  // Tilt of the autopilot's attitude setpoint, rad (0 under SE(3)).
  double tilt_setpoint(int i) const { return tilt_setpoint_.at(i); }
  // e_p of vehicle i's estimator error (m, ENU): its autopilot flies on
  // position + e_p (zero without the px4 estimator model, autopilot.hpp).
  Eigen::Vector3d position_estimate_error(int i) const;
  // Thrust the rotors produce now, N.
  double thrust(int i) const;

 private:
  void Check(int i) const;

  // Vehicle i's `steps` physics steps under its held setpoint (Step).
  void StepVehicle(int i, long long steps);

  VehicleBankOptions options_;
  QuadModel model_;
  Se3Controller controller_;
  std::vector<Autopilot> autopilot_;  // one per vehicle with an autopilot controller
  double dt_;
  long long steps_ = 0;
  double remainder_s_ = 0.0;
  std::vector<QuadState> state_;
  std::vector<Reference> setpoint_;
  std::vector<Eigen::Vector3d> setpoint_position_raw_;  // with NaNs as given
  std::vector<double> setpoint_yaw_raw_;
  std::vector<Vector4> efficiency_;
  std::vector<Vector4> rotor_cmd_;
  std::vector<std::uint8_t> armed_, saturated_;
  std::vector<double> tilt_setpoint_;
};

}  // namespace dcdc
