"""A simulated flight as an ArduPilot dataflash ``.bin`` log.

The records are ArduPilot's own (the reader, :mod:`mavfdi.mavlink.dataflash`,
reads them with pymavlink's DFReader, as it reads a real log):

* ``FMT`` for each record type, first;
* ``PARM`` (TimeUS, Name, Value) for every parameter at boot, as ArduPilot writes
  its parameters when a log starts: the frame (FRAME_CLASS, FRAME_TYPE), the
  motor outputs (SERVOn_FUNCTION), the ESC map (MOT_*) and MOT_THST_HOVER
  (:func:`mavfdi.vehicle_params.params_for_vehicle`);
* ``MSG`` "Frame: HEXA/X", as ArduPilot logs its banner;
* ``IMU`` (TimeUS, I, GyrX, GyrY, GyrZ; instance 0) and ``RCOU`` (TimeUS, C1..C14)
  at the flight's sample times;
* ``PARM`` again at a parameter set in flight: an output removal (the plant's
  ``output_removed`` fault) is ``SERVOn_FUNCTION`` = 1 at its onset, and any
  other ``events`` given;
* with a battery model (``SimConfig.battery_v_start``), ``BAT`` (TimeUS, Inst,
  Volt in V) at 10 Hz, or ArduCopter 3.x's ``CURR`` (Volt in centivolts) with
  ``battery_record="CURR"``;
* with ESC telemetry (``SimResult.esc_t``), ``ESC`` (TimeUS, Instance, RPM, RawRPM, Volt,
  Curr, Temp, CTot, MotTemp, Err; ArduPilot 4.x's layout, RPM a float in mechanical
  rpm) for each motor's ESC, Instance = its output channel - 1, at the telemetry times.

Time is the boot clock: TimeUS = (simulated time + ``boot0_s``) in us; the log starts
with the flight (its first records, PARM and MSG, at simulated time 0), so a time
from the log's first record is the simulated time, as in a simulated ``.tlog``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..vehicle import Vehicle
from .emitter import frame_text, vehicle_params
from .plant import SimResult
from .sidecars import flight_facts, sidecar_paths, write_sidecars

_CH = {"Q": "Q", "f": "f", "H": "H", "h": "h", "N": "16s", "B": "B", "n": "4s", "Z": "64s", "c": "h"}
#: RCOU carries outputs 1..14 (ArduPilot 4.x; 15..18 go to RCO2).
N_RCOU = 14
_RCOU_FMT = "Q" + "H" * N_RCOU
_HEAD = b"\xa3\x95"
#: record type ids
FMT, PARM, IMU, RCOU, MSG, BAT, ESC = 128, 129, 130, 131, 132, 133, 134
#: ArduPilot 4.x's ESC record (AP_ESC_Telem's log_Esc)
ESC_FMT, ESC_COLS = "QBffffcfcf", "TimeUS,Instance,RPM,RawRPM,Volt,Curr,Temp,CTot,MotTemp,Err"
#: Battery record formats: ArduPilot 4.x BAT (Volt float, V) or ArduCopter 3.x CURR
#: (Volt int16, centivolts).
BATTERY_RECORDS = {"BAT": ("QBf", "TimeUS,Inst,Volt"), "CURR": ("Qhh", "TimeUS,Throttle,Volt")}
#: boot time of simulated t = 0, s (a log starts some seconds after boot)
BOOT0_S = 5.0


def _fmt(typ: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(_CH[c] for c in fmt))
    return _HEAD + bytes([FMT]) + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(),
                                              cols.encode())


def _parm(us: int, name: str, value: float) -> bytes:
    return _HEAD + bytes([PARM]) + struct.pack("<Q16sf", us, name.encode()[:16], float(value))


def _msg(us: int, text: str) -> bytes:
    return _HEAD + bytes([MSG]) + struct.pack("<Q64s", us, text.encode()[:64])


def dataflash_bytes(res: SimResult, params: dict[str, float], events=(), texts=(),
                    boot0_s: float = BOOT0_S, battery_record: str = "BAT") -> bytes:
    """``res`` as dataflash bytes: ``params`` (name -> value) and ``texts`` (MSG) as the log
    starts, at the flight's start (simulated time 0, boot ``boot0_s``; 1 ms at the least),
    then IMU / RCOU at their times, ``events`` ((t_s simulated, name, value))
    as PARM records at theirs and the battery voltage (when ``res`` has one) as
    ``battery_record`` records (:data:`BATTERY_RECORDS`)."""
    has_batt = res.battery_t is not None
    if battery_record not in BATTERY_RECORDS:
        raise ValueError(f"battery record must be one of {', '.join(BATTERY_RECORDS)}, got {battery_record!r}")
    out = bytearray()
    out += _fmt(FMT, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += _fmt(PARM, "PARM", "QNf", "TimeUS,Name,Value")
    out += _fmt(IMU, "IMU", "QBfff", "TimeUS,I,GyrX,GyrY,GyrZ")
    out += _fmt(RCOU, "RCOU", _RCOU_FMT, "TimeUS," + ",".join(f"C{i + 1}" for i in range(N_RCOU)))
    out += _fmt(MSG, "MSG", "QZ", "TimeUS,Message")
    if has_batt:
        out += _fmt(BAT, battery_record, *BATTERY_RECORDS[battery_record])
    # the log starts with the flight: its first record is simulated time 0, as a .tlog's is, so
    # a time in the flight (--fault M:F@T) is the same time from the log's start in both
    start_us = max(1000, int(round(boot0_s * 1e6)))
    has_esc = res.esc_t is not None
    if has_esc:
        out += _fmt(ESC, "ESC", ESC_FMT, ESC_COLS)
    for k, v in params.items():
        out += _parm(start_us, k, v)
    for text in texts:
        out += _msg(start_us, text)
    events = list(events)
    order = sorted([(t, 0, i) for i, t in enumerate(res.gyro_t.tolist())]
                   + [(t, 1, i) for i, t in enumerate(res.servo_t.tolist())]
                   + [(t, 2, i) for i, (t, _, _) in enumerate(events)]
                   + ([(t, 3, i) for i, t in enumerate(res.battery_t.tolist())] if has_batt else [])
                   + ([(t, 4, i) for i, t in enumerate(res.esc_t.tolist())] if has_esc else []))
    esc = struct.Struct("<QBffffhfhf")
    esc_ch = [m.servo - 1 for m in res.vehicle.motors] if has_esc else []
    gyro = np.asarray(res.gyro, dtype=float)
    servo = np.asarray(res.servo)[:, :N_RCOU].astype(np.int64)
    imu = struct.Struct("<QBfff")
    rcou = struct.Struct("<" + _RCOU_FMT)
    for t, kind, i in order:
        us = int(round((t + boot0_s) * 1e6))
        if kind == 0:
            out += _HEAD + bytes([IMU]) + imu.pack(us, 0, *gyro[i])
        elif kind == 1:
            out += _HEAD + bytes([RCOU]) + rcou.pack(us, *servo[i].tolist())
        elif kind == 2:
            _, name, value = events[i]
            out += _parm(us, name, value)
        elif kind == 4:
            for ch in esc_ch:
                rpm = float(res.esc_rpm[i, ch])
                out += _HEAD + bytes([ESC]) + esc.pack(us, ch, rpm, rpm, 16.0, 4.0, 4000, 0.0, 4000, 0.0)
        else:
            volts = float(res.battery_volts[i])
            if battery_record == "BAT":
                out += _HEAD + bytes([BAT]) + struct.pack("<QBf", us, 0, volts)
            else:
                out += _HEAD + bytes([BAT]) + struct.pack("<Qhh", us, 0, int(round(volts * 100.0)))
    return bytes(out)


def flight_events(vehicle: Vehicle, truth: dict) -> list[tuple[float, str, float]]:
    """The parameter sets a flight's truth implies: ``SERVOn_FUNCTION`` = 1 at an output removal."""
    if truth.get("kind") == "output_removed" and truth.get("rotor"):
        ch = vehicle.motors[int(truth["rotor"]) - 1].servo
        return [(float(truth["onset_s"]), f"SERVO{ch}_FUNCTION", 1.0)]
    return []


