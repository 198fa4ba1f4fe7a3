"""A wheel's risk: one definition, computed in one place from the event store (docs/risk.md).

Every output that shows a wheel's damage, remaining life or risk level (``replay``, ``monitor``,
``batch``, ``report``, ``wheel show``/``wheel list`` and the Zenoh state) shows a :class:`WheelRisk`
made here by :func:`wheel_risk` from what the store holds for the wheel id:

- the counted events are the wheel's closed squeal events (open events of interrupted runs are
  listed, not counted); the cumulative damage is the sum of their damage, *unknown* if any of them
  has none (``damage`` None, with ``damage_unknown_reason``): the known part is then a lower bound;
- the damage under each S–N curve of the library (``damage_by_sn_curve`` of the events, computed by the
  twin stage at event close) summed the same way, and its range; the level is the nominal curve's, but
  never ``low`` when a curve of the library reaches ``high`` or ``critical`` (then ``elevated``, said why);
- damage rates per hour of squeal, per km (``recording_stats.distance_km``) and per brake application,
  the remaining life at those rates until Miner's sum reaches 1, and the level with the rule that gave
  it (the rule itself is pure: ``squealguard.twin.fatigue.risk_rule``);
- what the damage rests on: when some counted damage comes from a predicted twist (the calibrated virtual
  sensor or the twin alone, no hub accelerometer) the rule says so after its level (``ELEVATED (predicted:
  calibrated virtual sensor): …``) and so does the life (``basis``, ``twist_sources``; docs/sensors.md).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from squealguard.service.life_summary import DAMAGE_BY_SN_CURVE as DAMAGE_BY_SN_CURVE  # the key, re-exported
from squealguard.service.life_summary import TWIST_SOURCE_UNRECORDED, LifeSummary, summarise
from squealguard.service.virtual_sensor import TWIST_SOURCE_MEASURED
from squealguard.twin.fatigue import RISK_THRESHOLDS, RISK_UNKNOWN, remaining_life, risk_rule
from squealguard.twin.sn_library import SN_CURVE_NAMES

#: Version of :meth:`WheelRisk.to_json` (the ``risk`` object of every output).
RISK_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class WheelRisk:
    """A wheel's cumulative damage, damage rates, remaining life and risk level, from its stored life.

    Attributes
    ----------
    wheel_id
        The physical wheel.
    level, rule
        ``critical``, ``high``, ``elevated``, ``low`` or ``unknown``, and the rule that gave it in words.
    squeal_events, open_squeal_events
        Counted closed squeal events; open ones of interrupted runs (not counted).
    damage_unknown_events, damage_unknown_reasons
        Counted events without a damage, and why ((reason, count), most frequent first).
    damage_known
        Sum of the known damages: the cumulative damage when every one is known, else a lower bound.
    damage_by_sn_curve
        (curve name, cumulative damage under it) for every S–N alternative stored for all the known events.
    squeal_hours
        Duration of the counted squeal events, h.
    distance_km, brake_applications
        Over the wheel's stored recordings (None when a recording did not record it).
    recordings
        Recordings the wheel has data or events in.
    has_data
        False when the store holds neither events nor data seconds of the wheel (then everything is unknown).
    notes
        What else a reader should know (events without S–N alternatives, open events).
    twist_sources
        (source, count) of the counted events with a known damage, by where their twist came from (``hub
        accelerometer``, ``calibrated virtual sensor``, ``twin only (uncalibrated)``): what the damage rests on.
    """

    wheel_id: str
    level: str
    rule: str
    squeal_events: int
    open_squeal_events: int
    damage_unknown_events: int
    damage_unknown_reasons: tuple[tuple[str, int], ...]
    damage_known: float
    damage_by_sn_curve: tuple[tuple[str, float], ...]
    level_by_sn_curve: tuple[tuple[str, str], ...]
    squeal_hours: float
    distance_km: float | None
    brake_applications: int | None
    recordings: int
    has_data: bool = True
    notes: tuple[str, ...] = ()
    twist_sources: tuple[tuple[str, int], ...] = ()

    # -- derived values ----------------------------------------------------------------------------------------
    @property
    def damage_is_known(self) -> bool:
        """True when the store has data of the wheel and every counted event's damage is known."""
        return self.has_data and self.damage_unknown_events == 0

    @property
    def cumulative_damage(self) -> float | None:
        """Miner's sum over the counted events; None when any of their damage is unknown or nothing is stored."""
        return self.damage_known if self.damage_is_known else None

    @property
    def damage_range(self) -> tuple[float, float] | None:
        """(min, max) of the cumulative damage over the S–N alternatives (None: unknown or not stored)."""
        if self.cumulative_damage is None or len(self.damage_by_sn_curve) < 2:
            return None
        values = [v for _, v in self.damage_by_sn_curve]
        return min(values), max(values)

    def _rate(self, per: float | None) -> float | None:
        if self.cumulative_damage is None or per is None or per <= 0:
            return None
        return self.cumulative_damage / per

    @property
    def damage_rate_per_squeal_h(self) -> float | None:
        return self._rate(self.squeal_hours)

    @property
    def damage_rate_per_km(self) -> float | None:
        return self._rate(self.distance_km)

    @property
    def damage_rate_per_brake_application(self) -> float | None:
        return self._rate(self.brake_applications)

    @property
    def remaining_life_squeal_h(self) -> float | None:
        """Hours of squeal at the observed rate until Miner's sum reaches 1 (None: no rate, or damage unknown)."""
        return None if self.cumulative_damage is None else remaining_life(self.cumulative_damage,
                                                                          self.damage_rate_per_squeal_h)

    @property
    def remaining_life_km(self) -> float | None:
        return None if self.cumulative_damage is None else remaining_life(self.cumulative_damage,
                                                                          self.damage_rate_per_km)

    @property
    def remaining_life_brake_applications(self) -> float | None:
        return None if self.cumulative_damage is None else remaining_life(self.cumulative_damage,
                                                                          self.damage_rate_per_brake_application)

    @property
    def remaining_life_reason(self) -> str | None:
        """Why the remaining life is unknown (None when it is known)."""
        if self.remaining_life_squeal_h is not None:
            return None
        if not self.has_data:
            return "no data of this wheel in the store"
        if self.cumulative_damage is None:
            return "damage unknown"
        if self.squeal_hours <= 0:
            return "no damage rate: no squeal stored"
        return "no damage rate: the squeal did no damage"

    @property
    def basis(self) -> str | None:
        """What the known damage rests on when it is not all measured: ``predicted: calibrated virtual sensor``,
        ``partly predicted: 2 of 5 events by the twin only (uncalibrated)``; None when every counted damage
        comes from the hub accelerometer (or none is known)."""
        return twist_basis(self.twist_sources)

    # -- output ------------------------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The ``risk`` object every output carries (docs/risk.md); JSON-ready, no NaN."""
        damage_range = self.damage_range
        return {
            "schema": "squealguard.risk", "schema_version": RISK_SCHEMA_VERSION,
            "wheel_id": self.wheel_id, "level": self.level, "rule": self.rule,
            "cumulative_damage": self.cumulative_damage, "cumulative_damage_known": self.damage_known,
            "damage_known": self.cumulative_damage is not None,
            "damage_unknown_events": self.damage_unknown_events,
            "damage_unknown_reasons": dict(self.damage_unknown_reasons),
            "damage_by_sn_curve": dict(self.damage_by_sn_curve),
            "damage_range": None if damage_range is None else list(damage_range),
            "level_by_sn_curve": dict(self.level_by_sn_curve),
            "squeal_events": self.squeal_events, "open_squeal_events": self.open_squeal_events,
            "squeal_hours": self.squeal_hours, "distance_km": self.distance_km,
            "brake_applications": self.brake_applications, "recordings": self.recordings,
            "damage_rate_per_squeal_h": self.damage_rate_per_squeal_h,
            "damage_rate_per_km": self.damage_rate_per_km,
            "damage_rate_per_brake_application": self.damage_rate_per_brake_application,
            "remaining_life_squeal_h": self.remaining_life_squeal_h,
            "remaining_life_km": self.remaining_life_km,
            "remaining_life_brake_applications": self.remaining_life_brake_applications,
            "remaining_life_reason": self.remaining_life_reason,
            "thresholds": [{"level": level, "cumulative_damage_at_least": d, "remaining_life_squeal_h_below": h}
                           for level, d, h in RISK_THRESHOLDS],
            "notes": list(self.notes),
            "twist_sources": dict(self.twist_sources), "basis": self.basis,
        }

    def damage_text(self) -> str:
        """``0.00105 (S–N 0.00031–0.031)``, or ``unknown (≥ 0.00105 known; 2 events: no geometry)``."""
        if self.cumulative_damage is None:
            if not self.has_data:
                return "unknown (no data of this wheel in the store)"
            reasons = "; ".join(f"{n}× {r}" for r, n in self.damage_unknown_reasons)
            return (f"unknown (≥ {self.damage_known:.3g} known; {self.damage_unknown_events} of "
                    f"{self.squeal_events} events without damage: {reasons})")
        text = f"{self.cumulative_damage:.3g}"
        if self.damage_range is not None:
            text += f" (S–N range {self.damage_range[0]:.2g}–{self.damage_range[1]:.2g})"
        return text

    def life_text(self, number: Callable[[float], str] = "{:.3g}".format) -> str:
        """``7.9 h of squeal, 380 km, 4.1e3 brake applications`` or ``unknown (no damage rate: …)``.

        ``number`` writes each figure (the report caps them: ``> 10⁶``).
        """
        if self.remaining_life_squeal_h is None:
            return f"unknown ({self.remaining_life_reason})"
        parts = [f"{number(self.remaining_life_squeal_h)} h of squeal"]
        if self.remaining_life_km is not None:
            parts.append(f"{number(self.remaining_life_km)} km")
        if self.remaining_life_brake_applications is not None:
            parts.append(f"{number(self.remaining_life_brake_applications)} brake applications")
        return ", ".join(parts) + ("" if self.basis is None else f" ({self.basis})")

    def rates_text(self) -> str:
        rates = [(self.damage_rate_per_squeal_h, "per hour of squeal"), (self.damage_rate_per_km, "per km"),
                 (self.damage_rate_per_brake_application, "per brake application")]
        known = [f"{r:.3g} {unit}" for r, unit in rates if r is not None]
        return ", ".join(known) if known else "unknown"

    def one_line(self) -> str:
        """The risk in one line: level and rule, damage with its S–N range, remaining life."""
        levels = sorted(set(dict(self.level_by_sn_curve).values()) - {self.level}, key=_severity)
        spread = f"; under the S–N alternatives {'/'.join(lv.upper() for lv in levels)}" if levels else ""
        return (f"risk {self.rule}{spread}; cumulative damage {self.damage_text()}, "
                f"remaining life {self.life_text()}")


