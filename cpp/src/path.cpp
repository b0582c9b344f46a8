#include "dcdc/path.hpp"

#include <Eigen/SparseCore>
#include <Eigen/SparseLU>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace dcdc {

Eigen::Vector3d Path::Position(double t) const {
  Eigen::Matrix3Xd out(3, 1);
  Evaluate(t, 0, out);
  return out.col(0);
}

void Path::CheckTime(double t, int max_order) const {
  if (!(t >= t0() && t <= tf())) {
    std::ostringstream s;
    s << "time " << t << " s is outside the path interval [" << t0() << ", " << tf()
      << "] s";
    throw std::out_of_range(s.str());
  }
  if (max_order < 0 || max_order > BSplineBasis::kMaxOrder) {
    throw std::invalid_argument("derivative order must be in 0..4, got " +
                                std::to_string(max_order));
  }
}

EllipsePath::EllipsePath(double a_m, double b_m, double period_s,
                         const Eigen::Vector3d& center_m, double t0_s, double tf_s,
                         double phase_rad)
    : a_(a_m), b_(b_m), period_(period_s), t0_(t0_s), tf_(tf_s), phase_(phase_rad),
      center_(center_m) {
  auto fail = [](const std::string& key, double value, const std::string& why) {
    std::ostringstream s;
    s << "ellipse path: " << key << " = " << value << " " << why;
    throw std::invalid_argument(s.str());
  };
  if (!std::isfinite(a_) || a_ <= 0) fail("a", a_, "must be a positive number of metres");
  if (!std::isfinite(b_) || b_ <= 0) fail("b", b_, "must be a positive number of metres");
  if (!std::isfinite(period_) || period_ <= 0) fail("period", period_, "must be positive seconds");
  if (!center_.allFinite()) fail("center", center_.norm(), "must be finite");
  if (!std::isfinite(phase_)) fail("phase", phase_, "must be finite");
  if (!std::isfinite(t0_)) fail("t0", t0_, "must be finite");
  if (!std::isfinite(tf_) || !(tf_ > t0_)) fail("tf", tf_, "must be finite and after t0");
}

void EllipsePath::Evaluate(double t, int max_order,
                           Eigen::Ref<Eigen::Matrix3Xd> out) const {
  CheckTime(t, max_order);
  const double w = 2.0 * M_PI / period_;
  const double theta = w * t + phase_;
  const double c = std::cos(theta), s = std::sin(theta);
  // d^m/dt^m of (cos, sin) cycles through (c, s), (-s, c), (-c, -s), (s, -c).
  const double cos_d[4] = {c, -s, -c, s};
  const double sin_d[4] = {s, c, -s, -c};
  double wm = 1.0;
  for (int m = 0; m <= max_order; ++m) {
    out(0, m) = a_ * wm * cos_d[m % 4];
    out(1, m) = b_ * wm * sin_d[m % 4];
    out(2, m) = 0.0;
    wm *= w;
  }
  out.col(0) += center_;
}

Eigen::Vector3d EllipsePath::MaxAcceleration(double, double) const {
  const double w = 2.0 * M_PI / period_;
  return Eigen::Vector3d(a_ * w * w, b_ * w * w, 0.0);
}

std::string EllipsePath::Describe() const {
  std::ostringstream s;
  s << "ellipse a=" << a_ << " m b=" << b_ << " m period=" << period_ << " s centre=("
    << center_.x() << ", " << center_.y() << ", " << center_.z() << ") m";
  return s.str();
}

BSplineBasis WaypointPath::MakeBasis(const Eigen::VectorXd& times_s) {
  const int k = static_cast<int>(times_s.size());
  if (k < 2) {
    throw std::invalid_argument("waypoint path needs at least 2 waypoints, got " +
                                std::to_string(k));
  }
  for (int i = 0; i < k; ++i) {
    if (!std::isfinite(times_s[i])) {
      throw std::invalid_argument("waypoint " + std::to_string(i + 1) +
                                  ": time is not finite");
    }
    if (i > 0 && !(times_s[i] > times_s[i - 1])) {
      std::ostringstream s;
      s << "waypoint " << i + 1 << ": time " << times_s[i]
        << " s is not after the previous waypoint's " << times_s[i - 1] << " s";
      throw std::invalid_argument(s.str());
    }
  }
  constexpr int p = 5;
  std::vector<double> knots(p + 1, times_s[0]);
  for (int i = 1; i + 1 < k; ++i) knots.push_back(times_s[i]);
  knots.insert(knots.end(), p + 1, times_s[k - 1]);
  return BSplineBasis(p, std::move(knots));
}