def write_bin(path: str | Path, res: SimResult, params: dict[str, float] | None = None, events=None,
              texts=None, boot0_s: float = BOOT0_S, battery_record: str = "BAT") -> Path:
    """Write ``res`` as a dataflash log at ``path``: by default with the flown vehicle's
    parameters and "Frame:" text, and the PARM of an output removal.  Returns the path."""
    params = vehicle_params(res.vehicle) if params is None else params
    texts = [t for t in [frame_text(params)] if t] if texts is None else texts
    events = flight_events(res.vehicle, res.truth) if events is None else events
    p = Path(path)
    p.write_bytes(dataflash_bytes(res, params, events, texts, boot0_s, battery_record))
    return p


def write_simulated_bin(path, vehicle: Vehicle, sim_cfg, duration_s: float = 30.0, gyro_hz: float = 200.0,
                        servo_hz: float = 50.0, jitter_s: float = 0.0, loss: float = 0.0, force: bool = False,
                        vehicle_file: bool = True, boot0_s: float = BOOT0_S, file_vehicle=None,
                        esc_hz: float = 0.0) -> dict:
    """Fly ``vehicle`` and write ``X.bin`` (a dataflash log, as :func:`write_bin`), ``X.toml``
    (the vehicle file: ``file_vehicle`` when given, e.g. a rough one, else the vehicle
    flown; not when ``vehicle_file`` is false) and ``X.truth.json`` (onset in
    seconds since the log's first record, as ``read_log`` counts them).  Refuses to
    overwrite any of them without ``force``.  Returns the truth dict."""
    from ..outputs import atomic_path
    from .plant import simulate_flight

    p = Path(path)
    toml_p, truth_p = sidecar_paths(p, p.with_suffix(""), vehicle_file, force)
    res = simulate_flight(vehicle, sim_cfg, duration_s, gyro_hz, servo_hz, jitter_s, loss, esc_rate_hz=esc_hz)
    params = vehicle_params(vehicle)
    with atomic_path(p, force) as tmp:
        write_bin(tmp, res, params, boot0_s=boot0_s)
    truth = dict(res.truth)
    first = max(0.001, boot0_s)  # the log's first record: the parameters, at the flight's start
    if truth.get("onset_s") is not None:
        truth["onset_s"] = round(truth["onset_s"] + boot0_s - first, 6)
    n_gyro, n_servo = len(res.gyro_t), len(res.servo_t)
    truth.update(flight_facts(vehicle, sim_cfg, duration_s))
    truth.update({"rates_hz": {"IMU": gyro_hz, "RCOU": servo_hz},
                  "messages": {"PARM": len(params), "MSG": 1 if frame_text(params) else 0, "IMU": n_gyro,
                               "RCOU": n_servo}})
    if res.esc_t is not None:
        truth["rates_hz"]["ESC"] = esc_hz
        truth["messages"]["ESC"] = len(res.esc_t) * vehicle.n_motors
    if res.battery_t is not None:
        truth["battery_v"] = [sim_cfg.battery_v_start, sim_cfg.battery_v_end]
        truth["messages"]["BAT"] = len(res.battery_t)
    return write_sidecars(truth, vehicle, file_vehicle, toml_p, truth_p, vehicle_file, force)


__all__ = ["BOOT0_S", "dataflash_bytes", "flight_events", "write_bin", "write_simulated_bin"]