def _severity(level: str) -> int:
    order = ["low", *(lv for lv, _, _ in reversed(RISK_THRESHOLDS))]
    return order.index(level) if level in order else -1


# -- computing ---------------------------------------------------------------------------------------------------
def risk_from_life(wheel_id: str, events: Iterable[Mapping[str, Any]],
                   stats: Iterable[Mapping[str, Any]]) -> WheelRisk:
    """The risk of a wheel from its stored events and ``recording_stats`` rows (the rule of docs/risk.md).

    Parameters
    ----------
    wheel_id
        The wheel.
    events
        Its stored events (``EventStore.events`` dicts); events of other wheels and other kinds are ignored.
    stats
        ``EventStore.recording_stats`` rows; rows of other wheels are ignored.
    """
    return risk_from_summary(wheel_id, summarise(events, wheel_id), stats)


def risk_from_summary(wheel_id: str, life: LifeSummary, stats: Iterable[Mapping[str, Any]]) -> WheelRisk:
    """The risk of a wheel from the summary of its counted squeal events (:func:`risk_from_life`'s rule).

    ``life``: the merged summaries of the wheel's counted recordings (``EventStore.wheel_life``), exact sums:
    the same risk, bit for bit, as from the events themselves.
    """
    rows = [s for s in stats if s.get("wheel_id") == wheel_id]
    unknown = life.unknown_counts()
    damage_known = life.damage_known
    squeal_hours = life.squeal_hours
    notes: list[str] = []
    by_curve: list[tuple[str, float]] = []
    missing = life.without_curves
    without: list[str] = []  # curves some stored event has no damage for (stored before the curve existed)
    for name in SN_CURVE_NAMES:
        if name == "nominal":
            by_curve.append((name, damage_known))
        elif not missing:
            if life.curve_events.get(name, 0) < life.known_events:
                without.append(name)
                continue
            by_curve.append((name, math.fsum(life.curve_partials.get(name, ()))))
    if missing:
        notes.append(f"{missing} events were stored without their damage under the S–N alternatives "
                     "(replay them for the range)")
    if without:
        notes.append(f"S–N curves {', '.join(without)} left out of the range: some events were stored before them "
                     "(replay them)")
    if life.open_events:
        notes.append(f"{life.open_events} squeal events of interrupted runs are still open (no end, no damage): "
                     "not counted")
    recordings_with_events = life.recordings
    with_stats = {s["recording_id"] for s in rows}
    complete_stats = bool(rows) and recordings_with_events <= with_stats
    distances = [s.get("distance_km") for s in rows]
    distance = (math.fsum(distances) if complete_stats and all(d is not None for d in distances) else None)
    applications = sum(int(s["brake_applications"]) for s in rows) if complete_stats else None
    counted = life.closed_events
    has_data = bool(counted) or any((s.get("data_seconds") or 0) > 0 for s in rows)
    unknown_total = sum(n for _, n in unknown)
    unknown_text = None
    if unknown:
        unknown_text = f"{unknown_total} of {counted} squeal events ({', '.join(r for r, _ in unknown)})"
    if not has_data:
        level, rule = RISK_UNKNOWN, "UNKNOWN: no data of this wheel in the store"
        levels = tuple((name, RISK_UNKNOWN) for name, _ in by_curve)
        unknown_count = 0
    else:
        level, rule = risk_rule(damage_known, _life(damage_known, squeal_hours), unknown_text)
        levels = tuple((name, risk_rule(d, _life(d, squeal_hours), unknown_text)[0]) for name, d in by_curve)
        unknown_count = unknown_total
        level, rule = _spread_floor(level, rule, levels)
    sources = tuple(sorted(life.twist_sources.items(), key=lambda item: (-item[1], item[0])))
    return WheelRisk(wheel_id, level, _with_basis(rule, sources), counted, life.open_events, unknown_count,
                     tuple(Counter(dict(unknown)).most_common()), damage_known, tuple(by_curve), levels,
                     squeal_hours, distance, applications, len(recordings_with_events | with_stats), has_data,
                     tuple(notes), sources)


