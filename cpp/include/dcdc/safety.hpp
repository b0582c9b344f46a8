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
// t, minimised exactly at its breakpoints. A broad phase (a uniform grid over
// each segment's swept, error-inflated boxes, cpp/src/broad_phase.hpp: linear
// in the team's size at bounded density) skips pairs that cannot come within
// the threshold; a skipped pair is at least the threshold apart, so any
// threshold above the clearance gives the same bound. Of equal bounds the
// earliest segment and then the smallest ids are reported.
//
// Threads (dcdc/threads.hpp): the segments run in parallel in blocks of a
// fixed number of consecutive segments, each block keeping its own best,
// merged afterwards in segment order; the narrow phase skips only pairs
// strictly worse than a bound already merged or found in the block. So the
// certificate, its worst pair, time and counts are the same, bitwise, for
// any thread count.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "dcdc/deformation.hpp"
#include "dcdc/obstacles.hpp"

namespace dcdc {

struct PlanCertificateOptions {
  double delta_m = 0.5;      // per-axis tracking error bound
  double epsilon_m = 0.3;    // half-side of each vehicle's box
  double segment_s = 0.05;   // segment length h (seconds); the error bound scales with h^2
  // Pairs whose swept boxes stay farther apart than this are not examined
  // (their distance is at least this); 0: automatic, (2 (delta + epsilon) +
  // 1 m) 2^k with k <= 12 the smallest above the nearest pair at about 33 segment
  // ends (all pairs for teams of up to 64).
  double broad_phase_m = 0.0;
  // Each vehicle's box grown by delta must also clear every obstacle while
  // it is active, and stay inside the geofence (obstacles.hpp): the same
  // segments, with the path's curvature added to the interpolation error
  // (Path::MaxAcceleration), bound each agent's distance to each piece by
  // min over the segment of max_k (y_k . L(t) - h_k - |y_k| . e), a convex
  // piecewise-linear function of t, minimised exactly; and its depth in the
  // geofence by min_k min(h_k - y_k . L(ends)) - |y_k| . e. An agent whose
  // swept box is no nearer an obstacle's bounding box than the nearest
  // bound so far is skipped (it cannot be nearer), so the worst one is exact.
  std::vector<Obstacle> obstacles;
  Geofence geofence;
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
  // Obstacles (options.obstacles): the clearance is the guaranteed lower
  // bound on the Chebyshev distance from any agent's desired position to
  // any active obstacle, minus delta + epsilon (m): positive, every
  // vehicle's box clears every obstacle. Infinite when there is none.
  bool obstacles_ok = true;
  double obstacle_clearance_lower_bound_m = std::numeric_limits<double>::infinity();
  int worst_obstacle = -1;            // its index in options.obstacles
  int worst_obstacle_agent = 0;       // agent id
  double worst_obstacle_time_s = 0.0;
  // The same at the segment ends of the agents examined (exact there: an
  // upper bound on the true clearance).
  double obstacle_sampled_min_m = std::numeric_limits<double>::infinity();
  long long obstacle_candidates = 0;  // agent-obstacle-segments given a narrow phase
  // Geofence: how far inside it every vehicle's box grown by delta stays
  // (the smallest (O2) minus delta + epsilon, m); infinite without one.
  bool geofence_ok = true;
  double geofence_clearance_lower_bound_m = std::numeric_limits<double>::infinity();
  int geofence_worst_agent = 0;       // agent id
  double geofence_worst_time_s = 0.0;
  double seconds = 0.0;
};

// Certifies `params` of `deformation` over its whole interval [t0, tf].
// Throws std::invalid_argument for bad options or parameters.
PlanCertificate CertifyPlan(const Deformation& deformation, const Eigen::VectorXd& params,
                            const PlanCertificateOptions& options);

// ---------------------------------------------------------------------------
// The bounds certificate (DESIGN.md §2; the paper's Algorithm 1 done right).
//
// Before any fit: does EVERY admissible choice of weights keep every pair
// of desired positions more than 2 (delta + epsilon) apart (Chebyshev)? The
// admissible set is a product over followers of capped simplices
// {beta_i : sum_j beta_ij = 1, beta_min <= beta_ij <= beta_max} and of the
// alpha range. A plan whose weights are admissible at every t (containment,
// which the fit guarantees on the control points) then has its desired
// positions certified at every t, with no time sampling at all.
//
// With r = p - d (the path cancels in p_i - p_h), r_b = alpha_b a_b for a
// boundary leader, r_C = 0, and r_i = sum_j beta_ij r_j for a follower.
// Two leader motions are covered:
//   * kUniform (the paper's): one alpha for all boundary leaders. Then
//     r = alpha * r|_(alpha=1): every distance scales linearly with alpha, so
//     one minimisation at alpha = 1 gives the clearance for any alpha and
//     alpha_min = required / clearance(1) in closed form.
//   * kIndependent: each alpha_b anywhere in [alpha_lo, alpha_hi] on its own.
//     This is what the fit produces (one spline per boundary leader), so only
//     this mode makes a fitted plan safe by construction.
//
// Method: branch and bound per pair over the pair's own variables (for each
// follower among the two agents and their ancestors, all but its last
// weight, the last being 1 minus the others; in kIndependent the ancestors'
// alphas too). On a box of variables, affine arithmetic encloses
// D = r_i - r_h (every r is multi-affine in the variables, each follower's
// weights entering each product once), so
//   min over the box of max_q |D_q|  >=  max_q max(0, |D_q^0| - rad_q),
// a lower bound that is exact to first order in the box size (to second
// order with the two-axis bound of the implementation); each follower's
// weights are optimised together under their sum, so the bound is that of
// the linear programme over box and simplex. Any admissible point gives an
// upper bound (and the witness; a coordinate descent finds it).
//
// The search is one best-first branch and bound over the boxes of every
// candidate pair at once, so the lower bound it has proven (the smallest
// bound of any open box) only rises, and it stops as soon as it can:
//   1. the verdict first: SAFE once that lower bound exceeds
//      2 (delta + epsilon), NOT CERTIFIED once a witness comes that close;
//   2. then the numbers: boxes are split until the two bounds agree within
//      `tolerance_m`, for at most as many boxes again as the verdict took
//      or `refine_boxes`, whichever is more;
//   3. never beyond `budget_s` of wall time or `max_boxes` boxes, and never
//      after `progress` returned false (an interrupt): then the answer is what
//      was proven, UNDECIDED when the requirement lies between the bounds.
// Candidate pairs come from a broad phase: each agent's reachable set is
// enclosed in a box (a greedy linear programme over each capped simplex,
// layer by layer), and a uniform grid of those boxes yields the pairs less
// than a reach apart (doubled until it exceeds the best upper bound); every
// candidate's first box (the whole admissible set, bounded by affine
// arithmetic over forms computed once for the whole team) decides most
// pairs in one step, and only the rest get a problem of their own.
//
// Threads (dcdc/threads.hpp): boxes are evaluated in parallel in batches of
// a fixed size (candidates' first boxes; the children of the best open
// boxes), each against the witness known when its batch began, and applied
// in the batch's order on the calling thread. The answer, witness and
// counts are the same, bitwise, for any thread count; `progress`, the
// budget and the box limit are checked on the calling thread between
// batches (a batch is milliseconds, so an interrupt still stops promptly).
enum class AlphaMode { kUniform, kIndependent };

// Where a bounds certificate's search is, reported to
// BoundsCertificateOptions::progress about every progress_interval_s.
struct BoundsProgress {
  const char* phase = "";        // "pairs": first boxes of the candidates; "refine": branch and bound
  long long pairs_done = 0;      // candidates given their first box
  long long pairs_total = 0;     // candidates known so far
  long long open_pairs = 0;      // pairs with a box not yet decided
  long long boxes = 0;           // boxes evaluated
  double lower_m = 0.0;          // proven clearance so far (the certificate's metres)
  double upper_m = 0.0;          // best witness so far (infinity: none yet)
  double required_m = 0.0;       // 2 (delta + epsilon)
  double seconds = 0.0;          // since the search started
  double budget_s = 0.0;         // infinity: none
  double seconds_left = 0.0;     // estimate for the "pairs" phase; NaN when unknown
};
// Returns false to stop the search (it then returns what it proved).
using BoundsProgressFn = std::function<bool(const BoundsProgress&)>;

// How a search ended.
enum class BoundsStop {
  kConverged,    // the bounds agree within tolerance_m
  kRefineLimit,  // the verdict is settled; refine_boxes ran out before the tolerance
  kBudget,       // budget_s ran out
  kMaxBoxes,     // max_boxes ran out
  kInterrupted,  // progress returned false (Ctrl-C)
};
const char* BoundsStopName(BoundsStop stop);

struct BoundsCertificateOptions {
  double delta_m = 0.5;    // per-axis tracking error bound
  double epsilon_m = 0.3;  // half-side of each vehicle's box
  AlphaMode alpha_mode = AlphaMode::kUniform;
  // The alpha range covered; NaN: the team's [alpha_min, alpha_max].
  double alpha_min = std::numeric_limits<double>::quiet_NaN();
  double alpha_max = std::numeric_limits<double>::quiet_NaN();
  // Once the verdict is settled, boxes are split until the lower and upper
  // bounds agree within tolerance_m (at alpha = 1 in kUniform), for at most
  // max(refine_boxes, the boxes the verdict took) more boxes (refine_boxes
  // = 0: stop at the verdict).
  double tolerance_m = 1e-4;
  long long refine_boxes = 20'000;
  // Hard limits: boxes in all, and seconds of wall time (infinity: none).
  long long max_boxes = 2'000'000'000;
  double budget_s = std::numeric_limits<double>::infinity();
  BoundsProgressFn progress;          // optional
  double progress_interval_s = 0.5;
  std::string IsValid() const;      // "" when usable
};

struct BoundsCertificate {
  bool safe = false;       // clearance_lower_bound_m > required_m, proven
  // The verdict is settled: safe, or a witness at most required_m apart.
  // false: UNDECIDED (the search stopped with the requirement between the bounds).
  bool decided = true;
  BoundsStop stop = BoundsStop::kConverged;
  double required_m = 0.0; // 2 (delta + epsilon)
  double alpha_min = 0.0, alpha_max = 0.0;  // the alpha range covered
  AlphaMode alpha_mode = AlphaMode::kUniform;
  // No admissible weights bring any pair closer than this (Chebyshev, m).
  double clearance_lower_bound_m = 0.0;
  // The witness weights bring worst_pair this close (an upper bound;
  // infinity when the search stopped before any candidate was examined).
  double clearance_upper_bound_m = 0.0;
  int worst_pair[2] = {0, 0};  // ids (0, 0: no witness)
  // The witness: alphas of the boundary leaders (Team::boundary() order) and
  // every follower's weights (Team::followers() order, leaders order);
  // weights not involved in worst_pair are the reference weights.
  Eigen::VectorXd witness_alphas;
  std::vector<Eigen::VectorXd> witness_betas;
  // Followers with identical leader sets (Team::uncertifiable_pairs): no
  // bound-based certificate can separate them (DESIGN.md §2 item 3).
  std::vector<std::pair<int, int>> uncertifiable_pairs;
  // Pairs not yet proven farther apart than min(required, upper bound -
  // tolerance): how many, and the first ones (ids) by their lower bound.
  long long open_pair_count = 0;
  std::vector<std::pair<int, int>> open_pairs;
  long long candidate_pairs = 0;  // pairs given to the branch and bound
  long long boxes = 0;            // boxes evaluated
  double seconds = 0.0;
};

// Certifies `team`'s bounds. Throws std::invalid_argument for bad options.
BoundsCertificate CertifyBounds(const Team& team, const BoundsCertificateOptions& options);

// alpha_min: the smallest lower end alpha_lo of [alpha_lo, alpha_max] for
// which the bounds certificate holds. The property is monotone in both
// modes: lowering alpha_lo only enlarges the admissible set, so the minimum
// distance can only drop (and in kUniform it is exactly linear in alpha).
// So the fast search is closed-form (kUniform) or a bisection
// (kIndependent), and the paper's scan, from alpha_max down in steps of
// `step` keeping the last value that passed (not the first that failed,
// DESIGN.md §2 item 4), returns the same grid value.
struct AlphaMinOptions {
  BoundsCertificateOptions certificate;  // mode, delta, epsilon, alpha_max (NaN: the team's)
  double step = 0.0;          // > 0: also run the paper's scan with this step
  double precision = 1e-4;    // bisection precision on alpha (kIndependent)
  // certificate.budget_s bounds the whole search (every evaluation), and
  // certificate.progress sees each evaluation's progress.
  std::string IsValid() const;
};

struct AlphaMinResult {
  bool found = false;      // some alpha_lo in (0, alpha_max] certifies
  double alpha_min = 0.0;  // smallest certified alpha_lo found by the fast search
  double alpha_max = 0.0;
  // kUniform: the proven clearance at alpha = 1 (all distances scale with alpha).
  double clearance_at_unit_alpha_m = 0.0;
  BoundsCertificate certificate;  // at alpha_min (its worst pair binds)
  // The largest alpha_lo the search found not certified (a witness in
  // kUniform, not proven safe in kIndependent): alpha_min lies in
  // (alpha_not_certified, alpha_min], within `precision` unless the search
  // stopped early (certificate.stop says why).
  double alpha_not_certified = 0.0;
  // The certificate of the team's own range [team alpha_min, alpha_max],
  // from the same search in kUniform and one of the probes in kIndependent.
  BoundsCertificate team_certificate;
  int evaluations = 0;            // certificates computed by the fast search
  double seconds = 0.0;
  // With step > 0: the same answer on the grid alpha_max - k step, by the
  // fast search (grid_alpha_min) and by the paper's scan.
  bool grid_found = false;
  double grid_alpha_min = 0.0;
  bool scan_found = false;
  double scan_alpha_min = 0.0;     // smallest grid value that passed
  double scan_first_failed = 0.0;  // what the printed Algorithm 1 returns (NaN if none failed)
  int scan_evaluations = 0;
  double scan_seconds = 0.0;
};

AlphaMinResult ComputeAlphaMin(const Team& team, const AlphaMinOptions& options);

}  // namespace dcdc
