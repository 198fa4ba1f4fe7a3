"""The service end to end: ``squealguard replay`` of the demo drive in a subprocess.

One replay of ``recordings/demo.mcap`` publishes on Zenoh (a separate session in this test
subscribes, queries the state and watches the liveliness token while it runs) and saves an
.rrd; the tests compare what arrived and what was saved with the event store and the
recording's ground truth. Then the JSON object of ``replay --json``, the exit codes and the
``events`` / ``wheel`` commands. Real processes and sessions on 127.0.0.1 only, no mocks.
"""

from __future__ import annotations

import os

os.environ["RERUN_TELEMETRY_ENABLED"] = "false"

import json
import re
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh
from rerun.chunk import RrdReader
from squealguard.ingest.mcap_source import McapSource
from squealguard.ingest.schema import GROUND_TRUTH_ATTACHMENT

from squealguard.cli.main import main as cli_main
from squealguard.service.identity import recording_id
from squealguard.service.store import EventStore, fingerprint
from squealguard.sinks.rerun import rerun_command
from tests.support.zenoh import ROOT, Collector, free_port, loopback_config, wait_for

DEMO = ROOT / "recordings" / "demo.mcap"
VEHICLE = "sim-bicycle-01"
ENV = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}
NS = 1_000_000_000

#: Every key of the ``replay --json`` object (docs/service.md documents each one).
REPLAY_KEYS = {"schema", "schema_version", "recording", "recording_id", "vehicle", "recording_start_ns", "store",
               "partial", "detail", "data_seconds", "wall_seconds", "realtime_factor", "summary", "wheels", "events",
               "sinks", "sink_errors", "input", "complete", "no_data_reason", "unknowns", "same_drive"}
SUMMARY_KEYS = {"squeal_events", "resonance_alarms", "hub_mode_drift_events", "max_twist_rad", "damage_this_run",
                "damage_this_run_known_part", "damage_unknown_reason"}
WHEEL_KEYS = {"wheel_id", "squeal_events", "resonance_alarms", "max_twist_rad", "damage_this_run",
              "cumulative_damage", "risk_level", "hub_mode", "hub_mode_twin_hz", "brake_applications",
              # unknown is not zero (docs/unknowns.md): each value that can be unknown has its reason
              "squeal_unknown_reason", "damage_known", "damage_this_run_known_part", "damage_unknown_events",
              "damage_unknown_reason", "cumulative_damage_known_part", "cumulative_damage_unknown_events",
              "cumulative_damage_unknown_reason", "risk_rule", "risk_unknown_reason", "risk",
              "virtual_sensor_drift"}  # null without a calibration (docs/sensors.md)
EVENT_KEYS = {"event_id", "kind", "wheel", "channel", "start_ns", "end_ns", "start_s", "end_s", "degraded",
              "provenance", "data", "frequency_hz", "resonant", "twist_amplitude_rad", "damage"}
INPUT_KEYS = {"issues", "partial", "gaps", "lost_frames", "format", "frames", "error_frames", "crc_errors",
              "length_errors", "unknown_ids", "issue_counts", "problems", "gap_spans", "bus_errors", "no_data_reason"}
ENVELOPE_KEYS = {"schema", "schema_version", "topic", "vehicle", "wheel", "wheel_id", "run_id", "emitted_ns",
                 "published_ns", "from_backlog", "event"}
STORE_EXTRAS = ("recording_id", "recording_status", "wheel_id")


# ---------------------------------------------------------------------------------------------
# helpers


def viewer_config(port: int) -> zenoh.Config:
    """A peer that dials the monitor's listen endpoint, retrying every 20 ms until it is up."""
    return loopback_config("peer", connect=[f"tcp/127.0.0.1:{port}"],
                           extra={"connect/retry": {"period_init_ms": 20, "period_max_ms": 100,
                                                    "period_increase_factor": 1.0}})


def squealguard(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "squealguard", *args], capture_output=True, text=True, env=ENV,
                          timeout=timeout, cwd=ROOT)


def stored_events(store: Path) -> list[dict[str, Any]]:
    with EventStore(store, create=False) as opened:
        return opened.events()


