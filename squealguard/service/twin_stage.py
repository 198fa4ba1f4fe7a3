"""The twin stage of the pipeline: operating point, twist, stress and damage per squeal event.

For every squeal event of a wheel it adds, when the event is confirmed, the
twin's view of the operating point (squeal and hub–rim mode, amplification),
and when the event closes:

- measured twist from the hub tangential accelerometer: the tone at the tracked squeal
  frequency (``line_amplitudes``: demodulated along the track, per 0.1 s bin, the broadband
  power beside it subtracted, so road-driven ringing of the hub–rim mode is not twist), the
  highest point of its robust local trend over the event (``robust_peak``: impacts left out);
  the band twist (``twin.twist.band_twist``) gives the damage and the track,
- predicted twist from the caliper accelerometer through the twin's mode shape
  and hub response (the virtual sensor), evaluated along the event in 0.1 s bins
  at the operating point of each bin (the twin's gain exact at a few bins and interpolated
  along the event's operating points between them, ``twin.operating_path``; bins with a steady brake pressure only, the
  caliper amplitude of a bin its median envelope, impact bins left out), the robust
  peak (``robust_peak``) of the plateau,
- their ratio as the twin's health check,
- spoke stress and Miner damage (rainflow on the measured stress history, or the
  predicted amplitude's cycles when no hub accelerometer exists),
- the damage under every S–N curve of the library (``damage_by_sn_curve``, ``twin.sn_library``), per spoke
  side: the static braking twist M_B/k_H adds to the pulling spokes' Goodman mean and is taken off the
  relieved ones; an event's ``damage`` is the pulling spokes' (``damage_by_spoke_side`` has both),
- the wheel's cumulative damage (the wheel's risk is ``squealguard.service.risk``, from the store),
- with a wheel geometry, its k_H next to the twin's (``k_h_geometry_over_twin``: a
  cross-check of the twin's hub–rim stiffness).
"""

from __future__ import annotations

import functools
import logging
import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
from scipy.fft import next_fast_len
from scipy.ndimage import median_filter

from squealguard.detectors.acoustics import max_spl_dba
from squealguard.detectors.base import sample_rate_problem
from squealguard.detectors.context import BrakeContext
from squealguard.detectors.events import (
    DAMAGE,
    DAMAGE_UNKNOWN_REASON,
    MODEL_VALIDITY,
    SPL_DBA,
    WHEEL_DAMAGE_KNOWN,
    WHEEL_DAMAGE_KNOWN_PART,
    WHEEL_DAMAGE_TOTAL,
    WHEEL_DAMAGE_UNKNOWN_EVENTS,
    Event,
)
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock
from squealguard.service.virtual_sensor import (
    TWIST_CONFIDENCE_FACTOR,
    TWIST_SOURCE_CALIBRATED,
    TWIST_SOURCE_MEASURED,
    TWIST_SOURCE_TWIN,
    VIRTUAL_SENSOR_DRIFT,
    drift_text,
    transfer_drift,
    virtual_hub_pieces,
)
from squealguard.service.wheel_config import DEFAULT_TWIN_PRESET, WheelConfig
from squealguard.twin import ParameterError, modal_analysis
from squealguard.twin.design import wheel_type_facts
from squealguard.twin.fatigue import (
    SPOKE_SIDES,
    CycleCount,
    SNCurve,
    braking_torque_n_m,
    damage_by_spoke_side,
    damage_from_stress,
    static_twist_rad,
)
from squealguard.twin.operating_path import values_along_path
from squealguard.twin.operating_point import operating_point
from squealguard.twin.sensors import twist_per_sensor_displacement
from squealguard.twin.sn_library import SN_CURVE_NAMES, sn_alternatives
from squealguard.twin.spokes import SpokeSet
from squealguard.twin.twist import band_envelope, band_twist, finite_samples
from squealguard.twin.validity import event_validity

log = logging.getLogger(__name__)

PRE_ROLL_S = 0.3
KEEP_S = 1.0
MAX_EVENT_BUFFER_S = 600.0
PREDICTION_BIN_S = 0.1
BAND_MARGIN_HZ = 20.0
STEADY_PRESSURE_RELATIVE = 0.1  # a prediction bin needs a steady pressure: peak-to-peak within 10 % + 0.2 bar
STEADY_PRESSURE_BAR = 0.2
EDGE_S = 0.1  # twist is evaluated from event start − EDGE_S to end + EDGE_S, as the truth's damage window
IMPACT_WINDOW_S = 0.25  # an envelope sample is an impact's when it stands IMPACT_RATIO × above the median of
IMPACT_RATIO = 1.5  # the IMPACT_WINDOW_S before it and the IMPACT_WINDOW_S after it alike
IMPACT_BIN_FRACTION = 0.5  # a bin more than half made of such samples is left out
TREND_HALF_BINS = 10  # robust_peak: a line through the 10 bins either side of each bin (2.1 s of 0.1 s bins)
TREND_SIGMA_PENALTY = 2.0  # robust_peak: each local fit less 2 of its standard errors
LINE_WINDOW_S = 0.2  # line_amplitudes: the analysis window of each 0.1 s bin (±10 Hz Hann main lobe)
LINE_HALF_WIDTH_HZ = 3.0  # the tone is looked for this close to the tracked frequency
LINE_NOISE_HZ = (12.0, 40.0)  # the noise beside the tone: offsets outside the main lobe, inside the hub mode
LINE_CHUNK_BINS = 64  # line_amplitudes transforms this many bins at a time
# the predicted twist's gain along an event (twin.operating_path): gradient steps of (pressure bar, speed km/h,
# temperature °C), the relative error accepted at each checked bin and the longest interval between checks
PREDICTED_GAIN_STEPS = np.array([0.05, 0.05, 0.1])
PREDICTED_GAIN_TOLERANCE = 1e-3
PREDICTED_GAIN_MAX_SPAN = 64


@dataclass
class _Segment:
    t0_ns: int
    rate: float
    chunks: list[np.ndarray]
    count: int = 0

    @property
    def end_ns(self) -> int:
        return self.t0_ns + round(self.count * NS_PER_S / self.rate)


