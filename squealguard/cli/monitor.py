"""``squealguard monitor``: live monitoring from a python-can bus."""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from squealguard.cli.formatting import input_lines, input_summary
from squealguard.cli.options import (
    add_config_option,
    add_console_options,
    add_dbc_option,
    add_json_option,
    add_mapping_option,
    add_sink_options,
    build_sinks,
    make_console,
    open_store,
    positive_number,
)
from squealguard.cli.replay import calibration_drift, calibration_drift_line, risk_text, stop_on_sigterm
from squealguard.detectors.events import jsonable
from squealguard.errors import UsageError
from squealguard.service.assembly import (
    load_config_for,
    run_info,
    wheel_configs,
)
from squealguard.service.pipeline import Pipeline

log = logging.getLogger(__name__)

DESCRIPTION = "Monitor a live CAN bus: squeal, resonance alarms, twist and damage as they happen."

EPILOG = """\
examples:
  squealguard monitor -i socketcan -c can0 -b 500000 --dbc recordings/squealguard.dbc
  squealguard monitor -i socketcan -c can0 --fd -b 1000000 --data-bitrate 5000000
  squealguard monitor --play recordings/demo.blf            demo: the log onto a virtual bus in real time
  squealguard monitor recordings/demo.blf --rerun spawn      the same (a positional log is played)
  squealguard monitor -i udp_multicast -c ff11::5347 --config drive.toml    then, in another terminal,
  python -m can.player -i udp_multicast -c ff11::5347 drive.blf     python-can's own player

The bus options are python-can's (python -m can.logger, can.player): -i/--interface, -c/--channel,
-b/--bitrate, --fd, --data-bitrate, --bus-kwargs. The live console (stdout; stderr with --json) shows a banner, one
line per squeal opened or closed and per resonance alarm as it is published, and a status line
(operating point, frames/s, lost frames, lag) redrawn in place on a terminal, a plain line every
--status-interval seconds on a pipe; colours only on a terminal, never with NO_COLOR or --no-color.

Stops on Ctrl-C or SIGTERM (the store stays consistent; open events are closed and the run is
marked partial), after --duration seconds, or --idle-timeout seconds without frames after the
first frame (before it: --first-frame-timeout). With --play the run ends when the log has been played.
exit codes: 0 done (also when stopped); 1 data was lost or the --play log could not be played
to its end (the run is partial, its detail says why); 2 usage error, or the store failed (the
run is marked interrupted, its open events stay open: docs/faults.md)."""


#: Before the first frame of a --play log (sent at once): how long to wait for it by default.
PLAY_FIRST_FRAME_TIMEOUT_S = 10.0
#: After the last frame of a --play log: how long without frames ends the run by default.
PLAY_IDLE_TIMEOUT_S = 2.0


def bitrate(text: str) -> int:
    """An argparse ``type``: a bit rate in bit/s, a positive integer (python-can's ``-b`` is an int too)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a bit rate in bit/s (an integer), got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a bit rate > 0 bit/s, got {text!r}")
    return value


def bus_kwarg(text: str) -> tuple[str, Any]:
    """An argparse ``type``: ``KEY=VALUE`` of ``--bus-kwargs``, the value converted as python-can's CLI does."""
    from can.util import cast_from_string

    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (a keyword argument of can.Bus), got {text!r}")
    return key, cast_from_string(value)


def configure(parser: argparse.ArgumentParser) -> None:
    bus = parser.add_argument_group("bus", "python-can's bus options (as in python -m can.logger and can.player)")
    bus.add_argument("-i", "--interface", default="virtual",
                     help="python-can interface (default virtual; socketcan on a vehicle; udp_multicast …)")
    bus.add_argument("-c", "--channel", default="squealguard", metavar="CHANNEL",
                     help="bus channel (default squealguard; can0, vcan0, a multicast group …)")
    bus.add_argument("-b", "--bitrate", type=bitrate, metavar="BITRATE", help="bit rate of the CAN bus (bit/s)")
    bus.add_argument("--fd", action="store_true", help="open the bus in CAN FD mode")
    bus.add_argument("--data-bitrate", type=bitrate, metavar="DATA_BITRATE",
                     help="bit rate of the CAN FD data phase (bit/s; with --fd)")
    bus.add_argument("--bus-kwargs", nargs="+", type=bus_kwarg, metavar="BUS_KWARG", default=[],
                     help="more keyword arguments of can.Bus, KEY=VALUE (numbers and True/False converted as "
                          "python-can does), e.g. --bus-kwargs port=43114 receive_own_messages=False; put a "
                          "positional LOG before it")
    add_dbc_option(parser, "DBC of the bus (default: squealguard's own)")
    add_config_option(parser)
    add_mapping_option(parser)
    play = parser.add_argument_group("playing a log", "a CAN log onto the virtual bus in real time, in this process")
    play.add_argument("log", nargs="?", type=Path, metavar="LOG",
                      help="CAN log to play onto the virtual bus (as can.player's input file); implies --play")
    play.add_argument("--play", nargs="?", const=True, default=None, metavar="LOG",
                      help="play LOG (given here or as the positional argument) onto the virtual bus")
    play.add_argument("--speed", type=positive_number, default=1.0, help="replay speed of --play (default 1.0)")
    stops = parser.add_argument_group("stopping")
    stops.add_argument("--duration", type=positive_number, metavar="S", help="stop after this many seconds")
    stops.add_argument("--idle-timeout", type=positive_number, metavar="S", default=None,
                       help="stop when no frame came for this long after the last one, counted from the first frame "
                            f"(default: {PLAY_IDLE_TIMEOUT_S:g} s with --play, never without)")
    stops.add_argument("--first-frame-timeout", type=positive_number, metavar="S", default=None,
                       help="stop when no first frame came within this long of the start (default: "
                            f"{PLAY_FIRST_FRAME_TIMEOUT_S:g} s with --play, wait for ever without)")
    add_json_option(parser, "print the run's result as JSON at the end (the live console then goes to stderr)")
    add_console_options(parser)
    add_sink_options(parser)
    parser.set_defaults(func=run_monitor)


