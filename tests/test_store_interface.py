"""The event store's one interface (docs/store.md) and the parts of it made for a large store."""

from __future__ import annotations

import ast
import re
import sqlite3
from pathlib import Path

import pytest
from squealguard.detectors.events import Event

from squealguard.service import store as store_module
from squealguard.service.store import EventStore, StoreError, is_event_store

NS = 1_000_000_000
REPO = Path(__file__).resolve().parents[1]
SOURCES = [REPO / "squealguard", REPO / "twin", REPO / "ingest", REPO / "detectors"]


def squeal(start_s: float, index: int, **data: object) -> Event:
    track = [[start_s + k * 0.05, 1700.0 + k] for k in range(40)]
    return Event("squeal", "front", round(start_s * NS), round((start_s + 2) * NS), "front/caliper_accel",
                 {"damage": 1e-4, "frequency_hz": 1700.0, "index": index, "frequency_track": track,
                  "twist_track": [[t, 1e-3] for t, _ in track], **data})


def closed_recording(path: Path, events: int) -> Path:
    """A store at ``path`` holding one finished recording of ``events`` squeal events of the wheel "front"."""
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_events("r", [(squeal(10.0 + 5 * i, i), "front") for i in range(events)])
        store.finish_recording("r", partial=False)
    return path


def test_only_the_store_module_speaks_sql() -> None:
    """A server database is a new backend of ``EventStore``, not a rewrite: nothing else imports sqlite3."""
    speaking = []
    for root in SOURCES:
        for path in root.rglob("*.py"):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            for node in ast.walk(tree):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n.split(".")[0] == "sqlite3" for n in names):
                    speaking.append(str(path.relative_to(REPO)))
    assert speaking == ["squealguard/service/store.py"]


def test_the_documented_interface_is_the_stores_public_methods() -> None:
    documented = set(re.findall(r"^\| `(\w+)\(", (REPO / "docs" / "store.md").read_text(encoding="utf-8"), re.M))
    public = {name for name, value in vars(EventStore).items() if callable(value) and not name.startswith("_")}
    assert documented == public


