"""A wheel's stored life in a few numbers: what its risk needs, summed exactly, mergeable across recordings.

The event store keeps one :class:`LifeSummary` per recording and wheel (``life_summaries``, docs/store.md),
rewritten in the transaction that writes the recording's events. A wheel's risk
(``squealguard.service.risk.risk_from_summary``) merges the summaries of its counted recordings instead of
reading every event: ``wheel list``, ``wheel show`` and the risk at each closed squeal cost the wheel's
recordings, not its events.

The sums are exact: each is kept as Shewchuk's non-overlapping partials (the algorithm of ``math.fsum``),
so ``math.fsum`` of the merged partials is bit for bit the ``math.fsum`` over the events themselves,
whatever the order in which recordings are merged.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from squealguard.detectors.events import DAMAGE, DAMAGE_UNKNOWN_REASON
from squealguard.ingest.blocks import NS_PER_S
from squealguard.service.virtual_sensor import TWIST_SOURCE_MEASURED

#: Event data key: the event's damage under each S–N alternative, {name: damage} (twin stage).
DAMAGE_BY_SN_CURVE = "damage_by_sn_curve"
#: Version of :meth:`LifeSummary.to_json` (``life_summaries.life``); another one is rebuilt from the events.
#: 2: ``twist_sources`` (what the known damages rest on: hub accelerometer or a prediction).
LIFE_SUMMARY_VERSION = 2
#: Event data key: where the event's twist came from (``service.virtual_sensor``: ``hub accelerometer``,
#: ``calibrated virtual sensor``, ``twin only (uncalibrated)``).
TWIST_SOURCE = "twist_source"
#: :func:`twist_source_of` an event stored before ``twist_source`` without a measured twist.
TWIST_SOURCE_UNRECORDED = "not recorded"


def add_exact(partials: list[float], value: float) -> None:
    """Add ``value`` to the exact sum held by ``partials`` (non-overlapping floats, Shewchuk's ``msum``)."""
    i = 0
    x = value
    for y in partials:
        if abs(x) < abs(y):
            x, y = y, x
        hi = x + y
        lo = y - (hi - x)
        if lo:
            partials[i] = lo
            i += 1
        x = hi
    partials[i:] = [x]


def exact_sum(values: Iterable[float]) -> list[float]:
    """The partials of the exact sum of ``values`` (``math.fsum(partials) == math.fsum(values)``)."""
    partials: list[float] = []
    for value in values:
        add_exact(partials, float(value))
    return partials


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def unknown_reason(data: Mapping[str, Any]) -> str:
    """Why a closed squeal's damage is unknown, in words (its ``damage_unknown_reason`` or twin note)."""
    reason = data.get(DAMAGE_UNKNOWN_REASON)
    if reason:
        return str(reason)
    for note in data.get("twin_notes") or ():
        if "damage" in str(note):
            return str(note)
    return "damage not computed"


def twist_source_of(data: Mapping[str, Any]) -> str:
    """Where a squeal's twist (so its damage) came from: its ``twist_source``; of an event stored before that key,
    the hub accelerometer when it has a measured twist, else ``not recorded`` (not said to be predicted)."""
    source = data.get(TWIST_SOURCE)
    if isinstance(source, str) and source:
        return source
    return TWIST_SOURCE_MEASURED if data.get("twist_measured_rad") is not None else TWIST_SOURCE_UNRECORDED


class StaleSummaryError(ValueError):
    """A stored summary of another :data:`LIFE_SUMMARY_VERSION` (rebuilt from the events)."""


@dataclass
class LifeSummary:
    """The counted squeal events of a wheel (of one recording, or merged over several), as the risk needs them.

    Attributes
    ----------
    closed_events, open_events
        Closed squeal events (counted) and open ones (of interrupted runs: listed, not counted).
    known_events
        Closed squeal events with a known damage.
    damage_partials
        Exact sum of their damage (partials; :attr:`damage_known` is its value).
    squeal_s_partials
        Exact sum of the closed events' durations, s.
    without_curves
        Known events stored without their damage under the S–N alternatives (no ``damage_by_sn_curve``).
    curve_events, curve_partials
        Per S–N curve name: known events with a damage under it, and the exact sum of those damages.
    unknown
        Per reason of an unknown damage: [count, start_ns, event_id] of its first event (for the order).
    twist_sources
        Known events by where their twist came from (:func:`twist_source_of`): what the damage rests on.
    recordings
        Recordings with closed squeal events.
    """

    closed_events: int = 0
    open_events: int = 0
    known_events: int = 0
    damage_partials: list[float] = field(default_factory=list)
    squeal_s_partials: list[float] = field(default_factory=list)
    without_curves: int = 0
    curve_events: dict[str, int] = field(default_factory=dict)
    curve_partials: dict[str, list[float]] = field(default_factory=dict)
    unknown: dict[str, list[Any]] = field(default_factory=dict)
    recordings: set[str] = field(default_factory=set)
    twist_sources: dict[str, int] = field(default_factory=dict)
    _merged: bool = field(default=False, repr=False, compare=False)  # partials concatenated by merge()

    @property
    def damage_known(self) -> float:
        return math.fsum(self.damage_partials)

    @property
    def squeal_hours(self) -> float:
        return math.fsum(self.squeal_s_partials) / 3600.0

    def unknown_counts(self) -> list[tuple[str, int]]:
        """(reason, count) in the order of each reason's first event (start time, event id)."""
        ordered = sorted(self.unknown.items(), key=lambda item: (item[1][1], item[1][2]))
        return [(reason, int(first[0])) for reason, first in ordered]

    def add_event(self, event: Mapping[str, Any]) -> None:
        """Count one squeal event (a dictionary of ``EventStore.events``/``risk_events``)."""
        if self._merged:  # add_exact needs non-overlapping partials
            self._normalise()
        if event.get("end_ns") is None:
            self.open_events += 1
            return
        data = event["data"]
        self.closed_events += 1
        self.recordings.add(str(event.get("recording_id")))
        add_exact(self.squeal_s_partials, (event["end_ns"] - event["start_ns"]) / NS_PER_S)
        damage = data.get(DAMAGE)
        if damage is None:
            self._count_unknown(unknown_reason(data), 1, [event["start_ns"], str(event["event_id"])])
            return
        self.known_events += 1
        source = twist_source_of(data)
        self.twist_sources[source] = self.twist_sources.get(source, 0) + 1
        add_exact(self.damage_partials, float(damage))
        curves = data.get(DAMAGE_BY_SN_CURVE)
        if not isinstance(curves, Mapping):
            self.without_curves += 1
            return
        for name, value in curves.items():
            if _is_number(value):
                self.curve_events[name] = self.curve_events.get(name, 0) + 1
                add_exact(self.curve_partials.setdefault(name, []), float(value))

    def merge(self, other: LifeSummary) -> None:
        """Add ``other`` (another recording's summary of the same wheel) to this one, exactly.

        The partials are concatenated, not re-added one by one (a wheel list merges tens of thousands): a
        concatenation holds the same exact sum, and ``math.fsum``, which every reader uses, rounds that sum
        correctly whatever the lists look like. A later :meth:`add_event` first makes them non-overlapping again.
        """
        self.closed_events += other.closed_events
        self.open_events += other.open_events
        self.known_events += other.known_events
        self.damage_partials.extend(other.damage_partials)
        self.squeal_s_partials.extend(other.squeal_s_partials)
        self.without_curves += other.without_curves
        for name, count in other.curve_events.items():
            self.curve_events[name] = self.curve_events.get(name, 0) + count
            self.curve_partials.setdefault(name, []).extend(other.curve_partials.get(name, ()))
        self._merged = True
        for reason, (count, *key) in other.unknown.items():
            self._count_unknown(reason, count, key)
        self.recordings |= other.recordings
        for source, count in other.twist_sources.items():
            self.twist_sources[source] = self.twist_sources.get(source, 0) + count

    def _count_unknown(self, reason: str, count: int, key: list[Any]) -> None:
        """``count`` more unknown damages for ``reason``, the first of them at ``key`` (start_ns, event_id)."""
        first = self.unknown.get(reason)
        if first is None:
            self.unknown[reason] = [count, *key]
            return
        first[0] += count
        if key < first[1:]:
            first[1:] = key

    def _normalise(self) -> None:
        """Each sum's partials made non-overlapping again (the same exact sums) after merges."""
        self.damage_partials = exact_sum(self.damage_partials)
        self.squeal_s_partials = exact_sum(self.squeal_s_partials)
        self.curve_partials = {name: exact_sum(p) for name, p in self.curve_partials.items()}
        self._merged = False

    def to_json(self) -> dict[str, Any]:
        """As stored (``life_summaries.life``, JSON); the recordings are the row's own, not stored."""
        if self._merged:
            self._normalise()
        return {"v": LIFE_SUMMARY_VERSION, "closed": self.closed_events, "open": self.open_events,
                "known": self.known_events, "damage": self.damage_partials, "squeal_s": self.squeal_s_partials,
                "without_curves": self.without_curves, "curve_events": self.curve_events,
                "curves": self.curve_partials, "unknown": self.unknown, "twist_sources": self.twist_sources}

    @classmethod
    def from_json(cls, value: Mapping[str, Any], recording_id: str) -> LifeSummary:
        """A stored summary (:meth:`to_json`) of ``recording_id``; another version is a StaleSummaryError."""
        if value.get("v") != LIFE_SUMMARY_VERSION:
            raise StaleSummaryError(f"life summary version {value.get('v')!r}, not {LIFE_SUMMARY_VERSION}")
        summary = cls(int(value["closed"]), int(value["open"]), int(value["known"]),
                      [float(v) for v in value["damage"]], [float(v) for v in value["squeal_s"]],
                      int(value["without_curves"]), {str(k): int(n) for k, n in value["curve_events"].items()},
                      {str(k): [float(v) for v in p] for k, p in value["curves"].items()},
                      {str(k): list(v) for k, v in value["unknown"].items()},
                      twist_sources={str(k): int(n) for k, n in value["twist_sources"].items()})
        if summary.closed_events:
            summary.recordings.add(recording_id)
        return summary


def summarise(events: Iterable[Mapping[str, Any]], wheel_id: str | None = None) -> LifeSummary:
    """The :class:`LifeSummary` of a wheel's stored events (other kinds, and other wheels if given, ignored)."""
    summary = LifeSummary()
    for event in events:
        if event.get("kind") == "squeal" and (wheel_id is None or event.get("wheel_id", wheel_id) == wheel_id):
            summary.add_event(event)
    return summary
