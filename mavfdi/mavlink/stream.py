"""Messages to samples: what each gyro / servo message means, and one conversion state per vehicle.

Every path (live link, .tlog through pymavlink, .tlog fast scanner) turns a
message into the same small record first (:func:`gyro_record` /
:func:`servo_record`: plain ints and floats), and every record goes through the
same clock rules (:mod:`mavfdi.mavlink.clock`).
"""

from __future__ import annotations

import math
import operator
from collections import Counter
from typing import TYPE_CHECKING, Any, Iterable, Protocol

import numpy as np

from ..samples import ArmedSample, BatterySample, ClockReset, EscSample, GyroSample, ParamSample, ServoSample
from .clock import BootClock
from .enums import MAV_AUTOPILOT_INVALID, MAV_MODE_FLAG_SAFETY_ARMED, MULTIROTOR_TYPES, NOT_VEHICLE_TYPES

if TYPE_CHECKING:  # annotations only: reading a log needs no link (nor pymavlink)
    from .links import Link, Message

#: Gyro sources in priority order (first present wins).
GYRO_PRIORITY: tuple[str, ...] = ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3",
                                  "RAW_IMU", "ATTITUDE")
SERVO_MESSAGE = "SERVO_OUTPUT_RAW"
#: Text messages: only ArduPilot's "Frame: QUAD/X" line is kept (it names the frame class).
TEXT_MESSAGE = "STATUSTEXT"
#: The battery voltage: SYS_STATUS ``voltage_battery`` (mV, UINT16_MAX = unknown).
BATTERY_MESSAGE = "SYS_STATUS"
#: ESC telemetry (ArduPilot's AP_ESC_Telem): message -> the 0-based output channel of
#: its first ESC.  Each carries four ESCs; ``rpm`` is uint16 mechanical rpm (see
#: :func:`esc_record`).
ESC_MESSAGES: dict[str, int] = {"ESC_TELEMETRY_1_TO_4": 0, "ESC_TELEMETRY_5_TO_8": 4, "ESC_TELEMETRY_9_TO_12": 8}
#: The only message types the readers decode.
WANTED: tuple[str, ...] = GYRO_PRIORITY + (SERVO_MESSAGE, "HEARTBEAT", "PARAM_VALUE", TEXT_MESSAGE,
                                           BATTERY_MESSAGE) + tuple(ESC_MESSAGES)
#: SYS_STATUS ``voltage_battery``'s "unknown" (UINT16_MAX mV).
VOLTAGE_UNKNOWN_MV = 65535

