"""The ``DAMPWATCH_*`` environment overrides as values in the shape of the configuration file.

This does for dampwatch's models what pydantic-settings' environment source did (the
models and the variables are the same; pydantic validates the result as before), without
importing pydantic-settings, whose import alone cost more than loading and validating the
configuration: every command pays it at start. The rules, as pydantic-settings applied them:

- ``DAMPWATCH_<SECTION>`` sets a whole section as JSON; ``DAMPWATCH_<SECTION>__<FIELD>``
  (and deeper, ``__`` between parts; names in any case) sets one setting.
- A setting holding a model, list, tuple or mapping is given as JSON, a non-JSON value is
  refused (``ConfigError`` naming the variables of that section); one that may be such a
  value or a plain one (``bending: BendingConfig | None``) keeps a non-JSON value as text; an
  empty value and every other setting stay text for pydantic to parse (``"4"`` -> 4).
- A part overrides its whole: parts are applied after the whole they belong to, and the
  environment is merged into the file's values mapping by mapping (a list is replaced).

Which variables exist and what they name is checked before (``service.config.env_overrides``);
here every path is known to reach a setting.
"""

from __future__ import annotations

import json
import types
from collections.abc import Mapping
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel

from service.errors import ConfigError

_CONTAINERS = (BaseModel, Mapping, list, tuple, set, frozenset)


def _plain(annotation: Any) -> Any:
    """``annotation`` without ``Annotated`` layers."""
    while get_origin(annotation) is Annotated:
        annotation = get_args(annotation)[0]
    return annotation


def _is_union(annotation: Any) -> bool:
    return get_origin(annotation) in (Union, types.UnionType)


def _is_container(annotation: Any) -> bool:
    annotation = _plain(annotation)
    kind = get_origin(annotation) or annotation
    return isinstance(kind, type) and issubclass(kind, _CONTAINERS) and not issubclass(kind, (str, bytes))


def json_rule(annotation: Any) -> tuple[bool, bool]:
    """(the value is read as JSON, a value that is not JSON is kept as text) for a setting of
    type ``annotation``: a container must be JSON, a union with a container may be."""
    annotation = _plain(annotation)
    if _is_container(annotation):
        return True, False
    if _is_union(annotation) and any(_is_container(a) for a in get_args(annotation)):
        return True, True
    return False, False


def _part(annotation: Any, key: str) -> tuple[Any, bool] | None:
    """The type of part ``key`` of a value of type ``annotation`` and whether it is a model's
    field (else a mapping's value), or None when ``annotation`` has no such part."""
    annotation = _plain(annotation)
    if isinstance(get_origin(annotation), type) and issubclass(get_origin(annotation), Mapping):
        args = get_args(annotation)
        return (args[-1], False) if args else None
    if _is_union(annotation):
        return next((p for a in get_args(annotation) if (p := _part(a, key)) is not None), None)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel) and key in annotation.model_fields:
        return annotation.model_fields[key].annotation, True
    return None


def _decoded(text: str, rule: tuple[bool, bool], var: str, section: str,
             overrides: Mapping[str, tuple[str, ...]]) -> Any:
    as_json, keep_text = rule
    if not as_json:
        return text
    try:
        return json.loads(text)
    except ValueError as exc:
        if keep_text:
            return text
        named = [v for v, p in overrides.items() if p[0] == section] or [var]
        raise ConfigError(
            f"cannot parse the environment override of {section} ({', '.join(named)} "
            f"{'is' if len(named) == 1 else 'are'} set); a list or mapping setting such as can.positions "
            f"must be given as JSON: {exc}") from exc


def environment_values(overrides: Mapping[str, tuple[str, ...]], environ: Mapping[str, str],
                       root: type[BaseModel]) -> dict[str, Any]:
    """The values the variables ``overrides`` (name -> setting path, lower case, from
    ``env_overrides``) set in ``environ``, nested as in the file, for the model ``root``.

    Sections are read in the model's order (the first unparsable one is the one named), and
    within one the shorter paths first, so that a part lands in the whole it overrides."""
    order = {name: k for k, name in enumerate(root.model_fields)}
    wholes: dict[str, Any] = {}
    parts_set: dict[str, Any] = {}
    for var, parts in sorted(overrides.items(), key=lambda item: (order[item[1][0]], len(item[1]), item[0])):
        text = environ[var]
        section = parts[0]
        if len(parts) == 1:  # a whole section: always JSON, an empty value too
            wholes[section] = _decoded(text, (True, False), var, section, overrides)
            continue
        node: Any = parts_set
        annotation: Any = root
        part: tuple[Any, bool] | None = None
        for depth, key in enumerate(parts):
            part = _part(annotation, key) if annotation is not None else None
            annotation = part[0] if part is not None else None
            if depth < len(parts) - 1 and isinstance(node, dict):
                node = node.setdefault(key, {})
        if not isinstance(node, dict):  # inside a whole that is not a mapping: pydantic refuses that whole
            continue
        rule = (False, False)
        if part is not None and text:
            as_json, keep_text = json_rule(part[0])
            rule = (as_json, keep_text or not part[1])  # a mapping's value may be text
        node[parts[-1]] = _decoded(text, rule, var, section, overrides)
    out = dict(parts_set)
    for section, whole in wholes.items():  # a whole that is not a mapping takes no parts
        out[section] = merged(whole, parts_set.get(section, {})) if isinstance(whole, dict) else whole
    return out


def merged(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``update`` over it, mapping by mapping (any other value is replaced)."""
    out = dict(base)
    for key, value in update.items():
        old = out.get(key)
        out[key] = merged(old, value) if isinstance(old, dict) and isinstance(value, dict) else value
    return out


__all__ = ["environment_values", "json_rule", "merged"]
