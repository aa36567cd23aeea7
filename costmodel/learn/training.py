"""Training a cost model (thesis §5.2 with the recipe of docs/model.md): :func:`train`, runs →
a :class:`~costmodel.model.cost_model.CostModel` with a complete card.

The parts, one module each: the loop (``costmodel.learn.fit``), the runs it takes and their
validation split (``costmodel.learn.splits``), the metrics (``costmodel.learn.metrics``), the
fall-back toward the constant (``costmodel.learn.fallback``), the card's blocks
(``costmodel.learn.cards``) and evaluation (``costmodel.learn.evaluation``); ensembles of
trainings: ``costmodel.learn.ensembles``. The recipe's defaults are ``costmodel.learn.recipe``'s.

**The robot is a value.** ``robot`` is a built-in robot's name or a
:class:`~costmodel.core.robots.RobotProfile` (a custom robot: a profile file, the service's
stored profile), passed on to every part that needs it — nothing is registered in the
process, so trainings of custom robots run in worker processes and on a cluster alike.

**A network architecture** plugs in here: :func:`train` builds the network
(``costmodel.learn.architectures``: ``terrex-cnn-v1`` or the heading-aware ``terrex-fourier-v1``,
fit at each pose's yaw) and its card
(``costmodel.model.artifact.make_card``); everything after it — the loop, scoring
(``costmodel.model.costmaps.score``), artifacts — takes the network and card as they are.

Determinism: for a seed, the network's initialisation, the split of runs into training and
validation, the order of batches and dropout are fixed, so training on the CPU repeats
bit for bit (with the same torch build and thread count).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from costmodel.core.errors import TerrexError, no_training_samples
from costmodel.core.resample import runs_at_resolution, same_grid
from costmodel.core.robots import RobotProfile, check_frame, robot_profile
from costmodel.core.run import COST_METHODS, Run
from costmodel.core.traversability import TRAVERSABLE, with_label
from costmodel.learn.architectures import plan_network
from costmodel.learn.augment import check_group
from costmodel.learn.classify import CLASSIFIER_OPTIONS, PROBABILITY_CEILING, calibrate, classifier_architecture
from costmodel.learn.cards import card_datasets, card_metrics, card_training
from costmodel.learn.fallback import fall_back
from costmodel.learn.fit import best_epoch, fit, learning_curve
from costmodel.learn.recipe import AUTO, DEFAULT_RECIPE, TRAIN_OPTIONS, Progress, fallback_for, stop_smoothing_for
from costmodel.learn.residual import train_residual
from costmodel.learn.splits import check_runs, common_c_max, matched_on, validation_split
from costmodel.learn.targets import clip_targets
from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.coverage import feature_range
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.network import ARCHITECTURE_ID, TrunkNet, check_window
from costmodel.model.residual import ResidualModel
from costmodel.model.samples import SampleSet, extract_samples

# what a training builds: a terrex-cnn-v1 model, a heading-aware terrex-fourier-v1 one, or a
# terrex-cnn-v1 network over a heading-aware linear fit (terrex-residual-v1, costmodel.learn.residual)
TrainedModel = CostModel | HeadingModel | ResidualModel


def resolve_recipe(options: dict, known: dict, *, profile: RobotProfile, cost: str, channels: Sequence[str] | None,
                   what: str) -> tuple[dict, list[str], int]:
    """``(options over the defaults in known, channels, window)`` for a training of the robot of
    ``profile`` for ``cost``: channels default to the robot's, the window to ``options["window"]`` or the
    robot's, an ``"auto"`` fall-back and early-stopping window to the robot's for the cost
    (``fallback_for``, ``stop_smoothing_for``); a clear error for an unknown option, cost method, channel or window. ``what``
    names the caller's options in the error."""
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise TerrexError(f"unknown {what} option(s) {', '.join(unknown)} (known: {', '.join(known)})")
    opts = {**known, **options}
    if cost not in COST_METHODS:
        raise TerrexError(f"unknown cost method {cost!r} (known: {', '.join(COST_METHODS)})")
    channels = list(channels) if channels is not None else list(profile.channels)
    feature_channels(channels)
    window = check_window(opts["window"] if opts["window"] is not None else profile.window)
    if "fallback" in opts:
        opts["fallback"] = fallback_for(opts["fallback"], profile.name, cost)
    if "stop_smoothing" in opts:
        opts["stop_smoothing"] = stop_smoothing_for(opts["stop_smoothing"], profile.name, cost)
    return opts, channels, window


def resolve_augmentation(value: str | None, profile: RobotProfile, frame: str = "map") -> str | None:
    """The augmentation group of an ``augmentation`` option: ``"auto"`` is the window's
    symmetries for a left-right symmetric robot (``"dihedral"`` for map-frame windows, the
    left-right mirror ``"mirror_y"`` for robot-frame ones, whose x runs along the heading) and
    none for an asymmetric one; anything else is checked and kept."""
    if value == AUTO:
        if not profile.mirror_symmetric:
            return None
        return "dihedral" if frame == "map" else "mirror_y"
    return check_group(value)


