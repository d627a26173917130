"""A vehicle from its autopilot's parameters (ArduPilot, PX4), and the parameters of a vehicle.

Pure functions on a ``{name: value}`` mapping: no pymavlink.  The readers
collect PARAM_VALUE / PARM records and STATUSTEXT / MSG texts; a reader can ask
:func:`is_vehicle_param` which parameters to keep.

What the parameters say (ArduPilot):

* ``FRAME_CLASS`` / ``FRAME_TYPE`` (3.5 and later), or the 3.x ``FRAME`` with
  the class from the "Frame: HEXA" / "Frame: HEXA/X" message: geometry, spin and
  motor numbering (the presets of :data:`mavfdi.vehicle.ARDUPILOT_FRAMES`).
* ``SERVOn_FUNCTION``: output n drives motor k when the value is 33..40 (motors
  1-8) or 82..85 (motors 9-12).  A motor with no output takes output k if that is
  unassigned, as ArduPilot does; several outputs for one motor: the lowest.
* ``MOT_PWM_MIN/MAX`` (0 = ``RC3_MIN/MAX``; absent, as before ArduCopter 3.5:
  ``RC3_MIN/MAX``), ``MOT_SPIN_MIN/MAX``,
  ``MOT_THST_EXPO``, ``MOT_BAT_VOLT_MAX/MIN``: the ESC map.
* ``MOT_THST_HOVER``: the hover thrust (``Vehicle.hover_thrust``), which sets
  :meth:`~mavfdi.vehicle.Vehicle.hover_omega2` when the mass is unknown.

PX4 (when ``CA_ROTOR_COUNT`` is present): ``CA_ROTORi_PX/PY`` (m, FRD) and the
sign of ``CA_ROTORi_KM`` (positive = CCW) for rotor i = motor i+1,
``PWM_MAIN_FUNCn`` (101..112 = motors 1-12), ``PWM_MAIN_MINn/MAXn`` of the motor
outputs and ``THR_MDL_FAC`` (thrust = (1-f) s + f s^2, s the output between MIN
and MAX: the ESC map with spin 0..1), ``MPC_THR_HOVER``.  ``|KM|`` is kQ/kT.  PX4
normalises its effectiveness matrix, so the positions give the layout and the arm length
stays the vehicle's.  Before control allocation (no ``CA_ROTOR_COUNT``): the airframe
range of ``SYS_AUTOSTART`` (:data:`mavfdi.px4_airframes.PX4_AUTOSTART_FRAMES`; a standard VTOL, ``MAV_TYPE`` 22,
as a quad X of lift motors), motor i on MAIN i, ``PWM_MAIN_MIN/MAX`` or ``PWM_MIN/MAX``.

Which source wins, item by item (each decision is one line in the notes):

* frame (geometry, spin, numbering): the vehicle file when it gives one, else
  the parameters, else the default vehicle's.  A file that disagrees with the
  log's frame is kept and the conflict is noted.
* output map: the file's servo channels when it gives them; else the
  parameters' (through the geometry when the file numbers the log's frame
  differently); else motor i on output i.
* ESC map: the parameters (they are what the autopilot turns thrust into PWM
  with; the same precedence as the readers' MOT_* overrides), else the file's.
* mass: the file's, never assumed.  Hover thrust: the parameters'.
* inertia, kT, kQ, omega_max, motor lag: the file's.  No parameter gives them
  (except PX4's KM, used for kQ when the file has none); without a file they are
  the default vehicle's, and the notes say so.

``Vehicle.source`` of the result is "log parameters" when the parameters gave
the frame, else the base vehicle's source ("file" or "default").
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from typing import Iterable, Mapping

from .px4_airframes import MAV_TYPE_STANDARD_VTOL, autostart_frame, is_vtol
from .vehicle import (
    ARDUPILOT_FRAMES, PRESET_FRAMES, PRESETS, EscMap, Motor, Vehicle,
    ardupilot_frame_label, ardupilot_preset, load_vehicle, match_layout, preset_motors,
)

#: ArduPilot SERVOn_FUNCTION value -> motor number (SRV_Channel k_motor1..8, 9..12).
AP_MOTOR_FUNCTIONS: dict[int, int] = {**{33 + i: 1 + i for i in range(8)}, **{82 + i: 9 + i for i in range(4)}}
#: PX4 PWM_MAIN_FUNCn value -> motor number (output_functions.yaml: Motor 1..12 = 101..112).
PX4_MOTOR_FUNCTIONS: dict[int, int] = {101 + i: 1 + i for i in range(12)}
N_OUTPUTS = 16  # SERVO_OUTPUT_RAW port 0 carries outputs 1..16

#: ArduPilot's "Frame:" class and type strings (3.5+: "QUAD"; 4.x: "QUAD/X").
_MSG_CLASSES = {"QUAD": 1, "HEXA": 2, "OCTA": 3, "OCTAQUAD": 4, "OCTA_QUAD": 4, "Y6": 5, "HELI": 6, "TRI": 7,
                "SINGLE": 8, "COAX": 9, "TAILSITTER": 10, "HELI_DUAL": 11, "DODECAHEXA": 12, "DODECA_HEXA": 12,
                "HELI_QUAD": 13, "DECA": 14}
_MSG_TYPES = {"PLUS": 0, "X": 1, "V": 2, "H": 3, "VTAIL": 4, "V_TAIL": 4, "ATAIL": 5, "A_TAIL": 5,
              "PLUSREV": 6, "Y6B": 10, "Y6F": 11, "BF_X": 12, "DJI_X": 13, "CW_X": 14, "I": 15,
              "NYT_PLUS": 16, "NYT_X": 17, "X_REV": 18, "BF_X_REV": 18, "Y4": 19, "DEFAULT": 0, "X/CW_X": 1}
_FRAME_MSG = re.compile(r"\bFrame:\s*([A-Za-z0-9_]+)(?:/(\S+))?")

_VEHICLE_PARAM = re.compile(
    r"^(FRAME|FRAME_CLASS|FRAME_TYPE|SERVO\d+_FUNCTION|MOT_\w+|RC3_MIN|RC3_MAX"
    r"|CA_ROTOR_COUNT|CA_ROTOR\d+_(PX|PY|PZ|KM|CT|AX|AY|AZ)|CA_AIRFRAME"
    r"|PWM_MAIN_(FUNC|MIN|MAX)\d+|PWM_MAIN_MIN|PWM_MAIN_MAX|PWM_MIN|PWM_MAX|THR_MDL_FAC|MPC_THR_HOVER"
    r"|SYS_AUTOSTART|MAV_TYPE)$")

#: Frame types ArduPilot 3.x honoured in ``FRAME`` (any other value was X).
_AP3_TYPES = (0, 1, 2, 3, 4, 5, 10)
#: ArduPilot accepts a learned hover thrust only in this range (AP_MotorsMulticopter).
HOVER_RANGE = (0.125, 0.6875)


def is_vehicle_param(name: str) -> bool:
    """True for a parameter :func:`vehicle_from_params` reads (frame, outputs, ESC, hover)."""
    return bool(_VEHICLE_PARAM.match(name.upper()))


def frame_from_message(text: str) -> tuple[int, int | None] | None:
    """ArduPilot's "Frame: HEXA/X" (or 3.x "Frame: HEXA") -> (FRAME_CLASS, FRAME_TYPE or None)."""
    m = _FRAME_MSG.search(text)
    if not m:
        return None
    cls = _MSG_CLASSES.get(m.group(1).upper())
    if cls is None:
        return None
    typ = _MSG_TYPES.get(m.group(2).upper()) if m.group(2) else None
    return cls, typ


