"""`terrex import-pioneer`: the public Pioneer 3AT runs (data/chavez2018) as Terrex run files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cli.common import print_json

PATHS_AREA = "rails2"  # the area drawn in the paths figure: rails slow and tilt the robot


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import-pioneer`` command."""
    parser = subparsers.add_parser(
        "import-pioneer", help="turn the Chavez 2018 Pioneer 3AT runs into run files",
        description="Turn each runs/*.csv of DATA_DIR and its heightmaps/NAME.png into a run file of robot "
                    "pioneer3at (map at 0.075 m, poses at 10 Hz, costs velocity/slope/difference). "
                    "Prints a one-line JSON summary; see docs/pioneer.md.")
    parser.add_argument("data_dir", metavar="DATA_DIR", help="folder holding runs/ and heightmaps/")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the run files (<csv name>.h5)")
    parser.add_argument("--runs", default="*.csv", metavar="GLOB", help="which CSVs of runs/ (default: all)")
    parser.add_argument("--v-cmd", type=float, default=None, metavar="M/S",
                        help="commanded forward speed for the velocity cost (default 0.15, the authors' command)")
    parser.add_argument("--height-scale", action="append", default=[], metavar="NAME=Z",
                        help="height in metres of a white pixel of heightmap NAME, over "
                             "heightmaps/height_scales.csv (repeatable)")
    parser.add_argument("--figures", metavar="DIR",
                        help="also check the heightmap mapping against the measured tilt and write "
                             "pioneer_paths.png and pioneer_tilt.png there")
    parser.set_defaults(func=import_pioneer_command)


def import_pioneer_command(args: argparse.Namespace) -> int:
    from costmodel.core.errors import TerrexError
    from costmodel.datasets.pioneer import V_CMD, import_pioneer

    v_cmd = V_CMD if args.v_cmd is None else args.v_cmd
    if not v_cmd > 0:
        raise TerrexError(f"--v-cmd must be a positive speed in m/s, got {args.v_cmd}")
    skipped: list[str] = []
    heights: dict[str, dict] = {}
    written = import_pioneer(args.data_dir, args.out, pattern=args.runs, v_cmd=v_cmd, skipped=skipped,
                             height_overrides=parse_height_scales(args.height_scale), heights_used=heights)
    for name in skipped:
        print(f"terrex: skipped {name}: shorter than 1 s", file=sys.stderr)
    summary = {"written": len(written), "out": str(args.out), "skipped": skipped, "heights": heights}
    if args.figures:
        summary["tilt_correlations"] = write_figures(Path(args.data_dir), written, Path(args.figures), args.runs)
    print_json(summary)
    return 0


def parse_height_scales(items: list[str]) -> dict[str, float]:
    """``--height-scale NAME=Z`` arguments as ``{NAME: Z}``; a clear error for a malformed one."""
    from costmodel.core.errors import TerrexError

    scales: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            scales[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise TerrexError(f"--height-scale takes NAME=Z (metres), got {item!r}")
    return scales


def write_figures(data_dir: Path, run_files: list[Path], folder: Path, pattern: str) -> dict:
    """The mapping check (returned) and its figures: paths coloured by cost, and tilt scatters."""
    import numpy as np

    from costmodel import read_run, render
    from costmodel.datasets.pioneer import MAPPINGS
    from costmodel.datasets.pioneer_tilt import tilt_correlations, tilt_pairs

    correlations = tilt_correlations(data_dir, pattern=pattern)
    runs = [read_run(path) for path in run_files]
    shown = [run for run in runs if run.area == PATHS_AREA] or runs[:1]
    if shown:
        fig, axes = render.panels(3)
        terrain = shown[0].map
        for ax, method in zip(axes, ("velocity", "slope", "difference")):
            render.draw_grid(ax, terrain.layer("elevation"), terrain, f"{shown[0].area}: {method} cost",
                             "gray", "elevation [m]")
            x = np.concatenate([run.trajectory.x for run in shown])
            y = np.concatenate([run.trajectory.y for run in shown])
            cost = np.concatenate([run.cost(method) for run in shown])
            render.draw_path(ax, x, y, cost, vmin=1.0, vmax=10.0)
        render.save(fig, folder / "pioneer_paths.png")

    predicted, measured = tilt_pairs(data_dir, pattern=pattern)
    fig, axes = render.panels(3)
    for ax, k, name in ((axes[0], 0, "pitch"), (axes[1], 1, "roll")):
        shown_deg = np.degrees(np.stack([predicted[k], measured[k]]))
        inside = (np.abs(shown_deg) < 40).all(axis=0)
        ax.hexbin(*shown_deg[:, inside], gridsize=60, bins="log", extent=(-40, 40, -40, 40), cmap="viridis")
        ax.plot([-40, 40], [-40, 40], color="white", linewidth=0.8)
        ax.set_title(f"{name}: r = {correlations['readme'][name]:.2f} (README mapping)")
        ax.set_xlabel(f"{name} predicted from the heightmap slope [deg]")
        ax.set_ylabel(f"{name} measured [deg]")
        ax.set_aspect("equal")
    names = list(MAPPINGS)
    positions = np.arange(len(names))
    axes[2].bar(positions - 0.2, [correlations[n]["pitch"] for n in names], 0.4, label="pitch")
    axes[2].bar(positions + 0.2, [correlations[n]["roll"] for n in names], 0.4, label="roll")
    axes[2].set_xticks(positions, names, rotation=60, ha="right")
    axes[2].axhline(0, color="black", linewidth=0.8)
    axes[2].set_ylabel("correlation, measured vs predicted")
    axes[2].set_title("candidate heightmap mappings")
    axes[2].legend()
    render.save(fig, folder / "pioneer_tilt.png")
    return correlations
