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
  is None (not a thrust fraction); its ``pwm_us`` holds the PWM.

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
A_OUTPUT_FROZEN, A_OUTPUT_STUCK, A_OUTPUT_REMOVED = 5, 6, 7
_COMMAND_ALERTS = (A_OUTPUT_FROZEN, A_OUTPUT_STUCK, A_OUTPUT_REMOVED)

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

    def to_json(self) -> dict:
        d = {"t_s": round(self.t_s, 3), "severity": self.severity, "text": self.text,
             "status": self.status, "rotor": self.rotor or None,
             "f": None if self.f is None else round(self.f, 3)}
        if self.pwm_us is not None:
            d["pwm_us"] = round(self.pwm_us, 1)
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
def command_alert_update(st, t, kind, rotor, value):
    """A standing command fault (``kind`` a :mod:`mavfdi.command_checks` CC_* code,
    ``rotor`` 1-based, ``value`` the PWM, us) -> the alert code to send: one
    CRITICAL per motor and kind (a frozen output that then drops to its limit is
    news; the same state again is not).  While it stands, the thrust-fault policy
    is silent; when it ends, :func:`alert_update` clears it as any alarm."""
    code = A_OUTPUT_FROZEN + kind - 1         # CC_FROZEN 1, CC_STUCK 2, CC_REMOVED 3
    if st.al_kind == code and st.al_rotor == rotor:
        return A_NONE
    st.al_fault_t0 = t
    return _emit(st, code, rotor, 0, value, t)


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
    if code in _COMMAND_ALERTS:
        return Alert(t_s, "CRITICAL", command_text(code, rotor, f), status, rotor, None,
                     None if f is None or code == A_OUTPUT_REMOVED else f)
    raise ValueError(f"unknown alert code {code}")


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


def command_text(code: int, rotor: int, pwm_us: float | None) -> str:
    """The text of a command-fault alert (``pwm_us`` the output's PWM, us)."""
    if code == A_OUTPUT_REMOVED:
        return f"FDI: motor {rotor} output removed"
    what = "stuck" if code == A_OUTPUT_STUCK else "frozen"
    return f"FDI: motor {rotor} output {what} at {round(pwm_us):d} us"[:MAX_TEXT]
