"""``squealguard batch``: many recordings on Dask into one store."""

from __future__ import annotations

import argparse
import atexit
import gc
import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from squealguard.cli.options import add_json_option, add_recording_options, add_store_option, open_store
from squealguard.detectors.events import jsonable
from squealguard.errors import UsageError
from squealguard.service.assembly import default_store_path
from squealguard.service.batch import (
    SCHEDULER_ENV,
    WARMUP_S,
    WINDOW_S,
    BatchOptions,
    BatchResult,
    RecordingOutcome,
    WindowPolicy,
    dask_available,
    dask_client,
    default_workers,
    expand_recordings,
    run_batch,
)

DESCRIPTION = ("Replay recordings (files or directories of them) through detectors and twin, as parallel "
               "tasks on Dask distributed, and store every event.")

EPILOG = f"""\
examples:
  squealguard batch drives/                       every recording in drives/, one Dask worker per core
  squealguard batch a.mcap b.mcap c.blf --workers 2
  squealguard batch drives/ --scheduler tcp://10.0.0.5:8786   on a running Dask cluster
  squealguard batch drives/ --scheduler-file /shared/scheduler.json
  squealguard batch drives/ --serial --json       one after the other, every outcome and event as JSON

Each recording is replayed as one task (a LocalCluster on 127.0.0.1 by default, the scheduler of
--scheduler, --scheduler-file or ${SCHEDULER_ENV}; this process with --serial, --workers 1, one recording
to replay, or without the dask extra); on Dask, a long MCAP recording that would end the batch alone is
one task per time window (--window-seconds), merged into one recording. Only this
process writes the event store, in the order of the recordings' paths. A rerun skips recordings already
in the store (complete, or partial because the file is damaged), unless their run read no data or a time
window of it failed; --force replays them. Workers of a remote
scheduler need the recordings at the same absolute paths.
exit codes: 0 all complete, 1 a recording was partial or failed (the others are stored), or its damage or
risk is unknown (no wheel geometry, no data: docs/unknowns.md), 2 usage error.
Documentation: docs/fleet.md, docs/batch.md"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="RECORDING|DIR",
                        help="recordings (MCAP or CAN logs), or directories of them")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help=f"Dask scheduler to use, e.g. tcp://HOST:8786 (default ${SCHEDULER_ENV}, else a "
                             "LocalCluster on 127.0.0.1)")
    parser.add_argument("--scheduler-file", metavar="FILE",
                        help="Dask scheduler named by the file `dask scheduler --scheduler-file FILE` wrote")
    parser.add_argument("--workers", type=int, metavar="N",
                        help=f"worker processes of the LocalCluster (default: the number of cores, "
                             f"{default_workers()} here; 1: in this process, no cluster)")
    parser.add_argument("--memory-limit", metavar="BYTES", default="auto",
                        help="memory limit of each LocalCluster worker, e.g. 2GB; its nanny restarts a worker "
                             "above 95 %% and the task runs again elsewhere (default auto: the machine's memory "
                             "shared out among the workers)")
    parser.add_argument("--serial", action="store_true", help="replay one after the other in this process")
    parser.add_argument("--force", action="store_true", help="replay recordings already in the store again")
    parser.add_argument("--glob", metavar="PATTERN",
                        help="files of a directory to take (default: every file a reader handles by suffix)")
    add_recording_options(parser, config_help="vehicle and wheel description for every recording (default: each "
                                              "recording's metadata or its FILE.toml)")
    parser.add_argument("--window-seconds", type=float, metavar="S", default=WINDOW_S,
                        help=f"on Dask, replay a long MCAP recording as time windows of about S seconds when there "
                             f"are more workers than recordings or it alone is longer than a worker's share of the "
                             f"batch (default {WINDOW_S:g}; 0: never; docs/batch.md)")
    parser.add_argument("--warmup-seconds", type=float, metavar="S", default=WARMUP_S,
                        help=f"data replayed before each window's start so the detectors settle (default "
                             f"{WARMUP_S:g})")
    parser.add_argument("--timeout", type=float, metavar="S", help="give up the batch after S seconds (Dask only)")
    add_json_option(parser, "print every recording's outcome and events as JSON")
    add_store_option(parser)
    parser.set_defaults(func=run_batch_command)


class Progress:
    """The whole batch's progress on stderr: recordings done / total, rate and ETA (by the bytes still to
    replay), a status line rewritten in place on a terminal, one plain line per recording on a pipe."""

    def __init__(self, recordings: list[Path], tty: bool, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.tty = tty
        self.sizes = {}
        for path in recordings:
            try:
                self.sizes[str(path)] = path.stat().st_size
            except OSError:
                self.sizes[str(path)] = 0
        self.started = time.perf_counter()
        self.replayed_bytes = 0
        self.remaining_bytes = sum(self.sizes.values())
        self.drawn = False

    def __call__(self, done: int, total: int, outcome: RecordingOutcome) -> None:
        size = self.sizes.get(outcome.path, 0)
        self.remaining_bytes -= size
        if outcome.outcome != "skipped":
            self.replayed_bytes += size
        elapsed = time.perf_counter() - self.started
        rate = self.replayed_bytes / elapsed if elapsed > 0 and self.replayed_bytes else None
        pace = (f", {rate / 1e6:.1f} MB/s, ETA {self.remaining_bytes / rate:.0f} s" if rate and done < total
                else f", {rate / 1e6:.1f} MB/s" if rate else "")
        text = f"batch {done}/{total} recordings in {elapsed:.0f} s{pace}; {outcome.name[:40]} {outcome.outcome}"
        if self.tty:
            bar = "#" * int(20 * done / total) if total else ""
            self.stream.write(f"\r[{bar:<20}] {text}\033[K")
            self.drawn = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()


def run_batch_command(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler and args.scheduler_file:
        raise UsageError("--scheduler and --scheduler-file exclude each other")
    if args.serial and (args.scheduler or args.scheduler_file):
        raise UsageError("--serial and --scheduler exclude each other")
    if args.window_seconds < 0 or args.warmup_seconds < 0:
        raise UsageError(f"--window-seconds and --warmup-seconds must be 0 or more, got {args.window_seconds:g} "
                         f"and {args.warmup_seconds:g}")
    memory_limit = _memory_limit(args.memory_limit)
    store_path = args.store or default_store_path()
    recordings = expand_recordings(args.inputs, store_path, args.glob)
    if not recordings:
        raise UsageError(f"no recordings in {', '.join(args.inputs)}"
                         + (f" matching {args.glob!r}" if args.glob else " (MCAP or CAN logs by suffix; see --glob)"))
    options = BatchOptions(args.config, args.mapping, args.dbc)
    scheduler = None if args.serial or args.scheduler_file else (args.scheduler or os.environ.get(SCHEDULER_ENV)
                                                                 or None)
    remote = bool(scheduler or args.scheduler_file)
    notes: list[str] = []
    use_dask = not args.serial and (remote or args.workers != 1)
    if use_dask and not dask_available():
        if remote:
            raise UsageError(f"a Dask scheduler was given ({scheduler or args.scheduler_file}) but Dask is not "
                             "installed: pip install 'squealguard[dask]'")
        notes.append("Dask is not installed (pip install 'squealguard[dask]'): the recordings are replayed "
                     "one after the other in this process")
        use_dask = False
    if remote and args.workers is not None:
        notes.append(f"--workers is ignored with a scheduler ({scheduler or args.scheduler_file}): its workers "
                     "do the work")
    for note in notes:
        print(f"squealguard: note: {note}", file=sys.stderr)
    progress = Progress(recordings, sys.stderr.isatty())
    store = open_store(args)
    with imports_frozen():
        try:
            if use_dask:
                def connect(tasks: int):
                    if remote:
                        return dask_client(scheduler, scheduler_file=args.scheduler_file)
                    workers = min(args.workers or default_workers(), tasks)  # no more workers than recordings
                    if workers < 2:
                        return None  # a cluster of one worker only adds its start: replay in this process
                    return dask_client(None, workers, memory_limit=memory_limit)

                windows = WindowPolicy(args.window_seconds, args.warmup_seconds,
                                       None if remote else args.workers or default_workers())
                result = run_batch(recordings, store, options, connect=connect, force=args.force,
                                   progress=progress, timeout_s=args.timeout, notes=notes, windows=windows)
            else:
                result = run_batch(recordings, store, options, force=args.force, progress=progress,
                                   mode="serial", workers=1, notes=notes)
        finally:
            progress.close()
            from squealguard.service.risk import wheel_risk

            # every wheel's risk from the store (docs/risk.md): also right for recordings skipped as already stored
            wheels = {w: (wheel_risk(store, w).to_json(), n) for w, _, n in store.wheels()}
            store.close()
    if args.json:
        print(json.dumps(jsonable(result.as_dict()), indent=2, allow_nan=False))
    else:
        print(format_batch(result, wheels))
    return result.exit_code


@contextmanager
def imports_frozen() -> Iterator[None]:
    """The objects alive now — the imported modules: numpy, scipy, the pipeline, distributed — out of the garbage
    collector's reach while the batch runs (``gc.freeze``), and left to the operating system at the interpreter's
    exit.

    A full collection traverses every tracked object: 55–70 ms with distributed imported, one of them during the
    scan of eight recordings. LocalCluster workers are forked inside the block and inherit the frozen objects, so
    their collections skip them too and do not write to the pages they share with this process (Python's
    ``gc.freeze`` documentation). The block's end unfreezes them (a process that goes on, such as the tests,
    collects them again) and registers ``gc.freeze`` at exit, once however often a process runs the command:
    the interpreter's last collections would otherwise free the modules and the cluster's objects one by one,
    0.1–0.25 s after an in-process batch and 0.3–0.4 s after one on a LocalCluster (docs/batch.md). Exit handlers
    (logging, weakref finalizers) still run.
    """
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
        atexit.unregister(gc.freeze)
        atexit.register(gc.freeze)


def _memory_limit(text: str) -> str | int | None:
    """``--memory-limit``: ``auto``, ``none`` (0: no limit) or a size Dask reads (``2GB``, ``1.5GiB``)."""
    if text.lower() in ("auto", "none", "0"):
        return text.lower() if text.lower() == "auto" else None
    try:
        from dask.utils import parse_bytes

        return parse_bytes(text)
    except (ImportError, ValueError) as exc:
        raise UsageError(f"--memory-limit: expected a size like 2GB or auto, got {text!r} ({exc})") from None


def _bytes_text(n: int | None) -> str:
    return "unknown" if n is None else f"{n / 2**20:.0f} MiB" if n < 2**30 else f"{n / 2**30:.2f} GiB"


def risk_text(risk: dict) -> str:
    """A wheel's risk object in words (as ``replay`` says it, docs/risk.md)."""
    from squealguard.cli.replay import risk_text as replay_risk_text

    return replay_risk_text(risk)


