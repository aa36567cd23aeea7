"""Job bodies: a training or transfer request (its options default to the recipe's), and the job."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, model_validator

from app.jobs import JobRecord
from app.service.schemas.common import Alias, CostMethod, LayerName, Name, Positive, Ref, Sha256, Strict, record_schema
from costmodel.learn.recipe import AUTO, DEFAULT_RECIPE, FALLBACKS, LOSSES


MAX_ENSEMBLE = 16   # members a job may train (each is a whole training)
# recipe options that a transfer takes too (costmodel.learn.transfer.TRANSFER_OPTIONS)
TRANSFER_RECIPE = ("lr", "batch_size", "val_fraction", "average_cells")
TRAIN_RECIPE = ("lr", "batch_size", "weight_decay", "loss", "patience", "augmentation", "fallback", "val_fraction",
                "average_cells")


class JobIn(Strict):
    """Train a model for a robot from datasets, or transfer a teacher model to it. The
    training options default to ``costmodel.learn.recipe.DEFAULT_RECIPE`` (docs/model.md, "The
    recipe"), as ``terrex train``'s do."""

    kind: Literal["train", "transfer"]
    robot: Name
    cost: CostMethod | None = Field(None, description="cost method; default: the robot's default_cost")
    datasets: Annotated[list[Sha256], Field(min_length=1, max_length=1000)]
    val_datasets: Annotated[list[Sha256], Field(max_length=1000)] = Field(
        default_factory=list, description="validation runs (train only; default: val_fraction of the terrains)")
    channels: Annotated[list[LayerName], Field(min_length=1, max_length=16)] | None = None
    teacher: Ref | None = Field(None, description="transfer: the teacher model")
    frozen: Literal[0, 4, 8, "auto"] = "auto"
    epochs: Annotated[int, Field(ge=1, le=5000)] = Field(
        DEFAULT_RECIPE.epochs, description="the most epochs (early stopping usually ends sooner)")
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    ensemble: Annotated[int, Field(ge=1, le=MAX_ENSEMBLE)] = Field(
        1, description="train: members of an ensemble (seeds seed..seed+M-1; 2 or more give σ); 1: one network")
    lr: Positive = Field(DEFAULT_RECIPE.lr, description="Adam(W) learning rate")
    batch_size: Annotated[int, Field(ge=1, le=65536)] = DEFAULT_RECIPE.batch_size
    weight_decay: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        DEFAULT_RECIPE.weight_decay, description="train: AdamW weight decay (0: Adam)")
    loss: Literal[LOSSES] = Field(DEFAULT_RECIPE.loss, description="train: training loss")  # type: ignore[valid-type]  # a Literal of a tuple constant, valid at run time
    patience: Annotated[int, Field(ge=0, le=5000)] = Field(
        DEFAULT_RECIPE.patience or 0, description="train: epochs without a better validation RMSE before stopping "
                                                  "(the best epoch kept); 0: every epoch")
    augmentation: bool = Field(DEFAULT_RECIPE.augmentation is not None,
                               description="train: mirrored/rotated windows (the robot's symmetries)")
    fallback: Literal[(*FALLBACKS, AUTO, "none")] = Field(  # type: ignore[valid-type]  # a Literal of a tuple constant, valid at run time
        DEFAULT_RECIPE.fallback or "none", description="train: toward the constant when the validation terrains "
                                                       "say so; auto: the robot's for the cost")
    val_fraction: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = Field(
        DEFAULT_RECIPE.val_fraction, description="share of the terrains held out for validation")
    average_cells: bool = Field(DEFAULT_RECIPE.average_cells, description="one sample per visited cell")
    name: Name | None = Field(None, description="model name to register the result under; default: the robot")
    alias: Alias | None = Field(None, description="alias to point at the result when the job succeeds")

    @model_validator(mode="after")
    def _teacher(self) -> "JobIn":
        if (self.kind == "transfer") != (self.teacher is not None):
            raise ValueError("a transfer job needs a teacher; a train job takes none")
        if self.kind == "transfer" and self.val_datasets:
            raise ValueError("val_datasets apply to train jobs (transfer splits the student's runs itself)")
        if self.kind == "transfer":
            given = sorted((self.model_fields_set & set(TRAIN_RECIPE)) - set(TRANSFER_RECIPE))
            if given or self.ensemble != 1:
                raise ValueError(f"{(given or ['ensemble'])[0]} applies to train jobs, not transfer")
        if self.ensemble > 1 and self.val_datasets:
            raise ValueError("ensemble members draw their own validation terrains: give no val_datasets")
        return self

    def recipe(self) -> dict[str, Any]:
        """The options ``costmodel.train`` (or ``costmodel.transfer``) takes from this request."""
        options = {key: getattr(self, key) for key in (TRAIN_RECIPE if self.kind == "train" else TRANSFER_RECIPE)}
        if self.kind == "train":
            options["patience"] = options["patience"] or None
            options["augmentation"] = DEFAULT_RECIPE.augmentation if options["augmentation"] else None
            options["fallback"] = None if options["fallback"] == "none" else options["fallback"]
        return options


class JobOut(record_schema(JobRecord, "JobRecordOut", spec=dict[str, Any])):  # type: ignore[misc]  # a base class built at run time
    links: dict[str, str]  # the job's fields are app.jobs.JobRecord's


class JobList(BaseModel):
    jobs: list[JobOut]
