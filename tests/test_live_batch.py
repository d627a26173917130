"""The live monitor's datagram batches and the compiled payload decoder: the same as the per-message path.

* ``mavfdi.mavlink.decode`` (compiled, payload bytes) gives what ``gyro_record`` /
  ``servo_record`` give on pymavlink's decoded messages, for every gyro message type,
  zero-truncated MAVLink 2 payloads, other IMU instances and odd values;
* a flight fed to :class:`~mavfdi.live.LiveMonitor` as batches of datagrams (one compiled
  scan and one compiled detector loop per batch) gives the same events, status counts,
  alerts and detector state as the same packets fed one by one as pymavlink messages
  (:meth:`LiveMonitor.process`, the path of a signed link), with a reboot, foreign
  systems, bad packets and a gyro source switch mixed in.
"""

import json
import math

import numpy as np
import pytest

from mavfdi.live import LiveMonitor
from mavfdi.mavlink import MavEncoder, parse_packets
from mavfdi.mavlink.decode import gyro_columns, servo_columns
from mavfdi.mavlink.msgdefs import payload_dtype
from mavfdi.mavlink.stream import GYRO_PRIORITY, gyro_record, servo_record
from mavfdi.sim.emitter import EmitterConfig, write_simulated_log
from mavfdi.sim.plant import SimConfig
from mavfdi.mavlink import tlog_records
from mavfdi.vehicle import load_vehicle

from tests.support.batches import BatchLink, feed_batches, tlog_datagrams
from tests.support.flights import gyro_packet, hb, servo_packet

VEH = load_vehicle("quad-x-450")


def _payload_array(name: str, packets: list[bytes]) -> np.ndarray:
    dt = payload_dtype(name)
    rows = []
    for p in packets:
        hl = 10 if p[0] == 0xFD else 6
        pl = p[hl:hl + p[1]]
        rows.append(pl + bytes(dt.itemsize - len(pl)))
    return np.frombuffer(b"".join(rows), dt)


@pytest.mark.parametrize("name", GYRO_PRIORITY)
def test_compiled_gyro_decoder_is_gyro_record(name):
    enc = MavEncoder(1, 1)
    rng = np.random.default_rng(3)
    pkts = []
    for k in range(300):
        rate = tuple(float(x) for x in rng.normal(0, 3, 3))
        if k % 17 == 0:
            rate = (0.0, 0.0, 0.0)                      # all zero: MAVLink 2 truncates the payload
        us = int(rng.integers(0, 2**40)) if k % 5 else 2**63 + int(rng.integers(0, 2**62))
        if name in ("HIGHRES_IMU", "RAW_IMU") and k % 7 == 3:
            fields = {"HIGHRES_IMU": dict(time_usec=us, xacc=0, yacc=0, zacc=0, xgyro=rate[0], ygyro=rate[1],
                                          zgyro=rate[2], xmag=0, ymag=0, zmag=0, abs_pressure=0,
                                          diff_pressure=0, pressure_alt=0, temperature=0,
                                          fields_updated=int(rng.integers(0, 2**16)), id=int(k % 3)),
                      "RAW_IMU": dict(time_usec=us, xacc=0, yacc=0, zacc=0, xgyro=int(rate[0] * 1000),
                                      ygyro=int(rate[1] * 1000), zgyro=int(rate[2] * 1000), xmag=0, ymag=0,
                                      zmag=0, id=int(k % 3), temperature=0)}[name]
            pkts.append(enc.encode(name, **fields))
        else:
            pkts.append(gyro_packet(enc, name, us, int(rng.integers(0, 2**32)), rate))
    msgs = [m for p in pkts for m in parse_packets(p)]
    assert len(msgs) == len(pkts)
    keep, boot, x, y, z = gyro_columns(name, _payload_array(name, pkts))
    for m, k, b, xx, yy, zz in zip(msgs, keep, boot, x, y, z):
        rec = gyro_record(name, m.raw)
        assert bool(k) == (rec is not None)
        if rec is not None:
            assert (int(b), float(xx), float(yy), float(zz)) == rec


