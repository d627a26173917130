"""Seeded .tlog mutations for robustness tests and the fuzz benchmark.

A .tlog is a sequence of records: an 8-byte big-endian uint64 reception time
(unix microseconds) followed by one raw MAVLink packet (MAVLink 2: magic 0xFD,
10-byte header, payload, 2-byte CRC, optional 13-byte signature; MAVLink 1:
magic 0xFE, 6-byte header, payload, CRC).  Every mutation here works on the
bytes and the record framing only (:mod:`mavfdi.mavlink.framing`, the framer
every reader uses); nothing is decoded.  Logs are built with
:class:`~mavfdi.mavlink.MavEncoder`, and the valid-CRC mutations take each
message's CRC_EXTRA from the dialect (:data:`mavfdi.mavlink.CRC_EXTRA`).

Mutations (``MUTATIONS``; each ``f(data, rng) -> bytes``):

* ``bit_flips``          - 1..32 random bits flipped anywhere;
* ``insert_garbage``     - 1..64 random bytes (some of them packet magics)
  inserted at a record boundary or anywhere;
* ``truncate``           - cut at a random record boundary or inside a record;
* ``duplicate_records``  - 1..8 records copied next to themselves or elsewhere;
* ``reorder_records``    - records swapped or a short window shuffled;
* ``header_time_back``   - the tlog reception time of a stretch of records set
  back (or forward) by up to a day;
* ``message_time_back``  - a message's own time field (time_usec /
  time_boot_ms, the first payload field) set back, CRC recomputed so the
  packet is still valid: a vehicle clock that lies;
* ``lying_length``       - a packet's length byte changed (CRC then fails);
* ``lying_length_valid`` - length byte changed *and* the CRC recomputed over
  the new length, so the packet decodes with a short (zero-filled) or
  overlong payload.

:func:`mutate` applies 1..3 of them, chosen by a seed; :func:`truncations`
yields the log cut at every record boundary; :func:`corrupt_records` breaks
the CRC of exactly ``n`` chosen records (for "the fault is still found").

All randomness comes from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavfdi.mavlink import CRC_EXTRA, MSG_ID, MavEncoder, TlogWriter, framing, rewrite_crc, tlog_records
from mavfdi.mavlink.enums import (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                  MAV_MODE_FLAG_SAFETY_ARMED, MAV_STATE_ACTIVE, MAV_TYPE_QUADROTOR)
from mavfdi.mavlink.framing import MAGIC_V1, MAGIC_V2, V2_HEADER_LEN

MAX_BACK_US = 86_400_000_000  # header time moved by up to a day

#: message id -> struct format of its time field, the first field of its payload
TIME_FIELDS = {
    MSG_ID["HIGHRES_IMU"]: "<Q",       # time_usec
    MSG_ID["SERVO_OUTPUT_RAW"]: "<I",  # time_usec (uint32)
    MSG_ID["SCALED_IMU"]: "<I",        # time_boot_ms
    MSG_ID["SCALED_IMU2"]: "<I",
    MSG_ID["SCALED_IMU3"]: "<I",
    MSG_ID["RAW_IMU"]: "<Q",
    MSG_ID["ATTITUDE"]: "<I",
}


# ---------------------------------------------------------------- mutations
def _recs(data: bytes) -> list[framing.TlogRecord]:
    r = tlog_records(data)
    if len(r) < 2:
        raise ValueError("the log has fewer than 2 records to mutate")
    return r


def bit_flips(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 33))):
        i = int(rng.integers(0, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(b)


def insert_garbage(data: bytes, rng: np.random.Generator) -> bytes:
    g = bytearray(rng.bytes(int(rng.integers(1, 65))))
    for _ in range(int(rng.integers(0, 4))):  # fake packet starts resynchronise badly
        g[int(rng.integers(0, len(g)))] = MAGIC_V2 if rng.random() < 0.5 else MAGIC_V1
    if rng.random() < 0.6:
        r = _recs(data)
        at = r[int(rng.integers(0, len(r)))].start
    else:
        at = int(rng.integers(0, len(data) + 1))
    return data[:at] + bytes(g) + data[at:]


def truncate(data: bytes, rng: np.random.Generator) -> bytes:
    r = _recs(data)
    k = int(rng.integers(1, len(r)))
    cut = r[k].start
    if rng.random() < 0.5:
        cut += int(rng.integers(1, r[k].end - r[k].start))  # inside a record
    return data[:cut]


def duplicate_records(data: bytes, rng: np.random.Generator) -> bytes:
    r = _recs(data)
    b = bytearray(data)
    # insert from the back so earlier offsets stay valid
    picks = sorted(rng.choice(len(r), size=min(len(r), int(rng.integers(1, 9))), replace=False), reverse=True)
    for k in picks:
        rec = data[r[k].start:r[k].end]
        if rng.random() < 0.5:
            at = r[k].end  # right after itself (a retransmitted / doubled packet)
        else:
            at = r[int(rng.integers(0, len(r)))].start
        b[at:at] = rec
    return bytes(b)


def reorder_records(data: bytes, rng: np.random.Generator) -> bytes:
    r = _recs(data)
    chunks = [data[x.start:x.end] for x in r]
    tail = data[r[-1].end:]
    if rng.random() < 0.5:
        for _ in range(int(rng.integers(1, 6))):
            i, j = (int(x) for x in rng.choice(len(chunks), 2, replace=False))
            chunks[i], chunks[j] = chunks[j], chunks[i]
    else:
        w = int(rng.integers(2, min(len(chunks), 40) + 1))
        s = int(rng.integers(0, len(chunks) - w + 1))
        win = chunks[s:s + w]
        chunks[s:s + w] = [win[int(i)] for i in rng.permutation(w)]
    return b"".join(chunks) + tail


def header_time_back(data: bytes, rng: np.random.Generator) -> bytes:
    r = _recs(data)
    b = bytearray(data)
    s = int(rng.integers(0, len(r)))
    e = min(len(r), s + int(rng.integers(1, 50)))
    delta = int(rng.integers(1, MAX_BACK_US))
    sign = -1 if rng.random() < 0.8 else 1
    for x in r[s:e]:
        (t,) = struct.unpack(">Q", b[x.start:x.start + 8])
        b[x.start:x.start + 8] = struct.pack(">Q", max(0, min((1 << 64) - 1, t + sign * delta)))
    return bytes(b)


def message_time_back(data: bytes, rng: np.random.Generator) -> bytes:
    """A message's time field set back (or to a random value), with a valid CRC."""
    r = [x for x in _recs(data) if x.msgid in TIME_FIELDS]
    if not r:
        return bit_flips(data, rng)
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 6))):
        x = r[int(rng.integers(0, len(r)))]
        fmt = TIME_FIELDS[x.msgid]
        size = struct.calcsize(fmt)
        if x.plen < size:
            continue
        p = x.payload_start
        (t,) = struct.unpack(fmt, b[p:p + size])
        top = (1 << (8 * size)) - 1
        mode = rng.random()
        if mode < 0.6:
            t = max(0, t - int(rng.integers(1, 10_000_000)))  # back by up to 10 s (of us or ms)
        elif mode < 0.8:
            t = 0  # a restarted clock
        else:
            t = int(rng.integers(0, top, dtype=np.uint64)) if size == 8 else int(rng.integers(0, top))
        b[p:p + size] = struct.pack(fmt, t)
        rewrite_crc(b, x.packet_start, CRC_EXTRA[x.msgid])
    return bytes(b)


