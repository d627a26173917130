"""PX4 ULog (``.ulg``) decoder: the records mavfdi needs, as the columns of :class:`Decoded`.

pyulog (PX4's own parser) reads the file; this is its only user in mavfdi.  What is read:

* **Gyro**: ``vehicle_angular_velocity.xyz`` (rad/s, FRD, bias-corrected and filtered) or
  ``sensor_combined.gyro_rad``.  PX4's default logging profile often logs the first at
  50 Hz and the second at 200+ Hz; the detector differentiates the rates, so the faster
  topic is used when it is logged at least twice as fast, else ``vehicle_angular_velocity``.
* **Motor commands**, as outputs 1..16 in us (what SERVO_OUTPUT_RAW carries):

  - PX4 1.13+ (control allocation): ``actuator_motors``, each motor's normalised *thrust*
    0..1 before PX4 turns it into a signal through ``THR_MDL_FAC``, whatever drives the
    motor (PWM, DShot, UAVCAN, a simulator): read as outputs 1..n at 1000 + 1000 x us with
    a linear thrust map (the parameters for that are in ``params_override``, and the notes
    say so).  The PWM ``actuator_outputs`` (``PWM_MAIN_FUNCn`` / ``PWM_MAIN_MINn/MAXn`` /
    ``THR_MDL_FAC``) instead when they are logged clearly faster, or when the log has no
    ``actuator_motors``;
  - before it: ``actuator_outputs`` when its motor outputs carry PWM (800..2200 us), the
    instance whose motor outputs move most, in the legacy mixer's order (motor i on MAIN i)
    with ``PWM_MAIN_MIN/MAX`` or ``PWM_MIN/MAX``;
  - else an ``actuator_outputs`` instance of UAVCAN ESC commands (0..8191, older PX4):
    x = raw / 8191 on the same 1000..2000 us scale, with the log's ``THR_MDL_FAC``.
* **Armed**: ``vehicle_status.arming_state`` (2 armed; 3, "armed with error", in old PX4),
  else ``actuator_armed.armed``; as HEARTBEAT rows (base_mode armed or not).
* **Battery**: ``battery_status.voltage_v`` (instance 0).
* **Rotor speed**: ``esc_status.esc[i].esc_rpm`` (mechanical rpm: PX4's ESC drivers divide
  the electrical rpm by the pole pairs, ``MOT_POLE_COUNT``), ESC i = motor i+1 unless the
  report names its ``actuator_function`` (101.. = motor 1..), by output channel.  Not in
  HITL or SITL logs, where PX4's simulator interface makes the rpm up from the command.
* **Hover thrust**: the median of ``hover_thrust_estimate`` (PX4's in-flight estimate) where
  it is valid, over ``MPC_THR_HOVER`` (a setting, often left at its default 0.5).
* **Parameters**: the initial values (``ULog.initial_parameters``) at the log's start and
  later changes (``changed_parameters``) at their time.

Times are the vehicle's boot clock (``timestamp``, us); time 0 is the first gyro or
motor-command record.  A truncated or damaged file gives
what pyulog could read before the damage, and a note says so.
"""

from __future__ import annotations

import contextlib
import io
from collections import Counter
from pathlib import Path

import numpy as np

from ..errors import LogError
from ..px4_airframes import autostart_frame, is_vtol
from .decoded import TEXT_COLS, Decoded, to_table
from .enums import MAV_AUTOPILOT_PX4, MAV_MODE_FLAG_SAFETY_ARMED, MAV_TYPE_QUADROTOR
from .stream import PARAMS_KEPT

#: The first bytes of every ULog file ("ULog", 0x01 0x12 0x35).
ULOG_MAGIC = b"ULog\x01\x12\x35"
#: Topics read (pyulog parses only these).
TOPICS = ("vehicle_angular_velocity", "sensor_combined", "actuator_outputs", "actuator_motors",
          "vehicle_status", "actuator_armed", "battery_status", "esc_status", "vehicle_land_detected",
          "hover_thrust_estimate")
