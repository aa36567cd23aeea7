"""`terrex import-bag` (a robot's runs from a ROS 1/ROS 2 bag) and `terrex export-bag` (a run
file as a bag)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.common import parse_csv_list, print_json
from app.cli.robot_cmd import add_profiles_option, robot_profile


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import-bag`` and ``export-bag`` commands."""
    importer = subparsers.add_parser(
        "import-bag", help="turn a robot's ROS bag into run files (or list its topics)",
        description="Read a ROS 1 .bag or a ROS 2 bag folder (sqlite3 or MCAP): the trajectory (Odometry or tf), "
                    "the commanded speed (Twist/TwistStamped), the attitude (Imu) and the map (GridMap, or "
                    "PointCloud2 binned to 2.5D); resample the poses to 10 Hz, split at gaps and stops, compute the "
                    "robot's costs and write one run file per piece. Topics left out are found by type when the "
                    "bag has one of that type; 'none' turns an optional one off. Rules: docs/formats.md.")
    importer.add_argument("bag", metavar="BAG", help="ROS 1 .bag file or ROS 2 bag folder")
    importer.add_argument("--list", action="store_true", help="only list the bag's topics (name, type, messages)")
    importer.add_argument("--robot", help="the robot that recorded it (built-in or terrex robot add)")
    importer.add_argument("--out", type=Path, metavar="DIR", help="folder for the run files (BAGNAME_000.h5, ...)")
    importer.add_argument("--odom", metavar="TOPIC", help="nav_msgs/Odometry topic of the trajectory")
    importer.add_argument("--tf", metavar="WORLD,BODY", help="take the trajectory from tf instead: BODY in WORLD")
    importer.add_argument("--cmd", metavar="TOPIC", help="geometry_msgs/Twist or TwistStamped command topic")
    importer.add_argument("--imu", metavar="TOPIC", help="sensor_msgs/Imu topic for roll and pitch ('none': odometry's)")
    importer.add_argument("--map", metavar="TOPIC", help="grid_map_msgs/GridMap topic (its last message is the map)")
    importer.add_argument("--cloud", metavar="TOPIC", help="sensor_msgs/PointCloud2 topic (all clouds binned to 2.5D)")
    importer.add_argument("--map-file", metavar="SRC", help="take the map from a file instead (any terrex map import source)")
    importer.add_argument("--feet", metavar="FRAMES", help="tf frames of the feet in the robot's foot order (angle cost)")
    importer.add_argument("--resolution", type=float, metavar="M", help="map cell size (default: the robot's)")
    importer.add_argument("--area", help="area name in the run files (default: the bag's name)")
    importer.add_argument("--ignore-frames", action="store_true",
                          help="treat the map's, clouds' and trajectory's frames as one (no tf between them)")
    importer.add_argument("--json", action="store_true", help="--list: print the topics as one JSON line")
    add_profiles_option(importer)
    importer.set_defaults(func=import_bag_command)

    exporter = subparsers.add_parser(
        "export-bag", help="write a run file as a ROS bag (odometry, commands, IMU, map)",
        description="Write RUN.h5 as a robot would have recorded it: /odom (nav_msgs/Odometry), /cmd_vel "
                    "(geometry_msgs/Twist), /imu (sensor_msgs/Imu), the map once (/grid_map or /cloud) and the "
                    "feet of a legged run on /tf. For trying import-bag, or replaying a run in RViz or Foxglove.")
    exporter.add_argument("run", metavar="RUN.h5")
    exporter.add_argument("--out", required=True, type=Path, metavar="BAG", help="a .bag file (ROS 1) or a folder (ROS 2)")
    exporter.add_argument("--ros", type=int, choices=(1, 2), default=None, help="ROS version (default: 1 for .bag, else 2)")
    exporter.add_argument("--storage", choices=("sqlite3", "mcap"), default="mcap", help="ROS 2 storage (default mcap)")
    exporter.add_argument("--map-as", choices=("grid_map", "cloud", "none"), default="grid_map",
                          help="the map as a GridMap (default), a PointCloud2 of the cell centres, or not at all")
    exporter.add_argument("--no-imu", action="store_true", help="leave out the /imu topic")
    exporter.set_defaults(func=export_bag_command)


