// The team's nominal path d(t): the bias shared by every primary leader,
// p_i(t) = alpha_i(t) a_i + d(t) (paper eq. 6). ENU metres, seconds.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <string>

#include "dcdc/bspline.hpp"

namespace dcdc {

// d(t) and its time derivatives up to snap.
class Path {
 public:
  virtual ~Path() = default;

  // Interval (s) on which the path is defined.
  virtual double t0() const = 0;
  virtual double tf() const = 0;

  // out.col(m) = d^m d / dt^m at t, m = 0..max_order (<= 4); metres and
  // m/s^m. `out` must have max_order + 1 columns. Throws std::out_of_range
  // for t outside [t0, tf].
  virtual void Evaluate(double t, int max_order,
                        Eigen::Ref<Eigen::Matrix3Xd> out) const = 0;

  // A one-line human description, e.g. "ellipse a=100 m b=80 m T=60 s".
  virtual std::string Describe() const = 0;

  // A guaranteed bound on |d''| per axis over [ta, tb] (m/s^2), within
  // [t0, tf]: the obstacle certificate's interpolation error (the pair
  // certificate does not need it: d cancels in p_i - p_j).
  virtual Eigen::Vector3d MaxAcceleration(double ta, double tb) const = 0;

  Eigen::Vector3d Position(double t) const;

 protected:
  void CheckTime(double t, int max_order) const;
};

// The paper's ellipse (§V): d(t) = c + (a cos(w t + phi), b sin(w t + phi), 0)
// with w = 2 pi / period. The paper uses a = 100 m, b = 80 m, period 60 s,
// c = (0, 0, 10) m, phi = 0, t in [0, 60] s.
class EllipsePath final : public Path {
 public:
  // Throws std::invalid_argument for non-finite values, a <= 0, b <= 0,
  // period <= 0 or tf <= t0.
  EllipsePath(double a_m, double b_m, double period_s,
              const Eigen::Vector3d& center_m, double t0_s, double tf_s,
              double phase_rad = 0.0);

  double t0() const override { return t0_; }
  double tf() const override { return tf_; }
  void Evaluate(double t, int max_order,
                Eigen::Ref<Eigen::Matrix3Xd> out) const override;
  std::string Describe() const override;
  // (a w^2, b w^2, 0), w = 2 pi / period, on any interval.
  Eigen::Vector3d MaxAcceleration(double ta, double tb) const override;

 private:
  double a_, b_, period_, t0_, tf_, phase_;
  Eigen::Vector3d center_;
};

// A path through timed waypoints: the quintic B-spline that interpolates
// every waypoint at its time and starts and ends at rest (zero velocity and
// acceleration), with interior knots at the waypoint times. It is C^4, so
// snap is continuous, as the IOFL controller needs.
class WaypointPath final : public Path {
 public:
  // times_s: K >= 2 strictly increasing finite times; points_m: 3 x K.
  // Throws std::invalid_argument naming the offending waypoint.
  WaypointPath(const Eigen::VectorXd& times_s, const Eigen::Matrix3Xd& points_m);

  double t0() const override { return basis_.t0(); }
  double tf() const override { return basis_.tf(); }
  void Evaluate(double t, int max_order,
                Eigen::Ref<Eigen::Matrix3Xd> out) const override;
  std::string Describe() const override;
  // The largest |control point| of d'' active on [ta, tb] (convex hull).
  Eigen::Vector3d MaxAcceleration(double ta, double tb) const override;

  const Eigen::VectorXd& times() const { return times_; }
  const Eigen::Matrix3Xd& points() const { return points_; }

 private:
  static BSplineBasis MakeBasis(const Eigen::VectorXd& times_s);

  Eigen::VectorXd times_;
  Eigen::Matrix3Xd points_;
  BSplineBasis basis_;
  Eigen::Matrix3Xd control_points_;
  Eigen::Matrix3Xd acceleration_points_;  // of d'' (The NURBS Book, eq. 3.4, twice)
};

}  // namespace dcdc
