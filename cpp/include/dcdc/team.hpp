// The team model of a deep continuum deformation (DESIGN.md §1; paper §II).
//
// Agents carry ids 1..N; every array is ordered by id (index = id - 1).
// Layer 1 holds the primary leaders L1 = B ∪ C: the boundary leaders B and
// one core leader C whose reference position is the origin. An agent that
// first appears in layer k + 1 (k = 1..p-1) is a follower with its own
// in-neighbour set N_i ⊆ L_k = layers 1..k (nested leader layers); layer p
// holds the pure followers, which lead no one. A follower's desired position
// is p_i = sum_{j in N_i} beta_ij p_j with beta_ij in [beta_k_min, beta_k_max]
// and sum_j beta_ij = 1 (paper eqs. 4-5); a primary leader's is
// p_i = alpha_i a_i + d with alpha_i in [alpha_min, alpha_max] (eq. 6).
#pragma once

#include <Eigen/Core>
#include <stdexcept>
#include <string>
#include <vector>

namespace dcdc {

// A team that cannot be built. `agent` is the offending agent's id (0 when
// the error is not about one agent) and `key` the field at fault
// ("reference", "leaders", "weights", "layers", "beta_min", ...), so a file
// loader can point at the line.
class TeamError : public std::invalid_argument {
 public:
  TeamError(const std::string& message, int agent, std::string key)
      : std::invalid_argument(message), agent_(agent), key_(std::move(key)) {}
  int agent() const { return agent_; }
  const std::string& key() const { return key_; }

 private:
  int agent_;
  std::string key_;
};

struct AgentSpec {
  int id = 0;
  // Reference position a_i (metres, team frame, relative to d). Required for
  // primary leaders; for a follower either this or `weights` (or both).
  bool has_reference = false;
  Eigen::Vector3d reference = Eigen::Vector3d::Zero();
  // In-neighbour ids N_i (empty for primary leaders).
  std::vector<int> leaders;
  // Reference weights beta_ij in the order of `leaders`; empty = computed
  // from the reference position (ReferenceWeights).
  std::vector<double> weights;
};

// Agents first appearing in one follower layer k + 1, and the bounds
// [beta_k_min, beta_k_max] on their weights.
struct LayerSpec {
  std::vector<int> agents;
  double beta_min = 0.0;
  double beta_max = 1.0;
};

struct TeamSpec {
  std::vector<AgentSpec> agents;
  std::vector<int> boundary_leaders;      // B
  int core_leader = 0;                    // C
  std::vector<LayerSpec> follower_layers; // layers 2..p, in order
  double alpha_min = 0.5;                 // bounds on every alpha_i
  double alpha_max = 1.0;
  // A follower's reference position may lie this far (metres, Euclidean)
  // from the nearest point its leaders can reach within the bounds (rounding
  // in a file); the reachable point becomes its reference.
  double reach_tolerance_m = 1e-3;
};

struct Agent {
  int id = 0;
  int layer = 1;                        // 1 = primary leader, 2..p followers
  Eigen::Vector3d reference;            // a_i; for followers sum_j beta_ij a_j
  std::vector<int> leaders;             // indices (id - 1) of N_i
  std::vector<double> reference_weights;// beta_ij at the reference, same order
  double beta_min = 0.0, beta_max = 1.0;// bounds of the agent's own weights
};

// A validated team. The constructor checks every rule and throws TeamError
// naming the agent and the value; non-fatal findings go to warnings().
class Team {
 public:
  explicit Team(const TeamSpec& spec);

  int size() const { return static_cast<int>(agents_.size()); }
  int num_layers() const { return num_layers_; }  // p
  const Agent& agent(int index) const { return agents_.at(index); }
  const std::vector<Agent>& agents() const { return agents_; }
  // Indices of the boundary leaders B (in the spec's order) and of C.
  const std::vector<int>& boundary() const { return boundary_; }
  int core() const { return core_; }
  // Follower indices in an order where every leader precedes its followers
  // (by layer, then id).
  const std::vector<int>& followers() const { return followers_; }
  // Indices of the pure followers L_p.
  const std::vector<int>& pure_followers() const { return pure_followers_; }
  double alpha_min() const { return alpha_min_; }
  double alpha_max() const { return alpha_max_; }
  // beta bounds of the agents first appearing in layer k + 1, k = 1..p-1.
  double beta_min(int k) const { return layer_bounds_.at(k - 1).first; }
  double beta_max(int k) const { return layer_bounds_.at(k - 1).second; }
  // Non-fatal findings, e.g. followers with identical in-neighbour sets
  // (DESIGN.md §2 item 3: no bound-based certificate can separate them).
  const std::vector<std::string>& warnings() const { return warnings_; }
  // Pairs of follower ids with identical in-neighbour sets and overlapping
  // bounds, (smaller id, larger id), sorted.
  const std::vector<std::pair<int, int>>& uncertifiable_pairs() const {
    return uncertifiable_pairs_;
  }
  // Reference positions, 3 x N (column = index).
  Eigen::Matrix3Xd References() const;
  // A multi-line summary: agents per layer, in-neighbour counts, bounds.
  std::string Summary() const;

 private:
  std::vector<Agent> agents_;
  std::vector<int> boundary_;
  int core_ = -1;
  std::vector<int> followers_;
  std::vector<int> pure_followers_;
  int num_layers_ = 1;
  double alpha_min_ = 0.5, alpha_max_ = 1.0;
  std::vector<std::pair<double, double>> layer_bounds_;
  std::vector<std::string> warnings_;
  std::vector<std::pair<int, int>> uncertifiable_pairs_;
};

// The admissible weights closest to reproducing `target` from `leaders`
// (3 x n): minimise |leaders beta - target|^2 over the capped simplex
// {beta : sum beta = 1, lo <= beta <= hi}, ties broken toward the uniform
// weights 1/n. Requires n * lo <= 1 <= n * hi. Returns the weights;
// `distance_m` (if given) receives |leaders beta - target|.
Eigen::VectorXd ReferenceWeights(const Eigen::Matrix3Xd& leaders,
                                 const Eigen::Vector3d& target, double lo,
                                 double hi, double* distance_m = nullptr);

}  // namespace dcdc
