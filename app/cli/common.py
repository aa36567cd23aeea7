"""Small helpers shared by the command modules."""

from __future__ import annotations

import json
import sys
from typing import Any


def parse_csv_list(text: str | None) -> list[str] | None:
    """``"elevation,a,b"`` → ``["elevation", "a", "b"]``; None stays None."""
    if text is None:
        return None
    return [item.strip() for item in text.split(",") if item.strip()]


def print_json(obj: Any) -> None:
    """One JSON line on stdout (what `--json` options print)."""
    json.dump(obj, sys.stdout, separators=(",", ":"))
    sys.stdout.write("\n")
