"""The candidates a transfer chooses among, each trained with the same recipe on the same
runs: ``"direct"`` (``costmodel.train``) and ``"t<l>"``, the teacher retrained with layers
1..l frozen. Every candidate is of the student's architecture (``architecture_id``; default the
teacher's), whose network is the teacher's kind: a ``terrex-fourier-v1`` teacher's student and
direct model are heading-aware too, with the teacher's harmonics and reach on the student's
footprint window widened by that reach (so all candidates score the same poses); a
``terrex-cnn-v1`` or ``terrex-residual-v1`` teacher (whose network is a ``terrex-cnn-v1`` one)
gives either, a ``terrex-residual-v1`` student's linear part refitted on the student's own fit
runs and its network transferred on the residual they leave (:func:`train_variant`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from costmodel.core.errors import TerrexError, no_training_samples
from costmodel.core.resample import same_grid
from costmodel.core.robots import RobotProfile, robot_profile
from costmodel.core.run import Run
from costmodel.learn.cards import card_datasets, card_metrics
from costmodel.learn.fallback import fall_back
from costmodel.learn.fit import best_epoch, fit, learning_curve
from costmodel.learn.recipe import ARCHITECTURE_IDS, TRAIN_OPTIONS
from costmodel.learn.residual import over_linear_fit
from costmodel.learn.splits import check_runs, common_c_max
from costmodel.learn.training import TrainedModel, model_of, resolve_augmentation, resolve_recipe, train
from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.features import DEFAULT_SCALES, feature_channels
from costmodel.model.fourier import FOURIER_ID, FourierArchitecture, heading_design
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.network import ARCHITECTURE_ID, MIN_WINDOW, check_window
from costmodel.model.samples import SampleSet, extract_samples
from costmodel.learn.transfer.calibration import calibrate_output
from costmodel.learn.transfer.student_network import student_network, teacher_reference

# a heading-aware teacher's design fields its direct student takes (FourierArchitecture.to_dict's)
HEADING_FIELDS = ("harmonics", "reach", "relief_readout", "relief_into", "relief_trunk")

Progress = Callable[[dict], None]
FROZEN_CHOICES = (0, 4, 8)
DIRECT = "direct"
# The training recipe every candidate shares (costmodel.learn.recipe.DEFAULT_RECIPE's fields), and
# the rule of the automatic choice (costmodel.learn.transfer.selection).
RECIPE_KEYS = ("lr", "batch_size", "weight_decay", "loss", "patience", "augmentation", "fallback", "val_fraction",
               "average_cells", "max_unknown_fraction", "window", "name")
TRANSFER_OPTIONS: dict[str, Any] = {
    **{key: TRAIN_OPTIONS[key] for key in RECIPE_KEYS},
    "confidence": 0.95,     # auto: bootstrap probability that the transfer's validation RMSE is lower
    "block_s": 2.0,         # auto: length of the bootstrap's blocks of validation poses, s
    "bootstrap": 2000,      # auto: bootstrap resamples
    "min_blocks": 8,        # auto: fewer validation blocks than this decide nothing: direct is kept
    "architecture_id": None,  # the student's (every candidate's): None the teacher's; see make_student
}


def variant_name(frozen: int | str) -> str:
    """``"direct"`` or ``"t<l>"`` (``t0``, ``t4``, ``t8``): how tables and cards name a variant."""
    return DIRECT if frozen == DIRECT else f"t{frozen}"


@dataclass
class Student:
    """Everything fixed about the student: its robot's profile, cost, channels, window, the
    training recipe (``opts``, see :data:`TRANSFER_OPTIONS`), epochs and seed (:func:`make_student`)."""

    profile: RobotProfile
    cost: str
    channels: list[str]
    window: int
    resolution: float
    scales: dict[str, float]
    opts: dict
    epochs: int
    seed: int
    architecture_id: str = ARCHITECTURE_ID   # the student's, which every candidate shares
    heading: dict | None = None              # a heading-aware teacher's design (HEADING_FIELDS)

    @property
    def robot(self) -> str:
        return self.profile.name

    def samples(self, runs: Sequence[Run], *, for_training: bool = True) -> SampleSet:
        return extract_samples(runs, channels=self.channels, window=self.window, cost=self.cost,
                               max_unknown_fraction=self.opts["max_unknown_fraction"],
                               average_cells=self.opts["average_cells"] and for_training, scales=self.scales,
                               per_heading=self.architecture_id == FOURIER_ID)

    @property
    def augmentation(self) -> str | None:
        """The symmetry group of the recipe's augmentation for the student's map-frame windows."""
        return resolve_augmentation(self.opts["augmentation"], self.profile, "map")

    def train_options(self) -> dict:
        """``costmodel.train`` options of the direct model: the student's recipe."""
        return {key: self.opts[key] for key in RECIPE_KEYS if key not in ("window", "name", "val_fraction")}


