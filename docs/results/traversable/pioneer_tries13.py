"""Round 13 (issue 28): does richer supervision — the advance the Pioneer's label thresholds at
0.10 m — or a steadier rule rank the held-out heightmaps better than the product's stack, each
chosen on training terrain only?

    python docs/results/traversable/pioneer_tries13.py RESULTS_DIR CACHE DATA_DIR OUT.json [FOLDS [SOFT_DIR]]
    python docs/results/traversable/pioneer_tries.py --merge OUT.json PART.json ...

RESULTS_DIR, CACHE: a ``measure.py`` run and its members (run on the code that trained them);
DATA_DIR: the chavez2018 folder (each pose's advance, ``pioneer.pose_advance``); FOLDS (e.g.
``0,1``; ``all``): the outer folds to run; SOFT_DIR: pioneer_soft.py's retrained members (the
same folds, seeds and runs, trained on the soft label). Per outer fold, as pioneer_tries.py
(round 11) does: the members' score ``z`` and the nine heading-aware features at every labelled
pose of each member's own validation heightmaps (its out-of-fold poses, training terrain) and at
the fold's held-out poses; the advance beside them at the validation poses only (the held-out
poses' advance is NaN: no candidate may read it). Candidates, fixed before the run, each fitted on
the pooled validation poses and applied to every member, the members' P averaged:

* the product's three (``platt``, ``stack_roughness``, ``stack``), as round 11;
* ``advance_roughness``, ``advance``: ``traversable_advance.AdvanceStack`` on ``[z, roughness]`` /
  ``[z, the 7 features]`` (a regression of the clipped advance, its logistic link on the label);
* ``stack_roughness_m02``, ``stack_m02``, ``stack_roughness_m05``, ``stack_m05``: the product's
  stacks with the poses within 0.02 / 0.05 m of the threshold down-weighted in the fit
  (``traversable_advance.margin_weights``), scored on the full label;
* ``mean3``: the mean P of the product's three (no choice: the rule of least variance).

Tries: candidate sets chosen per fold by the product's rule (every validation heightmap left out
in turn, lowest Brier on the full label; ties to ``platt``); with SOFT_DIR, ``soft:…`` — the same
candidates on the soft-label members — and ``hard|soft``, the product's rule choosing among both
members' product candidates. The held-out poses choose nothing. Nothing is trained."""
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from member_calibration import fold_members
from pioneer_tries import PRODUCT, mean_p, write

from costmodel.core.robots import get_robot
from costmodel.core.traversability import TRAVERSABLE
from costmodel.datasets.pioneer import pose_advance
from costmodel.datasets.pioneer_labels import LABEL_ADVANCE_M
from costmodel.experiments.generalization_classify import member_val_runs
from costmodel.learn.logistic import Logistic
from costmodel.learn.metrics import classification_scores
from costmodel.learn.pooled_calibration import calibrate_pooled, cross_validated, out_of_fold
from costmodel.learn.stacking import CANDIDATES, PLATT, StackPoses, fit, left_out_brier, stack_poses
from costmodel.learn.traversable_advance import AdvanceStack, margin_weights
from costmodel.model.heading_features import FEATURES

ADVANCE = len(FEATURES)   # the column of the advance beside the features (validation poses only)
MARGINS = {"m02": 0.02, "m05": 0.05}


class OnColumns:
    """A fitted map of ``[z, features[:, columns]]`` as a ``stacking.Predictor``."""

    def __init__(self, learner, columns: list[int]) -> None:
        self.learner, self.columns = learner, columns

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.learner.predict(np.column_stack([z, features[:, self.columns]]))


class OnAdvance:
    """:class:`AdvanceStack` on ``[z, features[:, columns]]``, its target the advance column."""

    def __init__(self, z: np.ndarray, features: np.ndarray, y: np.ndarray, columns: list[int]) -> None:
        self.columns = columns
        self.stack = AdvanceStack(z, features[:, columns], features[:, ADVANCE], y)

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.stack.predict(z, features[:, self.columns])


def columns_of(name: str) -> list[int]:
    return [FEATURES.index(feature) for feature in CANDIDATES[name] or ()]


def fitter(name: str, z: np.ndarray, features: np.ndarray, y: np.ndarray):
    """Candidate ``name`` (module docstring) fitted on poses ``(z, features + advance, y)``."""
    if name in CANDIDATES:
        return fit(name, z, features[:, :ADVANCE], y)
    if name.startswith("advance"):
        return OnAdvance(z, features, y, columns_of("stack" + name.removeprefix("advance")))
    base, margin = name.rsplit("_", 1)
    weights = margin_weights(features[:, ADVANCE], LABEL_ADVANCE_M, MARGINS[margin])
    columns = columns_of(base)
    return OnColumns(Logistic(np.column_stack([z, features[:, columns]]), y, weights), columns)


FITTED = [*PRODUCT, "advance_roughness", "advance",
          *(f"{base}_{m}" for m in MARGINS for base in ("stack_roughness", "stack"))]
TRIES = {"product": PRODUCT, "product+advance": (*PRODUCT, "advance_roughness", "advance"),
         "product+margin": (*PRODUCT, *FITTED[5:]), "product+all": tuple(FITTED)}


