// The bounds certificate and alpha_min (dcdc/safety.hpp, second half),
// against an independent brute-force falsifier, and one test for each of
// the paper's four errors (DESIGN.md §2).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <random>

#include "../src/bounds_pair.hpp"
#include "../src/bounds_root.hpp"
#include "dcdc/safety.hpp"
#include "dcdc/threads.hpp"
#include "test_teams.hpp"

namespace dcdc {
namespace {

using testing::Follower;
using testing::Leader;
using testing::PaperTeamSpec;

// Admissible weights drawn at random: alphas (one shared, or one each), and
// each follower's weights a random point of its capped simplex; with
// probability 1/2 a vertex (weights at their bounds but one).
struct Weights {
  Eigen::VectorXd alphas;
  std::vector<Eigen::VectorXd> betas;  // by agent index (empty for leaders)
};

Weights RandomWeights(const Team& team, bool uniform, double alpha_lo, double alpha_hi,
                      std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Weights w;
  w.alphas.resize(team.size());
  const double shared = alpha_lo + unit(rng) * (alpha_hi - alpha_lo);
  for (int b : team.boundary()) w.alphas[b] = uniform ? shared : alpha_lo + unit(rng) * (alpha_hi - alpha_lo);
  w.betas.assign(team.size(), Eigen::VectorXd());
  for (int f : team.followers()) {
    const Agent& a = team.agent(f);
    const int m = static_cast<int>(a.leaders.size());
    Eigen::VectorXd x = Eigen::VectorXd::Constant(m, a.beta_min);
    double slack = 1.0 - m * a.beta_min;
    std::vector<int> order(m);
    for (int j = 0; j < m; ++j) order[j] = j;
    std::shuffle(order.begin(), order.end(), rng);
    const bool vertex = unit(rng) < 0.5;
    for (int k = 0; k < m; ++k) {
      const double room = a.beta_max - a.beta_min;
      const double least = std::max(0.0, slack - room * (m - k - 1));
      const double most = std::min(room, slack);
      const double give = vertex ? most : least + unit(rng) * (most - least);
      x[order[k]] += give;
      slack -= give;
    }
    w.betas[f] = x;
  }
  return w;
}

// Positions relative to the path, 3 x N.
Eigen::Matrix3Xd Positions(const Team& team, const Weights& w) {
  Eigen::Matrix3Xd r = Eigen::Matrix3Xd::Zero(3, team.size());
  for (int b : team.boundary()) r.col(b) = w.alphas[b] * team.agent(b).reference;
  for (int f : team.followers()) {
    const Agent& a = team.agent(f);
    for (size_t j = 0; j < a.leaders.size(); ++j) r.col(f) += w.betas[f][j] * r.col(a.leaders[j]);
  }
  return r;
}

double MinDistance(const Eigen::Matrix3Xd& r, int* pi = nullptr, int* ph = nullptr) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i < r.cols(); ++i) {
    for (int h = i + 1; h < r.cols(); ++h) {
      const double d = (r.col(i) - r.col(h)).lpNorm<Eigen::Infinity>();
      if (d < best) {
        best = d;
        if (pi) *pi = i;
        if (ph) *ph = h;
      }
    }
  }
  return best;
}

// The smallest distance random falsification finds: random admissible
// weights, then random local moves that keep the best.
double Falsify(const Team& team, bool uniform, double alpha_lo, double alpha_hi, int samples,
               unsigned seed) {
  std::mt19937 rng(seed);
  double best = std::numeric_limits<double>::infinity();
  Weights best_w;
  for (int s = 0; s < samples; ++s) {
    Weights w = RandomWeights(team, uniform, alpha_lo, alpha_hi, rng);
    const double d = MinDistance(Positions(team, w));
    if (d < best) {
      best = d;
      best_w = w;
    }
  }
  // Local refinement: redraw one follower (or the alphas) at a time.
  for (int s = 0; s < samples; ++s) {
    Weights w = best_w;
    Weights fresh = RandomWeights(team, uniform, alpha_lo, alpha_hi, rng);
    std::uniform_int_distribution<int> pick(0, team.size() - 1);
    const int a = pick(rng);
    if (team.agent(a).leaders.empty()) {
      w.alphas = fresh.alphas;
    } else {
      const double t = std::uniform_real_distribution<double>(0.0, 1.0)(rng);
      w.betas[a] = (1 - t) * w.betas[a] + t * fresh.betas[a];  // convex: stays admissible
    }
    const double d = MinDistance(Positions(team, w));
    if (d < best) {
      best = d;
      best_w = w;
    }
  }
  return best;
}

