#include "fit_internal.hpp"

#include "fit_coordinates.hpp"

namespace dcdc::internal {

Support::Support(const Team& team, const std::vector<std::pair<int, double>>& outputs) {
  const int n = team.size();
  std::vector<double> weight(n, 0.0);
  std::vector<char> needed(n, 0);
  for (const auto& [agent, w] : outputs) {
    weight[agent] += w;
    needed[agent] = 1;
  }
  const auto& followers = team.followers();
  for (auto it = followers.rbegin(); it != followers.rend(); ++it) {
    if (!needed[*it]) continue;
    for (int j : team.agent(*it).leaders) needed[j] = 1;
  }
  std::vector<int> local(n, -1);
  auto add = [&](int agent, SupportEntry::Kind kind, int slot) {
    SupportEntry e;
    e.agent = agent;
    e.kind = kind;
    e.slot = slot;
    e.output_weight = weight[agent];
    if (kind == SupportEntry::kBoundary) {
      e.fixed = !(team.alpha_max() > team.alpha_min());
    } else if (kind == SupportEntry::kFollower) {
      const Agent& a = team.agent(agent);
      e.fixed = GroupIsFixed(static_cast<int>(a.leaders.size()), a.beta_min, a.beta_max);
    }
    if (kind != SupportEntry::kCore && !e.fixed) {
      e.first_block = num_blocks_;
      ++num_blocks_;  // one parameter block per weight
    }
    if (kind == SupportEntry::kFollower) {
      for (int j : team.agent(agent).leaders) e.leader_locals.push_back(local[j]);
      e.beta_offset = num_betas_;
      num_betas_ += static_cast<int>(e.leader_locals.size());
    }
    local[agent] = static_cast<int>(entries_.size());
    entries_.push_back(std::move(e));
  };
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    if (needed[team.boundary()[s]]) add(team.boundary()[s], SupportEntry::kBoundary, static_cast<int>(s));
  }
  if (needed[team.core()]) add(team.core(), SupportEntry::kCore, -1);
  for (int i : followers) {
    if (needed[i]) add(i, SupportEntry::kFollower, -1);
  }
}

void Resize(const Support& support, Slice* slice) {
  const int m = static_cast<int>(support.entries().size());
  slice->alpha.resize(m);
  slice->beta.resize(support.num_betas());
  slice->p.resize(3, m);
  slice->adjoint.resize(m);
}

void Forward(const Support& support, const Team& team, const Eigen::Vector3d& d, Slice* slice) {
  const auto& entries = support.entries();
  slice->output.setZero();
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    switch (e.kind) {
      case SupportEntry::kBoundary:
        slice->p.col(k) = slice->alpha[k] * team.agent(e.agent).reference + d;
        break;
      case SupportEntry::kCore:
        slice->p.col(k) = d;
        break;
      case SupportEntry::kFollower: {
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        for (size_t j = 0; j < e.leader_locals.size(); ++j) {
          sum += slice->beta[e.beta_offset + j] * slice->p.col(e.leader_locals[j]);
        }
        slice->p.col(k) = sum;
        break;
      }
    }
    if (e.output_weight != 0.0) slice->output += e.output_weight * slice->p.col(k);
  }
}

void Backward(const Support& support, Slice* slice) {
  const auto& entries = support.entries();
  for (size_t k = 0; k < entries.size(); ++k) slice->adjoint[k] = entries[k].output_weight;
  for (size_t k = entries.size(); k-- > 0;) {
    const SupportEntry& e = entries[k];
    if (e.kind != SupportEntry::kFollower || slice->adjoint[k] == 0.0) continue;
    for (size_t j = 0; j < e.leader_locals.size(); ++j) {
      slice->adjoint[e.leader_locals[j]] += slice->adjoint[k] * slice->beta[e.beta_offset + j];
    }
  }
}

}  // namespace dcdc::internal
