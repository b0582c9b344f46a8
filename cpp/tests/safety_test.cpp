#include "dcdc/safety.hpp"

#include <gtest/gtest.h>

#include "dcdc/threads.hpp"
#include "test_teams.hpp"

namespace dcdc {
namespace {

using testing::Follower;
using testing::Leader;
using testing::PaperTeamSpec;
using testing::RandomFeasibleParameters;

// Brute force: all pairs at dense times; the smallest Chebyshev distance
// seen (an upper bound on the true minimum), its pair and time.
struct BruteForce {
  double min_m = INFINITY;
  int a = 0, b = 0;
  double t = 0;
};

BruteForce DenseMinimum(const Deformation& d, const Eigen::VectorXd& params, double dt) {
  BruteForce out;
  std::vector<Eigen::Matrix3Xd> p;
  const int steps = static_cast<int>(std::round((d.tf() - d.t0()) / dt));
  for (int k = 0; k <= steps; ++k) {
    const double t = d.t0() + (d.tf() - d.t0()) * k / steps;
    d.Evaluate(params, t, 0, &p);
    for (int i = 0; i < d.team().size(); ++i) {
      for (int j = i + 1; j < d.team().size(); ++j) {
        const double dist = (p[0].col(i) - p[0].col(j)).lpNorm<Eigen::Infinity>();
        if (dist < out.min_m) out = {dist, i + 1, j + 1, t};
      }
    }
  }
  return out;
}

class PaperCertificate : public ::testing::Test {
 protected:
  PaperCertificate()
      : team_(std::make_shared<Team>(PaperTeamSpec())),
        path_(std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60)),
        deformation_(team_, path_, BSplineBasis::Uniform(5, 16, 0, 60)) {}
  std::shared_ptr<Team> team_;
  std::shared_ptr<EllipsePath> path_;
  Deformation deformation_;
};

TEST_F(PaperCertificate, RigidTranslationIsExact) {
  // Reference weights: the formation translates rigidly, r'' = 0, so the
  // bound is the reference's smallest Chebyshev distance, 6.5 m, exactly.
  const PlanCertificate cert = CertifyPlan(deformation_, deformation_.ReferenceParameters(), {});
  EXPECT_TRUE(cert.safe);
  EXPECT_NEAR(cert.clearance_lower_bound_m, 6.5, 1e-9);
  EXPECT_NEAR(cert.sampled_min_m, 6.5, 1e-9);
  EXPECT_EQ(cert.max_interpolation_error_m, 0.0);
  EXPECT_DOUBLE_EQ(cert.required_m, 1.6);
  EXPECT_TRUE(cert.containment_ok);
  // The planar team is certified although all z are equal (the paper's AND
  // over axes could never hold: DESIGN.md §2 item 1).
  EXPECT_FALSE(cert.lower_bound_is_threshold);
}

TEST_F(PaperCertificate, LowerBoundNeverExceedsTheBruteForceMinimum) {
  for (unsigned seed : {1u, 2u, 3u, 4u}) {
    const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, seed);
    PlanCertificateOptions options;
    options.broad_phase_m = 100.0;  // examine every pair
    const PlanCertificate cert = CertifyPlan(deformation_, params, options);
    const BruteForce brute = DenseMinimum(deformation_, params, 0.002);
    EXPECT_LE(cert.clearance_lower_bound_m, brute.min_m) << "seed " << seed;
    EXPECT_GE(cert.sampled_min_m, brute.min_m - 1e-12) << "seed " << seed;
    // and it is tight: within a few centimetres of the truth
    EXPECT_GT(cert.clearance_lower_bound_m, brute.min_m - 0.05) << "seed " << seed;
  }
}

TEST_F(PaperCertificate, BroadPhaseDoesNotChangeTheAnswer) {
  const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 9);
  PlanCertificateOptions all;
  all.broad_phase_m = 100.0;
  const PlanCertificate full = CertifyPlan(deformation_, params, all);
  PlanCertificateOptions some;
  some.broad_phase_m = 5.0;  // above this plan's clearance (3.26 m)
  const PlanCertificate pruned = CertifyPlan(deformation_, params, some);
  EXPECT_DOUBLE_EQ(full.clearance_lower_bound_m, pruned.clearance_lower_bound_m);
  EXPECT_EQ(full.worst_pair[0], pruned.worst_pair[0]);
  EXPECT_EQ(full.worst_pair[1], pruned.worst_pair[1]);
  EXPECT_LT(pruned.candidate_pairs, full.candidate_pairs);
}

