"""Event store: durable, idempotent, never silently recreated."""

from __future__ import annotations

import json
import re
import sqlite3
import subprocess
import sys

import pytest
from squealguard.detectors.events import Event

from squealguard.service.store import EventStore, StoreError, fingerprint

NS = 1_000_000_000


def squeal(start_s: float, damage: float, index: int = 0) -> Event:
    return Event("squeal", "front", int(start_s * NS), int((start_s + 1) * NS), "front/caliper_accel",
                 {"index": index, "frequency_hz": 1700.0, "resonant": True, "damage": damage})


def test_replaying_a_recording_twice_does_not_count_damage_twice(tmp_path):
    path = tmp_path / "store.db"
    with EventStore(path) as store:
        for _ in range(2):
            store.begin_recording("rec1", "demo.mcap", "bike-1")
            store.write_event("rec1", squeal(1.0, 1e-3).closed(int(2 * NS)), "wheel-A")
            store.write_event("rec1", squeal(5.0, 2e-3, 1), "wheel-A")
            store.finish_recording("rec1", partial=False)
        assert store.wheel_damage("wheel-A") == pytest.approx(3e-3)
        assert len(store.events(wheel_id="wheel-A")) == 2
        store.begin_recording("rec2", "other.mcap", "bike-1")
        store.write_event("rec2", squeal(9.0, 5e-4), "wheel-A")
        store.finish_recording("rec2", partial=True, detail="truncated at byte 123")
        assert store.wheel_damage("wheel-A") == pytest.approx(3.5e-3)
        statuses = {r.recording_id: r.status for r in store.recordings()}
        assert statuses == {"rec1": "complete", "rec2": "partial"}


def test_open_events_carry_no_damage_until_closed(tmp_path):
    with EventStore(tmp_path / "s.db") as store:
        store.begin_recording("r", "x", "v")
        open_event = Event("squeal", "front", NS, None, "c", {"index": 0, "damage": 0.5})
        store.write_event("r", open_event, "w")
        assert store.wheel_damage("w") == 0.0
        store.write_event("r", open_event.closed(2 * NS), "w")
        assert store.wheel_damage("w") == pytest.approx(0.5)
        assert len(store.events()) == 1


def test_a_killed_run_is_reported_as_interrupted_with_its_events_kept(tmp_path):
    path = tmp_path / "s.db"
    code = (
        "import os, signal, sys\n"
        "from detectors.events import Event\n"
        "from squealguard.service.store import EventStore\n"
        f"store = EventStore({str(path)!r})\n"
        "store.begin_recording('r', 'demo.mcap', 'v')\n"
        "store.write_event('r', Event('squeal', 'front', 10**9, 2 * 10**9, 'c', {'index': 0, 'damage': 0.1}), 'w')\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert result.returncode == -9
    with EventStore(path) as store:
        assert [r.recording_id for r in store.interrupted] == ["r"]
        assert store.recording("r").status == "interrupted"
        assert store.wheel_damage("w") == pytest.approx(0.1)
        assert store.events()[0]["recording_status"] == "interrupted"


def test_corrupt_or_foreign_files_are_refused_and_left_untouched(tmp_path):
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"this is not sqlite at all" * 100)
    before = garbage.read_bytes()
    with pytest.raises(StoreError, match=r"garbage\.db: not a usable event store"):
        EventStore(garbage)
    assert garbage.read_bytes() == before
    foreign = tmp_path / "foreign.db"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE t (x)")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="not a squealguard event store"):
        EventStore(foreign)
    with pytest.raises(StoreError, match="no event store here"):
        EventStore(tmp_path / "missing.db", create=False)


def test_a_locked_store_gives_a_clear_error(tmp_path):
    path = tmp_path / "s.db"
    EventStore(path).close()
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        with pytest.raises(StoreError, match=r"s\.db: the event store is locked by another process"):
            EventStore(path, timeout_s=0.2).begin_recording("r", "x", "v")
    finally:
        holder.execute("ROLLBACK")
        holder.close()


def test_fingerprint_follows_content(tmp_path):
    a = tmp_path / "a.bin"
    a.write_bytes(b"x" * 5000)
    b = tmp_path / "b.bin"
    b.write_bytes(b"x" * 5000)
    assert fingerprint(a) == fingerprint(b)
    b.write_bytes(b"x" * 4999 + b"y")
    assert fingerprint(a) != fingerprint(b)


