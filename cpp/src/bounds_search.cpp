// The bounds certificate's search: broad phase, then one best-first branch
// and bound over the boxes of every candidate pair (see dcdc/safety.hpp).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <deque>
#include <limits>
#include <memory>
#include <queue>

#include "bounds_pair.hpp"
#include "bounds_root.hpp"
#include "bounds_search.hpp"
#include "parallel.hpp"

namespace dcdc {
namespace bounds_internal {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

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

// Boxes enclosing every agent's reachable r, layer by layer.
struct Reach {
  Eigen::Matrix3Xd lo, hi;
  double Gap(int i, int h) const {
    double g = 0.0;
    for (int q = 0; q < 3; ++q) g = std::max({g, lo(q, h) - hi(q, i), lo(q, i) - hi(q, h)});
    return g;
  }
};

Reach ReachableBoxes(const Team& team, const Variables& vars) {
  const int n = team.size();
  Reach reach{Eigen::Matrix3Xd::Zero(3, n), Eigen::Matrix3Xd::Zero(3, n)};
  for (int b : team.boundary()) {
    const Eigen::Vector3d a = team.agent(b).reference;
    const bool independent = vars.alpha_var[b] >= 0;
    const Eigen::Vector3d x = independent ? Eigen::Vector3d(vars.alpha_lo * a) : a;
    const Eigen::Vector3d y = independent ? Eigen::Vector3d(vars.alpha_hi * a) : a;
    reach.lo.col(b) = x.cwiseMin(y);
    reach.hi.col(b) = x.cwiseMax(y);
  }
  std::vector<double> lows, highs;
  for (int f : team.followers()) {
    const Agent& agent = team.agent(f);
    for (int q = 0; q < 3; ++q) {
      lows.clear();
      highs.clear();
      for (int l : agent.leaders) {
        lows.push_back(reach.lo(q, l));
        highs.push_back(reach.hi(q, l));
      }
      reach.lo(q, f) = CappedSimplexExtreme(lows, agent.beta_min, agent.beta_max, false);
      reach.hi(q, f) = CappedSimplexExtreme(highs, agent.beta_min, agent.beta_max, true);
    }
  }
  return reach;
}

struct Candidate {
  double gap;
  int i, h;  // i < h
  bool operator<(const Candidate& o) const {
    return gap != o.gap ? gap < o.gap : (i != o.i ? i < o.i : h < o.h);
  }
};

// Every pair whose boxes are at least `from` and less than `to` apart,
// sorted by that gap. A uniform grid of the boxes grown by to / 2 (two grown
// boxes overlap on every axis exactly when the gap is below `to`); a pair is
// reported only by the cell holding the lowest corner of the overlap, so the
// work is the grid's occupancy plus the pairs found, not the square of the
// local density times the team.
std::vector<Candidate> PairsWithin(const Reach& reach, double from, double to) {
  const int n = static_cast<int>(reach.lo.cols());
  std::vector<Candidate> out;
  if (!(to < kInf)) {
    for (int i = 0; i < n; ++i) {
      for (int h = i + 1; h < n; ++h) {
        const double g = reach.Gap(i, h);
        if (g >= from) out.push_back({g, i, h});
      }
    }
    std::sort(out.begin(), out.end());
    return out;
  }
  const Eigen::Matrix3Xd lo = reach.lo.array() - 0.5 * to, hi = reach.hi.array() + 0.5 * to;
  const Eigen::Vector3d origin = lo.rowwise().minCoeff();
  const double extent = (hi.rowwise().maxCoeff() - origin).maxCoeff();
  std::vector<double> sides(n);
  for (int a = 0; a < n; ++a) sides[a] = (hi.col(a) - lo.col(a)).maxCoeff();
  std::nth_element(sides.begin(), sides.begin() + n / 2, sides.end());
  const double cell = std::max({to, sides[n / 2], extent * 1e-6, 1e-9});
  auto index = [&](double x, int q) { return static_cast<int64_t>(std::floor((x - origin[q]) / cell)); };
  auto key = [](int64_t x, int64_t y, int64_t z) {
    return static_cast<uint64_t>(x) << 42 | static_cast<uint64_t>(y) << 21 | static_cast<uint64_t>(z);
  };
  std::vector<std::pair<uint64_t, int>> entries;
  entries.reserve(2 * static_cast<size_t>(n));
  for (int a = 0; a < n; ++a) {
    for (int64_t x = index(lo(0, a), 0); x <= index(hi(0, a), 0); ++x) {
      for (int64_t y = index(lo(1, a), 1); y <= index(hi(1, a), 1); ++y) {
        for (int64_t z = index(lo(2, a), 2); z <= index(hi(2, a), 2); ++z) entries.push_back({key(x, y, z), a});
      }
    }
  }
  std::sort(entries.begin(), entries.end());
  for (size_t first = 0; first < entries.size();) {
    size_t last = first;
    while (last < entries.size() && entries[last].first == entries[first].first) ++last;
    for (size_t s = first; s < last; ++s) {
      for (size_t t = s + 1; t < last; ++t) {
        const int i = std::min(entries[s].second, entries[t].second);
        const int h = std::max(entries[s].second, entries[t].second);
        const Eigen::Vector3d corner = lo.col(i).cwiseMax(lo.col(h));
        if (key(index(corner[0], 0), index(corner[1], 1), index(corner[2], 2)) != entries[first].first) continue;
        const double g = reach.Gap(i, h);
        if (g >= from && g < to) out.push_back({g, i, h});
      }
    }
    first = last;
  }
  std::sort(out.begin(), out.end());
  return out;
}

struct Node {
  double bound;
  int pair;   // index into the search's pairs
  int split;
  std::vector<double> box;  // lo[0..k), hi[0..k)
  bool operator<(const Node& other) const { return bound > other.bound; }  // min-heap
};

// One box evaluated off the calling thread: its bound and its two
// upper-bound candidates (the centre and the bound's `toward` point, each
// improved by a local search).
struct Evaluated {
  bool admissible = false;  // Tighten left a point in the box
  double bound = 0.0;
  int split = 0;
  std::vector<double> box;
  double d[2] = {kInf, kInf};
  std::vector<double> x[2];
};

// The search's state between its phases.
//
// Threads (dcdc/threads.hpp): the boxes are evaluated in batches of a fixed
// size (kRootBatch candidates' first boxes, the children of the kRefineBatch
// best open boxes; the team-wide bounds of up to kCheapBatch candidates), in parallel, each against the witness known when the
// batch began; then the batch is applied on the calling thread in its order,
// exactly as one box after the other: witnesses, set-asides, the heap. So
// the search, its counts and its answer do not depend on the thread count
// (only on the batch sizes), and the budget, the box limit, the progress
// report and the interrupt are checked on the calling thread between
// batches (a batch takes milliseconds).
class BranchAndBound {
 public:
  static constexpr size_t kCheapBatch = 1024;
  static constexpr size_t kRootBatch = 32;
  static constexpr size_t kRefineBatch = 32;

