#include "dcdc/deformation.hpp"

#include <gtest/gtest.h>

#include "test_teams.hpp"

namespace dcdc {
namespace {

using testing::PaperTeamSpec;
using testing::RandomFeasibleParameters;

class PaperDeformation : public ::testing::Test {
 protected:
  PaperDeformation()
      : team_(std::make_shared<Team>(PaperTeamSpec())),
        path_(std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 60)),
        deformation_(team_, path_, BSplineBasis::Uniform(5, 13, 0, 60)) {}

  Eigen::Matrix3Xd Positions(const Eigen::VectorXd& params, double t, int order = 0) const {
    std::vector<Eigen::Matrix3Xd> out;
    deformation_.Evaluate(params, t, order, &out);
    return out[order];
  }

  std::shared_ptr<Team> team_;
  std::shared_ptr<EllipsePath> path_;
  Deformation deformation_;
};

TEST_F(PaperDeformation, ParameterLayout) {
  // 3 alphas + 3 layer-2 followers x 2 + 9 layer-3 followers x 2 weights,
  // 13 control points each.
  EXPECT_EQ(deformation_.num_parameters(), (3 + 6 + 18) * 13);
  EXPECT_EQ(deformation_.MaxConstraintViolation(deformation_.ReferenceParameters()), 0.0);
}

TEST_F(PaperDeformation, ReferenceParametersTranslateRigidly) {
  const Eigen::VectorXd params = deformation_.ReferenceParameters();
  for (double t : {0.0, 12.5, 60.0}) {
    const Eigen::Matrix3Xd p = Positions(params, t);
    const Eigen::Vector3d d = path_->Position(t);
    for (int i = 0; i < 16; ++i) {
      EXPECT_LT((p.col(i) - (team_->agent(i).reference + d)).norm(), 1e-12) << "agent " << i + 1;
    }
  }
}

TEST_F(PaperDeformation, HandComputedPositions) {
  // alpha = 0.5 for every boundary leader, agent 9's weights (0.35 on agent
  // 5, 0.65 on agent 2), others at their reference 0.5 / 0.5; t = 15 s,
  // d = (0, 80, 10).
  Eigen::VectorXd params = deformation_.ReferenceParameters();
  for (int s = 0; s < 3; ++s) params.segment(deformation_.alpha_offset(s), 13).setConstant(0.5);
  for (int c = 0; c < 13; ++c) {
    params[deformation_.beta_index(8, 0, c)] = 0.35;
    params[deformation_.beta_index(8, 1, c)] = 0.65;
  }
  const Eigen::Matrix3Xd p = Positions(params, 15.0);
  const Eigen::Vector3d d(0, 80, 10);
  // p1 = 0.5 (0, 30) + d, p2 = 0.5 (-26, -15) + d = (-13, 72.5, 10).
  EXPECT_LT((p.col(0) - Eigen::Vector3d(0, 95, 10)).norm(), 1e-11);
  EXPECT_LT((p.col(1) - Eigen::Vector3d(-13, 72.5, 10)).norm(), 1e-11);
  EXPECT_LT((p.col(3) - d).norm(), 1e-11);
  // p5 = (p1 + p2) / 2 = (-6.5, 83.75, 10).
  EXPECT_LT((p.col(4) - Eigen::Vector3d(-6.5, 83.75, 10)).norm(), 1e-11);
  // p9 = 0.35 p5 + 0.65 p2 = (-10.725, 76.4375, 10).
  EXPECT_LT((p.col(8) - Eigen::Vector3d(-10.725, 76.4375, 10)).norm(), 1e-11);
  // p8 = (p5 + p1) / 2 = (-3.25, 89.375, 10).
  EXPECT_LT((p.col(7) - Eigen::Vector3d(-3.25, 89.375, 10)).norm(), 1e-11);
  // p11 = (p6 + p3) / 2, p6 = (p2 + p3) / 2 = (0, 72.5, 10) -> (6.5, 72.5, 10).
  EXPECT_LT((p.col(10) - Eigen::Vector3d(6.5, 72.5, 10)).norm(), 1e-11);
  // p16 = (p3 + p4) / 2 = (6.5, 76.25, 10).
  EXPECT_LT((p.col(15) - Eigen::Vector3d(6.5, 76.25, 10)).norm(), 1e-11);
}

TEST_F(PaperDeformation, TimeDerivativesMatchFiniteDifferences) {
  const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 11);
  const double h = 1e-4;
  for (double t : {3.3, 21.7, 47.0}) {
    for (int m = 1; m <= 4; ++m) {
      const Eigen::Matrix3Xd exact = Positions(params, t, m);
      const Eigen::Matrix3Xd fd =
          (Positions(params, t + h, m - 1) - Positions(params, t - h, m - 1)) / (2 * h);
      const double scale = 1.0 + exact.lpNorm<Eigen::Infinity>();
      EXPECT_LT((exact - fd).lpNorm<Eigen::Infinity>(), 1e-6 * scale)
          << "t = " << t << ", order " << m;
    }
  }
}

