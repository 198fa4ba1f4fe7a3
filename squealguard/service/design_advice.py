"""Design advice from the fleet: per wheel type, the observed squeal against the hub–rim mode, the k_H range
(and spoke sets) that keep the mode away from it, and the damage the fleet would have had under each choice.

Reads the event store through ``EventStore``'s public methods only (docs/store.md); the computation is
``squealguard.twin.design``; the page, its PNG per wheel type and the JSON are written by :func:`write_advice`.
What is computed and which approximations are made: docs/design-advice.md.

A wheel type is the event key ``wheel_type`` (the twin stage writes it with ``wheel_design`` at each closed
squeal, ``twin.design.wheel_type_facts``). Squeal events stored before it existed have no type: they are
counted in the notes, not guessed into one.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from squealguard.detectors.events import jsonable
from squealguard.errors import UsageError
from squealguard.service.store import EventStore
from squealguard.twin.design import (
    K_GRID_POINTS,
    K_SEARCH_FACTOR,
    MAX_NEAR_FRACTION,
    SUGGESTED_MARGIN_BANDWIDTHS,
    EventHistory,
    allowed_ranges,
    damage_grid,
    near_fraction,
    sn_curve_from_dict,
    spoke_designs,
)
from squealguard.twin.resonance import RESONANCE_MAX_BANDWIDTHS
from squealguard.twin.wheel import WheelGeometry

SCHEMA = "squealguard.design_advice"
SCHEMA_VERSION = 1
#: Spoke designs shown on the page (all are in the JSON).
SPOKE_TABLE_ROWS = 12
#: Points of the chart's fleet-damage curve (over the shown frequencies only).
PLOT_POINTS = 400
#: Segment length of a squeal event's twist track (the twin stage's 0.1 s bins).
TWIST_BIN_S = 0.1


@dataclass
class WheelTypeData:
    """What the store holds of one wheel type."""

    wheel_type: str
    design: dict[str, Any]
    wheel_ids: set[str] = field(default_factory=set)
    recordings: set[str] = field(default_factory=set)
    frequency_hz: list[float] = field(default_factory=list)  # observations: tracked frequency …
    weight_s: list[float] = field(default_factory=list)  # … and its share of the event's duration
    pressure_bar: list[float] = field(default_factory=list)
    speed_kmh: list[float] = field(default_factory=list)
    temperature_c: list[float] = field(default_factory=list)
    histories: list[EventHistory] = field(default_factory=list)
    unknown_damage_events: int = 0
    identified: list[tuple[float, float]] = field(default_factory=list)  # (f_H, ζ_H) the resonance rule used
    squeal_events: int = 0
    resonant_events: int = 0
    designs_seen: int = 1


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) \
        else None


def _track(data: dict[str, Any], key: str, start_s: float, end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A ``[[t_s, value], …]`` series of an event (a list, or an (n, 2) array as the store reads it for advice)
    inside [start_s, end_s], finite points only."""
    raw = data.get(key)
    try:
        points = np.asarray(raw if raw is not None and len(raw) else [], dtype=float)
    except (TypeError, ValueError):
        return np.zeros(0), np.zeros(0)
    if points.ndim != 2 or points.shape[1] != 2:
        return np.zeros(0), np.zeros(0)
    ok = np.isfinite(points).all(axis=1) & (points[:, 0] >= start_s) & (points[:, 0] <= end_s)
    return points[ok, 0], points[ok, 1]


def _history(event: dict[str, Any], design: dict[str, Any], f_t: np.ndarray, f_v: np.ndarray
             ) -> EventHistory | None:
    """The event as segments of (frequency, twist, duration), or None when its twist or stress is unknown."""
    d = event["data"]
    start_s, end_s = event["start_ns"] / 1e9, event["end_ns"] / 1e9
    duration = end_s - start_s
    twist = _number(d.get("twist_measured_rad"))
    twist = twist if twist is not None else _number(d.get("twist_predicted_rad"))
    stress_per_rad = _number(d.get("stress_per_rad_pa"))
    if twist is None or stress_per_rad is None or not duration > 0 or d.get("damage") is None:
        return None
    tw_t, tw_v = _track(d, "twist_track", start_s, end_s)
    if tw_t.size:  # the 0.1 s bins of the twist envelope, each at its tracked frequency
        freq = np.interp(tw_t + TWIST_BIN_S / 2, f_t, f_v) if f_t.size else np.full(tw_t.size, d["frequency_hz"])
        # the envelope's bin maximum, capped at the event's (robust) twist: the bins' road ringing is not squeal
        twist_bins = np.minimum(tw_v, twist)
        seconds = np.full(tw_t.size, duration / tw_t.size)
    elif f_t.size:
        freq, twist_bins, seconds = f_v, np.full(f_v.size, twist), np.full(f_v.size, duration / f_v.size)
    else:
        freq, twist_bins, seconds = np.array([float(d["frequency_hz"])]), np.array([twist]), np.array([duration])
    return EventHistory(event["event_id"], np.asarray(freq, float), np.asarray(twist_bins, float), seconds,
                        stress_per_rad, _number(d.get("static_stress_pa")) or 0.0,
                        float(design.get("mean_stress_pa") or 0.0), _number(d.get("damage")), d.get("resonant"))