def without_store_extras(event: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in event.items() if k not in STORE_EXTRAS}


@dataclass
class Entity:
    rows: int = 0
    texts: list[str] = field(default_factory=list)


def read_rrd(path: Path) -> dict[str, Entity]:
    """Entity path → number of temporal rows and its TextLog lines (rerun 0.41: rerun.chunk)."""
    out: dict[str, Entity] = defaultdict(Entity)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.is_static or "time" not in batch.schema.names:
            continue
        entity = out[chunk.entity_path]
        entity.rows += batch.num_rows
        if "TextLog:text" in batch.schema.names:
            entity.texts.extend(row[0] for row in batch.column("TextLog:text").to_pylist() if row)
    return dict(out)


def ground_truth() -> dict[str, Any]:
    data = McapSource(DEMO).attachment(GROUND_TRUTH_ATTACHMENT)
    assert data is not None, "the demo recording carries its ground truth"
    return json.loads(data)


# ---------------------------------------------------------------------------------------------
# one replay of the demo drive, watched on Zenoh and saved to .rrd


@dataclass
class DemoRun:
    returncode: int
    stderr: str
    summary: dict[str, Any]
    store: Path
    rrd: Path
    received: list[tuple[str, dict[str, Any], str]]
    states: list[dict[str, Any]]
    wheel_states: list[dict[str, Any]]
    tokens: set[str]
    wall_s: float


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    folder = tmp_path_factory.mktemp("replay")
    store, rrd, out, err = (folder / name for name in ("events.db", "demo.rrd", "out.json", "err.txt"))
    port = free_port()
    received = Collector()
    states: list[dict[str, Any]] = []
    wheel_states: list[dict[str, Any]] = []
    tokens: set[str] = set()
    session = zenoh.open(viewer_config(port))  # first: it dials until the monitor listens
    process = None
    try:
        subscriber = session.declare_subscriber("squealguard/**", received)
        started = time.monotonic()
        with out.open("w") as stdout, err.open("w") as stderr:
            process = subprocess.Popen(
                [sys.executable, "-m", "squealguard", "replay", str(DEMO), "--json", "--store", str(store),
                 "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--rerun", "save", str(rrd)],
                stdout=stdout, stderr=stderr, env=ENV, cwd=ROOT, start_new_session=True)
            deadline = started + 120
            while process.poll() is None and time.monotonic() < deadline:
                for reply in session.get(f"squealguard/{VEHICLE}/state", timeout=0.5):
                    if reply.ok is not None:
                        states.append(json.loads(reply.ok.payload.to_string()))
                for reply in session.get(f"squealguard/{VEHICLE}/front/state", timeout=0.5):
                    if reply.ok is not None:
                        wheel_states.append(json.loads(reply.ok.payload.to_string()))
                for reply in session.liveliness().get("squealguard/*/monitor/*", timeout=0.5):
                    if reply.ok is not None:
                        tokens.add(str(reply.ok.key_expr))
                time.sleep(0.02)
            returncode = process.wait(timeout=max(1.0, deadline - time.monotonic()))
        wall_s = time.monotonic() - started

        def finished() -> bool:
            return any(key.endswith("/status") and p["status"].get("status") == "finished"
                       for key, p, _ in received.snapshot())

        wait_for(finished, timeout=5.0)
        subscriber.undeclare()
    finally:
        if process is not None and process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
        session.close()
    summary = json.loads(out.read_text()) if out.read_text().strip() else {}
    print(f"replay of the demo with Zenoh and Rerun: {wall_s:.1f} s wall (process), "
          f"{summary.get('wall_seconds', float('nan')):.2f} s pipeline, {len(received.snapshot())} samples, "
          f"{len(states)} state replies")
    return DemoRun(returncode, err.read_text(), summary, store, rrd, received.snapshot(), states, wheel_states,
                   tokens, wall_s)


# ---------------------------------------------------------------------------------------------
# the JSON object and the store


