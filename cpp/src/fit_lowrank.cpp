#include "fit_lowrank.hpp"

#include "parallel.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>

namespace dcdc::internal {
namespace {

using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Residual blocks per thread worth waking it for (one block: ~10 us).
constexpr long long kBlocksPerThread = 8;

struct Linearisation {
  double cost = 0.0;          // half the sum of squares, both parts
  RowMatrix jf;               // r x P, dense: the functional rows, then the active hinges
  // The hinge rows that are not zero, gathered before jf is sized: row k
  // has entries [row_start[k], row_start[k + 1]) of (cols, values).
  std::vector<int> hinge_row_start, hinge_cols;
  std::vector<double> hinge_values;
  std::vector<Eigen::MatrixXd> s;  // per block: Js_b^T Js_b
  Eigen::VectorXd gradient;   // J^T residuals
};

// The residual blocks of one part, with where their parameter blocks start
// in u, read from the problem once.
struct Part {
  std::vector<const ceres::CostFunction*> costs;
  std::vector<std::vector<double*>> parameters;
  std::vector<std::vector<int>> starts;  // column of each parameter block
  std::vector<int> row0;                 // first row of each residual block
  int rows = 0;                          // residuals of the whole part
  Part(ceres::Problem& problem, const std::vector<ceres::ResidualBlockId>& ids, const double* u0) {
    for (ceres::ResidualBlockId id : ids) {
      row0.push_back(rows);
      costs.push_back(problem.GetCostFunctionForResidualBlock(id));
      parameters.emplace_back();
      problem.GetParameterBlocksForResidualBlock(id, &parameters.back());
      starts.emplace_back();
      for (double* block : parameters.back()) starts.back().push_back(static_cast<int>(block - u0));
      rows += costs.back()->num_residuals();
    }
  }
};

// Scratch of the evaluations, kept across iterations: at 10^5 agents the
// Jacobian of the paper's loss is about 1 GB, and allocating it afresh at
// every evaluation (as Ceres' Problem::Evaluate does, twice over, to give a
// CRS copy) cost more page faults than arithmetic.
struct Scratch {
  std::vector<double> residuals, jacobian;
  std::vector<double*> jacobians;
};

// Residual block k of `part` at the current u into `scratch` (its
// Jacobians too if asked); false when it fails or is not finite.
bool EvaluateBlock(const Part& part, size_t k, Scratch* scratch, bool jacobians) {
  const ceres::CostFunction& f = *part.costs[k];
  const int nr = f.num_residuals();
  const std::vector<int32_t>& sizes = f.parameter_block_sizes();
  scratch->residuals.resize(nr);
  double** jac = nullptr;
  size_t total = 0;
  if (jacobians) {
    for (int32_t size : sizes) total += static_cast<size_t>(size) * nr;
    if (scratch->jacobian.size() < total) scratch->jacobian.resize(total);
    scratch->jacobians.resize(sizes.size());
    for (size_t b = 0, o = 0; b < sizes.size(); o += static_cast<size_t>(sizes[b]) * nr, ++b) {
      scratch->jacobians[b] = scratch->jacobian.data() + o;
    }
    jac = scratch->jacobians.data();  // the cost functions write every entry
  }
  if (!f.Evaluate(part.parameters[k].data(), scratch->residuals.data(), jac)) return false;
  if (!Eigen::Map<const Eigen::VectorXd>(scratch->residuals.data(), nr).allFinite()) return false;
  return !jacobians ||
         Eigen::Map<const Eigen::VectorXd>(scratch->jacobian.data(), static_cast<Eigen::Index>(total)).allFinite();
}

// Half the sum of squares of a part's residuals at the current u, as Ceres
// sums it (block by block, in order); the cost functions are called directly
// (no loss functions, no manifolds in this problem). If `row` is given, it is
// called with (row, residual, block starts, block sizes, Jacobian row-major
// per block) for every row. NaN when a residual or Jacobian entry is not
// finite or a cost function fails.
template <typename Row>
double EvaluatePart(const Part& part, Scratch* scratch, Row&& row, bool jacobians) {
  double cost = 0.0;
  for (size_t k = 0; k < part.costs.size(); ++k) {
    if (!EvaluateBlock(part, k, scratch, jacobians)) return std::numeric_limits<double>::quiet_NaN();
    const int nr = static_cast<int>(scratch->residuals.size());
    const Eigen::Map<const Eigen::VectorXd> res(scratch->residuals.data(), nr);
    cost += 0.5 * res.squaredNorm();
    if (jacobians) {
      const std::vector<int32_t>& sizes = part.costs[k]->parameter_block_sizes();
      for (int i = 0; i < nr; ++i) row(part.row0[k] + i, res[i], part.starts[k], sizes, scratch->jacobians, i);
    }
  }
  return std::isfinite(cost) ? cost : std::numeric_limits<double>::quiet_NaN();
}

// Half the sum of squares of a part's residuals at the current u, summed
// block by block in order (as Ceres sums it) whatever the threads: each
// block's share is computed in parallel into its own slot. NaN when any
// block fails or is not finite.
double CostOf(const Part& part) {
  std::vector<double> share(part.costs.size());
  ParallelFor(static_cast<long long>(part.costs.size()), [&](long long k) {
    thread_local Scratch scratch;
    share[k] = EvaluateBlock(part, static_cast<size_t>(k), &scratch, false)
                   ? 0.5 * Eigen::Map<const Eigen::VectorXd>(scratch.residuals.data(),
                                                           static_cast<Eigen::Index>(scratch.residuals.size()))
                               .squaredNorm()
                   : std::numeric_limits<double>::quiet_NaN();
  }, kBlocksPerThread);
  double cost = 0.0;
  for (double c : share) {
    if (std::isnan(c)) return c;
    cost += c;
  }
  return std::isfinite(cost) ? cost : std::numeric_limits<double>::quiet_NaN();
}

// The functional part at the current u: its rows of jf and its residuals,
// each block written by one thread into its own rows; then its share of
// the gradient, Jf^T residuals, each column summed over the rows in row
// order (a zero entry adds nothing), the columns split among the threads.
// The cost as CostOf sums it.
double LineariseFunctional(const Part& part, Linearisation* lin) {
  std::vector<double> share(part.costs.size());
  Eigen::VectorXd residuals(part.rows);
  ParallelFor(static_cast<long long>(part.costs.size()), [&](long long kk) {
    const size_t k = static_cast<size_t>(kk);
    thread_local Scratch scratch;
    if (!EvaluateBlock(part, k, &scratch, true)) {
      share[k] = std::numeric_limits<double>::quiet_NaN();
      return;
    }
    const int nr = static_cast<int>(scratch.residuals.size());
    const std::vector<int32_t>& sizes = part.costs[k]->parameter_block_sizes();
    const std::vector<int>& col0 = part.starts[k];
    double sum = 0.0;
    for (int i = 0; i < nr; ++i) {
      const int r = part.row0[k] + i;
      residuals[r] = scratch.residuals[i];
      for (size_t b = 0; b < col0.size(); ++b) {
        const double* values = scratch.jacobians[b] + static_cast<size_t>(i) * sizes[b];
        for (int c = 0; c < sizes[b]; ++c) lin->jf(r, col0[b] + c) = values[c];
      }
    }
    sum = 0.5 * Eigen::Map<const Eigen::VectorXd>(scratch.residuals.data(), nr).squaredNorm();
    share[k] = sum;
  }, kBlocksPerThread);
  double cost = 0.0;
  for (double c : share) {
    if (std::isnan(c)) return c;
    cost += c;
  }
  if (!std::isfinite(cost)) return std::numeric_limits<double>::quiet_NaN();
  const Eigen::Index p = lin->gradient.size();
  constexpr Eigen::Index kColumns = 256;  // per item: one cache-friendly strip of jf's rows
  ParallelFor((p + kColumns - 1) / kColumns, [&](long long strip) {
    const Eigen::Index c0 = strip * kColumns, c1 = std::min(p, c0 + kColumns);
    double* g = lin->gradient.data();
    for (Eigen::Index r = 0; r < part.rows; ++r) {
      const double* row = lin->jf.row(r).data();
      const double e = residuals[r];
      for (Eigen::Index c = c0; c < c1; ++c) g[c] += row[c] * e;
    }
  });
  return cost;
}

// The linearisation at the current u, into `lin` (its buffers reused).
// A hinge row that is zero (residual and Jacobian: a vehicle clear of its
// obstacle) adds nothing to J^T J or the gradient and is left out of jf, so
// jf has as many rows as there are active hinges, not as many as samples.
void Linearise(const Part& functional, const Part& hinges, const Part& separable,
               const std::vector<int>& block_of, const std::vector<int>& starts,
               const std::vector<int>& sizes, int p, Scratch* scratch, Linearisation* lin) {
  lin->gradient.setZero(p);
  lin->hinge_row_start.assign(1, 0);
  lin->hinge_cols.clear();
  lin->hinge_values.clear();
  const double cost_h = EvaluatePart(
      hinges, scratch,
      [&](int, double residual, const std::vector<int>& col0, const std::vector<int32_t>& size,
          const std::vector<double*>& jac, int i) {
        if (residual == 0.0) return;  // the hinge is flat here: its Jacobian row is zero
        for (size_t b = 0; b < col0.size(); ++b) {
          const double* values = jac[b] + static_cast<size_t>(i) * size[b];
          for (int c = 0; c < size[b]; ++c) {
            if (values[c] == 0.0) continue;
            lin->hinge_cols.push_back(col0[b] + c);
            lin->hinge_values.push_back(values[c]);
            lin->gradient[col0[b] + c] += values[c] * residual;
          }
        }
        lin->hinge_row_start.push_back(static_cast<int>(lin->hinge_cols.size()));
      },
      true);
  const int active = static_cast<int>(lin->hinge_row_start.size()) - 1;
  lin->jf.resize(functional.rows + active, p);
  lin->jf.setZero();
  for (int k = 0; k < active; ++k) {
    for (int e = lin->hinge_row_start[k]; e < lin->hinge_row_start[k + 1]; ++e) {
      lin->jf(functional.rows + k, lin->hinge_cols[e]) = lin->hinge_values[e];
    }
  }
  lin->s.resize(sizes.size());
  for (size_t b = 0; b < sizes.size(); ++b) lin->s[b].setZero(sizes[b], sizes[b]);
  const double cost_f = LineariseFunctional(functional, lin);
  // Not finite: the Jacobians are not there to read (reading them anyway
  // was the segmentation fault of smoothness = 1e308).
  if (!std::isfinite(cost_f) || !std::isfinite(cost_h)) {
    lin->cost = std::isfinite(cost_f) ? cost_h : cost_f;
    return;
  }
  const double cost_s = EvaluatePart(
      separable, scratch,
      [&](int, double residual, const std::vector<int>& col0, const std::vector<int32_t>& size,
          const std::vector<double*>& jac, int i) {
        // A separable row touches one block.
        const double* values = jac[0] + static_cast<size_t>(i) * size[0];
        const int b = block_of[col0[0]];
        const int shift = col0[0] - starts[b];
        for (int k = 0; k < size[0]; ++k) {
          lin->gradient[col0[0] + k] += values[k] * residual;
          for (int l = 0; l < size[0]; ++l) lin->s[b](shift + k, shift + l) += values[k] * values[l];
        }
      },
      true);
  lin->cost = cost_f + cost_h + cost_s;
}

// delta solving (S + mu D + Jf^T Jf) delta = -g by Woodbury; false if a
// factorisation fails. `y` (P x r, as large as Jf) is scratch kept by the
// caller across steps.
bool Step(const Linearisation& lin, const std::vector<int>& starts, const std::vector<int>& sizes,
          const Eigen::VectorXd& diagonal, double mu, RowMatrix* y_scratch, Eigen::VectorXd* delta) {
  const Eigen::Index r = lin.jf.rows();
  const Eigen::Index p = lin.gradient.size();
  Eigen::VectorXd z(p);
  RowMatrix& y = *y_scratch;  // A^{-1} Jf^T
  y.resize(p, r);
  // The blocks in kChunks fixed ranges, each range's share of Jf Y summed
  // in block order on one thread, then the shares in range order: the same
  // sums for any number of threads.
  constexpr int kChunks = 16;
  const long long blocks = static_cast<long long>(sizes.size());
  std::vector<Eigen::MatrixXd> share(kChunks);
  std::vector<std::uint8_t> failed(kChunks, 0);
  ParallelFor(kChunks, [&](long long c) {
    Eigen::MatrixXd& part = share[c];
    part.setZero(r, r);
    for (long long b = blocks * c / kChunks; b < blocks * (c + 1) / kChunks; ++b) {
      const int s0 = starts[b], n = sizes[b];
      Eigen::MatrixXd a = lin.s[b];
      a.diagonal() += mu * diagonal.segment(s0, n);
      Eigen::LLT<Eigen::MatrixXd> llt(a);
      if (llt.info() != Eigen::Success) {
        failed[c] = 1;
        return;
      }
      z.segment(s0, n) = -llt.solve(lin.gradient.segment(s0, n));
      if (r > 0) {
        const Eigen::MatrixXd jb = lin.jf.middleCols(s0, n);  // r x n
        const Eigen::MatrixXd yb = llt.solve(jb.transpose());  // n x r
        y.middleRows(s0, n) = yb;
        part.noalias() += jb * yb;
      }
    }
  });
  if (std::find(failed.begin(), failed.end(), 1) != failed.end()) return false;
  Eigen::MatrixXd capacitance = Eigen::MatrixXd::Identity(r, r);
  for (const Eigen::MatrixXd& part : share) capacitance += part;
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
                            const std::vector<ceres::ResidualBlockId>& hinges,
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
  const Part functional_part(problem, functional, u.data());
  const Part hinge_part(problem, hinges, u.data());
  const Part separable_part(problem, separable, u.data());
  for (const Part* part : {&functional_part, &hinge_part, &separable_part}) {
    for (const auto& block_starts : part->starts) {
      for (int start : block_starts) {
        if (start < 0 || start >= p) throw std::logic_error("low-rank step: a parameter block outside u");
      }
    }
  }
  (void)blocks;
  Scratch scratch;
  auto cost_at = [&] { return CostOf(functional_part) + CostOf(hinge_part) + CostOf(separable_part); };

  LowRankSummary summary;
  Linearisation lin;
  RowMatrix y;  // the step's scratch
  Linearise(functional_part, hinge_part, separable_part, block_of, starts, sizes, p, &scratch, &lin);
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
      if (!Step(lin, starts, sizes, diagonal, mu, &y, &delta)) {
        mu *= nu;
        nu *= 2;
        if (mu > 1e32) break;
        continue;
      }
      const Eigen::VectorXd old = u;
      u = (u + delta).cwiseMax(lower).cwiseMin(upper);
      const Eigen::VectorXd step = u - old;
      const double predicted = PredictedDecrease(lin, starts, sizes, step);
      const double cost = cost_at();
      const double rho = predicted > 0 ? (lin.cost - cost) / predicted : -1.0;
      if (std::isfinite(cost) && rho > 1e-3) {
        accepted = true;
        mu *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
        nu = 2.0;
        const double previous = lin.cost;
        Linearise(functional_part, hinge_part, separable_part, block_of, starts, sizes, p, &scratch, &lin);
        if (!std::isfinite(lin.cost)) {
          // The cost was finite there but the Jacobian is not: stay at the
          // last good point and say so.
          u = old;
          summary.termination = ceres::FAILURE;
          summary.message = "the Jacobian is not finite (NaN or infinity) after a step";
          return summary;
        }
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
