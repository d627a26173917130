"""The one I/O module over pymavlink: links, MAVLink encoding, .tlog and dataflash logs.

No other module in mavfdi imports pymavlink.  Everything crosses this boundary
as plain Python: :class:`Message` (a received packet), bytes (an encoded
packet) and the sample types of :mod:`mavfdi.samples`.

pymavlink picks its dialect and protocol version from environment variables at
import time (``MAVLINK_DIALECT``, ``MAVLINK20``).  We force MAVLink 2 and the
``ardupilotmega`` dialect before the first import and call
``mavutil.set_dialect`` in case someone imported it earlier, so the user's
environment cannot change what we speak.
"""

from __future__ import annotations

import os
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "ardupilotmega"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

mavutil.set_dialect("ardupilotmega")

from .errors import ConnectionFailed, LogError  # noqa: E402

#: The dialect module every encoder and parser in mavfdi uses.
DIALECT = mavlink2


def _as_wire(value: Any) -> Any:
    """pymavlink wants bytes for char[] fields; accept str for convenience."""
    if isinstance(value, str):
        return value.encode("utf-8")
    return value


def _new_parser(source_system: int = 0, source_component: int = 0) -> "mavlink2.MAVLink":
    mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    return mav


def _setup_signing(mav: "mavlink2.MAVLink", key: bytes, link_id: int, *, sign_outgoing: bool = True,
                   allow_unsigned: bool = True) -> None:
    """Configure MAVLink 2 signing on a pymavlink MAVLink object.

    The timestamp is pymavlink's convention: 10 us units since 2015-01-01.
    """
    if not isinstance(key, (bytes, bytearray)) or len(key) != 32:
        raise ValueError("MAVLink 2 signing key must be 32 bytes")
    mav.signing.secret_key = bytes(key)
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.link_id = int(link_id)
    mav.signing.timestamp = int((max(time.time(), 1420070400) - 1420070400) * 100_000)
    mav.signing.allow_unsigned_callback = (lambda _mav, _msgid: True) if allow_unsigned else None


# --------------------------------------------------------------------- writing
class MavEncoder:
    """Encode MAVLink 2 packets (ardupilotmega dialect) from a name and fields.

    ``MavEncoder(1, 1).encode("HEARTBEAT", type=2, autopilot=3, base_mode=0,
    custom_mode=0, system_status=4)`` -> bytes.  Fields are pymavlink's
    ``*_encode`` keyword arguments; str values of char[] fields are encoded as
    UTF-8.  With ``signing_key`` (32 bytes) every packet is signed on
    ``link_id``.  The sequence number increments per packet.
    """

    def __init__(self, source_system: int, source_component: int,
                 signing_key: bytes | None = None, link_id: int = 0) -> None:
        self._mav = _new_parser(source_system, source_component)
        if signing_key is not None:
            _setup_signing(self._mav, signing_key, link_id)

    @property
    def source_system(self) -> int:
        return self._mav.srcSystem

    @property
    def source_component(self) -> int:
        return self._mav.srcComponent

    def message(self, name: str, **fields: Any):
        """The pymavlink message object (internal use; keeps pymavlink inside this module)."""
        try:
            fn = getattr(self._mav, name.lower() + "_encode")
        except AttributeError:
            raise ValueError(f"unknown MAVLink message {name!r} in the ardupilotmega dialect") from None
        return fn(**{k: _as_wire(v) for k, v in fields.items()})

    def encode(self, name: str, **fields: Any) -> bytes:
        """One MAVLink 2 packet as bytes (signed if a key was given)."""
        msg = self.message(name, **fields)
        buf = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256
        return buf


class TlogWriter:
    """Write a .tlog: each record is an 8-byte big-endian uint64 of unix time in
    microseconds followed by the raw MAVLink packet (MAVProxy / QGC format).

    Use as a context manager::

        with TlogWriter("flight.tlog") as w:
            w.write(t_unix_s, packet)
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._f = open(self.path, "wb")

    def write(self, t_unix_s: float, packet: bytes) -> None:
        us = int(round(t_unix_s * 1e6))
        if us < 0:
            raise ValueError("tlog time must be >= 0")
        self._f.write(struct.pack(">Q", us) + bytes(packet))

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------ links
@dataclass
class Message:
    """One received MAVLink message, decoded.

    ``fields`` maps field names to values (char[] as str); ``t_wall`` is the
    local wall-clock time of reception (time.time()); ``signed`` says whether it
    carried a valid MAVLink 2 signature.  ``raw`` is pymavlink's message object
    (only for code inside this module; do not rely on it elsewhere).
    """

    name: str
    sysid: int
    compid: int
    fields: dict
    t_wall: float
    signed: bool = False
    msgid: int = -1
    raw: Any = field(default=None, repr=False, compare=False)


def message_from_pymavlink(m: Any, t_wall: float | None = None) -> Message:
    """Wrap a pymavlink message as a :class:`Message`."""
    d = m.to_dict()
    d.pop("mavpackettype", None)
    return Message(
        name=m.get_type(),
        sysid=m.get_srcSystem(),
        compid=m.get_srcComponent(),
        fields=d,
        t_wall=time.time() if t_wall is None else t_wall,
        signed=bool(m.get_signed()),
        msgid=m.get_msgId(),
        raw=m,
    )


def parse_packets(data: bytes, signing_key: bytes | None = None,
                  require_signing: bool = False) -> list[Message]:
    """Decode every good MAVLink packet in ``data`` (bad CRC / garbage skipped).

    With ``require_signing`` only validly signed packets are returned.
    """
    mav = _new_parser()
    if signing_key is not None:
        _setup_signing(mav, signing_key, 0, allow_unsigned=not require_signing)
    out = []
    for m in mav.parse_buffer(bytes(data)) or []:
        if m.get_type() == "BAD_DATA" or (require_signing and not m.get_signed()):
            continue
        out.append(message_from_pymavlink(m))
    return out


_CONN_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


def _check_conn_str(conn_str: str) -> None:
    if not isinstance(conn_str, str) or not conn_str.strip():
        raise ConnectionFailed("connection string is empty; use e.g. udpin:127.0.0.1:14550 or /dev/ttyUSB0,57600")
    if conn_str.startswith(_CONN_PREFIXES):
        rest = conn_str.split(":", 1)[1]
        host, sep, port = rest.rpartition(":")
        if not sep or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConnectionFailed(
                f"connection {conn_str!r}: expected {conn_str.split(':', 1)[0]}:HOST:PORT with a port 1..65535")
        return
    if ":" in conn_str.split(",")[0] and not conn_str.startswith("/"):
        raise ConnectionFailed(
            f"connection {conn_str!r}: unknown kind; use udpin:, udpout:, tcp:, tcpin: or a serial device")


class Link:
    """A live MAVLink connection (UDP, TCP or serial) via pymavlink's mavutil.

    ``recv(timeout_s)`` returns a :class:`Message` or ``None`` only on timeout.
    With a signing key, everything sent is signed; with ``require_signing``,
    unsigned or badly signed input is dropped (counted in ``rejected``).
    """

    def __init__(self, conn: Any, signing_key: bytes | None, require_signing: bool, link_id: int = 0) -> None:
        self._conn = conn
        self._pending: list = []
        self._datagram = isinstance(conn, mavutil.mavudp)
        self.rejected = 0  # packets dropped for missing / bad signature
        self.bad = 0  # packets dropped for bad CRC / garbage
        self.conn_str = getattr(conn, "address", None)
        mav = conn.mav
        mav.robust_parsing = True
        if signing_key is not None:
            _setup_signing(mav, signing_key, link_id, allow_unsigned=not require_signing)
        self._require = require_signing
        self._encoder_mav = mav

    @property
    def source_system(self) -> int:
        return self._conn.mav.srcSystem

    @property
    def source_component(self) -> int:
        return self._conn.mav.srcComponent

    def send(self, name: str, **fields: Any) -> None:
        """Encode and send one message from our source system/component."""
        try:
            fn = getattr(self._conn.mav, name.lower() + "_encode")
        except AttributeError:
            raise ValueError(f"unknown MAVLink message {name!r} in the ardupilotmega dialect") from None
        msg = fn(**{k: _as_wire(v) for k, v in fields.items()})
        self._conn.mav.send(msg)

    def send_bytes(self, data: bytes) -> None:
        """Send an already encoded packet as is."""
        self._conn.write(bytes(data))

    def _take(self, m: Any) -> Message | None:
        t = m.get_type()
        if t == "BAD_DATA":
            reason = getattr(m, "reason", "")
            if "signature" in reason:
                self.rejected += 1
            else:
                self.bad += 1
            return None
        if self._require and not m.get_signed():
            self.rejected += 1
            return None
        return message_from_pymavlink(m)

    def recv(self, timeout_s: float) -> Message | None:
        """The next good message, or None when ``timeout_s`` passes without one."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            while self._pending:
                msg = self._take(self._pending.pop(0))
                if msg is not None:
                    return msg
            if self._datagram:
                # On UDP a packet never spans datagrams, so bytes pymavlink still
                # holds from the last one are either whole packets or junk (a
                # lying length field would otherwise swallow the next datagrams).
                mav = self._conn.mav
                if mav.buf_len():
                    self._pending.extend(mav.parse_buffer(b"") or [])
                    if self._pending:
                        continue
                    if mav.buf_len():
                        mav.buf = bytearray()
                        mav.buf_index = 0
                        self.bad += 1
            try:
                m = self._conn.recv_msg()
            except mavlink2.MAVError:
                self.bad += 1
                m = None
            except (OSError, ConnectionError):
                m = None
            if m is not None:
                msg = self._take(m)
                if msg is not None:
                    return msg
                # pymavlink may hold more complete packets in its buffer
                more = self._conn.mav.parse_buffer(b"") or []
                self._pending.extend(more)
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._conn.select(min(remaining, 0.05))

    def close(self) -> None:
        try:
            self._conn.close()
        except Exception:  # noqa: BLE001 - closing must never raise
            pass

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_link(conn_str: str, source_system: int = 1, source_component: int = 191,
              signing_key: bytes | None = None, require_signing: bool = False,
              baud: int | None = None, link_id: int = 0) -> Link:
    """Open a live MAVLink connection.

    ``conn_str`` is anything mavutil accepts for a live link: ``udpin:HOST:PORT``
    (listen), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a
    serial device ``/dev/ttyUSB0`` with ``,BAUD`` or ``baud=``.  The string is
    passed through as given: we never widen a bind address ourselves.

    Raises :class:`ConnectionFailed` with one line on a bad string or an
    unopenable port.
    """
    _check_conn_str(conn_str)
    if require_signing and signing_key is None:
        raise ConnectionFailed("require_signing needs a signing key")
    device = conn_str
    kw: dict[str, Any] = {}
    if not conn_str.startswith(_CONN_PREFIXES):
        if "," in conn_str:
            device, _, b = conn_str.partition(",")
            if not b.isdigit():
                raise ConnectionFailed(f"connection {conn_str!r}: baud rate {b!r} is not a number")
            kw["baud"] = int(b)
        if baud is not None:
            kw["baud"] = int(baud)
        if os.path.isfile(device) or device.lower().endswith((".tlog", ".bin", ".log")):
            raise ConnectionFailed(f"connection {conn_str!r} is a file; use read_log() / 'mavfdi analyze' for logs")
        if not os.path.exists(device):
            raise ConnectionFailed(f"connection {conn_str!r}: no such serial device")
    try:
        conn = mavutil.mavlink_connection(device, source_system=source_system,
                                          source_component=source_component, **kw)
    except Exception as exc:  # noqa: BLE001 - pymavlink raises many kinds
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConnectionFailed(f"connection {conn_str!r} failed: {detail}") from None
    if conn_str.startswith(("udpin:", "udpout:", "udp:")):  # 1 MiB: the 208 kB default holds ~25 ms of a 10k msg/s flood
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    if conn_str.startswith("udpout:") and _is_loopback(conn_str.split(":")[1]):
        # An unbound sending socket is bound by the kernel to every interface on
        # its first send, so replies could come from anywhere: to a loopback
        # peer, bind to loopback ourselves.
        try:
            conn.port.bind(("127.0.0.1", 0))
        except OSError:
            pass
    return Link(conn, signing_key, require_signing, link_id=link_id)