#: ArduPilot MOT_* parameter -> EscMap field.
MOT_PARAMS = {
    "MOT_PWM_MIN": "pwm_min",
    "MOT_PWM_MAX": "pwm_max",
    "MOT_SPIN_MIN": "spin_min",
    "MOT_SPIN_MAX": "spin_max",
    "MOT_THST_EXPO": "thrust_expo",
}
#: Parameters the readers keep (PARAM_VALUE / PARM): what
#: :func:`mavfdi.vehicle_params.vehicle_from_params` reads, by name (a set, so that
#: the tlog fast path filters a full parameter download in one pass).
#:
#: * ArduPilot: FRAME (3.x), FRAME_CLASS, FRAME_TYPE; SERVO1..16_FUNCTION (which
#:   output drives which motor); MOT_* of the ESC map, MOT_SPIN_ARM, MOT_THST_HOVER,
#:   MOT_HOVER_LEARN, MOT_BAT_VOLT_MAX/MIN; RC3_MIN/MAX (MOT_PWM_MIN/MAX = 0).
#: * PX4: CA_AIRFRAME, CA_ROTOR_COUNT, CA_ROTORn_PX/PY/PZ/KM/CT/AX/AY/AZ (n = 0..11),
#:   PWM_MAIN_FUNCn / MINn / MAXn (n = 1..16), PWM_MIN/MAX, THR_MDL_FAC, MPC_THR_HOVER;
#:   before control allocation (no CA_*): SYS_AUTOSTART and MAV_TYPE (the airframe),
#:   PWM_MAIN_MIN/MAX; MOT_POLE_COUNT (ESC telemetry).
PARAMS_KEPT = frozenset(
    list(MOT_PARAMS) + ["RC3_MIN", "RC3_MAX", "FRAME", "FRAME_CLASS", "FRAME_TYPE", "MOT_SPIN_ARM",
                        "MOT_THST_HOVER", "MOT_HOVER_LEARN", "MOT_BAT_VOLT_MAX", "MOT_BAT_VOLT_MIN",
                        "CA_AIRFRAME", "CA_ROTOR_COUNT", "PWM_MIN", "PWM_MAX", "THR_MDL_FAC", "MPC_THR_HOVER",
                        "SYS_AUTOSTART", "MAV_TYPE", "PWM_MAIN_MIN", "PWM_MAIN_MAX", "MOT_POLE_COUNT"]
    + [f"SERVO{n}_FUNCTION" for n in range(1, 17)]
    + [f"CA_ROTOR{i}_{k}" for i in range(12) for k in ("PX", "PY", "PZ", "KM", "CT", "AX", "AY", "AZ")]
    + [f"PWM_MAIN_{k}{n}" for n in range(1, 17) for k in ("FUNC", "MIN", "MAX")]
    + ["MOT_THST_BAT_MAX", "MOT_THST_BAT_MIN"])  # ArduCopter 3.x's MOT_BAT_VOLT_MAX/MIN
#: Parameters only PX4 has: a log or link with one of them is a PX4 vehicle.
PX4_MARKERS = ("CA_ROTOR_COUNT", "SYS_AUTOSTART", "MPC_THR_HOVER", "THR_MDL_FAC")
#: ArduCopter 3.x parameter names -> their 4.x names (the same meaning and unit).
LEGACY_PARAMS = {"MOT_THST_BAT_MAX": "MOT_BAT_VOLT_MAX", "MOT_THST_BAT_MIN": "MOT_BAT_VOLT_MIN"}
#: The parameters that give the frame (geometry, spin, motor numbering, outputs).
FRAME_PARAMS = frozenset(k for k in PARAMS_KEPT if k.startswith(("FRAME", "SERVO", "CA_", "PWM_MAIN_FUNC",
                                                                  "SYS_AUTOSTART", "MAV_TYPE")))
SERVO_FIELDS = tuple(f"servo{i}_raw" for i in range(1, 17))
_servo_values = operator.attrgetter(*SERVO_FIELDS)   # the 16 PWM values (ints) of a message


def _i64(x: int) -> int:
    """A uint64 field as int64, wrapping as numpy's ``astype(np.int64)`` does (the
    fast path's cast), so an absurd ``time_usec`` is one bad record, not an overflow."""
    return x - (1 << 64) if x >= (1 << 63) else x


def gyro_record(name: str, m: Any) -> tuple[int, float, float, float] | None:
    """(boot_us, x, y, z rad/s FRD) of one gyro message, or None if it carries no gyro.

    Units and scaling:

    * HIGHRES_IMU x/y/zgyro: rad/s (float).  Only ``id`` 0; skipped when
      ``fields_updated`` is non-zero but has none of the gyro bits (0x38).
    * SCALED_IMU, SCALED_IMU2, SCALED_IMU3 x/y/zgyro: mrad/s (int16) / 1000.
    * RAW_IMU x/y/zgyro: the spec says "raw sensor units"; we assume what
      ArduPilot sends (``gyro * 1000``, i.e. mrad/s) and divide by 1000.
      Only ``id`` 0.
    * ATTITUDE roll/pitch/yawspeed: rad/s (the autopilot's filtered rates).

    Time is the vehicle boot clock in microseconds (``time_usec`` or
    ``time_boot_ms * 1000``).
    """
    if name == "HIGHRES_IMU":
        if m.id != 0:
            return None
        fu = m.fields_updated
        if fu != 0 and not fu & 0x38:
            return None
        return _i64(int(m.time_usec)), float(m.xgyro), float(m.ygyro), float(m.zgyro)
    if name == "ATTITUDE":
        return int(m.time_boot_ms) * 1000, float(m.rollspeed), float(m.pitchspeed), float(m.yawspeed)
    if name == "RAW_IMU":
        if m.id != 0:
            return None
        return _i64(int(m.time_usec)), m.xgyro / 1000.0, m.ygyro / 1000.0, m.zgyro / 1000.0
    # SCALED_IMU, SCALED_IMU2, SCALED_IMU3
    return int(m.time_boot_ms) * 1000, m.xgyro / 1000.0, m.ygyro / 1000.0, m.zgyro / 1000.0