def lying_length(data: bytes, rng: np.random.Generator) -> bytes:
    r = _recs(data)
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        x = r[int(rng.integers(0, len(r)))]
        b[x.packet_start + 1] = int(rng.integers(0, 256))
    return bytes(b)


def lying_length_valid(data: bytes, rng: np.random.Generator) -> bytes:
    """Length byte changed and the CRC written for the new length: a 'valid' lying packet."""
    r = [x for x in _recs(data) if x.msgid in CRC_EXTRA and x.v2]
    if not r:
        return lying_length(data, rng)
    b = bytearray(data)
    x = r[int(rng.integers(0, len(r)))]
    room = len(b) - (x.packet_start + V2_HEADER_LEN) - 2
    new = int(rng.integers(0, max(1, min(255, room)) + 1))
    new = min(new, room)
    if new < 0:
        return bytes(b)
    b[x.packet_start + 1] = new
    rewrite_crc(b, x.packet_start, CRC_EXTRA[x.msgid])
    return bytes(b)


MUTATIONS: dict[str, Callable[[bytes, np.random.Generator], bytes]] = {
    "bit_flips": bit_flips,
    "insert_garbage": insert_garbage,
    "truncate": truncate,
    "duplicate_records": duplicate_records,
    "reorder_records": reorder_records,
    "header_time_back": header_time_back,
    "message_time_back": message_time_back,
    "lying_length": lying_length,
    "lying_length_valid": lying_length_valid,
}


