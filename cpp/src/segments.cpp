#include "dcdc/segments.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "broad_phase.hpp"
#include "parallel.hpp"

namespace dcdc {

SegmentPairs NearSegmentPairs(const Eigen::Ref<const RowMatrixXd>& lo, const Eigen::Ref<const RowMatrixXd>& hi,
                              int agents, double threshold) {
  std::ostringstream e;
  const Eigen::Index rows = lo.rows(), dims = lo.cols();
  if (hi.rows() != rows || hi.cols() != dims)
    e << "lo and hi must have one shape, got " << rows << " x " << dims << " and " << hi.rows() << " x " << hi.cols();
  else if (dims != 2 && dims != 3)
    e << "the boxes must have 2 or 3 axes, got " << dims;
  else if (agents < 0 || (agents == 0 && rows != 0) || (agents > 0 && rows % agents != 0))
    e << rows << " box rows are not whole segments of " << agents << " agents";
  else if (!(threshold >= 0) || !std::isfinite(threshold))
    e << "the threshold must be finite and >= 0 m, got " << threshold;
  else if (!lo.allFinite() || !hi.allFinite())
    e << "the boxes must be finite";
  else if ((lo.array() > hi.array()).any())
    e << "every box must have lo <= hi";
  if (!e.str().empty()) throw std::invalid_argument("near segment pairs: " + e.str());

  SegmentPairs out;
  if (agents < 2) return out;
  const long long segments = rows / agents;
  std::vector<std::vector<std::pair<int, int>>> found(static_cast<size_t>(segments));
  const auto one_segment = [&](long long k) {
    Eigen::Matrix3Xd l = Eigen::Matrix3Xd::Zero(3, agents), h = Eigen::Matrix3Xd::Zero(3, agents);
    const Eigen::Index first_row = k * agents;
    for (int i = 0; i < agents; ++i) {
      for (Eigen::Index q = 0; q < dims; ++q) {
        l(q, i) = lo(first_row + i, q);
        h(q, i) = hi(first_row + i, q);
      }
    }
    std::vector<std::pair<int, int>>& pairs = found[static_cast<size_t>(k)];
    internal::GridBroadPhase grid;
    grid.ForEach(l, h, threshold, [&](int i, int j) { pairs.emplace_back(i, j); });
    std::sort(pairs.begin(), pairs.end());  // the grid's order depends on the boxes
  };
  // A segment is a grid over the team: worth a thread from a few thousand boxes.
  internal::ParallelFor(segments, one_segment, std::max<long long>(1, 4096 / agents));

  size_t total = 0;
  for (const auto& pairs : found) total += pairs.size();
  out.segment.reserve(total);
  out.first.reserve(total);
  out.second.reserve(total);
  out.gap.reserve(total);
  for (long long k = 0; k < segments; ++k) {
    for (const auto& [i, j] : found[static_cast<size_t>(k)]) {
      const Eigen::Index ri = k * agents + i, rj = k * agents + j;
      double gap = 0.0;
      for (Eigen::Index q = 0; q < dims; ++q) {
        gap = std::max(gap, std::max(lo(ri, q) - hi(rj, q), lo(rj, q) - hi(ri, q)));
      }
      if (!(gap < threshold)) continue;  // overlapping boxes at threshold 0: the grid's test is < 0 per axis
      out.segment.push_back(static_cast<int>(k));
      out.first.push_back(i);
      out.second.push_back(j);
      out.gap.push_back(gap);
    }
  }
  return out;
}

void SegmentLowerBound(const Eigen::Ref<const RowMatrixXd>& a, const Eigen::Ref<const RowMatrixXd>& b,
                       const Eigen::Ref<const RowMatrixXd>& e, Eigen::VectorXd* value, Eigen::VectorXd* s) {
  const Eigen::Index rows = a.rows();
  if (a.cols() != 3 || b.rows() != rows || b.cols() != 3 || e.rows() != rows || e.cols() != 3) {
    std::ostringstream m;
    m << "segment lower bound: a, b and e must be (rows, 3) of one shape, got " << a.rows() << " x " << a.cols()
      << ", " << b.rows() << " x " << b.cols() << " and " << e.rows() << " x " << e.cols();
    throw std::invalid_argument(m.str());
  }
  value->resize(rows);
  s->resize(rows);
  const auto row = [&](long long r) {
    double c[17];
    int n = 0;
    c[n++] = 0.0;
    c[n++] = 1.0;
    for (int q = 0; q < 3; ++q) {
      c[n++] = -a(r, q) / b(r, q);
      for (int p = q + 1; p < 3; ++p) {
        for (const double sq : {1.0, -1.0}) {
          for (const double sp : {1.0, -1.0}) {
            c[n++] = (sp * a(r, p) - e(r, p) - sq * a(r, q) + e(r, q)) / (sq * b(r, q) - sp * b(r, p));
          }
        }
      }
    }
    double best = std::numeric_limits<double>::quiet_NaN(), best_s = 0.0;
    for (int k = 0; k < n; ++k) {
      const double t = std::isfinite(c[k]) && c[k] >= 0.0 && c[k] <= 1.0 ? c[k] : 0.0;
      double v = -std::numeric_limits<double>::infinity();
      for (int q = 0; q < 3; ++q) v = std::max(v, std::abs(a(r, q) + t * b(r, q)) - e(r, q));
      if (k == 0 || v < best) {
        best = v;
        best_s = t;
      }
    }
    (*value)[r] = best;
    (*s)[r] = best_s;
  };
  internal::ParallelFor(rows, row, 4096);
}

}  // namespace dcdc
