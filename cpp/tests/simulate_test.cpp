#include "dcdc/simulate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "dcdc/threads.hpp"
#include "test_teams.hpp"

namespace dcdc {
namespace {

using testing::PaperTeamSpec;
using testing::RandomFeasibleParameters;

class PaperSim : public ::testing::Test {
 protected:
  PaperSim()
      : deformation_(std::make_shared<Team>(PaperTeamSpec()),
                     std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60),
                     BSplineBasis::Uniform(5, 16, 0, 60)) {}
  // A short run that keeps the metrics only: no records, no settling.
  static SimulationOptions MetricsOnly(double duration_s) {
    SimulationOptions options;
    options.duration_s = duration_s;
    options.record_rate_hz = 0;
    options.settle_s = 0.0;
    return options;
  }
  Deformation deformation_;
};

TEST_F(PaperSim, RigidTranslationIofl) {
  SimulationOptions options;
  options.duration_s = 8.0;
  options.record_rate_hz = 10.0;
  const SimulationResult r = Simulate(deformation_, deformation_.ReferenceParameters(), options);
  EXPECT_TRUE(r.completed);
  EXPECT_EQ(r.steps, 8000);
  EXPECT_EQ(r.vehicle_steps, 8000 * 16);
  ASSERT_EQ(r.times.size(), 81u);
  EXPECT_EQ(r.position.size(), 81u * 16 * 3);
  EXPECT_EQ(r.rotor_speed.size(), 81u * 16 * 4);
  EXPECT_DOUBLE_EQ(r.times.back(), 8.0);
  EXPECT_LT(r.max_tracking_error_m, 1e-5);
  EXPECT_TRUE(r.tracking_within_delta);
  EXPECT_NEAR(r.min_actual_distance_m, 6.5, 1e-4);  // the reference's closest pair
  EXPECT_TRUE(r.distance_above_2epsilon);
  EXPECT_EQ(r.saturated_steps, 0);
  EXPECT_EQ(r.near_singular_steps, 0);
  for (double w : r.rotor_speed) {
    EXPECT_GT(w, 200);
    EXPECT_LT(w, 206);
  }
}

TEST_F(PaperSim, Se3AndRestStartTrackAfterSettling) {
  SimulationOptions options;
  options.controller = ControllerKind::kSe3;
  options.duration_s = 12.0;
  options.record_rate_hz = 0;
  options.settle_s = 8.0;
  const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 3);
  const SimulationResult r = Simulate(deformation_, params, options);
  EXPECT_LT(r.max_tracking_error_m, 0.1);
  EXPECT_TRUE(r.times.empty());
  options.controller = ControllerKind::kIofl;
  options.start = StartMode::kRest;
  const SimulationResult rest = Simulate(deformation_, params, options);
  EXPECT_LT(rest.max_tracking_error_m, 0.5);
}

TEST_F(PaperSim, DisturbancesAreDeterministicAndReported) {
  SimulationOptions options;
  options.duration_s = 3.0;
  options.record_rate_hz = 20;
  options.settle_s = 0.5;
  options.noise.position_std_m = 0.01;
  options.noise.seed = 7;
  options.wind.gust_mps = 3.0;
  const Eigen::VectorXd params = deformation_.ReferenceParameters();
  const SimulationResult a = Simulate(deformation_, params, options);
  const SimulationResult b = Simulate(deformation_, params, options);
  EXPECT_EQ(a.position, b.position);
  EXPECT_GT(a.max_tracking_error_m, 1e-3);
  options.noise.seed = 8;
  const SimulationResult c = Simulate(deformation_, params, options);
  EXPECT_NE(a.position, c.position);

  SimulationOptions fail;
  fail.duration_s = 3.0;
  fail.settle_s = 0.0;
  fail.rotor_failures.push_back({5, 2, 1.0, 0.0});  // agent 6 loses rotor 2 at 1 s
  const SimulationResult f = Simulate(deformation_, params, fail);
  EXPECT_EQ(f.max_tracking_error_agent, 5);
  EXPECT_GT(f.max_tracking_error_m, 0.5);
  fail.rotor_failures.clear();
  fail.lost_vehicles.push_back({5, 1.0});
  const SimulationResult lost = Simulate(deformation_, params, fail);
  EXPECT_LT(lost.max_tracking_error_m, 1e-5);  // the lost vehicle leaves the metrics
  const size_t last = (lost.times.size() - 1) * 16 * 3 + 5 * 3 + 2;
  EXPECT_LT(lost.position[last], 10 - 0.5 * 9.81 * 3.0);  // it fell
}

