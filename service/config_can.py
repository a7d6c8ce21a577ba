"""The ``bus:`` and ``can:`` sections: the interface, the DBC, each damper position's node
messages and their layouts (README "Your own sensor nodes")."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from service.config_base import DEFAULT_DBC_PATH, ROLES, Float, Int, Name, _Section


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
    return _named_layout(spec) if isinstance(spec, str) else spec


@lru_cache(maxsize=256)
def _named_layout(message: str) -> RoleLayout:
    """A bare message name's layout, made once (the models are frozen: safe to share; every
    window asks for its roles' nodes)."""
    return RoleLayout(message=message)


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
