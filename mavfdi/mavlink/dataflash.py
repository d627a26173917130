"""The dataflash reader: ArduPilot's on-board logs (.bin, and text .log) through pymavlink's DFReader."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from ..errors import LogError
from .decoded import BATT_COLS, ESC_COLS, GYRO_COLS, HB_COLS, PARAM_COLS, SERVO_COLS, TEXT_COLS, Decoded, to_table
from .enums import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_MODE_FLAG_SAFETY_ARMED, MAV_TYPE_QUADROTOR
from .stream import PARAMS_KEPT, is_frame_text

#: dataflash EV ids
EV_ARMED, EV_DISARMED = 10, 11


def decode_dataflash(path: Path, kind: str, progress) -> Decoded:
    """Dataflash .bin / text .log via pymavlink's DFReader.

    IMU GyrX/Y/Z (rad/s, first instance only: ``I == 0`` or the plain ``IMU``
    message of old logs), RCOU C1..C14 (or the old Ch1.. of 3.3, Chan1.. of 3.2), PARM Name/Value (the
    parameters of :data:`~mavfdi.mavlink.stream.PARAMS_KEPT`), MSG Message (only
    ArduPilot's "Frame: ..." line), armed from EV (Id 10 armed, 11 disarmed) or
    ARM.ArmState; the battery voltage from BAT.Volt (V, ArduPilot 3.6+/4.x; instance 0
    only) or, in logs without BAT, CURR.Volt (ArduCopter 3.x: an integer in
    centivolts, e.g. 1654 = 16.54 V; a float in V in later CURR formats); ESC rotor speed
    from ESC.RPM by ESC.Instance (0-based ESC index = the motor's output channel, as in
    ESC_TELEMETRY; mechanical rpm, as AP_ESC_Telem logs what its backends store after
    dividing eRPM by the pole pairs: a float, NaN when the ESC gave none, in ArduPilot
    4.x; older logs' int32 "e" field of rpm * 100 comes out of DFReader already divided
    by 100).  Time: TimeUS (or old TimeMS), the boot clock; no wrap.

    PX4's sdlog2 logs (``.px4log``, the same framing): IMU GyroX/Y/Z, OUT0 Out0..Out7
    (the main outputs, us), STAT.ArmS (PX4's arming_state: 2 armed, 3 armed with an
    error), BATT.V, PARM; their records carry no time: each takes the TIME.StartTime
    (us, boot clock) written before its group.
    """
    from .dialect import DFReader   # here: a .tlog is read without pymavlink
    dec = Decoded()
    dec.gyro_priority = ("IMU",)
    dec.single_key = (0, 0)
    dec.servo_wraps = False
    try:
        r = DFReader.DFReader_binary(str(path)) if kind == "bin" else DFReader.DFReader_text(str(path))
    except Exception as exc:  # noqa: BLE001
        raise LogError(f"{path}: not a readable dataflash log ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    g_rows, s_rows, h_rows, p_rows, t_rows = [], [], [], [], []
    bat_rows: list = []
    curr_rows: list = []
    esc_rows: list = []
    counts: Counter = Counter()
    clock_name = None
    n = 0
    # a record without a time of its own (the EV, PARM and MSG of old logs) takes the last time
    # seen; before any timed record (ArduCopter 3.2 logs its "armed" EV before its first IMU),
    # the first time seen after it (NaN here, filled in below)
    last_boot = None
    # armed / disarmed as a HEARTBEAT row: an ArduPilot quad, base_mode armed or not
    armed_hb = (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_MODE_FLAG_SAFETY_ARMED)
    disarmed_hb = (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, 0)
    while True:
        boot_ev = None
        try:
            m = r.recv_match(type=["IMU", "RCOU", "PARM", "EV", "ARM", "MSG", "BAT", "CURR", "ESC",
                                   "TIME", "OUT0", "STAT", "BATT"])
        except Exception as exc:  # noqa: BLE001
            dec.notes.append(f"dataflash reader stopped: {type(exc).__name__}: {exc}".splitlines()[0])
            break
        if m is None:
            break
        n += 1
        name = m.get_type()
        counts[name] += 1
        if progress is not None and n % 5000 == 0:
            progress(min(0.99, getattr(r, "percent", 0.0) / 100.0))
        tus = getattr(m, "TimeUS", None)
        if name == "TIME":       # PX4's sdlog2 (.px4log): a TIME record before each group of records
            tus = getattr(m, "StartTime", None)
            if tus is not None:
                last_boot = int(tus)
                clock_name = clock_name or "TIME.StartTime (PX4 sdlog2)"
                if dec.t0 is None:
                    dec.t0 = last_boot / 1e6
            continue
        if clock_name is not None and clock_name.startswith("TIME.") and last_boot is not None:
            tus = last_boot      # an sdlog2 record has the time of the TIME before it
        if tus is not None:
            boot, clock_name = int(tus), clock_name or "TimeUS"
        else:
            tms = getattr(m, "TimeMS", None)
            if tms is None:
                boot = None
            else:
                boot, clock_name = int(tms) * 1000, clock_name or "TimeMS"
        if boot is not None:
            last_boot = boot
        else:
            boot_ev = float("nan") if last_boot is None else last_boot
        if boot is not None and dec.t0 is None:
            dec.t0 = boot / 1e6
            ts = getattr(m, "_timestamp", None)
            if ts is not None and ts > 1e9:
                dec.t0_unix = float(ts)
        if name == "IMU":
            if getattr(m, "I", 0) != 0 or boot is None:
                continue
            if hasattr(m, "GyrX"):
                g = (float(m.GyrX), float(m.GyrY), float(m.GyrZ))
            else:                 # PX4 sdlog2's IMU: GyroX..Z
                g = (float(m.GyroX), float(m.GyroY), float(m.GyroZ))
            g_rows.append((n, boot / 1e6, 0, 0, boot) + g)
        elif name == "OUT0":      # PX4 sdlog2: the main outputs Out0..Out7 (us)
            if boot is None:
                continue
            pwm = [0] * 16
            for i in range(8):
                v = getattr(m, f"Out{i}", None)
                if v is not None and math.isfinite(float(v)):
                    pwm[i] = int(round(float(v)))
            s_rows.append((n, boot / 1e6, 0, 0, boot, tuple(pwm)))
        elif name == "STAT":      # PX4 sdlog2: ArmS is PX4's arming_state (2 armed, 3 armed with error)
            h_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0)
                          + (armed_hb if int(m.ArmS) in (2, 3) else disarmed_hb))
        elif name == "BATT":      # PX4 sdlog2: V in volts
            volts = getattr(m, "V", None)
            if boot is not None and volts is not None:
                bat_rows.append((n, boot / 1e6, 0, 0, float(volts)))
        elif name == "RCOU":
            if boot is None:
                continue
            pwm = [0] * 16
            for i in range(16):
                for name_i in (f"C{i + 1}", f"Ch{i + 1}", f"Chan{i + 1}"):   # 3.5+, 3.3, 3.2
                    v = getattr(m, name_i, None)
                    if v is not None:
                        break
                if v is not None:
                    pwm[i] = int(v)
            s_rows.append((n, boot / 1e6, 0, 0, boot, tuple(pwm)))
        elif name == "PARM":
            pname = str(m.Name)
            if pname in PARAMS_KEPT:
                p_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0, pname, float(m.Value)))
        elif name == "MSG":
            text = str(getattr(m, "Message", ""))
            if is_frame_text(text):
                t_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0, text))
        elif name == "EV":
            if m.Id in (EV_ARMED, EV_DISARMED):
                h_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0)
                              + (armed_hb if m.Id == EV_ARMED else disarmed_hb))
        elif name == "BAT" or name == "CURR":
            volts = getattr(m, "Volt", None)
            if boot is None or volts is None or getattr(m, "Inst", getattr(m, "Instance", 0)) != 0:
                continue
            if name == "CURR" and isinstance(volts, int):
                volts = volts / 100.0            # ArduCopter 3.x: int16 centivolts
            (bat_rows if name == "BAT" else curr_rows).append((n, boot / 1e6, 0, 0, float(volts)))
        elif name == "ESC":
            inst = getattr(m, "Instance", None)
            rpm = getattr(m, "RPM", None)
            if boot is None or inst is None or rpm is None or not 0 <= int(inst) < 16:
                continue
            esc_rows.append((n, boot / 1e6, 0, 0, int(inst), (float(rpm), np.nan, np.nan, np.nan)))
        elif name == "ARM":
            h_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0)
                          + (armed_hb if m.ArmState else disarmed_hb))
    if n == 0:
        raise LogError(f"{path}: no IMU, RCOU, PARM or MSG messages in the dataflash log")
    if dec.t0 is not None:   # untimed records before the first timed one: at the log's start
        h_rows, p_rows, t_rows = ([r[:1] + (dec.t0 if r[1] != r[1] else r[1],) + r[2:] for r in rows]
                                  for rows in (h_rows, p_rows, t_rows))
    dec.counts = dict(counts)
    dec.gyro = {"IMU": to_table(g_rows, *GYRO_COLS)} if g_rows else {}
    dec.servo = to_table(s_rows, *SERVO_COLS)
    dec.heartbeat = to_table(h_rows, *HB_COLS)
    dec.param = to_table(p_rows, *PARAM_COLS)
    dec.text = to_table(t_rows, *TEXT_COLS)
    dec.battery = to_table(bat_rows or curr_rows, *BATT_COLS)  # BAT when the log has it
    dec.esc = to_table(esc_rows, *ESC_COLS)
    dec.time_source = f"dataflash {clock_name or 'TimeUS'} (vehicle boot clock)"
    if dec.t0 is None:
        dec.t0 = 0.0
    return dec
