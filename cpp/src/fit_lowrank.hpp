// Internal to the fit: a Levenberg-Marquardt solver for large teams that
// uses the structure of the fit's normal equations (Ceres' CGNR, which does
// not, took 13 s at N = 1000 where this takes under 1 s).
//
// The residuals split in two: the functional ones (the paper's loss and the
// shape targets, a few rows per time sample, each touching many weights) and
// the separable ones (smoothness and the pull to the reference, each
// touching one weight's block). So J^T J = S + Jf^T Jf with S block diagonal
// (one block per weight) and Jf of few rows r. Each step solves
//   (S + mu D + Jf^T Jf) delta = -g
// by the Woodbury identity: with A = S + mu D (factored block by block),
//   delta = z - Y (I + Jf Y)^{-1} Jf z,  z = -A^{-1} g,  Y = A^{-1} Jf^T,
// which costs O(P r^2) for P unknowns, linear in the team's size. Hinge
// rows (the clearance penalties: zero while a vehicle keeps its margin)
// join Jf only where they are active. Ceres
// evaluates every residual and Jacobian; the steps, box bounds (a step is
// clipped onto the box) and the trust-region update are here.
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

namespace dcdc::internal {

struct LowRankOptions {
  int max_iterations = 200;
  double function_tolerance = 1e-7;
  double gradient_tolerance = 1e-16;
  double parameter_tolerance = 1e-14;
};

struct LowRankSummary {
  ceres::TerminationType termination = ceres::NO_CONVERGENCE;
  int iterations = 0;
  double final_cost = 0.0;  // Ceres convention: half the sum of squares
  std::string message;
};

// blocks: every parameter block, in u order, sizes `sizes`; lower/upper: the
// box of each coordinate. callback(iteration, cost) as Ceres' iteration
// callbacks (SOLVER_CONTINUE, SOLVER_ABORT, SOLVER_TERMINATE_SUCCESSFULLY).
LowRankSummary SolveLowRank(ceres::Problem& problem, const std::vector<double*>& blocks,
                            const std::vector<int>& sizes,
                            const std::vector<ceres::ResidualBlockId>& functional,
                            const std::vector<ceres::ResidualBlockId>& hinges,
                            const std::vector<ceres::ResidualBlockId>& separable,
                            Eigen::VectorXd& u, const Eigen::VectorXd& lower,
                            const Eigen::VectorXd& upper, const LowRankOptions& options,
                            const std::function<ceres::CallbackReturnType(int, double)>& callback);

}  // namespace dcdc::internal
