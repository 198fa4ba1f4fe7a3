"""What squealguard knows about a wheel: twin parameters, installation, geometry, S–N curve, sensors.

Taken, in order of precedence, from a configuration file (``--config``), the
recording's metadata (``squealguard.wheel.<wheel>`` records of an MCAP file) and
documented defaults. The configuration file format is in ``docs/configuration.md``.
"""

from __future__ import annotations

import json
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from squealguard.detectors.base import DetectorConfigError
from squealguard.detectors.compose import (
    DEFAULT_SQUEAL_PRESET,
    DetectorSettings,
    hub_mode_settings,
    squeal_settings,
)
from squealguard.detectors.squeal import SQUEAL_PRESETS
from squealguard.errors import InputError, UsageError
from squealguard.ingest.toml_file import read_toml
from squealguard.service.virtual_sensor import (
    VirtualSensorCalibration,
    check_sensor,
    check_wheel,
    load_calibration,
)
from squealguard.twin import BrakeParameters, ParameterError, preset
from squealguard.twin.fatigue import SNCurve
from squealguard.twin.linear import HUB_ROWS
from squealguard.twin.operating_point import BrakeInstallation
from squealguard.twin.sensors import DEFAULT_CALIPER, SENSOR_KEYS, SensorModel, coordinate_sensor, sensor_from_mapping
from squealguard.twin.sn_library import DEFAULT_SN_CURVE, library_curve
from squealguard.twin.wheel import WheelGeometry

DEFAULT_TWIN_PRESET = "bicycle"
DEFAULT_HUB_ACCEL_RADIUS_M = 0.008
CALIPER_COORDINATES = ("q4", "q5")
TWIN_HEALTH_FACTOR = 1.5  # measured/predicted twist outside [1/1.5, 1.5]: the twin disagrees
# Upper bounds far above any real wheel: a larger value is a typo or damage, not a wheel.
MAX_HUB_ACCEL_RADIUS_M = 2.0
MAX_STRESS_PER_RAD_PA = 1e14
MAX_MEAN_STRESS_PA = 1e10
MAX_TWIN_HEALTH_FACTOR = 1e6


