"""The one training recipe: every default of a training (and of a transfer's fits), torch-free so
that the CLI's options and the service's job schemas are derived from it without importing torch.

``costmodel.train`` and ``terrex train`` read :data:`DEFAULT_RECIPE`; the protocols reproducing
the thesis's tables read :data:`THESIS_RECIPE`. docs/model.md "The recipe" says how each default
was chosen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

from costmodel.model.samples import DEFAULT_MAX_UNKNOWN_FRACTION

Progress = Callable[[dict], None]
# the networks a training builds (costmodel.learn.architectures): the thesis CNN, the
# heading-aware one (costmodel.model.network.ARCHITECTURE_ID, costmodel.model.fourier.FOURIER_ID)
# and the thesis CNN over a heading-aware linear fit (costmodel.model.linear_head.RESIDUAL_ID)
ARCHITECTURE_IDS = ("terrex-cnn-v1", "terrex-fourier-v1", "terrex-residual-v1")
# (robot, cost method) → the architecture its trainings build when none is named (others:
# terrex-cnn-v1); the heading-aware one where leave-terrain-out cross-validation on simulated
# training terrain does not measure it worse (docs/model.md, "The heading-aware regressor": which
# data informed it; pioneer3at was not cross-validated, spot's angle and scarab2's difference
# cost measured worse), and for spot's angle the thesis CNN over a heading-aware linear fit
DEFAULT_ARCHITECTURES: dict[tuple[str, str], str] = {
    ("scarab2", "velocity"): "terrex-fourier-v1",
    ("scarab2", "slope"): "terrex-fourier-v1",
    # by bench/floor_curve.py's inner cross-validation, two seeds (docs/model.md, "The residual
    # regressor": floor_gap 0.329 / 0.398 against terrex-cnn-v1's 0.352 / 0.469)
    ("spot", "angle"): "terrex-residual-v1",
}
# (robot, cost method) → the fall-back its trainings use when the recipe's is "auto" (others:
# "shrink"); by bench/floor_curve.py's inner cross-validation on bench/paths.py's training
# terrain (docs/model.md, "The floor", rounds 9-10): the shrink lowers the rare stalls that
# scarab2 velocity's RMSE is made of, so its networks are kept unless the constant beats them
DEFAULT_FALLBACKS: dict[tuple[str, str], str] = {
    ("scarab2", "velocity"): "constant",
}
# (robot, cost method) → the trailing window (epochs) its early stopping reads when the recipe's
# stop_smoothing is "auto" (others: 1, each epoch's own validation RMSE); by bench/floor_curve.py's
# inner cross-validation (docs/model.md, "The floor", round 11): scarab2 velocity's validation RMSE
# on a few terrains jumps from epoch to epoch, and single early epochs were kept by chance
DEFAULT_STOP_SMOOTHING: dict[tuple[str, str], int] = {
    ("scarab2", "velocity"): 10,
}
# huber: squared below HUBER_DELTA cost units, linear above (a stall's outlier weighs less than under
# mse); student_t: the negative log-likelihood of a Student-t of STUDENT_T_DOF degrees of freedom
# around the prediction, its scale learned with the network (heavy-tailed noise, docs/model.md "The
# floor", round 12); bce: the traversability classifier's (costmodel.learn.classify)
LOSSES = ("mape", "mse", "huber", "student_t", "bce")
HUBER_DELTA = 1.0
STUDENT_T_DOF = 4.0
# the learning rate's cut after more than ``lr_plateau`` epochs without a lower validation RMSE
LR_PLATEAU_FACTOR = 0.3
CALIBRATIONS = ("platt", "temperature")   # z/T + b, or z/T alone (costmodel.learn.classify)
# "samples": the validation samples as the recipe extracts them (cell means with average_cells);
# "poses": every validation pose with its own 0/1 label
CALIBRATION_SAMPLES = ("samples", "poses")
# an ensemble's members each calibrated on their own validation terrains, or one map fitted on
# their pooled validation poses and folded into each (costmodel.learn.pooled_calibration)
CALIBRATION_SCOPES = ("member", "ensemble")
# "random": the validation terrains a seeded draw; "matched": of a few seeded draws, the one whose
# mean training target is closest to all the runs' (costmodel.learn.splits.validation_split)
VAL_SPLITS = ("random", "matched")
AUTO = "auto"
FALLBACKS = ("constant", "shrink")


def fallback_for(value: str | None, robot: str, cost: str) -> str | None:
    """The fall-back rule of a ``fallback`` option for ``robot``'s ``cost``: ``"auto"`` is
    :data:`DEFAULT_FALLBACKS`' (``"shrink"`` where it names none); anything else is kept."""
    return DEFAULT_FALLBACKS.get((robot, cost), "shrink") if value == AUTO else value


