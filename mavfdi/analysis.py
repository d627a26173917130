"""Recorded-log analysis: one log in, one JSON-ready verdict out.

:func:`analyze_file` is the whole job for one file (read, detect, summarise,
optionally plot).  It is a plain top-level function of picklable arguments
that returns a plain dict, so it maps over a process pool
(:func:`analyze_many`), Dask or Ray unchanged.

The result's pinned keys (others may be added, none renamed)::

    {"source": "flight.tlog", "duration_s": 20.0, "gyro_source": "HIGHRES_IMU", "samples": 4000,
     "verdict": {"rotor": 3, "f": 0.61, "onset_s": 10.08},
     "alerts": [{"t_s": 10.08, "severity": "CRITICAL", "text": "FDI: motor 3 thrust 61% (f=0.61)"}]}

* ``rotor`` is the 1-based motor number, or null when no fault was found;
* ``f`` is the size the CRITICAL alerts gave for that rotor (:func:`fault_size`): its
  f-hat averaged over the last 2 s of the fault when that reads as the last sized
  alert did ("f=0.72"), else that alert's value; null only when no alert for the
  motor carried a number (a command fault such as "output stuck", or "losing
  thrust" never sized);
* ``onset_s`` is the time of the first ``fault`` status of that rotor (the
  first CRITICAL alert naming it); it and every ``t_s`` are seconds since the
  log's first record;
* ``samples`` counts the gyro samples used (one detector step each).

Added keys: ``path``, ``kind``, ``status_counts`` (detector steps per status),
``skipped`` (corrupt or unusable records, by cause), ``time_source``,
``rates_hz`` ({"gyro", "servo"}, median), ``esc_overrides`` (MOT_* from the
log), ``vehicle`` ({"name", "from", "frame", "motors", "detail", "hover"}, and for a
calibrated vehicle ``calibration``: {"date", "flights", "identified", "not_identified"}; ``from``
is "file", "calibration", "log parameters" or "default", ``frame`` e.g. "quad-x" or
"hexa-x", ``hover`` where the hover thrust came from: "mass", "MOT_THST_HOVER",
"flight data", "calibration" or "default hover throttle"), ``sysid``, ``messages`` (per type),
``notes``; ``verdict`` adds ``status`` ("fault", "healthy", "ambiguous" or
"unusable") and, when the log cannot be judged, ``reason`` and ``hint``; a fault
verdict adds ``end_s``, ``f_source`` ("window_mean" or "last_alert": which of the two
``f`` is; null with ``f``), ``f_alert_t_s`` (the time of the last sized alert),
``f_window_mean`` (the 2 s mean itself), and ``cause`` for a command fault.

``motors`` (pinned format, docs/motor-health.md): one object per motor, {"motor", "share",
"share_sd", "reference", "delta", "delta_sd", "thrust_f", "thrust_f_sd", "finding"}, the
motor's share of the command in steady flight against healthy flights (:func:`motor_health`);
with it ``motor_shares``, ``motor_health`` and ``log_start_unix``.

Floats carry the digits they mean: times to the ms, f and volts to 3 decimals, rates to 2,
parameters read from the log (float32 there) to 6 significant digits.

When the log cannot be judged the verdict is null with a reason:

* **rates too low** - the median gyro rate is below ``Tuning.min_gyro_hz``
  (10 Hz) or the servo rate below ``Tuning.min_servo_hz`` (5 Hz).  A thrust
  loss shows in the body rates within ~0.1 s; below those rates the observer
  cannot follow it (Nyquist for ~5 Hz content, and it needs several samples per
  persistence window), so a verdict would be a guess.  Ground-station default
  streams are often 2-4 Hz, hence the hint on how to raise them;
* **no gyro messages** / **no SERVO_OUTPUT_RAW** - one of the two inputs is
  missing (a log missing both is a :class:`~mavfdi.errors.LogError`);
* **vehicle never armed / never flew steadily** - the detector never left
  ``disarmed`` / ``stale`` / ``learning``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from .calibration_table import describe, describe_line
from .errors import LogError, MavfdiError, VehicleError
from .isolation import STATUS_CODES, Status
from .mavlink import read_log
from .monitor import Detector
from .samples import BatterySample
from .isolation import ROUGH_SOURCES
from .report import plot_history, status_counts, verdict_window_mean
from .tuning import Tuning
from .vehicle import Vehicle, load_vehicle
from .vehicle_params import is_px4, params_used, vehicle_from_params

#: File suffixes taken from a directory or glob.
LOG_SUFFIXES = (".tlog", ".bin", ".ulg")

#: Reader counts that are not damage (records before the clock they need).
UNUSED_NOT_DAMAGE = ("servo_waiting_for_gyro_clock",)

#: f-hat of the verdict is averaged over this window at the end of the fault, s.
VERDICT_WINDOW_S = 2.0
#: The verdict's ``f_source``: the end-of-fault mean (it reads as the last alert did) or
#: the last sized CRITICAL alert's own value (:func:`fault_size`).
F_WINDOW_MEAN, F_LAST_ALERT = "window_mean", "last_alert"

RATES_HINT = ("raise the stream rates: mavfdi monitor --request-rates 50, MAVProxy 'set streamrate 50', "
              "or the SRn_ parameters (SR0_RAW_SENS, SR0_RC_CHAN / SR0_EXTRA1)")
#: The same for a PX4 ULog: the rates are the logger's.
ULOG_RATES_HINT = ("log at higher rates: SDLOG_PROFILE with 'high rate' (or 'estimator replay') logs the gyro and "
                   "actuator outputs at up to the control rate")
GYRO_HINT = ("stream an IMU message (HIGHRES_IMU, SCALED_IMU or RAW_IMU; SR0_RAW_SENS) or at least ATTITUDE "
             "(SR0_EXTRA1); dataflash logs need IMU records (LOG_BITMASK)")
SERVO_HINT = ("stream SERVO_OUTPUT_RAW (ArduPilot SR0_RC_CHAN; mavfdi monitor --request-rates 50); "
              "dataflash logs need RCOU records")
ARMED_HINT = "the log must contain armed flight with motors above MOT_PWM_MIN / MOT_SPIN_ARM"

#: Table columns (CSV header order) of :func:`summary_rows`; new ones go at the end.
TABLE_COLUMNS = ("source", "path", "ok", "verdict", "rotor", "f", "onset_s", "reason", "duration_s",
                 "samples", "gyro_source", "gyro_hz", "servo_hz", "alerts", "skipped", "vehicle", "error",
                 "finding", "f_source", "start_trim_motor", "start_trim_f")

#: A table row's ``verdict`` when no thrust loss was found since the start but the trim
#: learned at the start reads a weak motor (the verdict line says "looks weak from the start").
WEAK_FROM_START = "weak from start"

_JUDGING = {Status.HEALTHY, Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS}


# ----------------------------------------------------------------- small functions
def _r(x: float | None, nd: int = 3) -> float | None:
    """Rounded for JSON; NaN/inf become null (the JSON is written with allow_nan=False)."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _sig(x: float | None, digits: int = 6) -> float | None:
    """A parameter for JSON: ``digits`` significant digits, so a float32 read from a log
    gives back the value that was set (MOT_SPIN_MIN 0.15, not 0.15000000596046448);
    float32 holds about 7.  NaN/inf become null."""
    if x is None:
        return None
    x = float(x)
    return float(f"{x:.{digits}g}") if math.isfinite(x) else None


