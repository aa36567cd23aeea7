"""Robot profiles: what each robot of the team senses, how wide its window is, how it costs.

The window width is a property of the robot (SPEC §1): it covers the robot's footprint at
the map resolution. A model trained for a robot is scored with that robot's window.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from costmodel.errors import TerrexError

DEFAULT_RESOLUTION = 0.075  # m per cell (thesis §5.1)


@dataclass(frozen=True)
class RobotProfile:
    """One robot: body, sensing and costing. Lengths in metres, mass in kilograms."""

    name: str
    kind: str                      # "hexapod", "quadruped", "wheeled"
    window: int                    # cells per side of the observation window
    channels: tuple[str, ...]      # map layers its sensors give, in model input order
    cost_methods: tuple[str, ...]  # cost methods that apply to it
    default_cost: str
    footprint: tuple[float, float]  # length, width (a circle's diameter twice for scarab2)
    mass: float
    resolution: float = DEFAULT_RESOLUTION
    mirror_symmetric: bool = True  # left-right symmetric body: mirrored terrain, mirrored path, same cost

    def to_dict(self) -> dict:
        """JSON-friendly form (tuples become lists)."""
        return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self).items()}


ROBOTS: dict[str, RobotProfile] = {
    "scarab2": RobotProfile(
        name="scarab2", kind="hexapod", window=8, channels=("elevation", "a", "b"),
        cost_methods=("velocity", "slope", "difference"), default_cost="velocity",
        footprint=(0.55, 0.55), mass=4.8),
    "spot": RobotProfile(
        name="spot", kind="quadruped", window=16, channels=("elevation",),
        cost_methods=("angle",), default_cost="angle",
        footprint=(1.1, 0.5), mass=31.7),
    "pioneer3at": RobotProfile(
        name="pioneer3at", kind="wheeled", window=8, channels=("elevation",),
        cost_methods=("velocity", "slope", "difference"), default_cost="velocity",
        footprint=(0.50, 0.47), mass=12.0),
}


def get_robot(name: str) -> RobotProfile:
    """The profile of robot ``name``; a clear error lists the known robots."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise TerrexError(f"unknown robot {name!r} (known: {', '.join(ROBOTS)})") from None
