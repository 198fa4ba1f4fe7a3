"""Batch benchmark, as the user sees it: the whole ``squealguard batch DIR`` command, one worker against N,
and time windows against whole recordings when one long drive would end the batch alone.

    python benchmarks/batch.py                          # both cases below
    python benchmarks/batch.py --case eight             # 8 demo drives of 120 s at 25.6 kHz, --workers 1 vs 2
    python benchmarks/batch.py --case long              # one 8-minute + three 1-minute drives on 2 workers,
                                                        # time windows (the default) vs --window-seconds 0
    python benchmarks/batch.py --recordings 4 --duration 30 --repeat 3
    python benchmarks/batch.py --drives /tmp/drives     # simulate there once, reuse on the next run

The drives are simulated first (each its own seed and day). Each run is a new process,
``squealguard batch DIR --workers 1`` (this process's pipeline, no cluster) or ``--workers N`` (a
LocalCluster of N forked worker processes), timed from the process start to its end: Python start,
imports, cluster start and shutdown, the replays and the store writes are all in it. Runs alternate,
``--repeat`` times; each writes its own store, and every store is checked to equal the first serial one.
The speed-up is the median one-worker time over the median N-worker time. Other processes on the machine
take cores from both sides: the load average before and after is printed beside the ratio, and the CPU
time of each command (user + system of the process and its children) shows what the run cost. A third side
(``--no-independent`` leaves it out) splits the same drives over N ``--workers 1`` processes started together,
with no coordination at all: on a machine whose cores slow each other down when all are busy, that is the
ceiling of the parallel command, and the ratio of the two shows what Dask and the coordinator cost.

The long case runs ``--workers N`` both times, once with the default ``--window-seconds`` (the 8-minute drive
in time windows) and once with ``--window-seconds 0`` (every recording one task); the ratio is the whole
command's time without windows over with them. The two stores are not identical by design (docs/batch.md):
the benchmark prints how the windowed events differ from the whole-drive ones (count, onsets, frequencies,
damage).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import resource
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/ holds scripts named like packages (ingest.py): never import from the script's directory
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
ROOT = _HERE.parent


def simulate_drives(folder: Path, count: int, duration_s: float, first: int = 1) -> list[Path]:
    from squealguard.cli.main import main

    demo = (ROOT / "squealguard" / "sim" / "scenarios" / "demo.toml").read_text()
    out = []
    for k in range(first, first + count):
        path = folder / f"drive{k:02d}_{duration_s:g}s.mcap"
        if not path.is_file():
            scenario = folder / f"scenario{k}.toml"
            scenario.write_text(re.sub(r"(?m)^start_time = .*$", f"start_time = 2026-06-{k:02d}T08:00:00Z", demo))
            with contextlib.redirect_stdout(io.StringIO()):
                code = main(["simulate", "--scenario", str(scenario), "--duration", f"{duration_s:g}",
                             "--sample-rate", "25600", "--seed", str(k), "--out", str(path), "--force"])
            scenario.unlink()
            if code != 0:
                raise SystemExit(f"simulate failed for {path}")
        out.append(path)
    return out


def content(path: Path) -> tuple[list, list]:
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return (db.execute("SELECT event_id, recording_id, damage, payload FROM events ORDER BY event_id").fetchall(),
                db.execute("SELECT recording_id, status, detail FROM recordings ORDER BY recording_id").fetchall())
    finally:
        db.close()


ENV = os.environ | {"RERUN_TELEMETRY_ENABLED": "false"}


def batch_command(recordings: list[Path], workers: int, store: Path, *extra: str) -> list[str]:
    """The ``squealguard batch`` command line, its store removed first (each run writes a new one)."""
    store.unlink(missing_ok=True)
    return [sys.executable, "-m", "squealguard.cli.main", "batch", *map(str, recordings), "--workers", str(workers),
            "--store", str(store), *extra]


def run_command(recordings: list[Path], workers: int, store: Path, *extra: str) -> tuple[float, float, str]:
    """One whole ``squealguard batch`` process: wall seconds, CPU seconds (with its children), its output."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    run = subprocess.run(batch_command(recordings, workers, store, *extra), capture_output=True, text=True,
                         env=ENV, timeout=3600)
    wall_s = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f"batch --workers {workers} exited {run.returncode}:\n{run.stdout}\n{run.stderr}")
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall_s, cpu_s, run.stdout


