"""Benchmark: ``squealguard replay`` of a 10-minute drive against its floor, and its peak memory.

The drive: ``squealguard simulate --scenario j2521 --duration 600 --sample-rate 51200`` (the
J2521-like squeal matrix of the bicycle brake: hub and caliper accelerometers at 51.2 kHz,
three slow channels at 100 Hz, dozens of squeal events), written to a temporary MCAP.

The floor is the least any replay has to do with that file, in this process: mcap's raw
``iter_messages`` (zstd chunks, protobuf ``SampleBlock`` parse), ``numpy.frombuffer`` of the
samples, and one ``numpy.fft.rfft`` pass with the squeal detector's window and hop (Hann,
``SquealConfig.fft_length`` / ``hop_length`` at the drive's rate: 4096 and 1024 at 51.2 kHz)
over every accelerometer sample of both channels, framed block by block as a streaming
detector must. The replay is the real command line (Zenoh on a free loopback port, store in a
temporary directory), run in a fresh process; its time is the pipeline's ``wall_seconds`` from
``--json`` (interpreter start-up and imports are printed separately). Aims: ≤ 3× the floor
without Rerun; with ``--rerun save`` ≤ 4× the floor and ≤ 1.5× the replay without it (issue 17).

The machines here are shared and loaded: floor, replay and replay ``--rerun save`` are run
``--repeat`` times in turn (so each round sees about the same load), and the verdicts are the
medians of the per-round ratios, printed side by side.

Peak memory is VmHWM of the replay process (``/proc/self/status``; ru_maxrss would carry the
parent's peak across fork + exec), for 10 minutes and, with ``--long``, 60 minutes of the same
scenario: it must not grow with the duration.

Usage::

    python benchmarks/replay.py                 # 10 min: floor, replay, replay --rerun save, memory
    python benchmarks/replay.py --long          # and the 60-minute drive for the memory check
    python benchmarks/replay.py --minutes 2 --no-rerun
    python benchmarks/replay.py --profile       # also the top functions of both replays (cProfile, extra
                                                # untimed runs: the profiler's overhead stays out of the ratios)
"""

from __future__ import annotations

import os

os.environ["RERUN_TELEMETRY_ENABLED"] = "false"

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

# Run as a script, this directory comes first on sys.path, and benchmarks/ingest.py would shadow
# the ingest package: put the project root there instead.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))
ROOT = _HERE.parent

import numpy as np  # noqa: E402 (after the sys.path fix)
from mcap.reader import make_reader  # noqa: E402 (after the sys.path fix)
from numpy.lib.stride_tricks import sliding_window_view  # noqa: E402 (after the sys.path fix)
from squealguard.detectors.squeal import SquealConfig  # noqa: E402 (after the sys.path fix)
from squealguard.ingest.schema import SampleBlockMessage  # noqa: E402 (after the sys.path fix)

ACCEL_ROLES = ("hub_accel", "caliper_accel")
AIM_PLAIN = 3.0
AIM_RERUN = 4.0
AIM_RERUN_OVER_PLAIN = 1.5
ENV = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}

# The replay in a fresh process: the command line's main(), then this process's peak RSS on stderr.
_CHILD = """
import json, os, sys, time
os.environ["RERUN_TELEMETRY_ENABLED"] = "false"
sys.path.insert(0, {root!r})
from squealguard.cli.main import main
cpu0 = time.process_time()
if {profile!r}:
    import cProfile, pstats
    profiler = cProfile.Profile()
    code = profiler.runcall(main, {argv!r})
else:
    code = main({argv!r})
peak = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(json.dumps({{"exit": code, "vmhwm_kb": peak, "cpu_s": time.process_time() - cpu0}}), file=sys.stderr)
if {profile!r}:
    pstats.Stats(profiler, stream=sys.stderr).sort_stats("tottime").print_stats(12)
"""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def simulate(path: Path, seconds: float, rate: int) -> float:
    """Write the drive; returns the time it took."""
    started = time.perf_counter()
    subprocess.run([sys.executable, "-m", "squealguard", "simulate", "--scenario", "j2521",
                    "--duration", f"{seconds:g}",
                    "--sample-rate", str(rate), "--out", str(path), "--force"],
                   check=True, capture_output=True, text=True, env=ENV, cwd=ROOT)
    return time.perf_counter() - started


