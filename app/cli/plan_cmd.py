"""`terrex plan`: a minimal-cost path on a costmap (.npy, a grid_map JSON that places it in the
world, or a map scored by a model), as JSON, a nav_msgs/Path, a ROS 2 bag and/or a PNG."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from app.cli.common import print_json
from costmodel.core.errors import TerrexError
from costmodel.ros import outputs as ros_outputs
from planner.options import OptionSpec, PlanOptions, option_specs  # numpy-only: `terrex --help` loads no search code

if TYPE_CHECKING:
    from costmodel.core.terrain_map import TerrainMap

PATH_FORMATS = (*ros_outputs.PATH_FORMATS, "mcap")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` command."""
    parser = subparsers.add_parser(
        "plan", help="plan a minimal-cost path on a costmap",
        description="Plan from START (one or several: --start given again) to GOAL (row,col cells; row 0 is the "
                    "bottom row) on a costmap: a .npy saved "
                    "with numpy.save ([H, W], or [K, H, W] for K heading bins), a grid_map JSON written by terrex "
                    "costmap --format grid_map (its cost layer), or a map scored by a model (--map with --model, "
                    "e.g. builtin:geometric --robot spot). The last two carry the map's grid, so START and GOAL "
                    "may be given in metres with --world and the path written as nav_msgs/Path or a ROS 2 bag. "
                    "NaN cells are unknown (blocked unless --unknown-cost). Exit status 0 when a path is found, 1 "
                    "on bad input or when there is no path (for any start). With several starts the goal's "
                    "cost-to-go field is computed once and each start walks down it (grid methods); one path "
                    "per start is printed. --p-max / --failure-cost act on the costmap's p_stuck layer (--p-stuck "
                    "for a .npy, the grid_map's p_stuck layer, or the model's). Semantics: docs/planner.md.")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--costmap", metavar="COST",
                        help="costmap: .npy ([H, W] or oriented [K, H, W]) or grid_map .json")
    source.add_argument("--map", metavar="MAP", help="a map or run file (.h5) or a JSON map to score with --model")
    parser.add_argument("--layer", default="cost", help="grid_map JSON: the layer to plan on (default cost)")
    parser.add_argument("--model", metavar="MODEL_DIR", help="with --map: a model folder or builtin:geometric")
    parser.add_argument("--robot", help="with --map: the robot (needed by builtin:geometric)")
    parser.add_argument("--sigma", metavar="SIGMA.npy", help="σ of a .npy --costmap, same shape (for --risk)")
    parser.add_argument("--p-stuck", metavar="P.npy", dest="p_stuck",
                        help="P(stuck) of a .npy --costmap, same shape, in [0, 1] (for --p-max, --failure-cost; "
                             "the plan then states p_through)")
    parser.add_argument("--start", required=True, metavar="R,C", type=pair_arg, action="append",
                        help="start cell (X,Y with --world); give it again for several starts to one goal")
    parser.add_argument("--goal", required=True, metavar="R,C", type=pair_arg, help="goal cell (X,Y with --world)")
    parser.add_argument("--world", action="store_true",
                        help="START and GOAL are x,y in metres in the costmap's frame (a grid_map costmap or --map)")
    for spec in option_specs():
        add_option(parser, spec)
    parser.add_argument("--json", action="store_true", help="print the path as one JSON line")
    parser.add_argument("--png", metavar="OUT.png", help="draw the path over the costmap")
    parser.add_argument("--format", choices=PATH_FORMATS, metavar="FORMAT",
                        help="also write the path to --out: path / path_ros1 (nav_msgs/Path JSON, ROS 2 / ROS 1 "
                             "names, headings from the path direction), mcap (a ROS 2 bag folder with the map, "
                             "costmap and path); needs a grid_map costmap")
    parser.add_argument("--out", metavar="OUT", help="where --format writes (a .json file, or the bag folder)")
    parser.set_defaults(func=plan_command)


def add_option(parser: argparse.ArgumentParser, spec: OptionSpec) -> None:
    """The flag of a plan option (``planner.options.PlanOptions``): ``--name`` (``--no-name`` for a
    switch that is on by default), its type, choices, default and help."""
    flag = "--" + spec.name.replace("_", "-")
    if spec.kind is bool:
        negated = flag.replace("--", "--no-", 1) if spec.default else flag
        parser.add_argument(negated, dest=spec.name, action="store_false" if spec.default else "store_true",
                            help=("do not " if spec.default else "") + spec.help)
        return
    parser.add_argument(flag, type=spec.kind, default=spec.default, choices=spec.choices, metavar=spec.metavar,
                        help=spec.help)


def plan_options(args: argparse.Namespace) -> PlanOptions:
    """The plan options the command line gives (:func:`add_option`'s flags)."""
    return PlanOptions(**{spec.name: getattr(args, spec.name) for spec in option_specs()})


