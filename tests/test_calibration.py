"""``mavfdi calibrate`` end to end: simulated flights written as real .tlog / .bin files,
the real CLI (in this process, :mod:`tests.support.cli`), and for the live case real
processes on a real UDP link.

The vehicle file the calibration starts from is rough (thrust coefficient 15 % high,
torque coefficient 15 % low) and the vehicle flies with its CG a few mm off centre,
as real vehicles do; flights of the same vehicle with other seeds then carry a
damaged rotor from take-off.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mavfdi.calibration import (CalibrationConfig, CalibrationError, Flight, calibrate, calibrate_arrays,
                                sha256_arrays)
from mavfdi.errors import VehicleError
from mavfdi.isolation import Isolator
from mavfdi.samples import SampleArrays
from mavfdi.sim import SimConfig, simulate_flight
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle, vehicle_from_dict

from .support.cli import run_mavfdi
from .support.flight_logs import write_bin
from .support.net import free_udp_port

REPO = Path(__file__).resolve().parents[1]
CG = "0.004,-0.003,0"
F_TOL = 0.05


def cli(*args, cwd) -> subprocess.CompletedProcess:
    """``mavfdi ARGS`` in ``cwd`` (in this process: :mod:`tests.support.cli`), without MAVFDI_DEBUG."""
    env = dict(os.environ)
    env.pop("MAVFDI_DEBUG", None)
    return run_mavfdi(*args, cwd=cwd, env=env)


def simulate(cwd, name, *extra, duration=15, seed=1, rates=("HIGHRES_IMU=50", "SERVO_OUTPUT_RAW=25")):
    rate_args = [a for r in rates for a in ("--rate", r)]
    p = cli("simulate", "--out", f"{name}.tlog", "--duration", duration, "--seed", seed, "--cg-offset", CG,
            "--rough", "0.15", *rate_args, *extra, cwd=cwd)
    assert p.returncode == 0, p.stderr
    return cwd / f"{name}.tlog"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A healthy 30 s flight (gentle manoeuvres, 50/25 Hz) and the vehicle calibrated from it."""
    d = tmp_path_factory.mktemp("cal")
    simulate(d, "healthy", "--manoeuvre", "moderate", duration=30, seed=11)
    p = cli("calibrate", "healthy.tlog", "--out", "quad-cal.toml", cwd=d)
    assert p.returncode == 0, p.stderr
    return d, p.stdout


def analyze(d, log, vehicle):
    p = cli("analyze", log, "--vehicle", vehicle, "--json", f"{Path(log).stem}-{Path(vehicle).stem}.json",
            "--force", cwd=d)
    assert p.returncode == 0, p.stderr
    return json.loads((d / f"{Path(log).stem}-{Path(vehicle).stem}.json").read_text())


# ------------------------------------------------------------------ the file
@pytest.mark.xdist_group("calibrated")
def test_calibrated_file_loads_and_records_its_flights(calibrated):
    d, out = calibrated
    veh = load_vehicle(d / "quad-cal.toml")
    assert veh.source == "calibration"
    cal = veh.calibration
    sha = hashlib.sha256((d / "healthy.tlog").read_bytes()).hexdigest()
    assert cal["flight"] == [dict(cal["flight"][0], name="healthy.tlog", sha256=sha)]
    assert cal["rates_hz"]["gyro"] == pytest.approx(50, rel=0.02)
    assert cal["date"].endswith("Z")
    # the rough file's kT (15 % high) is corrected from the hover and the file's mass
    true_kt = json.loads((d / "healthy.truth.json").read_text())["true_vehicle"]["thrust_coeff"]
    rough_kt = load_vehicle(d / "healthy.toml").thrust_coeff
    assert rough_kt == pytest.approx(1.15 * true_kt)
    assert veh.thrust_coeff == pytest.approx(true_kt, rel=0.02)
    idf = cal["identified"]
    for key in ("hover_thrust", "motor_trim", "thrust_coeff", "trim_torque_nm"):
        assert "value" in idf[key] and "sigma" in idf[key], key
    assert all(s > 0 for s in idf["motor_trim"]["sigma"])
    # what 50/25 Hz hover-ish data cannot give is refused with a reason, and said so
    for key, why in cal["not_identified"].items():
        assert why and f"{key.replace('_', ' ')} not identifiable: {why}" in out
    # every identified or refused quantity is accounted for
    assert {"roll_effectiveness", "pitch_effectiveness", "yaw_effectiveness", "motor_lag_s"} <= \
        set(idf) | set(cal["not_identified"])
    # the CG offset (x +4 mm, y -3 mm) shows as trim: rotors nearer the CG carry more
    trim = np.array(cal["motor_trim"])
    assert trim[3] < 1 < trim[2]      # quad X: the CG forward-left loads front-left motor 3, unloads rear-right 4
    # writing it again gives text that loads to the same table
    again = vehicle_from_dict(tomllib.loads(veh.to_toml()), source="again")
    assert again.calibration == cal and again.source == "calibration"


