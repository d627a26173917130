"""Gyro and servo payloads decoded in compiled code: the array form of
:func:`~mavfdi.mavlink.stream.gyro_record` / :func:`~mavfdi.mavlink.stream.servo_record`.

The same rules, units and filters as those per-message functions (which
decode pymavlink's message objects), applied to payload bytes as on the wire
(zero-padded back to the message's length), with byte offsets taken from the
dialect's layouts (:func:`~mavfdi.mavlink.msgdefs.payload_dtype`).  Used by the
.tlog fast reader (whole logs, :func:`gyro_columns` / :func:`servo_columns`) and by
the live monitor's datagram batches (:func:`gyro_into` / :func:`servo_into`, one
frame at a time inside its compiled scanner).  ``tests/test_mavlink_stream.py``
holds both forms to each other.
"""

from __future__ import annotations

import numpy as np

from .framing import _njit
from .msgdefs import payload_dtype
from .stream import GYRO_PRIORITY, SERVO_FIELDS

# A gyro layout row: offsets of the time field and of x, y, z, and how to read them.
G_TIME, G_TIME_LEN, G_TIME_MULT, G_X, G_Y, G_Z, G_FLOAT, G_ID, G_FU = range(9)


def _gyro_layout(name: str) -> np.ndarray:
    dt = payload_dtype(name)

    def off(f: str) -> int:
        return int(dt.fields[f][1])

    if name == "HIGHRES_IMU":        # rad/s float; id 0 only; gyro bits 0x38 of fields_updated
        row = (off("time_usec"), 8, 1, off("xgyro"), off("ygyro"), off("zgyro"), 1, off("id"),
               off("fields_updated"))
    elif name == "ATTITUDE":         # rad/s float, time_boot_ms
        row = (off("time_boot_ms"), 4, 1000, off("rollspeed"), off("pitchspeed"), off("yawspeed"), 1, -1, -1)
    elif name == "RAW_IMU":          # mrad/s int16, time_usec; id 0 only
        row = (off("time_usec"), 8, 1, off("xgyro"), off("ygyro"), off("zgyro"), 0, off("id"), -1)
    else:                            # SCALED_IMU*: mrad/s int16, time_boot_ms
        row = (off("time_boot_ms"), 4, 1000, off("xgyro"), off("ygyro"), off("zgyro"), 0, -1, -1)
    return np.array(row, np.int64)


#: message name -> its gyro layout row
GYRO_LAYOUT: dict[str, np.ndarray] = {n: _gyro_layout(n) for n in GYRO_PRIORITY}
_SERVO_DT = payload_dtype("SERVO_OUTPUT_RAW")
#: SERVO_OUTPUT_RAW: offsets of time_usec, port, servo1_raw .. servo16_raw
SERVO_LAYOUT = np.array([_SERVO_DT.fields["time_usec"][1], _SERVO_DT.fields["port"][1]]
                        + [_SERVO_DT.fields[f][1] for f in SERVO_FIELDS], np.int64)
#: Bytes a zero-padded payload row needs for any of these messages.
ROW_BYTES = max([payload_dtype(n).itemsize for n in GYRO_PRIORITY] + [_SERVO_DT.itemsize])


@_njit(cache=True)
def _uint(row, o, nbytes):  # pragma: no cover - compiled
    v = np.uint64(0)
    for k in range(nbytes):
        v |= np.uint64(row[o + k]) << np.uint64(8 * k)
    return v


@_njit(cache=True)
def _f32(row, o, scratch):  # pragma: no cover - compiled
    scratch[0] = np.uint32(_uint(row, o, 4))
    return np.float64(scratch.view(np.float32)[0])


@_njit(cache=True)
def _i16(row, o):  # pragma: no cover - compiled
    v = np.int64(_uint(row, o, 2))
    return v - 65536 if v >= 32768 else v


