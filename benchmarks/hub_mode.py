"""Hub–rim mode identification under base excitation with a second mode 8 % away: SSI-cov against the old fit.

Every drive is one wheel (a hub–rim mode and a second structural mode 8 % above or below it) seen in 3–5 quiet
stretches of 3–10 s at 25.6 kHz, separated by interruptions (a brake application: the identification treats it
as a gap), of hub acceleration driven through the rim (``tests.support.base_excitation``: base excitation, a road
spectrum with a random corner, sensor noise), with seeds never used in the tests. It runs through
``HubModeIdentifier`` (1024-sample blocks, the twin's prior 1 % off the truth) with ``method="ssi-cov"`` (new)
and ``method="fit"`` (the single-mode fit, as before issue 15).

Two levels, each figure beside its aim:

- **per drive**: what the monitor reports per drive and the resonance check uses, the combined estimate of the
  drive's stretches (``HubModeIdentifier.combined``: medians of the last five estimates, with a standard error
  from their own segment spreads, scaled up to their scatter when they disagree), as the last ``hub_mode``
  event's ``reference`` gives it at the end of the drive;
- **per stretch**: every ``hub_mode`` event (one quiet stretch, or several short ones gathered).

Coverage: the error lies within the 95 % interval reported, t(0.975, dof) × standard error (per stretch dof =
``segment_estimates`` − 1, the jackknife's; per drive the reference's ``dof``; the old fit has no dof: 1.96 ×).
A stretch may be refused (ζ's standard error above 20 % of ζ: "stretch too short", its data kept for the next
stretch; or no mode at the spectrum's peak); refusals are counted, and a refusal never reads as "not resonant"
(the resonance check keeps the previous reference, else the twin's mode, else ``resonant: null``). A drive
without any estimate counts as not identified, and is left out of the per-drive figures (counted beside them).

Second part (``--sim-drives``): whole drives of the simulator's own ``hub_base_excitation`` preset (road input
through the rim, a little torque on the hub, a second mode 8 % above or below, dropouts, clipping, squeal),
seeds never used in the tests, through the whole pipeline; every ``hub_mode`` event and each drive's final
reference are scored against the drive's truth.

Cost: CPU time of the identification per second of quiet data, SSI-cov path against the fit alone, same run.
BLAS threads are limited to one (``OPENBLAS_NUM_THREADS`` unless set): the matrices are tiny, and on a busy
machine extra BLAS threads only spin, which CPU time counts.

    python benchmarks/hub_mode.py [--drives 30] [--sim-drives 12] [--seed 930000]
"""

from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from squealguard.detectors.hub_mode import HubModeConfig, HubModeIdentifier  # noqa: E402
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock  # noqa: E402

from tests.support.base_excitation import StructuralMode, base_excited_hub  # noqa: E402

FS = 25600.0
CHANNEL = "front/hub_accel"
SEED0 = 930_000  # tests use seeds below 1000; 500000+ and 900000+ were used to choose the settings
SIM_SEED0 = 9_400  # simulator drives: never used by the tests (nor by benchmarks/detect_accuracy.py, 301-399)
AIMS = {"frequency": 0.005, "damping": 0.15, "coverage": 0.90}


def run(stretches: list[np.ndarray], config: HubModeConfig) -> tuple[list[dict], list[str], float]:
    """hub_mode event data, refusal reasons and CPU seconds of one drive's quiet stretches (gaps between)."""
    identifier = HubModeIdentifier(CHANNEL, config)
    start = time.process_time()
    events = []
    t_ns = 10**18
    for x in stretches:
        for k in range(0, x.size, 1024):
            events += identifier.feed(SampleBlock(CHANNEL, "m/s^2", t_ns + round(k / FS * NS_PER_S), FS,
                                                  x[k:k + 1024]))
        t_ns += round(x.size / FS * NS_PER_S)
        events += identifier.feed(Gap(CHANNEL, t_ns, t_ns + 3 * NS_PER_S, "brake applied"))
        t_ns += 3 * NS_PER_S
    events += identifier.flush()
    spent = time.process_time() - start
    return ([dict(e.data) for e in events if e.kind == "hub_mode"], [r["reason"] for r in identifier.not_identified],
            spent)


def interval(std: float, dof: int) -> float:
    return (stats.t.ppf(0.975, dof) if dof >= 1 else 1.96) * std


