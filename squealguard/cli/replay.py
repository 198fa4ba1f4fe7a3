"""``squealguard replay``: a recorded drive through the whole pipeline."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from squealguard.cli.formatting import fmt as _fmt
from squealguard.cli.formatting import input_lines, input_summary
from squealguard.cli.formatting import twist_amplitude as _twist
from squealguard.cli.options import (
    add_console_options,
    add_json_option,
    add_recording_options,
    add_sink_options,
    add_time_window_options,
    build_sinks,
    make_console,
    open_store,
    time_window,
    window_text,
)
from squealguard.detectors.events import RESONANT, RISK_ORDER, event_json, jsonable
from squealguard.errors import InputError, UsageError
from squealguard.ingest.blocks import NS_PER_S
from squealguard.ingest.source import Source
from squealguard.recordings import example_file
from squealguard.service.assembly import (
    DEMO_RECORDING_NAME,
    open_recording,
    run_info,
)
from squealguard.service.identity import recording_id as identity_recording_id
from squealguard.service.pipeline import Pipeline, RunResult, StopRequested, progress_printer
from squealguard.service.store import fingerprint
from squealguard.service.virtual_sensor import VIRTUAL_SENSOR_DRIFT

log = logging.getLogger(__name__)

REPLAY_SCHEMA_VERSION = 1

DESCRIPTION = ("Replay a recorded drive (MCAP or CAN log) through detectors and twin; store the events, "
               "publish them on Zenoh and optionally show them in Rerun.")

EPILOG = """\
examples:
  squealguard replay                                   the shipped demo drive
  squealguard replay drive.mcap --rerun save drive.rrd
  squealguard replay drive.blf --dbc bus.dbc --config bike.toml --json
  squealguard replay drive.mcap --realtime --zenoh-listen tcp/127.0.0.1:7448

The summary lists every squeal event: start and end, frequency, resonance with the
hub–rim mode (distance in half-power bandwidths), twist (measured by the hub
accelerometer / predicted by the twin from the caliper), spoke damage (Miner).
exit codes: 0 complete: every damage and risk printed was computed;
  1 incomplete: the input was damaged (what was read is kept), none of its frames matched
    the DBC, the window held no data, or a damage or risk is unknown (the summary says why);
  2 usage error or unusable input.
JSON output: docs/service.md; what can be unknown: docs/unknowns.md"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", nargs="?", type=Path,
                        help=f"MCAP or CAN log (default: the shipped {DEMO_RECORDING_NAME})")
    add_recording_options(parser, config_help="vehicle and wheel description (default: the recording's metadata, "
                                              "or FILE.toml next to the recording)")
    add_time_window_options(parser)
    parser.add_argument("--realtime", action="store_true", help="pace the replay by the recording's clock")
    add_json_option(parser, "print one JSON object instead of the summary")
    add_console_options(parser, when="; with --realtime only")
    add_sink_options(parser)
    parser.set_defaults(func=run_replay)


def run_replay(args: argparse.Namespace) -> int:
    if args.recording is None:
        try:
            recording = example_file(DEMO_RECORDING_NAME)
        except FileNotFoundError as exc:
            raise UsageError(f"no recording given and {exc}; give a recording: squealguard replay FILE") from None
    else:
        recording = args.recording
    if not recording.exists():
        raise InputError(f"{recording}: no such file")
    window = time_window(args)
    source, wheels, vehicle = open_recording(recording, args.config, args.mapping, args.dbc, window)
    content_id = fingerprint(recording)
    recording_id = identity_recording_id(content_id, vehicle)  # content and vehicle: docs/identity.md
    legacy_id = recording_id
    if window is not None:
        recording_id += f"@{window_text(args.start, args.end)}"  # @0-30, @6-end (docs/identity.md)
        legacy_id += f"@{args.start}-{args.end}"  # before issue 14: @None-30.0, @6.0-None
    store = open_store(args)
    if window is not None and store.adopt_recording_id(legacy_id, recording_id):
        log.info("store %s: the run %s is now %s", store.path, legacy_id, recording_id)
    for row in store.interrupted:
        log.warning("store %s: an earlier run of %s was interrupted; its events are kept and marked", store.path,
                    row.path)
    sinks = build_sinks(args, wheels)
    console = None
    if args.realtime:  # the live console, as monitor's (docs/service.md §6), last: after Zenoh published
        console = make_console(args, [("recording", str(recording)), ("store", str(store.path.absolute()))], sinks,
                               counters=lambda: _replay_counters(source))
        if console is not None:
            sinks.append(console)
    total = _duration_hint(source)
    run = run_info(recording_id, vehicle, wheels, str(recording), live=False)
    quiet = args.json or console is not None
    pipeline = Pipeline(source, wheels, run, store, recording_id, sinks, realtime=args.realtime,
                        progress=None if quiet else progress_printer(total, f"replay {recording.name}"))
    try:
        with stop_on_sigterm():
            result = pipeline.run()
    finally:
        if sys.stderr.isatty() and not quiet:
            sys.stderr.write("\n")
    report = source.report
    same = result.same_drive  # the pipeline asked the store (docs/identity.md)
    summary = replay_summary(result, recording, recording_id, store, report)
    summary["same_drive"] = same.as_dict() if same else None  # counted once: docs/identity.md
    store.close()
    if same is not None:
        log.warning("%s", same.note())
    if args.json:
        print(json.dumps(jsonable(summary), indent=2, allow_nan=False))
    else:
        print(format_summary(summary))
    for unknown in summary["unknowns"]:  # stdout may be a pipe into jq: say it on stderr as well
        where = "" if unknown["wheel"] is None else f"wheel {unknown['wheel']}: "
        log.warning("%s: %s%s unknown: %s", recording, where, unknown["what"], unknown["reason"])
    return 1 if result.incomplete else 0


@contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """SIGTERM handled as Ctrl-C while the block runs (:class:`StopRequested`: the run ends interrupted, with the
    store consistent), once; nothing is changed outside the main thread (signals are delivered there only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)

    def stop(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not break the cleanup
        raise StopRequested("stopped by SIGTERM")

    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _replay_counters(source: Source) -> dict[str, int]:
    """The console's counters of a recording: frames of a CAN log (none for MCAP) and frames lost in it."""
    report = source.report
    return {"lost_frames": report.lost_frames, **({"frames": report.frames} if report.frames else {})}


def _duration_hint(source: Source) -> float | None:
    try:
        return float(source.metadata().get("squealguard.run", {}).get("duration_s"))
    except (TypeError, ValueError):
        return None


def replay_summary(result: RunResult, recording: Path, recording_id: str, store: Any, report: Any) -> dict:
    """The documented JSON object of ``replay --json`` (docs/service.md, docs/unknowns.md)."""
    squeal = result.closed_squeal
    events = [e for e in result.events if not e.is_open]
    wheels = {}
    unknowns: list[dict[str, Any]] = []
    if result.no_data_reason:
        unknowns.append({"what": "data", "wheel": None, "reason": f"no data: {result.no_data_reason}"})
    for wheel, state in result.wheels.items():
        wheel_squeal = [e for e in squeal if e.wheel == wheel]
        searched = _squeal_unknown(result, wheel)  # why this run could not look for squeal (None: it could)
        twists = [t for t in (_twist(e.data) for e in wheel_squeal) if t is not None]
        damage = _damage_facts(state, wheel_squeal, searched)
        risk = wheel_risk_summary(state, searched)
        wheels[wheel] = {
            "wheel_id": state["wheel_id"],
            "squeal_events": None if searched else len(wheel_squeal),
            "squeal_unknown_reason": searched,
            "resonance_alarms": None if searched else sum(1 for e in wheel_squeal if e.data.get(RESONANT)),
            "max_twist_rad": None if searched or (wheel_squeal and not twists) else max(twists, default=0.0),
            **damage,
            **risk,
            "hub_mode": state["hub_mode"],
            "hub_mode_twin_hz": state["hub_mode_twin_hz"],
            "brake_applications": state["brake_applications"],
            "virtual_sensor_drift": calibration_drift(e.data for e in wheel_squeal),
        }
        if searched and not result.no_data_reason:
            unknowns.append({"what": "squeal", "wheel": wheel, "reason": searched})
        if damage["damage_unknown_reason"] and not searched:
            unknowns.append({"what": "damage", "wheel": wheel, "reason": damage["damage_unknown_reason"]})
        if risk["risk_unknown_reason"] and not searched:
            unknowns.append({"what": "risk", "wheel": wheel, "reason": risk["risk_unknown_reason"]})
    known = [w for w in wheels.values() if w["damage_this_run"] is not None]
    all_known = bool(wheels) and len(known) == len(wheels) and not result.no_data_reason
    base_ns = report.start_ns
    return {
        "schema": "squealguard.replay", "schema_version": REPLAY_SCHEMA_VERSION,
        "recording": str(recording), "recording_id": recording_id, "vehicle": result.run.vehicle,
        "recording_start_ns": base_ns,
        "store": str(store.path), "partial": result.partial, "detail": result.detail,
        "complete": not result.incomplete, "no_data_reason": result.no_data_reason, "unknowns": unknowns,
        "data_seconds": result.data_seconds, "wall_seconds": result.wall_seconds,
        "realtime_factor": result.data_seconds / result.wall_seconds if result.wall_seconds > 0 else None,
        "summary": {
            "squeal_events": None if result.no_data_reason else len(squeal),
            "resonance_alarms": None if result.no_data_reason else sum(1 for e in squeal if e.data.get(RESONANT)),
            "hub_mode_drift_events": None if result.no_data_reason else sum(1 for e in events
                                                                              if e.kind == "hub_mode_drift"),
            "max_twist_rad": None if result.no_data_reason else max(
                (w["max_twist_rad"] or 0.0 for w in wheels.values()), default=0.0),
            "damage_this_run": sum(w["damage_this_run"] for w in known) if all_known else None,
            "damage_this_run_known_part": sum(w["damage_this_run_known_part"] for w in wheels.values()),
            "damage_unknown_reason": None if all_known else "; ".join(
                f"{wheel}: {w['damage_unknown_reason']}" for wheel, w in wheels.items()
                if w["damage_unknown_reason"]) or "no wheel",
        },
        "wheels": wheels,
        "events": [event_json(e) for e in events],
        "sinks": result.sinks,
        "sink_errors": [f.to_dict() for f in result.sink_errors],
        "input": {**input_summary(report, base_ns), "no_data_reason": result.no_data_reason},
    }