def test_a_store_of_an_earlier_version_gets_the_sink_errors_column(tmp_path):
    """Stores written before ``recordings.sink_errors`` existed open, keep their rows and can note sink failures."""
    from squealguard.sinks.guard import SinkFailure

    path = tmp_path / "old.db"
    with EventStore(path) as store:
        store.begin_recording("rec1", "demo.mcap", "bike-1")
        store.write_event("rec1", squeal(1.0, 1e-3), "wheel-A")
        store.finish_recording("rec1", partial=False)
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("ALTER TABLE recordings DROP COLUMN sink_errors")  # what an earlier version created
    db.close()
    with EventStore(path) as store:
        (row,) = store.recordings()
        assert row.status == row.status_text == "complete" and row.sink_errors == () and row.events == 1
        store.begin_recording("rec1", "demo.mcap", "bike-1")
        store.write_event("rec1", squeal(1.0, 1e-3), "wheel-A")
        failure = SinkFailure("zenoh", "on_event", "RuntimeError: boom", count=2)
        store.finish_recording("rec1", partial=False, sink_errors=[failure])
    with EventStore(path, create=False) as store:
        (row,) = store.recordings()
        assert row.status == "complete" and row.status_text == "complete, sink zenoh failed"
        assert row.detail == "sink zenoh failed in on_event: RuntimeError: boom (2 times); not called after that"
        assert row.sink_errors == (failure.to_dict(),)


def test_risk_events_give_the_risk_of_the_whole_payloads(tmp_path):
    """``EventStore.risk_events`` (SQLite extracts what the risk needs) gives exactly the risk of parsing every
    stored payload: known and unknown damages, S–N alternatives (some events without), open events, twin notes
    as the only reason, a duplicate recording, other wheels and kinds."""
    from squealguard.service.risk import risk_from_life, wheel_risk

    curves = {"nominal": 1e-3, "basquin_m3": 3.3e-4, "basquin_m7": 2.1e-2, "en1993_cat50": 0.123456789012345}
    with EventStore(tmp_path / "s.db") as store:
        store.begin_recording("rec1", "a.mcap", "bike-1")
        store.write_event("rec1", squeal(1.0, 1.0e-3).with_data(damage_by_sn_curve=curves,
                                                                frequency_track=[[1.0, 1700.0]] * 50), "wheel-A")
        store.write_event("rec1", squeal(3.0, 0.1 + 0.2, 1).with_data(damage_by_sn_curve=curves), "wheel-A")
        store.write_event("rec1", squeal(5.0, None, 2).with_data(damage_unknown_reason="no wheel geometry"), "wheel-A")
        store.write_event("rec1", squeal(7.0, None, 3).with_data(twin_notes=["no stress or damage: x", "other"]),
                          "wheel-A")
        store.write_event("rec1", Event("squeal", "front", 9 * NS, None, "front/caliper_accel", {"index": 4}),
                          "wheel-A")  # open: listed, not counted
        store.write_event("rec1", squeal(2.0, 5e-3), "wheel-B")
        store.write_event("rec1", Event("hub_mode", "front", NS, 2 * NS, "front/hub_accel", {"damage": 9.0}),
                          "wheel-A")
        store.write_recording_stats("rec1", {"front": ("wheel-A", 4)}, 60.0, NS, distance_km={"front": 0.7})
        store.finish_recording("rec1", partial=False)
        store.begin_recording("rec2", "a.blf", "bike-1")  # the same drive, another file: a duplicate
        store.write_event("rec2", squeal(1.0, 1.0e-3).scoped("rec2", "bike-1", "wheel-A"), "wheel-A")
        store.write_recording_stats("rec2", {"front": ("wheel-A", 4)}, 60.0, NS, distance_km={"front": 0.7})
        store.finish_recording("rec2", partial=False)
        store._db.execute("UPDATE recordings SET duplicate_of = 'rec1' WHERE recording_id = 'rec2'")
        for wheel_id in ("wheel-A", "wheel-B", "wheel-C"):
            full = risk_from_life(wheel_id, store.events(wheel_id=wheel_id, kind="squeal"), store.recording_stats())
            assert wheel_risk(store, wheel_id) == full, wheel_id
            assert wheel_risk(store, wheel_id).to_json() == full.to_json()
        risk = wheel_risk(store, "wheel-A")
        assert risk.squeal_events == 4 and risk.open_squeal_events == 1 and risk.damage_unknown_events == 2
        assert dict(risk.damage_unknown_reasons) == {"no wheel geometry": 1, "no stress or damage: x": 1}
        assert risk.cumulative_damage is None and risk.damage_known == 1.0e-3 + (0.1 + 0.2)
        assert [e["event_id"] for e in store.risk_events("wheel-A")] == [
            e["event_id"] for e in store.events(wheel_id="wheel-A", kind="squeal")]
        assert [r["wheel_id"] for r in store.recording_stats(wheel_id="wheel-A")] == ["wheel-A"]


