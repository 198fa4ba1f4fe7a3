"""Faults (issue 14): store faults, kills, a Zenoh router gone and back, odd options. docs/faults.md.

Each test builds its minimal reproduction itself: a full disk by ``PRAGMA max_page_count`` on the store's own
connection, a locked store by a second connection holding a write transaction, read-only files and directories
through a process without root's permissions, damaged stores through SQL, kills of real subprocesses.
"""

from __future__ import annotations

import os

os.environ["RERUN_TELEMETRY_ENABLED"] = "false"

import json
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from squealguard.detectors.events import Event
from squealguard.ingest.source import TimeWindow

from squealguard.cli.main import main
from squealguard.service.assembly import open_recording, run_info
from squealguard.service.pipeline import Pipeline
from squealguard.service.store import EventStore, StoreError, recording_fingerprint
from squealguard.sinks.base import Sink
from tests.support.zenoh import ROOT, Collector, free_port, loopback_config, open_router, wait_for

DEMO = ROOT / "recordings" / "demo.mcap"
VEHICLE = "sim-bicycle-01"
NS = 1_000_000_000
ENV = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false", "PYTHONDONTWRITEBYTECODE": "1"}


def errors_of(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ": error:" in line]


def one_error(capsys: pytest.CaptureFixture[str], code: int, expected: int = 2) -> str:
    """The one error line of a command that exited ``expected``; no traceback."""
    captured = capsys.readouterr()
    assert code == expected, captured.err
    assert "Traceback" not in captured.err
    (line,) = errors_of(captured.err)
    return line