#: The squeal data the advice reads (``EventStore.events(data_keys=…)``): the rest of each record is not parsed.
ADVICE_KEYS = ("wheel_type", "wheel_design", "resonant", "frequency_hz", "frequency_track", "twist_track",
               "pressure_mean_bar", "speed_mean_kmh", "temperature_mean_c", "hub_frequency_source", "hub_frequency_hz",
               "hub_damping_ratio", "twist_measured_rad", "twist_predicted_rad", "stress_per_rad_pa",
               "static_stress_pa", "damage")


def _squeal_events(store: EventStore) -> Iterator[dict[str, Any]]:
    """Every stored squeal event, one wheel at a time: one wheel's events with their tracks in memory, not all."""
    for wheel_id, _, squeals in store.wheels():
        if squeals:
            yield from store.events(wheel_id=wheel_id, kind="squeal", data_keys=ADVICE_KEYS, track_arrays=True)


def collect(store: EventStore, wheel_type: str | None = None) -> tuple[dict[str, WheelTypeData], list[str]]:
    """Every closed squeal event of the store (duplicates of a drive counted once), grouped by wheel type."""
    types: dict[str, WheelTypeData] = {}
    untyped = 0
    for event in _squeal_events(store):
        if event.get("end_ns") is None:
            continue
        d = event["data"]
        kind = d.get("wheel_type")
        if not isinstance(kind, str) or not isinstance(d.get("wheel_design"), dict):
            untyped += 1
            continue
        if wheel_type is not None and kind != wheel_type:
            continue
        data = types.get(kind)
        if data is None:
            data = types[kind] = WheelTypeData(kind, d["wheel_design"])
        elif d["wheel_design"] != data.design:
            data.designs_seen += 1  # the same hub–rim design with another S–N curve or preload: the first is used
        data.squeal_events += 1
        data.resonant_events += d.get("resonant") is True
        data.wheel_ids.add(str(event.get("wheel_id")))
        data.recordings.add(str(event.get("recording_id")))
        start_s, end_s = event["start_ns"] / 1e9, event["end_ns"] / 1e9
        duration = max(end_s - start_s, 0.0)
        f_t, f_v = _track(d, "frequency_track", start_s, end_s)
        freqs = f_v if f_v.size else np.array([float(d["frequency_hz"])])
        data.frequency_hz.extend(freqs.tolist())
        data.weight_s.extend([duration / freqs.size] * freqs.size)
        for key, out in (("pressure_mean_bar", data.pressure_bar), ("speed_mean_kmh", data.speed_kmh),
                         ("temperature_mean_c", data.temperature_c)):
            value = _number(d.get(key))
            out.extend([math.nan if value is None else value] * freqs.size)
        if d.get("hub_frequency_source") == "identified" and _number(d.get("hub_frequency_hz")):
            data.identified.append((float(d["hub_frequency_hz"]), float(d.get("hub_damping_ratio") or math.nan)))
        history = _history(event, data.design, f_t, f_v)
        if history is None:
            data.unknown_damage_events += 1
        else:
            history.operating_point = {k: _number(d.get(k)) for k in
                                       ("pressure_mean_bar", "speed_mean_kmh", "temperature_mean_c")}
            data.histories.append(history)
    notes = []
    if untyped:
        notes.append(f"{untyped} closed squeal event{'s' if untyped > 1 else ''} stored without a wheel type "
                     "(stored before design advice existed): replay them to include them")
    if wheel_type is not None and not types:
        known = sorted({e["data"].get("wheel_type") for e in store.events(kind="squeal", data_keys=("wheel_type",))
                        if isinstance(e["data"].get("wheel_type"), str)})
        raise UsageError(f"wheel type {wheel_type!r}: no squeal events of it in the store {store.path}; known wheel "
                         f"types: {', '.join(known) or 'none'}")
    return types, notes


