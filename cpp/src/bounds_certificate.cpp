// The bounds certificate: branch and bound with affine arithmetic over the
// admissible weights of each candidate pair (see dcdc/safety.hpp).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <queue>
#include <sstream>
#include <unordered_set>

#include "bounds_search.hpp"
#include "dcdc/simplex.hpp"

namespace dcdc {
namespace bounds_internal {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// x = c0 + C eps + [-rad, rad] per axis, eps in [-1, 1]^K.
struct Affine {
  Eigen::Vector3d c0;
  Eigen::Matrix<double, 3, Eigen::Dynamic> C;
  Eigen::Vector3d rad;
};

// One agent of a pair problem: the pair, their ancestors.
struct LocalAgent {
  int index = 0;                 // team index
  enum Kind { kCore, kBoundary, kFollower } kind = kCore;
  Eigen::Vector3d reference;     // a_b (boundary)
  int alpha_var = -1;            // local variable of alpha (independent mode)
  std::vector<int> leaders;      // local agent slots (follower)
  int first_var = 0;             // local variables of its first m - 1 weights
  double beta_lo = 0.0, beta_hi = 1.0;
};

// min / max over the capped simplex of sum_j beta_j v_j: the lower bound
// everywhere, then the rest of the mass to the smallest (largest) values.
double CappedSimplexExtreme(std::vector<double> v, double lo, double hi, bool maximise) {
  std::sort(v.begin(), v.end());
  if (maximise) std::reverse(v.begin(), v.end());
  double mass = 1.0 - lo * static_cast<double>(v.size()), sum = 0.0;
  for (double x : v) {
    const double extra = std::clamp(mass, 0.0, hi - lo);
    sum += (lo + extra) * x;
    mass -= extra;
  }
  return sum;
}

class PairProblem {
 public:
  PairProblem(const Team& team, const Variables& vars, int i, int h) {
    std::vector<char> needed(team.size(), 0);
    std::vector<int> stack = {i, h};
    while (!stack.empty()) {
      const int a = stack.back();
      stack.pop_back();
      if (needed[a]) continue;
      needed[a] = 1;
      for (int l : team.agent(a).leaders) stack.push_back(l);
    }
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
        local.first_var = static_cast<int>(global_.size());
        for (size_t s = 0; s + 1 < agent.leaders.size(); ++s) {
          AddVariable(vars, vars.follower_first[a] + static_cast<int>(s));
        }
        local.beta_lo = agent.beta_min;
        local.beta_hi = agent.beta_max;
      }
      slot[a] = static_cast<int>(agents_.size());
      agents_.push_back(local);
    }
    slot_i_ = slot[i];
    slot_h_ = slot[h];
    const int k = num_vars();
    constexpr double kHuge = std::numeric_limits<double>::max();
    for (const LocalAgent& a : agents_) {
      if (a.kind == LocalAgent::kFollower) {
        groups_.push_back({a.first_var, static_cast<int>(a.leaders.size()) - 1, 1.0 - a.beta_hi,
                           1.0 - a.beta_lo});
      } else if (a.alpha_var >= 0) {
        groups_.push_back({a.alpha_var, 1, -kHuge, kHuge});
      }
    }
    int largest = 1;
    for (const Group& g : groups_) largest = std::max(largest, g.count);
    order_.assign(largest, 0);
    cost_.assign(largest, 0.0);
    slope_.setZero(3, k);
    mid_.assign(k, 0.0);
    point_.assign(k, 0.0);
    forms_.assign(agents_.size(), Affine{Eigen::Vector3d::Zero(),
                                         Eigen::Matrix<double, 3, Eigen::Dynamic>::Zero(3, k),
                                         Eigen::Vector3d::Zero()});
    diff_ = forms_[0];
    points_.assign(agents_.size(), Eigen::Vector3d::Zero());
    dpoints_ = points_;
  }

  int num_vars() const { return static_cast<int>(global_.size()); }
  const std::vector<int>& global() const { return global_; }
  const std::vector<double>& initial_lo() const { return lo_; }
  const std::vector<double>& initial_hi() const { return hi_; }