def train(runs: list[Run], *, robot: str | RobotProfile, cost: str, channels: list[str] | None = None, epochs: int | None = None,
          seed: int = 0, val_runs: list[Run] | None = None, progress: Progress | None = None,
          **options) -> TrainedModel:
    """Train a cost model for ``robot`` (a built-in robot's name or a custom robot's
    :class:`~costmodel.core.robots.RobotProfile`) directly on ``runs`` (thesis §5.2) with the
    recipe :data:`~costmodel.learn.recipe.DEFAULT_RECIPE` (``options`` override its fields;
    ``epochs`` default: its ``epochs``).

    ``channels``: map layers to read (default: the robot's); ``val_runs``: validation runs
    (default: a seeded ``val_fraction`` of the runs' terrains,
    :func:`~costmodel.learn.splits.validation_split`).
    The validation runs stop training early (``patience``) and decide the fall-back toward the
    constant (``fallback``, :func:`~costmodel.learn.fallback.fall_back`); without validation runs all epochs run and the
    network is kept. ``options``: the fields of :class:`Recipe` but ``epochs`` — ``lr``,
    ``batch_size``, ``weight_decay``, ``loss``, ``patience``, ``augmentation``, ``fallback``,
    ``val_fraction``, ``val_split``, ``target_clip``, ``average_cells``, ``max_unknown_fraction``, ``window``, ``window_frame``
    and ``window_ahead`` (the robot's by default; robot-frame samples take each pose's yaw,
    ``costmodel.model.oriented``), ``name``,
    ``architecture`` (widths and dropout; the output ceiling ``c_max`` is the runs' own).
    ``progress`` gets one dict per epoch (see :func:`~costmodel.learn.fit.fit`).
    ``cost="traversable"`` trains the traversability classifier (``costmodel.learn.classify``):
    P(not traversable), BCE (``positive_weight``), calibrated on the validation runs
    (``calibration``, ``calibrate_on``; ``calibration_scope`` "ensemble" is for an ensemble's
    members, ``costmodel.learn.ensembles``); a ``terrex-cnn-v1`` network
    whatever the robot's default architecture, or the heading-aware ``terrex-fourier-v1`` where
    ``architecture_id`` names it (P per heading) or the robot's classifier default is it
    (``costmodel.learn.classify.CLASSIFIER_ARCHITECTURES``: the Pioneer's).
    """
    profile = robot_profile(robot)
    classifier = cost == TRAVERSABLE
    if classifier:
        # P(not traversable): BCE, no fall-back, outputs in (0, 1) (costmodel.learn.classify)
        options = {**options, **CLASSIFIER_OPTIONS}
    opts, channels, window = resolve_recipe(options, TRAIN_OPTIONS, profile=profile, cost=cost, channels=channels,
                                            what="training")
    epochs = DEFAULT_RECIPE.epochs if epochs is None else epochs
    frame = opts["window_frame"] or profile.window_frame
    ahead = opts["window_ahead"] if opts["window_ahead"] is not None else (
        profile.window_ahead if frame == "robot" else 0)
    check_frame(frame, ahead, window)
    augmentation = resolve_augmentation(opts["augmentation"], profile, frame)
    if not runs:
        raise TerrexError("training needs at least one run")
    # runs at another resolution than the robot's are resampled to it (costmodel.core.resample)
    runs = runs_at_resolution(runs, profile.resolution)
    val_runs = runs_at_resolution(val_runs, profile.resolution) if val_runs else val_runs
    if classifier:
        runs = [with_label(run) for run in runs]
        val_runs = None if val_runs is None else [with_label(run) for run in val_runs]
    c_max = PROBABILITY_CEILING if classifier else common_c_max(list(runs) + list(val_runs or []))
    named = opts["architecture_id"] or ((classifier_architecture(profile.name) or ARCHITECTURE_ID) if classifier
                                        else None)
    plan = plan_network(named, opts["architecture"],
                        profile=profile, cost=cost, window=opts["window"], frame=frame, ahead=ahead, c_max=c_max)
    if plan.kind == RESIDUAL_ID:
        if classifier:
            raise TerrexError(f"{RESIDUAL_ID} is a cost regressor; the traversability classifier is "
                              f"{ARCHITECTURE_ID} or terrex-fourier-v1")
        return train_residual(runs, val_runs, profile=profile, cost=cost, train_network=train, robot=profile,
                              channels=channels, epochs=epochs, seed=seed, progress=progress,
                              **{key: value for key, value in options.items() if key != "architecture_id"})
    window = plan.window
    split = "given"
    if val_runs is None:
        runs, val_runs, split = validation_split(runs, opts["val_fraction"], seed, matched_on(opts["val_split"], cost))
    resolution = check_runs(runs, profile.name, "training")
    if val_runs and not same_grid(check_runs(val_runs, profile.name, "validation"), resolution):
        raise TerrexError("validation runs are on another map resolution than the training runs")

    def samples_of(some: Sequence[Run], average_cells: bool = opts["average_cells"]) -> SampleSet:
        return extract_samples(some, channels=channels, window=window, cost=cost,
                               max_unknown_fraction=opts["max_unknown_fraction"],
                               average_cells=average_cells, frame=frame, ahead=ahead,
                               per_heading=plan.kind == FOURIER_ID)

    train_samples = samples_of(runs)
    if len(train_samples) < 2:
        raise no_training_samples(len(runs), train_samples.dropped)
    val_samples = samples_of(val_runs) if val_runs else None

    # the fit's targets (clipped with target_clip); the fall-back and the card keep the measured costs
    fit_samples, ceiling = clip_targets(train_samples, opts["target_clip"])
    level = float(train_samples.costs.mean())
    # (a classifier's base rate kept off 0, whose log-cost is -inf)
    network = plan.build(feature_channels(channels), max(level, 1e-3) if classifier else level, seed)
    started = time.perf_counter()
    history = fit(network, fit_samples, val_samples, epochs=epochs, lr=opts["lr"],
                  batch_size=opts["batch_size"], seed=seed, progress=progress, weight_decay=opts["weight_decay"],
                  loss=opts["loss"], patience=opts["patience"], augmentation=augmentation,
                  positive_weight=opts["positive_weight"], average_epochs=opts["average_epochs"],
                  lr_plateau=opts["lr_plateau"], stop_smoothing=opts["stop_smoothing"])
    fallback = (fall_back(network, train_samples, val_samples, opts["fallback"]) if opts["fallback"]
                else {"rule": None, "used": False, "alpha": 1.0, "reason": "off",
                      "level": float(train_samples.costs.mean())})
    calibration = {}
    if classifier:
        on = (samples_of(val_runs, average_cells=False) if val_runs and opts["calibrate_on"] == "poses"
              else val_samples)
        calibration = {"calibration": calibrate(network, on, opts["calibration"], opts["calibrate_on"],
                                                opts["calibration_scope"]),
                       "positive_weight": opts["positive_weight"]}
    seconds = time.perf_counter() - started
    metrics = card_metrics(network, train_samples, val_samples, classifier)
    datasets = card_datasets(runs, val_runs or [])
    card = make_card(
        network, name=opts["name"] or f"{profile.name}-{cost}", robot=profile.name, channels=channels, window=window,
        resolution=resolution, cost_method=cost, max_unknown_fraction=opts["max_unknown_fraction"],
        window_frame=frame, window_ahead=ahead, datasets=datasets, metrics=metrics,
        learning_curve=learning_curve(history),
        training=card_training(
            epochs=epochs, seed=seed, opts=opts, train_samples=train_samples, val_samples=val_samples,
            seconds=seconds, val_fraction=opts["val_fraction"], weight_decay=opts["weight_decay"],
            loss=opts["loss"], patience=opts["patience"], augmentation=augmentation, validation_split=split,
            average_epochs=opts["average_epochs"], lr_plateau=opts["lr_plateau"], stop_smoothing=opts["stop_smoothing"],
            target_clip=None if ceiling is None else {"quantile": opts["target_clip"], "ceiling": ceiling},
            epochs_run=len(history), best_epoch=best_epoch(history, opts["stop_smoothing"]) if opts["patience"] else None,
            fallback=fallback, feature_range=feature_range(train_samples), **calibration))
    return model_of(network, card)


