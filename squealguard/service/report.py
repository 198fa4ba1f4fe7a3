"""``squealguard report``: an HTML page with PNG charts, and the same tables as CSV and Parquet.

What the report shows, for a selection of the store (a wheel, a vehicle, or a campaign: the
recordings whose path contains a name):

- noise occurrence per brake application, SAE J2521 style: the share of brake applications with
  at least one squeal event, per wheel and per recording. The number of applications of a run
  comes from the store's ``recording_stats`` (written by ``squealguard batch``); recordings stored by
  ``replay`` have none and show no occurrence;
- the squeal matrix, SAE J2521 style: events per third-octave band × level class (L_AFmax in dB(A) where a
  microphone gave one, ``spl_dba``, with the 70 dB(A) criterion; else the vibration level, labelled so);
- squeal by brake-application class: drag or deceleration × cold, warm or hot disc (each application classed
  by its own brake state, ``EventStore.brake_applications``), with the occurrence per class;
- squeal events by frequency band (third-octave bands, base 10, nominal centre frequencies) and by disc
  temperature (25 °C classes), brake pressure (5 bar) and speed (10 km/h), each split into events in
  resonance with the hub–rim mode and the others;
- the campaign's history: squeal frequency of every event over time, occurrence per recording;
- squeal frequency against the hub–rim frequency with the resonance band
  (|f_S − f_H| ≤ 2 half-power bandwidths, ``twin.resonance``);
- the cumulative spoke damage of every wheel over its stored life (all its recordings, not only
  the selection) with the risk thresholds, and the wheel's risk (``squealguard.service.risk``: the one
  definition every command shows; level and rule, damage with its S–N range, rates, remaining life).

One unit system (mrad, °C, km/h, bar, dB with its reference); the page's headers are words with units
(:data:`HEADERS`), the CSV's names snake_case with the unit in the name. What of SAE J2521, VDA 303 and VDA 306
each chart follows and where it departs: docs/report.md (and a box on the page).

Only closed squeal events count (an interrupted run's still-open events carry no damage). Numbers
agree with the store: event counts per class sum to the selection's squeal events, a wheel's
cumulative damage, remaining life and risk level are ``wheel_risk(store, wheel_id)``.
"""

from __future__ import annotations

import csv
import html
import itertools
import math
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from squealguard.detectors.acoustics import SQUEAL_CRITERION_DBA
from squealguard.detectors.events import (
    DAMAGE,
    DISTANCE_BANDWIDTHS,
    FREQUENCY_HZ,
    HUB_DAMPING_RATIO,
    HUB_FREQUENCY_HZ,
    LEVEL_DB,
    RESONANT,
    SPL_DBA,
    TWIST_MEASURED_RAD,
    TWIST_PREDICTED_RAD,
    WHEEL_DAMAGE_TOTAL,
)
from squealguard.errors import UsageError
from squealguard.ingest.blocks import NS_PER_S
from squealguard.service.risk import DAMAGE_BY_SN_CURVE, WheelRisk, wheel_risk
from squealguard.service.store import EventStore
from squealguard.twin.fatigue import RISK_THRESHOLDS
from squealguard.twin.resonance import RESONANCE_MAX_BANDWIDTHS

TEMPERATURE_CLASS_C = 25.0
PRESSURE_CLASS_BAR = 5.0
SPEED_CLASS_KMH = 10.0
HTML_MAX_ROWS = 500
RESONANT_COLOUR = "#c0392b"
OTHER_COLOUR = "#2e86c1"
WHEEL_COLOURS = ("#2e86c1", "#e67e22", "#27ae60", "#8e44ad", "#7f8c8d", "#d4ac0d", "#17a589", "#a93226")
#: Third-octave band number n (centre 1000·10^(n/10) Hz) → nominal centre frequency (IEC 61260).
NOMINAL_THIRD_OCTAVE_HZ = {
    -10: 100, -9: 125, -8: 160, -7: 200, -6: 250, -5: 315, -4: 400, -3: 500, -2: 630, -1: 800, 0: 1000,
    1: 1250, 2: 1600, 3: 2000, 4: 2500, 5: 3150, 6: 4000, 7: 5000, 8: 6300, 9: 8000, 10: 10000, 11: 12500,
    12: 16000, 13: 20000,
}
SQUEAL_BANDS = (0, 12)  # 1–16 kHz, the squeal range: always shown
#: Level classes of the squeal matrix: 10 dB wide from the J2521 criterion (dB(A)) up; below it one class.
SPL_CLASS_DB = 10.0
SPL_CLASSES_DBA = (70.0, 80.0, 90.0, 100.0, 110.0)
#: Brake-application classes (the report's own, in the spirit of J2521's drag and deceleration sections and
#: its cold/hot modules): a squeal whose speed falls by more than this share of its start speed (and by more
#: than DRAG_MIN_DROP_KMH) is a deceleration, else a drag; temperature modules by the disc temperature.
DRAG_MAX_DROP_RELATIVE = 0.10
DRAG_MIN_DROP_KMH = 2.0
COLD_BELOW_C = 50.0
HOT_FROM_C = 150.0
#: Remaining lives above this are shown as "> 10⁶" (the CSV keeps the number): a damage rate that small is
#: not a prediction anyone should read digits from.
LIFE_DISPLAY_CAP = 1e6
#: What the raw vibration level of a squeal is measured against, by the channel's unit (the event's
#: ``level_reference``, ``dB re 1 m/s^2 RMS``): as printed on the page.
UNIT_TEXT = {"m/s^2": "m/s²", "m/s2": "m/s²", "Pa": "Pa"}

#: The page's column headers: words with units (the CSV and Parquet column names keep snake_case, units in
#: the names; docs/report.md lists both).
HEADERS: dict[str, str] = {
    "recording": "Recording", "recording_id": "Recording id", "recording_status": "Recording status",
    "path": "Path", "vehicle": "Vehicle", "status": "Status", "detail": "Detail", "start_utc": "Start (UTC)",
    "data_seconds": "Data (s)", "brake_applications": "Brake applications", "squeal_events": "Squeal events",
    "processed_utc": "Processed (UTC)", "wheel": "Wheel name", "wheel_id": "Wheel", "event_id": "Event id",
    "start_ns": "Start (ns since 1970)", "duration_s": "Duration (s)", "frequency_hz": "Squeal frequency (Hz)",
    "third_octave_band": "Third-octave band", "level_db": "Vibration level (dB)",
    "level_reference": "Level reference", SPL_DBA: "Sound level L_AFmax (dB(A) re 20 µPa)",
    "spl_at_least_criterion": f"≥ {SQUEAL_CRITERION_DBA:g} dB(A)",
    "pressure_mean_bar": "Brake pressure mean (bar)", "pressure_max_bar": "Brake pressure max (bar)",
    "speed_mean_kmh": "Speed mean (km/h)", "speed_start_kmh": "Speed at start (km/h)",
    "speed_end_kmh": "Speed at end (km/h)", "temperature_mean_c": "Disc temperature mean (°C)",
    "application": "Brake application", "application_mode": "Application mode",
    "temperature_module": "Temperature module", "resonant": "Resonant", "hub_frequency_hz": "Hub–rim frequency (Hz)",
    "hub_damping_ratio": "Hub–rim damping ratio", "distance_half_power_bandwidths": "Distance (half-power bandwidths)",
    "detuning_percent": "Detuning (%)", "twist_measured_mrad": "Twist measured (mrad)",
    "twist_predicted_mrad": "Twist predicted (mrad)", "damage": "Damage (Miner)",
    "wheel_damage_total": "Wheel damage after the event (Miner)", "damage_sn_min": "Damage S–N min (Miner)",
    "damage_sn_max": "Damage S–N max (Miner)", "damage_sn_range": "Damage S–N range (Miner)",
    "damage_unknown_reason": "Why the damage is unknown",
    "degraded": "Degraded by", "applications_with_squeal": "Applications with squeal",
    "occurrence_percent": "Occurrence (% of applications)",
    "squeal_events_outside_applications": "Squeal events outside applications", "recordings": "Recordings",
    "recordings_without_application_count": "Recordings without application count", "class": "Class",
    "resonant_events": "Resonant events", "not_resonant_events": "Not resonant events",
    "squeal_events_in_selection": "Squeal events in the selection",
    "resonant_events_in_selection": "Resonant events in the selection",
    "damage_in_selection": "Damage in the selection (Miner)", "squeal_events_stored": "Squeal events stored",
    "cumulative_damage": "Cumulative damage (Miner)", "cumulative_damage_known": "Known part of the damage (Miner)",
    "damage_unknown_events": "Events without damage", "squeal_hours": "Squeal (h)", "distance_km": "Distance (km)",
    "damage_rate_per_squeal_h": "Damage rate (per h of squeal)", "damage_rate_per_km": "Damage rate (per km)",
    "damage_rate_per_brake_application": "Damage rate (per brake application)",
    "remaining_life_squeal_h": "Remaining life (h of squeal)", "remaining_life_km": "Remaining life (km)",
    "remaining_life_brake_applications": "Remaining life (brake applications)", "risk_level": "Risk level",
    "risk_rule": "Risk rule", "risk_levels_by_sn_curve": "Risk level by S–N curve",
    "latest_event_utc": "Latest event (UTC)", "band": "Third-octave band", "low_hz": "Band low (Hz)",
    "high_hz": "Band high (Hz)", "share_of_events_percent": "Share of squeal events (%)",
    "occurrence_absolute_percent": "Occurrence, absolute (% of all applications)",
}
LIFE_COLUMNS = ("remaining_life_squeal_h", "remaining_life_km", "remaining_life_brake_applications")


