"""The clock cases of tests/data/clock/: small logs with reboots and clock trouble.

:func:`write_cases` builds them (seeded, byte for byte the same each time);
:func:`summary` is what ``read_log`` makes of one, as JSON-ready values.
``tests/data/make_clock_cases.py`` writes both; ``tests/test_mavlink_clock.py``
checks ``read_log`` against the stored summaries.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mavfdi.mavlink import MavEncoder, TlogWriter, read_log
from mavfdi.samples import ArmedSample, ClockReset, ParamSample
from mavfdi.vehicle import load_vehicle
from tests.support.flights import flight, gyro_packet, servo_packet, write_bin

DIR = Path(__file__).resolve().parents[1] / "data" / "clock"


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


def _tlog(path: Path, recs: list) -> Path:
    # records keep their list order (write_tlog sorts by time, which would undo a shuffle)
    with TlogWriter(path) as w:
        for t, pkt in recs:
            w.write(t, pkt)
    return path


def write_cases(out: Path = DIR) -> list[Path]:
    """Write every case into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    kw = dict(gyro_hz=50, servo_hz=25, boot0_s=100.0)
    paths = [
        _tlog(out / "reboot-gyro-first.tlog", flight(4.0, reboot_at_s=2.0, **kw)),
        _tlog(out / "reboot-servo-first.tlog", flight(4.0, reboot_at_s=2.0002, **kw)),
        _tlog(out / "wrap-then-reboot.tlog", flight(4.0, gyro_hz=50, servo_hz=25, boot0_s=(1 << 32) / 1e6 - 1.0,
                                                    reboot_at_s=2.5)),
        _tlog(out / "servo-only-reboot.tlog", [(t, b) for t, b in flight(8.0, reboot_at_s=4.0, **kw) if b[7] != 105]),
        _tlog(out / "shuffled-reboot.tlog", _shuffled(sorted(flight(4.0, reboot_at_s=3.0, **kw)), seed=7)),
    ]
    # dataflash: RCOU before the first IMU (the servo starts the clock), TimeUS back at 2 s
    gt = np.arange(1, 201) / 50.0
    st = np.arange(1, 101) / 25.0 - 0.03
    g = np.tile([0.1, -0.2, 0.3], (len(gt), 1))
    s = np.tile([1500, 1510, 1520, 1530], (len(st), 1))
    paths.append(write_bin(out / "dataflash-reboot.bin", gt, g, st, s, {"MOT_SPIN_MIN": 0.1},
                           boot_us=lambda t: int(round(((t + 50.0) if t < 2.0 else (t - 2.0 + 1.0)) * 1e6))))
    return paths


def cases(where: Path = DIR) -> list[Path]:
    return sorted(where.glob("*.tlog")) + sorted(where.glob("*.bin"))


def summary(path: Path) -> dict:
    """What read_log gives on ``path``; both tlog decoders must agree."""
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
        if o != outs[0]:
            raise AssertionError(f"{path.name}: the fast and the pymavlink decoders disagree")
    return outs[0]