TEST_F(PaperDeformation, JacobianMatchesFiniteDifferences) {
  const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 5);
  const double h = 1e-6;
  for (int order = 0; order <= 4; ++order) {
    const double t = 7.9 + 9.0 * order;
    const Eigen::MatrixXd jac = Eigen::MatrixXd(deformation_.Jacobian(params, t, order));
    ASSERT_EQ(jac.rows(), 48);
    ASSERT_EQ(jac.cols(), deformation_.num_parameters());
    Eigen::MatrixXd fd(48, deformation_.num_parameters());
    for (int k = 0; k < deformation_.num_parameters(); ++k) {
      Eigen::VectorXd plus = params, minus = params;
      plus[k] += h;
      minus[k] -= h;
      const Eigen::Matrix3Xd diff = (Positions(plus, t, order) - Positions(minus, t, order)) / (2 * h);
      fd.col(k) = Eigen::Map<const Eigen::VectorXd>(diff.data(), 48);
    }
    const double scale = 1.0 + jac.lpNorm<Eigen::Infinity>();
    EXPECT_LT((jac - fd).lpNorm<Eigen::Infinity>(), 1e-6 * scale) << "order " << order;
    EXPECT_GT(jac.lpNorm<Eigen::Infinity>(), 0.0);
  }
}

TEST_F(PaperDeformation, FeasibleControlPointsKeepEveryWeightFeasibleAtEveryTime) {
  const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 3);
  ASSERT_LT(deformation_.MaxConstraintViolation(params), 1e-15);
  for (int k = 0; k <= 6000; ++k) {
    const double t = 60.0 * k / 6000.0;
    const Eigen::VectorXd alphas = deformation_.Alphas(params, t);
    EXPECT_GE(alphas.minCoeff(), 0.5 - 1e-14);
    EXPECT_LE(alphas.maxCoeff(), 1.0 + 1e-14);
    const auto betas = deformation_.Betas(params, t);
    for (size_t f = 0; f < betas.size(); ++f) {
      const Agent& a = team_->agent(team_->followers()[f]);
      EXPECT_NEAR(betas[f].sum(), 1.0, 1e-13);
      EXPECT_GE(betas[f].minCoeff(), a.beta_min - 1e-14);
      EXPECT_LE(betas[f].maxCoeff(), a.beta_max + 1e-14);
    }
  }
}

TEST_F(PaperDeformation, ConstraintViolationIsMeasured) {
  Eigen::VectorXd params = deformation_.ReferenceParameters();
  params[deformation_.beta_index(8, 0, 4)] = 0.30;  // below 0.35 and sum 0.8
  EXPECT_NEAR(deformation_.MaxConstraintViolation(params), 0.2, 1e-15);
  params = deformation_.ReferenceParameters();
  params[deformation_.alpha_offset(1) + 2] = 1.25;
  EXPECT_NEAR(deformation_.MaxConstraintViolation(params), 0.25, 1e-15);
}

TEST_F(PaperDeformation, ProjectToConstraintsRestoresFeasibility) {
  Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 4);
  const Eigen::VectorXd feasible = params;
  deformation_.ProjectToConstraints(&params);
  EXPECT_LT((params - feasible).norm(), 1e-15);  // feasible points stay put
  params[deformation_.alpha_offset(0) + 3] = 1.7;
  params[deformation_.beta_index(8, 0, 5)] = 0.9;  // (0.9, 0.4): off the capped simplex;
  params[deformation_.beta_index(8, 1, 5)] = 0.4;  // projection: shift 0.15, clip to (0.65, 0.35)
  Eigen::VectorXd clamped = params;
  deformation_.ProjectToConstraints(&params);
  EXPECT_LE(deformation_.MaxConstraintViolation(params), 1e-15);
  EXPECT_EQ(params[deformation_.alpha_offset(0) + 3], 1.0);
  EXPECT_DOUBLE_EQ(params[deformation_.beta_index(8, 0, 5)], 0.65);
  EXPECT_DOUBLE_EQ(params[deformation_.beta_index(8, 1, 5)], 0.35);
  deformation_.ProjectToConstraints(&clamped, false);  // clamp: (0.65, 0.4), sum 1.05
  EXPECT_EQ(clamped[deformation_.beta_index(8, 0, 5)], 0.65);
  EXPECT_EQ(clamped[deformation_.beta_index(8, 1, 5)], 0.4);
  EXPECT_NEAR(deformation_.MaxConstraintViolation(clamped), 0.05, 1e-12);
}

TEST_F(PaperDeformation, SampleFillsRowMajorBuffer) {
  const Eigen::VectorXd params = RandomFeasibleParameters(deformation_, 2);
  const Eigen::VectorXd times = (Eigen::VectorXd(3) << 0.0, 30.0, 60.0).finished();
  RowMatrixXd out(3, 48);
  deformation_.Sample(params, times, 1, out);
  const Eigen::Matrix3Xd v = Positions(params, 30.0, 1);
  for (int i = 0; i < 16; ++i) {
    EXPECT_EQ(out(1, 3 * i + 0), v(0, i));
    EXPECT_EQ(out(1, 3 * i + 2), v(2, i));
  }
}

TEST_F(PaperDeformation, RejectsBadInput) {
  EXPECT_THROW(deformation_.Evaluate(Eigen::VectorXd::Zero(3), 1.0, 0, nullptr),
               std::invalid_argument);
  std::vector<Eigen::Matrix3Xd> out;
  EXPECT_THROW(deformation_.Evaluate(deformation_.ReferenceParameters(), 61.0, 0, &out),
               std::out_of_range);
  const auto short_path =
      std::make_shared<EllipsePath>(100, 80, 60, Eigen::Vector3d(0, 0, 10), 0, 30);
  EXPECT_THROW(Deformation(team_, short_path, BSplineBasis::Uniform(5, 13, 0, 60)),
               std::invalid_argument);
}

}  // namespace
}  // namespace dcdc