@dataclass(frozen=True)
class Selection:
    """Which part of the store a report covers (at most one criterion; none: everything)."""

    wheel: str | None = None
    vehicle: str | None = None
    campaign: str | None = None

    def describe(self) -> str:
        if self.wheel:
            return f"wheel {self.wheel}"
        if self.vehicle:
            return f"vehicle {self.vehicle}"
        if self.campaign:
            return f"campaign '{self.campaign}' (recordings whose path contains it)"
        return "every recording in the store"


# -- tables -------------------------------------------------------------------------
@dataclass
class Table:
    """Rows of one table with typed columns ("str", "int", "float", "bool")."""

    name: str
    title: str
    columns: list[tuple[str, str]]
    rows: list[dict[str, Any]] = field(default_factory=list)
    #: Human headers with units for the page (CSV and Parquet keep the column names, units in the names).
    headers: dict[str, str] = field(default_factory=dict)

    def header(self, name: str) -> str:
        """The page's header of a column: this table's, the report's (:data:`HEADERS`), else the name in words."""
        if name in self.headers:
            return self.headers[name]
        if name in HEADERS:
            return HEADERS[name]
        return name.replace("_", " ").capitalize()

    def column(self, name: str) -> list[Any]:
        return [row.get(name) for row in self.rows]

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow([name for name, _ in self.columns])
            for row in self.rows:
                writer.writerow(["" if row.get(name) is None else _csv_value(row.get(name), kind)
                                 for name, kind in self.columns])

    def write_parquet(self, path: Path) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        types = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_()}
        schema = pa.schema([(name, types[kind]) for name, kind in self.columns])
        data = {name: [_typed(row.get(name), kind) for row in self.rows] for name, kind in self.columns}
        pq.write_table(pa.table(data, schema=schema), path)