#: Gyro topics, in the order of preference at equal rates.
GYRO_TOPICS = ("vehicle_angular_velocity", "sensor_combined")
_GYRO_FIELDS = {"vehicle_angular_velocity": "xyz", "sensor_combined": "gyro_rad"}
#: PX4 arming_state values that mean armed (ARMED; ARMED_ERROR before PX4 1.14).
ARMED_STATES = (2, 3)
#: An output of PWM: its values, when set, lie in this range (us).
PWM_RANGE = (800.0, 2200.0)
#: Full scale of the UAVCAN ESC raw command (UAVCAN_EC_MAX's default).
UAVCAN_FULL_SCALE = 8191.0
#: Parameters PX4 has that the vehicle model reads, besides :data:`PARAMS_KEPT` (SYS_HITL: see
#: :func:`_simulated_esc`).
PX4_PARAMS = frozenset(["SYS_AUTOSTART", "MAV_TYPE", "PWM_MAIN_MIN", "PWM_MAIN_MAX", "MOT_POLE_COUNT", "SYS_HITL"])


def is_ulog(head: bytes) -> bool:
    """True when ``head`` (a file's first bytes) starts a ULog file."""
    return head[:7] == ULOG_MAGIC


#: The fields each topic must have to be used (a damaged format can lose any).
REQUIRED = {
    "vehicle_angular_velocity": ("timestamp", "xyz[0]", "xyz[1]", "xyz[2]"),
    "sensor_combined": ("timestamp", "gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"),
    "actuator_outputs": ("timestamp", "output[0]"), "actuator_motors": ("timestamp", "control[0]"),
    "vehicle_status": ("timestamp", "arming_state"), "actuator_armed": ("timestamp", "armed"),
    "battery_status": ("timestamp",), "esc_status": ("timestamp",), "vehicle_land_detected": ("timestamp",),
    "hover_thrust_estimate": ("timestamp", "hover_thrust"),
}


