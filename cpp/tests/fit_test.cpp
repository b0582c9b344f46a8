#include "dcdc/fit.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "../src/fit_coordinates.hpp"
#include "../src/fit_costs.hpp"
#include "../src/fit_lowrank.hpp"
#include "test_teams.hpp"

namespace dcdc {
namespace {

using testing::PaperTeamSpec;
using testing::RandomFeasibleParameters;

class PaperFit : public ::testing::Test {
 protected:
  PaperFit()
      : team_(std::make_shared<Team>(PaperTeamSpec())),
        path_(std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60)),
        deformation_(team_, path_, BSplineBasis::Uniform(5, 16, 0, 60)) {}

  // The paper's Fig. 1(b): agent 9 alone moves toward leader 2 from t = 25
  // to 35 s (reachable: beta_92 = 0.6 puts it at 0.4 p5 + 0.6 p2).
  static ShapeTarget AgentNineSlides() {
    ShapeTarget target;
    target.agents = {8};
    target.positions = Eigen::Matrix3Xd(3, 1);
    target.positions.col(0) = Eigen::Vector3d(0.4 * -13 + 0.6 * -26, 0.4 * 7.5 + 0.6 * -15, 0);
    target.t_begin = 25;
    target.t_end = 35;
    target.samples = 11;
    target.weight = 10;
    return target;
  }

  // Agent 9 within 5 cm of the target over its window, the team's centroid
  // still on the path.
  void ExpectAgentNineSlid(const FitReport& report, const ShapeTarget& target) const {
    std::vector<Eigen::Matrix3Xd> p;
    for (double t : {25.0, 30.0, 35.0}) {
      deformation_.Evaluate(report.params, t, 0, &p);
      const Eigen::Vector3d want = path_->Position(t) + target.positions.col(0);
      EXPECT_LT((p[0].col(8) - want).norm(), 0.05) << "t = " << t;
    }
    EXPECT_LT(report.paper_loss_after, 1e-6);
  }

  static FitOptions PaperLossOnly() {
    FitOptions o;
    o.smoothness_weight = 0;
    o.reference_weight = 0;
    return o;
  }

  // Bounds and sum at `count` random times in [t0, tf].
  void ExpectFeasibleAtRandomTimes(const Eigen::VectorXd& params, int count) const {
    std::mt19937 rng(17);
    std::uniform_real_distribution<double> time(0.0, 60.0);
    double worst = 0;
    for (int k = 0; k < count; ++k) {
      const double t = time(rng);
      const Eigen::VectorXd alphas = deformation_.Alphas(params, t);
      worst = std::max({worst, 0.5 - alphas.minCoeff(), alphas.maxCoeff() - 1.0});
      const auto betas = deformation_.Betas(params, t);
      for (size_t f = 0; f < betas.size(); ++f) {
        const Agent& a = team_->agent(team_->followers()[f]);
        worst = std::max({worst, std::abs(betas[f].sum() - 1.0), a.beta_min - betas[f].minCoeff(),
                          betas[f].maxCoeff() - a.beta_max});
      }
    }
    EXPECT_LE(worst, 1e-12);
  }

