"""The MAVLink constants mavfdi uses, taken from the dialect by name (one place, no retyped numbers).

Each value is read from pymavlink's ``ardupilotmega`` module, so a name that
does not exist fails at import instead of sending a wrong number.
"""

from __future__ import annotations

from .dialect import enum_entries, enum_value

# ---------------------------------------------------------------- HEARTBEAT
MAV_TYPE_QUADROTOR = enum_value("MAV_TYPE_QUADROTOR")                  # 2
MAV_TYPE_HEXAROTOR = enum_value("MAV_TYPE_HEXAROTOR")                  # 13
MAV_TYPE_OCTOROTOR = enum_value("MAV_TYPE_OCTOROTOR")                  # 14
MAV_TYPE_DECAROTOR = enum_value("MAV_TYPE_DECAROTOR")                  # 35
MAV_TYPE_DODECAROTOR = enum_value("MAV_TYPE_DODECAROTOR")              # 29
MAV_AUTOPILOT_PX4 = enum_value("MAV_AUTOPILOT_PX4")                    # 12
MAV_TYPE_GCS = enum_value("MAV_TYPE_GCS")                              # 6
MAV_TYPE_ONBOARD_CONTROLLER = enum_value("MAV_TYPE_ONBOARD_CONTROLLER")  # 18
MAV_AUTOPILOT_ARDUPILOTMEGA = enum_value("MAV_AUTOPILOT_ARDUPILOTMEGA")  # 3
MAV_AUTOPILOT_INVALID = enum_value("MAV_AUTOPILOT_INVALID")            # 8
MAV_STATE_ACTIVE = enum_value("MAV_STATE_ACTIVE")                      # 4
MAV_MODE_FLAG_SAFETY_ARMED = enum_value("MAV_MODE_FLAG_SAFETY_ARMED")  # 128
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = enum_value("MAV_MODE_FLAG_MANUAL_INPUT_ENABLED")  # 64
MAV_MODE_FLAG_STABILIZE_ENABLED = enum_value("MAV_MODE_FLAG_STABILIZE_ENABLED")        # 16
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = enum_value("MAV_MODE_FLAG_CUSTOM_MODE_ENABLED")    # 1
MAV_COMP_ID_AUTOPILOT1 = enum_value("MAV_COMP_ID_AUTOPILOT1")          # 1
MAV_COMP_ID_ONBOARD_COMPUTER = enum_value("MAV_COMP_ID_ONBOARD_COMPUTER")  # 191

#: MAV_TYPE values of multirotors.
MULTIROTOR_TYPES = frozenset(enum_value("MAV_TYPE_" + n) for n in (
    "QUADROTOR", "COAXIAL", "HEXAROTOR", "OCTOROTOR", "TRICOPTER", "DODECAROTOR", "DECAROTOR",
    "GENERIC_MULTIROTOR"))
#: HEARTBEAT types that are never a vehicle.
NOT_VEHICLE_TYPES = frozenset(enum_value("MAV_TYPE_" + n) for n in (
    "ANTENNA_TRACKER", "GCS", "ONBOARD_CONTROLLER", "GIMBAL", "ADSB", "CAMERA", "CHARGING_STATION",
    "FLARM", "SERVO", "ODID", "BATTERY", "PARACHUTE", "LOG", "OSD", "IMU", "GPS", "WINCH",
    "ILLUMINATOR", "GRIPPER"))

# ---------------------------------------------------------------- STATUSTEXT
#: severity name -> MAV_SEVERITY value (EMERGENCY 0 ... DEBUG 7)
MAV_SEVERITY: dict[str, int] = enum_entries("MAV_SEVERITY")
#: MAV_SEVERITY value -> name
MAV_SEVERITY_NAME: dict[int, str] = {v: k for k, v in MAV_SEVERITY.items()}

# ---------------------------------------------------------------- commands
MAV_CMD_INJECT_FAILURE = enum_value("MAV_CMD_INJECT_FAILURE")                # 420
MAV_CMD_GET_MESSAGE_INTERVAL = enum_value("MAV_CMD_GET_MESSAGE_INTERVAL")    # 510
MAV_CMD_SET_MESSAGE_INTERVAL = enum_value("MAV_CMD_SET_MESSAGE_INTERVAL")    # 511
MAV_CMD_REQUEST_MESSAGE = enum_value("MAV_CMD_REQUEST_MESSAGE")              # 512
MAV_RESULT_ACCEPTED = enum_value("MAV_RESULT_ACCEPTED")                      # 0
MAV_RESULT_DENIED = enum_value("MAV_RESULT_DENIED")                          # 2
MAV_RESULT_UNSUPPORTED = enum_value("MAV_RESULT_UNSUPPORTED")                # 3
MAV_RESULT_FAILED = enum_value("MAV_RESULT_FAILED")                          # 4
FAILURE_UNIT_SYSTEM_MOTOR = enum_value("FAILURE_UNIT_SYSTEM_MOTOR")          # 101
FAILURE_TYPE_OK = enum_value("FAILURE_TYPE_OK")                              # 0
FAILURE_TYPE_OFF = enum_value("FAILURE_TYPE_OFF")                            # 1
FAILURE_TYPE_SLOW = enum_value("FAILURE_TYPE_SLOW")                          # 5
MAV_PARAM_TYPE_REAL32 = enum_value("MAV_PARAM_TYPE_REAL32")                  # 9
MAV_SEVERITY_INFO = enum_value("MAV_SEVERITY_INFO")                          # 6

__all__ = [n for n in dir() if n.isupper() and not n.startswith("_")]
