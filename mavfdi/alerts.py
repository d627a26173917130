"""Status changes -> operator alerts (the text that goes out as STATUSTEXT).

* fault: CRITICAL ``FDI: motor 3 thrust 61% (f=0.61)``, or ``FDI: motor 3 losing
  thrust`` while its f-hat has not yet moved below ``1 - min_loss`` (a number
  that says "healthy" must never stand in a loss alert); while the fault lasts, a
  new CRITICAL when f-hat has moved (the first alert comes while f-hat is still
  converging): by ``alert_converge_df`` and at most every
  ``alert_refine_interval_s`` during the first ``alert_converge_s`` of the
  fault, then by ``alert_refine_df`` and at most every ``alert_late_interval_s``;
* ambiguous: WARNING ``FDI: motor 1 or 3 thrust 70% (ambiguous)`` (or ``losing
  thrust (ambiguous)`` before f-hat is sized);
* suspect: WARNING ``FDI: suspect motor 3 (f=0.85)`` (no number before f-hat
  is sized), at most one per
  ``alert_suspect_interval_s``, so a flapping status cannot flood the link;
* cleared (an alarm back to healthy): NOTICE ``FDI: cleared, motors nominal``;
* a command fault (:mod:`mavfdi.command_checks`), CRITICAL, once per motor and
  kind: ``FDI: motor 2 output removed`` (its SERVOn_FUNCTION is no longer a
  motor), ``FDI: motor 2 output stuck at 1000 us`` (pinned at a limit), ``FDI: motor 2 output frozen at 1523 us``
  (not moving while all others do).  "us", not "µs": STATUSTEXT is a char
  array with no declared encoding, and ground stations (and mavfdi's own
  reader) show a UTF-8 "µ" as two replacement characters.  The alert's ``f``
  is None (not a thrust fraction); its ``pwm_us`` holds the PWM;
* from ESC telemetry (:mod:`mavfdi.rpm_checks`): CRITICAL ``FDI: motor 2 not spinning
  (command 1650 us, 0 rpm)`` (a command fault, its ``rpm`` the reported speed);
  WARNING ``FDI: motor 3 unloaded: 9% fast, prop damaged?`` and ``FDI: motor 2 spins
  25% slow for its command`` (``speed_ratio``: the speed's excess over the other
  motors' / over the command's, a fraction); the alert's ``detail`` says it in full.

The decision is a compiled step (:func:`alert_update`) over the detector's
state record, called once per detector step by the live and the batch path;
only an alert that fires becomes a Python :class:`Alert` with its text
(:func:`make_alert`).  Texts are at most 50 characters (STATUSTEXT's field).
Times are the step's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .isolation import S_AMBIG, S_FAULT, S_HEALTHY, S_SUSPECT, STATUS_BY_CODE, Status
from .jit import njit

MAX_TEXT = 50

#: alert codes of :func:`alert_update` (0: no alert) and :func:`command_alert_update`
A_NONE, A_FAULT, A_AMBIG, A_SUSPECT, A_CLEARED = range(5)
A_OUTPUT_FROZEN, A_OUTPUT_STUCK, A_OUTPUT_REMOVED, A_NOT_SPINNING = 5, 6, 7, 8
_COMMAND_ALERTS = (A_OUTPUT_FROZEN, A_OUTPUT_STUCK, A_OUTPUT_REMOVED, A_NOT_SPINNING)
#: ESC telemetry warnings (:mod:`mavfdi.rpm_checks`): a motor far from what its command
#: gives, a motor unloaded (spinning fast for its command).  They leave the thrust-fault
#: policy's state alone: their motor and value are the state's ``rp_al_rotor`` / ``rp_al_f``.
A_RPM_MISMATCH, A_UNLOADED = 9, 10
RPM_WARNINGS = (A_RPM_MISMATCH, A_UNLOADED)

#: Alert-policy state: the last alert's kind (an A_* code), rotor and alternative
#: (1-based), f-hat and time; when the current fault began; the last suspect
#: warning's time; whether a fault or ambiguous alarm is standing.
STATE_FIELDS = [("al_kind", "i8"), ("al_rotor", "i8"), ("al_alt", "i8"), ("al_f", "f8"), ("al_t", "f8"),
                ("al_fault_t0", "f8"), ("al_suspect_t", "f8"), ("al_in_alarm", "b1")]


@dataclass(frozen=True)
class Alert:
    t_s: float
    severity: str      # "CRITICAL" | "WARNING" | "NOTICE"
    text: str
    status: str
    rotor: int         # 1-based, 0 = none
    f: float | None
    pwm_us: float | None = None   # a command fault's PWM (stuck, frozen), else None
    rpm: float | None = None      # not spinning: the reported speed, rpm
    speed_ratio: float | None = None   # unloaded / far from its command: the excess speed, a fraction
    detail: str | None = None     # the full sentence, where the 50-character text abbreviates

    def to_json(self) -> dict:
        d = {"t_s": round(self.t_s, 3), "severity": self.severity, "text": self.text,
             "status": self.status, "rotor": self.rotor or None,
             "f": None if self.f is None else round(self.f, 3)}
        if self.pwm_us is not None:
            d["pwm_us"] = round(self.pwm_us, 1)
        if self.rpm is not None:
            d["rpm"] = round(self.rpm)
        if self.speed_ratio is not None:
            d["speed_ratio"] = round(self.speed_ratio, 3)
        if self.detail is not None:
            d["detail"] = self.detail
        return d


def fault_text(rotor: int, f: float | None) -> str:
    if f is None:
        return f"FDI: motor {rotor} losing thrust"
    return f"FDI: motor {rotor} thrust {round(100 * f):d}% (f={f:.2f})"[:MAX_TEXT]


@njit
def alert_init(st):
    st.al_kind = A_NONE
    st.al_rotor = 0
    st.al_alt = 0
    st.al_f = 0.0
    st.al_t = -1e9
    st.al_fault_t0 = 0.0
    st.al_suspect_t = -1e9
    st.al_in_alarm = False


@njit
def _emit(st, kind, rotor, alt, f, t):
    st.al_kind = kind
    st.al_rotor = rotor
    st.al_alt = alt
    st.al_f = f
    st.al_t = t
    if kind == A_FAULT or kind == A_AMBIG or kind >= A_OUTPUT_FROZEN:
        st.al_in_alarm = True
    return kind


@njit
def command_alert_update(st, t, kind, rotor, value, alt):
    """A standing command fault (``kind`` a :mod:`mavfdi.command_checks` CC_* code,
    ``rotor`` 1-based, ``value`` the PWM, us; ``alt`` the reported rpm of a motor not
    spinning, else 0) -> the alert code to send: one
    CRITICAL per motor and kind (a frozen output that then drops to its limit is
    news; the same state again is not).  While it stands, the thrust-fault policy
    is silent; when it ends, :func:`alert_update` clears it as any alarm."""
    code = A_OUTPUT_FROZEN + kind - 1         # CC_FROZEN 1, CC_STUCK 2, CC_REMOVED 3, CC_NOT_SPINNING 4
    if st.al_kind == code and st.al_rotor == rotor:
        return A_NONE
    st.al_fault_t0 = t
    return _emit(st, code, rotor, alt, value, t)


@njit
def _shown(f):
    """f as the alert's text shows it (two decimals)."""
    return np.floor(100.0 * f + 0.5) / 100.0


