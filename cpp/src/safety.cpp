#include "dcdc/safety.hpp"

#include "broad_phase.hpp"
#include "obstacle_sweep.hpp"
#include "parallel.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

namespace dcdc {
namespace {

// One weight's B-spline control points and those of its first two
// derivatives (The NURBS Book, eq. 3.4), for interval bounds.
struct WeightBounds {
  std::vector<double> p, q1, q2;

  WeightBounds(const std::vector<double>& points, const BSplineBasis& basis) : p(points) {
    const int n = static_cast<int>(p.size()), deg = basis.degree();
    const auto& u = basis.knots();
    q1.assign(std::max(0, n - 1), 0.0);
    for (int i = 0; i + 1 < n; ++i) {
      const double span = u[i + deg + 1] - u[i + 1];
      q1[i] = span > 0 ? deg * (p[i + 1] - p[i]) / span : 0.0;
    }
    q2.assign(std::max(0, n - 2), 0.0);
    for (int i = 0; i + 2 < n; ++i) {
      const double span = u[i + deg + 1] - u[i + 2];
      q2[i] = span > 0 ? (deg - 1) * (q1[i + 1] - q1[i]) / span : 0.0;
    }
  }

  // max |w^(order)| over t in a segment whose active control points start
  // at first_a (at its start) and first_b (at its end).
  double Max(int order, int first_a, int first_b, int deg) const {
    const std::vector<double>& c = order == 0 ? p : order == 1 ? q1 : q2;
    const int lo = std::max(0, first_a);
    const int hi = std::min(static_cast<int>(c.size()) - 1, first_b + deg - order);
    double m = 0.0;
    for (int i = lo; i <= hi; ++i) m = std::max(m, std::abs(c[i]));
    return m;
  }
};

// min over s in [0, 1] of max_q (|a_q + s b_q| - e_q): convex and piecewise
// linear, so its minimum is at an end or a breakpoint. Returns (value, s).
std::pair<double, double> SegmentLowerBound(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                            const Eigen::Vector3d& e) {
  auto f = [&](double s) {
    double m = -std::numeric_limits<double>::infinity();
    for (int q = 0; q < 3; ++q) m = std::max(m, std::abs(a[q] + s * b[q]) - e[q]);
    return m;
  };
  double best = f(0.0), best_s = 0.0;
  auto consider = [&](double s) {
    if (!(s > 0.0 && s < 1.0)) return;
    const double v = f(s);
    if (v < best) {
      best = v;
      best_s = s;
    }
  };
  if (f(1.0) < best) {
    best = f(1.0);
    best_s = 1.0;
  }
  for (int q = 0; q < 3; ++q) {
    if (b[q] != 0.0) consider(-a[q] / b[q]);  // |L_q| kinks at its root
    for (int r = q + 1; r < 3; ++r) {
      for (double sq : {1.0, -1.0}) {
        for (double sr : {1.0, -1.0}) {
          // sq (a_q + s b_q) - e_q = sr (a_r + s b_r) - e_r
          const double denom = sq * b[q] - sr * b[r];
          if (denom != 0.0) consider((sr * a[r] - e[r] - sq * a[q] + e[q]) / denom);
        }
      }
    }
  }
  return {best, best_s};
}

// Is (value, when, a, b) before the best (value, when, pair) so far, in
// lexicographic order? Deterministic ties, whatever the pair order.
template <typename When>
bool Before(double value, When when, int a, int b, double best, When best_when, const int* pair) {
  if (value != best) return value < best;
  if (when != best_when) return when < best_when;
  return a != pair[0] ? a < pair[0] : b < pair[1];
}

}  // namespace

std::string PlanCertificateOptions::IsValid() const {
  std::ostringstream s;
  if (!std::isfinite(delta_m) || delta_m < 0) s << "delta = " << delta_m << " m must be >= 0; ";
  if (!std::isfinite(epsilon_m) || epsilon_m < 0) s << "epsilon = " << epsilon_m << " m must be >= 0; ";
  if (!std::isfinite(segment_s) || segment_s <= 0) s << "segment = " << segment_s << " s must be > 0; ";
  if (!std::isfinite(broad_phase_m) || broad_phase_m < 0) {
    s << "broad-phase threshold = " << broad_phase_m << " m must be >= 0; ";
  }
  for (size_t k = 0; k < obstacles.size(); ++k) {
    const std::string problem = obstacles[k].IsValid();
    if (!problem.empty()) s << "obstacle " << k << ": " << problem << "; ";
  }
  if (geofence.enabled()) {
    const std::string problem = geofence.region.IsValid();
    if (!problem.empty()) s << "geofence: " << problem << "; ";
  }
  std::string out = s.str();
  if (out.size() >= 2) out.resize(out.size() - 2);
  return out;
}

PlanCertificate CertifyPlan(const Deformation& deformation, const Eigen::VectorXd& params,
                            const PlanCertificateOptions& options) {
  const std::string invalid = options.IsValid();
  if (!invalid.empty()) throw std::invalid_argument("certificate options: " + invalid);
  if (params.size() != deformation.num_parameters() || !params.allFinite()) {
    throw std::invalid_argument("certificate: the plan's parameters have the wrong size or are not finite");
  }
  const BSplineBasis& basis = deformation.basis();
  const int deg = basis.degree();
  if (deg < 2) {
    throw std::invalid_argument(
        "certificate: weights of degree 1 have no bounded second derivative; use degree >= 2");
  }
  const auto start = std::chrono::steady_clock::now();
  const Team& team = deformation.team();
  const int n_agents = team.size();
  const int n = basis.num_control_points();

  const double required = 2.0 * (options.delta_m + options.epsilon_m);
  const double violation = deformation.MaxConstraintViolation(params);

  // Interval data of every weight.
  std::vector<WeightBounds> alpha_bounds;
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    const int o = deformation.alpha_offset(static_cast<int>(s));
    alpha_bounds.emplace_back(std::vector<double>(params.data() + o, params.data() + o + n), basis);
  }
  std::vector<std::vector<WeightBounds>> beta_bounds(n_agents);
  for (int i : team.followers()) {
    const int m = static_cast<int>(team.agent(i).leaders.size());
    for (int j = 0; j < m; ++j) {
      std::vector<double> points(n);
      for (int c = 0; c < n; ++c) points[c] = params[deformation.beta_index(i, j, c)];
      beta_bounds[i].emplace_back(points, basis);
    }
  }
  std::vector<int> slot_of(n_agents, -1);
  for (size_t s = 0; s < team.boundary().size(); ++s) slot_of[team.boundary()[s]] = static_cast<int>(s);