def sidecar_vehicle(path: str | os.PathLike) -> Path | None:
    """``X.toml`` next to ``X.tlog`` (the simulator writes one), or None."""
    p = Path(path).with_suffix(".toml")
    return p if p.is_file() else None


def resolve_vehicle(path: str | os.PathLike,
                    vehicle: Vehicle | str | os.PathLike | None) -> tuple[Vehicle, str, str]:
    """The vehicle to analyse ``path`` with, where it came from (the report's pinned
    ``vehicle.from``: "file", "calibration", "log parameters" or "default") and a
    detail line (which file, or why).

    An explicit ``vehicle`` (object, built-in name or TOML path) wins; else a
    sidecar ``X.toml``; else the built-in default, which the log's parameters
    then replace or complete (:func:`vehicle_from_log`).
    """
    if isinstance(vehicle, Vehicle):
        return vehicle, _from(vehicle, "file"), "given"
    if vehicle is not None:
        v = load_vehicle(vehicle)
        return v, _from(v, "file"), f"--vehicle {vehicle}"
    side = sidecar_vehicle(path)
    if side is not None:
        try:
            v = load_vehicle(side)
        except VehicleError as exc:
            raise VehicleError(f"{exc} (found beside {Path(path).name}; pass --vehicle to override)") from None
        return v, _from(v, "file"), f"{side.name} beside the log"
    v = load_vehicle(None)
    return v, "default", "built-in default"


#: What the report's vehicle detail says when the log declares no frame.
NO_FRAME_DETAIL = ("built-in default {name}: the log declares no frame (no FRAME_CLASS/FRAME_TYPE, FRAME, "
                   "'Frame:' text or CA_ROTOR_*); give --vehicle FILE")


def vehicle_from_log(base: Vehicle, base_from: str, base_detail: str, params: dict,
                     texts: Iterable[str] = ()) -> tuple[Vehicle, str, str, list[str]]:
    """The vehicle for a log: ``base`` (from :func:`resolve_vehicle`) completed by the
    log's parameters (``params``: each one's first value; ``texts``: "Frame:" texts).

    Without a vehicle file (``base_from`` "default") the parameters give the frame,
    motor numbering, outputs, ESC map and hover thrust: ``from`` becomes "log
    parameters" and the detail lists them ("FRAME_CLASS=2 FRAME_TYPE=1 (hexa-x),
    SERVO1..6_FUNCTION, MOT_THST_HOVER=0.32").  Only when the log declares no frame
    does the built-in default's frame stay (``from`` "default", and the detail says
    so); its mass is never carried over (the hover then comes from MOT_THST_HOVER
    or the flight's commands).  With a vehicle file (or a calibration) the
    parameters fill only what it leaves out, and the detail says what.  Returns
    ``(vehicle, from, detail, notes)``.
    """
    texts = list(texts)
    user = base_from != "default"
    veh, notes = vehicle_from_params(params, base if user else None, texts)
    used = params_used(params, veh, notes, texts)
    if user:
        veh_from = base_from
        detail = base_detail + (f"; from the log: {', '.join(used)}" if used else "")
    elif veh.source == "log parameters":
        veh_from, detail = "log parameters", ", ".join(used)
    else:
        veh_from = "default"
        detail = NO_FRAME_DETAIL.format(name=base.name) + (f"; from the log: {', '.join(used)}" if used else "")
    return veh, veh_from, detail, notes


