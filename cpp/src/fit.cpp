#include "dcdc/fit.hpp"

#include <chrono>
#include <limits>
#include <cmath>
#include <map>
#include <sstream>
#include <stdexcept>

#include "dcdc/simplex.hpp"
#include "fit_coordinates.hpp"
#include "fit_costs.hpp"
#include "fit_lowrank.hpp"

namespace dcdc {
namespace {

using internal::FunctionalCost;
using internal::GroupShape;
using internal::Support;
using internal::WeightOperatorCost;

bool Finite(double v) { return std::isfinite(v); }

// Weights of the paper's output neuron: 1 / |Lp| on every pure follower.
std::vector<std::pair<int, double>> MeanOfPureFollowers(const Team& team) {
  std::vector<std::pair<int, double>> outputs;
  const double w = 1.0 / static_cast<double>(team.pure_followers().size());
  for (int i : team.pure_followers()) outputs.emplace_back(i, w);
  return outputs;
}

double Binomial(int n, int k) {
  double r = 1.0;
  for (int i = 1; i <= k; ++i) r = r * (n - k + i) / i;
  return r;
}

// Reports progress (false from the user stops the fit) and ends the solve
// once the objective is below the absolute tolerance.
class ProgressCallback final : public ceres::IterationCallback {
 public:
  ProgressCallback(const std::function<bool(int, double)>& f, double cost_tolerance)
      : f_(f), cost_tolerance_(cost_tolerance) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (f_ && !f_(s.iteration, 2.0 * s.cost)) return ceres::SOLVER_ABORT;
    if (2.0 * s.cost <= cost_tolerance_) return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const std::function<bool(int, double)>& f_;
  double cost_tolerance_;
};

// Where each weight's coordinates live in u: one block per weight (an
// alpha: n values; a follower with m leaders: n (m - 1) fractions, control
// point c at c (m - 1)); -1 for weights fixed by their bounds.
struct Coordinates {
  int n = 0;                 // control points per weight
  std::vector<int> alpha;    // block start per boundary slot
  std::vector<int> group;    // block start per agent index (followers)
  int size = 0;
};

GroupShape AlphaShape(const Team& team) {
  GroupShape shape;
  shape.alpha = true;
  shape.lo = team.alpha_min();
  shape.hi = team.alpha_max();
  return shape;
}

GroupShape FollowerShape(const Agent& a) {
  GroupShape shape;
  shape.m = static_cast<int>(a.leaders.size());
  shape.lo = a.beta_min;
  shape.hi = a.beta_max;
  return shape;
}

Coordinates MakeCoordinates(const Deformation& deformation) {
  const Team& team = deformation.team();
  Coordinates out;
  out.n = deformation.basis().num_control_points();
  out.alpha.assign(team.boundary().size(), -1);
  out.group.assign(team.size(), -1);
  if (team.alpha_max() > team.alpha_min()) {
    for (int& k : out.alpha) {
      k = out.size;
      out.size += out.n;
    }
  }
  for (int i : team.followers()) {
    const GroupShape shape = FollowerShape(team.agent(i));
    if (internal::GroupIsFixed(shape.m, shape.lo, shape.hi)) continue;
    out.group[i] = out.size;
    out.size += out.n * shape.tangent();
  }
  return out;
}

Eigen::VectorXd ToU(const Deformation& deformation, const Coordinates& coords,
                    const Eigen::VectorXd& w) {
  const Team& team = deformation.team();
  Eigen::VectorXd u = Eigen::VectorXd::Zero(coords.size);
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    if (coords.alpha[s] < 0) continue;
    u.segment(coords.alpha[s], coords.n) =
        w.segment(deformation.alpha_offset(static_cast<int>(s)), coords.n);
  }
  for (int i : team.followers()) {
    if (coords.group[i] < 0) continue;
    const GroupShape shape = FollowerShape(team.agent(i));
    for (int c = 0; c < coords.n; ++c) {
      internal::SFromGroup(&w[deformation.beta_group(i, c)], shape.m, shape.lo, shape.hi,
                           &u[coords.group[i] + c * shape.tangent()]);
    }
  }
  return u;
}

Eigen::VectorXd ToW(const Deformation& deformation, const Coordinates& coords,
                    const Eigen::VectorXd& u) {
  const Team& team = deformation.team();
  Eigen::VectorXd w = deformation.ReferenceParameters();
  const GroupShape alpha = AlphaShape(team);
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    for (int c = 0; c < coords.n; ++c) {
      double& value = w[deformation.alpha_offset(static_cast<int>(s)) + c];
      if (coords.alpha[s] >= 0) {
        alpha.Map(&u[coords.alpha[s] + c], &value, nullptr);
      } else {
        value = team.alpha_min();
      }
    }
  }
  for (int i : team.followers()) {
    const GroupShape shape = FollowerShape(team.agent(i));
    for (int c = 0; c < coords.n; ++c) {
      double* group = &w[deformation.beta_group(i, c)];
      if (coords.group[i] >= 0) {
        shape.Map(&u[coords.group[i] + c * shape.tangent()], group, nullptr);
      } else {
        std::fill(group, group + shape.m, internal::FixedGroupValue(shape.m, shape.lo, shape.hi));
      }
    }
  }
  return w;
}