def test_replay_exits_0_with_the_documented_json_object(demo: DemoRun) -> None:
    assert demo.returncode == 0, demo.stderr
    assert "Traceback" not in demo.stderr
    s = demo.summary
    assert set(s) == REPLAY_KEYS
    assert s["schema"] == "squealguard.replay" and s["schema_version"] == 1
    # the recording's id: its content and its vehicle (docs/identity.md)
    assert s["recording"] == str(DEMO) and s["recording_id"] == recording_id(fingerprint(DEMO), VEHICLE)
    assert s["vehicle"] == VEHICLE and s["store"] == str(demo.store)
    assert s["partial"] is False and s["detail"] is None
    assert s["data_seconds"] == pytest.approx(58.0, abs=0.1)
    assert s["realtime_factor"] == pytest.approx(s["data_seconds"] / s["wall_seconds"])
    assert set(s["summary"]) == SUMMARY_KEYS
    assert set(s["input"]) == INPUT_KEYS
    assert {k: s["input"][k] for k in ("issues", "partial", "gaps", "lost_frames")} == {
        "issues": [], "partial": False, "gaps": 1, "lost_frames": 0}  # the hub dropout
    (dropout,) = s["input"]["gap_spans"]
    assert dropout["channel"] == "front/hub_accel" and 0 < dropout["start_s"] < s["data_seconds"]
    assert s["complete"] is True and s["no_data_reason"] is None and s["unknowns"] == []
    assert set(s["wheels"]) == {"front"} and set(s["wheels"]["front"]) == WHEEL_KEYS
    assert s["sinks"]["zenoh"]["link"] == "connected" and s["sinks"]["zenoh"]["errors"] == 0
    assert s["sinks"]["rerun"]["errors"] == 0
    json.dumps(s, allow_nan=False)

    squeal = [e for e in s["events"] if e["kind"] == "squeal"]
    assert squeal
    for event in s["events"]:
        assert set(event) == EVENT_KEYS
        assert event["end_ns"] is not None and event["end_ns"] > event["start_ns"]
        assert event["frequency_hz"] == event["data"]["frequency_hz"]
    for event in squeal:
        d = event["data"]
        assert 500 < event["frequency_hz"] < 10_000
        assert isinstance(event["resonant"], bool) and event["resonant"] == d["resonant"]
        assert event["twist_amplitude_rad"] == d["twist_measured_rad"] > 0  # the demo has a hub accelerometer
        assert event["damage"] == d["damage"] >= 0
    total = s["summary"]
    assert total["squeal_events"] == len(squeal) == s["wheels"]["front"]["squeal_events"]
    assert total["resonance_alarms"] == sum(e["resonant"] for e in squeal)
    assert total["max_twist_rad"] == max(e["twist_amplitude_rad"] for e in squeal)
    assert total["damage_this_run"] == pytest.approx(sum(e["damage"] for e in squeal), rel=1e-12)
    front = s["wheels"]["front"]
    assert front["cumulative_damage"] == pytest.approx(total["damage_this_run"], rel=1e-12)  # a fresh store
    assert front["hub_mode_twin_hz"] == pytest.approx(1596, abs=5)  # with spoke inertia

    stored = stored_events(demo.store)
    assert sorted(e["event_id"] for e in stored) == sorted(e["event_id"] for e in s["events"])
    by_id = {e["event_id"]: e for e in s["events"]}
    for event in stored:
        assert event["recording_status"] == "complete" and event["recording_id"] == s["recording_id"]
        mine = {k: v for k, v in by_id[event["event_id"]].items() if k not in EVENT_KEYS - set(event)}
        assert without_store_extras(event) == mine


def test_replay_finds_the_simulated_squeal(demo: DemoRun) -> None:
    """Every squeal of the ground truth is found once, at its time and frequency, with its resonance flag."""
    truth = ground_truth()["squeal_events"]
    found = [e for e in demo.summary["events"] if e["kind"] == "squeal"]
    assert len(found) == len(truth) == 4
    for true, event in zip(truth, found, strict=True):
        assert event["start_ns"] < true["end_ns"] and true["start_ns"] < event["end_ns"]
        assert abs(event["start_ns"] - true["start_ns"]) < 0.3 * NS
        assert event["frequency_hz"] == pytest.approx(true["peak_frequency_hz"], rel=0.02)
        assert event["resonant"] == true["resonant"]


