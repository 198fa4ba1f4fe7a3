"""SSI-cov (detectors/oma.py) and the hub–rim identification built on it, under base excitation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from squealguard.detectors import oma
from squealguard.detectors.hub_mode import HubModeConfig, HubModeIdentifier
from squealguard.ingest.blocks import NS_PER_S, SampleBlock
from squealguard.recordings import example_file

from tests.support.accuracy import run_pipeline
from tests.support.base_excitation import StructuralMode, base_excited_hub

FS = 25600.0
F_H = 1694.3
#: The shipped demo wheel's hub–rim mode (with its spokes' inertia since issue 16; 1694.3 Hz before).
DEMO_F_H = 1595.7
T0_NS = 1_700_000_000 * NS_PER_S
BAND = (0.6 * F_H, 1.4 * F_H)


def two_modes(offset: float, zeta2: float = 0.012, share: float = 0.35) -> list[StructuralMode]:
    return [StructuralMode(F_H, 0.01, 1 - share), StructuralMode(F_H * (1 + offset), zeta2, share)]


def feed(identifier: HubModeIdentifier, x: np.ndarray) -> list:
    events = []
    for start in range(0, x.size, 1024):
        events += identifier.feed(SampleBlock(identifier.channel, "m/s^2", T0_NS + round(start / FS * NS_PER_S), FS,
                                              x[start:start + 1024]))
    return [e for e in events + identifier.flush() if e.kind == "hub_mode"]


def test_ssi_cov_recovers_a_known_two_dof_system():
    x = base_excited_hub(20.0, FS, two_modes(0.08), seed=101, road_corner_hz=900.0)
    y, rate = oma.prepare(x, FS, BAND)
    modes = oma.ssi_cov(y, rate, BAND)
    assert len(modes) == 2
    low, high = sorted(modes, key=lambda m: m.frequency_hz)
    assert low.frequency_hz == pytest.approx(F_H, rel=0.002)
    assert low.damping_ratio == pytest.approx(0.01, rel=0.1)
    assert high.frequency_hz == pytest.approx(1.08 * F_H, rel=0.002)
    assert high.damping_ratio == pytest.approx(0.012, rel=0.15)


@pytest.mark.parametrize("offset", [-0.05, 0.08, 0.12])
def test_close_modes_are_separated_and_the_one_nearest_the_prior_is_the_hub_mode(offset):
    x = base_excited_hub(6.0, FS, two_modes(offset), seed=102)
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H))
    [event] = feed(identifier, x)
    data = event.data
    assert data["method"] == "ssi-cov"
    assert data["frequency_hz"] == pytest.approx(F_H, rel=0.005)
    assert data["damping_ratio"] == pytest.approx(0.01, rel=0.2)
    [other] = data["other_modes"]
    assert other["frequency_hz"] == pytest.approx(F_H * (1 + offset), rel=0.005)
    # the single-mode fit merges the two: reported beside the estimate, and flagged
    assert data["cross_check"]["method"] == "single-mode fit"
    assert data["segment_estimates"] >= 3


def test_the_old_fit_is_biased_by_base_excitation_and_ssi_cov_is_not():
    x = base_excited_hub(8.0, FS, [StructuralMode(F_H, 0.01, 1.0)], seed=103)
    [new] = feed(HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H)), x)
    [old] = feed(HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H, method="fit")), x)
    assert old.data["method"] == "fit" and "cross_check" not in old.data
    assert abs(new.data["damping_ratio"] / 0.01 - 1) < 0.12
    assert old.data["damping_ratio"] / 0.01 - 1 < -0.05  # the fit reads ζ low under base excitation
    assert abs(new.data["frequency_hz"] / F_H - 1) < abs(old.data["frequency_hz"] / F_H - 1)


def test_reported_uncertainty_covers_the_error_on_a_small_set():
    covered_f = covered_zeta = 0
    drives = 10
    for k in range(drives):
        x = base_excited_hub(5.0, FS, two_modes(0.08 if k % 2 else -0.08), seed=200 + k,
                             road_corner_hz=600.0 + 200 * k, noise_relative=0.05)
        [event] = feed(HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H)), x)
        d = event.data
        t = stats.t.ppf(0.975, d["segment_estimates"] - 1)
        covered_f += abs(d["frequency_hz"] - F_H) <= t * d["frequency_std_hz"]
        covered_zeta += abs(d["damping_ratio"] - 0.01) <= t * d["damping_ratio_std"]
    assert covered_f >= 8 and covered_zeta >= 8


def test_an_impact_segment_is_left_out():
    x = base_excited_hub(6.0, FS, [StructuralMode(F_H, 0.01, 1.0)], seed=104) * 0.12
    t = np.arange(x.size) / FS
    x += np.where(t >= 3.0, 95.0 * np.exp(-np.clip(t - 3.0, 0, None) / 5e-3) * np.sin(2 * np.pi * 1812.0 * (t - 3.0)),
                  0.0)
    [event] = feed(HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H)), x)
    assert event.data["segments_rejected"] >= 1
    assert event.data["frequency_hz"] == pytest.approx(F_H, rel=0.005)
    assert event.data["damping_ratio"] == pytest.approx(0.01, rel=0.2)


@pytest.fixture(scope="module")
def demo_hub_modes():
    result = run_pipeline(example_file("demo.mcap"))
    return [e for e in result.events if e.kind == "hub_mode"]


def test_the_demo_hub_mode_is_within_the_aims(demo_hub_modes):
    # the quiet data of 21-49 s (weak road input near standstill) give ζ ± 23-27 % (10 jackknife groups): refused as
    # too uncertain instead of the 0.75 % ± 0.07 % (-25 %) that 6 groups reported there
    assert len(demo_hub_modes) >= 2
    for event in demo_hub_modes:
        d = event.data
        assert d["method"] == "ssi-cov"
        assert d["frequency_hz"] == pytest.approx(DEMO_F_H, rel=0.005)
        assert d["damping_ratio"] == pytest.approx(0.01, rel=0.15)
        assert abs(d["damping_ratio"] - 0.01) <= stats.t.ppf(0.975, d["segment_estimates"] - 1) * d["damping_ratio_std"]
        assert d["cross_check"]["agrees"] is True  # torque-driven demo: the fit's assumptions hold there
        assert 0 < d["damping_ratio_std"] < 0.2 * d["damping_ratio"]
    # what the resonance check uses: the combined estimate, within 15 % and covered by its own interval
    reference = demo_hub_modes[-1].data["reference"]
    assert reference["estimates"] == len(demo_hub_modes)
    assert reference["damping_ratio"] == pytest.approx(0.01, rel=0.15)
    t = stats.t.ppf(0.975, reference["dof"])
    assert abs(reference["damping_ratio"] - 0.01) <= t * reference["damping_ratio_std"]


def test_the_combined_estimate_is_the_median_with_errors_from_the_stretches_and_their_scatter():
    from squealguard.detectors.hub_mode import HubModeEstimate, combine_estimates

    def estimate(zeta: float, zeta_std: float) -> HubModeEstimate:
        return HubModeEstimate(F_H, 2.0, zeta, zeta_std, T0_NS, T0_NS + NS_PER_S, 30, 4.0, "ssi-cov", 10)

    [one] = [combine_estimates([estimate(0.0100, 0.0007)])]
    assert (one.damping_ratio, one.damping_ratio_std, one.dof, one.estimates) == (0.0100, 0.0007, 9, 1)
    # agreeing stretches: the median, √(π/2) × the standard error of their mean, their own 27 dof
    agree = combine_estimates([estimate(z, 0.0007) for z in (0.0097, 0.0100, 0.0104)])
    assert agree.damping_ratio == 0.0100 and not agree.spread_inflated and agree.dof == 27
    assert agree.damping_ratio_std == pytest.approx(np.sqrt(np.pi / 2) * 0.0007 / np.sqrt(3))
    # stretches that disagree beyond their errors: the errors scaled up to the scatter, n − 1 dof
    spread = combine_estimates([estimate(z, 0.0003) for z in (0.0080, 0.0100, 0.0125)])
    assert spread.spread_inflated and spread.dof == 2
    assert spread.damping_ratio_std == pytest.approx(np.sqrt(np.pi / 2) * np.std([0.008, 0.01, 0.0125], ddof=1)
                                                     / np.sqrt(3))
    identifier = HubModeIdentifier("front/hub_accel", HubModeConfig())
    identifier._setup(FS)
    for z in (0.0080, 0.0100, 0.0125):
        [event] = identifier._report(estimate(z, 0.0003))
    assert event.data["reference"] == {**spread.as_dict(), "used": True} and identifier.reference == (F_H, 0.0100, 3)
    # estimates that disagree so much that the combined ζ is too uncertain: not used (the twin's mode or null)
    for z in (0.004, 0.02):
        [event] = identifier._report(estimate(z, 0.0003))
    assert event.data["reference"]["used"] is False and identifier.reference is None


# ------------------------------------------------------------ issue 15: refusals, stabilisation, speed-ups
def test_prepare_is_the_zero_phase_butterworth_band_pass_then_decimation():
    from scipy import signal

    x = base_excited_hub(2.0, FS, [StructuralMode(F_H, 0.01, 1.0)], seed=105)
    y, rate = oma.prepare(x, FS, BAND)
    sos = signal.butter(4, BAND, "bandpass", fs=FS, output="sos")
    reference = signal.sosfiltfilt(sos, x)[::4][64:]
    assert rate == FS / 4
    assert np.std(y - reference[:y.size]) < 1e-3 * np.std(reference)
    frequencies = np.linspace(10.0, FS / 2 - 10.0, 301)
    _, response = signal.sosfreqz(sos, worN=frequencies, fs=FS)
    assert np.allclose(oma.butterworth_bandpass_power(frequencies, FS, *BAND), np.abs(response) ** 2, atol=1e-12)


def test_batched_poles_are_those_of_each_hankel_alone():
    params = oma.SSIParameters()
    hankels = []
    for seed in (106, 107):
        y, rate = oma.prepare(base_excited_hub(2.0, FS, two_modes(0.08), seed=seed), FS, BAND)
        rows = oma.block_rows_for(rate, F_H, params)
        hankels.append(oma.block_hankel(oma.output_covariances(y, 2 * rows - 1), rows))
    batch = oma.ssi_poles_batch(np.array(hankels), 1, rate, params.orders, BAND, params.max_damping)
    for hankel, poles in zip(hankels, batch, strict=True):
        alone = oma.ssi_poles(hankel, 1, rate, params.orders, BAND, params.max_damping)
        assert [p.order for p in poles] == [p.order for p in alone] == list(params.orders)
        for a, b in zip(poles, alone, strict=True):
            assert np.allclose(np.sort(a.frequency_hz), np.sort(b.frequency_hz), rtol=1e-9)
            assert np.allclose(np.sort(a.damping_ratio), np.sort(b.damping_ratio), rtol=1e-6)


def test_a_dominant_mode_whose_damping_wanders_over_the_orders_is_still_found():
    # ζ of the hub–rim mode moves 10-12 % between model orders here: the old tolerance (10 %) kept it stable at two
    # orders only, dropped it, and reported the weaker second mode 8 % below as the hub–rim mode
    modes = [StructuralMode(1637.0750837816481, 0.010263729129439257, 0.7575747655426609),
             StructuralMode(1506.1090770791163, 0.012048173689995074, 0.24242523445733907)]
    x = base_excited_hub(7.4262324531166595, FS, modes, seed=700_021, road_corner_hz=319.3405246242984,
                         noise_relative=0.017363799249632394)
    [event] = feed(HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=1651.24)), x)
    assert event.data["frequency_hz"] == pytest.approx(1637.08, rel=0.005)
    assert event.data["damping_ratio"] == pytest.approx(0.010264, rel=0.15)
    assert [round(o["frequency_hz"] / 1506.11, 2) for o in event.data["other_modes"]] == [1.0]


def test_a_stretch_too_short_for_damping_is_not_identified_kept_and_never_read_as_not_resonant():
    from squealguard.detectors.events import Event
    from squealguard.detectors.resonance import ResonanceDetector
    from squealguard.twin.modal import modal_analysis
    from squealguard.twin.presets import preset

    x = base_excited_hub(8.0, FS, [StructuralMode(F_H, 0.01, 1.0)], seed=108)
    strict = HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H,
                                                                ssi_max_damping_std_relative=1e-6))
    half = x.size // 2
    assert not feed(strict, x[:half]) and not strict.estimates
    [first] = strict.not_identified
    assert first["reason"].startswith("stretch too short") and first["quiet_s"] >= 3.0
    # a refusal interrupted by the end of the data is final; one interrupted by a squeal keeps the data
    assert first["kept"] is False
    strict = HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H,
                                                                ssi_max_damping_std_relative=1e-6))
    for first_sample, last_sample in ((0, half), (half + 1024, x.size)):  # a squeal in between
        for start in range(first_sample, last_sample, 1024):
            strict.feed(SampleBlock(strict.channel, "m/s^2", T0_NS + round(start / FS * NS_PER_S), FS,
                                    x[start:min(start + 1024, last_sample)]))
        strict.pause("squeal")
        strict.feed(SampleBlock(strict.channel, "m/s^2", T0_NS + round(last_sample / FS * NS_PER_S), FS,
                                np.zeros(1024)))
        strict.resume()
    assert [r["kept"] for r in strict.not_identified] == [True, True]
    assert strict.not_identified[1]["quiet_s"] > strict.not_identified[0]["quiet_s"] + 3.0  # the data were kept
    assert strict.status["not_identified"] == 2 and strict.reference is None
    squeal = Event("squeal", "front", T0_NS, T0_NS + NS_PER_S, "front/caliper_accel", {"frequency_hz": 1700.0})
    assert ResonanceDetector(None, strict).assess(squeal).data["resonant"] is None  # unknown, not "not resonant"
    twin = ResonanceDetector(modal_analysis(preset("bicycle")).hub_mode, strict).assess(squeal).data
    assert twin["hub_frequency_source"] == "twin" and twin["resonant"] is True
    # the default threshold identifies the same data
    [event] = feed(HubModeIdentifier("front/hub_accel", HubModeConfig(expected_frequency_hz=F_H)), x)
    assert event.data["damping_ratio"] == pytest.approx(0.01, rel=0.15)
