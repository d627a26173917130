"""``mavfdi bench throughput`` (mavfdi.throughput): runs from the package alone, on a short log."""

import json

from typer.testing import CliRunner

from mavfdi.cli import _register, app


def test_bench_throughput_times_pymavlink_and_analyze_on_a_cached_log(tmp_path):
    _register()
    args = ["bench", "throughput", "--minutes", "0.05", "--repeats", "1", "--cache-dir", str(tmp_path)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["log"]["path"] == str(tmp_path / "throughput-0.05min.tlog")
    assert out["log"]["gyro_steps"] > 500                     # 3 s at 200 Hz
    assert out["log"]["messages_read"] > out["log"]["gyro_steps"]
    assert out["pymavlink_read_s"] > 0 and out["ratio_analyze_file"] > 0 and out["ratio_with_fastpath"] > 0
    assert out["target_ratio"] == 0.1 and len(out["runs_s"]["pymavlink"]) == 1
    assert out["detector_step"]["fastpath_steps_per_s"] > 0
    again = CliRunner().invoke(app, args)                     # the log is built once and reused
    assert again.exit_code == 0 and list(tmp_path.glob("*.tlog")) == [tmp_path / "throughput-0.05min.tlog"]


def test_bench_throughput_rejects_bad_arguments():
    _register()
    r = CliRunner().invoke(app, ["bench", "throughput", "--minutes", "0"])
    assert r.exit_code != 0
