"""A human operator driving a robot: smooth turns toward chosen goals in several areas,
wandering heading, slowing for sharp turns, backing out when the robot is stuck, and never
leaving the map.

The operator picks a goal in another patch (nearer patches more often), steers toward it at
a bounded turn rate with a slowly wandering error (an Ornstein-Uhlenbeck turn-rate noise),
commands a speed around the robot's usual one, and when the look-ahead point nears the edge
of the map turns toward the map's centre until facing it. The robot makes the fraction of
the command the terrain allows (``TerrainResponse.speed_factor``), with step-to-step gait
variation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from costmodel.core.run import POSE_RATE_HZ
from costmodel.sim.physics import TerrainResponse
from costmodel.sim.seeds import stream
from costmodel.sim.terrain import SimTerrain

EDGE_MARGIN_M = 1.2       # the operator keeps the body this far from the map edge
GOAL_MARGIN_M = 2.0       # goals lie at least this far inside the map edge
WALL_M = 0.3             # the body never gets closer to the map edge than this
GOAL_RADIUS_M = 0.6
GOAL_TIMEOUT_S = 60.0
START_TRIES = 100
STUCK_WINDOW_S = 3.0      # progress below STUCK_PROGRESS of the commanded distance over this: stuck
STUCK_PROGRESS = 0.1
STUCK_COOLDOWN_S = 4.0
BACKTRACK_M = 1.5         # when stuck, head back to the last place this far behind (or this far away)
TURN_NOISE_TAU_S = 2.0
GAIT_NOISE_TAU_S = 0.5


@dataclass(frozen=True)
class DrivenPath:
    """Ground-truth body path at the pose rate: ``t`` s, ``x, y`` m, ``yaw`` rad, ``v_cmd`` m/s,
    ``commanded_m`` the distance commanded so far (the gait advances with it)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v_cmd: np.ndarray
    commanded_m: np.ndarray


def _wrap(angle: float) -> float:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


