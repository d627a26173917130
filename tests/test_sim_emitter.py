"""The emitter and `mavfdi simulate --out`: wire format, determinism, and a physics check
that the log agrees with the vehicle file written beside it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavfdi.cli import _register, main
from mavfdi.errors import OutputExists
from mavfdi.mavlink import parse_packets
from mavfdi.sim import Plant, SimConfig
from mavfdi.sim.emitter import TLOG_EPOCH_S, Emitter, EmitterConfig, split_tlog, write_simulated_log
from mavfdi.vehicle import load_vehicle

pytestmark = pytest.mark.xdist_group("sim_emitter")   # one worker: the module's flight once

V = load_vehicle("quad-x-450")
_register()


def read_log(path: Path):
    """(records, messages, vehicle, truth) of a simulated log and its side files."""
    recs = split_tlog(path.read_bytes())
    msgs = parse_packets(b"".join(p for _, p in recs))
    assert len(msgs) == len(recs)  # every record is one good packet
    veh = load_vehicle(path.with_suffix(".toml"))
    truth = json.loads(Path(f"{path.with_suffix('')}.truth.json").read_text())
    return recs, msgs, veh, truth


def torque_windows(msgs, veh, t_from: float, t_to: float, win_s: float = 0.2):
    """Integral form of the physics over windows [a, b] of the log (no differentiation):

        J (w(b) - w(a)) + int w x (J w) dt - B int u dt = -sum_i c_i B_i int u_i dt,  c_i = 1 - f_i

    u = Omega^2 from the logged PWM through the ESC map of the .toml beside the
    log, held between SERVO_OUTPUT_RAW samples and lagged by its time constant.
    Returns Y (3k,) and X (3k, n): column i is -B_i int u_i.
    """
    g = [m for m in msgs if m.name == "HIGHRES_IMU"]
    s = [m for m in msgs if m.name == "SERVO_OUTPUT_RAW"]
    tg = np.array([m.fields["time_usec"] for m in g]) / 1e6
    w = np.array([[m.fields[k] for k in ("xgyro", "ygyro", "zgyro")] for m in g])
    ts = np.array([m.fields["time_usec"] for m in s]) / 1e6
    pwm = np.array([[m.fields[f"servo{mo.servo}_raw"] for mo in veh.motors] for m in s], dtype=float)
    t0 = tg[0]  # the vehicle clock at the log's first record (both start at t = 0)
    tg, ts = tg - t0, ts - t0
    dt = 0.001
    tf = np.arange(0.0, tg[-1], dt)
    idx = np.clip(np.searchsorted(ts, tf, side="right") - 1, 0, len(ts) - 1)
    ucmd = veh.pwm_to_omega2(pwm[idx])
    a = 1.0 - np.exp(-dt / veh.time_constant_s)
    u = np.empty_like(ucmd)
    u[0] = ucmd[0]
    for k in range(1, len(tf)):
        u[k] = u[k - 1] + a * (ucmd[k] - u[k - 1])
    wf = np.column_stack([np.interp(tf, tg, w[:, i]) for i in range(3)])
    J, B = veh.J, veh.B
    gyro_term = np.cross(wf, wf * J)
    n = int(round(win_s / dt))
    X, Y = [], []
    for k0 in range(0, len(tf) - n, n):
        if not (t_from <= tf[k0] and tf[k0 + n] <= t_to):
            continue
        sl = slice(k0, k0 + n)
        iu = u[sl].sum(axis=0) * dt
        Y.append(J * (wf[k0 + n] - wf[k0]) + gyro_term[sl].sum(axis=0) * dt - B @ iu)
        X.append(-B * iu[None, :])
    return np.concatenate(Y), np.vstack(X)


def single_rotor_fit(Y, X):
    """Least squares of Y = c X_i for each rotor i alone (one fault at a time, like eq 25).
    Returns [(relative residual, c, rotor 1-based)] best first."""
    out = []
    for i in range(X.shape[1]):
        x = X[:, i]
        c = float(x @ Y / (x @ x))
        out.append((float(np.sum((Y - c * x) ** 2) / np.sum(Y ** 2)), c, i + 1))
    return sorted(out)


@pytest.fixture(scope="module")
def rotor3_log(tmp_path_factory):
    p = tmp_path_factory.mktemp("sim") / "r3.tlog"
    write_simulated_log(p, V, SimConfig(fault_rotor=3, fault_f=0.6, fault_onset_s=10.0, seed=4), duration_s=25.0)
    return p


def test_physics_check_recovers_one_minus_f_on_the_right_rotor(rotor3_log):
    recs, msgs, veh, truth = read_log(rotor3_log)
    assert truth["rotor"] == 3 and truth["f"] == 0.6 and truth["onset_s"] == 10.0
    Y, X = torque_windows(msgs, veh, truth["onset_s"] + 1.0, 1e9)
    (r_best, c_best, rotor), (r_next, _, _) = single_rotor_fit(Y, X)[:2]
    assert rotor == 3
    assert abs(c_best - (1 - 0.6)) < 0.02  # measured 0.401
    assert r_best < 0.02 and r_next > 5 * r_best  # the model explains the log; other rotors do not
    # before the fault the same fit finds nothing on any rotor
    Y0, X0 = torque_windows(msgs, veh, 1.0, truth["onset_s"] - 0.5)
    for _, c, _ in single_rotor_fit(Y0, X0):
        assert abs(c) < 0.02


def test_cli_log_rotor2_half_and_files(tmp_path):
    p = tmp_path / "r2.tlog"
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--out", str(p), "--fault", "2:0.5@6", "--duration", "14", "--seed", "3"])
    assert e.value.code in (0, None)
    recs, msgs, veh, truth = read_log(p)
    np.testing.assert_array_equal(veh.B, V.B)  # the vehicle file beside it is the one flown
    assert (veh.esc, veh.time_constant_s, tuple(veh.J)) == (V.esc, V.time_constant_s, tuple(V.J))
    assert {k: truth[k] for k in ("rotor", "f", "onset_s")} == {"rotor": 2, "f": 0.5, "onset_s": 6.0}
    Y, X = torque_windows(msgs, veh, 7.0, 1e9)
    _, c, rotor = single_rotor_fit(Y, X)[0]
    assert rotor == 2 and abs(c - 0.5) < 0.02
    # tlog headers: simulated time from the fixed epoch, monotonic, first record at the epoch
    t = np.array([r[0] for r in recs])
    assert t[0] == TLOG_EPOCH_S and np.all(np.diff(t) >= 0) and t[-1] - t[0] == pytest.approx(14.0, abs=0.01)
    names = [m.name for m in msgs]
    assert names[0] == "HEARTBEAT"
    hb = msgs[0]
    assert (hb.sysid, hb.compid, hb.fields["type"], hb.fields["autopilot"]) == (1, 1, 2, 3)
    assert hb.fields["base_mode"] & 128  # armed
    params = {m.fields["param_id"]: m.fields["param_value"] for m in msgs if m.name == "PARAM_VALUE"}
    # what an ArduCopter QUAD/X has: the frame, the motor outputs, the ESC map and the hover thrust
    assert {k: params[k] for k in ("MOT_PWM_MIN", "MOT_PWM_MAX", "MOT_SPIN_MIN", "MOT_SPIN_MAX", "MOT_THST_EXPO")} \
        == {"MOT_PWM_MIN": 1000.0, "MOT_PWM_MAX": 2000.0, "MOT_SPIN_MIN": pytest.approx(0.15),
            "MOT_SPIN_MAX": pytest.approx(0.95), "MOT_THST_EXPO": pytest.approx(0.65)}
    assert (params["FRAME_CLASS"], params["FRAME_TYPE"]) == (1, 1)
    assert [params[f"SERVO{i}_FUNCTION"] for i in range(1, 17)] == [33, 34, 35, 36] + [0] * 12
    assert params["MOT_THST_HOVER"] == pytest.approx(V.hover_omega2() / V.omega_max_rad_s ** 2, rel=1e-6)
    texts = [m.fields["text"] for m in msgs if m.name == "STATUSTEXT"]
    assert texts == ["Frame: QUAD/X"] and names.index("STATUSTEXT") < names.index("PARAM_VALUE")
    # default rates: 200 / 50 / 25 / 1 / 1 Hz
    for name, hz in (("HIGHRES_IMU", 200), ("SERVO_OUTPUT_RAW", 50), ("ATTITUDE", 25), ("HEARTBEAT", 1), ("SYS_STATUS", 1)):
        assert names.count(name) == pytest.approx(14 * hz, abs=2), name
    # refuses to overwrite: one line, exit 2
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--out", str(p), "--duration", "1"])
    assert e.value.code == 2
    with pytest.raises(OutputExists):
        write_simulated_log(p, V, SimConfig(), duration_s=1.0)


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path):
    cfg = SimConfig(fault_rotor=1, fault_f=0.8, fault_onset_s=1.0, manoeuvre="moderate", seed=9)
    ecfg = EmitterConfig(jitter_s=0.002, loss=0.05, seed=9, send_params_at_start=True)
    a, b, c = tmp_path / "a.tlog", tmp_path / "b.tlog", tmp_path / "c.tlog"
    write_simulated_log(a, V, cfg, ecfg, 3.0)
    write_simulated_log(b, V, cfg, ecfg, 3.0)
    write_simulated_log(c, V, SimConfig(seed=10), ecfg, 3.0)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    recs = split_tlog(a.read_bytes())
    imu = [m for m in parse_packets(b"".join(p for _, p in recs)) if m.name == "HIGHRES_IMU"]
    assert 0.9 * 600 < len(imu) < 0.99 * 600  # 5 % loss of 601
    seqs = [r[1][4] for r in recs]
    assert len(set(np.diff(seqs) % 256)) > 1  # loss shows up as sequence gaps


def test_scaled_imu_units_and_servo_time_wraps():
    plant = Plant(V, SimConfig(initial_rates_rad_s=(0.4, -0.3, 0.2), gyro_noise_rad_s=0.0, disturbance_nm=0.0))
    em = Emitter(plant, EmitterConfig(gyro_msg="scaled2", boot_offset_s=4294.0), console=lambda s: None)
    assert em.rates["SCALED_IMU2"] == 200 and em.rates["HIGHRES_IMU"] == 0
    f = em.fields("SCALED_IMU2")
    assert (f["xgyro"], f["ygyro"], f["zgyro"]) == (400, -300, 200)  # mrad/s int16
    assert -1100 < f["zacc"] < -900  # about -1 g in mG (thrust along -z)
    plant.step(1000)  # 1 s later the vehicle clock passed 2^32 us
    s = em.fields("SERVO_OUTPUT_RAW")
    assert s["time_usec"] == int(4295.0 * 1e6) & 0xFFFFFFFF < 1_000_000
    assert all(s[f"servo{i}_raw"] == 0 for i in range(5, 17))
    assert all(1100 < s[f"servo{i}_raw"] < 1900 for i in range(1, 5))


def test_cli_bad_arguments_are_one_line(capsys):
    for args in (["--out", "x.tlog", "--fault", "9:0.5@1"], ["--out", "x.tlog", "--fault", "1:1.5@1"],
                 ["--out", "x.tlog", "--rate", "HIGHRES_IMU"], ["--duration", "3"],
                 ["--out", "x.tlog", "--gyro-msg", "raw"], ["--out", "x.tlog", "--vehicle", "nope"]):
        with pytest.raises(SystemExit) as e:
            main(["simulate", *args])
        assert e.value.code == 2, args
        err = capsys.readouterr().err.strip()
        assert err.startswith("mavfdi: error:") and "\n" not in err, err
    assert not Path("x.tlog").exists()


@pytest.mark.e2e
def test_make_logs_reproduces_the_sample_logs_byte_for_byte():
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    r = subprocess.run([sys.executable, str(root / "scripts" / "make_logs.py"), "--check"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for p in (root / "logs").glob("*.tlog"):
        assert p.stat().st_size < 1_000_000


def test_mismatch_truth_records_the_true_plant(tmp_path):
    p = tmp_path / "m.tlog"
    truth = write_simulated_log(p, V, SimConfig(mismatch=True, seed=12), duration_s=2.0)
    saved = json.loads((tmp_path / "m.truth.json").read_text())
    assert saved["rotor"] is None and saved["f"] is None and saved["onset_s"] is None
    t = saved["true"]
    assert t == truth["true"]
    assert t["thrust_coeff"] != V.thrust_coeff and t["thrust_expo"] != V.esc.thrust_expo
    assert load_vehicle(tmp_path / "m.toml").thrust_coeff == V.thrust_coeff  # the file keeps the nominal


def test_fault_time_has_the_same_origin_in_a_tlog_and_a_bin(tmp_path):
    """``--fault M:F@T``: T s from the log's first record in either format.  A .bin started
    its log at boot 1 ms while the flight began at boot 5 s, so @10 read as 15 s there."""
    from tests.support.cli import run_mavfdi

    onset = {}
    for ext in ("tlog", "bin"):
        out = tmp_path / f"f.{ext}"
        r = run_mavfdi("simulate", "--out", out, "--duration", "14", "--fault", "3:0.6@10", "--seed", "2")
        assert r.returncode == 0, r.stderr
        truth = json.loads((tmp_path / "f.truth.json").read_text())
        assert truth["onset_s"] == pytest.approx(10.0, abs=0.01), (ext, truth["onset_s"])
        r = run_mavfdi("analyze", out, "--json", tmp_path / "r.json")
        assert r.returncode == 0, r.stderr
        onset[ext] = json.loads((tmp_path / "r.json").read_text())["verdict"]["onset_s"]
        (tmp_path / "r.json").unlink()
        for p in tmp_path.glob("f.*"):
            p.unlink()
    assert onset["tlog"] == pytest.approx(10.0, abs=0.5) and onset["bin"] == pytest.approx(10.0, abs=0.5), onset
    assert abs(onset["tlog"] - onset["bin"]) <= 0.3, onset
    import re
    shown = " ".join(re.sub(r"[│╭╮╰╯─]", " ", run_mavfdi("simulate", "--help").stdout).split())
    assert "from the flight's first record in a .tlog, a .bin and a .ulg alike" in shown