  BranchAndBound(const Team& team, const Variables& vars, const Limits& limits)
      : team_(team), vars_(vars), limits_(limits), roots_(team, vars) {
    out_.point.assign(vars.lo.size(), kNaN);
    out_.upper = kInf;
  }

  // Gives each candidate its first box; false when the search must stop.
  bool Roots(const std::vector<Candidate>& candidates) {
    pairs_total_ += static_cast<long long>(candidates.size());
    phase_started_ = Clock::now();
    const long long examined_before = out_.candidate_pairs;
    std::vector<double> cheap(candidates.size(), kNaN);  // team-wide bounds, computed by batches
    std::vector<std::unique_ptr<PairProblem>> built;
    std::vector<Evaluated> roots;
    for (size_t c = 0; c < candidates.size();) {
      const Candidate& cand = candidates[c];
      if (cand.gap >= out_.upper - limits_.tolerance) {
        // Sorted: the rest are at least this far apart, beyond the witness.
        aside_ = std::min(aside_, cand.gap);
        pairs_done_ += static_cast<long long>(candidates.size() - c);
        return true;
      }
      // A witness settles the verdict; the first boxes of the remaining
      // candidates then only refine the lower bound, within the refinement's
      // boxes (a SAFE verdict needs every candidate anyway).
      if (RefineSpent(Lower(cand.gap)) ||
          ShouldStop("pairs", cand.gap, candidates.size() - c, out_.candidate_pairs - examined_before)) {
        pending_ = std::min(pending_, cand.gap);
        pending_open_ += static_cast<long long>(candidates.size() - c);
        pending_pairs_.insert(pending_pairs_.end(), candidates.begin() + static_cast<long>(c),
                              candidates.begin() + static_cast<long>(std::min(c + 20, candidates.size())));
        return false;
      }
      // The batch: candidates nearer than the witness (sorted, so a prefix),
      // their team-wide bounds (cheap, up to kCheapBatch of them), and of
      // those not settled by it the first kRootBatch, within the box limit,
      // get a problem and a first box (costly: the batch ends there).
      const double prune_at = out_.upper - limits_.tolerance;
      size_t end = std::min(candidates.size(), c + kCheapBatch);
      for (size_t e = c + 1; e < end; ++e) {
        if (candidates[e].gap >= prune_at) {
          end = e;
          break;
        }
      }
      ForChunks(end - c, [&](Scratch&, size_t b) {
        if (std::isnan(cheap[c + b])) cheap[c + b] = roots_.LowerBound(candidates[c + b].i, candidates[c + b].h);
      });
      const long long room = std::max<long long>(1, limits_.max_boxes - out_.boxes);
      const size_t most = std::min(kRootBatch, static_cast<size_t>(room));
      size_t costly = 0;
      for (size_t e = c; e < end; ++e) {
        if (cheap[e] < prune_at && costly++ == most) {
          end = e;
          break;
        }
      }
      const size_t count = end - c;
      built.clear();
      built.resize(count);
      roots.assign(count, Evaluated());
      ForChunks(count, [&](Scratch& scratch, size_t b) {
        const Candidate& cd = candidates[c + b];
        if (cheap[c + b] >= prune_at) return;  // the team-wide forms settle most pairs
        built[b] = std::make_unique<PairProblem>(team_, vars_, cd.i, cd.h);
        const PairProblem& problem = *built[b];
        std::vector<double> root(2 * problem.num_vars());
        std::copy(problem.initial_lo().begin(), problem.initial_lo().end(), root.begin());
        std::copy(problem.initial_hi().begin(), problem.initial_hi().end(), root.begin() + problem.num_vars());
        Evaluate(problem, std::move(root), prune_at, scratch, &roots[b]);
      });
      // Applied in order, as one candidate after the other.
      for (size_t b = 0; b < count; ++b, ++c) {
        const Candidate& cd = candidates[c];
        if (cd.gap >= out_.upper - limits_.tolerance) break;  // the check at the loop's head
        if (cheap[c] >= out_.upper - limits_.tolerance) {
          aside_ = std::min(aside_, cheap[c]);
          ++pairs_done_;
          continue;
        }
        const int id = static_cast<int>(pairs_.size());
        pairs_.push_back({cd.i, cd.h});
        live_.push_back(0);
        problems_.push_back(std::move(built[b]));
        kept_.push_back(id);
        ++out_.candidate_pairs;
        ++pairs_done_;
        Apply(id, std::move(roots[b]));
        Release(id);
      }
    }
    return true;
  }