def _typed(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "float":
        value = float(value)
        return value if math.isfinite(value) else None
    return {"int": int, "bool": bool, "str": str}[kind](value)


def _csv_value(value: Any, kind: str) -> Any:
    if kind == "float":
        return repr(float(value))
    if kind == "bool":
        return "true" if value else "false"
    return value


def _utc(t_ns: int | None) -> str | None:
    if t_ns is None:
        return None
    return datetime.fromtimestamp(t_ns / NS_PER_S, tz=UTC).isoformat(timespec="milliseconds")


def _datetime(t_ns: int) -> datetime:
    return datetime.fromtimestamp(t_ns / NS_PER_S, tz=UTC)


# -- collecting ---------------------------------------------------------------------
@dataclass
class ReportData:
    """The selection's recordings, stats and events, read from the store once."""

    selection: Selection
    store_path: str
    recordings: dict[str, Any]  # recording id → RecordingRow
    stats: list[dict[str, Any]]
    events: list[dict[str, Any]]  # the selection's squeal events, open and closed
    squeal: list[dict[str, Any]]
    open_squeal: int
    wheel_life: dict[str, list[dict[str, Any]]]  # wheel id → every stored closed squeal event of it
    wheel_risk: dict[str, WheelRisk]  # wheel id → its risk (the one definition, from the store)
    #: The selection's brake applications with their brake state (``EventStore.brake_applications``); None when
    #: the store has none (written before issue 17): the occurrence per class is then only absolute.
    applications: list[dict[str, Any]] | None = None

    def recording_name(self, recording_id: str) -> str:
        row = self.recordings.get(recording_id)
        return Path(row.path).name if row else recording_id[:12]


def collect(store: EventStore, selection: Selection) -> ReportData:
    """Read what the report needs; a selection that matches nothing is a usage error."""
    every = store.recordings()
    stats = store.recording_stats(wheel_id=selection.wheel)  # a wheel's: only its rows read
    if selection.vehicle:
        recordings = {r.recording_id: r for r in every if r.vehicle == selection.vehicle}
    elif selection.campaign:
        recordings = {r.recording_id: r for r in every if selection.campaign in r.path}
    else:
        recordings = {r.recording_id: r for r in every}
    # squeal events only: the report shows nothing of the other kinds (a wheel's hub-mode events are two
    # thirds of its rows, and parsing them was most of a large store's report time)
    events = [e for e in store.events(wheel_id=selection.wheel, kind="squeal", tracks=False)
              if e["recording_id"] in recordings]
    if selection.wheel:
        stats = [s for s in stats if s["wheel_id"] == selection.wheel]
        used = {e["recording_id"] for e in events} | {s["recording_id"] for s in stats}
        recordings = {rid: r for rid, r in recordings.items() if rid in used}
    stats = [s for s in stats if s["recording_id"] in recordings]
    if not recordings:
        if selection.wheel:
            known = ", ".join(w for w, _, _ in store.wheels()) or "none"
            raise UsageError(f"wheel {selection.wheel!r}: nothing in the store {store.path}; known wheels: {known}")
        if selection.vehicle:
            known = ", ".join(sorted({r.vehicle or "?" for r in every})) or "none"
            raise UsageError(f"vehicle {selection.vehicle!r}: no recordings in the store {store.path}; "
                             f"known vehicles: {known}")
        if selection.campaign:
            raise UsageError(f"campaign {selection.campaign!r}: no recording path in the store {store.path} "
                             "contains it")
        raise UsageError(f"the store {store.path} holds no recordings (run 'squealguard batch' first)")
    squeal = [e for e in events if e["end_ns"] is not None]
    open_squeal = len(events) - len(squeal)
    wheel_ids = sorted({e["wheel_id"] for e in squeal if e["wheel_id"]} | {s["wheel_id"] for s in stats
                                                                           if s["wheel_id"]})
    # a wheel's report (its only criterion) has that wheel's life in hand already: every recording's squeal
    life = {w: squeal if w == selection.wheel else
            [e for e in store.events(wheel_id=w, kind="squeal", tracks=False) if e["end_ns"] is not None]
            for w in wheel_ids}
    risk = {w: wheel_risk(store, w) for w in wheel_ids}
    applications = store.brake_applications()
    if applications is not None:
        runs = {(s["recording_id"], s["wheel"]) for s in stats}
        applications = [a for a in applications if (a["recording_id"], a["wheel"]) in runs]
        if not applications and stats:  # runs stored before the table existed: no per-class counts
            applications = None
    return ReportData(selection, str(store.path), recordings, stats, events, squeal, open_squeal, life, risk,
                      applications)


# -- the tables -----------------------------------------------------------------------
def recordings_table(data: ReportData) -> Table:
    table = Table("recordings", "Recordings", [
        ("recording", "str"), ("recording_id", "str"), ("path", "str"), ("vehicle", "str"), ("status", "str"),
        ("detail", "str"), ("start_utc", "str"), ("data_seconds", "float"), ("brake_applications", "int"),
        ("squeal_events", "int"), ("processed_utc", "str")])
    by_recording: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for s in data.stats:
        by_recording[s["recording_id"]].append(s)
    counts: dict[str, int] = defaultdict(int)
    for e in data.squeal:
        counts[e["recording_id"]] += 1
    for rid, row in sorted(data.recordings.items(), key=lambda item: _recording_key(data, item[0])):
        stats = by_recording.get(rid, [])
        table.rows.append({
            "recording": Path(row.path).name, "recording_id": rid, "path": row.path, "vehicle": row.vehicle,
            "status": row.status_text, "detail": row.detail,  # "complete, sink zenoh failed" …
            "start_utc": _utc(next((s["start_ns"] for s in stats if s["start_ns"] is not None), None)),
            "data_seconds": max((s["data_seconds"] or 0.0 for s in stats), default=None),
            "brake_applications": sum(s["brake_applications"] for s in stats) if stats else None,
            "squeal_events": counts.get(rid, 0), "processed_utc": row.finished_utc or row.started_utc})
    return table


def _recording_start(data: ReportData, recording_id: str) -> int | None:
    starts = [s["start_ns"] for s in data.stats if s["recording_id"] == recording_id and s["start_ns"] is not None]
    if starts:
        return min(starts)
    first = [e["start_ns"] for e in data.events if e["recording_id"] == recording_id]
    return min(first) if first else None


def _recording_key(data: ReportData, recording_id: str) -> tuple:
    start = _recording_start(data, recording_id)
    return (start is None, start or 0, data.recordings[recording_id].path)


def application_mode(data: dict[str, Any]) -> str:
    """``drag`` (steady speed), ``deceleration`` (speed falling over the application or squeal) or ``unknown``."""
    start, end = data.get("speed_start_kmh"), data.get("speed_end_kmh")
    if start is None or end is None or not (math.isfinite(start) and math.isfinite(end)):
        return "unknown"
    drop = start - end
    return "deceleration" if drop > max(DRAG_MIN_DROP_KMH, DRAG_MAX_DROP_RELATIVE * abs(start)) else "drag"


def temperature_module(data: dict[str, Any]) -> str:
    """``cold`` (< 50 °C), ``warm`` or ``hot`` (≥ 150 °C) by the mean disc temperature; ``unknown`` without one."""
    t = data.get("temperature_mean_c")
    if t is None or not math.isfinite(t):
        return "unknown"
    return "cold" if t < COLD_BELOW_C else "hot" if t >= HOT_FROM_C else "warm"


def _mrad(value: Any) -> float | None:
    return None if value is None else 1e3 * float(value)


def _level_reference(text: Any) -> str | None:
    """``dB re 1 m/s^2 RMS`` (the detector's) as printed: ``dB re 1 m/s² RMS``."""
    if not text:
        return None
    for raw, shown in UNIT_TEXT.items():
        text = str(text).replace(f"1 {raw} ", f"1 {shown} ")
    return str(text)


def squeal_table(data: ReportData) -> Table:
    """Every closed squeal event: CSV units are the report's (mrad, °C, km/h, bar, dB with its reference)."""
    keys = [(FREQUENCY_HZ, "float"), (LEVEL_DB, "float"), ("level_reference", "str"), (SPL_DBA, "float"),
            ("spl_at_least_criterion", "bool"), ("pressure_mean_bar", "float"),
            ("pressure_max_bar", "float"), ("speed_mean_kmh", "float"), ("speed_start_kmh", "float"),
            ("speed_end_kmh", "float"), ("temperature_mean_c", "float"), ("application", "int"),
            ("application_mode", "str"), ("temperature_module", "str"), (RESONANT, "bool"),
            (HUB_FREQUENCY_HZ, "float"), (HUB_DAMPING_RATIO, "float"), (DISTANCE_BANDWIDTHS, "float"),
            ("detuning_percent", "float"), ("twist_measured_mrad", "float"), ("twist_predicted_mrad", "float"),
            (DAMAGE, "float"), (WHEEL_DAMAGE_TOTAL, "float")]
    table = Table("squeal_events", "Squeal events", [
        ("recording", "str"), ("recording_id", "str"), ("recording_status", "str"), ("wheel", "str"),
        ("wheel_id", "str"), ("event_id", "str"), ("start_utc", "str"), ("start_ns", "int"),
        ("duration_s", "float"), ("third_octave_band", "str"), *keys, ("damage_sn_min", "float"),
        ("damage_sn_max", "float"), ("damage_sn_range", "str"), ("damage_unknown_reason", "str"),
        ("degraded", "str")])
    references = {_level_reference(e["data"].get("level_reference")) for e in data.squeal} - {None}
    if len(references) == 1:
        table.headers[LEVEL_DB] = f"Vibration level ({references.pop()})"
    for e in data.squeal:
        d = e["data"]
        spl = d.get(SPL_DBA)
        frequency = d.get(FREQUENCY_HZ)
        table.rows.append({
            "recording": data.recording_name(e["recording_id"]), "recording_id": e["recording_id"],
            "recording_status": e["recording_status"], "wheel": e["wheel"], "wheel_id": e["wheel_id"],
            "event_id": e["event_id"], "start_utc": _utc(e["start_ns"]), "start_ns": e["start_ns"],
            "duration_s": (e["end_ns"] - e["start_ns"]) / NS_PER_S,
            "third_octave_band": band_label(third_octave_band(frequency)) if frequency and frequency > 0 else None,
            **{k: d.get(k) for k, _ in keys}, "level_reference": _level_reference(d.get("level_reference")),
            "spl_at_least_criterion": None if spl is None else spl >= SQUEAL_CRITERION_DBA,
            "application_mode": application_mode(d), "temperature_module": temperature_module(d),
            "twist_measured_mrad": _mrad(d.get(TWIST_MEASURED_RAD)),
            "twist_predicted_mrad": _mrad(d.get(TWIST_PREDICTED_RAD)),
            **_sn_range(d), "damage_unknown_reason": d.get("damage_unknown_reason"),
            "degraded": ",".join(e["degraded"])})
        low, high = table.rows[-1]["damage_sn_min"], table.rows[-1]["damage_sn_max"]
        table.rows[-1]["damage_sn_range"] = None if low is None else f"{low:.2g} – {high:.2g}"
    return table


def _sn_range(data: dict[str, Any]) -> dict[str, float | None]:
    """An event's damage range over the S–N alternatives (None where the event has none)."""
    values = [v for v in (data.get(DAMAGE_BY_SN_CURVE) or {}).values() if v is not None]
    return {"damage_sn_min": min(values, default=None), "damage_sn_max": max(values, default=None)}


def occurrence_tables(data: ReportData) -> tuple[Table, Table]:
    """Per recording and wheel, and per wheel: applications, applications with squeal, their share."""
    per = Table("occurrence_by_recording", "Noise occurrence per brake application, by recording", [
        ("recording", "str"), ("recording_id", "str"), ("start_utc", "str"), ("wheel", "str"), ("wheel_id", "str"),
        ("brake_applications", "int"), ("applications_with_squeal", "int"), ("occurrence_percent", "float"),
        ("squeal_events", "int"), ("squeal_events_outside_applications", "int")])
    squeal_by: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    wheel_ids: dict[tuple[str, str], str | None] = {}
    for e in data.squeal:
        squeal_by[(e["recording_id"], e["wheel"])].append(e)
        wheel_ids[(e["recording_id"], e["wheel"])] = e["wheel_id"]
    stats = {(s["recording_id"], s["wheel"]): s for s in data.stats}
    for key in stats:
        wheel_ids[key] = stats[key]["wheel_id"]
    for key in sorted(set(stats) | set(squeal_by), key=lambda k: (_recording_key(data, k[0]), k[1])):
        rid, wheel = key
        events = squeal_by.get(key, [])
        apps = stats[key]["brake_applications"] if key in stats else None
        squealing = len({e["data"]["application"] for e in events if e["data"].get("application") is not None})
        per.rows.append({
            "recording": data.recording_name(rid), "recording_id": rid, "start_utc": _utc(_recording_start(data, rid)),
            "wheel": wheel, "wheel_id": wheel_ids.get(key),
            "brake_applications": apps, "applications_with_squeal": squealing if apps is not None else None,
            "occurrence_percent": 100.0 * squealing / apps if apps else None, "squeal_events": len(events),
            "squeal_events_outside_applications": sum(1 for e in events if e["data"].get("application") is None)})
    overall = Table("occurrence_by_wheel", "Noise occurrence per brake application, by wheel", [
        ("wheel_id", "str"), ("recordings", "int"), ("brake_applications", "int"),
        ("applications_with_squeal", "int"), ("occurrence_percent", "float"), ("squeal_events", "int"),
        ("recordings_without_application_count", "int")])
    by_wheel: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in per.rows:
        by_wheel[row["wheel_id"] or row["wheel"]].append(row)
    for wheel_id, rows in sorted(by_wheel.items()):
        counted = [r for r in rows if r["brake_applications"] is not None]
        apps = sum(r["brake_applications"] for r in counted)
        squealing = sum(r["applications_with_squeal"] for r in counted)
        overall.rows.append({
            "wheel_id": wheel_id, "recordings": len({r["recording_id"] for r in rows}),
            "brake_applications": apps if counted else None,
            "applications_with_squeal": squealing if counted else None,
            "occurrence_percent": 100.0 * squealing / apps if apps else None,
            "squeal_events": sum(r["squeal_events"] for r in rows),
            "recordings_without_application_count": len(rows) - len(counted)})
    return per, overall


def _class_rows(events: list[dict[str, Any]], value: Callable[[dict[str, Any]], float | None],
                classes: list[tuple[str, float | None, float | None, float | None]],
                assign: Callable[[float], int]) -> list[dict[str, Any]]:
    counts = [[0, 0, 0.0] for _ in classes]
    unknown = [0, 0, 0.0]
    for e in events:
        v = value(e)
        slot = unknown if v is None or not math.isfinite(v) else counts[assign(v)]
        slot[0] += 1
        slot[1] += bool(e["data"].get(RESONANT))
        slot[2] += e["data"].get(DAMAGE) or 0.0
    rows = [{"class": label, "low": lo, "centre": centre, "high": hi, "squeal_events": n, "resonant_events": r,
             "not_resonant_events": n - r, "damage": dmg}
            for (label, lo, centre, hi), (n, r, dmg) in zip(classes, counts, strict=True)]
    if unknown[0]:
        rows.append({"class": "unknown", "low": None, "centre": None, "high": None, "squeal_events": unknown[0],
                     "resonant_events": unknown[1], "not_resonant_events": unknown[0] - unknown[1],
                     "damage": unknown[2]})
    return rows


def _class_columns(unit: str) -> list[tuple[str, str]]:
    return [("class", "str"), (f"low_{unit}", "float"), (f"centre_{unit}", "float"), (f"high_{unit}", "float"),
            ("squeal_events", "int"), ("resonant_events", "int"), ("not_resonant_events", "int"), ("damage", "float")]


def _class_headers(unit: str, symbol: str) -> dict[str, str]:
    return {f"low_{unit}": f"Low ({symbol})", f"centre_{unit}": f"Centre ({symbol})",
            f"high_{unit}": f"High ({symbol})"}


def _rename(rows: list[dict[str, Any]], unit: str) -> list[dict[str, Any]]:
    return [{("class" if k == "class" else f"{k}_{unit}" if k in ("low", "centre", "high") else k): v
             for k, v in row.items()} for row in rows]


def third_octave_band(frequency_hz: float) -> int:
    """Band number n of the third-octave band (base 10) holding the frequency: centre 1000·10^(n/10) Hz."""
    return math.floor(10.0 * math.log10(frequency_hz / 1000.0) + 0.5)


def band_label(n: int) -> str:
    nominal = NOMINAL_THIRD_OCTAVE_HZ.get(n, round(1000.0 * 10 ** (n / 10)))
    return f"{nominal / 1000:g} kHz" if nominal >= 1000 else f"{nominal:g} Hz"


def frequency_table(data: ReportData) -> Table:
    values = [e["data"].get(FREQUENCY_HZ) for e in data.squeal]
    bands = [third_octave_band(v) for v in values if v is not None and v > 0]
    lo, hi = min([*bands, SQUEAL_BANDS[0]]), max([*bands, SQUEAL_BANDS[1]])
    classes = [(band_label(n), 1000.0 * 10 ** ((n - 0.5) / 10), 1000.0 * 10 ** (n / 10),
                1000.0 * 10 ** ((n + 0.5) / 10)) for n in range(lo, hi + 1)]
    rows = _class_rows(data.squeal, lambda e: e["data"].get(FREQUENCY_HZ) if (e["data"].get(FREQUENCY_HZ) or 0) > 0
                       else None, classes, lambda v: third_octave_band(v) - lo)
    return Table("by_frequency_band", "Squeal events by third-octave band", _class_columns("hz"), _rename(rows, "hz"),
                 headers={**_class_headers("hz", "Hz"), "class": "Third-octave band"})


def class_table(data: ReportData, name: str, title: str, key: str, width: float, unit: str,
                symbol: str) -> Table:
    values = [e["data"].get(key) for e in data.squeal]
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    classes: list[tuple[str, float | None, float | None, float | None]] = []
    first = math.floor(min(finite) / width) if finite else 0
    last = math.floor(max(finite) / width) if finite else -1
    for k in range(first, last + 1):
        lo, hi = k * width, (k + 1) * width
        classes.append((f"{lo:g}–{hi:g} {symbol}", lo, (lo + hi) / 2, hi))
    rows = _class_rows(data.squeal, lambda e: None if e["data"].get(key) is None else float(e["data"][key]),
                       classes, lambda v: math.floor(v / width) - first)
    return Table(name, title, _class_columns(unit), _rename(rows, unit), headers=_class_headers(unit, symbol))


def _level_classes(data: ReportData) -> tuple[str, str, list[tuple[str, float, float]]]:
    """The squeal matrix's level axis: (key, unit text, [(label, low, high)]).

    With a microphone (events with :data:`SPL_DBA`): J2521's dB(A), the criterion's class and 10 dB classes
    above it. Without one: the squeal's vibration level in 10 dB classes over the data's range (not dB(A),
    and labelled so).
    """
    if any(e["data"].get(SPL_DBA) is not None for e in data.squeal):
        edges = SPL_CLASSES_DBA
        classes = [(f"< {edges[0]:g} dB(A)", -math.inf, edges[0])]
        classes += [(f"{lo:g}–{hi:g} dB(A)", lo, hi) for lo, hi in itertools.pairwise(edges)]
        classes.append((f"≥ {edges[-1]:g} dB(A)", edges[-1], math.inf))
        return SPL_DBA, "dB(A) re 20 µPa", classes
    levels = [float(e["data"][LEVEL_DB]) for e in data.squeal if e["data"].get(LEVEL_DB) is not None
              and math.isfinite(float(e["data"][LEVEL_DB]))]
    references = {_level_reference(e["data"].get("level_reference")) for e in data.squeal} - {None}
    unit = references.pop() if len(references) == 1 else "dB re 1 unit RMS of the event's channel"
    if not levels:
        return LEVEL_DB, unit, []
    first, last = math.floor(min(levels) / SPL_CLASS_DB), math.floor(max(levels) / SPL_CLASS_DB)
    return LEVEL_DB, unit, [(f"{k * SPL_CLASS_DB:g}–{(k + 1) * SPL_CLASS_DB:g} dB", k * SPL_CLASS_DB,
                             (k + 1) * SPL_CLASS_DB) for k in range(first, last + 1)]


def _class_key(label: str) -> str:
    """A CSV column name for a level class: ``events_70_80_dba``, ``events_below_70_dba``, ``events_from_110_dba``."""
    text = (label.replace("dB(A)", "dba").replace("dB", "db").replace("< ", "below ").replace("≥ ", "from ")
            .replace("–", " ").replace("-", "minus ").replace(".", "p"))
    return "events_" + "_".join(text.split())


def matrix_table(data: ReportData, total_applications: int | None) -> Table:
    """The squeal matrix (SAE J2521 style): third-octave band × level class, event counts per cell.

    Per band also the events' share, the brake applications with a squeal in the band and their absolute
    occurrence (% of all counted applications, J2521's definition of occurrence applied per band).
    """
    key, unit, levels = _level_classes(data)
    frequency = frequency_table(data)
    columns = [("band", "str"), ("low_hz", "float"), ("high_hz", "float"),
               *((_class_key(label), "int") for label, _, _ in levels), ("squeal_events", "int"),
               ("share_of_events_percent", "float"), ("applications_with_squeal", "int"),
               ("occurrence_absolute_percent", "float")]
    table = Table("squeal_matrix", f"Squeal matrix: third-octave band × level ({unit})", columns,
                  headers={_class_key(label): label for label, _, _ in levels})
    by_band: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for e in data.squeal:
        f = e["data"].get(FREQUENCY_HZ)
        by_band[band_label(third_octave_band(f)) if f and f > 0 else "unknown"].append(e)
    total = len(data.squeal)
    bands = [(r["class"], r["low_hz"], r["high_hz"]) for r in frequency.rows]
    for band, low, high in bands:
        events = by_band.get(band, [])
        row: dict[str, Any] = {"band": band, "low_hz": low, "high_hz": high}
        for label, lo, hi in levels:
            row[_class_key(label)] = sum(1 for e in events if e["data"].get(key) is not None
                                         and lo <= float(e["data"][key]) < hi)
        squealing = len({(e["recording_id"], e["wheel"], e["data"]["application"]) for e in events
                         if e["data"].get("application") is not None})
        row.update(squeal_events=len(events), share_of_events_percent=100.0 * len(events) / total if total else None,
                   applications_with_squeal=squealing,
                   occurrence_absolute_percent=100.0 * squealing / total_applications if total_applications
                   else None)
        table.rows.append(row)
    return table


def application_class_table(data: ReportData, total_applications: int | None) -> Table:
    """Squeal by brake-application class: mode (drag, deceleration) × temperature module (cold, warm, hot).

    With the store's brake applications (``brake_applications``, every run since issue 17) each application is
    classed by its own brake state, and the occurrence is per class, as SAE J2521 gives it per section: the
    applications of the class that squealed / the applications of the class. A squeal event counts in its
    application's class. Without them (older stores) events are classed by their own brake state and only the
    absolute occurrence (share of *all* counted applications) is known.
    """
    table = Table("by_application_class", "Squeal by brake-application class (mode × temperature module)", [
        ("class", "str"), ("application_mode", "str"), ("temperature_module", "str"), ("brake_applications", "int"),
        ("applications_with_squeal", "int"), ("occurrence_percent", "float"), ("occurrence_absolute_percent", "float"),
        ("squeal_events", "int"), ("resonant_events", "int"), (SPL_DBA, "float"), ("damage", "float")],
        headers={SPL_DBA: "Loudest L_AFmax (dB(A))", "occurrence_percent": "Occurrence in the class (%)"})
    by_key: dict[tuple[str, str, int], tuple[str, str]] = {}
    applications: dict[tuple[str, str], int] = defaultdict(int)
    for a in data.applications or []:
        cls = (application_mode(a), temperature_module(a))
        by_key[(a["recording_id"], a["wheel"], a["index"])] = cls
        applications[cls] += 1

    def class_of(e: dict[str, Any]) -> tuple[str, str]:
        known = by_key.get((e["recording_id"], e["wheel"], e["data"].get("application")))
        return known or (application_mode(e["data"]), temperature_module(e["data"]))

    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for e in data.squeal:
        groups[class_of(e)].append(e)
    for mode in ("drag", "deceleration", "unknown"):
        for module in ("cold", "warm", "hot", "unknown"):
            events = groups.get((mode, module), [])
            counted = applications.get((mode, module), 0)
            if not events and not counted and "unknown" in (mode, module):
                continue
            squealing = len({(e["recording_id"], e["wheel"], e["data"]["application"]) for e in events
                             if e["data"].get("application") is not None})
            loudness = [e["data"][SPL_DBA] for e in events if e["data"].get(SPL_DBA) is not None]
            known = data.applications is not None
            table.rows.append({
                "class": f"{mode}, {module}", "application_mode": mode, "temperature_module": module,
                "brake_applications": counted if known else None, "applications_with_squeal": squealing,
                "occurrence_percent": 100.0 * squealing / counted if known and counted else None,
                "occurrence_absolute_percent": 100.0 * squealing / total_applications if total_applications else None,
                "squeal_events": len(events), "resonant_events": sum(1 for e in events if e["data"].get(RESONANT)),
                SPL_DBA: max(loudness, default=None), "damage": _known_sum(events) if events else 0.0})
    return table


#: The wheels table's risk columns: ``WheelRisk.to_json`` keys (docs/risk.md).
RISK_COLUMNS: tuple[tuple[str, str], ...] = (
    ("cumulative_damage", "float"), ("cumulative_damage_known", "float"), ("damage_unknown_events", "int"),
    ("damage_sn_min", "float"), ("damage_sn_max", "float"), ("squeal_hours", "float"), ("distance_km", "float"),
    ("brake_applications", "int"), ("damage_rate_per_squeal_h", "float"), ("damage_rate_per_km", "float"),
    ("damage_rate_per_brake_application", "float"), ("remaining_life_squeal_h", "float"),
    ("remaining_life_km", "float"), ("remaining_life_brake_applications", "float"), ("risk_level", "str"),
    ("risk_rule", "str"), ("risk_levels_by_sn_curve", "str"))


def _known_sum(events: list[dict[str, Any]]) -> float | None:
    """The events' summed damage; None when one of them has an unknown damage (never a 0 for unknown)."""
    if any(e["data"].get(DAMAGE) is None for e in events):
        return None
    return math.fsum(e["data"][DAMAGE] for e in events)


def risk_row(risk: WheelRisk) -> dict[str, Any]:
    """A wheel's risk as the wheels table's columns (:data:`RISK_COLUMNS`)."""
    out = risk.to_json()
    sn_range = out["damage_range"] or [None, None]
    row = {name: out.get(name) for name, _ in RISK_COLUMNS}
    row.update(damage_sn_min=sn_range[0], damage_sn_max=sn_range[1], risk_level=out["level"], risk_rule=out["rule"],
               risk_levels_by_sn_curve=", ".join(f"{k} {v}" for k, v in out["level_by_sn_curve"].items()))
    return row


def wheels_table(data: ReportData) -> Table:
    table = Table("wheels", "Cumulative spoke damage and risk per wheel", [
        ("wheel_id", "str"), ("squeal_events_in_selection", "int"), ("resonant_events_in_selection", "int"),
        ("damage_in_selection", "float"), ("squeal_events_stored", "int"), *RISK_COLUMNS,
        ("damage_sn_range", "str"), ("latest_event_utc", "str")])
    for wheel_id, life in sorted(data.wheel_life.items()):
        selected = [e for e in data.squeal if e["wheel_id"] == wheel_id]
        table.rows.append({
            "wheel_id": wheel_id, "squeal_events_in_selection": len(selected),
            "resonant_events_in_selection": sum(1 for e in selected if e["data"].get(RESONANT)),
            "damage_in_selection": _known_sum(selected),
            "squeal_events_stored": len(life), **risk_row(data.wheel_risk[wheel_id]),
            "latest_event_utc": _utc(max((e["start_ns"] for e in life), default=None))})
        low, high = table.rows[-1]["damage_sn_min"], table.rows[-1]["damage_sn_max"]
        table.rows[-1]["damage_sn_range"] = None if low is None else f"{low:.2g} – {high:.2g}"
    return table


# -- charts --------------------------------------------------------------------------
def _figure(width: float = 9.0, height: float = 4.8, rows: int = 1, cols: int = 1, **kwargs: Any):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    axes = fig.subplots(rows, cols, **kwargs)
    return fig, axes


def _no_data(ax: Any, text: str = "no squeal events in the selection") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=11, color="0.4")