def import_bag_command(args: argparse.Namespace) -> int:
    from costmodel.core.errors import TerrexError
    from costmodel.ros.bags import list_topics

    if args.list:
        topics = list_topics(args.bag)
        if args.json:
            print_json({"bag": args.bag, "topics": [{"name": t.name, "type": t.msgtype, "count": t.count}
                                                    for t in topics]})
        else:
            width = max([len(t.name) for t in topics] + [5])
            for topic in topics:
                print(f"{topic.name:<{width}}  {topic.msgtype:<36} {topic.count:>8}")
        return 0
    if not args.robot or args.out is None:
        raise TerrexError("import-bag needs --robot NAME and --out DIR (or --list)")
    robot = robot_profile(args.robot, args.profiles)
    terrain = None
    if args.map_file:
        from costmodel.io.importers import import_map

        terrain = import_map(args.map_file)
    tf = _pair(args.tf, "--tf", "WORLD,BODY") if args.tf else None
    feet = tuple(parse_csv_list(args.feet)) if args.feet else None
    result = _import(args, robot, tf, feet, terrain)

    from costmodel.io.h5files import write_run

    stem = Path(args.bag.rstrip("/")).stem
    written = []
    for k, run in enumerate(result.runs):
        path = write_run(args.out / f"{stem}_{k:03d}.h5", run)
        written.append({"file": str(path), "poses": len(run.trajectory), "start": round(float(run.trajectory.t[0]), 3),
                        "end": round(float(run.trajectory.t[-1]), 3)})
    terrain = result.runs[0].map
    print_json({"bag": args.bag, "robot": robot.name, "topics": result.topics, "runs": written,
                "dropped": result.dropped, "gaps": result.gaps, "stops": result.stops,
                "map": {"shape": list(terrain.shape), "resolution": terrain.resolution,
                        "origin": [terrain.origin_x, terrain.origin_y], "frame": terrain.frame,
                        "layers": terrain.channels},
                "costs": list(result.runs[0].costs)})
    return 0


def _import(args: argparse.Namespace, robot, tf, feet, terrain):
    from tqdm import tqdm

    from costmodel.ros.bags import import_bag

    bars: list = []

    def total(count: int) -> None:
        bars.append(tqdm(total=count, desc=f"import-bag {robot.name}", unit="msg"))

    def progress(done: int) -> None:
        bars[0].update(done)

    try:
        return import_bag(args.bag, robot, odom=args.odom, tf=tf, cmd=args.cmd, imu=args.imu, map_topic=args.map,
                          cloud=args.cloud, feet=feet, terrain=terrain, resolution=args.resolution, area=args.area,
                          ignore_frames=args.ignore_frames, progress=progress, total=total)
    finally:
        for bar in bars:
            bar.close()


def _pair(text: str, option: str, what: str) -> tuple[str, str]:
    from costmodel.core.errors import TerrexError

    parts = parse_csv_list(text) or []
    if len(parts) != 2:
        raise TerrexError(f"{option} must be {what}, got {text!r}")
    return parts[0], parts[1]


def export_bag_command(args: argparse.Namespace) -> int:
    from costmodel.io.h5files import read_run
    from costmodel.ros.bags.writer import run_messages, write_bag
    from costmodel.sim import BODIES

    run = read_run(args.run)
    ros = args.ros or (1 if args.out.suffix == ".bag" else 2)
    feet = None
    if run.trajectory.feet is not None:
        body = BODIES.get(run.robot)
        count = run.trajectory.feet.shape[1]
        feet = list(body.foot_names) if body is not None and len(body.foot_names) == count else \
            [f"foot{k}" for k in range(count)]
    messages = run_messages(run, ros=ros, imu=not args.no_imu, map_as=args.map_as, feet=feet)
    write_bag(args.out, messages, ros=ros, storage=args.storage)
    print_json({"bag": str(args.out), "ros": ros, "storage": "rosbag1" if ros == 1 else args.storage,
                "messages": len(messages), "poses": len(run.trajectory), "feet": feet})
    return 0
