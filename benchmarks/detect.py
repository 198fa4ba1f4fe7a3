"""Squeal-detector throughput side by side with its floor.

    python benchmarks/detect.py                  # 60 s of a fresh demo drive at 25.6 and 51.2 kHz
    python benchmarks/detect.py --seconds 30     # shorter
    python benchmarks/detect.py --json

The samples are the caliper accelerometer of a fresh simulated drive (scenario
``demo``, seed 401, every disturbance on), fed to ``SquealDetector`` (preset
``bicycle``, with the drive's brake context) in the sources' 1024-sample blocks.
The floor is one ``numpy.fft.rfft`` pass with the same window and hop over the
same samples (all frames in one call): the cost of the spectra alone. The aim
(issue 5) is a detector at ≥ 0.5 of the floor's speed. For reference the table
also gives a second floor, the same rfft called once per 1024-sample block (the
frames a block completes), i.e. without the detector's batching.

Detector and floors run alternately ``--repeats`` times (the machine may be shared: other processes only
ever slow a run down, and alternating slows all three alike). Every figure is a median over the repeats:
the ratio to each floor is the median of the per-repeat ratios (each detector run against the floor runs
right after it), in wall-clock time and in the process's CPU time (which a busy machine moves less: time
spent waiting for a core is not counted); the table also gives the ratio of the fastest runs. The load
average is printed before and after. BLAS threads are limited to one (``OPENBLAS_NUM_THREADS`` unless set).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

# benchmarks/ holds scripts named like packages (ingest.py): never import from the script's directory
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

import numpy as np  # noqa: E402
from numpy.lib.stride_tricks import sliding_window_view  # noqa: E402

AIM_RATIO = 0.5
BLOCK = 1024
SEED = 401


def drive_samples(seconds: float, rate: int) -> tuple[np.ndarray, dict[str, np.ndarray], int]:
    """Caliper acceleration and slow signals of a fresh demo drive (repeated to ``seconds``)."""
    from squealguard.sim.drive import Drive
    from squealguard.sim.scenario import load_scenario

    scenario = load_scenario("demo").with_overrides(duration_s=seconds, seed=SEED, sample_rate_hz=rate)
    drive = Drive(scenario)
    caliper, slow = [], {}
    for chunk in drive.chunks():
        caliper.append(drive.specs["caliper_accel"].to_raw(chunk.accel["caliper_accel"]))
        for role, values in chunk.slow.items():
            slow.setdefault(role, []).append(values)
    raw = np.concatenate(caliper)
    return raw * drive.specs["caliper_accel"].scale, {r: np.concatenate(v) for r, v in slow.items()}, \
        drive.start_time_ns


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _since(started: tuple[float, float]) -> tuple[float, float]:
    wall, cpu = _clocks()
    return wall - started[0], cpu - started[1]


def time_detector(x: np.ndarray, rate: float, slow: dict[str, np.ndarray],
                  t0_ns: int) -> tuple[tuple[float, float], int, int]:
    """(wall s, CPU s) of the detector over the samples in 1024-sample blocks, frames analysed, events."""
    from squealguard.detectors.context import BrakeContext
    from squealguard.detectors.squeal import SquealDetector, configure
    from squealguard.ingest.blocks import NS_PER_S, SampleBlock

    context = BrakeContext("front")
    units = {"brake_pressure": "bar", "wheel_speed": "km/h", "disc_temperature": "degC"}
    for role, values in slow.items():  # the context first: the detector asks it about the brake
        context.feed(SampleBlock(f"front/{role}", units[role], t0_ns, 100.0, values))
    blocks = [SampleBlock("front/caliper_accel", "m/s^2", t0_ns + round(i * NS_PER_S / rate), rate,
                          x[i:i + BLOCK], k) for k, i in enumerate(range(0, x.size, BLOCK))]
    detector = SquealDetector("front/caliper_accel", configure("bicycle"), context)
    events = 0
    started = _clocks()
    for block in blocks:
        events += len(detector.feed(block))
    events += len(detector.flush())
    return _since(started), detector.frames_processed, events


def time_floor(x: np.ndarray, n: int, hop: int, batch_frames: int | None = None) -> tuple[tuple[float, float], int]:
    """rfft with the detector's window and hop over the same samples: all frames in one call, or in batches."""
    window = np.hanning(n + 1)[:-1]
    frames = sliding_window_view(x, n)[::hop]
    batch = batch_frames or frames.shape[0]
    started = _clocks()
    for i in range(0, frames.shape[0], batch):
        np.fft.rfft(frames[i:i + batch] * window, axis=1)
    return _since(started), frames.shape[0]


def _median(values: list[float]) -> float:
    return float(np.median(values))


