"""``mavfdi monitor``: follow a live MAVLink link and publish FDI alerts on it."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..cli import app
from ..errors import MavfdiError


def _json_line(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=False, default=str) + "\n")
    sys.stdout.flush()


def _table(mon):
    from rich.table import Table

    now = time.time()
    n = mon.vehicle.n_motors
    t = Table(title=f"mavfdi monitor  {getattr(mon.link, 'conn_str', '')}  "
                    f"({now - mon.t_start:.0f} s, sent {sum(mon.sent.values())})", expand=False)
    t.add_column("sysid", justify="right")
    t.add_column("status")
    t.add_column("rotor", justify="right")
    for i in range(n):
        t.add_column(f"f{i + 1}", justify="right")
    t.add_column("gyro Hz", justify="right")
    t.add_column("servo Hz", justify="right")
    t.add_column("alerts", justify="right")
    colour = {"fault": "bold red", "ambiguous": "yellow", "suspect": "yellow", "healthy": "green"}
    for sysid, fv in sorted(mon.vehicles.items()):
        last = fv.detector.last
        st = fv.status.value if fv.status is not None else "waiting"
        f = [f"{x:.2f}" for x in last.f_hat] if last is not None else ["-"] * n
        rates = fv.meter.rates(now)
        g = rates.get(fv.stream.gyro_source or "", 0.0)
        t.add_row(str(sysid), f"[{colour.get(st, 'white')}]{st}[/]", str(last.rotor or "-") if last else "-",
                  *f, f"{g:.0f}", f"{rates.get('SERVO_OUTPUT_RAW', 0.0):.0f}", str(len(fv.alerts_sent)))
    heard = mon.heard.rates(now)
    t.caption = "heard: " + (", ".join(f"{k} {v:.0f}/s" for k, v in sorted(heard.items())) or "nothing yet")
    return t


@app.command("monitor")
def monitor(
    connection: Annotated[str, typer.Argument(
        help="MAVLink connection: udpin:127.0.0.1:14551, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0,921600.")],
    vehicle: Annotated[str, typer.Option("--vehicle", help="Vehicle preset name or TOML file.")] = "quad-x-450",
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
    signing_key: Annotated[Optional[Path], typer.Option(
        "--signing-key", help="MAVLink 2 signing key file: 32 raw bytes, or a passphrase (SHA-256, as MAVProxy).")] = None,
    require_signing: Annotated[bool, typer.Option(
        "--require-signing", help="Drop unsigned or badly signed input (needs --signing-key).")] = False,
    json_lines: Annotated[bool, typer.Option(
        "--json-lines", help="Print one JSON object per line (events, periodic f-hat, summary) instead of the console.")] = False,
    duration: Annotated[Optional[float], typer.Option("--duration", help="Stop after this many seconds.")] = None,
) -> None:
    """Follow every vehicle on CONNECTION and publish thrust-loss alerts on the same link.

    \b
    Sends, as component --source-component of each vehicle's sysid:
      HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) at 1 Hz,
      STATUSTEXT on each alert (fault CRITICAL, suspect/ambiguous WARNING, cleared NOTICE),
      NAMED_VALUE_FLOAT FDI_F1..FDI_Fn (f-hat per rotor) at --values-rate,
      and, only with --request-rates, SET_MESSAGE_INTERVAL. Nothing else, ever.
    Ctrl-C stops with a summary (exit 0).
    """
    from ..live import LiveMonitor, load_signing_key
    from ..mavlink import open_link
    from ..vehicle import load_vehicle

    if duration is not None and duration <= 0:
        raise MavfdiError("--duration must be > 0 seconds")
    if require_signing and signing_key is None:
        raise MavfdiError("--require-signing needs --signing-key FILE")
    veh = load_vehicle(vehicle)
    key = load_signing_key(signing_key) if signing_key is not None else None
    ident_sys = source_system or sysid or 1
    link = open_link(connection, source_system=ident_sys, source_component=source_component,
                     signing_key=key, require_signing=require_signing)
    try:
        mon = LiveMonitor(link, veh, sysid=sysid, source_system=source_system,
                          source_component=source_component, values_hz=values_rate,
                          request_rates_hz=request_rates, signing_key=key,
                          announce=connection.startswith(("udpout:", "tcp:", "udpbcast:")),
                          on_event=_json_line if json_lines else None)
    except ValueError as exc:
        link.close()
        raise MavfdiError(str(exc)) from None

    def _term(_sig, _frm):
        mon.stop()

    old_term = signal.signal(signal.SIGTERM, _term)
    try:
        if json_lines:
            _json_line({"type": "start", "connection": connection, "vehicle": veh.name,
                        "sysid": sysid, "source_component": source_component,
                        "signing": key is not None, "require_signing": require_signing})
            summary = mon.run(duration)
        else:
            from rich.console import Console
            from rich.live import Live

            console = Console(stderr=False)
            console.print(f"mavfdi monitor on {connection} (vehicle model {veh.name}); Ctrl-C to stop")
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
        link.close()
    if json_lines:
        _json_line({"type": "summary", **summary})
    else:
        _print_summary(summary)


def _print_summary(s: dict) -> None:
    typer.echo(f"monitored {s['duration_s']:.1f} s; sent " + (", ".join(f"{k} {v}" for k, v in s["sent"].items()) or "nothing"))
    if not s["vehicles"]:
        typer.echo("no vehicle heard (no multirotor HEARTBEAT)" + (
            f"; heard {', '.join(s['heard'])}" if s["heard"] else ""))
    for v in s["vehicles"]:
        f = ", ".join(f"{x:.2f}" for x in v["f_hat"]) if v["f_hat"] else "-"
        typer.echo(f"  sysid {v['sysid']}: {v['status']}, rotor {v['rotor'] or '-'}, f-hat [{f}], "
                   f"{v['alerts_sent']} alerts sent, gyro {v['gyro_source']}")
    for a in s["alerts"]:
        typer.echo(f"  alert sysid {a['sysid']} {a['severity']}: {a['text']}")
    if s["rejected_signature"]:
        typer.echo(f"  dropped {s['rejected_signature']} unsigned or badly signed packets")