def run_independent(groups: list[list[Path]], folder: Path) -> tuple[float, float]:
    """``squealguard batch --workers 1`` on each group at the same time, one process each (separate stores): wall
    seconds until the last ends, CPU seconds of all. What N workers cost with no coordination at all: the
    ceiling of the parallel command on this machine at this moment (two busy cores may each run slower than one)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    processes = [subprocess.Popen(batch_command(group, 1, folder / f"independent-{k}.db"), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True, env=ENV) for k, group in enumerate(groups)]
    for process in processes:
        _, err = process.communicate(timeout=3600)
        if process.returncode != 0:
            raise SystemExit(f"independent batch exited {process.returncode}:\n{err}")
    wall_s = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall_s, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def eight_drives(args: argparse.Namespace, folder: Path, tmp: str) -> int:
    """Serial against N workers, the whole command, on equal drives; 1 when the stores differ."""
    started = time.perf_counter()
    recordings = simulate_drives(folder, args.recordings, args.duration)
    size_mb = sum(p.stat().st_size for p in recordings) / 1e6
    print(f"{len(recordings)} drives of {args.duration:g} s at 25.6 kHz ({size_mb:.1f} MB) ready in "
          f"{time.perf_counter() - started:.1f} s; {os.cpu_count()} cores, load average {load()}")
    times: dict[int, list[tuple[float, float]]] = {1: [], args.workers: []}
    outputs: dict[int, str] = {}
    reference = None
    differ = 0
    loads = [load()]
    independent: list[tuple[float, float]] = []
    for i in range(args.repeat):  # alternating, so that other load hits both sides alike
        for workers in (1, args.workers):
            store = Path(tmp) / f"store-w{workers}-{i}.db"
            wall_s, cpu_s, outputs[workers] = run_command(recordings, workers, store)
            times[workers].append((wall_s, cpu_s))
            if reference is None:
                reference = content(store)
            elif content(store) != reference:  # a bug, or the code changed on disk between the runs
                print(f"STORES DIFFER: --workers {workers} run {i + 1} against the first serial store")
                differ += 1
            print(f"  run {i + 1}: --workers {workers}: {wall_s:.2f} s wall, {cpu_s:.2f} s CPU "
                  f"(load {load()})", flush=True)
        if args.independent:
            groups = [recordings[k::args.workers] for k in range(args.workers)]
            wall_s, cpu_s = run_independent(groups, Path(tmp))
            independent.append((wall_s, cpu_s))
            print(f"  run {i + 1}: {args.workers} independent --workers 1 processes on {len(groups[0])} drives each: "
                  f"{wall_s:.2f} s wall, {cpu_s:.2f} s CPU (load {load()})", flush=True)
    loads.append(load())
    serial = statistics.median(t for t, _ in times[1])
    parallel = statistics.median(t for t, _ in times[args.workers])
    print(f"{'whole command':<40} {'wall s':>8} {'CPU s':>8}")
    for workers in (1, args.workers):
        label = "--workers 1 (in-process, no cluster)" if workers == 1 else f"--workers {workers} (LocalCluster)"
        print(f"{label:<40} {statistics.median(t for t, _ in times[workers]):8.2f} "
              f"{statistics.median(c for _, c in times[workers]):8.2f}")
    if independent:
        alone = statistics.median(t for t, _ in independent)
        print(f"{f'{args.workers} independent processes (no cluster)':<40} {alone:8.2f} "
              f"{statistics.median(c for _, c in independent):8.2f}")
        print(f"the same {len(recordings)} drives as {args.workers} independent processes, started together: "
              f"{serial / alone:.2f}x the serial command; the {args.workers}-worker command takes "
              f"{parallel / alone:.2f}x their time (the ceiling here, with no coordination at all)")
    memory = [line.strip() for line in outputs[args.workers].splitlines() if line.startswith("worker ")]
    print("workers of the last parallel run: " + "; ".join(memory))
    busiest = {w: max(map(float, re.findall(r"([0-9.]+) s CPU in replays", outputs[w])), default=0.0)
               for w in (1, args.workers)}
    if all(busiest.values()):
        print(f"busiest worker's replay CPU: --workers 1 {busiest[1]:.1f} s, --workers {args.workers} "
              f"{busiest[args.workers]:.1f} s: {busiest[1] / busiest[args.workers]:.2f}x for the replays on idle "
              "cores (last runs; start-up not included)")
    print(f"speed-up of the whole command: {serial / parallel:.2f}x on {args.workers} workers "
          f"(median of {args.repeat}; aim ≥ 1.7x); stores identical: {differ == 0}; load average before "
          f"{loads[0]}, after {loads[1]} on {os.cpu_count()} cores")
    return 1 if differ else 0


def stored_events(path: Path, kind: str) -> list[dict]:
    """Every stored event of ``kind`` (without time series), by recording and time, through the store's API."""
    from squealguard.service.store import EventStore

    with EventStore(path, create=False) as store:
        events = store.events(kind=kind, tracks=False)
    return sorted(events, key=lambda e: (e["recording_id"], e["start_ns"], e["event_id"]))