  // Best first over every open box; false when the search must stop.
  bool Refine() {
    std::vector<Node> nodes;
    std::vector<Evaluated> children;
    std::vector<int> missing;
    std::vector<std::unique_ptr<PairProblem>> rebuilt;
    while (!heap_.empty()) {
      if (heap_.top().bound >= out_.upper - limits_.tolerance) return true;  // converged
      if (RefineSpent(Lower(kInf)) || ShouldStop("refine", kInf, 0, 0)) return false;
      // The batch: the best open boxes below the witness, within the box limit.
      const double prune_at = out_.upper - limits_.tolerance;
      const long long room = std::max<long long>(1, (limits_.max_boxes - out_.boxes) / 2);
      const size_t most = std::min(kRefineBatch, static_cast<size_t>(room));
      nodes.clear();
      while (!heap_.empty() && nodes.size() < most && heap_.top().bound < prune_at) {
        nodes.push_back(heap_.top());
        heap_.pop();
        --live_[nodes.back().pair];
      }
      // Problems released since, built again (in parallel, kept in order).
      missing.clear();
      for (const Node& node : nodes) {
        if (!problems_[node.pair] && std::find(missing.begin(), missing.end(), node.pair) == missing.end()) {
          missing.push_back(node.pair);
        }
      }
      rebuilt.clear();
      rebuilt.resize(missing.size());
      ForChunks(missing.size(), [&](Scratch&, size_t m) {
        rebuilt[m] = std::make_unique<PairProblem>(team_, vars_, pairs_[missing[m]].first, pairs_[missing[m]].second);
      });
      for (size_t m = 0; m < missing.size(); ++m) {
        problems_[missing[m]] = std::move(rebuilt[m]);
        kept_.push_back(missing[m]);
      }
      children.assign(2 * nodes.size(), Evaluated());
      ForChunks(children.size(), [&](Scratch& scratch, size_t c) {
        const Node& node = nodes[c / 2];
        const PairProblem& problem = *problems_[node.pair];
        const int k = problem.num_vars();
        const int split = node.split;
        const double mid = 0.5 * (node.box[split] + node.box[k + split]);
        std::vector<double> box = node.box;
        (c % 2 == 0 ? box[k + split] : box[split]) = mid;  // left, right
        Evaluate(problem, std::move(box), prune_at, scratch, &children[c]);
      });
      for (size_t c = 0; c < children.size(); ++c) Apply(nodes[c / 2].pair, std::move(children[c]));
      for (const Node& node : nodes) Release(node.pair);
    }
    return true;
  }