def _is_loopback(host: str) -> bool:
    return host == "localhost" or host.startswith("127.")


# =============================================================================
# Reading: message -> sample conversion (shared by live links and log files)
# =============================================================================
#
# Every path (live link, .tlog reference path, .tlog fast path) turns a message
# into the same small "record" first (``_gyro_record`` / ``_servo_record``:
# plain ints and floats), and every record goes through the same clock
# (:class:`_Clock`).  The fast path only replaces *how* records are decoded
# (numpy over the tlog framing instead of pymavlink objects) and, when a log is
# clean, applies the clock's arithmetic to whole arrays; a test asserts both
# give identical samples.

import math  # noqa: E402
from collections import Counter  # noqa: E402
from typing import Callable, Iterable  # noqa: E402

import numpy as np  # noqa: E402

from .samples import (ArmedSample, ClockReset, GyroSample, ParamSample,  # noqa: E402
                      SampleArrays, ServoSample)
from .vehicle import Vehicle  # noqa: E402

#: Gyro sources in priority order (first present wins).
GYRO_PRIORITY: tuple[str, ...] = ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3",
                                  "RAW_IMU", "ATTITUDE")
SERVO_MESSAGE = "SERVO_OUTPUT_RAW"
#: The only message types the readers decode.
WANTED: tuple[str, ...] = GYRO_PRIORITY + (SERVO_MESSAGE, "HEARTBEAT", "PARAM_VALUE")

#: MAV_TYPE values of multirotors (MAV_TYPE_QUADROTOR, COAXIAL, HEXAROTOR,
#: OCTOROTOR, TRICOPTER, DODECAROTOR, DECAROTOR, GENERIC_MULTIROTOR).
MULTIROTOR_TYPES = frozenset({2, 3, 13, 14, 15, 29, 35, 43})
#: HEARTBEAT types that are never a vehicle (GCS, onboard controller, gimbal,
#: ADSB, camera, ODID, battery, parachute, log, OSD, IMU, GPS, winch, servo,
#: charging station, FLARM, illuminator, gripper, antenna tracker).
NOT_VEHICLE_TYPES = frozenset({5, 6, 18, 26, 27, 30, 31, 32, 33, 34, 36, 37, 38, 39, 40, 41, 42, 44, 48})
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_SAFETY_ARMED = 128

#: ArduPilot MOT_* parameter -> EscMap field.
MOT_PARAMS = {
    "MOT_PWM_MIN": "pwm_min",
    "MOT_PWM_MAX": "pwm_max",
    "MOT_SPIN_MIN": "spin_min",
    "MOT_SPIN_MAX": "spin_max",
    "MOT_THST_EXPO": "thrust_expo",
}
_PARAMS_KEPT = frozenset(MOT_PARAMS) | {"RC3_MIN", "RC3_MAX"}

# Clock rules (see :class:`_Clock`).
RESET_BACK_US = 500_000  # a clock going back more than this is a reset (reboot)
RESET_GAP_S = 1.0  # gap inserted after a reset: > 0.5 s, so downstream sees stale data
SERVO_WAIT_S = 2.0  # servo waits this long (header time) for a gyro clock reference
SERVO_AHEAD_US = 1_000_000  # servo may not run ahead of the gyro clock by more than this
_U32 = 1 << 32
_U31 = 1 << 31


def _i64(x: int) -> int:
    """A uint64 field as int64, wrapping as numpy's ``astype(np.int64)`` does (the
    fast path's cast), so an absurd ``time_usec`` is one bad record, not an overflow."""
    return x - (1 << 64) if x >= (1 << 63) else x


def _gyro_record(name: str, m: Any) -> tuple[int, float, float, float] | None:
    """(boot_us, x, y, z rad/s FRD) of one gyro message, or None if it carries no gyro.

    Units and scaling:

    * HIGHRES_IMU x/y/zgyro: rad/s (float).  Only ``id`` 0; skipped when
      ``fields_updated`` is non-zero but has none of the gyro bits (0x38).
    * SCALED_IMU, SCALED_IMU2, SCALED_IMU3 x/y/zgyro: mrad/s (int16) / 1000.
    * RAW_IMU x/y/zgyro: the spec says "raw sensor units"; we assume what
      ArduPilot sends (``gyro * 1000``, i.e. mrad/s) and divide by 1000.
      Only ``id`` 0.
    * ATTITUDE roll/pitch/yawspeed: rad/s (the autopilot's filtered rates).

    Time is the vehicle boot clock in microseconds (``time_usec`` or
    ``time_boot_ms * 1000``).
    """
    if name == "HIGHRES_IMU":
        if m.id != 0:
            return None
        fu = m.fields_updated
        if fu != 0 and not fu & 0x38:
            return None
        return _i64(int(m.time_usec)), float(m.xgyro), float(m.ygyro), float(m.zgyro)
    if name == "ATTITUDE":
        return int(m.time_boot_ms) * 1000, float(m.rollspeed), float(m.pitchspeed), float(m.yawspeed)
    if name == "RAW_IMU":
        if m.id != 0:
            return None
        return _i64(int(m.time_usec)), m.xgyro / 1000.0, m.ygyro / 1000.0, m.zgyro / 1000.0
    # SCALED_IMU, SCALED_IMU2, SCALED_IMU3
    return int(m.time_boot_ms) * 1000, m.xgyro / 1000.0, m.ygyro / 1000.0, m.zgyro / 1000.0


_SERVO_FIELDS = tuple(f"servo{i}_raw" for i in range(1, 17))


def _servo_record(m: Any) -> tuple[int, tuple[int, ...]] | None:
    """(time_usec as sent: uint32 us, 16 PWM values in us) or None for port != 0.

    Only port 0 (outputs 1..16 in MAVLink 2) is used; ArduPilot and PX4 put the
    main outputs there.
    """
    if m.port != 0:
        return None
    return int(m.time_usec), tuple(int(getattr(m, f)) for f in _SERVO_FIELDS)


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """A HEARTBEAT that may come from a vehicle (not a GCS, companion, gimbal...)."""
    return mav_type not in NOT_VEHICLE_TYPES and autopilot != MAV_AUTOPILOT_INVALID


