"""Dataflash .bin logs: IMU gyro, RCOU, PARM MOT_* with the RC3 fallback, through analyze.

The log is written here in the dataflash format (FMT records, then IMU / RCOU /
PARM records) from a simulated flight, so the test needs no third-party file.
"""

import struct

import pytest

from mavfdi.analysis import analyze_file
from mavfdi.mavlink_io import read_log
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.vehicle import load_vehicle

_CH = {"Q": "Q", "f": "f", "H": "H", "N": "16s", "B": "B", "n": "4s", "Z": "64s"}


def _fmt(typ: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(_CH[c] for c in fmt))
    return b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(), cols.encode())


def write_bin(path, res, params, boot0_s=5.0):
    out = bytearray()
    out += _fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
    out += _fmt(129, "PARM", "QNf", "TimeUS,Name,Value")
    out += _fmt(130, "IMU", "Qfff", "TimeUS,GyrX,GyrY,GyrZ")
    out += _fmt(131, "RCOU", "QHHHH", "TimeUS,C1,C2,C3,C4")
    for k, v in params.items():
        out += b"\xa3\x95\x81" + struct.pack("<Q16sf", 1000, k.encode(), v)
    ev = sorted([(t, 0, i) for i, t in enumerate(res.gyro_t)] + [(t, 1, i) for i, t in enumerate(res.servo_t)])
    for t, kind, i in ev:
        us = int(round((t + boot0_s) * 1e6))
        if kind == 0:
            out += b"\xa3\x95\x82" + struct.pack("<Qfff", us, *res.gyro[i])
        else:
            out += b"\xa3\x95\x83" + struct.pack("<QHHHH", us, *[int(x) for x in res.servo[i, :4]])
    path.write_bytes(bytes(out))
    return path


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
