"""mavfdi.mavlink.dialect: pymavlink set up in one place, and imported nowhere else in mavfdi."""

import ast
import os
from pathlib import Path

import pytest

from mavfdi.mavlink import dialect, msgdefs

PACKAGE = Path(__file__).resolve().parents[1] / "mavfdi"


def _imports_pymavlink(path: Path) -> bool:
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "pymavlink" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "pymavlink":
            return True
    return False


def test_only_the_mavlink_package_imports_pymavlink():
    users = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if _imports_pymavlink(p))
    assert users == ["mavlink/dialect.py"]


def test_mavlink2_and_the_ardupilotmega_dialect_whatever_the_environment_said():
    assert os.environ["MAVLINK20"] == "1" and os.environ["MAVLINK_DIALECT"] == "ardupilotmega"
    assert dialect.DIALECT.WIRE_PROTOCOL_VERSION == "2.0"
    assert msgdefs.msg_id("HIGHRES_IMU") == 105 and msgdefs.MSG_NAME[105] == "HIGHRES_IMU"
    assert msgdefs.CRC_EXTRA[105] == 93 and msgdefs.CRC_EXTRA[0] == 50  # common.xml CRC_EXTRA values
    with pytest.raises(ValueError, match="unknown MAVLink message 'NO_SUCH'"):
        msgdefs.msg_id("NO_SUCH")
    with pytest.raises(ValueError, match="no constant"):
        msgdefs.enum_value("MAV_TYPE_NO_SUCH")


def test_payload_dtypes_have_the_wire_layout():
    dt = msgdefs.payload_dtype("SERVO_OUTPUT_RAW")
    assert dt.itemsize == 37                      # MAVLink 2 length with the servo9..16 extension
    assert dt.names[0] == "time_usec" and dt["time_usec"].str == "<u4"
    assert msgdefs.payload_dtype("HIGHRES_IMU")["xgyro"].str == "<f4"