# ---------------------------------------------------------------------------------------------
# Zenoh


def test_zenoh_subscriber_receives_every_stored_event(demo: DemoRun) -> None:
    assert demo.returncode == 0, demo.stderr
    run_id = demo.summary["recording_id"]
    stored = {e["event_id"]: e for e in stored_events(demo.store)}
    copies: dict[str, list[tuple[str, dict[str, Any]]]] = defaultdict(list)
    for key, payload, encoding in demo.received:
        if key.endswith("/status"):
            continue
        assert encoding == "application/json"
        assert set(payload) >= ENVELOPE_KEYS
        assert payload["schema"] == "squealguard.event" and payload["schema_version"] == 1
        assert key == f"squealguard/{VEHICLE}/{payload['wheel']}/{payload['topic']}"
        assert payload["vehicle"] == VEHICLE and payload["run_id"] == run_id and payload["wheel_id"] == "front"
        assert payload["published_ns"] >= payload["emitted_ns"]
        assert isinstance(payload["from_backlog"], bool)
        copies[payload["event"]["event_id"]].append((payload["topic"], payload))
    assert set(copies) == set(stored), "every stored event arrives, and nothing else"

    for event_id, event in stored.items():
        topics = [t for t, _ in copies[event_id]]
        final = [p for t, p in copies[event_id] if p["event"]["end_ns"] is not None]
        assert final, f"{event_id}: the closed event arrives"
        for payload in final:  # every copy of the closed event is the stored event
            assert payload["event"] == without_store_extras(event)
        if event["kind"] == "squeal":
            first = copies[event_id][0][1]
            assert first["topic"] == "squeal" and first["event"]["end_ns"] is None  # open when confirmed
            assert {"squeal", "twist", "damage"} <= set(topics)
            # each copy is judged on its own data: the open event on the frequency at confirmation (an alarm
            # at once), the closed one on its median; a sweeping squeal can differ between the two
            resonant_copies = [p for t, p in copies[event_id] if t == "squeal" and p["event"]["data"]["resonant"]]
            assert ("resonance" in topics) == bool(resonant_copies)
            assert bool(final[0]["event"]["data"]["resonant"]) == bool(event["data"]["resonant"])
            damage = next(p for t, p in copies[event_id] if t == "damage")
            assert {k: damage["damage"][k] for k in ("increment", "wheel_damage_total")} == {
                "increment": event["data"]["damage"], "wheel_damage_total": event["data"]["wheel_damage_total"]}
            assert damage["damage"]["increment"] is not None  # the demo's damage is known
            # the wheel's risk (from the store, docs/risk.md); null only with its reason (docs/unknowns.md)
            assert damage["damage"]["risk_level"] in ("low", "elevated", "high", "critical") or \
                damage["damage"]["risk_level_unknown_reason"]
        else:
            assert set(topics) == {"hub_mode"}

    statuses = [p for k, p, _ in demo.received if k == f"squealguard/{VEHICLE}/status"]
    assert statuses and statuses[-1]["schema"] == "squealguard.status"
    final_status = statuses[-1]["status"]
    assert final_status["status"] == "finished" and final_status["partial"] is False
    assert final_status["run_id"] == run_id and final_status["data_seconds"] == pytest.approx(58.0, abs=0.1)


def test_zenoh_state_queryable_and_liveliness_answer_while_it_runs(demo: DemoRun) -> None:
    run_id = demo.summary["recording_id"]
    assert demo.states, "the state queryable answered"
    for reply in demo.states:
        assert reply["schema"] == "squealguard.state" and reply["schema_version"] == 1
        assert reply["vehicle"] == VEHICLE and reply["run_id"] == run_id
        state = reply["state"]
        assert state["schema"] == "squealguard.state" and state["run_id"] == run_id and state["live"] is False
        assert state["status"] in ("starting", "running", "finished")
        assert set(state["wheels"]) == {"front"}
    last = demo.states[-1]["state"]["wheels"]["front"]
    assert last["wheel_id"] == "front" and last["hub_mode_twin_hz"] == pytest.approx(1596, abs=5)
    assert {"operating_point", "cumulative_damage", "damage_this_run", "latest_events", "open_events"} <= set(last)
    assert demo.wheel_states, "the wheel state queryable answered"
    assert all(r["wheel"] == "front" and r["wheel_id"] == "front" for r in demo.wheel_states)
    assert f"squealguard/{VEHICLE}/monitor/{run_id}" in demo.tokens


