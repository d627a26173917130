"""Isolation names the single faulty rotor in + and X frames, and sizes the loss."""

import numpy as np
import pytest

from mavfdi.isolation import STATUS_CODES, Isolator, Status, pair_estimate, single_rotor_fit
from mavfdi.monitor import Detector
from mavfdi.paper import PaperCase, simulate_open_loop
from mavfdi.samples import GyroSample, ServoSample
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

from .support.flights import NO_DRIFT

ONSET = 4.0


def detect(vehicle, rotor, f, *, rate_hz=200.0, duration_s=5.0, seed=0, disturbance_nm=0.03):
    case = PaperCase("t", rotor, f, "")
    t, omega, u = simulate_open_loop(vehicle, case, seed, rate_hz, duration_s, disturbance_nm=disturbance_nm)
    pwm = np.zeros(16)
    pwm[vehicle.servo_channels] = vehicle.omega2_to_pwm(u)
    det = Detector(vehicle, Tuning())
    for i, (ti, om) in enumerate(zip(t, omega)):
        if i % 4 == 0:
            det.feed(ServoSample(float(ti), pwm))
        det.feed(GyroSample(float(ti), om))
    return det, det.history.arrays()


@pytest.mark.parametrize("name", ["quad-plus-450", "quad-x-450"])
@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_names_the_single_faulty_rotor(name, rotor):
    v = load_vehicle(name)
    det, h = detect(v, rotor, 0.6, seed=rotor)
    t = h["t_s"]
    alarm = np.isin(h["status"], [STATUS_CODES[s] for s in (Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS)])
    assert not alarm[t < ONSET].any()
    fault = h["status"] == STATUS_CODES[Status.FAULT]
    assert fault[t > ONSET + 0.4].all()
    assert set(h["rotor"][fault]) == {rotor}
    last = h["f_hat"][t > ONSET + 0.5].mean(axis=0)
    assert last[rotor - 1] == pytest.approx(0.6, abs=0.05)
    # the other rotors stay near 1 (no loss is attributed to them); the pair
    # partner's estimate leans on the yaw row, the noisiest (eq 26's bound).
    others = [j for j in range(4) if j != rotor - 1]
    assert np.all(last[others] > 0.95), last
    crit = [a for a in det.alerts if a.severity == "CRITICAL"]
    assert crit and all(a.rotor == rotor for a in crit)
    assert crit[0].t_s - ONSET < 0.3


def test_healthy_flight_raises_nothing():
    v = load_vehicle("quad-x-450")
    det, h = detect(v, 1, 1.0, duration_s=8.0, disturbance_nm=0.05)
    assert set(h["status"][h["t_s"] > 3.1]) == {STATUS_CODES[Status.HEALTHY]}
    assert det.alerts == []


def test_paper_pair_estimate_eq25_recovers_a_pair_fault():
    v = load_vehicle("paper")
    u = np.full(4, v.hover_omega2())
    theta = np.array([0.0, 0.3, 0.0, 0.0])       # f2 = 0.7
    Jw = -v.B @ (theta * u)                        # eq (21) without disturbance
    np.testing.assert_allclose(pair_estimate(v.B, u, Jw, (1, 3)), [0.7, 1.0], atol=1e-12)


def test_two_rotors_with_the_same_column_are_ambiguous():
    # A coaxial-like layout: motors 1 and 5 share position and spin, so no data can tell them apart.
    from mavfdi.vehicle import Motor, Vehicle
    base = load_vehicle("quad-x-450")
    motors = base.motors + (Motor(base.motors[0].x_m, base.motors[0].y_m, base.motors[0].spin, 5),)
    v = Vehicle(**{**base.__dict__, "motors": motors, "name": "five"})
    iso = Isolator(v, Tuning())
    u = np.full(5, v.hover_omega2())
    rng = np.random.default_rng(0)
    dt = 0.005
    for _ in range(int(3.5 / dt)):                  # settle + learn on a healthy residual
        iso.update(dt, rng.normal(0, 0.002, 3), u, np.zeros(3), np.zeros(3))
    theta = np.zeros(5)
    theta[0] = 0.4
    statuses = []
    for _ in range(int(1.0 / dt)):
        res = iso.update(dt, -v.B @ (theta * u) + rng.normal(0, 0.002, 3), u, v.B @ (theta * u), np.zeros(3))
        statuses.append(res.status)
    # "suspect" while it waits ambiguity_wait_s for the data to name one, then "ambiguous"
    first = statuses.index(Status.AMBIGUOUS)
    assert Status.SUSPECT in statuses[:first] and Status.FAULT not in statuses
    assert first * dt >= Tuning().persist_s + Tuning().ambiguity_wait_s
    assert res.status == Status.AMBIGUOUS
    assert {res.rotor, res.alt_rotor} == {0, 4}