def stop_smoothing_for(value: int | str, robot: str, cost: str) -> int | str:
    """The early-stopping window of a ``stop_smoothing`` option for ``robot``'s ``cost``: ``"auto"``
    is :data:`DEFAULT_STOP_SMOOTHING`'s (1 where it names none); anything else is kept."""
    return DEFAULT_STOP_SMOOTHING.get((robot, cost), 1) if value == AUTO else value


@dataclass(frozen=True)
class Recipe:
    """Every default of a training, in one place (docs/model.md "The recipe" says how each
    was chosen). :data:`DEFAULT_RECIPE` is what ``costmodel.train``, ``terrex train`` and the
    service's training jobs use; :data:`THESIS_RECIPE` the thesis's (fixed epochs, MAPE, no
    regularisation), which the protocols reproducing its tables keep."""

    epochs: int = 300                 # the most epochs (early stopping usually ends sooner)
    lr: float = 1e-3                  # Adam(W) learning rate
    batch_size: int = 256
    weight_decay: float = 1e-4        # AdamW's decoupled weight decay (0: plain Adam)
    loss: str = "mse"                 # "mse", "huber" (HUBER_DELTA), "student_t" (STUDENT_T_DOF) or "mape" (Eq. 11)
    patience: int | None = 20         # epochs without a lower validation RMSE before stopping (the best
                                      # epoch's weights are restored); None: train all epochs
    average_epochs: float | None = None  # an exponential moving average of the weights over about this many
                                      # epochs is what is validated, stopped on and kept; None: the weights
    stop_smoothing: int | str = AUTO  # early stopping reads the mean validation RMSE of the last this many epochs
                                      # (the weights kept: the epoch ending the best such mean); 1: each epoch's;
                                      # "auto": the robot's for the cost (DEFAULT_STOP_SMOOTHING, else 1)
    lr_plateau: int | None = None     # more epochs than this without a lower validation RMSE cut the learning
                                      # rate to LR_PLATEAU_FACTOR of itself (and again after as many); None: constant
    target_clip: float | None = None  # the fit's training targets above this quantile of themselves set to it (the
                                      # stalls' tail; costmodel.learn.targets); None: the measured costs
    augmentation: str | None = AUTO   # window symmetries (costmodel.learn.augment); "auto": the robot's
    fallback: str | None = AUTO       # "constant": the constant when the validation terrains say the
                                      # network is worse; "shrink": toward it, by validation; None: off;
                                      # "auto": the robot's for the cost (DEFAULT_FALLBACKS, else "shrink")
    val_fraction: float = 0.2         # share of the terrains held out for validation (val_runs None)
    val_split: str = "random"         # how they are drawn: one of VAL_SPLITS
    average_cells: bool = False       # one sample per visited cell (mean cost) instead of per pose
    max_unknown_fraction: float = DEFAULT_MAX_UNKNOWN_FRACTION
    window: int | None = None         # cells; default: the robot's
    window_frame: str | None = None   # "map" or "robot"; default: the robot's
    window_ahead: int | None = None   # cells a robot-frame window looks ahead; default: the robot's
    name: str | None = None           # default: "<robot>-<cost>"
    architecture: dict | None = None  # Architecture widths/dropout; default: Architecture()
    architecture_id: str | None = None  # one of ARCHITECTURE_IDS; None: the robot's for the cost (DEFAULT_ARCHITECTURES)
    # the traversability classifier's only (costmodel.learn.classify): the BCE's weight of the
    # not-traversable term, the calibration map and the validation samples it is fitted on
    positive_weight: float = 1.0
    calibration: str = "platt"         # one of CALIBRATIONS
    calibrate_on: str = "samples"      # one of CALIBRATION_SAMPLES
    calibration_scope: str = "member"  # one of CALIBRATION_SCOPES (a single training: its own)

    def options(self) -> dict:
        """The recipe as ``costmodel.train`` options (everything but ``epochs``)."""
        return {key: value for key, value in asdict(self).items() if key != "epochs"}


DEFAULT_RECIPE = Recipe()
THESIS_RECIPE = replace(DEFAULT_RECIPE, weight_decay=0.0, loss="mape", patience=None, augmentation=None,
                        fallback=None)
TRAIN_OPTIONS = DEFAULT_RECIPE.options()
