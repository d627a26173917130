"""Motor health across flights: each motor's share of the total command in steady flight.

A propeller damaged on the ground starts the flight damaged: the detector learns it as
the vehicle's trim ("a fault is a change" sees nothing), and one flight alone cannot
say whether a motor that works harder is weak or carries a CG offset.  A history of
flights can: a motor whose share steps up against the vehicle's own healthy flights,
by more than their flight-to-flight spread and with the signature of one weak rotor
rather than that of a moved battery, is the one to inspect.

**The share.**  u_i = Omega^2 commanded for motor i (the PWM through the vehicle's
ESC map, at the battery voltage last heard with ArduPilot's battery compensation on);
``share_i = u_i / mean(u)``.  Measured only in steady flight (:func:`steady_mask`):
armed, every motor between MOT_PWM_MIN and MOT_PWM_MAX (airborne, unsaturated), the
mean command within ``hover_band`` of the flight's hover command, body rates low
(roll/pitch and yaw limits, the gyro averaged over ``rate_avg_s``), and ``settle_s``
away from take-off and landing.  The steady samples are cut into ``window_s``
windows of the log's clock; each window gives a share per motor and its mean
throttle.  The flight's share is the windows' mean corrected to the flight's hover
throttle (a ridge regression of each motor's share on the window's throttle: the
thrust curve's error moves the shares with throttle).  Battery voltage enters through
the ESC map; a common battery sag cancels in a share.  Velocity is not read (steady,
near-hover windows keep its trim small).

**The signatures.**  ArduPilot mixes in thrust: every steady command vector lies in
``1 + span(roll, pitch, yaw factors)``.  A rotor giving only ``f`` of its thrust (and
drag) makes the controller re-solve thrust and the three torques, which moves the
shares along a pattern fixed by the geometry (:class:`Signatures`, exact for any f):
on a quad X the weak motor's share rises alone (4 / (1 + 3 f)); on a hexa it spreads
over its neighbours.  A CG or battery move shifts only the roll/pitch combinations;
the yaw-paired motors' wander shifts the yaw combination.

**The test.**  Against a pool of healthy flights (the calibration's flights, then
the history's own recent unflagged ones) the delta ``share - reference`` has a
flight-to-flight covariance: a structured prior (CG roll/pitch, yaw pair, per
motor; :class:`HealthConfig`) updated by the pool's own scatter, plus the flight's
and the reference's standard errors.  For each motor the generalised likelihood
ratio of "motor i lost thrust" gives a size ``a_i`` and a z-score; the largest is
the candidate.  It is "weak" when its z passes ``z_weak``, its f is at most
``1 - min_loss``, the yaw combination carries its share of the step (a CG move
carries none): ``yaw_z`` at least ``min_yaw_z``, its step explains the delta (what is
left is a healthy flight's scatter: a yaw pair's wander or a moved battery is no one
motor's step) and it explains it clearly better than the runner-up motor; two motors
that explain it about as well are both "unknown" (``ambiguous``).  "strong" is the
mirror image (a motor working less than its history: a new propeller, or all the
others worn), tried only when no motor is weak: on a hexa X a weak motor and a strong
opposite one move the shares alike, and damage makes rotors weak.
Fewer than ``min_reference_flights`` healthy flights give "unknown": one flight's
trim says nothing about how far the next healthy one stands from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .samples import ArmedSample, BatterySample, SampleArrays
from .vehicle import Vehicle

#: ``finding`` values of a motor.
FINDINGS = ("ok", "weak", "strong", "unknown")
#: Version of the history JSON (docs/motor-health.md).
HISTORY_VERSION = 1


@dataclass(frozen=True)
class HealthConfig:
    """Windows, priors and thresholds of the motor-health reading (units in the names)."""

    #: window length, s: shares are averaged per window, then over the windows
    window_s: float = 2.0
    #: a window counts with at least this fraction of its servo samples steady
    window_fill: float = 0.6
    #: away from take-off and landing (and any dip below the hover band), s
    settle_s: float = 3.0
    #: body-rate limits of steady flight, rad/s, on the gyro averaged over rate_avg_s
    max_rate_rp_rad_s: float = 0.35
    max_rate_yaw_rad_s: float = 0.6
    rate_avg_s: float = 0.5
    #: mean command within this fraction of the flight's hover command
    hover_band: float = 0.25
    #: PWM margin from MOT_PWM_MIN / MAX, fraction of the range (a saturated motor's share is clipped)
    pwm_margin: float = 0.02
    #: steady flight needed for a share, s
    min_steady_s: float = 10.0
    #: batch length for the flight's standard error (windows are correlated over tens of s), s
    batch_s: float = 10.0
    #: ridge weight of the throttle correction (prior slope 0), in windows' worth
    throttle_ridge: float = 20.0
    #: prior flight-to-flight spread of a motor's share (1 sigma per motor) in each pattern:
    #: CG roll and pitch (battery placement), the yaw pair, and each motor alone
    prior_rp_sd: float = 0.02
    prior_yaw_sd: float = 0.015
    prior_motor_sd: float = 0.006
    #: the prior counts as this many flights of scatter
    prior_flights: float = 4.0
    #: z of a weak motor; of a strong one (tried only when no motor is weak)
    z_weak: float = 3.0
    z_strong: float = 3.5
    #: the weak (or strong) motor must explain the delta better than the runner-up by
    #: runner_up_chi2 + runner_up_frac z^2 (z^2 - z_2^2, twice a log-likelihood ratio);
    #: else the step is "ambiguous"
    runner_up_chi2: float = 1.0
    runner_up_frac: float = 0.05
    #: what the candidate's step leaves unexplained may be a healthy flight's scatter (chi^2
    #: at this probability) plus this fraction of its own z^2 (the signature's model error)
    fit_p: float = 0.999
    fit_model_frac: float = 0.2
    #: smallest loss (1 - f) named weak, and gain (f - 1) named strong
    min_loss: float = 0.03
    #: the yaw combination must carry the candidate's step, in its own sigmas (a CG move has none)
    min_yaw_z: float = 1.0
    #: healthy flights a finding needs in the reference pool
    min_reference_flights: int = 3
    #: the history's own flights in the pool (most recent unflagged), besides the calibration's
    recent_flights: int = 10


# ------------------------------------------------------------------ commands
def motor_commands(vehicle: Vehicle, arrays: SampleArrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, pwm)`` at the servo samples: u (M, n) = Omega^2, (rad/s)^2, with ArduPilot's
    battery compensation at the voltage last heard before each sample (as the detector
    maps it); pwm (M, n) us."""
    t = np.asarray(arrays.servo_t, dtype=float)
    if len(t) == 0:
        n = vehicle.n_motors
        return t, np.zeros((0, n)), np.zeros((0, n))
    pwm = np.asarray(arrays.servo, dtype=float).reshape(len(t), -1)[:, vehicle.servo_channels]
    bat = [(e.t_s, e.volts) for e in arrays.events
           if isinstance(e, BatterySample) and math.isfinite(e.volts) and e.volts > 0]
    if vehicle.esc.battery_compensation and bat:
        bt, bv = np.array(bat).T
        i = np.searchsorted(bt, t, side="right") - 1
        ratio = np.where(i >= 0, bv[np.maximum(i, 0)] / vehicle.esc.batt_voltage_max, 1.0)[:, None]
        u = vehicle.omega_max_rad_s ** 2 * vehicle.esc.thrust_fraction_at_ratio(pwm, ratio)
    else:
        u = vehicle.pwm_to_omega2(pwm)
    return t, u, pwm


