// Internal: the branch and bound behind CertifyBounds and ComputeAlphaMin.
#pragma once

#include <chrono>
#include <vector>

#include "dcdc/safety.hpp"
#include "dcdc/team.hpp"

namespace dcdc {
namespace bounds_internal {

// The team's free variables: for each follower all weights but the last
// (which is 1 minus the others), then, in independent mode, one alpha per
// boundary leader. lo/hi: their ranges.
struct Variables {
  std::vector<double> lo, hi;
  std::vector<int> follower_first;  // by agent index: its first variable, -1 if none
  std::vector<int> alpha_var;       // by agent index: its alpha's variable, -1 if fixed
  double alpha_lo = 1.0, alpha_hi = 1.0;
};

Variables MakeVariables(const Team& team, bool independent, double alpha_lo, double alpha_hi);

// min over pairs and admissible variables of the Chebyshev distance of r,
// with uniform alpha fixed at 1 (variables without alpha) or alphas free.
struct Search {
  double lower = 0.0, upper = 0.0;  // proven bounds of the minimum
  int pair[2] = {-1, -1};           // indices of the pair achieving `upper` (-1: none yet)
  std::vector<double> point;        // its variables (NaN where not involved)
  long long candidate_pairs = 0, boxes = 0;
  BoundsStop stop = BoundsStop::kConverged;
  long long open_pair_count = 0;
  std::vector<std::pair<int, int>> open_pairs;  // indices, by lower bound, at most 20
};

using Clock = std::chrono::steady_clock;

// How far to search (distances in the search's units; the certificate's
// metres are `scale` times them).
struct Limits {
  double tolerance = 1e-4;
  double required = 0.0;          // the verdict's threshold
  long long refine_boxes = 0;     // boxes after the verdict is settled
  long long max_boxes = 0;
  Clock::time_point deadline = Clock::time_point::max();
  double budget_s = 0.0;          // for progress reports
  Clock::time_point started;      // for progress reports
  const BoundsProgressFn* progress = nullptr;
  double progress_interval_s = 0.5;
  double scale = 1.0;
};
// Distances of the search are multiplied by `scale` (uniform alpha_lo);
// the deadline is options.budget_s after `started`.
Limits MakeLimits(const BoundsCertificateOptions& options, double scale, Clock::time_point started);

Search Minimise(const Team& team, const Variables& vars, const Limits& limits);

// The certificate of the range [alpha_lo, alpha_hi], its budget counted
// from `started`.
BoundsCertificate Certify(const Team& team, const BoundsCertificateOptions& options, double alpha_lo,
                          double alpha_hi, Clock::time_point started);

// The certificate from a search whose distances are to be multiplied by
// `scale` (alpha_lo in uniform mode, 1 in independent mode).
BoundsCertificate MakeCertificate(const Team& team, const BoundsCertificateOptions& options,
                                  const Variables& vars, const Search& search, double scale);

}  // namespace bounds_internal
}  // namespace dcdc
