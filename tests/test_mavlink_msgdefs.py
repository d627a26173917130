"""mavfdi.mavlink.msgdefs: the dialect data kept without pymavlink is pymavlink's, and is used only when it is."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavfdi.mavlink import _msgdefs_data, dialect, msgdefs

REPO = Path(__file__).resolve().parents[1]


def test_the_kept_data_is_what_the_installed_pymavlink_says():
    # Regenerate with mavfdi.mavlink.msgdefs.write_data() when pymavlink changes.
    assert msgdefs.source_sha1(msgdefs.dialect_source()) == _msgdefs_data.DIALECT_SHA1
    assert msgdefs.SOURCE == "kept"
    assert _msgdefs_data.DATA == msgdefs.from_pymavlink(dialect.DIALECT)


def test_tables_agree_with_pymavlinks_message_classes():
    m = dialect.DIALECT
    assert msgdefs.MSG_ID == {cls.msgname: mid for mid, cls in m.mavlink_map.items()}
    assert msgdefs.CRC_EXTRA == {mid: cls.crc_extra for mid, cls in m.mavlink_map.items()}
    tb = msgdefs.id_tables()
    for mid, cls in m.mavlink_map.items():
        assert tb["kind"][mid] == (2 if cls.instance_field is not None else 1)
        assert tb["crc_extra"][mid] == cls.crc_extra
    assert int(np.count_nonzero(tb["kind"])) == len(m.mavlink_map)
    for name in msgdefs.DECODED:
        dt = msgdefs.payload_dtype(name)
        cls = m.mavlink_map[msgdefs.MSG_ID[name]]
        assert dt.itemsize == cls.unpacker.size
        assert dt.names == tuple(cls.ordered_fieldnames)
        # bytes packed with pymavlink's struct format read back field by field
        args = []
        for k, f in enumerate(dt.names):
            if dt[f].kind == "S":
                args.append(b"ab")
            else:
                args += [k + 1 + j for j in range(int(np.prod(dt[f].shape)))]
        raw = cls.unpacker.pack(*args)
        rec = np.frombuffer(raw, dt)[0]
        flat = []
        for f in dt.names:
            v = rec[f]
            flat += list(v) if dt[f].shape else [v]
        want = [x.rstrip(b"\x00") if isinstance(x, bytes) else x for x in cls.unpacker.unpack(raw)]
        assert flat == want, name      # numpy's S fields drop trailing NULs
    # a message whose layout is not kept still gets pymavlink's
    assert msgdefs.payload_dtype("GPS_RAW_INT").itemsize == m.MAVLink_gps_raw_int_message.unpacker.size


def test_constants_agree_with_the_dialect():
    m = dialect.DIALECT
    for e in msgdefs.ENUMS:
        entries = msgdefs.enum_entries(e)
        assert entries and all(getattr(m, f"{e}_{k}") == v for k, v in entries.items())
    for c in msgdefs.CONSTANTS:
        assert msgdefs.enum_value(c) == getattr(m, c)
    assert msgdefs.enum_value("MAV_CMD_DO_SET_MODE") == m.MAV_CMD_DO_SET_MODE   # not kept: asks pymavlink


def test_another_dialect_source_takes_its_tables_from_pymavlink(monkeypatch):
    monkeypatch.setattr(msgdefs, "source_sha1", lambda path: "0" * 40)
    data, source = msgdefs._load()
    assert source == "pymavlink"
    assert data == _msgdefs_data.DATA          # the same pymavlink, so the same numbers


@pytest.mark.e2e
def test_reading_a_tlog_imports_no_pymavlink():
    code = ("import sys; from mavfdi.analysis import analyze_file; "
            "r = analyze_file(sys.argv[1]); "
            "print(r['verdict']['status'], any(m.split('.')[0] == 'pymavlink' for m in sys.modules))")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", code, str(REPO / "logs" / "rotor2-0.5.tlog")], env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["fault", "False"]
