"""``mavfdi analyze`` end to end: real .tlog files, the real CLI (:func:`mavfdi.cli.main`), no mocks.

The CLI runs in this process (:mod:`tests.support.cli`); ``--jobs 2`` and the terminal
test run it as a child process, as a user does.

The sample logs are those in ``logs/`` (with their ``X.toml`` vehicle and
``X.truth.json``).  If ``logs/`` holds none, equivalent logs are generated once
per test run from the simulator (seeded, so the figures are reproducible).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavfdi.analysis import TABLE_COLUMNS, analyze_file
from mavfdi.mavlink import MavEncoder, TlogWriter
from mavfdi.sim import SimConfig, simulate_flight
from mavfdi.vehicle import load_vehicle
from tests.support.cli import run_mavfdi

pytestmark = pytest.mark.xdist_group("analyze")   # one worker: the batch run and logs once

REPO = Path(__file__).resolve().parents[1]
LOGS = REPO / "logs"
EPOCH = 1_700_000_000.0
BOOT_S = 20.0  # the vehicle clock at the first record

F_TOL = 0.05
ONSET_TOL_S = 0.5


# ------------------------------------------------------------------ small functions
def run_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """``mavfdi analyze ARGS`` (in this process: :mod:`tests.support.cli`), without MAVFDI_DEBUG."""
    env = dict(os.environ)
    env.pop("MAVFDI_DEBUG", None)
    return run_mavfdi("analyze", *args, cwd=cwd, env=env)


def assert_one_line_error(proc: subprocess.CompletedProcess, match: str) -> None:
    """Exit 2, exactly one stderr line naming the problem, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("mavfdi: error: "), lines
    assert match in lines[0], lines
    assert "Traceback" not in proc.stderr + proc.stdout


def write_tlog(path: Path, sim, *, gyro: bool = True, servo: bool = True, armed: bool = True) -> None:
    """Write a simulated flight as a MAVProxy-format tlog: HEARTBEAT 1 Hz,
    HIGHRES_IMU at the sim's gyro rate, SERVO_OUTPUT_RAW at its servo rate."""
    enc = MavEncoder(1, 1)
    recs = []  # (t_s, order, packet)
    base_mode = (128 if armed else 0) | 64 | 16 | 1
    for t in np.arange(0.0, sim.gyro_t[-1] + 1e-9, 1.0):
        recs.append((float(t), 0, enc.encode("HEARTBEAT", type=2, autopilot=3, base_mode=base_mode,
                                              custom_mode=2, system_status=4)))
    if gyro:
        for t, g in zip(sim.gyro_t.tolist(), sim.gyro.tolist()):
            recs.append((t, 1, enc.encode(
                "HIGHRES_IMU", time_usec=int(round((t + BOOT_S) * 1e6)), xacc=0.0, yacc=0.0, zacc=-9.8,
                xgyro=g[0], ygyro=g[1], zgyro=g[2], xmag=0.2, ymag=0.0, zmag=0.4, abs_pressure=1013.0,
                diff_pressure=0.0, pressure_alt=10.0, temperature=30.0, fields_updated=0x1FFF)))
    if servo:
        for t, s in zip(sim.servo_t.tolist(), sim.servo.tolist()):
            recs.append((t, 2, enc.encode("SERVO_OUTPUT_RAW", time_usec=int(round((t + BOOT_S) * 1e6)), port=0,
                                          **{f"servo{i + 1}_raw": int(s[i]) for i in range(16)})))
    recs.sort(key=lambda r: (r[0], r[1]))
    with TlogWriter(path) as w:
        for t, _, pkt in recs:
            w.write(EPOCH + t, pkt)


#: name -> (SimConfig kwargs, gyro Hz, servo Hz): the logs shipped in logs/.
GENERATED = {
    "healthy-hover": (dict(seed=11), 200.0, 50.0),
    "rotor1-0.8": (dict(fault_rotor=1, fault_f=0.8, fault_onset_s=10.0, seed=12), 200.0, 50.0),
    "rotor2-0.5": (dict(fault_rotor=2, fault_f=0.5, fault_onset_s=10.0, seed=13), 200.0, 50.0),
    "healthy-aggressive": (dict(manoeuvre="aggressive", seed=14), 200.0, 50.0),
    "default-rates": (dict(fault_rotor=3, fault_f=0.6, fault_onset_s=10.0, seed=15), 4.0, 4.0),
}


