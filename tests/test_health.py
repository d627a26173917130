"""Motor health across flights (mavfdi/health.py): the share in steady flight, the weak-rotor
signatures, the history, and the real CLI over simulated .bin flights with a rotor damaged
before take-off."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from mavfdi.health import (HealthConfig, Pool, Signatures, calibration_pool, decide, flight_shares, history, judge,
                           motor_line, order_flights)
from mavfdi.samples import ArmedSample, SampleArrays
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.plant import SimConfig, simulate_flight, with_variability
from mavfdi.vehicle import load_vehicle
from tests.support.cli import run_mavfdi


def _arrays(r, events=()):
    return SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, list(events))


def test_quad_signature_is_exact():
    """A quad X re-solves thrust and three torques: the weak rotor needs 1/f, the others
    what they had, so its share is 4 / (1 + 3 f)."""
    sig = Signatures(load_vehicle("quad-x-450"))
    for i in range(4):
        s = sig.shares_at(i, 0.85)
        assert s[i] == pytest.approx(4 / (1 + 3 * 0.85), abs=1e-9)
        assert np.allclose(np.delete(s, i), 4 * 0.85 / (1 + 3 * 0.85))
    # the patterns: roll, pitch, yaw, zero mean, one per motor rms
    assert np.allclose(sig.patterns.mean(axis=1), 0) and np.allclose((sig.patterns ** 2).mean(axis=1), 1)


def test_hexa_signature_spreads_over_neighbours():
    """A hexa's six commands have four degrees of freedom: a weak rotor's loss is shared."""
    sig = Signatures(frame_vehicle("hexa-x"))
    s = sig.shares_at(0, 0.85)
    assert s.sum() == pytest.approx(6)
    assert 1.0 < s[0] < 1 / 0.85 and int(np.argmax(s)) == 0
    assert np.ptp(np.delete(s, 0)) > 0.01      # the others do not all give the same


def test_share_of_a_rotor_damaged_before_take_off():
    v = load_vehicle("quad-x-450")
    r = simulate_flight(v, SimConfig(seed=3, fault_rotor=2, fault_f=0.8, fault_onset_s=0.0), 30.0, 25.0, 10.0)
    fs = flight_shares(v, _arrays(r))
    assert fs["share"] is not None and fs["windows"] >= 8
    assert fs["share"][1] == pytest.approx(4 / (1 + 3 * 0.8), abs=0.02)
    assert int(np.argmax(fs["share"])) == 1 and all(0 < x < 0.06 for x in fs["share_sd"])


def test_disarmed_and_idle_are_not_steady():
    """Disarmed stretches give no windows; a flight shorter than min_steady_s gives no share."""
    v = load_vehicle("quad-x-450")
    r = simulate_flight(v, SimConfig(seed=1), 30.0, 25.0, 10.0)
    full = flight_shares(v, _arrays(r))
    part = flight_shares(v, _arrays(r, [ArmedSample(0.0, True), ArmedSample(12.0, False)]))
    assert part["share"] is None and "too little steady flight" in part["reason"]
    assert full["windows"] > 10


def _pool(v, n, sd, rng, base=None):
    base = np.ones(v.n_motors) if base is None else base
    S = base + rng.normal(0, sd, (n, v.n_motors))
    S = S / S.mean(axis=1, keepdims=True)
    return Pool(S, np.full(S.shape, 0.003))


def test_judge_names_the_weak_motor_and_not_a_cg_move():
    v = load_vehicle("quad-x-450")
    sig = Signatures(v)
    rng = np.random.default_rng(0)
    pool = _pool(v, 10, 0.01, rng)
    cfg = HealthConfig()
    weak = judge(sig.shares_at(2, 0.85), np.full(4, 0.003), pool, sig, cfg)
    assert weak["candidate"] == 3 and weak["finding"][2] == "weak"
    assert weak["thrust_f"][2] == pytest.approx(0.85, abs=0.03)
    # a CG move forward: both front motors (1 and 3) up alike, no yaw: not one weak motor
    cg = np.ones(4) + 0.06 * sig.patterns[1]
    moved = judge(cg / cg.mean(), np.full(4, 0.003), pool, sig, cfg)
    assert moved["candidate"] is None and set(moved["finding"]) == {"ok"}


def test_a_yaw_pair_step_names_neither_motor_of_the_pair():
    """Motors 1 and 2 of a quad X spin the same way: both up together is the yaw pair's
    wander.  Each of them alone would pass the z test, but neither explains the step (it
    has no roll/pitch part): no motor is named.  Two motors that explain a step about as
    well are both "unknown" and listed as ambiguous."""
    v = load_vehicle("quad-x-450")
    sig = Signatures(v)
    pool = _pool(v, 10, 0.01, np.random.default_rng(2))
    for size in (0.08, 0.12):
        yaw = np.ones(4) + size * sig.patterns[2]      # motors 1 and 2 (ccw) up, 3 and 4 down
        j = judge(yaw / yaw.mean(), np.full(4, 0.003), pool, sig, HealthConfig())
        assert j["z"][0] > 4 and j["z"][1] > 4
        assert j["candidate"] is None and j["ambiguous"] == [] and set(j["finding"]) == {"ok"}
    # the same size of step on motor 1 alone is named
    one = judge(sig.shares_at(0, 0.85), np.full(4, 0.003), pool, sig, HealthConfig())
    assert one["candidate"] == 1 and one["ambiguous"] == []
    # a near tie between two motors: neither is named
    finding, cand, amb = decide(np.array([4.0, 3.8, -2.0, -2.2]), np.array([0.9, 0.9, 1.05, 1.05]),
                                np.array([3.0, 3.0, -3.0, -3.0]), HealthConfig())
    assert (cand, amb, finding) == (None, [1, 2], ["unknown", "unknown", "ok", "ok"])


def _shares_thrust_drag(sig, i, f_thrust, f_drag):
    """A symmetric hover's shares with rotor i at f_thrust of its thrust and f_drag of its
    drag torque (the Signatures model has both at f)."""
    eff_t, eff_d = np.ones(sig.n), np.ones(sig.n)
    eff_t[i], eff_d[i] = f_thrust, f_drag
    A = np.vstack([sig.B4[:3] * eff_t, sig.B4[3] * eff_d]) @ sig.M
    u = sig.M @ np.linalg.solve(A, sig.B4 @ np.ones(sig.n))
    return u / u.mean()


@pytest.mark.parametrize("f_thrust,f_drag", [(0.8, 0.8 ** 1.25), (0.8, 0.9), (0.75, 0.6), (0.7, 0.8)])
def test_a_cut_propeller_is_named_when_its_drag_falls_otherwise_than_its_thrust(f_thrust, f_drag):
    """A propeller cut at the tips loses more drag torque than thrust (thrust ~ D^4, torque
    ~ D^5); a chipped one may lose less.  The signature (thrust and drag both at f) is then
    off in yaw; a large step is still named, on its own motor, sized near its thrust."""
    v = load_vehicle("quad-x-450")
    sig = Signatures(v)
    pool = _pool(v, 40, 0.004, np.random.default_rng(5))     # a long, tight history: large z
    for i in range(4):
        j = judge(_shares_thrust_drag(sig, i, f_thrust, f_drag), np.full(4, 0.004), pool, sig, HealthConfig())
        assert (j["candidate"], j["finding"][i]) == (i + 1, "weak"), (i, j["z"], j["ambiguous"])
        assert abs(j["thrust_f"][i] - f_thrust) < 0.08


def test_weak_is_tried_before_strong():
    """On a hexa X, motor 1 weak and motor 2 (opposite, other spin) strong move the shares
    alike: damage makes rotors weak, so weak is the finding.  A strong motor needs z_strong."""
    sig = Signatures(frame_vehicle("hexa-x"))
    assert np.allclose(sig.g[:, 0], -sig.g[:, 1], atol=1e-6)
    cfg = HealthConfig()
    z = np.array([4.0, -4.0, 1.0, -1.0, 0.5, -0.5])
    f = np.array([0.85, 1.15, 0.97, 1.03, 0.99, 1.01])
    yz = np.array([2.0, -2.0, 0.5, -0.5, 0.2, -0.2])
    finding, cand, amb = decide(z, f, yz, cfg)
    assert (cand, finding[0], amb) == (1, "weak", [])
    # no weak motor: a strong one at z_strong, not below
    z2 = np.array([-0.5, -1.0, -3.2, 0.3, 0.2, 0.1])
    f2 = np.array([1.01, 1.02, 1.08, 0.99, 0.99, 1.0])
    y2 = np.array([-0.2, -0.5, -2.0, 0.1, 0.1, 0.0])
    assert decide(z2, f2, y2, cfg)[1] is None
    finding, cand, _ = decide(z2 * 1.2, f2, y2, cfg)
    assert (cand, finding[2]) == (3, "strong")


def test_one_flight_is_not_enough_for_a_finding():
    v = load_vehicle("quad-x-450")
    sig = Signatures(v)
    pool = _pool(v, 1, 0.0, np.random.default_rng(1))
    j = judge(sig.shares_at(0, 0.7), np.full(4, 0.003), pool, sig, HealthConfig())
    assert j["candidate"] is None and set(j["finding"]) == {"unknown"}
    assert "1 healthy flight" in j["reason"] and j["delta"][0] > 0.2


def test_order_by_log_start_then_name():
    rs = [{"path": p, "log_start_unix": t, "motor_shares": {}} for p, t in
          (("b/flight10.bin", 30.0), ("a/flight2.bin", 20.0), ("c/flight1.bin", 10.0))]
    assert [r["path"] for r in order_flights(rs)] == ["c/flight1.bin", "a/flight2.bin", "b/flight10.bin"]
    for r in rs:                       # without start times: by path, in natural order
        r["log_start_unix"] = None
        r["path"] = "d/" + r["path"].split("/")[1]
    assert [r["path"] for r in order_flights(rs)] == ["d/flight1.bin", "d/flight2.bin", "d/flight10.bin"]


def test_quick_history_real_like():
    """Quick size of benchmarks/motor_history.py: one real-like quad, 8 healthy flights (3 as
    the calibration), then each rotor at f = 0.8 from take-off: each damaged rotor named,
    no healthy flight flagged."""
    v = load_vehicle("quad-x-450")

    def fly(k, rotor=None):
        cfg = with_variability(SimConfig(seed=500 + k, vehicle_seed=7, fault_rotor=rotor, fault_f=0.8 if rotor else 1.0,
                                         manoeuvre="moderate"), "real-like")
        r = simulate_flight(v, cfg, 45.0, 25.0, 10.0)
        return {"source": f"f{k:02d}", "path": f"f{k:02d}", "motor_shares": flight_shares(v, _arrays(r))}

    healthy = [fly(k) for k in range(8)]
    cal = replace(v, calibration={"motor_share_flights": [h["motor_shares"]["share"] for h in healthy[:3]],
                                  "motor_share_flights_se": [h["motor_shares"]["share_se"] for h in healthy[:3]],
                                  "flight": [{"name": h["source"]} for h in healthy[:3]]})
    assert calibration_pool(cal).k == 3
    h = history(healthy[3:], cal)
    assert [f["flagged_motor"] for f in h["flights"]] == [None] * 5
    for rotor in range(1, 5):
        hh = history(healthy[3:] + [fly(10 + rotor, rotor)], cal)
        last = hh["flights"][-1]
        assert (last["flagged_motor"], last["finding"]) == (rotor, "weak"), last
        assert len(motor_line(dict(last["motors"][rotor - 1], share_sd=0.01))) <= 80


def test_cli_history_over_dataflash_logs(tmp_path):
    """The real CLI: simulate .bin flights of one vehicle (dataflash rates), calibrate from
    three, analyze the directory with --history, --plot and --table."""
    d = tmp_path / "logs"
    d.mkdir()
    common = ["--vehicle-seed", "4", "--dataflash-rates", "--duration", "40", "--no-vehicle-file"]
    for k in range(6):
        fault = ["--fault", "3:0.8@0"] if k == 5 else []
        r = run_mavfdi("simulate", "--out", str(d / f"flight{k + 1}.bin"), "--seed", str(40 + k), *common, *fault)
        assert r.returncode == 0, r.stderr
    assert "from take-off" in r.stdout
    cal = tmp_path / "cal.toml"
    r = run_mavfdi("calibrate", *[str(d / f"flight{k}.bin") for k in (1, 2, 3)], "--out", str(cal),
                   "--vehicle", "quad-x-450")
    assert r.returncode == 0, r.stderr
    assert "motor shares (steady flight) over 3 of 3 flight(s)" in r.stdout
    assert "flight-to-flight spread of each motor's share" in r.stdout and "warning" not in r.stdout
    hist, png, table = tmp_path / "h.json", tmp_path / "h.png", tmp_path / "t"
    r = run_mavfdi("analyze", str(d), "--vehicle", str(cal), "--history", str(hist), "--plot", str(png),
                   "--table", str(table), "--json", str(tmp_path / "all.json"))
    assert r.returncode == 0, r.stderr
    h = json.loads(hist.read_text())
    assert h["version"] == 1 and h["motors"] == 4 and h["calibration_flights"] == 3
    assert [f["source"] for f in h["flights"]] == [f"flight{k}.bin" for k in range(1, 7)]
    assert [f["flagged_motor"] for f in h["flights"]] == [None] * 5 + [3]
    assert h["flights"][-1]["finding"] == "weak" and "flight6.bin: motor 3 weak" in r.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv = (tmp_path / "t.csv").read_text().splitlines()
    assert csv[0].endswith("share_m4,delta_m4,finding_m4")
    res = json.loads((tmp_path / "all.json").read_text())
    m = res[-1]["motors"]
    assert [x["motor"] for x in m] == [1, 2, 3, 4] and m[2]["finding"] == "weak"
    assert set(m[0]) == {"motor", "share", "share_sd", "reference", "delta", "delta_sd", "thrust_f", "thrust_f_sd",
                         "finding"}
    assert m[2]["thrust_f"] == pytest.approx(0.8, abs=0.06)
    # one flight alone: shares and deltas, no finding, and calibrate says why
    one = tmp_path / "one.toml"
    r = run_mavfdi("calibrate", str(d / "flight1.bin"), "--out", str(one), "--vehicle", "quad-x-450")
    assert r.returncode == 0 and "warning: 1 flight(s) cannot show" in r.stdout
    r = run_mavfdi("analyze", str(d / "flight6.bin"), "--vehicle", str(one), "--json", str(tmp_path / "6.json"))
    six = json.loads((tmp_path / "6.json").read_text())
    assert {x["finding"] for x in six["motors"]} == {"unknown"} and six["motors"][2]["delta"] > 0.1
    assert "a finding needs 3" in r.stdout
    for line in r.stdout.splitlines():
        if line.startswith("  motor "):
            assert len(line) <= 80


def test_fault_from_take_off_tlog_and_bin_agree(tmp_path):
    """--fault M:F@0 is there from the first sample in a .tlog and a .bin alike."""
    shares = []
    for ext in ("tlog", "bin"):
        out = tmp_path / ext / f"f.{ext}"
        out.parent.mkdir()
        r = run_mavfdi("simulate", "--out", str(out), "--fault", "2:0.85@0", "--dataflash-rates", "--duration", "30",
                       "--seed", "2")
        assert r.returncode == 0, r.stderr
        r = run_mavfdi("analyze", str(out), "--json", str(tmp_path / f"{ext}.json"))
        assert r.returncode == 0, r.stderr
        shares.append([m["share"] for m in json.loads((tmp_path / f"{ext}.json").read_text())["motors"]])
    assert np.allclose(shares[0], shares[1], atol=0.01)
    assert shares[0][1] == pytest.approx(4 / (1 + 3 * 0.85), abs=0.02)


def test_idling_armed_on_the_ground_is_not_hover():
    """A long armed idle before take-off (motors at spin-arm, body still) is not steady flight:
    the hover is looked for near the vehicle's own, so the idle never becomes the reference."""
    v = load_vehicle("quad-x-450")
    r = simulate_flight(v, SimConfig(seed=4, fault_rotor=3, fault_f=0.85), 30.0, 25.0, 10.0)
    idle_t = np.arange(0.0, 60.0, 0.1)
    idle = np.zeros((len(idle_t), r.servo.shape[1]))
    idle[:, v.servo_channels] = 1100.0
    g_t = np.arange(0.0, 60.0, 0.04)
    arr = SampleArrays(np.r_[g_t, r.gyro_t + 60.0], np.vstack([np.zeros((len(g_t), 3)), r.gyro]),
                       np.r_[idle_t, r.servo_t + 60.0], np.vstack([idle, r.servo]), [ArmedSample(0.0, True)])
    with_idle = flight_shares(v, arr)
    alone = flight_shares(v, _arrays(r))
    assert with_idle["windows"] == alone["windows"]
    assert np.allclose(with_idle["share"], alone["share"], atol=1e-6)
