"""The counters of a health snapshot that the store keeps per run and the metrics export.

``health_counters`` reduces the pipeline's ``InputHealth`` to them: the input counts, the
rejected lines and frames by reason (undecodable frames as ``short_frame`` and
``decode_error``) and per node the lost samples, samples received and counter resets. The
store also reads them back per run (``store_reader``), hence records of their own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from service.input_health import InputHealth


@dataclass(frozen=True)
class NodeHealth:
    lost_samples: int = 0
    samples: int | None = None  # samples received
    resets: int | None = None


@dataclass(frozen=True)
class HealthSnapshot:
    lines: int = 0
    frames: int = 0
    unknown_ids: int = 0
    capture_drops: int = 0
    rejected: Mapping[str, int] = field(default_factory=dict)
    nodes: Mapping[str, NodeHealth] = field(default_factory=dict)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def health_counters(health: InputHealth) -> HealthSnapshot:
    """The counters the store keeps per run and the metrics export, of one health record."""
    return HealthSnapshot(
        lines=health.lines,
        frames=health.frames,
        unknown_ids=health.unknown_ids,
        capture_drops=health.capture_drops,
        rejected=health.rejected,
        nodes={name: NodeHealth(lost_samples=n.lost, samples=n.samples, resets=n.resets)
               for name, n in sorted(health.nodes.items())},
    )