def run(seconds: float, rate: int, repeats: int) -> dict:
    from squealguard.detectors.squeal import configure

    x, slow, t0_ns = drive_samples(seconds, rate)
    config = configure("bicycle")
    n, hop = config.fft_length(rate), config.hop_length(rate)
    load_before = os.getloadavg()[0]
    runs: dict[str, list[tuple[float, float]]] = {"detector": [], "floor": [], "block_floor": []}
    for _ in range(repeats):  # alternately: a busy machine slows all three alike
        timing, frames, events = time_detector(x, rate, slow, t0_ns)
        runs["detector"].append(timing)
        runs["floor"].append(time_floor(x, n, hop)[0])
        runs["block_floor"].append(time_floor(x, n, hop, max(1, BLOCK // hop))[0])  # the frames one block completes
    result: dict = {"sample_rate_hz": rate, "seconds": x.size / rate, "samples": int(x.size), "fft_length": n,
                    "hop": hop, "frames": frames, "events": events, "repeats": repeats, "aim_ratio": AIM_RATIO,
                    "load_average_before": load_before, "load_average_after": os.getloadavg()[0]}
    for clock, i in (("wall", 0), ("cpu", 1)):
        detector = [t[i] for t in runs["detector"]]
        result[f"detector_{clock}_s"] = _median(detector)
        for name in ("floor", "block_floor"):
            floor = [t[i] for t in runs[name]]
            result[f"{name}_{clock}_s"] = _median(floor)
            result[f"ratio_to_{name}_{clock}"] = _median([f / d for f, d in zip(floor, detector, strict=True)])
            result[f"ratio_to_{name}_{clock}_fastest"] = min(floor) / min(detector)
    result["detector_samples_per_s"] = x.size / result["detector_wall_s"]
    result["detector_realtime_factor"] = x.size / rate / result["detector_wall_s"]
    result["floor_samples_per_s"] = x.size / result["floor_wall_s"]
    result["block_floor_samples_per_s"] = x.size / result["block_floor_wall_s"]
    result["ratio_to_floor"] = result["ratio_to_floor_wall"]
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rates", type=int, nargs="+", default=[25600, 51200])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results = [run(args.seconds, rate, args.repeats) for rate in args.rates]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print("squeal detector vs floor (numpy.fft.rfft, same window and hop, same samples: all frames in one call, "
              "and per 1024-sample block)")
        print(f"medians of {args.repeats} repeats; Msamples/s from the median wall time; ratio = floor time / detector "
              f"time (aim >= {AIM_RATIO:g}), wall-clock and CPU, the fastest runs' in brackets")
        print(f"{'rate Hz':>8} {'FFT':>5} {'hop':>5} {'frames':>7} {'events':>6} {'detector':>9} {'× realtime':>10} "
              f"{'floor':>7} {'ratio wall':>15} {'ratio CPU':>15} {'per-block':>9} {'ratio wall':>15} "
              f"{'ratio CPU':>15} {'load':>9}")
        for r in results:
            print(f"{r['sample_rate_hz']:8d} {r['fft_length']:5d} {r['hop']:5d} {r['frames']:7d} {r['events']:6d} "
                  f"{r['detector_samples_per_s'] / 1e6:9.2f} {r['detector_realtime_factor']:10.0f} "
                  f"{r['floor_samples_per_s'] / 1e6:7.2f} "
                  f"{r['ratio_to_floor_wall']:6.2f} [{r['ratio_to_floor_wall_fastest']:5.2f}]  "
                  f"{r['ratio_to_floor_cpu']:6.2f} [{r['ratio_to_floor_cpu_fastest']:5.2f}]  "
                  f"{r['block_floor_samples_per_s'] / 1e6:9.2f} "
                  f"{r['ratio_to_block_floor_wall']:6.2f} [{r['ratio_to_block_floor_wall_fastest']:5.2f}]  "
                  f"{r['ratio_to_block_floor_cpu']:6.2f} [{r['ratio_to_block_floor_cpu_fastest']:5.2f}]  "
                  f"{r['load_average_before']:4.1f}→{r['load_average_after']:<4.1f}")
        worst = min(r["ratio_to_floor_wall"] for r in results)
        worst_cpu = min(r["ratio_to_floor_cpu"] for r in results)
        print(f"aim: detector at >= {AIM_RATIO:g} of the floor (all frames in one call): "
              f"{'met' if worst >= AIM_RATIO else 'MISSED'} (worst median ratio {worst:.2f} wall-clock, "
              f"{worst_cpu:.2f} CPU; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
              f"{': a busy machine, the figures move' if os.getloadavg()[0] > 0.5 * (os.cpu_count() or 1) else ''})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
