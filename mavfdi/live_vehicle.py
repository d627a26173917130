"""The vehicle model of a live vehicle, from its parameters as they arrive.

Shared by the live monitor (:mod:`mavfdi.live`) and the MAVProxy module
(:mod:`mavfdi.mavproxy`); no MAVLink here, only the parameters a
:class:`~mavfdi.mavlink.VehicleStream` has collected (PARAM_VALUE) and its
"Frame:" texts (STATUSTEXT).

* :class:`VehicleModel` decides when the detector's vehicle changes: the
  vehicle is :func:`mavfdi.vehicle_params.vehicle_from_params` of the parameters
  over the user's vehicle file (or, without one, over nothing: the frame, motor
  numbering, outputs, ESC map and hover thrust all come from the parameters).
  A new model is built once the parameters have stopped changing for
  :data:`SETTLE_S` (a parameter download arrives one value at a time) and only
  while the vehicle is **disarmed**: a model is never swapped in flight.  A
  frame change seen while armed is announced once and applied at the next
  disarm.  One exception: a monitor that joins a vehicle already in flight,
  with no vehicle file, has only the built-in default as a placeholder; the
  first model the parameters give replaces it at once (the detector starts
  learning again), since flying a hexa's log through a quad's model would
  drop two of its motors for the whole flight.  A ``SERVOn_FUNCTION`` change while armed is not a new model at all:
  the command checks (:mod:`mavfdi.command_checks`) judge it as it happens
  (an output removed).  MOT_* and MOT_THST_HOVER changes reach the running
  detector as parameter samples and need no new model either.
* :class:`ParamRequests` paces the PARAM_REQUEST_READ the monitor may send
  (read-only: it asks for a value, it never sets one): only the parameters
  :func:`wanted_params` lists, each at most :data:`REQUEST_ATTEMPTS` times,
  :data:`REQUEST_RETRY_S` apart, :data:`REQUEST_PER_S` per second, and never one
  the vehicle has already sent.  An autopilot stays silent for a name it does
  not have (ArduPilot 4.x has no ``FRAME``), so that costs three requests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .samples import ArmedSample, ParamSample
from .vehicle import Vehicle, load_vehicle
from .vehicle_params import params_used, vehicle_from_params

#: Parameters stable this long (wall clock, s) before a new model is built.
SETTLE_S = 1.0
#: PARAM_REQUEST_READ pacing: per second, attempts per name, seconds between attempts.
REQUEST_PER_S = 20.0
REQUEST_ATTEMPTS = 3
REQUEST_RETRY_S = 3.0

#: What to ask an ArduPilot vehicle for (the frame, the motor outputs, the ESC map, the hover thrust).
ARDUPILOT_PARAMS = (("FRAME_CLASS", "FRAME_TYPE", "FRAME") + tuple(f"SERVO{n}_FUNCTION" for n in range(1, 17))
                    + ("MOT_PWM_MIN", "MOT_PWM_MAX", "MOT_SPIN_MIN", "MOT_SPIN_MAX", "MOT_THST_EXPO",
                       "MOT_THST_HOVER", "MOT_BAT_VOLT_MAX", "MOT_BAT_VOLT_MIN", "RC3_MIN", "RC3_MAX"))
#: What to ask a PX4 vehicle for (rotors 0..7, main outputs 1..8).
PX4_PARAMS = (("CA_ROTOR_COUNT",) + tuple(f"CA_ROTOR{i}_{k}" for i in range(8) for k in ("PX", "PY", "KM"))
              + tuple(f"PWM_MAIN_{k}{n}" for n in range(1, 9) for k in ("FUNC", "MIN", "MAX"))
              + ("THR_MDL_FAC", "MPC_THR_HOVER"))
#: HEARTBEAT autopilot value of PX4 (MAV_AUTOPILOT_PX4).
_PX4 = 12
#: The parameters whose change can change the model's geometry or outputs.
_FRAME_PREFIXES = ("FRAME", "SERVO", "CA_", "PWM_MAIN_FUNC")


def wanted_params(autopilot: int | None) -> tuple[str, ...]:
    """The parameters to ask a vehicle for, by its HEARTBEAT autopilot (PX4 or else ArduPilot's)."""
    return PX4_PARAMS if autopilot == _PX4 else ARDUPILOT_PARAMS


@dataclass
class ParamRequests:
    """Which of ``names`` to ask for now (see the module docstring)."""

    names: tuple[str, ...]
    attempts: dict = field(default_factory=dict)     # name -> requests sent
    last: dict = field(default_factory=dict)         # name -> wall time of the last request
    _budget: float = 0.0
    _t: float | None = None

    def due(self, have, now: float) -> list[str]:
        """Names to send a PARAM_REQUEST_READ for now; ``have``: the names heard already."""
        if self._t is None:
            self._t, self._budget = now, min(REQUEST_PER_S, 10.0)
        self._budget = min(REQUEST_PER_S, self._budget + (now - self._t) * REQUEST_PER_S)
        self._t = now
        out = []
        for name in self.names:
            if self._budget < 1.0:
                break
            n = self.attempts.get(name, 0)
            if name in have or n >= REQUEST_ATTEMPTS or (n and now - self.last[name] < REQUEST_RETRY_S):
                continue
            self.attempts[name] = n + 1
            self.last[name] = now
            self._budget -= 1.0
            out.append(name)
        return out

    def done(self, have) -> bool:
        """Every name heard (``have``) or asked for :data:`REQUEST_ATTEMPTS` times."""
        return all(n in have or self.attempts.get(n, 0) >= REQUEST_ATTEMPTS for n in self.names)


@dataclass
class StartTrimTeller:
    """When a live host (the monitor, the MAVProxy module) says the start-trim reading
    (:attr:`mavfdi.monitor.Detector.start_trim`): once per detector, after its first
    learning, and never the same motor twice (a new detector, after a model change,
    that names the motor again says nothing new)."""

    looked: bool = False             # this detector's reading was looked at
    motor: int | None = None         # the motor last said

    def news(self, trim: dict | None) -> dict | None:
        """The reading to say now (a WARNING), or None: not learned yet, looked at
        already, no motor, or the motor said before."""
        if self.looked or trim is None:
            return None
        self.looked = True
        if trim["motor"] is None or trim["motor"] == self.motor:
            return None
        self.motor = trim["motor"]
        return trim

    def new_detector(self) -> None:
        """A new detector learns, and reads its trim, afresh."""
        self.looked = False


def describe(vehicle: Vehicle) -> dict:
    """The model as the monitor reports it: name, frame, motors, from."""
    return {"name": vehicle.name, "frame": vehicle.frame, "motors": vehicle.n_motors, "from": vehicle.source}


@dataclass
class Change:
    """What :meth:`VehicleModel.check` found: a new model to apply now (``applied``) or
    one that waits for the next disarm."""

    vehicle: Vehicle
    applied: bool
    detail: str
    notes: list
    in_flight: bool = False        # applied while armed (it replaced the placeholder default)
    same: bool = False             # the parameters describe the model in use: it now comes from them,
                                   # nothing to rebuild (the placeholder default was the right frame)


class VehicleModel:
    """The detector's vehicle for one live vehicle: ``base`` (the user's vehicle, or None for
    the built-in default) completed or replaced by the vehicle's parameters."""

    def __init__(self, base: Vehicle | None = None) -> None:
        self.base = base if base is not None and base.source != "default" else None
        # the user's vehicle as given; the default without its mass (never assumed)
        self.vehicle = self.base if self.base is not None else vehicle_from_params({}, None)[0]
        self.detail = "vehicle file" if self.base is not None else \
            f"built-in default {load_vehicle(None).name} until the vehicle's frame parameters arrive"
        self._built = ({}, ())          # the parameters and texts the model was built from
        self._seen = -1                 # the stream's change counter at the last look
        self._since = 0.0               # when the parameters last changed (wall)
        self._deferred: tuple | None = None   # the key of a frame change announced as deferred
        self._looked: tuple | None = None     # (key, armed) last judged without a change
        self.placeholder = self.base is None  # the built-in default, until the parameters give a model

    def check(self, params: dict, texts, changes: int, armed: bool | None, now: float) -> Change | None:
        """Look at the vehicle's parameters (``changes``: the stream's change counter).
        Returns a :class:`Change` when the model changes now or a change must wait for
        a disarm (said once), else None."""
        if changes != self._seen:
            self._seen, self._since = changes, now
            return None
        if now - self._since < SETTLE_S:
            return None
        key = (dict(params), tuple(texts))
        if key == self._built or (key, bool(armed)) == self._looked:
            return None
        self._looked = (key, bool(armed))
        cand, notes = vehicle_from_params(params, self.base, texts)
        used = params_used(params, cand, notes, texts)
        if _same_model(cand, self.vehicle):
            self._built = key            # ESC and hover changes reach the detector as parameter samples
            if cand.source == "log parameters":
                was = self.placeholder or self.vehicle.source != "log parameters"
                self.placeholder = False
                self.vehicle, self.detail = cand, ", ".join(used)
                if was:                  # the model now comes from the parameters: say so
                    return Change(cand, True, self.detail, notes, same=True)
            return None
        in_flight = bool(armed) and self.placeholder and cand.source == "log parameters"
        if armed and not in_flight:
            frame_keys = {k: v for k, v in params.items() if k.startswith(_FRAME_PREFIXES) and
                          not k.startswith("SERVO")}
            built_frame = {k: v for k, v in self._built[0].items() if k.startswith(_FRAME_PREFIXES) and
                           not k.startswith("SERVO")}
            if frame_keys == built_frame and key[1] == self._built[1]:
                return None              # only SERVOn_FUNCTION moved in flight: the command checks judge it
            dkey = (tuple(sorted(frame_keys.items())), key[1])
            if dkey == self._deferred:
                return None
            self._deferred = dkey
            return Change(cand, False, ", ".join(used), notes)
        self._built, self._deferred = key, None
        self.placeholder = self.placeholder and cand.source != "log parameters"
        self.vehicle = cand
        self.detail = ", ".join(used) if cand.source == "log parameters" else (
            ("vehicle file" if self.base is not None else "built-in default (no frame in the parameters)")
            + (f"; from the parameters: {', '.join(used)}" if used else ""))
        return Change(cand, True, self.detail, notes, in_flight)


def _same_model(a: Vehicle, b: Vehicle) -> bool:
    """The same geometry, spins and outputs (ESC and hover may differ: they are applied live)."""
    return a.motors == b.motors and (a.ixx, a.iyy, a.izz, a.thrust_coeff, a.torque_coeff, a.omega_max_rad_s,
                                     a.time_constant_s) == (b.ixx, b.iyy, b.izz, b.thrust_coeff, b.torque_coeff,
                                                            b.omega_max_rad_s, b.time_constant_s)


def new_detector(vehicle: Vehicle, tuning, params: dict, armed: bool | None, t_s: float = 0.0):
    """A detector of ``vehicle`` that has heard the vehicle's parameters (MOT_*, hover,
    SERVOn_FUNCTION) and its armed state."""
    from .monitor import Detector

    det = Detector(vehicle, tuning, keep_history=False)
    for name, value in params.items():
        det.feed(ParamSample(t_s, name, value))
    if armed is not None:
        det.feed(ArmedSample(t_s, bool(armed)))
    return det


def model_line(vehicle: Vehicle, placeholder: bool, pending: str | None = None) -> str:
    """The model in a few words for a console (at most ~70 columns with a frame name):
    the built-in default until the parameters arrive, the parameters' model, or the user's
    file; ``pending``: a model that waits for the next disarm."""
    if pending is not None:
        return f"model {vehicle.frame} kept in flight; {pending} applies at the next disarm"
    if placeholder:
        return f"model {vehicle.name}, the built-in default, until the parameters arrive"
    if vehicle.source == "log parameters":
        return f"model {vehicle.frame}, {vehicle.n_motors} motors, from the vehicle's parameters"
    return f"model {vehicle.name} ({vehicle.frame}, {vehicle.n_motors} motors)"


def follow_model(model: VehicleModel, stream, detector, tuning, now: float):
    """One look of a live host (the monitor, the MAVProxy module) at a vehicle's
    parameters: None when the model stands, else ``(change, what, detector)``, with
    ``what`` the new model in words and ``detector`` the one to use from now on (a
    new one, which has heard the parameters and the armed state, when the change
    applies now; else, and when the parameters only confirm the model in use
    (``change.same``), the same)."""
    ch = model.check(stream.params, stream.texts, stream.changes, stream.armed, now)
    if ch is None:
        return None
    v = ch.vehicle
    what = f"{v.frame}, {v.n_motors} motors, from {v.source} ({ch.detail})"
    if ch.applied and not ch.same:
        last = detector.last
        detector = new_detector(v, tuning, stream.params, stream.armed, last.t_s if last is not None else 0.0)
    return ch, what, detector


__all__ = ["ARDUPILOT_PARAMS", "Change", "PX4_PARAMS", "ParamRequests", "REQUEST_ATTEMPTS", "SETTLE_S",
           "StartTrimTeller", "VehicleModel", "describe", "follow_model", "model_line", "new_detector",
           "wanted_params"]
