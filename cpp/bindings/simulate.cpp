// Bindings of dcdc/quadcopter.hpp, dcdc/control.hpp and dcdc/simulate.hpp.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>
#include <optional>
#include <sstream>

#include "dcdc/simulate.hpp"

namespace py = pybind11;
using namespace dcdc;

namespace {

// Keyword construction for option structs: T(**kwargs) sets each field;
// an unknown name raises TypeError naming it.
template <class T>
void SetFields(T* object, const py::kwargs& kwargs) {
  py::object self = py::cast(object, py::return_value_policy::reference);
  for (const auto& item : kwargs) {
    const std::string key = py::str(item.first);
    if (!py::hasattr(self, key.c_str()) || key.rfind("_", 0) == 0) {
      throw py::type_error(std::string(py::str(py::type::of(self).attr("__name__"))) +
                           ": unknown option '" + key + "'");
    }
    self.attr(key.c_str()) = item.second;
  }
}

template <class T>
std::string Repr(const T& object, const char* name, std::initializer_list<const char*> fields) {
  py::object self = py::cast(object);
  std::ostringstream out;
  out << name << "(";
  bool first = true;
  for (const char* f : fields) {
    out << (first ? "" : ", ") << f << "=" << std::string(py::repr(self.attr(f)));
    first = false;
  }
  out << ")";
  return out.str();
}

template <class V>
py::array Owned(V&& values, std::vector<py::ssize_t> shape) {
  using T = typename std::decay_t<V>::value_type;
  auto* heap = new std::decay_t<V>(std::move(values));
  py::capsule owner(heap, [](void* p) { delete static_cast<std::decay_t<V>*>(p); });
  return py::array_t<T>(shape, heap->data(), owner);
}

py::array OwnedBool(std::vector<std::uint8_t>&& values, std::vector<py::ssize_t> shape) {
  auto* heap = new std::vector<std::uint8_t>(std::move(values));
  py::capsule owner(heap, [](void* p) { delete static_cast<std::vector<std::uint8_t>*>(p); });
  return py::array(py::dtype::of<bool>(), shape, heap->data(), owner);
}

py::dict ResultDict(SimulationResult&& r) {
  const py::ssize_t T = static_cast<py::ssize_t>(r.times.size()), N = r.num_agents;
  py::dict d;
  d["t"] = Owned(std::move(r.times), {T});
  d["position"] = Owned(std::move(r.position), {T, N, 3});
  d["desired_position"] = Owned(std::move(r.desired_position), {T, N, 3});
  d["velocity"] = Owned(std::move(r.velocity), {T, N, 3});
  d["desired_velocity"] = Owned(std::move(r.desired_velocity), {T, N, 3});
  d["quaternion"] = Owned(std::move(r.quaternion), {T, N, 4});
  d["euler"] = Owned(std::move(r.euler), {T, N, 3});
  d["angular_velocity"] = Owned(std::move(r.angular_velocity), {T, N, 3});
  d["thrust"] = Owned(std::move(r.thrust), {T, N});
  d["rotor_speed"] = Owned(std::move(r.rotor_speed), {T, N, 4});
  d["saturated"] = OwnedBool(std::move(r.saturated), {T, N});
  d["status"] = Owned(std::move(r.status), {T, N});
  d["min_distance"] = Owned(std::move(r.min_distance), {T});
  d["agent_max_tracking_error_m"] = Owned(std::move(r.agent_max_tracking_error_m), {N});
  d["steps"] = r.steps;
  d["vehicle_steps"] = r.vehicle_steps;
  d["seconds"] = r.seconds;
  d["completed"] = r.completed;
  d["end_time_s"] = r.end_time_s;
  d["max_tracking_error_m"] = r.max_tracking_error_m;
  d["max_tracking_error_agent_index"] = r.max_tracking_error_agent;
  d["max_tracking_error_time_s"] = r.max_tracking_error_time_s;
  d["min_actual_distance_m"] = r.min_actual_distance_m;
  d["min_distance_pair_index"] = std::vector<int>{r.min_distance_pair[0], r.min_distance_pair[1]};
  d["min_distance_time_s"] = r.min_distance_time_s;
  d["saturated_steps"] = r.saturated_steps;
  d["saturated_vehicles"] = r.saturated_vehicles;
  d["near_singular_steps"] = r.near_singular_steps;
  d["non_finite_steps"] = r.non_finite_steps;
  d["max_tilt_rad"] = r.max_tilt_rad;
  d["tilt_limited_steps"] = r.tilt_limited_steps;
  d["max_tilt_setpoint_rad"] = r.max_tilt_setpoint_rad;
  d["max_rotor_speed"] = r.max_rotor_speed;
  d["tracking_within_delta"] = r.tracking_within_delta;
  d["distance_above_2epsilon"] = r.distance_above_2epsilon;
  d["first_delta_exceeded_time_s"] = r.first_delta_exceeded_time_s;
  d["first_delta_exceeded_agent_index"] = r.first_delta_exceeded_agent;
  d["first_separation_broken_time_s"] = r.first_separation_broken_time_s;
  d["first_separation_broken_pair_index"] =
      std::vector<int>{r.first_separation_broken_pair[0], r.first_separation_broken_pair[1]};
  d["setpoint_updates"] = r.setpoint_updates;
  d["setpoint_updates_lost"] = r.setpoint_updates_lost;
  return d;
}

using Rows3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

void CheckRows(const VehicleBank& bank, Eigen::Index rows, const char* name) {
  if (rows != bank.size())
    throw std::invalid_argument(std::string(name) + " has " + std::to_string(rows) +
                                " rows; the bank has " + std::to_string(bank.size()) + " vehicles");
}

// An (N, 3) float64 array argument as rows; None gives NaN rows when allowed.
Rows3 AsRows3(const VehicleBank& bank, const py::object& value, const char* name, bool none_is_nan) {
  if (value.is_none()) {
    if (!none_is_nan) throw std::invalid_argument(std::string(name) + " is required");
    return Rows3::Constant(bank.size(), 3, std::numeric_limits<double>::quiet_NaN());
  }
  const Array a = Array::ensure(value);
  if (!a) throw std::invalid_argument(std::string(name) + " must be an array of numbers");
  if (a.ndim() != 2 || a.shape(1) != 3)
    throw std::invalid_argument(std::string(name) + " must have shape (" + std::to_string(bank.size()) +
                                ", 3), got ndim " + std::to_string(a.ndim()) +
                                (a.ndim() == 2 ? " with " + std::to_string(a.shape(1)) + " columns" : ""));
  CheckRows(bank, a.shape(0), name);
  return Eigen::Map<const Rows3>(a.data(), a.shape(0), 3);
}

// A (T, R, 3) float64 array argument as T * R rows; *ticks and *rows set from the first.
Rows3 AsTicks(const py::object& value, const char* name, int* ticks, int* rows) {
  const Array a = Array::ensure(value);
  if (!a) throw std::invalid_argument(std::string(name) + " must be an array of numbers");
  if (a.ndim() != 3 || a.shape(2) != 3)
    throw std::invalid_argument(std::string(name) + " must have shape (ticks, rows, 3), got ndim " +
                                std::to_string(a.ndim()));
  if (*rows < 0) {
    *ticks = static_cast<int>(a.shape(0));
    *rows = static_cast<int>(a.shape(1));
  } else if (a.shape(0) != *ticks || a.shape(1) != *rows) {
    throw std::invalid_argument(std::string(name) + " must have shape (" + std::to_string(*ticks) + ", " +
                                std::to_string(*rows) + ", 3) like position");
  }
  return Eigen::Map<const Rows3>(a.data(), a.shape(0) * a.shape(1), 3);
}

}  // namespace