  std::shared_ptr<Team> team_;
  std::shared_ptr<EllipsePath> path_;
  Deformation deformation_;
};

TEST_F(PaperFit, PaperLossBelow1e10FromRandomAdmissibleStarts) {
  for (unsigned seed : {1u, 2u, 3u}) {
    const Eigen::VectorXd start = RandomFeasibleParameters(deformation_, seed);
    const FitReport report = Fit(deformation_, start, PaperLossOnly());
    EXPECT_TRUE(report.converged) << report.message;
    EXPECT_GT(report.paper_loss_before, 1e-3) << "seed " << seed;
    EXPECT_LT(report.paper_loss_after, 1e-10) << "seed " << seed << ": " << report.message;
    EXPECT_LE(report.max_constraint_violation, 1e-12);
    ExpectFeasibleAtRandomTimes(report.params, 10000);
  }
}

TEST_F(PaperFit, ReportIsConsistent) {
  const FitOptions options;  // every default term on
  const FitReport report = Fit(deformation_, RandomFeasibleParameters(deformation_, 7), options);
  ASSERT_EQ(report.terms.size(), 3u);  // paper_loss, smoothness, reference (no targets)
  EXPECT_EQ(report.terms[0].name, "paper_loss");
  EXPECT_EQ(report.terms[2].name, "reference");
  // The fit's grid (34 times) and the report's (601) see nearly the same loss.
  EXPECT_NEAR(report.terms[0].before, report.paper_loss_before, 0.05 * report.paper_loss_before);
  for (const TermCost& term : report.terms) EXPECT_GT(term.before, 0.0) << term.name;
  EXPECT_LT(report.cost_after, 1e-6 * report.cost_before);
  EXPECT_EQ(report.method, "ceres");
  EXPECT_EQ(report.linear_solver, "lowrank");
  EXPECT_GT(report.iterations, 0);
  EXPECT_NEAR(report.paper_loss_after, PaperLoss(deformation_, report.params, 601), 1e-15);
  // Paper loss: 34 automatic samples x 2 axes (z is zero for this planar
  // team); smoothness: 14 second differences x (3 alphas + 12 x 2 betas);
  // reference: 16 control points x 27 weights.
  EXPECT_EQ(report.num_residuals, 34 * 2 + 14 * 27 + 16 * 27);
}

TEST_F(PaperFit, StartingAtTheOptimumEndsAtOnce) {
  // The reference weights give this symmetric team zero paper loss and zero
  // regularisation: nothing to do.
  const FitReport report = Fit(deformation_, deformation_.ReferenceParameters(), FitOptions());
  EXPECT_TRUE(report.converged);
  EXPECT_EQ(report.iterations, 0);
  EXPECT_LT(report.cost_after, 1e-20);
}

TEST_F(PaperFit, ShapeTargetIsMet) {
  FitOptions options;
  const ShapeTarget target = AgentNineSlides();
  options.targets = {target};
  const FitReport report = Fit(deformation_, deformation_.ReferenceParameters(), options);
  ASSERT_TRUE(report.converged) << report.message;
  ExpectAgentNineSlid(report, target);
  ExpectFeasibleAtRandomTimes(report.params, 2000);
}

TEST_F(PaperFit, UnreachableTargetGivesAnHonestReport) {
  FitOptions options;
  ShapeTarget target;
  target.agents = {8};
  target.positions = Eigen::Matrix3Xd::Zero(3, 1);
  target.positions.col(0) = Eigen::Vector3d(80, 80, 0);  // far outside the hull
  target.t_begin = target.t_end = 30;
  options.targets = {target};
  const FitReport report = Fit(deformation_, deformation_.ReferenceParameters(), options);
  ASSERT_EQ(report.terms[1].name, "targets");
  EXPECT_GT(report.terms[1].after, 100.0);  // still far: the report shows it
  EXPECT_LT(report.terms[1].after, report.terms[1].before);
  EXPECT_LE(report.max_constraint_violation, 1e-12);
}

TEST_F(PaperFit, BadInputIsRejectedBeforeCeres) {
  FitOptions options;
  Eigen::VectorXd start = deformation_.ReferenceParameters();
  EXPECT_THROW(Fit(deformation_, Eigen::VectorXd::Zero(5), options), std::invalid_argument);
  start[deformation_.beta_index(8, 0, 3)] = 0.9;
  try {
    Fit(deformation_, start, options);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("violate"), std::string::npos) << e.what();
  }
  start = deformation_.ReferenceParameters();
  start[0] = NAN;
  EXPECT_THROW(Fit(deformation_, start, options), std::invalid_argument);
  start = deformation_.ReferenceParameters();

