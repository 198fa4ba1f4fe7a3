"""``squealguard events``: the events the store holds."""

from __future__ import annotations

import argparse
import json
from datetime import UTC, datetime
from typing import Any

from squealguard.cli.formatting import fmt, twist_amplitude
from squealguard.cli.options import add_json_option, add_store_option, open_store
from squealguard.detectors.events import SPL_DBA, jsonable
from squealguard.errors import UsageError
from squealguard.ingest.blocks import NS_PER_S
from squealguard.service.store import MAX_TIME_NS

DESCRIPTION = "List the events the store holds (oldest first)."

EPILOG = """\
examples:
  squealguard events
  squealguard events --wheel front --since 2026-06-01T08:00:00 --kind squeal
  squealguard events --json
  squealguard events --wheel front --limit 0        # every event of the wheel, however many

The table shows the latest 1000 events of the selection unless --limit says otherwise;
--json prints all of them unless --limit is given."""

#: Rows of the table by default (the latest ones): a wheel of a large store holds 10⁴ events and more.
DEFAULT_TABLE_LIMIT = 1000


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--wheel", metavar="ID", help="only this wheel id")
    parser.add_argument("--since", metavar="TIME", help="ISO time (UTC) or seconds since the epoch")
    parser.add_argument("--kind", choices=("squeal", "hub_mode", "hub_mode_drift"))
    parser.add_argument("--limit", metavar="N", type=_limit, default=None,
                        help=f"only the latest N events, still oldest first; 0: all (default: {DEFAULT_TABLE_LIMIT} "
                        "in the table, all with --json)")
    add_json_option(parser, "print the events as one JSON array")
    add_store_option(parser)
    parser.set_defaults(func=run_events)


#: Latest ``--since`` (s since the epoch): the store's times are 64-bit nanoseconds (year 2262).
MAX_SINCE_S = MAX_TIME_NS / NS_PER_S


def parse_since(text: str | None) -> int | None:
    """``--since`` as nanoseconds since the epoch: an ISO time (UTC unless it says) or seconds.

    Raises
    ------
    UsageError
        For anything else, and for times before 1970 or after 2262 (NaN, inf, 1e300).
    """
    if text is None:
        return None
    try:
        seconds = float(text)
    except ValueError:
        try:
            moment = datetime.fromisoformat(text)
        except ValueError:
            raise UsageError(f"--since: expected an ISO time (2026-06-01T08:00:00) or seconds since the epoch, "
                             f"got {text!r}") from None
        if moment.tzinfo is None:
            moment = moment.replace(tzinfo=UTC)
        seconds = moment.timestamp()
    if not 0.0 <= seconds <= MAX_SINCE_S:  # also NaN
        raise UsageError(f"--since: {text!r} is not a time between 1970 and 2262 (ISO time or seconds since the "
                         "epoch)")
    return round(seconds * NS_PER_S)


def _utc(t_ns: Any) -> str:
    """An event's start as UTC text; ``?`` for a time no calendar holds (a damaged store)."""
    try:
        return datetime.fromtimestamp(t_ns / NS_PER_S, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
    except (TypeError, ValueError, OverflowError, OSError):
        return "?"


def _damage(event: dict) -> str:
    """A closed squeal's damage, ``unknown`` when it could not be computed (never blank or 0)."""
    damage = event["data"].get("damage")
    if damage is None and event["kind"] == "squeal" and event["end_ns"] is not None:
        return "unknown"
    return fmt(damage, "9.2e")


def _sn_range(data: dict) -> str:
    """The event's damage range over the S–N alternatives (docs/risk.md), ``-`` without one."""
    values = [v for v in (data.get("damage_by_sn_curve") or {}).values() if v is not None]
    return f"{min(values):.2e}–{max(values):.2e}" if values else "-"


def _limit(text: str) -> int:
    """``--limit``: a count of events, 0 for all."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number of events (0 for all), got {text!r}")
    return value


def run_events(args: argparse.Namespace) -> int:
    limit = args.limit if args.limit is not None else 0 if args.json else DEFAULT_TABLE_LIMIT
    since_ns = parse_since(args.since)
    store = open_store(args, create=False)
    try:  # one more than shown: whether earlier events were left out
        events = store.events(wheel_id=args.wheel, since_ns=since_ns, kind=args.kind,
                              tracks=args.json, last=limit + 1 if limit else None)  # tracks only for the full record
    finally:
        store.close()
    earlier = len(events) > limit if limit else False
    if earlier:
        events = events[1:]
    if args.json:
        print(json.dumps(jsonable(events), indent=2, allow_nan=False))  # strict JSON, whatever the store holds
        return 0
    if not events:
        print("no events")
        return 0
    sound = any(e["data"].get(SPL_DBA) is not None for e in events)  # a microphone: L_AFmax in dB(A)
    print(f"{'time (UTC)':<24} {'wheel':<10} {'kind':<15} {'f Hz':>7} {'res':>4} {'twist mrad':>10} "
          + (f"{'dB(A)':>6} " if sound else "") + f"{'damage':>9} {'S–N range':>17}  recording")
    for e in events:
        d = e["data"]
        when = _utc(e["start_ns"])
        twist = twist_amplitude(d)
        status = "" if e["recording_status"] == "complete" else f" ({e['recording_status']})"
        if e.get("payload_damaged"):
            status += " (stored payload damaged)"
        print(f"{when:<24} {e['wheel_id'] or e['wheel']:<10} {e['kind']:<15} {fmt(d.get('frequency_hz'), '7.1f'):>7} "
              f"{'yes' if d.get('resonant') else '':>4} {fmt(twist and twist * 1e3, '10.3f'):>10} "
              + (f"{fmt(d.get(SPL_DBA), '6.1f'):>6} " if sound else "")
              + f"{_damage(e):>9} {_sn_range(d):>17}  {e['recording_id'][:12]}{status}")
    if earlier:
        print(f"(the latest {limit} events shown; earlier ones left out: --limit 0 shows all, --since a time)")
    return 0
