// Bindings of dcdc/safety.hpp and dcdc/segments.hpp.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>
#include <memory>

#include "dcdc/safety.hpp"
#include "dcdc/segments.hpp"

namespace py = pybind11;
using namespace dcdc;

namespace {

template <typename T>
py::array_t<T> ToArray(const std::vector<T>& v) {
  py::array_t<T> out(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), out.mutable_data());
  return out;
}

void BindSegments(py::module_& m) {
  m.def(
      "near_segment_pairs",
      [](const Eigen::Ref<const RowMatrixXd>& lo, const Eigen::Ref<const RowMatrixXd>& hi, int agents,
         double threshold) {
        SegmentPairs p;
        {
          py::gil_scoped_release release;
          p = NearSegmentPairs(lo, hi, agents, threshold);
        }
        return py::make_tuple(ToArray(p.segment), ToArray(p.first), ToArray(p.second), ToArray(p.gap));
      },
      py::arg("lo"), py::arg("hi"), py::arg("agents"), py::arg("threshold"),
      "NearSegmentPairs (dcdc/segments.hpp): (segment, i, j, gap) arrays of the pairs i < j whose boxes "
      "(rows k * agents + i of lo, hi) on one segment are nearer than threshold, sorted. Releases the GIL.");
  m.def(
      "segment_lower_bound",
      [](const Eigen::Ref<const RowMatrixXd>& a, const Eigen::Ref<const RowMatrixXd>& b,
         const Eigen::Ref<const RowMatrixXd>& e) {
        Eigen::VectorXd value, s;
        {
          py::gil_scoped_release release;
          SegmentLowerBound(a, b, e, &value, &s);
        }
        return py::make_tuple(value, s);
      },
      py::arg("a"), py::arg("b"), py::arg("e"),
      "SegmentLowerBound (dcdc/segments.hpp): (value, s), min over s in [0, 1] of max_q |a_q + s b_q| - e_q "
      "row by row. Releases the GIL.");
}

AlphaMode ParseMode(const std::string& mode) {
  if (mode == "uniform") return AlphaMode::kUniform;
  if (mode == "independent") return AlphaMode::kIndependent;
  throw std::invalid_argument("alpha mode must be 'uniform' or 'independent', got '" + mode + "'");
}

// Ids as the user knows them: witness weights keyed by agent id.
py::dict BoundsDict(const Team& team, const BoundsCertificate& c, double delta_m, double epsilon_m) {
  py::dict d;
  d["safe"] = c.safe;
  d["decided"] = c.decided;
  d["verdict"] = c.safe ? "SAFE" : (c.decided ? "NOT CERTIFIED" : "UNDECIDED");
  d["stopped"] = BoundsStopName(c.stop);
  d["mode"] = c.alpha_mode == AlphaMode::kUniform ? "uniform" : "independent";
  d["alpha_range"] = std::vector<double>{c.alpha_min, c.alpha_max};
  d["clearance_lower_bound_m"] = c.clearance_lower_bound_m;
  d["clearance_upper_bound_m"] = c.clearance_upper_bound_m;
  d["required_m"] = c.required_m;
  d["delta_m"] = delta_m;
  d["epsilon_m"] = epsilon_m;
  d["worst_pair"] = std::vector<int>{c.worst_pair[0], c.worst_pair[1]};
  py::list open;
  for (const auto& [a, b] : c.open_pairs) open.append(std::vector<int>{a, b});
  d["open_pair_count"] = c.open_pair_count;
  d["open_pairs"] = open;
  py::dict alphas, betas;
  for (size_t s = 0; s < team.boundary().size(); ++s) {
    alphas[py::str(std::to_string(team.boundary()[s] + 1))] = c.witness_alphas[static_cast<int>(s)];
  }
  for (size_t k = 0; k < team.followers().size(); ++k) {
    const Agent& a = team.agent(team.followers()[k]);
    py::dict w;
    for (size_t j = 0; j < a.leaders.size(); ++j) {
      w[py::str(std::to_string(a.leaders[j] + 1))] = c.witness_betas[k][static_cast<int>(j)];
    }
    betas[py::str(std::to_string(a.id))] = w;
  }
  py::dict witness;
  witness["alpha"] = alphas;
  witness["beta"] = betas;
  d["witness"] = witness;
  py::list uncertifiable;
  for (const auto& [a, b] : c.uncertifiable_pairs) uncertifiable.append(std::vector<int>{a, b});
  d["uncertifiable_pairs"] = uncertifiable;
  d["candidate_pairs"] = c.candidate_pairs;
  d["boxes"] = c.boxes;
  d["seconds"] = c.seconds;
  return d;
}