  FitOptions bad = options;
  bad.paper_loss_weight = -1;
  EXPECT_NE(bad.IsValid(deformation_).find("paper_loss weight = -1"), std::string::npos);
  EXPECT_THROW(Fit(deformation_, start, bad), std::invalid_argument);
  bad = options;
  ShapeTarget target;
  target.agents = {40};
  target.positions = Eigen::Matrix3Xd::Zero(3, 1);
  target.t_begin = 50;
  target.t_end = 70;
  target.samples = 3;
  bad.targets = {target};
  const std::string why = bad.IsValid(deformation_);
  EXPECT_NE(why.find("agent 41 is not in the team"), std::string::npos) << why;
  EXPECT_NE(why.find("[50, 70] s must lie in [0, 60] s"), std::string::npos) << why;
  bad = options;
  bad.paper_loss_weight = bad.smoothness_weight = bad.reference_weight = 0;
  EXPECT_NE(bad.IsValid(deformation_).find("nothing to fit"), std::string::npos);
  bad = options;
  bad.linear_solver = "magic";
  EXPECT_THROW(Fit(deformation_, start, bad), std::invalid_argument);
  bad = options;
  bad.smoothness_order = 0;
  EXPECT_THROW(Fit(deformation_, start, bad), std::invalid_argument);
}

// smoothness = 1e308 overflowed the smoothness residuals' scale to infinity
// (sqrt(w h) / h^m), so every residual was NaN, and the low-rank solver
// read the Jacobian Ceres had not written: a segmentation fault.
TEST_F(PaperFit, OverflowingWeightIsRefusedNotACrash) {
  const Eigen::VectorXd start = deformation_.ReferenceParameters();
  for (double w : {1e308, 1e13, kMaxTermWeight * 2}) {
    FitOptions bad;
    bad.smoothness_weight = w;
    const std::string why = bad.IsValid(deformation_);
    EXPECT_NE(why.find("smoothness weight"), std::string::npos) << why;
    EXPECT_NE(why.find("[0, 1e+12]"), std::string::npos) << why;
    EXPECT_THROW(Fit(deformation_, start, bad), std::invalid_argument);
    bad = FitOptions();
    ShapeTarget target = AgentNineSlides();
    target.weight = w;
    bad.targets = {target};
    EXPECT_NE(bad.IsValid(deformation_).find("target 1 weight"), std::string::npos);
  }
  FitOptions largest;
  largest.smoothness_weight = kMaxTermWeight;
  largest.max_iterations = 5;
  const FitReport report = Fit(deformation_, start, largest);
  EXPECT_TRUE(report.params.allFinite());
  EXPECT_TRUE(std::isfinite(report.cost_after));
}

// r(x) = x - 2 on one coordinate in [0, 3], whose residual (or only its
// Jacobian) is NaN beyond x = 1.5, or everywhere.
class NanBeyond final : public ceres::SizedCostFunction<1, 1> {
 public:
  NanBeyond(double limit, bool jacobian_only) : limit_(limit), jacobian_only_(jacobian_only) {}
  bool Evaluate(double const* const* x, double* r, double** jacobians) const override {
    const bool beyond = x[0][0] > limit_;
    r[0] = beyond && !jacobian_only_ ? NAN : x[0][0] - 2.0;
    if (jacobians != nullptr && jacobians[0] != nullptr) jacobians[0][0] = beyond ? NAN : 1.0;
    return true;
  }

 private:
  double limit_;
  bool jacobian_only_;
};

internal::LowRankSummary SolveOne(double limit, bool jacobian_only, Eigen::VectorXd* u) {
  ceres::Problem problem;
  *u = Eigen::VectorXd::Zero(1);
  const ceres::ResidualBlockId id =
      problem.AddResidualBlock(new NanBeyond(limit, jacobian_only), nullptr, u->data());
  const auto go_on = [](int, double) { return ceres::SOLVER_CONTINUE; };
  return internal::SolveLowRank(problem, {u->data()}, {1}, {}, {}, {id}, *u, Eigen::VectorXd::Zero(1),
                                Eigen::VectorXd::Constant(1, 3.0), internal::LowRankOptions(), go_on);
}

