"""The pipeline: source → detectors → twin → sinks, for replay and live monitoring.

One ``WheelMonitor`` per wheel holds the brake context, the squeal detector,
the hub–rim mode identification, the resonance detector and the twin stage.
Every event is written to the event store before any sink sees it. Every sink
call goes through one :class:`~squealguard.sinks.guard.SinkGuard`: a sink that
raises never aborts the run; its failure is in ``RunResult.sink_errors`` and in
the store's record of the run (docs/service.md, "Sink failures").

What a run could not know is said, never made a 0 (docs/unknowns.md): ``RunResult.no_data_reason``
when nothing was read (a DBC that matches nothing, a window past the end), ``wheel_unknowns`` when a
wheel's squeal channel had no data, and each wheel's damage facts in ``RunResult.wheels``.
"""

from __future__ import annotations

import copy
import logging
import re
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from squealguard.detectors.events import Event
from squealguard.ingest.blocks import NS_PER_S, SampleBlock, StreamItem
from squealguard.ingest.source import Source, SourceReport, TimeWindow
from squealguard.service.identity import SameDrive
from squealguard.service.risk import wheel_risk
from squealguard.service.store import EventStore, StoreError
from squealguard.service.wheel_config import WheelConfig
from squealguard.service.wheel_monitor import WheelMonitor
from squealguard.sinks.base import RunInfo, Sink
from squealguard.sinks.guard import SinkFailure, SinkGuard

log = logging.getLogger(__name__)

STATE_INTERVAL_S = 1.0
MAX_LIVE_EVENTS = 10_000  # events a live run keeps in memory for its result (all are in the store)


class StopRequested(KeyboardInterrupt):
    """A stop asked for from outside the run (SIGTERM), handled as Ctrl-C; ``reason`` is the run's detail."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class RunResult:
    """What a pipeline run produced."""

    run: RunInfo
    events: list[Event] = field(default_factory=list)
    partial: bool = False
    interrupted: bool = False
    detail: str | None = None
    data_seconds: float = 0.0
    wall_seconds: float = 0.0
    wheels: dict[str, dict[str, Any]] = field(default_factory=dict)
    sinks: dict[str, dict[str, Any]] = field(default_factory=dict)  # each sink's health at the end
    sink_errors: list[SinkFailure] = field(default_factory=list)  # sinks that raised (the run went on)
    same_drive: SameDrive | None = None  # the recording is a drive already stored from another file
    no_data_reason: str | None = None  # why no data was read at all (None: some was)
    wheel_unknowns: dict[str, str] = field(default_factory=dict)  # wheel → why its squeal search is unknown

    @property
    def damage_known(self) -> bool:
        """True when every wheel's damage of this run is known (data read, no event of unknown damage)."""
        return self.no_data_reason is None and not self.wheel_unknowns and all(
            w.get("damage_this_run") is not None for w in self.wheels.values())

    @property
    def incomplete(self) -> bool:
        """Damaged input, no data, or a damage that is unknown: ``replay`` exits 1 (docs/unknowns.md)."""
        return self.partial or not self.damage_known

    @property
    def closed_squeal(self) -> list[Event]:
        return [e for e in self.events if e.kind == "squeal" and not e.is_open]

    @property
    def sink_failed(self) -> bool:
        """True if a sink raised during the run (its events are in the store all the same)."""
        return bool(self.sink_errors)


