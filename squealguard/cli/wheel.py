"""``squealguard wheel show`` and ``wheel list``: a wheel's life and risk from the event store.

Both show the one risk definition (``squealguard.service.risk.wheel_risk``, docs/risk.md): level and
rule, cumulative damage with its S–N range, damage rates and remaining life.
"""

from __future__ import annotations

import argparse
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from squealguard.cli.formatting import fmt
from squealguard.cli.options import add_json_option, add_store_option, open_store
from squealguard.detectors.events import jsonable
from squealguard.errors import UsageError
from squealguard.ingest.blocks import NS_PER_S

DESCRIPTION = "What the store knows about wheels: their life and risk."

EPILOG = """\
examples:
  squealguard wheel list
  squealguard wheel show front
  squealguard wheel show sim-bicycle-01/front --json

The risk (level and the rule that gave it, cumulative damage with its range over the S–N
alternatives, damage rates, remaining life) is the one every command shows: docs/risk.md."""

WHEEL_SCHEMA_VERSION = 1


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="wheel_command", metavar="SUBCOMMAND", required=True)
    show = sub.add_parser("show", help="history, cumulative damage and risk of one wheel",
                          epilog="example:\n  squealguard wheel show front\n\nThe risk rule: docs/risk.md",
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    show.add_argument("wheel_id", metavar="ID")
    add_json_option(show, "print the risk and history as one JSON object")
    add_store_option(show)
    show.set_defaults(func=run_wheel_show)
    listing = sub.add_parser("list", help="every wheel with its cumulative damage and risk")
    add_json_option(listing, "print the wheels as one JSON object")
    add_store_option(listing)
    listing.set_defaults(func=run_wheel_list)
    from squealguard.cli.wheel_calibrate import configure_calibrate

    configure_calibrate(sub)


#: What ``wheel show`` reads of each squeal event's data.
HISTORY_DATA_KEYS = ("frequency_hz", "resonant", "damage", "damage_by_sn_curve", "damage_unknown_reason")


def _sn_range(data: dict[str, Any]) -> list[float] | None:
    values = [v for v in (data.get("damage_by_sn_curve") or {}).values() if v is not None]
    return [min(values), max(values)] if values else None


def run_wheel_show(args: argparse.Namespace) -> int:
    from squealguard.service.risk import wheel_risk

    store = open_store(args, create=False)
    try:
        # only the fields shown (SQLite takes them out of each payload), the recordings in one query
        events = store.events(wheel_id=args.wheel_id, kind="squeal", tracks=False, data_keys=HISTORY_DATA_KEYS)
        used = {e["recording_id"] for e in events}
        recordings = {r.recording_id: r for r in store.recordings() if r.recording_id in used}
        risk = wheel_risk(store, args.wheel_id) if events else None
        known = "" if events else ", ".join(w for w, _, _ in store.wheels()) or "none"
        store_path = str(store.path)
    finally:
        store.close()
    if risk is None:
        raise UsageError(f"wheel {args.wheel_id!r}: no events in the store {store_path}; known wheels: {known}")
    history = []
    running: float | None = 0.0
    for e in events:
        d = e["data"]
        closed = e["end_ns"] is not None
        if closed and running is not None:
            running = running + d["damage"] if isinstance(d.get("damage"), int | float) else None
        history.append({"event_id": e["event_id"], "start_ns": e["start_ns"], "end_ns": e["end_ns"],
                        "frequency_hz": d.get("frequency_hz"), "resonant": d.get("resonant"),
                        "damage": d.get("damage"), "damage_sn_range": _sn_range(d),
                        "damage_unknown_reason": d.get("damage_unknown_reason"),
                        "cumulative_damage": running if closed else None, "recording_id": e["recording_id"],
                        "recording": recordings[e["recording_id"]].path if recordings.get(e["recording_id"])
                        else None, "recording_status": e["recording_status"],
                        "payload_damaged": e.get("payload_damaged")})
    if args.json:
        print(json.dumps(jsonable({"schema": "squealguard.wheel", "schema_version": WHEEL_SCHEMA_VERSION,
                          "wheel_id": args.wheel_id, "store": store_path, "cumulative_damage": risk.cumulative_damage,
                          "risk": risk.to_json(), "events": history}), indent=2, allow_nan=False))
        return 0
    print(f"wheel {args.wheel_id} (store {store_path}): {risk.squeal_events} squeal events in "
          f"{risk.recordings} recordings")
    for line in risk_lines(risk):
        print(f"  {line}")
    print(f"{'time (UTC)':<20} {'f Hz':>7} {'res':>4} {'damage':>9} {'S–N range':>17} {'cumulative':>10}  recording")
    names: dict[str | None, str] = {}
    for h in history:
        when = _utc(h["start_ns"])
        name = names.get(h["recording"])
        if name is None:
            name = names[h["recording"]] = Path(h["recording"] or "?").name
        status = "" if h["recording_status"] == "complete" else f" ({h['recording_status']})"
        status += " (stored payload damaged)" if h["payload_damaged"] else ""
        sn = h["damage_sn_range"]
        sn_text = "-" if sn is None else f"{sn[0]:.2e}–{sn[1]:.2e}"
        damage = fmt(h["damage"], "9.2e") if h["damage"] is not None or h["end_ns"] is None else "unknown"
        print(f"{when:<20} {fmt(h['frequency_hz'], '7.1f'):>7} {'yes' if h['resonant'] else '':>4} "
              f"{damage:>9} {sn_text:>17} {fmt(h['cumulative_damage'], '10.4g'):>10}  "
              f"{name}{status}")
    return 0


def _utc(t_ns: Any) -> str:
    """A time as UTC text; ``?`` for one no calendar holds (a damaged store)."""
    try:
        return datetime.fromtimestamp(t_ns / NS_PER_S, tz=UTC).strftime("%Y-%m-%d %H:%M:%S")
    except (TypeError, ValueError, OverflowError, OSError):
        return "?"


def risk_lines(risk: Any) -> list[str]:
    """A :class:`~squealguard.service.risk.WheelRisk` as a few lines of text (``wheel show``)."""
    levels = ", ".join(f"{name} {level}" for name, level in risk.level_by_sn_curve)
    lines = [f"risk {risk.rule}",
             f"cumulative damage {risk.damage_text()} (Miner; 1 = expected spoke failure)",
             f"damage rate {risk.rates_text()}",
             f"remaining life at that rate: {risk.life_text()}"]
    if levels:
        lines.append(f"level under each S–N curve: {levels}")
    lines.extend(f"note: {n}" for n in risk.notes)
    return lines


def run_wheel_list(args: argparse.Namespace) -> int:
    from squealguard.service.risk import wheel_risk

    store = open_store(args, create=False)
    try:
        risks = [wheel_risk(store, wheel_id) for wheel_id, _, _ in store.wheels()]
        store_path = str(store.path)
    finally:
        store.close()
    if args.json:
        print(json.dumps(jsonable({"schema": "squealguard.wheels", "schema_version": WHEEL_SCHEMA_VERSION,
                                   "store": store_path, "wheels": [r.to_json() for r in risks]}),
                         indent=2, allow_nan=False))
        return 0
    if not risks:
        print(f"no wheels in the store {store_path}")
    for r in risks:
        print(f"{r.wheel_id:<20} risk {r.level.upper():<8} cumulative damage {r.damage_text()}, "
              f"remaining life {r.life_text()}, {r.squeal_events} squeal events  [{r.rule}]")
    return 0
