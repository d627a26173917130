"""The benchmark's baseline observers converge at telemetry rates and match their references."""

import numpy as np
import pytest

from mavfdi.baselines import FixedSTESO, LinearESO
from mavfdi.observer import AdaptiveSTESO, ObserverGains, implicit_stw_step

G_CONST = np.array([5.0, -8.0, 2.0])  # rad/s^2


def run(obs, rate_hz, seed, duration_s=6.0, noise=0.0, jitter=0.3):
    """Scalar plant per axis omega' = g (f0 = 0), jittered sample times; returns t, w history."""
    rng = np.random.default_rng(seed)
    dt = (1.0 / rate_hz) * rng.uniform(1 - jitter, 1 + jitter, int(duration_s * rate_hz * 1.5))
    t = np.concatenate([[0.0], np.cumsum(dt)])
    t = t[t <= duration_s]
    omega0 = np.array([0.4, -0.2, 0.1])
    ws = []
    for i, ti in enumerate(t):
        meas = omega0 + G_CONST * ti + noise * rng.standard_normal(3)
        if i == 0:
            obs.reset(meas)
        else:
            obs.update(ti - t[i - 1], meas, np.zeros(3))
        ws.append(obs.w.copy())
    return t, np.array(ws)


@pytest.mark.parametrize("rate_hz", [25, 50, 200])
@pytest.mark.parametrize("make", [lambda: LinearESO(20.0), lambda: FixedSTESO.levant(400.0)],
                         ids=["linear", "fixed-stw"])
def test_converges_on_constant_disturbance(make, rate_hz):
    t, w = run(make(), rate_hz, seed=rate_hz)
    late = w[t > 3.0]
    # w -> g: within 1 % of the 8 rad/s^2 largest component after 3 s
    assert np.max(np.abs(late - G_CONST)) < 0.08


def test_linear_eso_stable_at_25hz_with_huge_bandwidth():
    # backward Euler is A-stable: omega_o h = 40 would diverge with explicit Euler
    t, w = run(LinearESO(1000.0), 25, seed=3)
    assert np.all(np.isfinite(w))
    assert np.max(np.abs(w[t > 1.0] - G_CONST)) < 1e-6


def test_linear_eso_bandwidth_sets_speed():
    # two poles at -omega_o: after 5 time constants the step error is < 5 %
    for wo in (5.0, 20.0):
        t, w = run(LinearESO(wo), 200, seed=1, jitter=0.0)
        i = np.searchsorted(t, 7.0 / wo)
        assert np.max(np.abs(w[i] - G_CONST) / np.abs(G_CONST)) < 0.05
        j = np.searchsorted(t, 0.5 / wo)
        assert np.max(np.abs(w[j] - G_CONST) / np.abs(G_CONST)) > 0.5


def test_fixed_stw_is_the_adaptive_observer_with_adaptation_off():
    g = ObserverGains.make(delta=0.3, lam=50.0, eta_bar=np.inf)
    k0, l0 = g.k(np.zeros(3)), g.l(np.zeros(3))
    a, b = AdaptiveSTESO(g), FixedSTESO(k0, l0)
    ta, wa = run(a, 50, seed=7, noise=0.01)
    tb, wb = run(b, 50, seed=7, noise=0.01)
    np.testing.assert_allclose(wb, wa, rtol=0, atol=1e-12)
    assert np.all(a.eta == 0)


def test_fixed_stw_matches_scalar_reference():
    obs = FixedSTESO(k=np.array([0.5, 2.0, 8.0]), l=np.array([10.0, 40.0, 90.0]))
    obs.reset(np.zeros(3))
    rng = np.random.default_rng(5)
    w_ref = np.zeros(3)
    oh_ref = np.zeros(3)
    for _ in range(200):
        h = rng.uniform(0.01, 0.05)
        meas, f0 = rng.normal(size=3), rng.normal(size=3)
        e = meas - oh_ref - h * (f0 + w_ref)
        for i in range(3):
            eps, s = implicit_stw_step(e[i], h, obs.k[i], obs.l[i])
            oh_ref[i] = meas[i] - eps
            w_ref[i] += h * obs.l[i] * s
        obs.update(h, meas, f0)
        np.testing.assert_allclose(obs.w, w_ref, atol=1e-12)
        np.testing.assert_allclose(obs.omega_hat, oh_ref, atol=1e-12)


def test_reset_and_uninitialised_start():
    obs = LinearESO(10.0)
    assert not obs.initialised
    eps = obs.update(0.02, np.ones(3), np.zeros(3))   # first call initialises
    assert obs.initialised and np.all(eps == 0) and np.all(obs.omega_hat == 1.0)
    obs.update(0.02, 2 * np.ones(3), np.zeros(3))
    assert np.all(obs.w != 0)
    obs.reset(None)
    assert not obs.initialised and np.all(obs.w == 0)
