"""What every configuration section shares: the home folder, the checked number types and the
frozen, unknown-key-refusing section base (see ``service.config``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field


def _find_home() -> Path:
    """The folder holding ``config/`` and ``dbc/``: $DAMPWATCH_HOME, else the source tree
    (editable install, checkout), else the working directory (``pip install .`` elsewhere)."""
    env = os.environ.get("DAMPWATCH_HOME")
    if env:
        return Path(env)
    source_tree = Path(__file__).resolve().parents[1]
    if (source_tree / "config" / "default.yaml").is_file():
        return source_tree
    return Path.cwd()


REPO_ROOT = _find_home()
DEFAULT_CONFIG_PATH = REPO_ROOT / "config" / "default.yaml"
DEFAULT_DBC_PATH = REPO_ROOT / "dbc" / "dampwatch.dbc"
ENV_PREFIX = "DAMPWATCH_"
# DAMPWATCH_* variables that are not settings (read by _find_home; set by the systemd unit
# and the Dockerfile): every other DAMPWATCH_* variable must name a setting.
ENV_NOT_SETTINGS = frozenset({"DAMPWATCH_HOME"})
ROLES: tuple[str, ...] = ("axle", "bogie", "body")  # the node messages of one position


def _refuse_bool(value: Any) -> Any:
    """YAML reads ``true`` as a bool and pydantic would take it as 1: a number written as
    ``true`` is a mistake, not a 1. Strings (the environment's ``"4"``) still parse."""
    if isinstance(value, bool):
        raise ValueError("must be a number, not a boolean")
    return value


Int = Annotated[int, BeforeValidator(_refuse_bool)]
Name = Annotated[str, Field(min_length=1)]
Float = Annotated[float, BeforeValidator(_refuse_bool)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