TEST(LowRankSolver, NonFiniteResidualsEndTheSolveInsteadOfCrashing) {
  Eigen::VectorXd u;
  // NaN at the start: a failure, the start untouched.
  internal::LowRankSummary summary = SolveOne(-1.0, false, &u);
  EXPECT_EQ(summary.termination, ceres::FAILURE);
  EXPECT_NE(summary.message.find("not finite"), std::string::npos) << summary.message;
  EXPECT_EQ(u[0], 0.0);
  // NaN cost beyond 1.5: the full step to 2 is rejected, shorter ones are
  // taken, and the solve ends at a finite point.
  summary = SolveOne(1.5, false, &u);
  EXPECT_NE(summary.termination, ceres::FAILURE) << summary.message;
  EXPECT_TRUE(u.allFinite());
  EXPECT_LE(u[0], 1.5);
  EXPECT_GT(u[0], 1.0);
  // A finite cost but a NaN Jacobian beyond 1.5: the step to 2 is taken,
  // then the solve stops at the last good point with a failure.
  summary = SolveOne(1.5, true, &u);
  EXPECT_EQ(summary.termination, ceres::FAILURE);
  EXPECT_NE(summary.message.find("Jacobian is not finite"), std::string::npos) << summary.message;
  EXPECT_EQ(u[0], 0.0);
}

TEST(Fit, FollowerWithManyLeaders) {
  // 70 primary leaders on a circle lead one follower at the centre: a weight
  // group of 70 (larger than any fixed scratch buffer).
  TeamSpec spec;
  for (int k = 0; k < 69; ++k) {
    const double angle = 2 * M_PI * k / 69;
    spec.agents.push_back(testing::Leader(k + 1, 40 * std::cos(angle), 40 * std::sin(angle)));
    spec.boundary_leaders.push_back(k + 1);
  }
  spec.agents.push_back(testing::Leader(70, 0, 0));
  spec.core_leader = 70;
  AgentSpec follower;
  follower.id = 71;
  follower.has_reference = true;
  follower.reference = Eigen::Vector3d(3, 2, 0);
  for (int k = 1; k <= 70; ++k) follower.leaders.push_back(k);
  spec.agents.push_back(follower);
  spec.follower_layers = {{{71}, 0.0, 0.5}};
  auto team = std::make_shared<Team>(spec);
  auto path = std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60);
  Deformation deformation(team, path, BSplineBasis::Uniform(5, 6, 0, 60));
  FitOptions options;
  options.max_iterations = 10;
  const FitReport report = Fit(deformation, deformation.ReferenceParameters(), options);
  EXPECT_LT(report.paper_loss_after, report.paper_loss_before);
  EXPECT_LE(report.max_constraint_violation, 1e-12);
}

TEST_F(PaperFit, ProgressCallbackCanStopTheFit) {
  FitOptions options = PaperLossOnly();
  int calls = 0;
  options.progress = [&calls](int, double) { return ++calls < 2; };
  const FitReport report = Fit(deformation_, RandomFeasibleParameters(deformation_, 9), options);
  EXPECT_EQ(report.termination, "aborted");
  EXPECT_FALSE(report.converged);
  EXPECT_EQ(calls, 2);
}

class LargeSolvers : public PaperFit, public ::testing::WithParamInterface<const char*> {};

TEST_P(LargeSolvers, MeetTheShapeTargetToo) {
  // The other solvers (LM with the low-rank step; dogleg with dense QR) on
  // the ShapeTargetIsMet problem.
  FitOptions options;
  options.linear_solver = GetParam();
  const ShapeTarget target = AgentNineSlides();
  options.targets = {target};
  const FitReport report = Fit(deformation_, deformation_.ReferenceParameters(), options);
  EXPECT_EQ(report.linear_solver, GetParam());
  ExpectAgentNineSlid(report, target);
  EXPECT_LE(report.max_constraint_violation, 1e-12);
}

