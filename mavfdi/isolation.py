r"""Fault detection, isolation and reconstruction from the ESO's extended state.

At convergence (eq 21) :math:`J w = -B (I - F) u + \Delta M`.  The paper splits
this by axis for the "+" frame (eq 22), tests :math:`|w_1|, |w_2| > \bar w`
(eq 23) to find the faulty *pair*, and solves least squares over the pair's
columns (eqs 25, 28; X frame by sums and differences, eq 30).

This module generalises that to any frame a vehicle file describes:

* **Baseline ("a fault is a change").**  A real vehicle is never trimmed: a CG
  offset or one stronger motor gives a constant torque from take-off.  While
  the vehicle flies healthy we learn the trim torque :math:`\tau_0` and the
  disturbance level :math:`\sigma_j` per axis (``settle_s + learn_s`` after a
  (re)start: 3 s by default), and test :math:`r = J w - \tau_0`.
* **Single-rotor hypotheses (eqs 25/28 with one column).**  For rotor i with
  column :math:`c_i = B_{:,i} u_i` a loss :math:`\theta_i = 1 - f_i` gives
  :math:`r = -c_i \theta_i`.  Weighted least squares, weights
  :math:`W = \operatorname{diag}(1/\sigma_j^2)` (axes weighted by their
  disturbance level, so that yaw, whose effectiveness is ~25x smaller, does not
  dominate), gives

  .. math:: \hat\theta_i = -\frac{c_i^T W r}{c_i^T W c_i},\qquad
            \chi^2_i = \frac{(c_i^T W r)^2}{c_i^T W c_i}\ \text{if}\ \hat\theta_i > 0.

  Within the paper's pair the two rotors push the residual in opposite
  directions, so the sign (:math:`\hat\theta_i > 0`, thrust can only be lost)
  and the yaw row name the single rotor.  The other rotors' losses come from
  the pair (best, i) fit, as the paper's eqs (25)/(28) fit their pairs, and
  :math:`\hat f_i = 1 - \operatorname{clip}(\hat\theta_i, -0.5, 1)`.  The
  named rotor's own loss is sized from the roll and pitch rows (yaw is the
  least well modelled axis).  The normal equations are averaged exponentially
  over ``f_tau_s`` (fast) and, for the reported f-hat, over up to
  ``f_slow_tau_s`` since the last change (restarted when the two disagree).
* **Test (generalised eq 23) with persistence.**  Two residuals are tested,
  low-passed over ``residual_tau_s`` (fast, large losses) and ``slow_tau_s``
  (small losses, against that residual's own learned level).  The best
  rotor's :math:`z = \sqrt{\chi^2}` over its threshold (``z_threshold``,
  ``z_slow_threshold``; raised while the baseline is young, ``warm_s``) *and*
  a loss above ``min_loss`` is "suspect"; held for ``persist_s`` it is a
  "fault".  When the second-best rotor explains nearly as much
  (``ambiguity_ratio``) the status is "ambiguous", and the pair is held.
* **Model error is not a fault.**  Coefficient, expo and lag errors scale
  with the torque the vehicle spends on manoeuvres, so the per-axis sigma is
  widened by ``model_error_frac`` times that torque about its learned trim.
  The manoeuvre torque is taken per axis as the smaller of the commanded torque
  :math:`B u` and the body's actual torque :math:`J\dot\omega + \omega\times J\omega`
  (from the rate estimate, independent of ``w``), each about its trim: in a
  manoeuvre both are large, but after a fault in closed loop :math:`B u`
  carries the controller's compensation :math:`B(I-F)u`, and open loop the
  body's torque carries the fault itself.  Either alone would hide the fault
  it contains; the smaller does not.  Manoeuvres raise the uncertainty, not an
  alarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .tuning import Tuning
from .vehicle import Vehicle


class Status(str, Enum):
    """Per-step status. ``str`` values are what JSON and the console show."""

    HEALTHY = "healthy"
    SUSPECT = "suspect"
    FAULT = "fault"
    AMBIGUOUS = "ambiguous"
    STALE = "stale"
    LEARNING = "learning"
    DISARMED = "disarmed"
    LOW_RATE = "low_rate"
    GROUND = "on_ground"

    @property
    def is_alarm(self) -> bool:
        return self in (Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS)


STATUS_CODES = {s: i for i, s in enumerate(Status)}
STATUS_BY_CODE = list(Status)


@dataclass
class IsolationResult:
    """One step's verdict: status, rotor (0-based or -1), f-hat per rotor (n,),
    the test statistic z (sigmas), per-axis normalised residual (3,), and the
    alternative rotor when ambiguous."""

    status: Status
    rotor: int
    f_hat: np.ndarray
    z: float
    z_axis: np.ndarray
    f_sigma: float
    alt_rotor: int = -1


def pair_estimate(B: np.ndarray, u: np.ndarray, Jw: np.ndarray, pair: tuple[int, int]) -> np.ndarray:
    """The paper's eqs (25)/(28): f-bar of a rotor pair by unweighted least squares.

    ``B`` (3, n) N m/(rad/s)^2, ``u`` (n,) (rad/s)^2, ``Jw`` (3,) N m, ``pair``
    0-based indices.  Returns (2,): ``1 + diag(u_p)^-1 (B_p^T B_p)^-1 B_p^T J w``.
    """
    Bp = B[:, list(pair)]
    sol = np.linalg.solve(Bp.T @ Bp, Bp.T @ Jw)  # (B^T B)^-1 B^T J w
    return 1.0 + sol / u[list(pair)]              # eq (25) / (28)


def single_rotor_fit(C: np.ndarray, r: np.ndarray, inv_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted single-column least squares for every rotor.

    ``C`` (3, n): column i is ``B[:, i] * u_i`` (N m per unit loss);
    ``r`` (3,) residual torque N m; ``inv_var`` (3,) 1/N^2 m^2.
    Returns ``theta`` (n,) (loss, unclipped) and ``chi2`` (n,) (0 where theta <= 0).
    """
    cw = C * inv_var[:, None]                    # W c_i
    num = -(cw * r[:, None]).sum(axis=0)         # -c_i^T W r
    den = (cw * C).sum(axis=0)                   # c_i^T W c_i
    den = np.where(den > 0, den, np.inf)
    theta = num / den
    chi2 = np.where(theta > 0, num * num / den, 0.0)
    return theta, chi2


