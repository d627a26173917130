"""``read_log``: a .tlog, dataflash .bin or text .log into samples for one vehicle.

The decoders (:mod:`~mavfdi.mavlink.tlog`, :mod:`~mavfdi.mavlink.dataflash`)
give the wanted records as columns (:class:`~mavfdi.mavlink.decoded.Decoded`);
this module picks the vehicle, runs its records through the clock
(:func:`mavfdi.mavlink.clock.assemble`) and the shared event conversion
(:class:`~mavfdi.mavlink.stream.VehicleStream`), and applies MOT_* parameters.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import LogError
from ..samples import ClockReset, ParamSample, SampleArrays
from .clock import assemble
from .dataflash import decode_dataflash
from .decoded import Decoded
from .enums import MULTIROTOR_TYPES
from .stream import (GYRO_PRIORITY, VehicleLike, VehicleStream, apply_esc, esc_overrides_from_params,
                     is_vehicle_heartbeat)
from .tlog import decode_tlog_fast, decode_tlog_pymavlink
from .ulog import decode_ulog, is_ulog


@dataclass
class LogData:
    """Everything read from one log, for the chosen vehicle.

    ``arrays`` holds the samples (times in seconds since the log's first
    record, gyro (N, 3) rad/s FRD, servo (M, 16) us, events).  ``vehicle`` is
    the caller's vehicle with ``esc_overrides`` (from MOT_* parameters in the
    log) applied.  ``skipped`` counts what could not be used (bad CRC, garbage
    bytes, out-of-order records...).  ``missing`` names what the log lacks.

    ``params`` holds each kept parameter's last value; ``vehicle_params`` its
    first (the configuration the log starts with, which
    :func:`mavfdi.vehicle_params.vehicle_from_params` builds the vehicle from: a
    ``SERVOn_FUNCTION`` changed in flight is an event, not the frame);
    ``frame_texts`` the "Frame: ..." texts (STATUSTEXT / MSG) in order.
    """

    path: str
    kind: str  # "tlog" | "bin" | "log" | "ulg"
    arrays: SampleArrays
    vehicle: VehicleLike
    gyro_source: str | None
    time_source: str
    sysid: int | None
    compid: int | None
    vehicles: dict  # candidate sysid -> {"compid", "mav_type", "messages"}
    counts: dict  # messages per type in the whole file
    skipped: dict
    esc_overrides: dict
    params: dict
    notes: list
    first_t_unix: float | None
    duration_s: float
    gyro_rate_hz: float
    servo_rate_hz: float
    fast: bool = False
    vehicle_params: dict = field(default_factory=dict)
    frame_texts: list = field(default_factory=list)

    @property
    def missing(self) -> list[str]:
        out = []
        if len(self.arrays.gyro_t) == 0:
            out.append("gyro")
        if len(self.arrays.servo_t) == 0:
            out.append("servo")
        return out

    @property
    def n_resets(self) -> int:
        return sum(1 for e in self.arrays.events if isinstance(e, ClockReset))


def check_path(path: str | os.PathLike) -> tuple[Path, str]:
    """The path and its kind ("tlog", "bin", "log", "ulg"); :class:`LogError` when it is no readable file."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if p.is_dir():
        raise LogError(f"{p} is a directory, not a log file")
    if not p.is_file():
        raise LogError(f"{p} is not a regular file")
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise LogError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if size == 0:
        raise LogError(f"{p} is empty")
    suffix = p.suffix.lower()
    if is_ulog(head):
        return p, "ulg"
    if suffix == ".ulg":
        raise LogError(f"{p} is not a PX4 ULog (no 'ULog' file header)")
    if head[:2] == b"\xa3\x95":  # dataflash binary header
        return p, "bin"
    if suffix == ".bin":
        raise LogError(f"{p} is not a dataflash log (no 0xA3 0x95 record header)")
    if suffix == ".log":
        text = head.decode("ascii", errors="replace")
        if text.startswith("FMT,") or "\nFMT," in text:
            return p, "log"
    return p, "tlog"


