"""mavfdi inside MAVProxy: ``module load mavfdi.mavproxy`` (or ``mavproxy.py --load-module mavfdi.mavproxy``).

MAVProxy's loader tries ``MAVProxy.modules.mavproxy_NAME`` first, then imports
NAME itself as a dotted path and calls its :func:`init` with MAVProxy's state;
so this file is an ordinary MAVProxy module that ships in the mavfdi package.
It registers as ``mavfdi.mavproxy`` (the name it was loaded by), so ``module
list``, ``module unload mavfdi.mavproxy`` and ``module reload mavfdi.mavproxy``
find it, and a second ``module load`` is refused as "already loaded".

What it does, on the messages MAVProxy receives from its master link(s):

* follows every multirotor vehicle it hears (one
  :class:`~mavfdi.monitor.Detector` per sysid; the same choice of vehicle as
  ``mavfdi monitor``: a multirotor MAV_TYPE from a real autopilot, one
  component per sysid, nothing before its first HEARTBEAT);
* prints each alert of a Detector on MAVProxy's console, with the same text and
  severity as the STATUSTEXT of ``mavfdi monitor`` (fault CRITICAL, suspect /
  ambiguous WARNING, cleared NOTICE), the severity first (``CRITICAL FDI: motor
  3 ...``, ``WARNING FDI: ...``: the text console shows no colours) and in the
  colours MAVProxy gives a vehicle's STATUSTEXT of that severity on the GUI
  console.  A CRITICAL that starts a fault (a new motor, or the first for 10 s)
  is spoken through MAVProxy's ``say`` where speech is on (``say`` prints it
  too); its refinements are only printed, so the speech queue is not flooded
  while f-hat converges;
* says ``WARNING FDI blind: gyro 4 Hz, servo 4 Hz (need >=10/5 Hz); to fix:
  ...`` (the stream parameters of ArduPilot or PX4, or ``fdi rates``) when the
  gyro or SERVO_OUTPUT_RAW stream is too slow for the detector -- MAVProxy's
  default ``streamrate`` of 4 Hz is -- and ``FDI: watching again ...`` once it
  is not; a vehicle that sends nothing at all is "link lost or vehicle silent"
  (:mod:`mavfdi.live_policy`, as ``mavfdi monitor`` says it);
* puts a status line on MAVProxy's GUI console (row 4; the text console has no
  status bar: use ``fdi status`` there);
* publishes f-hat as a MAVProxy message named ``FDI`` (fields ``f1`` .. ``fn``,
  ``fmin``, ``rotor``, ``alarm`` 0/1/2, ``blind`` 0/1, ``status``) at 10 Hz, so
  ``graph FDI.f1 FDI.f2 FDI.f3 FDI.f4`` plots it and ``status FDI`` shows it.
  MAVProxy's graph evaluates each expression over the master's per-vehicle
  message dict, and only when a packet of a type named in the expression
  reaches it; so the ``FDI`` object is stored in that dict (and in
  ``mpstate.status.msgs``) and handed to the other modules' ``mavlink_packet``
  as MAVProxy's link module does for real packets.  It is not a MAVLink
  message: it is never sent, logged or forwarded.

**The vehicle model** comes from the vehicle's parameters, as ``mavfdi
monitor``'s does (:mod:`mavfdi.live_vehicle`): the frame (FRAME_CLASS /
FRAME_TYPE, the "Frame:" STATUSTEXT), the motor outputs (SERVOn_FUNCTION), the
ESC map (MOT_*) and MOT_THST_HOVER, over the ``fdi vehicle FILE`` if one was
given.  The module asks the vehicle for nothing: it reads the parameters
MAVProxy itself holds (``mpstate.mav_param_by_sysid``, filled by MAVProxy's
parameter download, whether by PARAM_VALUE or by MAVFTP) and the PARAM_VALUE
messages that pass by.  A new model is applied while the vehicle is disarmed
(or at once when the module had only the built-in default for a vehicle it
joined in flight); a frame change in flight waits for the next disarm.

Commands::

    fdi status            one line per vehicle: status, f-hat, rates, alerts
    fdi vehicle FILE [SYSID]  vehicle model (TOML file or built-in name); restarts the detector(s)
    fdi rates HZ | off    ask the vehicle(s) for the gyro and SERVO_OUTPUT_RAW at HZ
    fdi send on | off     also send each alert as STATUSTEXT (default off, see below)
    fdi calibrate         not available yet

**Rates.**  ``fdi rates HZ`` sends MAV_CMD_SET_MESSAGE_INTERVAL through
MAVProxy's own master link (as MAVProxy, signed if MAVProxy signs it), again
while a stream is below 70 % of HZ, first after 3 s and then backing off to
30 s; after 3 requests in vain it says so (:mod:`mavfdi.live_policy`, the
same pacing as ``mavfdi monitor --request-rates``).
MAVProxy itself re-sends REQUEST_DATA_STREAM (all streams, ``streamrate``,
4 Hz by default) every 15 s, which resets those messages to 4 Hz; so when
``streamrate`` is below HZ, ``fdi rates`` sets it to -1 (MAVProxy stops
sending it; the other streams keep the rate they have) and says so.  ``set
streamrate N`` hands the rates back to MAVProxy; the module then stops asking
and says why, rather than fight it every 15 s.

**STATUSTEXT is off by default** because then nobody but the operator at this
MAVProxy sees the alerts.  With ``fdi send on`` each alert also goes out as
STATUSTEXT, as MAVProxy itself (its source system and component), rate-limited
like ``mavfdi monitor``'s (6 at once, then 2/s): to the vehicle on the master
link -- which shows it in its own logs and, by its own routing, may pass it to
every other ground station connected to it -- and to each of MAVProxy's
``--out`` outputs (MAVProxy forwards what its outputs send to the vehicle, but
nothing we send, so we write it to them ourselves).  Another ground station
may then pop it up (QGroundControl does for ERROR and worse), which is what
you want only once everybody knows where it comes from.

This module needs MAVProxy (GPLv3) and is imported only inside it; nothing
else in mavfdi imports it, and importing it without MAVProxy raises one
ImportError saying so.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from dataclasses import dataclass, field

try:
    from MAVProxy.modules.lib import mp_module
except ImportError:
    raise ImportError(
        "mavfdi.mavproxy is a MAVProxy module and MAVProxy is not installed; install it "
        "(pip install MAVProxy) and load the module inside MAVProxy with 'module load mavfdi.mavproxy'. "
        "The rest of mavfdi does not need MAVProxy.", name="MAVProxy") from None

from .alerts import Alert, start_trim_text
from .calibration_table import describe_line
from .errors import MavfdiError
from .live_vehicle import StartTrimTeller, VehicleModel, follow_model, model_line, new_detector
from .monitor import Detector
from .samples import GyroSample
from .tuning import Tuning
from .vehicle import DEFAULT_VEHICLE, Vehicle, load_vehicle


# The one place that names mavfdi's MAVLink layer (mavfdi.mavlink, and live.py
# which is built on it): re-point these two imports if that layer moves.
# mavfdi.mavlink leaves MAVProxy's pymavlink dialect alone (MAVProxy imported pymavlink first).
from .mavlink import (GYRO_PRIORITY, MULTIROTOR_TYPES, SERVO_MESSAGE, VehicleStream,  # noqa: E402
                      is_vehicle_heartbeat, message_from_pymavlink)
from .mavlink.stream import BATTERY_MESSAGE, ESC_MESSAGES, PARAMS_KEPT  # noqa: E402
from .mavlink.enums import MAV_SEVERITY as SEVERITY  # noqa: E402
from .live_policy import (FRESH_S, AlertQueue, BlindWatch, RateMeter, RateRequests, assess,  # noqa: E402
                          blind_fix, blind_text, interval_command)

#: What the module registers as: the name MAVProxy loads it by.
MODULE_NAME = "mavfdi.mavproxy"
#: The only message types it looks at (SYS_STATUS: the battery voltage, for
#: ArduPilot's battery voltage compensation of the thrust map; ESC_TELEMETRY_x_TO_y: the rotor speed).
WANTED = frozenset(GYRO_PRIORITY) | {SERVO_MESSAGE, "HEARTBEAT", "PARAM_VALUE", "STATUSTEXT", BATTERY_MESSAGE} \
    | frozenset(ESC_MESSAGES)
#: ``FDI`` values (graph, status) per vehicle, Hz.
VALUES_HZ = 10.0
#: Blind checks, rate requests, status line: every this many seconds.
CHECK_S = 0.5
#: A CRITICAL for the same motor is spoken again only after this many seconds.
SPEAK_REPEAT_S = 10.0
#: GUI console status row.
STATUS_ROW = 4
#: Console colours per MAV_SEVERITY, as MAVProxy prints a vehicle's STATUSTEXT.
_COLOURS = {0: ("white", "red"), 1: ("white", "red"), 2: ("white", "red"), 3: ("black", "orange"),
            4: ("black", "orange"), 5: ("black", "yellow"), 6: ("white", (0, 128, 0))}
#: Console prefix per severity: the text console shows no colour, so WARNING and CRITICAL
#: differ in their words too.
PREFIX = {"EMERGENCY": "EMERGENCY ", "ALERT": "ALERT ", "CRITICAL": "CRITICAL ", "ERROR": "ERROR ",
          "WARNING": "WARNING "}
_ALARM = {"suspect": 1, "ambiguous": 1, "fault": 2}
USAGE = "usage: fdi <status|vehicle FILE [SYSID]|rates HZ|off|send on|off|calibrate>"


class FdiValues:
    """One vehicle's f-hat as a MAVProxy "message" of type ``FDI`` (for graph and status).

    It quacks like a received pymavlink message (``get_type``,
    ``get_srcSystem``, ``get_fieldnames``, ``_timestamp`` ...), so MAVProxy's
    graph, ``status`` and tab completion take it.  It carries the vehicle's
    own (sysid, compid): a new component id would make other modules (param,
    for one) start tracking a component that does not exist.  It is not a
    MAVLink message and has no wire form.
    """

    def __init__(self, sysid: int, compid: int, t_wall: float, status: str, rotor: int, f_hat,
                 blind: bool) -> None:
        f = [float(x) for x in f_hat]
        names = [f"f{i + 1}" for i in range(len(f))]
        for n, v in zip(names, f):
            setattr(self, n, v)
        self.fmin = min(f) if f else 1.0
        self.rotor = int(rotor)
        self.alarm = _ALARM.get(status, 0)
        self.blind = int(bool(blind))
        self.status = status
        self._fieldnames = names + ["fmin", "rotor", "alarm", "blind", "status"]
        self._sysid = sysid
        self._compid = compid
        self._timestamp = t_wall
        self._instance_field = None
        self._instances = None

    def get_type(self) -> str:
        return "FDI"

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's names
        return self._sysid

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._compid

    def get_msgId(self) -> int:  # noqa: N802
        return -1

    def get_seq(self) -> int:
        return 0

    def get_signed(self) -> bool:
        return False

    def get_fieldnames(self) -> list[str]:
        return list(self._fieldnames)

    def to_dict(self) -> dict:
        return {"mavpackettype": "FDI", **{k: getattr(self, k) for k in self._fieldnames}}

    def __str__(self) -> str:
        def fmt(v):
            return f"{v:.3f}" if isinstance(v, float) else str(v)

        return "FDI {%s}" % ", ".join(f"{k} : {fmt(getattr(self, k))}" for k in self._fieldnames)


@dataclass
class Followed:
    """One followed vehicle (one sysid)."""

    sysid: int
    compid: int
    detector: Detector
    stream: VehicleStream
    model: str
    first_wall: float
    meter: RateMeter = field(default_factory=RateMeter)
    last_gyro_wall: float | None = None
    status: str | None = None
    alerts_seen: int = 0                                   # index into detector.alerts
    trim: StartTrimTeller = field(default_factory=StartTrimTeller)   # the start-trim WARNING, once
    alerts_shown: int = 0
    last_alert: Alert | None = None
    spoken: tuple | None = None                            # (rotor, t_wall) of the last spoken CRITICAL
    watch: BlindWatch = field(default_factory=BlindWatch)  # blind / silent, as said
    rates: RateRequests = field(default_factory=RateRequests)   # SET_MESSAGE_INTERVAL pacing
    last_heard_wall: float | None = None                   # anything from the vehicle, last
    autopilot: int = 0                                     # HEARTBEAT autopilot (the fix hint)
    texts_sent: int = 0
    vmodel: VehicleModel | None = None                     # the detector's vehicle, from the parameters

    @property
    def blind(self) -> str | None:
        """What is short ("gyro 4 Hz", "nothing heard 3 s") while blind or silent, else None."""
        return self.watch.why if self.watch.kind is not None else None


def _is_vehicle(mav_type: int, autopilot: int) -> bool:
    # the same test as LiveMonitor._is_vehicle
    return mav_type in MULTIROTOR_TYPES and is_vehicle_heartbeat(mav_type, autopilot)


class FDIModule(mp_module.MPModule):
    """The MAVProxy module (see the module docstring)."""

    def __init__(self, mpstate, vehicle: Vehicle | None = None, tuning: Tuning | None = None,
                 clock=time.time) -> None:
        super().__init__(mpstate, MODULE_NAME, "rotor thrust-loss detection (mavfdi)", multi_vehicle=True)
        self.clock = clock
        self.tuning = tuning or Tuning()
        self.model = vehicle                 # None: from the vehicle's parameters (the built-in default until then)
        self.model_name = self.model.name if vehicle is not None else "from each vehicle's parameters"
        if vehicle is not None and describe_line(vehicle):
            self.model_name += f", {describe_line(vehicle)}"
        self.models: dict[int, tuple[Vehicle, str]] = {}   # per-sysid overrides from 'fdi vehicle FILE SYSID'
        self.vehicles: dict[int, Followed] = {}
        self.rates_hz: float | None = None
        self.send_statustext = False
        now = clock()
        self.alerts = AlertQueue(6, 2.0, 3, now)         # STATUSTEXT out, with 'fdi send on'
        self.delivery_errors: Counter = Counter()        # module name -> exceptions on an FDI value
        self._streamrate_conflict = False
        self._next_values = now
        self._next_check = now
        self.add_command("fdi", self.cmd_fdi, "rotor thrust-loss detection (mavfdi)",
                         ["<status|rates|send|calibrate>", "vehicle (FILENAME)", "send <on|off>", "rates <off>"])
        self.console.writeln(f"FDI: mavfdi loaded, vehicle model {self.model_name}; 'fdi status', "
                             "'fdi vehicle FILE' for your vehicle, 'fdi rates 50' for fast enough streams")

    # ---------------------------------------------------------------- input
    def mavlink_packet(self, m) -> None:
        mtype = m.get_type()
        if mtype not in WANTED:
            return
        sysid = m.get_srcSystem()
        fv = self.vehicles.get(sysid)
        if fv is None:
            if mtype != "HEARTBEAT" or not _is_vehicle(int(m.type), int(m.autopilot)):
                return
            fv = self._follow(sysid, m.get_srcComponent(), int(m.autopilot))
        if m.get_srcComponent() != fv.compid:
            return
        msg = message_from_pymavlink(m, t_wall=self.clock())
        now = msg.t_wall
        fv.meter.tick(mtype, now)
        fv.last_heard_wall = now
        det = fv.detector
        for smp in fv.stream.feed_message(msg):
            if isinstance(smp, GyroSample):
                fv.last_gyro_wall = now
            step = det.feed(smp)
            if step is not None and step.status.value != fv.status:
                fv.status = step.status.value
                self._status_line()
                # a motor weak before the start (the baseline learns it as normal): once
                tr = fv.trim.news(det.start_trim)
                if tr is not None:
                    self._on_alert(fv, Alert(step.t_s, "WARNING", start_trim_text(tr), fv.status,
                                             tr["motor"], tr["f"]), now)
            alerts = det.alerts
            while fv.alerts_seen < len(alerts):
                self._on_alert(fv, alerts[fv.alerts_seen], now)
                fv.alerts_seen += 1
            if len(alerts) > 1000:  # a long flight: keep the list short (as LiveMonitor does)
                del alerts[:500]
                fv.alerts_seen -= 500

    def _model_for(self, sysid: int) -> tuple[Vehicle, str]:
        return self.models.get(sysid, (self.model, self.model_name))

    def _new_detector(self, sysid: int, stream: VehicleStream | None = None,
                      vmodel: VehicleModel | None = None) -> Detector:
        veh = vmodel.vehicle if vmodel is not None else (self._model_for(sysid)[0] or load_vehicle(DEFAULT_VEHICLE))
        # MOT_* parameters already heard still apply
        return new_detector(veh, self.tuning, stream.params if stream is not None else {}, None)

    def _follow(self, sysid: int, compid: int, autopilot: int = 0) -> Followed:
        base, name = self._model_for(sysid)
        vmodel = VehicleModel(base)
        fv = Followed(sysid=sysid, compid=compid, detector=self._new_detector(sysid, vmodel=vmodel),
                      stream=VehicleStream(sysid, compid),
                      model=model_line(vmodel.vehicle, True) if base is None else f"model {name}",
                      first_wall=self.clock(), vmodel=vmodel, autopilot=autopilot)
        self.vehicles[sysid] = fv
        self.console.writeln(f"FDI: following vehicle {sysid}:{compid} ({fv.model})")
        if self.rates_hz is not None:
            self._request_rates(fv, fv.first_wall)
        return fv

    # --------------------------------------------------------------- alerts
    def _tag(self, fv: Followed) -> str:
        return f"sysid {fv.sysid}: " if len(self.vehicles) > 1 else ""

    def _on_alert(self, fv: Followed, alert: Alert, now: float) -> None:
        fv.alerts_shown += 1
        fv.last_alert = alert
        text = self._tag(fv) + PREFIX.get(alert.severity, "") + alert.text
        if alert.severity == "CRITICAL" and (fv.spoken is None or fv.spoken[0] != alert.rotor
                                             or now - fv.spoken[1] >= SPEAK_REPEAT_S):
            fv.spoken = (alert.rotor, now)
            self._say(text, alert.severity)
        else:
            self._print(text, alert.severity)
        if alert.rotor == 0:  # cleared: the next fault is spoken at once
            fv.spoken = None
        if self.send_statustext:
            self.alerts.put(fv.sysid, alert)
            self._flush_statustext(now)
        self._status_line()

    def _print(self, text: str, severity: str) -> None:
        """A line on the console in the colours MAVProxy gives a vehicle's STATUSTEXT of that severity."""
        fg, bg = _COLOURS.get(SEVERITY.get(severity, 6), ("black", "white"))
        self.console.writeln(text, fg=fg, bg=bg)

    def _say(self, text: str, severity: str) -> None:
        """Spoken where speech is on (MAVProxy's ``say`` prints it too, without colour), else
        printed in the severity's colours."""
        if getattr(self.settings, "speech", 0):
            self.say(text)
        else:
            self._print(text, severity)

    def _flush_statustext(self, now: float) -> None:
        def send(sysid, alert):
            master = self.mpstate.master(sysid)
            if master is None:
                return False
            msg = master.mav.statustext_encode(SEVERITY[alert.severity], alert.text[:50].encode("utf-8"))
            master.mav.send(msg)  # to the vehicle, as MAVProxy (signed if MAVProxy signs)
            buf = msg.get_msgbuf()
            for out in self.mpstate.mav_outputs:  # MAVProxy forwards nothing we send: write it ourselves
                try:
                    out.write(buf)
                except OSError:
                    pass
            fv = self.vehicles.get(sysid)
            if fv is not None:
                fv.texts_sent += 1
            return True

        self.alerts.flush(now, send)

    # ------------------------------------------------------------- periodic
    def idle_task(self) -> None:
        now = self.clock()
        if now >= self._next_values:
            self._next_values = max(self._next_values + 1.0 / VALUES_HZ, now)
            for fv in list(self.vehicles.values()):
                self._publish_values(fv, now)
            if self.send_statustext:
                self._flush_statustext(now)
        if now >= self._next_check:
            self._next_check = max(self._next_check + CHECK_S, now)
            self._check_streamrate()
            for fv in list(self.vehicles.values()):
                self._check_blind(fv, now)
                self._request_rates(fv, now)
                self._pull_params(fv, now)
                self._check_model(fv, now)
            self._status_line()

    # -------------------------------------------------------- vehicle model
    def _pull_params(self, fv: Followed, now: float) -> None:
        """The vehicle parameters MAVProxy holds for this vehicle (its download, PARAM_VALUE or MAVFTP)."""
        by_sysid = getattr(self.mpstate, "mav_param_by_sysid", None) or {}
        held = by_sysid.get((fv.sysid, fv.compid))
        if not held:
            return
        st = fv.stream
        hdr = now - st.t0 if st.t0 is not None else 0.0
        for name in PARAMS_KEPT.intersection(held.keys()):
            try:
                value = float(held[name])
            except (TypeError, ValueError):
                continue
            for smp in st.feed_param(hdr, name, value):
                fv.detector.feed(smp)

    def _check_model(self, fv: Followed, now: float) -> None:
        found = follow_model(fv.vmodel, fv.stream, fv.detector, self.tuning, now)
        if found is None:
            return
        ch, what, det = found
        v = ch.vehicle
        if ch.applied and ch.same:       # the parameters confirm the model in use: it now comes from them
            fv.model = model_line(v, False)
            self.console.writeln(f"{self._tag(fv)}FDI: vehicle model {v.frame} from the parameters ({ch.detail})")
        elif ch.applied:
            fv.detector = det
            fv.alerts_seen = 0
            fv.status = None
            fv.trim.new_detector()
            fv.model = model_line(v, False)
            self.console.writeln(f"{self._tag(fv)}FDI: vehicle model {what}"
                                 + (" (applied in flight: only the built-in default was known)" if ch.in_flight
                                    else ""))
        else:
            fv.model = model_line(fv.detector.vehicle, False, pending=f"{v.frame}, {v.n_motors} motors")
            self.console.writeln(f"{self._tag(fv)}FDI: the parameters now describe {what}; the model "
                                 f"{fv.detector.vehicle.frame} is kept in flight and they apply at the next disarm")

    def _publish_values(self, fv: Followed, now: float) -> None:
        last = fv.detector.last
        if last is None or fv.last_gyro_wall is None or now - fv.last_gyro_wall > FRESH_S:
            return
        vals = FdiValues(fv.sysid, fv.compid, now, last.status.value, last.rotor, last.f_hat, fv.blind is not None)
        master = self.mpstate.master(fv.sysid)
        state = getattr(master, "sysid_state", None)
        if state is not None and fv.sysid in state:
            state[fv.sysid].messages["FDI"] = vals   # what graph evaluates FDI.f1 against
        st = self.mpstate.status
        st.msgs["FDI"] = vals
        st.msg_count["FDI"] = st.msg_count.get("FDI", 0) + 1
        target = self.settings.target_system
        for mod, _pm in list(self.mpstate.modules):
            if mod is self or not hasattr(mod, "mavlink_packet"):
                continue
            if not getattr(mod, "multi_vehicle", False) and fv.sysid != target:
                continue  # MAVProxy's own rule for a packet from another vehicle
            try:
                mod.mavlink_packet(vals)
            except Exception:  # noqa: BLE001 - another module's problem must not stop ours
                self.delivery_errors[getattr(mod, "name", "?")] += 1

    def _check_blind(self, fv: Followed, now: float) -> None:
        """Say once per change when the detector cannot see (:mod:`mavfdi.live_policy`)."""
        tn = self.tuning
        kind, why = assess(now, fv.first_wall, fv.last_heard_wall, fv.stream.gyro_source, fv.meter.rates(now),
                           tn.min_gyro_hz, tn.min_servo_hz, blind=fv.watch.kind == "slow")
        old = fv.watch.update(kind, why, now)
        if old is False:
            return
        tag = self._tag(fv)
        if kind == "slow":
            self._print(f"{tag}WARNING {blind_text(why, tn.min_gyro_hz, tn.min_servo_hz)}; "
                        + blind_fix(fv.autopilot, tn.min_gyro_hz, tn.min_servo_hz, self._rates_hint()), "WARNING")
        elif kind == "silent":
            self._print(f"{tag}WARNING FDI: {why} from the vehicle: link lost or vehicle silent", "WARNING")
        elif old == "silent":
            self.console.writeln(f"{tag}FDI: the vehicle is heard again")
        else:
            src = fv.stream.gyro_source
            self.console.writeln(f"{tag}FDI: watching again: gyro {fv.meter.rate(src, now):.0f} Hz, "
                                 f"servo {fv.meter.rate(SERVO_MESSAGE, now):.0f} Hz")

    def _rates_hint(self) -> str:
        sr = self.settings.streamrate
        if self.rates_hz is None:
            return "'fdi rates 50' asks the vehicle for more (SET_MESSAGE_INTERVAL)"
        if self._streamrate_conflict:
            return (f"MAVProxy's streamrate {sr} resets the rates every 15 s: "
                    f"'fdi rates {self.rates_hz:g}' again to take over")
        return f"FDI asks for {self.rates_hz:g} Hz and the vehicle has not followed"

    def _check_streamrate(self) -> None:
        sr = self.settings.streamrate
        conflict = self.rates_hz is not None and sr != -1 and sr < self.rates_hz
        if conflict and not self._streamrate_conflict:
            self.console.writeln(f"FDI: MAVProxy's streamrate is {sr} again: its REQUEST_DATA_STREAM every 15 s "
                                 f"resets the gyro and servo streams, so FDI stops asking for "
                                 f"{self.rates_hz:g} Hz ('fdi rates {self.rates_hz:g}' takes over again)")
        self._streamrate_conflict = conflict

    def wanted_messages(self, fv: Followed) -> list[str]:
        """Gyro and servo messages to ask for (:func:`mavfdi.live_policy.wanted_messages`)."""
        return fv.rates.wanted(fv.stream.gyro_source)

    def _request_rates(self, fv: Followed, now: float) -> None:
        hz = self.rates_hz
        if hz is None or self._streamrate_conflict or fv.watch.kind == "silent":
            return
        todo, news = fv.rates.due(fv.stream.gyro_source, fv.meter.rates(now), hz, now)
        for n in news:
            if n.kind == "still_low":
                self.console.writeln(f"{self._tag(fv)}FDI: the vehicle still sends {n.message} at {n.rate_hz:.0f} Hz "
                                     f"after {n.attempts} requests for {hz:g} Hz; asking again less often")
            else:
                # the module sees what the vehicle sends, not other ground stations' requests: no cause claimed
                self.console.writeln(f"{self._tag(fv)}FDI: the vehicle now sends {n.message} at {n.rate_hz:.0f} Hz; "
                                     "asking again")
        master = self.mpstate.master(fv.sysid)
        if not todo or master is None:
            return
        fv.rates.sent(todo, now)
        for name in todo:
            f = interval_command(name, hz, fv.rates.requests[name] - 1)
            master.mav.command_long_send(fv.sysid, fv.compid, f["command"], f["confirmation"], f["param1"],
                                         f["param2"], f["param3"], f["param4"], f["param5"], f["param6"],
                                         f["param7"])

    # ---------------------------------------------------------- status line
    def _state(self, fv: Followed) -> str:
        if fv.watch.kind is not None:
            return "stale" if fv.watch.kind == "silent" else "blind"
        st = fv.status or "waiting"
        last = fv.detector.last
        if st in _ALARM and last is not None and last.rotor:
            return f"{st} m{last.rotor} f={float(last.f_hat[last.rotor - 1]):.2f}"
        return st

    def _status_line(self) -> None:
        if not self.vehicles:
            text, colour = "FDI --", "grey"
        elif len(self.vehicles) == 1:
            fv = next(iter(self.vehicles.values()))
            text = f"FDI {self._state(fv)}"
            colour = self._colour(fv)
        else:
            text = "FDI " + " ".join(f"{s}:{self._state(fv)}" for s, fv in sorted(self.vehicles.items()))
            colours = [self._colour(fv) for fv in self.vehicles.values()]
            colour = next((c for c in ("red", "orange") if c in colours), colours[0])
        self.console.set_status("FDI", text, row=STATUS_ROW, fg=colour)

    @staticmethod
    def _colour(fv: Followed) -> str:
        if fv.status == "fault":
            return "red"
        if fv.blind is not None or fv.status in ("suspect", "ambiguous"):
            return "orange"
        return "green" if fv.status == "healthy" else "grey"

    # -------------------------------------------------------------- commands
    def cmd_fdi(self, args: list[str]) -> None:
        if not args:
            print(USAGE)
            return
        sub, rest = args[0], args[1:]
        if sub == "status":
            for line in self.status_lines():
                print(line)
        elif sub == "vehicle":
            self._cmd_vehicle(rest)
        elif sub == "rates":
            self._cmd_rates(rest)
        elif sub == "send":
            if rest and rest[0] in ("on", "off", "1", "0"):
                self.send_statustext = rest[0] in ("on", "1")
            print(f"FDI: STATUSTEXT out {'on' if self.send_statustext else 'off'}"
                  + (" (to the vehicle and every --out output, as MAVProxy)" if self.send_statustext else ""))
        elif sub == "calibrate":
            print("FDI: fdi calibrate is not available yet")
        else:
            print(USAGE)

    def status_lines(self) -> list[str]:
        now = self.clock()
        sr = self.settings.streamrate
        rates = f"asking {self.rates_hz:g} Hz" if self.rates_hz is not None else "not requested"
        head = [f"FDI: {len(self.vehicles)} vehicle(s), model {self.model_name}",
                f"FDI: rates {rates} (MAVProxy streamrate {sr}), STATUSTEXT out "
                f"{'on' if self.send_statustext else 'off'}"]
        if not self.vehicles:
            return head + ["FDI: no vehicle heard yet (waiting for a multirotor HEARTBEAT)"]
        out = head
        for sysid, fv in sorted(self.vehicles.items()):
            last = fv.detector.last
            f = " ".join(f"{float(x):.2f}" for x in last.f_hat) if last is not None else "-"
            src = fv.stream.gyro_source
            g = f"{src} {fv.meter.rate(src, now):.0f} Hz" if src else "none"
            line = (f"FDI sysid {sysid}: {self._state(fv)}, f-hat {f}, gyro {g}, "
                    f"servo {fv.meter.rate(SERVO_MESSAGE, now):.0f} Hz, alerts {fv.alerts_shown}")
            if fv.blind is not None:
                line += f" (blind: {fv.blind})"
            if fv.last_alert is not None:
                line += f", last: {fv.last_alert.text}"
            if self.send_statustext or fv.texts_sent:
                line += f", STATUSTEXT sent {fv.texts_sent}"
            out.append(line)
            out.append(f"FDI sysid {sysid}: {fv.model}")     # its own line: a console's 80 columns
        if self.delivery_errors:
            out.append("FDI: modules that raised on the FDI values: "
                       + ", ".join(f"{k} ({n})" for k, n in sorted(self.delivery_errors.items())))
        return out

    def _cmd_vehicle(self, args: list[str]) -> None:
        if not args or len(args) > 2:
            print("usage: fdi vehicle FILE|NAME [SYSID]")
            return
        try:
            sysid = int(args[1]) if len(args) == 2 else None
            if sysid is not None and not 1 <= sysid <= 255:
                raise ValueError
        except ValueError:
            print(f"FDI: sysid must be 1..255, got {args[1]!r}")
            return
        try:
            veh = load_vehicle(args[0])
        except (MavfdiError, OSError, ValueError) as exc:
            print(f"FDI: {exc}")
            return
        name = f"{veh.name} ({args[0]})" if veh.name != args[0] else veh.name
        if describe_line(veh):
            name += f", {describe_line(veh)}"
        if sysid is None:
            self.model, self.model_name = veh, name
            self.models.clear()
        else:
            self.models[sysid] = (veh, name)
        restarted = []
        for s, fv in self.vehicles.items():
            if sysid is None or s == sysid:
                fv.vmodel = VehicleModel(veh)          # the parameters fill in what the file leaves out
                fv.detector = self._new_detector(s, fv.stream, fv.vmodel)
                fv.model = f"model {name}"
                fv.alerts_seen = 0
                fv.status = None
                fv.trim.new_detector()
                restarted.append(s)
        print(f"FDI: vehicle model {name} ({veh.n_motors} motors) for "
              + ("every vehicle" if sysid is None else f"sysid {sysid}")
              + (f"; restarted the detector of sysid {', '.join(map(str, restarted))}" if restarted else ""))
        self._status_line()

    def _cmd_rates(self, args: list[str]) -> None:
        sr = self.settings.streamrate
        if not args:
            print(f"FDI: rates {'asking %g Hz' % self.rates_hz if self.rates_hz is not None else 'not requested'} "
                  f"(MAVProxy streamrate {sr}); usage: fdi rates HZ|off")
            return
        if args[0] in ("off", "0"):
            self.rates_hz = None
            self._streamrate_conflict = False
            print(f"FDI: no longer asking for rates; MAVProxy's streamrate is {sr}"
                  + (" ('set streamrate 4' hands the rates back to MAVProxy)" if sr == -1 else ""))
            return
        try:
            hz = float(args[0])
        except ValueError:
            hz = math.nan
        if not (math.isfinite(hz) and 0 < hz <= 1000):
            print(f"FDI: rate must be a number of Hz in (0, 1000], got {args[0]!r}")
            return
        self.rates_hz = hz
        self._streamrate_conflict = False
        line = f"FDI: asking for the gyro and {SERVO_MESSAGE} at {hz:g} Hz (MAV_CMD_SET_MESSAGE_INTERVAL)"
        if sr != -1 and sr < hz:
            self.settings.set("streamrate", -1)
            line += (f"; MAVProxy's streamrate was {sr}, and its REQUEST_DATA_STREAM every 15 s would undo that, "
                     f"so streamrate is now -1 (other streams keep their current rate; "
                     f"'set streamrate {sr}' hands the rates back to MAVProxy)")
        if not self.vehicles:
            line += "; sent when a vehicle is heard"
        print(line)
        now = self.clock()
        for fv in self.vehicles.values():
            fv.rates.reset()
            self._request_rates(fv, now)

    # ---------------------------------------------------------------- unload
    def unload(self) -> None:
        self.remove_command("fdi")
        self.console.set_status("FDI", "", row=STATUS_ROW)
        self.mpstate.status.msgs.pop("FDI", None)
        super().unload()


def init(mpstate) -> FDIModule:
    """MAVProxy's entry point: ``module load mavfdi.mavproxy``."""
    return FDIModule(mpstate)