def floor(path: Path) -> tuple[float, int, float]:
    """The floor's time, the number of accelerometer samples it framed and its CPU time."""
    window_cache: dict[float, tuple[int, int, np.ndarray]] = {}
    buffers: dict[str, np.ndarray] = {}
    samples = frames = 0
    config = SquealConfig()
    started = time.perf_counter()
    cpu0 = time.process_time()
    with path.open("rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            if channel.metadata.get("role") not in ACCEL_ROLES:
                continue
            block = SampleBlockMessage.FromString(message.data)
            x = np.frombuffer(block.data, "<i2") * block.scale
            samples += x.size
            rate = block.sample_rate_hz
            if rate not in window_cache:
                n = config.fft_length(rate)
                window_cache[rate] = (n, config.hop_length(rate), np.hanning(n + 1)[:-1])
            n, hop, window = window_cache[rate]
            buffer = buffers.get(channel.topic)
            buffer = x if buffer is None or not buffer.size else np.concatenate([buffer, x])
            if buffer.size >= n:
                count = (buffer.size - n) // hop + 1
                spectra = np.fft.rfft(sliding_window_view(buffer[:(count - 1) * hop + n], n)[::hop] * window, axis=1)
                frames += spectra.shape[0]
                buffer = buffer[count * hop:]
            buffers[channel.topic] = buffer
    elapsed = time.perf_counter() - started
    assert frames > 0
    return elapsed, samples, time.process_time() - cpu0


def replay(path: Path, folder: Path, rerun: bool, profile: bool = False) -> dict:
    """Run ``squealguard replay --json`` in a fresh process; its summary plus process figures."""
    store = folder / f"events-{time.monotonic_ns()}.db"
    argv = ["replay", str(path), "--json", "--store", str(store), "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"]
    rrd = folder / "replay.rrd"
    if rerun:
        argv += ["--rerun", "save", str(rrd)]
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", _CHILD.format(root=str(ROOT), argv=argv, profile=profile)],
                            capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=7200)
    process_s = time.perf_counter() - started
    lines = result.stderr.splitlines()
    tail = next((json.loads(line) for line in lines if line.startswith('{"exit"')), None)
    if result.returncode != 0 or tail is None or tail["exit"] != 0:
        raise SystemExit(f"replay failed ({result.returncode}):\n{result.stderr[-3000:]}")
    summary = json.loads(result.stdout)
    summary.update(process_s=process_s, vmhwm_kb=tail["vmhwm_kb"], cpu_s=tail["cpu_s"],
                   rrd_mb=rrd.stat().st_size / 1e6 if rerun else None)
    if profile:
        start = next(i for i, line in enumerate(lines) if line.startswith('{"exit"'))
        summary["profile"] = "\n".join(lines[start + 1:])
    store.unlink(missing_ok=True)
    return summary


def verdict(ratio: float, aim: float) -> str:
    return "OK" if ratio <= aim else "OVER"


