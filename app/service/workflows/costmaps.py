"""The costmap workflow: which map and which model a request names, the costmap's record
(computed or cached by :class:`app.service.scoring.Scorer`), and its values in each output
format (docs/api.md, "Costmaps").

A model is a stored version (``name``, ``name@version``, ``name@alias``; a robot alone means
its ``default_model``) or ``builtin:geometric`` for the request's robot. A costmap of a model
with K > 1 heading bins keeps all of them (``[K, H, W]``) beside the least-cost ``[H, W]``;
``heading`` selects (``min``, a bin, or ``all`` for npy).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from app.refs import BuiltinRef, ModelRef, is_builtin, parse_builtin
from app.service import costmap_formats
from app.service.core import Core
from app.service.map_payloads import native_map
from app.service.bodies import parse_json
from app.service.schemas import CostmapIn, CostmapOut, MapIn
from app.store import CostmapRecord
from costmodel import TerrainMap
from costmodel.core.budget import BudgetError, check_output_values
from costmodel.core.errors import TerrexError
from costmodel.ros.outputs import COSTMAP_FORMATS, SIGMA_LAYER_FORMATS
from planner.geometry import GridGeometry

if TYPE_CHECKING:
    import numpy as np

FORMATS = ("json", "npy", "png", *COSTMAP_FORMATS, "mcap")
ALL_HEADINGS = ("npy",)                               # formats that hold [K, H, W]
SIGMA_LAYER = ("json", "npy", "png")                   # formats that give the σ layer on its own
MESSAGES = {"occupancy_grid": "a nav_msgs/OccupancyGrid", "nav2_costmap": "a nav2_msgs/Costmap",
            "grid_map": "a grid_map_msgs/GridMap", "grid_map_ros1": "a grid_map_msgs/GridMap", "mcap": "a ROS 2 bag"}


def map_id_of(ctx: Core, map_id: str | None, inline: MapIn | None) -> str:
    """The id of a stored map, or of an inline map after storing it."""
    if inline is None:
        ctx.store.get_map(map_id)
        return map_id
    record, _ = ctx.store.add_map(native_map(inline), "json")
    return record.id


def stored_request(ctx: Core, body: bytes) -> CostmapIn:
    """``POST /v1/costmaps``'s body validated and its inline map stored (then named by
    ``map_id``): done in the service's process, so that a refusal (a 422, an over-budget 413)
    never waits for a compute worker."""
    request = parse_json(CostmapIn, body)
    if request.map is None:
        return request
    return request.model_copy(update={"map_id": map_id_of(ctx, None, request.map), "map": None})


def scoring_ref(ctx: Core, robot: str | None, model: str | None) -> ModelRef | BuiltinRef:
    """The model a request scores with: ``model`` resolved (a stored version must be
    ``robot``'s when both are given; ``builtin:geometric`` needs ``robot``), or ``robot``'s
    default model."""
    if model is None:
        return ctx.store.resolve(ctx.store.get_robot(robot).default_model)
    if is_builtin(model):
        if robot is not None:
            ctx.store.get_robot(robot)          # an unknown robot is a 404
        return parse_builtin(model, robot)
    resolved = ctx.store.resolve(model)
    if robot is not None:
        made_for = ctx.store.get_model_version(resolved.name, resolved.tag).robot
        if made_for != robot:
            raise TerrexError(f"model {resolved} is for robot {made_for!r}, not {robot!r} (robot)")
    return resolved


def check_heading(info: CostmapRecord, heading: str | int) -> None:
    """A clear 422 for a heading bin the costmap does not have."""
    count = info.headings
    if isinstance(heading, int) and not 0 <= heading < count:
        kind = "it does not depend on the heading: bin 0" if count == 1 else f"bins 0..{count - 1}"
        raise TerrexError(f"heading {heading}: costmap {info.id} has {count} heading bin(s) ({kind})")


def costmap_grid(ctx: Core, info: CostmapRecord) -> GridGeometry:
    """The grid a costmap lies on: its record's (a resampled map's costmap is on the model's
    grid); a record from before resampling has none, and lies on its map's."""
    if info.resolution is not None:
        return GridGeometry(info.resolution, *info.origin, frame=info.frame)
    terrain = ctx.store.get_map(info.map_id)
    return GridGeometry(terrain.resolution, *terrain.origin, frame=terrain.frame)


def describe(ctx: Core, info: CostmapRecord, cached: bool, heading: str | int = "min") -> CostmapOut:
    """A costmap's description: cache record, grid geometry, links to its formats (at
    ``heading``)."""
    grid = costmap_grid(ctx, info)
    link = f"/v1/costmaps/{info.id}"
    at = "" if heading == "min" else f"&heading={heading}"
    formats = ALL_HEADINGS if heading == "all" else FORMATS
    return CostmapOut.model_validate({
        **info.to_dict(), "resolution": grid.resolution, "origin": [grid.origin_x, grid.origin_y],
        "frame": grid.frame, "heading": heading, "cached": cached,
        "links": {"self": link, **{fmt: f"{link}?format={fmt}{at}" for fmt in formats}}})


