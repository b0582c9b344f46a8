#include "obstacle_sweep.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace dcdc::internal {

double MinOfMaxLines(const Eigen::VectorXd& c, const Eigen::VectorXd& d, double* at) {
  // The upper envelope f(s) = max_k (c_k + s d_k) is convex: bisect on the
  // sign of its slope (the slopes of the lines that attain it).
  auto slopes = [&](double s, double* value, double* low, double* high) {
    *value = -std::numeric_limits<double>::infinity();
    for (Eigen::Index k = 0; k < c.size(); ++k) *value = std::max(*value, c[k] + s * d[k]);
    *low = std::numeric_limits<double>::infinity();
    *high = -*low;
    const double tie = 1e-12 * (1.0 + std::abs(*value));
    for (Eigen::Index k = 0; k < c.size(); ++k) {
      if (c[k] + s * d[k] >= *value - tie) {
        *low = std::min(*low, d[k]);
        *high = std::max(*high, d[k]);
      }
    }
  };
  double value, low, high;
  slopes(0.0, &value, &low, &high);
  if (high >= 0.0) {  // already rising at 0
    *at = 0.0;
    return value;
  }
  slopes(1.0, &value, &low, &high);
  if (low <= 0.0) {   // still falling at 1
    *at = 1.0;
    return value;
  }
  double a = 0.0, b = 1.0;
  for (int it = 0; it < 60 && b - a > 1e-15; ++it) {
    const double s = 0.5 * (a + b);
    slopes(s, &value, &low, &high);
    if (low <= 0.0 && high >= 0.0) {
      a = b = s;
      break;
    }
    (high < 0.0 ? a : b) = s;
  }
  const double s = 0.5 * (a + b);
  slopes(s, &value, &low, &high);
  // The minimum lies in [a, b]; f can be below f(s) there by at most the
  // steepest slope times the distance.
  *at = s;
  return value - d.cwiseAbs().maxCoeff() * (b - a);
}

void ObstacleTally::Merge(const ObstacleTally& later) {
  candidates += later.candidates;
  sampled = std::min(sampled, later.sampled);
  if (later.worst_obstacle >= 0 && later.nearest < nearest) {
    nearest = later.nearest;
    worst_obstacle = later.worst_obstacle;
    worst_agent = later.worst_agent;
    worst_time = later.worst_time;
  }
  if (later.fence_agent >= 0 && later.fence < fence) {
    fence = later.fence;
    fence_agent = later.fence_agent;
    fence_time = later.fence_time;
  }
}

ObstacleSweep::ObstacleSweep(const Deformation& deformation, const PlanCertificateOptions& options)
    : deformation_(deformation), options_(options), margin_(options.delta_m + options.epsilon_m) {}

void ObstacleSweep::Segment(double ta, double tb, const Eigen::Matrix3Xd& ra, const Eigen::Matrix3Xd& rb,
                            const Eigen::Matrix3Xd& err, double nearest, ObstacleTally* t) const {
  if (empty()) return;
  const Path& path = deformation_.path();
  const double h = tb - ta;
  t->pa = ra.colwise() + path.Position(ta);
  t->pb = rb.colwise() + path.Position(tb);
  t->e = err.colwise() + (h * h / 8.0) * path.MaxAcceleration(ta, tb);
  t->lo = t->pa.cwiseMin(t->pb) - t->e;
  t->hi = t->pa.cwiseMax(t->pb) + t->e;
  Obstacles(ta, tb, nearest, t);
  Fence(ta, tb, t);
}