INSTANTIATE_TEST_SUITE_P(Fit, LargeSolvers, ::testing::Values("lowrank", "dense_qr"));

TEST_F(PaperFit, LowRankStepReachesTheDenseOptimum) {
  // Same objective, from the same random start: the low-rank LM step and
  // dogleg with dense normal equations end at the same cost.
  FitOptions options;
  const Eigen::VectorXd start = RandomFeasibleParameters(deformation_, 21);
  const FitReport dense = Fit(deformation_, start, options);
  options.linear_solver = "lowrank";
  const FitReport lowrank = Fit(deformation_, start, options);
  EXPECT_TRUE(lowrank.converged) << lowrank.message;
  EXPECT_NEAR(lowrank.cost_after, dense.cost_after, 1e-6 * dense.cost_before);
  EXPECT_LT(lowrank.paper_loss_after, 1e-10);
  EXPECT_LE(lowrank.max_constraint_violation, 1e-12);
}

// The fit's coordinates u of every parameter block of `support`, from the
// weights x.
std::vector<Eigen::VectorXd> SupportBlocks(const Deformation& deformation,
                                           const internal::Support& support,
                                           const Eigen::VectorXd& x) {
  const int n = deformation.basis().num_control_points();
  std::vector<Eigen::VectorXd> blocks;
  for (const auto& e : support.entries()) {
    if (e.kind == internal::SupportEntry::kCore || e.fixed) continue;
    if (e.kind == internal::SupportEntry::kBoundary) {
      blocks.push_back(x.segment(deformation.alpha_offset(e.slot), n));
    } else {
      const Agent& a = deformation.team().agent(e.agent);
      const int m = static_cast<int>(a.leaders.size());
      Eigen::VectorXd u(n * (m - 1));
      for (int c = 0; c < n; ++c) {
        internal::SFromGroup(&x[deformation.beta_group(e.agent, c)], m, a.beta_min, a.beta_max,
                             &u[c * (m - 1)]);
      }
      blocks.push_back(u);
    }
  }
  return blocks;
}

// A cost function's residuals at `blocks` and its Jacobian against central
// differences: the largest difference and the largest Jacobian entry.
struct JacobianCheck {
  Eigen::VectorXd residuals;
  double worst = 0, largest = 0;
};

JacobianCheck CheckJacobian(const ceres::CostFunction& cost, std::vector<Eigen::VectorXd> blocks) {
  const int rows = cost.num_residuals();
  std::vector<const double*> pointers;
  for (auto& b : blocks) pointers.push_back(b.data());
  std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jac;
  for (auto& b : blocks) jac.emplace_back(rows, b.size());
  std::vector<double*> jac_pointers;
  for (auto& j : jac) jac_pointers.push_back(j.data());
  JacobianCheck out;
  out.residuals.resize(rows);
  EXPECT_TRUE(cost.Evaluate(pointers.data(), out.residuals.data(), jac_pointers.data()));
  const double h = 1e-6;
  for (size_t b = 0; b < blocks.size(); ++b) {
    for (Eigen::Index j = 0; j < blocks[b].size(); ++j) {
      Eigen::VectorXd plus(rows), minus(rows);
      blocks[b][j] += h;
      cost.Evaluate(pointers.data(), plus.data(), nullptr);
      blocks[b][j] -= 2 * h;
      cost.Evaluate(pointers.data(), minus.data(), nullptr);
      blocks[b][j] += h;
      const Eigen::VectorXd fd = (plus - minus) / (2 * h);
      out.worst = std::max(out.worst, (fd - jac[b].col(j)).lpNorm<Eigen::Infinity>());
      out.largest = std::max(out.largest, jac[b].col(j).lpNorm<Eigen::Infinity>());
    }
  }
  return out;
}