BoundsCertificateOptions Options(AlphaMode mode) {
  BoundsCertificateOptions o;
  o.delta_m = 0.5;
  o.epsilon_m = 0.3;
  o.alpha_mode = mode;
  return o;
}

TEST(BoundsCertificate, PaperTeamUniformIsTightAndNeverContradicted) {
  const Team team(PaperTeamSpec());
  const BoundsCertificate cert = CertifyBounds(team, Options(AlphaMode::kUniform));
  EXPECT_DOUBLE_EQ(cert.required_m, 1.6);
  EXPECT_LE(cert.clearance_upper_bound_m - cert.clearance_lower_bound_m, 0.5 * 1e-4);  // tolerance at alpha = 1
  const double found = Falsify(team, true, 0.5, 0.5, 20000, 1);
  EXPECT_GE(found, cert.clearance_lower_bound_m - 1e-12);
  // The falsifier gets close to the proven minimum: the bound is not loose.
  EXPECT_LE(found, cert.clearance_lower_bound_m * 1.02);
  // The witness reproduces the upper bound.
  Weights w;
  w.alphas = Eigen::VectorXd::Constant(team.size(), cert.witness_alphas[0]);
  w.betas.assign(team.size(), Eigen::VectorXd());
  for (size_t k = 0; k < team.followers().size(); ++k) w.betas[team.followers()[k]] = cert.witness_betas[k];
  const Eigen::Matrix3Xd r = Positions(team, w);
  const int i = cert.worst_pair[0] - 1, h = cert.worst_pair[1] - 1;
  EXPECT_NEAR((r.col(i) - r.col(h)).lpNorm<Eigen::Infinity>(), cert.clearance_upper_bound_m, 1e-12);
}

TEST(BoundsCertificate, UniformDistancesScaleWithAlpha) {
  const Team team(PaperTeamSpec());
  BoundsCertificateOptions o = Options(AlphaMode::kUniform);
  o.alpha_min = o.alpha_max = 1.0;
  const double at_one = CertifyBounds(team, o).clearance_lower_bound_m;
  o.alpha_min = 0.5;
  EXPECT_DOUBLE_EQ(CertifyBounds(team, o).clearance_lower_bound_m, 0.5 * at_one);
}

TEST(BoundsCertificate, IndependentAlphasNeverContradictedAndCoverUniform) {
  const Team team(PaperTeamSpec());
  BoundsCertificateOptions converge = Options(AlphaMode::kIndependent);
  converge.refine_boxes = 100'000;  // refine to the tolerance, past the default budget
  const BoundsCertificate independent = CertifyBounds(team, converge);
  const BoundsCertificate uniform = CertifyBounds(team, Options(AlphaMode::kUniform));
  EXPECT_LE(independent.clearance_lower_bound_m, uniform.clearance_upper_bound_m);
  EXPECT_LE(independent.clearance_upper_bound_m - independent.clearance_lower_bound_m, 1e-4);
  const double found = Falsify(team, false, 0.5, 1.0, 20000, 2);
  EXPECT_GE(found, independent.clearance_lower_bound_m - 1e-12);
  EXPECT_LE(found, independent.clearance_lower_bound_m * 1.05);
}

// Random teams: the paper's graph with the leaders moved (off the plane
// too), random bounds, and one follower with three leaders; the certified
// bound is never above what random falsification finds.
TEST(BoundsCertificate, RandomTeamsNeverContradicted) {
  for (unsigned seed = 0; seed < 12; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> jitter(-6.0, 6.0), unit(0.0, 1.0);
    TeamSpec spec = PaperTeamSpec();
    for (int b = 0; b < 3; ++b) {
      spec.agents[b].reference += Eigen::Vector3d(jitter(rng), jitter(rng), 0.5 * jitter(rng));
    }
    spec.agents[13] = Follower(14, {1, 4, 5}, {1.0 / 3, 1.0 / 3, 1.0 / 3});  // three leaders
    spec.follower_layers[0].beta_min = 0.1 + 0.15 * unit(rng);
    spec.follower_layers[0].beta_max = 0.55 + 0.2 * unit(rng);
    spec.follower_layers[1].beta_min = 0.25 + 0.08 * unit(rng);
    spec.follower_layers[1].beta_max = 0.6 + 0.1 * unit(rng);
    spec.alpha_min = 0.5 + 0.3 * unit(rng);
    const Team team(spec);
    for (AlphaMode mode : {AlphaMode::kUniform, AlphaMode::kIndependent}) {
      const BoundsCertificate cert = CertifyBounds(team, Options(mode));
      const bool uniform = mode == AlphaMode::kUniform;
      const double lo = team.alpha_min();
      const double found = Falsify(team, uniform, lo, uniform ? lo : 1.0, 4000, seed + 100);
      EXPECT_GE(found, cert.clearance_lower_bound_m - 1e-12) << "seed " << seed;
      EXPECT_LE(cert.clearance_lower_bound_m, cert.clearance_upper_bound_m);
      EXPECT_TRUE(cert.decided);
    }
  }
}

