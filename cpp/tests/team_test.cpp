#include "dcdc/team.hpp"

#include <gtest/gtest.h>

#include <functional>

#include "test_teams.hpp"

namespace dcdc {
namespace {

using testing::Follower;
using testing::Leader;
using testing::PaperTeamSpec;

AgentSpec& AgentById(TeamSpec& spec, int id) {
  for (AgentSpec& a : spec.agents) if (a.id == id) return a;
  throw std::logic_error("no such agent in the test spec");
}

// Builds the spec after `mutate` and expects a TeamError about `agent` with
// every string of `needles` in its message.
void ExpectTeamError(const std::function<void(TeamSpec&)>& mutate, int agent,
                     const std::vector<std::string>& needles) {
  TeamSpec spec = PaperTeamSpec();
  mutate(spec);
  try {
    Team team(spec);
    FAIL() << "expected a TeamError about agent " << agent;
  } catch (const TeamError& e) {
    EXPECT_EQ(e.agent(), agent) << e.what();
    for (const auto& needle : needles) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
          << "'" << needle << "' not in: " << e.what();
    }
  }
}

TEST(Team, PaperTeamStructure) {
  const Team team(PaperTeamSpec());
  EXPECT_EQ(team.size(), 16);
  EXPECT_EQ(team.num_layers(), 3);
  EXPECT_EQ(team.boundary(), (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(team.core(), 3);
  EXPECT_EQ(team.pure_followers().size(), 9u);
  EXPECT_EQ(team.agent(8).leaders, (std::vector<int>{4, 1}));  // agent 9 led by 5 and 2
  EXPECT_EQ(team.agent(5).layer, 2);
  EXPECT_EQ(team.agent(15).layer, 3);
  EXPECT_DOUBLE_EQ(team.agent(6).beta_min, 0.2);
  EXPECT_DOUBLE_EQ(team.agent(12).beta_max, 0.65);
  EXPECT_TRUE(team.warnings().empty());
  // Agent 9 = (p5 + p2) / 2 with p5 = (a1 + a2) / 2: (-19.5, -3.75, 0).
  EXPECT_TRUE(team.agent(8).reference.isApprox(Eigen::Vector3d(-19.5, -3.75, 0)));
  // Every follower precedes none of its leaders in the evaluation order.
  std::vector<int> position(16, -1);
  for (size_t k = 0; k < team.followers().size(); ++k) position[team.followers()[k]] = k;
  for (int i : team.followers()) {
    for (int j : team.agent(i).leaders) EXPECT_LT(position[j], position[i]);
  }
  EXPECT_NE(team.Summary().find("layer 3 (pure followers): {8..16}"), std::string::npos)
      << team.Summary();
}

TEST(Team, ReferenceWeightsComputedFromPositions) {
  TeamSpec spec = PaperTeamSpec();
  AgentSpec& nine = AgentById(spec, 9);
  nine.weights.clear();
  nine.has_reference = true;
  // 0.4 p5 + 0.6 p2 with p5 = (-13, 7.5), p2 = (-26, -15).
  nine.reference = Eigen::Vector3d(0.4 * -13 + 0.6 * -26, 0.4 * 7.5 + 0.6 * -15, 0);
  const Team team(spec);
  ASSERT_EQ(team.agent(8).reference_weights.size(), 2u);
  EXPECT_NEAR(team.agent(8).reference_weights[0], 0.4, 1e-9);
  EXPECT_NEAR(team.agent(8).reference_weights[1], 0.6, 1e-9);
}

TEST(ReferenceWeights, NearestReachablePointWhenOutside) {
  // Segment from (0,0,0) to (10,0,0), weights in [0.35, 0.65]: reachable
  // x in [3.5, 6.5]. Target x = 9 -> weight of the second leader at 0.65.
  Eigen::Matrix3Xd leaders = Eigen::Matrix3Xd::Zero(3, 2);
  leaders(0, 1) = 10;
  double distance = 0;
  const Eigen::VectorXd w =
      ReferenceWeights(leaders, Eigen::Vector3d(9, 1, 0), 0.35, 0.65, &distance);
  EXPECT_NEAR(w[1], 0.65, 1e-12);
  EXPECT_NEAR(w.sum(), 1.0, 1e-15);
  EXPECT_NEAR(distance, std::hypot(2.5, 1.0), 1e-9);
}

TEST(ReferenceWeights, TiesBrokenTowardUniformAndBoundsKept) {
  // Five coplanar leaders: many weight sets reproduce the centre.
  Eigen::Matrix3Xd leaders(3, 5);
  leaders << 10, -10, 0, 0, 0,  //
      0, 0, 10, -10, 0,         //
      0, 0, 0, 0, 0;
  double distance = 1;
  const Eigen::VectorXd w =
      ReferenceWeights(leaders, Eigen::Vector3d::Zero(), 0.1, 0.5, &distance);
  EXPECT_LT(distance, 1e-9);
  EXPECT_LT((w - Eigen::VectorXd::Constant(5, 0.2)).norm(), 1e-6);
  // A target that needs a bound active: close to leader 1.
  const Eigen::VectorXd v =
      ReferenceWeights(leaders, Eigen::Vector3d(8, 0, 0), 0.1, 0.5, &distance);
  EXPECT_GE(v.minCoeff(), 0.1 - 1e-15);
  EXPECT_LE(v.maxCoeff(), 0.5 + 1e-15);
  EXPECT_NEAR(v.sum(), 1.0, 1e-14);
  EXPECT_NEAR(v[0], 0.5, 1e-12);
  // Best reachable x with w0 = 0.5 and the rest >= 0.1: 5 - 10 w1, w1 = 0.1 -> 4.
  EXPECT_NEAR(distance, 4.0, 1e-6);
}

TEST(TeamValidation, DuplicateId) {
  ExpectTeamError([](TeamSpec& s) { s.agents.push_back(Leader(3, 1, 1)); }, 3,
                  {"defined twice"});
}

TEST(TeamValidation, IdBeyondN) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 12).id = 40; }, 40,
                  {"1..N", "N = 16", "missing: 12"});
}