def calibration_drift(events: Iterable[dict[str, Any]]) -> dict[str, Any] | None:
    """A wheel's squeal events with both sensors checked against its calibration (docs/sensors.md): how many were
    checked, how many drifted beyond the calibration's uncertainty, the range of their transfer ratios; None when
    none was checked (no calibration or no hub channel)."""
    checks = [d[VIRTUAL_SENSOR_DRIFT] for d in events if isinstance(d.get(VIRTUAL_SENSOR_DRIFT), dict)]
    if not checks:
        return None
    ratios = [c["gain_ratio"] for c in checks if c.get("gain_ratio") is not None]
    return {"calibration": checks[0].get("calibration"), "events_checked": sum(c.get("drift") is not None
                                                                               for c in checks),
            "events_unchecked": sum(c.get("drift") is None for c in checks),
            "drift_events": sum(c.get("drift") is True for c in checks),
            "gain_ratio_range": [min(ratios), max(ratios)] if ratios else None}


def calibration_drift_line(wheel: str, drift: dict[str, Any] | None) -> str | None:
    """The summary's warning when squeal events drifted from the wheel's calibration (None: none did)."""
    if not drift or not drift["drift_events"]:
        return None
    low, high = drift["gain_ratio_range"]
    return (f"CALIBRATION DRIFT ({wheel}): {drift['drift_events']} of {drift['events_checked']} squeal events show "
            f"{low:.3g}–{high:.3g}× the calibration's caliper-to-hub transfer, beyond its uncertainty: "
            f"{drift['calibration']} no longer holds for this wheel; calibrate it again")


def _squeal_unknown(result: RunResult, wheel: str) -> str | None:
    """Why the run could not look for squeal on ``wheel`` (no data at all, or none on its squeal channel)."""
    if result.no_data_reason:
        return f"no data: {result.no_data_reason}"
    return result.wheel_unknowns.get(wheel)


def _damage_facts(state: dict[str, Any], squeal: list, searched: str | None) -> dict[str, Any]:
    """A wheel's damage this run and cumulative, None with the reason when unknown (never 0)."""
    run_unknown = int(state.get("damage_this_run_unknown_events", 0))
    reasons = state.get("damage_unknown_reasons") or {}
    this_run = state.get("damage_this_run")
    if searched:
        reason = searched
        this_run = None
    elif this_run is None:
        reason = "; ".join(f"{n} of {len(squeal)} squeal events: {r}" for r, n in reasons.items())
    else:
        reason = None
    cumulative = None if searched else state.get("cumulative_damage")  # an unread drive's damage is unknown
    stored_unknown = int(state.get("damage_unknown_events", 0)) - run_unknown
    cumulative_reason = None
    if cumulative is None:
        parts = [reason] if reason else []
        if stored_unknown:
            parts.append(f"{stored_unknown} stored squeal events of this wheel have an unknown damage")
        cumulative_reason = "; ".join(parts) or "unknown"
    return {
        "damage_known": this_run is not None and cumulative is not None,
        "damage_this_run": this_run,
        "damage_this_run_known_part": state.get("damage_this_run_known_part", 0.0),
        "damage_unknown_events": run_unknown,
        "damage_unknown_reason": reason,
        "cumulative_damage": cumulative,
        "cumulative_damage_known_part": state.get("cumulative_damage_known_part", 0.0),
        "cumulative_damage_unknown_events": int(state.get("damage_unknown_events", 0)),
        "cumulative_damage_unknown_reason": cumulative_reason,
    }


