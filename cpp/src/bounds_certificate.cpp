// The bounds certificate: options and the certificate of one alpha range
// (the search is in bounds_search.cpp, one pair's bounds in bounds_pair.cpp).
#include <chrono>
#include <cmath>
#include <sstream>

#include "bounds_search.hpp"

namespace dcdc {

const char* BoundsStopName(BoundsStop stop) {
  switch (stop) {
    case BoundsStop::kConverged: return "converged";
    case BoundsStop::kRefineLimit: return "refine limit";
    case BoundsStop::kBudget: return "budget";
    case BoundsStop::kMaxBoxes: return "box limit";
    case BoundsStop::kInterrupted: return "interrupted";
  }
  return "?";
}

std::string BoundsCertificateOptions::IsValid() const {
  std::ostringstream s;
  if (!std::isfinite(delta_m) || delta_m < 0) s << "delta = " << delta_m << " m must be >= 0; ";
  if (!std::isfinite(epsilon_m) || epsilon_m < 0) s << "epsilon = " << epsilon_m << " m must be >= 0; ";
  if (!std::isnan(alpha_min) && !(std::isfinite(alpha_min) && alpha_min > 0)) {
    s << "alpha_min = " << alpha_min << " must be > 0; ";
  }
  if (!std::isnan(alpha_max) && !(std::isfinite(alpha_max) && alpha_max > 0)) {
    s << "alpha_max = " << alpha_max << " must be > 0; ";
  }
  if (std::isfinite(alpha_min) && std::isfinite(alpha_max) && alpha_min > alpha_max) {
    s << "alpha_min = " << alpha_min << " exceeds alpha_max = " << alpha_max << "; ";
  }
  if (!std::isfinite(tolerance_m) || tolerance_m <= 0) s << "tolerance = " << tolerance_m << " m must be > 0; ";
  if (max_boxes < 1) s << "max_boxes = " << max_boxes << " must be >= 1; ";
  if (refine_boxes < 0) s << "refine_boxes = " << refine_boxes << " must be >= 0; ";
  if (std::isnan(budget_s) || budget_s <= 0) s << "budget = " << budget_s << " s must be > 0; ";
  if (!std::isfinite(progress_interval_s) || progress_interval_s <= 0) {
    s << "progress interval = " << progress_interval_s << " s must be > 0; ";
  }
  std::string out = s.str();
  if (out.size() >= 2) out.resize(out.size() - 2);
  return out;
}

namespace bounds_internal {

BoundsCertificate Certify(const Team& team, const BoundsCertificateOptions& options, double alpha_lo,
                          double alpha_hi, Clock::time_point started) {
  const auto start = Clock::now();
  const bool independent = options.alpha_mode == AlphaMode::kIndependent;
  const Variables vars = MakeVariables(team, independent, alpha_lo, alpha_hi);
  // Uniform: minimise at alpha = 1 and scale (distances are linear in alpha;
  // the tolerance applies at alpha = 1, so alpha_min's search and this one
  // agree exactly).
  const double scale = independent ? 1.0 : alpha_lo;
  const Search search = Minimise(team, vars, MakeLimits(options, scale, started));
  BoundsCertificate cert = MakeCertificate(team, options, vars, search, scale);
  cert.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return cert;
}

}  // namespace bounds_internal

BoundsCertificate CertifyBounds(const Team& team, const BoundsCertificateOptions& options) {
  const std::string invalid = options.IsValid();
  if (!invalid.empty()) throw std::invalid_argument("bounds certificate options: " + invalid);
  const double alpha_lo = std::isnan(options.alpha_min) ? team.alpha_min() : options.alpha_min;
  const double alpha_hi = std::isnan(options.alpha_max) ? team.alpha_max() : options.alpha_max;
  if (alpha_lo > alpha_hi) {
    std::ostringstream s;
    s << "bounds certificate: alpha range [" << alpha_lo << ", " << alpha_hi << "] is empty";
    throw std::invalid_argument(s.str());
  }
  return bounds_internal::Certify(team, options, alpha_lo, alpha_hi, bounds_internal::Clock::now());
}

}  // namespace dcdc