def _weighted_mean(values: np.ndarray, weights: np.ndarray) -> float | None:
    ok = np.isfinite(values)
    return float(np.average(values[ok], weights=weights[ok])) if ok.any() and weights[ok].sum() > 0 else None


def _fleet(damage: np.ndarray, unknown: int) -> dict[str, Any]:
    total = float(damage.sum())
    return {"fleet_damage": None if unknown else total, "fleet_damage_known": total, "unknown_damage_events": unknown}


def advise(data: WheelTypeData) -> dict[str, Any]:
    """The advice for one wheel type as plain data (the JSON's ``wheel_types`` entry)."""
    design = data.design
    phi = float(design["phi_kg_m2"])
    f_twin = float(design["hub_frequency_twin_hz"])
    zeta_twin = float(design["hub_damping_ratio_twin"])
    identified = [(f, z) for f, z in data.identified if math.isfinite(f)]
    f_id = float(np.median([f for f, _ in identified])) if identified else None
    zetas = [z for _, z in identified if math.isfinite(z)]
    zeta_id = float(np.median(zetas)) if zetas else None
    f_act = f_id if f_id is not None else f_twin
    zeta = max(zeta_twin, zeta_id or 0.0)  # the wider band of the two: conservative
    curve = sn_curve_from_dict(design.get("sn_curve"))
    freq = np.asarray(data.frequency_hz, float)
    weight = np.asarray(data.weight_s, float)
    squeal_s = float(weight.sum())

    def k_of(f_hz: float) -> float:
        return phi * (2 * math.pi * f_hz) ** 2

    grid = f_act * np.geomspace(1 / math.sqrt(K_SEARCH_FACTOR), math.sqrt(K_SEARCH_FACTOR), K_GRID_POINTS)
    fraction = near_fraction(grid, freq, weight, zeta)
    ranges = allowed_ranges(grid, fraction)
    current_fraction = float(near_fraction(np.array([f_act]), freq, weight, zeta)[0])
    histories = data.histories

    model_now = damage_grid(histories, curve, f_act, np.array([f_act]), zeta)[0]
    stored_now = np.array([h.damage_stored or 0.0 for h in histories])

    def damages(f_alt: np.ndarray, scale: Any = 1.0, mean_scale: Any = 1.0) -> np.ndarray:
        """Each event's damage under each design: its stored damage × the model's ratio alternative / actual."""
        model = damage_grid(histories, curve, f_act, f_alt, zeta, scale, mean_scale)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(model_now > 0, stored_now * model / np.where(model_now > 0, model_now, 1.0), model)

    def choice(name: str, f_hz: float, ok_range: tuple[float, float] | None = None) -> dict[str, Any]:
        dmg = damages(np.array([f_hz]))
        return {"choice": name, "hub_frequency_hz": f_hz, "k_h_n_m_per_rad": k_of(f_hz),
                "near_fraction": float(near_fraction(np.array([f_hz]), freq, weight, zeta)[0]),
                "range_hz": list(ok_range) if ok_range else None,
                **_fleet(dmg[0], data.unknown_damage_events)}

    # the recommended range: the allowed one that contains the current mode, else the nearest
    recommended = None
    if ranges:
        recommended = min(ranges, key=lambda r: 0.0 if r[0] <= f_act <= r[1]
                          else min(abs(math.log(r[0] / f_act)), abs(math.log(r[1] / f_act))))
    choices = [choice("current design", f_act)]
    suggested_hz = None
    for lo, hi in ranges:
        if lo <= f_act <= hi:
            continue
        step = 1 + 2 * zeta * SUGGESTED_MARGIN_BANDWIDTHS
        middle = math.sqrt(lo * hi)
        point = min(lo * step, middle) if lo > f_act else max(hi / step, middle)
        label = "stiffer" if lo > f_act else "softer"
        choices.append(choice(f"{label}: {lo:.0f}–{hi:.0f} Hz, {SUGGESTED_MARGIN_BANDWIDTHS:g} bandwidth inside",
                              point, (lo, hi)))
        if (lo, hi) == recommended:
            suggested_hz = point
            choices[-1]["recommended"] = True
    if recommended is not None and recommended[0] <= f_act <= recommended[1]:
        suggested_hz = f_act
        choices[0]["recommended"] = True
    stored = [h.damage_stored for h in histories if h.damage_stored is not None]
    estimate_now = float(model_now.sum())  # the model itself at the current design, against the stored damage

    spoke_rows: list[dict[str, Any]] = []
    geometry = design.get("geometry")
    if geometry:
        current = WheelGeometry(**geometry)
        sets = spoke_designs(current, phi, f_act)
        f_sets = np.array([s.hub_frequency_hz for s in sets])
        scale = np.array([s.stress_per_rad_pa / current.stress_per_rad_pa for s in sets])
        mean_scale = np.array([s.mean_stress_pa / current.mean_stress_pa if current.mean_stress_pa else 1.0
                               for s in sets])
        dmg = damages(f_sets, scale, mean_scale)
        near = near_fraction(f_sets, freq, weight, zeta)
        for s, d_row, n in zip(sets, dmg, near, strict=True):
            changed = ((s.geometry.spoke_count != current.spoke_count)
                       + (s.geometry.spoke_diameter_m != current.spoke_diameter_m)
                       + (s.geometry.crossings != current.crossings))
            spoke_rows.append({**s.as_dict(), "k_h_n_m_per_rad": k_of(s.hub_frequency_hz), "near_fraction": float(n),
                               "keeps_away": bool(n <= MAX_NEAR_FRACTION), "changes": int(changed),
                               **_fleet(d_row, data.unknown_damage_events)})
        # current first, then the sets that keep away with the fewest changes and the smallest move of f_H
        spoke_rows.sort(key=lambda r: (not r["current"], not r["keeps_away"], r["changes"],
                                       abs(math.log(r["hub_frequency_hz"] / f_act))))

    # squeal time per frequency bin (half a half-power bandwidth wide) with its operating point
    width = zeta * f_act
    table = []
    if freq.size:
        edges = np.arange(math.floor(freq.min() / width) * width, freq.max() + width, width)
        index = np.clip(np.digitize(freq, edges) - 1, 0, edges.size - 2)
        cumulative = 0.0
        for i in range(edges.size - 1):
            sel = index == i
            if not sel.any():
                continue
            w = weight[sel]
            cumulative += float(w.sum())
            centre = (edges[i] + edges[i + 1]) / 2
            table.append({"frequency_from_hz": float(edges[i]), "frequency_to_hz": float(edges[i + 1]),
                          "squeal_s": float(w.sum()), "share": float(w.sum() / squeal_s) if squeal_s else None,
                          "cumulative_share": cumulative / squeal_s if squeal_s else None,
                          "distance_bandwidths": abs(centre - f_act) / (2 * zeta * f_act),
                          "pressure_bar": _weighted_mean(np.asarray(data.pressure_bar, float)[sel], w),
                          "speed_kmh": _weighted_mean(np.asarray(data.speed_kmh, float)[sel], w),
                          "temperature_c": _weighted_mean(np.asarray(data.temperature_c, float)[sel], w)})

    notes = []
    if f_id is not None and abs(f_id - f_twin) > 2 * zeta * f_twin:
        notes.append(f"the identified hub–rim mode ({f_id:.1f} Hz) is more than one half-power bandwidth from the "
                     f"twin's ({f_twin:.1f} Hz): the advice is anchored at the identified one")
    if data.unknown_damage_events:
        notes.append(f"{data.unknown_damage_events} squeal event(s) with an unknown twist or damage: every fleet "
                     "damage is the known part only (a lower bound), and said so")
    if data.designs_seen > 1:
        notes.append("events of this type carry differing S–N curves or preloads: the first one's is used")
    if not ranges:
        notes.append(f"no hub–rim frequency within f_H ÷/× {math.sqrt(K_SEARCH_FACTOR):g} keeps the mode "
                     f"{RESONANCE_MAX_BANDWIDTHS:g} bandwidths from 95 % of the squeal time")
    shown = [f_act, *([suggested_hz] if suggested_hz else []), *([freq.min(), freq.max()] if freq.size else [])]
    plot_f = np.geomspace(max(min(shown) * 0.9, grid[0]), min(max(shown) * 1.1, grid[-1]), PLOT_POINTS)
    return {
        "wheel_type": data.wheel_type, "label": design.get("label"), "wheel_ids": sorted(data.wheel_ids),
        "recordings": len(data.recordings), "squeal_events": data.squeal_events,
        "resonant_events": data.resonant_events, "squeal_s": squeal_s,
        "phi_kg_m2": phi, "hub_frequency_twin_hz": f_twin, "hub_damping_ratio_twin": zeta_twin,
        "hub_frequency_identified_hz": f_id, "hub_damping_ratio_identified": zeta_id,
        "hub_frequency_hz": f_act, "hub_damping_ratio": zeta, "k_h_twin_n_m_per_rad": design["k_h_n_m_per_rad"],
        "k_h_current_n_m_per_rad": k_of(f_act), "current_near_fraction": current_fraction,
        "max_bandwidths": RESONANCE_MAX_BANDWIDTHS, "max_near_fraction": MAX_NEAR_FRACTION,
        "searched_hz": [float(grid[0]), float(grid[-1])],
        "allowed_ranges_hz": [list(r) for r in ranges],
        "allowed_ranges_k_h_n_m_per_rad": [[k_of(lo), k_of(hi)] for lo, hi in ranges],
        "recommended_range_hz": list(recommended) if recommended else None,
        "recommended_range_k_h_n_m_per_rad": [k_of(recommended[0]), k_of(recommended[1])] if recommended else None,
        "suggested_hub_frequency_hz": suggested_hz,
        "suggested_k_h_n_m_per_rad": k_of(suggested_hz) if suggested_hz else None,
        "choices": choices, "spoke_designs": spoke_rows, "squeal_time_table": table,
        "stored_damage": float(sum(stored)), "estimated_damage_current": estimate_now,
        "sn_curve": design.get("sn_curve"), "notes": notes,
        "_plot": {"grid_hz": plot_f,
                  "damage": damages(plot_f).sum(axis=1), "frequency_hz": freq, "weight_s": weight},
    }


