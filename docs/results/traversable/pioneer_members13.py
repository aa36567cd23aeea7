"""Round 13 (issue 28): a second model beside each of the Pioneer's classifier members, for
pioneer_tries13.py — the member retrained on a soft label (richer supervision), or a cost model
of the same runs (another learned score as a stack input):

    python docs/results/traversable/pioneer_members13.py RESULTS_DIR CACHE DATA_DIR OUT_DIR soft SCALE_M [WORKERS]
    python docs/results/traversable/pioneer_members13.py RESULTS_DIR CACHE DATA_DIR OUT_DIR cost COST [WORKERS]

For every member of every outer fold of a ``measure.py`` run (RESULTS_DIR/results.json, its
members in CACHE, found by their spec under this code's training digest), on the member's runs
with its seed, so that the training's validation terrains are the member's (a random split by the
seed: neither the label nor the cost moves it; recorded as ``val_stems`` and checked by
pioneer_tries13.py):

* ``soft``: the member's training (``costmodel.train`` with its spec's robot, cost, channels,
  epochs and options), each run's ``traversable`` label replaced by
  ``traversable_advance.soft_labels`` of its poses' advance (``pioneer.pose_advance``, DATA_DIR
  the chavez2018 folder) at the scale SCALE_M (m), NaN where the label is;
* ``cost``: the protocols' cost model of COST (``train_cost_model``, the thesis network, the
  recipe's defaults, the member's epochs and patience), trained on the same runs — terrain of
  the member's validation poses it did not fit.

Evaluation stays on the 0/1 label (pioneer_tries13.py reads the poses from the CACHE runs).
Writes OUT_DIR/runs/<stem>.h5 (soft) and OUT_DIR/models/<member key>/ (the model, its spec);
WORKERS trainings at a time (default 2), one torch thread each."""
import json
import sys
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from member_calibration import member_dirs

from costmodel.core.traversability import TRAVERSABLE
from costmodel.datasets.pioneer import pose_advance
from costmodel.datasets.pioneer_labels import LABEL_ADVANCE_M
from costmodel.io.h5files import read_run, write_run
from costmodel.learn.traversable_advance import soft_labels


def soft_run(path: Path, data: Path, scale_m: float, out: Path) -> Path:
    """The run file ``path`` with its label softened, written under ``out`` (once)."""
    target = out / path.name
    if not target.exists():
        run = read_run(path)
        label, advance = run.cost(TRAVERSABLE), pose_advance(run, data)
        # the stored label is the advance at 0.10 m, pose for pose (the import's rule)
        assert np.array_equal(np.isfinite(label), np.isfinite(advance))
        assert np.array_equal(label[np.isfinite(label)], (advance[np.isfinite(advance)] <= LABEL_ADVANCE_M).astype(float))
        soft = np.where(np.isfinite(label), soft_labels(advance, LABEL_ADVANCE_M, scale_m), np.nan)
        write_run(target, replace(run, costs={**run.costs, TRAVERSABLE: soft}))
    return target


def train_member(job: tuple[dict, list[str], str]) -> str:
    """One training (module docstring) on the runs ``paths``, saved in ``folder``."""
    import torch

    from costmodel.io.h5files import read_run as read
    from costmodel.learn.splits import split_runs
    from costmodel.learn.training import train, train_cost_model

    spec, paths, folder = job
    torch.set_num_threads(1)
    runs = [read(path) for path in paths]
    val = split_runs(runs, 0.2, spec["seed"])[1]
    if "soft_scale_m" in spec:
        model = train(runs, robot=spec["robot"], cost=spec["cost"], channels=spec["channels"], epochs=spec["epochs"],
                      seed=spec["seed"], name=f"{spec['robot']}-{spec['cost']}-soft", **spec["options"])
    else:
        model = train_cost_model(runs, robot=spec["robot"], cost=spec["second_cost"], channels=spec["channels"],
                                 epochs=spec["epochs"], seed=spec["seed"], name=f"{spec['robot']}-{spec['second_cost']}",
                                 patience=spec["options"]["patience"], what="the protocols' models")
    model.save(folder)
    (Path(folder) / "spec.json").write_text(json.dumps({**spec, "trained_on": paths, "val_stems": sorted(
        Path(run.source).stem for run in val)}, indent=1))
    return folder


if __name__ == "__main__":
    results = json.loads((Path(sys.argv[1]) / "results.json").read_text())
    cache, data, out_dir, kind, arg = Path(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4]), sys.argv[5], sys.argv[6]
    workers = int(sys.argv[7]) if len(sys.argv) > 7 else 2
    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    extra = {"soft_scale_m": float(arg)} if kind == "soft" else {"second_cost": arg}
    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    jobs = []
    for fold in results["folds"]:
        if fold["cost"] != TRAVERSABLE:
            continue
        for _, folder in sorted(member_dirs(cache, fold["test_runs"], options[fold["chosen"]]).items()):
            spec = {**json.loads((folder / "spec.json").read_text()), **extra}
            assert spec["options"].get("val_fraction", 0.2) == 0.2 and spec["options"].get("val_split", "random") == "random"
            out = out_dir / "models" / folder.name
            if not (out / "spec.json").exists():
                paths = ([str(soft_run(cache / p, data, float(arg), out_dir / "runs")) for p in spec["runs"]]
                         if kind == "soft" else [str(cache / p) for p in spec["runs"]])
                jobs.append((spec, paths, str(out)))
    print(f"{len(jobs)} trainings", flush=True)
    with get_context("forkserver").Pool(workers) as pool:
        for done in pool.imap_unordered(train_member, jobs):
            print(done, flush=True)