@_njit(cache=True)
def gyro_into(row, lay, scratch, keep, boot, xyz, j):  # pragma: no cover - compiled
    """Decode one zero-padded gyro payload ``row`` (layout ``lay``) into ``keep[j]``,
    ``boot[j]`` (us, int64 as numpy casts it) and ``xyz[j]`` (rad/s)."""
    ok = True
    if lay[G_ID] >= 0 and row[lay[G_ID]] != 0:
        ok = False
    if lay[G_FU] >= 0:
        fu = np.int64(_uint(row, lay[G_FU], 2))
        if fu != 0 and (fu & 0x38) == 0:
            ok = False
    keep[j] = ok
    if lay[G_TIME_LEN] == 8:
        boot[j] = np.int64(_uint(row, lay[G_TIME], 8))
    else:
        boot[j] = np.int64(_uint(row, lay[G_TIME], 4)) * lay[G_TIME_MULT]
    for a in range(3):
        o = lay[G_X + a]
        if lay[G_FLOAT] == 1:
            xyz[j, a] = _f32(row, o, scratch)
        else:
            xyz[j, a] = np.float64(_i16(row, o)) / 1000.0


@_njit(cache=True)
def servo_into(row, lay, keep, raw, pwm, j):  # pragma: no cover - compiled
    """Decode one zero-padded SERVO_OUTPUT_RAW payload ``row`` into ``keep[j]`` (port 0),
    ``raw[j]`` (time_usec as sent) and ``pwm[j]`` (16 outputs, us)."""
    raw[j] = np.int64(_uint(row, lay[0], 4))
    keep[j] = row[lay[1]] == 0
    for a in range(16):
        pwm[j, a] = np.int64(_uint(row, lay[2 + a], 2))


@_njit(cache=True)
def _gyro_rows(pm, lay):  # pragma: no cover - compiled
    k = pm.shape[0]
    keep = np.zeros(k, np.bool_)
    boot = np.zeros(k, np.int64)
    xyz = np.zeros((k, 3))
    scratch = np.zeros(1, np.uint32)
    for j in range(k):
        gyro_into(pm[j], lay, scratch, keep, boot, xyz, j)
    return keep, boot, xyz


@_njit(cache=True)
def _servo_rows(pm, lay):  # pragma: no cover - compiled
    k = pm.shape[0]
    keep = np.zeros(k, np.bool_)
    raw = np.zeros(k, np.int64)
    pwm = np.zeros((k, 16), np.int64)
    for j in range(k):
        servo_into(pm[j], lay, keep, raw, pwm, j)
    return keep, raw, pwm


def _bytes(pl: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(pl).view(np.uint8).reshape(len(pl), pl.dtype.itemsize)


def gyro_columns(name: str, pl: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~mavfdi.mavlink.stream.gyro_record` over a structured array of payloads of
    message ``name`` (:func:`~mavfdi.mavlink.msgdefs.payload_dtype`): ``(keep, boot_us,
    x, y, z)``, ``keep`` False where gyro_record gives None."""
    keep, boot, xyz = _gyro_rows(_bytes(pl), GYRO_LAYOUT[name])
    return keep, boot, xyz[:, 0], xyz[:, 1], xyz[:, 2]


def servo_columns(pl: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~mavfdi.mavlink.stream.servo_record` over a structured array of
    SERVO_OUTPUT_RAW payloads: ``(keep, raw_us, pwm (N, 16) int64)``."""
    return _servo_rows(_bytes(pl), SERVO_LAYOUT)


class _EscFields:
    """The ``rpm`` of one ESC_TELEMETRY_x_TO_y payload (what :func:`~mavfdi.mavlink.stream.esc_record` reads)."""

    __slots__ = ("rpm",)

    def __init__(self, rpm) -> None:
        self.rpm = rpm


def esc_decoder(name: str):
    """A decoder of an ESC_TELEMETRY_x_TO_y payload (as on the wire: MAVLink 2 may drop
    trailing zero bytes) into an object with its ``rpm`` (four uint16): the live path's
    form of the tlog reader's column (the message has array fields, which
    :func:`~mavfdi.mavlink.dialect.payload_decoder`'s named tuples do not take)."""
    dt = payload_dtype(name)
    size = dt.itemsize
    pad = bytes(size)

    def decode(payload: bytes):
        if len(payload) < size:
            payload = bytes(payload) + pad[len(payload):]
        row = np.frombuffer(payload[:size], dtype=dt)[0]
        return _EscFields(tuple(int(x) for x in row["rpm"]))

    return decode