def conditional_losses(G: np.ndarray, g: np.ndarray, best: int) -> np.ndarray:
    """Loss of every rotor given that ``best`` carries the fault (eqs 25/28 generalised).

    ``G`` (n, n) and ``g`` (n,) are the weighted normal equations
    ``G = sum C^T W C``, ``g = -sum C^T W r`` (one step, or accumulated over a
    window).  The best rotor gets its single-rotor estimate ``g_b / G_bb``; each
    other rotor i gets the least-squares fit over the pair (best, i), as the
    paper solves its pairs (1, 3) and (2, 4), so theta_i ~ 0 when ``best``
    alone explains the residual.  Parallel columns (no data can separate them)
    fall back to the single fit.  Returns theta (n,).
    """
    d = np.diag(G).copy()
    d_safe = np.where(d > 0, d, np.inf)
    single = g / d_safe
    aa, ga = G[best, best], g[best]
    ab = G[best]
    det = aa * d - ab * ab
    ok = det > 1e-9 * aa * d
    pair = np.where(ok, (aa * g - ab * ga) / np.where(ok, det, 1.0), single)
    pair[best] = single[best]
    return pair


def _argmax_last(x: np.ndarray, exclude: int = -1) -> int:
    """Index of the largest entry, the highest index on ties (``argsort(x)[::-1][0]``)."""
    best = -1
    for i in range(len(x)):
        if i != exclude and (best < 0 or x[i] >= x[best]):
            best = i
    return best


