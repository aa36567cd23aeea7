"""JSON from outside (model cards, safetensors headers, request bodies), parsed with bounds.

Python's ``json`` has no depth option: 100 000 nested brackets raise RecursionError, and
a few hundred levels parse but break whatever walks the result recursively later
(``copy.deepcopy``). :func:`parse_json` turns both into a clear :class:`TerrexError` and
refuses values nested deeper than :data:`MAX_DEPTH` — the parser gives up after ~1000 levels,
so the work is bounded too.
"""

from __future__ import annotations

import json

from costmodel.core.errors import FormatError, TerrexError

MAX_DEPTH = 64  # nesting of arrays and objects (a model card has 4 levels, a JSON map 3)


def parse_json(data: bytes | str, what: str, *, max_depth: int = MAX_DEPTH,
               error: type[TerrexError] = FormatError) -> object:
    """The value of JSON text ``data``; ``error`` (naming ``what``) when it is not valid JSON
    (UTF-8 for bytes) or nests arrays and objects deeper than ``max_depth``."""
    try:
        value = json.loads(data)
    except RecursionError:
        raise error(f"{what}: JSON nested deeper than {max_depth} levels") from None
    except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError, too many digits
        raise error(f"{what}: not valid JSON ({exc})") from None
    if json_depth(value, max_depth) > max_depth:
        raise error(f"{what}: JSON nested deeper than {max_depth} levels")
    return value


def json_depth(value: object, stop_past: int = MAX_DEPTH) -> int:
    """Nesting depth of a decoded JSON value (a scalar 0, ``[]`` 1, ``[[1]]`` 2); stops
    counting once past ``stop_past``. Iterative: no recursion limit."""
    deepest = 0
    pending = [(value, 1)] if isinstance(value, (list, dict)) else []
    while pending:
        node, depth = pending.pop()
        deepest = max(deepest, depth)
        if deepest > stop_past:
            break
        children = node.values() if isinstance(node, dict) else node
        kinds = set(map(type, children))  # at C speed for the long lists of numbers of maps
        if list in kinds or dict in kinds:
            pending.extend((child, depth + 1) for child in children if isinstance(child, (list, dict)))
    return deepest