void BindSimulate(py::module_& m) {
  py::class_<QuadParams>(m, "QuadParams",
                         "Quadcopter parameters (paper Table I by default). SI units: kg, m, "
                         "kg m^2, N s^2 (thrust_factor b), N m s^2 (drag_factor k), rad/s, s. "
                         "layout 'plus' or 'x'; max_rotor_speed <= 0 means "
                         "sqrt(thrust_to_weight) * hover speed; ground_z NaN = no ground.")
      .def(py::init([](const py::kwargs& kw) {
        QuadParams p;
        SetFields(&p, kw);
        return p;
      }))
      .def_readwrite("mass_kg", &QuadParams::mass_kg)
      .def_readwrite("gravity", &QuadParams::gravity)
      .def_readwrite("arm_m", &QuadParams::arm_m)
      .def_readwrite("rotor_inertia", &QuadParams::rotor_inertia)
      .def_readwrite("ixx", &QuadParams::ixx)
      .def_readwrite("iyy", &QuadParams::iyy)
      .def_readwrite("izz", &QuadParams::izz)
      .def_readwrite("thrust_factor", &QuadParams::thrust_factor)
      .def_readwrite("drag_factor", &QuadParams::drag_factor)
      .def_property(
          "layout", [](const QuadParams& p) { return std::string(RotorLayoutName(p.layout)); },
          [](QuadParams& p, const std::string& s) { p.layout = ParseRotorLayout(s); })
      .def_readwrite("min_rotor_speed", &QuadParams::min_rotor_speed)
      .def_readwrite("max_rotor_speed", &QuadParams::max_rotor_speed)
      .def_readwrite("thrust_to_weight", &QuadParams::thrust_to_weight)
      .def_readwrite("motor_time_constant_s", &QuadParams::motor_time_constant_s)
      .def_readwrite("ground_z", &QuadParams::ground_z)
      .def_readwrite("drag_linear", &QuadParams::drag_linear, "(3,) N s/m, body axes")
      .def_readwrite("drag_quadratic", &QuadParams::drag_quadratic, "(3,) N s^2/m^2, body axes")
      .def_readwrite("angular_drag", &QuadParams::angular_drag, "N m s/rad")
      .def_property_readonly("hover_rotor_speed", &QuadParams::HoverRotorSpeed,
                             "sqrt(m g / (4 b)), rad/s")
      .def_property_readonly("rotor_speed_limit", &QuadParams::MaxRotorSpeed, "rad/s")
      .def_property_readonly("hover_thrust", &QuadParams::HoverThrust, "m g, N")
      .def_property_readonly("max_thrust", &QuadParams::MaxThrust, "N")
      .def("is_valid", &QuadParams::IsValid, "'' when valid, else what is wrong")
      .def("__repr__", [](const QuadParams& p) {
        return Repr(p, "QuadParams",
                    {"mass_kg", "arm_m", "ixx", "iyy", "izz", "thrust_factor", "drag_factor",
                     "layout", "thrust_to_weight", "max_rotor_speed", "motor_time_constant_s",
                     "drag_linear", "drag_quadratic", "angular_drag", "ground_z"});
      });

  py::class_<IoflGains>(m, "IoflGains",
                        "IOFL error-dynamics gains: e'''' + k3 e''' + k2 e'' + k1 e' + k0 e = 0 "
                        "per position axis, e'' + c1 e' + c0 e = 0 for yaw.")
      .def(py::init([](const py::kwargs& kw) {
        IoflGains g;
        SetFields(&g, kw);
        return g;
      }))
      .def_static("from_poles", &IoflGains::FromPoles, py::arg("lambda_"), py::arg("lambda_yaw"),
                  "All position poles at -lambda_, yaw poles at -lambda_yaw (1/s).")
      .def_readwrite("k0", &IoflGains::k0)
      .def_readwrite("k1", &IoflGains::k1)
      .def_readwrite("k2", &IoflGains::k2)
      .def_readwrite("k3", &IoflGains::k3)
      .def_readwrite("c0", &IoflGains::c0)
      .def_readwrite("c1", &IoflGains::c1)
      .def("is_valid", &IoflGains::IsValid)
      .def("__repr__", [](const IoflGains& g) {
        return Repr(g, "IoflGains", {"k0", "k1", "k2", "k3", "c0", "c1"});
      });

  py::class_<Se3Gains>(m, "Se3Gains",
                       "SE(3) gains: kx N/m, kv N s/m, kR (3,) N m/rad, kOmega (3,) N m s/rad.")
      .def(py::init([](const py::kwargs& kw) {
        Se3Gains g;
        SetFields(&g, kw);
        return g;
      }))
      .def_readwrite("kx", &Se3Gains::kx)
      .def_readwrite("kv", &Se3Gains::kv)
      .def_readwrite("kR", &Se3Gains::kR)
      .def_readwrite("kOmega", &Se3Gains::kOmega)
      .def("is_valid", &Se3Gains::IsValid)
      .def("__repr__", [](const Se3Gains& g) { return Repr(g, "Se3Gains", {"kx", "kv", "kR", "kOmega"}); });

  py::class_<SimulationOptions>(
      m, "SimulationOptions",
      "Options of dcdc._core.simulate (cpp/include/dcdc/simulate.hpp): controller 'iofl'|'se3', "
      "rate_hz, record_rate_hz (<= 0: no records), duration_s (<= 0: whole plan), start "
      "'matched'|'rest', settle_s, delta_m, epsilon_m, yaw_rad, quad (QuadParams), iofl_gains, "
      "se3 (Se3Gains), wind_*, noise_*, link_rate_hz and link_loss_probability (the setpoint "
      "stream and its losses), rotor_failures [(index, rotor 1..4, time_s, efficiency)], "
      "lost_vehicles [(index, time_s)], stop_after_s and stop_duration_s (the certified stop: the "
      "plan on the stop's clock from t0 + stop_after_s; NaN: none).")
      .def(py::init([](const py::kwargs& kw) {
        SimulationOptions o;
        SetFields(&o, kw);
        return o;
      }))
      .def_property(
          "controller", [](const SimulationOptions& o) { return std::string(ControllerKindName(o.controller)); },
          [](SimulationOptions& o, const std::string& s) { o.controller = ParseControllerKind(s); })
      .def_property(
          "start",
          [](const SimulationOptions& o) { return std::string(o.start == StartMode::kMatched ? "matched" : "rest"); },
          [](SimulationOptions& o, const std::string& s) { o.start = ParseStartMode(s); })
      .def_readwrite("rate_hz", &SimulationOptions::rate_hz)
      .def_readwrite("record_rate_hz", &SimulationOptions::record_rate_hz)
      .def_readwrite("duration_s", &SimulationOptions::duration_s)
      .def_readwrite("settle_s", &SimulationOptions::settle_s)
      .def_readwrite("delta_m", &SimulationOptions::delta_m)
      .def_readwrite("epsilon_m", &SimulationOptions::epsilon_m)
      .def_readwrite("yaw_rad", &SimulationOptions::yaw_rad)
      .def_readwrite("stop_after_s", &SimulationOptions::stop_after_s)
      .def_readwrite("stop_duration_s", &SimulationOptions::stop_duration_s)
      .def_readwrite("distance_check_every", &SimulationOptions::distance_check_every)
      .def_readwrite("progress_interval_s", &SimulationOptions::progress_interval_s)
      .def_readwrite("quad", &SimulationOptions::quad)
      .def_property(
          "iofl_gains", [](const SimulationOptions& o) { return o.iofl.gains; },
          [](SimulationOptions& o, const IoflGains& g) { o.iofl.gains = g; })
      .def_property(
          "iofl_min_thrust_fraction", [](const SimulationOptions& o) { return o.iofl.min_thrust_fraction; },
          [](SimulationOptions& o, double v) { o.iofl.min_thrust_fraction = v; })
      .def_property(
          "iofl_max_tilt_rad", [](const SimulationOptions& o) { return o.iofl.max_tilt_rad; },
          [](SimulationOptions& o, double v) { o.iofl.max_tilt_rad = v; })
      .def_readwrite("se3", &SimulationOptions::se3)
      .def_readwrite("px4", &SimulationOptions::px4)
      .def_readwrite("ardupilot", &SimulationOptions::ardupilot)
      .def_property(
          "wind_mean_mps", [](const SimulationOptions& o) { return o.wind.mean_mps; },
          [](SimulationOptions& o, const Eigen::Vector3d& v) { o.wind.mean_mps = v; })
      .def_property(
          "wind_gust_mps", [](const SimulationOptions& o) { return o.wind.gust_mps; },
          [](SimulationOptions& o, double v) { o.wind.gust_mps = v; })
      .def_property(
          "wind_gust_period_s", [](const SimulationOptions& o) { return o.wind.gust_period_s; },
          [](SimulationOptions& o, double v) { o.wind.gust_period_s = v; })
      .def_property(
          "wind_drag_n_s_per_m", [](const SimulationOptions& o) { return o.wind.drag_n_s_per_m; },
          [](SimulationOptions& o, double v) { o.wind.drag_n_s_per_m = v; })
      .def_property(
          "noise_position_std_m", [](const SimulationOptions& o) { return o.noise.position_std_m; },
          [](SimulationOptions& o, double v) { o.noise.position_std_m = v; })
      .def_property(
          "noise_velocity_std_mps", [](const SimulationOptions& o) { return o.noise.velocity_std_mps; },
          [](SimulationOptions& o, double v) { o.noise.velocity_std_mps = v; })
      .def_property(
          "noise_attitude_std_rad", [](const SimulationOptions& o) { return o.noise.attitude_std_rad; },
          [](SimulationOptions& o, double v) { o.noise.attitude_std_rad = v; })
      .def_property(
          "noise_rate_std_radps", [](const SimulationOptions& o) { return o.noise.rate_std_radps; },
          [](SimulationOptions& o, double v) { o.noise.rate_std_radps = v; })
      .def_property(
          "noise_seed", [](const SimulationOptions& o) { return o.noise.seed; },
          [](SimulationOptions& o, std::uint64_t v) { o.noise.seed = v; })
      .def_property(
          "link_rate_hz", [](const SimulationOptions& o) { return o.link.rate_hz; },
          [](SimulationOptions& o, double v) { o.link.rate_hz = v; },
          "setpoint updates per second, Hz; 0: the plan on board (the reference every step)")
      .def_property(
          "link_loss_probability", [](const SimulationOptions& o) { return o.link.loss_probability; },
          [](SimulationOptions& o, double v) { o.link.loss_probability = v; },
          "probability that one vehicle misses one setpoint update (it holds the last), [0, 1)")
      .def_property(
          "rotor_failures",
          [](const SimulationOptions& o) {
            py::list out;
            for (const auto& f : o.rotor_failures) out.append(py::make_tuple(f.vehicle, f.rotor, f.time_s, f.efficiency));
            return out;
          },
          [](SimulationOptions& o, const std::vector<std::tuple<int, int, double, double>>& v) {
            o.rotor_failures.clear();
            for (const auto& [i, rotor, t, eff] : v) o.rotor_failures.push_back({i, rotor, t, eff});
          })
      .def_property(
          "lost_vehicles",
          [](const SimulationOptions& o) {
            py::list out;
            for (const auto& l : o.lost_vehicles) out.append(py::make_tuple(l.vehicle, l.time_s));
            return out;
          },
          [](SimulationOptions& o, const std::vector<std::tuple<int, double>>& v) {
            o.lost_vehicles.clear();
            for (const auto& [i, t] : v) o.lost_vehicles.push_back({i, t});
          })
      .def("is_valid", &SimulationOptions::IsValid, py::arg("num_agents"), py::arg("plan_duration_s"))
      .def("__repr__", [](const SimulationOptions& o) {
        return Repr(o, "SimulationOptions",
                    {"controller", "rate_hz", "record_rate_hz", "duration_s", "start", "settle_s",
                     "delta_m", "epsilon_m", "yaw_rad", "wind_gust_mps", "noise_position_std_m",
                     "link_rate_hz", "link_loss_probability", "rotor_failures", "lost_vehicles"});
      });

  m.def(
      "simulate",
      [](const Deformation& deformation, const Eigen::VectorXd& params,
         const SimulationOptions& options, py::object progress) {
        std::optional<py::error_already_set> error;
        SimulationProgress callback = [&](double t, double end) -> bool {
          py::gil_scoped_acquire gil;
          if (PyErr_CheckSignals() != 0) {
            error.emplace();
            return false;
          }
          if (progress.is_none()) return true;
          try {
            py::object keep = progress(t, end);
            return keep.is_none() || keep.cast<bool>();
          } catch (py::error_already_set& e) {
            error.emplace(std::move(e));
            return false;
          }
        };
        SimulationResult result;
        {
          py::gil_scoped_release release;
          result = Simulate(deformation, params, options, callback);
        }
        if (error) throw std::move(*error);
        return ResultDict(std::move(result));
      },
      py::arg("deformation"), py::arg("params"), py::arg("options"), py::arg("progress") = py::none(),
      "Fly every agent of the deformation in closed loop (dcdc/simulate.hpp). Returns a dict: "
      "recorded arrays t (T,) s, position/desired_position/velocity/desired_velocity/euler/"
      "angular_velocity (T, N, 3), quaternion (T, N, 4) w x y z, thrust (T, N) N, rotor_speed "
      "(T, N, 4) rad/s, saturated (T, N) bool, status (T, N) uint8, min_distance (T,) m, and the "
      "summary scalars. progress(t, t_end) is called about every progress_interval_s simulated "
      "seconds with the GIL held; returning False stops the run. Releases the GIL; Ctrl-C works.");

  py::class_<VehicleBank>(
      m, "VehicleBank",
      "N quadcopters under the SE(3) controller for the MAVLink harness. All arrays ENU, SI "
      "units (m, m/s, m/s^2, rad, rad/s, N); vehicle index 0..N-1, rotors 1..4 "
      "(docs/simulator.md). Vehicles start at rest, disarmed, on the ground.")
      .def(py::init([](int n, double rate_hz, std::optional<std::string> layout, std::optional<double> ground_z,
                       std::optional<QuadParams> params, const std::string& controller,
                       std::optional<Px4Params> px4, std::optional<ArduPilotParams> ardupilot) {
             VehicleBankOptions options;
             if (params) options.quad = *params;
             if (layout) options.quad.layout = ParseRotorLayout(*layout);
             options.quad.ground_z = ground_z ? *ground_z : std::numeric_limits<double>::quiet_NaN();
             options.rate_hz = rate_hz;
             options.controller = ParseControllerKind(controller);
             if (px4) options.px4 = *px4;
             if (ardupilot) options.ardupilot = *ardupilot;
             return std::make_unique<VehicleBank>(n, options);
           }),
           py::arg("n"), py::arg("rate_hz") = 500.0, py::arg("layout") = py::none(),
           py::arg("ground_z") = 0.0, py::arg("params") = py::none(), py::arg("controller") = "se3",
           py::arg("px4") = py::none(), py::arg("ardupilot") = py::none(),
           "n vehicles; rate_hz physics and control rate; layout 'plus' or 'x' (None: the "
           "params' own, 'plus' in Table I); ground_z the ground height in m (None: no ground); "
           "params a QuadParams (Table I by default; its ground_z is replaced); controller 'se3', "
           "'px4' or 'ardupilot' with their Px4Params / ArduPilotParams.")
      .def("__len__", &VehicleBank::size)
      .def_property_readonly("n", &VehicleBank::size)
      .def_property_readonly("time_s", &VehicleBank::time_s, "simulated time, s")
      .def_property_readonly("dt", &VehicleBank::dt, "physics step, s")
      .def("set_spawn", &VehicleBank::SetSpawn, py::arg("i"), py::arg("position_enu"),
           "Reset vehicle i to rest at position_enu (3,) m: disarmed, level, rotors stopped, "
           "healthy; below the ground it is raised to it. Its setpoint becomes that position.")
      .def(
          "set_positions",
          [](VehicleBank& b, const py::object& value) {
            const Rows3 positions = AsRows3(b, value, "positions", false);
            for (int i = 0; i < b.size(); ++i) b.SetSpawn(i, positions.row(i).transpose());
          },
          py::arg("positions"), "set_spawn for every vehicle: positions (N, 3) ENU m.")
      .def(
          "position_estimate_errors",
          [](const VehicleBank& b) {
            py::array_t<double> out({static_cast<py::ssize_t>(b.size()), static_cast<py::ssize_t>(3)});
            auto e = out.mutable_unchecked<2>();
            for (int i = 0; i < b.size(); ++i) {
              const Eigen::Vector3d v = b.position_estimate_error(i);
              for (int a = 0; a < 3; ++a) e(i, a) = v[a];
            }
            return out;
          },
          "(N, 3) ENU m: each vehicle's position-estimate error e_p; its autopilot flies on "
          "position + e_p (zero unless the px4 profile's EST_POS_* is set).")
      .def("seed_estimator", &VehicleBank::SeedEstimator, py::arg("i"), py::arg("stream"),
           "Vehicle i's estimator error draws from stream `stream` of EST_SEED (default: i); "
           "px4 profiles with EST_* noise only.")
      .def(
          "set_armed",
          [](VehicleBank& b, const py::array_t<bool, py::array::c_style | py::array::forcecast>& mask) {
            if (mask.ndim() != 1 || mask.shape(0) != b.size())
              throw std::invalid_argument("armed mask must have shape (" + std::to_string(b.size()) + ",)");
            for (int i = 0; i < b.size(); ++i) b.SetArmed(i, mask.at(i));
          },
          py::arg("mask"), "Arm (True) or disarm (False) each vehicle: mask (N,) bool. "
                           "Disarming stops the rotors at once.")
      .def(
          "set_setpoints",
          [](VehicleBank& b, const py::object& position_value, const py::object& velocity,
             const py::object& acceleration, const py::object& yaw_value) {
            const Rows3 position = AsRows3(b, position_value, "position", false);
            const Rows3 v = AsRows3(b, velocity, "velocity", true);
            const Rows3 a = AsRows3(b, acceleration, "acceleration", true);
            Eigen::VectorXd yaw = Eigen::VectorXd::Constant(b.size(), std::numeric_limits<double>::quiet_NaN());
            if (!yaw_value.is_none()) {
              const Array y = Array::ensure(yaw_value);
              if (!y || y.ndim() != 1 || y.shape(0) != b.size())
                throw std::invalid_argument("yaw must have shape (" + std::to_string(b.size()) + ",)");
              yaw = Eigen::Map<const Eigen::VectorXd>(y.data(), b.size());
            }
            for (int i = 0; i < b.size(); ++i)
              b.SetSetpoint(i, position.row(i).transpose(), v.row(i).transpose(), a.row(i).transpose(), yaw[i]);
          },
          py::arg("position"), py::arg("velocity") = py::none(), py::arg("acceleration") = py::none(),
          py::arg("yaw") = py::none(),
          "Setpoints of every vehicle: position (N, 3) m, velocity (N, 3) m/s, acceleration "
          "(N, 3) m/s^2, yaw (N,) rad, all ENU. NaN (or None) means not used: position axis -> "
          "hold, velocity/acceleration -> zero feed-forward, yaw -> keep the current yaw.")
      .def(
          "step",
          [](VehicleBank& b, double duration_s) {
            py::gil_scoped_release release;
            return b.Step(duration_s);
          },
          py::arg("duration_s"),
          "Advance all vehicles by whole physics steps covering duration_s seconds (the "
          "fraction is carried to the next call); returns the number of steps. Releases the GIL.")
      .def(
          "track",
          [](VehicleBank& b, const py::object& position, const py::object& velocity,
             const py::object& acceleration, double dt_s, const py::object& counted, double tilt_limit_rad) {
            SetpointTicks t;
            t.rows = -1;
            t.position = AsTicks(position, "position", &t.ticks, &t.rows);
            t.velocity = AsTicks(velocity, "velocity", &t.ticks, &t.rows);
            t.acceleration = AsTicks(acceleration, "acceleration", &t.ticks, &t.rows);
            const auto flags = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(counted);
            if (!flags || flags.ndim() != 1)
              throw std::invalid_argument("counted must be a (ticks,) array of bool");
            t.counted.assign(flags.data(), flags.data() + flags.shape(0));
            t.dt_s = dt_s;
            t.tilt_limit_rad = tilt_limit_rad;
            TrackResult r;
            {
              py::gil_scoped_release release;
              r = b.Track(t);
            }
            py::dict d;
            d["max_error_m"] = r.max_error_m;
            d["max_tick"] = r.max_tick;
            d["tilt_max_rad"] = r.tilt_max_rad;
            d["limited_ticks"] = r.limited_ticks;
            d["steps"] = r.steps;
            return d;
          },
          py::arg("position"), py::arg("velocity"), py::arg("acceleration"), py::arg("dt_s"),
          py::arg("counted"), py::arg("tilt_limit_rad") = 0.0,
          "Fly setpoint ticks as the bridge sends them, in one call: position, velocity, "
          "acceleration (T, R, 3) ENU, vehicle i following row i % R; at each tick k, each "
          "vehicle's error against its row (if counted[k]), then tick k's setpoint (yaw kept), "
          "then dt_s of physics. Returns per vehicle max_error_m (N,) (Chebyshev, m; NaN if it "
          "diverged), max_tick (N,) (first tick of it; -1 none counted), tilt_max_rad (N,), "
          "limited_ticks (N,) (counted ticks with the tilt setpoint >= tilt_limit_rad), and "
          "steps. The same flight as set_setpoints and step per tick. Releases the GIL.")
      .def("fail_rotor", &VehicleBank::FailRotor, py::arg("i"), py::arg("rotor"),
           py::arg("efficiency") = 0.0,
           "Rotor 1..4 of vehicle i keeps `efficiency` of its thrust and torque (0 = failed).")
      .def("state", [](const VehicleBank& b) {
        const py::ssize_t n = b.size();
        py::array_t<double> position({n, py::ssize_t(3)}), velocity({n, py::ssize_t(3)}),
            quaternion({n, py::ssize_t(4)}), rates({n, py::ssize_t(3)}), thrust(n),
            rotor({n, py::ssize_t(4)}), tilt_setpoint(n);
        py::array_t<bool> armed(n), on_ground(n), saturated(n);
        auto p = position.mutable_unchecked<2>();
        auto v = velocity.mutable_unchecked<2>();
        auto q = quaternion.mutable_unchecked<2>();
        auto w = rates.mutable_unchecked<2>();
        auto r = rotor.mutable_unchecked<2>();
        for (py::ssize_t i = 0; i < n; ++i) {
          const QuadState& s = b.state(static_cast<int>(i));
          for (int a = 0; a < 3; ++a) {
            p(i, a) = s.position[a];
            v(i, a) = s.velocity[a];
            w(i, a) = s.angular_velocity[a];
          }
          q(i, 0) = s.attitude.w();
          q(i, 1) = s.attitude.x();
          q(i, 2) = s.attitude.y();
          q(i, 3) = s.attitude.z();
          for (int k = 0; k < 4; ++k) r(i, k) = s.rotor_speed[k];
          thrust.mutable_at(i) = b.thrust(static_cast<int>(i));
          armed.mutable_at(i) = b.armed(static_cast<int>(i));
          on_ground.mutable_at(i) = s.on_ground;
          saturated.mutable_at(i) = b.saturated(static_cast<int>(i));
          tilt_setpoint.mutable_at(i) = b.tilt_setpoint(static_cast<int>(i));
        }
        py::dict d;
        d["position"] = position;
        d["velocity"] = velocity;
        d["quaternion"] = quaternion;
        d["angular_velocity"] = rates;
        d["thrust"] = thrust;
        d["rotor_speed"] = rotor;
        d["armed"] = armed;
        d["on_ground"] = on_ground;
        d["saturated"] = saturated;
        d["tilt_setpoint"] = tilt_setpoint;
        d["time_s"] = b.time_s();
        return d;
      },
      "Dict of arrays: position (N, 3) ENU m, velocity (N, 3) ENU m/s, quaternion (N, 4) "
      "w x y z body->ENU, angular_velocity (N, 3) body rad/s, thrust (N,) N, rotor_speed (N, 4) "
      "rad/s, armed, on_ground, saturated (N,) bool, tilt_setpoint (N,) rad (autopilot "
      "controllers; 0 under SE(3)), time_s float s.");
}
