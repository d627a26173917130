"""Bad values never give a false fault; the report shows stale / disarmed.

Each case is a healthy simulated hover (9 s, HIGHRES_IMU 100 Hz, SERVO_OUTPUT_RAW
50 Hz, armed HEARTBEAT 1 Hz) written as a real .tlog with MavEncoder + TlogWriter
after one kind of damage to the values, then analysed with analyze_file.
"""

from __future__ import annotations

import copy
import math

import pytest

from mavfdi.analysis import analyze_file
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.vehicle import load_vehicle
from tests.support import fuzz

pytestmark = pytest.mark.xdist_group("bad_values")   # one worker: the module's flight once

VEH = load_vehicle(None)
DUR_S = 9.0
EVENT_S = 5.0  # the damage starts here (after settle 1 s + learn 2 s)
U32 = 1 << 32


@pytest.fixture(scope="module")
def sim():
    return simulate_flight(VEH, SimConfig(seed=4), DUR_S, 100.0, 50.0)


@pytest.fixture
def recs(sim):
    return fuzz.sim_records(sim)


def analyze(tmp_path, recs, name="bad.tlog") -> dict:
    return analyze_file(fuzz.write_records(tmp_path / name, recs), VEH)


def assert_no_fault(res: dict) -> None:
    v = res["verdict"]
    assert v["rotor"] is None, v
    assert res["status_counts"].get("fault", 0) == 0
    assert not [a for a in res["alerts"] if a["severity"] in ("CRITICAL", "EMERGENCY")], res["alerts"]


def after(recs, name, t0=EVENT_S, t1=math.inf):
    return [r for r in recs.records if r.name == name and t0 <= r.t_s < t1]


def test_clean_hover_is_healthy(tmp_path, recs):
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["verdict"]["status"] == "healthy"
    assert res["status_counts"].get("disarmed", 0) == 0


# ----------------------------------------------------------------- gyro
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_scattered_non_finite_gyro_is_dropped_and_counted(tmp_path, recs, bad):
    hit = after(recs, "HIGHRES_IMU")[::17][:20]  # 20 samples from 5 s on
    for i, r in enumerate(hit):
        r.fields[("xgyro", "ygyro", "zgyro")[i % 3]] = bad
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["skipped"]["non_finite_gyro"] == 20
    assert res["verdict"]["status"] == "healthy"


def test_a_second_of_nan_gyro_is_stale(tmp_path, recs):
    for r in after(recs, "HIGHRES_IMU", EVENT_S, EVENT_S + 1.0):
        r.fields["xgyro"] = r.fields["ygyro"] = r.fields["zgyro"] = math.nan
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["skipped"]["non_finite_gyro"] == 100
    assert res["status_counts"].get("stale", 0) >= 1  # the step after the 1 s hole


# ------------------------------------------------------------------ PWM
@pytest.mark.parametrize("pwm,motors", [(0, "all"), (0, "one"), (65535, "one"), (65535, "all"),
                                        (900, "one"), (950, "all")])
def test_pwm_stopped_or_invalid_is_disarmed(tmp_path, recs, pwm, motors):
    chans = [VEH.servo_channels[0]] if motors == "one" else list(VEH.servo_channels)
    n = 0
    for r in after(recs, "SERVO_OUTPUT_RAW", EVENT_S, EVENT_S + 1.5):
        for c in chans:
            r.fields[f"servo{c + 1}_raw"] = pwm
        n += 1
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert n == 75
    assert res["status_counts"].get("disarmed", 0) >= 100  # ~1.5 s at 100 Hz


def test_pwm_just_below_min_is_no_fault(tmp_path, recs):
    """990 us is inside the detector's 25 us tolerance below pwm_min (ESC jitter): no fault either way."""
    for r in after(recs, "SERVO_OUTPUT_RAW", EVENT_S, EVENT_S + 1.5):
        for c in VEH.servo_channels:
            r.fields[f"servo{c + 1}_raw"] = 990
    assert_no_fault(analyze(tmp_path, recs))


# ------------------------------------------------------------- armed flag
def test_disarm_mid_log_is_disarmed(tmp_path, recs):
    for r in after(recs, "HEARTBEAT"):
        r.fields = fuzz.heartbeat_fields(armed=False)
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["status_counts"].get("disarmed", 0) >= 350  # 5 s .. 9 s at 100 Hz


def test_disarm_and_rearm_relearns(tmp_path, recs):
    for r in after(recs, "HEARTBEAT", EVENT_S, EVENT_S + 1.5):
        r.fields = fuzz.heartbeat_fields(armed=False)
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    c = res["status_counts"]
    assert c.get("disarmed", 0) >= 100 and c.get("learning", 0) > 300  # learns again after re-arming


