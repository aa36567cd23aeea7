"""The recorded experiments against the constant predictor, side by side, per protocol.

    python bench/constant_baseline.py --json [--results docs/results] [table1 table4 ...]

For every protocol folder under ``--results`` (``NAME/results.json`` written by ``terrex
experiment NAME``), the cases are re-derived exactly as the experiment drew them (the same
pools, scenario draws and plan; no training), each case is scored with
``costmodel.experiments.baseline.case_baselines`` (the student's mean training target at
every test pose), and set beside the recorded test RMSE of every column. Newer results.json
files carry this ``mean`` column themselves; this re-derives it for the ones written before
it existed, and checks it against the recorded one where present.

Prints ONE JSON line: per protocol, the mean RMSE of every column and of the baseline, each
column's ratio to the baseline (< 1: the models learned something beyond the average cost),
and in how many cases each column beats the baseline; per group as well.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PIONEER_DATA = ROOT.parent / "shared" / "data" / "chavez2018"
sys.path.insert(0, str(ROOT))

from costmodel.experiments.baseline import case_baselines  # noqa: E402 - after the sys.path line above
from costmodel.experiments.experiment import pools_of  # noqa: E402 - after the sys.path line above
from costmodel.experiments.training_plan import plan_trainings  # noqa: E402 - after the sys.path line above
from costmodel.experiments.pools import DEFAULT_CACHE  # noqa: E402 - after the sys.path line above
from costmodel.experiments.protocols import BASELINE, VARIANTS, get_protocol  # noqa: E402 - after the sys.path line above
from costmodel.experiments.scenarios import draw_scenarios  # noqa: E402 - after the sys.path line above


def baselines(name: str, cases_recorded: list[dict], cache: Path) -> list[float]:
    """The baseline RMSE of every recorded case, in the recorded order."""
    protocol = get_protocol(name)
    _, cases = plan_trainings(protocol, draw_scenarios(protocol, pools_of(protocol, cache, PIONEER_DATA)), cache)
    by_key = {(c.scenario, c.row.label, c.row.group): c for c in cases}
    matched = [by_key[(record["scenario"], record["row"], record["group"])] for record in cases_recorded]
    for case, record in zip(matched, cases_recorded):
        if [p.name for p in case.student_runs] != record["student_runs"]:
            raise SystemExit(f"{name}: scenario {record['scenario']} {record['row']} was drawn from other runs "
                             f"than recorded; the pools or draws changed since the results were written")
    return [baseline["rmse"] for baseline in case_baselines(matched, protocol.recipe)]


def compare(cases: list[dict], base: list[float]) -> dict:
    """Mean RMSE per column and of the baseline, ratios to it, cases where each beats it."""
    base = np.asarray(base)
    out = {"cases": len(cases), BASELINE: round(float(base.mean()), 4)}
    for column in VARIANTS:
        if not all(column in c["rmse"] for c in cases):
            continue
        values = np.array([c["rmse"][column] for c in cases])
        out[column] = round(float(values.mean()), 4)
        out[f"{column}/{BASELINE}"] = round(float(values.mean() / base.mean()), 3)
        out[f"{column}_beats_{BASELINE}"] = int((values < base).sum())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="protocols (default: every folder with a results.json)")
    parser.add_argument("--results", type=Path, default=ROOT / "docs" / "results")
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    parser.add_argument("--json", action="store_true", help="print only the JSON line")
    args = parser.parse_args()
    names = args.names or sorted(p.parent.name for p in args.results.glob("*/results.json"))
    report = {}
    for name in names:
        cases = json.loads((args.results / name / "results.json").read_text())["cases"]
        base = baselines(name, cases, args.cache)
        recorded = [c["rmse"].get(BASELINE) for c in cases]
        drift = max((abs(r - b) for r, b in zip(recorded, base) if r is not None), default=None)
        entry = {"all": compare(cases, base), "max_abs_diff_to_recorded_mean": drift}
        groups = sorted({c["group"] for c in cases})
        if len(groups) > 1:
            entry["groups"] = {g: compare([c for c in cases if c["group"] == g],
                                          [b for c, b in zip(cases, base) if c["group"] == g]) for g in groups}
        report[name] = entry
        if not args.json:
            print(name, json.dumps(entry["all"]), file=sys.stderr)
    print(json.dumps({"bench": "constant_baseline", "protocols": report}))


if __name__ == "__main__":
    main()