def test_compiled_servo_decoder_is_servo_record():
    enc = MavEncoder(1, 1)
    pkts = [servo_packet(enc, us) for us in (0, 1, 2**32 - 1, 123456789)]
    pkts.append(enc.encode("SERVO_OUTPUT_RAW", time_usec=5, port=1, **{f"servo{i}_raw": 1000 + i for i in range(1, 17)}))
    pkts.append(enc.encode("SERVO_OUTPUT_RAW", time_usec=7, port=0, **{f"servo{i}_raw": 0 for i in range(1, 17)}))
    msgs = [m for p in pkts for m in parse_packets(p)]
    keep, raw, pwm = servo_columns(_payload_array("SERVO_OUTPUT_RAW", pkts))
    for m, k, r, pw in zip(msgs, keep, raw, pwm):
        rec = servo_record(m.raw)
        assert bool(k) == (rec is not None)
        if rec is not None:
            assert (int(r), tuple(int(v) for v in pw)) == rec


def _mixed_flight(tmp_path):
    """A simulated flight with a motor fault, plus a reboot, foreign systems, corrupt packets
    and a better gyro message appearing half way (datagrams, in arrival order)."""
    p = tmp_path / "f.tlog"
    write_simulated_log(p, VEH, SimConfig(fault_rotor=3, fault_f=0.5, fault_onset_s=12.0, seed=5),
                        EmitterConfig(rates_hz={"SCALED_IMU": 200, "SERVO_OUTPUT_RAW": 100}), duration_s=20.0,
                        force=True)
    data = p.read_bytes()
    recs = tlog_records(data)
    other = MavEncoder(7, 1)
    out = []
    rng = np.random.default_rng(11)
    for i, r in enumerate(recs):
        t = r.t_us / 1e6
        pkt = data[r.packet_start:r.end]
        out.append((t, pkt))
        if i % 50 == 0:                                   # another vehicle and a ground station
            out.append((t, hb(other) + servo_packet(other, i)))
            out.append((t, hb(MavEncoder(255, 190), mav_type=6, autopilot=8)))
        if i % 97 == 0:                                   # a corrupted copy
            b = bytearray(pkt)
            b[int(rng.integers(0, len(b)))] ^= 0x5A
            out.append((t, bytes(b)))
    # half way, HIGHRES_IMU from the vehicle too (it outranks SCALED_IMU), then a reboot of its clock
    enc = MavEncoder(1, 1)
    k0 = len(out) // 2
    extra = []
    for j, (t, _pkt) in enumerate(out[k0:k0 + 400]):
        extra.append((k0 + j, gyro_packet(enc, "HIGHRES_IMU", int((t - out[0][0]) * 1e6) + 10_000_000, 0,
                                         (0.01, 0.02, 0.03))))
    for pos, pkt in reversed(extra):
        out.insert(pos, (out[pos][0], pkt))
    return out


def _run(datagrams, batch: int | None):
    events = []
    mon = LiveMonitor(BatchLink(), VEH, values_hz=0, on_event=events.append, clock=lambda: 0.0)
    if batch is None:
        for t, d in datagrams:
            for m in parse_packets(d):
                m.t_wall = t
                mon.process(m)
    else:
        for s in range(0, len(datagrams), batch):
            part = datagrams[s:s + batch]
            off = 0
            for k, (_t, d) in enumerate(part):
                mon._buf[off:off + len(d)] = d
                off += len(d)
                mon._ends[k] = off
            mon.process_batch(len(part), part[-1][0])
    return mon, events


