"""The boot clock (mavfdi.mavlink.clock): the array form equals the per-record form, record by
record, and reboot logs come out exactly as the per-record assembler made them."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from mavfdi.mavlink import VehicleStream, read_log
from mavfdi.mavlink.clock import BootClock
from mavfdi.mavlink.logfile import _choose_vehicle, _select, assemble_samples, check_path
from mavfdi.mavlink.tlog import decode_tlog_fast, decode_tlog_pymavlink
from mavfdi.mavlink.dataflash import decode_dataflash
from mavfdi.samples import ClockReset, GyroSample, SampleArrays, ServoSample
from mavfdi.vehicle import load_vehicle
from tests.support import fuzz
from tests.support.clock_cases import DIR, cases, summary
from tests.support.flights import T_UNIX0, MavEncoder, flight, gyro_packet, hb, write_tlog

VEH = load_vehicle()


def per_record(st: VehicleStream, g, s, h, p, t0) -> tuple[SampleArrays, Counter]:
    """The reference: every record, in file order, through the live path's per-record calls."""
    recs = []
    for kind, tb in enumerate((g, s, h, p)):
        if tb is not None:
            recs += [(o, kind, i) for i, o in enumerate(tb["ofs"].tolist())]
    gt, gv, srt, sv, ev = [], [], [], [], []
    for _, kind, i in sorted(recs):
        if kind == 0:
            out = st.feed_gyro(float(g["hdr"][i]) - t0, int(g["boot"][i]), float(g["x"][i]), float(g["y"][i]),
                               float(g["z"][i]))
        elif kind == 1:
            out = st.feed_servo(float(s["hdr"][i]) - t0, int(s["raw"][i]), s["pwm"][i])
        elif kind == 2:
            out = st.feed_heartbeat(float(h["hdr"][i]) - t0, int(h["base_mode"][i]))
        else:
            out = st.feed_param(float(p["hdr"][i]) - t0, p["name"][i], float(p["value"][i]))
        for smp in out:
            if isinstance(smp, GyroSample):
                gt.append(smp.t_s)
                gv.append(smp.omega_rad_s)
            elif isinstance(smp, ServoSample):
                srt.append(smp.t_s)
                sv.append(smp.pwm_us)
            else:
                ev.append(smp)
    return SampleArrays(np.array(gt, float), np.array(gv, float).reshape(-1, 3), np.array(srt, float),
                        np.array(sv, float).reshape(-1, 16), ev), st.skipped


def _decoded(path: Path):
    p, kind = check_path(path)
    if kind != "tlog":
        return [decode_dataflash(p, kind, None)]
    out = [decode_tlog_pymavlink(p, None)]
    fast = decode_tlog_fast(p, None)
    return out + ([fast] if fast is not None else [])


def assert_array_form_is_per_record(path: Path) -> int:
    """Both forms on every vehicle component of ``path``; returns the clock resets seen."""
    resets = 0
    for dec in _decoded(path):
        if not dec.counts and dec.single_key is None:
            continue
        key, _, _ = _choose_vehicle(dec, None, path)
        if key is None:
            continue
        g = None
        for name in dec.gyro_priority:
            tb = _select(dec.gyro.get(name), key)
            if tb is not None and len(tb["ofs"]):
                g = tb
                break
        s, h, p = (_select(t, key) for t in (dec.servo, dec.heartbeat, dec.param))
        t0 = dec.t0 or 0.0
        a, ska = assemble_samples(VehicleStream(*key, gyro_source="x", servo_wraps=dec.servo_wraps), g, s, h, p, t0)
        b, skb = per_record(VehicleStream(*key, gyro_source="x", servo_wraps=dec.servo_wraps), g, s, h, p, t0)
        for k in ("gyro_t", "gyro", "servo_t", "servo"):
            x, y = getattr(a, k), getattr(b, k)
            assert x.shape == y.shape, (path.name, k)
            np.testing.assert_array_equal(x, y, err_msg=f"{path.name} {k}")
        assert a.events == b.events, path.name
        assert +ska == +skb, path.name
        resets += sum(isinstance(e, ClockReset) for e in a.events)
    return resets


@pytest.mark.parametrize("path", cases(), ids=[p.name for p in cases()])
def test_reboot_logs_come_out_as_the_per_record_assembler_made_them(path):
    """tests/data/clock/*.expected.json were computed by the per-record assembler before the
    array form replaced it: every time, value, reset, armed/param event and drop count."""
    want = json.loads((DIR / f"{path.stem}.expected.json").read_text())
    got = summary(path)
    assert got == want
    assert any(e[0] == "reset" for e in got["events"])  # every case reboots


@pytest.mark.parametrize("path", cases(), ids=[p.name for p in cases()])
def test_array_form_equals_per_record_form_on_the_clock_cases(path):
    assert assert_array_form_is_per_record(path) >= 1