def _armed_at(arrays: SampleArrays, t: np.ndarray) -> np.ndarray:
    ev = [(e.t_s, e.armed) for e in arrays.events if isinstance(e, ArmedSample)]
    if not ev:
        return np.ones(len(t), bool)        # a log without arm events: the motors' PWM decides
    et = np.array([x[0] for x in ev])
    ea = np.array([x[1] for x in ev], bool)
    i = np.searchsorted(et, t, side="right") - 1
    return np.where(i >= 0, ea[np.maximum(i, 0)], False)


def _erode(mask: np.ndarray, t: np.ndarray, s: float) -> np.ndarray:
    """``mask`` less ``s`` seconds at both ends of each of its runs."""
    if s <= 0 or not mask.any():
        return mask
    out = mask.copy()
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    for a, b in zip(starts, ends):
        keep = (t[a:b] >= t[a] + s) & (t[a:b] <= t[b - 1] - s)
        out[a:b] = keep
    return out


def _smoothed_rates(arrays: SampleArrays, t: np.ndarray, avg_s: float) -> np.ndarray:
    """|gyro| averaged over ``avg_s`` (a running mean on the gyro clock), at times ``t``, (M, 3)."""
    gt = np.asarray(arrays.gyro_t, dtype=float)
    if len(gt) < 2:
        return np.full((len(t), 3), np.inf)
    g = np.abs(np.asarray(arrays.gyro, dtype=float))
    c = np.vstack([np.zeros((1, 3)), np.cumsum(g, axis=0)])
    hi = np.searchsorted(gt, t, side="right")
    lo = np.searchsorted(gt, t - avg_s, side="left")
    n = np.maximum(hi - lo, 1)[:, None]
    out = (c[hi] - c[lo]) / n
    out[hi - lo == 0] = np.inf
    return out