def consistent(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    for (payload,) in db.execute("SELECT payload FROM events"):
        assert isinstance(json.loads(payload), dict)  # nothing half-written
    return db


def demo_pipeline(store: EventStore | None, sinks: list[Sink] | None = None, start_s: float = 6.0,
                  end_s: float = 11.0) -> tuple[Pipeline, str]:
    """The demo drive's window (its first squeal starts at 7.2 s) as ``replay`` builds it."""
    source, wheels, vehicle = open_recording(DEMO, None, None, None, TimeWindow.from_seconds(start_s, end_s))
    rid = f"{recording_fingerprint(DEMO, vehicle)}@{start_s:g}-{end_s:g}"
    return Pipeline(source, wheels, run_info(rid, vehicle, wheels, str(DEMO), live=False), store, rid,
                    sinks or []), rid


class OnFirstOpenSqueal(Sink):
    """Calls ``action`` when the first open squeal event is published (it is stored by then)."""

    def __init__(self, action: Any, on_finished: Any = None) -> None:
        self.action, self.on_finished, self.done = action, on_finished, False

    def on_event(self, event: Event) -> None:
        if not self.done and event.kind == "squeal" and event.is_open:
            self.done = True
            self.action()

    def on_status(self, status: dict[str, Any]) -> None:
        if status.get("status") == "finished" and self.on_finished is not None:
            self.on_finished()


# -- store faults -----------------------------------------------------------------------------------

def test_disk_full_mid_run_is_one_line_the_run_interrupted_and_the_open_squeal_left_open(tmp_path: Path) -> None:
    path = tmp_path / "events.db"
    store = EventStore(path)

    def fill_the_disk() -> None:  # from now on no page can be added: the next payload does not fit
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count = {pages}")

    pipeline, rid = demo_pipeline(store, [OnFirstOpenSqueal(fill_the_disk)])
    with pytest.raises(StoreError) as raised:
        pipeline.run()
    message = str(raised.value)
    assert message.startswith(f"{path}: the disk is full") and "database or disk is full" in message
    assert "\n" not in message and "free space" in message
    store.close()
    db = consistent(path)
    status, detail = db.execute("SELECT status, detail FROM recordings WHERE recording_id = ?", (rid,)).fetchone()
    assert status == "interrupted" and "the disk is full" in detail
    squeal = db.execute("SELECT start_ns, end_ns FROM events WHERE kind = 'squeal'").fetchall()
    assert squeal and all(end is None for _, end in squeal)  # left open, not closed at the last sample read
    db.close()
    with EventStore(path) as reopened:  # the store opens and takes the next run
        assert reopened.recording(rid).status == "interrupted"


def test_disk_full_at_commit_rolls_back_and_the_store_takes_the_next_write(tmp_path: Path) -> None:
    path = tmp_path / "events.db"
    with EventStore(path) as store:
        store.begin_recording("r", "x.mcap", "v")
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count = {pages}")
        big = Event("squeal", "front", NS, 2 * NS, "front/caliper_accel", {"damage": 1e-3, "blob": "x" * 50_000})
        with pytest.raises(StoreError, match="the disk is full while writing an event"):
            store.write_event("r", big, "front")
        assert not store._db.in_transaction
        store._db.execute(f"PRAGMA max_page_count = {10 * pages}")  # space again
        store.write_event("r", big, "front")
        assert store.wheel_damage("front") == 1e-3
    consistent(path).close()


def test_a_store_locked_by_another_writer_stops_the_run_interrupted_with_the_squeal_open(tmp_path: Path) -> None:
    """The issue's case: another writer holds the store; the run gives up after its busy timeout."""
    path = tmp_path / "events.db"
    store = EventStore(path, timeout_s=0.3)
    holder = sqlite3.connect(path, isolation_level=None)

    def hold() -> None:
        holder.execute("BEGIN IMMEDIATE")

    def release() -> None:  # once the run has given up: so that it can say so in the store
        if holder.in_transaction:
            holder.execute("ROLLBACK")

    pipeline, rid = demo_pipeline(store, [OnFirstOpenSqueal(hold, on_finished=release)])
    with pytest.raises(StoreError) as raised:
        pipeline.run()
    holder.close()
    message = str(raised.value)
    assert message.startswith(f"{path}: the event store is locked by another process") and "waited 0.3 s" in message
    row = store.recording(rid)
    assert row.status == "interrupted" and "locked by another process" in row.detail
    squeal = [e for e in store.events() if e["kind"] == "squeal"]
    assert squeal and all(e["end_ns"] is None for e in squeal)  # not closed early
    assert store.wheel_damage("front") == 0.0  # no made-up small damage
    store.close()


class BreakingSource:
    """A source that raises in the middle of the drive (a reader's bug, a bus gone), else the real one."""

    def __init__(self, source: Any, after_s: float) -> None:
        self._source, self._after_ns = source, round(after_s * NS)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._source, name)

    def __iter__(self) -> Iterator[Any]:
        first = None
        for item in self._source:
            t_ns = getattr(item, "t0_ns", None) or item.start_ns
            first = t_ns if first is None else first
            if t_ns - first > self._after_ns:
                raise ValueError("cannot convert float NaN to integer")
            yield item


def test_a_run_stopped_by_an_exception_is_interrupted_not_complete(tmp_path: Path) -> None:
    """The exception goes on; the store says interrupted with the reason; the open squeal stays open."""
    with EventStore(tmp_path / "events.db") as store:
        pipeline, rid = demo_pipeline(store)
        pipeline.source = BreakingSource(pipeline.source, after_s=2.0)  # the squeal starts 1.2 s in, lasts 3.3 s
        with pytest.raises(ValueError, match="NaN"):
            pipeline.run()
        row = store.recording(rid)
        assert row.status == "interrupted"
        assert row.detail == "the run stopped on an error: ValueError: cannot convert float NaN to integer"
        squeal = [e for e in store.events() if e["kind"] == "squeal"]
        assert squeal and all(e["end_ns"] is None for e in squeal)


def test_a_run_without_a_store_stopped_by_an_exception_keeps_its_exception() -> None:
    """Without a store (the accuracy harness, a library user) the run's own error comes out, not a bookkeeping
    error from saving the statistics on the way out."""
    pipeline, _ = demo_pipeline(None)
    pipeline.source = BreakingSource(pipeline.source, after_s=2.0)
    with pytest.raises(ValueError, match="NaN"):
        pipeline.run()