@pytest.mark.xdist_group("calibrated")
def test_unknown_calibration_key_is_rejected(calibrated, tmp_path):
    d, _ = calibrated
    text = (d / "quad-cal.toml").read_text().replace("motor_trim_spread", "motor_trim_sprad", 1)
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(VehicleError, match=r"unknown key 'calibration.motor_trim_sprad' \(did you mean "
                                           r"'calibration.motor_trim_spread'\?\)"):
        load_vehicle(tmp_path / "bad.toml")


# ------------------------------------------------------- damage from take-off
@pytest.mark.xdist_group("calibrated")
@pytest.mark.parametrize("rotor,f", [(1, 0.7), (3, 0.75), (4, 0.8)])
def test_damage_from_take_off_is_named_and_sized(calibrated, rotor, f):
    d, _ = calibrated
    log = simulate(d, f"r{rotor}-{f}", "--fault", f"{rotor}:{f}@0", seed=100 + rotor)
    res = analyze(d, log.name, "quad-cal.toml")
    v = res["verdict"]
    assert v["rotor"] == rotor and abs(v["f"] - f) <= F_TOL and v["onset_s"] <= 10.0, v
    assert res["vehicle"]["from"] == "calibration"
    assert res["vehicle"]["calibration"]["flights"] == ["healthy.tlog"]
    assert "calibrated" in res["vehicle"]["detail"] and "healthy.tlog" in res["vehicle"]["detail"]
    first = next(a for a in res["alerts"] if a["severity"] == "CRITICAL")
    assert first["t_s"] <= 10.0 and f"motor {rotor}" in first["text"]
    # the rough file alone learns the damage as the new normal (what calibrating prevents)
    rough = analyze(d, log.name, log.with_suffix(".toml").name)
    assert rough["verdict"]["rotor"] is None


@pytest.mark.xdist_group("calibrated")
def test_small_damage_from_take_off_is_at_least_a_warning(calibrated):
    d, _ = calibrated
    log = simulate(d, "r2-0.8", "--fault", "2:0.8@0", seed=120)
    res = analyze(d, log.name, "quad-cal.toml")
    warned = [a for a in res["alerts"] if a["severity"] in ("WARNING", "CRITICAL") and "motor 2" in a["text"]]
    assert warned and warned[0]["t_s"] <= 10.0
    assert not [a for a in res["alerts"] if a["severity"] in ("WARNING", "CRITICAL") and "motor 2" not in a["text"]]


@pytest.mark.xdist_group("calibrated")
@pytest.mark.parametrize("seed,manoeuvre", [(31, "hover"), (32, "moderate")])
def test_healthy_flights_stay_quiet(calibrated, seed, manoeuvre):
    d, _ = calibrated
    log = simulate(d, f"ok{seed}", "--manoeuvre", manoeuvre, duration=30, seed=seed)
    res = analyze(d, log.name, "quad-cal.toml")
    assert res["verdict"]["status"] == "healthy" and res["alerts"] == []