def generate_logs(out: Path) -> None:
    veh = load_vehicle("quad-x-450")
    for name, (kw, g_hz, s_hz) in GENERATED.items():
        sim = simulate_flight(veh, SimConfig(**kw), 20.0, gyro_rate_hz=g_hz, servo_rate_hz=s_hz)
        write_tlog(out / f"{name}.tlog", sim)
        (out / f"{name}.toml").write_text(veh.to_toml())
        truth = dict(sim.truth, duration_s=20.0)
        (out / f"{name}.truth.json").write_text(json.dumps(truth))


@pytest.fixture(scope="session")
def sample_dir(tmp_path_factory) -> Path:
    """``logs/`` if it holds logs, else a generated equivalent (never skipped)."""
    if LOGS.is_dir() and any(LOGS.glob("*.tlog")):
        return LOGS
    out = tmp_path_factory.mktemp("logs")
    generate_logs(out)
    return out


def sample_logs(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.suffix in (".tlog", ".bin"))


@pytest.fixture(scope="session")
def batch(sample_dir, tmp_path_factory) -> dict:
    """One sequential CLI run over every sample log: {stem: result}."""
    out = tmp_path_factory.mktemp("batch") / "all.json"
    proc = run_cli(sample_dir, "--json", out)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    results = json.loads(out.read_text())
    # a directory is taken recursively: logs/calibration/ (the calibration example) too
    every = [p for p in sample_dir.rglob("*") if p.suffix in (".tlog", ".bin")]
    assert isinstance(results, list) and len(results) == len(every)
    return {Path(r["path"]).stem: r for r in results}


@pytest.fixture(scope="session")
def faulty_tlog(sample_dir) -> Path:
    """A sample log with a fault, at full rates."""
    for p in sample_logs(sample_dir):
        truth = json.loads(p.with_suffix(".truth.json").read_text())
        if truth.get("rotor") and "default-rates" not in p.stem and p.suffix == ".tlog":
            return p
    raise AssertionError("no faulty full-rate tlog among the samples")


def truth_of(p: Path) -> dict:
    return json.loads(p.with_suffix(".truth.json").read_text())


def is_low_rate_sample(p: Path) -> bool:
    return "default-rates" in p.stem


# ------------------------------------------------------------- sample logs
def test_every_sample_log_has_truth(sample_dir):
    logs = sample_logs(sample_dir)
    assert len(logs) >= 5
    for p in logs:
        assert p.with_suffix(".truth.json").is_file(), p
    assert any(is_low_rate_sample(p) for p in logs)


def test_sample_logs_verdicts_match_truth(sample_dir, batch):
    """Names the truth's rotor, |f - truth| <= 0.05, |onset - truth| <= 0.5 s; healthy logs raise no
    alert; the default-rate log gets 'rates too low'.  All logs are checked before failing."""
    problems, figures = [], []
    for p in sample_logs(sample_dir):
        res, truth = batch[p.stem], truth_of(p)
        v = res["verdict"]
        figures.append(f"{p.stem}: rotor {v['rotor']} f {v['f']} onset {v['onset_s']} "
                       f"(truth rotor {truth.get('rotor')} f {truth.get('f')} onset {truth.get('onset_s')})")
        assert res["vehicle"]["from"] == "file"
        # the file gives everything; the log's ESC parameters win (as ever), and the report says so
        assert res["vehicle"]["detail"].startswith(f"{p.stem}.toml beside the log; from the log: ESC MOT_PWM_MIN/MAX")
        assert (res["vehicle"]["frame"], res["vehicle"]["motors"], res["vehicle"]["hover"]) == ("quad-x", 4, "mass")
        if is_low_rate_sample(p):
            if not (v["rotor"] is None and v["f"] is None and v["onset_s"] is None
                    and v.get("reason", "").startswith("rates too low: gyro ")
                    and "(need >= 10 and >= 5)" in v["reason"] and "set streamrate" in v.get("hint", "")):
                problems.append(f"{p.stem}: expected 'rates too low', got {v}")
            continue
        if truth.get("rotor") is None:
            if v["rotor"] is not None or res["alerts"]:
                problems.append(f"{p.stem}: healthy but verdict {v} and {len(res['alerts'])} alert(s): "
                                f"{[a['text'] for a in res['alerts'][:3]]}")
            continue
        if v["rotor"] != truth["rotor"]:
            problems.append(f"{p.stem}: rotor {v['rotor']} != truth {truth['rotor']} ({v})")
            continue
        if abs(v["f"] - truth["f"]) > F_TOL:
            problems.append(f"{p.stem}: |f {v['f']} - {truth['f']}| > {F_TOL}")
        if abs(v["onset_s"] - truth["onset_s"]) > ONSET_TOL_S:
            problems.append(f"{p.stem}: |onset {v['onset_s']} - {truth['onset_s']}| > {ONSET_TOL_S} s")
        crit = [a for a in res["alerts"] if a["severity"] == "CRITICAL"]
        if not crit or crit[0]["t_s"] != v["onset_s"] or f"motor {truth['rotor']} " not in crit[0]["text"]:
            problems.append(f"{p.stem}: onset {v['onset_s']} is not the first CRITICAL alert ({crit[:1]})")
    print("\n".join(figures))
    assert not problems, "\n".join(problems + ["figures:"] + figures)