@dataclass(frozen=True)
class WheelConfig:
    """Everything the twin stage needs for one wheel.

    Attributes
    ----------
    wheel
        Wheel name in channel names (``front``).
    wheel_id
        Identifier of the physical wheel whose life the store keeps.
    twin
        Base twin parameters (N0, Ω_R, μ, k3 are replaced at each operating point).
    hub_row
        ``corrected`` or ``paper``.
    installation
        Piston area, rolling radius, temperature dependence of μ and k3.
    geometry
        Spoke geometry, or None when unknown (then ``stress_per_rad_pa`` must be given).
    stress_per_rad_pa
        Strain-gauge calibration: spoke stress per radian of twist; overrides the geometry.
    mean_stress_pa
        Spoke preload stress; default from the geometry's spoke tension.
    sn_curve
        S–N curve of the spokes (assumed values unless configured).
    hub_accel_radius_m
        Radius of the hub tangential accelerometer.
    caliper_accel_coordinate
        Which twin coordinate the caliper accelerometer measures (``q4``: pad 1 in-plane).
    detectors
        Squeal detector and hub–rim identification settings: the squeal preset (``bicycle``: band
        from 0.5 kHz; ``default``: SAE J2521 1–16 kHz) with the ``[wheel.<name>.squeal]`` overrides,
        and the ``[wheel.<name>.hub_mode]`` settings.
    caliper_sensor
        The caliper accelerometer's model (``twin.sensors``; default axial at the pad's mean radius;
        ``caliper_accel_coordinate`` q4/q5 is the pad's radial model), docs/sensors.md.
    calibration
        The wheel's calibrated virtual sensor (``[wheel.<name>.sensors.caliper] calibration``), or None.
    full_scales
        Full scale of a sensor channel (physical units) by role, where known (``<role>_full_scale_m_s2``):
        the squeal detector looks for saturation near it only.
    sources
        Where each value came from (``config``, ``metadata``, ``default``).
    """

    wheel: str
    wheel_id: str
    twin: BrakeParameters
    hub_row: str = "corrected"
    installation: BrakeInstallation = field(default_factory=BrakeInstallation)
    geometry: WheelGeometry | None = None
    stress_per_rad_pa: float | None = None
    mean_stress_pa: float | None = None
    sn_curve: SNCurve = field(default_factory=SNCurve)
    hub_accel_radius_m: float = DEFAULT_HUB_ACCEL_RADIUS_M
    caliper_accel_coordinate: str = "q4"
    detectors: DetectorSettings = field(default_factory=DetectorSettings)
    twin_health_factor: float = TWIN_HEALTH_FACTOR
    caliper_sensor: SensorModel = DEFAULT_CALIPER
    calibration: VirtualSensorCalibration | None = None
    full_scales: Mapping[str, float] = field(default_factory=dict)
    sources: Mapping[str, str] = field(default_factory=dict)

    @property
    def stress_per_rad(self) -> tuple[float | None, str]:
        """Spoke stress per radian of twist and where it came from (None: unknown)."""
        if self.stress_per_rad_pa is not None:
            return self.stress_per_rad_pa, "strain-gauge calibration"
        if self.geometry is not None:
            return self.geometry.stress_per_rad_pa, "wheel geometry"
        return None, "missing: give [wheel.<name>.geometry] (spoke_count, crossings, rim_radius_m, " \
                     "flange_radius_m, flange_offset_m, spoke_diameter_m, youngs_modulus_pa, spoke_tension_n) " \
                     "or stress_per_rad_pa from a strain gauge"

    @property
    def squeal_preset(self) -> str:
        """The squeal detector preset the squeal settings start from."""
        return self.detectors.squeal_preset

    @property
    def preload_pa(self) -> float:
        if self.mean_stress_pa is not None:
            return self.mean_stress_pa
        if self.geometry is not None:
            return self.geometry.mean_stress_pa
        return 0.0

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (for reports and the state query)."""
        stress, stress_source = self.stress_per_rad
        return {
            "wheel": self.wheel, "wheel_id": self.wheel_id, "hub_row": self.hub_row,
            "twin": self.twin.as_dict(), "installation": self.installation.as_dict(),
            "geometry": None if self.geometry is None else self.geometry.as_dict(),
            "stress_per_rad_pa": stress, "stress_per_rad_source": stress_source,
            "mean_stress_pa": self.preload_pa, "sn_curve": self.sn_curve.as_dict(),
            "hub_accel_radius_m": self.hub_accel_radius_m,
            # the old key only where it is the model (a pad's radial sensor), null otherwise
            "caliper_accel_coordinate": (f"q{3 + self.caliper_sensor.pad}" if self.caliper_sensor.direction == "radial"
                                         else None),
            "caliper_sensor": {**self.caliper_sensor.as_dict(), "description": self.caliper_sensor.describe(self.twin)},
            "virtual_sensor_calibration": None if self.calibration is None else self.calibration.describe(),
            **self.detectors.describe(), "sources": dict(self.sources),
        }


def _json_field(record: Mapping[str, str], key: str, where: str) -> dict[str, Any] | None:
    raw = record.get(key)
    if raw in (None, ""):
        return None
    try:
        value = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise InputError(f"{where}: metadata '{key}' is not valid JSON: {exc}") from None
    if not isinstance(value, dict):
        raise InputError(f"{where}: metadata '{key}' must be a JSON object")
    return value


def _build(cls: type, values: Mapping[str, Any], where: str) -> Any:
    """``cls`` from a table, every value type-checked first (numbers finite, counts whole numbers)."""
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(sorted(names))}")
    hints = typing.get_type_hints(cls)
    checked = {key: _typed(value, hints[key], where, key) for key, value in values.items()}
    try:
        return cls(**checked)
    except (TypeError, ParameterError) as exc:
        raise UsageError(f"{where}: {exc}") from None


def _typed(value: Any, hint: Any, where: str, key: str) -> Any:
    """A table value checked against its field type ``float``, ``int`` or ``float | None``."""
    options = typing.get_args(hint) or (hint,)
    if options == (bool,):
        if not isinstance(value, bool):
            raise UsageError(f"{where}: {key} must be true or false, got {value!r}")
        return value
    if value is None and type(None) in options:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UsageError(f"{where}: {key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise UsageError(f"{where}: {key} must be a finite number, got {value!r}")
    if int in options and float not in options:
        if not float(value).is_integer():
            raise UsageError(f"{where}: {key} must be a whole number (it counts), got {value!r}")
        return int(value)
    return float(value)


def _number(value: Any, where: str, key: str, unit: str, *, low: float = 0.0, high: float = math.inf,
            strict: bool = True, hint: str = "") -> float:
    """``value`` as a finite float within its range, or one line naming ``where`` and ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UsageError(f"{where}: {key} must be a number in {unit}, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise UsageError(f"{where}: {key} must be a finite number in {unit}, got {number}")
    if number < low or (strict and number == low):
        raise UsageError(f"{where}: {key} must be {'>' if strict else '>='} {low:g} {unit}{hint}, got {number:g}")
    if number > high:
        raise UsageError(f"{where}: {key} must be at most {high:g} {unit}{hint}, got {number:g}")
    return number


_TOP_KEYS = {"wheel_id", "twin_preset", "hub_row", "hub_accel_radius_m", "caliper_accel_coordinate", "squeal_preset",
             "stress_per_rad_pa", "mean_stress_pa", "twin_health_factor", "twin", "installation", "geometry",
             "sn_curve", "squeal", "hub_mode", "sensors", "spoke_inertia",
             *(f"{role}_full_scale_m_s2" for role in ("caliper_accel", "hub_accel"))}
#: Sensor full scales a wheel description may give (key → channel role).
FULL_SCALE_KEYS = {f"{role}_full_scale_m_s2": role for role in ("caliper_accel", "hub_accel")}
MAX_FULL_SCALE_M_S2 = 1e7
_PRECEDENCE = {"config": 2, "metadata": 1, "default": 0}


def wheel_config(wheel: str, metadata: Mapping[str, str] | None = None, config: Mapping[str, Any] | None = None,
                 origin: str = "configuration", recording: str = "recording",
                 vehicle: str | None = None) -> WheelConfig:
    """Combine configuration file, recording metadata and defaults for one wheel.

    ``wheel_id`` defaults to ``<vehicle>/<wheel>`` (the wheel name alone without a vehicle), so that two
    vehicles' ``front`` wheels have two lives (docs/identity.md).
    """
    metadata = metadata or {}
    config = dict(config or {})
    where = f"{origin} [wheel.{wheel}]"
    unknown = sorted(set(config) - _TOP_KEYS)
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(sorted(_TOP_KEYS))}")
    meta_where = f"{recording}: metadata squealguard.wheel.{wheel}"
    sources: dict[str, str] = {}

    def pick(key: str, default: Any, convert=lambda v: v) -> Any:
        if key in config:
            sources[key] = "config"
            return config[key]
        if metadata.get(key) not in (None, ""):
            sources[key] = "metadata"
            try:
                return convert(metadata[key])
            except ValueError:
                raise InputError(f"{meta_where}: '{key}' = {metadata[key]!r} is not valid") from None
        sources[key] = "default"
        return default

    twin_preset = pick("twin_preset", DEFAULT_TWIN_PRESET)
    if not isinstance(twin_preset, str):
        raise UsageError(f"{meta_where if sources['twin_preset'] == 'metadata' else where}: twin_preset must be "
                         f"a preset name (a string), got {twin_preset!r}")
    twin_where = f"{meta_where if sources['twin_preset'] == 'metadata' else where} twin_preset"
    try:
        base = preset(twin_preset)
        meta_twin = _json_field(metadata, "twin_parameters", meta_where)
        if meta_twin and "twin" not in config:
            twin_where = f"{meta_where} 'twin_parameters'"
            base = BrakeParameters.from_mapping(meta_twin, base=base)
            sources["twin"] = "metadata"
        if "twin" in config:
            twin_where = f"{origin} [wheel.{wheel}.twin]"
            if not isinstance(config["twin"], Mapping):
                raise UsageError(f"{twin_where}: must be a table of twin parameters, got {config['twin']!r}")
            base = BrakeParameters.from_mapping(dict(config["twin"]), base=base)
            sources["twin"] = "config"
    except ParameterError as exc:
        raise UsageError(f"{twin_where}: {exc}") from None

    def table(key: str, cls: type) -> Any:
        if key in config:
            sources[key] = "config"
            if not isinstance(config[key], Mapping):
                raise UsageError(f"{where}: {key} must be a table [wheel.{wheel}.{key}], got {config[key]!r}")
            return _build(cls, dict(config[key]), f"{origin} [wheel.{wheel}.{key}]")
        meta = _json_field(metadata, key, meta_where)
        if meta is not None:
            sources[key] = "metadata"
            return _build(cls, meta, f"{meta_where} '{key}'")
        sources[key] = "default"
        return None

    installation = table("installation", BrakeInstallation) or BrakeInstallation()
    geometry = table("geometry", WheelGeometry)
    # k_H from the geometry with the spokes' inertia: asked for (spoke_inertia = true), or by default where the
    # wheel's geometry is known and nothing gives k_h itself (the wheel description's twin table, or a recording's
    # twin_parameters, which the simulator wrote with its own k_H); spoke_inertia = false keeps the twin's k_H
    if "spoke_inertia" in config and not isinstance(config["spoke_inertia"], bool):
        raise UsageError(f"{where}: spoke_inertia must be true or false, got {config['spoke_inertia']!r}")
    k_h_given = "k_h" in dict(config.get("twin") or {}) or (sources.get("twin") == "metadata" and "k_h" in meta_twin)
    apply_spokes = config.get("spoke_inertia", geometry is not None and not k_h_given)
    if apply_spokes:
        if geometry is None:
            raise UsageError(f"{where}: spoke_inertia = true needs the wheel's geometry ([wheel.{wheel}.geometry])")
        if "k_h" in dict(config.get("twin") or {}):
            raise UsageError(f"{where}: spoke_inertia = true derives k_h from the geometry: do not also set twin.k_h")
        from squealguard.twin.spokes import SpokeSet

        k_eff = SpokeSet(geometry).effective_k_h(base.phi)  # ζ_H kept: d_H scaled with √k_H
        base = base.replace(k_h=k_eff, d_h=base.d_h * math.sqrt(k_eff / base.k_h))
        sources["k_h"] = "spoke_inertia"
    if isinstance(config.get("sn_curve"), str):  # sn_curve = "en1993_cat50": a curve of the S–N library
        sources["sn_curve"] = "config"
        try:
            sn_curve = library_curve(config["sn_curve"])
        except ParameterError as exc:
            raise UsageError(f"{where}: sn_curve: {exc}") from None
    else:
        sn_curve = table("sn_curve", SNCurve) or library_curve(DEFAULT_SN_CURVE)
    hub_row = pick("hub_row", "corrected")
    if hub_row not in HUB_ROWS:
        raise UsageError(f"{meta_where if sources['hub_row'] == 'metadata' else where}: hub_row must be one of "
                         f"{', '.join(HUB_ROWS)}, got {hub_row!r}")
    coordinate = pick("caliper_accel_coordinate", "q4")
    if coordinate not in CALIPER_COORDINATES:
        raise UsageError(f"{meta_where if sources['caliper_accel_coordinate'] == 'metadata' else where}: "
                         f"caliper_accel_coordinate must be one of {', '.join(CALIPER_COORDINATES)}, "
                         f"got {coordinate!r}")

    def number(key: str, default: float | None, unit: str, **limits: Any) -> float | None:
        """A numeric key from the configuration or the metadata, type- and range-checked."""
        value = pick(key, default, float)
        if value is None:
            return None
        return _number(value, meta_where if sources[key] == "metadata" else where, key, unit, **limits)

    radius = number("hub_accel_radius_m", DEFAULT_HUB_ACCEL_RADIUS_M, "m", high=MAX_HUB_ACCEL_RADIUS_M,
                    hint=" (the hub accelerometer sits off the axis)")
    caliper_sensor, radius, calibration, accepted_wheel_id = _sensors(wheel, config, metadata, origin, meta_where,
                                                                      sources, base, coordinate, radius)
    detectors = _detector_settings(wheel, config, metadata, origin, meta_where, pick, sources)
    stress = number("stress_per_rad_pa", None, "Pa/rad", high=MAX_STRESS_PER_RAD_PA)
    mean = number("mean_stress_pa", None, "Pa", strict=False, high=MAX_MEAN_STRESS_PA)
    health_factor = number("twin_health_factor", TWIN_HEALTH_FACTOR, "(a ratio)", low=1.0, strict=False,
                           high=MAX_TWIN_HEALTH_FACTOR)
    full_scales = {}
    for key, role in FULL_SCALE_KEYS.items():
        value = number(key, None, "m/s²", high=MAX_FULL_SCALE_M_S2)
        if value is not None:
            full_scales[role] = float(value)
    preload = mean if mean is not None else (geometry.mean_stress_pa if geometry is not None else 0.0)
    if preload >= sn_curve.ultimate_strength_pa:
        raise UsageError(f"{where}: the spoke's mean stress {preload / 1e6:.4g} MPa (preload) is at or above the "
                         f"S–N curve's ultimate_strength_pa {sn_curve.ultimate_strength_pa / 1e6:.4g} MPa: the spoke "
                         "would fail at rest; check [sn_curve] ultimate_strength_pa and the spoke tension")
    if "wheel_id" in config and not (isinstance(config["wheel_id"], str) and config["wheel_id"].strip()):
        raise UsageError(f"{where}: wheel_id must be a non-empty string, got {config['wheel_id']!r}")
    wheel_id = str(pick("wheel_id", f"{vehicle}/{wheel}" if vehicle else wheel))
    if calibration is not None:  # learnt on this wheel, or another wheel's accepted by its id
        calibration = check_wheel(calibration, wheel_id, accepted_wheel_id,
                                  f"{origin} [wheel.{wheel}.sensors.caliper] calibration")
    return WheelConfig(
        wheel=wheel,
        wheel_id=wheel_id,
        twin=base,
        hub_row=hub_row,
        installation=installation,
        geometry=geometry,
        stress_per_rad_pa=None if stress is None else float(stress),
        mean_stress_pa=None if mean is None else float(mean),
        sn_curve=sn_curve,
        hub_accel_radius_m=radius,
        caliper_accel_coordinate=coordinate,
        detectors=detectors,
        twin_health_factor=health_factor,
        caliper_sensor=caliper_sensor,
        calibration=calibration,
        full_scales=full_scales,
        sources=sources,
    )


