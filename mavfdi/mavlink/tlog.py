"""The .tlog reader: pymavlink's own reader (the reference) and a fast scanner over the framing.

pymavlink stays the reference (``read_log(..., fast=False)``).  The fast path
reproduces what ``mavutil.mavlink_connection(path).recv_match(type=...)``
does on a tlog (pymavlink's ``mavmmaplog``):

* framing (:mod:`mavfdi.mavlink.framing`): at offset ``ofs`` an 8-byte header,
  then 0xFE (v1) or 0xFD (v2) at ``ofs + 8``; otherwise skip one byte.
  Records of unknown ids are skipped by their length; a record of a type with
  an instance field whose payload runs past the end stops the scan
  (pymavlink's rule, applied only to types whose first record decoded);
* each wanted record is checked like pymavlink's decoder: v2 incompat flags,
  and the X.25 CRC with the message's ``crc_extra`` (from pymavlink's own
  message classes); failures count as ``bad_crc``;
* payloads are unpacked with numpy dtypes built from pymavlink's classes'
  struct formats (MAVLink 2 zero-truncated payloads are zero-padded).

Where pymavlink's reader does something this path does not reproduce (its
timestamp re-scan after a bad record with a far-off header time, bytes its
parser leaves behind after a short MAVLink 1 record, or its failure on a
truncated first record of a type), the fast decoder declines and the
reference path is used.  ``tests/test_mavlink_tlog.py`` checks identity on
clean, corrupted, truncated, rebooting and multi-vehicle logs.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import LogError
from . import framing as fr
from .decoded import BATT_COLS, ESC_COLS, GYRO_COLS, HB_COLS, PARAM_COLS, SERVO_COLS, TEXT_COLS, Decoded, to_table
from .msgdefs import MSG_ID, MSG_NAME, id_tables, payload_dtype
from .decode import gyro_columns, servo_columns
from .stream import (BATTERY_MESSAGE, ESC_MESSAGES, GYRO_PRIORITY, PARAMS_KEPT, SERVO_MESSAGE, TEXT_MESSAGE,
                     WANTED, esc_record, gyro_record, is_frame_text, servo_record, sys_status_volts)

TIME_SOURCE = "message fields (time_usec / time_boot_ms, vehicle boot clock)"


# ------------------------------------------------------------ pymavlink's reader
def decode_tlog_pymavlink(path: Path, progress: Callable[[float], None] | None) -> Decoded:
    """Reference decoder: pymavlink's own tlog reader, ``recv_match(type=WANTED)``."""
    from .dialect import mavutil
    dec = Decoded()
    streaming = False
    try:
        # What mavutil.mavlink_connection(path) returns for an existing file,
        # built directly so that a ':' in the path cannot turn it into a socket.
        conn = mavutil.mavmmaplog(str(path))
    except Exception as exc:  # noqa: BLE001 - pymavlink raises anything on bad files
        # mavmmaplog indexes the whole file first and gives up on some damaged
        # ones; pymavlink's sequential reader still reads what it can.
        try:
            conn = mavutil.mavlogfile(str(path))
            streaming = True
            dec.notes.append(f"pymavlink's indexed reader failed ({type(exc).__name__}); read sequentially")
        except Exception as exc2:  # noqa: BLE001
            raise LogError(f"{path}: pymavlink cannot read it ({type(exc2).__name__}: {exc2})".splitlines()[0]) from None
    try:
        if not streaming:
            offsets = getattr(conn, "offsets", {}) or {}
            dec.counts = {conn.id_to_name[k]: int(v) for k, v in conn.counts.items() if v}
            first = min((o[0] for o in offsets.values() if o), default=None)
            if first is not None:
                with open(path, "rb") as f:
                    f.seek(first)
                    dec.t0 = fr.tlog_time_us(f.read(fr.TLOG_HEADER_LEN), 0) * 1.0e-6
        stream_counts: Counter = Counter()
        g_rows: dict[str, list] = {n: [] for n in GYRO_PRIORITY}
        s_rows, h_rows, p_rows, t_rows, b_rows, e_rows = [], [], [], [], [], []
        total = max(1, os.path.getsize(path))
        n = 0
        while True:
            try:
                m = conn.recv_match(type=list(WANTED) + ["BAD_DATA"])
            except Exception as exc:  # noqa: BLE001
                dec.notes.append(f"pymavlink stopped reading: {type(exc).__name__}: {exc}".splitlines()[0])
                break
            if m is None:
                break
            n += 1
            ofs = conn.f.tell() if streaming else conn.offset
            if progress is not None and n % 2000 == 0:
                progress(min(1.0, ofs / total))
            name = m.get_type()
            hdr = m._timestamp
            if streaming:
                stream_counts[name] += 1
                if dec.t0 is None:
                    dec.t0 = hdr
            if name == "BAD_DATA":
                dec.skipped["bad_crc"] += 1
                continue
            sysid, compid = m.get_srcSystem(), m.get_srcComponent()
            if name in g_rows:
                rec = gyro_record(name, m)
                if rec is not None:
                    g_rows[name].append((ofs, hdr, sysid, compid) + rec)
            elif name == SERVO_MESSAGE:
                rec = servo_record(m)
                if rec is not None:
                    s_rows.append((ofs, hdr, sysid, compid, rec[0], rec[1]))
            elif name == "HEARTBEAT":
                h_rows.append((ofs, hdr, sysid, compid, m.type, m.autopilot, m.base_mode))
            elif name == "PARAM_VALUE":
                if m.param_id in PARAMS_KEPT:
                    p_rows.append((ofs, hdr, sysid, compid, m.param_id, float(m.param_value)))
            elif name == TEXT_MESSAGE:
                if is_frame_text(m.text):
                    t_rows.append((ofs, hdr, sysid, compid, m.text))
            elif name == BATTERY_MESSAGE:
                b_rows.append((ofs, hdr, sysid, compid, sys_status_volts(m.voltage_battery)))
            elif name in ESC_MESSAGES:
                e_rows.append((ofs, hdr, sysid, compid) + esc_record(name, m))
    finally:
        conn.close()
    if streaming:
        dec.counts = {k: v for k, v in stream_counts.items() if k != "BAD_DATA"}
    dec.gyro = {k: to_table(v, *GYRO_COLS) for k, v in g_rows.items() if v}
    dec.servo = to_table(s_rows, *SERVO_COLS)
    dec.heartbeat = to_table(h_rows, *HB_COLS)
    dec.param = to_table(p_rows, *PARAM_COLS)
    dec.text = to_table(t_rows, *TEXT_COLS)
    dec.battery = to_table(b_rows, *BATT_COLS)
    dec.esc = _esc_in_order(to_table(e_rows, *ESC_COLS))
    dec.time_source = TIME_SOURCE
    return dec


