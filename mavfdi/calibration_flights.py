"""The flights ``mavfdi calibrate`` learns from: read from a log, or recorded from a live link.

A :class:`Flight` is a log's samples with the vehicle its parameters describe, and the
log's hash (the calibration names its flights by name and sha256)."""

from __future__ import annotations

import datetime as _dt
import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration_config import CalibrationError
from .mavlink import MULTIROTOR_TYPES, VehicleStream, read_log
from .mavlink.stream import apply_esc
from .samples import GyroSample, SampleArrays, ServoSample
from .vehicle import Vehicle

@dataclass
class Flight:
    """One calibration flight: samples, where they came from, and the vehicle as the
    log describes it (the base with the log's MOT_* values)."""

    name: str
    sha256: str
    arrays: SampleArrays
    vehicle: Vehicle
    kind: str = "arrays"


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_arrays(arrays: SampleArrays) -> str:
    """A hash of the samples themselves (flights recorded from a link have no file)."""
    h = hashlib.sha256()
    for a in (arrays.gyro_t, arrays.gyro, arrays.servo_t, arrays.servo):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def read_flight(path: str | os.PathLike, base: Vehicle, sysid: int | None = None) -> Flight:
    """A .tlog / .bin flight through the readers ``analyze`` uses."""
    data = read_log(path, base, sysid=sysid)
    if data.missing:
        raise CalibrationError(f"{Path(path).name}: no {' or '.join(data.missing)} data: nothing to calibrate from")
    return Flight(Path(path).name, sha256_file(path), data.arrays, data.vehicle, data.kind)


#: How long ``calibrate --connect`` waits for the vehicle's first HEARTBEAT, s (at least).
HEARTBEAT_WAIT_S = 30.0


def record_link(connection: str, seconds: float, base: Vehicle, sysid: int | None = None,
                progress=None) -> Flight:
    """``seconds`` of a live link (the first multirotor heard, or ``sysid``) as a flight,
    counted from that vehicle's first HEARTBEAT, which it waits for up to
    max(``HEARTBEAT_WAIT_S``, ``seconds``)."""
    import time

    from .mavlink import open_link          # pymavlink, imported on first use

    if not (math.isfinite(seconds) and seconds > 0):
        raise CalibrationError(f"--seconds must be > 0, got {seconds}")
    link = open_link(connection)
    stream = None
    gt, g, st, s, ev = [], [], [], [], []
    wait_s = max(HEARTBEAT_WAIT_S, seconds)
    t_end = time.monotonic() + wait_s
    try:
        while time.monotonic() < t_end:
            msg = link.recv(min(0.1, max(0.0, t_end - time.monotonic())))
            if msg is None:
                continue
            if stream is None:
                if msg.name != "HEARTBEAT" or int(msg.fields.get("type", -1)) not in MULTIROTOR_TYPES:
                    continue
                if sysid is not None and msg.sysid != sysid:
                    continue
                stream = VehicleStream(msg.sysid, msg.compid)
                t_end = time.monotonic() + seconds          # the recording starts with the vehicle
            if msg.sysid != stream.sysid or msg.compid != stream.compid:
                continue
            for smp in stream.feed_message(msg):
                if type(smp) is GyroSample:
                    gt.append(smp.t_s)
                    g.append(np.asarray(smp.omega_rad_s, float))
                elif type(smp) is ServoSample:
                    st.append(smp.t_s)
                    s.append(np.asarray(smp.pwm_us, float))
                else:
                    ev.append(smp)
            if progress is not None and stream is not None:
                progress(1.0 - max(0.0, t_end - time.monotonic()) / seconds)
    finally:
        link.close()
    if stream is None:
        raise CalibrationError(f"{connection}: no multirotor HEARTBEAT heard in {wait_s:g} s")
    if not gt or not st:
        raise CalibrationError(f"{connection}: no {'gyro' if not gt else 'SERVO_OUTPUT_RAW'} messages in {seconds:g} s")
    arrays = SampleArrays(np.asarray(gt), np.asarray(g).reshape(-1, 3), np.asarray(st),
                          np.asarray(s).reshape(-1, 16), ev)
    veh, _, _ = apply_esc(base, stream.esc_overrides()[0])
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Flight(f"{connection}@{stamp}", sha256_arrays(arrays), arrays, veh, "link")
