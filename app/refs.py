"""Model references: ``name``, ``name@version`` and ``name@alias``.

A version is an immutable positive integer assigned by the store; an alias is a movable name
for one version (``default`` marks a robot's default model). ``latest`` is implicit: the
highest version of a name; a bare ``name`` means ``name@latest``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from costmodel.core.errors import TerrexError

NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}"
ALIAS_PATTERN = r"[A-Za-z][A-Za-z0-9_.-]{0,63}"
LATEST = "latest"
DEFAULT_ALIAS = "default"

_NAME = re.compile(NAME_PATTERN)
_ALIAS = re.compile(ALIAS_PATTERN)


def _is_number(tag: str) -> bool:
    return tag.isascii() and tag.isdigit()  # str.isdigit alone also takes '²', which int() refuses


@dataclass(frozen=True)
class ModelRef:
    """A parsed reference: ``tag`` is a version number (as text) or an alias."""

    name: str
    tag: str = LATEST

    @property
    def version(self) -> int | None:
        """The version number when the tag is one, else None."""
        return int(self.tag) if _is_number(self.tag) else None

    def __str__(self) -> str:
        return f"{self.name}@{self.tag}"


def check_name(name: str) -> str:
    """``name`` when it is a valid model or robot name; a clear error otherwise."""
    if not _NAME.fullmatch(name):
        raise TerrexError(f"invalid name {name!r}: use 1-64 letters, digits, '_', '.', '-', "
                          "starting with a letter or digit")
    return name


def check_alias(alias: str, *, settable: bool = False) -> str:
    """``alias`` when valid; ``latest`` is implicit and cannot be set when ``settable``."""
    if not _ALIAS.fullmatch(alias):
        raise TerrexError(f"invalid alias {alias!r}: use 1-64 letters, digits, '_', '.', '-', "
                          "starting with a letter")
    if settable and alias == LATEST:
        raise TerrexError(f"alias {LATEST!r} is implicit (the highest version) and cannot be set")
    return alias


def parse_ref(text: str) -> ModelRef:
    """Parse ``name``, ``name@3`` or ``name@alias``; a clear error for anything else."""
    name, sep, tag = str(text).partition("@")
    if sep and not tag:
        raise TerrexError(f"invalid model reference {text!r}: nothing after '@'")
    check_name(name)
    tag = tag or LATEST
    if _is_number(tag):
        if int(tag) < 1:
            raise TerrexError(f"invalid model reference {text!r}: versions start at 1")
        return ModelRef(name, str(int(tag)))
    check_alias(tag)
    return ModelRef(name, tag)


# --- built-in models -------------------------------------------------------------------------

BUILTIN_PREFIX = "builtin:"          # costmodel.model.geometric's reserved prefix (no name holds ':')
BUILTIN_MODELS = ("builtin:geometric",)
BUILTIN_PATTERN = "|".join(re.escape(name) for name in BUILTIN_MODELS)


@dataclass(frozen=True)
class BuiltinRef:
    """A built-in model (``builtin:geometric``) for one robot: no stored version, no training."""

    model: str
    robot: str

    def __str__(self) -> str:
        """The costmap cache's key of this model (``builtin:geometric/spot``)."""
        return f"{self.model}/{self.robot}"


def is_builtin(text: str) -> bool:
    """True for a reserved ``builtin:...`` reference."""
    return str(text).startswith(BUILTIN_PREFIX)


def parse_builtin(text: str, robot: str | None) -> BuiltinRef:
    """``builtin:geometric`` for ``robot``; a clear error for an unknown built-in or no robot."""
    if text not in BUILTIN_MODELS:
        raise TerrexError(f"unknown built-in model {text!r} (built-in: {', '.join(BUILTIN_MODELS)})")
    if robot is None:
        raise TerrexError(f"model {text} is built for a robot: give robot (e.g. spot)")
    check_name(robot)
    return BuiltinRef(text, robot)


def model_name(key: str) -> str:
    """The model name of an in-memory cache key (``name@version``, or a built-in's key)."""
    return key.split("/")[0] if is_builtin(key) else parse_ref(key).name
