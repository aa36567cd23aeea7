"""The p_max and λ rules of bench/p_max_choice.py and bench/lambda_choice.py with the classifier the
bench plans with (issue 28, round 10): on training terrain, without cross-fitting.

    PYTHONPATH=. python docs/results/traversable/held_out_choice.py ROBOT FIRST COUNT --cache DIR >> FILE
    PYTHONPATH=. python docs/results/traversable/held_out_choice.py --summarise FILE

The cross-fitted classifiers the rules choose with (two halves in round 9, five folds in round 10)
put P on stuck cells at another level than bench/paths.py's planning classifier (all 20 training
runs) does — stuck_reading.py: a median of 0.34 (halves) and 0.49 (five folds) against the
planning classifier's 0.071 on further training terrain — so a p_max chosen with them is applied
to a P it was not chosen for. Here the planning classifier itself (loaded from bench/paths.py's
cache) scores further terrains of the training family, i = FIRST … FIRST + COUNT − 1 of
``derived_seed(1400, "runs", i)`` with i ≥ 20 (terrain it never trained on; never a test seed),
and the rules' own per-terrain counts run there (``bench.p_max_choice.terrain_counts``,
``bench.lambda_choice.terrain_outcomes``): one JSON line per terrain. ``--summarise`` sums the
lines and prints each rule's pick (``pick`` of either module) with the counts."""
import argparse
import json
import sys
import time
from pathlib import Path

from bench.lambda_choice import FACTOR_GRID, summarise, terrain_outcomes
from bench.lambda_choice import pick as pick_factor
from bench.p_max_choice import pick as pick_p_max
from bench.p_max_choice import terrain_counts
from bench.path_models import TRAIN_SEED, Settings, training_runs
from bench.paths import mapped
from bench.stuck_paths import P_MAX_GRID, cached_classifier
from costmodel.sim.seeds import derived_seed


def summed(lines: list[dict]) -> dict:
    """Both rules' picks from the per-terrain lines."""
    counts = {p: {key: sum(line["p_max_counts"][str(p)][key] for line in lines)
                  for key in ("pairs", "refused", "wrong_refusals", "stuck")} for p in P_MAX_GRID}
    outcomes = {f: {key: [v for line in lines for v in line["lambda_outcomes"][str(f)][key]]
                    for key in ("regret", "stuck")} for f in FACTOR_GRID}
    factors = summarise(outcomes)
    return {"terrains": sorted(line["seed"] for line in lines), "p_max": pick_p_max(counts),
            "p_max_counts": {str(p): counts[p] for p in P_MAX_GRID}, "factor": pick_factor(factors),
            "factor_counts": {str(f): factors[f] for f in FACTOR_GRID}}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robot", nargs="?")
    parser.add_argument("first", type=int, nargs="?")
    parser.add_argument("count", type=int, nargs="?")
    parser.add_argument("--cache", type=Path)
    parser.add_argument("--summarise", type=Path, nargs="+", metavar="FILE")
    args = parser.parse_args()
    if args.summarise:
        lines = [json.loads(text) for file in args.summarise for text in file.read_text().splitlines() if text]
        print(json.dumps(summed(lines)))
        sys.exit(0)
    settings = Settings()
    if args.first < settings.train_runs:
        raise SystemExit(f"terrains below i = {settings.train_runs} are the classifier's training terrains")
    classifier, _ = cached_classifier(settings, args.robot, lambda: training_runs(args.robot, settings), args.cache,
                                      lambda text: print(text, file=sys.stderr))
    for i in range(args.first, args.first + args.count):
        seed, began = derived_seed(TRAIN_SEED, "runs", i), time.perf_counter()
        if seed in settings.seeds:
            raise SystemExit("a held-out training terrain is a test seed")
        counts = terrain_counts(classifier, args.robot, seed, settings, mapped)
        outcomes = terrain_outcomes(classifier, args.robot, seed, settings, mapped)
        print(json.dumps({"robot": args.robot, "i": i, "seed": seed,
                          "p_max_counts": {str(p): counts[p] for p in P_MAX_GRID},
                          "lambda_outcomes": {str(f): outcomes[f] for f in FACTOR_GRID},
                          "seconds": round(time.perf_counter() - began, 1)}), flush=True)