def steady_mask(vehicle: Vehicle, arrays: SampleArrays, cfg: HealthConfig | None = None) -> dict:
    """Which servo samples are steady flight (module docstring); with the commands and
    the flight's hover command."""
    cfg = cfg or HealthConfig()
    t, u, pwm = motor_commands(vehicle, arrays)
    e = vehicle.esc
    margin = cfg.pwm_margin * (e.pwm_max - e.pwm_min)
    running = np.all((pwm > e.pwm_min + margin) & (pwm < e.pwm_max - margin), axis=1) & _armed_at(arrays, t)
    ubar = u.mean(axis=1) if len(t) else np.zeros(0)
    # where to look for hover: the vehicle's own hover (mass, MOT_THST_HOVER, calibration), else
    # the upper quartile of the running commands (a log is mostly flight; idling on the ground
    # armed sits far below), then re-centred on the samples near it
    hover = None
    if running.sum() >= 10:
        known = vehicle.hover_omega2()
        hover = float(known) if known else float(np.percentile(ubar[running], 75))
    if hover is None or hover <= 0:
        return {"t": t, "u": u, "mask": np.zeros(len(t), bool), "hover_u": None}
    near = running & (np.abs(ubar / hover - 1.0) <= cfg.hover_band)
    hover = float(np.median(ubar[near])) if near.sum() >= 10 else hover
    near = running & (np.abs(ubar / hover - 1.0) <= cfg.hover_band)
    airborne = _erode(near, t, cfg.settle_s)
    rates = _smoothed_rates(arrays, t, cfg.rate_avg_s)
    calm = (rates[:, 0] < cfg.max_rate_rp_rad_s) & (rates[:, 1] < cfg.max_rate_rp_rad_s) \
        & (rates[:, 2] < cfg.max_rate_yaw_rad_s)
    return {"t": t, "u": u, "mask": airborne & calm, "hover_u": hover}


def flight_shares(vehicle: Vehicle, arrays: SampleArrays, cfg: HealthConfig | None = None) -> dict:
    """One flight's motor shares in steady flight.

    Returns ``{"share": [n], "share_sd": [n] (spread of the window shares),
    "share_se": [n] (standard error of the flight's share, from batch means),
    "windows", "steady_s", "hover_u", "throttle_slope": [n]}``, or
    ``{"share": None, "reason": ...}`` when the flight has too little steady flight."""
    cfg = cfg or HealthConfig()
    n = vehicle.n_motors
    st = steady_mask(vehicle, arrays, cfg)
    t, u, mask = st["t"], st["u"], st["mask"]
    if len(t) < 10:
        return {"share": None, "reason": "no servo outputs"}
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    steady_s = float(mask.sum() * dt)
    if st["hover_u"] is None:
        return {"share": None, "reason": "never airborne (no motors running between MOT_PWM_MIN and MAX)",
                "steady_s": 0.0}
    wid = np.floor((t - t[0]) / cfg.window_s).astype(int)
    per_win = max(1.0, cfg.window_s / dt) if dt > 0 else 1.0
    shares, thr, wt = [], [], []
    for w in np.unique(wid[mask]):
        sel = mask & (wid == w)
        k = int(sel.sum())
        if k < max(2, cfg.window_fill * per_win):
            continue
        um = u[sel].mean(axis=0)
        shares.append(um / um.mean())
        thr.append(um.mean() / st["hover_u"] - 1.0)
        wt.append(float(t[sel].mean()))
    nw = len(shares)
    if nw * cfg.window_s < cfg.min_steady_s or nw < 3:
        return {"share": None, "steady_s": round(steady_s, 3),
                "reason": f"too little steady flight ({nw * cfg.window_s:.0f} s of windows, need "
                          f"{cfg.min_steady_s:g} s): hover between manoeuvres"}
    S = np.array(shares)
    x = np.array(thr)
    x = x - x.mean()
    # ridge regression on throttle about the flight's mean throttle (prior slope 0)
    slope = (x @ (S - S.mean(axis=0))) / (x @ x + cfg.throttle_ridge * 0.05 ** 2)
    xm = float(np.mean(thr))
    share = S.mean(axis=0) - slope * xm        # at the flight's hover throttle (thr = 0)
    share = share / share.mean()
    resid = S - S.mean(axis=0) - np.outer(x, slope)
    sd = resid.std(axis=0, ddof=1)
    # standard error from batch means (windows are correlated)
    bid = np.floor((np.array(wt) - wt[0]) / cfg.batch_s).astype(int)
    nb = len(np.unique(bid))
    if nb >= 4:
        bm = np.array([resid[bid == b].mean(axis=0) for b in np.unique(bid)])
        se = bm.std(axis=0, ddof=1) / math.sqrt(nb)
    else:
        se = sd * math.sqrt(cfg.batch_s / cfg.window_s / nw)
    se = np.maximum(se, sd / math.sqrt(nw))
    return {"share": share.tolist(), "share_sd": sd.tolist(), "share_se": se.tolist(), "windows": nw,
            "steady_s": round(steady_s, 3), "hover_u": st["hover_u"], "throttle_slope": slope.tolist(),
            "motors": n}


