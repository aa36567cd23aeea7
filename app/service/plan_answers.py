"""The answer to a plan request, given its costmaps: ``planner.plan_world`` on each, as the
API's JSON (or, with ``format``, a nav_msgs/Path). Lean on imports (planner, the schemas) so
that an OMPL worker process, which runs :func:`answer_from_files`, starts quickly.

What an answer needs is typed and picklable: the request's :class:`PlanQuery` (points, the
``planner.PlanOptions``, one plan or several) and a :class:`Target` per costmap (its record,
its grid, where its values are), so that an OMPL worker gets exactly these, not the request.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from app.service.schemas import PlanIn
from app.service.timing import Spans, mark
from app.store import CostmapRecord
from costmodel.io.npyfile import read_stored_npy
from planner.geometry import GridGeometry
from planner.options import PlanOptions, option_specs

if TYPE_CHECKING:  # the search code: imported where a plan runs
    from planner.fields import FieldCache
    from planner.grid_cache import GridCache


@dataclass(frozen=True)
class PlanCaches:
    """What the service keeps between grid plans: goals' cost-to-go ``fields`` and ``grids``,
    the costmaps prepared for planning (None: not kept)."""

    fields: FieldCache | None
    grids: GridCache | None


def plan_caches(field_bytes: int, grid_bytes: int) -> PlanCaches:
    """The service's caches, at most ``field_bytes`` of fields (``TERREX_FIELD_CACHE_BYTES``) and
    ``grid_bytes`` of prepared grids (``TERREX_GRID_CACHE_BYTES``); 0: none of that kind."""
    from planner.fields import FieldCache
    from planner.grid_cache import GridCache

    return PlanCaches(FieldCache(field_bytes) if field_bytes > 0 else None,
                      GridCache(grid_bytes) if grid_bytes > 0 else None)


@dataclass(frozen=True)
class PlanQuery:
    """What a plan request asks, apart from its costmaps: ``start`` and ``goal`` (x, y) in metres
    in the costmaps' frame, the plan ``options``, whether it asked for ``several`` plans
    (``robots``: one per robot, MultiPlanOut), and ``starts``: several starts to the goal on
    one costmap, one plan each (MultiPlanOut; ``start`` is then the first)."""

    start: tuple[float, float]
    goal: tuple[float, float]
    options: PlanOptions
    several: bool = False
    starts: tuple[tuple[float, float], ...] = ()


def query_of(body: PlanIn) -> PlanQuery:
    """The :class:`PlanQuery` of a validated request (its plan options: ``planner.PlanOptions``'
    fields, as ``PlanIn`` has them)."""
    options = PlanOptions(**{spec.name: getattr(body, spec.name) for spec in option_specs()})
    starts = tuple((point.x, point.y) for point in body.starts or ())
    start = (body.start.x, body.start.y) if body.start is not None else starts[0]
    return PlanQuery(start, (body.goal.x, body.goal.y), options, body.robots is not None or bool(starts), starts)


@dataclass(frozen=True)
class Target:
    """One costmap to plan on: its ``costmap`` record and the ``grid`` it lies on, where its
    values are (``[H, W]``, or with ``oriented`` the ``[K, H, W]`` heading bins), where its σ is
    when the plan has a risk, the robot the answer names (None: the costmap's), and where its
    ``p_stuck`` layer is when it has one (the answer then states ``p_through``)."""

    costmap: CostmapRecord
    grid: GridGeometry
    path: str
    sigma_path: str | None
    robot: str | None
    oriented: bool = False
    p_stuck_path: str | None = None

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
    p_stuck: np.ndarray | None = None


def plan_on(item: Loaded, query: PlanQuery, caches: PlanCaches | None = None):
    """One plan on one costmap: (the answer's fields but ``path``, the ``planner.WorldPath``);
    through the service's ``caches`` for a grid method (:func:`planned`). ``costs`` and
    ``cells`` are arrays (float64 ``[N]``, int64 ``[N, 2]``), which :func:`to_json` writes
    without a list of Python numbers in between."""
    world = planned(item, query, caches)
    path = world.path
    found = bool(world.found)
    target, costs = item.target, item.costs
    record = target.costmap
    return {"robot": target.robot or record.robot, "model": record.model, "costmap_id": record.id,
            "map_id": record.map_id, "headings": int(costs.shape[0]) if costs.ndim == 3 else 1,
            "risk": query.options.risk, "found": found, "message": path.message,
            "cost": float(world.cost) if found and math.isfinite(world.cost) else None,
            "costs": np.ascontiguousarray(world.costs, dtype=np.float64),
            "cells": np.ascontiguousarray(path.cells, dtype=np.int64).reshape(-1, 2),
            "p_through": path.p_through if found else None, "p_unknown": path.p_unknown,
            "stats": {"expanded": int(path.expanded), "seconds": float(path.seconds), "method": path.method,
                      "objective": path.objective, "poses": len(world.xy), "length_m": world.length_m,
                      "cached_field": path.cost_to_go == "cached"}}, world


def to_json(value: Any) -> bytes:
    """``value`` as compact JSON by orjson, numpy arrays (C-contiguous) written straight from
    their memory; a non-finite float, in an array too, as null. Floats are written as the
    shortest text that reads back as the same float64, as Python's ``repr`` does."""
    return orjson.dumps(value, option=orjson.OPT_SERIALIZE_NUMPY)


def plan_json(plan: dict, world) -> bytes:
    """A PlanOut as JSON: ``plan`` (:func:`plan_on`'s fields) with the path's ``nav_msgs/Path``
    (``planner.WorldPath.to_dict``'s shape), written straight from the arrays: the answer is
    made of our own values, so it is not validated again (tests check it against PlanOut)."""
    head = to_json(plan)
    return b"".join((head[:-1], b',"path":', poses_json(world), b"}"))


def poses_json(world) -> bytes:
    """``world.to_dict()`` as JSON bytes, written from the arrays: the 4 numbers of every pose
    (x, y, and the yaw's quaternion z, w) formatted at once from a float64 array by
    :func:`to_json`, then put into one template of all the poses (≈ 5 × faster than formatting
    pose by pose with Python's ``%r``, 333 poses measured; ``bench/service.py``'s plans)."""
    header = ('{"frame_id":%s}' % json.dumps(world.geometry.frame)).encode()
    poses = b""
    if len(world.xy):
        half = 0.5 * world.yaw
        numbers = np.column_stack([world.xy[:, 0], world.xy[:, 1], np.sin(half), np.cos(half)])
        texts = to_json(numbers.ravel())[1:-1].split(b",")
        pose = (b'{"header":%s,"pose":{"position":{"x":%%s,"y":%%s,"z":0.0},"orientation":{"x":0.0,"y":0.0,'
                b'"z":%%s,"w":%%s}}}' % header.replace(b"%", b"%%"))
        poses = b",".join([pose] * len(world.xy)) % tuple(texts)
    return b'{"header":%s,"poses":[%s]}' % (header, poses)


def planned(item: Loaded, query: PlanQuery, caches: PlanCaches | None):
    """The ``planner.WorldPath`` of ``query`` on ``item``: ``planner.plan_world``; with the
    service's ``caches`` and a grid method, on the costmap's kept prepared grid, and from the
    second plan to a goal on walked down the goal's cost-to-go field kept there (the exact grid
    optimum, as A* finds it)."""
    from planner import get_method, plan_to_goal, plan_world
    from planner.fields import goal_key
    from planner.planning import plan_prepared, prepared
    from planner.world import world_path

    options = query.options
    target = item.target
    if caches is None or get_method(options.method).continuous:
        return plan_world(item.costs, target.grid, query.start, query.goal, sigma=item.sigma, p_stuck=item.p_stuck,
                          options=options)
    shape = item.costs.shape[-2:]
    start = target.grid.cell_on_map(shape, *query.start, name="start")
    goal = target.grid.cell_on_map(shape, *query.goal, name="goal")
    # a costmap's files never change while it exists, but a deleted one can be computed again
    # under its id with other values (a robot's profile or a model version replaced): the key
    # is the record's creation too, so an old field or grid is never used for the new one
    record = target.costmap
    costmap_key = (record.id, record.created, target.oriented, item.sigma is not None, item.p_stuck is not None)
    values: dict[str, Any] = dict(unknown_cost=options.unknown_cost, lethal=options.lethal, risk=options.risk,
                                  p_max=options.p_max, failure_cost=options.failure_cost)
    objective = options.objective or "cell_sum"
    fields = caches.fields
    if fields is not None and fields.wanted(goal_key(costmap_key, item.costs.shape, goal, objective,
                                                     options.connectivity, options.corner_cutting, **values)):
        path, = plan_to_goal(item.costs, [start], goal, objective=objective, connectivity=options.connectivity,
                             corner_cutting=options.corner_cutting, sigma=item.sigma, p_stuck=item.p_stuck,
                             time_limit=options.time_limit, cache=fields, costmap_key=costmap_key, **values)
    else:
        def make():
            return prepared(item.costs, sigma=item.sigma, p_stuck=item.p_stuck, options=options)

        grid = make() if caches.grids is None else caches.grids.get((costmap_key, *values.values()), make)
        path = plan_prepared(grid, start, goal, options)
    return world_path(path, item.costs, target.grid)


@dataclass(frozen=True)
class Answer:
    """A plan request's answer: its ``body``, ``media_type`` and, for a binary answer, the
    plan's fields but the path as JSON (``plan``, the ``Terrex-Plan`` header)."""

    body: bytes
    media_type: str = "application/json"
    plan: str | None = None


NPY = "npy"   # the answer format of Accept: application/x-npy
NPY_COLUMNS = ("x", "y", "yaw", "cost")


def answer(query: PlanQuery, loaded: list[Loaded], fmt: str | None = None,
           caches: PlanCaches | None = None, spans: Spans | None = None) -> Answer:
    """The JSON answer: one plan (PlanOut), or one per robot or start (MultiPlanOut) for ``several``;
    with ``fmt`` (``costmodel.ros.outputs.PATH_FORMATS``) the one plan's path as a ``nav_msgs/Path`` (ROS 2 or
    ROS 1 field names; headings from the path's direction; no poses when no path was found);
    with ``fmt`` :data:`NPY` the one plan's poses as a float64 ``[N, 4]`` .npy (columns
    :data:`NPY_COLUMNS`: m, m, rad, the costmap's value) and its other fields as JSON in
    ``Answer.plan``. ``caches``: the service's (grid methods; None: prepare and search each plan).
    ``spans``: marked after the plans (``plan``: the searches, the paths in metres) and after the
    answer's bytes (``encode``)."""
    if query.starts:  # one costmap, each start in turn: from the second on, down the goal's field
        plans = [plan_on(loaded[0], replace(query, start=start), caches) for start in query.starts]
    else:
        plans = [plan_on(item, query, caches) for item in loaded]
    mark(spans, "plan")
    result = encoded(query, loaded, plans, fmt)
    mark(spans, "encode")
    return result


def encoded(query: PlanQuery, loaded: list[Loaded], plans: list, fmt: str | None) -> Answer:
    """:func:`answer`'s bytes of ``plans`` (:func:`plan_on`'s, one per item of ``loaded``)."""
    from costmodel.ros import outputs as ros_outputs

    if fmt == NPY:
        plan, world = plans[-1]
        poses = np.column_stack([world.xy, world.yaw, world.costs]).astype(np.float64).reshape(-1, 4)
        buffer = io.BytesIO()
        np.save(buffer, poses, allow_pickle=False)
        head = {name: value for name, value in plan.items() if name not in ("costs", "cells")}
        return Answer(buffer.getvalue(), "application/x-npy", json.dumps(head, separators=(",", ":")))
    if fmt is not None:
        world = plans[-1][1]
        message = ros_outputs.path_message(world.xy, world.yaw, loaded[-1].target.grid.frame,
                                           ros=1 if fmt == "path_ros1" else 2)
        return Answer(json.dumps(message, separators=(",", ":")).encode())
    if query.several:
        return Answer(b'{"plans":[' + b",".join(plan_json(plan, world) for plan, world in plans) + b"]}")
    return Answer(plan_json(*plans[0]))


def answer_from_files(query: PlanQuery, targets: list[Target], fmt: str | None = None) -> Answer:
    """:func:`answer` with each costmap read from its store files (in an OMPL worker process;
    a costmap deleted meanwhile raises FileNotFoundError)."""
    def layer(path: str | None, shape: tuple[int, ...]) -> np.ndarray | None:
        return None if path is None else read_stored_npy(path, shape)

    loaded = [Loaded(target, read_stored_npy(target.path, target.shape), layer(target.sigma_path, target.shape),
                     layer(target.p_stuck_path, target.shape)) for target in targets]
    return answer(query, loaded, fmt)
