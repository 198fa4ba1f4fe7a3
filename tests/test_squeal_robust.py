"""Issue 15: detectors robust to real drives, on synthetic signals made here with numpy.

Each test is a case the detectors got wrong before issue 15 (moan harmonics as squeal, the bicycle band
on a car, a level floor above weak squeals, impacts as the onset's and the twist's reference, clipping
flags on clean quantised signals, road ringing counted as twist).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from squealguard.detectors.events import Event, event_json
from squealguard.detectors.squeal import SquealDetector, configure
from squealguard.ingest.blocks import NS_PER_S, SampleBlock
from squealguard.twin import modal_analysis
from squealguard.twin.operating_point import operating_point
from squealguard.twin.sensors import twist_per_sensor_displacement
from squealguard.twin.wheel import WheelGeometry

from squealguard.service.twin_stage import impact_mask
from squealguard.service.wheel_config import WheelConfig, wheel_config
from squealguard.service.wheel_monitor import WheelMonitor

FS = 25600.0
T0_NS = 1_780_500_000 * NS_PER_S
CHANNEL = "front/caliper_accel"
BLOCK = 1024
RADIUS_M = 0.008
ROLES = ("caliper_accel", "hub_accel", "brake_pressure", "wheel_speed", "disc_temperature")


def ns(t_s: float) -> int:
    return T0_NS + round(t_s * NS_PER_S)


def blocks(x: np.ndarray, fs: float = FS, channel: str = CHANNEL, size: int = BLOCK) -> Iterator[SampleBlock]:
    for i, start in enumerate(range(0, x.size, size)):
        yield SampleBlock(channel, "m/s^2", T0_NS + round(start * NS_PER_S / fs), fs, x[start:start + size], i)


def closed_squeals(events: list[Event]) -> list[Event]:
    return [e for e in events if e.kind == "squeal" and not e.is_open]


def detect(detector: SquealDetector, x: np.ndarray, fs: float = FS) -> list[Event]:
    events = [e for block in blocks(x, fs) for e in detector.feed(block)]
    return closed_squeals(events + detector.flush())


def gated(t: np.ndarray, start_s: float, end_s: float, ramp_s: float = 0.01) -> np.ndarray:
    """0 → 1 linearly over ``ramp_s`` from ``start_s``, 1 → 0 at ``end_s``."""
    return np.clip((t - start_s) / ramp_s, 0, 1) * np.clip((end_s - t) / ramp_s, 0, 1)


# ---------------------------------------------------------------- 1. harmonic families (moan, groan)
def moan(t: np.ndarray, f0_hz: float, amplitudes: dict[int, float]) -> np.ndarray:
    """A moan: fundamental f0 and harmonics k·f0 with the given amplitudes (m/s²), gated 0.5–3.5 s."""
    gate = gated(t, 0.5, 3.5, 0.05)
    return gate * sum(a * np.sin(2 * np.pi * k * f0_hz * t + k) for k, a in amplitudes.items())


@pytest.mark.parametrize("f0_hz", [275.0, 330.0, 390.0])
def test_a_moan_below_the_band_with_strong_harmonics_gives_no_squeal_event(f0_hz):
    """Before: one false event per in-band harmonic (2nd, 3rd, 5th), as the fundamental is below 500 Hz."""
    t = np.arange(int(FS * 4)) / FS
    x = moan(t, f0_hz, {1: 40.0, 2: 20.0, 3: 12.0, 5: 8.0}) + np.random.default_rng(1).normal(0, 0.3, t.size)
    detector = SquealDetector(CHANNEL, configure("bicycle"))
    assert detect(detector, x) == []
    assert detector.status["harmonic_family_peaks"] > 100


def test_a_squeal_during_a_moan_is_still_found_and_a_lone_low_tone_drops_nothing():
    t = np.arange(int(FS * 4)) / FS
    noise = np.random.default_rng(2).normal(0, 0.3, t.size)
    squeal = 5.0 * gated(t, 1.0, 3.0) * np.sin(2 * np.pi * 2200.0 * t)  # 2200 Hz: not a multiple of 330 Hz
    x = moan(t, 330.0, {1: 40.0, 2: 20.0, 3: 12.0, 5: 8.0}) + squeal + noise
    assert [round(e.data["frequency_hz"]) for e in detect(SquealDetector(CHANNEL, configure("bicycle")), x)] == [2200]
    # a squeal at 5 × a lone 300 Hz tone (no second harmonic): one coincidence is not a family
    lone = 40.0 * gated(t, 0.5, 3.5, 0.05) * np.sin(2 * np.pi * 300.0 * t)
    x = lone + 5.0 * gated(t, 1.0, 3.0) * np.sin(2 * np.pi * 1500.0 * t) + noise
    assert [round(e.data["frequency_hz"]) for e in detect(SquealDetector(CHANNEL, configure("bicycle")), x)] == [1500]


# ---------------------------------------------------------------- 2. band, floor and preset follow the wheel
def squeal_drive(f_hz: float, amplitude: float, fs: float, noise: float = 0.02, seconds: float = 3.0,
                 seed: int = 3) -> list[SampleBlock]:
    t = np.arange(int(fs * seconds)) / fs
    x = amplitude * gated(t, 1.0, 2.5) * np.sin(2 * np.pi * f_hz * t) + np.random.default_rng(seed).normal(0, noise,
                                                                                                        t.size)
    return list(blocks(x, fs))


def run_monitor(config: WheelConfig, items: list[SampleBlock], roles=("caliper_accel",)) -> tuple[WheelMonitor,
                                                                                               list[Event]]:
    monitor = WheelMonitor(config, roles)
    events = [e for item in items for e in monitor.feed(item)]
    return monitor, closed_squeals(events + monitor.flush())


def test_the_squeal_preset_follows_the_twin_preset_and_the_recording_metadata():
    """Before: every wheel had the bicycle band (0.5–10 kHz) unless told, whatever its twin preset."""
    car = wheel_config("front", config={"twin_preset": "car"})
    assert car.squeal_preset == "car" and car.detectors.squeal.band_hz == (1000.0, 16000.0)
    assert wheel_config("front", {"twin_preset": "motorcycle"}).squeal_preset == "motorcycle"
    assert wheel_config("front").squeal_preset == "bicycle"
    assert wheel_config("front", {"twin_preset": "car", "squeal_preset": "bicycle"}).squeal_preset == "bicycle"
    from_metadata = wheel_config("front", {"squeal": json.dumps({"min_level_db": -40.0})},
                                 config={"twin_preset": "car"})
    assert from_metadata.detectors.squeal.min_level_db == -40.0 and from_metadata.squeal_preset == "car"


def test_a_car_squealing_at_11_4_khz_is_found_at_51_2_khz_and_the_band_is_cut_at_25_6_khz():
    """Before: missed at 51.2 kHz (bicycle band up to 10 kHz); the car band refused at 25.6 kHz."""
    car = wheel_config("front", config={"twin_preset": "car"})
    _, events = run_monitor(car, squeal_drive(11400.0, 3.0, 51200.0))
    assert [round(e.data["frequency_hz"]) for e in events] == [11400]
    monitor, events = run_monitor(car, squeal_drive(9000.0, 3.0, 25600.0))
    assert [round(e.data["frequency_hz"]) for e in events] == [9000]
    assert monitor.squeal.config.band_hz == (1000.0, 11520.0)
    assert any("cut to 1000–11520 Hz" in line for line in events[0].provenance)


def test_a_weak_squeal_well_above_the_noise_is_found():
    """Before: 0.25 m/s² RMS (−12 dB re 1 m/s², 25 dB above the noise) was below the −10 dB floor."""
    _, events = run_monitor(wheel_config("front"), squeal_drive(1555.0, 0.25 * np.sqrt(2), FS, noise=0.01))
    assert [round(e.data["frequency_hz"]) for e in events] == [1555]
    assert events[0].data["level_db"] == pytest.approx(-12.0, abs=1.0)


# ---------------------------------------------------------------- 3. onset and twist ignore impacts
def impact(t: np.ndarray, at_s: float, amplitude: float, f_hz: float, decay_s: float) -> np.ndarray:
    """A pothole's ring-down near the squeal frequency."""
    return np.where(t >= at_s, amplitude * np.exp(-(t - at_s) / decay_s) * np.sin(2 * np.pi * f_hz * (t - at_s)), 0.0)