# ---------------------------------------------------------------- signatures
class Signatures:
    """How the shares move when one rotor loses thrust, and the roll/pitch/yaw patterns.

    ``B4`` (4, n): thrust and the three torques per unit command of each rotor;
    ``M`` (n, 4): ArduPilot's mixing span (1, roll, pitch, yaw factors: -y, x, spin).
    A rotor at effectiveness ``f`` re-solves ``B4 diag(eff) M c = B4 1`` (the same
    thrust and trim); the commands ``M c`` give the shares (:meth:`shares_at`)."""

    def __init__(self, vehicle: Vehicle):
        n = vehicle.n_motors
        self.n = n
        x = np.array([m.x_m for m in vehicle.motors])
        y = np.array([m.y_m for m in vehicle.motors])
        s = np.array([1.0 if m.spin == "ccw" else -1.0 for m in vehicle.motors])
        kq = vehicle.torque_coeff / vehicle.thrust_coeff if vehicle.thrust_coeff > 0 else 0.016
        self.B4 = np.vstack([np.ones(n), -y, x, kq * s])
        self.M = np.column_stack([np.ones(n), -y, x, s])
        # share patterns, zero mean, rms 1 per motor (sigma * pattern: sigma per motor)
        pats = []
        for col in (-y, x, s):
            p = col - col.mean()
            r = math.sqrt(float(np.mean(p ** 2)))
            pats.append(p / r if r > 0 else p)
        self.patterns = np.array(pats)            # (3, n): roll, pitch, yaw
        self.P0 = np.eye(n) - np.ones((n, n)) / n
        self.g = np.column_stack([(self.shares_at(i, 1.0 - 1e-3) - 1.0) / 1e-3 for i in range(n)])
        self._grid = np.linspace(0.3, 1.5, 241)
        self._steps = {i: np.array([self.shares_at(i, f) - 1.0 for f in self._grid]) for i in range(n)}

    def shares_at(self, i: int, f: float) -> np.ndarray:
        """The shares of a symmetric hover with rotor ``i`` (0-based) at effectiveness ``f``."""
        eff = np.ones(self.n)
        eff[i] = f
        A = self.B4 @ np.diag(eff) @ self.M
        try:
            c = np.linalg.solve(A, self.B4 @ np.ones(self.n))
        except np.linalg.LinAlgError:
            c = np.linalg.lstsq(A, self.B4 @ np.ones(self.n), rcond=None)[0]
        u = self.M @ c
        return u / u.mean()

    def f_for(self, i: int, a: float, W: np.ndarray) -> float:
        """The effectiveness whose exact step projects on ``g_i`` (metric ``W``) as ``a`` does."""
        g = self.g[:, i]
        den = float(g @ W @ g)
        if den <= 0:
            return 1.0 - a
        proj = self._steps[i] @ W @ g / den          # a(f) on the grid, decreasing in f
        order = np.argsort(proj)
        return float(np.interp(a, proj[order], self._grid[order]))

    def components(self, d: np.ndarray) -> np.ndarray:
        """Roll, pitch, yaw components of a share delta (per-motor units)."""
        return self.patterns @ d / self.n


# ------------------------------------------------------------------ the test
@dataclass
class Pool:
    """Healthy flights a flight is judged against: their shares (K, n) and standard errors."""

    shares: np.ndarray
    se: np.ndarray
    names: list = field(default_factory=list)

    @property
    def k(self) -> int:
        return int(self.shares.shape[0])


def spread_cov(sig: Signatures, pool: Pool, cfg: HealthConfig) -> np.ndarray:
    """Flight-to-flight covariance of the shares (n, n): the structured prior, updated by
    the pool's own scatter about its mean (inverse-Wishart-like shrinkage)."""
    P = sig.patterns
    prior = (cfg.prior_rp_sd ** 2 * (np.outer(P[0], P[0]) + np.outer(P[1], P[1]))
             + cfg.prior_yaw_sd ** 2 * np.outer(P[2], P[2]) + cfg.prior_motor_sd ** 2 * sig.P0)
    k = pool.k
    if k >= 2:
        D = pool.shares - pool.shares.mean(axis=0)
        # the scatter holds each flight's own measurement noise too: take it out
        S = D.T @ D - np.diag(np.sum(pool.se ** 2, axis=0)) * (k - 1) / k
        S = 0.5 * (S + S.T)
        w, V = np.linalg.eigh(S)
        S = (V * np.maximum(w, 0.0)) @ V.T
        return (cfg.prior_flights * prior + S) / (cfg.prior_flights + k - 1)
    return prior


