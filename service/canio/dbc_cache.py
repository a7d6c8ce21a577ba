"""A DBC's messages and signals as plain data, cached per DBC content, so that start-up need not
import cantools (with python-can, which it imports) nor parse the DBC.

``DbcSummary`` holds, for every message and signal, exactly the cantools attributes that the
fast-path tables (``canio.payload``) and the layout checks (``canio.layout``) read, under
cantools' own names, so both run on it unchanged and derive the same tables as from the
parsed database. The derivations themselves are not cached: a change to them needs no cache
invalidation. What still needs cantools (the per-frame path of messages the tables cannot
express, ``DbcDecoder.dbc_message``) gets the parsed database from ``DbcSummary.database``,
which parses the bytes the summary was made of (not the file again, which may have changed
since) the first time it is asked.

The cache file is named by the SHA-256 of the DBC's bytes, and holds that digest, the
cantools version that parsed it and ``CACHE_FORMAT``; a file that does not match all three,
or cannot be read as a summary, is ignored (and replaced). It is written to a temporary
file and renamed, so a reader never sees half of one; a cache folder that cannot be written
only costs the parse. Folder: ``$XDG_CACHE_HOME/dampwatch/dbc`` (default ``~/.cache``).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

CACHE_FORMAT = 1  # raise when the summary's fields change


@dataclass(frozen=True)
class SignalSummary:
    """One signal, as cantools describes it (the attributes ``payload``/``layout`` read)."""

    name: str
    start: int
    length: int
    byte_order: str  # "little_endian" or "big_endian"
    is_signed: bool
    is_float: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    unit: str | None
    is_multiplexer: bool
    multiplexer_ids: tuple[int, ...] | None


@dataclass(frozen=True)
class MessageSummary:
    """One message, as cantools describes it; ``multiplexed`` is its ``is_multiplexed()``."""

    name: str
    frame_id: int
    is_extended_frame: bool
    length: int
    is_container: bool
    multiplexed: bool
    signals: tuple[SignalSummary, ...]

    def is_multiplexed(self) -> bool:
        return self.multiplexed


@dataclass
class DbcSummary:
    """The messages (in file order) of the DBC whose content is ``raw``, read from ``path``,
    and, once asked for, its parsed cantools database."""

    path: Path
    raw: bytes = field(repr=False)
    messages: tuple[MessageSummary, ...]
    _database: Any = field(default=None, repr=False)

    def get_message_by_name(self, name: str) -> MessageSummary:
        for m in self.messages:
            if m.name == name:
                return m
        raise KeyError(name)

    def database(self) -> Any:
        """The cantools database of ``path`` (parsed now if it was not yet)."""
        if self._database is None:
            self._database = parse_dbc(self.raw)
        return self._database


def parse_dbc(raw: bytes) -> Any:
    """DBC content parsed by cantools strictly (overlapping signals are an error), read as
    ``cantools.database.load_file`` reads a file: cp1252, undecodable bytes replaced,
    universal newlines."""
    import cantools

    text = io.TextIOWrapper(io.BytesIO(raw), encoding="cp1252", errors="replace")
    return cantools.database.load(text, database_format="dbc", strict=True)


def summarize(db: Any, path: Path, raw: bytes) -> DbcSummary:
    """The summary of ``db``, the parsed content ``raw`` of ``path`` (it keeps both)."""
    messages = tuple(
        MessageSummary(m.name, int(m.frame_id), bool(m.is_extended_frame), int(m.length), bool(m.is_container),
                       bool(m.is_multiplexed()), tuple(
                           SignalSummary(s.name, int(s.start), int(s.length), str(s.byte_order), bool(s.is_signed),
                                         bool(s.is_float), s.scale, s.offset, s.minimum, s.maximum, s.unit,
                                         bool(s.is_multiplexer),
                                         None if s.multiplexer_ids is None else tuple(s.multiplexer_ids))
                           for s in m.signals))
        for m in db.messages)
    return DbcSummary(path, raw, messages, db)


def _cantools_version() -> str:
    """The installed cantools' version, from its ``.dist-info`` folder's name beside the
    package (importing cantools to ask it would cost what the cache saves)."""
    spec = importlib.util.find_spec("cantools")
    if spec is None or spec.origin is None:
        return "absent"
    site = Path(spec.origin).resolve().parents[1]
    infos = sorted(p.name for p in site.glob("cantools-*.dist-info"))
    if len(infos) == 1:
        return infos[0][len("cantools-"):-len(".dist-info")]
    from importlib.metadata import version

    return version("cantools")


def cache_folder() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "dampwatch" / "dbc"


def _signal(d: dict[str, Any]) -> SignalSummary:
    ids = d.pop("multiplexer_ids")
    return SignalSummary(**d, multiplexer_ids=None if ids is None else tuple(int(i) for i in ids))


def _from_json(data: dict[str, Any], stamp: dict[str, Any], path: Path, raw: bytes) -> DbcSummary | None:
    if data.get("stamp") != stamp:
        return None
    messages = tuple(MessageSummary(**{**m, "signals": tuple(_signal(dict(s)) for s in m["signals"])})
                     for m in data["messages"])
    return DbcSummary(path, raw, messages)


def _write(file: Path, summary: DbcSummary, stamp: dict[str, Any]) -> None:
    """Write atomically (temporary file, then rename); a folder that cannot be written is
    passed over."""
    import tempfile  # only on a miss: not at every start

    text = json.dumps({"stamp": stamp, "messages": [asdict(m) for m in summary.messages]})
    with contextlib.suppress(OSError):
        file.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=file.parent, prefix=f".{file.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
            os.replace(tmp, file)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


def load_summary(path: Path) -> DbcSummary:
    """The summary of the DBC at ``path``: from the cache when it holds this content, else
    parsed by cantools (whose errors propagate) and cached."""
    raw = path.read_bytes()
    digest = hashlib.sha256(raw).hexdigest()
    stamp = {"sha256": digest, "cantools": _cantools_version(), "format": CACHE_FORMAT}
    file = cache_folder() / f"{digest}.json"
    with contextlib.suppress(OSError, ValueError, TypeError, KeyError, AttributeError):
        summary = _from_json(json.loads(file.read_text()), stamp, path, raw)
        if summary is not None:
            return summary
    summary = summarize(parse_dbc(raw), path, raw)
    _write(file, summary, stamp)
    return summary


__all__ = ["CACHE_FORMAT", "DbcSummary", "MessageSummary", "SignalSummary", "cache_folder", "load_summary",
           "parse_dbc", "summarize"]
