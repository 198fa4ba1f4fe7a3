"""One risk definition (docs/risk.md): replay, report, ``wheel show`` and the Zenoh state agree; the rule's cases.

The agreement tests fill a store by a real ``replay`` (the shipped demo, and a simulated J2521 drive) with
the Zenoh sink on a loopback port; at the run's end, while the sink still answers, a second Zenoh session
queries the wheel's state key. Then ``report`` and ``wheel show``/``wheel list`` read the same store.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
import zenoh
from squealguard.detectors.events import Event
from squealguard.recordings import example_file
from squealguard.twin.fatigue import RISK_THRESHOLDS, SN_CURVE_NAMES, SNCurve, remaining_life, risk_rule

import squealguard.cli.replay as replay_command
import squealguard.service.report as report_module
from squealguard.cli.main import main
from squealguard.service.risk import risk_from_life, wheel_risk
from squealguard.service.store import EventStore
from squealguard.sinks.base import RunInfo, Sink
from squealguard.sinks.zenoh import key_chunk
from tests.support.zenoh import free_port, loopback_config, wait_for

NS = 1_000_000_000
T0 = 1_780_000_000 * NS


# -- agreement ----------------------------------------------------------------------------------------------------
class StateProbe(Sink):
    """Queries the Zenoh sink's per-wheel state keys when the run's final status comes (the sink runs before it)."""

    name = "state-probe"

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.replies: dict[str, dict[str, Any]] = {}
        self.run: RunInfo | None = None

    def open(self, run: RunInfo) -> None:
        self.run = run

    def on_status(self, status: Mapping[str, Any]) -> None:
        if status.get("status") != "finished" or self.run is None:
            return
        session = zenoh.open(loopback_config("peer", connect=[self.endpoint]))
        try:
            for wheel in self.run.wheels:
                key = f"squealguard/{key_chunk(self.run.vehicle)}/{key_chunk(wheel)}/state"

                def answered(key: str = key, wheel: str = wheel) -> bool:
                    for reply in session.get(key, timeout=2):
                        if reply.ok is not None:
                            self.replies[wheel] = json.loads(reply.ok.payload.to_string())
                    return wheel in self.replies

                assert wait_for(answered, timeout=10, interval=0.1), f"no state reply on {key}"
        finally:
            session.close()


def _replay_with_probe(recording: Path, store: Path) -> tuple[dict[str, Any], StateProbe]:
    port = free_port()
    probe = StateProbe(f"tcp/127.0.0.1:{port}")
    real_build_sinks = replay_command.build_sinks

    def build_sinks(args: Any, wheels: dict[str, Any]) -> list[Any]:
        return [*real_build_sinks(args, wheels), probe]

    with pytest.MonkeyPatch.context() as patch, _Stdout() as out:
        patch.setattr(replay_command, "build_sinks", build_sinks)
        code = main(["replay", str(recording), "--store", str(store), "--json",
                     "--zenoh-listen", f"tcp/127.0.0.1:{port}"])
    assert code == 0, out.text
    return json.loads(out.text), probe


class _Stdout:
    """Captures what ``main`` prints (a module-scoped fixture cannot use capsys)."""

    def __enter__(self) -> _Stdout:
        import contextlib
        import io

        self._buffer = io.StringIO()
        self._redirect = contextlib.redirect_stdout(self._buffer)
        self._redirect.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._redirect.__exit__(*exc)
        self.text = self._buffer.getvalue()


def _run_json(argv: list[str]) -> dict[str, Any]:
    with _Stdout() as out:
        assert main(argv) == 0
    return json.loads(out.text[out.text.index("{"):])


@pytest.fixture(scope="module", params=["demo", "j2521"])
def filled(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A store filled by one replay (the demo, or 120 s of the J2521 scenario), and what each output says."""
    root = tmp_path_factory.mktemp(f"risk-{request.param}")
    if request.param == "demo":
        recording = example_file("demo.mcap")
    else:  # the J2521 matrix's first squeal comes after 90 s
        recording = root / "j2521.mcap"
        with _Stdout():
            assert main(["simulate", "--scenario", "j2521", "--duration", "120", "--sample-rate", "25600",
                         "--out", str(recording)]) == 0
    store = root / "store.db"
    replayed, probe = _replay_with_probe(recording, store)
    (wheel, summary), = replayed["wheels"].items()
    wheel_id = summary["wheel_id"]
    with pytest.MonkeyPatch.context() as patch:  # the numbers only: charts drawn as empty files (matplotlib time)
        for name in ("occurrence_chart", "_class_chart", "history_chart", "resonance_chart", "damage_chart"):
            patch.setattr(report_module, name, lambda *args: Path(args[-1]).write_bytes(b""))
        report = _run_json(["report", "--store", str(store), "--out", str(root / "report"), "--json"])
    with (root / "report" / "wheels.csv").open(newline="", encoding="utf-8") as handle:
        csv_rows = {row["wheel_id"]: row for row in csv.DictReader(handle)}
    shown = _run_json(["wheel", "show", wheel_id, "--store", str(store), "--json"])
    listed = _run_json(["wheel", "list", "--store", str(store), "--json"])
    return {"scenario": request.param, "replay": replayed, "wheel": wheel, "wheel_id": wheel_id,
            "zenoh": probe.replies[wheel], "report": report, "csv": csv_rows[wheel_id], "show": shown,
            "list": {r["wheel_id"]: r for r in listed["wheels"]}}


