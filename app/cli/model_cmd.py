"""`terrex train`, `terrex eval` and `terrex costmap`: learn a cost model, judge it, apply it."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list, print_json
from app.cli.robot_cmd import add_profiles_option, robot_profile
from costmodel.ros import outputs as ros_outputs
from costmodel.core.traversability import TRAVERSABLE
from costmodel.ros.outputs import P_STUCK, SIGMA_LAYER_FORMATS

COSTMAP_FORMATS = ("npy", *ros_outputs.COSTMAP_FORMATS, "mcap")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train``, ``eval`` and ``costmap`` commands."""
    from costmodel.ros.outputs import FREE_COST, LETHAL_COST
    from costmodel.learn.recipe import DEFAULT_RECIPE as recipe
    from costmodel.learn.recipe import ARCHITECTURE_IDS, AUTO, DEFAULT_ARCHITECTURES, FALLBACKS, LOSSES

    train = subparsers.add_parser(
        "train", help="train a robot's cost model on run files",
        description="Train the CNN cost regressor on the poses of run files with the recipe of docs/model.md "
                    "(validation on held-out terrains, early stopping, weight decay, window symmetries, the "
                    "constant when the network is no better); write MODEL_DIR/model.safetensors, "
                    "MODEL_DIR/card.json and MODEL_DIR/learning_curve.png.")
    train.add_argument("--data", required=True, nargs="+", metavar="RUN_OR_DIR",
                       help="run files (.h5), or folders whose *.h5 run files are all used")
    train.add_argument("--robot", required=True,
                       help="robot the model is for (scarab2, spot, pioneer3at, or a custom one: terrex robot add)")
    train.add_argument("--cost", metavar="METHOD",
                       help="cost method: velocity, slope, difference, angle (default: the robot's default)")
    train.add_argument("--channels", metavar="LAYERS", help="comma list of map layers (default: the robot's)")
    train.add_argument("--epochs", type=int, default=recipe.epochs,
                       help=f"the most training epochs (default {recipe.epochs}; early stopping ends sooner)")
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--val-fraction", type=float, default=recipe.val_fraction, metavar="F",
                       help=f"share of terrains held out for validation (default {recipe.val_fraction}; 0: none)")
    train.add_argument("--lr", type=float, default=recipe.lr, help=f"learning rate (default {recipe.lr})")
    train.add_argument("--batch-size", type=int, default=recipe.batch_size,
                       help=f"batch size (default {recipe.batch_size})")
    train.add_argument("--weight-decay", type=float, default=recipe.weight_decay,
                       help=f"AdamW weight decay (default {recipe.weight_decay}; 0: Adam)")
    train.add_argument("--loss", choices=LOSSES, default=recipe.loss, help=f"training loss (default {recipe.loss})")
    train.add_argument("--patience", type=int, default=recipe.patience, metavar="EPOCHS",
                       help=f"stop after this many epochs without a better validation RMSE and keep the best "
                            f"epoch (default {recipe.patience}; 0: train every epoch)")
    train.add_argument("--no-augmentation", action="store_true", help="do not train on mirrored/rotated windows")
    train.add_argument("--fallback", choices=(*FALLBACKS, AUTO, "none"), default=recipe.fallback or "none",
                       help="toward the constant (the training mean) when the validation terrains say so: "
                            "constant (when the network is worse), shrink (by the factor with the lowest validation "
                            f"RMSE), none, or auto: the robot's for the cost (default {recipe.fallback})")
    train.add_argument("--average-cells", action="store_true",
                       help="one sample per visited cell with the mean cost of its poses")
    defaults = ", ".join(f"{robot} {cost}: {kind}" for (robot, cost), kind in sorted(DEFAULT_ARCHITECTURES.items()))
    train.add_argument("--architecture", choices=ARCHITECTURE_IDS, default=None,
                       help=f"network: {ARCHITECTURE_IDS[0]} (the thesis CNN), {ARCHITECTURE_IDS[1]} (heading-aware: "
                            f"costmaps of any number of heading bins from one pass) or {ARCHITECTURE_IDS[2]} (a "
                            "map-frame CNN over a heading-aware linear fit; docs/model.md); default the robot's"
                            + (f" ({defaults}; others {ARCHITECTURE_IDS[0]})" if defaults else f" ({ARCHITECTURE_IDS[0]})")
                            + "; an ensemble's members are of it too")
    train.add_argument("--ensemble", type=int, default=1, metavar="M",
                       help="train M members (seeds SEED..SEED+M-1) for a mean and a σ per cell (default 1)")
    train.add_argument("--workers", type=int, default=2, help="parallel processes for ensemble members (default 2)")
    train.add_argument("--name", help="model name (default ROBOT-METHOD)")
    train.add_argument("--out", required=True, type=Path, metavar="MODEL_DIR", help="folder to write the model to")
    add_profiles_option(train)
    train.set_defaults(func=train_command)

    evaluate = subparsers.add_parser(
        "eval", help="RMSE and MAPE of a cost model on run files",
        description="Score the poses of run files with a model and compare with their measured costs "
                    "(RMSE, Eq. 4; MAPE, Eq. 11); a traversability model with the traversable label (AUC, "
                    "Brier score, ECE over 10 bins; predicted = P(not traversable), measured = 1 not "
                    "traversable, 0 traversable, empty where unlabelled).")
    evaluate.add_argument("--model", required=True, type=Path, metavar="MODEL_DIR")
    evaluate.add_argument("--data", required=True, nargs="+", metavar="RUN_OR_DIR", help="run files or folders")
    evaluate.add_argument("--json", action="store_true",
                          help='print {"rmse": .., "mape": .., "n": ..} (a traversability model: auc, brier, ece, n)')
    evaluate.add_argument("--predictions", type=Path, metavar="FILE.csv",
                          help="also write one row per pose: run,t,x,y,yaw,measured,predicted,sigma "
                               "(predicted empty where a pose cannot be scored, sigma where the model has none)")
    evaluate.set_defaults(func=eval_command)

    costmap = subparsers.add_parser(
        "costmap", help="score every cell of a map with a cost model",
        description="Whole-map costmap of a map or run file, NaN where a cell's window leaves the map or is too "
                    "unknown. A map at another resolution than the model's is resampled to it (docs/formats.md): the "
                    "costmap then lies on the model's grid anchored at the map's origin, in its frame, or with "
                    "--resample-back on the map's own grid. --format: npy (float32 H x W, default), grid_map / "
                    "grid_map_ros1 (grid_map_msgs/GridMap as rosbridge JSON: the map's layers and cost), nav2_costmap "
                    "(nav2_msgs/Costmap JSON), occupancy_grid (nav_msgs/OccupancyGrid JSON), mcap (a ROS 2 bag folder "
                    "with the map, costmap and nav2 costmap topics). --heading all gives K x H x W (npy only).")
    costmap.add_argument("--model", required=True, type=Path, metavar="MODEL_DIR",
                         help="a model folder, or builtin:geometric (no training; needs --robot)")
    costmap.add_argument("--robot", help="robot of a built-in model (scarab2, spot, pioneer3at)")
    costmap.add_argument("--map", required=True, type=Path, metavar="MAP",
                         help="a Terrex map or run file (.h5), or a JSON map (Terrex native or grid_map)")
    costmap.add_argument("--out", required=True, type=Path, metavar="OUT",
                         help="file to write (.npy, .json), or the bag folder for mcap")
    costmap.add_argument("--format", choices=COSTMAP_FORMATS, default="npy", help="output format (default npy)")
    costmap.add_argument("--resample-back", action="store_true",
                         help="return the costmap on the map's grid when the map was resampled to the model's")
    costmap.add_argument("--free", type=float, metavar="C",
                         help=f"nav2_costmap, occupancy_grid, mcap: the cost that is free space (default {FREE_COST:g}; "
                              f"a traversability model's P: 0)")
    costmap.add_argument("--lethal-p", type=float, metavar="P",
                         help="nav2_costmap, occupancy_grid, mcap: cells whose P(not traversable) is above P are "
                              "lethal (254 / 100); needs a traversability model, as --model or --stuck-model")
    costmap.add_argument("--stuck-model", type=Path, metavar="MODEL_DIR",
                         help="a traversability model (terrex train --cost traversable) whose p_stuck layer rides "
                              "along: a grid_map layer, and with --lethal-p the lethal cells")
    costmap.add_argument("--lethal", type=float, metavar="C",
                         help=f"nav2_costmap, occupancy_grid, mcap: the cost that is lethal (a traversability "
                              f"model's P: 1; default {LETHAL_COST:g} "
                              "= c_max)")
    costmap.add_argument("--inflate", nargs="?", const="footprint", metavar="M",
                         help="nav2_costmap, mcap: mark cells within M metres of a lethal cell 253 (inscribed); "
                              "without M, half the robot's footprint width")
    costmap.add_argument("--png", type=Path, metavar="OUT.png",
                         help="also draw height map and costmap side by side (with the path of a run file)")
    costmap.add_argument("--device", help="torch device, e.g. cuda (default: the CPU)")
    costmap.add_argument("--heading", default="min", metavar="min|K|all",
                         help="heading bins of a heading-aware or robot-frame model: min (default: the least cost over the "
                              "bins), a bin index k (heading 360k/K degrees), or all (K x H x W)")
    costmap.add_argument("--layer", default="mean", choices=("mean", "sigma"),
                         help="mean cost (default) or its sigma (ensembles)")
    costmap.add_argument("--out-of-range", type=Path, metavar="FLAGS.npy",
                         help="also write a boolean H x W array: cells whose window holds map features outside "
                              "the training range")
    costmap.set_defaults(func=costmap_command)