  // Shrinks the box with sum beta = 1 and the pivot weight's bounds; false
  // when no admissible point is left in it.
  bool Tighten(double* lo, double* hi) const {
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

  // Lower bound of max_q |r_i - r_h| over the box; `split` receives the
  // variable that contributes most to the enclosure's width.
  // `toward` receives the point of the box where the linearised distance is
  // smallest along the bound's direction (an upper-bound candidate whose gap
  // to the bound is second order, unlike the centre's).
  double LowerBound(const double* lo, const double* hi, double prune_at, int* split, double* toward) {
    const int k = num_vars();
    for (size_t s = 0; s < agents_.size(); ++s) {
      const LocalAgent& a = agents_[s];
      Affine& f = forms_[s];
      f.C.setZero();
      f.rad.setZero();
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
        // r = r_last + sum_s x_s (r_s - r_last)
        const Affine& last = forms_[a.leaders.back()];
        f.c0 = last.c0;
        f.C = last.C;
        f.rad = last.rad;
        for (size_t s = 0; s + 1 < a.leaders.size(); ++s) {
          const Affine& lead = forms_[a.leaders[s]];
          const int v = a.first_var + static_cast<int>(s);
          const double mid = 0.5 * (lo[v] + hi[v]), half = 0.5 * (hi[v] - lo[v]);
          diff_.c0 = lead.c0 - last.c0;
          diff_.C = lead.C - last.C;
          diff_.rad = lead.rad + last.rad;
          // (mid + half e_v) A: the e_v * e_v term lies in [0, 1].
          f.c0 += mid * diff_.c0 + 0.5 * half * diff_.C.col(v);
          f.C += mid * diff_.C;
          f.C.col(v) += half * diff_.c0;
          const Eigen::Vector3d others =
              diff_.C.cwiseAbs().rowwise().sum() - diff_.C.col(v).cwiseAbs();
          f.rad += std::abs(mid) * diff_.rad +
                   half * (others + diff_.rad + 0.5 * diff_.C.col(v).cwiseAbs());
        }
      }
    }
    const Affine& fi = forms_[slot_i_];
    const Affine& fh = forms_[slot_h_];
    diff_.c0 = fi.c0 - fh.c0;
    diff_.C = fi.C - fh.C;
    const Eigen::Vector3d rad = fi.rad + fh.rad;
    // Per-variable slopes in x units; the linear part of D is
    // c0 + sum_v slope_v (x_v - mid_v).
    for (int v = 0; v < k; ++v) {
      const double half = 0.5 * (hi[v] - lo[v]);
      slope_.col(v) = half > 0 ? Eigen::Vector3d(diff_.C.col(v) / half) : Eigen::Vector3d::Zero();
      mid_[v] = 0.5 * (lo[v] + hi[v]);
    }
    double bound = -std::numeric_limits<double>::infinity();
    auto consider = [&](const Eigen::Vector3d& u) {
      const double r = u.cwiseAbs().dot(rad);
      for (double side : {1.0, -1.0}) {
        const double v = LinearMin(u, side, lo, hi, point_.data()) - r;
        if (v > bound) {
          bound = v;
          std::copy(point_.begin(), point_.end(), toward);
        }
      }
    };
    bool live[3];
    for (int q = 0; q < 3; ++q) {
      live[q] = diff_.c0[q] != 0.0 || rad[q] != 0.0 || diff_.C.row(q).cwiseAbs().sum() != 0.0;
      if (live[q]) consider(Eigen::Vector3d::Unit(q));
    }
    if (!live[0] && !live[1] && !live[2]) std::copy(mid_.begin(), mid_.end(), toward);
    // Where two axes bind together (|D_q| = |D_r| at the minimum) the bound
    // per axis loses a first-order term. For any u with |u|_1 = 1,
    // max_q |D_q| >= |u . D|; over u = (lambda, +-(1 - lambda)) on axes
    // (q, r) the bound is concave in lambda (a minimum of linear functions),
    // so a golden-section search finds its best value (the dual of the
    // linear programme with two active axes).
    if (bound < prune_at) {
      for (int q = 0; q < 3; ++q) {
        for (int r = q + 1; r < 3; ++r) {
          if (!live[q] || !live[r]) continue;
          for (double sign : {1.0, -1.0}) {
            for (double side : {1.0, -1.0}) {
              auto phi = [&](double lambda) {
                Eigen::Vector3d u = Eigen::Vector3d::Zero();
                u[q] = lambda;
                u[r] = sign * (1.0 - lambda);
                return LinearMin(u, side, lo, hi, point_.data()) - u.cwiseAbs().dot(rad);
              };
              constexpr double g = 0.6180339887498949;
              double a = 0.0, b = 1.0, x1 = b - g * (b - a), x2 = a + g * (b - a);
              double f1 = phi(x1), f2 = phi(x2);
              for (int it = 0; it < 40; ++it) {
                if (f1 < f2) {
                  a = x1;
                  x1 = x2;
                  f1 = f2;
                  x2 = a + g * (b - a);
                  f2 = phi(x2);
                } else {
                  b = x2;
                  x2 = x1;
                  f2 = f1;
                  x1 = b - g * (b - a);
                  f1 = phi(x1);
                }
              }
              const double lambda = f1 > f2 ? x1 : x2;
              const double v = phi(lambda);  // leaves its minimiser in point_
              if (v > bound) {
                bound = v;
                std::copy(point_.begin(), point_.end(), toward);
              }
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
      for (int q = 0; q < 3; ++q) score += std::abs(diff_.C(q, v));
      if (hi[v] > lo[v] && score > best) {
        best = score;
        *split = v;
      }
    }
    return bound;
  }

  // min of side * u . (linear part of D) over the admissible part of the
  // box, and its minimiser x: a follower's free weights move together (their
  // sum is held in [1 - beta_max, 1 - beta_min] by the last weight's bounds),
  // a continuous knapsack solved greedily by slope; an alpha moves alone.
  double LinearMin(const Eigen::Vector3d& u, double side, const double* lo, const double* hi,
                   double* x) {
    double value = side * u.dot(diff_.c0);
    std::vector<int>& order = order_;
    std::vector<double>& cost = cost_;
    for (const Group& group : groups_) {
      double sum = 0.0;
      for (int s = 0; s < group.count; ++s) {
        const int v = group.first + s;
        cost[s] = side * u.dot(slope_.col(v));
        value -= cost[s] * mid_[v];
        x[v] = lo[v];
        sum += lo[v];
        order[s] = s;
      }
      std::sort(order.begin(), order.begin() + group.count, [&](int a, int b) { return cost[a] < cost[b]; });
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

  // The exact distance at an admissible point near x (each follower's
  // weights projected onto its capped simplex; x is updated to the point).
  double Distance(double* x) {
    for (size_t s = 0; s < agents_.size(); ++s) {
      const LocalAgent& a = agents_[s];
      if (a.kind == LocalAgent::kCore) {
        points_[s].setZero();
      } else if (a.kind == LocalAgent::kBoundary) {
        points_[s] = (a.alpha_var < 0 ? 1.0 : x[a.alpha_var]) * a.reference;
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
        points_[s].setZero();
        for (int j = 0; j < m; ++j) points_[s] += w[j] * points_[a.leaders[j]];
      }
    }
    return (points_[slot_i_] - points_[slot_h_]).lpNorm<Eigen::Infinity>();
  }

  // Improves the admissible point x by coordinate descent over the whole
  // admissible set (a heuristic for the upper bound: it finds the zero set
  // of D when two hulls overlap, which box centres almost never hit). Along
  // one weight, moving against the follower's last weight, D is affine
  // (every r is multi-affine), so each line search is exact: first on |D|^2,
  // then on max_q |D_q|. Returns the distance at the final x.
  double LocalSearch(double* x) {
    double best = Distance(x);
    for (int sweep = 0; sweep < 4 && best > 0.0; ++sweep) {
      const bool chebyshev = sweep >= 2;
      for (int v = 0; v < num_vars(); ++v) {
        double t_lo = lo_[v] - x[v], t_hi = hi_[v] - x[v];
        const Eigen::Vector3d g = Gradient(v, x, &t_lo, &t_hi);
        if (!(t_hi > t_lo) || g.squaredNorm() == 0.0) continue;
        const Eigen::Vector3d d = points_[slot_i_] - points_[slot_h_];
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
        const double keep = x[v];
        x[v] += t;
        const double moved = Distance(x);
        if (moved <= best) {
          best = moved;
        } else {
          x[v] = keep;
          Distance(x);
        }
      }
    }
    return best;
  }

 private:
  // dD/dx_v at x (points_ must hold the positions at x), and the range of
  // steps along x_v that keep its follower's last weight within bounds.
  Eigen::Vector3d Gradient(int v, const double* x, double* t_lo, double* t_hi) {
    for (size_t s = 0; s < agents_.size(); ++s) {
      const LocalAgent& a = agents_[s];
      Eigen::Vector3d& dp = dpoints_[s];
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
          dp += x[a.first_var + j] * dpoints_[a.leaders[j]];
        }
        dp += (1.0 - sum) * dpoints_[a.leaders[m - 1]];
        const int j = v - a.first_var;
        if (j >= 0 && j + 1 < m) {
          dp += points_[a.leaders[j]] - points_[a.leaders[m - 1]];
          const double pivot = 1.0 - sum;
          *t_lo = std::max(*t_lo, pivot - a.beta_hi);
          *t_hi = std::min(*t_hi, pivot - a.beta_lo);
        }
      }
    }
    return dpoints_[slot_i_] - dpoints_[slot_h_];
  }

  int AddVariable(const Variables& vars, int global) {
    global_.push_back(global);
    lo_.push_back(vars.lo[global]);
    hi_.push_back(vars.hi[global]);
    return static_cast<int>(global_.size()) - 1;
  }

  std::vector<LocalAgent> agents_;
  std::vector<int> global_;
  std::vector<double> lo_, hi_;
  int slot_i_ = 0, slot_h_ = 0;
  // Variables that move together in LinearMin: one follower's free
  // weights (sum in [sum_min, sum_max]) or one alpha (unbounded sum).
  struct Group {
    int first, count;
    double sum_min, sum_max;
  };
  std::vector<Group> groups_;
  std::vector<Affine> forms_;
  Affine diff_;
  Eigen::Matrix<double, 3, Eigen::Dynamic> slope_;
  std::vector<double> mid_, point_, cost_;
  std::vector<int> order_;
  std::vector<Eigen::Vector3d> points_, dpoints_;
};

struct Node {
  double bound;
  int split;
  std::vector<double> box;  // lo[0..k), hi[0..k)
  bool operator<(const Node& other) const { return bound > other.bound; }  // min-heap
};

}  // namespace

Limits MakeLimits(const BoundsCertificateOptions& options, double scale) {
  Limits limits;
  limits.tolerance = options.tolerance_m;
  limits.required = 2.0 * (options.delta_m + options.epsilon_m) / scale;
  limits.refine_boxes = options.refine_boxes;
  limits.max_boxes = options.max_boxes;
  return limits;
}

Variables MakeVariables(const Team& team, bool independent, double alpha_lo, double alpha_hi) {
  Variables vars;
  vars.follower_first.assign(team.size(), -1);
  vars.alpha_var.assign(team.size(), -1);
  for (int f : team.followers()) {
    const Agent& agent = team.agent(f);
    const double m = static_cast<double>(agent.leaders.size());
    vars.follower_first[f] = static_cast<int>(vars.lo.size());
    for (size_t s = 0; s + 1 < agent.leaders.size(); ++s) {
      vars.lo.push_back(std::max(agent.beta_min, 1.0 - (m - 1.0) * agent.beta_max));
      vars.hi.push_back(std::min(agent.beta_max, 1.0 - (m - 1.0) * agent.beta_min));
    }
  }
  if (independent) {
    for (int b : team.boundary()) {
      vars.alpha_var[b] = static_cast<int>(vars.lo.size());
      vars.lo.push_back(alpha_lo);
      vars.hi.push_back(alpha_hi);
    }
  }
  vars.alpha_lo = alpha_lo;
  vars.alpha_hi = alpha_hi;
  return vars;
}

Search Minimise(const Team& team, const Variables& vars, const Limits& limits) {
  const double tolerance = limits.tolerance;
  const int n = team.size();
  Search out;
  out.point.assign(vars.lo.size(), std::numeric_limits<double>::quiet_NaN());
  if (n < 2) {
    out.lower = out.upper = kInf;
    return out;
  }
  // Enclosing boxes of every agent's reachable r (broad phase).
  Eigen::Matrix3Xd box_lo = Eigen::Matrix3Xd::Zero(3, n), box_hi = Eigen::Matrix3Xd::Zero(3, n);
  for (int b : team.boundary()) {
    const Eigen::Vector3d a = team.agent(b).reference;
    const bool independent = vars.alpha_var[b] >= 0;
    const Eigen::Vector3d x = independent ? Eigen::Vector3d(vars.alpha_lo * a) : a;
    const Eigen::Vector3d y = independent ? Eigen::Vector3d(vars.alpha_hi * a) : a;
    box_lo.col(b) = x.cwiseMin(y);
    box_hi.col(b) = x.cwiseMax(y);
  }
  for (int f : team.followers()) {
    const Agent& agent = team.agent(f);
    for (int q = 0; q < 3; ++q) {
      std::vector<double> lows, highs;
      for (int l : agent.leaders) {
        lows.push_back(box_lo(q, l));
        highs.push_back(box_hi(q, l));
      }
      box_lo(q, f) = CappedSimplexExtreme(lows, agent.beta_min, agent.beta_max, false);
      box_hi(q, f) = CappedSimplexExtreme(highs, agent.beta_min, agent.beta_max, true);
    }
  }
  auto gap = [&](int i, int h) {
    double g = 0.0;
    for (int q = 0; q < 3; ++q) {
      g = std::max(g, std::max(box_lo(q, h) - box_hi(q, i), box_lo(q, i) - box_hi(q, h)));
    }
    return g;
  };

  out.upper = kInf;
  double lower = kInf;  // lower bounds of everything set aside
  std::unordered_set<long long> done;
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int x, int y) { return box_lo(0, x) < box_lo(0, y); });
  const double extent = (box_hi.rowwise().maxCoeff() - box_lo.rowwise().minCoeff()).maxCoeff();
  double reach = n <= 64 ? kInf : std::max(limits.required + 1.0, 1e-3 * extent);

  while (true) {
    std::vector<std::pair<double, std::pair<int, int>>> pairs;
    for (int oi = 0; oi < n; ++oi) {
      const int i = order[oi];
      for (int oj = oi + 1; oj < n; ++oj) {
        const int h = order[oj];
        if (box_lo(0, h) - box_hi(0, i) >= reach) break;
        const double g = gap(i, h);
        const long long key = static_cast<long long>(std::min(i, h)) * n + std::max(i, h);
        if (g < reach && !done.count(key)) pairs.push_back({g, {std::min(i, h), std::max(i, h)}});
      }
    }
    std::sort(pairs.begin(), pairs.end());
    for (const auto& [g, pair] : pairs) {
      done.insert(static_cast<long long>(pair.first) * n + pair.second);
      if (g >= out.upper) {
        lower = std::min(lower, g);
        continue;
      }
      ++out.candidate_pairs;
      PairProblem problem(team, vars, pair.first, pair.second);
      const int k = problem.num_vars();
      std::vector<double> root(2 * k), x(k), toward(k);
      std::copy(problem.initial_lo().begin(), problem.initial_lo().end(), root.begin());
      std::copy(problem.initial_hi().begin(), problem.initial_hi().end(), root.begin() + k);
      std::priority_queue<Node> queue;
      auto consider = [&](std::vector<double> box) {
        if (!problem.Tighten(box.data(), box.data() + k)) return;
        int split = 0;
        const double bound = problem.LowerBound(box.data(), box.data() + k, out.upper - tolerance, &split,
                                                 toward.data());
        ++out.boxes;
        for (int v = 0; v < k; ++v) x[v] = 0.5 * (box[v] + box[k + v]);
        for (std::vector<double>* candidate : {&x, &toward}) {
          const double d = problem.LocalSearch(candidate->data());
          if (d < out.upper) {
            out.upper = d;
            out.pair[0] = pair.first;
            out.pair[1] = pair.second;
            std::fill(out.point.begin(), out.point.end(), std::numeric_limits<double>::quiet_NaN());
            for (int v = 0; v < k; ++v) out.point[problem.global()[v]] = (*candidate)[v];
          }
        }
        if (bound >= out.upper - tolerance) {
          lower = std::min(lower, bound);
          return;
        }
        queue.push(Node{bound, split, std::move(box)});
      };
      const long long first_box = out.boxes;
      const bool settled_before = out.upper <= limits.required;
      consider(root);
      while (!queue.empty()) {
        Node node = queue.top();
        queue.pop();
        // Best first: every other box in the queue has a larger bound.
        if (node.bound >= out.upper - tolerance) {
          lower = std::min(lower, node.bound);
          break;  // converged
        }
        const long long used = out.boxes - first_box;
        // Once a witness breaks the requirement the verdict is settled, and
        // later pairs only refine the reported numbers: a small budget.
        const long long refine = settled_before
                                     ? std::min<long long>(limits.refine_boxes, 200)
                                     : limits.refine_boxes;
        if (used >= refine && (node.bound > limits.required || out.upper <= limits.required)) {
          // The verdict is settled (this pair is proven apart, or a witness
          // already breaks the requirement): stop refining the number.
          lower = std::min(lower, node.bound);
          break;
        }
        if (used >= limits.max_boxes) {
          out.exhausted = true;
          lower = std::min(lower, node.bound);
          break;
        }
        const int split = node.split;
        const double mid = 0.5 * (node.box[split] + node.box[k + split]);
        std::vector<double> left = node.box, right = std::move(node.box);
        left[k + split] = mid;
        right[split] = mid;
        consider(std::move(left));
        consider(std::move(right));
      }
    }
    const bool all_pairs = !(reach < kInf) || reach > 2.0 * extent + 1.0;
    if (out.upper < reach || all_pairs) break;
    // Pairs not yet examined are at least `reach` apart: widen it.
    reach *= 2.0;
  }
  out.lower = std::min(lower, out.upper);
  return out;
}

}  // namespace bounds_internal

