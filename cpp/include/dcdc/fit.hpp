// Fitting the deformation weights: the paper's "training" (§III, §V) done as
// one nonlinear least-squares problem solved with Ceres, plus the paper's own
// method (projected gradient descent) as a baseline.
//
// Unknowns: the B-spline control points of every boundary leader's alpha and
// every follower's betas (Deformation's parameter layout). Constraints, exact
// at every iterate and therefore at every t (partition of unity): Ceres works
// on box-constrained coordinates, and every point of the box maps to
// feasible weights:
//   * an alpha control point is its own coordinate, box [alpha_min, alpha_max];
//   * a follower's m weights at one control point come from m - 1 fractions
//     s_k in [0, 1] by stick breaking: beta_k = L_k + (U_k - L_k) s_k with
//     [L_k, U_k] = [max(lo, R - (m-1-k) hi), min(hi, R - (m-1-k) lo)],
//     R = 1 - sum_{j<k} beta_j, and the last weight the remainder R. The map
//     covers the capped simplex {sum = 1, lo <= beta <= hi}; for m = 2 it is
//     linear.
// Bounds: Ceres clips a step onto the box, and a clipped step loses most of
// its predicted decrease, so a fit with many weights on bounds crawled. The
// fit therefore runs active-set rounds: coordinates on a bound are held
// (their Jacobian columns zeroed, so the Gauss-Newton model stays exact for
// the rest), Ceres solves, and then the held coordinates whose full gradient
// points into the box (the KKT sign test) are released for the next round,
// until none would move or a round gains less than 1e-4 relative.
// (Tried first: a projection manifold on the capped simplex, linear
// convergence; MINUIT's sine transformation, stuck where alpha starts on
// alpha_max.) Steps: with smoothness or reference terms on (the default),
// Levenberg-Marquardt with the low-rank step of fit_lowrank.hpp (Ceres
// evaluates, the Woodbury identity solves), exact and linear in the team's
// size; for the paper's loss alone on small problems, Ceres' dogleg with
// dense normal equations; "dense_qr" on request. (Ceres' LM with CGNR, the
// first solver for large teams, took 13 s at N = 1000 where the low-rank
// step takes 0.6 s, and it stalled once starts near bounds moved freely: it
// was removed.)
// Objective, each term with its weight w (sum of squared residuals):
//   paper_loss  w * mean_k |mean_{i in Lp} p_i(t_k) - d(t_k)|^2 on a uniform
//               grid of `paper_loss_samples` times on [t0, tf] (paper eq. 7).
//               The report always gives the loss on `report_samples` times
//               (601, the paper's grid), whatever grid the fit used;
//   targets     w * mean over the target's times of sum over its agents of
//               |p_i(t) - target_i(t)|^2 on the chosen axes, target_i = d(t) +
//               offset (relative) or a fixed point (absolute);
//   smoothness  w * sum over weights and control points of h (Delta^m W / h^m)^2,
//               m = smoothness_order, h the knot spacing: approximately the
//               integral of the squared m-th time derivative of every weight;
//   clearance   w * sum over samples of dt (gate max(0, margin - c(p_i(t))))^2:
//               obstacles (c the distance bound O1 of obstacles.hpp) and
//               keep-in regions (c the depth O2) at sampled agents and times
//               (a squared hinge: zero while the agent keeps its margin);
//   feasibility w * sum over samples of dt |hinges of the vehicle's limits|^2
//               at sampled agents and times: the tilt, thrust and speed each
//               agent's desired motion needs beyond a vehicle profile's
//               limits (FeasibilityTerm below; zero while within them);
//   reference   w * sum over all control points of (W - W_ref)^2, the pull
//               toward the reference weights (alpha_ref = 1 clamped) that makes
//               the otherwise under-determined problem well posed.
// Structure: the residual of a time sample touches only the control points
// active at that time (degree + 1 per weight). The paper loss touches every
// follower's, so its Gauss-Newton matrix is block diagonal (smoothness and
// reference, one block per weight) plus a dense part of rank 2-3 per time
// sample; the low-rank step factors the blocks and applies that part by the
// Woodbury identity, O(P r^2) for P unknowns and r functional rows, and
// never forms the P x P matrix.
#pragma once

#include <Eigen/Core>
#include <array>
#include <functional>
#include <string>
#include <vector>

#include "dcdc/deformation.hpp"
#include "dcdc/obstacles.hpp"