class Isolator:
    """Baseline learning, weighted single-rotor isolation, threshold + persistence."""

    def __init__(self, vehicle: Vehicle, tuning: Tuning):
        self.vehicle = vehicle
        self.tuning = tuning
        self.B = vehicle.B
        self.n = vehicle.n_motors
        # Torque authority of one rotor at hover per axis, N m: sigma floor.
        authority = np.abs(self.B).max(axis=1) * vehicle.hover_omega2()
        self.sigma_floor = tuning.sigma_floor_frac * authority
        self.baseline_ready = False
        self._learned_s = 0.0
        self.tau0 = np.zeros(3)       # trim of J w, N m
        self.act0 = np.zeros(3)       # trim of the actual torque B u + J w, N m
        self.cmd0 = np.zeros(3)       # trim of the commanded torque B u, N m
        self.var_d = self.sigma_floor**2
        self.var_s = self.sigma_floor**2
        self.reset()

    def set_vehicle(self, vehicle: Vehicle) -> None:
        """New ESC values (MOT_* params); geometry and baseline stay."""
        self.vehicle = vehicle

    def reset(self) -> None:
        """After a gap or reboot: settle again; a learned baseline is kept."""
        self.t_run = 0.0          # valid time since reset, s
        self.r_f = None           # fast-filtered residual (3,), N m
        self.r_s = None           # slow-filtered residual (3,), N m
        self.over_s = 0.0         # time the test has been over threshold
        self.under_s = 0.0
        self.G = None             # (n, n) EW normal equations of the f-hat fit, f_tau_s
        self.g = None             # (n,)
        self.Gs = None            # the same over f_slow_tau_s
        self.gs = None
        self.d = self.h = None    # (n,) roll/pitch-only single-rotor normal equations, fast
        self.ds = self.hs = None  # and slow
        self.since_change = 0.0   # s since the slow f-hat average restarted
        self.state = Status.LEARNING
        self.fault_rotor = -1
        self.alt_rotor = -1       # the other candidate of an ambiguous fault, held with it
        # learning accumulators: sums of r_f, r_f^2, r_s^2, tau_act, tau_cmd
        self._n = 0
        self._sum = np.zeros(3)
        self._sumsq = np.zeros(3)
        self._sum_s = np.zeros(3)
        self._sumsq_s = np.zeros(3)
        self._sum_act = np.zeros(3)
        self._sum_cmd = np.zeros(3)

    def update(self, dt: float, Jw: np.ndarray, u: np.ndarray, tau_cmd: np.ndarray,
               tau_act: np.ndarray) -> IsolationResult:
        """One step. ``Jw`` (3,) N m (eq 21's left side), ``u`` (n,) (rad/s)^2 as
        the observer used it, ``tau_cmd`` (3,) = B u and ``tau_act`` (3,) =
        J omega' + omega x J omega (the body's actual torque), N m."""
        tn = self.tuning
        self.t_run += dt
        r_raw = Jw - self.tau0
        a = 1.0 - math.exp(-dt / tn.residual_tau_s) if tn.residual_tau_s > 0 else 1.0
        a_s = 1.0 - math.exp(-dt / tn.slow_tau_s) if tn.slow_tau_s > 0 else 1.0
        self.r_f = r_raw.copy() if self.r_f is None else self.r_f + a * (r_raw - self.r_f)
        self.r_s = r_raw.copy() if self.r_s is None else self.r_s + a_s * (r_raw - self.r_s)
        r, rs = self.r_f, self.r_s
        # Per-axis variance: learned disturbance + model error in manoeuvres + floor.
        tau_dev = np.minimum(np.abs(tau_act - self.act0), np.abs(tau_cmd - self.cmd0))
        var_w = (tn.model_error_frac * tau_dev) ** 2 + self.sigma_floor**2
        var = self.var_d + var_w
        inv_var = 1.0 / var
        inv_var_s = 1.0 / (self.var_s + var_w)
        z_axis = np.abs(r) / np.sqrt(var)
        C = self.B * u[None, :]
        # Two tests of the generalised eq (23): fast (residual_tau_s) for large
        # losses, slow (slow_tau_s, against the slow residual's own learned
        # level) for small ones, which band-limited gusts would otherwise hide.
        theta, chi2 = single_rotor_fit(C, r, inv_var)
        theta_s, chi2_s = single_rotor_fit(C, rs, inv_var_s)
        best_f = _argmax_last(chi2)
        best_s = _argmax_last(chi2_s)
        z_f = math.sqrt(chi2[best_f])
        z_s = math.sqrt(chi2_s[best_s])
        # f-hat: exponentially weighted normal equations, fast and slow; the slow
        # one is reported, and restarts from the fast one when they disagree
        # (a change), so steps are followed quickly and steady losses averaged.
        CW = C * inv_var[:, None]
        GC, gC = CW.T @ C, -(CW.T @ r)
        # The named rotor's own loss is sized from the roll and pitch rows only:
        # yaw is the least well modelled axis (rotor drag, yaw-rate damping are
        # not in eq 5), and a spinning vehicle after a large loss makes it worse.
        dC = (CW[:2] * C[:2]).sum(axis=0)
        hC = -(CW[:2] * r[:2, None]).sum(axis=0)
        af = 1.0 - math.exp(-dt / tn.f_tau_s) if tn.f_tau_s > 0 else 1.0
        afs = 1.0 - math.exp(-dt / tn.f_slow_tau_s) if tn.f_slow_tau_s > 0 else 1.0
        if self.G is None:
            self.G, self.g, self.d, self.h = GC.copy(), gC.copy(), dC.copy(), hC.copy()
            self.Gs, self.gs, self.ds, self.hs = GC.copy(), gC.copy(), dC.copy(), hC.copy()
        else:
            self.G += af * (GC - self.G)
            self.g += af * (gC - self.g)
            self.d += af * (dC - self.d)
            self.h += af * (hC - self.h)
            # The slow average is a running mean since its last restart, up to
            # f_slow_tau_s: right after a change it follows like the fast one.
            self.since_change += dt
            afs = max(afs, dt / (tn.f_tau_s + self.since_change))
            self.Gs += afs * (GC - self.Gs)
            self.gs += afs * (gC - self.gs)
            self.ds += afs * (dC - self.ds)
            self.hs += afs * (hC - self.hs)
        named = self.fault_rotor if self.fault_rotor >= 0 else best_f
        th_fast = conditional_losses(self.G, self.g, named)
        th_slow = conditional_losses(self.Gs, self.gs, named)
        if self.d[named] > 0 and self.ds[named] > 0:
            th_fast[named] = self.h[named] / self.d[named]
            th_slow[named] = self.hs[named] / self.ds[named]
        # A change: the estimates part by f_change, or, within f_tau_s * 4 of the
        # last restart (the fast one may still be converging), by half of it.
        lim = tn.f_change if self.since_change > 4.0 * tn.f_tau_s else 0.5 * tn.f_change
        if abs(th_fast[named] - th_slow[named]) > lim:
            self.Gs, self.gs = self.G.copy(), self.g.copy()
            self.ds, self.hs = self.d.copy(), self.h.copy()
            self.since_change = 0.0
            th_slow = th_fast
        # f-hat in [0, 1.5]: clipping at 1 would bias the mean of a noisy healthy
        # estimate downwards; a value above 1 reads "stronger than the model".
        f_hat = 1.0 - np.clip(th_slow, -0.5, 1.0)
        z = max(z_f, z_s)
        den_best = float((C[:, best_f] ** 2 * inv_var).sum())
        f_sigma = 1.0 / math.sqrt(den_best) if den_best > 0 else float("inf")

        # --- settle, then learn the baseline (a fault is a change)
        if self.t_run < tn.settle_s:
            self.state = Status.LEARNING
            return IsolationResult(Status.LEARNING, -1, f_hat, z, z_axis, f_sigma)
        if not self.baseline_ready:
            # tau0 is still 0 here, so r and rs are the filtered J w itself.
            self._n += 1
            self._sum += r
            self._sumsq += r * r
            self._sum_s += rs
            self._sumsq_s += rs * rs
            self._sum_act += tau_act
            self._sum_cmd += tau_cmd
            if self.t_run >= tn.settle_s + tn.learn_s and self._n >= 5:
                mean = self._sum / self._n
                mean_s = self._sum_s / self._n
                self.tau0 = mean
                self.act0 = self._sum_act / self._n
                self.cmd0 = self._sum_cmd / self._n
                self.var_d = np.maximum(self._sumsq / self._n - mean**2, 0.0)
                self.var_s = np.maximum(self._sumsq_s / self._n - mean_s**2, 0.0)
                self.baseline_ready = True
                self._learned_s = 0.0
                self.r_f = r - self.tau0
                self.r_s = rs - self.tau0
            return IsolationResult(Status.LEARNING, -1, f_hat, z, z_axis, f_sigma)

        # --- generalised eq (23) with persistence.  Until the baseline has seen
        # warm_s of healthy flight its disturbance level is a rough estimate, so
        # the threshold starts higher (x sqrt(warm_s / learned)) and relaxes.
        learned = tn.learn_s + self._learned_s
        warm = max(1.0, math.sqrt(tn.warm_s / learned))
        over_f = z_f > tn.z_threshold * warm and theta[best_f] > tn.min_loss
        # The slow residual restarts with a (re)start; its test waits until it has
        # averaged over two of its time constants, as its learned level assumes.
        slow_ready = self.t_run >= tn.settle_s + 2.0 * tn.slow_tau_s
        over_sl = slow_ready and z_s > tn.z_slow_threshold * warm and theta_s[best_s] > tn.min_loss
        over = over_f or over_sl
        if over_f or not over_sl:
            best, th_b, ch = best_f, theta, chi2
        else:
            best, th_b, ch = best_s, theta_s, chi2_s
        second = _argmax_last(ch, exclude=best) if self.n > 1 else -1
        if over:
            self.over_s += dt
            self.under_s = 0.0
        else:
            self.under_s += dt
            self.over_s = 0.0

        ambiguous = (second >= 0 and ch[second] >= tn.ambiguity_ratio * ch[best]
                     and th_b[second] > tn.min_loss)
        prev = self.state
        if over:
            if prev in (Status.FAULT, Status.AMBIGUOUS):
                pass  # a declared fault keeps its rotor until it clears
            elif self.over_s >= tn.persist_s:
                self.state = Status.AMBIGUOUS if ambiguous else Status.FAULT
                self.fault_rotor = best
                self.alt_rotor = second if ambiguous else -1
            else:
                self.state = Status.SUSPECT
        else:
            if prev in (Status.FAULT, Status.AMBIGUOUS) and self.under_s < tn.clear_s:
                pass  # hold the fault until it has been clear for clear_s
            else:
                self.state = Status.HEALTHY
                self.fault_rotor = -1
                self.alt_rotor = -1

        # Baseline and disturbance levels keep tracking while healthy and the
        # residual is unremarkable (both tests under 0.8 of their thresholds): a loss too
        # small to trip the test must not be learned into the baseline, and a
        # gate at 4 sigma barely truncates the variance.
        if (self.state == Status.HEALTHY and z_f < tn.learn_gate * tn.z_threshold
                and z_s < tn.learn_gate * tn.z_slow_threshold):
            self._learned_s += dt
            # The trims follow slowly (baseline_tau_s), so a loss under the test's
            # threshold is not absorbed within a flight's minute; the levels are a
            # running mean until warm, then follow at the same pace.
            bm = 1.0 - math.exp(-dt / tn.baseline_tau_s)
            bv = max(bm, dt / (tn.learn_s + self._learned_s))
            self.tau0 = self.tau0 + bm * r
            self.act0 = self.act0 + bm * (tau_act - self.act0)
            self.cmd0 = self.cmd0 + bm * (tau_cmd - self.cmd0)
            self.var_d = self.var_d + bv * (r * r - self.var_d)
            self.var_s = self.var_s + bv * (rs * rs - self.var_s)

        rotor = self.fault_rotor if self.state in (Status.FAULT, Status.AMBIGUOUS) else (
            best if self.state == Status.SUSPECT else -1)
        return IsolationResult(self.state, rotor, f_hat, z, z_axis, f_sigma,
                               alt_rotor=self.alt_rotor if self.state == Status.AMBIGUOUS else -1)