def _number(v) -> float | None:
    """A parameter value as a finite float, or None (a damaged one can be bytes or NaN)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _series(d, name: str, n: int | None = None) -> np.ndarray:
    """Field ``name`` of a pyulog data set; an array field ``name[i]`` as columns (n of them)."""
    if n is None:
        return np.asarray(d.data[name], dtype=float)
    cols = [d.data.get(f"{name}[{i}]") for i in range(n)]
    ln = len(d.data["timestamp"])
    return np.column_stack([np.asarray(c, float) if c is not None else np.full(ln, np.nan) for c in cols])


def _rate(t_us: np.ndarray) -> float:
    if len(t_us) < 3:
        return 0.0
    d = np.diff(t_us)
    d = d[d > 0]
    return float(1e6 / np.median(d)) if len(d) else 0.0


def _mapped_channels(params: dict) -> list[int]:
    """Output channels (1-based) of motors 1.. from PWM_MAIN_FUNCn (101.. = motor 1..), or []."""
    funcs = {int(k[len("PWM_MAIN_FUNC"):]): int(v) for k, v in params.items()
             if k.startswith("PWM_MAIN_FUNC") and k[len("PWM_MAIN_FUNC"):].isdigit()}
    return [ch for _, ch in sorted((f - 100, ch) for ch, f in funcs.items() if 101 <= f <= 112)]


def _motor_channels(params: dict) -> list[int]:
    """Output channels of motors 1..n: PWM_MAIN_FUNCn's, else motor i on output i, n from
    CA_ROTOR_COUNT or the SYS_AUTOSTART airframe (4 when neither says)."""
    mapped = _mapped_channels(params)
    if mapped:
        return mapped
    n = params.get("CA_ROTOR_COUNT")
    if n is not None and 1 <= int(n) <= 12:
        return list(range(1, int(n) + 1))
    frame = None if is_vtol(params) else autostart_frame(int(params.get("SYS_AUTOSTART", 0)))
    return list(range(1, (frame[2] if frame is not None else 4) + 1))


def _classify(out: np.ndarray, chans: list[int]) -> tuple[str | None, float]:
    """("pwm" | "uavcan" | None, how much the motor outputs move) of one actuator_outputs instance."""
    mc = out[:, [c - 1 for c in chans if c <= 16]]
    set_ = np.isfinite(mc) & (mc > 0)
    if not set_.any():
        return None, 0.0
    vals = mc[set_]
    on = set_.any(axis=0)
    move = float(np.nanmean(np.nanstd(np.where(set_, mc, np.nan)[:, on], axis=0)))
    if np.all((vals >= PWM_RANGE[0]) & (vals <= PWM_RANGE[1])):
        return "pwm", move
    if PWM_RANGE[1] < vals.max() <= UAVCAN_FULL_SCALE + 1:
        return "uavcan", move
    return None, move


def _vtol_lift_block(out: np.ndarray) -> list[int] | None:
    """A legacy standard VTOL's lift motors: the block of MAIN 1-4 or 5-8 whose four outputs
    all idle near 1000 us and move (servos rest near 1500 us), or None."""
    for block in ([1, 2, 3, 4], [5, 6, 7, 8]):
        mc = out[:, [c - 1 for c in block]]
        ok = np.isfinite(mc).all(axis=0) & (mc > 0).all(axis=0)
        if not ok.all():
            continue
        if np.all(np.percentile(mc, 5, axis=0) <= 1150.0) and np.all(np.std(mc, axis=0) > 5.0):
            return block
    return None


def _pwm_result(d, out):
    return np.asarray(d.data["timestamp"], np.int64), np.where(np.isfinite(out), out, 0.0), {}


def _from_motors(motors, notes: list[str]):
    ctl = _series(motors, "control", 12)
    used = np.isfinite(ctl).any(axis=0)
    if not used.any():
        return None
    k = int(np.max(np.nonzero(used)[0]) + 1)
    pwm = np.zeros((len(ctl), 16))
    pwm[:, :k] = 1000.0 + 1000.0 * np.clip(np.nan_to_num(ctl[:, :k], nan=0.0), 0.0, 1.0)
    override = {"THR_MDL_FAC": 0.0}
    for i in range(1, 17):
        override[f"PWM_MAIN_FUNC{i}"] = float(100 + i) if i <= k else 0.0
        override[f"PWM_MAIN_MIN{i}"], override[f"PWM_MAIN_MAX{i}"] = 1000.0, 2000.0
    notes.append(f"motor commands: actuator_motors (each motor's normalised thrust 0..1), read as outputs "
                 f"1..{k} at 1000 + 1000 x us with a linear thrust map (PX4 applies THR_MDL_FAC after it)")
    return np.asarray(motors.data["timestamp"], np.int64), pwm, override


def _choose_outputs(outputs: list, motors, params: dict, notes: list[str]):
    """(t_us (M,), pwm (M, 16) us, params_override) of the motor commands, or None."""
    modern = "CA_ROTOR_COUNT" in params
    mapped = bool(_mapped_channels(params))
    chans = _motor_channels(params)
    best: dict[str, tuple] = {}
    for d in outputs:
        out = _series(d, "output", 16)
        if len(out) == 0:
            continue
        kind, move = _classify(out, chans)
        if kind is not None and (kind not in best or move > best[kind][0]):
            best[kind] = (move, d, out)
    if not modern and "pwm" in best and "uavcan" in best and best["uavcan"][0] > best["pwm"][0]:
        del best["pwm"]     # the motors are the UAVCAN ESCs; the PWM outputs drive something else
    if modern and motors is not None:
        # PX4 1.13+: actuator_motors is each motor's command whatever drives it (PWM, DShot,
        # UAVCAN, a simulator); the PWM outputs only when they are logged clearly faster
        faster = "pwm" in best and mapped and \
            _rate(np.asarray(best["pwm"][1].data["timestamp"])) > 1.5 * _rate(np.asarray(motors.data["timestamp"]))
        if not faster:
            got = _from_motors(motors, notes)
            if got is not None:
                return got
    if "pwm" in best and (mapped or not modern):
        _, d, out = best["pwm"]
        if not modern and int(params.get("MAV_TYPE", 0)) == 22:     # legacy standard VTOL
            block = _vtol_lift_block(out)
            if block is not None and block != [1, 2, 3, 4]:
                notes.append(f"motor commands: standard VTOL: lift motors read on MAIN{block[0]}..{block[-1]} "
                             "(the outputs whose PWM idles near 1000 us and moves as motors do; the log has "
                             "no output map)")
                t, pwm, _ = _pwm_result(d, out)
                return t, pwm, {f"PWM_MAIN_FUNC{c}": float(101 + i) for i, c in enumerate(block)}
        return _pwm_result(d, out)
    if motors is not None:
        got = _from_motors(motors, notes)
        if got is not None:
            return got
    if "uavcan" in best and not modern:
        _, d, out = best["uavcan"]
        sel = [c - 1 for c in chans if c <= 16]
        pwm = np.zeros((len(out), 16))
        pwm[:, sel] = 1000.0 + 1000.0 * np.clip(np.nan_to_num(out[:, sel], nan=0.0) / UAVCAN_FULL_SCALE, 0.0, 1.0)
        override = {f"PWM_MAIN_{w}{c}": v for c in range(1, 17) for w, v in (("MIN", 1000.0), ("MAX", 2000.0))}
        notes.append(f"motor commands: actuator_outputs instance {d.multi_id} carries UAVCAN ESC commands "
                     f"(0..{UAVCAN_FULL_SCALE:g}), read as 1000..2000 us")
        return np.asarray(d.data["timestamp"], np.int64), pwm, override
    if "pwm" in best:      # a modern vehicle without a motor map and no actuator_motors
        _, d, out = best["pwm"]
        notes.append("motor commands: no PWM_MAIN_FUNCn motor map and no actuator_motors; motor i on output i")
        return _pwm_result(d, out)
    return None


def _simulated_esc(params: dict, info: dict) -> str | None:
    """Why this log's esc_status is no measurement (None when it may be one): in HITL
    (``SYS_HITL``) and in SITL PX4's simulator interface writes esc_status itself, with an
    rpm proportional to the command (a fixed 6000 rpm at full command), not a rotor's speed."""
    if int(params.get("SYS_HITL", 0)) in (1, 2):
        return f"hardware-in-the-loop (SYS_HITL={int(params['SYS_HITL'])})"
    hw = str(info.get("ver_hw", ""))
    if "SITL" in hw.upper():
        return f"a software-in-the-loop simulation (ver_hw {hw})"
    return None


