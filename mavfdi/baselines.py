r"""Baseline observers for the accuracy benchmark, with :class:`~mavfdi.observer.AdaptiveSTESO`'s interface.

Both are other ``obs_kind`` values of :func:`mavfdi.observer.observer_update`
(the one compiled step), selected by ``Detector(observer=...)``, so they feed the *same* isolation stage (baseline, weighted single-rotor fit,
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
docs/accuracy.md (*The three observers*) and ``benchmarks/results/accuracy-full.md``.
"""

from __future__ import annotations

import math

from .observer import ESO, fixed_config, linear_config


class LinearESO(ESO):
    """Linear ESO with bandwidth ``omega_o`` (rad/s, scalar or (3,)): beta1 = 2 omega_o, beta2 = omega_o^2.

    ``k`` and ``l`` report beta1 and beta2 (the places of the STW's gains).
    """

    name = "linear-eso"

    def __init__(self, omega_o):
        super().__init__(linear_config(omega_o))
        self.beta1 = self.k
        self.beta2 = self.l


class FixedSTESO(ESO):
    """Super-twisting ESO (eq 10) with constant gains ``k``, ``l`` (scalars or (3,)), implicit Euler."""

    name = "fixed-stw"

    def __init__(self, k, l):  # noqa: E741
        super().__init__(fixed_config(k, l))

    @classmethod
    def levant(cls, L: float) -> "FixedSTESO":
        """Levant's gains for |g'| <= L (rad/s^3): k = 1.5 sqrt(L), l = 1.1 L."""
        return cls(*levant_gains(L))


def levant_gains(L: float) -> tuple[float, float]:
    """Levant's (k, l) for |g'| <= L (rad/s^3): k = 1.5 sqrt(L), l = 1.1 L."""
    return 1.5 * math.sqrt(L), 1.1 * L
