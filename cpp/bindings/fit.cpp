// Bindings of dcdc/fit.hpp.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <sstream>

#include "dcdc/fit.hpp"

namespace py = pybind11;
using namespace dcdc;

namespace {

py::dict ReportToDict(const FitReport& r) {
  py::dict d;
  d["converged"] = r.converged;
  d["termination"] = r.termination;
  d["message"] = r.message;
  d["method"] = r.method;
  d["linear_solver"] = r.linear_solver;
  d["iterations"] = r.iterations;
  d["seconds"] = r.seconds;
  d["cost_before"] = r.cost_before;
  d["cost_after"] = r.cost_after;
  d["paper_loss_before"] = r.paper_loss_before;
  d["paper_loss"] = r.paper_loss_after;
  d["max_constraint_violation"] = r.max_constraint_violation;
  d["num_parameters"] = r.num_parameters;
  d["num_residuals"] = r.num_residuals;
  py::dict terms;
  for (const TermCost& t : r.terms) {
    py::dict term;
    term["weight"] = t.weight;
    term["before"] = t.before;
    term["after"] = t.after;
    terms[py::str(t.name)] = term;
  }
  d["terms"] = terms;
  d["params"] = r.params;
  return d;
}

// Wraps a Python progress callable (or none) so that it runs with the GIL,
// Ctrl-C stops the fit, and an exception in the callable is kept and
// re-raised after the C++ call returns.
struct Progress {
  py::object callable;
  std::exception_ptr error;
  std::function<bool(int, double)> Function() {
    return [this](int iteration, double cost) {
      py::gil_scoped_acquire acquire;
      try {
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
        if (!callable.is_none()) {
          py::object keep_going = callable(iteration, cost);
          if (!keep_going.is_none() && !keep_going.cast<bool>()) return false;
        }
        return true;
      } catch (...) {
        error = std::current_exception();
        return false;
      }
    };
  }
};

// Runs fit(deformation, initial, options) without the GIL, with the Python
// progress callable wired in; returns the report as a dict.
template <typename Options, typename FitFunction>
py::dict RunFit(FitFunction fit, const Deformation& deformation, const Eigen::VectorXd& initial,
                Options options, py::object progress) {
  Progress wrapper{progress, nullptr};
  options.progress = wrapper.Function();
  FitReport report;
  {
    py::gil_scoped_release release;
    report = fit(deformation, initial, options);
  }
  if (wrapper.error) std::rethrow_exception(wrapper.error);
  return ReportToDict(report);
}

}  // namespace

