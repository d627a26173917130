"""Plant -> MAVLink 2, the way an ArduPilot copter speaks it.

:class:`Emitter` samples a :class:`~mavfdi.sim.plant.Plant` into messages at
per-message rates (with jitter and loss), and answers a ground station:

* PARAM_REQUEST_LIST / PARAM_REQUEST_READ -> PARAM_VALUE for the parameters
  an ArduPilot copter of that frame has (:func:`mavfdi.vehicle_params.params_for_vehicle`:
  FRAME_CLASS, FRAME_TYPE, SERVO1..16_FUNCTION, MOT_PWM_MIN/MAX, MOT_SPIN_MIN/MAX,
  MOT_THST_EXPO, MOT_BAT_VOLT_MAX/MIN, MOT_THST_HOVER); PARAM_REQUEST_LIST is
  preceded, as ArduPilot's banner, by the STATUSTEXT "Frame: HEXA/X" (class/type);
* COMMAND_LONG / COMMAND_INT MAV_CMD_SET_MESSAGE_INTERVAL (511),
  MAV_CMD_REQUEST_MESSAGE (512), MAV_CMD_GET_MESSAGE_INTERVAL (510),
  MAV_CMD_INJECT_FAILURE (420) -> COMMAND_ACK; any other command ->
  COMMAND_ACK UNSUPPORTED;
* REQUEST_DATA_STREAM (ArduPilot's stream groups);
* STATUSTEXT -> printed on the console; everything else (other heartbeats,
  FTP, PARAM_SET ...) is ignored, as are messages for another target system.

An output removed in flight (the plant's ``output_removed`` fault, as
``SERVOn_FUNCTION`` set from a motor function to 1) is announced as ArduPilot
announces a parameter set: one PARAM_VALUE ``SERVOn_FUNCTION`` = 1 at its onset
(and the parameter keeps that value when asked for again).

HEARTBEAT's MAV_TYPE follows the number of motors (QUADROTOR, HEXAROTOR,
OCTOROTOR, ...), as ArduCopter's does.  With ``send_params_at_start`` (a .tlog
written as if a ground station had fetched the parameters) the "Frame:" text and
every parameter follow the first HEARTBEAT.

MAV_CMD_INJECT_FAILURE: param1 failure unit (101 = motor), param2 failure type
(0 OK clears the fault, 1 OFF and 5 SLOW fail it), param3 instance = rotor
(1-based), **param4 the remaining thrust fraction** (0..1, default 0 = off;
MAVLink has no partial-thrust type, so it travels in this spare parameter).

Only :mod:`mavfdi.mavlink` touches pymavlink; this module builds field
dicts and asks it for bytes.  :func:`run_to_tlog` runs faster than real time
with simulated timestamps from a fixed epoch (byte-for-byte reproducible);
:func:`run_live` runs in real time on a link.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..mavlink import MSG_ID, MavEncoder, Message, TlogWriter, tlog_records
from ..mavlink.enums import (FAILURE_TYPE_OFF, FAILURE_TYPE_OK, FAILURE_TYPE_SLOW, FAILURE_UNIT_SYSTEM_MOTOR,
                             MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_CMD_GET_MESSAGE_INTERVAL, MAV_CMD_INJECT_FAILURE,
                             MAV_CMD_REQUEST_MESSAGE, MAV_CMD_SET_MESSAGE_INTERVAL,
                             MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
                             MAV_MODE_FLAG_SAFETY_ARMED, MAV_MODE_FLAG_STABILIZE_ENABLED, MAV_PARAM_TYPE_REAL32,
                             MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_SEVERITY_INFO,
                             MAV_SEVERITY_NAME, MAV_STATE_ACTIVE, MAV_TYPE_DECAROTOR, MAV_TYPE_DODECAROTOR,
                             MAV_TYPE_HEXAROTOR, MAV_TYPE_OCTOROTOR, MAV_TYPE_QUADROTOR)
from ..vehicle import Vehicle
from .plant import GRAVITY, Plant, quat_to_euler
from .sidecars import flight_facts, sidecar_paths, write_sidecars

#: tlog timestamps in --out mode: simulated time from this fixed epoch (2024-01-01T00:00:00Z).
TLOG_EPOCH_S = 1704067200.0

#: The messages the simulator sends, by name -> id.
MSG_IDS = {m: MSG_ID[m] for m in ("HEARTBEAT", "SYS_STATUS", "SCALED_IMU", "ATTITUDE", "SERVO_OUTPUT_RAW",
                                  "HIGHRES_IMU", "SCALED_IMU2", "ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8",
                                  "ESC_TELEMETRY_9_TO_12")}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}
GYRO_MSGS = {"highres": "HIGHRES_IMU", "scaled": "SCALED_IMU", "scaled2": "SCALED_IMU2"}
DEFAULT_RATES_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "ATTITUDE": 25.0, "SERVO_OUTPUT_RAW": 50.0,
                    "HIGHRES_IMU": 200.0, "SCALED_IMU": 0.0, "SCALED_IMU2": 0.0,
                    "ESC_TELEMETRY_1_TO_4": 0.0, "ESC_TELEMETRY_5_TO_8": 0.0, "ESC_TELEMETRY_9_TO_12": 0.0}
#: ESC telemetry messages -> 0-based output channel of their first ESC (ArduPilot: ESC index =
#: the motor's output channel), and the rate ``--esc-telemetry`` gives them, Hz (ArduPilot's
#: ESC_TELEMETRY stream, SRn_EXTRA3, at its usual ~10 Hz).
ESC_MSGS = {"ESC_TELEMETRY_1_TO_4": 0, "ESC_TELEMETRY_5_TO_8": 4, "ESC_TELEMETRY_9_TO_12": 8}
ESC_RATE_HZ = 10.0


def esc_rates(vehicle: Vehicle, hz: float = ESC_RATE_HZ) -> dict[str, float]:
    """The ESC_TELEMETRY_x_TO_y messages that carry ``vehicle``'s motor outputs, at ``hz``."""
    chans = [m.servo - 1 for m in vehicle.motors]
    return {name: hz for name, first in ESC_MSGS.items() if any(first <= c < first + 4 for c in chans)}
