"""ESC telemetry: readers (tlog fast and pymavlink, .bin, live UDP), the model's input from
measured rotor speed, and the command-versus-speed checks (mavfdi.rpm_checks)."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from mavfdi.mavlink import read_log
from mavfdi.monitor import Detector
from mavfdi.samples import ArmedSample, EscSample, GyroSample, SampleArrays, ServoSample
from mavfdi.sim.emitter import EmitterConfig, esc_rates, write_simulated_log
from mavfdi.sim.plant import Plant, SimConfig, simulate_flight
from mavfdi.vehicle import load_vehicle
from tests.support.cli import run_mavfdi
from tests.support.net import free_udp_port

VEH = load_vehicle("quad-x-450")


def _arrays(r, esc=True):
    if not esc:
        return SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    return SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, esc_t=r.esc_t, esc_rpm=r.esc_rpm)


def test_tlog_fast_and_pymavlink_give_the_same_esc_samples(tmp_path):
    cfg = SimConfig(fault_rotor=2, fault_kind="stall", fault_onset_s=3.0, seed=1)
    em = EmitterConfig(rates_hz=esc_rates(VEH), send_params_at_start=True, seed=1, jitter_s=0.002, loss=0.02)
    truth = write_simulated_log(tmp_path / "a.tlog", VEH, cfg, em, duration_s=5.0)
    assert truth["messages"]["ESC_TELEMETRY_1_TO_4"] > 40
    fast = read_log(tmp_path / "a.tlog", VEH)
    ref = read_log(tmp_path / "a.tlog", VEH, fast=False)
    assert fast.fast and not ref.fast
    a, b = fast.arrays, ref.arrays
    assert len(a.esc_t) == truth["messages"]["ESC_TELEMETRY_1_TO_4"]
    np.testing.assert_array_equal(a.esc_t, b.esc_t)
    np.testing.assert_array_equal(a.esc_rpm, b.esc_rpm)
    # outputs 1..4 reported, the rest not; the stalled motor's output (motor 2) goes to 0
    assert np.all(np.isfinite(a.esc_rpm[:, :4])) and np.all(np.isnan(a.esc_rpm[:, 4:]))
    ch = VEH.motors[1].servo - 1
    assert a.esc_rpm[a.esc_t < 2.9, ch].min() > 3000 and a.esc_rpm[-1, ch] == 0
    assert np.all(np.diff(a.esc_t) >= 0)


def test_bin_esc_records_by_instance(tmp_path):
    r = run_mavfdi("simulate", "--out", tmp_path / "b.bin", "--duration", "4", "--esc-telemetry",
                   "--fault", "3:prop:0.5@2")
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "b.truth.json").read_text())
    assert truth["kind"] == "prop" and truth["messages"]["ESC"] == 4 * 41
    d = read_log(tmp_path / "b.bin", VEH)
    a = d.arrays
    assert len(a.esc_t) == 4 * 41
    # one ESC per record: exactly one finite value per row, on outputs 1..4 (Instance 0..3)
    assert np.all(np.isfinite(a.esc_rpm).sum(axis=1) == 1)
    assert set(np.flatnonzero(np.isfinite(a.esc_rpm).any(axis=0))) == {0, 1, 2, 3}
    assert 3000 < np.nanmedian(a.esc_rpm) < 9000


def test_fault_syntax_and_help(tmp_path):
    r = run_mavfdi("simulate", "--help")
    text = " ".join(r.stdout.split())
    assert "2:prop:0.8@10" in text and "2:stall@10" in text and "--esc-telemetry" in text
    for bad in ("2:prop@10", "2:stall:0.5@10", "2:prop:1.5@10", "2:bogus@3"):
        r = run_mavfdi("simulate", "--out", tmp_path / "x.tlog", "--fault", bad)
        out = r.stdout + r.stderr
        assert r.returncode != 0 and "Traceback" not in out and "--fault" in out, bad
    assert not (tmp_path / "x.tlog").exists()


def test_stall_is_named_within_0_3_s_of_rpm_at_zero():
    r = simulate_flight(VEH, SimConfig(fault_rotor=3, fault_kind="stall", fault_onset_s=8.0,
                                       manoeuvre="moderate", seed=11), 10.0, esc_rate_hz=10.0)
    ch = VEH.motors[2].servo - 1
    ref = np.median(r.esc_rpm[(r.esc_t > 6) & (r.esc_t < 8), ch])
    t_zero = r.esc_t[(r.esc_t >= 8.0) & (r.esc_rpm[:, ch] < 0.15 * ref)][0]
    for det in (Detector(VEH).run_arrays(_arrays(r)), Detector(VEH).run(_arrays(r).iter_samples())):
        crit = [a for a in det.alerts if a.severity == "CRITICAL" and "not spinning" in a.text]
        assert crit and crit[0].text.startswith("FDI: motor 3 not spinning (")
        assert crit[0].detail.startswith("motor 3 not spinning (command ")
        assert crit[0].rotor == 3 and crit[0].pwm_us > 1100 and crit[0].rpm is not None
        assert 0.0 <= crit[0].t_s - t_zero <= 0.3
        assert not any("not spinning" in a.text for a in det.alerts if a.t_s < 8.0)
        assert all("motor 3" in a.text for a in det.alerts if "not spinning" in a.text)


def test_damaged_propeller_is_reported_unloaded_and_thrust_per_speed_sized():
    r = simulate_flight(VEH, SimConfig(fault_rotor=1, fault_kind="prop", fault_f=0.5, fault_onset_s=6.0,
                                       manoeuvre="moderate", seed=12), 14.0, esc_rate_hz=10.0)
    assert r.truth["kind"] == "prop" and 1.03 < r.truth["speed_ratio_hover"] < 1.08
    det = Detector(VEH).run_arrays(_arrays(r))
    unl = [a for a in det.alerts if "unloaded" in a.text]
    assert len(unl) == 1 and unl[0].severity == "WARNING" and unl[0].rotor == 1 and unl[0].t_s > 6.0
    assert "damaged or lost propeller?" in unl[0].detail and unl[0].speed_ratio > 0.03
    assert abs(det.f_hat[0] - 0.5) < 0.08          # thrust per Omega^2: the propeller's fraction
    # without telemetry: no unloaded warning (nothing measured it)
    det0 = Detector(VEH).run_arrays(_arrays(r, esc=False))
    assert not any("unloaded" in a.text for a in det0.alerts)
    assert det.rotor_speed == ["ESC telemetry"] * 4 and det0.rotor_speed == ["command"] * 4


def test_healthy_flight_with_stale_telemetry_no_esc_alerts():
    r = simulate_flight(VEH, SimConfig(manoeuvre="aggressive", seed=13), 20.0, esc_rate_hz=10.0)
    keep = r.esc_t < 6.0                          # the telemetry stops at 6 s: stale from then on
    a = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, esc_t=r.esc_t[keep], esc_rpm=r.esc_rpm[keep])
    det = Detector(VEH).run_arrays(a)
    assert not [x for x in det.alerts if "spin" in x.text or "unloaded" in x.text]
    assert det.rotor_speed == ["command"] * 4      # most steps ran on the command
    full = Detector(VEH).run_arrays(_arrays(r))
    assert not [x for x in full.alerts if "spin" in x.text or "unloaded" in x.text]
    assert full.rotor_speed == ["ESC telemetry"] * 4


def _synthetic(pwm_motor, rpm_motor, t_end=3.0, armed=True):
    """Gyro 200 Hz (still), servo 50 Hz at ``pwm_motor`` (4,), ESC 10 Hz at ``rpm_motor`` (4,)."""
    ch = [m.servo - 1 for m in VEH.motors]
    out = [ArmedSample(0.0, armed)]
    for k in range(int(t_end * 200)):
        t = k / 200.0
        if k % 4 == 0:
            p = np.zeros(16)
            p[ch] = pwm_motor
            out.append(ServoSample(t, p))
        if k % 20 == 10:
            r = np.full(16, np.nan)
            r[ch] = rpm_motor
            out.append(EscSample(t, r))
        out.append(GyroSample(t + 0.001, np.zeros(3)))
    return out


def test_not_spinning_only_when_commanded_above_idle_and_armed():
    e = VEH.esc
    idle = e.pwm_min + 0.05 * (e.pwm_max - e.pwm_min)          # MOT_SPIN_ARM-like idle, below spin_min
    cases = {"idle": (np.full(4, idle), True), "disarmed": (np.full(4, e.pwm_min), False),
             "disarmed high": (np.full(4, 1650.0), False)}
    for name, (pwm, armed) in cases.items():
        det = Detector(VEH).run(_synthetic(pwm, np.zeros(4), armed=armed))
        assert not [a for a in det.alerts if "not spinning" in a.text], name
    det = Detector(VEH).run(_synthetic(np.full(4, 1650.0), np.array([6000.0, 0.0, 6000.0, 6000.0])))
    crit = [a for a in det.alerts if "not spinning" in a.text]
    assert crit and crit[0].text == "FDI: motor 2 not spinning (command 1650 us, 0 rpm)"
    assert crit[0].to_json()["rpm"] == 0 and crit[0].to_json()["pwm_us"] == 1650.0


def test_live_udp_feeds_esc_telemetry():
    from mavfdi.live import LiveMonitor
    from mavfdi.mavlink import open_link
    from mavfdi.sim.emitter import run_live

    port = free_udp_port()
    mon_link = open_link(f"udpin:127.0.0.1:{port}")
    mon = LiveMonitor(mon_link, VEH)
    plant = Plant(VEH, SimConfig(seed=14))
    veh_link = open_link(f"udpout:127.0.0.1:{port}")
    em = EmitterConfig(rates_hz=esc_rates(VEH), seed=14)
    th = threading.Thread(target=run_live, args=(plant, em, veh_link, 2.5), kwargs={"console": lambda s: None})
    th.start()
    deadline = time.monotonic() + 30.0
    try:
        while th.is_alive() and time.monotonic() < deadline:
            mon.poll(0.05)
        for _ in range(10):
            mon.poll(0.05)
    finally:
        th.join(30.0)
        veh_link.close()
        mon_link.close()
    fv = mon.vehicles.get(1)
    assert fv is not None
    det = fv.detector
    assert det.esc_telemetry_heard
    rpm = det.state("rp_rpm")[:4]
    assert np.all((rpm > 3000) & (rpm < 9000))
    assert fv.stream.counts["ESC_TELEMETRY_1_TO_4"] >= 15


def test_analyze_reports_rotor_speed_and_the_stall(tmp_path):
    log = tmp_path / "s.tlog"
    r = run_mavfdi("simulate", "--out", log, "--duration", "12", "--esc-telemetry", "--fault", "4:stall@9",
                   "--manoeuvre", "moderate", "--seed", "5")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "s.json"
    r = run_mavfdi("analyze", log, "--json", out)
    assert r.returncode == 0, r.stderr
    assert "rotor speed: measured (ESC telemetry) on every motor" in r.stdout
    res = json.loads(out.read_text())
    assert res["vehicle"]["rotor_speed"] == ["ESC telemetry"] * 4 and res["vehicle"]["esc_samples"] > 100
    crit = [a for a in res["alerts"] if "not spinning" in a["text"]]
    assert crit and crit[0]["severity"] == "CRITICAL" and crit[0]["rotor"] == 4
    assert crit[0]["pwm_us"] > 1100 and "rpm" in crit[0] and 9.0 < crit[0]["t_s"] - 0.0 < 9.6
    # without telemetry the same flight's speed is the command's
    log2 = tmp_path / "n.tlog"
    assert run_mavfdi("simulate", "--out", log2, "--duration", "6", "--seed", "5").returncode == 0
    r = run_mavfdi("analyze", log2, "--json", tmp_path / "n.json")
    assert "rotor speed: from the command's thrust curve on every motor (no ESC telemetry in the log)" in r.stdout
    assert json.loads((tmp_path / "n.json").read_text())["vehicle"]["rotor_speed"] == ["command"] * 4


def test_measured_speed_removes_the_thrust_curve_error():
    plant_veh = VEH.with_esc(thrust_expo=0.55)
    file_veh = VEH.with_esc(thrust_expo=0.65)                  # the file's curve off by 0.1
    r = simulate_flight(plant_veh, SimConfig(fault_rotor=2, fault_f=0.5, fault_onset_s=8.0, manoeuvre="moderate",
                                             seed=15), 14.0, esc_rate_hz=10.0)
    errs = {}
    for name, arrays in (("esc", _arrays(r)), ("command", _arrays(r, esc=False))):
        h = Detector(file_veh).run_arrays(arrays).history.arrays()
        late = h["t_s"] >= 9.0
        errs[name] = float(np.median(np.abs(h["f_hat"][late, 1] - 0.5)))
    assert errs["esc"] < 0.6 * errs["command"], errs


def test_rpm_in_a_wrong_unit_is_not_used():
    """One motor's ESC in another unit (eRPM: 7 pole pairs) is no correction: that motor runs
    on its command.  Every motor's rpm off by one factor (a model whose Omega_max is not the
    vehicle's, or every ESC in eRPM) corrects the motors relative to one another only."""
    r = simulate_flight(VEH, SimConfig(manoeuvre="moderate", seed=16), 10.0, esc_rate_hz=10.0)
    one = r.esc_rpm.copy()
    one[:, VEH.motors[1].servo - 1] *= 7.0
    det = Detector(VEH).run_arrays(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, esc_t=r.esc_t, esc_rpm=one))
    assert det.rotor_speed == ["ESC telemetry", "command", "ESC telemetry", "ESC telemetry"]
    assert not [a for a in det.alerts if "not spinning" in a.text or "unloaded" in a.text]
    right = Detector(VEH).run_arrays(_arrays(r, esc=True))
    for k in (7.0, 0.2):
        det = Detector(VEH).run_arrays(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, esc_t=r.esc_t,
                                                    esc_rpm=r.esc_rpm * k))
        assert det.rotor_speed == ["ESC telemetry"] * 4
        assert not [a for a in det.alerts if a.severity in ("WARNING", "CRITICAL")], det.alerts
        np.testing.assert_allclose(det.f_hat, right.f_hat, atol=0.02)


