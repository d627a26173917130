r"""Adaptive super-twisting extended state observer (Gong et al. 2020, eqs 10-14).

Per axis i of the FRD body frame, with measured rate :math:`\omega`, estimate
:math:`\hat\omega`, error :math:`\varepsilon = \omega - \hat\omega` and extended
state :math:`w` (the estimate of :math:`g = J^{-1}(-B(I-F)u + \Delta M)`):

.. math::

    \dot{\hat\omega} &= J^{-1}(-\omega\times J\omega + B u)
                       + k\,|\varepsilon|^{1/2}\operatorname{sign}\varepsilon + w  \qquad (10)\\
    \dot w &= l\,\operatorname{sign}\varepsilon

    \dot\eta_i &= \frac{\sqrt{|\varepsilon_i|}}{2\delta_i}\ \text{if } |\varepsilon_i| > \bar\eta_i,
                  \text{ else } 0                                                    \qquad (12)\\
    k_i &= \frac{\eta_i}{2\delta_i\lambda_i} + \frac{8\delta_i^3}{\lambda_i} + 2\delta_i \qquad (13)\\
    l_i &= \frac{\eta_i}{2\lambda_i} + \frac{8\delta_i^4}{\lambda_i} + \frac{\lambda_i}{2} + 4\delta_i^2 \qquad (14)

Errata applied (NOTES.md section 2): the printed eq (10) has ``k eps sign(eps)``;
the super-twisting term is ``k |eps|^(1/2) sign(eps)``.  The printed signs
correspond to ``eps = w_hat - w``; we use ``eps = w - w_hat`` and flip them, so
``w -> g`` either way (eq 21).  Eq (12) compares ``|eps_i|`` (not ``eps_i``)
with the dead zone, and eq (14) uses ``lambda_i``.

Discretisation
--------------
Samples arrive at irregular times (25-400 Hz telemetry with jitter and gaps),
so the step ``dt`` changes every call.  Explicit Euler of the super-twisting
term chatters with amplitude ~ (k dt)^2 and loses stability once ``k dt`` is
large, which happens at 25 Hz with the gains a fault drives up.  We use the
**implicit (backward) Euler discretisation** of Acary & Brogliato (2010) and
Brogliato, Polyakov & Efimov (2020, "The implicit discretization of the
super-twisting sliding-mode control algorithm", IEEE TAC 65(8)): the
correction is evaluated at the *new* error, and the set-valued ``sign`` is
solved exactly.  With the prediction error

.. math::  e = \omega_{n+1} - \hat\omega_n - h\,(f_0 + w_n),

the new error :math:`\varepsilon_{n+1}` solves
:math:`\varepsilon + h k |\varepsilon|^{1/2} s + h^2 l s = e`,
:math:`s \in \operatorname{Sign}(\varepsilon)`, whose unique solution is

* :math:`|e| \le h^2 l`: :math:`\varepsilon_{n+1} = 0`, :math:`s = e / (h^2 l)`;
* otherwise :math:`s = \operatorname{sign} e` and
  :math:`\sqrt{|\varepsilon_{n+1}|} = \tfrac12\big(-hk + \sqrt{h^2k^2 + 4(|e| - h^2 l)}\big)`,

then :math:`\hat\omega_{n+1} = \omega_{n+1} - \varepsilon_{n+1}` and
:math:`w_{n+1} = w_n + h\,l\,s`.  The scheme is unconditionally stable for any
``h > 0`` and gains, has no numerical chattering (it reaches ``eps = 0`` in
finite steps without noise), keeps the super-twisting property that ``w``
moves by at most ``h l`` per step, and reduces to the continuous observer as
``h -> 0``.  The adaptation (12) integrates with the same ``h`` and the new
error.  A test checks convergence at 25, 50, 200 and 1000 Hz with jittered
steps.

The model term :math:`f_0 = J^{-1}(-\omega\times J\omega + B u)` is supplied by
the caller, who owns the vehicle model and the motor-lag filter on ``u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObserverGains:
    """Preset constants of eqs (12)-(14), one value per axis or a scalar for all.

    ``delta`` (1/s), ``lam`` (1/s^2-ish, see eq 14) set the floor gains; the
    dead zone ``eta_bar`` (rad/s) must sit above the gyro noise, because the
    gains only grow (eq 12).  ``eta_max`` caps the adaptive state (an addition:
    the paper's gains are unbounded; a bound keeps one glitch from freezing the
    observer in high gain for the rest of a flight).
    """

    delta: np.ndarray
    lam: np.ndarray
    eta_bar: np.ndarray
    eta_max: np.ndarray

    @staticmethod
    def make(delta, lam, eta_bar, eta_max=np.inf) -> "ObserverGains":
        b = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()  # noqa: E731
        return ObserverGains(b(delta), b(lam), b(eta_bar), b(eta_max))

    def k(self, eta: np.ndarray) -> np.ndarray:
        """eq (13)."""
        d, lam = self.delta, self.lam
        return eta / (2 * d * lam) + 8 * d**3 / lam + 2 * d

    def l(self, eta: np.ndarray) -> np.ndarray:  # noqa: E743 - the paper's name
        """eq (14) (erratum: lambda_i)."""
        d, lam = self.delta, self.lam
        return eta / (2 * lam) + 8 * d**4 / lam + lam / 2 + 4 * d**2


def implicit_stw_step(e: float, h: float, k: float, l: float) -> tuple[float, float]:
    """Solve ``eps + h k |eps|^(1/2) s + h^2 l s = e`` for (eps, s); see module docstring.

    Scalar version, the reference for the vectorised code and for accelerated
    ports (a test checks that they agree).
    """
    hl = h * h * l
    ae = abs(e)
    if ae <= hl:
        return 0.0, (e / hl if hl > 0 else 0.0)
    s = 1.0 if e > 0 else -1.0
    hk = h * k
    x = 0.5 * (-hk + math.sqrt(hk * hk + 4.0 * (ae - hl)))
    return s * x * x, s


def implicit_stw_update(omega_hat: np.ndarray, w: np.ndarray, h: float, omega_rad_s: np.ndarray,
                        f0: np.ndarray, k: np.ndarray, l: np.ndarray):  # noqa: E741
    """One implicit-Euler step of the super-twisting ESO for all axes (module docstring).

    Returns the new ``(omega_hat, w, eps)``, each (3,).  Shared by the adaptive
    observer and the fixed-gain baseline, which differ only in where k, l come from.
    """
    # Prediction error e = w_{n+1} - w_hat_n - h (f0 + w_n)
    e = omega_rad_s - omega_hat - h * (f0 + w)
    hl = h * h * l
    ae = np.abs(e)
    inside = ae <= hl
    s = np.where(inside, e / np.where(hl > 0, hl, 1.0), np.sign(e))
    hk = h * k
    x = 0.5 * (-hk + np.sqrt(hk * hk + 4.0 * np.maximum(ae - hl, 0.0)))
    eps = np.where(inside, 0.0, np.sign(e) * x * x)
    return omega_rad_s - eps, w + h * l * s, eps        # eq (10), implicit Euler; w' = l sign(eps)


class AdaptiveSTESO:
    """Three independent axes of the adaptive super-twisting ESO (eqs 10-14).

    State, all shape (3,), FRD body axes: ``omega_hat`` (rad/s), ``w``
    (rad/s^2, the extended state), ``eta`` (adaptive state of eq 12), and
    ``eps`` (rad/s, the last error).  ``k`` and ``l`` are the current gains.
    """

    def __init__(self, gains: ObserverGains):
        self.gains = gains
        self.omega_hat = np.zeros(3)
        self.w = np.zeros(3)
        self.eta = np.zeros(3)
        self.eps = np.zeros(3)
        self.initialised = False

    @property
    def k(self) -> np.ndarray:
        return self.gains.k(self.eta)

    @property
    def l(self) -> np.ndarray:  # noqa: E743
        return self.gains.l(self.eta)

    def reset(self, omega_rad_s: np.ndarray | None = None, keep_gains: bool = False) -> None:
        """Start again from a measurement (or uninitialised); ``w`` back to 0."""
        self.w = np.zeros(3)
        self.eps = np.zeros(3)
        if not keep_gains:
            self.eta = np.zeros(3)
        if omega_rad_s is None:
            self.initialised = False
        else:
            self.omega_hat = np.array(omega_rad_s, dtype=float)
            self.initialised = True

    def update(self, h: float, omega_rad_s: np.ndarray, f0: np.ndarray) -> np.ndarray:
        """Advance by ``h`` seconds to the new measurement; return the new error eps.

        ``omega_rad_s`` (3,) is the measurement at the new time; ``f0`` (3,) is
        ``J^-1(-w x Jw + B u)`` in rad/s^2 over the step (eq 10's model part).
        """
        if not self.initialised:
            self.reset(omega_rad_s, keep_gains=True)
            return self.eps
        g = self.gains
        k = g.k(self.eta)
        l = g.l(self.eta)  # noqa: E741
        self.omega_hat, self.w, eps = implicit_stw_update(self.omega_hat, self.w, h, omega_rad_s, f0, k, l)
        # eq (12) with erratum |eps_i|; eq (13)/(14) evaluated lazily from eta
        grow = np.abs(eps) > g.eta_bar
        self.eta = np.minimum(self.eta + np.where(grow, h * np.sqrt(np.abs(eps)) / (2 * g.delta), 0.0),
                              g.eta_max)
        self.eps = eps
        return eps