def decide(z: np.ndarray, fs: np.ndarray, yaw_z: np.ndarray, cfg: HealthConfig,
           misfit: np.ndarray | None = None, dof: int = 2) -> tuple[list, int | None, list]:
    """The findings from each motor's z (positive: weak), f, yaw z and misfit.

    Damage makes a rotor weak, so the weak hypotheses are tried first: the motor with the
    largest z is "weak" when z >= ``z_weak``, its f is at most ``1 - min_loss``, the yaw
    combination carries its step (``min_yaw_z``), its step leaves no more of the delta
    unexplained than a healthy flight's scatter (``misfit``: the delta's chi^2 less z^2,
    against chi^2(``dof``) at ``fit_p``, plus ``fit_model_frac`` of z^2 for the model's own
    error) and it explains the delta better than the runner-up weak motor:
    z^2 - z_2^2 >= ``runner_up_chi2`` + ``runner_up_frac`` z^2 (the spread is estimated
    from a few flights, so a large step's tie is broken only by a clear margin).  Only when
    no motor passes as weak is the mirror test ("strong", at ``z_strong``) tried.  A loss
    that two motors explain about as well names neither: both are "unknown" and listed in
    ``ambiguous`` (a near tie of two strong motors names none).  A step that no single motor explains (a yaw
    pair's wander, a moved battery) names none.  Returns ``(finding per motor, candidate
    (1-based) or None, ambiguous)``."""
    from scipy.stats import chi2

    n = len(z)
    finding = ["ok"] * n
    misfit = np.zeros(n) if misfit is None else misfit
    fit_q = float(chi2.ppf(cfg.fit_p, max(dof, 1)))
    for sign, name, zmin in ((1.0, "weak", cfg.z_weak), (-1.0, "strong", cfg.z_strong)):
        zz = sign * z
        order = np.argsort(-zz)
        i = int(order[0])
        big = sign * (1.0 - fs[i]) >= cfg.min_loss and sign * yaw_z[i] >= cfg.min_yaw_z
        fits = misfit[i] <= fit_q + cfg.fit_model_frac * zz[i] ** 2
        if zz[i] < zmin or not big or not fits:
            continue
        second = int(order[1]) if n > 1 else i
        if zz[i] ** 2 - max(zz[second], 0.0) ** 2 < cfg.runner_up_chi2 + cfg.runner_up_frac * zz[i] ** 2:
            if name == "strong":          # a near tie of two strong motors says nothing to inspect
                return finding, None, []
            finding[i] = finding[second] = "unknown"
            return finding, None, sorted([i + 1, second + 1])
        finding[i] = name
        return finding, i + 1, []
    return finding, None, []


def judge(share: np.ndarray, share_se: np.ndarray, pool: Pool, sig: Signatures,
          cfg: HealthConfig, spread: np.ndarray | None = None) -> dict:
    """One flight's shares against a pool of healthy flights: per motor delta, its sd,
    z, thrust f and finding, plus the candidate and its signature.  ``spread``: the
    covariance of a healthy flight's shares about the pool's mean when it is known exactly
    (a benchmark's ceiling: the reference then has no error of its own), else
    :func:`spread_cov` estimates it from the pool."""
    n = sig.n
    share = np.asarray(share, float)
    share_se = np.asarray(share_se, float)
    out = {"reference": None, "delta": None, "delta_sd": None, "z": None, "thrust_f": None,
           "thrust_f_sd": None, "finding": ["unknown"] * n, "candidate": None, "ambiguous": [],
           "signature": None, "reason": None}
    if pool.k == 0:
        out["reason"] = "no reference: calibrate from healthy flights (mavfdi calibrate) or give a history"
        return out
    ref = pool.shares.mean(axis=0)
    if spread is None:
        C_flight = spread_cov(sig, pool, cfg)
        ref_se2 = (C_flight / max(pool.k, 1)) + np.diag(np.mean(pool.se ** 2, axis=0) / max(pool.k, 1))
        C = C_flight + np.diag(share_se ** 2) + ref_se2
    else:
        C = np.asarray(spread, float)
    C = sig.P0 @ C @ sig.P0
    W = np.linalg.pinv(C, rcond=1e-10, hermitian=True)
    d = share - ref
    delta_sd = np.sqrt(np.maximum(np.diag(C), 0.0))
    out.update(reference=ref.tolist(), delta=d.tolist(), delta_sd=delta_sd.tolist())
    z = np.zeros(n)
    a = np.zeros(n)
    a_sd = np.zeros(n)
    fs = np.ones(n)
    f_sd = np.zeros(n)
    for i in range(n):
        g = sig.g[:, i]
        den = float(g @ W @ g)
        if den <= 0:
            continue
        a[i] = float(g @ W @ d) / den
        a_sd[i] = 1.0 / math.sqrt(den)
        z[i] = a[i] / a_sd[i]
        fs[i] = sig.f_for(i, a[i], W)
        f_sd[i] = abs(sig.f_for(i, a[i] + a_sd[i], W) - fs[i])
    # the yaw combination of the delta against its own spread, in the candidate's direction
    py = sig.patterns[2]
    yaw_sd = math.sqrt(max(float(py @ C @ py), 1e-18))
    yaw_z = np.array([float(py @ d) / yaw_sd * np.sign(py @ sig.g[:, i]) for i in range(n)])
    comp = sig.components(d)
    out["z"] = z.tolist()
    out["yaw_z"] = yaw_z.tolist()
    out["thrust_f"] = fs.tolist()
    out["thrust_f_sd"] = f_sd.tolist()
    out["signature"] = {"roll": float(comp[0]), "pitch": float(comp[1]), "yaw": float(comp[2])}
    if pool.k < cfg.min_reference_flights:
        out["reason"] = (f"the reference is {pool.k} healthy flight{'s' if pool.k != 1 else ''}: its "
                         f"flight-to-flight spread is unknown; a finding needs {cfg.min_reference_flights} "
                         "(calibrate from several flights, or build a history)")
        return out
    chi_all = float(d @ W @ d)
    misfit = np.maximum(chi_all - z ** 2, 0.0)
    finding, cand, ambiguous = decide(z, fs, yaw_z, cfg, misfit, dof=n - 2)
    out["finding"] = finding
    out["candidate"] = cand
    out["ambiguous"] = ambiguous
    return out