namespace dcdc {

// Desired positions for some agents over a time window (or at one time).
struct ShapeTarget {
  std::vector<int> agents;              // agent indices (id - 1)
  Eigen::Matrix3Xd positions;           // 3 x agents.size(), metres
  bool relative = true;                 // target = d(t) + position, else position
  double t_begin = 0.0, t_end = 0.0;    // seconds; t_begin == t_end: one time
  int samples = 1;                      // uniform times on the window (>= 2 if a window)
  std::array<bool, 3> axes = {true, true, true};  // which of x, y, z count
  double weight = 1.0;
};

// A penalty that keeps agents' desired positions clear of an obstacle, or
// inside a region (docs/safety.md, "Obstacles"). At each sample (agent
// index agents[k], time times[k] s) the residual is
//   sqrt(weight dt_s) gate(p) max(0, margin_m - c(p)),  p = p_agent(t),
// c = OutsideClearance(pieces, p) (stay out of their union) or, with
// `inside`, InsideAnyClearance(pieces, p) (stay inside one of them). The
// gate, when gate_ramp_m > 0, is clamp((gate_half_m + gate_ramp_m -
// |gate_normal . p - gate_offset_m|) / gate_ramp_m, 0, 1): a wall's slab,
// inside which a vehicle must be in one of its windows. A hinge, not a
// barrier: the fit starts from infeasible plans too; the certificate, not
// the penalty, says whether the result is clear.
struct ClearanceTerm {
  bool inside = false;
  std::vector<ConvexPiece> pieces;
  Eigen::Vector3d gate_normal = Eigen::Vector3d::UnitX();
  double gate_offset_m = 0.0, gate_half_m = 0.0, gate_ramp_m = 0.0;
  double margin_m = 0.0;
  std::vector<int> agents;      // agent index (id - 1) of each sample
  std::vector<double> times;    // seconds, within the plan's interval
  double weight = 1.0;
  double dt_s = 1.0;            // the time each sample stands for
};

// A penalty that keeps agents' desired motion within a vehicle's limits
// (docs/guide.md, "Keeping within the vehicle's limits"). At each sample
// (agent index agents[k], time times[k] s), with v = p_i'(t) and a =
// p_i''(t) of that agent's desired position, the specific force the vehicle
// must produce (thrust per unit mass, with the body level and still air,
// as dcdc.feasibility reports it):
//   f = a + g e3 + (D1 v + D2 |v| v) / m        (m/s^2; |v| v per axis)
// and three residuals, each sqrt(weight dt_s) times a hinge:
//   tilt    max(0, |f_xy| - tan(tilt_max_rad) f_z)      m/s^2
//   thrust  max(0, |f| - thrust_max_n / m)               m/s^2
//   speed   max(0, |v| - speed_max_mps)                  m/s (1 m/s counts as 1 m/s^2)
// The tilt hinge is positive exactly when angle(f, e3) > tilt_max (or f
// points down), so its zero set is the tilt limit itself, not a surrogate;
// it is convex in f (a second-order cone), and f is affine in (a, v) for
// linear drag. A hinge, not a constraint: a finite weight trades the excess
// against the other terms, and the limits given here should carry a margin
// (dcdc.scenario uses [fit] feasibility_margin); dcdc.feasibility, not the
// penalty, says whether the result is within the limits. The core leader,
// which flies d(t) whatever the weights, cannot be helped: sample only
// agents with weights upstream (Fit skips samples that depend on none).
struct FeasibilityTerm {
  double tilt_max_rad = 1.5707963267948966;  // in (0, pi/2]; pi/2: no tilt limit
  double thrust_max_n = 0.0;        // collective thrust limit; 0 or infinity: none
  double speed_max_mps = 0.0;       // speed limit on |v|; 0 or infinity: none
  double mass_kg = 1.0;
  double gravity_mps2 = 9.81;
  Eigen::Vector3d drag_linear = Eigen::Vector3d::Zero();     // D1, N s/m per axis
  Eigen::Vector3d drag_quadratic = Eigen::Vector3d::Zero();  // D2, N s^2/m^2 per axis
  std::vector<int> agents;      // agent index (id - 1) of each sample
  std::vector<double> times;    // seconds, within the plan's interval
  double weight = 0.0;          // 0: off
  double dt_s = 1.0;            // the time each sample stands for
};

// The largest weight of any objective term. The objective is a sum of
// squared residuals, each scaled by sqrt(weight) (and the smoothness term by
// h^-m as well): a weight near the double range overflows to infinity and
// NaN (smoothness = 1e308 did, and crashed the solver). 1e12 leaves ~280
// orders of magnitude of headroom; the scenario loader allows up to 1e6.
constexpr double kMaxTermWeight = 1e12;

struct FitOptions {
  double paper_loss_weight = 1.0;   // weight of the paper's loss
  int paper_loss_samples = 0;       // the fit's grid for the paper's loss on [t0, tf];
                                    // 0: 3 per knot span + 1 (34 for 16 control
                                    // points) with a smoothness term, 8 without
  int report_samples = 601;         // grid of the reported paper loss (the paper's 601)
  std::vector<ShapeTarget> targets; // shape targets
  std::vector<ClearanceTerm> clearance;  // obstacles and keep-in regions
  FeasibilityTerm feasibility;           // the vehicle's limits (weight 0: off)
  double smoothness_weight = 1e-3;  // weight of the derivative penalty
  int smoothness_order = 2;         // m, 1..4, below the number of control points
  double reference_weight = 1e-3;   // weight of the pull toward reference weights
                                    // (1e-3: well conditioned; at 1e-6 the solves
                                    // crawl for 100+ iterations on large teams)
  int max_iterations = 200;         // trust-region iterations, all active-set rounds
  double cost_tolerance = 1e-11;    // stop once the objective is below this times its start
  double function_tolerance = 1e-7; // Ceres: relative cost decrease to stop (each active-set round)
  double gradient_tolerance = 1e-16;// Ceres: scaled gradient max-norm to stop
  double parameter_tolerance = 1e-14;// Ceres: relative step size to stop
  std::string linear_solver = "auto";// "auto", "lowrank", "dense_qr",
                                     // "dense_normal_cholesky" (see above)
  // Threads of Ceres' own evaluator, for the dense solvers only. Left at 1:
  // Ceres sums the cost and gradient per thread in the order its threads
  // finish, so its answer would depend on the count. The low-rank solver
  // (every large team) runs its residual blocks, gradient and blocks of the
  // step on dcdc::Threads() (threads.hpp) in an order that does not.
  int num_threads = 1;
  // Called after every iteration with (iteration, total cost); returning
  // false stops the fit (reported as not converged, "aborted").
  std::function<bool(int, double)> progress;