def test_an_impact_during_the_squeal_does_not_move_the_onset():
    """Before: the envelope's maximum within a second of the detection (the impact) was the reference: late."""
    t = np.arange(int(FS * 3)) / FS
    x = (8.0 * gated(t, 1.0, 2.5) * np.sin(2 * np.pi * 2000.0 * t) + impact(t, 1.4, 400.0, 2005.0, 0.03)
         + np.random.default_rng(4).normal(0, 0.2, t.size))
    _, events = run_monitor(wheel_config("front"), list(blocks(x)))
    (event,) = events
    # the truth: the envelope rises through 0.1 of its level 1 ms after 1.0 s (a 10 ms linear ramp)
    assert abs((event.start_ns - ns(1.001)) / 1e6) < 5.0


def test_the_impact_mask_marks_a_ring_down_not_an_onset_a_step_or_a_smooth_peak():
    t = np.arange(int(FS * 2)) / FS
    steady = 1.0 + 0.5 * gated(t, 0.6, 2.0, 0.3)  # a slow rise (a sweep towards resonance) and a step
    ring = 3.0 * np.exp(-np.clip(t - 1.2, 0, None) / 0.02) * (t >= 1.2)
    assert not impact_mask(steady, FS).any()
    hit = impact_mask(steady + ring, FS)
    assert hit.any() and ((t[hit] >= 1.2) & (t[hit] < 1.3)).all()
    onset = gated(t, 0.5, 1.5, 0.01)
    assert not impact_mask(onset, FS).any()