# -------------------------------------------------------------- time
def _shift_boot(recs, t0, fn):
    """Apply fn(boot_us) -> boot_us to gyro and servo times from t0 on."""
    for r in recs.records:
        if r.t_s < t0:
            continue
        if r.name == "HIGHRES_IMU":
            r.fields["time_usec"] = fn(r.fields["time_usec"])
        elif r.name == "SERVO_OUTPUT_RAW":
            # servo time_usec is the low 32 bits of the same boot clock
            r.fields["time_usec"] = fn(round((20.0 + r.t_s) * 1e6)) % U32


def test_reboot_mid_log_is_a_clock_reset_and_stale(tmp_path, recs):
    # the vehicle reboots at 5 s: its boot clock restarts near 3 s
    _shift_boot(recs, EVENT_S, lambda us: us - round((20.0 + EVENT_S - 3.0) * 1e6))
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["clock_resets"] == 1
    assert res["status_counts"].get("stale", 0) >= 2  # at the start and after the reset
    assert res["status_counts"].get("learning", 0) > 300 + 50  # learns again after the reboot


def test_no_low_rate_after_a_reboot_at_full_rates(tmp_path, recs):
    _shift_boot(recs, EVENT_S, lambda us: us - round((20.0 + EVENT_S - 3.0) * 1e6))
    res = analyze(tmp_path, recs)
    assert res["status_counts"].get("low_rate", 0) == 0


def test_time_jumping_forward_is_stale(tmp_path, recs):
    _shift_boot(recs, EVENT_S, lambda us: us + 30_000_000)  # +30 s
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["status_counts"].get("stale", 0) >= 2
    assert res["duration_s"] > DUR_S + 29


def test_time_jumping_back_a_little_drops_the_overlap(tmp_path, recs):
    _shift_boot(recs, EVENT_S, lambda us: us - 300_000)  # back 0.3 s: not a reboot
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["skipped"].get("out_of_order", 0) > 30 + 10  # ~0.3 s of gyro and servo


def test_servo_time_usec_uint32_wrap_is_seamless(tmp_path, sim):
    # the boot clock passes 2**32 us (71.6 min) at 4 s: SERVO_OUTPUT_RAW.time_usec wraps
    boot0 = U32 / 1e6 - 4.0
    recs = fuzz.sim_records(sim, boot0_s=boot0)
    assert min(r.fields["time_usec"] for r in recs.of("SERVO_OUTPUT_RAW")) < 1_000_000
    res = analyze(tmp_path, recs)
    ref = analyze(tmp_path, fuzz.sim_records(sim), "ref.tlog")
    assert_no_fault(res)
    assert res["clock_resets"] == 0
    assert res["status_counts"] == ref["status_counts"]
    assert res["verdict"]["status"] == "healthy"


def test_servo_stream_stopping_while_gyro_continues_is_stale(tmp_path, recs):
    recs.records = [r for r in recs.records if not (r.name == "SERVO_OUTPUT_RAW" and r.t_s >= EVENT_S)]
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["status_counts"].get("stale", 0) >= 300  # 5.5 s .. 9 s at 100 Hz


def test_gyro_stream_stopping_while_servo_continues_gives_no_steps(tmp_path, recs):
    recs.records = [r for r in recs.records if not (r.name == "HIGHRES_IMU" and 5.0 <= r.t_s < 7.0)]
    res = analyze(tmp_path, recs)
    assert_no_fault(res)
    assert res["status_counts"].get("stale", 0) >= 2


# -------------------------------------------------------- still detects
def test_fault_after_a_reboot_is_still_found(tmp_path):
    """Positive control: the same damage does not blind the detector afterwards."""
    s = simulate_flight(VEH, SimConfig(seed=4, fault_rotor=3, fault_f=0.6, fault_onset_s=9.0), 12.0, 100.0, 50.0)
    recs = fuzz.sim_records(s)
    _shift_boot(recs, 3.0, lambda us: us - round((20.0 + 3.0 - 2.0) * 1e6))
    for r in after(recs, "HIGHRES_IMU", 1.0, 2.0)[::9]:
        r.fields["xgyro"] = math.nan
    res = analyze(tmp_path, copy.deepcopy(recs))
    assert res["clock_resets"] == 1
    assert res["verdict"]["rotor"] == 3 and abs(res["verdict"]["f"] - 0.6) < 0.05
