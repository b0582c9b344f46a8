// Internal to the fit: the layered forward map at one time restricted to the
// agents a linear functional sum_i w_i p_i depends on, and its scalar
// adjoints. Every map in the layers multiplies a position by a scalar weight,
// so d(sum w p)/dp_j = lambda_j I_3 with one scalar lambda_j per agent:
//   lambda_i = w_i for the outputs, then backwards through the layers
//   lambda_j += lambda_f beta_fj;
//   d/dW_fjc = lambda_f N_c(t) p_j,   d/dA_sc = lambda_s N_c(t) a_s.
#pragma once

#include <Eigen/Core>
#include <utility>
#include <vector>

#include "dcdc/team.hpp"

namespace dcdc::internal {

struct SupportEntry {
  int agent = -1;                  // team index
  enum Kind { kBoundary, kCore, kFollower } kind = kCore;
  int slot = -1;                   // boundary slot (kBoundary)
  std::vector<int> leader_locals;  // entries of the leaders (kFollower)
  double output_weight = 0.0;      // w_i
  bool fixed = false;              // weights fixed by their bounds: no parameter blocks
  int first_block = -1;            // first parameter block (non-fixed kBoundary, kFollower)
  int beta_offset = -1;            // first of its weights in Slice::beta (kFollower)
};

// The ancestors of the outputs (agent index, weight w_i), in evaluation
// order: boundary leaders in slot order, the core leader, then followers.
class Support {
 public:
  Support(const Team& team, const std::vector<std::pair<int, double>>& outputs);
  const std::vector<SupportEntry>& entries() const { return entries_; }
  int num_blocks() const { return num_blocks_; }
  int num_betas() const { return num_betas_; }

 private:
  std::vector<SupportEntry> entries_;
  int num_blocks_ = 0;
  int num_betas_ = 0;
};

// Values at one time: fill alpha / beta (per entry), then Forward, Backward.
struct Slice {
  Eigen::VectorXd alpha;               // per entry (kBoundary)
  Eigen::VectorXd beta;                // flat, at SupportEntry::beta_offset (kFollower)
  Eigen::Matrix3Xd p;                  // positions per entry
  Eigen::VectorXd adjoint;             // lambda per entry
  Eigen::Vector3d output;              // sum_i w_i p_i
};

void Resize(const Support& support, Slice* slice);
void Forward(const Support& support, const Team& team, const Eigen::Vector3d& d, Slice* slice);
void Backward(const Support& support, Slice* slice);

}  // namespace dcdc::internal
