"""Total losses: one rotor at f = 0, the controller saturating its neighbours, the
rotor named (not "ambiguous") and f-hat near 0 within 0.5 s; through .bin and .tlog."""

import numpy as np
import pytest

from tests.support.flight_logs import alarms_before, bin_flight, first_alarm, tlog_flight
from mavfdi.isolation import STATUS_CODES, Isolator, Status
from mavfdi.monitor import Detector
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.plant import SimConfig
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

FAULT = STATUS_CODES[Status.FAULT]
ONSET = 6.0


@pytest.mark.parametrize("fmt", ["bin", "tlog"])
@pytest.mark.parametrize("mixer", ["ardupilot", "saturating"])
@pytest.mark.parametrize("frame", ["quad-x-450", "hexa-x"])
def test_total_loss_is_named_and_sized_within_half_a_second(tmp_path, frame, mixer, fmt):
    v = frame_vehicle(frame)
    worst = 0.0
    for rotor in range(1, v.n_motors + 1):
        cfg = SimConfig(fault_rotor=rotor, fault_f=0.0, fault_onset_s=ONSET, seed=10 * rotor + 1, mixer=mixer)
        if fmt == "bin":
            d, onset = bin_flight(tmp_path, v, cfg, 8.0, name=f"m{rotor}.bin")
        else:
            d, onset, _ = tlog_flight(tmp_path, v, cfg, 8.0, name=f"m{rotor}.tlog")
        det = Detector(d.vehicle).run_arrays(d.arrays)
        h = det.history.arrays()
        dt, status, named = first_alarm(h, onset)
        assert (status, named) == (FAULT, rotor) and dt < 0.3
        assert alarms_before(h, onset) == 0
        t = h["t_s"] - onset
        ok = (h["status"] == FAULT) & (h["rotor"] == rotor) & (h["f_hat"][:, rotor - 1] <= 0.05) & (t >= 0)
        assert ok.any() and t[ok][0] <= 0.5, (rotor, t[ok][:1])
        worst = max(worst, t[ok][0])
        # the operator reads it too: a CRITICAL naming the rotor with f <= 0.05 (as its text
        # shows it) within 0.5 s, and no CRITICAL that reads as the one before it
        crit = [a for a in det.alerts if a.t_s >= onset and a.severity == "CRITICAL"]
        assert all(a.rotor == rotor for a in crit)
        assert all(a.text != b.text for a, b in zip(crit, crit[1:])), [a.text for a in crit]
        assert any(a.f is not None and round(a.f, 2) <= 0.05 and a.t_s - onset <= 0.5 for a in crit), crit
    print(f"{frame} {mixer} {fmt}: f-hat <= 0.05 by {worst:.3f} s at the latest")


def test_octa_total_loss_is_named_not_ambiguous():
    from mavfdi.sim.plant import simulate_flight
    from mavfdi.samples import SampleArrays
    v = frame_vehicle("octa-x")
    for rotor in range(1, 9):
        r = simulate_flight(v, SimConfig(fault_rotor=rotor, fault_f=0.0, fault_onset_s=ONSET, seed=10 * rotor + 1),
                            8.0, 200.0, 50.0)
        det = Detector(v).run_arrays(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo))
        h = det.history.arrays()
        assert first_alarm(h, ONSET)[1:] == (FAULT, rotor)
        assert not np.any(h["status"] == STATUS_CODES[Status.AMBIGUOUS])


def test_ambiguity_needs_the_data_to_not_tell_the_rotors_apart():
    """Rear rotors of a QUAD X share the pitch row; with roll and yaw variances inflated by a
    manoeuvre the chi^2 ratio calls a total loss on rotor 4 'ambiguous' with rotor 2.  The
    residual's roll sign still tells them apart while the inflation is moderate (margin
    >> 5 sigmas): named.  When it truly cannot tell (roll and yaw drowned), ambiguous."""
    v = load_vehicle("quad-x-450")

    def run(margin, inflation):
        iso = Isolator(v, Tuning().with_(ambiguity_margin_z=margin))
        u = np.full(4, v.hover_omega2())
        rng = np.random.default_rng(0)
        dt = 0.005
        for _ in range(int(3.5 / dt)):
            iso.update(dt, rng.normal(0, 0.002, 3), u, np.zeros(3), np.zeros(3))
        theta = np.array([0.0, 0.0, 0.0, 1.0])
        man = np.array([inflation, 0.0, inflation])     # manoeuvre torque on roll and yaw, N m
        for _ in range(int(1.0 / dt)):   # past persist_s + ambiguity_wait_s
            res = iso.update(dt, -v.B @ (theta * u) + rng.normal(0, 0.002, 3), u, man, man)
        return res

    assert run(1000.0, 0.2).status == Status.AMBIGUOUS          # the ratio alone
    r = run(5.0, 0.2)
    assert r.status == Status.FAULT and r.rotor == 3             # the default margin names rotor 4
    r = run(5.0, 50.0)
    assert r.status == Status.AMBIGUOUS and {r.rotor, r.alt_rotor} == {3, 1}
