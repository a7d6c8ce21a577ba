"""The one configuration model of dampwatch.

Loaded once, from YAML (``config/default.yaml`` unless told otherwise), then overridden
by environment variables ``DAMPWATCH_<SECTION>__<FIELD>`` (for example
``DAMPWATCH_BUS__CHANNEL=can1`` or ``DAMPWATCH_ALARMS__ZETA2_LOW=0.18``; how they are read:
``service.config_env``). Every model
forbids unknown keys, so a misspelt setting is an error, not a silent default. The loaded
object is passed down explicitly: there is no module-level config.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal, get_origin

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, model_validator

from service.config_base import (
    DEFAULT_CONFIG_PATH,
    DEFAULT_DBC_PATH,
    ENV_NOT_SETTINGS,
    ENV_PREFIX,
    REPO_ROOT,
    ROLES,
    Float,
    Int,
    _Section,
)
from service.config_can import BusConfig, CanConfig, PositionConfig, RoleLayout
from service.config_env import environment_values, merged
from service.config_file import read_config_file
from service.config_vehicle import TWODOF_KEYS, BendingConfig, VehicleConfig
from service.errors import ConfigError

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "DEFAULT_DBC_PATH",
    "ENV_NOT_SETTINGS",
    "ENV_PREFIX",
    "REPO_ROOT",
    "ROLES",
    "TWODOF_KEYS",
    "AlarmConfig",
    "BandConfig",
    "BendingConfig",
    "BusConfig",
    "CanConfig",
    "ClockConfig",
    "Config",
    "DiagnoseConfig",
    "Eq18Constants",
    "EstimateConfig",
    "MetricsConfig",
    "MqttConfig",
    "PositionConfig",
    "QualityConfig",
    "RoleLayout",
    "StoreConfig",
    "VehicleConfig",
    "WindowConfig",
    "env_overrides",
    "load_config",
]



class ClockConfig(_Section):
    """Per-node sample clock recovery (counter + reception timestamps)."""

    max_ppm: Float = Field(200.0, ge=0, le=5000, description="largest crystal error accepted")
    max_jitter_s: Float = Field(0.005, ge=0, le=0.5, description="largest reception jitter")
    fit_span_s: Float = Field(60.0, ge=5, le=600, description="history used for the clock fit")
    settle_stderr_s: Float = Field(
        60e-6, gt=0, le=1e-3,
        description="a sample instant is trusted (settled) when its standard error is at most this; "
                    "the bogie/body pair's timing error is carried into the ζ2 interval",
    )


class WindowConfig(_Section):
    length_s: Float = Field(60.0, ge=10, le=600)
    hop_s: Float = Field(10.0, ge=1, le=600)
    buffer_s: Float = Field(60.0, ge=10, le=600, description="ring buffer length per channel")
    interpolation: Literal["linear", "cubic"] = Field("cubic", description="alignment on the common grid")
    max_gap_samples: Int = Field(2, ge=1, le=10, description=(
        "largest sample step every node bridges by interpolation (a node packing k samples per "
        "frame also bridges one short lost frame)"))

    @model_validator(mode="after")
    def _fits_buffer(self) -> WindowConfig:
        if self.length_s > self.buffer_s:
            raise ValueError("window.length_s must not exceed window.buffer_s")
        return self


class BandConfig(_Section):
    low_hz: Float = Field(5.0, gt=0, le=100)
    high_hz: Float = Field(12.0, gt=0, le=100)
    order: Int = Field(4, ge=1, le=10, description="Butterworth order (applied zero-phase)")

    @model_validator(mode="after")
    def _ordered(self) -> BandConfig:
        if not self.low_hz < self.high_hz:
            raise ValueError("band.low_hz must be below band.high_hz")
        return self


class QualityConfig(_Section):
    max_missing_fraction: Float = Field(0.05, ge=0, le=1)
    max_saturated_fraction: Float = Field(0.001, ge=0, le=1)
    min_channel_std: Float = Field(1e-3, ge=0, description="m/s²; below it a channel is stuck")
    min_bogie_band_rms: Float = Field(0.05, ge=0, description="m/s² in band; train standing")
    min_coherence: Float = Field(0.5, ge=0, le=1, description="mean bogie/body band coherence")
    speed_min_kmh: Float = Field(20.0, ge=0, le=500)
    speed_max_kmh: Float = Field(250.0, ge=0, le=500)
    require_speed: bool = Field(False, description="invalid when no speed frame was seen")
    max_band_gain: Float = Field(1.5, gt=0, description="|H body/bogie| in band above it: swapped wiring")
    min_phase_lead: Float = Field(0.05, ge=0, le=1, description="mean sin(arg H) above it: implausible")


class Eq18Constants(_Section):
    a: Float = 0.03167
    b: Float = 0.46062
    r: Float = Field(0.31583, gt=0)


class EstimateConfig(_Section):
    mapping: Literal["eq18", "model", "weighted"] = "eq18"
    interval: Literal["random", "random+mapping"] = Field(
        "random+mapping", description="random: rho's random error and the timing error; +mapping: also spans the "
        "other reading (weighted for eq18 and model, eq18 for weighted)")
    eq18: Eq18Constants = Eq18Constants()
    confidence: Float = Field(0.90, gt=0.5, lt=1.0)
    coherence_correction: bool = Field(
        True, description="read zeta2 from rho / sqrt(coherent share of the body's band power): "
        "sensor noise otherwise reads as extra damping")
    calibration: Path | None = Field(
        None, description="calibration file (dampwatch commission): each position's band and "
        "rho -> zeta2 mapping per speed; replaces band and mapping")


class AlarmConfig(_Section):
    zeta2_low: Float = Field(0.20, gt=0, le=2)
    zeta2_high: Float = Field(0.45, gt=0, le=2)
    hysteresis: Float = Field(0.02, ge=0, le=0.5)
    raise_windows: Int = Field(3, ge=1, le=100)
    clear_windows: Int = Field(3, ge=1, le=100)
    sensor_fault_windows: Int = Field(2, ge=1, le=100)

    @model_validator(mode="after")
    def _ordered(self) -> AlarmConfig:
        if not self.zeta2_low < self.zeta2_high:
            raise ValueError("alarms.zeta2_low must be below alarms.zeta2_high")
        return self


class StoreConfig(_Section):
    path: Path | None = Field(None, description="SQLite file; None keeps no store")
    synchronous: Literal["normal", "full"] = Field(
        "normal", description="normal: committed windows survive a crash or kill -9; full: also a power cut"
    )
    busy_timeout_s: Float = Field(5.0, gt=0, le=600, description="wait for a concurrent writer")
    retention_days: Float | None = Field(
        None, gt=0, description="drop windows this much older than the newest one; None keeps all"
    )


class MqttConfig(_Section):
    """Credentials and TLS files come from the environment (see README), never the CLI."""

    enabled: bool = False
    host: str = Field("127.0.0.1", min_length=1)
    port: Int = Field(1883, ge=1, le=65535)
    vehicle_id: str = Field("vehicle-1", min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    topic_prefix: str = Field("dampwatch", min_length=1)
    qos: Int = Field(1, ge=0, le=2)
    tls: bool = False
    ca_file: Path | None = Field(None, description="CA bundle; None uses the system's")
    cert_file: Path | None = Field(None, description="client certificate (mutual TLS)")
    key_file: Path | None = Field(None, description="client key (mutual TLS)")
    username: str | None = None
    password: SecretStr | None = Field(None, description="DAMPWATCH_MQTT__PASSWORD; never in a file")
    keepalive_s: Int = Field(30, ge=5, le=3600)
    client_id: str | None = Field(None, description="default dampwatch-<vehicle_id>")
    reconnect_min_s: Float = Field(1.0, gt=0, le=600)
    reconnect_max_s: Float = Field(60.0, gt=0, le=3600)
    health_interval_s: Float = Field(30.0, gt=0, le=3600, description="health topic publish period")
    max_handed: Int = Field(500, ge=1, le=100_000, description="outbox messages handed to paho at once")
    flush_timeout_s: Float = Field(5.0, ge=0, le=600, description="wait for acks at close")

    @model_validator(mode="after")
    def _consistent(self) -> MqttConfig:
        """Settings that contradict each other, refused at load (``config --check`` sees them)."""
        if self.password is not None and self.username is None:
            raise ValueError("mqtt.password is set without mqtt.username")
        if (self.cert_file is None) != (self.key_file is None):
            raise ValueError("mqtt.cert_file and mqtt.key_file go together")
        if not self.tls and any(f is not None for f in (self.ca_file, self.cert_file, self.key_file)):
            raise ValueError("mqtt: TLS files are configured but mqtt.tls is false")
        return self


class MetricsConfig(_Section):
    """Prometheus endpoint; bound to loopback unless ``host`` says otherwise (e.g. 0.0.0.0)."""

    enabled: bool = False
    host: str = Field("127.0.0.1", min_length=1)
    port: Int = Field(9108, ge=0, le=65535, description="0 picks a free port")


class DiagnoseConfig(_Section):
    """Tuning of ``dampwatch diagnose`` (offline); each default is the documented method."""

    nperseg: Int = Field(1024, ge=64, le=65536,
                         description="Welch segment: 0.2 Hz bins at 200 Hz resolve a 1 %-damped 8 Hz mode")
    f_min_hz: Float = Field(0.4, gt=0, le=50, description="below: too little track energy for a usable FRF")
    f_max_hz: Float = Field(30.0, gt=0, le=100, description="above: out of the suspension's range")
    settle_s: Float = Field(10.0, ge=0, le=600, description="simulation start-up transient dropped")
    model_floor: Float = Field(0.01, ge=0, le=1, description="relative model-error floor added to the H1 random error")
    amplitude_classes: Int = Field(2, ge=2, le=10, description="damper-velocity classes of the amplitude test")
    amplitude_window_s: Float = Field(15.0, gt=0, le=600, description="excitation level averaged over this")
    block_s: Float = Field(30.0, gt=0, le=3600, description="held-out split: alternating blocks")
    margin_rel: Float = Field(0.02, ge=0, le=1,
                              description="held-out chi2 must improve by this fraction of the baseline")
    margin_abs: Float = Field(12.0, ge=0, description="... and by at least this much")
    band_width_hz: Float = Field(1.0, gt=0, le=50, description="width of the bands tested for mismatch")
    band_alpha: Float = Field(1e-3, gt=0, lt=1, description="family-wise false-alarm probability of the band test")
    amplitude_alpha: Float = Field(1e-4, gt=0, lt=1, description="significance of an unmodelled amplitude dependence")
    asymmetry_t: Float = Field(6.0, gt=0, description="|t| of the rebound/compression asymmetry regression")
    asymmetry_min: Float = Field(0.05, ge=0, le=10, description="... and relative damping difference above this")
    unexplained_reduced_chi2: Float = Field(1.6, gt=0,
                                            description="chosen model still this far above the noise: unexplained")
    nominal_uncertainty: Float = Field(0.10, ge=0, le=1, description="configured m1, m2, Ω1, Ω2 known to ± this")
    wheelbase_m: Float = Field(2.56, gt=0, le=20, description="bogie wheelbase 2a (Y32: 2.56 m)")
    max_delay_s: Float = Field(0.05, gt=0, le=1, description="sensor skew searched within ±")
    max_nfev_coarse: Int = Field(30, ge=1, le=10000)
    max_nfev: Int = Field(10, ge=1, le=10000)
    max_held_out: Int = Field(3, ge=1, le=20)
    max_nfev_held_out: Int = Field(4, ge=1, le=10000)


class Config(BaseModel):
    """Everything dampwatch can be told. Sections mirror ``config/default.yaml``."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    def __init__(self, /, **data: Any) -> None:
        """``data`` (the file's values) with the ``DAMPWATCH_*`` environment over it, so that a
        ``Config()`` sees the environment as a loaded file does; variables that name no
        setting are passed over here (``load_config`` refuses them, naming them)."""
        known = {var: parts for var, parts, problem in _settings_variables(os.environ) if problem is None}
        super().__init__(**merged(data, environment_values(known, os.environ, type(self))))

    vehicle: VehicleConfig = VehicleConfig()
    bus: BusConfig = BusConfig()
    can: CanConfig = CanConfig()
    clock: ClockConfig = ClockConfig()
    window: WindowConfig = WindowConfig()
    band: BandConfig = BandConfig()
    quality: QualityConfig = QualityConfig()
    estimate: EstimateConfig = EstimateConfig()
    alarms: AlarmConfig = AlarmConfig()
    store: StoreConfig = StoreConfig()
    mqtt: MqttConfig = MqttConfig()
    metrics: MetricsConfig = MetricsConfig()
    diagnose: DiagnoseConfig = DiagnoseConfig()

    @model_validator(mode="after")
    def _band_below_nyquist(self) -> Config:
        """Samples at ``can.sample_rate_hz`` hold nothing at or above half that rate: a band
        reaching there cannot be designed, and would fail only when the first window comes."""
        fs = self.can.sample_rate_hz
        if not self.band.high_hz < fs / 2:
            raise ValueError(f"band.high_hz ({self.band.high_hz:g} Hz) must be below half of can.sample_rate_hz "
                             f"({fs:g} Hz)")
        return self

    @model_validator(mode="after")
    def _speed_required_and_present(self) -> Config:
        """``quality.require_speed`` with no speed message would make every window ``no_speed``."""
        if self.quality.require_speed and self.can.speed_message is None:
            raise ValueError("quality.require_speed is true but can.speed_message is null (no speed on this bus)")
        return self