def ap_motor_function(motor: int) -> int:
    """SERVOn_FUNCTION value of ArduPilot motor ``motor`` (1..12)."""
    for f, k in AP_MOTOR_FUNCTIONS.items():
        if k == motor:
            return f
    raise ValueError(f"ArduPilot has SERVOn_FUNCTION values for motors 1..12 only, not {motor}")


# ------------------------------------------------------------------ small functions
def _clean(params: Mapping[str, float], notes: list[str]) -> dict[str, float]:
    out = {}
    for k, v in params.items():
        try:
            f = float(v)
        except (TypeError, ValueError):
            notes.append(f"{k}={v!r} ignored (not a number)")
            continue
        if not math.isfinite(f):
            notes.append(f"{k}={v!r} ignored (not finite)")
            continue
        out[str(k).upper()] = f
    return out


def _declared_ardupilot_frame(p: dict[str, float], messages: Iterable[str],
                              notes: list[str]) -> tuple[int, int, str] | None:
    """(FRAME_CLASS, FRAME_TYPE, how we know) from the parameters and messages, or None."""
    msg = None
    for text in messages:
        got = frame_from_message(str(text))
        if got is not None:
            msg = got  # the last one: the configuration the log ends with
    if "FRAME_CLASS" in p:
        cls = int(p["FRAME_CLASS"])
        if "FRAME_TYPE" in p:
            typ = int(p["FRAME_TYPE"])
            how = f"FRAME_CLASS={cls}, FRAME_TYPE={typ}"
        elif msg is not None and msg[0] == cls and msg[1] is not None:
            typ = msg[1]
            how = f"FRAME_CLASS={cls} and the 'Frame:' message's type"
        else:
            typ = 1
            how = f"FRAME_CLASS={cls}, no FRAME_TYPE: ArduPilot's default 1 (X)"
        if msg is not None and (msg[0] != cls or (msg[1] is not None and msg[1] != typ and cls != 5)):
            notes.append(f"frame: the 'Frame:' message says {ardupilot_frame_label(msg[0], msg[1] or 0)}, "
                         f"the parameters {ardupilot_frame_label(cls, typ)}; the parameters win")
        return cls, typ, how
    if "FRAME" in p:  # ArduPilot 3.x: FRAME is the type, the firmware build is the class
        typ = int(p["FRAME"])
        if msg is not None:
            cls, how = msg[0], f"FRAME={typ} (3.x) and the 'Frame:' message"
        else:
            cls, how = 1, f"FRAME={typ} (3.x), no 'Frame:' message: the class is not in the parameters, assumed QUAD"
        if cls != 5 and typ not in _AP3_TYPES:
            how += f"; 3.x flies FRAME={typ} as X"
            typ = 1
        return cls, typ, how
    if msg is not None:
        cls, typ = msg
        if typ is None:
            return cls, 1, "the 'Frame:' message (no type: X assumed, ArduPilot's default)"
        return cls, typ, "the 'Frame:' message"
    return None


