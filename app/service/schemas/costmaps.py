"""Costmap bodies: a map (by id or inline) and whose costs, and the costmap's description."""

from __future__ import annotations

from pydantic import BaseModel, Field, model_validator

from app.service.schemas.common import Heading, ModelSource, Name, Sha256, Strict
from app.service.schemas.maps import MapIn


class MapSource(Strict):
    map_id: Sha256 | None = Field(None, description="a stored map")
    map: MapIn | None = Field(None, description="an inline map (stored, deduplicated by content)")

    def _one_map(self) -> None:
        if (self.map_id is None) == (self.map is None):
            raise ValueError("give exactly one of map_id and map")


class CostmapIn(MapSource):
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
