"""ArduPilot's battery voltage compensation (MOT_BAT_VOLT_MAX/MIN) in the thrust map.

* the readers carry the battery voltage: tlog SYS_STATUS (mV, UINT16_MAX unknown;
  the fast reader and pymavlink's agree), dataflash BAT.Volt (V) and ArduCopter
  3.x CURR.Volt (centivolts) with 3.x's MOT_THST_BAT_MAX/MIN names;
* the compiled ``on_battery`` step: bad values ignored, the last good one held,
  a stale one dropped; the servo step maps PWM at that voltage;
* the simulator's sagging battery: its motors slow with the voltage, its
  ArduPilot-like mixer compensates, and the detector's map with the voltage
  gives the plant's true Omega^2;
* live (LiveMonitor, datagram batches) and batch (analyze) agree on a sagging
  flight; the voltage measurably removes a bias of healthy f-hat.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mavfdi.analysis import analyze_file
from mavfdi.live import LiveMonitor
from mavfdi.mavlink import MavEncoder, read_log
from mavfdi.monitor import Detector
from mavfdi.samples import BatterySample, ParamSample, SampleArrays
from mavfdi.sim.binlog import write_bin
from mavfdi.sim.emitter import EmitterConfig, vehicle_params, write_simulated_log
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

from tests.support.cli import run_mavfdi
from tests.support.batches import BatchLink, feed_batches, tlog_datagrams
from tests.support.battery import VMAX, VMIN, battery_events, comp_vehicle, sys_status_packet, without_battery
from tests.support.flights import T_UNIX0, flight, write_tlog

REPO = Path(__file__).resolve().parents[1]
SAG = dict(battery_v_start=16.8, battery_v_end=14.8)


# ------------------------------------------------------------------ readers
def test_tlog_sys_status_voltage_reaches_the_samples_in_both_readers(tmp_path):
    enc = MavEncoder(1, 1)
    recs = flight(3.0, params={"MOT_BAT_VOLT_MAX": VMAX, "MOT_BAT_VOLT_MIN": VMIN})
    volts = [(0.5, 16000), (1.0, 65535), (1.5, 15500), (2.0, 0), (2.5, 15250)]
    batt = [(T_UNIX0 + t, sys_status_packet(enc, mv)) for t, mv in volts]
    p = write_tlog(tmp_path / "b.tlog", recs, batt)
    fast = read_log(p, load_vehicle("quad-x-450"))
    slow = read_log(p, load_vehicle("quad-x-450"), fast=False)
    assert fast.fast and not slow.fast
    got = [(round(e.t_s, 3), e.volts) for e in battery_events(fast.arrays)]
    assert got == [(round(e.t_s, 3), e.volts) for e in battery_events(slow.arrays)]
    # UINT16_MAX ("unknown") and 0 carry no voltage; the others in V, in time order
    assert [v for _, v in got] == [16.0, 15.5, 15.25]
    assert [t for t, _ in got] == sorted(t for t, _ in got) and 0.3 < got[0][0] < 0.7


def test_dataflash_bat_volt_in_volts(tmp_path):
    veh = comp_vehicle()
    res = simulate_flight(veh, SimConfig(**SAG, battery_duration_s=4.0, seed=2), duration_s=4.0)
    p = write_bin(tmp_path / "b.bin", res)
    data = read_log(p, load_vehicle("quad-x-450"))
    ev = battery_events(data.arrays)
    assert len(ev) == len(res.battery_t) == 41
    np.testing.assert_allclose([e.volts for e in ev], res.battery_volts, rtol=1e-6)   # float32 V
    assert data.params["MOT_BAT_VOLT_MAX"] == pytest.approx(VMAX)
    assert ev[-1].volts == pytest.approx(14.8, abs=1e-5)


def test_arducopter_3x_curr_centivolts_and_mot_thst_bat_names(tmp_path):
    veh = comp_vehicle()
    res = simulate_flight(veh, SimConfig(**SAG, battery_duration_s=12.0, seed=3), duration_s=12.0)
    params = vehicle_params(veh)
    params["MOT_THST_BAT_MAX"] = params.pop("MOT_BAT_VOLT_MAX")     # ArduCopter 3.x's names
    params["MOT_THST_BAT_MIN"] = params.pop("MOT_BAT_VOLT_MIN")
    p = write_bin(tmp_path / "c.bin", res, params, battery_record="CURR")
    data = read_log(p, load_vehicle("quad-x-450"))
    ev = battery_events(data.arrays)
    # int16 centivolts (1680 = 16.80 V) read as volts
    np.testing.assert_allclose([e.volts for e in ev], np.round(res.battery_volts * 100) / 100, atol=1e-9)
    assert data.params["MOT_BAT_VOLT_MAX"] == pytest.approx(VMAX)
    assert data.params["MOT_BAT_VOLT_MIN"] == pytest.approx(VMIN)
    assert "MOT_THST_BAT_MAX" not in data.params
    # no vehicle file: the vehicle comes from the parameters, compensation on and applied
    r = analyze_file(p)
    bc = r["vehicle"]["battery_compensation"]
    assert bc["on"] and bc["applied"] and bc["samples_used"] == len(ev) == 121
    assert bc["volt_max"] == pytest.approx(VMAX) and bc["volts_min"] == pytest.approx(14.8)
    assert any("battery compensation: thrust map at the log's battery voltage" in n for n in r["notes"])


def test_report_has_no_battery_section_without_compensation(tmp_path):
    veh = load_vehicle("quad-x-450")
    res = simulate_flight(veh, SimConfig(**SAG, battery_duration_s=4.0, seed=2), duration_s=4.0)
    r = analyze_file(write_bin(tmp_path / "n.bin", res))
    assert "battery_compensation" not in r["vehicle"]


# ------------------------------------------------------------ compiled step
def _det(veh=None, **tuning):
    return Detector(veh or comp_vehicle(), Tuning().with_(**tuning) if tuning else None)


def test_on_battery_ignores_bad_values_holds_the_last_and_drops_a_stale_one():
    veh = comp_vehicle()
    det = _det(veh, battery_stale_s=2.0)
    pwm = np.zeros(16)
    pwm[veh.servo_channels] = (1500, 1550, 1600, 1650)
    plain = veh.pwm_to_omega2(pwm[veh.servo_channels])
    assert det.battery_compensation
    assert det.feed_battery(0.0, 15.12)
    for bad in (math.nan, math.inf, 0.0, -3.0, 65.535, 5.0):       # 65.535: SYS_STATUS unknown
        assert not det.feed_battery(0.5, bad)
    assert det.state("batt_volts") == 15.12 and det.battery_voltages_used == 1
    det.feed_servo(1.0, pwm)
    np.testing.assert_allclose(det.state("u_cmd")[:4], veh.pwm_to_omega2(pwm[veh.servo_channels], 15.12),
                               rtol=1e-12)
    assert np.all(det.state("u_cmd")[:4] < 0.9 * plain)
    det.feed_servo(2.0, pwm)                                         # 2.0 s old: still used
    assert det.state("u_cmd")[0] < 0.9 * plain[0]
    det.feed_servo(2.01, pwm)                                        # older than battery_stale_s: v = 1
    np.testing.assert_allclose(det.state("u_cmd")[:4], plain, rtol=1e-12)
    assert det.feed_battery(3.0, 16.8)
    det.feed_servo(3.1, pwm)
    np.testing.assert_allclose(det.state("u_cmd")[:4], plain, rtol=1e-12)


def test_no_compensation_no_voltage_used():
    veh = load_vehicle("quad-x-450")
    det = _det(veh)
    assert not det.battery_compensation and not det.feed_battery(0.0, 15.0)
    pwm = np.zeros(16)
    pwm[veh.servo_channels] = 1500
    det.feed_servo(0.1, pwm)
    np.testing.assert_allclose(det.state("u_cmd")[:4], veh.pwm_to_omega2(pwm[veh.servo_channels]), rtol=1e-12)


def test_parameters_switch_compensation_on_in_live_and_batch_alike():
    """MOT_BAT_VOLT_MAX/MIN heard as parameters (a live vehicle whose frame matches the
    placeholder model, or a log analysed with a vehicle file that leaves them out)
    switch the compensation on through the same compiled step, per sample and batch."""
    from tests.test_monitor import compare

    veh = load_vehicle("quad-x-450")
    r = simulate_flight(veh.with_esc(batt_voltage_max=VMAX, batt_voltage_min=VMIN),
                        SimConfig(**SAG, battery_duration_s=10.0, seed=3, fault_rotor=1, fault_f=0.5,
                                  fault_onset_s=7.0), duration_s=10.0)
    a = SampleArrays(r.gyro_t, r.gyro.copy(), r.servo_t, r.servo.copy())
    a.events = sorted([ParamSample(0.5, "MOT_BAT_VOLT_MAX", VMAX), ParamSample(0.5, "MOT_BAT_VOLT_MIN", VMIN)]
                      + [BatterySample(t, v) for t, v in zip(r.battery_t, r.battery_volts)], key=lambda e: e.t_s)
    ref, live = compare(veh, a)
    assert live.battery_compensation and live.battery_voltages_used == 96       # 0.5 s .. 10 s at 10 Hz
    assert live.params_applied == {"MOT_BAT_VOLT_MAX": VMAX, "MOT_BAT_VOLT_MIN": VMIN}
    assert live.vehicle.esc.battery_compensation
    assert any(x.severity == "CRITICAL" and x.rotor == 1 for x in live.alerts)
    assert not Detector(veh).battery_compensation
    live.set_param("MOT_BAT_VOLT_MAX", 0.0)                                    # off again
    assert not live.battery_compensation and not live.feed_battery(11.0, 15.0)


# --------------------------------------------------------------- simulator
def test_sagging_battery_plant_and_the_compensated_map():
    veh = comp_vehicle()
    cfg = SimConfig(**SAG, battery_duration_s=20.0, seed=4)
    r = simulate_flight(veh, cfg, duration_s=20.0)
    ref = simulate_flight(veh, SimConfig(seed=4), duration_s=20.0)
    late = r.t > 17.0
    v_late = 16.8 - 2.0 * r.t[late] / 20.0
    # ArduPilot's compensation raises the PWM; the map at the battery's voltage gives the true Omega^2
    assert r.pwm_us[late].mean() > ref.pwm_us[late].mean() + 20
    u_map = veh.omega_max_rad_s ** 2 * veh.esc.thrust_fraction_at_ratio(r.pwm_us[late], (v_late / VMAX)[:, None])
    np.testing.assert_allclose(u_map.mean(), r.u_omega2[late].mean(), rtol=0.01)
    assert veh.pwm_to_omega2(r.pwm_us[late]).mean() > 1.12 * r.u_omega2[late].mean()   # the plain map is off
    assert abs(r.z_m[-1]) < 0.2                                       # it still holds its altitude
    # without compensation on the vehicle the mixer does not compensate: the motors just lose speed
    plain = load_vehicle("quad-x-450")
    n = simulate_flight(plain, cfg, duration_s=20.0)
    assert n.pwm_us[late].mean() > ref.pwm_us[late].mean() + 20      # the altitude loop makes up for it
    np.testing.assert_allclose(
        (plain.omega_max_rad_s ** 2 * plain.esc.thrust_fraction_at_ratio(
            n.pwm_us[late], (v_late / 16.8)[:, None])).mean(), n.u_omega2[late].mean(), rtol=0.01)
    with pytest.raises(ValueError, match="battery start and end"):
        SimConfig(battery_v_start=16.8).validate(4)


def test_emitter_sends_the_battery_voltage(tmp_path):
    veh = comp_vehicle()
    p = tmp_path / "s.tlog"
    write_simulated_log(p, veh, SimConfig(**SAG, battery_duration_s=10.0, seed=1), duration_s=10.0, force=True)
    data = read_log(p, veh)
    ev = battery_events(data.arrays)
    assert len(ev) >= 9
    for e in ev:   # SYS_STATUS at 1 Hz, mV: the plant's voltage at its send time
        assert e.volts == pytest.approx(16.8 - 0.2 * e.t_s, abs=0.01)
    assert data.params["MOT_BAT_VOLT_MAX"] == pytest.approx(VMAX)


# -------------------------------------------------------- live and batch
def test_live_and_batch_agree_on_a_sagging_battery_flight(tmp_path):
    veh = comp_vehicle()
    p = tmp_path / "sag.tlog"
    write_simulated_log(p, veh, SimConfig(**SAG, battery_duration_s=24.0, fault_rotor=2, fault_f=0.6,
                                          fault_onset_s=18.0, seed=6, manoeuvre="moderate"),
                        EmitterConfig(rates_hz={"HIGHRES_IMU": 200, "SERVO_OUTPUT_RAW": 50, "SYS_STATUS": 2}),
                        duration_s=24.0, force=True)
    # batch, and sample by sample through the same steps: identical
    data = read_log(p, veh)
    batch = Detector(veh).run_arrays(data.arrays)
    per = Detector(veh).run(data.arrays.iter_samples())
    hb, hp = batch.history.arrays(), per.history.arrays()
    np.testing.assert_array_equal(hb["f_hat"], hp["f_hat"])
    assert batch.battery_voltages_used == per.battery_voltages_used == len(battery_events(data.arrays)) >= 40
    # the live monitor, fed the log's packets as 50 ms datagram batches
    events = []
    mon = LiveMonitor(BatchLink(), veh, values_hz=0, on_event=events.append, clock=lambda: 0.0)
    for _t in feed_batches(mon, tlog_datagrams(p), 0.05):
        pass
    live = mon.vehicles[1].detector
    assert live.battery_compensation and live.battery_voltages_used >= 40
    crit_b = [a for a in batch.alerts if a.severity == "CRITICAL"]
    crit_l = [a for a in live.alerts if a.severity == "CRITICAL"]
    assert crit_b and crit_l and crit_b[0].rotor == crit_l[0].rotor == 2
    assert abs(crit_b[0].t_s - crit_l[0].t_s) < 0.05
    np.testing.assert_allclose(live.f_hat, batch.f_hat, atol=0.02)
    assert batch.f_hat[1] == pytest.approx(0.6, abs=0.08)


def test_analyze_cli_reports_compensation(tmp_path):
    veh = comp_vehicle()
    p = tmp_path / "cli.tlog"
    write_simulated_log(p, veh, SimConfig(**SAG, battery_duration_s=8.0, seed=2), duration_s=8.0, force=True)
    out = tmp_path / "r.json"
    proc = run_mavfdi("analyze", p, "--json", out)
    assert proc.returncode == 0, proc.stderr
    bc = json.loads(out.read_text())["vehicle"]["battery_compensation"]
    assert bc["on"] and bc["applied"] and bc["samples_used"] >= 7
    assert "battery compensation: thrust map at the log's battery voltage" in proc.stdout


# ------------------------------------------------------------ measurement
def test_the_voltage_removes_the_sag_bias_of_healthy_f_hat(tmp_path):
    """A healthy, aggressive 60 s flight, the battery sagging 16.8 -> 14.8 V, compensation
    on: the plain map overstates Omega^2 by ~18 % late in the flight, so the model's
    manoeuvre torque is too large and healthy f-hat reads low.  Measured (seeds 1-3):
    late mean f-hat 0.9965-0.9985 with the voltage, 0.9886-0.9934 without (bias
    0.0044-0.0092); asserted: within 0.006 of 1 with it, and at least 0.003 lower without."""
    veh = comp_vehicle()
    p = tmp_path / "h.tlog"
    write_simulated_log(p, veh, SimConfig(**SAG, battery_duration_s=60.0, seed=1, manoeuvre="aggressive"),
                        duration_s=60.0, force=True)
    data = read_log(p, veh)
    means = []
    for arrays in (data.arrays, without_battery(data.arrays)):
        det = Detector(veh).run_arrays(arrays)
        h = det.history.arrays()
        assert not [a for a in det.alerts if a.severity == "CRITICAL"]
        means.append(float(h["f_hat"][h["t_s"] > 45.0].mean()))
    with_v, without_v = means
    assert abs(1.0 - with_v) < 0.006
    assert without_v < with_v - 0.003


# ----------------------------------------------------------------- MAVProxy
def test_mavproxy_module_feeds_sys_status_to_the_detector(tmp_path):
    """The real MAVProxy module in process (the harness of test_mavproxy): SYS_STATUS
    reaches the same compiled on_battery step; the vehicle's MOT_BAT_VOLT_MAX/MIN come
    from its parameters."""
    pytest.importorskip("MAVProxy")
    before = set(sys.modules)
    try:
        _mavproxy_run(tmp_path)
    finally:   # leave no MAVProxy import behind (test_mavproxy checks the import without it)
        for k in set(sys.modules) - before:
            del sys.modules[k]


def _mavproxy_run(tmp_path):
    from mavfdi.mavlink import parse_packets
    from mavfdi.sim.emitter import split_tlog
    from tests.test_mavproxy import Clock, FakeMPState, _feed, _load

    path = tmp_path / "mp.tlog"
    write_simulated_log(path, comp_vehicle(), SimConfig(**SAG, battery_duration_s=12.0, seed=1),
                        EmitterConfig(rates_hz={"SYS_STATUS": 2}, send_params_at_start=True), 12.0,
                        vehicle_file=False)
    recs = split_tlog(path.read_bytes())
    msgs = [(t - recs[0][0], m.raw) for t, pkt in recs for m in parse_packets(pkt)]
    mp, clock = FakeMPState(streamrate=-1), Clock()
    fdi = _load(mp, clock)
    _feed(mp, clock, msgs)
    det = fdi.vehicles[1].detector
    assert det.battery_compensation and det.battery_voltages_used >= 10
    assert det.state("batt_volts") == pytest.approx(16.8 - 2.0 * 11.5 / 12.0, abs=0.15)


def test_simulate_cli_battery_volts(tmp_path):
    veh_file = tmp_path / "comp.toml"
    veh_file.write_text(comp_vehicle().to_toml())

    def sim(*args):
        return run_mavfdi("simulate", *args)

    bad = sim("--out", tmp_path / "x.tlog", "--battery-volts", "16.8")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "START:END" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "x.tlog").exists()
    ok = sim("--vehicle", veh_file, "--out", tmp_path / "s.bin", "--duration", "6", "--battery-volts", "16.8:14.8")
    assert ok.returncode == 0, ok.stderr
    truth = json.loads((tmp_path / "s.truth.json").read_text())
    assert truth["battery_v"] == [16.8, 14.8] and truth["messages"]["BAT"] == 61
    ev = battery_events(read_log(tmp_path / "s.bin", comp_vehicle()).arrays)
    assert ev[0].volts == pytest.approx(16.8, abs=1e-5) and ev[-1].volts == pytest.approx(14.8, abs=1e-5)
