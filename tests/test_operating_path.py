"""The predicted twist's gain along an event's operating points from few modal analyses (twin.operating_path)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from squealguard.detectors.context import BrakeContext
from squealguard.twin.operating_path import values_along_path

from squealguard.service.twin_stage import (
    PREDICTED_GAIN_MAX_SPAN,
    PREDICTED_GAIN_STEPS,
    PREDICTED_GAIN_TOLERANCE,
    TwinStage,
)
from squealguard.service.wheel_config import wheel_config


@pytest.fixture(scope="module")
def gain():
    """The twin stage's gain (predicted twist per caliper acceleration) of the default bicycle wheel."""
    installation = {"piston_area_m2": 3.0e-4, "k3_relative_per_kelvin": -1.96e-3}
    config = wheel_config("front", None, {"twin_preset": "bicycle", "twin": {"k3": 1.545e6},
                                          "installation": installation})
    return TwinStage(config, BrakeContext("front"))._twist_per_caliper_accel


def _drag(count: int, seed: int) -> np.ndarray:
    """A drag's operating points in 0.1 s bins: the disc warming through the hub–rim resonance, sensor noise of
    a few hundredths on pressure and speed (as the shipped recordings' slow channels)."""
    noise = np.random.default_rng(seed).normal(size=(count, 3))
    points = np.column_stack([np.full(count, 20.0), np.full(count, 40.0), np.linspace(0.0, 60.0, count)])
    return np.round(points + noise * [0.02, 0.03, 0.05], 2)


def test_the_gain_along_a_resonant_drag_matches_every_bins_modal_analysis_from_few_of_them(gain):
    points = _drag(150, 1)
    exact = np.array([gain(p) for p in points])
    assert exact.max() / exact.min() > 1.8 and 10 < np.argmax(exact) < 140  # through the resonance's peak
    found = values_along_path(points, gain, PREDICTED_GAIN_STEPS, PREDICTED_GAIN_TOLERANCE, PREDICTED_GAIN_MAX_SPAN)
    assert found.evaluations <= 50  # against 150 modal analyses, one per bin
    assert np.max(np.abs(found.values / exact - 1)) < 3 * PREDICTED_GAIN_TOLERANCE
    # the noise's effect is kept (the robust peak reads the bins' scatter as its uncertainty)
    scatter = np.diff(exact, 2) / exact[1:-1]
    assert np.corrcoef(scatter, np.diff(found.values, 2) / found.values[1:-1])[0, 1] > 0.9


def test_points_without_an_answer_are_never_interpolated_across():
    points = np.column_stack([np.linspace(-1.0, 1.0, 41), np.zeros(41)])

    def quantity(point: np.ndarray) -> float:
        return math.nan if point[0] < 0.3 else 1.0 + point[0] ** 2

    found = values_along_path(points, quantity, np.array([0.01, 0.01]))
    answered = points[:, 0] >= 0.3
    assert np.all(np.isnan(found.values[~answered]))
    assert np.allclose(found.values[answered], 1.0 + points[answered, 0] ** 2, rtol=1e-3)


def test_a_coordinate_unknown_for_part_of_the_path_splits_it():
    points = np.column_stack([np.linspace(0.0, 1.0, 33), np.where(np.arange(33) < 16, np.nan, 5.0)])

    def quantity(point: np.ndarray) -> float:
        return 2.0 + point[0] + (0.0 if math.isnan(point[1]) else 0.1 * point[1])

    found = values_along_path(points, quantity, np.array([0.01, 0.01]))
    expected = 2.0 + points[:, 0] + np.where(np.isnan(points[:, 1]), 0.0, 0.5)
    assert np.allclose(found.values, expected, rtol=1e-9)
