"""Scripted manoeuvres: attitude, yaw-rate and altitude targets as functions of time.

Each manoeuvre is a deterministic function of simulated time and a seed, so the
same flight comes out whether the plant is stepped in one call or in many.
Targets are a sum of a few seeded sinusoids, faded in over the first seconds
(a hover-like start gives a detector its learning phase):

* ``hover``: all targets zero (hold level, heading and altitude);
* ``moderate``: roll/pitch up to about 10 deg, yaw rate up to about 20 deg/s,
  periods 2-10 s, altitude +/- 0.5 m;
* ``aggressive``: roll/pitch up to about 30 deg, yaw rate up to about 90 deg/s,
  periods 0.7-4 s, altitude +/- 1.5 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MANOEUVRES = ("hover", "moderate", "aggressive")


@dataclass(frozen=True)
class _Spec:
    angle_deg: float
    yaw_rate_deg_s: float
    alt_m: float
    f_lo_hz: float
    f_hi_hz: float
    fade_in_s: float


_SPECS = {
    "moderate": _Spec(10.0, 20.0, 0.5, 0.1, 0.5, 3.0),
    "aggressive": _Spec(30.0, 90.0, 1.5, 0.25, 1.4, 2.0),
}


class Manoeuvre:
    """Targets for a named manoeuvre.

    ``targets(t)`` takes times in s, shape (k,), and returns shape (k, 4):
    roll (rad), pitch (rad), yaw rate (rad/s), altitude down z (m, NED).
    """

    def __init__(self, kind: str = "hover", seed: int = 0, n_tones: int = 3):
        if kind not in MANOEUVRES:
            raise ValueError(f"unknown manoeuvre {kind!r}; choose one of {', '.join(MANOEUVRES)}")
        self.kind = kind
        self._spec = _SPECS.get(kind)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
        # per channel (4) and tone: frequency (Hz), phase (rad), weight
        self._freq = rng.uniform(0.0, 1.0, (4, n_tones))
        self._phase = rng.uniform(0.0, 2 * np.pi, (4, n_tones))
        w = rng.uniform(0.5, 1.0, (4, n_tones))
        self._weight = w / w.sum(axis=1, keepdims=True)
        if self._spec is not None:
            s = self._spec
            self._freq = s.f_lo_hz + (s.f_hi_hz - s.f_lo_hz) * self._freq
            self._amp = np.array([np.radians(s.angle_deg), np.radians(s.angle_deg),
                                  np.radians(s.yaw_rate_deg_s), s.alt_m])

    def targets(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.shape[0], 4))
        if self._spec is None:
            return out
        fade = np.clip(t / self._spec.fade_in_s, 0.0, 1.0)
        fade = fade * fade * (3 - 2 * fade)  # smoothstep
        arg = 2 * np.pi * t[:, None, None] * self._freq[None] + self._phase[None]
        s = np.sum(self._weight[None] * np.sin(arg), axis=2)  # (k, 4), |s| <= 1
        out[:] = s * self._amp[None] * fade[:, None]
        return out
