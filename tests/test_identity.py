"""Identity (docs/identity.md): recording and event ids, duplicate drives, wheel ids, where the store lives.

Short simulated drives (4 s, one resonant squeal) from the demo scenario, simulated in-process once per module.
"""

from __future__ import annotations

import datetime as dt
import json
import re
import sqlite3
import tomllib
from pathlib import Path

import pytest
from squealguard.detectors.events import Event

from squealguard.cli.main import main
from squealguard.service.batch import run_batch
from squealguard.service.identity import SampleSketch, compare_sketches, recording_id
from squealguard.service.store import EventStore, fingerprint
from squealguard.sim.run import simulate
from squealguard.sim.scenario import DEFAULT_START_TIME, load_scenario
from tests.support.paths import ROOT

DEMO = ROOT / "squealguard" / "sim" / "scenarios" / "demo.toml"
START = dt.datetime(2026, 6, 1, 8, 0, 0, tzinfo=dt.UTC)
SHORT_APPLICATION = """
[[application]]
label = "cold drag 40 km/h: resonant squeal"
start_s = 0.5
duration_s = 2.5
pressure_bar = 20.0
speed_kmh = 40.0
temperature_c = [21.0, 22.0]
"""


def short_scenario(folder: Path, vehicle: str = "sim-bicycle-01") -> Path:
    """The demo scenario cut to 4 s with one resonant squeal, its wheel id left to the default."""
    text = DEMO.read_text().split("[disturbances]")[0]
    text = re.sub(r"(?m)^duration_s = .*$", "duration_s = 4.0", text)
    text = re.sub(r"(?m)^wheel_id = .*\n", "", text)
    text = re.sub(r"(?m)^vehicle_id = .*$", f'vehicle_id = "{vehicle}"', text)
    path = folder / f"short-{vehicle}.toml"
    path.write_text(text + SHORT_APPLICATION)
    return path


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Three seeds with one start time (seed 1 also as BLF, in its own folder) and another vehicle's drive."""
    root = tmp_path_factory.mktemp("identity")
    (root / "seeds").mkdir()
    (root / "blf").mkdir()
    scenario = load_scenario(str(short_scenario(root)))
    out = {}
    for seed in (1, 2, 3):
        outputs = [root / "seeds" / f"seed{seed}.mcap"] + ([root / "blf" / "seed1.blf"] if seed == 1 else [])
        simulate(scenario.with_overrides(seed=seed, start_time=START), outputs)
        out[f"seed{seed}"] = outputs[0]
    out["blf"] = root / "blf" / "seed1.blf"
    other = load_scenario(str(short_scenario(root, "sim-bicycle-02")))
    out["other"] = root / "other.mcap"
    simulate(other.with_overrides(seed=1, start_time=START), [out["other"]])
    return out