class _Goals:
    """Goal picking: a random cell of another patch, nearer patches preferred."""

    def __init__(self, terrain: SimTerrain, rng: np.random.Generator, margin_m: float) -> None:
        self.rng = rng
        self.terrain = terrain
        res = terrain.map.resolution
        n = terrain.map.shape[0]
        centres = (np.arange(n) + 0.5) * res
        inner = (centres >= margin_m) & (centres <= n * res - margin_m)
        usable = inner[:, None] & inner[None, :]
        self.cells = [np.flatnonzero(usable & (terrain.patch == k)) for k in range(len(terrain.patch_areas))]
        x, y = np.meshgrid(centres, centres)
        self.centroids = np.array([(x.ravel()[c].mean(), y.ravel()[c].mean()) if c.size else (np.inf, np.inf)
                                   for c in self.cells])

    def patch_at(self, x: float, y: float) -> int:
        res = self.terrain.map.resolution
        n = self.terrain.map.shape[0]
        return int(self.terrain.patch[min(max(int(y / res), 0), n - 1), min(max(int(x / res), 0), n - 1)])

    def pick(self, x: float, y: float) -> tuple[float, float]:
        current = self.patch_at(x, y)
        distance = np.hypot(self.centroids[:, 0] - x, self.centroids[:, 1] - y)
        weight = np.where([c.size > 0 for c in self.cells], np.exp(-distance / 8.0), 0.0)
        if np.count_nonzero(weight) > 1:
            weight[current] = 0.0
        k = int(self.rng.choice(len(weight), p=weight / weight.sum()))
        cell = int(self.rng.choice(self.cells[k]))
        res = self.terrain.map.resolution
        n = self.terrain.map.shape[1]
        return (cell % n + 0.5) * res, (cell // n + 0.5) * res

    def start(self, walkable: np.ndarray) -> tuple[float, float]:
        """A start cell where the robot can walk (``walkable`` speed factor at least 0.5): the
        operator sets the robot down where it can move, not in a meadow that swallows it."""
        res = self.terrain.map.resolution
        n = self.terrain.map.shape[1]
        patches = [i for i, c in enumerate(self.cells) if c.size]
        best, best_factor = 0, -1.0
        for _ in range(START_TRIES):
            cell = int(self.rng.choice(self.cells[int(self.rng.choice(patches))]))
            factor = float(walkable.flat[cell])
            if factor > best_factor:
                best, best_factor = cell, factor
            if factor >= 0.5:
                break
        return (best % n + 0.5) * res, (best // n + 0.5) * res


def drive(terrain: SimTerrain, response: TerrainResponse, seed: int, duration_s: float) -> DrivenPath:
    """Simulate the operator and the robot for ``duration_s`` at ``POSE_RATE_HZ``.

    The goals come from a stream shared by all robots: with one seed on one terrain every robot
    starts at the same place and heads for the same first goal (the later goals diverge as the
    robots fare differently), which makes runs of different robots comparable.
    """
    body = response.body
    rng = stream(seed, "run", body.name, "operator")
    dt = 1.0 / POSE_RATE_HZ
    n = int(round(duration_s * POSE_RATE_HZ))
    size = terrain.map.size_m[0]
    # On small maps the margins shrink with the map, or the operator would only ever turn.
    margin = min(EDGE_MARGIN_M + body.front, 0.2 * size)
    goals = _Goals(terrain, stream(seed, "run", "goals"), min(GOAL_MARGIN_M, 0.3 * size))
    x, y = goals.start(response.ground_factor)
    goal = goals.pick(x, y)
    yaw = float(np.arctan2(goal[1] - y, goal[0] - x) + rng.normal(0.0, 0.5))
    speed = body.v_cmd * rng.uniform(0.8, 1.1)
    goal_since = 0.0
    escaped_at = -np.inf
    turning_inward = False
    turn_noise = 0.0
    gait_noise = 0.0
    commanded = 0.0
    lookahead = min(max(1.0, 5.0 * body.v_cmd), 0.125 * size)
    ripple_m = body.cycle_m * (1.0 - body.duty_factor)
    window = int(round(STUCK_WINDOW_S * POSE_RATE_HZ))
    out = np.zeros((6, n))
    for k in range(n):
        t = k * dt
        if np.hypot(goal[0] - x, goal[1] - y) < GOAL_RADIUS_M or t - goal_since > GOAL_TIMEOUT_S:
            goal, goal_since = goals.pick(x, y), t
            speed = body.v_cmd * rng.uniform(0.8, 1.1)
        if k > window and t - escaped_at > STUCK_COOLDOWN_S and \
                np.hypot(x - out[1, k - window], y - out[2, k - window]) < STUCK_PROGRESS * speed * STUCK_WINDOW_S:
            behind = np.flatnonzero(np.hypot(out[1, :k] - x, out[2, :k] - y) >= BACKTRACK_M)
            if behind.size:
                goal = (out[1, behind[-1]], out[2, behind[-1]])
            else:       # nowhere to retrace yet: back off the way the robot is not facing
                away = yaw + np.pi + rng.uniform(-np.pi / 3, np.pi / 3)
                goal = (min(max(x + BACKTRACK_M * np.cos(away), GOAL_MARGIN_M), size - GOAL_MARGIN_M),
                        min(max(y + BACKTRACK_M * np.sin(away), GOAL_MARGIN_M), size - GOAL_MARGIN_M))
            goal_since, escaped_at = t, t
        ahead_x, ahead_y = x + lookahead * np.cos(yaw), y + lookahead * np.sin(yaw)
        inward = _wrap(np.arctan2(size / 2 - y, size / 2 - x) - yaw)
        # Near the edge the operator turns toward the middle until facing it (hysteresis:
        # switching back and forth between edge and goal would freeze the heading).
        if min(ahead_x, ahead_y) < margin or max(ahead_x, ahead_y) > size - margin:
            turning_inward = True
        elif abs(inward) < np.pi / 4:
            turning_inward = False
        error = inward if turning_inward else _wrap(np.arctan2(goal[1] - y, goal[0] - x) - yaw)
        v_cmd = speed * (1.0 - 0.6 * min(abs(error) / (np.pi / 2), 1.0))
        out[:, k] = (t, x, y, yaw, v_cmd, commanded)
        turn_noise += -turn_noise * dt / TURN_NOISE_TAU_S + \
            0.25 * body.turn_rate * np.sqrt(2.0 * dt / TURN_NOISE_TAU_S) * rng.standard_normal()
        gait_noise += -gait_noise * dt / GAIT_NOISE_TAU_S + \
            body.gait_irregularity * np.sqrt(2.0 * dt / GAIT_NOISE_TAU_S) * rng.standard_normal()
        omega = min(max(error + turn_noise, -body.turn_rate), body.turn_rate)
        ripple = 1.0 + body.gait_ripple * np.sin(2.0 * np.pi * commanded / ripple_m)
        v = v_cmd * response.speed_factor(x, y, yaw) * np.exp(gait_noise) * ripple
        yaw = _wrap(yaw + omega * dt)
        x = min(max(x + v * np.cos(yaw) * dt, WALL_M), size - WALL_M)
        y = min(max(y + v * np.sin(yaw) * dt, WALL_M), size - WALL_M)
        commanded += v_cmd * dt
    t, px, py, pyaw, pv, pc = out
    return DrivenPath(t=t, x=px, y=py, yaw=pyaw, v_cmd=pv, commanded_m=pc)
