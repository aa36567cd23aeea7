"""`terrex experiment`: the thesis's tables, the Pioneer and data-efficiency protocols and the
leave-terrain-out generalization protocol (docs/results.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import print_json
from costmodel.learn.recipe import ARCHITECTURE_IDS

# The public data sets beside the repository (DEVELOPERS.md: ../shared/data), unless --data-dir says otherwise.
DEFAULT_DATA_DIR = Path(__file__).resolve().parents[3] / "shared" / "data"
EXPERIMENTS = ("table1", "table2", "table3", "table4", "pioneer", "efficiency", "generalization")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``experiment`` command."""
    experiment = subparsers.add_parser(
        "experiment", help="reproduce one of the thesis's experiments",
        description="Run a protocol of the thesis (Tables 1-4), the Pioneer transfer, the data-efficiency curve or the "
                    "leave-terrain-out generalization protocol on simulated and public runs; write DIR/TABLE.md, "
                    "DIR/results.json and the figures (PNG).")
    experiment.add_argument("name", choices=EXPERIMENTS)
    sizes = experiment.add_mutually_exclusive_group()
    sizes.add_argument("--quick", dest="preset", action="store_const", const="quick", default="full",
                       help="small pools, few epochs, 3 scenarios (minutes)")
    sizes.add_argument("--smoke", dest="preset", action="store_const", const="smoke",
                       help="the smallest run of every step: tiny pools, 2-4 epochs, 2 scenarios; a check of an "
                            "install, not figures to quote")
    experiment.add_argument("--scenarios", type=int, metavar="N",
                            help="a reduced preset: only the first N scenarios (TABLE.md says so)")
    experiment.add_argument("--json", action="store_true", help="print one JSON line of overall figures")
    experiment.add_argument("--workers", type=int, default=2, help="parallel training processes (default 2)")
    experiment.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                            help="train on Ray instead of --workers processes: alone, a local Ray instance; "
                                 "with auto, HOST:PORT or ray://HOST:PORT, that cluster (docs/scale-out.md)")
    experiment.add_argument("--cache", type=Path, metavar="DIR",
                            help="where run pools and trained models are kept (default ~/.cache/terrex/experiments)")
    experiment.add_argument("--data-dir", type=Path, metavar="DIR", default=DEFAULT_DATA_DIR,
                            help="the public data sets' folder (default ../shared/data beside the repository)")
    experiment.add_argument("--pioneer-data", type=Path, metavar="DIR",
                            help="the chavez2018 folder (default DATA_DIR/chavez2018)")
    experiment.add_argument("--architecture", choices=(*ARCHITECTURE_IDS, "default"), default=None,
                            help="the transfer protocols' models (teachers, direct students, transfers): "
                                 f"default {ARCHITECTURE_IDS[0]}, the thesis network; 'default' is each robot's "
                                 "default architecture (a row whose student's would be another kind of network "
                                 "than its teacher's takes the teacher's; docs/results.md)")
    experiment.add_argument("--beside", type=Path, metavar="RESULTS_JSON",
                            help="another run's results.json of the same protocol (the thesis network's) that "
                                 "TABLE.md compares this run with")
    experiment.add_argument("--out", required=True, type=Path, metavar="DIR")
    experiment.set_defaults(func=experiment_command)


def experiment_command(args: argparse.Namespace) -> int:
    from costmodel.core.errors import TerrexError
    from costmodel.experiments.ray_executor import ray_executor

    if args.workers < 1:
        raise TerrexError(f"--workers must be at least 1, got {args.workers}")
    pioneer_data = args.pioneer_data or args.data_dir / "chavez2018"
    if args.name == "generalization":
        for flag, value in (("--scenarios", args.scenarios), ("--architecture", args.architecture),
                            ("--beside", args.beside)):
            if value is not None:
                raise TerrexError(f"{flag} applies to the transfer protocols, not generalization")
        from costmodel.experiments.generalization_run import run_generalization

        line = run_generalization(args.out, preset=args.preset, workers=args.workers, cache=args.cache,
                                  pioneer_data=pioneer_data, show_progress=True)
        if args.json:
            print_json(line)
        else:
            print("generalization (model / constant RMSE on held-out terrain): " + ", ".join(
                f"{name} {cost} {entry['model']['ratio_to_constant']:.3f}"
                for name, costs in line.items() for cost, entry in costs.items())
                + f"; table {args.out / 'TABLE.md'}")
        return 0
    with ray_executor(args.ray) as executor:
        # imported once Ray answers: a wrong --ray address is refused before the protocols' modules load
        from costmodel.experiments import run_experiment

        summary = run_experiment(args.name, args.out, preset=args.preset, workers=args.workers, cache=args.cache,
                                 pioneer_data=pioneer_data, show_progress=True, executor=executor,
                                 scenarios=args.scenarios, architecture=args.architecture, beside=args.beside)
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