def _esc_in_order(t: dict) -> dict:
    """An ESC table in record (file) order."""
    if len(t["ofs"]) < 2:
        return t
    o = np.argsort(t["ofs"], kind="stable")
    return {k: v[o] for k, v in t.items()}


def pymavlink_count(path: str | os.PathLike, types: list[str]) -> int:
    """Messages of ``types`` read by a plain pymavlink loop (``mavlink_connection(path)`` +
    ``recv_match(type=types)`` until None): the baseline the throughput benchmark times."""
    from .dialect import mavutil
    m = mavutil.mavlink_connection(str(path))
    n = 0
    try:
        while m.recv_match(type=types) is not None:
            n += 1
    finally:
        m.close()
    return n


# ------------------------------------------------------------ the fast scanner
# numba's on-disk cache of _scan_tlog is keyed on this file alone: after changing a
# framing primitive it calls, touch this file (or delete __pycache__) to recompile.
@fr._njit(cache=True)
def _scan_tlog(data, kind, crc_extra, wanted):  # pragma: no cover - compiled
    """Index a tlog like pymavlink's mavmmaplog.init_arrays.

    kind[id]: 0 unknown, 1 known, 2 known with an instance field.
    Returns (ofs, msgid, total_len, good, garbage_bytes, unknown_records,
    status, init_last_bad, init_last_good_idx); status 1 = pymavlink would fail,
    2 = pymavlink would re-scan for a timestamp while indexing.
    good[i] is computed for wanted records and first records of each type
    (-1 elsewhere).
    """
    n = data.shape[0]
    hl = fr.TLOG_HEADER_LEN
    cap = n // (hl + fr.V1_HEADER_LEN) + 1
    out_ofs = np.empty(cap, np.int64)
    out_id = np.empty(cap, np.int32)
    out_len = np.empty(cap, np.int32)
    out_good = np.empty(cap, np.int8)
    seen = np.zeros(kind.shape[0], np.int8)  # 0 new, 1 seen (first bad), 2 seen (first good)
    nrec = 0
    garbage = 0
    unknown = 0
    status = 0
    init_last_bad = 0
    init_last_good = -1
    init_good_t = 0.0
    ofs = 0
    nk = kind.shape[0]
    while ofs + hl + fr.V1_HEADER_LEN < n:
        m = ofs + hl
        size = fr.packet_len(data, m, n)
        if size < 0:
            ofs += 1
            garbage += 1
            continue
        if data[m] == fr.MAGIC_V2 and m + fr.V2_HEADER_LEN > n:
            break
        mtype = fr.packet_msgid(data, m)
        mlen = hl + size
        data_ofs = hl + fr.header_len(data, m)
        if mtype >= nk or kind[mtype] == 0:
            ofs += mlen
            unknown += 1
            continue
        g = -1
        if seen[mtype] == 0:
            # pymavlink parses the first record of each type while indexing
            if ofs + mlen > n:
                status = 1  # its parser returns None there and the indexer fails
                break
            ts = 0
            for b in range(hl):
                ts = (ts << 8) | data[ofs + b]
            t = ts * 1.0e-6
            if init_last_bad == 1 and init_last_good >= 0 and abs(t - init_good_t) > 3 * 24 * 60 * 60:
                status = 2  # pymavlink re-scans for a timestamp here: not reproduced
                break
            g = 1 if fr.crc_ok(data, m, crc_extra[mtype]) else 0
            seen[mtype] = 2 if g == 1 else 1
            init_last_bad = 1 - g
            if g == 1:
                init_last_good = nrec
                init_good_t = t
        if kind[mtype] == 2 and seen[mtype] == 2:
            if ofs + data_ofs + data[m + 1] > n:
                break  # truncated log
        if wanted[mtype] and g == -1 and ofs + mlen <= n:
            g = 1 if fr.crc_ok(data, m, crc_extra[mtype]) else 0
        out_ofs[nrec] = ofs
        out_id[nrec] = mtype
        out_len[nrec] = mlen
        out_good[nrec] = g
        nrec += 1
        ofs += mlen
    return (out_ofs[:nrec], out_id[:nrec], out_len[:nrec], out_good[:nrec], garbage, unknown,
            status, init_last_bad, init_last_good)