def test_single_rotor_fit_sign_picks_the_rotor_not_the_pair():
    v = load_vehicle("paper")
    u = np.full(4, v.hover_omega2())
    C = v.B * u
    r = -C[:, 3] * 0.25                              # rotor 4 lost 25 %
    theta, chi2 = single_rotor_fit(C, r, np.ones(3) / 0.01**2)
    assert int(np.argmax(chi2)) == 3
    assert theta[3] == pytest.approx(0.25)
    assert theta[1] < 0 and chi2[1] == 0             # its pair partner pushes the other way


def _alarm_onsets(veh, arrays, tuning):
    from mavfdi.bench import _AMBIG, _FAULT
    h = Detector(veh, tuning).run_arrays(arrays).history.arrays()
    alarm = (h["status"] == _FAULT) | (h["status"] == _AMBIG)
    return h["t_s"][alarm & ~np.r_[False, alarm[:-1]]]


def _held_alarm_and_a_loss_found(sc, off: Tuning, rotor: int, f: float, later_s: float) -> np.ndarray:
    """The fault-free flight ``sc`` raises an alarm with ``off`` and none as shipped; the same
    conditions with a loss of ``rotor`` at 40 s: found as shipped, at most ``later_s`` after
    ``off`` finds it.  Returns the alarm onsets with ``off``."""
    from dataclasses import replace

    from mavfdi.bench import simulate
    veh, arrays = simulate(sc)
    t_alarm = _alarm_onsets(veh, arrays, off)
    assert len(t_alarm) and not len(_alarm_onsets(veh, arrays, Tuning())), t_alarm
    veh, arrays = simulate(replace(sc, rotor=rotor, f=f, onset_s=40.0, duration_s=50.0))
    t_off, t_on = (_alarm_onsets(veh, arrays, tn) for tn in (off, Tuning()))
    assert len(t_on) and t_on[0] >= 40.0
    assert t_on[0] - t_off[0] <= later_s
    return t_alarm


def test_a_dropped_servo_sample_holds_the_test_and_a_loss_is_still_found():
    """Aggressive flight at 25/10 Hz with 5 % of the packets lost: when a SERVO_OUTPUT_RAW
    is missing, the model runs on a command two intervals old, and in a hard manoeuvre
    the residual that leaves held long enough to be declared a loss of motor 3 (a false
    alarm of bench's 10 h set, seed 13).  Holding the persistence while the command is
    stale (Tuning.servo_gap_factor) removes it, and a real loss in the same conditions is
    found as fast as before."""
    from mavfdi.bench import make_scenarios
    sc = next(s for s in make_scenarios(13, long=True) if s.seed == 13000339)
    assert (sc.gyro_hz, sc.servo_hz, sc.loss, sc.manoeuvre, sc.rotor) == (25.0, 10.0, 0.05, "aggressive", None)
    t_alarm = _held_alarm_and_a_loss_found(sc, Tuning(servo_gap_factor=0.0, **NO_DRIFT), rotor=2, f=0.6, later_s=0.05)
    assert len(t_alarm) == 1


def test_a_manoeuvre_does_not_swing_the_reported_loss_of_a_standing_fault():
    """A 50 % loss of motor 2 on a QUAD + in aggressive flight at 200/50 Hz (bench's full
    set, seed 5): the manoeuvre's model error parts the fast loss estimate from the slow,
    reported one for a few f_tau_s.  Restarting the slow average on every such
    disagreement (f_change_hold_s = 0) copied the swing into f-hat (+-0.1 for ~0.3 s);
    in a standing fault only a disagreement held for f_change_hold_s restarts it."""
    from mavfdi.bench import make_scenarios, simulate
    sc = next(s for s in make_scenarios(5) if s.seed == 5000096)
    assert (sc.frame, sc.rotor, sc.f, sc.manoeuvre, sc.gyro_hz) == ("quad-plus-450", 2, 0.5, "aggressive", 200.0)
    veh, arrays = simulate(sc)

    def late_error(tuning):
        h = Detector(veh, tuning).run_arrays(arrays).history.arrays()
        late = h["t_s"] >= sc.onset_s + 1.0
        assert (h["rotor"][late] == sc.rotor).all()
        return np.abs(h["f_hat"][late, sc.rotor - 1] - sc.f)

    held, restarted = late_error(Tuning()), late_error(Tuning(f_change_hold_s=0.0))
    assert restarted.max() > 0.065      # 0.109 with a constant trim, 0.072 with it scaled by thrust
    assert held.max() < 0.05 and np.percentile(held, 95) < 0.035


