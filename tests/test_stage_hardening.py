"""Issue 14: the detectors and the twin stage under bad samples and bad sample rates.

Each test is the minimal reproduction of a traceback the fuzzing harness found, generated here:
a 4–8 s synthetic drive of one wheel (a squeal at the twin's hub–rim frequency region, hub and caliper
accelerometers, pressure, speed, temperature) fed to a real ``WheelMonitor`` (squeal detector, hub–rim
identification, resonance, twin stage) in stream order, as the pipeline does.

- NaN/Inf/absurd accelerometer samples during a squeal (``max() arg is an empty sequence`` in the twin
  stage): glitches are masked (the event goes on, marked ``nan``), long runs end it; never a traceback.
- Implausible sample rates (inf: ``OverflowError`` in the twin stage's buffer; 1e-9: ``negative shift
  count`` in the hub-mode identification; 1e12: ``Unable to allocate 2.00 TiB``) and a documented change
  from 25.6 to 12.8 kHz (``DetectorConfigError`` mid-run): each stage says so once and skips those blocks.
- An absurd operating point (a payload flip: ``OverflowError`` in ``hub_response``): unknown, said why.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from squealguard.detectors.base import DetectorConfigError, SkipLog
from squealguard.detectors.events import Event
from squealguard.detectors.hub_mode import HubModeConfig, HubModeIdentifier
from squealguard.detectors.squeal import SquealDetector, configure
from squealguard.ingest.blocks import NS_PER_S, SampleBlock
from squealguard.twin import ParameterError, modal_analysis, preset
from squealguard.twin.modal import Mode, hub_response
from squealguard.twin.operating_point import BrakeInstallation, operating_point
from squealguard.twin.twist import band_envelope, band_twist
from squealguard.twin.wheel import WheelGeometry

from squealguard.service.twin_stage import TwinStage
from squealguard.service.wheel_config import WheelConfig, wheel_config
from squealguard.service.wheel_monitor import WheelMonitor

FS = 25600.0
T0_NS = 1_780_400_000 * NS_PER_S
F_SQUEAL = 1694.0
RADIUS_M = 0.008
TWIST_RAD = 1.0e-3
BLOCK = 1024
ROLES = ("caliper_accel", "hub_accel", "brake_pressure", "wheel_speed", "disc_temperature")
#: (start_s, end_s) of the squeals of the synthetic drive
SQUEALS = ((1.0, 3.0),)

Mutation = Callable[[str, float, np.ndarray], np.ndarray]


def ns(t_s: float) -> int:
    return T0_NS + round(t_s * NS_PER_S)


@pytest.fixture(scope="module")
def config() -> WheelConfig:
    return wheel_config("front", {"hub_accel_radius_m": repr(RADIUS_M),
                                  "geometry": json.dumps(WheelGeometry().as_dict())})


@pytest.fixture(scope="module")
def caliper_amplitude(config: WheelConfig) -> float:
    """The caliper acceleration amplitude the twin says goes with TWIST_RAD (its virtual-sensor gain)."""
    params = operating_point(config.twin, config.installation, 20.0, 40.0, 21.0)
    modal = modal_analysis(params, config.hub_row)
    response = modal.hub_response(modal.critical_mode)
    return TWIST_RAD * modal.critical_mode.angular_frequency_rad_per_s ** 2 / abs(response.q_h_per_unit_q4)


def drive(caliper_m_s2: float, seconds: float = 4.0, squeals: tuple[tuple[float, float], ...] = SQUEALS,
          rates: Callable[[float], float] = lambda t_s: FS, mutate: Mutation | None = None,
          seed: int = 1) -> Iterator[SampleBlock]:
    """The synthetic drive's blocks in time order; ``rates(t_s)`` gives each accelerometer block's rate
    (a block is made with the rate of its start: no resampling) and ``mutate(role, t_s, samples)`` damages
    the accelerometer samples of a block."""
    rng = np.random.default_rng(seed)
    for role, unit, value in (("brake_pressure", "bar", 20.0), ("wheel_speed", "km/h", 40.0),
                              ("disc_temperature", "degC", 21.0)):
        yield SampleBlock(f"front/{role}", unit, T0_NS, 100.0, np.full(int(100 * seconds), value))
    t_s, sequence = 0.0, 0
    while t_s < seconds:
        rate = rates(t_s)
        shown = rate if 1.0 <= rate <= 1e6 else FS  # an absurd rate is a damaged header over FS samples
        t = t_s + np.arange(BLOCK) / shown
        gate = np.zeros(t.size, dtype=bool)
        for start, end in squeals:
            gate |= (t >= start) & (t < end)
        tone = gate * np.sin(2 * np.pi * F_SQUEAL * t)
        signals = {"caliper_accel": caliper_m_s2 * tone + rng.normal(0, 0.5, t.size),
                   "hub_accel": RADIUS_M * (2 * np.pi * F_SQUEAL) ** 2 * TWIST_RAD * tone + rng.normal(0, 0.2, t.size)}
        for role, samples in signals.items():
            if mutate is not None:
                samples = mutate(role, t_s, samples)
            # the readers' fast constructor: what a damaged header gives the stages (ingest refuses it too)
            yield SampleBlock.trusted(f"front/{role}", "m/s^2", ns(t_s), rate, samples, sequence)
        t_s += BLOCK / shown
        sequence += 1


def monitor_run(config: WheelConfig, blocks: Iterator[SampleBlock]) -> tuple[WheelMonitor, list[Event]]:
    monitor = WheelMonitor(config, ROLES)
    events: list[Event] = []
    for block in blocks:
        events += monitor.feed(block)
    return monitor, events + monitor.flush()


def squeals(events: list[Event]) -> list[Event]:
    return [e for e in events if e.kind == "squeal" and not e.is_open]


def assert_finite(data: object, where: str = "data") -> None:
    """No NaN or inf anywhere in an event's data (unknowns are None)."""
    if isinstance(data, float):
        assert math.isfinite(data), where
    elif isinstance(data, dict):
        for key, value in data.items():
            assert_finite(value, f"{where}.{key}")
    elif isinstance(data, list | tuple):
        for value in data:
            assert_finite(value, where)


