"""PX4's airframes before control allocation: what ``SYS_AUTOSTART`` says of the frame.

Pure data, no imports: the .ulg reader (:mod:`mavfdi.mavlink.ulog`) takes the motor count
from it to find the motor outputs, and :mod:`mavfdi.vehicle_params` the frame.
"""

from __future__ import annotations

#: ``(first, last, FRAME_CLASS, FRAME_TYPE, motors, what)`` per SYS_AUTOSTART range: the frame
#: as an ArduPilot class and type (None: a frame mavfdi does not model).  PX4's legacy mixers
#: number the motors as ArduPilot's matrices do (checked rotor by rotor for quad X, hexa X and
#: octo coaxial against PX4's generated mixer tables: position, spin and order agree).
PX4_AUTOSTART_FRAMES: tuple[tuple[int, int, int | None, int | None, int, str], ...] = (
    (4000, 4999, 1, 1, 4, "quad X"), (5000, 5999, 1, 0, 4, "quad +"), (6000, 6999, 2, 1, 6, "hexa X"),
    (7000, 7999, 2, 0, 6, "hexa +"), (8000, 8999, 3, 1, 8, "octo X"), (9000, 9999, 3, 0, 8, "octo +"),
    (10000, 10999, 1, 1, 4, "wide quad, modelled as X"), (11000, 11999, None, None, 6, "hexa coaxial"),
    (12000, 12999, 4, 1, 8, "octo coaxial"),
)
#: MAV_TYPE of a standard VTOL (MAV_TYPE_VTOL_FIXEDROTOR): hovers on a quad X of lift motors.
MAV_TYPE_STANDARD_VTOL = 22
#: The airframe range of PX4's VTOLs.
VTOL_AUTOSTART = (13000, 13999)


def autostart_frame(autostart: int) -> tuple[int | None, int | None, int, str] | None:
    """``(FRAME_CLASS, FRAME_TYPE, motors, what)`` of a non-VTOL SYS_AUTOSTART, or None."""
    for lo, hi, cls, typ, n, what in PX4_AUTOSTART_FRAMES:
        if lo <= autostart <= hi:
            return cls, typ, n, what
    return None


def is_vtol(params) -> bool:
    """A VTOL airframe: MAV_TYPE standard VTOL or a 13xxx SYS_AUTOSTART."""
    auto = int(params.get("SYS_AUTOSTART", 0))
    return int(params.get("MAV_TYPE", 0)) == MAV_TYPE_STANDARD_VTOL or VTOL_AUTOSTART[0] <= auto <= VTOL_AUTOSTART[1]
