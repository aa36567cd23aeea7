"""Transfer of a teacher robot's cost model to a student robot (thesis §5.3, docs/transfer.md).

:func:`transfer` initialises the student's regressor from the teacher's, puts a 1 × 1
convolution adapter in front when the student observes other feature channels than the
teacher (initialised by channel name, then trained), freezes the first ``l`` layers (thesis
numbering, :meth:`costmodel.network.CostNet.layer_list`) and retrains on the student's runs
with the student's window. ``frozen="auto"`` chooses ``l`` among 0, 4, 8 *and* weighs the
transfer against a model trained directly on the same runs, on a validation split of the
student's runs, cross-validated (:func:`select_variant`); a transfer that is not demonstrably better than
direct training is not returned: the direct model is, and its card says "negative transfer".
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from costmodel.artifact import make_card
from costmodel.errors import TerrexError
from costmodel.features import DEFAULT_SCALES, feature_channels
from costmodel.model import RESOLUTION_TOLERANCE, CostModel
from costmodel.network import CostNet, name_aware_adapter
from costmodel.resample import runs_at_resolution
from costmodel.robots import get_robot
from costmodel.parallel import training_map
from costmodel.run import Run, Trajectory
from costmodel.samples import SampleSet, extract_samples
from costmodel.training import (THESIS_RECIPE, TRAIN_OPTIONS, as_tensor, card_datasets, card_metrics, check_runs, common_c_max,
                                fit, learning_curve, mape, resolve_recipe, rmse, split_runs, train)

Progress = Callable[[dict], None]
FROZEN_CHOICES = (0, 4, 8)
AUTO = "auto"
DIRECT = "direct"
# Options of transfer(): training options (the same for the direct model auto compares
# against) plus the rule of the automatic choice.
TRANSFER_OPTIONS = {
    **{key: TRAIN_OPTIONS[key] for key in ("lr", "batch_size", "val_fraction", "average_cells",
                                           "max_unknown_fraction", "window", "name")},
    "folds": 3,             # auto: folds of the grouped cross-validation (fewer with fewer runs)
    "confidence": 0.95,     # auto: bootstrap probability that the transfer's RMSE is lower
    "block_s": 2.0,         # auto: length of the bootstrap's blocks of validation poses, s
    "bootstrap": 2000,      # auto: bootstrap resamples
}


def variant_name(frozen: int | str) -> str:
    """``"direct"`` or ``"t<l>"`` (``t0``, ``t4``, ``t8``): how tables and cards name a variant."""
    return DIRECT if frozen == DIRECT else f"t{frozen}"


# --- building the student's network ----------------------------------------------------------

def teacher_reference(teacher: CostModel) -> dict:
    """What a student's card records of its teacher: ``name@version``, weights digest, and
    what the teacher was (robot, cost, channels, window)."""
    card = teacher.card
    return {"ref": f"{card['name']}@{card['version']}", "name": card["name"], "version": card["version"],
            "weights_sha256": card["weights_sha256"], "robot": card["robot"], "cost_method": card["cost_method"],
            "channels": card["channels"], "window": card["window"]}


def student_network(teacher: CostModel, student_features: Sequence[str], c_max: float | None = None) -> CostNet:
    """A copy of the teacher's network that takes ``student_features``.

    The body (layers 1-13, batch-norm statistics included) is the teacher's. When the student's
    feature channels are not exactly the ones the teacher's body takes, a 1 × 1 adapter
    ``student → body`` is put in front: the name-aware map ``student → teacher input``
    (identity between equal names, zero elsewhere), composed with the teacher's own adapter
    when the teacher had one (two 1 × 1 convolutions are one), so the student starts from
    exactly the teacher's function on the channels they share. ``c_max``: the output ceiling
    (Eq. 9) of the student's costs, when it differs from the teacher's.
    """
    source = teacher.network
    body_features = list(source.features)
    student_features = list(student_features)
    architecture = source.architecture if c_max is None else replace(source.architecture, c_max=c_max)
    if student_features == body_features and source.adapter is None:
        network = CostNet(body_features, architecture)
        network.load_state_dict(source.state_dict())
        return network
    network = CostNet(body_features, architecture, adapter_from=student_features)
    network.body.load_state_dict(source.body.state_dict())
    names = name_aware_adapter(student_features, source.input_channels)
    with torch.no_grad():
        weight = names.weight[:, :, 0, 0]                                # [teacher in, student]
        bias = names.bias.clone()
        if source.adapter is not None:
            outer = source.adapter.weight[:, :, 0, 0]                    # [body, teacher in]
            weight, bias = outer @ weight, outer @ bias + source.adapter.bias
        network.adapter.weight.copy_(weight[:, :, None, None])
        network.adapter.bias.copy_(bias)
    return network


def mape_optimal_shift(raw_log_costs: np.ndarray, measured: np.ndarray, adjust: Callable[[np.ndarray], np.ndarray],
                       *, span: float = 8.0, step: float = 0.005) -> float:
    """The shift ``δ`` of the unadjusted log-costs ``z`` minimising the MAPE (Eq. 11) of
    ``adjust(z + δ)`` against ``measured``, searched on a grid of ``step`` over ``±span``
    (the output is monotone in ``δ``; a grid finds the global minimum of this one-parameter,
    piecewise-smooth loss without assumptions about its shape)."""
    shifts = np.arange(-span, span + step / 2, step)
    z = raw_log_costs.astype(np.float64)
    y = measured.astype(np.float64)
    loss = np.empty(shifts.size)
    for start in range(0, shifts.size, 64):
        chunk = shifts[start:start + 64, None]
        loss[start:start + 64] = np.mean(np.abs(y - adjust(z[None, :] + chunk)) / y, axis=1)
    return float(shifts[int(np.argmin(loss))])


def calibrate_output(network: CostNet, samples: SampleSet) -> float:
    """Shift the output layer's bias (layer 13, never frozen) to the value that minimises the
    training loss of the teacher's predictions on the student's ``samples`` — the optimum of
    that one parameter (:func:`mape_optimal_shift`). A teacher's costs may live on another
    scale (Spot's angle cost is about 1.1, Scarab II's slope cost about 6); moving the bias
    there by gradient steps of about ``lr`` each would spend thousands of Adam steps, and
    distort the rest of the network meanwhile. Direct training starts its bias at the
    student's mean cost: both start at the student's scale. Returns the shift."""
    network.eval()
    with torch.inference_mode():
        x = as_tensor(samples)
        z = torch.cat([network.raw_log_cost(x[i:i + 4096]) for i in range(0, x.shape[0], 4096)]).numpy()
    architecture = network.architecture

    def adjust(values: np.ndarray) -> np.ndarray:
        return architecture.adjust(torch.from_numpy(values)).numpy()

    shift = mape_optimal_shift(z, samples.costs, adjust)
    with torch.no_grad():
        network.body.dense2.bias.add_(shift)
    return shift


# --- one variant ----------------------------------------------------------------------------

@dataclass
class Student:
    """Everything fixed about the student: robot, cost, channels, window, the training recipe
    (``opts``, see :data:`TRANSFER_OPTIONS`), epochs and seed (:func:`make_student`)."""

    robot: str
    cost: str
    channels: list[str]
    window: int
    resolution: float
    scales: dict[str, float]
    opts: dict
    epochs: int
    seed: int

    def samples(self, runs: Sequence[Run], *, for_training: bool = True) -> SampleSet:
        return extract_samples(runs, channels=self.channels, window=self.window, cost=self.cost,
                               max_unknown_fraction=self.opts["max_unknown_fraction"],
                               average_cells=self.opts["average_cells"] and for_training, scales=self.scales)

    def train_options(self) -> dict:
        """``costmodel.train`` options of the direct model: the thesis's loop (as the transfers'
        ``fit``: fixed epochs, MAPE, no regularisation) with the student's recipe."""
        thesis = {key: value for key, value in THESIS_RECIPE.options().items() if key not in ("window", "window_frame", "name")}
        return {**thesis, **{key: self.opts[key] for key in ("lr", "batch_size", "average_cells", "max_unknown_fraction")}}