constexpr int kMaxActiveSetRounds = 30;

// Above this many unknowns dense normal equations (n^2 memory, n^2 rows of
// work per iteration) are out: at 3100 unknowns (N = 100) an iteration took
// 1.4 s; the low-rank step takes about 10 ms there.
constexpr int kDenseLimit = 1000;
// A round improving the objective by less than this (relative) ends the fit.
constexpr double kStalledRound = 1e-4;


internal::ActiveSet MakeActiveSet(const Deformation& deformation, const Coordinates& coords) {
  const Team& team = deformation.team();
  internal::ActiveSet active;
  active.lower = Eigen::VectorXd::Zero(coords.size);
  active.upper = Eigen::VectorXd::Ones(coords.size);
  active.released.assign(coords.size, 0);
  for (int k : coords.alpha) {
    if (k < 0) continue;
    active.lower.segment(k, coords.n).setConstant(team.alpha_min());
    active.upper.segment(k, coords.n).setConstant(team.alpha_max());
  }
  return active;
}

// Releases the held coordinates whose full gradient points into the box
// (the KKT sign test), and re-holds the others. Returns how many were
// released; 0 means the solution satisfies the bound-constrained optimality
// conditions.
int ReleaseInward(ceres::Problem& problem, const std::vector<double*>& blocks,
                  const Eigen::VectorXd& u, double cost_tolerance, internal::ActiveSet* active) {
  active->enabled = false;
  ceres::Problem::EvaluateOptions evaluate;
  evaluate.parameter_blocks = blocks;
  double cost = 0.0;
  std::vector<double> gradient;
  const bool ok = problem.Evaluate(evaluate, &cost, nullptr, &gradient, nullptr);
  active->enabled = true;
  // A gradient that is not finite releases nothing; the fit's final check
  // of the objective reports it.
  if (!ok || gradient.size() != static_cast<size_t>(u.size())) return 0;
  // Moving a coordinate across its whole range changes the cost by about
  // |g| (upper - lower): below a millionth of the cost, or below the
  // tolerance at which the fit stops anyway, that is noise.
  int released = 0;
  for (int k = 0; k < u.size(); ++k) {
    const double range = active->upper[k] - active->lower[k];
    const bool at_lower = u[k] <= active->lower[k], at_upper = u[k] >= active->upper[k];
    const double inward = at_lower ? -gradient[k] : at_upper ? gradient[k] : 0.0;
    const bool release = inward * range > 1e-6 * cost + cost_tolerance;
    active->released[k] = release ? 1 : 0;
    released += release ? 1 : 0;
  }
  return released;
}

// The problem over the coordinates u, with each term's residual blocks kept
// apart for the report.
struct Assembled {
  std::unique_ptr<ceres::Problem> problem;
  std::map<std::string, std::vector<ceres::ResidualBlockId>> terms;
  std::vector<double*> blocks;  // every parameter block, in u order
};

// The fit's time grid for the paper's loss, as given or automatic: 3 per
// knot span with a smoothness term, 8 without. The residual's rows r (2 or 3
// per time) make the low-rank step O(P r^2): on a generated team of 1000
// agents, 3 per span fitted in 0.76 s to a loss (on 601 times) of
// 4.0e-10 m^2, 8 per span in 1.8 s to 3.2e-10; on the paper team, 7 ms
// against 20 ms, both to 1e-16. Without smoothness the weights can wiggle
// between coarse samples (the paper team from random weights: 4e-5 on 601
// times with 3 per span, below 1e-10 with 8).
int FitSamples(const Deformation& deformation, const FitOptions& options) {
  if (options.paper_loss_samples > 0) return options.paper_loss_samples;
  const BSplineBasis& basis = deformation.basis();
  const int per_span = options.smoothness_weight > 0 ? 3 : 8;
  return per_span * (basis.num_control_points() - basis.degree()) + 1;
}

Eigen::VectorXd UniformTimes(double a, double b, int samples) {
  if (samples == 1) return Eigen::VectorXd::Constant(1, a);
  return Eigen::VectorXd::LinSpaced(samples, a, b);
}

