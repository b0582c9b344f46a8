#include "fit_costs.hpp"

#include <algorithm>
#include <cmath>

#include "fit_coordinates.hpp"

namespace dcdc::internal {

void GroupShape::Map(const double* u, double* w, double* jacobian) const {
  if (alpha) {
    w[0] = std::clamp(u[0], lo, hi);
    if (jacobian != nullptr) jacobian[0] = 1.0;
  } else {
    GroupFromS(u, m, lo, hi, w, jacobian);
  }
}

namespace {

// Zeroes the Jacobian columns (rows x cols, row-major) of held coordinates.
void ZeroHeld(const ActiveSet* active, int offset, const double* values, int rows, int cols,
              double* jacobian) {
  if (active == nullptr || !active->enabled) return;
  for (int c = 0; c < cols; ++c) {
    if (!active->Held(offset + c, values[c])) continue;
    for (int q = 0; q < rows; ++q) jacobian[q * cols + c] = 0.0;
  }
}

}  // namespace

AxesMap::AxesMap(Eigen::Vector3d target, std::array<bool, 3> axes) : target_(target) {
  for (int a = 0; a < 3; ++a) if (axes[a]) axes_.push_back(a);
}

void AxesMap::Apply(const Eigen::Vector3d& o, double* residuals, double* gradient) const {
  for (size_t q = 0; q < axes_.size(); ++q) {
    residuals[q] = o[axes_[q]] - target_[axes_[q]];
    for (int a = 0; a < 3; ++a) gradient[3 * q + a] = a == axes_[q] ? 1.0 : 0.0;
  }
}

void ClearanceMap::Apply(const Eigen::Vector3d& o, double* residuals, double* gradient) const {
  double gate = 1.0;
  if (term_.gate_ramp_m > 0) {
    const double across = std::abs(term_.gate_normal.dot(o) - term_.gate_offset_m);
    gate = std::clamp((term_.gate_half_m + term_.gate_ramp_m - across) / term_.gate_ramp_m, 0.0, 1.0);
  }
  Eigen::Vector3d direction = Eigen::Vector3d::Zero();
  const double clearance = gate > 0 ? (term_.inside ? InsideAnyClearance(term_.pieces, o, &direction)
                                                    : OutsideClearance(term_.pieces, o, &direction))
                                    : term_.margin_m;
  const double short_by = term_.margin_m - clearance;
  residuals[0] = short_by > 0 ? gate * short_by : 0.0;
  for (int a = 0; a < 3; ++a) gradient[a] = short_by > 0 ? -gate * direction[a] : 0.0;
}

FunctionalCost::FunctionalCost(const Team& team, std::shared_ptr<const Support> support,
                               int num_control_points, int first, Eigen::VectorXd basis,
                               Eigen::Vector3d d, std::shared_ptr<const OutputMap> map,
                               double scale, std::vector<int> offsets, const ActiveSet* active)
    : team_(team), support_(std::move(support)), n_(num_control_points), first_(first),
      basis_(std::move(basis)), d_(d), map_(std::move(map)), scale_(scale),
      offsets_(std::move(offsets)), active_(active) {
  set_num_residuals(map_->rows());
  for (const SupportEntry& e : support_->entries()) {
    if (e.kind == SupportEntry::kCore || e.fixed) continue;
    mutable_parameter_block_sizes()->push_back(n_ * Shape(e).tangent());
  }
}

GroupShape FunctionalCost::Shape(const SupportEntry& e) const {
  GroupShape shape;
  if (e.kind == SupportEntry::kBoundary) {
    shape.alpha = true;
    shape.lo = team_.alpha_min();
    shape.hi = team_.alpha_max();
  } else {
    const Agent& a = team_.agent(e.agent);
    shape.m = static_cast<int>(a.leaders.size());
    shape.lo = a.beta_min;
    shape.hi = a.beta_max;
  }
  return shape;
}

bool FunctionalCost::Evaluate(double const* const* parameters, double* residuals,
                              double** jacobians) const {
  // Scratch per thread (resizing to the same size allocates nothing).
  thread_local Slice slice;
  thread_local std::vector<double> map_jacobians;  // dW/du per (entry, r), flat
  thread_local std::vector<int> map_offsets;
  Resize(*support_, &slice);
  const auto& entries = support_->entries();
  const int per_weight = static_cast<int>(basis_.size());
  map_offsets.assign(entries.size(), 0);
  size_t total = 0;
  for (size_t k = 0; k < entries.size(); ++k) {
    map_offsets[k] = static_cast<int>(total);
    const SupportEntry& e = entries[k];
    if (e.kind != SupportEntry::kCore && !e.fixed) {
      const GroupShape shape = Shape(e);
      total += per_weight * shape.m * shape.tangent();
    }
  }
  if (map_jacobians.size() < total) map_jacobians.resize(total);
  thread_local std::vector<double> w;  // one weight group
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    if (e.kind == SupportEntry::kCore) continue;
    const GroupShape shape = Shape(e);
    const int t = shape.tangent();
    if (e.kind == SupportEntry::kBoundary) {
      double alpha = 0.0;
      for (int r = 0; r < per_weight; ++r) {
        double value = shape.lo;
        if (!e.fixed) {
          shape.Map(parameters[e.first_block] + (first_ + r), &value,
                    map_jacobians.data() + map_offsets[k] + r);
        }
        alpha += basis_[r] * value;
      }
      slice.alpha[k] = alpha;
    } else {
      const int m = shape.m;
      auto beta = slice.beta.segment(e.beta_offset, m);
      if (e.fixed) {
        beta.setConstant(FixedGroupValue(m, shape.lo, shape.hi));
        continue;
      }
      beta.setZero();
      if (static_cast<int>(w.size()) < m) w.resize(m);
      for (int r = 0; r < per_weight; ++r) {
        shape.Map(parameters[e.first_block] + (first_ + r) * t, w.data(),
                  map_jacobians.data() + map_offsets[k] + r * m * t);
        beta += basis_[r] * Eigen::Map<const Eigen::VectorXd>(w.data(), m);
      }
    }
  }
  Forward(*support_, team_, d_, &slice);
  const int rows = map_->rows();
  thread_local std::vector<double> gradient;  // rows x 3: d residual / d output
  gradient.resize(3 * rows);
  map_->Apply(slice.output, residuals, gradient.data());
  for (int q = 0; q < rows; ++q) residuals[q] *= scale_;
  if (jacobians == nullptr) return true;
  Backward(*support_, &slice);
  thread_local std::vector<double> along;  // g . p of each leader of one follower
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    if (e.kind == SupportEntry::kCore || e.fixed) continue;
    double* jac = jacobians[e.first_block];
    if (jac == nullptr) continue;
    const GroupShape shape = Shape(e);
    const int t = shape.tangent();
    const int cols = n_ * t;
    std::fill(jac, jac + rows * cols, 0.0);
    const double lambda = scale_ * slice.adjoint[k];
    for (int r = 0; r < per_weight; ++r) {
      const double factor = lambda * basis_[r];
      const int col0 = (first_ + r) * t;
      if (e.kind == SupportEntry::kBoundary) {
        const double dalpha = map_jacobians[map_offsets[k] + r];
        const Eigen::Vector3d& a = team_.agent(e.agent).reference;
        for (int q = 0; q < rows; ++q) {
          const Eigen::Map<const Eigen::Vector3d> g(gradient.data() + 3 * q);
          jac[q * cols + col0] = factor * dalpha * g.dot(a);
        }
      } else {
        // d r / d s = factor * g . (leader positions) * dW/ds.
        const int m = static_cast<int>(e.leader_locals.size());
        const double* dw = map_jacobians.data() + map_offsets[k] + r * m * t;
        if (static_cast<int>(along.size()) < m) along.resize(m);
        for (int q = 0; q < rows; ++q) {
          const Eigen::Map<const Eigen::Vector3d> g(gradient.data() + 3 * q);
          for (int j = 0; j < m; ++j) along[j] = g.dot(slice.p.col(e.leader_locals[j]));
          for (int c = 0; c < t; ++c) {
            double sum = 0.0;
            for (int j = 0; j < m; ++j) sum += along[j] * dw[j * t + c];
            jac[q * cols + col0 + c] = factor * sum;
          }
        }
      }
    }
    ZeroHeld(active_, offsets_[e.first_block], parameters[e.first_block], rows, cols, jac);
  }
  return true;
}