def squeal_events(path: Path) -> list[tuple[str, int, int, float, float | None, bool | None]]:
    """(recording, onset ns, end ns, frequency Hz, damage, resonant) of every closed squeal event of a store."""
    return [(e["recording_id"], e["start_ns"], e["end_ns"], float(e["data"].get("frequency_hz") or 0.0),
             e["data"].get("damage"), e["data"].get("resonant"))
            for e in stored_events(path, "squeal") if e["end_ns"] is not None]


def hub_modes(path: Path) -> list[tuple[str, int, float, float]]:
    """(recording, end ns, frequency Hz, damping ratio) of every hub-mode identification of a store."""
    return sorted((e["recording_id"], e["end_ns"], float(e["data"]["frequency_hz"]), float(e["data"]["damping_ratio"]))
                  for e in stored_events(path, "hub_mode") if e["data"].get("frequency_hz"))


def compare_hub_modes(whole: Path, windowed: Path) -> str:
    """Each windowed hub-mode identification against the whole drive's that ends nearest to it."""
    a, b = hub_modes(whole), hub_modes(windowed)
    df, dz = [], []
    for rid, end, f, z in b:
        same = [x for x in a if x[0] == rid]
        if same:
            x = min(same, key=lambda x: abs(x[1] - end))
            df.append(abs(f / x[2] - 1))
            dz.append(abs(z / x[3] - 1))
    if not df:
        return f"hub-mode identifications: {len(a)} whole, {len(b)} windowed"
    return (f"hub-mode identifications: {len(a)} whole, {len(b)} windowed; against the nearest whole one: "
            f"frequency within {100 * max(df):.3f} % (median {100 * statistics.median(df):.3f} %), damping ratio "
            f"within {100 * max(dz):.1f} % (median {100 * statistics.median(dz):.1f} %)")


def compare_events(whole: Path, windowed: Path) -> str:
    """How a windowed store's squeal events differ from the whole-drive store's, in one line."""
    a, b = squeal_events(whole), squeal_events(windowed)
    if len(a) != len(b) or [r[0] for r in a] != [r[0] for r in b]:
        return f"squeal events: {len(a)} whole, {len(b)} windowed (DIFFERENT COUNT)"
    onset = max((abs(x[1] - y[1]) / 1e6 for x, y in zip(a, b, strict=True)), default=0.0)
    end = max((abs(x[2] - y[2]) / 1e6 for x, y in zip(a, b, strict=True)), default=0.0)
    freq = max((abs(y[3] / x[3] - 1) for x, y in zip(a, b, strict=True) if x[3]), default=0.0)
    damage_a = sum(x[4] or 0.0 for x in a)
    damage_b = sum(y[4] or 0.0 for y in b)
    rel = abs(damage_b / damage_a - 1) if damage_a else 0.0
    flips = sum(1 for x, y in zip(a, b, strict=True) if x[5] != y[5])
    return (f"squeal events: {len(a)} in both; onsets within {onset:.1f} ms, ends within {end:.1f} ms, "
            f"frequencies within {100 * freq:.3f} %, damage {damage_a:.4g} whole vs {damage_b:.4g} windowed "
            f"({100 * rel:.3g} %), resonance verdicts differing: {flips}")