TEST_F(PaperCertificate, ContainmentViolationIsNotSafe) {
  Eigen::VectorXd params = deformation_.ReferenceParameters();
  params[deformation_.beta_index(8, 0, 3)] = 0.7;  // above 0.65, sum 1.2
  const PlanCertificate cert = CertifyPlan(deformation_, params, {});
  EXPECT_FALSE(cert.containment_ok);
  EXPECT_FALSE(cert.safe);
  EXPECT_NEAR(cert.max_constraint_violation, 0.2, 1e-12);
}

TEST(PlanCertificate, PlantedCrossingIsReportedWithPairAndTime) {
  // Followers 5 and 6 both slide along the segment between leaders 1 and 2,
  // in opposite directions: they meet at t = 30 s.
  TeamSpec spec;
  spec.agents = {testing::Leader(1, -10, -5), testing::Leader(2, 10, -5), testing::Leader(3, 0, 10),
                 testing::Leader(4, 0, 0), testing::Follower(5, {1, 2}, {0.5, 0.5}),
                 testing::Follower(6, {1, 2}, {0.5, 0.5})};
  spec.boundary_leaders = {1, 2, 3};
  spec.core_leader = 4;
  spec.follower_layers = {{{5, 6}, 0.1, 0.9}};
  auto team = std::make_shared<Team>(spec);
  auto path = std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60);
  Deformation d(team, path, BSplineBasis::Uniform(3, 8, 0, 60));
  Eigen::VectorXd params = d.ReferenceParameters();
  for (int c = 0; c < 8; ++c) {
    const double w = 0.8 - 0.6 * c / 7.0;  // 0.8 -> 0.2, symmetric about c = 3.5
    params[d.beta_index(4, 0, c)] = w;
    params[d.beta_index(4, 1, c)] = 1 - w;
    params[d.beta_index(5, 0, c)] = 1 - w;
    params[d.beta_index(5, 1, c)] = w;
  }
  const PlanCertificate cert = CertifyPlan(d, params, {});
  EXPECT_FALSE(cert.safe);
  EXPECT_LT(cert.clearance_lower_bound_m, 0.05);
  EXPECT_EQ(cert.worst_pair[0], 5);
  EXPECT_EQ(cert.worst_pair[1], 6);
  EXPECT_NEAR(cert.worst_time_s, 30.0, 0.5);
  EXPECT_LT(cert.sampled_min_m, 0.2);
  const BruteForce brute = DenseMinimum(d, params, 0.01);
  EXPECT_LE(cert.clearance_lower_bound_m, brute.min_m);
  EXPECT_NEAR(brute.t, 30.0, 0.5);
}

TEST(PlanCertificate, RejectsBadInput) {
  auto team = std::make_shared<Team>(PaperTeamSpec());
  auto path = std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60);
  Deformation d(team, path, BSplineBasis::Uniform(5, 16, 0, 60));
  PlanCertificateOptions bad;
  bad.segment_s = 0;
  EXPECT_THROW(CertifyPlan(d, d.ReferenceParameters(), bad), std::invalid_argument);
  bad = {};
  bad.delta_m = NAN;
  EXPECT_NE(bad.IsValid().find("delta"), std::string::npos);
  EXPECT_THROW(CertifyPlan(d, Eigen::VectorXd::Zero(3), {}), std::invalid_argument);
  Deformation linear(team, path, BSplineBasis::Uniform(1, 16, 0, 60));
  EXPECT_THROW(CertifyPlan(linear, linear.ReferenceParameters(), {}), std::invalid_argument);
}