def _class_chart(table: Table, title: str, xlabel: str, path: Path) -> None:
    fig, ax = _figure()
    rows = table.rows
    labels = [r["class"] for r in rows]
    resonant = [r["resonant_events"] for r in rows]
    other = [r["not_resonant_events"] for r in rows]
    x = range(len(rows))
    ax.bar(x, resonant, color=RESONANT_COLOUR, label="in resonance with the hub–rim mode")
    ax.bar(x, other, bottom=resonant, color=OTHER_COLOUR, label="not resonant")
    for i, row in enumerate(rows):
        if row["squeal_events"]:
            ax.text(i, row["squeal_events"], str(row["squeal_events"]), ha="center", va="bottom", fontsize=9)
    ax.set_xticks(list(x), labels, rotation=45 if len(rows) > 8 else 0, ha="right" if len(rows) > 8 else "center")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("squeal events")
    ax.yaxis.get_major_locator().set_params(integer=True)
    top = max((r["squeal_events"] for r in rows), default=0)
    ax.set_ylim(0, max(1, top) * 1.15)
    if not any(r["squeal_events"] for r in rows):
        _no_data(ax)
    else:
        fig.legend(loc="outside lower center", ncol=2, frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.savefig(path)


def matrix_chart(table: Table, path: Path) -> None:
    """The squeal matrix as a grid: third-octave bands up, level classes across, events per cell."""
    import numpy as np

    level_columns = [name for name, _ in table.columns if name.startswith("events_")]
    rows = [r for r in table.rows if r["band"] != "unknown"]
    counts = np.array([[r[c] for c in level_columns] for r in rows], dtype=float).reshape(len(rows),
                                                                                         len(level_columns))
    fig, ax = _figure(9.0, max(4.0, 0.32 * len(rows) + 1.6))
    if counts.size:
        shown = np.where(counts > 0, counts, np.nan)
        mesh = ax.imshow(shown, origin="lower", aspect="auto", cmap="Reds", vmin=0, vmax=max(1.0, counts.max()))
        for i, j in zip(*np.nonzero(counts), strict=True):
            value = int(counts[i, j])
            ax.text(j, i, str(value), ha="center", va="center", fontsize=9,
                    color="white" if value > 0.6 * counts.max() else "black")
        from matplotlib.ticker import MaxNLocator

        fig.colorbar(mesh, ax=ax, label="squeal events", shrink=0.8, ticks=MaxNLocator(integer=True))
    ax.set_xticks(range(len(level_columns)), [table.header(c) for c in level_columns])
    ax.set_yticks(range(len(rows)), [r["band"] for r in rows])
    ax.set_xticks([x - 0.5 for x in range(len(level_columns) + 1)], minor=True)
    ax.set_yticks([y - 0.5 for y in range(len(rows) + 1)], minor=True)
    ax.grid(which="minor", color="0.85", linewidth=0.6)
    ax.tick_params(which="minor", length=0)
    unit = table.title.partition("× level (")[2].removesuffix(")")  # the title names the level's unit
    ax.set_xlabel(f"level class ({unit})" if unit else "level class")
    ax.set_ylabel("third-octave band (nominal centre frequency)")
    ax.set_title("Squeal matrix: events per frequency band and level class (SAE J2521 style)")
    if not counts.any():
        _no_data(ax)
    fig.savefig(path)


def application_class_chart(table: Table, path: Path) -> None:
    """Squeal events and absolute occurrence per brake-application class."""
    fig, ax = _figure(9.0, 4.6)
    rows = table.rows
    x = range(len(rows))
    resonant = [r["resonant_events"] for r in rows]
    other = [r["squeal_events"] - r["resonant_events"] for r in rows]
    ax.bar(x, resonant, color=RESONANT_COLOUR, label="in resonance with the hub–rim mode")
    ax.bar(x, other, bottom=resonant, color=OTHER_COLOUR, label="not resonant")
    for i, r in enumerate(rows):
        if r["squeal_events"]:
            relative, absolute = r["occurrence_percent"], r["occurrence_absolute_percent"]
            text = f"{r['squeal_events']}" + (
                f"\n{r['applications_with_squeal']}/{r['brake_applications']} appl. ({relative:.0f} %)"
                if relative is not None else "" if absolute is None else f"\n{absolute:.0f} % of all appl.")
            ax.text(i, r["squeal_events"], text, ha="center", va="bottom", fontsize=8)
    ax.set_xticks(list(x), [r["class"].replace(", ", "\n") for r in rows], fontsize=9)
    ax.set_ylabel("squeal events")
    ax.set_xlabel("brake-application class (mode, disc temperature module)")
    ax.set_title("Squeal by brake-application class (drag / deceleration × cold / warm / hot)")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.set_ylim(0, max(1, max((r["squeal_events"] for r in rows), default=0)) * 1.3)
    ax.grid(axis="y", alpha=0.3)
    if any(r["squeal_events"] for r in rows):
        fig.legend(loc="outside lower center", ncol=2, frameon=False)
    else:
        _no_data(ax)
    fig.savefig(path)


def occurrence_chart(per: Table, overall: Table, path: Path) -> None:
    fig, (left, right) = _figure(11.0, 4.8, 1, 2, width_ratios=[1, 3])
    counted = [r for r in overall.rows if r["occurrence_percent"] is not None]
    colours = {r["wheel_id"]: WHEEL_COLOURS[i % len(WHEEL_COLOURS)] for i, r in enumerate(overall.rows)}
    left.bar(range(len(counted)), [r["occurrence_percent"] for r in counted],
             color=[colours[r["wheel_id"]] for r in counted])
    for i, r in enumerate(counted):
        left.text(i, r["occurrence_percent"] + 2, f"{r['applications_with_squeal']} of {r['brake_applications']}",
                  ha="center", va="bottom", fontsize=9)
    left.set_xticks(range(len(counted)), [r["wheel_id"] for r in counted])
    left.set_title("all recordings")
    left.set_xlabel("wheel")
    left.set_ylabel("brake applications with squeal (%)")
    rows = [r for r in per.rows if r["occurrence_percent"] is not None]
    wheels = list(dict.fromkeys(r["wheel_id"] or r["wheel"] for r in rows))
    recordings = list(dict.fromkeys(r["recording_id"] for r in rows))
    names = {r["recording_id"]: r["recording"] for r in rows}
    step = 0.8 / max(1, len(wheels))
    for j, wheel in enumerate(wheels):
        xs, ys = [], []
        for r in rows:
            if (r["wheel_id"] or r["wheel"]) == wheel:
                xs.append(recordings.index(r["recording_id"]) - 0.4 + step * (j + 0.5))
                ys.append(r["occurrence_percent"])
        right.bar(xs, ys, width=step * 0.95, color=colours.get(wheel, WHEEL_COLOURS[j % len(WHEEL_COLOURS)]),
                  label=f"wheel {wheel}")
        if len(rows) <= 24:
            for x, r in zip(xs, (r for r in rows if (r["wheel_id"] or r["wheel"]) == wheel), strict=True):
                right.text(x, r["occurrence_percent"] + 2, f"{r['applications_with_squeal']}/{r['brake_applications']}",
                           ha="center", va="bottom", fontsize=8)
    right.set_xticks(range(len(recordings)), [names[r] for r in recordings], rotation=45 if len(recordings) > 4
                     else 0, ha="right" if len(recordings) > 4 else "center", fontsize=8 if len(recordings) > 12
                     else 9)
    right.set_title("by recording (in time order)")
    right.set_xlabel("recording")
    right.set_ylabel("brake applications with squeal (%)")
    for ax in (left, right):
        ax.set_ylim(0, 112)
        ax.grid(axis="y", alpha=0.3)
    if not counted:
        _no_data(left, "no brake application counts\n(recordings stored by 'batch' have them)")
    if rows and len(wheels) > 1:
        right.legend(loc="upper right")
    fig.suptitle("Noise occurrence per brake application (SAE J2521 style: share of applications with squeal)")
    fig.savefig(path)


def history_chart(data: ReportData, per: Table, path: Path) -> None:
    import matplotlib.dates as mdates

    fig, (top, bottom) = _figure(11.0, 6.4, 2, 1, sharex=True, height_ratios=[3, 2])
    for resonant, colour, label in ((False, OTHER_COLOUR, "not resonant"),
                                    (True, RESONANT_COLOUR, "in resonance with the hub–rim mode")):
        chosen = [e for e in data.squeal if bool(e["data"].get(RESONANT)) == resonant
                  and e["data"].get(FREQUENCY_HZ) is not None]
        if chosen:
            top.scatter([_datetime(e["start_ns"]) for e in chosen], [e["data"][FREQUENCY_HZ] for e in chosen],
                        s=28, color=colour, label=label, alpha=0.85, edgecolors="white", linewidths=0.5)
    top.set_ylabel("squeal frequency (Hz)")
    top.set_title("Squeal events over the campaign")
    top.grid(alpha=0.3)
    if data.squeal:
        top.legend(loc="best")
    else:
        _no_data(top)
    rows = [r for r in per.rows if r["occurrence_percent"] is not None and r["start_utc"]]
    wheels = list(dict.fromkeys(r["wheel_id"] or r["wheel"] for r in rows))
    for j, wheel in enumerate(wheels):
        mine = [r for r in rows if (r["wheel_id"] or r["wheel"]) == wheel]
        bottom.plot([datetime.fromisoformat(r["start_utc"]) for r in mine], [r["occurrence_percent"] for r in mine],
                    marker="o", color=WHEEL_COLOURS[j % len(WHEEL_COLOURS)], label=f"wheel {wheel}")
    bottom.set_ylabel("applications with\nsqueal (%)")
    bottom.set_xlabel("time (UTC)")
    bottom.set_ylim(-5, 105)
    bottom.set_title("Noise occurrence per recording")
    bottom.grid(alpha=0.3)
    if rows:
        bottom.legend(loc="best")
    else:
        _no_data(bottom, "no brake application counts")
    if data.squeal or rows:
        locator = mdates.AutoDateLocator()
        bottom.xaxis.set_major_locator(locator)
        bottom.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator, tz=UTC))
    fig.savefig(path)