# -- schema version 3: tracks in their own table, life summaries, the upgrade of a version 2 store --------------
#: The tables and indices of a version 2 store, as the squealguard of issue 17 created them.
V2_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE recordings (recording_id TEXT PRIMARY KEY, path TEXT NOT NULL, size_bytes INTEGER, vehicle TEXT,
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'partial', 'interrupted')), detail TEXT, pid INTEGER,
    host TEXT, started_utc TEXT NOT NULL, finished_utc TEXT, sink_errors TEXT, content_id TEXT, start_ns INTEGER,
    end_ns INTEGER, duplicate_of TEXT, sketch TEXT);
CREATE TABLE events (event_id TEXT PRIMARY KEY, recording_id TEXT NOT NULL REFERENCES recordings(recording_id),
    kind TEXT NOT NULL, wheel TEXT NOT NULL, wheel_id TEXT, start_ns INTEGER NOT NULL, end_ns INTEGER,
    resonant INTEGER, damage REAL, payload TEXT NOT NULL);
CREATE INDEX events_by_wheel ON events (wheel_id, start_ns);
CREATE INDEX events_by_recording ON events (recording_id, start_ns);
CREATE TABLE recording_stats (recording_id TEXT NOT NULL REFERENCES recordings(recording_id), wheel TEXT NOT NULL,
    wheel_id TEXT, brake_applications INTEGER NOT NULL, data_seconds REAL, start_ns INTEGER, distance_km REAL,
    PRIMARY KEY (recording_id, wheel));
CREATE INDEX events_risk ON events (wheel_id, kind, start_ns, event_id, recording_id, end_ns, damage,
    CASE WHEN json_valid(payload) THEN json_extract(payload, '$.data.damage_by_sn_curve') END);
INSERT INTO meta VALUES ('schema_version', '2'), ('application', 'squealguard');
"""


def _v2_store(path, events: int = 12) -> list[dict]:
    """A version 2 store written the way that version wrote it (the whole event, tracks included, in the payload):
    two recordings of wheel-A (the second a duplicate), one of wheel-B, a damaged payload; the events' records."""
    curves = {"nominal": 1e-3, "basquin_m3": 3.3e-4}
    db = sqlite3.connect(path)
    db.executescript(V2_SCHEMA)
    records = []
    for r, (rid, wheel_id, duplicate_of) in enumerate((("rec1", "wheel-A", None), ("rec2", "wheel-A", "rec1"),
                                                       ("rec3", "wheel-B", None))):
        db.execute("INSERT INTO recordings (recording_id, path, vehicle, status, started_utc, duplicate_of) VALUES "
                   "(?, ?, 'bike-1', 'complete', ?, ?)", (rid, f"{rid}.mcap", f"2026-01-0{r + 1}", duplicate_of))
        db.execute("INSERT INTO recording_stats VALUES (?, 'front', ?, 3, 60.0, ?, 0.5)", (rid, wheel_id, r * NS))
        for i in range(events):
            start = (100 * r + 5 * i) * NS
            track = [[start / NS + k * 0.1, 1700.0 + k / 3] for k in range(30)]
            data = {"index": i, "frequency_hz": 1700.0 + i, "damage": None if i == 5 else 1e-4 * (i + 1),
                    "frequency_track": track, "twist_track": [[t, 1e-3] for t, _ in track],
                    "damage_by_sn_curve": None if i == 5 else curves}
            if i == 5:
                data["damage_unknown_reason"] = "no wheel geometry"
            event = Event("squeal" if i % 4 else "hub_mode", "front", start, start + NS, "front/caliper_accel",
                          data).scoped(rid, "bike-1", wheel_id)
            record = event.to_dict()
            payload = json.dumps(record, allow_nan=False)
            if rid == "rec3" and i == 2:
                payload = payload[:40]  # a damaged payload: shown from its columns
            db.execute("INSERT INTO events VALUES (?, ?, ?, 'front', ?, ?, ?, NULL, ?, ?)",
                       (event.event_id, rid, event.kind, wheel_id, event.start_ns, event.end_ns,
                        data["damage"], payload))
            records.append(record | {"recording_id": rid, "wheel_id": wheel_id, "recording_status": "complete"})
    db.commit()
    db.close()
    return records