void ObstacleSweep::Obstacles(double ta, double tb, double proven, ObstacleTally* t) const {
  const int n = static_cast<int>(t->pa.cols());
  if (options_.obstacles.empty() || n == 0) return;
  const Eigen::Vector3d team_lo = t->lo.rowwise().minCoeff(), team_hi = t->hi.rowwise().maxCoeff();
  // Chebyshev gap between two boxes: a lower bound on the distance between
  // any of their points; boxes that overlap bound nothing (a point may be
  // deep inside the obstacle), so -infinity, never skipped.
  auto gap = [](const Eigen::Vector3d& alo, const Eigen::Vector3d& ahi, const Eigen::Vector3d& blo,
                const Eigen::Vector3d& bhi) {
    const double g = std::max((blo - ahi).maxCoeff(), (alo - bhi).maxCoeff());
    return g > 0 ? g : -std::numeric_limits<double>::infinity();
  };
  // The best bound known: the earlier segments' and this run's own. What
  // cannot beat it cannot be the worst (ties keep the earlier).
  auto nearest = [&] { return std::min(proven, t->nearest); };
  Eigen::VectorXd& c = t->c;
  Eigen::VectorXd& d = t->d;
  for (size_t o = 0; o < options_.obstacles.size(); ++o) {
    const Obstacle& obstacle = options_.obstacles[o];
    if (!obstacle.ActiveDuring(ta, tb)) continue;
    if (gap(team_lo, team_hi, obstacle.lower, obstacle.upper) >= nearest()) continue;
    // The part of the segment where the obstacle stands: s in [s_lo, s_hi].
    const double s_lo = std::max(0.0, (obstacle.t_begin - ta) / (tb - ta));
    const double s_hi = std::min(1.0, (obstacle.t_end - ta) / (tb - ta));
    for (int i = 0; i < n; ++i) {
      if (gap(t->lo.col(i), t->hi.col(i), obstacle.lower, obstacle.upper) >= nearest()) continue;
      ++t->candidates;
      // The interpolation restricted to [s_lo, s_hi], from a to b.
      const Eigen::Vector3d ends = t->pb.col(i) - t->pa.col(i);
      const Eigen::Vector3d a = t->pa.col(i) + s_lo * ends, b = t->pa.col(i) + s_hi * ends;
      const Eigen::Vector3d e = t->e.col(i);
      double bound = std::numeric_limits<double>::infinity(), at = 0.0;
      for (const ConvexPiece& piece : obstacle.pieces) {
        const Eigen::Index k = piece.directions.cols();
        c.resize(k);
        d.resize(k);
        double quick = -std::numeric_limits<double>::infinity();
        for (Eigen::Index j = 0; j < k; ++j) {
          const auto y = piece.directions.col(j);
          c[j] = y.dot(a) - piece.support[j] - y.cwiseAbs().dot(e);
          d[j] = y.dot(b - a);
          quick = std::max(quick, std::min(c[j], c[j] + d[j]));
        }
        // max_j min over the segment is below the minimum of the max: only a
        // piece that might beat the best so far gets the exact minimum.
        if (quick >= bound || quick >= nearest()) continue;
        double s = 0.0;
        const double value = MinOfMaxLines(c, d, &s);
        if (value < bound) {
          bound = value;
          at = s;
        }
      }
      // Sampled: the segment's own ends, where the obstacle stands.
      if (s_lo == 0.0) t->sampled = std::min(t->sampled, OutsideClearance(obstacle.pieces, t->pa.col(i)));
      if (s_hi == 1.0) t->sampled = std::min(t->sampled, OutsideClearance(obstacle.pieces, t->pb.col(i)));
      if (bound < nearest()) {
        t->nearest = bound;
        t->worst_obstacle = static_cast<int>(o);
        t->worst_agent = i;
        t->worst_time = ta + (s_lo + at * (s_hi - s_lo)) * (tb - ta);
      }
    }
  }
}

void ObstacleSweep::Fence(double ta, double tb, ObstacleTally* t) const {
  const ConvexPiece& region = options_.geofence.region;
  if (!options_.geofence.enabled()) return;
  for (int i = 0; i < t->pa.cols(); ++i) {
    for (Eigen::Index k = 0; k < region.directions.cols(); ++k) {
      const auto y = region.directions.col(k);
      const double slack = y.cwiseAbs().dot(t->e.col(i));
      const double at_a = region.support[k] - y.dot(t->pa.col(i)) - slack;
      const double at_b = region.support[k] - y.dot(t->pb.col(i)) - slack;
      const double inside = std::min(at_a, at_b);
      if (inside < t->fence) {
        t->fence = inside;
        t->fence_agent = i;
        t->fence_time = at_a <= at_b ? ta : tb;
      }
    }
  }
}

void ObstacleSweep::Finish(const ObstacleTally& t, PlanCertificate* cert) const {
  cert->obstacle_candidates = t.candidates;
  if (t.worst_obstacle >= 0) {
    cert->obstacle_clearance_lower_bound_m = t.nearest - margin_;
    cert->obstacle_sampled_min_m = t.sampled - margin_;
    cert->worst_obstacle = t.worst_obstacle;
    cert->worst_obstacle_agent = deformation_.team().agent(t.worst_agent).id;
    cert->worst_obstacle_time_s = t.worst_time;
  }
  cert->obstacles_ok = !(cert->obstacle_clearance_lower_bound_m <= 0.0);
  if (t.fence_agent >= 0) {
    cert->geofence_clearance_lower_bound_m = t.fence - margin_;
    cert->geofence_worst_agent = deformation_.team().agent(t.fence_agent).id;
    cert->geofence_worst_time_s = t.fence_time;
  }
  cert->geofence_ok = !(cert->geofence_clearance_lower_bound_m <= 0.0);
}

}  // namespace dcdc::internal
