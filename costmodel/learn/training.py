"""Training (Adam on MAPE, thesis Eq. 11) and evaluation (RMSE, Eq. 4) of cost models.

* :func:`train` — runs → a :class:`~costmodel.model.cost_model.CostModel` with a complete card;
* :func:`fit` — the loop itself on an already built network (what transfer calls on a network
  initialised from a teacher, possibly with an adapter in front and layers frozen);
* :func:`evaluate` — RMSE and MAPE of a model on the poses of some runs;
* :func:`plot_learning_curve` — the learning curve kept in a card, as PNG.

Determinism: for a seed, the network's initialisation, the split of runs into training and
validation, the order of batches and dropout are fixed, so training on the CPU repeats
bit for bit (with the same torch build and thread count).
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from costmodel.model.artifact import make_card
from costmodel.learn.augment import augment, check_group
from costmodel.model.coverage import feature_range
from costmodel.model.dense import torch_threads
from costmodel.core.errors import TerrexError
from costmodel.model.features import feature_channels
from costmodel.model.cost_model import RESOLUTION_TOLERANCE, CostModel
from costmodel.model.network import Architecture, CostNet, check_window
from costmodel.core.resample import runs_at_resolution
from costmodel.core.robots import check_frame, get_robot
from costmodel.core.run import COST_METHODS, TRAJECTORY_FIELDS, Run
# the recipe, re-exported here: training is where callers look for it
from costmodel.learn.recipe import (AUTO, DEFAULT_RECIPE, FALLBACKS, LOSSES, THESIS_RECIPE,  # noqa: F401 - re-exported, see the comment above
                              TRAIN_OPTIONS, Progress, Recipe)
from costmodel.model.samples import SampleSet, extract_samples

SHRINK_STEP = 0.02        # the grid of shrinkage factors α: 0, 0.02, ..., 1


def mape(predicted: np.ndarray, measured: np.ndarray) -> float:
    """Mean absolute percentage error, ``100 · mean(|y_t − y_p| / y_t)`` (Eq. 11)."""
    return float(100.0 * np.mean(np.abs(measured - predicted) / measured))


def rmse(predicted: np.ndarray, measured: np.ndarray) -> float:
    """Root mean square error (Eq. 4), in cost units."""
    return float(np.sqrt(np.mean((predicted.astype(np.float64) - measured) ** 2)))


def _predict(network: CostNet, features: torch.Tensor, batch_size: int = 4096) -> np.ndarray:
    network.eval()
    with torch.inference_mode():
        return torch.cat([network(features[i:i + batch_size]) for i in range(0, features.shape[0], batch_size)]).numpy()


def as_tensor(samples: SampleSet) -> torch.Tensor:
    """Window features as an NCHW tensor with channels-last strides (what oneDNN is fastest on)."""
    return torch.from_numpy(np.ascontiguousarray(samples.features.transpose(0, 2, 3, 1))).permute(0, 3, 1, 2)


def fit(network: CostNet, train_samples: SampleSet, val_samples: SampleSet | None = None, *, epochs: int,
        lr: float = 1e-3, batch_size: int = 256, seed: int = 0, frozen_layers: int = 0,
        progress: Progress | None = None, threads: int | None = 1, weight_decay: float = 0.0,
        loss: str = "mape", patience: int | None = None, augmentation: str | None = None) -> list[dict]:
    """Train ``network`` in place with Adam on MAPE; returns the history, one dict per epoch:
    ``{"epoch": k (1-based), "epochs": E, "loss": mean training loss over the epoch's batches,
    "val_loss": validation MAPE, "val_rmse": validation RMSE}`` (val keys None without
    validation samples), also passed to ``progress`` after each epoch.

    ``frozen_layers``: layers 1..l (thesis numbering, :meth:`CostNet.layer_list`) are frozen
    for the whole fit; the adapter, when present, always trains. The samples' feature channels
    must be the network's input channels, by name.

    The defaults are the thesis's loop; :class:`Recipe` adds: ``weight_decay`` (AdamW's
    decoupled decay; 0 is Adam), ``loss`` (``"mape"``, Eq. 11, or ``"mse"``), ``patience``
    (with validation samples: stop after that many epochs without a lower validation RMSE and
    restore the weights of the best epoch; the history ends at the last epoch run) and
    ``augmentation`` (each epoch, every training window under a random element of that
    symmetry group, ``costmodel.learn.augment``).

    ``threads``: torch intra-op threads while fitting (None: torch's setting as it is). The
    default is one: the network is small, every op of a batch ends in a thread barrier, and on
    a machine shared with other work those barriers stall — measured on the 2-core VM under
    load, an epoch over 20 simulated runs took 0.6 s with one thread and 1.5-30 s with two.
    (Run several fits in parallel processes to use more cores.)
    """
    if list(train_samples.channels) != network.input_channels:
        raise TerrexError(f"samples have feature channels {train_samples.channels}, "
                          f"the network takes {network.input_channels}")
    if val_samples is not None and list(val_samples.channels) != network.input_channels:
        raise TerrexError(f"validation samples have feature channels {val_samples.channels}, "
                          f"the network takes {network.input_channels}")
    check_window(train_samples.window)
    if isinstance(epochs, bool) or not isinstance(epochs, int) or epochs < 1:
        raise TerrexError(f"epochs must be a positive integer, got {epochs!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 2:
        raise TerrexError(f"batch size must be an integer of at least 2, got {batch_size!r}")
    if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
        raise TerrexError(f"learning rate must be a positive number, got {lr!r}")
    if not (isinstance(weight_decay, (int, float)) and math.isfinite(weight_decay) and weight_decay >= 0):
        raise TerrexError(f"weight decay must be a number of at least 0, got {weight_decay!r}")
    if loss not in LOSSES:
        raise TerrexError(f"unknown loss {loss!r} (known: {', '.join(LOSSES)})")
    if patience is not None and (isinstance(patience, bool) or not isinstance(patience, int) or patience < 1):
        raise TerrexError(f"patience must be a positive number of epochs or None, got {patience!r}")
    check_group(augmentation)
    if len(train_samples) < 2:
        raise TerrexError(f"training needs at least 2 samples, got {len(train_samples)}")

    with torch_threads(threads):
        return _fit(network, train_samples, val_samples, epochs=epochs, lr=lr, batch_size=batch_size,
                    seed=seed, frozen_layers=frozen_layers, progress=progress, weight_decay=weight_decay,
                    loss=loss, patience=patience, augmentation=augmentation)


def _loss(predicted: torch.Tensor, target: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "mse":
        return ((target - predicted) ** 2).mean()
    return 100.0 * ((target - predicted).abs() / target).mean()


def _fit(network: CostNet, train_samples: SampleSet, val_samples: SampleSet | None, *, epochs: int,
         lr: float, batch_size: int, seed: int, frozen_layers: int, progress: Progress | None,
         weight_decay: float, loss: str, patience: int | None, augmentation: str | None) -> list[dict]:
    torch.manual_seed(seed)
    shuffle = torch.Generator().manual_seed(seed)
    mirrors = torch.Generator().manual_seed(seed + 1)
    network.freeze_first(frozen_layers)
    x_all, y_train = as_tensor(train_samples), torch.from_numpy(train_samples.costs)
    has_val = val_samples is not None and len(val_samples) > 0
    if has_val:
        x_val = as_tensor(val_samples)
    trainable = [p for p in network.parameters() if p.requires_grad]
    optimizer = (torch.optim.AdamW(trainable, lr=lr, weight_decay=weight_decay) if weight_decay > 0
                 else torch.optim.Adam(trainable, lr=lr))
    count = len(train_samples)
    history: list[dict] = []
    best_rmse, best_state, since_best = math.inf, None, 0
    for epoch in range(1, epochs + 1):
        network.train()
        x_train = augment(x_all, train_samples.channels, augmentation, mirrors) if augmentation else x_all
        order = torch.randperm(count, generator=shuffle)
        if count % batch_size == 1:
            order = order[:-1]       # a batch of one sample has no batch statistics
        total = 0.0
        for start in range(0, order.shape[0], batch_size):
            index = order[start:start + batch_size]
            batch_loss = _loss(network(x_train[index]), y_train[index], loss)
            optimizer.zero_grad(set_to_none=True)
            batch_loss.backward()
            optimizer.step()
            total += float(batch_loss.detach()) * index.shape[0]
        entry = {"epoch": epoch, "epochs": epochs, "loss": total / order.shape[0], "val_loss": None, "val_rmse": None}
        if has_val:
            predicted = _predict(network, x_val)
            entry["val_loss"] = mape(predicted, val_samples.costs)
            entry["val_rmse"] = rmse(predicted, val_samples.costs)
        history.append(entry)
        if progress is not None:
            progress(dict(entry))
        if patience is not None and has_val:
            if entry["val_rmse"] < best_rmse:
                best_rmse, best_state, since_best = entry["val_rmse"], copy.deepcopy(network.state_dict()), 0
            else:
                since_best += 1
                if since_best >= patience:
                    break
    if best_state is not None:
        network.load_state_dict(best_state)
    network.eval()
    return history


def best_epoch(history: Sequence[dict]) -> int | None:
    """The epoch with the lowest validation RMSE (the first of equals), None without validation:
    the epoch whose weights :func:`fit` restores when it stops early."""
    scored = [(entry["val_rmse"], entry["epoch"]) for entry in history if entry["val_rmse"] is not None]
    return min(scored)[1] if scored else None


def learning_curve(history: Sequence[dict]) -> dict[str, list]:
    """A fit's history as the card's ``learning_curve``: parallel lists per key."""
    return {key: [entry[key] for entry in history] for key in ("epoch", "loss", "val_loss", "val_rmse")}


def terrain_of(run: Run) -> str:
    """The terrain a run drove on, as a name: ``sim:<terrain seed>`` for simulated runs,
    ``chavez2018:<heightmap>`` for the public Pioneer runs, else ``map:<digest>`` of the map's
    grid and layers (runs on one map share a terrain)."""
    match = re.search(r"(?:^|;)terrain_seed=(\d+)", run.source) if run.source.startswith("sim:") else None
    if match:
        return f"sim:{match[1]}"
    if run.source.startswith("chavez2018/"):
        return f"chavez2018:{run.area}"
    digest = hashlib.sha256(np.array([run.map.resolution, run.map.origin_x, run.map.origin_y], "<f8").tobytes())
    for name in sorted(run.map.layers):
        digest.update(name.encode() + b"\0" + np.ascontiguousarray(run.map.layers[name], "<f4").tobytes())
    return f"map:{digest.hexdigest()[:16]}"


def validation_split(runs: Sequence[Run], val_fraction: float, seed: int) -> tuple[list[Run], list[Run], str]:
    """``(training runs, validation runs, how)``: ``round(val_fraction · n)`` of the runs'
    ``n`` terrains (:func:`terrain_of`) held out whole, drawn with ``seed`` (at least one when
    the fraction is positive and there are two terrains or more), so validation measures the
    model on terrain it did not train on. Runs of a single terrain are split by run instead
    (``how`` says which)."""
    if not 0.0 <= val_fraction < 1.0:
        raise TerrexError(f"validation fraction must be in [0, 1), got {val_fraction}")
    terrains = list(dict.fromkeys(terrain_of(run) for run in runs))
    keys = [terrain_of(run) for run in runs] if len(terrains) >= 2 else list(range(len(runs)))
    groups = list(dict.fromkeys(keys))
    n_val = 0 if val_fraction == 0 or len(groups) < 2 else min(len(groups) - 1, max(1, round(val_fraction * len(groups))))
    held = {groups[i] for i in np.random.default_rng(seed).permutation(len(groups))[:n_val].tolist()}
    how = (f"{n_val} of {len(groups)} terrains" if len(terrains) >= 2 else f"{n_val} of {len(groups)} runs of one terrain")
    return ([run for run, key in zip(runs, keys) if key not in held],
            [run for run, key in zip(runs, keys) if key in held], how)


def split_runs(runs: Sequence[Run], val_fraction: float, seed: int) -> tuple[list[Run], list[Run]]:
    """:func:`validation_split` without its description: whole terrains held out (whole runs
    when all runs share one terrain), ``round(val_fraction · n)`` of them, drawn with ``seed``."""
    train_runs, val_runs, _ = validation_split(runs, val_fraction, seed)
    return train_runs, val_runs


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


def check_runs(runs: Sequence[Run], robot: str, role: str) -> float:
    """The runs' common map resolution; clear errors for another robot or mixed grids."""
    resolutions = []
    for index, run in enumerate(runs):
        if run.robot != robot:
            raise TerrexError(f"{role} run {index} ({run.source}) is a {run.robot!r} run, not {robot!r}")
        resolutions.append(run.map.resolution)
    if max(resolutions) - min(resolutions) > RESOLUTION_TOLERANCE * min(resolutions):
        raise TerrexError(f"{role} runs mix map resolutions {sorted(set(resolutions))} m; resample them to one grid")
    return resolutions[0]


def common_c_max(runs: Sequence[Run]) -> float:
    """The ``c_max`` (Eq. 9) all runs' costs were adjusted with; the model's output ceiling."""
    values = sorted({float(run.c_max) for run in runs})
    if len(values) != 1:
        raise TerrexError(f"runs were adjusted with different c_max values {values}; train on runs of one c_max")
    return values[0]


def resolve_recipe(options: dict, known: dict, *, robot: str, cost: str, channels: Sequence[str] | None,
                   what: str) -> tuple[dict, list[str], int]:
    """``(options over the defaults in known, channels, window)`` for a training of ``robot``
    for ``cost``: channels default to the robot's, the window to ``options["window"]`` or the
    robot's; a clear error for an unknown option, robot, cost method, channel or window.
    ``what`` names the caller's options in the error."""
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise TerrexError(f"unknown {what} option(s) {', '.join(unknown)} (known: {', '.join(known)})")
    opts = {**known, **options}
    profile = get_robot(robot)
    if cost not in COST_METHODS:
        raise TerrexError(f"unknown cost method {cost!r} (known: {', '.join(COST_METHODS)})")
    channels = list(channels) if channels is not None else list(profile.channels)
    feature_channels(channels)
    window = check_window(opts["window"] if opts["window"] is not None else profile.window)
    return opts, channels, window


def resolve_augmentation(value: str | None, robot: str, frame: str = "map") -> str | None:
    """The augmentation group of an ``augmentation`` option: ``"auto"`` is the window's
    symmetries for a left-right symmetric robot (``"dihedral"`` for map-frame windows, the
    left-right mirror ``"mirror_y"`` for robot-frame ones, whose x runs along the heading) and
    none for an asymmetric one; anything else is checked and kept."""
    if value == AUTO:
        if not get_robot(robot).mirror_symmetric:
            return None
        return "dihedral" if frame == "map" else "mirror_y"
    return check_group(value)


def constant_network(network: CostNet, level: float) -> None:
    """Make ``network`` predict ``level`` everywhere: the output layer's weights zero, its bias
    the log-cost of ``level`` (the network, its card and its costmaps stay as they are)."""
    with torch.no_grad():
        network.body.dense2.weight.zero_()
        network.body.dense2.bias.fill_(network.architecture.raw_log_cost(level))


def shrink_network(network: CostNet, level: float, alpha: float) -> None:
    """Pull ``network`` toward the constant ``level`` in log-cost: ``z → z₀ + α (z − z₀)`` with
    ``z₀`` the log-cost of ``level`` (α = 1 keeps it, α = 0 is :func:`constant_network`),
    folded into the output layer, so the artifact and its costmaps do it exactly."""
    if alpha == 0:
        constant_network(network, level)
        return
    z0 = network.architecture.raw_log_cost(level)
    with torch.no_grad():
        network.body.dense2.weight.mul_(alpha)
        network.body.dense2.bias.mul_(alpha).add_((1.0 - alpha) * z0)


def fall_back(network: CostNet, train_samples: SampleSet, val_samples: SampleSet | None,
              rule: str = "constant") -> dict:
    """The recipe's fall-back toward the constant — the training samples' mean cost, predicted
    everywhere — decided on the validation samples. ``"constant"``: when the network's
    validation RMSE is not below the constant's, the network becomes that constant
    (:func:`constant_network`). ``"shrink"``: the network is pulled toward the constant by
    the factor α of :func:`shrink_network` with the lowest validation RMSE (grid of
    :data:`SHRINK_STEP`; the smallest of equals), α = 0 being the constant. Returns the card's
    ``training.fallback`` record (``used``: the model is the constant)."""
    if rule not in FALLBACKS:
        raise TerrexError(f"unknown fall-back {rule!r} (known: {', '.join(FALLBACKS)}, or none)")
    level = float(np.mean(train_samples.costs, dtype=np.float64))
    if val_samples is None or len(val_samples) == 0:
        return {"rule": rule, "used": False, "alpha": 1.0, "reason": "no validation samples", "level": level}
    network_rmse = scores(network, val_samples)["rmse"]
    constant_rmse = rmse(np.full(len(val_samples), level), val_samples.costs)
    if rule == "constant":
        alpha = 0.0 if not network_rmse < constant_rmse else 1.0
    else:
        network.eval()
        with torch.inference_mode():
            x = as_tensor(val_samples)
            z = torch.cat([network.raw_log_cost(x[i:i + 4096]) for i in range(0, x.shape[0], 4096)]).double()
        z0 = network.architecture.raw_log_cost(level)
        alphas = np.round(np.arange(0.0, 1.0 + SHRINK_STEP / 2, SHRINK_STEP), 6)
        errors = [rmse(network.architecture.adjust(z0 + a * (z - z0)).numpy(), val_samples.costs) for a in alphas]
        alpha = float(alphas[int(np.argmin(errors))])
    if alpha < 1.0:
        shrink_network(network, level, alpha)
    return {"rule": rule, "used": alpha == 0.0, "alpha": alpha, "level": level, "val_rmse_network": network_rmse,
            "val_rmse_constant": constant_rmse, "val_rmse_kept": scores(network, val_samples)["rmse"]}


def train(runs: list[Run], *, robot: str, cost: str, channels: list[str] | None = None, epochs: int | None = None,
          seed: int = 0, val_runs: list[Run] | None = None, progress: Progress | None = None,
          **options) -> CostModel:
    """Train a cost model for ``robot`` directly on ``runs`` (thesis §5.2) with the recipe
    :data:`DEFAULT_RECIPE` (``options`` override its fields; ``epochs`` default: its
    ``epochs``).

    ``channels``: map layers to read (default: the robot's); ``val_runs``: validation runs
    (default: a seeded ``val_fraction`` of the runs' terrains, :func:`validation_split`).
    The validation runs stop training early (``patience``) and decide the fall-back toward the
    constant (``fallback``, :func:`fall_back`); without validation runs all epochs run and the
    network is kept. ``options``: the fields of :class:`Recipe` but ``epochs`` — ``lr``,
    ``batch_size``, ``weight_decay``, ``loss``, ``patience``, ``augmentation``, ``fallback``,
    ``val_fraction``, ``average_cells``, ``max_unknown_fraction``, ``window``, ``window_frame``
    and ``window_ahead`` (the robot's by default; robot-frame samples take each pose's yaw,
    ``costmodel.model.oriented``), ``name``,
    ``architecture`` (widths and dropout; the output ceiling ``c_max`` is the runs' own).
    ``progress`` gets one dict per epoch (see :func:`fit`).
    """
    opts, channels, window = resolve_recipe(options, TRAIN_OPTIONS, robot=robot, cost=cost, channels=channels,
                                            what="training")
    epochs = DEFAULT_RECIPE.epochs if epochs is None else epochs
    profile = get_robot(robot)
    frame = opts["window_frame"] or profile.window_frame
    ahead = opts["window_ahead"] if opts["window_ahead"] is not None else (
        profile.window_ahead if frame == "robot" else 0)
    check_frame(frame, ahead, window)
    augmentation = resolve_augmentation(opts["augmentation"], robot, frame)
    if not runs:
        raise TerrexError("training needs at least one run")
    # runs at another resolution than the robot's are resampled to it (costmodel.core.resample)
    runs = runs_at_resolution(runs, get_robot(robot).resolution)
    val_runs = runs_at_resolution(val_runs, get_robot(robot).resolution) if val_runs else val_runs
    c_max = common_c_max(list(runs) + list(val_runs or []))
    architecture = Architecture(**{**(opts["architecture"] or {}), "c_max": c_max})
    split = "given"
    if val_runs is None:
        runs, val_runs, split = validation_split(runs, opts["val_fraction"], seed)
    resolution = check_runs(runs, robot, "training")
    if val_runs and abs(check_runs(val_runs, robot, "validation") - resolution) > RESOLUTION_TOLERANCE * resolution:
        raise TerrexError("validation runs are on another map resolution than the training runs")

    def samples_of(some: Sequence[Run]) -> SampleSet:
        return extract_samples(some, channels=channels, window=window, cost=cost,
                               max_unknown_fraction=opts["max_unknown_fraction"],
                               average_cells=opts["average_cells"], frame=frame, ahead=ahead)

    train_samples = samples_of(runs)
    if len(train_samples) < 2:
        raise TerrexError(f"no usable training samples in {len(runs)} run(s) "
                          f"(dropped: {train_samples.dropped}); check the maps cover the trajectories")
    val_samples = samples_of(val_runs) if val_runs else None

    torch.manual_seed(seed)
    network = CostNet(feature_channels(channels), architecture)
    with torch.no_grad():
        network.body.dense2.bias.fill_(architecture.raw_log_cost(float(train_samples.costs.mean())))
    started = time.perf_counter()
    history = fit(network, train_samples, val_samples, epochs=epochs, lr=opts["lr"],
                  batch_size=opts["batch_size"], seed=seed, progress=progress, weight_decay=opts["weight_decay"],
                  loss=opts["loss"], patience=opts["patience"], augmentation=augmentation)
    fallback = (fall_back(network, train_samples, val_samples, opts["fallback"]) if opts["fallback"]
                else {"rule": None, "used": False, "alpha": 1.0, "reason": "off"})
    seconds = time.perf_counter() - started
    metrics = card_metrics(network, train_samples, val_samples)
    datasets = card_datasets(runs, val_runs or [])
    card = make_card(
        network, name=opts["name"] or f"{robot}-{cost}", robot=robot, channels=channels, window=window,
        resolution=resolution, cost_method=cost, max_unknown_fraction=opts["max_unknown_fraction"],
        window_frame=frame, window_ahead=ahead, datasets=datasets, metrics=metrics,
        learning_curve=learning_curve(history),
        training=card_training(
            epochs=epochs, seed=seed, opts=opts, train_samples=train_samples, val_samples=val_samples,
            seconds=seconds, val_fraction=opts["val_fraction"], weight_decay=opts["weight_decay"],
            loss=opts["loss"], patience=opts["patience"], augmentation=augmentation, validation_split=split,
            epochs_run=len(history), best_epoch=best_epoch(history) if opts["patience"] else None,
            fallback=fallback, feature_range=feature_range(train_samples)))
    return CostModel(network, card)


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


def card_metrics(network: CostNet, train_samples: SampleSet, val_samples: SampleSet | None) -> dict:
    """The card's ``metrics``: RMSE/MAPE on the training and (when any) validation samples."""
    return {"train": scores(network, train_samples),
            "val": scores(network, val_samples) if val_samples is not None and len(val_samples) else None}


def card_datasets(runs: Sequence[Run], val_runs: Sequence[Run]) -> list[dict]:
    """The card's ``datasets``: each training and validation run, described by :func:`describe_run`."""
    return [{"role": "train", **describe_run(run)} for run in runs] + [{"role": "val", **describe_run(run)}
                                                                     for run in val_runs]


def describe_run(run: Run) -> dict:
    return {"robot": run.robot, "area": run.area, "source": run.source, "poses": len(run.trajectory),
            "sha256": run_digest(run)}


def scores(network: CostNet, samples: SampleSet) -> dict:
    predicted = _predict(network, as_tensor(samples))
    return {"rmse": rmse(predicted, samples.costs), "mape": mape(predicted, samples.costs), "n": len(samples)}


def evaluate(model: CostModel, runs: list[Run]) -> dict:
    """RMSE (Eq. 4) and MAPE (Eq. 11) of ``model`` on the poses of ``runs`` whose windows it
    can score (the same rule as training); ``{"rmse": .., "mape": .., "n": poses scored}``."""
    if not runs:
        raise TerrexError("evaluation needs at least one run")
    for run in runs:
        model.check_map(run.map)
    samples = extract_samples(runs, channels=model.channels, window=model.window, cost=model.cost_method,
                              max_unknown_fraction=model.max_unknown_fraction, scales=model.scales,
                              frame=model.window_frame, ahead=model.window_ahead)
    if len(samples) == 0:
        raise TerrexError(f"no pose of the {len(runs)} run(s) can be scored (dropped: {samples.dropped})")
    return scores(model.network, samples)


def pose_predictions(model: CostModel, run: Run) -> np.ndarray:
    """The model's cost at each pose of ``run`` (its window alone, ``CostModel.score_cells``
    at the pose's cell and, for a robot-frame model, its yaw): float32 ``[N]``, NaN where the
    window cannot be scored."""
    rows, cols = run.pose_cells()
    return model.score_cells(run.map, rows, cols, yaw=run.trajectory.yaw)


def plot_learning_curve(curve: dict, path: str | os.PathLike, title: str = "learning curve") -> Path:
    """Training and validation MAPE per epoch (left) and validation RMSE (right), as PNG."""
    from costmodel import render

    fig, (loss_ax, rmse_ax) = render.panels(2)
    epochs = curve["epoch"]
    loss_ax.plot(epochs, curve["loss"], label="training MAPE")
    if any(value is not None for value in curve["val_loss"]):
        loss_ax.plot(epochs, curve["val_loss"], label="validation MAPE")
        rmse_ax.plot(epochs, curve["val_rmse"], color="tab:green")
    loss_ax.set(title=title, xlabel="epoch", ylabel="MAPE [%]")
    loss_ax.legend()
    rmse_ax.set(title="validation RMSE", xlabel="epoch", ylabel="RMSE [cost]")
    return render.save(fig, path)
