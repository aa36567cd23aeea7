"""`terrex train`, `terrex eval` and `terrex costmap`: learn a cost model, judge it, apply it."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list, print_json
from app.cli.robot_cmd import add_profiles_option, robot_profile

COSTMAP_FORMATS = ("npy", "grid_map", "grid_map_ros1", "nav2_costmap", "occupancy_grid", "mcap")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train``, ``eval`` and ``costmap`` commands."""
    train = subparsers.add_parser(
        "train", help="train a robot's cost model on run files",
        description="Train the CNN cost regressor (Adam on MAPE) on the poses of run files; write "
                    "MODEL_DIR/model.safetensors, MODEL_DIR/card.json and MODEL_DIR/learning_curve.png.")
    train.add_argument("--data", required=True, nargs="+", metavar="RUN_OR_DIR",
                       help="run files (.h5), or folders whose *.h5 run files are all used")
    train.add_argument("--robot", required=True,
                       help="robot the model is for (scarab2, spot, pioneer3at, or a custom one: terrex robot add)")
    train.add_argument("--cost", metavar="METHOD",
                       help="cost method: velocity, slope, difference, angle (default: the robot's default)")
    train.add_argument("--channels", metavar="LAYERS", help="comma list of map layers (default: the robot's)")
    train.add_argument("--epochs", type=int, default=300, help="training epochs (default 300)")
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--val-fraction", type=float, default=0.2, metavar="F",
                       help="share of runs held out for validation (default 0.2; 0: none)")
    train.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 0.001)")
    train.add_argument("--batch-size", type=int, default=256, help="batch size (default 256)")
    train.add_argument("--average-cells", action="store_true",
                       help="one sample per visited cell with the mean cost of its poses")
    train.add_argument("--name", help="model name (default ROBOT-METHOD)")
    train.add_argument("--out", required=True, type=Path, metavar="MODEL_DIR", help="folder to write the model to")
    add_profiles_option(train)
    train.set_defaults(func=train_command)

    evaluate = subparsers.add_parser(
        "eval", help="RMSE and MAPE of a cost model on run files",
        description="Score the poses of run files with a model and compare with their measured costs "
                    "(RMSE, Eq. 4; MAPE, Eq. 11).")
    evaluate.add_argument("--model", required=True, type=Path, metavar="MODEL_DIR")
    evaluate.add_argument("--data", required=True, nargs="+", metavar="RUN_OR_DIR", help="run files or folders")
    evaluate.add_argument("--json", action="store_true", help='print {"rmse": .., "mape": .., "n": ..}')
    evaluate.set_defaults(func=eval_command)

    costmap = subparsers.add_parser(
        "costmap", help="score every cell of a map with a cost model",
        description="Whole-map costmap of a map or run file, NaN where a cell's window leaves the map or is too "
                    "unknown. A map at another resolution than the model's is resampled to it (docs/formats.md): the "
                    "costmap then lies on the model's grid anchored at the map's origin, in its frame, or with "
                    "--resample-back on the map's own grid. --format: npy (float32 H x W, default), grid_map / "
                    "grid_map_ros1 (grid_map_msgs/GridMap as rosbridge JSON: the map's layers and cost), nav2_costmap "
                    "(nav2_msgs/Costmap JSON), occupancy_grid (nav_msgs/OccupancyGrid JSON), mcap (a ROS 2 bag folder "
                    "with the map, costmap and nav2 costmap topics).")
    costmap.add_argument("--model", required=True, type=Path, metavar="MODEL_DIR",
                         help="a model folder, or builtin:geometric (no training; needs --robot)")
    costmap.add_argument("--robot", help="robot of a built-in model (scarab2, spot, pioneer3at)")
    costmap.add_argument("--map", required=True, type=Path, metavar="MAP_OR_RUN.h5")
    costmap.add_argument("--out", required=True, type=Path, metavar="OUT",
                         help="file to write (.npy, .json), or the bag folder for mcap")
    costmap.add_argument("--format", choices=COSTMAP_FORMATS, default="npy", help="output format (default npy)")
    costmap.add_argument("--resample-back", action="store_true",
                         help="return the costmap on the map's grid when the map was resampled to the model's")
    costmap.add_argument("--free", type=float, default=1.0, metavar="C",
                         help="nav2_costmap, occupancy_grid, mcap: the cost that is free space (default 1)")
    costmap.add_argument("--lethal", type=float, default=10.0, metavar="C",
                         help="nav2_costmap, occupancy_grid, mcap: the cost that is lethal (default 10 = c_max)")
    costmap.add_argument("--inflate", nargs="?", const="footprint", metavar="M",
                         help="nav2_costmap, mcap: mark cells within M metres of a lethal cell 253 (inscribed); "
                              "without M, half the robot's footprint width")
    costmap.add_argument("--png", type=Path, metavar="OUT.png",
                         help="also draw height map and costmap side by side (with the path of a run file)")
    costmap.add_argument("--device", help="torch device, e.g. cuda (default: the CPU)")
    costmap.set_defaults(func=costmap_command)


def run_files(paths: list[str]) -> list[Path]:
    """The run files named by ``paths``: files as given, folders expanded to their sorted *.h5."""
    from costmodel.errors import TerrexError

    files: list[Path] = []
    for text in paths:
        path = Path(text)
        if path.is_dir():
            found = sorted(path.glob("*.h5"))
            if not found:
                raise TerrexError(f"{path}: folder holds no .h5 run files")
            files += found
        elif path.exists():
            files.append(path)
        else:
            raise TerrexError(f"{path}: no such file or folder")
    return files