// Paper error 1: an AND over the axes cannot hold for a planar team (every
// z equal), yet the paper team certifies under the max over axes.
TEST(BoundsCertificate, PlanarPaperTeamCertifiesUnderTheMaxOverAxes) {
  const Team team(PaperTeamSpec());
  EXPECT_DOUBLE_EQ(team.References().row(2).cwiseAbs().maxCoeff(), 0.0);  // planar
  const BoundsCertificate cert = CertifyBounds(team, Options(AlphaMode::kUniform));
  EXPECT_TRUE(cert.safe);
  EXPECT_TRUE(cert.decided);
  EXPECT_GT(cert.clearance_lower_bound_m, 1.6);
}

// Paper error 2: the robust condition sums |(beta_ij - beta_hj) q_j| term by
// term, an upper bound on |q_i - q_h|. Here it exceeds 2 (delta + epsilon)
// on x at weights where the two followers are 1 m apart.
TEST(BoundsCertificate, TermByTermSumWouldCertifyACollision) {
  TeamSpec spec;
  spec.agents = {Leader(1, -100, 20), Leader(2, 100, 20), Leader(3, 0, 30), Leader(4, 0, 0)};
  spec.agents.push_back(Follower(5, {1, 2}, {0.5, 0.5}));
  spec.agents.push_back(Follower(6, {1, 2, 3}, {0.4, 0.4, 0.2}));
  spec.boundary_leaders = {1, 2, 3};
  spec.core_leader = 4;
  spec.follower_layers = {{{5, 6}, 0.05, 0.9}};
  spec.alpha_min = spec.alpha_max = 1.0;
  const Team team(spec);
  const BoundsCertificate cert = CertifyBounds(team, Options(AlphaMode::kUniform));
  EXPECT_FALSE(cert.safe);
  EXPECT_TRUE(cert.decided);
  EXPECT_EQ(cert.worst_pair[0], 5);
  EXPECT_EQ(cert.worst_pair[1], 6);
  // 6 stays 0.05 * 10 m above the segment 1-2 where 5 lives.
  EXPECT_NEAR(cert.clearance_lower_bound_m, 0.5, 1e-6);
  EXPECT_NEAR(cert.clearance_upper_bound_m, 0.5, 1e-6);
  // Weights the paper's sum accepts: 5 = (0.5, 0.5), 6 = (0.45, 0.45, 0.1).
  const Eigen::Vector3d a1(-100, 20, 0), a2(100, 20, 0), a3(0, 30, 0);
  const Eigen::Vector3d p5 = 0.5 * a1 + 0.5 * a2, p6 = 0.45 * a1 + 0.45 * a2 + 0.1 * a3;
  const double term_by_term_x = std::abs((0.5 - 0.45) * a1.x()) + std::abs((0.5 - 0.45) * a2.x()) +
                                std::abs((0.0 - 0.1) * a3.x());
  EXPECT_GT(term_by_term_x, cert.required_m);                      // "safe" by the printed sum
  EXPECT_LT((p5 - p6).lpNorm<Eigen::Infinity>(), cert.required_m);  // yet 1 m apart
}