// A team of 85 (above the 64 where the default broad phase starts): 4
// corners 800 m apart and a core, 10 followers of their pairs, 70 of pairs
// of those 15; its clearance is far above the first threshold, 2.6 m.
TEST(PlanCertificate, DefaultThresholdGivesTheAllPairsAnswerOnALargerTeam) {
  TeamSpec spec;
  spec.agents = {Leader(1, -400, -400), Leader(2, 400, -400), Leader(3, 400, 400), Leader(4, -400, 400),
                 Leader(5, 0, 0)};
  std::vector<int> layer2, layer3;
  int id = 6;
  for (int a = 1; a <= 5; ++a) {
    for (int b = a + 1; b <= 5; ++b) {
      spec.agents.push_back(Follower(id, {a, b}, {0.4, 0.6}));
      layer2.push_back(id++);
    }
  }
  for (int a = 1; a <= 15; ++a) {
    for (int b = a + 1; b <= 15 && id <= 85; ++b) {
      if (a <= 5 && b <= 5) continue;  // led by two leaders: a layer-2 agent's set
      spec.agents.push_back(Follower(id, {a, b}, {0.45, 0.55}));
      layer3.push_back(id++);
    }
  }
  spec.boundary_leaders = {1, 2, 3, 4};
  spec.core_leader = 5;
  spec.follower_layers = {{layer2, 0.3, 0.7}, {layer3, 0.3, 0.7}};
  spec.alpha_min = 0.5;
  spec.alpha_max = 1.0;
  auto team = std::make_shared<Team>(spec);
  ASSERT_GT(team->size(), 64);
  Deformation deformation(team, std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60),
                          BSplineBasis::Uniform(5, 16, 0, 60));
  for (unsigned seed : {0u, 1u}) {
    // seed 0: the reference weights (the shape translated rigidly).
    const Eigen::VectorXd params =
        seed == 0 ? deformation.ReferenceParameters() : RandomFeasibleParameters(deformation, seed);
    PlanCertificateOptions all;
    all.broad_phase_m = 1e4;  // every pair
    all.segment_s = 0.5;
    PlanCertificateOptions automatic = all;
    automatic.broad_phase_m = 0.0;
    const PlanCertificate a = CertifyPlan(deformation, params, all);
    const PlanCertificate b = CertifyPlan(deformation, params, automatic);
    EXPECT_FALSE(b.lower_bound_is_threshold) << "seed " << seed;
    EXPECT_EQ(a.clearance_lower_bound_m, b.clearance_lower_bound_m) << "seed " << seed;
    EXPECT_EQ(a.worst_pair[0], b.worst_pair[0]) << "seed " << seed;
    EXPECT_EQ(a.worst_pair[1], b.worst_pair[1]) << "seed " << seed;
    EXPECT_EQ(a.worst_time_s, b.worst_time_s) << "seed " << seed;
    EXPECT_EQ(a.sampled_min_m, b.sampled_min_m) << "seed " << seed;
    EXPECT_EQ(a.sampled_pair[0], b.sampled_pair[0]) << "seed " << seed;
    EXPECT_EQ(a.sampled_pair[1], b.sampled_pair[1]) << "seed " << seed;
    EXPECT_LT(b.candidate_pairs, a.candidate_pairs) << "seed " << seed;
  }
}

// Threads (dcdc/threads.hpp): the certificate of 1 thread, bitwise, for 2
// and 8 (segments in parallel blocks, merged in segment order).
void ExpectSameCertificate(const PlanCertificate& a, const PlanCertificate& b, int threads) {
  SCOPED_TRACE("threads " + std::to_string(threads));
  EXPECT_EQ(a.safe, b.safe);
  EXPECT_EQ(a.clearance_lower_bound_m, b.clearance_lower_bound_m);
  EXPECT_EQ(a.lower_bound_is_threshold, b.lower_bound_is_threshold);
  EXPECT_EQ(a.worst_pair[0], b.worst_pair[0]);
  EXPECT_EQ(a.worst_pair[1], b.worst_pair[1]);
  EXPECT_EQ(a.worst_time_s, b.worst_time_s);
  EXPECT_EQ(a.sampled_min_m, b.sampled_min_m);
  EXPECT_EQ(a.sampled_pair[0], b.sampled_pair[0]);
  EXPECT_EQ(a.sampled_pair[1], b.sampled_pair[1]);
  EXPECT_EQ(a.sampled_time_s, b.sampled_time_s);
  EXPECT_EQ(a.containment_ok, b.containment_ok);
  EXPECT_EQ(a.segments, b.segments);
  EXPECT_EQ(a.candidate_pairs, b.candidate_pairs);
  EXPECT_EQ(a.max_interpolation_error_m, b.max_interpolation_error_m);
  EXPECT_EQ(a.obstacles_ok, b.obstacles_ok);
  EXPECT_EQ(a.obstacle_clearance_lower_bound_m, b.obstacle_clearance_lower_bound_m);
  EXPECT_EQ(a.worst_obstacle, b.worst_obstacle);
  EXPECT_EQ(a.worst_obstacle_agent, b.worst_obstacle_agent);
  EXPECT_EQ(a.worst_obstacle_time_s, b.worst_obstacle_time_s);
  EXPECT_EQ(a.obstacle_sampled_min_m, b.obstacle_sampled_min_m);
  EXPECT_EQ(a.obstacle_candidates, b.obstacle_candidates);
  EXPECT_EQ(a.geofence_ok, b.geofence_ok);
  EXPECT_EQ(a.geofence_clearance_lower_bound_m, b.geofence_clearance_lower_bound_m);
  EXPECT_EQ(a.geofence_worst_agent, b.geofence_worst_agent);
  EXPECT_EQ(a.geofence_worst_time_s, b.geofence_worst_time_s);
}

