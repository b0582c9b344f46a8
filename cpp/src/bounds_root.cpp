// The first bound of every candidate pair from team-wide affine forms (see
// bounds_root.hpp).
#include "bounds_root.hpp"

#include <algorithm>
#include <cmath>

namespace dcdc {
namespace bounds_internal {

RootForms::RootForms(const Team& team, const Variables& vars)
    : c0_(team.size(), Eigen::Vector3d::Zero()), terms_(team.size()) {
  const int num_vars = static_cast<int>(vars.lo.size());
  // Dense accumulator over every key, with the keys touched.
  std::vector<Eigen::Vector3d> sum(num_vars + team.size(), Eigen::Vector3d::Zero());
  std::vector<char> used(sum.size(), 0);
  std::vector<int> touched;
  auto add = [&](int key, const Eigen::Vector3d& c) {
    if (!used[key]) {
      used[key] = 1;
      touched.push_back(key);
    }
    sum[key] += c;
  };
  auto collect = [&](int agent) {
    std::sort(touched.begin(), touched.end());
    std::vector<Term>& out = terms_[agent];
    out.clear();
    for (int key : touched) {
      if (sum[key] != Eigen::Vector3d::Zero()) out.push_back({key, sum[key]});
      sum[key].setZero();
      used[key] = 0;
    }
    touched.clear();
  };
  for (int b : team.boundary()) {
    const Eigen::Vector3d a = team.agent(b).reference;
    const int v = vars.alpha_var[b];
    if (v < 0) {
      c0_[b] = a;
    } else {
      c0_[b] = 0.5 * (vars.lo[v] + vars.hi[v]) * a;
      terms_[b].push_back({v, 0.5 * (vars.hi[v] - vars.lo[v]) * a});
    }
  }
  // r_core = 0. Followers in layer order: r = r_last + sum_s x_s (r_s - r_last).
  for (int f : team.followers()) {
    const Agent& agent = team.agent(f);
    const int last = agent.leaders.back();
    c0_[f] = c0_[last];
    for (const Term& t : terms_[last]) add(t.key, t.coef);
    Eigen::Vector3d own = Eigen::Vector3d::Zero();  // second-order terms of this agent
    for (size_t s = 0; s + 1 < agent.leaders.size(); ++s) {
      const int lead = agent.leaders[s];
      const int v = vars.follower_first[f] + static_cast<int>(s);
      const double mid = 0.5 * (vars.lo[v] + vars.hi[v]), half = 0.5 * (vars.hi[v] - vars.lo[v]);
      const Eigen::Vector3d dc0 = c0_[lead] - c0_[last];
      c0_[f] += mid * dc0;
      add(v, half * dc0);
      // The difference's terms (merge of two sorted lists): mid times them
      // into the form, half times their size into the remainder.
      const std::vector<Term>& a = terms_[lead];
      const std::vector<Term>& b = terms_[last];
      size_t p = 0, q = 0;
      while (p < a.size() || q < b.size()) {
        int key;
        Eigen::Vector3d d;
        if (q == b.size() || (p < a.size() && a[p].key < b[q].key)) {
          key = a[p].key;
          d = a[p++].coef;
        } else if (p == a.size() || b[q].key < a[p].key) {
          key = b[q].key;
          d = -b[q++].coef;
        } else {
          key = a[p].key;
          d = a[p++].coef - b[q++].coef;
        }
        add(key, mid * d);
        own += half * d.cwiseAbs();
      }
    }
    if (own != Eigen::Vector3d::Zero()) add(num_vars + f, own);
    collect(f);
  }
}

double RootForms::LowerBound(int i, int h) const {
  Eigen::Vector3d spread = Eigen::Vector3d::Zero();
  const std::vector<Term>& a = terms_[i];
  const std::vector<Term>& b = terms_[h];
  size_t p = 0, q = 0;
  while (p < a.size() || q < b.size()) {
    if (q == b.size() || (p < a.size() && a[p].key < b[q].key)) {
      spread += a[p++].coef.cwiseAbs();
    } else if (p == a.size() || b[q].key < a[p].key) {
      spread += b[q++].coef.cwiseAbs();
    } else {
      spread += (a[p++].coef - b[q++].coef).cwiseAbs();
    }
  }
  const Eigen::Vector3d centre = (c0_[i] - c0_[h]).cwiseAbs();
  return std::max(0.0, (centre - spread).maxCoeff());
}

}  // namespace bounds_internal
}  // namespace dcdc