def network_kind(architecture_id: str) -> str:
    """The architecture of the network ``architecture_id`` is built on: a ``terrex-residual-v1``
    model's is a ``terrex-cnn-v1`` network (over its linear part). Transfer keeps the network kind."""
    return ARCHITECTURE_ID if architecture_id == RESIDUAL_ID else architecture_id


def make_student(teacher: TrainedModel | None, runs: Sequence[Run], *, robot: str | RobotProfile, cost: str,
                 channels: Sequence[str] | None, epochs: int, seed: int, options: dict) -> Student:
    """Check the arguments of :func:`costmodel.transfer` and fix the student's description
    (``robot``: a built-in robot's name or a profile; ``teacher`` None: for a direct model only).
    ``options["architecture_id"]``: the student's architecture, default the teacher's
    (``terrex-cnn-v1`` without a teacher); it must be built on the teacher's kind of network
    (:func:`network_kind`): ``terrex-cnn-v1`` and ``terrex-residual-v1`` from either of them,
    ``terrex-fourier-v1`` from ``terrex-fourier-v1``."""
    profile = robot_profile(robot)
    opts, channels, window = resolve_recipe(options, TRANSFER_OPTIONS, profile=profile, cost=cost,
                                            channels=channels, what="transfer")
    if not 0.5 <= opts["confidence"] < 1.0:
        raise TerrexError(f"confidence must be in [0.5, 1), got {opts['confidence']!r}")
    if isinstance(epochs, bool) or not isinstance(epochs, int) or epochs < 1:
        raise TerrexError(f"epochs must be a positive integer, got {epochs!r}")
    if not runs:
        raise TerrexError("transfer needs at least one student run")
    if teacher is not None and teacher.window_frame != "map":
        raise TerrexError(f"teacher {teacher.name!r} has robot-frame windows; transfer supports map-frame teachers only")
    resolution = check_runs(runs, profile.name, "student")
    if teacher is not None and not same_grid(resolution, teacher.resolution):
        raise TerrexError(f"the student's maps have {resolution:g} m cells, the teacher {teacher.name!r} was trained "
                          f"on {teacher.resolution:g} m cells; resample the runs to the teacher's grid")
    for run in runs:
        missing = [name for name in channels if name not in run.map.layers]
        if missing:
            raise TerrexError(f"student run {run.source} has no map layer(s) {', '.join(missing)} "
                              f"(it has {', '.join(run.map.channels)}); pass --channels to choose others")
    teacher_scales = teacher.scales if teacher is not None else {}
    scales = {name: teacher_scales.get(name, DEFAULT_SCALES.get(name, 1.0)) for name in channels if name != "elevation"}
    teacher_kind = teacher.card["architecture"]["id"] if teacher is not None else ARCHITECTURE_ID
    kind, heading = opts["architecture_id"] or teacher_kind, None
    if kind not in ARCHITECTURE_IDS:
        raise TerrexError(f"unknown architecture {kind!r} (known: {', '.join(ARCHITECTURE_IDS)})")
    if teacher is not None and network_kind(kind) != network_kind(teacher_kind):
        raise TerrexError(f"teacher {teacher.name!r} is {teacher_kind}: its network cannot become a {kind} "
                          f"student's (transfer keeps the network: {ARCHITECTURE_ID} and {RESIDUAL_ID} students "
                          f"from either of them, {FOURIER_ID} from {FOURIER_ID})")
    if teacher is not None and kind == FOURIER_ID:
        architecture = teacher.network.architecture
        assert isinstance(architecture, FourierArchitecture)
        # the direct student's design as the teacher's: its card fields beyond the widths (harmonics,
        # reach and, with a relief readout, all three of its fields: to_dict holds them only then)
        design = architecture.to_dict()
        kind, heading = FOURIER_ID, {name: design[name] for name in HEADING_FIELDS if name in design}
        # the student's footprint window widened by the teacher's reach (the readout's cells)
        # (the robot's footprint window itself, as the service pins it, means the widened one)
        window = check_window(opts["window"] if opts["window"] not in (None, profile.window)
                              else max(profile.window, MIN_WINDOW) + 2 * architecture.reach)
        if window < architecture.min_window():
            raise TerrexError(f"teacher {teacher.name!r} is {FOURIER_ID} with reach {architecture.reach}: the "
                              f"student's window must be at least {architecture.min_window()} cells, got {window}")
    if teacher is None and kind == FOURIER_ID:
        # a direct heading-aware model's window, as its training widens it (the robot's design;
        # costmodel.learn.architectures.plan_network), so the student's samples are the training's
        design_window, _ = heading_design(profile)
        window = check_window(design_window if opts["window"] in (None, profile.window) else opts["window"])
    return Student(profile=profile, cost=cost, channels=channels, window=window, resolution=resolution, scales=scales,
                   opts=opts, epochs=epochs, seed=seed, architecture_id=kind, heading=heading)