def row(label: str, seconds: float, data_s: float, floor_s: float, note: str = "") -> str:
    return f"  {label:44s} {seconds:8.2f} s {data_s / seconds:8.1f}x real time {seconds / floor_s:7.2f}x floor  {note}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0, help="the drive for the timing (default 10)")
    parser.add_argument("--long", action="store_true", help="also 60 minutes, for the memory check")
    parser.add_argument("--long-minutes", type=float, default=60.0, help=argparse.SUPPRESS)
    parser.add_argument("--sample-rate", type=int, default=51200)
    parser.add_argument("--no-rerun", action="store_true", help="skip the replay with --rerun save")
    parser.add_argument("--profile", action="store_true",
                        help="print the top functions of both replays (extra, untimed runs)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds of floor, replay, replay --rerun save")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="squealguard-bench-") as tmp:
        folder = Path(tmp)
        drive = folder / "drive.mcap"
        written = simulate(drive, args.minutes * 60, args.sample_rate)
        size_mb = drive.stat().st_size / 1e6
        rounds: list[tuple[float, dict, dict | None]] = []
        cpu_rounds: list[tuple[float, float, float | None]] = []
        for k in range(args.repeat):  # floor, replay, replay --rerun save in turn: each round sees the same load
            floor_s, samples, floor_cpu_s = floor(drive)
            plain = replay(drive, folder, rerun=False)
            rerun = None if args.no_rerun else replay(drive, folder, rerun=True)
            rounds.append((floor_s, plain, rerun))
            cpu_rounds.append((floor_cpu_s, plain["cpu_s"], rerun["cpu_s"] if rerun else None))
            print(f"  round {k + 1}/{args.repeat}: floor {floor_s:.2f} s (CPU {floor_cpu_s:.2f} s), replay "
                  f"{plain['wall_seconds']:.2f} s (CPU {plain['cpu_s']:.2f} s)"
                  + (f", --rerun save {rerun['wall_seconds']:.2f} s (CPU {rerun['cpu_s']:.2f} s)" if rerun else ""),
                  flush=True)
        floor_s = median([r[0] for r in rounds])
        plain_s = median([r[1]["wall_seconds"] for r in rounds])
        plain = rounds[0][1]
        data_s = plain["data_seconds"]
        squeal = plain["summary"]["squeal_events"]
        print(f"\nreplay of a {args.minutes:g}-minute j2521 drive at {args.sample_rate} Hz: {size_mb:.1f} MB MCAP, "
              f"{samples / 1e6:.0f} M accelerometer samples, {squeal} squeal events "
              f"({plain['summary']['resonance_alarms']} resonant), {len(plain['events'])} events "
              f"(simulated in {written:.0f} s); medians of {args.repeat} rounds (machine shared: ratios are "
              "the verdict, not the times)")
        config = SquealConfig()
        print(row("floor: mcap read + frombuffer + rfft pass", floor_s, data_s, floor_s,
                  f"(FFT {config.fft_length(args.sample_rate)}, hop {config.hop_length(args.sample_rate)})"))
        plain_ratio = median([r[1]["wall_seconds"] / r[0] for r in rounds])
        print(row("replay (Zenoh on, no Rerun)", plain_s, data_s, floor_s, f"aim <= {AIM_PLAIN:g}x"))
        rerun = rounds[-1][2]  # its .rrd size and process time are printed
        if rerun is not None:
            rerun_s = median([r[2]["wall_seconds"] for r in rounds])
            rerun_ratio = median([r[2]["wall_seconds"] / r[0] for r in rounds])
            over_plain = median([r[2]["wall_seconds"] / r[1]["wall_seconds"] for r in rounds])
            print(row("replay --rerun save", rerun_s, data_s, floor_s,
                      f"aim <= {AIM_RERUN:g}x; {rerun['rrd_mb']:.0f} MB .rrd"))
        print(f"  (the replay times are the pipeline's wall_seconds; the whole process, with interpreter start-up, "
              f"imports and opening the file, took {plain['process_s']:.1f} s"
              + (f" / {rerun['process_s']:.1f} s)" if rerun else ")"))
        cpu_plain = median([c[1] / c[0] for c in cpu_rounds])
        print("\n  side by side, median of the per-round ratios of wall time and of CPU time (the process, all its")
        print("  threads: what a shared, loaded machine disturbs least, so the verdict is on CPU)")
        print("                                        wall     CPU")
        print(f"    replay / floor                    {plain_ratio:6.2f}  {cpu_plain:6.2f}   aim <= {AIM_PLAIN:g}  "
              f"{verdict(cpu_plain, AIM_PLAIN)}")
        if rerun is not None:
            cpu_rerun = median([c[2] / c[0] for c in cpu_rounds])
            cpu_over = median([c[2] / c[1] for c in cpu_rounds])
            print(f"    replay --rerun save / floor       {rerun_ratio:6.2f}  {cpu_rerun:6.2f}   aim <= {AIM_RERUN:g}  "
                  f"{verdict(cpu_rerun, AIM_RERUN)}")
            print(f"    replay --rerun save / replay      {over_plain:6.2f}  {cpu_over:6.2f}   "
                  f"aim <= {AIM_RERUN_OVER_PLAIN:g}  {verdict(cpu_over, AIM_RERUN_OVER_PLAIN)}")
            print(f"    .rrd size                         {rerun['rrd_mb']:6.0f} MB "
                  f"({rerun['rrd_mb'] / args.minutes:.1f} MB per minute of data)")
        if args.profile:
            print("\nreplay profile (cProfile, by own time; an extra run):\n"
                  + replay(drive, folder, rerun=False, profile=True)["profile"])
            if not args.no_rerun:
                print("\nreplay --rerun save profile (cProfile, by own time; an extra run):\n"
                      + replay(drive, folder, rerun=True, profile=True)["profile"])

        print("\npeak memory of the replay process (VmHWM):")
        peaks = [(args.minutes, plain["vmhwm_kb"])]
        if rerun:
            print(f"  {args.minutes:5g} min with --rerun save  {rerun['vmhwm_kb'] / 1024:7.1f} MiB")
        if args.long:
            drive.unlink()
            long_drive = folder / "long.mcap"
            written = simulate(long_drive, args.long_minutes * 60, args.sample_rate)
            long = replay(long_drive, folder, rerun=False)
            peaks.append((args.long_minutes, long["vmhwm_kb"]))
            print(f"  ({args.long_minutes:g} min: {long_drive.stat().st_size / 1e6:.0f} MB, "
                  f"simulated in {written:.0f} s, "
                  f"replayed in {long['wall_seconds']:.1f} s = {long['data_seconds'] / long['wall_seconds']:.1f}x "
                  f"real time, {long['summary']['squeal_events']} squeal events)")
        for minutes, kb in peaks:
            print(f"  {minutes:5g} min                   {kb / 1024:7.1f} MiB")
        if len(peaks) > 1:
            print(f"  -> {peaks[1][0]:g} min needs {peaks[1][1] / peaks[0][1]:.2f}x the memory of {peaks[0][0]:g} min "
                  f"(aim: no growth, <= 1.2)")
        else:
            print("  (run with --long for the 60-minute comparison)")


if __name__ == "__main__":
    main()