// The parameter blocks a cost on `support` depends on (one per non-fixed
// weight, in support order) and where each starts in u.
void SupportBlocks(const Support& support, const Coordinates& coords, Eigen::VectorXd& u,
                   std::vector<int>* offsets, std::vector<double*>* blocks) {
  for (const auto& e : support.entries()) {
    if (e.kind == internal::SupportEntry::kCore || e.fixed) continue;
    const int k = e.kind == internal::SupportEntry::kBoundary ? coords.alpha[e.slot]
                                                              : coords.group[e.agent];
    offsets->push_back(k);
    blocks->push_back(&u[k]);
  }
}

void AddFunctionalTerm(const Deformation& deformation, const Coordinates& coords,
                       Eigen::VectorXd& u, const internal::ActiveSet* active,
                       std::shared_ptr<const Support> support, double t,
                       std::shared_ptr<const internal::OutputMap> map, double scale,
                       std::vector<ceres::ResidualBlockId>* ids, ceres::Problem* problem) {
  const BSplineBasis& basis = deformation.basis();
  Eigen::MatrixXd local(1, basis.degree() + 1);
  const int first = basis.Evaluate(t, 0, local);
  const Eigen::Vector3d d = deformation.path().Position(t);
  std::vector<int> offsets;
  std::vector<double*> blocks;
  SupportBlocks(*support, coords, u, &offsets, &blocks);
  if (blocks.empty()) return;  // every weight it depends on is fixed
  auto* cost = new FunctionalCost(deformation.team(), support, coords.n, first,
                                  local.row(0).transpose(), d, std::move(map), scale,
                                  std::move(offsets), active);
  ids->push_back(problem->AddResidualBlock(cost, nullptr, blocks));
}