def sample_shortage(student: Student, runs: Sequence[Run]) -> str | None:
    """Why ``runs`` cannot train a candidate of ``student`` (fewer than two usable samples in its
    window: the reason, with the poses dropped by kind), or None when they can."""
    samples = student.samples(runs)
    return None if len(samples) >= 2 else str(no_training_samples(len(runs), samples.dropped, "student run(s)"))


def _transfer_fixed(teacher: TrainedModel, student: Student, runs: list[Run], val_runs: list[Run], frozen: int,
                    progress: Progress | None, name: str) -> TrainedModel:
    """The teacher retrained on ``runs`` with layers 1..``frozen`` frozen, with the student's
    recipe: early stopping on ``val_runs`` and the fall-back toward the constant decided on them
    (without validation runs: all epochs, no fall-back)."""
    opts = student.opts
    train_samples = student.samples(runs)
    if len(train_samples) < 2:
        raise no_training_samples(len(runs), train_samples.dropped, "student run(s)")
    val_samples = student.samples(val_runs) if val_runs else None
    network = student_network(teacher, feature_channels(student.channels), common_c_max(runs + val_runs))
    network.freeze_first(frozen)
    shift = calibrate_output(network, train_samples, opts["loss"])
    started = time.perf_counter()
    augmentation = student.augmentation
    history = fit(network, train_samples, val_samples, epochs=student.epochs, lr=opts["lr"],
                  batch_size=opts["batch_size"], seed=student.seed, frozen_layers=frozen, progress=progress,
                  weight_decay=opts["weight_decay"], loss=opts["loss"], patience=opts["patience"],
                  augmentation=augmentation)
    fallback = (fall_back(network, train_samples, val_samples, opts["fallback"]) if opts["fallback"]
                else {"rule": None, "used": False, "alpha": 1.0, "reason": "off"})
    seconds = time.perf_counter() - started
    adapter = ({"from": list(network.adapter_from), "to": list(network.features)}
               if network.adapter is not None else None)
    card = make_card(
        network, name=name, robot=student.robot, channels=student.channels, window=student.window,
        resolution=student.resolution, cost_method=student.cost,
        max_unknown_fraction=opts["max_unknown_fraction"], scales=student.scales,
        lineage={"teacher": teacher_reference(teacher), "adapter": adapter, "frozen_layers": frozen,
                 "output_shift": shift},
        datasets=card_datasets(runs, val_runs),
        headings=teacher.headings if student.architecture_id == FOURIER_ID else None,
        metrics=card_metrics(network, train_samples, val_samples), learning_curve=learning_curve(history),
        training={"epochs": student.epochs, "lr": opts["lr"], "batch_size": opts["batch_size"],
                  "seed": student.seed, "average_cells": opts["average_cells"],
                  "weight_decay": opts["weight_decay"], "loss": opts["loss"], "patience": opts["patience"],
                  "augmentation": augmentation, "epochs_run": len(history),
                  "best_epoch": best_epoch(history) if opts["patience"] else None, "fallback": fallback,
                  "samples": {"train": len(train_samples), "val": len(val_samples) if val_samples else 0},
                  "dropped": {"train": train_samples.dropped, "val": val_samples.dropped if val_samples else None},
                  "seconds": round(seconds, 3)})
    return model_of(network, card)


