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

Errata applied (the printed paper is inconsistent; see docs/paper.md): the printed eq (10) has ``k eps sign(eps)``;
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

The dead zone as a torque, and the decay (additions)
----------------------------------------------------
Eq (12) compares :math:`|\varepsilon_i|` with a constant :math:`\bar\eta_i` (rad/s).
With mavfdi's gains :math:`k \gg \sqrt{l}` (:math:`k \approx l/\delta`), so the
implicit step above gives, for a mismatch :math:`\gamma = g - w` that holds over a
few steps, :math:`|\varepsilon| \approx ((|\gamma| - h l)/k)^2`: the error that
leaves the dead zone is a *torque the model does not explain*,
:math:`J_i |\gamma_i| > J_i k_i \sqrt{\bar\eta_i}`.  The dead zone may
therefore be given as that torque, ``eta_bar_nm`` (N m): then
:math:`\bar\eta_i = (\bar M / (J_i k_{0,i}))^2` with :math:`J_i` the vehicle's
inertia, which the detector's constant record carries (field ``J``, kg m^2;
the standalone :class:`ESO` carries its own).  It is still eq (12), with
:math:`\bar\eta_i` chosen per axis from the vehicle.  ``eta_bar_nm = 0`` uses
``eta_bar`` (rad/s) as printed.

The paper's gains only grow.  ``eta_decay`` (1/s, 0 = the paper) lets
:math:`\eta` decay as :math:`e^{-\text{eta\_decay}\,h}` while
:math:`|\varepsilon_i|` stays inside the dead zone, so that after a transient
the gains come back down and the observer smooths again; ``eta_max`` caps it.

One source, compiled
--------------------
The step is written once, as numba functions over explicit state: a numpy
record with the fields of :data:`STATE_FIELDS` (the detector's state record
has them too) and a constant record with :data:`CONFIG_FIELDS`.  The live
:class:`~mavfdi.monitor.Detector`, the batch runner and the classes below all
call the same :func:`observer_update`.  The baselines of :mod:`mavfdi.baselines`
(linear ESO, fixed-gain super-twisting) are other ``obs_kind`` values of the
same step, so they feed the same isolation stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .jit import new_record, njit, record_dtype

#: ``obs_kind`` values: the paper's adaptive observer and the two baselines.
OBS_ADAPTIVE, OBS_FIXED, OBS_LINEAR = 0, 1, 2
OBSERVER_KINDS = {"adaptive-stw": OBS_ADAPTIVE, "fixed-stw": OBS_FIXED, "linear-eso": OBS_LINEAR}

#: Observer state, FRD body axes: estimate (rad/s), extended state w (rad/s^2),
#: adaptive state eta (eq 12), last error eps (rad/s), initialised flag.
STATE_FIELDS = [("oh", "f8", (3,)), ("w", "f8", (3,)), ("eta", "f8", (3,)), ("eps", "f8", (3,)),
                ("obs_init", "b1")]
#: Observer constants.  Super-twisting (adaptive or fixed): k = k_eta eta + k0
#: (eq 13), l = l_eta eta + l0 (eq 14), eta grows by h sqrt|eps| eta_rate while
#: |eps| > the dead zone (eq 12), up to eta_max, and decays by exp(-eta_decay h)
#: inside it (0 = the paper).  The dead zone is eta_bar (rad/s), or, where
#: eta_bar_nm (N m) > 0, (eta_bar_nm / (J k0))^2 with the record's inertia J
#: (see :func:`dead_zone`).  Linear ESO: beta1 (1/s), beta2 (1/s^2).
CONFIG_FIELDS = [("obs_kind", "i8"), ("k_eta", "f8", (3,)), ("k0", "f8", (3,)), ("l_eta", "f8", (3,)),
                 ("l0", "f8", (3,)), ("eta_rate", "f8", (3,)), ("eta_bar", "f8", (3,)),
                 ("eta_bar_nm", "f8", (3,)), ("eta_max", "f8", (3,)), ("eta_decay", "f8", (3,)),
                 ("beta1", "f8", (3,)), ("beta2", "f8", (3,))]