  const double t0 = deformation.t0(), tf = deformation.tf();
  const int segments = std::max(1, static_cast<int>(std::ceil((tf - t0) / options.segment_s - 1e-9)));
  const double h = (tf - t0) / segments;

  // The segments run in parallel, in blocks of kBlock consecutive segments
  // (one thread carries a block's positions and bounds from segment to
  // segment), at least kRound blocks at a time. Every block writes its own tally; the
  // tallies are merged afterwards in block order with the same lexicographic
  // ties as above, so the certificate is the same for any thread count. The
  // pruning of the narrow phase ("might this pair beat the best so far?")
  // uses the best of the rounds before plus the block's own: a pruned pair
  // is strictly worse than one already known, so the minimum and its
  // witness do not depend on the blocks either.
  constexpr int kBlock = 4, kRound = 32;
  const int blocks = (segments + kBlock - 1) / kBlock;
  // Each thread gets at least ~8,000 agent-segments of a round (a few
  // milliseconds; waking the pool, on a loaded machine, costs about as much
  // as fewer), and a round holds enough of them for 4 threads: a small team
  // gets longer rounds. Both depend on the team only, never on the thread
  // count.
  const int min_blocks = std::max(1, 8192 / (kBlock * std::max(1, n_agents)));
  const int round_blocks = std::max(kRound, 4 * min_blocks);
  // Obstacles and the geofence do not depend on the threshold: swept in the
  // first pass only.
  const internal::ObstacleSweep sweep(deformation, options);
  internal::ObstacleTally obstacles;  // merged over the first pass
  bool sweeping = !sweep.empty();

