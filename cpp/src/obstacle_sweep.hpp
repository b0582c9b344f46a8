// Internal to the plan certificate: the obstacle and geofence part, swept
// over the same segments as the pairs (see safety.hpp, PlanCertificateOptions).
#pragma once

#include <Eigen/Core>
#include <limits>

#include "dcdc/safety.hpp"

namespace dcdc::internal {

// What a run of consecutive segments found (one per block of the plan
// certificate's parallel segments, merged in segment order), with the
// working memory of its sweep.
struct ObstacleTally {
  double nearest = std::numeric_limits<double>::infinity();  // smallest distance bound (before the margin)
  int worst_obstacle = -1, worst_agent = -1;
  double worst_time = 0.0;
  double sampled = std::numeric_limits<double>::infinity();
  long long candidates = 0;
  double fence = std::numeric_limits<double>::infinity();
  int fence_agent = -1;
  double fence_time = 0.0;
  // Merges the tally of the segments that follow: ties keep the earlier.
  void Merge(const ObstacleTally& later);

  Eigen::Matrix3Xd pa, pb, e;  // absolute ends and errors of the current segment
  Eigen::Matrix3Xd lo, hi;     // swept boxes
  Eigen::VectorXd c, d;
};

class ObstacleSweep {
 public:
  ObstacleSweep(const Deformation& deformation, const PlanCertificateOptions& options);

  bool empty() const { return options_.obstacles.empty() && !options_.geofence.enabled(); }

  // Segment [ta, tb]: positions relative to the path at its ends (3 x N)
  // and the per-axis bound on their distance from the linear interpolation,
  // into `tally`. `nearest`: a distance bound already proven by earlier
  // segments (agents and pieces that cannot beat it or tally's are skipped;
  // the skipped ones are counted in neither candidates nor sampled).
  void Segment(double ta, double tb, const Eigen::Matrix3Xd& ra, const Eigen::Matrix3Xd& rb,
               const Eigen::Matrix3Xd& err, double nearest, ObstacleTally* tally) const;

  // Writes the obstacle and geofence fields of the merged tally (and their
  // verdicts) into cert.
  void Finish(const ObstacleTally& tally, PlanCertificate* cert) const;

 private:
  void Obstacles(double ta, double tb, double nearest, ObstacleTally* t) const;
  void Fence(double ta, double tb, ObstacleTally* t) const;

  const Deformation& deformation_;
  const PlanCertificateOptions& options_;
  double margin_;  // delta + epsilon
};

// min over s in [0, 1] of max_k (c_k + s d_k), a lower bound within
// rounding (the minimum of a convex piecewise-linear function); *at gets s.
double MinOfMaxLines(const Eigen::VectorXd& c, const Eigen::VectorXd& d, double* at);

}  // namespace dcdc::internal