def run_files(paths: list[str]) -> list[Path]:
    """The run files named by ``paths``: files as given, folders expanded to their sorted *.h5."""
    from costmodel.core.errors import TerrexError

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
    from costmodel.io.h5files import read_run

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
    from costmodel.core.errors import TerrexError
    from costmodel.io.profiles import with_profile
    from costmodel.render import plot_learning_curve

    if args.ensemble < 1 or args.workers < 1:
        raise TerrexError(f"--ensemble and --workers must be at least 1, got {args.ensemble} and {args.workers}")
    profile = robot_profile(args.robot, args.profiles)
    cost = args.cost or profile.default_cost
    runs = load_runs(args.data)
    options = dict(lr=args.lr, batch_size=args.batch_size, val_fraction=args.val_fraction,
                   weight_decay=args.weight_decay, loss=args.loss, patience=args.patience or None,
                   average_cells=args.average_cells, name=args.name, architecture_id=args.architecture)
    if args.no_augmentation:
        options["augmentation"] = None
    options["fallback"] = None if args.fallback == "none" else args.fallback
    common = dict(robot=profile, cost=cost, channels=parse_csv_list(args.channels), epochs=args.epochs,
                  seed=args.seed, **options)
    if args.ensemble > 1:
        from costmodel.learn.ensembles import train_ensemble

        with EpochBar(args.epochs * args.ensemble, f"train {args.robot} {cost} x{args.ensemble}") as progress:
            model = train_ensemble(runs, members=args.ensemble, workers=args.workers, progress=progress, **common)
    else:
        with EpochBar(args.epochs, f"train {args.robot} {cost}") as progress:
            model = costmodel.train(runs, progress=progress, **common)
    if cost == TRAVERSABLE:
        from costmodel.learn.stacking import with_stack

        model = with_stack(model, runs, seed=args.seed, footprint=profile.footprint, options=options)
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
    for line in recipe_notes(card):
        print(line)
    return 0


