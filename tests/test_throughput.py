"""``mavfdi bench throughput`` (mavfdi.throughput): runs from the package alone, on a short log."""

import json

from typer.testing import CliRunner

from mavfdi.cli import _register, app


def test_bench_throughput_times_pymavlink_and_analyze_on_a_cached_log(tmp_path):
    _register()
    js = tmp_path / "t.json"
    args = ["bench", "throughput", "--minutes", "0.1", "--repeats", "1", "--cache-dir", str(tmp_path / "c"),
            "--json", str(js)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    out = json.loads(js.read_text())
    one, rb = out["logs"]["0.1min"], out["logs"]["0.1min-reboot"]
    assert one["path"] == str(tmp_path / "c" / "throughput-0.1min.tlog")
    assert one["gyro_steps"] > 1000                            # 6 s at 200 Hz
    assert one["messages_read"] > one["gyro_steps"]
    assert rb["clock_resets"] == 1 and one["clock_resets"] == 0
    for x in (one, rb):
        assert x["pymavlink_read_s"] > 0 and x["analyze_process_s"] > 0 and x["ratio_process"] > 0
        assert len(x["runs_s"]["pymavlink_read_s"]) == 1
    assert out["detector_step"]["batch_steps_per_s"] > out["detector_step"]["per_sample_steps_per_s"] > 0
    assert "mavfdi analyze (process)" in r.output
    again = CliRunner().invoke(app, args + ["--force"])        # the logs are built once and reused
    assert again.exit_code == 0
    assert sorted(p.name for p in (tmp_path / "c").glob("*.tlog")) == ["throughput-0.1min-reboot.tlog",
                                                                       "throughput-0.1min.tlog"]


def test_bench_throughput_rejects_bad_arguments():
    _register()
    r = CliRunner().invoke(app, ["bench", "throughput", "--minutes", "0"])
    assert r.exit_code != 0