def test_replay_report_wheel_show_and_zenoh_state_agree(filled: dict[str, Any]) -> None:
    wheel, wheel_id = filled["wheel"], filled["wheel_id"]
    risks = {
        "replay": filled["replay"]["wheels"][wheel]["risk"],
        "report": filled["report"]["summary"]["wheels"][wheel_id]["risk"],
        "wheel show": filled["show"]["risk"],
        "wheel list": filled["list"][wheel_id],
        "zenoh state": filled["zenoh"]["state"]["risk"],
    }
    first = risks["replay"]
    for name, risk in risks.items():
        assert risk == first, f"{name} disagrees with replay"
    csv_row = filled["csv"]
    assert float(csv_row["cumulative_damage"]) == first["cumulative_damage"]
    assert csv_row["risk_level"] == first["level"] and csv_row["risk_rule"] == first["rule"]
    life = first["remaining_life_squeal_h"]
    life_text = csv_row["remaining_life_squeal_h"]
    assert life_text == "" if life is None else float(life_text) == life
    assert filled["replay"]["wheels"][wheel]["risk_level"] == first["level"]
    assert filled["zenoh"]["wheel_id"] == wheel_id
    # the store's own numbers: the sum of the stored events' damage, over their squeal hours
    events = [e for e in filled["show"]["events"] if e["end_ns"] is not None]
    assert first["squeal_events"] == len(events) == filled["replay"]["summary"]["squeal_events"]
    assert first["cumulative_damage"] == pytest.approx(sum(e["damage"] for e in events), rel=1e-12)
    assert first["cumulative_damage"] == pytest.approx(filled["replay"]["wheels"][wheel]["damage_this_run"],
                                                       rel=1e-12)
    assert first["damage_known"] is True and first["level"] in ("low", "elevated", "high", "critical")


def test_the_demo_is_elevated_by_its_remaining_life_and_shows_its_sn_range(filled: dict[str, Any]) -> None:
    risk = filled["show"]["risk"]
    lo, hi = risk["damage_range"]
    assert set(risk["damage_by_sn_curve"]) == set(SN_CURVE_NAMES)
    assert lo <= risk["cumulative_damage"] <= hi and hi > 3 * lo  # the S–N assumptions matter
    assert risk["distance_km"] > 0 and risk["brake_applications"] > 0
    assert risk["remaining_life_km"] == pytest.approx(remaining_life(risk["cumulative_damage"],
                                                                     risk["damage_rate_per_km"]))
    if filled["scenario"] != "demo":
        return
    # 4 squeal events, 30 s in all; the resonant one does 1.13e-3 on the pulling spokes (issue 16: the static
    # braking stress, +14 MPa, in their Goodman mean; the demo retuned for the spoke-inertia hub–rim mode):
    # 0.134 per hour of squeal, 7.5 h left
    assert risk["squeal_events"] == 4 and risk["squeal_hours"] * 3600 == pytest.approx(29.9, abs=0.3)
    assert risk["cumulative_damage"] == pytest.approx(1.126e-3, rel=0.01)
    assert risk["remaining_life_squeal_h"] == pytest.approx(7.4, rel=0.02)
    assert risk["level"] == "elevated" and risk["rule"].startswith("ELEVATED: remaining life 7.")
    assert risk["rule"].endswith("h of squeal < 10 h")
    assert risk["level_by_sn_curve"]["en1993_cat50"] == "high" and risk["level_by_sn_curve"]["basquin_m7"] == "low"


