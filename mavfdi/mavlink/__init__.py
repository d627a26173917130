"""Log and link I/O: the only package in mavfdi that imports pymavlink (and pyulog).

Everything crosses this boundary as plain Python: :class:`Message` (a received
packet), bytes (an encoded packet) and the sample types of :mod:`mavfdi.samples`.

Modules, in the order data flows through them:

* :mod:`.dialect`   pymavlink set up once (MAVLink 2, ardupilotmega); imported only by what needs it
* :mod:`.msgdefs`   the dialect as data (message ids, CRC_EXTRA, payload layouts), without pymavlink
* :mod:`.enums`     the MAVLink constants mavfdi uses, by name from the dialect
* :mod:`.framing`   packet and .tlog framing, X.25 CRC, frame iterator (pure)
* :mod:`.links`     live links, signing, encoding
* :mod:`.clock`     the vehicle boot clock -> one time line, per record and as arrays (pure)
* :mod:`.stream`    message -> record -> sample, one conversion state per vehicle
* :mod:`.tlog`      .tlog decoders: pymavlink's reader and the fast scanner
* :mod:`.dataflash` dataflash .bin / .log decoder
* :mod:`.ulog`      PX4 ULog .ulg decoder (pyulog)
* :mod:`.logfile`   ``read_log``: a decoded log -> samples for one vehicle
"""

from .msgdefs import CRC_EXTRA, MSG_ID, MSG_NAME, msg_id
from .enums import MULTIROTOR_TYPES, NOT_VEHICLE_TYPES
from .framing import (Frame, FrameScan, TlogRecord, TlogWriter, build_packet, crc, crc_table, iter_frames,
                      rewrite_crc, scan_frames, tlog_records)
from .clock import BootClock, ClockTrace, assemble
from .stream import (GYRO_PRIORITY, SERVO_MESSAGE, LiveSource, VehicleStream, esc_overrides_from_params,
                     is_vehicle_heartbeat, message_to_samples)
from .logfile import LogData, read_log
from .tlog import pymavlink_count

#: CRC_EXTRA of every message of the dialect as a lookup array (-1: unknown id), for
#: :func:`iter_frames` / :func:`scan_frames`.
CRC_TABLE = crc_table(CRC_EXTRA)

# What needs pymavlink itself (live links, encoding, the dialect module) is imported on
# first use: reading a .tlog then never imports it (0.1 s of a command's start-up).
_LAZY = {"DIALECT": "dialect", "Link": "links", "MavEncoder": "links", "Message": "links",
         "encode_packet": "links", "message_from_pymavlink": "links", "open_link": "links",
         "parse_packets": "links"}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value

__all__ = [
    "BootClock", "CRC_EXTRA", "CRC_TABLE", "ClockTrace", "DIALECT", "Frame", "FrameScan", "GYRO_PRIORITY",
    "Link", "LiveSource", "LogData", "MSG_ID", "MSG_NAME", "MULTIROTOR_TYPES", "MavEncoder", "Message",
    "NOT_VEHICLE_TYPES", "SERVO_MESSAGE", "TlogRecord", "TlogWriter", "VehicleStream", "assemble", "build_packet", "crc",
    "crc_table", "encode_packet", "esc_overrides_from_params", "is_vehicle_heartbeat", "iter_frames",
    "message_from_pymavlink", "message_to_samples", "msg_id", "open_link", "parse_packets",
    "pymavlink_count", "read_log", "rewrite_crc", "scan_frames", "tlog_records",
]
