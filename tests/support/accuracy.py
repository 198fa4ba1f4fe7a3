"""Accuracy scoring of detectors, twist and fatigue on fresh simulated drives (no tests here).

Used by ``tests/test_detect_accuracy.py``, ``tests/test_fatigue_accuracy.py``,
``benchmarks/detect_accuracy.py`` and ``benchmarks/fatigue_accuracy.py``.

A drive is simulated in-process (``squealguard.sim.drive.Drive`` into the MCAP
writer, exactly what ``squealguard simulate`` writes), keeping the true hub–rim
twist q_H(t) of every sample (``Chunk.twist_rad``: squeal plus road, never
written to the recording). The MCAP then goes through the whole pipeline
(``ingest.source.open_source`` → ``squealguard.service.pipeline.Pipeline`` with the wheel
configurations of ``squealguard.service.assembly.wheel_configs``, no store, no sinks), and
the events are scored against the ground truth:

- matching: a detected closed squeal event matches a truth event when their
  intervals overlap and its frequency lies within ``FREQUENCY_MATCH_RELATIVE``
  of the truth's frequency range; one detection per truth event (the largest
  overlap), so a truth event split in two counts one true and one false positive;
- frequency error: detected ``frequency_hz`` (median of the track) against the
  truth's ``peak_frequency_hz`` (median of its track), relative;
- onset error: detected ``start_ns`` against the truth's ``start_ns`` (the
  envelope rising through 0.1 of the limit cycle);
- resonance: detected ``resonant`` against the truth's ``resonant``;
- hub–rim frequency: the latest ``hub_mode`` event against the truth's
  ``hub_mode.frequency_hz``;
- twist: ``twist_measured_rad`` and ``twist_predicted_rad`` against the truth's
  ``twist_amplitude_rad``;
- damage per drive: the sum of the events' ``damage`` against a brute-force
  count on the true stress history: ``rainflow.extract_cycles`` on the raw
  samples of σ = stress_per_rad × q_H(t) + preload + the static braking stress
  (the pulling spokes', ``static_braking_stress``) over each truth event's
  window (start − 0.1 s … end + 0.1 s, the truth's and the twin stage's damage
  window), Goodman, Basquin and Miner with the drive's S–N curve.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import statistics
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rainflow
from numpy.typing import NDArray
from scipy import stats
from squealguard.ingest.blocks import NS_PER_S
from squealguard.ingest.source import open_source
from squealguard.twin.fatigue import SNCurve

from squealguard.service.assembly import run_info, wheel_configs
from squealguard.service.pipeline import Pipeline, RunResult
from squealguard.service.wheel_config import MonitorConfig
from squealguard.sim.drive import EVENT_DAMAGE_MARGIN_S, Drive
from squealguard.sim.scenario import load_scenario
from squealguard.sim.writers import McapSink

#: A detection's frequency must lie within this fraction of the truth's frequency range.
FREQUENCY_MATCH_RELATIVE = 0.02
#: Seeds of the shipped recordings (demo, no_squeal) and of the scenario files: never scored.
SHIPPED_SEEDS = frozenset({20260601, 7, 2521, 1516, 3202, 4040, 2230, 1694})
ACCURACY_SAMPLE_RATE_HZ = 25600

#: The aims of issues 5 and 6.
AIMS: dict[str, float] = {
    "recall": 0.98,
    "precision": 0.98,
    "median_frequency_error_relative": 0.002,
    "median_onset_error_s": 0.040,
    "resonance_agreement": 0.98,
    "no_squeal_events": 0,
    "hub_frequency_error_relative": 0.01,
    "twist_measured_error_relative": 0.10,
    "twist_predicted_error_relative": 0.25,
    "damage_error_relative": 0.10,
}


# ----------------------------------------------------------------- drives
@dataclass
class SimulatedDrive:
    """A fresh drive: its MCAP, ground truth and the true twist of every sample."""

    name: str
    path: Path
    truth: dict[str, Any]
    twist_rad: NDArray
    sample_rate_hz: float
    start_time_ns: int
    stress_per_rad_pa: float
    mean_stress_pa: float
    sn_curve: SNCurve

    @property
    def scenario(self) -> str:
        return self.truth["run"]["scenario"]

    @property
    def duration_s(self) -> float:
        return self.twist_rad.size / self.sample_rate_hz


def simulate_drive(scenario: str, seed: int, directory: Path, duration_s: float | None = None,
                   sample_rate_hz: int | None = ACCURACY_SAMPLE_RATE_HZ,
                   variant: dict[str, dict[str, Any]] | None = None) -> SimulatedDrive:
    """Simulate ``scenario`` (its default disturbances: all on) with ``seed`` into ``directory``.

    ``sample_rate_hz`` None keeps the scenario's rate; ``variant`` replaces settings of the scenario's tables
    (``{"disturbances": {"moan_frequency_hz": 260.0}, "twin_overrides": {...}}``).
    """
    if seed in SHIPPED_SEEDS:
        raise ValueError(f"seed {seed} is one of the shipped recordings' or scenario files' seeds; use a fresh one")
    resolved = load_scenario(scenario).with_overrides(duration_s=duration_s, seed=seed, sample_rate_hz=sample_rate_hz)
    for table, values in (variant or {}).items():
        current = getattr(resolved, table)
        replaced = {**current, **values} if isinstance(current, dict) else dataclasses.replace(current, **values)
        resolved = dataclasses.replace(resolved, **{table: replaced})
    disturbances = resolved.disturbances
    off = [name for name in ("road_noise", "sensor_noise", "groan", "wire_brush", "mains_hum", "impacts", "dropout",
                             "clipping", "quantisation") if not getattr(disturbances, name)]
    if off:
        raise ValueError(f"scenario {scenario}: disturbances switched off: {', '.join(off)}")
    name = f"{scenario}-seed{seed}" + (f"-{duration_s:g}s" if duration_s else "")
    if variant:
        name += "-" + ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                               for values in variant.values() for k, v in values.items())
    path = Path(directory) / f"{name}.mcap"
    drive = Drive(resolved)
    sink = McapSink(path)
    sink.open(drive)
    twist: list[NDArray] = []
    try:
        for chunk in drive.chunks():
            sink.write(chunk)
            twist.append(chunk.twist_rad)
        truth = drive.ground_truth()
        sink.close(truth)
    except BaseException:
        sink.abort()
        raise
    return SimulatedDrive(name, path, truth, np.concatenate(twist), float(drive.fs), drive.start_time_ns,
                          drive.stress_per_rad_pa, drive.mean_stress_pa, drive.sn)


def run_pipeline(path: Path) -> RunResult:
    """The recording through the whole pipeline (wheel configs from its metadata; no store, no sinks)."""
    source = open_source(path)
    wheels, vehicle = wheel_configs(source, MonitorConfig(), str(path))
    run = run_info(path.stem, vehicle, wheels, str(path), live=False)
    return Pipeline(source, wheels, run, None, None).run()


# ---------------------------------------------------------------- scoring
@dataclass
class EventScore:
    """One truth event and the detection matched to it (None: missed)."""

    drive: str
    truth_id: int
    truth_start_s: float
    truth_start_ns: int
    truth_frequency_hz: float
    truth_resonant: bool
    truth_twist_rad: float
    truth_predicted_twist_rad: float
    detected: dict[str, Any] | None

    @property
    def matched(self) -> bool:
        return self.detected is not None

    def _value(self, key: str) -> Any:
        return None if self.detected is None else self.detected["data"].get(key)

    @property
    def frequency_error_relative(self) -> float | None:
        f = self._value("frequency_hz")
        return None if f is None else abs(f - self.truth_frequency_hz) / self.truth_frequency_hz

    @property
    def onset_error_s(self) -> float | None:
        if self.detected is None:
            return None
        return abs(self.detected["start_ns"] - self.truth_start_ns) / NS_PER_S

    @property
    def resonance_right(self) -> bool | None:
        flag = self._value("resonant")
        return None if self.detected is None else (flag is not None and bool(flag) == self.truth_resonant)

    def twist_error(self, key: str) -> float | None:
        value = self._value(key)
        if value is None or not self.truth_twist_rad > 0:
            return None
        return (value - self.truth_twist_rad) / self.truth_twist_rad


@dataclass
class DriveScore:
    """Scores of one drive."""

    drive: SimulatedDrive
    result: RunResult
    events: list[EventScore]
    detections: int
    false_positives: list[dict[str, Any]]
    hub_frequency_hz: float | None
    truth_hub_frequency_hz: float
    damage_pipeline: float
    damage_brute_force: float
    damage_brute_force_drive: float
    damage_truth: float
    wall_s: float = 0.0

    @property
    def hub_frequency_error_relative(self) -> float | None:
        if self.hub_frequency_hz is None:
            return None
        return abs(self.hub_frequency_hz - self.truth_hub_frequency_hz) / self.truth_hub_frequency_hz

    @property
    def damage_error_relative(self) -> float | None:
        if self.damage_brute_force <= 0:
            return None
        return (self.damage_pipeline - self.damage_brute_force) / self.damage_brute_force


def _overlap_ns(a: tuple[int, int], b: tuple[int, int]) -> int:
    return min(a[1], b[1]) - max(a[0], b[0])


def match_events(truth_events: Sequence[dict[str, Any]], detected: Sequence[dict[str, Any]]
                 ) -> tuple[dict[int, dict[str, Any]], list[dict[str, Any]]]:
    """Truth id → matched detection (dicts of ``Event.to_dict``), and the unmatched detections."""
    candidates = []
    for t in truth_events:
        f_lo = t["frequency_min_hz"] * (1 - FREQUENCY_MATCH_RELATIVE)
        f_hi = t["frequency_max_hz"] * (1 + FREQUENCY_MATCH_RELATIVE)
        for k, d in enumerate(detected):
            overlap = _overlap_ns((t["start_ns"], t["end_ns"]), (d["start_ns"], d["end_ns"]))
            if overlap > 0 and f_lo <= d["data"]["frequency_hz"] <= f_hi:
                candidates.append((overlap, t["id"], k))
    matched: dict[int, dict[str, Any]] = {}
    used: set[int] = set()
    for _overlap, truth_id, k in sorted(candidates, reverse=True):
        if truth_id in matched or k in used:
            continue
        matched[truth_id] = detected[k]
        used.add(k)
    return matched, [d for k, d in enumerate(detected) if k not in used]


def reversal_values(series: NDArray) -> NDArray:
    """The values of ``rainflow.reversals(series)`` (first point, turning points, last point), by numpy.

    ``rainflow.extract_cycles`` of these gives the same ranges, means and counts as of the whole series (its
    own first step is this reduction, in pure Python: most of the cost on 25.6 kHz samples).
    """
    x = np.asarray(series, dtype=float)
    if x.size < 3:
        return x
    distinct = x[np.r_[True, x[1:] != x[:-1]]]  # a plateau is one point, as in rainflow.reversals
    if distinct.size < 2:
        return x[[0, -1]]
    d = np.diff(distinct)
    turning = distinct[1:-1][d[:-1] * d[1:] < 0]
    return np.concatenate(([x[0]], turning, [x[-1]]))


def static_braking_stress(drive: SimulatedDrive, a: int, b: int) -> NDArray:
    """The pulling spokes' static braking stress over samples a…b: stress/rad × 2 μ N0 r / k_H while braking.

    The simulator's twist is the dynamic one (squeal and road); the braking torque's quasi-static twist
    M_B / k_H comes on top of it for the spokes it pulls (a step over each application's plateau).
    """
    fs = drive.sample_rate_hz
    base = drive.truth["twin"]["base_parameters"]
    static = np.zeros(b - a)
    for application in drive.truth.get("applications", []):
        start, end = application.get("operating_point_start"), application.get("operating_point_end")
        if not start:
            continue
        mu = 0.5 * (start["mu"] + (end or start)["mu"])
        twist = 2.0 * mu * start["n0_n"] * base["r"] / base["k_h"]
        i0 = max(a, round(application["start_s"] * fs)) - a
        i1 = min(b, round(application["end_s"] * fs)) - a
        if i1 > i0:
            static[i0:i1] = drive.stress_per_rad_pa * twist
    return static


def brute_force_damage(drive: SimulatedDrive, windows_s: Iterable[tuple[float, float]]) -> float:
    """Miner damage of the true stress history by ``rainflow.extract_cycles`` on the raw samples of each window.

    The pulling spokes': the preload, the static braking stress (:func:`static_braking_stress`) and the twist's.
    """
    total = 0.0
    fs = drive.sample_rate_hz
    for start_s, end_s in windows_s:
        a, b = max(0, round(start_s * fs)), min(drive.twist_rad.size, round(end_s * fs))
        if b - a < 3:
            continue
        stress = (drive.stress_per_rad_pa * drive.twist_rad[a:b] + drive.mean_stress_pa
                  + static_braking_stress(drive, a, b))
        cycles = np.array([(r, m, c) for r, m, c, _i, _j in rainflow.extract_cycles(reversal_values(stress))])
        if cycles.size:
            total += drive.sn_curve.damage(cycles[:, 0] / 2.0, cycles[:, 1], cycles[:, 2])
    return total


def event_windows_s(truth: dict[str, Any]) -> list[tuple[float, float]]:
    """The truth's damage windows: start − 0.1 s … end + 0.1 s (split halfway between close events)."""
    events = sorted(truth["squeal_events"], key=lambda e: e["start_s"])
    windows = []
    for k, e in enumerate(events):
        lo, hi = e["start_s"] - EVENT_DAMAGE_MARGIN_S, e["end_s"] + EVENT_DAMAGE_MARGIN_S
        if k > 0:
            lo = max(lo, 0.5 * (events[k - 1]["end_s"] + e["start_s"]))
        if k + 1 < len(events):
            hi = min(hi, 0.5 * (e["end_s"] + events[k + 1]["start_s"]))
        windows.append((lo, hi))
    return windows


def score_drive(drive: SimulatedDrive, whole_drive_damage: bool = True) -> DriveScore:
    """Run the pipeline on ``drive`` and score it against its ground truth and true twist."""
    result = run_pipeline(drive.path)
    truth = drive.truth
    detected = [e.to_dict() for e in result.closed_squeal]
    matched, unmatched = match_events(truth["squeal_events"], detected)
    events = []
    for t in truth["squeal_events"]:
        events.append(EventScore(
            drive=drive.name, truth_id=t["id"], truth_start_s=t["start_s"], truth_start_ns=t["start_ns"],
            truth_frequency_hz=t["peak_frequency_hz"], truth_resonant=bool(t["resonant"]),
            truth_twist_rad=t["twist_amplitude_rad"], truth_predicted_twist_rad=t["predicted"]["twist_amplitude_rad"],
            detected=matched.get(t["id"])))
    hub_events = [e for e in result.events if e.kind == "hub_mode"]
    hub = float(hub_events[-1].data["frequency_hz"]) if hub_events else None
    damage_pipeline = sum(float(e.data.get("damage") or 0.0) for e in result.closed_squeal)
    windows = event_windows_s(truth)
    brute = brute_force_damage(drive, windows)
    brute_drive = brute_force_damage(drive, [(0.0, drive.duration_s)]) if whole_drive_damage else math.nan
    return DriveScore(drive, result, events, len(detected), unmatched, hub, truth["hub_mode"]["frequency_hz"],
                      damage_pipeline, brute, brute_drive, truth["damage"]["squeal_events"], result.wall_seconds)


# ---------------------------------------------------------------- summary
@dataclass
class Summary:
    """Accuracy over several drives."""

    drives: list[DriveScore] = field(default_factory=list)

    @property
    def squeal_drives(self) -> list[DriveScore]:
        return [d for d in self.drives if d.drive.scenario != "no_squeal"]

    @property
    def events(self) -> list[EventScore]:
        return [e for d in self.squeal_drives for e in d.events]

    @property
    def matched(self) -> list[EventScore]:
        return [e for e in self.events if e.matched]

    @property
    def recall(self) -> float:
        return len(self.matched) / len(self.events) if self.events else math.nan

    @property
    def precision(self) -> float:
        detections = sum(d.detections for d in self.squeal_drives)
        return len(self.matched) / detections if detections else math.nan

    @property
    def frequency_errors(self) -> list[float]:
        return [e.frequency_error_relative for e in self.matched]

    @property
    def onset_errors_s(self) -> list[float]:
        return [e.onset_error_s for e in self.matched]

    @property
    def resonance_agreement(self) -> float:
        flags = [e.resonance_right for e in self.matched]
        return sum(flags) / len(flags) if flags else math.nan

    @property
    def no_squeal_events(self) -> int:
        return sum(d.detections for d in self.drives if d.drive.scenario == "no_squeal")

    @property
    def hub_frequency_errors(self) -> list[float | None]:
        return [d.hub_frequency_error_relative for d in self.drives]

    def twist_errors(self, key: str) -> list[float]:
        return [x for x in (e.twist_error(key) for e in self.matched) if x is not None]

    @property
    def damage_errors(self) -> list[float]:
        return [x for x in (d.damage_error_relative for d in self.squeal_drives) if x is not None]

    def detector_figures(self) -> dict[str, float]:
        hub = [x for x in self.hub_frequency_errors if x is not None]
        return {
            "recall": self.recall,
            "precision": self.precision,
            "median_frequency_error_relative": statistics.median(self.frequency_errors) if self.matched else math.nan,
            "median_onset_error_s": statistics.median(self.onset_errors_s) if self.matched else math.nan,
            "resonance_agreement": self.resonance_agreement,
            "no_squeal_events": self.no_squeal_events,
            "hub_frequency_error_relative": max(hub) if len(hub) == len(self.drives) else math.inf,
        }

    def fatigue_figures(self) -> dict[str, float]:
        measured = self.twist_errors("twist_measured_rad")
        predicted = self.twist_errors("twist_predicted_rad")
        damage = self.damage_errors
        return {
            "twist_measured_error_relative": max(map(abs, measured), default=math.nan),
            "twist_predicted_error_relative": max(map(abs, predicted), default=math.nan),
            "damage_error_relative": max(map(abs, damage), default=math.nan),
        }

    def misses(self, figures: dict[str, float]) -> list[str]:
        """The figures that miss their aims."""
        out = []
        for key, value in figures.items():
            aim = AIMS[key]
            lower_is_better = key not in ("recall", "precision", "resonance_agreement")
            ok = value <= aim if lower_is_better else value >= aim
            if not ok or (isinstance(value, float) and math.isnan(value)):
                out.append(f"{key} = {value:.4g} (aim {'≤' if lower_is_better else '≥'} {aim:g})")
        return out

    # -- printing ------------------------------------------------------------
    def detector_report(self) -> str:
        lines = ["squeal detection on fresh simulated drives (scenario defaults: every disturbance on)"]
        lines.append(f"  {'drive':<28} {'s':>5} {'truth':>5} {'found':>5} {'false':>5} {'hub Hz':>8} "
                     f"{'truth':>8} {'err %':>6} {'wall s':>6}")
        for d in self.drives:
            hub = "-" if d.hub_frequency_hz is None else f"{d.hub_frequency_hz:8.1f}"
            err = d.hub_frequency_error_relative
            lines.append(f"  {d.drive.name:<28} {d.drive.duration_s:5.0f} {len(d.events):5d} "
                         f"{sum(e.matched for e in d.events):5d} {len(d.false_positives):5d} {hub:>8} "
                         f"{d.truth_hub_frequency_hz:8.1f} {'-' if err is None else f'{100 * err:6.3f}':>6} "
                         f"{d.wall_s:6.2f}")
        for d in self.drives:
            for fp in d.false_positives:
                lines.append(f"  false positive in {d.drive.name}: {(fp['start_ns'] - d.drive.start_time_ns) / 1e9:.3f}"
                             f"–{(fp['end_ns'] - d.drive.start_time_ns) / 1e9:.3f} s "
                             f"{fp['data']['frequency_hz']:.1f} Hz")
            for e in d.events:
                if not e.matched:
                    lines.append(f"  missed in {d.drive.name}: truth event {e.truth_id} at {e.truth_start_s:.3f} s "
                                 f"{e.truth_frequency_hz:.1f} Hz")
                elif not e.resonance_right:
                    lines.append(f"  resonance flag wrong in {d.drive.name}: truth event {e.truth_id} "
                                 f"{e.truth_frequency_hz:.1f} Hz, truth {e.truth_resonant}, detected "
                                 f"{e._value('resonant')} at {e._value('distance_half_power_bandwidths'):.2f} "
                                 f"half-power bandwidths from {e._value('hub_frequency_hz'):.1f} Hz")
                elif e.onset_error_s > AIMS["median_onset_error_s"]:
                    lines.append(f"  late onset in {d.drive.name}: truth event {e.truth_id} at "
                                 f"{e.truth_start_s:.3f} s, detected {e.onset_error_s * 1e3:+.0f} ms off")
        freq = sorted(self.frequency_errors)
        onset = sorted(self.onset_errors_s)
        figures = self.detector_figures()
        lines.append(f"  events: {len(self.events)} truth, {len(self.matched)} matched, "
                     f"{sum(d.detections for d in self.squeal_drives)} detected")
        lines.append(f"  recall {figures['recall']:.4f}   precision {figures['precision']:.4f}")
        if freq:
            lines.append(f"  frequency error: median {100 * statistics.median(freq):.4f} %, "
                         f"95th pct {100 * _quantile(freq, 0.95):.4f} %, max {100 * freq[-1]:.4f} %")
            lines.append(f"  onset error: median {1e3 * statistics.median(onset):.1f} ms, "
                         f"95th pct {1e3 * _quantile(onset, 0.95):.1f} ms, max {1e3 * onset[-1]:.1f} ms")
        lines.append(f"  resonance flag right for {100 * figures['resonance_agreement']:.2f} % of matched events "
                     f"({sum(e.truth_resonant for e in self.events)} resonant in the truth)")
        lines.append(f"  squeal events on no-squeal drives: {figures['no_squeal_events']}")
        lines.append(f"  hub–rim frequency error: max {100 * figures['hub_frequency_error_relative']:.3f} %")
        misses = self.misses(figures)
        lines.append("  aims met" if not misses else "  MISSED: " + "; ".join(misses))
        return "\n".join(lines)

    def fatigue_report(self, per_event: bool = True) -> str:
        lines = ["twist and fatigue on fresh simulated drives"]
        if per_event:
            lines.append(f"  {'drive':<28} {'ev':>3} {'f Hz':>7} {'res':>3} {'truth mrad':>10} {'meas':>8} "
                         f"{'err %':>6} {'pred':>8} {'err %':>6}")
            for e in self.matched:
                meas, pred = e._value("twist_measured_rad"), e._value("twist_predicted_rad")
                em, ep = e.twist_error("twist_measured_rad"), e.twist_error("twist_predicted_rad")
                lines.append(f"  {e.drive:<28} {e.truth_id:3d} {e.truth_frequency_hz:7.1f} "
                             f"{'yes' if e.truth_resonant else 'no':>3} {1e3 * e.truth_twist_rad:10.4f} "
                             f"{_fmt(meas, 1e3, '8.4f')} {_fmt(em, 100, '6.2f')} {_fmt(pred, 1e3, '8.4f')} "
                             f"{_fmt(ep, 100, '6.2f')}")
        lines.append(f"  {'drive':<28} {'pipeline':>10} {'brute force':>11} {'err %':>7} {'whole drive':>11} "
                     f"{'truth':>10}")
        for d in self.squeal_drives:
            lines.append(f"  {d.drive.name:<28} {d.damage_pipeline:10.4g} {d.damage_brute_force:11.4g} "
                         f"{_fmt(d.damage_error_relative, 100, '7.2f')} {d.damage_brute_force_drive:11.4g} "
                         f"{d.damage_truth:10.4g}")
        measured = self.twist_errors("twist_measured_rad")
        predicted = self.twist_errors("twist_predicted_rad")
        figures = self.fatigue_figures()
        if measured:
            lines.append(f"  measured twist: error median {100 * statistics.median(map(abs, measured)):.2f} %, "
                         f"max {100 * figures['twist_measured_error_relative']:.2f} % over {len(measured)} events")
        if predicted:
            lines.append(f"  predicted twist: error median {100 * statistics.median(map(abs, predicted)):.2f} %, "
                         f"max {100 * figures['twist_predicted_error_relative']:.2f} % over {len(predicted)} events")
        lines.append(f"  damage per drive vs brute-force rainflow: max error "
                     f"{100 * figures['damage_error_relative']:.2f} % over {len(self.damage_errors)} drives")
        misses = self.misses(figures)
        lines.append("  aims met" if not misses else "  MISSED: " + "; ".join(misses))
        return "\n".join(lines)


def _fmt(value: float | None, scale: float, spec: str) -> str:
    if value is None:
        return "-".rjust(int(spec.split(".")[0]))
    return format(value * scale, spec)


def _quantile(sorted_values: Sequence[float], q: float) -> float:
    return float(np.quantile(np.asarray(sorted_values), q))


# ------------------------------------------------------------------ plans
#: (scenario, seed, duration_s or None): the tests' set (short: ≈ 15 s of work on 2 cores).
TEST_DRIVES: tuple[tuple[str, int, float | None], ...] = (
    ("demo", 101, None),
    ("demo", 102, None),
    ("demo", 105, None),
    ("j2521", 103, 120.0),
    ("no_squeal", 104, None),
)

#: The benchmark's set: more seeds, the whole J2521 matrix.
BENCHMARK_DRIVES: tuple[tuple[str, int, float | None], ...] = (
    *((("demo", seed, None)) for seed in (201, 202, 203, 204, 205, 206)),
    ("j2521", 207, None),
    ("j2521", 208, 300.0),
    *((("no_squeal", seed, None)) for seed in (209, 210, 211)),
)


def score_drives(plan: Sequence[tuple[str, int, float | None]], directory: Path | None = None,
                 whole_drive_damage: bool = True, progress: Any = None) -> Summary:
    """Simulate and score every drive of ``plan`` (temporary files unless ``directory`` is given)."""
    summary = Summary()
    with tempfile.TemporaryDirectory(prefix="squealguard-accuracy-") as tmp:
        where = Path(directory or tmp)
        for scenario, seed, duration in plan:
            drive = simulate_drive(scenario, seed, where, duration)
            score = score_drive(drive, whole_drive_damage)
            summary.drives.append(score)
            drive.path.unlink(missing_ok=True)
            if progress is not None:
                progress(score)
    return summary


@functools.cache
def scored_test_drives() -> Summary:
    """The tests' drives, simulated and scored once per process (both accuracy test modules use them)."""
    return score_drives(TEST_DRIVES)


# ------------------------------------------------------- drive families (issue 15)
#: The aims of issue 15, per family.
FAMILY_AIMS: dict[str, dict[str, float]] = {
    "moan_groan": {"squeal_events": 0},
    "car": {"recall": 0.98, "precision": 0.98},
    "impacts": {"max_onset_error_s": 0.040, "twist_predicted_error_relative": 0.15,
                "twist_measured_error_relative": 0.10},
    "weak": {"recall": 0.98, "precision": 0.98, "twist_measured_error_relative": 0.10},
    "hub_mode": {"hub_frequency_error_relative": 0.005, "hub_damping_error_relative": 0.15,
                 "uncertainty_coverage": 0.90},
}
#: Reported uncertainty "covers" an error when |error| <= this many reported standard deviations (f and ζ).
COVERAGE_SIGMAS = 2.0


@dataclass(frozen=True)
class FamilyDrive:
    """One drive of a family: scenario preset, fresh seed, duration (None: the scenario's) and a variant."""

    scenario: str
    seed: int
    duration_s: float | None = None
    variant: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()

    def variant_dict(self) -> dict[str, dict[str, Any]]:
        return {table: dict(values) for table, values in self.variant}


def _variant(table: str, **values: Any) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    return ((table, tuple(values.items())),)


#: Benchmark families (seeds 301-399: never used by the tests or the shipped files).
FAMILIES: dict[str, tuple[FamilyDrive, ...]] = {
    "moan_groan": (
        FamilyDrive("moan_groan", 301),
        FamilyDrive("moan_groan", 302, variant=_variant("disturbances", moan_frequency_hz=260.0,
                                                        groan_frequency_hz=30.0)),
        FamilyDrive("moan_groan", 303, variant=_variant("disturbances", moan_frequency_hz=390.0,
                                                        groan_frequency_hz=95.0)),
        FamilyDrive("moan_groan", 304, variant=_variant("disturbances", moan_frequency_hz=290.0,
                                                        moan_accel_m_s2=15.0)),
    ),
    "car": (
        FamilyDrive("car_highfreq", 311),
        FamilyDrive("car_highfreq", 312),
        FamilyDrive("car_highfreq", 313, variant=_variant("squeal", limit_cycle_um=5.0)),
    ),
    "impacts": (
        FamilyDrive("squeal_impacts", 321),
        FamilyDrive("squeal_impacts", 322),
        FamilyDrive("squeal_impacts", 323, variant=_variant("disturbances", squeal_impacts_per_event=3)),
    ),
    "weak": (
        FamilyDrive("weak_squeal", 331),
        FamilyDrive("weak_squeal", 332),
        FamilyDrive("weak_squeal", 333),
    ),
    "hub_mode": (
        *(FamilyDrive("hub_base_excitation", seed) for seed in (341, 342, 343, 344, 345)),
        *(FamilyDrive("hub_base_excitation", seed, variant=_variant("disturbances", second_mode_frequency_ratio=0.92))
          for seed in (346, 347, 348)),
        *(FamilyDrive("hub_base_excitation", seed, variant=_variant("disturbances", second_mode_frequency_ratio=1.05,
                                                                    second_mode_damping_ratio=0.008))
          for seed in (349, 350)),
    ),
}


@dataclass
class HubModeScore:
    """A drive's hub–rim mode estimate against the truth (None: no estimate): what the monitor uses at the end of
    the drive, the last ``hub_mode`` event's combined estimate (``reference``, with its ``dof``), else that
    event's own stretch estimate. Covered: both errors within the reported 95 % interval, t(0.975, dof) × the
    standard error (``COVERAGE_SIGMAS`` × without a dof)."""

    drive: str
    truth_frequency_hz: float
    truth_damping_ratio: float
    second_mode_frequency_hz: float | None
    estimate: dict[str, Any] | None

    def _get(self, key: str) -> float | None:
        value = None if self.estimate is None else self.estimate.get(key)
        return None if value is None or not math.isfinite(float(value)) else float(value)

    @property
    def frequency_error_relative(self) -> float | None:
        f = self._get("frequency_hz")
        return None if f is None else (f - self.truth_frequency_hz) / self.truth_frequency_hz

    @property
    def damping_error_relative(self) -> float | None:
        zeta = self._get("damping_ratio")
        return None if zeta is None else (zeta - self.truth_damping_ratio) / self.truth_damping_ratio

    @property
    def covered(self) -> bool:
        f, zeta = self._get("frequency_hz"), self._get("damping_ratio")
        sf, sz = self._get("frequency_std_hz"), self._get("damping_ratio_std")
        if None in (f, zeta, sf, sz):
            return False
        dof = self._get("dof")
        sigmas = float(stats.t.ppf(0.975, dof)) if dof is not None and dof >= 1 else COVERAGE_SIGMAS
        return (abs(f - self.truth_frequency_hz) <= sigmas * sf  # type: ignore[operator]
                and abs(zeta - self.truth_damping_ratio) <= sigmas * sz)  # type: ignore[operator]


@dataclass
class FamilyResult:
    """Scores of one family's drives and its figures beside the aims."""

    name: str
    summary: Summary
    hub_modes: list[HubModeScore] = field(default_factory=list)

    def figures(self) -> dict[str, float]:
        s = self.summary
        detections = sum(d.detections for d in s.drives)
        if self.name == "moan_groan":
            return {"squeal_events": detections}
        if self.name in ("car", "weak"):
            out = {"recall": s.recall, "precision": len(s.matched) / detections if detections else math.nan}
            if self.name == "weak":
                out["twist_measured_error_relative"] = s.fatigue_figures()["twist_measured_error_relative"]
            return out
        if self.name == "impacts":
            onsets = s.onset_errors_s
            fatigue = s.fatigue_figures()
            missed = len(s.events) - len(s.matched)
            return {"max_onset_error_s": max(onsets) if onsets and not missed else math.inf,
                    "twist_predicted_error_relative": fatigue["twist_predicted_error_relative"],
                    "twist_measured_error_relative": fatigue["twist_measured_error_relative"]}
        f_err = [h.frequency_error_relative for h in self.hub_modes]
        z_err = [h.damping_error_relative for h in self.hub_modes]
        known = [h for h in self.hub_modes if h.estimate is not None]
        return {
            "hub_frequency_error_relative": (max(abs(x) for x in f_err) if None not in f_err and f_err else math.inf),
            "hub_damping_error_relative": (max(abs(x) for x in z_err) if None not in z_err and z_err else math.inf),
            "uncertainty_coverage": (sum(h.covered for h in self.hub_modes) / len(self.hub_modes)
                                     if self.hub_modes else math.nan),
            "drives_with_estimate": len(known),
        }

    def misses(self) -> list[str]:
        out = []
        for key, aim in FAMILY_AIMS[self.name].items():
            value = self.figures()[key]
            higher = key in ("recall", "precision", "uncertainty_coverage")
            ok = (value >= aim) if higher else (value <= aim)
            if not ok or (isinstance(value, float) and math.isnan(value)):
                out.append(f"{self.name}: {key} = {value:.4g} (aim {'≥' if higher else '≤'} {aim:g})")
        return out

    def report(self) -> str:
        lines = [f"family '{self.name}' ({len(self.summary.drives)} drives)"]
        for d in self.summary.drives:
            lines.append(f"  {d.drive.name:<60} {d.drive.duration_s:4.0f} s  truth {len(d.events):2d}  found "
                         f"{sum(e.matched for e in d.events):2d}  false {len(d.false_positives):2d}")
            for fp in d.false_positives[:6]:
                lines.append(f"    false: {(fp['start_ns'] - d.drive.start_time_ns) / 1e9:7.3f} s "
                             f"{fp['data']['frequency_hz']:8.1f} Hz")
            if len(d.false_positives) > 6:
                lines.append(f"    … {len(d.false_positives) - 6} more false")
            for e in d.events:
                if self.name in ("impacts", "weak") and e.matched:
                    em, ep = e.twist_error("twist_measured_rad"), e.twist_error("twist_predicted_rad")
                    lines.append(f"    event {e.truth_id}: onset {1e3 * e.onset_error_s:6.1f} ms, twist measured "
                                 f"{_fmt(em, 100, '+7.1f')} %, predicted {_fmt(ep, 100, '+7.1f')} %")
                elif not e.matched:
                    lines.append(f"    missed: event {e.truth_id} at {e.truth_start_s:.3f} s "
                                 f"{e.truth_frequency_hz:.1f} Hz")
        for h in self.hub_modes:
            if h.estimate is None:
                lines.append(f"  {h.drive:<60} no hub_mode estimate")
                continue
            nan = math.nan
            f, sf = h._get("frequency_hz") or nan, h._get("frequency_std_hz") or nan
            z, sz = h._get("damping_ratio") or nan, h._get("damping_ratio_std") or nan
            fe, ze = h.frequency_error_relative or nan, h.damping_error_relative or nan
            second = f"  second mode {h.second_mode_frequency_hz:.0f} Hz" if h.second_mode_frequency_hz else ""
            lines.append(f"  {h.drive:<60} f {f:8.2f} ± {sf:5.2f} Hz ({100 * fe:+6.2f} %)  ζ {z:.4f} ± {sz:.4f} "
                         f"({100 * ze:+6.1f} %)  covered {h.covered}{second}")
        figures = self.figures()
        aims = FAMILY_AIMS[self.name]
        lines.append(f"  {'figure':<32} {'value':>10}   aim")
        for key, value in figures.items():
            aim = aims.get(key)
            higher = key in ("recall", "precision", "uncertainty_coverage")
            shown = f"{value:10.4g}" if isinstance(value, float) else f"{value:10d}"
            verdict = "" if aim is None else (
                "  ok" if ((value >= aim) if higher else (value <= aim)) and not (
                    isinstance(value, float) and math.isnan(value)) else "  MISSED")
            lines.append(f"  {key:<32} {shown}   {'' if aim is None else ('≥ ' if higher else '≤ ') + f'{aim:g}'}"
                         f"{verdict}")
        return "\n".join(lines)


def _drive_estimate(data: dict[str, Any]) -> dict[str, Any]:
    """The hub–rim mode estimate the monitor holds after this event: the combined one when it is in use."""
    reference = data.get("reference")
    return dict(reference) if reference and reference.get("used") else dict(data)


def score_family(name: str, drives: Sequence[FamilyDrive] | None = None, progress: Any = None) -> FamilyResult:
    """Simulate and score one family (its own seeds and scenario rates)."""
    result = FamilyResult(name, Summary())
    with tempfile.TemporaryDirectory(prefix=f"squealguard-family-{name}-") as tmp:
        for item in drives if drives is not None else FAMILIES[name]:
            drive = simulate_drive(item.scenario, item.seed, Path(tmp), item.duration_s, sample_rate_hz=None,
                                   variant=item.variant_dict())
            score = score_drive(drive, whole_drive_damage=False)
            result.summary.drives.append(score)
            if name == "hub_mode":
                hub_events = [e for e in score.result.events if e.kind == "hub_mode"]
                second = drive.truth.get("second_mode")
                result.hub_modes.append(HubModeScore(
                    drive.name, drive.truth["hub_mode"]["frequency_hz"], drive.truth["hub_mode"]["damping_ratio"],
                    second["frequency_hz"] if second else None,
                    _drive_estimate(hub_events[-1].data) if hub_events else None))
            drive.path.unlink(missing_ok=True)
            if progress is not None:
                progress(score)
    return result
