"""`terrex transfer`: a teacher's model to a student robot."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list, print_json
from app.cli.model_cmd import EpochBar, load_runs
from app.cli.robot_cmd import add_profiles_option, robot_profile
from costmodel.learn.recipe import ARCHITECTURE_IDS

def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``transfer`` command."""
    transfer = subparsers.add_parser(
        "transfer", help="transfer a teacher robot's cost model to a student robot",
        description="Initialise the student's regressor from the teacher's (a name-aware 1x1 adapter when the "
                    "channels differ), freeze the first l layers, retrain on the student's runs with the student's "
                    "window, with the training recipe of 'terrex train' (early stopping and the fall-back toward the "
                    "constant on held-out runs). --frozen auto trains T0, T4, T8 and a direct model on one fold of the "
                    "runs and, when a transfer is 10 % better than direct there, direct and it on the other folds (--folds); it "
                    "keeps that transfer only when it is 10 % better than direct over all folds' held-out runs with "
                    "--confidence; otherwise the direct model is written and 'negative transfer' is reported.")
    transfer.add_argument("--teacher", required=True, type=Path, metavar="MODEL_DIR", help="the teacher's model")
    transfer.add_argument("--data", required=True, nargs="+", metavar="RUN_OR_DIR",
                          help="the student's run files (.h5), or folders of them")
    transfer.add_argument("--robot", required=True,
                          help="the student robot (scarab2, spot, pioneer3at, or a custom one: terrex robot add)")
    transfer.add_argument("--cost", metavar="METHOD", help="the student's cost method (default: the robot's default)")
    transfer.add_argument("--channels", metavar="LAYERS", help="comma list of the student's map layers (default: the robot's)")
    transfer.add_argument("--frozen", default="auto", choices=("0", "4", "8", "auto"),
                          help="layers frozen while retraining (thesis numbering), or auto (default)")
    transfer.add_argument("--epochs", type=int, default=300,
                          help="the most epochs of each training (early stopping usually ends sooner; default 300)")
    transfer.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    transfer.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 0.001)")
    transfer.add_argument("--batch-size", type=int, default=256, help="batch size (default 256)")
    transfer.add_argument("--average-cells", action="store_true",
                          help="one sample per visited cell with the mean cost of its poses")
    transfer.add_argument("--confidence", type=float, default=0.95, metavar="P",
                          help="auto: keep a transfer only when it beats direct with this bootstrap probability")
    transfer.add_argument("--folds", type=int, default=3,
                          help="auto: cross-fitting folds the choice is made on (default 3; fewer when the runs "
                               "hold fewer)")
    transfer.add_argument("--workers", type=int, default=2,
                          help="auto: candidates trained at once in worker processes (default 2; 1: in this process)")
    transfer.add_argument("--architecture", choices=ARCHITECTURE_IDS, default=None,
                          help="the student's (every candidate's) architecture, built on the teacher's kind of "
                               f"network: {ARCHITECTURE_IDS[0]} or {ARCHITECTURE_IDS[2]} from either of them, "
                               f"{ARCHITECTURE_IDS[1]} from {ARCHITECTURE_IDS[1]} (default: the teacher's)")
    transfer.add_argument("--name", help="model name (default ROBOT-METHOD-from-TEACHER)")
    transfer.add_argument("--json", action="store_true", help="print one JSON line summing the result up")
    transfer.add_argument("--out", required=True, type=Path, metavar="MODEL_DIR", help="folder to write the model to")
    add_profiles_option(transfer)
    transfer.set_defaults(func=transfer_command)


class StageBar(EpochBar):
    """The epoch bar over every training of the call, its description naming the current one
    (auto runs four); it stands at the entry's epoch count (a training that stops early moves
    it to the next one's start) and is full when the call ends."""

    def __call__(self, entry: dict) -> None:
        super().__call__(entry)
        self.bar.n = entry["epoch"]
        if entry.get("stage"):
            self.bar.set_description(f"{self.desc} [{entry['stage']}]", refresh=False)
        self.bar.refresh()

    def __exit__(self, kind: object, *exc: object) -> None:
        if kind is None and self.bar is not None:
            self.bar.n = self.bar.total
            self.bar.refresh()
        super().__exit__(kind, *exc)


def transfer_command(args: argparse.Namespace) -> int:
    import costmodel
    from costmodel.core.errors import TerrexError
    from costmodel.learn.parallel import ProcessMap, Sequential, use_training_map
    from costmodel.io.profiles import with_profile
    from costmodel.render import plot_learning_curve
    from costmodel.learn.transfer import auto_stages

    profile = robot_profile(args.robot, args.profiles)
    cost = args.cost or profile.default_cost
    teacher = costmodel.load_model(args.teacher)
    runs = load_runs(args.data)
    frozen = args.frozen if args.frozen == "auto" else int(args.frozen)
    trainings = len(auto_stages(args.folds)) if frozen == "auto" else 1
    if args.workers < 1:
        raise TerrexError(f"--workers must be at least 1, got {args.workers}")
    mapper = ProcessMap(args.workers) if frozen == "auto" and args.workers > 1 else Sequential()
    with StageBar(args.epochs * trainings, f"transfer {teacher.name} → {args.robot} {cost}") as progress, \
            use_training_map(mapper):
        model = costmodel.transfer(teacher, runs, robot=profile, cost=cost,
                                   channels=parse_csv_list(args.channels), frozen=frozen, epochs=args.epochs,
                                   seed=args.seed, progress=progress, folds=args.folds, lr=args.lr,
                                   batch_size=args.batch_size, average_cells=args.average_cells, confidence=args.confidence, name=args.name,
                                   architecture_id=args.architecture)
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
        from costmodel.learn.transfer import Selection

        print(Selection(**{key: auto[key] for key in ("choice", "best_transfer", "prob_better", "confidence", "split",
                                                      "validation_groups", "validation_blocks", "min_blocks",
                                                      "folds", "screened_out", "fold0")},
                        scores=auto["validation"]).summary())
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
