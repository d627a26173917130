"""Vehicle model: frame geometry, effectiveness matrix B, inertia, ESC map.

Conventions (NOTES.md section 1):

* Body frame is MAVLink FRD: x forward, y right, z down. Thrust acts along -z.
* Rotor input ``u_omega2`` is Omega^2 in (rad/s)^2, one entry per motor.
* Torque from motor i with position (x_i, y_i), thrust coefficient kT and
  torque coefficient kQ (derived from geometry, NOTES.md erratum "conventions")::

      roll  = -y_i * kT
      pitch = +x_i * kT
      yaw   = +kQ if the rotor spins counter-clockwise seen from above, else -kQ

  so that ``tau = B @ u`` in N m (eq 5, ``J w' = -w x Jw + B F u + dM``).

* The ``paper`` vehicle uses the paper's printed "+" frame B as its definition
  (motor 1 rear CW, 2 right CCW, 3 front CW, 4 left CCW); the geometry below
  reproduces it exactly, and a test checks that against the printed matrix.

The TOML format is pinned (issue "Core"); keys may be added, never renamed.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import VehicleError

#: Presets: per motor (angle of the arm in degrees clockwise from forward seen
#: from above, spin).  Motor order is the autopilot's motor numbering.
PRESETS: dict[str, tuple[tuple[float, str], ...]] = {
    # The paper's "+" frame as printed (NOTES.md section 1): 1 rear, 2 right,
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
}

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
    """

    pwm_min: float = 1000.0
    pwm_max: float = 2000.0
    spin_min: float = 0.15
    spin_max: float = 0.95
    thrust_expo: float = 0.65

    def pwm_to_thrust_fraction(self, pwm: np.ndarray) -> np.ndarray:
        """PWM (us) -> thrust fraction T in [0, 1] of full thrust (any shape)."""
        pwm = np.asarray(pwm, dtype=float)
        a = (pwm - self.pwm_min) / (self.pwm_max - self.pwm_min)
        r = np.clip((a - self.spin_min) / (self.spin_max - self.spin_min), 0.0, 1.0)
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


@dataclass(frozen=True)
class Vehicle:
    """Everything mavfdi needs to know about one multirotor.

    Attributes are SI: inertia in kg m^2, coefficients per (rad/s)^2, lengths in m.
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
    mass_kg: float = 1.6
    preset: str | None = None
    arm_length_m: float | None = None

    # ------------------------------------------------------------------ model
    @property
    def n_motors(self) -> int:
        return len(self.motors)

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

    def pwm_to_omega2(self, pwm: np.ndarray) -> np.ndarray:
        """PWM (us), shape (..., n) -> u = Omega^2 in (rad/s)^2, same shape."""
        return self.omega_max_rad_s**2 * self.esc.pwm_to_thrust_fraction(pwm)

    def omega2_to_pwm(self, omega2: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`pwm_to_omega2` (ArduPilot's forward map)."""
        return self.esc.thrust_fraction_to_pwm(np.asarray(omega2) / self.omega_max_rad_s**2)

    def hover_omega2(self, g: float = 9.80665) -> float:
        """Omega^2 per rotor that holds the mass in hover, (rad/s)^2."""
        return self.mass_kg * g / (self.n_motors * self.thrust_coeff)

    def with_esc(self, **changes: float) -> "Vehicle":
        """A copy with some ESC values replaced (e.g. from MOT_* parameters)."""
        return replace(self, esc=replace(self.esc, **changes))

    # -------------------------------------------------------------- TOML out
    def to_toml(self) -> str:
        """The vehicle in the pinned TOML format (explicit motors, so any frame round-trips)."""
        lines = [f'name = "{self.name}"', f"mass_kg = {self.mass_kg!r}", "", "[frame]"]
        if self.preset is not None:
            lines.append(f'# derived from preset "{self.preset}"')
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
            "",
        ]
        return "\n".join(lines)


def effectiveness_matrix(motors: tuple[Motor, ...] | list[Motor], kT: float, kQ: float) -> np.ndarray:
    """B from geometry, shape (3, n), N m per (rad/s)^2 (eq 5; NOTES.md section 1).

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
        raise VehicleError(
            f"key 'frame.preset': unknown preset {preset!r}; choose one of {', '.join(PRESETS)}"
        ) from None
    motors = []
    for i, (angle_deg, spin) in enumerate(layout):
        a = math.radians(angle_deg)
        # Angle clockwise from forward seen from above: x = cos, y = sin (FRD).
        x = round(arm_length_m * math.cos(a), 12)
        y = round(arm_length_m * math.sin(a), 12)
        motors.append(Motor(x_m=x, y_m=y, spin=spin, servo=i + 1))
    return tuple(motors)


# ------------------------------------------------------------------- loading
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


def vehicle_from_dict(data: dict, source: str = "<dict>") -> Vehicle:
    """Build and validate a :class:`Vehicle` from parsed TOML; errors name the key."""
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise VehicleError(f"{_where(source, 'name')} must be a non-empty string")
    frame = _table(data, "frame", source)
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
    esc = EscMap(
        pwm_min=_number(esc_t, "pwm_min", "esc.pwm_min", source, default=1000, minimum=0),
        pwm_max=_number(esc_t, "pwm_max", "esc.pwm_max", source, default=2000, positive=True),
        spin_min=_number(esc_t, "spin_min", "esc.spin_min", source, default=0.15, minimum=0, maximum=1),
        spin_max=_number(esc_t, "spin_max", "esc.spin_max", source, default=0.95, minimum=0, maximum=1),
        thrust_expo=_number(esc_t, "thrust_expo", "esc.thrust_expo", source, default=0.65, minimum=-1, maximum=1),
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
        mass_kg=_number(data, "mass_kg", "mass_kg", source, default=1.6, positive=True),
        preset=preset,
        arm_length_m=arm,
    )


def load_vehicle(spec: str | Path | None = None) -> Vehicle:
    """A built-in vehicle by name, or a TOML file by path. ``None`` gives the default.

    Raises :class:`VehicleError` with one line naming the key on any problem.
    """
    if spec is None:
        spec = DEFAULT_VEHICLE
    spec_s = str(spec)
    if spec_s in BUILTIN_VEHICLES:
        text = resources.files("mavfdi").joinpath(f"vehicles/{spec_s}.toml").read_text()
        return vehicle_from_dict(tomllib.loads(text), source=spec_s)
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