def _env_problem(parts: list[str]) -> str | None:
    """Why the setting path ``parts`` (lower case) reaches no setting, or None if it does.

    A path may stop at a section or field (its value is then JSON or a scalar), go into a
    nested model (``estimate.eq18.a``) or into a free mapping (``bus.options.<key>``).
    """
    model: type[BaseModel] = Config
    for depth, part in enumerate(parts):
        where = ".".join(parts[:depth]) or "the configuration"
        if part not in model.model_fields:
            known = ", ".join(model.model_fields)
            return f"{where} has no {'section' if depth == 0 else 'field'} {part!r} (known: {known})"
        annotation = model.model_fields[part].annotation
        if depth == len(parts) - 1 or get_origin(annotation) is dict:
            return None
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return f"{'.'.join(parts[:depth + 1])} has no parts; set it as a whole"
        model = annotation
    return None


def _settings_variables(environ: Mapping[str, str]) -> Iterator[tuple[str, tuple[str, ...], str | None]]:
    """Each ``DAMPWATCH_*`` settings variable in ``environ`` (sorted), the setting path it
    names (lower case: matching is case-insensitive) and why it reaches none, or None."""
    for var in sorted(environ):
        if not var.upper().startswith(ENV_PREFIX) or var.upper() in ENV_NOT_SETTINGS:
            continue
        parts = var[len(ENV_PREFIX):].lower().split("__")
        yield var, tuple(parts), _env_problem(parts)