  // Pairs at least `reach` apart are not examined (yet).
  void SetUnexamined(double reach) { unexamined_ = reach; }
  double upper() const { return out_.upper; }

  Search Finish() {
    out_.lower = Lower(kInf);
    // Open: not yet proven farther apart than the requirement or the witness.
    const double open_below = std::min(limits_.required, out_.upper - limits_.tolerance);
    std::vector<std::pair<double, int>> open;
    std::vector<double> best(pairs_.size(), kInf);
    while (!heap_.empty()) {
      const Node& node = heap_.top();
      if (node.bound < open_below && node.bound < best[node.pair]) best[node.pair] = node.bound;
      heap_.pop();
    }
    for (size_t p = 0; p < pairs_.size(); ++p) {
      if (best[p] < kInf) open.push_back({best[p], static_cast<int>(p)});
    }
    std::sort(open.begin(), open.end());
    out_.open_pair_count = static_cast<long long>(open.size());
    for (const auto& [bound, p] : open) {
      if (out_.open_pairs.size() >= 20) break;
      out_.open_pairs.push_back(pairs_[p]);
    }
    for (const Candidate& c : pending_pairs_) {
      if (c.gap < open_below && out_.open_pairs.size() < 20) out_.open_pairs.push_back({c.i, c.h});
    }
    if (pending_ < open_below) out_.open_pair_count += pending_open_;
    return std::move(out_);
  }

 private:
  // body(scratch, i) for every i in [0, n) on the core's threads (at least
  // 4 items a thread), item i in chunk i mod chunks (costs vary along the
  // batch), one chunk a thread with its own working memory; the results
  // must not depend on the chunk.
  template <class Body>
  void ForChunks(size_t n, Body&& body) {
    const int chunks = std::max(1, internal::ThreadsFor(static_cast<long long>(n), 4));
    if (static_cast<int>(scratch_.size()) < chunks) scratch_.resize(chunks);
    internal::ParallelFor(chunks, [&](long long c) {
      for (size_t i = static_cast<size_t>(c); i < n; i += static_cast<size_t>(chunks)) body(scratch_[c], i);
    });
  }