def esc_overrides_from_params(params: dict[str, float]) -> tuple[dict[str, float], list[str]]:
    """EscMap field overrides from MOT_* parameters, as ArduPilot applies them.

    MOT_PWM_MIN / MOT_PWM_MAX of 0 mean "use RC3_MIN / RC3_MAX".  Returns
    ``(overrides, notes)``; an inconsistent set (max <= min) is not applied
    and a note says why.
    """
    out: dict[str, float] = {}
    notes: list[str] = []
    for pname, fname in MOT_PARAMS.items():
        if pname not in params:
            continue
        v = float(params[pname])
        if not math.isfinite(v):
            notes.append(f"{pname}={v} ignored (not finite)")
            continue
        if pname in ("MOT_PWM_MIN", "MOT_PWM_MAX") and v == 0:
            rc = "RC3_MIN" if pname == "MOT_PWM_MIN" else "RC3_MAX"
            if rc in params and math.isfinite(params[rc]) and params[rc] > 0:
                v = float(params[rc])
                notes.append(f"{pname}=0: using {rc}={v:g}")
            else:
                notes.append(f"{pname}=0 and no {rc}: kept the vehicle file's value")
                continue
        out[fname] = v
    return out, notes


def _apply_esc(vehicle: Vehicle, overrides: dict[str, float]) -> tuple[Vehicle, dict[str, float], list[str]]:
    notes: list[str] = []
    if not overrides:
        return vehicle, {}, notes
    cand = vehicle.with_esc(**overrides)
    e = cand.esc
    if e.pwm_max <= e.pwm_min or e.spin_max <= e.spin_min or not -1 <= e.thrust_expo <= 1:
        notes.append(f"MOT_* parameters {overrides} are inconsistent; kept the vehicle file's ESC values")
        return vehicle, {}, notes
    return cand, dict(overrides), notes


class _Clock:
    """One monotonic output clock for one vehicle component.

    Input times are the vehicle's boot clock (message fields, microseconds);
    ``hdr_s`` is the record's reception time (tlog header / wall clock) relative
    to the log's first record and is used only to anchor each clock epoch and to
    judge the servo stream's uint32 wrap.

    Output time of a sample = ``anchor_out + (boot_us - anchor_boot_us) / 1e6``
    within an epoch.  The first epoch is anchored at the header time of its
    first sample; a reset (any stream going back more than 0.5 s: a reboot, a
    restarted time_boot_ms) starts a new epoch anchored at
    ``max(header time, last output + 1 s)``, emits a :class:`ClockReset`, and so
    keeps output times increasing with a gap longer than the stale limit.

    Within a stream (gyro, servo) a sample at or before the previous one is an
    out-of-order or duplicated record and is dropped (counted).

    SERVO_OUTPUT_RAW.time_usec is uint32 (wraps every 71.6 min).  It is unwrapped
    against the latest gyro time (same boot clock): ``k = round((gyro - raw) /
    2^32)``.  A servo sample before the epoch's first gyro sample waits (is
    dropped) for up to 2 s of header time; after that the servo stream carries
    the clock alone and unwraps against itself.  A servo time more than 1 s
    ahead of the gyro clock (allowing for header time elapsed) is dropped.
    """

    def __init__(self, servo_wraps: bool = True) -> None:
        self.servo_wraps = servo_wraps
        self.skipped: Counter = Counter()
        self.last_out: float | None = None
        self.n_resets = 0
        self._pending_reason: str | None = None
        self._new_epoch_state()

    def _new_epoch_state(self) -> None:
        self.anchor_boot: int | None = None
        self.anchor_out: float = 0.0
        self.boot_max: int | None = None
        self.last_gyro: int | None = None
        self.last_servo: int | None = None
        self.gyro_ref: int | None = None
        self.gyro_ref_hdr: float = 0.0
        self.servo_first_hdr: float | None = None
        self.servo_alone = False
        self.servo_k = 0
        self.servo_last_raw: int | None = None

    def _reset(self, boot_us: int) -> None:
        back = (self.boot_max - boot_us) / 1e6
        self._pending_reason = f"vehicle clock went back {back:.3f} s (reboot or reset)"
        self.n_resets += 1
        self._new_epoch_state()

    def _place(self, hdr_s: float, boot_us: int, stream: str, out: list) -> float | None:
        """Common part: reset check, anchoring, per-stream order, output time."""
        if self.boot_max is not None and boot_us < self.boot_max - RESET_BACK_US:
            self._reset(boot_us)
        if self.anchor_boot is None:
            if self.last_out is None:
                self.anchor_out = hdr_s
            else:
                self.anchor_out = max(hdr_s, self.last_out + RESET_GAP_S)
            self.anchor_boot = boot_us
            self.boot_max = boot_us
            if self._pending_reason is not None:
                out.append(ClockReset(self.anchor_out, self._pending_reason))
                self._pending_reason = None
        last = self.last_gyro if stream == "gyro" else self.last_servo
        if last is not None and boot_us <= last:
            self.skipped["out_of_order"] += 1
            return None
        if stream == "gyro":
            self.last_gyro = boot_us
            self.gyro_ref = boot_us
            self.gyro_ref_hdr = hdr_s
        else:
            self.last_servo = boot_us
        if boot_us > self.boot_max:
            self.boot_max = boot_us
        t = self.anchor_out + (boot_us - self.anchor_boot) / 1e6
        if self.last_out is None or t > self.last_out:
            self.last_out = t
        return t

    def gyro(self, hdr_s: float, boot_us: int, out: list) -> float | None:
        return self._place(hdr_s, boot_us, "gyro", out)

    def servo(self, hdr_s: float, raw_us: int, out: list) -> float | None:
        if not self.servo_wraps:
            return self._place(hdr_s, raw_us, "servo", out)
        if self.gyro_ref is not None:
            k = (self.gyro_ref - raw_us + _U31) // _U32
            value = raw_us + k * _U32
            if value - self.gyro_ref > (hdr_s - self.gyro_ref_hdr) * 1e6 + SERVO_AHEAD_US:
                self.skipped["servo_ahead_of_gyro"] += 1
                return None
            if self.boot_max is not None and value < self.boot_max - RESET_BACK_US:
                self._reset(value)  # the servo saw the reboot first: wait for the gyro
            else:
                return self._place(hdr_s, value, "servo", out)
        if not self.servo_alone:
            if self.servo_first_hdr is None:
                self.servo_first_hdr = hdr_s
            if hdr_s - self.servo_first_hdr <= SERVO_WAIT_S:
                self.skipped["servo_waiting_for_gyro_clock"] += 1
                return None
            self.servo_alone = True
        if self.servo_last_raw is not None and raw_us < self.servo_last_raw - _U31:
            self.servo_k += 1
        self.servo_last_raw = raw_us
        return self._place(hdr_s, raw_us + self.servo_k * _U32, "servo", out)

    def event_time(self, hdr_s: float) -> float:
        """Time for an untimed message (HEARTBEAT, PARAM_VALUE): the latest output time."""
        return hdr_s if self.last_out is None else self.last_out


class VehicleStream:
    """Conversion state of one vehicle (sysid, compid): clock, gyro source, armed, params.

    :meth:`feed_message` turns a live :class:`Message` into samples; the file
    readers call :meth:`feed_gyro` / :meth:`feed_servo` / :meth:`feed_heartbeat`
    / :meth:`feed_param` with the same records, so both paths share one
    conversion.  ``gyro_source`` fixes the gyro message; when None (live) the
    best source heard so far is used and a better one takes over when it
    appears.
    """

    def __init__(self, sysid: int, compid: int, gyro_source: str | None = None,
                 servo_wraps: bool = True, t0: float | None = None) -> None:
        self.sysid = sysid
        self.compid = compid
        self.gyro_source = gyro_source
        self._lock_source = gyro_source is not None
        self.clock = _Clock(servo_wraps=servo_wraps)
        self.t0 = t0  # reception time of the first record (s); times are relative to it
        self.armed: bool | None = None
        self.params: dict[str, float] = {}
        self.counts: Counter = Counter()
        self._last_event_t = 0.0  # events before the first sample sit at t = 0

    @property
    def skipped(self) -> Counter:
        return self.clock.skipped

    def _ev_t(self, hdr_s: float) -> float:
        t = max(self._last_event_t, self.clock.event_time(hdr_s))
        self._last_event_t = t
        return t

    def _note_events(self, out: list) -> None:
        for s in out:
            if isinstance(s, ClockReset):
                self._last_event_t = max(self._last_event_t, s.t_s)

    def feed_gyro(self, hdr_s: float, boot_us: int, x: float, y: float, z: float) -> list:
        out: list = []
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.clock.skipped["non_finite_gyro"] += 1
            return out
        t = self.clock.gyro(hdr_s, boot_us, out)
        self._note_events(out)
        if t is not None:
            out.append(GyroSample(t, np.array((x, y, z))))
        return out

    def feed_servo(self, hdr_s: float, raw_us: int, pwm: Iterable[int]) -> list:
        out: list = []
        t = self.clock.servo(hdr_s, raw_us, out)
        self._note_events(out)
        if t is not None:
            out.append(ServoSample(t, np.array(pwm, dtype=float)))
        return out

    def feed_heartbeat(self, hdr_s: float, base_mode: int) -> list:
        armed = bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        if armed == self.armed:
            return []
        self.armed = armed
        return [ArmedSample(self._ev_t(hdr_s), armed)]

    def feed_param(self, hdr_s: float, name: str, value: float) -> list:
        if name not in _PARAMS_KEPT or self.params.get(name) == value:
            return []
        self.params[name] = value
        return [ParamSample(self._ev_t(hdr_s), name, value)]

    def feed_message(self, msg: Message) -> list:
        """Samples from one live message of this vehicle (empty if not relevant)."""
        if self.t0 is None:
            self.t0 = msg.t_wall
        hdr = msg.t_wall - self.t0
        name = msg.name
        m = msg.raw if msg.raw is not None else _FieldsView(msg.fields)
        self.counts[name] += 1
        if name in GYRO_PRIORITY:
            if not self._lock_source:
                cur = self.gyro_source
                if cur is None or GYRO_PRIORITY.index(name) < GYRO_PRIORITY.index(cur):
                    self.gyro_source = name
            if name != self.gyro_source:
                return []
            rec = _gyro_record(name, m)
            return [] if rec is None else self.feed_gyro(hdr, *rec)
        if name == SERVO_MESSAGE:
            rec = _servo_record(m)
            return [] if rec is None else self.feed_servo(hdr, *rec)
        if name == "HEARTBEAT":
            return self.feed_heartbeat(hdr, int(m.base_mode))
        if name == "PARAM_VALUE":
            return self.feed_param(hdr, str(m.param_id), float(m.param_value))
        return []

    def esc_overrides(self) -> tuple[dict[str, float], list[str]]:
        return esc_overrides_from_params(self.params)


