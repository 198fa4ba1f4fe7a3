"""Batch replay: many recordings through the pipeline, in parallel on Dask, into one event store.

Each recording is one task, largest file first (a long drive starts early instead of ending the batch
alone), handed out one per worker thread as workers become free (:func:`_run_on_dask`); on Dask, a long
MCAP recording that would end the batch alone is several tasks, one per time window (:class:`WindowPolicy`,
:class:`Window`), read through the chunk index and merged into one result by the coordinator
(:func:`merge_windows`, docs/batch.md). A task (:func:`replay_recording`) runs the pipeline
without a store and without sinks and returns plain data (:class:`ReplayResult`:
the events, the brake applications per wheel, the input report), so workers
never touch the store. The coordinating process writes the results into the
store (:func:`write_result`) in a fixed order, the order of the recordings'
paths, whatever order the tasks finish in: a serial run and a run on any number
of workers leave the same store content.

Cumulative damage. In a plain replay the twin stage starts from the wheel's
damage already in the store (``EventStore.wheel_damage``), so each closed squeal
event carries the running total ``wheel_damage_total``. A worker has no store: it
starts from zero. The coordinator recomputes the running total per wheel in the order the
events were emitted, from the store's known damage and its count of events of unknown
damage just before the recording is written, with the twin stage's own arithmetic
(``squealguard.service.twin_stage.WheelLife``, :func:`patch_cumulative_damage`). The
result is exactly what ``squealguard replay`` of the same recordings one after the
other, in path order, stores. A wheel's risk (remaining life, level) is not an event's:
each outcome's wheels carry the one definition from the store after the recording is
written (``wheel_risk``, docs/risk.md).

Unknown is not zero (docs/unknowns.md). A damage that could not be computed (no wheel
geometry, no twist, no data) is None with its reason in every outcome and wheel summary,
never summed as 0; a risk that cannot be told is ``risk_level`` None with
``risk_unknown_reason``, never ``low``. A recording whose run read no data (a DBC that
matches nothing) has its counts unknown too. Such a recording, like a partial or failed
one, makes the batch exit 1 (:attr:`BatchResult.exit_code`).

Identity (docs/identity.md). A recording's id hashes its content and its vehicle
(the coordinator finds the vehicle from the configuration or the file's metadata
without reading the samples, :func:`~squealguard.service.assembly.recording_vehicle`),
and every event's id includes recording, vehicle and wheel id, so different drives
never collide. After writing a recording the coordinator asks the store whether it
is a drive already stored from another file (``EventStore.identify_drive``: same
vehicle and wheel id, overlapping time, the same samples); then it is counted once
and the outcome's warnings name both files.

Rerun. A recording whose id is in the store with status ``complete`` or
``partial`` is skipped: the id covers the file's bytes, so a damaged
file gives the same partial result again (``force`` replays them anyway). A run
that was interrupted (killed, Ctrl-C) is replayed. A recording that cannot be
read at all is reported and not stored, so a rerun reports it again.

Workers. The LocalCluster's worker processes are forked from the coordinator after it has imported
the pipeline (:data:`LOCAL_CLUSTER_CONFIG`): they start warm, in a fraction of a second, instead of
importing numpy, scipy and the pipeline again. External workers can do the same at their start with
``dask worker --preload squealguard.service.batch`` (:func:`dask_setup`). Each task returns the peak
resident memory of its worker process (:attr:`ReplayResult.peak_rss_bytes`); the batch summary gives it per
worker beside the memory limit a LocalCluster's nannies enforce.

Nothing here imports Dask at module level (the serial path works without it),
nor Rerun, Zenoh or matplotlib (workers import this module).
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import queue as queue_module
import socket
import sys
import time
import traceback
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from squealguard.detectors.events import (
    DAMAGE,
    DAMAGE_UNKNOWN_REASON,
    RESONANT,
    RISK_ORDER,
    WHEEL_DAMAGE_TOTAL,
    Event,
    event_json,
)
from squealguard.errors import SquealguardError, UsageError
from squealguard.ingest.blocks import NS_PER_S
from squealguard.service.identity import SameDrive
from squealguard.service.identity import recording_id as identity_recording_id
from squealguard.service.risk import WheelRisk, wheel_risk
from squealguard.service.store import EventStore, RecordingRow, fingerprint, is_event_store
from squealguard.service.twin_stage import WheelLife

log = logging.getLogger(__name__)

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
BATCH_SCHEMA_VERSION = 1
CONNECT_TIMEOUT_S = 10.0
#: Dask configuration of the LocalCluster ``dask_client`` starts (passed on to its worker processes):
#: no statistical profiler (it samples the task's stack every 10 ms, for a dashboard we do not run), and
#: worker environment without Dask's default ``MALLOC_TRIM_THRESHOLD_=65536``, which makes glibc return
#: memory eagerly and cost the pipeline ≈ 20 % CPU per recording (measured on 60 s drives); the BLAS
#: thread limits stay (one single-threaded worker per core). Worker processes are forked where the
#: platform can (Linux): a spawned worker imports Python, distributed, numpy, scipy and the pipeline
#: again, seconds on a loaded machine before its first task; a forked one has them already (and the
#: coordinator's BLAS thread pool: the environment's thread limits only bind a spawned worker; the
#: pipeline's matrices are small enough that BLAS does not thread them).
#: Dask's housekeeping timers slowed down where only a dashboard or a warning reads them: the event-loop
#: tick (20 ms: "event loop unresponsive" warnings), the system monitor (500 ms: dashboard metrics), the
#: nanny's and the worker's memory checks (100 ms: a worker over its limit is still paused or stopped, within
#: 1 s). In the coordinator (scheduler and nannies) and in every worker these woke dozens of times a second:
#: on 2 cores ≈ 3 s of CPU of a 37 s batch (coordinator 3.4–3.7 → 2.4–3.0 s, workers 34–35 → 32–33 s, eight
#: 2-minute drives).
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
    **({"distributed.worker.multiprocessing-method": "fork"}
       if "fork" in multiprocessing.get_all_start_methods() else {}),
}
#: Store statuses of a finished run: a rerun skips these recordings.
FINISHED_STATUSES = ("complete", "partial")
#: Time windows of long recordings (docs/batch.md): default window length and warm-up, in seconds.
WINDOW_S = 120.0
WARMUP_S = 20.0
#: A squeal the later window detects in the last part of its warm-up (this fraction of it), and that the
#: earlier window does not own, is taken from the later window: detected a frame after the edge there.
WARMUP_RESCUE_FRACTION = 0.5
#: In a recording's detail when one of its windows failed: a rerun replays the recording.
WINDOW_FAILED = "not every time window was replayed: a rerun replays the recording"
#: Two windows' squeal events overlapping in time within this relative frequency difference are one event.
EDGE_FREQUENCY_TOLERANCE = 0.03
#: Sizes within this ratio of each other count as equal when tasks are ordered largest first: such files are
#: taken in path order, the order the store is written in, so that most results can be written while the
#: workers still replay (in size order, eight equal 2-minute drives left six of eight writes to after the last task).
SIZE_CLASS_RATIO = 1.05
#: While tasks wait to be handed out, the scheduler's worker threads are counted again this often (seconds):
#: workers that join mid-batch get work.
HAND_OUT_POLL_S = 1.0


# -- what a worker does ----------------------------------------------------------
@dataclass(frozen=True)
class BatchOptions:
    """Options that apply to every recording of a batch (as for ``replay``)."""

    config: str | None = None
    mapping: str | None = None
    dbc: str | None = None


@dataclass
class ReplayResult:
    """What one task returns: plain, picklable data, no store, no open resources."""

    path: str
    recording_id: str
    status: str  # "complete", "partial" or "failed"
    detail: str | None = None
    error_type: str | None = None
    vehicle: str | None = None
    wheel_ids: dict[str, str] = field(default_factory=dict)
    brake_applications: dict[str, int] = field(default_factory=dict)
    #: Every brake application with its brake state, per wheel (``BrakeContext.application_rows``).
    applications: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    distance_km: dict[str, float | None] = field(default_factory=dict)  # by the wheel speed (None: no channel)
    events: list[Event] = field(default_factory=list)
    issues: list[str] = field(default_factory=list)
    data_seconds: float = 0.0
    wall_seconds: float = 0.0
    recording_start_ns: int | None = None
    recording_end_ns: int | None = None
    content_id: str | None = None  # the file's content fingerprint
    sketch: dict[str, Any] | None = None  # identity.SampleSketch.to_dict: tells this drive from others
    worker: str = ""
    cpu_seconds: float = 0.0  # CPU time of the worker process during the task (all its threads)
    no_data_reason: str | None = None  # why the run read no data at all (None: it read some)
    wheel_unknowns: dict[str, str] = field(default_factory=dict)  # wheel → why its squeal could not be looked for
    peak_rss_bytes: int | None = None  # the worker process's peak resident memory so far (None: not known)
    memory_limit_bytes: int | None = None  # the Dask worker's memory limit (None: none, or not on Dask)
    window: Window | None = None  # the time window this task replayed (None: the whole recording)
    #: A window's run: wheel → distance covered before its start and before its end (km; None: no speed channel)
    window_distance_km: dict[str, tuple[float | None, float | None]] = field(default_factory=dict)
    data_first_ns: int | None = None  # time of the first item the run fed (a window's: after its read start)
    data_last_ns: int | None = None  # time of the last item it fed
    windows: int = 1  # how many windows the recording was replayed in (a merged result)
    #: Each task behind a (merged) result: (worker, peak resident memory, memory limit, CPU seconds)
    tasks: list[tuple[str, int | None, int | None, float]] = field(default_factory=list)


@dataclass(frozen=True)
class Window:
    """One time window of a long recording: the events it owns and what it reads (docs/batch.md).

    The window owns the squeal events detected in ``[start_ns, end_ns)`` and the hub-mode identifications
    reported (their quiet stretch ending) there; it reads from ``read_from_ns`` (``warmup_s`` before its start,
    so that detectors, brake context and hub-mode identification settle) and runs past its end until the squeal
    events and the brake application it owns have ended. None: the recording's start (first window) or end
    (last window).
    """

    index: int
    count: int
    start_ns: int | None
    end_ns: int | None
    read_from_ns: int | None
    first_ns: int  # the recording's first message time (for the text)

    def owns(self, t_ns: int) -> bool:
        return (self.start_ns is None or t_ns >= self.start_ns) and (self.end_ns is None or t_ns < self.end_ns)

    @property
    def span_s(self) -> tuple[float, float | None]:
        """(start, end) in seconds from the recording's start (end None: to the end)."""
        start = 0.0 if self.start_ns is None else (self.start_ns - self.first_ns) / NS_PER_S
        return start, None if self.end_ns is None else (self.end_ns - self.first_ns) / NS_PER_S

    def text(self) -> str:
        start, end = self.span_s
        return f"window {self.index + 1}/{self.count} ({start:g}–{'end' if end is None else f'{end:g}'} s)"


