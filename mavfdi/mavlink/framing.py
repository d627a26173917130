"""MAVLink packet and .tlog record framing, and the X.25 CRC: the one implementation every
reader and writer in mavfdi uses (the tlog fast scanner, the datagram/frame iterator, the
simulator's tlog splitter, the tests' fuzzer and packet builder).

Wire format (MAVLink 1 and 2, https://mavlink.io/en/guide/serialization.html)::

    MAVLink 1: FE len seq sys comp id                      payload[len] crc(2)              8 + len bytes
    MAVLink 2: FD len incompat compat seq sys comp id(3 LE) payload[len] crc(2) [sig(13)]  12 + len (+13)

The CRC is X.25 (CRC-16/MCRF4XX) over every byte after the magic up to the end
of the payload, then over the message's CRC_EXTRA byte.  MAVLink 2 sets
incompat flag 0x01 when a 13-byte signature follows the CRC; any other incompat
bit makes the packet unreadable.  A ``.tlog`` record is an 8-byte big-endian
uint64 of unix time in microseconds followed by one packet.

The numba-compiled primitives (:func:`packet_len`, :func:`crc_ok`, ...) take a
uint8 array and the index of a packet's magic byte; the Python functions take
bytes.  Nothing here imports pymavlink: CRC_EXTRA values come in as a table
(:data:`mavfdi.mavlink.CRC_TABLE`, from the dialect).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np

from numba import njit as _numba_njit  # a well-kept JIT with on-disk caching; framing is a byte loop

from ..jit import loads_fast


def _njit(**options):
    """numba's ``njit(**options)``, its cached code loaded without numba's compile-time
    set-up (:func:`mavfdi.jit.loads_fast`)."""
    return lambda fn: loads_fast(_numba_njit(**options)(fn))

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
TLOG_HEADER_LEN = 8       # uint64 big-endian unix time, us
V1_HEADER_LEN = 6         # magic, len, seq, sysid, compid, msgid
V2_HEADER_LEN = 10        # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
SIGNATURE_LEN = 13
INCOMPAT_SIGNED = 0x01


# ------------------------------------------------------------ compiled primitives
@_njit(cache=True)
def x25(buf, start, end, extra):  # pragma: no cover - compiled
    """X.25 CRC of ``buf[start:end]`` followed by the byte ``extra`` (none when ``extra < 0``)."""
    crc = 0xFFFF
    for i in range(start, end):
        tmp = (buf[i] ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    if extra >= 0:
        tmp = (extra ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@_njit(cache=True)
def packet_len(buf, i, n):  # pragma: no cover - compiled
    """Length of the packet whose magic is ``buf[i]``, signature included: -1 when
    ``buf[i]`` is no magic byte, 0 when the bytes that give the length are past ``n``."""
    magic = buf[i]
    if magic == MAGIC_V1:
        if i + 1 >= n:
            return 0
        return buf[i + 1] + V1_HEADER_LEN + CRC_LEN
    if magic == MAGIC_V2:
        if i + 2 >= n:
            return 0
        length = buf[i + 1] + V2_HEADER_LEN + CRC_LEN
        if buf[i + 2] & INCOMPAT_SIGNED:
            length += SIGNATURE_LEN
        return length
    return -1


@_njit(cache=True)
def header_len(buf, i):  # pragma: no cover - compiled
    """Header length (magic to message id) of the packet at ``i``."""
    return V2_HEADER_LEN if buf[i] == MAGIC_V2 else V1_HEADER_LEN


@_njit(cache=True)
def packet_msgid(buf, i):  # pragma: no cover - compiled
    if buf[i] == MAGIC_V2:
        return buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
    return buf[i + 5]


@_njit(cache=True)
def packet_sysid(buf, i):  # pragma: no cover - compiled
    return buf[i + 5] if buf[i] == MAGIC_V2 else buf[i + 3]


@_njit(cache=True)
def packet_compid(buf, i):  # pragma: no cover - compiled
    return buf[i + 6] if buf[i] == MAGIC_V2 else buf[i + 4]


@_njit(cache=True)
def crc_ok(buf, i, extra):  # pragma: no cover - compiled
    """The complete packet at ``i`` passes pymavlink's decode checks: MAVLink 2
    incompat flags (only the signing bit may be set) and the CRC with ``extra``."""
    plen = buf[i + 1]
    if buf[i] == MAGIC_V2:
        if buf[i + 2] & 0xFE:
            return False
        hl = V2_HEADER_LEN
    else:
        hl = V1_HEADER_LEN
    end = i + hl + plen
    crc = buf[end] | (buf[end + 1] << 8)
    return crc == x25(buf, i + 1, end, extra)


@_njit(cache=True)
def next_frame(buf, i, table, hl):  # pragma: no cover - compiled
    """The first good packet at or after ``i`` (each after ``hl`` bytes of tlog
    header): ``(start, packet, msgid, sysid, compid, next, bad, garbage)``, with
    ``packet = -1`` when there is none before the end; ``bad`` and ``garbage``
    count the candidates rejected and the bytes skipped on the way (see
    :func:`scan_frames`).  One call per packet, no allocation: the live path."""
    n = buf.shape[0]
    nt = table.shape[0]
    bad = 0
    garbage = 0
    while i + hl < n:
        m = i + hl
        length = packet_len(buf, m, n)
        if length < 0:
            i += 1
            garbage += 1
            continue
        if length == 0 or m + length > n:
            i += 1  # cut short: the length may lie, so look for packets inside it
            bad += 1
            continue
        mid = packet_msgid(buf, m)
        if mid >= nt or table[mid] < 0 or not crc_ok(buf, m, table[mid]):
            i += 1  # unknown message (cannot be checked) or a bad CRC: resynchronise
            bad += 1
            continue
        return i, m, mid, packet_sysid(buf, m), packet_compid(buf, m), m + length, bad, garbage
    return i, -1, -1, -1, -1, n, bad, garbage


@_njit(cache=True)
def gather_payloads(buf, pkt, size):  # pragma: no cover - compiled
    """The payloads of the packets whose magic bytes are at ``pkt``, as a
    ``(len(pkt), size)`` uint8 array: each row the packet's ``len`` payload bytes,
    zero-padded to ``size`` (MAVLink 2 drops trailing zero bytes; decoders pad them
    back), bytes past the end of ``buf`` read as its last byte."""
    n = buf.shape[0]
    k = pkt.shape[0]
    out = np.zeros((k, size), np.uint8)
    for r in range(k):
        m = pkt[r]
        start = m + (V2_HEADER_LEN if buf[m] == MAGIC_V2 else V1_HEADER_LEN)
        plen = min(int(buf[m + 1]), size)
        for c in range(plen):
            out[r, c] = buf[min(start + c, n - 1)]
    return out


@_njit(cache=True)
def tlog_times_us(buf, ofs):  # pragma: no cover - compiled
    """The header times (uint64 unix us, big-endian) of the tlog records at ``ofs``."""
    k = ofs.shape[0]
    out = np.empty(k, np.uint64)
    for r in range(k):
        t = np.uint64(0)
        for b in range(TLOG_HEADER_LEN):
            t = (t << np.uint64(8)) | np.uint64(buf[ofs[r] + b])
        out[r] = t
    return out


@_njit(cache=True)
def _scan(buf, table, hl):  # pragma: no cover - compiled
    """Good packets in ``buf`` (each after ``hl`` bytes of tlog header): see :func:`scan_frames`."""
    n = buf.shape[0]
    cap = n // (hl + V1_HEADER_LEN + CRC_LEN) + 1
    out_ofs = np.empty(cap, np.int64)
    out_pkt = np.empty(cap, np.int64)
    out_id = np.empty(cap, np.int64)
    out_sys = np.empty(cap, np.int64)
    out_comp = np.empty(cap, np.int64)
    k = 0
    bad = 0
    garbage = 0
    i = 0
    while i + hl < n:
        start, m, mid, sysid, compid, i, b, g = next_frame(buf, i, table, hl)
        bad += b
        garbage += g
        if m < 0:
            break
        out_ofs[k] = start
        out_pkt[k] = m
        out_id[k] = mid
        out_sys[k] = sysid
        out_comp[k] = compid
        k += 1
    return out_ofs[:k], out_pkt[:k], out_id[:k], out_sys[:k], out_comp[:k], bad, garbage


# ------------------------------------------------------------------ Python API
def crc_table(crc_extra: Mapping[int, int] | np.ndarray) -> np.ndarray:
    """CRC_EXTRA lookup array indexed by message id, -1 for an unknown id."""
    if isinstance(crc_extra, np.ndarray):
        return crc_extra.astype(np.int16, copy=False)
    t = np.full(max(crc_extra, default=0) + 1, -1, np.int16)
    for mid, e in crc_extra.items():
        t[mid] = e
    return t


def crc(data: bytes, extra: int | None = None) -> int:
    """X.25 CRC of ``data``, then of ``extra`` (a message's CRC_EXTRA) if given."""
    buf = np.frombuffer(bytes(data), np.uint8)
    return int(x25(buf, 0, len(buf), -1 if extra is None else int(extra)))


class Frame(NamedTuple):
    """One good packet: where it starts in the buffer (its tlog record for a tlog),
    sender, message id and the payload as on the wire (MAVLink 2 drops trailing
    zero bytes; a decoder pads them back)."""

    offset: int
    sysid: int
    compid: int
    msgid: int
    payload: bytes


class FrameScan(NamedTuple):
    """Result of :func:`scan_frames`: arrays over the good packets, plus the counts of
    candidate packets rejected (``bad``) and of bytes that started none (``garbage``)."""

    offset: np.ndarray      # (K,) int64: start of each frame (tlog: of its record)
    packet: np.ndarray      # (K,) int64: index of each packet's magic byte
    msgid: np.ndarray       # (K,) int64
    sysid: np.ndarray       # (K,) int64
    compid: np.ndarray      # (K,) int64
    bad: int
    garbage: int


def _as_array(data) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data
    return np.frombuffer(bytes(data) if not isinstance(data, bytes) else data, np.uint8)


def scan_frames(data, crc_extra: Mapping[int, int] | np.ndarray, *, tlog: bool = False) -> FrameScan:
    """Find every packet with a good CRC in ``data``: one or more MAVLink 1/2 packets
    (a UDP datagram, a serial read) or, with ``tlog``, .tlog records.

    A byte that is no magic is skipped; a candidate packet that runs past the end,
    has an unknown message id (no CRC_EXTRA to check it with) or fails the CRC is
    dropped by one byte, so a lying length field cannot swallow the packets after
    it.  MAVLink 2 signatures are skipped over, not checked.
    """
    buf = _as_array(data)
    ofs, pkt, mid, sysid, compid, bad, garbage = _scan(buf, crc_table(crc_extra), TLOG_HEADER_LEN if tlog else 0)
    return FrameScan(ofs, pkt, mid, sysid, compid, int(bad), int(garbage))


def iter_frames(data, crc_extra: Mapping[int, int] | np.ndarray, *, tlog: bool = False) -> Iterator[Frame]:
    """``(offset, sysid, compid, msgid, payload)`` of every good packet in ``data``, in
    order (see :func:`scan_frames` for what is good and how bad bytes are skipped)."""
    buf = _as_array(data)
    raw = buf.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    sc = scan_frames(buf, crc_extra, tlog=tlog)
    for o, p, m, sysid, compid in zip(sc.offset.tolist(), sc.packet.tolist(), sc.msgid.tolist(),
                                      sc.sysid.tolist(), sc.compid.tolist()):
        hl = V2_HEADER_LEN if raw[p] == MAGIC_V2 else V1_HEADER_LEN
        yield Frame(o, sysid, compid, m, raw[p + hl:p + hl + raw[p + 1]])


def build_packet(msgid: int, payload: bytes, *, sysid: int, compid: int, crc_extra: int, seq: int = 0,
                 v2: bool = True) -> bytes:
    """One unsigned packet.  MAVLink 2 drops the payload's trailing zero bytes (keeping
    at least one), as the protocol and pymavlink do."""
    payload = bytes(payload)
    if v2:
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        payload = payload[:plen]
        if not 0 <= msgid < 1 << 24:
            raise ValueError(f"MAVLink 2 message id must be 0..{(1 << 24) - 1}, got {msgid}")
        head = bytes((MAGIC_V2, len(payload), 0, 0, seq & 0xFF, sysid, compid)) + msgid.to_bytes(3, "little")
    else:
        if not 0 <= msgid < 256:
            raise ValueError(f"MAVLink 1 message id must be 0..255, got {msgid}")
        head = bytes((MAGIC_V1, len(payload), seq & 0xFF, sysid, compid, msgid))
    if len(payload) > 255:
        raise ValueError(f"payload of {len(payload)} bytes; at most 255")
    body = head + payload
    return body + struct.pack("<H", crc(body[1:], crc_extra))


def rewrite_crc(buf: bytearray, packet_start: int, extra: int) -> None:
    """Recompute the CRC of the packet at ``packet_start`` from its current length byte."""
    hl = V2_HEADER_LEN if buf[packet_start] == MAGIC_V2 else V1_HEADER_LEN
    end = packet_start + hl + buf[packet_start + 1]
    buf[end:end + CRC_LEN] = struct.pack("<H", crc(buf[packet_start + 1:end], extra))


# ---------------------------------------------------------------------- tlogs
def tlog_header(t_us: int) -> bytes:
    """The 8-byte record header for unix time ``t_us`` microseconds."""
    if not 0 <= t_us < 1 << 64:
        raise ValueError(f"tlog time must be 0 .. 2**64 - 1 us, got {t_us}")
    return struct.pack(">Q", t_us)


def tlog_time_us(data, offset: int) -> int:
    """Unix time (us) in the header of the record at ``offset``."""
    return int.from_bytes(bytes(data[offset:offset + TLOG_HEADER_LEN]), "big")


class TlogRecord(NamedTuple):
    """One tlog record: ``data[start:end]`` is header + packet."""

    start: int
    end: int
    t_us: int
    msgid: int
    plen: int
    v2: bool

    @property
    def packet_start(self) -> int:
        return self.start + TLOG_HEADER_LEN

    @property
    def payload_start(self) -> int:
        return self.packet_start + (V2_HEADER_LEN if self.v2 else V1_HEADER_LEN)


def tlog_records(data: bytes) -> list[TlogRecord]:
    """The records of a *clean* tlog, by their framing alone (no CRC check); stops at the
    first record that does not start with a magic byte or does not fit in ``data``."""
    out: list[TlogRecord] = []
    i, n = 0, len(data)
    while i + TLOG_HEADER_LEN + 2 < n:
        p = i + TLOG_HEADER_LEN
        magic, plen = data[p], data[p + 1]
        if magic == MAGIC_V2:
            size = V2_HEADER_LEN + plen + CRC_LEN + (SIGNATURE_LEN if data[p + 2] & INCOMPAT_SIGNED else 0)
        elif magic == MAGIC_V1:
            size = V1_HEADER_LEN + plen + CRC_LEN
        else:
            break
        end = p + size
        if end > n:
            break
        v2 = magic == MAGIC_V2
        mid = int.from_bytes(data[p + 7:p + 10], "little") if v2 else data[p + 5]
        out.append(TlogRecord(i, end, tlog_time_us(data, i), mid, plen, v2))
        i = end
    return out


class TlogWriter:
    """Write a .tlog (MAVProxy / QGC format): each record is :func:`tlog_header` of the
    unix time followed by the raw packet.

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
        self._f.write(tlog_header(us) + bytes(packet))

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