// Paper error 3: identical leader sets and bounds → the pair can coincide.
TEST(BoundsCertificate, IdenticalLeaderSetsCanNeverBeCertified) {
  TeamSpec spec = PaperTeamSpec();
  spec.agents[15] = Follower(16, {5, 1}, {0.4, 0.6});  // same leaders as agent 8
  const Team team(spec);
  ASSERT_EQ(team.uncertifiable_pairs().size(), 1u);
  EXPECT_EQ(team.uncertifiable_pairs()[0], std::make_pair(8, 16));
  const BoundsCertificate cert = CertifyBounds(team, Options(AlphaMode::kUniform));
  EXPECT_FALSE(cert.safe);
  EXPECT_EQ(cert.clearance_upper_bound_m, 0.0);
  EXPECT_EQ(cert.worst_pair[0], 8);
  EXPECT_EQ(cert.worst_pair[1], 16);
  ASSERT_EQ(cert.uncertifiable_pairs.size(), 1u);
  AlphaMinOptions o;
  o.certificate = Options(AlphaMode::kUniform);
  EXPECT_FALSE(ComputeAlphaMin(team, o).found);
}

// Paper error 4: Algorithm 1 returns the first alpha that failed; the
// answer is the smallest that passed. The fast search agrees with the scan.
TEST(AlphaMin, ScanKeepsTheLastPassAndAgreesWithTheFastSearch) {
  const Team team(PaperTeamSpec());
  for (AlphaMode mode : {AlphaMode::kUniform, AlphaMode::kIndependent}) {
    AlphaMinOptions o;
    o.certificate = Options(mode);
    o.step = mode == AlphaMode::kUniform ? 0.01 : 0.05;
    const AlphaMinResult r = ComputeAlphaMin(team, o);
    ASSERT_TRUE(r.found);
    ASSERT_TRUE(r.scan_found);
    ASSERT_TRUE(r.grid_found);
    EXPECT_DOUBLE_EQ(r.scan_alpha_min, r.grid_alpha_min);
    EXPECT_NEAR(r.scan_first_failed, r.scan_alpha_min - o.step, 1e-12);
    EXPECT_GE(r.scan_alpha_min, r.alpha_min);
    EXPECT_LT(r.scan_alpha_min - r.alpha_min, o.step + o.precision);
    BoundsCertificateOptions c = o.certificate;
    c.alpha_min = r.scan_first_failed;
    EXPECT_FALSE(CertifyBounds(team, c).safe);  // what the printed algorithm returns is unsafe
    c.alpha_min = r.alpha_min;
    EXPECT_TRUE(CertifyBounds(team, c).safe);
    c.alpha_min = r.alpha_min - (mode == AlphaMode::kUniform ? 1e-6 : 2 * o.precision);
    EXPECT_FALSE(CertifyBounds(team, c).safe);
    EXPECT_EQ(r.certificate.worst_pair[0] != 0, true);
  }
}

TEST(AlphaMin, UniformIsRequiredOverUnitClearance) {
  const Team team(PaperTeamSpec());
  AlphaMinOptions o;
  o.certificate = Options(AlphaMode::kUniform);
  const AlphaMinResult r = ComputeAlphaMin(team, o);
  ASSERT_TRUE(r.found);
  EXPECT_NEAR(r.alpha_min, 1.6 / r.clearance_at_unit_alpha_m, 1e-12);
  EXPECT_EQ(r.evaluations, 1);
}

// Stopped early, alpha_min keeps what it certified and says why it stopped.
TEST(AlphaMin, InterruptedIndependentSearchSaysSo) {
  const Team team(PaperTeamSpec());
  AlphaMinOptions o;
  o.certificate = Options(AlphaMode::kIndependent);
  // Reports as often as the search can (between its batches of boxes): the
  // full search's count, then stopped half way.
  int total = 0;
  o.certificate.progress_interval_s = 1e-9;
  o.certificate.progress = [&](const BoundsProgress&) { return ++total > 0; };
  const AlphaMinResult full = ComputeAlphaMin(team, o);
  ASSERT_GT(total, 10);
  int calls = 0;
  o.certificate.progress = [&](const BoundsProgress&) { return ++calls < total / 2; };
  const AlphaMinResult cut = ComputeAlphaMin(team, o);
  EXPECT_EQ(cut.certificate.stop, BoundsStop::kInterrupted);
  EXPECT_LT(cut.evaluations, full.evaluations + 1);
  if (cut.found) EXPECT_GE(cut.alpha_min, full.alpha_min - 1e-12);  // never a smaller, uncertified value
  EXPECT_LE(cut.alpha_not_certified, full.alpha_min + 1e-12);
}

