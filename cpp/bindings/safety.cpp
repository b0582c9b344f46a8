// Bindings of dcdc/safety.hpp.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "dcdc/safety.hpp"

namespace py = pybind11;
using namespace dcdc;

void BindSafety(py::module_& m) {
  py::class_<PlanCertificateOptions>(m, "PlanCertificateOptions")
      .def(py::init<>())
      .def_readwrite("delta_m", &PlanCertificateOptions::delta_m)
      .def_readwrite("epsilon_m", &PlanCertificateOptions::epsilon_m)
      .def_readwrite("segment_s", &PlanCertificateOptions::segment_s)
      .def_readwrite("broad_phase_m", &PlanCertificateOptions::broad_phase_m)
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
        d["seconds"] = c.seconds;
        return d;
      },
      py::arg("deformation"), py::arg("params"), py::arg("options"),
      "The plan certificate (see dcdc/safety.hpp) as a dict. Releases the GIL.");
}
