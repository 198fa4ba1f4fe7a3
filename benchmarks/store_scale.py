"""Benchmark: does the event store stay interactive as a fleet's campaign grows to a million events?

    python benchmarks/store_scale.py                         # 10³, 10⁴, 10⁵, 10⁶ events (≈ 15 GB at the end)
    python benchmarks/store_scale.py --sizes 1000,10000,100000 --dir /tmp

The store is filled through its own API (``EventStore.begin_recording``, ``write_events``,
``write_recording_stats``, ``identify_drive``, ``finish_recording``) with realistic rows: the closed
squeal and hub-mode events of a replay of the shipped demo drive (frequency and twist tracks, S–N
alternatives, notes; ≈ 15 kB per squeal payload), copied with other times, ids and wheels. 100 events
per recording (10,000 recordings at 10⁶ events), spread over 50 vehicles with two wheels each, one
recording per vehicle and day; 1 % of the squeal events have an unknown damage.

At each size, what a user waits for is timed, in-process, each the best of ``--repeat`` runs:

- ``events --wheel ID``: every event of one wheel (a table; 1 % of the store),
- ``events --wheel ID --since T``: the wheel's last day,
- ``wheel show ID``: the wheel's life and risk,
- ``report --wheel ID --out DIR``: the HTML report of one wheel,
- ``wheels``: ``wheel list``, every wheel of the fleet,
- a replay's commit: the store's part of a real replay of the demo drive (``replay --no-zenoh``) into
  the store (its events, the risk at each closed squeal, the stats, the drive identity, the finish), as
  the sum of the time spent in the store's methods and ``wheel_risk``; the replay's whole time is
  printed beside it.

Then each time's growth from the smallest size (×, against ×N for the events). A command stays
interactive while it answers in well under a second; the growth shows what would break that next.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import os
import shutil
import sqlite3
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

# benchmarks/ holds scripts named like packages (ingest.py): never import from the script's directory
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

NS_PER_S = 1_000_000_000
EVENTS_PER_RECORDING = 100
VEHICLES = 50
DAY_NS = 86_400 * NS_PER_S
FIRST_DAY_NS = 1_780_000_000 * NS_PER_S


def quiet(function: Callable[[], Any]) -> Any:
    """Run a command in-process with its output thrown away (the printing is part of what is timed)."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return function()


def demo_run(folder: Path) -> tuple[list[dict], str, str]:
    """The demo's stored events (dicts), its vehicle and its front wheel id, from a real replay."""
    from squealguard.recordings import example_file

    from squealguard.cli.main import main
    from squealguard.service.store import EventStore

    store = folder / "demo.db"
    quiet(lambda: main(["replay", str(example_file("demo.mcap")), "--no-zenoh", "--store", str(store)]))
    with EventStore(store) as s:
        events = [e for e in s.events() if e["end_ns"] is not None]
        vehicle = s.recordings()[0].vehicle
    wheel_id = next(e["wheel_id"] for e in events if e["wheel"] == "front" and e["wheel_id"])
    return events, vehicle, wheel_id