def servo_record(m: Any) -> tuple[int, tuple[int, ...]] | None:
    """(time_usec as sent: uint32 us, 16 PWM values in us) or None for port != 0.

    Only port 0 (outputs 1..16 in MAVLink 2) is used; ArduPilot and PX4 put the
    main outputs there.
    """
    if m.port != 0:
        return None
    return int(m.time_usec), _servo_values(m)


def esc_record(name: str, m: Any) -> tuple[int, tuple[float, ...]]:
    """(0-based output channel of the first ESC, its four rpm) of one ESC_TELEMETRY_x_TO_y.

    Units and numbering, as ArduPilot sends them (checked in ArduPilot's
    ``libraries/AP_ESC_Telem/AP_ESC_Telem.cpp`` and ``libraries/AP_BLHeli/AP_BLHeli.cpp``,
    read with the code search tool, 2026): the backends store mechanical rpm
    (AP_BLHeli's serial and bidirectional-DShot telemetry divide the ESC's eRPM by the
    pole pairs, ``eRPM * 200 / SERVO_BLH_POLES`` on its eRPM/100 field) under the ESC
    index of the motor's servo output (``motor_map`` gives the output channel;
    ``get_average_motor_rpm(servo_channel_mask)`` tests bit ``i`` of the output mask
    for ESC ``i``), and ``send_esc_telemetry_mavlink`` puts ESC ``4 k + j`` (+ the
    ESC_TLM_MAV_OFS offset, 0 by default) in slot ``j`` of message ``k``, with
    ``rpm = |get_rpm()|`` clipped to uint16 (0 when the ESC gave no rpm lately).
    The field's description "RPM (eRPM)" in the message definition is older than that.
    """
    return ESC_MESSAGES[name], tuple(float(x) for x in m.rpm)


def sys_status_volts(mv):
    """SYS_STATUS ``voltage_battery`` (mV) -> V; NaN for UINT16_MAX ("unknown").  A
    number gives a float, an array (the fast tlog reader's column) an array."""
    mv = np.asarray(mv, dtype=np.float64)
    v = np.where(mv == VOLTAGE_UNKNOWN_MV, np.nan, mv / 1000.0)
    return float(v) if v.ndim == 0 else v


def is_frame_text(text: str) -> bool:
    """True for ArduPilot's "Frame: QUAD/X" text (STATUSTEXT / dataflash MSG), the one text kept."""
    return "Frame:" in text


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """A HEARTBEAT that may come from a vehicle (not a GCS, companion, gimbal...)."""
    return mav_type not in NOT_VEHICLE_TYPES and autopilot != MAV_AUTOPILOT_INVALID


