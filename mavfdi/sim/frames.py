"""Larger simulated frames: a hexa and octas on the 450's rotors, for tests and benchmarks.

The built-in vehicle files (:mod:`mavfdi.vehicle`) are quads.  These frames
put ArduPilot's hexa-x, octa-x and octa-quad-x layouts on the same motors and
propellers as ``quad-x-450`` (kT, kQ, Omega_max, 20 ms lag), with mass and
inertia scaled so that each hovers near 570 rad/s as the quad does.  They are
what ``tests/test_sim_plant.py`` flies, given a name here so that the
accuracy benchmark can fly them too.  Every other frame preset flies by its
name as well (:func:`frame_vehicle`), e.g. ``mavfdi simulate --vehicle y6b-ardupilot``.
"""

from __future__ import annotations

from ..vehicle import BUILTIN_VEHICLES, PRESETS, Vehicle, load_vehicle, vehicle_from_dict

#: name -> (ArduPilot preset, mass kg, arm m, Ixx = Iyy kg m^2, Izz kg m^2)
SIM_FRAMES = {
    "hexa-x": ("hexa-x-ardupilot", 2.4, 0.275, 0.03, 0.055),
    "octa-x": ("octa-x-ardupilot", 3.2, 0.33, 0.05, 0.09),
    "octa-quad-x": ("octa-quad-x-ardupilot", 3.2, 0.25, 0.04, 0.07),
}


#: Arm length by the number of arms (distinct rotor positions) of a frame, m.
_ARM_M = {3: 0.25, 4: 0.225, 6: 0.275, 8: 0.33, 10: 0.36, 12: 0.38}


def frame_preset(name: str) -> str | None:
    """The frame preset ``name`` means: a preset ("hexa-plus-ardupilot") or an ArduPilot
    frame without the suffix ("hexa-plus"); None for anything else."""
    if name in PRESETS:
        return name
    return f"{name}-ardupilot" if f"{name}-ardupilot" in PRESETS else None


def frame_vehicle(name: str) -> Vehicle:
    """A built-in vehicle (``quad-x-450`` ...), one of :data:`SIM_FRAMES`, or any frame
    preset by name ("hexa-plus-ardupilot", or "hexa-plus" for ArduPilot's).

    A preset without an entry in :data:`SIM_FRAMES` flies on the 450's motors and
    propellers with 0.4 kg per rotor (so every frame hovers near 570 rad/s), the
    arm length of a frame with that many arms (:data:`_ARM_M`) and the quad's
    inertia scaled by mass and arm squared (Izz = 1.76 Ixx, as the quad's)."""
    if name in BUILTIN_VEHICLES:
        return load_vehicle(name)
    preset = frame_preset(name)
    if name not in SIM_FRAMES and preset is None:
        raise ValueError(f"unknown frame {name!r}: one of {', '.join(BUILTIN_VEHICLES + tuple(SIM_FRAMES))}, "
                         f"or a frame preset ({', '.join(p for p in PRESETS if p.endswith('-ardupilot'))})")
    if name not in SIM_FRAMES:
        n = len(PRESETS[preset])
        arms = len({round(a % 360.0, 3) for a, _ in PRESETS[preset]})
        arm = _ARM_M.get(arms, 0.3)
        mass = round(0.4 * n, 3)
        ixx = round(0.0165 * (mass / 1.6) * (arm / 0.225) ** 2, 5)
        return vehicle_from_dict({
            "name": name, "mass_kg": mass, "frame": {"preset": preset, "arm_length_m": arm},
            "inertia": {"ixx": ixx, "iyy": ixx, "izz": round(1.76 * ixx, 5)},
            "rotor": {"thrust_coeff": 1.2e-5, "torque_coeff": 2.0e-7, "omega_max_rad_s": 1100,
                      "time_constant_s": 0.02}})
    preset, mass, arm, ixx, izz = SIM_FRAMES[name]
    return vehicle_from_dict({
        "name": name, "mass_kg": mass, "frame": {"preset": preset, "arm_length_m": arm},
        "inertia": {"ixx": ixx, "iyy": ixx, "izz": izz},
        "rotor": {"thrust_coeff": 1.2e-5, "torque_coeff": 2.0e-7, "omega_max_rad_s": 1100,
                  "time_constant_s": 0.02}})
