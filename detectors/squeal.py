"""Streaming squeal detection: short-time spectra, tonal prominence, tracking.

Each frame's power spectrum is searched for peaks that stand out of the local
spectral background (a prominence ratio in the spirit of ECMA-418-1: the power
of the peak's three bins over the mean power of the neighbouring bins on both
sides, excluding a guard band). Peaks are refined between bins (Gaussian
interpolation on the log power), harmonics of a stronger simultaneous peak
are dropped (clipping makes them), and peaks are linked into tracks by
frequency. A track becomes a squeal event once it lasted ``min_duration_s``
longer than one analysis window (so that an impact ringing down within a
window is not a squeal) while the brake was applied; it ends after ``hold_frames`` frames without a
peak above the off-threshold (hysteresis). An ended event stays open for
``merge_gap_s``: a squeal that drops into the noise and comes back at the same
frequency within the same brake application (intermittent squeal under
wire-brush noise) continues the event instead of starting a new one.

Frames are anchored to the sample index since the start of a continuous
segment, so the result is the same whether the samples arrive as one block or
many. Contiguity is the absence of a ``Gap`` (as the sources guarantee): a gap
(or NaN samples, or a change of sample rate) ends open events and restarts the
analysis after it; it is never bridged. A short run of NaN, infinite or absurdly large samples (up to
half a window: a glitch) does not: the frames that contain it are skipped (the tracks hold their
state through them) and the events they touch are marked ``degraded: ["nan"]``.

A sample rate the detector cannot work at (not finite, implausible, an analysis window that would
not fit, or, once the detector has run, a band above the new Nyquist frequency) is said once (a
warning) and the channel's blocks are skipped until the rate is usable again; the skipped spans are
in ``skipped`` (and ``status``) for the pipeline to report.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np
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
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock

__all__ = ["SQUEAL_PRESETS", "DetectorConfigError", "SquealConfig", "SquealDetector", "configure"]

log = logging.getLogger(__name__)

#: The longest analysis window (samples) the detector will allocate: 4 Mi samples (32 MiB).
MAX_FFT_LENGTH = 1 << 22
#: Reductions without ndarray.max's and ndarray.sum's Python wrappers (a block's check costs two of them).
_MAXIMUM, _MINIMUM, _ADD = np.maximum.reduce, np.minimum.reduce, np.add.reduce
_log, _log10 = math.log, math.log10
#: A block whose sum of squares is at most this holds no sample beyond MAX_SAMPLE_MAGNITUDE, nor NaN, nor infinity
#: (a millionth below it: the sum's rounding cannot let a sample beyond it through). numpy.vdot, not numpy.dot:
#: the sum of absurd samples' squares overflows, and numpy.dot warns of that (numpy 2).
_DOT, _MAX_SQUARED = np.vdot, (MAX_SAMPLE_MAGNITUDE * (1 - 1e-6)) ** 2


@dataclass(frozen=True)
class SquealConfig:
    """Settings of the squeal detector (defaults: ≈ 12.5 Hz bins, 80 ms windows, 20 ms hop).

    Attributes
    ----------
    band_hz
        Frequency band searched for squeal (SAE J2521: 1–16 kHz).
    window_s
        Nominal window length; the FFT length is the power of two nearest to
        ``window_s * sample_rate_hz`` (4096 at 51.2 kHz, 2048 at 25.6 kHz).
    overlap
        Fraction of window overlap (0.75: hop of a quarter window).
    prominence_on_db, prominence_off_db
        Prominence that starts a track, and that keeps it going (hysteresis).
    min_level_db
        Minimum tone level in dB re 1 unit RMS (1 m/s² for accelerometers): a guard against
        physically negligible tones only (−15 dB: 0.18 m/s²). What makes a tone stand out of the
        noise is its prominence, a floor relative to the measured local background.
    dynamic_range_db
        In-band peaks more than this below the frame's loudest are not tones: distortion products of
        a loud tone (a saturated sensor's high harmonics aliased many times, quantisation and
        converter spurs) sit 40–60 dB below it.
    background_half_width_hz, guard_half_width_hz
        Neighbourhood used for the local background, and the part of it next to
        the peak that is excluded.
    min_duration_s
        How much longer than one analysis window a track must last before it is an
        event. A transient shorter than the window (an impact ringing down) shows in
        up to window/hop frames, so a track needs window/hop frames plus
        ``min_duration_s`` worth of hops (7 frames, 140 ms, with the defaults).
    hold_frames
        Frames without a peak before a track ends.
    merge_gap_s
        A new confirmed track within this time after an ended event, at its frequency and in the
        same brake application, continues that event (0: never). The event's close is announced
        once the gap has passed or the application has ended.
    track_tolerance_hz, track_tolerance_relative
        A peak continues a track if it is within max(tolerance_hz, relative × f).
    max_tones
        Simultaneous tones tracked per frame.
    max_harmonic, harmonic_tolerance_relative
        A peak at k·f (k = 2…max_harmonic, folded about the Nyquist frequency) of a
        stronger peak, within max(2 bins, k × tolerance × f), is a harmonic, not a tone.
    require_brake
        Only accept tracks while the brake is applied (when a pressure channel exists).
    weak_average_frames, weak_prominence_on_db, weak_prominence_off_db, weak_min_duration_s
        Weak tones: the power spectra of the last ``weak_average_frames`` frames averaged (0: off) hold a
        steady tone at its level while the noise's scatter shrinks, so a tone 7–10 dB above the local
        background, which single frames show only now and then, is found in every frame. A peak of the
        averaged spectrum that no single-frame peak explains starts a track from ``weak_prominence_on_db``
        and continues it from ``weak_prominence_off_db``; a track so started becomes an event only once it
        lasted ``weak_min_duration_s`` (an impact stays in the average for its length only).
    """

    band_hz: tuple[float, float] = (1000.0, 16000.0)
    window_s: float = 0.08
    overlap: float = 0.75
    prominence_on_db: float = 15.0
    prominence_off_db: float = 9.0
    min_level_db: float = -15.0
    dynamic_range_db: float = 40.0
    background_half_width_hz: float = 200.0
    guard_half_width_hz: float = 40.0
    min_duration_s: float = 0.06
    hold_frames: int = 3
    merge_gap_s: float = 2.0
    track_tolerance_hz: float = 25.0
    track_tolerance_relative: float = 0.01
    max_tones: int = 4
    max_harmonic: int = 25
    harmonic_tolerance_relative: float = 0.001
    require_brake: bool = True
    weak_average_frames: int = 8
    weak_prominence_on_db: float = 7.0
    weak_prominence_off_db: float = 5.0
    weak_min_duration_s: float = 0.5

    def __post_init__(self) -> None:
        """Refuse settings that cannot work at any sample rate (each message starts with the key)."""
        low, high = self.band_hz
        _require(0 < low < high, f"band_hz: must be [low, high] with 0 < low < high, got {list(self.band_hz)}")
        _require(0 < self.window_s <= 10, f"window_s: must be > 0 s and at most 10 s, got {self.window_s:g}")
        _require(0 <= self.overlap < 1, f"overlap: must be in [0, 1), got {self.overlap:g}")
        _require(self.prominence_off_db <= self.prominence_on_db,
                 f"prominence_off_db: must not exceed prominence_on_db ({self.prominence_on_db:g} dB), "
                 f"got {self.prominence_off_db:g} dB")
        _require(0 < self.guard_half_width_hz < self.background_half_width_hz,
                 f"guard_half_width_hz: must be > 0 and below background_half_width_hz "
                 f"({self.background_half_width_hz:g} Hz), got {self.guard_half_width_hz:g} Hz")
        _require(self.weak_prominence_off_db <= self.weak_prominence_on_db,
                 f"weak_prominence_off_db: must not exceed weak_prominence_on_db ({self.weak_prominence_on_db:g} "
                 f"dB), got {self.weak_prominence_off_db:g} dB")
        _require(0 <= self.weak_average_frames <= 1000,
                 f"weak_average_frames: must be in [0, 1000], got {self.weak_average_frames:g}")
        for name in ("dynamic_range_db", "min_duration_s", "merge_gap_s", "track_tolerance_hz",
                     "track_tolerance_relative", "harmonic_tolerance_relative", "hold_frames",
                     "weak_min_duration_s"):
            value = getattr(self, name)
            _require(value >= 0, f"{name}: must be >= 0, got {value:g}")
        for name in ("max_tones", "max_harmonic"):
            value = getattr(self, name)
            _require(1 <= value <= 1000, f"{name}: must be in [1, 1000], got {value:g}")
        _require(self.hold_frames <= 10_000, f"hold_frames: must be at most 10000, got {self.hold_frames:g}")

    def fft_length(self, sample_rate_hz: float) -> int:
        return 1 << max(6, round(math.log2(self.window_s * sample_rate_hz)))

    def hop_length(self, sample_rate_hz: float) -> int:
        return max(1, round(self.fft_length(sample_rate_hz) * (1.0 - self.overlap)))

    def check(self, sample_rate_hz: float, channel: str = "") -> None:
        """Refuse a band the sample rate cannot carry (Nyquist)."""
        low, high = self.band_hz
        where = f"{channel}: " if channel else ""
        if not 0 < low < high:
            raise DetectorConfigError(f"{where}squeal band must satisfy 0 < low < high, got {self.band_hz}")
        nyquist = sample_rate_hz / 2.0
        if high >= nyquist:
            raise DetectorConfigError(
                f"{where}sampled at {sample_rate_hz:g} Hz, the channel carries frequencies below its Nyquist "
                f"frequency {nyquist:g} Hz only; the squeal band {low:g}–{high:g} Hz needs a sample rate "
                f"above {2 * high:g} Hz (or choose a lower band)")



#: Named settings: SAE J2521's 1–16 kHz (``default``, ``car``), motorcycle discs (1–12 kHz) and bicycle
#: discs, whose squeal sits near 1–2 kHz (0.5–10 kHz). The twin presets of the same names choose them.
SQUEAL_PRESETS: dict[str, SquealConfig] = {
    "default": SquealConfig(),
    "bicycle": SquealConfig(band_hz=(500.0, 10000.0)),
    "car": SquealConfig(),
    "motorcycle": SquealConfig(band_hz=(1000.0, 12000.0)),
}
#: A band whose top the first sample rate cannot carry is cut here (× the sample rate) when it may be
#: (a preset's band); anti-aliasing filters roll off in the last 10 % below the Nyquist frequency.
BAND_CLIP_RELATIVE = 0.45
#: Weak peaks: a multiple of a below-band fundamental within this fraction of its frequency is a family member.
FAMILY_TOLERANCE_RELATIVE = 0.003
#: A weak track more than this fraction of whose frames were family members is rejected.
WEAK_FAMILY_FRACTION = 0.2
#: The averaged spectrum is searched every this many frames (it changes slowly over its 8 frames; the cost
#: of the weak path is a quarter); a weak track ends after two such frames more without a peak.
WEAK_FRAME_STEP = 4
#: A confirmed weak squeal fading in and out of the noise holds this long without a peak (a weak track before
#: its confirmation only two searches of the average: sparse noise peaks do not string together).
WEAK_HOLD_S = 0.6
#: With a known full scale, samples at or beyond this fraction of it are saturated.
CLIP_FULL_SCALE_RELATIVE = 0.98


@dataclass
class _Track:
    index: int
    times_ns: list[int] = field(default_factory=list)
    freqs_hz: list[float] = field(default_factory=list)
    levels_db: list[float] = field(default_factory=list)
    prominences_db: list[float] = field(default_factory=list)
    missed: int = 0
    confirmed: bool = False
    rejected: bool = False
    weak: bool = False  # started or kept going by peaks of the averaged spectrum before its confirmation
    family_frames: int = 0  # frames whose peak was a weak one in a harmonic family (a moan's)
    degraded: set[str] = field(default_factory=set)

    @property
    def frequency_hz(self) -> float:
        return self.freqs_hz[-1]


class SquealDetector:
    """Streaming squeal detector for one channel.

    Feed ``SampleBlock`` and ``Gap`` items with ``feed``; it returns events as they
    happen: an open event (``end_ns`` None) when a squeal is confirmed, and the
    closed event when it ends. ``flush`` closes what is open at the end.
    """

    def __init__(self, channel: str, config: SquealConfig | None = None,
                 context: BrakeContext | None = None, wheel: str | None = None, *,
                 clip_band: bool = False, full_scale: float | None = None) -> None:
        """``clip_band``: cut a band the first sample rate cannot carry to ``BAND_CLIP_RELATIVE`` × the
        rate (with a note) instead of refusing it. ``full_scale``: the channel's full scale (physical
        units), None when unknown (then only the source's ``clipped`` flag marks saturation)."""
        self.channel = channel
        self.config = config or SquealConfig()
        self.requested_config = self.config  # before any clipping of the band to the sample rate
        self.clip_band = clip_band
        self.full_scale = None if full_scale is None or not full_scale > 0 else float(full_scale)
        self.band_note: str | None = None
        self.harmonic_family_peaks = 0  # in-band peaks dropped as members of a harmonic family (moan, groan)
        self.context = context
        self.wheel = wheel or channel.partition("/")[0]
        self.unit = ""
        self._rate: float | None = None
        # the segment's samples from index _consumed on are _store[_head:_filled]; those from _store[_unchecked]
        # on have not been looked at for saturation yet (a batch in the making)
        self._store = np.empty(0)
        self._head = self._filled = self._unchecked = 0
        self._segment_t0_ns = 0
        self._consumed = 0  # samples of the segment already dropped from the buffer
        self._next_frame = 0  # sample index (in the segment) of the next frame start
        self._tracks: list[_Track] = []
        self._dormant: list[_Track] = []  # ended events that a returning tone may continue
        self._track_count = 0
        self._clipped: list[tuple[int, int]] = []  # saturated sample intervals (segment indices)
        self._bad: list[tuple[int, int]] = []  # masked non-finite sample intervals (segment indices)
        self._trailing_bad = 0  # length of the run of bad samples the stream ended with so far
        self._started = False  # the detector has run at a usable rate
        self.frames_processed = 0
        self.frames_skipped = 0  # frames not analysed: they held a masked non-finite sample
        self.nan_samples = 0
        self.skipped = SkipLog("squeal detector")

    @property
    def status(self) -> dict[str, object]:
        """What the detector did: frames analysed and skipped, bad samples, skipped spans of blocks."""
        return {"channel": self.channel, "frames_processed": self.frames_processed,
                "frames_skipped": self.frames_skipped, "nan_samples": self.nan_samples,
                "harmonic_family_peaks": self.harmonic_family_peaks, "band_hz": list(self.config.band_hz),
                "band_note": self.band_note, "skipped": self.skipped.to_json()}

    # -- stream handling ---------------------------------------------------
    def feed(self, item: SampleBlock | Gap) -> list[Event]:
        if item.channel != self.channel:
            return []
        if isinstance(item, Gap):
            self._trailing_bad = 0
            return self._restart("gap")
        events: list[Event] = []
        if self._rate != item.sample_rate_hz:
            problem = self._rate_problem(item.sample_rate_hz)
            if problem is not None:  # say so (once), close what is open, skip until the rate is usable
                if not self.skipped.skipping:
                    events += self._restart("rate_change")
                self.skipped.skip(item, problem)
                return events
            if self._rate is not None:
                log.info("%s: sample rate changed %g -> %g Hz, restarting", self.channel, self._rate,
                         item.sample_rate_hz)
                events += self._restart("rate_change")
            self._setup(item.sample_rate_hz)
        self.skipped.resume()
        self.unit = item.unit
        if "clipped" in item.degraded:
            offset = self._consumed + self._filled - self._head
            self._clipped.append((offset, offset + item.n_samples))
        samples = np.asarray(item.samples, dtype=float)
        # NaN, infinite or absurd samples fail one of these comparisons (NaN propagates through max and min); the
        # usual block passes the first test, one pass: no sample is larger than the root of the sum of squares
        if samples.size and not _DOT(samples, samples) <= _MAX_SQUARED and not (
                _MAXIMUM(samples) <= MAX_SAMPLE_MAGNITUDE and _MINIMUM(samples) >= -MAX_SAMPLE_MAGNITUDE):
            bad = ~np.isfinite(samples) | (np.abs(samples) > MAX_SAMPLE_MAGNITUDE)
            self.nan_samples += int(bad.sum())
            return events + self._feed_with_nans(item, samples, bad)
        self._trailing_bad = 0
        if not samples.size:
            return events
        if self._filled == self._head and self._consumed == 0 and self._next_frame == 0:
            self._segment_t0_ns = item.sample_time_ns(0)
        return events + self._append(samples)  # _feed_piece's common case (whole block, nothing masked)

    def _rate_problem(self, rate: float) -> str | None:
        """Why the detector cannot run at ``rate`` (None: it can).

        A band above the Nyquist frequency is a settings error (raised) for the first rate the
        channel has; once the detector has run, a change to such a rate is skipped instead.
        """
        problem = sample_rate_problem(rate)
        if problem is not None:
            return problem
        n = self.config.fft_length(rate)
        if n > MAX_FFT_LENGTH:
            return (f"an analysis window of {n} samples at {rate:g} Hz is longer than {MAX_FFT_LENGTH} "
                    f"(window_s {self.config.window_s:g} s)")
        if not self._started and self.clip_band:
            self._clip_band_to(rate)
        return settings_problem(self.config, rate, self.channel, started=self._started)

    def _clip_band_to(self, rate: float) -> None:
        """Cut the band's top to what the first sample rate carries (a preset's band), with a note.

        Done once, at the first rate: a later change to a rate the band does not fit is skipped as before.
        A band whose bottom the rate cannot carry either stays as it is (and is refused).
        """
        low, high = self.requested_config.band_hz
        top = BAND_CLIP_RELATIVE * rate
        if high < rate / 2 or not low < top:
            return
        self.config = replace(self.requested_config, band_hz=(low, top))
        self.band_note = (f"squeal band {low:g}–{high:g} Hz cut to {low:g}–{top:g} Hz: the channel is sampled at "
                          f"{rate:g} Hz")
        log.info("%s: %s", self.channel, self.band_note)

    def _feed_with_nans(self, item: SampleBlock, samples: np.ndarray, bad: np.ndarray) -> list[Event]:
        """Samples with bad (non-finite or absurd) values: short runs masked, long ones restart the analysis."""
        events: list[Event] = []
        samples = np.where(bad, 0.0, samples)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
        runs = edges.reshape(-1, 2)  # start and stop of each run of bad samples
        longest_masked = self._n // 2
        position = 0
        for start, stop in runs.tolist():
            length = stop - start + (self._trailing_bad if start == 0 else 0)
            if length <= longest_masked:
                continue
            events += self._feed_piece(item, samples, position, start, runs)
            events += self._restart("nan")
            position = stop
        events += self._feed_piece(item, samples, position, samples.size, runs)
        if bad[-1]:
            start = int(runs[-1, 0])
            self._trailing_bad = samples.size - start + (self._trailing_bad if start == 0 else 0)
        else:
            self._trailing_bad = 0
        return events

    def _feed_piece(self, item: SampleBlock, samples: np.ndarray, start: int, stop: int,
                    masked: np.ndarray) -> list[Event]:
        """Append ``samples[start:stop]``, noting the ``masked`` runs (block indices) that fall in it."""
        if stop <= start:
            return []
        if self._filled == self._head and self._consumed == 0 and self._next_frame == 0:
            self._segment_t0_ns = item.sample_time_ns(start)
        if masked.size:
            offset = self._consumed + self._filled - self._head - start
            for a, b in masked.tolist():
                a, b = max(a, start), min(b, stop)
                if b > a:
                    self._bad.append((offset + a, offset + b))
        return self._append(samples[start:stop] if start or stop < samples.size else samples)

    def flush(self) -> list[Event]:
        """Close every open event (end of stream)."""
        return self._drain() + self._close_all("end")

    def _setup(self, rate: float) -> None:
        self._rate = rate
        self._started = True
        n = self.config.fft_length(rate)
        self._n = n
        self._hop = self.config.hop_length(rate)
        self._window = np.hanning(n + 1)[:-1]  # periodic Hann
        self._window_power = float(np.sum(self._window**2))
        df = rate / n
        low, high = self.config.band_hz
        self._w = max(2, round(self.config.background_half_width_hz / df))
        self._g = max(2, round(self.config.guard_half_width_hz / df))
        # the background needs w bins on either side of a peak: the searched bins stay w + 2 from DC and Nyquist
        self._lo = max(self._w + 2, math.floor(low / df))
        self._hi = min(n // 2 - self._w - 2, math.ceil(high / df))
        # below the band, peaks are looked for only as fundamentals of harmonic families (moan, groan)
        self._family_lo = min(self._lo, self._w + 2)
        self._pad_lo = max(0, self._family_lo - self._w - 1)
        self._pad_hi = min(n // 2 + 1, self._hi + self._w + 2)
        self._df = df
        self._min_frames = max(2, math.ceil((n + self.config.min_duration_s * rate) / self._hop))
        self._batch_frames = self._min_frames
        self._max_skip_frames = math.ceil(1.5 * n / self._hop) + 1  # the frames one masked glitch touches
        self._skip_run = 0
        self._scale = 4.0 / (n * self._window_power)  # lobe power → squared amplitude
        # a peak's level comes from its 5-bin lobe; its own bin must hold at least a fifth of that
        self._level_lobe_power = 2.0 * 10 ** (self.config.min_level_db / 10) / self._scale
        self._level_floor = self._level_lobe_power / 5.0
        self._prominence_off_factor = 3.0 * 10 ** (self.config.prominence_off_db / 10)
        self._weak_off_factor = 3.0 * 10 ** (self.config.weak_prominence_off_db / 10)
        self._weak_min_frames = max(self._min_frames,
                                    math.ceil((n + self.config.weak_min_duration_s * rate) / self._hop))
        # power spectra: the last frames' (for the averages) in front of a batch's, then the batch's averages
        self._spectra = np.empty((0, self._pad_hi - self._pad_lo))
        self._tail_rows = 0
        self._windowed = np.empty((0, n))
        self._transform = np.empty((0, n // 2 + 1), dtype=complex)
        self._candidate = np.zeros((0, self._pad_hi - self._pad_lo), dtype=bool)
        self._comparison = np.zeros(0, dtype=bool)
        # a candidate's window of 2w + 1 bins → the background's left and right sides (w - g bins each, beyond
        # the guard) and the whole window's sum, as one matrix product
        self._window_sums = np.zeros((2 * self._w + 1, 3))
        self._window_sums[:self._w - self._g, 0] = 1.0
        self._window_sums[self._w + self._g + 1:, 1] = 1.0
        self._window_sums[:, 2] = 1.0
        self._weak_local_factor = (self._weak_off_factor / 3.0) / (1.0 + self._weak_off_factor / (2 * self._w + 1))
        self._weak_hold_frames = max(2 * WEAK_FRAME_STEP, math.ceil(WEAK_HOLD_S * rate / self._hop))

    def _restart(self, reason: str) -> list[Event]:
        events = self._drain() + self._close_all(reason)
        self._head = self._filled = self._unchecked = 0
        self._consumed = 0
        self._next_frame = 0
        self._clipped = []
        self._bad = []
        self._skip_run = 0
        self._tail_rows = 0
        return events

    # -- framing -----------------------------------------------------------
    def _frames_due(self) -> int:
        """Complete frames to gather before computing their spectra together.

        Up to ``min_frames`` (a batch amortises the cost of each numpy call), but never so many
        that a track could have been confirmed in the meantime: an open event is announced with
        the very block that completes its confirming frame, as without batching.
        """
        due = self._batch_frames
        for track in self._tracks:
            if not track.confirmed and not track.rejected:
                needed = self._weak_min_frames if track.weak else self._min_frames
                due = min(due, max(1, needed - self._frames_of(track)))
        return due

    def _drain(self) -> list[Event]:
        """Analyse every complete frame still waiting in the batch."""
        if self._rate is None:
            return []
        return self._append(np.empty(0), drain=True)

    def _append(self, samples: np.ndarray, drain: bool = False) -> list[Event]:
        if samples.size:
            self._push(samples)
        elif self._filled == self._head and self._consumed == 0 and self._next_frame == 0:
            return []
        n, hop = self._n, self._hop
        start = self._next_frame - self._consumed
        available = self._filled - self._head - start
        if available < n or ((available - n) // hop + 1 < self._frames_due() and not drain):
            return []
        if self._unchecked < self._filled:
            self._mark_clipping(self._store[self._unchecked:self._filled],
                                self._consumed + self._unchecked - self._head)
            self._unchecked = self._filled
        count = (available - n) // hop + 1
        itemsize = self._store.itemsize  # frames as a strided view of the (contiguous) store, no copy
        frames = np.ndarray((count, n), self._store.dtype, self._store, (self._head + start) * itemsize,
                            (hop * itemsize, itemsize))
        events = self._process(frames, self._next_frame)
        self._next_frame += count * hop
        drop = self._next_frame - self._consumed
        self._head += drop
        self._consumed += drop
        return events

    def _push(self, samples: np.ndarray) -> None:
        """Copy samples behind the store's, moving what is kept to its front (or into a larger store) first
        when they do not fit: no concatenation per batch."""
        size, live = samples.size, self._filled - self._head
        if self._filled + size > self._store.size:
            if live + size > self._store.size // 2:  # room for several batches more after the move
                store = np.empty(max(2 * (live + size), 8 * self._n))
                store[:live] = self._store[self._head:self._filled]
                self._store = store
            else:
                self._store[:live] = self._store[self._head:self._filled]
            self._unchecked -= self._head
            self._head, self._filled = 0, live
        self._store[self._filled:self._filled + size] = samples
        self._filled += size

    def _mark_clipping(self, samples: np.ndarray, offset: int) -> None:
        """Three consecutive samples at ≥ 98 % of the channel's full scale are saturation.

        Without a known full scale only the source's ``clipped`` flag counts (an integer reading at the
        end of its raw range, ingest): equal samples at a block's extreme are as often a quiet, coarsely
        quantised signal as a saturated one.
        """
        if samples.size < 3 or self.full_scale is None:
            return
        limit = CLIP_FULL_SCALE_RELATIVE * self.full_scale
        magnitude = np.abs(samples)
        if not magnitude.max() >= limit:  # the usual block
            return
        at_peak = magnitude >= limit
        runs = np.flatnonzero(at_peak[:-2] & at_peak[1:-1] & at_peak[2:])
        if runs.size:  # offset: the segment index of samples[0]
            self._clipped.append((offset + int(runs[0]), offset + int(runs[-1]) + 2))

    def _is_clipped(self, start: int, stop: int) -> bool:
        self._clipped = [iv for iv in self._clipped if iv[1] >= start]
        return any(a < stop and b >= start for a, b in self._clipped)

    def _is_masked(self, start: int, stop: int) -> bool:
        """Whether samples [start, stop) hold a masked bad sample."""
        self._bad = [iv for iv in self._bad if iv[1] > start]
        return any(a < stop and b > start for a, b in self._bad)

    # -- spectra -----------------------------------------------------------
    def _process(self, frames: np.ndarray, first_index: int) -> list[Event]:
        """Spectra of a batch of frames, their tonal peaks (single frames and the averaged spectrum, one
        vectorised search), then the tracks frame by frame: only frames with a peak or an open track cost
        Python time."""
        count = frames.shape[0]
        tail = self._tail_rows
        rows = tail + count + count // WEAK_FRAME_STEP + 1  # the tail, the batch's power, its averages
        if self._spectra.shape[0] < rows:
            spectra = np.empty((rows, self._spectra.shape[1]))
            spectra[:tail] = self._spectra[:tail]
            self._spectra = spectra
        if self._windowed.shape[0] < count:
            self._windowed = np.empty((count, self._n))
            self._transform = np.empty((count, self._n // 2 + 1), dtype=complex)
        # into preallocated arrays (a batch's transform, 130–230 kB, is above the size glibc maps afresh by default)
        windowed = np.multiply(frames, self._window, out=self._windowed[:count])
        spectrum = np.fft.rfft(windowed, axis=1, out=self._transform[:count])[:, self._pad_lo:self._pad_hi]
        power = np.square(spectrum.real, out=self._spectra[tail:tail + count])
        power += np.square(spectrum.imag)
        self.frames_processed += count
        weak = self.config.weak_average_frames > 1 and self._may_squeal(first_index, count)
        weak_rows, weak_first = self._averages(count, first_index // self._hop) if weak else (0, 0)
        by_frame = self._candidates(self._spectra[tail:tail + count + weak_rows], count, weak_first)
        # the last frames' power, kept in front for the next batch's averages (none while not braking)
        self._tail_rows = min(self.config.weak_average_frames - 1, tail + count) if weak else 0
        if self._tail_rows:
            self._spectra[:self._tail_rows] = self._spectra[tail + count - self._tail_rows:tail + count]
        events: list[Event] = []
        if not by_frame and not self._tracks and not self._dormant and not self._bad:
            self._skip_run = 0
            return events  # nothing sounds and nothing is open: no state to update
        hop, n, t0_ns, rate = self._hop, self._n, self._segment_t0_ns, self._rate
        for r in range(count):
            index = first_index + r * hop
            if self._bad and self._is_masked(index, index + n):
                # no information in this frame: the tracks hold their state, and are marked; bad samples
                # that keep coming (more than one glitch's worth of frames) end them, never bridged
                self.frames_skipped += 1
                self._skip_run += 1
                for track in self._tracks:
                    track.degraded.add("nan")
                if self._skip_run > self._max_skip_frames:
                    events += self._close_all("nan")
                continue
            self._skip_run = 0
            peaks = by_frame.get(r)
            if peaks is None and not self._tracks and not self._dormant:
                continue  # nothing sounds and nothing is open: no state to update
            t_ns = t0_ns + round((index + n / 2) * NS_PER_S / rate)
            clipped = bool(self._clipped) and self._is_clipped(index, index + n)
            events += self._update_tracks(t_ns, self._drop_harmonics(peaks) if peaks else [], clipped)
        return events

    def _averages(self, count: int, frame0: int) -> tuple[int, int]:
        """The averaged power spectra (the last ``weak_average_frames`` frames) at every ``WEAK_FRAME_STEP``-th
        frame of the segment in this batch, written after the batch's power spectra in ``_spectra``: how many,
        and the batch index of the first such frame."""
        k = self.config.weak_average_frames
        skip = self._tail_rows
        stacked = self._spectra[:skip + count]  # the tail of earlier frames, then this batch's
        if stacked.shape[0] < k:
            return 0, 0
        first = max(0, k - 1 - skip)  # the first frame of this batch with k frames behind it
        first += (-(frame0 + first)) % WEAK_FRAME_STEP  # every WEAK_FRAME_STEP-th frame of the segment
        if first >= count:
            return 0, 0
        rows = range(first + skip, stacked.shape[0], WEAK_FRAME_STEP)
        average = self._spectra[stacked.shape[0]:stacked.shape[0] + len(rows)]
        # each average the sum of its k frames, added in frame order (a reduction over the first axis adds row by
        # row): the same numbers whatever the batch the frames arrived in
        for i, row in enumerate(rows):
            _ADD(stacked[row - k + 1:row + 1], axis=0, out=average[i])
        average /= k
        return len(rows), first

    def _candidates(self, spectra: np.ndarray, frames: int, weak_first: int) -> dict[int, list[tuple]]:
        """Tonal peaks per frame: (frequency, level dB, prominence dB, peak power), frame index → list, the
        averaged spectrum's weak peaks added (a fifth and sixth element: weak, family member).

        In-band peaks of single frames (the first ``frames`` rows of ``spectra``); below the band (fundamentals
        of harmonic families only) those of the frames that have a peak in the band, first (in descending
        frequency). Peaks of the averaged spectra (the other rows: ``_averages``) are then added where no
        single-frame peak explains them.
        """
        found = self._search(spectra, frames)
        if found is None:
            return {}
        by_frame: dict[int, list[tuple]] = {}
        below: dict[int, list[tuple]] = {}
        weak: dict[int, list[tuple]] = {}
        weak_below: dict[int, list[tuple]] = {}
        width, band_lo = spectra.shape[1], self._lo - self._pad_lo
        for at, f, level, prominence, peak in zip(*found, strict=True):
            r, column = divmod(at, width)
            in_band = column >= band_lo
            if r < frames:
                (by_frame if in_band else below).setdefault(r, []).append((f, level, prominence, peak))
            elif in_band:
                weak.setdefault(r - frames, []).append((f, level, prominence, peak, True))
            else:
                weak_below.setdefault(r - frames, []).append((f, level, prominence, peak))
        if by_frame and not self._tracks and not self._dormant:
            # nothing open: frames before the batch's first peak that can start a track change no state
            on = self.config.prominence_on_db
            first = next((r for r, peaks in by_frame.items() if any(p[2] >= on for p in peaks)), None)
            by_frame = {} if first is None else {r: peaks for r, peaks in by_frame.items() if r >= first}
        for r, peaks in by_frame.items():
            low = below.get(r)
            if low:
                peaks[:0] = low[::-1]  # below-band peaks come first
        if weak:
            self._add_weak(by_frame, weak, weak_below, weak_first)
        return by_frame

    def _add_weak(self, by_frame: dict[int, list], weak: dict[int, list], weak_below: dict[int, list],
                  first: int) -> None:
        """Peaks of the averaged power spectrum that no peak of the frame itself explains, added to ``by_frame``
        marked weak (a fifth element) with whether they belong to a harmonic family (a sixth).

        The averaged peaks first pass the harmonic-family rule among themselves (below-band fundamentals
        of the averaged spectrum too): a moan's weak harmonics are not tones either.
        """
        for r, low in weak_below.items():
            if r in weak:
                weak[r] = self._drop_families(weak[r], low)
        for r, peaks in weak.items():
            frame = first + WEAK_FRAME_STEP * r
            own = by_frame.get(frame)
            for peak in peaks:
                if own is not None and any(abs(p[0] - peak[0]) <= self._tolerance(peak[0]) for p in own):
                    continue
                family = self._in_family(peak[0], [p[0] for p in (*(own or ()), *peaks) if p is not peak])
                self.harmonic_family_peaks += family
                if own is None:
                    own = by_frame[frame] = []
                own.append((*peak, family))  # a family member continues a track but counts against it

    def _may_squeal(self, first_index: int, count: int) -> bool:
        """Whether the brake was applied during a batch or the second before it (else no weak tone is looked
        for: only braking squeal is an event, and the averaged spectrum costs as much as the rest)."""
        if not self.config.require_brake or self.context is None:
            return True
        start_ns = self._segment_t0_ns + round(first_index * NS_PER_S / self._rate) - NS_PER_S
        end_ns = self._segment_t0_ns + round((first_index + (count - 1) * self._hop + self._n) * NS_PER_S / self._rate)
        return self.context.is_braking(start_ns, end_ns) is not False

    def _frames_of(self, track: _Track) -> int:
        """Frames a track has lasted: its peaks (a weak track's, every ``WEAK_FRAME_STEP``-th frame, by its span)."""
        if not track.weak:
            return len(track.times_ns)
        return round((track.times_ns[-1] - track.times_ns[0]) * self._rate / (self._hop * NS_PER_S)) + 1

    def _in_family(self, frequency: float, others: list[float]) -> bool:
        """Whether ``frequency`` and at least two of ``others`` are multiples of one fundamental below the
        band (from the lowest frequency of the family search up), found or not (a moan's fundamental can
        drown in a groan's comb): the family rule for weak peaks, with a relative tolerance (a moan's wobble
        moves its harmonics in proportion). Multiples of ``frequency`` itself do not count: a squeal's own
        harmonics are not a family below it."""
        floor_hz = max(self._family_lo * self._df, 1.0)
        for k in range(2, min(self.config.max_harmonic, int(frequency / floor_hz)) + 1):
            f0 = frequency / k
            if f0 >= self.config.band_hz[0]:
                continue
            members = set()
            for g in others:
                m = round(g / f0)
                # multiples of k·f0 are the peak's own harmonics (a squeal's), no sign of a lower fundamental
                # both frequencies carry up to a quarter bin of error, the peak's scaled by m / k through f0
                tolerance = max(0.25 * self._df * (1 + m / k), FAMILY_TOLERANCE_RELATIVE * g)
                if m >= 1 and m % k and abs(g - m * f0) <= tolerance:
                    members.add(m)
            if len(members) >= 2:
                return True
        return False

    def _search(self, spectra: np.ndarray, frames: int) -> tuple[list, ...] | None:
        """(flat indices into ``spectra``, frequencies, levels dB, prominences dB, peak powers) of the tonal peaks
        of a batch.

        One search over ``spectra``: its first ``frames`` rows are single frames (the band, and below it the
        fundamentals of harmonic families), the others averaged spectra (weak tones: in the band, bins well
        above the mean of their 2w + 1 neighbours only, and the prominence over the higher background side:
        a tone stands above the background on both sides, not merely at the edge of a band of noise, a groan's
        comb or road noise cut off by a resonance). Peaks come row by row, in ascending frequency.

        Cheap necessary conditions first, on whole arrays: a local maximum (above its lower, not below its upper
        neighbour) whose own bin holds at least a fifth of the level threshold's lobe power; prominence (against
        the off threshold: ``prominence_off_db``, for averaged spectra ``weak_prominence_off_db``), level and the
        interpolated frequency are then computed at those few bins only.
        """
        rows, width = spectra.shape
        lo, band_lo, hi = self._family_lo - self._pad_lo, self._lo - self._pad_lo, self._hi - self._pad_lo
        w, g = self._w, self._g
        if self._candidate.shape[0] < rows:
            self._candidate = np.empty((rows, width), dtype=bool)
            self._comparison = np.empty(rows * width - 2, dtype=bool)
        flags = self._candidate[:rows]
        # the level test and the local maximum (above its lower, not below its upper neighbour) over whole rows as
        # one contiguous array (passes over a flat array are several times faster than over the searched columns'
        # strided view; a comparison across a row's end reaches padding bins, which are cleared), then the columns
        # outside [lo, hi) cleared
        np.greater_equal(spectra, self._level_floor, out=flags)
        flat, marks = spectra.reshape(-1), flags.reshape(-1)
        inner, comparison = marks[1:-1], self._comparison[:marks.size - 2]
        inner &= np.greater(flat[1:-1], flat[:-2], out=comparison)
        inner &= np.greater_equal(flat[1:-1], flat[2:], out=comparison)
        flags[:, :lo] = False
        flags[:, hi:] = False
        at = marks.nonzero()[0]  # flat indices into the spectra: most bins fail the level test
        if not at.size:
            return None
        # the neighbourhood of every candidate in one gather (rows of a strided view: windows of 2w + 1 bins; the
        # searched bins keep w + 1 bins from either end of a row, so it never reaches into another row), and its
        # sums in one product: the background's sides (w - g bins left and right of the guard) and the whole window
        itemsize = spectra.itemsize
        windows = np.ndarray((spectra.size - 2 * w, 2 * w + 1), spectra.dtype, spectra, 0, (itemsize, itemsize))
        around = windows[at - w]
        sides = around @ self._window_sums
        left, right = sides[:, 0], sides[:, 1]
        # the three-bin peak and the five-bin lobe, added in the same order in every batch (a level is the same
        # whatever the batch it was found in)
        peak3 = around[:, w - 1] + around[:, w]
        peak3 += around[:, w + 1]
        lobe = around[:, w - 2] + around[:, w + 2]
        lobe += peak3
        background = left + right
        background *= 1.0 / (2 * (w - g))
        threshold = background * self._prominence_off_factor
        single = int(at.searchsorted(frames * width)) if rows > frames else at.size
        if single < at.size:  # averaged spectra: the higher side in the band, the weak threshold
            weak = slice(single, None)
            in_band = at[weak] % width >= band_lo
            high = np.maximum(left[weak], right[weak])
            high *= 1.0 / (w - g)
            np.copyto(background[weak], high, where=in_band)
            np.multiply(background[weak], self._weak_off_factor, out=threshold[weak])
            # in the band, a weak tone's bin is well above the mean of its 2w + 1 neighbours (averaged noise rarely)
            local = sides[weak, 2]
            local *= self._weak_local_factor / (2 * w + 1)
            threshold[weak][in_band & (around[weak, w] < local)] = np.inf
        # thresholds on linear powers first; logarithms only for the peaks that pass
        keep = peak3 >= threshold
        keep &= lobe >= self._level_lobe_power
        keep = keep.nonzero()[0]
        if not keep.size:
            return None
        # the few survivors' arithmetic in Python floats (no numpy call per step): prominence and level in dB, and
        # the interpolated frequency, the vertex of the parabola through the log powers (a neighbour of no power,
        # digital silence, has the logarithm -inf: no vertex, as numpy's logarithm gives it)
        at = at[keep].tolist()
        pad_lo, df, level_scale = self._pad_lo, self._df, self._scale / 2.0
        frequency, levels, prominences, peak = [], [], [], []
        for index, (p_m, p_0, p_p), b, p3, lb in zip(at, around[keep, w - 1:w + 2].tolist(), background[keep].tolist(),
                                                  peak3[keep].tolist(), lobe[keep].tolist(), strict=True):
            l_m = _log(p_m) if p_m > 0 else -math.inf
            l_p = _log(p_p) if p_p > 0 else -math.inf
            l_0 = _log(p_0)
            denominator = l_m - 2 * l_0 + l_p
            delta = 0.5 * (l_m - l_p) / denominator if denominator < 0 else 0.0
            frequency.append((index % width + pad_lo + delta) * df)
            b *= 3
            prominences.append(10 * _log10(p3 / b) if b > 0 else math.inf)
            levels.append(10 * _log10(lb * level_scale))
            peak.append(p_0)
        return at, frequency, levels, prominences, peak

    def _drop_harmonics(self, peaks: list[tuple[float, float, float, float]]) -> list:
        """Keep the strongest in-band peaks that are not harmonics (aliased too) of a stronger kept peak
        nor members of a harmonic family whose fundamental lies below the band (moan, groan)."""
        band_low = self.config.band_hz[0]
        if len(peaks) == 1 and peaks[0][0] >= band_low:
            return [peaks[0]]  # the usual frame: one tone, nothing to drop
        if peaks[0][0] < band_low or len(peaks) > 1:  # sorted by frequency: below-band peaks come first
            below = [p for p in peaks if p[0] < band_low]
            if below:
                peaks = self._drop_families([p for p in peaks if p[0] >= band_low], below)
        if len(peaks) > 1:
            peaks.sort(key=lambda p: -p[3])
            floor = peaks[0][1] - self.config.dynamic_range_db
            if any(p[1] < floor for p in peaks):
                peaks = [p for p in peaks if p[1] >= floor]
        kept: list[tuple[float, float, float, float]] = []
        for peak in peaks:
            if not any(self._is_harmonic(peak[0], base[0]) for base in kept):
                kept.append(peak)
            if len(kept) >= self.config.max_tones:
                break
        return kept

    def _harmonic_number(self, frequency: float, base: float) -> int:
        """k ≥ 2 when ``frequency`` is k·base within max(2 bins, k × tolerance × base), else 0 (no folding)."""
        k = round(frequency / base)
        if not 2 <= k <= self.config.max_harmonic:
            return 0
        tolerance = max(2 * self._df, k * self.config.harmonic_tolerance_relative * base)
        return k if abs(frequency - k * base) <= tolerance else 0

    def _drop_families(self, peaks: list, below: list) -> list:
        """In-band peaks that are harmonics of a fundamental below the band, with a sibling, are dropped.

        The rule (a moan or groan, not a squeal): a prominent peak f0 below the band, and at least two
        peaks of the frame (in the band or below it) at distinct multiples k·f0, k ≥ 2. Those in the band
        are not tones of their own. One coincidence (a squeal at k·f0 of a lone low tone) is not a family.
        """
        kept = peaks
        for base in sorted(below, key=lambda p: -p[3]):
            f0 = base[0]
            members = {}
            for peak in [*below, *kept]:
                if peak is not base:
                    k = self._harmonic_number(peak[0], f0)
                    if k and k not in members:
                        members[k] = peak
            if len(members) >= 2:
                family = {id(p) for p in members.values()}
                dropped = [p for p in kept if id(p) in family]
                self.harmonic_family_peaks += len(dropped)
                kept = [p for p in kept if id(p) not in family]
                if not kept:
                    break
        return kept

    def _is_harmonic(self, frequency: float, base: float) -> bool:
        """Whether ``frequency`` is k·base (k = 2…max_harmonic), folded about the Nyquist frequency.

        Saturation in the converter makes harmonics far above the Nyquist frequency
        that alias back into the band.
        """
        rate = self._rate
        half = rate / 2
        two_bins = 2 * self._df
        relative = self.config.harmonic_tolerance_relative * base
        for k in range(2, self.config.max_harmonic + 1):
            folded = abs((k * base + half) % rate - half)
            if abs(folded - frequency) <= max(two_bins, k * relative):
                return True
        return False

    # -- tracking ----------------------------------------------------------
    def _tolerance(self, frequency: float) -> float:
        return max(self.config.track_tolerance_hz, self.config.track_tolerance_relative * frequency)

    def _update_tracks(self, t_ns: int, peaks: list, clipped: bool) -> list[Event]:
        if not peaks and not self._tracks:
            return self._expire_dormant(t_ns)  # only ended events waiting for their merge gap
        events: list[Event] = []
        free = list(peaks)
        tracks = self._tracks
        for track in sorted(tracks, key=lambda tr: -tr.levels_db[-1]) if len(tracks) > 1 else tracks:
            best = None
            frequency = track.freqs_hz[-1]
            tolerance = self._tolerance(frequency)
            for peak in free:
                if len(peak) > 4 and not track.weak:
                    # the averaged spectrum holds a tone for weak_average_frames after it ended: a tone found in
                    # single frames ends where they lose it (a squeal fading out comes back through the merge)
                    continue
                distance = abs(peak[0] - frequency)
                if distance <= tolerance and (best is None or distance < best[0]):
                    best = (distance, peak)
            if best is None:
                track.missed += 1
                continue
            free.remove(best[1])
            self._extend(track, t_ns, best[1], clipped)
        for peak in free:
            weak = len(peak) > 4
            if weak and peak[5]:
                continue  # a moan's weak harmonic starts nothing
            if peak[2] >= (self.config.weak_prominence_on_db if weak else self.config.prominence_on_db):
                track = _Track(self._track_count, weak=weak)
                self._track_count += 1
                self._extend(track, t_ns, peak, clipped)
                self._tracks.append(track)
        remaining = []
        for track in self._tracks:
            if track.missed > self.config.hold_frames + (self._weak_hold_frames if track.weak and track.confirmed
                                                         else 2 * WEAK_FRAME_STEP if track.weak else 0):
                if track.confirmed and self.config.merge_gap_s > 0:
                    self._dormant.append(track)
                else:
                    events += self._finish(track, "ended")
                continue
            if track.weak and not track.confirmed and track.family_frames > WEAK_FAMILY_FRACTION * len(track.times_ns):
                continue  # mostly a member of a harmonic family (a moan): dropped, so it holds no frequency
            if not track.confirmed and not track.rejected and self._frames_of(track) >= (
                    self._weak_min_frames if track.weak else self._min_frames):
                announced, track = self._confirm(track)
                events += announced
            remaining.append(track)
        self._tracks = remaining
        return events + self._expire_dormant(t_ns) if self._dormant else events

    def _same_application(self, a_ns: int, b_ns: int) -> bool:
        if self.context is None or not self.context.has_pressure:
            return True
        application = self.context.application_at(a_ns)
        return application is not None and application == self.context.application_at(b_ns)

    def _merge(self, track: _Track) -> _Track:
        """A newly confirmed track continues a dormant event at its frequency (same application, within the gap)."""
        frequency = float(np.median(track.freqs_hz))
        gap_ns = self.config.merge_gap_s * NS_PER_S
        for dormant in sorted(self._dormant, key=lambda d: -d.times_ns[-1]):
            if (abs(frequency - dormant.frequency_hz) <= self._tolerance(dormant.frequency_hz)
                    and track.times_ns[0] - dormant.times_ns[-1] <= gap_ns
                    and self._same_application(dormant.times_ns[-1], track.times_ns[0])):
                self._dormant.remove(dormant)
                dormant.times_ns += track.times_ns
                dormant.freqs_hz += track.freqs_hz
                dormant.levels_db += track.levels_db
                dormant.prominences_db += track.prominences_db
                dormant.degraded |= track.degraded
                dormant.missed = 0
                return dormant
        return track

    def _expire_dormant(self, t_ns: int) -> list[Event]:
        events: list[Event] = []
        gap_ns = self.config.merge_gap_s * NS_PER_S
        for dormant in list(self._dormant):
            last = dormant.times_ns[-1]
            if t_ns - last > gap_ns or not self._same_application(last, t_ns):
                self._dormant.remove(dormant)
                events += self._finish(dormant, "ended")
        return events

    def _extend(self, track: _Track, t_ns: int, peak: tuple, clipped: bool) -> None:
        track.times_ns.append(t_ns)
        track.freqs_hz.append(peak[0])
        track.levels_db.append(peak[1])
        track.prominences_db.append(peak[2])
        track.family_frames += len(peak) > 5 and peak[5]
        track.weak = track.weak or (len(peak) > 4 and not track.confirmed)  # kept going by the average: weak
        track.missed = 0
        if clipped:
            track.degraded.add("clipped")

    def _half_frame_ns(self) -> int:
        return round(self._n / 2 * NS_PER_S / self._rate)

    def _onset_ns(self, track: _Track) -> int:
        return track.times_ns[0]

    def _confirm(self, track: _Track) -> tuple[list[Event], _Track]:
        """Confirm a track that lasted long enough: a new open event, or the continuation of a dormant one."""
        if self.config.require_brake and self.context is not None:
            braking = self.context.is_braking(self._onset_ns(track) - self._half_frame_ns(), track.times_ns[-1])
            if braking is False:
                track.rejected = True
                return [], track
        track.confirmed = True
        continued = self._merge(track)
        if continued is not track:
            return [], continued  # its event is still open: nothing new to announce
        return [self._event(track, None)], track

    def _finish(self, track: _Track, reason: str) -> list[Event]:
        if not track.confirmed:
            return []
        if reason in ("gap", "nan", "rate_change"):
            track.degraded.add("gap" if reason != "nan" else "nan")
        return [self._event(track, track.times_ns[-1] + self._half_frame_ns())]

    def _close_all(self, reason: str) -> list[Event]:
        events: list[Event] = []
        for track in self._dormant:  # these ended before whatever stops the analysis now
            events += self._finish(track, "ended")
        for track in self._tracks:
            events += self._finish(track, reason)
        self._tracks = []
        self._dormant = []
        return events

    def _event(self, track: _Track, end_ns: int | None) -> Event:
        freqs = np.asarray(track.freqs_hz)
        levels = np.asarray(track.levels_db)
        loudest = int(np.argmax(levels))
        step = max(1, len(track.times_ns) // 200)
        start_ns = self._onset_ns(track)
        data = {
            "index": track.index,
            "frequency_hz": float(np.median(freqs)),
            "peak_frequency_hz": float(freqs[loudest]),
            "frequency_min_hz": float(freqs.min()),
            "frequency_max_hz": float(freqs.max()),
            "frequency_track": [[t / NS_PER_S, float(f)] for t, f in
                                zip(track.times_ns[::step], track.freqs_hz[::step], strict=True)],
            "level_db": float(levels.max()),
            "level_mean_db": float(10 * np.log10(np.mean(10 ** (levels / 10)))),
            "level_reference": f"dB re 1 {self.unit or 'unit'} RMS",
            "prominence_db": float(max(track.prominences_db)),
            "frames": len(track.times_ns),
        }
        if self.context is not None:
            data.update(self.context.summary(start_ns, end_ns or track.times_ns[-1]))
        event = Event("squeal", self.wheel, start_ns, end_ns, self.channel, data,
                      tuple(sorted(track.degraded)),
                      (f"squeal detector: band {self.config.band_hz[0]:g}–{self.config.band_hz[1]:g} Hz, "
                       f"FFT {self._n} at {self._rate:g} Hz, hop {self._hop}, prominence on/off "
                       f"{self.config.prominence_on_db:g}/{self.config.prominence_off_db:g} dB",
                       *((self.band_note,) if self.band_note else ())))
        return event


def configure(preset: str = "default", **overrides: object) -> SquealConfig:
    """A squeal configuration from a named preset with overrides."""
    try:
        base = SQUEAL_PRESETS[preset]
    except KeyError:
        raise DetectorConfigError(f"unknown squeal preset {preset!r}; available: {', '.join(SQUEAL_PRESETS)}") \
            from None
    return replace(base, **overrides) if overrides else base