class _WindowRun:
    """The pipeline's ``stop_before`` for one window: notes each wheel's distance at the window's edges and
    ends the input once it is past the end and nothing the window owns is unfinished."""

    def __init__(self, window: Window, monitors: dict[str, Any]) -> None:
        self.window = window
        self.monitors = monitors
        self.at_start: dict[str, float | None] | None = None if window.start_ns is not None else {
            w: 0.0 for w in monitors}
        self.at_end: dict[str, float | None] | None = None
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def _distances(self) -> dict[str, float | None]:
        return {w: m.context.distance_km for w, m in self.monitors.items()}

    def __call__(self, t_ns: int) -> bool:
        window = self.window
        if self.at_start is None and t_ns >= window.start_ns:  # type: ignore[operator]
            self.at_start = self._distances()
        if window.end_ns is not None and t_ns >= window.end_ns:
            if self.at_end is None:
                self.at_end = self._distances()
            if self._finished(window.end_ns):
                return True
        if self.first_ns is None:
            self.first_ns = t_ns
        self.last_ns = t_ns if self.last_ns is None else max(self.last_ns, t_ns)
        return False

    def _finished(self, end_ns: int) -> bool:
        for monitor in self.monitors.values():
            if any(t < end_ns for t in monitor.unfinished_detections_ns()):
                return False
            applications = monitor.context.applications
            if applications and applications[-1].end_ns is None and applications[-1].start_ns < end_ns:
                return False
        return True

    def distance_km(self) -> dict[str, tuple[float | None, float | None]]:
        at_start = self.at_start or self._distances()  # never reached its start: it read nothing of its own
        at_end = self.at_end or self._distances()
        return {w: (at_start.get(w), at_end.get(w)) for w in self.monitors}


def peak_rss_bytes() -> int | None:
    """This process's peak resident set size (``ru_maxrss``), None where the platform does not tell."""
    try:
        import resource
    except ImportError:  # not on POSIX
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) * (1 if sys.platform == "darwin" else 1024)  # bytes on macOS, KiB on Linux


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    """BLAS (OpenBLAS, MKL) single-threaded while a recording is replayed, when threadpoolctl is installed.

    The pipeline's matrices are small: a second BLAS thread buys nothing, and on a busy machine a call
    waits for both threads to be scheduled (measured on a loaded 2-core machine: a 10 s drive with many
    hub-mode fits took 3.6 s instead of 8.0 s with one thread). A worker process per core is the parallelism;
    forked workers inherit the coordinator's thread pool, which ``OMP_NUM_THREADS`` in their environment
    cannot change any more.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # the dask extra without threadpoolctl: BLAS as configured
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def dask_setup(worker: Any = None) -> None:
    """Warm a Dask worker at its start: ``dask worker --preload squealguard.service.batch`` imports this module
    and calls this, so the pipeline's imports (numpy, scipy, detectors, twin) are not paid by the first task."""
    import squealguard.service.pipeline  # noqa: F401


