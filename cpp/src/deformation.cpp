#include "dcdc/deformation.hpp"

#include "parallel.hpp"

#include "dcdc/simplex.hpp"
#include "binomial.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace dcdc {
namespace {

using internal::kBinomial;

}  // namespace

Eigen::Map<const Eigen::VectorXd, 0, Eigen::InnerStride<>> StridedControlPoints(
    const Eigen::VectorXd& params, int start, int stride, int count) {
  return {params.data() + start, count, Eigen::InnerStride<>(stride)};
}

Deformation::Deformation(std::shared_ptr<const Team> team, std::shared_ptr<const Path> path,
                         BSplineBasis basis)
    : team_(std::move(team)), path_(std::move(path)), basis_(std::move(basis)) {
  if (!team_ || !path_) throw std::invalid_argument("Deformation needs a team and a path");
  if (basis_.t0() < path_->t0() || basis_.tf() > path_->tf()) {
    std::ostringstream s;
    s << "the weights' time interval [" << basis_.t0() << ", " << basis_.tf()
      << "] s is not covered by the path's [" << path_->t0() << ", " << path_->tf() << "] s";
    throw std::invalid_argument(s.str());
  }
  const int n = basis_.num_control_points();
  int offset = static_cast<int>(team_->boundary().size()) * n;
  beta_offsets_.assign(team_->size(), -1);
  for (int i : team_->followers()) {
    beta_offsets_[i] = offset;
    offset += static_cast<int>(team_->agent(i).leaders.size()) * n;
  }
  num_parameters_ = offset;
}

void Deformation::CheckParams(const Eigen::VectorXd& params) const {
  if (params.size() != num_parameters_) {
    throw std::invalid_argument("parameter vector has " + std::to_string(params.size()) +
                                " entries; this deformation has " +
                                std::to_string(num_parameters_));
  }
}

Eigen::VectorXd Deformation::ReferenceParameters() const {
  Eigen::VectorXd params(num_parameters_);
  const int n = basis_.num_control_points();
  const double alpha = std::clamp(1.0, team_->alpha_min(), team_->alpha_max());
  for (size_t s = 0; s < team_->boundary().size(); ++s) {
    params.segment(alpha_offset(static_cast<int>(s)), n).setConstant(alpha);
  }
  for (int i : team_->followers()) {
    const Agent& a = team_->agent(i);
    for (int c = 0; c < n; ++c) {
      for (size_t j = 0; j < a.leaders.size(); ++j) {
        params[beta_index(i, static_cast<int>(j), c)] = a.reference_weights[j];
      }
    }
  }
  return params;
}

void Deformation::Evaluate(const Eigen::VectorXd& params, double t, int max_order,
                           std::vector<Eigen::Matrix3Xd>* out) const {
  CheckParams(params);
  const int p = basis_.degree();
  const int n_agents = team_->size();
  Eigen::MatrixXd local(max_order + 1, p + 1);
  const int first = basis_.Evaluate(t, max_order, local);
  Eigen::Matrix3Xd d(3, max_order + 1);
  path_->Evaluate(t, max_order, d);
  out->resize(max_order + 1);
  for (auto& block : *out) block.resize(3, n_agents);

  const auto& boundary = team_->boundary();
  for (size_t s = 0; s < boundary.size(); ++s) {
    const int i = boundary[s];
    const auto cps = params.segment(alpha_offset(static_cast<int>(s)) + first, p + 1);
    const Eigen::VectorXd alpha = local * cps;
    for (int m = 0; m <= max_order; ++m) {
      (*out)[m].col(i) = alpha[m] * team_->agent(i).reference + d.col(m);
    }
  }
  for (int m = 0; m <= max_order; ++m) (*out)[m].col(team_->core()) = d.col(m);

  // One layer at a time (a follower's leaders are in earlier layers); the
  // followers of a layer in parallel, each writing only its own column.
  const std::vector<int>& followers = team_->followers();
  const auto follower = [&](long long k) {
    const int i = followers[static_cast<size_t>(k)];
    const Agent& a = team_->agent(i);
    Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 8, 1> beta(max_order + 1);
    for (int m = 0; m <= max_order; ++m) (*out)[m].col(i).setZero();
    const int count = static_cast<int>(a.leaders.size());
    for (int j = 0; j < count; ++j) {
      beta.noalias() = local * StridedControlPoints(params, beta_index(i, j, first), count, p + 1);
      const int leader = a.leaders[j];
      for (int m = 0; m <= max_order; ++m) {
        for (int l = 0; l <= m; ++l) {
          (*out)[m].col(i) += (kBinomial[m][l] * beta[l]) * (*out)[m - l].col(leader);
        }
      }
    }
  };
  constexpr long long kFollowersPerThread = 256;  // ~0.1 us each: a thread is worth ~25 us
  for (size_t begin = 0; begin < followers.size();) {
    const int layer = team_->agent(followers[begin]).layer;
    size_t end = begin;
    while (end < followers.size() && team_->agent(followers[end]).layer == layer) ++end;
    internal::ParallelFor(static_cast<long long>(end - begin),
                          [&](long long k) { follower(static_cast<long long>(begin) + k); },
                          kFollowersPerThread);
    begin = end;
  }
}

