"""The calibrated virtual sensor: the transfer from a brake-side accelerometer to the hub–rim twist.

From a drive with both sensors the transfer H(f) = Q_H(f) / A_c(f) (twist in rad per m/s² of the caliper
sensor's acceleration) is estimated with the H1 estimator, H1 = S_xy / S_xx over Welch segments (Hann
window, 50 % overlap), x the caliper acceleration and y the hub twist −A_hub/(r_a ω²). Its confidence comes
from the coherence γ² = |S_xy|² / (S_xx S_yy): the normalised random error of |H1| over n_d averages is
ε = √(1 − γ²) / (|γ| √(2 n_d)) (Bendat & Piersol, *Random Data*, 4th ed., eq. 9.90), and the phase's
standard deviation is the same number in radians. Only segments where the caliper carries squeal are
averaged, per frequency (caliper power at that frequency at least ``SEGMENT_POWER_RATIO`` × its median
over all segments; or, given the drive's squeal events, inside each event's band where the caliper is within
``TONE_DB`` of its strongest bin): the noise between squeals, impacts and other coherent transients, and
squeal at other frequencies, would only dilute the coherence or calibrate another path. Bins below
``MIN_COHERENCE`` are left out.

Applying it: a caliper signal's spectrum times H (interpolated in magnitude and unwrapped phase between
calibrated bins, zero where the calibration has nothing) is the predicted twist. Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.fft import next_fast_len
from squealguard.twin.parameters import ParameterError

#: Welch segment length (s): 5 Hz resolution, finer than the hub–rim mode's half-power bandwidth (≈ 34 Hz).
SEGMENT_S = 0.2
#: A segment is averaged when the caliper's band power is at least this × the median segment's (squeal on).
SEGMENT_POWER_RATIO = 10.0
#: Within a squeal event's band, a bin is averaged when the caliper's power there is within this many dB of the
#: segment's strongest bin in that band (the squeal tone and its window's main lobe).
TONE_DB = 20.0
#: Bins with a lower coherence are not calibrated.
MIN_COHERENCE = 0.5
#: Fewest averaged segments for a calibration.
MIN_SEGMENTS = 8
#: A gap between calibrated bins wider than this many bins is not bridged by interpolation.
MAX_GAP_BINS = 2


class CalibrationError(ParameterError):
    """The drive cannot calibrate the virtual sensor (too little squeal, no coherence, mismatched data)."""


@dataclass(frozen=True)
class TransferCalibration:
    """H(f): hub twist per caliper acceleration at calibrated frequencies, with its random error.

    Attributes
    ----------
    frequencies_hz
        Calibrated bin centres (ascending).
    gain_rad_per_m_s2
        Complex H at each bin (rad of twist per m/s² of the caliper sensor's acceleration).
    coherence
        γ² of each bin.
    relative_error
        ε of each bin: one standard deviation of |H| relative to |H| (and of its phase in rad).
    segments
        Averaged Welch segments n_d of each bin.
    resolution_hz
        Bin spacing.
    """

    frequencies_hz: NDArray
    gain_rad_per_m_s2: NDArray
    coherence: NDArray
    relative_error: NDArray
    segments: NDArray
    resolution_hz: float
    settings: dict[str, float] = field(default_factory=dict)

    @property
    def band_hz(self) -> tuple[float, float]:
        return float(self.frequencies_hz[0]), float(self.frequencies_hz[-1])

    def at(self, frequencies_hz: NDArray) -> tuple[NDArray, NDArray]:
        """(H, ε) at ``frequencies_hz``: interpolated in |H| and unwrapped phase; NaN where not calibrated."""
        f = np.asarray(frequencies_hz, dtype=float)
        known = self.frequencies_hz
        gain = np.full(f.shape, np.nan + 0j)
        error = np.full(f.shape, np.nan)
        if known.size == 0:
            return gain, error
        magnitude = np.abs(self.gain_rad_per_m_s2)
        phase = np.unwrap(np.angle(self.gain_rad_per_m_s2))
        half = 0.5 * self.resolution_hz
        inside = (f >= known[0] - half) & (f <= known[-1] + half)
        if known.size > 1:
            index = np.clip(np.searchsorted(known, f), 1, known.size - 1)
            gap = known[index] - known[index - 1]
            bridged = (gap <= (MAX_GAP_BINS + 0.5) * self.resolution_hz) | (np.abs(f - known[index]) <= half) \
                | (np.abs(f - known[index - 1]) <= half)
            inside &= bridged
        fi = f[inside]
        gain[inside] = np.interp(fi, known, magnitude) * np.exp(1j * np.interp(fi, known, phase))
        error[inside] = np.interp(fi, known, self.relative_error)
        return gain, error

    def as_dict(self) -> dict[str, Any]:
        return {"frequencies_hz": self.frequencies_hz.tolist(),
                "gain_real_rad_per_m_s2": self.gain_rad_per_m_s2.real.tolist(),
                "gain_imag_rad_per_m_s2": self.gain_rad_per_m_s2.imag.tolist(),
                "coherence": self.coherence.tolist(), "relative_error": self.relative_error.tolist(),
                "segments": self.segments.tolist(), "resolution_hz": self.resolution_hz,
                "settings": dict(self.settings)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TransferCalibration:
        """From :meth:`as_dict`; a missing key, a length mismatch or a non-finite value is a CalibrationError."""
        try:
            f = np.asarray(values["frequencies_hz"], dtype=float)
            gain = np.asarray(values["gain_real_rad_per_m_s2"], dtype=float) + 1j * np.asarray(
                values["gain_imag_rad_per_m_s2"], dtype=float)
            coherence = np.asarray(values["coherence"], dtype=float)
            error = np.asarray(values["relative_error"], dtype=float)
            segments = np.asarray(values["segments"], dtype=int)
            resolution = float(values["resolution_hz"])
        except KeyError as exc:
            raise CalibrationError(f"missing key {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"not a list of numbers: {exc}") from None
        arrays = (f, gain, coherence, error)
        if f.ndim != 1 or f.size == 0 or any(a.shape != f.shape for a in (*arrays, segments)):
            raise CalibrationError("frequencies_hz, gain, coherence and relative_error must be lists of one length "
                                   "(at least one bin)")
        if not all(np.all(np.isfinite(a)) for a in arrays) or not (math.isfinite(resolution) and resolution > 0):
            raise CalibrationError("non-finite numbers or a resolution_hz that is not > 0")
        if np.any(np.diff(f) <= 0):
            raise CalibrationError("frequencies_hz must ascend")
        return cls(f, gain, coherence, error, segments, resolution, dict(values.get("settings") or {}))


def _segments(x: NDArray, y: NDArray, size: int) -> tuple[NDArray, NDArray]:
    step = size // 2
    count = (x.size - size) // step + 1
    if count <= 0:
        return np.empty((0, size)), np.empty((0, size))
    index = np.arange(size)[None, :] + step * np.arange(count)[:, None]
    return x[index], y[index]


def estimate_transfer(pairs: Sequence[tuple[NDArray, NDArray] | tuple[NDArray, NDArray, tuple[float, float]]],
                      sample_rate_hz: float, hub_radius_m: float, band_hz: tuple[float, float],
                      segment_s: float = SEGMENT_S, power_ratio: float = SEGMENT_POWER_RATIO,
                      min_coherence: float = MIN_COHERENCE, tone_db: float = TONE_DB) -> TransferCalibration:
    """H1 transfer from the caliper acceleration to the hub twist, from aligned (caliper, hub) sample pairs.

    Parameters
    ----------
    pairs
        Simultaneous pieces (caliper acceleration m/s², hub tangential acceleration m/s²) of equal length
        at ``sample_rate_hz`` (non-finite samples: leave the piece out), optionally with the squeal's band
        (low, high Hz) in the piece (a squeal event's): then a segment counts at a frequency inside that band
        where the caliper is within ``tone_db`` of its strongest bin there (the tone), nowhere else. Pieces
        without a band count where the caliper's power is ``power_ratio`` × its median over those pieces.
    hub_radius_m
        Radius r_a of the hub tangential accelerometer (twist = −A/(r_a ω²)).
    band_hz
        Frequencies to calibrate (the squeal band).

    Raises
    ------
    CalibrationError
        With too few squeal segments or no bin of sufficient coherence.
    """
    size = max(16, round(segment_s * sample_rate_hz))
    low, high = band_hz
    if not 0 < low < high < sample_rate_hz / 2:
        raise CalibrationError(f"band {low:g}–{high:g} Hz must lie inside (0, {sample_rate_hz / 2:g}) Hz")
    window = np.hanning(size)
    freqs = np.fft.rfftfreq(size, 1.0 / sample_rate_hz)
    in_band = (freqs >= low) & (freqs <= high)
    spectra_x, spectra_y, bands = [], [], []
    for pair in pairs:
        x, y = pair[0], pair[1]
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.shape != y.shape:
            raise CalibrationError(f"caliper and hub pieces differ in length ({x.size} and {y.size} samples)")
        sx, sy = _segments(x, y, size)
        if not sx.shape[0]:
            continue
        spectra_x.append(np.fft.rfft((sx - sx.mean(axis=1, keepdims=True)) * window, axis=1))
        spectra_y.append(np.fft.rfft((sy - sy.mean(axis=1, keepdims=True)) * window, axis=1))
        bands.append([pair[2] if len(pair) > 2 else None] * sx.shape[0])  # type: ignore[misc]
    if not spectra_x:
        raise CalibrationError(f"no piece with both accelerometers is {size / sample_rate_hz:g} s long")
    fx, fy = np.concatenate(spectra_x)[:, in_band], np.concatenate(spectra_y)[:, in_band]
    f = freqs[in_band]
    # per frequency, the segments whose caliper carries squeal there
    power = np.abs(fx) ** 2
    segment_bands = [b for piece in bands for b in piece]
    free = np.array([b is None for b in segment_bands])
    selected = np.zeros(power.shape, dtype=bool)
    if np.any(free):  # no event band: power ≥ ratio × that bin's median
        selected[free] = power[free] >= power_ratio * np.median(power[free], axis=0, keepdims=True)
    for k in np.flatnonzero(~free):
        lo, hi = segment_bands[k]
        inside = (f >= lo) & (f <= hi)
        if np.any(inside):
            peak = float(power[k, inside].max())
            selected[k] = inside & (power[k] >= peak * 10 ** (-tone_db / 10)) & (peak > 0)
    counts = np.count_nonzero(selected, axis=0)
    if int(counts.max(initial=0)) < MIN_SEGMENTS:
        raise CalibrationError(f"at most {int(counts.max(initial=0))} segments of {size / sample_rate_hz:g} s carry "
                               f"squeal at one frequency on the caliper (band {low:g}–{high:g} Hz, power ≥ "
                               f"{power_ratio:g}× the median segment's); need {MIN_SEGMENTS}: calibrate on a drive "
                               "with more squeal")
    weight = selected.astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_xx = np.sum(weight * power, axis=0) / counts
        s_yy = np.sum(weight * np.abs(fy) ** 2, axis=0) / counts
        s_xy = np.sum(weight * np.conj(fx) * fy, axis=0) / counts
        h_accel = s_xy / s_xx
        coherence = np.abs(s_xy) ** 2 / (s_xx * s_yy)
    coherence = np.nan_to_num(coherence, nan=0.0)
    usable = (counts >= MIN_SEGMENTS) & (coherence >= min_coherence) & np.isfinite(h_accel) & (s_xx > 0)
    if not np.any(usable):
        raise CalibrationError(f"no frequency in {low:g}–{high:g} Hz has a coherence of at least {min_coherence:g} "
                               f"between caliper and hub over {MIN_SEGMENTS} squeal segments (best "
                               f"{float(coherence[counts >= MIN_SEGMENTS].max(initial=0.0)):.2f})")
    omega = 2 * np.pi * f[usable]
    gain = -h_accel[usable] / (hub_radius_m * omega**2)
    gamma2 = np.clip(coherence[usable], 1e-12, 1.0)
    error = np.sqrt(1.0 - gamma2) / (np.sqrt(gamma2) * np.sqrt(2.0 * counts[usable]))
    return TransferCalibration(f[usable], gain, coherence[usable], error, counts[usable],
                               float(sample_rate_hz / size),
                               {"segment_s": size / sample_rate_hz, "segment_power_ratio": power_ratio,
                                "tone_db": tone_db, "min_coherence": min_coherence, "band_low_hz": low,
                                "band_high_hz": high})


@dataclass(frozen=True)
class AppliedTransfer:
    """A caliper piece through the calibration."""

    hub_acceleration_m_s2: NDArray  # the virtual hub tangential acceleration r_a q̈_H (real)
    coverage: float  # share of the caliper's band energy on calibrated frequencies
    relative_error: float  # ε of |H| weighted by the predicted twist's energy (NaN: nothing calibrated)


def apply_transfer(calibration: TransferCalibration, caliper: NDArray, sample_rate_hz: float,
                   band_hz: tuple[float, float], hub_radius_m: float) -> AppliedTransfer:
    """The virtual hub acceleration r_a q̈_H of a caliper piece: IFFT(−r_a ω² H(f) A_c(f)) on ``band_hz``.

    Returned as a hub acceleration so that the measured-twist path (band filter, envelope, rainflow) treats it
    exactly like a hub accelerometer's.
    """
    x = np.asarray(caliper, dtype=float)
    size = x.size
    n = next_fast_len(size)
    spectrum = np.fft.rfft(x - x.mean(), n)
    f = np.fft.rfftfreq(n, 1.0 / sample_rate_hz)
    in_band = (f >= band_hz[0]) & (f <= band_hz[1])
    gain, error = calibration.at(f)
    known = in_band & np.isfinite(gain)
    energy = np.abs(spectrum) ** 2
    total = float(np.sum(energy[in_band]))
    coverage = float(np.sum(energy[known])) / total if total > 0 else 0.0
    transfer = np.zeros(f.size, dtype=complex)
    transfer[known] = -hub_radius_m * (2 * np.pi * f[known]) ** 2 * gain[known]
    out = np.fft.irfft(spectrum * transfer, n)[:size]
    weight = energy[known] * np.abs(gain[known]) ** 2
    relative = float(np.sum(weight * error[known]) / np.sum(weight)) if np.sum(weight) > 0 else math.nan
    return AppliedTransfer(out, coverage, relative)


@dataclass(frozen=True)
class TransferComparison:
    """Another estimate of the transfer (a drive with both sensors) against a calibration, on their common bins.

    Attributes
    ----------
    gain_ratio
        |H_observed| / |H_calibration|: the geometric mean of the bins' ratios, weighted by the inverse of their
        combined variance (1: the calibration holds).
    phase_difference_rad
        The weighted circular mean of arg(H_observed / H_calibration).
    relative_uncertainty
        One standard error of the ratio: the bins' combined random error √(ε_cal² + ε_obs²), its weighted
        root-mean-square (not divided by the number of bins: neighbouring bins share their segments).
    frequencies_hz
        The common bins.
    """

    gain_ratio: float
    phase_difference_rad: float
    relative_uncertainty: float
    frequencies_hz: NDArray

    def allowed(self, factor: float, systematic_relative: float = 0.0) -> float:
        """The largest |ratio − 1| consistent with one transfer: ``factor`` × the random standard error and a
        systematic one added in quadrature."""
        return factor * math.hypot(self.relative_uncertainty, systematic_relative)

    def beyond(self, factor: float, systematic_relative: float = 0.0) -> bool:
        """True when the ratio lies further from 1 than :meth:`allowed` (the calibration no longer holds)."""
        return abs(self.gain_ratio - 1.0) > self.allowed(factor, systematic_relative)


def compare_transfers(calibration: TransferCalibration, observed: TransferCalibration) -> TransferComparison:
    """``observed`` (estimated on other data) against ``calibration`` at the observed bins the calibration covers.

    Raises
    ------
    CalibrationError
        When no observed bin lies on the calibration's frequencies.
    """
    gain, error = calibration.at(observed.frequencies_hz)
    common = np.isfinite(gain) & (np.abs(gain) > 0)
    if not np.any(common):
        low, high = calibration.band_hz
        raise CalibrationError(f"no bin of {observed.band_hz[0]:.0f}–{observed.band_hz[1]:.0f} Hz lies in the "
                               f"calibrated band {low:.0f}–{high:.0f} Hz")
    ratio = observed.gain_rad_per_m_s2[common] / gain[common]
    variance = error[common] ** 2 + observed.relative_error[common] ** 2
    weight = 1.0 / np.maximum(variance, 1e-12)
    magnitude = float(np.exp(np.sum(weight * np.log(np.abs(ratio))) / np.sum(weight)))
    phase = float(np.angle(np.sum(weight * ratio / np.abs(ratio))))
    uncertainty = float(np.sqrt(np.sum(weight * variance) / np.sum(weight)))
    return TransferComparison(magnitude, phase, uncertainty, observed.frequencies_hz[common])