def replay_recording(path: str, recording_id: str, options: BatchOptions = BatchOptions(),
                     window: Window | None = None) -> ReplayResult:
    """Run the pipeline over one recording, or one time ``window`` of it, without store and sinks (a Dask task,
    or the serial path); the coordinator merges a recording's windows (:func:`merge_windows`).

    Never raises for a bad recording: a file that cannot be read at all gives status ``failed``
    with the error message; a damaged one ``partial`` with what could be read.
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        result = _replay(path, recording_id, options, wall0, worker, window)
        result.cpu_seconds = time.process_time() - cpu0
    except KeyboardInterrupt:
        raise
    except SquealguardError as exc:
        result = ReplayResult(path, recording_id, "failed", str(exc), type(exc).__name__,
                              wall_seconds=time.perf_counter() - wall0, worker=worker)
    except Exception as exc:  # a bug or an unforeseen damage: report it by name, the batch goes on
        where = traceback.extract_tb(exc.__traceback__)[-1]
        detail = f"{path}: {type(exc).__name__}: {exc} (at {Path(where.filename).name}:{where.lineno})"
        log.debug("replay of %s failed", path, exc_info=True)
        result = ReplayResult(path, recording_id, "failed", detail, type(exc).__name__,
                              wall_seconds=time.perf_counter() - wall0, worker=worker)
    result.peak_rss_bytes, result.memory_limit_bytes = peak_rss_bytes(), _worker_memory_limit()
    result.window = window
    result.tasks = [(worker, result.peak_rss_bytes, result.memory_limit_bytes, result.cpu_seconds)]
    return result


def _worker_memory_limit() -> int | None:
    """The memory limit of the Dask worker running this task (its nanny restarts it above 95 %), None when
    there is none or this is not a Dask worker."""
    if sys.modules.get("distributed") is None:  # the serial path: never import Dask for this
        return None
    try:
        from distributed import get_worker

        limit = get_worker().memory_manager.memory_limit
    except (ImportError, ValueError, AttributeError):  # not in a worker, or a distributed without a memory manager
        return None
    return int(limit) if limit else None


def _replay(path: str, recording_id: str, options: BatchOptions, wall0: float, worker: str,
            window: Window | None = None) -> ReplayResult:
    from squealguard.errors import InputError
    from squealguard.ingest.source import TimeWindow
    from squealguard.service.assembly import open_recording, run_info
    from squealguard.service.pipeline import Pipeline

    recording = Path(path)
    if not recording.is_file():
        raise InputError(f"{path}: no such file")
    content = fingerprint(recording)
    # a window is read from its warm-up start on, through the chunk index (ingest/mcap_source.py); its end is
    # open: the run stops itself once past the window's end with nothing it owns unfinished (_WindowRun)
    reading = None if window is None or window.read_from_ns is None else TimeWindow(window.read_from_ns, None)
    source, wheels, vehicle = open_recording(recording, options.config, options.mapping, options.dbc, reading)
    seen = identity_recording_id(content, vehicle)
    if seen != recording_id:  # a remote worker that sees other bytes (or another sidecar) under this path
        raise InputError(f"{path}: the worker {worker} sees a different recording (content {content}, vehicle "
                         f"{vehicle}: id {seen}, expected {recording_id}); workers need the same files at the "
                         "same paths")
    run = run_info(recording_id, vehicle, wheels, path, live=False)
    pipeline = Pipeline(source, wheels, run, None, None, [])
    edges = None
    if window is not None:
        edges = pipeline.stop_before = _WindowRun(window, pipeline.monitors)
    with _one_blas_thread():
        result = pipeline.run()
    if result.interrupted:
        raise KeyboardInterrupt
    report = source.report
    out = ReplayResult(
        path, recording_id, "partial" if result.partial else "complete", result.detail, None, vehicle,
        wheel_ids={w: c.wheel_id for w, c in wheels.items()},
        brake_applications={w: int(state["brake_applications"]) for w, state in result.wheels.items()},
        applications={w: m.context.application_rows() for w, m in pipeline.monitors.items()},
        distance_km={w: state.get("distance_km") for w, state in result.wheels.items()},
        events=list(result.events), issues=[str(i) for i in report.issues],
        data_seconds=result.data_seconds, wall_seconds=time.perf_counter() - wall0,
        recording_start_ns=report.start_ns, recording_end_ns=report.end_ns, content_id=content,
        sketch=source.sketch.to_dict(), worker=worker, no_data_reason=result.no_data_reason,
        wheel_unknowns=dict(result.wheel_unknowns))
    if edges is not None:
        out.window_distance_km = edges.distance_km()
        out.data_first_ns, out.data_last_ns = edges.first_ns, edges.last_ns
    return out


# -- time windows of long recordings -------------------------------------------------
def recording_span_ns(path: str | Path) -> tuple[int, int] | None:
    """(first, last) message time of an MCAP recording from its summary, without reading its chunks; None for
    anything that cannot be split into windows (no chunk index: a truncated MCAP, CAN logs)."""
    from squealguard.ingest.mcap_source import McapSource

    if not str(path).lower().endswith(".mcap"):
        return None  # CAN logs have no time index: a window would be found by reading from the start
    try:
        return McapSource(path).time_span_ns
    except (SquealguardError, OSError, ValueError):
        return None


def plan_windows(first_ns: int, last_ns: int, window_s: float, warmup_s: float = WARMUP_S) -> list[Window]:
    """The windows of a recording spanning ``first_ns``–``last_ns``: ``round(duration / window_s)`` of equal
    length, edges on whole milliseconds; one window (the whole recording) when that rounds to fewer than 2."""
    duration_ns = last_ns - first_ns
    count = round(duration_ns / (window_s * NS_PER_S)) if window_s > 0 else 0
    if count < 2:
        return [Window(0, 1, None, None, None, first_ns)]
    step_ms = duration_ns / count / 1e6
    edges = [first_ns + round(k * step_ms) * 1_000_000 for k in range(1, count)]
    warmup_ns = round(warmup_s * NS_PER_S)
    out = []
    for k in range(count):
        start = edges[k - 1] if k > 0 else None
        end = edges[k] if k < count - 1 else None
        read_from = None if start is None or start - warmup_ns <= first_ns else start - warmup_ns
        out.append(Window(k, count, start, end, read_from, first_ns))
    return out


@dataclass(frozen=True)
class WindowPolicy:
    """When a batch splits recordings into time windows (``batch --window-seconds``, docs/batch.md).

    Only on Dask, never in-process (one process gains nothing from windows, and a serial run is the exact
    whole-drive replay). A recording with a chunk index longer than 1.5 ``window_s`` is split when there are more
    workers than recordings to replay, or when it alone is longer than the batch's share of one worker (its
    whole duration over the workers): then one long drive would end the batch alone.
    """

    window_s: float = WINDOW_S  # 0: never split
    warmup_s: float = WARMUP_S
    workers: int | None = None  # the workers expected (None: ask the client)

    def plan(self, spans: dict[int, tuple[int, int] | None], sizes: dict[int, int | None],
             workers: int) -> dict[int, list[Window]]:
        """Recording index → its windows, for the recordings to split (the others are whole)."""
        if self.window_s <= 0 or workers < 2 or not spans:
            return {}
        durations = {i: (span[1] - span[0]) / NS_PER_S for i, span in spans.items() if span is not None}
        if not durations:
            return {}
        # recordings without a span (CAN logs): their duration estimated by their size at the MCAPs' rate
        known_bytes = sum(sizes.get(i) or 0 for i in durations) or 1
        seconds_per_byte = sum(durations.values()) / known_bytes
        total_s = sum(durations.get(i, (sizes.get(i) or 0) * seconds_per_byte) for i in spans)
        share_s = total_s / workers
        out = {}
        for i, duration_s in durations.items():
            if duration_s > 1.5 * self.window_s and (workers > len(spans) or duration_s > share_s):
                first, last = spans[i]  # type: ignore[misc]
                windows = plan_windows(first, last, self.window_s, self.warmup_s)
                if len(windows) > 1:
                    out[i] = windows
        return out


def merge_sketches(sketches: Iterable[dict[str, Any] | None]) -> dict[str, Any] | None:
    """The sample sketch of a whole recording from its windows' (``SampleSketch.to_dict``): their points on the
    coarsest step among them, coarsened as the whole run's would be (the same instants and values)."""
    from squealguard.service.identity import SampleSketch

    merged = SampleSketch.merged(sketches)
    return merged.to_dict() if merged is not None else None


def _same_squeal(a: Event, b: Event) -> bool:
    """Two windows' versions of one squeal: same wheel and channel, overlapping in time, near in frequency."""
    if a.wheel != b.wheel or a.channel != b.channel or a.end_ns is None or b.end_ns is None:
        return False
    if a.start_ns > b.end_ns or b.start_ns > a.end_ns:
        return False
    fa, fb = a.data.get("frequency_hz"), b.data.get("frequency_hz")
    return fa is None or fb is None or abs(float(fa) - float(fb)) <= EDGE_FREQUENCY_TOLERANCE * max(fa, fb)


def _detected_ns(event: Event) -> int:
    return int(event.data.get("detected_ns") or event.start_ns)


