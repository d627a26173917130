"""Vehicle model: frame geometry, effectiveness matrix B, inertia, ESC map.

Conventions (docs/paper.md, section 1):

* Body frame is MAVLink FRD: x forward, y right, z down. Thrust acts along -z.
* Rotor input ``u_omega2`` is Omega^2 in (rad/s)^2, one entry per motor.
* Torque from motor i with position (x_i, y_i), thrust coefficient kT and
  torque coefficient kQ (derived from geometry, the "conventions" erratum, docs/paper.md section 1)::

      roll  = -y_i * kT
      pitch = +x_i * kT
      yaw   = +kQ if the rotor spins counter-clockwise seen from above, else -kQ

  so that ``tau = B @ u`` in N m (eq 5, ``J w' = -w x Jw + B F u + dM``).

* The ``paper`` vehicle uses the paper's printed "+" frame B as its definition
  (motor 1 rear CW, 2 right CCW, 3 front CW, 4 left CCW); the geometry below
  reproduces it exactly, and a test checks that against the printed matrix.

The TOML format is pinned; keys may be added, never renamed.
An unknown key is an error that names it and the closest valid key.

Frames (``PRESETS``): the pinned presets above, and one preset per ArduPilot
frame class/type (``ARDUPILOT_FRAMES``), derived from the ``add_motors`` tables
of ArduPilot's ``AP_MotorsMatrix.cpp``.  There a motor is ``(angle, yaw
factor)`` with the angle clockwise from forward seen from above, roll factor
``cos(angle + 90) = -sin(angle)``, pitch factor ``cos(angle)`` and yaw factor
``+1`` (``AP_MOTORS_MATRIX_YAW_FACTOR_CCW``) for a counter-clockwise rotor.  In
FRD that is the position ``(x, y) = L (cos(angle), sin(angle))`` and the spin
from the sign of the yaw factor, so B's roll/pitch rows are ArduPilot's roll/pitch
factors times ``L kT`` and its yaw row their signs times ``kQ``.  ArduPilot's
QUAD X is then motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4
rear-right CW.  Frames that ArduPilot gives as raw factors (Y6) are placed on the
regular geometry the factors describe (Y6: arms at +-60 deg and 180 deg).  Yaw
factor magnitudes other than 1 (quad and octa-quad "V") only weight ArduPilot's
mixer; B keeps the physical ``+-kQ``.

Coaxial frames (Y6, octa-quad, dodeca-hexa) have two rotors at one position,
spinning in opposite directions.  Both are modelled with the same kT and kQ; a
real lower rotor, working in the upper one's wake, is less efficient.  That
difference is a constant trim (mostly yaw), which the detector's learned
baseline absorbs; the thrust fraction f of a rotor is relative to its modelled
coefficients.  The two columns of B of a coaxial pair are equal in roll and
pitch and differ only in the sign of the small yaw entry, so a loss on one of
them is told from a loss on the other by yaw alone (and may be "ambiguous").

Where a vehicle came from is ``Vehicle.source``: ``"file"`` (a vehicle file or a
built-in name given by the user), ``"default"`` (no vehicle given),
``"log parameters"`` (built by :func:`mavfdi.vehicle_params.vehicle_from_params`)
or ``"calibration"``.  ``Vehicle.frame`` names the frame ("quad-x", "hexa-x",
"custom" when no known layout matches).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .calibration_table import check_calibration_table
from .errors import VehicleError

#: Presets: per motor (angle of the arm in degrees clockwise from forward seen
#: from above, spin).  Motor order is the autopilot's motor numbering.
PRESETS: dict[str, tuple[tuple[float, str], ...]] = {
    # The paper's "+" frame as printed (docs/paper.md, section 1): 1 rear, 2 right,
    # 3 front, 4 left; B = [[0,-db1,0,db1],[-db1,0,db1,0],[-b2,b2,-b2,b2]].
    "paper-plus": ((180.0, "cw"), (90.0, "ccw"), (0.0, "cw"), (270.0, "ccw")),
    # The paper's "X" matrix B' (section 2.3): 1 rear-left, 2 front-left,
    # 3 front-right, 4 rear-right.
    "paper-x": ((225.0, "cw"), (315.0, "ccw"), (45.0, "cw"), (135.0, "ccw")),
    # ArduPilot QUAD X: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW,
    # 4 rear-right CW.
    "quad-x-ardupilot": ((45.0, "ccw"), (225.0, "ccw"), (315.0, "cw"), (135.0, "cw")),
    # ArduPilot QUAD +: 1 right CCW, 2 left CCW, 3 front CW, 4 rear CW.
    "quad-plus-ardupilot": ((90.0, "ccw"), (270.0, "ccw"), (0.0, "cw"), (180.0, "cw")),
    # PX4 quad X (main outputs 1-4): same physical order as ArduPilot's.
    "quad-x-px4": ((45.0, "ccw"), (225.0, "ccw"), (315.0, "cw"), (135.0, "cw")),
    # ---- ArduPilot AP_MotorsMatrix frames (angle clockwise from forward, spin
    # from the yaw factor's sign; motor order = ArduPilot's motor numbers).
    # QUAD (FRAME_CLASS 1)
    "quad-v-ardupilot": ((45.0, "ccw"), (-135.0, "ccw"), (-45.0, "cw"), (135.0, "cw")),
    "quad-h-ardupilot": ((45.0, "cw"), (-135.0, "cw"), (-45.0, "ccw"), (135.0, "ccw")),
    "quad-plusrev-ardupilot": ((90.0, "cw"), (-90.0, "cw"), (0.0, "ccw"), (180.0, "ccw")),
    "quad-bf-x-ardupilot": ((135.0, "cw"), (45.0, "ccw"), (-135.0, "ccw"), (-45.0, "cw")),
    "quad-dji-x-ardupilot": ((45.0, "ccw"), (-45.0, "cw"), (-135.0, "ccw"), (135.0, "cw")),
    "quad-cw-x-ardupilot": ((45.0, "ccw"), (135.0, "cw"), (-135.0, "ccw"), (-45.0, "cw")),
    "quad-bf-x-rev-ardupilot": ((135.0, "ccw"), (45.0, "cw"), (-135.0, "cw"), (-45.0, "ccw")),
    # HEXA (2)
    "hexa-plus-ardupilot": ((0.0, "cw"), (180.0, "ccw"), (-120.0, "cw"), (60.0, "ccw"), (-60.0, "ccw"),
                            (120.0, "cw")),
    "hexa-x-ardupilot": ((90.0, "cw"), (-90.0, "ccw"), (-30.0, "cw"), (150.0, "ccw"), (30.0, "ccw"),
                         (-150.0, "cw")),
    "hexa-dji-x-ardupilot": ((30.0, "ccw"), (-30.0, "cw"), (-90.0, "ccw"), (-150.0, "cw"), (150.0, "ccw"),
                             (90.0, "cw")),
    "hexa-cw-x-ardupilot": ((30.0, "ccw"), (90.0, "cw"), (150.0, "ccw"), (-150.0, "cw"), (-90.0, "ccw"),
                            (-30.0, "cw")),
    # OCTA (3)
    "octa-plus-ardupilot": ((0.0, "cw"), (180.0, "cw"), (45.0, "ccw"), (135.0, "ccw"), (-45.0, "ccw"),
                            (-135.0, "ccw"), (-90.0, "cw"), (90.0, "cw")),
    "octa-x-ardupilot": ((22.5, "cw"), (-157.5, "cw"), (67.5, "ccw"), (157.5, "ccw"), (-22.5, "ccw"),
                         (-112.5, "ccw"), (-67.5, "cw"), (112.5, "cw")),
    "octa-dji-x-ardupilot": ((22.5, "ccw"), (-22.5, "cw"), (-67.5, "ccw"), (-112.5, "cw"), (-157.5, "ccw"),
                             (157.5, "cw"), (112.5, "ccw"), (67.5, "cw")),
    "octa-cw-x-ardupilot": ((22.5, "ccw"), (67.5, "cw"), (112.5, "ccw"), (157.5, "cw"), (-157.5, "ccw"),
                            (-112.5, "cw"), (-67.5, "ccw"), (-22.5, "cw")),
    # OCTAQUAD (4): coaxial pairs on a quad frame
    "octa-quad-plus-ardupilot": ((0.0, "ccw"), (-90.0, "cw"), (180.0, "ccw"), (90.0, "cw"), (-90.0, "ccw"),
                                 (0.0, "cw"), (90.0, "ccw"), (180.0, "cw")),
    "octa-quad-x-ardupilot": ((45.0, "ccw"), (-45.0, "cw"), (-135.0, "ccw"), (135.0, "cw"), (-45.0, "ccw"),
                              (45.0, "cw"), (135.0, "ccw"), (-135.0, "cw")),
    "octa-quad-v-ardupilot": ((45.0, "ccw"), (-45.0, "cw"), (-135.0, "ccw"), (135.0, "cw"), (-45.0, "ccw"),
                              (45.0, "cw"), (135.0, "ccw"), (-135.0, "cw")),
    "octa-quad-h-ardupilot": ((45.0, "cw"), (-45.0, "ccw"), (-135.0, "cw"), (135.0, "ccw"), (-45.0, "cw"),
                              (45.0, "ccw"), (135.0, "cw"), (-135.0, "ccw")),
    "octa-quad-cw-x-ardupilot": ((45.0, "ccw"), (45.0, "cw"), (135.0, "cw"), (135.0, "ccw"), (-135.0, "ccw"),
                                 (-135.0, "cw"), (-45.0, "cw"), (-45.0, "ccw")),
    "octa-quad-bf-x-ardupilot": ((135.0, "cw"), (45.0, "ccw"), (-135.0, "ccw"), (-45.0, "cw"), (135.0, "ccw"),
                                 (45.0, "cw"), (-135.0, "cw"), (-45.0, "ccw")),
    "octa-quad-bf-x-rev-ardupilot": ((135.0, "ccw"), (45.0, "cw"), (-135.0, "cw"), (-45.0, "ccw"),
                                     (135.0, "cw"), (45.0, "ccw"), (-135.0, "ccw"), (-45.0, "cw")),
    # Y6 (5): coaxial pairs on a Y (arms front-right 60, front-left -60, rear 180)
    "y6a-ardupilot": ((60.0, "ccw"), (-60.0, "cw"), (-60.0, "ccw"), (180.0, "cw"), (60.0, "cw"), (180.0, "ccw")),
    "y6b-ardupilot": ((60.0, "cw"), (60.0, "ccw"), (180.0, "cw"), (180.0, "ccw"), (-60.0, "cw"), (-60.0, "ccw")),
    "y6f-ardupilot": ((180.0, "ccw"), (60.0, "ccw"), (-60.0, "ccw"), (180.0, "cw"), (60.0, "cw"), (-60.0, "cw")),
    # DODECAHEXA (12): coaxial pairs on a hexa frame
    "dodeca-hexa-plus-ardupilot": ((0.0, "ccw"), (0.0, "cw"), (60.0, "cw"), (60.0, "ccw"), (120.0, "ccw"),
                                   (120.0, "cw"), (180.0, "cw"), (180.0, "ccw"), (-120.0, "ccw"),
                                   (-120.0, "cw"), (-60.0, "cw"), (-60.0, "ccw")),
    "dodeca-hexa-x-ardupilot": ((30.0, "ccw"), (30.0, "cw"), (90.0, "cw"), (90.0, "ccw"), (150.0, "ccw"),
                                (150.0, "cw"), (-150.0, "cw"), (-150.0, "ccw"), (-90.0, "ccw"), (-90.0, "cw"),
                                (-30.0, "cw"), (-30.0, "ccw")),
    # DECA (14)
    "deca-plus-ardupilot": ((0.0, "ccw"), (36.0, "cw"), (72.0, "ccw"), (108.0, "cw"), (144.0, "ccw"),
                            (180.0, "cw"), (-144.0, "ccw"), (-108.0, "cw"), (-72.0, "ccw"), (-36.0, "cw")),
    "deca-x-ardupilot": ((18.0, "ccw"), (54.0, "cw"), (90.0, "ccw"), (126.0, "cw"), (162.0, "ccw"),
                         (-162.0, "cw"), (-126.0, "ccw"), (-90.0, "cw"), (-54.0, "ccw"), (-18.0, "cw")),
}

#: Frame name of each preset (``Vehicle.frame``): the geometry family, not the numbering.
PRESET_FRAMES: dict[str, str] = {
    "paper-plus": "quad-plus", "paper-x": "quad-x",
    "quad-x-ardupilot": "quad-x", "quad-plus-ardupilot": "quad-plus", "quad-x-px4": "quad-x",
    "quad-v-ardupilot": "quad-v", "quad-h-ardupilot": "quad-h", "quad-plusrev-ardupilot": "quad-plusrev",
    "quad-bf-x-ardupilot": "quad-x", "quad-dji-x-ardupilot": "quad-x", "quad-cw-x-ardupilot": "quad-x",
    "quad-bf-x-rev-ardupilot": "quad-x-rev",
    "hexa-plus-ardupilot": "hexa-plus", "hexa-x-ardupilot": "hexa-x", "hexa-dji-x-ardupilot": "hexa-x",
    "hexa-cw-x-ardupilot": "hexa-x",
    "octa-plus-ardupilot": "octa-plus", "octa-x-ardupilot": "octa-x", "octa-dji-x-ardupilot": "octa-x",
    "octa-cw-x-ardupilot": "octa-x",
    "octa-quad-plus-ardupilot": "octa-quad-plus", "octa-quad-x-ardupilot": "octa-quad-x",
    "octa-quad-v-ardupilot": "octa-quad-v", "octa-quad-h-ardupilot": "octa-quad-h",
    "octa-quad-cw-x-ardupilot": "octa-quad-x", "octa-quad-bf-x-ardupilot": "octa-quad-x",
    "octa-quad-bf-x-rev-ardupilot": "octa-quad-x-rev",
    "y6a-ardupilot": "y6a", "y6b-ardupilot": "y6b", "y6f-ardupilot": "y6f",
    "dodeca-hexa-plus-ardupilot": "dodeca-hexa-plus", "dodeca-hexa-x-ardupilot": "dodeca-hexa-x",
    "deca-plus-ardupilot": "deca-plus", "deca-x-ardupilot": "deca-x",
}

#: ArduPilot (FRAME_CLASS, FRAME_TYPE) -> preset (AP_Motors_Class.h numbers).  Y6
#: (class 5) uses only types 10 (Y6B) and 11 (Y6F); every other type is Y6A.  DECA
#: (14) X and CW_X share one table.
ARDUPILOT_FRAMES: dict[tuple[int, int], str] = {
    (1, 1): "quad-x-ardupilot", (1, 0): "quad-plus-ardupilot", (1, 2): "quad-v-ardupilot",
    (1, 3): "quad-h-ardupilot", (1, 6): "quad-plusrev-ardupilot", (1, 12): "quad-bf-x-ardupilot",
    (1, 13): "quad-dji-x-ardupilot", (1, 14): "quad-cw-x-ardupilot", (1, 18): "quad-bf-x-rev-ardupilot",
    (2, 1): "hexa-x-ardupilot", (2, 0): "hexa-plus-ardupilot", (2, 13): "hexa-dji-x-ardupilot",
    (2, 14): "hexa-cw-x-ardupilot",
    (3, 1): "octa-x-ardupilot", (3, 0): "octa-plus-ardupilot", (3, 13): "octa-dji-x-ardupilot",
    (3, 14): "octa-cw-x-ardupilot",
    (4, 1): "octa-quad-x-ardupilot", (4, 0): "octa-quad-plus-ardupilot", (4, 2): "octa-quad-v-ardupilot",
    (4, 3): "octa-quad-h-ardupilot", (4, 14): "octa-quad-cw-x-ardupilot", (4, 12): "octa-quad-bf-x-ardupilot",
    (4, 18): "octa-quad-bf-x-rev-ardupilot",
    (5, 0): "y6a-ardupilot", (5, 10): "y6b-ardupilot", (5, 11): "y6f-ardupilot",
    (12, 1): "dodeca-hexa-x-ardupilot", (12, 0): "dodeca-hexa-plus-ardupilot",
    (14, 1): "deca-x-ardupilot", (14, 0): "deca-plus-ardupilot", (14, 14): "deca-x-ardupilot",
}

#: ArduPilot frame class and type names (AP_Motors_Class.h), for messages.
ARDUPILOT_CLASS_NAMES = {0: "UNDEFINED", 1: "QUAD", 2: "HEXA", 3: "OCTA", 4: "OCTAQUAD", 5: "Y6", 6: "HELI",
                         7: "TRI", 8: "SINGLE", 9: "COAX", 10: "TAILSITTER", 11: "HELI_DUAL",
                         12: "DODECAHEXA", 13: "HELI_QUAD", 14: "DECA", 15: "SCRIPTING_MATRIX",
                         16: "6DOF_SCRIPTING", 17: "DYNAMIC_SCRIPTING_MATRIX"}
ARDUPILOT_TYPE_NAMES = {0: "PLUS", 1: "X", 2: "V", 3: "H", 4: "VTAIL", 5: "ATAIL", 6: "PLUSREV", 10: "Y6B",
                        11: "Y6F", 12: "BF_X", 13: "DJI_X", 14: "CW_X", 15: "I", 16: "NYT_PLUS", 17: "NYT_X",
                        18: "BF_X_REV", 19: "Y4"}


def ardupilot_preset(frame_class: int, frame_type: int) -> str | None:
    """The preset of ArduPilot's FRAME_CLASS / FRAME_TYPE, or None if mavfdi has no such frame."""
    if frame_class == 5 and frame_type not in (10, 11):
        frame_type = 0  # ArduPilot: any other Y6 type is the default Y6A layout
    return ARDUPILOT_FRAMES.get((int(frame_class), int(frame_type)))