def load_runs(paths: list[str]) -> list:
    """The runs of :func:`run_files` ``(paths)``, read and validated."""
    from costmodel.h5files import read_run

    return [read_run(path) for path in run_files(paths)]


class EpochBar:
    """A tqdm bar over epochs, shown from the first finished epoch on (so that bad input fails
    with its one error line and no empty bar); call it with each epoch's progress dict."""

    def __init__(self, epochs: int, desc: str) -> None:
        self.epochs, self.desc, self.bar = epochs, desc, None

    def __call__(self, entry: dict) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(total=self.epochs, desc=self.desc, unit="epoch")
        shown = {"loss": f"{entry['loss']:.2f}"}
        if entry["val_loss"] is not None:
            shown.update(val_loss=f"{entry['val_loss']:.2f}", val_rmse=f"{entry['val_rmse']:.3f}")
        self.bar.set_postfix(shown, refresh=False)
        self.bar.update(1)

    def __enter__(self) -> EpochBar:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def train_command(args: argparse.Namespace) -> int:
    import costmodel
    from costmodel.profiles import with_profile
    from costmodel.training import plot_learning_curve

    profile = robot_profile(args.robot, args.profiles)
    cost = args.cost or profile.default_cost
    runs = load_runs(args.data)
    with EpochBar(args.epochs, f"train {args.robot} {cost}") as progress:
        model = costmodel.train(runs, robot=args.robot, cost=cost, channels=parse_csv_list(args.channels),
                                epochs=args.epochs, seed=args.seed, progress=progress, lr=args.lr,
                                batch_size=args.batch_size, val_fraction=args.val_fraction,
                                average_cells=args.average_cells, name=args.name)
    model = with_profile(model, profile)
    model.save(args.out)
    card = model.card
    curve = plot_learning_curve(card["learning_curve"], args.out / "learning_curve.png",
                                title=f"{model.name}: {model.robot}, {model.cost_method}")
    metrics = card["metrics"]
    val = metrics["val"]
    print(f"model {model.name} written to {args.out} ({card['training']['samples']['train']} training samples; "
          f"train RMSE {metrics['train']['rmse']:.3f}"
          + (f", validation RMSE {val['rmse']:.3f} on {val['n']} poses" if val else ", no validation runs")
          + f"); learning curve {curve}")
    return 0


def eval_command(args: argparse.Namespace) -> int:
    import costmodel

    model = costmodel.load_model(args.model)
    scores = costmodel.evaluate(model, load_runs(args.data))
    if args.json:
        print_json(scores)
    else:
        print(f"rmse {scores['rmse']:.4f}  mape {scores['mape']:.2f} %  n {scores['n']}")
    return 0


def costmap_command(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from costmodel.costmaps import resolve_model
    from costmodel.h5files import RUN_FORMAT, file_format, read_map, read_run
    from costmodel.resample import model_costmap

    model = resolve_model(args.model, args.robot)
    run = read_run(args.map) if file_format(args.map) == RUN_FORMAT else None
    terrain = run.map if run is not None else read_map(args.map)
    started = time.perf_counter()
    costs, grid = model_costmap(model, terrain, resample_back=args.resample_back, device=args.device)
    seconds = time.perf_counter() - started
    write_costmap(args.out, args.format, costs, grid, free=args.free, lethal=args.lethal,
                  inflation_m=inflation_radius(args.inflate, model))
    scored = np.isfinite(costs)
    summary = {"costmap": str(args.out), "format": args.format, "shape": list(costs.shape),
               "resolution": grid.resolution, "origin": [grid.origin_x, grid.origin_y], "frame": grid.frame,
               "resampled_from": terrain.resolution if grid is not terrain else None,
               "scored_cells": int(scored.sum()), "seconds": round(seconds, 3)}
    if scored.any():
        summary.update(min=float(costs[scored].min()), mean=float(costs[scored].mean()), max=float(costs[scored].max()))
    if args.png:
        summary["png"] = str(draw_costmap(grid, costs, model, args.png, run))
    print_json(summary)
    return 0


def inflation_radius(option: str | None, model) -> float | None:
    """``--inflate``: None (off), metres, or half the width of the model's robot's footprint
    (the profile in its card, or the built-in robot's)."""
    from costmodel.errors import TerrexError
    from costmodel.robots import ROBOTS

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
                  inflation_m: float | None) -> Path:
    """``costs`` on ``grid`` written as format ``fmt`` (:data:`COSTMAP_FORMATS`)."""
    import json

    import numpy as np

    from costmodel import ros_outputs

    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "npy":
        np.save(path, costs)
    elif fmt == "mcap":
        from costmodel.rosbag.writer import output_messages, write_bag

        write_bag(path, output_messages(grid, costs, free=free, lethal=lethal, inflation_m=inflation_m),
                  ros=2, storage="mcap")
    else:
        message = ros_outputs.costmap_message(fmt, costs, grid, free=free, lethal=lethal, inflation_m=inflation_m)
        path.write_text(json.dumps(message, separators=(",", ":")) + "\n", encoding="utf-8")
    return path


def draw_costmap(terrain, costs, model, path: Path, run=None) -> Path:
    """Height map and costmap side by side; the run's driven path on both when given."""
    from costmodel import render

    fig, (height_ax, cost_ax) = render.panels(2)
    render.draw_grid(height_ax, terrain.layer("elevation"), terrain, "height map", "terrain", "elevation [m]")
    render.draw_grid(cost_ax, costs, terrain, f"costmap: {model.name} ({model.cost_method})", "magma", "cost")
    if run is not None:
        for ax in (height_ax, cost_ax):
            render.draw_path(ax, run.trajectory.x, run.trajectory.y, label="driven path")
            ax.legend(loc="upper right")
    return render.save(fig, path)