TEST_F(PaperSim, SetpointLinkHoldsTheLastUpdateAndLosesUpdatesAtItsRate) {
  SimulationOptions options = MetricsOnly(4.0);
  const Eigen::VectorXd params = deformation_.ReferenceParameters();
  const SimulationResult onboard = Simulate(deformation_, params, options);
  EXPECT_EQ(onboard.setpoint_updates, 0);

  options.link.rate_hz = 50.0;  // an update every 20 steps: 200 per vehicle after the first
  const SimulationResult streamed = Simulate(deformation_, params, options);
  EXPECT_EQ(streamed.setpoint_updates, 16 * 200);
  EXPECT_EQ(streamed.setpoint_updates_lost, 0);
  // Holding a 20 ms old sample at 8-10 m/s costs centimetres, not metres.
  EXPECT_GT(streamed.max_tracking_error_m, 100 * onboard.max_tracking_error_m);
  EXPECT_LT(streamed.max_tracking_error_m, 0.5);

  options.link.loss_probability = 0.3;
  options.noise.seed = 11;
  const SimulationResult lossy = Simulate(deformation_, params, options);
  const double n = 16 * 200, p = 0.3;
  EXPECT_EQ(lossy.setpoint_updates, n);
  EXPECT_NEAR(lossy.setpoint_updates_lost, n * p, 5 * std::sqrt(n * p * (1 - p)));
  EXPECT_GT(lossy.max_tracking_error_m, streamed.max_tracking_error_m);
  const SimulationResult again = Simulate(deformation_, params, options);
  EXPECT_EQ(again.setpoint_updates_lost, lossy.setpoint_updates_lost);
  EXPECT_EQ(again.max_tracking_error_m, lossy.max_tracking_error_m);
  options.noise.seed = 12;
  EXPECT_NE(Simulate(deformation_, params, options).setpoint_updates_lost, lossy.setpoint_updates_lost);

  options.link.rate_hz = 0.0;
  EXPECT_NE(options.IsValid(16, 60).find("needs a setpoint stream"), std::string::npos);
  options.link.rate_hz = 50.0;
  options.link.loss_probability = 1.0;
  EXPECT_NE(options.IsValid(16, 60).find("link.loss_probability"), std::string::npos);
  options.link.loss_probability = 0.0;
  options.link.rate_hz = 5000.0;
  EXPECT_NE(options.IsValid(16, 60).find("link.rate_hz"), std::string::npos);
}

TEST_F(PaperSim, ReportsWhenEachAssumptionFirstBroke) {
  SimulationOptions options = MetricsOnly(3.0);
  const Eigen::VectorXd params = deformation_.ReferenceParameters();
  const SimulationResult clean = Simulate(deformation_, params, options);
  EXPECT_TRUE(std::isnan(clean.first_delta_exceeded_time_s));
  EXPECT_EQ(clean.first_delta_exceeded_agent, -1);
  EXPECT_TRUE(std::isnan(clean.first_separation_broken_time_s));
  EXPECT_EQ(clean.first_separation_broken_pair[0], -1);

  options.rotor_failures.push_back({5, 2, 1.0, 0.0});  // agent 6 loses rotor 2 at 1 s
  options.epsilon_m = 3.3;  // 2 epsilon = 6.6 m > the closest pair's 6.5 m from the start
  const SimulationResult failed = Simulate(deformation_, params, options);
  EXPECT_EQ(failed.first_delta_exceeded_agent, 5);
  EXPECT_GT(failed.first_delta_exceeded_time_s, 1.0);
  EXPECT_LT(failed.first_delta_exceeded_time_s, failed.max_tracking_error_time_s + 1e-9);
  EXPECT_EQ(failed.first_separation_broken_time_s, 0.0);
  EXPECT_GE(failed.first_separation_broken_pair[0], 0);
  EXPECT_LT(failed.first_separation_broken_pair[0], failed.first_separation_broken_pair[1]);
}