def resonance_chart(data: ReportData, path: Path) -> None:
    fig, ax = _figure(7.5, 6.0)
    points = [e for e in data.squeal if e["data"].get(HUB_FREQUENCY_HZ) and e["data"].get(FREQUENCY_HZ)]
    if not points:
        _no_data(ax, "no squeal events with a hub–rim frequency")
        ax.set_xlabel("hub–rim torsional frequency f_H (Hz)")
        ax.set_ylabel("squeal frequency f_S (Hz)")
        fig.savefig(path)
        return
    f_h = [e["data"][HUB_FREQUENCY_HZ] for e in points]
    f_s = [e["data"][FREQUENCY_HZ] for e in points]
    zetas = sorted(e["data"][HUB_DAMPING_RATIO] for e in points if e["data"].get(HUB_DAMPING_RATIO))
    zeta = zetas[len(zetas) // 2] if zetas else 0.01
    lo = min(min(f_h), min(f_s))
    hi = max(max(f_h), max(f_s))
    pad = max(0.08 * (hi - lo), 0.03 * hi)
    lo, hi = lo - pad, hi + pad
    half_width = RESONANCE_MAX_BANDWIDTHS * 2.0 * zeta  # |f_S − f_H| ≤ k·B, B = 2 ζ f_H
    line = [lo, hi]
    ax.fill_between(line, [v * (1 - half_width) for v in line], [v * (1 + half_width) for v in line],
                    color=RESONANT_COLOUR, alpha=0.15, linewidth=0,
                    label=f"resonance band |f_S − f_H| ≤ {RESONANCE_MAX_BANDWIDTHS:g}·2ζ_H f_H (ζ_H {zeta:.2%})")
    ax.plot(line, line, color="0.3", linestyle="--", linewidth=1, label="f_S = f_H")
    for resonant, colour, label in ((False, OTHER_COLOUR, "squeal, not resonant"),
                                    (True, RESONANT_COLOUR, "squeal in resonance")):
        xs = [x for x, e in zip(f_h, points, strict=True) if bool(e["data"].get(RESONANT)) == resonant]
        ys = [y for y, e in zip(f_s, points, strict=True) if bool(e["data"].get(RESONANT)) == resonant]
        if xs:
            ax.scatter(xs, ys, s=36, color=colour, label=label, edgecolors="white", linewidths=0.5, zorder=3)
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("hub–rim torsional frequency f_H (Hz)")
    ax.set_ylabel("squeal frequency f_S (Hz)")
    ax.set_title("Squeal frequency against the hub–rim mode")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.savefig(path)


def damage_chart(data: ReportData, wheels: Table, path: Path) -> None:
    fig, ax = _figure(10.0, 5.2)
    risk = {r["wheel_id"]: r["risk_level"] for r in wheels.rows}
    smallest = math.inf
    plotted = False
    for j, (wheel_id, life) in enumerate(sorted(data.wheel_life.items())):
        events = sorted((e for e in life if e["data"].get(DAMAGE)), key=lambda e: (e["start_ns"], e["event_id"]))
        if not events:
            continue
        running, times, values = 0.0, [], []
        for e in events:
            running += e["data"][DAMAGE]
            times.append(_datetime(e["end_ns"]))
            values.append(running)
        smallest = min(smallest, values[0])
        wheel = data.wheel_risk[wheel_id]
        ax.step(times, values, where="post", marker="o", markersize=4, color=WHEEL_COLOURS[j % len(WHEEL_COLOURS)],
                label=f"wheel {wheel_id}: {wheel.damage_text()}, risk {risk.get(wheel_id, '?').upper()}")
        plotted = True
    if not plotted:
        _no_data(ax, "no spoke damage stored for these wheels")
    else:
        ax.set_yscale("log")
        top = 2.0
        ax.set_ylim(smallest / 3.0, top)
        for level, damage_at_least, _ in RISK_THRESHOLDS:
            ax.axhline(damage_at_least, color="0.45", linestyle=":", linewidth=1)
            ax.text(1.0, damage_at_least, f" {level} ≥ {damage_at_least:g}", transform=ax.get_yaxis_transform(),
                    va="center", ha="left", fontsize=8, color="0.3")
        import matplotlib.dates as mdates

        locator = mdates.AutoDateLocator()
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator, tz=UTC))
        ax.legend(loc="upper left", fontsize=9)
    ax.set_title("Cumulative spoke damage per wheel (Miner's sum over its stored life; 1 = expected failure)")
    ax.set_xlabel("time (UTC)")
    ax.set_ylabel("cumulative damage D (Miner)")
    ax.grid(alpha=0.3, which="both")
    fig.savefig(path)


