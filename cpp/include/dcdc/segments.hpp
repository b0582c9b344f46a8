// The two kernels of the certificates of curves that are not a deformation:
// the whole mission's (python/dcdc/mission/certify.py), its stop's
// (mission/stop.py) and a show file's (show/certify.py). Each cuts every
// agent's curve into segments of one length; on segment k agent i lies in a
// box [lo, hi] (its two ends' box grown by its interpolation error bound
// E = h^2 / 8 max|p''|, docs/mission.md, "The certificate"), and between the
// ends it is within E, axis by axis, of the chord.
//
// Both run on the core's threads (dcdc/threads.hpp) and give the same
// answer, in the same order, for any thread count.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace dcdc {

// Row-major (rows, columns) arrays, as numpy hands them over.
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// The near pairs of the broad phase, segment by segment: every pair i < j
// of agents whose boxes on the same segment are less than `threshold` apart
// in the Chebyshev (max-axis) metric, with that gap (0 where they overlap).
struct SegmentPairs {
  std::vector<int> segment, first, second;  // k, i < j (0-based agent indices)
  std::vector<double> gap;                  // m: max_q max(lo_i - hi_j, lo_j - hi_i, 0)
};

// lo, hi: (segments * agents, dims) with dims 2 or 3, row k * agents + i
// the box of agent i on segment k (lo <= hi). threshold: finite, >= 0, m.
// The pairs come sorted by segment, then i, then j. Every pair with gap <
// threshold is reported and no other (the uniform grid of the plan
// certificate, one per segment; a 2-D box is a 3-D one of zero height).
// Throws std::invalid_argument on a bad shape or threshold, or boxes that
// are not finite or have lo > hi.
SegmentPairs NearSegmentPairs(const Eigen::Ref<const RowMatrixXd>& lo, const Eigen::Ref<const RowMatrixXd>& hi,
                              int agents, double threshold);

// The exact least distance on a segment, row by row:
//   value = min over s in [0, 1] of max_q (|a_q + s b_q| - e_q)
// with a the pair's difference at the segment's start, b its change to the
// end and e the sum of the two agents' error bounds (all (rows, 3), m; e may
// be +inf on an axis that does not count). The function of s is convex and
// piecewise linear, so its minimum is at s = 0, s = 1, a root of some
// a_q + s b_q, or where two of its lines +-(a_q + s b_q) - e_q cross: the
// least over these 17 candidates, the first of them on a tie, is exact up to
// rounding. `value` and `s` get one entry per row.
void SegmentLowerBound(const Eigen::Ref<const RowMatrixXd>& a, const Eigen::Ref<const RowMatrixXd>& b,
                       const Eigen::Ref<const RowMatrixXd>& e, Eigen::VectorXd* value, Eigen::VectorXd* s);

}  // namespace dcdc
