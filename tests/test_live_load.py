"""Short version of benchmarks/live_load.py: rates, a small flood and latency on loopback."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest


REPO = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("live_load_bench", REPO / "benchmarks" / "live_load.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.xdist_group("live-2")
def test_monitor_keeps_up_with_400hz_plus_four_vehicles_under_a_flood():
    r = _bench().run_load(duration_s=6.5, onset_s=4.0, flood_hz=2000.0, malformed_hz=50.0)
    assert r["vehicles"] == [1, 2, 3, 4, 5]                      # every vehicle followed
    assert r["flood"] > 9000 and r["malformed"] > 200
    assert r["steps"][1] >= 0.8 * r["gyro_sent_main"]           # 400 Hz held (loopback, shared CPU)
    for s in (2, 3, 4, 5):
        assert r["steps"][s] >= 0.8 * r["other_gyro_sent"]
    assert "250/190" in r["ignored"]                            # the flood never fed an observer
    # PARAM_REQUEST_READ: read-only, for the vehicle parameters (a few tries each per vehicle)
    assert set(r["sent_by_monitor"]) <= {"HEARTBEAT", "STATUSTEXT", "NAMED_VALUE_FLOAT", "PARAM_REQUEST_READ"}
    assert r["sent_by_monitor"].get("PARAM_REQUEST_READ", 0) <= 5 * 3 * 36
    assert r["latency_s"] is not None and 0.0 < r["latency_s"] < 1.0  # fault onset -> CRITICAL STATUSTEXT
    assert r["bad_packets"] >= r["malformed"] // 2               # garbage is counted, not followed


def test_udp_links_ask_for_a_1mib_receive_buffer():
    """A 10k msg/s flood fills the 208 kB default in ~25 ms of monitor stall (kernel drops)."""
    import socket

    from mavfdi.mavlink import open_link
    from tests.support.net import free_udp_port

    try:
        rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    except OSError:
        rmem_max = 1 << 20
    port = free_udp_port()
    for conn in (f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"):
        with open_link(conn) as link:
            got = link._conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
            assert got >= min(1 << 20, rmem_max), (conn, got)  # Linux reports twice what was set
