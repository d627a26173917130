"""An ArduPilot-like multicopter attitude controller and motor mixer.

The cascade follows ArduCopter's Stabilize/AltHold path:

* angle P (``ATC_ANG_RLL_P`` ...): quaternion attitude error -> body-rate target;
* rate PID (``ATC_RAT_RLL_P/I/D`` ...) on the filtered gyro, output in
  ArduPilot's normalised units (a roll input of 1 drives the motors' thrust
  fractions by +/- their roll factor, at most 0.5);
* an altitude-hold loop (position P -> climb-rate PI) that sets the collective
  thrust, with a tilt compensation ``1 / cos(tilt)``;
* ``AP_MotorsMatrix::output_armed_stabilizing``: yaw is limited to the room the
  motors have left after roll and pitch (but at least ``MOT_YAW_HEADROOM``),
  roll/pitch/yaw are scaled down together when they need more than the full
  thrust range, and the collective is moved to make room (attitude before
  throttle). So a partly failed rotor is compensated, and a dead one is
  honestly uncontrollable in yaw.

Thrust fractions are converted to PWM with the *vehicle file's* ESC map (the
autopilot's MOT_* parameters), as ArduPilot does.  The functions here are
compiled with numba when it is installed; they also run as plain Python.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np

try:  # numba is optional: the plain-Python path is the same code, only slower.
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


@dataclass(frozen=True)
class ControllerGains:
    """Controller tuning. Rate gains are in ArduPilot's normalised output units.

    Defaults: ArduPilot's roll/pitch rate PID defaults (0.135, 0.135, 0.0036)
    and angle P 4.5.  Yaw rate gains are higher than ArduPilot's 0.18 because a
    450 quad's yaw authority per unit of mixer input is small (kQ/kT ~ 17 mm);
    with 0.18 the yaw loop of this plant is sluggish.
    """

    ang_p_rp: float = 4.5          # 1/s, ATC_ANG_RLL_P / ATC_ANG_PIT_P
    ang_p_yaw: float = 3.0         # 1/s, ATC_ANG_YAW_P (ArduPilot 4.5)
    rate_p_rp: float = 0.135       # per rad/s, ATC_RAT_RLL_P
    rate_i_rp: float = 0.135       # per rad, ATC_RAT_RLL_I
    rate_d_rp: float = 0.0036      # per rad/s^2, ATC_RAT_RLL_D
    rate_imax_rp: float = 0.5      # ATC_RAT_RLL_IMAX
    rate_p_yaw: float = 0.6        # per rad/s (ArduPilot 0.18)
    rate_i_yaw: float = 0.06       # per rad (ArduPilot 0.018)
    rate_imax_yaw: float = 0.5     # ATC_RAT_YAW_IMAX
    rate_max_rp: float = 3.5       # rad/s, largest roll/pitch rate target
    rate_max_yaw: float = 2.0      # rad/s, largest yaw rate target
    gyro_filt_hz: float = 40.0     # INS_GYRO_FILTER-like first-order low-pass
    dterm_filt_hz: float = 20.0    # ATC_RAT_RLL_FLTD
    pos_z_p: float = 1.0           # 1/s, PSC_POSZ_P
    vel_z_p: float = 5.0           # 1/s, PSC_VELZ_P (m/s^2 per m/s)
    vel_z_i: float = 2.0           # 1/s^2
    vel_z_max: float = 2.5         # m/s
    yaw_headroom: float = 0.2      # MOT_YAW_HEADROOM / 1000

    def as_array(self) -> np.ndarray:
        """The gains as a float array in field order (for the compiled kernel)."""
        return np.array(astuple(self), dtype=np.float64)


# Indices into ControllerGains.as_array(), for the kernel.
G_ANG_P_RP, G_ANG_P_YAW, G_RATE_P_RP, G_RATE_I_RP, G_RATE_D_RP, G_IMAX_RP = range(6)
G_RATE_P_YAW, G_RATE_I_YAW, G_IMAX_YAW, G_RMAX_RP, G_RMAX_YAW = range(6, 11)
G_GYRO_HZ, G_DTERM_HZ, G_POSZ_P, G_VELZ_P, G_VELZ_I, G_VELZ_MAX, G_YAW_HEADROOM = range(11, 18)


def mixer_factors(vehicle) -> np.ndarray:
    """ArduPilot's normalised roll/pitch/yaw factors, shape (3, n), each row max |.| = 0.5.

    Roll factor is proportional to -y_i, pitch to +x_i (FRD, so that a positive
    input makes a positive FRD torque), yaw +1 for a CCW rotor and -1 for CW.
    """
    n = vehicle.n_motors
    f = np.zeros((3, n))
    for i, m in enumerate(vehicle.motors):
        f[0, i] = -m.y_m
        f[1, i] = m.x_m
        f[2, i] = 1.0 if m.spin == "ccw" else -1.0
    for r in range(3):
        mx = np.max(np.abs(f[r]))
        if mx > 0:
            f[r] *= 0.5 / mx
    return f


@njit(cache=True)
def mix(thr, roll, pitch, yaw, fac, yaw_headroom, out):
    """``output_armed_stabilizing``: inputs -> per-motor thrust fractions ``out`` (n,) in [0, 1].

    Returns a limit code: bit 0 roll/pitch scaled, bit 1 yaw limited, bit 2 throttle moved.
    """
    n = out.shape[0]
    limit = 0
    thr_avg_max = max(thr, 0.5)
    best = min(0.5, thr_avg_max)
    # room for yaw after roll and pitch, at the best throttle for attitude
    yaw_allowed = 1.0
    for i in range(n):
        rp = roll * fac[0, i] + pitch * fac[1, i]
        yf = fac[2, i]
        if yf == 0.0:
            continue
        tb = best + rp
        if yf * yaw > 0.0:
            room = 1.0 - tb
        else:
            room = tb
        a = max(room, 0.0) / abs(yf)
        if a < yaw_allowed:
            yaw_allowed = a
    yaw_allowed = max(yaw_allowed, yaw_headroom)
    if yaw > yaw_allowed:
        yaw = yaw_allowed
        limit |= 2
    elif yaw < -yaw_allowed:
        yaw = -yaw_allowed
        limit |= 2
    lo = 1e9
    hi = -1e9
    for i in range(n):
        v = roll * fac[0, i] + pitch * fac[1, i] + yaw * fac[2, i]
        out[i] = v
        if v < lo:
            lo = v
        if v > hi:
            hi = v
    scale = 1.0
    if hi - lo > 1.0:
        scale = 1.0 / (hi - lo)
    if thr_avg_max + lo < 0.0:
        scale = min(scale, -thr_avg_max / lo)
    adj = thr - best
    if scale < 1.0:
        adj = 0.0
        limit |= 1
    else:
        if adj < -(best + lo):
            adj = -(best + lo)
            limit |= 4
        elif adj > 1.0 - (best + hi):
            adj = 1.0 - (best + hi)
            limit |= 4
    for i in range(n):
        v = best + adj + scale * out[i]
        out[i] = min(max(v, 0.0), 1.0)
    return limit


@njit(cache=True)
def mix_saturating(thr, roll, pitch, yaw, fac, out):
    """A plain mixer that saturates: each motor ``thr + roll r_i + pitch p_i + yaw y_i``
    clipped to [0, 1], no yaw headroom, no scaling, no throttle moved (what a simple
    controller does; after a total loss it drives rotors to their limits).  Returns
    the limit code of :func:`mix` (bit 0 when any motor clipped, so that the rate
    integrators stop winding up, as they would with any anti-windup)."""
    n = out.shape[0]
    limit = 0
    for i in range(n):
        v = thr + roll * fac[0, i] + pitch * fac[1, i] + yaw * fac[2, i]
        if v < 0.0 or v > 1.0:
            limit = 1 | 2
        out[i] = min(max(v, 0.0), 1.0)
    return limit


@njit(cache=True)
def thrust_to_pwm(t, pwm_min, pwm_max, spin_min, spin_max, expo):
    """ArduPilot ``thrust_to_actuator`` then PWM, scalar (same as ``EscMap.thrust_fraction_to_pwm``)."""
    t = min(max(t, 0.0), 1.0)
    if expo <= 0.0:
        act = t
    else:
        act = ((expo - 1.0) + np.sqrt((1.0 - expo) ** 2 + 4.0 * expo * t)) / (2.0 * expo)
    a = spin_min + (spin_max - spin_min) * act
    return pwm_min + (pwm_max - pwm_min) * a


@njit(cache=True)
def thrust_to_pwm_batt(t, lift_max, v, pwm_min, pwm_max, spin_min, spin_max, expo):
    """ArduPilot's ``apply_thrust_curve_and_volt_scaling`` then PWM: the mixer's thrust
    ``t`` (already divided by ``lift_max``) times ``lift_max`` through the inverse
    thrust curve, the actuator divided by the voltage ratio ``v``, clipped to [0, 1]."""
    t = min(max(t * lift_max, 0.0), 1.0)
    if expo <= 0.0:
        act = t
    else:
        act = ((expo - 1.0) + np.sqrt((1.0 - expo) ** 2 + 4.0 * expo * t)) / (2.0 * expo)
    act = min(max(act / v, 0.0), 1.0)
    a = spin_min + (spin_max - spin_min) * act
    return pwm_min + (pwm_max - pwm_min) * a


@njit(cache=True)
def pwm_to_thrust_batt(pwm, v, pwm_min, pwm_max, spin_min, spin_max, expo):
    """The motor at battery voltage ratio ``v`` (V / the voltage of full thrust): the
    actuator ``r`` gives the thrust of ``r v`` at full voltage (``EscMap``'s model)."""
    a = (pwm - pwm_min) / (pwm_max - pwm_min)
    r = min(max((a - spin_min) / (spin_max - spin_min), 0.0), 1.0) * v
    return (1.0 - expo) * r + expo * r * r


@njit(cache=True)
def pwm_to_thrust(pwm, pwm_min, pwm_max, spin_min, spin_max, expo):
    """The ESC's inverse map, scalar (same as ``EscMap.pwm_to_thrust_fraction``)."""
    a = (pwm - pwm_min) / (pwm_max - pwm_min)
    r = min(max((a - spin_min) / (spin_max - spin_min), 0.0), 1.0)
    return (1.0 - expo) * r + expo * r * r
