"""Seeded fuzzing of .tlog logs through analyze.

Over 1,000 mutations of a short simulated log (4.5 s, HIGHRES_IMU 50 Hz,
SERVO_OUTPUT_RAW 25 Hz, motor 2 at 70 % from 3.2 s) plus a few of a prefix of
each log in ``logs/``: every run ends in a report or a one-line MavfdiError,
never a traceback.  ``benchmarks/fuzz.py`` runs more, over the full logs.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from mavfdi.mavlink import CRC_EXTRA, MSG_ID, read_log, rewrite_crc, tlog_records
from mavfdi.vehicle import load_vehicle
from tests.support import fuzz
from tests.support.cli import run_mavfdi

REPO = Path(__file__).resolve().parents[1]
LOGS = REPO / "logs"
VEH = load_vehicle(None)
N_RANDOM = 660            # random mutations of the short log (plus one per record boundary)
N_PER_REPO_LOG = 12       # mutations of a 1.5 s prefix of each logs/*.tlog
PREFIX_S = 1.5


@pytest.fixture(scope="session")
def short_log(tmp_path_factory) -> bytes:
    p = fuzz.sim_tlog(tmp_path_factory.mktemp("fz") / "short.tlog", VEH, 4.5, gyro_hz=50, servo_hz=25,
                      fault_rotor=2, fault_f=0.7, fault_onset_s=3.2, seed=11)
    return p.read_bytes()


@pytest.fixture(scope="session")
def long_fault_log(tmp_path_factory) -> tuple[Path, dict]:
    """8 s at 200/50 Hz, motor 2 at 50 % from 5 s, and its clean analysis."""
    p = fuzz.sim_tlog(tmp_path_factory.mktemp("fzl") / "long.tlog", VEH, 8.0, gyro_hz=200, servo_hz=50,
                      fault_rotor=2, fault_f=0.5, fault_onset_s=5.0, seed=1)
    out = fuzz.run_analyze(p, VEH)
    assert out.kind == "report"
    return p, out.result


def _prefix(data: bytes, seconds: float) -> bytes:
    """The records of a clean tlog within ``seconds`` of reception time of the first."""
    recs = tlog_records(data)
    t0 = int.from_bytes(data[:8], "big")
    end = recs[-1].end
    for r in recs:
        if int.from_bytes(data[r.start:r.start + 8], "big") - t0 > seconds * 1e6:
            end = r.start
            break
    return data[:end]


def _repo_logs() -> list[Path]:
    return sorted(LOGS.glob("*.tlog")) if LOGS.is_dir() else []


def _check(out: fuzz.Outcome, what: str) -> None:
    assert out.kind in ("report", "error"), f"{what}: {out.kind}: {out.message}"


def test_clean_short_log_finds_motor_2(short_log, tmp_path):
    p = tmp_path / "clean.tlog"
    p.write_bytes(short_log)
    out = fuzz.run_analyze(p, VEH)
    assert out.kind == "report" and out.rotor == 2
    assert abs(out.result["verdict"]["f"] - 0.7) < 0.05
    assert out.result["skipped"] == {} or sum(out.result["skipped"].values()) == 0


def test_over_1000_seeded_mutations_end_in_a_report_or_one_line_error(short_log, tmp_path):
    p = tmp_path / "m.tlog"
    kinds: Counter = Counter()
    ops: Counter = Counter()
    wrong_rotor: list = []
    n = 0
    # truncation at every record boundary (344 records -> 343 cuts)
    for k, cut in fuzz.truncations(short_log):
        p.write_bytes(cut)
        out = fuzz.run_analyze(p, VEH)
        _check(out, f"truncated after record {k}")
        kinds[out.kind] += 1
        if out.rotor not in (None, 2):
            wrong_rotor.append(("truncate", k, out.rotor))
        n += 1
    n_trunc = n
    for seed in range(N_RANDOM):
        m = fuzz.mutate(short_log, seed)
        p.write_bytes(m.data)
        out = fuzz.run_analyze(p, VEH)
        _check(out, f"seed {seed} {m.ops}")
        kinds[out.kind] += 1
        ops.update(m.ops)
        if out.rotor not in (None, 2):
            wrong_rotor.append((seed, m.ops, out.rotor))
        n += 1
    for log in _repo_logs():
        base = _prefix(log.read_bytes(), PREFIX_S)
        for seed in range(N_PER_REPO_LOG):
            m = fuzz.mutate(base, 10_000 + seed)
            p.write_bytes(m.data)
            out = fuzz.run_analyze(p, VEH)
            _check(out, f"{log.name} seed {10_000 + seed} {m.ops}")
            kinds[out.kind] += 1
            n += 1
    print(f"\nfuzz: {n} mutations ({n_trunc} truncations), outcomes {dict(kinds)}, ops {dict(ops)}")
    assert n >= 1000
    assert n_trunc == len(tlog_records(short_log)) - 1
    assert set(ops) == set(fuzz.MUTATIONS)  # every kind of mutation was exercised
    assert kinds["report"] > 0.9 * n
    assert wrong_rotor == []  # no mutation makes another motor look faulty


@pytest.mark.parametrize("n_bad,seed", [(3, 0), (10, 1), (25, 2)])
def test_a_few_corrupt_records_still_find_the_fault_and_are_counted(long_fault_log, tmp_path, n_bad, seed):
    p, clean = long_fault_log
    bad, picks = fuzz.corrupt_records(p.read_bytes(), n_bad, np.random.default_rng(seed))
    q = tmp_path / "corrupt.tlog"
    q.write_bytes(bad)
    out = fuzz.run_analyze(q, VEH)
    assert out.kind == "report"
    v = out.result["verdict"]
    assert v["rotor"] == 2 and abs(v["f"] - 0.5) < 0.05
    assert abs(v["f"] - clean["verdict"]["f"]) < 0.02
    assert out.result["skipped"]["bad_crc"] == n_bad  # each corrupt packet counted once
    assert len(picks) == n_bad


def test_garbage_and_lying_lengths_still_find_the_fault(long_fault_log, tmp_path):
    """A few records broken by framing damage, not just a bad CRC."""
    p, _ = long_fault_log
    data = p.read_bytes()
    rng = np.random.default_rng(5)
    data = fuzz.insert_garbage(data, rng)
    data = fuzz.lying_length(data, rng)
    data, _ = fuzz.corrupt_records(data, 4, rng)
    q = tmp_path / "framing.tlog"
    q.write_bytes(data)
    out = fuzz.run_analyze(q, VEH)
    assert out.kind == "report"
    assert out.result["verdict"]["rotor"] == 2 and abs(out.result["verdict"]["f"] - 0.5) < 0.05
    sk = out.result["skipped"]
    assert sk.get("bad_crc", 0) >= 4 and sum(sk.values()) > 4


def test_cli_batch_over_mutants_and_corrupt_log(long_fault_log, short_log, tmp_path):
    """The real command on 12 mutants plus the corrupt fault log: one JSON entry each, no traceback."""
    p, _ = long_fault_log
    files = []
    bad, _ = fuzz.corrupt_records(p.read_bytes(), 7, np.random.default_rng(9))
    (tmp_path / "corrupt.tlog").write_bytes(bad)
    files.append(tmp_path / "corrupt.tlog")
    for seed in range(12):
        f = tmp_path / f"mut{seed:02d}.tlog"
        f.write_bytes(fuzz.mutate(short_log, 5000 + seed).data)
        files.append(f)
    (tmp_path / "noise.tlog").write_bytes(np.random.default_rng(0).bytes(3000))
    files.append(tmp_path / "noise.tlog")
    out = tmp_path / "out.json"
    r = run_mavfdi("analyze", *files, "--json", out, cwd=tmp_path)
    assert "Traceback" not in r.stderr + r.stdout
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert [Path(x["path"]).name for x in res] == [f.name for f in files]
    first = res[0]
    assert first["verdict"]["rotor"] == 2 and first["skipped"]["bad_crc"] == 7
    assert res[-1].get("error") and "\n" not in res[-1]["error"]
    for x in res:
        assert x.get("error") or x["verdict"]["status"] in ("fault", "healthy", "ambiguous", "unusable")


def test_cli_one_unusable_file_is_one_line_error(tmp_path):
    f = tmp_path / "cut.tlog"
    f.write_bytes(b"\x00" * 7)
    r = run_mavfdi("analyze", f, cwd=tmp_path)
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("mavfdi: error:") and "Traceback" not in r.stderr


@pytest.mark.parametrize("fast", [True, False])
def test_huge_time_usec_is_one_bad_record_not_an_unreadable_log(long_fault_log, tmp_path, fast):
    """A valid-CRC HIGHRES_IMU with time_usec >= 2**63 (uint64 on the wire) is one bad
    record, not an unreadable log.  The fast reader is used unless a log has damage
    only pymavlink's reader defines (then analyze falls back to it), so both must cope."""
    p, _ = long_fault_log
    data = bytearray(p.read_bytes())
    imu = MSG_ID["HIGHRES_IMU"]
    recs = [r for r in tlog_records(bytes(data)) if r.msgid == imu]
    r = recs[len(recs) // 3]
    data[r.payload_start:r.payload_start + 8] = (2**63 + 12345).to_bytes(8, "little")
    rewrite_crc(data, r.packet_start, CRC_EXTRA[imu])
    q = tmp_path / "huge.tlog"
    q.write_bytes(bytes(data))
    d = read_log(q, VEH, fast=fast)
    assert len(d.arrays.gyro_t) >= len(recs) - 2
