"""``squealguard batch``: a LocalCluster gives the same store as the serial path and as replaying
one recording after the other; damaged recordings are reported by name; a rerun does nothing new."""

from __future__ import annotations

import itertools
import json
import pickle
import re
import shutil
import subprocess
import sys
from contextlib import nullcontext
from pathlib import Path

import pytest
from squealguard.detectors.events import Event
from squealguard.recordings import example_file

from squealguard.cli.main import main
from squealguard.service.batch import (
    WINDOW_FAILED,
    BatchOptions,
    ReplayResult,
    WindowPolicy,
    expand_recordings,
    merge_windows,
    patch_cumulative_damage,
    plan_windows,
    recording_span_ns,
    replay_recording,
    run_batch,
    write_result,
)
from squealguard.service.risk import wheel_risk
from squealguard.service.store import EventStore, recording_fingerprint
from squealguard.service.twin_stage import WheelLife
from tests.support.batch import dump
from tests.support.batch import simulate_drive as support_simulate_drive

distributed = pytest.importorskip("distributed", reason="the dask extra is not installed")

DURATION_S = "45"  # five brake applications of the demo drive, three of them with squeal
TIMEOUT_S = 180.0


def simulate_drive(out: Path, seed: int, day: int, vehicle: str | None = None) -> Path:
    return support_simulate_drive(out, seed, day, DURATION_S, vehicle)