def is_px4(p: Mapping[str, float]) -> bool:
    """True for PX4's parameters (control allocation's CA_ROTOR_COUNT, or SYS_AUTOSTART)."""
    return "CA_ROTOR_COUNT" in p or "SYS_AUTOSTART" in p


def _declared_px4_legacy_frame(p: dict[str, float], notes: list[str]) -> tuple[int, int, str] | None:
    """(ArduPilot class, type, how) of a PX4 airframe from SYS_AUTOSTART / MAV_TYPE, or None."""
    auto = int(p.get("SYS_AUTOSTART", 0))
    if is_vtol(p):
        if int(p.get("MAV_TYPE", MAV_TYPE_STANDARD_VTOL)) != MAV_TYPE_STANDARD_VTOL:
            notes.append(f"frame: SYS_AUTOSTART={auto} is a VTOL other than a standard VTOL "
                         f"(MAV_TYPE={int(p['MAV_TYPE'])}); not modelled")
            return None
        return 1, 1, f"SYS_AUTOSTART={auto} (standard VTOL: its four lift motors as a quad X)"
    got = autostart_frame(auto)
    if got is not None and got[0] is not None:
        cls, typ, _n, what = got
        return cls, typ, f"SYS_AUTOSTART={auto} ({what})"
    if auto:
        notes.append(f"frame: SYS_AUTOSTART={auto} is not an airframe range mavfdi models")
    return None


def _px4_geometry(p: dict[str, float], notes: list[str]) -> tuple[tuple[Motor, ...], float | None] | None:
    """Motors (servo = motor number) and mean |KM| from CA_ROTOR_*, or None (with a note)."""
    n = int(p["CA_ROTOR_COUNT"])
    if not 1 <= n <= 12:
        notes.append(f"frame: CA_ROTOR_COUNT={n} is not 1..12; ignored")
        return None
    if "CA_AIRFRAME" in p and int(p["CA_AIRFRAME"]) != 0:
        notes.append(f"frame: CA_AIRFRAME={int(p['CA_AIRFRAME'])} is not a multirotor; rotor axes not modelled")
    motors, km = [], []
    for i in range(n):
        keys = (f"CA_ROTOR{i}_PX", f"CA_ROTOR{i}_PY", f"CA_ROTOR{i}_KM")
        missing = [k for k in keys if k not in p]
        if missing:
            notes.append(f"frame: CA_ROTOR_COUNT={n} but {', '.join(missing)} missing; PX4 geometry not used")
            return None
        if p[keys[2]] == 0:
            notes.append(f"frame: {keys[2]}=0 gives no spin direction; PX4 geometry not used")
            return None
        ax, ay = p.get(f"CA_ROTOR{i}_AX", 0.0), p.get(f"CA_ROTOR{i}_AY", 0.0)
        if abs(ax) > 1e-3 or abs(ay) > 1e-3:
            notes.append(f"frame: rotor {i + 1} is tilted (CA_ROTOR{i}_AX/AY); modelled as vertical")
        motors.append(Motor(p[keys[0]], p[keys[1]], "ccw" if p[keys[2]] > 0 else "cw", i + 1))
        km.append(abs(p[keys[2]]))
    if max(math.hypot(m.x_m, m.y_m) for m in motors) <= 0:
        notes.append("frame: every CA_ROTORi_PX/PY is 0; PX4 geometry not used")
        return None
    return tuple(motors), sum(km) / len(km)


