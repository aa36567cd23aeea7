"""Request and response bodies (pydantic) of the HTTP API; docs/api.md shows examples.

A response that is a record as it is (a map, a dataset, a model version or an alias of
:mod:`app.store`, a job of :mod:`app.jobs`) is built from the record (:func:`record_schema`):
its fields are declared once, on the record."""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, Literal, get_type_hints

from pydantic import (BaseModel, ConfigDict, Field, FiniteFloat, PlainValidator, WithJsonSchema, create_model,
                      model_validator)

from app.jobs import JobRecord
from app.refs import ALIAS_PATTERN, BUILTIN_PATTERN, NAME_PATTERN
from app.store import AliasRecord, DatasetRecord, MapRecord, ModelRecord, ModelVersionRecord
from costmodel import COST_METHODS
from costmodel.learn.recipe import DEFAULT_RECIPE, FALLBACKS, LOSSES
from planner.objectives import OBJECTIVES

Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$", description="sha256 hex id")]
Name = Annotated[str, Field(pattern=f"^{NAME_PATTERN}$")]
Alias = Annotated[str, Field(pattern=f"^{ALIAS_PATTERN}$")]
Ref = Annotated[str, Field(pattern=f"^{NAME_PATTERN}(@({ALIAS_PATTERN}|[1-9][0-9]{{0,8}}))?$",
                           description="model reference: name, name@version or name@alias",
                           examples=["scarab2@default", "scarab2@3"])]
ModelSource = Annotated[str, Field(
    pattern=f"^({BUILTIN_PATTERN}|{NAME_PATTERN}(@({ALIAS_PATTERN}|[1-9][0-9]{{0,8}}))?)$",
    description="model reference (name, name@version, name@alias) or builtin:geometric (needs robot)",
    examples=["scarab2@default", "builtin:geometric"])]
Heading = Annotated[Literal["min", "all"] | Annotated[int, Field(ge=0, le=4095)], Field(
    description="heading bins of a heading-aware model: min (the least cost over the bins), a bin index k "
                "(heading 360k/K degrees from +x), or all ([K, H, W]: npy only)")]
LayerName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.-]{0,63}$")]
CostMethod = Literal[COST_METHODS]  # type: ignore[valid-type]  # a Literal of a tuple constant, valid at run time
ObjectiveName = Literal[OBJECTIVES]  # type: ignore[valid-type]  # a Literal of a tuple constant, valid at run time
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def record_schema(record: type, name: str, **types: Any) -> type[BaseModel]:
    """The response model ``name`` (its name in the OpenAPI document) of the frozen dataclass
    ``record``: its fields in order, each with its type (or the one ``types`` gives it, such
    as a nested record's schema), its default and its description
    (``app.store.base.described``)."""
    hints = get_type_hints(record)
    fields: dict[str, Any] = {}
    for field in dataclasses.fields(record):
        default: dict[str, Any] = ({"default_factory": field.default_factory}
                                   if field.default_factory is not dataclasses.MISSING
                                   else {"default": ... if field.default is dataclasses.MISSING else field.default})
        fields[field.name] = (types.get(field.name, hints[field.name]),
                              Field(description=field.metadata.get("description"), **default))
    return create_model(name, __module__=__name__, **fields)


# --- maps ------------------------------------------------------------------------------------

class Base64Layer(Strict):
    """A layer as little-endian binary: ``shape`` [H, W] values of ``dtype``, row 0 first."""

    dtype: Literal["float32", "float64"] = "float32"
    shape: Annotated[list[Annotated[int, Field(ge=1, le=65536)]], Field(min_length=2, max_length=2)]
    base64: str


def _nested_rows(value: Any) -> list:
    if not isinstance(value, list):
        raise ValueError("a layer is an array of rows (arrays of numbers or null) or a base64 object")
    return value


# Nested rows pass validation as they are (no copy of a large layer's values here): the
# rows, their values and the declared size are checked by app.service.map_payloads.
NestedRows = Annotated[list, PlainValidator(_nested_rows), WithJsonSchema(
    {"type": "array", "items": {"type": "array", "items": {"anyOf": [{"type": "number"}, {"type": "null"}]}},
     "description": "rows, row 0 at the bottom; null: unknown"})]


