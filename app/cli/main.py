"""Entry point of the `terrex` console script.

Each command module exposes ``register(subparsers)`` which adds its sub-commands and sets
``func`` (called with the parsed arguments, returns an exit status or None). Command modules
import heavy libraries (torch, h5py, ...) inside their handlers so that ``terrex --help``
stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from costmodel.core import budget
from costmodel.core.errors import TerrexError

# One line per command module; each adds its own sub-commands.
COMMAND_MODULES: tuple[str, ...] = (
    "app.cli.map_cmd",
    "app.cli.pioneer_cmd",
    "app.cli.simulate_cmd",
    "app.cli.serve_cmd",
    "app.cli.model_cmd",
    "app.cli.plan_cmd",
    "app.cli.transfer_cmd",
    "app.cli.experiment_cmd",
    "app.cli.robot_cmd",
    "app.cli.bag_cmd",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every command module registered."""
    parser = argparse.ArgumentParser(
        prog="terrex",
        description="Learned terrain costmaps, transfer between robots, minimal-cost planning.",
    )
    parser.add_argument("--max-cells", dest="budget_cells", type=int, metavar="N",
                        help=f"cell budget: the largest map (rows x columns) any command reads or builds; "
                             f"inputs and outputs may hold {budget.OUTPUT_FACTOR} x N values (default "
                             f"${budget.ENV_VAR} or {budget.DEFAULT_MAX_CELLS} = 4096 x 4096)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; bad input ends in one ``terrex: error: ...`` line and exit status 1."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        if args.budget_cells is not None:
            budget.set_max_cells(args.budget_cells)
            os.environ[budget.ENV_VAR] = str(args.budget_cells)  # for the processes it starts (jobs)
        budget.max_cells()  # a malformed TERREX_MAX_CELLS is an error before any work
        status = args.func(args)
    except TerrexError as exc:
        print(f"terrex: error: {exc}", file=sys.stderr)
        return 1
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"terrex: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("terrex: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())