def test_a_version_2_store_is_upgraded_in_place(tmp_path, caplog):
    """Tracks move to ``event_tracks``, summaries are built, the version becomes 3; every reader gives what the
    version 2 rows held (the whole events, the risk from parsing them)."""
    from squealguard.service.risk import risk_from_life, wheel_risk

    path = tmp_path / "v2.db"
    records = _v2_store(path)
    with EventStore(path, create=False) as store:
        assert "upgraded to schema version 3" in caplog.text
        counted = [r for r in records if r["recording_id"] != "rec2"]
        events = store.events()
        intact = [e for e in events if not e.get("payload_damaged")]
        assert len(events) == len(counted) and len(intact) == len(counted) - 1
        assert intact == [r for r in counted if not (r["recording_id"] == "rec3" and r["data"]["index"] == 2)]
        assert all("frequency_track" not in e["data"] for e in store.events(tracks=False))
        for wheel_id in ("wheel-A", "wheel-B"):
            assert wheel_risk(store, wheel_id) == risk_from_life(wheel_id, store.events(wheel_id=wheel_id),
                                                                 store.recording_stats())
        assert [(w, n) for w, _, n in store.wheels()] == [("wheel-A", 9), ("wheel-B", 9)]
        assert store.wheel_damage("wheel-A") == pytest.approx(1e-4 * (sum(range(1, 13)) - 6))  # every kind, as before
        assert {r.recording_id: r.events for r in store.recordings()} == {"rec1": 12, "rec2": 12, "rec3": 12}
    db = sqlite3.connect(path)
    assert db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == ("3",)
    assert db.execute("SELECT COUNT(*) FROM event_tracks").fetchone() == (35,)  # all but the damaged one
    assert db.execute("SELECT COUNT(*) FROM events WHERE payload LIKE '%[[%'").fetchone() == (0,)
    indices = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert {"events_by_wheel_time", "events_by_time", "events_by_recording_wheel", "life_by_recording"} <= indices
    assert not {"events_risk", "events_by_wheel", "events_by_recording"} & indices
    db.close()


@pytest.mark.parametrize("sql_json", [True, False])
def test_an_interrupted_upgrade_is_taken_up_again(tmp_path, monkeypatch, sql_json):
    """Killed after the tracks moved (small transactions), before the summaries: the next open finishes the
    upgrade, and what the store reads is the same either way; by SQLite's JSON functions or in Python."""
    from squealguard.service import store as store_module

    path = tmp_path / "v2.db"
    records = _v2_store(path, events=8)
    monkeypatch.setattr(store_module, "_MIGRATION_CHUNK", 5)
    if not sql_json:
        monkeypatch.setattr(EventStore, "_json_functions", lambda self: False)
    real = EventStore._rebuild_summaries

    def crash(self, *args):
        raise RuntimeError("power cut")

    monkeypatch.setattr(EventStore, "_rebuild_summaries", crash)
    with pytest.raises(RuntimeError, match="power cut"):
        EventStore(path)
    db = sqlite3.connect(path)
    assert db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() == ("2",)
    assert db.execute("SELECT COUNT(*) FROM event_tracks").fetchone()[0] > 0
    db.close()
    monkeypatch.setattr(EventStore, "_rebuild_summaries", real)
    with EventStore(path) as store:
        events = [e for e in store.events(include_duplicates=True) if not e.get("payload_damaged")]
        intact = [r for r in records if not (r["recording_id"] == "rec3" and r["data"]["index"] == 2)]
        assert [e | {"duplicate_of": None} for e in events] == [r | {"duplicate_of": None} for r in intact]
        assert store.wheel_unknown_damage_events("wheel-A") == 1


@pytest.mark.parametrize(("version", "expected"), [("4", "schema version 4 is newer than this squealguard (3)"),
                                                   ("0", "schema version 0 is not one squealguard ever wrote")])
def test_a_store_of_an_unknown_schema_is_refused_untouched(tmp_path, version, expected):
    path = tmp_path / "s.db"
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (version,))
    db.commit()
    db.close()
    before = path.read_bytes()
    for create in (True, False):
        with pytest.raises(StoreError, match=re.escape(expected)):
            EventStore(path, create=create)
    assert path.read_bytes() == before


