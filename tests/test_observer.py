"""The adaptive super-twisting ESO (eqs 10-14) at telemetry rates, with jitter: convergence, the
adaptation of eq (12) at mavfdi's gains (low in healthy flight, raised by a large mismatch,
bounded, decaying), the dead zone given as a torque, and the paper's printed gains."""

import numpy as np
import pytest

from mavfdi.observer import AdaptiveSTESO, ObserverGains, implicit_stw_step
from mavfdi.tuning import PAPER_GAINS, RANGES, Tuning

J450 = np.array([0.0165, 0.0165, 0.029])  # quad-x-450, kg m^2


def jittered_times(rate_hz, duration_s, seed, jitter=0.3):
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz * 1.5)
    dt = (1.0 / rate_hz) * rng.uniform(1 - jitter, 1 + jitter, n)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t[t <= duration_s]


def run(g_of_t, G_of_t, rate_hz, seed, duration_s=6.0, noise=0.0, tuning=None, J=J450):
    """Scalar plant per axis: omega' = f0 + g(t) with f0 = 0; G = integral of g.  Returns t, w, l, k."""
    obs = AdaptiveSTESO((tuning or Tuning()).observer_gains(), J)
    rng = np.random.default_rng(seed + 1)
    t = jittered_times(rate_hz, duration_s, seed)
    omega0 = np.array([0.4, -0.2, 0.1])
    w, ls, ks = [], [], []
    for i, ti in enumerate(t):
        meas = omega0 + G_of_t(ti) + noise * rng.standard_normal(3)
        if i == 0:
            obs.reset(meas)
        else:
            obs.update(ti - t[i - 1], meas, np.zeros(3))
        w.append(obs.w.copy())
        ls.append(obs.l.copy())
        ks.append(obs.k.copy())
    return t, np.array(w), np.array(ls), np.array(ks)


def floor_and_cap(tn=None):
    g = (tn or Tuning()).observer_gains()
    eta_max = (tn or Tuning()).eta_max
    return g.l(np.zeros(3)), g.k(np.zeros(3)), g.l(np.full(3, eta_max)), g.k(np.full(3, eta_max))


G_BIG = np.array([30.0, -25.0, 14.0])   # rad/s^2: torques above the dead zone on every axis
G_SMALL = np.array([2.0, -3.0, 0.5])    # rad/s^2: torques inside it (0.03-0.05 N m)


@pytest.mark.parametrize("rate_hz", [25, 50, 200, 1000])
def test_a_large_step_raises_the_gains_and_w_follows_at_once(rate_hz):
    t, w, ls, ks = run(lambda t: G_BIG, lambda t: G_BIG * t, rate_hz, seed=rate_hz)
    l0, k0, lmax, kmax = floor_and_cap()
    # the step drives eps out of the dead zone on the first step: l and k jump to their cap
    assert np.all(ls[1] > 0.99 * lmax) and np.all(ks[1] > 0.99 * kmax)
    # ... and w has followed within 0.05 s (l = 3000: 30 rad/s^2 in 0.01 s)
    i = np.searchsorted(t, 0.05)
    assert np.all(np.abs(w[i] - G_BIG) < 0.05 * np.abs(G_BIG)), w[i]
    # bounded: never above the cap; without noise the implicit scheme then holds w = g exactly
    assert np.all(ls <= lmax * (1 + 1e-9)) and np.all(ks <= kmax * (1 + 1e-9))
    assert np.all(np.abs(w[t > 1.0] - G_BIG) < 1e-6)


@pytest.mark.parametrize("rate_hz", [25, 50, 200, 1000])
def test_a_small_step_is_followed_at_the_floor_rate_without_raising_the_gains(rate_hz):
    """Inside the dead zone l stays at its floor (13.3 rad/s^3): w ramps to g at that rate."""
    t, w, ls, ks = run(lambda t: G_SMALL, lambda t: G_SMALL * t, rate_hz, seed=rate_hz, duration_s=3.0)
    l0, k0, _, _ = floor_and_cap()
    np.testing.assert_allclose(ls, np.broadcast_to(l0, ls.shape))
    np.testing.assert_allclose(ks, np.broadcast_to(k0, ks.shape))
    # |w'| <= l: after 0.1 s w has moved at most l0 * 0.1 (+ one step)
    i = np.searchsorted(t, 0.1)
    assert np.all(np.abs(w[i]) <= l0 * (t[i] + 1.0 / rate_hz) + 1e-9)
    late = t > 0.5          # 3 rad/s^2 at 13.3 rad/s^3: 0.23 s
    assert np.all(np.abs(w[late] - G_SMALL) < 0.02), np.abs(w[late] - G_SMALL).max(axis=0)


@pytest.mark.parametrize("rate_hz", [25, 50, 200, 1000])
def test_tracks_a_slow_ramp_below_the_floor(rate_hz):
    slope = np.array([3.0, -2.0, 1.0])  # rad/s^3, below l's floor
    g = lambda t: 1.0 + slope * t               # noqa: E731
    G = lambda t: t + 0.5 * slope * t * t       # noqa: E731
    t, w, _, _ = run(g, G, rate_hz, seed=7 * rate_hz)
    late = t > 2.0
    err = np.abs(w[late] - np.array([g(x) for x in t[late]])).max(axis=0)
    # The lag of a sampled ramp is below one step of it (slope * dt).
    assert np.all(err < np.abs(slope) / rate_hz + 0.005), err


