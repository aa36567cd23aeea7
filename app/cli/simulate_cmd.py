"""`terrex simulate` (simulated run files) and `terrex demo` (both robots on one terrain, PNGs)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `simulate` and `demo` commands."""
    sim = subparsers.add_parser(
        "simulate", help="simulate robot roll-outs on procedural terrain and write run files",
        description="Simulate roll-outs of a robot, each on its own procedural terrain, and write one "
                    "run file (HDF5) per roll-out. Same seed, same files.")
    sim.add_argument("--robot", required=True, help="simulated robot: scarab2 or spot")
    sim.add_argument("--runs", type=int, default=1, help="number of roll-outs (default 1)")
    sim.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sim.add_argument("--out", required=True, type=Path, help="folder for the run files")
    sim.add_argument("--areas", help="comma list of areas to use (default all: hall,room,chiffon,stones,"
                                     "grass,slope,steps)")
    sim.add_argument("--size-m", type=float, default=20.0, help="side of the square map in metres (default 20)")
    sim.add_argument("--truth", action="store_true",
                     help="also store the ground truth /truth/<method> (expected measured cost per cell and "
                          "heading bin; Monte Carlo, minutes per run: docs/simulator.md); never read by training")
    sim.add_argument("--truth-headings", type=int, default=16, metavar="K", help="heading bins of the truth (default 16)")
    sim.add_argument("--truth-draws", type=int, default=8, metavar="M",
                     help="Monte-Carlo draws per truth entry (default 8)")
    sim.set_defaults(func=_simulate)

    demo = subparsers.add_parser(
        "demo", help="simulate both robots on one terrain and write PNGs of the costs",
        description="Simulate scarab2 and spot on one terrain; write their run files, a PNG of the map "
                    "(height, colour) with both driven paths coloured by cost, and a PNG of the mean "
                    "cost of each area for each robot.")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    demo.set_defaults(func=_demo)


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from costmodel.core.errors import TerrexError
    from costmodel.io.h5files import write_run
    from costmodel.sim import iter_rollouts, truth_fields

    if args.truth and (args.truth_headings < 1 or args.truth_draws < 2):
        raise TerrexError(f"--truth-headings must be >= 1 and --truth-draws >= 2, got {args.truth_headings} "
                          f"and {args.truth_draws}")
    rollouts = iter_rollouts(args.robot, args.runs, args.seed, areas=parse_csv_list(args.areas), size_m=args.size_m)
    written = 0
    for i, (terrain, run) in enumerate(tqdm(rollouts, total=args.runs, desc=f"simulate {args.robot}", unit="run")):
        truth = None
        if args.truth:
            with tqdm(total=100, desc=f"truth of run {i}", unit="%", leave=False) as bar:
                fields = truth_fields(terrain, args.robot, headings=args.truth_headings, draws=args.truth_draws,
                                      progress=lambda done: bar.update(round(100 * done) - bar.n))
            truth = {method: field.layer() for method, field in fields.items()}
        write_run(args.out / f"{args.robot}_seed{args.seed}_{i:03d}.h5", run, truth=truth)
        written += 1
    print(f"wrote {written} run file(s) of {args.robot} to {args.out}" + (" with their truth" if args.truth else ""))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from costmodel.sim.demo import write_demo

    for path in write_demo(args.out, seed=args.seed):
        print(f"wrote {path}")
    return 0
