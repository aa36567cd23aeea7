"""Does a logistic stack of the classifier's score and the geometric features rank and calibrate
the Pioneer's held-out terrain better than the pooled Platt map? (issue 28, round 9; every
choice on each fold's training terrain only)

    python docs/results/traversable/pioneer_stack.py RESULTS_DIR CACHE [DIAGRAM.png]

For each outer fold of RESULTS_DIR (a ``measure.py`` run; its members found in CACHE as
member_calibration.py finds them, so run it on the code that trained them): each member's
uncalibrated score z (its own calibration undone from its per-pose P) and the pose's geometric
features (``costmodel.experiments.geometric.pose_features``: footprint slopes and roughness, the
steps and roughness ahead) at every labelled pose of its own validation runs — terrain it did not
train on: the cross-fitted inner predictions, pooled over the members — and at the fold's
held-out poses. Maps fitted on the pooled validation poses only, each applied to every member and
the members' P averaged:

* ``platt``: ``z → z / T + b`` (``pooled_calibration.pooled_fit``: the pooled row of round 7);
* ``stack_roughness``: logistic regression on ``[z, roughness]``;
* ``stack``: logistic regression on ``[z, the 7 features]`` (``costmodel.learn.logistic.Logistic``,
  standardised inputs, the same small ridge as the protocol's logistic baseline).

Then on the members' validation terrain only, the leave-one-validation-heightmap-out Brier score
of each (``pooled_calibration.cross_validated``'s protocol); the lowest is the one the fold would
choose (``chosen_by_loto``). Held-out AUC, Brier and ECE of each map pooled over the folds, and
the coefficients of each fold's stack; DIAGRAM.png, when given: the reliability diagram of each
map (10 bins of P: the observed share not traversable against the mean P). Prints one JSON line;
nothing is trained."""
import json
import sys
from pathlib import Path

import numpy as np

from costmodel.core.resample import runs_at_resolution
from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.generalization_classify import member_val_runs
from costmodel.learn.logistic import Logistic
from costmodel.experiments.geometric import FEATURES, pose_features
from costmodel.learn.classify import probability
from costmodel.learn.metrics import classification_scores
from costmodel.learn.pooled_calibration import OutOfFold, own_map, pooled_fit
from costmodel.learn.splits import terrain_of
from costmodel.model.predictions import pose_predictions
from member_calibration import fold_members

ROUGHNESS = FEATURES.index("roughness")