def recipe_notes(card: dict) -> list[str]:
    """What the recipe decided, for people: the epoch kept, the fall-back, the ensemble's σ."""
    training, notes = card["training"], []
    if training.get("best_epoch"):
        notes.append(f"early stopping: kept epoch {training['best_epoch']} of {training['epochs_run']} run")
    fallback = training.get("fallback") or {}
    if fallback.get("used"):
        notes.append(f"fall-back: the network was no better than the constant on the validation terrains "
                     f"(RMSE {fallback['val_rmse_network']:.3f} vs {fallback['val_rmse_constant']:.3f}); "
                     f"the model predicts the constant {fallback['level']:.3f} everywhere")
    elif fallback.get("alpha", 1.0) < 1.0:
        notes.append(f"shrunk toward the constant {fallback['level']:.3f} by α = {fallback['alpha']:g} (validation RMSE "
                     f"network {fallback['val_rmse_network']:.3f}, constant {fallback['val_rmse_constant']:.3f}, "
                     f"kept {fallback['val_rmse_kept']:.3f})")
    stack = (training.get("calibration") or {}).get("stack")
    if stack:
        brier = ", ".join(f"{name} {_number(value)}" for name, value in stack["left_out_brier"].items())
        notes.append(f"calibration: {stack['chosen']} chosen on {stack['val_poses']} validation poses of "
                     f"{stack['val_terrains']} terrain(s) (left-out Brier score: {brier})")
    ensemble = card.get("ensemble")
    if ensemble:
        fallen = sum(ensemble["member_fallback"])
        notes.append(f"ensemble of {ensemble['members']} (seeds {ensemble['seeds'][0]}..{ensemble['seeds'][-1]}); "
                     f"σ floor {ensemble['sigma_floor']:.3f}" + (f"; {fallen} member(s) fell back to the constant"
                                                                  if fallen else ""))
    return notes


def eval_command(args: argparse.Namespace) -> int:
    import costmodel

    from costmodel.core.traversability import with_label

    model = costmodel.load_model(args.model)
    paths = run_files(args.data)
    runs = load_runs([str(path) for path in paths])
    if model.cost_method == TRAVERSABLE:
        runs = [with_label(run) for run in runs]    # run files written before the label existed
    scores = costmodel.evaluate(model, runs)
    if args.predictions:
        write_predictions(args.predictions, model, paths, runs)
    if args.json:
        print_json(scores)
    elif model.cost_method == TRAVERSABLE:
        print(f"auc {_number(scores['auc'])}  brier {_number(scores['brier'])}  ece {_number(scores['ece'])}  "
              f"not traversable {_number(scores['positive_rate'])}  n {scores['n']}")
    else:
        print(f"rmse {scores['rmse']:.4f}  mape {scores['mape']:.2f} %  n {scores['n']}")
    return 0


