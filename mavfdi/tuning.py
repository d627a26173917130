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
#: Valid range of each field (inclusive); fields not listed take [0, inf).  A
#: value outside its range is rejected when the Tuning is made.
RANGES = {
    "delta": _POS, "lam": _POS, "gyro_noise_rad_s": (0.0, 1.0), "eta_bar_sigmas": (0.0, 100.0),
    "eta_max": _POS, "baseline_tau_s": _POS, "f_tau_s": _POS, "f_slow_tau_s": _POS,
    "slow_tau_s": _POS, "learn_gate": (0.0, 1.0), "warm_s": (0.0, 3600.0), "z_threshold": _POS,
    "z_slow_threshold": _POS, "min_loss": (0.0, 1.0), "ambiguity_ratio": (0.0, 1.0),
    "model_error_frac": (0.0, 10.0), "sigma_floor_frac": (1e-6, 10.0), "stale_s": _POS,
    "airborne_frac": (0.0, 2.0), "landed_frac": (0.0, 1.0), "pwm_invalid_us": (1.0, 65536.0),
    "rate_tau_s": _POS, "hover_thrust_default": (0.01, 1.0), "learn_min_samples": (1.0, 1e9), "learn_s": _POS,
    # total losses
    "total_loss_theta": (0.0, 1.0), "ambiguity_margin_z": (0.0, 1000.0), "ambiguity_wait_s": (0.0, 10.0),
    # command-level checks (mavfdi.command_checks)
    "cmd_pin_s": (0.0, 10.0), "cmd_min_samples": (1.0, 1000.0), "cmd_pin_frac": (0.01, 1.0),
    "cmd_pin_gap_us": (0.0, 500.0), "cmd_frozen_s": (0.01, 60.0), "cmd_frozen_tol_us": (0.0, 100.0),
    "cmd_frozen_move_us": (1.0, 1000.0), "cmd_clear_s": (0.0, 60.0), "cmd_stopped_band_us": (0.0, 500.0),
    "cmd_frozen_samples": (2.0, 1000.0), "cmd_frozen_edge_us": (0.0, 200.0),
    # rough models
    "corroborate_z": (0.0, 100.0), "corroborate_s": (0.0, 60.0), "servo_gap_factor": (0.0, 100.0),
    "servo_typical_n": (0.0, 32.0),
    # the f-hat restart hold and the evidence-weighted persistence
    "f_change_hold_s": (0.0, 10.0), "f_change_now": (1.0, 100.0), "persist_rate_max": (1.0, 10.0),
    "persist_rate_from": (1.0, 100.0), "persist_step_frac": (0.01, 1.0), "alert_total_f": (0.0, 0.5),
    # the slow test's CUSUM
    "cusum_h": (0.0, 100.0), "cusum_k": (0.1, 10.0), "cusum_cap": (1.0, 10.0),
    # the limit rule, f-hat's own trim, the mixer's swing and the limit rule's waiver
    "persist_servo_samples": (0.0, 10.0), "servo_limit_frac": (0.0, 0.5), "trim_f_gate": (0.0, 1.0),
    "servo_swing_frac": (0.05, 2.0), "limit_waive_ratio": (1.0, 100.0),
    "trim_min_loss": (0.0, 1.0), "trim_ratio": (1.0, 100.0), "trim_cos2": (0.0, 1.0),
    "trim_z": (0.0, 100.0), "trim_corr_s": _POS, "trim_thrust_share": (0.0, 1.0),
    # the vehicle's trim drift
    "drift_tau_s": _POS, "drift_prior_s": (0.0, 1e6), "drift_memory_s": _POS, "drift_clip": (1.0, 100.0),
    "drift_lag_s": _POS, "drift_k": (0.0, 100.0), "drift_k_fast": (0.0, 100.0), "drift_prior_frac": (0.0, 1.0), "drift_prior_yaw_frac": (0.0, 1.0),
    # ESC telemetry: measured rotor speed (mavfdi.rpm_checks)
    "rpm_mode": (0.0, 2.0), "rpm_fresh_s": _POS, "rpm_fresh_intervals": (1.0, 100.0), "rpm_gain_tau_s": _POS,
    "rpm_gain_min": (0.01, 1.0), "rpm_gain_max": (1.0, 100.0), "rpm_cmd_min_frac": (0.0, 1.0),
    "rpm_stall_frac": (0.0, 1.0), "rpm_stall_n": (1.0, 100.0), "rpm_ratio_tau_s": _POS,
    "rpm_mismatch_frac": (0.0, 10.0), "rpm_mismatch_s": (0.0, 600.0), "rpm_unloaded_frac": (0.0, 1.0),
    "rpm_unloaded_s": (0.0, 600.0),
    # battery voltage compensation
    "battery_stale_s": _POS, "battery_ratio_min": (0.01, 1.0), "battery_ratio_max": (1.0, 10.0),
}


