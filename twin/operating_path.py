"""A twin quantity along a path of operating points, from few evaluations: adaptive cubic Hermite interpolation.

The twin stage needs the twin's gain (e.g. the predicted twist per caliper acceleration) at every 0.1 s bin of a
squeal event, each at the bin's measured operating point (brake pressure, wheel speed, disc temperature). One
evaluation is a modal analysis (≈ 3 ms); the operating point changes from bin to bin (the slow channels' noise and
the disc warming), so a cache on the rounded point rarely repeats.

The bins' points lie on a path: a slow drift (the disc warming, the wheel slowing) plus sensor noise of a few
hundredths across it. :func:`values_along_path` evaluates the quantity exactly, with its gradient (forward
differences, one evaluation per coordinate), at a few anchor bins, and in between

- along the straight segment from one anchor's point to the next: the cubic Hermite polynomial through both
  values with the gradients' slopes along the segment (exact to third order along the path, so a squeal sweeping
  the flank of the hub–rim resonance is followed),
- across it (the bin's deviation from the segment, mostly sensor noise): the gradients blended linearly (the
  noise's first-order effect is kept: the bin-to-bin scatter of the exact values, which the twin stage's robust
  statistic reads as its uncertainty, stays).

An interval between two anchors is accepted when the interpolation at its middle bin, evaluated exactly, agrees
within ``tolerance`` (relative) and it spans at most ``max_span`` bins; otherwise it is split there and the middle
bin becomes an anchor. Bins without an answer (NaN) are never interpolated across: intervals touching one are
split down to single bins. Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class PathValues:
    """A quantity at every point of a path."""

    values: NDArray  # one per point (NaN: no answer there)
    exact: NDArray  # True where the value was evaluated, not interpolated
    evaluations: int  # calls of the quantity (anchors, their gradients and the checks)


def values_along_path(points: NDArray, quantity: Callable[[NDArray], float], steps: NDArray,
                      tolerance: float = 1e-3, max_span: int = 32) -> PathValues:
    """A scalar ``quantity`` at every row of ``points`` from few evaluations (module docstring).

    Parameters
    ----------
    points
        (n, d) operating points in path order (NaN: that coordinate is unknown at that point; it is then held).
    quantity
        The quantity at one point (a length-d array, NaN where unknown); NaN where it has no answer.
    steps
        Forward-difference step of each coordinate, in its units (a backward step where the forward one has no
        answer).
    tolerance
        Largest relative error accepted at an interval's checked middle point.
    max_span
        Longest interval (in points) interpolated without a further check.
    """
    points = np.asarray(points, dtype=float)
    steps = np.asarray(steps, dtype=float)
    n = points.shape[0]
    values = np.full(n, np.nan)
    exact = np.zeros(n, dtype=bool)
    known = np.isfinite(points)
    held = np.where(known, points, 0.0)  # unknown coordinates contribute no difference
    calls = 0
    gradients: dict[int, NDArray | None] = {}

    def evaluate(point: NDArray) -> float:
        nonlocal calls
        calls += 1
        value = float(quantity(point))
        return value if math.isfinite(value) else math.nan

    def at(i: int) -> float:
        if not exact[i]:
            values[i] = evaluate(points[i])
            exact[i] = True
        return float(values[i])

    def gradient(i: int) -> NDArray | None:
        """The quantity's gradient at point i (None: no answer there or at both neighbours of a coordinate)."""
        if i not in gradients:
            centre = at(i)
            slope: NDArray | None = np.zeros(points.shape[1])
            if not math.isfinite(centre):
                slope = None
            for k in range(points.shape[1]):
                if slope is None or not known[i, k]:
                    continue
                for step in (steps[k], -steps[k]):
                    moved = points[i].copy()
                    moved[k] += step
                    value = evaluate(moved)
                    if math.isfinite(value):
                        slope[k] = (value - centre) / step
                        break
                else:
                    slope = None
            gradients[i] = slope
        return gradients[i]

    def interpolate(i: int, j: int, k: NDArray) -> NDArray:
        gi, gj = gradients[i], gradients[j]
        assert gi is not None and gj is not None
        w = (k - i) / (j - i)
        segment = held[j] - held[i]
        slope_i, slope_j = float(gi @ segment), float(gj @ segment)
        along = ((2 * w**3 - 3 * w**2 + 1) * values[i] + (w**3 - 2 * w**2 + w) * slope_i
                 + (3 * w**2 - 2 * w**3) * values[j] + (w**3 - w**2) * slope_j)
        across = held[k] - (held[i] + w[:, None] * segment)
        blended = (1 - w)[:, None] * gi + w[:, None] * gj
        return along + np.sum(blended * across, axis=1)

    stack = [(0, n - 1)] if n > 1 else []
    if n == 1:
        at(0)
    while stack:
        i, j = stack.pop()
        if j - i <= 1:
            at(i), at(j)
            continue
        m = (i + j) // 2
        accepted = False
        same_coordinates = bool(np.all(known[i:j + 1] == known[i]))  # one coordinate unknown for part: split
        if j - i <= max_span and same_coordinates and gradient(i) is not None and gradient(j) is not None \
                and math.isfinite(at(m)):
            estimate = float(interpolate(i, j, np.array([m]))[0])
            accepted = abs(estimate - values[m]) <= tolerance * abs(values[m])
        if accepted:
            inner = np.arange(i + 1, j)
            inner = inner[~exact[inner]]
            values[inner] = interpolate(i, j, inner)
        else:
            stack += [(m, j), (i, m)]
    return PathValues(values, exact, calls)
