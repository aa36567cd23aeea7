"""What a training writes into its model's card: the loop's settings, the metrics, the datasets
(each run's sha256), and the last epoch's progress."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from costmodel.core.run import TRAJECTORY_FIELDS, Run
from costmodel.learn.metrics import scores
from costmodel.model.network import TrunkNet
from costmodel.model.samples import SampleSet


def card_training(*, epochs: int, seed: int, opts: dict, train_samples: SampleSet,
                  val_samples: SampleSet | None, seconds: float, **details) -> dict:
    """The card's ``training`` block: the loop's settings (``opts``: lr, batch_size,
    average_cells as :class:`Recipe` names them), ``details`` (what else this kind of
    training records), the samples used and dropped, and the wall time in seconds."""
    return {"epochs": epochs, "lr": opts["lr"], "batch_size": opts["batch_size"], "seed": seed,
            "average_cells": opts["average_cells"], **details,
            "samples": {"train": len(train_samples), "val": len(val_samples) if val_samples else 0},
            "dropped": {"train": train_samples.dropped, "val": val_samples.dropped if val_samples else None},
            "seconds": round(seconds, 3)}


def card_metrics(network: TrunkNet, train_samples: SampleSet, val_samples: SampleSet | None,
                 classifier: bool = False) -> dict:
    """The card's ``metrics``: RMSE/MAPE (a ``classifier``'s: AUC, Brier, ECE) on the training
    and (when any) validation samples."""
    return {"train": scores(network, train_samples, classifier),
            "val": scores(network, val_samples, classifier) if val_samples is not None and len(val_samples) else None}


def card_datasets(runs: Sequence[Run], val_runs: Sequence[Run]) -> list[dict]:
    """The card's ``datasets``: each training and validation run, described by :func:`describe_run`."""
    return [{"role": "train", **describe_run(run)} for run in runs] + [{"role": "val", **describe_run(run)}
                                                                     for run in val_runs]


def describe_run(run: Run) -> dict:
    """A run as the card's ``datasets`` list it: robot, area, source, poses and sha256."""
    return {"robot": run.robot, "area": run.area, "source": run.source, "poses": len(run.trajectory),
            "sha256": run_digest(run)}


def run_digest(run: Run) -> str:
    """sha256 of a run's content: robot, area, source, map grid and layers (by name),
    trajectory fields and costs (by method), arrays as little-endian bytes."""
    digest = hashlib.sha256()
    for text in (run.robot, run.area, run.source, run.map.frame):
        digest.update(text.encode() + b"\0")
    digest.update(np.array([run.map.resolution, run.map.origin_x, run.map.origin_y, run.c_max], "<f8").tobytes())
    arrays = [run.map.layers[name] for name in sorted(run.map.layers)]
    trajectory = run.trajectory
    arrays += [getattr(trajectory, name) for name in TRAJECTORY_FIELDS]
    if trajectory.feet is not None:
        arrays.append(trajectory.feet)
    arrays += [run.costs[name] for name in sorted(run.costs)]
    for name in sorted(run.map.layers) + sorted(run.costs):
        digest.update(name.encode() + b"\0")
    for array in arrays:
        digest.update(str(array.shape).encode())
        digest.update(np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<")).tobytes())
    return digest.hexdigest()


def final_entry(model) -> dict:
    """The last epoch's progress dict of a trained model (from its card's learning curve)."""
    curve = model.card["learning_curve"]
    return {"epoch": curve["epoch"][-1], "epochs": model.card["training"]["epochs"],
            **{key: curve[key][-1] for key in ("loss", "val_loss", "val_rmse")}}
