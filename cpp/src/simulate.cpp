// The team simulation loop (dcdc/simulate.hpp).
#include "dcdc/simulate.hpp"

#include "dcdc/threads.hpp"
#include "parallel.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <memory>
#include <numeric>
#include <sstream>
#include <stdexcept>

namespace dcdc {

ControllerKind ParseControllerKind(const std::string& name) {
  if (name == "iofl") return ControllerKind::kIofl;
  if (name == "se3") return ControllerKind::kSe3;
  if (name == "px4") return ControllerKind::kPx4;
  if (name == "ardupilot") return ControllerKind::kArduPilot;
  throw std::invalid_argument("controller must be 'iofl', 'se3', 'px4' or 'ardupilot', got '" + name + "'");
}

const char* ControllerKindName(ControllerKind kind) {
  switch (kind) {
    case ControllerKind::kIofl: return "iofl";
    case ControllerKind::kSe3: return "se3";
    case ControllerKind::kPx4: return "px4";
    case ControllerKind::kArduPilot: return "ardupilot";
  }
  return "unknown";
}

StartMode ParseStartMode(const std::string& name) {
  if (name == "matched") return StartMode::kMatched;
  if (name == "rest") return StartMode::kRest;
  throw std::invalid_argument("start must be 'matched' or 'rest', got '" + name + "'");
}

std::string SimulationOptions::IsValid(int num_agents, double plan_duration_s) const {
  std::ostringstream e;
  auto sep = [&e]() -> std::ostringstream& {
    if (e.tellp() > 0) e << "; ";
    return e;
  };
  if (!(std::isfinite(rate_hz) && rate_hz >= 10 && rate_hz <= 1e6))
    sep() << "rate_hz must be in [10, 1e6], got " << rate_hz;
  if (!std::isfinite(record_rate_hz)) sep() << "record_rate_hz must be finite";
  else if (record_rate_hz > rate_hz)
    sep() << "record_rate_hz " << record_rate_hz << " exceeds rate_hz " << rate_hz;
  if (!std::isfinite(duration_s)) sep() << "duration_s must be finite, got " << duration_s;
  else if (duration_s > plan_duration_s * (1 + 1e-12))
    sep() << "duration_s " << duration_s << " is longer than the plan (" << plan_duration_s << " s)";
  if (!(std::isfinite(settle_s) && settle_s >= 0)) sep() << "settle_s must be >= 0, got " << settle_s;
  if (!(std::isfinite(delta_m) && delta_m >= 0)) sep() << "delta_m must be >= 0, got " << delta_m;
  if (!(std::isfinite(epsilon_m) && epsilon_m >= 0)) sep() << "epsilon_m must be >= 0, got " << epsilon_m;
  if (!std::isfinite(yaw_rad)) sep() << "yaw_rad must be finite";
  if (!std::isnan(stop_after_s)) {
    if (!(std::isfinite(stop_after_s) && stop_after_s >= 0))
      sep() << "stop_after_s must be >= 0 (or NaN: no stop), got " << stop_after_s;
    else if (!(std::isfinite(stop_duration_s) && stop_duration_s > 0))
      sep() << "stop_duration_s must be > 0, got " << stop_duration_s;
    else if (stop_after_s + 0.5 * stop_duration_s > plan_duration_s * (1 + 1e-12))
      sep() << "the stop from " << stop_after_s << " s comes to rest at " << stop_after_s + 0.5 * stop_duration_s
            << " s, after the plan's end (" << plan_duration_s << " s)";
  }
  if (distance_check_every < 1) sep() << "distance_check_every must be >= 1, got " << distance_check_every;
  if (!(std::isfinite(progress_interval_s) && progress_interval_s > 0))
    sep() << "progress_interval_s must be positive, got " << progress_interval_s;
  const std::string quad_problem = quad.IsValid();
  if (!quad_problem.empty()) sep() << "quadcopter: " << quad_problem;
  if (controller == ControllerKind::kIofl) {
    const std::string p = iofl.IsValid();
    if (!p.empty()) sep() << "iofl: " << p;
  } else if (controller == ControllerKind::kSe3) {
    const std::string p = se3.IsValid();
    if (!p.empty()) sep() << "se3: " << p;
  } else if (controller == ControllerKind::kPx4) {
    const std::string p = px4.IsValid();
    if (!p.empty()) sep() << "px4: " << p;
  } else {
    const std::string p = ardupilot.IsValid();
    if (!p.empty()) sep() << "ardupilot: " << p;
  }
  if (!(wind.mean_mps.allFinite() && std::isfinite(wind.gust_mps) && wind.gust_mps >= 0 &&
        std::isfinite(wind.gust_period_s) && wind.gust_period_s > 0 &&
        std::isfinite(wind.drag_n_s_per_m) && wind.drag_n_s_per_m >= 0))
    sep() << "wind: mean must be finite, gust_mps and drag_n_s_per_m >= 0, gust_period_s > 0";
  const double stds[4] = {noise.position_std_m, noise.velocity_std_mps, noise.attitude_std_rad,
                          noise.rate_std_radps};
  for (double s : stds)
    if (!(std::isfinite(s) && s >= 0)) {
      sep() << "noise standard deviations must be >= 0, got " << s;
      break;
    }
  if (!(std::isfinite(link.rate_hz) && link.rate_hz >= 0 && link.rate_hz <= rate_hz))
    sep() << "link.rate_hz must be in [0, rate_hz = " << rate_hz << "], got " << link.rate_hz;
  if (!(std::isfinite(link.loss_probability) && link.loss_probability >= 0 && link.loss_probability < 1))
    sep() << "link.loss_probability must be in [0, 1), got " << link.loss_probability;
  else if (link.loss_probability > 0 && !(link.rate_hz > 0))
    sep() << "link.loss_probability " << link.loss_probability
          << " needs a setpoint stream: link.rate_hz > 0 (0 puts the plan on board)";
  for (const RotorFailure& f : rotor_failures) {
    if (f.vehicle < 0 || f.vehicle >= num_agents)
      sep() << "rotor failure: vehicle index " << f.vehicle << " is not in 0.." << num_agents - 1;
    if (f.rotor < 1 || f.rotor > 4) sep() << "rotor failure: rotor " << f.rotor << " is not 1..4";
    if (!(std::isfinite(f.efficiency) && f.efficiency >= 0 && f.efficiency <= 1))
      sep() << "rotor failure: efficiency " << f.efficiency << " is not in [0, 1]";
    if (!std::isfinite(f.time_s)) sep() << "rotor failure: time_s must be finite";
  }
  for (const LostVehicle& l : lost_vehicles) {
    if (l.vehicle < 0 || l.vehicle >= num_agents)
      sep() << "lost vehicle: index " << l.vehicle << " is not in 0.." << num_agents - 1;
    if (!std::isfinite(l.time_s)) sep() << "lost vehicle: time_s must be finite";
  }
  return e.str();
}

double MinChebyshevDistance(const Eigen::Matrix3Xd& points, const std::vector<std::uint8_t>& active,
                            std::vector<int>* order, int* best_i, int* best_j) {
  const int n = static_cast<int>(points.cols());
  std::vector<int>& o = *order;
  if (static_cast<int>(o.size()) != n) {
    o.resize(n);
    std::iota(o.begin(), o.end(), 0);
  }
  // Insertion sort on x: the order barely changes between steps.
  for (int a = 1; a < n; ++a) {
    const int v = o[a];
    const double x = points(0, v);
    int b = a - 1;
    while (b >= 0 && points(0, o[b]) > x) {
      o[b + 1] = o[b];
      --b;
    }
    o[b + 1] = v;
  }
  double best = std::numeric_limits<double>::infinity();
  *best_i = *best_j = -1;
  for (int a = 0; a < n; ++a) {
    const int i = o[a];
    if (!active[i]) continue;
    for (int b = a + 1; b < n; ++b) {
      const int j = o[b];
      const double dx = points(0, j) - points(0, i);
      if (dx >= best) break;
      if (!active[j]) continue;
      const double d = std::max(dx, std::max(std::abs(points(1, j) - points(1, i)),
                                             std::abs(points(2, j) - points(2, i))));
      if (d < best) {
        best = d;
        *best_i = std::min(i, j);
        *best_j = std::max(i, j);
      }
    }
  }
  return best;
}

namespace {

// Per-vehicle noise source (only built when some noise is on).
struct NoiseSource {
  std::mt19937_64 engine;
  std::normal_distribution<double> normal{0.0, 1.0};
  Eigen::Vector3d Draw(double std) {
    return std * Eigen::Vector3d(normal(engine), normal(engine), normal(engine));
  }
};

void Push3(std::vector<double>& v, const Eigen::Vector3d& x) {
  v.push_back(x.x());
  v.push_back(x.y());
  v.push_back(x.z());
}

}  // namespace

SimulationResult Simulate(const Deformation& deformation, const Eigen::VectorXd& params,
                          const SimulationOptions& opt, const SimulationProgress& progress) {
  const int n = deformation.team().size();
  const double t0 = deformation.t0(), tf = deformation.tf();
  const std::string problem = opt.IsValid(n, tf - t0);
  if (!problem.empty()) throw std::invalid_argument("simulation options: " + problem);
  if (params.size() != deformation.num_parameters() || !params.allFinite()) {
    throw std::invalid_argument("simulation: the plan has " + std::to_string(params.size()) +
                                " parameters (finite values needed), the deformation needs " +
                                std::to_string(deformation.num_parameters()));
  }
  const QuadModel model(opt.quad);
  const QuadParams& qp = model.params();
  const double dt = 1.0 / opt.rate_hz;
  const double duration = opt.duration_s > 0 ? opt.duration_s : tf - t0;
  const long long K = std::max<long long>(1, std::llround(duration * opt.rate_hz));
  const bool use_iofl = opt.controller == ControllerKind::kIofl;
  const bool use_autopilot =
      opt.controller == ControllerKind::kPx4 || opt.controller == ControllerKind::kArduPilot;
  const int order = use_iofl ? 4 : 2;
  const bool lag = qp.motor_time_constant_s > 0;

  SimulationResult res;
  res.num_agents = n;
  res.agent_max_tracking_error_m.assign(n, 0.0);

  const NoiseOptions& nz = opt.noise;
  const bool noisy = nz.position_std_m > 0 || nz.velocity_std_mps > 0 ||
                     nz.attitude_std_rad > 0 || nz.rate_std_radps > 0;
  // Wind acts through drag_n_s_per_m and through the body's own drag, so
  // drag_n_s_per_m = 0 still blows a body that has drag.
  const bool windy = (opt.wind.drag_n_s_per_m > 0 || qp.has_drag()) &&
                     (opt.wind.gust_mps > 0 || opt.wind.mean_mps.squaredNorm() > 0);
  std::vector<NoiseSource> noise;
  std::vector<Eigen::Vector3d> gust_phase;
  if (noisy || windy) {
    noise.resize(n);
    for (int i = 0; i < n; ++i) {
      std::seed_seq seq{static_cast<std::uint64_t>(nz.seed), static_cast<std::uint64_t>(i)};
      noise[i].engine.seed(seq);
    }
    if (windy) {
      gust_phase.resize(n);
      std::uniform_real_distribution<double> phase(0.0, 2.0 * M_PI);
      for (int i = 0; i < n; ++i)
        gust_phase[i] = {phase(noise[i].engine), phase(noise[i].engine), phase(noise[i].engine)};
    }
  }
  // The wind at t for vehicle i (ENU m/s), and the external force it and
  // the wind drag put on a vehicle at velocity v (the body drag apart).
  auto wind_at = [&](int i, double t) -> Eigen::Vector3d {
    if (!windy) return Eigen::Vector3d::Zero();
    const double w = 2.0 * M_PI * t / opt.wind.gust_period_s;
    const Eigen::Vector3d& ph = gust_phase[i];
    return opt.wind.mean_mps + opt.wind.gust_mps * Eigen::Vector3d(std::sin(w + ph.x()), std::sin(w + ph.y()),
                                                                   0.25 * std::sin(w + ph.z()));
  };
  auto wind_force = [&](const Eigen::Vector3d& wind, const Eigen::Vector3d& v) -> Eigen::Vector3d {
    return windy ? Eigen::Vector3d(opt.wind.drag_n_s_per_m * (wind - v)) : Eigen::Vector3d::Zero();
  };

  // Initial state from the reference at t0.
  std::vector<Eigen::Matrix3Xd> ref;
  deformation.Evaluate(params, t0, std::max(order, 3), &ref);
  std::vector<QuadState> st(n);
  std::vector<IoflController> iofl;
  const Se3Controller se3(qp, opt.se3);
  if (use_iofl) iofl.assign(n, IoflController(qp, opt.iofl));
  std::vector<Autopilot> autopilot;
  if (use_autopilot)
    autopilot.assign(n, Autopilot(opt.controller == ControllerKind::kPx4 ? AutopilotKind::kPx4
                                                                         : AutopilotKind::kArduPilot,
                                  qp, opt.px4, opt.ardupilot));
  for (int i = 0; i < n; ++i) {
    Reference r;
    r.position = ref[0].col(i);
    r.yaw = opt.yaw_rad;
    if (opt.start == StartMode::kMatched) {
      r.velocity = ref[1].col(i);
      r.acceleration = ref[2].col(i);
      r.jerk = ref[3].col(i);
      const FlatState f = FlatStateOf(qp, r);
      st[i] = f.state;
      if (use_iofl) iofl[i].Reset(f.thrust, f.thrust_rate);
    } else {
      st[i] = model.Hover(r.position, opt.yaw_rad);
      if (use_iofl) iofl[i].Reset(qp.HoverThrust(), 0.0);
    }
    if (use_autopilot) {
      autopilot[i].Reset(st[i].velocity);
      autopilot[i].SeedEstimator(i);  // one stream per vehicle
      // Matched: in steady flight, the velocity loop already carries the
      // drag and the wind of that instant.
      if (opt.start == StartMode::kMatched && (qp.has_drag() || windy)) {
        const Eigen::Vector3d wind = wind_at(i, t0);
        autopilot[i].PreloadIntegrator(
            -(qp.DragForce(st[i].attitude.toRotationMatrix(), st[i].velocity, wind) +
              wind_force(wind, st[i].velocity)) /
            qp.mass_kg);
      }
    }
  }

  std::vector<Vector4> efficiency(n, Vector4::Ones()), rotor_cmd(n);
  for (int i = 0; i < n; ++i) rotor_cmd[i] = st[i].rotor_speed;
  std::vector<std::uint8_t> active(n, 1), ever_saturated(n, 0);
  std::vector<RotorFailure> failures = opt.rotor_failures;
  std::vector<LostVehicle> losses = opt.lost_vehicles;
  std::sort(failures.begin(), failures.end(),
            [](const RotorFailure& a, const RotorFailure& b) { return a.time_s < b.time_s; });
  std::sort(losses.begin(), losses.end(),
            [](const LostVehicle& a, const LostVehicle& b) { return a.time_s < b.time_s; });
  size_t next_loss = 0;


  const long long rec_every =
      opt.record_rate_hz > 0 ? std::max<long long>(1, std::llround(opt.rate_hz / opt.record_rate_hz)) : 0;
  const long long num_records = rec_every ? K / rec_every + 1 : 0;
  auto reserve = [&](auto& v, long long per) { v.reserve(static_cast<size_t>(num_records * per)); };
  reserve(res.times, 1);
  reserve(res.position, 3LL * n);
  reserve(res.desired_position, 3LL * n);
  reserve(res.velocity, 3LL * n);
  reserve(res.desired_velocity, 3LL * n);
  reserve(res.quaternion, 4LL * n);
  reserve(res.euler, 3LL * n);
  reserve(res.angular_velocity, 3LL * n);
  reserve(res.thrust, n);
  reserve(res.rotor_speed, 4LL * n);
  reserve(res.saturated, n);
  reserve(res.status, n);
  reserve(res.min_distance, 1);

  // The setpoint link: each vehicle's last received reference sample, and
  // its own generator of losses (apart from the noise's, so that turning
  // losses on leaves the noise and gusts as they were).
  const SetpointLinkOptions& link = opt.link;
  const long long link_every =
      link.rate_hz > 0 ? std::max<long long>(1, std::llround(opt.rate_hz / link.rate_hz)) : 0;
  std::vector<Reference> held;
  std::vector<std::mt19937_64> link_rng;
  if (link_every) {
    held.resize(n);
    if (link.loss_probability > 0) {
      link_rng.resize(n);
      for (int i = 0; i < n; ++i) {
        std::seed_seq seq{static_cast<std::uint64_t>(nz.seed), static_cast<std::uint64_t>(i),
                          std::uint64_t{0x6c696e6b}};  // "link"
        link_rng[i].seed(seq);
      }
    }
  }

  std::vector<int> sweep_order;
  const long long progress_every =
      std::max<long long>(1, std::llround(opt.progress_interval_s * opt.rate_hz));
  const double settle_time = t0 + opt.settle_s - 1e-9;
  const auto wall_start = std::chrono::steady_clock::now();

  // The steps run in chunks of `chunk`, and each chunk in three passes:
  //  1. the reference at each of its steps (in parallel over the steps);
  //  2. each vehicle flies all the chunk's steps (in parallel over the
  //     vehicles, which are independent given the references), writing what
  //     it measured and commanded at each step into its own slots;
  //  3. the distance checks (in parallel over the steps), then the metrics
  //     and the record, in step and then vehicle order on this thread, as
  //     a serial loop takes them.
  // So every result is the same for any thread count (threads.hpp), and
  // the threads meet three times per chunk, not twice per step. A chunk
  // keeps about kChunkSamples vehicle-steps: under 1 MB of references and
  // samples, which stay in the cache between the passes (16 times more ran
  // 1.5 times slower), and ~3 ms of work, so a thread that wakes late
  // costs little. But never fewer than kMinChunk steps: passes 1 and 3 run
  // in parallel over the steps, so a one-step chunk (any team above 4,096)
  // left them on one thread: at 10,000 vehicles, 2 threads ran 1.05x as
  // fast as one with one-step chunks and 1.5x with 8. A constant, not the
  // thread count, so that the chunks (and the sweep orders they start
  // from) are the same for any thread count.
  constexpr long long kChunkSamples = 1 << 12;
  constexpr long long kMinChunk = 8;
  const long long chunk = std::clamp<long long>(kChunkSamples / std::max(1, n), kMinChunk, 4096);
  struct Sample {  // vehicle i at step k, before the physics step (64 B)
    Eigen::Vector3d position;
    double applied_max = 0.0;  // the largest rotor speed applied over the step
    double tilt = 0.0, tilt_setpoint = 0.0;
    std::uint8_t saturated = 0, status = 0, tilt_limited = 0, link_lost = 0;
  };
  struct Recorded {  // and what the record keeps of it, at a recorded step
    QuadState state;
    Vector4 applied;
    double thrust = 0.0;
  };
  std::vector<Sample> samples(static_cast<size_t>(chunk) * n);
  // The recorded steps of a chunk, each its slot of `recorded`.
  const long long record_slots = rec_every ? std::min<long long>(chunk, chunk / rec_every + 1) : 0;
  std::vector<Recorded> recorded(static_cast<size_t>(record_slots) * n);
  std::vector<long long> slot_of(static_cast<size_t>(chunk), -1);
  std::vector<std::vector<Eigen::Matrix3Xd>> refs(static_cast<size_t>(chunk));
  std::vector<double> chunk_dmin(static_cast<size_t>(chunk));
  std::vector<std::array<int, 2>> chunk_pair(static_cast<size_t>(chunk));
  // Each vehicle's own rotor failures and losses, in the order of `failures`
  // and `losses` (time order), with its cursor into them.
  std::vector<std::vector<const RotorFailure*>> own_failures(n);
  std::vector<double> lost_at(n, std::numeric_limits<double>::infinity());
  for (const RotorFailure& f : failures) own_failures[f.vehicle].push_back(&f);
  for (const LostVehicle& l : losses) lost_at[l.vehicle] = std::min(lost_at[l.vehicle], l.time_s);
  std::vector<size_t> failure_cursor(n, 0);
  const auto time_of = [&](long long k) { return std::min(t0 + static_cast<double>(k) * dt, tf); };
  // The reference at t: the plan's, or on the stop's clock once it began.
  const bool stops = !std::isnan(opt.stop_after_s);
  const auto reference_at = [&](double t, std::vector<Eigen::Matrix3Xd>* out) {
    const double ts = t0 + opt.stop_after_s, T = opt.stop_duration_s;
    if (!stops || t <= ts) {
      deformation.Evaluate(params, t, order, out);
      return;
    }
    const double x = std::min(1.0, (t - ts) / T);
    const double x2 = x * x, x3 = x2 * x;
    const double tau = ts + T * (x - (2.5 * x3 * x - 3.0 * x3 * x2 + x3 * x3));
    // tau's derivatives in t: the rate and its first three derivatives (0 at rest).
    double d[5] = {tau, 1.0 - (10.0 * x3 - 15.0 * x3 * x + 6.0 * x3 * x2), -(30.0 * x2 - 60.0 * x3 + 30.0 * x3 * x) / T,
                   -(60.0 * x - 180.0 * x2 + 120.0 * x3) / (T * T), -(60.0 - 360.0 * x + 360.0 * x2) / (T * T * T)};
    if (x >= 1.0) d[1] = d[2] = d[3] = d[4] = 0.0;
    // The plan's derivatives at tau, then in place into t's, highest order
    // first: each uses only lower orders, still the plan's.
    deformation.Evaluate(params, tau, order, out);
    std::vector<Eigen::Matrix3Xd>& r = *out;
    if (order >= 4) {
      r[4] = r[4] * (d[1] * d[1] * d[1] * d[1]) + r[3] * (6.0 * d[1] * d[1] * d[2]) +
             r[2] * (3.0 * d[2] * d[2] + 4.0 * d[1] * d[3]) + r[1] * d[4];
      r[3] = r[3] * (d[1] * d[1] * d[1]) + r[2] * (3.0 * d[1] * d[2]) + r[1] * d[3];
    }
    r[2] = r[2] * (d[1] * d[1]) + r[1] * d[2];
    r[1] *= d[1];
  };
  const auto checks_distance = [&](long long k) {
    return (rec_every && k % rec_every == 0) || k % opt.distance_check_every == 0;
  };

  long long k0 = 0;
  bool stopped = false;
  while (k0 <= K && !stopped) {
    const long long k1 = std::min(K, k0 + chunk - 1);  // the chunk: steps k0..k1
    const long long len = k1 - k0 + 1;
    for (long long c = 0, slot = 0; c < len; ++c)
      slot_of[c] = rec_every && (k0 + c) % rec_every == 0 ? slot++ : -1;
    // 1. References.
    internal::ParallelFor(len, [&](long long c) { reference_at(time_of(k0 + c), &refs[c]); });
    // 2. Each vehicle through the chunk: blocks of kBlock vehicles in
    //    parallel, each block step by step (the memory in a few streams).
    //    The blocks only schedule: a vehicle's arithmetic is its own.
    const long long block_size = std::clamp<long long>(n / (4LL * Threads()), 1, 32);
    internal::ParallelFor((n + block_size - 1) / block_size, [&](long long block) {
      const int i_end = static_cast<int>(std::min<long long>(n, (block + 1) * block_size));
      for (long long c = 0; c < len; ++c) {
      for (int i = static_cast<int>(block * block_size); i < i_end; ++i) {
        QuadState& s = st[i];
        const long long k = k0 + c;
        const double t = time_of(k);
        const std::vector<const RotorFailure*>& mine = own_failures[i];
        while (failure_cursor[i] < mine.size() && mine[failure_cursor[i]]->time_s <= t + 1e-12) {
          const RotorFailure& f = *mine[failure_cursor[i]++];
          efficiency[i][f.rotor - 1] = f.efficiency;
        }
        const bool alive = lost_at[i] > t + 1e-12;
        const std::vector<Eigen::Matrix3Xd>& ref = refs[c];
        Sample& out = samples[static_cast<size_t>(c) * n + i];
        Reference r;
        r.yaw = opt.yaw_rad;
        r.position = ref[0].col(i);
        r.velocity = ref[1].col(i);
        r.acceleration = ref[2].col(i);
        if (use_iofl) {
          r.jerk = ref[3].col(i);
          r.snap = ref[4].col(i);
        }
        out.link_lost = 0;
        if (link_every && k % link_every == 0) {
          if (k > 0 && !link_rng.empty()) {
            std::uniform_real_distribution<double> uniform(0.0, 1.0);
            out.link_lost = uniform(link_rng[i]) < link.loss_probability ? 1 : 0;
          }
          if (!out.link_lost) held[i] = r;
        }
        // What the controller is given; the error is measured against r.
        const Reference& command = link_every ? held[i] : r;
        Measurement meas;
        meas.position = s.position;
        meas.velocity = s.velocity;
        meas.rotation = s.attitude.toRotationMatrix();
        meas.angular_velocity = s.angular_velocity;
        if (noisy) {
          NoiseSource& ns = noise[i];
          if (nz.position_std_m > 0) meas.position += ns.Draw(nz.position_std_m);
          if (nz.velocity_std_mps > 0) meas.velocity += ns.Draw(nz.velocity_std_mps);
          if (nz.attitude_std_rad > 0) {
            const Eigen::Vector3d a = ns.Draw(nz.attitude_std_rad);
            const double angle = a.norm();
            if (angle > 0) meas.rotation = meas.rotation * Eigen::AngleAxisd(angle, a / angle).toRotationMatrix();
          }
          if (nz.rate_std_radps > 0) meas.angular_velocity += ns.Draw(nz.rate_std_radps);
        }
        out.tilt = std::acos(std::clamp(meas.rotation(2, 2), -1.0, 1.0));
        ControlOutput o;
        out.tilt_limited = 0;
        if (!alive) {
          o = ControlOutput();
        } else if (use_iofl) {
          o = iofl[i].Step(meas, command, rotor_cmd[i], dt);
        } else if (use_autopilot) {
          const AutopilotOutput a = autopilot[i].Step(meas, command, dt);
          o = a.control;
          out.tilt_limited = a.tilt_limited ? 1 : 0;
          out.tilt_setpoint = a.tilt_setpoint_rad;
        } else {
          o = se3.Compute(meas, command, rotor_cmd[i]);
        }
        rotor_cmd[i] = o.rotor_speed;
        const Vector4& applied = lag ? s.rotor_speed : rotor_cmd[i];
        out.position = s.position;
        out.applied_max = applied.maxCoeff();
        out.saturated = o.saturated ? 1 : 0;
        out.status = static_cast<std::uint8_t>(o.status);
        if (slot_of[c] >= 0) {
          Recorded& rec = recorded[static_cast<size_t>(slot_of[c]) * n + i];
          rec.state = s;
          rec.applied = applied;
          rec.thrust = model.WrenchOf(applied, efficiency[i])[0];
        }
        if (k == K) continue;  // the last step is measured, not flown
        const Eigen::Vector3d wind = wind_at(i, t);
        model.Step(&s, rotor_cmd[i], dt, wind_force(wind, s.velocity), efficiency[i], wind);
      }
      }
    }, 1);
    // 3. The distance checks, each from the order the chunk began with (the
    //    first: sorted on x at the start).
    if (sweep_order.empty()) {
      sweep_order.resize(n);
      std::iota(sweep_order.begin(), sweep_order.end(), 0);
      std::stable_sort(sweep_order.begin(), sweep_order.end(),
                       [&](int a, int b) { return samples[a].position.x() < samples[b].position.x(); });
    }
    const std::vector<int> order_at_start = sweep_order;
    long long last_checked = -1;  // the next chunk starts from this step's order
    for (long long c = 0; c < len; ++c) {
      if (checks_distance(k0 + c)) last_checked = c;
    }
    internal::ParallelFor(len, [&](long long c) {
      const long long k = k0 + c;
      if (!checks_distance(k)) return;
      const double t = time_of(k);
      Eigen::Matrix3Xd at(3, n);
      std::vector<std::uint8_t> alive(n);
      for (int i = 0; i < n; ++i) {
        at.col(i) = samples[static_cast<size_t>(c) * n + i].position;
        alive[i] = lost_at[i] > t + 1e-12 ? 1 : 0;
      }
      std::vector<int> order_here = order_at_start;
      chunk_dmin[c] = MinChebyshevDistance(at, alive, &order_here, &chunk_pair[c][0], &chunk_pair[c][1]);
      if (c == last_checked) sweep_order = order_here;
    });
    //    The metrics and the record.
    for (long long c = 0; c < len && !stopped; ++c) {
      const long long k = k0 + c;
      const double t = time_of(k);
      while (next_loss < losses.size() && losses[next_loss].time_s <= t + 1e-12) {
        active[losses[next_loss++].vehicle] = 0;
      }
      const std::vector<Eigen::Matrix3Xd>& ref = refs[c];
      const bool record = rec_every && k % rec_every == 0;
      const bool settled = t >= settle_time;
      if (link_every && k % link_every == 0 && k > 0) res.setpoint_updates += n;
      for (int i = 0; i < n; ++i) {
        const Sample& sample = samples[static_cast<size_t>(c) * n + i];
        res.setpoint_updates_lost += sample.link_lost;
        if (use_autopilot && active[i] && settled) {
          if (sample.tilt_limited) ++res.tilt_limited_steps;
          res.max_tilt_setpoint_rad = std::max(res.max_tilt_setpoint_rad, sample.tilt_setpoint);
        }
        if (active[i]) {
          if (sample.saturated) {
            ++res.saturated_steps;
            ever_saturated[i] = 1;
          }
          const auto status = static_cast<ControlStatus>(sample.status);
          if (status == ControlStatus::kNearSingular) ++res.near_singular_steps;
          if (status == ControlStatus::kNonFinite) ++res.non_finite_steps;
          res.max_rotor_speed = std::max(res.max_rotor_speed, sample.applied_max);
          if (settled) {
            const double err = (sample.position - ref[0].col(i)).cwiseAbs().maxCoeff();
            if (err > res.agent_max_tracking_error_m[i]) res.agent_max_tracking_error_m[i] = err;
            if (res.first_delta_exceeded_agent < 0 && !(err <= opt.delta_m)) {
              res.first_delta_exceeded_agent = i;
              res.first_delta_exceeded_time_s = t;
            }
            if (err > res.max_tracking_error_m || !std::isfinite(err)) {
              res.max_tracking_error_m = std::isfinite(err) ? err : std::numeric_limits<double>::infinity();
              res.max_tracking_error_agent = i;
              res.max_tracking_error_time_s = t;
            }
            res.max_tilt_rad = std::max(res.max_tilt_rad, sample.tilt);
          }
        }
        if (record) {
          const Recorded& rec = recorded[static_cast<size_t>(slot_of[c]) * n + i];
          const QuadState& s = rec.state;
          const Vector4& applied = rec.applied;
          Push3(res.position, s.position);
          Push3(res.desired_position, Eigen::Vector3d(ref[0].col(i)));
          Push3(res.velocity, s.velocity);
          Push3(res.desired_velocity, Eigen::Vector3d(ref[1].col(i)));
          const Eigen::Quaterniond& q = s.attitude;
          res.quaternion.insert(res.quaternion.end(), {q.w(), q.x(), q.y(), q.z()});
          Push3(res.euler, EulerZYX(s.attitude.toRotationMatrix()));
          Push3(res.angular_velocity, s.angular_velocity);
          res.thrust.push_back(rec.thrust);
          res.rotor_speed.insert(res.rotor_speed.end(), applied.data(), applied.data() + 4);
          res.saturated.push_back(sample.saturated);
          res.status.push_back(sample.status);
        }
      }
      if (checks_distance(k)) {
        const int a = chunk_pair[c][0], b = chunk_pair[c][1];
        const double dmin = chunk_dmin[c];
        if (res.first_separation_broken_pair[0] < 0 && a >= 0 && dmin <= 2.0 * opt.epsilon_m) {
          res.first_separation_broken_pair[0] = a;
          res.first_separation_broken_pair[1] = b;
          res.first_separation_broken_time_s = t;
        }
        if (dmin < res.min_actual_distance_m) {
          res.min_actual_distance_m = dmin;
          res.min_distance_pair[0] = a;
          res.min_distance_pair[1] = b;
          res.min_distance_time_s = t;
        }
        if (record) {
          res.times.push_back(t);
          res.min_distance.push_back(dmin);
        }
      }
      res.end_time_s = t;
      if (k == K) {
        stopped = true;
        break;
      }
      if (progress && k > 0 && k % progress_every == 0 && !progress(t, t0 + K * dt)) {
        res.completed = false;
        stopped = true;
        break;
      }
      ++res.steps;
    }
    k0 = k1 + 1;
  }
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  res.vehicle_steps = res.steps * n;
  res.saturated_vehicles = static_cast<int>(std::count(ever_saturated.begin(), ever_saturated.end(), 1));
  res.tracking_within_delta = res.max_tracking_error_m <= opt.delta_m;
  res.distance_above_2epsilon = res.min_actual_distance_m > 2.0 * opt.epsilon_m;
  return res;
}

}  // namespace dcdc
