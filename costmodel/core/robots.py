"""Robot profiles: what each robot of the team senses, how wide its window is, how it costs.

The window is a property of the robot (SPEC §1): its side ``window_m`` in metres covers the
robot's footprint (and, for a robot-frame window, what lies ahead); ``window`` is that side in
cells at the profile's resolution. ``window_frame`` says whether the window is taken on the
map's grid (``map``, the thesis's axis-aligned windows) or on the grid rotated to the robot's
heading (``robot``, ``costmodel.model.oriented``), and ``window_ahead_m`` how far a robot-frame
window's centre lies ahead of the robot (0: centred on it). A model trained for a robot is
scored with that robot's window; the card records it.

Besides the built-in robots, custom profiles (``costmodel.io.profiles``: the CLI's profiles
folder, the service's stored profiles) become known to :func:`get_robot`, and so to training
and transfer, once :func:`register_robot` is called with them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from costmodel.core.errors import ModelError, TerrexError

DEFAULT_RESOLUTION = 0.075  # m per cell (thesis §5.1)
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


# custom profiles made known with register_robot (process-wide, like the cell budget)
_REGISTERED: dict[str, RobotProfile] = {}


def register_robot(profile: RobotProfile) -> None:
    """Make custom ``profile`` known to :func:`get_robot` under its name (replacing an earlier
    registration); a built-in robot cannot be replaced."""
    if profile.name in ROBOTS:
        raise TerrexError(f"{profile.name!r} is a built-in robot; choose another name for a custom profile")
    _REGISTERED[profile.name] = profile


def get_robot(name: str) -> RobotProfile:
    """The profile of robot ``name`` (built-in or registered); a clear error lists the known robots."""
    profile = ROBOTS.get(name) or _REGISTERED.get(name)
    if profile is None:
        raise TerrexError(f"unknown robot {name!r} (known: {', '.join([*ROBOTS, *_REGISTERED])})")
    return profile
