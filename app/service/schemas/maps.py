"""Map bodies: Terrex's native JSON (nested rows or base64 layers), rosbridge grid_map JSON, and
the stored map's record."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, PlainValidator, WithJsonSchema

from app.service.schemas.common import LayerName, Positive, Strict, record_schema
from app.store import MapRecord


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