def _train_direct(student: Student, runs: list[Run], val_runs: list[Run], progress: Progress | None,
                  name: str) -> TrainedModel:
    """The student's model trained directly (``costmodel.train``) with the same recipe, on the
    same fit and validation runs, in the map frame like the transferred variants, of the
    teacher's architecture (a heading-aware teacher's harmonics and reach)."""
    return train(runs, robot=student.profile, cost=student.cost, channels=student.channels, epochs=student.epochs,
                 seed=student.seed, val_runs=list(val_runs), progress=progress, window=student.window, name=name,
                 window_frame="map", architecture_id=student.architecture_id, architecture=student.heading,
                 **student.train_options())


def train_variant(teacher: TrainedModel | None, student: Student, variant: str, runs: list[Run], val_runs: list[Run],
                  progress: Progress | None, name: str) -> TrainedModel:
    """``"direct"``, ``"t0"``, ``"t4"`` or ``"t8"`` trained on ``runs`` (validated on ``val_runs``).
    A ``terrex-residual-v1`` student's transfer: the linear part (over the student's footprint)
    fitted by least squares on ``runs``' ``student.cost``, as a direct residual training fits it,
    and the teacher's network transferred on the shifted residual of ``runs`` and ``val_runs``
    (``costmodel.learn.residual.over_linear_fit``); the lineage says so."""
    if variant == DIRECT:
        return _train_direct(student, runs, val_runs, progress, name)
    if teacher is None:
        raise TerrexError(f"variant {variant} needs a teacher")
    frozen = int(variant[1:])
    if student.architecture_id != RESIDUAL_ID:
        return _transfer_fixed(teacher, student, runs, val_runs, frozen, progress, name)
    model = over_linear_fit(runs, val_runs, cost=student.cost, footprint=student.profile.footprint,
                            train_network=lambda shifted, shifted_val: _network_model(_transfer_fixed(
                                teacher, student, shifted, shifted_val or [], frozen, progress, name)))
    card = model.card
    card["lineage"]["linear"] = {"refit": True, "on": "the student's fit runs", "cost_method": student.cost,
                                 "footprint": list(student.profile.footprint)}
    return type(model)(model.network, card)


def _network_model(model: TrainedModel) -> CostModel:
    """A residual student's transferred network as the ``CostModel`` it is (its teacher's kind)."""
    if not isinstance(model, CostModel):
        raise TerrexError(f"a {RESIDUAL_ID} student's network is {ARCHITECTURE_ID}, not {type(model).__name__}")
    return model
