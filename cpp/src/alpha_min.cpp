// alpha_min from the bounds certificate, and the certificate's report.
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

#include "bounds_search.hpp"

namespace dcdc {
namespace bounds_internal {

BoundsCertificate MakeCertificate(const Team& team, const BoundsCertificateOptions& options,
                                  const Variables& vars, const Search& search, double scale) {
  BoundsCertificate cert;
  cert.required_m = 2.0 * (options.delta_m + options.epsilon_m);
  cert.alpha_mode = options.alpha_mode;
  cert.alpha_min = vars.alpha_lo;
  cert.alpha_max = vars.alpha_hi;
  cert.clearance_lower_bound_m = scale * search.lower;
  cert.clearance_upper_bound_m = scale * search.upper;
  cert.safe = cert.clearance_lower_bound_m > cert.required_m;
  cert.decided = cert.safe || cert.clearance_upper_bound_m <= cert.required_m;
  cert.stop = search.stop;
  cert.worst_pair[0] = search.pair[0] + 1;
  cert.worst_pair[1] = search.pair[1] + 1;
  cert.candidate_pairs = search.candidate_pairs;
  cert.boxes = search.boxes;
  cert.uncertifiable_pairs = team.uncertifiable_pairs();
  cert.open_pair_count = search.open_pair_count;
  for (const auto& [i, h] : search.open_pairs) cert.open_pairs.push_back({team.agent(i).id, team.agent(h).id});

  const std::vector<int>& boundary = team.boundary();
  cert.witness_alphas = Eigen::VectorXd::Constant(static_cast<int>(boundary.size()), vars.alpha_lo);
  for (size_t s = 0; s < boundary.size(); ++s) {
    const int v = vars.alpha_var[boundary[s]];
    if (v >= 0 && !std::isnan(search.point[v])) cert.witness_alphas[s] = search.point[v];
  }
  for (int f : team.followers()) {
    const Agent& agent = team.agent(f);
    const int m = static_cast<int>(agent.leaders.size());
    Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(agent.reference_weights.data(), m);
    const int first = vars.follower_first[f];
    if (m > 1 && !std::isnan(search.point[first])) {
      double sum = 0.0;
      for (int j = 0; j + 1 < m; ++j) sum += (w[j] = search.point[first + j]);
      w[m - 1] = 1.0 - sum;
    }
    cert.witness_betas.push_back(w);
  }
  return cert;
}

}  // namespace bounds_internal

std::string AlphaMinOptions::IsValid() const {
  std::ostringstream s;
  const std::string c = certificate.IsValid();
  if (!c.empty()) s << c << "; ";
  if (!std::isfinite(step) || step < 0) s << "step = " << step << " must be >= 0; ";
  if (!std::isfinite(precision) || precision <= 0) s << "precision = " << precision << " must be > 0; ";
  std::string out = s.str();
  if (out.size() >= 2) out.resize(out.size() - 2);
  return out;
}

AlphaMinResult ComputeAlphaMin(const Team& team, const AlphaMinOptions& options) {
  using bounds_internal::Clock;
  const std::string invalid = options.IsValid();
  if (!invalid.empty()) throw std::invalid_argument("alpha_min options: " + invalid);
  const auto start = Clock::now();
  const BoundsCertificateOptions& base = options.certificate;
  const double alpha_hi = std::isnan(base.alpha_max) ? team.alpha_max() : base.alpha_max;
  const double team_lo = std::min(team.alpha_min(), alpha_hi);
  const double required = 2.0 * (base.delta_m + base.epsilon_m);
  const bool uniform = base.alpha_mode == AlphaMode::kUniform;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  AlphaMinResult result;
  result.alpha_max = alpha_hi;

  // Probes of the bisection settle a verdict only.
  BoundsCertificateOptions verdict = base;
  verdict.refine_boxes = 0;
  auto certify = [&](double alpha_lo) {
    return bounds_internal::Certify(team, verdict, alpha_lo, alpha_hi, start);
  };
  // The first probe that the budget or an interrupt stopped ends the search.
  BoundsStop stop = BoundsStop::kConverged;
  auto stopped_early = [&stop](const BoundsCertificate& c) {
    const bool early = c.stop == BoundsStop::kBudget || c.stop == BoundsStop::kInterrupted;
    if (early) stop = c.stop;
    return early;
  };

  double unit_clearance = 0.0;  // uniform mode
  if (uniform) {
    // One search at alpha = 1, its verdict that of the team's own range;
    // every distance is alpha times its value at alpha = 1.
    const bounds_internal::Variables unit = bounds_internal::MakeVariables(team, false, 1.0, 1.0);
    const bounds_internal::Search search =
        bounds_internal::Minimise(team, unit, bounds_internal::MakeLimits(base, team_lo, start));
    result.evaluations = 1;
    BoundsCertificateOptions at_team = base;
    at_team.alpha_min = team_lo;
    result.team_certificate = bounds_internal::MakeCertificate(
        team, at_team, bounds_internal::MakeVariables(team, false, team_lo, alpha_hi), search, team_lo);
    unit_clearance = result.clearance_at_unit_alpha_m = search.lower;
    double alpha = unit_clearance > 0 ? required / unit_clearance : kInf;
    while (std::isfinite(alpha) && !(alpha * unit_clearance > required)) {
      alpha = std::nextafter(alpha, kInf);
    }
    result.found = alpha <= alpha_hi;
    // Below required / upper the witness (scaled) is at most required apart.
    result.alpha_not_certified = search.upper > 0 ? std::min(required / search.upper, alpha_hi) : alpha_hi;
    const double at = result.found ? alpha : alpha_hi;
    BoundsCertificateOptions o = base;
    o.alpha_min = at;
    o.alpha_max = alpha_hi;
    result.certificate = bounds_internal::MakeCertificate(
        team, o, bounds_internal::MakeVariables(team, false, at, alpha_hi), search, at);
    result.alpha_min = result.found ? alpha : 0.0;
  } else {
    // Every uniform choice is an independent one, so below the uniform
    // witness (alpha * upper <= required) independent alphas fail too.
    const bounds_internal::Variables unit = bounds_internal::MakeVariables(team, false, 1.0, 1.0);
    const bounds_internal::Search search =
        bounds_internal::Minimise(team, unit, bounds_internal::MakeLimits(verdict, team_lo, start));
    double fail = search.upper > 0 ? std::min(alpha_hi, required / search.upper) : alpha_hi;
    double pass = kInf;
    // The team's own range, refined like a certificate of its own.
    result.team_certificate = bounds_internal::Certify(team, base, team_lo, alpha_hi, start);
    result.evaluations = 2;
    BoundsCertificate best;
    bool stopped = stopped_early(result.team_certificate);
    if (result.team_certificate.safe) {
      pass = team_lo;
      best = result.team_certificate;
    } else if (team_lo > fail) {
      fail = team_lo;
    }
    if (!(pass < kInf) && !stopped && fail < alpha_hi) {
      BoundsCertificate c = certify(alpha_hi);
      ++result.evaluations;
      stopped = stopped_early(c);
      if (c.safe) {
        pass = alpha_hi;
      } else {
        fail = alpha_hi;
      }
      best = std::move(c);
    }
    if (pass < kInf) {
      // Up from the failure, doubling the step until the certificate holds,
      // then bisect (the certificate at alpha_lo holds for every larger one).
      for (double step = options.precision; !stopped && fail + step < pass; step *= 2.0) {
        BoundsCertificate c = certify(fail + step);
        ++result.evaluations;
        stopped = stopped_early(c);
        if (c.safe) {
          pass = fail + step;
          best = std::move(c);
          break;
        }
        if (!stopped) fail += step;
      }
      while (!stopped && pass - fail > options.precision) {
        const double mid = 0.5 * (fail + pass);
        BoundsCertificate c = certify(mid);
        ++result.evaluations;
        stopped = stopped_early(c);
        if (c.safe) {
          pass = mid;
          best = std::move(c);
        } else if (!stopped) {
          fail = mid;
        }
      }
      result.found = true;
      result.alpha_min = pass;
    }
    result.alpha_not_certified = std::min(fail, result.found ? result.alpha_min : alpha_hi);
    if (best.witness_betas.empty()) best = result.team_certificate;
    result.certificate = std::move(best);
    if (stopped) result.certificate.stop = stop;
  }
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();

  if (options.step > 0) {
    // The grid alpha_max - k step, k = 0..K, all > 0.
    const int last = static_cast<int>(std::floor((alpha_hi - 1e-12) / options.step));
    auto grid = [&](int k) { return alpha_hi - k * options.step; };
    auto passes = [&](int k) {
      if (uniform) return grid(k) * unit_clearance > required;
      ++result.evaluations;
      return certify(grid(k)).safe;
    };
    const auto search_start = Clock::now();
    if (last >= 0 && passes(0)) {
      int good = 0, bad = last + 1;  // passes(good), and bad is past the last pass
      while (bad - good > 1) {
        const int mid = (good + bad) / 2;
        (passes(mid) ? good : bad) = mid;
      }
      result.grid_found = true;
      result.grid_alpha_min = grid(good);
    }
    result.seconds += std::chrono::duration<double>(Clock::now() - search_start).count();

    // The paper's scan, with its error fixed: keep the last value that passed.
    const auto scan_start = Clock::now();
    result.scan_first_failed = std::numeric_limits<double>::quiet_NaN();
    for (int k = 0; k <= last; ++k) {
      ++result.scan_evaluations;
      if (!certify(grid(k)).safe) {
        result.scan_first_failed = grid(k);
        break;
      }
      result.scan_found = true;
      result.scan_alpha_min = grid(k);
    }
    result.scan_seconds = std::chrono::duration<double>(Clock::now() - scan_start).count();
  }
  return result;
}

}  // namespace dcdc