def score(e: dict, f_true: float, zeta_true: float, dof: int) -> tuple[float, float, bool, bool, bool]:
    """(f error, ζ error, both within the reported 95 % intervals, f within, ζ within) of one estimate."""
    covered_f = abs(e["frequency_hz"] - f_true) <= interval(e["frequency_std_hz"], dof)
    covered_z = abs(e["damping_ratio"] - zeta_true) <= interval(e["damping_ratio_std"], dof)
    return (e["frequency_hz"] / f_true - 1, e["damping_ratio"] / zeta_true - 1, bool(covered_f and covered_z),
            bool(covered_f), bool(covered_z))


def score_stretch(e: dict, f_true: float, zeta_true: float) -> tuple[float, float, bool, bool, bool]:
    return score(e, f_true, zeta_true, e.get("segment_estimates", 0) - 1)


def score_drive(events: list[dict], f_true: float, zeta_true: float) -> tuple[float, float, bool, bool, bool] | None:
    """The drive's final combined estimate (the last event's ``reference``); None without any estimate."""
    if not events:
        return None
    reference = events[-1]["reference"]
    return score(reference, f_true, zeta_true, reference["dof"])


def figures(rows: list, total: int) -> dict[str, float]:
    got = [r for r in rows if r is not None]
    if not got:
        return {"found": 0.0}
    f = np.abs([r[0] for r in got])
    z = np.abs([r[1] for r in got])
    return {"found": len(got) / total, "n": len(got),
            "f_ok": float(np.mean(f <= AIMS["frequency"])), "f_max": float(f.max()),
            "z_ok": float(np.mean(z <= AIMS["damping"])), "z_p90": float(np.percentile(z, 90)),
            "z_max": float(z.max()), "z_rms": float(np.sqrt(np.mean(np.square([r[1] for r in got])))),
            "covered": float(np.mean([r[2] for r in got])), "covered_f": float(np.mean([r[3] for r in got])),
            "covered_z": float(np.mean([r[4] for r in got]))}


def print_table(title: str, columns: dict[str, dict[str, float]], count_label: str) -> None:
    print(title)
    names = list(columns)
    print(f"{'figure':<48} {'aim':>9} " + " ".join(f"{n:>12}" for n in names))
    lines = [
        (count_label, "—", "found", "{:.2f}"),
        ("frequency error <= 0.5 % (share)", "1.00", "f_ok", "{:.2f}"),
        ("frequency error, max (%)", "<= 0.5", "f_max", "pct3"),
        ("damping error <= 15 % (share)", "1.00", "z_ok", "{:.2f}"),
        ("damping error, rms (%)", "—", "z_rms", "pct1"),
        ("damping error, 90th percentile (%)", "<= 15", "z_p90", "pct1"),
        ("damping error, max (%)", "<= 15", "z_max", "pct1"),
        ("reported 95 % interval covers the error", ">= 0.90", "covered", "{:.2f}"),
        ("  of which: f covered", "—", "covered_f", "{:.2f}"),
        ("  of which: ζ covered", "—", "covered_z", "{:.2f}"),
    ]
    for label, aim, key, fmt in lines:
        cells = []
        for n in names:
            v = columns[n].get(key)
            if v is None:
                cells.append("—")
            elif fmt.startswith("pct"):
                cells.append(f"{100 * v:.{int(fmt[3])}f}")
            else:
                cells.append(fmt.format(v))
        print(f"{label:<48} {aim:>9} " + " ".join(f"{c:>12}" for c in cells))


