// The paper's method as a baseline (§V: SGD, learning rate 0.01, 6000
// epochs): full-batch gradient descent on the paper's loss over the time
// grid, one step per epoch, then a projection into the bounds.
#include <chrono>
#include <cmath>
#include <sstream>

#include "dcdc/fit.hpp"
#include "fit_internal.hpp"

namespace dcdc {

std::string BaselineOptions::IsValid() const {
  std::ostringstream s;
  if (epochs < 0) s << "epochs = " << epochs << " must be >= 0; ";
  if (!std::isfinite(learning_rate) || learning_rate <= 0) {
    s << "learning rate = " << learning_rate << " must be positive; ";
  }
  if (samples < 1) s << "samples = " << samples << " must be >= 1; ";
  std::string out = s.str();
  if (out.size() >= 2) out.resize(out.size() - 2);
  return out;
}

FitReport FitBaseline(const Deformation& deformation, const Eigen::VectorXd& initial,
                      const BaselineOptions& options) {
  const std::string invalid = options.IsValid();
  if (!invalid.empty()) throw std::invalid_argument("baseline options: " + invalid);
  if (initial.size() != deformation.num_parameters() || !initial.allFinite()) {
    throw std::invalid_argument("baseline: initial weights have the wrong size or are not finite");
  }
  const auto start = std::chrono::steady_clock::now();
  const Team& team = deformation.team();
  const BSplineBasis& basis = deformation.basis();
  const int per_weight = basis.degree() + 1;
  std::vector<std::pair<int, double>> outputs;
  for (int i : team.pure_followers()) outputs.emplace_back(i, 1.0 / team.pure_followers().size());
  const internal::Support support(team, outputs);

  // The time grid, its active spans and basis values, and d(t).
  const int samples = options.samples;
  std::vector<int> first(samples);
  Eigen::MatrixXd values(samples, per_weight);
  Eigen::Matrix3Xd d(3, samples);
  Eigen::MatrixXd local(1, per_weight);
  for (int k = 0; k < samples; ++k) {
    const double t = samples == 1 ? deformation.t0()
                                  : deformation.t0() + (deformation.tf() - deformation.t0()) * k / (samples - 1);
    first[k] = basis.Evaluate(t, 0, local);
    values.row(k) = local.row(0);
    d.col(k) = deformation.path().Position(t);
  }

  FitReport report;
  report.method = "sgd";
  report.linear_solver = options.exact_projection ? "projection" : "clamp";
  report.num_parameters = deformation.num_parameters();
  report.num_residuals = 3 * samples;
  Eigen::VectorXd x = initial;
  Eigen::VectorXd gradient(x.size());
  internal::Slice slice;
  internal::Resize(support, &slice);
  const auto& entries = support.entries();
  double loss = 0.0;
  auto loss_and_gradient = [&](bool want_gradient) {
    loss = 0.0;
    gradient.setZero();
    for (int k = 0; k < samples; ++k) {
      for (size_t e = 0; e < entries.size(); ++e) {
        const auto& entry = entries[e];
        if (entry.kind == internal::SupportEntry::kBoundary) {
          slice.alpha[e] = values.row(k).dot(x.segment(deformation.alpha_offset(entry.slot) + first[k], per_weight));
        } else if (entry.kind == internal::SupportEntry::kFollower) {
          const int m = static_cast<int>(entry.leader_locals.size());
          for (int j = 0; j < m; ++j) {
            slice.beta[entry.beta_offset + j] = values.row(k).dot(
                StridedControlPoints(x, deformation.beta_index(entry.agent, j, first[k]), m, per_weight));
          }
        }
      }
      internal::Forward(support, team, d.col(k), &slice);
      const Eigen::Vector3d error = slice.output - d.col(k);
      loss += error.squaredNorm() / samples;
      if (!want_gradient) continue;
      internal::Backward(support, &slice);
      const double scale = 2.0 / samples;
      for (size_t e = 0; e < entries.size(); ++e) {
        const auto& entry = entries[e];
        const double lambda = scale * slice.adjoint[e];
        if (lambda == 0.0) continue;
        if (entry.kind == internal::SupportEntry::kBoundary) {
          const double g = lambda * team.agent(entry.agent).reference.dot(error);
          for (int r = 0; r < per_weight; ++r) {
            gradient[deformation.alpha_offset(entry.slot) + first[k] + r] += g * values(k, r);
          }
        } else if (entry.kind == internal::SupportEntry::kFollower) {
          const int m = static_cast<int>(entry.leader_locals.size());
          for (int j = 0; j < m; ++j) {
            const double g = lambda * slice.p.col(entry.leader_locals[j]).dot(error);
            for (int r = 0; r < per_weight; ++r) {
              gradient[deformation.beta_index(entry.agent, j, first[k] + r)] += g * values(k, r);
            }
          }
        }
      }
    }
  };

  loss_and_gradient(false);
  report.paper_loss_before = loss;
  report.termination = "epochs";
  for (int epoch = 0; epoch < options.epochs; ++epoch) {
    loss_and_gradient(true);
    x -= options.learning_rate * gradient;
    if (x.allFinite()) deformation.ProjectToConstraints(&x, options.exact_projection);
    report.iterations = epoch + 1;
    if (!x.allFinite()) {
      report.termination = "failure";
      report.message = "the weights diverged (learning rate too large for this team)";
      break;
    }
    if (options.progress && !options.progress(epoch + 1, loss)) {
      report.termination = "aborted";
      break;
    }
  }
  if (report.termination != "failure") loss_and_gradient(false);
  report.paper_loss_after = loss;
  report.cost_before = report.paper_loss_before;
  report.cost_after = report.paper_loss_after;
  report.terms.push_back({"paper_loss", 1.0, report.paper_loss_before, report.paper_loss_after});
  report.converged = false;
  if (report.message.empty()) {
    report.message = "ran " + std::to_string(report.iterations) + " epochs (a fixed budget, no convergence test)";
  }
  report.max_constraint_violation = deformation.MaxConstraintViolation(x);
  report.params = x;
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace dcdc
