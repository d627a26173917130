"""The built-in simulated vehicle: plant, controller, manoeuvres and MAVLink emitter.

The plant (:mod:`mavfdi.sim.plant`) is pure numpy (numba-compiled when
available) and is the truth source for tests and benchmarks; the emitter
(:mod:`mavfdi.sim.emitter`) turns it into MAVLink through :mod:`mavfdi.mavlink`.
"""

# mavfdi.jit first: it names the shared numba cache (~/.cache/mavfdi/numba-<hash>), and a
# numba function takes its cache's place when it is decorated.  Imported after the
# controller, the simulator's functions cached beside their sources instead, where the
# selftest's warm-up (which imports mavfdi.jit first) never put them: the simulator child
# of a first run compiled them again, inside the selftest's start-up timeout.
from .. import jit as _jit  # noqa: F401,E402  (isort: keep first)
from .controller import ControllerGains
from .manoeuvres import MANOEUVRES, Manoeuvre
from .plant import Plant, SimConfig, SimResult, TrueParams, quat_to_euler, simulate_flight

__all__ = ["ControllerGains", "MANOEUVRES", "Manoeuvre", "Plant", "SimConfig", "SimResult",
           "TrueParams", "quat_to_euler", "simulate_flight"]
