// dcdc._core: the module file only dispatches to one binding file per domain.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void BindTeam(py::module_& m);
void BindDeformation(py::module_& m);
void BindFit(py::module_& m);
void BindSafety(py::module_& m);
void BindObstacles(py::module_& m);
void BindAutopilot(py::module_& m);
void BindSimulate(py::module_& m);
void BindThreads(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "dcdc C++ core: team model, B-spline weights, paths, layered deformation, fit, safety, quadcopter simulation";
  BindTeam(m);
  BindDeformation(m);
  BindFit(m);
  BindSafety(m);
  BindObstacles(m);
  BindAutopilot(m);
  BindSimulate(m);
  BindThreads(m);
}