def test_wheel_show_and_list_print_the_risk(filled: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> None:
    store = filled["replay"]["store"]
    rule = filled["show"]["risk"]["rule"]
    assert main(["wheel", "show", filled["wheel_id"], "--store", store]) == 0
    shown = capsys.readouterr().out
    assert f"risk {rule}" in shown and "S–N range" in shown and "remaining life at that rate" in shown
    assert main(["wheel", "list", "--store", store]) == 0
    assert rule in capsys.readouterr().out


# -- the rule -------------------------------------------------------------------------------------------------------
def squeal(index: int, damage: float | None, duration_s: float = 10.0, recording: str = "r1",
           by_curve: dict[str, float] | None = None, reason: str | None = None) -> dict[str, Any]:
    data: dict[str, Any] = {"damage": damage}
    if damage is not None:
        data["damage_by_sn_curve"] = by_curve or {name: damage for name in SN_CURVE_NAMES}
    else:
        data["damage_unknown_reason"] = reason or "no geometry"
    start = T0 + index * 100 * NS
    return {"event_id": f"e{index}", "kind": "squeal", "wheel_id": "w", "recording_id": recording,
            "start_ns": start, "end_ns": start + round(duration_s * NS), "data": data}


STATS = [{"recording_id": "r1", "wheel": "front", "wheel_id": "w", "brake_applications": 10, "data_seconds": 600.0,
          "start_ns": T0, "distance_km": 4.0}]


def test_unknown_damage_is_never_low() -> None:
    risk = risk_from_life("w", [squeal(0, 1e-6), squeal(1, None)], STATS)
    assert risk.level == "unknown" and risk.cumulative_damage is None and risk.damage_known == 1e-6
    assert risk.rule.startswith("UNKNOWN: damage unknown for 1 of 2 squeal events (no geometry)")
    out = risk.to_json()
    assert out["damage_known"] is False and out["damage_unknown_reasons"] == {"no geometry": 1}
    assert out["remaining_life_squeal_h"] is None and out["remaining_life_reason"] == "damage unknown"
    assert out["damage_range"] is None and set(out["level_by_sn_curve"].values()) == {"unknown"}
    assert "unknown" in risk.damage_text() and "low" not in risk.one_line().lower()


def test_unknown_damage_whose_known_part_already_reaches_a_level_says_at_least() -> None:
    risk = risk_from_life("w", [squeal(0, 0.4), squeal(1, None)], STATS)
    assert risk.level == "high" and risk.cumulative_damage is None
    assert risk.rule == "HIGH: cumulative damage at least 0.4 ≥ 0.3 (damage unknown for 1 of 2 squeal events " \
                        "(no geometry))"
    # known part 1e-3 over 20 s of squeal: remaining life at most 5.55 h < 10 h
    risk = risk_from_life("w", [squeal(0, 1e-3), squeal(1, None)], STATS)
    assert risk.level == "elevated" and "remaining life at most 5.55 h of squeal < 10 h" in risk.rule


def test_no_rate_means_no_remaining_life() -> None:
    quiet = risk_from_life("w", [], STATS)  # data, no squeal: nothing did damage, and there is no rate
    assert quiet.level == "low" and quiet.cumulative_damage == 0.0
    assert quiet.remaining_life_squeal_h is None and quiet.remaining_life_km is None
    assert quiet.remaining_life_reason == "no damage rate: no squeal stored"
    assert quiet.rule == "LOW: cumulative damage 0 < 0.01, no damage rate"
    harmless = risk_from_life("w", [squeal(0, 0.0)], STATS)
    assert harmless.remaining_life_squeal_h is None
    assert harmless.remaining_life_reason == "no damage rate: the squeal did no damage"
    nothing = risk_from_life("w", [], [])
    assert nothing.level == "unknown" and nothing.rule == "UNKNOWN: no data of this wheel in the store"
    assert nothing.cumulative_damage is None and nothing.remaining_life_squeal_h is None
    assert remaining_life(0.5, None) is None and remaining_life(0.5, 0.0) is None


def test_rates_and_remaining_life_follow_the_stored_life() -> None:
    risk = risk_from_life("w", [squeal(0, 1e-3, 18.0), squeal(1, 2e-3, 18.0)], STATS)
    assert risk.squeal_hours == pytest.approx(0.01)
    assert risk.damage_rate_per_squeal_h == pytest.approx(0.3)
    assert risk.damage_rate_per_km == pytest.approx(3e-3 / 4.0)
    assert risk.damage_rate_per_brake_application == pytest.approx(3e-4)
    assert risk.remaining_life_squeal_h == pytest.approx(0.997 / 0.3)
    assert risk.remaining_life_km == pytest.approx(0.997 / 7.5e-4)
    assert risk.remaining_life_brake_applications == pytest.approx(0.997 / 3e-4)
    assert risk.level == "elevated"  # 3.3 h of squeal < 10 h
    # a recording without its distance: no rate per km (never a rate from part of the distance)
    partial = [*STATS, {**STATS[0], "recording_id": "r2", "distance_km": None}]
    risk = risk_from_life("w", [squeal(0, 1e-3), squeal(1, 1e-3, recording="r2")], partial)
    assert risk.distance_km is None and risk.damage_rate_per_km is None and risk.remaining_life_km is None
    assert risk.brake_applications == 20


def test_sn_range_sums_each_curve_over_the_events() -> None:
    curves = [{"nominal": 1e-3, "basquin_m3": 3e-3, "basquin_m7": 4e-4, "en1993_cat50": 3e-2},
              {"nominal": 1e-4, "basquin_m3": 2e-4, "basquin_m7": 5e-5, "en1993_cat50": 1e-3}]
    risk = risk_from_life("w", [squeal(0, 1e-3, by_curve=curves[0]), squeal(1, 1e-4, by_curve=curves[1])], STATS)
    assert dict(risk.damage_by_sn_curve) == pytest.approx({"nominal": 1.1e-3, "basquin_m3": 3.2e-3,
                                                           "basquin_m7": 4.5e-4, "en1993_cat50": 3.1e-2})
    assert risk.damage_range == pytest.approx((4.5e-4, 3.1e-2))
    levels = dict(risk.level_by_sn_curve)  # in 20 s of squeal: nominal 5.0 h left, m = 7 12.3 h, EN 1993 0.18 h
    assert (levels["nominal"], levels["basquin_m7"], levels["en1993_cat50"]) == ("elevated", "low", "high")
    old = squeal(2, 1e-5)
    del old["data"]["damage_by_sn_curve"]  # stored before the alternatives were: no range, said so
    risk = risk_from_life("w", [squeal(0, 1e-3), old], STATS)
    assert risk.damage_range is None and "without their damage under the S–N alternatives" in risk.notes[0]


@pytest.mark.parametrize(("damage", "life_h", "level"), [
    (1.0, None, "critical"), (0.999, 0.5, "high"), (0.3, None, "high"), (0.299, 1.0, "elevated"),
    (0.0, 0.999, "high"), (0.01, None, "elevated"), (0.00999, 9.99, "elevated"), (0.00999, 10.0, "low"),
    (0.0, None, "low"),
])
def test_thresholds(damage: float, life_h: float | None, level: str) -> None:
    assert risk_rule(damage, life_h)[0] == level
    assert risk_rule(damage, life_h, unknown="1 of 1 squeal events (no geometry)")[0] == (
        "unknown" if level == "low" else level)


def test_threshold_table_is_the_documented_one(repo_root: Path) -> None:
    assert RISK_THRESHOLDS == (("critical", 1.0, 0.0), ("high", 0.3, 1.0), ("elevated", 0.01, 10.0))
    text = (repo_root / "docs" / "risk.md").read_text(encoding="utf-8")
    for level, damage, _ in RISK_THRESHOLDS:
        assert f"`{level}`" in text and f"| {damage:g} |" in text
    assert "| 10 h |" in text and "| 1 h |" in text


def test_en1993_analogue_is_category_50_for_threaded_rods() -> None:
    from squealguard.twin.fatigue import EN1993_CAT50, sn_alternatives

    # Δσ_C = 50 MPa at 2e6 cycles (amplitude 25 MPa), m = 3 above the constant-amplitude limit at 5e6 cycles
    assert EN1993_CAT50.cycles_to_failure(25e6) == pytest.approx(2e6, rel=0.01)
    assert EN1993_CAT50.cycles_to_failure(50e6) == pytest.approx(2e6 / 8, rel=0.01)
    curves = sn_alternatives(SNCurve())
    assert list(curves) == list(SN_CURVE_NAMES) and curves["nominal"] == SNCurve()
    assert (curves["basquin_m3"].slope, curves["basquin_m3"].slope_after_knee) == (3.0, 5.0)
    assert (curves["basquin_m7"].slope, curves["basquin_m7"].slope_after_knee) == (7.0, 13.0)
    hard = sn_alternatives(SNCurve(slope_after_knee=None))
    assert hard["basquin_m3"].slope_after_knee is None


def test_recording_stats_of_an_older_store_gain_distance_km(tmp_path: Path) -> None:
    import sqlite3

    from squealguard.service.store import EventStore

    path = tmp_path / "old.db"
    with EventStore(path) as store:
        store.begin_recording("r1", "drive.mcap", "bike")
    db = sqlite3.connect(path)  # the recording_stats table as stores before issue 13 had it
    db.executescript("DROP TABLE recording_stats; CREATE TABLE recording_stats (recording_id TEXT NOT NULL, "
                     "wheel TEXT NOT NULL, wheel_id TEXT, brake_applications INTEGER NOT NULL, data_seconds REAL, "
                     "start_ns INTEGER, PRIMARY KEY (recording_id, wheel)); "
                     "INSERT INTO recording_stats VALUES ('r1', 'front', 'w', 3, 60.0, 0);")
    db.close()
    with EventStore(path) as store:
        assert store.recording_stats()[0]["distance_km"] is None  # not recorded: no rate per km from it
        store.write_recording_stats("r1", {"front": ("w", 4)}, 61.0, 0, distance_km={"front": 0.5})
        assert store.recording_stats()[0]["distance_km"] == 0.5
        assert store.recording_stats()[0]["brake_applications"] == 4


# -- what the risk rests on (docs/sensors.md) ---------------------------------------------------------------------
def _sourced(index: int, damage: float | None, source: str) -> dict[str, Any]:
    event = squeal(index, damage)
    event["data"]["twist_source"] = source
    return event


def test_risk_from_predicted_twist_says_so_in_its_rule_life_and_json() -> None:
    calibrated = [_sourced(i, 0.05, "calibrated virtual sensor") for i in range(3)]
    risk = risk_from_life("w", calibrated, STATS)
    level = risk.level.upper()
    assert risk.level == "high" and risk.rule.startswith(f"{level} (predicted: calibrated virtual sensor): ")
    assert risk.life_text().endswith(" (predicted: calibrated virtual sensor)")
    assert f"risk {level} (predicted: calibrated virtual sensor)" in risk.one_line()
    state = risk.to_json()  # the Zenoh state's and every --json output's risk object
    assert state["basis"] == "predicted: calibrated virtual sensor"
    assert state["twist_sources"] == {"calibrated virtual sensor": 3}
    mixed = risk_from_life("w", [*calibrated[:1], _sourced(1, 1e-6, "hub accelerometer"),
                                 _sourced(2, 1e-6, "twin only (uncalibrated)")], STATS)
    assert mixed.basis == ("partly predicted: 1 of 3 events by the calibrated virtual sensor, 1 of 3 events by the "
                           "twin only (uncalibrated)")
    assert mixed.rule.startswith(f"{mixed.level.upper()} ({mixed.basis}): ")
    measured = risk_from_life("w", [_sourced(0, 1e-6, "hub accelerometer")], STATS)
    assert measured.basis is None and "(" not in measured.rule.split(":")[0]
    assert not measured.life_text().endswith(")")
    # unknown stays unknown, with what its known part rests on
    unknown = risk_from_life("w", [_sourced(0, 1e-6, "twin only (uncalibrated)"), squeal(1, None)], STATS)
    assert unknown.level == "unknown" and unknown.rule.startswith("UNKNOWN (predicted: twin only (uncalibrated)): ")


def test_the_stored_life_keeps_the_twist_sources_and_wheel_show_says_so(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "fleet.db"
    with EventStore(path) as store:
        store.begin_recording("r1", "fleet.mcap", "bike-7")
        for i, source in enumerate(["calibrated virtual sensor", "calibrated virtual sensor", "hub accelerometer"]):
            data = {"index": i, "frequency_hz": 1700.0, "damage": 0.03, "damage_by_sn_curve": {"nominal": 0.03},
                    "twist_source": source, "twist_measured_rad": 1e-3 if source == "hub accelerometer" else None}
            store.write_event("r1", Event("squeal", "front", T0 + i * 10 * NS, T0 + (i * 10 + 2) * NS, "c", data),
                              "bike-7/front")
        store.finish_recording("r1", partial=False)
        risk = wheel_risk(store, "bike-7/front")
    assert risk.twist_sources == (("calibrated virtual sensor", 2), ("hub accelerometer", 1))
    label = "(partly predicted: 2 of 3 events by the calibrated virtual sensor)"
    assert risk.rule.startswith(f"{risk.level.upper()} {label}: ")
    assert main(["wheel", "show", "bike-7/front", "--store", str(path)]) == 0
    shown = capsys.readouterr().out
    assert f"risk {risk.level.upper()} {label}" in shown
    assert "(partly predicted: 2 of 3 events by the calibrated virtual sensor)\n" in shown  # the life line too