class MapIn(Strict):
    """A map in Terrex's native JSON (SPEC §3): row 0 is the bottom row (lowest y), x grows
    along each row; ``null`` is unknown. A layer is nested lists or a base64 object."""

    resolution: Positive = Field(description="cell size in metres", examples=[0.075])
    origin: tuple[FiniteFloat, FiniteFloat] = Field((0.0, 0.0), description="[x, y] of the lower-left map corner, m")
    frame: Annotated[str, Field(min_length=1, max_length=256, pattern=r"^[^\x00-\x1f\x7f]+$",
                                description="frame id (no control characters)")] = "map"
    layers: Annotated[dict[LayerName, Base64Layer | NestedRows], Field(min_length=1, max_length=32)]


class GridMapIn(BaseModel):
    """A ROS ``grid_map_msgs/GridMap`` as rosbridge sends it (``info``, ``layers``, ``data``,
    ``outer_start_index``, ``inner_start_index``); checked by the grid_map importer."""

    model_config = ConfigDict(extra="allow")
    info: dict[str, Any]
    layers: list[str]
    data: list[dict[str, Any]]


class LayerStats(BaseModel):
    min: float | None
    max: float | None
    unknown_fraction: float


MapOut = record_schema(MapRecord, "MapOut", layers=dict[str, LayerStats])


class MapList(BaseModel):
    maps: list[MapOut]


# --- robots ----------------------------------------------------------------------------------

Metres = Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)]
Cells = Annotated[int, Field(ge=0, le=4096)] | Annotated[str, Field(pattern=r"^[0-9]+(\.[0-9]+)?m$",
                                                                       examples=["0.6m"])]


class RobotIn(Strict):
    """A robot profile (PUT replaces it): ``costmodel.io.profiles.profile_from_dict`` checks it
    (a window that does not cover the footprint, a window frame's rules, ...). A built-in
    robot's profile is fixed: a PUT of one may change only its ``default_model``."""

    kind: Annotated[str, Field(min_length=1, max_length=64)] = Field("custom", examples=["hexapod"])
    window: Cells | None = Field(None, description="observation window side: cells, or metres as \"0.6m\"; "
                                                   "default: the fewest cells covering the footprint")
    channels: Annotated[list[LayerName], Field(min_length=1, max_length=16)] = Field(examples=[["elevation", "a", "b"]])
    cost_methods: Annotated[list[CostMethod], Field(min_length=1)]
    default_cost: CostMethod | None = Field(None, description="default: the first of cost_methods")
    footprint: tuple[Metres, Metres] = Field(description="[length, width] in metres (at most 100)")
    mass: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)] | None = Field(
        None, description="kg (only the simulator needs it)")
    resolution: Annotated[float, Field(ge=1e-3, le=10, allow_inf_nan=False)] = Field(
        0.075, description="map cell size the robot's models expect, m (0.001 to 10)")
    window_frame: Literal["map", "robot"] = Field("map", description="map: windows on the map's grid; robot: "
                                                                     "rotated to the heading (K heading bins)")
    window_ahead: Cells = Field(0, description="robot frame: the window's centre this far ahead (cells or \"0.3m\")")
    mirror_symmetric: bool = Field(True, description="left-right symmetric body (mirror augmentation)")
    default_model: Ref | None = Field(None, description="defaults to <robot>@default")

    @model_validator(mode="after")
    def _consistent(self) -> "RobotIn":
        if len(set(self.channels)) != len(self.channels):
            raise ValueError("channels must not repeat")
        if self.default_cost is not None and self.default_cost not in self.cost_methods:
            raise ValueError("default_cost must be one of cost_methods")
        return self