def wheel_risk_summary(state: dict[str, Any], searched: str | None) -> dict[str, Any]:
    """The risk part of a wheel's summary: ``risk_level`` (None when unknown, never ``low`` then), its rule
    and the reason when unknown, and the wheel's ``risk`` object.

    The risk line of replay's summary: the level and rule are the wheel's, from the store
    (``state["risk"]``, ``squealguard.service.risk``); a run that could not look at the wheel knows none.
    """
    risk = state.get("risk")
    level = None if risk is None else risk.get("level")
    rule = None if risk is None else risk.get("rule")
    if searched:
        return {"risk_level": None, "risk_rule": rule, "risk_unknown_reason": searched, "risk": risk}
    if level is None or level not in RISK_ORDER:
        reason = rule or "no risk computed for this wheel"
        return {"risk_level": None, "risk_rule": rule, "risk_unknown_reason": reason, "risk": risk}
    return {"risk_level": level, "risk_rule": rule, "risk_unknown_reason": None, "risk": risk}


def _damage_text(w: dict[str, Any]) -> str:
    if w["damage_this_run"] is not None:
        run = f"damage {w['damage_this_run']:.3g} this run"
    else:
        known = (f"; known part {w['damage_this_run_known_part']:.3g}" if w["damage_this_run_known_part"] else "")
        run = f"damage unknown this run ({w['damage_unknown_reason']}{known})"
    if w["cumulative_damage"] is not None:
        return f"{run}, {w['cumulative_damage']:.3g} cumulative"
    if w["damage_unknown_reason"] and w["cumulative_damage_unknown_events"] == w["damage_unknown_events"]:
        return f"{run}, cumulative unknown (≥ {w['cumulative_damage_known_part']:.3g} known)"
    return (f"{run}, cumulative unknown (≥ {w['cumulative_damage_known_part']:.3g} known; "
            f"{w['cumulative_damage_unknown_reason']})")


def _risk_text(w: dict[str, Any]) -> str:
    """The risk of the wheel's line (the risk engineer's ``risk`` object gives the rule)."""
    risk = w.get("risk")
    if w["risk_level"] is None:
        reason = w["risk_unknown_reason"]
        return f"risk {reason}" if reason.startswith("UNKNOWN") else f"risk UNKNOWN ({reason})"
    if risk is None:
        return f"risk {w['risk_level'].upper()}"
    return f"risk {risk_text(risk)}"


def risk_text(risk: dict[str, Any]) -> str:
    """A wheel's ``risk`` object (``WheelRisk.to_json``, docs/risk.md) in words: the rule, the cumulative
    damage with its range over the S–N alternatives and the remaining life."""
    sn = risk.get("damage_range")
    damage = ("unknown" if risk.get("cumulative_damage") is None else f"{risk['cumulative_damage']:.3g}"
              + ("" if sn is None else f" (S–N range {sn[0]:.2g}–{sn[1]:.2g})"))
    life = risk.get("remaining_life_squeal_h")
    km = risk.get("remaining_life_km")
    life_text = (f"unknown ({risk.get('remaining_life_reason')})" if life is None
                 else f"{life:.3g} h of squeal" + ("" if km is None else f" or {km:.3g} km"))
    return f"{risk['rule']} [wheel's stored life: damage {damage}, remaining life {life_text}]"