def esc_overrides_from_params(params: dict[str, float]) -> tuple[dict[str, float], list[str]]:
    """EscMap field overrides from MOT_* parameters, as ArduPilot applies them.

    MOT_PWM_MIN / MOT_PWM_MAX of 0 mean "use RC3_MIN / RC3_MAX", and so does their
    absence (ArduCopter before 3.5 has no MOT_PWM_*).  Returns
    ``(overrides, notes)``; an inconsistent set (max <= min) is not applied
    and a note says why.
    """
    out: dict[str, float] = {}
    notes: list[str] = []
    if any(k in params for k in PX4_MARKERS):
        return out, notes    # PX4 (which has RC3_MIN/MAX too): its ESC map is PWM_MAIN_*, read with its frame
    old_copter = "MOT_PWM_MIN" not in params and "MOT_PWM_MAX" not in params
    for pname, fname in MOT_PARAMS.items():
        if pname not in params:
            rc = {"MOT_PWM_MIN": "RC3_MIN", "MOT_PWM_MAX": "RC3_MAX"}.get(pname)
            if old_copter and rc in params and math.isfinite(params[rc]) and params[rc] > 0:
                out[fname] = float(params[rc])   # ArduCopter before 3.5: the throttle channel's range
                notes.append(f"no {pname} (ArduCopter 3.x): using {rc}={params[rc]:g}")
            continue
        v = float(params[pname])
        if not math.isfinite(v):
            notes.append(f"{pname}={v} ignored (not finite)")
            continue
        if pname in ("MOT_PWM_MIN", "MOT_PWM_MAX") and v == 0:
            rc = "RC3_MIN" if pname == "MOT_PWM_MIN" else "RC3_MAX"
            if rc in params and math.isfinite(params[rc]) and params[rc] > 0:
                v = float(params[rc])
                notes.append(f"{pname}=0: using {rc}={v:g}")
            else:
                notes.append(f"{pname}=0 and no {rc}: kept the vehicle file's value")
                continue
        out[fname] = v
    return out, notes


class VehicleLike(Protocol):
    """What the MAVLink layer needs of the caller's vehicle model (a
    :class:`mavfdi.vehicle.Vehicle`): its ESC map (``pwm_min``, ``pwm_max``, ``spin_min``,
    ``spin_max``, ``thrust_expo``) and a copy with some of those changed.  The layer reads
    messages; what a vehicle is, it leaves to the model, and imports none of it."""

    esc: Any

    def with_esc(self, **changes: float) -> "VehicleLike": ...


def apply_esc(vehicle: VehicleLike, overrides: dict[str, float]) -> tuple[VehicleLike, dict[str, float], list[str]]:
    """``vehicle`` with the ESC overrides applied, unless they are inconsistent."""
    notes: list[str] = []
    if not overrides:
        return vehicle, {}, notes
    cand = vehicle.with_esc(**overrides)
    e = cand.esc
    if e.pwm_max <= e.pwm_min or e.spin_max <= e.spin_min or not -1 <= e.thrust_expo <= 1:
        notes.append(f"MOT_* parameters {overrides} are inconsistent; kept the vehicle file's ESC values")
        return vehicle, {}, notes
    return cand, dict(overrides), notes