  // What one block found.
  struct Tally {
    double bound = std::numeric_limits<double>::infinity();
    int segment = -1;
    int pair[2] = {0, 0};
    double time = 0.0;
    double sampled = std::numeric_limits<double>::infinity();
    int sampled_pair[2] = {0, 0};
    double sampled_time = 0.0;
    long long candidates = 0;
    double max_err = 0.0;
    internal::ObstacleTally obstacles;
  };

  // Segments [first, last) with a broad-phase threshold; `best` and
  // `nearest` (obstacles) are the merged bounds of the rounds before.
  auto block = [&](int first, int last, double threshold, double best, double nearest, Tally* tally) {
    std::vector<Eigen::Matrix3Xd> p;
    auto relative_positions = [&](double t, Eigen::Matrix3Xd* r) {
      deformation.Evaluate(params, t, 0, &p);
      *r = p[0].colwise() - deformation.path().Position(t);
    };
    Eigen::Matrix3Xd ra, rb;
    relative_positions(t0 + first * h, &ra);
    Eigen::Matrix3Xd bound0(3, n_agents), bound1(3, n_agents), bound2(3, n_agents);  // |r|, |r'|, |r''|
    Eigen::Matrix3Xd lo(3, n_agents), hi(3, n_agents), err(3, n_agents);
    Eigen::MatrixXd local(1, deg + 1);
    internal::GridBroadPhase grid;
    int span_a = -1, span_b = -1;  // active control points of the bounds below

    // Interval bounds on r, r', r'' per agent and axis, layer by layer, for a
    // segment whose active control points start at first_a and first_b.
    auto propagate = [&](int first_a, int first_b) {
      bound0.setZero();
      bound1.setZero();
      bound2.setZero();
      for (size_t s = 0; s < team.boundary().size(); ++s) {
        const int i = team.boundary()[s];
        const Eigen::Vector3d a = team.agent(i).reference.cwiseAbs();
        bound0.col(i) = alpha_bounds[s].Max(0, first_a, first_b, deg) * a;
        bound1.col(i) = alpha_bounds[s].Max(1, first_a, first_b, deg) * a;
        bound2.col(i) = alpha_bounds[s].Max(2, first_a, first_b, deg) * a;
      }
      for (int i : team.followers()) {
        const Agent& agent = team.agent(i);
        for (size_t j = 0; j < agent.leaders.size(); ++j) {
          const WeightBounds& w = beta_bounds[i][j];
          const int l = agent.leaders[j];
          const double b0 = w.Max(0, first_a, first_b, deg), b1 = w.Max(1, first_a, first_b, deg),
                       b2 = w.Max(2, first_a, first_b, deg);
          bound0.col(i) += b0 * bound0.col(l);
          bound1.col(i) += b1 * bound0.col(l) + b0 * bound1.col(l);
          bound2.col(i) += b2 * bound0.col(l) + 2.0 * b1 * bound1.col(l) + b0 * bound2.col(l);
        }
      }
      err = (h * h / 8.0) * bound2;
      tally->max_err = std::max(tally->max_err, err.maxCoeff());
    };
    for (int k = first; k < last; ++k) {
      const double ta = t0 + k * h, tb = k + 1 == segments ? tf : t0 + (k + 1) * h;
      relative_positions(tb, &rb);
      const int first_a = basis.Evaluate(ta, 0, local);
      const int first_b = basis.Evaluate(tb, 0, local);
      // The bounds depend on the segment only through its active control
      // points (h is fixed), so they are redone only when those change: about
      // twice per knot span instead of once per segment.
      if (first_a != span_a || first_b != span_b) {
        propagate(first_a, first_b);
        span_a = first_a;
        span_b = first_b;
      }
      lo = ra.cwiseMin(rb) - err;
      hi = ra.cwiseMax(rb) + err;
      if (sweeping) sweep.Segment(ta, tb, ra, rb, err, nearest, &tally->obstacles);
      // The narrow phase of one pair i < j. Ties keep the earliest segment
      // (time, for the samples) and then the smallest ids, whatever order the
      // broad phase reports pairs in.
      auto examine = [&](int i, int j) {
        ++tally->candidates;
        const Eigen::Vector3d da = ra.col(i) - ra.col(j), db = rb.col(i) - rb.col(j);
        const Eigen::Vector3d e = err.col(i) + err.col(j);
        const int a = i + 1, b = j + 1;
        // A cheap bound first: an axis whose interpolation keeps one sign
        // stays at least min(|start|, |end|) away. Only a pair that might beat
        // (or tie) the best so far gets the exact segment minimum.
        double quick = -std::numeric_limits<double>::infinity();
        for (int q = 0; q < 3; ++q) {
          const double away = da[q] * db[q] > 0 ? std::min(std::abs(da[q]), std::abs(db[q])) : 0.0;
          quick = std::max(quick, away - e[q]);
        }
        if (quick <= std::min(best, tally->bound)) {
          const auto [bound, s] = SegmentLowerBound(da, db - da, e);
          if (Before(bound, k, a, b, tally->bound, tally->segment, tally->pair)) {
            tally->bound = bound;
            tally->segment = k;
            tally->pair[0] = a;
            tally->pair[1] = b;
            tally->time = ta + s * (tb - ta);
          }
        }
        for (const auto& [d, t] : {std::make_pair(da, ta), std::make_pair(db, tb)}) {
          const double sampled = d.lpNorm<Eigen::Infinity>();
          if (Before(sampled, t, a, b, tally->sampled, tally->sampled_time, tally->sampled_pair)) {
            tally->sampled = sampled;
            tally->sampled_pair[0] = a;
            tally->sampled_pair[1] = b;
            tally->sampled_time = t;
          }
        }
      };
      if (std::isfinite(threshold)) {
        grid.ForEach(lo, hi, threshold, examine);
      } else {
        for (int i = 0; i < n_agents; ++i) {
          for (int j = i + 1; j < n_agents; ++j) examine(i, j);
        }
      }
      ra.swap(rb);
    }
  };