# REQUEST_DATA_STREAM groups (ArduPilot GCS_MAVLink stream ids)
STREAMS = {1: ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2"), 2: ("SYS_STATUS",), 3: ("SERVO_OUTPUT_RAW",),
           10: ("ATTITUDE",)}

#: ALT_HOLD in ArduCopter's custom_mode
_COPTER_ALT_HOLD = 2
#: HEARTBEAT MAV_TYPE per number of motors (ArduCopter's get_frame_mav_type)
_MAV_TYPES = {4: MAV_TYPE_QUADROTOR, 6: MAV_TYPE_HEXAROTOR, 8: MAV_TYPE_OCTOROTOR, 10: MAV_TYPE_DECAROTOR,
              12: MAV_TYPE_DODECAROTOR}


def frame_text(params: dict) -> str | None:
    """ArduPilot's "Frame: CLASS/TYPE" line for FRAME_CLASS / FRAME_TYPE (None without them)."""
    from ..vehicle import ARDUPILOT_CLASS_NAMES, ARDUPILOT_TYPE_NAMES

    if "FRAME_CLASS" not in params or "FRAME_TYPE" not in params:
        return None
    c, t = int(params["FRAME_CLASS"]), int(params["FRAME_TYPE"])
    return f"Frame: {ARDUPILOT_CLASS_NAMES.get(c, c)}/{ARDUPILOT_TYPE_NAMES.get(t, t)}"


def vehicle_params(vehicle: Vehicle) -> dict[str, float]:
    """The parameters the simulated vehicle has (and a log of it carries)."""
    from ..vehicle_params import params_for_vehicle

    return params_for_vehicle(vehicle)


@dataclass
class EmitterConfig:
    """Link-side settings of the simulated vehicle.

    ``rates_hz`` overrides :data:`DEFAULT_RATES_HZ` per message name (0 = off);
    the gyro message chosen by ``gyro_msg`` gets HIGHRES_IMU's default rate
    unless given.  ``jitter_s`` is the std of each message's send-time jitter
    (clipped to 0.45 of its period), ``loss`` the probability a message is lost.
    """

    rates_hz: dict[str, float] = field(default_factory=dict)
    gyro_msg: str = "highres"
    jitter_s: float = 0.0
    loss: float = 0.0
    sysid: int = 1
    compid: int = 1
    seed: int = 0
    boot_offset_s: float = 20.0   # vehicle clock (time_boot_ms) at simulated t = 0
    send_params_at_start: bool = False  # as if a GCS had fetched parameters (tlog mode)

    def resolved_rates(self) -> dict[str, float]:
        if self.gyro_msg not in GYRO_MSGS:
            raise ValueError(f"gyro message must be one of {', '.join(GYRO_MSGS)}, got {self.gyro_msg!r}")
        rates = dict(DEFAULT_RATES_HZ)
        gname = GYRO_MSGS[self.gyro_msg]
        if gname != "HIGHRES_IMU":
            rates[gname] = rates["HIGHRES_IMU"]
            rates["HIGHRES_IMU"] = 0.0
        for k, v in self.rates_hz.items():
            name = k.upper()
            if name not in rates:
                raise ValueError(f"unknown message {k!r} for a rate; choose from {', '.join(rates)}")
            if not (v >= 0 and math.isfinite(v)) or v > 1000:
                raise ValueError(f"rate of {name} must be 0..1000 Hz, got {v}")
            rates[name] = float(v)
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")
        if self.jitter_s < 0:
            raise ValueError("jitter must be >= 0")
        return rates


