"""`terrex transfer` (a teacher's model to a student robot) and `terrex experiment` (the thesis's tables)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list, print_json
from app.cli.model_cmd import EpochBar, load_runs
from app.cli.robot_cmd import add_profiles_option, robot_profile

EXPERIMENTS = ("table1", "table2", "table3", "table4", "pioneer", "efficiency", "generalization")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``transfer`` and ``experiment`` commands."""
    transfer = subparsers.add_parser(
        "transfer", help="transfer a teacher robot's cost model to a student robot",
        description="Initialise the student's regressor from the teacher's (a name-aware 1x1 adapter when the "
                    "channels differ), freeze the first l layers, retrain on the student's runs with the student's "
                    "window. --frozen auto chooses l among 0, 4, 8 and compares with a directly trained model on a "
                    "validation split of the runs; when the transfer is not better, the direct model is written "
                    "and 'negative transfer' is reported.")
    transfer.add_argument("--teacher", required=True, type=Path, metavar="MODEL_DIR", help="the teacher's model")
    transfer.add_argument("--data", required=True, nargs="+", metavar="RUN_OR_DIR",
                          help="the student's run files (.h5), or folders of them")
    transfer.add_argument("--robot", required=True,
                          help="the student robot (scarab2, spot, pioneer3at, or a custom one: terrex robot add)")
    transfer.add_argument("--cost", metavar="METHOD", help="the student's cost method (default: the robot's default)")
    transfer.add_argument("--channels", metavar="LAYERS", help="comma list of the student's map layers (default: the robot's)")
    transfer.add_argument("--frozen", default="auto", choices=("0", "4", "8", "auto"),
                          help="layers frozen while retraining (thesis numbering), or auto (default)")
    transfer.add_argument("--epochs", type=int, default=300, help="epochs of each training (default 300)")
    transfer.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    transfer.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 0.001)")
    transfer.add_argument("--batch-size", type=int, default=256, help="batch size (default 256)")
    transfer.add_argument("--average-cells", action="store_true",
                          help="one sample per visited cell with the mean cost of its poses")
    transfer.add_argument("--confidence", type=float, default=0.95, metavar="P",
                          help="auto: keep a transfer only when it beats direct with this bootstrap probability")
    transfer.add_argument("--name", help="model name (default ROBOT-METHOD-from-TEACHER)")
    transfer.add_argument("--json", action="store_true", help="print one JSON line summing the result up")
    transfer.add_argument("--out", required=True, type=Path, metavar="MODEL_DIR", help="folder to write the model to")
    add_profiles_option(transfer)
    transfer.set_defaults(func=transfer_command)

    experiment = subparsers.add_parser(
        "experiment", help="reproduce one of the thesis's experiments",
        description="Run a protocol of the thesis (Tables 1-4), the Pioneer transfer, the data-efficiency curve or the "
                    "leave-terrain-out generalization protocol on simulated and public runs; write DIR/TABLE.md, "
                    "DIR/results.json and the figures (PNG).")
    experiment.add_argument("name", choices=EXPERIMENTS)
    experiment.add_argument("--quick", action="store_true", help="small pools, few epochs, 3 scenarios (minutes)")
    experiment.add_argument("--json", action="store_true", help="print one JSON line of overall figures")
    experiment.add_argument("--workers", type=int, default=2, help="parallel training processes (default 2)")
    experiment.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                            help="train on Ray instead of --workers processes: alone, a local Ray instance; "
                                 "with auto, HOST:PORT or ray://HOST:PORT, that cluster (docs/scale-out.md)")
    experiment.add_argument("--cache", type=Path, metavar="DIR",
                            help="where run pools and trained models are kept (default ~/.cache/terrex/experiments)")
    experiment.add_argument("--pioneer-data", type=Path, metavar="DIR",
                            help="the chavez2018 folder (default ../shared/data/chavez2018)")
    experiment.add_argument("--out", required=True, type=Path, metavar="DIR")
    experiment.set_defaults(func=experiment_command)


class StageBar(EpochBar):
    """The epoch bar, its description naming the current training (auto runs five)."""

    def __call__(self, entry: dict) -> None:
        super().__call__(entry)
        if entry.get("stage"):
            self.bar.set_description(f"{self.desc} [{entry['stage']}]", refresh=False)