class RobotOut(BaseModel):
    name: str
    kind: str
    window: int = Field(description="cells")
    window_m: float
    channels: list[str]
    cost_methods: list[str]
    default_cost: str
    footprint: list[float]
    mass: float | None
    resolution: float
    window_frame: str = "map"
    window_ahead: int = Field(0, description="cells")
    window_ahead_m: float = 0.0
    mirror_symmetric: bool = True
    builtin: bool = Field(False, description="a robot the cores know (its profile is fixed)")
    default_model: str
    default_model_resolved: str | None = Field(description="name@version the default model is now, or null")
    updated: str


class RobotList(BaseModel):
    robots: list[RobotOut]


# --- models ----------------------------------------------------------------------------------

ModelVersionOut = record_schema(ModelVersionRecord, "ModelVersionOut")
ModelOut = record_schema(ModelRecord, "ModelOut", versions=list[ModelVersionOut])  # type: ignore[valid-type]  # a schema class built at run time


class ModelList(BaseModel):
    models: list[ModelOut]


class AliasIn(Strict):
    version: Annotated[int, Field(ge=1, le=999_999_999)]


AliasOut = record_schema(AliasRecord, "AliasOut")


# --- datasets --------------------------------------------------------------------------------

DatasetOut = record_schema(DatasetRecord, "DatasetOut")


class DatasetList(BaseModel):
    datasets: list[DatasetOut]


# --- costmaps --------------------------------------------------------------------------------

class _MapSource(Strict):
    map_id: Sha256 | None = Field(None, description="a stored map")
    map: MapIn | None = Field(None, description="an inline map (stored, deduplicated by content)")

    def _one_map(self) -> None:
        if (self.map_id is None) == (self.map is None):
            raise ValueError("give exactly one of map_id and map")


class CostmapIn(_MapSource):
    """A map and whose costs: a robot (its default model), a model reference, or both (a
    built-in model needs the robot; a stored model must be that robot's). A map at another
    resolution than the model's is resampled to it; the costmap lies on the model's grid, or
    with ``resample_back`` on the map's."""

    robot: Name | None = None
    model: ModelSource | None = None
    resample_back: bool = Field(False, description="a resampled map's costmap moved back onto the map's grid")
    heading: Heading = "min"

    @model_validator(mode="after")
    def _scorer(self) -> "CostmapIn":
        self._one_map()
        if self.robot is None and self.model is None:
            raise ValueError("give robot, model, or both")
        return self


class CostStats(BaseModel):
    min: float | None
    max: float | None
    mean: float | None
    unknown_fraction: float


class CostmapOut(BaseModel):
    id: str
    map_id: str
    model: str = Field(description="name@version that scored the map")
    robot: str | None
    shape: list[int]
    layers: list[str] = Field(["mean"], description="mean (the cost), and sigma for an ensemble model")
    headings: int = Field(1, description="K, the heading bins (1: the costs do not depend on the heading)")
    heading: str | int = Field("min", description="the heading selection the links ask for")
    resolution: float = Field(description="the costmap's cells, m (the model's when the map was resampled)")
    origin: list[float]
    frame: str
    resampled_from: float | None = Field(None, description="the map's resolution when it was resampled to the "
                                                           "model's, else null")
    on_map_grid: bool = Field(True, description="the costmap lies on the map's grid (false: on the model's)")
    stats: CostStats
    seconds: float = Field(description="time the model took to score the map (when it was computed)")
    cached: bool = Field(description="true when this request found the costmap already computed")
    created: str
    links: dict[str, str]


class CostmapList(BaseModel):
    costmaps: list[CostmapOut]


# --- plans -----------------------------------------------------------------------------------

class Point(Strict):
    x: FiniteFloat = Field(description="m, map frame")
    y: FiniteFloat = Field(description="m, map frame")