def damaged(value: float, every_s: float | None = None, run_s: tuple[float, float] | None = None,
            every_sample: int | None = None) -> Mutation:
    """Bad samples: one per ``every_s`` from 1.2 to 2.8 s (glitches), a whole run, or every n-th sample in it."""
    def mutate(role: str, t_s: float, samples: np.ndarray) -> np.ndarray:
        samples = samples.copy()
        times = t_s + np.arange(samples.size) / FS
        if every_s is not None:
            marks = np.flatnonzero((times >= 1.2) & (times < 2.8) & (np.diff(np.floor(times / every_s),
                                                                              prepend=np.floor(t_s / every_s)) > 0))
            samples[marks] = value
        if run_s is not None:
            inside = (times >= run_s[0]) & (times < run_s[1])
            if every_sample:
                inside &= np.arange(samples.size) % every_sample == 0
            samples[inside] = value
        return samples
    return mutate


# ------------------------------------------------------------------------------ bad samples
BAD_VALUES = [math.nan, math.inf, -math.inf, 1e300]


@pytest.mark.parametrize("value", BAD_VALUES, ids=str)
def test_glitches_in_both_accelerometers_mark_the_squeal_but_do_not_split_it(config, caliper_amplitude, value):
    monitor, events = monitor_run(config, drive(caliper_amplitude, mutate=damaged(value, every_s=0.25)))
    (event,) = squeals(events)
    assert "nan" in event.degraded
    assert event.data["frequency_hz"] == pytest.approx(F_SQUEAL, rel=2e-3)
    assert (event.start_ns - T0_NS) / NS_PER_S == pytest.approx(1.0, abs=0.05)
    assert (event.end_ns - T0_NS) / NS_PER_S == pytest.approx(3.0, abs=0.1)
    assert event.data["twist_measured_rad"] == pytest.approx(TWIST_RAD, rel=0.2)  # the masked samples: guessed
    assert event.data["damage"] > 0
    assert_finite(dict(event.data))
    assert monitor.squeal.nan_samples > 0 and monitor.squeal.frames_skipped > 0


@pytest.mark.parametrize("value", BAD_VALUES, ids=str)
def test_a_run_of_bad_samples_ends_the_squeal_and_is_never_bridged(config, caliper_amplitude, value):
    _, events = monitor_run(config, drive(caliper_amplitude, mutate=damaged(value, run_s=(2.0, 2.1))))
    first, second = squeals(events)
    assert "nan" in first.degraded
    assert first.end_ns <= ns(2.05)
    assert second.start_ns >= ns(2.1)
    for event in (first, second):
        assert event.data["frequency_hz"] == pytest.approx(F_SQUEAL, rel=2e-3)
        assert_finite(dict(event.data))


def test_every_seventh_sample_nan_during_a_squeal_is_no_traceback(config, caliper_amplitude):
    """The harness's reproduction: ``max() arg is an empty sequence`` in the twin stage's ``_predicted``."""
    mutate = damaged(math.nan, run_s=(1.5, 2.5), every_sample=7)
    _, events = monitor_run(config, drive(caliper_amplitude, mutate=mutate))
    closed = squeals(events)
    assert closed and all(math.isfinite(e.data["frequency_hz"]) for e in closed)
    assert "nan" in closed[0].degraded and closed[0].end_ns <= ns(1.55)
    for event in closed:
        assert_finite(dict(event.data))