def model_of(network: TrunkNet, card: dict) -> TrainedModel:
    """The model of a trained single ``network`` and its card: a ``HeadingModel`` for a
    ``terrex-fourier-v1`` network, a ``ResidualModel`` for a ``terrex-residual-v1`` card, a
    ``CostModel`` for a ``terrex-cnn-v1`` one."""
    if card["architecture"]["id"] == RESIDUAL_ID:
        return ResidualModel(network, card)
    if card["architecture"]["id"] == FOURIER_ID:
        return HeadingModel(network, card)
    return CostModel(network, card)


def train_cost_model(runs: list[Run], *, what: str, **kwargs) -> CostModel:
    """:func:`train` of a ``terrex-cnn-v1`` network whatever the robot's default architecture:
    what ``what`` (ensemble members, transfers' direct models) are built of. A clear error when
    ``kwargs`` name another architecture."""
    named = kwargs.pop("architecture_id", None)
    if named not in (None, ARCHITECTURE_ID):
        raise TerrexError(f"{what} are built of {ARCHITECTURE_ID} networks, not {named}")
    model = train(runs, architecture_id=ARCHITECTURE_ID, **kwargs)
    if not isinstance(model, CostModel):
        raise TerrexError(f"{what}: training built a {type(model).__name__}, not a CostModel")
    return model
