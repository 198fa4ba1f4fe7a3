"""The calibrated virtual sensor of a wheel: learn it from a drive with both accelerometers, store it, apply it.

A calibration file (JSON, schema ``squealguard.virtual_sensor_calibration``; docs/sensors.md) holds the
wheel's caliper-to-hub-twist transfer H(f) with its coherence and random error
(``squealguard.twin.calibration``), the caliper sensor model it was learnt with and the recording it came
from. The wheel description names it (``[wheel.<name>.sensors.caliper] calibration = "FILE"``, relative to
the configuration file); ``squealguard wheel calibrate`` writes it.

On a drive without a hub channel the twin stage turns each caliper piece into a virtual hub acceleration
through H (``virtual_hub_pieces``) and runs it through the measured-twist path, so the predicted twist,
stress and damage are computed as a hub accelerometer's would be, with the calibration's uncertainty
(``TWIST_CONFIDENCE_FACTOR`` × ε) carried into a twist and damage interval.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from squealguard import __version__
from squealguard.errors import InputError, UsageError
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock
from squealguard.twin.calibration import (
    CalibrationError,
    TransferCalibration,
    apply_transfer,
    compare_transfers,
    estimate_transfer,
)
from squealguard.twin.parameters import BrakeParameters, ParameterError
from squealguard.twin.sensors import SensorModel, sensor_from_mapping

CALIBRATION_SCHEMA = "squealguard.virtual_sensor_calibration"
CALIBRATION_SCHEMA_VERSION = 1
#: ``twist_source`` of an event: where its twist (and so its stress and damage) came from.
TWIST_SOURCE_MEASURED = "hub accelerometer"
TWIST_SOURCE_CALIBRATED = "calibrated virtual sensor"
TWIST_SOURCE_TWIN = "twin only (uncalibrated)"
#: Event data key: a drive with both sensors against the wheel's calibration (``transfer_drift``).
VIRTUAL_SENSOR_DRIFT = "virtual_sensor_drift"
#: The calibration's systematic error beside its random one (one standard error, relative), for the drift check:
#: on same-wheel drives the transfer an event shows lies 0.97–1.06 × the calibration's (10 events, random error
#: 1.4–3.3 %), and the calibrated twist within 3.6 % of the truth (``benchmarks/virtual_sensor.py``).
DRIFT_SYSTEMATIC_RELATIVE = 0.03
#: The twist and damage interval: ± this many standard errors of the calibrated gain (≈ 95 %).
TWIST_CONFIDENCE_FACTOR = 2.0
#: A squeal event's band for the calibration: its frequency range widened by this on both sides.
SQUEAL_BAND_MARGIN_HZ = 20.0
#: A prediction needs at least this share of the caliper's band energy on calibrated frequencies.
MIN_COVERAGE = 0.8


@dataclass(frozen=True)
class VirtualSensorCalibration:
    """A wheel's calibrated virtual sensor (what a calibration file holds)."""

    wheel: str
    wheel_id: str
    caliper_sensor: SensorModel
    hub_accel_radius_m: float
    transfer: TransferCalibration
    recording: str
    path: str = ""
    #: the wheel id this calibration of another wheel is used for (its description's ``calibration_wheel_id``)
    accepted_for: str | None = None

    def describe(self) -> dict[str, Any]:
        """A short JSON-ready summary (for the wheel description and events)."""
        low, high = self.transfer.band_hz
        return {"file": self.path, "recording": self.recording, "wheel_id": self.wheel_id,
                "accepted_for_wheel_id": self.accepted_for, "band_hz": [low, high],
                "bins": int(self.transfer.frequencies_hz.size),
                "median_relative_error": float(np.median(self.transfer.relative_error)),
                "caliper_sensor": self.caliper_sensor.as_dict()}

    def to_json(self) -> dict[str, Any]:
        return {"schema": CALIBRATION_SCHEMA, "schema_version": CALIBRATION_SCHEMA_VERSION,
                "written_by": f"squealguard {__version__}", "wheel": self.wheel, "wheel_id": self.wheel_id,
                "recording": self.recording, "caliper_sensor": self.caliper_sensor.as_dict(),
                "hub_accel_radius_m": self.hub_accel_radius_m,
                "quantity": "hub–rim twist (rad) per caliper sensor acceleration (m/s²)",
                "estimator": "H1 = S_xy/S_xx over Welch segments with squeal; relative_error = "
                             "sqrt(1-coherence)/(sqrt(coherence) sqrt(2 n_d))",
                "transfer": self.transfer.as_dict()}


