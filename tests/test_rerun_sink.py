"""The Rerun sink: a synthetic run saved to .rrd and read back with ``rerun.chunk``.

Strict mode is on for every sink here, so any logging error fails the test.
"""

from __future__ import annotations

import os

os.environ["RERUN_TELEMETRY_ENABLED"] = "false"

import argparse
import contextlib
import json
import signal
import socket
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from squealguard.detectors.events import Event
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock

from squealguard.cli.options import add_rerun_options, make_rerun_sink
from squealguard.errors import UsageError
from squealguard.service.risk import risk_from_life
from squealguard.sinks.base import RunInfo
from squealguard.sinks.rerun import (
    DEFAULT_CONNECT_URL,
    RerunSink,
    RerunSinkConfig,
    RerunSinkError,
    RerunTarget,
    WheelEntities,
    format_event,
    parse_rerun_option,
    rerun_command,
    spawn_local_viewer,
)

T0 = 1_700_000_000 * NS_PER_S
FS = 25_600.0
BLOCK = 1024
DURATION_S = 6.0
SQUEAL_HZ = 1712.0
GAP = (4.40, 4.60)  # hub_accel missing (s after T0)
ENV = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}


def ns(t_s: float) -> int:
    return T0 + round(t_s * NS_PER_S)


def epoch_s(t_s: float) -> float:
    return T0 / NS_PER_S + t_s


# ---------------------------------------------------------------------------------------------
# a synthetic run


@dataclass
class SyntheticRun:
    """Blocks of one or more wheels with events to emit after given data times."""

    wheels: tuple[str, ...] = ("front",)
    items: list[tuple[int, int, SampleBlock | Gap]] = field(default_factory=list)
    events: list[tuple[int, Event]] = field(default_factory=list)
    #: event id → the wheel's risk object once that event is emitted (as ``Pipeline._refresh_risk`` puts it in
    #: the state before the sinks see the closed event)
    risk_after: dict[str, dict[str, Any]] = field(default_factory=dict)

    def stream(self) -> Iterator[SampleBlock | Gap | Event]:
        """Blocks in time order, each event right after the first block that ends past its emit time."""
        pending = sorted(self.events, key=lambda item: item[0])
        for _, _, item in sorted(self.items, key=lambda x: (x[0], x[1])):
            yield item
            end = item.end_ns
            while pending and end >= pending[0][0]:
                yield pending.pop(0)[1]
        for _, event in pending:
            yield event


def squeal_track(t_from: float, t_to: float, f0: float, step: float = 0.05) -> list[list[float]]:
    times = np.arange(t_from, t_to + 1e-9, step)
    return [[epoch_s(t), f0 + 3.0 * np.sin(2.0 * t)] for t in times]


