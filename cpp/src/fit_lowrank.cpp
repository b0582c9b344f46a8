#include "fit_lowrank.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

namespace dcdc::internal {
namespace {

using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Linearisation {
  double cost = 0.0;          // half the sum of squares, both parts
  RowMatrix jf;               // r x P, dense
  std::vector<Eigen::MatrixXd> s;  // per block: Js_b^T Js_b
  Eigen::VectorXd gradient;   // J^T residuals
};

// Cost, and (if asked) residuals and Jacobian as CRS, of some residual
// blocks; NaN when a residual or Jacobian entry is not finite (Ceres'
// Evaluate then fails and leaves its outputs unset or partial).
double EvaluatePart(ceres::Problem& problem, const std::vector<double*>& blocks,
                    const std::vector<ceres::ResidualBlockId>& ids,
                    std::vector<double>* residuals = nullptr,
                    ceres::CRSMatrix* jacobian = nullptr) {
  if (residuals != nullptr) residuals->clear();
  if (jacobian != nullptr) *jacobian = ceres::CRSMatrix();
  if (ids.empty()) return 0.0;
  ceres::Problem::EvaluateOptions options;
  options.parameter_blocks = blocks;
  options.residual_blocks = ids;
  double cost = 0.0;
  if (!problem.Evaluate(options, &cost, residuals, nullptr, jacobian) || !std::isfinite(cost)) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  if (residuals != nullptr &&
      !Eigen::Map<const Eigen::VectorXd>(residuals->data(), residuals->size()).allFinite()) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  if (jacobian != nullptr &&
      !Eigen::Map<const Eigen::VectorXd>(jacobian->values.data(), jacobian->values.size()).allFinite()) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return cost;
}

Linearisation Linearise(ceres::Problem& problem, const std::vector<double*>& blocks,
                        const std::vector<int>& block_of, const std::vector<int>& starts,
                        const std::vector<int>& sizes,
                        const std::vector<ceres::ResidualBlockId>& functional,
                        const std::vector<ceres::ResidualBlockId>& separable, int p) {
  Linearisation lin;
  std::vector<double> rf, rs;
  ceres::CRSMatrix jf, js;
  lin.cost = EvaluatePart(problem, blocks, functional, &rf, &jf) +
             EvaluatePart(problem, blocks, separable, &rs, &js);
  lin.gradient = Eigen::VectorXd::Zero(p);
  // Not finite: the residuals and Jacobians are not there to read (reading
  // them anyway was the segmentation fault of smoothness = 1e308).
  if (!std::isfinite(lin.cost)) return lin;
  lin.jf = RowMatrix::Zero(static_cast<Eigen::Index>(rf.size()), p);
  for (size_t row = 0; row < rf.size(); ++row) {
    for (int k = jf.rows[row]; k < jf.rows[row + 1]; ++k) {
      lin.jf(row, jf.cols[k]) = jf.values[k];
      lin.gradient[jf.cols[k]] += jf.values[k] * rf[row];
    }
  }
  lin.s.resize(sizes.size());
  for (size_t b = 0; b < sizes.size(); ++b) lin.s[b] = Eigen::MatrixXd::Zero(sizes[b], sizes[b]);
  for (size_t row = 0; row < rs.size(); ++row) {
    const int begin = js.rows[row], end = js.rows[row + 1];
    if (begin == end) continue;
    const int b = block_of[js.cols[begin]];  // a separable row touches one block
    for (int k = begin; k < end; ++k) {
      lin.gradient[js.cols[k]] += js.values[k] * rs[row];
      const int a = js.cols[k] - starts[b];
      for (int l = begin; l < end; ++l) {
        lin.s[b](a, js.cols[l] - starts[b]) += js.values[k] * js.values[l];
      }
    }
  }
  return lin;
}

// delta solving (S + mu D + Jf^T Jf) delta = -g by Woodbury; false if a
// factorisation fails.
bool Step(const Linearisation& lin, const std::vector<int>& starts, const std::vector<int>& sizes,
          const Eigen::VectorXd& diagonal, double mu, Eigen::VectorXd* delta) {
  const Eigen::Index r = lin.jf.rows();
  const Eigen::Index p = lin.gradient.size();
  Eigen::VectorXd z(p);
  RowMatrix y(p, r);  // A^{-1} Jf^T
  Eigen::MatrixXd capacitance = Eigen::MatrixXd::Identity(r, r);
  for (size_t b = 0; b < sizes.size(); ++b) {
    const int s0 = starts[b], n = sizes[b];
    Eigen::MatrixXd a = lin.s[b];
    a.diagonal() += mu * diagonal.segment(s0, n);
    Eigen::LLT<Eigen::MatrixXd> llt(a);
    if (llt.info() != Eigen::Success) return false;
    z.segment(s0, n) = -llt.solve(lin.gradient.segment(s0, n));
    if (r > 0) {
      const Eigen::MatrixXd jb = lin.jf.middleCols(s0, n);  // r x n
      const Eigen::MatrixXd yb = llt.solve(jb.transpose());  // n x r
      y.middleRows(s0, n) = yb;
      capacitance.noalias() += jb * yb;
    }
  }
  if (r == 0) {
    *delta = z;
    return true;
  }
  const Eigen::VectorXd jz = lin.jf * z;
  Eigen::LDLT<Eigen::MatrixXd> ldlt(capacitance);
  if (ldlt.info() != Eigen::Success) return false;
  *delta = z - y * ldlt.solve(jz);
  return delta->allFinite();
}

// The model's decrease at step d: -(g^T d + |Jf d|^2 / 2 + d^T S d / 2).
double PredictedDecrease(const Linearisation& lin, const std::vector<int>& starts,
                         const std::vector<int>& sizes, const Eigen::VectorXd& d) {
  double quadratic = (lin.jf * d).squaredNorm();
  for (size_t b = 0; b < sizes.size(); ++b) {
    const auto db = d.segment(starts[b], sizes[b]);
    quadratic += db.dot(lin.s[b] * db);
  }
  return -(lin.gradient.dot(d) + 0.5 * quadratic);
}

}  // namespace

LowRankSummary SolveLowRank(ceres::Problem& problem, const std::vector<double*>& blocks,
                            const std::vector<int>& sizes,
                            const std::vector<ceres::ResidualBlockId>& functional,
                            const std::vector<ceres::ResidualBlockId>& separable,
                            Eigen::VectorXd& u, const Eigen::VectorXd& lower,
                            const Eigen::VectorXd& upper, const LowRankOptions& options,
                            const std::function<ceres::CallbackReturnType(int, double)>& callback) {
  const int p = static_cast<int>(u.size());
  std::vector<int> starts(sizes.size()), block_of(p);
  for (size_t b = 0, s = 0; b < sizes.size(); s += sizes[b], ++b) {
    starts[b] = static_cast<int>(s);
    for (int k = 0; k < sizes[b]; ++k) block_of[s + k] = static_cast<int>(b);
  }
  std::vector<ceres::ResidualBlockId> all = functional;
  all.insert(all.end(), separable.begin(), separable.end());

  LowRankSummary summary;
  Linearisation lin = Linearise(problem, blocks, block_of, starts, sizes, functional, separable, p);
  summary.final_cost = lin.cost;
  if (!std::isfinite(lin.cost)) {
    summary.termination = ceres::FAILURE;
    summary.message = "the objective or its Jacobian is not finite (NaN or infinity) at the start";
    return summary;
  }
  double mu = -1.0, nu = 2.0;
  for (int iteration = 0;; ++iteration) {
    const ceres::CallbackReturnType verdict = callback(iteration, lin.cost);
    if (verdict == ceres::SOLVER_ABORT) {
      summary.termination = ceres::USER_FAILURE;
      summary.message = "stopped by the user";
      return summary;
    }
    if (verdict == ceres::SOLVER_TERMINATE_SUCCESSFULLY) {
      summary.termination = ceres::USER_SUCCESS;
      summary.message = "objective below the cost tolerance";
      return summary;
    }
    if (lin.gradient.lpNorm<Eigen::Infinity>() <= options.gradient_tolerance) {
      summary.termination = ceres::CONVERGENCE;
      summary.message = "gradient tolerance reached";
      return summary;
    }
    if (summary.iterations >= options.max_iterations) {
      summary.termination = ceres::NO_CONVERGENCE;
      summary.message = "maximum number of iterations reached: " + std::to_string(summary.iterations);
      return summary;
    }
    // Marquardt scaling: the diagonal of J^T J, floored.
    Eigen::VectorXd diagonal = lin.jf.colwise().squaredNorm().transpose();
    for (size_t b = 0; b < sizes.size(); ++b) {
      diagonal.segment(starts[b], sizes[b]) += lin.s[b].diagonal();
    }
    const double floor = 1e-12 * std::max(1e-300, diagonal.maxCoeff());
    diagonal = diagonal.cwiseMax(floor);
    if (mu < 0) mu = 1e-4;
    // Inner loop: grow the damping until a step decreases the cost.
    bool accepted = false;
    while (!accepted) {
      ++summary.iterations;
      Eigen::VectorXd delta;
      if (!Step(lin, starts, sizes, diagonal, mu, &delta)) {
        mu *= nu;
        nu *= 2;
        if (mu > 1e32) break;
        continue;
      }
      const Eigen::VectorXd old = u;
      u = (u + delta).cwiseMax(lower).cwiseMin(upper);
      const Eigen::VectorXd step = u - old;
      const double predicted = PredictedDecrease(lin, starts, sizes, step);
      const double cost = EvaluatePart(problem, blocks, all);
      const double rho = predicted > 0 ? (lin.cost - cost) / predicted : -1.0;
      if (std::isfinite(cost) && rho > 1e-3) {
        accepted = true;
        mu *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
        nu = 2.0;
        const double previous = lin.cost;
        Linearisation next = Linearise(problem, blocks, block_of, starts, sizes, functional, separable, p);
        if (!std::isfinite(next.cost)) {
          // The cost was finite there but the Jacobian is not: stay at the
          // last good point and say so.
          u = old;
          summary.termination = ceres::FAILURE;
          summary.message = "the Jacobian is not finite (NaN or infinity) after a step";
          return summary;
        }
        lin = std::move(next);
        summary.final_cost = lin.cost;
        if (previous - lin.cost <= options.function_tolerance * previous) {
          summary.termination = ceres::CONVERGENCE;
          summary.message = "function tolerance reached";
          callback(iteration + 1, lin.cost);
          return summary;
        }
        if (step.norm() <= options.parameter_tolerance * (old.norm() + options.parameter_tolerance)) {
          summary.termination = ceres::CONVERGENCE;
          summary.message = "parameter tolerance reached";
          return summary;
        }
      } else {
        u = old;
        mu *= nu;
        nu *= 2;
      }
      if (!accepted && (mu > 1e32 || summary.iterations >= options.max_iterations)) break;
    }
    if (!accepted) {
      summary.termination = mu > 1e32 ? ceres::CONVERGENCE : ceres::NO_CONVERGENCE;
      summary.message = mu > 1e32 ? "no step decreases the cost (damping exhausted)"
                                  : "maximum number of iterations reached: " +
                                        std::to_string(summary.iterations);
      return summary;
    }
  }
}

}  // namespace dcdc::internal