def ardupilot_frame_label(frame_class: int, frame_type: int) -> str:
    """"HEXA/X"-style name of an ArduPilot class/type (as its "Frame:" message says)."""
    c = ARDUPILOT_CLASS_NAMES.get(int(frame_class), f"CLASS{int(frame_class)}")
    t = ARDUPILOT_TYPE_NAMES.get(int(frame_type), f"TYPE{int(frame_type)}")
    if frame_class == 5 and frame_type not in (10, 11):
        t = "default (Y6A)"
    return f"{c}/{t}"

#: Built-in vehicles, shipped as TOML files in ``mavfdi/vehicles/``.
BUILTIN_VEHICLES = ("quad-x-450", "quad-plus-450", "paper", "paper-x")
DEFAULT_VEHICLE = "quad-x-450"


@dataclass(frozen=True)
class Motor:
    """One rotor: position in the FRD body frame (m), spin seen from above, output channel."""

    x_m: float
    y_m: float
    spin: str  # "cw" | "ccw", seen from above
    servo: int  # 1-based SERVO_OUTPUT_RAW channel


@dataclass(frozen=True)
class EscMap:
    """ArduPilot's MOT_* thrust linearisation, inverted to get Omega^2 from PWM.

    Forward (ArduPilot ``AP_MotorsMulticopter::thrust_to_actuator``)::

        actuator = ((expo-1) + sqrt((1-expo)^2 + 4 expo T)) / (2 expo)
        a = spin_min + (spin_max - spin_min) * actuator
        pwm = pwm_min + (pwm_max - pwm_min) * a

    Inverse (this class)::

        a = (pwm - pwm_min) / (pwm_max - pwm_min)
        r = clamp((a - spin_min) / (spin_max - spin_min), 0, 1)
        Omega^2 = omega_max^2 * ((1 - expo) r + expo r^2)

    Battery voltage compensation (``MOT_BAT_VOLT_MAX`` / ``MOT_BAT_VOLT_MIN``,
    0 = off, ArduPilot's default).  With it on, ArduPilot divides the actuator by
    ``v = V / MOT_BAT_VOLT_MAX`` (its filtered resting-voltage estimate, held in
    ``[max(MOT_BAT_VOLT_MIN, 0.6 MOT_BAT_VOLT_MAX), MOT_BAT_VOLT_MAX]``) and scales
    the thrust demand by ``lift_max = (1 - expo) v + expo v^2``, i.e. it models the
    thrust of actuator ``r`` at battery voltage V as ``(1 - expo)(r v) + expo (r v)^2``
    of the thrust at full voltage.  :meth:`pwm_to_thrust_fraction` with a
    ``voltage`` inverts exactly that physical model, so ``omega_max`` is then the
    rotor speed at full throttle *at MOT_BAT_VOLT_MAX*.  The voltage to pass is the
    measured battery voltage (SYS_STATUS ``voltage_battery``, dataflash ``BAT.Volt``):
    the motors see the actual voltage, not ArduPilot's resting estimate, so it is
    not clamped.  Without a voltage, or with compensation off (no reference
    voltage), the map is the plain one above (the battery assumed at
    MOT_BAT_VOLT_MAX).  The detector applies it per servo sample with the last
    battery voltage heard (:func:`mavfdi.monitor.on_battery`, docs/how-it-works.md).
    """

    pwm_min: float = 1000.0
    pwm_max: float = 2000.0
    spin_min: float = 0.15
    spin_max: float = 0.95
    thrust_expo: float = 0.65
    batt_voltage_max: float = 0.0  # MOT_BAT_VOLT_MAX, V; 0 = compensation off
    batt_voltage_min: float = 0.0  # MOT_BAT_VOLT_MIN, V

    @property
    def battery_compensation(self) -> bool:
        """True when MOT_BAT_VOLT_MAX/MIN switch ArduPilot's voltage compensation on."""
        return self.batt_voltage_max > 0 and self.batt_voltage_min < self.batt_voltage_max

    def voltage_ratio(self, voltage: float | None) -> float:
        """``v = V / MOT_BAT_VOLT_MAX`` (1.0 without a voltage or with compensation off)."""
        if voltage is None or not self.battery_compensation:
            return 1.0
        if not math.isfinite(voltage) or voltage <= 0:
            raise ValueError(f"battery voltage must be a positive number, got {voltage!r}")
        return float(voltage) / self.batt_voltage_max

    def lift_max(self, voltage: float | None = None) -> float:
        """Thrust available at full throttle at ``voltage``, as a fraction of that at
        MOT_BAT_VOLT_MAX: ArduPilot's ``lift_max = (1 - expo) v + expo v^2``."""
        v = self.voltage_ratio(voltage)
        return (1.0 - self.thrust_expo) * v + self.thrust_expo * v * v

    def pwm_to_thrust_fraction(self, pwm: np.ndarray, voltage: float | None = None) -> np.ndarray:
        """PWM (us) -> thrust fraction T in [0, 1] of full thrust (any shape).

        ``voltage``: battery voltage (V) for the compensated map (see the class
        docstring); T is then the fraction of full thrust at MOT_BAT_VOLT_MAX.
        """
        return self.thrust_fraction_at_ratio(pwm, self.voltage_ratio(voltage))

    def thrust_fraction_at_ratio(self, pwm: np.ndarray, ratio) -> np.ndarray:
        """:meth:`pwm_to_thrust_fraction` at the voltage ratio ``ratio`` = V /
        MOT_BAT_VOLT_MAX (a number, or an array broadcasting against ``pwm``)."""
        pwm = np.asarray(pwm, dtype=float)
        a = (pwm - self.pwm_min) / (self.pwm_max - self.pwm_min)
        r = np.clip((a - self.spin_min) / (self.spin_max - self.spin_min), 0.0, 1.0)
        if np.any(np.asarray(ratio) != 1.0):
            r = r * ratio
        e = self.thrust_expo
        return (1.0 - e) * r + e * r * r

    def thrust_fraction_to_pwm(self, thrust: np.ndarray) -> np.ndarray:
        """Thrust fraction in [0, 1] -> PWM (us), ArduPilot's forward formula."""
        t = np.clip(np.asarray(thrust, dtype=float), 0.0, 1.0)
        e = self.thrust_expo
        if e <= 0.0:
            act = t
        else:
            act = ((e - 1.0) + np.sqrt((1.0 - e) ** 2 + 4.0 * e * t)) / (2.0 * e)
        a = self.spin_min + (self.spin_max - self.spin_min) * act
        return self.pwm_min + (self.pwm_max - self.pwm_min) * a