@pytest.fixture(scope="module")
def bike() -> WheelConfig:
    return wheel_config("front", {"hub_accel_radius_m": repr(RADIUS_M),
                                  "geometry": json.dumps(WheelGeometry().as_dict())})


def braking_drive(config: WheelConfig, f_hz: float, twist_rad: float, seconds: float = 4.0,
                  extra: Callable[[str, np.ndarray], np.ndarray] | None = None,
                  hub_noise: float = 0.2, seed: int = 5) -> list[SampleBlock]:
    """Brake applied at 20 bar, 40 km/h; a squeal 1.0–3.0 s whose caliper amplitude is the twin's for
    ``twist_rad``; ``extra(role, t)`` adds to an accelerometer (an impact, road ringing)."""
    caliper = bike_caliper_amplitude(config, twist_rad)
    items = [SampleBlock(f"front/{role}", unit, T0_NS, 100.0, np.full(int(100 * seconds), value))
             for role, unit, value in (("brake_pressure", "bar", 20.0), ("wheel_speed", "km/h", 40.0),
                                       ("disc_temperature", "degC", 21.0))]
    t = np.arange(int(FS * seconds)) / FS
    rng = np.random.default_rng(seed)
    tone = gated(t, 1.0, 3.0) * np.sin(2 * np.pi * f_hz * t)
    signals = {"caliper_accel": caliper * tone + rng.normal(0, 0.5, t.size),
               "hub_accel": RADIUS_M * (2 * np.pi * f_hz) ** 2 * twist_rad * tone + rng.normal(0, hub_noise, t.size)}
    for role in signals:
        if extra is not None:
            signals[role] = signals[role] + extra(role, t)
    streams = {role: list(blocks(x, channel=f"front/{role}")) for role, x in signals.items()}
    for pair in zip(*streams.values(), strict=True):
        items += pair
    return items


@pytest.mark.parametrize(("times", "decay_s"), [(3.0, 0.04), (10.0, 0.05)])
def test_a_pothole_during_the_squeal_neither_doubles_the_predicted_twist_nor_the_measured_one(bike, times, decay_s):
    """Before: the highest 0.1 s bin was taken, and a ring-down near the squeal frequency doubled one bin."""
    twist = 1.0e-3
    f_hz = 1694.0
    hub_gain = RADIUS_M * (2 * np.pi * f_hz) ** 2

    def pothole(role: str, t: np.ndarray) -> np.ndarray:
        size = bike_caliper_amplitude(bike, twist) if role == "caliper_accel" else hub_gain * twist
        return impact(t, 2.02, times * size, f_hz + 15.0, decay_s)

    _, clean = run_monitor(bike, braking_drive(bike, f_hz, twist), ROLES)
    _, hit = run_monitor(bike, braking_drive(bike, f_hz, twist, extra=pothole), ROLES)
    (clean,), (hit,) = clean, hit
    assert clean.data["twist_predicted_rad"] == pytest.approx(twist, rel=0.05)
    assert hit.data["twist_predicted_rad"] == pytest.approx(clean.data["twist_predicted_rad"], rel=0.05)
    assert hit.data["twist_measured_rad"] == pytest.approx(clean.data["twist_measured_rad"], rel=0.05)
    assert hit.data["twin_health"] == "ok"
    assert any("impact" in note for note in hit.data["twin_notes"])


def bike_caliper_amplitude(config: WheelConfig, twist_rad: float) -> float:
    """The caliper acceleration amplitude the twin gives for ``twist_rad`` (the wheel's caliper sensor model)."""
    params = operating_point(config.twin, config.installation, 20.0, 40.0, 21.0)
    modal = modal_analysis(params, config.hub_row)
    response = modal.hub_response(modal.critical_mode)
    shape = modal.critical_mode.shape
    gain = twist_per_sensor_displacement(config.caliper_sensor, params, shape / shape[0], response.q_h_per_unit_q1)
    return twist_rad * modal.critical_mode.angular_frequency_rad_per_s ** 2 / abs(gain)


# ---------------------------------------------------------------- 4. clipping only near the full scale
def coarse_squeal() -> np.ndarray:
    """A clean 1 kHz squeal at 0.5 % of a 2048 m/s² full scale, coarsely quantised (1 m/s² steps):
    flat tops of three equal samples at the block's extreme, far from saturation."""
    t = np.arange(int(FS * 3)) / FS
    x = 10.0 * gated(t, 1.0, 2.5) * np.sin(2 * np.pi * 1000.0 * t) + np.random.default_rng(6).normal(0, 0.05, t.size)
    return np.round(x)