def _transfer_fixed(teacher: CostModel, student: Student, runs: list[Run], val_runs: list[Run], frozen: int,
                    progress: Progress | None, name: str) -> CostModel:
    """The teacher retrained on ``runs`` with layers 1..``frozen`` frozen (validation on
    ``val_runs``, which may be empty)."""
    train_samples = student.samples(runs)
    if len(train_samples) < 2:
        raise TerrexError(f"no usable training samples in {len(runs)} student run(s) "
                          f"(dropped: {train_samples.dropped}); check the maps cover the trajectories")
    val_samples = student.samples(val_runs) if val_runs else None
    network = student_network(teacher, feature_channels(student.channels), common_c_max(runs + val_runs))
    network.freeze_first(frozen)
    shift = calibrate_output(network, train_samples)
    started = time.perf_counter()
    history = fit(network, train_samples, val_samples, epochs=student.epochs, lr=student.opts["lr"],
                  batch_size=student.opts["batch_size"], seed=student.seed, frozen_layers=frozen, progress=progress)
    seconds = time.perf_counter() - started
    adapter = ({"from": list(network.adapter_from), "to": list(network.features)}
               if network.adapter is not None else None)
    metrics = card_metrics(network, train_samples, val_samples)
    card = make_card(
        network, name=name, robot=student.robot, channels=student.channels, window=student.window,
        resolution=student.resolution, cost_method=student.cost,
        max_unknown_fraction=student.opts["max_unknown_fraction"], scales=student.scales,
        lineage={"teacher": teacher_reference(teacher), "adapter": adapter, "frozen_layers": frozen,
                 "output_shift": shift},
        datasets=card_datasets(runs, val_runs),
        metrics=metrics, learning_curve=learning_curve(history),
        training={"epochs": student.epochs, "lr": student.opts["lr"], "batch_size": student.opts["batch_size"],
                  "seed": student.seed, "average_cells": student.opts["average_cells"],
                  "samples": {"train": len(train_samples), "val": len(val_samples) if val_samples else 0},
                  "dropped": {"train": train_samples.dropped, "val": val_samples.dropped if val_samples else None},
                  "seconds": round(seconds, 3)})
    return CostModel(network, card)