def _output_map(p: dict[str, float], n: int, px4: bool, notes: list[str]) -> dict[int, int] | None:
    """motor number (1..n) -> output channel from SERVOn_FUNCTION / PWM_MAIN_FUNCn, or None."""
    if px4:
        pat, table, what = re.compile(r"^PWM_MAIN_FUNC(\d+)$"), PX4_MOTOR_FUNCTIONS, "PWM_MAIN_FUNCn"
    else:
        pat, table, what = re.compile(r"^SERVO(\d+)_FUNCTION$"), AP_MOTOR_FUNCTIONS, "SERVOn_FUNCTION"
    funcs = {int(m.group(1)): int(v) for k, v in p.items() if (m := pat.match(k))}
    if not funcs:
        return None
    outputs: dict[int, list[int]] = {}
    for ch, f in sorted(funcs.items()):
        k = table.get(f)
        if k is not None:
            outputs.setdefault(k, []).append(ch)
    extra = sorted(k for k in outputs if k > n)
    if extra:
        notes.append(f"outputs: {what} assigns motor(s) {extra} that a {n}-motor frame does not have; ignored")
    out: dict[int, int] = {}
    for k in range(1, n + 1):
        chans = outputs.get(k)
        if chans:
            if len(chans) > 1:
                notes.append(f"outputs: motor {k} is on outputs {chans} ({what}); using {chans[0]}")
            out[k] = chans[0]
        elif not px4 and funcs.get(k, 0) == 0 and k not in out.values():
            out[k] = k  # ArduPilot gives an unassigned motor its own output when that is free
        else:
            notes.append(f"outputs: {what} gives motor {k} no output"
                         + ("" if px4 else f" and output {k} is taken") + f"; not using {what}")
            return None
    if len(set(out.values())) != len(out):
        notes.append(f"outputs: {what} puts two motors on one output; not using {what}")
        return None
    beyond = {k: c for k, c in out.items() if not 1 <= c <= N_OUTPUTS}
    if beyond:
        notes.append(f"outputs: motor(s) {sorted(beyond)} on output(s) {sorted(beyond.values())}, beyond the "
                     f"{N_OUTPUTS} that SERVO_OUTPUT_RAW carries; not using {what}")
        return None
    return out


def _ardupilot_esc(p: dict[str, float], esc: EscMap, notes: list[str]) -> tuple[EscMap, list[str]]:
    changes: dict[str, float] = {}
    used: list[str] = []
    for pname, fname in (("MOT_PWM_MIN", "pwm_min"), ("MOT_PWM_MAX", "pwm_max"), ("MOT_SPIN_MIN", "spin_min"),
                         ("MOT_SPIN_MAX", "spin_max"), ("MOT_THST_EXPO", "thrust_expo"),
                         ("MOT_BAT_VOLT_MAX", "batt_voltage_max"), ("MOT_BAT_VOLT_MIN", "batt_voltage_min")):
        if pname not in p:
            rc = {"MOT_PWM_MIN": "RC3_MIN", "MOT_PWM_MAX": "RC3_MAX"}.get(pname)
            if rc is not None and p.get(rc, 0) > 0 and not any(k in p for k in ("MOT_PWM_MIN", "MOT_PWM_MAX")):
                # ArduCopter before 3.5 has no MOT_PWM_*: its motor range is the throttle channel's
                changes[fname] = p[rc]
                used.append(f"{rc}={p[rc]:g} (no {pname}: ArduCopter 3.x)")
            continue
        v = p[pname]
        if pname in ("MOT_PWM_MIN", "MOT_PWM_MAX") and v == 0:
            rc = "RC3_MIN" if pname == "MOT_PWM_MIN" else "RC3_MAX"
            if p.get(rc, 0) > 0:
                v = p[rc]
                used.append(f"{pname}=0 -> {rc}={v:g}")
            else:
                notes.append(f"ESC: {pname}=0 and no {rc}; kept {fname} = {getattr(esc, fname):g}")
                continue
        else:
            used.append(f"{pname}={v:g}")
        changes[fname] = v
    return _apply_esc(esc, changes, used, notes)


def _px4_esc(p: dict[str, float], esc: EscMap, channels: list[int], notes: list[str]) -> tuple[EscMap, list[str]]:
    changes: dict[str, float] = {}
    used: list[str] = []
    for what, fname in (("MIN", "pwm_min"), ("MAX", "pwm_max")):
        vals = {}
        # per output (PX4 1.13+; -1 = unset), else the older PWM_MAIN_MIN/MAX, else PWM_MIN/MAX
        legacy = next((k for k in (f"PWM_MAIN_{what}", f"PWM_{what}") if p.get(k, -1) > 0), None)
        for ch in channels:
            v = p.get(f"PWM_MAIN_{what}{ch}")
            if v is not None and v >= 0:
                vals[ch] = v
            elif legacy is not None:
                vals[ch] = p[legacy]
        if vals:
            first = vals[channels[0]] if channels[0] in vals else next(iter(vals.values()))
            if len(set(vals.values())) > 1:
                notes.append(f"ESC: PWM_MAIN_{what}n differ between the motor outputs {vals}; using {first:g}")
            changes[fname] = first
            used.append(f"PWM_MAIN_{what}={first:g}")
    if "THR_MDL_FAC" in p:
        changes["thrust_expo"] = p["THR_MDL_FAC"]
        used.append(f"THR_MDL_FAC={p['THR_MDL_FAC']:g}")
    if changes:  # PX4 maps its output linearly between MIN and MAX: no spin range
        changes.update(spin_min=0.0, spin_max=1.0)
        used.append("spin 0..1 (PX4)")
    return _apply_esc(esc, changes, used, notes)


