"""mavfdi.mavlink.framing: one framer and CRC for the fast reader, the emitter and the fuzzer.

Frames the framer builds are read back by pymavlink and by the fast tlog scanner;
packets pymavlink builds are framed back byte for byte; the emitter's tlog splitter
and the tests' fuzzer walk records with the same functions.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from mavfdi.mavlink import (CRC_EXTRA, CRC_TABLE, MSG_ID, MavEncoder, TlogWriter, build_packet, crc, msgdefs,
                            framing, iter_frames, parse_packets, read_log, rewrite_crc, scan_frames, tlog_records)
from mavfdi.sim import emitter
from mavfdi.sim.emitter import EmitterConfig, run_to_tlog, split_tlog
from mavfdi.sim.plant import Plant, SimConfig
from mavfdi.vehicle import load_vehicle
from tests.support import fuzz

VEH = load_vehicle()
T_UNIX0 = 1_700_000_000.0


def payload(name: str, **fields) -> bytes:
    """A message's wire payload packed with the dialect's dtype (no pymavlink encoder)."""
    rec = np.zeros(1, msgdefs.payload_dtype(name))
    for k, v in fields.items():
        rec[k] = v
    return rec.tobytes()


def frame(name: str, seq: int, sysid: int = 1, compid: int = 1, v2: bool = True, **fields) -> bytes:
    mid = MSG_ID[name]
    return build_packet(mid, payload(name, **fields), sysid=sysid, compid=compid, seq=seq,
                        crc_extra=CRC_EXTRA[mid], v2=v2)


def test_x25_check_value():
    assert crc(b"123456789") == 0x6F91  # CRC-16/MCRF4XX of the standard check string
    assert crc(b"") == 0xFFFF


def test_packets_pymavlink_builds_are_framed_back_byte_for_byte():
    enc = MavEncoder(7, 42)
    pkts = [enc.encode("HIGHRES_IMU", time_usec=123456789, xacc=0.5, yacc=0, zacc=-9.8, xgyro=0.1, ygyro=-0.2,
                       zgyro=0.3, xmag=0, ymag=0, zmag=0, abs_pressure=0, diff_pressure=0, pressure_alt=0,
                       temperature=20, fields_updated=0x3F, id=0),
            enc.encode("HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=0, system_status=0),  # zeros cut
            enc.encode("STATUSTEXT", severity=2, text="FDI: motor 3")]
    got = list(iter_frames(b"".join(pkts), CRC_TABLE))
    assert [(f.sysid, f.compid, f.msgid) for f in got] == [(7, 42, 105), (7, 42, 0), (7, 42, 253)]
    for seq, (f, pkt) in enumerate(zip(got, pkts)):
        assert build_packet(f.msgid, f.payload, sysid=7, compid=42, seq=seq, crc_extra=CRC_EXTRA[f.msgid]) == pkt


def test_frames_the_framer_builds_are_read_by_pymavlink_and_by_the_fast_scanner(tmp_path):
    """A 2 s flight built with the framer alone (v2 gyro/servo, v1 heartbeats) into a tlog."""
    recs, seq = [], 0
    for k in range(3):
        recs.append((k * 1.0, frame("HEARTBEAT", seq, v2=False, type=2, autopilot=3, base_mode=128,
                                    system_status=4, mavlink_version=3)))
        seq += 1
    for k in range(1, 201):
        recs.append((k / 100, frame("HIGHRES_IMU", seq, time_usec=10_000_000 + k * 10_000, xgyro=0.1, ygyro=-0.2,
                                    zgyro=0.3, fields_updated=0x3F)))
        seq += 1
        if k % 4 == 0:
            pwm = {f"servo{i}_raw": 1500 + i for i in range(1, 17)}
            recs.append((k / 100 + 0.0005, frame("SERVO_OUTPUT_RAW", seq, time_usec=10_000_500 + k * 10_000, **pwm)))
            seq += 1
    recs.sort(key=lambda r: r[0])
    p = tmp_path / "framed.tlog"
    with TlogWriter(p) as w:
        for t, pkt in recs:
            w.write(T_UNIX0 + t, pkt)
    msgs = parse_packets(b"".join(pkt for _, pkt in recs))
    assert len(msgs) == len(recs)  # pymavlink accepts every frame (CRC, lengths, v1 and v2)
    assert msgs[0].fields["base_mode"] == 128 and msgs[1].fields["time_usec"] == 10_010_000
    ref, fast = read_log(p, VEH, fast=False), read_log(p, VEH, fast=True)
    assert fast.fast and not ref.fast
    for d in (ref, fast):
        assert len(d.arrays.gyro_t) == 200 and len(d.arrays.servo_t) == 50 and d.skipped == {}
        np.testing.assert_allclose(np.diff(d.arrays.gyro_t), 0.01, atol=1e-9)
        np.testing.assert_allclose(d.arrays.gyro[5], [0.1, -0.2, 0.3], atol=1e-7)
        np.testing.assert_array_equal(d.arrays.servo[0], 1500 + np.arange(1, 17))
    np.testing.assert_array_equal(ref.arrays.gyro_t, fast.arrays.gyro_t)
    np.testing.assert_array_equal(ref.arrays.servo_t, fast.arrays.servo_t)


def test_a_datagram_yields_only_its_good_packets():
    good1 = frame("HEARTBEAT", 0, sysid=3, type=2, autopilot=3, base_mode=128)
    v1 = frame("ATTITUDE", 1, sysid=4, compid=9, v2=False, time_boot_ms=1000, rollspeed=0.5)
    bad = bytearray(frame("ATTITUDE", 2, time_boot_ms=5, rollspeed=1.0))
    bad[12] ^= 0x01  # a payload bit: bad CRC
    liar = bytearray(frame("HEARTBEAT", 3, type=2, autopilot=3))
    liar[1] = 200  # a length that runs past the end of the datagram
    signed = MavEncoder(5, 1, signing_key=bytes(range(32))).encode(
        "HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=0, system_status=4)
    unknown = bytearray(frame("HEARTBEAT", 4))
    unknown[7:10] = (0xFFFFF0).to_bytes(3, "little")  # no such message: cannot be checked
    data = b"\x00\xfe" + good1 + bytes(bad) + bytes(unknown) + v1 + bytes(liar) + signed + b"junk"
    got = list(iter_frames(data, CRC_TABLE))
    assert [(f.sysid, f.compid, f.msgid) for f in got] == [(3, 1, 0), (4, 9, 30), (5, 1, 0)]
    assert got[0].offset == 2 and data[got[1].offset] == 0xFE
    assert got[1].payload == payload("ATTITUDE", time_boot_ms=1000, rollspeed=0.5)
    sc = scan_frames(data, CRC_EXTRA)
    assert list(sc.msgid) == [0, 30, 0] and list(sc.sysid) == [3, 4, 5] and list(sc.compid) == [1, 9, 1]
    assert sc.bad >= 4 and sc.garbage >= 1
    assert [(m.sysid, m.msgid) for m in parse_packets(good1 + v1 + signed)] == [(3, 0), (4, 30), (5, 0)]


def test_rewrite_crc_makes_an_edited_packet_valid_again():
    pkt = bytearray(frame("ATTITUDE", 0, time_boot_ms=1000, rollspeed=0.5))
    struct.pack_into("<I", pkt, framing.V2_HEADER_LEN, 2000)  # time_boot_ms, the first field
    assert parse_packets(bytes(pkt)) == []
    rewrite_crc(pkt, 0, CRC_EXTRA[MSG_ID["ATTITUDE"]])
    (m,) = parse_packets(bytes(pkt))
    assert m.fields["time_boot_ms"] == 2000


def test_tlog_header_is_big_endian_unix_microseconds():
    assert framing.tlog_header(1700000000123456) == struct.pack(">Q", 1700000000123456)
    with pytest.raises(ValueError):
        framing.tlog_header(-1)


def test_tlog_writer_record_format(tmp_path):
    pkt = MavEncoder(1, 1).encode("HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=0, system_status=4)
    p = tmp_path / "a.tlog"
    with TlogWriter(p) as w:
        w.write(1700000000.123456, pkt)
        w.write(1700000000.2, pkt)
    data = p.read_bytes()
    assert len(data) == 2 * (8 + len(pkt))
    assert struct.unpack(">Q", data[:8])[0] == 1700000000123456
    assert data[8:8 + len(pkt)] == pkt
    (r1, r2) = tlog_records(data)
    assert (r1.t_us, r1.msgid, r1.end, r2.start) == (1700000000123456, 0, 8 + len(pkt), 8 + len(pkt))


def test_emitter_fuzzer_and_reader_walk_the_same_records(tmp_path):
    """The simulator's tlog, split by the emitter, walked by the fuzzer's framing, framed with
    CRC checks and indexed by the fast reader: the same records, the same message counts."""
    assert emitter.tlog_records is framing.tlog_records and fuzz.tlog_records is framing.tlog_records
    assert fuzz.rewrite_crc is framing.rewrite_crc
    p = tmp_path / "sim.tlog"
    run_to_tlog(Plant(VEH, SimConfig(seed=2)), EmitterConfig(seed=2, send_params_at_start=True), 2.0, p)
    data = p.read_bytes()
    walked = tlog_records(data)
    split = split_tlog(data)
    framed = list(iter_frames(data, CRC_TABLE, tlog=True))
    assert len(walked) == len(split) == len(framed) > 500 and walked[-1].end == len(data)
    assert [r.start for r in walked] == [f.offset for f in framed]
    assert [r.msgid for r in walked] == [f.msgid for f in framed]
    assert [pkt for _, pkt in split] == [data[r.packet_start:r.end] for r in walked]
    counts = {}
    for f in framed:
        name = msgdefs.MSG_NAME[f.msgid]
        counts[name] = counts.get(name, 0) + 1
    assert read_log(p, VEH, fast=True).counts == counts == read_log(p, VEH, fast=False).counts