  // One pass with a broad-phase threshold.
  auto pass = [&](double threshold) {
    PlanCertificate cert;
    cert.required_m = required;
    cert.max_constraint_violation = violation;
    cert.containment_ok = violation <= 1e-9;
    cert.segments = segments;
    cert.clearance_lower_bound_m = std::numeric_limits<double>::infinity();
    cert.sampled_min_m = std::numeric_limits<double>::infinity();
    int worst_segment = -1;
    std::vector<Tally> tallies;
    for (int round = 0; round < blocks; round += round_blocks) {
      const int count = std::min(round_blocks, blocks - round);
      tallies.assign(count, Tally());
      const double best = cert.clearance_lower_bound_m, nearest = obstacles.nearest;
      internal::ParallelFor(
          count,
          [&](long long b) {
            const int first = static_cast<int>(round + b) * kBlock;
            block(first, std::min(segments, first + kBlock), threshold, best, nearest, &tallies[b]);
          },
          min_blocks);
      for (const Tally& t : tallies) {  // in segment order
        cert.candidate_pairs += t.candidates;
        cert.max_interpolation_error_m = std::max(cert.max_interpolation_error_m, t.max_err);
        if (t.segment >= 0 &&
            Before(t.bound, t.segment, t.pair[0], t.pair[1], cert.clearance_lower_bound_m, worst_segment,
                   cert.worst_pair)) {
          cert.clearance_lower_bound_m = t.bound;
          worst_segment = t.segment;
          cert.worst_pair[0] = t.pair[0];
          cert.worst_pair[1] = t.pair[1];
          cert.worst_time_s = t.time;
        }
        if (t.sampled_pair[0] > 0 && Before(t.sampled, t.sampled_time, t.sampled_pair[0], t.sampled_pair[1],
                                            cert.sampled_min_m, cert.sampled_time_s, cert.sampled_pair)) {
          cert.sampled_min_m = t.sampled;
          cert.sampled_pair[0] = t.sampled_pair[0];
          cert.sampled_pair[1] = t.sampled_pair[1];
          cert.sampled_time_s = t.sampled_time;
        }
        if (sweeping) obstacles.Merge(t.obstacles);
      }
    }
    // Pairs never examined are at least `threshold` apart.
    if (!(cert.clearance_lower_bound_m < threshold)) {
      cert.clearance_lower_bound_m = threshold;
      cert.lower_bound_is_threshold = true;
    }
    cert.clearance_lower_bound_m = std::max(0.0, cert.clearance_lower_bound_m);
    if (!(cert.sampled_min_m < threshold)) cert.sampled_min_m = threshold;
    sweeping = false;
    return cert;
  };