class PlanIn(_MapSource):
    """Plan between two world points on a costmap: a stored costmap, or a map with a robot,
    several robots, or a model (the costmap is computed or taken from the cache)."""

    costmap_id: Sha256 | None = None
    robot: Name | None = None
    robots: Annotated[list[Name], Field(min_length=1, max_length=16)] | None = None
    model: ModelSource | None = Field(None, description="with robot or robots: that robot's model (builtin:geometric "
                                                        "for each robot)")
    risk: Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False)] = Field(
        0.0, description="κ: plan on mean + κ·σ (needs a costmap with a sigma layer: an ensemble model)")
    start: Point
    goal: Point
    method: str = Field("astar", max_length=64, examples=["astar", "dijkstra", "ompl:bitstar"])
    objective: ObjectiveName | None = Field(
        None, description="default: cell_sum (SPEC Eq. 2) for grid methods, cost_distance for ompl:* methods")
    connectivity: Literal[4, 8] = 8
    corner_cutting: bool = True
    unknown_cost: Positive | None = Field(None, description="cost of unknown cells (default: impassable)")
    lethal: Positive | None = Field(None, description="cells with cost >= lethal are impassable")
    time_limit: Annotated[float, Field(gt=0, le=60)] | None = Field(None, description="s, OMPL planners")
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] | None = None

    @model_validator(mode="after")
    def _sources(self) -> "PlanIn":
        scorers = [v for v in (self.robot, self.robots, self.model) if v is not None]
        if self.costmap_id is not None:
            if self.map_id is not None or self.map is not None or scorers:
                raise ValueError("with costmap_id give no map, map_id, robot, robots or model")
            return self
        self._one_map()
        if self.robot is not None and self.robots is not None:
            raise ValueError("give robot or robots, not both")
        if not scorers:
            raise ValueError("give robot, robots or model (or a costmap_id)")
        return self


class PlanStats(BaseModel):
    expanded: int
    seconds: float = Field(description="search time, s")
    method: str
    objective: str
    poses: int
    length_m: float


class PlanOut(BaseModel):
    robot: str | None
    model: str | None
    costmap_id: str
    map_id: str
    headings: int = Field(1, description="K heading bins planned on (K > 1: each move costs its direction's bin)")
    risk: float = Field(0.0, description="κ of the objective mean + κ·σ")
    found: bool
    message: str
    path: dict[str, Any] = Field(description="nav_msgs/Path: header.frame_id and poses[].pose.{position, orientation}")
    cost: float | None = Field(description="total cost under the objective (null when no path)")
    costs: list[float | None] = Field(description="costmap value at each pose")
    cells: list[list[int]] = Field(description="[row, col] of each pose's cell")
    stats: PlanStats


class MultiPlanOut(BaseModel):
    plans: list[PlanOut]


# --- jobs ------------------------------------------------------------------------------------

MAX_ENSEMBLE = 16   # members a job may train (each is a whole training)
# recipe options that a transfer takes too (costmodel.learn.transfer.TRANSFER_OPTIONS)
TRANSFER_RECIPE = ("lr", "batch_size", "val_fraction", "average_cells")
TRAIN_RECIPE = ("lr", "batch_size", "weight_decay", "loss", "patience", "augmentation", "fallback", "val_fraction",
                "average_cells")


class JobIn(Strict):
    """Train a model for a robot from datasets, or transfer a teacher model to it. The
    training options default to ``costmodel.learn.training.DEFAULT_RECIPE`` (docs/model.md, "The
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
    fallback: Literal[(*FALLBACKS, "none")] = Field(  # type: ignore[valid-type]  # a Literal of a tuple constant, valid at run time
        DEFAULT_RECIPE.fallback or "none", description="train: toward the constant when the validation terrains "
                                                       "say so")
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


# --- session ---------------------------------------------------------------------------------

class SessionIn(Strict):
    """A login: the service's token, exchanged for a session cookie."""

    token: Annotated[str, Field(min_length=1, max_length=4096)]


class SessionOut(BaseModel):
    token_required: bool = Field(description="the service has a token: /v1 needs it or a session")
    authenticated: bool = Field(description="this request may use /v1 (always true without a token)")


# --- health ----------------------------------------------------------------------------------

class Live(BaseModel):
    status: Literal["live"]


class Ready(BaseModel):
    ready: bool
    seeding: dict[str, Any]
    jobs: dict[str, int]
