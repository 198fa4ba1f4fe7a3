"""Brake context of a wheel: pressure, speed, temperature and brake applications.

Fed with the slow channels' sample blocks; answers what the brake was doing
over a time interval (for annotating events) and numbers the brake
applications (pressure rising above ``pressure_on_bar``).

NaN, infinite and absurdly large values are not a brake state: they are left out (counted in
``bad_values``), as are blocks at a sample rate no stage can work at (``skipped``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from squealguard.detectors.base import MAX_SAMPLE_MAGNITUDE, SkipLog, sample_rate_problem
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock

#: A reduction without ndarray.max's Python wrapper (is_braking runs for every batch of the squeal detector).
_MAXIMUM = np.maximum.reduce
CONTEXT_ROLES = ("brake_pressure", "wheel_speed", "disc_temperature")


@dataclass(frozen=True)
class Application:
    """One brake application: pressure above the on-threshold, and its brake state (set when it ends)."""

    index: int
    start_ns: int
    end_ns: int | None
    pressure_mean_bar: float | None = None
    speed_start_kmh: float | None = None
    speed_end_kmh: float | None = None
    temperature_mean_c: float | None = None


class BrakeContext:
    """Streaming tracker of a wheel's brake state.

    Parameters
    ----------
    wheel
        Wheel name; blocks of channels ``<wheel>/<role>`` are used.
    pressure_on_bar, pressure_off_bar
        Hysteresis thresholds of a brake application.
    history_s
        How much history is kept for interval queries.
    """

    def __init__(self, wheel: str, pressure_on_bar: float = 1.0, pressure_off_bar: float = 0.5,
                 history_s: float = 600.0) -> None:
        self.wheel = wheel
        self.pressure_on_bar = pressure_on_bar
        self.pressure_off_bar = pressure_off_bar
        self.history_ns = int(history_s * NS_PER_S)
        self._history: dict[str, deque[tuple[np.ndarray, np.ndarray]]] = {r: deque() for r in CONTEXT_ROLES}
        self._pressure_peaks: deque[float] = deque()  # the largest pressure of each block in the pressure history
        self.latest_ns: dict[str, int] = {}
        self.applications: list[Application] = []
        self._applied = False
        self._distance_km = 0.0
        self.bad_values: dict[str, int] = {}  # per role: NaN, infinite or absurd values left out
        self.skipped = SkipLog("brake context")

    @property
    def distance_km(self) -> float | None:
        """Distance covered so far from the wheel speed (km; None without a wheel speed channel).

        The speed samples integrated over their own sample period: data missing in a gap covers no distance.
        """
        return self._distance_km if "wheel_speed" in self.latest_ns else None

    @property
    def has_pressure(self) -> bool:
        return "brake_pressure" in self.latest_ns

    def wants(self, channel: str) -> str | None:
        """The role of ``channel`` if this tracker uses it."""
        wheel, _, role = channel.partition("/")
        return role if wheel == self.wheel and role in CONTEXT_ROLES else None

    def feed(self, item: SampleBlock | Gap) -> None:
        if isinstance(item, Gap):
            return
        role = self.wants(item.channel)
        if role is None or item.n_samples == 0:
            return
        problem = sample_rate_problem(item.sample_rate_hz)
        if problem is not None:
            self.skipped.skip(item, problem)
            return
        self.skipped.resume()
        times = item.t0_ns + np.round(np.arange(item.n_samples) * (NS_PER_S / item.sample_rate_hz)).astype(np.int64)
        values = np.asarray(item.samples, dtype=float)
        good = np.isfinite(values) & (np.abs(values) <= MAX_SAMPLE_MAGNITUDE)
        if not good.all():
            self.bad_values[role] = self.bad_values.get(role, 0) + int(values.size - np.count_nonzero(good))
            times, values = times[good], values[good]
            if not values.size:
                return
        history = self._history[role]
        history.append((times, values))
        pressure = role == "brake_pressure"
        if pressure:
            self._pressure_peaks.append(float(values.max()))
        self.latest_ns[role] = int(times[-1])
        while history and history[0][0][-1] < times[-1] - self.history_ns:
            history.popleft()
            if pressure:
                self._pressure_peaks.popleft()
        if role == "brake_pressure":
            self._track_applications(times, values)
        elif role == "wheel_speed":
            self._distance_km += float(np.abs(values).sum()) / item.sample_rate_hz / 3600.0  # km/h × h

    def _track_applications(self, times: np.ndarray, values: np.ndarray) -> None:
        for t, p in zip(times, values, strict=True):
            if not self._applied and p >= self.pressure_on_bar:
                self._applied = True
                self.applications.append(Application(len(self.applications), int(t), None))
            elif self._applied and p < self.pressure_off_bar:
                self._applied = False
                last = self.applications[-1]
                self.applications[-1] = Application(last.index, last.start_ns, int(t),
                                                    **self._brake_state(last.start_ns, int(t)))

    def _brake_state(self, start_ns: int, end_ns: int) -> dict[str, float | None]:
        """Mean pressure, first and last speed, mean temperature over an application (what has arrived)."""
        pressure = self.values("brake_pressure", start_ns, end_ns)
        speed = self.values("wheel_speed", start_ns, end_ns)
        temperature = self.values("disc_temperature", start_ns, end_ns)
        return {"pressure_mean_bar": float(pressure.mean()) if pressure.size else None,
                "speed_start_kmh": float(speed[0]) if speed.size else None,
                "speed_end_kmh": float(speed[-1]) if speed.size else None,
                "temperature_mean_c": float(temperature.mean()) if temperature.size else None}

    def application_rows(self) -> list[dict[str, float | int | None]]:
        """Every application with its brake state (one still in progress: up to the latest pressure sample).

        What the report classes applications by (drag or deceleration, cold, warm or hot): the denominators of
        the occurrence per class.
        """
        rows = []
        for app in self.applications:
            state = {"pressure_mean_bar": app.pressure_mean_bar, "speed_start_kmh": app.speed_start_kmh,
                     "speed_end_kmh": app.speed_end_kmh, "temperature_mean_c": app.temperature_mean_c}
            if app.end_ns is None:
                state = self._brake_state(app.start_ns, self.latest_ns.get("brake_pressure", app.start_ns))
            rows.append({"index": app.index, "start_ns": app.start_ns, "end_ns": app.end_ns, **state})
        return rows

    def values(self, role: str, start_ns: int, end_ns: int) -> np.ndarray:
        """Samples of ``role`` with times in [start_ns, end_ns]."""
        parts = []
        for t, v in reversed(self._history[role]):  # queries are about the recent past: stop early
            if t[-1] < start_ns:
                break
            if t[0] <= end_ns:  # a block's times ascend: its part by two binary searches, not two masks
                parts.append(v[t.searchsorted(start_ns, "left"):t.searchsorted(end_ns, "right")])
        return np.concatenate(parts[::-1]) if parts else np.empty(0)

    def value_at(self, role: str, time_ns: int) -> float | None:
        """The last sample of ``role`` at or before ``time_ns`` (None if unknown)."""
        for t, v in reversed(self._history[role]):
            if t[0] <= time_ns:
                index = int(np.searchsorted(t, time_ns, side="right")) - 1
                return float(v[index])
        return None

    def is_braking(self, start_ns: int, end_ns: int) -> bool | None:
        """Whether the pressure reached the on-threshold in the interval (None: no pressure channel)."""
        if not self.has_pressure:
            return None
        # what values() would gather, block by block: a block wholly inside the interval answers by its largest
        # pressure, one that straddles an end by its part inside (the detector asks this for every batch)
        on, found = self.pressure_on_bar, False
        for (t, v), peak in zip(reversed(self._history["brake_pressure"]), reversed(self._pressure_peaks),
                                strict=True):
            if t[-1] < start_ns:
                break
            if t[0] > end_ns:
                continue
            if start_ns <= t[0] and t[-1] <= end_ns:
                if peak >= on:
                    return True
                found = True
                continue
            part = v[t.searchsorted(start_ns, "left"):t.searchsorted(end_ns, "right")]
            if part.size:
                if _MAXIMUM(part) >= on:
                    return True
                found = True
        if not found:
            last = self.value_at("brake_pressure", end_ns)
            return None if last is None else last >= self.pressure_on_bar
        return False

    def application_at(self, time_ns: int) -> int | None:
        """Index of the brake application in progress at ``time_ns``."""
        for app in reversed(self.applications):
            if app.start_ns <= time_ns and (app.end_ns is None or time_ns <= app.end_ns):
                return app.index
            if app.start_ns < time_ns - self.history_ns:
                break
        return None

    def summary(self, start_ns: int, end_ns: int) -> dict[str, float | int | None]:
        """Brake context over an interval: mean and max pressure, mean, first and last speed, mean temperature."""
        out: dict[str, float | int | None] = {}
        for role, key, unit in (("brake_pressure", "pressure", "bar"), ("wheel_speed", "speed", "kmh"),
                                ("disc_temperature", "temperature", "c")):
            values = self.values(role, start_ns, end_ns)
            out[f"{key}_mean_{unit}"] = float(values.mean()) if values.size else None
            if role == "brake_pressure":
                out[f"{key}_max_{unit}"] = float(values.max()) if values.size else None
            if role == "wheel_speed":  # drag (steady) or deceleration: the report's brake-application classes
                out["speed_start_kmh"] = float(values[0]) if values.size else None
                out["speed_end_kmh"] = float(values[-1]) if values.size else None
        out["application"] = self.application_at(start_ns)
        return out
