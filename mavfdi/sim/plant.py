"""The simulated quadrotor: rigid body, motors, faults, disturbances, imperfections.

This is the truth source of every test and benchmark, so it is a library first:
:class:`Plant` steps a flight (in one call or in many, with the same result),
:func:`simulate_flight` returns telemetry arrays without any MAVLink.

Model (FRD body frame, NED world, docs/paper.md, section 1)::

    J w' = -w x (J w) + B_true (F u) + dM                            eq (5)
    u'   = (u_cmd - u) / tau_true                   first-order motor lag
    u_cmd = omega_max_true^2 * esc_true(pwm) * (1 - sag * t / T)     battery sag
    q'   = q (x) [0, w] / 2                          full attitude, quaternion
    vz'  = g - (kT_true * sum(F u) / m) * R_zz                        altitude

``F = diag(f_i)`` multiplies both the thrust and the drag torque of a faulted
rotor (like ArduPilot SITL's ``SIM_ENGINE_MUL``).  ``B_true`` comes from the
geometry with a CG offset (which gives a constant trim torque) and, with
``mismatch``, from true thrust/torque coefficients that differ from the file.
``dM`` is band-limited noise, clipped so that ``|dM_i| <= disturbance_nm``.

Output faults (``fault_kind``) act on the command instead of the thrust: the
PWM of one output, which is what the ESC gets *and* what SERVO_OUTPUT_RAW
reports, is no longer the mixer's.

* ``"output_removed"``: as ArduPilot does when ``SERVOn_FUNCTION`` is set from
  a motor function (33+k) to another (1, RC passthrough) in flight: the output
  goes to ``removal_mid_us`` (1500 us) for ``removal_hold_s``, then to
  ``MOT_PWM_MIN`` (1000 us); the motor stops and the vehicle loses control.
* ``"output_stuck"``: the output holds ``stuck_us`` (e.g. 1000 or 2000 us), or,
  with ``stuck_us`` None, the value it had at onset (a frozen output).

Rotor faults (``fault_kind``) act on the motor and propeller, the command unchanged:

* ``"prop"``: a damaged propeller keeps ``fault_f`` = p of its thrust *and* of its
  drag torque at a given speed (kT' = p kT, kQ' = p kQ), so it unloads its motor,
  which then spins faster for the same command.  Motor model: a DC (brushless)
  motor's torque balance, Kt (V d - Ke Omega) / R = kQ Omega^2 (d the ESC's duty
  for the command, V d - Ke Omega the winding's and ESC's I R drop, friction
  neglected).  With Omega_c the healthy propeller's steady speed for the command
  (Omega_c^2 = the ESC map's Omega^2), V d = Ke Omega_c + (R / Kt) kQ Omega_c^2,
  and the damaged one's speed solves p rho Omega^2 + Omega = Omega_c + rho Omega_c^2
  with rho = R kQ / (Kt Ke).  rho is set by the back-EMF share of the drive at
  hover, eta = Ke Omega_h / (V d) = :data:`MOTOR_EMF_SHARE` (0.9: a 450-class 920 Kv
  motor on 3S hovering at ~5000 rpm, ~5.4 V of back-EMF against ~0.6 V of I R drop
  at ~4 A through ~0.15 ohm of winding, ESC and wiring), rho = (1 - eta) / (eta
  Omega_h).  Then a propeller lost outright (p -> 0) spins 1 / eta = 11 % fast at
  hover, p = 0.5 5 % fast, p = 0.8 2 % fast (and delivers p (Omega / Omega_c)^2 of
  its healthy thrust: 0.55 and 0.83).
* ``"stall"``: a stalled or desynchronised ESC: the motor's speed (and so thrust and
  drag) decays to zero with the motor lag while the command goes on.

The plain ``"thrust"`` fault multiplies thrust and drag torque at an unchanged speed
(ArduPilot SITL's SIM_ENGINE_MUL): it is an effectiveness loss, not a motor model.
Each rotor's true speed is ``sqrt(u)`` (rad/s), what ESC telemetry reports
(:meth:`Plant.rotor_rpm`).

The controller does not know (it keeps mixing for all motors), as on a real
autopilot.  ``mixer="saturating"`` replaces ArduPilot's mixer (yaw headroom,
roll/pitch scaled to fit, attitude before throttle) by a plain sum clipped per
motor to [0, 1], with no yaw limit: after a total loss it drives motors to
their limits the way a simple controller does.

The PWM that the controller (:mod:`mavfdi.sim.controller`) writes is rounded to
integer microseconds, as on a real autopilot, and that is what the ESC sees.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.signal import butter, lfilter, lfilter_zi

from ..vehicle import Vehicle, effectiveness_matrix
from .controller import (
    G_ANG_P_RP, G_ANG_P_YAW, G_DTERM_HZ, G_GYRO_HZ, G_IMAX_RP, G_IMAX_YAW, G_POSZ_P,
    G_RATE_D_RP, G_RATE_I_RP, G_RATE_I_YAW, G_RATE_P_RP, G_RATE_P_YAW, G_RMAX_RP,
    G_RMAX_YAW, G_VELZ_I, G_VELZ_MAX, G_VELZ_P, G_YAW_HEADROOM, ControllerGains,
    mix, mix_saturating, mixer_factors, njit, pwm_to_thrust, pwm_to_thrust_batt, thrust_to_pwm,
    thrust_to_pwm_batt,
)
from .manoeuvres import Manoeuvre

GRAVITY = 9.80665
N_SERVO = 16
#: ``SimConfig.fault_kind`` values; the output kinds' codes in the kernel are 1 and 2.
FAULT_KINDS = ("thrust", "output_removed", "output_stuck", "prop", "stall")
#: The rotor fault kinds (motor and propeller; the kernel's codes 1 and 2).
ROTOR_FAULT_KINDS = ("prop", "stall")
#: Back-EMF share of the motor's drive voltage at hover (see the module docstring).
MOTOR_EMF_SHARE = 0.9
#: rad/s -> rpm
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
#: ``SimConfig.mixer`` values (0, 1 in the kernel).
MIXERS = ("ardupilot", "saturating")


@dataclass(frozen=True)
class SimConfig:
    """Everything about a simulated flight except the vehicle. SI units.

    Defaults are a realistic healthy flight of a 450-class quad in light wind.
    """

    fault_rotor: int | None = None     # 1-based motor number, None = healthy
    fault_f: float = 1.0               # remaining thrust fraction of that rotor (0 = total loss)
    fault_onset_s: float = 0.0         # s of simulated time
    fault_ramp_s: float = 0.0          # s; > 0 ramps from 1 to f over this time
    fault_kind: str = "thrust"         # thrust | output_removed | output_stuck | prop | stall (module docstring)
    stuck_us: float | None = None      # output_stuck: the PWM it holds (None: its value at onset)
    removal_hold_s: float = 0.2        # output_removed: time at removal_mid_us before MOT_PWM_MIN
    removal_mid_us: float = 1500.0     # output_removed: the PWM right after the reassignment
    mixer: str = "ardupilot"           # ardupilot | saturating
    gyro_noise_rad_s: float = 0.005    # white noise std on each reported gyro sample
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance_nm: float = 0.05       # bound on each axis of dM (band-limited gusts)
    disturbance_hz: float = 2.0        # gust bandwidth
    cg_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # FRD, CG minus geometric centre
    battery_sag: float = 0.0           # common thrust loss reached at battery_duration_s (0.1 = 10 %)
    battery_duration_s: float = 600.0  # s over which battery_sag builds up linearly
    #: A battery whose voltage sags linearly from battery_v_start to battery_v_end (V)
    #: over battery_duration_s (0 = no battery model): the motors lose speed with it
    #: (EscMap's model, full thrust at the vehicle's MOT_BAT_VOLT_MAX, or at
    #: battery_v_start without one) and, with MOT_BAT_VOLT_MAX/MIN set on the
    #: vehicle, the mixer compensates as ArduPilot does; the emitter reports it.
    battery_v_start: float = 0.0
    battery_v_end: float = 0.0
    mismatch: bool = False             # true kT/kQ/expo/lag differ from the vehicle file
    manoeuvre: str = "hover"           # hover | moderate | aggressive
    seed: int = 0
    initial_rates_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dt_s: float = 0.001                # internal step (1 kHz)
    gains: ControllerGains = field(default_factory=ControllerGains)
    # ---- real-vehicle variability (all 0: a fixed trim; VARIABILITY_PRESETS["real-like"] sizes them
    # to real ArduCopter quads).  Each rotor's efficiency (thrust and drag) is
    # 1 + offset + drift(t); the trim torque drifts too, and moves with airspeed.
    rotor_offset_sd: float = 0.0       # per-flight per-rotor efficiency offset, std (clipped at 2.5 std)
    rotor_drift_sd: float = 0.0        # slow per-rotor efficiency drift (Ornstein-Uhlenbeck), stationary std
    rotor_drift_tau_s: float = 20.0    # its correlation time, s
    #: slow roll/pitch trim-torque drift (CG, battery, frame flex), std as a fraction of one
    #: rotor's hover thrust times its arm; and yaw, as a fraction of one rotor's hover drag torque
    trim_drift_frac: float = 0.0
    yaw_trim_drift_frac: float = 0.0
    trim_drift_tau_s: float = 15.0     # their correlation time, s
    #: roll/pitch trim torque per m/s of horizontal speed (the body's own aerodynamics), as a
    #: fraction of one rotor's hover thrust times its arm
    airspeed_trim_frac: float = 0.0
    #: draw the per-rotor efficiency offsets from this seed instead of the flight's: one
    #: vehicle's own rotors over many flights (None: each flight draws its own)
    vehicle_seed: int | None = None

    def validate(self, n_motors: int) -> None:
        """Raise ValueError with one line if a value is out of range."""
        if self.fault_rotor is not None and not 1 <= self.fault_rotor <= n_motors:
            raise ValueError(f"fault rotor must be 1..{n_motors}, got {self.fault_rotor}")
        if not 0.0 <= self.fault_f <= 1.0:
            raise ValueError(f"fault fraction must be in [0, 1], got {self.fault_f}")
        if self.fault_onset_s < 0 or self.fault_ramp_s < 0:
            raise ValueError("fault onset and ramp must be >= 0")
        if self.fault_kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {', '.join(FAULT_KINDS)}, got {self.fault_kind!r}")
        if self.mixer not in MIXERS:
            raise ValueError(f"mixer must be one of {', '.join(MIXERS)}, got {self.mixer!r}")
        if self.removal_hold_s < 0 or not 0.0 <= self.removal_mid_us < 2500.0:
            raise ValueError("removal hold must be >= 0 and the removal PWM in [0, 2500) us")
        if self.stuck_us is not None and not 0.0 <= self.stuck_us < 2500.0:
            raise ValueError(f"stuck PWM must be in [0, 2500) us, got {self.stuck_us}")
        if self.gyro_noise_rad_s < 0 or self.disturbance_nm < 0:
            raise ValueError("noise and disturbance must be >= 0")
        if not 0.0 <= self.battery_sag < 1.0:
            raise ValueError(f"battery sag must be in [0, 1), got {self.battery_sag}")
        if self.battery_v_start < 0 or self.battery_v_end < 0 or (self.battery_v_start > 0) != (self.battery_v_end > 0):
            raise ValueError("battery start and end voltages must both be > 0 (or both 0: no battery model)")
        if not 0.0 < self.dt_s <= 0.002:
            raise ValueError(f"internal step must be in (0, 0.002] s (>= 500 Hz), got {self.dt_s}")
        if min(self.rotor_offset_sd, self.rotor_drift_sd, self.trim_drift_frac, self.yaw_trim_drift_frac,
               self.airspeed_trim_frac) < 0 or self.rotor_offset_sd > 0.2 or self.rotor_drift_sd > 0.2:
            raise ValueError("variability sizes must be >= 0 (rotor offset and drift std at most 0.2)")
        if self.rotor_drift_tau_s <= 0 or self.trim_drift_tau_s <= 0:
            raise ValueError("drift correlation times must be > 0 s")
        Manoeuvre(self.manoeuvre)  # raises on an unknown name

    @property
    def varies(self) -> bool:
        """Whether any real-vehicle variability is on."""
        return any(v > 0 for v in (self.rotor_offset_sd, self.rotor_drift_sd, self.trim_drift_frac,
                                   self.yaw_trim_drift_frac, self.airspeed_trim_frac))


#: Real-vehicle variability presets (:class:`SimConfig` fields).  "real-like" is sized to
#: healthy flights of a real ArduCopter 4.x quad: each motor's share of the total command
#: has a std of 0.016-0.043 within 2 s windows of hover, wanders by several hundredths over
#: tens of seconds (8 s window means 1.016 -> 1.089 -> 1.027), its flight mean differs
#: between flights by up to ~0.07, and the yaw-paired motors wander about twice as much as
#: the others (tests/test_sim_variability.py checks the preset against these figures).
VARIABILITY_PRESETS: dict[str, dict[str, float]] = {
    "none": {"rotor_offset_sd": 0.0, "rotor_drift_sd": 0.0, "trim_drift_frac": 0.0,
             "yaw_trim_drift_frac": 0.0, "airspeed_trim_frac": 0.0},
    "real-like": {"rotor_offset_sd": 0.06, "rotor_drift_sd": 0.012, "rotor_drift_tau_s": 20.0,
                  "trim_drift_frac": 0.03, "yaw_trim_drift_frac": 0.10, "trim_drift_tau_s": 15.0,
                  "airspeed_trim_frac": 0.004},
}


#: The :class:`SimConfig` fields of the variability.
VARIABILITY_FIELDS = ("rotor_offset_sd", "rotor_drift_sd", "rotor_drift_tau_s", "trim_drift_frac",
                      "yaw_trim_drift_frac", "trim_drift_tau_s", "airspeed_trim_frac")


def with_variability(cfg: SimConfig, name: str) -> SimConfig:
    """``cfg`` with the variability preset ``name`` (``VARIABILITY_PRESETS``)."""
    if name not in VARIABILITY_PRESETS:
        raise ValueError(f"variability must be one of {', '.join(VARIABILITY_PRESETS)}, got {name!r}")
    return replace(cfg, **VARIABILITY_PRESETS[name])


@dataclass(frozen=True)
class TrueParams:
    """What the plant really is (differs from the vehicle file only with ``mismatch``)."""

    thrust_coeff: float
    torque_coeff: float
    thrust_expo: float
    time_constant_s: float
    omega_max_rad_s: float
    cg_offset_m: tuple[float, float, float]

    def as_dict(self) -> dict:
        d = asdict(self)
        d["cg_offset_m"] = list(self.cg_offset_m)
        return d


def true_params(vehicle: Vehicle, cfg: SimConfig) -> TrueParams:
    """The plant's true coefficients: the file's, or seeded mismatched ones.

    Mismatch ranges: kT +/- 8 %, kQ +/- 15 %, expo +/- 0.1, lag x 0.7..1.5.
    """
    kT, kQ, e, tau = vehicle.thrust_coeff, vehicle.torque_coeff, vehicle.esc.thrust_expo, vehicle.time_constant_s
    if cfg.mismatch:
        rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 3]))
        kT *= 1.0 + rng.uniform(-0.08, 0.08)
        kQ *= 1.0 + rng.uniform(-0.15, 0.15)
        e = float(np.clip(e + rng.uniform(-0.1, 0.1), 0.0, 1.0))
        tau = (tau if tau > 0 else 0.02) * rng.uniform(0.7, 1.5)
    return TrueParams(float(kT), float(kQ), float(e), float(tau), vehicle.omega_max_rad_s,
                      tuple(float(c) for c in cfg.cg_offset_m))


def true_vehicle(vehicle: Vehicle, cfg: SimConfig) -> Vehicle:
    """The vehicle file that describes what the plant of ``cfg`` really flies: the file's,
    with the true kT, kQ, thrust expo and motor lag of :func:`true_params` (with
    ``mismatch``; without it, the same coefficients).  The motors stay where the file
    has them: a CG offset is trim, which the detector learns in flight, not a coefficient.

    For measuring how much of an error is the vehicle file's (the benchmark
    ``benchmarks/model_error.py``): the detector given this file meets the model it
    is sized against everywhere but the CG and the battery sag."""
    tp = true_params(vehicle, cfg)
    return replace(vehicle.with_esc(thrust_expo=tp.thrust_expo), thrust_coeff=tp.thrust_coeff,
                   torque_coeff=tp.torque_coeff, time_constant_s=tp.time_constant_s)


# Controller state layout (kernel's ``cs`` array).
_CS_GF, _CS_GPREV, _CS_DF, _CS_I = 0, 3, 6, 9
_CS_YAWSP, _CS_IVZ, _CS_LIMIT, _CS_INIT = 12, 13, 14, 15
_CS_LEN = 16


@njit(cache=True)
def _kernel(n, t0, dt, q, w, u, xz, cs, gains, fac, Bt, J, kT_true, mass, hover_norm,
            esc_file, esc_true, om2max_true, a_motor, fault, sag, bias,
            sp, dist, noise, out_w, out_q, out_u, out_pwm, out_z, ofault, mixer, batt, eff, hv, rfault):
    """Advance ``n`` internal steps in place; write per-step outputs.

    rfault (4,): rotor fault rotor (0-based, -1 none), kind (1 prop, 2 stall), onset s,
    and for a prop its p and the motor model's rho (s/rad; see the module docstring).

    eff (n, nm): each rotor's efficiency (thrust and drag multiplier, 1 = the model's);
    hv (3,): horizontal velocity north, east (m/s, state) and the roll/pitch trim torque
    per m/s of horizontal speed (N m s/m; 0 = none).

    ofault (7,): output fault rotor (0-based, -1 none), kind (1 removed, 2 stuck),
    onset s, removal hold s, removal PWM us, stuck PWM us (NaN: hold the value at
    onset), the held value (written here at onset); mixer 0 ArduPilot, 1 saturating.

    q (4,) body->NED quaternion [w, x, y, z]; w (3,) rad/s FRD; u (nm,) Omega^2;
    xz (2,) z down (m), vz down (m/s); sp (n, 4) roll, pitch, yaw-rate, z targets;
    dist (n, 3) N m; noise (n, 3) rad/s (controller's gyro noise).

    batt (7,): on (0/1: no battery model), V start, V end, duration s, V of full
    thrust, ArduPilot's compensation MOT_BAT_VOLT_MAX (0 = off), its lower clamp
    max(MOT_BAT_VOLT_MIN, 0.6 MOT_BAT_VOLT_MAX).
    """
    nm = u.shape[0]
    g = 9.80665
    rot_damp = 4e-4   # N m s^2
    lin_drag = g / 225.0  # 1/m
    a_g = 1.0 - math.exp(-2.0 * math.pi * gains[G_GYRO_HZ] * dt)
    a_d = 1.0 - math.exp(-2.0 * math.pi * gains[G_DTERM_HZ] * dt)
    thr_out = np.zeros(nm)
    ue = np.zeros(nm)
    rate_sp = np.zeros(3)
    outs = np.zeros(3)
    for k in range(n):
        t = t0 + k * dt
        # ---------------- controller: gyro filter and D-term state
        for i in range(3):
            meas = w[i] + bias[i] + noise[k, i]
            if cs[_CS_INIT] == 0.0:
                cs[_CS_GF + i] = meas
                cs[_CS_GPREV + i] = meas
            cs[_CS_GF + i] += a_g * (meas - cs[_CS_GF + i])
            deriv = (cs[_CS_GF + i] - cs[_CS_GPREV + i]) / dt
            cs[_CS_GPREV + i] = cs[_CS_GF + i]
            cs[_CS_DF + i] += a_d * (deriv - cs[_CS_DF + i])
        cs[_CS_INIT] = 1.0
        # ---------------- angle P: quaternion error to a body-rate target
        cs[_CS_YAWSP] += sp[k, 2] * dt
        hr, hp, hy = 0.5 * sp[k, 0], 0.5 * sp[k, 1], 0.5 * cs[_CS_YAWSP]
        cr, sr, cp, spp, cy, sy = math.cos(hr), math.sin(hr), math.cos(hp), math.sin(hp), math.cos(hy), math.sin(hy)
        d0 = cr * cp * cy + sr * spp * sy
        d1 = sr * cp * cy - cr * spp * sy
        d2 = cr * spp * cy + sr * cp * sy
        d3 = cr * cp * sy - sr * spp * cy
        # q_e = conj(q) (x) q_d
        e0 = q[0] * d0 + q[1] * d1 + q[2] * d2 + q[3] * d3
        e1 = q[0] * d1 - q[1] * d0 - q[2] * d3 + q[3] * d2
        e2 = q[0] * d2 + q[1] * d3 - q[2] * d0 - q[3] * d1
        e3 = q[0] * d3 - q[1] * d2 + q[2] * d1 - q[3] * d0
        sgn = 1.0 if e0 >= 0.0 else -1.0
        rmax = gains[G_RMAX_RP]
        rate_sp[0] = min(max(2.0 * sgn * gains[G_ANG_P_RP] * e1, -rmax), rmax)
        rate_sp[1] = min(max(2.0 * sgn * gains[G_ANG_P_RP] * e2, -rmax), rmax)
        ymax = gains[G_RMAX_YAW]
        rate_sp[2] = min(max(2.0 * sgn * gains[G_ANG_P_YAW] * e3 + sp[k, 2], -ymax), ymax)
        # ---------------- rate PID (normalised units), I frozen while the mixer limits
        limit = int(cs[_CS_LIMIT])
        for i in range(3):
            err = rate_sp[i] - cs[_CS_GF + i]
            if i < 2:
                if (limit & 1) == 0:
                    cs[_CS_I + i] += gains[G_RATE_I_RP] * err * dt
                imax = gains[G_IMAX_RP]
                cs[_CS_I + i] = min(max(cs[_CS_I + i], -imax), imax)
                outs[i] = gains[G_RATE_P_RP] * err + cs[_CS_I + i] - gains[G_RATE_D_RP] * cs[_CS_DF + i]
            else:
                if (limit & 2) == 0:
                    cs[_CS_I + i] += gains[G_RATE_I_YAW] * err * dt
                imax = gains[G_IMAX_YAW]
                cs[_CS_I + i] = min(max(cs[_CS_I + i], -imax), imax)
                outs[i] = gains[G_RATE_P_YAW] * err + cs[_CS_I + i]
        # ---------------- altitude hold: z P -> vz PI -> collective thrust
        rzz = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
        vmax = gains[G_VELZ_MAX]
        vz_sp = min(max(gains[G_POSZ_P] * (sp[k, 3] - xz[0]), -vmax), vmax)
        ev = vz_sp - xz[1]
        cs[_CS_IVZ] = min(max(cs[_CS_IVZ] + gains[G_VELZ_I] * ev * dt, -6.0), 6.0)
        a_down = gains[G_VELZ_P] * ev + cs[_CS_IVZ]
        thr = mass * (g - a_down) / max(rzz, 0.5) / hover_norm
        thr = min(max(thr, 0.0), 1.0)
        vp = 1.0      # the motors' voltage ratio
        vc = 1.0      # the controller's (ArduPilot's) voltage ratio estimate
        lm = 1.0      # its lift_max
        if batt[0] != 0.0:
            volts = batt[1] + (batt[2] - batt[1]) * min(t / batt[3], 1.0)
            vp = volts / batt[4]
            if batt[5] > 0.0:
                # ArduPilot: compensation_gain = 1 / lift_max scales every mixer input
                vc = min(max(volts, batt[6]), batt[5]) / batt[5]
                lm = (1.0 - esc_file[4]) * vc + esc_file[4] * vc * vc
                thr = thr / lm
                outs[0] = outs[0] / lm
                outs[1] = outs[1] / lm
                outs[2] = outs[2] / lm
        if mixer == 1:
            limit = mix_saturating(thr, outs[0], outs[1], outs[2], fac, thr_out)
        else:
            limit = mix(thr, outs[0], outs[1], outs[2], fac, gains[G_YAW_HEADROOM], thr_out)
        cs[_CS_LIMIT] = limit
        # ---------------- fault and battery multipliers
        sagm = 1.0 - sag[0] * min(t / sag[1], 1.0)
        rot = int(fault[0])
        fm = 1.0
        if rot >= 0 and t >= fault[2]:
            if fault[3] > 0.0:
                fm = 1.0 - (1.0 - fault[1]) * min((t - fault[2]) / fault[3], 1.0)
            else:
                fm = fault[1]
        # ---------------- ESC and motors
        thrust = 0.0
        for i in range(nm):
            if batt[0] != 0.0:
                pwm = math.floor(thrust_to_pwm_batt(thr_out[i], lm, vc, esc_file[0], esc_file[1], esc_file[2],
                                                    esc_file[3], esc_file[4]) + 0.5)
            else:
                pwm = math.floor(thrust_to_pwm(thr_out[i], esc_file[0], esc_file[1], esc_file[2],
                                               esc_file[3], esc_file[4]) + 0.5)
            if i == int(ofault[0]) and t >= ofault[2]:
                pwm = _output_fault_pwm(ofault, t, pwm, esc_file[0])
            out_pwm[k, i] = pwm
            if batt[0] != 0.0:
                ucmd = om2max_true * sagm * pwm_to_thrust_batt(pwm, vp, esc_true[0], esc_true[1], esc_true[2],
                                                               esc_true[3], esc_true[4])
            else:
                ucmd = om2max_true * sagm * pwm_to_thrust(pwm, esc_true[0], esc_true[1], esc_true[2],
                                                          esc_true[3], esc_true[4])
            pm = 1.0
            if i == int(rfault[0]) and t >= rfault[2]:
                if rfault[1] == 2.0:                 # stalled: no drive
                    ucmd = 0.0
                else:                                # damaged prop: the motor's torque balance
                    pm = rfault[3]
                    oc = math.sqrt(max(ucmd, 0.0))
                    rho = rfault[4]
                    c = oc + rho * oc * oc
                    a2 = pm * rho
                    om = c if a2 <= 0.0 else (-1.0 + math.sqrt(1.0 + 4.0 * a2 * c)) / (2.0 * a2)
                    ucmd = om * om
            u[i] += a_motor * (ucmd - u[i])
            ue[i] = u[i] * (fm if i == rot else 1.0) * eff[k, i] * pm
            thrust += kT_true * ue[i]
        # ---------------- rigid body: J w' = -w x (J w) + B F u + dM   (eq 5)
        Jw0, Jw1, Jw2 = J[0] * w[0], J[1] * w[1], J[2] * w[2]
        c0 = w[1] * Jw2 - w[2] * Jw1
        c1 = w[2] * Jw0 - w[0] * Jw2
        c2 = w[0] * Jw1 - w[1] * Jw0
        # aerodynamic rotational damping, -c |w| w (N m): negligible near hover,
        # it bounds the spin after a total rotor loss (~25 rad/s on a 450 quad)
        tau0 = dist[k, 0] - c0 - rot_damp * abs(w[0]) * w[0]
        tau1 = dist[k, 1] - c1 - rot_damp * abs(w[1]) * w[1]
        tau2 = dist[k, 2] - c2 - rot_damp * abs(w[2]) * w[2]
        for i in range(nm):
            tau0 += Bt[0, i] * ue[i]
            tau1 += Bt[1, i] * ue[i]
            tau2 += Bt[2, i] * ue[i]
        if hv[2] != 0.0:
            # the airframe's own aerodynamics: a trim torque that grows with airspeed,
            # mostly in pitch (forward speed), half as much in roll (sideways)
            yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            cyw, syw = math.cos(yaw), math.sin(yaw)
            tau1 -= hv[2] * (cyw * hv[0] + syw * hv[1])
            tau0 += 0.5 * hv[2] * (cyw * hv[1] - syw * hv[0])
        w[0] += dt * tau0 / J[0]
        w[1] += dt * tau1 / J[1]
        w[2] += dt * tau2 / J[2]
        # q <- q (x) exp(w dt / 2)  (exact for constant w over the step)
        wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        half = 0.5 * wn * dt
        if wn > 1e-12:
            s = math.sin(half) / wn
        else:
            s = 0.5 * dt
        r0, r1, r2, r3 = math.cos(half), w[0] * s, w[1] * s, w[2] * s
        q0 = q[0] * r0 - q[1] * r1 - q[2] * r2 - q[3] * r3
        q1 = q[0] * r1 + q[1] * r0 + q[2] * r3 - q[3] * r2
        q2 = q[0] * r2 - q[1] * r3 + q[2] * r0 + q[3] * r1
        q3 = q[0] * r3 + q[1] * r2 - q[2] * r1 + q[3] * r0
        qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q[0], q[1], q[2], q[3] = q0 / qn, q1 / qn, q2 / qn, q3 / qn
        # vertical: thrust along body -z
        # vertical: thrust along body -z, quadratic drag (terminal speed ~ 15 m/s)
        xz[1] += dt * (g - thrust * rzz / mass - lin_drag * abs(xz[1]) * xz[1])
        xz[0] += dt * xz[1]
        # horizontal: the thrust's tilt against linear drag (~5 m/s at 10 deg of tilt)
        hv[0] += dt * (-thrust / mass * 2.0 * (q[1] * q[3] + q[0] * q[2]) - 0.35 * hv[0])
        hv[1] += dt * (-thrust / mass * 2.0 * (q[2] * q[3] - q[0] * q[1]) - 0.35 * hv[1])
        for i in range(3):
            out_w[k, i] = w[i]
        for i in range(4):
            out_q[k, i] = q[i]
        for i in range(nm):
            out_u[k, i] = u[i]
        out_z[k] = xz[0]


@njit(cache=True)
def _output_fault_pwm(ofault, t, pwm, pwm_min):
    """The PWM an output carries under its output fault (see :func:`_kernel`)."""
    if ofault[1] == 1.0:                          # removed: the passthrough value, then MOT_PWM_MIN
        return ofault[4] if t < ofault[2] + ofault[3] else pwm_min
    if ofault[6] != ofault[6]:                    # stuck: latch the value at onset once
        ofault[6] = pwm if ofault[5] != ofault[5] else ofault[5]
    return ofault[6]


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Body->NED quaternion(s) [w, x, y, z], shape (..., 4) -> roll, pitch, yaw (rad), shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


@dataclass
class StepRecord:
    """Per internal step, from :meth:`Plant.step`: t (k,) s; omega (k, 3) rad/s FRD (true);
    quat (k, 4); u_omega2 (k, n) true Omega^2 before the fault multiplier; pwm_us (k, n); z_m (k,)."""

    t: np.ndarray
    omega: np.ndarray
    quat: np.ndarray
    u_omega2: np.ndarray
    pwm_us: np.ndarray
    z_m: np.ndarray


class Variability:
    """What makes a real vehicle's trim wander (:class:`SimConfig`'s variability fields):
    per-rotor efficiency ``1 + offset + drift(t)`` and a slow trim torque, both drawn per
    internal step from their own seeded stream, in blocks, so any chunking gives the same
    flight.  The drifts are Ornstein-Uhlenbeck processes (first-order Gauss-Markov, exact
    discretisation ``x' = a x + sqrt(1 - a^2) sd n``) that start from their stationary
    distribution.  Torques are sized against one rotor at hover: roll/pitch against its
    thrust times the mean arm, yaw against its drag torque."""

    _BLOCK = 1024

    def __init__(self, cfg: SimConfig, vehicle: Vehicle, tp: TrueParams, u_hover: float, dt: float):
        n = vehicle.n_motors
        self.n = n
        self.on = cfg.varies
        arm = float(np.mean([math.hypot(m.x_m, m.y_m) for m in vehicle.motors]))
        rp_unit = tp.thrust_coeff * u_hover * arm          # one rotor's hover thrust x arm, N m
        yaw_unit = tp.torque_coeff * u_hover               # one rotor's hover drag torque, N m
        #: the airspeed trim torque per m/s, N m s/m
        self.airspeed_nm_per_ms = cfg.airspeed_trim_frac * rp_unit
        rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 4]))
        self._rng = rng
        orng = rng if cfg.vehicle_seed is None else np.random.default_rng(
            np.random.SeedSequence([int(cfg.vehicle_seed), 5]))
        self.offset = np.clip(orng.normal(0.0, cfg.rotor_offset_sd, n), -2.5 * cfg.rotor_offset_sd,
                              2.5 * cfg.rotor_offset_sd) if cfg.rotor_offset_sd > 0 else np.zeros(n)
        self._a_r = math.exp(-dt / cfg.rotor_drift_tau_s)
        self._a_t = math.exp(-dt / cfg.trim_drift_tau_s)
        self._sd_r = cfg.rotor_drift_sd
        self._sd_t = np.array([cfg.trim_drift_frac * rp_unit] * 2 + [cfg.yaw_trim_drift_frac * yaw_unit])
        # stationary start
        self._xr = rng.normal(0.0, 1.0, n) * self._sd_r
        self._xt = rng.normal(0.0, 1.0, 3) * self._sd_t
        self._buf = np.zeros((0, n + 3))
        self._last = np.r_[1.0 + self.offset + self._xr, self._xt]

    def _ou(self, x0, a, sd, k):
        """k steps of OU processes (columns) from x0 (excluded), std sd, shape (k, len(x0))."""
        white = self._rng.standard_normal((k, x0.size)) * (np.sqrt(1.0 - a * a) * sd)
        y, _ = lfilter([1.0], [1.0, -a], white, axis=0, zi=(a * x0)[None, :])
        return y

    def draw(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``k`` steps: efficiency (k, n) and trim torque (k, 3) N m."""
        if not self.on:
            return np.ones((k, self.n)), np.zeros((k, 3))
        while self._buf.shape[0] < k:
            r = self._ou(self._xr, self._a_r, self._sd_r, self._BLOCK)
            tq = self._ou(self._xt, self._a_t, self._sd_t, self._BLOCK)
            self._xr, self._xt = r[-1].copy(), tq[-1].copy()
            self._buf = np.concatenate([self._buf, np.hstack([1.0 + self.offset + r, tq])])
        out, self._buf = self._buf[:k], self._buf[k:]
        self._last = out[-1] if k else self._last
        return out[:, :self.n], out[:, self.n:]

    def efficiency_now(self) -> np.ndarray:
        """Each rotor's efficiency at the last step drawn, shape (n,)."""
        return self._last[:self.n].copy()


class Plant:
    """A simulated multicopter under an ArduPilot-like controller.

    ``Plant(vehicle, cfg)`` starts in hover equilibrium at t = 0.  :meth:`step`
    runs internal steps; the random streams (gusts, controller gyro noise) are
    drawn in fixed blocks, so any chunking gives the same flight.  Faults can be
    changed while running with :meth:`set_fault` (MAV_CMD_INJECT_FAILURE).
    """

    _BLOCK = 1024

    def __init__(self, vehicle: Vehicle, cfg: SimConfig | None = None):
        cfg = cfg or SimConfig()
        cfg.validate(vehicle.n_motors)
        if vehicle.mass_kg is None:
            raise ValueError(f"vehicle {vehicle.name!r} has no mass_kg: the simulator needs the mass")
        self.vehicle = vehicle
        self.cfg = cfg
        self.dt = float(cfg.dt_s)
        self.true = true_params(vehicle, cfg)
        tp = self.true
        moved = [replace(m, x_m=m.x_m - tp.cg_offset_m[0], y_m=m.y_m - tp.cg_offset_m[1]) for m in vehicle.motors]
        #: True effectiveness, shape (3, n), N m per (rad/s)^2 (CG offset and mismatch applied).
        self.B_true = effectiveness_matrix(moved, tp.thrust_coeff, tp.torque_coeff)
        self._fac = mixer_factors(vehicle)
        self._gains = cfg.gains.as_array()
        e = vehicle.esc
        self._esc_file = np.array([e.pwm_min, e.pwm_max, e.spin_min, e.spin_max, e.thrust_expo])
        self._esc_true = self._esc_file.copy()
        self._esc_true[4] = tp.thrust_expo
        self._om2max = tp.omega_max_rad_s ** 2
        self._a_motor = 1.0 if tp.time_constant_s <= 0 else 1.0 - math.exp(-self.dt / tp.time_constant_s)
        self._hover_norm = vehicle.n_motors * vehicle.thrust_coeff * vehicle.omega_max_rad_s ** 2
        self._sag = np.array([cfg.battery_sag, max(cfg.battery_duration_s, 1e-9)])
        self._batt = np.zeros(7)
        if cfg.battery_v_start > 0:
            comp = e.battery_compensation
            vmax = e.batt_voltage_max if comp else 0.0
            self._batt[:] = (1.0, cfg.battery_v_start, cfg.battery_v_end, max(cfg.battery_duration_s, 1e-9),
                             e.batt_voltage_max if e.batt_voltage_max > 0 else cfg.battery_v_start, vmax,
                             max(e.batt_voltage_min, 0.6 * vmax))
        self._bias = np.array(cfg.gyro_bias_rad_s, dtype=float)
        self._mixer = MIXERS.index(cfg.mixer)
        self.set_output_fault(None)
        u_h0 = vehicle.mass_kg * GRAVITY / (vehicle.n_motors * tp.thrust_coeff)
        #: the motor model's rho (s/rad) of a damaged propeller (module docstring)
        self.motor_rho = (1.0 - MOTOR_EMF_SHARE) / (MOTOR_EMF_SHARE * math.sqrt(u_h0))
        self.set_rotor_fault(None)
        if cfg.fault_kind == "thrust":
            self.set_fault(cfg.fault_rotor, cfg.fault_f, cfg.fault_onset_s, cfg.fault_ramp_s)
        elif cfg.fault_kind in ROTOR_FAULT_KINDS:
            self.set_fault(None, onset_s=0.0)
            self.set_rotor_fault(cfg.fault_rotor, cfg.fault_kind, cfg.fault_onset_s, cfg.fault_f)
        else:
            self.set_fault(None, onset_s=0.0)
            self.set_output_fault(cfg.fault_rotor, cfg.fault_kind, cfg.fault_onset_s, stuck_us=cfg.stuck_us,
                                  hold_s=cfg.removal_hold_s, mid_us=cfg.removal_mid_us)
        self.manoeuvre = Manoeuvre(cfg.manoeuvre, cfg.seed)
        # state
        n = vehicle.n_motors
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.w = np.array(cfg.initial_rates_rad_s, dtype=float)
        u_h = vehicle.mass_kg * GRAVITY / (n * tp.thrust_coeff)
        self.u = np.full(n, u_h)
        self.xz = np.zeros(2)
        self._cs = np.zeros(_CS_LEN)
        self.k = 0  # internal steps done
        self.pwm_us = np.round(vehicle.omega2_to_pwm(self.u)).astype(float)
        # random streams in blocks
        ss = np.random.SeedSequence([int(cfg.seed), 1])
        self._rng_dist, self._rng_noise = (np.random.default_rng(s) for s in ss.spawn(2))
        b, a = butter(2, min(cfg.disturbance_hz * 2 * self.dt, 0.99))
        self._lp = (b, a)
        self._zi = np.outer(lfilter_zi(b, a), np.zeros(3))
        # Scale so a unit-variance white input gives an output std of bound/2.5 before clipping.
        h_energy = np.sum(lfilter(b, a, np.r_[1.0, np.zeros(4095)]) ** 2)
        self._dist_gain = cfg.disturbance_nm / 2.5 / math.sqrt(h_energy)
        self._buf_dist = np.zeros((0, 3))
        self._buf_noise = np.zeros((0, 3))
        self._ctl_noise_std = cfg.gyro_noise_rad_s
        self._vary = Variability(cfg, vehicle, tp, u_h, self.dt)
        self._hv = np.array([0.0, 0.0, self._vary.airspeed_nm_per_ms])

    # ----------------------------------------------------------------- faults
    def set_fault(self, rotor: int | None, f: float = 1.0, onset_s: float | None = None,
                  ramp_s: float = 0.0) -> None:
        """Rotor ``rotor`` (1-based, None = healthy) delivers ``f`` of its thrust from ``onset_s``
        (default: now), ramping over ``ramp_s``.  f multiplies thrust and drag torque."""
        if rotor is not None and not 1 <= rotor <= self.vehicle.n_motors:
            raise ValueError(f"fault rotor must be 1..{self.vehicle.n_motors}, got {rotor}")
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"fault fraction must be in [0, 1], got {f}")
        if onset_s is None:
            onset_s = self.t if hasattr(self, "k") else 0.0
        self._fault = np.array([-1.0 if rotor is None or f >= 1.0 else rotor - 1.0, f, onset_s, ramp_s])
        self.fault_rotor = None if rotor is None or f >= 1.0 else int(rotor)
        self.fault_f = None if self.fault_rotor is None else float(f)
        self.fault_onset_s = None if self.fault_rotor is None else float(onset_s)
        self.fault_ramp_s = float(ramp_s)

    def set_rotor_fault(self, rotor: int | None, kind: str = "prop", onset_s: float | None = None,
                        p: float = 1.0) -> None:
        """Rotor ``rotor`` (1-based, None = healthy) gets a damaged propeller keeping ``p`` of
        its thrust and drag (``kind`` "prop") or a stalled motor ("stall") from ``onset_s``
        (default: now); the module docstring gives the motor model."""
        if rotor is not None and not 1 <= rotor <= self.vehicle.n_motors:
            raise ValueError(f"rotor fault rotor must be 1..{self.vehicle.n_motors}, got {rotor}")
        if kind not in ROTOR_FAULT_KINDS:
            raise ValueError(f"rotor fault kind must be one of {', '.join(ROTOR_FAULT_KINDS)}, got {kind!r}")
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"propeller fraction must be in [0, 1], got {p}")
        if onset_s is None:
            onset_s = self.t if hasattr(self, "k") else 0.0
        code = ROTOR_FAULT_KINDS.index(kind) + 1
        self._rfault = np.array([-1.0 if rotor is None else rotor - 1.0, float(code), float(onset_s), float(p),
                                 self.motor_rho])
        self.rotor_fault = None if rotor is None else {
            "rotor": int(rotor), "kind": kind, "onset_s": float(onset_s), **({"prop_f": float(p)} if code == 1 else {})}

    def rotor_rpm(self) -> np.ndarray:
        """Each rotor's true speed now, mechanical rpm, shape (n,) (what ESC telemetry reports)."""
        return np.sqrt(np.maximum(self.u, 0.0)) * RAD_S_TO_RPM

    def set_output_fault(self, rotor: int | None, kind: str = "output_removed", onset_s: float | None = None,
                         stuck_us: float | None = None, hold_s: float = 0.2, mid_us: float = 1500.0) -> None:
        """Output ``rotor`` (1-based, None = healthy) stops carrying the mixer's command from
        ``onset_s`` (default: now): ``kind`` "output_removed" (``mid_us`` for ``hold_s``, then
        MOT_PWM_MIN, as a SERVOn_FUNCTION reassignment) or "output_stuck" (``stuck_us``, or
        the value at onset when None).  The thrust fault (:meth:`set_fault`) is separate."""
        if rotor is not None and not 1 <= rotor <= self.vehicle.n_motors:
            raise ValueError(f"output fault rotor must be 1..{self.vehicle.n_motors}, got {rotor}")
        if kind not in FAULT_KINDS[1:3]:
            raise ValueError(f"output fault kind must be one of {', '.join(FAULT_KINDS[1:3])}, got {kind!r}")
        if onset_s is None:
            onset_s = self.t if hasattr(self, "k") else 0.0
        code = FAULT_KINDS.index(kind)
        self._ofault = np.array([-1.0 if rotor is None else rotor - 1.0, float(code), float(onset_s), float(hold_s),
                                 float(mid_us), np.nan if stuck_us is None else float(stuck_us), np.nan])
        self.output_fault = None if rotor is None else {
            "rotor": int(rotor), "kind": kind, "onset_s": float(onset_s),
            **({"stuck_us": None if stuck_us is None else float(stuck_us)} if code == 2 else
               {"hold_s": float(hold_s), "mid_us": float(mid_us)})}

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self.k * self.dt

    @property
    def euler(self) -> np.ndarray:
        """Roll, pitch, yaw (rad), shape (3,)."""
        return quat_to_euler(self.q)

    def _draw(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        while self._buf_dist.shape[0] < n:
            white = self._rng_dist.standard_normal((self._BLOCK, 3))
            d, self._zi = lfilter(*self._lp, white, axis=0, zi=self._zi)
            d = np.clip(d * self._dist_gain, -self.cfg.disturbance_nm, self.cfg.disturbance_nm)
            self._buf_dist = np.concatenate([self._buf_dist, d])
            nz = self._rng_noise.standard_normal((self._BLOCK, 3)) * self._ctl_noise_std
            self._buf_noise = np.concatenate([self._buf_noise, nz])
        d, self._buf_dist = self._buf_dist[:n], self._buf_dist[n:]
        nz, self._buf_noise = self._buf_noise[:n], self._buf_noise[n:]
        return d, nz

    def step(self, n: int = 1) -> StepRecord:
        """Run ``n`` internal steps; return what happened at each (state after the step)."""
        n = int(n)
        nm = self.vehicle.n_motors
        t = (self.k + np.arange(n)) * self.dt
        sp = self.manoeuvre.targets(t)
        dist, noise = self._draw(n)
        eff, trim = self._vary.draw(n)
        dist = dist + trim
        rec = StepRecord(t=t + self.dt, omega=np.empty((n, 3)), quat=np.empty((n, 4)),
                         u_omega2=np.empty((n, nm)), pwm_us=np.empty((n, nm)), z_m=np.empty(n))
        if n == 0:
            return rec
        _kernel(n, self.t, self.dt, self.q, self.w, self.u, self.xz, self._cs, self._gains,
                self._fac, self.B_true, self.vehicle.J, self.true.thrust_coeff, self.vehicle.mass_kg,
                self._hover_norm, self._esc_file, self._esc_true, self._om2max, self._a_motor,
                self._fault, self._sag, self._bias, sp, dist, noise,
                rec.omega, rec.quat, rec.u_omega2, rec.pwm_us, rec.z_m, self._ofault, self._mixer, self._batt,
                eff, self._hv, self._rfault)
        self.k += n
        self.pwm_us = rec.pwm_us[-1].copy()
        return rec

    def advance_to(self, t_s: float) -> StepRecord:
        """Step until simulated time first reaches or passes ``t_s`` (whole steps)."""
        n = max(0, int(math.ceil(t_s / self.dt - 1e-6)) - self.k)
        return self.step(n)

    def battery_volts(self, t_s: float | None = None) -> float | None:
        """The battery voltage at ``t_s`` (default now), V; None without a battery model."""
        b = self._batt
        if b[0] == 0.0:
            return None
        t = self.t if t_s is None else t_s
        return float(b[1] + (b[2] - b[1]) * min(t / b[3], 1.0))

    def fault_multiplier(self, t_s: float | None = None) -> np.ndarray:
        """Per-rotor thrust multiplier F at ``t_s`` (default now), shape (n,)."""
        t = self.t if t_s is None else t_s
        m = np.ones(self.vehicle.n_motors)
        rot, f, onset, ramp = self._fault
        if rot >= 0 and t >= onset:
            m[int(rot)] = 1.0 - (1.0 - f) * min((t - onset) / ramp, 1.0) if ramp > 0 else f
        return m

    def prop_speed_ratio(self, p: float) -> float:
        """A damaged propeller's (``p``) speed over the healthy one's for the hover command."""
        a = p * (1.0 - MOTOR_EMF_SHARE) / MOTOR_EMF_SHARE      # p rho Omega_h, speeds in Omega_h
        c = 1.0 / MOTOR_EMF_SHARE
        return c if a <= 0.0 else (-1.0 + math.sqrt(1.0 + 4.0 * a * c)) / (2.0 * a)

    def thrust_n(self) -> float:
        """Total rotor thrust now, N (along body -z)."""
        return float(self.true.thrust_coeff * np.dot(self.fault_multiplier(), self.u))

    def servo_raw(self) -> np.ndarray:
        """Current SERVO_OUTPUT_RAW servo1..16 (us, int), shape (16,), 0 = unused."""
        out = np.zeros(N_SERVO, dtype=np.int64)
        out[self.vehicle.servo_channels] = self.pwm_us.astype(np.int64)
        return out

    def truth(self) -> dict:
        """The pinned truth dict: rotor (1-based | None), f, onset_s (plant time), plus extras."""
        if self.rotor_fault is not None:
            # a rotor fault: f is the thrust left at a given speed (prop) or none (stall)
            rf = self.rotor_fault
            d = {"rotor": rf["rotor"], "f": rf.get("prop_f", 0.0), "onset_s": rf["onset_s"], "kind": rf["kind"]}
            if rf["kind"] == "prop":
                x = self.prop_speed_ratio(rf["prop_f"])
                d["speed_ratio_hover"] = round(x, 4)
                d["thrust_ratio_hover"] = round(rf["prop_f"] * x * x, 4)
            return d
        if self.output_fault is not None:
            # an output fault: f is not a thrust fraction (None); "kind" says what happened
            d = {"rotor": self.output_fault["rotor"], "f": None, "onset_s": self.output_fault["onset_s"],
                 **{k: v for k, v in self.output_fault.items() if k not in ("rotor", "onset_s")}}
            if self.cfg.mixer != "ardupilot":
                d["mixer"] = self.cfg.mixer
            return d
        d = {"rotor": self.fault_rotor, "f": self.fault_f, "onset_s": self.fault_onset_s}
        if self.cfg.mixer != "ardupilot":
            d["mixer"] = self.cfg.mixer
        if self.fault_rotor is not None and self.fault_ramp_s > 0:
            d["ramp_s"] = self.fault_ramp_s
        if self.cfg.mismatch:
            d["true"] = self.true.as_dict()
        if self.cfg.varies:
            d["variability"] = {"rotor_offset": [round(float(x), 5) for x in self._vary.offset],
                                **{k: getattr(self.cfg, k) for k in VARIABILITY_FIELDS}}
        return d


# ----------------------------------------------------------------- batch API
@dataclass
class SimResult:
    """A simulated flight as telemetry arrays (no MAVLink).

    gyro_t (N,) s, gyro (N, 3) rad/s FRD as the IMU reports it (truth + bias + noise);
    servo_t (M,) s, servo (M, 16) int us (channel per ``vehicle.motors[i].servo``, unused 0);
    t (K,) s per internal step with true omega (K, 3), quat (K, 4), euler (K, 3) rad,
    u_omega2 (K, n), pwm_us (K, n), z_m (K,); truth {"rotor", "f", "onset_s", ...}.
    """

    vehicle: Vehicle
    config: SimConfig
    gyro_t: np.ndarray
    gyro: np.ndarray
    servo_t: np.ndarray
    servo: np.ndarray
    t: np.ndarray
    omega: np.ndarray
    quat: np.ndarray
    euler: np.ndarray
    u_omega2: np.ndarray
    pwm_us: np.ndarray
    z_m: np.ndarray
    truth: dict
    true_params: TrueParams
    B_true: np.ndarray
    battery_t: np.ndarray | None = None       # s, battery voltage sample times (None: no battery model)
    battery_volts: np.ndarray | None = None   # V at battery_t
    esc_t: np.ndarray | None = None           # s, ESC telemetry times (None: no ESC telemetry)
    esc_rpm: np.ndarray | None = None         # (K, 16) mechanical rpm per output channel, NaN = no ESC


def sample_times(duration_s: float, rate_hz: float, jitter_s: float, loss: float,
                 rng: np.random.Generator, t0: float = 0.0) -> np.ndarray:
    """Telemetry sample instants: a grid at ``rate_hz`` with Gaussian jitter (std ``jitter_s``,
    clipped to +/- 0.45 period, order kept) and a fraction ``loss`` dropped at random."""
    if rate_hz <= 0:
        return np.zeros(0)
    period = 1.0 / rate_hz
    t = t0 + np.arange(int(math.floor((duration_s - t0) * rate_hz + 1e-9)) + 1) * period
    if jitter_s > 0:
        t = t + np.clip(rng.normal(0.0, jitter_s, t.shape), -0.45 * period, 0.45 * period)
    keep = rng.uniform(size=t.shape) >= loss if loss > 0 else np.ones(t.shape, bool)
    t = t[keep & (t >= 0) & (t <= duration_s)]
    return t


def simulate_flight(vehicle: Vehicle, cfg: SimConfig | None = None, duration_s: float = 30.0,
                    gyro_rate_hz: float = 200.0, servo_rate_hz: float = 50.0,
                    jitter_s: float = 0.0, loss: float = 0.0, esc_rate_hz: float = 0.0) -> SimResult:
    """Simulate a flight and sample its telemetry.  Deterministic for a given ``cfg.seed``.

    ``esc_rate_hz`` > 0 adds ESC telemetry (each motor's true speed, integer rpm, on its
    output channel) at that rate, as ArduPilot streams ESC_TELEMETRY_x_TO_y (~10 Hz).

    Each telemetry sample reports the state of the last internal step at or
    before its time (a zero-order hold, as an autopilot's scheduler does).
    """
    cfg = cfg or SimConfig()
    if duration_s <= 0:
        raise ValueError(f"duration must be > 0, got {duration_s}")
    if not 0.0 <= loss < 1.0:
        raise ValueError(f"loss must be in [0, 1), got {loss}")
    plant = Plant(vehicle, cfg)
    n = int(round(duration_s / plant.dt))
    pwm0 = plant.pwm_us.copy()  # the outputs at t = 0, before the first step (as the emitter reports them)
    rec = plant.step(n)
    t = np.r_[0.0, rec.t]
    omega = np.vstack([np.array(cfg.initial_rates_rad_s, float), rec.omega])
    quat = np.vstack([[1.0, 0, 0, 0], rec.quat])
    u = np.vstack([rec.u_omega2[:1], rec.u_omega2])
    pwm = np.vstack([pwm0[None, :], rec.pwm_us])
    z = np.r_[0.0, rec.z_m]
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 2]))
    gyro_t = sample_times(duration_s, gyro_rate_hz, jitter_s, loss, rng)
    servo_t = sample_times(duration_s, servo_rate_hz, jitter_s, loss, rng)
    gi = np.clip(np.floor(gyro_t / plant.dt + 1e-9).astype(int), 0, n)
    si = np.clip(np.floor(servo_t / plant.dt + 1e-9).astype(int), 0, n)
    gyro = omega[gi] + np.asarray(cfg.gyro_bias_rad_s) + rng.normal(0.0, cfg.gyro_noise_rad_s, (gi.size, 3))
    servo = np.zeros((si.size, N_SERVO), dtype=np.int64)
    servo[:, vehicle.servo_channels] = pwm[si].astype(np.int64)
    bt = bv = None
    if cfg.battery_v_start > 0:   # BAT at 10 Hz, as ArduPilot logs it
        bt = np.arange(int(math.floor(duration_s * 10.0)) + 1) / 10.0
        bv = np.array([plant.battery_volts(x) for x in bt])
    et = er = None
    if esc_rate_hz > 0:   # its own stream, so the other samples do not change with it
        erng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 6]))
        et = sample_times(duration_s, esc_rate_hz, jitter_s, loss, erng)
        ei = np.clip(np.floor(et / plant.dt + 1e-9).astype(int), 0, n)
        er = np.full((et.size, N_SERVO), np.nan)
        er[:, vehicle.servo_channels] = np.round(np.sqrt(np.maximum(u[ei], 0.0)) * RAD_S_TO_RPM)
    return SimResult(vehicle=vehicle, config=cfg, gyro_t=gyro_t, gyro=gyro, servo_t=servo_t, servo=servo,
                     t=t, omega=omega, quat=quat, euler=quat_to_euler(quat), u_omega2=u, pwm_us=pwm, z_m=z,
                     truth=plant.truth(), true_params=plant.true, B_true=plant.B_true,
                     battery_t=bt, battery_volts=bv, esc_t=et, esc_rpm=er)
