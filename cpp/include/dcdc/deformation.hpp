// The layered deformation: from time-continuous weights to every agent's
// desired position and its time derivatives (DESIGN.md §1; paper eqs. 4, 6).
//
//   primary leader i in L1:     p_i(t) = alpha_i(t) a_i + d(t)
//   follower i new in L(k+1):   p_i(t) = sum_{j in N_i} beta_ij(t) p_j(t)
//
// Every alpha_i and beta_ij is a B-spline on one shared basis (bspline.hpp)
// whose control points are the parameters. Time derivatives go through the
// layers by Leibniz' rule,
//   p_i^(m) = sum_j sum_{l=0..m} C(m, l) beta_ij^(l) p_j^(m-l),
// up to m = 4 (snap).
//
// Parameter layout (one flat vector, n = basis.num_control_points()):
//   [ alpha of B[0] at c = 0..n-1 | alpha of B[1] ... |
//     follower f: (beta_f1, ..., beta_fm) at c = 0 | ... at c = 1 | ... ]
// followers in Team::followers() order, leader slots in the order of the
// follower's leaders. A follower's weights at one control point are
// contiguous: that group lives on a capped simplex (the fit's manifold). The core leader has no alpha: its reference is the
// origin, so p_C = d(t) whatever alpha_C is.
//
// Feasibility lives on the control points: alpha_min <= A_ic <= alpha_max,
// beta_min <= W_ijc <= beta_max and sum_j W_ijc = 1 for every control point
// c imply the same bounds and sum at every t (partition of unity).
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <memory>
#include <vector>

#include "dcdc/bspline.hpp"
#include "dcdc/path.hpp"
#include "dcdc/team.hpp"

namespace dcdc {

// Row-major (T, 3N) buffer: row = time sample, columns = agent-major xyz.
// Maps onto a numpy (T, N, 3) array without copying.
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// `count` control points of one beta weight starting at params[start], each
// `stride` apart (the follower's number of leaders).
Eigen::Map<const Eigen::VectorXd, 0, Eigen::InnerStride<>> StridedControlPoints(
    const Eigen::VectorXd& params, int start, int stride, int count);

class Deformation {
 public:
  // The weight splines live on `basis`; the path must cover [basis.t0(),
  // basis.tf()]. Throws std::invalid_argument otherwise.
  Deformation(std::shared_ptr<const Team> team, std::shared_ptr<const Path> path,
              BSplineBasis basis);

  const Team& team() const { return *team_; }
  const Path& path() const { return *path_; }
  std::shared_ptr<const Path> path_ptr() const { return path_; }
  std::shared_ptr<const Team> team_ptr() const { return team_; }
  const BSplineBasis& basis() const { return basis_; }
  double t0() const { return basis_.t0(); }
  double tf() const { return basis_.tf(); }

  int num_parameters() const { return num_parameters_; }
  // Offset of the n control points of alpha of boundary leader B[slot].
  int alpha_offset(int slot) const { return slot * basis_.num_control_points(); }
  // Index of control point c of beta between follower `agent_index` and its
  // leader in position `leader_slot` of Agent::leaders.
  int beta_index(int agent_index, int leader_slot, int c) const {
    return beta_group(agent_index, c) + leader_slot;
  }
  // Offset of the |N_i| weights of follower `agent_index` at control point c.
  int beta_group(int agent_index, int c) const {
    return beta_offsets_.at(agent_index) +
           c * static_cast<int>(team_->agent(agent_index).leaders.size());
  }

  // The reference deformation: alpha = clamp(1, alpha_min, alpha_max) and
  // beta = the team's reference weights, constant in time. With alpha = 1
  // the team translates rigidly along d(t).
  Eigen::VectorXd ReferenceParameters() const;

  // Desired positions and derivatives at t: out[m] is 3 x N, column = agent
  // index, m = 0..max_order (<= 4); metres, m/s, m/s^2, m/s^3, m/s^4.
  // Throws std::invalid_argument for a parameter vector of the wrong size
  // and std::out_of_range for t outside [t0, tf].
  void Evaluate(const Eigen::VectorXd& params, double t, int max_order,
                std::vector<Eigen::Matrix3Xd>* out) const;

  // d^order p / dt^order at every time: out is (T, 3N), see RowMatrixXd.
  void Sample(const Eigen::VectorXd& params, const Eigen::VectorXd& times, int order,
              Eigen::Ref<RowMatrixXd> out) const;

  // Weight values at t (derivative `order`): alphas of B in slot order,
  // betas of each follower in Team::followers() order and leader-slot order.
  Eigen::VectorXd Alphas(const Eigen::VectorXd& params, double t, int order = 0) const;
  std::vector<Eigen::VectorXd> Betas(const Eigen::VectorXd& params, double t,
                                     int order = 0) const;

  // Jacobian of d^order p / dt^order at t with respect to the parameters:
  // sparse (3N) x num_parameters(), row 3 * index + axis.
  Eigen::SparseMatrix<double> Jacobian(const Eigen::VectorXd& params, double t,
                                       int order = 0) const;

  // Largest violation of the control-point constraints (bounds, sum of each
  // follower's weights = 1); 0 when feasible. Holds at every t.
  double MaxConstraintViolation(const Eigen::VectorXd& params) const;

  // Puts `params` back inside the constraints: alphas clipped to their
  // bounds; each follower's weights at each control point projected onto its
  // capped simplex (exact), or, with exact = false, each weight clipped to
  // its bounds (which does not restore sum = 1; the paper baseline's clamp).
  void ProjectToConstraints(Eigen::VectorXd* params, bool exact = true) const;

 private:
  void CheckParams(const Eigen::VectorXd& params) const;

  std::shared_ptr<const Team> team_;
  std::shared_ptr<const Path> path_;
  BSplineBasis basis_;
  std::vector<int> beta_offsets_;  // by agent index; -1 for primary leaders
  int num_parameters_ = 0;
};

}  // namespace dcdc
