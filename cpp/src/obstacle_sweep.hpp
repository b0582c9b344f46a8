// Internal to the plan certificate: the obstacle and geofence part, swept
// over the same segments as the pairs (see safety.hpp, PlanCertificateOptions).
#pragma once

#include <Eigen/Core>

#include "dcdc/safety.hpp"

namespace dcdc::internal {

class ObstacleSweep {
 public:
  ObstacleSweep(const Deformation& deformation, const PlanCertificateOptions& options);

  bool empty() const { return options_.obstacles.empty() && !options_.geofence.enabled(); }

  // Segment [ta, tb]: positions relative to the path at its ends (3 x N)
  // and the per-axis bound on their distance from the linear interpolation.
  void Segment(double ta, double tb, const Eigen::Matrix3Xd& ra, const Eigen::Matrix3Xd& rb,
               const Eigen::Matrix3Xd& err);

  // Writes the obstacle and geofence fields (and their verdicts) into cert.
  void Finish(PlanCertificate* cert) const;

 private:
  void Obstacles(double ta, double tb);
  void Fence(double ta, double tb);

  const Deformation& deformation_;
  const PlanCertificateOptions& options_;
  double margin_;                 // delta + epsilon
  Eigen::Matrix3Xd pa_, pb_, e_;  // absolute ends and errors of the current segment
  Eigen::Matrix3Xd lo_, hi_;      // swept boxes
  double nearest_;                // the smallest distance bound so far (before the margin)
  int worst_obstacle_ = -1, worst_agent_ = -1;
  double worst_time_ = 0.0, sampled_ = 0.0;
  long long candidates_ = 0;
  double fence_ = 0.0;
  int fence_agent_ = -1;
  double fence_time_ = 0.0;
};

// min over s in [0, 1] of max_k (c_k + s d_k), a lower bound within
// rounding (the minimum of a convex piecewise-linear function); *at gets s.
double MinOfMaxLines(const Eigen::VectorXd& c, const Eigen::VectorXd& d, double* at);

}  // namespace dcdc::internal