def _train_direct(student: Student, runs: list[Run], val_runs: list[Run], progress: Progress | None,
                  name: str) -> CostModel:
    """The student's model trained directly (``costmodel.train``) with the same recipe."""
    return train(runs, robot=student.robot, cost=student.cost, channels=student.channels, epochs=student.epochs,
                 seed=student.seed, val_runs=list(val_runs), progress=progress, window=student.window, name=name,
                 window_frame="map", **student.train_options())     # like the transferred variants


def train_variant(teacher: CostModel, student: Student, variant: str, runs: list[Run], val_runs: list[Run],
                  progress: Progress | None, name: str) -> CostModel:
    """``"direct"``, ``"t0"``, ``"t4"`` or ``"t8"`` trained on ``runs`` (validated on ``val_runs``)."""
    if variant == DIRECT:
        return _train_direct(student, runs, val_runs, progress, name)
    return _transfer_fixed(teacher, student, runs, val_runs, int(variant[1:]), progress, name)


# --- the automatic choice --------------------------------------------------------------------

def chunk_run(run: Run, chunks: int) -> list[Run]:
    """``run`` cut into ``chunks`` consecutive pieces of (nearly) equal length, each a Run on
    the same map (costs were computed on the whole trajectory and are kept as they are)."""
    bounds = np.linspace(0, len(run.trajectory), chunks + 1).round().astype(int)
    pieces = []
    tr = run.trajectory
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        if hi <= lo:
            continue
        part = Trajectory(t=tr.t[lo:hi], x=tr.x[lo:hi], y=tr.y[lo:hi], z=tr.z[lo:hi], roll=tr.roll[lo:hi],
                          pitch=tr.pitch[lo:hi], yaw=tr.yaw[lo:hi], v_cmd=tr.v_cmd[lo:hi],
                          feet=None if tr.feet is None else tr.feet[lo:hi])
        pieces.append(Run(robot=run.robot, area=run.area, source=f"{run.source}#chunk{k}", map=run.map,
                          trajectory=part, costs={m: c[lo:hi] for m, c in run.costs.items()}, c_max=run.c_max))
    return pieces


