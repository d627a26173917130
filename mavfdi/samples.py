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


Sample = GyroSample | ServoSample | ArmedSample | ParamSample | BatterySample | ClockReset


@dataclass
class SampleArrays:
    """A whole log as arrays (the fast path for analysis).

    ``gyro_t`` (N,) s, ``gyro`` (N, 3) rad/s FRD; ``servo_t`` (M,) s,
    ``servo`` (M, 16) us; ``events`` holds the rarer samples in time order.
    """

    gyro_t: np.ndarray
    gyro: np.ndarray
    servo_t: np.ndarray
    servo: np.ndarray
    events: list = field(default_factory=list)

    def iter_samples(self):
        """Merge into one time-ordered stream of :data:`Sample` (gyro before servo on ties)."""
        gi = si = ei = 0
        ng, ns, ne = len(self.gyro_t), len(self.servo_t), len(self.events)
        inf = float("inf")
        while gi < ng or si < ns or ei < ne:
            tg = self.gyro_t[gi] if gi < ng else inf
            ts = self.servo_t[si] if si < ns else inf
            te = self.events[ei].t_s if ei < ne else inf
            if te <= tg and te <= ts:
                yield self.events[ei]
                ei += 1
            elif ts < tg:
                yield ServoSample(float(ts), self.servo[si])
                si += 1
            else:
                yield GyroSample(float(tg), self.gyro[gi])
                gi += 1
