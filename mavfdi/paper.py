"""Reproduce section 3 of Gong et al. 2020: three open-loop fault cases, Table 1.

The paper runs the rigid body (eq 5) open loop, no attitude controller, from
omega0 = (0.4, 0.4, 0.3) rad/s with every rotor at hover speed and a random
disturbance bounded by |dM_i| < 0.15 N m.  Cases (section 3):

* case 1: f1 = 0.8 from t = 4 s;
* case 2: f2 = 0.5 from t = 4 s;
* case 3: f1 = 0 (total loss) from t = 4 s.

The disturbance here is a seeded sum of six sinusoids per axis (0.2-3 Hz,
random phases) whose amplitudes add up to 0.149 N m, so it is band-limited and
bounded by construction.  The plant is integrated with RK4 at 2 kHz and
sampled at ``rate_hz`` (1 kHz by default, as the prototype in docs/paper.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .isolation import STATUS_CODES, Status, pair_estimate
from .monitor import Detector
from .samples import GyroSample, ServoSample
from .tuning import Tuning
from .vehicle import Vehicle, load_vehicle

ONSET_S = 4.0
DURATION_S = 10.0


@dataclass(frozen=True)
class PaperCase:
    name: str
    rotor: int     # 1-based
    f_true: float
    description: str


CASES = (
    PaperCase("case1", 1, 0.8, "rotor 1 keeps 80 % of its thrust from 4 s (Figs 2-5)"),
    PaperCase("case2", 2, 0.5, "rotor 2 keeps 50 % of its thrust from 4 s (Fig 6)"),
    PaperCase("case3", 1, 0.0, "rotor 1 lost entirely from 4 s"),
)


def disturbance(seed: int, bound_nm: float = 0.149):
    """A seeded band-limited torque dM(t), (3,) N m, with |dM_i| < bound by construction."""
    rng = np.random.default_rng(seed)
    freqs = rng.uniform(0.2, 3.0, (3, 6))
    phase = rng.uniform(0, 2 * np.pi, (3, 6))
    amp = rng.uniform(0.5, 1.0, (3, 6))
    amp *= bound_nm / amp.sum(axis=1, keepdims=True)

    def dM(t: float) -> np.ndarray:
        return (amp * np.sin(2 * np.pi * freqs * t + phase)).sum(axis=1)

    return dM


def simulate_open_loop(vehicle: Vehicle, case: PaperCase, seed: int, rate_hz: float = 1000.0,
                       duration_s: float = DURATION_S, substeps: int = 2, disturbance_nm: float = 0.149):
    """Integrate eq (5) open loop; returns (t (N,), omega (N,3) rad/s, u (4,) (rad/s)^2)."""
    J, B = vehicle.J, vehicle.B
    u = np.full(vehicle.n_motors, vehicle.hover_omega2())
    dM = disturbance(seed, disturbance_nm)
    h = 1.0 / rate_hz / substeps

    def rhs(t, om):
        F = np.ones(vehicle.n_motors)
        if t >= ONSET_S:
            F[case.rotor - 1] = case.f_true
        return (-np.cross(om, J * om) + B @ (F * u) + dM(t)) / J   # eq (5)

    n = int(round(duration_s * rate_hz))
    ts = np.arange(n + 1) / rate_hz
    out = np.empty((n + 1, 3))
    om = np.array([0.4, 0.4, 0.3])
    out[0] = om
    t = 0.0
    for i in range(n):
        for _ in range(substeps):
            k1 = rhs(t, om)
            k2 = rhs(t + h / 2, om + h / 2 * k1)
            k3 = rhs(t + h / 2, om + h / 2 * k2)
            k4 = rhs(t + h, om + h * k3)
            om = om + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        t = ts[i + 1]
        out[i + 1] = om
    return ts, out, u


def run_case(case: PaperCase, *, vehicle: Vehicle | None = None, tuning: Tuning | None = None,
             seed: int = 1, rate_hz: float = 1000.0) -> dict:
    """Run one case through the full detector; returns the pinned record plus arrays."""
    vehicle = vehicle or load_vehicle("paper")
    tuning = tuning or Tuning()
    ts, omega, u = simulate_open_loop(vehicle, case, seed, rate_hz)
    pwm = np.zeros(16)
    pwm[vehicle.servo_channels] = vehicle.omega2_to_pwm(u)
    det = Detector(vehicle, tuning)
    servo_every = max(1, int(round(rate_hz / 50.0)))   # constant commands, sent at 50 Hz
    for i, (t, om) in enumerate(zip(ts, omega)):
        if i % servo_every == 0:
            det.feed(ServoSample(float(t), pwm))
        det.feed(GyroSample(float(t), om))
    h = det.history.arrays()
    t = h["t_s"]
    last = t >= DURATION_S - 2.0
    f_avg = h["f_hat"][last].mean(axis=0)
    idx = case.rotor - 1
    fault_code = STATUS_CODES[Status.FAULT]
    alarm_codes = [STATUS_CODES[s] for s in (Status.FAULT, Status.SUSPECT, Status.AMBIGUOUS)]
    hit = np.nonzero((h["status"] == fault_code) & (t >= ONSET_S))[0]
    early = np.isin(h["status"], alarm_codes) & (t < ONSET_S)
    # The paper's own pair estimate, eqs (25)/(28), for comparison.
    Jw = h["w"][last] * vehicle.J
    pair = (0, 2) if idx in (0, 2) else (1, 3)
    pair_est = np.mean([pair_estimate(vehicle.B, u, jw, pair) for jw in Jw[::10]], axis=0)
    record = {
        "name": case.name,
        "rotor": case.rotor,
        "f_true": case.f_true,
        "f_est": round(float(f_avg[idx]), 4),
        "others_est": [round(float(f_avg[j]), 4) for j in range(vehicle.n_motors) if j != idx],
        "detect_delay_s": round(float(t[hit[0]] - ONSET_S), 4) if len(hit) else None,
        "rotor_named": int(np.bincount(h["rotor"][last], minlength=vehicle.n_motors + 1).argmax()),
        "alarm_before_onset": bool(early.any()),
        "paper_pair": [p + 1 for p in pair],
        "paper_pair_est": [round(float(x), 4) for x in pair_est],
        "description": case.description,
    }
    return {"record": record, "history": h, "omega": omega, "alerts": det.alerts, "onset_s": ONSET_S}
