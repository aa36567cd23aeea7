"""`terrex plan`: a minimal-cost path on a costmap (.npy, or a map scored by a model), as JSON
and/or a PNG over the costmap."""

from __future__ import annotations

import argparse

from app.cli.common import print_json
from costmodel.errors import TerrexError

# planner.objectives.OBJECTIVES, repeated: importing planner loads numba, which `terrex --help` avoids
OBJECTIVES = ("cell_sum", "cost_distance")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` command."""
    parser = subparsers.add_parser(
        "plan", help="plan a minimal-cost path on a costmap",
        description="Plan from START to GOAL (row,col cells; row 0 is the bottom row) on a costmap saved "
                    "with numpy.save ([H, W], or [K, H, W] for K heading bins), or on a map scored by a model "
                    "(--map with --model, e.g. builtin:geometric --robot spot). NaN cells are unknown (blocked "
                    "unless --unknown-cost). Exit status 0 when a path is found, 1 on bad input or when there is "
                    "no path. Semantics: docs/planner.md.")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--costmap", metavar="COST.npy", help="costmap (.npy): [H, W] or oriented [K, H, W]")
    source.add_argument("--map", metavar="MAP_OR_RUN.h5", help="a map (or run) file to score with --model")
    parser.add_argument("--model", metavar="MODEL_DIR", help="with --map: a model folder or builtin:geometric")
    parser.add_argument("--robot", help="with --map: the robot (needed by builtin:geometric)")
    parser.add_argument("--sigma", metavar="SIGMA.npy", help="σ of --costmap, same shape (for --risk)")
    parser.add_argument("--risk", type=float, default=0.0, metavar="KAPPA",
                        help="plan on mean + KAPPA x sigma (default 0; sigma from --sigma or the model)")
    parser.add_argument("--start", required=True, metavar="R,C", type=cell_arg, help="start cell")
    parser.add_argument("--goal", required=True, metavar="R,C", type=cell_arg, help="goal cell")
    parser.add_argument("--objective", choices=OBJECTIVES, default=None,
                        help="cell_sum: sum of the visited cells' costs (SPEC Eq. 2, default for grid "
                             "methods); cost_distance: step length x mean cost of its two cells (default "
                             "for ompl:* methods)")
    parser.add_argument("--method", default="astar", metavar="METHOD",
                        help="astar (default), dijkstra, or ompl:bitstar, ompl:rrtstar, ... (continuous)")
    parser.add_argument("--connectivity", type=int, choices=(4, 8), default=8, help="grid neighbours (default 8)")
    parser.add_argument("--no-corner-cutting", dest="corner_cutting", action="store_false",
                        help="forbid a diagonal step past a blocked axial neighbour")
    parser.add_argument("--lethal", type=float, metavar="X", help="cells costing X or more are impassable")
    parser.add_argument("--unknown-cost", type=float, metavar="X", help="cost of NaN cells (default: impassable)")
    parser.add_argument("--time-limit", type=float, metavar="S",
                        help="seconds the search may take (OMPL default 1; grid: none)")
    parser.add_argument("--seed", type=int, help="random seed of OMPL planners")
    parser.add_argument("--json", action="store_true", help="print the path as one JSON line")
    parser.add_argument("--png", metavar="OUT.png", help="draw the path over the costmap")
    parser.set_defaults(func=plan_command)


def cell_arg(text: str) -> tuple[int, int]:
    """``"12,40"`` → ``(12, 40)``."""
    parts = text.split(",")
    try:
        row, col = (int(part) for part in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROW,COL integers, got {text!r}") from None
    return row, col


def load_costmap(path: str):
    """A costmap ``[H, W]`` or ``[K, H, W]`` from a .npy file (never unpickled)."""
    import numpy as np

    with open(path, "rb") as handle:
        magic = handle.read(6)
    if magic != b"\x93NUMPY":
        raise TerrexError(f"{path}: not a .npy file (save the costmap with numpy.save)")
    try:
        costmap = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise TerrexError(f"{path}: unreadable .npy file ({exc})") from None
    if costmap.ndim not in (2, 3):
        raise TerrexError(f"{path}: costmap must be a 2-D [H, W] or 3-D [K, H, W] array, got shape {costmap.shape}")
    return costmap


def costs_to_plan(args: argparse.Namespace):
    """``(costmap, sigma, what)``: from --costmap (and --sigma), or --map scored by --model."""
    if args.costmap is not None:
        if args.model is not None or args.robot is not None:
            raise TerrexError("--model and --robot go with --map, not --costmap")
        sigma = load_costmap(args.sigma) if args.sigma is not None else None
        return load_costmap(args.costmap), sigma, {"costmap": args.costmap}
    if args.model is None:
        raise TerrexError("--map needs --model (a model folder, or builtin:geometric with --robot)")
    if args.sigma is not None:
        raise TerrexError("--sigma goes with --costmap; with --map the model gives σ when it has one")
    from costmodel.costmaps import planning_costmap, resolve_model
    from costmodel.h5files import read_map

    model = resolve_model(args.model, args.robot)
    costs = planning_costmap(model, read_map(args.map))
    if args.risk and costs.sigma is None:
        raise TerrexError(f"--risk {args.risk:g} needs σ, and model {model.name} gives none")
    return costs.mean, costs.sigma, {"map": args.map, "model": model.name, "robot": model.robot}


def plan_command(args: argparse.Namespace) -> int:
    import sys

    import planner

    costmap, sigma, what = costs_to_plan(args)
    try:
        path = planner.plan(costmap, args.start, args.goal, objective=args.objective,
                            connectivity=args.connectivity, method=args.method,
                            corner_cutting=args.corner_cutting, unknown_cost=args.unknown_cost,
                            lethal=args.lethal, time_limit=args.time_limit, seed=args.seed,
                            sigma=sigma, risk=args.risk)
    except planner.PlanningError as exc:
        raise TerrexError(str(exc)) from None
    if args.png:
        draw(costmap, [path], args.png)
    if args.json:
        print_json({**what, "start": list(args.start), "goal": list(args.goal), "risk": args.risk,
                    "headings": int(costmap.shape[0]) if costmap.ndim == 3 else None,
                    **path.to_dict(), **({"png": args.png} if args.png else {})})
    elif path.found:
        print(f"path of {len(path.cells)} cells, {path.objective} cost {path.cost:.6g}, "
              f"{path.expanded} expanded, {path.seconds:.3f} s ({path.method})")
    if not path.found:
        print(f"terrex: {path.message}", file=sys.stderr)
        return 1
    return 0


def draw(costmap, paths, png: str, title: str | None = None) -> None:
    """The costmap in cell units (row 0 at the bottom, unknown cells blank; an oriented one as its
    cheapest heading) with each found path of ``paths`` and the start and goal of the first."""
    import numpy as np

    from costmodel import render
    from costmodel.terrain_map import TerrainMap

    values = np.asarray(costmap, dtype=np.float32)
    if values.ndim == 3:
        with np.errstate(invalid="ignore"):
            values = np.fmin.reduce(values, axis=0)
    grid = TerrainMap(layers={"cost": values}, resolution=1.0)
    fig, (ax,) = render.panels(1, size=7.0)
    finite = values[np.isfinite(values)]
    title = title or ", ".join(f"{path.method} path, {path.objective}" for path in paths[:1])
    render.draw_grid(ax, values, grid, title, cmap="viridis", label="cost",
                     vmin=float(finite.min()) if finite.size else None,
                     vmax=float(np.percentile(finite, 99)) if finite.size else None)
    ax.set_xlabel("col")
    ax.set_ylabel("row")
    found = [path for path in paths if path.found]
    for path, color in zip(found, ("red", "white", "orange", "cyan")):
        points = path.points + 0.5  # cell (r, c) spans [r, r+1] x [c, c+1] in these axes
        render.draw_path(ax, points[:, 1], points[:, 0], color=color,
                         label=f"{path.method}: cost {path.cost:.4g}")
    if found:
        ends = found[0].points + 0.5
        ax.plot(ends[0, 1], ends[0, 0], "o", color="white", markeredgecolor="black", label="start")
        ax.plot(ends[-1, 1], ends[-1, 0], "*", color="white", markeredgecolor="black",
                markersize=12, label="goal")
        ax.legend(loc="upper left", fontsize=8)
    render.save(fig, png)