std::string BoundsCertificateOptions::IsValid() const {
  std::ostringstream s;
  if (!std::isfinite(delta_m) || delta_m < 0) s << "delta = " << delta_m << " m must be >= 0; ";
  if (!std::isfinite(epsilon_m) || epsilon_m < 0) s << "epsilon = " << epsilon_m << " m must be >= 0; ";
  if (!std::isnan(alpha_min) && !(std::isfinite(alpha_min) && alpha_min > 0)) {
    s << "alpha_min = " << alpha_min << " must be > 0; ";
  }
  if (!std::isnan(alpha_max) && !(std::isfinite(alpha_max) && alpha_max > 0)) {
    s << "alpha_max = " << alpha_max << " must be > 0; ";
  }
  if (std::isfinite(alpha_min) && std::isfinite(alpha_max) && alpha_min > alpha_max) {
    s << "alpha_min = " << alpha_min << " exceeds alpha_max = " << alpha_max << "; ";
  }
  if (!std::isfinite(tolerance_m) || tolerance_m <= 0) s << "tolerance = " << tolerance_m << " m must be > 0; ";
  if (max_boxes < 1) s << "max_boxes = " << max_boxes << " must be >= 1; ";
  if (refine_boxes < 0) s << "refine_boxes = " << refine_boxes << " must be >= 0; ";
  std::string out = s.str();
  if (out.size() >= 2) out.resize(out.size() - 2);
  return out;
}

