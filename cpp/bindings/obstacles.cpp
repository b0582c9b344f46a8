// Obstacles, keep-in regions and the fit's clearance terms (dcdc/obstacles.hpp,
// dcdc/fit.hpp); built from scenario files by dcdc.obstacles.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "dcdc/fit.hpp"
#include "dcdc/obstacles.hpp"

namespace py = pybind11;
using namespace dcdc;

void BindObstacles(py::module_& m) {
  py::class_<ConvexPiece>(m, "ConvexPiece",
                          "A convex piece: directions y_k (3, K), |y_k|_1 = 1, and supports h_k (m).")
      .def(py::init<>())
      .def(py::init([](const Eigen::Matrix3Xd& directions, const Eigen::VectorXd& support) {
             ConvexPiece piece{directions, support};
             const std::string problem = piece.IsValid();
             if (!problem.empty()) throw std::invalid_argument("convex piece: " + problem);
             return piece;
           }),
           py::arg("directions"), py::arg("support"))
      .def_readwrite("directions", &ConvexPiece::directions)
      .def_readwrite("support", &ConvexPiece::support)
      .def("is_valid", &ConvexPiece::IsValid);

  py::class_<Obstacle>(m, "Obstacle", "A union of convex pieces, active on [t_begin, t_end] s.")
      .def(py::init<>())
      .def_readwrite("pieces", &Obstacle::pieces)
      .def_readwrite("t_begin", &Obstacle::t_begin)
      .def_readwrite("t_end", &Obstacle::t_end)
      .def_readwrite("lower", &Obstacle::lower, "bounding box, m")
      .def_readwrite("upper", &Obstacle::upper, "bounding box, m")
      .def("is_valid", &Obstacle::IsValid);

  py::class_<Geofence>(m, "Geofence", "A keep-in region: one convex piece (none: no geofence).")
      .def(py::init<>())
      .def_readwrite("region", &Geofence::region)
      .def_property_readonly("enabled", &Geofence::enabled);

  py::class_<ClearanceTerm>(m, "ClearanceTerm", "A fit penalty for an obstacle or region (see dcdc/fit.hpp).")
      .def(py::init<>())
      .def_readwrite("inside", &ClearanceTerm::inside)
      .def_readwrite("pieces", &ClearanceTerm::pieces)
      .def_readwrite("gate_normal", &ClearanceTerm::gate_normal)
      .def_readwrite("gate_offset_m", &ClearanceTerm::gate_offset_m)
      .def_readwrite("gate_half_m", &ClearanceTerm::gate_half_m)
      .def_readwrite("gate_ramp_m", &ClearanceTerm::gate_ramp_m)
      .def_readwrite("margin_m", &ClearanceTerm::margin_m)
      .def_readwrite("agents", &ClearanceTerm::agents, "agent index (id - 1) of each sample")
      .def_readwrite("times", &ClearanceTerm::times, "time of each sample, s")
      .def_readwrite("weight", &ClearanceTerm::weight)
      .def_readwrite("dt_s", &ClearanceTerm::dt_s);

  m.def(
      "outside_clearance",
      [](const std::vector<ConvexPiece>& pieces, const Eigen::Vector3d& p) {
        return OutsideClearance(pieces, p);
      },
      py::arg("pieces"), py::arg("point"),
      "Chebyshev distance bound (O1) from a point to the union of pieces (m; negative inside).");
  m.def(
      "inside_clearance",
      [](const ConvexPiece& piece, const Eigen::Vector3d& p) { return InsideClearance(piece, p); },
      py::arg("piece"), py::arg("point"), "How far a point is inside a convex piece (O2, m).");
}