def test_strong_evidence_is_declared_sooner_and_weak_evidence_waits_the_whole_hold():
    """The persistence counts z / threshold times real time, up to persist_rate_max: a 50 %
    loss (z far over its threshold) is declared ~persist_s / persist_rate_max after the
    test first trips; with persist_rate_max = 1 it waits the whole persist_s."""
    v = load_vehicle("quad-x-450")

    def suspect_to_fault(tuning):
        case = PaperCase("t", 1, 0.5, "")
        t, omega, u = simulate_open_loop(v, case, 3, 200.0, 5.0, disturbance_nm=0.03)
        pwm = np.zeros(16)
        pwm[v.servo_channels] = v.omega2_to_pwm(u)
        det = Detector(v, tuning)
        for i, (ti, om) in enumerate(zip(t, omega)):
            if i % 4 == 0:
                det.feed(ServoSample(float(ti), pwm))
            det.feed(GyroSample(float(ti), om))
        h = det.history.arrays()
        st, ts = h["status"], h["t_s"]
        first = np.flatnonzero(st == STATUS_CODES[Status.SUSPECT])[0]
        fault = np.flatnonzero(st == STATUS_CODES[Status.FAULT])[0]
        assert ts[first] >= ONSET
        return ts[fault] - ts[first]

    dt = 1.0 / 200.0
    tn = Tuning()
    fixed = suspect_to_fault(Tuning(persist_rate_max=1.0))
    fast = suspect_to_fault(tn)
    assert fixed >= tn.persist_s - dt
    assert tn.persist_s / tn.persist_rate_max - dt <= fast < fixed - 2 * dt


def test_the_adaptive_gains_rise_at_a_fault_and_stay_bounded_and_l_barely_moves():
    """The pipeline check, as far as the paper's law allows: a total loss of motor 1
    (bench seed 5, quad X, moderate flight, 200/50 Hz) drives eps out of the dead zone, so
    eq (12)'s eta grows and eq (13) raises k on roll and pitch, >= 10x what healthy flight
    reached, while yaw's stays put; once w has caught up the growth slows (bounded).  With
    the paper's delta = 0.01, eq (14) raises l by 1/delta = 100 times less: l stays within
    0.05 % of its floor lambda/2 (docs/paper.md, section 5), which is why l's floor, not its
    adaptation, sets the observer's speed."""
    from mavfdi.bench import make_scenarios, simulate
    sc = next(s for s in make_scenarios(5) if s.seed == 5000015)
    assert (sc.frame, sc.rotor, sc.f, sc.manoeuvre) == ("quad-x-450", 1, 0.0, "moderate")
    veh, arrays = simulate(sc)
    tn = Tuning()
    h = Detector(veh, tn).run_arrays(arrays).history.arrays()
    t, k, l = h["t_s"], h["k"], h["l"]
    pre = (t > 3.0) & (t < sc.onset_s)
    at = lambda dt: min(np.searchsorted(t, sc.onset_s + dt), len(t) - 1)   # noqa: E731
    k_floor = 2 * tn.delta + 8 * tn.delta ** 3 / tn.lam                       # eq (13), eta = 0
    assert k[pre].min() >= k_floor - 1e-12
    healthy = k[pre].max(axis=0)
    assert np.all(k[at(1.0), :2] >= 10 * healthy[:2])                      # roll, pitch
    assert k[at(1.0), 2] < 2 * healthy[2]                                   # yaw: no fault there
    grow_early = k[at(1.0), :2] - k[at(0.0), :2]
    grow_late = k[at(5.0), :2] - k[at(4.0), :2]
    assert np.all(grow_late < 0.3 * grow_early)                             # bounded: slows down
    l_floor = tn.lam / 2 + 8 * tn.delta ** 4 / tn.lam + 4 * tn.delta ** 2   # eq (14), eta = 0
    assert np.all(l[-1] > l[at(0.0)]) and np.all(l <= l_floor * 1.0005)