def _sensors(wheel: str, config: Mapping[str, Any], metadata: Mapping[str, str], origin: str, meta_where: str,
             sources: dict[str, str], twin: BrakeParameters, coordinate: str, radius: float,
             ) -> tuple[SensorModel, float, VirtualSensorCalibration | None, str | None]:
    """The caliper sensor model, the hub radius, the calibration and the other wheel's id it is accepted from
    (``calibration_wheel_id``; None: it must be this wheel's) from ``[wheel.<name>.sensors]`` (docs/sensors.md).

    Precedence: the configuration's ``[sensors.caliper]``, its ``caliper_accel_coordinate``, the metadata's
    ``caliper_sensor``, its ``caliper_accel_coordinate``, else axial at the pad's mean radius.
    """
    where = f"{origin} [wheel.{wheel}.sensors]"
    table = config.get("sensors", {})
    if not isinstance(table, Mapping):
        raise UsageError(f"{origin} [wheel.{wheel}]: sensors must be a table [wheel.{wheel}.sensors.caliper], "
                         f"got {table!r}")
    unknown = sorted(set(table) - {"caliper", "hub"})
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: caliper, hub")
    caliper = table.get("caliper", {})
    hub = table.get("hub", {})
    for name, value in (("caliper", caliper), ("hub", hub)):
        if not isinstance(value, Mapping):
            raise UsageError(f"{where}: {name} must be a table [wheel.{wheel}.sensors.{name}], got {value!r}")
    calibration_file = caliper.get("calibration")
    model_keys = {k: v for k, v in caliper.items() if k not in ("calibration", "calibration_wheel_id")}
    try:
        if model_keys:
            sources["caliper_sensor"] = "config"
            sensor = sensor_from_mapping(dict(model_keys))
        elif sources.get("caliper_accel_coordinate") == "config":
            sources["caliper_sensor"] = "config"
            sensor = coordinate_sensor(coordinate)
        elif _json_field(metadata, "caliper_sensor", meta_where) is not None:
            sources["caliper_sensor"] = "metadata"
            where = f"{meta_where} 'caliper_sensor'"
            sensor = sensor_from_mapping(dict(_json_field(metadata, "caliper_sensor", meta_where) or {}))
        elif sources.get("caliper_accel_coordinate") == "metadata":
            sources["caliper_sensor"] = "metadata"
            sensor = coordinate_sensor(coordinate)
        else:
            sources["caliper_sensor"] = "default"
            sensor = DEFAULT_CALIPER
    except ParameterError as exc:
        raise UsageError(f"{where}: caliper: {exc}") from None
    if sensor.measures_twist:
        raise UsageError(f"{where}: caliper: a hub tangential sensor is the hub accelerometer (give it as "
                         f"[wheel.{wheel}.sensors.hub]), not the caliper's")
    if hub:
        hub_where = f"{origin} [wheel.{wheel}.sensors.hub]"
        unknown = sorted(set(hub) - set(SENSOR_KEYS))
        if unknown:
            raise UsageError(f"{hub_where}: unknown key(s) {', '.join(unknown)}; valid: mount, direction, radius_m")
        if hub.get("mount", "hub") != "hub" or hub.get("direction", "tangential") != "tangential":
            raise UsageError(f"{hub_where}: the hub channel must be mount = \"hub\", direction = \"tangential\" "
                             "(the sensor that measures the hub–rim twist)")
        if "radius_m" in hub:
            hub_radius = _number(hub["radius_m"], hub_where, "radius_m", "m", high=MAX_HUB_ACCEL_RADIUS_M)
            if sources.get("hub_accel_radius_m") == "config" and hub_radius != radius:
                raise UsageError(f"{hub_where}: radius_m {hub_radius:g} m disagrees with hub_accel_radius_m "
                                 f"{radius:g} m of [wheel.{wheel}]; give it once")
            radius = hub_radius
            sources["hub_accel_radius_m"] = "config"
    calibration = None
    if calibration_file is not None:
        cal_where = f"{origin} [wheel.{wheel}.sensors.caliper] calibration"
        if not (isinstance(calibration_file, str) and calibration_file.strip()):
            raise UsageError(f"{cal_where}: must be a file name, got {calibration_file!r}")
        path = Path(calibration_file)
        if not path.is_absolute() and Path(origin).is_file():
            path = Path(origin).parent / path
        calibration = load_calibration(path, cal_where)
        check_sensor(calibration, sensor, twin, cal_where)
        sources["calibration"] = "config"
    accepted = caliper.get("calibration_wheel_id")  # another wheel's calibration, accepted for this one
    if accepted is not None and (calibration is None or not (isinstance(accepted, str) and accepted.strip())):
        raise UsageError(f"{origin} [wheel.{wheel}.sensors.caliper] calibration_wheel_id: "
                         + ("needs a calibration file (calibration = \"FILE\")" if calibration is None
                            else f"must be the calibration's wheel id (a string), got {accepted!r}"))
    return sensor, radius, calibration, accepted


