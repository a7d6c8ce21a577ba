"""A configured node layout (``RoleLayout``) checked against its DBC message: ``NodeSpec``.

``node_spec`` reads the cantools message once, at start, and either returns what the
decoder needs per frame (which signals hold the samples, the counter's modulus, the
status bits, the multiplexer page, the saturation limits) or the reasons the layout is
unusable, each naming the signal and the feature. A layout that would be decoded but
silently wrong is refused here rather than decoded:

* a frame that carries more samples than the layout names (signals shaped like the value
  signal, on the same page): reading one of k samples is a decimation by k without
  anti-aliasing;
* a counter whose modulus the clock recovery cannot use (not 1-16 bits, scaled, signed),
  or one counting samples whose modulus is not a multiple of the samples per frame (the
  frame number would jump at every wrap);
* value signals on another multiplexer page than the configured one, or a multiplexed
  message without ``mux``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from service.config import RoleLayout

MAX_COUNTER_BITS = 16
MAX_STATUS_BITS = 32


@dataclass(frozen=True)
class NodeSpec:
    """One node's samples in its message, as the decoder reads them.

    ``counter_modulus``: the frame counter wraps at this (a sample counter of a packed
    frame is divided by ``samples_per_frame`` first); ``None``: the node sends no counter.
    ``status_bits``: the status signal's bits that mean saturated and self-test failed,
    ``None`` where the node has no such bit. ``limits``: a sample at or beyond them is
    saturated (m/s²), ``None`` when neither the DBC nor the config bounds the value.
    """

    node: str
    message: str
    values: tuple[str, ...]
    counter: str | None
    counter_modulus: int | None
    counts_frames: bool
    status: str | None
    status_bits: tuple[int | None, int | None]
    selector: str | None  # the multiplexer signal, with ``mux`` the page value
    mux: int | None
    limits: tuple[float, float] | None

    @property
    def samples_per_frame(self) -> int:
        return len(self.values)

    @property
    def is_contract(self) -> bool:
        """Decoded exactly as the CAN contract: one sample, 8-bit counter, status bits 0/1."""
        return (len(self.values) == 1 and self.counter_modulus == 256 and self.selector is None
                and self.status is not None and self.status_bits == (0, 1))


def _unsigned_integer(sig: Any) -> bool:
    return not sig.is_float and not sig.is_signed and sig.scale == 1 and sig.offset == 0


def _page_of(sig: Any) -> tuple[int, ...]:
    return tuple(sig.multiplexer_ids or ())


def _same_shape(a: Any, b: Any) -> bool:
    """Whether ``b`` is encoded like ``a``: how a frame's further samples look."""
    return (a.length == b.length and a.scale == b.scale and a.offset == b.offset
            and bool(a.is_signed) == bool(b.is_signed) and bool(a.is_float) == bool(b.is_float)
            and (a.unit or "") == (b.unit or ""))


def _counter_problems(msg: Any, sig: Any, lay: RoleLayout) -> list[str]:
    if not _unsigned_integer(sig) or not 1 <= sig.length <= MAX_COUNTER_BITS:
        return [(f"signal {msg.name}.{sig.name} is not a usable counter: counters are unsigned integers of "
                f"1 to {MAX_COUNTER_BITS} bits, scale 1, offset 0 (got {sig.length} bits"
                f"{', signed' if sig.is_signed else ''}{', float' if sig.is_float else ''}"
                f"{', scaled' if sig.scale != 1 or sig.offset != 0 else ''})")]
    k = len(lay.values)
    if lay.counts == "samples" and k > 1 and (1 << sig.length) % k:
        return [(f"signal {msg.name}.{sig.name} counts samples with {k} samples a frame but wraps at "
                f"{1 << sig.length}, not a multiple of {k}: set `counts: frames` if it counts frames")]
    return []


def _status_problems(msg: Any, sig: Any, lay: RoleLayout) -> list[str]:
    if not _unsigned_integer(sig) or sig.length > MAX_STATUS_BITS:
        return [(f"signal {msg.name}.{sig.name} is not a usable status: an unsigned integer of at most "
                f"{MAX_STATUS_BITS} bits, scale 1, offset 0")]
    high = [b for b in (lay.saturated_bit, lay.self_test_bit) if b is not None and b >= sig.length]
    if high:
        return [f"status bit {high[0]} is outside the {sig.length}-bit signal {msg.name}.{sig.name}"]
    return []