TEST(BoundsCertificate, RejectsBadOptions) {
  const Team team(PaperTeamSpec());
  BoundsCertificateOptions o;
  o.delta_m = -1;
  EXPECT_THROW(CertifyBounds(team, o), std::invalid_argument);
  o = BoundsCertificateOptions();
  o.alpha_min = 0.9;
  o.alpha_max = 0.5;
  EXPECT_THROW(CertifyBounds(team, o), std::invalid_argument);
  o = BoundsCertificateOptions();
  o.alpha_min = std::numeric_limits<double>::infinity();
  EXPECT_THROW(CertifyBounds(team, o), std::invalid_argument);
  o = BoundsCertificateOptions();
  o.budget_s = 0.0;
  EXPECT_THROW(CertifyBounds(team, o), std::invalid_argument);
  AlphaMinOptions a;
  a.step = -0.1;
  EXPECT_THROW(ComputeAlphaMin(team, a), std::invalid_argument);
}

// The team-wide first bound of a pair is never above the pair problem's
// own first bound (the same forms, without the simplex and the two-axis
// bound) nor above any admissible distance of the pair.
TEST(BoundsCertificate, TeamWideFirstBoundIsAValidCheapBound) {
  for (unsigned seed = 0; seed < 6; ++seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> jitter(-6.0, 6.0);
    TeamSpec spec = PaperTeamSpec();
    for (int b = 0; b < 3; ++b) spec.agents[b].reference += Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng));
    spec.agents[13] = Follower(14, {1, 4, 5}, {1.0 / 3, 1.0 / 3, 1.0 / 3});
    spec.follower_layers[1].beta_min = 0.25;
    spec.follower_layers[1].beta_max = 0.6;
    const Team team(spec);
    for (bool independent : {false, true}) {
      const bounds_internal::Variables vars = bounds_internal::MakeVariables(team, independent, 0.5, 1.0);
      const bounds_internal::RootForms forms(team, vars);
      std::vector<Weights> samples;
      for (int k = 0; k < 300; ++k) samples.push_back(RandomWeights(team, !independent, independent ? 0.5 : 1.0, 1.0, rng));
      bounds_internal::Scratch scratch;
      int positive = 0;
      for (int i = 0; i < team.size(); ++i) {
        for (int h = i + 1; h < team.size(); ++h) {
          const double cheap = forms.LowerBound(i, h);
          bounds_internal::PairProblem problem(team, vars, i, h);
          std::vector<double> box(problem.initial_lo());
          box.insert(box.end(), problem.initial_hi().begin(), problem.initial_hi().end());
          const int k = problem.num_vars();
          std::vector<double> toward(k);
          int split = 0;
          const double full = problem.LowerBound(box.data(), box.data() + k, 0.0, &split, toward.data(), scratch);
          EXPECT_LE(cheap, full + 1e-9) << "seed " << seed << " pair " << i << ", " << h;
          for (const Weights& w : samples) {
            const Eigen::Matrix3Xd r = Positions(team, w);
            EXPECT_LE(cheap, (r.col(i) - r.col(h)).lpNorm<Eigen::Infinity>() + 1e-9);
          }
          positive += cheap > 0;
        }
      }
      EXPECT_GT(positive, 0);  // it does prove something
    }
  }
}

// A search stopped early returns what it proved: weaker bounds, never
// wrong ones, and the pairs it had not settled.
TEST(BoundsCertificate, BoxLimitReturnsWhatWasProven) {
  const Team team(PaperTeamSpec());
  const BoundsCertificate full = CertifyBounds(team, Options(AlphaMode::kIndependent));
  BoundsCertificateOptions o = Options(AlphaMode::kIndependent);
  o.max_boxes = 5;
  const BoundsCertificate cut = CertifyBounds(team, o);
  EXPECT_EQ(cut.stop, BoundsStop::kMaxBoxes);
  EXPECT_LE(cut.boxes, 5);
  EXPECT_LE(cut.clearance_lower_bound_m, full.clearance_lower_bound_m + 1e-12);
  EXPECT_GE(cut.clearance_upper_bound_m, full.clearance_upper_bound_m - 1e-12);
  EXPECT_FALSE(cut.decided);  // 1.6 m lies between what five boxes prove
  EXPECT_GT(cut.open_pair_count, 0);
  EXPECT_FALSE(cut.open_pairs.empty());
  EXPECT_TRUE(full.decided && full.safe);
  EXPECT_EQ(full.open_pair_count, 0);
}

