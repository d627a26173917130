"""Seeded damage to PX4 ULog files, message by message, for the fuzz tests and benchmark.

A ULog file is a 16-byte header ("ULog" 0x01 0x12 0x35, version, uint64 timestamp) and then
messages of ``uint16 size, uint8 type`` and ``size`` bytes of payload.  The mutations break
what a real damaged file breaks: bits, the cut-off end of an interrupted write, garbage
where a message should start, messages repeated, dropped or out of order, and a size field
that lies.
"""

from __future__ import annotations

import struct
from typing import Callable, Iterator, Sequence

import numpy as np

from tests.support.fuzz import Mutant, bit_flips

HEADER = 16


def messages(data: bytes) -> list[tuple[int, int, int]]:
    """(start, end, type) of every whole message after the header, in file order."""
    out, i = [], HEADER
    while i + 3 <= len(data):
        size, typ = struct.unpack_from("<HB", data, i)
        end = i + 3 + size
        if end > len(data):
            break
        out.append((i, end, typ))
        i = end
    if len(out) < 2:
        raise ValueError("the file has fewer than 2 ULog messages to mutate")
    return out


def _data_msgs(data: bytes) -> list[tuple[int, int, int]]:
    m = [x for x in messages(data) if x[2] == ord("D")]
    return m or messages(data)


def truncate(data: bytes, rng: np.random.Generator) -> bytes:
    """Cut anywhere (an interrupted write): mid-message as often as not."""
    return data[:int(rng.integers(HEADER, len(data)))]


def insert_garbage(data: bytes, rng: np.random.Generator) -> bytes:
    m = messages(data)
    at = m[int(rng.integers(0, len(m)))][0]
    return data[:at] + rng.bytes(int(rng.integers(1, 200))) + data[at:]


def duplicate_messages(data: bytes, rng: np.random.Generator) -> bytes:
    m = _data_msgs(data)
    b = bytearray(data)
    for s, e, _ in sorted((m[int(rng.integers(0, len(m)))] for _ in range(int(rng.integers(1, 20)))),
                          reverse=True):
        b[e:e] = data[s:e]
    return bytes(b)


def drop_messages(data: bytes, rng: np.random.Generator) -> bytes:
    m = _data_msgs(data)
    b = bytearray(data)
    for s, e, _ in sorted({m[int(rng.integers(0, len(m)))] for _ in range(int(rng.integers(1, 40)))},
                          reverse=True):
        del b[s:e]
    return bytes(b)


def reorder_messages(data: bytes, rng: np.random.Generator) -> bytes:
    """A run of data messages written out of order (times go back)."""
    m = _data_msgs(data)
    k = int(rng.integers(0, max(1, len(m) - 30)))
    run = m[k:k + int(rng.integers(2, 30))]
    chunks = [data[s:e] for s, e, _ in run]
    rng.shuffle(chunks)
    return data[:run[0][0]] + b"".join(chunks) + data[run[-1][1]:]


def lying_size(data: bytes, rng: np.random.Generator) -> bytes:
    m = messages(data)
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        s = m[int(rng.integers(0, len(m)))][0]
        struct.pack_into("<H", b, s, int(rng.integers(0, 65536)))
    return bytes(b)


def bad_header(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    i = int(rng.integers(0, HEADER))
    b[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(b)


def wrong_type(data: bytes, rng: np.random.Generator) -> bytes:
    """A message's type byte changed (a definition where data was, or an unknown type)."""
    m = messages(data)
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 6))):
        s = m[int(rng.integers(0, len(m)))][0]
        b[s + 2] = int(rng.choice([ord(c) for c in "FIMPQABDLCSOR"] + [0, 255]))
    return bytes(b)


MUTATIONS: dict[str, Callable[[bytes, np.random.Generator], bytes]] = {
    "bit_flips": bit_flips, "truncate": truncate, "insert_garbage": insert_garbage,
    "duplicate_messages": duplicate_messages, "drop_messages": drop_messages,
    "reorder_messages": reorder_messages, "lying_size": lying_size, "bad_header": bad_header,
    "wrong_type": wrong_type,
}


def mutate(data: bytes, seed: int, ops: Sequence[str] | None = None, max_ops: int = 3) -> Mutant:
    """Apply 1..``max_ops`` mutations (from ``ops``, default all) chosen by ``seed``."""
    rng = np.random.default_rng(seed)
    names = list(ops or MUTATIONS)
    chosen = tuple(str(x) for x in rng.choice(names, size=int(rng.integers(1, max_ops + 1))))
    for name in chosen:
        try:
            data = MUTATIONS[name](data, rng)
        except ValueError:      # too little left to mutate: keep what there is
            pass
    return Mutant(seed, chosen, data)


def truncations(data: bytes, every: int = 1) -> Iterator[tuple[int, bytes]]:
    """(k, the file cut after its k-th message) for every ``every``-th message boundary."""
    m = messages(data)
    for k in range(1, len(m), every):
        yield k, data[:m[k][0]]
