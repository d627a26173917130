"""A simulated flight as a PX4 ULog (``.ulg``) file, and the small ULog writer behind it.

:class:`ULogWriter` writes the ULog file format as PX4's logger does (PX4 docs,
"ULog File Format"):

* the header: magic ``ULog`` 0x01 0x12 0x35, version 1, the log's start time
  (uint64, us on the vehicle's boot clock);
* the definitions: the flag bits ('B', first), one format ('F') per type
  (``name:type field;...``, a format may be a field's type, also as an array,
  e.g. ``esc_report[8] esc``), information ('I', e.g. ``char[3] sys_name``) and
  the parameters at boot ('P', ``int32_t`` or ``float``);
* the data: one subscription ('A': multi_id, msg_id, topic name) per topic
  instance, then the topics' samples ('D'), logged strings ('L'), parameters set
  in flight ('P') and a sync marker ('S') every second, in time order.

Fields are laid out as PX4's uORB structures are (C layout): each field at its
alignment, with ``uint8_t[k] _paddingN`` fields where PX4 has them and at the end
up to the structure's alignment; as PX4 does, a sample leaves out the padding at
the end of its topic.  A topic is given in PX4's field order (:data:`PX4_FORMATS`,
the layouts of PX4 1.15/1.16 logs); the padding is computed.

:func:`ulog_bytes` / :func:`write_ulog` turn a :class:`~mavfdi.sim.plant.SimResult`
into a PX4 log of the flown vehicle (:data:`FLIGHT_TOPICS`, :func:`px4_params`).
Time is the boot clock: us = (simulated time + ``boot0_s``) * 1e6.  The log
starts ``prearm_s`` before simulated t = 0 with the vehicle on the ground in
standby; it is armed (and flying: the simulated flight starts in hover) at
t = 0, as PX4 logs from boot (SDLOG_MODE 1).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable

import numpy as np

from ..vehicle import Vehicle, match_layout
from .plant import GRAVITY, SimResult
from .sidecars import flight_facts, sidecar_paths, write_sidecars

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])

#: ULog base types: name -> (numpy type, size in bytes)
BASE_TYPES: dict[str, tuple[str, int]] = {
    "int8_t": ("i1", 1), "uint8_t": ("u1", 1), "int16_t": ("<i2", 2), "uint16_t": ("<u2", 2),
    "int32_t": ("<i4", 4), "uint32_t": ("<u4", 4), "int64_t": ("<i8", 8), "uint64_t": ("<u8", 8),
    "float": ("<f4", 4), "double": ("<f8", 8), "bool": ("u1", 1), "char": ("S1", 1),
}
#: 'L' log levels (ASCII digits, as syslog): name -> level
LOG_LEVELS = {"emerg": 0, "alert": 1, "crit": 2, "err": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}

_FIELD_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[\s*(\d+)\s*\])?\s+([A-Za-z_][A-Za-z0-9_]*)\s*$")
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Field:
    """One field of a format: its type (a base type or another format's name), name and
    array length (0 = a scalar)."""

    type: str
    name: str
    array: int = 0

    @property
    def spec(self) -> str:
        return f"{self.type}[{self.array}] {self.name}" if self.array else f"{self.type} {self.name}"


@dataclass(frozen=True)
class Format:
    """A message format: fields with PX4's padding, the numpy dtype of one sample, its
    size and the size PX4 logs (without the padding at the end)."""

    name: str
    fields: tuple[Field, ...]
    dtype: np.dtype
    align: int
    size_logged: int

    @property
    def size(self) -> int:
        return self.dtype.itemsize

    @property
    def spec(self) -> str:
        """The 'F' message text: ``name:type field;type field;...``."""
        return f"{self.name}:" + "".join(f.spec + ";" for f in self.fields)


def parse_fields(fields: str | Iterable) -> list[Field]:
    """``"uint64_t timestamp; float[3] xyz"`` (or an iterable of such strings, or of
    (type, name[, array]) tuples, or :class:`Field`) -> fields."""
    items = [s for s in fields.split(";") if s.strip()] if isinstance(fields, str) else list(fields)
    out = []
    for it in items:
        if isinstance(it, Field):
            out.append(it)
        elif isinstance(it, str):
            m = _FIELD_RE.match(it)
            if not m:
                raise ValueError(f"field {it!r}: expected 'type name' or 'type[N] name'")
            out.append(Field(m.group(1), m.group(3), int(m.group(2)) if m.group(2) else 0))
        else:
            typ, name, *arr = it
            out.append(Field(str(typ), str(name), int(arr[0]) if arr else 0))
    return out


def layout(name: str, fields: str | Iterable, known: dict[str, Format] | None = None) -> Format:
    """The format ``name`` of ``fields`` in C layout, padded as PX4's uORB structures:
    ``uint8_t[k] _paddingN`` before a field that its alignment would move, and at the
    end up to the structure's alignment (its largest field's).  ``known`` holds the
    formats a field may have as its type (nested)."""
    if not _NAME_RE.match(name):
        raise ValueError(f"format name {name!r} is not an identifier")
    known = known or {}
    out: list[Field] = []
    dt: list[tuple] = []
    offset, align, npad = 0, 1, 0
    last_data_end = 0

    def pad(k: int) -> None:
        nonlocal offset, npad
        f = Field("uint8_t", f"_padding{npad}", k)
        npad += 1
        out.append(f)
        dt.append((f.name, "u1", (k,)))
        offset += k

    seen = set()
    for f in parse_fields(fields):
        if f.name in seen:
            raise ValueError(f"format {name}: field {f.name!r} twice")
        if f.name.startswith("_padding"):
            raise ValueError(f"format {name}: {f.name!r}: padding is computed, not given")
        seen.add(f.name)
        if f.type in BASE_TYPES:
            np_t, size = BASE_TYPES[f.type]
            a = size
            if f.type == "char":
                item = (f.name, f"S{max(f.array, 1)}") if f.array else (f.name, "S1")
                size_total = max(f.array, 1)
            else:
                item = (f.name, np_t, (f.array,)) if f.array else (f.name, np_t)
                size_total = size * max(f.array, 1)
        elif f.type in known:
            sub = known[f.type]
            a = sub.align
            item = (f.name, sub.dtype, (f.array,)) if f.array else (f.name, sub.dtype)
            size_total = sub.size * max(f.array, 1)
        else:
            raise ValueError(f"format {name}: field {f.name!r} has unknown type {f.type!r}")
        if offset % a:
            pad(a - offset % a)
        out.append(f)
        dt.append(item)
        offset += size_total
        last_data_end = offset
        align = max(align, a)
    if offset % align:
        pad(align - offset % align)
    dtype = np.dtype(dt)
    if dtype.itemsize != offset:
        raise AssertionError(f"format {name}: dtype {dtype.itemsize} B != layout {offset} B")
    return Format(name, tuple(out), dtype, align, last_data_end)


def _param_type(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError("a ULog parameter is int32_t or float, not bool")
    if isinstance(value, (int, np.integer)):
        if not -2**31 <= int(value) < 2**31:
            raise ValueError(f"parameter value {value} does not fit int32_t")
        return "int32_t"
    if isinstance(value, (float, np.floating)):
        return "float"
    raise ValueError(f"a ULog parameter is int32_t or float, got {type(value).__name__}")


def _key_value(key: str, value, typ: str | None) -> bytes:
    """The body of an 'I' / 'P' message: uint8 key length, "type name", value."""
    if typ is None:
        if isinstance(value, str):
            typ = f"char[{len(value.encode())}]"
        elif isinstance(value, (bool, np.bool_)):
            typ = "bool"
        else:
            typ = _param_type(value)
    m = re.match(r"^(\w+)(?:\[(\d+)\])?$", typ)
    if not m or m.group(1) not in BASE_TYPES:
        raise ValueError(f"information {key!r}: unknown type {typ!r}")
    base, n = m.group(1), int(m.group(2)) if m.group(2) else 0
    if base == "char":
        raw = value.encode() if isinstance(value, str) else bytes(value)
        if n and len(raw) != n:
            raise ValueError(f"information {key!r}: {typ} needs {n} bytes, got {len(raw)}")
        data = raw
    else:
        np_t = BASE_TYPES[base][0]
        data = np.asarray(value, dtype=np_t).reshape(n if n else ()).tobytes()
    k = f"{typ} {key}".encode()
    if len(k) > 255:
        raise ValueError(f"information key {key!r} is too long")
    return bytes([len(k)]) + k + data


def _msg(kind: str, body: bytes) -> bytes:
    if len(body) > 0xFFFF:
        raise ValueError(f"a ULog message holds at most 65535 bytes, got {len(body)}")
    return struct.pack("<HB", len(body), ord(kind)) + body


def _fill(rec: np.ndarray, values: dict) -> None:
    """Set the fields of structured ``rec`` from ``values`` (nested: a dict, or a list of
    dicts for an array of a format)."""
    for k, v in values.items():
        if rec.dtype.names is None or k not in rec.dtype.names:
            raise ValueError(f"no field {k!r} (fields: {', '.join(n for n in rec.dtype.names or ())})")
        sub = rec[k]
        if isinstance(v, dict):
            _fill(sub, v)
        elif isinstance(v, (list, tuple)) and v and isinstance(v[0], dict):
            for i, item in enumerate(v):
                _fill(sub[..., i], item)
        else:
            rec[k] = v


class ULogWriter:
    """Builds a ULog file in memory.

    >>> w = ULogWriter(start_us=1_000_000)
    >>> w.add_format("my_topic", "uint64_t timestamp; float[3] xyz")
    >>> w.add_info("sys_name", "PX4"); w.add_parameter("MAV_TYPE", 2)
    >>> w.add_message("my_topic", timestamp=1_000_100, xyz=[0.1, 0.2, 0.3])
    >>> data = w.to_bytes()

    Formats, information and the parameters at boot go into the definitions;
    samples (:meth:`add_data`, :meth:`add_message`), strings (:meth:`add_logging`)
    and parameters set later (:meth:`add_parameter_change`) into the data, sorted
    by time (the order given among equal times).  A topic's subscription ('A') is
    made on its first sample, per (name, multi_id), msg_ids in that order.
    Every topic needs a ``uint64_t timestamp`` field (us).
    """

    def __init__(self, start_us: int = 0):
        if not 0 <= int(start_us) < 2**64:
            raise ValueError(f"start time must be a uint64 (us), got {start_us}")
        self.start_us = int(start_us)
        self.formats: dict[str, Format] = {}
        self._defs: list[bytes] = []             # 'F', 'I', 'P' in the order given
        self._subs: dict[tuple[str, int], int] = {}
        self._data: list[tuple[int, int, bytes]] = []  # (timestamp, order, message)
        self._order = 0
        self.counts: dict[tuple[str, int], int] = {}

    # ------------------------------------------------------------ definitions
    def add_format(self, name: str, fields: str | Iterable) -> Format:
        """Define format ``name`` (fields as for :func:`layout`; a field's type may be a
        format defined before).  Returns the laid-out :class:`Format`."""
        if name in self.formats:
            raise ValueError(f"format {name!r} defined twice")
        fmt = layout(name, fields, self.formats)
        self.formats[name] = fmt
        self._defs.append(_msg("F", fmt.spec.encode()))
        return fmt

    def add_info(self, key: str, value, type: str | None = None) -> None:
        """An 'I' message: ``value`` a str (``char[len]``), an int (``int32_t``), a float
        (``float``), or any base type named by ``type`` (e.g. "uint32_t")."""
        self._defs.append(_msg("I", _key_value(key, value, type)))

    def add_parameter(self, name: str, value: int | float) -> None:
        """A parameter at boot: a Python int is ``int32_t``, a float ``float``."""
        self._defs.append(_msg("P", _key_value(name, value, _param_type(value))))

    # ------------------------------------------------------------------ data
    def records(self, name: str, n: int) -> np.ndarray:
        """``n`` zeroed samples of topic ``name`` (a structured array to fill, e.g.
        ``r["xyz"] = gyro`` or ``r["esc"]["esc_rpm"] = rpm``) for :meth:`add_data`."""
        if name not in self.formats:
            raise ValueError(f"no format {name!r} (define it with add_format)")
        return np.zeros(int(n), dtype=self.formats[name].dtype)

    def subscribe(self, name: str, multi_id: int = 0) -> int:
        """The msg_id of topic instance (``name``, ``multi_id``), subscribing it if new."""
        if name not in self.formats:
            raise ValueError(f"no format {name!r} (define it with add_format)")
        fmt = self.formats[name]
        if "timestamp" not in (fmt.dtype.names or ()) or fmt.dtype["timestamp"] != np.dtype("<u8"):
            raise ValueError(f"topic {name!r} needs a uint64_t timestamp field")
        if not 0 <= int(multi_id) <= 255:
            raise ValueError(f"multi_id must be 0..255, got {multi_id}")
        key = (name, int(multi_id))
        if key not in self._subs:
            if len(self._subs) >= 0xFFFF:
                raise ValueError("too many subscriptions")
            self._subs[key] = len(self._subs)
            self.counts[key] = 0
        return self._subs[key]

    def add_data(self, name: str, records: np.ndarray, multi_id: int = 0) -> None:
        """Samples of topic ``name`` instance ``multi_id``: a structured array of its
        format's dtype (:meth:`records`), each row one 'D' message at its timestamp."""
        msg_id = self.subscribe(name, multi_id)
        fmt = self.formats[name]
        records = np.ascontiguousarray(records)
        if records.dtype != fmt.dtype:
            raise ValueError(f"records of {name!r} must have its format's dtype (use records())")
        raw = records.tobytes()
        size, keep = fmt.size, fmt.size_logged
        head = struct.pack("<HBH", 2 + keep, ord("D"), msg_id)
        for i, ts in enumerate(records["timestamp"].tolist()):
            self._data.append((int(ts), self._order, head + raw[i * size:i * size + keep]))
            self._order += 1
        self.counts[(name, int(multi_id))] += len(records)

    def add_message(self, name: str, multi_id: int = 0, **values) -> None:
        """One sample of topic ``name`` from field values (missing fields are 0; a nested
        field takes a dict, an array of a format a list of dicts)."""
        rec = self.records(name, 1)
        _fill(rec, values)
        self.add_data(name, rec, multi_id)

    def add_logging(self, timestamp_us: int, text: str, level: int | str = "info") -> None:
        """A logged string ('L'), e.g. "[commander] Armed by external command"."""
        lvl = LOG_LEVELS[level] if isinstance(level, str) else int(level)
        if not 0 <= lvl <= 7:
            raise ValueError(f"log level must be 0..7, got {level}")
        body = struct.pack("<BQ", ord(str(lvl)), int(timestamp_us)) + text.encode()
        self._data.append((int(timestamp_us), self._order, _msg("L", body)))
        self._order += 1

    def add_parameter_change(self, timestamp_us: int, name: str, value: int | float) -> None:
        """A parameter set in flight: a 'P' message in the data at that time."""
        self._data.append((int(timestamp_us), self._order, _msg("P", _key_value(name, value, _param_type(value)))))
        self._order += 1

    # ---------------------------------------------------------------- output
    def to_bytes(self, sync_interval_us: int = 1_000_000) -> bytes:
        """The file: header, definitions, subscriptions, then the data in time order with
        a sync message every ``sync_interval_us`` of log time (0 = none)."""
        out = bytearray(MAGIC + bytes([VERSION]) + struct.pack("<Q", self.start_us))
        out += _msg("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        for d in self._defs:
            out += d
        for (name, multi_id), msg_id in self._subs.items():
            out += _msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        next_sync = self.start_us + sync_interval_us if sync_interval_us > 0 else None
        for ts, _, m in sorted(self._data, key=lambda x: (x[0], x[1])):
            while next_sync is not None and ts >= next_sync:
                out += _msg("S", SYNC_MAGIC)
                next_sync += sync_interval_us
            out += m
        return bytes(out)

    def write(self, path: str | Path) -> Path:
        p = Path(path)
        p.write_bytes(self.to_bytes())
        return p


# ======================================================================= PX4
#: PX4's topic layouts (field order as PX4 1.15/1.16 logs them; padding computed).
#: esc_report before esc_status, which holds eight of them.
PX4_FORMATS: dict[str, str] = {
    "vehicle_angular_velocity": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;float[3] xyz_derivative",
    "sensor_combined": (
        "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;int32_t accelerometer_timestamp_relative;"
        "float[3] accelerometer_m_s2;uint32_t accelerometer_integral_dt;uint8_t accelerometer_clipping;"
        "uint8_t gyro_clipping;uint8_t accel_calibration_count;uint8_t gyro_calibration_count"),
    "actuator_outputs": "uint64_t timestamp;uint32_t noutputs;float[16] output",
    "actuator_motors": "uint64_t timestamp;uint64_t timestamp_sample;float[12] control;uint16_t reversible_flags",
    "vehicle_status": (
        "uint64_t timestamp;uint64_t armed_time;uint64_t takeoff_time;uint64_t nav_state_timestamp;"
        "uint32_t valid_nav_states_mask;uint32_t can_set_nav_states_mask;uint16_t failure_detector_status;"
        "uint8_t arming_state;uint8_t latest_arming_reason;uint8_t latest_disarming_reason;"
        "uint8_t nav_state_user_intention;uint8_t nav_state;uint8_t executor_in_charge;uint8_t hil_state;"
        "uint8_t vehicle_type;bool failsafe;bool failsafe_and_user_took_over;uint8_t failsafe_defer_state;"
        "bool gcs_connection_lost;uint8_t gcs_connection_lost_counter;bool high_latency_data_link_lost;"
        "bool is_vtol;bool is_vtol_tailsitter;bool in_transition_mode;bool in_transition_to_fw;"
        "uint8_t system_type;uint8_t system_id;uint8_t component_id;bool safety_button_available;"
        "bool safety_off;bool power_input_valid;bool usb_connected;bool open_drone_id_system_present;"
        "bool open_drone_id_system_healthy;bool parachute_system_present;bool parachute_system_healthy;"
        "bool rc_calibration_in_progress;bool calibration_enabled;bool pre_flight_checks_pass"),
    "actuator_armed": ("uint64_t timestamp;bool armed;bool prearmed;bool ready_to_arm;bool lockdown;"
                       "bool manual_lockdown;bool force_failsafe;bool in_esc_calibration_mode"),
    "vehicle_land_detected": (
        "uint64_t timestamp;bool freefall;bool ground_contact;bool maybe_landed;bool landed;bool in_ground_effect;"
        "bool in_descend;bool has_low_throttle;bool vertical_movement;bool horizontal_movement;"
        "bool rotational_movement;bool close_to_ground_or_skipped_check;bool at_rest"),
    "battery_status": (
        "uint64_t timestamp;float voltage_v;float current_a;float current_average_a;float discharged_mah;"
        "float remaining;float scale;float time_remaining_s;float temperature;float[14] voltage_cell_v;"
        "float max_cell_voltage_delta;float full_charge_capacity_wh;float remaining_capacity_wh;"
        "float nominal_voltage;float internal_resistance_estimate;float ocv_estimate;float ocv_estimate_filtered;"
        "float volt_based_soc_estimate;float voltage_prediction;float prediction_error;"
        "float estimation_covariance_norm;uint16_t capacity;uint16_t cycle_count;uint16_t average_time_to_empty;"
        "uint16_t serial_number;uint16_t manufacture_date;uint16_t state_of_health;uint16_t max_error;"
        "uint16_t interface_error;uint16_t faults;uint16_t over_discharge_count;bool connected;uint8_t cell_count;"
        "uint8_t source;uint8_t priority;uint8_t id;bool is_powering_off;bool is_required;uint8_t warning"),
    "esc_report": ("uint64_t timestamp;uint32_t esc_errorcount;int32_t esc_rpm;float esc_voltage;float esc_current;"
                   "float esc_temperature;uint16_t failures;uint8_t esc_address;uint8_t esc_cmdcount;"
                   "uint8_t esc_state;uint8_t actuator_function;int8_t esc_power"),
    "esc_status": ("uint64_t timestamp;uint16_t counter;uint8_t esc_count;uint8_t esc_connectiontype;"
                   "uint8_t esc_online_flags;uint8_t esc_armed_flags;esc_report[8] esc"),
}

#: The topics of a simulated flight (esc_status only with rotor speeds; sensor_combined optional).
FLIGHT_TOPICS = ("vehicle_angular_velocity", "sensor_combined", "actuator_outputs", "actuator_motors",
                 "vehicle_status", "actuator_armed", "vehicle_land_detected", "battery_status", "esc_status")

#: vehicle_status values (PX4 vehicle_status.msg)
ARMING_STATE_STANDBY, ARMING_STATE_ARMED = 1, 2
NAVIGATION_STATE_ALTCTL = 1
VEHICLE_TYPE_ROTARY_WING = 1
#: esc_status.esc_connectiontype: DShot (with telemetry)
ESC_CONNECTION_TYPE_DSHOT = 5
#: actuator function of motor 1 (PX4 output_functions: Motor 1..12 = 101..112)
MOTOR1_FUNCTION = 101
#: ESCs an esc_status holds
MAX_ESCS = 8
#: motors actuator_motors holds
MAX_MOTORS = 12
#: PX4 generic airframes (SYS_AUTOSTART) of the presets whose numbering PX4's matches
PX4_AIRFRAMES = {"quad-x-ardupilot": 4001, "hexa-x-ardupilot": 6001, "octa-x-ardupilot": 8001}
#: MAV_TYPE per number of rotors (quad 2, hexa 13, octo 14, tri 15, deca 35, dodeca 29)
MAV_TYPES = {3: 15, 4: 2, 6: 13, 8: 14, 10: 35, 12: 29}
#: boot clock at simulated t = 0 (s): the .tlog's time_boot_ms at t = 0, so both logs share the clock
BOOT0_S = 20.0
#: standby on the ground before arming at t = 0 (s)
PREARM_S = 1.0
#: status topics (vehicle_status, actuator_armed, vehicle_land_detected) and battery_status, Hz
STATUS_HZ, BATTERY_HZ = 2.0, 5.0
#: the log's wall-clock date: the .tlog's epoch (2024-01-01T00:00:00Z) at simulated t = 0
EPOCH_S = 1704067200.0
MOT_POLE_COUNT = 14
#: PX4 version the layouts are from, as ver_sw_release encodes it (0xMMmmpptt; tt 0xFF = release)
VER_SW_RELEASE = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF


def px4_formats(writer: ULogWriter, names: Iterable[str] | None = None) -> None:
    """Define PX4's formats (:data:`PX4_FORMATS`, all or ``names`` and what they nest) in ``writer``."""
    want = set(PX4_FORMATS if names is None else names)
    if "esc_status" in want:
        want.add("esc_report")
    for name, spec in PX4_FORMATS.items():
        if name in want and name not in writer.formats:
            writer.add_format(name, spec)


def px4_autostart(vehicle: Vehicle) -> int:
    """PX4's SYS_AUTOSTART of the vehicle's frame: 4001 quad X, 6001 hexa X, 8001 octo X when
    its motors are that airframe's (positions, spins and numbering), else 0."""
    for preset, code in PX4_AIRFRAMES.items():
        m = match_layout(vehicle.motors, presets=[preset])
        if m is not None and m[1] == tuple(range(vehicle.n_motors)):
            return code
    return 0


def battery_cells(volts: float) -> int:
    """Cells of a LiPo pack at ``volts`` (charged 4.2 V a cell)."""
    return max(1, int(round(volts / 4.2)))


def px4_output_range(vehicle: Vehicle) -> tuple[float, float]:
    """PWM_MAIN_MIN/MAX of a motor output: the PWM at zero and full thrust.  PX4 maps its
    output linearly between MIN and MAX, so they are ArduPilot's spin range in us."""
    e = vehicle.esc
    span = e.pwm_max - e.pwm_min
    return e.pwm_min + span * e.spin_min, e.pwm_min + span * e.spin_max


def n_outputs(vehicle: Vehicle) -> int:
    """Outputs of the output group the motors are on: 8, or 16 when one is beyond 8."""
    return 8 if max(m.servo for m in vehicle.motors) <= 8 else 16


def px4_params(vehicle: Vehicle, battery_v: float = 16.4) -> dict[str, int | float]:
    """The parameters a PX4 vehicle of this frame has (int = int32_t, float = float), sorted.

    SYS_AUTOSTART (:func:`px4_autostart`), MAV_TYPE, CA_AIRFRAME 0 (multicopter),
    CA_ROTOR_COUNT, per rotor i = motor i+1: CA_ROTORi_PX/PY/PZ (m, FRD), KM = kQ/kT
    (positive for a CCW rotor, PX4's convention), CT = kT Omega_max^2 (N at full
    output), AX/AY/AZ = 0/0/-1 (upwards); per output n PWM_MAIN_FUNCn (101 + i for
    motor i), PWM_MAIN_MINn/MAXn (:func:`px4_output_range`; 1000/2000 unused),
    PWM_MAIN_DISn; THR_MDL_FAC (the thrust curve, PX4's (1-f) x + f x^2 =
    ArduPilot's MOT_THST_EXPO), MPC_THR_HOVER (hover thrust, 0..1), BAT1_N_CELLS,
    MOT_POLE_COUNT."""
    n = vehicle.n_motors
    p: dict[str, int | float] = {
        "SYS_AUTOSTART": px4_autostart(vehicle), "MAV_TYPE": MAV_TYPES.get(n, 2),
        "CA_AIRFRAME": 0, "CA_ROTOR_COUNT": n, "THR_MDL_FAC": float(vehicle.esc.thrust_expo),
        "BAT1_N_CELLS": battery_cells(battery_v), "MOT_POLE_COUNT": MOT_POLE_COUNT,
    }
    km = vehicle.torque_coeff / vehicle.thrust_coeff
    ct = vehicle.thrust_coeff * vehicle.omega_max_rad_s ** 2
    for i, m in enumerate(vehicle.motors):
        p.update({f"CA_ROTOR{i}_PX": float(m.x_m), f"CA_ROTOR{i}_PY": float(m.y_m), f"CA_ROTOR{i}_PZ": 0.0,
                  f"CA_ROTOR{i}_KM": float(km if m.spin == "ccw" else -km), f"CA_ROTOR{i}_CT": float(ct),
                  f"CA_ROTOR{i}_AX": 0.0, f"CA_ROTOR{i}_AY": 0.0, f"CA_ROTOR{i}_AZ": -1.0})
    lo, hi = px4_output_range(vehicle)
    motor_of = {m.servo: i for i, m in enumerate(vehicle.motors)}
    for ch in range(1, n_outputs(vehicle) + 1):
        i = motor_of.get(ch)
        p[f"PWM_MAIN_FUNC{ch}"] = 0 if i is None else MOTOR1_FUNCTION + i
        p[f"PWM_MAIN_MIN{ch}"] = 1000 if i is None else int(round(lo))
        p[f"PWM_MAIN_MAX{ch}"] = 2000 if i is None else int(round(hi))
        p[f"PWM_MAIN_DIS{ch}"] = int(round(vehicle.esc.pwm_min))
    hover = vehicle.hover_omega2()
    if hover is not None:
        p["MPC_THR_HOVER"] = float(min(max(hover / vehicle.omega_max_rad_s ** 2, 0.0), 1.0))
    return dict(sorted(p.items()))


def px4_flight_events(vehicle: Vehicle, truth: dict) -> list[tuple[float, str, int]]:
    """Parameters set in flight: PWM_MAIN_FUNCn = 0 (disabled) at an output removal."""
    if truth.get("kind") == "output_removed" and truth.get("rotor"):
        ch = vehicle.motors[int(truth["rotor"]) - 1].servo
        return [(float(truth["onset_s"]), f"PWM_MAIN_FUNC{ch}", 0)]
    return []


def _us(t_s, boot0_s: float) -> np.ndarray:
    return np.round((np.asarray(t_s, dtype=float) + boot0_s) * 1e6).astype(np.uint64)


def _check_rpm(rotor_rpm, n: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        t, rpm = rotor_rpm
        t = np.asarray(t, dtype=float)
        rpm = np.asarray(rpm, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("rotor speeds must be (times (K,) s, rpm (K, n))") from None
    if t.ndim != 1 or rpm.shape != (t.size, n):
        raise ValueError(f"rotor speeds must be times (K,) and rpm (K, {n}); got {t.shape} and {rpm.shape}")
    if n > MAX_ESCS:
        raise ValueError(f"esc_status holds {MAX_ESCS} ESCs; this vehicle has {n} motors")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(rpm))) or np.any(np.diff(t) < 0):
        raise ValueError("rotor speed times must be finite and non-decreasing, rpm finite")
    return t, rpm


def ulog_bytes(res: SimResult, **kwargs) -> bytes:
    """``res`` as the bytes of a PX4 ULog (:func:`flight_ulog`; ``kwargs`` as it takes)."""
    return flight_ulog(res, **kwargs).to_bytes()


def flight_ulog(res: SimResult, params: dict | None = None, events=None, boot0_s: float = BOOT0_S,
                prearm_s: float = PREARM_S, sensor_combined: bool = True, rotor_rpm=None,
                sysid: int = 1, compid: int = 1, epoch_s: float = EPOCH_S) -> ULogWriter:
    """``res`` as a PX4 ULog, in a :class:`ULogWriter` (see the module's docstring; topics
    :data:`FLIGHT_TOPICS`).

    * ``vehicle_angular_velocity`` (timestamp = timestamp_sample, xyz = the gyro
      samples, xyz_derivative their backward difference) and, with
      ``sensor_combined``, ``sensor_combined`` (gyro_rad the same, the specific
      force in accelerometer_m_s2) at the gyro sample times;
    * ``actuator_outputs`` instance 0 (the motors' group: noutputs 8 or 16, output
      = the servo outputs, us) and ``actuator_motors`` (control[i] = motor i+1's
      thrust 0..1 from its PWM through the ESC map, NaN for no motor) at the servo
      sample times; ``actuator_outputs`` instance 1 (an unused 8-output group at
      PWM_MAIN_DIS) once a second;
    * ``vehicle_status``, ``actuator_armed``, ``vehicle_land_detected`` at
      :data:`STATUS_HZ` and at arming; ``battery_status`` at :data:`BATTERY_HZ`
      (the battery model's voltage, or the .tlog's SYS_STATUS sag);
    * ``esc_status`` only with ``rotor_rpm`` = (times (K,) s simulated, rpm (K, n)
      mechanical): one sample per time, esc[i] = motor i+1;
    * ``params`` (default :func:`px4_params`) at boot, ``events``
      ((t_s, name, value); default :func:`px4_flight_events`) as 'P' in flight;
      'L' strings at log start and arming.

    Raises ValueError for a vehicle of more than 12 motors, or bad ``rotor_rpm``."""
    veh = res.vehicle
    n = veh.n_motors
    if n > MAX_MOTORS:
        raise ValueError(f"actuator_motors holds {MAX_MOTORS} motors; this vehicle has {n}")
    if not (math.isfinite(prearm_s) and prearm_s >= 0 and boot0_s - prearm_s >= 0):
        raise ValueError("prearm_s must be >= 0 and no more than boot0_s")
    rpm_t = rpm = None
    if rotor_rpm is not None:
        rpm_t, rpm = _check_rpm(rotor_rpm, n)
    cfg = res.config
    batt_v0 = cfg.battery_v_start if cfg.battery_v_start > 0 else 16.4
    params = px4_params(veh, batt_v0) if params is None else params
    events = px4_flight_events(veh, res.truth) if events is None else events
    duration = float(res.t[-1])
    start_us = int(_us(-prearm_s, boot0_s))
    arm_us = int(_us(0.0, boot0_s))
    w = ULogWriter(start_us)
    px4_formats(w, [t for t in FLIGHT_TOPICS if (t != "sensor_combined" or sensor_combined)
                    and (t != "esc_status" or rpm is not None)])
    w.add_info("sys_name", "PX4")
    w.add_info("ver_hw", "MAVFDI_SIM")
    w.add_info("ver_sw", "mavfdi-simulator")
    w.add_info("ver_sw_release", VER_SW_RELEASE, "uint32_t")
    w.add_info("sys_uuid", f"mavfdi-sim-{cfg.seed}")
    w.add_info("time_ref_utc", 0, "int32_t")
    for k, v in params.items():
        w.add_parameter(k, v)

    # per-step physics at a time: thrust (N) with the fault's loss, for the accelerometer and current
    dt = float(cfg.dt_s)
    kT = res.true_params.thrust_coeff

    def step_of(t):
        return np.clip(np.floor(np.asarray(t) / dt + 1e-9).astype(int), 0, len(res.t) - 1)

    def thrust(t):
        t = np.asarray(t, dtype=float)
        mult = np.ones((t.size, n))
        tr = res.truth
        if tr.get("kind", "thrust") == "thrust" and tr.get("rotor") and tr.get("f") is not None:
            ramp = float(tr.get("ramp_s") or 0.0)
            frac = np.clip((t - tr["onset_s"]) / ramp, 0, 1) if ramp > 0 else (t >= tr["onset_s"]).astype(float)
            mult[:, tr["rotor"] - 1] = 1.0 - (1.0 - tr["f"]) * frac
        return kT * np.sum(mult * res.u_omega2[step_of(np.maximum(t, 0.0))], axis=1)

    def battery(t):
        t = np.asarray(t, dtype=float)
        if res.battery_t is not None:
            return np.interp(t, res.battery_t, res.battery_volts)
        frac = np.clip(t / cfg.battery_duration_s, 0.0, 1.0)
        return 16.4 - 1.6 * frac - 2.0 * cfg.battery_sag * frac

    # ---- gyro topics
    gt, gyro = res.gyro_t, np.asarray(res.gyro, dtype=float)
    g_us = _us(gt, boot0_s)
    r = w.records("vehicle_angular_velocity", gt.size)
    r["timestamp"] = g_us
    r["timestamp_sample"] = g_us
    r["xyz"] = gyro
    if gt.size > 1:
        d = np.zeros_like(gyro)
        d[1:] = np.diff(gyro, axis=0) / np.maximum(np.diff(gt), 1e-6)[:, None]
        r["xyz_derivative"] = d
    if gt.size:
        w.add_data("vehicle_angular_velocity", r)
    if sensor_combined and gt.size:
        r = w.records("sensor_combined", gt.size)
        r["timestamp"] = g_us
        r["gyro_rad"] = gyro
        since = np.diff(gt, prepend=gt[0] - (gt[1] - gt[0] if gt.size > 1 else 0.0))  # s since the last sample
        r["gyro_integral_dt"] = np.round(since * 1e6).astype(np.uint32)
        r["accelerometer_integral_dt"] = r["gyro_integral_dt"]
        rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 7]))
        acc = rng.normal(0.0, 0.05, (gt.size, 3))
        acc[:, 2] -= thrust(gt) / veh.mass_kg if veh.mass_kg else GRAVITY
        r["accelerometer_m_s2"] = acc
        r["accel_calibration_count"] = 1
        r["gyro_calibration_count"] = 1
        w.add_data("sensor_combined", r)

    # ---- outputs
    st = res.servo_t
    s_us = _us(st, boot0_s)
    servo = np.asarray(res.servo)
    nout = n_outputs(veh)
    r = w.records("actuator_outputs", st.size)
    r["timestamp"] = s_us
    r["noutputs"] = nout
    r["output"][:, :servo.shape[1]] = servo[:, :16]
    if st.size:
        w.add_data("actuator_outputs", r, multi_id=0)
    r = w.records("actuator_motors", st.size)
    r["timestamp"] = s_us
    r["timestamp_sample"] = s_us
    ctrl = np.full((st.size, MAX_MOTORS), np.nan)
    ctrl[:, :n] = veh.esc.pwm_to_thrust_fraction(servo[:, veh.servo_channels].astype(float))
    r["control"] = ctrl
    if st.size:
        w.add_data("actuator_motors", r)
    aux_t = np.arange(-prearm_s, duration + 1e-9, 1.0)
    r = w.records("actuator_outputs", aux_t.size)
    r["timestamp"] = _us(aux_t, boot0_s)
    r["noutputs"] = 8
    r["output"][:, :8] = float(veh.esc.pwm_min)
    w.add_data("actuator_outputs", r, multi_id=1)

    # ---- status at STATUS_HZ from the log's start, and at arming
    status_t = np.unique(np.r_[np.arange(-prearm_s, duration + 1e-9, 1.0 / STATUS_HZ), 0.0])
    status_t = status_t[status_t <= duration + 1e-9]
    armed = status_t >= 0.0
    t_us = _us(status_t, boot0_s)
    r = w.records("vehicle_status", status_t.size)
    r["timestamp"] = t_us
    r["armed_time"] = np.where(armed, arm_us, 0)
    r["takeoff_time"] = np.where(armed, arm_us, 0)
    r["nav_state_timestamp"] = start_us
    r["arming_state"] = np.where(armed, ARMING_STATE_ARMED, ARMING_STATE_STANDBY)
    r["latest_arming_reason"] = np.where(armed, 14, 0)   # arm_disarm_reason: external command
    r["nav_state"] = r["nav_state_user_intention"] = NAVIGATION_STATE_ALTCTL
    r["vehicle_type"] = VEHICLE_TYPE_ROTARY_WING
    r["system_type"] = params.get("MAV_TYPE", MAV_TYPES.get(n, 2))
    r["system_id"], r["component_id"] = sysid, compid
    r["safety_off"] = r["power_input_valid"] = r["pre_flight_checks_pass"] = 1
    w.add_data("vehicle_status", r)
    r = w.records("actuator_armed", status_t.size)
    r["timestamp"] = t_us
    r["armed"] = armed
    r["ready_to_arm"] = 1
    w.add_data("actuator_armed", r)
    r = w.records("vehicle_land_detected", status_t.size)
    r["timestamp"] = t_us
    for k in ("ground_contact", "maybe_landed", "landed", "has_low_throttle", "close_to_ground_or_skipped_check",
              "at_rest"):
        r[k] = ~armed
    w.add_data("vehicle_land_detected", r)

    # ---- battery
    bt = np.arange(-prearm_s, duration + 1e-9, 1.0 / BATTERY_HZ)
    volts = battery(np.maximum(bt, 0.0))
    amps = np.where(bt >= 0, thrust(bt) * 1.0, 0.2)   # as SYS_STATUS: 1 A per N of thrust
    mah = np.r_[0.0, np.cumsum(0.5 * (amps[1:] + amps[:-1]) * np.diff(bt))] / 3.6
    frac = np.clip(np.maximum(bt, 0.0) / cfg.battery_duration_s, 0.0, 1.0)
    r = w.records("battery_status", bt.size)
    r["timestamp"] = _us(bt, boot0_s)
    r["voltage_v"] = volts
    r["current_a"] = r["current_average_a"] = amps
    r["discharged_mah"] = mah
    r["remaining"] = 1.0 - 0.8 * frac
    r["scale"] = 1.0
    r["time_remaining_s"] = r["temperature"] = np.nan
    r["connected"] = 1
    r["cell_count"] = int(params.get("BAT1_N_CELLS", battery_cells(batt_v0)))
    r["id"] = 1
    w.add_data("battery_status", r)

    # ---- ESC telemetry
    if rpm is not None:
        e_us = _us(rpm_t, boot0_s)
        if rpm_t.size and int(e_us[0]) < start_us:
            raise ValueError("rotor speed times start before the log")
        r = w.records("esc_status", rpm_t.size)
        r["timestamp"] = e_us
        r["counter"] = np.arange(rpm_t.size) & 0xFFFF
        r["esc_count"] = n
        r["esc_connectiontype"] = ESC_CONNECTION_TYPE_DSHOT
        r["esc_online_flags"] = r["esc_armed_flags"] = (1 << n) - 1
        esc = r["esc"]
        share = rpm ** 2 / np.maximum(np.sum(rpm ** 2, axis=1, keepdims=True), 1e-9)
        esc["timestamp"][:, :n] = e_us[:, None]
        esc["esc_rpm"][:, :n] = np.round(rpm).astype(np.int32)
        esc["esc_voltage"][:, :n] = battery(np.maximum(rpm_t, 0.0))[:, None]
        esc["esc_current"][:, :n] = thrust(rpm_t)[:, None] * share
        esc["esc_temperature"][:, :n] = 40.0
        esc["esc_address"][:, :n] = np.arange(n)
        esc["actuator_function"][:, :n] = MOTOR1_FUNCTION + np.arange(n)
        w.add_data("esc_status", r)

    # ---- strings and parameters set in flight
    start_utc = datetime.fromtimestamp(epoch_s - prearm_s, tz=timezone.utc)
    w.add_logging(start_us, "[logger] Start file log (type: full)")
    w.add_logging(start_us, f"[logger] ./log/{start_utc:%Y-%m-%d}/{start_utc:%H_%M_%S}.ulg")
    w.add_logging(arm_us, "[commander] Armed by external command")
    for t, name, value in events:
        w.add_parameter_change(int(_us(t, boot0_s)), name, value)
    return w


