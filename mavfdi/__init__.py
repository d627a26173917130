"""mavfdi: per-rotor thrust-loss detection from MAVLink telemetry.

Data flows source -> samples -> observer -> isolation -> alerts/report:
``mavlink`` (the only pymavlink user) yields :mod:`mavfdi.samples`, the
:class:`mavfdi.monitor.Detector` runs the adaptive super-twisting ESO
(:mod:`mavfdi.observer`, Gong et al. 2020 eqs 10-14) and the isolation stage
(:mod:`mavfdi.isolation`, eqs 21-30) per vehicle.
"""

__version__ = "0.1.0"