def play_log(args: argparse.Namespace) -> Path | None:
    """The log to play: ``--play LOG``, or the positional ``LOG`` (with or without a bare ``--play``)."""
    given = args.play if isinstance(args.play, str) else None
    if given is not None and args.log is not None and Path(given) != args.log:
        raise UsageError(f"two logs to play: --play {given} and {args.log}; give one")
    if args.play is True and args.log is None:
        raise UsageError("--play needs a CAN log: squealguard monitor --play LOG")
    if given is not None:
        return Path(given)
    return args.log


def bus_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``can.Bus`` keyword arguments of the bus options (python-can's names)."""
    if args.data_bitrate is not None and not args.fd:
        raise UsageError("--data-bitrate is the bit rate of the CAN FD data phase: give --fd as well")
    kwargs: dict[str, Any] = dict(args.bus_kwargs)
    reserved = sorted(set(kwargs) & {"interface", "channel", "bitrate", "fd", "data_bitrate"})
    if reserved:
        raise UsageError(f"--bus-kwargs {', '.join(reserved)}: use the option of its own (-i, -c, -b, --fd, "
                         "--data-bitrate)")
    if args.fd:
        kwargs["fd"] = True
    if args.bitrate is not None:
        kwargs["bitrate"] = args.bitrate
    if args.data_bitrate is not None:
        kwargs["data_bitrate"] = args.data_bitrate
    return kwargs


def _bus_text(args: argparse.Namespace) -> str:
    parts = [f"{args.interface}:{args.channel}"]
    if args.fd:
        parts.append("CAN FD")
    if args.bitrate is not None:
        parts.append(f"{args.bitrate} bit/s")
    if args.data_bitrate is not None:
        parts.append(f"data phase {args.data_bitrate} bit/s")
    parts.extend(f"{key}={value!r}" for key, value in args.bus_kwargs)
    return ", ".join(parts)


def _stops_text(play: Path | None, idle: float | None, first: float | None, duration: float | None) -> str:
    parts = ["Ctrl-C or SIGTERM"]
    if play is not None:
        parts.append("the log played")
    if duration is not None:
        parts.append(f"after {duration:g} s")
    if idle is not None:
        parts.append(f"{idle:g} s without frames")
    parts.append("no first frame in " + (f"{first:g} s" if first is not None else "any time: waits for it"))
    return ", ".join(parts)


def run_monitor(args: argparse.Namespace) -> int:
    from squealguard.ingest.live import LiveCanSource, check_play_log
    from squealguard.ingest.mapping import load_mapping

    log_path = play_log(args)
    if log_path is not None:
        if args.interface != "virtual":
            raise UsageError("--play streams a log onto a virtual bus: use it with --interface virtual (to play "
                             "onto another interface, use python-can's player: python -m can.player -i … -c … LOG)")
        check_play_log(log_path, speed=args.speed)  # one line, exit 2, before anything starts
    config = load_config_for(log_path, args.config)
    stop = threading.Event()
    playing = log_path is not None
    idle = args.idle_timeout if args.idle_timeout is not None else (PLAY_IDLE_TIMEOUT_S if playing else None)
    first = (args.first_frame_timeout if args.first_frame_timeout is not None
             else (PLAY_FIRST_FRAME_TIMEOUT_S if playing else None))
    bus_kwargs = bus_options(args)
    if args.interface == "virtual":
        bus_kwargs.setdefault("preserve_timestamps", True)
    try:
        source = LiveCanSource(interface=args.interface, channel=args.channel, dbc=args.dbc,
                               mapping=load_mapping(args.mapping or config.mapping), idle_timeout_s=idle,
                               first_frame_timeout_s=first, duration_s=args.duration, until=stop,
                               bus_kwargs=bus_kwargs)
    except UsageError:
        raise  # ingest.live.BusOpenError: already one line naming the interface
    except (OSError, ValueError, ImportError) as exc:
        raise UsageError(f"cannot open CAN interface {args.interface!r} channel {args.channel!r}: {exc}") from None
    wheels, vehicle = wheel_configs(source, config, f"{args.interface}:{args.channel}")
    started = datetime.now(UTC)
    run_id = f"live-{vehicle}-{started.strftime('%Y%m%dT%H%M%SZ')}"
    store = open_store(args)
    sinks = build_sinks(args, wheels)
    banner = [("bus", _bus_text(args))]
    if log_path is not None:
        banner.append(("play", f"{log_path} at {args.speed:g}× real time onto the bus (its timestamps kept)"))
    banner += [("dbc", str(source.dbc.path)), ("store", str(store.path.absolute())),
               ("stops", _stops_text(log_path, idle, first, args.duration))]
    console = make_console(args, banner, sinks, counters=source.counters)
    if console is not None:
        sinks.append(console)  # last: its line for an event comes right after Zenoh published it
    run = run_info(run_id, vehicle, wheels, f"{args.interface}:{args.channel}", live=True)
    player = None
    if log_path is not None:
        player = source.player(log_path, speed=args.speed, stop=stop)  # its failure: in source.report, partial
    try:
        with stop_on_sigterm():  # SIGTERM as Ctrl-C: the run ends there, partial, "stopped by SIGTERM"
            pipeline = Pipeline(source, wheels, run, store, run_id, sinks)
            if player is not None:
                player.start()
            t0 = time.perf_counter()
            result = pipeline.run()
    finally:
        stop.set()
        if player is not None:
            player.join(timeout=5)
        source.close()  # shuts the bus down (python-can warns about a bus left open)
    squeal = result.closed_squeal
    resonant = [e for e in squeal if e.data.get("resonant")]
    report = source.report
    problems = input_summary(report, report.start_ns)  # times from the run's first sample
    if args.json:
        print(json.dumps(jsonable({"schema": "squealguard.monitor", "schema_version": 1, "run_id": run_id,
                          "partial": result.partial, "detail": result.detail,
                          "no_data_reason": result.no_data_reason, "wheel_unknowns": result.wheel_unknowns,
                          "input": problems,
                          "wall_seconds": time.perf_counter() - t0, "frames": report.frames,
                          "play_started_ns": None if player is None else player.started_ns,
                          "error_frames": report.error_frames, "bus_errors": report.bus_errors,
                          "events": [e.to_dict() for e in result.events if not e.is_open],
                          "wheels": result.wheels, "sink_errors": [f.to_dict() for f in result.sink_errors]}),
                         indent=2, allow_nan=False))
    else:
        events_text = ("squeal events unknown (no data)" if result.no_data_reason
                       else f"{len(squeal)} squeal events, {len(resonant)} resonance alarms")
        print(f"squealguard monitor {run_id}: {report.frames} frames, {report.error_frames} error frames, "
              f"{events_text}" + (f"; stopped: {result.detail}" if result.detail else ""))
        if result.no_data_reason:
            print(f"  no data: {result.no_data_reason}")
        for line in input_lines(problems):
            print(line)
        for wheel, state in result.wheels.items():
            risk = state.get("risk")  # the one risk definition, from the store at the end (docs/risk.md)
            unknown = result.no_data_reason or result.wheel_unknowns.get(wheel)
            if state.get("damage_this_run") is None or unknown:  # this run's damage: known, or why not
                why = unknown or "; ".join(f"{n}× {r}" for r, n in state["damage_unknown_reasons"].items())
                damage = f"damage unknown this run ({why}); "
            else:
                damage = f"damage {state['damage_this_run']:.3g} this run; "
            print(f"wheel {wheel} ({state['wheel_id']}): {damage}"
                  + ("risk unknown (no store)" if risk is None else f"risk {risk_text(risk)}"))
            drift = calibration_drift_line(wheel, calibration_drift(e.data for e in squeal if e.wheel == wheel))
            if drift:  # the calibration against this run's hub accelerometer (docs/sensors.md)
                print(f"  {drift}")
        for problem in report.bus_errors[:5]:
            print(f"bus error: {problem}")
        for failure in result.sink_errors:
            print(f"SINK FAILED: {failure.describe()} (every event is in the store)")
    store.close()
    return 1 if result.partial and not result.interrupted else 0