  // Evaluates one box of `problem` (any thread): its bound below `prune_at`
  // and the two upper-bound candidates.
  static void Evaluate(const PairProblem& problem, std::vector<double> box, double prune_at, Scratch& scratch,
                       Evaluated* out) {
    const int k = problem.num_vars();
    if (!problem.Tighten(box.data(), box.data() + k)) return;
    out->admissible = true;
    out->x[0].resize(k);
    out->x[1].resize(k);
    out->bound = problem.LowerBound(box.data(), box.data() + k, prune_at, &out->split, out->x[1].data(), scratch);
    for (int v = 0; v < k; ++v) out->x[0][v] = 0.5 * (box[v] + box[k + v]);
    for (int j = 0; j < 2; ++j) out->d[j] = problem.LocalSearch(out->x[j].data(), scratch);
    out->box = std::move(box);
  }

  // Applies an evaluated box of pair `id` (the calling thread, in the
  // batch's order): the witnesses, then keeps it for splitting unless its
  // bound reaches the witness.
  void Apply(int id, Evaluated&& e) {
    if (!e.admissible) return;
    ++out_.boxes;
    const PairProblem& problem = *problems_[id];
    const int k = problem.num_vars();
    for (int j = 0; j < 2; ++j) {
      if (e.d[j] < out_.upper) {
        out_.upper = e.d[j];
        out_.pair[0] = pairs_[id].first;
        out_.pair[1] = pairs_[id].second;
        std::fill(out_.point.begin(), out_.point.end(), kNaN);
        for (int v = 0; v < k; ++v) out_.point[problem.global()[v]] = e.x[j][v];
      }
    }
    if (e.bound >= out_.upper - limits_.tolerance) {
      aside_ = std::min(aside_, e.bound);
      return;
    }
    ++live_[id];
    heap_.push(Node{e.bound, id, e.split, std::move(e.box)});
  }

  // Frees the problem of a pair without open boxes, and the oldest kept
  // problems beyond a memory cap (they are rebuilt when needed).
  void Release(int id) {
    if (live_[id] == 0) problems_[id].reset();
    constexpr size_t kMaxKept = 4096;
    while (kept_.size() > kMaxKept) {
      const int old = kept_.front();
      kept_.pop_front();
      if (old != id) problems_[old].reset();
    }
    while (!kept_.empty() && !problems_[kept_.front()]) kept_.pop_front();
  }

  // What is proven now: every set-aside bound, every open box, the
  // candidates not yet examined (the next one is `next_gap` apart).
  double Lower(double next_gap) const {
    const double top = heap_.empty() ? kInf : heap_.top().bound;
    return std::min({aside_, top, pending_, unexamined_, next_gap, out_.upper});
  }

  // Whether the verdict is settled and the refinement's boxes have been
  // spent since.
  bool RefineSpent(double lower) {
    if (!(lower > limits_.required || out_.upper <= limits_.required)) return false;
    if (decided_at_ < 0) decided_at_ = out_.boxes;
    // As many boxes again as the verdict took, and at least refine_boxes.
    if (out_.boxes - decided_at_ < std::max(limits_.refine_boxes, limits_.refine_boxes > 0 ? decided_at_ : 0)) {
      return false;
    }
    out_.stop = BoundsStop::kRefineLimit;
    return true;
  }

