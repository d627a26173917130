"""mavfdi.mavlink.links on real packets and real sockets (no mocks): encoding, signing, UDP links."""

from __future__ import annotations

import pytest

from mavfdi.errors import ConnectionFailed
from mavfdi.mavlink import MavEncoder, encode_packet, open_link, parse_packets
from tests.support.net import free_udp_port

KEY = bytes(range(32))


def heartbeat(enc: MavEncoder, mav_type: int = 2, armed: bool = False) -> bytes:
    return enc.encode("HEARTBEAT", type=mav_type, autopilot=3, base_mode=128 if armed else 0,
                      custom_mode=0, system_status=4)


# ------------------------------------------------------------------- writing
def test_encoder_makes_mavlink2_packets_with_increasing_seq():
    enc = MavEncoder(7, 1)
    a, b = heartbeat(enc), heartbeat(enc)
    assert a[0] == 0xFD and b[0] == 0xFD  # MAVLink 2 magic
    assert a[4] == 0 and b[4] == 1  # sequence numbers
    (m1, m2) = parse_packets(a + b)
    assert (m1.name, m1.sysid, m1.compid, m1.fields["type"]) == ("HEARTBEAT", 7, 1, 2)
    assert not m1.signed


def test_encoder_accepts_str_for_char_fields():
    (m,) = parse_packets(MavEncoder(1, 191).encode("STATUSTEXT", severity=2, text="FDI: motor 3"))
    assert m.fields["text"] == "FDI: motor 3"
    assert m.fields["severity"] == 2


def test_encoder_unknown_message_is_value_error():
    with pytest.raises(ValueError, match="unknown MAVLink message"):
        MavEncoder(1, 1).encode("NO_SUCH_MESSAGE")
    with pytest.raises(ValueError, match="unknown MAVLink message"):
        encode_packet(MavEncoder(1, 1), "NO_SUCH_MESSAGE")


def test_encode_packet_takes_a_field_called_name_and_shares_the_sequence():
    enc = MavEncoder(1, 191)
    a = encode_packet(enc, "NAMED_VALUE_FLOAT", time_boot_ms=5, name="FDI_F1", value=0.5)
    b = enc.encode("HEARTBEAT", type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
    (m,) = parse_packets(a)
    assert (m.name, m.fields["name"], m.fields["value"]) == ("NAMED_VALUE_FLOAT", "FDI_F1", 0.5)
    assert (a[4], b[4]) == (0, 1)


def test_signed_encoder_round_trip_and_unsigned_rejected():
    signed = heartbeat(MavEncoder(3, 1, signing_key=KEY, link_id=2))
    assert signed[2] & 0x01  # incompat flag: signed
    unsigned = heartbeat(MavEncoder(4, 1))
    got = parse_packets(signed + unsigned, signing_key=KEY, require_signing=True)
    assert [(m.sysid, m.signed) for m in got] == [(3, True)]
    wrong = parse_packets(signed, signing_key=bytes(32), require_signing=True)
    assert wrong == []


# --------------------------------------------------------------------- links
def test_udp_loopback_send_recv_and_timeout():
    port = free_udp_port()
    with open_link(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191) as rx, \
            open_link(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1) as tx:
        tx.send("HEARTBEAT", type=2, autopilot=3, base_mode=128, custom_mode=0, system_status=4)
        tx.send_bytes(MavEncoder(7, 1).encode("STATUSTEXT", severity=4, text="hi"))
        m1 = rx.recv(2.0)
        m2 = rx.recv(2.0)
        assert (m1.name, m1.sysid, m1.compid) == ("HEARTBEAT", 7, 1)
        assert m1.fields["base_mode"] == 128 and m1.t_wall > 0
        assert (m2.name, m2.fields["text"]) == ("STATUSTEXT", "hi")
        assert rx.recv(0.1) is None  # None means timeout only
        # the listener answers the address it heard from
        rx.send("STATUSTEXT", severity=2, text="back")
        back = tx.recv(2.0)
        assert (back.name, back.sysid, back.compid, back.fields["text"]) == ("STATUSTEXT", 1, 191, "back")


def test_udp_signing_require_drops_unsigned():
    port = free_udp_port()
    with open_link(f"udpin:127.0.0.1:{port}", signing_key=KEY, require_signing=True) as rx, \
            open_link(f"udpout:127.0.0.1:{port}", source_system=9, source_component=1) as tx:
        tx.send_bytes(heartbeat(MavEncoder(9, 1)))  # unsigned: dropped
        tx.send_bytes(heartbeat(MavEncoder(9, 1, signing_key=bytes(32))))  # wrong key: dropped
        tx.send_bytes(heartbeat(MavEncoder(9, 1, signing_key=KEY)))  # accepted
        m = rx.recv(2.0)
        assert m is not None and m.signed and m.sysid == 9
        assert rx.rejected == 2
        assert rx.recv(0.05) is None


def test_signing_link_signs_what_it_sends():
    port = free_udp_port()
    with open_link(f"udpin:127.0.0.1:{port}", signing_key=KEY, require_signing=True) as rx, \
            open_link(f"udpout:127.0.0.1:{port}", source_system=9, source_component=1,
                      signing_key=KEY) as tx:
        tx.send("HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=0, system_status=4)
        m = rx.recv(2.0)
        assert m is not None and m.signed


@pytest.mark.parametrize("conn", ["", "udpin:127.0.0.1", "udpin:127.0.0.1:notaport", "udpout:host:0",
                                  "bogus:1.2.3.4:5", "/dev/no-such-tty-mavfdi,57600",
                                  "/dev/no-such-tty-mavfdi,fast", "tcp:127.0.0.1:1"])
def test_bad_connection_strings_fail_in_one_line(conn):
    with pytest.raises(ConnectionFailed) as ei:
        open_link(conn).close()
    assert "\n" not in str(ei.value) and str(ei.value)


def test_require_signing_without_key_fails():
    with pytest.raises(ConnectionFailed, match="signing key"):
        open_link(f"udpin:127.0.0.1:{free_udp_port()}", require_signing=True)


def test_a_log_file_is_not_a_link(tmp_path):
    p = tmp_path / "flight.tlog"
    p.write_bytes(b"\x00" * 16)
    with pytest.raises(ConnectionFailed, match="is a file"):
        open_link(str(p))
