"""Round 11 (issue 28): does a richer map of the classifier's score and the heading-aware features
rank the Pioneer's held-out heightmaps better than the product's stack, each chosen on training
terrain only?

    python docs/results/traversable/pioneer_tries.py RESULTS_DIR CACHE OUT.json [FOLDS]
    python docs/results/traversable/pioneer_tries.py --merge OUT.json PART.json ...

FOLDS (e.g. ``0,1``): only those outer folds, their held-out P kept beside OUT.json in OUT.npz;
``--merge`` pools such parts (the folds run as separate processes on a busy machine).

RESULTS_DIR: a ``measure.py`` run (its results.json) whose members are in CACHE (run on the code
that trained them). Per outer fold, as ``terrex train --cost traversable`` and the protocol do
(``costmodel.learn.stacking``, ``generalization_classify.calibration_variants``' steps): the pooled
members' score ``z`` and the nine heading-aware features at every labelled pose of each member's
own validation heightmaps (its out-of-fold poses), and at the fold's held-out poses. Candidates,
each fitted on the pooled validation poses and applied to every member, the members' P averaged:

* the product's three (``platt`` — the members' own or the pooled Platt map, as the protocol's
  check chooses —, ``stack_roughness``, ``stack`` on 7 features);
* ``stack9``: logistic regression on ``z`` and all nine features (the diagonals too);
* ``gam``: logistic regression on ``z``, the nine features and hinges ``max(0, x − q)`` of each at
  its training quartiles (a piecewise-linear additive model);
* ``gbt``: gradient-boosted trees on ``z`` and the nine features (``boosted_trees.py``, its sizes
  fixed in advance).

**Tries**: candidate sets, each chosen per fold by the product's rule — every validation heightmap
left out in turn, lowest Brier score (``stacking.left_out_brier``; ties to ``platt``). Held-out
AUC / Brier / ECE of every candidate in every fold and of every try as chosen, pooled over the
folds; the held-out poses choose nothing. One JSON file (and the held-out P in OUT.npz); nothing
is trained."""
import json
import sys
from pathlib import Path

import numpy as np
from boosted_trees import BoostedTrees
from member_calibration import fold_members

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError
from costmodel.core.robots import get_robot
from costmodel.experiments.generalization_classify import member_val_runs
from costmodel.io.npyfile import read_npz
from costmodel.learn.logistic import Logistic
from costmodel.learn.metrics import classification_scores
from costmodel.learn.pooled_calibration import calibrate_pooled, cross_validated, out_of_fold
from costmodel.learn.stacking import PLATT, fit, left_out_brier, stack_poses

PRODUCT = (PLATT, "stack_roughness", "stack")


class OnColumns:
    """A learner of ``[z, features]`` as a ``stacking.Predictor``."""

    def __init__(self, learner) -> None:
        self.learner = learner

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.learner.predict(np.column_stack([z, features]))


class Additive:
    """Logistic regression on each input and its hinges at the training quartiles."""

    def __init__(self, z: np.ndarray, features: np.ndarray, y: np.ndarray) -> None:
        x = np.column_stack([z, features])
        self.knots = [np.quantile(column, [0.25, 0.5, 0.75]) for column in x.T]
        self.logistic = Logistic(self._basis(x), y)

    def _basis(self, x: np.ndarray) -> np.ndarray:
        return np.column_stack([x, *(np.maximum(0.0, x[:, [k]] - knots[None]) for k, knots in enumerate(self.knots))])

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.logistic.predict(self._basis(np.column_stack([z, features])))


NEW = {"stack9": lambda z, f, y: OnColumns(Logistic(np.column_stack([z, f]), y)),
       "gam": Additive,
       "gbt": lambda z, f, y: OnColumns(BoostedTrees(np.column_stack([z, f]), y))}
TRIES = {"product": PRODUCT, "product+stack9": PRODUCT + ("stack9",), "product+gam": PRODUCT + ("gam",),
         "product+gbt": PRODUCT + ("gbt",), "product+all": PRODUCT + tuple(NEW)}


def fitter(name: str, z: np.ndarray, features: np.ndarray, y: np.ndarray):
    return NEW[name](z, features, y) if name in NEW else fit(name, z, features, y)


def pooled(parts: list) -> tuple[np.ndarray, ...]:
    return tuple(np.concatenate([getattr(part, key) for part in parts]) for key in ("z", "features", "y"))