class VehicleStream:
    """Conversion state of one vehicle (sysid, compid): clock, gyro source, armed, params.

    :meth:`feed_message` turns a live :class:`Message` into samples; the
    per-record methods :meth:`feed_gyro` / :meth:`feed_servo` /
    :meth:`feed_heartbeat` / :meth:`feed_param` take the same records, so every
    path shares one conversion.  ``gyro_source`` fixes the gyro message; when
    None (live) the best source heard so far is used and a better one takes
    over when it appears.
    """

    def __init__(self, sysid: int, compid: int, gyro_source: str | None = None,
                 servo_wraps: bool = True, t0: float | None = None) -> None:
        self.sysid = sysid
        self.compid = compid
        self.gyro_source = gyro_source
        self._lock_source = gyro_source is not None
        self.clock = BootClock(servo_wraps=servo_wraps)
        self.t0 = t0  # reception time of the first record (s); times are relative to it
        self.armed: bool | None = None
        self.params: dict[str, float] = {}
        self.texts: list[str] = []     # "Frame: ..." texts, in order (ArduPilot's frame class)
        self.changes = 0               # bumps on every new parameter value or "Frame:" text
        self.counts: Counter = Counter()
        self._last_event_t = 0.0  # events before the first sample sit at t = 0

    @property
    def skipped(self) -> Counter:
        return self.clock.skipped

    def _ev_t(self, hdr_s: float) -> float:
        t = max(self._last_event_t, self.clock.event_time(hdr_s))
        self._last_event_t = t
        return t

    def note_events(self, out: list) -> None:
        """Keep later events after any :class:`ClockReset` in ``out``."""
        for s in out:
            if isinstance(s, ClockReset):
                self._last_event_t = max(self._last_event_t, s.t_s)

    def gyro_time(self, hdr_s: float, boot_us: int, x: float, y: float, z: float, out: list) -> float | None:
        """What :meth:`feed_gyro` does short of building the sample: its time, or None
        when it is dropped; events (a :class:`ClockReset`) are appended to ``out``."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.clock.skipped["non_finite_gyro"] += 1
            return None
        t = self.clock.gyro(hdr_s, boot_us, out)
        if out:
            self.note_events(out)
        return t

    def servo_time(self, hdr_s: float, raw_us: int, out: list) -> float | None:
        """:meth:`feed_servo` short of building the sample (see :meth:`gyro_time`)."""
        t = self.clock.servo(hdr_s, raw_us, out)
        if out:
            self.note_events(out)
        return t

    def feed_gyro(self, hdr_s: float, boot_us: int, x: float, y: float, z: float) -> list:
        out: list = []
        t = self.gyro_time(hdr_s, boot_us, x, y, z, out)
        if t is not None:
            out.append(GyroSample(t, np.array((x, y, z))))
        return out

    def feed_servo(self, hdr_s: float, raw_us: int, pwm: Iterable[int]) -> list:
        out: list = []
        t = self.servo_time(hdr_s, raw_us, out)
        if t is not None:
            out.append(ServoSample(t, np.array(pwm, dtype=float)))
        return out

    def feed_heartbeat(self, hdr_s: float, base_mode: int) -> list:
        armed = bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        if armed == self.armed:
            return []
        self.armed = armed
        return [ArmedSample(self._ev_t(hdr_s), armed)]

    def feed_param(self, hdr_s: float, name: str, value: float) -> list:
        """A parameter value; ArduCopter 3.x names (:data:`LEGACY_PARAMS`) become the 4.x ones."""
        if name not in PARAMS_KEPT:
            return []
        name = LEGACY_PARAMS.get(name, name)
        if self.params.get(name) == value:
            return []
        self.params[name] = value
        self.changes += 1
        return [ParamSample(self._ev_t(hdr_s), name, value)]

    def feed_battery(self, hdr_s: float, volts: float) -> list:
        """A battery voltage (V; NaN or <= 0 = unknown: no sample)."""
        if not (math.isfinite(volts) and volts > 0.0):
            return []
        return [BatterySample(self._ev_t(hdr_s), float(volts))]

    def feed_esc(self, hdr_s: float, first: int, rpm: Iterable[float]) -> list:
        """ESC rpm (mechanical) of outputs ``first``, ``first + 1``, ... (0-based): one
        :class:`EscSample`, the other outputs NaN.  The messages carry no time of their own:
        the sample takes the vehicle clock's latest output time (as HEARTBEAT does)."""
        r = np.full(16, np.nan)
        vals = np.asarray(tuple(rpm), dtype=float)
        k = min(len(vals), 16 - first)
        if k <= 0:
            return []
        r[first:first + k] = vals[:k]
        return [EscSample(self._ev_t(hdr_s), r)]

    def feed_text(self, text: str) -> list:
        """A STATUSTEXT / MSG text: kept when it is the "Frame:" line (no sample)."""
        if is_frame_text(text) and (not self.texts or self.texts[-1] != text):
            self.texts.append(text)
            self.changes += 1
        return []

    def feed_message(self, msg: Message) -> list:
        """Samples from one live message of this vehicle (empty if not relevant)."""
        return self.feed_record(msg.name, msg.raw if msg.raw is not None else _FieldsView(msg.fields), msg.t_wall)

    def feed_record(self, name: str, m: Any, t_wall: float) -> list:
        """Samples from one live message ``name`` whose fields are attributes of ``m``
        (a pymavlink message, or the named tuple of :func:`~mavfdi.mavlink.dialect.payload_decoder`),
        received at ``t_wall``."""
        if self.t0 is None:
            self.t0 = t_wall
        hdr = t_wall - self.t0
        self.counts[name] += 1
        if name in GYRO_PRIORITY:
            if not self._lock_source:
                cur = self.gyro_source
                if cur is None or GYRO_PRIORITY.index(name) < GYRO_PRIORITY.index(cur):
                    self.gyro_source = name
            if name != self.gyro_source:
                return []
            rec = gyro_record(name, m)
            return [] if rec is None else self.feed_gyro(hdr, *rec)
        if name == SERVO_MESSAGE:
            rec = servo_record(m)
            return [] if rec is None else self.feed_servo(hdr, *rec)
        if name == "HEARTBEAT":
            return self.feed_heartbeat(hdr, int(m.base_mode))
        if name == "PARAM_VALUE":
            return self.feed_param(hdr, _text(m.param_id), float(m.param_value))
        if name == TEXT_MESSAGE:
            return self.feed_text(_text(m.text))
        if name == BATTERY_MESSAGE:
            return self.feed_battery(hdr, sys_status_volts(m.voltage_battery))
        if name in ESC_MESSAGES:
            return self.feed_esc(hdr, *esc_record(name, m))
        return []

    def esc_overrides(self) -> tuple[dict[str, float], list[str]]:
        return esc_overrides_from_params(self.params)


