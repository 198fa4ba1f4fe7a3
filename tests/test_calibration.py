"""The calibrated virtual sensor (issue 16): learnt on one drive of a wheel, used on another without its hub.

The drives' caliper signal comes from the axial sensor model (tests/support/virtual_sensor.py).
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from squealguard.twin.calibration import CalibrationError, TransferCalibration, estimate_transfer

from squealguard.cli.main import main
from squealguard.cli.replay import format_summary
from squealguard.errors import InputError, UsageError
from squealguard.service.risk import risk_from_life
from squealguard.service.virtual_sensor import (
    TWIST_SOURCE_CALIBRATED,
    TWIST_SOURCE_TWIN,
    load_calibration,
)
from squealguard.service.wheel_config import load_monitor_config, wheel_config
from tests.support.virtual_sensor import run, simulate

#: The issue's aim: predicted twist within 25 % of the truth for every event.
TWIST_AIM_RELATIVE = 0.25


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A calibration learnt by the command line on one drive, and another drive of the same wheel."""
    directory = tmp_path_factory.mktemp("virtual_sensor")
    calibration_drive, _ = simulate("calibration", 31, directory)
    fleet_drive, truth = simulate("fleet", 32, directory)
    out = directory / "front.calibration.json"
    code = main(["wheel", "calibrate", str(calibration_drive), "--wheel", "front", "--out", str(out)])
    assert code == 0
    config = directory / "fleet.toml"
    config.write_text('[wheel.front.sensors.caliper]\nmount = "caliper"\ndirection = "axial"\n'
                      'calibration = "front.calibration.json"\n', encoding="utf-8")
    events = run(fleet_drive, load_monitor_config(config), hub=False)
    return {"out": out, "truth": truth, "events": events, "fleet": fleet_drive, "directory": directory}


def test_predicted_twist_without_the_hub_is_within_25_percent_of_the_truth(calibrated):
    truth_events = calibrated["truth"]["squeal_events"]
    events = calibrated["events"]
    assert len(events) == len(truth_events) == 2
    for event, truth in zip(events, truth_events, strict=True):
        assert event["twist_source"] == TWIST_SOURCE_CALIBRATED
        assert event["twist_measured_rad"] is None
        error = event["twist_predicted_rad"] / truth["twist_amplitude_rad"] - 1
        assert abs(error) <= TWIST_AIM_RELATIVE, (truth["id"], error)
        low, high = event["twist_interval_rad"]
        assert low < event["twist_predicted_rad"] < high


def test_damage_and_risk_are_reported_as_predicted_with_their_uncertainty(calibrated):
    events = calibrated["events"]
    for event in events:
        low, high = event["damage_interval"]
        assert 0 < low <= event["damage_central"] <= high
        assert event["damage"] == high  # the upper bound counts (docs/sensors.md)
        assert event["damage_method"].startswith("calibrated virtual sensor")
        assert event["damage_by_sn_curve"]["nominal"] == pytest.approx(high)
    stored = [{"kind": "squeal", "wheel_id": "front", "event_id": str(i), "recording_id": "fleet",
               "start_ns": e["start_ns"], "end_ns": e["start_ns"] + 1, "data": e} for i, e in enumerate(events)]
    risk = risk_from_life("front", stored, [])
    assert risk.cumulative_damage == pytest.approx(sum(e["damage"] for e in events))
    assert risk.level != "unknown"
    assert risk.rule.startswith(f"{risk.level.upper()} (predicted: calibrated virtual sensor): ")


def test_the_calibration_file_holds_the_transfer_with_its_uncertainty(calibrated):
    data = json.loads(calibrated["out"].read_text())
    assert data["schema"] == "squealguard.virtual_sensor_calibration"
    calibration = load_calibration(calibrated["out"])
    transfer = calibration.transfer
    assert calibration.caliper_sensor.direction == "axial" and calibration.hub_accel_radius_m == 0.008
    low, high = transfer.band_hz
    assert low < 1620 and high > 1680  # the calibration drive's squeal sweeps across the hub–rim mode
    assert np.all(transfer.coherence >= 0.5) and np.median(transfer.relative_error) < 0.05
    # the twin's own transfer at the resonance (the simulator's physics): the H1 estimate agrees
    peak = calibrated["truth"]["squeal_events"][0]
    gain, _ = transfer.at(np.array([peak["frequency_at_peak_twist_hz"]]))
    assert abs(gain[0]) == pytest.approx(peak["predicted"]["q_h_per_caliper_accel_rad_per_m_s2"], rel=0.1)


def test_without_calibration_and_hub_the_prediction_is_the_twin_only_one(calibrated):
    events = run(calibrated["fleet"], None, hub=False)
    assert events and all(e["twist_source"] == TWIST_SOURCE_TWIN for e in events)
    assert all("damage_interval" not in e for e in events)


