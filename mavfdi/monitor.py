"""The one orchestrator: samples in, per-step status and alerts out, one per vehicle.

:class:`Detector` follows one vehicle.  It holds the last rotor command, runs
the motor-lag model on the input side (so lag is never mistaken for a fault),
checks that the data are fresh, armed and fast enough, steps the observer on
every gyro sample, and hands the extended state to the isolation stage.

Input validity (each gives a status, never a fault):

* gyro NaN/inf: the sample is dropped and counted;
* a gap in gyro or servo data longer than ``stale_s``, a clock reset (reboot,
  time going backwards): ``stale``, the observer resets;
* PWM of 0, >= 2500 (65535) or at/below ``pwm_min`` on any motor, or
  HEARTBEAT disarmed: ``disarmed``, the observer resets;
* gyro or servo rate below ``min_gyro_hz`` / ``min_servo_hz``: ``low_rate``;
* mean commanded thrust below ``airborne_frac`` of the hover thrust the
  vehicle file implies, until it first exceeds it, and again once it stays
  below half of that for ``ground_hold_s``: ``on_ground`` (armed, idling or taking off: the ground
  holds the vehicle, so nothing is learned or tested), the observer resets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .alerts import Alert, AlertPolicy
from .isolation import STATUS_CODES, IsolationResult, Isolator, Status
from .observer import AdaptiveSTESO
from .samples import ArmedSample, ClockReset, GyroSample, ParamSample, Sample, ServoSample
from .tuning import Tuning
from .vehicle import Vehicle

#: MOT_* parameter -> EscMap field
ESC_PARAMS = {
    "MOT_PWM_MIN": "pwm_min",
    "MOT_PWM_MAX": "pwm_max",
    "MOT_SPIN_MIN": "spin_min",
    "MOT_SPIN_MAX": "spin_max",
    "MOT_THST_EXPO": "thrust_expo",
}


@dataclass
class Step:
    """What one gyro sample produced (arrays are copies; safe to keep)."""

    t_s: float
    status: Status
    rotor: int            # 1-based, 0 = none
    f_hat: np.ndarray     # (n,), 1 = healthy
    w: np.ndarray         # (3,) rad/s^2, extended state
    k: np.ndarray         # (3,) eq (13)
    l: np.ndarray         # (3,) eq (14)
    eps: np.ndarray       # (3,) rad/s
    z: float              # test statistic, sigmas
    z_axis: np.ndarray    # (3,) per-axis normalised residual
    f_sigma: float        # 1-sigma uncertainty of the faulty rotor's f-hat
    alt_rotor: int = 0    # 1-based second candidate when ambiguous


class History:
    """Per-step arrays of a whole run, grown in chunks (for reports and plots)."""

    def __init__(self, n_motors: int):
        self.n = n_motors
        self._rows: list[np.ndarray] = []
        self._buf = np.empty((4096, self.width))
        self._i = 0

    @property
    def width(self) -> int:
        return 5 + self.n + 3 * 5 + 1  # t status rotor z f_sigma | f | w k l eps z_axis | alt

    def append(self, s: Step) -> None:
        if self._i == len(self._buf):
            self._rows.append(self._buf)
            self._buf = np.empty_like(self._buf)
            self._i = 0
        row = self._buf[self._i]
        row[0] = s.t_s
        row[1] = STATUS_CODES[s.status]
        row[2] = s.rotor
        row[3] = s.z
        row[4] = s.f_sigma
        n = self.n
        row[5:5 + n] = s.f_hat
        o = 5 + n
        row[o:o + 3] = s.w
        row[o + 3:o + 6] = s.k
        row[o + 6:o + 9] = s.l
        row[o + 9:o + 12] = s.eps
        row[o + 12:o + 15] = s.z_axis
        row[o + 15] = s.alt_rotor
        self._i += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """Column arrays: t_s, status (codes), rotor, z, f_sigma, f_hat (N,n), w, k, l, eps, z_axis (N,3)."""
        a = np.concatenate(self._rows + [self._buf[: self._i]]) if (self._rows or self._i) else np.empty((0, self.width))
        return history_columns(a, self.n)


def history_columns(a: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Split history rows (N, 5 + n + 16), the layout :meth:`History.append` writes, into columns."""
    o = 5 + n
    return {
        "t_s": a[:, 0], "status": a[:, 1].astype(int), "rotor": a[:, 2].astype(int),
        "z": a[:, 3], "f_sigma": a[:, 4], "f_hat": a[:, 5:5 + n],
        "w": a[:, o:o + 3], "k": a[:, o + 3:o + 6], "l": a[:, o + 6:o + 9],
        "eps": a[:, o + 9:o + 12], "z_axis": a[:, o + 12:o + 15], "alt_rotor": a[:, o + 15].astype(int),
    }

    def __len__(self) -> int:
        return sum(len(r) for r in self._rows) + self._i


