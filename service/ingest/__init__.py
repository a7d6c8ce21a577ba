"""The input stage: frames -> screened -> decoded -> per-node clocks -> timed samples."""

from service.ingest.stage import ChannelSamples, ClockSource, DecoderLike, Ingest, NodeClockLike, NodeStats, TimedBatch

__all__ = ["ChannelSamples", "ClockSource", "DecoderLike", "Ingest", "NodeClockLike", "NodeStats", "TimedBatch"]
