"""The settings of ``mavfdi calibrate`` (:class:`CalibrationConfig`) and its one-line error.

The method is described in :mod:`mavfdi.calibration`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .calibration_table import BAND_SIGMAS
from .errors import MavfdiError
from .tuning import check_ranges

AXES = ("roll", "pitch", "yaw")
GRAVITY = 9.80665


class CalibrationError(MavfdiError):
    """The data cannot support a calibration (one line: which flight, and why)."""


_POS = (1e-9, math.inf)
#: Valid range of each :class:`CalibrationConfig` field (inclusive).
RANGES = {
    "min_steady_s": (1.0, 3600.0), "steady_rate_rad_s": (0.01, 10.0), "segment_s": (0.5, 600.0),
    "max_trim_change": (0.001, 2.0), "max_trim_dev": (0.01, 1.0), "trim_sigma_floor": (0.0, 0.5),
    "between_flight_prior": (0.0, 0.5), "between_flight_prior_n": (0.0, 100.0),
    "between_flight_sigmas": (1.0, 100.0), "band_sigmas": (0.0, 100.0), "min_gyro_hz": (1.0, 10000.0),
    "min_servo_hz": (1.0, 10000.0), "min_excitation": (0.0, 10.0), "min_corr": (0.0, 1.0),
    "max_rel_sigma": (1e-4, 10.0), "scale_range": (1.0, 100.0), "lag_max_s": (0.01, 2.0),
    "lag_min_servo_hz": (1.0, 10000.0), "max_fault_frac": (0.0, 1.0), "max_lag_sigma_s": (1e-4, 1.0), "filter_hz": _POS,
}


@dataclass(frozen=True)
class CalibrationConfig:
    """Thresholds of the calibration, with unit and reason (ranges: :data:`RANGES`)."""

    #: Steady flight needed per flight, s: the trims average gusts (~2 Hz, ~0.3 s
    #: correlation), and 8 s gives at least two 4 s segments to measure their spread.
    min_steady_s: float = 8.0
    #: Largest body rate (any axis) of a steady sample, rad/s: manoeuvres move the
    #: commands for their own sake, not for trim.
    steady_rate_rad_s: float = 0.5
    #: Length of the segments a flight's trims are compared over, s.
    segment_s: float = 4.0
    #: Largest change of one motor's trim between the first and the second half of a
    #: flight's steady samples: a motor whose trim moves by more is not in steady
    #: health.  A loss of 20 % in mid-flight moves its trim by ~0.25; gusts in
    #: simulation by ~0.005; wind and manoeuvres on a real 50 Hz ArduCopter log by up
    #: to ~0.1 (Omega^2 through a default ESC map); a crash by more than 1.
    max_trim_change: float = 0.2
    #: Largest trim of one motor away from 1 (the mean): a motor needing 30 % more
    #: Omega^2 than the mean (in PWM ~5 %, like a 25 mm propeller cut on a real quad)
    #: is a damaged or wrong propeller or a heavy CG offset, not a vehicle to calibrate
    #: from.  Real vehicles trim by up to ~20 % (yaw trim, motor tilt).
    max_trim_dev: float = 0.3
    #: Floor of a motor's flight-to-flight trim spread (1 sigma, in Omega^2 relative to
    #: the motors' mean).  Real quads move their trim between healthy flights (CG and
    #: battery placement, yaw-paired motors wandering together): one motor's mean share
    #: of the command went 0.979, 1.058, 1.052 over three flights of one ArduCopter quad
    #: (~0.06 in Omega^2 through its thrust curve), another quad's varied by 0.007.
    trim_sigma_floor: float = 0.03
    #: The flight-to-flight spread assumed before several flights measure it (1 sigma, as
    #: above), weighted as ``between_flight_prior_n`` flights' worth of disagreement: one
    #: flight cannot show how far the next one's trim will stand from it.
    between_flight_prior: float = 0.06
    between_flight_prior_n: float = 2.0
    #: Flights whose trims disagree by more than this many combined sigmas are not
    #: the same healthy vehicle.
    between_flight_sigmas: float = 5.0
    #: The in-flight trim learning of a calibrated vehicle stays within this many
    #: sigmas of the calibrated trim torque.
    band_sigmas: float = BAND_SIGMAS
    #: Effectiveness needs the gyro's derivative of a ~5 Hz response and its commands:
    #: gyro and servo rates at least these, Hz.
    min_gyro_hz: float = 20.0
    min_servo_hz: float = 10.0
    #: Excitation: the commanded torque's standard deviation about trim, as a
    #: fraction of one rotor's torque authority at hover, at least this.  Gust
    #: compensation alone is ~0.03; below it closed-loop bias dominates.
    min_excitation: float = 0.05
    #: Correlation of the fitted model torque with the body's torque at least this
    #: (real 25/10 Hz logs give < 0.3 on roll and pitch).
    min_corr: float = 0.5
    #: Largest relative 1-sigma uncertainty of a kept effectiveness scale.
    max_rel_sigma: float = 0.1
    #: A scale outside [1/x, x] of the base vehicle's is implausible (a wrong frame
    #: or motor order, not a coefficient error).
    scale_range: float = 3.0
    #: Search range of the motor lag, s.
    lag_max_s: float = 0.3
    #: The lag needs servo samples at least this often, Hz.
    lag_min_servo_hz: float = 5.0
    #: Largest 1-sigma uncertainty of a kept motor lag, s.
    max_lag_sigma_s: float = 0.01
    #: The calibrated detector run over a calibration flight may hold a fault status for
    #: at most this fraction of its judged steps: a standing fault (a loss in mid-flight,
    #: a damaged rotor) is not healthy flight; brief episodes in manoeuvres (model error
    #: on a real log) are the detector's, not the flight's, and are counted in the table.
    max_fault_frac: float = 0.1
    #: Low-pass (both sides of the fit alike) at this frequency or 0.3 of the gyro rate, Hz.
    filter_hz: float = 8.0

    def __post_init__(self):
        check_ranges(self, RANGES, "calibration config")