@pytest.fixture(scope="session")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Four good drives, one truncated in the middle of a chunk (partial), one not a recording (failed)."""
    folder = tmp_path_factory.mktemp("drives")
    good = {f"drive{k}": simulate_drive(folder / f"drive{k}.mcap", seed=k, day=k) for k in range(1, 5)}
    whole = simulate_drive(folder / "whole5.mcap", seed=5, day=5)
    cut = folder / "drive5_truncated.mcap"
    data = whole.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.45)])
    whole.unlink()
    garbage = folder / "drive6_garbage.mcap"
    garbage.write_bytes(bytes(range(256)) * 16)
    (folder / "drive1.truth.json").write_text("{}")  # not a recording: a directory listing leaves it out
    return {**good, "truncated": cut, "garbage": garbage, "folder": folder}


@pytest.fixture(scope="module")
def recordings(drives: dict[str, Path]) -> list[Path]:
    return expand_recordings([drives["folder"]])


@pytest.fixture(scope="module")
def cluster():
    """The LocalCluster ``batch`` starts: two single-threaded worker processes forked on 127.0.0.1, closed at
    the end."""
    from squealguard.service.batch import dask_client

    with dask_client(None, 2, 30.0) as (client, mode, workers):
        assert (mode, workers) == ("local-cluster", 2)
        yield client


@pytest.fixture(scope="module")
def serial(recordings: list[Path], tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("serial") / "store.db"
    with EventStore(path) as store:
        result = run_batch(recordings, store)
    return path, result


@pytest.fixture(scope="module")
def parallel(recordings: list[Path], cluster, tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("parallel") / "store.db"
    with EventStore(path) as store:
        result = run_batch(recordings, store, client=cluster, timeout_s=TIMEOUT_S)
    return path, result


def test_directory_listing_takes_recordings_only(drives, recordings) -> None:
    assert [p.name for p in recordings] == ["drive1.mcap", "drive2.mcap", "drive3.mcap", "drive4.mcap",
                                            "drive5_truncated.mcap", "drive6_garbage.mcap"]


def test_local_cluster_gives_exactly_the_serial_store(serial, parallel) -> None:
    (serial_path, serial_result), (parallel_path, parallel_result) = serial, parallel
    assert len({o.worker for o in parallel_result.processed if o.worker}) == 2, "both workers took part"
    a, b = dump(serial_path), dump(parallel_path)
    assert len(a["events"]) >= 12 and len(a["stats"]) == 5
    assert a == b
    with EventStore(serial_path) as s, EventStore(parallel_path) as p:
        assert s.wheels() == p.wheels()
        assert s.wheel_damage("front") == p.wheel_damage("front") > 0
    assert [o.as_dict() for o in serial_result.outcomes] == [
        {**o.as_dict(), "worker": s.worker, "wall_seconds": s.wall_seconds, "cpu_seconds": s.cpu_seconds}
        for o, s in zip(parallel_result.outcomes, serial_result.outcomes, strict=True)]


def test_cumulative_damage_runs_on_across_the_batch(serial) -> None:
    path, result = serial
    with EventStore(path) as store:
        squeal = [e for e in store.events(wheel_id="front", kind="squeal") if e["data"].get("damage") is not None]
        total = store.wheel_damage("front")
        risk = wheel_risk(store, "front").to_json()
    last = [o for o in result.outcomes if o.outcome != "failed"][-1]  # the wheel's risk after the last recording
    assert last.wheels["front"]["risk"] == risk and last.wheels["front"]["risk_level"] == risk["level"]
    running = 0.0
    for e in squeal:  # path order is time order here: the running total grows event by event
        running += e["data"]["damage"]
        assert e["data"]["wheel_damage_total"] == pytest.approx(running, rel=1e-12)
        assert "risk_level" not in e["data"] and "remaining_life_h" not in e["data"]  # the wheel's (docs/risk.md)
    assert running == pytest.approx(total, rel=1e-12)


def test_batch_stores_what_replaying_one_after_the_other_stores(serial, recordings, tmp_path, capsys) -> None:
    path, _ = serial
    store = tmp_path / "replayed.db"
    for recording in recordings[:-1]:  # the garbage file is no recording: replay refuses it (exit code 2)
        assert main(["replay", str(recording), "--store", str(store), "--no-zenoh", "--json"]) in (0, 1)
    capsys.readouterr()
    batch, replayed = dump(path), dump(store)
    assert batch["events"] == replayed["events"]  # payloads with wheel_damage_total included
    assert [r[:2] + r[3:] for r in batch["recordings"]] == [r[:2] + r[3:] for r in replayed["recordings"]]


def test_damaged_recordings_are_reported_by_name_and_the_rest_go_on(parallel) -> None:
    _, result = parallel
    outcomes = {Path(o.path).name: o for o in result.outcomes}
    assert [outcomes[f"drive{k}.mcap"].outcome for k in range(1, 5)] == ["complete"] * 4
    truncated = outcomes["drive5_truncated.mcap"]
    assert truncated.outcome == "partial"
    assert "drive5_truncated.mcap" in truncated.detail  # the reader says where the file ends
    assert truncated.events, "what was read before the damage is kept"
    garbage = outcomes["drive6_garbage.mcap"]
    assert garbage.outcome == "failed"
    assert "drive6_garbage.mcap" in garbage.detail and "not an MCAP file" in garbage.detail
    assert result.exit_code == 1
    with EventStore(parallel[0]) as store:
        statuses = {Path(r.path).name: r.status for r in store.recordings()}
    assert statuses == {**{f"drive{k}.mcap": "complete" for k in range(1, 5)}, "drive5_truncated.mcap": "partial"}


def test_rerun_processes_nothing_new(parallel, recordings, cluster) -> None:
    path, _ = parallel
    before = dump(path)
    with EventStore(path) as store:
        again = run_batch(recordings, store, client=cluster, timeout_s=TIMEOUT_S)
        serial_again = run_batch(recordings, store)
    for result in (again, serial_again):
        assert [o.outcome for o in result.outcomes] == ["skipped"] * 5 + ["failed"]
        assert "already partial" in result.outcomes[4].detail
        assert all(o.events for o in result.outcomes[:5]), "skipped recordings list their stored events"
    assert dump(path) == before


def test_a_batch_timeout_fails_what_has_not_finished_and_a_rerun_completes_it(serial, recordings, cluster,
                                                                                 tmp_path: Path) -> None:
    """The batch's timeout ends it with every recording not finished (still running, or never handed out to a
    worker) reported as failed with the timeout named, none stored as complete; a rerun replays them and gives
    the serial store."""
    path = tmp_path / "store.db"
    with EventStore(path) as store:
        result = run_batch(recordings, store, client=cluster, timeout_s=0.5)
        outcomes = {Path(o.path).name: o for o in result.outcomes}
        late = [name for name, o in outcomes.items() if o.outcome == "failed" and "timeout of 0.5 s" in o.detail]
        assert len(late) >= 3, outcomes  # two workers: at most two replays of 45 s drives can start in 0.5 s
        assert result.exit_code == 1
        stored = {Path(r.path).name: r.status for r in store.recordings()}
        assert not set(late) & {name for name, status in stored.items() if status == "complete"}
        again = run_batch(recordings, store, client=cluster, timeout_s=TIMEOUT_S)
    # what timed out is replayed (the garbage file fails again, whether it failed or timed out the first time)
    assert {Path(o.path).name: o.outcome for o in again.outcomes if o.outcome != "skipped"} == {
        **{name: "partial" if "truncated" in name else "complete" for name in late}, "drive6_garbage.mcap": "failed"}
    assert dump(path) == dump(serial[0])


def test_workers_bind_loopback(parallel, cluster) -> None:
    info = cluster.scheduler_info()
    assert cluster.scheduler.address.startswith("tcp://127.0.0.1:")
    assert info["workers"] and all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])
    memory = parallel[1].worker_memory()  # every worker's peak memory, beside its limit
    assert len(memory) == 2 and all(0 < w["peak_rss_bytes"] < w["memory_limit_bytes"] for w in memory)


def test_events_pickle_and_damage_patch_is_the_twin_stage_arithmetic() -> None:
    # the keys of the wheel's running damage as the twin stage writes them (WheelLife.add, issue 13)
    life = {"wheel_damage_total": 2e-3, "wheel_damage_known": True, "wheel_damage_known_part": 2e-3,
            "wheel_damage_unknown_events": 0}
    event = Event("squeal", "front", 10**9, 3 * 10**9, "front/caliper_accel",
                  {"index": 0, "damage": 2e-3, **life, "remaining_life_h": 1.0, "risk_level": "low",
                   "frequency_track": [[1.0, 1700.0]]}, ("gap",), ("detector",))
    copy = pickle.loads(pickle.dumps(event))
    assert copy.to_dict() == event.to_dict() and copy.event_id == event.event_id
    second = Event("squeal", "front", 5 * 10**9, 6 * 10**9, "c", {"index": 1, "damage": 1e-3,
                                                                   **life, "wheel_damage_total": 3e-3})
    patched = patch_cumulative_damage([event, second], {"front": 0.5})
    assert [e.data["wheel_damage_total"] for e in patched] == [0.5 + 2e-3, 0.5 + (2e-3 + 1e-3)]
    assert "risk_level" not in patched[1].data  # a wheel's risk comes from the store, not the event (docs/risk.md)
    assert list(patched[0].data) == list(event.data), "keys keep their order: the stored payload is the same"

    # an unknown damage (worker's twin stage: no prior) and unknown events already stored for the wheel
    unknown = Event("squeal", "front", 7 * 10**9, 8 * 10**9, "c",
                    {"index": 2, "damage": None, "damage_unknown_reason": "no wheel geometry",
                     "wheel_damage_total": None, "wheel_damage_known": False, "wheel_damage_known_part": 3e-3,
                     "wheel_damage_unknown_events": 1})
    patched = patch_cumulative_damage([event, second, unknown], {"front": 0.5}, {"front": 2})
    reference = WheelLife(0.5, 2)  # what the twin stage of a replay with the store starts from
    expected = [reference.add(e.data["damage"], 1.0, e.data.get("damage_unknown_reason"))
                for e in (event, second, unknown)]
    assert [{k: e.data[k] for k in expected[0]} for e in patched] == expected
    assert [e.data["wheel_damage_total"] for e in patched] == [None, None, None]  # stored unknowns: never a sum
    assert [e.data["wheel_damage_known_part"] for e in patched] == [0.5 + 2e-3, 0.5 + 3e-3, 0.5 + 3e-3]
    assert [e.data["wheel_damage_unknown_events"] for e in patched] == [2, 2, 3]
    assert patch_cumulative_damage([event], {"front": 0.5}, {"front": 0})[0].data["wheel_damage_known"] is True


@pytest.fixture(scope="module")
def bare_blf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo BLF without its demo.toml: no wheel geometry (as in tests/test_unknowns.py)."""
    path = tmp_path_factory.mktemp("bare") / "demo.blf"
    shutil.copy(example_file("demo.blf"), path)
    return path


