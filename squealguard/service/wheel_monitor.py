"""One wheel's monitor: brake context, squeal detector, hub–rim mode identification,
resonance and twin stage, fed with the wheel's stream items in order.

The detectors are composed from the wheel's configuration in one place
(``squealguard.detectors.compose``); the monitor wires them to the twin stage through their
public methods only: it pauses the hub–rim identification while a squeal is open or waiting
for its post-roll, and asks the twin stage how far its accelerometer data has come.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np

from squealguard.detectors.compose import compose_wheel_detectors
from squealguard.detectors.events import Event
from squealguard.ingest.blocks import NS_PER_S, StreamItem
from squealguard.service.twin_stage import EDGE_S, TwinStage
from squealguard.service.wheel_config import WheelConfig
from squealguard.twin import modal_analysis
from squealguard.twin.twist import MAX_SAMPLE_MAGNITUDE, band_envelope

STATE_EVENTS = 10
ONSET_LOOKBACK_S = 0.3
ONSET_PEAK_WINDOW_S = 1.0
ONSET_BAND_HZ = 30.0
ONSET_FRACTION = 0.1
ONSET_BIN_S = 0.01  # the squeal's level: the upper quartile of the medians of 10 ms bins ...
ONSET_LEVEL_QUANTILE = 0.75  # ... so that an impact (a few bins) cannot be the reference


class WheelMonitor:
    """Detectors and twin stage of one wheel."""

    def __init__(self, config: WheelConfig, roles: Iterable[str], prior_damage: float = 0.0) -> None:
        self.config = config
        self.twin_hub_mode = modal_analysis(config.twin, config.hub_row).hub_mode
        self.detectors = compose_wheel_detectors(config.wheel, roles, config.detectors, self.twin_hub_mode,
                                                 config.full_scales)
        self.context = self.detectors.context
        self.squeal = self.detectors.squeal
        self.hub_mode = self.detectors.hub_mode
        self.resonance = self.detectors.resonance
        self.twin = TwinStage(config, self.context, prior_damage)
        self._open: dict[str, Event] = {}
        self._pending_close: list[Event] = []
        self.latest_events: deque[dict[str, Any]] = deque(maxlen=STATE_EVENTS)
        #: The wheel's risk from the store (``WheelRisk.to_json``, docs/risk.md), set by the pipeline at the
        #: start, at each closed squeal event and at the end; None without a store.
        self.risk: dict[str, Any] | None = None

    def feed(self, item: StreamItem) -> list[Event]:
        self.context.feed(item)
        self.twin.feed(item)
        raw = self.detectors.feed(item)
        return self._handle(raw) + self._due_closes(force=False)

    def flush(self) -> list[Event]:
        raw = self.detectors.flush()
        return self._handle(raw) + self._due_closes(force=True)

    def _handle(self, raw: list[Event]) -> list[Event]:
        out: list[Event] = []
        for event in raw:
            if event.kind != "squeal":
                out.append(event)
                continue
            event = self.resonance.assess(event)
            if event.is_open:
                event = self.twin.on_open(event.with_data(None, detected_ns=event.start_ns))
                self._open[self._key(event)] = event
                out.append(event)
            else:
                opened = self._open.pop(self._key(event), None)
                if opened is not None:
                    event = event.with_data(None, detected_ns=opened.data["detected_ns"])
                    carried = {k: v for k, v in opened.data.items() if k.startswith("twin_") or k == "hub_row"}
                    event = event.with_data(None, **{k: v for k, v in carried.items() if k not in event.data})
                    event = Event(event.kind, event.wheel, event.start_ns, event.end_ns, event.channel, event.data,
                                  event.degraded, tuple(dict.fromkeys(opened.provenance + event.provenance)))
                self._pending_close.append(event)
        self._pause_hub_mode_while_squealing()
        return out

    def _pause_hub_mode_while_squealing(self) -> None:
        """A squeal open or waiting for its post-roll is not quiet data for the hub–rim identification."""
        if self._open or self._pending_close:
            self.hub_mode.pause("squeal")
        else:
            self.hub_mode.resume()

    def unfinished_detections_ns(self) -> list[int]:
        """Detection times of the squeal events still open or waiting for their post-roll (a batch window
        runs on until those it owns are closed)."""
        return [int(e.data.get("detected_ns") or e.start_ns) for e in (*self._open.values(), *self._pending_close)]

    @staticmethod
    def _key(event: Event) -> tuple[str, int]:
        return event.channel, int(event.data["index"])

    def _refine_onset(self, event: Event) -> Event:
        """Start of the squeal where its envelope first reached 1/10 of the level it then grew to.

        The detector's first frame is an 80 ms window and fires at whatever level the tone
        first stands out of the background; the envelope of the band around the tone in the
        buffered samples places the onset to the sample, relative to the level the squeal
        reached: ``ONSET_FRACTION`` of its steady level within ``ONSET_PEAK_WINDOW_S`` after the
        detection, the upper quartile of the envelope's 10 ms medians (a robust level: an impact
        ringing near the squeal frequency during that second is a few bins and is not the
        reference, as the envelope's maximum was). The onset is the last sample below that
        fraction before the envelope first reaches the level. Done when the event closes; the
        open event carries the detector's provisional start.
        """
        role = self.squeal.channel.partition("/")[2]
        detected = int(event.data.get("detected_ns") or event.start_ns)
        pieces = self.twin.recent_samples(role, detected - round(ONSET_LOOKBACK_S * NS_PER_S),
                                          min(event.end_ns, detected + round(ONSET_PEAK_WINDOW_S * NS_PER_S)))
        if not pieces:
            return event
        t0_ns, rate, samples = pieces[-1]
        detected_at = max(0, round((detected - t0_ns) * rate / NS_PER_S))
        bad = np.flatnonzero(~(np.abs(samples[:detected_at]) <= MAX_SAMPLE_MAGNITUDE))  # NaN, inf, absurd
        if bad.size:  # nothing is known of the signal there: the onset is not placed before it
            cut = int(bad[-1]) + 1
            t0_ns, samples = t0_ns + round(cut * NS_PER_S / rate), samples[cut:]
        track = event.data.get("frequency_track") or [[0.0, event.data["frequency_hz"]]]
        f = float(track[0][1])  # the frequency at the start: a squeal may sweep
        band = (max(1.0, f - ONSET_BAND_HZ), min(f + ONSET_BAND_HZ, 0.49 * rate))
        envelope = band_envelope(samples, rate, band)
        edge = min(round(0.02 * rate), envelope.size // 4)
        first = max(0, round((detected - t0_ns) * rate / NS_PER_S))
        usable = envelope[: envelope.size - edge]
        if first >= usable.size:
            return event
        after = usable[first:]
        step = max(1, round(ONSET_BIN_S * rate))
        count = after.size // step
        medians = np.median(after[:count * step].reshape(count, step), axis=1) if count else after
        level = float(np.quantile(medians, ONSET_LEVEL_QUANTILE))
        peak_index = first + int(np.argmax(after >= level))  # where the envelope first reaches the level
        below = np.flatnonzero(usable[edge:peak_index] < ONSET_FRACTION * level)
        if below.size == 0:
            return event
        onset_ns = t0_ns + round((edge + int(below[-1]) + 1) * NS_PER_S / rate)
        return Event(event.kind, event.wheel, onset_ns, event.end_ns, event.channel,
                     {**event.data, "detected_ns": detected, "detected_start_s": detected / NS_PER_S}, event.degraded,
                     (*event.provenance, f"onset: envelope at {ONSET_FRACTION:g} of its level "
                                         f"(band {band[0]:.0f}–{band[1]:.0f} Hz)"))

    def _due_closes(self, force: bool) -> list[Event]:
        """Closed events whose post-roll (EDGE_S after the end) has arrived on the accelerometers."""
        out, waiting = [], []
        for event in self._pending_close:
            if force or self.twin.latest_ns >= event.end_ns + round(EDGE_S * NS_PER_S):
                out.append(self.twin.on_close(self._refine_onset(event)))
            else:
                waiting.append(event)
        self._pending_close = waiting
        self._pause_hub_mode_while_squealing()
        return out

    def state(self) -> dict[str, Any]:
        latest = self.hub_mode.latest
        return {
            "wheel_id": self.config.wheel_id,
            "operating_point": self.twin.operating_point_now(),
            **self.twin.life.facts(),  # cumulative_damage, damage_this_run (None when unknown), known parts
            "risk": self.risk,
            "distance_km": self.context.distance_km,
            "hub_mode": None if latest is None else {
                "frequency_hz": latest.frequency_hz, "frequency_std_hz": latest.frequency_std_hz,
                "damping_ratio": latest.damping_ratio, "source": "identified"},
            "hub_mode_twin_hz": self.twin_hub_mode.natural_frequency_hz,
            "open_events": len(self._open),
            "latest_events": list(self.latest_events),
            "brake_applications": len(self.context.applications),
        }
