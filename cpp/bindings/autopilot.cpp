// Bindings of dcdc/autopilot.hpp: the autopilots' parameters under the
// names the flight stacks give them (MPC_XY_P, PSC_VELXY_P, ...), so that a
// scenario's [vehicle] table and a ground station's parameter list read the
// same.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <utility>
#include <vector>

#include "dcdc/autopilot.hpp"

namespace py = pybind11;
using namespace dcdc;

namespace {

// Binds each (name, member, doc) as a read-write attribute, a keyword
// constructor that rejects unknown names, `names()` and `as_dict()`.
template <class T>
void BindParams(py::class_<T>& cls, const std::vector<std::pair<const char*, double T::*>>& fields) {
  for (const auto& [name, member] : fields) cls.def_readwrite(name, member);
  std::vector<std::string> names;
  for (const auto& f : fields) names.emplace_back(f.first);
  cls.def(py::init([fields](const py::kwargs& kw) {
       T p;
       for (const auto& item : kw) {
         const std::string key = py::str(item.first);
         bool found = false;
         for (const auto& [name, member] : fields)
           if (key == name) {
             p.*member = item.second.cast<double>();
             found = true;
           }
         if (!found) throw py::type_error("unknown parameter '" + key + "'");
       }
       return p;
     }))
      .def_static("names", [names]() { return names; }, "the parameter names, in order")
      .def("as_dict",
           [fields](const T& p) {
             py::dict d;
             for (const auto& [name, member] : fields) d[name] = p.*member;
             return d;
           })
      .def("is_valid", &T::IsValid, "'' when valid, else what is wrong (names the parameter)");
}

}  // namespace

void BindAutopilot(py::module_& m) {
  py::class_<AttitudeLoopParams> att(m, "AttitudeLoopParams",
                                     "Attitude and rate loops of an autopilot profile: P gains 1/s, "
                                     "rate_gain 1/s, rate limits rad/s (dcdc/autopilot.hpp).");
  BindParams(att, {{"roll_pitch_p", &AttitudeLoopParams::roll_pitch_p},
                   {"yaw_p", &AttitudeLoopParams::yaw_p},
                   {"rate_gain", &AttitudeLoopParams::rate_gain},
                   {"max_rate_roll_pitch", &AttitudeLoopParams::max_rate_roll_pitch},
                   {"max_rate_yaw", &AttitudeLoopParams::max_rate_yaw}});

  py::class_<Px4Params> px4(m, "Px4Params",
                            "PX4 multicopter position control (offboard) under PX4's parameter "
                            "names; units in docs/simulator.md.");
  BindParams(px4, {{"MPC_XY_P", &Px4Params::xy_p},
                   {"MPC_XY_VEL_P_ACC", &Px4Params::xy_vel_p},
                   {"MPC_XY_VEL_I_ACC", &Px4Params::xy_vel_i},
                   {"MPC_XY_VEL_D_ACC", &Px4Params::xy_vel_d},
                   {"MPC_Z_P", &Px4Params::z_p},
                   {"MPC_Z_VEL_P_ACC", &Px4Params::z_vel_p},
                   {"MPC_Z_VEL_I_ACC", &Px4Params::z_vel_i},
                   {"MPC_Z_VEL_D_ACC", &Px4Params::z_vel_d},
                   {"MPC_XY_VEL_MAX", &Px4Params::xy_vel_max},
                   {"MPC_Z_VEL_MAX_UP", &Px4Params::z_vel_max_up},
                   {"MPC_Z_VEL_MAX_DN", &Px4Params::z_vel_max_dn},
                   {"MPC_ACC_HOR_MAX", &Px4Params::acc_hor_max},
                   {"MPC_TILTMAX_AIR", &Px4Params::tilt_max_deg},
                   {"MPC_THR_MIN", &Px4Params::thr_min},
                   {"MPC_THR_MAX", &Px4Params::thr_max},
                   {"MPC_THR_XY_MARG", &Px4Params::thr_xy_margin},
                   {"MPC_THR_HOVER", &Px4Params::thr_hover},
                   {"MPC_VELD_LP", &Px4Params::vel_deriv_lp_hz},
                   {"rate_hz", &Px4Params::rate_hz},
                   {"EST_VEL_NOISE_XY", &Px4Params::est_vel_noise_xy},
                   {"EST_VEL_NOISE_Z", &Px4Params::est_vel_noise_z},
                   {"EST_VEL_TAU", &Px4Params::est_vel_tau},
                   {"EST_POS_NOISE_XY", &Px4Params::est_pos_noise_xy},
                   {"EST_POS_NOISE_Z", &Px4Params::est_pos_noise_z},
                   {"EST_POS_TAU", &Px4Params::est_pos_tau},
                   {"EST_SEED", &Px4Params::est_seed}});
  px4.def_readwrite("attitude", &Px4Params::attitude);

  py::class_<ArduPilotParams> ap(m, "ArduPilotParams",
                                 "ArduPilot Copter position control (GUIDED) under ArduPilot's "
                                 "parameter names, SI units (m, not cm; degrees for ANGLE_MAX).");
  BindParams(ap, {{"PSC_POSXY_P", &ArduPilotParams::posxy_p},
                  {"PSC_VELXY_P", &ArduPilotParams::velxy_p},
                  {"PSC_VELXY_I", &ArduPilotParams::velxy_i},
                  {"PSC_VELXY_D", &ArduPilotParams::velxy_d},
                  {"PSC_VELXY_IMAX", &ArduPilotParams::velxy_imax},
                  {"PSC_VELXY_FLTE", &ArduPilotParams::velxy_filter_hz},
                  {"PSC_POSZ_P", &ArduPilotParams::posz_p},
                  {"PSC_VELZ_P", &ArduPilotParams::velz_p},
                  {"PSC_ACCZ_P", &ArduPilotParams::accz_p},
                  {"PSC_ACCZ_I", &ArduPilotParams::accz_i},
                  {"PSC_ACCZ_FLTE", &ArduPilotParams::accz_filter_hz},
                  {"WPNAV_SPEED", &ArduPilotParams::wpnav_speed},
                  {"WPNAV_SPEED_UP", &ArduPilotParams::wpnav_speed_up},
                  {"WPNAV_SPEED_DN", &ArduPilotParams::wpnav_speed_dn},
                  {"WPNAV_ACCEL", &ArduPilotParams::wpnav_accel},
                  {"WPNAV_ACCEL_Z", &ArduPilotParams::wpnav_accel_z},
                  {"ANGLE_MAX", &ArduPilotParams::angle_max_deg},
                  {"MOT_THST_HOVER", &ArduPilotParams::throttle_hover},
                  {"rate_hz", &ArduPilotParams::rate_hz}});
  ap.def_readwrite("attitude", &ArduPilotParams::attitude);
}
