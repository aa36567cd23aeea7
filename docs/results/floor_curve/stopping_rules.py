"""Issue 23 round 9: stopping rules read off epoch_curve.py's trainings (one JSON line per seed
and epoch). A rule sees only the training's own validation RMSE (``inner_val_rmse``) up to the
epoch it stops at and names the epoch whose weights it keeps; its figure is the fold's
``floor_gap`` of that epoch's network (no shrink fall-back, so a little above what a training
keeps where the fall-back shrinks).

    python docs/results/floor_curve/stopping_rules.py EPOCHS.jsonl
"""
import json
import sys
from collections import defaultdict

import numpy as np


def patience_rule(patience: int, smooth: int = 1, min_epochs: int = 1):
    """Stop after ``patience`` epochs without a lower (``smooth``-epoch trailing mean of the)
    validation RMSE, not before ``min_epochs``; keep the best epoch of the smoothed curve (the
    first ``smooth`` - 1 epochs, without a full mean, are not candidates)."""
    def choose(val: np.ndarray) -> int:
        curve = np.array([val[max(0, k - smooth + 1):k + 1].mean() for k in range(val.size)])
        best, since = smooth - 1, 0
        for k in range(smooth, val.size):
            if curve[k] < curve[best]:
                best, since = k, 0
            else:
                since += 1
                if since >= patience and k + 1 >= min_epochs:
                    break
        return best
    return choose


def fixed_rule(epochs: int):
    """Keep epoch ``epochs`` whatever the validation says."""
    return lambda val: min(epochs, val.size) - 1


RULES = {
    "patience 20 (the recipe)": patience_rule(20),
    "patience 10": patience_rule(10),
    "patience 20, 5-epoch mean": patience_rule(20, smooth=5),
    "patience 20, 10-epoch mean": patience_rule(20, smooth=10),
    **{f"fixed {e} epochs": fixed_rule(e) for e in (5, 10, 15, 20, 30, 40)},
}

curves: dict = defaultdict(list)
for line in open(sys.argv[1]):
    record = json.loads(line)
    curves[(record["val_start"], record["seed"])].append(record)
keys = sorted(curves)
print("rule | " + " | ".join(f"fold {f} seed {s}" for f, s in keys) + " | mean | spread (max - min)")
for name, rule in RULES.items():
    gaps = []
    for key in keys:
        entries = sorted(curves[key], key=lambda r: r["epoch"])
        chosen = rule(np.array([r["inner_val_rmse"] for r in entries]))
        gaps.append((entries[chosen]["floor_gap"], entries[chosen]["epoch"]))
    values = np.array([g for g, _ in gaps])
    print(f"{name} | " + " | ".join(f"{g:.3f} (ep {e})" for g, e in gaps)
          + f" | {values.mean():.3f} | {values.max() - values.min():.3f}")
