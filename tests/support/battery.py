"""Battery voltage test support: SYS_STATUS packets and a sagging-battery vehicle / flight."""

from __future__ import annotations

from mavfdi.mavlink import MavEncoder
from mavfdi.samples import BatterySample
from mavfdi.vehicle import load_vehicle

#: A 4S pack: ArduPilot's MOT_BAT_VOLT_MAX / MIN for it (4.2 and 3.3 V per cell).
VMAX, VMIN = 16.8, 13.2


def comp_vehicle(name: str = "quad-x-450"):
    """A built-in vehicle with ArduPilot's battery voltage compensation on (4S)."""
    return load_vehicle(name).with_esc(batt_voltage_max=VMAX, batt_voltage_min=VMIN)


def sys_status_packet(enc: MavEncoder, mv: int) -> bytes:
    """SYS_STATUS with ``voltage_battery`` = ``mv`` (65535 = unknown)."""
    return enc.encode("SYS_STATUS", onboard_control_sensors_present=0, onboard_control_sensors_enabled=0,
                      onboard_control_sensors_health=0, load=0, voltage_battery=int(mv), current_battery=-1,
                      battery_remaining=-1, drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0,
                      errors_count3=0, errors_count4=0)


def battery_events(arrays) -> list[BatterySample]:
    return [e for e in arrays.events if isinstance(e, BatterySample)]


def without_battery(arrays):
    """The same samples with every battery voltage taken out."""
    from dataclasses import replace
    return replace(arrays, events=[e for e in arrays.events if not isinstance(e, BatterySample)])