def test_events_without_tracks_are_the_events_less_their_time_series(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_events("r", [(squeal(10.0 + 5 * i, i), "front") for i in range(3)])
        store.finish_recording("r", partial=False)
        full = store.events()
        lean = store.events(tracks=False)
    assert len(full) == len(lean) == 3
    for a, b in zip(full, lean, strict=True):
        assert "frequency_track" in a["data"] and "frequency_track" not in b["data"]
        assert "twist_track" not in b["data"]
        a["data"].pop("frequency_track")
        a["data"].pop("twist_track")
        assert a == b


def test_a_damaged_payload_is_still_marked_without_tracks(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_event("r", squeal(10.0, 0), "front")
        store.finish_recording("r", partial=False)
    db = sqlite3.connect(path)
    db.execute("UPDATE events SET payload = substr(payload, 1, 30)")
    db.commit()
    db.close()
    with EventStore(path, create=False) as store:
        (event,) = store.events(tracks=False)
    assert event["payload_damaged"].startswith("not JSON") and event["data"]["damage"] == 1e-4


def test_write_events_is_all_or_nothing(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    absurd = Event("squeal", "front", 2**63, None, "front/caliper_accel", {})
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        with pytest.raises(StoreError, match="absurd start time"):
            store.write_events("r", [(squeal(10.0, 0), "front"), (absurd, "front")])
        assert store.events() == []
        store.write_events("r", [(squeal(10.0, 0), "front"), (squeal(20.0, 1), "front")])
        assert [e["data"]["index"] for e in store.events()] == [0, 1]
        assert store.wheel_damage("front") == pytest.approx(2e-4)


def test_a_large_store_is_not_read_whole_when_opened(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Above the size limit the open does not run quick_check (it reads every page); a damaged page is still
    one line, from the query that reads it."""
    path = closed_recording(tmp_path / "s.db", 40)
    db = sqlite3.connect(path)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    page_size = db.execute("PRAGMA page_size").fetchone()[0]
    root = db.execute("SELECT rootpage FROM sqlite_master WHERE name = 'events'").fetchone()[0]
    db.close()
    data = bytearray(path.read_bytes())
    data[(root - 1) * page_size:(root - 1) * page_size + 12] = b"\xff" * 12
    path.write_bytes(bytes(data))
    checks: list[str] = []
    monkeypatch.setattr(store_module, "QUICK_CHECK_MAX_BYTES", 0)  # every store counts as large
    with pytest.raises(StoreError, match=r"damaged .*\.recover") as raised:
        with EventStore(path, create=False) as store:
            checks.append("opened")
            store.events()
    assert checks == ["opened"] and str(path) in str(raised.value)


def test_is_event_store_tells_a_store_from_other_files(tmp_path: Path) -> None:
    with EventStore(tmp_path / "s.db"):
        pass
    other = tmp_path / "other.db"
    db = sqlite3.connect(other)
    db.execute("CREATE TABLE t (x)")
    db.commit()
    db.close()
    (tmp_path / "text.db").write_text("not a database")
    assert is_event_store(tmp_path / "s.db")
    assert not is_event_store(other) and not is_event_store(tmp_path / "text.db")
    assert not is_event_store(tmp_path / "missing.db")


def test_tracks_are_packed_exactly_and_read_back_as_written(tmp_path: Path) -> None:
    """Float series are packed (a BLOB), other series stay JSON; both read back key for key, in order; as arrays
    for a numeric reader; a damaged packed series is left out with a warning, the event still shown."""
    import numpy as np

    path = tmp_path / "s.db"
    odd = squeal(30.0, 2).with_data(twist_track=[[30.0, 1], [30.1, None]])  # ints and nulls: JSON text
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_events("r", [(squeal(10.0, 0), "front"), (squeal(20.0, 1, frequency_hz=1.0 / 3), "front"),
                                 (odd, "front")])
        events = store.events()
        arrays = store.events(track_arrays=True)
    written = [squeal(10.0, 0), squeal(20.0, 1, frequency_hz=1.0 / 3), odd]
    for event, original in zip(events, written, strict=True):
        assert event["data"] == original.to_dict()["data"]
        assert list(event["data"]) == list(original.to_dict()["data"])  # the keys keep their order
    assert isinstance(arrays[0]["data"]["frequency_track"], np.ndarray)
    assert arrays[0]["data"]["frequency_track"].shape == (40, 2)
    np.testing.assert_array_equal(arrays[0]["data"]["frequency_track"], events[0]["data"]["frequency_track"])
    assert np.isnan(arrays[2]["data"]["twist_track"][1, 1])  # kept as JSON text; a null is NaN in an array
    db = sqlite3.connect(path)
    assert [r[0] for r in db.execute("SELECT typeof(tracks) FROM event_tracks ORDER BY event_id")].count("blob") == 2
    db.execute("UPDATE event_tracks SET tracks = substr(tracks, 1, 30) WHERE typeof(tracks) = 'blob'")
    db.commit()
    db.close()
    with EventStore(path, create=False) as store:
        damaged = store.events()
    assert [e["data"].get("frequency_track") for e in damaged[:2]] == [None, None]
    assert damaged[0]["data"]["damage"] == 1e-4


def test_data_keys_read_only_those_fields(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    with EventStore(path) as store:
        store.begin_recording("r", "a.mcap", "bike")
        store.write_events("r", [(squeal(10.0 + 5 * i, i, note="x"), "front") for i in range(3)])
        store.finish_recording("r", partial=False)
        full = store.events()
        lean = store.events(data_keys=("frequency_hz", "twist_track", "missing"))
        one = store.events(data_keys=("index",), tracks=False)
    for a, b, c in zip(full, lean, one, strict=True):
        assert b["data"] == {"frequency_hz": a["data"]["frequency_hz"], "twist_track": a["data"]["twist_track"]}
        assert {k: b[k] for k in ("event_id", "kind", "wheel", "start_ns", "end_ns")} == {
            k: a[k] for k in ("event_id", "kind", "wheel", "start_ns", "end_ns")}
        assert c["data"] == {"index": a["data"]["index"]} and c["recording_id"] == "r"
    db = sqlite3.connect(path)
    db.execute("UPDATE events SET payload = substr(payload, 1, 30) WHERE start_ns = ?", (10 * NS,))
    db.commit()
    db.close()
    with EventStore(path, create=False) as store:
        (damaged, *_) = store.events(data_keys=("frequency_hz",))
    assert damaged["payload_damaged"].startswith("not JSON") and damaged["data"] == {}


def test_readers_without_tracks_never_read_the_tracks_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Tables, ``wheel show``, ``wheel list`` and the risk read no time series: with ``event_tracks`` gone they
    still answer (``report`` reads the events the same way, ``tracks=False``)."""
    from squealguard.cli.main import main

    path = closed_recording(tmp_path / "s.db", 3)
    db = sqlite3.connect(path)
    db.execute("DROP TABLE event_tracks")
    db.commit()
    db.close()
    with EventStore(path, create=False) as store:
        assert len(store.events(tracks=False)) == 3
        with pytest.raises(StoreError, match="no such table: event_tracks"):
            store.events()
    for argv in (["events"], ["wheel", "show", "front"], ["wheel", "list"]):
        assert main([*argv, "--store", str(path)]) == 0, argv
    assert "3 squeal events" in capsys.readouterr().out
