"""pymavlink, imported once, speaking MAVLink 2 in the ``ardupilotmega`` dialect.

pymavlink picks its dialect and protocol version from environment variables at
import time (``MAVLINK_DIALECT``, ``MAVLINK20``).  When mavfdi is the first to
import pymavlink (its own commands), we force MAVLink 2 and the
``ardupilotmega`` dialect before that import and set ``mavutil``'s dialect, so
the user's environment cannot change what we speak.  When a host program has
imported pymavlink already (MAVProxy loading the ``mavfdi.mavproxy`` module),
its global dialect is the host's to choose and is left alone: mavfdi's own
encoders and parsers use the dialect module below directly.

Besides the dialect module itself this holds what the rest of the package
needs from pymavlink's message classes as plain data: message ids and names,
each message's CRC_EXTRA, and the numpy dtype of a payload.
"""

from __future__ import annotations

import os
import re
import sys

import numpy as np

#: pymavlink was imported before mavfdi (a host program owns its global dialect)
HOSTED = "pymavlink.mavutil" in sys.modules
if not HOSTED:
    os.environ["MAVLINK20"] = "1"
    os.environ["MAVLINK_DIALECT"] = "ardupilotmega"

from pymavlink import DFReader, mavutil  # noqa: E402,F401 - DFReader: the dataflash reader's
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

if not HOSTED:
    mavutil.set_dialect("ardupilotmega")

#: The dialect module every encoder and parser in mavfdi uses.
DIALECT = mavlink2

#: message name -> id, for every message of the dialect
MSG_ID: dict[str, int] = {cls.msgname: mid for mid, cls in mavlink2.mavlink_map.items()}
#: message id -> name
MSG_NAME: dict[int, str] = {mid: name for name, mid in MSG_ID.items()}
#: message id -> CRC_EXTRA (the seed byte added to each message's X.25 CRC)
CRC_EXTRA: dict[int, int] = {mid: int(cls.crc_extra) for mid, cls in mavlink2.mavlink_map.items()}


def msg_id(name: str) -> int:
    """The id of message ``name``; ValueError for a name the dialect does not have."""
    try:
        return MSG_ID[name]
    except KeyError:
        raise ValueError(f"unknown MAVLink message {name!r} in the ardupilotmega dialect") from None


def enum_value(name: str) -> int:
    """The value of a dialect enum entry or constant (``MAV_TYPE_QUADROTOR`` -> 2)."""
    v = getattr(mavlink2, name, None)
    if not isinstance(v, int):
        raise ValueError(f"the ardupilotmega dialect has no constant {name!r}")
    return v


def enum_entries(enum: str) -> dict[str, int]:
    """``{short name: value}`` of one dialect enum, without its ``_ENUM_END``
    (``enum_entries("MAV_SEVERITY")["CRITICAL"] == 2``)."""
    prefix = enum + "_"
    return {e.name[len(prefix):]: int(v) for v, e in mavlink2.enums[enum].items()
            if not e.name.endswith("_ENUM_END")}


_TABLES: dict = {}


def id_tables() -> dict:
    """Lookup arrays indexed by message id (cached): ``kind`` (0 unknown, 1 known,
    2 known with an instance field: pymavlink's indexer treats those specially),
    ``crc_extra`` (uint8) and ``known`` (bool)."""
    if not _TABLES:
        mmap_ = mavlink2.mavlink_map
        nk = max(mmap_) + 1
        kind = np.zeros(nk, np.uint8)
        extra = np.zeros(nk, np.uint8)
        for mid, cls in mmap_.items():
            kind[mid] = 2 if cls.instance_field is not None else 1
            extra[mid] = cls.crc_extra
        _TABLES.update(kind=kind, crc_extra=extra, known=kind > 0)
    return _TABLES


_STRUCT_NP = {"Q": "u8", "q": "i8", "I": "u4", "i": "i4", "H": "u2", "h": "i2", "B": "u1", "b": "i1",
              "f": "f4", "d": "f8", "c": "S1"}


def payload_dtype(name: str) -> np.dtype:
    """numpy dtype of a message's wire payload (little-endian, wire field order), from
    pymavlink's class of the message."""
    cls = mavlink2.mavlink_map[msg_id(name)]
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
        n = lengths[i] if lengths[i] else 1
        if n > 1:  # an array field expands into n struct codes of one type
            fields.append((names[i], f"<{_STRUCT_NP[code]}", (n,)))
            i += 1
            continue
        for _ in range(rep):
            fields.append((names[i], "<" + _STRUCT_NP[code] if _STRUCT_NP[code] != "S1" else "S1"))
            i += 1
    dt = np.dtype(fields)
    if dt.itemsize != cls.unpacker.size:
        raise RuntimeError(f"payload dtype of {name} does not match pymavlink's struct format")
    return dt


def payload_decoder(name: str):
    """A decoder of message ``name``'s payload bytes (as on the wire: MAVLink 2 may
    drop trailing zero bytes) into a named tuple of its fields, for the live path's
    few message types (plain numeric fields); what pymavlink's own decode yields,
    without building a message object."""
    from collections import namedtuple
    cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message")
    st = cls.unpacker
    size = st.size
    rec = namedtuple(name, cls.ordered_fieldnames)
    make, unpack = rec._make, st.unpack
    pad = bytes(size)

    def decode(payload: bytes):
        if len(payload) < size:
            payload = payload + pad[len(payload):]
        return make(unpack(payload[:size]))

    return decode