def synthetic_run(wheels: tuple[str, ...] = ("front",)) -> SyntheticRun:
    """6 s per wheel: hub and caliper accel at 25.6 kHz with a 1712 Hz squeal 2.0–3.5 s and a
    2500 Hz one 5.0–5.3 s, slow signals at 100 Hz, a hub_accel gap, five events per wheel."""
    run = SyntheticRun(wheels)
    rng = np.random.default_rng(7)
    n_blocks = int(DURATION_S * FS / BLOCK)
    for order, wheel in enumerate(wheels):
        for k in range(n_blocks):
            t = (k * BLOCK + np.arange(BLOCK)) / FS
            tone = np.where((t >= 2.0) & (t < 3.5), 20.0 * np.sin(2 * np.pi * SQUEAL_HZ * t), 0.0)
            tone += np.where((t >= 5.0) & (t < 5.3), 5.0 * np.sin(2 * np.pi * 2500.0 * t), 0.0)
            t0 = ns(k * BLOCK / FS)
            for i, role in enumerate(("hub_accel", "caliper_accel")):
                if role == "hub_accel" and GAP[0] <= t[0] < GAP[1]:
                    continue
                x = tone * (0.5 if role == "hub_accel" else 1.0) + 0.05 * rng.standard_normal(BLOCK)
                run.items.append((t0, 10 * order + i, SampleBlock(f"{wheel}/{role}", "m/s^2", t0, FS, x, k)))
        run.items.append((ns(GAP[0]), 10 * order, Gap(f"{wheel}/hub_accel", ns(GAP[0]), ns(GAP[1]), "dropout")))
        for k in range(int(DURATION_S * 10)):
            t = (k * 10 + np.arange(10)) / 100.0
            for i, (role, unit, x) in enumerate((
                    ("brake_pressure", "bar", np.where((t > 1.8) & (t < 5.5), 25.0, 0.5)),
                    ("wheel_speed", "km/h", 25.0 - t),
                    ("disc_temperature", "degC", 40.0 + 5.0 * t))):
                run.items.append((ns(k * 0.1), 10 * order + 2 + i, SampleBlock(f"{wheel}/{role}", unit, ns(k * 0.1),
                                                                                 100.0, x, k)))
        channel = f"{wheel}/caliper_accel"
        hub = {"hub_frequency_hz": 1700.0, "hub_damping_ratio": 0.01, "hub_frequency_source": "identified"}
        run.events.append((ns(1.6), Event("hub_mode", wheel, ns(0.5), ns(1.5), f"{wheel}/hub_accel", data={
            "frequency_hz": 1700.0, "frequency_std_hz": 3.0, "damping_ratio": 0.01})))
        opened = Event("squeal", wheel, ns(2.0), None, channel, data={
            "frequency_hz": SQUEAL_HZ, "frequency_track": squeal_track(2.0, 2.25, SQUEAL_HZ), "level_db": 23.0,
            "resonant": True, "distance_half_power_bandwidths": 0.35, **hub})
        run.events.append((ns(2.3), opened))
        closed = opened.closed(ns(3.5), **{
            "frequency_track": squeal_track(2.0, 3.5, SQUEAL_HZ), "twist_measured_rad": 3.1e-3,
            "twist_predicted_rad": 2.9e-3, "twist_ratio": 1.07, "damage": 2.3e-3, "wheel_damage_total": 2.3e-3,
            "stress_amplitude_pa": 57e6,
            "twist_track": [[epoch_s(t), 3.1e-3] for t in np.arange(2.0, 3.5, 0.1)]})
        run.events.append((ns(3.7), closed))
        second = Event("squeal", wheel, ns(5.0), ns(5.3), channel, data={
            "frequency_hz": 2500.0, "frequency_track": squeal_track(5.0, 5.3, 2500.0), "resonant": False,
            "distance_half_power_bandwidths": 23.5, "damage": 1e-5, "wheel_damage_total": 2.31e-3, **hub})
        run.events.append((ns(5.5), second))
        # the wheel's stored life (earlier drives) makes it HIGH after the first squeal, CRITICAL after the second
        run.risk_after[closed.event_id] = stored_risk(f"{wheel}-wheel", [0.35])
        run.risk_after[second.event_id] = stored_risk(f"{wheel}-wheel", [0.35, 0.7])
        run.events.append((ns(5.8), Event("hub_mode_drift", wheel, ns(5.6), None, f"{wheel}/hub_accel", data={
            "baseline_frequency_hz": 1700.0, "frequency_hz": 1650.0, "drop_percent": 2.9})))
    return run


EVENTS_PER_WHEEL = 5


def stored_risk(wheel_id: str, damages: list[float | None], reason: str = "no wheel geometry") -> dict[str, Any]:
    """The risk object of a wheel whose store holds one 1 s squeal per damage (the one definition, docs/risk.md)."""
    events = [{"kind": "squeal", "wheel_id": wheel_id, "event_id": f"e{k}", "recording_id": "r",
               "start_ns": ns(k), "end_ns": ns(k + 1),
               "data": {"damage": d} if d is not None else {"damage": None, "damage_unknown_reason": reason}}
              for k, d in enumerate(damages)]
    return risk_from_life(wheel_id, events, [{"recording_id": "r", "wheel_id": wheel_id, "brake_applications": 3,
                                              "data_seconds": 60.0, "distance_km": 0.5}]).to_json()


def run_info(run_id: str, wheels: tuple[str, ...], state: Any = None) -> RunInfo:
    return RunInfo(run_id=run_id, vehicle="test-bike", wheels={w: f"{w}-wheel" for w in wheels},
                   source="synthetic", state=state)


def feed(sinks: list[RerunSink], run: SyntheticRun, run_id: str = "test-run") -> None:
    """The run through the sinks as the pipeline sends it: the state's wheel risk is set before each closed
    squeal reaches the sinks; the final status is ``finished``."""
    risks: dict[str, dict[str, Any] | None] = dict.fromkeys(run.wheels)

    def state() -> dict[str, Any]:
        return {"wheels": {w: {"risk": risk} for w, risk in risks.items()}}

    for sink in sinks:
        sink.open(run_info(run_id, run.wheels, state))
    for sink in sinks:
        sink.on_status({"status": "running", "progress": 0.0})
    for item in run.stream():
        if isinstance(item, Event) and item.event_id in run.risk_after:
            risks[item.wheel] = run.risk_after[item.event_id]
        for sink in sinks:
            if isinstance(item, Event):
                sink.on_event(item)
            else:
                sink.on_block(item)
    for sink in sinks:
        sink.on_status({"status": "finished", "progress": 1.0})
        sink.close()


# ---------------------------------------------------------------------------------------------
# reading .rrd files back (rerun 0.41: rerun.chunk.RrdReader; rerun.dataframe is gone)


@dataclass
class Entity:
    times_ns: np.ndarray
    columns: dict[str, list[Any]]
    static: dict[str, list[Any]]


