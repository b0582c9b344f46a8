#include "dcdc/bspline.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace dcdc {
namespace {

std::string Interval(double t0, double tf) {
  std::ostringstream s;
  s << "[" << t0 << ", " << tf << "]";
  return s.str();
}

}  // namespace

BSplineBasis BSplineBasis::Uniform(int degree, int num_control_points,
                                   double t0, double tf) {
  if (degree < 1 || degree > kMaxDegree) {
    throw std::invalid_argument("B-spline degree must be in 1.." + std::to_string(kMaxDegree) +
                                ", got " + std::to_string(degree));
  }
  if (num_control_points < degree + 1) {
    throw std::invalid_argument(
        "a degree-" + std::to_string(degree) + " B-spline needs at least " +
        std::to_string(degree + 1) + " control points, got " +
        std::to_string(num_control_points));
  }
  if (!std::isfinite(t0) || !std::isfinite(tf) || !(tf > t0)) {
    throw std::invalid_argument("B-spline time interval must be finite with tf > t0, got " +
                                Interval(t0, tf));
  }
  std::vector<double> knots(degree + 1, t0);
  const int interior = num_control_points - degree - 1;
  for (int k = 1; k <= interior; ++k) {
    knots.push_back(t0 + (tf - t0) * k / (interior + 1));
  }
  knots.insert(knots.end(), degree + 1, tf);
  return BSplineBasis(degree, std::move(knots));
}

BSplineBasis::BSplineBasis(int degree, std::vector<double> knots)
    : degree_(degree), knots_(std::move(knots)) {
  if (degree_ < 1 || degree_ > kMaxDegree) {
    throw std::invalid_argument("B-spline degree must be in 1.." +
                                std::to_string(kMaxDegree) + ", got " +
                                std::to_string(degree_));
  }
  const int m = static_cast<int>(knots_.size());
  num_control_points_ = m - degree_ - 1;
  if (num_control_points_ < degree_ + 1) {
    throw std::invalid_argument("B-spline knot vector too short: " +
                                std::to_string(m) + " knots for degree " +
                                std::to_string(degree_));
  }
  for (double k : knots_) {
    if (!std::isfinite(k)) throw std::invalid_argument("B-spline knot is not finite");
  }
  if (!(knots_.back() > knots_.front())) {
    throw std::invalid_argument("B-spline knot vector spans an empty interval");
  }
  for (int i = 0; i <= degree_; ++i) {
    if (knots_[i] != knots_.front() || knots_[m - 1 - i] != knots_.back()) {
      throw std::invalid_argument("B-spline knot vector is not clamped");
    }
  }
  for (int i = 1; i < m; ++i) {
    if (knots_[i] < knots_[i - 1]) {
      throw std::invalid_argument("B-spline knots must be non-decreasing");
    }
  }
  for (int i = degree_ + 1; i < num_control_points_; ++i) {
    if (!(knots_[i] > knots_.front() && knots_[i] < knots_.back())) {
      throw std::invalid_argument("B-spline interior knots must lie strictly inside (t0, tf)");
    }
  }
  for (int i = degree_ + 1; i < num_control_points_; ++i) {
    int mult = 1;
    while (i + mult < num_control_points_ + 1 && knots_[i + mult] == knots_[i]) ++mult;
    if (mult > degree_) {
      throw std::invalid_argument("B-spline interior knot of multiplicity > degree");
    }
  }
}

int BSplineBasis::Span(double t) const {
  // Index i with knots[i] <= t < knots[i + 1], degree <= i < num_control_points;
  // t == tf belongs to the last non-empty span.
  if (t >= knots_[num_control_points_]) return num_control_points_ - 1;
  const auto it = std::upper_bound(knots_.begin() + degree_ + 1,
                                   knots_.begin() + num_control_points_ + 1, t);
  return static_cast<int>(it - knots_.begin()) - 1;
}

int BSplineBasis::Evaluate(double t, int max_order,
                           Eigen::Ref<Eigen::MatrixXd> out) const {
  if (!(t >= t0() && t <= tf())) {
    std::ostringstream s;
    s << "time " << t << " s is outside the spline interval " << Interval(t0(), tf())
      << " s";
    throw std::out_of_range(s.str());
  }
  if (max_order < 0 || max_order > kMaxOrder) {
    throw std::invalid_argument("derivative order must be in 0..4, got " +
                                std::to_string(max_order));
  }
  const int p = degree_;
  const int span = Span(t);
  // ndu: basis values (upper triangle) and knot differences (lower triangle).
  double ndu[kMaxDegree + 1][kMaxDegree + 1];
  double left[kMaxDegree + 1], right[kMaxDegree + 1];
  ndu[0][0] = 1.0;
  for (int j = 1; j <= p; ++j) {
    left[j] = t - knots_[span + 1 - j];
    right[j] = knots_[span + j] - t;
    double saved = 0.0;
    for (int r = 0; r < j; ++r) {
      ndu[j][r] = right[r + 1] + left[j - r];
      const double temp = ndu[r][j - 1] / ndu[j][r];
      ndu[r][j] = saved + right[r + 1] * temp;
      saved = left[j - r] * temp;
    }
    ndu[j][j] = saved;
  }
  out.setZero();
  for (int j = 0; j <= p; ++j) out(0, j) = ndu[j][p];
  const int n = std::min(max_order, p);
  double a[2][kMaxDegree + 1];
  for (int r = 0; r <= p; ++r) {
    int s1 = 0, s2 = 1;
    a[0][0] = 1.0;
    for (int k = 1; k <= n; ++k) {
      double d = 0.0;
      const int rk = r - k, pk = p - k;
      if (r >= k) {
        a[s2][0] = a[s1][0] / ndu[pk + 1][rk];
        d = a[s2][0] * ndu[rk][pk];
      }
      const int j1 = (rk >= -1) ? 1 : -rk;
      const int j2 = (r - 1 <= pk) ? k - 1 : p - r;
      for (int j = j1; j <= j2; ++j) {
        a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][rk + j];
        d += a[s2][j] * ndu[rk + j][pk];
      }
      if (r <= pk) {
        a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
        d += a[s2][k] * ndu[r][pk];
      }
      out(k, r) = d;
      std::swap(s1, s2);
    }
  }
  double factor = p;
  for (int k = 1; k <= n; ++k) {
    out.row(k) *= factor;
    factor *= (p - k);
  }
  return span - p;
}

Eigen::VectorXd BSplineBasis::Dense(double t, int order) const {
  Eigen::MatrixXd local(order + 1, degree_ + 1);
  const int first = Evaluate(t, order, local);
  Eigen::VectorXd dense = Eigen::VectorXd::Zero(num_control_points_);
  dense.segment(first, degree_ + 1) = local.row(order).transpose();
  return dense;
}

}  // namespace dcdc