class SignalBuffer:
    """Recent samples of one channel as contiguous segments (gaps split them)."""

    def __init__(self) -> None:
        self.segments: deque[_Segment] = deque()
        self._broken = True

    def feed(self, item: SampleBlock | Gap) -> None:
        if isinstance(item, Gap) or sample_rate_problem(item.sample_rate_hz) is not None:
            self._broken = True  # an unusable rate is a gap here (the detectors report the skipped span)
            return
        last = self.segments[-1] if self.segments else None
        if self._broken or last is None or last.rate != item.sample_rate_hz:
            last = _Segment(item.t0_ns, item.sample_rate_hz, [])
            self.segments.append(last)
            self._broken = False
        last.chunks.append(np.asarray(item.samples, dtype=float))
        last.count += item.n_samples

    def trim(self, keep_from_ns: int) -> None:
        while self.segments and self.segments[0].end_ns < keep_from_ns:
            self.segments.popleft()
        if not self.segments:
            return
        first = self.segments[0]
        while len(first.chunks) > 1:
            head = first.chunks[0].size
            head_end = first.t0_ns + round(head * NS_PER_S / first.rate)
            if head_end >= keep_from_ns:
                break
            first.chunks.pop(0)
            first.t0_ns = head_end
            first.count -= head

    def extract(self, start_ns: int, end_ns: int) -> list[tuple[int, float, np.ndarray]]:
        """Contiguous pieces (t0_ns, rate, samples) overlapping [start_ns, end_ns]."""
        out = []
        for seg in self.segments:
            if seg.end_ns <= start_ns or seg.t0_ns >= end_ns:
                continue
            samples = np.concatenate(seg.chunks) if len(seg.chunks) > 1 else seg.chunks[0]
            seg.chunks = [samples]
            i0 = max(0, math.floor((start_ns - seg.t0_ns) * seg.rate / NS_PER_S))
            i1 = min(seg.count, math.ceil((end_ns - seg.t0_ns) * seg.rate / NS_PER_S))
            if i1 - i0 > 8:
                out.append((seg.t0_ns + round(i0 * NS_PER_S / seg.rate), seg.rate, samples[i0:i1]))
        return out


