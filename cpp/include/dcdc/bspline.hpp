// Clamped B-spline bases: the time functions of every deformation weight.
//
// A weight w(t) = sum_c N_c(t) P_c is a B-spline with basis functions N_c of
// degree p over a clamped knot vector on [t0, tf] (DESIGN.md §1, "Time").
// The basis is non-negative and a partition of unity, sum_c N_c(t) = 1 for
// every t in [t0, tf], so w(t) lies in the convex hull of its control points:
// bounds and the sum-to-one constraint imposed on control points hold at
// every continuous time. With simple interior knots the spline is C^(p-1),
// so degree 5 gives positions continuous up to snap (d^4 p / dt^4).
#pragma once

#include <Eigen/Core>
#include <vector>

namespace dcdc {

class BSplineBasis {
 public:
  // Highest time derivative evaluated anywhere in dcdc (snap).
  static constexpr int kMaxOrder = 4;
  // Highest supported degree (fixed-size scratch in Evaluate).
  static constexpr int kMaxDegree = 15;

  // Clamped basis with `num_control_points` functions of degree `degree` and
  // uniformly spaced interior knots on [t0, tf] (seconds).
  // Throws std::invalid_argument for degree outside 1..kMaxDegree, num_control_points <
  // degree + 1, or a non-finite or empty interval.
  static BSplineBasis Uniform(int degree, int num_control_points, double t0,
                              double tf);

  // Clamped basis on an explicit knot vector: degree + 1 copies of t0 first,
  // degree + 1 copies of tf last, non-decreasing interior knots in (t0, tf)
  // each of multiplicity at most degree. Throws std::invalid_argument.
  BSplineBasis(int degree, std::vector<double> knots);

  int degree() const { return degree_; }
  int num_control_points() const { return num_control_points_; }
  double t0() const { return knots_.front(); }
  double tf() const { return knots_.back(); }
  const std::vector<double>& knots() const { return knots_; }

  // Values and time derivatives of the degree + 1 basis functions that can be
  // non-zero at t: out(m, r) = d^m N_{first + r} / dt^m (t) for
  // m = 0..max_order, r = 0..degree, in 1/s^m. Returns `first`, the index of
  // the first active control point. `out` must be (max_order + 1) x
  // (degree + 1); max_order <= kMaxOrder. t must lie in [t0, tf]: a t outside
  // throws std::out_of_range naming t and the interval. (The NURBS Book,
  // algorithm A2.3.)
  int Evaluate(double t, int max_order, Eigen::Ref<Eigen::MatrixXd> out) const;

  // All num_control_points() basis functions' derivative of order `order`
  // at t, as a dense vector (zeros outside the active span). For tests and
  // small problems.
  Eigen::VectorXd Dense(double t, int order) const;

 private:
  int Span(double t) const;

  int degree_;
  int num_control_points_;
  std::vector<double> knots_;
};

}  // namespace dcdc