def transfer_command(args: argparse.Namespace) -> int:
    import costmodel
    from costmodel.profiles import with_profile
    from costmodel.training import plot_learning_curve
    from costmodel.transfer_learning import TRANSFER_OPTIONS, auto_stages

    profile = robot_profile(args.robot, args.profiles)
    cost = args.cost or profile.default_cost
    teacher = costmodel.load_model(args.teacher)
    runs = load_runs(args.data)
    frozen = args.frozen if args.frozen == "auto" else int(args.frozen)
    trainings = len(auto_stages(len(runs), TRANSFER_OPTIONS["folds"])) if frozen == "auto" else 1
    with StageBar(args.epochs * trainings, f"transfer {teacher.name} → {args.robot} {cost}") as progress:
        model = costmodel.transfer(teacher, runs, robot=args.robot, cost=cost,
                                   channels=parse_csv_list(args.channels), frozen=frozen, epochs=args.epochs,
                                   seed=args.seed, progress=progress, lr=args.lr, batch_size=args.batch_size,
                                   average_cells=args.average_cells, confidence=args.confidence, name=args.name)
    model = with_profile(model, profile)
    model.save(args.out)
    card = model.card
    curve = plot_learning_curve(card["learning_curve"], args.out / "learning_curve.png",
                                title=f"{model.name}: {model.robot}, {model.cost_method}")
    lineage = card["lineage"]
    auto = lineage.get("auto")
    if args.json:
        print_json({"model": str(args.out), "teacher": (lineage["teacher"] or lineage["rejected_teacher"])["ref"],
                    "choice": auto["choice"] if auto else f"t{lineage['frozen_layers']}",
                    "negative_transfer": card.get("negative_transfer", False),
                    "frozen_layers": lineage["frozen_layers"], "adapter": lineage["adapter"],
                    "validation": auto["validation"] if auto else card["metrics"]["val"]})
        return 0
    if auto:
        from costmodel.transfer_learning import Selection

        print(Selection(**{key: auto[key] for key in ("choice", "best_transfer", "prob_better", "confidence", "split",
                                                      "validation_groups", "validation_blocks")},
                        scores=auto["validation"]).summary())
        if auto["validation_blocks"] < 10:
            print(f"warning: only {auto['validation_blocks']} validation blocks: the choice rests on little data")
    if lineage["teacher"] is not None:
        adapter = lineage["adapter"]
        print(f"student model {model.name} written to {args.out}: teacher {lineage['teacher']['ref']}, "
              f"frozen {lineage['frozen_layers']}, "
              + (f"adapter {len(adapter['from'])} → {len(adapter['to'])} channels" if adapter else "no adapter")
              + f", window {model.window}; learning curve {curve}")
    else:
        print(f"negative transfer: direct model {model.name} written to {args.out} (teacher "
              f"{lineage['rejected_teacher']['ref']} not used); learning curve {curve}")
    return 0


def experiment_command(args: argparse.Namespace) -> int:
    from costmodel.errors import TerrexError
    from costmodel.experiments import run_experiment
    from costmodel.experiments.ray_executor import ray_executor

    if args.workers < 1:
        raise TerrexError(f"--workers must be at least 1, got {args.workers}")
    if args.name == "generalization":
        from costmodel.experiments.generalization import run_generalization

        line = run_generalization(args.out, quick=args.quick, workers=args.workers, cache=args.cache,
                                  pioneer_data=args.pioneer_data, show_progress=True)
        if args.json:
            print_json(line)
        else:
            print("generalization (model / constant RMSE on held-out terrain): " + ", ".join(
                f"{name} {cost} {entry['model']['ratio_to_constant']:.3f}"
                for name, costs in line.items() for cost, entry in costs.items())
                + f"; table {args.out / 'TABLE.md'}")
        return 0
    with ray_executor(args.ray) as executor:
        summary = run_experiment(args.name, args.out, quick=args.quick, workers=args.workers, cache=args.cache,
                                 pioneer_data=args.pioneer_data, show_progress=True, executor=executor)
    if args.json:
        print_json(summary)
        return 0
    rmse = summary["rmse"]
    print(f"{args.name}: {summary['cases']} cases over {summary['scenarios']} scenarios; mean test RMSE "
          + ", ".join(f"{name} {value[0]:.3f}" for name, value in rmse.items())
          + (f"; auto at most {summary['auto_max_excess_over_direct']:+.1%} over direct"
             if summary["auto_max_excess_over_direct"] is not None else "")
          + f"; table {args.out / 'TABLE.md'}")
    return 0