  // Budget, box limit, progress and interrupt; checked once per box.
  bool ShouldStop(const char* phase, double next_gap, size_t pairs_left, long long examined) {
    if (out_.boxes >= limits_.max_boxes) {
      out_.stop = BoundsStop::kMaxBoxes;
      return true;
    }
    const Clock::time_point now = Clock::now();
    if (now >= limits_.deadline) {
      out_.stop = BoundsStop::kBudget;
      return true;
    }
    if (limits_.progress && *limits_.progress && now >= next_report_) {
      next_report_ = now + std::chrono::duration_cast<Clock::duration>(
                               std::chrono::duration<double>(limits_.progress_interval_s));
      BoundsProgress p;
      p.phase = phase;
      p.pairs_done = pairs_done_;
      p.pairs_total = pairs_total_;
      long long open = 0;
      for (int live : live_) open += live > 0;
      p.open_pairs = open + static_cast<long long>(pairs_left);
      p.boxes = out_.boxes;
      p.lower_m = limits_.scale * Lower(next_gap);
      p.upper_m = limits_.scale * out_.upper;
      p.required_m = limits_.scale * limits_.required;
      p.seconds = std::chrono::duration<double>(now - limits_.started).count();
      p.budget_s = limits_.budget_s;
      p.seconds_left = kNaN;
      if (pairs_left > 0 && examined > 0) {
        const double elapsed = std::chrono::duration<double>(now - phase_started_).count();
        p.seconds_left = elapsed / static_cast<double>(examined) * static_cast<double>(pairs_left);
      }
      if (!(*limits_.progress)(p)) {
        out_.stop = BoundsStop::kInterrupted;
        return true;
      }
    }
    return false;
  }

  const Team& team_;
  const Variables& vars_;
  const Limits& limits_;
  const RootForms roots_;
  Search out_;
  std::vector<Scratch> scratch_;  // one per chunk of a batch
  std::vector<std::pair<int, int>> pairs_;
  std::vector<int> live_;  // open boxes per pair
  std::vector<std::unique_ptr<PairProblem>> problems_;
  std::deque<int> kept_;
  std::priority_queue<Node> heap_;
  double aside_ = kInf;       // bounds of boxes and pairs set aside
  double pending_ = kInf;     // smallest gap of candidates never examined (stopped early)
  long long pending_open_ = 0;
  std::vector<Candidate> pending_pairs_;
  double unexamined_ = kInf;  // pairs beyond the broad phase's reach
  long long pairs_done_ = 0, pairs_total_ = 0, decided_at_ = -1;
  Clock::time_point phase_started_ = Clock::now(), next_report_ = Clock::now();
};

}  // namespace

Limits MakeLimits(const BoundsCertificateOptions& options, double scale, Clock::time_point started) {
  Limits limits;
  limits.tolerance = options.tolerance_m;
  limits.required = 2.0 * (options.delta_m + options.epsilon_m) / scale;
  limits.refine_boxes = options.refine_boxes;
  limits.max_boxes = options.max_boxes;
  limits.started = started;
  limits.budget_s = options.budget_s;
  if (std::isfinite(options.budget_s)) {
    limits.deadline = started + std::chrono::duration_cast<Clock::duration>(
                                    std::chrono::duration<double>(options.budget_s));
  }
  limits.progress = &options.progress;
  limits.progress_interval_s = options.progress_interval_s;
  limits.scale = scale;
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
  const int n = team.size();
  if (n < 2) {
    Search out;
    out.point.assign(vars.lo.size(), kNaN);
    out.lower = out.upper = kInf;
    return out;
  }
  const Reach reach = ReachableBoxes(team, vars);
  const double extent = (reach.hi.rowwise().maxCoeff() - reach.lo.rowwise().minCoeff()).maxCoeff();
  BranchAndBound search(team, vars, limits);
  // Rings of the broad phase: pairs less than `to` apart, then, while the
  // best witness is at least that far, the next ring out.
  double from = 0.0;
  double to = n <= 64 ? kInf : std::max(limits.required + 1.0, 1e-3 * extent);
  while (true) {
    const bool all_pairs = !(to < kInf) || to > 2.0 * extent + 1.0;
    search.SetUnexamined(all_pairs ? kInf : to);
    if (!search.Roots(PairsWithin(reach, from, to)) || !search.Refine()) break;
    if (all_pairs || search.upper() < to) break;
    from = to;
    to *= 2.0;
  }
  return search.Finish();
}

}  // namespace bounds_internal
}  // namespace dcdc
