"""Autopilot conventions both ends agree on: PX4 and ArduPilot Copter mode
numbers, MAVLink enums used here, and the HEARTBEAT encoding."""

from __future__ import annotations

AUTOPILOT_ARDUPILOT = 3
AUTOPILOT_PX4 = 12
TYPE_QUADROTOR = 2
TYPE_GCS = 6

BASE_CUSTOM = 1
BASE_ARMED = 128

STATE_STANDBY = 3
STATE_ACTIVE = 4
STATE_CRITICAL = 5

# PX4 main and sub modes; custom_mode = (main << 16) | (sub << 24).
PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = 1, 2, 3, 4, 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = 1, 2, 3, 4, 5, 6

# ArduPilot Copter custom_mode numbers.
APM_STABILIZE, APM_GUIDED, APM_LOITER, APM_RTL, APM_LAND = 0, 4, 5, 6, 9

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

# MAV_CMD
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_ARM_DISARM = 400
CMD_GET_HOME_POSITION = 410
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
FORCE_DISARM_MAGIC = 21196

# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

FRAME_LOCAL_NED = 1
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9

# SET_POSITION_TARGET_LOCAL_NED type_mask (bit set = field ignored).
MASK_POSITION = 3576
MASK_POSITION_YAW = 2552
MASK_POS_VEL_ACC = 3072
MASK_POS_VEL_ACC_YAW = 2048


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


PX4_MODE_NAMES = {
    (PX4_MANUAL, 0): "MANUAL", (PX4_ALTCTL, 0): "ALTCTL", (PX4_POSCTL, 0): "POSCTL",
    (PX4_ACRO, 0): "ACRO", (PX4_OFFBOARD, 0): "OFFBOARD", (PX4_STABILIZED, 0): "STABILIZED",
    (PX4_AUTO, PX4_AUTO_READY): "AUTO.READY", (PX4_AUTO, PX4_AUTO_TAKEOFF): "AUTO.TAKEOFF",
    (PX4_AUTO, PX4_AUTO_LOITER): "AUTO.LOITER", (PX4_AUTO, PX4_AUTO_MISSION): "AUTO.MISSION",
    (PX4_AUTO, PX4_AUTO_RTL): "AUTO.RTL", (PX4_AUTO, PX4_AUTO_LAND): "AUTO.LAND",
}
APM_MODE_NAMES = {APM_STABILIZE: "STABILIZE", APM_GUIDED: "GUIDED", APM_LOITER: "LOITER",
                  APM_RTL: "RTL", APM_LAND: "LAND"}


def mode_name(autopilot: int, custom_mode: int) -> str:
    """Readable mode from a HEARTBEAT's autopilot and custom_mode."""
    if autopilot == AUTOPILOT_ARDUPILOT:
        return APM_MODE_NAMES.get(custom_mode, f"MODE{custom_mode}")
    main, sub = px4_main_sub(custom_mode)
    return PX4_MODE_NAMES.get((main, sub), PX4_MODE_NAMES.get((main, 0), f"{main}.{sub}"))