def unmodelled_outputs(vehicle: Vehicle, servo: np.ndarray) -> list[int]:
    """Outputs (1-based) that carry motor-like PWM but drive none of the model's motors:
    more than half of the samples between MOT_PWM_MIN + 20 us and MOT_PWM_MAX, and
    moving (std > 5 us).  A hexa analysed as a quad shows its outputs 5 and 6 here."""
    servo = np.asarray(servo, dtype=float)
    if servo.ndim != 2 or len(servo) < 20:
        return []
    mine = set(vehicle.servo_channels.tolist())
    lo, hi = vehicle.esc.pwm_min + 20.0, vehicle.esc.pwm_max
    out = []
    for c in range(servo.shape[1]):
        if c in mine:
            continue
        col = servo[:, c]
        if np.mean((col > lo) & (col <= hi)) > 0.5 and float(np.std(col)) > 5.0:
            out.append(c + 1)
    return out


def _from(v: Vehicle, fallback: str) -> str:
    src = getattr(v, "source", None)
    return src if src in ("file", "calibration", "log parameters", "default") else fallback


def hover_from_commands(vehicle: Vehicle, arrays) -> float | None:
    """Omega^2 per rotor in steady flight, (rad/s)^2, read from the commands of a
    recorded flight: the 75th percentile of the mean commanded Omega^2 over the
    servo samples with every motor above ``pwm_min`` (a flight log is mostly
    flight; idling on the ground sits near 0).  With ArduPilot's battery voltage
    compensation on, each command is mapped at the battery voltage last heard
    before it (as the detector maps it).  None with too few samples."""
    if len(arrays.servo_t) < 50:
        return None
    pwm = np.asarray(arrays.servo, dtype=float)[:, vehicle.servo_channels]
    ok = np.all((pwm > vehicle.esc.pwm_min) & (pwm < 2500.0), axis=1)
    if ok.sum() < 50:
        return None
    u = vehicle.pwm_to_omega2(pwm[ok])
    bat = [(e.t_s, e.volts) for e in arrays.events if isinstance(e, BatterySample) and e.volts > 0]
    if vehicle.esc.battery_compensation and bat:
        bt, bv = np.array(bat).T
        i = np.searchsorted(bt, np.asarray(arrays.servo_t)[ok], side="right") - 1
        v = np.where(i >= 0, bv[np.maximum(i, 0)] / vehicle.esc.batt_voltage_max, 1.0)[:, None]
        u = vehicle.omega_max_rad_s ** 2 * vehicle.esc.thrust_fraction_at_ratio(pwm[ok], v)
    h = float(np.percentile(u.mean(axis=1), 75))
    return h if h > 0.05 * vehicle.omega_max_rad_s ** 2 else None


def fault_size(window_mean: float | None, alerts, rotor: int) -> tuple[float | None, str | None, float | None]:
    """The verdict's ``f`` for ``rotor``: the size the CRITICAL alerts told the pilot.

    The last CRITICAL alert naming ``rotor`` that carries a thrust fraction (its text
    says "f=0.72") gives the size.  When the end-of-fault mean (``window_mean``, f-hat
    averaged over the last :data:`VERDICT_WINDOW_S` of the fault) reads the same at the
    alert's two decimals, the verdict is that mean (a steadier third decimal);
    otherwise it is the alert's own value.  Either way the verdict prints as the
    alert did.  None when no CRITICAL alert for the motor carried a number: a command
    fault ("output stuck at 1000 us") has no thrust fraction, and "losing thrust" was
    never sized (f-hat stayed at or above ``1 - min_loss``).

    Returns ``(f, f_source, t_s)``: ``f_source`` is ``"window_mean"`` or
    ``"last_alert"`` (None with f), ``t_s`` the time of that last sized alert."""
    sized = [a for a in alerts if a.severity == "CRITICAL" and a.rotor == rotor and a.f is not None
             and math.isfinite(a.f)]
    if not sized:
        return None, None, None
    last = sized[-1]
    told = f"{last.f:.2f}"
    if window_mean is not None and math.isfinite(window_mean):
        m = round(float(window_mean), 3)
        if f"{m:.2f}" == told:
            return m, F_WINDOW_MEAN, last.t_s
    f = round(float(last.f), 3)
    if f"{f:.2f}" != told:     # 0.71501 -> 0.715 would print 0.71 where the alert said 0.72
        f = float(told)
    return f, F_LAST_ALERT, last.t_s


def _name_cause(verdict: dict, alerts) -> None:
    """A verdict a pilot can trust: its ``f`` is the size the alerts gave
    (:func:`fault_size`, with ``f_source`` and ``f_alert_t_s``), and when the verdict's
    motor was first declared by a command-level check (its output removed, stuck or
    frozen), that is its ``cause`` (such an alert carries no thrust fraction)."""
    rotor = verdict.get("rotor")
    if rotor is None:
        return
    for a in alerts:
        if a.severity == "CRITICAL" and a.rotor == rotor and a.t_s >= verdict["onset_s"] - 0.05:
            if a.pwm_us is not None or " output " in a.text:
                verdict["cause"] = a.text.split(f"motor {rotor} ", 1)[-1]
            break
    f, source, t_s = fault_size(verdict.get("f_window_mean"), alerts, rotor)
    verdict["f"] = f
    verdict["f_source"] = source
    verdict["f_alert_t_s"] = _r(t_s)


