#include "fit_costs.hpp"

#include <algorithm>
#include <cmath>

#include "binomial.hpp"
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

GroupShape ShapeOf(const Team& team, const SupportEntry& e) {
  GroupShape shape;
  if (e.kind == SupportEntry::kBoundary) {
    shape.alpha = true;
    shape.lo = team.alpha_min();
    shape.hi = team.alpha_max();
  } else {
    const Agent& a = team.agent(e.agent);
    shape.m = static_cast<int>(a.leaders.size());
    shape.lo = a.beta_min;
    shape.hi = a.beta_max;
  }
  return shape;
}

namespace {

constexpr double kHalfPi = 1.5707963267948966;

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
    mutable_parameter_block_sizes()->push_back(n_ * ShapeOf(team_, e).tangent());
  }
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
      const GroupShape shape = ShapeOf(team_, e);
      total += per_weight * shape.m * shape.tangent();
    }
  }
  if (map_jacobians.size() < total) map_jacobians.resize(total);
  thread_local std::vector<double> w;  // one weight group
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    if (e.kind == SupportEntry::kCore) continue;
    const GroupShape shape = ShapeOf(team_, e);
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
    const GroupShape shape = ShapeOf(team_, e);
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

FeasibilityCost::FeasibilityCost(const Team& team, std::shared_ptr<const Support> support,
                                 int num_control_points, int first, Eigen::MatrixXd basis,
                                 Eigen::Matrix3d path, const FeasibilityTerm& term, double scale,
                                 std::vector<int> offsets, const ActiveSet* active)
    : team_(team), support_(std::move(support)), n_(num_control_points), first_(first),
      basis_(std::move(basis)), path_(path), term_(term), scale_(scale),
      offsets_(std::move(offsets)), active_(active) {
  set_num_residuals(3);
  for (const SupportEntry& e : support_->entries()) {
    if (e.kind == SupportEntry::kCore || e.fixed) continue;
    mutable_parameter_block_sizes()->push_back(n_ * ShapeOf(team_, e).tangent());
  }
}

