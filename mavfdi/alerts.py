"""Status changes -> operator alerts (the text that goes out as STATUSTEXT).

* fault: CRITICAL ``FDI: motor 3 thrust 61% (f=0.61)``; while the fault lasts, a
  new CRITICAL when f-hat has moved (the first alert comes while f-hat is still
  converging): by ``converge_df`` and at most every ``refine_interval_s``
  during the first ``converge_s`` of the fault, then by ``refine_df`` and at
  most every ``late_interval_s``;
* ambiguous: WARNING ``FDI: motor 1 or 3 thrust 70% (ambiguous)``;
* suspect: WARNING ``FDI: suspect motor 3 (f=0.85)``, at most one per
  ``suspect_interval_s``, so a flapping status cannot flood the link;
* cleared (an alarm back to healthy): NOTICE ``FDI: cleared, motors nominal``.

Texts are at most 50 characters (STATUSTEXT's field).  Times are the step's.
"""

from __future__ import annotations

from dataclasses import dataclass

from .isolation import Status

MAX_TEXT = 50


@dataclass(frozen=True)
class Alert:
    t_s: float
    severity: str      # "CRITICAL" | "WARNING" | "NOTICE"
    text: str
    status: str
    rotor: int         # 1-based, 0 = none
    f: float | None

    def to_json(self) -> dict:
        return {"t_s": round(self.t_s, 3), "severity": self.severity, "text": self.text,
                "status": self.status, "rotor": self.rotor or None,
                "f": None if self.f is None else round(self.f, 3)}


def fault_text(rotor: int, f: float) -> str:
    return f"FDI: motor {rotor} thrust {round(100 * f):d}% (f={f:.2f})"[:MAX_TEXT]


class AlertPolicy:
    """Turns the per-step status into alerts, rate-limited."""

    def __init__(self, refine_df: float = 0.05, refine_interval_s: float = 0.2,
                 converge_s: float = 3.0, late_interval_s: float = 5.0, suspect_interval_s: float = 5.0,
                 converge_df: float = 0.02):
        self.converge_df = converge_df
        self.converge_s = converge_s
        self.late_interval_s = late_interval_s
        self.fault_t0 = 0.0
        self.refine_df = refine_df
        self.refine_interval_s = refine_interval_s
        self.suspect_interval_s = suspect_interval_s
        self.last_key: tuple | None = None
        self.last_f: float | None = None
        self.last_t = -1e9
        self.last_suspect_t = -1e9
        self.in_alarm = False

    def update(self, step) -> Alert | None:
        st = step.status
        t = step.t_s
        if st == Status.FAULT:
            f = float(step.f_hat[step.rotor - 1])
            key = ("fault", step.rotor)
            if key != self.last_key:
                self.fault_t0 = t
            else:
                early = t - self.fault_t0 <= self.converge_s
                interval = self.refine_interval_s if early else self.late_interval_s
                df = self.converge_df if early else self.refine_df
                if abs(f - self.last_f) < df or t - self.last_t < interval:
                    return None
            return self._emit(key, Alert(t, "CRITICAL", fault_text(step.rotor, f), st.value, step.rotor, f))
            return None
        if st == Status.AMBIGUOUS:
            f = float(step.f_hat[step.rotor - 1])
            key = ("ambiguous", step.rotor, step.alt_rotor)
            if key != self.last_key:
                a, b = sorted((step.rotor, step.alt_rotor))
                text = f"FDI: motor {a} or {b} thrust {round(100 * f):d}% (ambiguous)"[:MAX_TEXT]
                return self._emit(key, Alert(t, "WARNING", text, st.value, step.rotor, f))
            return None
        if st == Status.SUSPECT:
            if self.in_alarm or t - self.last_suspect_t < self.suspect_interval_s:
                return None
            f = float(step.f_hat[step.rotor - 1])
            self.last_suspect_t = t
            return self._emit(("suspect", step.rotor),
                              Alert(t, "WARNING", f"FDI: suspect motor {step.rotor} (f={f:.2f})", st.value,
                                    step.rotor, f))
        if st == Status.HEALTHY and self.last_key is not None and self.last_key[0] != "cleared":
            alert = Alert(t, "NOTICE", "FDI: cleared, motors nominal", st.value, 0, None)
            self.in_alarm = False
            return self._emit(("cleared",), alert)
        return None

    def _emit(self, key: tuple, alert: Alert) -> Alert:
        self.last_key = key
        self.last_f = alert.f
        self.last_t = alert.t_s
        if key[0] in ("fault", "ambiguous"):
            self.in_alarm = True
        return alert