def test_array_form_equals_per_record_form_on_flights_and_shipped_logs(tmp_path):
    logs = [
        write_tlog(tmp_path / "clean.tlog", flight(3.0, params={"MOT_SPIN_MIN": 0.1})),
        write_tlog(tmp_path / "scaled.tlog", flight(2.0, gyro="SCALED_IMU2", gyro_hz=100)),
        write_tlog(tmp_path / "wrap.tlog", flight(3.0, boot0_s=(1 << 32) / 1e6 - 1.0)),
        write_tlog(tmp_path / "servo-only.tlog", [(t, b) for t, b in flight(4.0) if b[7] != 105]),
        # two autopilots on one sysid/compid, 1 ms apart: the clock resets at almost every record
        write_tlog(tmp_path / "two-clocks.tlog", flight(1.0, boot0_s=100.0),
                   flight(1.0, boot0_s=1000.0, t_unix0=T_UNIX0 + 0.001)),
    ]
    logs += sorted((Path(__file__).resolve().parents[1] / "logs").glob("*.tlog"))
    resets = {p.stem: assert_array_form_is_per_record(p) for p in logs}
    assert resets["clean"] == 0 and resets["two-clocks"] > 300
    clean = read_log(logs[0], VEH)
    assert len(clean.arrays.gyro_t) == 600 and clean.params == {"MOT_SPIN_MIN": pytest.approx(0.1)}


def test_array_form_equals_per_record_form_on_fuzzed_clocks(tmp_path):
    """Seeded mutations that lie about time (message and header times moved, records
    duplicated and reordered) of a reboot log: many resets, drops of every kind."""
    base = (DIR / "reboot-servo-first.tlog").read_bytes()
    ops = ["message_time_back", "reorder_records", "duplicate_records", "header_time_back"]
    resets = 0
    q = tmp_path / "m.tlog"
    for seed in range(60):
        q.write_bytes(fuzz.mutate(base, 4000 + seed, ops=ops, max_ops=6).data)
        resets += assert_array_form_is_per_record(q)
    assert resets > 60


def test_absurd_boot_times_are_computed_exactly(tmp_path):
    """time_usec near 2**63 (valid CRC): the array form works with Python ints there, like
    the per-record clock, instead of overflowing int64."""
    enc = MavEncoder(1, 1)
    recs = flight(2.0, gyro_hz=50, servo_hz=25)
    for k, us in enumerate((2**63 - 10, 2**62, 2**53 + 1, 5)):
        t = T_UNIX0 + 0.3 * (k + 1) + 0.0001
        recs.append((t, gyro_packet(enc, "HIGHRES_IMU", us, 0, (0.1, -0.2, 0.3))))
    p = write_tlog(tmp_path / "absurd.tlog", recs, [(T_UNIX0 + 2.5, hb(enc))])
    assert assert_array_form_is_per_record(p) >= 2
    d = read_log(p, VEH)
    assert np.all(np.isfinite(d.arrays.gyro_t)) and np.all(np.diff(d.arrays.gyro_t) > 0)


def _clock_state(c):
    return {k: getattr(c, k) for k in ("anchor_boot", "anchor_out", "boot_max", "last_gyro", "last_servo",
                                       "gyro_ref", "gyro_ref_hdr", "servo_first_hdr", "servo_alone", "servo_k",
                                       "servo_last_raw", "last_out", "n_resets", "_pending_reason")} | \
        {"skipped": dict(c.skipped)}


@pytest.mark.parametrize("wraps", [True, False])
def test_compiled_clock_is_the_per_record_clock(wraps):
    """The live monitor's compiled clock (clock_gyro / clock_servo on a record) against
    BootClock, record by record, on random streams with reboots, jumps, out-of-order and
    wrapping servo times and absurd values (declined by the compiled form, then taken by
    BootClock's path from the handed-back state, as the monitor does)."""
    from mavfdi.jit import new_record
    from mavfdi.mavlink.clock import CLK_DECLINE, CLK_PLACED, CLOCK_DTYPE, clock_gyro, clock_servo, reset_reason
    declined = resets = 0
    for seed in range(120):
        rng = np.random.default_rng(seed)
        ref, got = BootClock(servo_wraps=wraps), BootClock(servo_wraps=wraps)
        rec = new_record(CLOCK_DTYPE)
        in_rec = False
        hdr, boot = 0.0, int(rng.integers(0, 10**7))
        for _ in range(300):
            hdr += float(rng.uniform(0, 0.02))
            r = rng.random()
            boot += (-int(rng.integers(0, 3_000_000)) if r < 0.03 else
                     int(rng.integers(0, 5_000_000)) if r < 0.05 else int(rng.integers(0, 20000)))
            g = bool(rng.random() < 0.5)
            v = boot if g else (boot + int(rng.integers(-1000, 1000))) % (1 << 32)
            if rng.random() < 0.01:
                v = int(rng.choice([2**63 - 10, 2**62, 2**53 + 1, -2**60]))
            out = []
            want = (ref.gyro(hdr, v, out) if g else ref.servo(hdr, v, out), [(e.t_s, e.reason) for e in out])
            if not in_rec:
                in_rec = got.to_record(rec)
            if in_rec:
                cs, t, emitted = (clock_gyro if g else clock_servo)(rec[0], hdr, v)
                if cs == CLK_DECLINE:
                    declined += 1
                    got.from_record(rec)
                    in_rec = False
            if in_rec:
                have = (t if cs == CLK_PLACED else None,
                        [(float(rec[0]["reset_t"]), reset_reason(int(rec[0]["reset_back"])))] if emitted else [])
            else:
                out = []
                have = (got.gyro(hdr, v, out) if g else got.servo(hdr, v, out), [(e.t_s, e.reason) for e in out])
            assert have == want
            resets += bool(want[1])
        if in_rec:
            got.from_record(rec)
        assert _clock_state(got) == _clock_state(ref)
    assert declined > 10 and resets > 50