def read_rrd(path: Path, blueprint: bool = False) -> dict[str, Entity]:
    """Entity path → its temporal rows (sorted by time) and static components."""
    reader = RrdReader(path)
    store = reader.blueprints()[-1] if blueprint else None
    temporal: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    static: dict[str, dict[str, list[Any]]] = defaultdict(dict)
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        if chunk.is_static or "time" not in batch.schema.names:
            for name in batch.schema.names:
                if ":" in name:
                    static[chunk.entity_path][name] = batch.column(name).to_pylist()
            temporal.setdefault(chunk.entity_path, [])
        else:
            temporal[chunk.entity_path].append(batch)
    out = {}
    for path_, batches in temporal.items():
        times: list[int] = []
        columns: dict[str, list[Any]] = defaultdict(list)
        for batch in batches:
            before, n = len(times), batch.num_rows
            times.extend(batch.column("time").cast(pa.int64()).to_pylist())
            for name in batch.schema.names:
                if ":" in name:
                    if name not in columns:
                        columns[name] = [None] * before
                    columns[name].extend(batch.column(name).to_pylist())
            for name, values in columns.items():
                if name not in batch.schema.names:
                    values.extend([None] * n)
        order = np.argsort(np.asarray(times, dtype=np.int64), kind="stable")
        out[path_] = Entity(np.asarray(times, dtype=np.int64)[order],
                            {k: [v[i] for i in order] for k, v in columns.items()}, static.get(path_, {}))
    return out


def texts(entity: Entity, component: str = "TextLog:text") -> list[str]:
    """One string per row of a text component; text bodies without the full UTC time the sink puts first
    (``test_text_rows_start_with_their_full_time`` checks it)."""
    rows = [v[0] for v in entity.columns[component] if v]
    return [r.split("  ", 1)[1] if component == "TextLog:text" else r for r in rows]


def view_names(path: Path) -> list[str]:
    """Display names of the views in the file's blueprint."""
    names = []
    for chunk in RrdReader(path).stream(store=RrdReader(path).blueprints()[-1]):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names.extend(n for row in batch.column("ViewBlueprint:display_name").to_pylist() for n in row or [])
    return names


def scalars(entity: Entity) -> tuple[np.ndarray, np.ndarray]:
    """Times and scalar rows (rows with a Clear or without scalars dropped)."""
    values = entity.columns.get("Scalars:scalars", [])
    keep = [i for i, v in enumerate(values) if v]
    return entity.times_ns[keep], np.array([values[i] for i in keep], dtype=float)


# ---------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Entity], RerunSink, SyntheticRun]:
    path = tmp_path_factory.mktemp("rerun") / "run.rrd"
    run = synthetic_run()
    sink = RerunSink(("save", path), strict=True)
    start = time.perf_counter()
    feed([sink], run)
    elapsed = time.perf_counter() - start
    print(f"rerun sink: {len(run.items)} items in {elapsed:.2f} s")
    return path, read_rrd(path), sink, run


# ---------------------------------------------------------------------------------------------
# tests: the saved recording


DOCUMENTED = [
    "/front/signals/hub_accel", "/front/signals/caliper_accel",
    "/front/raw/hub_accel", "/front/raw/caliper_accel",
    "/front/operating_point/brake_pressure_bar", "/front/operating_point/wheel_speed_kmh",
    "/front/operating_point/disc_temperature_c",
    "/front/spectrogram",
    "/front/frequency/squeal/0", "/front/frequency/squeal/1",
    "/front/frequency/hub_rim", "/front/frequency/resonance_band",
    "/front/frequency/markers/squeal", "/front/frequency/markers/resonance",
    "/front/frequency/markers/hub_mode_drift",
    "/front/twist/track_mrad", "/front/twist/measured_mrad", "/front/twist/predicted_mrad",
    "/front/damage/cumulative", "/front/damage/per_event",
    "/front/events", "/front/risk", "/front/gaps", "/status",
]


def test_documented_entities_exist(saved) -> None:
    _, entities, sink, _ = saved
    missing = [p for p in DOCUMENTED if p not in entities or not len(entities[p].times_ns)]
    assert not missing, f"missing entities: {missing}; have {sorted(entities)}"
    e = WheelEntities("front")
    assert {e.signal("hub_accel"), e.raw("caliper_accel"), e.operating_point("wheel_speed"), e.spectrogram,
            e.squeal(0), e.hub_rim, e.resonance_band, e.marker("resonance"), e.twist_track, e.twist_measured,
            e.twist_predicted, e.damage_cumulative, e.damage_event, e.events, e.risk, e.gaps} <= set(DOCUMENTED)
    assert sink.health()["errors"] == 0
    assert not [p for p in entities if p.startswith("/__warnings")]


def test_recording_identity(saved) -> None:
    path, *_ = saved
    (recording,) = RrdReader(path).recordings()
    assert recording.application_id == "squealguard"
    assert recording.recording_id == "test-run"


