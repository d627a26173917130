"""The live policy (:mod:`mavfdi.live_policy`): blind, rate requests and who lowered a rate,
through the monitor in-process (a scripted link, an injected clock), as it would run."""

from __future__ import annotations

import pytest

from mavfdi.live import LiveMonitor
from mavfdi.live_policy import (BLIND_HOLD_S, FRESH_S, REQUEST_RETRY_S, RateRequests, blind_fix, blind_text)
from mavfdi.mavlink import MavEncoder, parse_packets
from mavfdi.vehicle import load_vehicle
from tests.test_live import ScriptedLink

VEH = MavEncoder(1, 1)
GCS = MavEncoder(255, 190)


def _msg(enc, name, t, **fields):
    (m,) = parse_packets(enc.encode(name, **fields))
    m.t_wall = t
    return m


def _imu(t):
    return _msg(VEH, "HIGHRES_IMU", t, time_usec=int(t * 1e6), xacc=0, yacc=0, zacc=-9.8, xgyro=0.0, ygyro=0.0,
                zgyro=0.0, xmag=0, ymag=0, zmag=0, abs_pressure=0, diff_pressure=0, pressure_alt=0,
                temperature=0, fields_updated=0x1FFF, id=0)


def _servo(t):
    return _msg(VEH, "SERVO_OUTPUT_RAW", t, time_usec=int(t * 1e6) & 0xFFFFFFFF, port=0,
                **{f"servo{i}_raw": 1500 if i <= 4 else 0 for i in range(1, 17)})


def _hb(t, autopilot=3):
    return _msg(VEH, "HEARTBEAT", t, type=2, autopilot=autopilot, base_mode=0, custom_mode=0, system_status=4,
                mavlink_version=3)


class Flight:
    """A vehicle streaming to an in-process monitor: HIGHRES_IMU / SERVO_OUTPUT_RAW at the given
    rates (0: none), HEARTBEAT at 1 Hz unless silent; the monitor ticks every 50 ms."""

    def __init__(self, autopilot=3, **kw):
        self.t = 0.0
        self.link = ScriptedLink()
        self.events: list[dict] = []
        self.mon = LiveMonitor(self.link, None, clock=lambda: self.t, on_event=self.events.append,
                               param_requests=False, **kw)
        self.autopilot = autopilot

    def fly(self, seconds, imu_hz, servo_hz, heartbeat=True, extra=()):
        end = self.t + seconds
        nxt = {"imu": self.t, "servo": self.t, "hb": self.t}
        extra = sorted(extra, key=lambda x: x.t_wall)
        while self.t < end:
            if heartbeat and self.t >= nxt["hb"]:
                self.mon.process(_hb(self.t, self.autopilot))
                nxt["hb"] += 1.0
            if imu_hz and self.t >= nxt["imu"]:
                self.mon.process(_imu(self.t))
                nxt["imu"] += 1.0 / imu_hz
            if servo_hz and self.t >= nxt["servo"]:
                self.mon.process(_servo(self.t))
                nxt["servo"] += 1.0 / servo_hz
            while extra and extra[0].t_wall <= self.t:
                self.mon.process(extra.pop(0))
            self.mon.tick(self.t)
            self.t = round(self.t + 0.005, 6)

    def statustexts(self):
        return [m.fields["text"] for m in self.link.sent_messages() if m.name == "STATUSTEXT"]

    def typed(self, kind):
        return [e for e in self.events if e.get("type") == kind]


def test_blind_says_how_to_fix_it_for_ardupilot_and_px4_and_fits_statustext():
    f = Flight()
    f.fly(6.0, 4, 4)
    blind = [e for e in f.typed("blind") if e["blind"]]
    assert len(blind) == 1 and blind[0]["blind"] == "gyro 4 Hz, servo 4 Hz"
    # on the link: the short form (a STATUSTEXT holds 50 characters)
    assert f.statustexts() == ["FDI blind: gyro 4 Hz, servo 4 Hz (need >=10/5 Hz)"]
    # to the operator: the ArduPilot stream parameters, and the monitor's own option (it exists)
    fix = blind[0]["fix"]
    assert "SRn_RAW_SENS >= 10" in fix and "SRn_RC_CHAN >= 5" in fix and "--request-rates 50" in fix
    from mavfdi.commands.monitor_cmd import monitor
    import inspect
    assert "--request-rates" in inspect.getsource(monitor)
    # said after the rate window (2 s) and the hold, not before
    assert 2.0 + BLIND_HOLD_S <= blind[0]["t_wall"] <= 2.0 + BLIND_HOLD_S + 0.6
    # a service's log (stdout a pipe): the alert's line, then the fix
    from mavfdi.commands.monitor_cmd import log_line
    lines = [x for x in map(log_line, f.events) if x]
    i = lines.index("sysid 1 WARNING: FDI blind: gyro 4 Hz, servo 4 Hz (need >=10/5 Hz)")
    assert lines[i + 1].startswith("sysid 1 to fix: set SRn_RAW_SENS >= 10")
    px4 = blind_fix(12, 10, 5, "x")
    assert "mavlink stream" in px4 and "HIGHRES_IMU -r 10" in px4 and "SERVO_OUTPUT_RAW_0 -r 5" in px4
    assert len(blind_text("gyro 19 Hz, servo 19 Hz", 100, 50)) <= 50


def _request_data_stream(t, rate=4):
    return _msg(GCS, "REQUEST_DATA_STREAM", t, target_system=1, target_component=1, req_stream_id=0,
                req_message_rate=rate, start_stop=1)


