// Internal: the bounds certificate's first bound of every candidate pair,
// from affine forms of every agent computed once for the whole team.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "bounds_search.hpp"
#include "dcdc/team.hpp"

namespace dcdc {
namespace bounds_internal {

// Every agent's r over the whole box of variables (the first box of every
// pair problem), as a sparse affine form in the box's variables and in one
// remainder symbol per agent and axis (as PairProblem::LowerBound builds
// them, so a shared ancestor's terms cancel in a difference). Then any
// pair's distance is at least max_q |c0_q| - sum |coefficients_q|: a bound
// that costs the two forms' supports instead of a pair problem, and settles
// most candidate pairs of a large team.
class RootForms {
 public:
  RootForms(const Team& team, const Variables& vars);

  // A lower bound of max_q |r_i - r_h| over every admissible point (>= 0).
  double LowerBound(int i, int h) const;

 private:
  struct Term {
    int key;  // a variable (< num_vars) or num_vars + the agent of a remainder symbol
    Eigen::Vector3d coef;
  };
  std::vector<Eigen::Vector3d> c0_;
  std::vector<std::vector<Term>> terms_;  // by agent, sorted by key
};

}  // namespace bounds_internal
}  // namespace dcdc
