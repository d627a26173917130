"""pymavlink, imported once, speaking MAVLink 2 in the ``ardupilotmega`` dialect.

pymavlink picks its dialect and protocol version from environment variables at
import time (``MAVLINK_DIALECT``, ``MAVLINK20``).  When mavfdi is the first to
import pymavlink (its own commands), we force MAVLink 2 and the
``ardupilotmega`` dialect before that import and set ``mavutil``'s dialect, so
the user's environment cannot change what we speak.  When a host program has
imported pymavlink already (MAVProxy loading the ``mavfdi.mavproxy`` module),
its global dialect is the host's to choose and is left alone: mavfdi's own
encoders and parsers use the dialect module below directly.

The rest of the package needs from pymavlink's message classes only plain data
(message ids and names, CRC_EXTRA, payload layouts, constants): that is
:mod:`.msgdefs`, which reads a .tlog without importing pymavlink (and imports
this module only when the installed dialect differs from the data it keeps).
"""

from __future__ import annotations

import os
import sys

#: pymavlink was imported before mavfdi (a host program owns its global dialect)
HOSTED = "pymavlink.mavutil" in sys.modules
if not HOSTED:
    os.environ["MAVLINK20"] = "1"
    os.environ["MAVLINK_DIALECT"] = "ardupilotmega"

from pymavlink import DFReader, mavutil  # noqa: E402,F401 - DFReader: the dataflash reader's
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

if not HOSTED:
    mavutil.set_dialect("ardupilotmega")

#: The dialect module every encoder and parser in mavfdi uses.
DIALECT = mavlink2


def payload_decoder(name: str):
    """A decoder of message ``name``'s payload bytes (as on the wire: MAVLink 2 may
    drop trailing zero bytes) into a named tuple of its fields, for the live path's
    few message types (plain numeric fields); what pymavlink's own decode yields,
    without building a message object."""
    from collections import namedtuple
    cls = getattr(mavlink2, f"MAVLink_{name.lower()}_message")
    st = cls.unpacker
    size = st.size
    rec = namedtuple(name, cls.ordered_fieldnames)
    make, unpack = rec._make, st.unpack
    pad = bytes(size)

    def decode(payload: bytes):
        if len(payload) < size:
            payload = payload + pad[len(payload):]
        return make(unpack(payload[:size]))

    return decode
