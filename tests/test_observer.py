"""The adaptive super-twisting ESO (eqs 10-14) converges at telemetry rates, with jitter."""

import numpy as np
import pytest

from mavfdi.observer import AdaptiveSTESO, ObserverGains, implicit_stw_step
from mavfdi.tuning import Tuning


def jittered_times(rate_hz, duration_s, seed, jitter=0.3):
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz * 1.5)
    dt = (1.0 / rate_hz) * rng.uniform(1 - jitter, 1 + jitter, n)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t[t <= duration_s]


def run(g_of_t, G_of_t, rate_hz, seed, duration_s=6.0, noise=0.0):
    """Scalar plant per axis: omega' = f0 + g(t) with f0 = 0; G = integral of g."""
    obs = AdaptiveSTESO(Tuning().observer_gains())
    rng = np.random.default_rng(seed + 1)
    t = jittered_times(rate_hz, duration_s, seed)
    omega0 = np.array([0.4, -0.2, 0.1])
    w = []
    for i, ti in enumerate(t):
        meas = omega0 + G_of_t(ti) + noise * rng.standard_normal(3)
        if i == 0:
            obs.reset(meas)
        else:
            obs.update(ti - t[i - 1], meas, np.zeros(3))
        w.append(obs.w.copy())
    return t, np.array(w)


G_CONST = np.array([5.0, -8.0, 2.0])  # rad/s^2


@pytest.mark.parametrize("rate_hz", [25, 50, 200, 1000])
def test_converges_on_constant_disturbance(rate_hz):
    t, w = run(lambda t: G_CONST, lambda t: G_CONST * t, rate_hz, seed=rate_hz)
    late = t > 2.0
    # l's floor is ~lambda/2 = 500 rad/s^3: an 8 rad/s^2 step closes in ~0.02 s, and
    # without noise the implicit scheme then holds eps = 0 and w = g exactly.
    err = np.abs(w[late] - G_CONST).max(axis=0)
    assert np.all(err < 1e-3), err


@pytest.mark.parametrize("rate_hz", [25, 50, 200, 1000])
def test_tracks_ramped_disturbance(rate_hz):
    slope = np.array([3.0, -2.0, 1.0])  # rad/s^3, below l's floor
    g = lambda t: 1.0 + slope * t               # noqa: E731
    G = lambda t: t + 0.5 * slope * t * t       # noqa: E731
    t, w = run(g, G, rate_hz, seed=7 * rate_hz)
    late = t > 2.0
    err = np.abs(w[late] - np.array([g(x) for x in t[late]])).max(axis=0)
    # The lag of a sampled ramp is below one step of it (slope * dt).
    assert np.all(err < np.abs(slope) / rate_hz + 0.005), err


@pytest.mark.parametrize("rate_hz", [25, 200])
def test_noise_does_not_grow_the_gains_and_w_stays_quiet(rate_hz):
    sigma = Tuning().gyro_noise_rad_s
    t, w = run(lambda t: G_CONST, lambda t: G_CONST * t, rate_hz, seed=3, noise=sigma, duration_s=8.0)
    late = t > 3.0
    assert np.all(np.abs(w[late].mean(axis=0) - G_CONST) < 0.3)
    # l's floor (~lambda/2 = 500) lets w follow the noise more at high rates; the
    # isolation stage averages it (f_tau_s, f_slow_tau_s).
    assert np.all(w[late].std(axis=0) < 2.0)


def test_vectorised_step_matches_scalar_reference():
    rng = np.random.default_rng(0)
    gains = ObserverGains.make(0.01, 80.0, 0.02)
    for _ in range(200):
        h = rng.uniform(1e-4, 0.05)
        obs = AdaptiveSTESO(gains)
        obs.reset(rng.normal(size=3))
        obs.w = rng.normal(size=3)
        obs.eta = rng.uniform(0, 50, 3)
        k, l = obs.k.copy(), obs.l.copy()
        om0, w0 = obs.omega_hat.copy(), obs.w.copy()
        meas, f0 = rng.normal(size=3), rng.normal(size=3)
        eps = obs.update(h, meas, f0)
        for j in range(3):
            e = meas[j] - om0[j] - h * (f0[j] + w0[j])
            ref_eps, s = implicit_stw_step(e, h, k[j], l[j])
            assert eps[j] == pytest.approx(ref_eps, abs=1e-12)
            assert obs.w[j] == pytest.approx(w0[j] + h * l[j] * s, abs=1e-12)
            # the implicit equation holds: eps + h k |eps|^.5 s + h^2 l s = e
            assert ref_eps + h * k[j] * abs(ref_eps) ** 0.5 * s + h * h * l[j] * s == pytest.approx(e, abs=1e-12)


def test_gains_follow_eqs_13_14_and_only_grow():
    g = ObserverGains.make(0.01, 10.0, 0.0)
    eta = np.array([0.0, 1.0, 100.0])
    np.testing.assert_allclose(g.k(eta), eta / (2 * 0.01 * 10) + 8 * 0.01**3 / 10 + 2 * 0.01)
    np.testing.assert_allclose(g.l(eta), eta / 20 + 8 * 0.01**4 / 10 + 5 + 4 * 0.01**2)
    obs = AdaptiveSTESO(g)
    obs.reset(np.zeros(3))
    last = obs.eta.copy()
    rng = np.random.default_rng(1)
    for _ in range(100):
        obs.update(0.01, rng.normal(size=3), np.zeros(3))
        assert np.all(obs.eta >= last)
        last = obs.eta.copy()