def test_a_drive_without_geometry_has_damage_and_risk_unknown_not_0_or_low(bare_blf, tmp_path, capsys) -> None:
    with EventStore(tmp_path / "s.db") as store:
        result = run_batch([bare_blf], store)
        risk = wheel_risk(store, result.outcomes[0].wheels["front"]["wheel_id"])
    (outcome,) = result.outcomes
    assert outcome.outcome == "complete" and outcome.incomplete and result.exit_code == 1
    record = outcome.as_dict()
    assert record["squeal_events"] >= 1 and record["complete"] is False
    assert record["damage"] is None and record["damage_unknown_events"] == record["squeal_events"]
    assert "no wheel geometry or stress calibration" in record["damage_unknown_reason"]
    front = record["wheels"]["front"]
    assert front["damage_this_run"] is None and front["cumulative_damage"] is None
    assert "no wheel geometry" in front["damage_unknown_reason"] and front["cumulative_damage_unknown_reason"]
    assert front["risk_level"] is None and front["risk_unknown_reason"].startswith("UNKNOWN")
    assert front["risk"]["level"] == risk.level == "unknown" and front["risk"]["cumulative_damage"] is None
    assert all(e["data"]["wheel_damage_total"] is None and e["data"]["wheel_damage_known"] is False
               for e in outcome.events if e["kind"] == "squeal")

    store = str(tmp_path / "cli.db")
    assert main(["batch", str(bare_blf), "--serial", "--json", "--store", store]) == 1
    out = json.loads(capsys.readouterr().out)
    (record,) = out["recordings"]
    assert record["damage"] is None and record["wheels"]["front"]["risk_level"] is None
    assert out["summary"]["incomplete"] == 1
    assert main(["batch", str(bare_blf), "--serial", "--force", "--store", store]) == 1
    text = capsys.readouterr().out
    assert "damage unknown (" in text and "no wheel geometry" in text and "risk UNKNOWN" in text, text
    assert "LOW" not in text and not re.search(r"damage 0(\.0*)?\b", text), text