def test_batches_are_the_per_message_path(tmp_path):
    dgs = _mixed_flight(tmp_path)
    # one clock per batch: the per-message run sees each batch's last time too
    B = 13
    timed = []
    for s in range(0, len(dgs), B):
        part = dgs[s:s + B]
        timed += [(part[-1][0], d) for _t, d in part]
    ref, ev_ref = _run(timed, None)
    got, ev_got = _run(timed, B)
    assert json.dumps(ev_got) == json.dumps(ev_ref)
    assert any(e["type"] == "alert" and e["severity"] == "CRITICAL" for e in ev_got)
    assert got.vehicles.keys() == ref.vehicles.keys() == {1, 7}
    a, b = got.vehicles[1], ref.vehicles[1]
    assert list(a.status_steps) == list(b.status_steps) and sum(a.status_steps) > 2000
    assert a.stream.gyro_source == b.stream.gyro_source == "HIGHRES_IMU"
    decoded = set(GYRO_PRIORITY) | {"SERVO_OUTPUT_RAW", "HEARTBEAT", "PARAM_VALUE"}
    assert {k: v for k, v in a.stream.counts.items() if k in decoded} == \
        {k: v for k, v in b.stream.counts.items() if k in decoded}
    assert dict(a.stream.skipped) == dict(b.stream.skipped)
    assert a.detector.counters.as_dict() == b.detector.counters.as_dict()
    assert a.detector.n_steps == b.detector.n_steps
    assert np.array_equal(a.detector.last_row, b.detector.last_row)
    assert [x.to_json() for x in a.detector.alerts] == [x.to_json() for x in b.detector.alerts]
    # pymavlink's parser also passes corrupt packets of unknown ids on, the framer drops them
    assert dict(got.heard_total) == {k: v for k, v in ref.heard_total.items() if not k.startswith("UNKNOWN_")}
    assert got.link.bad > 0
    assert all(math.isfinite(v) for v in a.detector.f_hat)


def _hurry_trace(tmp_path, sim: SimConfig, vehicle=VEH):
    """A simulated flight fed as 50 ms batches (the settled wait): per batch, its time, the
    vehicle's hurry flag after it and the CRITICAL alerts it raised."""
    p = tmp_path / "h.tlog"
    write_simulated_log(p, vehicle, sim, EmitterConfig(rates_hz={"HIGHRES_IMU": 200, "SERVO_OUTPUT_RAW": 100}),
                        duration_s=16.0, force=True)
    dgs = tlog_datagrams(p)
    events = []
    mon = LiveMonitor(BatchLink(), vehicle, values_hz=0, on_event=events.append, clock=lambda: 0.0)
    out, n0 = [], 0
    for t_last in feed_batches(mon, dgs, 0.05):
        crit = [ev for ev in events[n0:] if ev["type"] == "alert" and ev["severity"] == "CRITICAL"]
        n0 = len(events)
        fv = mon.vehicles.get(1)
        out.append((t_last - dgs[0][0], fv.hurry if fv else True, crit))
    return out


@pytest.mark.parametrize("kind", ["thrust", "stuck"])
def test_the_monitor_hurries_before_an_alert_and_rests_when_settled(tmp_path, kind):
    """The settled wait (BATCH_SETTLED_S) saves wake-ups only if it never delays an alert:
    every batch that raises the first CRITICAL follows a batch that already asked for
    BATCH_S (a held test, a pinned output), and healthy flight mostly rests."""
    sim = (SimConfig(fault_rotor=2, fault_f=0.5, fault_onset_s=10.0, seed=3) if kind == "thrust" else
           SimConfig(fault_rotor=3, fault_kind="output_stuck", stuck_us=1000.0, fault_onset_s=10.0, seed=3))
    tr = _hurry_trace(tmp_path, sim)
    first = next(i for i, (_t, _h, c) in enumerate(tr) if c)
    assert 9.9 < tr[first][0] < 11.0
    assert tr[first - 1][1], "the batch before the first CRITICAL did not ask for BATCH_S"
    healthy = [h for t, h, _c in tr if 4.0 < t < 9.9]
    assert sum(healthy) <= 0.1 * len(healthy), f"hurried in {sum(healthy)} of {len(healthy)} healthy batches"
