"""Loopback UDP for tests and benchmarks: a free port, and a hub that also keeps raw datagrams."""

from __future__ import annotations

import gc
import socket

from mavfdi.mavlink import Message, parse_packets
from mavfdi.selftest import Hub


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (for a child process to bind).

    Racy by nature; where this process binds the socket itself, bind port 0 instead
    (as :class:`mavfdi.selftest.Hub` does).
    """
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
    finally:
        s.close()


class _QuietCollector:
    """Start: collect, then freeze what this test process holds; close: thaw.

    The hub's thread routes the vehicles' datagrams inside the test process.  Late in a
    suite that process holds ~350k objects, and a full garbage collection over them
    took 0.25-0.43 s (0.69 s seen as a hub's longest lag): a stall of the router, not
    of anything a user runs.  Frozen objects are not scanned, so a collection during the
    test only walks what the test made."""

    def start(self):
        gc.collect()
        gc.freeze()
        return super().start()

    def close(self) -> None:
        try:
            super().close()
        finally:
            gc.unfreeze()


class RecordingHub(_QuietCollector, Hub):
    """The selftest's :class:`~mavfdi.selftest.Hub`, which also keeps every datagram's raw bytes
    per sender address (:attr:`raw`) and parses with ``signing_key`` (signed packets are
    then marked ``signed``; unsigned ones are still kept)."""

    def __init__(self, host: str = "127.0.0.1", signing_key: bytes | None = None, **kw) -> None:
        super().__init__(host, **kw)
        self.signing_key = signing_key
        self.raw: dict[tuple, list[bytes]] = {}

    def parse(self, data: bytes) -> list[Message]:
        return parse_packets(data, signing_key=self.signing_key)

    def _take(self, data: bytes, addr: tuple, t: float) -> None:
        with self.lock:
            self.raw.setdefault(addr, []).append(data)
        super()._take(data, addr, t)


class EndpointHub(_QuietCollector, Hub):
    """A :class:`~mavfdi.selftest.Hub` that forwards nothing: one endpoint (a ground
    station on someone's output) that records what it hears and sends what it is told."""

    def forward_to(self, addr: tuple) -> list[tuple]:
        return []