def env_overrides(environ: Mapping[str, str]) -> dict[str, tuple[str, ...]]:
    """Each ``DAMPWATCH_*`` settings variable in ``environ`` and the setting path it sets.

    A variable that matches no setting is refused, naming it: a misspelt section
    (``DAMPWATCH_NOSECTION__X``) must not be ignored while a misspelt file key is refused.
    """
    found: dict[str, tuple[str, ...]] = {}
    for var, parts, problem in _settings_variables(environ):
        if problem is not None:
            raise ConfigError(f"environment variable {var} names no setting: {problem} "
                              f"(`dampwatch config --env` lists them)")
        found[var] = parts
    return found


def _env_note(loc: tuple[str, ...], env: Mapping[str, tuple[str, ...]]) -> tuple[str | None, list[str]]:
    """The variable that certainly supplied the value at ``loc`` (it sets exactly that
    setting, and no other variable touches it), and every variable touching ``loc``."""
    touching = [v for v, p in env.items() if p[:len(loc)] == loc or loc[:len(p)] == p]
    exact = touching[0] if len(touching) == 1 and env[touching[0]] == loc else None
    return exact, touching


def _format_validation_error(err: ValidationError, source: str,
                             env: Mapping[str, tuple[str, ...]] | None = None) -> str:
    """One line per error naming the field and, when the environment set it, the variable:
    an override that is wrong must not be blamed on the file."""
    env = env or {}
    lines: list[str] = []
    blamed_env = False
    for e in err.errors():
        loc = tuple(str(p).lower() for p in e["loc"])
        field = ".".join(str(p) for p in e["loc"]) or "<root>"
        exact, touching = _env_note(loc, env)
        blamed_env = blamed_env or bool(touching)
        note = f"{', '.join(touching)} {'is' if len(touching) == 1 else 'are'} set" if touching else ""
        got = e.get("input")
        if isinstance(got, dict):  # a section's own check: its message names the fields, and
            lines.append(f"  {field}: {e['msg']}" + (f" ({note})" if note else ""))  # echoing the
            continue  # section would echo its secrets
        shown = "********" if field.endswith("password") else repr(got)
        origin = f" from {exact}" if exact else (f"; {note}" if note else "")
        lines.append(f"  {field}: {e['msg']} (got {shown}{origin})")
    where = f"{source} or the environment" if blamed_env else source
    return "\n".join([f"invalid configuration in {where}:", *lines])


def load_config(path: Path | str | None = None) -> Config:
    """Read YAML at ``path`` (default ``config/default.yaml``), apply env overrides, validate.

    Relative paths inside the file (``can.dbc``, ``store.path``) are resolved against the
    file's own folder, so a config works from any working directory.
    """
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    data = read_config_file(path)
    env = env_overrides(os.environ)
    base = path.resolve().parent
    for section, key in (("can", "dbc"), ("estimate", "calibration"), ("store", "path")):
        part = data.get(section)
        if isinstance(part, dict) and isinstance(part.get(key), str) and not Path(part[key]).is_absolute():
            part[key] = os.path.normpath(base / part[key])
    try:
        return Config(**data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, str(path), env)) from exc
