// The reference weights of a follower: a small convex QP over the capped
// simplex, solved exactly by a primal active-set method (Nocedal & Wright,
// Numerical Optimization, algorithm 16.3). n = |N_i| is small (2..10), so
// each equality-constrained subproblem is a dense (n+1) x (n+1) solve.
#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "dcdc/team.hpp"

namespace dcdc {

Eigen::VectorXd ReferenceWeights(const Eigen::Matrix3Xd& leaders,
                                 const Eigen::Vector3d& target, double lo,
                                 double hi, double* distance_m) {
  const int n = static_cast<int>(leaders.cols());
  if (n < 1 || !(n * lo <= 1.0 + 1e-12) || !(n * hi >= 1.0 - 1e-12) || lo > hi) {
    throw std::invalid_argument("ReferenceWeights: empty capped simplex");
  }
  // q(beta) = |A beta - x|^2 + mu |beta - u|^2, mu tiny: it only breaks ties
  // among weights that reproduce the target equally well (n > 3, planar).
  const double scale = std::max(1.0, leaders.squaredNorm());
  const double mu = 1e-10 * scale;
  const Eigen::VectorXd u = Eigen::VectorXd::Constant(n, 1.0 / n);
  const Eigen::MatrixXd h =
      2.0 * (leaders.transpose() * leaders + mu * Eigen::MatrixXd::Identity(n, n));
  const Eigen::VectorXd c = -2.0 * (leaders.transpose() * target + mu * u);

  // Feasible start: spread the slack 1 - n lo evenly (uniform weights).
  Eigen::VectorXd beta = u;
  // state: 0 free, -1 at lower bound, +1 at upper bound.
  std::vector<int> state(n, 0);
  const double tol = 1e-13;

  for (int iter = 0; iter < 50 * (n + 1); ++iter) {
    std::vector<int> free;
    for (int i = 0; i < n; ++i) if (state[i] == 0) free.push_back(i);
    const int f = static_cast<int>(free.size());
    const Eigen::VectorXd g = h * beta + c;
    // Step s on the free set with sum(s) = 0: [H_FF 1; 1^T 0][s; -nu] = [-g_F; 0].
    Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(f + 1, f + 1);
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(f + 1);
    for (int a = 0; a < f; ++a) {
      for (int b = 0; b < f; ++b) kkt(a, b) = h(free[a], free[b]);
      kkt(a, f) = 1.0;
      kkt(f, a) = 1.0;
      rhs[a] = -g[free[a]];
    }
    const Eigen::VectorXd sol = kkt.fullPivLu().solve(rhs);
    Eigen::VectorXd step = Eigen::VectorXd::Zero(n);
    for (int a = 0; a < f; ++a) step[free[a]] = sol[a];
    const double nu = -sol[f];  // g_F + H s = nu 1 at the subproblem optimum

    if (step.lpNorm<Eigen::Infinity>() <= tol) {
      // Multipliers of the active bounds: at a lower bound the cost must not
      // decrease when beta_i grows (g_i - nu >= 0); at an upper bound the
      // opposite. Release the most violated one, or stop.
      int worst = -1;
      double worst_violation = 1e-12 * (1.0 + g.lpNorm<Eigen::Infinity>());
      for (int i = 0; i < n; ++i) {
        if (state[i] == 0) continue;
        const double lambda = state[i] < 0 ? g[i] - nu : nu - g[i];
        if (-lambda > worst_violation) {
          worst_violation = -lambda;
          worst = i;
        }
      }
      if (worst < 0) break;
      state[worst] = 0;
      continue;
    }
    // Longest feasible step toward the subproblem optimum.
    double alpha = 1.0;
    int blocking = -1;
    for (int i : free) {
      if (step[i] < 0 && beta[i] + step[i] < lo) {
        const double a = (lo - beta[i]) / step[i];
        if (a < alpha) { alpha = a; blocking = i; }
      } else if (step[i] > 0 && beta[i] + step[i] > hi) {
        const double a = (hi - beta[i]) / step[i];
        if (a < alpha) { alpha = a; blocking = i; }
      }
    }
    beta += alpha * step;
    if (blocking >= 0 && f > 1) {
      state[blocking] = step[blocking] < 0 ? -1 : 1;
      beta[blocking] = step[blocking] < 0 ? lo : hi;
    }
  }
  // Restore sum = 1 exactly on the free weights (rounding of the steps).
  int free_count = 0;
  for (int i = 0; i < n; ++i) {
    beta[i] = std::min(hi, std::max(lo, beta[i]));
    if (state[i] == 0) ++free_count;
  }
  const double excess = beta.sum() - 1.0;
  if (free_count > 0) {
    for (int i = 0; i < n; ++i) {
      if (state[i] == 0) beta[i] -= excess / free_count;
    }
  }
  if (distance_m != nullptr) *distance_m = (leaders * beta - target).norm();
  return beta;
}

}  // namespace dcdc
