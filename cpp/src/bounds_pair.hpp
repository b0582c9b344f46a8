// Internal: one pair's problem in the bounds certificate's branch and bound
// (see dcdc/safety.hpp): the pair, its ancestors and their free variables,
// with the bounds on a box of those variables.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "bounds_search.hpp"
#include "dcdc/team.hpp"

namespace dcdc {
namespace bounds_internal {

// x = c0 + C eps + R rho, eps in [-1, 1]^K the box's variables, rho in
// [-1, 1]^(3 A) the remainders: each agent's own second-order terms get
// symbols of their own (one per axis, column = the agent's slot), so that a
// remainder an ancestor passes to both agents of a pair cancels in their
// difference instead of adding up (the correlations that matter stay
// symbolic; an interval radius per agent would count them twice).
struct Affine {
  Eigen::Vector3d c0;
  Eigen::Matrix<double, 3, Eigen::Dynamic> C;
  Eigen::Matrix<double, 3, Eigen::Dynamic> R;
};

// Working memory of PairProblem's bounds, shared by every pair of a search
// (only one pair is evaluated at a time), so that a problem kept between
// evaluations costs its description only.
struct Scratch {
  std::vector<Affine> forms;
  Affine diff;
  Eigen::Matrix<double, 3, Eigen::Dynamic> slope;
  std::vector<double> mid, point, cost, lambdas, values;
  std::vector<int> order;
  std::vector<Eigen::Vector3d> points, dpoints;
  // Sizes everything for `agents` agents and `vars` variables.
  void Prepare(int agents, int vars, int largest_group);
};

// One agent of a pair problem: the pair, their ancestors.
struct LocalAgent {
  int index = 0;                 // team index
  enum Kind { kCore, kBoundary, kFollower } kind = kCore;
  Eigen::Vector3d reference;     // a_b (boundary)
  int alpha_var = -1;            // local variable of alpha (independent mode)
  std::vector<int> leaders;      // local agent slots (follower)
  int first_var = 0;             // local variables of its first m - 1 weights
  double beta_lo = 0.0, beta_hi = 1.0;
};

class PairProblem {
 public:
  PairProblem(const Team& team, const Variables& vars, int i, int h);

  int num_vars() const { return static_cast<int>(global_.size()); }
  const std::vector<int>& global() const { return global_; }
  const std::vector<double>& initial_lo() const { return lo_; }
  const std::vector<double>& initial_hi() const { return hi_; }

  // Shrinks the box with sum beta = 1 and the pivot weight's bounds; false
  // when no admissible point is left in it.
  bool Tighten(double* lo, double* hi) const;

  // Lower bound of max_q |r_i - r_h| over the admissible part of the box
  // [lo, hi]; `split` receives the variable that contributes most to the
  // enclosure's width, `toward` the point of the box where the linearised
  // distance is smallest along the bound's direction (an upper-bound
  // candidate whose gap to the bound is second order, unlike the centre's).
  // Below `prune_at` the two-axis bound is tried too.
  double LowerBound(const double* lo, const double* hi, double prune_at, int* split, double* toward,
                    Scratch& s) const;

  // The exact distance at an admissible point near x (each follower's
  // weights projected onto its capped simplex; x is updated to the point).
  double Distance(double* x, Scratch& s) const;

  // Improves the admissible point x by coordinate descent over the whole
  // admissible set (a heuristic for the upper bound). Returns the distance
  // at the final x.
  double LocalSearch(double* x, Scratch& s) const;

 private:
  // Variables that move together in LinearMin: one follower's free
  // weights (sum in [sum_min, sum_max]) or one alpha (unbounded sum).
  struct Group {
    int first, count;
    double sum_min, sum_max;
  };

  double LinearMin(const Eigen::Vector3d& u, double side, const double* lo, const double* hi, double* x,
                   Scratch& s) const;
  // The best bound over u = (lambda, sign (1 - lambda)) on axes (q, r).
  double TwoAxisBound(int q, int r, double sign, double side, const Eigen::Vector3d& rad, const double* lo,
                      const double* hi, double* x, Scratch& s) const;
  Eigen::Vector3d Gradient(int v, const double* x, double* t_lo, double* t_hi, Scratch& s) const;
  int AddVariable(const Variables& vars, int global);

  std::vector<LocalAgent> agents_;
  std::vector<int> global_;
  std::vector<double> lo_, hi_;
  std::vector<Group> groups_;
  int slot_i_ = 0, slot_h_ = 0, largest_group_ = 1;
};

}  // namespace bounds_internal
}  // namespace dcdc