def costmap_for(ctx: Core, map_id: str, ref: ModelRef | BuiltinRef, *, resample_back: bool = False,
                heading: str | int = "min") -> tuple[CostmapRecord, bool]:
    """(record, cached) of map ``map_id`` scored by ``ref``, computing it when not cached; a 422
    for a ``heading`` bin it does not have."""
    info, cached = ctx.scorer.costmap(map_id, ref, resample_back=resample_back)
    check_heading(info, heading)
    return info, cached


def map_on_grid(ctx: Core, info: CostmapRecord) -> TerrainMap:
    """The map a costmap lies on, with its layers: the stored map, or the map resampled to the
    model's grid (``costmodel.core.resample``: what the model scored)."""
    from costmodel.core.resample import resample

    terrain = ctx.scorer.terrain(info.map_id)
    if info.on_map_grid:
        return terrain
    return resample(terrain, info.resolution, shape=tuple(info.shape))


@dataclass(frozen=True)
class Output:
    """A costmap in one format: ``chunks`` of ``media_type`` (``filename`` for a download)."""

    chunks: Iterator[bytes] | bytes
    media_type: str
    filename: str | None = None


def check_request(info: CostmapRecord, fmt: str, layer: str, heading: str | int) -> None:
    """A clear 422 for a format, layer and heading that do not go together."""
    check_heading(info, heading)
    if layer == "sigma" and "sigma" not in info.layers:
        raise TerrexError(f"costmap {info.id} has no sigma layer: model {info.model} is a single network "
                          f"(σ comes from an ensemble)")
    if layer == "p_stuck" and "p_stuck" not in info.layers:
        raise TerrexError(f"costmap {info.id} has no p_stuck layer: model {info.model} does not model "
                          f"traversability")
    if layer == "p_stuck" and fmt not in ("npy", "png"):
        raise TerrexError(f"format={fmt}: ask for the p_stuck layer as npy or png")
    if layer == "sigma" and fmt not in SIGMA_LAYER:
        beside = " (it carries σ as its cost_sigma layer)" if fmt in SIGMA_LAYER_FORMATS else ""
        raise TerrexError(f"format={fmt}: {MESSAGES[fmt]} holds the cost (layer=mean){beside}; ask for the "
                          f"sigma layer as json, npy or png")
    if heading == "all" and fmt not in ALL_HEADINGS:
        raise TerrexError(f"heading=all gives [K, H, W] costs, which only format=npy holds; choose heading=min "
                          f"or a bin for format={fmt}")


def _check_size(values: int, info: CostmapRecord, fmt: str) -> None:
    try:
        check_output_values(values, f"a {info.shape[0]} x {info.shape[1]} costmap as format={fmt}")
    except BudgetError as exc:
        raise TerrexError(f"{exc}; use format=npy") from None


def output(ctx: Core, info: CostmapRecord, description: dict, fmt: str, *, layer: str = "mean",
           heading: str | int = "min", free: float = costmap_formats.FREE_COST,
           lethal: float = costmap_formats.LETHAL_COST, inflate: float | None = None,
           p_stuck: np.ndarray | None = None, lethal_p: float | None = None) -> Output:
    """Costmap ``info`` (``description``: what :func:`describe` gives) as format ``fmt``
    (npy and png are answered by the route: a store file, the PNG cache); the cells whose
    ``p_stuck`` is above ``lethal_p`` (both given) lethal in the OccupancyGrid and nav2 Costmap."""
    from costmodel.ros import outputs as ros_outputs

    check_request(info, fmt, layer, heading)
    costs = ctx.scorer.selected(info, layer, heading)
    if fmt == "json":
        _check_size(costs.size, info, fmt)
        return Output(costmap_formats.json_with_data(description, costmap_formats.row_pieces(costs)),
                      "application/json")
    if fmt == "occupancy_grid":
        _check_size(costs.size, info, fmt)
        return Output(costmap_formats.json_with_data(costmap_formats.occupancy_head(costs, costmap_grid(ctx, info)),
                                                     costmap_formats.occupancy_pieces(
                                                         costs, free, lethal, ros_outputs.lethal_cells(p_stuck, lethal_p))),
                      "application/json")
    sigma = ctx.scorer.selected(info, "sigma", heading) if "sigma" in info.layers else None
    grid = map_on_grid(ctx, info)
    if fmt == "mcap":
        from costmodel.ros.bags.writer import mcap_bytes, output_messages

        _check_size(costs.size * (len(grid.layers) + 4), info, fmt)
        body = mcap_bytes(output_messages(grid, costs, sigma=sigma, free=free, lethal=lethal, inflation_m=inflate,
                                          p_stuck=p_stuck, lethal_p=lethal_p))
        return Output(body, "application/octet-stream", f"{info.id}.mcap")
    _check_size(costs.size * (len(grid.layers) + 2), info, fmt)
    message = ros_outputs.costmap_message(fmt, costs, grid, sigma=sigma, free=free, lethal=lethal,
                                          inflation_m=inflate, p_stuck=p_stuck, lethal_p=lethal_p)
    return Output(json.dumps(message, separators=(",", ":")).encode(), "application/json")
