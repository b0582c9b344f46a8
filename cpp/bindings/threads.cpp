// Bindings of dcdc/threads.hpp: how many threads the core's loops use.
#include <pybind11/pybind11.h>

#include "dcdc/threads.hpp"

namespace py = pybind11;

void BindThreads(py::module_& m) {
  m.def("threads", &dcdc::Threads,
        "Threads each parallel loop of the core uses (default: the machine's cores).");
  m.def("set_threads", &dcdc::SetThreads, py::arg("n"),
        "Sets the threads every parallel loop of the core uses (1..1024); results do not depend on it.");
  m.def("limit_this_thread", &dcdc::LimitThisThread, py::arg("n"),
        "The core's loops called from this OS thread use at most n threads (0: no limit); results do not "
        "depend on it.");
  m.def("hardware_threads", &dcdc::HardwareThreads,
        "The cores this process may run on (its CPU affinity), at least 1.");
}
