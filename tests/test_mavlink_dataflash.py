"""Dataflash .bin logs: IMU gyro, RCOU, PARM MOT_* with the RC3 fallback, through analyze.

The log is written here in the dataflash format (FMT records, then IMU / RCOU /
PARM records) from a simulated flight, so the test needs no third-party file.
"""

import pytest

from mavfdi.analysis import analyze_file
from mavfdi.mavlink import read_log
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.vehicle import load_vehicle
from tests.support import flights


def write_bin(path, res, params):
    return flights.write_bin(path, res.gyro_t, res.gyro, res.servo_t, res.servo, params)


@pytest.fixture(scope="module")
def flight():
    v = load_vehicle(None)
    return v, simulate_flight(v, SimConfig(fault_rotor=2, fault_f=0.6, fault_onset_s=8.0, seed=3), 14.0, 100.0, 50.0)


def test_bin_reader_takes_imu_rcou_and_resolves_pwm_range_from_rc3(tmp_path, flight):
    v, res = flight
    p = write_bin(tmp_path / "f.bin", res, {"MOT_PWM_MIN": 0.0, "MOT_PWM_MAX": 0.0, "RC3_MIN": 1100.0,
                                           "RC3_MAX": 1900.0, "MOT_THST_EXPO": 0.5})
    d = read_log(p, v)
    assert d.gyro_source == "IMU"
    assert len(d.arrays.gyro_t) == len(res.gyro_t) and len(d.arrays.servo_t) == len(res.servo_t)
    assert d.esc_overrides["pwm_min"] == 1100.0 and d.esc_overrides["pwm_max"] == 1900.0
    assert d.esc_overrides["thrust_expo"] == pytest.approx(0.5)
    assert d.vehicle.esc.pwm_min == 1100.0
    assert d.arrays.gyro[10] == pytest.approx(res.gyro[10], abs=1e-6)   # float32 on disk


def test_bin_analysis_finds_the_fault(tmp_path, flight):
    v, res = flight
    p = write_bin(tmp_path / "f.bin", res, {"MOT_PWM_MIN": 0.0, "MOT_PWM_MAX": 0.0, "RC3_MIN": 1000.0,
                                           "RC3_MAX": 2000.0, "MOT_THST_EXPO": 0.65})
    r = analyze_file(p, v)
    assert r["verdict"]["rotor"] == 2
    assert r["verdict"]["f"] == pytest.approx(0.6, abs=0.05)
    # onset: simulated 8 s = boot 13 s, the first record at boot 0.001 s
    assert r["verdict"]["onset_s"] == pytest.approx(13.0, abs=0.5)


def _arducopter32_bin(path, res):
    """A log as ArduCopter 3.2 writes it: TimeMS clocks, RCOU Chan1.., and EV records with no
    time of their own, the "armed" one before the first IMU record."""
    import struct

    from tests.support.flights import _fmt

    out = bytearray()
    out += _fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += _fmt(129, "PARM", "INf", "TimeMS,Name,Value")
    out += _fmt(130, "IMU", "Ifff", "TimeMS,GyrX,GyrY,GyrZ")
    out += _fmt(131, "RCOU", "IHHHHHHHH", "TimeMS,Chan1,Chan2,Chan3,Chan4,Chan5,Chan6,Chan7,Chan8")
    out += _fmt(132, "EV", "B", "Id")
    for k, v in {"FRAME": 1.0, "RC3_MIN": 1000.0, "RC3_MAX": 2000.0}.items():
        out += b"\xa3\x95\x81" + struct.pack("<I16sf", 1, k.encode(), v)
    out += b"\xa3\x95\x84" + struct.pack("<B", 10)          # armed, before any timed record
    ev = sorted([(t, 0, i) for i, t in enumerate(res.gyro_t)] + [(t, 1, i) for i, t in enumerate(res.servo_t)])
    for t, kind, i in ev:
        ms = int(round((t + 400.0) * 1e3))
        if kind == 0:
            out += b"\xa3\x95\x82" + struct.pack("<Ifff", ms, *res.gyro[i])
        else:
            out += b"\xa3\x95\x83" + struct.pack("<IHHHHHHHH", ms, *[int(x) for x in res.servo[i][:4]], 0, 0, 0, 0)
    out += b"\xa3\x95\x84" + struct.pack("<B", 11)          # disarmed
    path.write_bytes(bytes(out))
    return path


def test_arducopter_32_log_reads_chan_outputs_and_an_arming_before_the_first_imu(tmp_path):
    v = load_vehicle(None)
    res = simulate_flight(v, SimConfig(seed=5), 14.0, 50.0, 10.0)
    p = _arducopter32_bin(tmp_path / "ac32.bin", res)
    d = read_log(p, v)
    assert d.time_source.startswith("dataflash TimeMS")
    assert d.arrays.servo[:, :4].min() > 1000          # Chan1..4, not zeros
    armed = [e for e in d.arrays.events if type(e).__name__ == "ArmedSample"]
    assert [e.armed for e in armed] == [True, False]
    assert armed[0].t_s == pytest.approx(0.0)          # at the log's start, not 400 s before it
    r = analyze_file(p)
    assert r["verdict"]["status"] == "healthy", r["verdict"]
    assert r["status_counts"].get("disarmed", 0) <= 1
