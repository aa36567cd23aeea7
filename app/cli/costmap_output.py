"""What `terrex costmap` writes: the costmap in its format, with an ensemble's σ, a traversability
model's ``p_stuck`` layer and ``--lethal-p``'s lethal cells, and the inflation radius."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from costmodel.core.traversability import TRAVERSABLE

if TYPE_CHECKING:
    import numpy as np

    from costmodel.core.terrain_map import TerrainMap
    from costmodel.model.costmaps import Heading, ScoredCostmap


def stuck_layer(args: argparse.Namespace, terrain: TerrainMap, costmap: ScoredCostmap, heading: Heading) -> np.ndarray:
    """``--stuck-model``'s P(not traversable) on the cells of ``costmap`` (same map, same heading
    selection); a clear error for a model that is not a traversability model or lies on another grid."""
    from costmodel.core.errors import TerrexError
    from costmodel.model.costmaps import resolve_model, score

    stuck = resolve_model(args.stuck_model, args.robot)
    if getattr(stuck, "cost_method", None) != TRAVERSABLE:
        raise TerrexError(f"--stuck-model {args.stuck_model}: not a traversability model "
                          f"(terrex train --cost traversable)")
    found = score(stuck, terrain, heading=heading,
                  layers=("mean",), resample_back=args.resample_back, device=args.device)
    if found.shape != costmap.shape or found.grid != costmap.grid:
        raise TerrexError(f"--stuck-model {args.stuck_model}: its p_stuck layer lies on another grid than the "
                          f"costmap (resolution {found.terrain.resolution:g} m, not {costmap.terrain.resolution:g} m)")
    return found.mean


def inflation_radius(option: str | None, model) -> float | None:
    """``--inflate``: None (off), metres, or half the width of the model's robot's footprint
    (the profile in its card, or the built-in robot's)."""
    from costmodel.core.errors import TerrexError
    from costmodel.core.robots import ROBOTS

    if option is None:
        return None
    if option != "footprint":
        try:
            return float(option)
        except ValueError:
            raise TerrexError(f"--inflate must be a radius in metres, got {option!r}") from None
    profile = model.card.get("robot_profile") or (ROBOTS[model.robot].to_dict() if model.robot in ROBOTS else None)
    if profile is None:
        raise TerrexError(f"--inflate: model {model.name!r} records no footprint for robot {model.robot!r}; "
                          f"give the radius in metres")
    return min(profile["footprint"]) / 2.0


def write_costmap(path: Path, fmt: str, costs, grid, *, free: float, lethal: float,
                  inflation_m: float | None, sigma=None, p_stuck=None, lethal_p: float | None = None,
                  cost_layer: str = "cost") -> Path:
    """``costs`` on ``grid`` written as format ``fmt`` (:data:`COSTMAP_FORMATS`); an ensemble's
    ``sigma`` (same shape) rides along as ``cost_sigma`` in :data:`SIGMA_LAYER_FORMATS`, and a
    ``p_stuck`` layer (with ``lethal_p``, its lethal cells: ``ros_outputs.costmap_message``)."""
    import json

    import numpy as np

    from costmodel.ros import outputs as ros_outputs

    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "npy":
        ros_outputs.lethal_cells(p_stuck, lethal_p)     # a bad --lethal-p is an error in every format
        np.save(path, costs)
    elif fmt == "mcap":
        from costmodel.ros.bags.writer import output_messages, write_bag

        write_bag(path, output_messages(grid, costs, sigma=sigma, free=free, lethal=lethal, inflation_m=inflation_m,
                                        p_stuck=p_stuck, lethal_p=lethal_p, cost_layer=cost_layer),
                  ros=2, storage="mcap")
    else:
        message = ros_outputs.costmap_message(fmt, costs, grid, sigma=sigma, free=free, lethal=lethal,
                                              inflation_m=inflation_m, p_stuck=p_stuck, lethal_p=lethal_p,
                                              cost_layer=cost_layer)
        path.write_text(json.dumps(message, separators=(",", ":")) + "\n", encoding="utf-8")
    return path