def mean_p(parts: list) -> np.ndarray:
    """The members' mean P of their poses (a network's P from its score: p = tanh(exp(z)))."""
    return np.mean([np.tanh(np.exp(part.z)) for part in parts], axis=0)


def summary(folds: list, held: dict[str, list]) -> dict:
    """The pooled held-out scores of every candidate and try (``held``: per fold P, and ``"y"``)."""
    y = np.concatenate(held["y"])
    return {"folds": folds, "pooled": {name: classification_scores(np.concatenate(v), y)
                                       for name, v in held.items() if name != "y"}}


def run(results: dict, cache: Path, only: set[int] | None) -> tuple[list, dict[str, list]]:
    footprint = get_robot("pioneer3at").footprint
    names = list(PRODUCT) + list(NEW)
    held: dict[str, list] = {**{name: [] for name in names}, **{f"chosen:{t}": [] for t in TRIES}, "y": []}
    folds = []
    for fold, dirs, runs, models, test_runs in fold_members(results, cache):
        if only is not None and fold["fold"] not in only:
            continue
        val_runs = [member_val_runs(cache, dirs[seed].name, runs) for seed in sorted(dirs)]
        # generalization_classify.calibration_variants' steps: the pooled map, its check against the members' own
        out_of_fold_parts = [out_of_fold(model, runs_) for model, runs_ in zip(models, val_runs)]
        pooled_models = calibrate_pooled(models, out_of_fold_parts)
        platt_scope = cross_validated(out_of_fold_parts)["better"]
        parts = [stack_poses(model, runs_, footprint) for model, runs_ in zip(pooled_models, val_runs)]
        tests = [stack_poses(model, test_runs, footprint) for model in pooled_models]
        y = tests[0].y
        assert all(np.array_equal(test.y, y) for test in tests)
        p = {PLATT: mean_p(tests if platt_scope == "pooled" else [stack_poses(m, test_runs, footprint) for m in models])}
        for name in names[1:]:
            fitted = fitter(name, *pooled(parts))
            p[name] = np.mean([fitted.predict(test.z, test.features) for test in tests], axis=0)
        brier = left_out_brier(parts, names, fitter)
        chosen = {t: min(c, key=lambda n: (np.inf if brier[n] is None else brier[n], n != PLATT))
                  for t, c in TRIES.items()}
        for name in names:
            held[name].append(p[name])
        for t, name in chosen.items():
            held[f"chosen:{t}"].append(p[name])
        held["y"].append(y)
        folds.append({"fold": fold["fold"], "test_terrains": fold["test_terrains"], "val_poses": int(pooled(parts)[2].size),
                      "left_out_brier": brier, "chosen": chosen, "platt_scope": platt_scope,
                      "protocol_chosen": fold["calibration"]["chosen"],
                      "held_out": {name: classification_scores(p[name], y) for name in names}})
        print(json.dumps(folds[-1]["chosen"]), flush=True)
    return folds, held


def held_poses_shape(name: str, shape: tuple[int, ...]) -> None:
    """A part's arrays are one value per held-out pose (``sizes``: one per fold), within the cell
    budget: checked before :func:`read_npz` allocates them."""
    if len(shape) != 1:
        raise FormatError(f"array {name!r} of shape {shape}: one value per pose expected")
    check_map_cells(1, shape[0], f"array {name!r}")


def write(out: str, folds: list, held: dict[str, list]) -> None:
    found = summary(folds, held)
    Path(out).write_text(json.dumps(found, indent=1))
    np.savez_compressed(Path(out).with_suffix(".npz"), **{name: np.concatenate(v) for name, v in held.items()},
                        sizes=np.array([len(v) for v in held["y"]]))
    print(json.dumps({name: {k: round(s[k], 3) for k in ("auc", "brier", "ece")} for name, s in found["pooled"].items()}))


if __name__ == "__main__":
    if sys.argv[1] == "--merge":
        folds, held = [], {}
        for part in sys.argv[3:]:
            folds += json.loads(Path(part).read_text())["folds"]
            arrays = read_npz(Path(part).with_suffix(".npz"), held_poses_shape)
            for name, values in arrays.items():
                if name != "sizes":
                    held.setdefault(name, []).append(values)
        write(sys.argv[2], sorted(folds, key=lambda f: f["fold"]), held)
    else:
        only = {int(k) for k in sys.argv[4].split(",")} if len(sys.argv) > 4 else None
        write(sys.argv[3], *run(json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2]), only))