def _apply_esc(esc: EscMap, changes: dict[str, float], used: list[str],
               notes: list[str]) -> tuple[EscMap, list[str]]:
    if not changes:
        return esc, []
    cand = replace(esc, **changes)
    bad = (cand.pwm_max <= cand.pwm_min or cand.pwm_min < 0 or not 0 <= cand.spin_min < cand.spin_max <= 1
           or not -1 <= cand.thrust_expo <= 1 or cand.batt_voltage_max < 0 or cand.batt_voltage_min < 0)
    if bad:
        notes.append(f"ESC: parameters {', '.join(used)} are inconsistent; kept the vehicle's ESC map")
        return esc, []
    return cand, used


def _arm_length(v: Vehicle) -> float:
    if v.arm_length_m is not None:
        return v.arm_length_m
    return max(math.hypot(m.x_m, m.y_m) for m in v.motors)


# ------------------------------------------------------------------- public
def vehicle_from_params(params: Mapping[str, float], base: Vehicle | None = None,
                        messages: Iterable[str] = ()) -> tuple[Vehicle, list[str]]:
    """The vehicle the autopilot's parameters describe, over ``base``; and notes on what came from where.

    ``params``: parameter name -> value (PARAM_VALUE / PARM); ``base``: the
    user's vehicle (file) or None; ``messages``: STATUSTEXT texts (for ArduPilot's
    "Frame: ..." line).  See the module docstring for the precedence.  Never
    raises on odd parameters: they are ignored with a note.
    """
    notes: list[str] = []
    p = _clean(params, notes)
    messages = list(messages)
    if base is None:
        base = load_vehicle(None)  # the default vehicle: source "default", gives nothing of its own
    user = base.source != "default"
    src = base.source
    px4 = is_px4(p)

    # ------------------------------------------------------------ frame
    decl_motors: tuple[Motor, ...] | None = None
    decl_preset: str | None = None
    decl_label = ""
    px4_km = None
    if "CA_ROTOR_COUNT" in p:
        got = _px4_geometry(p, notes)
        if got is not None:
            decl_motors, px4_km = got
            decl_label = f"PX4 CA_ROTOR_* ({len(decl_motors)} rotors)"
    else:
        got = _declared_px4_legacy_frame(p, notes) if px4 else _declared_ardupilot_frame(p, messages, notes)
        if got is not None:
            cls, typ, how = got
            decl_preset = ardupilot_preset(cls, typ)
            decl_label = f"{ardupilot_frame_label(cls, typ)} from {how}"
            if decl_preset is None:
                notes.append(f"frame: unsupported: {decl_label} is not a frame mavfdi models (it models "
                             f"{', '.join(sorted({PRESET_FRAMES[v] for v in ARDUPILOT_FRAMES.values()}))}); "
                             "the parameters' frame is not used")
            else:
                decl_motors = preset_motors(decl_preset, 1.0)  # unit arm: positions only

    motors, preset, arm, frame_name = base.motors, base.preset, base.arm_length_m, base.frame_name
    perm: tuple[int, ...] | None = None   # base motor i is the parameters' motor perm[i]+1
    frame_from_params = False
    if decl_motors is not None:
        if base.is_given("frame.geometry"):
            m = _match(base.motors, decl_motors)
            if m is None:
                notes.append(f"frame: CONFLICT: the vehicle file's {base.frame} ({base.n_motors} motors) kept; "
                             f"the log declares {decl_label} ({len(decl_motors)} motors): check the file")
            else:
                perm = m
                same = perm == tuple(range(len(perm)))
                notes.append(f"frame: the vehicle file's {base.frame} (the log declares {decl_label}"
                             + ("" if same else "; the file numbers the motors differently") + ")")
        else:
            frame_from_params = True
            perm = tuple(range(len(decl_motors)))
            if decl_preset is not None:
                arm = _arm_length(base)
                motors = preset_motors(decl_preset, arm)
                preset, frame_name = decl_preset, None
                how = f"the vehicle file's {arm:g} m" if base.is_given("frame.arm_length_m") else \
                    f"the default vehicle's {arm:g} m (not in the parameters)"
                notes.append(f"frame: {PRESET_FRAMES[decl_preset]} ({decl_label}); arm length {how}")
            else:
                motors, preset, arm, frame_name = decl_motors, None, None, None
                if px4:
                    # PX4 normalises its effectiveness matrix, so CA_ROTORi_PX/PY are a layout
                    # (often unit values): keep the shape, at the vehicle's arm length
                    arm = _arm_length(base)
                    mean_r = sum(math.hypot(m.x_m, m.y_m) for m in decl_motors) / len(decl_motors)
                    k = arm / mean_r
                    motors = tuple(replace(m, x_m=m.x_m * k, y_m=m.y_m * k) for m in decl_motors)
                    how = "the vehicle file's" if base.is_given("frame.arm_length_m") else "the default vehicle's"
                    notes.append(f"frame: {decl_label}, layout and spins from the parameters, scaled to {how} "
                                 f"arm of {arm:g} m (CA_ROTORi_PX/PY give a mean arm of {mean_r:.3g} m; PX4 "
                                 "uses them only as a layout)")
                else:
                    notes.append(f"frame: {decl_label}, positions and spins from the parameters")
    elif not base.is_given("frame.geometry"):
        notes.append(("frame: " if decl_label else "frame: no frame in the parameters (FRAME_CLASS, FRAME, "
                      "'Frame:' message, CA_ROTOR_*); ") + f"the default vehicle's {base.frame}")
    n = len(motors)

    # ---------------------------------------------------------- outputs
    servo_given = base.is_given("frame.servo") and not frame_from_params
    omap = _output_map(p, len(decl_motors) if decl_motors is not None else n, px4, notes)
    if omap is not None:
        what = "PWM_MAIN_FUNCn" if px4 else "SERVOn_FUNCTION"
        if decl_motors is not None and perm is None:
            notes.append(f"outputs: {what} numbers the log's frame, not the file's; not used")
        elif servo_given:
            mine = [m.servo for m in motors]
            theirs = [omap.get((perm[i] if perm else i) + 1) for i in range(n)]
            notes.append("outputs: the vehicle file's servo channels" +
                         ("" if mine == theirs else f" {mine}; {what} says {theirs}"))
        else:
            if perm is None:
                if len(omap) != n:
                    notes.append(f"outputs: {what} describes {len(omap)} motors, the vehicle has {n}; not used")
                    omap = None
                else:
                    notes.append(f"outputs: {what}, taking the vehicle's motor numbers as the autopilot's")
            if omap is not None:
                chans = [omap[(perm[i] if perm else i) + 1] for i in range(n)]
                motors = tuple(replace(m, servo=c) for m, c in zip(motors, chans))
                if perm is not None:
                    notes.append(f"outputs: {what} (motor -> output {dict(enumerate(chans, 1))})")
    elif frame_from_params and not servo_given:
        notes.append("outputs: no output map in the parameters; motor i on output i")

    # -------------------------------------------------------------- ESC
    if px4:
        esc, used = _px4_esc(p, base.esc, [m.servo for m in motors], notes)
    else:
        esc, used = _ardupilot_esc(p, base.esc, notes)
    if used:
        notes.append(f"ESC: {', '.join(used)} (the parameters win over the vehicle's)")
    else:
        notes.append("ESC: no ESC parameters; the " + ("vehicle file's" if base.is_given("esc") else
                                                        "default vehicle's") + " map")
    if esc.battery_compensation:
        notes.append(f"ESC: battery compensation on ({esc.batt_voltage_min:g}..{esc.batt_voltage_max:g} V); "
                     "the detector's thrust map follows the battery voltage (SYS_STATUS, dataflash BAT / CURR)")

    # ------------------------------------------------ coefficients, mass
    kq = base.torque_coeff
    if not base.is_given("rotor"):
        notes.append(f"coefficients: inertia, kT, kQ, omega_max and motor lag are the default vehicle's "
                     f"({base.name}): no parameter gives them; give a vehicle file")
    if px4_km is not None and not base.is_given("rotor.torque_coeff"):
        kq = px4_km * base.thrust_coeff
        notes.append(f"coefficients: kQ = |CA_ROTORi_KM| kT = {kq:.3g} N m s^2")
    mass = base.mass_kg if base.is_given("mass_kg") else None
    if mass is None:
        notes.append("mass: unknown (not assumed)" + ("" if user or base.mass_kg is None else
                                                      f"; the default vehicle's {base.mass_kg:g} kg is not "
                                                      "used for a log"))

    # ------------------------------------------------------------ hover
    hover = base.hover_thrust
    hname = "MPC_THR_HOVER" if px4 else "MOT_THST_HOVER"
    if hname in p:
        h = p[hname]
        if 0 < h < 1:
            hover = h
            learn = p.get("MOT_HOVER_LEARN")
            notes.append(f"hover: {hname}={h:g}" + (" (MOT_HOVER_LEARN=0: not learned)" if learn == 0 else "")
                         + ("" if px4 or HOVER_RANGE[0] < h < HOVER_RANGE[1] else
                            f" (at or beyond ArduPilot's learning limits {HOVER_RANGE}: maybe clamped)"))
        else:
            notes.append(f"hover: {hname}={h:g} is not a thrust fraction in (0, 1); ignored")
    out = replace(base, motors=motors, preset=preset, arm_length_m=arm, frame_name=frame_name, esc=esc,
                  torque_coeff=kq, mass_kg=mass, hover_thrust=hover,
                  source="log parameters" if frame_from_params else src,
                  given=base.given if user else frozenset())
    if not user:
        out = replace(out, name=f"log-{out.frame}" if frame_from_params else base.name)
    if mass is not None and hover is not None:
        implied = out.hover_omega2() / out.omega_max_rad_s**2
        if abs(implied - hover) > 0.25 * hover:
            notes.append(f"hover: the model's hover thrust {implied:.3f} (mass, kT, omega_max) and "
                         f"{hname}={hover:g} disagree by more than 25 %: the vehicle file may be wrong")
    hs = out.hover_source
    notes.append("hover: " + (f"from the mass ({mass:g} kg)" if hs == "mass" else
                              f"from {hname} (mass unknown)" if hs == "hover thrust" else
                              "unknown: airborne must be judged from the data"))
    notes.append(f"vehicle: {out.frame}, {out.n_motors} motors, from {out.source}")
    return out, notes