TEST(BoundsCertificate, ProgressSeesTheSearchAndCanStopIt) {
  const Team team(PaperTeamSpec());
  BoundsCertificateOptions o = Options(AlphaMode::kIndependent);
  std::vector<BoundsProgress> seen;
  o.progress_interval_s = 1e-9;  // every box
  o.progress = [&](const BoundsProgress& p) {
    seen.push_back(p);
    return seen.size() < 40;
  };
  const BoundsCertificate cert = CertifyBounds(team, o);
  EXPECT_EQ(cert.stop, BoundsStop::kInterrupted);
  ASSERT_EQ(seen.size(), 40u);
  for (size_t k = 1; k < seen.size(); ++k) {
    EXPECT_GE(seen[k].boxes, seen[k - 1].boxes);
    EXPECT_LE(seen[k].upper_m, seen[k - 1].upper_m);  // the witness only improves
  }
  EXPECT_DOUBLE_EQ(seen.back().required_m, 1.6);
  EXPECT_LE(cert.clearance_lower_bound_m, cert.clearance_upper_bound_m);
}

// The verdict first: with no refinement the search stops once it is
// settled, and the verdict is the refined search's.
TEST(BoundsCertificate, VerdictComesBeforeTheNumbers) {
  const Team team(PaperTeamSpec());
  BoundsCertificateOptions o = Options(AlphaMode::kUniform);
  const BoundsCertificate refined = CertifyBounds(team, o);
  o.refine_boxes = 0;
  const BoundsCertificate verdict = CertifyBounds(team, o);
  EXPECT_TRUE(verdict.safe && refined.safe);
  EXPECT_LE(verdict.boxes, refined.boxes);
  EXPECT_LE(verdict.clearance_lower_bound_m, refined.clearance_lower_bound_m + 1e-12);
  o.delta_m = 1.0;  // required 2.6 m: a witness settles it
  const BoundsCertificate unsafe = CertifyBounds(team, o);
  EXPECT_FALSE(unsafe.safe);
  EXPECT_TRUE(unsafe.decided);
  EXPECT_LE(unsafe.clearance_upper_bound_m, unsafe.required_m);
}

// Threads (dcdc/threads.hpp): the certificate of 1 thread, bitwise, for 2
// and 8 (boxes evaluated in batches, applied in the batch's order).
void ExpectSameCertificate(const BoundsCertificate& a, const BoundsCertificate& b, int threads) {
  SCOPED_TRACE("threads " + std::to_string(threads));
  EXPECT_EQ(a.safe, b.safe);
  EXPECT_EQ(a.decided, b.decided);
  EXPECT_EQ(a.stop, b.stop);
  EXPECT_EQ(a.clearance_lower_bound_m, b.clearance_lower_bound_m);
  EXPECT_EQ(a.clearance_upper_bound_m, b.clearance_upper_bound_m);
  EXPECT_EQ(a.worst_pair[0], b.worst_pair[0]);
  EXPECT_EQ(a.worst_pair[1], b.worst_pair[1]);
  EXPECT_EQ(a.witness_alphas, b.witness_alphas);
  ASSERT_EQ(a.witness_betas.size(), b.witness_betas.size());
  for (size_t f = 0; f < a.witness_betas.size(); ++f) EXPECT_EQ(a.witness_betas[f], b.witness_betas[f]) << f;
  EXPECT_EQ(a.open_pair_count, b.open_pair_count);
  EXPECT_EQ(a.open_pairs, b.open_pairs);
  EXPECT_EQ(a.candidate_pairs, b.candidate_pairs);
  EXPECT_EQ(a.boxes, b.boxes);
}

void ExpectSameForAnyThreadCount(const Team& team, const BoundsCertificateOptions& o) {
  const int before = Threads();
  SetThreads(1);
  const BoundsCertificate one = CertifyBounds(team, o);
  EXPECT_GT(one.boxes, 0);
  for (int threads : {2, 8}) {
    SetThreads(threads);
    ExpectSameCertificate(one, CertifyBounds(team, o), threads);
  }
  SetThreads(before);
}

TEST(BoundsCertificate, PaperTeamSameAnswerForAnyThreadCount) {
  const Team team(PaperTeamSpec());
  for (AlphaMode mode : {AlphaMode::kUniform, AlphaMode::kIndependent}) {
    SCOPED_TRACE(mode == AlphaMode::kUniform ? "uniform" : "independent");
    ExpectSameForAnyThreadCount(team, Options(mode));
    BoundsCertificateOptions unsafe = Options(mode);
    unsafe.delta_m = 1.0;  // a witness settles it
    ExpectSameForAnyThreadCount(team, unsafe);
  }
}