def fold_count(runs: int, folds: int) -> int:
    """How many folds :func:`selection_folds` makes for ``runs`` student runs."""
    return min(folds, runs) if runs >= 2 else folds


def selection_folds(runs: Sequence[Run], *, folds: int, seed: int) -> tuple[list[tuple[list[Run], list[Run]]], str]:
    """Grouped K-fold cross-validation of the student's runs: ``([(fit runs, validation runs)]
    per fold, how)``, K = :func:`fold_count`.

    Two runs or more: the runs are dealt, in a seeded random order, into K groups; fold k fits
    on the other groups and validates on group k, so every run is validated once, by models
    that never saw its terrain — what the test asks of a model. One run: it is cut into K
    contiguous time chunks, which take the place of runs (contiguous, so the nearly identical
    windows of neighbouring poses rarely straddle a fold boundary)."""
    runs = list(runs)
    count = fold_count(len(runs), folds)
    if count < 2:
        raise TerrexError(f"cross-validation needs at least 2 folds, got {folds}")
    if len(runs) >= 2:
        order = np.random.default_rng(seed).permutation(len(runs))
        groups = [[runs[i] for i in order[g::count]] for g in range(count)]
        how = f"{count}-fold by run ({'/'.join(str(len(g)) for g in groups)} runs)"
    else:
        groups = [[piece] for piece in chunk_run(runs[0], count)]
        if len(groups) < 2:
            raise TerrexError("the student's run is too short to split for validation")
        how = f"{len(groups)}-fold over time chunks of the one run"
    return [([run for j, group in enumerate(groups) if j != k for run in group], groups[k])
            for k in range(len(groups))], how


def _blocks(samples: SampleSet, block_poses: int) -> np.ndarray:
    """Block index of each per-pose sample: consecutive poses of one run, ``block_poses`` long."""
    block = np.zeros(len(samples), dtype=np.int64)
    next_id = 0
    for run in np.unique(samples.runs):
        where = np.flatnonzero(samples.runs == run)
        block[where] = next_id + np.arange(where.size) // block_poses
        next_id = int(block[where].max()) + 1
    return block


def prob_lower_rmse(errors_a: np.ndarray, errors_b: np.ndarray, groups: np.ndarray, blocks: np.ndarray, *,
                    resamples: int, seed: int) -> float:
    """Two-level bootstrap probability that the RMSE of errors ``a`` is below that of errors
    ``b`` (paired per pose). Each resample draws the groups (validation runs) with
    replacement, and within each drawn group its blocks of consecutive poses with
    replacement: terrain differs from run to run, and errors of neighbouring poses are
    correlated, so neither poses nor blocks of one run are independent evidence."""
    ids, inverse = np.unique(blocks, return_inverse=True)
    n_block = np.bincount(inverse).astype(np.float64)
    sse_a = np.bincount(inverse, weights=np.square(errors_a, dtype=np.float64))
    sse_b = np.bincount(inverse, weights=np.square(errors_b, dtype=np.float64))
    block_group = np.zeros(ids.size, dtype=np.int64)
    block_group[inverse] = groups
    members = [np.flatnonzero(block_group == g) for g in np.unique(block_group)]
    rng = np.random.default_rng(seed)
    picked = rng.integers(0, len(members), size=(resamples, len(members)))
    total_a, total_b, total_n = np.zeros(resamples), np.zeros(resamples), np.zeros(resamples)
    for slot in range(len(members)):
        for index, member in enumerate(members):
            chosen = picked[:, slot] == index
            draw = member[rng.integers(0, member.size, size=(int(chosen.sum()), member.size))]
            total_a[chosen] += sse_a[draw].sum(axis=1)
            total_b[chosen] += sse_b[draw].sum(axis=1)
            total_n[chosen] += n_block[draw].sum(axis=1)
    return float(np.mean(total_a / total_n < total_b / total_n))