# -- the chart ------------------------------------------------------------------------------------------------
def advice_chart(advice: dict[str, Any], path: Path) -> None:
    """Squeal time against frequency over the fleet damage against the design's f_H, one x axis (Hz)."""
    from matplotlib.figure import Figure

    plot = advice["_plot"]
    f_act, zeta = advice["hub_frequency_hz"], advice["hub_damping_ratio"]
    freq, weight = plot["frequency_hz"], plot["weight_s"]
    fig = Figure(figsize=(10, 9.2), dpi=110, layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[1.1, 1])
    shown = [f_act, advice["hub_frequency_twin_hz"], *(freq.tolist() if freq.size else [])]
    if advice["suggested_hub_frequency_hz"]:
        shown.append(advice["suggested_hub_frequency_hz"])
    lo, hi = min(shown) * 0.93, max(shown) * 1.07
    band = RESONANCE_MAX_BANDWIDTHS * 2 * zeta * f_act
    for ax in (top, bottom):
        for i, (a, b) in enumerate(advice["allowed_ranges_hz"]):
            ax.axvspan(max(a, lo), min(b, hi), color="#27ae60", alpha=0.12, lw=0,
                       label="f_H that keeps 95 % of the squeal ≥ 2 bandwidths away" if i == 0 and ax is top else None)
        if ax is top:
            ax.axvspan(f_act - band, f_act + band, color="#c0392b", alpha=0.10, lw=0,
                       label="± 2 half-power bandwidths of the current mode")
        ax.axvline(advice["hub_frequency_twin_hz"], color="k", ls="--", lw=1.2,
                   label=f"twin f_H {advice['hub_frequency_twin_hz']:.0f} Hz" if ax is top else None)
        if advice["hub_frequency_identified_hz"]:
            ax.axvline(advice["hub_frequency_identified_hz"], color="#2e86c1", lw=1.6,
                       label=f"identified f_H {advice['hub_frequency_identified_hz']:.0f} Hz" if ax is top else None)
        ax.grid(alpha=0.3)
    if freq.size:
        width = zeta * f_act
        edges = np.arange(math.floor(freq.min() / width) * width, freq.max() + width, width)
        counts, _ = np.histogram(freq, bins=edges, weights=weight)
        centres = (edges[:-1] + edges[1:]) / 2
        near = np.abs(centres - f_act) <= band
        for pick, colour, text in ((near, "#c0392b", "squeal time within 2 bandwidths of the current mode"),
                                   (~near & (counts > 0), "#7f8c8d", "squeal time elsewhere")):
            if pick.any():  # an empty bar set would put a default-coloured entry in the legend
                top.bar(centres[pick], counts[pick], width=width * 0.9, color=colour, label=text)
        twin = top.twinx()
        order = np.argsort(freq)
        cumulative = np.cumsum(weight[order]) / weight.sum() * 100
        twin.step(np.concatenate([[lo], freq[order]]), np.concatenate([[0], cumulative]), where="post",
                  color="#8e44ad", lw=1.5, label="cumulative share of squeal time")
        twin.set_ylim(0, 105)
        twin.set_ylabel("cumulative squeal time [%]", color="#8e44ad")
    else:
        top.text(0.5, 0.5, "no squeal of this wheel type", transform=top.transAxes, ha="center", color="0.4")
    top.set_ylabel("squeal time [s]")
    top.set_title(f"{advice['wheel_type']} ({advice['label']}): {advice['squeal_events']} squeal events, "
                  f"{advice['squeal_s']:.1f} s, {advice['recordings']} recordings", fontsize=10)

    damage = np.asarray(plot["damage"], float)
    grid = np.asarray(plot["grid_hz"], float)
    positive = damage[damage > 0]
    floor = positive.max() * 1e-12 if positive.size else 1e-12
    bottom.plot(grid, np.maximum(damage, floor), color="#34495e", lw=1.5,
                label="fleet damage if the mode were at f_H (k_H = Φ(2πf_H)², spokes' stress per rad kept)")
    current = advice["choices"][0]
    bottom.plot([f_act], [max(current["fleet_damage_known"], floor)], "o", color="#c0392b", ms=9,
                label=f"current design: {current['fleet_damage_known']:.3g}")
    if advice["suggested_hub_frequency_hz"] and advice["suggested_hub_frequency_hz"] != f_act:
        best = next(c for c in advice["choices"] if c.get("recommended"))
        bottom.plot([best["hub_frequency_hz"]], [max(best["fleet_damage_known"], floor)], "*", color="#27ae60",
                    ms=15, label=f"suggested k_H {best['k_h_n_m_per_rad']:.3g} N m/rad: "
                                 f"{best['fleet_damage_known']:.3g}")
    rows = [r for r in advice["spoke_designs"] if lo <= r["hub_frequency_hz"] <= hi]
    for ok, marker, colour, text in ((True, "^", "#27ae60", "spoke sets that keep away"),
                                     (False, "x", "#95a5a6", "spoke sets that do not")):
        pick = [r for r in rows if r["keeps_away"] is ok and not r["current"]]
        if pick:
            bottom.plot([r["hub_frequency_hz"] for r in pick], [max(r["fleet_damage_known"], floor) for r in pick],
                        marker, color=colour, ms=6, ls="none", label=text)
    bottom.set_yscale("log")
    bottom.set_ylabel("fleet Miner damage (pulling spokes)")
    bottom.set_xlabel("frequency: squeal (top), hub–rim mode of a design (bottom) [Hz]")
    bottom.set_xlim(lo, hi)
    handles, labels = [], []
    for ax in fig.axes:
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    phi = advice["phi_kg_m2"]
    axis = bottom.secondary_xaxis("top", functions=(lambda f: phi * (2 * np.pi * np.asarray(f)) ** 2 / 1e3,
                                                     lambda k: np.sqrt(np.maximum(np.asarray(k), 0) * 1e3 / phi)
                                                     / (2 * np.pi)))
    axis.set_xlabel("hub–rim stiffness k_H [kN m/rad]", fontsize=9)
    fig.savefig(path)


