"""Round 13 (issue 28): does richer supervision — the advance the Pioneer's label thresholds at
0.10 m — or a steadier rule rank the held-out heightmaps better than the product's stack, each
chosen on training terrain only?

    python docs/results/traversable/pioneer_tries13.py RESULTS_DIR CACHE DATA_DIR OUT.json [FOLDS [SOFT_DIR|- [COST_DIR]]]
    python docs/results/traversable/pioneer_tries.py --merge OUT.json PART.json ...

RESULTS_DIR, CACHE: a ``measure.py`` run and its members (run on the code that trained them);
DATA_DIR: the chavez2018 folder (each pose's advance, ``pioneer.pose_advance``); FOLDS (e.g.
``0,1``; ``all``): the outer folds to run; SOFT_DIR: pioneer_members13.py's ``soft`` members (the
same folds, seeds and runs, trained on the soft label); COST_DIR: its ``cost`` models (one per
member, its runs and seed). Per outer fold, as pioneer_tries.py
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
* ``mean3``: the mean P of the product's three (no choice: the rule of least variance);
* with COST_DIR, ``stack_roughness+cost``, ``stack+cost``: the product's stacks with the member's
  cost model's prediction at the pose as one more input (validation poses: terrain it did not fit).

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
COST = ADVANCE + 1        # ... and of the cost model's prediction (with COST_DIR)
MARGINS = {"m02": 0.02, "m05": 0.05}


class OnColumns:
    """A logistic stack of ``[z, features[:, columns]]`` (pose weights ``weights``) as a
    ``stacking.Predictor``; a NaN input (a pose the cost model's window cannot score) takes the
    column's mean over the fitted poses."""

    def __init__(self, z: np.ndarray, features: np.ndarray, y: np.ndarray, columns: list[int],
                 weights: np.ndarray | None = None) -> None:
        self.columns = columns
        self.fill = np.nanmean(features[:, columns], axis=0)
        self.learner = Logistic(self._inputs(z, features), y, weights)

    def _inputs(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        chosen = features[:, self.columns]
        return np.column_stack([z, np.where(np.isnan(chosen), self.fill, chosen)])

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.learner.predict(self._inputs(z, features))


class OnAdvance:
    """:class:`AdvanceStack` on ``[z, features[:, columns]]``, its target the advance column."""

    def __init__(self, z: np.ndarray, features: np.ndarray, y: np.ndarray, columns: list[int]) -> None:
        self.columns = columns
        self.stack = AdvanceStack(z, features[:, columns], features[:, ADVANCE], y)

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        return self.stack.predict(z, features[:, self.columns])


def columns_of(name: str) -> list[int]:
    base = name.removesuffix("+cost")
    return [FEATURES.index(feature) for feature in CANDIDATES[base] or ()] + ([COST] if base != name else [])


def fitter(name: str, z: np.ndarray, features: np.ndarray, y: np.ndarray):
    """Candidate ``name`` (module docstring) fitted on poses ``(z, features + advance, y)``."""
    if name in CANDIDATES:
        return fit(name, z, features[:, :ADVANCE], y)
    if name.startswith("advance"):
        return OnAdvance(z, features, y, columns_of("stack" + name.removeprefix("advance")))
    if name.endswith("+cost"):
        return OnColumns(z, features, y, columns_of(name))
    base, margin = name.rsplit("_", 1)
    return OnColumns(z, features, y, columns_of(base), margin_weights(features[:, ADVANCE], LABEL_ADVANCE_M, MARGINS[margin]))


FITTED = [*PRODUCT, "advance_roughness", "advance",
          *(f"{base}_{m}" for m in MARGINS for base in ("stack_roughness", "stack"))]
WITH_COST = ["stack_roughness+cost", "stack+cost"]
TRIES = {"product": PRODUCT, "product+advance": (*PRODUCT, "advance_roughness", "advance"),
         "product+margin": (*PRODUCT, *FITTED[5:]), "product+all": tuple(FITTED)}
COST_TRIES = {"product+cost": (*PRODUCT, *WITH_COST), "product+all+cost": (*FITTED, *WITH_COST)}


def poses_with(model, runs, footprint, extra: list[np.ndarray]) -> StackPoses:
    """``stack_poses`` of ``runs`` with the per-pose columns ``extra`` (each ``[all poses of the
    runs, in order]``) beside the features, at the same poses: the runs' label is swapped for
    each pose's index among them (finite where the label is), read back and used to gather."""
    swapped, labels, start = [], [], 0
    for run in runs:
        label = run.cost(TRAVERSABLE)
        index = np.arange(start, start + label.size, dtype=np.float64)
        swapped.append(replace(run, costs={**run.costs, TRAVERSABLE: np.where(np.isfinite(label), index, np.nan)}))
        labels.append(label)
        start += label.size
    part = stack_poses(model, swapped, footprint)
    at = part.y.astype(np.int64)
    return replace(part, y=np.concatenate(labels)[at], features=np.column_stack([part.features, *(e[at] for e in extra)]))


def advance_of(runs, data: Path) -> np.ndarray:
    """The advance (m) at every pose of ``runs`` (in order), checked against their stored label."""
    found = []
    for run in runs:
        label, advance = run.cost(TRAVERSABLE), pose_advance(run, data)
        assert np.array_equal(np.isfinite(label), np.isfinite(advance))
        assert np.array_equal(label[np.isfinite(label)], (advance[np.isfinite(advance)] <= LABEL_ADVANCE_M))
        found.append(advance)
    return np.concatenate(found)


def candidates_p(models, val_runs, test_runs, footprint, data: Path, costs=None) -> tuple[dict, dict, np.ndarray, dict]:
    """One fold's members (``models``; ``costs``: each member's cost model or None): every
    candidate's mean held-out P, the left-out Brier of every candidate on the validation poses,
    the held-out labels and the record (the Platt map's scope, the validation poses)."""
    from costmodel.model.predictions import pose_predictions

    def predicted(cost_model, runs) -> list[np.ndarray]:
        return [] if cost_model is None else [np.concatenate([pose_predictions(cost_model, run) for run in runs])]

    costs = costs or [None] * len(models)
    oof = [out_of_fold(model, runs) for model, runs in zip(models, val_runs)]
    pooled_models = calibrate_pooled(models, oof)
    platt_scope = cross_validated(oof)["better"]
    parts = [poses_with(model, runs, footprint, [advance_of(runs, data), *predicted(cost, runs)])
             for model, runs, cost in zip(pooled_models, val_runs, costs)]
    unknown = np.full(sum(run.trajectory.t.size for run in test_runs), np.nan)   # no advance at held-out poses
    tests = [poses_with(model, test_runs, footprint, [unknown, *predicted(cost, test_runs)])
             for model, cost in zip(pooled_models, costs)]
    y = tests[0].y
    assert all(np.array_equal(test.y, y) for test in tests)
    own = tests if platt_scope == "pooled" else [stack_poses(m, test_runs, footprint) for m in models]
    p = {PLATT: mean_p(own)}
    names = FITTED + (WITH_COST if costs[0] is not None else [])
    z, features, labels = (np.concatenate([getattr(part, key) for part in parts]) for key in ("z", "features", "y"))
    for name in names[1:]:
        fitted = fitter(name, z, features, labels)
        p[name] = np.mean([fitted.predict(test.z, test.features) for test in tests], axis=0)
    p["mean3"] = np.mean([p[name] for name in PRODUCT], axis=0)
    record = {"platt_scope": platt_scope, "val_poses": int(labels.size),
              "cost_nan_val_poses": int(np.isnan(features[:, COST]).sum()) if costs[0] is not None else None}
    return p, left_out_brier(parts, names, fitter), y, record


def choose(brier: dict, names) -> str:
    return min(names, key=lambda n: (np.inf if brier[n] is None else brier[n], n != PLATT and n != f"soft:{PLATT}"))


def checked_models(folders: list[Path], val_runs) -> list:
    """The models in ``folders`` (pioneer_members13.py's), each validated on the terrains of its member."""
    from costmodel import load_model

    for folder, runs_ in zip(folders, val_runs):
        assert json.loads((folder / "spec.json").read_text())["val_stems"] == sorted(Path(r.source).stem for r in runs_)
    return [load_model(folder) for folder in folders]


def run(results: dict, cache: Path, data: Path, only: set[int] | None, soft: Path | None, cost_dir: Path | None):
    footprint = get_robot("pioneer3at").footprint
    held: dict[str, list] = {"y": []}
    folds = []
    for fold, dirs, runs, models, test_runs in fold_members(results, cache):
        if only is not None and fold["fold"] not in only:
            continue
        val_runs = [member_val_runs(cache, dirs[seed].name, runs) for seed in sorted(dirs)]
        costs = None if cost_dir is None else checked_models(
            [cost_dir / "models" / dirs[seed].name for seed in sorted(dirs)], val_runs)
        p, brier, y, record = candidates_p(models, val_runs, test_runs, footprint, data, costs)
        tries = {**TRIES, **(COST_TRIES if costs else {})}
        chosen = {t: choose(brier, names) for t, names in tries.items()}
        if soft is not None:
            soft_models = checked_models([soft / "models" / dirs[seed].name for seed in sorted(dirs)], val_runs)
            soft_p, soft_brier, soft_y, soft_record = candidates_p(soft_models, val_runs, test_runs, footprint, data)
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
    soft_dir = Path(sys.argv[6]) if len(sys.argv) > 6 and sys.argv[6] != "-" else None
    cost_dir = Path(sys.argv[7]) if len(sys.argv) > 7 else None
    write(sys.argv[4], *run(json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2]),
                            Path(sys.argv[3]), only, soft_dir, cost_dir))
