"""The planning workflow: the costmaps a plan request names (computed now when not cached),
what each plan reads of them, and the grid plans' answer; OMPL plans are answered from the
same targets in the OMPL pool (:func:`app.service.plan_answers.answer_from_files`), which gets
the request's typed :class:`~app.service.plan_answers.PlanQuery`.

A costmap with K > 1 heading bins is planned on as ``[K, H, W]`` (each move costs the bin of
its direction, ``planner.plan``); ``risk`` κ > 0 plans on mean + κ·σ and needs a costmap with a
σ layer (an ensemble model), else a 422 says so; ``p_max`` and ``failure_cost`` need a costmap
with a ``p_stuck`` layer (likewise), and a costmap that has one gets ``p_through`` in every
answer. OMPL plans take either (every OMPL method but BIT*: docs/planner.md, "OMPL on oriented
costmaps"). Grid plans go through the service's caches
(``ctx.plan_caches``: prepared costmaps, and goals' cost-to-go fields: a repeated goal is a
walk down its cached field).
"""

from __future__ import annotations

from app.service.context import Context
from app.service.plan_answers import NPY, Answer, Loaded, PlanQuery, Target, answer, query_of
from app.service.schemas import PlanIn
from app.service.timing import Spans, mark
from app.service.workflows.costmaps import costmap_for, costmap_grid, map_id_of, scoring_ref
from app.store import CostmapRecord
from costmodel.core.errors import TerrexError
from planner.methods import get_method, oriented_method_names


def target_of(ctx: Context, costmap: CostmapRecord, robot: str | None, query: PlanQuery) -> Target:
    """What a plan on ``costmap`` reads: its heading bins when it has several, its σ for a
    risk; a 422 for a plan the costmap cannot take."""
    options = query.options
    oriented = costmap.headings > 1
    if oriented and not get_method(options.method).oriented:
        raise TerrexError(f"method {options.method} takes an unoriented costmap, and costmap "
                          f"{costmap.id} of {costmap.model} has {costmap.headings} heading bins (their "
                          f"state has no heading): plan it with {' or '.join(oriented_method_names())}")
    sigma = None
    if options.risk > 0:
        if "sigma" not in costmap.layers:
            raise TerrexError(f"risk {options.risk:g} needs σ, and costmap {costmap.id} of model {costmap.model} "
                              f"has none (a single network: σ comes from an ensemble, jobs' ensemble >= 2); "
                              f"give risk 0")
        sigma = str(ctx.store.costmap_path(costmap.id, "sigma", oriented=oriented))
    has_p_stuck = "p_stuck" in costmap.layers
    if options.needs_p_stuck and not has_p_stuck:
        given = "p_max" if options.p_max is not None else "failure_cost"
        raise TerrexError(f"{given} acts on the costmap's p_stuck layer (P(not traversable)), and costmap "
                          f"{costmap.id} of model {costmap.model} has none (a model of traversability gives "
                          f"it); leave out p_max and failure_cost")
    p_stuck = str(ctx.store.costmap_path(costmap.id, "p_stuck", oriented=oriented)) if has_p_stuck else None
    return Target(costmap, costmap_grid(ctx, costmap), str(ctx.store.costmap_path(costmap.id, oriented=oriented)),
                  sigma, robot, oriented, p_stuck)


def targets_of(ctx: Context, body: PlanIn, query: PlanQuery) -> list[Target]:
    """The costmaps a request plans on (computed now if not cached), with the robot each
    answer names. Made of store reads alone (records, a costmap computed now is a write), so
    kept while the database is unchanged (``Store.kept``): a repeated request's look-ups are one
    ``PRAGMA`` instead of four and their records' checks; the key holds all of the request that
    they read (an inline map is stored: a write, never kept)."""
    if body.map is not None:
        return _targets(ctx, body, query)
    options = query.options
    key = ("plan targets", body.costmap_id, body.map_id, body.robot, tuple(body.robots or ()), body.model,
           options.method, options.risk > 0, options.needs_p_stuck)
    return list(ctx.store.kept(key, lambda: tuple(_targets(ctx, body, query))))  # (a copy: shared by requests)


def _targets(ctx: Context, body: PlanIn, query: PlanQuery) -> list[Target]:
    if body.costmap_id is not None:
        return [target_of(ctx, ctx.store.get_costmap(body.costmap_id), None, query)]
    map_id = map_id_of(ctx, body.map_id, body.map)
    robots = body.robots if body.robots is not None else [body.robot]
    return [target_of(ctx, costmap_for(ctx, map_id, scoring_ref(ctx, robot, body.model))[0], robot, query)
            for robot in robots]


def plan_or_prepare(ctx: Context, body: PlanIn, fmt: str | None,
                    spans: Spans | None = None) -> Answer | tuple[PlanQuery, list[Target]]:
    """A grid plan's answer; for an OMPL plan, what its worker process needs. ``spans``: marked
    after the store's look-ups (``lookups``), the caches' arrays (``load``), the plans
    (``plan``: the search, the path in metres) and the answer's bytes (``encode``)."""
    if body.robots is not None or body.starts is not None:
        several = "robots" if body.robots is not None else "starts"
        if fmt == NPY:
            raise TerrexError(f"an application/x-npy answer is one path: plan one robot from one start, not "
                              f"{several}, or accept application/json")
        if fmt is not None:
            raise TerrexError(f"format={fmt} is one nav_msgs/Path: plan one robot from one start, not {several}")
    query = query_of(body)
    targets = targets_of(ctx, body, query)
    mark(spans, "lookups")
    if get_method(query.options.method).continuous:     # an anytime search: in the OMPL worker processes
        return query, targets
    loaded = [load(ctx, target) for target in targets]
    mark(spans, "load")
    return answer(query, loaded, fmt, ctx.plan_caches, spans)


def load(ctx: Context, target: Target) -> Loaded:
    """A target's values from the scorer's caches."""
    record, oriented = target.costmap, target.oriented

    def layer(name: str, path: str | None):
        return ctx.scorer.array(record, name, oriented=oriented) if path is not None else None

    return Loaded(target, ctx.scorer.array(record, oriented=oriented), layer("sigma", target.sigma_path),
                  layer("p_stuck", target.p_stuck_path))
