"""Larger simulated frames: a hexa and octas on the 450's rotors, for tests and benchmarks.

The built-in vehicle files (:mod:`mavfdi.vehicle`) are quads.  These frames
put ArduPilot's hexa-x, octa-x and octa-quad-x layouts on the same motors and
propellers as ``quad-x-450`` (kT, kQ, Omega_max, 20 ms lag), with mass and
inertia scaled so that each hovers near 570 rad/s as the quad does.  They are
what ``tests/test_sim_plant.py`` flies, given a name here so that the
accuracy benchmark can fly them too.
"""

from __future__ import annotations

from ..vehicle import BUILTIN_VEHICLES, Vehicle, load_vehicle, vehicle_from_dict

#: name -> (ArduPilot preset, mass kg, arm m, Ixx = Iyy kg m^2, Izz kg m^2)
SIM_FRAMES = {
    "hexa-x": ("hexa-x-ardupilot", 2.4, 0.275, 0.03, 0.055),
    "octa-x": ("octa-x-ardupilot", 3.2, 0.33, 0.05, 0.09),
    "octa-quad-x": ("octa-quad-x-ardupilot", 3.2, 0.25, 0.04, 0.07),
}


def frame_vehicle(name: str) -> Vehicle:
    """A built-in vehicle (``quad-x-450`` ...) or one of :data:`SIM_FRAMES` by name."""
    if name in BUILTIN_VEHICLES:
        return load_vehicle(name)
    if name not in SIM_FRAMES:
        raise ValueError(f"unknown frame {name!r}: one of {', '.join(BUILTIN_VEHICLES + tuple(SIM_FRAMES))}")
    preset, mass, arm, ixx, izz = SIM_FRAMES[name]
    return vehicle_from_dict({
        "name": name, "mass_kg": mass, "frame": {"preset": preset, "arm_length_m": arm},
        "inertia": {"ixx": ixx, "iyy": ixx, "izz": izz},
        "rotor": {"thrust_coeff": 1.2e-5, "torque_coeff": 2.0e-7, "omega_max_rad_s": 1100,
                  "time_constant_s": 0.02}})