def test_rates_lowered_by_another_gcs_only_when_its_request_was_seen():
    # the stream had the asked rate and fell, and sysid 255 sent REQUEST_DATA_STREAM: lowered, said on the link
    f = Flight(request_rates_hz=50)
    f.fly(4.0, 50, 50)
    f.fly(4.0, 4, 4, extra=[_request_data_stream(f.t + 0.1)])
    low = f.typed("rates_lowered")
    assert low and low[0]["by"]["sysid"] == 255 and "REQUEST_DATA_STREAM" in low[0]["by"]["request"]
    assert "FDI: rates lowered by another GCS (sysid 255)" in f.statustexts()


def test_a_stream_that_fell_with_no_request_seen_is_not_blamed_on_a_gcs():
    f = Flight(request_rates_hz=50)
    f.fly(4.0, 50, 50)
    f.fly(4.0, 4, 4)
    assert f.typed("rates_lowered") == []
    fell = f.typed("rates_fell")
    assert fell and "no other system's rate request seen" in fell[0]["text"]
    assert not [s for s in f.statustexts() if "GCS" in s or "now sends" in s]
    # it asked again as the rate fell (said FRESH_S later, when the vehicle was known not to be silent)
    req = [e for e in f.typed("request") if 4.0 < e["t_wall"] <= fell[0]["t_wall"]]
    assert req and fell[0]["t_wall"] - req[0]["t_wall"] == pytest.approx(FRESH_S, abs=0.06)


def test_a_silent_vehicle_is_link_lost_not_lowered_rates_and_not_sent_on_the_link():
    f = Flight(request_rates_hz=50)
    f.fly(4.0, 50, 50)
    n_text = len(f.statustexts())
    f.fly(4.0, 0, 0, heartbeat=False)
    silent = [e for e in f.typed("silent") if e["blind"]]
    assert len(silent) == 1 and "link lost or vehicle silent" in silent[0]["text"]
    assert f.typed("rates_lowered") == [] and f.typed("rates_fell") == []
    assert len(f.statustexts()) == n_text           # nothing of it went on the link
    assert f.mon.vehicles[1].shown_status() == "stale"
    from mavfdi.commands.monitor_cmd import log_line
    assert log_line(silent[0]).startswith("sysid 1 WARNING: FDI: nothing heard 2 s from the vehicle: link lost")
    # nor did it keep asking a vehicle that does not answer
    assert not [e for e in f.typed("request") if e["t_wall"] > silent[0]["t_wall"]]
    f.fly(3.0, 50, 50)
    assert [e for e in f.typed("silent") if e["blind"] is None]


def test_rate_requests_back_off_then_start_again_when_the_rate_is_reached():
    r = RateRequests()
    times = []
    t = 0.0
    while t < 60.0:
        todo, _ = r.due("HIGHRES_IMU", {"HIGHRES_IMU": 4.0, "SERVO_OUTPUT_RAW": 4.0}, 50.0, t)
        if todo:
            r.sent(todo, t)
            times.append(t)
        t = round(t + 0.5, 3)
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert gaps[:4] == [REQUEST_RETRY_S, 2 * REQUEST_RETRY_S, 4 * REQUEST_RETRY_S, 8 * REQUEST_RETRY_S]
    assert max(gaps) <= 30.0
    _, news = r.due("HIGHRES_IMU", {"HIGHRES_IMU": 4.0, "SERVO_OUTPUT_RAW": 4.0}, 50.0, t)
    assert r.said_low == {"HIGHRES_IMU", "SERVO_OUTPUT_RAW"}       # said once, after 3 in vain
    r.due("HIGHRES_IMU", {"HIGHRES_IMU": 50.0, "SERVO_OUTPUT_RAW": 50.0}, 50.0, t)
    assert r.gap_s == REQUEST_RETRY_S and not r.said_low


@pytest.mark.parametrize("autopilot", [3, 12])
def test_the_fix_names_the_vehicles_own_autopilot(autopilot):
    f = Flight(autopilot=autopilot)
    f.fly(4.5, 4, 4)
    fix = [e for e in f.typed("blind") if e["blind"]][0]["fix"]
    assert ("SERVO_OUTPUT_RAW_0" in fix) == (autopilot == 12) and ("SRn_RC_CHAN" in fix) == (autopilot == 3)


def test_a_rate_request_from_the_vehicles_own_system_or_for_another_message_is_not_another_gcs():
    from mavfdi.live_policy import ForeignRequests

    fr = ForeignRequests()
    assert not fr.note("REQUEST_DATA_STREAM", 1, 196, {"target_system": 1, "req_stream_id": 0}, 0.0)
    assert not fr.note("COMMAND_LONG", 255, 190, {"target_system": 1, "command": 511, "param1": 33.0}, 0.0)
    assert not fr.note("COMMAND_LONG", 255, 190, {"target_system": 1, "command": 400, "param1": 105.0}, 0.0)
    assert fr.recent(1, 0.0) is None
    assert fr.note("COMMAND_LONG", 255, 190, {"target_system": 1, "command": 511, "param1": 105.0,
                                              "param2": 250000.0}, 1.0)
    seen = fr.recent(1, 2.0)
    assert (seen.sysid, seen.what) == (255, "SET_MESSAGE_INTERVAL HIGHRES_IMU 4 Hz")
    assert fr.recent(1, 40.0) is None                       # long ago: explains nothing now
