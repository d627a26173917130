"""Small, exact logs built from code: a .tlog flight with constant body rates, and a dataflash .bin.

Every value is known, so tests can assert on times and units exactly.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

from mavfdi.mavlink import MavEncoder, TlogWriter

T_UNIX0 = 1_700_000_000.0


def hb(enc: MavEncoder, mav_type: int = 2, armed: bool = True, autopilot: int = 3) -> bytes:
    """One HEARTBEAT packet (armed: MAV_MODE_FLAG_SAFETY_ARMED set)."""
    return enc.encode("HEARTBEAT", type=mav_type, autopilot=autopilot, base_mode=128 if armed else 0,
                      custom_mode=0, system_status=4)


def flight(duration_s: float = 2.0, gyro: str = "HIGHRES_IMU", gyro_hz: float = 200, servo_hz: float = 50,
           sysid: int = 1, compid: int = 1, boot0_s: float = 10.0, t_unix0: float = T_UNIX0,
           reboot_at_s: float | None = None, params: dict | None = None, servo: bool = True,
           hb_hz: float = 1.0, rate: Sequence[float] = (0.1, -0.2, 0.3)) -> list[tuple[float, bytes]]:
    """(t_unix, packet) records of a simple flight: constant body rates, PWM 1500 + channel.

    The vehicle's boot clock reads ``boot0_s`` at t = 0; with ``reboot_at_s`` it
    restarts near 3 s from then on.  Each record is received 3 ms after the
    vehicle's sample.
    """
    enc = MavEncoder(sysid, compid)
    recs = [(t_unix0, hb(enc))]
    for i, (n, v) in enumerate((params or {}).items()):
        recs.append((t_unix0 + 0.001 * (i + 1), enc.encode(
            "PARAM_VALUE", param_id=n, param_value=v, param_type=9, param_count=len(params), param_index=i)))
    events = []
    k = 1
    while k / gyro_hz <= duration_s:
        events.append((k / gyro_hz, "g"))
        k += 1
    if servo:
        k = 1
        while k / servo_hz <= duration_s:
            events.append((k / servo_hz + 0.0005, "s"))
            k += 1
    k = 1
    while k / hb_hz <= duration_s:
        events.append((k / hb_hz + 0.0007, "h"))
        k += 1
    events.sort()
    for t, kind in events:
        boot = boot0_s + t
        if reboot_at_s is not None and t >= reboot_at_s:
            boot = t - reboot_at_s + 3.0  # rebooted: boot clock restarts near 3 s
        us = int(round(boot * 1e6))
        ms = int(round(boot * 1e3))
        if kind == "g":
            pkt = gyro_packet(enc, gyro, us, ms, rate)
        elif kind == "s":
            pkt = servo_packet(enc, us)
        else:
            pkt = hb(enc)
        recs.append((t_unix0 + t + 0.003, pkt))  # received 3 ms after the vehicle's sample
    return recs


def gyro_packet(enc: MavEncoder, gyro: str, us: int, ms: int, rate: Sequence[float]) -> bytes:
    """One gyro message of type ``gyro`` at boot time ``us`` / ``ms`` with body rates ``rate`` rad/s."""
    x, y, z = rate
    if gyro == "HIGHRES_IMU":
        return enc.encode("HIGHRES_IMU", time_usec=us, xacc=0, yacc=0, zacc=-9.8, xgyro=x, ygyro=y,
                          zgyro=z, xmag=0, ymag=0, zmag=0, abs_pressure=0, diff_pressure=0,
                          pressure_alt=0, temperature=20, fields_updated=0x3F, id=0)
    if gyro in ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"):
        return enc.encode(gyro, time_boot_ms=ms, xacc=0, yacc=0, zacc=-1000,
                          xgyro=round(x * 1000), ygyro=round(y * 1000), zgyro=round(z * 1000),
                          xmag=0, ymag=0, zmag=0, temperature=2000)
    if gyro == "RAW_IMU":
        return enc.encode("RAW_IMU", time_usec=us, xacc=0, yacc=0, zacc=-1000,
                          xgyro=round(x * 1000), ygyro=round(y * 1000), zgyro=round(z * 1000),
                          xmag=0, ymag=0, zmag=0, id=0, temperature=2000)
    return enc.encode("ATTITUDE", time_boot_ms=ms, roll=0, pitch=0, yaw=0,
                      rollspeed=x, pitchspeed=y, yawspeed=z)


def servo_packet(enc: MavEncoder, us: int) -> bytes:
    """SERVO_OUTPUT_RAW port 0 at boot time ``us`` (sent as uint32), PWM 1500 + channel."""
    pwm = {f"servo{i}_raw": 1500 + i for i in range(1, 17)}
    return enc.encode("SERVO_OUTPUT_RAW", time_usec=us % (1 << 32), port=0, **pwm)


def write_tlog(path, *record_lists):
    """Write (t_unix, packet) records, merged and sorted by time, as a .tlog."""
    recs = sorted((r for rl in record_lists for r in rl), key=lambda r: r[0])
    with TlogWriter(path) as w:
        for t, pkt in recs:
            w.write(t, pkt)
    return path


# ------------------------------------------------------------------ dataflash
_CH = {"Q": "Q", "f": "f", "H": "H", "I": "I", "N": "16s", "B": "B", "n": "4s", "Z": "64s"}


def _fmt(typ: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(_CH[c] for c in fmt))
    return b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(), cols.encode())


def write_bin(path, gyro_t, gyro, servo_t, servo, params: dict, boot0_s: float = 5.0,
              boot_us: Callable[[float], int] | None = None):
    """A dataflash .bin: FMT records, PARM at TimeUS 1000, then IMU (TimeUS, GyrX/Y/Z) and
    RCOU (TimeUS, C1..C4) in time order.  Boot time of a sample at ``t`` s is
    ``boot_us(t)``, by default ``(t + boot0_s) * 1e6``."""
    out = bytearray()
    out += _fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += _fmt(129, "PARM", "QNf", "TimeUS,Name,Value")
    out += _fmt(130, "IMU", "Qfff", "TimeUS,GyrX,GyrY,GyrZ")
    out += _fmt(131, "RCOU", "QHHHH", "TimeUS,C1,C2,C3,C4")
    for k, v in params.items():
        out += b"\xa3\x95\x81" + struct.pack("<Q16sf", 1000, k.encode(), v)
    ev = sorted([(t, 0, i) for i, t in enumerate(gyro_t)] + [(t, 1, i) for i, t in enumerate(servo_t)])
    for t, kind, i in ev:
        us = int(round((t + boot0_s) * 1e6)) if boot_us is None else boot_us(t)
        if kind == 0:
            out += b"\xa3\x95\x82" + struct.pack("<Qfff", us, *gyro[i])
        else:
            out += b"\xa3\x95\x83" + struct.pack("<QHHHH", us, *[int(x) for x in servo[i][:4]])
    path.write_bytes(bytes(out))
    return path


#: Tuning of a vehicle known to hold its trim: no prior on the trim drift (the detector still
#: learns the drift it sees).  The simulator's default flights have a fixed trim; tests of a
#: small-loss rule on them use this, as a user with a rigid, well-trimmed vehicle could.
STEADY_TRIM = {"drift_prior_frac": 0.0, "drift_prior_yaw_frac": 0.0}
#: Tuning with the trim-drift allowance off (the detector as it was before it learned the drift):
#: a test of another rule switches it off with that rule, to show what the rule alone prevents.
NO_DRIFT = {"drift_k": 0.0, "drift_k_fast": 0.0, "drift_prior_frac": 0.0, "drift_prior_yaw_frac": 0.0}
