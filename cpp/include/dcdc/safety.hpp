// The plan certificate (DESIGN.md §2): a guaranteed lower bound on the
// smallest Chebyshev distance between any two agents' desired positions over
// the whole continuous time interval, compared with 2 (delta + epsilon).
//
// Assumptions (paper §IV, corrected): every vehicle stays within `delta` of
// its desired position on each axis and fits in an axis-aligned box of
// half-side `epsilon`; then two vehicles cannot touch while their desired
// positions are more than 2 (delta + epsilon) apart on some axis (the max
// over axes, not the paper's AND over axes: DESIGN.md §2 item 1).
//
// Rigour between samples. Time is cut into segments of length h. For a pair
// (i, j) let D(t) = p_i(t) - p_j(t) = r_i(t) - r_j(t), with r = p - d the
// position relative to the path (d cancels). On a segment, each axis of D
// differs from its linear interpolation between the segment's ends by at
// most (h^2 / 8) max |D''| (the linear interpolation error bound), and
// |D''| <= |r_i''| + |r_j''|. Bounds on |r''| per agent, axis and segment are
// themselves guaranteed: each weight is a B-spline, so its value and first
// two derivatives lie within the extreme control points of it and of its
// derivative splines active on the segment (convex hull property), and
//   r_b = alpha_b a_b (primary leaders), r_C = 0,
//   r_i^(m) = sum_j sum_l C(m, l) beta_ij^(l) r_j^(m-l) (followers, as sum beta = 1)
// propagates interval bounds through the layers. The Chebyshev distance is
// then at least min_t max_q (|L_q(t)| - e_q) over the segment, L the linear
// interpolation and e the error bounds: a convex piecewise-linear function of
// t, minimised exactly at its breakpoints. A broad phase (sweep and prune
// over each segment's swept, error-inflated boxes) skips pairs that cannot
// come within the threshold.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "dcdc/deformation.hpp"

namespace dcdc {

struct PlanCertificateOptions {
  double delta_m = 0.5;      // per-axis tracking error bound
  double epsilon_m = 0.3;    // half-side of each vehicle's box
  double segment_s = 0.05;   // segment length h (seconds); the error bound scales with h^2
  // Pairs whose swept boxes stay farther apart than this are not examined
  // (their distance is at least this); 0: 2 (delta + epsilon) + 1 m.
  double broad_phase_m = 0.0;
  std::string IsValid() const;  // "" when usable
};

struct PlanCertificate {
  bool safe = false;                  // lower bound > required and containment holds
  double required_m = 0.0;            // 2 (delta + epsilon)
  double clearance_lower_bound_m = 0.0;  // guaranteed: no pair is ever closer
  bool lower_bound_is_threshold = false; // no pair came within the broad-phase threshold
  int worst_pair[2] = {0, 0};         // ids of the pair achieving the lower bound
  double worst_time_s = 0.0;          // where on its segment
  double sampled_min_m = 0.0;         // smallest distance at the segment ends (an upper bound)
  int sampled_pair[2] = {0, 0};
  double sampled_time_s = 0.0;
  bool containment_ok = false;        // every weight within its bounds, sums one (control points)
  double max_constraint_violation = 0.0;
  int segments = 0;
  long long candidate_pairs = 0;      // pair-segments examined by the narrow phase
  double max_interpolation_error_m = 0.0;  // largest per-axis error bound used
  double seconds = 0.0;
};

// Certifies `params` of `deformation` over its whole interval [t0, tf].
// Throws std::invalid_argument for bad options or parameters.
PlanCertificate CertifyPlan(const Deformation& deformation, const Eigen::VectorXd& params,
                            const PlanCertificateOptions& options);

}  // namespace dcdc