def test_a_clean_quantised_squeal_far_below_full_scale_is_not_clipped():
    """Before: three equal consecutive samples at a block's maximum were clipping, whatever their value."""
    for detector in (SquealDetector(CHANNEL, configure("bicycle"), full_scale=2048.0),
                     SquealDetector(CHANNEL, configure("bicycle"))):  # unknown: the source's flag only
        (event,) = detect(detector, coarse_squeal())
        assert event.degraded == ()
    # saturation near the full scale is clipping
    (event,) = detect(SquealDetector(CHANNEL, configure("bicycle"), full_scale=8.0),
                      np.clip(coarse_squeal(), -8.0, 8.0))
    assert event.degraded == ("clipped",)


def test_the_full_scale_comes_from_the_wheel_description():
    config = wheel_config("front", {"caliper_accel_full_scale_m_s2": "8.0"})
    assert config.full_scales == {"caliper_accel": 8.0}
    _, events = run_monitor(config, list(blocks(np.clip(coarse_squeal(), -8.0, 8.0))))
    assert [e.degraded for e in events] == [("clipped",)]
    assert WheelMonitor(wheel_config("front"), ("caliper_accel",)).squeal.full_scale is None


# ---------------------------------------------------------------- 5. the vectorised search (issue 15 throughput)
def assert_same(got: object, want: object, where: str = "") -> None:
    """Equal structure, keys, texts and integers; floats equal to 1e-12 relative."""
    if isinstance(want, float) and isinstance(got, float):
        assert math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-300), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, dict) and isinstance(got, dict):
        assert got.keys() == want.keys(), where
        for key in want:
            assert_same(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, (list, tuple)) and isinstance(got, (list, tuple)):
        assert len(got) == len(want), where
        for i, (a, b) in enumerate(zip(got, want, strict=True)):
            assert_same(a, b, f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def test_weak_tones_families_and_squeal_give_the_same_events_whatever_the_block_size():
    """One search per batch covers single frames, below-band fundamentals and the averaged spectra; batches of
    any size (blocks of 1024 and 777 samples, one block for everything: a batch of 500 frames) must give the
    same events and status (every key, text and count exactly; floats to 1e-12 relative, since a sum's last bits
    follow its length), and each path must have been used."""
    rng = np.random.default_rng(5)
    t = np.arange(int(4 * FS)) / FS
    x = (rng.standard_normal(t.size) + 0.23 * np.sin(2 * np.pi * 2200.0 * t) * gated(t, 0.5, 3.5)
         + moan(t, 330.0, {1: 3.0, 2: 2.0, 3: 1.5, 5: 1.0}) + 3.0 * np.sin(2 * np.pi * 3100.0 * t) * gated(t, 2.0, 3.0))

    def run(size: int, **overrides: object) -> tuple[list[dict], dict]:
        detector = SquealDetector(CHANNEL, configure("bicycle", **overrides))
        events = [e for block in blocks(x, size=size) for e in detector.feed(block)] + detector.flush()
        return [event_json(e) for e in events], detector.status

    reference, status = run(BLOCK)
    for size in (777, x.size):
        assert_same(run(size), (reference, status))
    found = sorted(round(e["data"]["frequency_hz"]) for e in reference if e["end_ns"] is not None)
    assert found == [2200, 3100]  # the weak tone (the averaged spectrum) and the squeal; no moan harmonic
    assert status["harmonic_family_peaks"] > 0
    without_average, _ = run(BLOCK, weak_average_frames=0)
    assert 2200 not in [round(e["data"]["frequency_hz"]) for e in without_average]


def test_a_blocks_one_pass_sample_check_keeps_exactly_what_the_limit_keeps():
    """The usual block's check is one sum of squares (numpy.vdot); a block that fails it gets the exact test: samples
    at the magnitude limit are kept, one just beyond it and ones whose squares overflow are masked (counted as bad
    samples), whatever the block size, and the check warns of nothing."""
    import warnings

    from squealguard.detectors.base import MAX_SAMPLE_MAGNITUDE as limit

    x = np.random.default_rng(7).standard_normal(int(2 * FS))
    x[5000], x[9000] = limit, -limit  # at the limit: kept
    x[20000], x[30000], x[40000] = np.nextafter(limit, np.inf), -1e200, 1e160  # beyond it: masked
    for size in (BLOCK, 777, x.size):
        detector = SquealDetector(CHANNEL, configure("bicycle"))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for block in blocks(x, size=size):
                detector.feed(block)
            detector.flush()
        assert detector.nan_samples == 3, size
        assert detector.frames_skipped > 0
