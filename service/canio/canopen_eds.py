"""A DBC from a CANopen device's EDS/DCF: its transmit PDOs as DBC messages.

A CANopen sensor node sends its samples in transmit PDOs (CiA 301): which objects a TPDO
carries, in which order and with how many bits, is the device's PDO mapping (objects
0x1A00-0x1BFF), its CAN ID the COB-ID of the communication parameter (0x1800-0x19FF).
Both are in the device's EDS (defaults) or DCF (as configured), read here with the
``canopen`` library (``pip install 'dampwatch[canopen]'``), so the DBC follows the device
description instead of being written by hand. Each valid TPDO with a mapping becomes one
message ``TPDO<n>_<node>``; each mapped object one little-endian signal named after the
object, raw (scale 1) unless ``scales`` gives its factor to m/s² (the EDS does not say
what a count is). A TPDO whose COB-ID is marked invalid (bit 31) is skipped, and said so.

``python -m service.canio.canopen_eds DEVICE.eds --node-id 5 --scale Acceleration_Z=0.001
--out nodes.dbc`` writes the DBC; the roles are then configured on its messages and
signals like any other layout (docs/canopen.md).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from service.errors import ConfigError

TPDO_COMM, TPDO_MAP, MAX_TPDOS = 0x1800, 0x1A00, 512
COB_INVALID, COB_EXTENDED = 1 << 31, 1 << 29
EXTENDED_FLAG = 0x80000000  # a DBC's mark of a 29-bit ID


@dataclass(frozen=True)
class PdoSignal:
    """One mapped object: where it sits in the PDO, and how it is encoded."""

    name: str  # the object's name, made a DBC identifier
    index: int
    subindex: int
    start: int  # bit, little-endian from the PDO's first byte
    length: int
    signed: bool
    is_float: bool


@dataclass(frozen=True)
class Tpdo:
    number: int  # 1-based
    can_id: int
    extended: bool
    signals: tuple[PdoSignal, ...]

    @property
    def length(self) -> int:
        """Bytes the PDO carries."""
        return (sum(s.length for s in self.signals) + 7) // 8


def _identifier(text: str) -> str:
    name = re.sub(r"\W+", "_", text).strip("_")
    return name if name and not name[0].isdigit() else f"S_{name}"


def _value(od: Any, index: int, sub: int) -> int:
    var = od[index][sub]
    return int(var.value if var.value is not None else var.default or 0)


def _mapped_variable(od: Any, index: int, subindex: int) -> Any:
    """The variable a mapping entry names: the object itself (a VAR at sub-index 0) or its
    sub-index (of an ARRAY or RECORD); ``KeyError`` if the file does not describe it."""
    obj = od[index]
    return obj if subindex == 0 and not hasattr(obj, "subindices") else obj[subindex]


def read_tpdos(eds: str | Path, node_id: int) -> tuple[list[Tpdo], list[str]]:
    """The valid mapped TPDOs of the device described by ``eds`` at ``node_id``, and a note
    per TPDO skipped (invalid COB-ID, or a mapped object the file does not describe)."""
    try:
        from canopen.objectdictionary import datatypes, import_od
    except ImportError as exc:
        raise ConfigError("reading an EDS needs the canopen package: pip install 'dampwatch[canopen]'") from exc
    try:
        od = import_od(str(eds), node_id)
    except Exception as exc:  # canopen raises many types on a bad file
        raise ConfigError(f"cannot read EDS/DCF {eds}: {exc}") from exc
    tpdos: list[Tpdo] = []
    notes: list[str] = []
    for n in range(MAX_TPDOS):
        if TPDO_COMM + n not in od or TPDO_MAP + n not in od:
            continue
        cob = _value(od, TPDO_COMM + n, 1)
        count = _value(od, TPDO_MAP + n, 0)
        if cob & COB_INVALID or count == 0:
            notes.append(f"TPDO{n + 1} skipped: {'COB-ID marked invalid' if cob & COB_INVALID else 'no mapping'}")
            continue
        signals: list[PdoSignal] = []
        start = 0
        for sub in range(1, count + 1):
            entry = _value(od, TPDO_MAP + n, sub)
            index, subindex, length = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            try:
                obj = _mapped_variable(od, index, subindex)
            except KeyError:
                notes.append(f"TPDO{n + 1}: object 0x{index:04X}sub{subindex} is not described; TPDO skipped")
                signals = []
                break
            signals.append(PdoSignal(_identifier(obj.name), index, subindex, start, length,
                                     obj.data_type in datatypes.SIGNED_TYPES, obj.data_type in datatypes.FLOAT_TYPES))
            start += length
        if signals:
            tpdos.append(Tpdo(n + 1, cob & 0x1FFFFFFF, bool(cob & COB_EXTENDED), tuple(signals)))
    return tpdos, notes


def dbc_text(tpdos: Sequence[Tpdo], node: str, scales: Mapping[str, float] | None = None) -> str:
    """The DBC of ``tpdos``; ``scales``: signal name -> factor (its unit becomes m/s^2)."""
    scales = dict(scales or {})
    unknown = sorted(set(scales) - {s.name for t in tpdos for s in t.signals})
    if unknown:
        raise ConfigError(f"--scale names signals no TPDO maps: {', '.join(unknown)}")
    node = _identifier(node)
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", f"BU_: {node} GATEWAY", ""]
    floats: list[str] = []
    for t in tpdos:
        if t.length > 8:
            raise ConfigError(f"TPDO{t.number} maps {t.length} bytes: more than a classic frame")
        can_id = t.can_id | (EXTENDED_FLAG if t.extended else 0)
        lines.append(f"BO_ {can_id} TPDO{t.number}_{node}: {t.length} {node}")
        for s in t.signals:
            factor = scales.get(s.name, 1.0)
            if s.is_float:
                lo, hi = -3.4e38, 3.4e38
                floats.append(f"SIG_VALTYPE_ {can_id} {s.name} : {1 if s.length == 32 else 2};")
            elif s.signed:
                lo, hi = -(1 << (s.length - 1)) * factor, ((1 << (s.length - 1)) - 1) * factor
            else:
                lo, hi = 0.0, ((1 << s.length) - 1) * factor
            unit = "m/s^2" if s.name in scales else ""
            lines.append(f' SG_ {s.name} : {s.start}|{s.length}@1{"-" if s.signed or s.is_float else "+"} '
                         f'({factor:g},0) [{lo:g}|{hi:g}] "{unit}" GATEWAY')
        lines.append("")
    return "\n".join([*lines, *floats, ""])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m service.canio.canopen_eds", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("eds", type=Path, help="the device's EDS or DCF")
    ap.add_argument("--node-id", type=int, required=True, help="the device's CANopen node ID (1-127)")
    ap.add_argument("--node", default=None, help="DBC node name (default NODE_<id>)")
    ap.add_argument("--scale", action="append", default=[], metavar="SIGNAL=FACTOR",
                    help="m/s^2 per count of a mapped object (repeat per signal)")
    ap.add_argument("--out", type=Path, default=None, help="DBC to write (default stdout)")
    args = ap.parse_args(argv)
    try:
        if not 1 <= args.node_id <= 127:
            raise ConfigError(f"--node-id must be 1..127, got {args.node_id}")
        scales = {}
        for item in args.scale:
            name, sep, factor = item.partition("=")
            if not sep:
                raise ConfigError(f"--scale {item}: expected SIGNAL=FACTOR")
            scales[name] = float(factor)
        tpdos, notes = read_tpdos(args.eds, args.node_id)
        if not tpdos:
            raise ConfigError(f"{args.eds}: no valid mapped TPDO at node ID {args.node_id}")
        text = dbc_text(tpdos, args.node or f"NODE_{args.node_id}", scales)
    except (ConfigError, ValueError) as exc:
        print(f"canopen_eds: error: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"canopen_eds: {note}", file=sys.stderr)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["PdoSignal", "Tpdo", "dbc_text", "main", "read_tpdos"]