def test_one_text_row_per_event(saved) -> None:
    _, entities, sink, _ = saved
    log = entities["/front/events"]
    lines, levels = texts(log), texts(log, "TextLog:level")
    assert len(lines) == len(levels) == EVENTS_PER_WHEEL == sink.health()["events"]
    by_text = dict(zip(lines, levels, strict=True))
    resonant_open = next(t for t in lines if t.startswith("squeal #0") and "open" in t)
    assert "RESONANCE (0.3 bandwidths" in resonant_open and by_text[resonant_open] == "WARN"
    closed = next(t for t in lines if t.startswith("squeal #0") and "closed" in t)
    assert "twist 3.1 mrad" in closed and "damage 2.3e-3" in closed and by_text[closed] == "ERROR"
    assert by_text[next(t for t in lines if "DRIFT" in t)] == "ERROR"
    assert by_text[next(t for t in lines if t.startswith("hub–rim mode"))] == "INFO"
    assert by_text[next(t for t in lines if t.startswith("squeal #1"))] == "ERROR"  # the wheel is CRITICAL
    assert "wheel risk HIGH: cumulative damage 0.35 ≥ 0.3" in closed  # the wheel's, not the event's
    assert "wheel risk CRITICAL" in next(t for t in lines if t.startswith("squeal #1"))
    status = texts(entities["/status"])
    assert len(status) == 2 and "running" in status[0] and "finished" in status[1]
    assert texts(entities["/front/gaps"]) == ["gap in front/hub_accel: 0.200 s (dropout)"]