BoundsCertificate CertifyBounds(const Team& team, const BoundsCertificateOptions& options) {
  const std::string invalid = options.IsValid();
  if (!invalid.empty()) throw std::invalid_argument("bounds certificate options: " + invalid);
  const auto start = std::chrono::steady_clock::now();
  const double alpha_lo = std::isnan(options.alpha_min) ? team.alpha_min() : options.alpha_min;
  const double alpha_hi = std::isnan(options.alpha_max) ? team.alpha_max() : options.alpha_max;
  if (alpha_lo > alpha_hi) {
    std::ostringstream s;
    s << "bounds certificate: alpha range [" << alpha_lo << ", " << alpha_hi << "] is empty";
    throw std::invalid_argument(s.str());
  }
  const bool independent = options.alpha_mode == AlphaMode::kIndependent;
  const bounds_internal::Variables vars =
      bounds_internal::MakeVariables(team, independent, alpha_lo, alpha_hi);
  // Uniform: minimise at alpha = 1 and scale (distances are linear in alpha;
  // the tolerance applies at alpha = 1, so alpha_min's search and this one
  // agree exactly).
  const double scale = independent ? 1.0 : alpha_lo;
  const bounds_internal::Search search =
      bounds_internal::Minimise(team, vars, bounds_internal::MakeLimits(options, scale));
  BoundsCertificate cert = bounds_internal::MakeCertificate(team, options, vars, search, scale);
  cert.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return cert;
}

}  // namespace dcdc
