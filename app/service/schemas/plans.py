"""Plan bodies: what to plan on, between which points, and the plan options — the options'
fields derived from ``planner.options.PlanOptions`` (type, default, choices, bounds and
description declared there once) with the service's own bounds on top (:data:`REQUEST_BOUNDS`)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, FiniteFloat, create_model, model_validator

from app.service.schemas.common import ModelSource, Name, Sha256, Strict
from app.service.schemas.costmaps import MapSource
from planner.options import OptionSpec, option_specs

# What a request may ask beyond the planner's own rules: a bounded search time, seeds OMPL
# takes, κ within reason, method names of a sane length.
REQUEST_BOUNDS: dict[str, dict[str, Any]] = {"method": {"max_length": 64}, "time_limit": {"le": 60},
                                             "seed": {"le": 2**31 - 1}, "risk": {"le": 1e6}}
EXAMPLES: dict[str, list] = {"method": ["astar", "dijkstra", "ompl:bitstar"]}
MAX_STARTS = 256   # starts in one request


class Point(Strict):
    x: FiniteFloat = Field(description="m, map frame")
    y: FiniteFloat = Field(description="m, map frame")


def option_field(spec: OptionSpec) -> tuple[Any, Any]:
    """The request field (annotation, ``Field``) of a plan option."""
    bounds = dict(REQUEST_BOUNDS.get(spec.name, {}))
    if spec.minimum is not None:
        bounds["gt" if spec.above else "ge"] = spec.minimum
    if spec.maximum is not None:
        bounds["le"] = spec.maximum
    if spec.kind is float:
        bounds["allow_inf_nan"] = False
    kind: Any = Literal[spec.choices] if spec.choices else (Annotated[spec.kind, Field(**bounds)] if bounds
                                                            else spec.kind)
    if spec.optional:
        kind = kind | None
    return kind, Field(spec.default, description=spec.help, examples=EXAMPLES.get(spec.name))


class PlanSource(MapSource):
    """Plan between two world points on a costmap: a stored costmap, or a map with a robot,
    several robots, or a model (the costmap is computed or taken from the cache)."""

    costmap_id: Sha256 | None = None
    robot: Name | None = None
    robots: Annotated[list[Name], Field(min_length=1, max_length=16)] | None = None
    model: ModelSource | None = Field(None, description="with robot or robots: that robot's model (builtin:geometric "
                                                        "for each robot)")
    start: Point | None = Field(None, description="where the robot starts (give start or starts)")
    starts: Annotated[list[Point], Field(min_length=1, max_length=MAX_STARTS)] | None = Field(
        None, description="several robots' starts to the one goal: one plan each (MultiPlanOut), the goal's "
                          "cost-to-go field computed once for them (grid methods)")
    goal: Point

    @model_validator(mode="after")
    def _sources(self) -> "PlanSource":
        if (self.start is None) == (self.starts is None):
            raise ValueError("give start or starts (several robots to the goal), one of them")
        if self.starts is not None and self.robots is not None:
            raise ValueError("give starts with one costmap (costmap_id, or robot or model), not robots")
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


PlanIn = create_model("PlanIn", __base__=PlanSource, __module__=__name__, __doc__=PlanSource.__doc__,
                      **{spec.name: option_field(spec) for spec in option_specs()})


class PlanStats(BaseModel):
    expanded: int
    seconds: float = Field(description="search time, s")
    method: str
    objective: str
    poses: int
    length_m: float
    cached_field: bool = Field(False, description="the path was walked down a cost-to-go field of this goal "
                                                  "already in the service's cache (expanded: what this plan "
                                                  "added to it)")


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
    p_through: float | None = Field(None, description="with a costmap that has a p_stuck layer: the path's "
                                                      "probability of getting through, the product of its steps' "
                                                      "1 − P(stuck) (null: no such layer, or no path)")
    p_unknown: int = Field(0, description="the path's cells whose P(stuck) is unknown (left out of p_through)")
    stats: PlanStats


class MultiPlanOut(BaseModel):
    plans: list[PlanOut]