def _key_counts(dec: Decoded) -> Counter:
    """Wanted records per (sysid, compid)."""
    c: Counter = Counter()
    tables = list(dec.gyro.values()) + [dec.servo, dec.heartbeat]
    for tb in tables:
        if tb is None or len(tb["ofs"]) == 0:
            continue
        keys = tb["sysid"] * 256 + tb["compid"]
        u, n = np.unique(keys, return_counts=True)
        for k, v in zip(u.tolist(), n.tolist()):
            c[(k // 256, k % 256)] += v
    return c


def _choose_vehicle(dec: Decoded, sysid: int | None, path: Path) -> tuple[tuple[int, int] | None, dict, list[str]]:
    """Pick the vehicle component: multirotor HEARTBEAT > other vehicle HEARTBEAT
    > any component with gyro/servo data; most wanted records wins, then lowest id."""
    notes: list[str] = []
    if dec.single_key is not None:
        return dec.single_key, {}, notes
    counts = _key_counts(dec)
    hb = dec.heartbeat
    types: dict[tuple[int, int], tuple[int, int]] = {}
    if hb is not None:
        for s, c, t, a in zip(hb["sysid"].tolist(), hb["compid"].tolist(), hb["type"].tolist(),
                              hb["autopilot"].tolist()):
            types.setdefault((s, c), (t, a))
    data_keys = set()
    for tb in list(dec.gyro.values()) + [dec.servo]:
        if tb is not None:
            data_keys.update(zip(tb["sysid"].tolist(), tb["compid"].tolist()))
    multi = [k for k, (t, a) in types.items() if t in MULTIROTOR_TYPES]
    other = [k for k, (t, a) in types.items() if k not in multi and is_vehicle_heartbeat(t, a)]
    unknown = [k for k in data_keys if k not in types]
    cands = multi or other or unknown
    if multi == [] and other:
        notes.append("no multirotor HEARTBEAT; using a vehicle of another MAV_TYPE")
    elif not multi and not other and unknown:
        notes.append("no vehicle HEARTBEAT; chose the component that sends gyro/servo data")
    vehicles = {}
    for k in sorted(set(multi) | set(other)):
        vehicles.setdefault(k[0], {"compid": k[1], "mav_type": types[k][0], "messages": counts[k]})
    if sysid is not None:
        cands = [k for k in (multi + other + unknown) if k[0] == sysid]
        if not cands:
            heard = ", ".join(str(s) for s in sorted({k[0] for k in counts})) or "none"
            raise LogError(f"{path}: no vehicle with sysid {sysid} (heard sysids: {heard})")
    if not cands:
        return None, vehicles, notes
    best = sorted(cands, key=lambda k: (-counts[k], k))[0]
    return best, vehicles, notes


def _select(tb: dict | None, key: tuple[int, int]) -> dict | None:
    if tb is None:
        return None
    mask = (tb["sysid"] == key[0]) & (tb["compid"] == key[1])
    return {n: ([v for v, k in zip(c, mask) if k] if isinstance(c, list) else c[mask]) for n, c in tb.items()}


_NO_INT = np.zeros(0, np.int64)
_NO_FLOAT = np.zeros(0)


def assemble_samples(st: VehicleStream, g: dict | None, s: dict | None, h: dict | None,
                     p: dict | None, t0: float, b: dict | None = None,
                     e: dict | None = None) -> tuple[SampleArrays, Counter]:
    """One vehicle's records (tables in file order) -> samples, through the clock's array
    form and ``st``'s event conversion: the same samples as feeding every record, in
    file order, to ``st.feed_gyro`` / ``feed_servo`` / ``feed_heartbeat`` / ``feed_param``
    / ``feed_battery`` / ``feed_esc`` (``b``: the battery voltages, V; ``e``: the ESC
    rpm, whose samples go to ``esc_t`` / ``esc_rpm``)."""
    skipped: Counter = Counter()
    if g is not None and len(g["ofs"]):
        fin = np.isfinite(g["x"]) & np.isfinite(g["y"]) & np.isfinite(g["z"])
        if not np.all(fin):
            skipped["non_finite_gyro"] += int(np.count_nonzero(~fin))
            g = {k: v[fin] for k, v in g.items()}
    else:
        g = {"ofs": _NO_INT, "hdr": _NO_FLOAT, "boot": _NO_INT, "x": _NO_FLOAT, "y": _NO_FLOAT, "z": _NO_FLOAT}
    if s is None or len(s["ofs"]) == 0:
        s = {"ofs": _NO_INT, "hdr": _NO_FLOAT, "raw": _NO_INT, "pwm": np.zeros((0, 16), np.int64)}
    tr = assemble(g["ofs"], g["hdr"] - t0, g["boot"], s["ofs"], s["hdr"] - t0, s["raw"],
                  servo_wraps=st.clock.servo_wraps)
    skipped.update(tr.skipped)
    # events (few): the shared code, with the clock's "latest output" as it was at each record
    recs = [(o, 0, i) for i, (o, _ev) in enumerate(tr.resets)]
    if h is not None:
        recs += [(o, 1, i) for i, o in enumerate(h["ofs"].tolist())]
    if p is not None:
        recs += [(o, 2, i) for i, o in enumerate(p["ofs"].tolist())]
    if b is not None:
        recs += [(o, 3, i) for i, o in enumerate(b["ofs"].tolist())]
    if e is not None:
        recs += [(o, 4, i) for i, o in enumerate(e["ofs"].tolist())]
    recs.sort()
    ev: list = []
    esc: list = []
    for o, kind, i in recs:
        if kind == 0:
            reset = tr.resets[i][1]
            st.note_events([reset])
            ev.append(reset)
            continue
        st.clock.last_out = tr.last_out_before(o)
        if kind == 1:
            ev += st.feed_heartbeat(float(h["hdr"][i]) - t0, int(h["base_mode"][i]))
        elif kind == 3:
            ev += st.feed_battery(float(b["hdr"][i]) - t0, float(b["volts"][i]))
        elif kind == 4:
            esc += st.feed_esc(float(e["hdr"][i]) - t0, int(e["first"][i]), e["rpm"][i].tolist())
        else:
            ev += st.feed_param(float(p["hdr"][i]) - t0, p["name"][i], float(p["value"][i]))
    gk = tr.gyro_keep
    gyro = np.column_stack((g["x"][gk], g["y"][gk], g["z"][gk])).astype(float).reshape(-1, 3)
    arrays = SampleArrays(gyro_t=tr.gyro_t, gyro=gyro, servo_t=tr.servo_t,
                          servo=s["pwm"][tr.servo_keep].astype(float).reshape(-1, 16), events=ev,
                          esc_t=np.array([x.t_s for x in esc], dtype=float),
                          esc_rpm=np.array([x.rpm for x in esc], dtype=float).reshape(-1, 16))
    return arrays, skipped


def _rate_hz(t: np.ndarray) -> float:
    """Median sample rate (Hz) from the median interval; 0 with fewer than 2 samples."""
    if len(t) < 2:
        return 0.0
    d = np.diff(t)
    d = d[d > 0]
    if len(d) == 0:
        return 0.0
    return float(1.0 / np.median(d))


def _finish(path: Path, kind: str, dec: Decoded, vehicle: VehicleLike, sysid: int | None,
            fast: bool, t_unix0: float | None) -> LogData:
    key, vehicles, notes = _choose_vehicle(dec, sysid, path)
    notes = dec.notes + notes
    skipped: Counter = Counter(dec.skipped)
    gyro_source = None
    texts: list[str] = []
    if key is None:
        arrays = SampleArrays(np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 16)), [])
        params: dict = {}
    else:
        g = None
        for name in dec.gyro_priority:
            tb = _select(dec.gyro.get(name), key)
            if tb is not None and len(tb["ofs"]):
                gyro_source, g = name, tb
                break
        s = _select(dec.servo, key)
        h = _select(dec.heartbeat, key)
        p = _select(dec.param, key)
        b = _select(dec.battery, key)
        e = _select(dec.esc, key)
        st = VehicleStream(key[0], key[1], gyro_source=gyro_source or "none", servo_wraps=dec.servo_wraps)
        t0 = dec.t0 if dec.t0 is not None else 0.0
        arrays, sk = assemble_samples(st, g, s, h, p, t0, b, e)
        skipped.update(sk)
        params = dict(st.params)
        tx = _select(dec.text, key)
        if tx is not None:
            texts = [str(x) for x in tx["text"]]
    first: dict[str, float] = {}
    for e in arrays.events:
        if isinstance(e, ParamSample) and e.name not in first:
            first[e.name] = e.value
    overrides, pnotes = esc_overrides_from_params(params)
    veh, applied, anotes = apply_esc(vehicle, overrides)
    notes += pnotes + anotes
    if applied:
        notes.append("ESC values from the log's MOT_* parameters: "
                     + ", ".join(f"{k}={v:g}" for k, v in applied.items()))
    if gyro_source is None:
        notes.append("no gyro messages (" + ", ".join(dec.gyro_priority) + ") from the vehicle")
    if len(arrays.servo_t) == 0:
        notes.append("no actuator_outputs / actuator_motors with motor commands" if kind == "ulg" else
                     "no SERVO_OUTPUT_RAW (port 0) / RCOU from the vehicle")
    ts = [a[0] for a in (arrays.gyro_t, arrays.servo_t) if len(a)]
    te = [a[-1] for a in (arrays.gyro_t, arrays.servo_t) if len(a)]
    duration = float(max(te) - min(ts)) if ts else 0.0
    return LogData(
        path=str(path), kind=kind, arrays=arrays, vehicle=veh, gyro_source=gyro_source,
        time_source=dec.time_source, sysid=None if key is None else key[0],
        compid=None if key is None else key[1], vehicles=vehicles, counts=dict(dec.counts),
        skipped={k: int(v) for k, v in sorted(skipped.items()) if v}, esc_overrides=applied,
        params=params, notes=notes, first_t_unix=t_unix0, duration_s=duration,
        gyro_rate_hz=_rate_hz(arrays.gyro_t), servo_rate_hz=_rate_hz(arrays.servo_t), fast=fast,
        vehicle_params=first, frame_texts=texts)


