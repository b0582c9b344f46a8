// Bindings of dcdc/bspline.hpp, dcdc/path.hpp and dcdc/deformation.hpp.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "dcdc/deformation.hpp"

namespace py = pybind11;
using namespace dcdc;

namespace {

// Times as a (T,) float64 vector; scalars become one sample.
Eigen::VectorXd Times(const py::array_t<double, py::array::c_style | py::array::forcecast>& t) {
  if (t.ndim() > 1) throw std::invalid_argument("times must be a scalar or a 1-D array");
  return Eigen::Map<const Eigen::VectorXd>(t.data(), t.size());
}

py::array_t<double> Sample(const Deformation& d, const Eigen::VectorXd& params,
                           const Eigen::VectorXd& times, int order) {
  const int n = d.team().size();
  py::array_t<double> out({static_cast<py::ssize_t>(times.size()), static_cast<py::ssize_t>(n),
                           static_cast<py::ssize_t>(3)});
  Eigen::Map<RowMatrixXd> view(out.mutable_data(), times.size(), 3 * n);
  {
    py::gil_scoped_release release;
    d.Sample(params, times, order, view);
  }
  return out;
}

}  // namespace

void BindDeformation(py::module_& m) {
  py::class_<BSplineBasis>(m, "BSplineBasis", "Clamped B-spline basis on [t0, tf] (seconds).")
      .def_static("uniform", &BSplineBasis::Uniform, py::arg("degree"),
                  py::arg("num_control_points"), py::arg("t0"), py::arg("tf"))
      .def(py::init<int, std::vector<double>>(), py::arg("degree"), py::arg("knots"))
      .def_property_readonly("degree", &BSplineBasis::degree)
      .def_property_readonly("num_control_points", &BSplineBasis::num_control_points)
      .def_property_readonly("t0", &BSplineBasis::t0)
      .def_property_readonly("tf", &BSplineBasis::tf)
      .def_property_readonly("knots", &BSplineBasis::knots)
      .def("dense", &BSplineBasis::Dense, py::arg("t"), py::arg("order") = 0,
           "(num_control_points,) basis derivatives of `order` at t");

  py::class_<Path, std::shared_ptr<Path>>(m, "Path", "The team's nominal path d(t), ENU metres.")
      .def_property_readonly("t0", &Path::t0)
      .def_property_readonly("tf", &Path::tf)
      .def("describe", &Path::Describe)
      .def(
          "evaluate",
          [](const Path& p, const py::array_t<double, py::array::c_style | py::array::forcecast>& t,
             int order) {
            if (order < 0 || order > BSplineBasis::kMaxOrder) {
              throw std::invalid_argument("derivative order must be in 0..4, got " +
                                          std::to_string(order));
            }
            const Eigen::VectorXd times = Times(t);
            py::array_t<double> out({static_cast<py::ssize_t>(times.size()), static_cast<py::ssize_t>(3)});
            Eigen::Matrix3Xd d(3, order + 1);
            for (Eigen::Index k = 0; k < times.size(); ++k) {
              p.Evaluate(times[k], order, d);
              for (int a = 0; a < 3; ++a) out.mutable_at(k, a) = d(a, order);
            }
            return out;
          },
          py::arg("t"), py::arg("order") = 0,
          "d^order d / dt^order at times t (T,): (T, 3), metres / s^order");

  py::class_<EllipsePath, Path, std::shared_ptr<EllipsePath>>(m, "EllipsePath")
      .def(py::init<double, double, double, const Eigen::Vector3d&, double, double, double>(),
           py::arg("a_m"), py::arg("b_m"), py::arg("period_s"), py::arg("center_m"),
           py::arg("t0_s"), py::arg("tf_s"), py::arg("phase_rad") = 0.0,
           "d(t) = center + (a cos(2 pi t / period + phase), b sin(...), 0)");

  py::class_<WaypointPath, Path, std::shared_ptr<WaypointPath>>(m, "WaypointPath")
      .def(py::init([](const Eigen::VectorXd& times, const Eigen::MatrixX3d& points) {
             return std::make_shared<WaypointPath>(times, points.transpose());
           }),
           py::arg("times_s"), py::arg("points_m"),
           "quintic rest-to-rest interpolation; times (K,), points (K, 3) ENU metres")
      .def_property_readonly("times", &WaypointPath::times)
      .def_property_readonly("points",
                             [](const WaypointPath& p) { return Eigen::MatrixX3d(p.points().transpose()); });

  py::class_<Deformation, std::shared_ptr<Deformation>>(
      m, "Deformation",
      "The layered forward map: weights (B-spline control points) -> desired positions.")
      .def(py::init([](std::shared_ptr<const Team> team, std::shared_ptr<const Path> path,
                       const BSplineBasis& basis) {
             return std::make_shared<Deformation>(std::move(team), std::move(path), basis);
           }),
           py::arg("team"), py::arg("path"), py::arg("basis"))
      .def_property_readonly("team", &Deformation::team_ptr)
      .def_property_readonly("path", &Deformation::path_ptr)
      .def_property_readonly("basis", &Deformation::basis)
      .def_property_readonly("t0", &Deformation::t0)
      .def_property_readonly("tf", &Deformation::tf)
      .def_property_readonly("num_parameters", &Deformation::num_parameters)
      .def("alpha_offset", &Deformation::alpha_offset, py::arg("slot"))
      .def("beta_index",
           [](const Deformation& d, int id, int leader_slot, int c) {
             const Team& team = d.team();
             if (id < 1 || id > team.size() || team.agent(id - 1).layer == 1) {
               throw std::invalid_argument("beta_index: agent " + std::to_string(id) +
                                           " is not a follower");
             }
             const int m = static_cast<int>(team.agent(id - 1).leaders.size());
             if (leader_slot < 0 || leader_slot >= m || c < 0 || c >= d.basis().num_control_points()) {
               throw std::invalid_argument("beta_index: leader slot or control point out of range");
             }
             return d.beta_index(id - 1, leader_slot, c);
           },
           py::arg("id"), py::arg("leader_slot"), py::arg("c"),
           "index of control point c of beta between follower `id` and leaders(id)[slot]")
      .def("reference_parameters", &Deformation::ReferenceParameters,
           "alpha = 1 (clamped to its bounds), beta = reference weights, constant in time")
      .def(
          "positions",
          [](const Deformation& d, const Eigen::VectorXd& params,
             const py::array_t<double, py::array::c_style | py::array::forcecast>& t) {
            return Sample(d, params, Times(t), 0);
          },
          py::arg("params"), py::arg("t"),
          "desired positions at times t (T,): (T, N, 3) float64, ENU metres, ordered by id")
      .def(
          "derivative",
          [](const Deformation& d, const Eigen::VectorXd& params,
             const py::array_t<double, py::array::c_style | py::array::forcecast>& t, int order) {
            return Sample(d, params, Times(t), order);
          },
          py::arg("params"), py::arg("t"), py::arg("order"),
          "d^order p / dt^order at times t (T,): (T, N, 3), m/s^order; order 0..4")
      .def("alphas", &Deformation::Alphas, py::arg("params"), py::arg("t"), py::arg("order") = 0,
           "alpha of each boundary leader at t, in boundary_leaders order")
      .def("betas", &Deformation::Betas, py::arg("params"), py::arg("t"), py::arg("order") = 0,
           "per follower (followers order), its weights at t in leaders(id) order")
      .def("jacobian", &Deformation::Jacobian, py::arg("params"), py::arg("t"),
           py::arg("order") = 0,
           "sparse (3N, num_parameters) Jacobian of d^order p/dt^order at t (scipy.sparse)")
      .def("max_constraint_violation", &Deformation::MaxConstraintViolation, py::arg("params"));
}