class Emitter:
    """Turns a plant into MAVLink packets and answers a ground station.

    Use :meth:`next_time` / :meth:`due` to get packets on schedule (the caller
    advances the plant), and :meth:`handle` for incoming messages; both return
    lists of encoded packets to send.  ``console`` receives lines to show.
    """

    def __init__(self, plant: Plant, cfg: EmitterConfig | None = None,
                 console: Callable[[str], None] = print, signing_key: bytes | None = None):
        self.plant = plant
        self.cfg = cfg or EmitterConfig()
        self.rates = self.cfg.resolved_rates()
        self.console = console
        self.enc = MavEncoder(self.cfg.sysid, self.cfg.compid, signing_key=signing_key)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(self.cfg.seed), 5]))
        self._noise_std = plant.cfg.gyro_noise_rad_s
        self._bias = np.asarray(plant.cfg.gyro_bias_rad_s, dtype=float)
        self.params = vehicle_params(plant.vehicle)
        self.frame_text = frame_text(self.params)
        self._mav_type = _MAV_TYPES.get(plant.vehicle.n_motors, MAV_TYPE_QUADROTOR)
        self._heap: list[tuple[float, int, str, float, int]] = []  # (send time, order, name, grid time, generation)
        self._gen = {name: 0 for name in self.rates}  # bumps when a rate changes
        self._order = 0
        self.sent: dict[str, int] = {name: 0 for name in self.rates}
        self.injected: list[dict] = []  # faults injected over MAVLink, with plant time
        for name, hz in self.rates.items():
            self._schedule(name, plant.t)
        self._pending: list[bytes] = []
        self._removal_announced = False
        if self.cfg.send_params_at_start:
            self._pending += self._banner() + [self._param_value(i) for i in range(len(self.params))]

    # -------------------------------------------------------------- schedule
    def _schedule(self, name: str, grid_t: float) -> None:
        hz = self.rates[name]
        if hz <= 0:
            return
        period = 1.0 / hz
        j = 0.0
        if self.cfg.jitter_s > 0 and name not in ("HEARTBEAT", "SYS_STATUS"):
            j = float(np.clip(self._rng.normal(0.0, self.cfg.jitter_s), -0.45 * period, 0.45 * period))
        self._order += 1
        heapq.heappush(self._heap, (max(grid_t + j, 0.0), self._order, name, grid_t, self._gen[name]))

    def set_rate(self, name: str, hz: float) -> None:
        """Change one message's rate (0 = off) from now on."""
        self.rates[name] = max(0.0, float(hz))
        self._gen[name] += 1  # cancels what is queued
        self._schedule(name, self.plant.t + (1.0 / hz if hz > 0 else 0.0))

    def next_time(self) -> float:
        """Plant time of the next scheduled message (inf if none)."""
        while self._heap and self._heap[0][4] != self._gen[self._heap[0][2]]:
            heapq.heappop(self._heap)
        return self._heap[0][0] if self._heap else math.inf

    def due(self) -> list[bytes]:
        """Packets due at the plant's current time (call after advancing the plant)."""
        out: list[bytes] = []
        t = self.plant.t + 1e-9
        while self._heap and self._heap[0][0] <= t:
            _, _, name, grid_t, gen = heapq.heappop(self._heap)
            if gen != self._gen[name]:
                continue
            pkt = self.encode_now(name)
            if self.cfg.loss > 0 and self._rng.uniform() < self.cfg.loss:
                pass  # lost on the link (the sequence number still advanced)
            else:
                out.append(pkt)
                self.sent[name] += 1
            self._schedule(name, grid_t + 1.0 / self.rates[name])
        self._announce_removal()
        out += self._pending  # parameters after the first HEARTBEAT
        self._pending = []
        return out

    def _announce_removal(self) -> None:
        """PARAM_VALUE SERVOn_FUNCTION = 1 once an output removal has begun."""
        of = getattr(self.plant, "output_fault", None)
        if self._removal_announced or of is None or of["kind"] != "output_removed" or self.plant.t < of["onset_s"]:
            return
        self._removal_announced = True
        ch = self.plant.vehicle.motors[of["rotor"] - 1].servo
        name = f"SERVO{ch}_FUNCTION"
        self.params[name] = 1.0
        self._pending.append(self._param_value(list(self.params).index(name)))

    # -------------------------------------------------------------- messages
    def _gyro(self) -> np.ndarray:
        return self.plant.w + self._bias + self._rng.normal(0.0, self._noise_std, 3)

    def _boot_s(self) -> float:
        return self.plant.t + self.cfg.boot_offset_s

    def fields(self, name: str) -> dict:
        """Field dict of message ``name`` from the plant's current state."""
        p = self.plant
        tb = self._boot_s()
        ms = int(tb * 1000) & 0xFFFFFFFF
        if name == "HEARTBEAT":
            # an armed ArduCopter in ALT_HOLD
            return dict(type=self._mav_type, autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
                        base_mode=(MAV_MODE_FLAG_SAFETY_ARMED | MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                                   | MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                        custom_mode=_COPTER_ALT_HOLD, system_status=MAV_STATE_ACTIVE, mavlink_version=3)
        if name == "SYS_STATUS":
            frac = min(p.t / p.cfg.battery_duration_s, 1.0)
            volts = p.battery_volts()      # the battery model's, when the flight has one
            if volts is None:
                volts = 16.4 - 1.6 * frac - 2.0 * p.cfg.battery_sag * frac
            amps = p.thrust_n() * 1.0
            sensors = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x400 | 0x800 | 0x1000 | 0x8000
            return dict(onboard_control_sensors_present=sensors, onboard_control_sensors_enabled=sensors,
                        onboard_control_sensors_health=sensors, load=250, voltage_battery=int(volts * 1000),
                        current_battery=int(amps * 100), battery_remaining=int(round(100 * (1 - 0.8 * frac))),
                        drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0,
                        errors_count3=0, errors_count4=0)
        if name == "ATTITUDE":
            r, pi, y = quat_to_euler(p.q)
            g = self._gyro()
            return dict(time_boot_ms=ms, roll=float(r), pitch=float(pi), yaw=float(y),
                        rollspeed=float(g[0]), pitchspeed=float(g[1]), yawspeed=float(g[2]))
        if name in ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2"):
            g = self._gyro()
            acc = np.array([0.0, 0.0, -p.thrust_n() / p.vehicle.mass_kg]) + self._rng.normal(0.0, 0.05, 3)
            mag = self._mag_body()
            if name == "HIGHRES_IMU":
                return dict(time_usec=int(tb * 1e6), xacc=float(acc[0]), yacc=float(acc[1]), zacc=float(acc[2]),
                            xgyro=float(g[0]), ygyro=float(g[1]), zgyro=float(g[2]),
                            xmag=float(mag[0]), ymag=float(mag[1]), zmag=float(mag[2]),
                            abs_pressure=1013.25, diff_pressure=0.0, pressure_alt=float(-p.xz[0]),
                            temperature=35.0, fields_updated=0x1FFF, id=0)
            i16 = lambda v: int(np.clip(round(v), -32768, 32767))  # noqa: E731
            a_mg = acc / GRAVITY * 1000.0
            g_mrad = g * 1000.0  # SCALED_IMU gyro is mrad/s (int16)
            return dict(time_boot_ms=ms, xacc=i16(a_mg[0]), yacc=i16(a_mg[1]), zacc=i16(a_mg[2]),
                        xgyro=i16(g_mrad[0]), ygyro=i16(g_mrad[1]), zgyro=i16(g_mrad[2]),
                        xmag=i16(mag[0] * 1000), ymag=i16(mag[1] * 1000), zmag=i16(mag[2] * 1000),
                        temperature=3500)
        if name == "SERVO_OUTPUT_RAW":
            s = p.servo_raw()
            d = {f"servo{i + 1}_raw": int(s[i]) for i in range(16)}
            return dict(time_usec=int(tb * 1e6) & 0xFFFFFFFF, port=0, **d)  # uint32, wraps at ~71.6 min
        if name in ESC_MSGS:
            first = ESC_MSGS[name]
            rpm = np.zeros(16)
            rpm[p.vehicle.servo_channels] = p.rotor_rpm()
            r4 = [int(np.clip(round(x), 0, 65535)) for x in rpm[first:first + 4]]
            has = [1 if any(m.servo - 1 == first + j for m in p.vehicle.motors) else 0 for j in range(4)]
            n_esc = self.sent.get(name, 0) + 1
            return dict(temperature=[40 * h for h in has], voltage=[int(1600 * h) for h in has],
                        current=[int(400 * h) for h in has], totalcurrent=[0, 0, 0, 0], rpm=r4,
                        count=[(n_esc * h) & 0xFFFF for h in has])
        raise ValueError(f"the simulator does not send {name}")

    def _mag_body(self) -> np.ndarray:
        w, x, y, z = self.plant.q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        return R.T @ np.array([0.22, 0.0, 0.42])  # gauss, NED earth field

    def encode_now(self, name: str) -> bytes:
        return self.enc.encode(name, **self.fields(name))

    def _param_value(self, index: int) -> bytes:
        name = list(self.params)[index]
        return self.enc.encode("PARAM_VALUE", param_id=name, param_value=float(self.params[name]),
                               param_type=MAV_PARAM_TYPE_REAL32, param_count=len(self.params),
                               param_index=index)

    def _banner(self) -> list[bytes]:
        """ArduPilot's banner line that names the frame (STATUSTEXT INFO "Frame: QUAD/X")."""
        if self.frame_text is None:
            return []
        return [self.enc.encode("STATUSTEXT", severity=MAV_SEVERITY_INFO, text=self.frame_text, id=0,
                                chunk_seq=0)]

    def _ack(self, cmd: int, result: int, msg: Message) -> bytes:
        return self.enc.encode("COMMAND_ACK", command=cmd, result=result, progress=0, result_param2=0,
                               target_system=msg.sysid, target_component=msg.compid)

    # -------------------------------------------------------------- incoming
    def _for_me(self, f: dict) -> bool:
        ts, tc = f.get("target_system", 0), f.get("target_component", 0)
        return ts in (0, self.cfg.sysid) and tc in (0, self.cfg.compid)

    def handle(self, msg: Message) -> list[bytes]:
        """Answer one message from a ground station; returns packets to send."""
        if msg.sysid == self.cfg.sysid and msg.compid == self.cfg.compid:
            return []  # our own echo
        f = msg.fields
        name = msg.name
        if name == "STATUSTEXT":
            sev = int(f.get("severity", 6))
            label = MAV_SEVERITY_NAME.get(sev, str(sev))
            self.console(f"[t={self.plant.t:7.2f}s] STATUSTEXT from {msg.sysid}/{msg.compid} {label}: {f.get('text', '')}")
            return []
        if name == "PARAM_REQUEST_LIST":
            if not self._for_me(f):
                return []
            return self._banner() + [self._param_value(i) for i in range(len(self.params))]
        if name == "PARAM_REQUEST_READ":
            if not self._for_me(f):
                return []
            pid = f.get("param_id", "")
            if isinstance(pid, bytes):
                pid = pid.decode("utf-8", "replace")
            pid = pid.rstrip("\x00")
            names = list(self.params)
            idx = int(f.get("param_index", -1))
            if pid in self.params:
                return [self._param_value(names.index(pid))]
            if pid == "" and 0 <= idx < len(names):
                return [self._param_value(idx)]
            return []  # ArduPilot stays silent for an unknown parameter
        if name == "REQUEST_DATA_STREAM":
            if not self._for_me(f):
                return []
            sid, hz, on = int(f.get("req_stream_id", 0)), float(f.get("req_message_rate", 0)), int(f.get("start_stop", 0))
            groups = list(STREAMS) if sid == 0 else [sid]
            gyro = GYRO_MSGS[self.cfg.gyro_msg]
            for g in groups:
                for m in STREAMS.get(g, ()):
                    if g == 1 and m != gyro:
                        continue
                    self.set_rate(m, hz if on else 0.0)
            return []
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_me(f):
                return []
            return self._command(msg)
        return []  # heartbeats, FTP, PARAM_SET, mission traffic ...: ignored

    def _command(self, msg: Message) -> list[bytes]:
        f = msg.fields
        cmd = int(f.get("command", -1))
        p = [float(f.get(f"param{i}", 0.0)) for i in range(1, 5)]
        if msg.name == "COMMAND_INT":
            p += [float(f.get("x", 0)), float(f.get("y", 0))]
        else:
            p += [float(f.get("param5", 0.0)), float(f.get("param6", 0.0))]
        if cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            mname = MSG_NAMES.get(int(p[0]))
            if mname is None:
                return [self._ack(cmd, MAV_RESULT_DENIED, msg)]
            iv = p[1]
            if iv == 0:
                hz = DEFAULT_RATES_HZ[mname] or (DEFAULT_RATES_HZ["HIGHRES_IMU"] if mname in GYRO_MSGS.values() else 0)
            elif iv < 0:
                hz = 0.0
            else:
                hz = min(1e6 / iv, 1000.0)
            self.set_rate(mname, hz)
            return [self._ack(cmd, MAV_RESULT_ACCEPTED, msg)]
        if cmd == MAV_CMD_GET_MESSAGE_INTERVAL:
            mname = MSG_NAMES.get(int(p[0]))
            if mname is None:
                return [self._ack(cmd, MAV_RESULT_DENIED, msg)]
            hz = self.rates[mname]
            iv = int(round(1e6 / hz)) if hz > 0 else -1
            return [self._ack(cmd, MAV_RESULT_ACCEPTED, msg),
                    self.enc.encode("MESSAGE_INTERVAL", message_id=int(p[0]), interval_us=iv)]
        if cmd == MAV_CMD_REQUEST_MESSAGE:
            mname = MSG_NAMES.get(int(p[0]))
            if mname is None:
                return [self._ack(cmd, MAV_RESULT_DENIED, msg)]
            return [self._ack(cmd, MAV_RESULT_ACCEPTED, msg), self.encode_now(mname)]
        if cmd == MAV_CMD_INJECT_FAILURE:
            return [self._ack(cmd, self._inject(p), msg)]
        return [self._ack(cmd, MAV_RESULT_UNSUPPORTED, msg)]

    def _inject(self, p: list[float]) -> int:
        unit, ftype, inst, frac = int(p[0]), int(p[1]), int(p[2]), p[3]
        n = self.plant.vehicle.n_motors
        if unit != FAILURE_UNIT_SYSTEM_MOTOR or ftype not in (FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_SLOW):
            return MAV_RESULT_UNSUPPORTED
        if not 1 <= inst <= n or not (0.0 <= frac <= 1.0):
            return MAV_RESULT_DENIED
        t = self.plant.t
        if ftype == FAILURE_TYPE_OK:
            self.plant.set_fault(None)
            self.console(f"[t={t:7.2f}s] motor failure cleared (rotor {inst})")
        else:
            self.plant.set_fault(inst, frac, onset_s=t)
            self.console(f"[t={t:7.2f}s] injected: rotor {inst} keeps {frac:.2f} of its thrust")
        failed = ftype != FAILURE_TYPE_OK
        self.injected.append({"rotor": inst if failed else None, "f": frac if failed else None, "t_s": t})
        return MAV_RESULT_ACCEPTED


# ----------------------------------------------------------------------- runs
def run_to_tlog(plant: Plant, cfg: EmitterConfig, duration_s: float, path, epoch_s: float = TLOG_EPOCH_S) -> dict:
    """Fly ``duration_s`` faster than real time and write a .tlog at ``path``.

    Record times are ``epoch_s`` + simulated time (never the wall clock), so the
    same seeds give the same bytes.  Returns the truth dict with ``onset_s``
    relative to the first record, plus ``first_record_s`` and ``messages``.
    """
    em = Emitter(plant, cfg, console=lambda s: None)
    first = None
    with TlogWriter(path) as w:
        while True:
            t_next = em.next_time()
            if t_next > duration_s:
                break
            plant.advance_to(t_next)
            for pkt in em.due():
                if first is None:
                    first = plant.t
                w.write(epoch_s + plant.t, pkt)
        plant.advance_to(duration_s)
    truth = plant.truth()
    first = first or 0.0
    if truth["onset_s"] is not None:
        truth["onset_s"] = round(truth["onset_s"] - first, 6)
    truth["first_record_s"] = first
    # ESC telemetry is listed only when sent (it is off unless asked for)
    truth["messages"] = {k: v for k, v in em.sent.items() if v or k not in ESC_MSGS}
    return truth


def run_live(plant: Plant, cfg: EmitterConfig, link, duration_s: float | None = None,
             console: Callable[[str], None] = print, stop: Callable[[], bool] | None = None,
             max_step_s: float = 0.01, signing_key: bytes | None = None) -> Emitter:
    """Fly in real time on ``link`` (a :class:`mavfdi.mavlink.Link`), answering requests.

    Runs until ``duration_s`` of simulated time (None = forever) or ``stop()``
    returns true.  Returns the emitter (``sent``, ``injected`` counters).
    """
    em = Emitter(plant, cfg, console=console, signing_key=signing_key)
    t0 = time.monotonic() - plant.t
    while (duration_s is None or plant.t < duration_s) and not (stop and stop()):
        t_next = min(em.next_time(), plant.t + max_step_s)
        if duration_s is not None:
            t_next = min(t_next, duration_s)
        plant.advance_to(max(t_next, plant.t + plant.dt))
        for pkt in em.due():
            link.send_bytes(pkt)
        # answer the ground station until the wall clock reaches plant time
        while True:
            wait = t0 + plant.t - time.monotonic()
            msg = link.recv(max(wait, 0.0))
            if msg is not None:
                for pkt in em.handle(msg):
                    link.send_bytes(pkt)
            if wait <= 0 or msg is None:
                break
        lag = time.monotonic() - (t0 + plant.t)
        if lag > 1.0:  # too slow (debugger, overloaded host): do not try to catch up
            t0 += lag
    return em


def split_tlog(data: bytes) -> list[tuple[float, bytes]]:
    """Split .tlog bytes into (unix time s, packet bytes) records (MAVLink 1 or 2 packets).

    Stops at the first record that does not start with a MAVLink magic byte
    (:func:`mavfdi.mavlink.tlog_records`).
    """
    return [(r.t_us / 1e6, data[r.packet_start:r.end]) for r in tlog_records(data)]


def write_simulated_log(path, vehicle, sim_cfg, em_cfg: EmitterConfig | None = None, duration_s: float = 30.0,
                        force: bool = False, epoch_s: float = TLOG_EPOCH_S, vehicle_file: bool = True,
                        file_vehicle=None) -> dict:
    """Write ``X.tlog``, ``X.toml`` (the vehicle file, pinned format: ``file_vehicle``
    when given, e.g. a rough one, else the vehicle flown; not with ``vehicle_file``
    false) and ``X.truth.json``.

    The truth file is ``{"rotor": int|null, "f": float|null, "onset_s": float|null, ...}``
    with onset_s in seconds since the log's first record; with ``mismatch`` it
    also holds the plant's true values under ``"true"``.  Refuses to overwrite
    any of the three without ``force`` (:class:`~mavfdi.errors.OutputExists`).
    Returns the truth dict.  ``file_vehicle`` (a rough description of ``vehicle``)
    is written as X.toml instead of the vehicle flown; the truth then records the
    flown vehicle's coefficients under ``"true_vehicle"``.
    """
    from pathlib import Path

    from ..outputs import atomic_path

    tlog = Path(path)
    toml_p, truth_p = sidecar_paths(tlog, tlog.with_suffix("") if tlog.suffix == ".tlog" else tlog, vehicle_file, force)
    em_cfg = em_cfg or EmitterConfig(send_params_at_start=True, seed=sim_cfg.seed)
    plant = Plant(vehicle, sim_cfg)
    with atomic_path(tlog, force) as tmp:
        truth = run_to_tlog(plant, em_cfg, duration_s, tmp, epoch_s=epoch_s)
    truth.update(flight_facts(vehicle, sim_cfg, duration_s))
    truth.update({"gyro_msg": em_cfg.gyro_msg,
                  "rates_hz": {k: v for k, v in em_cfg.resolved_rates().items() if v > 0}})
    if sim_cfg.battery_sag:
        truth["battery_sag"] = sim_cfg.battery_sag
    if sim_cfg.battery_v_start:
        truth["battery_v"] = [sim_cfg.battery_v_start, sim_cfg.battery_v_end]
    if any(sim_cfg.cg_offset_m):
        truth["cg_offset_m"] = list(sim_cfg.cg_offset_m)
    return write_sidecars(truth, vehicle, file_vehicle, toml_p, truth_p, vehicle_file, force)
