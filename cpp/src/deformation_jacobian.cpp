// Jacobian of the layered forward map with respect to the weight parameters,
// by forward-mode propagation through the layers:
//   dp_i^(m) = sum_j sum_l C(m,l) [ beta_ij^(l) dp_j^(m-l) + dbeta_ij^(l) p_j^(m-l) ],
// with dbeta_ij^(l) / dW_ijc = N_c^(l)(t). Each agent's row set is kept
// sparse: it touches only the control points active at t of its upstream
// weights.
#include <algorithm>

#include "dcdc/deformation.hpp"
#include "binomial.hpp"

namespace dcdc {
namespace {

using internal::kBinomial;

using SparseRows = std::vector<std::pair<int, Eigen::Vector3d>>;  // sorted by parameter

// Dense scratch accumulator over all parameters, reset after each use.
class Accumulator {
 public:
  explicit Accumulator(int size) : value_(size, Eigen::Vector3d::Zero()), used_(size, 0) {}
  void Add(int index, const Eigen::Vector3d& v) {
    if (!used_[index]) {
      used_[index] = 1;
      touched_.push_back(index);
    }
    value_[index] += v;
  }
  SparseRows Take() {
    std::sort(touched_.begin(), touched_.end());
    SparseRows rows;
    rows.reserve(touched_.size());
    for (int index : touched_) {
      rows.emplace_back(index, value_[index]);
      value_[index].setZero();
      used_[index] = 0;
    }
    touched_.clear();
    return rows;
  }

 private:
  std::vector<Eigen::Vector3d> value_;
  std::vector<char> used_;
  std::vector<int> touched_;
};

}  // namespace

Eigen::SparseMatrix<double> Deformation::Jacobian(const Eigen::VectorXd& params, double t,
                                                  int order) const {
  std::vector<Eigen::Matrix3Xd> p;
  Evaluate(params, t, order, &p);
  const int deg = basis_.degree();
  Eigen::MatrixXd local(order + 1, deg + 1);
  const int first = basis_.Evaluate(t, order, local);

  // rows[i][m]: d p_i^(m) / d params.
  std::vector<std::vector<SparseRows>> rows(team_->size(), std::vector<SparseRows>(order + 1));
  const auto& boundary = team_->boundary();
  for (size_t s = 0; s < boundary.size(); ++s) {
    const int i = boundary[s];
    const Eigen::Vector3d& a = team_->agent(i).reference;
    for (int m = 0; m <= order; ++m) {
      for (int c = 0; c <= deg; ++c) {
        rows[i][m].emplace_back(alpha_offset(static_cast<int>(s)) + first + c, local(m, c) * a);
      }
    }
  }
  Accumulator acc(num_parameters_);
  Eigen::VectorXd beta(order + 1);
  for (int i : team_->followers()) {
    const Agent& a = team_->agent(i);
    for (int m = 0; m <= order; ++m) {
      const int count = static_cast<int>(a.leaders.size());
      for (int j = 0; j < count; ++j) {
        const int leader = a.leaders[j];
        beta.noalias() = local * StridedControlPoints(params, beta_index(i, j, first), count, deg + 1);
        for (int l = 0; l <= m; ++l) {
          const double w = kBinomial[m][l] * beta[l];
          for (const auto& [index, v] : rows[leader][m - l]) acc.Add(index, w * v);
          for (int c = 0; c <= deg; ++c) {
            acc.Add(beta_index(i, j, first + c),
                    (kBinomial[m][l] * local(l, c)) * p[m - l].col(leader));
          }
        }
      }
      rows[i][m] = acc.Take();
    }
  }

  std::vector<Eigen::Triplet<double>> triplets;
  for (int i = 0; i < team_->size(); ++i) {
    for (const auto& [index, v] : rows[i][order]) {
      for (int axis = 0; axis < 3; ++axis) {
        if (v[axis] != 0.0) triplets.emplace_back(3 * i + axis, index, v[axis]);
      }
    }
  }
  Eigen::SparseMatrix<double> jac(3 * team_->size(), num_parameters_);
  jac.setFromTriplets(triplets.begin(), triplets.end());
  return jac;
}

}  // namespace dcdc