def test_all_nan_hub_samples_are_not_a_twist_of_zero(config, caliper_amplitude):
    def hub_nan(role: str, t_s: float, samples: np.ndarray) -> np.ndarray:
        return np.full(samples.size, math.nan) if role == "hub_accel" else samples

    _, events = monitor_run(config, drive(caliper_amplitude, mutate=hub_nan))
    (event,) = squeals(events)
    assert event.data["twist_measured_rad"] is None  # not measured: not 0
    assert event.data["twist_predicted_rad"] > 0


def test_twist_helpers_mask_bad_samples_and_say_how_many():
    t = np.arange(int(FS * 0.5)) / FS
    q = TWIST_RAD * np.sin(2 * np.pi * F_SQUEAL * t)
    a = -RADIUS_M * (2 * np.pi * F_SQUEAL) ** 2 * q
    a[::500] = math.nan
    a[7] = math.inf
    history = band_twist(a, FS, RADIUS_M, (F_SQUEAL - 50, F_SQUEAL + 50))
    assert history.twist_rad.size == a.size and np.all(np.isfinite(history.envelope_rad))
    assert history.masked_samples == 27
    assert history.amplitude_rad(0.5) == pytest.approx(TWIST_RAD, rel=0.05)
    envelope = band_envelope(a, FS, (F_SQUEAL - 50, F_SQUEAL + 50))
    assert envelope.size == a.size and np.all(np.isfinite(envelope))
    # nothing finite left: nothing to analyse (empty), not zeros
    assert band_twist(np.full(100, math.nan), FS, RADIUS_M, (1000.0, 2000.0)).envelope_rad.size == 0
    assert band_envelope(np.full(100, math.inf), FS, (1000.0, 2000.0)).size == 0


def _hub_noise(seconds: float, seed: int) -> np.ndarray:
    """Hub acceleration of a lightly damped mode (1694 Hz, ζ 1 %) under white-noise torque."""
    import scipy.signal as ss

    rng = np.random.default_rng(seed)
    w = 2 * FS * np.tan(np.pi * F_SQUEAL / FS)
    b, a = ss.bilinear([1, 0, 0], [1, 2 * 0.01 * w, w**2], FS)
    x = ss.lfilter(b, a, rng.normal(0, 1, int(seconds * FS)))
    return x / x.std() * 5.0 + rng.normal(0, 0.1, x.size)


@pytest.mark.parametrize("value", [math.nan, math.inf, 1e300], ids=str)
def test_hub_mode_identification_leaves_bad_blocks_out_and_marks_the_estimate(value):
    x = _hub_noise(10.0, seed=11)
    x[int(2.0 * FS) + 5] = value
    # the first 6 s read ζ 1.16 ± 0.24 %: not refused as too uncertain here, this test is about the bad block
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig(max_quiet_s=6.0, ssi_max_damping_std_relative=0.5))
    events: list[Event] = []
    for i in range(0, x.size, BLOCK):
        events += identifier.feed(SampleBlock("front/hub_accel", "m/s^2", ns(i / FS), FS, x[i:i + BLOCK], i))
    events += identifier.flush()
    first, second = [e for e in events if e.kind == "hub_mode"]
    assert first.degraded == ("nan",) and second.degraded == ()
    for event in (first, second):
        assert event.data["frequency_hz"] == pytest.approx(F_SQUEAL, rel=0.01)
    assert identifier.status["nan_blocks"] == 1


# ------------------------------------------------------------------------------ bad sample rates
@pytest.mark.parametrize("rate", [math.inf, 1e-9, 1e12], ids=["inf", "1e-9", "1e12"])
def test_an_implausible_rate_is_skipped_with_one_warning_and_the_run_goes_on(config, caliper_amplitude, rate, caplog):
    """inf: OverflowError in the twin stage's buffer; 1e-9: negative shift count in the hub-mode
    identification; 1e12: a 2 TiB Hann window in the squeal detector."""
    def rates(t_s: float) -> float:
        return rate if 1.5 <= t_s < 1.7 or 3.2 <= t_s < 3.3 else FS

    with caplog.at_level(logging.WARNING, logger="squealguard.detectors.base"):
        monitor, events = monitor_run(config, drive(caliper_amplitude, rates=rates))
    spans = monitor.detectors.skipped
    by_stage = {(s["stage"], s["channel"]) for s in spans}
    assert by_stage == {("squeal detector", "front/caliper_accel"), ("hub-mode identification", "front/hub_accel")}
    assert len(spans) == 4  # two stretches, each a span per stage
    for span in spans:
        assert "sample rate" in span["reason"] and span["blocks"] >= 2
    assert spans[0]["start_ns"] == pytest.approx(ns(1.5), abs=0.05 * NS_PER_S)
    warnings = [r for r in caplog.records if "skips this channel's blocks" in r.getMessage()]
    assert len(warnings) == 2  # once per stage and channel, however many blocks and stretches
    first, second = squeals(events)  # the squeal stops at the unusable stretch and resumes after it
    assert first.end_ns <= ns(1.55) and second.start_ns >= ns(1.65)
    for event in (first, second):
        assert event.data["frequency_hz"] == pytest.approx(F_SQUEAL, rel=2e-3)
        assert_finite(dict(event.data))