# -- the page ------------------------------------------------------------------------
@dataclass
class ReportResult:
    """What ``write_report`` wrote, and the headline numbers."""

    out_dir: Path
    html: Path
    charts: list[Path]
    tables: dict[str, Table]
    files: list[Path]
    summary: dict[str, Any]
    notes: list[str]

    def as_dict(self) -> dict[str, Any]:
        return {"schema": "squealguard.report", "schema_version": 1, "out": str(self.out_dir),
                "html": str(self.html), "charts": [str(p) for p in self.charts],
                "files": [str(p) for p in self.files], "summary": self.summary, "notes": self.notes}

    def describe(self) -> str:
        s = self.summary
        occurrence = "-" if s["occurrence_percent"] is None else f"{s['occurrence_percent']:.0f} %"
        lines = [f"report of {s['selection']}: {s['recordings']} recordings, {s['squeal_events']} squeal events "
                 f"({s['resonant_events']} resonant), noise occurrence {occurrence} of "
                 f"{s['brake_applications'] or '?'} brake applications",
                 f"written to {self.html} ({len(self.charts)} charts, {len(self.tables)} tables as CSV"
                 f"{' and Parquet' if s['parquet'] else ''})"]
        for wheel_id, wheel in s["wheels"].items():
            risk = wheel["risk"]
            sn = risk["damage_range"]
            damage = ("unknown" if risk["cumulative_damage"] is None else f"{risk['cumulative_damage']:.3g}"
                      + ("" if sn is None else f" (S–N range {sn[0]:.2g}–{sn[1]:.2g})"))
            life = risk["remaining_life_squeal_h"]
            lines.append(f"wheel {wheel_id}: risk {risk['rule']}; cumulative damage {damage}, remaining life "
                         + ("unknown" if life is None else f"{format_life(life)} h of squeal"))
        lines.extend(f"note: {n}" for n in self.notes)
        return "\n".join(lines)


