"""The one configuration model of dampwatch.

Loaded once, from YAML (``config/default.yaml`` unless told otherwise), then overridden
by environment variables ``DAMPWATCH_<SECTION>__<FIELD>`` (for example
``DAMPWATCH_BUS__CHANNEL=can1`` or ``DAMPWATCH_ALARMS__ZETA2_LOW=0.18``). Every model
forbids unknown keys, so a misspelt setting is an error, not a silent default. The loaded
object is passed down explicitly: there is no module-level config.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, get_origin

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, SecretStr, ValidationError, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict
from pydantic_settings.exceptions import SettingsError

from service.config_file import read_config_file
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
# DAMPWATCH_* variables that are not settings (read by _find_home; set by the systemd unit
# and the Dockerfile): every other DAMPWATCH_* variable must name a setting.
ENV_NOT_SETTINGS = frozenset({"DAMPWATCH_HOME"})
ROLES: tuple[str, ...] = ("axle", "bogie", "body")  # the node messages of one position


def _refuse_bool(value: Any) -> Any:
    """YAML reads ``true`` as a bool and pydantic would take it as 1: a number written as
    ``true`` is a mistake, not a 1. Strings (the environment's ``"4"``) still parse."""
    if isinstance(value, bool):
        raise ValueError("must be a number, not a boolean")
    return value


Int = Annotated[int, BeforeValidator(_refuse_bool)]
Name = Annotated[str, Field(min_length=1)]
Float = Annotated[float, BeforeValidator(_refuse_bool)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BendingConfig(_Section):
    """First vertical bending of the car body (``vehicle.bending`` of the full model)."""

    freq_hz: Float = Field(gt=0, le=100, description="natural frequency")
    zeta: Float = Field(ge=0, le=1, description="modal damping ratio")
    modal_mass_kg: Float = Field(gt=0, le=1e7, description="modal mass of the mode shape as scaled")
    shape_pivot: Float = Field(ge=-10, le=10, description="mode shape at the pivots (where the body sensors sit)")


# The keys of ``model: full``; without them the vehicle is the 2DOF share of today's keys.
FULL_VEHICLE_KEYS: tuple[str, ...] = (
    "body_mass_kg", "body_pitch_inertia_kgm2", "bogie_spacing_m", "bogie_mass_kg",
    "bogie_pitch_inertia_kgm2", "wheelbase_m", "primary_k_n_m", "primary_c_ns_m",
    "secondary_k_n_m", "secondary_c_ns_m",
)
TWODOF_KEYS: tuple[str, ...] = ("m1_kg", "m2_kg", "omega1_rad_s", "omega2_rad_s", "zeta1", "zeta2")


class VehicleConfig(_Section):
    """The vehicle: ``model: 2dof`` (default) gives the 2DOF parameters per wheelset share
    (paper eq. 14/15, labels corrected); ``model: full`` gives the full vertical vehicle,
    from which the 2DOF share keys are derived (m1 = m_b/2, m2 = M/4, Ω1² = 2k_p/m_b,
    Ω2² = 2k_s/M, ζ1, ζ2 = c_s/(2·sqrt(k_s·M/2))) so that every 2DOF reader keeps working
    and ζ2 keeps the meaning of the alarm limits. Writing a 2DOF key with ``model: full``,
    or a full key with ``model: 2dof``, is refused: one of them would be silently ignored."""

    model: Literal["2dof", "full"] = Field("2dof", description="2dof: the paper's share; full: car body, bogies, wheelsets")
    m1_kg: Float = Field(485.0, gt=0, le=1e5, description="bogie mass per wheelset")
    m2_kg: Float = Field(9000.0, gt=0, le=1e6, description="car-body mass per wheelset")
    omega1_rad_s: Float = Field(38.0, gt=0, le=1000, description="primary natural frequency")
    omega2_rad_s: Float = Field(8.2, gt=0, le=1000, description="secondary natural frequency")
    zeta1: Float = Field(0.1, gt=0, le=2.0, description="primary damping ratio (nominal)")
    zeta2: Float = Field(0.3, gt=0, le=2.0, description="secondary damping ratio (nominal)")
    body_mass_kg: Float | None = Field(None, gt=0, le=1e6, description="full: car body mass")
    body_pitch_inertia_kgm2: Float | None = Field(None, gt=0, le=1e9, description="full: car body pitch inertia")
    bogie_spacing_m: Float | None = Field(None, gt=0, le=100, description="full: between bogie centres")
    bogie_mass_kg: Float | None = Field(None, gt=0, le=1e5, description="full: bogie frame mass")
    bogie_pitch_inertia_kgm2: Float | None = Field(None, gt=0, le=1e6, description="full: bogie pitch inertia")
    wheelbase_m: Float | None = Field(None, ge=0, le=20, description="full: bogie wheelbase")
    primary_k_n_m: Float | None = Field(None, gt=0, le=1e9, description="full: primary stiffness per wheelset, both sides")
    primary_c_ns_m: Float | None = Field(None, ge=0, le=1e8, description="full: primary damping per wheelset")
    secondary_k_n_m: Float | None = Field(None, gt=0, le=1e9, description="full: secondary stiffness per bogie, both sides")
    secondary_c_ns_m: Float | None = Field(None, gt=0, le=1e8, description="full: secondary damping per bogie (nominal)")
    bending: BendingConfig | None = Field(None, description="full: first vertical bending of the body, or null")

    @model_validator(mode="before")
    @classmethod
    def _derive_share(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("model", "2dof") != "full":
            if isinstance(data, dict):
                given = [k for k in (*FULL_VEHICLE_KEYS, "bending") if data.get(k) is not None]
                if given:
                    raise ValueError(f"{', '.join(given)} belong to the full vehicle: set vehicle.model: full")
            return data
        twodof = [k for k in TWODOF_KEYS if k in data]
        if twodof:
            raise ValueError(f"vehicle.model: full derives {', '.join(twodof)} from the full vehicle: remove them")
        missing = [k for k in FULL_VEHICLE_KEYS if data.get(k) is None]
        if missing:
            raise ValueError(f"vehicle.model: full needs {', '.join(missing)}")
        try:
            m, mb = float(data["body_mass_kg"]), float(data["bogie_mass_kg"])
            kp, cp = float(data["primary_k_n_m"]), float(data["primary_c_ns_m"])
            ks, cs = float(data["secondary_k_n_m"]), float(data["secondary_c_ns_m"])
        except (TypeError, ValueError):
            return data  # the field validators name the bad value
        if min(m, mb, kp, ks) <= 0:
            return data
        return {**data, "m1_kg": mb / 2, "m2_kg": m / 4, "omega1_rad_s": (2 * kp / mb) ** 0.5,
                "omega2_rad_s": (2 * ks / m) ** 0.5, "zeta1": cp / (2 * (kp * mb / 2) ** 0.5),
                "zeta2": cs / (2 * (ks * m / 2) ** 0.5)}


class BusConfig(_Section):
    """Any python-can interface; extra keyword arguments go to ``can.Bus`` unchanged."""

    interface: str = Field("socketcan", min_length=1)
    channel: str = Field("can0", min_length=1)
    bitrate: Int | None = Field(None, ge=10_000, le=8_000_000)
    options: dict[str, Any] = Field(default_factory=dict)
    reconnect_initial_s: Float = Field(0.5, gt=0, le=60)
    reconnect_max_s: Float = Field(30.0, gt=0, le=3600)


CONTRACT_VALUE, CONTRACT_COUNTER, CONTRACT_STATUS = "AccelZ", "Counter", "Status"


class RoleLayout(_Section):
    """Where one node's samples sit in its DBC message (a role written as a bare message
    name is this with every default: the CAN contract's ``AccelZ``/``Counter``/``Status``).

    ``value``: one signal, or the ordered signals of the samples a frame carries (oldest
    first). ``counter``: the node's sequence counter (1-16 bits, it wraps at 2**bits as the
    DBC defines it), counting ``samples`` or ``frames``; ``None``: the node has none and
    samples are numbered from their reception stamps at ``can.sample_rate_hz``. ``status``:
    an unsigned status signal whose ``saturated_bit`` and ``self_test_bit`` mean what the
    contract's bits 0 and 1 mean (``None``: the node reports no such bit). ``mux``: the
    multiplexer value of the message's page this node's signals are on. ``limits``: the
    sample values (m/s²) at which the sensor saturates; default the value signal's DBC range.
    """

    message: str = Field(min_length=1)
    value: Name | Annotated[list[Name], Field(min_length=1)] = CONTRACT_VALUE
    counter: str | None = CONTRACT_COUNTER
    status: str | None = CONTRACT_STATUS
    mux: Int | None = Field(None, ge=0)
    counts: Literal["samples", "frames"] = "samples"
    saturated_bit: Int | None = Field(0, ge=0, le=31)
    self_test_bit: Int | None = Field(1, ge=0, le=31)
    limits: tuple[Float, Float] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> RoleLayout:
        values = self.values
        if len(set(values)) != len(values):
            raise ValueError(f"value lists a signal twice: {list(values)}")
        named = [*values, *(s for s in (self.counter, self.status) if s is not None)]
        if len(set(named)) != len(named):
            raise ValueError(f"value, counter and status must be different signals, got {named}")
        if self.limits is not None and not self.limits[0] < self.limits[1]:
            raise ValueError("limits must be [low, high] with low < high")
        if self.saturated_bit is not None and self.saturated_bit == self.self_test_bit:
            raise ValueError("saturated_bit and self_test_bit must differ")
        return self

    @property
    def values(self) -> tuple[str, ...]:
        """The value signals in sample order (one for one sample per frame)."""
        return (self.value,) if isinstance(self.value, str) else tuple(self.value)

    @property
    def node(self) -> str:
        """The node's name in health output and logs: the message, with the page if multiplexed."""
        return self.message if self.mux is None else f"{self.message}[{self.mux}]"


def _role_layout(spec: str | RoleLayout) -> RoleLayout:
    return RoleLayout(message=spec) if isinstance(spec, str) else spec


class PositionConfig(_Section):
    """One damper position: its three nodes, each a DBC message name (the CAN contract) or a
    ``RoleLayout`` mapping, and the bogie it sits over (the full vehicle model only; None:
    by order, the first position front, the second rear, and so on alternating)."""

    name: str = Field(min_length=1, max_length=32)
    over: Literal["front", "rear"] | None = Field(None, description="the bogie of the position (full vehicle)")
    axle: Name | RoleLayout
    bogie: Name | RoleLayout
    body: Name | RoleLayout

    def layout(self, role: str) -> RoleLayout:
        """The layout of ``role`` (``axle``, ``bogie`` or ``body``), a bare name expanded."""
        spec: str | RoleLayout = getattr(self, role)
        return _role_layout(spec)

    def node(self, role: str) -> str:
        """The node name of ``role``: the key of its samples, clock and health."""
        return self.layout(role).node


def _default_positions() -> list[PositionConfig]:
    names = [("1", "")] + [(str(k), f"_{k}") for k in (2, 3, 4)]
    return [
        PositionConfig(name=n, axle=f"AXLE_ACCEL{s}", bogie=f"BOGIE_ACCEL{s}", body=f"BODY_ACCEL{s}")
        for n, s in names
    ]


class CanConfig(_Section):
    dbc: Path = DEFAULT_DBC_PATH
    positions: list[PositionConfig] = Field(default_factory=_default_positions, min_length=1)
    speed_message: str | None = Field("VEHICLE_SPEED", description="None: no speed message on this bus")
    sample_rate_hz: Float = Field(200.0, gt=0, le=10_000, description="nominal node rate")

    @model_validator(mode="after")
    def _unique_positions(self) -> CanConfig:
        names = [p.name for p in self.positions]
        if len(set(names)) != len(names):
            raise ValueError(f"position names must be unique, got {names}")
        return self

    def node_messages(self) -> list[str]:
        """The node names of every position, position by position (``RoleLayout.node``: the
        DBC message, with the multiplexer page when there is one)."""
        return [p.node(role) for p in self.positions for role in ROLES]

    def nodes(self) -> dict[str, RoleLayout]:
        """Every configured node by name, position by position."""
        return {p.node(role): p.layout(role) for p in self.positions for role in ROLES}

    @model_validator(mode="after")
    def _unique_messages(self) -> CanConfig:
        """Each DBC message (each page of a multiplexed one) feeds one role of one position:
        a message used twice makes one position disappear (its channels are taken by the
        other) or, the speed message read as an accelerometer, raises false sensor_fault
        alarms. Roles may share a multiplexed message, each on its own page."""
        uses: dict[str, list[str]] = {}
        pages: dict[str, list[int | None]] = {}
        for p in self.positions:
            for role in ROLES:
                lay = p.layout(role)
                uses.setdefault(lay.message, []).append(f"position {p.name} {role}")
                pages.setdefault(lay.message, []).append(lay.mux)
        if self.speed_message is not None:
            uses.setdefault(self.speed_message, []).append("speed_message")
            pages.setdefault(self.speed_message, []).append(None)
        twice = [f"message {m} is used by {' and '.join(where)}" for m, where in uses.items()
                 if len(where) > 1 and (None in pages[m] or len(set(pages[m])) != len(pages[m]))]
        if twice:
            paged = any(mux is not None for muxes in pages.values() for mux in muxes)
            raise ValueError(f"each CAN message must be used once{' per multiplexer page (mux)' if paged else ''}: "
                             + "; ".join(twice))
        return self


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
    max_gap_samples: Int = Field(2, ge=1, le=10, description="largest sample step bridged by interpolation")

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

    @model_validator(mode="after")
    def _speed_required_and_present(self) -> Config:
        """``quality.require_speed`` with no speed message would make every window ``no_speed``."""
        if self.quality.require_speed and self.can.speed_message is None:
            raise ValueError("quality.require_speed is true but can.speed_message is null (no speed on this bus)")
        return self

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


def env_overrides(environ: Mapping[str, str]) -> dict[str, tuple[str, ...]]:
    """Each ``DAMPWATCH_*`` settings variable in ``environ`` and the setting path it sets.

    pydantic-settings silently skips a variable that matches no field, so a misspelt section
    (``DAMPWATCH_NOSECTION__X``) would be ignored while a misspelt file key is refused: this
    refuses it, naming the variable. Matching is case-insensitive, as pydantic-settings'.
    """
    found: dict[str, tuple[str, ...]] = {}
    for var in sorted(environ):
        if not var.upper().startswith(ENV_PREFIX) or var.upper() in ENV_NOT_SETTINGS:
            continue
        parts = var[len(ENV_PREFIX):].lower().split("__")
        problem = _env_problem(parts)
        if problem is not None:
            raise ConfigError(f"environment variable {var} names no setting: {problem} "
                              f"(`dampwatch config --env` lists them)")
        found[var] = tuple(parts)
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


def _format_settings_error(err: SettingsError, env: Mapping[str, tuple[str, ...]]) -> str:
    """pydantic-settings names only the section whose variable is not valid JSON (a list or
    mapping setting must be JSON); name the variables that set that section."""
    match = re.search(r'field "([^"]+)"', str(err))
    section = match.group(1).lower() if match else None
    named = [v for v, p in env.items() if p[0] == section] or list(env)
    cause = f": {err.__cause__}" if err.__cause__ is not None else ""
    return (f"cannot parse the environment override of {section or 'a setting'} "
            f"({', '.join(named)} {'is' if len(named) == 1 else 'are'} set); a list or mapping "
            f"setting such as can.positions must be given as JSON{cause}")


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
    except SettingsError as exc:
        raise ConfigError(_format_settings_error(exc, env)) from exc
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, str(path), env)) from exc