@dataclass(frozen=True)
class Mutant:
    seed: int
    ops: tuple[str, ...]
    data: bytes


def mutate(data: bytes, seed: int, ops: Sequence[str] | None = None, max_ops: int = 3) -> Mutant:
    """Apply 1..``max_ops`` mutations (from ``ops``, default all) chosen by ``seed``."""
    rng = np.random.default_rng(seed)
    names = list(ops or MUTATIONS)
    chosen = [names[int(i)] for i in rng.integers(0, len(names), int(rng.integers(1, max_ops + 1)))]
    out = data
    for name in chosen:
        if len(tlog_records(out)) < 2:
            break  # earlier mutations left no framing to work on
        out = MUTATIONS[name](out, rng)
    return Mutant(seed, tuple(chosen), out)


def truncations(data: bytes) -> Iterator[tuple[int, bytes]]:
    """(k, the log cut after its first k records) for every record boundary k = 1..n-1."""
    r = tlog_records(data)
    for k in range(1, len(r)):
        yield k, data[:r[k].start]


def corrupt_records(data: bytes, n: int, rng: np.random.Generator,
                    msgids: Sequence[int] = (MSG_ID["HIGHRES_IMU"], MSG_ID["SERVO_OUTPUT_RAW"]),
                    ) -> tuple[bytes, list[int]]:
    """Flip one payload bit in ``n`` records of the given message ids (their CRC then fails).

    Framing (magic, length) is untouched, so exactly those ``n`` packets are
    bad.  Returns (data, the record indices corrupted).
    """
    r = tlog_records(data)
    cand = [i for i, x in enumerate(r) if x.msgid in msgids and x.plen > 0]
    picks = sorted(int(i) for i in rng.choice(cand, size=n, replace=False))
    b = bytearray(data)
    for i in picks:
        x = r[i]
        j = x.payload_start + int(rng.integers(0, x.plen))
        b[j] ^= 1 << int(rng.integers(0, 8))
    return bytes(b), picks


# ------------------------------------------------------------ log building
@dataclass
class TlogRecord:
    """A message to write: reception time (s since the log start), name, fields, sender."""

    t_s: float
    name: str
    fields: dict[str, Any]
    sysid: int = 1
    compid: int = 1


@dataclass
class FlightRecords:
    """Records of a simulated flight, editable before writing (see :func:`sim_records`)."""

    records: list[TlogRecord] = field(default_factory=list)

    def of(self, name: str) -> list[TlogRecord]:
        return [r for r in self.records if r.name == name]


T_UNIX0 = 1_704_067_200.0  # 2024-01-01T00:00:00Z, reception time of the first record
RX_DELAY_S = 0.002  # the ground station receives each message 2 ms after the vehicle sampled it


def heartbeat_fields(armed: bool = True, mav_type: int = MAV_TYPE_QUADROTOR) -> dict:
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return dict(type=mav_type, autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=base, custom_mode=0,
                system_status=MAV_STATE_ACTIVE)


def highres_fields(boot_us: int, g: Sequence[float]) -> dict:
    return dict(time_usec=int(boot_us), xacc=0.0, yacc=0.0, zacc=-9.8, xgyro=float(g[0]), ygyro=float(g[1]),
                zgyro=float(g[2]), xmag=0.0, ymag=0.0, zmag=0.0, abs_pressure=0.0, diff_pressure=0.0,
                pressure_alt=0.0, temperature=20.0, fields_updated=0x3F, id=0)


def servo_fields(boot_us: int, pwm: Sequence[int]) -> dict:
    f = {f"servo{i + 1}_raw": int(pwm[i]) for i in range(16)}
    return dict(time_usec=int(boot_us) % (1 << 32), port=0, **f)


