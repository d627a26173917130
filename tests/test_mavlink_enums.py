"""mavfdi.mavlink.enums: the constants are the dialect's, with the values MAVLink documents."""

from mavfdi.mavlink import enums


def test_command_and_failure_values_are_the_documented_ones():
    # MAVLink common.xml: what the simulator, the selftest and the monitor exchange
    assert (enums.MAV_CMD_INJECT_FAILURE, enums.MAV_CMD_GET_MESSAGE_INTERVAL, enums.MAV_CMD_SET_MESSAGE_INTERVAL,
            enums.MAV_CMD_REQUEST_MESSAGE) == (420, 510, 511, 512)
    assert (enums.FAILURE_UNIT_SYSTEM_MOTOR, enums.FAILURE_TYPE_OK, enums.FAILURE_TYPE_OFF,
            enums.FAILURE_TYPE_SLOW) == (101, 0, 1, 5)
    assert enums.MAV_MODE_FLAG_SAFETY_ARMED == 128 and enums.MAV_COMP_ID_ONBOARD_COMPUTER == 191


def test_severities_run_from_emergency_to_debug():
    assert list(enums.MAV_SEVERITY) == ["EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO",
                                        "DEBUG"]
    assert list(enums.MAV_SEVERITY.values()) == list(range(8))
    assert enums.MAV_SEVERITY_NAME[2] == "CRITICAL"


def test_multirotors_and_non_vehicles():
    assert enums.MULTIROTOR_TYPES == {2, 3, 13, 14, 15, 29, 35, 43}
    assert enums.MULTIROTOR_TYPES.isdisjoint(enums.NOT_VEHICLE_TYPES)
    assert {enums.MAV_TYPE_GCS, enums.MAV_TYPE_ONBOARD_CONTROLLER} <= enums.NOT_VEHICLE_TYPES