def format_summary(summary: dict) -> str:
    lines = [f"squealguard replay: {summary['recording']} ({summary['data_seconds']:.1f} s of data in "
             f"{summary['wall_seconds']:.1f} s{'' if not summary['partial'] else ', PARTIAL INPUT'}"
             f"{', NO DATA' if summary['no_data_reason'] else ''})"]
    if summary["no_data_reason"]:
        lines.append(f"  no data: {summary['no_data_reason']}")
    if summary["partial"]:
        lines.append(f"  input damaged: {summary['detail']}")
    lines.extend(input_lines(summary["input"]))
    for failure in summary["sink_errors"]:
        lines.append(f"  SINK FAILED: {failure['sink']} in {failure['method']}: {failure['error']} "
                     "(the run went on; every event is in the store)")
    squeal = [e for e in summary["events"] if e["kind"] == "squeal"]
    first = summary["recording_start_ns"] or min((e["start_ns"] for e in summary["events"]), default=0)
    if squeal:
        lines.append("")
        lines.append(f"  {'#':>2} {'wheel':<6} {'start s':>8} {'dur s':>6} {'f Hz':>7} {'dB':>5} {'resonance':>14} "
                     f"{'twist mrad':>12} {'twin':>9} {'damage':>9}  flags")
        for i, e in enumerate(squeal):
            d = e["data"]
            res = f"YES {d.get('distance_half_power_bandwidths', 0):.1f} bw" if d.get("resonant") else (
                f"no {d['distance_half_power_bandwidths']:.1f} bw" if d.get("distance_half_power_bandwidths")
                is not None else "-")
            meas, pred = d.get("twist_measured_rad"), d.get("twist_predicted_rad")
            twist = f"{_fmt(meas and meas * 1e3, '.3f')}/{_fmt(pred and pred * 1e3, '.3f')}"
            twist += "c" if d.get("twist_source") == "calibrated virtual sensor" else ""  # docs/sensors.md
            lines.append(
                f"  {i:>2} {e['wheel']:<6} {(e['start_ns'] - first) / NS_PER_S:8.2f} {e['end_s'] - e['start_s']:6.2f} "
                f"{d['frequency_hz']:7.1f} {d['level_db']:5.1f} {res:>14} {twist:>12} "
                f"{d.get('twin_health', '-'):>9} {_fmt(d.get('damage'), '9.2e', 'unknown'):>9}  "
                f"{','.join(e['degraded'])}")
        reference = (squeal[0]["data"].get("level_reference") or "dB re 1 unit RMS").replace("m/s^2", "m/s²")
        lines.append("  (twist: measured by the hub accelerometer / predicted by the twin from the caliper, c: through "
                     "the wheel's calibrated virtual sensor, its damage the upper bound; "
                     f"dB: vibration level, {reference})")
    elif summary["summary"]["squeal_events"] is None:
        lines.append("  squeal events unknown (no data)")
    else:
        lines.append("  no squeal events")
    drift = [e for e in summary["events"] if e["kind"] == "hub_mode_drift"]
    for e in drift:
        lines.append(f"  HUB–RIM MODE DRIFT: {e['data']['baseline_frequency_hz']:.1f} → "
                     f"{e['data']['frequency_hz']:.1f} Hz ({e['data']['drop_percent']:.1f} % softer): check the spokes")
    for wheel, w in summary["wheels"].items():
        drift = calibration_drift_line(wheel, w.get("virtual_sensor_drift"))
        if drift:
            lines.append(f"  {drift}")
    lines.append("")
    for wheel, w in summary["wheels"].items():
        hub = w["hub_mode"]
        hub_text = (f"hub–rim mode {hub['frequency_hz']:.1f} Hz identified (ζ {hub['damping_ratio']:.2%})" if hub
                    else f"hub–rim mode {w['hub_mode_twin_hz']:.1f} Hz (twin; not identified)")
        if w["squeal_events"] is None:
            why = "no data, above" if summary["no_data_reason"] else w["squeal_unknown_reason"]
            lines.append(f"wheel {wheel} ({w['wheel_id']}): squeal, twist and damage unknown ({why}), "
                         f"risk UNKNOWN ({why}); {hub_text}")
            continue
        twist = _fmt(None if w["max_twist_rad"] is None else w["max_twist_rad"] * 1e3, ".3f", "unknown")
        lines.append(f"wheel {wheel} ({w['wheel_id']}): {w['squeal_events']} squeal events, "
                     f"{w['resonance_alarms']} resonance alarms, max twist {twist} mrad, "
                     f"{_damage_text(w)}, {_risk_text(w)}; {hub_text}")
    if summary.get("same_drive"):
        lines.append(f"SAME DRIVE: {summary['same_drive']['note']}")
    lines.append(f"events stored in {summary['store']}")
    return "\n".join(lines)
