"""Design advice from the fleet (docs/design-advice.md): two wheel types with squeal near their hub–rim modes.

The recommended stiffness, put back into the simulator's wheels (k_H inside the range, ζ_H kept), removes every
resonance alarm of the same drives: the squeal stays where it was (the hub row is coupled one way), the mode moves.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from squealguard.twin.design import allowed_ranges, near_fraction, twist_ratio

from squealguard.cli.main import main
from squealguard.service.batch import run_batch
from squealguard.service.store import EventStore
from tests.support.design_fleet import redesigned_twin, simulate_fleet


def _squeal(store_path: Path) -> list[dict]:
    with EventStore(store_path) as store:
        return [e for e in store.events(kind="squeal", tracks=False) if e["end_ns"] is not None]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("design_fleet")
    store_path = root / "fleet.db"
    with EventStore(store_path) as store:
        run_batch(simulate_fleet(root), store)
    out = root / "advice"
    assert main(["advise", "--store", str(store_path), "--out", str(out)]) == 0
    advice = json.loads((out / "design_advice.json").read_text())
    by_preset = {("bicycle" if a["phi_kg_m2"] < 0.01 else "motorcycle"): a for a in advice["wheel_types"]}
    redesign = root / "redesign"
    redesign.mkdir()
    twins = {name: redesigned_twin(a["phi_kg_m2"], a["hub_damping_ratio_twin"], a["suggested_k_h_n_m_per_rad"])
             for name, a in by_preset.items()}
    redesign_store = root / "redesign.db"
    with EventStore(redesign_store) as store:
        run_batch(simulate_fleet(redesign, twins), store)
    return {"out": out, "advice": advice, "by_preset": by_preset, "before": _squeal(store_path),
            "after": _squeal(redesign_store)}


def test_two_wheel_types_with_squeal_on_their_modes(fleet: dict) -> None:
    advice = fleet["advice"]
    assert len(advice["wheel_types"]) == 2
    assert set(fleet["by_preset"]) == {"bicycle", "motorcycle"}
    assert all(e["data"]["resonant"] is True for e in fleet["before"])
    assert {e["data"]["wheel_type"] for e in fleet["before"]} == {a["wheel_type"] for a in advice["wheel_types"]}
    out = fleet["out"]
    page = (out / "index.html").read_text()
    for a in advice["wheel_types"]:
        assert (out / a["chart"]).stat().st_size > 20_000
        assert a["wheel_type"] in page and "Recommended: k_H" in page and a["label"] in page
        assert a["current_near_fraction"] > 0.9  # the drives squeal on the mode
        lo, hi = a["recommended_range_hz"]
        assert not lo <= a["hub_frequency_hz"] <= hi
        assert lo <= a["suggested_hub_frequency_hz"] <= hi
        k_lo, k_hi = a["recommended_range_k_h_n_m_per_rad"]
        assert k_lo <= a["suggested_k_h_n_m_per_rad"] <= k_hi
        # time-weighted observations add up to the events' durations
        seconds = sum((e["end_ns"] - e["start_ns"]) / 1e9 for e in fleet["before"]
                      if e["data"]["wheel_type"] == a["wheel_type"])
        assert sum(r["squeal_s"] for r in a["squeal_time_table"]) == pytest.approx(seconds, rel=1e-6)
        assert a["squeal_s"] == pytest.approx(seconds, rel=1e-6)
        current, best = a["choices"][0], next(c for c in a["choices"] if c.get("recommended"))
        assert current["fleet_damage"] == pytest.approx(a["stored_damage"], rel=1e-9)  # calibrated on the store
        assert best["fleet_damage"] < 1e-3 * current["fleet_damage"]
        assert best["near_fraction"] <= 0.05
        spokes = a["spoke_designs"]
        assert spokes[0]["current"] and not spokes[0]["keeps_away"]
        assert any(s["keeps_away"] and s["changes"] == 1 for s in spokes)


def test_recommended_stiffness_removes_the_resonance_alarms(fleet: dict) -> None:
    before, after = fleet["before"], fleet["after"]
    assert len(after) == len(before) == 4
    assert not [e for e in after if e["data"]["resonant"]]
    # the squeal is where it was (the hub row is coupled one way); the mode moved
    f_before = sorted(e["data"]["frequency_hz"] for e in before)
    f_after = sorted(e["data"]["frequency_hz"] for e in after)
    assert np.allclose(f_before, f_after, atol=3.0)
    assert all(e["data"]["distance_half_power_bandwidths"] > 2.0 for e in after)
    damage_before = sum(e["data"]["damage"] for e in before)
    damage_after = sum(e["data"]["damage"] for e in after)
    assert damage_after < 0.01 * damage_before


def test_unknown_wheel_type_is_one_line(fleet: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    store = fleet["out"].parent / "fleet.db"
    assert main(["advise", "--store", str(store), "--out", str(tmp_path), "--wheel-type", "wt-nothing"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "wt-nothing" in err[-1] and "known wheel types" in err[-1]


def test_transfer_ratio_and_ranges() -> None:
    assert twist_ratio(1600.0, 1700.0, 1700.0, 0.01) == pytest.approx(1.0)
    # at resonance the twist falls by the amplification's ratio when the mode moves away
    ratio = float(twist_ratio(1700.0, 1700.0, 2000.0, 0.01))
    assert ratio == pytest.approx(2 * 0.01 / abs(1 - (2000 / 1700) ** 2), rel=0.01)
    f_h = np.linspace(1500, 1900, 4001)
    near = near_fraction(f_h, [1700.0, 1800.0], [3.0, 1.0], 0.01)
    assert near[np.argmin(abs(f_h - 1700))] == pytest.approx(0.75)
    ranges = allowed_ranges(f_h, near, 0.3)  # 1800 Hz alone (25 %) may stay near
    assert any(lo < 1800 * 1.04 < hi for lo, hi in ranges)
    assert not any(lo <= 1700 <= hi for lo, hi in ranges)
    assert math.isclose(max(hi for _, hi in ranges), 1900.0)


class _Store:
    """The store methods ``collect`` uses (``wheels``, ``events``), over given rows: grouping without a drive."""

    path = Path("synthetic.db")

    def __init__(self, rows: list[dict]) -> None:
        self.rows = rows

    def wheels(self) -> list[tuple[str, float, int]]:
        return [("w", 0.0, len(self.rows))]

    def events(self, wheel_id: str | None = None, kind: str | None = None, tracks: bool = True,
               **_: object) -> list[dict]:  # data_keys, track_arrays: the rows are given whole
        return self.rows


def _row(event_id: str, frequency_hz: float, damage: float | None, identified: bool = True,
         typed: bool = True) -> dict:
    from squealguard.twin import preset
    from squealguard.twin.design import wheel_type_facts
    from squealguard.twin.fatigue import SNCurve
    from squealguard.twin.wheel import WheelGeometry

    data = {"frequency_hz": frequency_hz, "twist_measured_rad": 1e-3, "stress_per_rad_pa": 1.85e10,
            "static_stress_pa": 1.3e7, "damage": damage, "resonant": True,
            "hub_frequency_source": "identified" if identified else "twin",
            "hub_frequency_hz": 1600.0, "hub_damping_ratio": 0.02,
            **(wheel_type_facts(preset("bicycle"), WheelGeometry(), 3.18e8, SNCurve()) if typed else {})}
    return {"event_id": event_id, "start_ns": 0, "end_ns": 2_000_000_000, "data": data, "wheel_id": "w",
            "recording_id": "r"}


def test_identified_mode_anchors_and_unknown_damage_is_a_bound() -> None:
    from squealguard.service.design_advice import advise, collect

    types, notes = collect(_Store([_row("a", 1600.0, 1e-4), _row("b", 1610.0, None),
                                   _row("c", 1600.0, 1e-4, typed=False)]))
    assert len(types) == 1 and "1 closed squeal event stored without a wheel type" in notes[0]
    a = advise(next(iter(types.values())))
    assert a["hub_frequency_hz"] == pytest.approx(1600.0)  # the identified mode, not the twin's 1694 Hz
    assert a["hub_damping_ratio"] == pytest.approx(0.02)  # the wider of twin (1 %) and identified (2 %)
    assert any("identified hub–rim mode" in n for n in a["notes"])
    assert all(c["fleet_damage"] is None and c["unknown_damage_events"] == 1 for c in a["choices"])
    assert a["choices"][0]["fleet_damage_known"] == pytest.approx(1e-4)
    assert a["squeal_s"] == pytest.approx(4.0)
