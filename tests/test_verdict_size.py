"""One verdict, one size: the verdict's f is the size the CRITICAL alerts gave for its
motor (never null beside alerts that gave one), the batch table says what the single
analysis says, and the JSON's floats carry the digits they mean.

Real simulated .tlog files through the real CLI (as tests/test_analyze.py does), plus
the sizing rule on hand-made alerts for the cases a flight cannot be steered into.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from mavfdi.alerts import Alert, fault_text
from mavfdi.analysis import F_LAST_ALERT, F_WINDOW_MEAN, fault_size, verdict_line
from mavfdi.sim import SimConfig
from mavfdi.sim.emitter import EmitterConfig, write_simulated_log
from mavfdi.vehicle import load_vehicle

from .test_analyze import run_cli

TEXT_F = re.compile(r"\(f=(\d\.\d\d)\)")


def crit(t, rotor, f, text=None, pwm=None):
    if text is None:
        text = fault_text(rotor, f)
    return Alert(t, "CRITICAL", text, "fault", rotor, f, pwm)


# ------------------------------------------------------------ the rule itself
def test_the_last_sized_alert_gives_the_size_and_the_window_mean_only_its_third_decimal():
    alerts = [crit(10.0, 4, None), crit(10.1, 4, 0.884), crit(10.3, 4, 0.793), crit(10.5, 4, 0.816),
              Alert(11.0, "WARNING", "FDI: suspect motor 4 (f=0.70)", "suspect", 4, 0.70),   # not a fault alert
              crit(12.0, 2, 0.5)]                                                             # another motor
    # the 2 s mean reads as the last alert did (0.82): it is the verdict, with its third decimal
    assert fault_size(0.817, alerts, 4) == (0.817, F_WINDOW_MEAN, 10.5)
    # it reads otherwise (0.81): the verdict is what the pilot was told
    assert fault_size(0.806, alerts, 4) == (0.816, F_LAST_ALERT, 10.5)
    # a mean that says "no loss" (>= 1 - min_loss) no longer hides the alerts' size
    assert fault_size(0.93, alerts, 4) == (0.816, F_LAST_ALERT, 10.5)
    assert fault_size(None, alerts, 4) == (0.816, F_LAST_ALERT, 10.5)
    assert fault_size(float("nan"), alerts, 4) == (0.816, F_LAST_ALERT, 10.5)


def test_no_size_only_when_no_alert_for_the_motor_carried_one():
    stuck = crit(8.4, 2, None, "FDI: motor 2 output stuck at 1000 us", pwm=1000.0)
    assert fault_size(0.62, [stuck], 2) == (None, None, None)
    assert fault_size(0.95, [crit(9.3, 4, None)], 4) == (None, None, None)       # "losing thrust" only
    assert fault_size(0.7, [crit(9.3, 1, 0.7)], 4) == (None, None, None)         # alerts for another motor
    # a command fault, later sized as a thrust loss: the size is the thrust alert's
    assert fault_size(None, [stuck, crit(12.0, 2, 0.41)], 2) == (0.41, F_LAST_ALERT, 12.0)


@pytest.mark.parametrize("f_alert", [0.71501, 0.7145, 0.71499, 0.855, 0.9049, 0.8996])
def test_the_size_prints_as_the_alert_text_did(f_alert):
    """Three decimals, except where rounding to three would print otherwise at two."""
    a = crit(10.0, 3, f_alert)
    told = TEXT_F.search(a.text).group(1)
    f, src, _ = fault_size(None, [a], 3)
    assert src == F_LAST_ALERT and f"{f:.2f}" == told and abs(f - f_alert) <= 0.005
    assert f == round(f, 3)
    line = verdict_line({"verdict": {"rotor": 3, "f": f, "onset_s": 10.0, "status": "fault"}})
    assert f"f = {told} ({round(100 * float(told))} % thrust left)" in line


def test_a_command_fault_verdict_later_sized_says_both():
    v = {"rotor": 2, "f": 0.41, "onset_s": 8.4, "status": "fault", "cause": "output stuck at 1000 us"}
    assert verdict_line({"verdict": v}) == "motor 2 output stuck at 1000 us from 8.40 s, then thrust f = 0.41 " \
                                          "(41 % thrust left)"
    assert verdict_line({"verdict": dict(v, f=None)}) == "motor 2 output stuck at 1000 us from 8.40 s"


# ------------------------------------------------------- real logs, real CLI
#: name -> (SimConfig kwargs, vehicle file beside the log).  A ramp: the alerts stop
#: refining (5 s apart, 0.05 apart) while f-hat still falls, so its end-of-fault mean
#: reads otherwise than the last alert; a 10 % loss in aggressive flight with no vehicle
#: file: f-hat ends near 1 - min_loss, where the verdict used to say null.
SIZED_LOGS = {
    "ramp-0.75": (dict(fault_rotor=3, fault_f=0.75, fault_onset_s=6.0, fault_ramp_s=4.0, seed=529), True),
    "step-0.8": (dict(fault_rotor=4, fault_f=0.8, fault_onset_s=8.0, seed=507), True),
    "step-0.72": (dict(fault_rotor=4, fault_f=0.72, fault_onset_s=8.0, manoeuvre="moderate", seed=503), True),
    "edge-0.8": (dict(fault_rotor=4, fault_f=0.8, fault_onset_s=8.0, manoeuvre="aggressive", seed=524), False),
    "stuck": (dict(fault_rotor=2, fault_onset_s=8.0, fault_kind="output_stuck", seed=525), True),
}


@pytest.fixture(scope="module")
def sized(tmp_path_factory) -> dict:
    """The SIZED_LOGS through one CLI run: {name: result}."""
    d = tmp_path_factory.mktemp("sized")
    veh = load_vehicle("quad-x-450")
    for name, (kw, vfile) in SIZED_LOGS.items():
        write_simulated_log(d / f"{name}.tlog", veh, SimConfig(**kw),
                            EmitterConfig(seed=kw["seed"], send_params_at_start=True), 18.0, vehicle_file=vfile)
    out = d / "all.json"
    proc = run_cli(d, "--json", out)
    assert proc.returncode == 0, proc.stderr
    return {Path(r["path"]).stem: r for r in json.loads(out.read_text())}


def test_the_verdict_gives_the_size_of_the_last_critical_alert_for_its_motor(sized):
    problems = []
    for name, res in sized.items():
        v = res["verdict"]
        assert v["status"] == "fault" and v["rotor"] == SIZED_LOGS[name][0]["fault_rotor"], (name, v)
        mine = [a for a in res["alerts"] if a["severity"] == "CRITICAL" and a["rotor"] == v["rotor"]]
        told = [a for a in mine if a["f"] is not None]
        if not told:
            if v["f"] is not None or v["f_source"] is not None:
                problems.append(f"{name}: no alert gave a size, verdict f {v['f']} ({v['f_source']})")
            continue
        last = told[-1]
        shown = TEXT_F.search(last["text"]).group(1)
        if v["f"] is None or f"{v['f']:.2f}" != shown:
            problems.append(f"{name}: verdict f {v['f']}, last alert {last['text']!r} at {last['t_s']} s")
            continue
        if v["f_alert_t_s"] != last["t_s"]:
            problems.append(f"{name}: f_alert_t_s {v['f_alert_t_s']} is not the last sized alert's {last['t_s']}")
        if v["f_source"] == F_LAST_ALERT and abs(v["f"] - last["f"]) > 0.0051:
            problems.append(f"{name}: f {v['f']} from the last alert, whose f is {last['f']}")
        if v["f_source"] == F_WINDOW_MEAN and v["f"] != v["f_window_mean"]:
            problems.append(f"{name}: f {v['f']} from the window mean {v['f_window_mean']}")
        if f"f = {shown} (" not in verdict_line(res):
            problems.append(f"{name}: verdict line {verdict_line(res)!r} does not say f = {shown}")
    assert not problems, "\n".join(problems)


def test_the_logs_exercise_a_window_mean_that_reads_otherwise_than_the_alerts(sized):
    """Without such a log the test above could not fail on the old rule (f = the 2 s mean)."""
    differ = [n for n, r in sized.items() if r["verdict"]["f_source"] == F_LAST_ALERT
              and f"{r['verdict']['f_window_mean']:.2f}" != f"{r['verdict']['f']:.2f}"]
    assert "ramp-0.75" in differ, {n: r["verdict"] for n, r in sized.items()}


def test_a_command_fault_keeps_its_cause_and_no_size(sized):
    v = sized["stuck"]["verdict"]
    assert v["cause"].startswith("output ") and v["f"] is None and v["f_source"] is None, v
    assert verdict_line(sized["stuck"]).startswith(f"motor 2 {v['cause']} from ")


def test_a_single_log_prints_the_size_its_alerts_gave(sized, tmp_path):
    res = sized["ramp-0.75"]
    proc = run_cli(res["path"], "--json", tmp_path / "one.json")
    assert proc.returncode == 0, proc.stderr
    one = json.loads((tmp_path / "one.json").read_text())
    assert one["verdict"] == res["verdict"]
    shown = TEXT_F.search([a for a in one["alerts"] if a["f"] is not None][-1]["text"]).group(1)
    assert f"  verdict: motor 3 lost thrust: f = {shown} " in proc.stdout, proc.stdout


# ------------------------------------------------------------ the batch table
@pytest.fixture(scope="module")
def table_run(tmp_path_factory) -> dict:
    """A log with a motor weak from take-off (the verdict cannot see it, the start trim
    does), a thrust loss in flight and a healthy flight, through one CLI run with
    --table and --json; and the weak one through a single-file run."""
    d = tmp_path_factory.mktemp("table")
    veh = load_vehicle("quad-x-450")
    flights = {"weak-start": (dict(fault_rotor=3, fault_f=0.5, fault_onset_s=0.0, seed=4, manoeuvre="moderate"), 12.0),
               "loss": (dict(fault_rotor=1, fault_f=0.6, fault_onset_s=6.0, seed=21), 12.0),
               "healthy": (dict(seed=22), 12.0)}
    (d / "logs").mkdir()
    for name, (kw, dur) in flights.items():
        write_simulated_log(d / "logs" / f"{name}.tlog", veh, SimConfig(**kw), duration_s=dur, vehicle_file=False)
    out = d / "out"
    out.mkdir()
    proc = run_cli(d / "logs", "--table", out / "t.csv", "--json", out / "all.json")
    assert proc.returncode == 0, proc.stderr
    single = run_cli(d / "logs" / "weak-start.tlog")
    assert single.returncode == 0, single.stderr
    results = {Path(r["path"]).stem: r for r in json.loads((out / "all.json").read_text())}
    return {"results": results, "stdout": proc.stdout, "single": single.stdout,
            "rows": {Path(r["path"]).stem: r for r in json.loads((out / "t.json").read_text())},
            "csv": {Path(r["path"]).stem: r for r in csv.DictReader((out / "t.csv").open())}}


def test_the_table_row_says_what_the_single_analysis_says(table_run):
    res, rows, csv_rows = table_run["results"], table_run["rows"], table_run["csv"]
    weak = res["weak-start"]
    assert weak["verdict"]["status"] == "healthy" and weak["start_trim"]["motor"] == 3, weak["verdict"]
    line = verdict_line(weak)
    assert "motor 3 looks weak from the start" in line
    assert f"  verdict: {line}\n" in table_run["single"]
    row = rows["weak-start"]
    assert row["verdict"] == "weak from start" and row["verdict"] != "healthy"
    assert (row["start_trim_motor"], row["start_trim_f"]) == (3, weak["start_trim"]["f"])
    assert row["finding"] == line
    assert (row["rotor"], row["f"], row["onset_s"]) == (None, None, None)    # still no fault verdict
    c = csv_rows["weak-start"]
    assert (c["verdict"], c["start_trim_motor"], c["finding"]) == ("weak from start", "3", line)
    # the console table says it too
    cells = " ".join(ln.split("│")[2].strip() for ln in table_run["stdout"].splitlines() if ln.startswith("│"))
    assert f"weak from start: motor 3 (trim f = {weak['start_trim']['f']:.2f})" in cells, table_run["stdout"]
    for name, r in res.items():
        row = rows[name]
        assert row["finding"] == verdict_line(r), name
        assert (row["rotor"], row["f"], row["onset_s"], row["f_source"]) == \
            (r["verdict"]["rotor"], r["verdict"]["f"], r["verdict"]["onset_s"], r["verdict"].get("f_source")), name
    assert rows["loss"]["verdict"] == "fault" and rows["loss"]["rotor"] == 1 and rows["loss"]["f_source"]
    assert rows["healthy"]["verdict"] == "healthy" and rows["healthy"]["start_trim_motor"] is None
    assert rows["healthy"]["finding"] == "healthy: no thrust loss found"


# ------------------------------------------------------------- JSON floats
LONG_DECIMALS = re.compile(r"\d\.\d{7,}")


def floats_in(obj, path=""):
    if isinstance(obj, float):
        yield path, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from floats_in(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from floats_in(v, f"{path}[{i}]")


def meant(x: float) -> bool:
    """A float carrying the digits it means: to the ms / third decimal (times, f, volts),
    or to 6 significant digits (a parameter)."""
    return x == round(x, 3) or x == float(f"{x:.6g}")


@pytest.fixture(scope="module")
def float_logs(tmp_path_factory) -> Path:
    """Logs whose parameters are float32 (MOT_SPIN_MIN 0.15 reads 0.15000000596046448):
    a tlog with a battery-compensated vehicle and a dataflash .bin, no vehicle files."""
    from mavfdi.sim.binlog import write_simulated_bin

    from .support.battery import comp_vehicle
    d = tmp_path_factory.mktemp("floats")
    write_simulated_log(d / "batt.tlog", comp_vehicle(),
                        SimConfig(fault_rotor=1, fault_f=0.7, fault_onset_s=6.0, seed=8, battery_v_start=16.5,
                                  battery_v_end=15.0, battery_duration_s=20.0), duration_s=12.0, vehicle_file=False)
    write_simulated_bin(d / "flight.bin", load_vehicle("quad-x-450"),
                        SimConfig(fault_rotor=3, fault_f=0.7, fault_onset_s=6.0, seed=7), 12.0, vehicle_file=False)
    return d


def test_json_floats_carry_the_digits_they_mean(float_logs, sized, tmp_path):
    out, table = tmp_path / "all.json", tmp_path / "t.csv"
    proc = run_cli(float_logs, "--json", out, "--table", table)
    assert proc.returncode == 0, proc.stderr
    results = json.loads(out.read_text())
    assert len(results) == 2
    for r in results:
        e = r["esc_overrides"]
        assert (e["spin_min"], e["spin_max"], e["thrust_expo"]) == (0.15, 0.95, 0.65), (r["source"], e)
    batt = next(r for r in results if r["source"] == "batt.tlog")["vehicle"]["battery_compensation"]
    assert (batt["volt_max"], batt["volt_min"]) == (16.8, 13.2), batt
    docs = {"results": results, "table": json.loads(table.with_suffix(".json").read_text()),
            "sized": list(sized.values())}
    bad = [(name, p, x) for name, doc in docs.items() for p, x in floats_in(doc) if not meant(x)]
    assert not bad, bad[:20]
    for text in (out.read_text(), table.read_text(), table.with_suffix(".json").read_text()):
        assert not LONG_DECIMALS.search(text), LONG_DECIMALS.findall(text)[:10]
