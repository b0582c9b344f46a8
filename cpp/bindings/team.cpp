// Bindings of dcdc/team.hpp.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <sstream>

#include "dcdc/team.hpp"

namespace py = pybind11;
using namespace dcdc;

void BindTeam(py::module_& m) {
  // dcdc.TeamError(ValueError) with .agent (id, 0 if none) and .key. The
  // module attribute keeps the type alive; the translator borrows it.
  static PyObject* team_error_type =
      py::exception<TeamError>(m, "TeamError", PyExc_ValueError).ptr();
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const TeamError& e) {
      py::object instance = py::reinterpret_borrow<py::object>(team_error_type)(e.what());
      instance.attr("agent") = e.agent();
      instance.attr("key") = e.key();
      PyErr_SetObject(team_error_type, instance.ptr());
    }
  });

  py::class_<AgentSpec>(m, "AgentSpec", "One agent as written in a scenario file.")
      .def(py::init([](int id, std::optional<Eigen::Vector3d> reference, std::vector<int> leaders,
                       std::vector<double> weights) {
             AgentSpec a;
             a.id = id;
             a.has_reference = reference.has_value();
             if (reference) a.reference = *reference;
             a.leaders = std::move(leaders);
             a.weights = std::move(weights);
             return a;
           }),
           py::arg("id"), py::arg("reference") = py::none(),
           py::arg("leaders") = std::vector<int>{}, py::arg("weights") = std::vector<double>{},
           "reference: (3,) metres relative to d(t), or None for a follower given by weights")
      .def_readwrite("id", &AgentSpec::id)
      .def_property_readonly("reference",
                             [](const AgentSpec& a) -> std::optional<Eigen::Vector3d> {
                               if (!a.has_reference) return std::nullopt;
                               return a.reference;
                             })
      .def_readwrite("leaders", &AgentSpec::leaders)
      .def_readwrite("weights", &AgentSpec::weights)
      .def("__repr__", [](const AgentSpec& a) {
        std::ostringstream s;
        s << "AgentSpec(id=" << a.id << ", leaders=" << a.leaders.size() << ")";
        return s.str();
      });

  py::class_<LayerSpec>(m, "LayerSpec", "Agents first appearing in one follower layer and its beta bounds.")
      .def(py::init([](std::vector<int> agents, double beta_min, double beta_max) {
             return LayerSpec{std::move(agents), beta_min, beta_max};
           }),
           py::arg("agents"), py::arg("beta_min"), py::arg("beta_max"))
      .def_readwrite("agents", &LayerSpec::agents)
      .def_readwrite("beta_min", &LayerSpec::beta_min)
      .def_readwrite("beta_max", &LayerSpec::beta_max);

  py::class_<TeamSpec>(m, "TeamSpec", "A team as written in a scenario file, before validation.")
      .def(py::init([](std::vector<AgentSpec> agents, std::vector<int> boundary_leaders,
                       int core_leader, std::vector<LayerSpec> follower_layers, double alpha_min,
                       double alpha_max, double reach_tolerance_m) {
             TeamSpec s;
             s.agents = std::move(agents);
             s.boundary_leaders = std::move(boundary_leaders);
             s.core_leader = core_leader;
             s.follower_layers = std::move(follower_layers);
             s.alpha_min = alpha_min;
             s.alpha_max = alpha_max;
             s.reach_tolerance_m = reach_tolerance_m;
             return s;
           }),
           py::arg("agents"), py::arg("boundary_leaders"), py::arg("core_leader"),
           py::arg("follower_layers"), py::arg("alpha_min") = 0.5, py::arg("alpha_max") = 1.0,
           py::arg("reach_tolerance_m") = 1e-3)
      .def_readwrite("agents", &TeamSpec::agents)
      .def_readwrite("boundary_leaders", &TeamSpec::boundary_leaders)
      .def_readwrite("core_leader", &TeamSpec::core_leader)
      .def_readwrite("follower_layers", &TeamSpec::follower_layers)
      .def_readwrite("alpha_min", &TeamSpec::alpha_min)
      .def_readwrite("alpha_max", &TeamSpec::alpha_max)
      .def_readwrite("reach_tolerance_m", &TeamSpec::reach_tolerance_m);

  py::class_<Team, std::shared_ptr<Team>>(
      m, "Team",
      "A validated team (ids 1..N, arrays ordered by id). Raises TeamError naming the agent.")
      .def(py::init<const TeamSpec&>(), py::arg("spec"))
      .def_property_readonly("size", &Team::size)
      .def("__len__", &Team::size)
      .def_property_readonly("num_layers", &Team::num_layers)
      .def_property_readonly("agent_ids",
                             [](const Team& t) {
                               std::vector<int> ids;
                               for (const Agent& a : t.agents()) ids.push_back(a.id);
                               return ids;
                             })
      .def_property_readonly(
          "boundary_leaders",
          [](const Team& t) {
            std::vector<int> ids;
            for (int i : t.boundary()) ids.push_back(i + 1);
            return ids;
          },
          "ids of B, in file order")
      .def_property_readonly("core_leader", [](const Team& t) { return t.core() + 1; })
      .def_property_readonly(
          "followers",
          [](const Team& t) {
            std::vector<int> ids;
            for (int i : t.followers()) ids.push_back(i + 1);
            return ids;
          },
          "follower ids in evaluation order (every leader before its followers)")
      .def_property_readonly(
          "pure_followers",
          [](const Team& t) {
            std::vector<int> ids;
            for (int i : t.pure_followers()) ids.push_back(i + 1);
            return ids;
          },
          "ids of L_p")
      .def("layer", [](const Team& t, int id) { return t.agent(id - 1).layer; }, py::arg("id"),
           "layer in which agent `id` first appears (1 = primary leader)")
      .def("leaders",
           [](const Team& t, int id) {
             std::vector<int> ids;
             for (int j : t.agent(id - 1).leaders) ids.push_back(j + 1);
             return ids;
           },
           py::arg("id"), "in-neighbour ids N_i of agent `id`")
      .def("reference_weights", [](const Team& t, int id) { return t.agent(id - 1).reference_weights; },
           py::arg("id"), "beta_ij at the reference, in the order of leaders(id)")
      .def("beta_bounds",
           [](const Team& t, int id) {
             const Agent& a = t.agent(id - 1);
             return std::make_pair(a.beta_min, a.beta_max);
           },
           py::arg("id"))
      .def_property_readonly("alpha_min", &Team::alpha_min)
      .def_property_readonly("alpha_max", &Team::alpha_max)
      .def("layer_bounds", [](const Team& t, int k) { return std::make_pair(t.beta_min(k), t.beta_max(k)); },
           py::arg("k"), "(beta_k_min, beta_k_max) of agents new in layer k + 1")
      .def_property_readonly("references", &Team::References,
                             "(3, N) reference positions, metres; followers' = sum beta a_j")
      .def_property_readonly("warnings", &Team::warnings)
      .def_property_readonly("uncertifiable_pairs", &Team::uncertifiable_pairs,
                             "(id, id) followers with identical in-neighbour sets")
      .def("summary", &Team::Summary)
      .def("__repr__", [](const Team& t) {
        return "Team(" + std::to_string(t.size()) + " agents, " + std::to_string(t.num_layers()) +
               " layers)";
      });

  m.def("reference_weights",
        [](const Eigen::Matrix3Xd& leaders, const Eigen::Vector3d& target, double lo, double hi) {
          double distance = 0;
          Eigen::VectorXd w = ReferenceWeights(leaders, target, lo, hi, &distance);
          return std::make_pair(w, distance);
        },
        py::arg("leaders"), py::arg("target"), py::arg("lo"), py::arg("hi"),
        "Admissible weights closest to reproducing target from leaders (3, n): (weights, distance_m).");
}