def write_calibration(calibration: VirtualSensorCalibration, path: str | Path) -> None:
    """Write ``calibration`` as JSON to ``path`` (an unwritable path is one UsageError)."""
    try:
        Path(path).write_text(json.dumps(calibration.to_json(), indent=1) + "\n", encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot write the calibration: {exc.strerror or exc}") from None


def load_calibration(path: str | Path, where: str = "") -> VirtualSensorCalibration:
    """Read a calibration file; a missing, unreadable or malformed file is one InputError naming it."""
    name = f"{where}: " if where else ""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{name}calibration file {path}: cannot be read: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{name}calibration file {path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("schema") != CALIBRATION_SCHEMA:
        raise InputError(f"{name}calibration file {path}: not a virtual-sensor calibration (schema "
                         f"{CALIBRATION_SCHEMA!r} expected)")
    if data.get("schema_version") != CALIBRATION_SCHEMA_VERSION:
        raise InputError(f"{name}calibration file {path}: schema_version {data.get('schema_version')!r}; this "
                         f"squealguard reads {CALIBRATION_SCHEMA_VERSION}")
    try:
        sensor = sensor_from_mapping(dict(data["caliper_sensor"]))
        radius = float(data["hub_accel_radius_m"])
        transfer = TransferCalibration.from_dict(dict(data["transfer"]))
        return VirtualSensorCalibration(str(data["wheel"]), str(data["wheel_id"]), sensor, radius, transfer,
                                        str(data.get("recording", "")), str(path))
    except KeyError as exc:
        raise InputError(f"{name}calibration file {path}: missing key {exc.args[0]!r}") from None
    except (ParameterError, TypeError, ValueError) as exc:
        raise InputError(f"{name}calibration file {path}: {exc}") from None


# -- learning -------------------------------------------------------------------------------------------------
def _runs(items: Iterable[SampleBlock | Gap], channel: str) -> list[tuple[int, float, np.ndarray]]:
    """Contiguous runs (t0_ns, rate, samples) of one channel; gaps, rate changes, jumps and suspect blocks split."""
    runs: list[tuple[int, float, list[np.ndarray], int]] = []
    broken = True
    for item in items:
        if item.channel != channel:
            continue
        if isinstance(item, Gap) or item.degraded:
            broken = True
            continue
        last = runs[-1] if runs else None
        expected = None if last is None else last[0] + round(last[3] * NS_PER_S / last[1])
        if broken or last is None or last[1] != item.sample_rate_hz \
                or abs(item.t0_ns - expected) > 0.5 * NS_PER_S / item.sample_rate_hz:
            runs.append((item.t0_ns, item.sample_rate_hz, [], 0))
            broken = False
        t0, rate, chunks, count = runs[-1]
        chunks.append(np.asarray(item.samples, dtype=float))
        runs[-1] = (t0, rate, chunks, count + item.n_samples)
    return [(t0, rate, np.concatenate(chunks)) for t0, rate, chunks, _ in runs]


def aligned_pairs(items: list[SampleBlock | Gap], wheel: str,
                  ) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], float]:
    """Simultaneous (t0_ns, caliper, hub) pieces of ``wheel`` at one rate, and that rate (0: none)."""
    return _overlaps(_runs(items, f"{wheel}/caliper_accel"), _runs(items, f"{wheel}/hub_accel"))


def _overlaps(calipers: list[tuple[int, float, np.ndarray]], hubs: list[tuple[int, float, np.ndarray]],
              ) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], float]:
    """The overlapping stretches (t0_ns, caliper, hub) of two channels' pieces (t0_ns, rate, samples) at one rate,
    finite and longer than 16 samples, and that rate (0: none)."""
    pairs: list[tuple[int, np.ndarray, np.ndarray]] = []
    rate_used = 0.0
    for c0, c_rate, c in calipers:
        for h0, h_rate, h in hubs:
            if c_rate != h_rate or (rate_used and c_rate != rate_used):
                continue
            start = max(c0, h0)
            end = min(c0 + round(c.size * NS_PER_S / c_rate), h0 + round(h.size * NS_PER_S / h_rate))
            if end <= start:
                continue
            i = round((start - c0) * c_rate / NS_PER_S)
            j = round((start - h0) * h_rate / NS_PER_S)
            n = min(round((end - start) * c_rate / NS_PER_S), c.size - i, h.size - j)
            x, y = c[i:i + n], h[j:j + n]
            if n > 16 and np.all(np.isfinite(x)) and np.all(np.isfinite(y)):
                pairs.append((start, x, y))
                rate_used = c_rate
    return pairs, rate_used