@dataclass(frozen=True)
class ObserverGains:
    """Preset constants of eqs (12)-(14), one value per axis or a scalar for all.

    ``delta`` (1/s) and ``lam`` (eq 14's lambda) set the floors and the slopes of
    k and l (eqs 13-14).  The dead zone of eq (12) is ``eta_bar`` (rad/s) or,
    where ``eta_bar_nm`` (N m) > 0, the torque of the module docstring.
    ``eta_max`` caps the adaptive state and ``eta_decay`` (1/s) lets it decay
    inside the dead zone (additions: the paper's gains are unbounded and only
    grow; a bound keeps one glitch from freezing the observer in high gain).
    """

    delta: np.ndarray
    lam: np.ndarray
    eta_bar: np.ndarray
    eta_max: np.ndarray
    eta_decay: np.ndarray
    eta_bar_nm: np.ndarray

    @staticmethod
    def make(delta, lam, eta_bar, eta_max=np.inf, eta_decay=0.0, eta_bar_nm=0.0) -> "ObserverGains":
        b = lambda v: np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()  # noqa: E731
        return ObserverGains(b(delta), b(lam), b(eta_bar), b(eta_max), b(eta_decay), b(eta_bar_nm))

    def k(self, eta: np.ndarray) -> np.ndarray:
        """eq (13)."""
        d, lam = self.delta, self.lam
        return eta / (2 * d * lam) + 8 * d**3 / lam + 2 * d

    def l(self, eta: np.ndarray) -> np.ndarray:  # noqa: E743 - the paper's name
        """eq (14) (erratum: lambda_i)."""
        d, lam = self.delta, self.lam
        return eta / (2 * lam) + 8 * d**4 / lam + lam / 2 + 4 * d**2

    def dead_zone(self, J=1.0) -> np.ndarray:
        """Eq (12)'s dead zone per axis, rad/s, for inertia ``J`` (kg m^2, (3,) or scalar)."""
        k0 = self.k(np.zeros(3))
        torque = (self.eta_bar_nm / (np.asarray(J, dtype=float) * k0)) ** 2
        return np.where(self.eta_bar_nm > 0, torque, self.eta_bar)

    def config(self) -> dict:
        """The :data:`CONFIG_FIELDS` values of the adaptive observer with these gains."""
        d, lam = self.delta, self.lam
        return {"obs_kind": OBS_ADAPTIVE,
                "k_eta": 1.0 / (2 * d * lam), "k0": 8 * d**3 / lam + 2 * d,                   # eq (13)
                "l_eta": 1.0 / (2 * lam), "l0": 8 * d**4 / lam + lam / 2 + 4 * d**2,          # eq (14)
                "eta_rate": 1.0 / (2 * d), "eta_bar": self.eta_bar, "eta_bar_nm": self.eta_bar_nm,  # eq (12)
                "eta_max": self.eta_max, "eta_decay": self.eta_decay}


def _axes(v) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()


def fixed_config(k, l) -> dict:  # noqa: E741
    """:data:`CONFIG_FIELDS` values of the super-twisting ESO with constant gains (eq 12 off)."""
    return {"obs_kind": OBS_FIXED, "k0": _axes(k), "l0": _axes(l), "eta_bar": np.full(3, np.inf)}


def linear_config(omega_o) -> dict:
    """:data:`CONFIG_FIELDS` values of the linear ESO, bandwidth ``omega_o`` rad/s (Gao 2003)."""
    wo = _axes(omega_o)
    return {"obs_kind": OBS_LINEAR, "beta1": 2.0 * wo, "beta2": wo * wo}


# ----------------------------------------------------------------- compiled steps
@njit
def implicit_stw_step(e, h, k, l):  # noqa: E741
    """Solve ``eps + h k |eps|^(1/2) s + h^2 l s = e`` for (eps, s); see the module docstring."""
    hl = h * h * l
    ae = abs(e)
    if ae <= hl:
        return 0.0, (e / hl if hl > 0 else 0.0)
    s = 1.0 if e > 0 else -1.0
    hk = h * k
    x = 0.5 * (-hk + math.sqrt(hk * hk + 4.0 * (ae - hl)))
    return s * x * x, s


@njit
def observer_gain_k(st, cf, j):
    """Current k of axis j: eq (13) (constant for the fixed-gain kind, beta1 for the linear ESO)."""
    if cf.obs_kind == OBS_LINEAR:
        return cf.beta1[j]
    return st.eta[j] * cf.k_eta[j] + cf.k0[j]


@njit
def observer_gain_l(st, cf, j):
    """Current l of axis j: eq (14) (beta2 for the linear ESO)."""
    if cf.obs_kind == OBS_LINEAR:
        return cf.beta2[j]
    return st.eta[j] * cf.l_eta[j] + cf.l0[j]


@njit
def observer_clear(st):
    """Forget everything: uninitialised, w = eps = 0, gains back to their floor."""
    for j in range(3):
        st.w[j] = 0.0
        st.eps[j] = 0.0
        st.eta[j] = 0.0
    st.obs_init = False


@njit
def observer_start(st, omega, keep_gains):
    """Start from a measurement ``omega`` (3,) rad/s: w = eps = 0."""
    for j in range(3):
        st.oh[j] = omega[j]
        st.w[j] = 0.0
        st.eps[j] = 0.0
        if not keep_gains:
            st.eta[j] = 0.0
    st.obs_init = True


@njit
def observer_dead_zone(cf, j):
    """Eq (12)'s dead zone of axis j, rad/s: eta_bar, or (eta_bar_nm / (J k0))^2 (module docstring)."""
    m = cf.eta_bar_nm[j]
    if m > 0.0:
        x = m / (cf.J[j] * cf.k0[j])
        return x * x
    return cf.eta_bar[j]