TEST_F(PaperFit, FunctionalCostJacobianMatchesFiniteDifferences) {
  // The paper-loss residual at t = 21.3 s, a single-agent residual and an
  // obstacle's hinge on that agent, in the fit's coordinates u.
  const Eigen::VectorXd x = RandomFeasibleParameters(deformation_, 8);
  const BSplineBasis& basis = deformation_.basis();
  Eigen::MatrixXd local(1, 6);
  const double t = 21.3;
  const int first = basis.Evaluate(t, 0, local);
  std::vector<Eigen::Matrix3Xd> p;
  deformation_.Evaluate(x, t, 0, &p);
  const Eigen::Vector3d agent = p[0].col(8);
  // A box around agent 9 (index 8), off-centre so one face is nearest: the
  // hinge is active (the agent is inside) and smooth there.
  ClearanceTerm box;
  box.pieces.resize(1);
  box.pieces[0].directions.resize(3, 6);
  box.pieces[0].support.resize(6);
  const Eigen::Vector3d centre = agent + Eigen::Vector3d(0.4, -0.2, 0.1);
  for (int a = 0; a < 3; ++a) {
    box.pieces[0].directions.col(2 * a) = Eigen::Vector3d::Unit(a);
    box.pieces[0].directions.col(2 * a + 1) = -Eigen::Vector3d::Unit(a);
    box.pieces[0].support[2 * a] = centre[a] + 1.0;
    box.pieces[0].support[2 * a + 1] = 1.0 - centre[a];
  }
  box.margin_m = 2.0;
  struct Case {
    std::vector<std::pair<int, double>> outputs;
    std::shared_ptr<const internal::OutputMap> map;
  };
  const Eigen::Vector3d d = path_->Position(t);
  const std::vector<Case> cases = {
      {{{7, 1 / 9.0}, {8, 1 / 9.0}, {9, 1 / 9.0}, {10, 1 / 9.0}, {11, 1 / 9.0},
        {12, 1 / 9.0}, {13, 1 / 9.0}, {14, 1 / 9.0}, {15, 1 / 9.0}},
       std::make_shared<const internal::AxesMap>(d, std::array<bool, 3>{true, true, true})},
      {{{8, 1.0}}, std::make_shared<const internal::AxesMap>(d, std::array<bool, 3>{true, true, true})},
      {{{8, 1.0}}, std::make_shared<const internal::ClearanceMap>(box)}};
  for (const Case& test : cases) {
    auto support = std::make_shared<const internal::Support>(*team_, test.outputs);
    internal::FunctionalCost cost(*team_, support, 16, first, local.row(0).transpose(), d, test.map,
                                  0.7, std::vector<int>(support->num_blocks(), 0), nullptr);
    const std::vector<Eigen::VectorXd> blocks = SupportBlocks(deformation_, *support, x);
    ASSERT_EQ(static_cast<int>(blocks.size()), support->num_blocks());
    const JacobianCheck check = CheckJacobian(cost, blocks);
    EXPECT_GT(check.residuals.lpNorm<Eigen::Infinity>(), 0.0);  // the hinge is active
    EXPECT_GT(check.largest, 0.1);
    EXPECT_LT(check.worst, 1e-7 * check.largest);
  }
}

