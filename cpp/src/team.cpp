#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <sstream>

#include "dcdc/team.hpp"

namespace dcdc {
namespace {

std::string Vec(const Eigen::Vector3d& v) {
  std::ostringstream s;
  s << "(" << v.x() << ", " << v.y() << ", " << v.z() << ")";
  return s.str();
}

// "1, 2, 3, 8..16": runs of four or more consecutive ids are shortened.
std::string IdList(const std::vector<int>& ids) {
  std::ostringstream s;
  for (size_t i = 0; i < ids.size();) {
    size_t j = i;
    while (j + 1 < ids.size() && ids[j + 1] == ids[j] + 1) ++j;
    s << (i ? ", " : "") << ids[i];
    if (j >= i + 3) {
      s << ".." << ids[j];
    } else {
      for (size_t k = i + 1; k <= j; ++k) s << ", " << ids[k];
    }
    i = j + 1;
  }
  return s.str();
}

template <typename... Parts>
[[noreturn]] void Fail(int agent, const std::string& key, const Parts&... parts) {
  std::ostringstream s;
  if (agent > 0) s << "agent " << agent << ": ";
  (s << ... << parts);
  throw TeamError(s.str(), agent, key);
}

void CheckBounds(const std::string& what, double lo, double hi, bool unit_interval,
                 const std::string& key_lo, const std::string& key_hi) {
  if (!std::isfinite(lo)) Fail(0, key_lo, what, ": ", key_lo, " = ", lo, " is not finite");
  if (!std::isfinite(hi)) Fail(0, key_hi, what, ": ", key_hi, " = ", hi, " is not finite");
  if (lo > hi) {
    Fail(0, key_lo, what, ": ", key_lo, " = ", lo, " exceeds ", key_hi, " = ", hi);
  }
  if (unit_interval && (lo < 0.0 || hi > 1.0)) {
    Fail(0, lo < 0.0 ? key_lo : key_hi, what, ": weight bounds [", lo, ", ", hi,
         "] must lie in [0, 1]");
  }
}

}  // namespace

Team::Team(const TeamSpec& spec) {
  if (!std::isfinite(spec.reach_tolerance_m) || spec.reach_tolerance_m < 0) {
    Fail(0, "reach_tolerance", "reach_tolerance = ", spec.reach_tolerance_m,
         " m must be a finite non-negative distance");
  }
  CheckBounds("team", spec.alpha_min, spec.alpha_max, false, "alpha_min", "alpha_max");
  if (spec.alpha_min <= 0.0) {
    Fail(0, "alpha_min", "team: alpha_min = ", spec.alpha_min,
         " must be positive (alpha scales the primary leaders' reference positions)");
  }
  alpha_min_ = spec.alpha_min;
  alpha_max_ = spec.alpha_max;

  // Ids: positive, unique, exactly 1..N.
  const int n = static_cast<int>(spec.agents.size());
  if (n == 0) Fail(0, "agents", "the team has no agents");
  std::vector<const AgentSpec*> by_index(n, nullptr);
  for (const AgentSpec& a : spec.agents) {
    if (a.id <= 0) Fail(0, "id", "agent id must be a positive integer, got ", a.id);
    if (a.id > n) {
      std::vector<int> missing;
      std::set<int> seen;
      for (const AgentSpec& b : spec.agents) seen.insert(b.id);
      for (int id = 1; id <= n; ++id) if (!seen.count(id)) missing.push_back(id);
      Fail(a.id, "id", "ids must be 1..N with N = ", n,
           " agents; this id is beyond N (missing: ", IdList(missing), ")");
    }
    if (by_index[a.id - 1] != nullptr) Fail(a.id, "id", "is defined twice");
    by_index[a.id - 1] = &a;
  }
  for (const AgentSpec& a : spec.agents) {
    if (a.has_reference && !a.reference.allFinite()) {
      Fail(a.id, "reference", "reference position ", Vec(a.reference),
           " is not finite");
    }
    for (double w : a.weights) {
      if (!std::isfinite(w)) Fail(a.id, "weights", "weight ", w, " is not finite");
    }
  }

  // Layer membership: every agent in exactly one of B, C, or a follower layer.
  std::vector<int> layer_of(n, 0);
  std::vector<std::string> where(n);
  auto assign = [&](int id, int layer, const std::string& place, const std::string& lister,
                    const std::string& key) {
    if (id < 1 || id > n) {
      Fail(0, key, lister, " lists agent ", id, ", which is not an agent of the team (ids are 1..",
           n, ")");
    }
    if (layer_of[id - 1] != 0) {
      Fail(id, key, "is listed twice: ", where[id - 1], " and ", place);
    }
    layer_of[id - 1] = layer;
    where[id - 1] = place;
  };
  if (spec.boundary_leaders.empty()) {
    Fail(0, "boundary_leaders", "the team has no boundary leaders (B is empty)");
  }
  for (int id : spec.boundary_leaders) {
    assign(id, 1, "as a boundary leader", "boundary_leaders", "boundary_leaders");
    boundary_.push_back(id - 1);
  }
  assign(spec.core_leader, 1, "as the core leader", "core_leader", "core_leader");
  core_ = spec.core_leader - 1;
  num_layers_ = 1 + static_cast<int>(spec.follower_layers.size());
  for (size_t k = 0; k < spec.follower_layers.size(); ++k) {
    const LayerSpec& layer = spec.follower_layers[k];
    const int number = static_cast<int>(k) + 2;
    const std::string name = "layer " + std::to_string(number);
    CheckBounds(name, layer.beta_min, layer.beta_max, true, "beta_min", "beta_max");
    if (layer.agents.empty()) {
      Fail(0, "layers", name, " has no agents: the layers must be nested without gaps");
    }
    for (int id : layer.agents) assign(id, number, "in " + name, name, "layers");
    layer_bounds_.emplace_back(layer.beta_min, layer.beta_max);
  }
  for (int i = 0; i < n; ++i) {
    if (layer_of[i] == 0) {
      Fail(i + 1, "layers",
           "is in no layer: list it as a boundary leader, the core leader or in a follower layer");
    }
  }

  // Per-agent structure.
  agents_.resize(n);
  for (int i = 0; i < n; ++i) {
    const AgentSpec& a = *by_index[i];
    Agent& out = agents_[i];
    out.id = a.id;
    out.layer = layer_of[i];
    if (out.layer == 1) {
      if (!a.leaders.empty()) {
        Fail(a.id, "leaders", "is a primary leader (", where[i], ") and cannot have leaders (got ",
             IdList(a.leaders), ")");
      }
      if (!a.weights.empty()) {
        Fail(a.id, "weights", "is a primary leader and cannot have weights");
      }
      if (!a.has_reference) Fail(a.id, "reference", "a primary leader needs a reference position");
      out.reference = a.reference;
      continue;
    }
    const int k = out.layer - 1;  // its weights are layer-k weights
    out.beta_min = layer_bounds_[k - 1].first;
    out.beta_max = layer_bounds_[k - 1].second;
    if (a.leaders.empty()) Fail(a.id, "leaders", "is a follower in layer ", out.layer, " but has no leaders");
    std::set<int> seen;
    for (int leader : a.leaders) {
      if (leader == a.id) Fail(a.id, "leaders", "is led by itself (a cycle)");
      if (leader < 1 || leader > n) {
        Fail(a.id, "leaders", "leader ", leader, " is not an agent of the team (ids are 1..", n, ")");
      }
      if (!seen.insert(leader).second) Fail(a.id, "leaders", "leader ", leader, " is listed twice");
      if (layer_of[leader - 1] >= out.layer) {
        Fail(a.id, "leaders", "(layer ", out.layer, ") is led by agent ", leader, " of layer ",
             layer_of[leader - 1], "; the leaders of an agent new in layer ", out.layer,
             " must be in L", out.layer - 1, " (layers 1 to ", out.layer - 1,
             "): a leader in the same or a later layer makes a cycle or breaks the nesting");
      }
      out.leaders.push_back(leader - 1);
    }
    const int count = static_cast<int>(a.leaders.size());
    if (count * out.beta_min > 1.0 + 1e-12) {
      Fail(a.id, "beta_min", "infeasible bounds: ", count, " leaders x beta_min ", out.beta_min,
           " = ", count * out.beta_min, " > 1, so no weights in the bounds sum to one");
    }
    if (count * out.beta_max < 1.0 - 1e-12) {
      Fail(a.id, "beta_max", "infeasible bounds: ", count, " leaders x beta_max ", out.beta_max,
           " = ", count * out.beta_max, " < 1, so no weights in the bounds sum to one");
    }
    if (!a.weights.empty()) {
      if (a.weights.size() != a.leaders.size()) {
        Fail(a.id, "weights", a.weights.size(), " weights for ", a.leaders.size(), " leaders");
      }
      double sum = 0.0;
      for (size_t j = 0; j < a.weights.size(); ++j) {
        const double w = a.weights[j];
        if (w < out.beta_min - 1e-12 || w > out.beta_max + 1e-12) {
          Fail(a.id, "weights", "weight ", w, " of leader ", a.leaders[j], " is outside [",
               out.beta_min, ", ", out.beta_max, "] (the bounds of layer ", out.layer, ")");
        }
        sum += w;
      }
      if (std::abs(sum - 1.0) > 1e-9) {
        Fail(a.id, "weights", "weights sum to ", sum, ", not 1");
      }
    } else if (!a.has_reference) {
      Fail(a.id, "reference", "a follower needs a reference position or weights");
    }
  }
  if (agents_[core_].reference.norm() > 1e-9) {
    Fail(core_ + 1, "reference", "the core leader's reference position must be the origin, got ",
         Vec(agents_[core_].reference));
  }

  // Evaluation order and reference weights / positions, layer by layer.
  for (int i = 0; i < n; ++i) if (agents_[i].layer > 1) followers_.push_back(i);
  std::stable_sort(followers_.begin(), followers_.end(),
                   [&](int x, int y) { return agents_[x].layer < agents_[y].layer; });
  for (int i : followers_) {
    Agent& out = agents_[i];
    const AgentSpec& a = *by_index[i];
    Eigen::Matrix3Xd leader_refs(3, out.leaders.size());
    for (size_t j = 0; j < out.leaders.size(); ++j) {
      leader_refs.col(j) = agents_[out.leaders[j]].reference;
    }
    if (!a.weights.empty()) {
      out.reference_weights = a.weights;
      const Eigen::Vector3d placed =
          leader_refs * Eigen::Map<const Eigen::VectorXd>(a.weights.data(), a.weights.size());
      if (a.has_reference && (placed - a.reference).norm() > spec.reach_tolerance_m) {
        Fail(a.id, "weights", "its weights place it at ", Vec(placed), ", ",
             (placed - a.reference).norm(), " m from its reference position ",
             Vec(a.reference), " (tolerance ", spec.reach_tolerance_m, " m)");
      }
      out.reference = placed;
    } else {
      double distance = 0.0;
      const Eigen::VectorXd w =
          ReferenceWeights(leader_refs, a.reference, out.beta_min, out.beta_max, &distance);
      if (distance > spec.reach_tolerance_m) {
        Fail(a.id, "reference", "cannot reach its reference position ", Vec(a.reference),
             " inside its leaders' hull: the nearest point leaders ",
             IdList(a.leaders), " reach with weights in [", out.beta_min, ", ", out.beta_max,
             "] is ", Vec(leader_refs * w), ", ", distance, " m away (tolerance ",
             spec.reach_tolerance_m, " m)");
      }
      out.reference_weights.assign(w.data(), w.data() + w.size());
      out.reference = leader_refs * w;
    }
  }
  for (int i = 0; i < n; ++i) {
    if (agents_[i].layer == num_layers_) pure_followers_.push_back(i);
  }

  // Followers with identical in-neighbour sets and overlapping bounds can take
  // identical weights: no bound-based certificate separates them.
  std::map<std::vector<int>, std::vector<int>> by_leaders;
  for (int i : followers_) {
    std::vector<int> key = agents_[i].leaders;
    std::sort(key.begin(), key.end());
    by_leaders[key].push_back(i);
  }
  for (const auto& [leaders, group] : by_leaders) {
    for (size_t x = 0; x < group.size(); ++x) {
      for (size_t y = x + 1; y < group.size(); ++y) {
        const Agent& ax = agents_[group[x]];
        const Agent& ay = agents_[group[y]];
        if (std::max(ax.beta_min, ay.beta_min) > std::min(ax.beta_max, ay.beta_max)) continue;
        const int lo = std::min(ax.id, ay.id), hi = std::max(ax.id, ay.id);
        uncertifiable_pairs_.emplace_back(lo, hi);
        std::vector<int> ids;
        for (int l : leaders) ids.push_back(l + 1);
        std::ostringstream s;
        s << "agents " << lo << " and " << hi << " have the same leaders {" << IdList(ids)
          << "} and overlapping weight bounds: they can take identical weights, so no "
             "bound-based certificate can separate them (DESIGN.md §2 item 3)";
        warnings_.push_back(s.str());
      }
    }
  }
  std::sort(uncertifiable_pairs_.begin(), uncertifiable_pairs_.end());
}

Eigen::Matrix3Xd Team::References() const {
  Eigen::Matrix3Xd refs(3, size());
  for (int i = 0; i < size(); ++i) refs.col(i) = agents_[i].reference;
  return refs;
}

std::string Team::Summary() const {
  std::ostringstream s;
  std::vector<int> b, c{core_ + 1};
  for (int i : boundary_) b.push_back(i + 1);
  s << size() << " agents in " << num_layers_ << " layers; alpha in [" << alpha_min_ << ", "
    << alpha_max_ << "]\n";
  s << "  layer 1 (primary leaders): B = {" << IdList(b) << "}, C = {" << core_ + 1 << "}\n";
  for (int layer = 2; layer <= num_layers_; ++layer) {
    std::vector<int> ids;
    std::map<size_t, int> counts;
    for (int i : followers_) {
      if (agents_[i].layer != layer) continue;
      ids.push_back(i + 1);
      ++counts[agents_[i].leaders.size()];
    }
    s << "  layer " << layer << (layer == num_layers_ ? " (pure followers)" : " (leaders)")
      << ": {" << IdList(ids) << "}, beta in [" << beta_min(layer - 1) << ", "
      << beta_max(layer - 1) << "], in-neighbours:";
    const char* sep = " ";
    for (const auto& [count, how_many] : counts) {
      s << sep << count << " (" << how_many << (how_many == 1 ? " agent)" : " agents)");
      sep = ", ";
    }
    s << "\n";
  }
  return s.str();
}

}  // namespace dcdc