WaypointPath::WaypointPath(const Eigen::VectorXd& times_s,
                           const Eigen::Matrix3Xd& points_m)
    : times_(times_s), points_(points_m), basis_(MakeBasis(times_s)) {
  const int k = static_cast<int>(times_.size());
  if (points_.cols() != k) {
    throw std::invalid_argument("waypoint path: " + std::to_string(k) + " times but " +
                                std::to_string(points_.cols()) + " points");
  }
  for (int i = 0; i < k; ++i) {
    if (!points_.col(i).allFinite()) {
      throw std::invalid_argument("waypoint " + std::to_string(i + 1) +
                                  ": position is not finite");
    }
  }
  // Rows: position at each waypoint time, then velocity and acceleration
  // zero at both ends. Unknowns: the K + 4 control points.
  const int n = basis_.num_control_points();
  const int p = basis_.degree();
  std::vector<Eigen::Triplet<double>> entries;
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, 3);
  Eigen::MatrixXd local(3, p + 1);
  auto add_row = [&](int row, double t, int order) {
    const int first = basis_.Evaluate(t, 2, local);
    for (int r = 0; r <= p; ++r) {
      if (local(order, r) != 0.0) entries.emplace_back(row, first + r, local(order, r));
    }
  };
  for (int i = 0; i < k; ++i) {
    add_row(i, times_[i], 0);
    rhs.row(i) = points_.col(i).transpose();
  }
  add_row(k, times_[0], 1);
  add_row(k + 1, times_[0], 2);
  add_row(k + 2, times_[k - 1], 1);
  add_row(k + 3, times_[k - 1], 2);
  Eigen::SparseMatrix<double> a(n, n);
  a.setFromTriplets(entries.begin(), entries.end());
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
  lu.compute(a);
  if (lu.info() != Eigen::Success) {
    throw std::invalid_argument("waypoint path: interpolation system is singular");
  }
  const Eigen::MatrixXd solution = lu.solve(rhs);
  control_points_ = solution.transpose();
  // Control points of the derivative splines: q_i = p (c_{i+1} - c_i) /
  // (u_{i+p+1} - u_{i+1}), applied twice.
  const auto& u = basis_.knots();
  Eigen::Matrix3Xd velocity = Eigen::Matrix3Xd::Zero(3, n - 1);
  for (int i = 0; i + 1 < n; ++i) {
    const double span = u[i + p + 1] - u[i + 1];
    if (span > 0) velocity.col(i) = p * (control_points_.col(i + 1) - control_points_.col(i)) / span;
  }
  acceleration_points_ = Eigen::Matrix3Xd::Zero(3, n - 2);
  for (int i = 0; i + 2 < n; ++i) {
    const double span = u[i + p + 1] - u[i + 2];
    if (span > 0) acceleration_points_.col(i) = (p - 1) * (velocity.col(i + 1) - velocity.col(i)) / span;
  }
}

Eigen::Vector3d WaypointPath::MaxAcceleration(double ta, double tb) const {
  const int p = basis_.degree();
  Eigen::MatrixXd local(1, p + 1);
  const int first_a = basis_.Evaluate(std::clamp(ta, t0(), tf()), 0, local);
  const int first_b = basis_.Evaluate(std::clamp(tb, t0(), tf()), 0, local);
  const int hi = std::min(static_cast<int>(acceleration_points_.cols()) - 1, first_b + p - 2);
  Eigen::Vector3d bound = Eigen::Vector3d::Zero();
  for (int i = std::max(0, first_a); i <= hi; ++i) bound = bound.cwiseMax(acceleration_points_.col(i).cwiseAbs());
  return bound;
}

void WaypointPath::Evaluate(double t, int max_order,
                            Eigen::Ref<Eigen::Matrix3Xd> out) const {
  CheckTime(t, max_order);
  const int p = basis_.degree();
  Eigen::MatrixXd local(max_order + 1, p + 1);
  const int first = basis_.Evaluate(t, max_order, local);
  out = control_points_.middleCols(first, p + 1) * local.transpose();
}

std::string WaypointPath::Describe() const {
  std::ostringstream s;
  s << "waypoints: " << times_.size() << " points over [" << t0() << ", " << tf()
    << "] s, quintic, rest to rest";
  return s.str();
}

}  // namespace dcdc