def calibrate(items: list[SampleBlock | Gap], wheel: str, wheel_id: str, sensor: SensorModel,
              hub_accel_radius_m: float, band_hz: tuple[float, float], recording: str,
              squeals: list[tuple[int, int, float, float]] | None = None) -> VirtualSensorCalibration:
    """Learn a wheel's virtual sensor from a drive's items (both accelerometers needed).

    ``squeals`` are the drive's squeal events (start_ns, end_ns, lowest and highest frequency Hz): only their
    time and band are used (impacts and road-driven ringing are coherent between the two sensors too, but
    through another path). None: every stretch, selected by caliper power alone.

    Raises
    ------
    InputError
        Without simultaneous hub and caliper samples, or when the drive cannot calibrate (too little squeal,
        no coherence), naming the recording.
    """
    pairs, rate = aligned_pairs(items, wheel)
    if not pairs:
        raise InputError(f"{recording}: wheel {wheel!r} has no simultaneous {wheel}/caliper_accel and "
                         f"{wheel}/hub_accel samples at one rate: a calibration needs a drive with both")
    high = min(band_hz[1], 0.45 * rate)
    pieces: list = [(x, y) for _, x, y in pairs]
    if squeals is not None:
        pieces = []
        for start_ns, end_ns, f_lo, f_hi in squeals:
            for t0, x, y in pairs:
                i0 = max(0, round((start_ns - t0) * rate / NS_PER_S))
                i1 = min(x.size, round((end_ns - t0) * rate / NS_PER_S))
                if i1 - i0 > 16:
                    pieces.append((x[i0:i1], y[i0:i1], (f_lo - SQUEAL_BAND_MARGIN_HZ, f_hi + SQUEAL_BAND_MARGIN_HZ)))
        if not pieces:
            raise InputError(f"{recording}: wheel {wheel!r}: no squeal event with both accelerometers: a "
                             "calibration needs a drive that squeals")
    try:
        transfer = estimate_transfer(pieces, rate, hub_accel_radius_m, (band_hz[0], high))
    except CalibrationError as exc:
        raise InputError(f"{recording}: wheel {wheel!r}: cannot calibrate the virtual sensor: {exc}") from None
    return VirtualSensorCalibration(wheel, wheel_id, sensor, hub_accel_radius_m, transfer, recording)


# -- applying -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VirtualHub:
    """Caliper pieces turned into virtual hub acceleration pieces, with what the calibration could cover."""

    pieces: list[tuple[int, float, np.ndarray]]
    coverage: float  # share of the caliper's band energy on calibrated frequencies (energy-weighted)
    relative_error: float  # ε of the predicted twist (one standard error, relative)
    problem: str | None = None  # why no prediction (None: there is one)

    def scaled(self, factor: float) -> list[tuple[int, float, np.ndarray]]:
        return [(t0, rate, samples * factor) for t0, rate, samples in self.pieces]


def virtual_hub_pieces(calibration: VirtualSensorCalibration, pieces: list[tuple[int, float, np.ndarray]],
                       band_hz: tuple[float, float]) -> VirtualHub:
    """The caliper pieces through the calibration as virtual hub tangential acceleration (r_a q̈_H)."""
    out: list[tuple[int, float, np.ndarray]] = []
    energy, covered, weighted = 0.0, 0.0, 0.0
    for t0_ns, rate, samples in pieces:
        if band_hz[1] >= rate / 2 or not np.all(np.isfinite(samples)):
            continue
        applied = apply_transfer(calibration.transfer, samples, rate, band_hz, calibration.hub_accel_radius_m)
        weight = float(np.dot(samples - samples.mean(), samples - samples.mean()))
        energy += weight
        covered += weight * applied.coverage
        if math.isfinite(applied.relative_error):
            weighted += weight * applied.coverage * applied.relative_error
        out.append((t0_ns, rate, applied.hub_acceleration_m_s2))
    if not out or energy <= 0:
        return VirtualHub([], 0.0, math.nan, "no usable caliper samples for the calibrated virtual sensor")
    coverage = covered / energy
    low, high = calibration.transfer.band_hz
    if coverage < MIN_COVERAGE:
        return VirtualHub([], coverage, math.nan,
                          f"the squeal lies outside the calibrated band {low:.0f}–{high:.0f} Hz "
                          f"({coverage:.0%} of its energy calibrated)")
    return VirtualHub(out, coverage, weighted / covered if covered > 0 else math.nan)


# -- drift: a drive with both sensors against the calibration -------------------------------------------------
def _simultaneous(caliper: list[tuple[int, float, np.ndarray]], hub: list[tuple[int, float, np.ndarray]],
                  ) -> tuple[list[tuple[np.ndarray, np.ndarray]], float]:
    """The overlapping stretches (caliper, hub) of two channels' pieces at one rate, and that rate (0: none)."""
    pairs, rate = _overlaps(caliper, hub)
    return [(x, y) for _, x, y in pairs], rate