def test_summaries_follow_every_write(tmp_path):
    """An event written again under another wheel, a rerun, a renamed run: the summaries (and so the risk and the
    damage) stay those of the events."""
    from squealguard.service.risk import risk_from_life, wheel_risk

    def agree(store: EventStore) -> None:
        for wheel_id in ("wheel-A", "wheel-B"):
            events = store.events(wheel_id=wheel_id)
            assert wheel_risk(store, wheel_id) == risk_from_life(wheel_id, events, store.recording_stats())
            assert store.wheel_damage(wheel_id) == pytest.approx(sum(e["data"]["damage"] or 0 for e in events))

    with EventStore(tmp_path / "s.db") as store:
        store.begin_recording("rec1", "a.mcap", "bike-1")
        store.write_events("rec1", [(squeal(1.0 + i, 1e-3 * (i + 1), i), "wheel-A") for i in range(4)])
        agree(store)
        store.write_event("rec1", squeal(1.0, 5e-3, 0), "wheel-B")  # the same event id, now on wheel B
        agree(store)
        assert [(w, n) for w, _, n in store.wheels()] == [("wheel-A", 3), ("wheel-B", 1)]
        assert store.recording("rec1").events == 4
        assert store.adopt_recording_id("rec1", "rec1b")
        agree(store)
        assert store.wheel_life("wheel-A").recordings == {"rec1b"}
        store.begin_recording("rec1b", "a.mcap", "bike-1")  # a rerun starts from nothing
        assert store.wheels() == [] and store.recording("rec1b").events == 0


def test_events_last_gives_the_latest_oldest_first(tmp_path, capsys):
    from squealguard.cli.main import main

    path = tmp_path / "s.db"
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_events("r", [(squeal(10.0 + i, 1e-4, i), "front") for i in range(7)])
        store.finish_recording("r", partial=False)
        assert [e["data"]["index"] for e in store.events(last=3)] == [4, 5, 6]
        assert [e["data"]["index"] for e in store.events(wheel_id="front", last=30)] == list(range(7))
    assert main(["events", "--wheel", "front", "--limit", "2", "--store", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 4 and "earlier ones left out: --limit 0 shows all" in out[-1]
    assert main(["events", "--limit", "0", "--store", str(path)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 8
    assert main(["events", "--json", "--store", str(path)]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 7  # --json: all, unless --limit says otherwise


def test_summaries_of_another_summary_version_are_rewritten_once_when_opened(tmp_path, caplog):
    from squealguard.service.life_summary import LIFE_SUMMARY_VERSION
    from squealguard.service.risk import wheel_risk

    path = tmp_path / "s.db"
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_events("r", [(squeal(1.0 + i, 1e-3, i), "wheel-A") for i in range(3)])
        before = wheel_risk(store, "wheel-A")
    db = sqlite3.connect(path)
    db.execute("UPDATE life_summaries SET life = json_set(life, '$.v', 0)")  # as an older squealguard wrote them
    db.execute("DELETE FROM meta WHERE key = 'life_summary_version'")
    db.commit()
    db.close()
    caplog.set_level("INFO")
    with EventStore(path, create=False) as store:
        assert "life summaries rewritten" in caplog.text
        assert wheel_risk(store, "wheel-A") == before
    db = sqlite3.connect(path)
    assert db.execute("SELECT DISTINCT json_extract(life, '$.v') FROM life_summaries").fetchall() == [
        (LIFE_SUMMARY_VERSION,)]
    db.close()


def test_merged_life_summaries_sum_exactly_in_any_order() -> None:
    """A wheel's life merged from many recordings' summaries (concatenated partials) gives bit for bit the
    correctly rounded sum over every event, in any merge order; counting an event after merging stays exact."""
    import math
    import random

    from squealguard.service.life_summary import LifeSummary

    rng = random.Random(7)
    recordings = []
    every: list[float] = []
    for r in range(300):
        summary = LifeSummary()
        for k in range(5):
            damage = rng.choice([1e-3, 1e-19, 3.3e-11, 1.0]) * rng.random()
            every.append(damage)
            summary.add_event({"end_ns": 2, "start_ns": 1, "recording_id": f"r{r}", "event_id": f"{r}-{k}",
                               "data": {"damage": damage, "damage_by_sn_curve": {"nominal": damage}}})
        recordings.append(summary)
    totals = set()
    for _ in range(3):
        rng.shuffle(recordings)
        life = LifeSummary()
        for summary in recordings:
            life.merge(summary)
        totals.add((life.damage_known, math.fsum(life.curve_partials["nominal"]), life.known_events))
    assert totals == {(math.fsum(every), math.fsum(every), len(every))}
    life.add_event({"end_ns": 2, "start_ns": 1, "recording_id": "x", "event_id": "x", "data": {"damage": 1e-17}})
    assert life.damage_known == math.fsum([*every, 1e-17])
    stored = life.to_json()["damage"]  # non-overlapping again: few partials, the same sum
    assert len(stored) < 50 and math.fsum(stored) == life.damage_known