def _unjudged(reason: str, hint: str | None = None) -> dict:
    v = {"rotor": None, "f": None, "onset_s": None, "status": "unusable", "reason": reason}
    if hint:
        v["hint"] = hint
    return v


def _verdict(hist: dict, tuning: Tuning, data) -> dict:
    """The pinned verdict from the detector history (see the module docstring)."""
    gyro_hz, servo_hz = data.gyro_rate_hz, data.servo_rate_hz
    missing = data.missing
    if "gyro" in missing:
        what = {"tlog": "gyro messages (HIGHRES_IMU, SCALED_IMU*, RAW_IMU, ATTITUDE)",
                "ulg": "vehicle_angular_velocity / sensor_combined"}.get(data.kind, "IMU records")
        return _unjudged(f"no {what} from the vehicle", GYRO_HINT)
    if "servo" in missing:
        what = {"tlog": "SERVO_OUTPUT_RAW messages", "ulg": "actuator_outputs / actuator_motors"}.get(
            data.kind, "RCOU records")
        return _unjudged(f"no {what} from the vehicle", SERVO_HINT)
    if gyro_hz < tuning.min_gyro_hz or servo_hz < tuning.min_servo_hz:
        return _unjudged(f"rates too low: gyro {gyro_hz:.1f} Hz, servo {servo_hz:.1f} Hz "
                         f"(need >= {tuning.min_gyro_hz:g} and >= {tuning.min_servo_hz:g})",
                         ULOG_RATES_HINT if data.kind == "ulg" else RATES_HINT)
    st = hist["status"]
    fault = st == STATUS_CODES[Status.FAULT]
    if fault.any():
        rotors = hist["rotor"][fault]
        counts = np.bincount(rotors)
        rotor = int(np.argmax(counts))  # the rotor faulted longest (a brief mis-isolation cannot win)
        sel = fault & (hist["rotor"] == rotor)
        t = hist["t_s"][sel]
        f = hist["f_hat"][sel, rotor - 1]
        f_mean = float(verdict_window_mean(t, f, float(t[-1]), VERDICT_WINDOW_S))
        # f is set from the alerts by _name_cause; the window mean is kept beside it
        out = {"rotor": rotor, "f": None, "onset_s": _r(t[0]), "status": "fault",
               "end_s": _r(t[-1]), "f_window_mean": _r(f_mean)}
        others = sorted(set(np.unique(rotors).tolist()) - {rotor})
        if others:
            out["also_flagged"] = others
        return out
    judged = np.isin(st, [STATUS_CODES[s] for s in _JUDGING])
    if not judged.any():
        if (st == STATUS_CODES[Status.DISARMED]).any() and not (st == STATUS_CODES[Status.LEARNING]).any():
            return _unjudged("vehicle never armed (HEARTBEAT disarmed or motors at or below MOT_PWM_MIN)",
                             ARMED_HINT)
        if (st == STATUS_CODES[Status.LOW_RATE]).all():
            return _unjudged(f"rates too low: gyro {gyro_hz:.1f} Hz, servo {servo_hz:.1f} Hz "
                             f"(need >= {tuning.min_gyro_hz:g} and >= {tuning.min_servo_hz:g})",
                         ULOG_RATES_HINT if data.kind == "ulg" else RATES_HINT)
        need = tuning.settle_s + tuning.learn_s
        return _unjudged(f"vehicle never moving: no {need:g} s of steady armed flight for the detector to "
                         "learn from (log too short, or disarmed / stale throughout)", ARMED_HINT)
    out = {"rotor": None, "f": None, "onset_s": None, "status": "healthy"}
    amb = st == STATUS_CODES[Status.AMBIGUOUS]
    if amb.any():
        a = hist["rotor"][amb]
        b = hist["alt_rotor"][amb]
        out["status"] = "ambiguous"
        out["candidates"] = sorted({int(x) for x in np.r_[a, b] if x > 0})
        out["ambiguous_from_s"] = _r(hist["t_s"][amb][0])
    return out