def test_a_change_to_a_rate_below_the_bands_nyquist_skips_the_detector_until_the_rate_is_back(config, caliper_amplitude,
                                                                                             caplog):
    """A documented change from 25.6 to 12.8 kHz mid-recording stopped the run (DetectorConfigError)."""
    def rates(t_s: float) -> float:
        return 12800.0 if 3.5 <= t_s < 5.5 else FS

    with caplog.at_level(logging.WARNING):
        monitor, events = monitor_run(config, drive(caliper_amplitude, seconds=8.0,
                                                    squeals=((1.0, 3.0), (6.0, 7.5)), rates=rates))
    (span,) = monitor.squeal.skipped.spans
    assert span.channel == "front/caliper_accel" and "Nyquist" in span.reason and "20000 Hz" in span.reason
    assert (span.start_ns - T0_NS) / NS_PER_S == pytest.approx(3.5, abs=0.05)
    assert (span.end_ns - T0_NS) / NS_PER_S == pytest.approx(5.5, abs=0.1)
    assert monitor.detectors.status["squeal"]["skipped"][0]["duration_s"] == pytest.approx(2.0, abs=0.1)
    assert not monitor.hub_mode.skipped.spans  # the hub–rim identification can work at 12.8 kHz
    closed = squeals(events)
    assert [round((e.start_ns - T0_NS) / NS_PER_S) for e in closed] == [1, 6]
    assert sum("skips this channel's blocks" in r.getMessage() for r in caplog.records) == 1


def test_a_band_above_the_first_rate_is_still_a_settings_error():
    """Before the detector has run, the same rate is a configuration that cannot work: one clear error."""
    block = SampleBlock("front/caliper_accel", "m/s^2", T0_NS, 12800.0, np.zeros(2048))
    with pytest.raises(DetectorConfigError, match="needs a sample rate above 20000"):
        SquealDetector("front/caliper_accel", configure("bicycle")).feed(block)


def test_skip_log_makes_one_span_per_stretch():
    log = SkipLog("test stage")
    blocks = [SampleBlock.trusted("a/b", "", ns(i * 0.1), math.inf, np.zeros(4), i) for i in range(3)]
    for block in blocks:
        log.skip(block, "bad rate")
    log.resume()
    log.skip(blocks[0], "bad rate")
    assert [(s.blocks, s.start_ns, s.end_ns) for s in log.spans] == [(3, ns(0.0), ns(0.2)), (1, ns(0.0), ns(0.0))]


# ------------------------------------------------------------------------------ absurd operating points
@pytest.mark.parametrize(("pressure_bar", "speed_kmh", "temperature_c", "named"), [
    (1e300, 40.0, 21.0, "'n0'"), (20.0, 1e300, 21.0, "'omega_r'"), (20.0, 40.0, -1e300, "temperature"),
    (20.0, 40.0, math.nan, "temperature"), (math.inf, 40.0, 21.0, "pressure"), (20.0, 1e-300, 21.0, "'omega_r'"),
])
def test_an_absurd_operating_point_is_a_parameter_error_naming_what(pressure_bar, speed_kmh, temperature_c, named):
    """A payload flip gave OverflowError in ``hub_response`` (speed 1e300) or a ValueError (speed 1e-300)."""
    with pytest.raises(ParameterError, match=named):
        operating_point(preset("bicycle"), BrakeInstallation(), pressure_bar, speed_kmh, temperature_c)


def test_the_twin_stage_reports_an_absurd_operating_point_as_unknown(config):
    stage = TwinStage(config, monitor_context := WheelMonitor(config, ROLES).context)
    assert monitor_context is stage.context
    event = Event("squeal", "front", ns(1.0), None, "front/caliper_accel",
                  {"index": 0, "frequency_hz": F_SQUEAL, "pressure_mean_bar": 20.0, "speed_mean_kmh": 1e300,
                   "temperature_mean_c": 21.0})
    opened = stage.on_open(event)
    assert opened.data["twin_unstable"] is None
    assert "twin_squeal_frequency_hz" not in opened.data


def test_the_hub_response_of_an_overflowing_mode_is_a_parameter_error():
    modal = modal_analysis(preset("bicycle"))
    mode = modal.critical_mode
    huge = Mode(complex(1e200, 1e250), mode.shape)
    with pytest.raises(ParameterError, match="hub response"):
        hub_response(modal.system, huge, modal.hub_mode)