class _FieldsView:
    """Attribute access over a Message.fields dict (for Messages built without .raw)."""

    def __init__(self, fields: dict) -> None:
        self.__dict__.update(fields)


def message_to_samples(msg: Message, state: VehicleStream) -> list:
    """Samples from one received message, using ``state`` (one per vehicle)."""
    return state.feed_message(msg)


class LiveSource:
    """Demultiplex a live link into per-vehicle sample streams.

    Only components whose HEARTBEAT is a multirotor MAV_TYPE are vehicles
    (ground stations, companions, gimbals... are ignored); their gyro/servo
    messages before that first HEARTBEAT are ignored too.  ``sysid``
    restricts it to one vehicle.  :meth:`recv` returns ``[(sysid, sample), ...]``
    (possibly empty on timeout).
    """

    def __init__(self, link: Link, sysid: int | None = None) -> None:
        self.link = link
        self.sysid = sysid
        self.vehicles: dict[tuple[int, int], VehicleStream] = {}
        self.ignored: Counter = Counter()  # (sysid, compid) -> messages ignored
        self.t0: float | None = None

    def process(self, msg: Message) -> list[tuple[int, Any]]:
        if self.t0 is None:
            self.t0 = msg.t_wall
        key = (msg.sysid, msg.compid)
        if self.sysid is not None and msg.sysid != self.sysid:
            self.ignored[key] += 1
            return []
        st = self.vehicles.get(key)
        if st is None:
            if msg.name == "HEARTBEAT" and msg.fields.get("type") in MULTIROTOR_TYPES:
                st = self.vehicles[key] = VehicleStream(msg.sysid, msg.compid, t0=self.t0)
            else:
                self.ignored[key] += 1
                return []
        return [(msg.sysid, s) for s in st.feed_message(msg)]

    def recv(self, timeout_s: float) -> list[tuple[int, Any]]:
        msg = self.link.recv(timeout_s)
        return [] if msg is None else self.process(msg)


# =============================================================================
# Reading log files
# =============================================================================
@dataclass
class LogData:
    """Everything read from one log, for the chosen vehicle.

    ``arrays`` holds the samples (times in seconds since the log's first
    record, gyro (N, 3) rad/s FRD, servo (M, 16) us, events).  ``vehicle`` is
    the caller's vehicle with ``esc_overrides`` (from MOT_* parameters in the
    log) applied.  ``skipped`` counts what could not be used (bad CRC, garbage
    bytes, out-of-order records...).  ``missing`` names what the log lacks.
    """

    path: str
    kind: str  # "tlog" | "bin" | "log"
    arrays: SampleArrays
    vehicle: Vehicle
    gyro_source: str | None
    time_source: str
    sysid: int | None
    compid: int | None
    vehicles: dict  # candidate sysid -> {"compid", "mav_type", "messages"}
    counts: dict  # messages per type in the whole file
    skipped: dict
    esc_overrides: dict
    params: dict
    notes: list
    first_t_unix: float | None
    duration_s: float
    gyro_rate_hz: float
    servo_rate_hz: float
    fast: bool = False

    @property
    def missing(self) -> list[str]:
        out = []
        if len(self.arrays.gyro_t) == 0:
            out.append("gyro")
        if len(self.arrays.servo_t) == 0:
            out.append("servo")
        return out

    @property
    def n_resets(self) -> int:
        return sum(1 for e in self.arrays.events if isinstance(e, ClockReset))


def _check_path(path: str | os.PathLike) -> tuple[Path, str]:
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if p.is_dir():
        raise LogError(f"{p} is a directory, not a log file")
    if not p.is_file():
        raise LogError(f"{p} is not a regular file")
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise LogError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if size == 0:
        raise LogError(f"{p} is empty")
    suffix = p.suffix.lower()
    if head[:2] == b"\xa3\x95":  # dataflash binary header
        return p, "bin"
    if suffix == ".bin":
        raise LogError(f"{p} is not a dataflash log (no 0xA3 0x95 record header)")
    if suffix == ".log":
        text = head.decode("ascii", errors="replace")
        if text.startswith("FMT,") or "\nFMT," in text:
            return p, "log"
    return p, "tlog"


_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)


def _cols(**kw: Any) -> dict:
    return kw


class _Decoded:
    """Wanted records of a log, as columns (the same from both tlog decoders)."""

    def __init__(self) -> None:
        # gyro[source] / servo / heartbeat / param: dict of equal-length arrays;
        # every table has ofs (record order), hdr (s), sysid, compid.
        self.gyro: dict[str, dict] = {}
        self.servo: dict | None = None
        self.heartbeat: dict | None = None
        self.param: dict | None = None
        self.counts: dict[str, int] = {}
        self.skipped: Counter = Counter()
        self.t0: float | None = None
        self.servo_wraps = True
        self.time_source = ""
        self.notes: list[str] = []
        self.gyro_priority: tuple[str, ...] = GYRO_PRIORITY
        self.single_key: tuple[int, int] | None = None  # dataflash: one vehicle
        self.t0_unix: float | None = None


def _to_table(rows: list, names: tuple, dtypes: tuple) -> dict:
    if not rows:
        return {n: np.zeros((0,) + ((16,) if n == "pwm" else ()), dtype=d) for n, d in zip(names, dtypes)}
    cols = list(zip(*rows))
    out = {}
    for n, d, c in zip(names, dtypes, cols):
        out[n] = list(c) if d is object else np.array(c, dtype=d)
    return out


_GYRO_COLS = (("ofs", "hdr", "sysid", "compid", "boot", "x", "y", "z"),
              (np.int64, np.float64, np.int64, np.int64, np.int64, np.float64, np.float64, np.float64))
_SERVO_COLS = (("ofs", "hdr", "sysid", "compid", "raw", "pwm"),
               (np.int64, np.float64, np.int64, np.int64, np.int64, np.int64))
_HB_COLS = (("ofs", "hdr", "sysid", "compid", "type", "autopilot", "base_mode"),
            (np.int64, np.float64, np.int64, np.int64, np.int64, np.int64, np.int64))
_PARAM_COLS = (("ofs", "hdr", "sysid", "compid", "name", "value"),
               (np.int64, np.float64, np.int64, np.int64, object, np.float64))