@dataclass
class Counters:
    gyro: int = 0
    servo: int = 0
    gyro_dropped_nonfinite: int = 0
    gyro_dropped_order: int = 0
    resets: int = 0
    params_applied: dict = field(default_factory=dict)


class _RateMeter:
    """Sample rate over the recent past: EWMA of the interval, time constant ~1 s.

    An interval longer than ``max_gap_s`` is a gap (stale), not a rate: the
    meter starts again instead of averaging it in.
    """

    def __init__(self, max_gap_s: float = 0.5):
        self.max_gap_s = max_gap_s
        self.t_last: float | None = None
        self.mean_dt: float | None = None

    def tick(self, t: float) -> None:
        if self.t_last is not None:
            dt = t - self.t_last
            if dt > self.max_gap_s:
                self.mean_dt = None
            elif dt > 0:
                if self.mean_dt is None:
                    self.mean_dt = dt
                else:
                    a = min(1.0, dt / 1.0)
                    self.mean_dt += a * (dt - self.mean_dt)
        self.t_last = t

    def reset(self) -> None:
        self.t_last = None
        self.mean_dt = None

    @property
    def hz(self) -> float:
        return 1.0 / self.mean_dt if self.mean_dt else 0.0


class Detector:
    """Follow one vehicle: feed it :data:`~mavfdi.samples.Sample` objects in time order.

    ``feed`` returns a :class:`Step` for each gyro sample (None otherwise);
    ``alerts`` collects :class:`~mavfdi.alerts.Alert` on status changes;
    ``history`` (when ``keep_history``) keeps every step for reports.
    """

    def __init__(self, vehicle: Vehicle, tuning: Tuning | None = None, *, keep_history: bool = True,
                 observer_factory=None, alert_policy: AlertPolicy | None = None):
        self.vehicle = vehicle
        self.tuning = tuning or Tuning()
        self.observer = (observer_factory or (lambda tn: AdaptiveSTESO(tn.observer_gains())))(self.tuning)
        self.isolator = Isolator(vehicle, self.tuning)
        self.alerts_policy = alert_policy or AlertPolicy()
        self.alerts: list[Alert] = []
        self.history = History(vehicle.n_motors) if keep_history else None
        self.counters = Counters()
        self._J = vehicle.J
        self._B = vehicle.B
        self._servo_idx = vehicle.servo_channels
        self._tau = vehicle.time_constant_s
        # Below this mean Omega^2 the vehicle cannot be flying (see module docstring).
        self._ground_u = self.tuning.airborne_frac * vehicle.hover_omega2()
        self.airborne = False
        self._low_s = 0.0                      # s of low throttle while airborne
        self.u_cmd: np.ndarray | None = None   # (n,) (rad/s)^2 from the last PWM
        self.u_lag: np.ndarray | None = None   # (n,) after the motor-lag model
        self.pwm_valid = False
        self.armed = True                      # until a HEARTBEAT says otherwise
        self.t_gyro: float | None = None
        self.t_servo: float | None = None
        self.gyro_rate = _RateMeter(self.tuning.stale_s)
        self.servo_rate = _RateMeter(self.tuning.stale_s)
        self.status = Status.LEARNING
        self.last: Step | None = None
        self._gyro_prev: np.ndarray | None = None
        self._acc_f: np.ndarray | None = None

    # ----------------------------------------------------------- inputs
    def set_param(self, name: str, value: float) -> bool:
        """Apply a MOT_* parameter; True if it changed the ESC map."""
        key = ESC_PARAMS.get(name)
        if key is None or not math.isfinite(value):
            return False
        if key in ("pwm_min", "pwm_max") and value <= 0:
            return False  # 0 = "use RC3_MIN/MAX": the reader resolves that
        if getattr(self.vehicle.esc, key) == value:
            return False
        try:
            v = self.vehicle.with_esc(**{key: float(value)})
            if v.esc.pwm_max <= v.esc.pwm_min or v.esc.spin_max <= v.esc.spin_min:
                return False
        except (TypeError, ValueError):
            return False
        self.vehicle = v
        self.isolator.set_vehicle(v)
        self.counters.params_applied[name] = float(value)
        return True

    def feed(self, sample: Sample) -> Step | None:
        if isinstance(sample, GyroSample):
            return self._gyro(sample.t_s, sample.omega_rad_s)
        if isinstance(sample, ServoSample):
            self._servo(sample.t_s, sample.pwm_us)
        elif isinstance(sample, ArmedSample):
            if self.armed and not sample.armed:
                self._reset()
            self.armed = sample.armed
        elif isinstance(sample, ParamSample):
            self.set_param(sample.name, sample.value)
        elif isinstance(sample, ClockReset):
            self._reset()
            self.t_gyro = self.t_servo = None
            self.gyro_rate.reset()
            self.servo_rate.reset()
        return None

    def _servo(self, t: float, pwm_all: np.ndarray) -> None:
        self.counters.servo += 1
        self.servo_rate.tick(t)
        pwm = np.asarray(pwm_all, dtype=float)[self._servo_idx]
        esc = self.vehicle.esc
        # Motors stopped (disarmed, or MOT_SAFE_DISARM's 0): any output at or below
        # pwm_min, or an impossible value (65535, NaN).  Armed ArduPilot idles at
        # pwm_min + spin_arm * range, above pwm_min.
        valid = bool(np.all(np.isfinite(pwm)) and np.all(pwm > esc.pwm_min) and np.all(pwm < 2500.0))
        self.pwm_valid = valid
        self.t_servo = t
        if valid:
            self.u_cmd = self.vehicle.pwm_to_omega2(pwm)

    def _reset(self) -> None:
        self.counters.resets += 1
        self.observer.reset(None)
        self.isolator.reset()
        self.u_lag = None
        self._gyro_prev = None
        self._acc_f = None

    # -------------------------------------------------------------- step
    def _gyro(self, t: float, omega: np.ndarray) -> Step | None:
        tn = self.tuning
        omega = np.asarray(omega, dtype=float)
        if not np.all(np.isfinite(omega)):
            self.counters.gyro_dropped_nonfinite += 1
            return None
        if self.t_gyro is not None and t <= self.t_gyro:
            self.counters.gyro_dropped_order += 1
            return None
        self.counters.gyro += 1
        self.gyro_rate.tick(t)
        dt = t - self.t_gyro if self.t_gyro is not None else 0.0
        self.t_gyro = t

        status = None
        if dt > tn.stale_s:
            status = Status.STALE
            self.gyro_rate.reset()
            self.gyro_rate.tick(t)
        elif self.t_servo is None or t - self.t_servo > tn.stale_s:
            status = Status.STALE
        elif not self.armed or not self.pwm_valid or self.u_cmd is None:
            status = Status.DISARMED
        elif (self.gyro_rate.mean_dt is not None and self.gyro_rate.hz < tn.min_gyro_hz) or (
                self.servo_rate.mean_dt is not None and self.servo_rate.hz < tn.min_servo_hz):
            status = Status.LOW_RATE
        else:
            # Hysteresis: airborne from airborne_frac of hover thrust up, back on
            # the ground only below half of that (a descent throttles down too).
            um = self.u_cmd.mean()
            if um >= self._ground_u:
                self.airborne = True
                self._low_s = 0.0
            elif um < 0.5 * self._ground_u:
                # in flight, only a sustained low throttle (ground_hold_s) is a
                # landing: an aggressive manoeuvre idles every motor briefly
                self._low_s += dt
                if self._low_s >= tn.ground_hold_s:
                    self.airborne = False
            else:
                self._low_s = 0.0
            if not self.airborne:
                status = Status.GROUND
        if status is not None:
            if self.observer.initialised or self.u_lag is not None:
                self._reset()
            return self._emit(t, status, None)

        # Motor lag on the input side: exact first-order step over dt (ZOH input).
        if self.u_lag is None or dt <= 0.0:
            self.u_lag = self.u_cmd.copy()
        elif self._tau > 0:
            self.u_lag += (1.0 - math.exp(-dt / self._tau)) * (self.u_cmd - self.u_lag)
        else:
            self.u_lag = self.u_cmd.copy()
        J = self._J
        tau_cmd = self._B @ self.u_lag                                  # B u, N m
        # eq (10)'s model part over the step, trapezoidal in the gyroscopic term
        # (second order; matters when rates are large and samples sparse).
        gyro_now = np.cross(omega, J * omega)
        gyro_mid = gyro_now if self._gyro_prev is None else 0.5 * (gyro_now + self._gyro_prev)
        self._gyro_prev = gyro_now
        f0 = (-gyro_mid + tau_cmd) / J
        if not self.observer.initialised or dt <= 0.0:
            self.observer.reset(omega, keep_gains=False)
            return self._emit(t, Status.LEARNING, None)
        omega_hat_prev = self.observer.omega_hat
        self.observer.update(dt, omega, f0)
        # The body's actual torque J omega' + omega x J omega, from the rate
        # estimate's derivative (low-passed like the residual); see isolation.
        acc = (self.observer.omega_hat - omega_hat_prev) / dt
        a = 1.0 - math.exp(-dt / max(tn.residual_tau_s, 1e-6))
        self._acc_f = acc if self._acc_f is None else self._acc_f + a * (acc - self._acc_f)
        tau_act = J * self._acc_f + gyro_now
        res = self.isolator.update(dt, J * self.observer.w, self.u_lag, tau_cmd, tau_act)   # eq (21): J w
        return self._emit(t, res.status, res)

    def _emit(self, t: float, status: Status, res: IsolationResult | None) -> Step:
        n = self.vehicle.n_motors
        obs = self.observer
        if res is None:
            step = Step(t, status, 0, np.ones(n), obs.w.copy(), obs.k.copy(), obs.l.copy(),
                        obs.eps.copy(), 0.0, np.zeros(3), float("nan"))
        else:
            step = Step(t, status, res.rotor + 1 if res.rotor >= 0 else 0, res.f_hat.copy(),
                        obs.w.copy(), obs.k.copy(), obs.l.copy(), obs.eps.copy(), res.z,
                        res.z_axis.copy(), res.f_sigma, res.alt_rotor + 1 if res.alt_rotor >= 0 else 0)
        self.status = status
        self.last = step
        if self.history is not None:
            self.history.append(step)
        alert = self.alerts_policy.update(step)
        if alert is not None:
            self.alerts.append(alert)
        return step

    def run(self, samples) -> "Detector":
        """Feed a whole iterable of samples; returns self."""
        for s in samples:
            self.feed(s)
        return self
