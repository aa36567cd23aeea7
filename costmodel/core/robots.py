"""Robot profiles: what each robot of the team senses, how wide its window is, how it costs.

The window is a property of the robot (SPEC §1): its side ``window_m`` in metres covers the
robot's footprint (and, for a robot-frame window, what lies ahead); ``window`` is that side in
cells at the profile's resolution. ``window_frame`` says whether the window is taken on the
map's grid (``map``, the thesis's axis-aligned windows) or on the grid rotated to the robot's
heading (``robot``, ``costmodel.model.oriented``), and ``window_ahead_m`` how far a robot-frame
window's centre lies ahead of the robot (0: centred on it). A model trained for a robot is
scored with that robot's window; the card records it.

Besides the built-in robots (:data:`ROBOTS`, found by name with :func:`get_robot`), a custom
robot is its profile, passed as a value (``costmodel.io.profiles`` reads them from the CLI's
profiles folder and the service's stored profiles): training, transfer and the experiments
take a robot as a built-in name or a :class:`RobotProfile` (:func:`robot_profile`), and
nothing is registered in the process.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from costmodel.core.errors import ModelError, TerrexError

DEFAULT_RESOLUTION = 0.075  # m per cell (thesis §5.1)
MIN_WINDOW = 6              # cells: the smallest window a profile may have (the CNN's convolutions need it)
WINDOW_FRAMES = ("map", "robot")


def check_frame(frame: str, ahead: int, window: int) -> None:
    """A clear ModelError for an unknown window frame or an ``ahead`` offset (cells) that does
    not fit it: a map-frame window has no heading (0), a robot-frame one shifts 0..window."""
    if frame not in WINDOW_FRAMES:
        raise ModelError(f"window frame must be one of {', '.join(WINDOW_FRAMES)}, got {frame!r}")
    if isinstance(ahead, bool) or not isinstance(ahead, int):
        raise ModelError(f"window_ahead must be an integer number of cells, got {ahead!r}")
    if frame == "map" and ahead != 0:
        raise ModelError("a map-frame window has no heading to look ahead along: window_ahead must be 0")
    if not 0 <= ahead <= window:
        raise ModelError(f"window_ahead must be in 0..{window} cells (the window's width), got {ahead}")


@dataclass(frozen=True)
class RobotProfile:
    """One robot: body, sensing and costing. Lengths in metres, mass in kilograms."""

    name: str
    kind: str                      # "hexapod", "quadruped", "wheeled"
    window_m: float                # side of the square observation window, m
    channels: tuple[str, ...]      # map layers its sensors give, in model input order
    cost_methods: tuple[str, ...]  # cost methods that apply to it
    default_cost: str
    footprint: tuple[float, float]  # length, width (a circle's diameter twice for scarab2)
    mass: float | None              # None: not given (custom profiles; only the simulator needs it)
    resolution: float = DEFAULT_RESOLUTION
    mirror_symmetric: bool = True  # left-right symmetric body: mirrored terrain, mirrored path, same cost
    window_frame: str = "map"      # "map": the map's grid; "robot": rotated to the heading
    window_ahead_m: float = 0.0    # robot frame: the window's centre this far ahead of the robot, m

    def __post_init__(self) -> None:
        check_frame(self.window_frame, self.window_ahead, self.window)

    @property
    def window(self) -> int:
        """Window side in cells at the profile's resolution (``window_m`` rounded)."""
        return round(self.window_m / self.resolution)

    @property
    def window_ahead(self) -> int:
        """The window's forward shift in whole cells (``window_ahead_m`` rounded)."""
        return round(self.window_ahead_m / self.resolution)

    def to_dict(self) -> dict:
        """JSON-friendly form (tuples become lists), with ``window`` and ``window_ahead`` in cells."""
        data = {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self).items()}
        return {**data, "window": self.window, "window_ahead": self.window_ahead}


ROBOTS: dict[str, RobotProfile] = {
    "scarab2": RobotProfile(
        name="scarab2", kind="hexapod", window_m=0.6, channels=("elevation", "a", "b"),
        cost_methods=("velocity", "slope", "difference"), default_cost="velocity",
        footprint=(0.55, 0.55), mass=4.8),
    "spot": RobotProfile(
        name="spot", kind="quadruped", window_m=1.2, channels=("elevation",),
        cost_methods=("angle",), default_cost="angle",
        footprint=(1.1, 0.5), mass=31.7),
    "pioneer3at": RobotProfile(
        name="pioneer3at", kind="wheeled", window_m=0.6, channels=("elevation",),
        cost_methods=("velocity", "slope", "difference"), default_cost="velocity",
        footprint=(0.50, 0.47), mass=12.0),
}


def get_robot(name: str) -> RobotProfile:
    """The profile of built-in robot ``name``; a clear error lists them (a custom robot is
    passed as its :class:`RobotProfile`)."""
    profile = ROBOTS.get(name)
    if profile is None:
        raise TerrexError(f"unknown robot {name!r} (known: {', '.join(ROBOTS)})")
    return profile


def robot_profile(robot: str | RobotProfile) -> RobotProfile:
    """``robot`` as a profile: a :class:`RobotProfile` as it is, a name as the built-in robot's."""
    return robot if isinstance(robot, RobotProfile) else get_robot(robot)