def _decode_tlog_pymavlink(path: Path, progress: Callable[[float], None] | None) -> _Decoded:
    """Reference decoder: pymavlink's own tlog reader, ``recv_match(type=WANTED)``."""
    dec = _Decoded()
    streaming = False
    try:
        # What mavutil.mavlink_connection(path) returns for an existing file,
        # built directly so that a ':' in the path cannot turn it into a socket.
        conn = mavutil.mavmmaplog(str(path))
    except Exception as exc:  # noqa: BLE001 - pymavlink raises anything on bad files
        # mavmmaplog indexes the whole file first and gives up on some damaged
        # ones; pymavlink's sequential reader still reads what it can.
        try:
            conn = mavutil.mavlogfile(str(path))
            streaming = True
            dec.notes.append(f"pymavlink's indexed reader failed ({type(exc).__name__}); read sequentially")
        except Exception as exc2:  # noqa: BLE001
            raise LogError(f"{path}: pymavlink cannot read it ({type(exc2).__name__}: {exc2})".splitlines()[0]) from None
    try:
        if not streaming:
            offsets = getattr(conn, "offsets", {}) or {}
            dec.counts = {conn.id_to_name[k]: int(v) for k, v in conn.counts.items() if v}
            first = min((o[0] for o in offsets.values() if o), default=None)
            if first is not None:
                with open(path, "rb") as f:
                    f.seek(first)
                    (tusec,) = struct.unpack(">Q", f.read(8))
                dec.t0 = tusec * 1.0e-6
        stream_counts: Counter = Counter()
        g_rows: dict[str, list] = {n: [] for n in GYRO_PRIORITY}
        s_rows, h_rows, p_rows = [], [], []
        total = max(1, os.path.getsize(path))
        n = 0
        while True:
            try:
                m = conn.recv_match(type=list(WANTED) + ["BAD_DATA"])
            except Exception as exc:  # noqa: BLE001
                dec.notes.append(f"pymavlink stopped reading: {type(exc).__name__}: {exc}".splitlines()[0])
                break
            if m is None:
                break
            n += 1
            ofs = conn.f.tell() if streaming else conn.offset
            if progress is not None and n % 2000 == 0:
                progress(min(1.0, ofs / total))
            name = m.get_type()
            hdr = m._timestamp
            if streaming:
                stream_counts[name] += 1
                if dec.t0 is None:
                    dec.t0 = hdr
            if name == "BAD_DATA":
                dec.skipped["bad_crc"] += 1
                continue
            sysid, compid = m.get_srcSystem(), m.get_srcComponent()
            if name in g_rows:
                rec = _gyro_record(name, m)
                if rec is not None:
                    g_rows[name].append((ofs, hdr, sysid, compid) + rec)
            elif name == SERVO_MESSAGE:
                rec = _servo_record(m)
                if rec is not None:
                    s_rows.append((ofs, hdr, sysid, compid, rec[0], rec[1]))
            elif name == "HEARTBEAT":
                h_rows.append((ofs, hdr, sysid, compid, m.type, m.autopilot, m.base_mode))
            elif name == "PARAM_VALUE":
                if m.param_id in _PARAMS_KEPT:
                    p_rows.append((ofs, hdr, sysid, compid, m.param_id, float(m.param_value)))
    finally:
        conn.close()
    if streaming:
        dec.counts = {k: v for k, v in stream_counts.items() if k != "BAD_DATA"}
    dec.gyro = {k: _to_table(v, *_GYRO_COLS) for k, v in g_rows.items() if v}
    dec.servo = _to_table(s_rows, *_SERVO_COLS)
    dec.heartbeat = _to_table(h_rows, *_HB_COLS)
    dec.param = _to_table(p_rows, *_PARAM_COLS)
    dec.time_source = "message fields (time_usec / time_boot_ms, vehicle boot clock)"
    return dec


def _key_counts(dec: _Decoded) -> Counter:
    """Wanted records per (sysid, compid)."""
    c: Counter = Counter()
    tables = list(dec.gyro.values()) + [dec.servo, dec.heartbeat]
    for tb in tables:
        if tb is None or len(tb["ofs"]) == 0:
            continue
        keys = tb["sysid"] * 256 + tb["compid"]
        u, n = np.unique(keys, return_counts=True)
        for k, v in zip(u.tolist(), n.tolist()):
            c[(k // 256, k % 256)] += v
    return c


def _choose_vehicle(dec: _Decoded, sysid: int | None, path: Path) -> tuple[tuple[int, int] | None, dict, list[str]]:
    """Pick the vehicle component: multirotor HEARTBEAT > other vehicle HEARTBEAT
    > any component with gyro/servo data; most wanted records wins, then lowest id."""
    notes: list[str] = []
    if dec.single_key is not None:
        return dec.single_key, {}, notes
    counts = _key_counts(dec)
    hb = dec.heartbeat
    types: dict[tuple[int, int], tuple[int, int]] = {}
    if hb is not None:
        for s, c, t, a in zip(hb["sysid"].tolist(), hb["compid"].tolist(), hb["type"].tolist(),
                              hb["autopilot"].tolist()):
            types.setdefault((s, c), (t, a))
    data_keys = set()
    for tb in list(dec.gyro.values()) + [dec.servo]:
        if tb is not None:
            data_keys.update(zip(tb["sysid"].tolist(), tb["compid"].tolist()))
    multi = [k for k, (t, a) in types.items() if t in MULTIROTOR_TYPES]
    other = [k for k, (t, a) in types.items() if k not in multi and is_vehicle_heartbeat(t, a)]
    unknown = [k for k in data_keys if k not in types]
    cands = multi or other or unknown
    if multi == [] and other:
        notes.append("no multirotor HEARTBEAT; using a vehicle of another MAV_TYPE")
    elif not multi and not other and unknown:
        notes.append("no vehicle HEARTBEAT; chose the component that sends gyro/servo data")
    vehicles = {}
    for k in sorted(set(multi) | set(other)):
        vehicles.setdefault(k[0], {"compid": k[1], "mav_type": types[k][0], "messages": counts[k]})
    if sysid is not None:
        cands = [k for k in (multi + other + unknown) if k[0] == sysid]
        if not cands:
            heard = ", ".join(str(s) for s in sorted({k[0] for k in counts})) or "none"
            raise LogError(f"{path}: no vehicle with sysid {sysid} (heard sysids: {heard})")
    if not cands:
        return None, vehicles, notes
    best = sorted(cands, key=lambda k: (-counts[k], k))[0]
    return best, vehicles, notes


def _select(tb: dict | None, key: tuple[int, int]) -> dict | None:
    if tb is None:
        return None
    mask = (tb["sysid"] == key[0]) & (tb["compid"] == key[1])
    return {n: ([v for v, k in zip(c, mask) if k] if isinstance(c, list) else c[mask]) for n, c in tb.items()}


def _assemble_sequential(st: VehicleStream, g: dict | None, s: dict | None, h: dict | None,
                         p: dict | None, t0: float) -> tuple[SampleArrays, Counter]:
    """Feed every record, in file order, through the shared VehicleStream."""
    recs: list = []
    if g is not None:
        recs += [(o, 0, i) for i, o in enumerate(g["ofs"].tolist())]
    if s is not None:
        recs += [(o, 1, i) for i, o in enumerate(s["ofs"].tolist())]
    if h is not None:
        recs += [(o, 2, i) for i, o in enumerate(h["ofs"].tolist())]
    if p is not None:
        recs += [(o, 3, i) for i, o in enumerate(p["ofs"].tolist())]
    recs.sort()
    gt, gv, srt, sv, ev = [], [], [], [], []
    if g is not None:
        ghdr, gboot, gx, gy, gz = (g[k].tolist() for k in ("hdr", "boot", "x", "y", "z"))
    if s is not None:
        shdr, sraw, spwm = s["hdr"].tolist(), s["raw"].tolist(), s["pwm"]
    if h is not None:
        hhdr, hbm = h["hdr"].tolist(), h["base_mode"].tolist()
    if p is not None:
        phdr, pname, pval = p["hdr"].tolist(), p["name"], p["value"].tolist()
    for _, kind, i in recs:
        if kind == 0:
            out = st.feed_gyro(ghdr[i] - t0, gboot[i], gx[i], gy[i], gz[i])
        elif kind == 1:
            out = st.feed_servo(shdr[i] - t0, sraw[i], spwm[i])
        elif kind == 2:
            out = st.feed_heartbeat(hhdr[i] - t0, hbm[i])
        else:
            out = st.feed_param(phdr[i] - t0, pname[i], pval[i])
        for smp in out:
            if isinstance(smp, GyroSample):
                gt.append(smp.t_s)
                gv.append(smp.omega_rad_s)
            elif isinstance(smp, ServoSample):
                srt.append(smp.t_s)
                sv.append(smp.pwm_us)
            else:
                ev.append(smp)
    arrays = SampleArrays(
        gyro_t=np.array(gt, dtype=float), gyro=np.array(gv, dtype=float).reshape(-1, 3),
        servo_t=np.array(srt, dtype=float), servo=np.array(sv, dtype=float).reshape(-1, 16),
        events=ev)
    return arrays, st.skipped


def _rate_hz(t: np.ndarray) -> float:
    """Median sample rate (Hz) from the median interval; 0 with fewer than 2 samples."""
    if len(t) < 2:
        return 0.0
    d = np.diff(t)
    d = d[d > 0]
    if len(d) == 0:
        return 0.0
    return float(1.0 / np.median(d))


def _finish(path: Path, kind: str, dec: _Decoded, vehicle: Vehicle, sysid: int | None,
            fast: bool, vector: bool, t_unix0: float | None) -> LogData:
    key, vehicles, notes = _choose_vehicle(dec, sysid, path)
    notes = dec.notes + notes
    skipped: Counter = Counter(dec.skipped)
    gyro_source = None
    if key is None:
        arrays = SampleArrays(np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 16)), [])
        params: dict = {}
    else:
        g = None
        for name in dec.gyro_priority:
            tb = _select(dec.gyro.get(name), key)
            if tb is not None and len(tb["ofs"]):
                gyro_source, g = name, tb
                break
        s = _select(dec.servo, key)
        h = _select(dec.heartbeat, key)
        p = _select(dec.param, key)
        st = VehicleStream(key[0], key[1], gyro_source=gyro_source or "none", servo_wraps=dec.servo_wraps)
        t0 = dec.t0 if dec.t0 is not None else 0.0
        res = None
        if vector:
            res = _assemble_vector(st, g, s, h, p, t0)
        if res is None:
            res = _assemble_sequential(st, g, s, h, p, t0)
        arrays, sk = res
        skipped.update(sk)
        params = dict(st.params)
    overrides, pnotes = esc_overrides_from_params(params)
    veh, applied, anotes = _apply_esc(vehicle, overrides)
    notes += pnotes + anotes
    if applied:
        notes.append("ESC values from the log's MOT_* parameters: "
                     + ", ".join(f"{k}={v:g}" for k, v in applied.items()))
    if gyro_source is None:
        notes.append("no gyro messages (" + ", ".join(dec.gyro_priority) + ") from the vehicle")
    if len(arrays.servo_t) == 0:
        notes.append("no SERVO_OUTPUT_RAW (port 0) / RCOU from the vehicle")
    ts = [a[0] for a in (arrays.gyro_t, arrays.servo_t) if len(a)]
    te = [a[-1] for a in (arrays.gyro_t, arrays.servo_t) if len(a)]
    duration = float(max(te) - min(ts)) if ts else 0.0
    return LogData(
        path=str(path), kind=kind, arrays=arrays, vehicle=veh, gyro_source=gyro_source,
        time_source=dec.time_source, sysid=None if key is None else key[0],
        compid=None if key is None else key[1], vehicles=vehicles, counts=dict(dec.counts),
        skipped={k: int(v) for k, v in sorted(skipped.items()) if v}, esc_overrides=applied,
        params=params, notes=notes, first_t_unix=t_unix0, duration_s=duration,
        gyro_rate_hz=_rate_hz(arrays.gyro_t), servo_rate_hz=_rate_hz(arrays.servo_t), fast=fast)


