// Internal to the fit: the Ceres cost functions (see fit.hpp for the
// formulation). Their parameters are the box-constrained coordinates of
// fit_coordinates.hpp: one per alpha control point, m - 1 per follower
// weight group of m leaders; fixed weights have no parameters.
#pragma once

#include <ceres/ceres.h>

#include <array>
#include <memory>
#include <vector>

#include "dcdc/fit.hpp"
#include "fit_internal.hpp"

namespace dcdc::internal {

// The active set: coordinates on a bound are held there (their Jacobian
// columns are zeroed, so the step never pushes them outward and the
// Gauss-Newton model stays exact for the rest) unless released, which the
// outer loop in Fit does when the full gradient says a coordinate would
// move inward.
struct ActiveSet {
  Eigen::VectorXd lower, upper;  // per coordinate
  std::vector<char> released;    // 1: never held
  bool enabled = true;
  bool Held(int k, double v) const {
    return enabled && !released[k] && (v <= lower[k] || v >= upper[k]);
  }
};

// How one weight (an alpha, or a follower's group of m weights) maps from u.
struct GroupShape {
  bool alpha = false;
  int m = 1;           // number of weights (1 for alpha)
  double lo = 0, hi = 1;
  int tangent() const { return alpha ? 1 : m - 1; }
  // W (m) and dW/du (m x tangent, row-major) from u.
  void Map(const double* u, double* w, double* jacobian) const;
};

// The shape of a support entry's weight (its alpha, or its group of betas).
GroupShape ShapeOf(const Team& team, const SupportEntry& e);

// What a functional cost makes of its output o = sum_i w_i p_i(t) (metres):
// its residuals and their gradients in o.
class OutputMap {
 public:
  virtual ~OutputMap() = default;
  virtual int rows() const = 0;
  // residuals[rows] and gradient[rows x 3, row-major] at o.
  virtual void Apply(const Eigen::Vector3d& o, double* residuals, double* gradient) const = 0;
};

// o - target on the chosen axes (the paper's loss, shape targets).
class AxesMap final : public OutputMap {
 public:
  AxesMap(Eigen::Vector3d target, std::array<bool, 3> axes);
  int rows() const override { return static_cast<int>(axes_.size()); }
  void Apply(const Eigen::Vector3d& o, double* residuals, double* gradient) const override;

 private:
  Eigen::Vector3d target_;
  std::vector<int> axes_;
};

// gate(o) max(0, margin - clearance(o)) for a ClearanceTerm (fit.hpp); the
// gate is held constant in the gradient (it only says where the term counts).
class ClearanceMap final : public OutputMap {
 public:
  explicit ClearanceMap(const ClearanceTerm& term) : term_(term) {}
  int rows() const override { return 1; }
  void Apply(const Eigen::Vector3d& o, double* residuals, double* gradient) const override;

 private:
  const ClearanceTerm& term_;  // owned by the FitOptions, which outlive the fit
};

// scale * map(sum_i w_i p_i(t)) at one time t.
// Parameter blocks: one per non-fixed support entry, all n control points of
// that weight (alpha: n coordinates; a follower with m leaders: n (m - 1),
// control point c at c (m - 1)); only the degree + 1 active at t enter.
class FunctionalCost final : public ceres::CostFunction {
 public:
  // offsets: the first coordinate of each parameter block.
  FunctionalCost(const Team& team, std::shared_ptr<const Support> support, int num_control_points,
                 int first, Eigen::VectorXd basis, Eigen::Vector3d d,
                 std::shared_ptr<const OutputMap> map, double scale, std::vector<int> offsets,
                 const ActiveSet* active);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;

 private:
  const Team& team_;
  std::shared_ptr<const Support> support_;
  int n_, first_;
  Eigen::VectorXd basis_;
  Eigen::Vector3d d_;
  std::shared_ptr<const OutputMap> map_;
  double scale_;
  std::vector<int> offsets_;
  const ActiveSet* active_;
};

// The three hinges of a FeasibilityTerm (fit.hpp) on one agent at one time.
// Parameter blocks as FunctionalCost's (one per non-fixed support entry of
// the agent, all n control points). The agent's velocity and acceleration
// and their Jacobians come by forward mode through its ancestors (Leibniz'
// rule, deformation.hpp) on the degree + 1 control points active at t.
class FeasibilityCost final : public ceres::CostFunction {
 public:
  // basis: (3, degree + 1), the active B-spline values and their first two
  // derivatives at t; path: (3, 3), d, d', d'' at t.
  FeasibilityCost(const Team& team, std::shared_ptr<const Support> support, int num_control_points,
                  int first, Eigen::MatrixXd basis, Eigen::Matrix3d path,
                  const FeasibilityTerm& term, double scale, std::vector<int> offsets,
                  const ActiveSet* active);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;

  // The hinges (3) and their gradients (3 x 6, row-major: d/dv, then d/da)
  // at an agent's velocity v and acceleration a.
  static void Hinges(const FeasibilityTerm& term, const Eigen::Vector3d& v, const Eigen::Vector3d& a,
                     double* residuals, double* gradient);

 private:
  const Team& team_;
  std::shared_ptr<const Support> support_;
  int n_, first_;
  Eigen::MatrixXd basis_;
  Eigen::Matrix3d path_;
  const FeasibilityTerm& term_;  // owned by the FitOptions, which outlive the fit
  double scale_;
  std::vector<int> offsets_;
  const ActiveSet* active_;
};

// A linear operator on one weight's control points: residual (row, j) =
// sum_c D(row, c) W_cj - offset(row, j), W_c = map(coordinates of c). With D
// the scaled m-th difference matrix it is the smoothness term; with D =
// scale I and offset = scale W_ref, the pull to the reference.
class WeightOperatorCost final : public ceres::CostFunction {
 public:
  WeightOperatorCost(GroupShape shape, Eigen::MatrixXd d, Eigen::MatrixXd offset, int offset_index,
                     const ActiveSet* active);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;

 private:
  GroupShape shape_;
  Eigen::MatrixXd d_;       // rows x n
  Eigen::MatrixXd offset_;  // rows x m
  int offset_index_;
  const ActiveSet* active_;
};

}  // namespace dcdc::internal