def test_a_dbc_that_matches_nothing_is_no_data_and_a_rerun_reads_it(tmp_path, capsys) -> None:
    other = tmp_path / "other.dbc"
    other.write_text('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\nBO_ 1792 OTHER_BUS: 8 ECU\n'
                     ' SG_ Something : 0|16@1+ (1,0) [0|65535] "" ECU\n')
    store = ["--store", str(tmp_path / "s.db"), "--serial", "--json"]
    assert main(["batch", str(example_file("demo.blf")), "--dbc", str(other), *store]) == 1
    (record,) = json.loads(capsys.readouterr().out)["recordings"]
    assert record["outcome"] == "complete" and record["complete"] is False
    assert record["no_data_reason"].startswith("none of the 111,600 frames matched other.dbc")
    assert record["squeal_events"] is None and record["damage"] is None  # unknown, not 0
    front = record["wheels"]["front"]
    assert front["squeal_events"] is None and front["damage_this_run"] is None and front["risk_level"] is None
    assert front["risk_unknown_reason"].startswith("no data: none of the 111,600 frames")
    # the run read nothing: the right DBC replays it (it is not skipped as already complete)
    assert main(["batch", str(example_file("demo.blf")), *store]) == 0
    (record,) = json.loads(capsys.readouterr().out)["recordings"]
    assert record["outcome"] == "complete" and record["complete"] is True and record["squeal_events"] == 4
    assert record["damage"] > 0 and record["wheels"]["front"]["risk_level"] in ("low", "elevated", "high")