def read_log(path: str | os.PathLike, vehicle: Vehicle, *, sysid: int | None = None,
             fast: bool = True, progress: Callable[[float], None] | None = None) -> LogData:
    """Read a .tlog, dataflash .bin or text dataflash .log into samples.

    Time (tlog): the vehicle's boot clock from message fields
    (HIGHRES_IMU/RAW_IMU.time_usec, SCALED_IMU*/ATTITUDE.time_boot_ms,
    SERVO_OUTPUT_RAW.time_usec unwrapped), one clock per vehicle, mapped to
    seconds since the log's first record.  We chose the message fields over the
    tlog header because the header is the ground station's *reception* time:
    radios and routers deliver packets in bursts, so header intervals jitter by
    tens of ms, while the observer differentiates body rates and needs the
    vehicle's sampling instants.  The header time is used only to place each
    clock epoch on the log's time line (see :class:`_Clock`).  Dataflash logs
    use TimeUS (or the old TimeMS).

    ``sysid`` chooses the vehicle; by default the multirotor (by HEARTBEAT
    type) with the most messages.  ``fast`` uses the numpy decoder over the tlog
    framing (identical samples to pymavlink's reader, ``fast=False``).
    ``progress(fraction)`` is called now and then.

    Raises :class:`LogError` (one line) only when nothing usable is in the
    file; a log without gyro or servo returns with ``missing`` saying so.
    """
    p, kind = _check_path(path)
    try:
        if kind == "tlog":
            dec = _decode_tlog_fast(p, progress) if fast else _decode_tlog_pymavlink(p, progress)
            if dec is None:  # the fast decoder declined: a case only pymavlink's reader defines
                dec = _decode_tlog_pymavlink(p, progress)
                fast = False
            t_unix0 = dec.t0
            if not dec.counts:
                raise LogError(f"{p}: no MAVLink messages found (not a tlog?)")
        else:
            dec = _decode_dataflash(p, kind, progress)
            t_unix0 = dec.t0_unix
            fast = False
        data = _finish(p, kind, dec, vehicle, sysid, fast, vector=fast, t_unix0=t_unix0)
    except (LogError, MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 - never a traceback for a bad file
        raise LogError(f"{p}: unreadable ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    if data.sysid is None and kind == "tlog":
        raise LogError(f"{p}: MAVLink found but no vehicle messages (no HEARTBEAT, gyro or servo)")
    if data.missing == ["gyro", "servo"]:
        what = "dataflash IMU / RCOU" if kind != "tlog" else "gyro (" + "/".join(GYRO_PRIORITY) + ") or SERVO_OUTPUT_RAW"
        who = "" if data.sysid is None else f" from vehicle sysid {data.sysid}"
        raise LogError(f"{p}: no {what} messages{who}; nothing to analyse")
    if progress is not None:
        progress(1.0)
    return data


def _decode_dataflash(path: Path, kind: str, progress) -> _Decoded:
    """Dataflash .bin / text .log via pymavlink's DFReader.

    IMU GyrX/Y/Z (rad/s, first instance only: ``I == 0`` or the plain ``IMU``
    message of old logs), RCOU C1..C14 (or old Ch1..), PARM Name/Value,
    armed from EV (Id 10 armed, 11 disarmed) or ARM.ArmState.  Time: TimeUS
    (or old TimeMS), the boot clock; no wrap.
    """
    from pymavlink import DFReader

    dec = _Decoded()
    dec.gyro_priority = ("IMU",)
    dec.single_key = (0, 0)
    dec.servo_wraps = False
    try:
        r = DFReader.DFReader_binary(str(path)) if kind == "bin" else DFReader.DFReader_text(str(path))
    except Exception as exc:  # noqa: BLE001
        raise LogError(f"{path}: not a readable dataflash log ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    g_rows, s_rows, h_rows, p_rows = [], [], [], []
    counts: Counter = Counter()
    clock_name = None
    n = 0
    last_boot = 0
    while True:
        boot_ev = None
        try:
            m = r.recv_match(type=["IMU", "RCOU", "PARM", "EV", "ARM"])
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
            boot_ev = last_boot
        if boot is not None and dec.t0 is None:
            dec.t0 = boot / 1e6
            ts = getattr(m, "_timestamp", None)
            if ts is not None and ts > 1e9:
                dec.t0_unix = float(ts)
        if name == "IMU":
            if getattr(m, "I", 0) != 0 or boot is None:
                continue
            g_rows.append((n, boot / 1e6, 0, 0, boot, float(m.GyrX), float(m.GyrY), float(m.GyrZ)))
        elif name == "RCOU":
            if boot is None:
                continue
            pwm = [0] * 16
            for i in range(16):
                v = getattr(m, f"C{i + 1}", None)
                if v is None:
                    v = getattr(m, f"Ch{i + 1}", None)
                if v is not None:
                    pwm[i] = int(v)
            s_rows.append((n, boot / 1e6, 0, 0, boot, tuple(pwm)))
        elif name == "PARM":
            pname = str(m.Name)
            if pname in _PARAMS_KEPT:
                p_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0, pname, float(m.Value)))
        elif name == "EV":
            if m.Id in (10, 11):
                h_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0, 2, 3, 128 if m.Id == 10 else 0))
        elif name == "ARM":
            h_rows.append((n, (boot if boot is not None else boot_ev) / 1e6, 0, 0, 2, 3, 128 if m.ArmState else 0))
    if n == 0:
        raise LogError(f"{path}: no IMU, RCOU or PARM messages in the dataflash log")
    dec.counts = dict(counts)
    dec.gyro = {"IMU": _to_table(g_rows, *_GYRO_COLS)} if g_rows else {}
    dec.servo = _to_table(s_rows, *_SERVO_COLS)
    dec.heartbeat = _to_table(h_rows, *_HB_COLS)
    dec.param = _to_table(p_rows, *_PARAM_COLS)
    dec.time_source = f"dataflash {clock_name or 'TimeUS'} (vehicle boot clock)"
    if dec.t0 is None:
        dec.t0 = 0.0
    return dec


# =============================================================================
# The tlog fast path: numpy/numba over the tlog framing
# =============================================================================
#
# pymavlink stays the reference (``read_log(..., fast=False)``).  The fast path
# reproduces what ``mavutil.mavlink_connection(path).recv_match(type=...)``
# does on a tlog (pymavlink's ``mavmmaplog``):
#
# * framing: at offset ``ofs`` an 8-byte header, then 0xFE (v1) or 0xFD (v2)
#   at ``ofs + 8``; otherwise skip one byte.  Records of unknown ids are
#   skipped by their length; a record of a type with an instance field whose
#   payload runs past the end stops the scan (pymavlink's rule, applied only
#   to types whose first record decoded);
# * each wanted record is checked like pymavlink's decoder: v2 incompat flags,
#   and the X.25 CRC with the message's ``crc_extra`` (from pymavlink's own
#   message classes); failures count as ``bad_crc``;
# * payloads are unpacked with numpy dtypes built from pymavlink's classes'
#   struct formats (MAVLink 2 zero-truncated payloads are zero-padded).
#
# Where pymavlink's reader does something this path does not reproduce (its
# timestamp re-scan after a bad record with a far-off header time, bytes its
# parser leaves behind after a short MAVLink 1 record, or its failure on a
# truncated first record of a type), the fast decoder declines and
# the reference path is used.  ``test_fast_path_identical_to_pymavlink`` checks
# identity on clean, corrupted, truncated, rebooting and multi-vehicle logs.

import re  # noqa: E402

try:  # numba: a well-kept JIT with on-disk caching; the framing scan is a byte loop
    from numba import njit as _njit
except ImportError:  # pragma: no cover - numba is a dependency; plain Python still works
    def _njit(*a, **k):
        def deco(f):
            return f
        return deco