def twist_basis(sources: Iterable[tuple[str, int]]) -> str | None:
    """:attr:`WheelRisk.basis` of (twist source, events) counts."""
    counts = [(source, n) for source, n in sources if n]
    predicted = [(source, n) for source, n in counts if source not in (TWIST_SOURCE_MEASURED, TWIST_SOURCE_UNRECORDED)]
    if not predicted:
        return None
    if len(predicted) == len(counts) == 1:
        return f"predicted: {predicted[0][0]}"
    total = sum(n for _, n in counts)
    return "partly predicted: " + ", ".join(f"{n} of {total} events by the {source}" for source, n in predicted)


def _with_basis(rule: str, sources: tuple[tuple[str, int], ...]) -> str:
    """The rule with what the damage rests on after its level: ``ELEVATED (predicted: calibrated virtual sensor):
    …``, unchanged when every known damage was measured by the hub accelerometer."""
    basis = twist_basis(sources)
    if basis is None:
        return rule
    level, colon, rest = rule.partition(":")
    return f"{level} ({basis}){colon}{rest}"


def _spread_floor(level: str, rule: str, levels: tuple[tuple[str, str], ...]) -> tuple[str, str]:
    """Never ``low`` when an S–N curve of the library already gives ``high`` or ``critical``: ``elevated``.

    The level stays the nominal curve's otherwise (the range and each curve's level are reported beside it).
    """
    severe = [name for name, lv in levels if lv in ("high", "critical")]
    if level != "low" or not severe:
        return level, rule
    return "elevated", (f"ELEVATED: the S–N spread reaches HIGH or above under {', '.join(severe)} "
                        f"(nominal curve: {rule})")


def _life(damage: float, squeal_hours: float) -> float | None:
    return remaining_life(damage, damage / squeal_hours if squeal_hours > 0 else None)


def wheel_risk(store: Any, wheel_id: str) -> WheelRisk:
    """The risk of ``wheel_id`` from what ``store`` (an ``EventStore``) holds: the one definition.

    Reads only what the rule needs: the summaries of the wheel's counted recordings (``EventStore.wheel_life``,
    kept by the store at each write: one row per recording, not per event) and its ``recording_stats`` rows.
    The pipeline recomputes the risk at each closed squeal, and ``wheel list`` for every wheel of a fleet
    (``benchmarks/store_scale.py``, ``benchmarks/risk.py``).
    """
    return risk_from_summary(wheel_id, store.wheel_life(wheel_id), store.recording_stats(wheel_id=wheel_id))