def merge_windows(results: Sequence[ReplayResult]) -> ReplayResult:
    """One recording's result from its windows' (in window order): each event once, from the window that owns it.

    A squeal event belongs to the window in which it was detected; one both edge windows claim (detected a
    frame apart, on either side of the edge) is taken from the earlier window, and one neither claims
    (detected just after the edge by the earlier window, just before it in the later one's warm-up) from the
    later window. A hub-mode identification belongs to the window in which its quiet stretch ends; the first
    hub-mode drift of a wheel is kept. Brake applications belong to the window in which they start; squeal
    events, applications and identifications are renumbered through the recording. A failed window makes the
    recording partial (all of them: failed), with the window named in the detail.
    """
    done = [r for r in results if r.status != "failed"]
    first = results[0]
    wall = sum(r.wall_seconds for r in results)
    tasks = [t for r in results for t in r.tasks]
    if not done:
        detail = "; ".join(f"{r.window.text() if r.window else 'window'}: {r.detail}" for r in results)
        return ReplayResult(first.path, first.recording_id, "failed", detail, first.error_type, wall_seconds=wall,
                            worker=first.worker, windows=len(results), tasks=tasks,
                            peak_rss_bytes=first.peak_rss_bytes, memory_limit_bytes=first.memory_limit_bytes)
    events: list[Event] = []
    applications: dict[str, list[dict[str, Any]]] = {}
    counts: dict[str, int] = {}
    distance: dict[str, float | None] = {}
    squeal_number: dict[str, int] = {}
    hub_number: dict[tuple[str, str], int] = {}
    drift_seen: set[str] = set()
    details: list[str] = []
    issues: list[str] = []
    taken_before: list[Event] = []  # the squeal events taken from the previous window (closed)
    previous_failed = False
    for result in results:
        window = result.window
        assert window is not None
        if result.status == "failed":
            details.append(f"{window.text()} failed: {result.detail}")
            taken_before, previous_failed = [], True
            continue
        if result.status == "partial":
            details.append(f"{window.text()}: {result.detail or 'input damaged'}")
        issues.extend(i for i in result.issues if i not in issues)
        start = window.start_ns if window.start_ns is not None else -math.inf
        # brake applications: owned by start; a window's local number → the recording's
        renumber: dict[str, dict[int, int]] = {}
        for wheel, rows in result.applications.items():
            warm = sum(1 for r in rows if r["start_ns"] < start)
            offset = counts.get(wheel, 0)
            renumber[wheel] = {int(r["index"]): offset + int(r["index"]) - warm for r in rows}
            owned = [r | {"index": renumber[wheel][int(r["index"])]} for r in rows if window.owns(int(r["start_ns"]))]
            applications.setdefault(wheel, []).extend(owned)
            counts[wheel] = offset + len(owned)
        for wheel, (at_start, at_end) in result.window_distance_km.items():
            part = None if at_end is None else at_end - (at_start or 0.0)  # None before: nothing read yet
            distance[wheel] = None if part is None or (wheel in distance and distance[wheel] is None) else \
                (distance.get(wheel) or 0.0) + part
        # squeal events: which of this window's are taken (by their closed version)
        closed = {(e.channel, e.data.get("index")): e for e in result.events if e.kind == "squeal" and not e.is_open}
        rescue_from = start - WARMUP_RESCUE_FRACTION * (window.start_ns - window.read_from_ns) \
            if window.start_ns is not None and window.read_from_ns is not None and not previous_failed else start
        taken: dict[tuple[str, Any], int] = {}
        for key, event in closed.items():
            detected = _detected_ns(event)
            if not (rescue_from <= detected and (window.end_ns is None or detected < window.end_ns)):
                continue
            if any(_same_squeal(event, other) for other in taken_before):
                continue  # the earlier window has it (it saw it open before the edge)
            squeal_number[event.wheel] = squeal_number.get(event.wheel, -1) + 1
            taken[key] = squeal_number[event.wheel]
        taken_now = []
        for event in result.events:
            if event.kind == "squeal":
                key = (event.channel, event.data.get("index"))
                if key not in taken:
                    continue
                values: dict[str, Any] = {"index": taken[key]}
                application = event.data.get("application")
                if application is not None and event.wheel in renumber:
                    values["application"] = renumber[event.wheel].get(int(application), application)
                event = replace(event, data={**event.data, **values})
                if not event.is_open:
                    taken_now.append(event)
            elif event.kind == "hub_mode_drift":
                if event.wheel in drift_seen or not window.owns(event.end_ns or event.start_ns):
                    continue
                drift_seen.add(event.wheel)
            else:  # hub_mode: owned where its quiet stretch ends (where it is reported)
                if not window.owns(event.end_ns or event.start_ns):
                    continue
                number = hub_number[(event.wheel, event.kind)] = hub_number.get((event.wheel, event.kind), -1) + 1
                event = replace(event, data={**event.data, "index": number})
            events.append(event)
        taken_before, previous_failed = taken_now, False
    last, head = results[-1], done[0]
    if len(done) < len(results):
        details.append(WINDOW_FAILED)
    partial = len(done) < len(results) or any(r.status == "partial" for r in done)
    unknown_everywhere = set.intersection(*(set(r.wheel_unknowns) for r in done))
    return ReplayResult(
        first.path, first.recording_id, "partial" if partial else "complete", "; ".join(details) or None, None,
        head.vehicle, wheel_ids=head.wheel_ids, brake_applications=counts, applications=applications,
        distance_km={w: distance.get(w) for w in head.wheel_ids}, events=events, issues=issues,
        data_seconds=((last.data_last_ns - first.data_first_ns) / NS_PER_S
                      if last.status != "failed" and first.status != "failed"
                      and last.data_last_ns is not None and first.data_first_ns is not None
                      else sum(r.data_seconds for r in done)),
        wall_seconds=wall, recording_start_ns=head.recording_start_ns,
        recording_end_ns=done[-1].recording_end_ns, content_id=head.content_id,
        sketch=merge_sketches(r.sketch for r in done), worker=head.worker,
        cpu_seconds=sum(r.cpu_seconds for r in results),
        no_data_reason=None if any(r.no_data_reason is None for r in done) else head.no_data_reason,
        wheel_unknowns={w: head.wheel_unknowns[w] for w in sorted(unknown_everywhere)},
        peak_rss_bytes=max((r.peak_rss_bytes or 0 for r in results), default=0) or None,
        memory_limit_bytes=head.memory_limit_bytes, windows=len(results), tasks=tasks)


# -- what the coordinator does -----------------------------------------------------
def patch_cumulative_damage(events: Iterable[Event], prior: dict[str, float],
                            prior_unknown: dict[str, int] | None = None) -> list[Event]:
    """Events with the wheel's running damage as if the run had started from what the store holds.

    Parameters
    ----------
    events
        One run's events in emission order (a worker's: its twin stage started from nothing).
    prior
        Wheel name → the wheel's stored known damage (``EventStore.wheel_damage`` without this recording).
    prior_unknown
        Wheel name → its stored closed squeal events of unknown damage
        (``EventStore.wheel_unknown_damage_events`` without this recording).

    The twin stage's own ``WheelLife`` in emission order, started as ``Pipeline`` starts it with a store,
    so ``wheel_damage_total``, ``wheel_damage_known``, ``wheel_damage_known_part`` and
    ``wheel_damage_unknown_events`` equal those of a replay with the store (an unknown damage stays unknown).
    """
    prior_unknown = prior_unknown or {}
    lives: dict[str, WheelLife] = {}
    out = []
    for event in events:
        if event.kind == "squeal" and not event.is_open and WHEEL_DAMAGE_TOTAL in event.data:
            life = lives.get(event.wheel)
            if life is None:
                life = lives[event.wheel] = WheelLife(prior.get(event.wheel, 0.0), prior_unknown.get(event.wheel, 0))
            values = life.add(event.data.get(DAMAGE), (event.end_ns - event.start_ns) / NS_PER_S,
                              event.data.get(DAMAGE_UNKNOWN_REASON))
            event = replace(event, data={**event.data, **values})
        out.append(event)
    return out