def params_used(params: Mapping[str, float], vehicle: Vehicle, notes: Iterable[str],
                messages: Iterable[str] = ()) -> list[str]:
    """What the parameters gave ``vehicle`` (the result of :func:`vehicle_from_params` and
    its ``notes``), in a few words each: e.g. ``["FRAME_CLASS=2 FRAME_TYPE=1 (hexa-x)",
    "SERVO1..6_FUNCTION", "MOT_THST_HOVER=0.32", "ESC MOT_PWM_MIN, MOT_PWM_MAX"]``.
    Empty when they gave nothing."""
    notes = list(notes)
    p = _clean(params, [])
    out: list[str] = []
    has_msg = any(frame_from_message(str(t)) is not None for t in messages)
    if vehicle.source == "log parameters":
        if "CA_ROTOR_COUNT" in p:
            how = f"CA_ROTOR_COUNT={int(p['CA_ROTOR_COUNT'])}, CA_ROTORi_PX/PY/KM"
        elif "SYS_AUTOSTART" in p:
            how = f"SYS_AUTOSTART={int(p['SYS_AUTOSTART'])}"
        elif "FRAME_CLASS" in p:
            how = f"FRAME_CLASS={int(p['FRAME_CLASS'])}" + (f" FRAME_TYPE={int(p['FRAME_TYPE'])}"
                                                             if "FRAME_TYPE" in p else "")
        elif "FRAME" in p:
            how = f"FRAME={int(p['FRAME'])}" + (" and the 'Frame:' text" if has_msg else "")
        else:
            how = "the 'Frame:' text"
        out.append(f"{how} ({vehicle.frame})")
    for what, px in (("SERVOn_FUNCTION", False), ("PWM_MAIN_FUNCn", True)):
        if any(n.startswith(f"outputs: {what} (motor -> output") or n.startswith(f"outputs: {what}, taking")
               for n in notes):
            chans = [m.servo for m in vehicle.motors]
            if px:
                name = (f"PWM_MAIN_FUNC1..{len(chans)}" if chans == list(range(1, len(chans) + 1)) else
                        "PWM_MAIN_FUNC" + ",".join(map(str, chans)))
            else:
                name = (f"SERVO1..{len(chans)}_FUNCTION" if chans == list(range(1, len(chans) + 1)) else
                        "SERVO" + ",".join(map(str, chans)) + "_FUNCTION")
            out.append(name)
    esc = [n for n in notes if n.startswith("ESC: ") and n.endswith("(the parameters win over the vehicle's)")]
    if esc:
        parts = esc[0][len("ESC: "):].split(" (the parameters win")[0].split(", ")
        groups: dict[str, list[str]] = {}
        for k in parts:
            if "=" in k:
                head, _, tail = k.split("=")[0].strip().rpartition("_")
                if tail not in groups.setdefault(head, []):
                    groups[head].append(tail)
        out.append("ESC " + ", ".join(f"{h}_{'/'.join(t)}" for h, t in groups.items()))
    hname = "MPC_THR_HOVER" if is_px4(p) else "MOT_THST_HOVER"
    if hname in p and vehicle.mass_kg is None and vehicle.hover_thrust == p[hname]:
        out.append(f"{hname}={p[hname]:.3g}")
    return out