# --------------------------------------------------------------- references
def calibration_pool(vehicle: Vehicle) -> Pool:
    """The calibration's healthy flights (``motor_share_flights``), or an empty pool."""
    cal = vehicle.calibration or {}
    fl = cal.get("motor_share_flights")
    n = vehicle.n_motors
    if not fl:
        trim = cal.get("motor_trim")      # a calibration made before the shares: its trim, as one flight
        if trim is not None and len(trim) == n:
            return Pool(np.array([trim], float), np.zeros((1, n)), ["calibration trim"])
        return Pool(np.zeros((0, n)), np.zeros((0, n)))
    S = np.array(fl, float)
    se = np.array(cal.get("motor_share_flights_se") or np.zeros_like(S), float)
    names = [f.get("name") for f in cal.get("flight", [])][:len(S)]
    return Pool(S, se, names)


def _r(x, nd=4):
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def motors_section(fs: dict, vehicle: Vehicle, pool: Pool | None = None,
                   cfg: HealthConfig | None = None) -> tuple[list[dict], dict]:
    """The pinned ``motors`` list of an analysis (and a dict of what else the judgement
    said: candidate, z, signature, reason).  ``fs`` is :func:`flight_shares`'s dict."""
    cfg = cfg or HealthConfig()
    n = vehicle.n_motors
    pool = pool if pool is not None else calibration_pool(vehicle)
    if fs.get("share") is None:
        rows = [{"motor": i + 1, "share": None, "share_sd": None, "reference": None, "delta": None,
                 "delta_sd": None, "thrust_f": None, "thrust_f_sd": None, "finding": "unknown"} for i in range(n)]
        return rows, {"reason": fs.get("reason"), "candidate": None, "ambiguous": []}
    sig = Signatures(vehicle)
    j = judge(np.array(fs["share"]), np.array(fs["share_se"]), pool, sig, cfg)
    rows = []
    for i in range(n):
        have = j["reference"] is not None
        rows.append({
            "motor": i + 1, "share": _r(fs["share"][i]), "share_sd": _r(fs["share_sd"][i]),
            "reference": _r(j["reference"][i]) if have else None,
            "delta": _r(j["delta"][i]) if have else None,
            "delta_sd": _r(j["delta_sd"][i]) if have else None,
            "thrust_f": _r(j["thrust_f"][i], 3) if have else None,
            "thrust_f_sd": _r(j["thrust_f_sd"][i], 3) if have else None,
            "finding": j["finding"][i],
        })
    extra = {"candidate": j["candidate"], "ambiguous": j["ambiguous"], "reason": j["reason"],
             "reference_flights": pool.k,
             "z": [_r(v, 2) for v in j["z"]] if j["z"] is not None else None,
             "signature": {k: _r(v) for k, v in j["signature"].items()} if j["signature"] else None}
    return rows, extra


