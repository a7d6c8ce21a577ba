"""``@value``: the clock's per-batch value classes, frozen to the type checker, plain at run time.

A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``: about
1.3 k instructions a field, against 0.1 k for a plain one. A node clock makes some 140
fields of such values per batch (the tables of bins, the fit, placements, held parts,
trust evidence, the samples it emits), about 5 % of its instructions. A ``@value`` class
is a dataclass that mypy treats as frozen (assigning to a field is a type error, as it
was) and that hashes as a frozen one does (by its fields); only the run-time refusal of
an assignment is gone, which nothing relies on: the type check is what keeps them values.
"""

from __future__ import annotations

from dataclasses import Field, dataclass, field
from typing import TypeVar, dataclass_transform

_T = TypeVar("_T")


@dataclass_transform(frozen_default=True, field_specifiers=(field, Field))
def value(cls: type[_T]) -> type[_T]:
    """``@dataclass(frozen=True)`` to the type checker; ``@dataclass(unsafe_hash=True)`` at run time."""
    return dataclass(cls, unsafe_hash=True)


__all__ = ["value"]
