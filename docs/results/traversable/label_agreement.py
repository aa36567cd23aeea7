"""How well does the traversable label mark where the simulated robot is stuck? On bench/paths.py's
training runs only (its 20 training terrain seeds, never a test terrain), for docs/results.md
(issue 28, the label's d and T):

    python docs/results/traversable/label_agreement.py ROBOT [RUNS] [HEADINGS]

For each training run of ROBOT (the first RUNS of bench/paths.py's, default all 20) the
simulator's truth at each pose — ``stuck_mask`` of the run's terrain at the pose's cell and the
heading bin nearest its yaw (HEADINGS bins, default 16) — against the label of every rule of a
small grid around today's default: the advance share d / (v_cmd · T) and the horizon T. Per rule,
over the poses the rule labels: the label's positive rate, the truth's, AUC of the 0/1 label as a
score (balanced accuracy), precision, recall and F1. Prints one JSON line. Nothing is trained.
"""
import json
import sys
import time

import numpy as np

from bench.path_models import Settings, train_terrain_seeds
from costmodel.core.traversability import ADVANCE_SHARE, HORIZON_S, LabelRule, traversable_labels
from costmodel.learn.metrics import auc
from costmodel.sim import generate_terrain, simulate_run, stuck_mask
from costmodel.sim.truth import pose_values

SHARES = (ADVANCE_SHARE, 0.35, 0.30, 0.25, 0.20, 0.15, 0.10, 0.05)
HORIZONS = (1.0, HORIZON_S, 2.0, 3.0, 4.5)


def labels(trajectory, share: float, horizon_s: float) -> np.ndarray:
    """The label with d = ``share`` · v_cmd · T over ``horizon_s`` (NaN unlabelled)."""
    return traversable_labels(trajectory, LabelRule(horizon_s, None, share))


def agreement(label: np.ndarray, truth: np.ndarray) -> dict:
    """The 0/1 ``label`` against the 0/1 ``truth`` on the poses the label is defined at."""
    keep = np.isfinite(label)
    y, t = label[keep], truth[keep]
    tp = float(np.sum((y == 1) & (t == 1)))
    precision = tp / max(float(np.sum(y == 1)), 1.0)
    recall = tp / max(float(np.sum(t == 1)), 1.0)
    return {"poses": int(keep.sum()), "label_rate": float(y.mean()), "truth_rate": float(t.mean()),
            "auc": auc(y, t), "precision": precision, "recall": recall,
            "f1": 2 * precision * recall / (precision + recall) if precision + recall else 0.0}


def main(robot: str, runs: int, headings: int) -> dict:
    began = time.perf_counter()
    settings = Settings()
    label_parts: dict[tuple[float, float], list[np.ndarray]] = {(s, h): [] for s in SHARES for h in HORIZONS}
    truths = []
    for seed in train_terrain_seeds(settings)[:runs]:
        terrain = generate_terrain(seed, size_m=20.0)
        run = simulate_run(terrain, robot, seed, duration_s=settings.train_duration_s)
        truths.append(pose_values(stuck_mask(terrain, robot, headings), run))
        for share, horizon in label_parts:
            label_parts[share, horizon].append(labels(run.trajectory, share, horizon))
    truth = np.concatenate(truths)
    rows = [{"share": share, "horizon_s": horizon, **agreement(np.concatenate(parts), truth)}
            for (share, horizon), parts in label_parts.items()]
    return {"robot": robot, "runs": runs, "headings": headings, "default_share": ADVANCE_SHARE,
            "rules": rows, "seconds": round(time.perf_counter() - began, 1)}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 20,
                          int(sys.argv[3]) if len(sys.argv) > 3 else 16)))