TEST(SimulateWind, BlowsABodyWithDragThroughItsOwnDragAndStartsInSteadyFlight) {
  // A slow lap (0.9 m/s) so that only the wind matters.
  const Deformation slow(std::make_shared<Team>(testing::PaperTeamSpec()),
                         std::make_shared<EllipsePath>(100, 80, 600, Eigen::Vector3d(0, 0, 10), 0, 600),
                         BSplineBasis::Uniform(5, 16, 0, 600));
  const Eigen::VectorXd params = slow.ReferenceParameters();
  SimulationOptions options;
  options.controller = ControllerKind::kPx4;
  options.duration_s = 6.0;
  options.record_rate_hz = 0;
  // The matched start's attitude is the calm one: the attitude loop takes
  // the first second or two to lean into the drag and the wind.
  options.settle_s = 3.0;
  options.quad.drag_linear = Eigen::Vector3d::Constant(0.5);  // N s/m
  options.wind.drag_n_s_per_m = 0.0;
  const SimulationResult calm = Simulate(slow, params, options);
  options.wind.mean_mps = Eigen::Vector3d(3, 0, 0);
  const SimulationResult steady = Simulate(slow, params, options);
  // The velocity integrator starts carrying the 1.5 N of wind, as in steady
  // flight; left to wind up (0.4 1/s^2) it would still be metres off here.
  EXPECT_LT(steady.max_tracking_error_m, calm.max_tracking_error_m + 0.02);
  options.wind.gust_mps = 3.0;
  const SimulationResult gusty = Simulate(slow, params, options);
  EXPECT_GT(gusty.max_tracking_error_m, calm.max_tracking_error_m + 0.05);
  // A drag-free body and no wind drag: the wind cannot touch it.
  options.quad.drag_linear = Eigen::Vector3d::Zero();
  const SimulationResult untouched = Simulate(slow, params, options);
  options.wind = WindOptions{};
  options.wind.drag_n_s_per_m = 0.0;
  EXPECT_EQ(untouched.max_tracking_error_m, Simulate(slow, params, options).max_tracking_error_m);
}

TEST_F(PaperSim, InvalidOptionsAreRejectedWithTheirNames) {
  SimulationOptions options;
  options.rate_hz = -5;
  options.duration_s = 100;
  options.lost_vehicles.push_back({16, 1.0});
  try {
    Simulate(deformation_, deformation_.ReferenceParameters(), options);
    FAIL() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("rate_hz"), std::string::npos) << m;
    EXPECT_NE(m.find("longer than the plan"), std::string::npos) << m;
    EXPECT_NE(m.find("index 16"), std::string::npos) << m;
  }
  EXPECT_THROW(Simulate(deformation_, Eigen::VectorXd::Zero(3), SimulationOptions{}),
               std::invalid_argument);
  EXPECT_THROW(ParseControllerKind("pid"), std::invalid_argument);
}

TEST_F(PaperSim, ProgressCanStopTheRun) {
  SimulationOptions options;
  options.duration_s = 5.0;
  int calls = 0;
  const SimulationResult r = Simulate(deformation_, deformation_.ReferenceParameters(), options,
                                      [&calls](double t, double end) {
                                        EXPECT_LE(t, end);
                                        return ++calls < 2;
                                      });
  EXPECT_FALSE(r.completed);
  EXPECT_EQ(calls, 2);
  EXPECT_NEAR(r.end_time_s, 2.0, 1e-9);
}

TEST(MinChebyshevDistance, MatchesBruteForce) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-20, 20);
  std::vector<int> order;
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 2 + trial * 7;
    Eigen::Matrix3Xd p(3, n);
    for (int i = 0; i < n; ++i) p.col(i) = Eigen::Vector3d(u(rng), u(rng), 0.1 * u(rng));
    std::vector<std::uint8_t> active(n, 1);
    active[0] = 0;
    double brute = INFINITY;
    for (int i = 1; i < n; ++i)
      for (int j = i + 1; j < n; ++j) brute = std::min(brute, (p.col(i) - p.col(j)).lpNorm<Eigen::Infinity>());
    int a, b;
    const double got = MinChebyshevDistance(p, active, &order, &a, &b);
    EXPECT_EQ(got, brute);
    if (n > 2) EXPECT_EQ((p.col(a) - p.col(b)).lpNorm<Eigen::Infinity>(), got);
  }
}