void ExpectSameForAnyThreadCount(const Deformation& deformation, const Eigen::VectorXd& params,
                                 const PlanCertificateOptions& options) {
  const int before = Threads();
  SetThreads(1);
  const PlanCertificate one = CertifyPlan(deformation, params, options);
  for (int threads : {2, 8}) {
    SetThreads(threads);
    ExpectSameCertificate(one, CertifyPlan(deformation, params, options), threads);
  }
  SetThreads(before);
}

// An axis-aligned box as a convex piece (directions +-x, +-y, +-z).
ConvexPiece BoxPiece(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  ConvexPiece p;
  p.directions.resize(3, 6);
  p.support.resize(6);
  for (int q = 0; q < 3; ++q) {
    p.directions.col(2 * q) = Eigen::Vector3d::Unit(q);
    p.directions.col(2 * q + 1) = -Eigen::Vector3d::Unit(q);
    p.support[2 * q] = hi[q];
    p.support[2 * q + 1] = -lo[q];
  }
  return p;
}

TEST_F(PaperCertificate, SameAnswerForAnyThreadCount) {
  PlanCertificateOptions o;
  o.segment_s = 0.02;
  ExpectSameForAnyThreadCount(deformation_, RandomFeasibleParameters(deformation_, 7), o);
  ExpectSameForAnyThreadCount(deformation_, deformation_.ReferenceParameters(), o);
}

// The gap example (examples/gap.toml): the paper team meets a wall across
// its path at the west end, y = 0, with a 40 m window; a geofence too.
TEST_F(PaperCertificate, GapExampleSameAnswerForAnyThreadCount) {
  PlanCertificateOptions o;
  Obstacle wall;
  const double x0 = -140, x1 = -60, y0 = -0.25, y1 = 0.25, z0 = -10, z1 = 30;
  wall.pieces = {BoxPiece({x0, y0, z0}, {-116, y1, z1}), BoxPiece({-76, y0, z0}, {x1, y1, z1}),
                 BoxPiece({-116, y0, z0}, {-76, y1, 5}), BoxPiece({-116, y0, 15}, {-76, y1, z1})};
  wall.lower = Eigen::Vector3d(x0, y0, z0);
  wall.upper = Eigen::Vector3d(x1, y1, z1);
  o.obstacles = {wall};
  Obstacle later = wall;  // standing for part of the plan only
  later.t_begin = 20.0;
  later.t_end = 40.0;
  o.obstacles.push_back(later);
  o.geofence.region = BoxPiece({-200, -200, 0}, {200, 200, 50});
  for (unsigned seed : {1u, 2u}) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, seed);
    ExpectSameForAnyThreadCount(deformation_, params, o);
    const PlanCertificate c = CertifyPlan(deformation_, params, o);
    EXPECT_GT(c.obstacle_candidates, 0);  // the wall was examined
    EXPECT_GE(c.worst_obstacle, 0);
  }
}

TEST(PlanCertificate, ThousandAgentsSameAnswerForAnyThreadCount) {
  auto team = std::make_shared<Team>(testing::GridTeamSpec(1000));
  ASSERT_EQ(team->size(), 1000);
  Deformation deformation(team, std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60),
                          BSplineBasis::Uniform(5, 16, 0, 60));
  PlanCertificateOptions o;
  o.segment_s = 0.25;
  ExpectSameForAnyThreadCount(deformation, RandomFeasibleParameters(deformation, 3), o);
}

}  // namespace
}  // namespace dcdc