PINNED = {"source": str, "duration_s": float, "gyro_source": str, "samples": int, "verdict": dict, "alerts": list}


def test_json_pinned_keys_and_types(batch, faulty_tlog):
    res = batch[faulty_tlog.stem]
    for k, typ in PINNED.items():
        assert isinstance(res[k], typ), (k, res[k])
    assert res["source"] == faulty_tlog.name
    assert res["gyro_source"] == "HIGHRES_IMU"
    assert set(res["verdict"]) >= {"rotor", "f", "onset_s"}
    assert isinstance(res["verdict"]["rotor"], int) and 1 <= res["verdict"]["rotor"] <= 4
    assert isinstance(res["verdict"]["f"], float) and isinstance(res["verdict"]["onset_s"], float)
    a = res["alerts"][0]
    assert isinstance(a["t_s"], float) and a["severity"] in ("CRITICAL", "WARNING", "NOTICE")
    assert a["text"].startswith("FDI: ") and len(a["text"]) <= 50
    # the added keys
    for k in ("status_counts", "skipped", "time_source", "rates_hz", "esc_overrides", "vehicle"):
        assert k in res, k
    assert res["status_counts"]["fault"] > 0
    assert res["rates_hz"]["gyro"] == pytest.approx(200.0, rel=0.02)
    assert res["samples"] == sum(res["status_counts"].values())
    assert abs(res["duration_s"] - truth_of(faulty_tlog)["duration_s"]) < 0.1


def test_single_file_json_is_an_object_and_matches_the_library(faulty_tlog, tmp_path, batch):
    out = tmp_path / "one.json"
    proc = run_cli(faulty_tlog, "--json", out)
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(out.read_text())
    assert isinstance(obj, dict)
    assert obj["verdict"] == batch[faulty_tlog.stem]["verdict"]
    # readable summary on stdout
    v = obj["verdict"]
    assert f"motor {v['rotor']} lost thrust" in proc.stdout
    assert "HIGHRES_IMU" in proc.stdout and "status steps:" in proc.stdout
    assert f"{faulty_tlog.stem}.toml beside the log" in proc.stdout
    # the importable per-file function gives the same object
    lib = analyze_file(faulty_tlog)
    assert json.loads(json.dumps(lib)) == obj


