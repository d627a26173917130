"""A log's wanted records as columns: what the tlog and dataflash decoders hand to :func:`read_log`."""

from __future__ import annotations

from collections import Counter

import numpy as np

from .stream import GYRO_PRIORITY


class Decoded:
    """Wanted records of a log, as tables of equal-length columns (the same from every decoder).

    ``gyro[source]`` / ``servo`` / ``heartbeat`` / ``param`` / ``text`` / ``battery``: every table has
    ``ofs`` (record order), ``hdr`` (reception time, s), ``sysid``, ``compid``
    and its own columns (:data:`GYRO_COLS`, ...).  ``text`` holds only the
    "Frame: ..." texts (STATUSTEXT / MSG); ``battery`` the battery voltage in V
    (SYS_STATUS, dataflash BAT / CURR; NaN = unknown); ``esc`` the ESC rpm (mechanical):
    ``first`` the 0-based output channel of ``rpm``'s first column, ``rpm`` (N, 4) (NaN
    where a record has fewer ESCs: a dataflash ESC record has one).
    """

    def __init__(self) -> None:
        self.gyro: dict[str, dict] = {}
        self.servo: dict | None = None
        self.heartbeat: dict | None = None
        self.param: dict | None = None
        self.text: dict | None = None
        self.battery: dict | None = None
        self.esc: dict | None = None
        self.counts: dict[str, int] = {}
        self.skipped: Counter = Counter()
        self.t0: float | None = None
        self.servo_wraps = True
        self.time_source = ""
        self.notes: list[str] = []
        self.gyro_priority: tuple[str, ...] = GYRO_PRIORITY
        self.single_key: tuple[int, int] | None = None  # dataflash: one vehicle
        self.t0_unix: float | None = None


def to_table(rows: list, names: tuple, dtypes: tuple) -> dict:
    """Rows of tuples -> dict of columns (``object`` columns stay lists)."""
    if not rows:
        return {n: np.zeros((0,) + ({"pwm": (16,), "rpm": (4,)}.get(n, ())), dtype=d) for n, d in zip(names, dtypes)}
    cols = list(zip(*rows))
    out = {}
    for n, d, c in zip(names, dtypes, cols):
        out[n] = list(c) if d is object else np.array(c, dtype=d)
    return out


GYRO_COLS = (("ofs", "hdr", "sysid", "compid", "boot", "x", "y", "z"),
             (np.int64, np.float64, np.int64, np.int64, np.int64, np.float64, np.float64, np.float64))
SERVO_COLS = (("ofs", "hdr", "sysid", "compid", "raw", "pwm"),
              (np.int64, np.float64, np.int64, np.int64, np.int64, np.int64))
HB_COLS = (("ofs", "hdr", "sysid", "compid", "type", "autopilot", "base_mode"),
           (np.int64, np.float64, np.int64, np.int64, np.int64, np.int64, np.int64))
PARAM_COLS = (("ofs", "hdr", "sysid", "compid", "name", "value"),
              (np.int64, np.float64, np.int64, np.int64, object, np.float64))
TEXT_COLS = (("ofs", "hdr", "sysid", "compid", "text"),
             (np.int64, np.float64, np.int64, np.int64, object))
BATT_COLS = (("ofs", "hdr", "sysid", "compid", "volts"),
             (np.int64, np.float64, np.int64, np.int64, np.float64))
ESC_COLS = (("ofs", "hdr", "sysid", "compid", "first", "rpm"),
            (np.int64, np.float64, np.int64, np.int64, np.int64, np.float64))