class Filler:
    """Adds synthesised recordings to the store, vehicle by vehicle and day by day."""

    def __init__(self, path: Path, templates: list[dict], demo_vehicle: str, demo_wheel_id: str) -> None:
        self.path = path
        self.templates = templates
        self.recordings = 0
        # vehicle 0 is the demo's: its front wheel is one of the fleet's wheels, so a replay's commit of the
        # demo computes the risk over that wheel's stored events
        self.vehicles = [demo_vehicle] + [f"bench-vehicle-{v:02d}" for v in range(1, VEHICLES)]
        self.wheel_ids = {(demo_vehicle, "front"): demo_wheel_id}

    def wheel_id(self, vehicle: str, wheel: str) -> str:
        return self.wheel_ids.get((vehicle, wheel), f"{vehicle}/{wheel}")

    def stored_recordings(self) -> int:
        """How many synthesised recordings the store at ``path`` already holds (a kept store is grown further)."""
        from squealguard.service.store import EventStore

        with EventStore(self.path, create=False) as store:
            return sum(1 for r in store.recordings() if r.recording_id.startswith("bench"))

    def fill_to(self, events: int) -> float:
        """Add recordings until the store holds ``events`` synthesised events; the time it took, s."""
        from squealguard.detectors.events import Event

        from squealguard.service.store import EventStore

        t0 = time.perf_counter()
        target = events // EVENTS_PER_RECORDING
        with EventStore(self.path) as store:
            # filling only: without an fsync per transaction (what is timed later runs with the store's own
            # durable settings, each command opening the store afresh)
            store._db.execute("PRAGMA synchronous = OFF")
            while self.recordings < target:
                r = self.recordings
                vehicle = self.vehicles[r % VEHICLES]
                rid = f"bench{r:06d}"
                base_ns = FIRST_DAY_NS + (r // VEHICLES) * DAY_NS
                store.begin_recording(rid, f"/campaign/day{r // VEHICLES:04d}/{vehicle}.mcap", vehicle)
                rows = []
                for k in range(EVENTS_PER_RECORDING):
                    t = self.templates[k % len(self.templates)]
                    wheel = "front" if k % 2 == 0 else "rear"
                    start = base_ns + k * 30 * NS_PER_S
                    data = dict(t["data"])
                    if t["kind"] == "squeal" and k % 100 == 99:  # 1 %: damage unknown, as the twin stage writes it
                        data.update(damage=None, damage_by_sn_curve=None, damage_unknown_reason="no twist (bench)")
                    end = start + (t["end_ns"] - t["start_ns"])
                    event = Event(t["kind"], wheel, start, end, t["channel"], {**data, "detected_ns": start})
                    wheel_id = self.wheel_id(vehicle, wheel)
                    rows.append((replace(event, scope=f"{rid}|{vehicle}|{wheel_id}"), wheel_id))
                store.write_events(rid, rows)
                store.write_recording_stats(rid, {w: (self.wheel_id(vehicle, w), 6) for w in ("front", "rear")},
                                            58.0, base_ns, distance_km={"front": 0.4, "rear": 0.4})
                store.identify_drive(rid, base_ns, base_ns + 58 * NS_PER_S)
                store.finish_recording(rid, partial=False)
                self.recordings += 1
        return time.perf_counter() - t0


def replicate(path: Path, recordings: int, target: int) -> float:
    """Grow a store of ``recordings`` synthesised recordings to ``target`` by copying them inside SQLite, each copy
    with new recording and event ids and later times (the same vehicles and wheels: each wheel's history grows);
    the time it took, s.

    The rows are the ones the store's API wrote (events, tracks, life summaries, stats), copied; minutes instead
    of hours at 10⁶ events on a loaded machine. What a copy does not renew: the times inside the time series,
    and the first-event keys of the unknown-damage reasons in the summaries (they only order the reasons).
    """
    t0 = time.perf_counter()
    span_ns = (recordings // VEHICLES) * DAY_NS
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("PRAGMA synchronous = OFF")
    columns = [row[1] for row in db.execute("PRAGMA table_info(recordings)")]
    rec_id = "printf('bench%06d', CAST(substr(recording_id, 6) AS INTEGER) + ?)"
    bench = "recording_id LIKE 'bench%'"
    copies = -(-target // recordings)
    for k in range(1, copies):
        n = min(recordings, target - k * recordings)
        if n <= 0:
            break
        shift, offset = k * span_ns, k * recordings
        chosen = f"{bench} AND CAST(substr(recording_id, 6) AS INTEGER) < {n}"
        values = {"recording_id": rec_id, "start_ns": "start_ns + ?", "end_ns": "end_ns + ?",
                  "duplicate_of": "NULL", "path": f"path || '#copy{k}'"}
        select = ", ".join(values.get(c, c) for c in columns)
        args = [offset if c == "recording_id" else shift for c in columns if c in ("recording_id", "start_ns",
                                                                                    "end_ns")]
        db.execute("BEGIN")
        db.execute(f"INSERT INTO recordings ({', '.join(columns)}) SELECT {select} FROM recordings WHERE {chosen}",
                   args)
        db.execute(f"INSERT INTO events (event_id, recording_id, kind, wheel, wheel_id, start_ns, end_ns, resonant, "
                   f"damage, payload) SELECT event_id || '-{offset}', {rec_id}, kind, wheel, wheel_id, start_ns + ?, "
                   "end_ns + ?, resonant, damage, json_set(payload, '$.event_id', event_id || '-" + str(offset) + "', "
                   "'$.start_ns', start_ns + ?, '$.end_ns', end_ns + ?) FROM events WHERE " + chosen,
                   (offset, shift, shift, shift, shift))
        db.execute(f"INSERT INTO event_tracks (event_id, tracks) SELECT t.event_id || '-{offset}', t.tracks FROM "
                   f"event_tracks t JOIN events e ON e.event_id = t.event_id WHERE {chosen}")
        db.execute(f"INSERT INTO life_summaries (recording_id, wheel_id, events, squeal_events, damage, "
                   f"unknown_damage_events, life) SELECT {rec_id}, wheel_id, events, squeal_events, damage, "
                   f"unknown_damage_events, life FROM life_summaries WHERE {chosen}", (offset,))
        db.execute(f"INSERT INTO recording_stats (recording_id, wheel, wheel_id, brake_applications, data_seconds, "
                   f"start_ns, distance_km) SELECT {rec_id}, wheel, wheel_id, brake_applications, data_seconds, "
                   f"start_ns + ?, distance_km FROM recording_stats WHERE {chosen}", (offset, shift))
        db.execute("COMMIT")
    db.close()
    return time.perf_counter() - t0


class StoreClock:
    """Time spent in the store's public methods and in ``wheel_risk`` while it is installed (a replay's commit)."""

    METHODS = ("begin_recording", "write_event", "write_events", "finish_recording", "identify_drive",
               "write_recording_stats", "write_brake_applications", "wheel_damage", "wheel_unknown_damage_events",
               "risk_events", "wheel_life", "recording_stats", "adopt_recording_id", "event_recordings", "recording")

    def __init__(self) -> None:
        self.seconds = 0.0
        self._depth = 0
        self._saved: list[tuple[object, str, Any]] = []

    def _timed(self, function: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(function)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if self._depth:  # a timed method inside another (wheel_risk reads the store): counted once
                return function(*args, **kwargs)
            self._depth += 1
            t0 = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
                self._depth -= 1
        return wrapper

    def __enter__(self) -> StoreClock:
        from squealguard.service import pipeline
        from squealguard.service.store import EventStore

        for owner, name in [(EventStore, m) for m in self.METHODS] + [(pipeline, "wheel_risk")]:
            original = getattr(owner, name)
            self._saved.append((owner, name, original))
            setattr(owner, name, self._timed(original))
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)


def best_of(repeat: int, function: Callable[[], Any]) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        function()
        times.append(time.perf_counter() - t0)
    return min(times)


#: The aims (s) each figure is printed beside: a command a user waits for answers within a second at 10⁶ events.
AIMS_S = {"events --wheel": 1.0, "events --wheel --since": 1.0, "wheel show": 1.0, "wheel list": 1.0,
          "report --wheel (store part)": 1.0, "replay commit (store part)": 1.0}


class Clock:
    """Time spent in some functions while installed (``(owner, name)`` pairs)."""

    def __init__(self, targets: list[tuple[object, str]]) -> None:
        self.targets = targets
        self.seconds = 0.0
        self._saved: list[tuple[object, str, Any]] = []

    def __enter__(self) -> Clock:
        for owner, name in self.targets:
            original = getattr(owner, name)
            self._saved.append((owner, name, original))

            def timed(*args: Any, _original: Callable[..., Any] = original, **kwargs: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return _original(*args, **kwargs)
                finally:
                    self.seconds += time.perf_counter() - t0
            setattr(owner, name, functools.wraps(original)(timed))
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)


def measure(path: Path, wheel_id: str, out: Path, repeat: int, advise: bool = False) -> dict[str, float]:
    """The interactive commands' times (s) and a demo replay's commit on the store as it is now."""
    from squealguard.recordings import example_file

    from squealguard.cli.main import main
    from squealguard.service import report
    from squealguard.service.store import EventStore

    with EventStore(path, create=False) as store:
        last_ns = max(r.start_ns or 0 for r in store.recordings())
    since = str((last_ns - DAY_NS) / NS_PER_S)
    store_arg = ["--store", str(path)]
    times = {
        "events --wheel": best_of(repeat, lambda: quiet(lambda: main(["events", "--wheel", wheel_id, *store_arg]))),
        "events --wheel --limit 0": best_of(repeat, lambda: quiet(
            lambda: main(["events", "--wheel", wheel_id, "--limit", "0", *store_arg]))),
        "events --wheel --since": best_of(repeat, lambda: quiet(
            lambda: main(["events", "--wheel", wheel_id, "--since", since, *store_arg]))),
        "wheel show": best_of(repeat, lambda: quiet(lambda: main(["wheel", "show", wheel_id, *store_arg]))),
        "wheel list": best_of(repeat, lambda: quiet(lambda: main(["wheel", "list", *store_arg]))),
    }
    parts, wholes = [], []
    for _ in range(repeat):
        with Clock([(report, "collect")]) as clock:
            t0 = time.perf_counter()
            quiet(lambda: main(["report", "--wheel", wheel_id, "--out", str(out), *store_arg]))
            wholes.append(time.perf_counter() - t0)
        parts.append(clock.seconds)
    times["report --wheel (store part)"] = min(parts)
    times["report --wheel, whole"] = min(wholes)
    if advise:
        from squealguard.service import design_advice

        with Clock([(design_advice, "collect")]) as clock:
            t0 = time.perf_counter()
            quiet(lambda: main(["advise", "--out", str(out / "advice"), *store_arg]))
            whole = time.perf_counter() - t0
        times["advise (store part)"] = clock.seconds
        times["advise, whole"] = whole
    commits, wholes = [], []
    for _ in range(repeat):
        with StoreClock() as clock:
            t0 = time.perf_counter()
            quiet(lambda: main(["replay", str(example_file("demo.mcap")), "--no-zenoh", *store_arg]))
            wholes.append(time.perf_counter() - t0)
        commits.append(clock.seconds)
    times["replay commit (store part)"] = min(commits)
    times["replay, whole"] = min(wholes)
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="1000,10000,100000,1000000",
                        help="store sizes in events, ascending, comma separated (default 10³ to 10⁶)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each command; the best is taken")
    parser.add_argument("--dir", default=None, help="where the temporary store goes (default: the system's tmp; "
                        "10⁶ events need ≈ 16 GB free)")
    parser.add_argument("--keep", default=None, metavar="DIR",
                        help="keep one store per size in DIR (fleet-N.db, each grown from a copy of the one before) "
                        "and reuse them in the next run instead of filling again")
    parser.add_argument("--from", dest="source", default=None, metavar="DIR",
                        help="with --keep: start a size that is not kept yet from DIR/fleet-N.db (kept by an earlier "
                        "run, e.g. of an older schema), copied and upgraded when opened; the upgrade is timed")
    parser.add_argument("--replicate", action="store_true",
                        help="with --keep: grow each size from the one before by copying its synthesised recordings "
                        "inside SQLite (replicate()) instead of writing new ones through the API, once the one "
                        "before holds every vehicle (10^4 events; smaller sizes are written through the API)")
    parser.add_argument("--advise", type=int, default=10_000, metavar="N",
                        help="time 'advise' (every squeal event of the store) up to this size (default 10⁴)")
    args = parser.parse_args()
    sizes = sorted(int(float(s)) for s in args.sizes.split(","))
    os.environ.setdefault("RERUN_TELEMETRY_ENABLED", "false")
    from squealguard.service.store import EventStore

    with contextlib.ExitStack() as stack:
        if args.keep:
            folder = Path(args.keep)
            folder.mkdir(parents=True, exist_ok=True)
        else:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(dir=args.dir)))
        templates, vehicle, wheel_id = demo_run(folder)
        filler = Filler(folder / "fleet.db", templates, vehicle, wheel_id)
        print(f"store: {EVENTS_PER_RECORDING} events per recording, {VEHICLES} vehicles × 2 wheels; wheel "
              f"{wheel_id}; templates: {len(templates)} demo events; repeat {args.repeat}, best taken",
              flush=True)
        rows: list[tuple[int, float, float, dict[str, float]]] = []
        for size in sizes:
            migrate_s = None
            if args.keep:  # one store per size
                path = folder / f"fleet-{size}.db"
                source = Path(args.source) / path.name if args.source else None
                if not path.exists() and source is not None and source.exists():
                    shutil.copyfile(source, path)
                    t0 = time.perf_counter()
                    EventStore(path).close()  # the upgrade to this squealguard's schema, if it is older
                    migrate_s = time.perf_counter() - t0
                elif not path.exists() and filler.path.exists():
                    shutil.copyfile(filler.path, path)  # grown from the size before
                filler.path = path
                if path.exists():
                    filler.recordings = filler.stored_recordings()
            # copies keep the vehicles of what they copy: only a store that has every vehicle is replicated (so
            # each wheel keeps 1 % of the events at every size), a smaller one is filled through the API
            if (args.replicate and rows and VEHICLES <= filler.recordings < size // EVENTS_PER_RECORDING):
                fill_s = replicate(filler.path, filler.recordings, size // EVENTS_PER_RECORDING)
                filler.recordings = filler.stored_recordings()
            else:
                fill_s = filler.fill_to(size)
            size_gb = filler.path.stat().st_size / 1e9
            times = measure(filler.path, wheel_id, folder / "report", args.repeat, advise=size <= args.advise)
            shutil.rmtree(folder / "report", ignore_errors=True)
            rows.append((size, fill_s, size_gb, times))
            upgrade = "" if migrate_s is None else f", upgraded from {source} in {migrate_s:.1f} s"
            print(f"\n{size:>9,} events, {filler.recordings:,} recordings, {size_gb:.2f} GB "
                  f"(filled in {fill_s:.0f} s{upgrade}):", flush=True)
            for name, seconds in times.items():
                first = next(r[3][name] for r in rows if name in r[3])
                aim = AIMS_S.get(name)
                verdict = "" if aim is None else f"   aim ≤ {aim:g} s: {'met' if seconds <= aim else 'NOT met'}"
                print(f"  {name:<28} {seconds * 1e3:9.1f} ms   ×{seconds / first:6.2f} since {rows[0][0]:,} "
                      f"(events ×{size / rows[0][0]:,.0f}){verdict}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