# ------------------------------------------------------------------ refusals
@pytest.mark.xdist_group("calibrated")
def test_refusals_are_one_line_and_write_nothing(calibrated, tmp_path):
    d, _ = calibrated
    simulate(tmp_path, "short", duration=6, seed=41)
    simulate(tmp_path, "damaged", "--fault", "1:0.6@0", duration=15, seed=42)
    simulate(tmp_path, "midflight", "--fault", "2:0.7@8", duration=16, seed=43)
    for log, pattern in (("short.tlog", "too short"), ("damaged.tlog", "motor 1 needs"),
                         ("midflight.tlog", "motor 2's trim moves during the flight")):
        p = cli("calibrate", log, "--out", "out.toml", cwd=tmp_path)
        assert p.returncode == 2, (log, p.stdout, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mavfdi: error: ") and pattern in lines[0], lines
        assert not (tmp_path / "out.toml").exists()
    # an existing file needs --force
    (tmp_path / "mine.toml").write_text("mine")
    p = cli("calibrate", d / "healthy.tlog", "--out", "mine.toml", cwd=tmp_path)
    assert p.returncode == 2 and "--force" in p.stderr and (tmp_path / "mine.toml").read_text() == "mine"
    p = cli("calibrate", d / "healthy.tlog", "--vehicle", d / "healthy.toml", "--out", "mine.toml", "--force",
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert load_vehicle(tmp_path / "mine.toml").source == "calibration"


@pytest.mark.xdist_group("calibrated")
def test_two_flights_narrow_the_spread_and_a_disagreeing_one_is_refused(calibrated):
    d, _ = calibrated
    simulate(d, "healthy2", "--manoeuvre", "moderate", duration=30, seed=12)
    p = cli("calibrate", "healthy.tlog", "healthy2.tlog", "--out", "two.toml", cwd=d)
    assert p.returncode == 0, p.stderr
    one, two = load_vehicle(d / "quad-cal.toml").calibration, load_vehicle(d / "two.toml").calibration
    assert [f["name"] for f in two["flight"]] == ["healthy.tlog", "healthy2.tlog"]
    assert max(two["motor_trim_sigma"]) < max(one["motor_trim_sigma"])
    # a rotor 30 % weak from take-off stands further from the others than real vehicles' trims
    # move between healthy flights (a 10-20 % one may not: that is what a history of flights
    # is for)
    simulate(d, "weak", "--fault", "3:0.7@0", duration=30, seed=13)
    p = cli("calibrate", "healthy.tlog", "healthy2.tlog", "weak.tlog", "--out", "three.toml", cwd=d)
    assert p.returncode == 2 and "weak.tlog: motor 3" in p.stderr, p.stderr
    assert not (d / "three.toml").exists()


# --------------------------------------------------------------- other inputs
def test_dataflash_bin_calibrates_and_finds_damage(tmp_path):
    from mavfdi.vehicle_params import params_for_vehicle

    true = load_vehicle("quad-plus-450")
    rough = replace(true, thrust_coeff=true.thrust_coeff * 1.15)
    (tmp_path / "rough.toml").write_text(rough.to_toml())
    params = params_for_vehicle(true)
    for name, cfg in (("cal.bin", SimConfig(cg_offset_m=(0.003, 0.004, 0.0), seed=51, manoeuvre="moderate")),
                      ("r2.bin", SimConfig(cg_offset_m=(0.003, 0.004, 0.0), seed=52, fault_rotor=2, fault_f=0.75))):
        res = simulate_flight(true, cfg, 30.0 if name == "cal.bin" else 15.0, 200.0, 50.0)
        write_bin(tmp_path / name, res, params)
    p = cli("calibrate", "cal.bin", "--vehicle", "rough.toml", "--out", "cal.toml", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    veh = load_vehicle(tmp_path / "cal.toml")
    assert veh.calibration["flight"][0]["kind"] == "bin"
    assert veh.thrust_coeff == pytest.approx(true.thrust_coeff, rel=0.02)
    res = analyze(tmp_path, "r2.bin", "cal.toml")
    assert res["verdict"]["rotor"] == 2 and abs(res["verdict"]["f"] - 0.75) <= F_TOL, res["verdict"]


@pytest.mark.e2e
@pytest.mark.xdist_group("live-2")
def test_live_link_for_n_seconds(tmp_path):
    port = free_udp_port()
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # the vehicle first: its 14 s of recording start when calibrate does, so the simulator's
    # own start-up (imports, compiled code) must not eat into them on a loaded machine
    sim = subprocess.Popen([sys.executable, "-m", "mavfdi", "simulate", "--connect", f"udpout:127.0.0.1:{port}",
                            "--duration", "24", "--seed", "61", "--cg-offset", CG], cwd=tmp_path, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert sim.stdout.readline().startswith("simulating"), sim.stderr.read()
        cal = subprocess.run([sys.executable, "-m", "mavfdi", "calibrate", "--connect", f"udpin:127.0.0.1:{port}",
                              "--seconds", "14", "--vehicle", "quad-x-450", "--out", "live.toml"],
                             cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
        sim.communicate(timeout=60)
    finally:
        sim.kill()
    assert sim.returncode == 0
    assert cal.returncode == 0, cal.stderr
    veh = load_vehicle(tmp_path / "live.toml")
    fl = veh.calibration["flight"][0]
    assert fl["kind"] == "link" and fl["name"].startswith(f"udpin:127.0.0.1:{port}@") and fl["steady_s"] >= 8


# ------------------------------------------------------------ the Python face
def _arrays(vehicle, seed, **kw):
    r = simulate_flight(vehicle, SimConfig(seed=seed, cg_offset_m=(0.004, -0.003, 0.0), **kw), 25.0, 100.0, 50.0)
    return SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)


def test_calibrate_arrays_is_a_plain_function_of_plain_data():
    import pickle

    veh = load_vehicle("quad-x-450")
    a = _arrays(veh, 71)
    out = pickle.loads(pickle.dumps(calibrate_arrays([a], veh, names=["a"], date="2025-01-01T00:00:00Z")))
    assert out["ok"] and out["error"] is None
    back = vehicle_from_dict(tomllib.loads(out["vehicle_toml"]), source="fleet")
    assert back.calibration["date"] == "2025-01-01T00:00:00Z"
    assert back.calibration["flight"][0] == dict(back.calibration["flight"][0], name="a", sha256=sha256_arrays(a))
    bad = calibrate_arrays([_arrays(veh, 72, fault_rotor=2, fault_f=0.6)], veh)
    assert not bad["ok"] and "motor 2 needs" in bad["error"] and bad["vehicle_toml"] is None


def test_effectiveness_identified_from_a_manoeuvring_fast_flight():
    """200/50 Hz with aggressive manoeuvres and hover stretches: roll and pitch effectiveness
    are identified against a file whose kT is 15 % high (scale ~1/1.15 before the hover's kT)."""
    true = load_vehicle("quad-x-450")
    rough = replace(true, thrust_coeff=true.thrust_coeff * 1.15)
    r = simulate_flight(true, SimConfig(seed=81, manoeuvre="aggressive"), 60.0, 200.0, 50.0)
    a = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    cfg = CalibrationConfig(min_steady_s=2.0, max_trim_change=0.5)
    veh, table = calibrate([Flight("aggr", sha256_arrays(a), a, rough)], rough, config=cfg)
    idf, refused = table["identified"], table["not_identified"]
    roll, yaw = idf["roll_effectiveness"], idf["yaw_effectiveness"]
    assert roll["value"] == pytest.approx(1 / 1.15, rel=0.05) and roll["corr"] >= 0.9, roll
    assert yaw["value"] == pytest.approx(1.0, rel=0.05), yaw          # kQ was right
    # this manoeuvre rolls more than it pitches: pitch is identified or refused for its excitation
    assert "pitch_effectiveness" in idf or "excitation too low" in refused["pitch_effectiveness"]
    # B/J of the calibrated vehicle matches the plant's within 5 % on roll
    assert veh.B[0, 0] / veh.ixx == pytest.approx(true.B[0, 0] / true.ixx, rel=0.05)
    assert 0.005 < idf["motor_lag_s"]["value"] < 0.05


def test_too_still_a_flight_is_refused():
    veh = load_vehicle("quad-x-450")
    a = _arrays(veh, 91)
    idle = SampleArrays(a.gyro_t, a.gyro, a.servo_t, np.where(a.servo > 0, 1000.0, 0.0), [])
    with pytest.raises(CalibrationError, match="never flew"):
        calibrate([Flight("idle", "0", idle, veh)], veh)


def test_trim_learning_stays_within_the_calibrated_band():
    """A slow trim change the detector would learn (below its test) is held at the band's edge."""
    veh = load_vehicle("quad-x-450")
    cal = calibrate_arrays([_arrays(veh, 95)], veh, date="2025-01-01T00:00:00Z")
    cveh = vehicle_from_dict(tomllib.loads(cal["vehicle_toml"]), source="c")
    tn = Tuning()
    u_h = cveh.hover_omega2()
    u = np.full(4, u_h)
    tau_cal = np.asarray(cveh.calibration["trim_torque_nm"]) * u_h / cveh.calibration["hover_omega2"]
    band = 3.0 * np.asarray(cveh.calibration["trim_band_nm"]) * u_h / cveh.calibration["hover_omega2"]
    offset = np.array([2.0 * band[0], 0.0, 0.0])
    rng = np.random.default_rng(0)
    runs = {}
    for name, v in (("calibrated", cveh), ("plain", replace(cveh, calibration=None))):
        iso = Isolator(v, tn)
        noise = 0.5
        for k in range(200 * 120):
            jw = tau_cal + offset * min(1.0, k / (200 * 60)) + rng.normal(0, noise, 3)
            res = iso.update(0.005, jw, u, cveh.B @ u, np.zeros(3))
        runs[name] = (iso._s[0]["tau0"].copy(), res)
    tau_c, res_c = runs["calibrated"]
    tau_p, _ = runs["plain"]
    assert abs(tau_c[0] - tau_cal[0]) <= band[0] * 1.001
    assert abs(tau_p[0] - (tau_cal[0] + offset[0])) < 0.5 * band[0]   # uncalibrated: learned it all


@pytest.mark.xdist_group("calibrated")
def test_live_path_sizes_against_the_calibration_as_analyze_does(calibrated):
    """The monitor and the MAVProxy module feed the Detector sample by sample: with a
    calibrated vehicle that gives analyze's batch verdict and alerts exactly."""
    from mavfdi.analysis import analyze_file

    d, _ = calibrated
    log = simulate(d, "live-r4", "--fault", "4:0.75@0", seed=130)
    batch = analyze_file(log, d / "quad-cal.toml")
    live = analyze_file(log, d / "quad-cal.toml", fast=False)
    assert batch["verdict"]["rotor"] == 4 and live["verdict"] == batch["verdict"]
    assert live["alerts"] == batch["alerts"]