@njit
def alert_update(st, tn, t, status, rotor, alt, f):
    """One detector step's status (code), rotor and alternative (1-based) and the
    rotor's f-hat at time ``t`` -> the alert code to send (A_NONE for none)."""
    sized = f < 1.0 - tn.min_loss
    if status == S_FAULT:
        if st.al_kind == A_FAULT and st.al_rotor == rotor:
            if not sized:
                return A_NONE            # an unsized refinement says nothing new
            early = t - st.al_fault_t0 <= tn.alert_converge_s
            interval = tn.alert_refine_interval_s if early else tn.alert_late_interval_s
            df = tn.alert_converge_df if early else tn.alert_refine_df
            # the first sized value after a "losing thrust" (al_f NaN) goes out at once, and
            # so does the first that says the motor is gone (alert_total_f), as the text
            # shows it (two decimals); a refinement that would read as the last one is no news
            if st.al_f == st.al_f:
                if _shown(f) == _shown(st.al_f):
                    return A_NONE
                gone = _shown(f) <= tn.alert_total_f and not _shown(st.al_f) <= tn.alert_total_f
                if not gone and (abs(f - st.al_f) < df or t - st.al_t < interval):
                    return A_NONE
        else:
            st.al_fault_t0 = t
        return _emit(st, A_FAULT, rotor, 0, f if sized else np.nan, t)
    if status == S_AMBIG:
        if st.al_kind == A_AMBIG and st.al_rotor == rotor and st.al_alt == alt:
            return A_NONE
        return _emit(st, A_AMBIG, rotor, alt, f if sized else np.nan, t)
    if status == S_SUSPECT:
        if st.al_in_alarm or t - st.al_suspect_t < tn.alert_suspect_interval_s:
            return A_NONE
        st.al_suspect_t = t
        return _emit(st, A_SUSPECT, rotor, 0, f if sized else np.nan, t)
    if status == S_HEALTHY and st.al_kind != A_NONE and st.al_kind != A_CLEARED:
        st.al_in_alarm = False
        return _emit(st, A_CLEARED, 0, 0, 0.0, t)
    return A_NONE


