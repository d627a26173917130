"""What a source yields: time-stamped gyro and servo samples, plus link events.

Every source (live link, .tlog, dataflash .bin, the simulator) turns its
messages into these, so that the observer never sees MAVLink.  Times are seconds
on one clock per source (``t_s``); the reader says which clock it chose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(slots=True)
class GyroSample:
    """Body rates, FRD, rad/s, shape (3,)."""

    t_s: float
    omega_rad_s: np.ndarray


@dataclass(slots=True)
class ServoSample:
    """Raw servo outputs servo1..servo16 in microseconds, shape (16,); 0 = not reported."""

    t_s: float
    pwm_us: np.ndarray


@dataclass(slots=True)
class EscSample:
    """Measured rotor speed from ESC telemetry: mechanical rpm per output channel, shape (16,),
    indexed like :attr:`ServoSample.pwm_us` (index 0 = servo1 / the first output); NaN = not
    reported in this message (one MAVLink ESC_TELEMETRY_x_TO_y carries four ESCs, a dataflash
    ESC record or a PX4 ``esc_status`` entry one or more)."""

    t_s: float
    rpm: np.ndarray


@dataclass(slots=True)
class ArmedSample:
    """Armed state from HEARTBEAT base_mode (or a dataflash event)."""

    t_s: float
    armed: bool


@dataclass(slots=True)
class ParamSample:
    """A parameter value seen in the stream or log (PARAM_VALUE / PARM)."""

    t_s: float
    name: str
    value: float


@dataclass(slots=True)
class BatterySample:
    """Battery voltage, V (SYS_STATUS voltage_battery, dataflash BAT.Volt / CURR.Volt).

    NaN when the source says "unknown" (SYS_STATUS's UINT16_MAX); the detector
    ignores such values (:func:`mavfdi.monitor.on_battery`)."""

    t_s: float
    volts: float


@dataclass(slots=True)
class ClockReset:
    """The source's clock went backwards or jumped (reboot, wrap, bad record)."""

    t_s: float
    reason: str


Sample = GyroSample | ServoSample | EscSample | ArmedSample | ParamSample | BatterySample | ClockReset


@dataclass
class SampleArrays:
    """A whole log as arrays (the fast path for analysis).

    ``gyro_t`` (N,) s, ``gyro`` (N, 3) rad/s FRD; ``servo_t`` (M,) s,
    ``servo`` (M, 16) us; ``events`` holds the rarer samples in time order;
    ``esc_t`` (K,) s, ``esc_rpm`` (K, 16) mechanical rpm per output channel (the
    :class:`EscSample` rows; NaN = not reported in that row; empty when the log has no
    ESC telemetry).
    """

    gyro_t: np.ndarray
    gyro: np.ndarray
    servo_t: np.ndarray
    servo: np.ndarray
    events: list = field(default_factory=list)
    esc_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    esc_rpm: np.ndarray = field(default_factory=lambda: np.zeros((0, 16)))

    def iter_samples(self):
        """Merge into one time-ordered stream of :data:`Sample` (on ties: events, then
        ESC telemetry, then gyro before servo)."""
        gi = si = ei = ki = 0
        ng, ns, ne, nk = len(self.gyro_t), len(self.servo_t), len(self.events), len(self.esc_t)
        inf = float("inf")
        while gi < ng or si < ns or ei < ne or ki < nk:
            tg = self.gyro_t[gi] if gi < ng else inf
            ts = self.servo_t[si] if si < ns else inf
            te = self.events[ei].t_s if ei < ne else inf
            tk = self.esc_t[ki] if ki < nk else inf
            if te <= tg and te <= ts and te <= tk:
                yield self.events[ei]
                ei += 1
            elif tk <= tg and tk <= ts:
                yield EscSample(float(tk), self.esc_rpm[ki])
                ki += 1
            elif ts < tg:
                yield ServoSample(float(ts), self.servo[si])
                si += 1
            else:
                yield GyroSample(float(tg), self.gyro[gi])
                gi += 1