# -- the page ------------------------------------------------------------------------------------------------
def _g(value: Any, digits: int = 3) -> str:
    if value is None:
        return "unknown"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return html.escape(str(value))


def _fleet_text(row: dict[str, Any]) -> str:
    if row["fleet_damage"] is None:
        return f"≥ {row['fleet_damage_known']:.3g} ({row['unknown_damage_events']} unknown)"
    return f"{row['fleet_damage']:.3g}"


def _table(headers: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def range_text(advice: dict[str, Any]) -> str:
    """The recommended range in words; an end at the edge of the searched span is said as a bound."""
    (lo, hi), (k_lo, k_hi) = advice["recommended_range_hz"], advice["recommended_range_k_h_n_m_per_rad"]
    first, last = advice["searched_hz"]
    if hi >= last * (1 - 1e-9):
        return f"k_H ≥ {k_lo:.3g} N m/rad (f_H ≥ {lo:.0f} Hz; searched up to {last:.0f} Hz)"
    if lo <= first * (1 + 1e-9):
        return f"k_H ≤ {k_hi:.3g} N m/rad (f_H ≤ {hi:.0f} Hz; searched down to {first:.0f} Hz)"
    return f"k_H {k_lo:.3g} … {k_hi:.3g} N m/rad (f_H {lo:.0f} … {hi:.0f} Hz)"


def _section(advice: dict[str, Any], png: str) -> str:
    a = advice
    rec = a["recommended_range_hz"]
    if rec is None:
        verdict = "No hub–rim frequency in the searched span keeps the mode away from 95 % of the squeal time."
    elif rec[0] <= a["hub_frequency_hz"] <= rec[1]:
        verdict = (f"The current design already keeps its mode ({a['hub_frequency_hz']:.0f} Hz) at least "
                   f"{a['max_bandwidths']:g} half-power bandwidths from {100 - 100 * a['current_near_fraction']:.1f} % "
                   "of the squeal time.")
    else:
        verdict = (f"<b>Recommended: {range_text(a)}</b>, "
                   f"suggested {a['suggested_k_h_n_m_per_rad']:.3g} N m/rad "
                   f"({a['suggested_hub_frequency_hz']:.0f} Hz). "
                   f"Now {100 * a['current_near_fraction']:.1f} % of the squeal time is within "
                   f"{a['max_bandwidths']:g} bandwidths of the mode at {a['hub_frequency_hz']:.0f} Hz "
                   f"(k_H {a['k_h_current_n_m_per_rad']:.3g} N m/rad).")
    ident = (f"{a['hub_frequency_identified_hz']:.1f} Hz, ζ {100 * a['hub_damping_ratio_identified']:.2f} %"
             if a["hub_frequency_identified_hz"] and a["hub_damping_ratio_identified"] else
             f"{a['hub_frequency_identified_hz']:.1f} Hz" if a["hub_frequency_identified_hz"] else "not identified")
    facts = _table(["", ""], [
        ["wheels", html.escape(", ".join(a["wheel_ids"]))],
        ["recordings, squeal events (resonant)", f"{a['recordings']}, {a['squeal_events']} ({a['resonant_events']})"],
        ["squeal time", f"{a['squeal_s']:.1f} s"],
        ["hub–rim mode: twin", f"{a['hub_frequency_twin_hz']:.1f} Hz, ζ {100 * a['hub_damping_ratio_twin']:.2f} %, "
                               f"k_H {a['k_h_twin_n_m_per_rad']:.3g} N m/rad, Φ {a['phi_kg_m2']:.3g} kg m²"],
        ["hub–rim mode: identified", ident],
        ["advice anchored at", f"{a['hub_frequency_hz']:.1f} Hz, band with ζ {100 * a['hub_damping_ratio']:.2f} %"],
        ["damage: stored / this model at the current design",
         f"{a['stored_damage']:.3g} / {a['estimated_damage_current']:.3g}"],
    ])
    obs = _table(["squeal frequency [Hz]", "squeal time [s]", "share [%]", "cumulative [%]",
                  "distance from the mode [bandwidths]", "pressure [bar]", "speed [km/h]", "disc temperature [°C]"],
                 [[f"{r['frequency_from_hz']:.0f}–{r['frequency_to_hz']:.0f}", f"{r['squeal_s']:.2f}",
                   f"{100 * r['share']:.1f}", f"{100 * r['cumulative_share']:.1f}", f"{r['distance_bandwidths']:.1f}",
                   _g(r["pressure_bar"]), _g(r["speed_kmh"]), _g(r["temperature_c"])] for r in a["squeal_time_table"]])
    current = a["choices"][0]["fleet_damage_known"]
    choices = _table(["choice", "f_H [Hz]", "k_H [N m/rad]", "squeal time within 2 bandwidths [%]",
                      "fleet damage", "× current"],
                     [[("<b>" if c.get("recommended") else "") + html.escape(c["choice"]) +
                       (" (recommended)</b>" if c.get("recommended") else ""), f"{c['hub_frequency_hz']:.0f}",
                       f"{c['k_h_n_m_per_rad']:.3g}", f"{100 * c['near_fraction']:.1f}", _fleet_text(c),
                       _g(c["fleet_damage_known"] / current) if current else "–"] for c in a["choices"]])
    spokes = ""
    if a["spoke_designs"]:
        rows = a["spoke_designs"][:SPOKE_TABLE_ROWS]
        spokes = ("<h3>Spoke sets (count, gauge, lacing)</h3><p>f_H of each set: the wheel's mode scaled by the set's "
                  "spoke-inertia frequency over the current set's (<code>twin.spokes</code>); spoke tension kept. "
                  "Current first, then the sets that keep away with the fewest changes and the smallest move of "
                  f"f_H ({len(a['spoke_designs'])} in the JSON).</p>" + _table(
                      ["spokes", "crossings", "gauge [mm]", "f_H [Hz]", "k_H [N m/rad]", "stress per mrad [MPa]",
                       "squeal time within 2 bandwidths [%]", "keeps away", "fleet damage"],
                      [[("<b>current</b> " if r["current"] else "") + str(r["spoke_count"]), str(r["crossings"]),
                        f"{r['spoke_diameter_mm']:.2f}", f"{r['hub_frequency_hz']:.0f}", f"{r['k_h_n_m_per_rad']:.3g}",
                        f"{r['stress_per_rad_pa'] / 1e9:.1f}", f"{100 * r['near_fraction']:.1f}",
                        "yes" if r["keeps_away"] else "no", _fleet_text(r)] for r in rows]))
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in a["notes"])
    return (f"<section><h2>Wheel type {html.escape(a['wheel_type'])}: {html.escape(str(a['label']))}</h2>"
            f"<p>{verdict}</p>{facts}<img src=\"{html.escape(png)}\" alt=\"squeal time and fleet damage against the "
            f"hub–rim frequency\"><h3>Observed squeal (time-weighted)</h3>{obs}<h3>Hub–rim stiffness choices</h3>"
            f"{choices}{spokes}" + (f"<ul>{notes}</ul>" if notes else "") + "</section>")