def _mux_problems(msg: Any, lay: RoleLayout, used: list[Any]) -> tuple[str | None, list[str]]:
    """The selector signal and what is wrong with the configured page."""
    selectors = [s for s in msg.signals if s.is_multiplexer]
    if not selectors:
        if lay.mux is not None:
            return None, [f"message {msg.name} is not multiplexed but the layout sets mux {lay.mux}"]
        return None, []
    if len(selectors) > 1 or any(_page_of(s) for s in selectors):
        return None, [f"message {msg.name} uses nested or extended multiplexing, which is not supported"]
    selector = selectors[0]
    paged = [s for s in used if _page_of(s)]
    if lay.mux is None:
        if paged:
            return None, [(f"message {msg.name} is multiplexed by {selector.name} and signal {paged[0].name} "
                          f"is on page(s) {list(_page_of(paged[0]))}: set `mux` to the page")]
        return selector.name, [f"message {msg.name} is multiplexed by {selector.name}: set `mux` to the page"]
    off = [s.name for s in paged if lay.mux not in _page_of(s)]
    if off:
        return selector.name, [f"signal(s) {', '.join(off)} of message {msg.name} are not on page mux {lay.mux}"]
    return selector.name, []


def node_spec(node: str, msg: Any, lay: RoleLayout) -> tuple[NodeSpec | None, list[str]]:
    """``lay`` read against the cantools message ``msg``: the spec, or None and the problems."""
    if msg.is_container:
        return None, [f"message {msg.name} is a container message, which is not supported"]
    if msg.length > 64:
        return None, [f"message {msg.name} is {msg.length} bytes: CAN FD frames carry at most 64"]
    sigs = {s.name: s for s in msg.signals}
    wanted = [*lay.values, *(n for n in (lay.counter, lay.status) if n is not None)]
    missing = [n for n in wanted if n not in sigs]
    if missing:
        hint = [f"`{key}: null` if it has none" for key, name in (("counter", lay.counter), ("status", lay.status))
                if name in missing]
        if set(missing) & set(lay.values):
            hint.append(f"`value` naming its sample signal(s), oldest first, among {', '.join(sigs)}")
        return None, [f"message {msg.name} lacks signal{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
                      + (f" (set {' and '.join(hint)} in its role's mapping)" if hint else "")]
    used = [sigs[n] for n in wanted]
    selector, problems = _mux_problems(msg, lay, used)
    if lay.counter is not None:
        problems += _counter_problems(msg, sigs[lay.counter], lay)
    if lay.status is not None:
        problems += _status_problems(msg, sigs[lay.status], lay)
    first = sigs[lay.values[0]]
    bad_values = [n for n in lay.values if not _same_shape(first, sigs[n])]
    if bad_values:
        problems.append(f"value signals {', '.join(bad_values)} of message {msg.name} are not encoded like "
                        f"{first.name}: the samples of one frame must share length, scale and unit")
    page = set() if lay.mux is None else {lay.mux}
    others = [s.name for s in msg.signals if s.name not in wanted and not s.is_multiplexer
              and (not _page_of(s) or page & set(_page_of(s))) and _same_shape(first, s)]
    if others:
        problems.append(f"message {msg.name} carries further samples {', '.join(others)} besides the configured "
                        f"{', '.join(lay.values)}: list every sample signal in `value` (oldest first), reading "
                        f"fewer would drop samples without anti-aliasing")
    if problems:
        return None, problems
    counter_modulus = None
    if lay.counter is not None:
        counter_modulus = 1 << sigs[lay.counter].length
        if lay.counts == "samples":
            counter_modulus //= len(lay.values)
    limits = lay.limits
    if limits is None and first.minimum is not None and first.maximum is not None:
        limits = (float(first.minimum), float(first.maximum))
    return NodeSpec(
        node=node, message=msg.name, values=lay.values, counter=lay.counter, counter_modulus=counter_modulus,
        counts_frames=lay.counts == "frames", status=lay.status,
        status_bits=(lay.saturated_bit, lay.self_test_bit) if lay.status is not None else (None, None),
        selector=selector, mux=lay.mux, limits=limits,
    ), []


__all__ = ["MAX_COUNTER_BITS", "NodeSpec", "node_spec"]