def test_explicit_vehicle_wins_over_sidecar(faulty_tlog, tmp_path):
    out = tmp_path / "v.json"
    proc = run_cli(faulty_tlog, "--vehicle", "quad-x-450", "--json", out)
    assert proc.returncode == 0, proc.stderr
    # the built-in file gives no servo channels: the log's SERVOn_FUNCTION fills them in, and it says so
    veh = json.loads(out.read_text())["vehicle"]
    spread = veh.pop("trim_spread")
    assert len(spread["motor_f_sd"]) == 4 and 0.0 < spread["prior_weight"] <= 1.0
    # no ESC telemetry in this log: every motor's speed from its command
    assert veh.pop("rotor_speed") == ["command"] * 4 and veh.pop("esc_samples") == 0
    assert veh == {
        "name": "quad-x-450", "from": "file", "frame": "quad-x", "motors": 4, "hover": "mass", "model": "given",
        "detail": "--vehicle quad-x-450; from the log: SERVO1..4_FUNCTION, ESC MOT_PWM_MIN/MAX, MOT_SPIN_MIN/MAX, "
                  "MOT_THST_EXPO, MOT_BAT_VOLT_MAX/MIN"}
    bad = run_cli(faulty_tlog, "--vehicle", "no-such-frame")
    assert_one_line_error(bad, "no-such-frame")


# ---------------------------------------------------------------- --force
def test_outputs_never_overwritten_without_force(faulty_tlog, tmp_path):
    for opt, name in (("--json", "r.json"), ("--plot", "r.png"), ("--table", "t.csv")):
        target = tmp_path / name
        target.write_text("keep me")
        proc = run_cli(faulty_tlog, opt, target)
        assert_one_line_error(proc, "exists; use --force")
        assert target.read_text() == "keep me"
    # --table's JSON half is protected too
    (tmp_path / "u.json").write_text("keep me")
    assert_one_line_error(run_cli(faulty_tlog, "--table", tmp_path / "u.csv"), "u.json exists")
    assert not (tmp_path / "u.csv").exists()
    # with --force all three are replaced
    proc = run_cli(faulty_tlog, "--json", tmp_path / "r.json", "--plot", tmp_path / "r.png",
                   "--table", tmp_path / "t.csv", "--force")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "r.json").read_text())["source"] == faulty_tlog.name
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    # the pinned columns, then the per-motor health columns (quad: motors 1-4)
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == ",".join(TABLE_COLUMNS) + "," + ",".join(f"{k}_m{i}" for i in range(1, 5) for k in ("share", "delta", "finding"))
    assert json.loads((tmp_path / "t.json").read_text())[0]["source"] == faulty_tlog.name
    assert not list(tmp_path.glob(".*.tmp"))


def test_two_outputs_on_one_path_refused(faulty_tlog, tmp_path):
    proc = run_cli(faulty_tlog, "--json", tmp_path / "x.json", "--table", tmp_path / "x.csv")
    assert_one_line_error(proc, "both be written")


# ------------------------------------------------------------------- batch
def test_jobs_2_on_a_directory_same_verdicts_and_tables(sample_dir, batch, tmp_path):
    table = tmp_path / "summary.csv"
    out = tmp_path / "all.json"
    proc = run_cli(sample_dir, "--jobs", "2", "--table", table, "--json", out)
    assert proc.returncode == 0, proc.stderr
    par = {Path(r["path"]).stem: r for r in json.loads(out.read_text())}
    assert list(par) == list(batch)  # input order kept
    for k in batch:
        assert par[k]["verdict"] == batch[k]["verdict"], k
        assert par[k]["alerts"] == batch[k]["alerts"], k
    rows = json.loads((tmp_path / "summary.json").read_text())
    csv_lines = table.read_text().splitlines()
    assert csv_lines[0].startswith(",".join(TABLE_COLUMNS) + ",share_m1,delta_m1,finding_m1")
    assert len(csv_lines) == 1 + len(batch) == 1 + len(rows)
    for row in rows:
        v = batch[Path(row["path"]).stem]["verdict"]
        assert (row["rotor"], row["f"], row["onset_s"]) == (v["rotor"], v["f"], v["onset_s"])
    assert str(len(batch)) + " logs" in proc.stdout  # the summary table


def test_glob_and_several_files_give_a_list(sample_dir, tmp_path):
    first = sample_logs(sample_dir)[0]
    prefix = first.stem[:4]
    out = tmp_path / "g.json"
    # the pattern also matches the .toml / .truth.json sidecars: only logs are taken; duplicates dropped
    proc = run_cli(str(sample_dir / (prefix + "*")), first, "--json", out)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert isinstance(res, list)
    assert sorted(r["source"] for r in res) == sorted(p.name for p in sample_logs(sample_dir)
                                                        if p.name.startswith(prefix))