def _detector_settings(wheel: str, config: Mapping[str, Any], metadata: Mapping[str, str], origin: str,
                       meta_where: str, pick: Any, sources: dict[str, str]) -> DetectorSettings:
    """The wheel's detector settings: ``squeal_preset``, ``[wheel.<name>.squeal]``, ``[wheel.<name>.hub_mode]``.

    A ``preset`` in the squeal table and ``squeal_preset`` are the same setting: the one from the
    source of higher precedence wins; given both in one source, they must agree.
    """
    # without a squeal preset, the wheel's twin preset names the squeal band (car 1–16 kHz, bicycle 0.5–10 kHz)
    twin_preset = config.get("twin_preset", metadata.get("twin_preset"))
    preset = pick("squeal_preset", twin_preset if twin_preset in SQUEAL_PRESETS else DEFAULT_SQUEAL_PRESET)
    default_where = "the twin preset's squeal preset" if preset == twin_preset else "the default squeal preset"
    preset_where = {"config": f"{origin} [wheel.{wheel}] squeal_preset", "default": default_where,
                    "metadata": f"{meta_where} 'squeal_preset'"}[sources["squeal_preset"]]

    def table(key: str) -> tuple[Any, str, str]:
        """(values, where, source) of a detector table from the configuration or the metadata (JSON)."""
        if key in config:
            return config[key], f"{origin} [wheel.{wheel}.{key}]", "config"
        meta = _json_field(metadata, key, meta_where)
        if meta is not None:
            return meta, f"{meta_where} '{key}'", "metadata"
        return {}, "", "default"

    squeal, squeal_where, sources["squeal"] = table("squeal")
    hub, hub_where, sources["hub_mode"] = table("hub_mode")
    if isinstance(squeal, Mapping) and "preset" in squeal:
        rank, table_rank = _PRECEDENCE[sources["squeal_preset"]], _PRECEDENCE[sources["squeal"]]
        if rank == table_rank and squeal["preset"] != preset:
            raise DetectorConfigError(f"{squeal_where} preset: {squeal['preset']!r} disagrees with {preset_where} "
                                      f"{preset!r}; give the squeal preset once")
        if rank > table_rank:
            squeal = {k: v for k, v in squeal.items() if k != "preset"}
    preset, squeal_config = squeal_settings(squeal, squeal_where or f"{origin} [wheel.{wheel}.squeal]", preset,
                                            preset_where)
    if isinstance(squeal, Mapping) and "band_hz" in squeal:
        squeal_origin = f"{squeal_where} band_hz"
    elif isinstance(squeal, Mapping) and "preset" in squeal:
        squeal_origin = f"{squeal_where} preset = {preset!r}"
    else:
        squeal_origin = f"{preset_where} {preset!r}" if sources["squeal_preset"] == "default" \
            else f"{preset_where} = {preset!r}"
    hub_config = hub_mode_settings(hub, hub_where or f"{origin} [wheel.{wheel}.hub_mode]")
    hub_origin = (f"{hub_where} search_band_hz" if "search_band_hz" in hub else hub_where) \
        or "the default hub-mode settings"
    return DetectorSettings(preset, squeal_config, hub_config, squeal_origin, hub_origin,
                            squeal_band_explicit=isinstance(squeal, Mapping) and "band_hz" in squeal)