def member_poses(model, runs: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(z, features, y, terrain index)`` at every labelled pose of ``runs`` the member scores;
    z the uncalibrated score (the member's own map undone from its float32 P)."""
    temperature, shift = own_map(model.card)
    zs, fs, ys, ts = [], [], [], []
    for index, run in enumerate(runs_at_resolution(runs, model.resolution)):
        p = pose_predictions(model, run).astype(np.float64)
        y = run.cost(TRAVERSABLE)
        keep = np.isfinite(p) & np.isfinite(y)
        z = np.log(np.arctanh(np.clip(p[keep], 1e-7, 1 - 1e-7)))
        zs.append((z - shift) * temperature)
        fs.append(pose_features(run)[keep])
        ys.append(y[keep])
        ts.append(np.full(int(keep.sum()), index))
    return np.concatenate(zs), np.concatenate(fs), np.concatenate(ys), np.concatenate(ts)


def fit_platt(z: np.ndarray, f: np.ndarray, y: np.ndarray):
    temperature, shift = pooled_fit([OutOfFold(z, y, np.zeros(z.size))])
    return lambda z_new, f_new: probability(z_new / temperature + shift)


def fit_stack(columns):
    def fit(z: np.ndarray, f: np.ndarray, y: np.ndarray):
        model = Logistic(np.column_stack([z, f[:, columns]]), y)
        predict = lambda z_new, f_new: model.predict(np.column_stack([z_new, f_new[:, columns]]))  # noqa: E731
        predict.coef = model.coef  # type: ignore[attr-defined]
        return predict
    return fit


MAPS = {"platt": fit_platt, "stack_roughness": fit_stack([ROUGHNESS]), "stack": fit_stack(list(range(len(FEATURES))))}


def reliability_diagram(path: str, p: dict[str, np.ndarray], y: np.ndarray) -> None:
    """Observed share of label 1 against the mean P in 10 equal-width bins, per map."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from costmodel.learn.metrics import ECE_BINS, ece

    fig, ax = plt.subplots(figsize=(5, 4.4))
    for name, q in p.items():
        which = np.clip((q * ECE_BINS).astype(int), 0, ECE_BINS - 1)
        count = np.bincount(which, minlength=ECE_BINS)
        seen = count > 0
        rate = np.bincount(which, weights=y, minlength=ECE_BINS)[seen] / count[seen]
        mean_p = np.bincount(which, weights=q, minlength=ECE_BINS)[seen] / count[seen]
        ax.plot(mean_p, rate, marker="o", label=f"{name} (ECE {ece(q, y):.3f})")
    ax.plot([0, 1], [0, 1], color="grey", linestyle=":")
    ax.set_title(f"Pioneer, {y.size} held-out poses (6 outer folds)", fontsize=9)
    ax.set_xlabel("predicted P(not traversable)")
    ax.set_ylabel("observed share not traversable")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def loto(parts: list) -> dict:
    """Brier score of each map on the members' validation heightmaps, each left out in turn
    (``parts``: per member ``(z, f, y, terrain name)``)."""
    p: dict[str, list] = {name: [] for name in MAPS}
    ys = []
    for held in sorted({t for part in parts for t in part[3].tolist()}):
        z, f, y = (np.concatenate([part[k][part[3] != held] for part in parts]) for k in range(3))
        if np.unique(y).size < 2:
            continue
        fitted = {name: fit(z, f, y) for name, fit in MAPS.items()}
        for part in parts:
            at = part[3] == held
            for name, predict in fitted.items():
                p[name].append(predict(part[0][at], part[1][at]))
            ys.append(part[2][at])
    y = np.concatenate(ys)
    return {name: float(np.mean((np.concatenate(q) - y) ** 2)) for name, q in p.items()}


if __name__ == "__main__":
    results, cache = json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2])
    held: dict[str, list] = {**{name: [] for name in MAPS}, "chosen_by_loto": [], "y": []}
    folds = []
    for fold, dirs, runs, models, test_runs in fold_members(results, cache):
        parts = []
        for model, seed in zip(models, sorted(dirs)):
            val_runs = member_val_runs(cache, dirs[seed].name, runs)
            z, f, y, t = member_poses(model, val_runs)
            parts.append((z, f, y, np.array([terrain_of(run) for run in val_runs])[t]))
        tests = [member_poses(model, test_runs) for model in models]
        z, f, y = (np.concatenate([part[k] for part in parts]) for k in range(3))
        fitted = {name: fit(z, f, y) for name, fit in MAPS.items()}
        p = {name: np.mean([predict(test[0], test[1]) for test in tests], axis=0) for name, predict in fitted.items()}
        brier = loto(parts)
        chosen = min(MAPS, key=lambda name: (brier[name], name != "platt"))
        for name in MAPS:
            held[name].append(p[name])
        held["chosen_by_loto"].append(p[chosen])
        held["y"].append(tests[0][2])
        folds.append({"fold": fold["fold"], "val_poses": int(y.size), "loto_brier": brier, "chosen": chosen,
                      "stack_coef": dict(zip(["z", *FEATURES, "bias"], np.round(fitted["stack"].coef, 4).tolist())),
                      **{name: classification_scores(p[name], tests[0][2]) for name in MAPS}})
    y = np.concatenate(held.pop("y"))
    if len(sys.argv) > 3:
        reliability_diagram(sys.argv[3], {name: np.concatenate(v) for name, v in held.items()}, y)
    print(json.dumps({"folds": folds, **{name: classification_scores(np.concatenate(v), y) for name, v in held.items()}}))
