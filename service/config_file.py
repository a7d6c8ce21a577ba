"""The configuration file as written: YAML text to one mapping, every way it can be unusable
refused with a ``ConfigError`` naming the file (no validation here: ``service.config``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from service.errors import ConfigError

MAX_VALUES = 100_000  # keys and values of a file, aliases expanded; a real config holds hundreds


class _DuplicateKeyError(yaml.YAMLError):
    """A key given twice in one YAML mapping (PyYAML itself keeps the last one silently)."""

    def __init__(self, key: object, line: int, first_line: int) -> None:
        super().__init__(f"duplicate key {key!r} at line {line} (first at line {first_line})")


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping: last-wins would
    let a second ``window:`` section silently replace the first."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        first: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # ``<<:`` merges are YAML's own override
                continue
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                seen = key in first
            except TypeError:  # unhashable key: SafeLoader's own error names it
                continue
            if seen:
                raise _DuplicateKeyError(key, line, first[key])
            first[key] = line
        result: dict[Any, Any] = super().construct_mapping(node, deep=deep)
        return result


def read_config_file(path: Path) -> dict[str, Any]:
    """The YAML mapping in ``path``, as written (no path resolution, no validation).

    Every way a file can be unusable is a ``ConfigError`` naming the file: unreadable, not
    UTF-8 (with the byte offset, so an editor can find a stray latin-1 ``ä``), not YAML, a
    key given twice, not a mapping, or more than ``MAX_VALUES`` values (aliases expanded).
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"config file {path} is not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset "
                          f"{exc.start} (line {line}); save it as UTF-8") from exc
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader) or {}  # a SafeLoader subclass
    except _DuplicateKeyError as exc:
        raise ConfigError(f"config file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping, got {type(data).__name__}")
    if _more_values_than(data, MAX_VALUES):
        raise ConfigError(f"config file {path} holds more than {MAX_VALUES} values once its YAML aliases "
                          f"(*name) are expanded: a configuration needs far fewer")
    return data


def _more_values_than(data: object, limit: int) -> bool:
    """Whether ``data`` counts more than ``limit`` values, a value reached through several
    aliases counted each time. Stops at the limit, so a file of nested aliases (a few
    lines that expand to billions of values, which validation would walk for ever) costs
    no more than ``limit`` steps."""
    stack, seen = [data], 0
    while stack:
        seen += 1
        if seen > limit:
            return True
        node = stack.pop()
        if isinstance(node, dict):
            stack.extend(node.keys())
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return False


__all__ = ["read_config_file"]