def test_plot_with_several_logs_writes_one_figure_each(sample_dir, tmp_path):
    logs = [p for p in sample_logs(sample_dir) if not is_low_rate_sample(p)][:2]
    proc = run_cli(*logs, "--plot", tmp_path / "fig.png")
    assert proc.returncode == 0, proc.stderr
    for p in logs:
        assert (tmp_path / f"fig-{p.stem}.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "fig.png").exists()


# --------------------------------------------------------------- bad input
def test_missing_file(tmp_path):
    assert_one_line_error(run_cli(tmp_path / "nope.tlog"), "nope.tlog: no such file")


def test_directory_without_logs(tmp_path):
    (tmp_path / "readme.txt").write_text("no logs here")
    assert_one_line_error(run_cli(tmp_path), "holds no .tlog, .bin or .ulg logs")


def test_glob_matching_nothing(tmp_path):
    assert_one_line_error(run_cli(str(tmp_path / "*.tlog")), "no .tlog, .bin or .ulg file matches")


def test_empty_file(tmp_path):
    p = tmp_path / "empty.tlog"
    p.write_bytes(b"")
    assert_one_line_error(run_cli(p), "is empty")


def test_non_log_file(tmp_path):
    p = tmp_path / "notes.tlog"
    p.write_text("this is a text file, not MAVLink\n" * 50)
    assert_one_line_error(run_cli(p), "no MAVLink messages found")
    b = tmp_path / "fake.bin"
    b.write_bytes(b"\x00\x01" * 500)
    assert_one_line_error(run_cli(b), "not a dataflash log")


def test_one_bad_file_among_good_ones_is_a_warning_and_exit_0(faulty_tlog, tmp_path):
    out = tmp_path / "m.json"
    proc = run_cli(faulty_tlog, tmp_path / "missing.tlog", "--json", out)
    assert proc.returncode == 0, proc.stderr
    assert "mavfdi: warning: " in proc.stderr and "missing.tlog: no such file" in proc.stderr
    res = json.loads(out.read_text())
    bad = [r for r in res if r.get("error")]
    assert len(bad) == 1 and bad[0]["verdict"]["rotor"] is None and bad[0]["samples"] == 0


def test_truncated_tlog_reports_instead_of_failing(faulty_tlog, tmp_path, batch):
    data = faulty_tlog.read_bytes()
    p = tmp_path / "trunc.tlog"
    p.write_bytes(data[: len(data) // 2 + 7])  # cut mid-record, halfway through the flight
    out = tmp_path / "t.json"
    proc = run_cli(p, "--json", out)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    res = json.loads(out.read_text())
    assert res["duration_s"] == pytest.approx(batch[faulty_tlog.stem]["duration_s"] / 2, abs=1.0)
    # a few bytes in: too short to learn a baseline -> a reason, not a guess
    short = tmp_path / "short.tlog"
    short.write_bytes(data[:20000])
    out2 = tmp_path / "s.json"
    assert run_cli(short, "--json", out2).returncode == 0
    v = json.loads(out2.read_text())["verdict"]
    assert v["rotor"] is None and "never moving" in v["reason"]


def test_corrupt_records_are_skipped_counted_and_the_fault_still_found(faulty_tlog, tmp_path, batch):
    data = bytearray(faulty_tlog.read_bytes())
    rng = np.random.default_rng(7)
    for i in rng.integers(len(data) // 20, len(data), 25):
        data[i] ^= 0xA5
    p = tmp_path / "corrupt.tlog"
    p.write_bytes(bytes(data))
    out = tmp_path / "c.json"
    proc = run_cli(p, "--json", out)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert sum(res["skipped"].values()) > 0 and res["skipped"].get("bad_crc", 0) > 0
    assert "skipped:" in proc.stdout and "bad_crc" in proc.stdout
    good = batch[faulty_tlog.stem]["verdict"]
    v = res["verdict"]
    assert v["rotor"] == good["rotor"]
    assert abs(v["f"] - good["f"]) <= 0.02 and abs(v["onset_s"] - good["onset_s"]) <= 0.1


@pytest.fixture(scope="module")
def one_input_logs(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("oneinput")
    veh = load_vehicle("quad-x-450")
    sim = simulate_flight(veh, SimConfig(fault_rotor=2, fault_f=0.5, fault_onset_s=5.0, seed=3), 8.0)
    write_tlog(d / "nogyro.tlog", sim, gyro=False)
    write_tlog(d / "noservo.tlog", sim, servo=False)
    write_tlog(d / "neither.tlog", sim, gyro=False, servo=False)
    write_tlog(d / "disarmed.tlog", sim, armed=False)
    return {p.stem: p for p in d.glob("*.tlog")}


def test_log_without_gyro_says_so(one_input_logs, tmp_path):
    out = tmp_path / "g.json"
    proc = run_cli(one_input_logs["nogyro"], "--json", out)
    assert proc.returncode == 0, proc.stderr
    v = json.loads(out.read_text())["verdict"]
    assert v["rotor"] is None and v["reason"].startswith("no gyro messages") and "hint" in v
    assert "no verdict: no gyro messages" in proc.stdout


def test_log_without_servo_says_so(one_input_logs, tmp_path):
    out = tmp_path / "s.json"
    proc = run_cli(one_input_logs["noservo"], "--json", out)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert res["verdict"]["rotor"] is None and res["verdict"]["reason"].startswith("no SERVO_OUTPUT_RAW")
    assert res["alerts"] == [] and res["gyro_source"] == "HIGHRES_IMU"


def test_log_with_neither_is_a_one_line_error(one_input_logs):
    assert_one_line_error(run_cli(one_input_logs["neither"]), "nothing to analyse")


def test_never_armed_log_says_so(one_input_logs, tmp_path):
    out = tmp_path / "d.json"
    proc = run_cli(one_input_logs["disarmed"], "--json", out)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert res["verdict"]["rotor"] is None and res["verdict"]["reason"].startswith("vehicle never armed")
    assert res["alerts"] == [] and set(res["status_counts"]) <= {"disarmed", "stale"}


def test_batch_and_per_sample_detector_give_the_same_result(faulty_tlog):
    """analyze_file's compiled batch loop against the same steps fed sample by sample (the live path)."""
    fast = analyze_file(faulty_tlog)
    ref = analyze_file(faulty_tlog, fast=False)
    assert fast.pop("detector") == "batch" and ref.pop("detector") == "per-sample"
    assert fast == ref


def test_sysid_selects_or_refuses(faulty_tlog, tmp_path):
    out = tmp_path / "s.json"
    assert run_cli(faulty_tlog, "--sysid", "1", "--json", out).returncode == 0
    assert json.loads(out.read_text())["sysid"] == 1
    assert_one_line_error(run_cli(faulty_tlog, "--sysid", "9"), "no vehicle with sysid 9")


def test_bad_sidecar_vehicle_file_is_named(faulty_tlog, tmp_path):
    p = tmp_path / "flight.tlog"
    shutil.copy(faulty_tlog, p)
    (tmp_path / "flight.toml").write_text("name = 'x'\n[frame]\npreset = 'hexacopter-of-dreams'\n")
    proc = run_cli(p)
    assert_one_line_error(proc, "flight.toml")
    assert "pass --vehicle to override" in proc.stderr
    # --vehicle overrides the broken sidecar
    assert run_cli(p, "--vehicle", "quad-x-450").returncode == 0


@pytest.mark.e2e
def test_analyze_on_an_80_column_terminal_wraps_between_words_and_piped_output_does_not():
    """The report on a terminal fits its width (long vehicle and note lines wrap, indented);
    piped, each item stays on one line (for grep)."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    log = str(REPO / "logs" / "rotor2-0.5.tlog")
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 80, 0, 0))
    p = subprocess.Popen([sys.executable, "-m", "mavfdi", "analyze", log], stdout=slave, stderr=slave,
                         cwd=REPO, env={**os.environ, "COLUMNS": "80"})
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    assert p.wait(timeout=120) == 0
    lines = out.decode(errors="replace").replace("\r", "").splitlines()
    assert max(len(x) for x in lines) <= 80
    assert any(x.startswith("      ") and "MOT_" in x for x in lines)        # a wrapped, indented note
    piped = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", log], cwd=REPO, capture_output=True,
                           text=True, timeout=120)
    assert max(len(x) for x in piped.stdout.splitlines()) > 80               # one line per item