@dataclass
class Selection:
    """The outcome of :func:`select_variant`.

    ``scores``: cross-validated RMSE, MAPE and poses of each variant (every student pose,
    predicted by the fold model that did not train on it); ``best_transfer``: the transfer
    variant with the lowest of those RMSEs; ``prob_better``: two-level bootstrap probability
    (:func:`prob_lower_rmse`) that its RMSE is below direct's; ``choice``: that variant when
    ``prob_better`` reaches the required confidence (and its RMSE is lower), else
    ``"direct"``; ``negative_transfer``: the choice is direct. ``models``: per fold, the
    variants trained on its fit runs (their learning curves validate on its validation runs)."""

    choice: str
    best_transfer: str
    prob_better: float
    confidence: float
    scores: dict[str, dict]
    split: str
    validation_groups: int
    validation_blocks: int
    models: list[dict[str, CostModel]] = field(default_factory=list, repr=False)

    @property
    def negative_transfer(self) -> bool:
        return self.choice == DIRECT

    def record(self) -> dict:
        """The card's ``lineage.auto`` entry."""
        return {"choice": self.choice, "negative_transfer": self.negative_transfer,
                "best_transfer": self.best_transfer, "prob_better": round(self.prob_better, 4),
                "confidence": self.confidence, "validation": self.scores, "split": self.split,
                "validation_groups": self.validation_groups, "validation_blocks": self.validation_blocks,
                "rule": "transfer if its cross-validated RMSE is lower than direct's with two-level "
                        "(run, block) bootstrap probability >= confidence; else direct (negative transfer)",
                "final": "the chosen variant retrained on all student runs with the same recipe"}

    def summary(self) -> str:
        """One line for people: the choice and why."""
        scores = ", ".join(f"{name} {score['rmse']:.3f}" for name, score in self.scores.items())
        verdict = (f"chose {self.choice}" if not self.negative_transfer else
                   f"negative transfer: returning the direct model ({self.best_transfer} is not better "
                   f"with probability >= {self.confidence:g})")
        return (f"{verdict}; cross-validated RMSE {scores}; P({self.best_transfer} < direct) = "
                f"{self.prob_better:.3f} over {self.validation_groups} runs or chunks, {self.validation_blocks} "
                f"blocks ({self.split})")


def decide(predictions: dict[str, np.ndarray], measured: np.ndarray, groups: np.ndarray, blocks: np.ndarray, *,
           confidence: float, resamples: int, seed: int) -> tuple[str, str, float]:
    """``(choice, best transfer, probability)`` from per-pose validation predictions of
    ``"direct"`` and the transfer variants (the rule of :class:`Selection`)."""
    errors = {name: rmse(pred, measured) for name, pred in predictions.items()}
    transfers = [name for name in predictions if name != DIRECT]
    best = min(transfers, key=lambda name: (errors[name], name))
    prob = prob_lower_rmse(predictions[best] - measured, predictions[DIRECT] - measured, groups, blocks,
                           resamples=resamples, seed=seed)
    choice = best if errors[best] < errors[DIRECT] and prob >= confidence else DIRECT
    return choice, best, prob


