"""The one configuration model of dampwatch.

Loaded once, from YAML (``config/default.yaml`` unless told otherwise), then overridden
by environment variables ``DAMPWATCH_<SECTION>__<FIELD>`` (for example
``DAMPWATCH_BUS__CHANNEL=can1`` or ``DAMPWATCH_ALARMS__ZETA2_LOW=0.18``). Every model
forbids unknown keys, so a misspelt setting is an error, not a silent default. The loaded
object is passed down explicitly: there is no module-level config.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from service.errors import ConfigError


def _find_home() -> Path:
    """The folder holding ``config/`` and ``dbc/``: $DAMPWATCH_HOME, else the source tree
    (editable install, checkout), else the working directory (``pip install .`` elsewhere)."""
    env = os.environ.get("DAMPWATCH_HOME")
    if env:
        return Path(env)
    source_tree = Path(__file__).resolve().parents[1]
    if (source_tree / "config" / "default.yaml").is_file():
        return source_tree
    return Path.cwd()


REPO_ROOT = _find_home()
DEFAULT_CONFIG_PATH = REPO_ROOT / "config" / "default.yaml"
DEFAULT_DBC_PATH = REPO_ROOT / "dbc" / "dampwatch.dbc"
ENV_PREFIX = "DAMPWATCH_"


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class VehicleConfig(_Section):
    """Nominal 2DOF parameters per wheelset share (paper eq. 14/15, labels corrected)."""

    m1_kg: float = Field(485.0, gt=0, le=1e5, description="bogie mass per wheelset")
    m2_kg: float = Field(9000.0, gt=0, le=1e6, description="car-body mass per wheelset")
    omega1_rad_s: float = Field(38.0, gt=0, le=1000, description="primary natural frequency")
    omega2_rad_s: float = Field(8.2, gt=0, le=1000, description="secondary natural frequency")
    zeta1: float = Field(0.1, gt=0, le=2.0, description="primary damping ratio (nominal)")
    zeta2: float = Field(0.3, gt=0, le=2.0, description="secondary damping ratio (nominal)")


class BusConfig(_Section):
    """Any python-can interface; extra keyword arguments go to ``can.Bus`` unchanged."""

    interface: str = Field("socketcan", min_length=1)
    channel: str = Field("can0", min_length=1)
    bitrate: int | None = Field(None, ge=10_000, le=8_000_000)
    options: dict[str, Any] = Field(default_factory=dict)
    reconnect_initial_s: float = Field(0.5, gt=0, le=60)
    reconnect_max_s: float = Field(30.0, gt=0, le=3600)


class PositionConfig(_Section):
    """One damper position: the DBC message names of its three nodes."""

    name: str = Field(min_length=1, max_length=32)
    axle: str = Field(min_length=1)
    bogie: str = Field(min_length=1)
    body: str = Field(min_length=1)


def _default_positions() -> list[PositionConfig]:
    names = [("1", "")] + [(str(k), f"_{k}") for k in (2, 3, 4)]
    return [
        PositionConfig(name=n, axle=f"AXLE_ACCEL{s}", bogie=f"BOGIE_ACCEL{s}", body=f"BODY_ACCEL{s}")
        for n, s in names
    ]


class CanConfig(_Section):
    dbc: Path = DEFAULT_DBC_PATH
    positions: list[PositionConfig] = Field(default_factory=_default_positions, min_length=1)
    speed_message: str = "VEHICLE_SPEED"
    sample_rate_hz: float = Field(200.0, gt=0, le=10_000, description="nominal node rate")

    @model_validator(mode="after")
    def _unique_positions(self) -> CanConfig:
        names = [p.name for p in self.positions]
        if len(set(names)) != len(names):
            raise ValueError(f"position names must be unique, got {names}")
        return self


class ClockConfig(_Section):
    """Per-node sample clock recovery (counter + reception timestamps)."""

    max_ppm: float = Field(200.0, ge=0, le=5000, description="largest crystal error accepted")
    max_jitter_s: float = Field(0.005, ge=0, le=0.5, description="largest reception jitter")
    fit_span_s: float = Field(60.0, ge=5, le=600, description="history used for the clock fit")
    settle_stderr_s: float = Field(
        60e-6, gt=0, le=1e-3,
        description="a sample instant is trusted (settled) when its standard error is at most this; "
                    "the bogie/body pair's timing error is carried into the ζ2 interval",
    )


class WindowConfig(_Section):
    length_s: float = Field(60.0, ge=10, le=600)
    hop_s: float = Field(10.0, ge=1, le=600)
    buffer_s: float = Field(60.0, ge=10, le=600, description="ring buffer length per channel")
    interpolation: Literal["linear", "cubic"] = Field("cubic", description="alignment on the common grid")
    max_gap_samples: int = Field(2, ge=1, le=10, description="largest sample step bridged by interpolation")

    @model_validator(mode="after")
    def _fits_buffer(self) -> WindowConfig:
        if self.length_s > self.buffer_s:
            raise ValueError("window.length_s must not exceed window.buffer_s")
        return self


class BandConfig(_Section):
    low_hz: float = Field(5.0, gt=0, le=100)
    high_hz: float = Field(12.0, gt=0, le=100)
    order: int = Field(4, ge=1, le=10, description="Butterworth order (applied zero-phase)")

    @model_validator(mode="after")
    def _ordered(self) -> BandConfig:
        if not self.low_hz < self.high_hz:
            raise ValueError("band.low_hz must be below band.high_hz")
        return self


class QualityConfig(_Section):
    max_missing_fraction: float = Field(0.05, ge=0, le=1)
    max_saturated_fraction: float = Field(0.001, ge=0, le=1)
    min_channel_std: float = Field(1e-3, ge=0, description="m/s²; below it a channel is stuck")
    min_bogie_band_rms: float = Field(0.05, ge=0, description="m/s² in band; train standing")
    min_coherence: float = Field(0.5, ge=0, le=1, description="mean bogie/body band coherence")
    speed_min_kmh: float = Field(20.0, ge=0, le=500)
    speed_max_kmh: float = Field(250.0, ge=0, le=500)
    require_speed: bool = Field(False, description="invalid when no speed frame was seen")
    max_band_gain: float = Field(1.5, gt=0, description="|H body/bogie| in band above it: swapped wiring")
    min_phase_lead: float = Field(0.05, ge=0, le=1, description="mean sin(arg H) above it: implausible")


class Eq18Constants(_Section):
    a: float = 0.03167
    b: float = 0.46062
    r: float = Field(0.31583, gt=0)


class EstimateConfig(_Section):
    mapping: Literal["eq18", "model", "weighted"] = "eq18"
    interval: Literal["random", "random+mapping"] = Field(
        "random+mapping", description="random: rho's random error and the timing error; +mapping: also spans the other reading "
        "(weighted for eq18 and model, eq18 for weighted)")
    eq18: Eq18Constants = Eq18Constants()
    confidence: float = Field(0.90, gt=0.5, lt=1.0)
    coherence_correction: bool = Field(
        True, description="read zeta2 from rho / sqrt(coherent share of the body's band power): "
        "sensor noise otherwise reads as extra damping")


class AlarmConfig(_Section):
    zeta2_low: float = Field(0.20, gt=0, le=2)
    zeta2_high: float = Field(0.45, gt=0, le=2)
    hysteresis: float = Field(0.02, ge=0, le=0.5)
    raise_windows: int = Field(3, ge=1, le=100)
    clear_windows: int = Field(3, ge=1, le=100)
    sensor_fault_windows: int = Field(2, ge=1, le=100)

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
    busy_timeout_s: float = Field(5.0, gt=0, le=600, description="wait for a concurrent writer")
    retention_days: float | None = Field(
        None, gt=0, description="drop windows this much older than the newest one; None keeps all"
    )


class MqttConfig(_Section):
    """Credentials and TLS files come from the environment (see README), never the CLI."""

    enabled: bool = False
    host: str = Field("127.0.0.1", min_length=1)
    port: int = Field(1883, ge=1, le=65535)
    vehicle_id: str = Field("vehicle-1", min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    topic_prefix: str = Field("dampwatch", min_length=1)
    qos: int = Field(1, ge=0, le=2)
    tls: bool = False
    ca_file: Path | None = Field(None, description="CA bundle; None uses the system's")
    cert_file: Path | None = Field(None, description="client certificate (mutual TLS)")
    key_file: Path | None = Field(None, description="client key (mutual TLS)")
    username: str | None = None
    password: SecretStr | None = Field(None, description="DAMPWATCH_MQTT__PASSWORD; never in a file")
    keepalive_s: int = Field(30, ge=5, le=3600)
    client_id: str | None = Field(None, description="default dampwatch-<vehicle_id>")
    reconnect_min_s: float = Field(1.0, gt=0, le=600)
    reconnect_max_s: float = Field(60.0, gt=0, le=3600)
    health_interval_s: float = Field(30.0, gt=0, le=3600, description="health topic publish period")
    max_handed: int = Field(500, ge=1, le=100_000, description="outbox messages handed to paho at once")
    flush_timeout_s: float = Field(5.0, ge=0, le=600, description="wait for acks at close")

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
    port: int = Field(9108, ge=0, le=65535, description="0 picks a free port")


class DiagnoseConfig(_Section):
    """Tuning of ``dampwatch diagnose`` (offline); each default is the documented method."""

    nperseg: int = Field(1024, ge=64, le=65536, description="Welch segment: 0.2 Hz bins at 200 Hz resolve a 1 %-damped 8 Hz mode")
    f_min_hz: float = Field(0.4, gt=0, le=50, description="below: too little track energy for a usable FRF")
    f_max_hz: float = Field(30.0, gt=0, le=100, description="above: out of the suspension's range")
    settle_s: float = Field(10.0, ge=0, le=600, description="simulation start-up transient dropped")
    model_floor: float = Field(0.01, ge=0, le=1, description="relative model-error floor added to the H1 random error")
    amplitude_classes: int = Field(2, ge=2, le=10, description="damper-velocity classes of the amplitude test")
    amplitude_window_s: float = Field(15.0, gt=0, le=600, description="excitation level averaged over this")
    block_s: float = Field(30.0, gt=0, le=3600, description="held-out split: alternating blocks")
    margin_rel: float = Field(0.02, ge=0, le=1, description="held-out chi2 must improve by this fraction of the baseline")
    margin_abs: float = Field(12.0, ge=0, description="... and by at least this much")
    band_width_hz: float = Field(1.0, gt=0, le=50, description="width of the bands tested for mismatch")
    band_alpha: float = Field(1e-3, gt=0, lt=1, description="family-wise false-alarm probability of the band test")
    amplitude_alpha: float = Field(1e-4, gt=0, lt=1, description="significance of an unmodelled amplitude dependence")
    asymmetry_t: float = Field(6.0, gt=0, description="|t| of the rebound/compression asymmetry regression")
    asymmetry_min: float = Field(0.05, ge=0, le=10, description="... and relative damping difference above this")
    unexplained_reduced_chi2: float = Field(1.6, gt=0, description="chosen model still this far above the noise: unexplained")
    nominal_uncertainty: float = Field(0.10, ge=0, le=1, description="configured m1, m2, Ω1, Ω2 known to ± this")
    wheelbase_m: float = Field(2.56, gt=0, le=20, description="bogie wheelbase 2a (Y32: 2.56 m)")
    max_delay_s: float = Field(0.05, gt=0, le=1, description="sensor skew searched within ±")
    max_nfev_coarse: int = Field(30, ge=1, le=10000)
    max_nfev: int = Field(10, ge=1, le=10000)
    max_held_out: int = Field(3, ge=1, le=20)
    max_nfev_held_out: int = Field(4, ge=1, le=10000)


class Config(BaseSettings):
    """Everything dampwatch can be told. Sections mirror ``config/default.yaml``."""

    model_config = SettingsConfigDict(
        extra="forbid", frozen=True, env_prefix=ENV_PREFIX, env_nested_delimiter="__"
    )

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

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        # The environment overrides the YAML file (passed in as init kwargs).
        return (env_settings, init_settings)


def _format_validation_error(err: ValidationError, source: str) -> str:
    lines = [f"invalid configuration in {source}:"]
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "<root>"
        got = e.get("input")
        if isinstance(got, dict):  # a section's own check: its message names the fields, and
            lines.append(f"  {field}: {e['msg']}")  # echoing the section would echo its secrets
            continue
        shown = "********" if field.endswith("password") else repr(got)
        lines.append(f"  {field}: {e['msg']} (got {shown})")
    return "\n".join(lines)


def load_config(path: Path | str | None = None) -> Config:
    """Read YAML at ``path`` (default ``config/default.yaml``), apply env overrides, validate.

    Relative paths inside the file (``can.dbc``, ``store.path``) are resolved against the
    file's own directory's parent, so a config works from any working directory.
    """
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping, got {type(data).__name__}")
    base = path.resolve().parent.parent
    can = data.get("can")
    if isinstance(can, dict) and isinstance(can.get("dbc"), str) and not Path(can["dbc"]).is_absolute():
        can["dbc"] = str(base / can["dbc"])
    store = data.get("store")
    if isinstance(store, dict) and isinstance(store.get("path"), str) and not Path(store["path"]).is_absolute():
        store["path"] = str(base / store["path"])
    try:
        return Config(**data)
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, str(path))) from exc
