"""Feeding a LiveMonitor datagrams the way its UDP link batches them, without a socket."""

from __future__ import annotations

from mavfdi.mavlink import tlog_records


class BatchLink:
    """The part of a raw-datagram link that LiveMonitor.process_batch touches."""

    raw_datagrams = True

    def __init__(self):
        self.bad = 0
        self.sent = []

    def send_bytes(self, b):
        self.sent.append(bytes(b))


def tlog_datagrams(path) -> list[tuple[float, bytes]]:
    """A .tlog's packets as (tlog time s, datagram), one packet per datagram."""
    data = open(path, "rb").read()
    return [(r.t_us / 1e6, data[r.packet_start:r.end]) for r in tlog_records(data)]


def feed_batches(mon, dgs, period_s: float):
    """Hand ``dgs`` to ``mon`` as consecutive batches spanning less than ``period_s`` of
    their times each (what the link drains after a wait of ``period_s``); yields the
    last time of each batch after it was processed."""
    s = 0
    while s < len(dgs):
        e = s
        while e < len(dgs) and dgs[e][0] < dgs[s][0] + period_s:
            e += 1
        off = 0
        for k, (_t, d) in enumerate(dgs[s:e]):
            mon._buf[off:off + len(d)] = d
            off += len(d)
            mon._ends[k] = off
        mon.process_batch(e - s, dgs[e - 1][0])
        yield dgs[e - 1][0]
        s = e