# ------------------------------------------------------------- one file
def analyze_file(path: str | os.PathLike, vehicle: Vehicle | str | os.PathLike | None = None, *,
                 tuning: Tuning | None = None, sysid: int | None = None,
                 progress: Callable[[float], None] | None = None, plot: str | os.PathLike | None = None,
                 force: bool = False, errors: str = "raise", fast: bool = True) -> dict:
    """Analyse one .tlog / dataflash .bin / PX4 .ulg and return its JSON-ready result (module docstring).

    ``vehicle``: a :class:`Vehicle`, a built-in name or a TOML path; None uses
    ``X.toml`` beside ``X.tlog`` if there is one, else the built-in default.
    ``sysid`` picks the vehicle on a multi-vehicle log.  ``progress(fraction)``
    is called now and then (0..1).  ``plot`` writes the analysis figure
    (never over an existing file unless ``force``).

    ``errors="raise"`` (default) raises :class:`~mavfdi.errors.MavfdiError`
    (one line) for a file that cannot be read at all; ``errors="report"``
    returns :func:`error_result` instead, for mapping over many files.

    ``fast`` runs the detector over the whole log in one compiled loop
    (:meth:`~mavfdi.monitor.Detector.run_arrays`); ``fast=False`` feeds it
    sample by sample as the live monitor does.  Both run the same compiled
    steps; the result's ``detector`` key says "batch" or "per-sample".
    """
    if errors not in ("raise", "report"):
        raise ValueError("errors must be 'raise' or 'report'")
    try:
        return _analyze(path, vehicle, tuning or Tuning(), sysid, progress, plot, force, fast)
    except MavfdiError as exc:
        if errors == "raise":
            raise
        return error_result(path, str(exc))
    except (KeyboardInterrupt, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - a bug, still one line per file
        if errors == "raise":
            raise
        return error_result(path, f"internal error: {type(exc).__name__}: {exc}".splitlines()[0])


def error_result(path: str | os.PathLike, message: str) -> dict:
    """The result object for a file that could not be read (pinned keys kept, null)."""
    return {"source": Path(path).name, "path": str(path), "duration_s": None, "gyro_source": None,
            "samples": 0, "verdict": _unjudged(message), "alerts": [], "error": message}


def _detect(data, tuning: Tuning, progress, batch: bool):
    """(history, alerts, counters dict) of the detector over the log's samples: all
    at once in compiled code (``batch``) or sample by sample, as the live monitor
    feeds it (the same compiled steps; ``progress`` is reported then)."""
    arr = data.arrays
    hover = None if data.vehicle.hover_omega2() is not None else \
        hover_from_commands(data.vehicle, arr)
    det = Detector(data.vehicle, tuning, hover_omega2=hover)
    if batch:
        det.run_arrays(arr)
    else:
        n_total = len(arr.gyro_t) + len(arr.servo_t) + len(arr.events)
        every = max(1, n_total // 100)
        for i, s in enumerate(arr.iter_samples()):
            det.feed(s)
            if progress is not None and i % every == 0:
                progress(0.3 + 0.7 * i / max(1, n_total))
    counters = det.counters.as_dict()
    counters["battery_voltages"] = det.battery_voltages_used
    counters["start_trim"] = det.start_trim
    counters["trim_spread"] = det.trim_spread
    counters["rotor_speed"] = det.rotor_speed
    counters["esc_samples"] = int(len(getattr(arr, "esc_t", ())))
    counters["rpm_gain"] = det.rpm_gain
    return det.history.arrays(), det.alerts, counters, det.hover_source


def battery_section(vehicle: Vehicle, arrays, used: int) -> dict:
    """The report's ``vehicle.battery_compensation`` (present only when ``on``:
    MOT_BAT_VOLT_MAX/MIN set):
    ``applied`` (the thrust map took battery voltages: ``samples_used`` of
    ``samples`` read), ``volt_max`` / ``volt_min`` (the parameters) and the range
    of the voltages read."""
    e = vehicle.esc
    volts = np.array([ev.volts for ev in arrays.events if isinstance(ev, BatterySample)])
    out = {"on": bool(e.battery_compensation), "applied": bool(e.battery_compensation and used > 0),
           "samples": int(len(volts)), "samples_used": int(used)}
    if e.battery_compensation:
        out.update(volt_max=_sig(e.batt_voltage_max), volt_min=_sig(e.batt_voltage_min))
    if len(volts):
        out.update(volts_min=_r(float(volts.min()), 3), volts_max=_r(float(volts.max()), 3))
    return out


def _analyze(path, vehicle, tuning: Tuning, sysid, progress, plot, force, fast) -> dict:
    if plot is not None:
        from .outputs import check_writable
        check_writable(plot, force)
    veh, veh_from, veh_detail = resolve_vehicle(path, vehicle)

    def read_prog(x: float) -> None:
        if progress is not None:
            progress(0.3 * x)

    data = read_log(path, veh, sysid=sysid, progress=read_prog if progress else None)
    data.vehicle, veh_from, veh_detail, vnotes = vehicle_from_log(veh, veh_from, veh_detail, data.vehicle_params,
                                                                  data.frame_texts)
    data.notes = list(data.notes) + vnotes
    extra = unmodelled_outputs(data.vehicle, data.arrays.servo)
    if extra:
        data.notes.append(f"outputs {extra} carry motor-like PWM (moving, between MOT_PWM_MIN and MAX) but the "
                          f"{data.vehicle.frame} model has {data.vehicle.n_motors} motors on outputs "
                          f"{[m.servo for m in data.vehicle.motors]}: check the frame (--vehicle)")
    arr = data.arrays
    hist, alerts, counters, hover_source = _detect(data, tuning, progress, batch=fast)
    if hover_source == "MOT_THST_HOVER" and is_px4(data.vehicle_params):
        hover_source = "MPC_THR_HOVER"   # the same setting, by its PX4 name (.ulg or .px4log)
    battery = battery_section(data.vehicle, arr, counters["battery_voltages"])
    if battery["applied"]:
        data.notes.append(f"battery compensation: thrust map at the log's battery voltage "
                          f"({battery['volts_min']:g}..{battery['volts_max']:g} V of "
                          f"MOT_BAT_VOLT_MAX {battery['volt_max']:g} V, {battery['samples_used']} readings)")
    elif battery["on"]:
        data.notes.append("battery compensation on (MOT_BAT_VOLT_MAX/MIN) but the log has no usable battery "
                          "voltage: the thrust map assumes the battery at MOT_BAT_VOLT_MAX")
    detector = "batch" if fast else "per-sample"
    verdict = _verdict(hist, tuning, data)
    _name_cause(verdict, alerts)
    skipped = dict(data.skipped)
    # Records that are fine but come before the clock they need (servo before
    # the first gyro sample): unused, not damage.
    unused = {k: skipped.pop(k) for k in UNUSED_NOT_DAMAGE if k in skipped}
    if counters["gyro_dropped_nonfinite"]:
        skipped["non_finite_gyro"] = skipped.get("non_finite_gyro", 0) + counters["gyro_dropped_nonfinite"]
    if counters["gyro_dropped_order"]:
        skipped["gyro_out_of_order"] = skipped.get("gyro_out_of_order", 0) + counters["gyro_dropped_order"]
    result = {
        "source": Path(path).name,
        "path": str(path),
        "kind": data.kind,
        "duration_s": _r(data.duration_s),
        "gyro_source": data.gyro_source,
        "samples": int(len(hist["t_s"])),
        "verdict": verdict,
        "alerts": [a.to_json() for a in alerts],
        "status_counts": status_counts(hist),
        "skipped": skipped,
        "unused": unused,
        "time_source": data.time_source,
        "rates_hz": {"gyro": _r(data.gyro_rate_hz, 2), "servo": _r(data.servo_rate_hz, 2)},
        "esc_overrides": {k: _sig(val) for k, val in data.esc_overrides.items()},   # float32 parameters
        "vehicle": {"name": data.vehicle.name, "from": veh_from, "frame": data.vehicle.frame,
                    "motors": data.vehicle.n_motors, "detail": veh_detail, "hover": hover_source},
        "sysid": data.sysid if data.kind == "tlog" else None,  # dataflash logs carry no sysid
        "clock_resets": data.n_resets,
        "messages": dict(data.counts),
        "notes": list(data.notes),
        "detector": detector,
        "observer_resets": counters["resets"],
    }
    # A loss already there when the analysis starts: the baseline learns it as normal, so
    # the verdict cannot see it; the trim it learned can (isolation.start_trim_fit).
    result["start_trim"] = counters["start_trim"]
    st = counters["start_trim"]
    if st is not None and st["motor"] is not None:
        result["notes"].append(
            f"motor {st['motor']} looks weak from the start: the trim learned in the first "
            f"{tuning.settle_s + tuning.learn_s:g} s reads f = {st['f']:.2f} (roll/pitch), {st['f_yaw']:.2f} (yaw). "
            "A loss there before the start is learned as normal, so the verdict cannot see it; "
            "a CG offset plus a tilted motor can look the same")
    # How far this vehicle's trim wandered in healthy flight: the detector allows for it
    # (a drift-sized deviation is no fault), and so the smallest loss it can resolve
    result["vehicle"]["trim_spread"] = counters["trim_spread"]
    # Per motor, where u = Omega^2 came from: measured (ESC telemetry, fresh in most steps)
    # or the command through the vehicle file's thrust curve
    result["vehicle"]["rotor_speed"] = counters["rotor_speed"]
    result["vehicle"]["esc_samples"] = counters["esc_samples"]
    gains = [g for g in counters["rpm_gain"] if g is not None]
    common = float(np.median(gains)) if len(gains) >= 3 else 1.0
    if not tuning.rpm_gain_min <= common <= tuning.rpm_gain_max:
        result["notes"].append(
            f"ESC telemetry: every motor's Omega^2 is about {common:.3g} times what the model's thrust curve "
            "gives (the model's rotor speeds are not this vehicle's): the rpm corrects the motors relative "
            "to one another")
    else:
        common = 1.0
    bad = [(i + 1, g) for i, g in enumerate(counters["rpm_gain"])
           if g is not None and not tuning.rpm_gain_min <= g / common <= tuning.rpm_gain_max]
    if bad:
        result["notes"].append(
            "ESC telemetry rpm not used on motor(s) " + ", ".join(str(i) for i, _ in bad) + ": it gives "
            + ", ".join(f"{g:.3g}" for _, g in bad) + " times the Omega^2 the command does, a wrong unit rather "
            "than a correction (eRPM not divided by the pole pairs?)")
    if battery["on"]:    # only with MOT_BAT_VOLT_MAX/MIN set: the section is unchanged without
        result["vehicle"]["battery_compensation"] = battery
    # Preset inertia and coefficients: the detector treats its model as rough
    # (isolation: a thrust fault needs the body's own motion to corroborate it).
    rough = data.vehicle.source in ROUGH_SOURCES
    result["vehicle"]["model"] = "rough" if rough else "given"
    if rough:
        result["notes"].append("model rough (preset inertia and coefficients, no vehicle file): a thrust fault "
                               "is declared only where the body's own motion corroborates it; "
                               "`mavfdi calibrate` or --vehicle FILE for full sensitivity")
    if data.vehicle.calibration is not None:
        result["vehicle"]["calibration"] = describe(data.vehicle)
        result["vehicle"]["detail"] = f"{veh_detail}, {describe_line(data.vehicle)}"
    motor_health(result, data)
    if "reason" in verdict:
        result["reason"] = verdict["reason"]
        if "hint" in verdict:
            result["hint"] = verdict["hint"]
    if plot is not None:
        plot_history(hist, plot, title=result["source"], verdict=verdict_line(result),
                     vehicle=f"{data.vehicle.name} ({veh_detail})", alerts=alerts,
                     z_threshold=tuning.z_threshold, gyro_t=arr.gyro_t, gyro=arr.gyro, force=force)
        result["plot"] = str(plot)
    if progress is not None:
        progress(1.0)
    return result


def motor_health(result: dict, data) -> None:
    """The per-motor health section (:mod:`mavfdi.health`): ``motors`` (pinned: one object
    per motor), ``motor_shares`` (the flight's raw shares, what a history is built from),
    ``motor_health`` (the candidate, z-scores, signature, reason) and ``log_start_unix``
    (the log's start time, which orders a history; null when the log has none)."""
    from .health import flight_shares, motors_section

    fs = flight_shares(data.vehicle, data.arrays)
    rows, extra = motors_section(fs, data.vehicle)
    result["motors"] = rows
    keep = {}
    for k in ("share", "share_sd", "share_se", "throttle_slope"):
        keep[k] = None if fs.get(k) is None else [_r(x, 5) for x in fs[k]]
    keep.update(windows=fs.get("windows"), steady_s=fs.get("steady_s"), reason=fs.get("reason"))
    result["motor_shares"] = keep
    result["motor_health"] = extra
    result["log_start_unix"] = _r(data.first_t_unix, 3) if data.first_t_unix else None


def history_vehicle(results: list[dict], vehicle: Vehicle | str | os.PathLike | None = None,
                    sysid: int | None = None) -> Vehicle:
    """The vehicle a history of ``results`` is judged as: ``vehicle`` when given (a calibrated
    file gives the reference), else the first usable log's, resolved as its analysis was
    (beside-the-log file, else the log's frame parameters)."""
    if vehicle is not None:
        return vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
    first = next((r for r in results if not r.get("error")), None)
    if first is None:
        raise MavfdiError("no usable log to build a history from")
    veh, veh_from, detail = resolve_vehicle(first["path"], None)
    data = read_log(first["path"], veh, sysid=sysid)
    return vehicle_from_log(veh, veh_from, detail, data.vehicle_params, data.frame_texts)[0]


def verdict_line(res: dict) -> str:
    """One human line for a result's verdict."""
    if res.get("error"):
        return f"unusable: {res['error']}"
    v = res["verdict"]
    if v.get("rotor") is not None:
        f = v["f"]
        sized = None if f is None else f"f = {f:.2f} ({round(100 * float(f'{f:.2f}'))} % thrust left)"
        if v.get("cause"):
            return (f"motor {v['rotor']} {v['cause']} from {v['onset_s']:.2f} s"
                    + (f", then thrust {sized}" if sized else ""))
        if f is None:
            return f"motor {v['rotor']} losing thrust (not sized) from {v['onset_s']:.2f} s"
        return f"motor {v['rotor']} lost thrust: {sized} from {v['onset_s']:.2f} s"
    if v.get("reason"):
        return f"no verdict: {v['reason']}"
    if v.get("status") == "ambiguous":
        return "ambiguous: motors " + " or ".join(str(r) for r in v.get("candidates", [])) + " (no single rotor)"
    st = res.get("start_trim") or {}
    if st.get("motor") is not None:
        return (f"no thrust loss found since the start, but motor {st['motor']} looks weak from the start "
                f"(trim f = {st['f']:.2f})")
    return "healthy: no thrust loss found"


# ------------------------------------------------------------- many files
def expand_inputs(items: Iterable[str | os.PathLike]) -> tuple[list[Path], list[dict]]:
    """FILE / DIR / GLOB arguments -> (log paths, error results for inputs that name none).

    A directory gives every .tlog/.bin/.ulg below it (recursively, sorted); a glob
    pattern that is not an existing path is expanded (``**`` allowed); a file
    is taken as given, whatever its suffix.  Duplicates are dropped.
    """
    import glob as _glob

    paths: list[Path] = []
    errors: list[dict] = []
    seen: set[str] = set()

    def add(p: Path) -> None:
        k = os.path.abspath(p)
        if k not in seen:
            seen.add(k)
            paths.append(p)

    for item in items:
        s = str(item)
        p = Path(s)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.suffix.lower() in LOG_SUFFIXES and q.is_file())
            if not found:
                errors.append(error_result(p, f"{p}: directory holds no .tlog, .bin or .ulg logs"))
            for q in found:
                add(q)
        elif not p.exists() and any(ch in s for ch in "*?["):
            found = sorted(Path(x) for x in _glob.glob(s, recursive=True))
            found = [q for q in found if q.is_file() and (q.suffix.lower() in LOG_SUFFIXES)]
            if not found:
                errors.append(error_result(p, f"{s}: no .tlog, .bin or .ulg file matches"))
            for q in found:
                add(q)
        else:
            add(p)  # a missing or odd file is reported by analyze_file
    return paths, errors


def _worker(args: tuple) -> dict:
    path, vehicle, tuning, sysid, plot, force = args
    return analyze_file(path, vehicle, tuning=tuning, sysid=sysid, plot=plot, force=force, errors="report")


def analyze_many(paths: Iterable[str | os.PathLike], jobs: int = 1, vehicle: str | os.PathLike | None = None, *,
                 tuning: Tuning | None = None, sysid: int | None = None,
                 plots: dict | None = None, force: bool = False,
                 progress: Callable[[int, int, dict], None] | None = None,
                 file_progress: Callable[[float], None] | None = None) -> list[dict]:
    """:func:`analyze_file` over many logs, in input order; ``jobs > 1`` uses that many processes.

    Unreadable files give :func:`error_result` entries, never an exception.
    ``plots`` maps a path to its figure path.  ``progress(done, total, result)``
    is called as each file finishes; ``file_progress`` (sequential only) within
    each file.
    """
    paths = [Path(p) for p in paths]
    plots = plots or {}
    tuning = tuning or Tuning()
    total = len(paths)
    if jobs < 1:
        raise MavfdiError(f"--jobs must be >= 1, got {jobs}")
    results: list[dict | None] = [None] * total
    if jobs == 1 or total <= 1:
        for i, p in enumerate(paths):
            results[i] = analyze_file(p, vehicle, tuning=tuning, sysid=sysid, plot=plots.get(p), force=force,
                                      progress=file_progress, errors="report")
            if progress is not None:
                progress(i + 1, total, results[i])
        return results  # type: ignore[return-value]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: the parent may run a progress-bar thread, and fork with threads is unsafe.
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, total), mp_context=ctx) as ex:
        futs = {ex.submit(_worker, (str(p), vehicle, tuning, sysid, plots.get(p), force)): i
                for i, p in enumerate(paths)}
        done = 0
        for fut in as_completed(futs):
            i = futs[fut]
            try:
                results[i] = fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker died (killed, out of memory)
                results[i] = error_result(paths[i], f"worker failed: {type(exc).__name__}: {exc}".splitlines()[0])
            done += 1
            if progress is not None:
                progress(done, total, results[i])
    return results  # type: ignore[return-value]