def select_variant(teacher: CostModel, student: Student, runs: list[Run], *, variants: Sequence[int] = FROZEN_CHOICES,
                   progress: Callable[[str, dict], None] | None = None) -> Selection:
    """Train direct and each transfer variant on each fold of ``runs``
    (:func:`selection_folds`) and choose among them (:func:`choose`). The candidates are
    independent trainings: they go through :func:`costmodel.parallel.training_map` (one after
    another here by default, in parallel on a cluster; a parallel map reports each finished
    candidate to ``progress`` instead of its epochs)."""
    folds, how = student_folds(student, runs)
    names = [DIRECT] + [variant_name(l) for l in variants]
    candidates = [(k, name) for k in range(len(folds)) for name in names]
    mapper = training_map()
    per_epoch = progress if progress is not None and not mapper.parallel else None
    finished = ((lambda index, model: progress("select{}:{}".format(*candidates[index]), final_entry(model)))
                if progress is not None and mapper.parallel else None)
    trained = mapper.map(_train_candidate, (teacher, student, folds, per_epoch), candidates, on_done=finished)
    fold_models = [dict(zip(names, trained[k * len(names):(k + 1) * len(names)])) for k in range(len(folds))]
    return choose(fold_models, student, folds, how, runs)


def _train_candidate(shared: tuple, candidate: tuple[int, str]) -> CostModel:
    """Candidate ``(fold k, variant)`` of :func:`select_variant`, trained on fold k's fit runs."""
    teacher, student, folds, progress = shared
    k, name = candidate
    fit_runs, val_runs = folds[k]
    report = (lambda entry: progress(f"select{k}:{name}", entry)) if progress else None
    return train_variant(teacher, student, name, fit_runs, val_runs, report, f"select{k}-{name}")


def final_entry(model: CostModel) -> dict:
    """The last epoch's progress dict of a trained model (from its card's learning curve)."""
    curve = model.card["learning_curve"]
    return {"epoch": curve["epoch"][-1], "epochs": model.card["training"]["epochs"],
            **{key: curve[key][-1] for key in ("loss", "val_loss", "val_rmse")}}


def student_folds(student: Student, runs: Sequence[Run]) -> tuple[list[tuple[list[Run], list[Run]]], str]:
    """:func:`selection_folds` of ``runs`` with the student's options and seed."""
    return selection_folds(runs, folds=student.opts["folds"], seed=student.seed)


def choose(fold_models: list[dict[str, CostModel]], student: Student, folds: list[tuple[list[Run], list[Run]]],
           split: str, runs: Sequence[Run]) -> Selection:
    """The choice among the variants (``"direct"`` and transfers; ``fold_models[k]`` trained on
    fold k's fit runs) from their per-pose errors on each fold's validation runs (rule:
    :class:`Selection`)."""
    block_poses = max(1, int(round(student.opts["block_s"] * _pose_rate(runs))))
    names = list(fold_models[0])
    predictions: dict[str, list[np.ndarray]] = {name: [] for name in names}
    measured, groups, blocks = [], [], []
    for (_, val_runs), models in zip(folds, fold_models):
        val = student.samples(val_runs, for_training=False)
        for name in names:
            predictions[name].append(models[name].predict(val.features))
        measured.append(val.costs)
        groups.append(val.runs + (groups[-1].max() + 1 if groups else 0))
        blocks.append(_blocks(val, block_poses) + (blocks[-1].max() + 1 if blocks else 0))
    y = np.concatenate(measured)
    if y.size == 0:
        raise TerrexError("no validation pose of the student's runs can be scored")
    joined = {name: np.concatenate(parts) for name, parts in predictions.items()}
    group_ids, block_ids = np.concatenate(groups), np.concatenate(blocks)
    opts = student.opts
    choice, best, prob = decide(joined, y, group_ids, block_ids, confidence=opts["confidence"],
                                resamples=opts["bootstrap"], seed=student.seed)
    scores = {name: {"rmse": rmse(pred, y), "mape": mape(pred, y), "n": int(y.size)} for name, pred in joined.items()}
    return Selection(choice=choice, best_transfer=best, prob_better=prob, confidence=opts["confidence"],
                     scores=scores, split=split, validation_groups=int(np.unique(group_ids).size),
                     validation_blocks=int(np.unique(block_ids).size), models=list(fold_models))