def format_life(value: float | None) -> str:
    """A remaining life as shown: 3 significant digits, ``> 10⁶`` above :data:`LIFE_DISPLAY_CAP`, ``unknown``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "unknown"
    if value > LIFE_DISPLAY_CAP:
        return "> 10⁶"
    if value >= 1000:  # 4960, not 4.96e+03
        return f"{float(f'{value:.3g}'):.0f}"
    return f"{value:.3g}"


def _fmt_cell(value: Any, kind: str, name: str = "") -> str:
    if value is None:
        return ""
    if name in LIFE_COLUMNS:
        return html.escape(format_life(float(value)))
    if kind == "float":
        v = float(value)
        if v == 0:
            return "0"
        if not math.isfinite(v):
            return html.escape(str(v))
        if 1e3 <= abs(v) < 1e6:  # 11220, not 1.122e+04
            return f"{v:.0f}"
        if 1e-3 <= abs(v) < 1e3:
            return f"{v:.4g}"
        mantissa, exponent = f"{v:.2e}".split("e")
        return f"{mantissa}·10<sup>{int(exponent)}</sup>"
    if kind == "bool":
        return "yes" if value else "no"
    text = str(value)
    if name.endswith("_utc"):  # 2026-06-01T08:00:07.120+00:00 -> 2026-06-01 08:00:07.120
        text = text.replace("T", " ").removesuffix("+00:00")
    return html.escape(text)


def _cell_class(name: str, kind: str) -> str:
    if name.endswith("_utc"):
        return "time"
    return "num" if kind in ("int", "float") else "text"


def _html_table(table: Table, columns: Iterable[str] | None = None) -> str:
    """The table in a wrapper that scrolls sideways when it is wider than the page (the page never does)."""
    chosen = [(n, k) for n, k in table.columns if columns is None or n in columns]
    head = "".join(f"<th scope='col'>{html.escape(table.header(n))}</th>" for n, _ in chosen)
    body = []
    for row in table.rows[:HTML_MAX_ROWS]:
        cells = "".join(f"<td class='{_cell_class(n, k)}'>{_fmt_cell(row.get(n), k, n)}</td>" for n, k in chosen)
        body.append(f"<tr>{cells}</tr>")
    more = (f"<p class='note'>{len(table.rows) - HTML_MAX_ROWS} more rows in the CSV and Parquet files.</p>"
            if len(table.rows) > HTML_MAX_ROWS else "")
    return (f"<div class='table-wrap'><table id='table-{table.name}'><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table></div>{more}")


_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto; max-width: 1180px;
       color: #222; padding: 0 1em; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { margin-top: 2em; border-bottom: 1px solid #ccc; padding-bottom: .2em; }
h3 { font-size: 1.05em; margin-bottom: .3em; }
.table-wrap { max-width: 100%; overflow-x: auto; margin: .6em 0; }
table { border-collapse: collapse; font-size: .82em; }
th, td { border: 1px solid #ddd; padding: .2em .4em; vertical-align: top; }
th { background: #f3f3f3; text-align: left; font-weight: 600; min-width: 4em; max-width: 10em; }
td.num, td.time { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.time { text-align: left; }
td.text { max-width: 22em; overflow-wrap: break-word; }
.headline td:first-child { white-space: nowrap; }
img { max-width: 100%; height: auto; border: 1px solid #eee; } .note { color: #666; font-size: .9em; }
.standard { background: #f7f9fb; border-left: 3px solid #2e86c1; padding: .4em .8em; font-size: .9em; }
.files a { margin-right: 1em; } .headline td { font-size: 1.05em; }
.risk-low { color: #1e8449; } .risk-unknown { color: #7f8c8d; font-weight: bold; }
 .risk-elevated { color: #b9770e; } .risk-high, .risk-critical { color: #c0392b;
  font-weight: bold; }
"""

#: Columns of the squeal-events table shown on the page (the CSV has them all).
PAGE_SQUEAL_COLUMNS = ("recording", "wheel_id", "start_utc", "duration_s", "frequency_hz", LEVEL_DB, SPL_DBA,
                       "temperature_mean_c", "pressure_mean_bar", "speed_mean_kmh", "application_mode", RESONANT,
                       "twist_measured_mrad", "twist_predicted_mrad", DAMAGE, "damage_sn_range",
                       "damage_unknown_reason")
#: Columns of the wheels table shown on the page.
PAGE_WHEEL_COLUMNS = ("wheel_id", "squeal_events_in_selection", "resonant_events_in_selection", "damage_in_selection",
                      "cumulative_damage", "damage_sn_range", "squeal_hours", "distance_km", *LIFE_COLUMNS,
                      "risk_level", "risk_rule")
PAGE_RECORDING_COLUMNS = ("recording", "vehicle", "status", "detail", "start_utc", "data_seconds",
                          "brake_applications", "squeal_events", "processed_utc")


def write_report(store: EventStore, selection: Selection, out_dir: str | Path) -> ReportResult:
    """Collect, chart and tabulate; write ``index.html``, the PNGs, CSV and (with pyarrow) Parquet files."""
    data = collect(store, selection)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file in the way, no permission, a read-only disk
        raise UsageError(f"--out {out}: cannot create the report directory ({exc.strerror or exc})") from None
    notes: list[str] = []
    try:
        import pyarrow  # noqa: F401

        parquet = True
    except ImportError:
        parquet = False
        notes.append("pyarrow is not installed: tables written as CSV only (pip install pyarrow)")
    per, overall = occurrence_tables(data)
    counted = [r for r in overall.rows if r["brake_applications"] is not None]
    apps = sum(r["brake_applications"] for r in counted) if counted else None
    squealing = sum(r["applications_with_squeal"] for r in counted) if counted else None
    tables = {t.name: t for t in (
        recordings_table(data), overall, per, matrix_table(data, apps), application_class_table(data, apps),
        frequency_table(data),
        class_table(data, "by_temperature", "Squeal events by disc temperature", "temperature_mean_c",
                    TEMPERATURE_CLASS_C, "c", "°C"),
        class_table(data, "by_pressure", "Squeal events by brake pressure", "pressure_mean_bar", PRESSURE_CLASS_BAR,
                    "bar", "bar"),
        class_table(data, "by_speed", "Squeal events by speed", "speed_mean_kmh", SPEED_CLASS_KMH, "kmh", "km/h"),
        wheels_table(data), squeal_table(data))}
    files: list[Path] = []
    for table in tables.values():
        table.write_csv(out / f"{table.name}.csv")
        files.append(out / f"{table.name}.csv")
        if parquet:
            table.write_parquet(out / f"{table.name}.parquet")
            files.append(out / f"{table.name}.parquet")
    charts = {
        "occurrence": out / "occurrence.png", "matrix": out / "squeal_matrix.png",
        "classes": out / "by_application_class.png", "frequency": out / "by_frequency_band.png",
        "temperature": out / "by_temperature.png", "pressure": out / "by_pressure.png", "speed": out / "by_speed.png",
        "history": out / "history.png", "resonance": out / "resonance.png", "damage": out / "damage.png"}
    occurrence_chart(per, overall, charts["occurrence"])
    matrix_chart(tables["squeal_matrix"], charts["matrix"])
    application_class_chart(tables["by_application_class"], charts["classes"])
    _class_chart(tables["by_frequency_band"], "Squeal events by third-octave band",
                 "third-octave band (nominal centre frequency)", charts["frequency"])
    _class_chart(tables["by_temperature"], "Squeal events by disc temperature",
                 "mean disc temperature during the event (°C)", charts["temperature"])
    _class_chart(tables["by_pressure"], "Squeal events by brake pressure",
                 "mean brake pressure during the event (bar)", charts["pressure"])
    _class_chart(tables["by_speed"], "Squeal events by speed",
                 "mean wheel speed during the event (km/h)", charts["speed"])
    history_chart(data, per, charts["history"])
    resonance_chart(data, charts["resonance"])
    damage_chart(data, tables["wheels"], charts["damage"])
    if data.open_squeal:
        notes.append(f"{data.open_squeal} squeal events of interrupted runs are still open (no end, no damage): "
                     "not counted")
    if any(r["brake_applications"] is None for r in per.rows):
        notes.append("some recordings have no brake application count (stored by 'replay', not 'batch'): "
                     "no occurrence for them; 'squealguard batch --force' stores it")
    with_spl = sum(1 for e in data.squeal if e["data"].get(SPL_DBA) is not None)
    if data.squeal and with_spl < len(data.squeal):
        notes.append(f"{len(data.squeal) - with_spl} of {len(data.squeal)} squeal events have no sound level "
                     "(no microphone channel in their recording): the squeal matrix "
                     + ("counts only those with one" if with_spl else "uses the vibration level instead of dB(A)"))
    summary = {
        "selection": selection.describe(), "store": data.store_path, "recordings": len(data.recordings),
        "recordings_by_status": {s: sum(1 for r in data.recordings.values() if r.status == s)
                                 for s in sorted({r.status for r in data.recordings.values()})},
        "brake_applications": apps, "applications_with_squeal": squealing,
        "occurrence_percent": 100.0 * squealing / apps if apps else None,
        "squeal_events": len(data.squeal), "resonant_events": sum(1 for e in data.squeal if e["data"].get(RESONANT)),
        "squeal_events_with_spl": with_spl,
        "squeal_events_at_least_criterion": sum(1 for e in data.squeal if (e["data"].get(SPL_DBA) or -math.inf)
                                                >= SQUEAL_CRITERION_DBA),
        "damage_in_selection": _known_sum(data.squeal),
        "damage_unknown_events_in_selection": sum(1 for e in data.squeal if e["data"].get(DAMAGE) is None),
        "wheels": {w: {"cumulative_damage": r.cumulative_damage, "risk_level": r.level, "risk": r.to_json()}
                   for w, r in sorted(data.wheel_risk.items())},
        "parquet": parquet,
    }
    page = out / "index.html"
    page.write_text(_page(data, summary, tables, charts, parquet, notes), encoding="utf-8")
    return ReportResult(out, page, list(charts.values()), tables, files, summary, notes)


def _links(name: str, parquet: bool) -> str:
    links = [f"<a href='{name}.csv'>{name}.csv</a>"]
    if parquet:
        links.append(f"<a href='{name}.parquet'>{name}.parquet</a>")
    return f"<p class='files'>{''.join(links)}</p>"