PAGE_STYLE = """body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1em}td,th{border:1px solid #ccc;padding:.2em .5em;font-size:.9em}
th{background:#f3f3f3}img{max-width:100%}section{border-top:2px solid #888;margin-top:1.5em}
.note{color:#555;font-size:.9em}"""


def write_advice(store: EventStore, out_dir: Path, wheel_type: str | None = None) -> dict[str, Any]:
    """Write ``index.html``, one ``design_<type>.png`` per wheel type and ``design_advice.json`` into out_dir."""
    types, notes = collect(store, wheel_type)
    out_dir.mkdir(parents=True, exist_ok=True)
    sections, advices = [], []
    for name in sorted(types):
        advice = advise(types[name])
        png = f"design_{name}.png"
        advice_chart(advice, out_dir / png)
        sections.append(_section(advice, png))
        advice.pop("_plot")
        advice["chart"] = png
        advices.append(advice)
    result = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "store": str(store.path),
              "wheel_types": advices, "notes": notes}
    (out_dir / "design_advice.json").write_text(json.dumps(jsonable(result), indent=2) + "\n")
    body = "".join(sections) or "<p>No squeal events with a wheel type in the store.</p>"
    page = (f"<!doctype html><html><head><meta charset=\"utf-8\"><title>squealguard design advice</title>"
            f"<style>{PAGE_STYLE}</style></head><body><h1>Design advice from the fleet</h1>"
            "<p class=\"note\">For each wheel type: the squeal observed over all its recordings (each event's duration "
            "at its tracked frequency) against the hub–rim mode, the hub–rim stiffness that keeps the mode at least "
            f"{RESONANCE_MAX_BANDWIDTHS:g} half-power bandwidths from {100 - 100 * MAX_NEAR_FRACTION:g} % of that "
            "squeal time, and the Miner damage the fleet would have had under each choice (each event's twist scaled "
            "by the twin's hub–rim transfer; method and approximations: docs/design-advice.md).</p>"
            + "".join(f"<p class=\"note\">{html.escape(n)}</p>" for n in notes) + body + "</body></html>")
    (out_dir / "index.html").write_text(page)
    return result