@_njit(cache=True)
def _x25(data, start, end, extra):  # pragma: no cover - compiled
    crc = 0xFFFF
    for i in range(start, end):
        tmp = (data[i] ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    tmp = (extra ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@_njit(cache=True)
def _good(data, ofs, n, extra):  # pragma: no cover - compiled
    """pymavlink's decode checks for the complete record at ofs: 1 good, 0 bad."""
    m = ofs + 8
    marker = data[m]
    plen = data[m + 1]
    if marker == 0xFD:
        if data[m + 2] & 0xFE:
            return 0  # invalid incompat_flags
        hl = 10
    else:
        hl = 6
    end = m + hl + plen
    crc = data[end] | (data[end + 1] << 8)
    return 1 if crc == _x25(data, m + 1, end, extra) else 0


@_njit(cache=True)
def _scan_tlog(data, kind, crc_extra, wanted):  # pragma: no cover - compiled
    """Index a tlog like pymavlink's mavmmaplog.init_arrays.

    kind[id]: 0 unknown, 1 known, 2 known with an instance field.
    Returns (ofs, msgid, total_len, good, garbage_bytes, unknown_records,
    status, init_last_bad, init_last_good_idx); status 1 = pymavlink would fail,
    2 = pymavlink would re-scan for a timestamp while indexing.
    good[i] is computed for wanted records and first records of each type
    (-1 elsewhere).
    """
    n = data.shape[0]
    cap = n // 14 + 1
    out_ofs = np.empty(cap, np.int64)
    out_id = np.empty(cap, np.int32)
    out_len = np.empty(cap, np.int32)
    out_good = np.empty(cap, np.int8)
    seen = np.zeros(kind.shape[0], np.int8)  # 0 new, 1 seen (first bad), 2 seen (first good)
    nrec = 0
    garbage = 0
    unknown = 0
    status = 0
    init_last_bad = 0
    init_last_good = -1
    init_good_t = 0.0
    ofs = 0
    nk = kind.shape[0]
    while ofs + 8 + 6 < n:
        marker = data[ofs + 8]
        plen = data[ofs + 9]
        mlen = plen + 8
        if marker == 0xFE:
            mtype = data[ofs + 13]
            mlen += 8
            data_ofs = 14
        elif marker == 0xFD:
            if ofs + 8 + 10 > n:
                break
            mtype = data[ofs + 15] | (data[ofs + 16] << 8) | (data[ofs + 17] << 16)
            mlen += 12
            data_ofs = 18
            if data[ofs + 10] & 1:
                mlen += 13
        else:
            ofs += 1
            garbage += 1
            continue
        if mtype >= nk or kind[mtype] == 0:
            ofs += mlen
            unknown += 1
            continue
        g = -1
        if seen[mtype] == 0:
            # pymavlink parses the first record of each type while indexing
            if ofs + mlen > n:
                status = 1  # its parser returns None there and the indexer fails
                break
            ts = 0
            for b in range(8):
                ts = (ts << 8) | data[ofs + b]
            t = ts * 1.0e-6
            if init_last_bad == 1 and init_last_good >= 0 and abs(t - init_good_t) > 3 * 24 * 60 * 60:
                status = 2  # pymavlink re-scans for a timestamp here: not reproduced
                break
            g = _good(data, ofs, n, crc_extra[mtype])
            seen[mtype] = 2 if g == 1 else 1
            init_last_bad = 1 - g
            if g == 1:
                init_last_good = nrec
                init_good_t = t
        if kind[mtype] == 2 and seen[mtype] == 2:
            if ofs + data_ofs + plen > n:
                break  # truncated log
        if wanted[mtype] and g == -1 and ofs + mlen <= n:
            g = _good(data, ofs, n, crc_extra[mtype])
        out_ofs[nrec] = ofs
        out_id[nrec] = mtype
        out_len[nrec] = mlen
        out_good[nrec] = g
        nrec += 1
        ofs += mlen
    return (out_ofs[:nrec], out_id[:nrec], out_len[:nrec], out_good[:nrec], garbage, unknown,
            status, init_last_bad, init_last_good)


_DIALECT_TABLES: dict = {}


def _dialect_tables():
    """Lookup arrays from pymavlink's message classes (cached)."""
    if not _DIALECT_TABLES:
        mmap_ = mavlink2.mavlink_map
        nk = max(mmap_) + 1
        kind = np.zeros(nk, np.uint8)
        extra = np.zeros(nk, np.uint8)
        wanted = np.zeros(nk, np.bool_)
        for mid, cls in mmap_.items():
            kind[mid] = 2 if cls.instance_field is not None else 1
            extra[mid] = cls.crc_extra
        ids = {}
        for name in WANTED:
            mid = getattr(mavlink2, "MAVLINK_MSG_ID_" + name)
            wanted[mid] = True
            ids[name] = mid
        _DIALECT_TABLES.update(kind=kind, extra=extra, wanted=wanted, ids=ids,
                               names={mid: cls.msgname for mid, cls in mmap_.items()})
    return _DIALECT_TABLES


_STRUCT_NP = {"Q": "u8", "q": "i8", "I": "u4", "i": "i4", "H": "u2", "h": "i2", "B": "u1", "b": "i1",
              "f": "f4", "d": "f8", "c": "S1"}


def _payload_dtype(name: str) -> np.dtype:
    """numpy dtype of a message's wire payload, from pymavlink's class."""
    cls = mavlink2.mavlink_map[getattr(mavlink2, "MAVLINK_MSG_ID_" + name)]
    fmt = cls.unpacker.format
    fields = []
    names = list(cls.ordered_fieldnames)
    lengths = list(cls.array_lengths)
    codes = re.findall(r"(\d*)([a-zA-Z])", fmt.lstrip("<"))
    i = 0
    for rep, code in codes:
        rep = int(rep) if rep else 1
        if code == "s":
            fields.append((names[i], f"S{rep}"))
            i += 1
            continue
        L = lengths[i] if lengths[i] else 1
        if L > 1:  # an array field expands into L struct codes of one type
            fields.append((names[i], f"<{_STRUCT_NP[code]}", (L,)))
            i += 1
            continue
        for _ in range(rep):
            fields.append((names[i], "<" + _STRUCT_NP[code] if _STRUCT_NP[code] != "S1" else "S1"))
            i += 1
    dt = np.dtype(fields)
    assert dt.itemsize == cls.unpacker.size, name
    return dt


def _payloads(data: np.ndarray, ofs: np.ndarray, name: str) -> np.ndarray:
    """Structured array of the payloads of records at ``ofs`` (zero-padded like pymavlink)."""
    dt = _payload_dtype(name)
    size = dt.itemsize
    v2 = data[ofs + 8] == 0xFD
    start = ofs + np.where(v2, 18, 14)
    plen = data[ofs + 9].astype(np.int64)
    col = np.arange(size)
    idx = start[:, None] + col
    mask = col[None, :] < plen[:, None]
    buf = np.where(mask, data[np.minimum(idx, len(data) - 1)], 0).astype(np.uint8)
    return np.ascontiguousarray(buf).view(dt).reshape(-1)


def _decode_tlog_fast(path: Path, progress) -> _Decoded | None:
    """The fast decoder; None when only pymavlink's reader defines the result."""
    tb = _dialect_tables()
    data = np.fromfile(path, dtype=np.uint8)
    (ofs, mid, mlen, good, garbage, unknown, status, init_bad, init_good) = _scan_tlog(
        data, tb["kind"], tb["extra"], tb["wanted"])
    if status != 0:
        return None
    # pymavlink's parser starts each packet by reading 12 bytes after a MAVLink 2
    # packet; a decoded MAVLink 1 record shorter than that leaves bytes behind
    # that corrupt its next packets.  Only its reader defines that: decline.
    if len(ofs):
        marker = data[ofs + 8]
        short_v1 = (marker == 0xFE) & (data[ofs + 9] < 4) & (good != -1)
        if np.any(short_v1) and np.any(marker == 0xFD):
            return None
    if progress is not None:
        progress(0.5)
    dec = _Decoded()
    dec.skipped["garbage_bytes"] = int(garbage)
    dec.skipped["unknown_records"] = int(unknown)
    if len(ofs):
        last_end = int(ofs[-1] + mlen[-1])
        if last_end > len(data):
            dec.skipped["truncated_bytes"] = int(len(data) - ofs[-1])
    names = tb["names"]
    cnt = np.bincount(mid) if len(mid) else np.zeros(0, np.int64)
    dec.counts = {names[i]: int(c) for i, c in enumerate(cnt.tolist()) if c}
    hdr_all = None
    if len(ofs):
        hb = np.stack([data[ofs + k] for k in range(8)], axis=1).astype(np.uint64)
        tus = np.zeros(len(ofs), np.uint64)
        for k in range(8):
            tus = (tus << np.uint64(8)) | hb[:, k]
        hdr_all = tus.astype(np.float64) * 1.0e-6
        dec.t0 = float(hdr_all[0])
    dec.time_source = "message fields (time_usec / time_boot_ms, vehicle boot clock)"
    # the wanted records, in file order, up to the first one that runs past the end
    w = np.nonzero(tb["wanted"][mid])[0] if len(mid) else np.zeros(0, np.int64)
    complete = (ofs[w] + mlen[w]) <= len(data)
    if not np.all(complete):
        w = w[: int(np.argmin(complete)) + 1]  # pymavlink reads its header, then stops
    wgood = good[w] == 1
    # pymavlink re-scans for a timestamp when the previous wanted record was bad
    # and this header is > 3 days from the last good one: we do not copy that.
    if len(w) and not np.all(wgood):
        prev_bad = np.concatenate(([init_bad == 1], ~wgood[:-1]))
        gidx = np.where(wgood, np.arange(len(w)), -1)
        last_good = np.maximum.accumulate(np.concatenate(([-1], gidx[:-1])))
        ts_w = hdr_all[w]
        ref = np.where(last_good >= 0, ts_w[np.maximum(last_good, 0)],
                       hdr_all[init_good] if init_good >= 0 else np.nan)
        hazard = prev_bad & ~np.isnan(ref) & (np.abs(ts_w - ref) > 3 * 24 * 60 * 60)
        if np.any(hazard):
            return None
    if len(w) and not complete.all():
        w, wgood = w[:-1], wgood[:-1]  # the record cut by the end of the file
    dec.skipped["bad_crc"] = int(np.count_nonzero(~wgood))
    w = w[wgood]
    wid = mid[w]
    for name in WANTED:
        sel = w[wid == tb["ids"][name]]
        if len(sel) == 0:
            continue
        o = ofs[sel]
        pl = _payloads(data, o, name)
        v2 = data[o + 8] == 0xFD
        sysid = np.where(v2, data[o + 13], data[o + 11]).astype(np.int64)
        compid = np.where(v2, data[o + 14], data[o + 12]).astype(np.int64)
        hdr = hdr_all[sel]
        base = dict(ofs=o.astype(np.int64), hdr=hdr, sysid=sysid, compid=compid)
        if name in GYRO_PRIORITY:
            if name == "HIGHRES_IMU":
                fu = pl["fields_updated"].astype(np.int64)
                keep = (pl["id"] == 0) & ~((fu != 0) & ((fu & 0x38) == 0))
                boot = pl["time_usec"].astype(np.int64)
                xyz = [pl[f].astype(np.float64) for f in ("xgyro", "ygyro", "zgyro")]
            elif name == "ATTITUDE":
                keep = np.ones(len(o), bool)
                boot = pl["time_boot_ms"].astype(np.int64) * 1000
                xyz = [pl[f].astype(np.float64) for f in ("rollspeed", "pitchspeed", "yawspeed")]
            else:
                keep = (pl["id"] == 0) if name == "RAW_IMU" else np.ones(len(o), bool)
                tf = "time_usec" if name == "RAW_IMU" else "time_boot_ms"
                boot = pl[tf].astype(np.int64) * (1 if name == "RAW_IMU" else 1000)
                xyz = [pl[f].astype(np.float64) / 1000.0 for f in ("xgyro", "ygyro", "zgyro")]
            if not np.any(keep):
                continue
            t = {k: v[keep] for k, v in base.items()}
            t.update(boot=boot[keep], x=xyz[0][keep], y=xyz[1][keep], z=xyz[2][keep])
            dec.gyro[name] = t
        elif name == SERVO_MESSAGE:
            keep = pl["port"] == 0
            t = {k: v[keep] for k, v in base.items()}
            t["raw"] = pl["time_usec"].astype(np.int64)[keep]
            t["pwm"] = np.stack([pl[f].astype(np.int64) for f in _SERVO_FIELDS], axis=1)[keep]
            dec.servo = t
        elif name == "HEARTBEAT":
            base.update(type=pl["type"].astype(np.int64), autopilot=pl["autopilot"].astype(np.int64),
                        base_mode=pl["base_mode"].astype(np.int64))
            dec.heartbeat = base
        else:  # PARAM_VALUE
            pid = [b.split(b"\x00", 1)[0].decode("ascii", errors="replace") for b in pl["param_id"].tolist()]
            keep = np.array([x in _PARAMS_KEPT for x in pid], bool)
            t = {k: v[keep] for k, v in base.items()}
            t["name"] = [x for x, k in zip(pid, keep) if k]
            t["value"] = pl["param_value"].astype(np.float64)[keep]
            dec.param = t
    if dec.servo is None:
        dec.servo = _to_table([], *_SERVO_COLS)
    if dec.heartbeat is None:
        dec.heartbeat = _to_table([], *_HB_COLS)
    if dec.param is None:
        dec.param = _to_table([], *_PARAM_COLS)
    return dec


def _assemble_vector(st: VehicleStream, g: dict | None, s: dict | None, h: dict | None,
                     p: dict | None, t0: float) -> tuple[SampleArrays, Counter] | None:
    """:class:`_Clock` applied to whole arrays, for a clean log (one epoch, nothing
    out of order, no servo-alone stretch); None otherwise (then the record loop runs).

    Same arithmetic, same order of floating-point operations as the record loop.
    """
    if g is None or len(g["ofs"]) == 0:
        return None
    skipped: Counter = Counter()
    gx, gy, gz = g["x"], g["y"], g["z"]
    fin = np.isfinite(gx) & np.isfinite(gy) & np.isfinite(gz)
    if not np.all(fin):
        skipped["non_finite_gyro"] += int(np.count_nonzero(~fin))
        g = {k: (v[fin] if not isinstance(v, list) else v) for k, v in g.items()}
        gx, gy, gz = g["x"], g["y"], g["z"]
        if len(gx) == 0:
            return None
    g_ofs, g_boot = g["ofs"], g["boot"]
    g_hdr = g["hdr"] - t0
    if np.any(np.diff(g_boot) <= 0):
        return None
    if s is not None and len(s["ofs"]):
        s_ofs, s_raw = s["ofs"], s["raw"]
        s_hdr = s["hdr"] - t0
        idx = np.searchsorted(g_ofs, s_ofs) - 1
        before = idx < 0
        keep = ~before
        if np.any(before):
            first = s_hdr[before][0]
            if np.any(s_hdr[before] - first > SERVO_WAIT_S):
                return None
            skipped["servo_waiting_for_gyro_clock"] += int(np.count_nonzero(before))
        if st.clock.servo_wraps:
            ref = g_boot[np.maximum(idx, 0)]
            ref_hdr = g_hdr[np.maximum(idx, 0)]
            k = (ref - s_raw + _U31) // _U32
            s_val = s_raw + k * _U32
            ahead = (s_val - ref) > (s_hdr - ref_hdr) * 1e6 + SERVO_AHEAD_US
            if np.any(ahead & keep):
                return None
        else:
            if np.any(before):
                return None
            s_val = s_raw
        s_ofs, s_val, s_hdr = s_ofs[keep], s_val[keep], s_hdr[keep]
        s_pwm = s["pwm"][keep]
        if np.any(np.diff(s_val) <= 0):
            return None
    else:
        s_ofs = s_val = s_hdr = _EMPTY_I
        s_pwm = np.zeros((0, 16), np.int64)
    # merged record order of accepted samples; no clock may go back > 0.5 s
    m_ofs = np.concatenate((g_ofs, s_ofs))
    m_val = np.concatenate((g_boot, s_val))
    order = np.argsort(m_ofs, kind="stable")
    mv = m_val[order]
    run_max = np.maximum.accumulate(mv)
    if len(mv) > 1 and np.any(mv[1:] < run_max[:-1] - RESET_BACK_US):
        return None
    first = order[0]
    anchor_out = float(np.concatenate((g_hdr, s_hdr))[first])
    anchor_boot = int(mv[0])
    g_t = anchor_out + (g_boot - anchor_boot) / 1e6
    s_t = anchor_out + (s_val - anchor_boot) / 1e6
    m_t = np.concatenate((g_t, s_t))[order]
    last_out = np.maximum.accumulate(m_t)
    m_sorted_ofs = m_ofs[order]
    # events (few): the shared code, with the clock's "latest output" set per record
    ev: list = []
    recs = []
    if h is not None:
        recs += [(o, 2, i) for i, o in enumerate(h["ofs"].tolist())]
    if p is not None:
        recs += [(o, 3, i) for i, o in enumerate(p["ofs"].tolist())]
    recs.sort()
    for o, kind, i in recs:
        j = int(np.searchsorted(m_sorted_ofs, o)) - 1
        st.clock.last_out = None if j < 0 else float(last_out[j])
        if kind == 2:
            ev += st.feed_heartbeat(float(h["hdr"][i]) - t0, int(h["base_mode"][i]))
        else:
            ev += st.feed_param(float(p["hdr"][i]) - t0, p["name"][i], float(p["value"][i]))
    arrays = SampleArrays(gyro_t=g_t, gyro=np.column_stack((gx, gy, gz)).astype(float),
                          servo_t=s_t.astype(float), servo=s_pwm.astype(float).reshape(-1, 16), events=ev)
    return arrays, skipped


# --- live monitor side
def encode_packet(encoder: MavEncoder, msg_name: str, /, **fields: Any) -> bytes:
    """``encoder.encode`` for messages that have a field called ``name``
    (NAMED_VALUE_FLOAT, NAMED_VALUE_INT, PARAM_EXT_*): one MAVLink 2 packet as
    bytes, signed if the encoder has a key, sequence number advanced."""
    try:
        fn = getattr(encoder._mav, msg_name.lower() + "_encode")
    except AttributeError:
        raise ValueError(f"unknown MAVLink message {msg_name!r} in the ardupilotmega dialect") from None
    msg = fn(**{k: _as_wire(v) for k, v in fields.items()})
    buf = bytes(msg.pack(encoder._mav))
    encoder._mav.seq = (encoder._mav.seq + 1) % 256
    return buf
