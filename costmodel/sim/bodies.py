"""The simulated robots' bodies: mass, feet, gait, size, and what limits their walking.

Body frame: x forward, y left, origin at the body centre. Feet are listed in the order the
trajectory's ``feet`` array uses: scarab2 FL, FR, ML, MR, RL, RR; spot FL, FR, RL, RR (the
order of ``costmodel.core.costs.angle_raw``'s diagonals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from costmodel.core.errors import TerrexError

GRAVITY = 9.81  # m/s^2


@dataclass(frozen=True)
class Body:
    """A legged robot as the physics sees it. Lengths in metres, mass in kg, speeds in m/s."""

    name: str
    mass: float
    foot_names: tuple[str, ...]
    feet_xy: tuple[tuple[float, float], ...]   # nominal footholds in the body frame
    foot_radius: float          # contact radius of one foot (pressure on soft ground)
    stance_feet: int            # feet carrying the weight at a time
    duty_factor: float          # fraction of its gait cycle a foot is on the ground
    phase_offsets: tuple[float, ...]  # per foot, fraction of a cycle
    cycle_m: float              # commanded distance per gait cycle (stride = duty * cycle)
    fit_all_feet: bool          # body attitude from all footholds (levelling controller) or stance feet
    attitude_lag_s: float       # time constant with which the body settles on its support
    standing_height: float      # body centre above the support plane
    clearance: float            # belly above the ground: vegetation above it is ploughed
    step_height: float          # how high a swinging foot is lifted
    obstacle_scale: float       # relief that halves the walking speed
    max_obstacle: float         # relief the robot cannot climb at all
    leg_reach: float            # radius over which a leg meets relief
    footprint_radius: float     # radius of the ground under the body that slows it
    front: float                # where the leading legs step, ahead of the centre
    width: float                # frontal width pushing through vegetation
    leg_fraction: float         # share of that width the legs sweep below the belly
    thrust_ratio: float         # sustained horizontal push as a fraction of the weight
    cost_of_transport: float    # walking power / (m g v) on level ground
    v_cmd: float                # the operator's usual commanded speed
    turn_rate: float            # the operator's largest commanded turn rate, rad/s
    gait_irregularity: float    # relative std of the speed from step to step
    gait_ripple: float          # relative speed ripple within one step

    @property
    def weight(self) -> float:
        """m g in newtons."""
        return self.mass * GRAVITY

    @property
    def foot_pressure_kpa(self) -> float:
        """Mean pressure under a supporting foot, kPa."""
        return self.weight / (self.stance_feet * np.pi * self.foot_radius ** 2) / 1000.0

    def gait(self, commanded_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foot offsets along body x (m, ``[N, F]``) and stance mask for the commanded distance walked.

        In stance a foot moves back by one stride relative to the body (it stays put on the
        ground when the body advances as commanded, and slips when the body is slowed); in
        swing it moves forward again.
        """
        phase = (np.asarray(commanded_m)[:, None] / self.cycle_m + np.asarray(self.phase_offsets)[None]) % 1.0
        stride = self.duty_factor * self.cycle_m
        stance = phase < self.duty_factor
        in_stance = phase / self.duty_factor
        in_swing = (phase - self.duty_factor) / (1.0 - self.duty_factor)
        offset = np.where(stance, stride * (0.5 - in_stance), stride * (in_swing - 0.5))
        return offset, stance


def _ring(radius: float, angles_deg: tuple[float, ...]) -> tuple[tuple[float, float], ...]:
    return tuple((radius * np.cos(np.radians(a)), radius * np.sin(np.radians(a))) for a in angles_deg)


BODIES: dict[str, Body] = {
    # Scarab II (thesis §3.1): 4.8 kg, footholds within a 0.55 m circle, tripod gait
    # (FL, MR, RL together, then FR, ML, RR), small flexible foot caps, slow servos.
    "scarab2": Body(
        name="scarab2", mass=4.8,
        foot_names=("FL", "FR", "ML", "MR", "RL", "RR"),
        feet_xy=_ring(0.20, (45.0, -45.0, 90.0, -90.0, 135.0, -135.0)),
        foot_radius=0.012, stance_feet=3, duty_factor=0.5,
        phase_offsets=(0.0, 0.5, 0.5, 0.0, 0.0, 0.5),
        cycle_m=0.2, fit_all_feet=False, attitude_lag_s=0.1,
        standing_height=0.11, clearance=0.08, step_height=0.04,
        obstacle_scale=0.05, max_obstacle=0.14, leg_reach=0.15,
        footprint_radius=0.2, front=0.15, width=0.55, leg_fraction=0.3,
        thrust_ratio=0.3, cost_of_transport=2.0,
        v_cmd=0.2, turn_rate=0.5, gait_irregularity=0.08, gait_ripple=0.15),
    # Spot (thesis §3.2): 31.7 kg, 1.1 x 0.5 m, 0.6 m tall, crawl gait (three feet down,
    # swing order FL, RR, FR, RL), rubber feet, a controller that levels the body.
    "spot": Body(
        name="spot", mass=31.7,
        foot_names=("FL", "FR", "RL", "RR"),
        feet_xy=((0.35, 0.18), (0.35, -0.18), (-0.35, 0.18), (-0.35, -0.18)),
        foot_radius=0.035, stance_feet=3, duty_factor=0.75,
        phase_offsets=(0.75, 0.25, 0.0, 0.5),
        cycle_m=0.4, fit_all_feet=True, attitude_lag_s=0.3,
        standing_height=0.5, clearance=0.35, step_height=0.10,
        obstacle_scale=0.2, max_obstacle=0.35, leg_reach=0.25,
        footprint_radius=0.35, front=0.35, width=0.5, leg_fraction=0.3,
        thrust_ratio=0.3, cost_of_transport=1.0,
        v_cmd=0.5, turn_rate=0.8, gait_irregularity=0.04, gait_ripple=0.05),
}
SIMULATED_ROBOTS: tuple[str, ...] = tuple(BODIES)


def get_body(robot: str) -> Body:
    """The body of a simulated robot; a clear error names the simulated ones."""
    try:
        return BODIES[robot]
    except KeyError:
        raise TerrexError(f"robot {robot!r} is not simulated (simulated robots: {', '.join(BODIES)})") from None