void FeasibilityCost::Hinges(const FeasibilityTerm& term, const Eigen::Vector3d& v,
                             const Eigen::Vector3d& a, double* residuals, double* gradient) {
  const Eigen::Vector3d speed_abs = v.cwiseAbs();
  Eigen::Vector3d f = a + (term.drag_linear.cwiseProduct(v) +
                           term.drag_quadratic.cwiseProduct(speed_abs).cwiseProduct(v)) / term.mass_kg;
  f.z() += term.gravity_mps2;
  // df/dv is diagonal: (D1 + 2 D2 |v|) / m per axis; df/da = I.
  const Eigen::Vector3d df_dv = (term.drag_linear + 2.0 * term.drag_quadratic.cwiseProduct(speed_abs)) /
                                term.mass_kg;
  Eigen::Map<Eigen::Matrix<double, 3, 6, Eigen::RowMajor>> g(gradient);
  g.setZero();
  Eigen::Vector3d dr_df[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  residuals[0] = residuals[1] = residuals[2] = 0.0;
  if (term.tilt_max_rad < kHalfPi) {
    const double tan_max = std::tan(term.tilt_max_rad);
    const double horizontal = std::hypot(f.x(), f.y());
    const double excess = horizontal - tan_max * f.z();
    if (excess > 0) {
      residuals[0] = excess;
      if (horizontal > 0) dr_df[0].head<2>() = f.head<2>() / horizontal;
      dr_df[0].z() = -tan_max;
    }
  }
  if (term.thrust_max_n > 0 && std::isfinite(term.thrust_max_n)) {
    const double norm = f.norm();
    const double excess = norm - term.thrust_max_n / term.mass_kg;
    if (excess > 0) {
      residuals[1] = excess;
      dr_df[1] = f / norm;
    }
  }
  for (int q = 0; q < 2; ++q) {
    g.block<1, 3>(q, 0) = dr_df[q].cwiseProduct(df_dv).transpose();
    g.block<1, 3>(q, 3) = dr_df[q].transpose();
  }
  if (term.speed_max_mps > 0 && std::isfinite(term.speed_max_mps)) {
    const double norm = v.norm();
    const double excess = norm - term.speed_max_mps;
    if (excess > 0) {
      residuals[2] = excess;
      g.block<1, 3>(2, 0) = (v / norm).transpose();
    }
  }
}

bool FeasibilityCost::Evaluate(double const* const* parameters, double* residuals,
                               double** jacobians) const {
  // Forward mode over the support: p[k] holds p^(m) of entry k in column m
  // (m = 0..2), dp[3 k + m] its Jacobian (3 x L) in the local coordinates:
  // block b's control point first + r, coordinate c at column col0[b] + r t + c.
  const auto& entries = support_->entries();
  const int deg1 = static_cast<int>(basis_.cols());
  const bool want = jacobians != nullptr;
  thread_local std::vector<int> col0;
  thread_local std::vector<Eigen::Matrix3d> p;
  thread_local std::vector<Eigen::Matrix<double, 3, Eigen::Dynamic>> dp;
  thread_local std::vector<double> w, dw;  // one group: W_r (m) and dW_r/du (m x t), per r
  col0.assign(entries.size(), -1);
  int columns = 0;
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    if (e.kind == SupportEntry::kCore || e.fixed) continue;
    col0[k] = columns;
    columns += deg1 * ShapeOf(team_, e).tangent();
  }
  p.resize(entries.size());
  if (want && dp.size() < 3 * entries.size()) dp.resize(3 * entries.size());
  int out = -1;
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    if (e.output_weight != 0.0) out = static_cast<int>(k);
    if (want) {
      for (int m = 0; m < 3; ++m) dp[3 * k + m].setZero(3, columns);
    }
    if (e.kind == SupportEntry::kCore) {
      p[k] = path_;
      continue;
    }
    const GroupShape shape = ShapeOf(team_, e);
    const int t = shape.tangent();
    if (e.kind == SupportEntry::kBoundary) {
      const Eigen::Vector3d& a = team_.agent(e.agent).reference;
      Eigen::Vector3d alpha = Eigen::Vector3d::Zero();  // alpha^(m), m = 0..2
      for (int r = 0; r < deg1; ++r) {
        double value = shape.lo, slope = 0.0;
        if (!e.fixed) shape.Map(parameters[e.first_block] + (first_ + r), &value, &slope);
        alpha += basis_.col(r) * value;
        if (want && !e.fixed) {
          for (int m = 0; m < 3; ++m) dp[3 * k + m].col(col0[k] + r) = basis_(m, r) * slope * a;
        }
      }
      for (int m = 0; m < 3; ++m) p[k].col(m) = alpha[m] * a + path_.col(m);
      continue;
    }
    const int count = shape.m;
    w.resize(static_cast<size_t>(deg1) * count);
    dw.resize(static_cast<size_t>(deg1) * count * t);
    for (int r = 0; r < deg1; ++r) {
      if (e.fixed) {
        std::fill(w.begin() + r * count, w.begin() + (r + 1) * count,
                  FixedGroupValue(count, shape.lo, shape.hi));
      } else {
        shape.Map(parameters[e.first_block] + (first_ + r) * t, &w[r * count], &dw[r * count * t]);
      }
    }
    p[k].setZero();
    for (int j = 0; j < count; ++j) {
      const int leader = e.leader_locals[j];
      Eigen::Vector3d beta = Eigen::Vector3d::Zero();  // beta_j^(l), l = 0..2
      for (int r = 0; r < deg1; ++r) beta += basis_.col(r) * w[r * count + j];
      for (int m = 0; m < 3; ++m) {
        for (int l = 0; l <= m; ++l) {
          const double c = kBinomial[m][l];
          p[k].col(m) += c * beta[l] * p[leader].col(m - l);
          if (!want) continue;
          dp[3 * k + m] += (c * beta[l]) * dp[3 * leader + m - l];
          if (e.fixed) continue;
          for (int r = 0; r < deg1; ++r) {
            for (int q = 0; q < t; ++q) {
              const double slope = c * basis_(l, r) * dw[(r * count + j) * t + q];
              if (slope != 0.0) dp[3 * k + m].col(col0[k] + r * t + q) += slope * p[leader].col(m - l);
            }
          }
        }
      }
    }
  }
  double gradient[18];
  Hinges(term_, p[out].col(1), p[out].col(2), residuals, gradient);
  for (int q = 0; q < 3; ++q) residuals[q] *= scale_;
  if (!want) return true;
  const Eigen::Map<const Eigen::Matrix<double, 3, 6, Eigen::RowMajor>> g(gradient);
  const Eigen::Matrix<double, 3, Eigen::Dynamic> local =
      scale_ * (g.leftCols<3>() * dp[3 * out + 1] + g.rightCols<3>() * dp[3 * out + 2]);
  for (size_t k = 0; k < entries.size(); ++k) {
    const SupportEntry& e = entries[k];
    if (e.kind == SupportEntry::kCore || e.fixed) continue;
    double* jac = jacobians[e.first_block];
    if (jac == nullptr) continue;
    const int t = ShapeOf(team_, e).tangent();
    const int cols = n_ * t;
    std::fill(jac, jac + 3 * cols, 0.0);
    for (int q = 0; q < 3; ++q) {
      for (int c = 0; c < deg1 * t; ++c) jac[q * cols + first_ * t + c] = local(q, col0[k] + c);
    }
    ZeroHeld(active_, offsets_[e.first_block], parameters[e.first_block], 3, cols, jac);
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