def test_a_locked_store_at_the_command_line_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "events.db"
    EventStore(path).close()
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        code = main(["replay", str(DEMO), "--start", "6", "--end", "7", "--no-zenoh", "--store", str(path)])
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    line = one_error(capsys, code)
    assert str(path) in line and "locked by another process" in line and "waited 2 s" in line


def _drop_file_permission_capabilities() -> None:
    """In the child, before exec: no CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER (PR_CAPBSET_DROP)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for capability in (1, 2, 3):
        if libc.prctl(24, capability, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def _unprivileged() -> dict[str, Any]:
    """subprocess arguments under which a read-only file is read-only (root's permission override dropped)."""
    if os.geteuid() != 0:
        return {}
    return {"preexec_fn": _drop_file_permission_capabilities}


@pytest.fixture
def world_dir(tmp_path: Path) -> Iterator[Path]:
    """A directory for the read-only cases, made writable again afterwards (for pytest's clean-up)."""
    folder = tmp_path / "rw"
    folder.mkdir()
    yield folder
    for child in [folder, *folder.rglob("*")]:
        child.chmod(0o777 if child.is_dir() else 0o666)


#: Runs each command line of argv[1] (JSON) in a process of its own, forked after one import of the commands'
#: modules: its stdout and stderr go to files, the parent prints its exit code, as the entry point would.
_EACH_IN_A_FORK = """
import importlib, json, os, sys, traceback
from squealguard.cli.main import COMMANDS, main
commands = json.loads(sys.argv[1])
for argv in commands:
    importlib.import_module(COMMANDS[argv[0]][0])
for i, argv in enumerate(commands):
    sys.stdout.flush()
    pid = os.fork()
    if pid == 0:
        for fd, name in ((1, "out"), (2, "err")):
            os.dup2(os.open(f"logs/{i}.{name}", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666), fd)
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            traceback.print_exc()
            code = 1
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    print(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]), flush=True)
"""


def _as_user(*commands: list[str], cwd: Path) -> list[subprocess.CompletedProcess[str]]:
    """Each command run by an unprivileged process of its own (one interpreter start for all of them)."""
    (cwd / "logs").mkdir()
    done = subprocess.run([sys.executable, "-c", _EACH_IN_A_FORK, json.dumps(commands)], capture_output=True,
                          text=True, cwd=cwd, env={**ENV, "MPLCONFIGDIR": str(cwd / "mpl")}, timeout=240,
                          **_unprivileged())
    assert done.returncode == 0, done.stderr
    codes = [int(code) for code in done.stdout.split()]
    assert len(codes) == len(commands), done.stderr
    return [subprocess.CompletedProcess(argv, code, (cwd / "logs" / f"{i}.out").read_text(),
                                        (cwd / "logs" / f"{i}.err").read_text())
            for i, (argv, code) in enumerate(zip(commands, codes, strict=True))]


def test_read_only_store_and_directory(world_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A store in a directory nobody may write: replay says so in one line, events/wheel/report read it."""
    folder = world_dir / "ro"
    folder.mkdir()
    store = folder / "events.db"
    window = ["--start", "6.8", "--end", "9"]  # the squeal from 7.2 s
    assert main(["replay", str(DEMO), *window, "--no-zenoh", "--store", str(store)]) == 0
    capsys.readouterr()
    out = world_dir / "out"
    out.mkdir()
    out.chmod(0o777)
    store.chmod(0o444)
    folder.chmod(0o555)
    replay, events, wheel, report = _as_user(
        ["replay", str(DEMO), *window, "--no-zenoh", "--store", str(store)],
        ["events", "--json", "--store", str(store)], ["wheel", "list", "--store", str(store)],
        ["report", "--out", str(out / "report"), "--store", str(store)], cwd=world_dir)
    assert replay.returncode == 2 and "Traceback" not in replay.stderr
    (line,) = errors_of(replay.stderr)
    assert str(store) in line and "read-only" in line
    assert events.returncode == 0, events.stderr
    assert [e["kind"] for e in json.loads(events.stdout) if e["kind"] == "squeal"]
    assert wheel.returncode == 0 and "front" in wheel.stdout, wheel.stderr
    assert report.returncode == 0, report.stderr
    assert (out / "report" / "index.html").exists()
    assert sorted(p.name for p in folder.iterdir()) == ["events.db"]  # nothing was written beside it


def test_read_only_store_opened_for_reading_refuses_writes_in_one_line(world_dir: Path) -> None:
    folder = world_dir / "ro"
    folder.mkdir()
    with EventStore(folder / "events.db") as store:
        store.begin_recording("r", "x.mcap", "v")  # left 'running' by a process that is gone
        store._db.execute("UPDATE recordings SET pid = 2147483646")
    folder.chmod(0o555)
    code = ("from squealguard.service.store import EventStore, StoreError\n"
            f"s = EventStore({str(folder / 'events.db')!r}, create=False)\n"
            "print(s.read_only, [r.status for r in s.recordings()], [r.recording_id for r in s.interrupted])\n"
            "try:\n    s.begin_recording('q', 'y', 'v')\nexcept StoreError as e:\n    print('ERR', e)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=world_dir, env=ENV,
                          timeout=60, **_unprivileged())
    assert done.returncode == 0, done.stderr
    first, second = done.stdout.splitlines()
    if _unprivileged() or not os.access(folder, os.W_OK):
        assert first == "True ['interrupted'] ['r']"  # said, not written
        assert second.startswith("ERR ") and "read-only" in second


def test_a_new_store_created_by_two_writers_at_once(tmp_path: Path) -> None:
    """The creation race: the second writer waits for the first's schema instead of refusing the file."""
    for i in range(12):
        path = tmp_path / f"race{i}.db"
        barrier = threading.Barrier(2)
        failures: list[BaseException] = []

        def create(path: Path = path, barrier: threading.Barrier = barrier, failures: list = failures) -> None:
            barrier.wait()
            try:
                EventStore(path).close()
            except BaseException as exc:
                failures.append(exc)

        threads = [threading.Thread(target=create) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not failures, failures
    # the moment a concurrent writer sees: a WAL header, no tables yet
    path = tmp_path / "half.db"
    db = sqlite3.connect(path)
    db.execute("PRAGMA journal_mode=WAL")
    db.close()
    with pytest.raises(StoreError, match="without tables, not an event store yet"):
        EventStore(path, create=False)  # a reader does not touch it
    with EventStore(path) as store:  # a writer completes it
        assert store.recordings() == []
    with EventStore(path, create=False) as store:
        assert store.wheels() == []


@pytest.fixture(scope="module")
def small_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("small") / "events.db"
    with EventStore(path) as store:
        store.begin_recording("rec", "a.mcap", VEHICLE)
        for i in range(3):
            store.write_event("rec", Event("squeal", "front", (10 + i) * NS, (11 + i) * NS, "front/caliper_accel",
                                           {"damage": 1e-4, "frequency_hz": 1700.0, "resonant": True}), "front")
        store.finish_recording("rec", partial=False)
    return path


@pytest.mark.parametrize("damage", ["substr(payload, 1, 25)", "'null'", "'[1, 2]'", "'{\"data\": 5}'",
                                    "replace(payload, '\"frequency_hz\": 1700.0', '\"frequency_hz\": NaN')"])
def test_damaged_stored_payloads_are_marked_with_a_warning(small_store: Path, tmp_path: Path, damage: str,
                                                           capsys: pytest.CaptureFixture[str],
                                                           caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "damaged.db"
    shutil.copy(small_store, path)
    db = sqlite3.connect(path)
    event_id = db.execute("SELECT event_id FROM events ORDER BY start_ns LIMIT 1").fetchone()[0]
    db.execute(f"UPDATE events SET payload = {damage} WHERE event_id = ?", (event_id,))
    db.commit()
    db.close()
    for argv in (["events"], ["events", "--json"], ["wheel", "show", "front", "--json"], ["wheel", "list", "--json"],
                 ["wheel", "show", "front"]):
        caplog.clear()
        code = main([*argv, "--store", str(path)])
        captured = capsys.readouterr()
        assert code == 0, (argv, captured.err)
        assert "Traceback" not in captured.err
        if argv[0] == "events" or argv[:2] == ["wheel", "show"]:
            assert f"event {event_id}: its stored payload is damaged" in caplog.text, argv
        if "--json" in argv:
            out = json.loads(captured.out, parse_constant=lambda name: pytest.fail(f"{name} in strict JSON"))
            if argv == ["events", "--json"]:
                assert len(out) == 3 and any(e.get("payload_damaged") for e in out)
            if argv[0] == "wheel" and argv[1] == "show":
                assert out["risk"]["squeal_events"] == 3  # the damaged one is still counted (its damage column)
                assert out["cumulative_damage"] == pytest.approx(3e-4)


@pytest.mark.parametrize(("change", "expected"), [
    ("UPDATE meta SET value = 'abc' WHERE key = 'schema_version'", "schema version 'abc' in its meta table is not a"),
    ("DELETE FROM meta", "no schema version in its meta table"),
    ("UPDATE meta SET value = '99' WHERE key = 'schema_version'", "schema version 99 is newer"),
])
def test_a_damaged_meta_table_is_one_line(small_store: Path, tmp_path: Path, change: str, expected: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "meta.db"
    shutil.copy(small_store, path)
    db = sqlite3.connect(path)
    db.execute(change)
    db.commit()
    db.close()
    before = path.read_bytes()
    for argv in (["events"], ["replay", str(DEMO), "--end", "1", "--no-zenoh"]):
        line = one_error(capsys, main([*argv, "--store", str(path)]))
        assert str(path) in line and expected in line
    assert path.read_bytes() == before


def test_a_malformed_store_is_one_line_suggesting_recover(small_store: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "flipped.db"
    shutil.copy(small_store, path)
    db = sqlite3.connect(path)
    page_size = db.execute("PRAGMA page_size").fetchone()[0]
    root = db.execute("SELECT rootpage FROM sqlite_master WHERE name = 'events'").fetchone()[0]
    db.close()
    data = bytearray(path.read_bytes())
    offset = (root - 1) * page_size
    data[offset:offset + 12] = b"\xff" * 12  # the events table's b-tree page header
    path.write_bytes(bytes(data))
    line = one_error(capsys, main(["events", "--store", str(path)]))
    assert str(path) in line and "damaged" in line and f"sqlite3 {path} .recover" in line


def test_absurd_times_are_not_stored(tmp_path: Path) -> None:
    with EventStore(tmp_path / "t.db") as store:
        store.begin_recording("r", "x", "v")
        assert store.identify_drive("r", 2**64 - 1, 2**64) is None  # no OverflowError
        assert store.recording("r").start_ns is None
        store.write_recording_stats("r", {"front": ("front", 1)}, float("nan"), 2**64 - 1)
        assert store.recording_stats()[0]["start_ns"] is None
        with pytest.raises(StoreError, match="absurd start time"):
            store.write_event("r", Event("squeal", "front", 2**64 - 1, None, "front/caliper_accel"), "front")


# -- kills and signals -----------------------------------------------------------------------------

def start(*args: str, stdout: Any = subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "squealguard", *args], stdout=stdout, stderr=subprocess.PIPE,
                            env=ENV, cwd=ROOT, start_new_session=True, text=True)


def stored_squeal(store: Path) -> int:
    if not store.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=1.0) as db:
            return int(db.execute("SELECT COUNT(*) FROM events WHERE kind = 'squeal'").fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def kill(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)


@pytest.mark.parametrize(("signum", "detail"), [(signal.SIGINT, "interrupted by the user (Ctrl-C)"),
                                                (signal.SIGTERM, "stopped by SIGTERM")])
def test_replay_stopped_by_a_signal_is_interrupted_and_a_rerun_counts_once(
        tmp_path: Path, signum: int, detail: str, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "events.db"
    window = ["--start", "6.8", "--end", "12"]  # the squeal starts at 7.2 s: stored ~0.5 s after the start
    process = start("replay", str(DEMO), *window, "--realtime", "--no-zenoh", "--store", str(store))
    try:
        assert wait_for(lambda: stored_squeal(store) >= 1, timeout=40, interval=0.05), "no squeal stored"
        assert process.poll() is None
        process.send_signal(signum)
        code = process.wait(timeout=30)
        stderr = process.stderr.read()
    finally:
        kill(process)
    assert code == 1 and "Traceback" not in stderr, stderr
    rid = f"{recording_fingerprint(DEMO, VEHICLE)}@6.8-12"
    with EventStore(store, create=False) as opened:
        row = opened.recording(rid)
        assert row.status == "interrupted" and row.detail == detail and row.finished_utc is not None
        squeal = [e for e in opened.events() if e["kind"] == "squeal"]
        assert squeal and all(e["end_ns"] is None for e in squeal)  # open, never closed at the stop
        assert opened.wheel_damage("front") == 0.0
    if signum == signal.SIGINT:
        assert main(["replay", str(DEMO), *window, "--json", "--no-zenoh", "--store", str(store)]) == 0
        rerun = json.loads(capsys.readouterr().out)
        with EventStore(store, create=False) as opened:
            assert [r.status for r in opened.recordings()] == ["complete"]
            closed = [e for e in opened.events() if e["kind"] == "squeal"]
            assert all(e["end_ns"] is not None for e in closed)
            assert opened.wheel_damage("front") == pytest.approx(rerun["wheels"]["front"]["cumulative_damage"])
            assert len(closed) == rerun["summary"]["squeal_events"]


@pytest.fixture(scope="module")
def short_blf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 5 s simulated drive (a resonant squeal from 0.5 to 3.5 s) as BLF, its wheel description beside it."""
    folder = tmp_path_factory.mktemp("short-blf")
    from tests.support.simulate import SHORT_SCENARIO

    scenario = folder / "short.toml"
    text = SHORT_SCENARIO.replace("duration_s = 9.0", "duration_s = 5.0").replace("start_s = 1.0", "start_s = 0.5")
    scenario.write_text(text, encoding="utf-8")
    blf = folder / "drive.blf"
    assert main(["simulate", "--scenario", str(scenario), "--out", str(blf)]) == 0
    return blf


def monitor(blf: Path, store: Path, *extra: str) -> subprocess.Popen:
    return start("monitor", "--play", str(blf), "--channel", f"sgfault-{os.getpid()}-{time.monotonic_ns()}",
                 "--no-zenoh", "--store", str(store), *extra)


def test_monitor_killed_or_terminated_mid_run_keeps_the_store_consistent(short_blf: Path, tmp_path: Path) -> None:
    store = tmp_path / "events.db"
    killed = monitor(short_blf, store)
    try:
        assert wait_for(lambda: stored_squeal(store) >= 1, timeout=40, interval=0.05), "no squeal stored"
        os.killpg(killed.pid, signal.SIGKILL)
        assert killed.wait(timeout=10) == -signal.SIGKILL
    finally:
        kill(killed)
    terminated = monitor(short_blf, store)
    try:
        assert wait_for(lambda: stored_squeal(store) >= 2, timeout=40, interval=0.05), "no squeal stored"
        terminated.send_signal(signal.SIGTERM)
        code = terminated.wait(timeout=30)
        stderr = terminated.stderr.read()
    finally:
        kill(terminated)
    assert code == 0 and "Traceback" not in stderr, stderr
    consistent(store).close()
    with EventStore(store, create=False) as opened:
        first, second = opened.recordings()
        assert first.status == "interrupted" and "killed or crashed" in first.detail
        assert second.status == "partial" and second.detail == "stopped by SIGTERM"
        events = opened.events()
        assert len({e["event_id"] for e in events}) == len(events)
        by_run = {r: [e for e in events if e["recording_id"] == r] for r in (first.recording_id, second.recording_id)}
        assert any(e["end_ns"] is None for e in by_run[first.recording_id])  # the killed run's squeal: open
        assert all(e["end_ns"] is not None for e in by_run[second.recording_id])  # a live stop ends it there
        counted = sum(e["data"]["damage"] or 0.0 for e in events if e["kind"] == "squeal" and e["end_ns"])
        (wheel_id,) = {e["wheel_id"] for e in events}
        assert opened.wheel_damage(wheel_id) == pytest.approx(counted)  # each closed event once


def test_monitor_with_a_log_that_breaks_off_exits_1_and_the_store_says_partial(
        short_blf: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A candump log whose lines turn to garbage after 0.3 s: not a run that idles out 'complete' with exit 0."""
    import can

    log = tmp_path / "broken.log"
    with can.LogReader(str(short_blf)) as reader, can.Logger(str(log)) as writer:
        first = None
        for message in reader:
            first = message.timestamp if first is None else first
            if message.timestamp - first > 0.3:
                break
            writer.on_message_received(message)
    with log.open("a") as handle:
        handle.write("(1700000000.000000) this is not a candump line\n" * 3)
    store = tmp_path / "events.db"
    code = main(["monitor", "--play", str(log), "--channel", f"sgbroken-{os.getpid()}", "--no-zenoh", "--store",
                 str(store), "--idle-timeout", "1"])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert code == 1, captured.out + captured.err
    with EventStore(store, create=False) as opened:
        (row,) = opened.recordings()
        assert row.status == "partial" and row.detail
    with pytest.raises(SystemExit) as usage:
        main(["monitor", "--play", str(short_blf), "--speed", "0", "--no-zenoh"])
    assert "--speed" in one_error(capsys, int(usage.value.code))


def test_two_replays_of_different_recordings_into_one_store_at_once(tmp_path: Path) -> None:
    store = tmp_path / "events.db"
    outs = [tmp_path / "a.json", tmp_path / "b.json"]
    windows = [["--start", "6", "--end", "14"], ["--start", "20", "--end", "28"]]
    processes = [start("replay", str(DEMO), *w, "--json", "--no-zenoh", "--store", str(store), stdout=o.open("w"))
                 for w, o in zip(windows, outs, strict=True)]
    try:
        codes = [p.wait(timeout=180) for p in processes]
        errs = [p.stderr.read() for p in processes]
    finally:
        for p in processes:
            kill(p)
    assert codes == [0, 0], errs
    summaries = [json.loads(o.read_text()) for o in outs]
    with EventStore(store, create=False) as opened:
        assert sorted(r.status for r in opened.recordings()) == ["complete", "complete"]
        stored = {e["event_id"] for e in opened.events()}
    wanted = {e["event_id"] for s in summaries for e in s["events"]}
    assert wanted and stored == wanted  # nothing lost, nothing mixed up
    consistent(store).close()


# -- Zenoh router gone and back ----------------------------------------------------------------------

def test_zenoh_router_restarted_mid_replay(tmp_path: Path) -> None:
    """The router goes away after the first event and comes back on the same port: the store keeps every
    event, the viewer gets them once the link is back (from the sink's backlog), or the summary says how many
    were not delivered."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = open_router(port)
    viewer = zenoh_client(endpoint)
    received = Collector()
    subscriber = viewer.declare_subscriber("squealguard/**", received)
    store, out = tmp_path / "events.db", tmp_path / "out.json"
    # the squeal opens at 7.2 s and closes at the window's end: one event before the restart, one after it
    process = start("replay", str(DEMO), "--start", "6", "--end", "11", "--realtime", "--json", "--store", str(store),
                    "--zenoh-connect", endpoint, stdout=out.open("w"))
    try:
        assert wait_for(lambda: received.event_ids(), timeout=40, interval=0.02), "no event through the router"
        router.close()
        time.sleep(1.0)
        router = open_router(port)
        code = process.wait(timeout=60)
        stderr = process.stderr.read()
        with EventStore(store, create=False) as opened:
            stored = {e["event_id"] for e in opened.events()}
        summary = json.loads(out.read_text())
        health = summary["sinks"]["zenoh"]
        wait_for(lambda: stored <= received.event_ids(), timeout=10)
    finally:
        kill(process)
        subscriber.undeclare()
        viewer.close()
        router.close()
    assert code == 0 and "Traceback" not in stderr, stderr
    assert summary["partial"] is False
    assert stored == {e["event_id"] for e in summary["events"]}  # every closed event is in the store
    missing = stored - received.event_ids()
    if missing:  # not delivered: then the run must say so
        assert health["backlog"] + health.get("dropped_while_offline", 0) >= len(missing)
        assert "not delivered" in stderr
    else:
        assert health["backlog"] == 0


def zenoh_client(endpoint: str) -> Any:
    import zenoh

    return zenoh.open(loopback_config("client", connect=[endpoint]))


# -- options -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["replay", str(DEMO), "--start", "nan"], ["replay", str(DEMO), "--end", "inf"],
    ["replay", str(DEMO), "--start", "1e300"], ["replay", str(DEMO), "--end=-inf"],
    ["replay", str(DEMO), "--start=-1"], ["inspect", str(DEMO), "--start", "nan"],
    ["inspect", str(DEMO), "--start", "inf"], ["events", "--since", "1e300"], ["events", "--since", "inf"],
    ["events", "--since", "nan"], ["events", "--since", "9999-01-01T00:00:00"],
    ["monitor", "--play", str(ROOT / "recordings" / "demo.blf"), "--speed", "nan"],
    ["monitor", "--duration", "-1"],
])
def test_odd_option_values_are_one_line_usage_errors(argv: list[str], small_store: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    extra = ["--store", str(small_store)] if argv[0] == "events" else []
    try:
        code = main([*argv, *extra])
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code or 0)
    line = one_error(capsys, code)
    assert argv[-1].split("=")[-1] in line or "--since" in line


def test_report_out_an_existing_file_is_one_line(small_store: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    existing = tmp_path / "report.html"
    existing.write_text("mine")
    line = one_error(capsys, main(["report", "--out", str(existing), "--store", str(small_store)]))
    assert str(existing) in line and "not a directory" in line
    assert existing.read_text() == "mine"


def test_windows_with_open_ends_are_spelled_without_none(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "events.db"
    rid = recording_fingerprint(DEMO, VEHICLE)
    assert main(["replay", str(DEMO), "--end", "2", "--json", "--no-zenoh", "--store", str(store)]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["recording_id"] == f"{rid}@0-2"
    # a store written before: its run under the old spelling is taken over, not counted a second time
    with EventStore(store) as opened:
        opened.adopt_recording_id(f"{rid}@0-2", f"{rid}@None-2.0")
        assert [r.recording_id for r in opened.recordings()] == [f"{rid}@None-2.0"]
    assert main(["replay", str(DEMO), "--end", "2", "--json", "--no-zenoh", "--store", str(store)]) in (0, 1)
    capsys.readouterr()
    with EventStore(store) as opened:
        assert [r.recording_id for r in opened.recordings()] == [f"{rid}@0-2"]
    assert main(["replay", str(DEMO), "--start", "58.5", "--json", "--no-zenoh", "--store", str(store)]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["recording_id"] == f"{rid}@58.5-end"


def test_inspect_counts_issue_times_from_the_drive_start(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    data = DEMO.read_bytes()
    cut.write_bytes(data[: len(data) // 3])  # truncated: an issue with the time of the cut
    code = main(["inspect", str(cut)])
    out = capsys.readouterr().out
    assert code == 1
    issues = out.split("issues (times in s from the start):", 1)[1]
    assert "t=17" not in issues  # no epoch seconds
