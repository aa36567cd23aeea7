"""Round 13 (issue 28): the Pioneer's heading-aware classifier members retrained on a soft label
made from the advance the paper's label thresholds (richer supervision), for pioneer_tries13.py:

    python docs/results/traversable/pioneer_soft.py RESULTS_DIR CACHE DATA_DIR SOFT_DIR SCALE_M [WORKERS]

For every member of every outer fold of a ``measure.py`` run (RESULTS_DIR/results.json, its
members in CACHE, found by their spec under this code's training digest), the same training
(``costmodel.train`` with the spec's robot, cost, channels, epochs, seed and options) on the same
runs, each run's ``traversable`` label replaced by ``traversable_advance.soft_labels`` of its
poses' advance (``pioneer.pose_advance``, DATA_DIR the chavez2018 folder) with the scale SCALE_M
(m), NaN where the label is. The training's validation terrains are the member's (a random split
by the seed: the label does not move it; checked). Evaluation stays on the 0/1 label
(pioneer_tries13.py reads the members' validation and held-out poses from the CACHE runs).
Writes SOFT_DIR/runs/<stem>.h5 and SOFT_DIR/models/<member key>/ (the model, its spec with
``soft_scale_m``); WORKERS trainings at a time (default 2), one torch thread each."""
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
    """One member's training on the soft runs ``paths``, saved in ``folder``."""
    import torch

    from costmodel.learn.splits import split_runs
    from costmodel.learn.training import train
    from costmodel.io.h5files import read_run as read

    spec, paths, folder = job
    torch.set_num_threads(1)
    runs = [read(path) for path in paths]
    val = split_runs(runs, 0.2, spec["seed"])[1]
    model = train(runs, robot=spec["robot"], cost=spec["cost"], channels=spec["channels"], epochs=spec["epochs"],
                  seed=spec["seed"], name=f"{spec['robot']}-{spec['cost']}-soft", **spec["options"])
    model.save(folder)
    (Path(folder) / "spec.json").write_text(json.dumps({**spec, "soft_runs": paths, "val_stems": sorted(
        Path(run.source).stem for run in val)}, indent=1))
    return folder


if __name__ == "__main__":
    results = json.loads((Path(sys.argv[1]) / "results.json").read_text())
    cache, data, soft_dir, scale_m = Path(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4]), float(sys.argv[5])
    workers = int(sys.argv[6]) if len(sys.argv) > 6 else 2
    (soft_dir / "runs").mkdir(parents=True, exist_ok=True)
    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    jobs = []
    for fold in results["folds"]:
        if fold["cost"] != TRAVERSABLE:
            continue
        for _, folder in sorted(member_dirs(cache, fold["test_runs"], options[fold["chosen"]]).items()):
            spec = {**json.loads((folder / "spec.json").read_text()), "soft_scale_m": scale_m}
            assert spec["options"].get("val_fraction", 0.2) == 0.2 and spec["options"].get("val_split", "random") == "random"
            out = soft_dir / "models" / folder.name
            if not (out / "spec.json").exists():
                jobs.append((spec, [str(soft_run(cache / p, data, scale_m, soft_dir / "runs")) for p in spec["runs"]],
                             str(out)))
    print(f"{len(jobs)} trainings", flush=True)
    with get_context("forkserver").Pool(workers) as pool:
        for done in pool.imap_unordered(train_member, jobs):
            print(done, flush=True)
