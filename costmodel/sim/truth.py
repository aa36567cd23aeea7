"""Ground truth: the expected measured cost of every cell and heading of a simulated terrain.

For cell ``(r, c)`` and heading bin ``k`` (heading ``θ_k = 2πk/K`` from +x, counter-clockwise),
the truth is ``E[measured cost | the robot crosses the cell centre heading θ_k]``: the robot
drives straight along ``θ_k`` at its operator's usual commanded speed ``Body.v_cmd`` and its
pose at the cell centre is measured. Everything that makes a measured cost random is drawn,
``draws`` times per entry:

* the gait phase (commanded distance walked so far, uniform over one gait cycle; stratified:
  draw i of M falls in the i-th M-th of the cycle);
* the gait variation (the simulator's Ornstein-Uhlenbeck speed noise, from its stationary law)
  and the step ripple that goes with the phase;
* the proprioceptive noise (position, attitude, feet: ``sensors.proprioception``).

Each draw is a short roll-out through the cell made with the simulator's own functions: the
body advances ``v_cmd · f · g`` per pose (``TerrainResponse.speed_factors``, the same speed
factor the operator loop uses), integrated forward from the centre and backward to it (one
predictor-corrector step per pose), long enough for the cost: ±0.5 s for the velocity cost's
frame, and before the centre enough poses for the body's attitude lag to forget its start
(weight below 1 %) plus one for the difference cost. Feet come from ``foot_contacts``, the
body from ``support_plane`` and ``lag``, noise from ``proprioception``, and the costs from
``costmodel.core.costs.compute_costs`` — what every run's measured costs come from. The entry is
the mean of the draws (Monte Carlo); its standard error is the draws' standard deviation over
``√draws`` (conservative: the stratified phase makes the true error smaller). No entry is
exact: every measured cost of this simulator carries sensor noise — even a stuck robot's
velocity cost, whose position noise makes a few millimetres of apparent motion (a cost of
9.2-10 rather than exactly ``10·tanh(50/10)``) — so every entry is a Monte-Carlo mean.

Turning, the operator's slowing for turns and speed changes are not part of the crossing: a
measured pose taken in a turn differs from the truth by more than noise. The truth is defined
on the terrain's true fields (not on a robot's observed map), for every cell, edges included.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from costmodel.core.costs import C_MAX, VELOCITY_FRAME_S, compute_costs
from costmodel.core.errors import TerrexError
from costmodel.io.h5files import TruthLayer
from costmodel.core.robots import get_robot
from costmodel.core.run import POSE_RATE_HZ
from costmodel.sim.bodies import Body, get_body
from costmodel.sim.physics import TerrainResponse, foot_contacts, lag, support_plane, terrain_response
from costmodel.sim.seeds import stream
from costmodel.sim.sensors import proprioception
from costmodel.sim.terrain import SimTerrain
from costmodel.sim.trajectory import GAIT_NOISE_TAU_S

DEFAULT_HEADINGS = 16
DEFAULT_DRAWS = 16
VELOCITY_HALF_FRAME_POSES = int(round(VELOCITY_FRAME_S * POSE_RATE_HZ / 2))   # the velocity cost's frame, each side
LAG_FORGET = 0.01                       # the attitude's start weighs less than this at the centre
CHUNK_PARTICLES = 8192                  # draws simulated at once (memory ~ 40 MB for scarab2)
BLOCK_S = 100.0                         # time between the crossings laid end to end in one trajectory


@dataclass(frozen=True)
class Truth:
    """The truth of one cost method on one terrain for one robot.

    ``mean`` float32 ``[K, H, W]``: expected measured cost per heading bin and cell (adjusted by
    Eq. 9 like the run's costs). ``stderr`` float32 ``[K, H, W]``: its Monte-Carlo standard
    error. ``draws`` per entry; ``v_cmd`` m/s the commanded speed of the crossing.
    """

    method: str
    robot: str
    mean: np.ndarray
    stderr: np.ndarray
    draws: int
    v_cmd: float

    @property
    def headings(self) -> int:
        return int(self.mean.shape[0])

    def layer(self) -> TruthLayer:
        """The field as a run file stores it (``/truth/<method>`` with :meth:`summary`'s attributes)."""
        return TruthLayer(values=self.mean, attrs=self.summary())

    def summary(self) -> dict:
        """Attributes recorded with the field in a run file."""
        return {"robot": self.robot, "headings": self.headings, "draws": self.draws, "v_cmd": self.v_cmd,
                "estimate": "monte-carlo", "stderr_median": float(np.median(self.stderr)),
                "stderr_p99": float(np.percentile(self.stderr, 99)), "stderr_max": float(self.stderr.max())}


def heading_angles(headings: int) -> np.ndarray:
    """Bin centres ``2πk/K``, rad."""
    return 2.0 * np.pi * np.arange(headings) / headings


def _check_count(name: str, value: int, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise TerrexError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def truth_fields(terrain: SimTerrain, robot: str, *, methods: Sequence[str] | None = None,
                 headings: int = DEFAULT_HEADINGS, draws: int = DEFAULT_DRAWS, seed: int | None = None,
                 progress: Callable[[float], None] | None = None) -> dict[str, Truth]:
    """The truth of each cost method of ``robot`` (default: all of its profile's) on ``terrain``.

    ``headings`` K bins, ``draws`` Monte-Carlo draws per entry, random streams from ``seed``
    (default the terrain's seed: the same terrain always gets the same truth). ``progress`` is
    called with the fraction done.
    """
    body = get_body(robot)
    methods = _methods(robot, methods)
    headings = _check_count("headings", headings, 1)
    draws = _check_count("draws", draws, 2)
    rng = stream(terrain.seed if seed is None else seed, "truth", robot)
    response = terrain_response(terrain, body)
    window = _window(body, methods)
    height, width = terrain.map.shape
    angles = heading_angles(headings)
    n_entries = headings * height * width
    means = np.empty(n_entries, dtype=np.float64)
    stderrs = np.empty(n_entries, dtype=np.float64)
    values = {method: (means.copy(), stderrs.copy()) for method in methods}
    per_chunk = max(1, CHUNK_PARTICLES // draws)
    for first in range(0, n_entries, per_chunk):
        entries = np.arange(first, min(first + per_chunk, n_entries))
        k, cell = np.divmod(entries, height * width)
        row, col = np.divmod(cell, width)
        costs = _cell_crossings(terrain, response, body, methods, rng, row, col, angles[k], draws, window)
        for method, cost in costs.items():
            values[method][0][entries] = cost.mean(axis=1)
            values[method][1][entries] = cost.std(axis=1, ddof=1) / math.sqrt(draws)
        if progress is not None:
            progress(min(first + per_chunk, n_entries) / n_entries)
    shape = (headings, height, width)
    return {method: Truth(method=method, robot=robot, mean=mean.reshape(shape).astype(np.float32),
                          stderr=stderr.reshape(shape).astype(np.float32), draws=draws, v_cmd=body.v_cmd)
            for method, (mean, stderr) in values.items()}


def pose_truth(terrain: SimTerrain, run, *, methods: Sequence[str] | None = None, draws: int = DEFAULT_DRAWS,
               seed: int | None = None) -> dict[str, np.ndarray]:
    """The truth at each pose of ``run`` (driven on ``terrain``): the expected measured cost of a
    crossing of the pose's cell centre heading the pose's measured yaw — continuous, not binned:
    the best a model of (cell, heading) can predict there. ``{method: float64 [N]}``, the mean of
    ``draws`` crossings made exactly as :func:`truth_fields` makes them (own random streams:
    ``seed`` default the terrain's, purpose ``"pose-truth"``). It costs ``draws`` crossings per
    pose rather than per cell and heading bin, so a floor over many runs is cheap."""
    body = get_body(run.robot)
    methods = _methods(run.robot, methods)
    draws = _check_count("draws", draws, 2)
    rng = stream(terrain.seed if seed is None else seed, "pose-truth", run.robot)
    response = terrain_response(terrain, body)
    window = _window(body, methods)
    rows, cols = run.pose_cells()
    yaw = np.asarray(run.trajectory.yaw, dtype=np.float64)
    out = {method: np.empty(yaw.shape[0], dtype=np.float64) for method in methods}
    per_chunk = max(1, CHUNK_PARTICLES // draws)
    for first in range(0, yaw.shape[0], per_chunk):
        index = np.arange(first, min(first + per_chunk, yaw.shape[0]))
        costs = _cell_crossings(terrain, response, body, methods, rng, rows[index], cols[index], yaw[index],
                                draws, window)
        for method, cost in costs.items():
            out[method][index] = cost.mean(axis=1)
    return out


def _methods(robot: str, methods: Sequence[str] | None) -> tuple[str, ...]:
    """``methods`` (default: all of the robot's), each one of the robot's cost methods."""
    profile = get_robot(robot)
    methods = tuple(profile.cost_methods if methods is None else methods)
    for method in methods:
        if method not in profile.cost_methods:
            raise TerrexError(f"{robot} has no {method!r} cost (its methods: {', '.join(profile.cost_methods)})")
    return methods


def _cell_crossings(terrain: SimTerrain, response: TerrainResponse, body: Body, methods: Sequence[str],
                    rng: np.random.Generator, rows: np.ndarray, cols: np.ndarray, yaw: np.ndarray, draws: int,
                    window: tuple[int, int, int]) -> dict[str, np.ndarray]:
    """``draws`` crossings of each cell centre ``(rows[n], cols[n])`` heading ``yaw[n]``, the gait
    phase stratified (draw i in the i-th ``draws``-th of the cycle): costs ``{method: [n, draws]}``."""
    res = terrain.map.resolution
    phase = (np.tile(np.arange(draws), rows.size) + rng.uniform(size=rows.size * draws)) / draws
    costs = _crossings(terrain, response, body, methods, rng, np.repeat((cols + 0.5) * res, draws),
                       np.repeat((rows + 0.5) * res, draws), np.repeat(yaw, draws), phase, window)
    return {method: cost.reshape(-1, draws) for method, cost in costs.items()}


def _window(body: Body, methods: Sequence[str]) -> tuple[int, int, int]:
    """Poses needed before and after the measured one, and how many of those before need the
    body's attitude (its lag forgotten, plus the previous pose for the difference cost)."""
    before = after = attitude = 0
    if "velocity" in methods:
        before = after = VELOCITY_HALF_FRAME_POSES
    if "slope" in methods or "difference" in methods:
        alpha = (1.0 / POSE_RATE_HZ) / (body.attitude_lag_s + 1.0 / POSE_RATE_HZ)
        attitude = math.ceil(math.log(LAG_FORGET) / math.log(1.0 - alpha)) + ("difference" in methods)
    return max(before, attitude), after, attitude


def _crossings(terrain: SimTerrain, response: TerrainResponse, body: Body, methods: Sequence[str],
               rng: np.random.Generator, x0: np.ndarray, y0: np.ndarray, yaw: np.ndarray,
               phase: np.ndarray, window: tuple[int, int, int]) -> dict[str, np.ndarray]:
    """The measured cost of one straight crossing per particle, its pose of interest at
    ``(x0, y0)`` heading ``yaw`` with gait ``phase`` (fraction of a cycle; arrays ``[P]``)."""
    before, after, attitude = window
    n = x0.shape[0]
    poses = before + 1 + after
    dt = 1.0 / POSE_RATE_HZ
    # gait: commanded distance walked (its phase uniform over a cycle), and the speed noise
    commanded = body.cycle_m * phase[:, None] + body.v_cmd * dt * np.arange(-before, after + 1)
    stationary = body.gait_irregularity / math.sqrt(1.0 - dt / (2.0 * GAIT_NOISE_TAU_S))
    noise = np.empty((n, poses))
    noise[:, 0] = stationary * rng.standard_normal(n)
    kick = body.gait_irregularity * math.sqrt(2.0 * dt / GAIT_NOISE_TAU_S)
    for j in range(1, poses):
        noise[:, j] = noise[:, j - 1] * (1.0 - dt / GAIT_NOISE_TAU_S) + kick * rng.standard_normal(n)
    ripple_m = body.cycle_m * (1.0 - body.duty_factor)
    gait = np.exp(noise) * (1.0 + body.gait_ripple * np.sin(2.0 * np.pi * commanded / ripple_m))
    cos, sin = np.cos(yaw), np.sin(yaw)

    def advance(s: np.ndarray, j: int) -> np.ndarray:
        """Metres made in one pose interval starting at arc length ``s`` and pose ``j``."""
        return body.v_cmd * gait[:, j] * response.speed_factors(x0 + s * cos, y0 + s * sin, yaw) * dt

    along = np.zeros((n, poses))
    for j in range(before, poses - 1):                      # forward from the centre
        along[:, j + 1] = along[:, j] + advance(along[:, j], j)
    for j in range(before, 0, -1):                          # backward to it: predictor, corrector
        guess = along[:, j] - advance(along[:, j], j - 1)
        along[:, j - 1] = along[:, j] - advance(guess, j - 1)
    x = x0[:, None] + along * cos[:, None]
    y = y0[:, None] + along * sin[:, None]
    heading = np.broadcast_to(yaw[:, None], (n, poses))
    # Feet and body only where a cost reads them: the attitude's poses (slope, difference), or
    # every pose for the angle cost; the other poses only carry positions (velocity).
    body_poses = slice(before - attitude, before + 1) if "angle" not in methods else slice(0, poses)
    z, roll, pitch = np.zeros((3, n, poses))
    feet = None
    count = body_poses.stop - body_poses.start
    if count and (attitude or "angle" in methods):
        fx, fy, fyaw = (v[:, body_poses].ravel() for v in (x, y, heading))
        contacts, stance = foot_contacts(terrain, body, fx, fy, fyaw, commanded[:, body_poses].ravel())
        if attitude:
            plane = support_plane(body, contacts, stance, fx, fy, fyaw)
            for out, values in zip((z, roll, pitch), plane):
                out[:, body_poses] = lag(values.reshape(n, count), body.attitude_lag_s, dt)
        if "angle" in methods:
            feet = contacts
    # The crossings laid end to end, BLOCK_S apart, so that compute_costs (per-pose and
    # consecutive-pose formulas, a centred velocity frame) treats each on its own.
    t = (BLOCK_S * np.arange(n)[:, None] + dt * np.arange(-before, after + 1)).ravel()
    trajectory = proprioception(body.name, t, np.full(t.shape, body.v_cmd), x.ravel(), y.ravel(),
                                (z + body.standing_height).ravel(), roll.ravel(), pitch.ravel(),
                                heading.ravel(), feet, rng)
    costs = compute_costs(trajectory, tuple(methods), C_MAX)
    return {method: values.reshape(n, poses)[:, before] for method, values in costs.items()}


def stuck_mask(terrain: SimTerrain, robot: str, headings: int = DEFAULT_HEADINGS) -> np.ndarray:
    """bool ``[K, H, W]``: the robot heading ``θ_k`` at the cell centre makes no headway (the
    simulator's speed factor is below ``physics.STUCK_FACTOR``)."""
    response = terrain_response(terrain, get_body(robot))
    height, width = terrain.map.shape
    res = terrain.map.resolution
    rows, cols = np.mgrid[:height, :width]
    out = np.empty((headings, height, width), dtype=bool)
    for k, angle in enumerate(heading_angles(_check_count("headings", headings, 1))):
        out[k] = response.speed_factors((cols + 0.5) * res, (rows + 0.5) * res, np.full(rows.shape, angle)) == 0.0
    return out


def pose_values(mean: np.ndarray, run) -> np.ndarray:
    """A field ``mean`` [K, H, W] (or [H, W]) — a truth, or an oriented costmap — at each pose of
    ``run``: its cell, and the bin nearest its measured yaw. float64 [N]."""
    rows, cols = run.pose_cells()
    rows = np.clip(rows, 0, mean.shape[-2] - 1)
    cols = np.clip(cols, 0, mean.shape[-1] - 1)
    if mean.ndim == 2:
        return mean[rows, cols].astype(np.float64)
    headings = mean.shape[0]
    k = np.rint(np.mod(run.trajectory.yaw, 2.0 * np.pi) * headings / (2.0 * np.pi)).astype(np.int64) % headings
    return mean[k, rows, cols].astype(np.float64)


def scored_poses(run, method: str, window: int) -> np.ndarray:
    """bool [N]: the poses of ``run`` a model of ``window`` cells is scored on for ``method`` —
    its window on the map and a positive finite cost (``costmodel.learn.training.evaluate``'s poses
    on a fully known map)."""
    from costmodel.model.samples import windows_on_map

    measured = run.cost(method)
    rows, cols = run.pose_cells()
    return np.isfinite(measured) & (measured > 0) & windows_on_map(rows, cols, run.map.shape, window)


def floor_rmse(runs, truths: Sequence[np.ndarray], method: str, window: int) -> dict:
    """The floor no cost model can beat: RMSE of the truth against the measured ``method`` cost
    on the :func:`scored_poses` of each run; ``truths[i]`` is the truth of ``runs[i]``.
    ``{"rmse": .., "n": poses}``."""
    errors = []
    for run, mean in zip(runs, truths, strict=True):
        keep = scored_poses(run, method, window)
        errors.append(pose_values(mean, run)[keep] - run.cost(method)[keep])
    errors = np.concatenate(errors)
    return {"rmse": float(np.sqrt(np.mean(errors ** 2))), "n": int(errors.size)}