  // A given threshold is used as it is. By default the threshold is one of
  // required + 1 m times 2^k, k <= 12 (the smallest that some pair comes
  // within, so the reported bound is the real clearance, not just "above the
  // threshold"). Every threshold above the clearance gives the same bound,
  // so k is chosen up front, above the nearest pair at a few segment ends (an
  // upper bound on the clearance); if that failed, the threshold doubles.
  // Small teams skip the broad phase: all pairs cost less than the passes.
  const double largest = (required + 1.0) * 4096.0;
  double threshold = options.broad_phase_m > 0 ? options.broad_phase_m
                     : n_agents <= 64         ? std::numeric_limits<double>::infinity()
                                              : required + 1.0;
  if (options.broad_phase_m == 0 && n_agents > 64) {
    // Each sampled time's nearest pair on its own (in parallel), then the
    // smallest: the same value whatever the order.
    const int stride = std::max(1, segments / 32);
    std::vector<int> samples;
    for (int k = -1; k < segments; k += stride) samples.push_back(k);
    std::vector<double> nearest_at(samples.size(), std::numeric_limits<double>::infinity());
    internal::ParallelFor(static_cast<long long>(samples.size()), [&](long long s) {
      const int k = samples[s];
      const double t = k < 0 ? t0 : k + 1 == segments ? tf : t0 + (k + 1) * h;
      std::vector<Eigen::Matrix3Xd> p;
      deformation.Evaluate(params, t, 0, &p);
      const Eigen::Matrix3Xd r = p[0].colwise() - deformation.path().Position(t);
      internal::GridBroadPhase grid;
      double& nearest = nearest_at[s];
      // Every pair closer than `limit` is reported: the first limit that
      // reports one holds this time's nearest pair.
      for (double within = required + 1.0;; within *= 2.0) {
        const double limit = std::min(within, nearest);
        bool found = false;
        grid.ForEach(r, r, limit, [&](int i, int j) {
          found = true;
          nearest = std::min(nearest, (r.col(i) - r.col(j)).lpNorm<Eigen::Infinity>());
        });
        if (found || limit == nearest || within >= largest) break;
      }
    });
    const double nearest = *std::min_element(nearest_at.begin(), nearest_at.end());
    while (threshold * 2.0 <= largest && !(nearest < threshold)) threshold *= 2.0;
  }
  PlanCertificate cert = pass(threshold);
  for (int k = 0; options.broad_phase_m == 0 && cert.lower_bound_is_threshold && k < 12; ++k) {
    threshold *= 2.0;
    const long long examined = cert.candidate_pairs;
    cert = pass(threshold);
    cert.candidate_pairs += examined;
  }
  sweep.Finish(obstacles, &cert);
  cert.safe = cert.containment_ok && cert.clearance_lower_bound_m > cert.required_m &&
              cert.obstacles_ok && cert.geofence_ok;
  cert.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return cert;
}

}  // namespace dcdc
