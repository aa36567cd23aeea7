"""The answer to a plan request, given its costmaps: ``planner.plan_world`` on each, as the
API's JSON (or, with ``format``, a nav_msgs/Path). Lean on imports (planner, the schemas) so
that an OMPL worker process, which runs :func:`answer_from_files`, starts quickly.

What an answer needs is typed and picklable: the request's :class:`PlanQuery` (points, the
``planner.PlanOptions``, one plan or several) and a :class:`Target` per costmap (its record,
its grid, where its values are), so that an OMPL worker gets exactly these, not the request.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from app.service.schemas import MultiPlanOut, PlanIn, PlanOut
from app.store import CostmapRecord
from costmodel.io.npyfile import read_stored_npy
from planner.geometry import GridGeometry
from planner.options import PlanOptions, option_specs


@dataclass(frozen=True)
class PlanQuery:
    """What a plan request asks, apart from its costmaps: ``start`` and ``goal`` (x, y) in metres
    in the costmaps' frame, the plan ``options``, and whether it asked for ``several`` plans
    (``robots``: one per robot, MultiPlanOut)."""

    start: tuple[float, float]
    goal: tuple[float, float]
    options: PlanOptions
    several: bool = False


def query_of(body: PlanIn) -> PlanQuery:
    """The :class:`PlanQuery` of a validated request (its plan options: ``planner.PlanOptions``'
    fields, as ``PlanIn`` has them)."""
    options = PlanOptions(**{spec.name: getattr(body, spec.name) for spec in option_specs()})
    return PlanQuery((body.start.x, body.start.y), (body.goal.x, body.goal.y), options, body.robots is not None)


@dataclass(frozen=True)
class Target:
    """One costmap to plan on: its ``costmap`` record and the ``grid`` it lies on, where its
    values are (``[H, W]``, or with ``oriented`` the ``[K, H, W]`` heading bins), where its σ is
    when the plan has a risk, and the robot the answer names (None: the costmap's)."""

    costmap: CostmapRecord
    grid: GridGeometry
    path: str
    sigma_path: str | None
    robot: str | None
    oriented: bool = False

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of the arrays at ``path`` and ``sigma_path``, as the costmap's record says."""
        return self.costmap.layer_shape(self.oriented)


@dataclass(frozen=True)
class Loaded:
    """A target with its values in memory."""

    target: Target
    costs: np.ndarray
    sigma: np.ndarray | None


def plan_on(target: Target, costs: np.ndarray, sigma: np.ndarray | None, query: PlanQuery):
    """One plan on one costmap: (the answer's dict, the ``planner.WorldPath``)."""
    from planner import plan_world

    world = plan_world(costs, target.grid, query.start, query.goal, sigma=sigma, options=query.options)
    path = world.path
    found = bool(world.found)
    record = target.costmap
    return {"robot": target.robot or record.robot, "model": record.model, "costmap_id": record.id,
            "map_id": record.map_id, "headings": int(costs.shape[0]) if costs.ndim == 3 else 1,
            "risk": query.options.risk, "found": found, "message": path.message,
            "path": world.to_dict(), "cost": float(world.cost) if found and math.isfinite(world.cost) else None,
            "costs": [c if math.isfinite(c) else None for c in world.costs.tolist()],
            "cells": np.asarray(path.cells).tolist(),
            "stats": {"expanded": int(path.expanded), "seconds": float(path.seconds), "method": path.method,
                      "objective": path.objective, "poses": len(world.xy), "length_m": world.length_m}}, world


def answer(query: PlanQuery, loaded: list[Loaded], fmt: str | None = None) -> bytes:
    """The JSON answer: one plan (PlanOut), or one per robot (MultiPlanOut) for ``several``;
    with ``fmt`` (``costmodel.io.ros_outputs.PATH_FORMATS``) the one plan's path as a ``nav_msgs/Path`` (ROS 2 or
    ROS 1 field names; headings from the path's direction; no poses when no path was found)."""
    from costmodel.io import ros_outputs

    plans = []
    for item in loaded:
        plan, world = plan_on(item.target, item.costs, item.sigma, query)
        plans.append(plan)
    if fmt is not None:
        message = ros_outputs.path_message(world.xy, world.yaw, item.target.grid.frame,
                                           ros=1 if fmt == "path_ros1" else 2)
        return json.dumps(message, separators=(",", ":")).encode()
    if query.several:
        return MultiPlanOut.model_validate({"plans": plans}).model_dump_json().encode()
    return PlanOut.model_validate(plans[0]).model_dump_json().encode()


def answer_from_files(query: PlanQuery, targets: list[Target], fmt: str | None = None) -> bytes:
    """:func:`answer` with each costmap read from its store files (in an OMPL worker process;
    a costmap deleted meanwhile raises FileNotFoundError)."""
    loaded = [Loaded(target, read_stored_npy(target.path, target.shape),
                     None if target.sigma_path is None else read_stored_npy(target.sigma_path, target.shape))
              for target in targets]
    return answer(query, loaded, fmt)
