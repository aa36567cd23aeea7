"""Robot profile bodies (``PUT /v1/robots/{name}`` and the answers)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator

from app.service.schemas.common import CostMethod, LayerName, Ref, Strict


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