TEST_F(PaperFit, FeasibilityCostJacobianMatchesFiniteDifferences) {
  // Limits tight enough that all three hinges are active on the paper's
  // 60 s lap (|v| up to 10.5 m/s, 2 degrees of tilt, thrust below weight),
  // with linear and quadratic drag, for a boundary leader (index 1), a
  // layer-2 follower of 2 leaders (4) and agent 9 (8, led by 5 and 2), at
  // two times.
  const Eigen::VectorXd x = RandomFeasibleParameters(deformation_, 8);
  const BSplineBasis& basis = deformation_.basis();
  FeasibilityTerm term;
  term.tilt_max_rad = 2.0 * M_PI / 180.0;
  term.thrust_max_n = 5.0;
  term.speed_max_mps = 1.0;
  term.mass_kg = 1.0;
  term.drag_linear = Eigen::Vector3d(1.0, 0.8, 1.2);
  term.drag_quadratic = Eigen::Vector3d(0.02, 0.03, 0.01);
  for (const int agent : {1, 4, 8}) {
    for (const double t : {21.3, 47.9}) {
      Eigen::MatrixXd local(3, basis.degree() + 1);
      const int first = basis.Evaluate(t, 2, local);
      Eigen::Matrix3d path;
      path_->Evaluate(t, 2, path);
      auto support = std::make_shared<const internal::Support>(
          *team_, std::vector<std::pair<int, double>>{{agent, 1.0}});
      internal::FeasibilityCost cost(*team_, support, 16, first, local, path, term, 0.7,
                                     std::vector<int>(support->num_blocks(), 0), nullptr);
      const std::vector<Eigen::VectorXd> blocks = SupportBlocks(deformation_, *support, x);
      ASSERT_EQ(static_cast<int>(blocks.size()), support->num_blocks());
      const JacobianCheck check = CheckJacobian(cost, blocks);
      // The residuals are the hinges of the agent's own velocity and
      // acceleration, as Deformation::Evaluate gives them.
      std::vector<Eigen::Matrix3Xd> p;
      deformation_.Evaluate(x, t, 2, &p);
      Eigen::Vector3d want;
      double gradient[18];
      internal::FeasibilityCost::Hinges(term, p[1].col(agent), p[2].col(agent), want.data(), gradient);
      EXPECT_LT((check.residuals - 0.7 * want).norm(), 1e-12 * want.norm());
      EXPECT_GT(check.residuals.minCoeff(), 0.0) << "agent " << agent + 1 << " t " << t;  // all active
      EXPECT_GT(check.largest, 0.01) << "agent " << agent + 1;
      EXPECT_LT(check.worst, 1e-6 * check.largest) << "agent " << agent + 1 << " t " << t;
    }
  }
}

TEST(FeasibilityHinges, TiltHingeIsPositiveExactlyBeyondTheTiltLimit) {
  // No drag, v = 0: f = a + g e3; the hinge is positive iff the angle of f
  // from e3 exceeds the limit. Thrust and speed hinges likewise.
  FeasibilityTerm term;
  term.tilt_max_rad = 0.6;
  term.thrust_max_n = 15.0;
  term.mass_kg = 1.2;
  term.speed_max_mps = 3.0;
  std::mt19937 rng(3);
  std::normal_distribution<double> normal(0.0, 8.0);
  int beyond = 0;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d a(normal(rng), normal(rng), normal(rng));
    const Eigen::Vector3d v(normal(rng) / 4, normal(rng) / 4, normal(rng) / 4);
    Eigen::Vector3d r;
    double gradient[18];
    internal::FeasibilityCost::Hinges(term, v, a, r.data(), gradient);
    const Eigen::Vector3d f = a + Eigen::Vector3d(0, 0, term.gravity_mps2);
    const double angle = std::acos(f.z() / f.norm());
    ASSERT_EQ(r[0] > 0, angle > term.tilt_max_rad) << "angle " << angle;
    ASSERT_NEAR(r[1], std::max(0.0, f.norm() - term.thrust_max_n / term.mass_kg), 1e-12);
    ASSERT_NEAR(r[2], std::max(0.0, v.norm() - term.speed_max_mps), 1e-12);
    beyond += r[0] > 0;
  }
  EXPECT_GT(beyond, 100);
  EXPECT_LT(beyond, 1900);
}

