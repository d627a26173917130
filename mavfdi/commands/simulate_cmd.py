"""``mavfdi simulate``: the built-in simulated vehicle, to a .tlog or live on a link."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..cli import app
from ..errors import MavfdiError
from ..vehicle import DEFAULT_VEHICLE, load_vehicle

_FAULT_RE = re.compile(r"^\s*(\d+)\s*:\s*([0-9.]+)\s*@\s*([0-9.]+)\s*(?:\+\s*([0-9.]+))?\s*$")
_ROTOR_FAULT_RE = re.compile(r"^\s*(\d+)\s*:\s*(prop|stall)\s*(?::\s*([0-9.]+))?\s*@\s*([0-9.]+)\s*$", re.I)
_FAULT_FORMS = ("ROTOR:F@T (e.g. 3:0.6@10), ROTOR:F@T+RAMP (3:0.6@10+2), ROTOR:prop:P@T (2:prop:0.8@10) "
                "or ROTOR:stall@T (2:stall@10)")


def parse_fault_spec(spec: str) -> tuple[int, float, float, float, str]:
    """``--fault`` -> (rotor, f, onset_s, ramp_s, kind): ``ROTOR:F@T[+RAMP]`` a thrust loss
    ("thrust"), ``ROTOR:prop:P@T`` a damaged propeller keeping P of its thrust and drag
    ("prop"), ``ROTOR:stall@T`` a stalled motor ("stall", f 0)."""
    m = _ROTOR_FAULT_RE.match(spec or "")
    if m:
        kind = m.group(2).lower()
        try:
            rotor, t = int(m.group(1)), float(m.group(4))
            p = float(m.group(3)) if m.group(3) else None
        except ValueError:
            raise MavfdiError(f"--fault {spec!r}: not a number") from None
        if kind == "stall":
            if p is not None:
                raise MavfdiError(f"--fault {spec!r}: a stall takes no fraction (ROTOR:stall@T)")
            return rotor, 0.0, t, 0.0, "stall"
        if p is None:
            raise MavfdiError(f"--fault {spec!r}: a damaged propeller needs its fraction P (ROTOR:prop:P@T)")
        if not 0.0 <= p <= 1.0:
            raise MavfdiError(f"--fault {spec!r}: the propeller's remaining fraction P must be in 0..1")
        return rotor, p, t, 0.0, "prop"
    return (*parse_fault(spec), "thrust")


def parse_fault(spec: str) -> tuple[int, float, float, float]:
    """``ROTOR:F@T`` or ``ROTOR:F@T+RAMP`` -> (rotor, f, onset_s, ramp_s)."""
    m = _FAULT_RE.match(spec or "")
    if not m:
        raise MavfdiError(f"--fault {spec!r}: expected {_FAULT_FORMS}")
    try:
        rotor, f, t = int(m.group(1)), float(m.group(2)), float(m.group(3))
        ramp = float(m.group(4)) if m.group(4) else 0.0
    except ValueError:
        raise MavfdiError(f"--fault {spec!r}: not a number") from None
    if not 0.0 <= f <= 1.0:
        raise MavfdiError(f"--fault {spec!r}: the remaining fraction F must be in 0..1 (0 = total loss)")
    return rotor, f, t, ramp


_REMOVE_RE = re.compile(r"^\s*(\d+)\s*@\s*([0-9.]+)\s*$")


def parse_removal(spec: str) -> tuple[int, float]:
    """``MOTOR@T`` -> (motor, onset_s)."""
    m = _REMOVE_RE.match(spec or "")
    try:
        if not m:
            raise ValueError
        return int(m.group(1)), float(m.group(2))
    except ValueError:
        raise MavfdiError(f"--remove-output {spec!r}: expected MOTOR@T, e.g. 2@20 (motor 2's output from 20 s)") from None


def simulated_vehicle(spec: str):
    """A vehicle file, a built-in vehicle, a simulator frame (hexa-x, octa-x, octa-quad-x) or any
    frame preset (hexa-plus-ardupilot, y6b-ardupilot, ...) by name; it must have a mass."""
    from ..sim.frames import SIM_FRAMES, frame_preset, frame_vehicle

    if not Path(spec).exists() and (spec in SIM_FRAMES or frame_preset(spec) is not None):
        return frame_vehicle(spec)
    veh = load_vehicle(spec)
    if veh.mass_kg is None:
        raise MavfdiError(f"vehicle {spec!r} has no mass_kg: the simulator needs one to fly it")
    return veh


def parse_rate(spec: str) -> tuple[str, float]:
    """``MSG=HZ`` -> (MESSAGE_NAME, hz)."""
    name, sep, hz = (spec or "").partition("=")
    try:
        val = float(hz)
    except ValueError:
        val = math.nan
    if not sep or not name.strip() or not math.isfinite(val) or val < 0:
        raise MavfdiError(f"--rate {spec!r}: expected MSG=HZ, e.g. SERVO_OUTPUT_RAW=10 (0 turns it off)")
    return name.strip().upper(), val


def _vector(spec: str, what: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in spec.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise MavfdiError(f"{what} {spec!r}: expected three numbers X,Y,Z")
    return v  # type: ignore[return-value]


@app.command("simulate")
def simulate(
    out: Annotated[Optional[Path], typer.Option(
        "--out", help="Write this .tlog, a dataflash .bin or a PX4 ULog .ulg (faster than real time, simulated "
                      "timestamps), plus X.toml and X.truth.json.")] = None,
    connect: Annotated[Optional[str], typer.Option(
        "--connect", help="Fly in real time on this MAVLink connection, e.g. udpout:HOST:PORT (a monitor listening there).")] = None,
    vehicle: Annotated[str, typer.Option(
        "--vehicle", help="Built-in vehicle name, a vehicle TOML file (with mass_kg), or a frame: hexa-x, octa-x, "
                          "octa-quad-x or any preset (hexa-plus-ardupilot, y6b-ardupilot, ...) on the 450's "
                          "motors.")] = DEFAULT_VEHICLE,
    fault: Annotated[Optional[str], typer.Option(
        "--fault", help="ROTOR:F@T, rotor (1-based) keeps F of its thrust from T s into the flight (at the same "
                        "speed); ROTOR:F@T+RAMP ramps over RAMP s. ROTOR:prop:P@T, a damaged propeller keeping P "
                        "of its thrust and drag, so its motor, unloaded, spins faster for the same command; "
                        "ROTOR:stall@T, a stalled motor (speed and thrust to zero, the command goes on). "
                        "E.g. 3:0.6@10, 2:0@12, 1:0.5@10+3, 2:prop:0.8@10, 2:stall@10. T (and --remove-output's) "
                        "counts from the flight's first record in a .tlog, a .bin and a .ulg alike (analyze "
                        "reports times from there), with --connect from the start.")] = None,
    remove_output: Annotated[Optional[str], typer.Option(
        "--remove-output", help="MOTOR@T: motor's output reassigned away from its motor function at T s, as "
                                "SERVOn_FUNCTION = 1 does in flight (1500 us, then MOT_PWM_MIN), with the "
                                "PARAM_VALUE / PARM of it. E.g. 2@20.")] = None,
    vehicle_file: Annotated[bool, typer.Option(
        "--vehicle-file/--no-vehicle-file", metavar="", help="With --out: write X.toml beside the log (analyze then uses it); "
                                                 "without it analyze reads the vehicle from the log's parameters.")] = True,
    duration: Annotated[float, typer.Option(
        "--duration", help="Flight length, s (with --connect, 0 = until Ctrl-C).")] = 30.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of every random stream (gusts, noise, manoeuvre, link).")] = 0,
    manoeuvre: Annotated[str, typer.Option(
        "--manoeuvre", help="hover | moderate (~10 deg) | aggressive (~30 deg, 90 deg/s yaw).")] = "hover",
    variability: Annotated[str, typer.Option(
        "--variability", help="none | real-like: a real vehicle's wandering trim (per-flight and slowly "
                              "drifting rotor efficiencies, a drifting roll/pitch/yaw trim torque, a trim that "
                              "moves with airspeed), sized to healthy flights of real ArduCopter quads.")] = "none",
    vehicle_seed: Annotated[Optional[int], typer.Option(
        "--vehicle-seed", help="With --variability real-like: draw the rotors' efficiency offsets from this seed "
                               "instead of --seed, so flights of different --seed are one vehicle's (its own "
                               "rotors, a new wander and gusts each flight).")] = None,
    dataflash_rates: Annotated[bool, typer.Option(
        "--dataflash-rates", metavar="", help="Gyro at 25 Hz and servo outputs at 10 Hz, as ArduCopter logs IMU "
                                              "and RCOU by default (a --rate given wins).")] = False,
    mismatch: Annotated[bool, typer.Option(
        "--mismatch", metavar="", help="Make the plant's true kT, kQ, expo and motor lag differ from the vehicle file "
                           "(the truth file records them).")] = False,
    noise: Annotated[float, typer.Option("--noise", help="Gyro noise std, rad/s.")] = 0.005,
    disturbance: Annotated[float, typer.Option(
        "--disturbance", help="Bound of the band-limited disturbance torque per axis, N m.")] = 0.05,
    gyro_bias: Annotated[str, typer.Option("--gyro-bias", help="Gyro bias X,Y,Z, rad/s.")] = "0,0,0",
    cg_offset: Annotated[str, typer.Option("--cg-offset", help="CG offset X,Y,Z from the frame centre, m (FRD).")] = "0,0,0",
    battery_sag: Annotated[float, typer.Option(
        "--battery-sag", help="Common thrust loss reached at the end of the flight, e.g. 0.1 = 10 %.")] = 0.0,
    battery_volts: Annotated[Optional[str], typer.Option(
        "--battery-volts", metavar="START:END",
        help="A battery sagging linearly from START to END volts over the flight (e.g. 16.8:14.8): the motors "
             "slow with it, SYS_STATUS / BAT report it, and with esc.batt_voltage_max and "
             "esc.batt_voltage_min in the vehicle file (MOT_BAT_VOLT_MAX and MOT_BAT_VOLT_MIN) the mixer "
             "compensates as ArduPilot does.")] = None,
    gyro_msg: Annotated[str, typer.Option(
        "--gyro-msg", help="Gyro message: highres (HIGHRES_IMU), scaled (SCALED_IMU) or scaled2 (SCALED_IMU2).")] = "highres",
    rate: Annotated[Optional[list[str]], typer.Option(
        "--rate", help="MSG=HZ, repeatable. Defaults: HIGHRES_IMU=200 SERVO_OUTPUT_RAW=50 ATTITUDE=25 "
                       "HEARTBEAT=1 SYS_STATUS=1.")] = None,
    jitter_ms: Annotated[float, typer.Option("--jitter-ms", help="Std of each message's timing jitter, ms.")] = 0.0,
    loss: Annotated[float, typer.Option("--loss", help="Probability that a message is lost, 0..1.")] = 0.0,
    sysid: Annotated[int, typer.Option("--sysid", help="MAVLink system id of the vehicle.")] = 1,
    compid: Annotated[int, typer.Option("--compid", help="MAVLink component id of the vehicle.")] = 1,
    rough: Annotated[float, typer.Option(
        "--rough", help="With --out: write X.toml as a rough vehicle file, thrust coefficient this fraction too "
                        "high and torque coefficient this fraction too low (0.15 = 15 %), as 'mavfdi calibrate' "
                        "corrects; the plant flies the true vehicle (X.truth.json: true_vehicle).")] = 0.0,
    esc_telemetry: Annotated[bool, typer.Option(
        "--esc-telemetry", metavar="", help="Send each motor's measured speed as ArduPilot does: "
                                            "ESC_TELEMETRY_1_TO_4 (and 5_TO_8, 9_TO_12 for more motors) at "
                                            "10 Hz (a --rate given wins), or ESC records in a .bin.")] = False,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite existing --out files.")] = False,
    signing_key: Annotated[Optional[Path], typer.Option(
        "--signing-key", help="With --connect: sign what the vehicle sends (MAVLink 2 signing; a 32-byte key "
                              "file or a passphrase file, as 'mavfdi monitor --signing-key').")] = None,
) -> None:
    """Fly the built-in simulated quadrotor (ArduPilot-like) and emit MAVLink 2.

    \b
    --out X.tlog  writes X.tlog, X.toml (the vehicle file) and
                  X.truth.json {"rotor", "f", "onset_s"} (onset in s
                  since the first record); X.bin a dataflash log
                  (PARM, MSG, IMU at the gyro rate, RCOU at the servo
                  rate). Either carries the frame's parameters
                  (FRAME_CLASS/TYPE, SERVOn_FUNCTION, MOT_*,
                  MOT_THST_HOVER) and the "Frame:" text.
                  X.ulg a PX4 ULog: vehicle_angular_velocity and
                  sensor_combined at the gyro rate, actuator_outputs
                  (PWM us) and actuator_motors (0..1) at the servo
                  rate, vehicle_status, actuator_armed,
                  vehicle_land_detected (2 Hz), battery_status (5 Hz);
                  1 s in standby, armed at the flight's start; PX4's
                  parameters of the frame (SYS_AUTOSTART, MAV_TYPE,
                  CA_ROTORn_PX/PY/PZ/KM/CT, PWM_MAIN_FUNCn/MINn/MAXn,
                  THR_MDL_FAC, MPC_THR_HOVER, BAT1_N_CELLS).
    --connect C   runs in real time and answers PARAM_REQUEST_*,
                  SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM and
                  MAV_CMD_INJECT_FAILURE (420): param1 101 = motor,
                  param2 1 = off / 0 = clear, param3 = rotor,
                  param4 = remaining fraction (default 0).
    """
    from ..sim.emitter import EmitterConfig, run_live, write_simulated_log
    from ..sim.plant import Plant, SimConfig, with_variability

    if (out is None) == (connect is None):
        raise MavfdiError("give exactly one of --out FILE.tlog (or .bin, .ulg) or --connect CONNECTION")
    if not (math.isfinite(rough) and 0.0 <= rough < 0.9):
        raise MavfdiError(f"--rough must be a fraction in [0, 0.9), got {rough}")
    if rough and out is None:
        raise MavfdiError("--rough writes a vehicle file: it needs --out")
    if not math.isfinite(duration) or duration < 0 or (out is not None and duration == 0):
        raise MavfdiError(f"--duration must be > 0 s, got {duration}")
    if not 0 < sysid < 256 or not 0 < compid < 256:
        raise MavfdiError("--sysid and --compid must be 1..255")
    if fault and remove_output:
        raise MavfdiError("give --fault or --remove-output, not both")
    if out is not None and out.suffix.lower() not in (".tlog", ".bin", ".ulg"):
        raise MavfdiError(f"--out {out}: the name must end in .tlog, .bin or .ulg")
    rotor, f, onset, ramp, kind = parse_fault_spec(fault) if fault else (None, 1.0, 0.0, 0.0, "thrust")
    if remove_output:
        (rotor, onset), kind = parse_removal(remove_output), "output_removed"
    rates = dict(parse_rate(r) for r in (rate or []))
    if esc_telemetry:
        from ..sim.emitter import esc_rates
        rates = {**esc_rates(simulated_vehicle(vehicle)), **rates}
    if dataflash_rates:
        gname = {"highres": "HIGHRES_IMU", "scaled": "SCALED_IMU", "scaled2": "SCALED_IMU2"}.get(gyro_msg, "HIGHRES_IMU")
        rates = {gname: 25.0, "SERVO_OUTPUT_RAW": 10.0, **rates}
    v_start = v_end = 0.0
    if battery_volts is not None:
        try:
            v_start, v_end = (float(x) for x in battery_volts.split(":"))
        except ValueError:
            raise MavfdiError(f"--battery-volts must be START:END in volts (e.g. 16.8:14.8), got {battery_volts!r}") \
                from None
        if not (math.isfinite(v_start) and math.isfinite(v_end) and v_start > 0 and v_end > 0):
            raise MavfdiError(f"--battery-volts must be two voltages > 0, got {battery_volts!r}")
    veh = simulated_vehicle(vehicle)
    try:
        cfg = SimConfig(fault_rotor=rotor, fault_f=f, fault_onset_s=onset, fault_ramp_s=ramp, fault_kind=kind,
                        gyro_noise_rad_s=noise, gyro_bias_rad_s=_vector(gyro_bias, "--gyro-bias"),
                        disturbance_nm=disturbance, cg_offset_m=_vector(cg_offset, "--cg-offset"),
                        battery_sag=battery_sag, battery_duration_s=duration if duration > 0 else 600.0,
                        battery_v_start=v_start, battery_v_end=v_end,
                        mismatch=mismatch, manoeuvre=manoeuvre, seed=seed)
        cfg = with_variability(cfg, variability)
        if vehicle_seed is not None:
            from dataclasses import replace as _replace
            cfg = _replace(cfg, vehicle_seed=vehicle_seed)
        cfg.validate(veh.n_motors)
        if out is not None and rotor is not None and onset >= duration:
            raise ValueError(f"fault onset {onset} s is not inside the {duration} s flight")
        if not 0 <= loss < 1 or jitter_ms < 0:
            raise ValueError("--loss must be in [0, 1) and --jitter-ms >= 0")
        ecfg = EmitterConfig(rates_hz=rates, gyro_msg=gyro_msg, jitter_s=jitter_ms / 1000.0, loss=loss,
                             sysid=sysid, compid=compid, seed=seed, send_params_at_start=out is not None)
        ecfg.resolved_rates()
    except ValueError as exc:
        raise MavfdiError(str(exc)) from None
    if out is not None:
        file_veh = None
        if rough:
            from dataclasses import replace
            file_veh = replace(veh, thrust_coeff=veh.thrust_coeff * (1.0 + rough),
                               torque_coeff=veh.torque_coeff * (1.0 - rough))
        if out.suffix.lower() in (".bin", ".ulg"):
            from ..sim.binlog import write_simulated_bin

            r = ecfg.resolved_rates()
            gyro_hz = r[{"highres": "HIGHRES_IMU", "scaled": "SCALED_IMU", "scaled2": "SCALED_IMU2"}[gyro_msg]]
            esc_hz = max((r[k] for k in r if k.startswith("ESC_TELEMETRY")), default=0.0)
            if out.suffix.lower() == ".ulg":
                from ..sim.ulog import write_simulated_ulog

                try:
                    truth = write_simulated_ulog(out, veh, cfg, duration, gyro_hz, r["SERVO_OUTPUT_RAW"],
                                                 jitter_ms / 1000.0, loss, force=force, vehicle_file=vehicle_file,
                                                 file_vehicle=file_veh, sysid=sysid, compid=compid,
                                                 esc_hz=esc_hz)
                except ValueError as exc:   # a frame a PX4 log cannot hold (more than 12 motors)
                    raise MavfdiError(f"--out {out}: {exc}") from None
            else:
                truth = write_simulated_bin(out, veh, cfg, duration, gyro_hz, r["SERVO_OUTPUT_RAW"],
                                            jitter_ms / 1000.0, loss, force=force, vehicle_file=vehicle_file,
                                            file_vehicle=file_veh, esc_hz=esc_hz)
        else:
            truth = write_simulated_log(out, veh, cfg, ecfg, duration, force=force, vehicle_file=vehicle_file,
                                        file_vehicle=file_veh)
        n = sum(truth["messages"].values())
        if truth["rotor"] is None:
            what = "healthy"
        elif truth.get("kind") == "output_removed":
            what = f"motor {truth['rotor']}'s output removed at {truth['onset_s']} s"
        elif truth.get("kind") == "stall":
            what = f"motor {truth['rotor']} stalled from {truth['onset_s']} s"
        elif truth.get("kind") == "prop":
            what = f"rotor {truth['rotor']}'s propeller damaged (p = {truth['f']}) from {truth['onset_s']} s"
        else:
            when = "take-off" if onset == 0 and not ramp else f"{truth['onset_s']} s"
            what = f"rotor {truth['rotor']} at f = {truth['f']} from {when}"
        side = f"{out.with_suffix('.toml')} and " if vehicle_file else ""
        typer.echo(f"wrote {out} ({veh.frame}, {veh.n_motors} motors, {n} messages, {duration:g} s, {what}), "
                   f"{side}{out.with_suffix('')}.truth.json")
        return
    from ..live import load_signing_key
    from ..mavlink import open_link

    key = load_signing_key(signing_key) if signing_key is not None else None
    link = open_link(connect, source_system=sysid, source_component=compid, signing_key=key)
    typer.echo(f"simulating {veh.name} as system {sysid}/{compid} on {connect} (Ctrl-C to stop)")
    try:
        em = run_live(Plant(veh, cfg), ecfg, link, duration_s=duration if duration > 0 else None,
                      console=typer.echo, signing_key=key)
    finally:
        link.close()
    typer.echo(f"done: sent {sum(em.sent.values())} messages")