def test_a_cg_offsets_trim_scales_with_thrust_through_a_hard_manoeuvre():
    """A healthy hexa with a 2.7 cm CG offset in aggressive flight (bench seed 31, flight
    3031000317, a design flight): twice all six motors fall to near MOT_SPIN_MIN for half a
    second.  Its trim torque falls with the thrust; learned as a constant it was left behind
    as a residual that read as a total loss of motor 3 (two CRITICALs "thrust 0%").  With
    the trim scaled by the mean rotor input (trim_thrust_share 1) the flight stays healthy."""
    from mavfdi.bench import simulate
    from mavfdi.bench_frames import make_frame_scenarios

    sc = next(s for s in make_frame_scenarios(31, long=True) if s.seed == 3031000317)
    assert sc.rotor is None and sc.manoeuvre == "aggressive" and np.hypot(*sc.cg_offset_m[:2]) > 0.025
    veh, arrays = simulate(sc)
    fault = STATUS_CODES[Status.FAULT]
    scaled = Detector(veh).run_arrays(arrays)
    assert not np.any(scaled.history.arrays()["status"] == fault)
    assert [a for a in scaled.alerts if a.severity == "CRITICAL"] == []
    constant = Detector(veh, Tuning(trim_thrust_share=0.0, **NO_DRIFT)).run_arrays(arrays)
    crit = [a for a in constant.alerts if a.severity == "CRITICAL"]
    assert crit and crit[0].rotor == 3, crit


def test_one_gyro_sample_after_lost_ones_cannot_fill_the_hold():
    """A healthy quad + in aggressive flight at 25/10 Hz with 5 % of messages lost (bench
    seed 37, flight 37000256): at 99.0 s two gyro samples are lost, and the one after the
    gap (dt 0.124 s) carries the observer's transient over it, z 5.8 for that one sample.
    Counted at its full dt it filled the hold alone (a CRITICAL "motor 2 losing thrust");
    no step counts for more than half of persist_s (persist_step_frac), so it takes two."""
    from mavfdi.bench import make_scenarios, simulate

    sc = next(s for s in make_scenarios(37, long=True) if s.seed == 37000256)
    assert sc.rotor is None and (sc.gyro_hz, sc.servo_hz, sc.loss) == (25.0, 10.0, 0.05)
    veh, arrays = simulate(sc)
    crit = [a for a in Detector(veh).run_arrays(arrays).alerts if a.severity == "CRITICAL"]
    assert crit == []
    # (the limit rule off: an output at spin_min there would also hold it back)
    tn = Tuning(persist_step_frac=1.0, persist_servo_samples=0.0)
    whole = [a for a in Detector(veh, tn).run_arrays(arrays).alerts if a.severity == "CRITICAL"]
    assert whole and whole[0].rotor == 2 and abs(whole[0].t_s - 99.0) < 0.05, whole


def test_lost_servo_samples_do_not_stretch_the_interval_a_command_is_stale_against():
    """An octa at 25/10 Hz in aggressive flight with 5 % of the packets lost (bench's
    hexa/octa long set, seed 71, fault-free).  Two SERVO_OUTPUT_RAW in a row are lost
    at 85.4 s.  The rate meter's mean interval, which weighs each interval by its length,
    had grown to 0.154 s on the earlier losses, so the gap check held only commands
    over 0.23 s old: the test went over on a 0.18 s and a 0.22 s old command, and the
    evidence gathered on them made a fault on the first fresh sample (z 8.5, falling to
    3.4 on the next).  Against the stream's nominal interval (the median of its last
    ``servo_typical_n``) the check holds from 0.15 s, and the flight raises nothing.  A
    real loss in the same conditions is still found."""
    from mavfdi.bench_frames import make_frame_scenarios
    sc = next(s for s in make_frame_scenarios(71, long=True) if s.seed == 3071000536)
    assert (sc.frame, sc.gyro_hz, sc.servo_hz, sc.loss, sc.manoeuvre, sc.rotor) == (
        "octa-x", 25.0, 10.0, 0.05, "aggressive", None)
    t_alarm = _held_alarm_and_a_loss_found(sc, Tuning(servo_typical_n=0.0), rotor=3, f=0.5, later_s=0.1)
    assert len(t_alarm) == 1 and 85.5 < t_alarm[0] < 85.8