@dataclass(frozen=True)
class DamageFacts:
    """The damage of a set of closed squeal events: unknown (None) when any of theirs is, never 0 then."""

    damage: float | None  # the sum; None when an event's damage is unknown
    known_part: float  # the sum of the known damages (all of it, or a lower bound)
    unknown_events: int
    events: int
    reason: str | None  # why ``damage`` is None (None when it is known)

    @classmethod
    def of(cls, squeal: Iterable[dict[str, Any]], unknown_reason: str | None = None) -> DamageFacts:
        """From stored event dicts (``Event.to_dict``); ``unknown_reason``: the run could not look (no data)."""
        closed = [e for e in squeal if e.get("end_ns") is not None]
        known = [float(e["data"][DAMAGE]) for e in closed if e["data"].get(DAMAGE) is not None]
        reasons = Counter(str(e["data"].get(DAMAGE_UNKNOWN_REASON) or "damage not computed")
                          for e in closed if e["data"].get(DAMAGE) is None)
        unknown = sum(reasons.values())
        known_part = math.fsum(known)
        if unknown_reason is not None:
            return cls(None, known_part, unknown, len(closed), unknown_reason)
        if not unknown:
            return cls(known_part, known_part, 0, len(closed), None)
        reason = "; ".join(f"{n} of {len(closed)} squeal events: {r}" for r, n in reasons.most_common())
        return cls(None, known_part, unknown, len(closed), reason)

    def text(self) -> str:
        """``0.00105``, or ``unknown (1 of 1 squeal events: no wheel geometry …; ≥ 0 known)``."""
        if self.damage is not None:
            return f"{self.damage:.3g}"
        known = f"; ≥ {self.known_part:.3g} known" if self.known_part else ""
        return f"unknown ({self.reason}{known})"


@dataclass
class RecordingOutcome:
    """One recording of a batch: what happened to it and the events it has in the store."""

    path: str
    recording_id: str | None
    outcome: str  # "complete", "partial", "failed", "skipped"
    detail: str | None = None
    issues: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    vehicle: str | None = None
    wheels: dict[str, dict[str, Any]] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    data_seconds: float | None = None
    wall_seconds: float | None = None
    worker: str | None = None
    cpu_seconds: float | None = None
    same_drive: SameDrive | None = None  # the recording is a drive already stored from another file
    no_data_reason: str | None = None  # the run read no data (a DBC that matches nothing …): everything unknown
    peak_rss_bytes: int | None = None  # the worker's peak memory after this task (BatchResult.worker_memory)
    memory_limit_bytes: int | None = None  # the Dask worker's memory limit (None: none, or not on Dask)
    windows: int = 1  # time windows it was replayed in (docs/batch.md)
    tasks: list[tuple[str, int | None, int | None, float]] = field(default_factory=list)  # (worker, peak, limit, CPU s)

    @property
    def name(self) -> str:
        return Path(self.path).name

    @property
    def unknown_reason(self) -> str | None:
        """Why the run could not look for squeal at all (it failed, or read no data), None when it could."""
        if self.outcome == "failed":
            return f"the recording failed: {self.detail or 'unknown error'}"
        return None if self.no_data_reason is None else f"no data: {self.no_data_reason}"

    @property
    def damage_facts(self) -> DamageFacts:
        """The damage of the recording's stored squeal events (unknown when one's is, or nothing was read)."""
        return DamageFacts.of((e for e in self.events if e["kind"] == "squeal"), self.unknown_reason)

    @property
    def incomplete(self) -> bool:
        """Damaged, failed, no data, or a damage or risk of this run unknown (``replay`` would exit 1)."""
        if self.outcome == "skipped":
            return False
        return (self.outcome != "complete" or self.no_data_reason is not None or self.damage_facts.damage is None
                or any(w.get("squeal_unknown_reason") or w.get("damage_this_run") is None
                       or w.get("risk_level") is None for w in self.wheels.values()))

    def as_dict(self, with_events: bool = True) -> dict[str, Any]:
        squeal = [e for e in self.events if e["kind"] == "squeal"]
        damage = self.damage_facts
        unread = self.unknown_reason is not None
        out = {
            "recording": self.path, "recording_id": self.recording_id, "outcome": self.outcome,
            "detail": self.detail, "issues": self.issues, "warnings": self.warnings, "vehicle": self.vehicle,
            "data_seconds": self.data_seconds, "wall_seconds": self.wall_seconds,
            "cpu_seconds": self.cpu_seconds, "worker": self.worker, "windows": self.windows,
            "complete": not self.incomplete if self.outcome != "skipped" else None,
            "no_data_reason": self.no_data_reason,
            "squeal_events": None if unread else len(squeal),
            "resonance_alarms": None if unread else sum(1 for e in squeal if e["data"].get(RESONANT)),
            "damage": damage.damage,
            "damage_known_part": damage.known_part,
            "damage_unknown_events": damage.unknown_events,
            "damage_unknown_reason": damage.reason,
            "wheels": self.wheels,
            "same_drive": self.same_drive.as_dict() if self.same_drive else None,
        }
        if with_events:
            out["events"] = [event_json(e) for e in self.events]  # as in ``replay --json``
        return out


