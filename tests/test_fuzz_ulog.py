"""Seeded fuzzing of PX4 ULog (.ulg) files through analyze.

Over 1,000 damaged copies of a short simulated ULog (4.5 s, gyro 50 Hz, outputs 25 Hz,
motor 2 at 70 % from 3.2 s): cut at message boundaries and mid-message, bits flipped,
garbage inserted, messages repeated, dropped, reordered or given a lying size or type.
Every run ends in a report or a one-line error that is not an internal exception, never
a hang (pyulog alone loops forever on some of them) and never another motor named.
"""

from __future__ import annotations

from collections import Counter

import pytest

from mavfdi.sim.plant import SimConfig
from mavfdi.sim.ulog import write_simulated_ulog
from mavfdi.vehicle import load_vehicle
from tests.support import fuzz, fuzz_ulog
from tests.support.cli import run_mavfdi

VEH = load_vehicle(None)
N_RANDOM = 760
CUT_EVERY = 3          # truncation at every third message boundary (850 messages)


@pytest.fixture(scope="module")
def short_ulog(tmp_path_factory) -> bytes:
    p = tmp_path_factory.mktemp("fzu") / "short.ulg"
    write_simulated_ulog(p, VEH, SimConfig(fault_rotor=2, fault_f=0.7, fault_onset_s=3.2, seed=11), 4.5, 50.0, 25.0,
                         vehicle_file=False)
    return p.read_bytes()


def test_clean_short_ulog_finds_motor_2(short_ulog, tmp_path):
    p = tmp_path / "clean.ulg"
    p.write_bytes(short_ulog)
    out = fuzz.run_analyze(p, VEH)
    assert out.kind == "report" and out.rotor == 2
    assert abs(out.result["verdict"]["f"] - 0.7) < 0.05 and out.result["skipped"] == {}


def test_over_1000_damaged_ulogs_end_in_a_report_or_one_line_error(short_ulog, tmp_path):
    p = tmp_path / "m.ulg"
    kinds: Counter = Counter()
    ops: Counter = Counter()
    bad: list = []
    n = 0
    for k, cut in fuzz_ulog.truncations(short_ulog, CUT_EVERY):
        p.write_bytes(cut)
        out = fuzz.run_analyze(p, VEH)
        kinds[out.kind] += 1
        if out.kind not in ("report", "error") or out.masked or out.rotor not in (None, 2):
            bad.append(("cut", k, out.kind, out.message, out.rotor))
        n += 1
    n_cut = n
    for seed in range(N_RANDOM):
        m = fuzz_ulog.mutate(short_ulog, seed)
        p.write_bytes(m.data)
        out = fuzz.run_analyze(p, VEH)
        kinds[out.kind] += 1
        ops.update(m.ops)
        if out.kind not in ("report", "error") or out.masked or out.rotor not in (None, 2):
            bad.append((seed, m.ops, out.kind, out.message, out.rotor))
        n += 1
    print(f"\nulog fuzz: {n} files ({n_cut} cuts), outcomes {dict(kinds)}, ops {dict(ops)}")
    assert n >= 1000 and n_cut > 250
    assert set(ops) == set(fuzz_ulog.MUTATIONS)
    assert bad == []
    assert kinds["report"] > 0.75 * n


def test_damage_in_the_middle_is_skipped_counted_and_the_fault_still_found(short_ulog, tmp_path):
    msgs = fuzz_ulog.messages(short_ulog)
    mid = msgs[len(msgs) // 2][0]
    data = short_ulog[:mid] + bytes(range(7, 250, 3)) + short_ulog[mid:]
    p = tmp_path / "garbled.ulg"
    p.write_bytes(data)
    out = fuzz.run_analyze(p, VEH)
    assert out.kind == "report" and out.rotor == 2
    assert out.result["skipped"]["ulog_damaged_bytes"] == len(range(7, 250, 3))
    assert any("damaged in 1 place" in n for n in out.result["notes"])


def test_cli_on_a_cut_definitions_section_is_quick_and_clear(short_ulog, tmp_path):
    """A file cut inside its definitions (an ended-too-soon write): pyulog alone never returns."""
    msgs = fuzz_ulog.messages(short_ulog)
    first_data = next(s for s, _e, t in msgs if t == ord("A"))
    p = tmp_path / "cut.ulg"
    p.write_bytes(short_ulog[:first_data - 5])
    r = run_mavfdi("analyze", str(p))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "no vehicle_angular_velocity" in r.stderr
