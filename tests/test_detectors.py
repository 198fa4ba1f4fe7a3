"""Squeal detector, hub-mode identification and resonance on synthetic signals with known truth."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss
from squealguard.detectors.context import BrakeContext
from squealguard.detectors.events import Event
from squealguard.detectors.hub_mode import HubModeConfig, HubModeEstimate, HubModeIdentifier
from squealguard.detectors.resonance import ResonanceDetector
from squealguard.detectors.squeal import DetectorConfigError, SquealDetector, configure
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock
from squealguard.twin import modal_analysis, preset
from squealguard.twin.resonance import assess_resonance

FS = 25600.0
T0_NS = 1_780_000_000 * NS_PER_S
CHANNEL = "front/caliper_accel"


def blocks(x: np.ndarray, size: int, channel: str = CHANNEL, fs: float = FS, t0_ns: int = T0_NS):
    for seq, i in enumerate(range(0, x.size, size)):
        yield SampleBlock(channel, "m/s^2", t0_ns + round(i * NS_PER_S / fs), fs, x[i:i + size], seq)


def run(detector: SquealDetector, items) -> list[Event]:
    events: list[Event] = []
    for item in items:
        events += detector.feed(item)
    return events + detector.flush()


def closed(events: list[Event]) -> list[Event]:
    return [e for e in events if not e.is_open]


def tone(t: np.ndarray, f: float, amplitude: float, start: float, stop: float) -> np.ndarray:
    return amplitude * ((t >= start) & (t < stop)) * np.sin(2 * np.pi * f * t)


@pytest.fixture
def two_tones() -> np.ndarray:
    rng = np.random.default_rng(1)
    t = np.arange(int(FS * 6)) / FS
    return rng.normal(0, 2.0, t.size) + tone(t, 1555.3, 50, 1.0, 3.0) + tone(t, 3211.7, 20, 2.0, 4.5)


def test_two_simultaneous_tones_are_two_events_with_right_frequency_level_and_times(two_tones):
    events = closed(run(SquealDetector(CHANNEL, configure("bicycle")), blocks(two_tones, 1024)))
    assert len(events) == 2
    low, high = sorted(events, key=lambda e: e.data["frequency_hz"])
    assert low.data["frequency_hz"] == pytest.approx(1555.3, rel=2e-4)
    assert high.data["frequency_hz"] == pytest.approx(3211.7, rel=2e-4)
    assert low.data["level_db"] == pytest.approx(20 * np.log10(50 / np.sqrt(2)), abs=0.5)
    assert high.data["level_db"] == pytest.approx(20 * np.log10(20 / np.sqrt(2)), abs=0.5)
    for event, (start, stop) in ((low, (1.0, 3.0)), (high, (2.0, 4.5))):
        assert (event.start_ns - T0_NS) / NS_PER_S == pytest.approx(start, abs=0.04)
        assert (event.end_ns - T0_NS) / NS_PER_S == pytest.approx(stop, abs=0.1)


def test_open_event_is_announced_before_the_squeal_ends(two_tones):
    detector = SquealDetector(CHANNEL, configure("bicycle"))
    for block in blocks(two_tones, 1024):
        events = detector.feed(block)
        if events:
            assert events[0].is_open
            assert (block.end_ns - T0_NS) / NS_PER_S < 1.2  # within 200 ms of the 1.0 s onset
            break
    else:
        pytest.fail("no event announced")


@pytest.mark.parametrize("size", [1, 333, 1024, 4096, 10**7])
def test_same_events_whatever_the_block_size(two_tones, size):
    reference = closed(run(SquealDetector(CHANNEL, configure("bicycle")), blocks(two_tones, 1024)))
    if size == 1:
        two_tones = two_tones[: int(FS * 1.5)]  # one sample per block is slow: a shorter signal
        reference = [e for e in run(SquealDetector(CHANNEL, configure("bicycle")), blocks(two_tones, 1024))
                     if not e.is_open]
    events = closed(run(SquealDetector(CHANNEL, configure("bicycle")), blocks(two_tones, size)))
    key = [(e.start_ns, e.end_ns, e.data["frequency_hz"], e.data["level_db"]) for e in events]
    assert key == [(e.start_ns, e.end_ns, e.data["frequency_hz"], e.data["level_db"]) for e in reference]


def test_broadband_noise_impacts_and_groan_are_not_squeal():
    rng = np.random.default_rng(7)
    t = np.arange(int(FS * 8)) / FS
    x = rng.normal(0, 20.0, t.size)  # wire brush: loud broadband
    for t_impact in (1.0, 2.5, 4.0, 6.3):  # impacts: decaying broadband transients
        i = int(t_impact * FS)
        n = int(0.03 * FS)
        x[i:i + n] += 500 * rng.normal(0, 1, n) * np.exp(-np.arange(n) / (0.005 * FS))
    x += tone(t, 120.0, 300, 0, 8)  # groan far below the band
    x += tone(t, 50.0, 100, 0, 8) + tone(t, 150.0, 30, 0, 8)  # mains hum
    events = run(SquealDetector(CHANNEL, configure("bicycle")), blocks(x, 1024))
    assert events == []


def test_hum_inside_the_band_is_rejected_when_the_brake_is_off():
    t = np.arange(int(FS * 4)) / FS
    x = np.random.default_rng(2).normal(0, 1, t.size) + tone(t, 550.0, 30, 0, 4)  # 11th mains harmonic
    context = BrakeContext("front")
    pressure = SampleBlock("front/brake_pressure", "bar", T0_NS, 100.0, np.zeros(400))
    context.feed(pressure)
    detector = SquealDetector(CHANNEL, configure("bicycle"), context=context)
    assert run(detector, blocks(x, 1024)) == []
    # the same tone while braking is squeal, with its brake context
    context = BrakeContext("front")
    context.feed(SampleBlock("front/brake_pressure", "bar", T0_NS, 100.0, np.full(400, 30.0)))
    context.feed(SampleBlock("front/wheel_speed", "km/h", T0_NS, 100.0, np.full(400, 25.0)))
    events = closed(run(SquealDetector(CHANNEL, configure("bicycle"), context=context), blocks(x, 1024)))
    assert len(events) == 1
    assert events[0].data["pressure_mean_bar"] == pytest.approx(30.0)
    assert events[0].data["speed_mean_kmh"] == pytest.approx(25.0)
    assert events[0].data["application"] == 0


def test_clipping_makes_no_harmonic_events_and_marks_the_event_degraded():
    t = np.arange(int(FS * 3)) / FS
    x = np.random.default_rng(3).normal(0, 0.5, t.size) + tone(t, 1555.0, 400, 0.5, 2.5)
    x = np.round(np.clip(x, -250, 250) / 0.0625) * 0.0625  # saturation at ±250 m/s², int16 steps
    # issue 15: saturation is looked for near the channel's full scale (here the sensor's ±250 m/s²)
    events = closed(run(SquealDetector(CHANNEL, configure("bicycle"), full_scale=250.0), blocks(x, 1024)))
    assert [round(e.data["frequency_hz"]) for e in events] == [1555]
    assert events[0].degraded == ("clipped",)


def test_a_gap_ends_the_event_and_is_never_bridged():
    t = np.arange(int(FS * 4)) / FS
    x = np.random.default_rng(4).normal(0, 1, t.size) + tone(t, 2000.0, 40, 0.5, 3.5)
    items = list(blocks(x, 1024))
    cut = len(items) // 2
    gap = Gap(CHANNEL, items[cut].t0_ns, items[cut + 5].t0_ns, "lost frames")
    stream = [*items[:cut], gap, *items[cut + 5:]]
    events = closed(run(SquealDetector(CHANNEL, configure("bicycle")), stream))
    assert len(events) == 2
    first, second = events
    assert "gap" in first.degraded
    assert first.end_ns <= gap.start_ns + NS_PER_S * 0.05
    assert second.start_ns >= gap.end_ns


def test_nan_samples_restart_the_analysis():
    t = np.arange(int(FS * 4)) / FS
    x = np.random.default_rng(5).normal(0, 1, t.size) + tone(t, 2000.0, 40, 0.5, 3.5)
    x[int(2.0 * FS):int(2.1 * FS)] = np.nan
    detector = SquealDetector(CHANNEL, configure("bicycle"))
    events = closed(run(detector, blocks(x, 1024)))
    assert detector.nan_samples == int(0.1 * FS)
    assert len(events) == 2
    assert events[0].end_ns <= T0_NS + 2.0 * NS_PER_S + 0.05 * NS_PER_S
    assert events[1].start_ns >= T0_NS + 2.1 * NS_PER_S


@pytest.mark.parametrize("value", [np.nan, np.inf, -1e300])
def test_bad_sample_glitches_are_masked_the_same_whatever_the_block_size(value):
    """Issue 14: one bad sample in 8000 split a 3 s squeal into six events; huge values gave no detection.

    A glitch (a run of at most half a window) skips the frames holding it: the event goes on, marked.
    """
    t = np.arange(int(FS * 4)) / FS
    x = np.random.default_rng(5).normal(0, 1, t.size) + tone(t, 2000.0, 40, 0.5, 3.5)
    x[int(2.0 * FS)::7919] = value
    x[int(1.0 * FS):int(1.0 * FS) + 1000] = value  # a run just under half a window
    reference = None
    for size in (1024, 333, 10**7):
        detector = SquealDetector(CHANNEL, configure("bicycle"))
        events = closed(run(detector, blocks(x, size)))
        assert detector.nan_samples == 1000 + 7 and detector.frames_skipped > 0
        found = [(e.start_ns, e.end_ns, e.degraded, e.data["frequency_hz"]) for e in events]
        assert found == (reference or found)
        reference = found
    (event,) = events
    assert event.degraded == ("nan",) and event.data["frequency_hz"] == pytest.approx(2000.0, rel=2e-4)
    assert (event.end_ns - T0_NS) / NS_PER_S == pytest.approx(3.5, abs=0.1)


def test_band_beyond_nyquist_is_refused_with_the_reason():
    detector = SquealDetector(CHANNEL, configure("default"))  # 1–16 kHz
    x = np.zeros(2048)
    with pytest.raises(DetectorConfigError, match="Nyquist"):
        detector.feed(next(blocks(x, 2048, fs=25600.0)))
    detector = SquealDetector(CHANNEL, configure("bicycle"))
    with pytest.raises(DetectorConfigError, match="needs a sample rate above 20000"):
        detector.feed(next(blocks(x, 2048, fs=8000.0)))


def _hub_response(seconds: float, f_n: float, zeta: float, seed: int) -> np.ndarray:
    """Hub acceleration under white-noise torque (bilinear transform, prewarped at f_n)."""
    rng = np.random.default_rng(seed)
    w = 2 * FS * np.tan(np.pi * f_n / FS)  # prewarped: the discrete resonance sits at f_n
    b, a = ss.bilinear([1, 0, 0], [1, 2 * zeta * w, w**2], FS)
    x = ss.lfilter(b, a, rng.normal(0, 1, int(seconds * FS)))
    return x / x.std() * 5.0 + rng.normal(0, 0.1, x.size)


def test_hub_mode_identified_within_one_percent_with_damping():
    x = _hub_response(12.0, 1694.3, 0.01, seed=11)
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig(max_quiet_s=6.0))
    events = run_identifier(identifier, x)
    modes = [e for e in events if e.kind == "hub_mode"]
    assert len(modes) == 2
    for event in modes:
        assert event.data["frequency_hz"] == pytest.approx(1694.3, rel=0.01)
        assert event.data["damping_ratio"] == pytest.approx(0.01, rel=0.3)
        assert 0 < event.data["frequency_std_hz"] < 10  # 7.2 Hz on the first 6 s (jackknife over 10 groups)


def run_identifier(identifier: HubModeIdentifier, x: np.ndarray) -> list[Event]:
    events: list[Event] = []
    for block in blocks(x, 1024, channel="front/hub_accel"):
        events += identifier.feed(block)
    return events + identifier.flush()


def test_softening_wheel_gives_a_drift_event():
    x = np.concatenate([_hub_response(12.0, 1694.3, 0.01, seed=1), _hub_response(6.0, 1610.0, 0.01, seed=2)])
    # the first 6 s read ζ ± 21 % (one jackknife group splits the mode): not refused here, this test is about drift
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig(max_quiet_s=6.0, ssi_max_damping_std_relative=0.5))
    events = run_identifier(identifier, x)
    drift = [e for e in events if e.kind == "hub_mode_drift"]
    assert len(drift) == 1
    assert drift[0].data["drop_percent"] == pytest.approx(100 * (1694.3 - 1610) / 1694.3, abs=1.0)
    steady = run_identifier(HubModeIdentifier("front/hub_accel", HubModeConfig(max_quiet_s=6.0)),
                            _hub_response(18.0, 1694.3, 0.01, seed=3))
    assert not [e for e in steady if e.kind == "hub_mode_drift"]


def test_resonance_uses_identified_mode_when_there_is_one_else_the_twin():
    twin_hub = modal_analysis(preset("bicycle")).hub_mode  # 1694.3 Hz, ζ 1 %
    squeal = Event("squeal", "front", T0_NS, T0_NS + NS_PER_S, CHANNEL, {"frequency_hz": 1700.0})
    detector = ResonanceDetector(twin_hub)
    assessed = detector.assess(squeal)
    assert assessed.data["hub_frequency_source"] == "twin"
    assert assessed.data["resonant"] is True
    bandwidth = 2 * twin_hub.damping_ratio * twin_hub.natural_frequency_hz
    expected = (1700.0 - twin_hub.natural_frequency_hz) / bandwidth
    assert assessed.data["distance_half_power_bandwidths"] == pytest.approx(expected, rel=1e-9)
    identifier = HubModeIdentifier("front/hub_accel")
    run_identifier(identifier, _hub_response(4.0, 1550.0, 0.01, seed=5))
    assessed = ResonanceDetector(twin_hub, identifier).assess(squeal)
    assert assessed.data["hub_frequency_source"] == "identified"
    assert assessed.data["resonant"] is False
    assert assessed.data["hub_frequency_hz"] == pytest.approx(1550.0, rel=0.01)


def test_resonance_threshold_and_amplification():
    at_peak = assess_resonance(1000.0, 1000.0, 0.01)
    assert at_peak.amplification == pytest.approx(50.0, rel=1e-9)
    assert at_peak.resonant
    edge = assess_resonance(1040.0, 1000.0, 0.01)  # exactly 2 half-power bandwidths
    assert edge.distance_bandwidths == pytest.approx(2.0)
    assert edge.resonant
    assert not assess_resonance(1041.0, 1000.0, 0.01).resonant


# ------------------------------------------------- transients, intermittent squeal
def braking_context(seconds: float, applied: list[tuple[float, float]], pressure_bar: float = 20.0) -> BrakeContext:
    t = np.arange(int(100 * seconds)) / 100.0
    pressure = np.zeros(t.size)
    for start, end in applied:
        pressure[(t >= start) & (t < end)] = pressure_bar
    context = BrakeContext("front")
    context.feed(SampleBlock("front/brake_pressure", "bar", T0_NS, 100.0, pressure))
    context.feed(SampleBlock("front/wheel_speed", "km/h", T0_NS, 100.0, np.full(t.size, 25.0)))
    return context


def test_an_impact_ringing_down_is_not_squeal_even_while_braking():
    # the simulator's clipping impact: 3000 m/s² at 720 Hz decaying in 8 ms, saturating a ±2048 m/s² sensor;
    # a track of it lasts about one window (80 ms) and used to pass a 60 ms minimum duration
    t = np.arange(int(FS * 3)) / FS
    ring = np.where(t >= 1.0, 3000.0 * np.exp(-(t - 1.0) / 8e-3) * np.sin(2 * np.pi * 720.0 * (t - 1.0) + 0.5), 0.0)
    x = np.random.default_rng(8).normal(0, 0.3, t.size) + ring
    x = np.round(np.clip(x, -2048, 2047.9375) / 0.0625) * 0.0625
    context = braking_context(3.0, [(0.0, 3.0)])
    assert run(SquealDetector(CHANNEL, configure("bicycle"), context), blocks(x, 1024)) == []


def test_a_squeal_that_drops_out_within_one_application_stays_one_event():
    t = np.arange(int(FS * 5)) / FS
    x = np.random.default_rng(9).normal(0, 1, t.size) + tone(t, 1600.0, 30, 1.0, 2.0) + tone(t, 1600.0, 30, 2.5, 3.5)
    events = run(SquealDetector(CHANNEL, configure("bicycle"), braking_context(5.0, [(0.5, 4.0)])), blocks(x, 1024))
    opened = [e for e in events if e.is_open]
    ended = closed(events)
    assert len(opened) == 1 and len(ended) == 1
    assert ended[0].data["index"] == opened[0].data["index"]
    assert (ended[0].start_ns - T0_NS) / NS_PER_S == pytest.approx(1.0, abs=0.04)
    assert (ended[0].end_ns - T0_NS) / NS_PER_S == pytest.approx(3.5, abs=0.1)
    # released in between: two applications, two events (each announced and closed)
    events = run(SquealDetector(CHANNEL, configure("bicycle"), braking_context(5.0, [(0.5, 2.1), (2.4, 4.0)])),
                 blocks(x, 1024))
    assert len([e for e in events if e.is_open]) == 2 and len(closed(events)) == 2
    # and never across a gap longer than merge_gap_s, nor with merging off
    assert len(closed(run(SquealDetector(CHANNEL, configure("bicycle", merge_gap_s=0.3),
                                         braking_context(5.0, [(0.5, 4.0)])), blocks(x, 1024)))) == 2
    assert len(closed(run(SquealDetector(CHANNEL, configure("bicycle", merge_gap_s=0.0),
                                         braking_context(5.0, [(0.5, 4.0)])), blocks(x, 1024)))) == 2


@pytest.mark.parametrize("size", [1024, 4096, 10**7])
def test_every_announced_event_is_closed_and_batching_changes_nothing(two_tones, size):
    reference = run(SquealDetector(CHANNEL, configure("bicycle")), blocks(two_tones, 1024))
    events = run(SquealDetector(CHANNEL, configure("bicycle")), blocks(two_tones, size))
    assert {e.data["index"] for e in events if e.is_open} == {e.data["index"] for e in closed(events)}
    assert [(e.start_ns, e.end_ns, e.data["frequency_hz"]) for e in closed(events)] == \
        [(e.start_ns, e.end_ns, e.data["frequency_hz"]) for e in closed(reference)]


# ---------------------------------------------------- hub mode: robustness, reference
def test_an_impact_in_the_quiet_data_does_not_pull_the_hub_mode():
    x = _hub_response(8.0, 1694.3, 0.01, seed=12) * 0.12  # 0.6 m/s² rms: a slow road
    t = np.arange(x.size) / FS
    at = 4.0  # an impact ringing at 1812 Hz, 95 m/s², 5 ms (as in the simulator)
    x += np.where(t >= at, 95.0 * np.exp(-(t - at) / 5e-3) * np.sin(2 * np.pi * 1812.0 * (t - at)), 0.0)
    events = run_identifier(HubModeIdentifier("front/hub_accel", HubModeConfig(max_quiet_s=10.0)), x)
    modes = [e for e in events if e.kind == "hub_mode"]
    assert len(modes) == 1
    assert modes[0].data["frequency_hz"] == pytest.approx(1694.3, rel=0.005)


def test_short_quiet_stretches_between_applications_are_gathered():
    # a brake matrix: 2 s quiet, 3 s braking, repeated; never 3 s of quiet in one piece
    x = _hub_response(20.0, 1694.3, 0.01, seed=13)
    context = BrakeContext("front")
    t = np.arange(2000) / 100.0
    context.feed(SampleBlock("front/brake_pressure", "bar", T0_NS, 100.0, np.where((t % 5.0) >= 2.0, 20.0, 0.0)))
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig(), context)
    modes = [e for e in run_identifier(identifier, x) if e.kind == "hub_mode"]
    assert len(modes) >= 2
    for event in modes:
        assert event.data["frequency_hz"] == pytest.approx(1694.3, rel=0.01)
        assert 3.0 <= event.data["quiet_s"] < event.data["span_s"]
    # without the gathering window nothing would be identified
    lonely = HubModeIdentifier("front/hub_accel", HubModeConfig(max_span_s=2.0), context)
    assert not [e for e in run_identifier(lonely, x) if e.kind == "hub_mode"]


def test_resonance_takes_the_median_of_recent_estimates_and_restarts_after_a_drift():
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig(reference_estimates=3))
    identifier._setup(FS)
    estimate = HubModeEstimate
    for f, zeta in ((1694.0, 0.0100), (1695.0, 0.0094), (1693.0, 0.0110), (1694.5, 0.0098)):
        identifier._report(estimate(f, 0.5, zeta, 0.0005, T0_NS, T0_NS + NS_PER_S, 30))
    frequency, damping, count = identifier.reference
    assert count == 3
    assert frequency == pytest.approx(1694.5)  # median of the last three: 1695, 1693, 1694.5
    assert damping == pytest.approx(0.0098)
    drift = identifier._report(estimate(1610.0, 0.5, 0.01, 0.0005, T0_NS, T0_NS + NS_PER_S, 30))
    assert [e.kind for e in drift] == ["hub_mode", "hub_mode_drift"]
    assert identifier.reference == (1610.0, 0.01, 1)  # the wheel changed: the old estimates no longer count
    squeal = Event("squeal", "front", T0_NS, T0_NS + NS_PER_S, CHANNEL, {"frequency_hz": 1612.0})
    assessed = ResonanceDetector(modal_analysis(preset("bicycle")).hub_mode, identifier).assess(squeal)
    assert assessed.data["hub_frequency_hz"] == 1610.0 and assessed.data["hub_estimates"] == 1
    assert assessed.data["resonant"] is True


def test_is_braking_answers_as_the_pressure_samples_in_the_interval_do():
    """is_braking answers from each block's largest pressure where a block lies inside the interval: the same
    answer as the maximum of the samples in the interval (the last known value when none is in it), for blocks of
    any length, intervals inside, across and between blocks, and values just below and at the on-threshold."""
    rng = np.random.default_rng(11)
    context = BrakeContext("front", pressure_on_bar=1.0, history_s=30.0)
    rate, t_ns, times, values = 100.0, T0_NS, [], []
    for _ in range(60):
        n = int(rng.integers(1, 40))
        block = rng.choice([0.0, 0.4, np.nextafter(1.0, 0.0), 1.0, 3.0], size=n, p=[0.4, 0.2, 0.2, 0.1, 0.1])
        context.feed(SampleBlock("front/brake_pressure", "bar", t_ns, rate, block))
        times.append(t_ns + np.round(np.arange(n) * (NS_PER_S / rate)).astype(np.int64))
        values.append(block)
        t_ns += round((n + int(rng.integers(0, 3))) * NS_PER_S / rate)  # now and then a sample period missing
    times, values = np.concatenate(times), np.concatenate(values)
    answers = set()
    for _ in range(2000):
        start = int(rng.integers(T0_NS - NS_PER_S, t_ns + NS_PER_S))
        end = start + int(rng.integers(0, 3 * NS_PER_S))
        inside = values[(times >= start) & (times <= end)]
        if inside.size:
            expected = bool(inside.max() >= 1.0)
        else:
            before = values[times <= end]
            expected = None if not before.size else bool(before[-1] >= 1.0)
        assert context.is_braking(start, end) is expected, (start, end)
        answers.add(expected)
    assert answers == {True, False, None}