def impact_mask(envelope: np.ndarray, rate: float) -> np.ndarray:
    """Samples of an envelope that an impact (a pothole ringing near the squeal frequency) lifted.

    A short-window outlier test: a sample is an impact's when the envelope stands more than
    ``IMPACT_RATIO`` × the squeal's level there, the larger of its medians over the ``IMPACT_WINDOW_S``
    before and after (in 1 ms steps). A squeal's onset and end are steps (one side is as high), a
    sweep through the hub–rim resonance is smooth over that time; an impact's ring-down is short.
    """
    step = max(1, round(0.001 * rate))
    count = envelope.size // step
    if count < 3:
        return np.zeros(envelope.size, dtype=bool)
    coarse = envelope[:count * step].reshape(count, step).mean(axis=1)
    half = max(1, round(IMPACT_WINDOW_S / 0.001) // 2)
    centred = median_filter(coarse, size=2 * half + 1, mode="nearest")
    index = np.arange(count)
    level = np.maximum(centred[np.maximum(index - half, 0)], centred[np.minimum(index + half, count - 1)])
    level = np.concatenate([np.repeat(level, step), np.full(envelope.size - count * step, level[-1])])
    return envelope > IMPACT_RATIO * level


def robust_peak(values: np.ndarray, half: int = TREND_HALF_BINS) -> float:
    """The highest point of a bin series' robust local trend (the squeal's steady part, transients left out).

    At every bin a straight line is fitted to the ``half`` bins either side (Theil–Sen: the median of the
    pairwise slopes, then the median of the detrended values), so a steady rise or fall (a squeal sweeping
    along the hub–rim mode's flank) is followed while up to a third of the window (an impact's ring-down,
    a noise burst) is ignored. Each fit counts less ``TREND_SIGMA_PENALTY`` standard errors of it (from the
    median absolute deviation of the window's residuals): on noisy bins the highest fit would otherwise be
    the luckiest noise, not the squeal's peak. The series' value is the highest of these. NaN: no bins.
    """
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size < 3:
        return float(np.median(a)) if a.size else math.nan
    best = -math.inf
    for i in range(a.size):
        j = np.arange(max(0, i - half), min(a.size, i + half + 1))
        v, x = a[j], (j - i).astype(float)
        p, q = np.triu_indices(j.size, 1)
        slope = float(np.median((v[q] - v[p]) / (x[q] - x[p])))
        residual = v - slope * x
        level = float(np.median(residual))
        # standard error of a median of n residuals: 1.25 × the MAD's σ estimate / √n
        error = 1.25 * 1.4826 * float(np.median(np.abs(residual - level))) / math.sqrt(j.size)
        best = max(best, level - TREND_SIGMA_PENALTY * error)
    return max(best, 0.0) if np.all(a >= 0) else best


@functools.lru_cache(maxsize=4)
def _line_basis(n: int, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The Hann window of ``n`` samples, and the bins of its 4× zero-padded transform near the tone: their
    offsets (Hz), which are the tone's (within ±LINE_HALF_WIDTH_HZ) and the matrix whose product with frames
    gives their windowed spectra at those bins. Only these bins are used, so one matrix product per chunk of
    frames replaces the whole transform (the same every event at a rate, hence cached)."""
    window = np.hanning(n + 1)[:-1]
    size = next_fast_len(4 * n)  # 4× zero padding: the tone's peak is found within a quarter bin
    k = np.arange(size)
    k = np.where(k < size - size // 2, k, k - size)  # signed bin numbers
    offset = np.abs(k * (rate / size))
    k = k[(offset <= LINE_HALF_WIDTH_HZ) | ((offset >= LINE_NOISE_HZ[0]) & (offset <= LINE_NOISE_HZ[1]))]
    signed = k * (rate / size)
    line = np.abs(signed) <= LINE_HALF_WIDTH_HZ
    # exp(-2πi k m / size), k m mod size in exact integers (phases within one turn)
    basis = window[:, None] * np.exp((-2j * np.pi / size) * (np.outer(np.arange(n), k) % size))
    for a in (window, signed, line, basis):
        a.flags.writeable = False
    return window, signed, line, basis


def line_amplitudes(samples: np.ndarray, rate: float, t0_s: float, track_hz: np.ndarray,
                    window_s: float = LINE_WINDOW_S, step_s: float = PREDICTION_BIN_S,
                    ringing: tuple[float, float] | None = None,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Amplitude of the tone following ``track_hz`` per bin, broadband content beside it subtracted.

    The signal is demodulated along the tracked frequency (``track_hz``: rows of time s, frequency Hz),
    so the tone sits near 0 Hz whatever its sweep; each bin's Hann window of ``window_s`` is transformed
    and the tone's power is the highest within ±``LINE_HALF_WIDTH_HZ`` (the track's residual error), less
    the power of the noise beside it: the median over offsets ``LINE_NOISE_HZ`` from the tone on both sides
    (÷ ln 2: the mean of exponentially distributed powers). Broadband ringing (road-driven ringing of the
    hub–rim mode, a second structural mode) is then not counted as the tone. With ``ringing`` (the hub–rim
    mode's f_H Hz and ζ) the noise beside the tone is taken as that mode's ringing and carried to the tone's
    frequency along its resonance curve f⁴ / ((f_H² − f²)² + (2ζ f_H f)²): a tone at the resonance sits on
    the ringing's peak, which the offsets beside it see only in part.

    Returns bin centre times (s), amplitudes (signal units) and the tracked frequency (Hz) at the centres.
    """
    x, _ = finite_samples(samples)
    n = round(window_s * rate)
    empty = np.empty(0)
    if x.size < n or n < 8 or track_hz.size == 0:
        return empty, empty, empty
    t = t0_s + np.arange(x.size) / rate
    order = np.argsort(track_hz[:, 0])
    f = np.interp(t, track_hz[order, 0], track_hz[order, 1])
    z = (x - x.mean()) * np.exp(-2j * np.pi * np.cumsum(f) / rate)
    window, signed, line, basis = _line_basis(n, rate)
    beside = ~line
    centres = np.arange(n // 2, x.size - n + n // 2 + 1, max(1, round(step_s * rate)))
    tone = np.empty(centres.size)
    for first in range(0, centres.size, LINE_CHUNK_BINS):  # a long event in chunks: bounded memory
        chunk = centres[first:first + LINE_CHUNK_BINS]
        frames = np.stack([z[c - n // 2:c - n // 2 + n] for c in chunk])
        power = np.abs(frames @ basis) ** 2
        peak = power[:, line].max(axis=1)
        if ringing is not None and ringing[0] > 0 and ringing[1] > 0:
            f_h, zeta = ringing
            freq = f[chunk][:, None] + signed[None, :]
            shape = freq**4 / ((f_h**2 - freq**2) ** 2 + (2 * zeta * f_h * freq) ** 2)
            scale = np.median(power[:, beside] / shape[:, beside], axis=1) / math.log(2)
            at = np.argmax(power[:, line], axis=1)
            tone[first:first + chunk.size] = peak - scale * shape[:, line][np.arange(chunk.size), at]
        else:
            tone[first:first + chunk.size] = peak - np.median(power[:, beside], axis=1) / math.log(2)
    amplitude = 2.0 * np.sqrt(np.maximum(tone, 0.0)) / window.sum()
    return t[centres], amplitude, f[centres]


def _bins(values: np.ndarray, step: int) -> list[np.ndarray]:
    """Consecutive bins of ``step`` samples (a last partial bin counts if at least half full, or if it is all)."""
    bins = [values[i:i + step] for i in range(0, values.size, step)]
    if len(bins) > 1 and bins[-1].size < step // 2:
        bins.pop()
    return bins


def _track_of(event: Event) -> np.ndarray:
    """The event's tracked squeal frequency (rows of time s, Hz); its median frequency when it has no track."""
    rows = event.data.get("frequency_track") or []
    track = np.asarray([r[:2] for r in rows if len(r) >= 2], dtype=float).reshape(-1, 2)
    track = track[np.all(np.isfinite(track), axis=1)]
    if track.size:
        return track
    return np.array([[event.start_ns / NS_PER_S, float(event.data["frequency_hz"])]])


class _SideTally:
    """An event's Miner damage per spoke side and S–N curve, summed over its pieces of rainflow counts."""

    def __init__(self, curves: dict[str, SNCurve], preload_pa: float, static_stress_pa: float) -> None:
        self.curves = curves
        self.preload_pa = preload_pa
        self.static_stress_pa = static_stress_pa
        self.by_side: dict[str, dict[str, float]] = {side: dict.fromkeys(curves, 0.0) for side in SPOKE_SIDES}

    def add(self, counted: CycleCount) -> None:
        """Cycles of the measured stress history (its pulling-side sign)."""
        for side, values in damage_by_spoke_side(counted, self.curves, self.preload_pa,
                                                 self.static_stress_pa).items():
            for name, value in values.items():
                self.by_side[side][name] += value

    def add_amplitude(self, amplitude_pa: float, cycles: float) -> None:
        """``cycles`` fully formed cycles of one amplitude around the static mean (no hub accelerometer)."""
        self.add(CycleCount(np.array([2.0 * amplitude_pa]), np.array([0.0]), np.array([cycles])))

    def damage(self, side: str, name: str = "nominal") -> float:
        return self.by_side[side][name]


@dataclass
class _Virtual:
    """An event through the calibrated virtual sensor (``TwinStage._calibrated``)."""

    twist_rad: float
    damage: float | None  # the upper bound
    cycles: float
    track: list
    tally: _SideTally  # the upper bound's, for the S–N alternatives and spoke sides
    values: dict[str, object]
    method: str


class WheelLife:
    """A wheel's cumulative damage over a run: the stored damage before it plus the run's events.

    The one place that turns an event's damage into the wheel's running total (the twin stage
    while running, the batch coordinator afterwards). Remaining life and risk level are not an
    event's: they are the wheel's, from the store (``squealguard.service.risk.wheel_risk``).

    An unknown damage (None: no geometry, no data …) is never counted as 0: the life keeps the known
    part and the number of events whose damage is unknown, with their reasons; the total is then
    None (``damage_known`` False), and the known part is a lower bound (docs/unknowns.md).
    """

    def __init__(self, prior_damage: float = 0.0, prior_unknown_events: int = 0) -> None:
        self.prior_damage = prior_damage
        self.prior_unknown_events = prior_unknown_events
        self.run_damage = 0.0
        self.run_unknown_events = 0
        self.unknown_reasons: Counter[str] = Counter()  # this run's reasons, with their counts

    @property
    def known_total(self) -> float:
        """The known part of the wheel's cumulative damage (all of it when ``damage_known``)."""
        return self.prior_damage + self.run_damage

    @property
    def unknown_events(self) -> int:
        """Squeal events of the wheel (stored before and in this run) whose damage is unknown."""
        return self.prior_unknown_events + self.run_unknown_events

    @property
    def damage_known(self) -> bool:
        return self.unknown_events == 0

    @property
    def total(self) -> float | None:
        """The wheel's cumulative damage; None when some of it is unknown (see ``known_total``)."""
        return self.known_total if self.damage_known else None

    @property
    def run_total(self) -> float | None:
        """This run's damage; None when an event of this run has an unknown damage."""
        return self.run_damage if self.run_unknown_events == 0 else None

    def facts(self) -> dict[str, object]:
        """What is known of the wheel's damage (for the state, the summaries and the risk rule)."""
        return {"damage_known": self.damage_known, "cumulative_damage": self.total,
                "cumulative_damage_known_part": self.known_total, "damage_unknown_events": self.unknown_events,
                "damage_this_run": self.run_total, "damage_this_run_known_part": self.run_damage,
                "damage_this_run_unknown_events": self.run_unknown_events,
                "damage_unknown_reasons": dict(self.unknown_reasons)}

    def add(self, damage: float | None, duration_s: float, unknown_reason: str | None = None) -> dict[str, object]:
        """Count one closed event's damage; the event's ``wheel_damage_total`` and what is known of it.

        ``duration_s`` is the event's squeal time (kept in the signature for the callers).
        """
        if damage is None:
            self.run_unknown_events += 1
            self.unknown_reasons[unknown_reason or "damage not computed"] += 1
        else:
            self.run_damage += damage
        return {WHEEL_DAMAGE_TOTAL: self.total, WHEEL_DAMAGE_KNOWN: self.damage_known,
                WHEEL_DAMAGE_KNOWN_PART: self.known_total, WHEEL_DAMAGE_UNKNOWN_EVENTS: self.unknown_events}


class TwinStage:
    """Twist, stress and damage for one wheel's squeal events."""

    def __init__(self, config: WheelConfig, context: BrakeContext, prior_damage: float = 0.0) -> None:
        self.config = config
        self.context = context
        self.life = WheelLife(prior_damage)
        self.hub = SignalBuffer()
        self.caliper = SignalBuffer()
        self.microphone = SignalBuffer()  # sound pressure (Pa): the event's L_AFmax
        self._hub_seen = False  # a hub accelerometer block came in this run
        self._open: dict[str, int] = {}
        self._latest_ns = 0
        self.latest_operating_point: dict[str, float] | None = None

    @property
    def latest_ns(self) -> int:
        """End of the latest accelerometer block seen (0 before the first)."""
        return self._latest_ns

    def recent_samples(self, role: str, start_ns: int, end_ns: int) -> list[tuple[int, float, np.ndarray]]:
        """Buffered samples of the ``hub_accel`` or ``caliper_accel`` channel over [start_ns, end_ns].

        Contiguous pieces (t0_ns, rate, samples); empty for another role or what is no longer kept.
        """
        buffer = {"hub_accel": self.hub, "caliper_accel": self.caliper}.get(role)
        return [] if buffer is None else buffer.extract(start_ns, end_ns)

    @property
    def wheel_damage_total(self) -> float | None:
        """The wheel's cumulative damage (None when some of it is unknown; ``life`` has the known part)."""
        return self.life.total

    @property
    def run_damage(self) -> float | None:
        """This run's damage (None when an event's damage is unknown; ``life`` has the known part)."""
        return self.life.run_total

    def feed(self, item: SampleBlock | Gap) -> None:
        role = item.channel.partition("/")[2]
        buffer = {"hub_accel": self.hub, "caliper_accel": self.caliper, "microphone": self.microphone}.get(role)
        if buffer is None:
            return
        buffer.feed(item)
        if isinstance(item, SampleBlock) and sample_rate_problem(item.sample_rate_hz) is None:
            self._hub_seen = self._hub_seen or buffer is self.hub
            if buffer is not self.microphone:
                self._latest_ns = max(self._latest_ns, item.end_ns)
            oldest_needed = min([*self._open.values(), self._latest_ns - round(KEEP_S * NS_PER_S)])
            oldest_needed = max(oldest_needed - round(PRE_ROLL_S * NS_PER_S),
                                self._latest_ns - round(MAX_EVENT_BUFFER_S * NS_PER_S))
            buffer.trim(oldest_needed)

    # -- operating point ------------------------------------------------------
    def _params_at(self, pressure_bar: float | None, speed_kmh: float | None, temperature_c: float | None):
        if pressure_bar is None or speed_kmh is None:
            return None
        temperature = self.config.installation.reference_temperature_c if temperature_c is None else temperature_c
        try:
            return operating_point(self.config.twin, self.config.installation, pressure_bar, speed_kmh, temperature)
        except ParameterError:
            return None

    def _context_at(self, t_ns: int) -> tuple[float | None, float | None, float | None]:
        return (self.context.value_at("brake_pressure", t_ns), self.context.value_at("wheel_speed", t_ns),
                self.context.value_at("disc_temperature", t_ns))

    def operating_point_now(self) -> dict[str, float] | None:
        """The twin at the latest brake state (for the state query and Rerun)."""
        pressure, speed, temperature = self._context_at(self._latest_ns)
        params = self._params_at(pressure, speed, temperature)
        if params is None:
            return {"brake_pressure_bar": pressure, "wheel_speed_kmh": speed, "disc_temperature_c": temperature,
                    "braking": False}
        try:
            modal = modal_analysis(params, self.config.hub_row)
        except ParameterError:
            return {"brake_pressure_bar": pressure, "wheel_speed_kmh": speed, "disc_temperature_c": temperature,
                    "braking": None}
        mode = modal.critical_mode
        self.latest_operating_point = {
            "brake_pressure_bar": pressure, "wheel_speed_kmh": speed, "disc_temperature_c": temperature,
            "braking": True, "n0_n": params.n0, "omega_r_rad_per_s": params.omega_r, "mu": params.mu,
            "k3_n_per_m": params.k3, "twin_squeal_frequency_hz": mode.frequency_hz,
            "twin_growth_rate_per_s": mode.growth_rate_per_s, "twin_unstable": mode.is_unstable,
            "hub_frequency_hz": modal.hub_mode.natural_frequency_hz,
        }
        return self.latest_operating_point

    # -- events ---------------------------------------------------------------
    def on_open(self, event: Event) -> Event:
        if event.kind != "squeal":
            return event
        self._open[event.event_id] = event.start_ns
        params = self._params_at(event.data.get("pressure_mean_bar"), event.data.get("speed_mean_kmh"),
                                 event.data.get("temperature_mean_c"))
        if params is None:
            return event.with_data("twin: no operating point (pressure or speed unknown)", twin_unstable=None)
        try:
            modal = modal_analysis(params, self.config.hub_row)
            mode = modal.critical_mode
            response = modal.hub_response(mode)
        except ParameterError as exc:  # the twin has no answer at this operating point: unknown, said why
            return event.with_data(f"twin: {exc}", twin_unstable=None)
        return event.with_data(
            f"twin: operating point N0 {params.n0:.0f} N, Ω_R {params.omega_r:.3g} rad/s, μ {params.mu:.3g}, "
            f"hub row {self.config.hub_row}",
            twin_squeal_frequency_hz=mode.frequency_hz, twin_growth_rate_per_s=mode.growth_rate_per_s,
            twin_unstable=mode.is_unstable, twin_amplification=response.amplification, hub_row=self.config.hub_row,
        )

    def on_close(self, event: Event) -> Event:
        if event.kind != "squeal":
            return event
        self._open.pop(event.event_id, None)
        start, end = event.start_ns - round(EDGE_S * NS_PER_S), event.end_ns + round(EDGE_S * NS_PER_S)
        f_lo = float(event.data.get("frequency_min_hz", event.data["frequency_hz"])) - BAND_MARGIN_HZ
        f_hi = float(event.data.get("frequency_max_hz", event.data["frequency_hz"])) + BAND_MARGIN_HZ
        values: dict[str, object] = {"wheel_id": self.config.wheel_id}
        # the wheel's type and design, for the fleet's design advice (docs/design-advice.md)
        values.update(wheel_type_facts(self.config.twin, self.config.geometry, self.config.preload_pa,
                                       self.config.sn_curve))
        notes: list[str] = []
        stress_per_rad, stress_source = self.config.stress_per_rad
        static_stress = self._static_braking_stress(event, stress_per_rad, values, notes)
        by_curve = _SideTally(sn_alternatives(self.config.sn_curve), self.config.preload_pa, static_stress)
        measured, damage, cycles, track = self._measured(start, end, (f_lo, f_hi), stress_per_rad, notes, by_curve,
                                                         frequency_track=_track_of(event),
                                                         ringing=self._hub_ringing(event))
        predicted_why: list[str] = []  # why there is no predicted twist
        predicted = self._predicted(event, start, end, (f_lo, f_hi), notes, predicted_why)
        virtual = None if measured is not None else self._calibrated(event, start, end, (f_lo, f_hi), stress_per_rad,
                                                                       static_stress, notes)
        if measured is not None and self.config.calibration is not None:  # both: does the calibration still hold?
            drift = transfer_drift(self.config.calibration, self.caliper.extract(start, end),
                                   self.hub.extract(start, end), self.config.hub_accel_radius_m, (f_lo, f_hi))
            values[VIRTUAL_SENSOR_DRIFT] = drift
            notes.append(drift_text(drift))
            if drift["drift"]:
                log.warning("%s: %s", event.wheel, drift_text(drift))
        if virtual is not None:  # no hub channel, a calibration: twist, stress and damage through it
            values.update(virtual.values, twist_twin_rad=predicted)
            predicted, damage, cycles, track, by_curve = virtual.twist_rad, virtual.damage, virtual.cycles, \
                virtual.track, virtual.tally
        values["twist_source"] = (TWIST_SOURCE_MEASURED if measured is not None else TWIST_SOURCE_CALIBRATED
                                  if virtual is not None else TWIST_SOURCE_TWIN if predicted is not None else None)
        values["twist_measured_rad"] = measured
        values["twist_predicted_rad"] = predicted
        if track:
            values["twist_track"] = track
        if measured is not None and predicted:
            ratio = measured / predicted
            factor = self.config.twin_health_factor
            values["twist_ratio"] = ratio
            values["twin_health"] = "ok" if 1 / factor <= ratio <= factor else "disagrees"
            if values["twin_health"] == "disagrees":
                log.warning("%s: twin disagrees with the hub accelerometer: measured/predicted twist %.2f "
                            "(threshold ×%g)", event.wheel, ratio, factor)
        else:
            values["twin_health"] = "unavailable"
        twist = measured if measured is not None else predicted
        unknown_reason = None
        uncalibrated = self._virtual_sensor_uncalibrated() if measured is None else None
        if stress_per_rad is None:
            notes.append(f"no stress or damage: spoke stress per radian {stress_source}")
            values.update(stress_amplitude_pa=None, damage=None)
            unknown_reason = (f"no wheel geometry or stress calibration for wheel {event.wheel} (give "
                              f"[wheel.{event.wheel}.geometry] or stress_per_rad_pa in --config)")
        elif twist is None or (measured is None and uncalibrated):
            hub = self._hub_missing(start, end, notes)
            sensor = uncalibrated or f"no predicted twist ({'; '.join(predicted_why) or 'no caliper data'})"
            unknown_reason = f"{hub} and {sensor}"
            values.update(stress_per_rad_source=stress_source, stress_per_rad_pa=stress_per_rad,
                          stress_amplitude_pa=None, damage=None, damage_by_sn_curve=None, cycles=None)
        else:
            values["stress_per_rad_source"] = stress_source
            values["stress_per_rad_pa"] = stress_per_rad
            values["stress_amplitude_pa"] = None if twist is None else stress_per_rad * twist
            if damage is None and twist is not None:
                # no hub accelerometer: cycles of the predicted amplitude at the squeal frequency
                cycles = float(event.data["frequency_hz"]) * (event.end_ns - event.start_ns) / NS_PER_S
                damage = self.config.sn_curve.damage(stress_per_rad * twist, self.config.preload_pa, cycles)
                by_curve.add_amplitude(stress_per_rad * twist, cycles)
                values["damage_method"] = "predicted amplitude × cycles (no hub accelerometer)"
            elif damage is not None:
                values["damage_method"] = "rainflow on the measured stress history (Goodman, Basquin, Miner)"
            if damage is not None:  # the pulling spokes' (the static braking stress raises their mean)
                damage = by_curve.damage("pulling")
                values["damage_by_spoke_side"] = {side: by_curve.damage(side) for side in SPOKE_SIDES}
            values["damage"] = damage
            values["damage_by_sn_curve"] = (None if damage is None
                                            else {name: by_curve.damage("pulling", name) for name in SN_CURVE_NAMES})
            values["cycles"] = cycles
        if virtual is not None and values.get(DAMAGE) is not None:
            values["damage_method"] = virtual.method
        if values.get(DAMAGE) is None:
            values[DAMAGE_UNKNOWN_REASON] = unknown_reason or "damage not computed"
        values.update(self.life.add(values.get(DAMAGE), (event.end_ns - event.start_ns) / NS_PER_S,
                                    values.get(DAMAGE_UNKNOWN_REASON)))
        geometry = self.config.geometry
        if geometry is not None:  # cross-check: the twin's hub–rim stiffness against the spoke geometry's
            values["k_h_geometry_n_m_per_rad"] = geometry.k_h_n_m_per_rad
            values["k_h_twin_n_m_per_rad"] = self.config.twin.k_h
            values["k_h_geometry_over_twin"] = geometry.k_h_n_m_per_rad / self.config.twin.k_h
            spokes = SpokeSet(geometry)  # with the spokes' own inertia (twin.spokes, docs/physics.md)
            values["k_h_geometry_effective_n_m_per_rad"] = spokes.effective_k_h(self.config.twin.phi)
            values["k_h_geometry_effective_over_twin"] = (values["k_h_geometry_effective_n_m_per_rad"]
                                                          / self.config.twin.k_h)
            values["hub_frequency_spoke_inertia_hz"] = spokes.hub_rim_frequency_hz(self.config.twin.phi)
        values[MODEL_VALIDITY] = self._validity(event, twist, notes)
        if notes:
            values["twin_notes"] = notes
        sound = self.microphone.extract(event.start_ns, event.end_ns)
        if sound:  # a calibrated microphone (Pa): the event's L_AFmax against the J2521 criterion
            values[SPL_DBA] = max_spl_dba([(rate, samples) for _, rate, samples in sound])
        return event.with_data("twin stage: twist, stress, damage", **values)

    def _measured(self, start: int, end: int, band: tuple[float, float], stress_per_rad: float | None,
                  notes: list[str], by_curve: _SideTally | None = None,
                  frequency_track: np.ndarray | None = None, pieces: list | None = None,
                  ringing: tuple[float, float] | None = None,
                  ) -> tuple[float | None, float | None, float, list]:
        """Measured twist (rule 5: the tone at the tracked squeal frequency, broadband ringing beside it
        subtracted, the robust peak of its steady part), damage and cycles from the band twist, the track."""
        pieces = self.hub.extract(start, end) if pieces is None else pieces  # given: the virtual sensor's
        if not pieces:
            notes.append("no hub accelerometer samples: twist only predicted")
            return None, None, 0.0, []
        amplitude = 0.0
        damage = 0.0 if stress_per_rad is not None else None
        cycles = 0.0
        track: list[list[float]] = []
        usable_ns = 0
        tone: list[np.ndarray] = []  # per-bin twist of the tone at the squeal frequency, all pieces
        steady = (start + round(EDGE_S * NS_PER_S), end - round(EDGE_S * NS_PER_S))  # the event itself
        for t0_ns, rate, samples in pieces:
            if band[1] >= rate / 2:
                notes.append(f"hub accelerometer at {rate:g} Hz cannot carry {band[1]:g} Hz")
                continue
            usable_ns += round(np.count_nonzero(np.isfinite(samples)) * NS_PER_S / rate)  # NaN: not measured
            history = band_twist(samples, rate, self.config.hub_accel_radius_m, (max(band[0], 1.0), band[1]),
                                 t0_s=t0_ns / NS_PER_S)
            margin = min(round(0.05 * rate), history.envelope_rad.size // 4)
            inner = history.envelope_rad[margin:history.envelope_rad.size - margin]
            step = max(1, round(PREDICTION_BIN_S * rate))
            if frequency_track is not None:
                i0 = max(0, math.ceil((steady[0] - t0_ns) * rate / NS_PER_S))
                i1 = min(samples.size, math.floor((steady[1] - t0_ns) * rate / NS_PER_S))
                _, accel, f_hz = line_amplitudes(samples[i0:max(i0, i1)], rate, t0_ns / NS_PER_S + i0 / rate,
                                                 frequency_track, ringing=ringing)
                if accel.size:  # hub tangential acceleration a = r_a q̈_H: |q_H| = |a| / (r_a ω²)
                    tone.append(accel / (self.config.hub_accel_radius_m * (2 * np.pi * f_hz) ** 2))
            if inner.size:
                hits = impact_mask(inner, rate)
                kept = [float(np.median(chunk[~hit])) for chunk, hit in zip(_bins(inner, step), _bins(hits, step),
                                                                            strict=True)
                        if hit.mean() <= IMPACT_BIN_FRACTION]
                if any(hit.mean() > 0.05 for hit in _bins(hits, step)):
                    notes.append("measured twist: an impact's ring-down left out")
                if kept:
                    amplitude = max(amplitude, max(kept))
            for i in range(0, history.envelope_rad.size, step):
                track.append([(t0_ns + round(i * NS_PER_S / rate)) / NS_PER_S,
                              float(history.envelope_rad[i:i + step].max())])
            if stress_per_rad is not None:
                piece_damage, counted = damage_from_stress(stress_per_rad * history.twist_rad,
                                                           self.config.sn_curve, self.config.preload_pa)
                damage += piece_damage
                cycles += counted.cycles
                if by_curve is not None:
                    by_curve.add(counted)
        if not usable_ns:  # no piece could carry the band: nothing measured (not a twist of 0)
            return None, None, 0.0, []
        if tone:  # else the event is shorter than one line window: the envelope bins' highest median
            amplitude = robust_peak(np.concatenate(tone))
        if len(pieces) > 1:
            notes.append(f"hub accelerometer interrupted: twist from {len(pieces)} pieces")
        coverage = usable_ns / max(1, end - start)
        if coverage < 0.95:
            notes.append(f"hub accelerometer covers {coverage:.0%} of the event: its damage counts that part only")
        return amplitude, damage, cycles, track

    def _static_braking_stress(self, event: Event, stress_per_rad: float | None, values: dict[str, object],
                               notes: list[str]) -> float:
        """The static spoke stress of the braking torque at the event's mean brake state (Pa; 0 when unknown).

        M_B = 2 μ N0 r at the event's mean pressure, speed and temperature, twist M_B / k_H (the twin's),
        stress = stress per radian × twist: it raises the pulling spokes' mean and lowers the relieved ones'.
        """
        if stress_per_rad is None:
            return 0.0
        params = self._params_at(event.data.get("pressure_mean_bar"), event.data.get("speed_mean_kmh"),
                                 event.data.get("temperature_mean_c"))
        if params is None:
            notes.append("static braking twist unknown (no brake pressure or speed): Goodman mean from the spoke "
                         "preload alone, the pulling spokes' damage is underestimated")
            values.update(braking_torque_n_m=None, static_twist_rad=None, static_stress_pa=None)
            return 0.0
        torque = braking_torque_n_m(params.mu, params.n0, params.r)
        twist = static_twist_rad(torque, self.config.twin.k_h)
        values.update(braking_torque_n_m=torque, static_twist_rad=twist, static_stress_pa=stress_per_rad * twist)
        return stress_per_rad * twist

    def _validity(self, event: Event, twist: float | None, notes: list[str]) -> dict[str, object] | None:
        """The linear twin's assumptions at the event's mean operating point (``twin.validity``; None: unknown)."""
        params = self._params_at(event.data.get("pressure_mean_bar"), event.data.get("speed_mean_kmh"),
                                 event.data.get("temperature_mean_c"))
        if params is None:
            return None
        try:
            validity = event_validity(modal_analysis(params, self.config.hub_row), twist,
                                      float(event.data["frequency_hz"]))
        except ParameterError:
            return None
        for flag in validity.flags:
            notes.append(f"model validity: {flag}")
            log.warning("%s: %s", event.wheel, flag)
        return validity.as_dict()

    def _calibrated(self, event: Event, start: int, end: int, band: tuple[float, float],
                    stress_per_rad: float | None, static_stress: object, notes: list[str]) -> _Virtual | None:
        """Twist, stress and damage through the wheel's calibrated virtual sensor (None: no calibration or it
        does not cover the squeal; the twin-only prediction stands). The caliper pieces become a virtual hub
        acceleration (``service.virtual_sensor``) run through the measured path; the damage is the upper bound
        (gain + ``TWIST_CONFIDENCE_FACTOR`` standard errors), the central and lower values beside it."""
        calibration = self.config.calibration
        if calibration is None:
            return None
        hub = virtual_hub_pieces(calibration, self.caliper.extract(start, end), band)
        if hub.problem is not None:
            notes.append(f"calibrated virtual sensor: {hub.problem}: twin-only prediction")
            return None
        spread = TWIST_CONFIDENCE_FACTOR * hub.relative_error
        runs = {}
        for label, factor in (("low", max(0.0, 1.0 - spread)), ("central", 1.0), ("high", 1.0 + spread)):
            tally = _SideTally(sn_alternatives(self.config.sn_curve), self.config.preload_pa, static_stress)
            runs[label] = (*self._measured(start, end, band, stress_per_rad, [], tally,
                                           frequency_track=_track_of(event), pieces=hub.scaled(factor)), tally)
        twist, _, cycles, track, _ = runs["central"]
        if twist is None:
            notes.append("calibrated virtual sensor: no twist from the caliper: twin-only prediction")
            return None
        damages = {label: None if run[1] is None else run[4].damage("pulling") for label, run in runs.items()}
        values = {"twist_interval_rad": [runs["low"][0], runs["high"][0]],
                  "twist_relative_error": hub.relative_error, "virtual_sensor_coverage": hub.coverage,
                  "virtual_sensor_calibration": calibration.path,
                  "damage_central": damages["central"],
                  "damage_interval": None if damages["central"] is None else [damages["low"], damages["high"]]}
        learnt = "" if calibration.accepted_for is None else f", learnt on wheel {calibration.wheel_id}"
        notes.append(f"twist predicted by the calibrated virtual sensor ({calibration.path}{learnt}): ±{spread:.1%} "
                     f"(±{TWIST_CONFIDENCE_FACTOR:g} standard errors); damage given as its upper bound")
        high = runs["high"]
        return _Virtual(float(twist), high[1], cycles, track, high[4], values,
                        "calibrated virtual sensor: rainflow on the predicted stress history, upper bound of the "
                        f"calibration (+{TWIST_CONFIDENCE_FACTOR:g} standard errors; damage_interval has both)")

    def _hub_ringing(self, event: Event) -> tuple[float, float] | None:
        """The twin's hub–rim mode (f_H Hz, ζ) at the event's operating point: the shape of the road-driven
        ringing that the measured twist leaves out (None: no operating point)."""
        params = self._params_at(event.data.get("pressure_mean_bar"), event.data.get("speed_mean_kmh"),
                                 event.data.get("temperature_mean_c"))
        if params is None:
            return None
        try:
            hub = modal_analysis(params, self.config.hub_row).hub_mode
        except ParameterError:
            return None
        return hub.natural_frequency_hz, hub.damping_ratio

    def _hub_missing(self, start: int, end: int, notes: list[str]) -> str:
        """Why the event has no measured twist, in words."""
        if not self._hub_seen:
            return "no hub accelerometer data"
        if not self.hub.extract(start, end):
            return "no hub accelerometer data in the event window"
        return next((n for n in notes if n.startswith("hub accelerometer at ")), "no usable hub accelerometer data")

    def _virtual_sensor_uncalibrated(self) -> str | None:
        """Why the twin's predicted twist cannot stand in for the hub accelerometer (None: it can).

        The virtual sensor is calibrated when the twin was described for this wheel (configuration or
        recording metadata) or a hub accelerometer of this run has confirmed it.
        """
        sources = self.config.sources
        if self.config.calibration is not None:  # a calibration learnt from a drive with both sensors
            return None
        if sources.get("twin", "default") != "default" or sources.get("twin_preset", "default") != "default":
            return None
        if self._hub_seen:  # the twin health check of this run's events had the hub to compare with
            return None
        return (f"the virtual sensor is not calibrated (the twin is the default {DEFAULT_TWIN_PRESET} "
                "preset, not described for this wheel)")

    def _unsteadiness(self, start_ns: int, end_ns: int) -> float:
        """Brake pressure peak-to-peak over a bin in units of 10 % + 0.2 bar (≤ 1: one operating point fits it).

        While the pressure ramps (application, release) the twin's hub gain changes steeply within a bin.
        """
        pressure = self.context.values("brake_pressure", start_ns, end_ns)
        if pressure.size < 2:
            return 0.0
        return float(np.ptp(pressure)) / (STEADY_PRESSURE_RELATIVE * float(np.mean(np.abs(pressure)))
                                          + STEADY_PRESSURE_BAR)

    def _twist_per_caliper_accel(self, point: np.ndarray) -> float:
        """The twin's predicted twist per caliper acceleration (rad per m/s²) at an operating point
        (pressure bar, speed km/h, temperature °C; NaN: unknown); NaN where the twin has no answer."""
        state = tuple(None if not math.isfinite(v) else float(v) for v in point)
        params = self._params_at(*state)
        if params is None:
            return math.nan
        try:
            modal = modal_analysis(params, self.config.hub_row)
            response = modal.hub_response(modal.critical_mode)
            shape = modal.critical_mode.shape
            per_displacement = abs(twist_per_sensor_displacement(  # the sensor model's row (twin.sensors)
                self.config.caliper_sensor, params, shape / shape[0], response.q_h_per_unit_q1))
        except ParameterError:  # no twin answer at this operating point: no prediction here
            return math.nan
        return per_displacement / modal.critical_mode.angular_frequency_rad_per_s**2

    def _predicted(self, event: Event, start: int, end: int, band: tuple[float, float],
                   notes: list[str], why: list[str] | None = None) -> float | None:
        """The twin-only predicted twist: each 0.1 s bin's caliper amplitude times the twin's gain at the bin's
        operating point, the robust peak of the squeal's steady plateau.

        Which bins count (steady pressure, the plateau within 3 dB of the loudest) does not depend on the gain,
        so the gain is found for those bins only, along the event's path of operating points
        (``twin.operating_path``: exact modal analyses at a few anchors with their gradients, cubic Hermite in
        between, checked within ``PREDICTED_GAIN_TOLERANCE``) instead of one modal analysis per bin.
        """
        why = [] if why is None else why
        pieces = self.caliper.extract(start, end)
        if not pieces:
            notes.append("no caliper accelerometer samples: no predicted twist")
            why.append("no caliper accelerometer data in the event window")
            return None
        # per bin: caliper amplitude, unsteadiness, operating point (pressure, speed, temperature; NaN: unknown)
        amplitudes: list[float] = []
        unsteadiness: list[float] = []
        points: list[tuple[float, float, float]] = []
        impacted = False
        for t0_ns, rate, samples in pieces:
            if band[1] >= rate / 2:
                continue
            acceleration_envelope = band_envelope(samples, rate, (max(band[0], 1.0), band[1]))
            step = max(1, round(PREDICTION_BIN_S * rate))
            margin = min(round(0.05 * rate), acceleration_envelope.size // 4)
            impacts = impact_mask(acceleration_envelope, rate)
            for i in range(margin, acceleration_envelope.size - margin, step):
                t_ns = t0_ns + round((i + step / 2) * NS_PER_S / rate)
                if not start <= t_ns <= end:
                    continue
                state = self._context_at(t_ns)  # without pressure or speed: no operating point, no prediction
                chunk, hit = acceleration_envelope[i:i + step], impacts[i:i + step]
                impacted = impacted or (hit.mean() > 0.05 and None not in state[:2])
                if hit.mean() > IMPACT_BIN_FRACTION:
                    continue
                half_ns = round(step / 2 * NS_PER_S / rate)
                unsteadiness.append(self._unsteadiness(t_ns - half_ns, t_ns + half_ns))
                amplitudes.append(float(np.median(chunk[~hit])))
                points.append(tuple(math.nan if v is None else v for v in state))
        if impacted:
            notes.append("predicted twist: an impact's ring-down left out")
        amplitude = np.asarray(amplitudes)
        steadiness = np.asarray(unsteadiness)
        usable = np.ones(amplitude.size, dtype=bool)  # bins with an operating point the twin answers at
        gains = np.full(amplitude.size, np.nan)
        chosen = np.zeros(amplitude.size, dtype=bool)
        while np.any(usable):
            steadiest = float(steadiness[usable].min())
            # the squeal's plateau: bins within 3 dB of the loudest (the onset and decay, at operating points
            # still changing with the pressure, say little and can mislead near resonance)
            chosen = usable & (steadiness <= max(1.0, steadiest))
            chosen &= amplitude >= amplitude[chosen].max() / math.sqrt(2)
            index = np.flatnonzero(chosen & ~np.isfinite(gains))
            if index.size:
                found = values_along_path(np.asarray(points)[index], self._twist_per_caliper_accel,
                                          PREDICTED_GAIN_STEPS, PREDICTED_GAIN_TOLERANCE, PREDICTED_GAIN_MAX_SPAN)
                gains[index] = found.values
            missing = chosen & ~np.isfinite(gains)
            if not np.any(missing):
                break
            usable &= ~missing  # the twin has no answer there: choose again without those bins
        if not np.any(usable):
            if all(band[1] >= rate / 2 for _, rate, _ in pieces):
                why.append(f"the caliper accelerometer cannot carry {band[1]:g} Hz")
            else:
                why.append("no operating point (brake pressure or wheel speed unknown)")
            return None
        if float(steadiness[usable].min()) > 1.0:
            notes.append("brake pressure never steady during the event: predicted twist from the steadiest 0.1 s")
        # the robust peak of the plateau, as of the measured twist (a squeal sweeping off the hub–rim mode twists
        # most at one end of its plateau; an impact's ring-down that the mask left partly in is an outlier of the
        # local trend)
        return robust_peak(gains[chosen] * amplitude[chosen])