#: What each section follows of the standards, and where it departs (docs/report.md has the same, longer).
STANDARD_NOTES = {
    "occurrence": "Follows SAE J2521's definition of occurrence (J2521 issued 2001-05, §3.1 \"Occurrence "
                  "(absolute)\": the share of all brake applications with a squeal). Departs: an application "
                  "counts when squealguard's squeal detector found a tonal squeal in it (on the vibration "
                  "channel), not when a microphone's peak level reached 70 dB(A); the applications are the "
                  "pipeline's (pressure above its on-threshold), not a dynamometer schedule's.",
    "matrix": "Follows the shape of SAE J2521's squeal evaluation (frequency band against sound level, the "
              "70 dB(A) criterion, the 1–16 kHz squeal range) and VDA 306's \"main peak\" view (one "
              "frequency and one level per noisy event; VDA 306 04/2013 §5.2 \"Main Peak Chart\", by its "
              "table of contents). Departs: with a microphone the level is L_AFmax of the event (A-weighted per "
              "IEC 61672-1, Fast); without one it is the squeal's vibration level, which is no sound level and "
              "says so in the axis; bands are third octaves, not the standard's own class limits (not "
              "verified here).",
    "classes": "In the spirit of SAE J2521's sections (drag and deceleration modules, cold and hot "
               "temperature modules) — the sections' numbers, speeds and temperatures are not reproduced: "
               "the classes are squealguard's own (drag: speed falls by at most 10 % during the application; cold "
               "< 50 °C, hot ≥ 150 °C disc temperature). Each brake application is classed by its own brake "
               "state and the occurrence is per class (squealing applications of the class / applications of the "
               "class), as J2521 gives it per section; stores written before issue 17 have no per-application "
               "records, and then only the absolute occurrence (share of all applications) is shown.",
    "frequency": "Third-octave bands (base 10, nominal centre frequencies of IEC 61260-1), as used for squeal "
                 "frequency in SAE J2521 and VDA 306 (§5.5 \"Frequency, Noise and Peak-Time Chart\", by its "
                 "table of contents). The resonant/not-resonant split is squealguard's own.",
    "context": "Events by their brake state, like VDA 306's charts over temperature, pressure and speed "
               "(the chart's class widths — 25 °C, 5 bar, 10 km/h — are squealguard's choice, not the "
               "recommendation's); mean values during each event.",
    "history": "Like VDA 306's history chart (§5.4 \"History Chart\", by its table of contents): every event at "
               "its time. Departs: time is calendar time over a campaign, not brake-application number.",
    "own": "Not from any noise standard: squealguard's own (the twin and spoke fatigue).",
}


def _standard(key: str) -> str:
    return f"<p class='standard'><b>Standards:</b> {html.escape(STANDARD_NOTES[key])}</p>"


def _page(data: ReportData, summary: dict[str, Any], tables: dict[str, Table], charts: dict[str, Path],
          parquet: bool, notes: list[str]) -> str:
    def img(key: str, alt: str) -> str:
        return f"<p><img src='{charts[key].name}' alt='{html.escape(alt)}'></p>"

    occurrence = summary["occurrence_percent"]
    statuses = ", ".join(f"{n} {s}" for s, n in summary["recordings_by_status"].items())
    wheel_lines = "".join(
        f"<tr><td>wheel {html.escape(str(w))}</td><td>risk <span class='risk-{r.level}'>{r.level.upper()}</span> "
        f"({html.escape(r.rule)}); cumulative damage {html.escape(r.damage_text())}; damage rate "
        f"{html.escape(r.rates_text())}; remaining life {html.escape(r.life_text(format_life))}</td></tr>"
        for w, r in sorted(data.wheel_risk.items()))
    generated = datetime.now(UTC).isoformat(timespec="seconds")
    with_spl = summary["squeal_events_with_spl"]
    spl_line = (f"{summary['squeal_events_at_least_criterion']} of {with_spl} events with a sound level reached "
                f"{SQUEAL_CRITERION_DBA:g} dB(A) (L_AFmax)" if with_spl
                else "no microphone channel: no sound level in dB(A) (the squeal matrix uses the vibration level)")
    sections = [
        ("Noise occurrence per brake application",
         "The share of brake applications with at least one squeal event, per wheel over every selected "
         "recording and per recording. Applications are counted by the pipeline (pressure above the "
         "on-threshold); squeal events outside an application are listed but not counted.", "occurrence",
         img("occurrence", "noise occurrence"), ["occurrence_by_wheel", "occurrence_by_recording"]),
        ("Squeal matrix: frequency band × level",
         "Events per third-octave band and level class; per band the share of events and the absolute "
         f"occurrence. The criterion is {SQUEAL_CRITERION_DBA:g} dB(A): {spl_line}.", "matrix",
         img("matrix", "squeal matrix"), ["squeal_matrix"]),
        ("Squeal by brake-application class",
         "Drag (steady speed) or deceleration (speed falling by more than 10 % during the application), and the "
         f"disc temperature module (cold < {COLD_BELOW_C:g} °C, warm, hot ≥ {HOT_FROM_C:g} °C).", "classes",
         img("classes", "squeal by brake-application class"), ["by_application_class"]),
        ("Squeal events by frequency band", "Third-octave bands (base 10), nominal centre frequencies; the "
         "squeal range 1–16 kHz is always shown.", "frequency", img("frequency", "events by frequency band"),
         ["by_frequency_band"]),
        ("Squeal events by disc temperature, brake pressure and speed",
         "Classes of the mean value during each event: "
         f"{TEMPERATURE_CLASS_C:g} °C, {PRESSURE_CLASS_BAR:g} bar, {SPEED_CLASS_KMH:g} km/h.", "context",
         img("temperature", "events by temperature") + img("pressure", "events by pressure")
         + img("speed", "events by speed"), ["by_temperature", "by_pressure", "by_speed"]),
        ("History over the campaign", "Every squeal event at its start time, and the noise occurrence of each "
         "recording at the recording's start.", "history", img("history", "history"), []),
        ("Squeal frequency against the hub–rim frequency",
         "Each squeal event at the hub–rim frequency it was assessed against (identified from the data, or the "
         "twin's). Inside the shaded band the squeal drives the hub–rim mode near resonance "
         f"(|f_S − f_H| ≤ {RESONANCE_MAX_BANDWIDTHS:g} half-power bandwidths).", "own",
         img("resonance", "resonance"), []),
        ("Cumulative spoke damage and risk per wheel",
         "Miner's sum of every stored squeal event of the wheel (all its recordings, not only this selection), "
         "with the risk thresholds. The risk is the one every squealguard command shows (docs/risk.md): the "
         "level from the cumulative damage and the remaining life at the wheel's observed damage rate (its "
         "damage over its hours of squeal), unknown when a counted event's damage is unknown and the known "
         "part reaches no level; the damage range is over the S–N alternatives (nominal, Basquin slopes 3 and "
         "7, EN 1993-1-9 category 50 for threaded rods). Remaining lives above 10⁶ are shown as > 10⁶ (the "
         "CSV has the number).", "own", img("damage", "cumulative damage"), ["wheels"]),
        ("Recordings", "", None, "", ["recordings"]),
        ("Squeal events", "Twist in mrad, temperature in °C, speed in km/h, pressure in bar; the vibration level "
         "in dB re 1 m/s² RMS of the channel the squeal was found on, the sound level in dB(A) re 20 µPa. Every "
         "column is in squeal_events.csv.", None, "", ["squeal_events"]),
    ]
    squeal_rows = tables["squeal_events"].rows
    constant = [c for c in ("recording", "wheel_id") if len(squeal_rows) > 1 and len({r[c] for r in squeal_rows}) == 1]
    if constant:  # one recording or one wheel: said once above the table, not in every row
        sections[-1] = (*sections[-1][:1], sections[-1][1] + " All events: " + ", ".join(
            f"{HEADERS[c].lower()} {squeal_rows[0][c]}" for c in constant) + ".", *sections[-1][2:])
    empty = {c for c in (SPL_DBA, "damage_unknown_reason") if all(r.get(c) is None for r in squeal_rows)}
    page_columns = {"squeal_events": [c for c in PAGE_SQUEAL_COLUMNS if c not in constant and c not in empty],
                    "wheels": PAGE_WHEEL_COLUMNS,
                    "recordings": PAGE_RECORDING_COLUMNS,
                    "occurrence_by_recording": [n for n, _ in tables["occurrence_by_recording"].columns
                                                if n not in ("recording_id", "wheel")]}
    body = []
    for title, text, standard, image, names in sections:
        body.append(f"<h2>{html.escape(title)}</h2>")
        if text:
            body.append(f"<p>{html.escape(text)}</p>")
        if standard:
            body.append(_standard(standard))
        body.append(image)
        for name in names:
            table = tables[name]
            body.append(f"<h3>{html.escape(table.title)}</h3>")
            shown = page_columns.get(name) or [n for n, _ in table.columns]
            if all(r.get(SPL_DBA) is None for r in table.rows):  # no microphone: no empty sound-level column
                shown = [n for n in shown if n != SPL_DBA]
            body.append(_html_table(table, shown))
            body.append(_links(name, parquet))
    note_html = "".join(f"<p class='note'>Note: {html.escape(n)}</p>" for n in notes)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>squealguard report: {html.escape(summary['selection'])}</title>
<style>{_CSS}</style></head><body>
<h1>squealguard report</h1>
<p>{html.escape(summary['selection'])} &middot; store {html.escape(summary['store'])} &middot; generated
{generated}</p>
<div class="table-wrap"><table class="headline">
<tr><td>recordings</td><td>{summary['recordings']} ({html.escape(statuses)})</td></tr>
<tr><td>brake applications</td><td>{summary['brake_applications'] if summary['brake_applications'] is not None
                                   else 'unknown'}</td></tr>
<tr><td>noise occurrence</td><td>{'-' if occurrence is None else f'{occurrence:.1f} %'}
 ({summary['applications_with_squeal'] if summary['applications_with_squeal'] is not None else '?'} applications
 with squeal)</td></tr>
<tr><td>squeal events</td><td>{summary['squeal_events']} ({summary['resonant_events']} in resonance with the
 hub–rim mode)</td></tr>
<tr><td>sound level</td><td>{html.escape(spl_line)}</td></tr>
<tr><td>damage in the selection</td><td>{'unknown (' + str(summary['damage_unknown_events_in_selection'])
 + ' events without damage)' if summary['damage_in_selection'] is None
 else format(summary['damage_in_selection'], '.4g') + ' (Miner)'}</td></tr>
{wheel_lines}
</table></div>
{note_html}
{''.join(body)}
</body></html>
"""