def _esc_rows(d, chan_of_motor: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(t_us (K,), rpm (K, 16) by output channel, NaN = not reported) from esc_status."""
    t = np.asarray(d.data["timestamp"], np.int64)
    rpm = np.full((len(t), 16), np.nan)
    count = np.asarray(d.data.get("esc_count", np.full(len(t), 8)), int)
    for i in range(8):
        r = d.data.get(f"esc[{i}].esc_rpm")
        if r is None:
            continue
        fn = d.data.get(f"esc[{i}].actuator_function")
        if fn is not None and len(fn) and 101 <= int(np.median(fn)) <= 112:
            motor = int(np.median(fn)) - 100
        else:
            motor = i + 1
        ch = chan_of_motor.get(motor)
        if ch is None or not 1 <= ch <= 16:
            continue
        v = np.asarray(r, float)
        rpm[:, ch - 1] = np.where(i < count, np.abs(v), np.nan)
    return t, rpm


_SYNC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
_DEFINITION_TYPES = frozenset(b"FIMPQB")
_DATA_TYPES = frozenset(b"ARDLCSOIMPQ")


_TYPE_SIZES = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4,
               "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}


def _format_size(name: str, formats: dict[str, str], depth: int = 0, trim: bool = False) -> int | None:
    """Bytes of one record of format ``name`` (fields "type[N] name;..."), or None if unknown;
    ``trim``: without the trailing padding field, which the logger does not write."""
    fields = formats.get(name)
    if fields is None or depth > 8:
        return None
    parts = [f.strip() for f in fields.split(";") if f.strip()]
    if trim and parts and parts[-1].split(" ")[-1].startswith("_padding"):
        parts = parts[:-1]
    total = 0
    for f in parts:
        typ = f.split(" ")[0]
        n = 1
        if "[" in typ:
            typ, _, rest = typ.partition("[")
            try:
                n = int(rest.rstrip("]"))
            except ValueError:
                return None
        size = _TYPE_SIZES.get(typ)
        if size is None:
            size = _format_size(typ, formats, depth + 1)
            if size is None:
                return None
        total += n * size
    return total


def _plausible(data: bytes, i: int, in_data: bool, sizes: dict[int, tuple[int, int]]) -> tuple[int, int] | None:
    """(size, type) of a well-formed message header at ``i``, or None.  ``sizes``: the payload
    size range of each announced topic's data messages (msg_id -> (without, with the trailing
    padding), bytes)."""
    if i + 3 > len(data):
        return None
    size, typ = data[i] | data[i + 1] << 8, data[i + 2]
    end = i + 3 + size
    if end > len(data) or typ not in (_DATA_TYPES if in_data else _DEFINITION_TYPES | frozenset(b"ALC")):
        return None
    body = data[i + 3:end]
    if typ == ord("D"):
        if size < 10:
            return None
        lo_hi = sizes.get(body[0] | body[1] << 8)
        if lo_hi is None or not lo_hi[0] <= size <= lo_hi[1]:
            return None
    elif typ == ord("A"):
        if size < 4 or not body[3:].isascii():
            return None
    elif typ in (ord("I"), ord("P"), ord("Q"), ord("M")):
        off = 1 if typ in (ord("Q"), ord("M")) else 0
        if size < off + 1 or body[off] == 0 or body[off] > size - off - 1:
            return None
    elif typ == ord("F"):
        if b":" not in body or not body.isascii():
            return None
    elif typ in (ord("L"), ord("C")):      # log level '0'..'7', a short text
        if not 10 <= size <= 600 or body[0] not in b"01234567":
            return None
    elif typ == ord("S"):
        if body != _SYNC:
            return None
    elif typ in (ord("O"), ord("R")):
        if size != (2 if typ == ord("O") else 3):
            return None
    return size, typ


def sanitize(raw: bytes) -> tuple[bytes, int, int]:
    """The file with only well-formed messages, in their order: ``(data, bytes skipped,
    damaged places)``.  pyulog recovers from some damage on its own but loops forever on
    other damage (a message cut in the definitions section), so it reads this instead.
    A run of bad bytes is skipped up to the next place where two well-formed messages
    follow each other (a data message only of a topic already announced, and of its
    format's size)."""
    out = bytearray(raw[:16])
    i, n = 16, len(raw)
    in_data = False
    formats: dict[str, str] = {}
    sizes: dict[int, tuple[int, int]] = {}     # msg_id -> a data message's size range (2 + the format's)
    skipped = places = 0
    while i < n:
        got = _plausible(raw, i, in_data, sizes)
        if got is None:
            j = i + 1
            while j < n:
                g = _plausible(raw, j, in_data, sizes)
                if g is not None:
                    k = j + 3 + g[0]
                    if k >= n or _plausible(raw, k, in_data or g[1] in b"ALC", sizes) is not None:
                        break
                j += 1
            if n - i > 3 or j < n:      # a few bytes cut off at the end are no damage worth naming
                places += 1
            skipped += j - i
            i = j
            continue
        size, typ = got
        end = i + 3 + size
        msg = bytearray(raw[i:end])
        if typ in b"ALC":
            in_data = True
        if typ == ord("F"):
            name, _, fields = bytes(msg[3:]).decode("ascii").partition(":")
            formats[name] = fields
        elif typ == ord("A"):
            name = bytes(msg[6:]).decode("ascii")
            full, trimmed = _format_size(name, formats), _format_size(name, formats, trim=True)
            if full is not None and trimmed is not None:
                sizes[msg[4] | msg[5] << 8] = (trimmed + 2, full + 2)
        elif typ == ord("B") and size >= 40:   # no appended sections: their offsets point into the raw file
            msg[3 + 8] &= 0xFE
            msg[3 + 16:3 + 40] = bytes(24)
        out += msg
        i = end
    return bytes(out), skipped, places


def decode_ulog(path: Path, progress=None) -> Decoded:
    """The wanted records of a ULog file (see the module docstring)."""
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover - a dependency of the package
        raise LogError(f"{path}: reading .ulg needs pyulog (pip install pyulog)") from None
    if progress is not None:
        progress(0.05)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    clean, n_skipped, n_places = sanitize(raw)
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):     # pyulog prints its warnings
            u = ULog(io.BytesIO(clean), list(TOPICS), True)
    except Exception as exc:  # noqa: BLE001 - pyulog raises plain Exceptions on bad files
        if type(exc).__name__ == "ULogIncompatibleFlagException":
            raise LogError(f"{path}: a ULog format this reader does not know (its header sets an "
                           "incompatible-format flag)") from None
        raise LogError(f"{path}: not a readable ULog ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    if progress is not None:
        progress(0.6)
    dec = Decoded()
    if n_places:
        dec.notes.append(f"the file is damaged in {n_places} place(s): {n_skipped} bytes skipped, "
                         "the messages around them read")
        dec.skipped["ulog_damaged_bytes"] += n_skipped
    dec.single_key = (0, 0)
    dec.servo_wraps = False
    dec.time_source = "ULog timestamp (vehicle boot clock, us)"
    warned = sorted({ln.strip() for ln in said.getvalue().splitlines() if ln.strip()})
    if warned:
        dec.notes.append("pyulog: " + "; ".join(warned[:3]) + (f" (+{len(warned) - 3} more)" if len(warned) > 3 else ""))
    if getattr(u, "file_corruption", False):
        dec.notes.append("pyulog found damaged data messages and skipped them")
        dec.skipped["ulog_corrupt_data"] += 1
    params = {}
    for k, v in u.initial_parameters.items():
        f = _number(v)
        if f is None:
            dec.skipped["ulog_bad_parameter"] += 1
        else:
            params[k] = f
    by: dict[str, list] = {}
    for d in u.data_list:
        missing = [f for f in REQUIRED.get(d.name, ()) if f not in d.data]
        if missing:
            dec.notes.append(f"{d.name}: no field {missing[0]} (a damaged format?); topic not used")
            dec.skipped[f"ulog_unusable_{d.name}"] += len(next(iter(d.data.values()), ()))
            continue
        by.setdefault(d.name, []).append(d)
    for ds in by.values():
        ds.sort(key=lambda d: d.multi_id)
    counts = Counter()
    for name, ds in by.items():
        for d in ds:
            counts[name if d.multi_id == 0 else f"{name}[{d.multi_id}]"] += len(d.data["timestamp"])
    dec.counts = dict(counts)


    # ----------------------------------------------------------- gyro
    gyro: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in GYRO_TOPICS:
        if name in by:
            d = by[name][0]
            gyro[name] = (np.asarray(d.data["timestamp"], np.int64), _series(d, _GYRO_FIELDS[name], 3))
    rates = {k: _rate(v[0]) for k, v in gyro.items()}
    order = [k for k in GYRO_TOPICS if k in gyro]
    if len(order) == 2 and rates[order[1]] >= 2.0 * rates[order[0]]:
        order.reverse()
        dec.notes.append(f"gyro: sensor_combined ({rates['sensor_combined']:.0f} Hz) rather than "
                         f"vehicle_angular_velocity ({rates['vehicle_angular_velocity']:.0f} Hz): logged faster")
    dec.gyro_priority = tuple(order) or GYRO_TOPICS

    # --------------------------------------------------------- outputs
    params_override: dict[str, float] = {}
    servo = _choose_outputs(by.get("actuator_outputs", []), (by.get("actuator_motors") or [None])[0], params,
                            dec.notes)
    if servo is not None:
        s_t, s_pwm, params_override = servo
    else:
        s_t, s_pwm = np.zeros(0, np.int64), np.zeros((0, 16))
    if "hover_thrust_estimate" in by:
        d = by["hover_thrust_estimate"][0]
        h = np.asarray(d.data["hover_thrust"], float)
        ok = (np.asarray(d.data["valid"], int) != 0 if "valid" in d.data else np.ones(len(h), bool)) & \
            np.isfinite(h) & (h > 0.05) & (h < 0.95)
        if ok.sum() >= 10:
            est = float(np.median(h[ok]))
            dec.notes.append(f"hover: hover_thrust_estimate {est:.3f} (median of {int(ok.sum())} valid "
                             f"estimates) rather than MPC_THR_HOVER={params.get('MPC_THR_HOVER', float('nan')):g}")
            params_override["MPC_THR_HOVER"] = est
    eff = {**params, **params_override}
    chan_of_motor = dict(enumerate(_motor_channels(eff), 1))

    # ------------------------------------------------ armed, battery, ESC
    if "vehicle_status" in by:
        d = by["vehicle_status"][0]
        a_t = np.asarray(d.data["timestamp"], np.int64)
        armed = np.isin(np.asarray(d.data["arming_state"], int), ARMED_STATES)
    elif "actuator_armed" in by:
        d = by["actuator_armed"][0]
        a_t = np.asarray(d.data["timestamp"], np.int64)
        armed = np.asarray(d.data["armed"], int) != 0
    else:
        a_t, armed = np.zeros(0, np.int64), np.zeros(0, bool)
        dec.notes.append("no vehicle_status / actuator_armed: the armed state is judged from the motor commands")
    b_t, b_v = np.zeros(0, np.int64), np.zeros(0)
    if "battery_status" in by:
        d = by["battery_status"][0]
        b_t = np.asarray(d.data["timestamp"], np.int64)
        b_v = _series(d, "voltage_v") if "voltage_v" in d.data else np.full(len(b_t), np.nan)
    esc_t, esc_rpm = np.zeros(0, np.int64), np.zeros((0, 16))
    if "esc_status" in by:
        fake = _simulated_esc(params, u.msg_info_dict)
        if fake:
            dec.notes.append(f"esc_status ignored: {fake}, whose ESC rpm PX4 makes up from the command")
        else:
            esc_t, esc_rpm = _esc_rows(by["esc_status"][0], chan_of_motor)

    # ------------------------------------------------------ parameters
    keep = PARAMS_KEPT | PX4_PARAMS
    p_rows_t: list[int] = []
    p_rows: list[tuple[str, float]] = []
    for k, v in sorted(eff.items()):
        if k in keep:
            p_rows_t.append(-1)
            p_rows.append((k, float(v)))
    for ts, k, v in getattr(u, "changed_parameters", []):
        v = _number(v)
        if k in keep and k not in params_override and v is not None:
            p_rows_t.append(int(ts))
            p_rows.append((k, float(v)))

    # ------------------------------------------------ one time line
    # time 0 is the flight data's first record (gyro or motor commands): a PX4 log starts in
    # standby, with only status topics, before the vehicle arms
    firsts = [a[0] for a in [v[0] for v in gyro.values()] + [s_t] if len(a)]
    t0_us = int(min(firsts)) if firsts else 0
    p_t = np.array([t0_us if x < 0 else max(x, t0_us) for x in p_rows_t], np.int64)
    g_items = [(k, gyro[k]) for k in order]
    parts = [v[0] for _, v in g_items] + [s_t, a_t, b_t, p_t, esc_t]
    allt = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    rank = np.empty(len(allt), np.int64)
    rank[np.argsort(allt, kind="stable")] = np.arange(len(allt))
    ofs = np.split(rank, np.cumsum([len(x) for x in parts])[:-1])

    dec.t0 = t0_us / 1e6
    for i, (name, (gt, gv)) in enumerate(g_items):
        fin = np.isfinite(gv).all(axis=1)
        dec.gyro[name] = {"ofs": ofs[i][fin], "hdr": gt[fin] / 1e6, "sysid": np.zeros(int(fin.sum()), np.int64),
                          "compid": np.zeros(int(fin.sum()), np.int64), "boot": gt[fin],
                          "x": gv[fin, 0], "y": gv[fin, 1], "z": gv[fin, 2]}
        if (~fin).any():
            dec.skipped[f"non_finite_{name}"] += int((~fin).sum())
    k = len(g_items)
    z = np.zeros(len(s_t), np.int64)
    dec.servo = {"ofs": ofs[k], "hdr": s_t / 1e6, "sysid": z, "compid": z, "raw": s_t,
                 "pwm": np.rint(s_pwm).astype(np.int64).reshape(-1, 16)}
    za = np.zeros(len(a_t), np.int64)
    base = np.where(armed, MAV_MODE_FLAG_SAFETY_ARMED, 0).astype(np.int64)
    dec.heartbeat = {"ofs": ofs[k + 1], "hdr": a_t / 1e6, "sysid": za, "compid": za,
                     "type": np.full(len(a_t), int(params.get("MAV_TYPE", MAV_TYPE_QUADROTOR)), np.int64),
                     "autopilot": np.full(len(a_t), MAV_AUTOPILOT_PX4, np.int64), "base_mode": base}
    zb = np.zeros(len(b_t), np.int64)
    dec.battery = {"ofs": ofs[k + 2], "hdr": b_t / 1e6, "sysid": zb, "compid": zb, "volts": b_v}
    zp = np.zeros(len(p_t), np.int64)
    dec.param = {"ofs": ofs[k + 3], "hdr": p_t / 1e6, "sysid": zp, "compid": zp,
                 "name": [r[0] for r in p_rows], "value": np.array([r[1] for r in p_rows], float)}
    dec.text = to_table([], *TEXT_COLS)
    ze = np.zeros(len(esc_t), np.int64)
    dec.esc = {"ofs": ofs[k + 4], "hdr": esc_t / 1e6, "sysid": ze, "compid": ze, "first": ze,
               "rpm": esc_rpm.reshape(-1, 16)}
    if progress is not None:
        progress(0.9)
    return dec


__all__ = ["ULOG_MAGIC", "decode_ulog", "is_ulog"]