def with_advance(parts: list[StackPoses], advance: list[np.ndarray] | None) -> list[StackPoses]:
    """The parts with the advance (or NaN) as one more feature column."""
    return [replace(part, features=np.column_stack([part.features, a if advance else np.full(part.y.size, np.nan)]))
            for part, a in zip(parts, advance or [None] * len(parts))]


def poses_with_advance(model, runs, footprint, data: Path) -> tuple[StackPoses, np.ndarray]:
    """``stack_poses`` of ``runs`` and the advance (m) at the same poses: the runs' label is
    swapped for the advance (finite exactly where the label is), read back and thresholded."""
    swapped = []
    for run in runs:
        label, advance = run.cost(TRAVERSABLE), pose_advance(run, data)
        assert np.array_equal(np.isfinite(label), np.isfinite(advance))
        assert np.array_equal(label[np.isfinite(label)], (advance[np.isfinite(advance)] <= LABEL_ADVANCE_M))
        swapped.append(replace(run, costs={**run.costs, TRAVERSABLE: advance}))
    part = stack_poses(model, swapped, footprint)
    return replace(part, y=(part.y <= LABEL_ADVANCE_M).astype(np.float64)), part.y


def candidates_p(models, val_runs, test_runs, footprint, data: Path) -> tuple[dict, dict, np.ndarray, dict]:
    """One fold's members (``models``): every candidate's mean held-out P, the left-out Brier of
    every candidate on the validation poses, the held-out labels and the Platt map's scope."""
    oof = [out_of_fold(model, runs) for model, runs in zip(models, val_runs)]
    pooled_models = calibrate_pooled(models, oof)
    platt_scope = cross_validated(oof)["better"]
    found = [poses_with_advance(model, runs, footprint, data) for model, runs in zip(pooled_models, val_runs)]
    parts = with_advance([part for part, _ in found], [advance for _, advance in found])
    tests = with_advance([stack_poses(model, test_runs, footprint) for model in pooled_models], None)
    y = tests[0].y
    assert all(np.array_equal(test.y, y) for test in tests)
    own = tests if platt_scope == "pooled" else [stack_poses(m, test_runs, footprint) for m in models]
    p = {PLATT: mean_p(own)}
    z, features, labels = (np.concatenate([getattr(part, key) for part in parts]) for key in ("z", "features", "y"))
    for name in FITTED[1:]:
        fitted = fitter(name, z, features, labels)
        p[name] = np.mean([fitted.predict(test.z, test.features) for test in tests], axis=0)
    p["mean3"] = np.mean([p[name] for name in PRODUCT], axis=0)
    return p, left_out_brier(parts, FITTED, fitter), y, {"platt_scope": platt_scope, "val_poses": int(labels.size)}


def choose(brier: dict, names) -> str:
    return min(names, key=lambda n: (np.inf if brier[n] is None else brier[n], n != PLATT and n != f"soft:{PLATT}"))


def run(results: dict, cache: Path, data: Path, only: set[int] | None, soft: Path | None):
    from costmodel import load_model

    footprint = get_robot("pioneer3at").footprint
    held: dict[str, list] = {"y": []}
    folds = []
    for fold, dirs, runs, models, test_runs in fold_members(results, cache):
        if only is not None and fold["fold"] not in only:
            continue
        val_runs = [member_val_runs(cache, dirs[seed].name, runs) for seed in sorted(dirs)]
        p, brier, y, record = candidates_p(models, val_runs, test_runs, footprint, data)
        chosen = {t: choose(brier, names) for t, names in TRIES.items()}
        if soft is not None:
            soft_dirs = [soft / "models" / dirs[seed].name for seed in sorted(dirs)]
            for folder, runs_ in zip(soft_dirs, val_runs):   # the soft training validated on the same terrains
                assert json.loads((folder / "spec.json").read_text())["val_stems"] == sorted(
                    Path(r.source).stem for r in runs_)
            soft_p, soft_brier, soft_y, soft_record = candidates_p([load_model(f) for f in soft_dirs], val_runs,
                                                                  test_runs, footprint, data)
            assert np.array_equal(soft_y, y)
            p.update({f"soft:{k}": v for k, v in soft_p.items()})
            brier.update({f"soft:{k}": v for k, v in soft_brier.items()})
            record["soft_platt_scope"] = soft_record["platt_scope"]
            chosen.update({f"soft:{t}": f"soft:{choose(soft_brier, names)}" for t, names in TRIES.items()})
            chosen["hard|soft"] = choose(brier, (*PRODUCT, *(f"soft:{n}" for n in PRODUCT)))
        for name, values in p.items():
            held.setdefault(name, []).append(values)
        for t, name in chosen.items():
            held.setdefault(f"chosen:{t}", []).append(p[name])
        held["y"].append(y)
        folds.append({"fold": fold["fold"], "test_terrains": fold["test_terrains"], **record, "left_out_brier": brier,
                      "chosen": chosen, "held_out": {name: classification_scores(v, y) for name, v in p.items()}})
        print(json.dumps(chosen), flush=True)
    return folds, held


if __name__ == "__main__":
    only = None if len(sys.argv) <= 5 or sys.argv[5] == "all" else {int(k) for k in sys.argv[5].split(",")}
    soft_dir = Path(sys.argv[6]) if len(sys.argv) > 6 else None
    write(sys.argv[4], *run(json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2]),
                            Path(sys.argv[3]), only, soft_dir))
