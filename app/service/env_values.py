"""Typed values of the service's environment variables, with one clear message per kind.

Shared by the service's settings (:meth:`app.service.settings.Settings.from_env`) and the work
pools (:func:`app.service.work.worker_nice`, read in each worker thread and process, where no
``Settings`` exists: a worker inherits the service's environment). A module of its own because
settings.py imports work.py.
"""

from __future__ import annotations

from costmodel.core.errors import TerrexError

KIND_WORDS = {int: "a whole number", float: "a number"}


def _flag(text: str) -> bool:
    word = text.strip().lower()
    if word in ("1", "true", "yes", "on"):
        return True
    if word in ("0", "false", "no", "off"):
        return False
    raise ValueError(text)


def env_value(variable: str, raw: str | None, kind: type, minimum: float, default):
    """``raw`` (the value of the environment variable ``variable``, or None when unset) as
    ``kind`` (str, bool, int or float), at least ``minimum`` for a number; ``default`` when unset
    or blank. A malformed or too small value is a :class:`TerrexError` that names the variable,
    what it takes and what it got."""
    if raw is None or raw.strip() == "":
        return default
    if kind is str:
        return raw
    if kind is bool:
        try:
            return _flag(raw)
        except ValueError:
            raise TerrexError(f"{variable} must be a flag (1 or 0), got {raw!r}") from None
    try:
        value = kind(raw)
    except ValueError:
        value = None
    if value is None or not value >= minimum:
        raise TerrexError(f"{variable} must be {KIND_WORDS[kind]}, {minimum:g} or more, got {raw!r}")
    return value