@dataclass(frozen=True)
class Tuning:
    # ---------------------------------------------------------------- observer
    #: delta_i of eqs (12)-(14), 1/s.  The paper's 0.01: it keeps k's floor
    #: (2 delta) tiny, so healthy w is smooth, while eq (13) lets k grow quickly
    #: (1/(2 delta lambda) per unit eta) when |eps| leaves the dead zone.
    delta: float = 0.01
    #: lambda_i of eqs (13)-(14).  l's floor is lambda/2, and l bounds how fast
    #: w (hence f-hat) can move: rad/s^2 per second.  The paper's 10 gives
    #: l ~ 5 and a 0.7 s delay for a 20 % loss (docs/paper.md).  With the
    #: paper's delta the adaptation (12)-(14) raises k, not l (dk/dl = 1/delta),
    #: so l's floor is what sets the speed: 1000 gives l ~ 500 rad/s^3, which
    #: closes the ~15 rad/s^2 step of a 40 % loss on a 450 quad in ~0.03 s.
    #: Healthy f-hat stays quiet because of the dead zone and the isolation
    #: stage's filtering.
    lam: float = 1000.0
    #: Gyro noise standard deviation the dead zone is set against, rad/s.
    #: 0.005 rad/s is a typical ArduPilot-filtered MEMS gyro in flight.
    gyro_noise_rad_s: float = 0.005
    #: Dead zone eta_bar of eq (12) in multiples of ``gyro_noise_rad_s``.  The
    #: gains only ever grow (eq 12), so the dead zone must sit above the noise:
    #: 4 sigma is exceeded by noise alone ~6e-5 of the time.
    eta_bar_sigmas: float = 4.0
    #: Cap on the adaptive state eta (an addition to the paper, whose eta is
    #: unbounded): one glitch must not freeze k, l high for the rest of a flight.
    eta_max: float = 2000.0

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
    #: Low-pass time constant on the torque residual J w before the test, s.
    #: Rate-independent (alpha = 1 - exp(-dt/tau)); trades delay for noise.
    residual_tau_s: float = 0.05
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
    #: change (restarts the slow average).
    f_change: float = 0.08
    #: In a steady state (healthy, or a fault standing for longer than this) a
    #: disagreement must last this long to restart the slow f-hat average, s.  A
    #: manoeuvre's model error (lag, expo, coefficients) parts the fast estimate
    #: from the slow one for one to three f_tau_s; restarting on it copied that
    #: swing into the reported f-hat (+-0.1 for 0.3 s in aggressive flights, the
    #: tail of |f-hat - f|).  2.5 f_tau_s.  While a decision is near (suspect,
    #: ambiguous, a fault younger than this) a change restarts at once.
    f_change_hold_s: float = 0.3
    #: ... unless the two differ by this many times f_change: a step that large is
    #: a change (a second loss, a total loss), restarted at once.
    f_change_now: float = 3.0
    #: Low-pass time constant of the second, slow residual test, s.  Gusts are
    #: band-limited (~2 Hz): over 1 s they average down several times more
    #: than a step does, so a 20 % loss in strong gusts is still found (later).
    slow_tau_s: float = 1.0
    #: The baseline and disturbance levels learn only from steps whose test
    #: statistics are under this fraction of z_threshold.
    learn_gate: float = 0.8
    #: f-hat is sized against its own trim, the same mean as the test's but a running mean
    #: until baseline_tau_s (every healthy second counts equally), learned only from steps
    #: whose statistics are under this fraction of their thresholds.  The test's trim
    #: follows slowly so that a small loss is not learned as normal; sized against it, a
    #: fault carries the error of a learn_s mean in strong gusts (~0.02 N m, a tenth of a
    #: 30 % loss's torque) for as long as it lasts.  0.5: with learn_gate (0.8) a 20 %
    #: loss that took 2 s to declare was partly averaged into the running mean.
    trim_f_gate: float = 0.5
    #: Fewest observer steps the first baseline is learned from (a variance
    #: from fewer samples is meaningless), steps.
    learn_min_samples: float = 5.0
    #: Healthy flight after which the learned disturbance level is trusted, s.
    #: Before it the threshold is raised by sqrt(warm_s / learned): a 2 s
    #: sample of band-limited gusts under- or over-states their level by ~50 %.
    warm_s: float = 6.0
    #: Threshold of the weighted residual test (generalised eq 23), in
    #: standard deviations of the learned disturbance level.
    z_threshold: float = 5.0
    #: Threshold of the slow test, sigmas of the slow residual's learned level.
    #: Lower than the fast one: averaged over 1 s the statistic is close to
    #: Gaussian, while the fast one sees manoeuvre transients with heavy tails.
    #: 4.25 rather than 4, chosen on design seeds 71-76 and 81-92
    #: (``benchmarks/alarm_tradeoff.py``): on 71-76 it removed the gust-tail alarms of a
    #: young level (76000563 at 4.3 sigma, 2075000621) at no cost to the 144 f = 0.9
    #: detections; on 81-92 it removed no alarm and cost 6 of 288 detections (4 is the
    #: other side of that trade).  4.5 and 5 cost 2 and 3 of the 144.
    z_slow_threshold: float = 4.25
    #: Smallest thrust loss (1 - f) reported as a fault: below 10 % model error
    #: (coefficients 10-20 % off, expo, lag) and a fault cannot be told apart.
    min_loss: float = 0.1
    #: Threshold of the third test, a CUSUM per rotor of the slow test's signed
    #: statistic, in sigmas x slow_tau_s (0: off).  A 10 % loss in strong gusts sits at
    #: 2-3 sigma of the slow residual for the seconds it lasts, under z_slow_threshold
    #: most of the time; the CUSUM adds up what lies over its drift.  Chosen on the
    #: design seeds 29-34: 4 found 109 and 3 found 119 of 144 f = 0.9 flights with the
    #: same one false alarm in 60 h as no CUSUM (93 found), 2 found 129 with 5.
    cusum_h: float = 3.0
    #: Least drift of the CUSUM, sigmas.  The drift is half the statistic of a
    #: min_loss loss (a CUSUM's classic k = shift / 2), which in calm air is large
    #: (the other tests find such losses first); in strong gusts this floor keeps a
    #: gust's zero-mean excursions from adding up.
    cusum_k: float = 1.0
    #: The CUSUM is held under this many cusum_h, so that a fault it holds clears
    #: within (cusum_cap - 1) cusum_h / cusum_k slow_tau_s of the loss ending.
    cusum_cap: float = 1.5
    #: The test must hold this long before "fault" (persistence), s.
    persist_s: float = 0.1
    #: Strong evidence shortens the hold: the persistence grows at
    #: z / (persist_rate_from x threshold) times real time, at least 1 and at most
    #: this fast (1: a fixed hold), and never ends within one servo interval (the
    #: model has then run on one command, which a lagged or late sample makes a brief
    #: residual).  A 50 % loss, at 3-10x the threshold, is declared after
    #: persist_s / persist_rate_max.  1.5 (0.067 s): on the design sets 2 gained only
    #: 5 ms more.
    persist_rate_max: float = 1.5
    #: Evidence must exceed this many thresholds before it shortens the hold.  A false
    #: alarm's z sits just over its threshold: with 1, a z 7 % over it moved one
    #: hexa's 5-sample hold (50 Hz) into a false alarm.
    persist_rate_from: float = 1.5
    #: No single detector step counts for more than this share of persist_s in the hold.
    #: The first gyro sample after lost ones spans the gap (0.12 s at 25 Hz with two
    #: lost) and carries the observer's transient over it; counted at its full dt, with
    #: the evidence rate, it alone filled the hold: a fault on one sample (25/10 Hz
    #: aggressive flights with 5 % message loss).  0.5: at least two steps.
    persist_step_frac: float = 0.5
    #: A servo command older than this many servo intervals (a dropped or late
    #: SERVO_OUTPUT_RAW) holds the test's persistence: in a hard manoeuvre the model
    #: then runs on a stale command, and the residual it leaves is no loss.  0: off.
    servo_gap_factor: float = 1.5
    #: The servo intervals are counted in the stream's nominal interval: the median of
    #: its last this many intervals, samples.  The rate meter's mean weighs an interval by
    #: its length, so with 5 % of a 10 Hz stream lost it read 0.15 s, and the gap check
    #: above held only commands over 0.23 s old.  9: a lost sample is one interval in nine;
    #: a real rate change shows within five samples.  At most the 32 the state stores;
    #: under 3, the rate meter's mean interval.
    servo_typical_n: float = 9.0
    #: When the command the test went over on had an output at a limit of its range
    #: (servo_limit_frac), a fault is declared only after this many newer servo samples
    #: have left the residual standing.  Between samples the model runs on the last
    #: command while the body follows newer ones; a clipped output can leave its limit
    #: at any moment, and at 10 Hz SERVO_OUTPUT_RAW with a saturating mixer that left a
    #: residual of z 6-10 that the next sample took away.  Applied to every fault, 2 cost
    #: 0.12 s of median delay at 25/10 Hz; at a limit only, the medians did not move
    #: (design seeds 29-30).  0: off.
    persist_servo_samples: float = 2.0
    #: An output this close to either end of its range (a fraction of spin_min..spin_max)
    #: is at a limit.
    servo_limit_frac: float = 0.02
    #: A sample also counts as at a limit when the mixer is swinging: an output moved
    #: this fraction of its range (spin_min..spin_max) into the sample before, or moves
    #: it into this one after a sample at a limit.  The model's hold error between
    #: samples is then of the size of the steps.  One big step from steady flight (a
    #: fault's first correction) is not a swing.  0.3: the 10 Hz aliasing alarms of
    #: aggressive saturating flights (2052000569, 2061000584) came on steps of 0.3-0.45
    #: of the range.  Over 1: off.
    servo_swing_frac: float = 0.3
    #: Evidence this many times the threshold (the largest ratio since the test went
    #: over) is a fault at once, not held by the limit rule: the hold error at a limit or
    #: in a swing reached 1.6-2.7 times the threshold (2.7 in 2050000779), while a total
    #: loss in the same aggressive saturating flights reached 4.8.  100: never waived.
    limit_waive_ratio: float = 3.0
    #: Below the threshold this long clears a fault, s.
    clear_s: float = 1.0
    #: Second-best rotor explaining at least this share of the best rotor's
    #: chi^2 means the data cannot tell them apart: "ambiguous".
    ambiguity_ratio: float = 0.6
    #: Model error assumed in B u, as a fraction of the commanded torque about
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
    min_gyro_hz: float = 10.0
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
    #: Once airborne, "low throttle" means a mean thrust below this fraction of
    #: the airborne gate (hysteresis: a descent throttles down too).
    landed_frac: float = 0.5
    #: A PWM at or above this is no command (65535 = "not used" in MAVLink), us.
    pwm_invalid_us: float = 2500.0
    #: With ArduPilot's battery voltage compensation on (MOT_BAT_VOLT_MAX/MIN
    #: set), a battery voltage older than this is no longer used: the thrust
    #: map falls back to the battery at MOT_BAT_VOLT_MAX (v = 1), s.  ArduPilot
    #: streams SYS_STATUS at 1-2 Hz (SR_EXT_STAT) and logs BAT / CURR at
    #: 10 Hz; 5 s rides out several lost messages, and a pack sags ~1 V over
    #: minutes, so a voltage 5 s old is still right to a fraction of a percent.
    battery_stale_s: float = 5.0
    #: Plausible battery voltages, as a ratio V / MOT_BAT_VOLT_MAX; one outside
    #: is a bad reading (a sense line off, a misconfigured divider, a value
    #: from another pack) and is ignored.  ArduPilot clamps its own estimate at
    #: 0.6; a loaded pack dips below that only when nearly empty, so 0.5.  A
    #: full pack reads at most ~1.05 of a MOT_BAT_VOLT_MAX set at 4.2 V/cell;
    #: 1.2 leaves room for a MOT_BAT_VOLT_MAX set low and sensor error.
    battery_ratio_min: float = 0.5
    battery_ratio_max: float = 1.2
    #: Time constant of the sample-rate meters (EWMA of the interval), s.
    rate_tau_s: float = 1.0
    #: Within this many f_tau_s of the last restart of the slow f-hat average the
    #: fast one may still be converging, so half of f_change counts as a change.
    f_settle_taus: float = 4.0

    # ------------------------------------------------------------ alert policy
    #: While a fault lasts, a new CRITICAL goes out when f-hat has moved: during
    #: the first ``alert_converge_s`` by ``alert_converge_df`` and at most every
    #: ``alert_refine_interval_s`` (f-hat is still converging), then by
    #: ``alert_refine_df`` and at most every ``alert_late_interval_s``.
    alert_converge_s: float = 3.0
    alert_converge_df: float = 0.02
    alert_refine_interval_s: float = 0.2
    alert_refine_df: float = 0.05
    alert_late_interval_s: float = 5.0
    #: The first f-hat at or below this (the motor is gone), as the text shows it
    #: (two decimals), goes out at once,
    #: whatever the refine interval: the one refinement a pilot must not wait for.
    #: 0.05, bench's "sized" criterion for a total loss.
    alert_total_f: float = 0.05

    #: Share of the learned trim torque that scales with the mean rotor input (the
    #: thrust): 1, all of it (a CG offset, a tilted or weak motor make a torque in
    #: proportion to the thrust); 0, a constant trim.  With a constant trim a hard
    #: manoeuvre's thrust cut (every motor near MOT_SPIN_MIN for half a second) left a
    #: CG offset's trim as a residual as large as a total loss of the rotor beside it:
    #: most false alarms of the 10-hour runs (aggressive flights with a 1-2 cm CG offset).
    trim_thrust_share: float = 1.0

    # ------------------------------------------------ a loss before the start
    #: The trim learned at the start is read as a rotor that was already weak
    #: (isolation.start_trim_fit) only when the loss it implies, read from yaw alone
    #: and from roll/pitch alone, is at least this in both: below it, model error
    #: (kQ 15 %, kT 8 %) and a CG offset of a few mm are as large.
    trim_min_loss: float = 0.2
    #: ... and the two readings agree within this factor (a CG offset plus a yaw trim
    #: from motor-to-motor kQ spread rarely agree in both direction and size; with 2,
    #: 2 of 30 healthy hexa/octa flights of the design set were read as a weak rotor,
    #: with 1.5 none).
    trim_ratio: float = 1.5
    #: ... and the roll/pitch trim points along the rotor's column: cos^2 of the angle
    #: at least this (0.9: within ~18 degrees).
    trim_cos2: float = 0.9
    #: ... and both readings stand this many standard errors above zero.  The trim is a
    #: mean over learn_s of a residual whose gusts have content down to DC; its standard
    #: error per axis is sigma sqrt(trim_corr_s / learn_s).
    trim_z: float = 2.0
    #: Correlation time of the residual's disturbance for that standard error, s
    #: (gusts band-limited to ~2 Hz).  The same error is part of the slow test's level
    #: learned at take-off: the slow residual hardly varies within learn_s, so its spread
    #: about the window's mean is 2-3 times too small, and what the test meets next,
    #: rs - tau0, carries the trim's error too (the median ratio of the learned sigma to
    #: the one 40 s later was 0.5-0.65 without it, 0.85-1.1 with it).
    trim_corr_s: float = 0.25

    # ------------------------------------------------------------ trim drift
    #: A real vehicle's trim wanders in healthy flight (CG and battery moves, motor
    #: efficiency, airspeed, yaw): each motor's share of the total command moves by
    #: 0.02-0.04 within seconds and by several hundredths over tens of seconds on real
    #: ArduCopter quads.  tau0 follows over baseline_tau_s and lags it; the slow test and
    #: its CUSUM allow for that lag by the drift's learned variance
    #: (:func:`mavfdi.isolation.drift_update`).  The drift is the residual's mean over
    #: this time, s: long against gusts (~2 Hz), short against the drift (tens of s).
    drift_tau_s: float = 4.0
    #: The drift's prior, per axis, as the loss of one rotor at hover its torque would
    #: read as (roll and pitch; yaw), before this vehicle's own drift is learned: sized
    #: to real quads, whose trim wanders by the torque of a 3-5 % loss in roll and pitch
    #: and more in yaw.  0: a vehicle known to hold its trim.
    drift_prior_frac: float = 0.04
    drift_prior_yaw_frac: float = 0.08
    #: The prior counts as this much flight, s: the learned drift takes over after it.
    drift_prior_s: float = 60.0
    #: The learned drift remembers this much healthy flight, s.
    drift_memory_s: float = 300.0
    #: Each step's squared drift counts at most this many learned sigmas, squared: an
    #: undeclared loss moves the learned spread by little.
    drift_clip: float = 3.0
    #: The drift's time scale is read from its change over this lag, s.
    drift_lag_s: float = 2.0
    #: The slow test and the CUSUM count only the loss beyond this many of the drift's
    #: spread in loss units (per rotor): drift-sized deviations never make a fault.
    drift_k: float = 3.0
    #: The same for the fast test, whose residual carries the drift too.
    drift_k_fast: float = 2.0
    #: At most one "suspect" WARNING per this many seconds (a flapping status
    #: must not flood the link), s.
    alert_suspect_interval_s: float = 5.0

    # ------------------------------------------------------------ total losses
    #: A named rotor whose loss, fitted to the torque residual taken straight from
    #: the gyro's derivative (J (omega' - f0), no observer), is at least this
    #: (1 - f) is sized from that fit instead of the ESO's w.  w moves at most l
    #: rad/s^3 (``lam`` / 2 = 500): a total loss under saturation, up to ~140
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
    #: A test that holds but cannot yet tell two rotors apart stays "suspect" this
    #: much longer than ``persist_s`` before it is declared "ambiguous", s: on hexa
    #: and octa frames a neighbour's column of B is close to the faulty rotor's, and
    #: the first 0.1-0.2 s after a loss often fit both; a few tenths later the data
    #: name one.  Declared "ambiguous" at once, the first alarm would name two rotors
    #: where waiting names the right one.
    ambiguity_wait_s: float = 0.4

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
    #: 0.4 s is four samples, and four within +-2 us (the tolerance then) while the
    #: others move happened by chance once in the fault-free hour of aggressive flights; ten
    #: (1 s at 10 Hz, still 0.4 s at 25 Hz and up) did not.
    cmd_frozen_samples: float = 10.0
    #: "Has not moved": within this of the value it stopped at, us.  0.5: the same
    #: integer PWM in every sample (SERVO_OUTPUT_RAW and RCOU carry whole
    #: microseconds, and an output whose command no longer reaches it repeats its
    #: value exactly).  With 2 us (one count either side) a controller output that
    #: merely hovered at 1481-1483 us for 0.4 s while the others moved, by chance in
    #: aggressive flight, was "frozen": 3 of the false alarms in 60 fault-free hours.
    cmd_frozen_tol_us: float = 0.5
    #: "Inside the mixer's range": more than this from the limits computed from the
    #: parameters (MOT_SPIN_MIN/MAX over MOT_PWM_MIN/MAX), us.  The autopilot's own limit
    #: can sit a few us off that: ArduCopter 3.3 (real log171) held a motor saturated at
    #: 1853 us for 11 s after its crash, against 1855 computed, and that is no frozen output.
    cmd_frozen_edge_us: float = 5.0
    #: Each other motor's range (max - min) since the frozen one stopped must be
    #: at least this, us: a calm hover moves every output by only a few us, and
    #: then a still output says nothing.
    cmd_frozen_move_us: float = 30.0
    #: An output at MOT_PWM_MIN, or at most this below it, while other motors fly
    #: is a stopped motor (Omega^2 = 0, for the pinned check to judge), us:
    #: ArduPilot stops a motor at MOT_PWM_MIN (a reassigned output goes to 1000
    #: us).  Further below (900 us, 0 = no pulse) is no command at all, a bad
    #: value, and reads "disarmed" as any impossible PWM does (a
    #: corrupt value never raises a fault).  25 us: ESC and log jitter.
    cmd_stopped_band_us: float = 25.0
    #: A stuck or frozen output's alarm clears after its condition has been absent
    #: this long while airborne, s (a reassigned output's alarm clears when its
    #: SERVOn_FUNCTION is a motor function again, or on disarm).
    cmd_clear_s: float = 1.0
    #: ESC telemetry (:mod:`mavfdi.rpm_checks`).  How a motor's measured speed enters the
    #: model: 0 not at all (the command's thrust curve only), 1 the command's Omega^2 times
    #: the motor's gain u_meas / u_cmd learned from its rpm (low-passed over
    #: ``rpm_gain_tau_s``), 2 the last measured Omega^2 held between reports
    rpm_mode: float = 1.0
    #: a motor's rpm is fresh while newer than the larger of this and
    #: ``rpm_fresh_intervals`` of its telemetry's own interval, s
    rpm_fresh_s: float = 0.3
    rpm_fresh_intervals: float = 3.0
    rpm_gain_tau_s: float = 1.0
    rpm_gain_min: float = 0.25
    rpm_gain_max: float = 4.0
    #: "commanded above idle": the command's actuator fraction (0 at MOT_SPIN_MIN, 1 at
    #: MOT_SPIN_MAX) at least this
    rpm_cmd_min_frac: float = 0.1
    #: not spinning: ``rpm_stall_n`` fresh reports in a row below this fraction of the
    #: speed its command gives (the vehicle file's thrust curve, with the motor lag)
    rpm_stall_frac: float = 0.15
    rpm_stall_n: float = 2.0
    #: speed ratio rpm / expected, low-passed over this for the slower checks, s
    rpm_ratio_tau_s: float = 2.0
    #: spins far from its command: |ratio - 1| above this and away from the other motors'
    #: by half as much, for ``rpm_mismatch_s`` (airborne)
    rpm_mismatch_frac: float = 0.2
    rpm_mismatch_s: float = 2.0
    #: unloaded: ratio above the other motors' median by this fraction for
    #: ``rpm_unloaded_s`` (airborne)
    rpm_unloaded_frac: float = 0.03
    rpm_unloaded_s: float = 3.0

    def __post_init__(self):
        check_ranges(self, RANGES, "tuning", default=(0.0, math.inf))

    @property
    def eta_bar(self) -> float:
        """Dead zone of eq (12), rad/s."""
        return self.eta_bar_sigmas * self.gyro_noise_rad_s

    def observer_gains(self) -> ObserverGains:
        return ObserverGains.make(self.delta, self.lam, self.eta_bar, self.eta_max)

    def with_(self, **changes) -> "Tuning":
        known = {f.name for f in fields(self)}
        bad = set(changes) - known
        if bad:
            raise ValueError(f"unknown tuning key(s): {', '.join(sorted(bad))}")
        return replace(self, **changes)


def check_ranges(obj, ranges: dict, label: str, default: tuple[float, float] | None = None) -> None:
    """Reject a dataclass ``obj`` whose numeric field lies outside its inclusive range in
    ``ranges`` (``default`` for fields not listed; None: every field must be listed):
    one ValueError naming ``label``, the field, the value and the range.  NaN is outside
    every range."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        lo, hi = ranges[f.name] if default is None else ranges.get(f.name, default)
        if not (isinstance(v, (int, float)) and lo <= v <= hi):
            raise ValueError(f"{label} {f.name} = {v!r} is outside its valid range [{lo:g}, {hi:g}]")


TUNING_DTYPE = np.dtype([(f.name, "f8") for f in fields(Tuning)], align=True)


def tuning_record(tuning: Tuning) -> np.ndarray:
    """The tuning as a one-element record whose fields are the dataclass's, by name
    (what the compiled steps read as ``tn.z_threshold``)."""
    r = np.zeros(1, TUNING_DTYPE)
    for f in fields(tuning):
        r[f.name][0] = float(getattr(tuning, f.name))
    return r