def _match(motors: tuple[Motor, ...], ref: tuple[Motor, ...]) -> tuple[int, ...] | None:
    """perm with motors[i] at ref[perm[i]] (any scale, same spin), or None."""
    if len(motors) != len(ref):
        return None
    rm = max(math.hypot(m.x_m, m.y_m) for m in motors)
    rr = max(math.hypot(m.x_m, m.y_m) for m in ref)
    if rm <= 0 or rr <= 0:
        return None
    perm, used = [], set()
    for m in motors:
        hit = next((j for j, r in enumerate(ref) if j not in used and r.spin == m.spin
                    and math.hypot(r.x_m / rr - m.x_m / rm, r.y_m / rr - m.y_m / rm) <= 0.02), None)
        if hit is None:
            return None
        used.add(hit)
        perm.append(hit)
    return tuple(perm)


def _ardupilot_match(vehicle: Vehicle) -> tuple[int, int, tuple[int, ...]] | None:
    """(FRAME_CLASS, FRAME_TYPE, perm) for the vehicle's own ArduPilot preset or layout."""
    by_preset = {v: k for k, v in ARDUPILOT_FRAMES.items()}
    if vehicle.preset in by_preset and len(PRESETS[vehicle.preset]) == vehicle.n_motors:
        perm = _match(vehicle.motors, preset_motors(vehicle.preset, 1.0))
        if perm is not None:
            return (*by_preset[vehicle.preset], perm)
    # first the canonical type of each class (X, then PLUS), then the renumbered variants
    order = sorted(ARDUPILOT_FRAMES.items(), key=lambda kv: (kv[0][1] not in (1, 0), kv[0][1] != 1, kv[0]))
    names = []
    for _, name in order:
        if name not in names:
            names.append(name)
    m = match_layout(vehicle.motors, presets=names)
    if m is None:
        return None
    return (*by_preset[m[0]], m[1])


