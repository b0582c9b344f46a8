// Internal: the branch and bound behind CertifyBounds and ComputeAlphaMin.
#pragma once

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
  int pair[2] = {0, 0};             // indices of the pair achieving `upper`
  std::vector<double> point;        // its variables (NaN where not involved)
  long long candidate_pairs = 0, boxes = 0;
  bool exhausted = false;           // some pair reached max_boxes
};

// How far to search. Per pair, boxes are split until the bounds agree within
// `tolerance`; after `refine_boxes`, only while the verdict against
// `required` is open; never beyond `max_boxes`.
struct Limits {
  double tolerance = 1e-4, required = 0.0;
  long long refine_boxes = 0, max_boxes = 0;
};
// Distances of the search are multiplied by `scale` (uniform alpha_lo).
Limits MakeLimits(const BoundsCertificateOptions& options, double scale);

Search Minimise(const Team& team, const Variables& vars, const Limits& limits);

// The certificate from a search whose distances are to be multiplied by
// `scale` (alpha_lo in uniform mode, 1 in independent mode).
BoundsCertificate MakeCertificate(const Team& team, const BoundsCertificateOptions& options,
                                  const Variables& vars, const Search& search, double scale);

}  // namespace bounds_internal
}  // namespace dcdc
