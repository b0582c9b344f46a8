// One pair's bounds in the bounds certificate: affine arithmetic over the
// admissible weights of the pair and its ancestors (see dcdc/safety.hpp).
#include "bounds_pair.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "dcdc/simplex.hpp"

namespace dcdc {
namespace bounds_internal {

void Scratch::Prepare(int agents, int vars, int largest_group) {
  if (static_cast<int>(forms.size()) < agents) forms.resize(agents);
  for (int a = 0; a < agents; ++a) {
    if (forms[a].C.cols() != vars) forms[a].C.resize(3, vars);
    if (forms[a].R.cols() != agents) forms[a].R.resize(3, agents);
  }
  if (diff.C.cols() != vars) diff.C.resize(3, vars);
  if (diff.R.cols() != agents) diff.R.resize(3, agents);
  if (slope.cols() != vars) slope.resize(3, vars);
  mid.resize(vars);
  point.resize(vars);
  cost.resize(std::max(largest_group, 1));
  order.resize(std::max(largest_group, 1));
  points.resize(agents);
  dpoints.resize(agents);
}

PairProblem::PairProblem(const Team& team, const Variables& vars, int i, int h) {
  std::vector<char> needed(team.size(), 0);
  std::vector<int> stack = {i, h};
  while (!stack.empty()) {
    const int a = stack.back();
    stack.pop_back();
    if (needed[a]) continue;
    needed[a] = 1;
    for (int l : team.agent(a).leaders) stack.push_back(l);
  }
  // Boundary leaders, the core, then followers in layer order, so that
  // every leader's slot precedes its followers'.
  std::vector<int> order;
  for (int b : team.boundary()) order.push_back(b);
  order.push_back(team.core());
  for (int f : team.followers()) order.push_back(f);
  std::vector<int> slot(team.size(), -1);
  for (int a : order) {
    if (!needed[a]) continue;
    LocalAgent local;
    local.index = a;
    const Agent& agent = team.agent(a);
    if (a == team.core()) {
      local.kind = LocalAgent::kCore;
    } else if (agent.leaders.empty()) {
      local.kind = LocalAgent::kBoundary;
      local.reference = agent.reference;
      if (vars.alpha_var[a] >= 0) local.alpha_var = AddVariable(vars, vars.alpha_var[a]);
    } else {
      local.kind = LocalAgent::kFollower;
      for (int l : agent.leaders) local.leaders.push_back(slot[l]);
      local.first_var = num_vars();
      for (size_t s = 0; s + 1 < agent.leaders.size(); ++s) {
        AddVariable(vars, vars.follower_first[a] + static_cast<int>(s));
      }
      local.beta_lo = agent.beta_min;
      local.beta_hi = agent.beta_max;
    }
    slot[a] = static_cast<int>(agents_.size());
    agents_.push_back(std::move(local));
  }
  slot_i_ = slot[i];
  slot_h_ = slot[h];
  constexpr double kHuge = std::numeric_limits<double>::max();
  for (const LocalAgent& a : agents_) {
    if (a.kind == LocalAgent::kFollower) {
      groups_.push_back({a.first_var, static_cast<int>(a.leaders.size()) - 1, 1.0 - a.beta_hi,
                         1.0 - a.beta_lo});
    } else if (a.alpha_var >= 0) {
      groups_.push_back({a.alpha_var, 1, -kHuge, kHuge});
    }
  }
  for (const Group& g : groups_) largest_group_ = std::max(largest_group_, g.count);
}

int PairProblem::AddVariable(const Variables& vars, int global) {
  global_.push_back(global);
  lo_.push_back(vars.lo[global]);
  hi_.push_back(vars.hi[global]);
  return static_cast<int>(global_.size()) - 1;
}

bool PairProblem::Tighten(double* lo, double* hi) const {
  for (const LocalAgent& a : agents_) {
    if (a.kind != LocalAgent::kFollower) continue;
    const int m = static_cast<int>(a.leaders.size()) - 1;
    double sum_lo = 0.0, sum_hi = 0.0;
    for (int s = 0; s < m; ++s) {
      sum_lo += lo[a.first_var + s];
      sum_hi += hi[a.first_var + s];
    }
    constexpr double slack = 1e-12;
    if (1.0 - sum_hi > a.beta_hi + slack || 1.0 - sum_lo < a.beta_lo - slack) return false;
    for (int s = 0; s < m; ++s) {
      const int v = a.first_var + s;
      const double l = std::max(lo[v], 1.0 - a.beta_hi - (sum_hi - hi[v]));
      const double u = std::min(hi[v], 1.0 - a.beta_lo - (sum_lo - lo[v]));
      if (l > u + slack) return false;
      lo[v] = std::min(l, u);
      hi[v] = std::max(l, u);
    }
  }
  return true;
}

double PairProblem::LowerBound(const double* lo, const double* hi, double prune_at, int* split,
                               double* toward, Scratch& sc) const {
  const int k = num_vars();
  sc.Prepare(static_cast<int>(agents_.size()), k, largest_group_);
  Affine& diff = sc.diff;
  for (size_t s = 0; s < agents_.size(); ++s) {
    const LocalAgent& a = agents_[s];
    Affine& f = sc.forms[s];
    f.C.setZero();
    f.R.setZero();
    if (a.kind == LocalAgent::kCore) {
      f.c0.setZero();
    } else if (a.kind == LocalAgent::kBoundary) {
      if (a.alpha_var < 0) {
        f.c0 = a.reference;
      } else {
        const double mid = 0.5 * (lo[a.alpha_var] + hi[a.alpha_var]);
        const double half = 0.5 * (hi[a.alpha_var] - lo[a.alpha_var]);
        f.c0 = mid * a.reference;
        f.C.col(a.alpha_var) = half * a.reference;
      }
    } else {
      // r = r_last + sum_s x_s (r_s - r_last), x_s = mid + half e_v.
      const Affine& last = sc.forms[a.leaders.back()];
      f.c0 = last.c0;
      f.C = last.C;
      f.R = last.R;
      Eigen::Vector3d own = Eigen::Vector3d::Zero();  // this agent's second-order terms
      for (size_t l = 0; l + 1 < a.leaders.size(); ++l) {
        const Affine& lead = sc.forms[a.leaders[l]];
        const int v = a.first_var + static_cast<int>(l);
        const double mid = 0.5 * (lo[v] + hi[v]), half = 0.5 * (hi[v] - lo[v]);
        diff.c0 = lead.c0 - last.c0;
        diff.C = lead.C - last.C;
        diff.R = lead.R - last.R;
        // half e_v times the difference's own e_v term: e_v^2 lies in [0, 1].
        f.c0 += mid * diff.c0 + 0.5 * half * diff.C.col(v);
        f.C += mid * diff.C;
        f.R += mid * diff.R;
        f.C.col(v) += half * diff.c0;
        const Eigen::Vector3d others = diff.C.cwiseAbs().rowwise().sum() - diff.C.col(v).cwiseAbs();
        own += half * (others + diff.R.cwiseAbs().rowwise().sum() + 0.5 * diff.C.col(v).cwiseAbs());
      }
      f.R.col(s) = own;
    }
  }
  const Affine& fi = sc.forms[slot_i_];
  const Affine& fh = sc.forms[slot_h_];
  diff.c0 = fi.c0 - fh.c0;
  diff.C = fi.C - fh.C;
  const Eigen::Vector3d rad = (fi.R - fh.R).cwiseAbs().rowwise().sum();
  // Per-variable slopes in x units; the linear part of D is
  // c0 + sum_v slope_v (x_v - mid_v).
  for (int v = 0; v < k; ++v) {
    const double half = 0.5 * (hi[v] - lo[v]);
    sc.slope.col(v) = half > 0 ? Eigen::Vector3d(diff.C.col(v) / half) : Eigen::Vector3d::Zero();
    sc.mid[v] = 0.5 * (lo[v] + hi[v]);
  }
  double bound = -std::numeric_limits<double>::infinity();
  auto keep = [&](double value) {
    if (value > bound) {
      bound = value;
      std::copy(sc.point.begin(), sc.point.end(), toward);
    }
  };
  bool live[3];
  for (int q = 0; q < 3; ++q) {
    live[q] = diff.c0[q] != 0.0 || rad[q] != 0.0 || diff.C.row(q).cwiseAbs().sum() != 0.0;
    if (!live[q]) continue;
    for (double side : {1.0, -1.0}) {
      keep(LinearMin(Eigen::Vector3d::Unit(q), side, lo, hi, sc.point.data(), sc) - rad[q]);
    }
  }
  if (!live[0] && !live[1] && !live[2]) std::copy(sc.mid.begin(), sc.mid.end(), toward);
  // Where two axes bind together (|D_q| = |D_r| at the minimum) the bound
  // per axis loses a first-order term. For any u with |u|_1 = 1,
  // max_q |D_q| >= |u . D|, and on u = (lambda, +-(1 - lambda)) over axes
  // (q, r) the bound is concave in lambda.
  if (bound < prune_at) {
    for (int q = 0; q < 3; ++q) {
      for (int r = q + 1; r < 3; ++r) {
        if (!live[q] || !live[r]) continue;
        for (double sign : {1.0, -1.0}) {
          for (double side : {1.0, -1.0}) {
            keep(TwoAxisBound(q, r, sign, side, rad, lo, hi, sc.point.data(), sc));
          }
        }
      }
    }
  }
  bound = std::max(bound, 0.0);
  // Split where the enclosure is widest on the axes that can still bind.
  double best = -1.0;
  *split = 0;
  for (int v = 0; v < k; ++v) {
    double score = 1e-12 * (hi[v] - lo[v]);
    for (int q = 0; q < 3; ++q) score += std::abs(diff.C(q, v));
    if (hi[v] > lo[v] && score > best) {
      best = score;
      *split = v;
    }
  }
  return bound;
}

double PairProblem::TwoAxisBound(int q, int r, double sign, double side, const Eigen::Vector3d& rad,
                                 const double* lo, const double* hi, double* x, Scratch& sc) const {
  // phi(lambda) = min over the admissible box of side u . D, minus u . rad:
  // a minimum of functions linear in lambda, so concave and piecewise
  // linear, with its kinks where a variable's cost changes sign or two
  // variables of one follower swap places in the greedy order. Its maximum
  // is at one of those breakpoints, and phi is unimodal over them: a binary
  // search finds it in O(log) evaluations. (Any lambda gives a valid bound.)
  auto cost_at = [&](int v, double* a, double* b) {  // cost_v(lambda) = a + lambda b
    *a = sign * sc.slope(r, v);
    *b = sc.slope(q, v) - sign * sc.slope(r, v);
  };
  std::vector<double>& breaks = sc.lambdas;
  breaks.assign({0.0, 1.0});
  auto add = [&](double num, double den) {
    if (den == 0.0) return;
    const double lambda = num / den;
    if (lambda > 0.0 && lambda < 1.0) breaks.push_back(lambda);
  };
  for (const Group& g : groups_) {
    for (int s = 0; s < g.count; ++s) {
      double a, b;
      cost_at(g.first + s, &a, &b);
      add(-a, b);
      for (int t = s + 1; t < g.count; ++t) {
        double a2, b2;
        cost_at(g.first + t, &a2, &b2);
        add(a2 - a, b - b2);
      }
    }
  }
  std::sort(breaks.begin(), breaks.end());
  breaks.erase(std::unique(breaks.begin(), breaks.end()), breaks.end());
  std::vector<double>& values = sc.values;
  values.assign(breaks.size(), std::numeric_limits<double>::quiet_NaN());
  auto phi = [&](size_t j) {
    if (std::isnan(values[j])) {
      const double lambda = breaks[j];
      Eigen::Vector3d u = Eigen::Vector3d::Zero();
      u[q] = lambda;
      u[r] = sign * (1.0 - lambda);
      values[j] = LinearMin(u, side, lo, hi, x, sc) - (lambda * rad[q] + (1.0 - lambda) * rad[r]);
    }
    return values[j];
  };
  size_t a = 0, b = breaks.size() - 1;
  while (a < b) {
    const size_t m = (a + b) / 2;
    if (phi(m) < phi(m + 1)) {
      a = m + 1;
    } else {
      b = m;
    }
  }
  values[a] = std::numeric_limits<double>::quiet_NaN();
  return phi(a);  // evaluated last, so x holds its minimiser
}

double PairProblem::LinearMin(const Eigen::Vector3d& u, double side, const double* lo, const double* hi,
                              double* x, Scratch& sc) const {
  // min of side * u . (linear part of D) over the admissible part of the
  // box: a follower's free weights move together (their sum is held in
  // [1 - beta_max, 1 - beta_min] by the last weight's bounds), a continuous
  // knapsack solved greedily by slope; an alpha moves alone.
  double value = side * u.dot(sc.diff.c0);
  std::vector<int>& order = sc.order;
  std::vector<double>& cost = sc.cost;
  for (const Group& group : groups_) {
    double sum = 0.0;
    for (int s = 0; s < group.count; ++s) {
      const int v = group.first + s;
      cost[s] = side * u.dot(sc.slope.col(v));
      value -= cost[s] * sc.mid[v];
      x[v] = lo[v];
      sum += lo[v];
      order[s] = s;
    }
    if (group.count > 1) {
      std::sort(order.begin(), order.begin() + group.count, [&](int a, int b) { return cost[a] < cost[b]; });
    }
    for (int t = 0; t < group.count; ++t) {
      const int s = order[t], v = group.first + s;
      const double room = hi[v] - lo[v];
      double add = 0.0;
      if (cost[s] < 0) {
        add = std::clamp(group.sum_max - sum, 0.0, room);
      } else if (sum < group.sum_min) {
        add = std::clamp(group.sum_min - sum, 0.0, room);
      }
      x[v] += add;
      sum += add;
      value += cost[s] * x[v];
    }
  }
  return value;
}

double PairProblem::Distance(double* x, Scratch& sc) const {
  sc.Prepare(static_cast<int>(agents_.size()), num_vars(), largest_group_);
  for (size_t s = 0; s < agents_.size(); ++s) {
    const LocalAgent& a = agents_[s];
    if (a.kind == LocalAgent::kCore) {
      sc.points[s].setZero();
    } else if (a.kind == LocalAgent::kBoundary) {
      sc.points[s] = (a.alpha_var < 0 ? 1.0 : x[a.alpha_var]) * a.reference;
    } else {
      const int m = static_cast<int>(a.leaders.size());
      Eigen::VectorXd w(m);
      double sum = 0.0;
      for (int j = 0; j + 1 < m; ++j) sum += (w[j] = x[a.first_var + j]);
      w[m - 1] = 1.0 - sum;
      if (w.minCoeff() < a.beta_lo || w.maxCoeff() > a.beta_hi) {
        w = ProjectToCappedSimplex(w, a.beta_lo, a.beta_hi);
        for (int j = 0; j + 1 < m; ++j) x[a.first_var + j] = w[j];
      }
      sc.points[s].setZero();
      for (int j = 0; j < m; ++j) sc.points[s] += w[j] * sc.points[a.leaders[j]];
    }
  }
  return (sc.points[slot_i_] - sc.points[slot_h_]).lpNorm<Eigen::Infinity>();
}

double PairProblem::LocalSearch(double* x, Scratch& sc) const {
  // Along one weight, moving against the follower's last weight, D is
  // affine (every r is multi-affine), so each line search is exact: first
  // on |D|^2, then on max_q |D_q|. It finds the zero set of D when two
  // hulls overlap, which box centres almost never hit.
  double best = Distance(x, sc);
  for (int sweep = 0; sweep < 4 && best > 0.0; ++sweep) {
    const bool chebyshev = sweep >= 2;
    for (int v = 0; v < num_vars(); ++v) {
      double t_lo = lo_[v] - x[v], t_hi = hi_[v] - x[v];
      const Eigen::Vector3d g = Gradient(v, x, &t_lo, &t_hi, sc);
      if (!(t_hi > t_lo) || g.squaredNorm() == 0.0) continue;
      const Eigen::Vector3d d = sc.points[slot_i_] - sc.points[slot_h_];
      double t = 0.0;
      if (!chebyshev) {
        t = std::clamp(-d.dot(g) / g.squaredNorm(), t_lo, t_hi);
      } else {
        auto f = [&](double s) { return (d + s * g).lpNorm<Eigen::Infinity>(); };
        double value = f(0.0);
        auto consider = [&](double s) {
          if (s >= t_lo && s <= t_hi && f(s) < value) {
            value = f(s);
            t = s;
          }
        };
        consider(t_lo);
        consider(t_hi);
        for (int q = 0; q < 3; ++q) {
          if (g[q] != 0.0) consider(-d[q] / g[q]);
          for (int r = q + 1; r < 3; ++r) {
            for (double sign : {1.0, -1.0}) {
              const double den = g[q] - sign * g[r];
              if (den != 0.0) consider((sign * d[r] - d[q]) / den);
            }
          }
        }
      }
      if (t == 0.0) continue;
      const double kept = x[v];
      x[v] += t;
      const double moved = Distance(x, sc);
      if (moved <= best) {
        best = moved;
      } else {
        x[v] = kept;
        Distance(x, sc);
      }
    }
  }
  return best;
}

Eigen::Vector3d PairProblem::Gradient(int v, const double* x, double* t_lo, double* t_hi, Scratch& sc) const {
  // dD/dx_v at x (sc.points must hold the positions at x), and the range of
  // steps along x_v that keep its follower's last weight within bounds.
  for (size_t s = 0; s < agents_.size(); ++s) {
    const LocalAgent& a = agents_[s];
    Eigen::Vector3d& dp = sc.dpoints[s];
    if (a.kind == LocalAgent::kCore) {
      dp.setZero();
    } else if (a.kind == LocalAgent::kBoundary) {
      dp = a.alpha_var == v ? a.reference : Eigen::Vector3d::Zero();
    } else {
      const int m = static_cast<int>(a.leaders.size());
      double sum = 0.0;
      dp.setZero();
      for (int j = 0; j + 1 < m; ++j) {
        sum += x[a.first_var + j];
        dp += x[a.first_var + j] * sc.dpoints[a.leaders[j]];
      }
      dp += (1.0 - sum) * sc.dpoints[a.leaders[m - 1]];
      const int j = v - a.first_var;
      if (j >= 0 && j + 1 < m) {
        dp += sc.points[a.leaders[j]] - sc.points[a.leaders[m - 1]];
        const double pivot = 1.0 - sum;
        *t_lo = std::max(*t_lo, pivot - a.beta_hi);
        *t_hi = std::min(*t_hi, pivot - a.beta_lo);
      }
    }
  }
  return sc.dpoints[slot_i_] - sc.dpoints[slot_h_];
}

}  // namespace bounds_internal
}  // namespace dcdc
