"""One training of an experiment, as a cached, picklable task a worker process can run
(:class:`Task`; :func:`execute` runs one).

A task spec is plain JSON: the variant (``direct``, ``t0``, ``t4``, ``t8``), trained on the
fit runs of the split of its runs and validated on the held-out ones, exactly as
``costmodel.transfer`` does (``mode`` ``"split"``; ``"fold"`` with ``fold`` k: fold k of the
automatic choice's cross-fitting, ``costmodel.learn.transfer.folds``), the model it trains (robot, cost,
channels, window), its runs and test runs (paths relative to the cache), epochs, seed, recipe, and the key of its teacher's task. The key of a task is a digest of the
spec and of the source of the training code, so a result is reused only by the same training
with the same code (Table 2 reuses Table 1's 300-epoch models, a rerun after a crash resumes).
Results live in ``CACHE/models/<key>/``: the model artifact and ``result.json``. A
generalization training (spec ``kind`` ``"generalization"``, ``costmodel.experiments.generalization``)
trains with ``costmodel.train`` and stores its per-pose predictions of the held-out runs beside it
(``predictions.npz``).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from costmodel.core.budget import check_input_values, check_poses
from costmodel.core.errors import FormatError, NoTrainingSamples, TerrexError
from costmodel.experiments.pools import load_runs
from costmodel.io.atomic import write_atomically
from costmodel.io.npyfile import read_npz
from costmodel.learn.provenance import training_digest

RESULT_FILE = "result.json"
PREDICTIONS_FILE = "predictions.npz"
# a result's key when the task trained nothing, with the reason: its fit runs give the student's
# window no usable sample, or its teacher trained nothing (:func:`skip`)
SKIPPED = "skipped"


@dataclass(frozen=True)
class Task:
    """One training: its spec, key, the task keys it needs first, and a rough cost for ordering."""

    key: str
    spec: dict
    deps: tuple[str, ...]
    weight: float


def task_key(spec: dict) -> str:
    """16 hex digits naming the task's result."""
    text = json.dumps({**spec, "code": training_digest()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def model_dir(cache: Path, key: str) -> Path:
    return Path(cache) / "models" / key


def cached_result(cache: Path, key: str) -> dict | None:
    """The stored result of task ``key``, or None when it has not run."""
    path = model_dir(cache, key) / RESULT_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def make_spec(*, variant: str, mode: str, model: dict, runs: list[str], test: list[str], epochs: int, seed: int,
              recipe: dict, teacher: str | None) -> dict:
    return {"variant": variant, "mode": mode, "model": model, "runs": runs, "test": test, "epochs": epochs,
            "seed": seed, "recipe": recipe, "teacher": teacher}


def execute(spec: dict, key: str, cache: str) -> dict:
    """Run the task (in this process, one torch thread), store and return its result:
    ``{"seconds": training wall time, "test": evaluate(...) on the test runs or None}``; a
    transfer task whose fit runs hold no usable sample, or whose teacher trained nothing, is
    stored as skipped (:func:`skip`) instead of stopping the protocol."""
    import torch

    from costmodel.learn.evaluation import evaluate
    from costmodel.learn.transfer import fold_splits, make_student, student_split, train_variant
    from costmodel.model.loading import load_model

    cache = Path(cache)
    done = cached_result(cache, key)
    if done is not None:
        return done
    torch.set_num_threads(1)
    if spec.get("kind") == "generalization":
        return execute_training(spec, key, cache)
    if spec["teacher"] and SKIPPED in (found := cached_result(cache, spec["teacher"]) or {}):
        return skip(cache, key, spec, f"its teacher trained nothing ({found[SKIPPED]})")
    runs = load_runs([cache / path for path in spec["runs"]])
    teacher = load_model(model_dir(cache, spec["teacher"])) if spec["teacher"] else None
    model = spec["model"]
    student = make_student(teacher, runs, robot=model["robot"], cost=model["cost"], channels=model["channels"],
                           epochs=spec["epochs"], seed=spec["seed"], options={**spec["recipe"], "window": model["window"]})
    if spec["mode"] == "fold":
        splits = fold_splits(runs, student.opts["val_fraction"], spec["seed"], spec["fold"] + 1)
        if len(splits) <= spec["fold"]:
            raise TerrexError(f"the task's {len(runs)} runs make {len(splits)} folds, not fold {spec['fold']}")
        fit_runs, val_runs, _ = splits[spec["fold"]]
    else:
        fit_runs, val_runs, _ = student_split(runs, student.opts["val_fraction"], spec["seed"])
    started = time.perf_counter()
    try:
        trained = train_variant(teacher, student, spec["variant"], fit_runs, val_runs, None,
                                f"{model['robot']}-{model['cost']}-{spec['variant']}")
    except NoTrainingSamples as exc:   # the training's own check, not a second extraction before it
        return skip(cache, key, spec, str(exc))
    seconds = time.perf_counter() - started
    result = {"seconds": round(seconds, 3), "samples": trained.card["training"]["samples"],
              "test": evaluate(trained, load_runs([cache / path for path in spec["test"]])) if spec["test"] else None}
    folder = model_dir(cache, key)
    trained.save(folder)
    write_result(folder, spec, result)
    return result


def skip(cache: Path, key: str, spec: dict, reason: str) -> dict:
    """Store and return the result of a task that trains nothing: ``{SKIPPED: reason}`` (no
    model; the protocol counts the case or the fold it belongs to as skipped)."""
    result = {"seconds": 0.0, "samples": {"train": 0, "val": 0}, "test": None, SKIPPED: reason}
    write_result(model_dir(cache, key), spec, result)
    return result


def execute_training(spec: dict, key: str, cache: Path) -> dict:
    """A generalization training: ``costmodel.train`` with the spec's options, the model saved
    and its per-pose predictions of the ``predict`` runs stored (``predictions.npz``, one array
    per run file stem). Returns ``{"seconds", "val", "fallback", "best_epoch", "epochs_run"}``."""
    from costmodel.learn.training import train, train_cost_model
    from costmodel.model.predictions import pose_predictions

    runs = load_runs([cache / path for path in spec["runs"]])
    started = time.perf_counter()
    # the protocols reproduce the thesis network, whatever the robot's default architecture,
    # unless a candidate names its architecture (the heading-aware traversability classifier)
    trainer = train if "architecture_id" in spec["options"] else partial(train_cost_model,
                                                                          what="the protocols' models")
    model = trainer(runs, robot=spec["robot"], cost=spec["cost"], channels=spec["channels"], epochs=spec["epochs"],
                    seed=spec["seed"], name=f"{spec['robot']}-{spec['cost']}", **spec["options"])
    seconds = time.perf_counter() - started
    folder = model_dir(cache, key)
    model.save(folder)
    predictions = {Path(path).stem: pose_predictions(model, run)
                   for path, run in zip(spec["predict"], load_runs([cache / p for p in spec["predict"]]))}
    np.savez_compressed(folder / PREDICTIONS_FILE, **predictions)
    training = model.card["training"]
    result = {"seconds": round(seconds, 3), "val": model.card["metrics"]["val"],
              "fallback": training["fallback"]["used"], "level": training["fallback"]["level"],
              "best_epoch": training["best_epoch"], "epochs_run": training["epochs_run"]}
    write_result(folder, spec, result)
    return result


def load_predictions(cache: Path, key: str) -> dict[str, np.ndarray]:
    """The per-pose predictions a generalization training stored, by run file stem: one
    ``[poses]`` array per run, each within the poses budget and all together within the input
    budget, checked before anything is read (a cache folder is a user's path)."""
    path = model_dir(cache, key) / PREDICTIONS_FILE
    total = 0

    def check(name: str, shape: tuple[int, ...]) -> None:
        nonlocal total
        if len(shape) != 1:
            raise FormatError(f"the predictions of {name!r} have shape {shape}, not one value per pose")
        check_poses(shape[0], f"{path} ({name})")
        total += shape[0]
        check_input_values(total, str(path))

    try:
        return read_npz(path, check)
    except FormatError as exc:
        raise FormatError(f"{path}: {exc}") from None


def write_result(folder: Path, spec: dict, result: dict) -> None:
    """``spec.json`` and ``result.json`` in ``folder`` (see :func:`write_model_files`)."""
    write_model_files(folder, {"spec.json": (json.dumps(spec, indent=1) + "\n").encode(),
                               RESULT_FILE: json.dumps(result).encode()})


def write_model_files(folder: Path, files: dict[str, bytes]) -> None:
    """Write ``files`` (name → content) into a task's model folder, each atomically and
    ``result.json`` last: it marks the task done, so a task is in the cache whole or not at all."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in sorted(files, key=lambda name: name == RESULT_FILE):
        write_atomically(folder / name, lambda tmp, data=files[name]: tmp.write_bytes(data))
