"""Where a suite run's time went: the lines ``TERREX_TEST_TIMES=FILE pytest ...`` wrote
(tests/conftest.py), summed per module, per kind of test, per set-up and, in a pytest-xdist run,
per worker.

``python -m tests.testkit.durations FILE [TOP]``. A test's kind is the first of its tiers in
``KINDS`` (a browser test also starts a server; its time counts as the browser's); a module
fixture's set-up (a server start, a training) is timed in the set-up of the first test that
needs it."""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

KINDS = ("browser", "ray", "server", "training", "pool", "subprocess", "slow")


def kind(tiers: list[str]) -> str:
    """The kind a test's time is counted under (``fast``: none of the tiers)."""
    return next((tier for tier in KINDS if tier in tiers), "fast")


def summary(lines: list[dict], top: int = 25) -> str:
    """A plain-text table of the run's seconds (wall, and CPU where recorded): total, per kind, per
    module, the largest set-ups."""
    by_module: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    by_kind: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    tests_of_kind: dict[str, set[str]] = defaultdict(set)
    # CPU-seconds of the test process tree (lines written before they were recorded have none)
    cpu_of_module: dict[str, float] = defaultdict(float)
    cpu_of_kind: dict[str, float] = defaultdict(float)
    setups = []
    for line in lines:
        module = line["test"].split("::", 1)[0]
        by_module[module][line["when"]] += line["seconds"]
        by_kind[kind(line["tiers"])][line["when"]] += line["seconds"]
        tests_of_kind[kind(line["tiers"])].add(line["test"])
        cpu_of_module[module] += line.get("cpu", 0.0)
        cpu_of_kind[kind(line["tiers"])] += line.get("cpu", 0.0)
        if line["when"] == "setup":
            setups.append((line["seconds"], line["test"]))
    total = sum(line["seconds"] for line in lines)
    tests = len({line["test"] for line in lines})
    out = [f"{tests} tests, {total:.0f} s in all (set-up + call + teardown), {sum(cpu_of_kind.values()):.0f} CPU-s"]
    by_worker: dict[str, float] = defaultdict(float)
    for line in lines:
        by_worker[line.get("worker", "")] += line["seconds"]
    if set(by_worker) - {""}:  # a pytest-xdist run (-n N): the workers' test phases side by side
        out.append("per worker: " + ", ".join(f"{worker} {seconds:.0f} s" for worker, seconds in sorted(by_worker.items())))
    out += ["", "kind        tests  set-up s  call s  teardown s  total s    CPU-s"]
    for name, phases in sorted(by_kind.items(), key=lambda item: -sum(item[1].values())):
        out.append(f"{name:<11} {len(tests_of_kind[name]):>5} {phases['setup']:>9.0f} {phases['call']:>7.0f} "
                   f"{phases['teardown']:>11.0f} {sum(phases.values()):>8.0f} {cpu_of_kind[name]:>8.0f}")
    out += ["", f"modules (the {top} largest)", "   total s  set-up s    CPU-s  module"]
    for module, phases in sorted(by_module.items(), key=lambda item: -sum(item[1].values()))[:top]:
        out.append(f"{sum(phases.values()):>10.0f} {phases['setup']:>9.0f} {cpu_of_module[module]:>8.0f}  {module}")
    out += ["", f"set-ups (the {top} largest)"]
    out += [f"{seconds:>10.1f}  {test}" for seconds, test in sorted(setups, reverse=True)[:top]]
    return "\n".join(out)


def main(argv: list[str]) -> int:
    lines = [json.loads(text) for text in Path(argv[0]).read_text().splitlines() if text.strip()]
    print(summary(lines, int(argv[1]) if len(argv) > 1 else 25))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
