"""Every gain and threshold of mavfdi, in one place, with unit, default and reason.

PX4's failure-detector habit: each parameter says its unit and why its default
is what it is.  A vehicle-independent default is given in physical units where
possible; where it depends on the vehicle it is a fraction of something the
vehicle file defines (one rotor's torque authority at hover).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .observer import ObserverGains

_POS = (1e-9, math.inf)
_FRAC = (0.0, 1.0)
#: Valid range of every field (inclusive).  A value outside its range (or NaN,
#: or not a number) is rejected when the Tuning is made, naming the field.
RANGES = {
    # observer
    "delta": _POS, "lam": (1e-12, math.inf), "gyro_noise_rad_s": _FRAC, "eta_bar_sigmas": (0.0, 100.0),
    "eta_bar_nm": (0.0, 100.0), "eta_max": _POS, "eta_decay_per_s": (0.0, 1000.0),
    # isolation
    "settle_s": (0.0, 60.0), "learn_s": _POS, "baseline_tau_s": _POS, "residual_tau_s": (0.0, 10.0),
    "f_tau_s": _POS, "f_slow_tau_s": _POS, "f_change": _FRAC, "slow_tau_s": _POS, "learn_gate": _FRAC,
    "learn_min_samples": (1.0, 1e9), "warm_s": (0.0, 3600.0), "z_threshold": _POS, "z_slow_threshold": _POS,
    "min_loss": _FRAC, "persist_s": (0.0, 10.0), "clear_s": (0.0, 60.0), "ambiguity_ratio": _FRAC,
    "model_error_frac": (0.0, 10.0), "sigma_floor_frac": (1e-6, 10.0),
    # data validity
    "stale_s": _POS, "min_gyro_hz": (0.0, 10000.0), "min_servo_hz": (0.0, 10000.0), "airborne_frac": (0.0, 2.0),
    "ground_hold_s": (0.0, 60.0), "landed_frac": _FRAC, "pwm_invalid_us": (1.0, 65536.0), "rate_tau_s": _POS,
    "f_settle_taus": (0.0, 100.0), "hover_thrust_default": (0.01, 1.0),
    # alert policy
    "alert_converge_s": (0.0, 3600.0), "alert_converge_df": _FRAC, "alert_refine_interval_s": (0.0, 3600.0),
    "alert_refine_df": _FRAC, "alert_late_interval_s": (0.0, 3600.0), "alert_suspect_interval_s": (0.0, 3600.0),
    # total losses (issue 11)
    "total_loss_theta": (0.0, 1.0), "ambiguity_margin_z": (0.0, 1000.0),
    # command-level checks (issue 11, mavfdi.command_checks)
    "cmd_pin_s": (0.0, 10.0), "cmd_min_samples": (1.0, 1000.0), "cmd_pin_frac": (0.01, 1.0),
    "cmd_pin_gap_us": (0.0, 500.0), "cmd_frozen_s": (0.01, 60.0), "cmd_frozen_tol_us": (0.0, 100.0),
    "cmd_frozen_move_us": (1.0, 1000.0), "cmd_clear_s": (0.0, 60.0), "cmd_stopped_band_us": (0.0, 500.0),
    "cmd_frozen_samples": (2.0, 1000.0),
    # rough models (issue 10)
    "corroborate_z": (0.0, 100.0), "corroborate_s": (0.0, 60.0),
}


@dataclass(frozen=True)
class Tuning:
    # ---------------------------------------------------------------- observer
    # How the constants of eqs (12)-(14) are chosen (docs/paper.md section 5).
    # The gains are k = eta/(2 delta lam) + 8 delta^3/lam + 2 delta (eq 13) and
    # l = eta/(2 lam) + 8 delta^4/lam + lam/2 + 4 delta^2 (eq 14), so
    # dk/deta = 1/(2 delta lam), dl/deta = 1/(2 lam) and k/l = 1/delta along the
    # way.  l is the fastest w (hence f-hat) can move, rad/s^3.  The paper's
    # intent: l low in healthy flight, so that the observer itself smooths w,
    # and raised by eq (12) when a fault drives eps out of the dead zone.
    #  * delta = 0.01 (the paper's) keeps k = l/delta >> sqrt(l): the implicit
    #    step then holds eps ~ ((|g - w| - h l)/k)^2, so eps leaves the dead
    #    zone when the torque the model does not explain (not the gyro noise,
    #    which k squashes) is large, and w moves at l toward g.
    #  * A small lam puts l's floor in the 8 delta^4/lam term: lam = 6.0e-9 gives
    #    l0 = 13.3 rad/s^3 (k0 = 1333): healthy w follows gusts at most 13 rad/s^2
    #    per second, so little of their torque reaches f-hat.  It also makes the
    #    adaptation fast: dl/deta = 8.3e7, and eta grows by h sqrt|eps|/(2 delta)
    #    per step, so one step out of the dead zone takes l to its cap at any
    #    rate from 25 Hz to 1 kHz and w follows the fault within a step or two.
    #  * The dead zone (eta_bar_nm) and the cap (eta_max) below.
    # Why not the paper's regime (lam/2 the floor, lam = 2 l0): there k0 ~ 2 delta
    # is tiny and l rises only by sqrt|eps|/(4 delta lam) per second: with delta =
    # 0.01 and l0 = 200, a fault's |eps| ~ 0.1 rad/s raises l by ~0.04 rad/s^3 a
    # second, nothing; making it fast needs delta ~ 1e-7, i.e. k = l/delta ~ 1e9,
    # which is this small-lam regime again.  delta sets dk/dl = 1/delta and, with
    # l0 fixed, how fast l rises (dl/dt / l0 ~ (|g - w| - h l) / (32 delta^4 l)).
    # Chosen on the design flights only (benchmarks/candidates.py, 288 faulty
    # flights and 1 h fault-free, seeds from 1.6e9, 2e9 and 2.1e9, never an
    # evaluation's; docs/accuracy.md has the table): against the former default
    # (lam = 1000, l = 500 fixed; delay 1.06x the linear ESO's at equal noise,
    # 50/25 Hz median 0.152 s) and an l floor of 100-300 with the same dead zone
    # (1.12-1.21x: quieter it is not, and the linear ESO at omega_o >= 200 is
    # as fast), this tuning is 0.72x with 99.6 % detection and correct rotor and a
    # 0.144 s median at 50/25 Hz.  A 0.26-0.30 N m dead zone reaches 0.68-0.71x
    # but is slower at 50/25 Hz (0.146-0.152 s) and names the rotor less often.
    #: delta_i of eqs (12)-(14), 1/s: the paper's 0.01 (k rises 1/delta = 100
    #: times faster than l; see above).
    delta: float = 0.01
    #: lambda_i of eqs (13)-(14), rad/s^3 (eq 14 adds lam/2 to l; the paper's units
    #: are loose).
    #: Sets l's floor 8 delta^4/lam + lam/2 + 4 delta^2 = 13.3 rad/s^3 and the
    #: adaptation's speed dl/deta = 1/(2 lam) (see above).  A lower floor smooths
    #: more but finds the losses under the dead zone later (a 20 % loss of a 450
    #: quad: ~0.5 s at 12 rad/s^3, 0.43 s at 15); 13.3 was chosen on the design
    #: flights (``mavfdi bench curves --design``, benchmarks/candidates.py): floors
    #: of 4-9 are quieter but raise 3-11 false alarms in 10 h of design flight.  The paper prints 10 (``--paper-gains``):
    #: l ~ 5 rad/s^3, which its adaptation hardly moves: ~1.5 s to follow a 20 % loss.
    lam: float = 6.0e-9
    #: Gyro noise standard deviation a dead zone in rad/s is set against, rad/s.
    #: 0.005 rad/s is a typical ArduPilot-filtered MEMS gyro in flight.
    gyro_noise_rad_s: float = 0.005
    #: Dead zone eta_bar of eq (12) in multiples of ``gyro_noise_rad_s``, used when
    #: ``eta_bar_nm`` is 0 (``--paper-gains``): 4 sigma is exceeded by noise alone
    #: ~6e-5 of the time, as a growing-only gain needs.
    eta_bar_sigmas: float = 4.0
    #: Dead zone of eq (12) as the torque the model does not explain, N m (0: use
    #: eta_bar_sigmas).  Per axis eta_bar_i = (eta_bar_nm / (J_i k0))^2 rad/s with
    #: the vehicle's inertia J_i (mavfdi.observer).  0.23 N m lies above the
    #: strongest gusts the accuracy benchmark flies (0.15 N m) and below a 40 %
    #: loss of one rotor of a 450 quad (~0.25-0.35 N m about roll or pitch): on
    #: that vehicle 14 rad/s^2 about roll and pitch.  Smaller losses are found
    #: with l at its floor, more slowly.  Limits: gusts larger than this torque,
    #: or gyro noise whose finite difference (4 sigma: 4 sqrt(2) sigma / h)
    #: exceeds eta_bar_nm / J (a 450's roll axis above ~250 Hz at 0.01 rad/s,
    #: ~500 Hz at 0.005; its yaw axis, of larger inertia, above ~140 / 280 Hz),
    #: raise the gains in healthy flight, and the observer then runs like a
    #: finite difference (as mavfdi's tuning before this one did).
    eta_bar_nm: float = 0.23
    #: Cap on the adaptive state eta (an addition to the paper, whose eta is
    #: unbounded), in eta's unit (eq 12: eta integrates sqrt|eps| / (2 delta)):
    #: 2 lam (l_max - l0) with l_max = 3000 rad/s^3, so that l and k stay bounded
    #: (l <= 3000, k <= 3.0e5) and one glitch cannot take them anywhere.  At l = 3000
    #: w follows even a total loss (~40 rad/s^2 on a 450 quad) in ~0.015 s.
    eta_max: float = 3.584e-5
    #: Decay rate of eta while |eps| stays inside the dead zone, 1/s (an addition;
    #: 0 = the paper, whose gains only grow).  0.1/s: after a transient (a
    #: start-up trim, a gust the dead zone let through) the gains come back to
    #: their floor within about a minute and the observer smooths again, slowly
    #: enough that after a fault they stay up while f-hat settles and the
    #: manoeuvres move the fault's torque.  Faster decay (0.3/s and more) returns
    #: the observer to its floor between gusts, and each jump back to high gain
    #: then shows the torque it had smoothed away as a step: false alarms in the
    #: tuning flights (tens in 10 h with the lowest l floors).
    eta_decay_per_s: float = 0.1

    # -------------------------------------------------------------- isolation
    #: Time after a (re)start before anything is learned or tested, s: the
    #: observer's start-up transient (Fig 2) is over well within 1 s.
    settle_s: float = 1.0
    #: Healthy flight needed to learn the trim torque (baseline) and the
    #: disturbance level per axis, s.  Detection starts after settle + learn.
    learn_s: float = 2.0
    #: After the first learning, the baseline (trim torque) keeps tracking
    #: slowly while the vehicle is healthy, time constant s (CG shift, payload,
    #: battery); slowly, so that a loss too small to trip the test is not
    #: learned as the new normal.  The disturbance levels are a running mean
    #: (every healthy second counts equally) until they reach this time scale.
    baseline_tau_s: float = 30.0
    #: Low-pass time constant on the torque residual J w before the test (and on
    #: the body torque of the model-error term), s.  Rate-independent (alpha =
    #: 1 - exp(-dt/tau)); trades delay for noise.  0.01: the adaptive observer
    #: smooths healthy w itself (its l floor), so a longer filter only adds delay;
    #: for the observers that do not (the linear ESO, the fixed-gain STW) 0.01
    #: and 0.05 lie on one noise-delay curve, 0.01 slightly ahead
    #: (benchmarks/curves.py), so every observer uses the same value.
    residual_tau_s: float = 0.01
    #: Averaging time of the f-hat estimate, s: exponentially weighted least
    #: squares over the recent past.  It weights the moments when a rotor is
    #: well excited (high u_i) most, so an idling rotor in a manoeuvre cannot
    #: swing its estimate, at the cost of ~this much lag in f-hat.
    f_tau_s: float = 0.12
    #: Averaging time of the reported f-hat while it is steady, s.  It restarts
    #: from the f_tau_s estimate whenever the two differ by more than f_change,
    #: so a new loss shows within f_tau_s and a steady one is averaged over
    #: ~1 s of gusts.
    f_slow_tau_s: float = 1.0
    #: Difference between the fast and the slow loss estimate that counts as a
    #: change (restarts the slow average), fraction of the rotor's thrust: about
    #: 3 sigma of the fast estimate's healthy scatter.
    f_change: float = 0.08
    #: Low-pass time constant of the second, slow residual test, s.  Gusts are
    #: band-limited (~2 Hz): over 1 s they average down several times more
    #: than a step does, so a 20 % loss in strong gusts is still found (later).
    slow_tau_s: float = 1.0
    #: The baseline and disturbance levels learn only from steps whose test
    #: statistics are under this fraction of z_threshold (and of
    #: z_slow_threshold), dimensionless: a loss too small to trip the test must
    #: not be learned as normal.
    learn_gate: float = 0.8
    #: Fewest observer steps the first baseline is learned from (a variance
    #: from fewer samples is meaningless), steps.
    learn_min_samples: float = 5.0
    #: Healthy flight after which the learned disturbance level is trusted, s.
    #: Before it the threshold is raised by sqrt(warm_s / learned): a 2 s
    #: sample of band-limited gusts under- or over-states their level by ~50 %.
    warm_s: float = 6.0
    #: Threshold of the weighted residual test (generalised eq 23), in
    #: standard deviations (sigmas) of the learned disturbance level.
    z_threshold: float = 5.0
    #: Threshold of the slow test, sigmas of the slow residual's learned level.
    #: Lower than the fast one: averaged over 1 s the statistic is close to
    #: Gaussian, while the fast one sees manoeuvre transients with heavy tails.
    z_slow_threshold: float = 4.0
    #: Smallest thrust loss (1 - f, fraction of the rotor's thrust) reported as a
    #: fault: below 10 % model error
    #: (coefficients 10-20 % off, expo, lag) and a fault cannot be told apart.
    min_loss: float = 0.1
    #: The test must hold this long before "fault" (persistence), s.
    persist_s: float = 0.1
    #: Below the threshold this long clears a fault, s.
    clear_s: float = 1.0
    #: Second-best rotor explaining at least this share (fraction) of the best
    #: rotor's chi^2 means the data cannot tell them apart: "ambiguous".
    ambiguity_ratio: float = 0.6
    #: Model error assumed in B u, as a fraction (dimensionless) of the commanded torque about
    #: trim: 10-20 % coefficient error, expo and lag widen the uncertainty in
    #: manoeuvres instead of raising alarms.
    model_error_frac: float = 0.25
    #: Floor of the per-axis disturbance sigma, as a fraction of one rotor's
    #: torque authority at hover on that axis (avoids dividing by a noise-free
    #: simulation's zero).
    sigma_floor_frac: float = 0.01

    # ---------------------------------------------------------- data validity
    #: A gap longer than this in gyro or servo data is "stale": reset, s.
    stale_s: float = 0.5
    #: Below these rates the observer cannot follow the 0.1 s dynamics of a
    #: thrust loss (Nyquist for ~5 Hz content, and the ESO needs several
    #: samples per persistence window), so mavfdi refuses to guess, Hz.
    #: Gyro (body rates):
    min_gyro_hz: float = 10.0
    #: Servo outputs, Hz: the commands change more slowly than the rates.
    min_servo_hz: float = 5.0

    #: Mean commanded thrust, as a fraction of the hover thrust that the vehicle
    #: file's mass implies, below which the vehicle is taken to be on the
    #: ground (idle after arming, spooling up).  Half: a vehicle file's mass
    #: may be off by tens of percent, and no multirotor flies on half its
    #: hover thrust.
    airborne_frac: float = 0.5
    #: Once airborne, the low throttle must last this long to count as landed,
    #: s (ArduPilot's land detector also waits 1 s): aggressive manoeuvres and
    #: hard descents idle every motor for a moment.
    ground_hold_s: float = 1.0
    #: Hover thrust (fraction of full thrust, ArduPilot's linearised throttle)
    #: assumed when neither the vehicle file's mass nor the log's MOT_THST_HOVER
    #: nor the data give it: ArduPilot's own MOT_THST_HOVER default.  The report
    #: says when it was used.
    hover_thrust_default: float = 0.35
    #: Once airborne, "low throttle" means a mean thrust below this fraction
    #: (dimensionless) of the airborne gate (hysteresis: a descent throttles down too).
    landed_frac: float = 0.5
    #: A PWM at or above this is no command (65535 = "not used" in MAVLink), us.
    pwm_invalid_us: float = 2500.0
    #: Time constant of the sample-rate meters (EWMA of the interval), s.
    rate_tau_s: float = 1.0
    #: Within this many f_tau_s (dimensionless multiple) of the last restart of the
    #: slow f-hat average the fast one may still be converging, so half of
    #: f_change counts as a change.
    f_settle_taus: float = 4.0

    # ------------------------------------------------------------ alert policy
    #: While a fault lasts, a new CRITICAL goes out when f-hat has moved: during
    #: the first ``alert_converge_s`` by ``alert_converge_df`` and at most every
    #: ``alert_refine_interval_s`` (f-hat is still converging), then by
    #: ``alert_refine_df`` and at most every ``alert_late_interval_s``.
    #: Converging phase after the fault is declared, s (f-hat settles in ~1-3 s):
    alert_converge_s: float = 3.0
    #: f-hat change that is news while converging, fraction of thrust (2 %: the
    #: estimate's typical error, so an operator sees it settle):
    alert_converge_df: float = 0.02
    #: Shortest interval between CRITICALs while converging, s (5 per second at most):
    alert_refine_interval_s: float = 0.2
    #: f-hat change that is news once converged, fraction of thrust (5 %: more
    #: than gusts move a steady estimate):
    alert_refine_df: float = 0.05
    #: Shortest interval between CRITICALs once converged, s:
    alert_late_interval_s: float = 5.0
    #: At most one "suspect" WARNING per this many seconds (a flapping status
    #: must not flood the link), s.
    alert_suspect_interval_s: float = 5.0

    # ------------------------------------------------------------ total losses
    #: A named rotor whose loss, fitted to the torque residual taken straight from
    #: the gyro's derivative (J (omega' - f0), no observer), is at least this
    #: (1 - f) is sized from that fit instead of the ESO's w.  w moves at most l
    #: rad/s^3 (500 when this was set; now 13.3 at its floor, 3000 at its cap): a total loss under saturation, up to ~140
    #: rad/s^2 on a 450 quad, takes w ~0.3 s to reach, and it then limit-cycles
    #: about it by ~0.2 in f; the derivative sees the loss at once, and a loss
    #: this large drowns its noise (~0.005 N m at 200 Hz).  0.8: only near-total
    #: losses (f <= 0.2) change estimator; smaller ones keep the ESO's, quieter, fit,
    #: unless the direct fit sees ``f_change`` more loss than it (w still slewing:
    #: the first alert of a total loss would read "thrust 87 %").
    total_loss_theta: float = 0.8
    #: Two candidate rotors are "ambiguous" only when the second explains at least
    #: ``ambiguity_ratio`` of the best one's chi^2 *and* the best fit beats the
    #: second by less than this many sigmas (sqrt of the chi^2 difference).  The
    #: ratio alone calls a strong fault (z ~ 50) ambiguous when a manoeuvre (a
    #: total loss is one) inflates one axis's variance and hides the residual's
    #: sign on it; 5 sigmas is the detection threshold ``z_threshold``: the data
    #: tell the two rotors apart as surely as they tell a fault from none.  A held
    #: ambiguity is resolved when this holds for ``persist_s``.
    ambiguity_margin_z: float = 5.0

    # ------------------------------------------------------------ rough models
    #: On a rough model (no vehicle file: the built-in default, or a frame from the
    #: log's parameters, with preset inertia and coefficients), a thrust fault is
    #: declared (CRITICAL) only when the body itself moved the way the named rotor's
    #: loss moves it: the single-rotor fit of the *actual* torque J omega' + omega x
    #: J omega about its trim, against its own learned level, reaches this many
    #: sigmas within ``corroborate_s`` of the declaration.  Without it the test
    #: would read the controller's commanded torque alone, and on real airframes the
    #: slow part of that is trim (forward flight, wind, a CG that the preset does
    #: not know): on a real ArduCopter log the commanded roll and pitch torque of
    #: the preset model swing by 0.3-0.6 N m for seconds while the body's actual
    #: torque stays within 0.05 N m (coherence < 0.3 below 1 Hz).  A real loss
    #: kicks the body before the controller catches it; in that log's healthy
    #: minutes this fit stayed under 2 sigmas through the commanded swings (peaks
    #: of 5-8 in hard manoeuvres, which then need a command residual on the same
    #: rotor too), and reached 27-50 in its one real loss of control.  4 sigmas.
    corroborate_z: float = 4.0
    #: How long a corroborating kick of the body counts, s: the persistence and
    #: the fast residual's low-pass take up to ~0.3 s after it; a loss that the
    #: controller holds the body through is then still declared.
    corroborate_s: float = 1.0

    # -------------------------------------------- command-level checks (outputs)
    #: An output pinned at its limit (``cmd_pin_frac``) this long, and for
    #: ``cmd_min_samples`` servo samples in a row, while the vehicle is airborne
    #: and most other motors are not pinned, is a stuck output, s.  ArduPilot's
    #: mixer keeps every flying motor in [MOT_SPIN_MIN, MOT_SPIN_MAX], so only a
    #: corrupt sample could show it otherwise; 0.1 s is two samples at 20 Hz.
    cmd_pin_s: float = 0.1
    #: Fewest servo samples in a row a pinned or frozen output must show (one
    #: sample is not a fault, whatever the rate), samples.
    cmd_min_samples: float = 2.0
    #: "Pinned" is beyond this fraction of the way from the mixer's limit
    #: (MOT_SPIN_MIN / MOT_SPIN_MAX) to the output's (MOT_PWM_MIN / MAX): with
    #: ArduPilot's defaults at or below 1075 us, at or above 1975 us.  Half way:
    #: an idling motor in a flip sits at 1150 us, a saturated one in a climb at 1950 us.
    cmd_pin_frac: float = 0.5
    #: The pinned check on a side runs only when the mixer's limit sits at least
    #: this far inside the output's range, us: with MOT_SPIN_MIN = 0 a flying
    #: mixer reaches MOT_PWM_MIN itself, and pinned cannot be told from saturated.
    cmd_pin_gap_us: float = 20.0
    #: An output that has not moved (``cmd_frozen_tol_us``) for this long, inside
    #: the mixer's range, while *every* other motor moved by ``cmd_frozen_move_us``,
    #: is frozen, s.  "Every": in a pure roll or pitch the two motors on the
    #: axis stay still together; 0.4 s: the mixer's outputs are sums of four
    #: inputs, and one of them holding still for 0.4 s while all others move
    #: means its command no longer reaches it.
    cmd_frozen_s: float = 0.4
    #: ... and in at least this many servo samples in a row, samples: at 10 Hz,
    #: 0.4 s is four samples, and four within +-2 us while the others move
    #: happened by chance once in the fault-free hour of aggressive flights; ten
    #: (1 s at 10 Hz, still 0.4 s at 25 Hz and up) did not.
    cmd_frozen_samples: float = 10.0
    #: "Has not moved": within this of the value it stopped at, us (integer PWM
    #: rounding, one count of log quantisation).
    cmd_frozen_tol_us: float = 2.0
    #: Each other motor's range (max - min) since the frozen one stopped must be
    #: at least this, us: a calm hover moves every output by only a few us, and
    #: then a still output says nothing.
    cmd_frozen_move_us: float = 30.0
    #: An output at MOT_PWM_MIN, or at most this below it, while other motors fly
    #: is a stopped motor (Omega^2 = 0, for the pinned check to judge), us:
    #: ArduPilot stops a motor at MOT_PWM_MIN (a reassigned output goes to 1000
    #: us).  Further below (900 us, 0 = no pulse) is no command at all, a bad
    #: value, and reads "disarmed" as any impossible PWM does (issue 6: a
    #: corrupt value never raises a fault).  25 us: ESC and log jitter.
    cmd_stopped_band_us: float = 25.0
    #: A stuck or frozen output's alarm clears after its condition has been absent
    #: this long while airborne, s (a reassigned output's alarm clears when its
    #: SERVOn_FUNCTION is a motor function again, or on disarm).
    cmd_clear_s: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = RANGES[f.name]
            if not isinstance(v, (int, float)) or not (lo <= v <= hi) or math.isnan(v):
                raise ValueError(f"tuning {f.name} = {v!r} is outside its valid range [{lo:g}, {hi:g}]")

    @property
    def eta_bar(self) -> float:
        """Dead zone of eq (12) in its rad/s form (used when ``eta_bar_nm`` is 0), rad/s."""
        return self.eta_bar_sigmas * self.gyro_noise_rad_s

    def dead_zone(self, J) -> np.ndarray:
        """Eq (12)'s dead zone per axis, rad/s, for a vehicle of inertia ``J`` (3,) kg m^2."""
        return self.observer_gains().dead_zone(J)

    def observer_gains(self) -> ObserverGains:
        return ObserverGains.make(self.delta, self.lam, self.eta_bar, self.eta_max, self.eta_decay_per_s,
                                  self.eta_bar_nm)

    def paper_gains(self) -> "Tuning":
        """This tuning with the paper's printed observer (``mavfdi paper --paper-gains``):
        see :data:`PAPER_GAINS`."""
        return self.with_(**PAPER_GAINS)

    def with_(self, **changes) -> "Tuning":
        known = {f.name for f in fields(self)}
        bad = set(changes) - known
        if bad:
            raise ValueError(f"unknown tuning key(s): {', '.join(sorted(bad))}")
        return replace(self, **changes)


#: The paper's printed observer constants (Gong et al. 2020, section 3): delta =
#: 0.01, lambda = 10, gains that only grow (no decay), the dead zone in rad/s
#: (the paper prints none: 4 gyro-noise sigmas, 0.02 rad/s); eta keeps the
#: project's cap of 2000 (l <= 105 rad/s^3), as mavfdi's tuning did before
#: the dead zone became a torque.
PAPER_GAINS = {"delta": 0.01, "lam": 10.0, "eta_bar_nm": 0.0, "eta_bar_sigmas": 4.0, "eta_max": 2000.0,
               "eta_decay_per_s": 0.0}


TUNING_DTYPE = np.dtype([(f.name, "f8") for f in fields(Tuning)], align=True)


def tuning_record(tuning: Tuning) -> np.ndarray:
    """The tuning as a one-element record whose fields are the dataclass's, by name
    (what the compiled steps read as ``tn.z_threshold``)."""
    r = np.zeros(1, TUNING_DTYPE)
    for f in fields(tuning):
        r[f.name][0] = float(getattr(tuning, f.name))
    return r