def make_alert(code: int, t_s: float, status_code: int, rotor: int, alt: int, f: float) -> Alert:
    """The :class:`Alert` (text and severity) for an alert code of :func:`alert_update`."""
    status = STATUS_BY_CODE[int(status_code)].value
    f = None if math.isnan(f) else float(f)       # NaN: not sized yet
    if code == A_FAULT:
        return Alert(t_s, "CRITICAL", fault_text(rotor, f), status, rotor, f)
    if code == A_AMBIG:
        a, b = sorted((rotor, alt))
        what = "losing thrust" if f is None else f"thrust {round(100 * f):d}%"
        return Alert(t_s, "WARNING", f"FDI: motor {a} or {b} {what} (ambiguous)"[:MAX_TEXT], status, rotor, f)
    if code == A_SUSPECT:
        text = f"FDI: suspect motor {rotor}" + ("" if f is None else f" (f={f:.2f})")
        return Alert(t_s, "WARNING", text[:MAX_TEXT], status, rotor, f)
    if code == A_CLEARED:
        return Alert(t_s, "NOTICE", "FDI: cleared, motors nominal", Status.HEALTHY.value, 0, None)
    if code == A_NOT_SPINNING:
        pwm = 0.0 if f is None else f
        return Alert(t_s, "CRITICAL", not_spinning_text(rotor, pwm, alt), status, rotor, None, pwm, rpm=float(alt),
                     detail=f"motor {rotor} not spinning (command {round(pwm):d} us, {alt:d} rpm)")
    if code in _COMMAND_ALERTS:
        return Alert(t_s, "CRITICAL", command_text(code, rotor, f), status, rotor, None,
                     None if f is None or code == A_OUTPUT_REMOVED else f)
    if code == A_UNLOADED:
        pct = round(100 * f)
        return Alert(t_s, "WARNING", f"FDI: motor {rotor} unloaded: {pct:d}% fast, prop damaged?"[:MAX_TEXT],
                     status, rotor, None, speed_ratio=float(f),
                     detail=f"motor {rotor} unloaded: spins {pct:d} % fast for its command: "
                            "damaged or lost propeller?")
    if code == A_RPM_MISMATCH:
        pct = round(100 * abs(f))
        way = "fast" if f > 0 else "slow"
        return Alert(t_s, "WARNING", f"FDI: motor {rotor} spins {pct:d}% {way} for its command"[:MAX_TEXT],
                     status, rotor, None, speed_ratio=float(f),
                     detail=f"motor {rotor} spins {pct:d} % {way}er than its command gives "
                            "(ESC telemetry against the vehicle file's thrust curve)")
    raise ValueError(f"unknown alert code {code}")


def not_spinning_text(rotor: int, pwm_us: float, rpm: int) -> str:
    """The CRITICAL of a motor commanded above idle that does not spin (at most 50 characters:
    "command" becomes "cmd", then the rpm is dropped, before the text would be cut)."""
    for word in ("command", "cmd"):
        text = f"FDI: motor {rotor} not spinning ({word} {round(pwm_us):d} us, {rpm:d} rpm)"
        if len(text) <= MAX_TEXT:
            return text
    return f"FDI: motor {rotor} not spinning (cmd {round(pwm_us):d} us)"[:MAX_TEXT]


def start_trim_text(trim: dict) -> str:
    """The WARNING for a motor weak before the detector started
    (:attr:`mavfdi.monitor.Detector.start_trim` with a motor), as the live monitor and
    the MAVProxy module both say it."""
    return f"FDI: motor {trim['motor']} weak from start (trim f={trim['f']:.2f})"[:MAX_TEXT]


def trim_spread_line(ts: dict) -> str:
    """One console line for a learned trim spread (:attr:`mavfdi.monitor.Detector.trim_spread`,
    the JSON's ``vehicle.trim_spread``), as analyze and the monitor's summary print it."""
    sd = ts["motor_f_sd"]
    span = f"{min(sd):.3f}" if max(sd) - min(sd) < 0.0005 else f"{min(sd):.3f}-{max(sd):.3f}"
    scale = f" over ~{ts['time_scale_s']:.0f} s" if ts.get("time_scale_s") else ""
    return (f"trim drift: f wanders by +/-{span} (1 sigma){scale}, learned from {ts['learned_s']:.0f} s "
            f"of healthy flight (prior weight {100 * ts['prior_weight']:.0f} %)")


def rotor_speed_line(sources: list[str], esc_samples: int = 0) -> str:
    """One console line for the JSON's ``vehicle.rotor_speed`` (per motor "ESC telemetry" or
    "command")."""
    meas = [i + 1 for i, s in enumerate(sources) if s == "ESC telemetry"]
    if not meas:
        why = "no ESC telemetry in the log" if not esc_samples else "ESC telemetry not fresh enough"
        return f"rotor speed: from the command's thrust curve on every motor ({why})"
    if len(meas) == len(sources):
        return f"rotor speed: measured (ESC telemetry) on every motor ({esc_samples} ESC samples)"
    cmd = [i + 1 for i, s in enumerate(sources) if s != "ESC telemetry"]
    return (f"rotor speed: measured (ESC telemetry) on motor(s) {', '.join(map(str, meas))}, "
            f"from the command on {', '.join(map(str, cmd))}")


def command_text(code: int, rotor: int, pwm_us: float | None) -> str:
    """The text of a command-fault alert (``pwm_us`` the output's PWM, us)."""
    if code == A_OUTPUT_REMOVED:
        return f"FDI: motor {rotor} output removed"
    what = "stuck" if code == A_OUTPUT_STUCK else "frozen"
    return f"FDI: motor {rotor} output {what} at {round(pwm_us):d} us"[:MAX_TEXT]
