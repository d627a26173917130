"""The built-in simulated vehicle: plant, controller, manoeuvres and MAVLink emitter.

The plant (:mod:`mavfdi.sim.plant`) is pure numpy (numba-compiled when
available) and is the truth source for tests and benchmarks; the emitter
(:mod:`mavfdi.sim.emitter`) turns it into MAVLink through :mod:`mavfdi.mavlink`.
"""

from .controller import ControllerGains
from .manoeuvres import MANOEUVRES, Manoeuvre
from .plant import Plant, SimConfig, SimResult, TrueParams, quat_to_euler, simulate_flight

__all__ = ["ControllerGains", "MANOEUVRES", "Manoeuvre", "Plant", "SimConfig", "SimResult",
           "TrueParams", "quat_to_euler", "simulate_flight"]
