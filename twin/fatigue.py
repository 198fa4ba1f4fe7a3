"""Spoke fatigue: Goodman mean-stress correction, Basquin S–N with an endurance
knee, and Miner's sum.

S–N data for spokes are not published. The defaults below are assumptions
(order-of-magnitude values for cold-drawn stainless spokes, nominal stress, the
notch effect of elbow and thread folded into a low endurance amplitude); set
your own from a fatigue test of the spoke in use.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.parameters import ParameterError


@dataclass(frozen=True)
class SNCurve:
    """Basquin S–N curve for fully reversed stress amplitude, with a knee.

    ``N(σ) = knee_cycles (σ / endurance_amplitude_pa)^(−slope)`` above the knee
    amplitude; below it the slope ``slope_after_knee`` applies (Haibach), or no
    damage at all when ``slope_after_knee`` is None (a hard endurance limit).
    """

    endurance_amplitude_pa: float = 60e6
    knee_cycles: float = 2e6
    slope: float = 5.0
    slope_after_knee: float | None = 9.0
    ultimate_strength_pa: float = 1200e6

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if value is None and key == "slope_after_knee":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"S–N parameter '{key}' must be a finite number > 0, got {value!r}")

    def goodman_amplitude(self, amplitude_pa: ArrayLike, mean_pa: ArrayLike) -> NDArray:
        """Equivalent fully reversed amplitude σ_a / (1 − σ_m/σ_u) (σ_m ≥ σ_u: infinite)."""
        amplitude = np.asarray(amplitude_pa, dtype=float)
        factor = 1.0 - np.asarray(mean_pa, dtype=float) / self.ultimate_strength_pa
        with np.errstate(divide="ignore"):
            return np.where(factor > 0, amplitude / np.where(factor > 0, factor, 1.0), np.inf)

    def cycles_to_failure(self, amplitude_pa: ArrayLike) -> NDArray:
        """N(σ_a) for fully reversed amplitudes (inf below a hard endurance limit)."""
        sigma = np.asarray(amplitude_pa, dtype=float)
        ratio = np.maximum(sigma, 0.0) / self.endurance_amplitude_pa
        with np.errstate(divide="ignore"):
            above = self.knee_cycles * ratio ** (-self.slope)
            if self.slope_after_knee is None:
                below = np.full_like(ratio, np.inf)
            else:
                below = self.knee_cycles * ratio ** (-self.slope_after_knee)
        return np.where(ratio >= 1.0, above, below)

    def damage(self, amplitude_pa: ArrayLike, mean_pa: ArrayLike, counts: ArrayLike = 1.0) -> float:
        """Miner's sum Σ n_i / N_i over cycles of given amplitude, mean and count."""
        equivalent = self.goodman_amplitude(amplitude_pa, mean_pa)
        n = np.asarray(counts, dtype=float)
        return float(np.sum(n / self.cycles_to_failure(equivalent)))

    def as_dict(self) -> dict[str, float | None]:
        return asdict(self)
