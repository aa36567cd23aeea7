"""The automatic choice checked on a protocol's own draws, never its test runs.

Where a protocol gives a student k runs out of more drawn ones (the nested draws of the Pioneer
and data-efficiency protocols), the student runs a case did *not* get are terrain of the
same source that neither its models nor its choice saw, and not the test runs: they can
judge a decision rule. For every such case this scores direct and the transfers on those
unused runs, and applies each candidate rule (``decide``'s ``confidence``, ``min_blocks``,
``margin``) to the case's validation evidence: the rule's excess over direct on the unused
runs is what it would cost. ``python -m costmodel.experiments.auto_check NAME`` (after
``terrex experiment NAME``, whose cached trainings it reads) prints one JSON line per rule.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from costmodel.experiments.experiment import pools_of
from costmodel.experiments.training_plan import TRANSFERS, plan_trainings
from costmodel.experiments.pools import DEFAULT_CACHE, load_runs
from costmodel.experiments.protocols import get_protocol
from costmodel.experiments.scenarios import draw_scenarios
from costmodel.experiments.tasks import model_dir
from costmodel.learn.transfer import DEFAULT_FOLDS, DIRECT, TRANSFER_OPTIONS, decide, fold_splits, make_student
from costmodel.learn.transfer.selection import MARGIN, decide_folds, fold_evidence, pool

# "sequential": the rule of costmodel.learn.transfer.selection (fold 0's screen, then its best transfer
# confirmed on the pooled folds); otherwise the best of all candidates pooled over every fold
RULES = {"p95": {"confidence": 0.95, "min_blocks": 8, "margin": 0.0, "folds": DEFAULT_FOLDS},
         "p99": {"confidence": 0.99, "min_blocks": 8, "margin": 0.0, "folds": DEFAULT_FOLDS},
         "p95-margin5": {"confidence": 0.95, "min_blocks": 8, "margin": 0.05, "folds": DEFAULT_FOLDS},
         "p95-margin10": {"confidence": 0.95, "min_blocks": 8, "margin": 0.10, "folds": DEFAULT_FOLDS},
         "p95-margin15": {"confidence": 0.95, "min_blocks": 8, "margin": 0.15, "folds": DEFAULT_FOLDS},
         "p95-fold0": {"confidence": 0.95, "min_blocks": 8, "margin": 0.0, "folds": 1},
         "p99-fold0": {"confidence": 0.99, "min_blocks": 8, "margin": 0.0, "folds": 1},
         "sequential-p95-margin10 (the rule)": {"confidence": TRANSFER_OPTIONS["confidence"],
                                                "min_blocks": TRANSFER_OPTIONS["min_blocks"], "margin": MARGIN,
                                                "folds": DEFAULT_FOLDS, "sequential": True}}


def case_evidence(name: str, cache: Path, scenarios: int | None = None, pioneer_data: Path | None = None) -> list[dict]:
    """Per case with unused student draws: the unused runs' RMSE of each candidate and the
    validation predictions the rules decide on."""
    from costmodel.model.cost_model import load_cost_model
    from costmodel.learn.evaluation import evaluate

    protocol = get_protocol(name)
    if scenarios is not None:
        protocol = replace(protocol, scenarios=scenarios)
    drawn = draw_scenarios(protocol, pools_of(protocol, cache, pioneer_data))
    _, cases = plan_trainings(protocol, drawn, cache)
    found = []
    for case in cases:
        if case.teacher is None:
            continue
        scenario = drawn[case.scenario]
        all_student = scenario.runs["student"] + scenario.runs.get("student_extra", [])
        unused = load_runs(all_student[len(case.student_runs):])
        if not unused:
            continue
        runs = load_runs(case.student_runs)
        spec = case.row.student
        student = make_student(None, runs, robot=spec.robot, cost=spec.cost, channels=list(spec.channels),
                               epochs=case.row.epochs, seed=case.scenario,
                               options={**protocol.recipe, "window": spec.window})
        splits = fold_splits(runs, student.opts["val_fraction"], case.scenario, DEFAULT_FOLDS)
        folds = []
        for k, (_, val_runs, _) in enumerate(splits):
            models = {v: load_cost_model(model_dir(cache, case.tasks[v if k == 0 else f"fold{k}:{v}"]))
                      for v in (DIRECT, *TRANSFERS)}
            folds.append(fold_evidence(models, val_runs, student))
            if k == 0:
                unused_rmse = {v: evaluate(model, unused)["rmse"] for v, model in models.items()}
        found.append({"case": (case.scenario, case.row.label, case.row.group), "folds": folds, "seed": case.scenario,
                      "unused": unused_rmse})
    return found


def rule_figures(evidence: list[dict], rule: dict, resamples: int = 2000) -> dict:
    """What ``rule`` would have cost on the unused draws: the largest excess over direct, how
    many cases exceed +2 %, and the share of the best transfer's gain it keeps (cases where
    the best transfer beats direct there by more than 5 %)."""
    excess, gains = [], []
    rule = dict(rule)
    folds, sequential = rule.pop("folds"), rule.pop("sequential", False)
    for case in evidence:
        if sequential:
            choice = decide_folds(case["folds"][:folds], resamples=resamples, seed=case["seed"], **rule)[0]
        else:
            predictions, y, groups, blocks = pool(case["folds"][:folds], list(case["folds"][0][0]))
            choice = decide(predictions, y, groups, blocks, resamples=resamples, seed=case["seed"], **rule)[0]
        unused = case["unused"]
        excess.append(unused[choice] / unused[DIRECT] - 1.0)
        best = min(unused[v] for v in TRANSFERS)
        if best < 0.95 * unused[DIRECT]:
            gains.append((unused[DIRECT] - best, unused[DIRECT] - unused[choice]))
    share = (float(np.mean([a for _, a in gains]) / np.mean([b for b, _ in gains]))) if gains else None
    return {"cases": len(evidence), "max_excess": max(excess), "over_2pct": int(sum(e > 0.02 for e in excess)),
            "gain_cases": len(gains), "gain_share": share}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=("pioneer", "efficiency"))
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    parser.add_argument("--scenarios", type=int)
    parser.add_argument("--pioneer-data", type=Path, help="the chavez2018 folder (the pioneer protocol)")
    args = parser.parse_args(argv)
    evidence = case_evidence(args.name, args.cache, args.scenarios, args.pioneer_data)
    for label, rule in RULES.items():
        print(json.dumps({"protocol": args.name, "rule": label, **rule, **rule_figures(evidence, rule)}))


if __name__ == "__main__":
    main()