def synthetic_drives(drives: int, seed0: int) -> None:
    rng = np.random.default_rng(seed0)
    methods = ("ssi-cov", "fit")
    per_drive = {m: [] for m in methods}
    per_stretch = {m: [] for m in methods}
    refusals: list[str] = []
    cost = {m: 0.0 for m in methods}
    seconds = 0.0
    stretches_total = 0
    second_found = 0
    for d in range(drives):
        f_h, zeta_h = rng.uniform(1500, 1900), rng.uniform(0.008, 0.012)
        f_2 = f_h * (1.08 if rng.random() < 0.5 else 0.92)
        share = rng.uniform(0.2, 0.5)
        modes = [StructuralMode(f_h, zeta_h, 1 - share), StructuralMode(f_2, rng.uniform(0.008, 0.015), share)]
        corner, noise = rng.uniform(300, 3000), rng.uniform(0.01, 0.1)
        prior = f_h * rng.uniform(0.99, 1.01)
        count = int(rng.integers(3, 6))
        lengths = rng.uniform(3.0, 10.0, count)
        stretches = [base_excited_hub(q, FS, modes, seed0 + 100 * d + k, road_corner_hz=corner, noise_relative=noise)
                     for k, q in enumerate(lengths)]
        seconds += float(lengths.sum())
        stretches_total += count
        for method in methods:
            events, reasons, spent = run(stretches, HubModeConfig(expected_frequency_hz=prior, method=method))
            cost[method] += spent
            per_stretch[method] += [score_stretch(e, f_h, zeta_h) for e in events]
            per_drive[method].append(score_drive(events, f_h, zeta_h))
            if method == "ssi-cov":
                refusals += reasons
                second_found += sum(any(abs(o["frequency_hz"] / f_2 - 1) < 0.005 for o in e["other_modes"])
                                    for e in events)
    ssi_estimates = len(per_stretch["ssi-cov"])
    print(f"{drives} drives of 3–5 quiet stretches each ({stretches_total} stretches, {seconds:.0f} s of quiet data), "
          f"base excitation, second mode ±8 %, seeds {seed0}+")
    print()
    print_table("PER DRIVE (the combined estimate the resonance check uses, at the end of each drive)",
                {"SSI-cov": figures(per_drive["ssi-cov"], drives), "old fit": figures(per_drive["fit"], drives)},
                "drives with an estimate (share)")
    print()
    stretch = {m: figures(per_stretch[m], stretches_total) for m in methods}
    print_table("PER STRETCH (every hub_mode event)", {"SSI-cov": stretch["ssi-cov"], "old fit": stretch["fit"]},
                "estimates / stretches fed (short ones gathered)")
    print(f"{'stretches refused (SSI-cov), data kept or dropped':<48} {'—':>9} {len(refusals):>12}")
    print(f"{'second mode reported (other_modes, within 0.5 %)':<48} {'1.00':>9} "
          f"{second_found / max(1, ssi_estimates):>12.2f} {'merged':>12}")
    ms = {m: 1e3 * cost[m] / seconds for m in methods}
    print(f"{'cost, ms of CPU per s of quiet data':<48} {'<= 2x old':>9} {ms['ssi-cov']:>12.2f} {ms['fit']:>12.2f}")
    print(f"cost ratio new/old: {ms['ssi-cov'] / ms['fit']:.2f} (aim <= ~2; CPU time, same run, machine load "
          f"{os.getloadavg()[0]:.1f})")
    for reason in refusals:
        print(f"  not identified: {reason}")


def simulator_drives(drives: int) -> None:
    """The simulator's hub_base_excitation drives through the pipeline: every hub_mode event against the truth."""
    from tests.support.accuracy import run_pipeline, simulate_drive

    rows, per_drive, second_found = [], [], 0
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="squealguard-hub-mode-") as tmp:
        for k in range(drives):
            ratio = 1.08 if k % 2 == 0 else 0.92
            drive = simulate_drive("hub_base_excitation", SIM_SEED0 + k, Path(tmp), sample_rate_hz=None,
                                   variant={"disturbances": {"second_mode_frequency_ratio": ratio}})
            truth = drive.truth["hub_mode"]
            f_2 = drive.truth["second_mode"]["frequency_hz"]
            events = [dict(e.data) for e in run_pipeline(drive.path).events if e.kind == "hub_mode"]
            drive.path.unlink(missing_ok=True)
            rows += [score_stretch(e, truth["frequency_hz"], truth["damping_ratio"]) for e in events]
            per_drive.append(score_drive(events, truth["frequency_hz"], truth["damping_ratio"]))
            second_found += sum(any(abs(o["frequency_hz"] / f_2 - 1) < 0.005 for o in e["other_modes"])
                                for e in events)
    print()
    print(f"simulator preset hub_base_excitation: {drives} drives (second mode 8 % above / below), seeds "
          f"{SIM_SEED0}+, {len(rows)} hub_mode estimates ({time.perf_counter() - started:.0f} s)")
    print_table("", {"per drive": figures(per_drive, drives), "per stretch": figures(rows, max(1, len(rows)))},
                "drives with an estimate / estimates (share)")
    print(f"{'second mode reported (other_modes, within 0.5 %)':<48} {'1.00':>9} {'':>12} "
          f"{second_found / max(1, len(rows)):>12.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=30)
    parser.add_argument("--sim-drives", type=int, default=12, help="simulator drives (0: none)")
    parser.add_argument("--seed", type=int, default=SEED0, help="first seed of the synthetic drives")
    args = parser.parse_args()
    if args.drives:
        synthetic_drives(args.drives, args.seed)
    if args.sim_drives:
        simulator_drives(args.sim_drives)


if __name__ == "__main__":
    main()