# ------------------------------------------------------------------ table
def table_verdict(res: dict) -> str | None:
    """A result's one-word verdict in the batch table: the verdict's ``status``, "error"
    for a file that could not be read, and :data:`WEAK_FROM_START` for a "healthy" log
    whose verdict line names a motor weak from the start (as :func:`verdict_line` does)."""
    if res.get("error"):
        return "error"
    v = res.get("verdict") or {}
    st = res.get("start_trim") or {}
    if v.get("status") == "healthy" and st.get("motor") is not None:
        return WEAK_FROM_START
    return v.get("status")


def summary_rows(results: list[dict]) -> list[dict]:
    """One flat row per result (columns :data:`TABLE_COLUMNS`), for CSV and the table JSON.

    ``verdict`` is :func:`table_verdict`; ``rotor``, ``f``, ``onset_s`` and ``f_source``
    are the verdict's; ``finding`` is the line the single analysis prints
    (:func:`verdict_line`); ``start_trim_motor`` / ``start_trim_f`` the motor the start
    trim reads as weak, and its f (the result's ``start_trim``), else empty."""
    rows = []
    for r in results:
        v = r.get("verdict") or {}
        rates = r.get("rates_hz") or {}
        st = r.get("start_trim") or {}
        rows.append({
            "source": r.get("source"), "path": r.get("path"), "ok": not r.get("error"),
            "verdict": table_verdict(r),
            "rotor": v.get("rotor"), "f": v.get("f"), "onset_s": v.get("onset_s"),
            "reason": v.get("reason") if not r.get("error") else None,
            "duration_s": r.get("duration_s"), "samples": r.get("samples"), "gyro_source": r.get("gyro_source"),
            "gyro_hz": rates.get("gyro"), "servo_hz": rates.get("servo"), "alerts": len(r.get("alerts") or []),
            "skipped": sum((r.get("skipped") or {}).values()),
            "vehicle": (r.get("vehicle") or {}).get("name"), "error": r.get("error"),
            "finding": verdict_line(r), "f_source": v.get("f_source"),
            "start_trim_motor": st.get("motor"), "start_trim_f": st.get("f") if st.get("motor") is not None else None,
        })
        rows[-1].update(_motor_values(r))
    return rows


