r"""Baseline observers for the accuracy benchmark, with :class:`~mavfdi.observer.AdaptiveSTESO`'s interface.

Both plug into :class:`~mavfdi.monitor.Detector` through ``observer_factory``,
so they feed the *same* isolation stage (baseline, weighted single-rotor fit,
thresholds, persistence) as the adaptive observer; only the estimate of the
extended state ``w`` differs.

Linear ESO (Gao 2003, bandwidth parameterisation)
-------------------------------------------------
For the first-order plant :math:`\dot\omega = f_0 + g` per axis the
second-order ESO is

.. math::

    \dot{\hat\omega} &= f_0 + w + \beta_1 \varepsilon, \qquad
    \dot w = \beta_2 \varepsilon, \qquad \varepsilon = \omega - \hat\omega\\
    \beta_1 &= 2\omega_o,\quad \beta_2 = \omega_o^2

(both observer poles at :math:`-\omega_o`).  One free parameter, the
observer bandwidth :math:`\omega_o` (rad/s).

Fixed-gain super-twisting ESO
-----------------------------
Eq (10) with constant :math:`k, l` (no adaptation, eq 12 switched off).  Its
free parameters are reduced to one with Levant's classical choice
:math:`k = 1.5\sqrt{L},\ l = 1.1 L` (Levant 1998/2003; Moreno & Osorio 2012),
where :math:`L` bounds :math:`|\dot g|`.

Discretisation
--------------
Both use the implicit (backward) Euler scheme of :mod:`mavfdi.observer`, with
the correction evaluated at the new error.  With the prediction error
:math:`e = \omega_{n+1} - \hat\omega_n - h(f_0 + w_n)`:

* linear: :math:`\varepsilon_{n+1}(1 + h\beta_1 + h^2\beta_2) = e`, then
  :math:`w_{n+1} = w_n + h\beta_2\varepsilon_{n+1}` (backward Euler of a
  stable linear system: A-stable, so stable at 25 Hz for any :math:`\omega_o`);
* super-twisting: exactly :func:`mavfdi.observer.implicit_stw_step` with
  frozen gains (the adaptive observer's update with :math:`\eta` never growing).

How they are tuned for the benchmark
------------------------------------
:func:`mavfdi.bench.tune_baselines` picks :math:`\omega_o` and :math:`L` on a
separate set of *tuning* seeds (healthy flights, never reused for the
evaluation) so that the healthy :math:`\hat f` noise (std of f-hat in
fault-free flight, after the isolation stage) equals the adaptive observer's;
the evaluation then compares speed and accuracy at equal noise.  See
the README (*Accuracy against baselines*) and ``benchmarks/results/accuracy-full.md``.
"""

from __future__ import annotations

import math

import numpy as np

from .observer import implicit_stw_update


def _axes(v) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()


class _ESOBase:
    """Shared state and reset of the three-axis ESOs (shapes (3,), FRD body axes)."""

    def __init__(self):
        self.omega_hat = np.zeros(3)   # rad/s
        self.w = np.zeros(3)           # rad/s^2, extended state
        self.eta = np.zeros(3)         # no adaptation: always 0
        self.eps = np.zeros(3)         # rad/s, last error
        self.initialised = False

    def reset(self, omega_rad_s: np.ndarray | None = None, keep_gains: bool = False) -> None:
        """Start again from a measurement (or uninitialised); ``w`` back to 0."""
        self.w = np.zeros(3)
        self.eps = np.zeros(3)
        if omega_rad_s is None:
            self.initialised = False
        else:
            self.omega_hat = np.array(omega_rad_s, dtype=float)
            self.initialised = True


class LinearESO(_ESOBase):
    """Linear ESO with bandwidth ``omega_o`` (rad/s, scalar or (3,)): beta1 = 2 omega_o, beta2 = omega_o^2.

    ``k`` and ``l`` report beta1 and beta2 (the places of the STW's gains).
    """

    name = "linear-eso"

    def __init__(self, omega_o: float | np.ndarray):
        super().__init__()
        self.omega_o = _axes(omega_o)
        self.beta1 = 2.0 * self.omega_o          # 1/s
        self.beta2 = self.omega_o ** 2           # 1/s^2

    @property
    def k(self) -> np.ndarray:
        return self.beta1

    @property
    def l(self) -> np.ndarray:  # noqa: E743
        return self.beta2

    def update(self, h: float, omega_rad_s: np.ndarray, f0: np.ndarray) -> np.ndarray:
        """Advance by ``h`` s to the new measurement (3,) rad/s with model term ``f0`` (3,) rad/s^2; return eps."""
        if not self.initialised:
            self.reset(omega_rad_s, keep_gains=True)
            return self.eps
        e = omega_rad_s - self.omega_hat - h * (f0 + self.w)          # prediction error
        eps = e / (1.0 + h * self.beta1 + h * h * self.beta2)          # implicit Euler, new error
        self.omega_hat = omega_rad_s - eps                             # w_hat' = f0 + w + beta1 eps
        self.w = self.w + h * self.beta2 * eps                         # w' = beta2 eps
        self.eps = eps
        return eps


class FixedSTESO(_ESOBase):
    """Super-twisting ESO (eq 10) with constant gains ``k``, ``l`` (scalars or (3,)), implicit Euler."""

    name = "fixed-stw"

    def __init__(self, k: float | np.ndarray, l: float | np.ndarray):  # noqa: E741
        super().__init__()
        self._k = _axes(k)
        self._l = _axes(l)

    @classmethod
    def levant(cls, L: float) -> "FixedSTESO":
        """Levant's gains for |g'| <= L (rad/s^3): k = 1.5 sqrt(L), l = 1.1 L."""
        return cls(1.5 * math.sqrt(L), 1.1 * L)

    @property
    def k(self) -> np.ndarray:
        return self._k

    @property
    def l(self) -> np.ndarray:  # noqa: E743
        return self._l

    def update(self, h: float, omega_rad_s: np.ndarray, f0: np.ndarray) -> np.ndarray:
        """Same step as :meth:`AdaptiveSTESO.update` with eta frozen; return eps (3,) rad/s."""
        if not self.initialised:
            self.reset(omega_rad_s, keep_gains=True)
            return self.eps
        self.omega_hat, self.w, eps = implicit_stw_update(self.omega_hat, self.w, h, omega_rad_s, f0,
                                                          self._k, self._l)
        self.eps = eps
        return eps


def linear_factory(omega_o: float):
    """``observer_factory`` for :class:`~mavfdi.monitor.Detector` (picklable via functools.partial)."""
    return lambda tuning: LinearESO(omega_o)


def fixed_stw_factory(L: float):
    return lambda tuning: FixedSTESO.levant(L)