Assembled Assemble(const Deformation& deformation, const FitOptions& options,
                   const Coordinates& coords, Eigen::VectorXd& u,
                   const internal::ActiveSet* active) {
  Assembled out;
  out.problem = std::make_unique<ceres::Problem>();
  ceres::Problem& problem = *out.problem;
  const Team& team = deformation.team();
  const BSplineBasis& basis = deformation.basis();
  const int per_weight = basis.degree() + 1;
  const int n = coords.n;

  // One block per weight, with its box: [alpha_min, alpha_max] or [0, 1].
  struct Weight {
    GroupShape shape;
    int block;    // offset in u
    int w_start;  // offset of its first value in the Deformation layout
  };
  std::vector<Weight> weights;
  const GroupShape alpha_shape = AlphaShape(team);
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    if (coords.alpha[s] >= 0) {
      weights.push_back({alpha_shape, coords.alpha[s], deformation.alpha_offset(static_cast<int>(s))});
    }
  }
  for (int i : team.followers()) {
    if (coords.group[i] >= 0) {
      weights.push_back({FollowerShape(team.agent(i)), coords.group[i], deformation.beta_group(i, 0)});
    }
  }
  for (const Weight& w : weights) {
    const int size = n * w.shape.tangent();
    double* block = &u[w.block];
    problem.AddParameterBlock(block, size);
    out.blocks.push_back(block);
    for (int j = 0; j < size; ++j) {
      problem.SetParameterLowerBound(block, j, active->lower[w.block + j]);
      problem.SetParameterUpperBound(block, j, active->upper[w.block + j]);
    }
  }

  if (options.paper_loss_weight > 0) {
    auto support = std::make_shared<const Support>(team, MeanOfPureFollowers(team));
    const Eigen::VectorXd times =
        UniformTimes(deformation.t0(), deformation.tf(), FitSamples(deformation, options));
    const double scale = std::sqrt(options.paper_loss_weight / times.size());
    // mean_{Lp} p - d = sum_s Lambda_s alpha_s a_s: an axis on which every
    // primary leader's reference is zero (z of a planar team) is zero for
    // any weights, and its residual rows are left out.
    std::array<bool, 3> axes = {false, false, false};
    for (int i : team.boundary()) {
      for (int a = 0; a < 3; ++a) axes[a] = axes[a] || team.agent(i).reference[a] != 0.0;
    }
    auto& ids = out.terms["paper_loss"];
    for (Eigen::Index k = 0; k < times.size() && (axes[0] || axes[1] || axes[2]); ++k) {
      // Target d(t): the residual is mean_{Lp} p - d.
      auto map = std::make_shared<const internal::AxesMap>(deformation.path().Position(times[k]), axes);
      AddFunctionalTerm(deformation, coords, u, active, support, times[k], map, scale, &ids, &problem);
    }
  }
  for (const ShapeTarget& target : options.targets) {
    if (target.weight <= 0) continue;
    const Eigen::VectorXd times = UniformTimes(target.t_begin, target.t_end, target.samples);
    const double scale = std::sqrt(target.weight / times.size());
    auto& ids = out.terms["targets"];
    for (size_t g = 0; g < target.agents.size(); ++g) {
      auto support = std::make_shared<const Support>(
          team, std::vector<std::pair<int, double>>{{target.agents[g], 1.0}});
      for (Eigen::Index k = 0; k < times.size(); ++k) {
        const Eigen::Vector3d offset = target.positions.col(g);
        const Eigen::Vector3d goal =
            target.relative ? Eigen::Vector3d(deformation.path().Position(times[k]) + offset) : offset;
        auto map = std::make_shared<const internal::AxesMap>(goal, target.axes);
        AddFunctionalTerm(deformation, coords, u, active, support, times[k], map, scale, &ids, &problem);
      }
    }
  }
  for (const ClearanceTerm& term : options.clearance) {
    if (term.weight <= 0) continue;
    const double scale = std::sqrt(term.weight * term.dt_s);
    auto map = std::make_shared<const internal::ClearanceMap>(term);
    auto& ids = out.terms["clearance"];
    std::vector<std::shared_ptr<const Support>> supports(team.size());
    for (size_t k = 0; k < term.agents.size(); ++k) {
      auto& support = supports[term.agents[k]];
      if (!support) {
        support = std::make_shared<const Support>(
            team, std::vector<std::pair<int, double>>{{term.agents[k], 1.0}});
      }
      AddFunctionalTerm(deformation, coords, u, active, support, term.times[k], map, scale, &ids, &problem);
    }
  }
  const FeasibilityTerm& feasibility = options.feasibility;
  if (feasibility.weight > 0) {
    const double scale = std::sqrt(feasibility.weight * feasibility.dt_s);
    auto& ids = out.terms["feasibility"];
    std::vector<std::shared_ptr<const Support>> supports(team.size());
    Eigen::MatrixXd local(3, basis.degree() + 1);
    Eigen::Matrix3d path;
    for (size_t k = 0; k < feasibility.agents.size(); ++k) {
      const int agent = feasibility.agents[k];
      auto& support = supports[agent];
      if (!support) {
        support = std::make_shared<const Support>(team, std::vector<std::pair<int, double>>{{agent, 1.0}});
      }
      if (support->num_blocks() == 0) continue;  // the core leader: no weight can help
      const double t = feasibility.times[k];
      const int first = basis.Evaluate(t, 2, local);
      deformation.path().Evaluate(t, 2, path);
      std::vector<int> offsets;
      std::vector<double*> blocks;
      SupportBlocks(*support, coords, u, &offsets, &blocks);
      auto* cost = new internal::FeasibilityCost(team, support, coords.n, first, local, path,
                                                 feasibility, scale, std::move(offsets), active);
      ids.push_back(problem.AddResidualBlock(cost, nullptr, blocks));
    }
  }
  (void)per_weight;
  if (options.smoothness_weight > 0) {
    // Scaled m-th differences of consecutive control points.
    const int m = options.smoothness_order;
    const double h = (deformation.tf() - deformation.t0()) / (n - basis.degree());
    const double scale = std::sqrt(options.smoothness_weight * h) / std::pow(h, m);
    Eigen::MatrixXd difference = Eigen::MatrixXd::Zero(n - m, n);
    for (int c = 0; c + m < n; ++c) {
      for (int q = 0; q <= m; ++q) {
        difference(c, c + q) = scale * ((m - q) % 2 ? -1.0 : 1.0) * Binomial(m, q);
      }
    }
    auto& ids = out.terms["smoothness"];
    for (const Weight& w : weights) {
      ids.push_back(problem.AddResidualBlock(
          new WeightOperatorCost(w.shape, difference, Eigen::MatrixXd::Zero(n - m, w.shape.m),
                                 w.block, active),
          nullptr, &u[w.block]));
    }
  }
  if (options.reference_weight > 0) {
    const double scale = std::sqrt(options.reference_weight);
    const Eigen::VectorXd reference = deformation.ReferenceParameters();
    auto& ids = out.terms["reference"];
    for (const Weight& w : weights) {
      // The Deformation layout holds control point c of this weight at
      // w_start + c m (alpha: m = 1).
      Eigen::MatrixXd offset(n, w.shape.m);
      for (int c = 0; c < n; ++c) {
        for (int j = 0; j < w.shape.m; ++j) offset(c, j) = scale * reference[w.w_start + c * w.shape.m + j];
      }
      ids.push_back(problem.AddResidualBlock(
          new WeightOperatorCost(w.shape, scale * Eigen::MatrixXd::Identity(n, n), offset, w.block,
                                 active),
          nullptr, &u[w.block]));
    }
  }
  return out;
}

// A term's value (sum of its squared residuals), NaN when a residual is not
// finite (Ceres' Evaluate then fails and leaves its outputs unset).
double TermValue(ceres::Problem& problem, const std::vector<ceres::ResidualBlockId>& ids) {
  if (ids.empty()) return 0.0;
  ceres::Problem::EvaluateOptions evaluate;
  evaluate.residual_blocks = ids;
  evaluate.apply_loss_function = false;
  double cost = 0.0;
  if (!problem.Evaluate(evaluate, &cost, nullptr, nullptr, nullptr) || !Finite(cost)) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return 2.0 * cost;
}