@pytest.mark.parametrize("rate_hz, sigma", [(25, 0.01), (50, 0.01), (200, 0.005), (200, 0.002), (1000, 0.001)])
def test_gyro_noise_leaves_the_gains_at_their_floor_and_w_smooth(rate_hz, sigma):
    """k >> sqrt(l) squashes noise in eps under the dead zone while its finite difference stays
    under the dead zone's torque (4 sqrt(2) sigma rate < eta_bar_nm / J, Tuning.eta_bar_nm);
    w then moves at most l0 per second."""
    t, w, ls, _ = run(lambda t: G_SMALL, lambda t: G_SMALL * t, rate_hz, seed=3, noise=sigma, duration_s=8.0)
    l0, _, _, _ = floor_and_cap()
    np.testing.assert_allclose(ls, np.broadcast_to(l0, ls.shape))
    late = t > 3.0
    assert np.all(np.abs(w[late].mean(axis=0) - G_SMALL) < 0.3)
    assert np.all(w[late].std(axis=0) < 0.3)
    assert np.all(np.abs(np.diff(w, axis=0)) <= l0 * np.diff(t)[:, None] * (1 + 1e-9) + 1e-12)


def test_noise_beyond_the_documented_limit_raises_the_gains_and_w_still_converges():
    """At 1 kHz with 0.01 rad/s the noise's finite difference passes the dead zone (the limit in
    Tuning.eta_bar_nm): the observer runs at high gain, like a finite difference, and stays right."""
    t, w, ls, _ = run(lambda t: G_SMALL, lambda t: G_SMALL * t, 1000, seed=3, noise=0.01, duration_s=4.0)
    assert np.all(ls.max(axis=0) > 1000)
    late = t > 1.0
    assert np.all(np.abs(w[late].mean(axis=0) - G_SMALL) < 0.5)


def test_decay_brings_the_gains_back_and_zero_decay_is_the_papers_growing_only_gain():
    """After a transient eta decays at eta_decay_per_s inside the dead zone; with 0 (the paper) it
    only grows."""
    step = lambda t: G_BIG * (t >= 1.0)                       # noqa: E731
    ramp = lambda t: G_BIG * max(t - 1.0, 0.0)                # noqa: E731
    t, _, ls, _ = run(step, ramp, 200, seed=5, duration_s=12.0)
    l0, _, lmax, _ = floor_and_cap()
    i = np.searchsorted(t, 11.0)
    rate = Tuning().eta_decay_per_s
    expect = l0 + (lmax - l0) * np.exp(-rate * (t[i] - t[np.searchsorted(t, 1.0) + 1]))
    np.testing.assert_allclose(ls[i], expect, rtol=0.02)
    assert np.all(np.diff(ls[t > 1.1], axis=0) <= 1e-9)
    tn = Tuning().with_(eta_decay_per_s=0.0)
    t, _, ls, _ = run(step, ramp, 200, seed=5, duration_s=12.0, tuning=tn)
    assert np.all(np.diff(ls, axis=0) >= -1e-12)
    assert np.all(ls[-1] > 0.99 * lmax)


def test_the_dead_zone_is_a_torque_scaled_by_the_inertia():
    """eta_bar_i = (eta_bar_nm / (J_i k0))^2: the same torque leaves it on a light and a heavy vehicle."""
    tn = Tuning()
    k0 = tn.observer_gains().k(np.zeros(3))
    np.testing.assert_allclose(tn.dead_zone(J450), (tn.eta_bar_nm / (J450 * k0)) ** 2)
    # a torque of 0.3 N m (above 0.23) raises the gains; 0.15 N m does not, whatever the inertia
    for J in (J450, np.array([0.081, 0.081, 0.142])):
        for torque, raised in ((0.3, True), (0.15, False)):
            g = np.full(3, torque) / J
            _, _, ls, _ = run(lambda t: g, lambda t: g * t, 200, seed=2, duration_s=1.0, J=J)  # noqa: B023
            assert (ls[-1] > 100).tolist() == [raised] * 3, (J, torque, ls[-1])
    # eta_bar_nm = 0: the dead zone is eta_bar in rad/s, as printed in the paper
    zero = Tuning().with_(eta_bar_nm=0.0)
    np.testing.assert_allclose(zero.dead_zone(J450), zero.eta_bar)


def test_paper_gains_are_the_printed_ones_and_raise_k_not_l():
    tn = Tuning().paper_gains()
    assert (tn.delta, tn.lam, tn.eta_decay_per_s, tn.eta_bar_nm) == (0.01, 10.0, 0.0, 0.0)
    assert tn.eta_bar == pytest.approx(0.02)
    assert set(PAPER_GAINS) <= set(RANGES)
    g = tn.observer_gains()
    assert g.l(np.zeros(3))[0] == pytest.approx(5.0, rel=1e-3)
    eta = np.full(3, 100.0)
    # dk/dl = 1/delta: the adaptation of eqs (13)-(14) mostly raises k
    assert (g.k(eta) - g.k(np.zeros(3)))[0] == pytest.approx(100 * (g.l(eta) - g.l(np.zeros(3)))[0])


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


def test_gains_follow_eqs_13_14_and_only_grow_without_decay():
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


def test_default_floors_and_caps_are_the_documented_ones():
    l0, k0, lmax, kmax = floor_and_cap()
    assert l0[0] == pytest.approx(13.33, abs=0.01) and k0[0] == pytest.approx(1333, rel=1e-3)
    assert lmax[0] == pytest.approx(3000, rel=1e-3) and kmax[0] == pytest.approx(3.0e5, rel=1e-3)
    assert Tuning().dead_zone(J450)[0] == pytest.approx((0.23 / 0.0165 / k0[0]) ** 2)