WeightOperatorCost::WeightOperatorCost(GroupShape shape, Eigen::MatrixXd d, Eigen::MatrixXd offset,
                                       int offset_index, const ActiveSet* active)
    : shape_(shape), d_(std::move(d)), offset_(std::move(offset)), offset_index_(offset_index),
      active_(active) {
  set_num_residuals(static_cast<int>(d_.rows()) * shape_.m);
  mutable_parameter_block_sizes()->push_back(static_cast<int>(d_.cols()) * shape_.tangent());
}

bool WeightOperatorCost::Evaluate(double const* const* parameters, double* residuals,
                                  double** jacobians) const {
  const int m = shape_.m, t = shape_.tangent();
  const int rows = static_cast<int>(d_.rows()), n = static_cast<int>(d_.cols());
  const bool want = jacobians != nullptr && jacobians[0] != nullptr;
  Eigen::MatrixXd w(n, m);                       // W_cj
  std::vector<double> dw(static_cast<size_t>(n) * m * t);  // dW_cj / ds_ck
  std::vector<double> row(m);
  for (int c = 0; c < n; ++c) {
    shape_.Map(parameters[0] + c * t, row.data(), want ? &dw[static_cast<size_t>(c) * m * t] : nullptr);
    for (int j = 0; j < m; ++j) w(c, j) = row[j];
  }
  const Eigen::MatrixXd r = d_ * w - offset_;  // rows x m
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < m; ++j) residuals[i * m + j] = r(i, j);
  }
  if (!want) return true;
  double* jac = jacobians[0];
  const int cols = n * t;
  std::fill(jac, jac + rows * m * cols, 0.0);
  for (int i = 0; i < rows; ++i) {
    for (int c = 0; c < n; ++c) {
      if (d_(i, c) == 0.0) continue;
      for (int j = 0; j < m; ++j) {
        for (int k = 0; k < t; ++k) {
          jac[(i * m + j) * cols + c * t + k] = d_(i, c) * dw[(static_cast<size_t>(c) * m + j) * t + k];
        }
      }
    }
  }
  ZeroHeld(active_, offset_index_, parameters[0], rows * m, cols, jac);
  return true;
}

}  // namespace dcdc::internal
