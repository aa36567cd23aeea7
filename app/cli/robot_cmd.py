"""`terrex robot add|list|show|remove`: custom robot profiles in a profiles folder.

Other commands take ``--profiles DIR`` (:func:`add_profiles_option`) and find a robot named
by ``--robot`` there when it is not built in (:func:`robot_profile`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list, print_json


def add_profiles_option(parser: argparse.ArgumentParser) -> None:
    """The ``--profiles DIR`` option of every command that takes a robot."""
    parser.add_argument("--profiles", type=Path, metavar="DIR",
                        help="folder of custom robot profiles (default $XDG_CONFIG_HOME/terrex/robots, "
                             "i.e. ~/.config/terrex/robots)")


def robot_profile(name: str, profiles: Path | None):
    """Robot ``name``'s profile: built in, or from the profiles folder (what training and
    transfer take as ``robot``)."""
    from costmodel.io.profiles import find_robot

    return find_robot(name, profiles)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``robot`` command with ``add``, ``list``, ``show`` and ``remove``."""
    parser = subparsers.add_parser("robot", help="custom robot profiles: add, list, show, remove")
    sub = parser.add_subparsers(dest="robot_command", metavar="SUBCOMMAND", required=True)

    add = sub.add_parser(
        "add", help="add a custom robot profile",
        description="Store a custom robot's profile (window, channels, resolution, cost methods, footprint) as "
                    "DIR/NAME.json; train, transfer and import-bag then take --robot NAME.")
    add.add_argument("name", metavar="NAME")
    add.add_argument("--window", metavar="CELLS|Mm",
                     help="observation window: cells per side (8) or metres (0.6m, a whole number of cells); "
                          "default: the fewest cells covering the footprint")
    add.add_argument("--channels", required=True, metavar="LAYERS", help="map layers its sensors give, e.g. elevation,a,b")
    add.add_argument("--methods", required=True, metavar="METHODS",
                     help="cost methods that apply: velocity, slope, difference, angle (comma list)")
    add.add_argument("--footprint", required=True, metavar="L,W", help="body length and width in metres")
    add.add_argument("--resolution", type=float, default=None, metavar="M", help="map cell size, m (default 0.075)")
    add.add_argument("--default-cost", metavar="METHOD", help="cost method trained by default (default: the first)")
    add.add_argument("--kind", help="body kind, e.g. wheeled, tracked, legged (default custom)")
    add.add_argument("--mass", type=float, metavar="KG", help="mass in kg (optional)")
    add.add_argument("--window-frame", choices=("map", "robot"), default=None,
                     help="map: axis-aligned windows (default); robot: windows rotated to the heading")
    add.add_argument("--window-ahead", metavar="CELLS|Mm", default=None,
                     help="robot frame: shift the window this far ahead of the robot (cells or metres; default 0)")
    add.add_argument("--asymmetric", action="store_true",
                     help="the body is not left-right symmetric (no mirror augmentation in training)")
    add.add_argument("--replace", action="store_true", help="replace an existing profile of that name")
    add_profiles_option(add)
    add.set_defaults(func=add_command)

    listing = sub.add_parser("list", help="list the built-in and custom robots")
    listing.add_argument("--json", action="store_true", help="one JSON line with every profile")
    add_profiles_option(listing)
    listing.set_defaults(func=list_command)

    show = sub.add_parser("show", help="print a robot's profile as JSON")
    show.add_argument("name", metavar="NAME")
    add_profiles_option(show)
    show.set_defaults(func=show_command)

    remove = sub.add_parser("remove", help="delete a custom robot's profile")
    remove.add_argument("name", metavar="NAME")
    add_profiles_option(remove)
    remove.set_defaults(func=remove_command)


def _footprint(text: str) -> list:
    from costmodel.io.profiles import ProfileError

    parts = parse_csv_list(text) or []
    if len(parts) != 2:
        raise ProfileError(f"--footprint must be LENGTH,WIDTH in metres, got {text!r}")
    try:
        return [float(part) for part in parts]
    except ValueError:
        raise ProfileError(f"--footprint must be LENGTH,WIDTH in metres, got {text!r}") from None


def add_command(args: argparse.Namespace) -> int:
    from costmodel.io.profiles import ProfileStore, profile_from_dict

    data = {"window": args.window, "channels": parse_csv_list(args.channels),
            "cost_methods": parse_csv_list(args.methods), "footprint": _footprint(args.footprint),
            "default_cost": args.default_cost, "kind": args.kind, "mass": args.mass,
            "window_frame": args.window_frame, "window_ahead": args.window_ahead,
            "mirror_symmetric": not args.asymmetric}
    if args.resolution is not None:
        data["resolution"] = args.resolution
    profile = profile_from_dict(args.name, data)
    path = ProfileStore(args.profiles).add(profile, replace=args.replace)
    print_json({"robot": profile.name, "profile": str(path), **profile.to_dict()})
    return 0


def list_command(args: argparse.Namespace) -> int:
    from costmodel.io.profiles import ProfileStore
    from costmodel.core.robots import ROBOTS

    store = ProfileStore(args.profiles)
    rows = [(profile, "built-in") for profile in ROBOTS.values()]
    rows += [(store.get(name), str(store.path(name))) for name in store.names()]
    if args.json:
        print_json({"robots": [{**profile.to_dict(), "source": source} for profile, source in rows]})
        return 0
    for profile, source in rows:
        print(f"{profile.name:<14} window {profile.window:>3} x {profile.resolution:g} m  "
              f"channels {','.join(profile.channels):<16} costs {','.join(profile.cost_methods):<26} {source}")
    return 0


def show_command(args: argparse.Namespace) -> int:
    from costmodel.io.profiles import ProfileStore

    print_json(ProfileStore(args.profiles).get(args.name).to_dict())
    return 0


def remove_command(args: argparse.Namespace) -> int:
    from costmodel.io.profiles import ProfileStore

    path = ProfileStore(args.profiles).remove(args.name)
    print(f"removed robot {args.name} ({path})")
    return 0