# ---------------------------------------------------------------------------------------------
# Rerun


def test_saved_rrd_holds_the_documented_entities(demo: DemoRun) -> None:
    assert demo.returncode == 0, demo.stderr
    (recording,) = RrdReader(demo.rrd).recordings()
    assert recording.application_id == "squealguard" and recording.recording_id == demo.summary["recording_id"]
    entities = read_rrd(demo.rrd)
    stored = stored_events(demo.store)
    squeal = [e for e in stored if e["kind"] == "squeal"]
    documented = ["/front/signals/hub_accel", "/front/signals/caliper_accel", "/front/raw/hub_accel",
                  "/front/raw/caliper_accel", "/front/operating_point/brake_pressure_bar",
                  "/front/operating_point/wheel_speed_kmh", "/front/operating_point/disc_temperature_c",
                  "/front/spectrogram", "/front/frequency/hub_rim", "/front/frequency/resonance_band",
                  "/front/frequency/markers/squeal", "/front/frequency/markers/resonance",
                  "/front/twist/track_mrad", "/front/twist/measured_mrad", "/front/twist/predicted_mrad",
                  "/front/damage/cumulative", "/front/damage/per_event", "/front/events", "/front/gaps", "/status"]
    missing = [p for p in documented if not entities.get(p, Entity()).rows]
    assert not missing, f"missing: {missing}; have {sorted(entities)}"
    assert not [p for p in entities if p.startswith("/__warnings")]

    tracks = sorted(p for p in entities if re.fullmatch(r"/front/frequency/squeal/\d+", p))
    assert tracks == [f"/front/frequency/squeal/{k}" for k in range(len(squeal))]
    # one text row per event the sink received: each squeal open and closed, the others once
    logged = {(p["event"]["event_id"], p["event"]["end_ns"] is None) for k, p, _ in demo.received
              if k.endswith(("/squeal", "/hub_mode"))}
    lines = entities["/front/events"].texts
    assert len(lines) == len(logged) == 2 * len(squeal) + len(stored) - len(squeal)
    assert sum("(open)" in line for line in lines) == len(squeal)
    # each text row is judged on its own copy's data (open: frequency at confirmation; closed: median)
    resonant_copies = {(p["event"]["event_id"], p["event"]["end_ns"] is None) for k, p, _ in demo.received
                       if k.endswith("/squeal") and p["event"]["data"].get("resonant")}
    assert sum("RESONANCE" in line for line in lines) == len(resonant_copies)
    assert {eid for eid, is_open in resonant_copies if not is_open} == {
        e["event_id"] for e in squeal if e["data"]["resonant"]}
    assert entities["/front/frequency/markers/squeal"].rows == len(squeal)
    assert entities["/front/twist/measured_mrad"].rows == len(squeal)
    assert entities["/front/damage/per_event"].rows == len(squeal)
    assert len(entities["/front/gaps"].texts) == demo.summary["input"]["gaps"]