TEST(TeamValidation, NonPositiveId) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 12).id = -2; }, 0, {"positive", "-2"});
}

TEST(TeamValidation, UnknownLeader) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 9).leaders = {5, 42}; }, 9,
                  {"leader 42", "not an agent"});
}

TEST(TeamValidation, UnknownAgentInLayer) {
  ExpectTeamError([](TeamSpec& s) { s.follower_layers[1].agents.push_back(77); }, 0,
                  {"layer 3", "77", "not an agent"});
}

TEST(TeamValidation, LedByItself) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 9).leaders = {9, 2}; }, 9,
                  {"led by itself", "cycle"});
}

TEST(TeamValidation, LedByLaterLayer) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 6).leaders = {2, 12}; }, 6,
                  {"(layer 2) is led by agent 12 of layer 3", "L1"});
}

TEST(TeamValidation, LedBySameLayerIsACycleRisk) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 9).leaders = {5, 10}; }, 9,
                  {"agent 10 of layer 3", "same or a later layer"});
}

TEST(TeamValidation, PrimaryLeaderWithLeaders) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 2).leaders = {1}; }, 2,
                  {"primary leader", "cannot have leaders"});
}

TEST(TeamValidation, AgentInNoLayer) {
  ExpectTeamError([](TeamSpec& s) { s.follower_layers[1].agents.pop_back(); }, 16,
                  {"in no layer"});
}

TEST(TeamValidation, AgentInTwoLayers) {
  ExpectTeamError([](TeamSpec& s) { s.follower_layers[1].agents.push_back(5); }, 5,
                  {"listed twice", "in layer 2", "in layer 3"});
}

TEST(TeamValidation, EmptyLayerBreaksNesting) {
  ExpectTeamError(
      [](TeamSpec& s) { s.follower_layers.insert(s.follower_layers.begin() + 1, LayerSpec{}); },
      0, {"layer 3 has no agents", "nested"});
}

