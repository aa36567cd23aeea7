"""Text from outside, bounded: run attributes, file names, names and strings of model cards.

A run file's ``robot`` of 20 MB would be stored, listed and sent with every ``GET
/v1/datasets``; a NUL or a newline in a name breaks HDF5 attributes, log lines and file
names. :func:`check_text` bounds the length and refuses control characters and unpaired
surrogates (which UTF-8 cannot encode), naming the field.
"""

from __future__ import annotations

import unicodedata

from costmodel.core.errors import FormatError, TerrexError

# Longest text (characters) of each kind of field (docs/formats.md, "Values and geometry")
MAX_NAME = 64       # a robot's name (profiles: 1-64 characters)
MAX_LABEL = 256     # an area, a frame, a layer name, a file name
MAX_TEXT = 4096     # a run's source, a string of a model card


def check_text(value: object, what: str, max_length: int = MAX_TEXT, *, min_length: int = 0,
               error: type[TerrexError] = FormatError) -> str:
    """``value`` as a str of ``min_length``-``max_length`` characters without control
    characters (NUL, newline, ...) or unpaired surrogates; ``error`` naming ``what`` otherwise."""
    if not isinstance(value, str):
        raise error(f"{what} must be text, got {type(value).__name__}")
    if not min_length <= len(value) <= max_length:
        raise error(f"{what} must have {min_length} to {max_length} characters, got {len(value)}")
    bad = next((c for c in value if unicodedata.category(c) in ("Cc", "Cs")), None)
    if bad is not None:
        raise error(f"{what} {value[:40]!r} holds the control character U+{ord(bad):04X}")
    return value