void BindFit(py::module_& m) {
  py::class_<ShapeTarget>(m, "ShapeTarget",
                          "Desired positions of some agents over a time window (or one time).")
      .def(py::init<>())
      .def_readwrite("agents", &ShapeTarget::agents, "agent indices (id - 1)")
      .def_readwrite("positions", &ShapeTarget::positions, "(3, len(agents)) metres")
      .def_readwrite("relative", &ShapeTarget::relative, "target = d(t) + position")
      .def_readwrite("t_begin", &ShapeTarget::t_begin)
      .def_readwrite("t_end", &ShapeTarget::t_end)
      .def_readwrite("samples", &ShapeTarget::samples)
      .def_readwrite("axes", &ShapeTarget::axes)
      .def_readwrite("weight", &ShapeTarget::weight);

  py::class_<FeasibilityTerm>(m, "FeasibilityTerm",
                              "A fit penalty on the tilt, thrust and speed each sampled agent needs "
                              "beyond a vehicle's limits (see dcdc/fit.hpp).")
      .def(py::init<>())
      .def_readwrite("tilt_max_rad", &FeasibilityTerm::tilt_max_rad, "tilt limit, (0, pi/2]; pi/2: none")
      .def_readwrite("thrust_max_n", &FeasibilityTerm::thrust_max_n, "collective thrust limit, N; 0: none")
      .def_readwrite("speed_max_mps", &FeasibilityTerm::speed_max_mps, "speed limit, m/s; 0: none")
      .def_readwrite("mass_kg", &FeasibilityTerm::mass_kg)
      .def_readwrite("gravity_mps2", &FeasibilityTerm::gravity_mps2)
      .def_readwrite("drag_linear", &FeasibilityTerm::drag_linear, "N s/m per axis")
      .def_readwrite("drag_quadratic", &FeasibilityTerm::drag_quadratic, "N s^2/m^2 per axis")
      .def_readwrite("agents", &FeasibilityTerm::agents, "agent index (id - 1) of each sample")
      .def_readwrite("times", &FeasibilityTerm::times, "time of each sample, s")
      .def_readwrite("weight", &FeasibilityTerm::weight, "0: off")
      .def_readwrite("dt_s", &FeasibilityTerm::dt_s, "the time each sample stands for, s")
      .def("__repr__", [](const FeasibilityTerm& f) {
        std::ostringstream s;
        s << "FeasibilityTerm(weight=" << f.weight << ", samples=" << f.agents.size()
          << ", tilt_max_rad=" << f.tilt_max_rad << ", thrust_max_n=" << f.thrust_max_n
          << ", speed_max_mps=" << f.speed_max_mps << ")";
        return s.str();
      });

  py::class_<FitOptions>(m, "FitOptions", "Options of the Ceres fit (see dcdc/fit.hpp).")
      .def(py::init<>())
      .def_readwrite("paper_loss_weight", &FitOptions::paper_loss_weight)
      .def_readwrite("paper_loss_samples", &FitOptions::paper_loss_samples,
                     "fit grid of the paper loss; 0 = automatic (8 or 3 per knot span, see fit.hpp)")
      .def_readwrite("report_samples", &FitOptions::report_samples)
      .def_readwrite("targets", &FitOptions::targets)
      .def_readwrite("clearance", &FitOptions::clearance, "obstacle and keep-in penalties (ClearanceTerm)")
      .def_readwrite("feasibility", &FitOptions::feasibility,
                     "the vehicle-limit penalty (FeasibilityTerm; weight 0: off)")
      .def_readwrite("smoothness_weight", &FitOptions::smoothness_weight)
      .def_readwrite("smoothness_order", &FitOptions::smoothness_order)
      .def_readwrite("reference_weight", &FitOptions::reference_weight)
      .def_readwrite("max_iterations", &FitOptions::max_iterations)
      .def_readwrite("cost_tolerance", &FitOptions::cost_tolerance)
      .def_readwrite("function_tolerance", &FitOptions::function_tolerance)
      .def_readwrite("gradient_tolerance", &FitOptions::gradient_tolerance)
      .def_readwrite("parameter_tolerance", &FitOptions::parameter_tolerance)
      .def_readwrite("linear_solver", &FitOptions::linear_solver)
      .def_readwrite("num_threads", &FitOptions::num_threads)
      .def("is_valid", &FitOptions::IsValid, py::arg("deformation"),
           "'' when usable with `deformation`, else what is wrong")
      .def("__repr__", [](const FitOptions& o) {
        std::ostringstream s;
        s << "FitOptions(paper_loss_weight=" << o.paper_loss_weight
          << ", paper_loss_samples=" << o.paper_loss_samples << ", targets=" << o.targets.size()
          << ", smoothness_weight=" << o.smoothness_weight
          << ", smoothness_order=" << o.smoothness_order
          << ", reference_weight=" << o.reference_weight
          << ", max_iterations=" << o.max_iterations << ", linear_solver='" << o.linear_solver
          << "')";
        return s.str();
      });

  py::class_<BaselineOptions>(m, "BaselineOptions",
                              "The paper's method: projected gradient descent on its loss.")
      .def(py::init<>())
      .def_readwrite("epochs", &BaselineOptions::epochs)
      .def_readwrite("learning_rate", &BaselineOptions::learning_rate)
      .def_readwrite("samples", &BaselineOptions::samples)
      .def_readwrite("exact_projection", &BaselineOptions::exact_projection,
                     "True: project onto the capped simplex; False: clamp (loses sum = 1)")
      .def("__repr__", [](const BaselineOptions& o) {
        std::ostringstream s;
        s << "BaselineOptions(epochs=" << o.epochs << ", learning_rate=" << o.learning_rate
          << ", samples=" << o.samples << ", exact_projection=" << (o.exact_projection ? "True" : "False")
          << ")";
        return s.str();
      });

  m.def(
      "fit",
      [](const Deformation& deformation, const Eigen::VectorXd& initial, FitOptions options,
         py::object progress) { return RunFit(Fit, deformation, initial, options, progress); },
      py::arg("deformation"), py::arg("initial"), py::arg("options"),
      py::arg("progress") = py::none(),
      "Ceres fit from `initial` (feasible parameters); returns the report as a dict with "
      "'params'. progress(iteration, cost) may return False to stop. Releases the GIL.");

  m.def(
      "fit_baseline",
      [](const Deformation& deformation, const Eigen::VectorXd& initial, BaselineOptions options,
         py::object progress) {
        return RunFit(FitBaseline, deformation, initial, options, progress);
      },
      py::arg("deformation"), py::arg("initial"), py::arg("options"),
      py::arg("progress") = py::none(), "The paper's projected SGD; report dict as fit().");

  m.def("paper_loss", &PaperLoss, py::arg("deformation"), py::arg("params"), py::arg("samples") = 601,
        "mean over `samples` uniform times of |mean_{Lp} p - d|^2, m^2");
}