def motor_line(row: dict) -> str:
    """One console line per motor, at most 80 columns."""
    if row["share"] is None:
        return f"  motor {row['motor']}: share unknown"
    s = f"  motor {row['motor']}: share {row['share']:.3f}"
    if row["reference"] is not None:
        s += f" ref {row['reference']:.3f} ({row['delta']:+.3f} +- {row['delta_sd']:.3f})"
        if row["thrust_f"] is not None:
            s += f" f {row['thrust_f']:.2f}"
    return (s + f" {row['finding']}")[:80]


# ------------------------------------------------------------------ history
def _natural(s: str):
    import re
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", s)]


def order_flights(results: list[dict]) -> list[dict]:
    """Flights by time: the log's start time where every flight has one, else by name
    (natural order: flight2 before flight10)."""
    ok = [r for r in results if not r.get("error") and r.get("motor_shares") is not None]
    times = [r.get("log_start_unix") for r in ok]
    if ok and all(t is not None for t in times) and len(set(times)) == len(times):
        return sorted(ok, key=lambda r: (r["log_start_unix"], _natural(r.get("path") or "")))
    return sorted(ok, key=lambda r: _natural(r.get("path") or r.get("source") or ""))


def history(results: list[dict], vehicle: Vehicle, cfg: HealthConfig | None = None) -> dict:
    """Each flight's motor shares against the calibration and the vehicle's own recent
    healthy flights (pinned format: docs/motor-health.md).  ``results`` are analysis
    results (their ``motor_shares``); flights are ordered by :func:`order_flights`."""
    cfg = cfg or HealthConfig()
    n = vehicle.n_motors
    sig = Signatures(vehicle)
    cal = calibration_pool(vehicle)
    flights = order_flights(results)
    recent_s: list[np.ndarray] = []
    recent_se: list[np.ndarray] = []
    recent_names: list[str] = []
    out_flights = []
    skipped = []
    for r in flights:
        ms = r["motor_shares"]
        if ms.get("share") is None or len(ms["share"]) != n:
            skipped.append({"source": r.get("source"), "path": r.get("path"),
                            "reason": ms.get("reason") or f"{len(ms.get('share') or [])} motors, the vehicle {n}"})
            continue
        rs = recent_s[-cfg.recent_flights:]
        rse = recent_se[-cfg.recent_flights:]
        pool = Pool(np.vstack([cal.shares] + ([np.array(rs)] if rs else [])),
                    np.vstack([cal.se] + ([np.array(rse)] if rse else [])),
                    cal.names + recent_names[-cfg.recent_flights:])
        share = np.array(ms["share"])
        se = np.array(ms["share_se"])
        j = judge(share, se, pool, sig, cfg)
        flagged = j["candidate"]
        motors = []
        for i in range(n):
            have = j["reference"] is not None
            motors.append({"motor": i + 1, "share": _r(share[i]), "share_se": _r(se[i]),
                           "reference": _r(j["reference"][i]) if have else None,
                           "delta": _r(j["delta"][i]) if have else None,
                           "delta_sd": _r(j["delta_sd"][i]) if have else None,
                           "z": _r(j["z"][i], 2) if j["z"] else None,
                           "thrust_f": _r(j["thrust_f"][i], 3) if j["thrust_f"] else None,
                           "finding": j["finding"][i]})
        out_flights.append({
            "source": r.get("source"), "path": r.get("path"), "log_start_unix": r.get("log_start_unix"),
            "reference_flights": pool.k, "flagged_motor": flagged,
            "finding": (None if flagged is None else j["finding"][flagged - 1]),
            "ambiguous": j["ambiguous"],
            "reason": j["reason"],
            "signature": {k: _r(v) for k, v in j["signature"].items()} if j["signature"] else None,
            "motors": motors})
        if flagged is None and not j["ambiguous"]:   # a flagged flight stays out of the healthy pool
            recent_s.append(share)
            recent_se.append(se)
            recent_names.append(r.get("source") or "")
    band = None
    if recent_s or cal.k:
        allp = Pool(np.vstack([cal.shares] + ([np.array(recent_s)] if recent_s else [])),
                    np.vstack([cal.se] + ([np.array(recent_se)] if recent_se else [])))
        C = spread_cov(sig, allp, cfg)
        band = {"share": [_r(x) for x in allp.shares.mean(axis=0)],
                "sd": [_r(math.sqrt(max(C[i, i], 0.0))) for i in range(n)], "flights": allp.k}
    return {"version": HISTORY_VERSION, "vehicle": vehicle.name, "frame": vehicle.frame, "motors": n,
            "calibration_flights": cal.k, "config": {"z_weak": cfg.z_weak, "z_strong": cfg.z_strong,
                                                     "min_loss": cfg.min_loss, "min_yaw_z": cfg.min_yaw_z,
                                                     "runner_up_chi2": cfg.runner_up_chi2,
                                                     "runner_up_frac": cfg.runner_up_frac, "fit_p": cfg.fit_p,
                                                     "fit_model_frac": cfg.fit_model_frac,
                                                     "prior_flights": cfg.prior_flights,
                                                     "min_reference_flights": cfg.min_reference_flights,
                                                     "recent_flights": cfg.recent_flights},
            "healthy_band": band, "flights": out_flights, "skipped": skipped}