#: Where a vehicle's description came from (``Vehicle.source``, the report's "from").
SOURCES = ("file", "default", "log parameters", "calibration")


@dataclass(frozen=True)
class Vehicle:
    """Everything mavfdi needs to know about one multirotor.

    Attributes are SI: inertia in kg m^2, coefficients per (rad/s)^2, lengths in m.

    ``mass_kg`` is None when unknown (never assumed); ``hover_thrust`` is
    ArduPilot's MOT_THST_HOVER (or PX4's MPC_THR_HOVER) when known: the thrust
    fraction 0..1 that holds the vehicle in hover.  ``source`` says where the
    description came from (:data:`SOURCES`); ``given`` is the set of dotted keys
    the vehicle file gave explicitly (None: everything was given, e.g. a vehicle
    built in code), so that autopilot parameters can fill in the rest.
    ``frame_name`` overrides the frame name :attr:`frame` would infer.
    """

    name: str
    motors: tuple[Motor, ...]
    ixx: float
    iyy: float
    izz: float
    thrust_coeff: float  # kT, N / (rad/s)^2
    torque_coeff: float  # kQ, N m / (rad/s)^2
    omega_max_rad_s: float
    time_constant_s: float = 0.0
    esc: EscMap = field(default_factory=EscMap)
    mass_kg: float | None = None
    preset: str | None = None
    arm_length_m: float | None = None
    hover_thrust: float | None = None
    frame_name: str | None = None
    source: str = "file"
    given: frozenset[str] | None = None
    #: The ``[calibration]`` table of a calibrated vehicle file (:mod:`mavfdi.calibration`),
    #: as read; None for an uncalibrated vehicle.
    calibration: dict | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.source not in SOURCES:
            raise ValueError(f"Vehicle.source must be one of {SOURCES}, got {self.source!r}")

    # ------------------------------------------------------------------ model
    @property
    def n_motors(self) -> int:
        return len(self.motors)

    @property
    def frame(self) -> str:
        """Frame name: "quad-x", "hexa-x", "octa-quad-x", "y6b", ... or "custom".

        The explicit ``frame_name``, else the preset's frame, else the frame of
        the first preset whose layout the motors match (see :func:`match_layout`).
        """
        if self.frame_name:
            return self.frame_name
        if self.preset in PRESETS and len(PRESETS[self.preset]) == self.n_motors:
            return PRESET_FRAMES.get(self.preset, self.preset)
        m = match_layout(self.motors)
        return PRESET_FRAMES[m[0]] if m else "custom"

    @property
    def J(self) -> np.ndarray:
        """Inertia diagonal, shape (3,), kg m^2 (the paper's J = diag(Ix, Iy, Iz))."""
        return np.array([self.ixx, self.iyy, self.izz])

    @property
    def B(self) -> np.ndarray:
        """Effectiveness matrix, shape (3, n): N m per (rad/s)^2, FRD roll/pitch/yaw rows."""
        return effectiveness_matrix(self.motors, self.thrust_coeff, self.torque_coeff)

    @property
    def servo_channels(self) -> np.ndarray:
        """0-based SERVO_OUTPUT_RAW index of each motor, shape (n,)."""
        return np.array([m.servo - 1 for m in self.motors], dtype=int)

    def pwm_to_omega2(self, pwm: np.ndarray, voltage: float | None = None) -> np.ndarray:
        """PWM (us), shape (..., n) -> u = Omega^2 in (rad/s)^2, same shape.

        ``voltage``: battery voltage (V) for ArduPilot's battery-compensated map
        (:class:`EscMap`); None (the default) is the plain map.
        """
        return self.omega_max_rad_s**2 * self.esc.pwm_to_thrust_fraction(pwm, voltage)

    def omega2_to_pwm(self, omega2: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`pwm_to_omega2` (ArduPilot's forward map)."""
        return self.esc.thrust_fraction_to_pwm(np.asarray(omega2) / self.omega_max_rad_s**2)

    def hover_omega2(self, g: float = 9.80665, voltage: float | None = None) -> float | None:
        """Omega^2 per rotor in hover, (rad/s)^2; None when unknown (never assumed).

        * mass given: ``m g / (n kT)``;
        * else MOT_THST_HOVER known: ``omega_max^2 * hover_thrust * lift_max(voltage)``
          (hover_thrust is in ArduPilot's linearised thrust domain, relative to the
          thrust available at the present voltage; without a voltage the battery
          is taken as full);
        * else None: the detector then takes the hover from the flight's own
          commands or, failing that, ArduPilot's default hover throttle, and says
          so (:func:`mavfdi.monitor.hover_of`).
        """
        if self.mass_kg is not None:
            return self.mass_kg * g / (self.n_motors * self.thrust_coeff)
        if self.hover_thrust is not None:
            return self.omega_max_rad_s**2 * self.hover_thrust * self.esc.lift_max(voltage)
        return None

    @property
    def hover_source(self) -> str | None:
        """What :meth:`hover_omega2` uses: "mass", "hover thrust" or None (unknown)."""
        if self.mass_kg is not None:
            return "mass"
        return "hover thrust" if self.hover_thrust is not None else None

    def with_esc(self, **changes: float) -> "Vehicle":
        """A copy with some ESC values replaced (e.g. from MOT_* parameters)."""
        return replace(self, esc=replace(self.esc, **changes))

    def is_given(self, key: str) -> bool:
        """True if the vehicle's own description gave ``key`` (a dotted file key).

        A default vehicle gave nothing; a vehicle built in code (``given`` None)
        gave everything.
        """
        if self.source == "default":
            return False
        return self.given is None or key in self.given

    # -------------------------------------------------------------- TOML out
    def to_toml(self) -> str:
        """The vehicle in the pinned TOML format (explicit motors, so any frame reads back as written).

        Keys added since the format was pinned (``frame.name``, the ``esc``
        battery voltages) are written only when they carry information, and
        ``mass_kg`` only when known, so older vehicles give the same text.
        ``hover_thrust`` and ``source`` are not part of the file.
        """
        lines = [f'name = "{self.name}"']
        if self.mass_kg is not None:
            lines.append(f"mass_kg = {self.mass_kg!r}")
        lines += ["", "[frame]"]
        if self.preset is not None:
            lines.append(f'# derived from preset "{self.preset}"')
        lm = match_layout(self.motors)
        if self.frame != (PRESET_FRAMES[lm[0]] if lm else "custom"):
            lines.append(f'name = "{self.frame}"')
        if self.arm_length_m is not None:
            lines.append(f"arm_length_m = {self.arm_length_m!r}")
        for m in self.motors:
            lines += [
                "[[frame.motor]]",
                f"x_m = {m.x_m!r}",
                f"y_m = {m.y_m!r}",
                f'spin = "{m.spin}"',
                f"servo = {m.servo}",
            ]
        lines += [
            "",
            "[inertia]",
            f"ixx = {self.ixx!r}",
            f"iyy = {self.iyy!r}",
            f"izz = {self.izz!r}",
            "",
            "[rotor]",
            f"thrust_coeff = {self.thrust_coeff!r}",
            f"torque_coeff = {self.torque_coeff!r}",
            f"omega_max_rad_s = {self.omega_max_rad_s!r}",
            f"time_constant_s = {self.time_constant_s!r}",
            "",
            "[esc]",
            f"pwm_min = {self.esc.pwm_min!r}",
            f"pwm_max = {self.esc.pwm_max!r}",
            f"spin_min = {self.esc.spin_min!r}",
            f"spin_max = {self.esc.spin_max!r}",
            f"thrust_expo = {self.esc.thrust_expo!r}",
        ]
        if self.esc.batt_voltage_max or self.esc.batt_voltage_min:
            lines += [f"batt_voltage_max = {self.esc.batt_voltage_max!r}",
                      f"batt_voltage_min = {self.esc.batt_voltage_min!r}"]
        if self.calibration is not None:
            lines += [""] + toml_table_lines("calibration", self.calibration)
        lines.append("")
        return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            raise ValueError(f"TOML cannot hold {v!r}")
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def toml_table_lines(name: str, table: dict) -> list[str]:
    """``[name]`` and its keys as TOML lines: scalars and lists first, then sub-tables
    (``[name.key]``) and lists of tables (``[[name.key]]``), recursively."""
    lines = [f"[{name}]"]
    subs = []
    for k, v in table.items():
        if isinstance(v, dict):
            subs.append((k, v, False))
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v):
            subs.append((k, v, True))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v, many in subs:
        if many:
            for item in v:
                sub = toml_table_lines(f"{name}.{k}", item)
                lines += ["", "[" + sub[0] + "]"] + sub[1:]
        else:
            lines += [""] + toml_table_lines(f"{name}.{k}", v)
    return lines


def effectiveness_matrix(motors: tuple[Motor, ...] | list[Motor], kT: float, kQ: float) -> np.ndarray:
    """B from geometry, shape (3, n), N m per (rad/s)^2 (eq 5; docs/paper.md, section 1).

    Column i is ``[-y_i kT, x_i kT, +kQ (ccw) | -kQ (cw)]``.
    """
    B = np.zeros((3, len(motors)))
    for i, m in enumerate(motors):
        B[0, i] = -m.y_m * kT
        B[1, i] = m.x_m * kT
        B[2, i] = kQ if m.spin == "ccw" else -kQ
    return B


def preset_motors(preset: str, arm_length_m: float) -> tuple[Motor, ...]:
    """Motors of a named preset at arm length ``arm_length_m``; servo i = motor i."""
    try:
        layout = PRESETS[preset]
    except KeyError:
        near = [p for p in PRESETS if p.startswith(f"{str(preset).lower()}-")] or \
            difflib.get_close_matches(str(preset).lower(), list(PRESETS), n=1, cutoff=0.6)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise VehicleError(
            f"key 'frame.preset': unknown preset {preset!r}{hint}; choose one of {', '.join(PRESETS)}"
        ) from None
    motors = []
    for i, (angle_deg, spin) in enumerate(layout):
        a = math.radians(angle_deg)
        # Angle clockwise from forward seen from above: x = cos, y = sin (FRD).
        x = round(arm_length_m * math.cos(a), 12)
        y = round(arm_length_m * math.sin(a), 12)
        motors.append(Motor(x_m=x, y_m=y, spin=spin, servo=i + 1))
    return tuple(motors)


def _unit_layout(layout: tuple[tuple[float, str], ...]) -> list[tuple[float, float, str]]:
    out = []
    for angle_deg, spin in layout:
        a = math.radians(angle_deg)
        out.append((math.cos(a), math.sin(a), spin))
    return out


def match_layout(motors, presets: Iterable[str] | None = None,
                 tol: float = 0.02) -> tuple[str, tuple[int, ...]] | None:
    """The preset whose layout ``motors`` are, at any arm length, and the numbering map.

    Returns ``(preset, perm)`` where motor ``i`` sits where the preset's motor
    ``perm[i]`` (0-based) sits, with the same spin; None if no preset matches.
    Positions are compared after scaling both to a farthest rotor at 1, within
    ``tol``.  A preset in which the motors keep their own numbers (``perm`` the
    identity) wins over one that renumbers them; otherwise the first in
    :data:`PRESETS` order.  ``presets`` limits the search.
    """
    motors = tuple(motors)
    n = len(motors)
    if n == 0:
        return None
    r = max(math.hypot(m.x_m, m.y_m) for m in motors)
    if r <= 0:
        return None
    pts = [(m.x_m / r, m.y_m / r, m.spin) for m in motors]
    names = list(PRESETS) if presets is None else list(presets)
    first: tuple[str, tuple[int, ...]] | None = None
    for name in names:
        layout = PRESETS[name]
        if len(layout) != n:
            continue
        ref = _unit_layout(layout)
        perm = []
        used = set()
        for x, y, spin in pts:
            hit = next((j for j, (rx, ry, rs) in enumerate(ref)
                        if j not in used and rs == spin and math.hypot(rx - x, ry - y) <= tol), None)
            if hit is None:
                break
            used.add(hit)
            perm.append(hit)
        else:
            p = tuple(perm)
            if p == tuple(range(n)):
                return name, p
            if first is None:
                first = (name, p)
    return first


# ------------------------------------------------------------------- loading
#: Every key the vehicle file format knows, per table ("" = top level).
SCHEMA: dict[str, tuple[str, ...]] = {
    "": ("name", "mass_kg", "frame", "inertia", "rotor", "esc", "calibration"),
    "frame": ("preset", "arm_length_m", "motor", "servo", "name"),
    "frame.motor": ("x_m", "y_m", "spin", "servo"),
    "inertia": ("ixx", "iyy", "izz"),
    "rotor": ("thrust_coeff", "torque_coeff", "omega_max_rad_s", "time_constant_s"),
    "esc": ("pwm_min", "pwm_max", "spin_min", "spin_max", "thrust_expo", "batt_voltage_max", "batt_voltage_min"),
}
_TABLES = {"frame", "inertia", "rotor", "esc", "frame.motor"}


def _dotted(table: str, key: str) -> str:
    return f"{table}.{key}" if table else key


def _show(table: str, key: str) -> str:
    """How an error names a key: [esc] for a table, 'rotor.time_constant_s' for a value."""
    d = _dotted(table, key)
    return f"[{d}]" if d in _TABLES else f"'{d}'"


def _suggest(table: str, key: str, path: str) -> str | None:
    """The closest valid key to an unknown ``key`` in ``table`` (difflib), as an error shows it."""
    here = {k.lower(): k for k in SCHEMA[table]}
    hit = difflib.get_close_matches(key.lower(), list(here), n=1, cutoff=0.6)
    if hit:
        k = here[hit[0]]
        return f"[{_dotted(path, k)}]" if _dotted(table, k) in _TABLES else f"'{_dotted(path, k)}'"
    # a valid key in the wrong table (e.g. time_constant_s at the top level)
    everywhere = {k.lower(): (t, k) for t, keys in SCHEMA.items() for k in keys if t != table}
    hit = difflib.get_close_matches(key.lower(), list(everywhere), n=1, cutoff=0.8)
    if hit:
        return _show(*everywhere[hit[0]])
    return None


def _check_keys(tbl: dict, table: str, source: str, path: str | None = None) -> None:
    path = table if path is None else path
    for key in tbl:
        if key in SCHEMA[table]:
            continue
        is_table = isinstance(tbl[key], dict)
        shown = f"[{_dotted(path, key)}]" if is_table else f"'{_dotted(path, key)}'"
        s = _suggest(table, key, path)
        hint = f" (did you mean {s}?)" if s else \
            f"; valid keys{' in [' + path + ']' if path else ''}: {', '.join(SCHEMA[table])}"
        raise VehicleError(f"vehicle {source}: unknown {'table' if is_table else 'key'} {shown}{hint}")


def check_vehicle_keys(data: dict, source: str = "<dict>") -> None:
    """Raise :class:`VehicleError` naming the first unknown key and the closest valid one."""
    _check_keys(data, "", source)
    for t in ("frame", "inertia", "rotor", "esc"):
        if isinstance(data.get(t), dict):
            _check_keys(data[t], t, source)
    motors = data.get("frame", {}).get("motor") if isinstance(data.get("frame"), dict) else None
    if isinstance(motors, list):
        for i, m in enumerate(motors):
            if isinstance(m, dict):
                _check_keys(m, "frame.motor", source, path=f"frame.motor[{i}]")


def _where(source: str, key: str) -> str:
    return f"vehicle {source}: key '{key}'"


def _number(tbl: dict, key: str, path: str, source: str, *, default: Any = None,
            positive: bool = False, minimum: float | None = None,
            maximum: float | None = None) -> float:
    if key not in tbl:
        if default is None:
            raise VehicleError(f"{_where(source, path)} is missing")
        return float(default)
    v = tbl[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise VehicleError(f"{_where(source, path)} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise VehicleError(f"{_where(source, path)} must be > 0, got {v!r}")
    if minimum is not None and v < minimum:
        raise VehicleError(f"{_where(source, path)} must be >= {minimum}, got {v!r}")
    if maximum is not None and v > maximum:
        raise VehicleError(f"{_where(source, path)} must be <= {maximum}, got {v!r}")
    return float(v)


def _table(data: dict, key: str, source: str, required: bool = True) -> dict:
    if key not in data:
        if required:
            raise VehicleError(f"vehicle {source}: table [{key}] is missing")
        return {}
    t = data[key]
    if not isinstance(t, dict):
        raise VehicleError(f"{_where(source, key)} must be a table, got {type(t).__name__}")
    return t


def _given_keys(data: dict) -> frozenset[str]:
    """Dotted keys a parsed vehicle file gives explicitly (``Vehicle.given``)."""
    out = {k for k in data if not isinstance(data[k], dict)}
    for t in ("frame", "inertia", "rotor", "esc"):
        tbl = data.get(t)
        if isinstance(tbl, dict):
            out.add(t)
            out |= {f"{t}.{k}" for k in tbl}
    frame = data.get("frame")
    if isinstance(frame, dict):
        if "preset" in frame or "motor" in frame:
            out.add("frame.geometry")
        motors = frame.get("motor")
        if "servo" in frame or (isinstance(motors, list) and any(isinstance(m, dict) and "servo" in m
                                                                 for m in motors)):
            out.add("frame.servo")
    return frozenset(out)


def vehicle_from_dict(data: dict, source: str = "<dict>", *, origin: str = "file") -> Vehicle:
    """Build and validate a :class:`Vehicle` from parsed TOML; errors name the key.

    ``origin`` becomes ``Vehicle.source`` ("file", or "default" for the built-in
    default).  A missing ``mass_kg`` is None (unknown), never assumed.
    """
    if not isinstance(data, dict):
        raise VehicleError(f"vehicle {source}: not a table of keys")
    check_vehicle_keys(data, source)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise VehicleError(f"{_where(source, 'name')} must be a non-empty string")
    frame = _table(data, "frame", source)
    frame_name = frame.get("name")
    if frame_name is not None and (not isinstance(frame_name, str) or not frame_name):
        raise VehicleError(f"{_where(source, 'frame.name')} must be a non-empty string")
    preset = frame.get("preset")
    arm = None
    if "arm_length_m" in frame:
        arm = _number(frame, "arm_length_m", "frame.arm_length_m", source, positive=True)
    if "motor" in frame:
        if preset is not None:
            raise VehicleError(f"{_where(source, 'frame.preset')}: give a preset or [[frame.motor]] entries, not both")
        raw = frame["motor"]
        if not isinstance(raw, list) or len(raw) < 4:
            raise VehicleError(f"{_where(source, 'frame.motor')} needs 4 or more [[frame.motor]] entries")
        motors = []
        for i, m in enumerate(raw):
            p = f"frame.motor[{i}]"
            if not isinstance(m, dict):
                raise VehicleError(f"{_where(source, p)} must be a table")
            x = _number(m, "x_m", p + ".x_m", source)
            y = _number(m, "y_m", p + ".y_m", source)
            spin = m.get("spin")
            if spin not in ("cw", "ccw"):
                raise VehicleError(f"{_where(source, p + '.spin')} must be \"cw\" or \"ccw\", got {spin!r}")
            servo = m.get("servo", i + 1)
            if isinstance(servo, bool) or not isinstance(servo, int) or not 1 <= servo <= 16:
                raise VehicleError(f"{_where(source, p + '.servo')} must be an integer 1..16, got {servo!r}")
            motors.append(Motor(x, y, spin, servo))
        servos = [m.servo for m in motors]
        if len(set(servos)) != len(servos):
            raise VehicleError(f"{_where(source, 'frame.motor.servo')}: two motors share a servo channel")
        motors_t = tuple(motors)
    else:
        if preset is None:
            raise VehicleError(f"{_where(source, 'frame.preset')} is missing (or give [[frame.motor]] entries)")
        if not isinstance(preset, str):
            raise VehicleError(f"{_where(source, 'frame.preset')} must be a string")
        if arm is None:
            raise VehicleError(f"{_where(source, 'frame.arm_length_m')} is missing (needed with a preset)")
        motors_t = preset_motors(preset, arm)
        servo_map = frame.get("servo")
        if servo_map is not None:  # optional list: servo channel of motor i
            if (not isinstance(servo_map, list) or len(servo_map) != len(motors_t)
                    or not all(isinstance(s, int) and 1 <= s <= 16 for s in servo_map)
                    or len(set(servo_map)) != len(servo_map)):
                raise VehicleError(f"{_where(source, 'frame.servo')} must list {len(motors_t)} distinct channels 1..16")
            motors_t = tuple(replace(m, servo=s) for m, s in zip(motors_t, servo_map))
    inertia = _table(data, "inertia", source)
    rotor = _table(data, "rotor", source)
    esc_t = _table(data, "esc", source, required=False)
    calibration = None
    if "calibration" in data:
        calibration = check_calibration_table(_table(data, "calibration", source), source, len(motors_t))
        if origin == "file":
            origin = "calibration"
    esc = EscMap(
        pwm_min=_number(esc_t, "pwm_min", "esc.pwm_min", source, default=1000, minimum=0),
        pwm_max=_number(esc_t, "pwm_max", "esc.pwm_max", source, default=2000, positive=True),
        spin_min=_number(esc_t, "spin_min", "esc.spin_min", source, default=0.15, minimum=0, maximum=1),
        spin_max=_number(esc_t, "spin_max", "esc.spin_max", source, default=0.95, minimum=0, maximum=1),
        thrust_expo=_number(esc_t, "thrust_expo", "esc.thrust_expo", source, default=0.65, minimum=-1, maximum=1),
        batt_voltage_max=_number(esc_t, "batt_voltage_max", "esc.batt_voltage_max", source, default=0.0,
                                 minimum=0),
        batt_voltage_min=_number(esc_t, "batt_voltage_min", "esc.batt_voltage_min", source, default=0.0,
                                 minimum=0),
    )
    if esc.pwm_max <= esc.pwm_min:
        raise VehicleError(f"{_where(source, 'esc.pwm_max')} must be greater than esc.pwm_min")
    if esc.spin_max <= esc.spin_min:
        raise VehicleError(f"{_where(source, 'esc.spin_max')} must be greater than esc.spin_min")
    return Vehicle(
        name=name,
        motors=motors_t,
        ixx=_number(inertia, "ixx", "inertia.ixx", source, positive=True),
        iyy=_number(inertia, "iyy", "inertia.iyy", source, positive=True),
        izz=_number(inertia, "izz", "inertia.izz", source, positive=True),
        thrust_coeff=_number(rotor, "thrust_coeff", "rotor.thrust_coeff", source, positive=True),
        torque_coeff=_number(rotor, "torque_coeff", "rotor.torque_coeff", source, positive=True),
        omega_max_rad_s=_number(rotor, "omega_max_rad_s", "rotor.omega_max_rad_s", source, positive=True),
        time_constant_s=_number(rotor, "time_constant_s", "rotor.time_constant_s", source, default=0.0, minimum=0, maximum=1.0),
        esc=esc,
        mass_kg=_number(data, "mass_kg", "mass_kg", source, positive=True) if "mass_kg" in data else None,
        preset=preset,
        arm_length_m=arm,
        frame_name=frame_name,
        hover_thrust=(float(calibration["hover_thrust"]) if calibration is not None and "mass_kg" not in data
                      and "hover_thrust" in calibration else None),
        source=origin,
        given=_given_keys(data),
        calibration=calibration,
    )


def load_vehicle(spec: str | Path | None = None) -> Vehicle:
    """A built-in vehicle by name, or a TOML file by path. ``None`` gives the default.

    ``Vehicle.source`` is "default" for ``None`` and "file" for anything given.

    Raises :class:`VehicleError` with one line naming the key on any problem.
    """
    origin = "default" if spec is None else "file"
    if spec is None:
        spec = DEFAULT_VEHICLE
    spec_s = str(spec)
    if spec_s in BUILTIN_VEHICLES:
        text = resources.files("mavfdi").joinpath(f"vehicles/{spec_s}.toml").read_text()
        return vehicle_from_dict(tomllib.loads(text), source=spec_s, origin=origin)
    path = Path(spec_s)
    if not path.exists():
        raise VehicleError(
            f"vehicle {spec_s!r}: no such file and not a built-in name ({', '.join(BUILTIN_VEHICLES)})"
        )
    if path.is_dir():
        raise VehicleError(f"vehicle {spec_s!r} is a directory, not a TOML file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise VehicleError(f"vehicle {spec_s!r} is not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise VehicleError(f"vehicle {spec_s!r} is not valid TOML: {exc}") from None
    return vehicle_from_dict(data, source=str(path))
