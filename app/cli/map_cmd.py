"""`terrex map import`, `terrex map resample` and `terrex map show`: bring maps into Terrex,
move them to another resolution, look at them."""

from __future__ import annotations

import argparse

from app.cli.common import print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``map`` command with its ``import``, ``resample`` and ``show`` sub-commands."""
    parser = subparsers.add_parser("map", help="import and show terrain maps")
    sub = parser.add_subparsers(dest="map_command", metavar="SUBCOMMAND", required=True)

    importer = sub.add_parser(
        "import", help="convert a grid_map bag/JSON, point cloud, heightmap PNG or map file to a Terrex map file",
        description="Convert SRC (.bag .json .pcd .npy .png .h5) to a Terrex map file (docs/formats.md). "
                    "Prints a one-line JSON summary of the map.")
    importer.add_argument("src", metavar="SRC", help="map source; its format is read from its content (or suffix)")
    add_format_option(importer)
    importer.add_argument("--out", required=True, metavar="MAP.h5", help="map file to write")
    importer.add_argument("--resolution", type=float, metavar="M",
                          help="cell size in metres: bin size for point clouds (default 0.075), pixel size "
                               "for PNG (required), coarser resampling for grid maps and map files")
    importer.add_argument("--height-scale", type=float, metavar="M",
                          help="PNG only: metres of a white pixel (default 1)")
    importer.set_defaults(func=import_command)

    resampler = sub.add_parser(
        "resample", help="move a map to another resolution",
        description="Resample a map (map or run file, grid_map bag/JSON) to --resolution on a grid anchored at its "
                    "origin: elevation by the maximum, other layers by the mean, a coarse cell unknown when more than "
                    "half of its cells are; a finer grid takes the nearest cell. Point clouds (.pcd, .npy) are binned "
                    "at the resolution directly. Rules: docs/formats.md.")
    resampler.add_argument("src", metavar="SRC", help="map source (.h5 .bag .json .pcd .npy)")
    add_format_option(resampler)
    resampler.add_argument("--resolution", required=True, type=float, metavar="M", help="the new cell size in metres")
    resampler.add_argument("--out", required=True, metavar="MAP.h5", help="map file to write")
    resampler.set_defaults(func=resample_command)

    show = sub.add_parser("show", help="draw a map file's layers as PNG",
                          description="Draw the height map of a map or run file, with a and b panels when present.")
    show.add_argument("map", metavar="MAP", help="map file or run file (.h5), or a JSON map")
    show.add_argument("--png", required=True, metavar="OUT.png", help="image to write")
    show.set_defaults(func=show_command)


def add_format_option(parser: argparse.ArgumentParser) -> None:
    """``--format``: the map format, when the file's content should not decide it."""
    from costmodel.io.importers.sniff import FORMAT_SUFFIXES

    parser.add_argument("--format", choices=tuple(FORMAT_SUFFIXES), metavar="FORMAT",
                        help=f"read SRC as this format ({', '.join(FORMAT_SUFFIXES)}; default: from its content, "
                             "else its suffix)")


def summary(terrain) -> dict:
    """JSON-friendly description of a map: shape, resolution, origin, frame, layers, known cells."""
    import numpy as np

    elevation = terrain.layer("elevation")
    return {
        "shape": list(terrain.shape), "resolution": terrain.resolution,
        "origin": [terrain.origin_x, terrain.origin_y], "frame": terrain.frame, "layers": terrain.channels,
        "known_fraction": round(float(np.isfinite(elevation).mean()), 6),
        "elevation_range": [float(np.nanmin(elevation)), float(np.nanmax(elevation))],
    }


def import_command(args: argparse.Namespace) -> int:
    from costmodel.io.h5files import write_map
    from costmodel.io.importers import import_map

    terrain = import_map(args.src, resolution=args.resolution, height_scale=args.height_scale, format=args.format)
    write_map(args.out, terrain)
    print_json({"map": str(args.out), **summary(terrain)})
    return 0


def resample_command(args: argparse.Namespace) -> int:
    from pathlib import Path

    from costmodel.core.errors import TerrexError
    from costmodel.io.h5files import write_map
    from costmodel.io.importers import import_map, map_format
    from costmodel.core.resample import resample

    if not Path(args.src).is_file():
        raise TerrexError(f"{args.src}: no such file")
    kind = args.format or map_format(args.src)
    if kind == "png":
        raise TerrexError(f"{args.src}: a heightmap PNG has no resolution of its own; use terrex map import "
                          f"--resolution (its pixel size) instead")
    if kind in ("pcd", "npy"):
        terrain = import_map(args.src, resolution=args.resolution, format=kind)  # clouds bin at the resolution
    else:
        terrain = resample(import_map(args.src, format=kind), args.resolution)
    write_map(args.out, terrain)
    print_json({"map": str(args.out), **summary(terrain)})
    return 0


def show_command(args: argparse.Namespace) -> int:
    from costmodel import render
    from costmodel.io.importers import read_map_source

    terrain, _ = read_map_source(args.map)
    terrain.require_known("elevation")
    names = ["elevation"] + [name for name in ("a", "b") if name in terrain.layers]
    fig, axes = render.panels(len(names))
    styles = {"elevation": ("terrain", "elevation [m]"), "a": ("PiYG_r", "Lab a"), "b": ("cividis", "Lab b")}
    for ax, name in zip(axes, names):
        cmap, label = styles[name]
        render.draw_grid(ax, terrain.layer(name), terrain, f"{name} ({terrain.resolution:g} m cells)", cmap, label)
    render.save(fig, args.png)
    print_json({"png": str(args.png), **summary(terrain)})
    return 0