def _pose_rate(runs: Sequence[Run]) -> float:
    t = runs[0].trajectory.t
    return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else 10.0


def with_auto_record(model: CostModel, selection: Selection, teacher: CostModel) -> CostModel:
    """``model`` (the chosen variant trained on all runs) with the choice in its card:
    ``lineage.auto`` and a top-level ``negative_transfer``. A direct model keeps no teacher
    in its lineage (it was not initialised from one); the rejected teacher is named."""
    card = model.card
    if selection.negative_transfer:
        card["lineage"] = {"teacher": None, "adapter": None, "frozen_layers": 0,
                           "rejected_teacher": teacher_reference(teacher)}
    card["lineage"]["auto"] = selection.record()
    card["negative_transfer"] = selection.negative_transfer
    return CostModel(model.network, card)


# --- the public entry point ------------------------------------------------------------------

def make_student(teacher: CostModel | None, runs: Sequence[Run], *, robot: str, cost: str,
                 channels: Sequence[str] | None, epochs: int, seed: int, options: dict) -> Student:
    """Check the arguments of :func:`transfer` and fix the student's description (``teacher``
    None: for a direct model only)."""
    opts, channels, window = resolve_recipe(options, TRANSFER_OPTIONS, robot=robot, cost=cost, channels=channels,
                                            what="transfer")
    if isinstance(opts["folds"], bool) or not isinstance(opts["folds"], int) or opts["folds"] < 2:
        raise TerrexError(f"folds must be an integer of at least 2, got {opts['folds']!r}")
    if not 0.5 <= opts["confidence"] < 1.0:
        raise TerrexError(f"confidence must be in [0.5, 1), got {opts['confidence']!r}")
    if isinstance(epochs, bool) or not isinstance(epochs, int) or epochs < 1:
        raise TerrexError(f"epochs must be a positive integer, got {epochs!r}")
    if not runs:
        raise TerrexError("transfer needs at least one student run")
    if teacher is not None and teacher.window_frame != "map":
        raise TerrexError(f"teacher {teacher.name!r} has robot-frame windows; transfer supports map-frame teachers only")
    resolution = check_runs(runs, robot, "student")
    if teacher is not None and abs(resolution - teacher.resolution) > RESOLUTION_TOLERANCE * teacher.resolution:
        raise TerrexError(f"the student's maps have {resolution:g} m cells, the teacher {teacher.name!r} was trained "
                          f"on {teacher.resolution:g} m cells; resample the runs to the teacher's grid")
    for run in runs:
        missing = [name for name in channels if name not in run.map.layers]
        if missing:
            raise TerrexError(f"student run {run.source} has no map layer(s) {', '.join(missing)} "
                              f"(it has {', '.join(run.map.channels)}); pass --channels to choose others")
    teacher_scales = teacher.scales if teacher is not None else {}
    scales = {name: teacher_scales.get(name, DEFAULT_SCALES.get(name, 1.0)) for name in channels if name != "elevation"}
    return Student(robot=robot, cost=cost, channels=channels, window=window, resolution=resolution, scales=scales,
                    opts=opts, epochs=epochs, seed=seed)


