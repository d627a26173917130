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
  (re)start: 3 s by default), and test :math:`r = J w - \tau_0 \bar u / \bar u_0`:
  the trim scales with the thrust (mean rotor input :math:`\bar u`, learned at
  :math:`\bar u_0`; ``trim_thrust_share``), as a CG offset's or a tilted motor's
  torque does, so a hard manoeuvre's thrust cut does not leave the trim behind as a
  residual.  A
  calibrated vehicle (:mod:`mavfdi.calibration`) starts :math:`\tau_0` from its
  calibrated trim instead, scaled by this flight's mean rotor input, so a rotor
  that was weak before take-off shows from the first test; the trim learning
  may then follow a CG change, but only within ``band_sigmas`` of the
  calibrated spread.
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
  ``f_slow_tau_s`` since the last change (restarted when the two disagree:
  at once while a decision is near, after ``f_change_hold_s`` of disagreement
  in a steady state, where a manoeuvre's model error parts them briefly).  f-hat
  is sized against a trim of its own, a running mean of the quiet healthy steps
  (``trim_f_gate``).
* **Test (generalised eq 23) with persistence.**  Two residuals are tested,
  low-passed over ``residual_tau_s`` (fast, large losses) and ``slow_tau_s``
  (small losses, against that residual's own learned level, which starts
  from its spread in the learning window plus the trim's standard error).  The best
  rotor's :math:`z = \sqrt{\chi^2}` over its threshold (``z_threshold``,
  ``z_slow_threshold``; raised while the baseline is young, ``warm_s``) *and*
  a loss above ``min_loss`` is "suspect".  A third test sums the slow one's
  signed statistic per rotor over time (a CUSUM, ``cusum_h``): a small loss
  lasts, a gust averages out.  Held for ``persist_s`` a suspect is a
  "fault" (the hold counts z / (``persist_rate_from`` x threshold) times real
  time, between 1 and ``persist_rate_max``, never less than one servo interval,
  no step counting for more than ``persist_step_frac`` of it: strong evidence is
  declared sooner, one sample after a gap is not enough).  The hold does not grow while the servo
  command the model runs on is older than ``servo_gap_factor`` nominal servo intervals
  (the median of the last ``servo_typical_n``; a dropped or late SERVO_OUTPUT_RAW: in a
  hard manoeuvre the stale command leaves a residual that is the model's, not a loss).  When an output of the
  command the test went over on was at a limit of its range (``servo_limit_frac``)
  or the mixer was swinging (``servo_swing_frac``), the fault waits for
  ``persist_servo_samples`` newer samples: a clipped output can leave its limit
  between samples, and a swinging one passes through commands the model never
  sees.  Evidence of ``limit_waive_ratio`` times the threshold does not wait (a total
  loss).  When the second-best
  rotor explains nearly as much (``ambiguity_ratio``) *and* the data do not tell the two apart (the best
  fit beats the second by less than ``ambiguity_margin_z`` sigmas) the status
  is "ambiguous", and the pair is held until the data name one of them.  The
  margin matters after a total loss: the controller saturates, the manoeuvre
  inflates one axis's variance, and the ratio alone would call a 50-sigma
  fault ambiguous although the residual's sign on the other axes, and the
  yaw row, tell the rotor.
* **Total losses are sized without the observer's lag.**  The ESO's w moves at
  most l rad/s^3, so a total loss under saturation takes w ~0.3 s to reach
  and then limit-cycles about it.  The residual taken straight from the gyro,
  :math:`J(\dot\omega - f_0)` low-passed like J w (:func:`direct_residual_update`),
  has no slew limit; its roll/pitch fit for the named rotor (regressor through
  the same low-pass, weighted by the learned disturbance level only) sizes the
  loss when it is at least ``total_loss_theta``.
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

* **A rough model needs the body's word.**  With no vehicle file (the
  built-in default, or a frame from the log's parameters with preset inertia and
  coefficients) the commanded torque of the model is not what the airframe makes:
  on a real ArduCopter log its roll and pitch swing by 0.3-0.6 N m for seconds
  (trim in forward flight) while the body's torque stays within 0.05 N m, and the
  test above reads that as a loss.  So on a rough model a fault is declared only
  when the torque the body made and the command does not explain,
  :math:`e = (\tau_{act} - \tau_{act,0}) - \kappa (\tau_{cmd} - \tau_{cmd,0})`
  with :math:`\kappa` learned per axis in healthy flight, shows the same rotor's
  loss at ``corroborate_z`` sigmas of its own learned level within
  ``corroborate_s`` (:func:`corroborate_update`); until then the rotor is only
  "suspect".
* **A second loss needs its own evidence.**  The other rotors' f-hat are pair fits
  whose columns are close to collinear with the named rotor's; a loss beyond
  ``min_loss / 2`` is shown only when it explains ``z_threshold^2`` more of the
  averaged residual, plus ``model_error_frac^2`` of what the named rotor explains
  (:func:`cap_second_losses`).

The steps are compiled functions over the detector's state record
(:data:`STATE_FIELDS`), written once and called by the live and the batch
path alike (:mod:`mavfdi.jit`).  One step, :func:`isolation_update`, calls in
order: :func:`residual_update` (eq 21's residual and the weights),
:func:`rotor_fits` (eqs 25/28 per rotor), :func:`fhat_normal_equations` and
:func:`fhat_update` (f-hat), :func:`result_start`; while learning,
:func:`baseline_learn` (:func:`baseline_finish` at its end); then the tests of
eq (23): :func:`corroborate_update` (rough models), :func:`fast_test`,
:func:`slow_test`, :func:`cusum_update` and :func:`cusum_test`; a command fault
defers them (:func:`defer_to_command`); :func:`persistence_update` (with the
limit rule's count, :func:`limit_rule_track`), :func:`ambiguity_test`,
:func:`verdict_update` (the hysteresis; :func:`limit_rule_passed`,
:func:`corroboration_passed`), :func:`drift_update`, :func:`baseline_track`
and :func:`result_update`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .calibration_table import BAND_SIGMAS, detector_trim
from .jit import NMAX, new_record, njit, njit_part, record_dtype
from .tuning import tuning_record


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


STATUS_CODES = {s: i for i, s in enumerate(Status)}
STATUS_BY_CODE = list(Status)
# the codes as compile-time constants of the compiled steps
S_HEALTHY, S_SUSPECT, S_FAULT, S_AMBIG, S_STALE, S_LEARNING, S_DISARMED, S_LOW_RATE, S_GROUND = range(9)
assert [STATUS_CODES[s] for s in (Status.HEALTHY, Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS, Status.STALE,
                                  Status.LEARNING, Status.DISARMED, Status.LOW_RATE, Status.GROUND)] == list(range(9))

_V3 = ("f8", (3,))
_VN = ("f8", (NMAX,))
_MN = ("f8", (NMAX, NMAX))
_M3N = ("f8", (3, NMAX))

#: Isolation state (torques N m, FRD body axes; n-vectors padded to NMAX).
STATE_FIELDS = [
    # baseline: trim of J w, of the actual torque and of the commanded torque, and
    # the learned disturbance variances of the fast and slow residuals (kept across resets)
    ("baseline_ready", "b1"), ("learned_s", "f8"), ("tau0", *_V3), ("act0", *_V3), ("cmd0", *_V3),
    ("var_d", *_V3), ("var_s", *_V3),
    # the trim f-hat is sized against: the same mean as tau0, but a running mean (every
    # healthy second counts equally) until baseline_tau_s, like the levels
    ("tau0_f", *_V3), ("learned_f_s", "f8"),
    # rough models: per axis the learned second moments of the commanded (x) and the
    # actual (y) torque about their trims, the effectiveness kappa = E[xy] / E[xx],
    # the variance of the unexplained actual torque e = y - kappa x; per rotor the
    # last t_run at which e corroborated its loss
    ("kxy", *_V3), ("kxx", *_V3), ("kappa", *_V3), ("var_a", *_V3), ("t_corr", *_VN),
    # since the last (re)start
    ("t_run", "f8"), ("r_f", *_V3), ("r_s", *_V3), ("has_rf", "b1"), ("over_s", "f8"), ("under_s", "f8"),
    # per rotor: the CUSUM of the slow test's signed statistic (cusum_h), sigmas x slow_tau_s
    ("cu", *_VN),
    # the fault held now was declared by the CUSUM alone (so the CUSUM may hold it): a loss
    # declared by the fast or slow test is held by them, and clears as it did before the
    # CUSUM (which sees a recovered loss's decaying residual for seconds longer)
    ("cu_hold", "b1"),
    ("G", *_MN), ("g", *_VN), ("Gs", *_MN), ("gs", *_VN), ("dd", *_VN), ("hh", *_VN), ("dds", *_VN),
    ("hhs", *_VN), ("has_G", "b1"), ("since_change", "f8"), ("apart_s", "f8"), ("held_s", "f8"), ("ev_s", "f8"),
    ("iso_state", "i8"), ("fault_rotor", "i8"), ("alt_rotor", "i8"),
    # a held ambiguity the data now resolve: how long, s; another check (a command
    # fault) owns the verdict this step: nothing declared, held or learned
    ("amb_res_s", "f8"), ("iso_defer", "b1"),
    # the servo command the model runs on is older than servo_gap_factor of the nominal
    # servo interval (a dropped or late sample): the test neither builds nor clears persistence
    ("servo_gap", "b1"),
    # the measured servo interval, s (0: not yet known): the shortest hold of a fault
    ("servo_dt", "f8"),
    # the time of the servo sample the model runs on (set by the caller, s); the one
    # seen last by the hold, and how many have arrived since the test went over
    ("servo_t", "f8"), ("sv_seen", "f8"), ("sv_over", "i8"),
    # an output of that sample is at a limit of its range (set by the caller), and was
    # when the test went over
    ("servo_lim", "b1"), ("sv_lim", "b1"),
    # the largest evidence ratio (z over its threshold) since the test went over
    ("over_ratio", "f8"),
    # the direct residual J (omega' - f0) from the gyro's own derivative (no slew limit):
    # last gyro, low-passed residual, its roll/pitch normal equation per rotor, has-last
    ("dr_om", *_V3), ("dr_f", *_V3), ("dr_u", *_VN), ("has_dr", "b1"), ("hd", *_VN), ("dd_d", *_VN),
    # learning sums
    ("nl", "i8"), ("s_sum", *_V3), ("s_sumsq", *_V3), ("s_sum_s", *_V3), ("s_sumsq_s", *_V3),
    ("s_act", *_V3), ("s_cmd", *_V3), ("s_actsq", *_V3), ("s_cmdsq", *_V3), ("s_xy", *_V3),
    # the mean rotor input the trim was learned at, then tracked with it, (rad/s)^2 (a
    # calibrated vehicle's trim is scaled by it too)
    ("um0", "f8"),
    # per-rotor input sums while learning (um0 and the start trim's columns); the trim at the
    # end of the first learning, read as a loss that was there before the detector started
    # (start_trim_fit): the rotor (0-based, -1 none), its loss from roll/pitch and from yaw, done
    ("s_u", *_VN), ("trim_rotor", "i8"), ("trim_theta", "f8"), ("trim_theta_yaw", "f8"), ("trim_done", "b1"),
    # the vehicle's trim drift (how far the trim wanders from tau0 in healthy flight): the
    # residual's mean over drift_tau_s, its learned variance per axis (from the prior
    # var_t0, weighted as drift_prior_s of flight), the variance of its change over
    # drift_lag_s, the flight time it learned from, and the last lagged mean and its time
    ("tm", *_V3), ("var_t", *_V3), ("var_dt", *_V3), ("drift_s", "f8"), ("tm_lag", *_V3), ("t_lag", "f8"),
    # per rotor, the loss that drift reads as, 1 sigma (drift_loss_sd_into)
    ("drift_th", *_VN),
    # scratch of one step
    ("C", *_M3N), ("CW", *_M3N), ("theta", *_VN), ("chi2", *_VN), ("theta_s", *_VN), ("chi2_s", *_VN),
    ("sd_f", *_VN), ("sd_s", *_VN),
    ("th_fast", *_VN), ("th_slow", *_VN), ("inv_var", *_V3), ("inv_var_s", *_V3),
    # the step's result: status code, rotor and alternative (0-based, -1 none),
    # f-hat (n,), the strongest test's z (sigmas, the slow test and the CUSUM scaled so that
    # z_threshold is each one's line), per-axis |r|/sigma, 1-sigma of the rotor's f-hat
    ("res_status", "i8"), ("res_rotor", "i8"), ("res_alt", "i8"), ("f_hat", *_VN), ("z", "f8"),
    ("z_axis", *_V3), ("f_sigma", "f8"),
]
#: Isolation constants: motors n, B (3, n) N m/(rad/s)^2, sigma floor (3,) N m;
#: whether the model is rough (no vehicle file: a thrust fault then needs the body's
#: own torque to corroborate it, ``Tuning.corroborate_z``); a calibrated vehicle
#: (``cal_on``): its trim torque and the band the learned trim may move in about it,
#: both per unit mean rotor input, N m/(rad/s)^2 (:mod:`mavfdi.calibration`).
CONFIG_FIELDS = [("n", "i8"), ("B", *_M3N), ("sigma_floor", *_V3), ("rough", "b1"),
                 ("cal_on", "b1"), ("cal_tau0n", *_V3), ("cal_bandn", *_V3), ("var_t0", *_V3)]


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

    For comparison with the paper only (``mavfdi paper``); the detector uses the
    weighted single-rotor fit below.  ``B`` (3, n) N m/(rad/s)^2, ``u`` (n,)
    (rad/s)^2, ``Jw`` (3,) N m, ``pair`` 0-based indices.  Returns (2,):
    ``1 + diag(u_p)^-1 (B_p^T B_p)^-1 B_p^T J w``.
    """
    Bp = B[:, list(pair)]
    sol = np.linalg.solve(Bp.T @ Bp, Bp.T @ Jw)  # (B^T B)^-1 B^T J w
    return 1.0 + sol / u[list(pair)]              # eq (25) / (28)


# ----------------------------------------------------------------- compiled steps
@njit
def single_rotor_fit_into(C, r, inv_var, n, theta, chi2, sd):
    """Weighted single-column least squares for every rotor (generalised eqs 25/28).

    ``C`` (3, >=n): column i is ``B[:, i] * u_i`` (N m per unit loss); ``r`` (3,)
    residual torque N m; ``inv_var`` (3,) 1/N^2 m^2.  Writes ``theta`` (loss,
    unclipped), ``chi2`` (0 where theta <= 0) and ``sd`` = sqrt(c_i^T W c_i), the
    sigmas of a whole loss (0 for a column of zeros; theta x sd is the fit's signed
    statistic) for rotors 0..n-1.
    """
    for i in range(n):
        num = 0.0
        den = 0.0
        for j in range(3):
            cw = C[j, i] * inv_var[j]                # W c_i
            num += cw * r[j]
            den += cw * C[j, i]                      # c_i^T W c_i
        num = -num                                   # -c_i^T W r
        sd[i] = math.sqrt(den) if den > 0 else 0.0
        if not den > 0:
            den = np.inf
        theta[i] = num / den
        chi2[i] = num * num / den if theta[i] > 0 else 0.0


@njit
def drift_loss_sd_into(C, inv_var, var_t, n, out):
    """Per rotor, the standard deviation of the loss the trim drift reads as: the drift
    (per-axis variance ``var_t``, N^2 m^2, independent axes) through rotor i's weighted
    single-column fit, sqrt(sum_j (c_ij w_j)^2 var_t_j) / (c_i^T W c_i)."""
    for i in range(n):
        num = 0.0
        den = 0.0
        for j in range(3):
            cw = C[j, i] * inv_var[j]
            num += cw * cw * var_t[j]
            den += cw * C[j, i]
        out[i] = math.sqrt(num) / den if den > 0 else 0.0


@njit
def conditional_losses_into(G, g, best, n, out):
    """Loss of every rotor given that ``best`` carries the fault (eqs 25/28 generalised).

    ``G`` (n, n) and ``g`` (n,) are the weighted normal equations ``G = sum C^T W C``,
    ``g = -sum C^T W r`` (one step, or accumulated over a window).  The best rotor
    gets its single-rotor estimate ``g_b / G_bb``; each other rotor i the fit over
    the pair (best, i), as the paper solves its pairs (1, 3) and (2, 4), so
    theta_i ~ 0 when ``best`` alone explains the residual.  Parallel columns (no
    data can separate them) fall back to the single fit.
    """
    aa = G[best, best]
    ga = g[best]
    for i in range(n):
        di = G[i, i]
        single = g[i] / (di if di > 0 else np.inf)
        ab = G[best, i]
        det = aa * di - ab * ab
        if i == best:
            out[i] = single
        elif det > 1e-9 * aa * di:
            out[i] = (aa * g[i] - ab * ga) / det
        else:
            out[i] = single


@njit
def cap_second_losses(G, g, named, alt, n, chi2_min, model_frac, cap, theta):
    """Cap at ``cap`` the loss ``theta`` of every rotor but ``named`` and ``alt`` whose
    pair fit with ``named`` (the eqs 25/28 pair of :func:`conditional_losses_into`)
    improves the weighted fit of the averaged normal equations ``G``, ``g`` by less
    than ``chi2_min`` plus ``model_frac^2`` of what the named rotor alone explains
    (a large loss is not exactly one column: saturation and the controller's
    redistribution leave a misfit in proportion): a second fault needs its own
    evidence."""
    aa = G[named, named]
    if not aa > 0:
        return
    gb = g[named]
    chi2_min = chi2_min + model_frac * model_frac * gb * gb / aa
    for i in range(n):
        if i == named or i == alt or theta[i] <= cap:
            continue
        ab = G[named, i]
        den = G[i, i] - ab * ab / aa
        num = g[i] - ab * gb / aa
        if not (den > 0 and num * num / den >= chi2_min):
            theta[i] = cap


@njit
def argmax_last(x, n, exclude):
    """Index of the largest of x[0..n-1] (not ``exclude``), the highest index on ties."""
    best = -1
    for i in range(n):
        if i != exclude and (best < 0 or x[i] >= x[best]):
            best = i
    return best


@njit
def isolation_init(st, cf):
    """A new detector: no baseline, disturbance variances at their floor."""
    st.baseline_ready = False
    st.learned_s = 0.0
    st.learned_f_s = 0.0
    for j in range(3):
        st.tau0[j] = 0.0
        st.tau0_f[j] = 0.0
        st.act0[j] = 0.0
        st.cmd0[j] = 0.0
        st.var_d[j] = cf.sigma_floor[j] ** 2
        st.var_s[j] = cf.sigma_floor[j] ** 2
        st.var_a[j] = cf.sigma_floor[j] ** 2
        st.kxy[j] = 0.0
        st.kxx[j] = 0.0
        st.kappa[j] = 0.0
    st.um0 = 0.0
    st.trim_rotor = -1
    st.trim_theta = 0.0
    st.trim_theta_yaw = 0.0
    st.trim_done = False
    st.drift_s = 0.0
    st.t_lag = 0.0
    for j in range(3):
        st.tm[j] = 0.0
        st.tm_lag[j] = 0.0
        st.var_t[j] = cf.var_t0[j]
        # as an Ornstein-Uhlenbeck drift of 20 s read over the default 2 s lag:
        # E[dx^2] = 2 var (1 - e^(-lag/tau))
        st.var_dt[j] = 2.0 * cf.var_t0[j] * (1.0 - math.exp(-2.0 / 20.0))
    isolation_reset(st)


@njit
def isolation_reset(st):
    """After a gap or reboot: settle again; a learned baseline is kept."""
    st.t_run = 0.0
    st.has_rf = False
    st.over_s = 0.0
    st.ev_s = 0.0
    st.under_s = 0.0
    st.has_G = False
    st.since_change = 0.0
    st.apart_s = 0.0
    st.held_s = 0.0
    st.iso_state = S_LEARNING
    st.fault_rotor = -1
    st.alt_rotor = -1
    st.amb_res_s = 0.0
    st.iso_defer = False
    st.has_dr = False
    st.nl = 0
    for i in range(NMAX):
        st.t_corr[i] = -np.inf
        st.cu[i] = 0.0
    st.cu_hold = False
    for i in range(NMAX):
        st.s_u[i] = 0.0
    for j in range(3):
        st.s_actsq[j] = 0.0
        st.s_cmdsq[j] = 0.0
        st.s_xy[j] = 0.0
        st.s_sum[j] = 0.0
        st.s_sumsq[j] = 0.0
        st.s_sum_s[j] = 0.0
        st.s_sumsq_s[j] = 0.0
        st.s_act[j] = 0.0
        st.s_cmd[j] = 0.0


@njit
def _trim_scale(st, tn, um):
    """The factor on the learned trim tau0 at mean rotor input ``um``: 1 - s + s um / um0,
    s = ``trim_thrust_share`` (1 before the trim is learned)."""
    if not st.baseline_ready or st.um0 <= 0.0:
        return 1.0
    return 1.0 - tn.trim_thrust_share + tn.trim_thrust_share * um / st.um0


@njit
def _thrust_u(st, u, n):
    """Mean rotor input the rotors turn into thrust, (rad/s)^2: the rotor named (a fault,
    an ambiguity, a suspect) counts at its f-hat of the last step.  After a loss the
    controller raises every command to hold the weight, but the thrust, and so a CG
    offset's torque, stays: scaled by the commands the trim would grow with the loss."""
    k = st.fault_rotor if st.fault_rotor >= 0 else (st.res_rotor if st.iso_state == S_SUSPECT else -1)
    s = 0.0
    for i in range(n):
        s += u[i] * (min(max(st.f_hat[i], 0.0), 1.0) if i == k else 1.0)
    return s / n


@njit
def trim_var(st, cf, tn, j):
    """The squared standard error of the trim on axis j: a mean over learn_s of a residual
    whose gusts have content down to DC, sigma_j^2 min(trim_corr_s / learn_s, 1)."""
    return (st.var_d[j] + cf.sigma_floor[j] ** 2) * min(tn.trim_corr_s / max(tn.learn_s, 1e-3), 1.0)


@njit
def _under(tn, z_f, z_s, cu, frac):
    """Every test's statistic under ``frac`` of its threshold (the CUSUM's too, when on)."""
    return (z_f < frac * tn.z_threshold and z_s < frac * tn.z_slow_threshold
            and (tn.cusum_h <= 0 or cu < frac * tn.cusum_h))


@njit
def _mean_u(u, n):
    """Mean rotor input of the ``n`` motors, (rad/s)^2."""
    s = 0.0
    for i in range(n):
        s += u[i]
    return s / n


@njit
def _ew(dt, tau):
    """Exponential-weight step 1 - exp(-dt/tau); 1 (no memory) for tau <= 0."""
    return 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0


@njit
def direct_residual_update(st, cf, tn, dt, J, omega, f0, u):
    """The torque residual straight from the gyro: ``J ((omega - omega_prev) / dt - f0)``,
    N m, low-passed over ``residual_tau_s`` like J w, and the rotor inputs ``u`` through
    the same low-pass (the regressor of its fit, so that a loss proportional to a
    changing command is fitted without the filter's lag).  ``f0`` is eq (10)'s model
    part over the step (the observer's), so this is what the ESO's w estimates,
    without its slew limit l (w moves at most l h per step): it sizes large losses
    (``total_loss_theta``) while w is still on its way.  Call before
    :func:`isolation_update` on every step it runs."""
    n = cf.n
    if st.has_dr and dt > 0.0:
        a = _ew(dt, tn.residual_tau_s)
        for j in range(3):
            raw = J[j] * ((omega[j] - st.dr_om[j]) / dt - f0[j])
            st.dr_f[j] += a * (raw - st.dr_f[j])
        for i in range(n):
            st.dr_u[i] += a * (u[i] - st.dr_u[i])
    elif not st.has_dr:
        for j in range(3):
            st.dr_f[j] = 0.0
        for i in range(n):
            st.dr_u[i] = u[i]
    for j in range(3):
        st.dr_om[j] = omega[j]
    st.has_dr = True


@njit
def _kappa(st, cf, j):
    """Axis j's kappa: the regression slope of the body's actual torque on the
    commanded one about their trims in healthy flight, in [0, 1.5], shrunk towards
    0 (trust the body, not the model) while the commands barely moved (the sigma
    floor as a prior on E[xx]).  In closed loop this is not the airframe's
    effectiveness (the controller's commands answer the disturbances): it is how
    much of the command the body's motion shows, which is what the corroboration
    needs."""
    k = st.kxy[j] / (st.kxx[j] + cf.sigma_floor[j] ** 2)
    st.kappa[j] = min(max(k, 0.0), 1.5)
    return st.kappa[j]


@njit
def start_trim_fit(st, cf, tn, n):
    """A loss that was there before the detector started: the baseline learns
    the trim torque tau0 as "normal", so a rotor weak from take-off never shows in the
    test.  At the end of the first learning, read tau0 (less the calibrated trim, if
    any) as a single-rotor loss, r = -c_i theta with c_i = B_i u_i at the learning's
    mean input.  A CG offset makes a roll/pitch trim and no yaw; a tilted motor makes a
    yaw trim and hardly any roll/pitch; a weak rotor makes both, in its own direction
    and in proportion.  So rotor i is named only when the loss read from yaw alone and
    the loss read from roll/pitch alone both exceed ``trim_min_loss``, agree within a
    factor ``trim_ratio``, stand ``trim_z`` standard errors above zero (the trim is a
    mean over ``learn_s`` of a residual with gusts down to DC), and the roll/pitch trim
    points along rotor i's column (cos^2 >= ``trim_cos2``).  Its loss is the roll/pitch
    one (yaw is the least well
    modelled axis).  A CG offset and a tilted motor that happen to line up look the
    same, which is why this is reported as a reading of the trim, not as an alarm."""
    st.trim_done = True
    st.trim_rotor = -1
    nl = st.nl
    if nl <= 0:
        return
    t0 = np.zeros(3)
    for j in range(3):
        t0[j] = st.s_sum[j] / nl
        if cf.cal_on:
            t0[j] -= cf.cal_tau0n[j] * st.um0
    rp2t = t0[0] * t0[0] + t0[1] * t0[1]
    # the trim is a mean over the learning window: gusts with content down to DC leave
    # it uncertain by sigma_j sqrt(trim_corr_s / T) per axis; a loss reading must stand
    # trim_z of that above zero on both readings
    se = np.zeros(3)
    for j in range(3):
        se[j] = math.sqrt(trim_var(st, cf, tn, j))
    best_cos = -1.0
    for i in range(n):
        ui = st.s_u[i] / nl
        c0 = cf.B[0, i] * ui
        c1 = cf.B[1, i] * ui
        c2 = cf.B[2, i] * ui
        rp2 = c0 * c0 + c1 * c1
        if rp2 <= 0.0 or c2 == 0.0 or rp2t <= 0.0:
            continue
        th_rp = -(c0 * t0[0] + c1 * t0[1]) / rp2
        th_y = -t0[2] / c2
        cos2 = (c0 * t0[0] + c1 * t0[1]) ** 2 / (rp2 * rp2t)
        se_rp = math.sqrt(c0 * c0 * se[0] ** 2 + c1 * c1 * se[1] ** 2) / rp2
        se_y = se[2] / abs(c2)
        if (th_rp >= tn.trim_min_loss and th_y >= tn.trim_min_loss
                and th_rp >= tn.trim_z * se_rp and th_y >= tn.trim_z * se_y
                and th_y <= tn.trim_ratio * th_rp and th_rp <= tn.trim_ratio * th_y
                and cos2 >= tn.trim_cos2 and cos2 > best_cos):
            best_cos = cos2
            st.trim_rotor = i
            st.trim_theta = min(th_rp, 1.0)
            st.trim_theta_yaw = min(th_y, 1.0)


@njit
def corroborate_update(st, cf, tn, tau_act, tau_cmd):
    """Rough models: the single-rotor fit (generalised eqs 25/28) of the torque the
    body made that the command does not explain, ``e = (tau_act - act0) - kappa
    (tau_cmd - cmd0)`` per axis with the learned effectiveness ``kappa``, weighted by
    e's own learned level.  kappa is what share of the commanded torque's swings
    shows in the body's torque in healthy flight: near 1 when commanded manoeuvres
    dominate and the model holds (e is then the residual itself), near 0 when the
    commands mostly cancel what the model does not know (gusts in a hover, ~0.05
    in simulation; trim drift on a real airframe with a preset model, 0.02 in
    roll and pitch on a real ArduCopter log), where e is the body's own torque: a
    real loss kicks it before the controller catches up, a trim drift does not.
    A rotor whose loss e shows at ``corroborate_z`` sigmas or more is marked
    corroborated now (``t_corr``).  ``st.C`` holds this step's columns."""
    for i in range(cf.n):
        num = 0.0
        den = 0.0
        for j in range(3):
            w = 1.0 / (st.var_a[j] + cf.sigma_floor[j] ** 2)
            e = (tau_act[j] - st.act0[j]) - st.kappa[j] * (tau_cmd[j] - st.cmd0[j])
            num -= st.C[j, i] * w * e
            den += st.C[j, i] * st.C[j, i] * w
        if num > 0.0 and den > 0.0 and num >= tn.corroborate_z * math.sqrt(den):
            st.t_corr[i] = st.t_run


@njit
def drift_update(st, cf, tn, dt, r):
    """Learn how far this vehicle's trim wanders from the baseline tau0 in healthy flight.

    A real vehicle's trim is never still: CG and battery moves, each motor's efficiency
    (temperature, wear), the airframe's trim with airspeed and yaw all drift over tens of
    seconds, and tau0, which follows over ``baseline_tau_s``, lags them.  The lag is a
    residual the slow test and its CUSUM would read as a small loss.  Per axis, ``tm`` is
    the residual's mean over ``drift_tau_s`` (gusts average out, a drift does not) and
    ``var_t`` a running mean of tm^2 that starts from the prior ``var_t0`` weighted as
    ``drift_prior_s`` of flight, then remembers ``drift_memory_s``.  Each step's tm^2 is
    clipped at ``drift_clip`` squared times var_t, so that a loss the tests have not
    declared yet moves the spread by little.  Learned while no fault is declared (a
    suspect still learns: a drift is what makes one).  ``var_dt``, the variance of tm's
    change over ``drift_lag_s``, gives the drift's time scale
    (:attr:`mavfdi.monitor.Detector.trim_spread`)."""
    s = st.iso_state
    if tn.drift_k <= 0.0 and tn.drift_k_fast <= 0.0:
        return                      # the allowance is off: var_t stays at its prior
    if not st.baseline_ready or s == S_FAULT or s == S_AMBIG or st.iso_defer or st.servo_gap:
        return
    a = _ew(dt, tn.drift_tau_s)
    for j in range(3):
        st.tm[j] += a * (r[j] - st.tm[j])
    st.drift_s += dt
    if st.drift_s < tn.drift_tau_s:
        return                      # tm still starting
    b = max(dt / (tn.drift_prior_s + st.drift_s), _ew(dt, tn.drift_memory_s))
    clip2 = tn.drift_clip * tn.drift_clip
    for j in range(3):
        x2 = min(st.tm[j] * st.tm[j], clip2 * st.var_t[j] + cf.sigma_floor[j] ** 2)
        # less what the gusts leave in a drift_tau_s mean: the slow residual's level (a mean
        # over slow_tau_s) shrunk by the longer average, which the slow test counts already
        g = st.var_s[j] * tn.slow_tau_s / tn.drift_tau_s
        st.var_t[j] = max(st.var_t[j] + b * (x2 - g - st.var_t[j]), 0.0)
    if st.t_run - st.t_lag >= tn.drift_lag_s or st.t_lag > st.t_run:
        if st.t_lag > 0.0 and st.t_lag <= st.t_run:
            bl = max(tn.drift_lag_s / (tn.drift_prior_s + st.drift_s), _ew(tn.drift_lag_s, tn.drift_memory_s))
            for j in range(3):
                d = st.tm[j] - st.tm_lag[j]
                st.var_dt[j] += bl * (min(d * d, 4.0 * clip2 * st.var_t[j]) - st.var_dt[j])
        for j in range(3):
            st.tm_lag[j] = st.tm[j]
        st.t_lag = st.t_run


# ----------------------------------------------------------------- one step, in its parts
# isolation_update (at the end) calls these in order; each reads and writes the state record.
@njit_part
def residual_update(st, cf, tn, dt, Jw, u, tau_cmd, tau_act):
    """The residual of eq (21), ``r = J w - tau0 ts``, low-passed over ``residual_tau_s``
    (``r_f``, the fast test's) and ``slow_tau_s`` (``r_s``, the slow test's); the per-axis
    inverse variances of the two tests, ``z_axis``, and this step's columns ``C`` (N m per
    unit loss) and ``CW`` (= W C).  Returns ts, the factor on the trim at this step's thrust."""
    n = cf.n
    a = _ew(dt, tn.residual_tau_s)
    a_s = _ew(dt, tn.slow_tau_s)
    # The trim torque at this step's thrust: a CG offset, a tilted motor, a rotor that
    # was weak from take-off all make a torque in proportion to the thrust, so the
    # share trim_thrust_share of tau0 (learned at the mean rotor input um0) scales
    # with this step's mean rotor input.  A constant trim read through a thrust cut
    # in a hard manoeuvre is otherwise a residual as large as a rotor's loss.
    ts = _trim_scale(st, tn, _thrust_u(st, u, n))
    for j in range(3):
        r_raw = Jw[j] - st.tau0[j] * ts
        if not st.has_rf:
            st.r_f[j] = r_raw
            st.r_s[j] = r_raw
        else:
            st.r_f[j] += a * (r_raw - st.r_f[j])
            st.r_s[j] += a_s * (r_raw - st.r_s[j])
    st.has_rf = True
    r = st.r_f
    # Per-axis variance: learned disturbance + model error in manoeuvres + floor.
    for j in range(3):
        tau_dev = min(abs(tau_act[j] - st.act0[j]), abs(tau_cmd[j] - st.cmd0[j]))
        var_w = (tn.model_error_frac * tau_dev) ** 2 + cf.sigma_floor[j] ** 2
        var = st.var_d[j] + var_w
        st.inv_var[j] = 1.0 / var
        # the slow test (and its CUSUM) also allow for how far this vehicle's trim wanders
        # from tau0 in healthy flight (var_t, learned): a drift-sized offset is no loss
        st.inv_var_s[j] = 1.0 / (st.var_s[j] + var_w + st.var_t[j])
        st.z_axis[j] = abs(r[j]) / math.sqrt(var)
    C, CW = st.C, st.CW
    for i in range(n):
        for j in range(3):
            C[j, i] = cf.B[j, i] * u[i]
            CW[j, i] = C[j, i] * st.inv_var[j]
    return ts


@njit_part
def rotor_fits(st, n):
    """The single-rotor fits (generalised eqs 25/28) of the two tests of the generalised
    eq (23): fast (``r_f``) for large losses, slow (``r_s``, against the slow residual's
    own learned level) for small ones, which band-limited gusts would otherwise hide;
    and the loss each rotor's fit reads the trim drift as (``drift_th``).  Returns the
    best rotor of each and its z = sqrt(chi2): (best_f, best_s, z_f, z_s)."""
    C = st.C
    single_rotor_fit_into(C, st.r_f, st.inv_var, n, st.theta, st.chi2, st.sd_f)
    single_rotor_fit_into(C, st.r_s, st.inv_var_s, n, st.theta_s, st.chi2_s, st.sd_s)
    drift_loss_sd_into(C, st.inv_var_s, st.var_t, n, st.drift_th)
    best_f = argmax_last(st.chi2, n, -1)
    best_s = argmax_last(st.chi2_s, n, -1)
    return best_f, best_s, math.sqrt(st.chi2[best_f]), math.sqrt(st.chi2_s[best_s])


@njit_part
def fhat_normal_equations(st, cf, tn, dt, ts, n):
    """f-hat's exponentially weighted normal equations (eqs 25/28 over time), fast
    (``f_tau_s``) and slow (a running mean since the last change, up to ``f_slow_tau_s``):
    ``G``, ``g`` over the three axes, and the named rotor's own roll/pitch rows (``dd``,
    ``hh``), of the ESO's residual and (``dd_d``, ``hd``) of the direct residual.
    The named rotor's own loss is sized from the roll and pitch rows only: yaw is
    the least well modelled axis (rotor drag, yaw-rate damping are not in eq 5)."""
    C, CW, r = st.C, st.CW, st.r_f
    af = _ew(dt, tn.f_tau_s)
    afs = _ew(dt, tn.f_slow_tau_s)
    if st.has_G:
        # the slow average is a running mean since its last restart, up to f_slow_tau_s
        st.since_change += dt
        afs = max(afs, dt / (tn.f_tau_s + st.since_change))
    tds = _trim_scale(st, tn, _thrust_u(st, st.dr_u, n))     # the direct residual's low-passed input
    # f-hat is sized against tau0_f.  The test's tau0 follows over baseline_tau_s from
    # the first learn_s, so that a loss too small to trip the test is not learned as
    # normal; but a mean of learn_s in strong gusts is off by sigma sqrt(trim_corr_s /
    # learn_s) (~0.02 N m), a tenth of a 30 % loss's torque, and that error stays in
    # f-hat for the whole fault.
    q0 = r[0] + (st.tau0[0] - st.tau0_f[0]) * ts
    q1 = r[1] + (st.tau0[1] - st.tau0_f[1]) * ts
    q2 = r[2] + (st.tau0[2] - st.tau0_f[2]) * ts
    for i in range(n):
        gci = -(CW[0, i] * q0 + CW[1, i] * q1 + CW[2, i] * q2)
        dci = CW[0, i] * C[0, i] + CW[1, i] * C[1, i]
        hci = -(CW[0, i] * q0 + CW[1, i] * q1)
        # The same roll/pitch normal equation on the direct residual (total_loss_theta),
        # weighted by the learned disturbance level only: the manoeuvre term of the
        # weights falls as a total loss spins the vehicle up, and would let the first
        # moments of the loss outweigh the rest.
        w0 = 1.0 / (st.var_d[0] + cf.sigma_floor[0] ** 2)
        w1 = 1.0 / (st.var_d[1] + cf.sigma_floor[1] ** 2)
        cd0 = cf.B[0, i] * st.dr_u[i]
        cd1 = cf.B[1, i] * st.dr_u[i]
        hdi = -(w0 * cd0 * (st.dr_f[0] - st.tau0_f[0] * tds) + w1 * cd1 * (st.dr_f[1] - st.tau0_f[1] * tds))
        ddi = w0 * cd0 * cd0 + w1 * cd1 * cd1
        if not st.has_G:
            st.g[i] = st.gs[i] = gci
            st.dd[i] = st.dds[i] = dci
            st.hh[i] = st.hhs[i] = hci
            st.hd[i] = hdi
            st.dd_d[i] = ddi
        else:
            st.g[i] += af * (gci - st.g[i])
            st.dd[i] += af * (dci - st.dd[i])
            st.hh[i] += af * (hci - st.hh[i])
            st.hd[i] += af * (hdi - st.hd[i])
            st.dd_d[i] += af * (ddi - st.dd_d[i])
            st.gs[i] += afs * (gci - st.gs[i])
            st.dds[i] += afs * (dci - st.dds[i])
            st.hhs[i] += afs * (hci - st.hhs[i])
        for m in range(n):
            gcm = CW[0, i] * C[0, m] + CW[1, i] * C[1, m] + CW[2, i] * C[2, m]
            if not st.has_G:
                st.G[i, m] = st.Gs[i, m] = gcm
            else:
                st.G[i, m] += af * (gcm - st.G[i, m])
                st.Gs[i, m] += afs * (gcm - st.Gs[i, m])
    st.has_G = True


@njit_part
def fhat_update(st, tn, dt, best_f, n):
    """f-hat from the normal equations: the named rotor (the fault held, else the fast
    test's best) by its own roll/pitch fit, every other rotor by the pair fit with it
    (eqs 25/28).  The slow estimate is reported, and restarts from the fast one when
    they disagree (a change), so steps are followed quickly and steady losses averaged."""
    named = st.fault_rotor if st.fault_rotor >= 0 else best_f
    conditional_losses_into(st.G, st.g, named, n, st.th_fast)
    conditional_losses_into(st.Gs, st.gs, named, n, st.th_slow)
    if st.dd[named] > 0 and st.dds[named] > 0:
        st.th_fast[named] = st.hh[named] / st.dd[named]
        st.th_slow[named] = st.hhs[named] / st.dds[named]
    # A change: the estimates part by f_change, or, within 4 f_tau_s of the last
    # restart (the fast one may still be converging), by half of it.
    lim = tn.f_change if st.since_change > tn.f_settle_taus * tn.f_tau_s else 0.5 * tn.f_change
    gap = abs(st.th_fast[named] - st.th_slow[named])
    if gap > lim:
        st.apart_s += dt
    else:
        st.apart_s = 0.0
    # While a decision is near (suspect, ambiguous, a fault just declared) a change
    # restarts the slow average at once, so the alert is sized by the new loss.  In a
    # steady state (healthy, a standing fault) a manoeuvre's model error parts the
    # two for a few f_tau_s: only a disagreement held for f_change_hold_s, or one of
    # f_change_now times lim, is a change.
    near = (st.iso_state == S_SUSPECT or st.iso_state == S_AMBIG
            or (st.iso_state == S_FAULT and st.held_s < tn.f_change_hold_s))
    if gap > lim and (near or st.apart_s >= tn.f_change_hold_s or gap > tn.f_change_now * lim):
        st.apart_s = 0.0
        for i in range(n):
            st.gs[i] = st.g[i]
            st.dds[i] = st.dd[i]
            st.hhs[i] = st.hh[i]
            st.th_slow[i] = st.th_fast[i]
            for m in range(n):
                st.Gs[i, m] = st.G[i, m]
        st.since_change = 0.0
    # A second loss must be as evident as a first: a rotor other than the named one
    # (and its ambiguous alternative) shows a loss beyond min_loss / 2 only when
    # adding it to the named rotor's fit explains z_threshold^2, plus
    # model_error_frac^2 of what the named rotor explains, more of the averaged
    # residual.  Otherwise the pair fit's noise (its columns are close to collinear
    # with the named rotor's) would swing a healthy rotor's f-hat to 0.4 while
    # another one fails.  This acts in healthy flight too (the best fit is then
    # the named rotor), which also lowers the healthy f-hat noise figure of bench.
    cap_second_losses(st.Gs, st.gs, named, st.alt_rotor, n, tn.z_threshold ** 2, tn.model_error_frac,
                      0.5 * tn.min_loss, st.th_slow)
    # f-hat in [0, 1.5]: clipping at 1 would bias the mean of a noisy healthy
    # estimate downwards; a value above 1 reads "stronger than the model".
    for i in range(n):
        st.f_hat[i] = 1.0 - min(max(st.th_slow[i], -0.5), 1.0)


@njit_part
def result_start(st, tn, best_f, z_f, z_s):
    """The step's result before the tests: z, the strongest test in the fast test's units
    (z_threshold is the detection line of each: the slow test's z and the CUSUM scaled
    to it), and the 1-sigma of the fast test's best rotor's loss."""
    st.z = max(z_f, z_s * tn.z_threshold / tn.z_slow_threshold)
    den_best = 0.0
    for j in range(3):
        den_best += st.C[j, best_f] ** 2 * st.inv_var[j]
    st.f_sigma = 1.0 / math.sqrt(den_best) if den_best > 0 else np.inf
    st.res_status = S_LEARNING
    st.res_rotor = -1
    st.res_alt = -1


@njit_part
def baseline_learn(st, cf, tn, u, tau_cmd, tau_act, n):
    """Settled, no baseline yet: sum the learning window's moments; at its end (after
    ``learn_s`` and ``learn_min_samples``) set the baseline (:func:`baseline_finish`).
    tau0 is still 0 here, so r and rs are the filtered J w itself."""
    r, rs = st.r_f, st.r_s
    st.nl += 1
    for i in range(n):
        st.s_u[i] += u[i]
    for j in range(3):
        st.s_sum[j] += r[j]
        st.s_sumsq[j] += r[j] * r[j]
        st.s_sum_s[j] += rs[j]
        st.s_sumsq_s[j] += rs[j] * rs[j]
        st.s_act[j] += tau_act[j]
        st.s_actsq[j] += tau_act[j] * tau_act[j]
        st.s_cmdsq[j] += tau_cmd[j] * tau_cmd[j]
        st.s_xy[j] += tau_act[j] * tau_cmd[j]
        st.s_cmd[j] += tau_cmd[j]
    if st.t_run >= tn.settle_s + tn.learn_s and st.nl >= tn.learn_min_samples:
        baseline_finish(st, cf, tn, n)


@njit_part
def baseline_finish(st, cf, tn, n):
    """The end of the learning window: the trims (tau0, act0, cmd0), the disturbance
    levels of both tests, kappa and the unexplained torque's level (rough models), the
    mean rotor input um0, and the start trim's reading (:func:`start_trim_fit`)."""
    r, rs = st.r_f, st.r_s
    nl = st.nl
    for j in range(3):
        mean = st.s_sum[j] / nl
        mean_s = st.s_sum_s[j] / nl
        st.tau0[j] = mean
        st.act0[j] = st.s_act[j] / nl
        st.cmd0[j] = st.s_cmd[j] / nl
        syy = max(st.s_actsq[j] / nl - st.act0[j] ** 2, 0.0)
        st.kxx[j] = max(st.s_cmdsq[j] / nl - st.cmd0[j] ** 2, 0.0)
        st.kxy[j] = st.s_xy[j] / nl - st.act0[j] * st.cmd0[j]
        k = _kappa(st, cf, j)
        st.var_a[j] = max(syy - 2.0 * k * st.kxy[j] + k * k * st.kxx[j], 0.0)
        st.var_d[j] = max(st.s_sumsq[j] / nl - mean ** 2, 0.0)
        # The slow residual varies little within a window of two of its time
        # constants, so its spread about the window's own mean misses what the
        # test will see next: rs - tau0 also carries the trim's error, the
        # standard error of a mean over learn_s of a residual with gusts down to
        # DC, sigma^2 trim_corr_s / learn_s (trim_var, as start_trim_fit).  Without it
        # the slow level starts 2-3 times too low and a gust at the end of the
        # warm-up reads as a small loss.
        se2 = 0.0 if cf.cal_on else trim_var(st, cf, tn, j)
        st.var_s[j] = max(st.s_sumsq_s[j] / nl - mean_s ** 2, 0.0) + se2
    # the mean rotor input the trim was learned at (a calibrated vehicle starts
    # from its calibrated trim scaled by it, not from what it flies with at take-off)
    st.um0 = _mean_u(st.s_u, n) / nl
    if not st.trim_done:
        start_trim_fit(st, cf, tn, n)
    if cf.cal_on:
        for j in range(3):
            st.tau0[j] = cf.cal_tau0n[j] * st.um0
    for j in range(3):
        st.r_f[j] = r[j] - st.tau0[j]
        st.r_s[j] = rs[j] - st.tau0[j]
        st.tau0_f[j] = st.tau0[j]
    st.baseline_ready = True
    st.learned_s = 0.0
    st.learned_f_s = 0.0


@njit_part
def warm_factor(st, tn):
    """Until the baseline has seen ``warm_s`` of healthy flight its disturbance level is a
    rough estimate, so the thresholds start higher (x sqrt(warm_s / learned)) and relax."""
    learned = tn.learn_s + st.learned_s
    return max(1.0, math.sqrt(tn.warm_s / learned))


@njit_part
def fast_test(st, tn, warm, best_f, z_f):
    """The fast test (generalised eq 23, large losses): the best rotor's z over
    ``z_threshold`` and its loss beyond ``min_loss`` plus ``drift_k_fast`` of what the
    trim drift reads as for it."""
    return (z_f > tn.z_threshold * warm
            and st.theta[best_f] > tn.min_loss + tn.drift_k_fast * st.drift_th[best_f])


@njit_part
def slow_ready(st, tn):
    """The slow residual restarts with a (re)start; its test waits until it has averaged
    over two of its time constants, as its learned level assumes."""
    return st.t_run >= tn.settle_s + 2.0 * tn.slow_tau_s


@njit_part
def slow_test(st, tn, warm, best_s, z_s, ready):
    """The slow test (generalised eq 23, small losses): over ``z_slow_threshold`` and,
    like the CUSUM, only a loss beyond what this vehicle's trim drift explains (drift_k
    of its learned spread in loss units): drift-sized deviations are no fault."""
    return (ready and z_s > tn.z_slow_threshold * warm
            and st.theta_s[best_s] > tn.min_loss + tn.drift_k * st.drift_th[best_s])


@njit_part
def cusum_update(st, tn, dt, warm, ready, n):
    """A small loss is a step that stays; a gust is band-limited and averages out.  A
    CUSUM per rotor of the slow test's signed statistic (the weighted projection of
    the slow residual on the rotor's column, sigmas) accumulates a lasting offset:
    its drift is half a min_loss loss's statistic (the classic k = shift / 2), never
    under cusum_k, and it counts in units of slow_tau_s (about one independent
    sample of the slow residual).  Returns the rotor with the largest sum."""
    best_c = 0
    if tn.cusum_h > 0 and ready:
        for i in range(n):
            sd = st.sd_s[i]
            k = max(tn.cusum_k, 0.5 * tn.min_loss * sd)
            # a drift lasts as a small loss does: only what lies beyond drift_k of the
            # drift's spread counts (a gust averages out, a drift wanders back)
            th = st.theta_s[i] - tn.drift_k * st.drift_th[i]
            st.cu[i] = min(max(st.cu[i] + dt / tn.slow_tau_s * (th * sd / warm - k), 0.0),
                           tn.cusum_cap * tn.cusum_h)
        best_c = argmax_last(st.cu, n, -1)
    return best_c


@njit_part
def cusum_test(st, tn, best_c, held):
    """The CUSUM over ``cusum_h`` (a fault held now counts only when the CUSUM declared
    it, ``cu_hold``); raises the step's z to the CUSUM's, scaled so that z_threshold is
    its line."""
    over_cu = tn.cusum_h > 0 and st.cu[best_c] > tn.cusum_h and (st.cu_hold or not held)
    if tn.cusum_h > 0:
        st.z = max(st.z, tn.z_threshold * st.cu[best_c] / tn.cusum_h)
    return over_cu


@njit_part
def defer_to_command(st, over, best):
    """A command fault (mavfdi.command_checks) owns the verdict: its motor's command,
    not its thrust, is what changed, and the residual it makes is no thrust loss.
    Nothing is declared, held or learned; when it ends, a thrust fault needs its
    full persistence again."""
    st.over_s = 0.0
    st.ev_s = 0.0
    st.under_s = 0.0
    st.amb_res_s = 0.0
    st.iso_state = S_SUSPECT if over else S_HEALTHY
    st.fault_rotor = -1
    st.cu_hold = False
    st.alt_rotor = -1
    st.res_status = st.iso_state
    st.res_rotor = best if over else -1


@njit_part
def limit_rule_track(st):
    """The limit rule's count while the test is over: from the step it went over, the
    servo samples that arrive (``sv_over``), and whether an output was at a limit of its
    range then (``sv_lim``)."""
    if st.over_s == 0.0:
        st.sv_over = 0              # the samples that arrive from now on are counted
        st.sv_seen = st.servo_t
        st.sv_lim = st.servo_lim
        st.over_ratio = 0.0
    elif st.servo_t != st.sv_seen:
        st.sv_over += 1
        st.sv_seen = st.servo_t


@njit_part
def limit_rule_passed(st, tn):
    """When an output of the command the test went over on was at a limit (or the mixer
    was swinging), a fault waits for ``persist_servo_samples`` newer samples: a clipped
    output can leave its limit between samples, and a swinging one passes through
    commands the model never sees.  Evidence of ``limit_waive_ratio`` times the
    threshold since the test went over does not wait (a total loss)."""
    return (not st.sv_lim or st.sv_over >= tn.persist_servo_samples
            or st.over_ratio >= tn.limit_waive_ratio)


@njit_part
def corroboration_passed(st, cf, tn, best, second, ambiguous):
    """A rough model's fault needs the body's word (:func:`corroborate_update`) on the
    rotor named, or on its alternative when the pair is ambiguous."""
    return (not cf.rough or _corroborated(st, tn, best)
            or (ambiguous and _corroborated(st, tn, second)))


@njit
def _corroborated(st, tn, rotor):
    return rotor >= 0 and st.t_run - st.t_corr[rotor] <= tn.corroborate_s


@njit_part
def ambiguity_test(st, tn, best, second, th_b, ch):
    """Ambiguous: the second rotor explains nearly as much (``ambiguity_ratio``) *and* the
    data do not tell them apart (the best fit beats the second's by less than
    ``ambiguity_margin_z`` sigmas).  A strong fault is named even when an axis inflated
    by the manoeuvre makes the ratio high: the residual's sign on the other axes still
    tells.  ``th_b``, ``ch``: the losses and chi2 of the test that chose ``best``."""
    return (second >= 0 and ch[second] >= tn.ambiguity_ratio * ch[best]
            and th_b[second] > tn.min_loss
            and ch[best] - ch[second] < tn.ambiguity_margin_z * tn.ambiguity_margin_z)


@njit_part
def persistence_update(st, tn, dt, over, z_f, z_s, warm, ready):
    """How long the test has been over (``over_s``), the hold that grows faster on strong
    evidence (``ev_s``), how long it has been under (``under_s``).  The hold does not
    grow while the servo command is stale (``servo_gap``: the residual may be the
    model's)."""
    if over and st.servo_gap:
        pass                     # a stale command: the residual may be the model's; hold
    elif over:
        # No one step holds more than persist_step_frac of the persistence: the first gyro
        # sample after lost ones spans the gap (0.12 s at 25 Hz with two lost), and the
        # observer's step over it is a transient that would otherwise be a fault at once.
        hold_dt = min(dt, tn.persist_step_frac * tn.persist_s)
        limit_rule_track(st)
        st.over_s += hold_dt
        # the hold (ev_s) grows faster on strong evidence: z / (persist_rate_from x threshold),
        # 1 to persist_rate_max
        ratio = max(z_f / (tn.z_threshold * warm), (z_s / (tn.z_slow_threshold * warm)) if ready else 0.0)
        st.over_ratio = max(st.over_ratio, ratio)
        st.ev_s += hold_dt * min(max(ratio / tn.persist_rate_from, 1.0), tn.persist_rate_max)
        st.under_s = 0.0
    else:
        st.under_s += dt
        st.over_s = 0.0
        st.ev_s = 0.0


@njit_part
def verdict_update(st, cf, tn, dt, over, held, ambiguous, best, second, by_cusum):
    """The status with hysteresis: a suspect held for ``persist_s`` (and never shorter than
    one servo interval), past the limit rule and, on a rough model, corroborated, is a
    fault (or an ambiguity); a fault keeps its rotor until the test has been under for
    ``clear_s``; a held ambiguity is resolved once the data name one of the pair for
    ``persist_s``.  ``by_cusum``: only the CUSUM is over."""
    if over:
        if held:
            if st.iso_state == S_AMBIG and not ambiguous and (best == st.fault_rotor or best == st.alt_rotor):
                st.amb_res_s += dt
                if st.amb_res_s >= tn.persist_s:
                    st.iso_state = S_FAULT
                    st.fault_rotor = best
                    st.alt_rotor = -1
            else:
                st.amb_res_s = 0.0
        elif ambiguous and st.over_s < tn.persist_s + tn.ambiguity_wait_s:
            st.iso_state = S_SUSPECT     # a moment for the data to name one of the pair
        elif (st.ev_s >= tn.persist_s and st.over_s >= min(tn.persist_s, st.servo_dt)
              and limit_rule_passed(st, tn) and corroboration_passed(st, cf, tn, best, second, ambiguous)):
            # (never shorter than one servo interval: within it the model has run on one
            # command, which a lagged or late sample makes a brief residual)
            st.iso_state = S_AMBIG if ambiguous else S_FAULT
            st.fault_rotor = best
            st.alt_rotor = second if ambiguous else -1
            st.cu_hold = by_cusum
        else:
            st.iso_state = S_SUSPECT
    elif not (held and st.under_s < tn.clear_s):   # a fault holds until clear for clear_s
        st.iso_state = S_HEALTHY
        st.fault_rotor = -1
        st.alt_rotor = -1
        st.amb_res_s = 0.0
        if held:
            # a cleared fault starts the CUSUM afresh: what it summed was the fault's (a
            # loss the fast or slow test found and held; its residual decays for seconds
            # after a recovery, above the CUSUM's drift)
            for i in range(cf.n):
                st.cu[i] = 0.0
        st.cu_hold = False


@njit_part
def baseline_track(st, cf, tn, dt, u, tau_cmd, tau_act, ts, z_f, z_s, cu_best, n):
    """Baseline and disturbance levels keep tracking while healthy and the residual
    is unremarkable (every test under ``learn_gate`` of its threshold): a loss too
    small to trip the test must not be learned into the baseline.  The trims
    follow slowly (``baseline_tau_s``); the levels are a running mean until warm."""
    if not (st.iso_state == S_HEALTHY and _under(tn, z_f, z_s, cu_best, tn.learn_gate)):
        return
    r, rs = st.r_f, st.r_s
    st.learned_s += dt
    bm = 1.0 - math.exp(-dt / tn.baseline_tau_s)
    bv = max(bm, dt / (tn.learn_s + st.learned_s))
    # f-hat's trim learns from the quietest steps only (trim_f_gate): its running mean
    # weights a young trim's steps heavily, and a loss not yet declared (a 20 %
    # loss in strong gusts can take 2 s) would be averaged into it
    quiet = _under(tn, z_f, z_s, cu_best, tn.trim_f_gate)
    if quiet:
        st.learned_f_s += dt
    bf = max(bm, dt / (tn.learn_s + st.learned_f_s))
    for j in range(3):
        # (the residual against tau0_f is r + (tau0 - tau0_f) ts)
        if quiet:
            st.tau0_f[j] += bf * (r[j] + (st.tau0[j] - st.tau0_f[j]) * ts) * ts
        st.tau0[j] += bm * r[j] * ts      # r's gradient in tau0 is -ts
        da = tau_act[j] - st.act0[j]
        dc = tau_cmd[j] - st.cmd0[j]
        e = da - st.kappa[j] * dc
        st.var_a[j] += bv * (e * e - st.var_a[j])
        st.kxy[j] += bv * (da * dc - st.kxy[j])
        st.kxx[j] += bv * (dc * dc - st.kxx[j])
        _kappa(st, cf, j)
        st.act0[j] += bm * da
        st.cmd0[j] += bm * (tau_cmd[j] - st.cmd0[j])
        st.var_d[j] += bv * (r[j] * r[j] - st.var_d[j])
        st.var_s[j] += bv * (rs[j] * rs[j] - st.var_s[j])
    st.um0 += bm * (_mean_u(u, n) - st.um0)
    if cf.cal_on:
        # the trim may follow a CG change, but only within the calibrated band
        for j in range(3):
            c0 = cf.cal_tau0n[j] * st.um0
            band = cf.cal_bandn[j] * st.um0
            st.tau0[j] = min(max(st.tau0[j], c0 - band), c0 + band)
            st.tau0_f[j] = min(max(st.tau0_f[j], c0 - band), c0 + band)


@njit_part
def result_update(st, tn, dt, held, best):
    """The step's result: status, rotor and alternative, and how long a fault has been
    held.  A large loss is sized from the direct residual (``total_loss_theta``): the
    ESO's w is still slewing towards it, and then limit-cycles about it.  So is a loss the
    direct fit sees ``f_change`` larger than the ESO's does (w still on its way: the
    first alert of a total loss would otherwise read a healthy-looking 87 %)."""
    s = st.iso_state
    st.held_s = st.held_s + dt if (s == S_FAULT or s == S_AMBIG) and held else 0.0
    st.res_status = s
    if s == S_FAULT or s == S_AMBIG:
        st.res_rotor = st.fault_rotor
    elif s == S_SUSPECT:
        st.res_rotor = best
    if s == S_AMBIG:
        st.res_alt = st.alt_rotor
    sz = st.res_rotor
    if sz >= 0 and st.dd_d[sz] > 0:
        thd = st.hd[sz] / st.dd_d[sz]
        if thd >= tn.total_loss_theta or thd - (1.0 - st.f_hat[sz]) > tn.f_change:
            st.f_hat[sz] = 1.0 - min(max(thd, -0.5), 1.0)


@njit
def isolation_update(st, cf, tn, dt, Jw, u, tau_cmd, tau_act):
    """One step.  ``Jw`` (3,) N m (eq 21's left side), ``u`` (n,) (rad/s)^2 as the
    observer used it, ``tau_cmd`` (3,) = B u and ``tau_act`` (3,) = J omega' +
    omega x J omega (the body's actual torque), N m.  Writes the ``res_*``,
    ``f_hat``, ``z``, ``z_axis``, ``f_sigma`` fields.  The parts, in order: residual
    and weights, the fits, f-hat, then (settled, the baseline learned) the tests of the
    generalised eq (23), persistence and the verdict, the trim drift and the baseline."""
    n = cf.n
    st.t_run += dt
    ts = residual_update(st, cf, tn, dt, Jw, u, tau_cmd, tau_act)
    best_f, best_s, z_f, z_s = rotor_fits(st, n)
    fhat_normal_equations(st, cf, tn, dt, ts, n)
    fhat_update(st, tn, dt, best_f, n)
    result_start(st, tn, best_f, z_f, z_s)

    # --- settle, then learn the baseline (a fault is a change)
    if st.t_run < tn.settle_s:
        st.iso_state = S_LEARNING
        return
    if not st.baseline_ready:
        baseline_learn(st, cf, tn, u, tau_cmd, tau_act, n)
        return

    # --- the tests of the generalised eq (23), with persistence
    if cf.rough:
        corroborate_update(st, cf, tn, tau_act, tau_cmd)
    warm = warm_factor(st, tn)
    over_f = fast_test(st, tn, warm, best_f, z_f)
    ready = slow_ready(st, tn)
    over_sl = slow_test(st, tn, warm, best_s, z_s, ready)
    best_c = cusum_update(st, tn, dt, warm, ready, n)
    held = st.iso_state == S_FAULT or st.iso_state == S_AMBIG
    over_cu = cusum_test(st, tn, best_c, held)
    over = over_f or over_sl or over_cu
    # the rotor of the test that is over (the fast one first)
    if over_f or not (over_sl or over_cu):
        best, th_b, ch = best_f, st.theta, st.chi2
    elif over_sl:
        best, th_b, ch = best_s, st.theta_s, st.chi2_s
    else:
        best, th_b, ch = best_c, st.theta_s, st.chi2_s
    second = argmax_last(ch, n, best) if n > 1 else -1
    if st.iso_defer:
        defer_to_command(st, over, best)
        return
    persistence_update(st, tn, dt, over, z_f, z_s, warm, ready)
    ambiguous = ambiguity_test(st, tn, best, second, th_b, ch)
    verdict_update(st, cf, tn, dt, over, held, ambiguous, best, second, not (over_f or over_sl))

    drift_update(st, cf, tn, dt, st.r_f)
    baseline_track(st, cf, tn, dt, u, tau_cmd, tau_act, ts, z_f, z_s, st.cu[best_c], n)
    result_update(st, tn, dt, held, best)


@njit
def _update_one(S, C, T, dt, Jw, u, tau_cmd, tau_act):
    isolation_update(S[0], C[0], T[0], dt, Jw, u, tau_cmd, tau_act)


@njit
def _init_one(S, C):
    isolation_init(S[0], C[0])


# ----------------------------------------------------------------- Python faces
def drift_spread(B: np.ndarray, um: float, var_t: np.ndarray, var_w: np.ndarray) -> np.ndarray:
    """:func:`drift_loss_sd_into` at a common rotor input ``um`` ((rad/s)^2) for every rotor:
    the 1-sigma loss (= of f) that a trim drift of per-axis variance ``var_t`` reads as for
    each rotor of ``B`` (3, n), its fit weighted by ``1 / (var_w + var_t)``."""
    B = np.asarray(B, dtype=float)
    n = B.shape[1]
    out = np.zeros(n)
    var_t = np.asarray(var_t, dtype=float)
    inv = 1.0 / (np.asarray(var_w, dtype=float) + var_t)
    drift_loss_sd_into(np.ascontiguousarray(B * um), inv, var_t, n, out)
    return out


def single_rotor_fit(C: np.ndarray, r: np.ndarray, inv_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`single_rotor_fit_into` for arrays: ``C`` (3, n), ``r`` (3,), ``inv_var`` (3,);
    returns ``theta`` (n,) and ``chi2`` (n,)."""
    n = C.shape[1]
    theta, chi2, sd = np.zeros(n), np.zeros(n), np.zeros(n)
    single_rotor_fit_into(np.ascontiguousarray(C, dtype=float), np.asarray(r, dtype=float),
                          np.asarray(inv_var, dtype=float), n, theta, chi2, sd)
    return theta, chi2


def conditional_losses(G: np.ndarray, g: np.ndarray, best: int) -> np.ndarray:
    """:func:`conditional_losses_into` for arrays: returns theta (n,)."""
    out = np.zeros(len(g))
    conditional_losses_into(np.ascontiguousarray(G, dtype=float), np.asarray(g, dtype=float), best, len(g), out)
    return out


#: Vehicle sources (``Vehicle.source``) whose inertia and coefficients are presets,
#: not the user's: the detector treats their model as rough (``Tuning.corroborate_z``).
ROUGH_SOURCES = ("default", "log parameters")

STATE_DTYPE = record_dtype(STATE_FIELDS)
CONFIG_DTYPE = record_dtype(CONFIG_FIELDS)


def isolation_config(vehicle, tuning, hover_omega2: float) -> dict:
    """:data:`CONFIG_FIELDS` values for a vehicle: B padded to NMAX, and the sigma
    floor, ``sigma_floor_frac`` of one rotor's torque authority at hover
    (``hover_omega2``, (rad/s)^2) per axis."""
    n = vehicle.n_motors
    if n > NMAX:
        raise ValueError(f"{n} motors: at most {NMAX} are supported")
    B = np.zeros((3, NMAX))
    B[:, :n] = vehicle.B
    authority = np.abs(vehicle.B).max(axis=1) * hover_omega2
    rough = getattr(vehicle, "source", "file") in ROUGH_SOURCES
    prior = np.array([tuning.drift_prior_frac, tuning.drift_prior_frac, tuning.drift_prior_yaw_frac])
    out = {"n": n, "B": B, "sigma_floor": tuning.sigma_floor_frac * authority, "rough": rough,
           "var_t0": (prior * authority) ** 2}
    cal = getattr(vehicle, "calibration", None)
    if cal is not None:
        out["cal_on"] = True
        out["cal_tau0n"], out["cal_bandn"] = detector_trim(cal)
        # a calibrated trim stands from this flight's by the vehicle's flight-to-flight spread
        # (the band is band_sigmas of it): the drift allowance starts from that too
        k = float(cal.get("band_sigmas", BAND_SIGMAS)) or 1.0
        out["var_t0"] = np.maximum(out["var_t0"], (out["cal_bandn"] * hover_omega2 / k) ** 2)
    return out


class Isolator:
    """The isolation stage alone (for tests and studies), over its own state record."""

    def __init__(self, vehicle, tuning):
        self.n = vehicle.n_motors
        hover = vehicle.hover_omega2()
        if hover is None:
            hover = tuning.hover_thrust_default * vehicle.omega_max_rad_s ** 2
        self._c = new_record(CONFIG_DTYPE, isolation_config(vehicle, tuning, hover))
        self._t = tuning_record(tuning)
        self._s = new_record(STATE_DTYPE)
        _init_one(self._s, self._c)

    def update(self, dt: float, Jw: np.ndarray, u: np.ndarray, tau_cmd: np.ndarray,
               tau_act: np.ndarray) -> IsolationResult:
        """One step (see :func:`isolation_update`)."""
        uu = np.zeros(NMAX)
        uu[:self.n] = u
        f = lambda a: np.asarray(a, dtype=float)  # noqa: E731
        _update_one(self._s, self._c, self._t, float(dt), f(Jw), uu, f(tau_cmd), f(tau_act))
        s = self._s[0]
        return IsolationResult(STATUS_BY_CODE[int(s["res_status"])], int(s["res_rotor"]),
                               s["f_hat"][:self.n].copy(), float(s["z"]), s["z_axis"].copy(),
                               float(s["f_sigma"]), int(s["res_alt"]))
