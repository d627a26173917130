"""``mavfdi monitor``: follow a live MAVLink link and publish FDI alerts on it."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..alerts import trim_spread_line
from ..cli import app
from ..errors import MavfdiError


def _json_line(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=False, default=str) + "\n")
    sys.stdout.flush()


def _stamp() -> str:
    """Wall-clock time of a log line, UTC, to the millisecond."""
    from datetime import datetime, timezone
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def log_line(event: dict) -> str | None:
    """The one line a monitor event makes when the output is a file or a pipe (a service,
    ``nohup``, ``| tee``), or None for events that make none (periodic values, requests, and
    the typed twins of alerts, which the alert's own line says)."""
    kind = event.get("type")
    who = f"sysid {event.get('sysid')}"
    if kind == "alert":
        return f"{who} {event.get('severity')}: {event.get('text')}"
    if kind == "status":
        rotor = f" motor {event['rotor']}" if event.get("rotor") else ""
        f = ", ".join(f"{x:.2f}" for x in event.get("f_hat") or [])
        return f"{who} status {event.get('status')}{rotor}, f-hat [{f}]"
    if kind == "vehicle":
        m = event.get("model") or {}
        return f"{who} heard (MAV_TYPE {event.get('mav_type')}), model {m.get('frame')} ({m.get('detail')})"
    if kind == "vehicle_model":
        return f"{who} {event.get('text')}"
    if kind == "blind" and event.get("fix"):
        return f"{who} {event['fix']}"          # the line after the blind alert's: how to fix it
    if kind in ("silent", "rates_fell", "rates_low"):
        return f"{who} {event.get('severity')}: {event.get('text')}"   # said here only, not on the link
    return None


def _print_event(event: dict) -> None:
    line = log_line(event)
    if line is not None:
        sys.stdout.write(f"{_stamp()} {line}\n")
        sys.stdout.flush()


#: The console fits this many columns (a standard terminal).
WIDTH = 80
#: Alerts shown under the table while it runs.
RECENT = 4


def _table(mon):
    """The live console: one row per vehicle, then the last few alerts; fits 80 columns."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    now = time.time()
    n = max([fv.detector.n for fv in mon.vehicles.values()] or [mon.vehicle.n_motors])
    conn = str(getattr(mon.link, "conn_str", "") or "")
    head = f"mavfdi {conn} {now - mon.t_start:.0f}s sent {sum(mon.sent.values())}"
    t = Table(title=head[:WIDTH - 2], expand=False, padding=(0, 1), title_justify="left")
    t.add_column("sys", justify="right")
    t.add_column("status")
    t.add_column("mot", justify="right")
    for i in range(min(n, 8)):
        t.add_column(f"f{i + 1}", justify="right")
    t.add_column("gyro", justify="right")
    t.add_column("srv", justify="right")
    t.add_column("alrt", justify="right")
    colour = {"fault": "bold red", "ambiguous": "yellow", "suspect": "yellow", "healthy": "green",
              "blind": "bold magenta", "stale": "magenta"}
    for sysid, fv in sorted(mon.vehicles.items()):
        last = fv.detector.last
        st = fv.shown_status() or "waiting"
        seeing = fv.blind is None and last is not None
        f = [f"{x:.2f}" for x in last.f_hat[:8]] if seeing else ["-"] * min(fv.detector.n, 8)
        trim = fv.detector.start_trim or {}
        m = trim.get("motor")
        if seeing and m is not None and m <= 8:
            # weak before the start: the baseline learned it as normal, so f-hat is relative
            # to it; the column shows it against the nominal rotor instead (marked *)
            f[m - 1] = f"[yellow]{last.f_hat[m - 1] * trim['f']:.2f}*[/]"
        f += [""] * (min(n, 8) - len(f))
        rates = fv.meter.rates(now)
        g = rates.get(fv.stream.gyro_source or "", 0.0)
        rotor = str(last.rotor or "-") if seeing else "-"
        t.add_row(str(sysid), f"[{colour.get(st, 'white')}]{st}[/]", rotor, *f, f"{g:.0f}",
                  f"{rates.get('SERVO_OUTPUT_RAW', 0.0):.0f}", str(len(fv.alerts_sent)))
    heard = mon.heard.rates(now)
    cap = "heard: " + (", ".join(f"{k} {v:.0f}/s" for k, v in sorted(heard.items())) or "nothing yet")
    t.caption = cap if len(cap) <= WIDTH - 2 else cap[:WIDTH - 5] + "..."
    lines = []
    recent = sorted(((tw, fv.sysid, a) for fv in mon.vehicles.values() for tw, a in fv.alerts_sent[-RECENT:]),
                    key=lambda x: x[0])[-RECENT:]
    for tw, sysid, a in recent:
        style = {"CRITICAL": "bold red", "WARNING": "yellow"}.get(a.severity, "")
        line = f"{tw - mon.t_start:6.1f}s {sysid:>3} {a.severity[:4]:<4} {a.text}"
        lines.append(Text(line[:WIDTH], style=style))
    for fv in mon.vehicles.values():
        if fv.model_note:           # wrapped, never cut: it says where the model comes from
            lines += [Text(x) for x in _wrap(f"sysid {fv.sysid}: {fv.model_note}")]
    for fv in mon.vehicles.values():
        trim = fv.detector.start_trim or {}
        if trim.get("motor") is not None:
            lines.append(Text(f"sysid {fv.sysid}: * motor {trim['motor']} weak from the start (trim f={trim['f']:.2f}): "
                              f"its column is f-hat x {trim['f']:.2f}"[:WIDTH], style="yellow"))
    for fv in mon.vehicles.values():
        if fv.watch.kind == "slow":
            lines += [Text(x, style="bold magenta") for x in _wrap(f"sysid {fv.sysid}: FDI blind: {fv.blind}; "
                                                                   + mon.blind_hint(fv))]
        elif fv.watch.kind == "silent":
            lines.append(Text(f"sysid {fv.sysid}: {fv.blind} from the vehicle: link lost or vehicle silent"[:WIDTH],
                              style="bold magenta"))
    return Group(t, *lines)


@app.command("monitor")
def monitor(
    connection: Annotated[str, typer.Argument(
        help="MAVLink connection: udpin:127.0.0.1:14551, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0,921600.")],
    vehicle: Annotated[Optional[str], typer.Option(
        "--vehicle", help="Built-in vehicle name or TOML file. Default: the vehicle's own parameters (frame, "
                          "motor outputs, MOT_*, MOT_THST_HOVER), else quad-x-450; a file's gaps are filled "
                          "from the parameters.")] = None,
    sysid: Annotated[Optional[int], typer.Option("--sysid", help="Follow only this vehicle sysid.")] = None,
    source_system: Annotated[Optional[int], typer.Option(
        "--source-system", help="Our sysid (default: each followed vehicle's own sysid).")] = None,
    source_component: Annotated[int, typer.Option(
        "--source-component", help="Our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).")] = 191,
    values_rate: Annotated[float, typer.Option(
        "--values-rate", help="NAMED_VALUE_FLOAT FDI_F1..n rate, Hz (0 = off).")] = 5.0,
    request_rates: Annotated[Optional[float], typer.Option(
        "--request-rates", metavar="HZ",
        help="Send SET_MESSAGE_INTERVAL for the gyro and SERVO_OUTPUT_RAW at this rate.")] = None,
    no_param_requests: Annotated[bool, typer.Option(
        "--no-param-requests", metavar="",
        help="Send no PARAM_REQUEST_READ: take the vehicle's parameters only as they pass by.")] = False,
    signing_key: Annotated[Optional[Path], typer.Option(
        "--signing-key", help="MAVLink 2 signing key file: 32 raw bytes, or a passphrase (SHA-256, as MAVProxy).")] = None,
    require_signing: Annotated[bool, typer.Option(
        "--require-signing", metavar="", help="Drop unsigned or badly signed input (needs --signing-key).")] = False,
    json_lines: Annotated[bool, typer.Option(
        "--json-lines", metavar="", help="Print one JSON object per line (events, periodic f-hat, summary) instead of the console.")] = False,
    duration: Annotated[Optional[float], typer.Option("--duration", help="Stop after this many seconds.")] = None,
) -> None:
    """Follow every vehicle on CONNECTION and publish thrust-loss alerts on the same link.

    \b
    Sends, as component --source-component of each vehicle's sysid:
      HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) at 1 Hz,
      STATUSTEXT on each alert (fault CRITICAL, suspect/ambiguous WARNING,
        cleared NOTICE),
      NAMED_VALUE_FLOAT FDI_F1..FDI_Fn (f-hat per rotor) at --values-rate,
      PARAM_REQUEST_READ (read-only, a few tries each) for the parameters that
      describe the vehicle (FRAME_CLASS, FRAME_TYPE, SERVOn_FUNCTION, MOT_*,
      MOT_THST_HOVER; PX4: CA_ROTOR*, PWM_MAIN_*) unless --no-param-requests,
      and, only with --request-rates, SET_MESSAGE_INTERVAL. Nothing else, ever.
    The vehicle model follows those parameters: rebuilt while disarmed, never
    swapped in flight (a change then applies at the next disarm).
    Ctrl-C stops with a summary (exit 0).
    On a terminal the console is a live table; when the output is a file or a
    pipe (a service, nohup, | tee) it is one stamped line per event (status
    change, alert, blind, recovered, vehicle model), flushed at once.

    What it resolves: a real vehicle's trim wanders in healthy flight (motor
    efficiency, CG, battery, airspeed, yaw), typically by f = +/-0.03
    (1 sigma) over ~20 s. The detector learns how far this vehicle wanders and
    names only a change faster than that, or a loss beyond it. On such vehicles,
    at 200/50, 50/25 and 25/10 Hz (gyro/servo) alike: a loss of 25 % or more
    (f <= 0.75) is named in every flight, in 0.15-0.25 s (median); 20 % in
    95-100 % of flights, in 0.2-0.35 s; 15 % in about two thirds, sometimes
    seconds later; 10 % seldom. A loss that grows over tens of seconds reads
    as drift.
    """
    from ..live import LiveMonitor, load_signing_key
    from ..mavlink import open_link
    from ..calibration_table import describe, describe_line
    from ..vehicle import load_vehicle

    if duration is not None and duration <= 0:
        raise MavfdiError("--duration must be > 0 seconds")
    if require_signing and signing_key is None:
        raise MavfdiError("--require-signing needs --signing-key FILE")
    veh = load_vehicle(vehicle) if vehicle is not None else None
    key = load_signing_key(signing_key) if signing_key is not None else None
    # a terminal gets the live table; a file or a pipe (a service, nohup, | tee) one line per
    # event, stamped and flushed as it happens
    interactive = sys.stdout.isatty()
    ident_sys = source_system or sysid or 1
    link = open_link(connection, source_system=ident_sys, source_component=source_component,
                     signing_key=key, require_signing=require_signing)
    try:
        mon = LiveMonitor(link, veh, sysid=sysid, source_system=source_system,
                          source_component=source_component, values_hz=values_rate,
                          request_rates_hz=request_rates, signing_key=key, param_requests=not no_param_requests,
                          announce=connection.startswith(("udpout:", "tcp:", "udpbcast:")),
                          on_event=_json_line if json_lines else (_print_event if not interactive else None))
    except ValueError as exc:
        link.close()
        raise MavfdiError(str(exc)) from None

    def _term(_sig, _frm):
        mon.stop()

    old_term = signal.signal(signal.SIGTERM, _term)
    # Ctrl-C / kill -INT stop the monitor with its summary even when it was started as a
    # background job of a script, which starts it with SIGINT ignored
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        if json_lines:
            _json_line({"type": "start", "connection": connection, "vehicle": mon.vehicle.name,
                        "calibration": describe(veh) if veh is not None else None,
                        "param_requests": not no_param_requests,
                        "sysid": sysid, "source_component": source_component,
                        "signing": key is not None, "require_signing": require_signing})
            summary = mon.run(duration)
        elif not interactive:
            cal = describe_line(veh) if veh is not None else None
            model = veh.name if veh is not None else "from the vehicle's parameters (until then the built-in default)"
            sys.stdout.write(f"{_stamp()} mavfdi monitor on {connection} (vehicle model {model}"
                             f"{', ' + cal if cal else ''}); Ctrl-C to stop\n")
            sys.stdout.flush()
            summary = mon.run(duration)
        else:
            from rich.console import Console
            from rich.live import Live

            console = Console(stderr=False)
            cal = describe_line(veh) if veh is not None else None
            model = veh.name if veh is not None else "from the vehicle's parameters (until then the built-in default)"
            console.print(f"mavfdi monitor on {connection} (vehicle model {model}"
                          f"{', ' + cal if cal else ''}); Ctrl-C to stop")
            last = [0.0]
            with Live(_table(mon), console=console, refresh_per_second=4, transient=False) as live:
                def _refresh(m):
                    now = time.monotonic()
                    if now - last[0] >= 0.25:
                        last[0] = now
                        live.update(_table(m))
                summary = mon.run(duration, on_poll=_refresh)
                live.update(_table(mon))
            console.print()
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        link.close()
    if json_lines:
        _json_line({"type": "summary", **summary})
    else:
        _print_summary(summary)


def _wrap(text: str, indent: str = "") -> list[str]:
    """``text`` in lines of at most WIDTH columns, broken between words (never inside one)."""
    import textwrap
    return textwrap.wrap(text, WIDTH, subsequent_indent=indent + "  ", break_long_words=False,
                         break_on_hyphens=False, initial_indent=indent) or [""]


def _echo_wrapped(text: str, indent: str = "") -> None:
    """Print at most WIDTH columns a line, breaking between words (never inside one)."""
    import textwrap
    for line in textwrap.wrap(text, WIDTH, subsequent_indent=indent + "  ", break_long_words=False,
                              break_on_hyphens=False, initial_indent=indent) or [""]:
        typer.echo(line)


def _print_summary(s: dict) -> None:
    _echo_wrapped(f"monitored {s['duration_s']:.1f} s; sent "
                  + (", ".join(f"{k} {v}" for k, v in s["sent"].items()) or "nothing"))
    if not s["vehicles"]:
        _echo_wrapped("no vehicle heard (no multirotor HEARTBEAT)" + (
            f"; heard {', '.join(s['heard'])}" if s["heard"] else ""))
    for v in s["vehicles"]:
        f = ", ".join(f"{x:.2f}" for x in v["f_hat"]) if v["f_hat"] else "-"
        blind = f" ({v['blind']})" if v.get("blind") else ""
        _echo_wrapped(f"sysid {v['sysid']}: {v['status']}{blind}, rotor {v['rotor'] or '-'}, f-hat [{f}], "
                      f"{v['alerts_sent']} alerts sent, gyro {v['gyro_source']}", "  ")
        tr = v.get("start_trim") or {}
        if tr.get("motor") is not None:
            _echo_wrapped(f"motor {tr['motor']} weak from the start: the trim learned first reads "
                          f"f = {tr['f']:.2f} (f-hat above is relative to it)", "    ")
        if v.get("trim_spread"):
            _echo_wrapped(trim_spread_line(v["trim_spread"]), "    ")
        m = v.get("vehicle") or {}
        if m:
            _echo_wrapped(f"model {m['frame']}, {m['motors']} motors, from {m['from']} ({m['detail']})", "    ")
    for a in s["alerts"]:
        _echo_wrapped(f"alert sysid {a['sysid']} {a['severity']}: {a['text']}", "  ")
    if s["rejected_signature"]:
        _echo_wrapped(f"dropped {s['rejected_signature']} unsigned or badly signed packets", "  ")