def sim_records(sim: Any, boot0_s: float = 20.0, hb_hz: float = 1.0) -> FlightRecords:
    """Records of a :class:`~mavfdi.sim.plant.SimResult`: HIGHRES_IMU per gyro sample,
    SERVO_OUTPUT_RAW per servo sample, armed HEARTBEAT at ``hb_hz``; the vehicle's
    boot clock reads ``boot0_s`` at simulated t = 0."""
    out: list[TlogRecord] = []
    dur = float(max(sim.gyro_t[-1], sim.servo_t[-1]))
    k = 0
    while k / hb_hz <= dur:
        out.append(TlogRecord(k / hb_hz, "HEARTBEAT", heartbeat_fields(True)))
        k += 1
    for t, g in zip(sim.gyro_t.tolist(), sim.gyro.tolist()):
        out.append(TlogRecord(t, "HIGHRES_IMU", highres_fields(round((boot0_s + t) * 1e6), g)))
    for t, s in zip(sim.servo_t.tolist(), sim.servo.tolist()):
        out.append(TlogRecord(t, "SERVO_OUTPUT_RAW", servo_fields(round((boot0_s + t) * 1e6), s)))
    order = {"HEARTBEAT": 0, "HIGHRES_IMU": 1, "SERVO_OUTPUT_RAW": 2}
    out.sort(key=lambda r: (r.t_s, order.get(r.name, 3)))
    return FlightRecords(out)


def write_records(path: str | Path, recs: FlightRecords | Sequence[TlogRecord],
                  t_unix0: float = T_UNIX0) -> Path:
    """Encode records (MAVLink 2, one sequence counter per sender) into a .tlog at ``path``."""
    items = recs.records if isinstance(recs, FlightRecords) else list(recs)
    encs: dict[tuple[int, int], MavEncoder] = {}
    path = Path(path)
    with TlogWriter(path) as w:
        for r in items:
            enc = encs.get((r.sysid, r.compid))
            if enc is None:
                enc = encs[(r.sysid, r.compid)] = MavEncoder(r.sysid, r.compid)
            w.write(t_unix0 + r.t_s + RX_DELAY_S, enc.encode(r.name, **r.fields))
    return path


def sim_tlog(path: str | Path, vehicle: Any, duration_s: float, *, fault_rotor: int | None = None,
             fault_f: float = 1.0, fault_onset_s: float = 0.0, seed: int = 0, gyro_hz: float = 200.0,
             servo_hz: float = 50.0, manoeuvre: str = "hover") -> Path:
    """Simulate a flight and write it as a .tlog (a convenience for tests and benchmarks)."""
    from mavfdi.sim.plant import SimConfig, simulate_flight

    cfg = SimConfig(fault_rotor=fault_rotor, fault_f=fault_f, fault_onset_s=fault_onset_s, seed=seed,
                    manoeuvre=manoeuvre)
    sim = simulate_flight(vehicle, cfg, duration_s, gyro_hz, servo_hz)
    return write_records(path, sim_records(sim))


# ------------------------------------------------------------ running analyze
#: keys every analyze report must carry (the pinned JSON)
REPORT_KEYS = ("source", "duration_s", "gyro_source", "samples", "verdict", "alerts")


@dataclass
class Outcome:
    """How one analyze run ended.

    ``kind``: "report" (a JSON-ready result), "error" (a MavfdiError with a
    one-line message), "bad_error" (a MavfdiError whose message is empty or
    several lines), "bad_report" (a dict missing pinned keys or not valid
    JSON) or "crash" (any other exception: a bug).  ``masked`` is set when a
    one-line error only wraps an internal exception (``unreadable
    (OverflowError: ...)``): allowed, but the log was lost to a bug.
    """

    kind: str
    result: dict | None = None
    message: str = ""
    masked: bool = False

    @property
    def rotor(self) -> int | None:
        return None if self.result is None else self.result["verdict"].get("rotor")


def run_analyze(path: str | Path, vehicle: Any) -> Outcome:
    """analyze_file on one log, classified (never raises except KeyboardInterrupt/MemoryError)."""
    import json
    import re

    from mavfdi.analysis import analyze_file
    from mavfdi.errors import MavfdiError

    try:
        res = analyze_file(path, vehicle)
    except MavfdiError as exc:
        msg = str(exc)
        if not msg or "\n" in msg:
            return Outcome("bad_error", message=msg)
        return Outcome("error", message=msg, masked=bool(re.search(r"\(\w+(Error|Exception)\b", msg)))
    except (KeyboardInterrupt, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - that is what we are counting
        return Outcome("crash", message=f"{type(exc).__name__}: {exc}".splitlines()[0])
    if not isinstance(res, dict) or any(k not in res for k in REPORT_KEYS) or not isinstance(res["verdict"], dict):
        return Outcome("bad_report", result=res if isinstance(res, dict) else None)
    try:
        json.dumps(res, allow_nan=False)
    except (TypeError, ValueError) as exc:
        return Outcome("bad_report", result=res, message=str(exc))
    return Outcome("report", result=res)