def check_frozen(frozen: int | str) -> int | str:
    """``frozen`` as ``"auto"`` or an int in 0..13; a clear error otherwise."""
    if frozen == AUTO:
        return AUTO
    if isinstance(frozen, str) and frozen.isdigit():
        frozen = int(frozen)
    if isinstance(frozen, bool) or not isinstance(frozen, int) or not 0 <= frozen <= 13:
        raise TerrexError(f"frozen must be 'auto' or a number of layers in 0..13 (the thesis tries 0, 4, 8), "
                          f"got {frozen!r}")
    return frozen


def transfer(teacher: CostModel, runs: list[Run], *, robot: str, cost: str, channels: list[str] | None = None,
             frozen: int | str = AUTO, epochs: int = 300, seed: int = 0, progress: Progress | None = None,
             **options) -> CostModel:
    """The teacher's model transferred to ``robot``'s ``runs`` for cost method ``cost``.

    ``channels``: the student's map layers (default: the robot's); the window is the
    student's (``options["window"]`` or the robot's). ``frozen``: layers 1..l stay as the
    teacher had them (thesis numbering); ``"auto"`` cross-validates direct, T0, T4 and T8
    over ``runs`` (:func:`select_variant`; ``options["folds"]``, default 3), keeps the best
    transfer only when it is better than direct with bootstrap probability
    ``options["confidence"]`` (default 0.95), and retrains the chosen variant on all
    ``runs``; otherwise it returns the direct model and the card says
    ``"negative_transfer": true``. A fixed ``frozen`` holds out
    ``val_fraction`` of the runs for validation, as ``costmodel.train`` does. ``progress``
    gets one dict per epoch as ``costmodel.train``'s, with ``epoch``/``epochs`` counted over
    every training the call does and ``stage`` naming the current one. ``options``: see
    :data:`TRANSFER_OPTIONS`.
    """
    frozen = check_frozen(frozen)
    # student runs at another resolution than the robot's are resampled to it (costmodel.resample)
    runs = runs_at_resolution(runs, get_robot(robot).resolution)
    student = make_student(teacher, runs, robot=robot, cost=cost, channels=channels, epochs=epochs, seed=seed,
                           options=options)
    runs = list(runs)
    name = student.opts["name"] or f"{robot}-{cost}-from-{teacher.name}"
    if frozen != AUTO:
        fit_runs, val_runs = split_runs(runs, student.opts["val_fraction"], seed)
        report = _stage_reporter(progress, [variant_name(frozen)], epochs)
        return _transfer_fixed(teacher, student, fit_runs, val_runs, frozen,
                               (lambda entry: report(variant_name(frozen), entry)) if report else None, name)
    report = _stage_reporter(progress, auto_stages(len(runs), student.opts["folds"]), epochs)
    selection = select_variant(teacher, student, runs, progress=report)
    final = train_variant(teacher, student, selection.choice, runs, [],
                          (lambda entry: report("final", entry)) if report else None, name)
    return with_auto_record(final, selection, teacher)


def auto_stages(run_count: int, folds: int) -> list[str]:
    """The trainings of ``frozen="auto"`` on ``run_count`` student runs, in order:
    ``select<k>:<variant>`` per cross-validation fold and variant, then ``final``."""
    return [f"select{k}:{variant_name(v)}" for k in range(fold_count(run_count, folds))
            for v in (DIRECT, *FROZEN_CHOICES)] + ["final"]


def _stage_reporter(progress: Progress | None, stages: list[str], epochs: int) -> Callable[[str, dict], None] | None:
    """Turns per-training epoch dicts into one count over all ``stages`` (each ``epochs`` long)."""
    if progress is None:
        return None
    total = epochs * len(stages)
    finished: set[str] = set()

    def report(stage: str, entry: dict) -> None:
        # epochs of the stages finished so far: stages run in order, or in parallel (then only
        # their last epochs are reported), and the count grows either way
        done = len(finished) * epochs
        if entry["epoch"] == entry["epochs"]:
            finished.add(stage)
        progress({**entry, "epoch": done + entry["epoch"], "epochs": total, "stage": stage,
                  "stage_epoch": entry["epoch"]})
    return report

