"""Every lint or type suppression names what it suppresses and says why, on its own line
(a noqa comment with its codes then a reason, a type-ignore comment with its codes in brackets
then a comment of its own with the reason, as mypy wants it): ruff and mypy check that each is used, this that none is bare."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CHECKED = ("app", "costmodel", "planner", "bench", "tests")
SUPPRESSION = re.compile(r"#\s*(noqa|type:\s*ignore)\b(.*)$")
WITH_REASON = re.compile(r"^(?::\s*[A-Z]+[0-9]+(?:\s*,\s*[A-Z]+[0-9]+)*\s*[-–(:;,]?"
                         r"|\[[a-z-]+(?:\s*,\s*[a-z-]+)*\]\s*#)"
                         r"\s*[A-Za-z(]")


def test_every_noqa_and_type_ignore_names_its_code_and_gives_a_reason():
    bare = []
    for root in CHECKED:
        for path in sorted((REPO / root).rglob("*.py")):
            for number, line in enumerate(path.read_text().splitlines(), 1):
                found = SUPPRESSION.search(line)
                if found and not WITH_REASON.match(found.group(2)):
                    bare.append(f"{path.relative_to(REPO)}:{number}: {line.strip()}")
    assert bare == [], "suppressions without a code or a reason:\n" + "\n".join(bare)