// Validates `initial` and returns it exactly feasible (rounding removed).
Eigen::VectorXd FeasibleStart(const Deformation& deformation, const Eigen::VectorXd& initial) {
  if (initial.size() != deformation.num_parameters()) {
    throw std::invalid_argument("initial weights have " + std::to_string(initial.size()) +
                                " entries; the deformation has " +
                                std::to_string(deformation.num_parameters()));
  }
  if (!initial.allFinite()) throw std::invalid_argument("initial weights contain NaN or infinity");
  const double violation = deformation.MaxConstraintViolation(initial);
  if (violation > 1e-9) {
    std::ostringstream s;
    s << "initial weights violate their bounds or sum by " << violation
      << "; start from feasible weights (e.g. the reference weights)";
    throw std::invalid_argument(s.str());
  }
  Eigen::VectorXd x = initial;
  deformation.ProjectToConstraints(&x);
  return x;
}

}  // namespace

std::string FitOptions::IsValid(const Deformation& deformation) const {
  std::ostringstream s;
  auto weight_ok = [&](const char* name, double w) {
    if (!Finite(w) || w < 0 || w > kMaxTermWeight) {
      s << name << " = " << w << " must be a finite weight in [0, " << kMaxTermWeight << "]; ";
    }
  };
  weight_ok("paper_loss weight", paper_loss_weight);
  weight_ok("smoothness weight", smoothness_weight);
  weight_ok("reference weight", reference_weight);
  if (paper_loss_samples < 0) s << "paper_loss samples = " << paper_loss_samples << " must be >= 0 (0: automatic); ";
  if (report_samples < 1) s << "report samples = " << report_samples << " must be >= 1; ";
  const int n = deformation.basis().num_control_points();
  if (smoothness_weight > 0 && (smoothness_order < 1 || smoothness_order > 4 || smoothness_order >= n)) {
    s << "smoothness_order = " << smoothness_order << " must be in 1..min(4, control points - 1); ";
  }
  if (max_iterations < 1) s << "max_iterations = " << max_iterations << " must be >= 1; ";
  if (!(function_tolerance >= 0) || !(gradient_tolerance >= 0) || !(parameter_tolerance >= 0) ||
      !(cost_tolerance >= 0)) {
    s << "tolerances must be non-negative; ";
  }
  if (linear_solver != "auto" && linear_solver != "dense_qr" &&
      linear_solver != "dense_normal_cholesky" && linear_solver != "lowrank") {
    s << "linear_solver '" << linear_solver
      << "' is not one of auto, lowrank, dense_qr, dense_normal_cholesky; ";
  }
  if (num_threads < 1) s << "num_threads = " << num_threads << " must be >= 1; ";
  bool any = paper_loss_weight > 0 || smoothness_weight > 0 || reference_weight > 0;
  const int agents = deformation.team().size();
  for (size_t k = 0; k < targets.size(); ++k) {
    const ShapeTarget& t = targets[k];
    const std::string name = "target " + std::to_string(k + 1);
    weight_ok((name + " weight").c_str(), t.weight);
    any = any || t.weight > 0;
    if (t.agents.empty()) s << name << ": no agents; ";
    for (int i : t.agents) {
      if (i < 0 || i >= agents) s << name << ": agent " << i + 1 << " is not in the team; ";
    }
    if (t.positions.cols() != static_cast<Eigen::Index>(t.agents.size())) {
      s << name << ": " << t.positions.cols() << " positions for " << t.agents.size() << " agents; ";
    } else if (!t.positions.allFinite()) {
      s << name << ": positions must be finite; ";
    }
    if (!Finite(t.t_begin) || !Finite(t.t_end) || t.t_begin > t.t_end ||
        t.t_begin < deformation.t0() || t.t_end > deformation.tf()) {
      s << name << ": time window [" << t.t_begin << ", " << t.t_end << "] s must lie in ["
        << deformation.t0() << ", " << deformation.tf() << "] s; ";
    }
    if (t.samples < 1 || (t.t_end > t.t_begin && t.samples < 2)) {
      s << name << ": samples = " << t.samples << " (a window needs at least 2); ";
    }
    if (!t.axes[0] && !t.axes[1] && !t.axes[2]) s << name << ": no axes selected; ";
  }
  // A penalty's samples: one agent and one time each, within the team and the plan.
  const auto samples_ok = [&](const std::string& name, const std::vector<int>& sample_agents,
                              const std::vector<double>& times) {
    if (sample_agents.size() != times.size()) {
      s << name << ": " << sample_agents.size() << " agents for " << times.size() << " times; ";
    }
    for (int i : sample_agents) {
      if (i < 0 || i >= agents) {
        s << name << ": agent " << i + 1 << " is not in the team; ";
        break;
      }
    }
    for (double t : times) {
      if (!(t >= deformation.t0() && t <= deformation.tf())) {
        s << name << ": time " << t << " s is outside [" << deformation.t0() << ", "
          << deformation.tf() << "] s; ";
        break;
      }
    }
  };
  for (size_t k = 0; k < clearance.size(); ++k) {
    const ClearanceTerm& c = clearance[k];
    const std::string name = "clearance term " + std::to_string(k + 1);
    weight_ok((name + " weight").c_str(), c.weight);
    if (c.pieces.empty()) s << name << ": no pieces; ";
    for (size_t j = 0; j < c.pieces.size(); ++j) {
      const std::string problem = c.pieces[j].IsValid();
      if (!problem.empty()) s << name << ": piece " << j << ": " << problem << "; ";
    }
    samples_ok(name, c.agents, c.times);
    if (!Finite(c.margin_m) || c.margin_m < 0) s << name << ": margin = " << c.margin_m << " m; ";
    if (!Finite(c.dt_s) || c.dt_s <= 0) s << name << ": dt = " << c.dt_s << " s must be > 0; ";
    if (!c.gate_normal.allFinite() || !Finite(c.gate_offset_m) || !Finite(c.gate_half_m) ||
        !Finite(c.gate_ramp_m) || c.gate_ramp_m < 0) {
      s << name << ": gate must be finite with ramp >= 0; ";
    }
  }
  {
    const FeasibilityTerm& f = feasibility;
    const std::string name = "feasibility term";
    weight_ok((name + " weight").c_str(), f.weight);
    if (f.weight > 0) {
      if (!(f.tilt_max_rad > 0 && f.tilt_max_rad <= 1.5707963267948966)) {
        s << name << ": tilt_max = " << f.tilt_max_rad << " rad must be in (0, pi/2]; ";
      }
      if (!(f.thrust_max_n >= 0)) s << name << ": thrust_max = " << f.thrust_max_n << " N must be >= 0; ";
      if (!(f.speed_max_mps >= 0)) s << name << ": speed_max = " << f.speed_max_mps << " m/s must be >= 0; ";
      if (!(Finite(f.mass_kg) && f.mass_kg > 0)) s << name << ": mass = " << f.mass_kg << " kg must be > 0; ";
      if (!(Finite(f.gravity_mps2) && f.gravity_mps2 >= 0)) {
        s << name << ": gravity = " << f.gravity_mps2 << " m/s^2 must be finite and >= 0; ";
      }
      if (!f.drag_linear.allFinite() || !f.drag_quadratic.allFinite() || f.drag_linear.minCoeff() < 0 ||
          f.drag_quadratic.minCoeff() < 0) {
        s << name << ": drag coefficients must be finite and >= 0; ";
      }
      if (!Finite(f.dt_s) || f.dt_s <= 0) s << name << ": dt = " << f.dt_s << " s must be > 0; ";
      samples_ok(name, f.agents, f.times);
    }
  }
  if (!any) s << "every objective term has weight zero: nothing to fit; ";
  std::string out = s.str();
  if (out.size() >= 2) out.resize(out.size() - 2);
  return out;
}

