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
