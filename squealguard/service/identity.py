"""Drive identity: a recording's id, and a sketch of its samples that tells one physical drive from another.

The rules are in ``docs/identity.md``. A recording's id is a hash of its content and its vehicle
(:func:`recording_id`). Two files of one drive (the MCAP and the BLF of one test, a re-export) have
different bytes; they are recognised by vehicle, wheel id and overlapping time, and, where both have
samples at the same instants, by the same sample values there: the :class:`SampleSketch` of each
recording keeps the value of every channel at fixed instants of the epoch (every
:data:`SKETCH_STEP_NS`, coarser for long drives), so two sketches can be compared point by point. Two
different drives that claim the same time (simulated drives with one start time, a wrong clock) have
different noise, hence different values, and are kept apart.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from squealguard.ingest.blocks import NS_PER_S, SampleBlock

#: Sketch points start 0.1 s apart on the epoch's grid (t mod 0.1 s = 0) …
SKETCH_STEP_NS = NS_PER_S // 10
#: … and the grid doubles whenever a channel would keep more points than this.
SKETCH_MAX_POINTS = 256
#: Two sketches agree when at least this fraction of their common points has the same value …
SKETCH_AGREEMENT = 0.9
#: … judged on at least this many common points (fewer: time and ids alone decide).
SKETCH_MIN_POINTS = 8
#: Values "the same" within this relative tolerance (one decoding of the same raw samples may round differently).
SKETCH_RELATIVE_TOLERANCE = 1e-6
#: Two recordings of one vehicle and wheel overlap enough to be one drive when the overlap is at least this
#: fraction of the shorter one's span.
MIN_OVERLAP_FRACTION = 0.5


def recording_id(content_id: str, vehicle: str) -> str:
    """Id of a recording: a hash of its content fingerprint and its vehicle (32 hex digits)."""
    return hashlib.sha256(f"{content_id}|{vehicle}".encode()).hexdigest()[:32]


class SampleSketch:
    """The value of each channel at fixed instants of the epoch (a few hundred per channel at most)."""

    def __init__(self, step_ns: int = SKETCH_STEP_NS, max_points: int = SKETCH_MAX_POINTS) -> None:
        self.step_ns = step_ns
        self.max_points = max_points
        self.points: dict[str, dict[int, float]] = {}

    def add(self, block: SampleBlock) -> None:
        """Take the samples nearest to the grid instants inside ``block``."""
        n = block.samples.shape[0]
        if n == 0:
            return
        period_ns = NS_PER_S / block.sample_rate_hz
        first = -(-(block.t0_ns - period_ns / 2) // self.step_ns) * self.step_ns
        end = block.t0_ns + (n - 0.5) * period_ns
        if first >= end:
            return
        points = self.points.setdefault(block.channel, {})
        t = int(first)
        while t < end:
            index = round((t - block.t0_ns) / period_ns)
            if 0 <= index < n:
                value = float(block.samples[index])
                if math.isfinite(value):
                    points[t] = value
            t += self.step_ns
        if len(points) > self.max_points:
            self.coarsen()

    @classmethod
    def merged(cls, sketches: Iterable[Mapping[str, Any] | None]) -> SampleSketch | None:
        """One recording's sketch from its windows' (``to_dict``): their points on the coarsest step among
        them, coarsened as the whole run's would be (the same instants and values); None without any."""
        parts = [s for s in sketches if s]
        if not parts:
            return None
        merged = cls(step_ns=max(int(s["step_ns"]) for s in parts))
        for sketch in parts:
            for channel, points in sketch["channels"].items():
                target = merged.points.setdefault(channel, {})
                target.update({int(t): v for t, v in points if int(t) % merged.step_ns == 0})
        while any(len(p) > merged.max_points for p in merged.points.values()):
            merged.coarsen()
        return merged

    def coarsen(self) -> None:
        """Halve the resolution: double the step and keep the points on it."""
        self.step_ns *= 2
        for channel, points in self.points.items():
            self.points[channel] = {t: v for t, v in points.items() if t % self.step_ns == 0}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (stored with the recording)."""
        return {"step_ns": self.step_ns,
                "channels": {c: [[t, v] for t, v in sorted(p.items())] for c, p in sorted(self.points.items())}}


def compare_sketches(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None) -> tuple[int, int]:
    """(points compared, points that agree) of two sketches (``SampleSketch.to_dict``) on their common instants."""
    if not a or not b:
        return 0, 0
    step = max(int(a.get("step_ns") or 0), int(b.get("step_ns") or 0))
    if step <= 0:
        return 0, 0
    compared = agree = 0
    for channel, points in (a.get("channels") or {}).items():
        other = {int(t): v for t, v in (b.get("channels") or {}).get(channel, [])}
        for t, value in points:
            t = int(t)
            if t % step or t not in other:
                continue
            compared += 1
            scale = max(abs(value), abs(other[t]))
            agree += abs(value - other[t]) <= SKETCH_RELATIVE_TOLERANCE * scale
    return compared, agree


def same_samples(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None) -> bool | None:
    """True if two sketches show the same samples, False if different ones, None if they cannot tell."""
    compared, agree = compare_sketches(a, b)
    if compared < SKETCH_MIN_POINTS:
        return None
    return agree >= SKETCH_AGREEMENT * compared


def overlap_ns(a: tuple[int, int], b: tuple[int, int]) -> int:
    """Length of the common part of two spans [start, end) in ns (0 if none)."""
    return max(0, min(a[1], b[1]) - max(a[0], b[0]))


@dataclass(frozen=True)
class SameDrive:
    """A recording found to be the same physical drive as another one already stored.

    ``counted`` is the recording whose events count (the earlier one, unless the new one covers
    clearly more of the drive); ``duplicate`` the one kept but left out of a wheel's life.
    """

    recording: str  # path of the recording just stored
    other: str  # path of the one stored before
    counted_id: str
    duplicate_id: str
    counted_path: str
    duplicate_path: str
    overlap_s: float
    compared_points: int
    agreeing_points: int

    def note(self) -> str:
        evidence = (f"the same samples at {self.agreeing_points} of {self.compared_points} sketch points"
                    if self.compared_points else "no common sample points to compare")
        return (f"{self.recording} is the same drive as {self.other} (same vehicle and wheel, {self.overlap_s:.1f} s "
                f"of common time, {evidence}): counted once, from {self.counted_path}; the events of "
                f"{self.duplicate_path} are kept as a duplicate, not added to the wheel's life")

    def as_dict(self) -> dict[str, Any]:
        return {"recording": self.recording, "same_drive_as": self.other,
                "counted": {"recording_id": self.counted_id, "path": self.counted_path},
                "duplicate": {"recording_id": self.duplicate_id, "path": self.duplicate_path},
                "overlap_s": self.overlap_s, "compared_points": self.compared_points,
                "agreeing_points": self.agreeing_points, "note": self.note()}


class SketchingSource:
    """A source that sketches its sample blocks as the pipeline reads them (everything else is the source's).

    ``sketch`` is the :class:`SampleSketch` of the last iteration.
    """

    def __init__(self, source: Any) -> None:
        self._source = source
        self.sketch = SampleSketch()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._source, name)

    def __iter__(self) -> Iterator[Any]:
        self.sketch = sketch = SampleSketch()
        for item in self._source:
            if isinstance(item, SampleBlock):
                sketch.add(item)
            yield item
