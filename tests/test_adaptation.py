"""The adaptation of eqs (12)-(14) through the whole pipeline (issue 14).

With mavfdi's tuning the adaptive observer's gains sit at their floor in healthy flight (the
observer smooths w itself), rise, k and l alike, when a loss drives eps out of the dead zone,
stay bounded by the cap, and come back down slowly.  The same in the paper's open-loop cases,
whose gains are the `mavfdi paper` Fig 3 panels.
"""

from dataclasses import replace

import numpy as np
import pytest

from mavfdi.isolation import STATUS_CODES, Status
from mavfdi.monitor import Detector
from mavfdi.paper import CASES, ONSET_S, run_case
from mavfdi.samples import SampleArrays
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

FAULT = STATUS_CODES[Status.FAULT]
ALARMS = [STATUS_CODES[s] for s in (Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS)]


def gains():
    tn = Tuning()
    g = tn.observer_gains()
    z, top = np.zeros(3), np.full(3, tn.eta_max)
    return g.l(z)[0], g.k(z)[0], g.l(top)[0], g.k(top)[0]


def history(frame, rates, duration, **cfg):
    veh = replace(load_vehicle(frame), time_constant_s=0.02)
    r = simulate_flight(veh, SimConfig(**cfg), duration_s=duration, gyro_rate_hz=rates[0], servo_rate_hz=rates[1])
    det = Detector(veh).run_arrays(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo))
    return det.history.arrays()


@pytest.mark.parametrize("frame, rotor, rates", [("quad-x-450", 2, (50.0, 25.0)), ("quad-plus-450", 3, (200.0, 50.0)),
                                                 ("quad-x-450", 4, (25.0, 10.0))])
def test_after_a_loss_k_and_l_rise_and_stay_bounded(frame, rotor, rates):
    onset = 8.0
    h = history(frame, rates, 14.0, fault_rotor=rotor, fault_f=0.5, fault_onset_s=onset, seed=21,
                manoeuvre="moderate", disturbance_nm=0.08)
    t, k, l = h["t_s"], h["k"], h["l"]
    l0, k0, lmax, kmax = gains()
    before, after = t < onset, (t >= onset) & (t < onset + 0.2)
    # healthy: every axis at its floor (the observer smooths w itself)
    np.testing.assert_allclose(l[before], l0, rtol=1e-6)
    np.testing.assert_allclose(k[before], k0, rtol=1e-6)
    # the loss: within 0.2 s (5 samples at 25 Hz) k and l rise by more than 100x on an axis the
    # rotor acts on
    assert l[after][:, :2].max() > 100 * l0 and k[after][:, :2].max() > 100 * k0
    axis = int(np.argmax(l[after][:, :2].max(axis=0)))
    assert k[after][:, axis].max() > 100 * k0
    # ... and stay bounded by the cap, coming down (decay) but still high while the fault lasts
    assert l.max() <= lmax * (1 + 1e-9) and k.max() <= kmax * (1 + 1e-9)
    late = t > onset + 1.0
    assert np.all(np.diff(l[late][:, axis]) <= 1e-9)
    assert l[late][-1, axis] > 0.5 * lmax
    # the detector declares the right rotor quickly
    hit = np.flatnonzero((h["status"] == FAULT) & (t >= onset))
    assert hit.size and t[hit[0]] - onset < 0.3 and h["rotor"][hit[0]] == rotor


@pytest.mark.parametrize("rates, manoeuvre", [((200.0, 50.0), "aggressive"), ((50.0, 25.0), "moderate"),
                                              ((25.0, 10.0), "hover")])
def test_healthy_flight_keeps_the_gains_at_their_floor(rates, manoeuvre):
    h = history("quad-x-450", rates, 60.0, seed=5, manoeuvre=manoeuvre, disturbance_nm=0.1, gyro_noise_rad_s=0.005)
    l0, k0, _, _ = gains()
    run = h["t_s"] > 0.5
    np.testing.assert_allclose(h["l"][run], l0, rtol=1e-6)
    np.testing.assert_allclose(h["k"][run], k0, rtol=1e-6)
    assert not np.isin(h["status"], ALARMS).any()


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_paper_cases_fig3_gains_rise_at_the_onset_on_the_faulted_axis(case):
    """The `mavfdi paper` Fig 3 panels: floor before 4 s, a rise at 4 s on the axis the rotor acts
    on (rotors 1, 3: pitch; 2, 4: roll), bounded, the other axes untouched."""
    h = run_case(case, seed=1)["history"]
    t, k, l = h["t_s"], h["k"], h["l"]
    l0, k0, lmax, kmax = gains()
    axis = 1 if case.rotor in (1, 3) else 0
    before = t < ONSET_S
    np.testing.assert_allclose(l[before], l0, rtol=1e-6)
    np.testing.assert_allclose(k[before], k0, rtol=1e-6)
    soon = (t >= ONSET_S) & (t < ONSET_S + 0.05)
    assert l[soon][:, axis].max() > 0.99 * lmax and k[soon][:, axis].max() > 0.99 * kmax
    assert l.max() <= lmax * (1 + 1e-9) and k.max() <= kmax * (1 + 1e-9)
    others = [j for j in range(3) if j != axis]
    np.testing.assert_allclose(l[:, others], l0, rtol=1e-6)