def long_drive(args: argparse.Namespace, folder: Path, tmp: str) -> int:
    """One long drive and short ones on N workers: time windows against every recording as one task."""
    started = time.perf_counter()
    recordings = (simulate_drives(folder, 1, args.long_duration, first=21)
                  + simulate_drives(folder, args.short_recordings, args.short_duration, first=22))
    size_mb = sum(p.stat().st_size for p in recordings) / 1e6
    print(f"one drive of {args.long_duration:g} s and {args.short_recordings} of {args.short_duration:g} s at "
          f"25.6 kHz ({size_mb:.1f} MB) ready in {time.perf_counter() - started:.1f} s; {os.cpu_count()} cores, "
          f"load average {load()}")
    sides = {"windows": ["--window-seconds", f"{args.window_seconds:g}"], "whole": ["--window-seconds", "0"]}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in sides}
    outputs: dict[str, str] = {}
    stores: dict[str, Path] = {}
    loads = [load()]
    for i in range(args.repeat):
        for side, extra in sides.items():
            stores[side] = Path(tmp) / f"store-long-{side}-{i}.db"
            wall_s, cpu_s, outputs[side] = run_command(recordings, args.workers, stores[side], *extra)
            times[side].append((wall_s, cpu_s))
            print(f"  run {i + 1}: --workers {args.workers} {' '.join(extra)}: {wall_s:.2f} s wall, {cpu_s:.2f} s "
                  f"CPU (load {load()})", flush=True)
    loads.append(load())
    print(f"{'whole command, ' + str(args.workers) + ' workers':<40} {'wall s':>8} {'CPU s':>8}")
    for side in sides:
        print(f"{side:<40} {statistics.median(t for t, _ in times[side]):8.2f} "
              f"{statistics.median(c for _, c in times[side]):8.2f}")
    windows = [line.strip() for line in outputs["windows"].splitlines() if "time windows" in line]
    print("windowed run: " + " | ".join(windows))
    # the replays' CPU per worker: on idle cores the busiest worker ends the batch (load-independent, unlike walls)
    busiest = {side: max(map(float, re.findall(r"([0-9.]+) s CPU in replays", outputs[side])), default=0.0)
               for side in sides}
    if all(busiest.values()):
        print(f"busiest worker's replay CPU: whole {busiest['whole']:.1f} s, windows {busiest['windows']:.1f} s: "
              f"{busiest['whole'] / busiest['windows']:.2f}x on idle cores (the replays only, last runs)")
    print(compare_events(stores["whole"], stores["windows"]))
    print(compare_hub_modes(stores["whole"], stores["windows"]))
    whole = statistics.median(t for t, _ in times["whole"])
    windowed = statistics.median(t for t, _ in times["windows"])
    print(f"speed-up of time windows: {whole / windowed:.2f}x (whole command, median of {args.repeat}); "
          f"load average before {loads[0]}, after {loads[1]} on {os.cpu_count()} cores")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", choices=("eight", "long", "all"), default="all")
    parser.add_argument("--recordings", type=int, default=8)
    parser.add_argument("--duration", type=float, default=120.0, help="seconds per drive (default 120)")
    parser.add_argument("--long-duration", type=float, default=480.0, help="the long drive (default 480 s)")
    parser.add_argument("--short-recordings", type=int, default=3, help="short drives beside it (default 3)")
    parser.add_argument("--short-duration", type=float, default=60.0, help="seconds per short drive (default 60)")
    parser.add_argument("--window-seconds", type=float, default=120.0, help="batch --window-seconds (default 120)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=1, help="runs of each side, alternating (default 1)")
    parser.add_argument("--no-independent", dest="independent", action="store_false",
                        help="eight case: leave out the third side, the drives split over N independent --workers 1 "
                             "processes started together (the parallel command's ceiling on this machine)")
    parser.add_argument("--drives", type=Path, help="folder for the drives (kept; default: a temporary one)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="sg-batch-bench-") as tmp:
        folder = args.drives or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        code = 0
        if args.case in ("eight", "all"):
            code |= eight_drives(args, folder, tmp)
        if args.case in ("long", "all"):
            code |= long_drive(args, folder, tmp)
        return code


if __name__ == "__main__":
    sys.exit(main())
