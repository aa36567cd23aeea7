"""Two source trees side by side, for the A/B benches (bench/dense_ab.py, bench/plan_ab.py): each
run a fresh process of the calling script importing its package from one tree, the runs
alternating ``base, this, this, base, ...`` so that the machine's moment hits both alike.

Imported by those scripts as ``tree_ab`` (their own folder), not as ``bench.tree_ab``: a child
imports the ``bench`` helpers of the tree it measures, which a ``bench`` package bound to this
tree first would shadow.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

HERE = Path(__file__).resolve().parents[1]


def import_from(root: str, package: str) -> ModuleType:
    """``package`` imported with tree ``root`` first on the path; exits naming where it came from
    when that is another tree (an installed copy found first)."""
    sys.path.insert(0, root)
    module = importlib.import_module(package)
    if not str(Path(str(module.__file__)).resolve()).startswith(str(Path(root).resolve())):
        raise SystemExit(f"{package} was imported from {module.__file__}, not from {root}")
    return module


def alternating_runs(script: str, base: str, rounds: int, child_args: Callable[[str], list[str]],
                     environment: Callable[[str], dict[str, str] | None] = lambda name: None) -> dict[str, list[dict]]:
    """``rounds`` runs of each tree (``"base"``: the folder ``base``, ``"this"``: this one), each
    ``python script *child_args(tree)`` in the tree's folder with ``environment(name)`` (None:
    this process's), alternating; each run's last stdout line as JSON, by tree name."""
    trees = {"base": str(Path(base).resolve()), "this": str(HERE)}
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for k in range(rounds):
        for name in (("base", "this") if k % 2 == 0 else ("this", "base")):
            child = subprocess.run([sys.executable, script, *child_args(trees[name])], capture_output=True, text=True,
                                   check=True, cwd=trees[name], env=environment(name))
            runs[name].append(json.loads(child.stdout.strip().splitlines()[-1]))
    return runs
