"""Short simulated drives of one wheel whose caliper signal comes from the axial sensor model (issue 16).

The wheel is the demo's (bicycle preset, cold pads k3 1.545e6 N/m, k3 −0.196 %/K): cold squeal sits on the
hub–rim mode, warm squeal below it. ``calibration`` sweeps the disc temperature through both; ``fleet`` has
one resonant and one off-resonance drag. The disc amplitude is 8 µm (the caliper sees ≈ 900 m/s², inside the
±2048 m/s² full scale).
"""

from __future__ import annotations

from pathlib import Path

from squealguard.ingest.source import Source, open_source

from squealguard.service.assembly import run_info, wheel_configs
from squealguard.service.pipeline import Pipeline
from squealguard.service.wheel_config import MonitorConfig
from squealguard.sim.drive import Drive
from squealguard.sim.scenario import load_scenario
from squealguard.sim.writers import McapSink

_COMMON = """
[drive]
name = "{name}"
preset = "bicycle"
wheel = "front"
wheel_id = "front"
vehicle_id = "fleet-bicycle-07"
sample_rate_hz = 25600
seed = {seed}
ramp_s = 0.2
tail_s = 0.6

[squeal]
limit_cycle_um = 8.0
seed_fraction = 1e-3
onset_growth_rate_per_s = 40.0
release_decay_rate_per_s = 80.0

[twin]
k3 = 1.545e6
{twin}
[installation]
piston_area_m2 = 3.0e-4
k3_relative_per_kelvin = -1.96e-3

[disturbances]
dropout = false
clipping = false

[sensors.caliper]
mount = "caliper"
direction = "axial"
"""

#: Applications of each drive kind: (start_s, duration_s, pressure_bar, speed_kmh, temperature_c).
DRIVES: dict[str, list[tuple[float, float, float, float, list[float]]]] = {
    "calibration": [(0.3, 4.0, 20.0, 40.0, [20.0, 60.0]), (5.0, 3.0, 20.0, 35.0, [60.0, 140.0])],
    "fleet": [(0.3, 2.0, 20.0, 40.0, [22.0, 24.0]), (3.0, 2.0, 22.0, 30.0, [110.0, 112.0])],
}


def scenario_text(kind: str, seed: int, twin: str = "") -> str:
    """The scenario of a drive kind; ``twin``: more lines of its [twin] table (``k_h = 4.59e4``: another wheel)."""
    text = _COMMON.format(name=f"virtual-sensor-{kind}", seed=seed, twin=twin)
    for start, duration, pressure, speed, temperature in DRIVES[kind]:
        text += (f"\n[[application]]\nstart_s = {start}\nduration_s = {duration}\npressure_bar = {pressure}\n"
                 f"speed_kmh = {speed}\ntemperature_c = {temperature}\n")
    return text


def simulate(kind: str, seed: int, directory: Path, twin: str = "") -> tuple[Path, dict]:
    """Simulate one drive into ``directory``: the MCAP's path and the ground truth (``twin``: see scenario_text)."""
    toml = Path(directory) / f"scenario-{kind}-{seed}.toml"  # not FILE.toml: that is a sidecar
    toml.write_text(scenario_text(kind, seed, twin), encoding="utf-8")
    drive = Drive(load_scenario(toml))
    path = Path(directory) / f"{kind}-{seed}.mcap"
    sink = McapSink(path)
    sink.open(drive)
    try:
        for chunk in drive.chunks():
            sink.write(chunk)
        truth = drive.ground_truth()
        sink.close(truth)
    except BaseException:
        sink.abort()
        raise
    return path, truth


class WithoutHub(Source):
    """A recording with its hub accelerometer channels left out (a fleet vehicle's view of the drive)."""

    def __init__(self, inner: Source) -> None:
        super().__init__(inner.name, inner.mapping, inner.window)
        self.inner = inner
        self.format_name = inner.format_name

    @property
    def channels(self) -> dict:
        return {name: info for name, info in self.inner.channels.items() if not name.endswith("/hub_accel")}

    def metadata(self) -> dict:
        return self.inner.metadata()

    def _items(self, report):
        for item in self.inner:
            if not item.channel.endswith("/hub_accel"):
                yield item


def run(path: Path, config: MonitorConfig | None = None, hub: bool = True) -> list[dict]:
    """The closed squeal events' data of a recording through the whole pipeline (no store, no sinks), in time
    order, each with its ``start_ns``."""
    source: Source = open_source(path)
    if not hub:
        source = WithoutHub(source)
    wheels, vehicle = wheel_configs(source, config or MonitorConfig(), str(path))
    result = Pipeline(source, wheels, run_info(path.stem, vehicle, wheels, str(path), live=False), None, None).run()
    closed = {e.event_id: e for e in result.events if e.kind == "squeal" and e.end_ns is not None}
    return [{**e.data, "start_ns": e.start_ns} for e in sorted(closed.values(), key=lambda e: e.start_ns)]