def test_bad_calibrations_are_one_clear_error(tmp_path, calibrated):
    bad = tmp_path / "bad.json"
    bad.write_text("{", encoding="utf-8")
    with pytest.raises(InputError, match=r"bad\.json: not valid JSON"):
        load_calibration(bad)
    bad.write_text(json.dumps({"schema": "other"}), encoding="utf-8")
    with pytest.raises(InputError, match="not a virtual-sensor calibration"):
        load_calibration(bad)
    with pytest.raises(CalibrationError, match="missing key"):
        TransferCalibration.from_dict({"frequencies_hz": [1.0]})
    quiet = np.random.default_rng(0).normal(size=(2, 25600))
    with pytest.raises(CalibrationError, match="segments"):
        estimate_transfer([(quiet[0], quiet[1])], 25600, 0.008, (500, 5000))
    code = main(["wheel", "calibrate", str(calibrated["fleet"]), "--wheel", "rear", "--out",
                 str(tmp_path / "x.json")])
    assert code == 2
    mismatch = {"sensors": {"caliper": {"mount": "pad", "direction": "radial", "calibration": str(calibrated["out"])}}}
    with pytest.raises(UsageError, match="learnt with the caliper sensor caliper, axial"):
        wheel_config("front", None, mismatch, origin=str(tmp_path / "bike.toml"))


def _caliper(calibrated, **keys) -> dict:
    return {"mount": "caliper", "direction": "axial", "calibration": str(calibrated["out"]), **keys}


def test_a_calibration_of_another_wheel_is_refused_naming_the_file_and_both_ids(tmp_path, calibrated, capsys):
    origin = str(tmp_path / "bike.toml")
    with pytest.raises(UsageError) as refused:
        wheel_config("front", None, {"wheel_id": "bike-12/front", "sensors": {"caliper": _caliper(calibrated)}},
                     origin=origin)
    message = str(refused.value)
    assert "\n" not in message and str(calibrated["out"]) in message
    assert "learnt on wheel 'front', not on this wheel 'bike-12/front'" in message
    assert "calibration_wheel_id = 'front'" in message  # the override, named
    # accepted only by naming the calibration's wheel id, which must be the file's
    accepted = wheel_config("front", None, {"wheel_id": "bike-12/front", "sensors": {
        "caliper": _caliper(calibrated, calibration_wheel_id="front")}}, origin=origin)
    assert accepted.calibration.accepted_for == "bike-12/front"
    assert accepted.describe()["virtual_sensor_calibration"]["wheel_id"] == "front"
    with pytest.raises(UsageError, match=r"calibration_wheel_id = 'rear', but the calibration .* was learnt on wheel "
                                         r"'front'"):
        wheel_config("front", None, {"wheel_id": "bike-12/front", "sensors": {
            "caliper": _caliper(calibrated, calibration_wheel_id="rear")}}, origin=origin)
    with pytest.raises(UsageError, match="calibration_wheel_id: needs a calibration file"):
        wheel_config("front", None, {"sensors": {"caliper": {"calibration_wheel_id": "front"}}}, origin=origin)
    # on the command line: one line naming the file and both ids, exit 2, nothing replayed
    config = tmp_path / "bike.toml"
    config.write_text(f'[wheel.front]\nwheel_id = "bike-12/front"\n[wheel.front.sensors.caliper]\nmount = "caliper"\n'
                      f'direction = "axial"\ncalibration = "{calibrated["out"]}"\n', encoding="utf-8")
    code = main(["replay", str(calibrated["fleet"]), "--config", str(config), "--store", str(tmp_path / "s.db"),
                 "--no-zenoh", "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "'front'" in err and "'bike-12/front'" in err and calibrated["out"].name in err


@pytest.fixture(scope="module")
def drift_runs(calibrated):
    """Drives with both sensors and the calibration: the calibration drive's wheel, and the same wheel with its
    hub–rim stiffness 10 % lower (spokes loosened: k_H 5.1e4 → 4.59e4 N·m/rad)."""
    directory = calibrated["directory"]
    softer, _ = simulate("fleet", 33, directory, twin="k_h = 4.59e4\n")
    config = directory / "fleet.toml"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):  # the command line's summary of the softer wheel's drive
        code = main(["replay", str(softer), "--config", str(config), "--store", str(directory / "drift.db"),
                     "--no-zenoh", "--json"])
    assert code == 0
    summary = json.loads(out.getvalue())
    return {"same": run(calibrated["fleet"], load_monitor_config(config), hub=True), "summary": summary,
            "softer": [e["data"] for e in summary["events"] if e["kind"] == "squeal"]}


def test_a_drive_with_both_sensors_shows_whether_the_calibration_still_holds(drift_runs):
    same, softer = drift_runs["same"], drift_runs["softer"]
    assert len(same) == len(softer) == 2
    for event in same:  # measured by the hub; the calibration agrees with it within its uncertainty
        drift = event["virtual_sensor_drift"]
        assert event["twist_source"] == "hub accelerometer"
        assert drift["drift"] is False and drift["bins"] >= 2
        assert abs(drift["gain_ratio"] - 1) <= drift["allowed_relative"] < 0.15
        assert any(n.startswith("calibration holds") for n in event["twin_notes"])
    for event in softer:  # the resonance moved: the transfer differs far beyond the calibration's uncertainty
        drift = event["virtual_sensor_drift"]
        assert drift["drift"] is True and abs(drift["gain_ratio"] - 1) > 3 * drift["allowed_relative"]
        assert any(n.startswith("CALIBRATION DRIFT") and "no longer holds" in n for n in event["twin_notes"])
    summary = drift_runs["summary"]  # the summary says it too
    assert summary["wheels"]["front"]["virtual_sensor_drift"]["drift_events"] == 2
    assert "CALIBRATION DRIFT (front): 2 of 2 squeal events" in format_summary(summary)
