"""Up-front checks of the files and folders a command will write, for commands that compute
for seconds or minutes first (``commission``, ``diagnose``): a ``--out`` that is a folder,
or whose folder is missing or not writable, is refused before the work (``InputError``, exit
status 2, naming the option and the path), not after it.

What cannot be known before writing (a full disk, a file made meanwhile) still fails at the
write, with the same kind of message.
"""

from __future__ import annotations

import os
from pathlib import Path

from service.errors import InputError


def check_output_file(flag: str, path: Path) -> None:
    """``path`` can be written as a file: not a folder, in a folder that exists and is
    writable, and writable itself if it exists."""
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder, not a file")
    folder = path.parent
    if not folder.is_dir():
        raise InputError(f"{flag} {path}: its folder does not exist ({folder})")
    if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise InputError(f"{flag} {path}: not writable")


def check_output_folder(flag: str, path: Path) -> None:
    """``path`` can be used as a folder, made with its missing parents: not a file, and the
    nearest folder that exists on the way is writable."""
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path}: exists and is not a folder")
    folder = path
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise InputError(f"{flag} {path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {path}: {folder} is not writable")


__all__ = ["check_output_file", "check_output_folder"]