def test_rrd_verify_passes(demo: DemoRun) -> None:
    result = subprocess.run([*rerun_command(), "rrd", "verify", str(demo.rrd)], capture_output=True, text=True,
                            env=ENV, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


# ---------------------------------------------------------------------------------------------
# events and wheel commands (in process: they only read the store)


def test_events_and_wheel_commands(demo: DemoRun, capsys: pytest.CaptureFixture[str]) -> None:
    store = str(demo.store)
    stored = stored_events(demo.store)
    assert cli_main(["events", "--json", "--store", store]) == 0
    assert json.loads(capsys.readouterr().out) == stored
    assert cli_main(["events", "--json", "--kind", "squeal", "--wheel", "front", "--store", store]) == 0
    squeal = json.loads(capsys.readouterr().out)
    assert squeal == [e for e in stored if e["kind"] == "squeal"]
    assert cli_main(["events", "--store", store]) == 0
    text = capsys.readouterr().out
    assert text.count("\n") == len(stored) + 1 and "squeal" in text and "hub_mode" in text

    assert cli_main(["wheel", "show", "front", "--json", "--store", store]) == 0
    show = json.loads(capsys.readouterr().out)
    total = sum(e["data"]["damage"] for e in squeal)
    assert show["wheel_id"] == "front" and show["cumulative_damage"] == pytest.approx(total, rel=1e-12)
    assert [h["start_ns"] for h in show["events"]] == [e["start_ns"] for e in squeal]
    assert show["events"][-1]["cumulative_damage"] == pytest.approx(total, rel=1e-12)
    assert cli_main(["wheel", "list", "--store", store]) == 0
    assert re.match(rf"front\s+risk [A-Z]+ cumulative damage {total:.3g} .*, {len(squeal)} squeal events",
                    capsys.readouterr().out)
    assert cli_main(["wheel", "show", "rear", "--store", store]) == 2
    assert "known wheels: front" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# exit codes


def test_partial_input_exits_1_and_keeps_what_was_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    damaged = tmp_path / "cut.mcap"
    data = DEMO.read_bytes()
    damaged.write_bytes(data[: len(data) * 6 // 10])  # the recorder died: no summary, last chunk cut
    store = tmp_path / "events.db"
    result = squealguard("replay", str(damaged), "--json", "--no-zenoh", "--store", str(store))
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads(result.stdout)
    assert set(summary) == REPLAY_KEYS
    assert summary["partial"] is True and summary["detail"] and summary["input"]["partial"] is True
    assert summary["input"]["issues"] and 20 < summary["data_seconds"] < 50
    assert summary["summary"]["squeal_events"] >= 1  # the resonant squeal at 7 s was read
    with EventStore(store, create=False) as opened:
        (row,) = opened.recordings()
        assert row.status == "partial" and row.detail == summary["detail"]
        assert sorted(e["event_id"] for e in opened.events()) == sorted(e["event_id"] for e in summary["events"])
    assert cli_main(["replay", str(damaged), "--no-zenoh", "--store", str(store)]) == 1  # the text summary
    text = capsys.readouterr().out
    assert "PARTIAL INPUT" in text and "input damaged:" in text


@pytest.mark.parametrize("args, message", [
    (["replay", "--start", "5", "--end", "2"], "--end (2 s) must be after --start (5 s)"),
    (["replay", "no/such/drive.mcap"], "no such file"),
    (["replay", "--no-zenoh", "--zenoh-listen", "tcp/127.0.0.1:7999"], "--no-zenoh cannot be combined"),
    (["replay", "--rerun", "save", "out.txt"], ".rrd"),
    (["replay", "--bogus-option"], "unrecognized arguments"),
    (["events", "--kind", "nonsense"], "invalid choice"),
])
def test_usage_errors_exit_2(args: list[str], message: str, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    argv = [*args, "--store", str(tmp_path / "events.db")]
    try:
        code = cli_main(argv)
    except SystemExit as exit_:  # argparse
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_sink_that_cannot_open_leaves_the_store_untouched(tmp_path: Path) -> None:
    """A usage error at start (the Zenoh port is taken) must not cost the store an earlier run's events."""
    store = tmp_path / "events.db"
    window = ["--start", "5", "--end", "25"]
    first = squealguard("replay", *window, "--no-zenoh", "--json", "--store", str(store))
    assert first.returncode == 0, first.stderr
    before = stored_events(store)
    assert before
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        again = squealguard("replay", *window, "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--store", str(store))
    assert again.returncode == 2 and "Address already in use" in again.stderr
    assert "Traceback" not in again.stderr
    with EventStore(store, create=False) as opened:
        assert opened.interrupted == []
        (row,) = opened.recordings()
        assert row.status == "complete"
        assert opened.events() == before