def pair_arg(text: str) -> tuple[float, float]:
    """``"12,40"`` → ``(12.0, 40.0)`` (cells are checked to be whole by :func:`as_cell`)."""
    parts = text.split(",")
    try:
        first, second = (float(part) for part in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    return first, second


def as_cell(pair: tuple[float, float], name: str) -> tuple[int, int]:
    if not all(float(v).is_integer() for v in pair):
        raise TerrexError(f"--{name} {pair[0]:g},{pair[1]:g}: a cell is two integers ROW,COL (or pass --world for metres)")
    return int(pair[0]), int(pair[1])


def load_costmap(path: str, layer: str = "cost"):
    """``(costmap, grid)``: a .npy array ``[H, W]`` or ``[K, H, W]`` (grid None; its header
    checked against the cell budget before the data are read, never unpickled), or the
    ``layer`` of a grid_map JSON (grid: that map, its layers without the costmap's)."""
    from costmodel.core.budget import check_map_cells, check_output_values
    from costmodel.io.npyfile import read_npy

    if path.lower().endswith(".json"):
        return _gridmap_costmap(path, layer)
    with open(path, "rb") as handle:
        magic = handle.read(6)
    if magic != b"\x93NUMPY":
        raise TerrexError(f"{path}: not a .npy file (save the costmap with numpy.save) or a grid_map .json")

    def check_shape(shape: tuple[int, ...]) -> None:
        if len(shape) not in (2, 3):
            raise TerrexError(f"costmap must be a 2-D [H, W] or 3-D [K, H, W] array, got shape {shape}")
        check_map_cells(shape[-2], shape[-1], "costmap")
        check_output_values(float(shape[0]) * shape[-2] * shape[-1], "costmap")

    try:
        return read_npy(path, check_shape), None
    except TerrexError as exc:
        raise type(exc)(f"{path}: {exc}") from None


def _gridmap_costmap(path: str, layer: str):
    from dataclasses import replace

    from costmodel.ros.gridmap import gridmap_from_json
    from costmodel.io.json_input import parse_json

    with open(path, "rb") as handle:
        message = parse_json(handle.read(), path)
    try:
        terrain = gridmap_from_json(message)
    except TerrexError as exc:
        raise TerrexError(f"{path}: {exc}") from None
    costs = terrain.layer(layer)
    others = {name: values for name, values in terrain.layers.items() if name not in (layer, f"{layer}_sigma")}
    # p_stuck stays among them: it is the layer --p-max and --failure-cost act on
    return costs, replace(terrain, layers=others)


class PlanInput(NamedTuple):
    """What ``terrex plan`` plans on: the costmap, its σ and ``p_stuck`` layers (None: absent),
    the map whose cells it covers (None for a bare .npy), and what names it in the JSON."""

    costmap: np.ndarray
    sigma: np.ndarray | None
    p_stuck: np.ndarray | None
    grid: TerrainMap | None
    what: dict


def costs_to_plan(args: argparse.Namespace) -> PlanInput:
    """The :class:`PlanInput` from --costmap (and --sigma, --p-stuck; a grid_map's ``p_stuck``
    layer), or --map scored by --model (at the model's resolution:
    ``costmodel.model.costmaps.planning_costmap``; its ``p_stuck`` layer when it has one)."""
    if args.costmap is not None:
        if args.model is not None or args.robot is not None:
            raise TerrexError("--model and --robot go with --map, not --costmap")
        costmap, grid = load_costmap(args.costmap, args.layer)
        sigma = load_costmap(args.sigma)[0] if args.sigma is not None else None
        p_stuck = None
        if args.p_stuck is not None:
            if grid is not None:
                raise TerrexError("--p-stuck goes with a .npy --costmap; a grid_map JSON carries its p_stuck layer")
            p_stuck = load_costmap(args.p_stuck)[0]
        elif grid is not None and "p_stuck" in grid.layers:
            p_stuck = grid.layers["p_stuck"]
        return PlanInput(costmap, sigma, p_stuck, grid, {"costmap": args.costmap})
    if args.model is None:
        raise TerrexError("--map needs --model (a model folder, or builtin:geometric with --robot)")
    if args.sigma is not None or args.p_stuck is not None:
        raise TerrexError(f"{'--sigma' if args.sigma is not None else '--p-stuck'} goes with --costmap; with --map "
                          "the model gives the layers it has")
    from costmodel.io.importers import read_map_source
    from costmodel.model.costmaps import planning_costmap, resolve_model

    model = resolve_model(args.model, args.robot)
    terrain, _ = read_map_source(args.map)
    costs = planning_costmap(model, terrain)
    if args.risk and costs.sigma is None:
        raise TerrexError(f"--risk {args.risk:g} needs σ, and model {model.name} gives none")
    return PlanInput(costs.mean, costs.sigma, costs.layers.get("p_stuck"), costs.terrain,
                     {"map": args.map, "model": model.name, "robot": model.robot})


def check_failure_options(options: PlanOptions, source: PlanInput, args: argparse.Namespace) -> None:
    """--p-max / --failure-cost without a ``p_stuck`` layer: one error line saying where it comes from."""
    if options.needs_p_stuck and source.p_stuck is None:
        flag = "--p-max" if options.p_max is not None else "--failure-cost"
        where = (f"model {source.what['model']} gives no p_stuck layer" if args.costmap is None else
                 f"{args.costmap} has no p_stuck layer" if source.grid is not None else
                 "give the P(stuck) array with --p-stuck P.npy")
        raise TerrexError(f"{flag} acts on the costmap's p_stuck layer (P(not traversable)): {where}")


def plan_paths(source: PlanInput, starts: list[tuple[int, int]], goal: tuple[int, int], options: PlanOptions) -> list:
    """One path per start: :func:`planner.plan`, or for several starts with a grid method the
    goal's cost-to-go field computed once (:func:`planner.plan_to_goal`)."""
    import planner

    if len(starts) > 1 and not planner.get_method(options.method).continuous:
        return planner.plan_to_goal(
            source.costmap, starts, goal, objective=options.objective, connectivity=options.connectivity,
            corner_cutting=options.corner_cutting, unknown_cost=options.unknown_cost, lethal=options.lethal,
            sigma=source.sigma, risk=options.risk, p_stuck=source.p_stuck, p_max=options.p_max,
            failure_cost=options.failure_cost, time_limit=options.time_limit)
    return [planner.plan(source.costmap, start, goal, sigma=source.sigma, p_stuck=source.p_stuck, options=options)
            for start in starts]


def plan_command(args: argparse.Namespace) -> int:
    import sys

    import planner
    from costmodel import render
    from planner.world import path_yaw

    source = costs_to_plan(args)
    costmap, grid = source.costmap, source.grid
    if (args.world or args.format) and grid is None:
        raise TerrexError(f"{args.costmap}: {'--world' if args.world else '--format'} needs a costmap that carries "
                          f"its grid (terrex costmap --format grid_map, or --map with --model), not a bare .npy")
    if args.format and not args.out:
        raise TerrexError(f"--format {args.format} needs --out")
    if args.format and len(args.start) > 1:
        raise TerrexError(f"--format {args.format} writes one path: give one --start")
    options = plan_options(args)
    check_failure_options(options, source, args)
    geometry = None if grid is None else grid.geometry
    cells = costmap.shape[-2:]
    try:
        if args.world:
            assert geometry is not None  # --world needs a grid (checked above)
            starts = [geometry.cell_on_map(cells, x, y, name="start") for x, y in args.start]
            goal = geometry.cell_on_map(cells, args.goal[0], args.goal[1], name="goal")
        else:
            starts, goal = [as_cell(start, "start") for start in args.start], as_cell(args.goal, "goal")
        paths = plan_paths(source, starts, goal, options)
    except planner.PlanningError as exc:
        raise TerrexError(str(exc)) from None
    if args.png:
        render.paths_figure(costmap, paths, args.png)
    path = paths[0]
    if args.format and path.found:
        xy = geometry.cell_points_to_world(path.points)
        write_path(args.out, args.format, xy, path_yaw(xy), grid, render.cheapest_heading(costmap))
    for start, path in zip(starts, paths):
        if args.json:
            print_json({**source.what, "start": list(start), "goal": list(goal), "risk": args.risk,
                        "headings": int(costmap.shape[0]) if costmap.ndim == 3 else None,
                        **path.to_dict(), **({"png": args.png} if args.png else {}),
                        **({"format": args.format, "out": args.out} if args.format and path.found else {})})
        elif path.found:
            through = "" if path.p_through is None else f", p_through {path.p_through:.4g}"
            print(f"path of {len(path.cells)} cells, {path.objective} cost {path.cost:.6g}{through}, "
                  f"{path.expanded} expanded, {path.seconds:.3f} s ({path.method})")
        if not path.found:
            print(f"terrex: {path.message}", file=sys.stderr)
    return 0 if all(path.found for path in paths) else 1


def write_path(out: str, fmt: str, xy, yaw, grid, costmap) -> None:
    """The path (poses ``xy`` m, headings ``yaw``) as nav_msgs/Path JSON or, for ``mcap``, a
    ROS 2 bag with the map, the costmap and the path."""
    import json
    from pathlib import Path


    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "mcap":
        from costmodel.ros.bags.writer import output_messages, write_bag

        write_bag(target, output_messages(grid, costmap, path_xy=xy, path_yaw=yaw), ros=2, storage="mcap")
        return
    message = ros_outputs.path_message(xy, yaw, grid.frame, ros=1 if fmt == "path_ros1" else 2)
    target.write_text(json.dumps(message, separators=(",", ":")) + "\n", encoding="utf-8")