def params_for_vehicle(vehicle: Vehicle) -> dict[str, float]:
    """The ArduPilot parameters that describe ``vehicle`` (for a simulator to send).

    ``FRAME_CLASS`` / ``FRAME_TYPE`` of the vehicle's ArduPilot preset, or of the
    first ArduPilot frame its motors match (at any arm length, in any
    numbering); ``SERVOn_FUNCTION`` for outputs 1..16 (33..40, 82..85 on the
    motors' outputs, numbered as ArduPilot numbers that frame; 0 elsewhere); the
    ESC map as ``MOT_PWM_MIN/MAX``, ``MOT_SPIN_MIN/MAX``, ``MOT_THST_EXPO``,
    ``MOT_BAT_VOLT_MAX/MIN``; ``MOT_THST_HOVER`` when the hover thrust is known
    (from the mass: ``hover_omega2 / omega_max^2``), held in ArduPilot's learning
    limits 0.125..0.6875 as ArduPilot holds it.  A layout no ArduPilot frame
    has gets no FRAME_CLASS/FRAME_TYPE and keeps mavfdi's motor numbers.
    :func:`vehicle_from_params` of the result rebuilds the same B per output.
    """
    out: dict[str, float] = {}
    m = _ardupilot_match(vehicle)
    if m is not None:
        out["FRAME_CLASS"], out["FRAME_TYPE"] = float(m[0]), float(m[1])
        numbers = [j + 1 for j in m[2]]
    else:
        numbers = list(range(1, vehicle.n_motors + 1))
    for ch in range(1, N_OUTPUTS + 1):
        out[f"SERVO{ch}_FUNCTION"] = 0.0
    for mot, k in zip(vehicle.motors, numbers):
        out[f"SERVO{mot.servo}_FUNCTION"] = float(ap_motor_function(k))
    e = vehicle.esc
    out.update(MOT_PWM_MIN=e.pwm_min, MOT_PWM_MAX=e.pwm_max, MOT_SPIN_MIN=e.spin_min, MOT_SPIN_MAX=e.spin_max,
               MOT_THST_EXPO=e.thrust_expo, MOT_BAT_VOLT_MAX=e.batt_voltage_max,
               MOT_BAT_VOLT_MIN=e.batt_voltage_min)
    h = vehicle.hover_omega2()
    if h is not None:
        out["MOT_THST_HOVER"] = min(max(h / vehicle.omega_max_rad_s**2, HOVER_RANGE[0]), HOVER_RANGE[1])
    return out


__all__ = ["AP_MOTOR_FUNCTIONS", "PX4_MOTOR_FUNCTIONS", "ap_motor_function", "frame_from_message",
           "is_vehicle_param", "params_for_vehicle", "params_used", "vehicle_from_params"]