// The search's progress as a dict for `callback` (None: none), about every
// `interval_s`; either way Ctrl-C (a pending KeyboardInterrupt) stops the
// search, which then returns what it proved. Called without the GIL.
// The callback is held by a shared pointer: the search copies the function
// without the GIL, and the last copy goes with the options, under the GIL.
BoundsProgressFn MakeProgress(py::object callback, bool* interrupted) {
  auto held = std::make_shared<py::object>(std::move(callback));
  return [held, interrupted](const BoundsProgress& p) {
    const py::object& callback = *held;
    py::gil_scoped_acquire acquire;
    if (PyErr_CheckSignals() != 0) {
      PyErr_Clear();
      *interrupted = true;
      return false;
    }
    if (callback.is_none()) return true;
    py::dict d;
    d["phase"] = p.phase;
    d["pairs_done"] = p.pairs_done;
    d["pairs_total"] = p.pairs_total;
    d["open_pairs"] = p.open_pairs;
    d["boxes"] = p.boxes;
    d["lower_m"] = p.lower_m;
    d["upper_m"] = p.upper_m;
    d["required_m"] = p.required_m;
    d["seconds"] = p.seconds;
    d["budget_s"] = p.budget_s;
    d["seconds_left"] = p.seconds_left;
    try {
      py::object keep_going = callback(d);
      return keep_going.is_none() || keep_going.cast<bool>();
    } catch (py::error_already_set& error) {
      if (!error.matches(PyExc_KeyboardInterrupt)) throw;  // the callback's own error
      *interrupted = true;  // Ctrl-C while the callback ran
      return false;
    }
  };
}

BoundsCertificateOptions MakeBoundsOptions(const std::string& mode, double delta_m, double epsilon_m,
                                           double alpha_min, double alpha_max, double tolerance_m,
                                           double budget_s, long long max_boxes, long long refine_boxes,
                                           double progress_interval_s) {
  BoundsCertificateOptions o;
  o.alpha_mode = ParseMode(mode);
  o.delta_m = delta_m;
  o.epsilon_m = epsilon_m;
  o.alpha_min = alpha_min;
  o.alpha_max = alpha_max;
  o.tolerance_m = tolerance_m;
  o.budget_s = budget_s;
  o.max_boxes = max_boxes;
  o.refine_boxes = refine_boxes;
  o.progress_interval_s = progress_interval_s;
  return o;
}

}  // namespace