def transfer_drift(calibration: VirtualSensorCalibration, caliper: list[tuple[int, float, np.ndarray]],
                   hub: list[tuple[int, float, np.ndarray]], hub_accel_radius_m: float,
                   band_hz: tuple[float, float]) -> dict[str, Any]:
    """A squeal event with both sensors: its caliper-to-hub transfer (the calibration's estimator, on the event's
    pieces and band) against the calibration's, and whether they differ beyond ``TWIST_CONFIDENCE_FACTOR`` ×
    their combined random error (``drift``: the calibration no longer holds; None with ``reason``: unknown)."""
    out: dict[str, Any] = {"calibration": calibration.path, "drift": None, "reason": None, "gain_ratio": None,
                           "phase_difference_deg": None, "relative_uncertainty": None, "allowed_relative": None,
                           "band_hz": None, "bins": 0}
    pairs, rate = _simultaneous(caliper, hub)
    if not pairs:
        out["reason"] = "no simultaneous caliper and hub samples"
        return out
    try:
        observed = estimate_transfer([(x, y, band_hz) for x, y in pairs], rate, hub_accel_radius_m,
                                     (max(band_hz[0], 1.0), min(band_hz[1], 0.45 * rate)))
        comparison = compare_transfers(calibration.transfer, observed)
    except CalibrationError as exc:
        out["reason"] = f"this event cannot estimate the transfer: {exc}"
        return out
    out.update(drift=comparison.beyond(TWIST_CONFIDENCE_FACTOR, DRIFT_SYSTEMATIC_RELATIVE),
               gain_ratio=comparison.gain_ratio, phase_difference_deg=math.degrees(comparison.phase_difference_rad),
               relative_uncertainty=comparison.relative_uncertainty,
               allowed_relative=comparison.allowed(TWIST_CONFIDENCE_FACTOR, DRIFT_SYSTEMATIC_RELATIVE),
               band_hz=[float(comparison.frequencies_hz[0]), float(comparison.frequencies_hz[-1])],
               bins=int(comparison.frequencies_hz.size))
    return out


def drift_text(drift: dict[str, Any]) -> str:
    """One event's drift check in words (for its notes and the log)."""
    if drift.get("drift") is None:
        return f"calibrated virtual sensor not checked against the hub: {drift.get('reason')}"
    low, high = drift["band_hz"]
    text = (f"the hub accelerometer shows {drift['gain_ratio']:.3g}× the calibration's caliper-to-hub transfer at "
            f"{low:.0f}–{high:.0f} Hz (±{drift['allowed_relative']:.1%} allowed: {TWIST_CONFIDENCE_FACTOR:g} "
            "standard errors, random and systematic)")
    if drift["drift"]:
        return (f"CALIBRATION DRIFT: {text}: the calibration {drift['calibration']} no longer holds for this wheel "
                "(spoke tension or k_H changed, or another friction): calibrate it again")
    return f"calibration holds: {text}"


def check_wheel(calibration: VirtualSensorCalibration, wheel_id: str, accepted_wheel_id: str | None,
                where: str) -> VirtualSensorCalibration:
    """A calibration learnt on another wheel (another ``wheel_id``) is a UsageError naming the file and both ids,
    unless the wheel description accepts it by that id (``accepted_wheel_id``: its ``calibration_wheel_id``).

    Returns the calibration, with ``accepted_for`` set to ``wheel_id`` when it is another wheel's.
    """
    if accepted_wheel_id is not None and accepted_wheel_id != calibration.wheel_id:
        raise UsageError(f"{where}: calibration_wheel_id = {accepted_wheel_id!r}, but the calibration "
                         f"{calibration.path} was learnt on wheel {calibration.wheel_id!r}")
    if calibration.wheel_id == wheel_id:
        return calibration
    if accepted_wheel_id is None:
        raise UsageError(f"{where}: the calibration {calibration.path} was learnt on wheel {calibration.wheel_id!r}, "
                         f"not on this wheel {wheel_id!r}: calibrate this wheel (squealguard wheel calibrate), or "
                         f"accept it for this one with calibration_wheel_id = {calibration.wheel_id!r}")
    return replace(calibration, accepted_for=wheel_id)


def check_sensor(calibration: VirtualSensorCalibration, sensor: SensorModel, params: BrakeParameters,
                 where: str) -> None:
    """A calibration learnt with another caliper sensor than the wheel's is a UsageError."""
    if not calibration.caliper_sensor.same_as(sensor, params):
        learnt = calibration.caliper_sensor.describe(params)
        raise UsageError(f"{where}: the calibration {calibration.path} was learnt with the caliper sensor {learnt}, "
                         f"but the wheel's is {sensor.describe(params)}; calibrate again for this sensor")