// A search stopped early by the box limit (a deterministic stop) too, on
// the paper team (the gap example's team as well).
TEST(BoundsCertificate, StoppedByTheBoxLimitSameAnswerForAnyThreadCount) {
  const Team team(PaperTeamSpec());
  BoundsCertificateOptions o = Options(AlphaMode::kIndependent);
  o.max_boxes = 300;
  ExpectSameForAnyThreadCount(team, o);
}

TEST(BoundsCertificate, ThousandAgentsSameAnswerForAnyThreadCount) {
  const Team team(testing::GridTeamSpec(1000));
  ASSERT_EQ(team.size(), 1000);
  for (AlphaMode mode : {AlphaMode::kUniform, AlphaMode::kIndependent}) {
    SCOPED_TRACE(mode == AlphaMode::kUniform ? "uniform" : "independent");
    BoundsCertificateOptions o = Options(mode);
    o.max_boxes = 1500;
    ExpectSameForAnyThreadCount(team, o);
  }
  // Wider bounds: many more candidate pairs, most open.
  const Team wide(testing::GridTeamSpec(1000, 8.0, 0.35, 0.65));
  BoundsCertificateOptions o = Options(AlphaMode::kUniform);
  o.max_boxes = 1500;
  ExpectSameForAnyThreadCount(wide, o);
}

TEST(AlphaMin, SameAnswerForAnyThreadCount) {
  const Team team(PaperTeamSpec());
  AlphaMinOptions o;
  o.certificate = Options(AlphaMode::kIndependent);
  o.precision = 1e-3;
  const int before = Threads();
  SetThreads(1);
  const AlphaMinResult one = ComputeAlphaMin(team, o);
  SetThreads(2);
  const AlphaMinResult two = ComputeAlphaMin(team, o);
  SetThreads(before);
  EXPECT_EQ(one.found, two.found);
  EXPECT_EQ(one.alpha_min, two.alpha_min);
  EXPECT_EQ(one.alpha_not_certified, two.alpha_not_certified);
  EXPECT_EQ(one.evaluations, two.evaluations);
  ExpectSameCertificate(one.certificate, two.certificate, 2);
  ExpectSameCertificate(one.team_certificate, two.team_certificate, 2);
}

// A long search on 2 threads still stops promptly: at the budget, and when
// the progress callback (Ctrl-C in Python) says so. The wide 1,000-agent
// team takes far longer than either.
TEST(BoundsCertificate, ParallelSearchStopsPromptlyAtTheBudgetAndOnInterrupt) {
  const Team team(testing::GridTeamSpec(1000, 8.0, 0.3, 0.7));
  const int before = Threads();
  SetThreads(2);
  BoundsCertificateOptions o = Options(AlphaMode::kIndependent);
  o.tolerance_m = 1e-9;
  o.refine_boxes = 2'000'000'000;
  o.budget_s = 0.3;
  const auto t0 = std::chrono::steady_clock::now();
  const BoundsCertificate budget = CertifyBounds(team, o);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(budget.stop, BoundsStop::kBudget);
  EXPECT_LT(took, 0.3 + 0.25);  // one batch past the deadline at most
  EXPECT_LE(budget.clearance_lower_bound_m, budget.clearance_upper_bound_m);

  o.budget_s = std::numeric_limits<double>::infinity();
  o.progress_interval_s = 0.01;
  std::chrono::steady_clock::time_point asked;
  int calls = 0;
  double first = -1.0;  // the broad phase before the first report is serial
  o.progress = [&](const BoundsProgress& p) {
    ++calls;
    if (first < 0) first = p.seconds;
    if (p.seconds < first + 0.2) return true;
    asked = std::chrono::steady_clock::now();
    return false;  // as a pending Ctrl-C
  };
  const BoundsCertificate interrupted = CertifyBounds(team, o);
  const double after = std::chrono::duration<double>(std::chrono::steady_clock::now() - asked).count();
  EXPECT_EQ(interrupted.stop, BoundsStop::kInterrupted);
  EXPECT_GT(calls, 1);
  EXPECT_LT(after, 0.25);  // returns right after the callback said stop
  SetThreads(before);
}

}  // namespace
}  // namespace dcdc