_WANTED: dict = {}


def _wanted_table() -> np.ndarray:
    if not _WANTED:
        w = np.zeros(len(id_tables()["kind"]), np.bool_)
        for name in WANTED:
            w[MSG_ID[name]] = True
        _WANTED["wanted"] = w
    return _WANTED["wanted"]


def _payloads(data: np.ndarray, ofs: np.ndarray, name: str) -> np.ndarray:
    """Structured array of the payloads of records at ``ofs`` (zero-padded like pymavlink)."""
    dt = payload_dtype(name)
    buf = fr.gather_payloads(data, ofs.astype(np.int64) + fr.TLOG_HEADER_LEN, dt.itemsize)
    return buf.view(dt).reshape(-1)


def decode_tlog_fast(path: Path, progress) -> Decoded | None:
    """The fast decoder; None when only pymavlink's reader defines the result."""
    tb = id_tables()
    wanted = _wanted_table()
    data = np.fromfile(path, dtype=np.uint8)
    (ofs, mid, mlen, good, garbage, unknown, status, init_bad, init_good) = _scan_tlog(
        data, tb["kind"], tb["crc_extra"], wanted)
    if status != 0:
        return None
    # pymavlink's parser starts each packet by reading 12 bytes after a MAVLink 2
    # packet; a decoded MAVLink 1 record shorter than that leaves bytes behind
    # that corrupt its next packets.  Only its reader defines that: decline.
    pkt = ofs + fr.TLOG_HEADER_LEN
    if len(ofs):
        marker = data[pkt]
        short_v1 = (marker == fr.MAGIC_V1) & (data[pkt + 1] < 4) & (good != -1)
        if np.any(short_v1) and np.any(marker == fr.MAGIC_V2):
            return None
    if progress is not None:
        progress(0.5)
    dec = Decoded()
    dec.skipped["garbage_bytes"] = int(garbage)
    dec.skipped["unknown_records"] = int(unknown)
    if len(ofs):
        last_end = int(ofs[-1] + mlen[-1])
        if last_end > len(data):
            dec.skipped["truncated_bytes"] = int(len(data) - ofs[-1])
    cnt = np.bincount(mid) if len(mid) else np.zeros(0, np.int64)
    dec.counts = {MSG_NAME[i]: int(c) for i, c in enumerate(cnt.tolist()) if c}
    hdr_all = None
    if len(ofs):
        hdr_all = fr.tlog_times_us(data, ofs).astype(np.float64) * 1.0e-6
        dec.t0 = float(hdr_all[0])
    dec.time_source = TIME_SOURCE
    # the wanted records, in file order, up to the first one that runs past the end
    w = np.nonzero(wanted[mid])[0] if len(mid) else np.zeros(0, np.int64)
    complete = (ofs[w] + mlen[w]) <= len(data)
    if not np.all(complete):
        w = w[: int(np.argmin(complete)) + 1]  # pymavlink reads its header, then stops
    wgood = good[w] == 1
    # pymavlink re-scans for a timestamp when the previous wanted record was bad
    # and this header is > 3 days from the last good one: we do not copy that.
    if len(w) and not np.all(wgood):
        prev_bad = np.concatenate(([init_bad == 1], ~wgood[:-1]))
        gidx = np.where(wgood, np.arange(len(w)), -1)
        last_good = np.maximum.accumulate(np.concatenate(([-1], gidx[:-1])))
        ts_w = hdr_all[w]
        ref = np.where(last_good >= 0, ts_w[np.maximum(last_good, 0)],
                       hdr_all[init_good] if init_good >= 0 else np.nan)
        hazard = prev_bad & ~np.isnan(ref) & (np.abs(ts_w - ref) > 3 * 24 * 60 * 60)
        if np.any(hazard):
            return None
    if len(w) and not complete.all():
        w, wgood = w[:-1], wgood[:-1]  # the record cut by the end of the file
    dec.skipped["bad_crc"] = int(np.count_nonzero(~wgood))
    w = w[wgood]
    wid = mid[w]
    for name in WANTED:
        sel = w[wid == MSG_ID[name]]
        if len(sel) == 0:
            continue
        o = ofs[sel]
        p = o + fr.TLOG_HEADER_LEN
        pl = _payloads(data, o, name)
        v2 = data[p] == fr.MAGIC_V2
        sysid = np.where(v2, data[p + 5], data[p + 3]).astype(np.int64)
        compid = np.where(v2, data[p + 6], data[p + 4]).astype(np.int64)
        hdr = hdr_all[sel]
        base = dict(ofs=o.astype(np.int64), hdr=hdr, sysid=sysid, compid=compid)
        if name in GYRO_PRIORITY:
            keep, boot, *xyz = gyro_columns(name, pl)
            if not np.any(keep):
                continue
            t = {k: v[keep] for k, v in base.items()}
            t.update(boot=boot[keep], x=xyz[0][keep], y=xyz[1][keep], z=xyz[2][keep])
            dec.gyro[name] = t
        elif name == SERVO_MESSAGE:
            keep, raw, pwm = servo_columns(pl)
            t = {k: v[keep] for k, v in base.items()}
            t["raw"] = raw[keep]
            t["pwm"] = pwm[keep]
            dec.servo = t
        elif name == "HEARTBEAT":
            base.update(type=pl["type"].astype(np.int64), autopilot=pl["autopilot"].astype(np.int64),
                        base_mode=pl["base_mode"].astype(np.int64))
            dec.heartbeat = base
        elif name == TEXT_MESSAGE:  # only the "Frame: ..." line
            keep = np.char.find(pl["text"], b"Frame:") >= 0
            t = {k: v[keep] for k, v in base.items()}
            t["text"] = [b.split(b"\x00", 1)[0].decode("ascii", errors="replace") for b in pl["text"][keep].tolist()]
            dec.text = t
        elif name == BATTERY_MESSAGE:
            base["volts"] = sys_status_volts(pl["voltage_battery"])
            dec.battery = base
        elif name in ESC_MESSAGES:         # the three ESC messages: one table, in file order
            base["first"] = np.full(len(o), ESC_MESSAGES[name], np.int64)
            base["rpm"] = pl["rpm"].astype(np.float64).reshape(-1, 4)
            if dec.esc is not None:
                base = {k: np.concatenate([dec.esc[k], base[k]]) for k in base}
            dec.esc = _esc_in_order(base)
        else:  # PARAM_VALUE
            pid = [b.split(b"\x00", 1)[0].decode("ascii", errors="replace") for b in pl["param_id"].tolist()]
            keep = np.array([x in PARAMS_KEPT for x in pid], bool)
            t = {k: v[keep] for k, v in base.items()}
            t["name"] = [x for x, k in zip(pid, keep) if k]
            t["value"] = pl["param_value"].astype(np.float64)[keep]
            dec.param = t
    if dec.servo is None:
        dec.servo = to_table([], *SERVO_COLS)
    if dec.heartbeat is None:
        dec.heartbeat = to_table([], *HB_COLS)
    if dec.param is None:
        dec.param = to_table([], *PARAM_COLS)
    if dec.text is None:
        dec.text = to_table([], *TEXT_COLS)
    if dec.battery is None:
        dec.battery = to_table([], *BATT_COLS)
    if dec.esc is None:
        dec.esc = to_table([], *ESC_COLS)
    return dec