@dataclass(frozen=True)
class MonitorConfig:
    """A configuration file: vehicle, wheels, channel mapping file."""

    vehicle: str | None = None
    wheels: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    mapping: str | None = None
    origin: str = "defaults"


def load_monitor_config(path: str | Path | None) -> MonitorConfig:
    """Read a ``--config`` TOML file (see docs/configuration.md)."""
    if path is None:
        return MonitorConfig()
    data = read_toml(path)
    known = {"vehicle", "wheel", "mapping"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UsageError(f"{path}: unknown top-level key(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
    wheels = data.get("wheel", {})
    if not isinstance(wheels, dict) or not all(isinstance(v, dict) for v in wheels.values()):
        raise UsageError(f"{path}: [wheel.<name>] tables expected, e.g. [wheel.front]")
    for key in ("vehicle", "mapping"):
        value = data.get(key)
        if value is not None and not (isinstance(value, str) and value.strip()):
            raise UsageError(f"{path}: {key} must be a non-empty string, got {value!r}")
    mapping = data.get("mapping")
    if mapping is not None:
        mapping = str((Path(path).parent / mapping).resolve()) if not Path(mapping).is_absolute() else mapping
    return MonitorConfig(vehicle=data.get("vehicle"), wheels=wheels, mapping=mapping, origin=str(path))


def with_overrides(config: WheelConfig, **values: Any) -> WheelConfig:
    return replace(config, **values)