TEST(TeamValidation, InfeasibleBoundsTooManyLeaders) {
  // Three leaders x beta_min 0.35 = 1.05 > 1.
  ExpectTeamError(
      [](TeamSpec& s) {
        AgentById(s, 9).leaders = {5, 2, 1};
        AgentById(s, 9).weights = {0.35, 0.35, 0.3};
      },
      9, {"infeasible bounds", "3 leaders", "1.05 > 1"});
}

TEST(TeamValidation, InfeasibleBoundsTooFewLeaders) {
  // One leader x beta_max 0.6 < 1.
  ExpectTeamError(
      [](TeamSpec& s) {
        AgentById(s, 5).leaders = {1};
        AgentById(s, 5).weights = {1.0};
      },
      5, {"infeasible bounds", "0.6 < 1"});
}

TEST(TeamValidation, UnreachableReferencePosition) {
  ExpectTeamError(
      [](TeamSpec& s) {
        AgentById(s, 9).weights.clear();
        AgentById(s, 9).has_reference = true;
        AgentById(s, 9).reference = Eigen::Vector3d(-19.5, 0.0, 0);  // 3.75 m off the segment
      },
      9, {"cannot reach its reference position (-19.5, 0, 0)", "leaders 5, 2", "[0.35, 0.65]"});
}

TEST(TeamValidation, WeightsOutOfBounds) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 9).weights = {0.2, 0.8}; }, 9,
                  {"weight 0.2", "outside [0.35, 0.65]"});
}

TEST(TeamValidation, WeightsNotSummingToOne) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 9).weights = {0.6, 0.6}; }, 9,
                  {"sum to 1.2"});
}

TEST(TeamValidation, WeightsDisagreeWithReference) {
  ExpectTeamError(
      [](TeamSpec& s) {
        AgentById(s, 9).has_reference = true;
        AgentById(s, 9).reference = Eigen::Vector3d(-19.0, -3.75, 0);
      },
      9, {"weights place it at (-19.5, -3.75, 0)", "0.5 m from its reference"});
}

TEST(TeamValidation, NotFiniteNumbers) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 2).reference.y() = NAN; }, 2,
                  {"not finite", "nan"});
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 9).weights[0] = INFINITY; }, 9,
                  {"weight inf is not finite"});
  ExpectTeamError([](TeamSpec& s) { s.follower_layers[0].beta_max = NAN; }, 0,
                  {"layer 2", "beta_max = nan"});
  ExpectTeamError([](TeamSpec& s) { s.alpha_min = -INFINITY; }, 0, {"alpha_min = -inf"});
}

TEST(TeamValidation, BadBounds) {
  ExpectTeamError([](TeamSpec& s) { s.alpha_min = 1.5; }, 0, {"alpha_min = 1.5 exceeds"});
  ExpectTeamError([](TeamSpec& s) { s.alpha_min = 0.0; }, 0, {"must be positive"});
  ExpectTeamError([](TeamSpec& s) { s.follower_layers[1].beta_max = 1.2; }, 0,
                  {"layer 3", "must lie in [0, 1]"});
}

TEST(TeamValidation, CoreLeaderOffOrigin) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 4).reference.x() = 1.0; }, 4,
                  {"core leader", "origin", "(1, 0, 0)"});
}

TEST(TeamValidation, FollowerWithoutLeaders) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 12).leaders.clear(); }, 12, {"no leaders"});
}

TEST(TeamValidation, FollowerWithoutReferenceOrWeights) {
  ExpectTeamError([](TeamSpec& s) { AgentById(s, 12).weights.clear(); }, 12,
                  {"reference position or weights"});
}

TEST(TeamValidation, IdenticalInNeighbourSetsWarn) {
  TeamSpec spec = PaperTeamSpec();
  AgentById(spec, 10).leaders = {2, 5};  // same set as agent 9: {5, 2}
  const Team team(spec);
  ASSERT_EQ(team.warnings().size(), 1u);
  EXPECT_NE(team.warnings()[0].find("agents 9 and 10 have the same leaders {2, 5}"),
            std::string::npos)
      << team.warnings()[0];
  EXPECT_EQ(team.uncertifiable_pairs(), (std::vector<std::pair<int, int>>{{9, 10}}));
}

}  // namespace
}  // namespace dcdc
