"""Vector ASC ``CANFD`` records that hold classic frames (EDL = 0) read as classic.

An ASC ``CANFD`` record is the format's record for any frame on an FD-capable channel; its
flags field says whether the frame was FD (bit 12, EDL) or classic. ``log2asc -f`` writes
every frame so, and python-can's reader takes them all for FD (``is_fd``) without looking
at the flags, so a classic log written that way would be skipped whole as ``canfd``.

The record: ``<channel> <dir> <id> [<name>] <brs> <esi> <dlc> <data length> <data bytes...>
<message duration> <message length> <flags> ...`` (flags in hex). A record whose flags
cannot be read is left as python-can read it (FD).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TextIO

EDL_FLAG = 1 << 12
_FLAGS_AFTER_DATA = 2  # message duration, message length, then the flags


def edl_of(record: str) -> bool | None:
    """The EDL flag of a ``CANFD`` record's text after the keyword, None if unreadable."""
    tok = record.split()
    try:
        i = 3 if tok[3].isdigit() else 4  # an optional symbolic name after the ID
        n_data = int(tok[i + 3])
        return bool(int(tok[i + 4 + n_data + _FLAGS_AFTER_DATA], 16) & EDL_FLAG)
    except (IndexError, ValueError):
        return None


def asc_reader(source: str | Path | TextIO) -> Any:
    """A python-can ``ASCReader`` (absolute stamps) that reads EDL = 0 records as classic."""
    import can

    class ClassicAwareASCReader(can.ASCReader):
        def _process_fd_can_frame(self, line: str, msg_kwargs: dict[str, Any]) -> Any:
            msg = super()._process_fd_can_frame(line, msg_kwargs)
            if edl_of(line) is False and len(msg.data) <= 8:
                msg.is_fd = False
            return msg

    return ClassicAwareASCReader(source, relative_timestamp=False)


__all__ = ["EDL_FLAG", "asc_reader", "edl_of"]
