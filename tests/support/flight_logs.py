"""Simulated flights written as real log files, for tests that go through the readers.

* :func:`write_bin`: a dataflash ``.bin`` (FMT, PARM, MSG, IMU, RCOU with C1..C14) from a
  :class:`~mavfdi.sim.plant.SimResult`, with PARM records at given times (as
  ArduPilot logs a parameter set in flight);
* :func:`write_tlog`: a ``.tlog`` through the simulator's MAVLink emitter
  (:func:`mavfdi.sim.emitter.write_simulated_log`).

Both return the log's path and the onset on the log's own time line (what
:func:`mavfdi.mavlink.read_log` gives), so tests can time the detector's
answers against the truth.
"""

import numpy as np

from mavfdi.mavlink import read_log
from mavfdi.sim.emitter import EmitterConfig, write_simulated_log
from mavfdi.sim.plant import simulate_flight


def write_bin(path, res, params, events=(), boot0_s=5.0):
    """Write ``res`` as a dataflash log (:func:`mavfdi.sim.binlog.write_bin`: FMT, PARM, MSG
    "Frame:", IMU, RCOU); ``params`` (name -> value) at boot 1 ms, ``events`` (t_s simulated,
    name, value) as PARM records at their time.  Returns the path."""
    from mavfdi.sim.binlog import write_bin as write
    return write(path, res, params, events=list(events), boot0_s=boot0_s)


def bin_flight(tmp_path, vehicle, cfg, duration_s=12.0, rates=(200.0, 50.0), name="f.bin", events=()):
    """Simulate, write a .bin, read it back: (LogData, onset on the log's time line)."""
    from mavfdi.vehicle_params import params_for_vehicle
    res = simulate_flight(vehicle, cfg, duration_s, *rates)
    params = params_for_vehicle(vehicle)          # FRAME_*, SERVOn_FUNCTION, MOT_*: as ArduPilot logs them
    p = write_bin(tmp_path / name, res, params, events)
    d = read_log(p, vehicle)
    offset = float(d.arrays.gyro_t[0] - res.gyro_t[0])
    return d, cfg.fault_onset_s + offset


def tlog_flight(tmp_path, vehicle, cfg, duration_s=12.0, name="f.tlog"):
    """Simulate through the MAVLink emitter into a .tlog, read it back: (LogData, onset on the
    log's time line, truth)."""
    p = tmp_path / name
    truth = write_simulated_log(p, vehicle, cfg, EmitterConfig(send_params_at_start=True, seed=cfg.seed),
                                duration_s=duration_s)
    d = read_log(p, vehicle)
    return d, truth["onset_s"], truth


def first_alarm(hist, onset_s):
    """(time after onset, status code, rotor) of the first fault/ambiguous step at or after
    onset, or None."""
    from mavfdi.isolation import STATUS_CODES, Status
    alarm = np.isin(hist["status"], [STATUS_CODES[Status.FAULT], STATUS_CODES[Status.AMBIGUOUS]])
    i = np.flatnonzero(alarm & (hist["t_s"] >= onset_s))
    if not i.size:
        return None
    i = i[0]
    return float(hist["t_s"][i] - onset_s), int(hist["status"][i]), int(hist["rotor"][i])


def alarms_before(hist, onset_s):
    from mavfdi.isolation import STATUS_CODES, Status
    alarm = np.isin(hist["status"], [STATUS_CODES[Status.FAULT], STATUS_CODES[Status.AMBIGUOUS]])
    return int(np.count_nonzero(alarm & (hist["t_s"] < onset_s)))