def write_ulog(path: str | Path, res: SimResult, **kwargs) -> Path:
    """Write ``res`` as a PX4 ULog at ``path`` (:func:`ulog_bytes`; ``kwargs`` as it takes).
    Returns the path."""
    p = Path(path)
    p.write_bytes(ulog_bytes(res, **kwargs))
    return p


def write_simulated_ulog(path, vehicle: Vehicle, sim_cfg, duration_s: float = 30.0, gyro_hz: float = 200.0,
                         servo_hz: float = 50.0, jitter_s: float = 0.0, loss: float = 0.0, force: bool = False,
                         vehicle_file: bool = True, boot0_s: float = BOOT0_S, prearm_s: float = PREARM_S,
                         file_vehicle=None, sensor_combined: bool = True, rotor_rpm=None,
                         sysid: int = 1, compid: int = 1, esc_hz: float = 0.0) -> dict:
    """Fly ``vehicle`` and write ``X.ulg`` (:func:`ulog_bytes`), ``X.toml`` (the vehicle
    file: ``file_vehicle`` when given, else the vehicle flown; not when ``vehicle_file``
    is false) and ``X.truth.json`` (onset in seconds since the flight's first gyro and
    output records, at arming, where the analysis counts its time from, as for a .tlog
    or a .bin; the log itself starts ``prearm_s`` earlier, in standby).  ``rotor_rpm`` (times,
    rpm) or a callable ``SimResult -> (times, rpm)`` adds esc_status; so does
    ``esc_hz`` > 0 (the simulator's ESC telemetry at that rate).  Refuses to
    overwrite any of them without ``force``.  Returns the truth dict."""
    from ..outputs import atomic_path
    from .plant import simulate_flight

    p = Path(path)
    toml_p, truth_p = sidecar_paths(p, p.with_suffix(""), vehicle_file, force)
    res = simulate_flight(vehicle, sim_cfg, duration_s, gyro_hz, servo_hz, jitter_s, loss, esc_rate_hz=esc_hz)
    if callable(rotor_rpm):
        rotor_rpm = rotor_rpm(res)
    elif rotor_rpm is None and res.esc_t is not None:     # the simulator's ESC telemetry, by motor
        rotor_rpm = (res.esc_t, res.esc_rpm[:, [m.servo - 1 for m in vehicle.motors]])
    batt_v0 = sim_cfg.battery_v_start if sim_cfg.battery_v_start > 0 else 16.4
    params = px4_params(vehicle, batt_v0)
    w = flight_ulog(res, params, boot0_s=boot0_s, prearm_s=prearm_s, sensor_combined=sensor_combined,
                    rotor_rpm=rotor_rpm, sysid=sysid, compid=compid)
    with atomic_path(p, force) as tmp:
        Path(tmp).write_bytes(w.to_bytes())
    truth = dict(res.truth)     # onset_s from the flight's first gyro / output record, as in a .tlog or a .bin
    messages = {(name if multi_id == 0 else f"{name}.{multi_id}"): k for (name, multi_id), k in w.counts.items()}
    truth.update(flight_facts(vehicle, sim_cfg, duration_s))
    truth.update({"rates_hz": {"vehicle_angular_velocity": gyro_hz, "actuator_outputs": servo_hz},
                  "log_start_us": int(_us(-prearm_s, boot0_s)), "armed_us": int(_us(0.0, boot0_s)),
                  "messages": messages})
    if res.battery_t is not None:
        truth["battery_v"] = [sim_cfg.battery_v_start, sim_cfg.battery_v_end]
    return write_sidecars(truth, vehicle, file_vehicle, toml_p, truth_p, vehicle_file, force)


__all__ = ["BOOT0_S", "FLIGHT_TOPICS", "Field", "Format", "flight_ulog", "PREARM_S", "PX4_FORMATS", "ULogWriter", "layout",
           "px4_autostart", "px4_flight_events", "px4_formats", "px4_params", "ulog_bytes", "write_simulated_ulog",
           "write_ulog"]