def read_log(path: str | os.PathLike, vehicle: VehicleLike, *, sysid: int | None = None,
             fast: bool = True, progress: Callable[[float], None] | None = None) -> LogData:
    """Read a .tlog, dataflash .bin or text dataflash .log into samples.

    Time (tlog): the vehicle's boot clock from message fields
    (HIGHRES_IMU/RAW_IMU.time_usec, SCALED_IMU*/ATTITUDE.time_boot_ms,
    SERVO_OUTPUT_RAW.time_usec unwrapped), one clock per vehicle, mapped to
    seconds since the log's first record.  We chose the message fields over the
    tlog header because the header is the ground station's *reception* time:
    radios and routers deliver packets in bursts, so header intervals jitter by
    tens of ms, while the observer differentiates body rates and needs the
    vehicle's sampling instants.  The header time is used only to place each
    clock epoch on the log's time line (see :class:`~mavfdi.mavlink.clock.BootClock`).
    Dataflash logs use TimeUS (or the old TimeMS).

    ``sysid`` chooses the vehicle; by default the multirotor (by HEARTBEAT
    type) with the most messages.  ``fast`` uses the numpy decoder over the tlog
    framing (identical samples to pymavlink's reader, ``fast=False``).
    ``progress(fraction)`` is called now and then.

    Raises :class:`LogError` (one line) only when nothing usable is in the
    file; a log without gyro or servo returns with ``missing`` saying so.
    """
    p, kind = check_path(path)
    try:
        if kind == "tlog":
            dec = decode_tlog_fast(p, progress) if fast else decode_tlog_pymavlink(p, progress)
            if dec is None:  # the fast decoder declined: a case only pymavlink's reader defines
                dec = decode_tlog_pymavlink(p, progress)
                fast = False
            t_unix0 = dec.t0
            if not dec.counts:
                raise LogError(f"{p}: no MAVLink messages found (not a tlog?)")
        elif kind == "ulg":
            dec = decode_ulog(p, progress)
            t_unix0 = dec.t0_unix
            fast = False
        else:
            dec = decode_dataflash(p, kind, progress)
            t_unix0 = dec.t0_unix
            fast = False
        data = _finish(p, kind, dec, vehicle, sysid, fast, t_unix0=t_unix0)
    except (LogError, MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 - never a traceback for a bad file
        raise LogError(f"{p}: unreadable ({type(exc).__name__}: {exc})".splitlines()[0]) from None
    if data.sysid is None and kind == "tlog":
        raise LogError(f"{p}: MAVLink found but no vehicle messages (no HEARTBEAT, gyro or servo)")
    if data.missing == ["gyro", "servo"]:
        what = {"tlog": "gyro (" + "/".join(GYRO_PRIORITY) + ") or SERVO_OUTPUT_RAW",
                "ulg": "vehicle_angular_velocity / sensor_combined or actuator_outputs / actuator_motors"}.get(
                    kind, "dataflash IMU / RCOU")
        who = "" if data.sysid is None else f" from vehicle sysid {data.sysid}"
        raise LogError(f"{p}: no {what} messages{who}; nothing to analyse")
    if progress is not None:
        progress(1.0)
    return data
