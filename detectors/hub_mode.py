"""Identification of the hub–rim torsional mode from the hub accelerometer.

While the brake is quiet, road excitation (broadband, reaching the hub through the
rim) makes the lightly damped hub–rim mode ring. The estimate is made by SSI-cov
(``squealguard.detectors.oma``: covariance-driven stochastic subspace identification
of the quiet pieces, band-passed around the prior, with a stabilisation check; close
modes separated and reported in ``other_modes``; standard errors from a jackknife
over segments). A stretch whose estimate would be unsound gives none ("not identified",
``not_identified``): SSI-cov found no mode at the spectrum's peak, or ζ's standard error exceeds
``ssi_max_damping_std_relative`` (the stretch was too short or too noisy; its data are kept for the next
quiet stretch). Each event also carries ``reference``: the combined estimate of the recent stretches
(``combine_estimates``) that the resonance check uses from then on. Welch spectra of the quiet
stretches, averaged by the median over segments, locate the peak and are fitted with the acceleration response of a
single mode under broadband torque,

    S(f) = C f⁴ / ((f_n² − f²)² + (2 ζ f_n f)²) + B,

which is reported beside the estimate as a cross-check (``method = "fit"``: the fit
alone, as before). Every ``min_quiet_s`` of
quiet data gives one ``hub_mode`` event: one long quiet stretch (up to
``max_quiet_s`` averaged), or several short ones between brake applications
gathered within ``max_span_s`` (a brake matrix with 3 s pauses is never quiet
for 3 s at a time). Welch segments never straddle an interruption. A fall of
f_n below the baseline by more than ``drift_threshold_relative`` (and by more
than three combined standard errors) gives a ``hub_mode_drift`` event: the
wheel got softer.

Blocks holding NaN, infinite or absurdly large samples interrupt the quiet data (they never enter
an average) and the estimate gathered around them is marked ``degraded: ["nan"]``. A sample rate the
identification cannot work at (not finite, implausible, a Welch segment out of range, or, once it has
run, a search band above the new rate) is said once and the channel's blocks are skipped until the
rate is usable again (``skipped``, ``status``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from squealguard.detectors.base import (
    MAX_SAMPLE_MAGNITUDE,
    DetectorConfigError,
    SkipLog,
    sample_rate_problem,
    settings_problem,
)
from squealguard.detectors.base import require as _require
from squealguard.detectors.context import BrakeContext
from squealguard.detectors.events import Event
from squealguard.detectors.oma import ModeStatistics, SSIParameters, identify
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock

log = logging.getLogger(__name__)

#: Identification methods: covariance-driven stochastic subspace identification (cross-checked with the fit), or
#: the single-mode spectral fit alone (the method before issue 15; biased under base excitation and close modes).
METHODS = ("ssi-cov", "fit")

#: SSI-cov band-passes the quiet data to this band around the prior (× f), wider than the prior's tolerance.
SSI_FILTER_BAND = (0.6, 1.4)

#: Why an SSI-cov estimate is not reported when its damping is too uncertain (the data are kept for more).
UNCERTAIN = "stretch too short: ζ too uncertain"

#: Welch segment lengths the identification works with: 2^4 (the fit needs 8 bins) to 2^22 samples.
SEGMENT_EXPONENTS = (4, 22)


@dataclass(frozen=True)
class HubModeConfig:
    """Settings of the hub–rim mode identification.

    Attributes
    ----------
    search_band_hz
        Where the mode is searched (peak of the averaged spectrum in this band).
    expected_frequency_hz
        Prior from the twin; the search band is narrowed to ±``prior_tolerance_relative`` around it.
    segment_s
        Welch segment length (frequency resolution ≈ 1/segment_s).
    min_quiet_s, max_quiet_s
        Quiet time needed for one estimate, and the most averaged into one.
    max_span_s
        Short quiet stretches are averaged together while the first is at most this old;
        older quiet time that did not reach ``min_quiet_s`` is dropped.
    fit_half_width_relative
        Fit window around the peak, ± this fraction of its frequency.
    drift_threshold_relative
        Fall of f_n below the baseline that counts as drift.
    reference_estimates
        The resonance check uses the combined estimate of the last this many estimates since the
        start or the last drift (``combine_estimates``: medians, with standard errors from the
        estimates' own and, when they disagree, from their scatter; one 3–10 s estimate's damping
        scatters by ≈ 7 %, and the resonance threshold is in bandwidths 2 ζ f_n).
    baseline_estimates
        Number of first estimates whose median is the baseline.
    min_peak_prominence_db
        The mode's peak must stand this far above the median of the search band, and
        the estimate must land in the band with plausible damping and a small error;
        otherwise the stretch gives no estimate rather than a wrong one.
    method
        ``ssi-cov`` (SSI-cov, cross-checked with the fit) or ``fit`` (the fit alone).
    ssi_segment_s, ssi_groups
        SSI segment length (covariances per segment) and jackknife groups (10: with 6 the standard
        errors came out too small, the error over the standard error had an rms of 1.58 instead of ≈ 1.1).
    ssi_max_order, ssi_order_step, ssi_lag_periods
        Model orders 4 … max in steps; block rows spanning this many periods of the prior.
    ssi_max_damping_std_relative
        An SSI-cov estimate whose ζ standard error exceeds this fraction of ζ is not reported ("not
        identified": the quiet data were too short); the data are kept and the next quiet stretch adds to them
        (up to ``max_quiet_s``, within ``max_span_s``).
    cross_check_frequency_relative, cross_check_damping_relative
        The fit disagrees beyond these (and three combined standard errors).
    """

    search_band_hz: tuple[float, float] = (200.0, 8000.0)
    expected_frequency_hz: float | None = None
    prior_tolerance_relative: float = 0.3
    segment_s: float = 0.32
    min_quiet_s: float = 3.0
    max_quiet_s: float = 10.0
    max_span_s: float = 60.0
    fit_half_width_relative: float = 0.25
    drift_threshold_relative: float = 0.02
    reference_estimates: int = 5
    baseline_estimates: int = 2
    min_peak_prominence_db: float = 10.0
    method: str = "ssi-cov"
    ssi_segment_s: float = 0.25
    ssi_groups: int = 10
    ssi_max_order: int = 20
    ssi_order_step: int = 2
    ssi_lag_periods: float = 8.0
    ssi_max_damping_std_relative: float = 0.2
    cross_check_frequency_relative: float = 0.01
    cross_check_damping_relative: float = 0.3

    def __post_init__(self) -> None:
        """Refuse settings that cannot work at any sample rate (each message starts with the key)."""
        low, high = self.search_band_hz
        _require(0 < low < high, f"search_band_hz: must be [low, high] with 0 < low < high, "
                                 f"got {list(self.search_band_hz)}")
        expected = self.expected_frequency_hz
        _require(expected is None or expected >= 0,
                 f"expected_frequency_hz: must be >= 0 Hz (0: no prior), got {expected}")
        _require(0 <= self.prior_tolerance_relative < 1,
                 f"prior_tolerance_relative: must be in [0, 1), got {self.prior_tolerance_relative:g}")
        _require(0 < self.segment_s <= 60, f"segment_s: must be > 0 s and at most 60 s, got {self.segment_s:g}")
        _require(0 < self.min_quiet_s <= self.max_quiet_s,
                 f"min_quiet_s: must be > 0 s and at most max_quiet_s ({self.max_quiet_s:g} s), "
                 f"got {self.min_quiet_s:g} s")
        _require(self.max_span_s > 0, f"max_span_s: must be > 0 s, got {self.max_span_s:g}")
        _require(0 < self.fit_half_width_relative < 1,
                 f"fit_half_width_relative: must be in (0, 1), got {self.fit_half_width_relative:g}")
        _require(self.drift_threshold_relative >= 0,
                 f"drift_threshold_relative: must be >= 0, got {self.drift_threshold_relative:g}")
        _require(self.method in METHODS, f"method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        _require(0 < self.ssi_segment_s <= 60,
                 f"ssi_segment_s: must be > 0 s and at most 60 s, got {self.ssi_segment_s:g}")
        _require(2 <= self.ssi_groups <= 100, f"ssi_groups: must be in [2, 100], got {self.ssi_groups:g}")
        _require(4 <= self.ssi_max_order <= 200, f"ssi_max_order: must be in [4, 200], got {self.ssi_max_order:g}")
        _require(self.ssi_order_step in (2, 4, 6, 8),
                 f"ssi_order_step: must be 2, 4, 6 or 8, got {self.ssi_order_step}")
        _require(1 <= self.ssi_lag_periods <= 200,
                 f"ssi_lag_periods: must be in [1, 200], got {self.ssi_lag_periods:g}")
        _require(self.ssi_max_damping_std_relative > 0,
                 f"ssi_max_damping_std_relative: must be > 0, got {self.ssi_max_damping_std_relative:g}")
        for name in ("cross_check_frequency_relative", "cross_check_damping_relative"):
            _require(getattr(self, name) > 0, f"{name}: must be > 0, got {getattr(self, name):g}")
        for name in ("reference_estimates", "baseline_estimates"):
            value = getattr(self, name)
            _require(1 <= value <= 10_000, f"{name}: must be in [1, 10000], got {value:g}")

    def check(self, sample_rate_hz: float, channel: str = "") -> None:
        """Refuse a search band that lies above what the sample rate carries (the fit needs 0.45 × rate)."""
        usable_hz = 0.45 * sample_rate_hz
        if self.search_band_hz[0] >= usable_hz:
            where = f"{channel}: " if channel else ""
            raise DetectorConfigError(
                f"{where}sampled at {sample_rate_hz:g} Hz, the hub–rim mode can be identified below "
                f"{usable_hz:g} Hz only; the search band {self.search_band_hz[0]:g}–{self.search_band_hz[1]:g} Hz "
                f"lies above it (choose a lower band)")



@dataclass(frozen=True)
class HubModeEstimate:
    frequency_hz: float
    frequency_std_hz: float
    damping_ratio: float
    damping_ratio_std: float
    start_ns: int
    end_ns: int
    segments: int
    quiet_s: float = 0.0  # quiet time averaged (≤ end − start when gathered from several stretches)
    method: str = "fit"
    segment_estimates: int = 0  # jackknife replicates behind the standard errors (SSI-cov)
    segments_rejected: int = 0  # SSI segments left out (band energy an outlier: an impact)
    cross_check: dict | None = None
    other_modes: tuple[dict, ...] = ()


@dataclass(frozen=True)
class HubModeReference:
    """The combined estimate of several stretches (what the resonance check uses) and its uncertainty.

    ``*_std`` are standard errors; a 95 % interval is t(0.975, ``dof``) × the standard error.
    """

    frequency_hz: float
    frequency_std_hz: float
    damping_ratio: float
    damping_ratio_std: float
    estimates: int
    dof: int
    spread_inflated: bool  # the estimates scatter more than their own standard errors allow: errors from the spread

    def as_dict(self) -> dict[str, float | int | bool]:
        return {"frequency_hz": self.frequency_hz, "frequency_std_hz": self.frequency_std_hz,
                "damping_ratio": self.damping_ratio, "damping_ratio_std": self.damping_ratio_std,
                "estimates": self.estimates, "dof": self.dof, "spread_inflated": self.spread_inflated}


#: Standard error of the median over that of the mean, for normal scatter (√(π/2) for many; 1.16 for 3).
MEDIAN_EFFICIENCY = math.sqrt(math.pi / 2)


def _combined_error(values: np.ndarray, errors: np.ndarray) -> tuple[float, bool]:
    """Standard error of the median of ``values`` whose own standard errors are ``errors``, inflated by the
    Birge ratio √(χ² / (n − 1)) when the values scatter about their mean more than their errors allow."""
    n = values.size
    formal = float(np.sqrt(np.sum(errors ** 2))) / n * (MEDIAN_EFFICIENCY if n >= 3 else 1.0)
    if n < 2:
        return formal, False
    with np.errstate(divide="ignore", invalid="ignore"):
        chi2 = float(np.sum(((values - values.mean()) / errors) ** 2))
    ratio = math.sqrt(chi2 / (n - 1)) if math.isfinite(chi2) else math.inf
    return (formal * ratio, True) if ratio > 1 else (formal, False)


def combine_estimates(estimates: list[HubModeEstimate]) -> HubModeReference:
    """f and ζ: the medians of the estimates (robust to one wrong stretch); standard errors: each estimate's
    (from its own segment spread) combined for the median, and, if the estimates scatter more than those allow
    (χ² over n − 1 dof above 1), scaled up to the scatter (then ``dof`` = n − 1: the spread of n stretches is
    all that is known). With one estimate: its own."""
    f = np.array([e.frequency_hz for e in estimates])
    z = np.array([e.damping_ratio for e in estimates])
    f_std, f_inflated = _combined_error(f, np.array([e.frequency_std_hz for e in estimates]))
    z_std, z_inflated = _combined_error(z, np.array([e.damping_ratio_std for e in estimates]))
    own_dof = sum(max(1, e.segment_estimates - 1) for e in estimates)
    dof = len(estimates) - 1 if (f_inflated or z_inflated) else own_dof
    return HubModeReference(float(np.median(f)), f_std, float(np.median(z)), z_std, len(estimates), max(1, dof),
                            f_inflated or z_inflated)


def fit_single_mode(freqs: np.ndarray, psd: np.ndarray, peak_hz: float,
                    half_width_relative: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Fit the single-mode acceleration spectrum around ``peak_hz``.

    Returns (parameters [f_n, ζ, C, B], standard errors) or None if the fit fails.
    """
    band = (freqs >= peak_hz * (1 - half_width_relative)) & (freqs <= peak_hz * (1 + half_width_relative))
    f, s = freqs[band], psd[band]
    if f.size < 8 or not np.all(s > 0):
        return None
    background = float(np.percentile(s, 10))
    height = float(s.max())
    # half-power width of the peak as the damping start value
    above = f[s >= background + (height - background) / 2]
    zeta0 = float(np.clip((above.max() - above.min()) / (2 * peak_hz), 1e-3, 0.2)) if above.size > 1 else 0.01
    c0 = (height - background) * (2 * zeta0) ** 2 / peak_hz**0

    def model(p: np.ndarray) -> np.ndarray:
        fn, zeta, c, b = p
        return c * f**4 / fn**4 / ((1 - (f / fn) ** 2) ** 2 + (2 * zeta * f / fn) ** 2) + b

    def residual(p: np.ndarray) -> np.ndarray:
        return np.log(model(p)) - np.log(s)

    try:
        result = least_squares(residual, [peak_hz, zeta0, max(c0, 1e-30), max(background, 1e-30)],
                               bounds=([f.min(), 1e-4, 0, 0], [f.max(), 0.5, np.inf, np.inf]),
                               x_scale="jac", max_nfev=2000)
    except (ValueError, FloatingPointError):
        return None
    if not result.success:
        return None
    dof = max(1, f.size - 4)
    sigma2 = float(np.sum(result.fun**2) / dof)
    try:
        covariance = np.linalg.pinv(result.jac.T @ result.jac) * sigma2
    except np.linalg.LinAlgError:
        return None
    return result.x, np.sqrt(np.maximum(np.diag(covariance), 0.0))


class HubModeIdentifier:
    """Streaming identification of the hub–rim mode on one hub accelerometer channel.

    The brake context and the wheel's composer decide what is quiet: while it has
    paused the identification (``pause``, e.g. while a squeal is open) nothing enters
    the average, as while the brake is applied; only quiet segments do.
    """

    def __init__(self, channel: str, config: HubModeConfig | None = None,
                 context: BrakeContext | None = None, wheel: str | None = None) -> None:
        self.channel = channel
        self.config = config or HubModeConfig()
        self.context = context
        self.wheel = wheel or channel.partition("/")[0]
        self._paused_by: str | None = None
        self.estimates: list[HubModeEstimate] = []
        self._rate: float | None = None
        self._buffer = np.empty(0)
        self._buffer_t0_ns = 0
        self._psd_parts: list[np.ndarray] = []  # one periodogram per Welch segment
        self._pieces: list[list[np.ndarray]] = [[]]  # the quiet samples, in contiguous pieces (for SSI-cov)
        self._quiet_start_ns: int | None = None
        self._quiet_end_ns = 0
        self._baseline: float | None = None
        self._baseline_std = 0.0
        self._drift_reported = False
        self._reference_from = 0
        self._degraded: set[str] = set()  # of the quiet data being gathered
        self._started = False  # the identification has run at a usable rate
        self._ssi_note = ""
        self._refusal: str | None = None  # why the last identification gave no estimate
        self._kept_segments = 0  # Welch segments of kept data already tried (not tried again until more come)
        self.not_identified: list[dict[str, object]] = []  # quiet data that gave no estimate, and why
        self.nan_blocks = 0
        self.skipped = SkipLog("hub-mode identification")

    @property
    def status(self) -> dict[str, object]:
        """What the identification did: estimates, blocks with bad samples, skipped spans of blocks."""
        return {"channel": self.channel, "estimates": len(self.estimates), "nan_blocks": self.nan_blocks,
                "not_identified": len(self.not_identified), "skipped": self.skipped.to_json()}

    def _rate_problem(self, rate: float) -> str | None:
        """Why the identification cannot run at ``rate`` (None: it can; a search band above the first
        rate of the channel is a settings error, raised)."""
        problem = sample_rate_problem(rate)
        if problem is not None:
            return problem
        exponent = round(math.log2(self.config.segment_s * rate))
        low, high = SEGMENT_EXPONENTS
        if not low <= exponent <= high:
            return (f"a Welch segment of 2^{exponent} samples at {rate:g} Hz (segment_s {self.config.segment_s:g} s) "
                    f"is outside 2^{low}–2^{high}")
        return settings_problem(self.config, rate, self.channel, started=self._started)

    def feed(self, item: SampleBlock | Gap) -> list[Event]:
        if item.channel != self.channel:
            return []
        if isinstance(item, Gap):
            return self._interrupt()
        if self._rate != item.sample_rate_hz:
            problem = self._rate_problem(item.sample_rate_hz)
            if problem is not None:  # say so (once), identify what was gathered, skip until the rate is usable
                events = [] if self.skipped.skipping else self._end_quiet()
                self.skipped.skip(item, problem)
                return events
            events = self._end_quiet()
            self._setup(item.sample_rate_hz)
        else:
            events = []
        self.skipped.resume()
        quiet = self._is_quiet(item)
        if not quiet:
            return events + self._interrupt()
        samples = np.asarray(item.samples, dtype=float)
        if not (np.all(np.isfinite(samples)) and np.max(np.abs(samples), initial=0.0) <= MAX_SAMPLE_MAGNITUDE):
            self.nan_blocks += 1
            events += self._interrupt()
            if self._psd_parts:  # the quiet time gathered so far goes on after the bad block: its estimate is marked
                self._degraded.add("nan")
            return events
        if not self._buffer.size:
            self._buffer_t0_ns = item.t0_ns
        elif abs(item.t0_ns - (self._buffer_t0_ns + round(self._buffer.size * NS_PER_S / self._rate))) > \
                NS_PER_S / self._rate:
            events += self._interrupt()
            self._buffer_t0_ns = item.t0_ns
        if self._quiet_start_ns is not None and \
                item.t0_ns - self._quiet_start_ns > self.config.max_span_s * NS_PER_S:
            self._discard()  # short quiet stretches too far apart: start afresh
        if self._quiet_start_ns is None:
            self._quiet_start_ns = item.t0_ns
        self._buffer = np.concatenate([self._buffer, samples])
        self._pieces[-1].append(samples)
        n = self._n
        while self._buffer.size >= n:
            segment = self._buffer[:n]
            segment = segment - segment.mean()
            spectrum = np.fft.rfft(segment * self._window)
            power = (spectrum.real**2 + spectrum.imag**2) * self._psd_scale
            self._psd_parts.append(power)
            self._buffer = self._buffer[n // 2:]  # 50 % overlap
            self._buffer_t0_ns += round(n // 2 * NS_PER_S / self._rate)
        self._quiet_end_ns = item.end_ns
        if self._quiet_s >= self.config.max_quiet_s:
            events += self._end_quiet()
        return events

    def flush(self) -> list[Event]:
        return self._end_quiet()

    def _setup(self, rate: float) -> None:
        self._rate = rate
        self._started = True
        self._n = 1 << round(math.log2(self.config.segment_s * rate))
        self._window = np.hanning(self._n + 1)[:-1]
        self._psd_scale = 2.0 / (rate * float(np.sum(self._window**2)))
        self._freqs = np.fft.rfftfreq(self._n, 1.0 / rate)

    def pause(self, reason: str) -> None:
        """Treat the data as not quiet until ``resume`` (``reason``: what sounds, e.g. ``squeal``)."""
        self._paused_by = reason

    def resume(self) -> None:
        """Quiet again as far as the caller knows (the brake context still decides)."""
        self._paused_by = None

    @property
    def paused(self) -> str | None:
        """Why the identification is paused, or None."""
        return self._paused_by

    def _is_quiet(self, block: SampleBlock) -> bool:
        if self._paused_by is not None:
            return False
        if self.context is None:
            return True
        braking = self.context.is_braking(block.t0_ns, block.end_ns)
        return not braking

    @property
    def _quiet_s(self) -> float:
        return self._segments * self._n / 2 / self._rate if self._rate else 0.0

    @property
    def _segments(self) -> int:
        return len(self._psd_parts)

    def _interrupt(self) -> list[Event]:
        """Quiet data stopped (brake, squeal, gap, NaN): identify if enough was gathered, else keep it (also
        when the estimate was too uncertain: the next quiet stretch adds to it)."""
        if self._quiet_s >= self.config.min_quiet_s and self._segments > self._kept_segments:
            events = self._end_quiet(keep_if_uncertain=True)
            if self._psd_parts:  # kept
                self._break_piece()
            return events
        self._break_piece()
        return []

    def _break_piece(self) -> None:
        self._buffer = np.empty(0)  # Welch segments (and SSI segments) never straddle the interruption
        if self._pieces[-1]:
            self._pieces.append([])

    def _discard(self) -> None:
        self._psd_parts = []
        self._kept_segments = 0
        self._pieces = [[]]
        self._buffer = np.empty(0)
        self._quiet_start_ns = None
        self._degraded = set()

    def _end_quiet(self, keep_if_uncertain: bool = False) -> list[Event]:
        events: list[Event] = []
        if self._kept_segments and self._segments <= self._kept_segments:
            self._discard()  # kept after a refusal and nothing came since: the same data would be refused again
            return events
        if self._psd_parts and self._quiet_s >= self.config.min_quiet_s:
            # median over segments (its bias, ln 2 for χ²₂ periodograms, is the same at every frequency)
            self._refusal = None
            estimate = self._identify(np.median(np.asarray(self._psd_parts), axis=0))
            if estimate is not None:
                events += self._report(estimate)
            elif self._refusal is not None:
                keep = (keep_if_uncertain and self._refusal.startswith(UNCERTAIN)
                        and self._quiet_s < self.config.max_quiet_s)
                self.not_identified.append({"start_ns": int(self._quiet_start_ns or 0),
                                            "end_ns": int(self._quiet_end_ns), "quiet_s": self._quiet_s,
                                            "reason": self._refusal, "kept": keep})
                log.info("%s: hub–rim mode not identified: %s%s", self.channel, self._refusal,
                         " (kept for the next quiet stretch)" if keep else "")
                if keep:
                    self._kept_segments = self._segments
                    return events
        self._discard()
        return events

    def _identify(self, psd: np.ndarray) -> HubModeEstimate | None:
        low, high = self.config.search_band_hz
        if self.config.expected_frequency_hz:
            f0 = self.config.expected_frequency_hz
            tol = self.config.prior_tolerance_relative
            low, high = max(low, f0 * (1 - tol)), min(high, f0 * (1 + tol))
        high = min(high, 0.45 * self._rate)
        band = (self._freqs >= low) & (self._freqs <= high)
        if band.sum() < 8:
            return None
        index = np.flatnonzero(band)[np.argmax(psd[band])]
        peak_hz = float(self._freqs[index])
        prominence_db = 10 * np.log10(psd[index] / np.median(psd[band]))
        if prominence_db < self.config.min_peak_prominence_db or index in (np.flatnonzero(band)[[0, -1]]):
            log.info("%s: no hub-mode peak in %.0f–%.0f Hz (highest %.1f dB over the band's median at %.0f Hz)",
                     self.channel, low, high, prominence_db, peak_hz)
            return None
        fit = fit_single_mode(self._freqs, psd, peak_hz, self.config.fit_half_width_relative)
        fitted = None
        if fit is not None:
            (fn, zeta, _c, _b), (fn_std, zeta_std, _, _) = fit
            plausible = (low <= fn <= high
                         and abs(fn - peak_hz) <= 3 * (self._freqs[1] - self._freqs[0]) + 2 * zeta * fn
                         and 5e-4 < zeta < 0.1 and fn_std < 0.02 * fn)
            if plausible:
                fitted = (float(fn), float(fn_std), float(zeta), float(zeta_std))
            else:
                log.info("%s: hub-mode fit rejected (f_n %.1f Hz ± %.1f, ζ %.4f; peak at %.1f Hz)", self.channel, fn,
                         fn_std, zeta, peak_hz)
        else:
            log.info("%s: hub-mode fit failed", self.channel)
        common = (int(self._quiet_start_ns or 0), int(self._quiet_end_ns), self._segments, self._quiet_s)
        if self.config.method == "fit":
            return None if fitted is None else HubModeEstimate(*fitted, *common, method="fit")
        return self._identify_ssi(peak_hz, low, high, fitted, common)

    def _identify_ssi(self, peak_hz: float, low: float, high: float,
                      fitted: tuple[float, float, float, float] | None,
                      common: tuple[int, int, int, float]) -> HubModeEstimate | None:
        """SSI-cov on the quiet pieces; the hub–rim mode is the one nearest the current reference frequency
        (else the twin's prior, else the spectrum's peak); the others in the band are reported."""
        config = self.config
        reference = self.reference
        target = reference[0] if reference is not None else (config.expected_frequency_hz or peak_hz)
        centre = config.expected_frequency_hz or peak_hz
        filter_band = (SSI_FILTER_BAND[0] * centre, min(SSI_FILTER_BAND[1] * centre, 0.48 * self._rate))
        if filter_band[0] >= 0.8 * filter_band[1]:
            log.info("%s: no room for SSI-cov around %.0f Hz at %g Hz", self.channel, centre, self._rate)
            return None
        params = SSIParameters(orders=tuple(range(4, config.ssi_max_order + 1, config.ssi_order_step)),
                               lag_periods=config.ssi_lag_periods)
        pieces = [np.concatenate(piece) for piece in self._pieces if piece]
        try:
            result = identify(pieces, self._rate, filter_band, centre, config.ssi_segment_s, config.ssi_groups, params)
        except (ValueError, np.linalg.LinAlgError) as exc:
            log.info("%s: SSI-cov failed: %s", self.channel, exc)
            return None
        modes = [m for m in result.modes if low <= m.frequency_hz <= high and 5e-4 < m.damping_ratio < 0.1
                 and math.isfinite(m.frequency_std_hz) and math.isfinite(m.damping_ratio_std)
                 and m.frequency_std_hz < 0.02 * m.frequency_hz]
        if not modes:
            self._refusal = f"SSI-cov found no stable mode in {low:.0f}–{high:.0f} Hz ({result.segments} segments)"
            return None
        hub = min(modes, key=lambda m: abs(m.frequency_hz - target))
        others = tuple(m.as_dict() for m in modes if m is not hub)
        bin_hz = float(self._freqs[1] - self._freqs[0])
        if not any(abs(m.frequency_hz - peak_hz) <= 3 * bin_hz + 2 * m.damping_ratio * m.frequency_hz
                   for m in result.modes):
            # the highest peak of the spectrum is a mode SSI-cov missed: the estimate may be the other mode
            self._refusal = (f"SSI-cov found no mode at the spectrum's peak ({peak_hz:.0f} Hz; nearest to the prior: "
                             f"{hub.frequency_hz:.0f} Hz)")
            return None
        if hub.damping_ratio_std > config.ssi_max_damping_std_relative * hub.damping_ratio:
            self._refusal = (f"{UNCERTAIN} (ζ {100 * hub.damping_ratio:.2f} ± {100 * hub.damping_ratio_std:.2f} % "
                             f"from {self._quiet_s:.1f} s of quiet data)")
            return None
        self._ssi_note = (f"SSI-cov on {result.segments} segments of {config.ssi_segment_s:g} s "
                          f"({result.rejected} left out), decimated to {result.sample_rate_hz:g} Hz, "
                          f"{result.block_rows} block rows, orders 4–{config.ssi_max_order} "
                          f"step {config.ssi_order_step}, "
                          f"jackknife over {result.groups} groups")
        return HubModeEstimate(hub.frequency_hz, hub.frequency_std_hz, hub.damping_ratio, hub.damping_ratio_std,
                               *common, method="ssi-cov", segment_estimates=hub.segments,
                               segments_rejected=result.rejected,
                               cross_check=self._cross_check(hub, fitted), other_modes=others)

    def _cross_check(self, hub: ModeStatistics, fitted: tuple[float, float, float, float] | None) -> dict:
        """The single-mode fit beside the SSI-cov estimate; ``agrees`` False when they differ by more than the
        tolerances and three combined standard errors (a second mode in the fit's window, base excitation)."""
        if fitted is None:
            return {"method": "single-mode fit", "agrees": None, "reason": "the fit failed or was implausible"}
        f, f_std, zeta, zeta_std = fitted
        df = abs(f - hub.frequency_hz)
        dz = abs(zeta - hub.damping_ratio)
        agrees = (df <= max(self.config.cross_check_frequency_relative * hub.frequency_hz,
                            3 * math.hypot(f_std, hub.frequency_std_hz))
                  and dz <= max(self.config.cross_check_damping_relative * hub.damping_ratio,
                                3 * math.hypot(zeta_std, hub.damping_ratio_std)))
        return {"method": "single-mode fit", "frequency_hz": f, "frequency_std_hz": f_std, "damping_ratio": zeta,
                "damping_ratio_std": zeta_std, "frequency_difference_percent": 100 * (f - hub.frequency_hz) /
                hub.frequency_hz, "damping_difference_percent": 100 * (zeta - hub.damping_ratio) / hub.damping_ratio,
                "agrees": bool(agrees)}

    def _report(self, estimate: HubModeEstimate) -> list[Event]:
        self.estimates.append(estimate)
        data = {
            "index": len(self.estimates) - 1,
            "frequency_hz": estimate.frequency_hz,
            "frequency_std_hz": estimate.frequency_std_hz,
            "damping_ratio": estimate.damping_ratio,
            "damping_ratio_std": estimate.damping_ratio_std,
            "segments": estimate.segments,
            "quiet_s": estimate.quiet_s,
            "span_s": (estimate.end_ns - estimate.start_ns) / NS_PER_S,
            "method": estimate.method,
        }
        if estimate.method == "ssi-cov":
            note = f"hub-mode identification: {self._ssi_note}"
            check = estimate.cross_check or {}
            data.update(segment_estimates=estimate.segment_estimates, segments_rejected=estimate.segments_rejected,
                        cross_check=check, other_modes=list(estimate.other_modes))
            if check.get("agrees") is False:
                note += (f"; the single-mode fit DISAGREES ({check['frequency_hz']:.1f} Hz, "
                         f"ζ {100 * check['damping_ratio']:.2f} %)")
        else:
            note = f"hub-mode identification: Welch {self._n} at {self._rate:g} Hz, single-mode fit"
        events: list[Event] = []
        if len(self.estimates) == self.config.baseline_estimates:
            freqs = np.array([e.frequency_hz for e in self.estimates])
            self._baseline = float(np.median(freqs))
            self._baseline_std = float(np.median([e.frequency_std_hz for e in self.estimates]))
        elif self._baseline is not None and not self._drift_reported:
            fall = self._baseline - estimate.frequency_hz
            combined = math.hypot(self._baseline_std, estimate.frequency_std_hz)
            if fall > self.config.drift_threshold_relative * self._baseline and fall > 3 * combined:
                self._drift_reported = True
                self._reference_from = len(self.estimates) - 1  # the wheel changed: older estimates no longer apply
                events.append(Event("hub_mode_drift", self.wheel, estimate.start_ns, estimate.end_ns,
                                    self.channel, {
                                        "index": 0,
                                        "baseline_frequency_hz": self._baseline,
                                        "frequency_hz": estimate.frequency_hz,
                                        "drop_percent": 100 * fall / self._baseline,
                                        "significance_sigma": fall / combined if combined > 0 else math.inf,
                                    }, (), ("hub-mode drift: fall below baseline",)))
        # what the resonance check uses from now on (this estimate combined with the recent ones)
        combined = self.combined
        data["reference"] = {**combined.as_dict(), "used": self._usable(combined)}
        return [Event("hub_mode", self.wheel, estimate.start_ns, estimate.end_ns, self.channel, data,
                      tuple(sorted(self._degraded)), (note,)), *events]

    @property
    def reference(self) -> tuple[float, float, int] | None:
        """(f_n, ζ, estimates used) of the combined estimate (``combined``) that the resonance check uses; None
        before the first estimate and while the combined ζ is too uncertain (its standard error above
        ``ssi_max_damping_std_relative`` of ζ: the estimates disagree), so the check falls back to the twin's mode
        or says ``resonant: null``, never "not resonant" on a doubtful ζ."""
        combined = self.combined
        if combined is None or not self._usable(combined):
            return None
        return combined.frequency_hz, combined.damping_ratio, combined.estimates

    def _usable(self, combined: HubModeReference) -> bool:
        return combined.damping_ratio_std <= self.config.ssi_max_damping_std_relative * combined.damping_ratio

    @property
    def combined(self) -> HubModeReference | None:
        """The estimate the resonance check uses, with its uncertainty (``combine_estimates`` of the last
        ``reference_estimates`` since the start or the drift); None before the first estimate."""
        recent = self.estimates[self._reference_from:][-max(1, self.config.reference_estimates):]
        return combine_estimates(recent) if recent else None

    @property
    def latest(self) -> HubModeEstimate | None:
        return self.estimates[-1] if self.estimates else None