  // "" when the options can be used with `deformation`, else what is wrong.
  std::string IsValid(const Deformation& deformation) const;
};

struct TermCost {
  std::string name;     // "paper_loss", "targets", "clearance", "feasibility",
                        // "smoothness", "reference"
  double weight = 0.0;
  double before = 0.0;  // weighted term value at the initial weights
  double after = 0.0;   // ... at the result
};

struct FitReport {
  bool converged = false;
  std::string termination;   // "convergence", "no_convergence", "aborted", "failure"
  std::string message;       // the solver's own words
  std::string method;        // "ceres" or "sgd"
  std::string linear_solver; // what was used
  int iterations = 0;        // solver iterations (epochs for sgd)
  double seconds = 0.0;      // wall time of the fit
  double cost_before = 0.0, cost_after = 0.0;  // sum of the weighted terms
  double paper_loss_before = 0.0, paper_loss_after = 0.0;  // mean over the grid, unweighted
  double max_constraint_violation = 0.0;  // on the result's control points
  int num_parameters = 0;    // ambient unknowns
  int num_residuals = 0;
  std::vector<TermCost> terms;
  Eigen::VectorXd params;    // the fitted parameters (Deformation layout)

  double cost_before_terms() const {
    double sum = 0.0;
    for (const TermCost& t : terms) sum += t.before;
    return sum;
  }
};

// The paper's loss, mean over `samples` uniform times on [t0, tf] of
// |mean_{i in Lp} p_i(t) - d(t)|^2 (m^2).
double PaperLoss(const Deformation& deformation, const Eigen::VectorXd& params, int samples);

// The Ceres fit from `initial` (which must satisfy every constraint; see
// Deformation::MaxConstraintViolation). Throws std::invalid_argument for bad
// input, before Ceres is called, including an objective that is not finite
// at `initial` (the message names the term); an unconverged fit is
// reported, not thrown. A step whose cost or Jacobian is not finite is
// rejected, and if the result still were not finite, std::runtime_error is
// thrown rather than NaN weights returned.
FitReport Fit(const Deformation& deformation, const Eigen::VectorXd& initial,
              const FitOptions& options);

// The paper's method: gradient descent on the paper's loss alone, full batch
// over `samples` times per epoch, learning rate `learning_rate`, followed by
// a projection after every step: exact (alpha clipped, each weight group
// projected onto its capped simplex) or, as a plain clamp, every value
// clipped to its bounds (which loses sum = 1).
struct BaselineOptions {
  int epochs = 6000;
  double learning_rate = 0.01;
  int samples = 601;
  bool exact_projection = true;
  std::function<bool(int, double)> progress;  // (epoch, loss); false stops
  std::string IsValid() const;
};

FitReport FitBaseline(const Deformation& deformation, const Eigen::VectorXd& initial,
                      const BaselineOptions& options);

}  // namespace dcdc