def _motor_values(res: dict) -> dict:
    """A result's per-motor table values (share_mI, delta_mI, finding_mI)."""
    from .health import table_values
    return table_values(res)


def table_csv(rows: list[dict]) -> str:
    cols = list(TABLE_COLUMNS) + motor_columns(rows)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in cols})
    return buf.getvalue()


def motor_columns(rows: list[dict]) -> list[str]:
    """The per-motor table columns the rows carry (share_mI, delta_mI, finding_mI; after
    :data:`TABLE_COLUMNS`), for the most motors any row has."""
    n = 0
    for row in rows:
        while f"share_m{n + 1}" in row:
            n += 1
    return [f"{k}_m{i + 1}" for i in range(n) for k in ("share", "delta", "finding")]


def table_paths(out: str | os.PathLike) -> tuple[Path, Path]:
    """``--table X.csv`` writes X.csv and X.json (either suffix given gives both)."""
    p = Path(out)
    if p.suffix.lower() in (".csv", ".json"):
        stem = p.with_suffix("")
    else:
        stem = p
    return stem.with_name(stem.name + ".csv"), stem.with_name(stem.name + ".json")


def write_table(out: str | os.PathLike, results: list[dict], force: bool = False) -> tuple[Path, Path]:
    """Write the batch summary as CSV and JSON (atomically, never over a file unless ``force``)."""
    from .outputs import check_writable, write_json, write_text

    csv_p, json_p = table_paths(out)
    check_writable(csv_p, force)
    check_writable(json_p, force)
    rows = summary_rows(results)
    write_text(csv_p, table_csv(rows), force=force)
    write_json(json_p, rows, force=force)
    return csv_p, json_p


__all__ = ["analyze_file", "analyze_many", "error_result", "expand_inputs", "resolve_vehicle", "sidecar_vehicle",
           "vehicle_from_log",
           "summary_rows", "table_csv", "table_paths", "table_verdict", "verdict_line", "write_table", "LOG_SUFFIXES",
           "RATES_HINT", "TABLE_COLUMNS", "WEAK_FROM_START", "LogError"]