class Pipeline:
    """Runs a source through the wheel monitors into the store and the sinks.

    Parameters
    ----------
    source
        An ingest source (MCAP, CAN log, live bus).
    wheels
        Wheel name → configuration.
    run
        Run description for the sinks (its ``state`` is filled in here).
    store, recording_id
        Event store and the recording's id in it (None: no store, e.g. in benchmarks).
    sinks
        Sinks, called in order after the store, each call through one :class:`SinkGuard`.
    realtime
        Pace the replay by the recording's clock.
    progress
        Called with (data seconds, events so far) about every second of data.
    stop_before
        Called with each item's time before the item is fed; True ends the input there, as if the source
        had ended (a batch's time window: ``squealguard.service.batch``, docs/batch.md).
    """

    def __init__(self, source: Source, wheels: dict[str, WheelConfig], run: RunInfo, store: EventStore | None,
                 recording_id: str | None, sinks: list[Sink] | None = None, realtime: bool = False,
                 progress: Callable[[float, int], None] | None = None,
                 stop_before: Callable[[int], bool] | None = None) -> None:
        self.source = source
        self.stop_before = stop_before
        self.store = store
        self.recording_id = recording_id
        self.sinks = list(sinks or [])
        self.guard = SinkGuard(self.sinks)
        self.realtime = realtime
        self.progress = progress
        roles: dict[str, set[str]] = {}
        for name in source.channels:
            wheel, _, role = name.partition("/")
            roles.setdefault(wheel, set()).add(role)
        self.monitors: dict[str, WheelMonitor] = {}
        for wheel, config in wheels.items():
            prior = store.wheel_damage(config.wheel_id, recording_id) if store is not None else 0.0
            self.monitors[wheel] = WheelMonitor(config, roles.get(wheel, set()), prior)
            if store is not None:  # stored events of unknown damage: the wheel's total stays unknown
                self.monitors[wheel].twin.life.prior_unknown_events = store.wheel_unknown_damage_events(
                    config.wheel_id, recording_id)
        self._lock = threading.Lock()
        self._state: dict[str, Any] = {}
        self._data_ns: int | None = None
        self._first_ns: int | None = None
        self._last_state_ns = 0
        self.events: list[Event] = []
        self.run_info = RunInfo(run.run_id, run.vehicle, {w: c.wheel_id for w, c in wheels.items()}, run.source,
                                run.live, run.metadata, self.state)

    # -- state ------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """A consistent snapshot of the monitor's state (safe to call from other threads)."""
        with self._lock:
            return copy.deepcopy(self._state)

    def _update_state(self, status: str) -> None:
        snapshot = {
            "schema": "squealguard.state", "schema_version": 1,
            "run_id": self.run_info.run_id, "vehicle": self.run_info.vehicle, "source": self.run_info.source,
            "live": self.run_info.live, "status": status, "data_time_ns": self._data_ns,
            "wheels": {w: m.state() for w, m in self.monitors.items()},
            "events": len(self.events),
        }
        with self._lock:
            self._state = snapshot

    def _status(self, status: str, **extra: Any) -> dict[str, Any]:
        out = {
            "status": status, "run_id": self.run_info.run_id, "source": self.run_info.source,
            "data_seconds": self._data_seconds(), "events": len(self.events),
            "partial": self.source.report.partial,
            "sinks": self.guard.health(),
            "sink_errors": [f.to_dict() for f in self.guard.failures],
        }
        out.update(extra)
        return out

    def _data_seconds(self) -> float:
        if self._first_ns is None or self._data_ns is None:
            return 0.0
        return (self._data_ns - self._first_ns) / NS_PER_S

    # -- running ----------------------------------------------------------------
    def _emit(self, events: list[Event]) -> None:
        for event in events:
            monitor = self.monitors.get(event.wheel)
            wheel_id = monitor.config.wheel_id if monitor else None
            event = event.scoped(self.run_info.run_id, self.run_info.vehicle, wheel_id)  # docs/identity.md
            if self.store is not None and self.recording_id is not None:
                self.store.write_event(self.recording_id, event, wheel_id)
                if monitor is not None and event.kind == "squeal" and not event.is_open:
                    self._refresh_risk([monitor])  # the wheel's risk, from the store, at each closed event
            self.events.append(event)
            if self.run_info.live and len(self.events) > MAX_LIVE_EVENTS:
                del self.events[: MAX_LIVE_EVENTS // 2]  # a live run's memory stays bounded; the store has all
            if monitor is not None:
                monitor.latest_events.append(event.to_dict())
            self._update_state("running")
            self.guard.on_event(event)

    def _route(self, item: StreamItem) -> None:
        wheel = item.channel.partition("/")[0]
        monitor = self.monitors.get(wheel)
        if monitor is not None:
            self._emit(monitor.feed(item))

    def run(self) -> RunResult:
        """Run to the end of the source (or Ctrl-C); returns the result.

        How a run ends decides what the store says (docs/faults.md):

        - the end of the input (or of a live run's ``--duration``/idle time): open events end there, the run
          is ``complete`` (``partial`` for a damaged input);
        - Ctrl-C or :class:`StopRequested` (SIGTERM): a replay is ``interrupted`` (what was not read is
          unknown) and its open events stay open, never closed early at the last sample read; a live run
          ends there (it is always stopped by someone): open events end at the stop, the run is ``partial``;
        - an exception (the store failing, a source error): ``interrupted`` with the reason, open events
          stay open, and the exception goes on to the caller.
        """
        wall0 = time.perf_counter()
        result = RunResult(self.run_info)
        self._update_state("starting")
        # the sinks first: a usage error in one (a Zenoh port in use) must not cost the store an earlier
        # run's events (begin_recording replaces them) nor leave a run that looks killed
        self.guard.open(self.run_info)  # raises ConfigError only
        try:
            if self.store is not None and self.recording_id is not None:
                self.store.begin_recording(self.recording_id, self.run_info.source, self.run_info.vehicle)
                self._refresh_risk(list(self.monitors.values()))
        except BaseException:
            self.guard.close()
            raise
        self.guard.on_status(self._status("running"))
        aborted = False  # stopped before the end: the store says interrupted, open events stay open
        try:
            try:
                self._read()
                self._end_run(result)
            except KeyboardInterrupt as exc:
                result.interrupted = True
                result.detail = exc.reason if isinstance(exc, StopRequested) else "interrupted by the user (Ctrl-C)"
                if self.run_info.live:  # a live run ends when it is stopped: what it saw ends there
                    self._end_run(result)
                else:
                    aborted = True
                    self._quietly("write the run's statistics", self._refresh_risk, list(self.monitors.values()))
        except Exception as exc:  # the store must not call the run complete, nor close open events early
            aborted = result.interrupted = True
            stopped = f"the run stopped on an error: {type(exc).__name__}: {exc}"
            result.detail = stopped if result.detail is None else f"{result.detail}; then {stopped}"
            self._quietly("write the run's statistics", self._refresh_risk, list(self.monitors.values()))
            raise
        finally:
            self._finish(result, aborted)
        result.events = self.events
        result.data_seconds = self._data_seconds()
        result.wall_seconds = time.perf_counter() - wall0
        result.wheels = {w: m.state() for w, m in self.monitors.items()}
        report = self.source.report
        result.no_data_reason = no_data_reason(report, self.source.window, _duration_hint_s(self.source))
        if result.no_data_reason is None:
            for wheel, monitor in self.monitors.items():
                channel = monitor.squeal.channel
                stats = report.channels.get(channel)
                if stats is None or not stats.samples:
                    result.wheel_unknowns[wheel] = f"no data on {channel}: squeal could not be looked for"
        return result

    def _read(self) -> None:
        """Every item of the source through the monitors (paced by the recording's clock with ``realtime``)."""
        wall_start = time.perf_counter()
        for item in self.source:
            t_ns = item.t0_ns if isinstance(item, SampleBlock) else item.start_ns
            if self.stop_before is not None and self.stop_before(t_ns):
                break
            if self._first_ns is None:
                self._first_ns = t_ns
                wall_start = time.perf_counter()
            if self._data_ns is None or t_ns > self._data_ns:
                self._data_ns = t_ns
            if self.realtime:
                ahead = (t_ns - self._first_ns) / NS_PER_S - (time.perf_counter() - wall_start)
                if ahead > 0:
                    time.sleep(ahead)
            self.guard.on_block(item)
            self._route(item)
            if self._data_ns - self._last_state_ns >= STATE_INTERVAL_S * NS_PER_S:
                self._last_state_ns = self._data_ns
                self._update_state("running")
                if self.progress is not None:
                    self.progress(self._data_seconds(), len(self.events))

    def _end_run(self, result: RunResult) -> None:
        """The input ended (or a live run was stopped): open events end here; the wheels' risk and identity."""
        for monitor in self.monitors.values():
            self._emit(monitor.flush())
        if self.store is not None and self.recording_id is not None:
            self._refresh_risk(list(self.monitors.values()))
            self.store.write_brake_applications(  # the report's occurrence per application class
                self.recording_id, {w: m.context.application_rows() for w, m in self.monitors.items()})
            if self._identify_drive(result):  # the same drive as a stored one: the risk without this run
                self._refresh_risk(list(self.monitors.values()))

    def _finish(self, result: RunResult, aborted: bool) -> None:
        """The run's last status to the sinks and the store, then the sinks closed (whatever ended the run)."""
        report = self.source.report
        partial = result.interrupted or report.partial
        if result.detail is None and partial:
            errors = [str(i) for i in report.issues if i.severity == "error"]
            result.detail = "; ".join(errors[:3]) or "input damaged"
        result.partial = partial
        try:
            self._update_state("finished")
            final = self._status("finished", partial=partial, detail=result.detail, interrupted=aborted)
            result.sinks = final["sinks"]
            for name, health in result.sinks.items():
                link = str(health.get("link", ""))
                if link.startswith(("unreachable", "error")):  # the status cannot tell anyone: say it here
                    log.warning("sink %s: %s; %s message(s) not delivered (the events are in the store)", name,
                                link, health.get("backlog", 0))
            self.guard.on_status(final)
            # before closing the sinks: a kill while they flush is no crash
            self._finish_store(partial, result.detail, aborted)
        finally:
            before_close = len(self.guard.failures)
            self.guard.close()
            if len(self.guard.failures) > before_close:
                self._finish_store(partial, result.detail, aborted)
            result.sink_errors = self.guard.failures

    def _quietly(self, what: str, action: Callable[..., Any], *args: Any) -> None:
        """``action(*args)`` while a run is already failing: a store error then is logged, not raised over it."""
        try:
            action(*args)
        except StoreError as exc:
            log.warning("could not %s: %s", what, exc)

    def _identify_drive(self, result: RunResult) -> bool:
        """Record the run's span and sample sketch; True if it is a drive already stored (docs/identity.md).

        Only for sources that sketch their samples (``open_recording``'s); a live bus is never a duplicate.
        """
        sketch = getattr(self.source, "sketch", None)
        if sketch is None or self.store is None or self.recording_id is None:
            return False
        report = self.source.report
        result.same_drive = self.store.identify_drive(self.recording_id, report.start_ns, report.end_ns,
                                                      sketch.to_dict())
        if result.same_drive is None:
            return False
        for monitor in self.monitors.values():  # the running total counts the drive once, as the store does
            life, wheel_id = monitor.twin.life, monitor.config.wheel_id
            life.prior_damage = self.store.wheel_damage(wheel_id) - life.run_damage
            life.prior_unknown_events = self.store.wheel_unknown_damage_events(wheel_id) - life.run_unknown_events
        return True

    def _refresh_risk(self, monitors: list[WheelMonitor]) -> None:
        """Write the run's recording stats so far, then each monitor's wheel risk from the store (docs/risk.md);
        nothing without a store (a run that stops early without one keeps its own exception)."""
        if self.store is None or self.recording_id is None:
            return
        self.store.write_recording_stats(
            self.recording_id,
            {w: (m.config.wheel_id, len(m.context.applications)) for w, m in self.monitors.items()},
            self._data_seconds(), self._first_ns,
            distance_km={w: m.context.distance_km for w, m in self.monitors.items()})
        for monitor in monitors:
            monitor.risk = wheel_risk(self.store, monitor.config.wheel_id).to_json()

    def _finish_store(self, partial: bool, detail: str | None, aborted: bool = False) -> None:
        """The run's end in the store; for an aborted run a store failure is a warning (the run failed already)."""
        if self.store is None or self.recording_id is None:
            return
        if not aborted:
            self.store.finish_recording(self.recording_id, partial, detail, self.guard.failures)
            return
        try:
            self.store.finish_recording(self.recording_id, partial, detail, self.guard.failures, interrupted=True)
        except StoreError as exc:
            log.warning("could not mark the run interrupted in the store (%s); it stays 'running' there until the "
                        "next command opens the store, which marks it interrupted", exc)


def _duration_hint_s(source: Source) -> float | None:
    """The recording's duration from its metadata (MCAP of squealguard's simulator), else None."""
    try:
        return float(source.metadata().get("squealguard.run", {}).get("duration_s"))
    except (TypeError, ValueError):
        return None


def _count(n: int) -> str:
    return f"{n:,}"


def no_data_reason(report: SourceReport, window: TimeWindow | None = None,
                   duration_s: float | None = None) -> str | None:
    """Why a source delivered no samples at all, in words (None when it delivered some).

    Parameters
    ----------
    report
        The source's report after reading it.
    window
        The time window asked for (relative: seconds from the recording's start).
    duration_s
        The recording's duration if known (for the message of a window past the end).
    """
    if any(stats.samples for stats in report.channels.values()):
        return None
    data_frames = report.frames - report.error_frames - report.remote_frames
    if data_frames > 0:
        dbc = next((m.group(1) for n in report.notes if (m := re.search(r"decoded with (\S+)$", n))), "the DBC")
        text = f"none of the {_count(data_frames)} frames matched {dbc}"
        if report.unknown_ids:
            top = sorted(report.unknown_ids.items(), key=lambda kv: -kv[1])[:5]
            text += (f" ({len(report.unknown_ids)} IDs unknown to it: "
                     f"{', '.join(f'0x{k:X} ({_count(v)})' for k, v in top)}); give the bus's DBC with --dbc")
        else:
            text += " to a mapped channel (check --mapping)"
        return text
    if window is not None and not window.is_open:
        def seconds(t_ns: int | None) -> str:
            return "the start" if t_ns is None else f"{t_ns / NS_PER_S:g} s"

        if window.relative:
            span = f"{seconds(window.start_ns)} to {'the end' if window.end_ns is None else seconds(window.end_ns)}"
        else:
            span = f"{window.start_ns} to {window.end_ns} ns"
        text = f"the window from {span} holds no samples"
        if duration_s is not None:
            text += f" (the recording lasts {duration_s:.1f} s)"
        elif window.relative:
            text += " (seconds from the recording's start)"
        return text
    if report.frames:
        return f"none of the {_count(report.frames)} frames carried data (error or remote frames only)"
    return "the input holds no samples"


def progress_printer(total_s: float | None, label: str) -> Callable[[float, int], None] | None:
    """A one-line progress display on a terminal (None when stderr is not a terminal)."""
    if not sys.stderr.isatty():
        return None

    def show(data_s: float, events: int) -> None:
        if total_s:
            fraction = min(1.0, data_s / total_s)
            bar = "#" * int(30 * fraction)
            sys.stderr.write(f"\r{label} [{bar:<30}] {fraction:4.0%} {data_s:6.1f}/{total_s:.1f} s, "
                             f"{events} events ")
        else:
            sys.stderr.write(f"\r{label} {data_s:6.1f} s, {events} events ")
        sys.stderr.flush()

    return show