def format_batch(result: BatchResult, wheels: dict[str, tuple[dict, int]]) -> str:
    where = {"serial": "in this process", "none": "(nothing to replay)",
             "local-cluster": f"on a LocalCluster of {result.workers} workers ({result.scheduler})",
             "scheduler": f"on the Dask scheduler {result.scheduler} ({result.workers or '?'} workers)"}
    lines = [f"squealguard batch: {len(result.outcomes)} recordings in {result.wall_seconds:.1f} s "
             f"{where.get(result.mode, result.mode)}"]
    width = min(40, max((len(o.name) for o in result.outcomes), default=10))
    touched: set[str] = set()
    for o in result.outcomes:
        squeal = [e for e in o.events if e["kind"] == "squeal"]
        resonant = sum(1 for e in squeal if e["data"].get("resonant"))
        damage = o.damage_facts.text()  # unknown stays unknown, with the reason (docs/unknowns.md)
        touched |= {w["wheel_id"] for w in o.wheels.values() if w.get("wheel_id")}
        touched |= {e.get("wheel_id") for e in o.events if e.get("wheel_id")}
        if o.outcome == "failed":
            text = f"FAILED: {o.detail}"
        elif o.no_data_reason is not None:
            text = f"NO DATA: {o.no_data_reason}; squeal events unknown, damage unknown"
        else:
            text = f"{len(squeal)} squeal events ({resonant} resonant), damage {damage}"
            if o.data_seconds is not None and o.wall_seconds:
                text += f", {o.data_seconds:.0f} s of data in {o.wall_seconds:.1f} s"
                if o.windows > 1:
                    text += f" ({o.windows} time windows)"
            if o.outcome == "partial":
                text += f"; INPUT DAMAGED: {o.detail}"
            elif o.outcome == "skipped":
                text += f"; {o.detail}"
        lines.append(f"  {o.outcome:<8} {o.name:<{width}}  {text}")
        lines.extend(f"           warning: {w}" for w in o.warnings)
    for wheel_id in sorted(w for w in touched if w in wheels):
        risk, count = wheels[wheel_id]
        lines.append(f"wheel {wheel_id}: risk {risk_text(risk)}; {count} squeal events in the store")
    unknown = [o for o in result.outcomes if o.incomplete and o.outcome == "complete"]
    if unknown:
        lines.append(f"INCOMPLETE: {len(unknown)} recording(s) read without damage to the input but with no data "
                     f"or a damage or risk unknown: {', '.join(o.name for o in unknown)} (exit code 1)")
    for w in result.worker_memory():
        limit = w["memory_limit_bytes"]
        count = f"{w['recordings']} recording{'s' if w['recordings'] != 1 else ''}"
        if w.get("windows"):
            count += f" ({w['windows']} time window{'s' if w['windows'] != 1 else ''})"
        lines.append(f"worker {w['worker']}: {count}, peak memory "
                     f"{_bytes_text(w['peak_rss_bytes'])}" + (f" (limit {_bytes_text(limit)})" if limit else
                                                              " (no limit)")
                     + f", {w.get('cpu_seconds') or 0.0:.1f} s CPU in replays")
    counts = ", ".join(f"{result.count(k)} {k}" for k in ("complete", "partial", "failed", "skipped"))
    lines.append(f"{counts}; events stored in {result.store}")
    lines.extend(f"note: {n}" for n in result.notes)
    return "\n".join(lines)