double PaperLoss(const Deformation& deformation, const Eigen::VectorXd& params, int samples) {
  if (samples < 1) {
    throw std::invalid_argument("paper loss: samples = " + std::to_string(samples) + " must be >= 1");
  }
  const Team& team = deformation.team();
  const Eigen::VectorXd times = UniformTimes(deformation.t0(), deformation.tf(), samples);
  std::vector<Eigen::Matrix3Xd> p;
  double sum = 0.0;
  for (Eigen::Index k = 0; k < times.size(); ++k) {
    deformation.Evaluate(params, times[k], 0, &p);
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (int i : team.pure_followers()) mean += p[0].col(i);
    mean /= static_cast<double>(team.pure_followers().size());
    sum += (mean - deformation.path().Position(times[k])).squaredNorm();
  }
  return sum / times.size();
}

FitReport Fit(const Deformation& deformation, const Eigen::VectorXd& initial,
              const FitOptions& options) {
  const std::string invalid = options.IsValid(deformation);
  if (!invalid.empty()) throw std::invalid_argument("fit options: " + invalid);
  const auto start = std::chrono::steady_clock::now();
  const Eigen::VectorXd x0 = FeasibleStart(deformation, initial);
  const Coordinates coords = MakeCoordinates(deformation);
  Eigen::VectorXd u = ToU(deformation, coords, x0);
  internal::ActiveSet active = MakeActiveSet(deformation, coords);
  Assembled assembled = Assemble(deformation, options, coords, u, &active);
  ceres::Problem& problem = *assembled.problem;

  FitReport report;
  report.method = "ceres";
  report.num_parameters = deformation.num_parameters();
  report.num_residuals = problem.NumResiduals();
  const std::vector<std::pair<std::string, double>> weights = {
      {"paper_loss", options.paper_loss_weight},
      {"targets", 1.0},
      {"clearance", 1.0},
      {"feasibility", options.feasibility.weight},
      {"smoothness", options.smoothness_weight},
      {"reference", options.reference_weight}};
  for (const auto& [name, weight] : weights) {
    if (assembled.terms.count(name)) {
      report.terms.push_back({name, weight, TermValue(problem, assembled.terms[name]), 0.0});
    }
  }
  // Non-finite residuals at the start (an objective that overflows) would
  // stop every solver at once; say which term, before any solver runs.
  for (const TermCost& term : report.terms) {
    if (!Finite(term.before)) {
      std::ostringstream s;
      s << "fit: the " << term.name << " term (weight " << term.weight
        << ") is not finite at the initial weights: its residuals overflow or are NaN";
      throw std::invalid_argument(s.str());
    }
  }
  report.paper_loss_before = PaperLoss(deformation, x0, options.report_samples);

  // The absolute tolerance, relative to the starting objective; a start at
  // (numerically) zero cost counts as scale 1e-12, so rounding noise below
  // ~1e-23 is zero.
  const double cost_tolerance = options.cost_tolerance * std::max(report.cost_before_terms(), 1e-12);

  // A start exactly on a bound (alpha = 1 = alpha_max at the reference)
  // would be held through the whole first round, however hard the
  // objective pulls it inward. A billionth of its range inside, it moves
  // with the rest, and is held only if the first step clips it back: the gap
  // example fitted in 7 iterations instead of 359, to a lower cost. The
  // report's "before" is the start as given; a start already below the
  // tolerance is left alone.
  if (report.cost_before_terms() > cost_tolerance) {
    for (int k = 0; k < u.size(); ++k) {
      const double inside = 1e-9 * (active.upper[k] - active.lower[k]);
      if (u[k] <= active.lower[k]) u[k] = active.lower[k] + inside;
      if (u[k] >= active.upper[k]) u[k] = active.upper[k] - inside;
    }
  }

  std::string linear = options.linear_solver;
  // auto: the low-rank step whenever the separable terms make the block
  // diagonal positive definite (it is exact and linear in the team's size:
  // N = 1000 in 0.8 s, where Ceres' CGNR took 13 s); dogleg with dense normal
  // equations for small problems without them (the paper's loss alone,
  // whose singular zero set makes Levenberg-Marquardt crawl).
  if (linear == "auto") {
    const bool separable_terms = options.smoothness_weight > 0 || options.reference_weight > 0;
    linear = separable_terms || coords.size > kDenseLimit ? "lowrank" : "dense_normal_cholesky";
  }
  report.linear_solver = linear;
  // For the dense solvers, Ceres' dogleg rather than its Levenberg-Marquardt:
  // the paper's loss alone is a zero-residual problem whose solution set is
  // singular, where LM's adaptive damping crawled (1e-10 after ~200
  // iterations on the paper team from random weights) and dogleg's explicit
  // step bound gets there in ~10-45.
  ceres::Solver::Options solver;
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::DOGLEG;
  if (linear == "dense_qr") {
    solver.linear_solver_type = ceres::DENSE_QR;
  } else if (linear == "dense_normal_cholesky") {
    solver.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  }
  solver.function_tolerance = options.function_tolerance;
  solver.gradient_tolerance = options.gradient_tolerance;
  solver.parameter_tolerance = options.parameter_tolerance;
  solver.num_threads = options.num_threads;
  solver.logging_type = ceres::SILENT;
  solver.minimizer_progress_to_stdout = false;
  int done = 0;  // iterations of earlier rounds, for the progress callback
  const std::function<bool(int, double)> progress = [&](int iteration, double cost) {
    return !options.progress || options.progress(done + iteration, cost);
  };
  ProgressCallback callback(progress, cost_tolerance);
  solver.callbacks.push_back(&callback);

  if (problem.NumResiduals() == 0 || coords.size == 0) {
    report.termination = "convergence";
    report.message = coords.size == 0 ? "nothing to optimise: every weight is fixed by its bounds"
                                      : "nothing to optimise: no term depends on a free weight";
    report.converged = true;
  }
  std::vector<int> block_sizes;
  for (double* block : assembled.blocks) block_sizes.push_back(problem.ParameterBlockSize(block));
  std::vector<ceres::ResidualBlockId> functional, separable;
  for (const char* name : {"paper_loss", "targets"}) {
    const auto& ids = assembled.terms[name];
    functional.insert(functional.end(), ids.begin(), ids.end());
  }
  // The hinges: obstacle clearance and the vehicle's limits.
  std::vector<ceres::ResidualBlockId> hinges = assembled.terms["clearance"];
  for (ceres::ResidualBlockId id : assembled.terms["feasibility"]) hinges.push_back(id);
  for (const char* name : {"smoothness", "reference"}) {
    const auto& ids = assembled.terms[name];
    separable.insert(separable.end(), ids.begin(), ids.end());
  }
  // Active-set rounds: solve with the coordinates on a bound held; then the
  // full gradient tells which held ones would move inward, and those are
  // released for the next round.
  double previous_cost = std::numeric_limits<double>::infinity();
  for (int round = 0; !report.converged && round < kMaxActiveSetRounds; ++round) {
    solver.max_num_iterations = options.max_iterations - done;
    if (solver.max_num_iterations <= 0) break;
    active.enabled = true;
    internal::LowRankSummary summary;  // the fields both solvers report
    if (linear == "lowrank") {
      internal::LowRankOptions inner;
      inner.max_iterations = solver.max_num_iterations;
      inner.function_tolerance = options.function_tolerance;
      inner.gradient_tolerance = options.gradient_tolerance;
      inner.parameter_tolerance = options.parameter_tolerance;
      const auto on_iteration = [&](int iteration, double cost) {
        if (!progress(iteration, 2.0 * cost)) return ceres::SOLVER_ABORT;
        if (2.0 * cost <= cost_tolerance) return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
        return ceres::SOLVER_CONTINUE;
      };
      summary = internal::SolveLowRank(problem, assembled.blocks, block_sizes, functional, hinges, separable,
                                       u, active.lower, active.upper, inner, on_iteration);
    } else {
      std::string message;
      if (!solver.IsValid(&message)) throw std::invalid_argument("Ceres options: " + message);
      ceres::Solver::Summary ceres_summary;
      ceres::Solve(solver, &problem, &ceres_summary);
      summary.termination = ceres_summary.termination_type;
      summary.iterations = ceres_summary.num_successful_steps + ceres_summary.num_unsuccessful_steps;
      summary.message = ceres_summary.message;
      summary.final_cost = ceres_summary.final_cost;
    }
    done += summary.iterations;
    report.iterations = done;
    report.message = summary.message;
    if (summary.termination == ceres::NO_CONVERGENCE) {
      report.termination = "no_convergence";
      break;
    }
    if (summary.termination == ceres::USER_FAILURE) {
      report.termination = "aborted";
      break;
    }
    if (summary.termination != ceres::CONVERGENCE &&
        summary.termination != ceres::USER_SUCCESS) {
      report.termination = "failure";
      break;
    }
    // Below the absolute tolerance the fit is done whatever the bounds say.
    const int released = summary.termination == ceres::USER_SUCCESS
                             ? 0
                             : ReleaseInward(problem, assembled.blocks, u, cost_tolerance, &active);
    // A round that released weights but bought (almost) nothing: the
    // gradient's inward pull was noise; the point is optimal to tolerance.
    const bool stalled =
        round > 0 && previous_cost - summary.final_cost <= kStalledRound * summary.final_cost;
    previous_cost = summary.final_cost;
    if (released == 0 || stalled) {
      report.termination = "convergence";
      report.converged = true;
    } else {
      report.message += " (released " + std::to_string(released) + " weights from their bounds)";
    }
  }
  if (report.termination.empty()) {
    report.termination = "no_convergence";
    report.message += "; stopped after " + std::to_string(kMaxActiveSetRounds) +
                      " active-set rounds or the iteration budget";
  }
  active.enabled = false;
  for (TermCost& term : report.terms) term.after = TermValue(problem, assembled.terms[term.name]);
  for (const TermCost& term : report.terms) {
    report.cost_before += term.before;
    report.cost_after += term.after;
  }
  const Eigen::VectorXd x = ToW(deformation, coords, u);
  report.paper_loss_after = PaperLoss(deformation, x, options.report_samples);
  // Every solver only accepts steps of finite cost, so this holds unless
  // something upstream broke; a plan of NaN weights must never be returned.
  if (!x.allFinite() || !Finite(report.cost_after) || !Finite(report.paper_loss_after)) {
    std::ostringstream s;
    s << "fit: the " << (x.allFinite() ? "objective" : "weights")
      << " became non-finite (NaN or infinity) after " << report.iterations
      << " iterations (" << report.termination << ": " << report.message << ")";
    throw std::runtime_error(s.str());
  }
  report.max_constraint_violation = deformation.MaxConstraintViolation(x);
  report.params = x;
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace dcdc