def plot_history(hist: dict, path, force: bool = False) -> Path:
    """One line per motor over the flights, the healthy band (mean +- 2 sigma of the pool
    of healthy flights) per motor, flagged flights marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .outputs import atomic_path, check_writable

    p = Path(path)
    check_writable(p, force)
    fl = hist["flights"]
    n = hist["motors"]
    x = np.arange(1, len(fl) + 1)
    fig, ax = plt.subplots(figsize=(10, 5.2), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    band = hist.get("healthy_band")
    for i in range(n):
        c = colors[i % len(colors)]
        y = np.array([f["motors"][i]["share"] for f in fl], float)
        if band is not None and band["sd"][i] is not None:
            m, s = band["share"][i], band["sd"][i]
            ax.axhspan(m - 2 * s, m + 2 * s, color=c, alpha=0.07, lw=0)
            ax.axhline(m, color=c, lw=0.6, ls=":", alpha=0.8)
        ax.plot(x, y, "-o", color=c, ms=3.5, lw=1.3, label=f"motor {i + 1}")
        for k, f in enumerate(fl):
            if f["flagged_motor"] == i + 1:
                mk = "v" if f["finding"] == "strong" else "^"
                ax.plot(x[k], y[k], mk, color=c, ms=11, mec="k", mew=1.2, zorder=5)
                ax.annotate(f"{i + 1} {f['finding']}", (x[k], y[k]), textcoords="offset points",
                            xytext=(0, 9 if mk == "^" else -16), ha="center", fontsize=8)
    nflag = sum(1 for f in fl if f["flagged_motor"] is not None)
    ax.set_xlabel("flight (in time order)")
    ax.set_ylabel("share of the total command, u_i / mean u")
    ax.set_title(f"{hist['vehicle']} ({hist['frame']}): motor shares over {len(fl)} flights, "
                 f"{nflag} flagged (triangles); bands: healthy mean +- 2 sd", fontsize=10)
    ax.grid(alpha=0.3)
    ax.margins(y=0.12)
    ax.plot([], [], "^", color="0.6", mec="k", ms=9, label="flagged weak")
    ax.legend(loc="upper left", fontsize=8, ncol=min(n + 1, 9))
    if len(fl) <= 40:
        ax.set_xticks(x)
    fig.tight_layout()
    with atomic_path(p, force) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return p


def history_lines(hist: dict) -> list[str]:
    """A few console lines: each flagged flight, and the count."""
    lines = []
    for f in hist["flights"]:
        if f["flagged_motor"] is not None:
            m = f["motors"][f["flagged_motor"] - 1]
            lines.append(f"  {f['source']}: motor {f['flagged_motor']} {f['finding']}: share {m['share']:.3f} "
                         f"against {m['reference']:.3f} (z {m['z']:.1f}, f {m['thrust_f']:.2f})")
        elif f.get("ambiguous"):
            lines.append(f"  {f['source']}: motor {' or '.join(map(str, f['ambiguous']))} weak: a step that "
                         "either explains (inspect both)")
    few = [f for f in hist["flights"] if f["reason"]]
    n_amb = sum(1 for f in hist["flights"] if f.get("ambiguous"))
    head = (f"history: {len(hist['flights'])} flights, {sum(1 for f in hist['flights'] if f['flagged_motor'])} "
            f"flagged" + (f", {n_amb} ambiguous between two motors" if n_amb else "") + (f", {len(few)} without a finding (too few healthy flights before them)" if few else ""))
    return [head] + lines


# ---------------------------------------------------------------- table
def table_columns(results: list[dict]) -> list[str]:
    """Per-motor columns of the batch table: share_mI, delta_mI, finding_mI for the most
    motors any result has."""
    n = max([len(r.get("motors") or []) for r in results] or [0])
    return [f"{k}_m{i + 1}" for i in range(n) for k in ("share", "delta", "finding")]


def table_values(res: dict) -> dict:
    out = {}
    for m in res.get("motors") or []:
        i = m["motor"]
        out[f"share_m{i}"] = m["share"]
        out[f"delta_m{i}"] = m["delta"]
        out[f"finding_m{i}"] = m["finding"]
    return out


__all__ = ["FINDINGS", "HealthConfig", "Pool", "Signatures", "calibration_pool", "decide", "flight_shares", "history",
           "judge", "motor_commands", "motor_line", "motors_section", "order_flights", "plot_history",
           "spread_cov", "steady_mask", "table_columns", "table_values"]