def _number(value: float | None) -> str:
    return "—" if value is None else f"{value:.4f}"


PREDICTION_COLUMNS = ("run", "t", "x", "y", "yaw", "measured", "predicted", "sigma")


def write_predictions(path: Path, model, paths: list[Path], runs: list) -> Path:
    """``path``: a CSV with a header row and one row per pose of every run (columns
    :data:`PREDICTION_COLUMNS`; ``run`` is the run file's stem, ``t`` its trajectory time;
    empty fields where there is no number)."""
    import csv

    import numpy as np

    from costmodel.model.predictions import pose_predictions_sigma

    def text(value: float) -> str:
        return repr(float(value)) if np.isfinite(value) else ""

    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(PREDICTION_COLUMNS)
        for file, run in zip(paths, runs):
            predicted, sigma = pose_predictions_sigma(model, run)
            tr, measured = run.trajectory, run.costs.get(model.cost_method)
            for k in range(len(tr)):
                writer.writerow([file.stem, text(tr.t[k]), text(tr.x[k]), text(tr.y[k]), text(tr.yaw[k]),
                                 text(measured[k]) if measured is not None else "", text(predicted[k]),
                                 text(sigma[k]) if sigma is not None and np.isfinite(predicted[k]) else ""])
    return path


def costmap_command(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from costmodel.core.errors import TerrexError
    from costmodel.io.importers import read_map_source
    from costmodel.ros.outputs import FREE_COST, LETHAL_COST
    from app.cli.costmap_output import inflation_radius, stuck_layer, write_costmap
    from costmodel.model.costmaps import resolve_model, score
    from costmodel.model.coverage import out_of_range

    model = resolve_model(args.model, args.robot)
    terrain, run = read_map_source(args.map)
    heading = int(args.heading) if args.heading.lstrip("-").isdigit() else args.heading
    if heading == "all" and args.format != "npy":
        raise TerrexError(f"--heading all gives K x H x W costs, which only --format npy holds; "
                          f"choose --heading min or a bin for {args.format}")
    # mean and σ from one pass where the format carries both
    both = args.format in SIGMA_LAYER_FORMATS and args.layer == "mean" and "sigma" in model.layer_names
    started = time.perf_counter()
    costmap = score(model, terrain, heading=heading, layers=("mean", "sigma") if both else (args.layer,),
                    resample_back=args.resample_back, device=args.device)
    seconds = time.perf_counter() - started
    costs, sigma, grid = costmap.layers[args.layer], costmap.sigma if both else None, costmap.terrain
    classifier = model.cost_method == TRAVERSABLE
    p_stuck = (costs if classifier and args.layer == "mean" else
               stuck_layer(args, terrain, costmap, heading) if args.stuck_model else None)
    free = args.free if args.free is not None else 0.0 if classifier else FREE_COST
    lethal = args.lethal if args.lethal is not None else 1.0 if classifier else LETHAL_COST
    write_costmap(args.out, args.format, costs, grid, free=free, lethal=lethal,
                  inflation_m=inflation_radius(args.inflate, model), sigma=sigma, p_stuck=p_stuck,
                  lethal_p=args.lethal_p, cost_layer=P_STUCK if classifier else "cost")
    scored = np.isfinite(costs)
    summary = {"costmap": str(args.out), "format": args.format, "shape": list(costs.shape),
               "resolution": grid.resolution, "origin": [grid.origin_x, grid.origin_y], "frame": grid.frame,
               "resampled_from": costmap.resampled_from if not costmap.on_map_grid else None,
               "headings": model.headings, "heading": heading, "layer": P_STUCK if classifier else args.layer,
               "scored_cells": int(scored.sum()), "seconds": round(seconds, 3)}
    if scored.any():
        summary.update(min=float(costs[scored].min()), mean=float(costs[scored].mean()), max=float(costs[scored].max()))
    flags = None if args.resample_back else out_of_range(model, grid)
    if flags is not None:
        scored_cells = scored.any(axis=0) if scored.ndim == 3 else scored
        summary["out_of_range_cells"] = int((flags & scored_cells).sum())
        if args.out_of_range:
            np.save(args.out_of_range, flags & scored_cells)
    elif args.out_of_range:
        raise TerrexError(f"model {model.name!r} has no training feature range in its card, or the costmap was "
                          f"moved back to the map's grid (--resample-back)")
    if args.png:
        from costmodel import render

        summary["png"] = str(render.heading_costmaps_figure(grid, costs, model, args.png, run) if heading == "all"
                             else render.costmap_figure(grid, costs, model, args.png, run, heading=heading))
    print_json(summary)
    return 0