def test_mavproxy_module_names_a_stalled_motor(tmp_path):
    pytest.importorskip("MAVProxy")
    from tests.test_mavproxy import Clock, FakeMPState, _feed, _flight, _load

    msgs = _flight(tmp_path, "stall", 11.0, rates=esc_rates(VEH), fault_rotor=2, fault_kind="stall",
                   fault_onset_s=8.0)
    mp, clock = FakeMPState(streamrate=-1), Clock()
    _load(mp, clock)
    _feed(mp, clock, msgs)
    lines = [(t, s) for t, s in mp.console.lines if "not spinning" in s]
    assert lines and lines[0][1].startswith("CRITICAL FDI: motor 2 not spinning (") and 8.0 < lines[0][0] < 8.5, lines


def test_fault_forms_parse():
    from mavfdi.commands.simulate_cmd import parse_fault_spec
    assert parse_fault_spec("2:prop:0.8@10") == (2, 0.8, 10.0, 0.0, "prop")
    assert parse_fault_spec("2:stall@10") == (2, 0.0, 10.0, 0.0, "stall")
    assert parse_fault_spec("3:0.6@10+2") == (3, 0.6, 10.0, 2.0, "thrust")


def test_bin_esc_rpm_nan_is_not_reported(tmp_path):
    from mavfdi.sim.binlog import write_bin
    r = simulate_flight(VEH, SimConfig(seed=17), 3.0, esc_rate_hz=10.0)
    ch = VEH.motors[0].servo - 1
    r.esc_rpm[::2, ch] = np.nan               # AP_ESC_Telem logs NaN when the ESC gave no rpm
    a = read_log(write_bin(tmp_path / "n.bin", r), VEH).arrays
    assert (a.esc_t.size, np.isfinite(a.esc_rpm[:, ch]).sum()) == (4 * len(r.esc_t), len(r.esc_t) // 2)
    got = a.esc_rpm[np.isfinite(a.esc_rpm[:, ch]), ch]
    np.testing.assert_array_equal(got, r.esc_rpm[1::2, ch])
    det = Detector(VEH).run_arrays(a)
    assert not [x for x in det.alerts if "not spinning" in x.text]
