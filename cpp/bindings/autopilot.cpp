// Bindings of dcdc/autopilot.hpp: the autopilots' parameters under the
// names the flight stacks give them (MPC_XY_P, PSC_VELXY_P, ...), so that a
// scenario's [vehicle] table and a ground station's parameter list read the
// same.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "dcdc/autopilot.hpp"

namespace py = pybind11;
using namespace dcdc;

namespace {

// "unit; must be positive" and the like, for a field's docstring.
template <class T>
std::string FieldDoc(const ParamField<T>& f) {
  std::ostringstream doc;
  if (*f.unit) doc << f.unit << "; ";
  switch (f.check) {
    case ParamField<T>::Check::kPositive: doc << "must be positive"; break;
    case ParamField<T>::Check::kNonNegative: doc << "must be >= 0"; break;
    case ParamField<T>::Check::kRange: doc << "must be in [" << f.low << ", " << f.high << "]"; break;
  }
  return doc.str();
}

// Binds each field of T::Fields() (dcdc/autopilot.hpp: the table IsValid
// checks) as a read-write attribute documented with its unit and range, a
// keyword constructor that rejects unknown names, `names()` and `as_dict()`.
template <class T>
void BindParams(py::class_<T>& cls) {
  const std::vector<ParamField<T>>& fields = T::Fields();
  std::vector<std::string> names;
  for (const ParamField<T>& f : fields) {
    names.emplace_back(f.name);
    cls.def_readwrite(f.name, f.member, FieldDoc(f).c_str());
  }
  cls.def(py::init([](const py::kwargs& kw) {
       T p;
       for (const auto& item : kw) {
         const std::string key = py::str(item.first);
         bool found = false;
         for (const ParamField<T>& f : T::Fields())
           if (key == f.name) {
             p.*(f.member) = item.second.cast<double>();
             found = true;
           }
         if (!found) throw py::type_error("unknown parameter '" + key + "'");
       }
       return p;
     }))
      .def_static("names", [names]() { return names; }, "the parameter names, in order")
      .def("as_dict",
           [](const T& p) {
             py::dict d;
             for (const ParamField<T>& f : T::Fields()) d[f.name] = p.*(f.member);
             return d;
           })
      .def("is_valid", &T::IsValid, "'' when valid, else what is wrong (names the parameter)");
}

}  // namespace

void BindAutopilot(py::module_& m) {
  py::class_<AttitudeLoopParams> att(m, "AttitudeLoopParams",
                                     "Attitude and rate loops of an autopilot profile: P gains 1/s, "
                                     "rate_gain 1/s, rate limits rad/s (dcdc/autopilot.hpp).");
  BindParams(att);

  py::class_<Px4Params> px4(m, "Px4Params",
                            "PX4 multicopter position control (offboard) under PX4's parameter "
                            "names; units in docs/simulator.md.");
  BindParams(px4);
  px4.def_readwrite("attitude", &Px4Params::attitude);

  py::class_<ArduPilotParams> ap(m, "ArduPilotParams",
                                 "ArduPilot Copter position control (GUIDED) under ArduPilot's "
                                 "parameter names, SI units (m, not cm; degrees for ANGLE_MAX).");
  BindParams(ap);
  ap.def_readwrite("attitude", &ArduPilotParams::attitude);
}