def test_squeal_points_equal_the_frequency_track(saved) -> None:
    _, entities, _, run = saved
    closed = [e for _, e in run.events if e.kind == "squeal" and e.end_ns is not None]
    for number, event in enumerate(closed):
        times, values = scalars(entities[f"/front/frequency/squeal/{number}"])
        track = np.asarray(event.data["frequency_track"])
        np.testing.assert_allclose(values[:, 0], track[:, 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(times / NS_PER_S, track[:, 0], rtol=0, atol=1e-6)
    markers_t, markers_f = scalars(entities["/front/frequency/markers/squeal"])
    assert list(markers_t) == [ns(2.0), ns(5.0)] and list(markers_f[:, 0]) == [SQUEAL_HZ, 2500.0]
    res_t, _ = scalars(entities["/front/frequency/markers/resonance"])
    assert list(res_t) == [ns(2.0)]


def test_hub_rim_line_and_resonance_band(saved) -> None:
    _, entities, _, _ = saved
    _, hub = scalars(entities["/front/frequency/hub_rim"])
    assert set(hub[:, 0]) == {1700.0, 1650.0}
    _, band = scalars(entities["/front/frequency/resonance_band"])
    assert band.shape[1] == 2
    half = 2.0 * 2.0 * 0.01 * 1700.0  # ± 2 half-power bandwidths
    np.testing.assert_allclose(band[0], [1700.0 - half, 1700.0 + half])


def test_twist_and_damage(saved) -> None:
    _, entities, _, _ = saved
    t, measured = scalars(entities["/front/twist/measured_mrad"])
    assert list(t) == [ns(3.5)] and measured[0, 0] == pytest.approx(3.1)
    _, predicted = scalars(entities["/front/twist/predicted_mrad"])
    assert predicted[0, 0] == pytest.approx(2.9)
    _, track = scalars(entities["/front/twist/track_mrad"])
    assert len(track) == 15 and np.allclose(track[:, 0], 3.1)
    t, total = scalars(entities["/front/damage/cumulative"])
    assert list(t) == [ns(3.5), ns(5.3)] and list(total[:, 0]) == [2.3e-3, 2.31e-3]
    assert "SeriesLines:interpolation_mode" in entities["/front/damage/cumulative"].static


def test_decimated_signals_cover_the_run(saved) -> None:
    _, entities, _, _ = saved
    span = int(DURATION_S * FS / BLOCK) * BLOCK / FS  # whole blocks
    for role in ("hub_accel", "caliper_accel"):
        times, env = scalars(entities[f"/front/signals/{role}"])
        assert env.shape[1] == 2 and (env[:, 0] <= env[:, 1]).all()
        assert times[0] - T0 < 0.005 * NS_PER_S and T0 + span * NS_PER_S - times[-1] < 0.005 * NS_PER_S
        rate = len(times) / span
        expected = 200 if role == "caliper_accel" else 200 * (1 - (GAP[1] - GAP[0]) / span)
        assert rate == pytest.approx(expected, rel=0.03)
        squeal = (times > ns(2.1)) & (times < ns(3.4))
        assert env[squeal, 1].min() > 5.0 and abs(env[times < ns(1.9), 1]).max() < 1.0
    hub_t, _ = scalars(entities["/front/signals/hub_accel"])
    assert not ((hub_t > ns(GAP[0] + 0.01)) & (hub_t < ns(GAP[1] - 0.01))).any()
    assert "Clear:is_recursive" in entities["/front/signals/hub_accel"].columns  # the line breaks at the gap
    for name in ("brake_pressure_bar", "wheel_speed_kmh", "disc_temperature_c"):
        times, _ = scalars(entities[f"/front/operating_point/{name}"])
        assert len(times) == DURATION_S * 100
    _, pressure = scalars(entities["/front/operating_point/brake_pressure_bar"])
    assert pressure.max() == 25.0


def test_raw_band_only_around_events(saved) -> None:
    _, entities, _, _ = saved
    for role in ("hub_accel", "caliper_accel"):
        times, raw = scalars(entities[f"/front/raw/{role}"])
        t = (times - T0) / NS_PER_S
        # squeal 0: 2.0–3.5 s (pre 0.2 s from the ring buffer), capped at 1 s from the band's start (deliberately
        # changed with issue 17, was 2 s: the raw bands are most of the .rrd); squeal 1: 5.0–5.3 s ± 0.2 s, all
        # from the ring buffer
        first = (t >= 1.8 - 1e-6) & (t <= 2.8 + 1e-6)
        second = (t >= 4.8 - 1e-6) & (t <= 5.5 + 1e-6)
        assert (first | second).all(), t[~(first | second)]
        assert t[first].min() == pytest.approx(1.8, abs=1 / FS) and t[first].max() == pytest.approx(2.8, abs=2 / FS)
        assert t[second].min() == pytest.approx(4.8, abs=1 / FS) and t[second].max() == pytest.approx(5.5, abs=1 / FS)
        assert len(np.unique(times)) == len(times)  # nothing logged twice
        assert first.sum() == pytest.approx((t[first].max() - 1.8) * FS, abs=2)
        if role == "caliper_accel":
            assert np.abs(raw[(t > 2.1) & (t < 3.4), 0]).max() > 15.0


def test_spectrogram_shows_the_squeal(saved) -> None:
    """Deliberately changed with issue 17: an RGB image (Viridis over −40…+40 dB) sent in columns, 20 ms
    columns (the detector hop), one frame per second plus a blank one at the first sample; was a Tensor."""
    _, entities, _, _ = saved
    spec = entities["/front/spectrogram"]
    frames = spec.columns["Image:buffer"]
    assert len(frames) == pytest.approx(DURATION_S / 1.0 + 1, abs=1)
    assert spec.times_ns[0] == T0  # the blank first frame: the view is never empty
    fmt = spec.columns["Image:format"][0][0]
    rows, cols = fmt["height"], fmt["width"]
    assert rows == 161 and cols == 200  # 0–8 kHz at 50 Hz, 4 s at 20 ms
    during = int(np.argmin(np.abs(spec.times_ns - ns(3.4))))
    rgb = np.asarray(frames[during][0], dtype=np.uint8).reshape(rows, cols, 3)
    lut = np.round(matplotlib.colormaps["viridis"](np.linspace(0, 1, 256))[:, :3] * 255).astype(int)
    # back to dB through the colour map (nearest entry)
    index = np.argmin(((rgb[:, :, None, :].astype(int) - lut[None, None]) ** 2).sum(axis=-1), axis=-1)
    image_db = -40.0 + index * (80.0 / 255.0)
    peak_row = np.unravel_index(np.argmax(image_db), image_db.shape)[0]
    frequency = (rows - 1 - peak_row) * 50.0  # row 0 is the top of the band
    assert abs(frequency - SQUEAL_HZ) <= 50.0
    assert image_db.max() == pytest.approx(20 * np.log10(20 / np.sqrt(2)), abs=3.0)  # dB re 1 m/s² RMS
    labels = entities["/front/spectrogram/frequency_axis"].static["Points2D:labels"][0]
    assert labels[0] == "0 Hz" and labels[-1] == "8 kHz" and len(labels) == 9


def test_text_rows_start_with_their_full_time(saved) -> None:
    _, entities, _, _ = saved
    log = entities["/front/events"]
    for t_ns, row in zip(log.times_ns, log.columns["TextLog:text"], strict=True):
        stamp = row[0].split("  ", 1)[0]
        assert stamp.endswith("Z") and np.datetime64(stamp[:-1], "ns") == np.datetime64(int(t_ns), "ns"), row
    table = entities["/front/event_table"].static["TextDocument:text"][-1][0]  # the last rewrite
    assert table.count("\n- **") == EVENTS_PER_WHEEL + 3  # events, 2 risk lines, 1 gap
    assert "2023-11-14 22:13:22.000" in table  # the first squeal's start (T0 + 2 s) in full


def test_blueprint_is_in_the_file(saved) -> None:
    path, *_ = saved
    blueprints = RrdReader(path).blueprints()
    assert len(blueprints) == 1  # a saved file gets its blueprint once, at close
    names = view_names(path)
    # view names deliberately changed with issue 17 (the legends are hidden: the titles say the series)
    for prefix in ("front: squeal frequency (red) vs hub–rim mode", "front: twist [mrad]", "front: damage",
                   "front: spectrogram 0–8 kHz", "front: accelerations", "front: brake pressure [bar]",
                   "front: events (UTC)", "front: event log"):
        assert any(n.startswith(prefix) for n in names), (prefix, names)
    bp = read_rrd(path, blueprint=True)
    assert "/viewport" in bp
    (selection,) = bp["/time_panel"].static["TimePanelBlueprint:time_selection"][0]
    assert selection == {"min": ns(1.0), "max": ns(5.0)}  # around the first squeal (2.0 s)


def test_columns_in_batches_hold_the_same_rows_as_block_by_block(saved, tmp_path: Path) -> None:
    """The batched ``send_columns`` (1 s of data per call, 4 spectrogram frames per call) gives exactly the rows
    of sending every block on its own (batch_s=0: one call per block and entity, one per spectrogram frame)."""
    path, batched, _, run = saved
    single = tmp_path / "single.rrd"
    sink = RerunSink(("save", single), strict=True, config=RerunSinkConfig(batch_s=0.0, spectrogram_frames_per_call=1))
    feed([sink], run)
    one_by_one = read_rrd(single)
    chunks = {p: sum(1 for c in RrdReader(f).stream() if c.entity_path == "/front/signals/caliper_accel")
              for p, f in (("batched", path), ("single", single))}
    assert chunks["batched"] * 5 < chunks["single"]  # the batching is real: fewer, larger chunks
    assert set(batched) == set(one_by_one)
    for entity, rows in one_by_one.items():
        other = batched[entity]
        assert np.array_equal(rows.times_ns, other.times_ns), entity
        assert rows.columns.keys() == other.columns.keys(), entity
        for name, values in rows.columns.items():
            assert values == other.columns[name], (entity, name)
    counts = {e: len(scalars(batched[e])[0]) for e in ("/front/signals/caliper_accel", "/front/raw/caliper_accel",
                                                       "/front/operating_point/wheel_speed_kmh")}
    assert counts["/front/operating_point/wheel_speed_kmh"] == DURATION_S * 100
    assert counts["/front/signals/caliper_accel"] == pytest.approx(DURATION_S * 200, rel=0.03)
    assert counts["/front/raw/caliper_accel"] == sink.health()["raw_samples"] // 2


def test_rrd_verify_passes(saved) -> None:
    path, *_ = saved
    result = subprocess.run([*rerun_command(), "rrd", "verify", str(path)], capture_output=True, text=True, env=ENV,
                            timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_two_sinks_two_wheels(tmp_path: Path) -> None:
    run = synthetic_run(("front", "rear"))
    front, rear, both = tmp_path / "front.rrd", tmp_path / "rear.rrd", tmp_path / "both.rrd"
    sinks = [RerunSink(("save", front), wheels=["front"], strict=True),
             RerunSink(("save", rear), wheels=["rear"], strict=True),
             RerunSink(("save", both), strict=True)]
    feed(sinks, run, run_id="two-wheels")
    front_e, rear_e, both_e = read_rrd(front), read_rrd(rear), read_rrd(both)

    def wheels(entities: dict[str, Entity]) -> set[str]:
        return {p.split("/")[1] for p in entities if not p.startswith(("/__", "/status"))}

    assert wheels(front_e) == {"front"} and wheels(rear_e) == {"rear"} and wheels(both_e) == {"front", "rear"}
    for wheel, entities in (("front", front_e), ("rear", rear_e)):
        for path in DOCUMENTED:
            if path.startswith("/front"):
                path = path.replace("/front", f"/{wheel}", 1)
                assert path in entities and path in both_e, path
        assert len(texts(entities[f"/{wheel}/events"])) == EVENTS_PER_WHEEL
        assert len(texts(both_e[f"/{wheel}/events"])) == EVENTS_PER_WHEEL
        t1, v1 = scalars(entities[f"/{wheel}/frequency/squeal/0"])
        t2, v2 = scalars(both_e[f"/{wheel}/frequency/squeal/0"])
        assert np.array_equal(t1, t2) and np.array_equal(v1, v2)
    assert {"front: events (UTC)", "rear: events (UTC)"} <= set(view_names(both))
    assert "rear: events" not in view_names(front)


# ---------------------------------------------------------------------------------------------
# connect: a real viewer-side gRPC server on loopback (rerun --serve-grpc --save)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_to_a_local_server(tmp_path: Path) -> None:
    port = _free_port()
    out = tmp_path / "received.rrd"
    server = subprocess.Popen([*rerun_command(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(out)], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.05)
        else:
            pytest.fail("rerun --serve-grpc did not start")
        sink = RerunSink(("connect", f"rerun+http://127.0.0.1:{port}/proxy"), strict=True)
        sink.open(run_info("connected", ("front",)))
        for k in range(50):
            x = np.sin(np.arange(BLOCK) * 0.3)
            sink.on_block(SampleBlock("front/caliper_accel", "m/s^2", ns(k * BLOCK / FS), FS, x, k))
        sink.on_event(Event("hub_mode", "front", ns(0.1), ns(0.9), data={"frequency_hz": 1700.0}))
        sink.close()
        assert sink.health()["errors"] == 0
        entities: dict[str, Entity] = {}
        while time.monotonic() < deadline + 10:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the server's file has no footer while it runs
                try:
                    entities = read_rrd(out)
                except Exception:
                    entities = {}
            if "/front/events" in entities and "/front/signals/caliper_accel" in entities:
                break
            time.sleep(0.2)
        assert "/front/events" in entities
        times, _ = scalars(entities["/front/signals/caliper_accel"])
        assert len(times) == 50 * BLOCK // 128
    finally:  # the server's own process group: also a child it may have started
        with contextlib.suppress(ProcessLookupError):
            os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is for Linux")
def test_spawn_without_a_display_fails_clearly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RerunSinkError, match="display"):
        spawn_local_viewer(_free_port())


# ---------------------------------------------------------------------------------------------
# command line helpers and text


def test_rerun_option_forms(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("recording")
    add_rerun_options(parser)
    assert make_rerun_sink(parser.parse_args(["drive.mcap"])) is None
    target = tmp_path / "out.rrd"
    args = parser.parse_args(["drive.mcap", "--rerun", "save", str(target)])
    sink = make_rerun_sink(args, strict=True)
    assert sink is not None and sink.target == RerunTarget("save", str(target))
    assert parse_rerun_option(["connect"]) == RerunTarget("connect", DEFAULT_CONNECT_URL)
    assert parse_rerun_option(["connect", "rerun+http://127.0.0.1:9000/proxy"]).arg == "rerun+http://127.0.0.1:9000/proxy"
    assert parse_rerun_option(["connect", "9000"]).arg == "rerun+http://127.0.0.1:9000/proxy"
    assert parse_rerun_option(["spawn"]) == RerunTarget("spawn", None)
    assert RerunTarget.of(("connect", None)).arg == DEFAULT_CONNECT_URL
    bad = [[], ["save"], ["save", "a.rrd", "b.rrd"], ["save", "drive.mcap"], ["save", str(tmp_path / "no" / "x.rrd")],
           ["connect", "http://example.com"], ["connect", "a", "b"], ["spawn", "drive.mcap"], ["serve"]]
    for values in bad:
        with pytest.raises(UsageError):
            parse_rerun_option(values)


def test_format_event_texts() -> None:
    event = Event("squeal", "front", ns(0), ns(1.3), data={
        "frequency_hz": 1712.4, "resonant": True, "distance_half_power_bandwidths": 0.41, "hub_frequency_hz": 1700.0,
        "twist_measured_rad": 3.1e-3, "damage": 2.3e-3, "risk_level": "high"})  # a stale key of older events
    text, level = format_event(event, 3)
    assert text.startswith("squeal #3 1712 Hz (closed after 1.30 s)")
    assert "RESONANCE (0.4 bandwidths from hub–rim 1700 Hz)" in text and "twist 3.1 mrad" in text
    assert "damage 2.3e-3" in text and level == "WARN"  # the event's own risk_level is not read any more
    assert "risk" not in text
    text, level = format_event(event, 3, risk=stored_risk("w", [0.0]))
    assert text.endswith("wheel risk LOW: cumulative damage 0 < 0.01, no damage rate; cumulative damage 0, "
                         "remaining life unknown (no damage rate: the squeal did no damage)") and level == "WARN"
    unknown = Event("squeal", "front", ns(0), ns(1.3), data={
        "frequency_hz": 1712.4, "damage": None, "damage_unknown_reason": "no wheel geometry",
        "wheel_damage_total": None, "wheel_damage_known_part": 2e-3})
    text, level = format_event(unknown, risk=stored_risk("w", [2e-3, None]))
    assert "damage unknown (no wheel geometry) (wheel total unknown, ≥ 2.0e-3 known)" in text
    assert "wheel risk HIGH: remaining life at most" in text and level == "ERROR"  # a bound, never lowered
    text, level = format_event(Event("squeal", "front", ns(0), None, data={"frequency_hz": float("nan")}))
    assert text == "squeal (open)" and level == "INFO"


def test_unknown_damage_and_risk_are_logged_as_unknown(tmp_path: Path) -> None:
    """A closed squeal of unknown damage: the event line, the risk line and the damage plot say unknown."""
    path = tmp_path / "unknown.rrd"
    risks: dict[str, Any] = {"front": None}
    sink = RerunSink(("save", path), strict=True)
    sink.open(run_info("unknown-run", ("front",), lambda: {"wheels": {"front": {"risk": risks["front"]}}}))
    sink.on_status({"status": "running"})  # no risk yet (not computed): nothing logged for it
    for k in range(10):
        sink.on_block(SampleBlock("front/caliper_accel", "m/s^2", ns(k * 0.1), 100.0, np.zeros(10), k))
    known = Event("squeal", "front", ns(0.1), ns(0.3), "front/caliper_accel", data={
        "frequency_hz": 1700.0, "damage": 1e-3, "wheel_damage_total": 1e-3, "wheel_damage_known_part": 1e-3})
    unknown = Event("squeal", "front", ns(0.5), ns(0.7), "front/caliper_accel", data={
        "frequency_hz": 1700.0, "damage": None, "damage_unknown_reason": "no wheel geometry",
        "wheel_damage_total": None, "wheel_damage_known_part": 1e-3})
    risks["front"] = stored_risk("front-wheel", [0.0])
    sink.on_event(known)
    risks["front"] = stored_risk("front-wheel", [0.0, None])
    sink.on_event(unknown)
    sink.on_status({"status": "finished"})  # the same risk: no second line
    sink.close()
    entities = read_rrd(path)
    risk = entities["/front/risk"]
    lines, levels = texts(risk), texts(risk, "TextLog:level")
    assert len(lines) == 2 and list(risk.times_ns) == [ns(0.3), ns(0.7)]
    assert lines[0].startswith("risk LOW: cumulative damage 0 < 0.01") and levels[0] == "INFO"
    assert lines[1].startswith("risk UNKNOWN: damage unknown for 1 of 2 squeal events (no wheel geometry)")
    assert "cumulative damage unknown" in lines[1] and levels[1] == "WARN"
    event_lines = texts(entities["/front/events"])
    assert "damage unknown (no wheel geometry) (wheel total unknown, ≥ 1.0e-3 known)" in event_lines[1]
    assert "wheel risk UNKNOWN" in event_lines[1] and "LOW" not in event_lines[1]
    cumulative = entities["/front/damage/cumulative"]
    t, total = scalars(cumulative)
    assert list(t) == [ns(0.3)] and total[0, 0] == pytest.approx(1e-3)
    assert cumulative.times_ns[-1] == ns(0.7) and not cumulative.columns["Scalars:scalars"][-1]  # a Clear
    assert sink.health()["errors"] == 0

    # no store behind the run: its risk is never computed, said at the end, never LOW
    path = tmp_path / "no-store.rrd"
    sink = RerunSink(("save", path), strict=True)
    sink.open(run_info("no-store", ("front",), lambda: {"wheels": {"front": {"risk": None}}}))
    sink.on_block(SampleBlock("front/caliper_accel", "m/s^2", ns(0), 100.0, np.zeros(10), 0))
    sink.on_status({"status": "finished"})
    sink.close()
    (line,) = texts(read_rrd(path)["/front/risk"])
    assert line == "risk UNKNOWN (no risk computed for this wheel: the run has no event store)"


def test_replay_logs_the_wheels_risk_from_the_store(tmp_path: Path, capsys) -> None:
    """A real replay (the pipeline's state, its risk from the store) into an .rrd: the demo BLF without its wheel
    description has no geometry, so its risk is UNKNOWN (WARN), never LOW; with it the risk is the store's."""
    from squealguard.recordings import example_file

    from squealguard.cli.main import main

    bare = tmp_path / "demo.blf"
    bare.write_bytes(example_file("demo.blf").read_bytes())
    rrd, store = tmp_path / "bare.rrd", str(tmp_path / "s.db")
    args = ["--start", "5", "--end", "25", "--no-zenoh", "--store", store]
    assert main(["replay", str(bare), *args, "--rerun", "save", str(rrd)]) == 1  # damage unknown: exit 1
    capsys.readouterr()
    risk = read_rrd(rrd)["/front/risk"]
    lines, levels = texts(risk), texts(risk, "TextLog:level")
    assert lines and all(t.startswith("risk UNKNOWN") for t in lines) and set(levels) == {"WARN"}, lines
    assert "no wheel geometry" in lines[-1]
    assert not any("LOW" in t for t in texts(read_rrd(rrd)["/front/events"]))

    rrd = tmp_path / "demo.rrd"
    # the window holds the demo's first squeal (7.2-21.2 s): a stored damage, so a computed risk
    assert main(["replay", str(example_file("demo.mcap")), "--start", "5", "--end", "25", "--no-zenoh", "--store",
                 str(tmp_path / "d.db"), "--json", "--rerun", "save", str(rrd)]) == 0
    summary = json.loads(capsys.readouterr().out)
    (wheel,) = summary["wheels"].values()
    assert summary["summary"]["squeal_events"] >= 1 and wheel["damage_this_run"] > 0
    risk = read_rrd(rrd)["/front/risk"]
    lines, levels = texts(risk), texts(risk, "TextLog:level")
    assert lines[-1].startswith(f"risk {wheel['risk']['rule']};")  # the final line is the summary's risk
    expected = {"low": "INFO", "elevated": "WARN", "high": "ERROR", "critical": "ERROR"}[wheel["risk_level"]]
    assert levels[-1] == expected