def test_a_copy_of_a_stored_drive_is_named_in_a_warning(drives, tmp_path) -> None:
    copy = tmp_path / "copy_of_drive1.mcap"
    data = drives["drive1"].read_bytes()
    copy.write_bytes(data[: len(data) // 4])  # other bytes, the same events at the same times
    direct = replay_recording(str(copy), recording_fingerprint(copy, "sim-bicycle-01"), BatchOptions())
    assert direct.status == "partial" and direct.events
    with EventStore(tmp_path / "s.db") as store:
        first = run_batch([drives["drive1"]], store).outcomes[0]
        alone = store.wheel_damage("front")
        outcome = run_batch([copy], store).outcomes[0]
        # no id collision any more: the copy is recognised as the same drive and counted once (docs/identity.md)
        assert outcome.same_drive is not None and outcome.same_drive.counted_path == str(drives["drive1"])
        assert store.wheel_damage("front") == alone > 0
        assert {e["recording_id"] for e in store.events()} == {first.recording_id}
    assert outcome.outcome == "partial"
    assert outcome.warnings and all(str(drives["drive1"]) in w for w in outcome.warnings)


def test_command_line_json_lists_every_outcome_and_event(drives, tmp_path, capsys) -> None:
    store = tmp_path / "cli.db"
    args = ["batch", str(drives["drive1"]), str(drives["garbage"]), str(tmp_path / "missing.mcap"), "--serial",
            "--json", "--store", str(store)]
    assert main(args) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["schema"] == "squealguard.batch" and out["mode"] == "serial"
    by_name = {Path(r["recording"]).name: r for r in out["recordings"]}
    assert by_name["drive1.mcap"]["outcome"] == "complete"
    assert by_name["drive1.mcap"]["events"] and by_name["drive1.mcap"]["squeal_events"] == 3
    assert by_name["drive1.mcap"]["wheels"]["front"]["brake_applications"] == 5
    assert by_name["drive6_garbage.mcap"]["outcome"] == "failed"
    assert by_name["missing.mcap"]["outcome"] == "failed" and "no such file" in by_name["missing.mcap"]["detail"]
    assert main(["batch", str(drives["drive1"]), "--serial", "--store", str(store)]) == 0
    assert "skipped  drive1.mcap" in capsys.readouterr().out


def test_without_dask_the_batch_runs_serially_with_a_note(drives, tmp_path) -> None:
    # a Python in which 'distributed' cannot be imported (the dask extra not installed)
    # The LocalCluster's workers are forked from the batch process, so what it imports they have: the command
    # and its replays (here in the process) import neither Rerun, Zenoh nor matplotlib.
    code = ("import sys; sys.modules['distributed'] = None\n"
            "from squealguard.cli.main import main\n"
            f"code = main(['batch', {str(drives['truncated'])!r}, '--store', {str(tmp_path / 's.db')!r}])\n"
            "print('loaded:', sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'zenoh', 'matplotlib')))\n"
            "sys.exit(code)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1, run.stderr  # partial input
    assert "Dask is not installed" in run.stderr
    assert "in this process" in run.stdout and "partial  drive5_truncated.mcap" in run.stdout
    assert "loaded: []" in run.stdout, run.stdout


def test_command_line_uses_the_scheduler_of_the_environment(drives, cluster, serial, tmp_path, capsys,
                                                            monkeypatch) -> None:
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler.address)
    store = tmp_path / "remote.db"
    assert main(["batch", str(drives["drive2"]), str(drives["drive1"]), "--json", "--store", str(store)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "scheduler" and out["scheduler"] == cluster.scheduler.address
    assert [Path(r["recording"]).name for r in out["recordings"]] == ["drive1.mcap", "drive2.mcap"]
    ids = {r["recording_id"] for r in out["recordings"]}
    # the first two recordings of the serial batch, with the same running damage totals
    assert dump(store)["events"] == [row for row in dump(serial[0])["events"] if row[1] in ids]


def test_progress_gives_done_total_rate_and_eta_plain_on_a_pipe_in_place_on_a_tty(tmp_path) -> None:
    import io

    from squealguard.cli.batch import Progress
    from squealguard.service.batch import RecordingOutcome

    paths = []
    for k, size in enumerate((3_000_000, 1_000_000)):
        path = tmp_path / f"r{k}.mcap"
        path.write_bytes(b"\0" * size)
        paths.append(path)
    for tty in (False, True):
        stream = io.StringIO()
        progress = Progress(paths, tty, stream)
        progress.started -= 3.0  # three seconds for the first 3 MB: 1 MB/s, 1 MB left
        progress(1, 2, RecordingOutcome(str(paths[0]), "id", "complete"))
        progress(2, 2, RecordingOutcome(str(paths[1]), "id", "failed"))
        progress.close()
        text = stream.getvalue()
        first = text.split("\r")[1] if tty else text.splitlines()[0]
        assert "batch 1/2 recordings in 3 s" in first and "ETA 1 s" in first and "r0.mcap complete" in first, text
        assert "batch 2/2 recordings" in text and "r1.mcap failed" in text
        assert ("\r" in text and "\033[K" in text and text.endswith("\n")) if tty else "\r" not in text


# -- time windows of long recordings (docs/batch.md) ---------------------------------------------
FRAME_NS = 20_000_000  # the squeal detector's hop (20 ms)
#: 45 s in 4 windows: edges at 11.24 s (inside the first squeal), 22.48 s (quiet, a hub-mode stretch) and 33.72 s
#: (inside the second squeal); the third window's warm-up starts inside the first squeal
WINDOWS = WindowPolicy(window_s=11.0, warmup_s=5.0)


def _closed(events: list[dict], kind: str = "squeal") -> list[dict]:
    return sorted((e for e in events if e["kind"] == kind and e["end_ns"] is not None), key=lambda e: e["start_ns"])


@pytest.fixture(scope="module")
def windowed(drives, cluster, tmp_path_factory: pytest.TempPathFactory):
    """drive1 in 4 windows, on the module's cluster as on a scheduler: the windows planned with its workers."""
    path = tmp_path_factory.mktemp("windowed") / "store.db"
    with EventStore(path) as store:
        result = run_batch([drives["drive1"]], store, connect=lambda tasks: nullcontext((cluster, "scheduler", None)),
                           timeout_s=TIMEOUT_S, windows=WINDOWS)
    return path, result


def test_a_windowed_drive_gives_the_events_of_the_whole_drive(windowed, serial, drives) -> None:
    path, result = windowed
    (outcome,) = result.outcomes
    assert (outcome.outcome, outcome.windows, outcome.detail, result.mode) == ("complete", 4, None, "scheduler")
    assert any("time windows" in n for n in result.notes)
    whole = next(o for o in serial[1].outcomes if o.path == str(drives["drive1"]))
    a, b = _closed(whole.events), _closed(outcome.events)
    assert len(a) == len(b) == 3
    for x, y in zip(a, b, strict=True):
        assert abs(x["start_ns"] - y["start_ns"]) <= FRAME_NS and abs(x["end_ns"] - y["end_ns"]) <= FRAME_NS
        assert y["data"]["frequency_hz"] == pytest.approx(x["data"]["frequency_hz"], rel=1e-3)
        assert y["data"]["damage"] == pytest.approx(x["data"]["damage"], rel=1e-3)
        assert y["data"]["resonant"] == x["data"]["resonant"]
        assert y["data"]["application"] == x["data"]["application"]  # renumbered through the recording
    assert outcome.damage_facts.damage == pytest.approx(whole.damage_facts.damage, rel=1e-3)
    # nothing doubled at the edges: one id per event, no two squeal events over the same time
    ids = [e["event_id"] for e in outcome.events]
    assert len(ids) == len(set(ids))
    assert all(p["end_ns"] < q["start_ns"] for p, q in itertools.pairwise(b))
    hub_a, hub_b = _closed(whole.events, "hub_mode"), _closed(outcome.events, "hub_mode")
    assert abs(len(hub_a) - len(hub_b)) <= 1 and hub_b
    for y in hub_b:  # each window identifies on its own: the same mode, not the same stretches
        assert min(abs(y["data"]["frequency_hz"] / x["data"]["frequency_hz"] - 1) for x in hub_a) < 5e-3
    assert outcome.wheels["front"]["brake_applications"] == whole.wheels["front"]["brake_applications"] == 5
    assert outcome.data_seconds == pytest.approx(whole.data_seconds, abs=1e-6)
    with EventStore(path) as w, EventStore(serial[0]) as s:
        (row,) = w.recordings()
        assert (row.recording_id, row.status) == (whole.recording_id, "complete")
        assert w.wheel_damage("front") == pytest.approx(whole.damage_facts.damage, rel=1e-3)
        stats_w, stats_s = (next(r for r in st.recording_stats() if r["recording_id"] == row.recording_id)
                            for st in (w, s))
        assert stats_w["brake_applications"] == stats_s["brake_applications"]
        assert stats_w["distance_km"] == pytest.approx(stats_s["distance_km"], rel=1e-9)


def test_a_failed_window_makes_the_recording_partial_and_a_rerun_replays_it(drives, tmp_path) -> None:
    recording = drives["drive1"]
    rid = recording_fingerprint(recording, "sim-bicycle-01")
    span = recording_span_ns(recording)
    assert span is not None
    plan = plan_windows(*span, 11.0, 5.0)
    first = replay_recording(str(recording), rid, BatchOptions(), plan[0])  # one real window (0–11.24 s)
    lost = [ReplayResult(str(recording), rid, "failed", "the task failed on Dask: KilledWorker", "KilledWorker",
                         window=w) for w in plan[1:]]
    merged = merge_windows([first, *lost])
    assert merged.status == "partial" and merged.windows == 4
    assert re.search(r"window 2/4 \(11\.2\d–22\.4\d s\) failed: the task failed", merged.detail)
    assert WINDOW_FAILED in merged.detail
    assert len([e for e in merged.events if e.kind == "squeal" and not e.is_open]) == 1  # the first window's
    with EventStore(tmp_path / "store.db") as store:
        outcome = write_result(store, merged)
        assert outcome.outcome == "partial" and outcome.incomplete
        assert store.recording(rid).status == "partial"
        again = run_batch([recording], store, windows=WINDOWS)  # the rerun (serially here) replays it whole
        assert [o.outcome for o in again.outcomes] == ["complete"] and again.outcomes[0].windows == 1
    assert merge_windows(lost).status == "failed"


def test_window_rule_splits_only_a_drive_that_would_end_the_batch_alone(drives) -> None:
    minute = 60 * 10**9
    policy = WindowPolicy(120.0, 20.0)
    eight = {i: (0, 2 * minute) for i in range(8)}
    assert policy.plan(eight, {i: 9 for i in eight}, 2) == {}  # eight equal drives: tasks enough
    mixed = {0: (0, 8 * minute), 1: (0, minute), 2: (0, minute), 3: (0, minute)}
    plan = policy.plan(mixed, {0: 8, 1: 1, 2: 1, 3: 1}, 2)
    assert list(plan) == [0] and len(plan[0]) == 4
    assert policy.plan(mixed, {0: 8, 1: 1, 2: 1, 3: 1}, 1) == {}  # one worker: never
    assert WindowPolicy(0.0).plan(mixed, {0: 8, 1: 1, 2: 1, 3: 1}, 2) == {}
    assert list(policy.plan({0: (0, 5 * minute)}, {0: 5}, 2)) == [0]  # more workers than recordings
    assert policy.plan({0: (0, 2 * minute)}, {0: 2}, 2) == {}  # not longer than 1.5 windows
    assert policy.plan({0: None, 1: (0, minute)}, {0: 80, 1: 1}, 2) == {}  # a CAN log (no span) stays whole
    windows = plan[0]
    assert windows[0].start_ns is None and windows[0].read_from_ns is None and windows[-1].end_ns is None
    for p, q in itertools.pairwise(windows):
        assert p.end_ns == q.start_ns and q.read_from_ns == q.start_ns - 20 * 10**9
    assert recording_span_ns(drives["truncated"]) is None  # no chunk index: read whole
    assert recording_span_ns(drives["drive1"]) is not None


def test_a_window_is_read_through_the_chunk_index(drives) -> None:
    from mcap.reader import make_reader
    from squealguard.ingest.mcap_source import McapSource
    from squealguard.ingest.source import TimeWindow

    recording = drives["drive1"]
    last = plan_windows(*recording_span_ns(recording), 11.0, 5.0)[-1]
    source = McapSource(recording, window=TimeWindow(last.read_from_ns, None))
    first_t = next(iter(source)).t0_ns
    assert first_t >= last.read_from_ns
    for _ in source:
        pass
    with recording.open("rb") as f:  # the chunks that end before the window's read start are never read
        chunks = make_reader(f).get_summary().chunk_indexes
    skipped = sum(c.chunk_length for c in chunks if c.message_end_time < last.read_from_ns)
    assert skipped > 0.3 * recording.stat().st_size
    assert source.bytes_read <= recording.stat().st_size - skipped


def test_window_options_are_checked(drives, tmp_path, capsys) -> None:
    assert main(["batch", str(drives["drive1"]), "--store", str(tmp_path / "s.db"), "--window-seconds", "-1"]) == 2
    assert "--window-seconds" in capsys.readouterr().err