TEST(VehicleBank, TakeoffHoverLandAndDisarm) {
  VehicleBank bank(3, VehicleBankOptions{});
  bank.SetSpawn(0, Eigen::Vector3d(0, 0, 0));
  bank.SetSpawn(1, Eigen::Vector3d(5, 0, -1));  // below ground: raised to it
  bank.SetSpawn(2, Eigen::Vector3d(10, 0, 0));
  EXPECT_TRUE(bank.state(1).on_ground);
  EXPECT_EQ(bank.state(1).position.z(), 0.0);
  bank.Step(1.0);  // disarmed: nothing moves
  EXPECT_EQ(bank.state(0).position, Eigen::Vector3d(0, 0, 0));
  const Eigen::Vector3d nan = Eigen::Vector3d::Constant(NAN);
  for (int i = 0; i < 2; ++i) {
    bank.SetArmed(i, true);
    bank.SetSetpoint(i, Eigen::Vector3d(5.0 * i, 0, 5), nan, nan, NAN);
  }
  EXPECT_EQ(bank.Step(10.0), 5000);
  EXPECT_NEAR(bank.time_s(), 11.0, 1e-9);
  for (int i = 0; i < 2; ++i) {
    EXPECT_LT((bank.state(i).position - Eigen::Vector3d(5.0 * i, 0, 5)).norm(), 0.02);
    EXPECT_FALSE(bank.state(i).on_ground);
    EXPECT_NEAR(bank.thrust(i), 4.905, 0.01);
  }
  EXPECT_TRUE(bank.state(2).on_ground);  // never armed
  // Land vehicle 0, cut vehicle 1 in the air: both end on the ground.
  bank.SetSetpoint(0, Eigen::Vector3d(0, 0, -0.5), nan, nan, NAN);
  bank.SetArmed(1, false);
  bank.Step(8.0);
  for (int i = 0; i < 2; ++i) {
    EXPECT_TRUE(bank.state(i).on_ground) << i;
    EXPECT_EQ(bank.state(i).position.z(), 0.0);
  }
  EXPECT_EQ(bank.thrust(1), 0.0);
  EXPECT_THROW(bank.SetArmed(3, true), std::out_of_range);
  EXPECT_THROW(bank.FailRotor(0, 5), std::invalid_argument);
}

TEST(VehicleBank, StepCarriesTheFraction) {
  VehicleBank bank(1, VehicleBankOptions{});
  long long steps = 0;
  for (int k = 0; k < 300; ++k) steps += bank.Step(1.0 / 300);  // 500 Hz physics
  EXPECT_EQ(steps, 500);
}

// The bank's vehicles step in parallel: the same bits on 1, 2 and 8 threads,
// SE(3) and PX4 with its estimator error (its per-vehicle random streams).
TEST(VehicleBank, TheSameOnAnyThreadCount) {
  const int before = Threads();
  std::vector<std::vector<double>> runs;
  for (int threads : {1, 2, 8}) {
    SetThreads(threads);
    std::vector<double> out;
    for (ControllerKind kind : {ControllerKind::kSe3, ControllerKind::kPx4}) {
      VehicleBankOptions options;
      options.controller = kind;
      options.px4.est_vel_noise_xy = 0.2;
      VehicleBank bank(64, options);
      const Eigen::Vector3d nan = Eigen::Vector3d::Constant(NAN);
      for (int i = 0; i < 64; ++i) {
        bank.SetSpawn(i, Eigen::Vector3d(3.0 * i, 0, 0));
        bank.SetArmed(i, true);
        bank.SetSetpoint(i, Eigen::Vector3d(3.0 * i + 1, 0.5 * i, 4), nan, nan, NAN);
      }
      for (int k = 0; k < 50; ++k) bank.Step(0.02);
      for (int i = 0; i < 64; ++i) {
        const QuadState& s = bank.state(i);
        out.insert(out.end(), s.position.data(), s.position.data() + 3);
        out.insert(out.end(), s.velocity.data(), s.velocity.data() + 3);
        out.push_back(s.attitude.w());
      }
    }
    runs.push_back(out);
  }
  SetThreads(before);
  EXPECT_EQ(runs[0], runs[1]);
  EXPECT_EQ(runs[0], runs[2]);
  EXPECT_GT(runs[0][7 * 5 + 2], 1.0);  // vehicle 5 climbed
}

}  // namespace
}  // namespace dcdc
