"""The .tlog reader (mavfdi.mavlink.tlog through read_log) on real files: units, time, vehicles,
damaged input, and the fast scanner against pymavlink's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavfdi.errors import LogError
from mavfdi.mavlink import MavEncoder, read_log
from mavfdi.samples import ArmedSample, ClockReset, ParamSample
from mavfdi.vehicle import load_vehicle
from tests.support.flights import T_UNIX0, flight, hb, write_tlog

VEH = load_vehicle()


def test_highres_imu_read_with_units_times_and_metadata(tmp_path):
    p = write_tlog(tmp_path / "f.tlog", flight(2.0))
    d = read_log(p, VEH)
    a = d.arrays
    assert d.gyro_source == "HIGHRES_IMU" and d.sysid == 1 and d.compid == 1
    assert "time_usec" in d.time_source
    assert len(a.gyro_t) == 400 and len(a.servo_t) == 100
    np.testing.assert_allclose(a.gyro[0], [0.1, -0.2, 0.3], atol=1e-7)  # float32 rad/s
    np.testing.assert_array_equal(a.servo[0], 1500 + np.arange(1, 17))
    # vehicle boot clock: exactly 5 ms apart; log's first record is t = 0,
    # first gyro sample received 5 ms + 3 ms later
    np.testing.assert_allclose(np.diff(a.gyro_t), 0.005, atol=1e-9)
    assert a.gyro_t[0] == pytest.approx(0.008, abs=1e-6)
    assert a.servo_t[0] - a.gyro_t[0] == pytest.approx(0.0205 - 0.005, abs=1e-6)
    assert d.gyro_rate_hz == pytest.approx(200, rel=1e-6) and d.servo_rate_hz == pytest.approx(50, rel=1e-6)
    assert d.first_t_unix == pytest.approx(T_UNIX0)
    assert d.duration_s == pytest.approx(a.servo_t[-1] - a.gyro_t[0])
    assert d.counts["HIGHRES_IMU"] == 400 and d.counts["SERVO_OUTPUT_RAW"] == 100
    assert d.skipped == {} and d.missing == []
    assert any(isinstance(e, ArmedSample) and e.armed for e in a.events)


@pytest.mark.parametrize("gyro", ["SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU", "ATTITUDE"])
def test_each_gyro_message_units(tmp_path, gyro):
    p = write_tlog(tmp_path / "f.tlog", flight(0.5, gyro=gyro, gyro_hz=50))
    d = read_log(p, VEH)
    assert d.gyro_source == gyro
    assert len(d.arrays.gyro_t) == 25
    # SCALED_IMU* and RAW_IMU carry mrad/s ints: 0.1 rad/s -> 100 -> 0.1 rad/s
    np.testing.assert_allclose(d.arrays.gyro[3], [0.1, -0.2, 0.3], atol=1e-6)


def test_gyro_priority_highres_beats_scaled_beats_attitude(tmp_path):
    recs = (flight(0.5, gyro="ATTITUDE", gyro_hz=50, servo=False, rate=(9, 9, 9))
            + flight(0.5, gyro="SCALED_IMU2", gyro_hz=100, servo=False, rate=(0.2, 0.2, 0.2))
            + flight(0.5, gyro="HIGHRES_IMU", gyro_hz=200, rate=(0.1, 0.1, 0.1)))
    d = read_log(write_tlog(tmp_path / "a.tlog", recs), VEH)
    assert d.gyro_source == "HIGHRES_IMU" and len(d.arrays.gyro_t) == 100
    np.testing.assert_allclose(d.arrays.gyro[:, 0], 0.1, atol=1e-7)
    recs = (flight(0.5, gyro="ATTITUDE", gyro_hz=50, servo=False, rate=(9, 9, 9))
            + flight(0.5, gyro="SCALED_IMU3", gyro_hz=100, rate=(0.3, 0.3, 0.3))
            + flight(0.5, gyro="SCALED_IMU2", gyro_hz=100, servo=False, rate=(0.2, 0.2, 0.2)))
    d = read_log(write_tlog(tmp_path / "b.tlog", recs), VEH)
    assert d.gyro_source == "SCALED_IMU2"
    np.testing.assert_allclose(d.arrays.gyro[:, 0], 0.2, atol=1e-7)


def test_servo_time_usec_uint32_wrap_is_unwrapped(tmp_path):
    wrap_s = (1 << 32) / 1e6  # 4294.967296 s
    p = write_tlog(tmp_path / "w.tlog", flight(3.0, boot0_s=wrap_s - 1.5))
    d = read_log(p, VEH)
    a = d.arrays
    assert len(a.servo_t) == 150 and d.n_resets == 0
    assert np.all(np.diff(a.servo_t) > 0)
    np.testing.assert_allclose(np.diff(a.servo_t), 0.02, atol=1e-6)  # no jump at the wrap
    # servo stays on the gyro's clock across the wrap: 0.0005 s after a gyro tick
    k = np.searchsorted(a.gyro_t, a.servo_t[-1]) - 1
    assert a.servo_t[-1] - a.gyro_t[k] == pytest.approx(0.0005, abs=1e-6)


def test_reboot_mid_log_gives_clock_reset_and_monotonic_time(tmp_path):
    p = write_tlog(tmp_path / "r.tlog", flight(4.0, boot0_s=100.0, reboot_at_s=2.0))
    d = read_log(p, VEH)
    a = d.arrays
    resets = [e for e in a.events if isinstance(e, ClockReset)]
    assert len(resets) == 1 and "back" in resets[0].reason
    assert np.all(np.diff(a.gyro_t) > 0) and np.all(np.diff(a.servo_t) > 0)
    gap = np.max(np.diff(a.gyro_t))
    assert gap > 0.5  # downstream sees stale data across the reboot
    i = int(np.argmax(np.diff(a.gyro_t)))
    assert resets[0].t_s == pytest.approx(a.gyro_t[i + 1], abs=0.05)
    ev_t = [e.t_s for e in a.events]
    assert ev_t == sorted(ev_t)
    # almost nothing lost: the servo waits for the gyro clock after the reboot
    assert len(a.gyro_t) >= 799 and len(a.servo_t) >= 197


def test_mot_params_override_esc_and_rc3_fallback(tmp_path):
    params = {"MOT_PWM_MIN": 0.0, "MOT_PWM_MAX": 0.0, "RC3_MIN": 1100.0, "RC3_MAX": 1900.0,
              "MOT_SPIN_MIN": 0.1, "MOT_SPIN_MAX": 0.9, "MOT_THST_EXPO": 0.5}
    d = read_log(write_tlog(tmp_path / "p.tlog", flight(0.5, params=params)), VEH)
    assert d.esc_overrides == pytest.approx({"pwm_min": 1100.0, "pwm_max": 1900.0, "spin_min": 0.1,
                                             "spin_max": 0.9, "thrust_expo": 0.5})
    e = d.vehicle.esc
    assert (e.pwm_min, e.pwm_max, e.thrust_expo) == (1100.0, 1900.0, 0.5)
    assert e.spin_min == pytest.approx(0.1)
    assert any("RC3_MIN" in n for n in d.notes)
    assert [x.name for x in d.arrays.events if isinstance(x, ParamSample)][:2] == ["MOT_PWM_MIN", "MOT_PWM_MAX"]
    # explicit MOT_PWM_* win over RC3
    d = read_log(write_tlog(tmp_path / "q.tlog", flight(0.5, params={"MOT_PWM_MIN": 1050.0, "RC3_MIN": 1100.0})), VEH)
    assert d.esc_overrides == {"pwm_min": 1050.0}
    # no params: the vehicle file's values, unchanged
    d = read_log(write_tlog(tmp_path / "n.tlog", flight(0.5)), VEH)
    assert d.esc_overrides == {} and d.vehicle.esc == VEH.esc


def test_multi_vehicle_ignores_gcs_and_component_and_sysid_chooses(tmp_path):
    gcs = MavEncoder(255, 190)
    gcs_recs = [(T_UNIX0 + 0.1 * i, hb(gcs, mav_type=6, autopilot=8)) for i in range(200)]
    # a companion on the vehicle's sysid sends lots of ATTITUDE and servo: not the vehicle
    comp = flight(2.0, gyro="ATTITUDE", sysid=1, compid=191, gyro_hz=400, rate=(5, 5, 5))
    comp[0] = (T_UNIX0, hb(MavEncoder(1, 191), mav_type=18, autopilot=8))
    v1 = flight(2.0, sysid=1, compid=1, rate=(0.1, 0.1, 0.1))
    v2 = flight(2.0, sysid=2, compid=1, gyro_hz=100, rate=(0.2, 0.2, 0.2))
    p = write_tlog(tmp_path / "m.tlog", gcs_recs, comp, v1, v2)
    d = read_log(p, VEH)
    assert (d.sysid, d.compid) == (1, 1)  # the most frequent multirotor, not the companion
    np.testing.assert_allclose(d.arrays.gyro[:, 0], 0.1, atol=1e-7)
    assert set(d.vehicles) == {1, 2}
    d2 = read_log(p, VEH, sysid=2)
    assert d2.sysid == 2 and len(d2.arrays.gyro_t) == 200
    np.testing.assert_allclose(d2.arrays.gyro[:, 0], 0.2, atol=1e-7)
    with pytest.raises(LogError, match="sysid 7"):
        read_log(p, VEH, sysid=7)


# ------------------------------------------------------------- bad input
def one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert msg and "\n" not in msg
    return msg


def _file(d, name, data):
    p = d / name
    p.write_bytes(data)
    return p


@pytest.mark.parametrize("make,match", [
    (lambda d: d / "missing.tlog", "no such file"),
    (lambda d: d, "directory"),
    (lambda d: _file(d, "empty.tlog", b""), "empty"),
    (lambda d: _file(d, "rand.tlog", np.random.default_rng(1).bytes(50_000)), "no MAVLink|no vehicle"),
    (lambda d: _file(d, "notes.txt", b"just some text\n" * 1000), "no MAVLink|no vehicle"),
    (lambda d: _file(d, "x.bin", b"hello" * 100), "dataflash"),
    (lambda d: _file(d, "x.log", b"FMT, 9, 23, PARM, QNf\nnothing else\n"), "."),
])
@pytest.mark.parametrize("fast", [True, False])
def test_bad_files_are_one_line_log_errors(tmp_path, make, match, fast):
    with pytest.raises(LogError, match=match) as ei:
        read_log(make(tmp_path), VEH, fast=fast)
    one_line(ei)


@pytest.mark.parametrize("fast", [True, False])
def test_truncated_tlog_reads_what_it_can(tmp_path, fast):
    p = write_tlog(tmp_path / "t.tlog", flight(2.0))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2 + 7])  # cut inside a record
    d = read_log(p, VEH, fast=fast)
    assert 150 < len(d.arrays.gyro_t) < 250 and len(d.arrays.servo_t) > 30


@pytest.mark.parametrize("fast", [True, False])
def test_corrupt_records_are_skipped_and_counted(tmp_path, fast):
    p = write_tlog(tmp_path / "c.tlog", flight(2.0))
    data = bytearray(p.read_bytes())
    rec = 8 + len(MavEncoder(1, 1).encode("HIGHRES_IMU", time_usec=0, xacc=0, yacc=0, zacc=0, xgyro=1,
                                          ygyro=1, zgyro=1, xmag=0, ymag=0, zmag=0, abs_pressure=0,
                                          diff_pressure=0, pressure_alt=0, temperature=0,
                                          fields_updated=1, id=0))
    rng = np.random.default_rng(3)
    # flip one payload bit in 10 HIGHRES_IMU records (CRC then fails)
    starts = [i for i in range(len(data) - 30) if data[i + 8] == 0xFD and data[i + 15] == 105]
    for s in rng.choice(starts, 10, replace=False):
        data[s + 8 + 10 + 20] ^= 0x10
    # and insert garbage between two records
    data[starts[5]:starts[5]] = b"\x00garbage\xfe\xfd\x01" * 3
    p.write_bytes(bytes(data))
    d = read_log(p, VEH, fast=fast)
    assert d.skipped.get("bad_crc") == 10
    # the garbage holds fake packet starts (0xFE/0xFD) that swallow a few real
    # records before the framing finds its way back, as in pymavlink's reader
    assert 380 <= len(d.arrays.gyro_t) <= 390 and len(d.arrays.servo_t) >= 98
    assert rec > 0


@pytest.mark.parametrize("fast", [True, False])
def test_tlog_without_gyro_or_without_servo_says_what_is_missing(tmp_path, fast):
    d = read_log(write_tlog(tmp_path / "ns.tlog", flight(1.0, servo=False)), VEH, fast=fast)
    assert d.missing == ["servo"] and len(d.arrays.gyro_t) == 200
    assert any("SERVO_OUTPUT_RAW" in n for n in d.notes)
    enc = MavEncoder(1, 1)
    recs = [(t, b) for t, b in flight(3.0) if b[7] != 105]  # drop HIGHRES_IMU (msgid 105)
    d = read_log(write_tlog(tmp_path / "ng.tlog", recs), VEH, fast=fast)
    assert d.missing == ["gyro"] and d.gyro_source is None
    assert len(d.arrays.servo_t) > 40  # servo alone after waiting 2 s for a gyro clock
    assert any("no gyro" in n for n in d.notes)
    only_hb = [(T_UNIX0 + i, hb(enc)) for i in range(5)]
    with pytest.raises(LogError, match="nothing to analyse") as ei:
        read_log(write_tlog(tmp_path / "hb.tlog", only_hb), VEH, fast=fast)
    one_line(ei)


# ------------------------------------------------------------- fast path
def assert_same_samples(a, b):
    A, B = a.arrays, b.arrays
    for k in ("gyro_t", "gyro", "servo_t", "servo"):
        x, y = getattr(A, k), getattr(B, k)
        assert x.shape == y.shape, k
        np.testing.assert_array_equal(x, y, err_msg=k)
    assert A.events == B.events
    assert (a.gyro_source, a.sysid, a.compid, a.counts, a.esc_overrides) == \
        (b.gyro_source, b.sysid, b.compid, b.counts, b.esc_overrides)
    assert a.skipped.get("bad_crc", 0) == b.skipped.get("bad_crc", 0)
    assert (a.params, a.vehicle_params, a.frame_texts) == (b.params, b.vehicle_params, b.frame_texts)


def _mutate(data: bytes, seed: int) -> bytes:
    """Seeded corruption: bit flips, garbage, a lying length, a duplicated and a moved record."""
    rng = np.random.default_rng(seed)
    b = bytearray(data)
    for _ in range(20):
        i = int(rng.integers(0, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
    starts = [i for i in range(0, len(b) - 20) if b[i + 8] == 0xFD]
    s = int(rng.choice(starts))
    b[s + 9] = int(rng.integers(0, 256))  # a length field that lies
    s = int(rng.choice(starts))
    b[s:s] = rng.bytes(int(rng.integers(1, 40)))  # garbage between records
    s, e = sorted(int(x) for x in rng.choice(starts[:-1], 2, replace=False))
    rec = bytes(b[s:s + 8 + 12 + b[s + 9]])
    b[e:e] = rec  # duplicated (and so reordered) record
    return bytes(b)


def test_fast_path_identical_to_pymavlink(tmp_path):
    logs = {
        "clean": write_tlog(tmp_path / "clean.tlog", flight(3.0)),
        "scaled": write_tlog(tmp_path / "scaled.tlog", flight(2.0, gyro="SCALED_IMU2", gyro_hz=100,
                                                          params={"MOT_PWM_MIN": 0.0, "RC3_MIN": 1100.0})),
        "reboot": write_tlog(tmp_path / "reboot.tlog", flight(3.0, reboot_at_s=1.5)),
        "wrap": write_tlog(tmp_path / "wrap.tlog", flight(3.0, boot0_s=(1 << 32) / 1e6 - 1.0)),
        "multi": write_tlog(tmp_path / "multi.tlog", flight(2.0, sysid=1), flight(2.0, sysid=2),
                            [(T_UNIX0 + i * 0.1, hb(MavEncoder(255, 190), 6, autopilot=8)) for i in range(20)]),
    }
    clean = logs["clean"].read_bytes()
    truncated = tmp_path / "truncated.tlog"
    truncated.write_bytes(clean[: len(clean) * 2 // 3 + 5])
    logs["truncated"] = truncated
    for seed in range(6):
        q = tmp_path / f"corrupt{seed}.tlog"
        q.write_bytes(_mutate(clean, seed))
        logs[f"corrupt{seed}"] = q
    n_fast = 0
    for name, path in logs.items():
        ref = read_log(path, VEH, fast=False)
        fast = read_log(path, VEH, fast=True)
        assert not ref.fast
        n_fast += fast.fast
        assert_same_samples(ref, fast)
    assert n_fast >= len(logs) - 2  # the fast decoder declined at most rarely
    assert read_log(logs["corrupt0"], VEH).skipped.get("bad_crc", 0) > 0


SHIPPED = sorted((Path(__file__).resolve().parent.parent / "logs").glob("*.tlog"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_fast_path_identical_on_the_shipped_logs(path, tmp_path):
    """The fast path yields exactly pymavlink's samples on every log in logs/,
    and on a corrupted copy of it."""
    assert SHIPPED, "logs/ holds no .tlog"
    veh = load_vehicle(path.with_suffix(".toml"))
    ref, fast = read_log(path, veh, fast=False), read_log(path, veh, fast=True)
    assert fast.fast and len(ref.arrays.gyro_t) > 50
    assert_same_samples(ref, fast)
    # the frame's parameters and the "Frame:" text, read alike by both paths
    assert fast.frame_texts == ["Frame: QUAD/X"] and fast.vehicle_params["FRAME_CLASS"] == 1
    assert fast.vehicle_params["SERVO4_FUNCTION"] == 36 and "MOT_THST_HOVER" in fast.vehicle_params
    bad = tmp_path / "corrupt.tlog"
    bad.write_bytes(_mutate(path.read_bytes(), 3))
    ref, fast = read_log(bad, veh, fast=False), read_log(bad, veh, fast=True)
    assert_same_samples(ref, fast)
