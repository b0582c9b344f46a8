// Teams shared by the C++ tests. The paper team matches the built-in
// scenario python/dcdc/scenarios/paper.toml (a pytest checks the two agree).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <random>

#include "dcdc/deformation.hpp"
#include "dcdc/team.hpp"

namespace dcdc::testing {

inline AgentSpec Leader(int id, double x, double y) {
  AgentSpec a;
  a.id = id;
  a.has_reference = true;
  a.reference = Eigen::Vector3d(x, y, 0.0);
  return a;
}

inline AgentSpec Follower(int id, std::vector<int> leaders, std::vector<double> weights) {
  AgentSpec a;
  a.id = id;
  a.leaders = std::move(leaders);
  a.weights = std::move(weights);
  return a;
}

// N = 16, B = {1,2,3}, C = {4}, L2 = L1 ∪ {5,6,7}, L3 = {8..16}; Table II
// bounds; agent 9 led by 5 and 2 (paper Fig. 1).
inline TeamSpec PaperTeamSpec() {
  TeamSpec spec;
  spec.agents = {Leader(1, 0, 30), Leader(2, -26, -15), Leader(3, 26, -15), Leader(4, 0, 0)};
  spec.agents.push_back(Follower(5, {1, 2}, {0.5, 0.5}));
  spec.agents.push_back(Follower(6, {2, 3}, {0.5, 0.5}));
  spec.agents.push_back(Follower(7, {3, 1}, {0.5, 0.5}));
  const std::vector<std::vector<int>> l3 = {{5, 1}, {5, 2}, {6, 2}, {6, 3}, {7, 3},
                                            {7, 1}, {1, 4}, {2, 4}, {3, 4}};
  for (int k = 0; k < 9; ++k) spec.agents.push_back(Follower(8 + k, l3[k], {0.5, 0.5}));
  spec.boundary_leaders = {1, 2, 3};
  spec.core_leader = 4;
  spec.follower_layers = {{{5, 6, 7}, 0.2, 0.6}, {{8, 9, 10, 11, 12, 13, 14, 15, 16}, 0.35, 0.65}};
  spec.alpha_min = 0.5;
  spec.alpha_max = 1.0;
  return spec;
}

// Random parameters that satisfy every control-point constraint: alphas
// uniform in their bounds, each follower's weights per control point a
// random point of its capped simplex.
inline Eigen::VectorXd RandomFeasibleParameters(const Deformation& deformation,
                                                unsigned seed) {
  std::mt19937 rng(seed);
  const Team& team = deformation.team();
  const int n = deformation.basis().num_control_points();
  Eigen::VectorXd params = deformation.ReferenceParameters();
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    for (int c = 0; c < n; ++c) {
      params[deformation.alpha_offset(static_cast<int>(s)) + c] =
          team.alpha_min() + unit(rng) * (team.alpha_max() - team.alpha_min());
    }
  }
  for (int i : team.followers()) {
    const Agent& a = team.agent(i);
    const int count = static_cast<int>(a.leaders.size());
    for (int c = 0; c < n; ++c) {
      // Start at the lower bounds and hand out the slack in random order.
      std::vector<double> w(count, a.beta_min);
      double slack = 1.0 - count * a.beta_min;
      std::vector<int> order(count);
      for (int j = 0; j < count; ++j) order[j] = j;
      std::shuffle(order.begin(), order.end(), rng);
      for (int k = 0; k < count; ++k) {
        const int j = order[k];
        const double room = a.beta_max - a.beta_min;
        const double least = std::max(0.0, slack - room * (count - k - 1));
        const double most = std::min(room, slack);
        const double give = least + unit(rng) * (most - least);
        w[j] += give;
        slack -= give;
      }
      for (int j = 0; j < count; ++j) params[deformation.beta_index(i, j, c)] = w[j];
    }
  }
  return params;
}

// A generated team of n >= 9 agents (as python/dcdc/generate.py, with the
// finest level's points dropped in row order instead of at random): a
// square grid of `spacing` m refined dyadically, the corners the boundary
// leaders, the centre the core leader, every other point the midpoint of
// two points of coarser levels (weights 0.5 / 0.5), its level its layer.
inline TeamSpec GridTeamSpec(int n, double spacing = 8.0, double beta_min = 0.47, double beta_max = 0.53) {
  int k = 1;
  while ((std::pow(2, k) + 1) * (std::pow(2, k) + 1) < n) ++k;
  const int side = 1 << k, half = side / 2;
  auto level_of = [k](int i) {
    if (i == 0 || i == (1 << k)) return 0;
    int j = k;
    while (i % 2 == 0) {
      i /= 2;
      --j;
    }
    return j;
  };
  auto level = [&](int ix, int iy) {
    return ix == half && iy == half ? 0 : std::max(level_of(ix), level_of(iy));
  };
  int coarse = 0;
  for (int iy = 0; iy <= side; ++iy) {
    for (int ix = 0; ix <= side; ++ix) coarse += level(ix, iy) < k;
  }
  int keep_finest = n - coarse;
  // ids: the corners, the centre, then by level and row.
  std::vector<std::array<int, 3>> order;  // level, iy, ix
  for (int iy = 0; iy <= side; ++iy) {
    for (int ix = 0; ix <= side; ++ix) {
      const int l = level(ix, iy);
      if (l == k && keep_finest-- <= 0) continue;
      order.push_back({l, iy, ix});
    }
  }
  std::sort(order.begin(), order.end());
  const std::array<std::array<int, 2>, 5> firsts = {{{0, 0}, {side, 0}, {side, side}, {0, side}, {half, half}}};
  std::vector<std::array<int, 2>> points;
  for (const auto& f : firsts) points.push_back(f);
  for (const auto& o : order) {
    const std::array<int, 2> p = {o[2], o[1]};
    if (std::find(firsts.begin(), firsts.end(), p) == firsts.end()) points.push_back(p);
  }
  std::map<std::array<int, 2>, int> ids;
  for (size_t a = 0; a < points.size(); ++a) ids[points[a]] = static_cast<int>(a) + 1;
  TeamSpec spec;
  std::map<int, std::vector<int>> layers;
  for (const auto& p : points) {
    const int ix = p[0], iy = p[1], id = ids[p];
    const int l = level(ix, iy);
    if (l == 0) {
      spec.agents.push_back(Leader(id, (ix - half) * spacing, (iy - half) * spacing));
      continue;
    }
    const int jx = level_of(ix), jy = level_of(iy);
    const int h = 1 << (k - std::max(jx, jy));
    const std::array<int, 2> a = jx > jy   ? std::array<int, 2>{ix - h, iy}
                                 : jy > jx ? std::array<int, 2>{ix, iy - h}
                                           : std::array<int, 2>{ix - h, iy - h};
    const std::array<int, 2> b = jx > jy   ? std::array<int, 2>{ix + h, iy}
                                 : jy > jx ? std::array<int, 2>{ix, iy + h}
                                           : std::array<int, 2>{ix + h, iy + h};
    AgentSpec f = Follower(id, {ids.at(a), ids.at(b)}, {0.5, 0.5});
    f.has_reference = true;
    f.reference = Eigen::Vector3d((ix - half) * spacing, (iy - half) * spacing, 0.0);
    spec.agents.push_back(f);
    layers[l + 1].push_back(id);
  }
  spec.boundary_leaders = {1, 2, 3, 4};
  spec.core_leader = 5;
  for (const auto& [layer, agents] : layers) spec.follower_layers.push_back({agents, beta_min, beta_max});
  spec.alpha_min = 0.5;
  spec.alpha_max = 1.0;
  return spec;
}

}  // namespace dcdc::testing