TEST(FitCoordinates, EveryBoxPointGivesFeasibleWeightsAndTheMapInverts) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 3000; ++trial) {
    const int m = 2 + trial % 6;
    const double lo = 0.05, hi = 0.6;
    std::vector<double> s(m - 1), beta(m), back(m - 1), again(m);
    for (double& v : s) v = trial % 7 == 0 ? std::round(unit(rng)) : unit(rng);  // corners too
    internal::GroupFromS(s.data(), m, lo, hi, beta.data(), nullptr);
    double sum = 0;
    for (double b : beta) {
      ASSERT_GE(b, lo);
      ASSERT_LE(b, hi);
      sum += b;
    }
    ASSERT_NEAR(sum, 1.0, 1e-15 * m);
    internal::SFromGroup(beta.data(), m, lo, hi, back.data());
    internal::GroupFromS(back.data(), m, lo, hi, again.data(), nullptr);
    for (int j = 0; j < m; ++j) ASSERT_NEAR(again[j], beta[j], 1e-14);
  }
}

TEST(FitCoordinates, GroupJacobianMatchesFiniteDifferences) {
  const int m = 4;
  const double lo = 0.1, hi = 0.5;
  const std::vector<double> u = {0.3, 0.6, 0.7};
  std::vector<double> beta(m), jac(m * (m - 1));
  internal::GroupFromS(u.data(), m, lo, hi, beta.data(), jac.data());
  for (int c = 0; c < m - 1; ++c) {
    std::vector<double> plus = u, minus = u, bp(m), bm(m);
    plus[c] += 1e-6;
    minus[c] -= 1e-6;
    internal::GroupFromS(plus.data(), m, lo, hi, bp.data(), nullptr);
    internal::GroupFromS(minus.data(), m, lo, hi, bm.data(), nullptr);
    for (int j = 0; j < m; ++j) {
      EXPECT_NEAR(jac[j * (m - 1) + c], (bp[j] - bm[j]) / 2e-6, 1e-8) << j << "," << c;
    }
  }
}

TEST_F(PaperFit, BaselineDescendsAndExactProjectionStaysFeasible) {
  const Eigen::VectorXd start = RandomFeasibleParameters(deformation_, 6);
  BaselineOptions options;
  options.epochs = 200;
  options.learning_rate = 1e-4;
  const FitReport exact = FitBaseline(deformation_, start, options);
  EXPECT_EQ(exact.method, "sgd");
  EXPECT_LT(exact.paper_loss_after, exact.paper_loss_before);
  EXPECT_LE(exact.max_constraint_violation, 1e-12);
  EXPECT_NEAR(exact.paper_loss_before, PaperLoss(deformation_, start, 601), 1e-12);
  EXPECT_NEAR(exact.paper_loss_after, PaperLoss(deformation_, exact.params, 601), 1e-12);
  options.exact_projection = false;
  const FitReport clamp = FitBaseline(deformation_, start, options);
  EXPECT_LT(clamp.paper_loss_after, clamp.paper_loss_before);
  EXPECT_EQ(clamp.linear_solver, "clamp");
  BaselineOptions bad;
  bad.learning_rate = 0;
  EXPECT_THROW(FitBaseline(deformation_, start, bad), std::invalid_argument);
}

TEST_F(PaperFit, BaselineGradientMatchesFiniteDifferences) {
  // One epoch with learning rate h moves x by -h * gradient before the
  // projection; from an interior point with a tiny rate no bound is hit, so
  // the loss drop matches h |gradient|^2 to first order.
  const Eigen::VectorXd start = RandomFeasibleParameters(deformation_, 12);
  BaselineOptions options;
  options.epochs = 1;
  options.samples = 101;
  options.learning_rate = 1e-7;
  const FitReport step = FitBaseline(deformation_, start, options);
  const Eigen::VectorXd moved = step.params - start;
  // Finite-difference directional derivative along the step.
  const double h = 1e-3;
  const double fd = (PaperLoss(deformation_, start + h * moved, 101) -
                     PaperLoss(deformation_, start - h * moved, 101)) / (2 * h);
  // The step is -lr * P(gradient), P the tangent projection, so dLoss = -|P g|^2 lr.
  EXPECT_LT(fd, 0.0);
  EXPECT_NEAR(fd, -moved.squaredNorm() / options.learning_rate, 1e-6 * std::abs(fd));
}

}  // namespace
}  // namespace dcdc