def _text(v) -> str:
    """A char[] field as str (pymavlink gives str; raw payload views may give bytes)."""
    if isinstance(v, (bytes, bytearray)):
        v = bytes(v).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(v).rstrip("\x00")


class _FieldsView:
    """Attribute access over a Message.fields dict (for Messages built without .raw)."""

    def __init__(self, fields: dict) -> None:
        self.__dict__.update(fields)


def message_to_samples(msg: Message, state: VehicleStream) -> list:
    """Samples from one received message, using ``state`` (one per vehicle)."""
    return state.feed_message(msg)


class LiveSource:
    """Demultiplex a live link into per-vehicle sample streams.

    Only components whose HEARTBEAT is a multirotor MAV_TYPE are vehicles
    (ground stations, companions, gimbals... are ignored); their gyro/servo
    messages before that first HEARTBEAT are ignored too.  ``sysid``
    restricts it to one vehicle.  :meth:`recv` returns ``[(sysid, sample), ...]``
    (possibly empty on timeout).
    """

    def __init__(self, link: Link, sysid: int | None = None) -> None:
        self.link = link
        self.sysid = sysid
        self.vehicles: dict[tuple[int, int], VehicleStream] = {}
        self.ignored: Counter = Counter()  # (sysid, compid) -> messages ignored
        self.t0: float | None = None

    def process(self, msg: Message) -> list[tuple[int, Any]]:
        if self.t0 is None:
            self.t0 = msg.t_wall
        key = (msg.sysid, msg.compid)
        if self.sysid is not None and msg.sysid != self.sysid:
            self.ignored[key] += 1
            return []
        st = self.vehicles.get(key)
        if st is None:
            if msg.name == "HEARTBEAT" and msg.fields.get("type") in MULTIROTOR_TYPES:
                st = self.vehicles[key] = VehicleStream(msg.sysid, msg.compid, t0=self.t0)
            else:
                self.ignored[key] += 1
                return []
        return [(msg.sysid, s) for s in st.feed_message(msg)]

    def recv(self, timeout_s: float) -> list[tuple[int, Any]]:
        msg = self.link.recv(timeout_s)
        return [] if msg is None else self.process(msg)
