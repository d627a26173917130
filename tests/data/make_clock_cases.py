"""Write the clock cases in tests/data/clock/: small logs with reboots and clock trouble, and what
``read_log`` makes of them (``*.expected.json``).

    python tests/data/make_clock_cases.py            # rewrite logs and expected outputs
    python tests/data/make_clock_cases.py --check    # exit 1 if the outputs differ from the files

The expected outputs in the repository were computed by the per-record
assembler (every record through the live clock, one at a time) before the
array assembler replaced it; ``tests/test_mavlink_clock.py`` checks that
``read_log`` still gives exactly them.  Rewrite them only for a deliberate
change of the clock's rules.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.support.flights import (MavEncoder, TlogWriter, flight, gyro_packet, servo_packet,  # noqa: E402
                                   write_bin)

HERE = Path(__file__).resolve().parent / "clock"


def _shuffled(recs: list, seed: int) -> list:
    """Duplicated and swapped records, a gyro sample 30 s ahead of its clock (then the clock
    goes back: a reset) and servo samples 5 s ahead of the gyro clock (dropped)."""
    rng = np.random.default_rng(seed)
    recs = list(recs)
    enc = MavEncoder(1, 1)
    for _ in range(8):  # duplicates, a little later
        i = int(rng.integers(1, len(recs) - 5))
        recs.insert(i + int(rng.integers(1, 4)), recs[i])
    for _ in range(8):  # neighbours swapped (out of order)
        i = int(rng.integers(1, len(recs) - 2))
        recs[i], recs[i + 1] = recs[i + 1], recs[i]
    i = len(recs) // 4
    recs.insert(i, (recs[i][0], gyro_packet(enc, "HIGHRES_IMU", int(130e6), 130_000, (1.0, 1.0, 1.0))))
    for j in range(3):
        i = len(recs) * 2 // 3 + 10 * j
        recs.insert(i, (recs[i][0], servo_packet(enc, int((100.0 + 2.7 + 5.0 + j * 0.01) * 1e6))))
    return recs


def _write_cases(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def tlog(name, recs):
        p = out / f"{name}.tlog"
        # records keep their list order (write_tlog sorts by time, which would undo a shuffle)
        with TlogWriter(p) as w:
            for t, pkt in recs:
                w.write(t, pkt)
        paths.append(p)

    kw = dict(gyro_hz=50, servo_hz=25, boot0_s=100.0)
    tlog("reboot-gyro-first", flight(4.0, reboot_at_s=2.0, **kw))
    tlog("reboot-servo-first", flight(4.0, reboot_at_s=2.0002, **kw))
    tlog("wrap-then-reboot", flight(4.0, gyro_hz=50, servo_hz=25, boot0_s=(1 << 32) / 1e6 - 1.0,
                                    reboot_at_s=2.5))
    servo_only = [(t, b) for t, b in flight(8.0, reboot_at_s=4.0, **kw) if b[7] != 105]
    tlog("servo-only-reboot", servo_only)
    tlog("shuffled-reboot", _shuffled(sorted(flight(4.0, reboot_at_s=3.0, **kw)), seed=7))
    # dataflash: RCOU before the first IMU (the servo starts the clock), TimeUS back at 2 s
    gt = np.arange(1, 201) / 50.0
    st = np.arange(1, 101) / 25.0 - 0.03
    g = np.tile([0.1, -0.2, 0.3], (len(gt), 1))
    s = np.tile([1500, 1510, 1520, 1530], (len(st), 1))
    p = write_bin(out / "dataflash-reboot.bin", gt, g, st, s, {"MOT_SPIN_MIN": 0.1},
                  boot_us=lambda t: int(round(((t + 50.0) if t < 2.0 else (t - 2.0 + 1.0)) * 1e6)))
    paths.append(p)
    return paths


def expected(path: Path) -> dict:
    """What read_log gives on ``path`` (both tlog decoders must agree)."""
    from mavfdi.samples import ArmedSample, ClockReset, ParamSample
    from mavfdi.vehicle import load_vehicle

    try:
        from mavfdi.mavlink import read_log
    except ImportError:  # before the mavlink package existed (when these files were first written)
        from mavfdi.mavlink_io import read_log
    veh = load_vehicle(None)
    runs = [read_log(path, veh, fast=False)] + ([read_log(path, veh, fast=True)] if path.suffix == ".tlog" else [])
    outs = []
    for d in runs:
        a = d.arrays
        ev = []
        for e in a.events:
            if isinstance(e, ClockReset):
                ev.append(["reset", e.t_s, e.reason])
            elif isinstance(e, ArmedSample):
                ev.append(["armed", e.t_s, e.armed])
            elif isinstance(e, ParamSample):
                ev.append(["param", e.t_s, e.name, e.value])
        outs.append({"gyro_t": a.gyro_t.tolist(), "gyro": a.gyro.tolist(), "servo_t": a.servo_t.tolist(),
                     "servo": a.servo.tolist(), "events": ev, "skipped": d.skipped,
                     "gyro_source": d.gyro_source})
    for o in outs[1:]:
        assert o == outs[0], f"{path.name}: the fast and the pymavlink decoders disagree"
    return outs[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the files instead of writing")
    a = ap.parse_args(argv)
    if a.check:
        bad = []
        for p in sorted(HERE.glob("*.tlog")) + sorted(HERE.glob("*.bin")):
            want = json.loads((HERE / f"{p.stem}.expected.json").read_text())
            if expected(p) != want:
                bad.append(p.name)
        print("differ: " + ", ".join(bad) if bad else "all clock cases as expected")
        return 1 if bad else 0
    for p in _write_cases(HERE):
        (HERE / f"{p.stem}.expected.json").write_text(json.dumps(expected(p), indent=None) + "\n")
        print(f"wrote {p.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