@njit
def observer_update(st, cf, h, omega, f0):
    """Advance by ``h`` s to the measurement ``omega`` (3,) rad/s; ``f0`` (3,) rad/s^2 is
    eq (10)'s model part J^-1(-w x Jw + B u) over the step.  Updates oh, w, eta, eps."""
    for j in range(3):
        e = omega[j] - st.oh[j] - h * (f0[j] + st.w[j])       # prediction error
        if cf.obs_kind == OBS_LINEAR:
            b2 = cf.beta2[j]
            ep = e / (1.0 + h * cf.beta1[j] + h * h * b2)      # implicit Euler, new error
            st.w[j] += h * b2 * ep                             # w' = beta2 eps
        else:
            l = observer_gain_l(st, cf, j)  # noqa: E741
            ep, s = implicit_stw_step(e, h, observer_gain_k(st, cf, j), l)   # eq (10), implicit Euler
            st.w[j] += h * l * s                                # w' = l sign(eps)
            if abs(ep) > observer_dead_zone(cf, j):            # eq (12), erratum |eps_i|
                st.eta[j] = min(st.eta[j] + h * math.sqrt(abs(ep)) * cf.eta_rate[j], cf.eta_max[j])
            elif cf.eta_decay[j] > 0.0:                        # addition: back toward the floor
                st.eta[j] *= math.exp(-h * cf.eta_decay[j])
        st.oh[j] = omega[j] - ep
        st.eps[j] = ep


@njit
def _update_one(S, C, h, omega, f0):
    observer_update(S[0], C[0], h, omega, f0)


@njit
def _start_one(S, omega, keep_gains):
    observer_start(S[0], omega, keep_gains)


_STATE = record_dtype(STATE_FIELDS)
CONFIG_DTYPE = record_dtype(CONFIG_FIELDS)
#: The standalone :class:`ESO`'s constants: the observer's, plus the inertia J
#: (kg m^2) that a dead zone given as a torque needs (the detector's record has
#: the vehicle's J among its own fields).
_ESO_CONFIG = record_dtype(CONFIG_FIELDS, [("J", "f8", (3,))])


class ESO:
    """Three independent axes of an extended state observer, stepped by :func:`observer_update`.

    ``config`` is a :data:`CONFIG_FIELDS` dict (:meth:`ObserverGains.config`,
    :func:`fixed_config`, :func:`linear_config`).  State, all shape (3,), FRD
    body axes: ``omega_hat`` (rad/s), ``w`` (rad/s^2, the extended state),
    ``eta`` (adaptive state of eq 12), ``eps`` (rad/s, the last error);
    ``k`` and ``l`` are the current gains.  ``J`` (kg m^2) is the inertia a
    dead zone given as a torque is scaled by (1 when None).
    """

    def __init__(self, config: dict, J=None):
        self._c = new_record(_ESO_CONFIG, {**config, "J": np.ones(3) if J is None else J})
        self._s = new_record(_STATE)

    def _get(self, name):
        return self._s[name][0].copy()

    def _set(self, name, v):
        self._s[name][0] = v

    omega_hat = property(lambda s: s._get("oh"), lambda s, v: s._set("oh", v))
    w = property(lambda s: s._get("w"), lambda s, v: s._set("w", v))
    eta = property(lambda s: s._get("eta"), lambda s, v: s._set("eta", v))
    eps = property(lambda s: s._get("eps"), lambda s, v: s._set("eps", v))

    @property
    def initialised(self) -> bool:
        return bool(self._s["obs_init"][0])

    @property
    def k(self) -> np.ndarray:
        c = self._c[0]
        if c["obs_kind"] == OBS_LINEAR:
            return c["beta1"].copy()
        return self.eta * c["k_eta"] + c["k0"]

    @property
    def l(self) -> np.ndarray:  # noqa: E743
        c = self._c[0]
        if c["obs_kind"] == OBS_LINEAR:
            return c["beta2"].copy()
        return self.eta * c["l_eta"] + c["l0"]

    def reset(self, omega_rad_s: np.ndarray | None = None, keep_gains: bool = False) -> None:
        """Start again from a measurement (or uninitialised); ``w`` back to 0."""
        if omega_rad_s is None:
            self._s[0]["w"] = 0.0
            self._s[0]["eps"] = 0.0
            if not keep_gains:
                self._s[0]["eta"] = 0.0
            self._s["obs_init"][0] = False
        else:
            _start_one(self._s, np.asarray(omega_rad_s, dtype=float), keep_gains)

    def update(self, h: float, omega_rad_s: np.ndarray, f0: np.ndarray) -> np.ndarray:
        """Advance by ``h`` seconds to the new measurement; return the new error eps (3,).

        ``omega_rad_s`` (3,) is the measurement at the new time; ``f0`` (3,) is
        ``J^-1(-w x Jw + B u)`` in rad/s^2 over the step (eq 10's model part).
        """
        om = np.asarray(omega_rad_s, dtype=float)
        if not self.initialised:
            _start_one(self._s, om, True)
        else:
            _update_one(self._s, self._c, float(h), om, np.asarray(f0, dtype=float))
        return self.eps


class AdaptiveSTESO(ESO):
    """The paper's adaptive super-twisting ESO (eqs 10-14) with ``gains``."""

    name = "adaptive-stw"

    def __init__(self, gains: ObserverGains, J=None):
        self.gains = gains
        super().__init__(gains.config(), J)