def replay(path: Path, store: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[dict, str]:
    """``squealguard replay PATH --json`` in-process: (summary, stderr)."""
    assert main(["replay", str(path), "--no-zenoh", "--json", "--store", str(store), *extra]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


def squeal(events: list[dict]) -> list[dict]:
    return [e for e in events if e["kind"] == "squeal"]


# -- different drives never collide ----------------------------------------------------------------
def test_three_drives_with_one_start_time_keep_every_event_in_two_replays(drives, tmp_path, capsys) -> None:
    store = tmp_path / "events.db"
    summaries = [replay(drives[f"seed{seed}"], store, capsys)[0] for seed in (1, 2, 3)]
    assert len({s["recording_start_ns"] for s in summaries}) == 1, "the three drives claim the same time"
    assert all(s["same_drive"] is None for s in summaries), "same time, other samples: three drives"
    assert all(squeal(s["events"]) for s in summaries)
    # replayed twice: the second pass replaces each recording's events, it neither loses nor adds any
    again = [replay(drives[f"seed{seed}"], store, capsys)[0] for seed in (1, 2, 3)]
    assert [[e["event_id"] for e in s["events"]] for s in again] == [[e["event_id"] for e in s["events"]]
                                                                     for s in summaries]
    expected = {e["event_id"] for s in summaries for e in s["events"]}
    assert len(expected) == sum(len(s["events"]) for s in summaries)
    with EventStore(store, create=False) as opened:
        stored = opened.events()
        assert {e["event_id"] for e in stored} == expected
        assert len({r.recording_id for r in opened.recordings()}) == 3
        assert not any(r.is_duplicate for r in opened.recordings())
        (wheel,) = opened.wheels()
        assert wheel[2] == sum(len(squeal(s["events"])) for s in summaries)
        assert wheel[1] == pytest.approx(sum(e["data"]["damage"] for s in summaries for e in squeal(s["events"])),
                                         rel=1e-12)


def test_a_batch_of_three_drives_with_one_start_time_stores_every_event(drives, tmp_path) -> None:
    with EventStore(tmp_path / "batch.db") as store:
        result = run_batch([drives[f"seed{seed}"] for seed in (1, 2, 3)], store)
        assert [o.outcome for o in result.outcomes] == ["complete"] * 3
        assert all(not o.warnings and o.same_drive is None for o in result.outcomes)
        counts = [len(squeal(o.events)) for o in result.outcomes]
        assert all(counts)
        stored = store.events(kind="squeal")
        assert len(stored) == sum(counts)
        assert {e["recording_id"] for e in stored} == {o.recording_id for o in result.outcomes}


def test_event_ids_include_recording_vehicle_and_wheel_id() -> None:
    event = Event("squeal", "front", 10**9, 2 * 10**9, "front/caliper_accel", {"index": 0})
    ids = {event.scoped("r1", "bike-a", "bike-a/front").event_id, event.scoped("r2", "bike-a", "bike-a/front").event_id,
           event.scoped("r1", "bike-b", "bike-a/front").event_id, event.scoped("r1", "bike-a", "W-17").event_id}
    assert len(ids) == 4 and event.event_id not in ids
    assert event.scoped("r1", "bike-a", "W-17").event_id == event.scoped("r1", "bike-a", "W-17").event_id


def test_recording_ids_hash_content_and_vehicle(drives) -> None:
    content = fingerprint(drives["seed1"])
    assert recording_id(content, "bike-a") != recording_id(content, "bike-b")
    assert recording_id(content, "bike-a") == recording_id(fingerprint(drives["seed1"]), "bike-a")


# -- the same drive in two files ---------------------------------------------------------------------
def test_the_demo_as_mcap_and_as_blf_is_counted_once_with_a_note(drives, tmp_path, capsys, caplog) -> None:
    single, _ = replay(drives["seed1"], tmp_path / "single.db", capsys)
    with EventStore(tmp_path / "single.db", create=False) as opened:
        single_damage = opened.wheel_damage("sim-bicycle-01/front")
    assert single_damage > 0

    store = tmp_path / "both.db"
    first, _ = replay(drives["seed1"], store, capsys)
    assert main(["replay", str(drives["blf"]), "--no-zenoh", "--store", str(store)]) == 0
    out = capsys.readouterr().out
    for text in (out, caplog.text):  # the summary and the warning (stderr) name both files
        assert "same drive" in text.lower() and str(drives["blf"]) in text and str(drives["seed1"]) in text
    with EventStore(store, create=False) as opened:
        rows = {Path(r.path).suffix: r for r in opened.recordings()}
        assert rows[".blf"].duplicate_of == rows[".mcap"].recording_id and rows[".mcap"].duplicate_of is None
        assert opened.wheel_damage("sim-bicycle-01/front") == pytest.approx(single_damage, rel=1e-12)
        assert opened.wheels() == [("sim-bicycle-01/front", pytest.approx(single_damage, rel=1e-12),
                                    len(squeal(single["events"])))]
        assert [e["event_id"] for e in opened.events()] == [e["event_id"] for e in first["events"]]
        everything = opened.events(include_duplicates=True)
        assert len(everything) == 2 * len(first["events"])  # kept, marked
        assert {e["duplicate_of"] for e in everything} == {None, rows[".mcap"].recording_id}
        assert {s["recording_id"] for s in opened.recording_stats()} == {rows[".mcap"].recording_id}
        assert len(opened.recording_stats(include_duplicates=True)) == 2

    # batch, BLF first (path order): the MCAP is the duplicate, the warning names both, damage once
    with EventStore(tmp_path / "batch.db") as batch_store:
        result = run_batch([drives["blf"], drives["seed1"]], batch_store)
        assert [o.outcome for o in result.outcomes] == ["complete", "complete"]
        assert result.outcomes[0].same_drive is None
        (note,) = result.outcomes[1].warnings
        assert str(drives["blf"]) in note and str(drives["seed1"]) in note
        assert result.as_dict()["recordings"][1]["same_drive"]["duplicate"]["path"] == str(drives["seed1"])
        # the BLF's own damage (counted here): its 42 ns coarser clock and its CAN-scaled brake pressure (the
        # static braking twist in the Goodman mean follows the event's mean pressure) move the 4th digit, not
        # the count (twice would be 100 % off)
        assert batch_store.wheel_damage("sim-bicycle-01/front") == pytest.approx(single_damage, rel=2e-3)


def test_sketches_tell_drives_apart(drives) -> None:
    from squealguard.service.assembly import open_recording

    def sketch(path: Path) -> dict:
        source, _, _ = open_recording(path)
        for _ in source:
            pass
        return source.sketch.to_dict()

    mcap, blf, other_seed = sketch(drives["seed1"]), sketch(drives["blf"]), sketch(drives["seed2"])
    compared, agree = compare_sketches(mcap, blf)
    assert compared >= 100 and agree == compared
    compared, agree = compare_sketches(mcap, other_seed)
    assert compared >= 100 and agree < 0.5 * compared


def test_a_long_sketch_stays_small_and_comparable() -> None:
    import numpy as np
    from squealguard.ingest.blocks import SampleBlock

    fine, coarse = SampleSketch(), SampleSketch()
    for k in range(600):  # 600 s at 100 Hz
        values = np.sin(np.arange(k * 100, (k + 1) * 100) * 0.01)
        block = SampleBlock("front/hub_accel", "m/s^2", START.timestamp() * 10**9 + k * 10**9, 100.0, values)
        coarse.add(block)
        if k < 100:
            fine.add(block)
    assert all(len(p) <= coarse.max_points for p in coarse.points.values())
    assert coarse.step_ns > fine.step_ns
    compared, agree = compare_sketches(fine.to_dict(), coarse.to_dict())
    assert compared >= 8 and agree == compared


# -- wheel ids -----------------------------------------------------------------------------------------
def test_two_vehicles_front_wheels_have_two_lives(drives, tmp_path, capsys) -> None:
    store = tmp_path / "fleet.db"
    mine, _ = replay(drives["seed1"], store, capsys)
    theirs, _ = replay(drives["other"], store, capsys)
    assert mine["wheels"]["front"]["wheel_id"] == "sim-bicycle-01/front"
    assert theirs["wheels"]["front"]["wheel_id"] == "sim-bicycle-02/front"
    assert theirs["same_drive"] is None  # the same samples and time, but another vehicle
    with EventStore(store, create=False) as opened:
        lives = {w: d for w, d, _ in opened.wheels()}
        assert set(lives) == {"sim-bicycle-01/front", "sim-bicycle-02/front"}
        for summary in (mine, theirs):
            damage = sum(e["data"]["damage"] for e in squeal(summary["events"]))
            assert damage > 0 and lives[summary["wheels"]["front"]["wheel_id"]] == pytest.approx(damage, rel=1e-12)


# -- where the store lives -----------------------------------------------------------------------------
def test_the_default_store_is_in_the_user_data_directory(drives, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    monkeypatch.delenv("SQUEALGUARD_STORE", raising=False)
    monkeypatch.chdir(tmp_path)
    assert main(["replay", str(drives["seed2"]), "--no-zenoh", "--json"]) == 0
    captured = capsys.readouterr()
    expected = tmp_path / "data" / "squealguard" / "events.db"
    assert json.loads(captured.out)["store"] == str(expected) and expected.is_file()
    assert f"store: {expected} (default)" in captured.err
    assert not (tmp_path / "squealguard.db").exists()

    monkeypatch.setenv("SQUEALGUARD_STORE", str(expected))
    assert main(["events", "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out) and f"store: {expected} ($SQUEALGUARD_STORE)" in captured.err


def test_an_old_store_is_migrated_in_place(drives, tmp_path) -> None:
    path = tmp_path / "v1.db"
    content = fingerprint(drives["seed1"])
    db = sqlite3.connect(path)
    db.executescript("""
        CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE recordings (recording_id TEXT PRIMARY KEY, path TEXT NOT NULL, size_bytes INTEGER, vehicle TEXT,
            status TEXT NOT NULL, detail TEXT, pid INTEGER, host TEXT, started_utc TEXT NOT NULL, finished_utc TEXT);
        CREATE TABLE events (event_id TEXT PRIMARY KEY, recording_id TEXT NOT NULL, kind TEXT NOT NULL,
            wheel TEXT NOT NULL, wheel_id TEXT, start_ns INTEGER NOT NULL, end_ns INTEGER, resonant INTEGER,
            damage REAL, payload TEXT NOT NULL);
        INSERT INTO meta VALUES ('schema_version', '1'), ('application', 'squealguard');""")
    db.execute("INSERT INTO recordings VALUES (?, ?, 1, 'sim-bicycle-01', 'complete', NULL, 1, 'h', 'x', 'y')",
               (content, str(drives["seed1"])))
    db.execute("INSERT INTO events VALUES ('e1', ?, 'squeal', 'front', 'front', 1, 2, 1, 0.5, ?)",
               (content, json.dumps({"event_id": "e1", "kind": "squeal", "data": {}})))
    db.commit()
    db.close()
    with EventStore(path, create=False) as store:
        (row,) = store.recordings()
        assert row.recording_id == recording_id(content, "sim-bicycle-01") and row.content_id == content
        assert [e["recording_id"] for e in store.events()] == [row.recording_id]
        assert store.wheel_damage("front") == 0.5
    version = sqlite3.connect(path).execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    assert version == ("3",)  # migrated on to the current schema (3: tracks table, life summaries)


# -- simulate --------------------------------------------------------------------------------------------
def test_each_seed_has_its_own_start_time() -> None:
    demo = load_scenario("demo")
    assert demo.start_time == DEFAULT_START_TIME  # the shipped demo: its own seed, its own time
    assert demo.with_overrides(seed=demo.seed).start_time == demo.start_time
    starts = [demo.with_overrides(seed=seed).start_time for seed in (1, 2, 3)]
    assert starts == [DEFAULT_START_TIME + dt.timedelta(days=seed) for seed in (1, 2, 3)]
    assert demo.with_overrides(seed=2, start_time=START).start_time == START


def test_a_simulated_can_log_has_its_wheel_description_and_damage(tmp_path, capsys) -> None:
    scenario = short_scenario(tmp_path)
    blf = tmp_path / "drive.blf"
    assert main(["simulate", "--scenario", str(scenario), "--out", str(blf)]) == 0
    capsys.readouterr()
    description = tomllib.loads((tmp_path / "drive.toml").read_text())
    assert description["vehicle"] == "sim-bicycle-01"
    assert description["wheel"]["front"]["geometry"]["spoke_count"] == 32
    summary, _ = replay(blf, tmp_path / "events.db", capsys)
    front = summary["wheels"]["front"]
    assert front["wheel_id"] == "sim-bicycle-01/front"
    assert front["damage_this_run"] is not None and front["damage_this_run"] > 0
    assert all(e["data"]["damage"] is not None for e in squeal(summary["events"]))


def test_the_wheel_description_never_overwrites_the_scenario(tmp_path, capsys) -> None:
    scenario = short_scenario(tmp_path)
    text = scenario.read_text()
    code = main(["simulate", "--scenario", str(scenario), "--out", str(scenario.with_suffix(".blf")), "--force"])
    assert code == 2 and "overwrite the scenario" in capsys.readouterr().err
    assert scenario.read_text() == text