void BindSafety(py::module_& m) {
  BindSegments(m);
  py::class_<PlanCertificateOptions>(m, "PlanCertificateOptions")
      .def(py::init<>())
      .def_readwrite("delta_m", &PlanCertificateOptions::delta_m)
      .def_readwrite("epsilon_m", &PlanCertificateOptions::epsilon_m)
      .def_readwrite("segment_s", &PlanCertificateOptions::segment_s)
      .def_readwrite("broad_phase_m", &PlanCertificateOptions::broad_phase_m)
      .def_readwrite("obstacles", &PlanCertificateOptions::obstacles)
      .def_readwrite("geofence", &PlanCertificateOptions::geofence)
      .def("is_valid", &PlanCertificateOptions::IsValid);

  m.def(
      "certify_plan",
      [](const Deformation& deformation, const Eigen::VectorXd& params,
         const PlanCertificateOptions& options) {
        PlanCertificate c;
        {
          py::gil_scoped_release release;
          c = CertifyPlan(deformation, params, options);
        }
        py::dict d;
        d["safe"] = c.safe;
        d["clearance_lower_bound_m"] = c.clearance_lower_bound_m;
        d["lower_bound_is_threshold"] = c.lower_bound_is_threshold;
        d["sampled_min_m"] = c.sampled_min_m;
        d["required_m"] = c.required_m;
        d["worst_pair"] = std::vector<int>{c.worst_pair[0], c.worst_pair[1]};
        d["worst_time_s"] = c.worst_time_s;
        d["sampled_pair"] = std::vector<int>{c.sampled_pair[0], c.sampled_pair[1]};
        d["sampled_time_s"] = c.sampled_time_s;
        d["containment_ok"] = c.containment_ok;
        d["max_constraint_violation"] = c.max_constraint_violation;
        d["delta_m"] = options.delta_m;
        d["epsilon_m"] = options.epsilon_m;
        d["segments"] = c.segments;
        d["segment_s"] = (deformation.tf() - deformation.t0()) / c.segments;
        d["candidate_pairs"] = c.candidate_pairs;
        d["max_interpolation_error_m"] = c.max_interpolation_error_m;
        // No obstacle (geofence): None rather than infinity, which JSON lacks.
        const auto finite_or_none = [](double v) -> py::object {
          return std::isfinite(v) ? py::object(py::float_(v)) : py::object(py::none());
        };
        d["obstacles_ok"] = c.obstacles_ok;
        d["obstacle_clearance_lower_bound_m"] = finite_or_none(c.obstacle_clearance_lower_bound_m);
        d["obstacle_sampled_min_m"] = finite_or_none(c.obstacle_sampled_min_m);
        const bool any = c.worst_obstacle >= 0;
        d["worst_obstacle"] = any ? py::object(py::int_(c.worst_obstacle)) : py::object(py::none());
        d["worst_obstacle_agent"] = any ? py::object(py::int_(c.worst_obstacle_agent)) : py::object(py::none());
        d["worst_obstacle_time_s"] = any ? py::object(py::float_(c.worst_obstacle_time_s)) : py::object(py::none());
        d["obstacle_candidates"] = c.obstacle_candidates;
        d["geofence_ok"] = c.geofence_ok;
        d["geofence_clearance_lower_bound_m"] = finite_or_none(c.geofence_clearance_lower_bound_m);
        const bool fenced = options.geofence.enabled();
        d["geofence_worst_agent"] = fenced ? py::object(py::int_(c.geofence_worst_agent)) : py::object(py::none());
        d["geofence_worst_time_s"] = fenced ? py::object(py::float_(c.geofence_worst_time_s)) : py::object(py::none());
        d["seconds"] = c.seconds;
        return d;
      },
      py::arg("deformation"), py::arg("params"), py::arg("options"),
      "The plan certificate (see dcdc/safety.hpp) as a dict. Releases the GIL.");

  constexpr double nan = std::numeric_limits<double>::quiet_NaN();
  constexpr double inf = std::numeric_limits<double>::infinity();
  m.def(
      "certify_bounds",
      [](const Team& team, const std::string& mode, double delta_m, double epsilon_m, double alpha_min,
         double alpha_max, double tolerance_m, double budget_s, long long max_boxes, long long refine_boxes,
         py::object progress, double progress_interval_s) {
        BoundsCertificateOptions o = MakeBoundsOptions(mode, delta_m, epsilon_m, alpha_min, alpha_max, tolerance_m,
                                                       budget_s, max_boxes, refine_boxes, progress_interval_s);
        bool interrupted = false;
        o.progress = MakeProgress(progress, &interrupted);
        BoundsCertificate c;
        {
          py::gil_scoped_release release;
          c = CertifyBounds(team, o);
        }
        return BoundsDict(team, c, delta_m, epsilon_m);
      },
      py::arg("team"), py::arg("mode") = "uniform", py::arg("delta_m") = 0.5, py::arg("epsilon_m") = 0.3,
      py::arg("alpha_min") = nan, py::arg("alpha_max") = nan, py::arg("tolerance_m") = 1e-4,
      py::arg("budget_s") = inf, py::arg("max_boxes") = BoundsCertificateOptions().max_boxes,
      py::arg("refine_boxes") = BoundsCertificateOptions().refine_boxes, py::arg("progress") = py::none(),
      py::arg("progress_interval_s") = 0.5,
      "The bounds certificate (dcdc/safety.hpp) as a dict: every admissible weight keeps every "
      "pair more than 2 (delta + epsilon) apart, or the witness weights that break it. NaN alpha "
      "bounds: the team's. progress(dict) is called about every progress_interval_s and stops the "
      "search when it returns False; Ctrl-C stops it too ('stopped': 'interrupted'). Releases the GIL.");

  m.def(
      "alpha_min",
      [](const Team& team, const std::string& mode, double delta_m, double epsilon_m, double alpha_max,
         double step, double precision, double tolerance_m, double budget_s, long long max_boxes,
         long long refine_boxes, py::object progress, double progress_interval_s) {
        AlphaMinOptions o;
        o.certificate = MakeBoundsOptions(mode, delta_m, epsilon_m, nan, alpha_max, tolerance_m, budget_s, max_boxes,
                                          refine_boxes, progress_interval_s);
        bool interrupted = false;
        o.certificate.progress = MakeProgress(progress, &interrupted);
        o.step = step;
        o.precision = precision;
        AlphaMinResult r;
        {
          py::gil_scoped_release release;
          r = ComputeAlphaMin(team, o);
        }
        py::dict d;
        d["mode"] = mode;
        d["found"] = r.found;
        d["alpha_min"] = r.found ? py::object(py::float_(r.alpha_min)) : py::object(py::none());
        d["alpha_max"] = r.alpha_max;
        d["binding_pair"] = std::vector<int>{r.certificate.worst_pair[0], r.certificate.worst_pair[1]};
        if (mode == "uniform") d["clearance_at_unit_alpha_m"] = r.clearance_at_unit_alpha_m;
        d["alpha_not_certified"] = r.alpha_not_certified;
        d["certificate"] = BoundsDict(team, r.certificate, delta_m, epsilon_m);
        d["team_certificate"] = BoundsDict(team, r.team_certificate, delta_m, epsilon_m);
        d["evaluations"] = r.evaluations;
        d["seconds"] = r.seconds;
        if (step > 0) {
          py::dict scan;
          scan["step"] = step;
          scan["grid_alpha_min"] = r.grid_found ? py::object(py::float_(r.grid_alpha_min)) : py::object(py::none());
          scan["scan_alpha_min"] = r.scan_found ? py::object(py::float_(r.scan_alpha_min)) : py::object(py::none());
          scan["first_failed"] = std::isnan(r.scan_first_failed) ? py::object(py::none())
                                                                 : py::object(py::float_(r.scan_first_failed));
          scan["scan_evaluations"] = r.scan_evaluations;
          scan["scan_seconds"] = r.scan_seconds;
          d["scan"] = scan;
        }
        return d;
      },
      py::arg("team"), py::arg("mode") = "uniform", py::arg("delta_m") = 0.5, py::arg("epsilon_m") = 0.3,
      py::arg("alpha_max") = nan, py::arg("step") = 0.0, py::arg("precision") = 1e-4,
      py::arg("tolerance_m") = 1e-4, py::arg("budget_s") = inf,
      py::arg("max_boxes") = BoundsCertificateOptions().max_boxes,
      py::arg("refine_boxes") = BoundsCertificateOptions().refine_boxes, py::arg("progress") = py::none(),
      py::arg("progress_interval_s") = 0.5,
      "alpha_min (dcdc/safety.hpp) as a dict; step > 0 also runs the paper's scan. Releases the GIL.");
}