void Deformation::Sample(const Eigen::VectorXd& params, const Eigen::VectorXd& times,
                         int order, Eigen::Ref<RowMatrixXd> out) const {
  const int n_agents = team_->size();
  if (out.rows() != times.size() || out.cols() != 3 * n_agents) {
    throw std::invalid_argument("Sample: output buffer has the wrong shape");
  }
  std::vector<Eigen::Matrix3Xd> blocks;
  for (Eigen::Index k = 0; k < times.size(); ++k) {
    Evaluate(params, times[k], order, &blocks);
    out.row(k) = Eigen::Map<const Eigen::RowVectorXd>(blocks[order].data(), 3 * n_agents);
  }
}

Eigen::VectorXd Deformation::Alphas(const Eigen::VectorXd& params, double t, int order) const {
  CheckParams(params);
  const int p = basis_.degree();
  Eigen::MatrixXd local(order + 1, p + 1);
  const int first = basis_.Evaluate(t, order, local);
  const int count = static_cast<int>(team_->boundary().size());
  Eigen::VectorXd out(count);
  for (int s = 0; s < count; ++s) {
    out[s] = local.row(order).dot(params.segment(alpha_offset(s) + first, p + 1));
  }
  return out;
}

std::vector<Eigen::VectorXd> Deformation::Betas(const Eigen::VectorXd& params, double t,
                                                int order) const {
  CheckParams(params);
  const int p = basis_.degree();
  Eigen::MatrixXd local(order + 1, p + 1);
  const int first = basis_.Evaluate(t, order, local);
  std::vector<Eigen::VectorXd> out;
  for (int i : team_->followers()) {
    const int count = static_cast<int>(team_->agent(i).leaders.size());
    Eigen::VectorXd w(count);
    for (int j = 0; j < count; ++j) {
      w[j] = local.row(order).dot(StridedControlPoints(params, beta_index(i, j, first), count, p + 1));
    }
    out.push_back(std::move(w));
  }
  return out;
}

double Deformation::MaxConstraintViolation(const Eigen::VectorXd& params) const {
  CheckParams(params);
  const int n = basis_.num_control_points();
  double worst = 0.0;
  auto bound = [&worst](double v, double lo, double hi) {
    if (!std::isfinite(v)) worst = INFINITY;
    worst = std::max({worst, lo - v, v - hi});
  };
  for (size_t s = 0; s < team_->boundary().size(); ++s) {
    for (int c = 0; c < n; ++c) {
      bound(params[alpha_offset(static_cast<int>(s)) + c], team_->alpha_min(),
            team_->alpha_max());
    }
  }
  for (int i : team_->followers()) {
    const Agent& a = team_->agent(i);
    const int count = static_cast<int>(a.leaders.size());
    for (int c = 0; c < n; ++c) {
      double sum = 0.0;
      for (int j = 0; j < count; ++j) {
        const double w = params[beta_index(i, j, c)];
        bound(w, a.beta_min, a.beta_max);
        sum += w;
      }
      worst = std::max(worst, std::abs(sum - 1.0));
    }
  }
  return worst;
}

void Deformation::ProjectToConstraints(Eigen::VectorXd* params, bool exact) const {
  CheckParams(*params);
  const int n = basis_.num_control_points();
  for (size_t s = 0; s < team_->boundary().size(); ++s) {
    auto seg = params->segment(alpha_offset(static_cast<int>(s)), n);
    seg = seg.cwiseMax(team_->alpha_min()).cwiseMin(team_->alpha_max());
  }
  for (int i : team_->followers()) {
    const Agent& a = team_->agent(i);
    const int m = static_cast<int>(a.leaders.size());
    for (int c = 0; c < n; ++c) {
      auto group = params->segment(beta_group(i, c), m);
      if (exact) {
        group = ProjectToCappedSimplex(group, a.beta_min, a.beta_max);
      } else {
        group = group.cwiseMax(a.beta_min).cwiseMin(a.beta_max);
      }
    }
  }
}

}  // namespace dcdc
