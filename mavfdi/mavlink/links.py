"""Live MAVLink links, MAVLink 2 signing and encoding, over pymavlink.

Everything crosses this module as plain Python: :class:`Message` (a received
packet) and bytes (an encoded packet).
"""

from __future__ import annotations

import errno
import os
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConnectionFailed
from .dialect import mavlink2, mavutil

#: Largest UDP datagram (pymavlink's UDP_MAX_PACKET_LEN).
_UDP_MAX = 65535
#: Signing timestamps count 10 us units since 2015-01-01 (pymavlink's convention).
_SIGNING_EPOCH_UNIX_S = 1420070400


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
    """Configure MAVLink 2 signing on a pymavlink MAVLink object."""
    if not isinstance(key, (bytes, bytearray)) or len(key) != 32:
        raise ValueError("MAVLink 2 signing key must be 32 bytes")
    mav.signing.secret_key = bytes(key)
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.link_id = int(link_id)
    mav.signing.timestamp = int((max(time.time(), _SIGNING_EPOCH_UNIX_S) - _SIGNING_EPOCH_UNIX_S) * 100_000)
    mav.signing.allow_unsigned_callback = (lambda _mav, _msgid: True) if allow_unsigned else None


def _encode_with(mav: "mavlink2.MAVLink", name: str, fields: dict) -> Any:
    try:
        fn = getattr(mav, name.lower() + "_encode")
    except AttributeError:
        raise ValueError(f"unknown MAVLink message {name!r} in the ardupilotmega dialect") from None
    return fn(**{k: _as_wire(v) for k, v in fields.items()})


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

    def encode(self, name: str, **fields: Any) -> bytes:
        """One MAVLink 2 packet as bytes (signed if a key was given)."""
        return self._pack(_encode_with(self._mav, name, fields))

    def _pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256
        return buf


def encode_packet(encoder: MavEncoder, msg_name: str, /, **fields: Any) -> bytes:
    """``encoder.encode`` for messages that have a field called ``name``
    (NAMED_VALUE_FLOAT, NAMED_VALUE_INT, PARAM_EXT_*): one MAVLink 2 packet as
    bytes, signed if the encoder has a key, sequence number advanced."""
    return encoder._pack(_encode_with(encoder._mav, msg_name, fields))


# ------------------------------------------------------------------------ links
@dataclass
class Message:
    """One received MAVLink message, decoded.

    ``fields`` maps field names to values (char[] as str); ``t_wall`` is the
    local wall-clock time of reception (time.time()); ``signed`` says whether it
    carried a valid MAVLink 2 signature.  ``raw`` is pymavlink's message object
    (only for code inside this package; do not rely on it elsewhere).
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
        self.drained = True  # the last recv_batch read the socket dry
        self.conn_str = getattr(conn, "address", None)
        mav = conn.mav
        mav.robust_parsing = True
        if signing_key is not None:
            _setup_signing(mav, signing_key, link_id, allow_unsigned=not require_signing)
        self._require = require_signing
        self._signed = signing_key is not None

    @property
    def raw_datagrams(self) -> bool:
        """True for an unsigned UDP link: :meth:`recv_raw` hands out whole datagrams, so a
        receiver can frame them (:func:`~mavfdi.mavlink.framing.scan_frames`) and drop what it
        does not need before decoding anything.  A signed link checks every packet in pymavlink."""
        return self._datagram and not self._signed

    def recv_raw(self, timeout_s: float) -> bytes | None:
        """One received UDP datagram, as bytes; None when ``timeout_s`` passes without one."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            try:
                data = self._conn.recv()
            except (OSError, ConnectionError):
                data = b""
            if data:
                return bytes(data)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._conn.select(min(remaining, 0.05))

    def recv_batch(self, buf: bytearray, ends, max_datagrams: int) -> int:
        """Every datagram queued on an unsigned UDP link, without waiting, into ``buf``:
        datagram ``k`` is ``buf[ends[k - 1]:ends[k]]`` (from 0 for the first).  Returns
        how many (0: none queued).  Stops before ``buf`` could overflow or at
        ``max_datagrams``; :attr:`drained` then says whether the socket ran dry (False:
        more may be queued, read again at once).  The link keeps track of its peers as :meth:`recv_raw` does
        (pymavlink's ``mavudp.recv``), so replies still reach the sender."""
        conn = self._conn
        sock = conn.port
        view = memoryview(buf)
        room = len(buf)
        off = k = 0
        server = conn.udp_server
        addrs = set()
        last = None
        self.drained = False
        try:
            while k < max_datagrams and room - off >= _UDP_MAX:
                if server or conn.broadcast:
                    n, last = sock.recvfrom_into(view[off:], _UDP_MAX)
                    addrs.add(last)
                else:
                    n = sock.recv_into(view[off:], _UDP_MAX)
                if n:
                    off += n
                    ends[k] = off
                    k += 1
        except OSError:            # BlockingIOError: nothing more queued; ECONNREFUSED etc. as recv_raw
            self.drained = True
        if addrs:
            if server:
                now = time.time()
                conn.clients.update(addrs)
                for a in addrs:
                    conn.clients_last_alive[a] = now
            elif conn.broadcast:
                conn.last_address = last
        return k

    def wait_readable(self, timeout_s: float) -> None:
        """Block until something may be read, or ``timeout_s`` passes."""
        if timeout_s > 0:
            self._conn.select(timeout_s)

    @property
    def source_system(self) -> int:
        return self._conn.mav.srcSystem

    @property
    def source_component(self) -> int:
        return self._conn.mav.srcComponent

    def send(self, name: str, **fields: Any) -> None:
        """Encode and send one message from our source system/component."""
        self._conn.mav.send(_encode_with(self._conn.mav, name, fields))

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
    if conn_str.startswith(("udpin:", "udp:")):
        _check_port_free(conn_str)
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


def _check_port_free(conn_str: str) -> None:
    """Raise :class:`ConnectionFailed` when another program holds the UDP port ``conn_str``
    would listen on.  pymavlink binds its listening socket with SO_REUSEADDR, and on Linux two
    sockets that both set it share the port: the second binds without complaint and the
    datagrams go to one of them, so a second monitor would hear nothing, silently.  A bind
    without SO_REUSEADDR fails while anyone holds the port; the probe is closed at once."""
    host, _, port = conn_str.split(":", 1)[1].rpartition(":")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, int(port)))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise ConnectionFailed(f"{conn_str}: port already in use by another program") from None
        # anything else (a host that is not ours, a port we may not bind) is for pymavlink to report
    finally:
        probe.close()


def _is_loopback(host: str) -> bool:
    return host == "localhost" or host.startswith("127.")