def _wheel_summaries(events: list[dict[str, Any]], wheel_ids: dict[str, str], applications: dict[str, int],
                     store: EventStore, no_data_reason: str | None = None,
                     wheel_unknowns: dict[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """Each wheel of a written recording, with the keys of ``replay --json``'s wheels (docs/unknowns.md):
    an unknown count, damage or risk is None with its reason, never 0 or ``low``."""
    wheel_unknowns = wheel_unknowns or {}
    out = {}
    for wheel in sorted(set(wheel_ids) | set(applications)):
        squeal = [e for e in events if e["kind"] == "squeal" and e["wheel"] == wheel]
        wheel_id = wheel_ids.get(wheel)
        searched = f"no data: {no_data_reason}" if no_data_reason else wheel_unknowns.get(wheel)
        run = DamageFacts.of(squeal, searched)
        risk = wheel_risk(store, wheel_id) if wheel_id is not None else None
        cumulative = None if searched or risk is None else risk.cumulative_damage
        stored_unknown = 0 if risk is None else risk.damage_unknown_events - run.unknown_events
        cumulative_reason = None
        if cumulative is None:
            parts = [run.reason] if run.reason else []
            if stored_unknown > 0:
                parts.append(f"{stored_unknown} stored squeal events of this wheel have an unknown damage")
            if risk is None:
                parts.append("the wheel has no wheel id")
            elif not risk.has_data:
                parts.append("no data of this wheel in the store")
            cumulative_reason = "; ".join(parts) or "unknown"
        out[wheel] = {
            "wheel_id": wheel_id,
            "brake_applications": applications.get(wheel),
            "squeal_events": None if searched else len(squeal),
            "squeal_unknown_reason": searched,
            "applications_with_squeal": None if searched else len(
                {e["data"].get("application") for e in squeal if e["data"].get("application") is not None}),
            "resonance_alarms": None if searched else sum(1 for e in squeal if e["data"].get(RESONANT)),
            "damage_known": run.damage is not None and cumulative is not None,
            "damage_this_run": run.damage,
            "damage_this_run_known_part": run.known_part,
            "damage_unknown_events": run.unknown_events,
            "damage_unknown_reason": run.reason,
            "cumulative_damage": cumulative,
            "cumulative_damage_known_part": 0.0 if risk is None else risk.damage_known,
            "cumulative_damage_unknown_events": 0 if risk is None else risk.damage_unknown_events,
            "cumulative_damage_unknown_reason": cumulative_reason,
            **_risk(risk, searched),
        }
    return out


def _risk(risk: WheelRisk | None, searched: str | None) -> dict[str, Any]:
    """The wheel's ``risk_level`` (None when unknown, never ``low`` then), rule, reason and ``risk`` object
    (the one definition, from the store: docs/risk.md), as ``replay`` gives them."""
    if risk is None:
        return {"risk_level": None, "risk_rule": None, "risk_unknown_reason": "the wheel has no wheel id",
                "risk": None}
    level, rule = risk.level, risk.rule
    if searched:
        return {"risk_level": None, "risk_rule": rule, "risk_unknown_reason": searched, "risk": risk.to_json()}
    if level not in RISK_ORDER:
        return {"risk_level": None, "risk_rule": rule, "risk_unknown_reason": rule, "risk": risk.to_json()}
    return {"risk_level": level, "risk_rule": rule, "risk_unknown_reason": None, "risk": risk.to_json()}


def write_result(store: EventStore, result: ReplayResult, size_bytes: int | None = None) -> RecordingOutcome:
    """Write one task's result into the store (the coordinator's job) and describe the outcome."""
    if result.status == "failed":
        return RecordingOutcome(result.path, result.recording_id, "failed", result.detail, result.issues,
                                wall_seconds=result.wall_seconds, worker=result.worker,
                                peak_rss_bytes=result.peak_rss_bytes, memory_limit_bytes=result.memory_limit_bytes,
                                windows=result.windows, tasks=result.tasks)
    rid = result.recording_id
    prior = {wheel: store.wheel_damage(wheel_id, rid) for wheel, wheel_id in result.wheel_ids.items()}
    prior_unknown = {wheel: store.wheel_unknown_damage_events(wheel_id, rid)
                     for wheel, wheel_id in result.wheel_ids.items()}
    events = patch_cumulative_damage(result.events, prior, prior_unknown)
    final = {e.event_id: e for e in events}  # an open event is replaced by its closed version
    warnings = []
    for event_id, owner in store.event_recordings(list(final)).items():
        if owner != rid:
            row = store.recording(owner)
            e = final[event_id]
            warnings.append(f"event {event_id} ({e.kind}, {e.wheel}, {e.start_ns / NS_PER_S:.3f} s) has the id of "
                            f"an event of {row.path if row else owner} (an id collision: recording, vehicle, wheel "
                            "id, channel and detection time hash alike); it replaces that event in the store")
    for warning in warnings:
        log.warning("%s: %s", result.path, warning)
    store.begin_recording(rid, result.path, result.vehicle or "vehicle", size_bytes)
    store.write_events(rid, [(event, result.wheel_ids.get(event.wheel)) for event in events])
    store.write_recording_stats(rid, {w: (result.wheel_ids.get(w), n) for w, n in result.brake_applications.items()},
                                result.data_seconds, result.recording_start_ns, distance_km=result.distance_km)
    store.write_brake_applications(rid, result.applications)
    partial = result.status == "partial"
    store.finish_recording(rid, partial, result.detail)
    same = store.identify_drive(rid, result.recording_start_ns, result.recording_end_ns, result.sketch,
                                result.content_id)
    if same is not None:
        warnings.append(same.note())
        log.warning("%s", same.note())
    stored = [e.to_dict() | {"wheel_id": result.wheel_ids.get(e.wheel)} for e in final.values() if not e.is_open]
    stored.sort(key=lambda e: (e["start_ns"], e["event_id"]))
    wheels = _wheel_summaries(stored, result.wheel_ids, result.brake_applications, store, result.no_data_reason,
                              result.wheel_unknowns)
    if result.no_data_reason is not None:
        warnings.append(f"no data: {result.no_data_reason}")
    return RecordingOutcome(result.path, rid, result.status, result.detail, result.issues, warnings,
                            result.vehicle, wheels, stored, result.data_seconds, result.wall_seconds, result.worker,
                            result.cpu_seconds, same, result.no_data_reason, result.peak_rss_bytes,
                            result.memory_limit_bytes, result.windows, result.tasks)


# -- the batch ---------------------------------------------------------------------
@dataclass
class BatchResult:
    """Every recording's outcome, in processing (path) order, and how the batch ran."""

    outcomes: list[RecordingOutcome]
    store: str
    mode: str  # "serial", "local-cluster" or "scheduler"
    workers: int | None = None
    scheduler: str | None = None
    notes: list[str] = field(default_factory=list)
    wall_seconds: float = 0.0

    def count(self, outcome: str) -> int:
        return sum(1 for o in self.outcomes if o.outcome == outcome)

    @property
    def processed(self) -> list[RecordingOutcome]:
        return [o for o in self.outcomes if o.outcome != "skipped"]

    @property
    def exit_code(self) -> int:
        """0 when every recording is complete (or was already), 1 when one is partial or failed, or its result
        is incomplete: no data read, or a damage or risk unknown (docs/unknowns.md)."""
        return 1 if any(o.incomplete for o in self.outcomes) else 0

    def worker_memory(self) -> list[dict[str, Any]]:
        """Each worker process that replayed recordings: its peak resident memory, its memory limit (the
        Dask worker's, None when it has none: this process, or a worker without one), its recordings, the time
        windows among its tasks and the CPU seconds of its replays."""
        workers: dict[str, dict[str, Any]] = {}
        for o in self.processed:
            seen: set[str] = set()
            for worker, peak, limit, cpu_s in o.tasks or [(o.worker or "", o.peak_rss_bytes, o.memory_limit_bytes,
                                                           o.cpu_seconds or 0.0)]:
                if not worker:
                    continue
                entry = workers.setdefault(worker, {"worker": worker, "peak_rss_bytes": None, "recordings": 0,
                                                    "windows": 0, "memory_limit_bytes": limit, "cpu_seconds": 0.0})
                entry["cpu_seconds"] += cpu_s  # the replays' CPU time on this worker (its busy time on an idle core)
                entry["recordings"] += worker not in seen
                entry["windows"] += o.windows > 1  # tasks that were one time window of a recording
                seen.add(worker)
                if peak is not None:
                    entry["peak_rss_bytes"] = max(entry["peak_rss_bytes"] or 0, peak)
        return [workers[w] for w in sorted(workers)]

    def as_dict(self, with_events: bool = True) -> dict[str, Any]:
        return {
            "schema": "squealguard.batch", "schema_version": BATCH_SCHEMA_VERSION,
            "store": self.store, "mode": self.mode, "workers": self.workers, "scheduler": self.scheduler,
            "notes": self.notes, "wall_seconds": self.wall_seconds, "worker_memory": self.worker_memory(),
            "summary": {k: self.count(k) for k in ("complete", "partial", "failed", "skipped")}
            | {"recordings": len(self.outcomes),
               "squeal_events": sum(1 for o in self.processed for e in o.events if e["kind"] == "squeal"),
               "incomplete": sum(1 for o in self.outcomes if o.incomplete)},
            "recordings": [o.as_dict(with_events) for o in self.outcomes],
        }


def recording_suffixes() -> tuple[str, ...]:
    """File suffixes a registered reader handles (MCAP, the CAN log formats, plug-ins)."""
    from squealguard.ingest.source import readers

    return tuple(sorted({s for info in readers().values() for s in info.suffix_list()}))


def expand_recordings(inputs: Sequence[str | Path], store_path: Path | None = None,
                      pattern: str | None = None) -> list[Path]:
    """Recordings named by files and directories, absolute, deduplicated, sorted by path.

    A directory contributes its files (not recursively) that a reader handles by suffix, or those
    matching ``pattern``; event stores (squealguard's SQLite files) are left out. A named file is
    taken as it is, whatever its suffix; a missing one is kept (it is reported as failed).
    """
    suffixes = recording_suffixes()
    store = store_path.resolve() if store_path is not None else None
    found: set[Path] = set()
    for item in inputs:
        path = Path(item).expanduser().absolute()
        if path.is_dir():
            candidates = sorted(path.glob(pattern)) if pattern else sorted(
                p for p in path.iterdir() if p.name.lower().removesuffix(".gz").endswith(suffixes))
            for candidate in candidates:
                if not candidate.is_file() or candidate.resolve() == store:
                    continue
                if candidate.suffix.lower() == ".db" and is_event_store(candidate):
                    log.info("%s: an event store, not a recording: left out", candidate)
                    continue
                found.add(candidate.absolute())
        else:
            found.add(path)
    return sorted(found, key=str)


def _skip_reason(row: RecordingRow | None, force: bool, read_data: bool = True) -> str | None:
    if row is None or force or row.status not in FINISHED_STATUSES:
        return None
    if not read_data:
        return None  # its run read nothing (a DBC that matched nothing …): another try may read it
    if row.status == "partial" and row.detail and "interrupted" in row.detail:
        return None  # a run stopped by Ctrl-C: not a property of the file
    if row.status == "partial" and row.detail and WINDOW_FAILED in row.detail:
        return None  # a window's task failed (its worker lost, the timeout): not a property of the file
    return f"skipped, already {row.status} in the store" + (f" ({row.detail})" if row.detail else "")


ProgressFn = Callable[[int, int, RecordingOutcome], None]


def run_batch(recordings: Sequence[Path], store: EventStore, options: BatchOptions = BatchOptions(), *,
              client: Any = None, connect: Callable[[int], Any] | None = None, force: bool = False,
              progress: ProgressFn | None = None, timeout_s: float | None = None, mode: str | None = None,
              workers: int | None = None, scheduler: str | None = None, notes: Sequence[str] = (),
              windows: WindowPolicy | None = None) -> BatchResult:
    """Replay ``recordings`` into ``store``: on a Dask ``client``, or on the one ``connect(tasks)`` yields
    (a context manager like :func:`dask_client`, entered only when there is something to replay),
    else serially in this process.

    Results are written in the order of ``recordings`` as soon as every earlier one is written.
    ``timeout_s`` bounds the whole batch on Dask: recordings not finished by then are reported as
    failed (and not stored), the others are written. On Dask, ``windows`` decides which long recordings are
    replayed as several time windows (:class:`WindowPolicy`; None: none is); ``connect`` is then called with
    the number of tasks, windows included.
    """
    from squealguard.service.assembly import recording_vehicle

    wall0 = time.perf_counter()
    outcomes: dict[int, RecordingOutcome] = {}
    todo: list[tuple[int, str, str, int | None]] = []  # (index, path, recording id, size)
    known = {r.recording_id: r for r in store.recordings()}
    stats = store.recording_stats(include_duplicates=True)
    read_nothing = ({s["recording_id"] for s in stats}  # stats rows, none with data (older runs have no rows)
                    - {s["recording_id"] for s in stats if (s.get("data_seconds") or 0) > 0})
    seen: dict[str, str] = {}
    total = len(recordings)
    notes = list(notes)

    def done(index: int, outcome: RecordingOutcome) -> None:
        outcomes[index] = outcome
        if progress is not None:
            progress(len(outcomes), total, outcome)

    for index, path in enumerate(recordings):
        text = str(path)
        try:
            content = fingerprint(path)
            size = Path(path).stat().st_size
        except FileNotFoundError:
            done(index, RecordingOutcome(text, None, "failed", f"{text}: no such file"))
            continue
        except OSError as exc:
            done(index, RecordingOutcome(text, None, "failed", f"{text}: cannot read: {exc.strerror or exc}"))
            continue
        try:
            vehicle = recording_vehicle(Path(path), options.config, options.mapping, options.dbc)
        except SquealguardError as exc:  # the worker would fail the same way: say it now
            done(index, RecordingOutcome(text, None, "failed", str(exc)))
            continue
        rid = identity_recording_id(content, vehicle)
        if rid in seen:
            done(index, RecordingOutcome(text, rid, "skipped", f"skipped, same content as {seen[rid]}"))
            continue
        seen[rid] = text
        reason = _skip_reason(known.get(rid), force, rid not in read_nothing)
        if reason is not None:
            row = known[rid]
            if row.duplicate_of is not None:
                counted = known.get(row.duplicate_of)
                reason += f"; the same drive as {counted.path if counted else row.duplicate_of}, counted once from it"
            events = [{k: v for k, v in e.items() if k not in ("recording_id", "recording_status", "duplicate_of")}
                      for e in store.events(recording_id=rid, include_duplicates=row.is_duplicate)]
            done(index, RecordingOutcome(text, rid, "skipped", reason, vehicle=row.vehicle, events=events))
            continue
        todo.append((index, text, rid, size))

    spans: dict[int, tuple[int, int] | None] = {}
    if windows is not None and windows.window_s > 0 and todo and (client is not None or connect is not None):
        spans = {index: recording_span_ns(text) for index, text, _, _ in todo}
    sizes = {index: size for index, _, _, size in todo}

    def planned(count: int | None) -> dict[int, list[Window]]:
        plan = windows.plan(spans, sizes, count or 1) if windows is not None and spans else {}
        if plan:
            notes.append(f"{len(plan)} long recording{'s' if len(plan) > 1 else ''} replayed in time windows "
                         f"({sum(len(w) for w in plan.values())} windows of about {windows.window_s:g} s, "  # type: ignore[union-attr]
                         f"{windows.warmup_s:g} s warm-up each; docs/batch.md)")  # type: ignore[union-attr]
        return plan

    def dask_workers(client: Any) -> int:
        return (windows.workers if windows is not None and windows.workers else None) or len(
            client.scheduler_info().get("workers", {})) or 1

    context = None
    plan: dict[int, list[Window]] = {}
    if connect is not None and todo and client is None:
        expected = windows.workers if windows is not None else None
        plan = planned(expected) if expected else {}
        context = connect(len(todo) + sum(len(w) - 1 for w in plan.values()))
    if client is not None and todo:
        _run_on_dask(client, todo, store, options, done, timeout_s, planned(dask_workers(client)))
        mode = mode or "dask"
    elif context is not None:
        with context as (client, mode, workers):
            scheduler = scheduler or client.scheduler.address
            if not plan and windows is not None and not windows.workers:  # a scheduler's workers: known now
                plan = planned(dask_workers(client))
            _run_on_dask(client, todo, store, options, done, timeout_s, plan)
    else:
        if (connect is not None or client is not None) and not todo:
            mode = "none"
            notes.append("every recording is already in the store or unreadable: no workers used")
        elif connect is not None:  # connect() said a cluster does not pay: one worker, or one recording
            mode, workers = "serial", 1
            notes.append(f"{len(todo)} recording{'s' if len(todo) > 1 else ''} on one worker: replayed in this "
                         "process, no cluster started")
        for index, text, rid, size in todo:
            done(index, write_result(store, replay_recording(text, rid, options), size))
        mode = mode or "serial"
    return BatchResult([outcomes[i] for i in range(total)], str(store.path), mode, workers, scheduler, notes,
                       time.perf_counter() - wall0)


def _run_on_dask(client: Any, todo: list[tuple[int, str, str, int | None]], store: EventStore,
                 options: BatchOptions, done: Callable[[int, RecordingOutcome], None],
                 timeout_s: float | None, plan: dict[int, list[Window]] | None = None) -> None:
    """Replay ``todo`` on ``client``'s workers, largest task first, one task per worker thread at a time.

    The next task is handed out when one finishes (list scheduling): a task sent to a busy worker's queue
    would wait there while another worker idles, and Dask's work stealing moves it only after its interval
    (1 s). Every ``HAND_OUT_POLL_S`` the worker threads are counted again, so that workers joining the scheduler
    mid-batch get tasks. Results are written in the order of ``todo`` as soon as every earlier one is written.
    """
    plan = plan or {}
    batch = uuid.uuid4().hex[:8]  # two batches on one scheduler never share a task
    tasks: list[tuple[float, int, int, str, str, Window | None]] = []  # (bytes to read, index, window, ...)
    for index, text, rid, size in todo:
        if index not in plan:
            tasks.append((float(size or 0), index, 0, text, rid, None))
            continue
        tasks.extend((float(size or 0) / w.count, index, w.index, text, rid, w) for w in plan[index])
    # largest first: a long drive does not end the batch alone; equal sizes in path order (SIZE_CLASS_RATIO);
    # pop() takes the last
    waiting = sorted(tasks, key=lambda t: (_size_class(t[0]), -t[1], -t[2]))
    running: dict[str, tuple[Any, int, str, str, Window | None]] = {}  # key → (future, index, path, id, window)
    finished: queue_module.SimpleQueue[Any] = queue_module.SimpleQueue()  # fed by the futures' done-callbacks
    order = [index for index, *_ in todo]
    info = {index: (text, rid, size) for index, text, rid, size in todo}
    results: dict[int, ReplayResult] = {}
    parts: dict[int, dict[int, ReplayResult]] = {index: {} for index in plan}
    position = 0
    deadline_s = None if timeout_s is None else time.monotonic() + timeout_s

    threads = 0  # worker threads of the scheduler
    counted_s = -math.inf  # when they were counted (time.monotonic)

    def hand_out() -> None:
        nonlocal threads, counted_s
        if not waiting:
            return
        if time.monotonic() - counted_s >= HAND_OUT_POLL_S:  # workers may have joined or left
            threads, counted_s = sum(client.nthreads().values()), time.monotonic()
        for _ in range(min(max(1, threads) - len(running), len(waiting))):
            _, index, part, text, rid, window = waiting.pop()
            suffix = "" if window is None else f"-w{part}"
            future = client.submit(replay_recording, text, rid, options, window,
                                   key=f"squealguard-replay-{batch}-{index}{suffix}-{rid}", pure=False, retries=0)
            running[future.key] = (future, index, text, rid, window)
            future.add_done_callback(finished.put)

    def arrived(index: int, result: ReplayResult) -> None:
        if index not in plan:
            results[index] = result
            return
        parts[index][result.window.index if result.window else 0] = result
        if len(parts[index]) == len(plan[index]):
            results[index] = merge_windows([parts[index][k] for k in range(len(plan[index]))])

    def write_ready() -> None:
        nonlocal position
        while position < len(order) and order[position] in results:
            current = order[position]
            done(current, write_result(store, results.pop(current), info[current][2]))
            position += 1

    try:
        hand_out()
        while running:
            left_s = None if deadline_s is None else deadline_s - time.monotonic()
            if left_s is not None and left_s <= 0:
                break
            try:
                ready = [finished.get(timeout=HAND_OUT_POLL_S if left_s is None else min(HAND_OUT_POLL_S, left_s))]
            except queue_module.Empty:  # nothing finished: count the workers again, look at the deadline
                ready = []
            while not finished.empty():
                ready.append(finished.get())
            ended = [running.pop(future.key) for future in ready if future.key in running]
            hand_out()  # first: a free worker gets its next task before the results are fetched and written
            for future, index, text, rid, window in ended:
                try:
                    result = future.result()
                except Exception as exc:  # the worker died (KilledWorker) or the task could not run
                    result = ReplayResult(text, rid, "failed", f"{text}: the task failed on Dask: "
                                          f"{type(exc).__name__}: {exc}", type(exc).__name__, window=window)
                future.release()
                arrived(index, result)
            write_ready()
        if running or waiting:  # the batch's timeout: what has not arrived is reported as failed
            written = set(order[:position])
            late = f"not finished within the batch's timeout of {timeout_s:g} s"
            for _, index, _, text, rid, window in tasks:
                if index in results or index in written:
                    continue
                if window is None:
                    results[index] = ReplayResult(text, rid, "failed", f"{text}: {late}", "TimeoutError")
                elif window.index not in parts[index]:
                    arrived(index, ReplayResult(text, rid, "failed", late, "TimeoutError", window=window))
            write_ready()
    finally:  # what is still running: the batch's timeout, or an error in the coordinator
        for future, *_ in running.values():
            future.cancel()


def _size_class(size_bytes: float) -> int:
    """Sizes of one class differ by less than :data:`SIZE_CLASS_RATIO` (-1: empty or unknown)."""
    return math.floor(math.log(size_bytes) / math.log(SIZE_CLASS_RATIO)) if size_bytes > 0 else -1


# -- Dask clients -------------------------------------------------------------------
def default_workers() -> int:
    """Number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                connect_timeout_s: float = CONNECT_TIMEOUT_S, *, scheduler_file: str | None = None,
                memory_limit: str | int | None = "auto") -> Iterator[tuple[Any, str, int | None]]:
    """A Dask client: to ``scheduler`` (an address) or the one ``scheduler_file`` names if given, else to a new
    LocalCluster on 127.0.0.1.

    Yields (client, mode, workers); the LocalCluster (one single-threaded worker process per core
    by default, forked from this process with the pipeline imported, each with ``memory_limit``
    — Dask's ``"auto"``: the machine's memory shared out, or e.g. ``"2GB"`` — no dashboard) is closed on exit,
    as is the client.
    """
    from distributed import Client, LocalCluster

    if scheduler or scheduler_file:
        where = scheduler or f"the scheduler file {scheduler_file}"
        if scheduler_file and not Path(scheduler_file).is_file():
            raise UsageError(f"{scheduler_file}: no such scheduler file (dask scheduler --scheduler-file writes it)")
        try:
            client = (Client(scheduler, timeout=connect_timeout_s) if scheduler
                      else Client(scheduler_file=scheduler_file, timeout=connect_timeout_s))
        except (OSError, ValueError) as exc:
            raise UsageError(f"cannot reach the Dask scheduler at {where} within {connect_timeout_s:g} s: "
                             f"{exc}") from None
        try:
            yield client, "scheduler", len(client.scheduler_info().get("workers", {})) or None
        finally:
            client.close()
        return
    import dask

    dask_setup()  # forked workers inherit the pipeline's modules: no imports before their first task
    n = workers or default_workers()
    quiet = _quiet_distributed()
    try:
        # no dashboard; the scheduler's HTTP server (health, metrics) on a free port of 127.0.0.1, not 8787;
        # distributed is imported above: a config.set made before its import would drop its defaults on exit
        with dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(host="127.0.0.1", n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, scheduler_port=0, silence_logs=logging.ERROR,
                                   memory_limit=memory_limit, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        try:
            client = Client(cluster, timeout=connect_timeout_s)
            try:
                yield client, "local-cluster", n
            finally:
                client.close()
        finally:
            cluster.close()
    finally:
        quiet.restore()


class _quiet_distributed:
    """Distributed logs at INFO level (cluster start and stop): keep that out of the command's output
    unless the user asked for verbose logging."""

    def __init__(self) -> None:
        self.logger = logging.getLogger("distributed")
        self.level = self.logger.level
        if logging.getLogger().getEffectiveLevel() >= logging.WARNING:
            self.logger.setLevel(logging.WARNING)

    def restore(self) -> None:
        self.logger.setLevel(self.level)
