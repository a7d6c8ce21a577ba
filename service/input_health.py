"""The pipeline's health snapshot as frozen records, and its JSON form (the health contract).

``Pipeline.health()`` makes an ``InputHealth``; the sinks receive it (``Sink.health``) and
write ``as_dict()``: the ``--health`` lines, the MQTT health topic and the store's health
payload are that dict, key for key. Counts are cumulative since the process started.

The clock's counters (``nodes[...].clock``) and the receiver's and live bus's evidence are
kept as the name -> value mappings their owners (``service.canio``) produce: they name their
own counters, and a second list of those names here would have to follow every change there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace


@dataclass(frozen=True)
class NodeInputHealth:
    """One CAN node (message) that delivered samples."""

    samples: int = 0  # samples received
    lost: int = 0  # gaps in the sample counter
    resets: int = 0  # counter resets the clock recovery saw
    dropped_non_monotonic: int = 0  # samples the ring refused (instant not after the previous)
    clock: Mapping[str, int] | None = None  # the node clock's counters, by name
    index_from_stamps: bool = False  # the node sends no counter: samples numbered from their stamps
    rate_mismatch_hz: float | None = None  # the node's measured rate, when it is not the configured one

    def as_dict(self) -> dict[str, object]:
        """The two layout notes appear only when they apply (a contract node's dict is unchanged)."""
        d: dict[str, object] = {"samples": self.samples, "lost": self.lost, "resets": self.resets,
                                "dropped_non_monotonic": self.dropped_non_monotonic}
        if self.clock is not None:
            d["clock"] = dict(self.clock)
        if self.index_from_stamps:
            d["index_from_stamps"] = True
        if self.rate_mismatch_hz is not None:
            d["rate_mismatch_hz"] = self.rate_mismatch_hz
        return d


@dataclass(frozen=True)
class ComputeTime:
    """Wall time of one position's window evaluations (the newest ones kept)."""

    mean_ms: float
    max_ms: float

    def as_dict(self) -> dict[str, float]:
        return {"mean_ms": self.mean_ms, "max_ms": self.max_ms}


@dataclass(frozen=True)
class InputHealth:
    """What the input and the monitor did so far (the defaults: nothing yet)."""

    # read from the input (lines of a log or messages of a bus), before decoding
    lines: int = 0
    frames: int = 0  # classic CAN data frames accepted
    unknown_ids: int = 0  # frames with an ID not in the DBC
    short_frames: int = 0  # frames shorter than their DBC message
    decode_errors: int = 0
    capture_drops: int = 0  # frames the capturing tool itself lost (candump DROPCOUNT)
    out_of_order: int = 0  # frames stamped more than a second before one read earlier
    out_of_order_max_s: float = 0.0
    skipped: Mapping[str, int] = field(default_factory=dict)  # rejected lines or frames, by reason
    fd_frames: Mapping[int, int] = field(default_factory=dict)  # CAN FD frames by ID (bit 31: 29-bit)
    # the monitor
    unmapped_samples: int = 0  # decoded samples of a message no position names
    nodes: Mapping[str, NodeInputHealth] = field(default_factory=dict)
    windows: int = 0
    invalid_reasons: Mapping[str, int] = field(default_factory=dict)  # invalid windows by reason, most frequent first
    windows_skipped: int = 0  # windows over which the whole bus was silent
    alarms: int = 0  # alarm events emitted
    bus_gaps: int = 0
    bus_time: float | None = None  # newest frame stamp, epoch s; None before the first frame
    compute: Mapping[str, ComputeTime] = field(default_factory=dict)  # per position
    alarm_state: Mapping[str, Mapping[str, bool]] = field(default_factory=dict)  # per position, per alarm kind: active
    receiver: Mapping[str, object] | None = None  # what the stamps revealed about the receiver
    bus: Mapping[str, object] | None = None  # a live bus source's own health

    def with_bus(self, bus: Mapping[str, object]) -> InputHealth:
        return replace(self, bus=bus)

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected lines or frames by reason, undecodable frames among them, sorted by reason."""
        out = dict(self.skipped)
        for reason, n in (("short_frame", self.short_frames), ("decode_error", self.decode_errors)):
            if n:
                out[reason] = out.get(reason, 0) + n
        return dict(sorted(out.items()))

    def as_dict(self) -> dict[str, object]:
        """The JSON form: every field in declaration order, the optional ones (present only
        when they apply, so a classic bus's output is unchanged) at the end."""
        d: dict[str, object] = {}
        for f in fields(self):
            if f.name in _OPTIONAL:
                continue
            value = getattr(self, f.name)
            if f.name in ("nodes", "compute"):
                value = {name: part.as_dict() for name, part in value.items()}
            elif f.name == "alarm_state":
                value = {name: dict(kinds) for name, kinds in value.items()}
            elif isinstance(value, Mapping):
                value = dict(value)
            d[f.name] = value
        if self.fd_frames:
            d["fd_frames"] = {f"0x{k:X}": n for k, n in sorted(self.fd_frames.items())}
        if self.receiver is not None:
            d["receiver"] = dict(self.receiver)
        if self.bus is not None:
            d["bus"] = dict(self.bus)
        return d


_OPTIONAL = frozenset({"fd_frames", "receiver", "bus"})
